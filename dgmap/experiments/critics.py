"""The QL critics judged where the planner uses them: one state at a time (docs/ql.md).

The QL planner draws a pool of samples per arm (and per Repair request) and keeps the critic's
best B of them. A critic that ranks well over pooled rows of many states may still pick badly
within one state, so this module asks the planner's own question. In DG-MAP-QL episodes, at
every call, each arm's state gets a fresh pool of the QL actor's samples (the planner's pool
size, sampler and steps, from a generator of its own, so the episode is the planner's), and
each sample is labelled: it **collides** when FindFirstCollision finds a contact of it against
the other arms' root plans of that call, itself or the floor. Per state, the share of colliding
samples among

* the critic's best B (by min(Q1, Q2), what the planner keeps),
* B drawn at random (its exact expectation: the pool's colliding share),
* the cheapest B by the appendix cost (the unary cost the root ranks samples by),

for every critic given (the QL critic, and a control critic trained the same way without the
clearance features, :func:`train_control`). The dual-arm critic is judged on the
calls whose root has an arm-arm conflict, for both arms of it: the first Repair requests of that
call, the dual-arm QL actor conditioned on the pair.

The judge (:func:`table`) compares each rule's colliding picks with the exact distribution of a
random pick of B of the same pools (a sum of hypergeometric counts: a random 5 of 25 is not
above and below its expectation equally often, so a sign test of states against the expected
share is not a test of "better than random"), and its intervals resample tasks, not states.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from dgmap.experiments import stats
from dgmap.manifest import file_sha256
from dgmap.models import ql
from dgmap.planner import loop
from dgmap.planner.search import Candidates
from dgmap.world.collision import NO_HIT


@dataclass
class StateSet:
    """Pools of one model's samples at the states met, with their labels and rankings."""

    labels: list = field(default_factory=list)
    """Per state, ``(P,)`` bool: the sample collides."""
    costs: list = field(default_factory=list)
    """Per state, ``(P,)``: the appendix cost of the sample."""
    scores: dict = field(default_factory=dict)
    """Per critic name, per state, ``(P,)`` min(Q1, Q2)."""
    arms: list = field(default_factory=list)
    task: list = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.labels)

    def arrays(self, prefix: str) -> dict[str, np.ndarray]:
        """Its fields as arrays under ``<prefix>_<field>`` (none when no state was met)."""
        if not len(self):
            return {}
        out = {f"{prefix}_labels": np.array(self.labels, dtype=bool).reshape(len(self), -1),
               f"{prefix}_costs": np.array(self.costs).reshape(len(self), -1),
               f"{prefix}_arms": np.array(self.arms, dtype=int), f"{prefix}_task": np.array(self.task)}
        for name, s in self.scores.items():
            out[f"{prefix}_score_{name}"] = np.array(s).reshape(len(self), -1)
        return out


