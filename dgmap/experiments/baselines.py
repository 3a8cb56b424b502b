"""Baselines: Ha et al.'s decentralised policy (behaviour-cloned stand-in) and centralized BiRRT.

**baseline-ld / baseline-ed.** The architecture of Ha et al. 2020: per arm, an LSTM reads the
observations of the other arms, each seen from the ego's base and sorted far to near by base
distance, then the ego's own observation last; an MLP on the LSTM's final output gives one
delta action (tanh, scaled by the world's clip bound). Every element is a 2-frame observation in
the kit's goal layout (``2 x 63``). Ha et al. train it with SAC over hundreds of millions of
steps; here it is trained by behaviour cloning on the expert data (LD: single- and dual-arm
demonstrations, ED: the 3-4 arm ones too), so these are *stand-ins* for the paper's baselines,
not their reproduction. One action per call, executed one step at a time. The checkpoint records
the observation quaternions' sign it was trained with (``BCConfig.quat_convention``; none: the
legacy w >= 0 one, as for the shipped ``checkpoints/``), and the policy re-signs its input to it.

**birrt-centralized.** RRT-Connect in the joint space of all arms (the expert of
:mod:`dgmap.data.expert`) under an iteration cap, executed open-loop.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from dgmap.data import expert
from dgmap.world import observation
from dgmap.data.dataset import Dataset, load_dataset
from dgmap.errors import DgmapError

W = observation.LAYOUTS["goal"]
ELEMENT = observation.N_FRAMES * W
"""Width of one LSTM input element: an arm's 2-frame goal-layout observation."""
BASE_POS = slice(50, 53)
"""Where the base position sits in a 57/63-number frame (seen from the ego's base)."""


@dataclass(frozen=True)
class BCConfig:
    model: str = "baseline-ld"
    hidden: int = 256
    mlp: int = 256
    steps: int = 12000
    batch_size: int = 512
    lr: float = 1e-3
    seed: int = 0
    quat_convention: str = observation.CONVENTION
    """Sign of the observation's quaternions the policy was trained with."""
    world: str = observation.WORLD
    """The world the policy was trained in (none recorded: the kit's earlier one, with a warning)."""

    def __post_init__(self):
        if self.model not in ("baseline-ld", "baseline-ed"):
            raise ValueError(f"unknown baseline {self.model!r}: expected baseline-ld or baseline-ed")
        if self.quat_convention not in observation.QUAT_CONVENTIONS:
            raise ValueError(f"unknown quaternion convention {self.quat_convention!r}: expected "
                             f"one of {observation.QUAT_CONVENTIONS}")


class LSTMPolicy(nn.Module):
    """Ha et al.'s per-arm network: LSTM over [neighbours far -> near | ego] -> MLP -> action."""

    def __init__(self, config: BCConfig, max_joint_step: float, mean=None, std=None):
        super().__init__()
        self.config, self.max_joint_step = config, float(max_joint_step)
        self.lstm = nn.LSTM(ELEMENT, config.hidden, batch_first=True)
        self.head = nn.Sequential(nn.Linear(config.hidden, config.mlp), nn.ReLU(),
                                  nn.Linear(config.mlp, config.mlp), nn.ReLU(),
                                  nn.Linear(config.mlp, 6), nn.Tanh())
        self.register_buffer("mean", torch.zeros(ELEMENT) if mean is None else torch.as_tensor(mean))
        self.register_buffer("std", torch.ones(ELEMENT) if std is None else torch.as_tensor(std))

    def forward(self, seq: torch.Tensor) -> torch.Tensor:
        """seq ``(B, L, ELEMENT)``, ego last, in the kit's quaternion convention -> actions
        ``(B, 6)`` in radians."""
        if self.config.quat_convention != observation.CONVENTION:
            seq = observation.to_convention(seq, "goal", self.config.quat_convention)
        out, _ = self.lstm((seq - self.mean) / self.std)
        return self.head(out[:, -1]) * self.max_joint_step


# -- data ----------------------------------------------------------------------------------------

