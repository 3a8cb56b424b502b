"""Diffusion Q-learning (Wang et al. 2023) for the two models, at the level of whole segments.

The paper's DiffusionQL variant (its Table 5) keeps the planner and changes the two models: each
gets a critic that scores a whole action segment, and planning draws more samples from the actor
and keeps the best by the critic. Here, per model (``single`` or ``dual``)::

    critic      Q_k(o, a_{t:t+H}), k = 1, 2      twin MLPs on the actor's normalised observation
                                                 (2 frames) and the segment / max_joint_step
    return      R = sum_{k<H} gamma^k r_{t+k}    Ha et al.'s reward of the ego, step by step
    target      R + gamma^H (1 - done) min_k Q'_k(o_{t+H}, a_{t+H:t+2H})
    actor loss  L_BC + eta * ( -mean min_k Q_k(o, a~) / mean |min_k Q_k(o, a)| ),
                a~ sampled from the actor with its gradient (DDIM, the planner's steps)

Q' is the Polyak-averaged critic. The segment after o_{t+H} is the data's next segment (the
behaviour's continuation; the issue allows it, and it needs no sampling in the critic's update).

**Collisions.** The expert data never collide, so a critic trained on them alone has never seen
what a collision costs. :func:`critic_data` therefore adds *perturbed* segments from the same
states (Gaussian noise on the expert's segment, a random straight joint sweep, or, for the
dual-arm model, carrying on at the last action's velocity) with their true return: each is rolled
out from the window's joint state, with the other arm following its own recorded motion, checked
with the world's continuous collision check, and scored with Ha et al.'s reward (+0.01 at the
target, +1 when every arm is there, -0.05 at the first contact, which ends the episode). A
perturbed segment that stays free is bootstrapped from the observation it reaches.

Training starts from the behaviour-cloned actor's weights (a fine-tune, within the cpu budget):
first the critic alone, then actor and critic together.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from torch import nn

from dgmap.data import dataset as ds
from dgmap.errors import DgmapError
from dgmap.io import checkout_relative
from dgmap.models.diffusion import DiffusionPolicy
from dgmap.models.windows import Windows, frames, split_streams
from dgmap.world import collision, kinematics, observation, ur5
from dgmap.world.ur5 import segment_states
from dgmap.world.env import REWARD_ALL_AT_TARGET, REWARD_AT_TARGET, REWARD_CONTACT, WorldConfig

PERTURBATIONS = ("noise", "sweep", "carry_on")
"""How :func:`critic_data` perturbs an expert segment: Gaussian noise on it, a random straight
joint sweep (one random direction for the whole segment), or the last action repeated (the arm
carrying on as it came; needs a previous action, else noise)."""


@dataclass(frozen=True)
class CriticConfig:
    hidden: tuple[int, ...] = (256, 256, 256)
    gamma: float = 0.99
    """Discount per 20 Hz step (a segment is discounted by gamma^H)."""
    geometry: bool = True
    """Give the critic the segment's clearances (:func:`clearances`) beside the observation and
    the segment. Without them an MLP has to learn the arms' geometry from the data, which a few
    thousand demonstrations do not teach (docs/ql.md)."""
    head: bool = True
    """With ``geometry``: add a small MLP on the clearances alone to each Q (docs/ql.md)."""


@dataclass(frozen=True)
class QLConfig:
    """One QL training run (of the single- or the dual-arm model)."""

    critic: CriticConfig = field(default_factory=CriticConfig)
    windows: int = 20000
    """Expert windows drawn for the critic's data (each with its perturbed copies)."""
    perturbed: int = 1
    """Perturbed segments per expert window."""
    noise: float = 0.5
    """Std of the Gaussian perturbation, in units of max_joint_step."""
    critic_steps: int = 2000
    """Critic-only updates before the actor joins."""
    steps: int = 500
    """Joint actor-critic updates."""
    batch_size: int = 256
    q_batch: int = 64
    """Rows of the batch whose segments are sampled with gradient for the actor's Q term."""
    eta: float = 1.0
    """Weight of the Q term against the BC loss (Wang et al.'s eta; the Q term is normalised by
    the batch's |Q|)."""
    denoise_steps: int = 4
    """DDIM steps of the actor's sample in the Q term (the planner's)."""
    actor_lr: float = 1e-4
    actor_warmup: int = 100
    """Joint updates over which the actor's learning rate rises linearly to ``actor_lr``. A fresh
    AdamW moves every weight by about lr x sign(gradient) on its first updates, all at once: at
    1e-4 without a warm-up, 4 updates of behaviour cloning alone (eta 0) turned the shipped
    single-arm model into one that no longer reached an easy 3-arm task (docs/ql.md)."""
    critic_lr: float = 3e-4
    tau: float = 0.005
    ema_decay: float = 0.99
    """Of the saved actor (0.999 would keep about 60% of the behaviour-cloned weights after 500
    steps)."""
    focus: float = 1.0
    """The BC term's weight on windows just after a lead-in (:class:`dgmap.models.train.TrainConfig`)."""
    focus_span: int = 16
    val_fraction: float = 0.05
    seed: int = 0

    def to_dict(self) -> dict:
        d = asdict(self)
        d["critic"]["hidden"] = list(d["critic"]["hidden"])
        return d