class CallLabels:
    """The checks of one call's state for labelling pools: the world's current state with every
    arm's root plan ``root_actions[j]`` ``(T_p, 6)`` added once, at the search's checker and
    ``margin``; :meth:`label` adds one arm's pool beside them. Close it (or use ``with``)."""

    def __init__(self, world, root_actions: list[np.ndarray], margin: float, checker: str = "compiled"):
        horizon = np.asarray(root_actions[0]).shape[0]
        self.cands = Candidates(world.q, world.base_poses, world.targets, horizon,
                                world.config.max_joint_step, margin, checker)
        self.root = [self.cands.add(j, np.asarray(a, dtype=np.float64)[None])[0]
                     for j, a in enumerate(root_actions)]

    def label(self, ego: int, pool: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For the samples ``pool`` ``(P, T_p, 6)`` of arm ``ego``: whether each collides (itself,
        the floor, or any other arm's root plan) and its appendix cost. ``(P,)`` each."""
        checker, n = self.cands.checker, len(self.root)
        idx = list(self.cands.add(ego, np.asarray(pool, dtype=np.float64)))
        hits = np.array([checker.solo(ego, b) is not None or any(
            checker.pair(ego, b, j, self.root[j]) != NO_HIT for j in range(n) if j != ego) for b in idx])
        return hits, np.array([self.cands.unary[ego][b] for b in idx])

    def close(self) -> None:
        self.cands.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def label_pool(world, root_actions: list[np.ndarray], ego: int, pool: np.ndarray, margin: float,
               checker: str = "compiled") -> tuple[np.ndarray, np.ndarray]:
    """:meth:`CallLabels.label` of one pool at the world's current state."""
    with CallLabels(world, root_actions, margin, checker) as labels:
        return labels.label(ego, pool)


class Recorder:
    """``on_call`` of :func:`dgmap.planner.run_episode` for a DG-MAP-QL planner: records the
    pools of every call. ``critics``: ``{"single": {name: critic}, "dual": {name: critic}}``."""

    def __init__(self, critics: dict[str, dict], seed: int = 0):
        self.critics = critics
        self.generator = torch.Generator().manual_seed(seed)
        self.sets = {"single": StateSet(), "dual": StateSet()}
        self.task = ""

    def start(self, task_id: str, seed: int) -> None:
        self.task = task_id
        self.generator.manual_seed(int(seed))

    def _pool(self, policy, obs: np.ndarray, config) -> np.ndarray:
        n = config.ql_pool or config.samples
        return loop.sample_segments(policy, np.repeat(obs, n, axis=0), config, self.generator)

    def _add(self, kind: str, world, labels: CallLabels, ego: int, obs: np.ndarray,
             pool: np.ndarray) -> None:
        hits, costs = labels.label(ego, pool)
        s = self.sets[kind]
        s.labels.append(hits)
        s.costs.append(costs)
        s.arms.append(world.n_arms)
        s.task.append(self.task)
        rows = np.repeat(obs[None], len(pool), axis=0)
        for name, critic in self.critics.get(kind, {}).items():
            s.scores.setdefault(name, []).append(critic.score(rows, pool))

    def __call__(self, world, planner, record) -> None:
        last = planner.last
        if last is None:
            return
        cfg = planner.config
        root_actions = [last.candidates.actions[i][b] for i, b in enumerate(last.root)]
        obs = world.observe(planner.single.config.layout)
        pools = self._pool(planner.single, obs, cfg).reshape(world.n_arms, -1, planner.single.config.horizon, 6)
        hit = last.root_hit
        with CallLabels(world, root_actions, cfg.search.margin, cfg.checker) as labels:
            for i in range(world.n_arms):
                self._add("single", world, labels, i, obs[i], pools[i])
            if planner.dual is not None and hit is not None and hit.kind == "arm":
                pairs = [(hit.i, hit.j), (hit.j, hit.i)]
                pobs = world.observe_pairs(pairs, planner.dual.config.layout)
                for (ego, _), o in zip(pairs, pobs):
                    self._add("dual", world, labels, ego, o, self._pool(planner.dual, o[None], cfg))


def collect_states(planner, task_files: list[Path], critics: dict[str, dict], out: str | Path,
                   world_config=None, seed: int = 0, progress: bool = True) -> dict[str, np.ndarray]:
    """Run DG-MAP-QL ``planner`` on each task of ``task_files`` and record every call's pools
    (:class:`Recorder`) into ``out/<task id>.npz`` (written atomically; a task already there
    is not run again, so an interrupted run resumes). Each task's pools are seeded from the
    task: its states do not depend on the other tasks. Returns the arrays of all tasks joined
    (:meth:`StateSet.arrays`, prefixes 'single' and 'dual')."""
    import os
    import zlib

    from dgmap.world import tasks as tasks_mod
    from dgmap.world.config import WorldConfig

    world_config = world_config or WorldConfig()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = list(task_files)
    if progress:
        from tqdm import tqdm

        files = tqdm(files, desc="critic states", unit="task")
    parts = []
    for path in files:
        task = tasks_mod.load_task(path)
        done = out / f"{task.id}.npz"
        if not done.exists():
            rec = Recorder(critics, seed)
            rec.start(task.id, zlib.crc32(task.id.encode()) ^ seed)
            loop.run_episode(planner, task, world_config, on_call=rec)
            arrays = rec.sets["single"].arrays("single") | rec.sets["dual"].arrays("dual")
            tmp = out / f".{task.id}.tmp.npz"
            np.savez_compressed(tmp, **arrays)
            os.replace(tmp, done)
        with np.load(done) as z:
            parts.append(dict(z))
    return join(parts)


def join(parts: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """The arrays of several tasks as one set; a task without states of a kind adds none."""
    keys = sorted({k for p in parts for k in p})
    out = {}
    for k in keys:
        have = [p[k] for p in parts if k in p and len(p[k])]
        out[k] = np.concatenate(have) if have else np.zeros((0,))
    return out


def selection_shares(labels: np.ndarray, costs: np.ndarray, scores: dict[str, np.ndarray],
                     keep: int) -> dict[str, np.ndarray]:
    """Per state, the colliding share of the ``keep`` samples each rule keeps: ``critic:<name>``
    (the highest scores), ``random`` (the exact expectation, the pool's share), ``cheapest``
    (the lowest costs; ties by sample order). labels, costs ``(S, P)``; scores ``(S, P)`` each."""
    def share(order):
        return np.take_along_axis(labels, order[:, :keep], axis=1).mean(axis=1)

    out = {f"critic:{n}": share(np.argsort(-s, axis=1, kind="stable")) for n, s in scores.items()}
    out["random"] = labels.mean(axis=1)
    out["cheapest"] = share(np.argsort(costs, axis=1, kind="stable"))
    return out


def table(arrays: dict[str, np.ndarray], prefix: str, keep: int, seed: int = 0,
          draws: int = 2000) -> list[dict]:
    """The rows of the per-state table for one model's states (``prefix`` 'single' or 'dual')
    in ``arrays`` (:meth:`StateSet.arrays`), one per selection rule:

    * ``mean`` / ``ci``: its mean colliding share over all states, with a 95% interval that
      resamples **tasks** (:func:`~dgmap.experiments.stats.cluster_bootstrap`: the states of one
      episode are not independent draws, the tasks are);
    * ``mean_mixed`` / ``ci_mixed``: the same on the states where the pick matters, those whose
      pool holds both colliding and free samples (elsewhere every rule keeps the same share);
    * against random: ``diff`` / ``ci_diff``, the mean difference from a random pick's expected
      share on those states (interval by task); ``picks``, the colliding samples the rule keeps
      in all, against ``expected``, a random pick's expectation; and ``p``, the two-sided exact
      p-value of ``picks`` under the null that the rule picks ``keep`` of each pool at random
      (:func:`~dgmap.experiments.stats.random_pick_p`: the sum of the states' hypergeometric
      counts). Given the pools, that null holds for any rule that does not see the labels, however
      the states of a task depend on each other (each state's pool is a fresh draw, apart from the
      planner's own), so a random rule is rejected at no more than the nominal rate."""
    if f"{prefix}_labels" not in arrays:
        return []
    labels, costs = arrays[f"{prefix}_labels"].astype(bool), arrays[f"{prefix}_costs"]
    task = np.asarray(arrays[f"{prefix}_task"])
    scores = {k[len(prefix) + 7:]: v for k, v in arrays.items() if k.startswith(f"{prefix}_score_")}
    shares = selection_shares(labels, costs, scores, keep)
    pool, marked = labels.shape[1], labels.sum(axis=1)
    mixed = (marked > 0) & (marked < pool)
    expected = float(marked.sum() * keep / pool)
    rng = np.random.default_rng(seed)
    rows = []
    for rule, s in shares.items():
        row = {"rule": rule, "states": int(len(s)), "tasks": int(len(set(task))),
               "mixed_states": int(mixed.sum()), "mixed_tasks": int(len(set(task[mixed]))),
               "mean": float(s.mean()) if len(s) else float("nan"),
               "ci": stats.cluster_bootstrap(s, task, rng, draws),
               "mean_mixed": float(s[mixed].mean()) if mixed.any() else float("nan"),
               "ci_mixed": stats.cluster_bootstrap(s[mixed], task[mixed], rng, draws),
               "expected": expected}
        if rule != "random":
            d = (s - shares["random"])[mixed]
            picks = int(np.rint(s * keep).sum())
            row |= {"picks": picks, "diff": float(d.mean()) if len(d) else float("nan"),
                    "ci_diff": stats.cluster_bootstrap(d, task[mixed], rng, draws),
                    "p": stats.random_pick_p(picks, np.full(len(s), pool), marked, keep)}
        rows.append(row)
    return rows


def markdown(rows_by_model: dict[str, list[dict]], keep: int, pool: int) -> str:
    """The per-state table, one block per model."""
    def ci(lo_hi, signed=False):
        f = "+.3f" if signed else ".3f"
        return "" if np.isnan(lo_hi[0]) else f" [{lo_hi[0]:{f}}, {lo_hi[1]:{f}}]"

    def value(x, signed=False):
        return "-" if np.isnan(x) else f"{x:{'+.3f' if signed else '.3f'}}"

    lines = [f"| states (tasks) | rule (keeps {keep} of {pool}) | colliding share, all states "
             f"[95%, by task] | states where the pick matters | colliding share there | "
             f"there: minus random's | colliding picks: rule / random's expectation | "
             f"exact p, random-pick null |", "|---|---|---|---|---|---|---|---|"]
    for model, rows in rows_by_model.items():
        for r in rows:
            vs = (f"{value(r['diff'], True)}{ci(r['ci_diff'], True)} | {r['picks']} / {r['expected']:.1f} | "
                  f"{r['p']:.2g}" if "p" in r else f"- | {r['expected']:.1f} expected | -")
            lines.append(f"| {model} ({r['states']} of {r['tasks']} tasks) | {r['rule'].removeprefix('critic:')} | "
                         f"{value(r['mean'])}{ci(r['ci'])} | {r['mixed_states']} (of {r['mixed_tasks']} tasks) | "
                         f"{value(r['mean_mixed'])}{ci(r['ci_mixed'])} | {vs} |")
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------------
# The control critics: the QL critic's network without its clearance features


def control_path(actor_path: str | Path) -> Path:
    """Where the control critic of the QL actor at ``actor_path`` lives:
    ``<stem>-control-critic.safetensors`` beside it."""
    p = Path(actor_path)
    return p.with_name(f"{p.stem}-control-critic{p.suffix}")


def control_config(config: ql.QLConfig) -> ql.QLConfig:
    """``config`` (a QL run's) with the critic's clearance features and their head off: the
    control critic's settings (the same rows, batches, rate and number of TD updates)."""
    return replace(config, critic=replace(config.critic, geometry=False, head=False))


def train_control(data_path: str | Path, actor_path: str | Path, config: ql.QLConfig,
                  progress=True, out: str | Path | None = None) -> dict:
    """Train the control critic of the QL actor at ``actor_path`` (:func:`dgmap.models.ql.train_critic`
    with :func:`control_config`, on the dataset at ``data_path``: the rows the QL critic was
    trained on) into ``out`` (None: :func:`control_path`), and record in its history the actor it
    was trained against (``actor_sha256``, :func:`trained_against`). Returns the history."""
    import json

    out = Path(out) if out is not None else control_path(actor_path)
    history = ql.train_critic(data_path, actor_path, out, control_config(config), progress)
    history["actor_sha256"] = file_sha256(Path(actor_path))
    Path(f"{out}.history.json").write_text(json.dumps(history))
    return history


def trained_against(critic_path: str | Path, actor_path: str | Path) -> bool | None:
    """Whether the control critic at ``critic_path`` was trained against the actor now at
    ``actor_path`` (the hash its history records); None when its history records none (a control
    trained before :func:`train_control` kept it)."""
    import json

    history = Path(f"{critic_path}.history.json")
    recorded = json.loads(history.read_text()).get("actor_sha256") if history.exists() else None
    return None if recorded is None else recorded == file_sha256(Path(actor_path))