def _with_history(frames: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """``(S, ..., W)`` frames -> ``(S, ..., 2 W)`` [previous | current], the first frame of each
    stream repeated."""
    prev = np.concatenate([frames[:1], frames[:-1]])
    prev[starts] = frames[starts]
    return np.concatenate([prev, frames], -1)


def sequences(data: Dataset) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Training sequences grouped by length: ``{L: (seq (M, L, ELEMENT), action (M, 6))}``,
    only at expert steps (recovery lead-ins are not labels), in the kit's quaternion convention
    (a dataset collected before it holds w >= 0 quaternions)."""
    d = data.data
    starts = np.array([s.start for s in data.stream_slices()])

    def frames(obs, goal_delta):
        return observation.to_convention(np.concatenate([obs, goal_delta], -1), "goal")

    ego = _with_history(frames(d["obs"], d["goal_delta"]), starts)
    keep = d["expert"].astype(bool)
    if "others_obs" not in d:
        return {1: (ego[keep][:, None].astype(np.float32), d["action"][keep].astype(np.float32))}
    others = _with_history(frames(d["others_obs"], d["others_goal_delta"]), starts)
    real = ~np.isnan(others[..., 0])                                    # (S, K)
    dist = np.where(real, np.linalg.norm(others[..., W + BASE_POS.start:W + BASE_POS.stop], axis=-1),
                    -np.inf)
    order = np.argsort(-dist, axis=1, kind="stable")                    # far to near, padding last
    groups = {}
    count = real.sum(1)
    for k in np.unique(count):
        rows = np.nonzero(keep & (count == k))[0]
        if not len(rows):
            continue
        picked = np.take_along_axis(others[rows], order[rows, :k, None], 1)
        seq = np.concatenate([picked, ego[rows, None]], 1).astype(np.float32)
        groups[int(k) + 1] = (seq, d["action"][rows].astype(np.float32))
    return groups


def merge(groups: list[dict]) -> dict:
    """Sequence groups ``{L: (seq, action)}`` joined length by length."""
    out: dict[int, list] = {}
    for g in groups:
        for k, v in g.items():
            out.setdefault(k, []).append(v)
    return {k: (np.concatenate([a for a, _ in v]), np.concatenate([b for _, b in v]))
            for k, v in sorted(out.items())}


def demonstrations(data_dir: str | Path, model: str) -> tuple[dict, float, list[str]]:
    """The expert's sequences for ``model`` from ``data_dir``/{single,dual[,multi]}: (groups,
    the world's ``max_joint_step``, the kinds read)."""
    data_dir = Path(data_dir)
    kinds = ["single", "dual"] + (["multi"] if model == "baseline-ed" else [])
    loaded = [load_dataset(data_dir / k / "dataset.zarr", require=("obs", "goal_delta", "action"))
              for k in kinds]
    max_joint_step = float(loaded[0].attrs["settings"]["world"]["max_joint_step"])
    return merge([sequences(d) for d in loaded]), max_joint_step, kinds


def new_policy(config: BCConfig, max_joint_step: float, groups: dict) -> LSTMPolicy:
    """A fresh policy whose input normaliser is that of ``groups``' elements."""
    flat = np.concatenate([s.reshape(-1, ELEMENT) for s, _ in groups.values()])
    mean, std = flat.mean(0), flat.std(0)
    std[std < 1e-6] = 1.0
    torch.manual_seed(config.seed)
    return LSTMPolicy(config, max_joint_step, mean.astype(np.float32), std.astype(np.float32))


def fit(policy: LSTMPolicy, sources: list[tuple[float, dict]], steps: int, lr: float,
        batch_size: int, rng: np.random.Generator, progress: bool = True,
        desc: str = "baseline") -> tuple[LSTMPolicy, dict]:
    """Train ``policy`` ``steps`` Adam steps (cosine from ``lr``) on the mean squared action
    error (in units of the step bound). ``sources``: ``(weight, groups)``; each batch comes from
    one source drawn by weight, then one sequence length drawn by its share of that source's
    rows. Returns the policy (in eval mode) and the log."""
    policy.train()
    opt = torch.optim.Adam(policy.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    weights = np.array([w for w, _ in sources], float)
    table = []
    for _, groups in sources:
        lengths = list(groups)
        sizes = np.array([len(groups[k][1]) for k in lengths], float)
        table.append((groups, lengths, sizes / sizes.sum()))
    log = {"loss": [], "sequences": [{int(k): len(g[k][1]) for k in g} for _, g in sources]}
    bound = policy.max_joint_step
    t0 = time.perf_counter()
    for step in tqdm(range(steps), desc=desc, disable=not progress, mininterval=2):
        # one source: no draw, so a clone's batches are those of the kit's earlier clones
        pick = rng.choice(len(table), p=weights / weights.sum()) if len(table) > 1 else 0
        groups, lengths, p = table[pick]
        seq, act = groups[lengths[rng.choice(len(lengths), p=p)]]
        idx = rng.integers(0, len(act), batch_size)
        loss = ((policy(torch.from_numpy(seq[idx])) - torch.from_numpy(act[idx])) / bound).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        if step % 50 == 0 or step == steps - 1:
            log["loss"].append((step, loss.item()))
    log["seconds"] = time.perf_counter() - t0
    return policy.eval(), log


def train_bc(data_dir: str | Path, out: str | Path, config: BCConfig, progress: bool = True) -> dict:
    """Behaviour-clone the baseline on ``data_dir``/{single,dual[,multi]}; writes ``out``
    (.pt: weights, config, normaliser) atomically. Returns the training log."""
    groups, max_joint_step, kinds = demonstrations(data_dir, config.model)
    policy = new_policy(config, max_joint_step, groups)
    policy, log = fit(policy, [(1.0, groups)], config.steps, config.lr, config.batch_size,
                      np.random.default_rng(config.seed), progress, config.model)
    log["sequences"], log["kinds"] = log["sequences"][0], kinds
    save_bc(out, policy)
    return log


def save_bc(path: str | Path, policy: LSTMPolicy, extra: dict | None = None) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save({"config": asdict(policy.config), "max_joint_step": policy.max_joint_step,
                "state": policy.state_dict(), **(extra or {})}, tmp)
    tmp.replace(path)
    return path


def load_bc(path: str | Path) -> LSTMPolicy:
    path = Path(path)
    if not path.exists():
        raise DgmapError(f"{path}: no baseline checkpoint")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
        # written before the convention was recorded: trained on w >= 0 quaternions
        config = {"quat_convention": observation.LEGACY_CONVENTION,
                  "world": observation.LEGACY_WORLD, **blob["config"]}
        # "delta_max": written before the bound had one name (the shipped checkpoints)
        bound = blob["max_joint_step"] if "max_joint_step" in blob else blob["delta_max"]
        policy = LSTMPolicy(BCConfig(**config), bound)
        observation.check_world(policy.config.world, str(path))
        policy.load_state_dict(blob["state"])
    except (KeyError, TypeError, RuntimeError, ValueError) as e:
        raise DgmapError(f"{path}: not a baseline checkpoint ({str(e)[:200]})") from None
    return policy.eval()


# -- planners --------------------------------------------------------------------------------------

class BCPlanner:
    """Runs an :class:`LSTMPolicy` on every arm: one action each, one step per call."""

    def __init__(self, policy: LSTMPolicy):
        self.policy = policy
        self._last = None

    def reset(self, seed: int) -> None:
        self._last = None

    def sequences(self, world) -> np.ndarray:
        """``(N, N, ELEMENT)``: per ego, the other arms far to near, then the ego itself."""
        n = world.n_arms
        hist = observation.padded_history(world.recent_states())
        frames = [self._frames(world, q) for q in hist]          # each (ref, arm, W), oldest first
        elem = np.concatenate(frames, -1)                         # (ref, arm, 2 W)
        base = world.base_poses[:, :3]
        seqs = []
        for ego in range(n):
            others = [j for j in range(n) if j != ego]
            others.sort(key=lambda j: -np.linalg.norm(base[j] - base[ego]))
            seqs.append(elem[ego, others + [ego]])
        return np.stack(seqs).astype(np.float32)

    def _frames(self, world, q: np.ndarray) -> np.ndarray:
        """All frames of state ``q``; the previous step's state is this step's older frame, so
        the frames of the last state are kept (one FK per arm and step instead of two)."""
        # The targets belong to the key: pick-and-place changes them between calls.
        key = q.tobytes() + world.targets.tobytes() + world.goal_config.tobytes()
        if self._last is None or self._last[0] != key:
            self._last = (key, observation.all_frames(q, world.base_poses, world.targets,
                                                      world.goal_config, "goal"))
        return self._last[1]

    @torch.no_grad()
    def plan(self, world):
        from dgmap.planner import CallRecord

        t0 = time.perf_counter()
        act = self.policy(torch.from_numpy(self.sequences(world))).double().numpy()
        seconds = time.perf_counter() - t0
        return act[:, None], 1, CallRecord(world.steps, seconds, 1, False, "policy",
                                           sample_seconds=seconds)


class CentralizedBiRRT:
    """BiRRT in the joint space of all arms, under an iteration cap, executed open-loop."""

    def __init__(self, config: expert.BiRRTConfig = expert.BiRRTConfig(max_iters=1500, margin=0.0),
                 seed: int = 0):
        # margin 0, as the world counts contact: the expert's 5 mm would refuse the tasks whose
        # start or goal lies within 5 mm of contact (about 1 in 6 at 3-5 arms).
        self.config, self.seed = config, seed
        self.rng = np.random.default_rng(seed)

    def reset(self, seed: int) -> None:
        self.rng = np.random.default_rng([self.seed, int(seed)])

    def plan(self, world):
        from dgmap.planner import CallRecord

        t0 = time.perf_counter()
        goal = world.goal_config
        space = expert.JointSpace(world.base_poses, self.config)
        found = expert.birrt(world.q, goal, space, self.rng)
        seconds = time.perf_counter() - t0
        if not found.ok and getattr(world, "moving", False):
            # Ha et al.'s expert loop on moving targets: no path to this moment's goal (it may
            # pass through another arm), so hold a step and plan again to the next one
            return np.zeros((world.n_arms, 1, 6)), 1, CallRecord(
                world.steps, seconds, 1, False, "no path", search_seconds=seconds,
                expanded=found.stats.iterations, checks=found.stats.edge_checks)
        if not found.ok and found.stats.iterations == 0:
            raise PlanningFailed("BiRRT: the start or the goal is in collision")
        if not found.ok:
            raise PlanningFailed(f"BiRRT found no path in {self.config.max_iters} iterations "
                                 f"({seconds:.1f} s)")
        actions = np.swapaxes(expert.path_to_actions(found.path, self.config.resolution), 0, 1)
        return actions, actions.shape[1], CallRecord(
            world.steps, seconds, actions.shape[1], True, "solution", search_seconds=seconds,
            expanded=found.stats.iterations, checks=found.stats.edge_checks)


class PlanningFailed(DgmapError):
    """A planner that gives up on an episode (recorded as that episode's failure)."""


def describe(log: dict) -> str:
    return json.dumps({k: v for k, v in log.items() if k != "loss"})