CLEARANCE_CLIP = (-0.05, 0.25)
"""Clearances (metres) are clipped to this range before the critic sees them (/ 0.1 m): beyond
a quarter metre the distance says nothing about a contact within the segment."""
_AXIS_POINTS = 3


def _capsule_points(q: torch.Tensor, base_pose: torch.Tensor | None = None) -> torch.Tensor:
    """``_AXIS_POINTS`` points evenly along every capsule's axis ``(..., C, P, 3)`` of
    configurations ``q`` ``(..., 6)``."""
    seg = kinematics.capsule_segments(kinematics.link_frames(q, base_pose))   # (..., C, 2, 3)
    w = torch.linspace(0.0, 1.0, _AXIS_POINTS, dtype=q.dtype, device=q.device)[:, None]
    return seg[..., 0:1, :] * (1 - w) + seg[..., 1:2, :] * w


def _distance(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Pairwise distances ``(..., M, K)`` of points ``(..., M, 3)`` and ``(..., K, 3)``, with a
    gradient everywhere (torch.cdist's is undefined at zero), through one matrix product: no
    ``(..., M, K, 3)`` difference tensor."""
    sq = (a * a).sum(-1)[..., :, None] + (b * b).sum(-1)[..., None, :] - 2 * a @ b.transpose(-1, -2)
    return sq.clamp_min(1e-10).sqrt()


def clearances(obs: torch.Tensor, segments: torch.Tensor, model_config, max_joint_step) -> torch.Tensor:
    """The ego arm's clearance at each state of its segments, differentiable in the segment:
    ``(B, H, 3)`` metres to the floor (z = 0 in its base frame: the kit's arms stand on it), to
    itself (:data:`dgmap.world.ur5.SELF_PAIRS`) and to the other arm (dual-arm observations; for
    the single-arm model that column is the clip's upper end).

    obs ``(B, cond_dim)`` in the kit's convention (its joint values and the other arm's base pose
    are read from it), segments ``(B, H, 6)`` radians. The ego's states are its joint values plus
    the clipped actions' running sum; the other arm goes on at its last step's joint velocity
    (its two frames). A capsule is reduced to points along its axis (3 on each: its ends and
    middle), so a clearance can be a few centimetres more than the checker's exact one: these are the critic's
    features, never a collision check."""
    w = observation.frame_width(model_config.layout)
    frames = obs.reshape(obs.shape[0], model_config.obs_frames, -1, w)      # (B, F, arms, W)
    ego = frames[:, -1, -1]
    step = torch.as_tensor(max_joint_step, dtype=segments.dtype, device=segments.device)
    q = ego[:, None, :6] + torch.cumsum(torch.maximum(torch.minimum(segments, step), -step), 1)
    pts = _capsule_points(q)                                                 # (B, H, C, P, 3)
    radii = torch.as_tensor(ur5.CAPSULE_RADII, dtype=obs.dtype, device=obs.device)
    ground = torch.as_tensor(ur5.GROUND_CAPSULES, device=obs.device)
    floor = (pts[..., ground, :, 2] - radii[ground, None]).flatten(-2).amin(-1)
    pairs = torch.as_tensor(ur5.SELF_PAIRS, device=obs.device)
    d = _distance(pts[..., pairs[:, 0], :, :], pts[..., pairs[:, 1], :, :]).flatten(-2).amin(-1)
    own = (d - radii[pairs[:, 0]] - radii[pairs[:, 1]]).amin(-1)
    hi = CLEARANCE_CLIP[1]
    if frames.shape[2] == 1:
        other = torch.full_like(floor, hi)
    else:
        now, before = frames[:, -1, 0], frames[:, -2, 0]
        k = torch.arange(1, segments.shape[1] + 1, dtype=obs.dtype, device=obs.device)[None, :, None]
        q_other = now[:, None, :6] + k * (now[:, None, :6] - before[:, None, :6])
        base = now[:, None, 50:57].expand(-1, segments.shape[1], -1)
        theirs = _capsule_points(q_other, base)
        r = radii[:, None].expand(-1, _AXIS_POINTS).reshape(-1)
        d = _distance(pts.flatten(-3, -2), theirs.flatten(-3, -2)) - r[:, None] - r[None, :]
        other = d.flatten(-2).amin(-1)
    return torch.stack([floor, own, other], -1).clamp(*CLEARANCE_CLIP)


class SegmentCritic(nn.Module):
    """Twin Q networks on (observation, action segment) with the actor's normalisers built in.

    obs ``(B, cond_dim)`` in the kit's convention, segments ``(B, H, 6)`` radians -> ``(q1, q2)``
    each ``(B,)``."""

    def __init__(self, policy: DiffusionPolicy, config: CriticConfig = CriticConfig()):
        super().__init__()
        mc = policy.config
        self.config, self.model_config = config, mc
        self.register_buffer("max_joint_step", policy.max_joint_step.detach().clone())
        self.register_buffer("obs_min", policy.obs_min.detach().clone())
        self.register_buffer("obs_max", policy.obs_max.detach().clone())
        width = mc.cond_dim + mc.horizon * mc.action_dim
        if config.geometry:
            width += 3 * mc.horizon + 3        # every state's clearances and the segment's least

        def mlp(d, hidden):
            layers = []
            for h in hidden:
                layers += [nn.Linear(d, h), nn.Mish()]
                d = h
            return nn.Sequential(*layers, nn.Linear(d, 1))

        self.q1, self.q2 = mlp(width, config.hidden), mlp(width, config.hidden)
        # and a small head on the clearances alone, added to each: what a contact costs depends
        # on them and on little else, and a head that sees only them learns it from few contacts
        # (docs/ql.md: held-out AUC 0.84 without it at 2000 updates, the head's row beside it)
        n = 3 * mc.horizon + 3
        self.c1, self.c2 = ((mlp(n, (64,)), mlp(n, (64,))) if config.geometry and config.head
                            else (None, None))

    def clearances(self, obs: torch.Tensor, segments: torch.Tensor) -> torch.Tensor:
        """:func:`clearances` of these rows ``(B, H, 3)``, what the critic sees beside them."""
        return clearances(obs, segments, self.model_config, self.max_joint_step)

    def _inputs(self, obs: torch.Tensor, segments: torch.Tensor,
                clear: torch.Tensor | None = None) -> torch.Tensor:
        extra = []
        if self.config.geometry:
            c = (self.clearances(obs, segments) if clear is None else clear) / 0.1
            extra = [c.flatten(1), c.amin(1)]
        if self.model_config.quat_convention != observation.CONVENTION:
            obs = observation.to_convention(obs, self.model_config.layout, self.model_config.quat_convention)
        span = self.obs_max - self.obs_min
        ok = span > 1e-6
        o = torch.where(ok, 2 * (obs - self.obs_min) / torch.where(ok, span, torch.ones_like(span)) - 1,
                        torch.zeros_like(obs)).clamp(-1.5, 1.5)
        a = (segments / self.max_joint_step).clamp(-1, 1).flatten(1)
        return torch.cat([o, a, *extra], -1)

    def forward(self, obs: torch.Tensor, segments: torch.Tensor,
                clear: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """``clear``: the rows' clearances when already known (:meth:`clearances`; fixed data
        need them once, not at every update)."""
        x = self._inputs(obs, segments, clear)
        q1, q2 = self.q1(x).squeeze(-1), self.q2(x).squeeze(-1)
        if self.c1 is None:
            return q1, q2
        c = x[:, -(3 * self.model_config.horizon + 3):]
        return q1 + self.c1(c).squeeze(-1), q2 + self.c2(c).squeeze(-1)

    def q_min(self, obs: torch.Tensor, segments: torch.Tensor,
              clear: torch.Tensor | None = None) -> torch.Tensor:
        return torch.minimum(*self(obs, segments, clear))

    @torch.no_grad()
    def score(self, obs: np.ndarray, segments: np.ndarray, clear: np.ndarray | None = None,
              chunk: int = 1024) -> np.ndarray:
        """min(Q1, Q2) ``(B,)`` of segments ``(B, H, 6)`` at observations ``(B, cond_dim)``, in
        chunks of ``chunk`` rows (``clear``: their clearances, when known)."""
        dev = self.obs_min.device

        def t(x, k):
            return None if x is None else torch.as_tensor(x[k:k + chunk], dtype=torch.float32, device=dev)

        out = [self.q_min(t(obs, k), t(segments, k), t(clear, k)) for k in range(0, len(obs), chunk)]
        return torch.cat(out).double().cpu().numpy() if out else np.zeros(0)


# ------------------------------------------------------------------------------------------------
# The critic's data


@dataclass
class CriticData:
    """Transitions for the critic: one row per (window, segment)."""

    obs: np.ndarray        # (M, cond_dim)
    segment: np.ndarray    # (M, H, 6)
    ret: np.ndarray        # (M,) discounted return of the segment's steps
    done: np.ndarray       # (M,) bool: the episode ended inside the segment (goal or contact)
    next_obs: np.ndarray   # (M, cond_dim) observation after the segment (zeros when done)
    next_segment: np.ndarray  # (M, H, 6) the data's segment from there
    kind: np.ndarray       # (M,) 0 expert, 1 perturbed and free, 2 perturbed and colliding
    clear: np.ndarray | None = None       # (M, H, 3) clearances of (obs, segment), once computed
    next_clear: np.ndarray | None = None  # (M, H, 3) of (next_obs, next_segment)

    def __len__(self) -> int:
        return len(self.ret)

    def subset(self, idx: np.ndarray) -> "CriticData":
        return CriticData(*(None if getattr(self, f) is None else getattr(self, f)[idx]
                            for f in self.__dataclass_fields__))

    def with_clearances(self, critic: "SegmentCritic", chunk: int = 2048) -> "CriticData":
        """This data with both clearance fields filled in for ``critic`` (a no-op for a critic
        without geometry)."""
        if not critic.config.geometry or self.clear is not None:
            return self
        dev = critic.obs_min.device

        def run(obs, seg):
            with torch.no_grad():
                return np.concatenate([critic.clearances(
                    torch.as_tensor(obs[k:k + chunk], device=dev),
                    torch.as_tensor(seg[k:k + chunk], device=dev)).cpu().numpy()
                    for k in range(0, len(obs), chunk)]).astype(np.float32)

        return replace(self, clear=run(self.obs, self.segment),
                       next_clear=run(self.next_obs, self.next_segment))


def _stream_context(data: ds.Dataset, windows: Windows):
    """Per window: its stream, the ego's and (dual data) the other arm's index in the stream's task."""
    ends = data.meta["episode_ends"]
    stream = np.searchsorted(ends, windows.t, side="right")
    ego = data.meta["ego"][stream].astype(int)
    return stream, ego, 1 - ego


def _discounted(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """Sum over the last axis of rewards ``(..., H)`` discounted by gamma^k."""
    return (rewards * gamma ** np.arange(rewards.shape[-1])).sum(-1)


def segment_reward(paths: np.ndarray, base_poses: np.ndarray, targets: np.ndarray,
                   world: WorldConfig = WorldConfig()) -> tuple[np.ndarray, bool, bool]:
    """Ha et al.'s reward of the first arm, step by step, while arms move through ``paths``
    ``(A, H + 1, 6)`` (their start first) at ``base_poses`` ``(A, 7)`` towards ``targets``
    ``(A, 7)``: +0.01 at its target, +1 when every arm is at its target (which ends the
    episode), -0.05 at the first contact of any kind, states and motions between them (which ends
    it too); zero after the end. Returns (rewards ``(H,)``, whether the episode ended, whether it
    ended in a contact)."""
    h = paths.shape[1] - 1
    hit = collision.first_motion_collision(paths, base_poses, world.margin)
    ee = kinematics.ee_pose(np.swapaxes(paths[:, 1:], 0, 1), base_poses)           # (H, A, 7)
    pos = np.linalg.norm(ee[..., :3] - targets[:, :3], axis=-1)
    rot = kinematics.rotation_distance(ee[..., 3:], targets[:, 3:])
    at = (pos <= world.pos_tolerance) & (rot <= world.rot_tolerance)                # (H, A)
    everyone = at.all(1)
    r = REWARD_AT_TARGET * at[:, 0] + REWARD_ALL_AT_TARGET * everyone
    reach = int(np.argmax(everyone)) if everyone.any() else h
    contact = hit.step if hit is not None and hit.step < h else h
    if contact <= reach and contact < h:
        r[contact] = REWARD_CONTACT
        r[contact + 1:] = 0.0
        return r, True, True
    if reach < h:
        r[reach + 1:] = 0.0
        return r, True, False
    return r, False, False


def critic_data(data: ds.Dataset, windows: Windows, count: int, config: QLConfig,
                world: WorldConfig = WorldConfig(), progress: bool = False) -> CriticData:
    """``count`` expert windows of ``windows`` (drawn with ``config.seed``) and
    ``config.perturbed`` perturbed segments for each, as :class:`CriticData` (module docstring).

    The joint state of a window is the first six numbers of its observation; the other arm's
    motion meanwhile is its recorded one (its stream holds still after its end)."""
    mc = windows.config
    h, gamma, step = mc.horizon, config.critic.gamma, world.max_joint_step
    rng = np.random.default_rng(config.seed)
    idx = rng.choice(len(windows), min(count, len(windows)), replace=False)
    t, first, end = windows.t[idx], windows.first[idx], windows.end[idx]
    obs = observation.to_convention(windows.obs(idx), mc.layout)
    seg = windows.actions(idx)
    steps = t[:, None] + np.arange(h)
    inside = steps < end[:, None]
    reward = np.where(inside, data.data["reward"][np.minimum(steps, end[:, None] - 1)], 0.0)
    done = t + h >= end
    nxt = np.minimum(t + h, end - 1)
    # the data's observation and segment at t + H (unused where done)
    hist = [np.maximum(nxt - k, first) for k in range(mc.obs_frames - 1, -1, -1)]
    fr = frames(data, mc)
    next_obs = observation.to_convention(np.concatenate([fr[k] for k in hist], -1), mc.layout)
    nsteps = nxt[:, None] + np.arange(h)
    next_seg = np.where((nsteps < end[:, None])[..., None],
                        data.data["action"][np.minimum(nsteps, end[:, None] - 1)], 0.0)
    rows = [dict(obs=obs, segment=seg, ret=_discounted(reward, gamma), done=done,
                 next_obs=np.where(done[:, None], 0.0, next_obs), next_segment=next_seg,
                 kind=np.zeros(len(idx), np.int8))]

    stream, ego, other = _stream_context(data, windows)
    stream, ego, other = stream[idx], ego[idx], other[idx]
    meta = data.meta
    q_now = data.data["obs"][t, :6].astype(np.float64)
    q_other = None
    if mc.model == "dual":
        o_steps = np.minimum(t[:, None] + np.arange(h + 1), end[:, None] - 1)
        q_other = data.data["others_obs"][o_steps, 0, :6].astype(np.float64)     # (M, H+1, 6)
    prev = np.where((t > first)[:, None], data.data["action"][np.maximum(t - 1, 0)], np.nan)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=config.perturbed * len(idx), desc=f"critic data {mc.model}", unit="seg",
                   mininterval=2)
    for rep in range(config.perturbed):
        kinds = rng.choice(len(PERTURBATIONS) if mc.model == "dual" else 2, len(idx))
        pert = np.empty_like(seg)
        for m in range(len(idx)):
            k = PERTURBATIONS[kinds[m]]
            if k == "carry_on" and not np.isnan(prev[m]).any():
                pert[m] = prev[m]
            elif k == "sweep":
                pert[m] = rng.uniform(-1, 1, 6) * step
            else:
                pert[m] = seg[m] + rng.normal(0, config.noise * step, seg[m].shape)
        pert = np.clip(pert, -step, step).astype(np.float32)
        out = {k: np.empty_like(v) for k, v in rows[0].items()}
        out["segment"] = pert
        out["next_segment"] = next_seg
        for m in range(len(idx)):
            e = stream[m]
            arms = [ego[m]] if q_other is None else [ego[m], other[m]]
            base = meta["base_poses"][e, arms].astype(np.float64)
            target = meta["target_eff_poses"][e, arms].astype(np.float64)
            goal = meta["goal_config"][e, arms].astype(np.float64)
            path = np.concatenate([q_now[m][None],
                                   segment_states(q_now[m], pert[m].astype(np.float64), step)])
            paths = path[None] if q_other is None else np.stack([path, q_other[m]])
            r, done_m, hit_first = segment_reward(paths, base, target, world)
            out["ret"][m] = _discounted(r, gamma)
            out["done"][m] = done_m
            out["kind"][m] = 2 if hit_first else 1
            if done_m:
                out["next_obs"][m] = 0.0
            else:
                own = observation.arm_observation(path[-mc.obs_frames:], base[0], target[0],
                                                  q_goal=goal[0], layout=mc.layout)
                if q_other is None:
                    out["next_obs"][m] = own.reshape(-1)
                else:
                    theirs = observation.arm_observation(q_other[m, -mc.obs_frames:], base[1],
                                                         target[1], frame_pose=base[0],
                                                         q_goal=goal[1], layout=mc.layout)
                    out["next_obs"][m] = np.concatenate([theirs, own], -1).reshape(-1)
            if bar is not None:
                bar.update(1)
        out["obs"] = obs
        rows.append(out)
    if bar is not None:
        bar.close()
    cat = {k: np.concatenate([r[k] for r in rows]) for k in rows[0]}
    return CriticData(obs=cat["obs"].astype(np.float32), segment=cat["segment"].astype(np.float32),
                      ret=cat["ret"].astype(np.float32), done=cat["done"].astype(bool),
                      next_obs=cat["next_obs"].astype(np.float32),
                      next_segment=cat["next_segment"].astype(np.float32), kind=cat["kind"])


# ------------------------------------------------------------------------------------------------
# Training


def critic_loss(critic: SegmentCritic, target: SegmentCritic, batch: dict, gamma_h: float) -> torch.Tensor:
    """The TD loss of both heads on one batch (tensors of :class:`CriticData`'s fields)."""
    with torch.no_grad():
        nxt = target.q_min(batch["next_obs"], batch["next_segment"], batch.get("next_clear"))
        y = batch["ret"] + gamma_h * (~batch["done"]).float() * nxt
    q1, q2 = critic(batch["obs"], batch["segment"], batch.get("clear"))
    return nn.functional.mse_loss(q1, y) + nn.functional.mse_loss(q2, y)


def ranking(critic: SegmentCritic, data: CriticData) -> dict:
    """How the critic ranks held-out segments: the chance that a colliding segment scores below a
    free one of the same state kind (AUC over all pairs of perturbed-colliding vs free: expert
    and perturbed-free), and the mean score of each kind."""
    score = critic.score(data.obs, data.segment, data.clear if critic.config.geometry else None)
    bad, good = score[data.kind == 2], score[data.kind != 2]
    out = {"mean_expert": float(score[data.kind == 0].mean()) if (data.kind == 0).any() else math.nan,
           "mean_free_perturbed": float(score[data.kind == 1].mean()) if (data.kind == 1).any() else math.nan,
           "mean_colliding": float(bad.mean()) if len(bad) else math.nan,
           "colliding": int(len(bad)), "free": int(len(good))}
    if len(bad) and len(good):
        order = np.sort(good)
        below = np.searchsorted(order, bad, side="right")     # free segments scoring <= each bad one
        out["auc"] = float(1.0 - below.mean() / len(good))
    return out


class CriticFit:
    """The critic's TD updates on a :class:`CriticData` set: Adam on both heads, the target
    critic Polyak-averaged after every update (``tau``)."""

    def __init__(self, critic: SegmentCritic, data: CriticData, lr: float = 3e-4, tau: float = 0.005,
                 batch_size: int = 256, seed: int = 0):
        self.critic, self.data, self.tau, self.batch_size = critic, data.with_clearances(critic), tau, batch_size
        self.target = _copy_of(critic)
        self.opt = torch.optim.Adam(critic.parameters(), lr=lr)
        self.rng = np.random.default_rng(seed)
        self.gamma_h = critic.config.gamma ** critic.model_config.horizon
        self.dev = next(critic.parameters()).device

    def step(self) -> float:
        """One update on a random batch; its TD loss."""
        batch = _tensors(self.data, self.rng.integers(0, len(self.data), self.batch_size), self.dev)
        loss = critic_loss(self.critic, self.target, batch, self.gamma_h)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        with torch.no_grad():
            for p, pt in zip(self.critic.parameters(), self.target.parameters()):
                pt.mul_(1 - self.tau).add_(p, alpha=self.tau)
        return loss.item()


def _copy_of(critic: SegmentCritic) -> SegmentCritic:
    import copy

    target = copy.deepcopy(critic)
    for p in target.parameters():
        p.requires_grad_(False)
    return target


def _tensors(d: CriticData, idx: np.ndarray, dev) -> dict:
    return {f: torch.from_numpy(np.ascontiguousarray(getattr(d, f)[idx])).to(dev)
            for f in ("obs", "segment", "ret", "done", "next_obs", "next_segment", "clear", "next_clear")
            if getattr(d, f) is not None}


def sample_with_grad(policy: DiffusionPolicy, obs: torch.Tensor, steps: int,
                     generator: torch.Generator | None = None) -> torch.Tensor:
    """DDIM samples ``(B, H, 6)`` (radians) whose gradient flows back into the network: the
    actor's side of the Q term."""
    scheduler = policy.ddim_scheduler   # the planner's sampler; no new schedulers per update
    scheduler.set_timesteps(steps)
    cond = policy.normalise_obs(obs)
    x = torch.randn((obs.shape[0], policy.config.horizon, policy.config.action_dim),
                    generator=generator, device=obs.device)
    for k in scheduler.timesteps:
        eps = policy.net(x, k.to(obs.device).expand(obs.shape[0]), cond)
        x = scheduler.step(eps, k, x).prev_sample
    return x.clamp(-1, 1) * policy.max_joint_step


def train_ql(data_path: str | Path, init: str | Path, out: str | Path, config: QLConfig = QLConfig(),
             progress=True, world: WorldConfig = WorldConfig()) -> dict:
    """Fine-tune the behaviour-cloned model at ``init`` into its QL version on the dataset at
    ``data_path``; writes the actor to ``out`` (a checkpoint like any other, sampled the same
    way) and its critic beside it (:func:`critic_path`), and ``out``.history.json. Returns the
    history: critic TD losses, actor BC and Q losses, and the critic's ranking of held-out
    perturbed segments before and after training (:func:`ranking`)."""
    from dgmap.models.train import (WindowDraws, ema_of, load_checkpoint, save_checkpoint,
                                    window_observations)

    torch.manual_seed(config.seed)
    actor = load_checkpoint(init)
    actor.train()
    mc = actor.config
    say = print if progress else (lambda *a, **k: None)
    t0 = time.perf_counter()
    windows, train_set, val_set = critic_sets(data_path, mc, config, world, progress is True)
    say(f"critic data: {len(train_set)} rows ({(train_set.kind == 2).mean():.0%} colliding), "
        f"{time.perf_counter() - t0:.0f} s; held out {len(val_set)}")
    dev = next(actor.parameters()).device
    critic = SegmentCritic(actor, config.critic).to(dev)
    fit = CriticFit(critic, train_set, config.critic_lr, config.tau, config.batch_size, config.seed)
    a_opt = torch.optim.AdamW(actor.net.parameters(), lr=config.actor_lr, weight_decay=1e-6)
    a_sched = torch.optim.lr_scheduler.LambdaLR(
        a_opt, lambda k: min(1.0, (k + 1) / max(1, config.actor_warmup)))
    # a fixed decay, no warm-up: the average starts from the behaviour-cloned weights, not noise
    ema = ema_of(actor, config.ema_decay)
    draws = WindowDraws(windows, config)   # the BC term's batches, focused like the training's
    g = torch.Generator(device=dev).manual_seed(config.seed)
    history = {"config": config.to_dict(), "critic_rows": len(train_set),
               "colliding_share": float((train_set.kind == 2).mean()),
               "ranking_before": ranking(critic, val_set), "critic_loss": [], "bc_loss": [],
               "q_loss": []}
    total = config.critic_steps + config.steps
    bar = None
    report = progress if callable(progress) else None
    if progress is True:
        from tqdm import tqdm

        bar = tqdm(total=total, desc=f"train {mc.model}-ql", unit="step")

    for step in range(total):
        history["critic_loss"].append(fit.step())
        if step >= config.critic_steps:
            idx = draws.next()
            obs = torch.from_numpy(window_observations(windows, idx)).to(dev)
            act = torch.from_numpy(windows.actions(idx)).to(dev)
            bc = actor.compute_loss(obs, act)
            sub = obs[:config.q_batch]
            new = sample_with_grad(actor, sub, config.denoise_steps, g)
            q_new = critic.q_min(sub, new)
            with torch.no_grad():
                scale = critic.q_min(sub, act[:config.q_batch]).abs().mean().clamp_min(1e-3)
            q_loss = -q_new.mean() / scale
            loss = bc + config.eta * q_loss
            a_opt.zero_grad(set_to_none=True)
            critic.zero_grad(set_to_none=True)
            loss.backward()
            a_opt.step()
            a_sched.step()
            ema.update_parameters(actor)
            history["bc_loss"].append(bc.item())
            history["q_loss"].append(q_loss.item())
        if bar is not None:
            bar.update(1)
            if step % 20 == 0:
                bar.set_postfix(critic=f"{np.mean(history['critic_loss'][-50:]):.4f}")
        if report is not None and ((step + 1) % 25 == 0 or step + 1 == total):
            report(step + 1, total, float(np.mean(history["critic_loss"][-50:])))
    if bar is not None:
        bar.close()
    critic.eval()
    history["ranking_after"] = ranking(critic, val_set)
    history["seconds"] = time.perf_counter() - t0
    say("held-out ranking:", json.dumps(history["ranking_after"]))
    save_checkpoint(out, ema.module, data_path=data_path, half=True,
                    extra={"ql": config.to_dict(), "init": checkout_relative(init)})
    save_critic(critic_path(out), critic)
    Path(f"{out}.history.json").write_text(json.dumps(history))
    return history


def critic_sets(data_path: str | Path, model_config, config: QLConfig,
                world: WorldConfig = WorldConfig(), progress: bool = False):
    """The training windows and the critic's rows of a QL run: (windows, training rows, held-out
    rows), the held-out ones from demonstrations the training never sees."""
    data = ds.load_dataset(data_path, require=("obs", "action", "expert", "reward"))
    train_streams, val_streams = split_streams(data, config.val_fraction, config.seed)
    windows = Windows(data, model_config, train_streams)
    if len(val_streams) == 0:
        raise DgmapError(f"{data_path}: too few demonstrations for a held-out critic set")
    val_windows = Windows(data, model_config, val_streams)
    train_set = critic_data(data, windows, config.windows, config, world, progress=progress)
    val_set = critic_data(data, val_windows, max(200, config.windows // 10),
                          replace(config, seed=config.seed + 1), world)
    return windows, train_set, val_set


def train_critic(data_path: str | Path, actor_path: str | Path, out: str | Path,
                 config: QLConfig = QLConfig(), progress=True,
                 world: WorldConfig = WorldConfig()) -> dict:
    """A critic alone, trained as :func:`train_ql` trains its critic (the same rows, batches,
    learning rate and ``critic_steps + steps`` TD updates; its loss does not depend on the actor),
    for the actor at ``actor_path``; written to ``out`` with ``out``.history.json. With
    ``config.critic.geometry`` off this is the control critic of docs/ql.md: the same network
    without the clearance features, to tell what TD learning adds to what the geometry says."""
    from dgmap.models.train import load_checkpoint

    torch.manual_seed(config.seed)
    actor = load_checkpoint(actor_path)
    t0 = time.perf_counter()
    _, train_set, val_set = critic_sets(data_path, actor.config, config, world, progress is True)
    critic = SegmentCritic(actor, config.critic)
    fit = CriticFit(critic, train_set, config.critic_lr, config.tau, config.batch_size, config.seed)
    history = {"config": config.to_dict(), "actor": checkout_relative(actor_path), "critic_rows": len(train_set),
               "colliding_share": float((train_set.kind == 2).mean()),
               "ranking_before": ranking(critic, val_set), "critic_loss": []}
    total = config.critic_steps + config.steps
    steps = range(total)
    if progress is True:
        from tqdm import tqdm

        steps = tqdm(steps, desc=f"critic of {actor.config.model}", unit="step")
    for _ in steps:
        history["critic_loss"].append(fit.step())
    critic.eval()
    history["ranking_after"] = ranking(critic, val_set)
    history["seconds"] = time.perf_counter() - t0
    save_critic(out, critic)
    Path(f"{out}.history.json").write_text(json.dumps(history))
    return history


# ------------------------------------------------------------------------------------------------
# Critic checkpoints


def critic_path(actor_path: str | Path) -> Path:
    """Where the critic of the QL actor at ``actor_path`` lives: ``<stem>-critic.safetensors``."""
    p = Path(actor_path)
    return p.with_name(f"{p.stem}-critic{p.suffix}")


def save_critic(path: str | Path, critic: SegmentCritic) -> Path:
    from dgmap.models.train import write_safetensors

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().contiguous() for k, v in critic.state_dict().items()}
    meta = {"dgmap_critic": "1", "critic": json.dumps(asdict(critic.config)),
            "model": json.dumps(critic.model_config.to_dict())}
    return write_safetensors(path, state, meta)


def load_critic(path: str | Path, actor: DiffusionPolicy) -> SegmentCritic:
    """The critic at ``path``, for ``actor`` (its model config must match the critic's)."""
    from dgmap.models.train import CheckpointError, read_safetensors

    path = Path(path)
    state, meta = read_safetensors(path, "critic (a QL model's critic sits beside its actor)")
    if meta.get("dgmap_critic") != "1":
        raise CheckpointError(f"{path}: not a dgmap critic")
    cfg = json.loads(meta["critic"])
    model = json.loads(meta["model"])
    if model["model"] != actor.config.model or model["layout"] != actor.config.layout:
        raise CheckpointError(f"{path}: a critic of a {model['model']!r} model ({model['layout']} "
                              f"layout), not of this {actor.config.model!r} one")
    critic = SegmentCritic(actor, CriticConfig(tuple(cfg["hidden"]), cfg["gamma"],
                                               cfg.get("geometry", False), cfg.get("head", False)))
    critic.load_state_dict(state)
    return critic.eval()
