"""DG-MAP in a receding-horizon loop: sample, search, execute t*, observe, repeat.

Per replanning call: every arm's B candidates come from the single-arm model in ONE batched call
(N x B rows), plus a zero "hold" plan per arm (an arm at its target can stay, and can still be
moved out of another arm's way: the search chooses). Samples that hit the arm itself or the
floor are dropped before the search: they start in the root's conflict sets, so no node uses
them (the hold plan always stays; an arm whose every sample is dropped keeps its hold plan, or,
without one, the sample whose first contact comes latest). Repair asks the dual-arm model for B
new plans of the ego arm, conditioned on the pair's observation. The search returns a plan per
arm and t*; the world executes t* steps (all T_p when the plan is collision-free).

A predicted collision is never executed: when the plan collides at its first action (t* = 0),
the arms of that contact hold (their zero plan, made on the spot when the candidates have none),
and so do the arms of each further first-step contact, until the first action is collision-free;
that one step is executed. Only when arms that already hold are in contact (the current state
itself collides, within the search's margin, so holding everything would too) does the search's
plan go ahead for one step: holding would never leave that contact.
"""

from __future__ import annotations

import os
import time
import zlib
from contextlib import contextmanager
from dataclasses import dataclass, field, replace

import numpy as np
import torch

from dgmap.data.expert import BiRRTConfig, JointSpace, birrt, path_to_actions
from dgmap.models.diffusion import ENGINES, SAMPLERS
from dgmap.world import collision, kinematics, ur5
from dgmap.world.env import CONTROL_HZ, World, WorldConfig
from dgmap.planner.search import Candidates, RepairFn, SearchConfig, SearchResult, dg_search
from dgmap.world.tasks import Task


PROPOSALS = ("diffusion", "student")


@dataclass(frozen=True)
class PlannerConfig:
    samples: int = 5
    """B: candidates per arm from the single-arm model, and per Repair from the dual-arm one
    (5 with DDIM-4: on the cpu benchmark's 612 tasks no arm count lost success against 10 with
    DDIM-10, at a fifth of the sampling per call; README, "Planning latency")."""
    sampler: str = "ddim"
    denoise_steps: int = 4
    proposals: str = "student"
    """Which single-arm model the kit's loaders (:func:`dgmap.experiments.benchmark.make_planner`)
    give the planner: 'student' (the single-arm model's one-step student,
    :mod:`dgmap.models.distil`, checkpoint ``single-1step_<profile>``: one network pass per
    candidate instead of ``denoise_steps``; on the cpu benchmark's 612 tasks it solved the same
    tasks as DDIM-4, none more and none fewer, at 2.5x less time per 8-arm call: docs/speed.md)
    or 'diffusion' (the single-arm diffusion model itself, by ``sampler`` in ``denoise_steps``).
    The planner samples whatever model it is given; a one-step model ignores ``sampler`` and
    ``denoise_steps``, which still set the dual-arm model's sampling in Repair."""
    repair_proposals: str = "diffusion"
    """Which dual-arm model the kit's loaders give Repair: 'diffusion' (the dual-arm model by
    ``sampler`` in ``denoise_steps``) or 'student' (its one-step student, checkpoint
    ``dual-1step_<profile>``: docs/moving.md, "The dual-arm student for Repair, judged
    again"; not shipped: distil one as that section says)."""
    hold_plan: bool = True
    deadlock_breaker: bool = True
    """An arm short of its target that held in the previous call may not hold again unless
    nothing collision-free exists without it (docs/planner.md, "The deadlock breaker")."""
    escape: bool = True
    """An arm short of its target whose every sample hits itself or the floor gets one more
    candidate: the first T_p steps of a single-arm BiRRT to its goal configuration (self and
    floor checked continuously). Without it such an arm holds, call after call: the model keeps
    proposing the same contact (docs/planner.md, "The solo escape")."""
    escape_iters: int = 1000
    """BiRRT extensions of one escape before it gives up (the arm then holds)."""
    goal_line: bool = False
    """One more candidate per arm short of its target: the straight joint-space line to its
    goal configuration at the world's full joint speed (stopping there), checked and costed as
    the samples are. Off in the paper's method; on moving targets the model's plans, trained to
    slow down into a standing target, trail a moving one by centimetres, and the line keeps up
    (docs/moving.md, "The goal line")."""
    pair_escape: int = 0
    """0: off. k: a standoff (the root's first contact, call after call, between an arm short of
    its target and one parked at its own) gets one more candidate for both arms from its k-th
    call in a row on: the first T_p steps of a BiRRT in the pair's joint space to both goals,
    which the root takes (the parked arm may step aside and come back), and the path's next
    T_p steps in the calls after while both arms stand on it. Neither Repair nor the deadlock breaker
    moves a parked arm: on crowded layouts such standoffs were 18 of DG-MAP's 21 failures
    (docs/planner.md, "The pair escape"). Off by default until the kit's models are regenerated."""
    lead_target: bool = False
    """Aim at where each target is going: from the goal configurations seen at the last two
    calls (and the steps they belong to, :attr:`World.shown_step`), the goal moved on by its
    velocity for the steps since its moment plus the steps between calls (when the next plan
    takes over); the observations, the cost and the goal line read the led goal and its target
    pose. A goal that moved faster than an arm can (a jump, as pick-and-place's phases make) is
    not led. Off in the paper's method: its targets stand still (docs/moving.md, "Leading the
    target")."""
    execute: str = "plan"
    """'plan': a collision-free plan is executed whole, a colliding one up to its first contact;
    't_star': Algorithm 1 as written, t* = the earliest conflict step met anywhere in the search,
    even when the plan returned is collision-free (at least one step)."""
    search: SearchConfig = field(default_factory=SearchConfig)
    per_arm: bool = False
    """Sample the arms one after another (the released code's way) instead of in one batch."""
    checker: str = "compiled"
    """'compiled' (the numba capsule kernels) or 'pybullet' (pair by pair, the released way)."""
    engine: str = "fast"
    """How the network is evaluated: 'fast' (:mod:`dgmap.models.engine`) or 'eager' (the
    module as Diffusion Policy writes it, the released way); equal within float32 rounding."""
    threads: int | None = None
    """torch threads while this planner samples, set for each call and restored after it. None:
    ``OMP_NUM_THREADS`` when set (the benchmark's workers run with 1), else every core this
    process may use. Two threads on an idle 2-core machine sample 1.4x faster than one; beside
    another busy process they are slower than one (``python bench/engines.py --busy 1``)."""
    ql_pool: int = 0
    """With critics (the DiffusionQL models, :mod:`dgmap.models.ql`): samples drawn per arm and
    per Repair request, of which the critic's best ``samples`` (by min(Q1, Q2)) become the
    candidates; 0: no critic, the samples are the candidates (the paper draws 50 and keeps 10)."""
    repair_model: str = "dual"
    """Where Repair's B new plans of the ego come from: 'dual' (the paper: the dual-arm model on
    the pair's observation) or 'single' (the control that switches the paper's second model off:
    the single-arm model on the ego's own observation, everything else unchanged)."""
    seed: int = 0

    def __post_init__(self):
        if self.proposals not in PROPOSALS:
            raise ValueError(f"unknown proposals {self.proposals!r}: expected one of {PROPOSALS}")
        if self.repair_proposals not in PROPOSALS:
            raise ValueError(f"unknown repair_proposals {self.repair_proposals!r}: expected one of {PROPOSALS}")
        if self.repair_model not in ("dual", "single"):
            raise ValueError(f"unknown repair_model {self.repair_model!r}: expected 'dual' or 'single'")
        if self.ql_pool and self.ql_pool < self.samples:
            raise ValueError(f"ql_pool must be 0 or at least samples ({self.samples}), got {self.ql_pool}")
        if self.samples < 1 or self.denoise_steps < 1:
            raise ValueError(f"samples and denoise_steps must be at least 1, got "
                             f"{self.samples} and {self.denoise_steps}")
        if self.sampler not in SAMPLERS:
            raise ValueError(f"unknown sampler {self.sampler!r}: expected one of {SAMPLERS}")
        if self.engine not in ENGINES:
            raise ValueError(f"unknown engine {self.engine!r}: expected one of {ENGINES}")
        if self.pair_escape < 0:
            raise ValueError(f"pair_escape must be 0 (off) or a number of calls, got {self.pair_escape}")
        if self.threads is not None and self.threads < 1:
            raise ValueError(f"threads must be at least 1, got {self.threads}")
        if self.execute not in ("plan", "t_star"):
            raise ValueError(f"unknown execute {self.execute!r}: expected 'plan' or 't_star'")


REFERENCE = PlannerConfig(samples=10, sampler="ddpm", denoise_steps=100, per_arm=True,
                          checker="pybullet", engine="eager", proposals="diffusion")
"""The released code's way of planning with the same networks: DDPM 100, arms sampled one
after another, PyBullet checks pair by pair. For the latency comparison (bench/planning.py)."""


def sample_segments(policy, obs: np.ndarray, config: PlannerConfig,
                    generator: torch.Generator) -> np.ndarray:
    """Segments ``(M, T_p, 6)`` from ``policy`` for observations ``(M, W)``: ``config``'s sampler
    and denoising steps, drawn from ``generator``."""
    obs = torch.as_tensor(obs, dtype=torch.float32)
    with torch_threads(config.threads or default_threads()):
        return policy.sample(obs, sampler=config.sampler, steps=config.denoise_steps,
                             generator=generator, engine=config.engine).double().numpy()


def default_threads() -> int:
    """``OMP_NUM_THREADS`` when set, else the number of cores this process may run on."""
    try:
        return max(1, int(os.environ.get("OMP_NUM_THREADS", "")))
    except ValueError:
        return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


@contextmanager
def torch_threads(n: int):
    """torch with ``n`` threads inside the block, its previous count restored after it."""
    before = torch.get_num_threads()
    if n != before:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        if n != before:
            torch.set_num_threads(before)


@dataclass
class CallRecord:
    """Statistics of one replanning call."""

    step: int
    seconds: float
    safe_steps: int
    collision_free: bool
    reason: str
    sample_seconds: float = 0.0
    """The single-arm model's candidates (observations excluded)."""
    search_seconds: float = 0.0
    """Bookkeeping: the rest of the call (candidates' states and costs, nodes, the heap)."""
    repair_seconds: float = 0.0
    """The dual-arm model's Repair samples (observations excluded)."""
    check_seconds: float = 0.0
    """Collision checks: the samples' self/floor checks and FindFirstCollision."""
    observe_seconds: float = 0.0
    """Building the models' observations (single and pairs)."""
    escape_seconds: float = 0.0
    """The escapes' BiRRTs: solo (``PlannerConfig.escape``) and pair (``pair_escape``)."""
    expanded: int = 0
    """Nodes expanded by the call's search (the root included: it is expanded to learn that
    it is free, so this is at least 1 for every DG-MAP call)."""
    repairs: int = 0
    root_conflict: bool = False
    """The call's root plan (every arm's cheapest kept sample) has a contact between two arms,
    at the search's margin: the call had a conflict to resolve. ``expanded`` cannot tell this
    (a collision-free root is expanded too)."""
    checks: int = 0
    cache_hits: int = 0
    held: str = ""
    """The arms (e.g. '0,2') made to hold for this call's one step because the search's plan
    collided at its first action; '' when none. A string, so that the per-call arrays of a
    benchmark's trajectory files stay flat."""
    escapes: int = 0
    """Arms that got a solo escape in this call (``PlannerConfig.escape``)."""
    pair_escapes: int = 0
    """Standoffs given a pair escape in this call (``PlannerConfig.pair_escape``): 0 or 1."""
    in_collision: bool = False
    """Arms holding at the current state are in contact (within the search's margin): every
    plan collides at once, so the search's plan went ahead for one step."""


@dataclass
class LastCall:
    """What the latest ``plan`` call saw and chose, for notebooks and recordings."""

    candidates: Candidates
    root: tuple[int, ...]
    root_hit: collision.Collision | None
    """The first conflict of the root node (every arm's best solo-free sample), or None."""
    result: SearchResult


@dataclass
class _Root:
    """The root of a call's search and what it was built from."""

    plans: tuple[int, ...]
    """Each arm's plan at the root: its cheapest kept sample (its hold plan when none is kept)."""
    pruned: dict[int, set]
    """Per arm, the samples dropped for hitting the arm itself or the floor (in the root's K)."""
    hold: dict[int, int]
    """Per arm, the index of its zero plan (arms without one are absent until one is made)."""
    escaped: tuple[int, ...]
    """The arms whose one kept candidate is their solo escape."""


class DGMAP:
    """The planner: ``plan(world)`` -> (actions ``(N, T_p, 6)``, steps to execute, record)."""

    def __init__(self, single, dual, config: PlannerConfig = PlannerConfig(), critics: dict | None = None):
        """``critics``: ``{"single": critic, "dual": critic}`` (:class:`dgmap.models.ql.SegmentCritic`)
        of QL models, which rank ``config.ql_pool`` samples and keep the best ``config.samples``."""
        if single.config.model != "single" or (dual is not None and dual.config.model != "dual"):
            raise ValueError("DGMAP needs a single-arm model and a dual-arm model (or None)")
        critics = critics or {}
        if critics and not config.ql_pool:
            raise ValueError("critics rank a pool of samples: set PlannerConfig.ql_pool")
        if config.ql_pool and "single" not in critics:
            raise ValueError("PlannerConfig.ql_pool needs the critics of the QL models")
        self.single, self.dual, self.config, self.critics = single, dual, config, critics
        self.generator = torch.Generator().manual_seed(config.seed)
        self.last: LastCall | None = None
        self._held: set[int] = set()
        self._standoff: tuple[tuple[int, int], int] | None = None
        self._pair_path: tuple[tuple[int, int], np.ndarray, np.ndarray] | None = None
        """The pair escape being followed: (arms, the path's states (T + 1, 2, 6), its actions)."""
        self._last_step = -1
        self._call_step = -1
        self._end_q: np.ndarray | None = None
        self._seen: tuple[int, np.ndarray, int] | None = None
        """The last call's (targets' step, goal configurations, state's step): ``lead_target``."""
        self._times: dict[str, float] = {}

    def reset(self, seed: int) -> None:
        """Reseed before an episode, so that its result does not depend on what ran before."""
        self.generator.manual_seed(int(seed) ^ self.config.seed)
        self._held, self._last_step, self._call_step, self._end_q = set(), -1, -1, None
        self._seen = None
        self._standoff, self._pair_path = None, None

    def sample(self, policy, obs: np.ndarray) -> np.ndarray:
        """Segments ``(M, T_p, 6)`` (delta actions, radians) from ``policy`` (the single- or the
        dual-arm model) for observations ``(M, W)``, with this planner's sampler and generator."""
        return sample_segments(policy, obs, self.config, self.generator)

    def plan(self, world: World, fixed: dict[int, np.ndarray] | None = None
             ) -> tuple[np.ndarray, int, CallRecord]:
        """:meth:`_plan`, towards the led goals with ``lead_target``."""
        if not self.config.lead_target:
            return self._plan(world, fixed)
        goal, targets = world.goal_config, world.targets
        led = self.led_goal(world)
        self._seen = (world.shown_step, goal.copy(), world.steps)
        if led is None:
            return self._plan(world, fixed)
        world.goal_config, world.targets = led, kinematics.ee_pose(led, world.base_poses)
        try:
            return self._plan(world, fixed)
        finally:
            world.goal_config, world.targets = goal, targets

    def led_goal(self, world: World) -> np.ndarray | None:
        """The goal configurations moved on by their velocity between the last call's and this
        one's (None: no earlier call, no motion, or a jump)."""
        if self._seen is None or world.shown_step <= self._seen[0] or world.steps <= self._seen[2]:
            return None
        step, goal, at = self._seen
        velocity = (world.goal_config - goal) / (world.shown_step - step)
        if not np.any(velocity) or np.abs(velocity).max() > world.config.max_joint_step:
            return None
        ahead = (world.steps - world.shown_step) + (world.steps - at)
        return np.clip(world.goal_config + velocity * ahead, -ur5.JOINT_LIMITS, ur5.JOINT_LIMITS)

    def _plan(self, world: World, fixed: dict[int, np.ndarray] | None = None
              ) -> tuple[np.ndarray, int, CallRecord]:
        """One replanning call from the world's current state. ``fixed``: arms whose next
        segment is given ``(T_p, 6)`` (a scripted phase of pick-and-place): it is their only
        candidate, so the search plans the other arms around it and never Repairs or holds it
        (whether a scripted arm waits is pick-and-place's waiting rule, the same for every
        planner: :func:`dgmap.pickplace.run.wait_rule`)."""
        t0 = time.perf_counter()
        self._times = {"observe": 0.0, "observe_repair": 0.0, "solo": 0.0, "escape": 0.0}
        fixed = {} if fixed is None else fixed
        acts = self._sample_candidates(world, [i for i in range(world.n_arms) if i not in fixed])
        sample_seconds = time.perf_counter() - t0 - self._times["observe"]
        cands = Candidates(world.q, world.base_poses, world.targets, self.single.config.horizon,
                           world.config.max_joint_step, self.config.search.margin,
                           self.config.checker)
        try:
            root = self._root(world, cands, acts, fixed)
            root_hit = cands.first_collision(root.plans)
            paired = 0
            if self.config.pair_escape:
                t = time.perf_counter()
                paired = self._pair_escape(world, cands, root, root_hit, set(fixed))
                self._times["escape"] += time.perf_counter() - t
                if paired:
                    root_hit = cands.first_collision(root.plans)
            result = self._search(world, cands, root, set(fixed))
            plan, held, in_collision = result.plan, (), False
            if result.safe_steps == 0:
                plan, held, in_collision = _hold_first_step(cands, result.plan, root.hold, set(fixed))
        finally:
            cands.close()
        steps = result.safe_steps or 1
        if self.config.execute == "t_star" and result.safe_steps:
            steps = max(1, min(steps, result.stats["t_star"]))
        self.last = LastCall(cands, root.plans, root_hit, result)
        self._held = {i for i, b in enumerate(plan) if root.hold.get(i) == b}
        self._call_step, self._last_step = world.steps, world.steps + steps
        chosen = np.stack([cands.actions[i][b] for i, b in enumerate(plan)])
        self._end_q = np.stack([cands.states[i][b][steps - 1] for i, b in enumerate(plan)])
        record = _call_record(world.steps, time.perf_counter() - t0, sample_seconds, steps,
                              result, held, in_collision, self._times, len(root.escaped), paired)
        return chosen, steps, record

    def _pair_escape(self, world: World, cands: Candidates, root: _Root,
                     root_hit: collision.Collision | None, fixed: set[int]) -> int:
        """:attr:`PlannerConfig.pair_escape`: count the standoff of this call's root (its first
        contact between an arm short of its target and one at its own, neither fixed), and from
        its ``pair_escape``-th call in a row on give both arms the first T_p steps of a BiRRT in
        the pair's joint space to their goals, which ``root`` takes; in the calls after, while
        both arms stand on that path and the first is short of its target, its next T_p steps
        (the BiRRT is not run again). Returns 1 if it gave them, else 0."""
        at = world.at_target()
        pair = None
        if (root_hit is not None and root_hit.kind == "arm" and at[root_hit.i] != at[root_hit.j]
                and not {root_hit.i, root_hit.j} & fixed):
            pair = (root_hit.j, root_hit.i) if at[root_hit.i] else (root_hit.i, root_hit.j)
        fresh = not self._continues(world)
        before = None if fresh or self._standoff is None else self._standoff
        count = before[1] + 1 if before is not None and before[0] == pair else 1
        self._standoff = (pair, count) if pair is not None else None
        horizon = cands.horizon
        if fresh:
            self._pair_path = None
        acts = self._on_pair_path(world, fixed)
        if acts is None:
            if pair is None or count < self.config.pair_escape:
                return 0
            arms = list(pair)
            path = self._expert_path(world, arms)                           # (T, 2, 6)
            if path is None:
                return 0
            self._pair_path = (tuple(arms), world.q[arms] + np.concatenate(
                [np.zeros((1, 2, 6)), np.cumsum(path, axis=0)]), path)
            acts = path[:horizon]
        arms = list(self._pair_path[0])
        acts = np.concatenate([acts, np.zeros((horizon - len(acts), 2, 6))])
        plans = list(root.plans)
        for k, i in enumerate(arms):
            plans[i] = cands.add(i, acts[None, :, k])[0]
        root.plans = tuple(plans)
        return 1

    def _on_pair_path(self, world: World, fixed: set[int]) -> np.ndarray | None:
        """The next T_p actions ``(<= T_p, 2, 6)`` of the pair escape's path when both of its
        arms stand on it, short of its end, and the first is short of its target; else None
        (and the path is dropped)."""
        if self._pair_path is None:
            return None
        arms, states, path = self._pair_path
        off = np.abs(states - world.q[list(arms)]).max(axis=(1, 2))
        m = int(np.argmin(off))
        if off[m] > 1e-9 or m >= len(path) or world.at_target()[arms[0]] or set(arms) & fixed:
            self._pair_path = None
            return None
        return path[m:m + self.single.config.horizon]

    def _sample_candidates(self, world: World, arms: list[int]) -> dict[int, np.ndarray]:
        """The B samples of each arm of ``arms`` from the single-arm model, ``{arm: (B, T_p, 6)}``:
        one batch of len(arms) x B rows, or arm after arm (``per_arm``)."""
        cfg = self.config
        if not arms:
            return {}
        t = time.perf_counter()
        obs = world.observe(self.single.config.layout)[arms]                 # (M, cond)
        self._times["observe"] += time.perf_counter() - t
        n = cfg.ql_pool or cfg.samples
        if cfg.per_arm:
            acts = np.stack([self.sample(self.single, np.repeat(obs[k:k + 1], n, axis=0))
                             for k in range(len(arms))])
        else:
            acts = self.sample(self.single, np.repeat(obs, n, axis=0))
            acts = acts.reshape(len(arms), n, self.single.config.horizon, 6)
        return dict(zip(arms, self.best_by_critic("single", obs, acts)))

    def best_by_critic(self, model: str, obs: np.ndarray, acts: np.ndarray) -> np.ndarray:
        """Of each row's samples ``acts`` ``(R, n, T_p, 6)`` at observations ``(R, W)``, the
        critic's best ``samples`` by min(Q1, Q2), best first; all of them without a critic.
        (Its time counts with the sampling: the single-arm model's, or Repair's.)"""
        critic = self.critics.get(model)
        if critic is None or acts.shape[1] <= self.config.samples:
            return acts
        r, n = acts.shape[:2]
        with torch_threads(self.config.threads or default_threads()):
            q = critic.score(np.repeat(obs, n, axis=0), acts.reshape(r * n, *acts.shape[2:]))
        keep = np.argsort(-q.reshape(r, n), axis=1, kind="stable")[:, :self.config.samples]
        return np.take_along_axis(acts, keep[:, :, None, None], axis=1)

    def _root(self, world: World, cands: Candidates, acts: dict[int, np.ndarray],
              fixed: dict[int, np.ndarray]) -> _Root:
        """Add every arm's samples ``(B, T_p, 6)`` (and its hold plan) to ``cands``, or its fixed
        segment alone; prune the samples that hit the arm itself or the floor; give an arm none
        of whose samples is kept its solo escape (:meth:`_escape`); choose the root's plans."""
        cfg = self.config
        plans, hold, pruned, escaped = [], {}, {}, []
        lined = ~world.at_target() if cfg.goal_line else np.zeros(cands.n_arms, dtype=bool)
        for i in range(cands.n_arms):
            if i in fixed:
                # its segment alone: the search plans the other arms around it and never changes
                # or holds it (pick-and-place's waiting rule decides that, for every planner alike)
                idx = cands.add(i, np.asarray(fixed[i], dtype=np.float64)[None])
                plans.append(idx[0])
                pruned[i] = set()
                continue
            samples_i = acts[i]
            line = bool(lined[i])
            if line:
                samples_i = np.concatenate([samples_i, goal_line(world, i, cands.horizon)[None]])
            if cfg.hold_plan:
                samples_i = np.concatenate([samples_i, np.zeros((1, cands.horizon, 6))])
            idx = cands.add(i, samples_i)
            if cfg.hold_plan:
                hold[i] = idx[-1]
            samples = idx[:len(acts[i]) + line]
            t = time.perf_counter()
            solo = {b: cands.checker.solo(i, b) for b in samples}
            self._times["solo"] += time.perf_counter() - t
            kept = [b for b in samples if solo[b] is None]
            if not kept and cfg.escape:
                t = time.perf_counter()
                seg = self._escape(world, i)
                self._times["escape"] += time.perf_counter() - t
                if seg is not None:
                    # the BiRRT checked its path; this checks the states the candidate reaches
                    # (the world's clip and joint limits) with the search's own checker
                    b = cands.add(i, seg[None])[0]
                    if cands.checker.solo(i, b) is None:
                        kept = [b]
                        escaped.append(i)
            if not kept and not cfg.hold_plan:  # an arm needs a plan: the least bad sample
                kept = [min(samples, key=lambda b: (-solo[b].step, cands.unary[i][b]))]
            pruned[i] = set(samples) - set(kept)
            # The root: each arm's cheapest kept SAMPLE. The hold plan is not a root choice (the
            # end-of-segment cost would prefer standing still whenever the way to the goal first
            # leads away from it); the search reaches it through Rebranch when an arm has to
            # give way. No sample kept: hold.
            plans.append(min(kept, key=lambda b: cands.unary[i][b]) if kept else hold[i])
        return _Root(tuple(plans), pruned, hold, tuple(escaped))

    def _expert_path(self, world: World, arms: list[int]) -> np.ndarray | None:
        """The actions ``(T, k, 6)`` of a BiRRT in the joint space of ``arms`` (only they and the
        floor as obstacles, the search's margin, at most ``escape_iters`` extensions) from their
        states to their goal configurations, or None; its draws come from this planner's generator."""
        step = world.config.max_joint_step
        space = JointSpace(world.base_poses[arms], BiRRTConfig(
            max_iters=self.config.escape_iters, resolution=step, margin=self.config.search.margin))
        seed = int(torch.randint(2**31 - 1, (1,), generator=self.generator))
        found = birrt(world.q[arms], world.goal_config[arms], space, np.random.default_rng(seed))
        return path_to_actions(found.path, step) if found.ok else None

    def _continues(self, world: World) -> bool:
        """Whether this call continues the last one's plan (not a new episode, nor a world that
        moved without this planner: pick-and-place replans part-way at every phase change). Past
        the plan's end only where the arms stand where it ended (the moving-target loop holds
        them there while a call runs late)."""
        if world.steps <= 0 or world.steps <= self._call_step:
            return False
        return world.steps <= self._last_step or (
            self._end_q is not None and np.allclose(world.q, self._end_q, rtol=0.0, atol=1e-9))

    def _escape(self, world: World, i: int) -> np.ndarray | None:
        """The solo escape of arm ``i``: the first T_p actions ``(T_p, 6)`` of a single-arm BiRRT
        from its state to its goal configuration with only itself and the floor as obstacles
        (:meth:`_expert_path`), zero-padded; None when the arm is at its target or no path is
        found within ``escape_iters``."""
        if world.at_target()[i]:
            return None
        path = self._expert_path(world, [i])
        if path is None:
            return None
        horizon = self.single.config.horizon
        acts = path[:horizon, 0]
        return np.concatenate([acts, np.zeros((horizon - len(acts), 6))])

    def _repair_fn(self, world: World, fixed: set[int] = frozenset()) -> RepairFn | None:
        """Repair's sampler: B plans of the ego arm per request from the dual-arm model,
        conditioned on the pair's observation (None without a dual-arm model or Repair); an
        arm in ``fixed`` gets none."""
        cfg = self.config
        if not cfg.search.repair or (self.dual is None and cfg.repair_model == "dual"):
            return None
        model = "single" if cfg.repair_model == "single" else "dual"
        policy = self.single if model == "single" else self.dual
        layout, horizon = policy.config.layout, self.single.config.horizon

        def repair(requests, node):
            if any(ego in fixed for ego, _ in requests):
                asked = [k for k, (ego, _) in enumerate(requests) if ego not in fixed]
                news = repair([requests[k] for k in asked], node) if asked else []
                out = [None] * len(requests)
                for k, new in zip(asked, news):
                    out[k] = new
                return out
            t = time.perf_counter()
            if model == "single":   # the ego's own observation: the other arm unseen
                pairs = world.observe(layout)[[ego for ego, _ in requests]]
            else:
                pairs = world.observe_pairs(requests, layout)
            self._times["observe_repair"] += time.perf_counter() - t
            n = cfg.ql_pool or cfg.samples
            if cfg.per_arm:
                plans = np.stack([self.sample(policy, np.repeat(p[None], n, axis=0)) for p in pairs])
            else:
                plans = self.sample(policy, np.repeat(pairs, n, axis=0))
                plans = plans.reshape(len(requests), n, horizon, 6)
            return list(self.best_by_critic(model, pairs, plans))

        return repair

    def _search(self, world: World, cands: Candidates, root: _Root,
                fixed: set[int] = frozenset()) -> SearchResult:
        """The search from ``root``, with the deadlock breaker: an arm short of its target that
        held still in the previous call may not hold again unless no collision-free plan exists
        without it (then the search runs again with every hold plan allowed, and the result
        counts the work of both). Without this, an arm parked at its target in another's way
        stays there for good: holding the other arm is always the cheaper child."""
        if not self._continues(world):  # a part of the last plan executed keeps the memory
            self._held = set()
        blocked = {}
        if self._held and self.config.deadlock_breaker:
            at_target = world.at_target()
            blocked = {i: {root.hold[i]} for i in self._held if i in root.hold and not at_target[i]}
        repair, search = self._repair_fn(world, fixed), self.config.search
        excluded = {i: root.pruned[i] | blocked.get(i, set()) for i in range(world.n_arms)}
        result = dg_search(cands, repair, search, root.plans, excluded)
        nodes_left = search.max_nodes - result.stats["expanded"]
        # with no node left the second search could only remake the root, which the first
        # search's best already is at least as good as
        if blocked and not result.collision_free and nodes_left > 0:
            # within the call's one budget (nodes, and seconds when capped); the better of the
            # two results, the first (which keeps the breaker's rule) on a tie
            left = replace(search, max_nodes=nodes_left,
                           timeout=None if search.timeout is None
                           else max(0.0, search.timeout - result.stats["seconds"]))
            again = dg_search(cands, repair, left, root.plans, root.pruned)
            for k in ("expanded", "repairs", "repair_seconds", "check_seconds", "seconds"):
                again.stats[k] += result.stats[k]
                result.stats[k] = again.stats[k]
            if (again.collision_free, again.safe_steps) > (result.collision_free, result.safe_steps):
                result = again
        return result


def joint_line(q: np.ndarray, target: np.ndarray, horizon: int, step: float) -> np.ndarray:
    """The next ``horizon`` actions ``(horizon, 6)`` of the straight joint-space line from ``q`` to
    ``target`` in equal steps of at most ``step`` on every joint (zeros once there)."""
    out = np.zeros((horizon, 6))
    rest = np.asarray(target, dtype=np.float64) - q
    n = int(np.ceil(np.abs(rest).max() / step - 1e-9))
    if n > 0:
        out[:min(n, horizon)] = rest / n
    return out


def goal_line(world: World, i: int, horizon: int) -> np.ndarray:
    """``(horizon, 6)``: arm ``i``'s :func:`joint_line` from its state to its goal configuration
    at the world's full step."""
    return joint_line(world.q[i], world.goal_config[i], horizon, world.config.max_joint_step)


def _call_record(step: int, seconds: float, sample_seconds: float, steps: int,
                 result: SearchResult, held: tuple[int, ...], in_collision: bool,
                 times: dict[str, float], escapes: int, pair_escapes: int = 0) -> CallRecord:
    """The statistics of one call: ``seconds`` in all, ``steps`` to execute, the search's;
    ``times``: the call's seconds observing (initial and Repair's) and self/floor checking."""
    s = result.stats
    observe_total = times["observe"] + times["observe_repair"]
    repair = s["repair_seconds"] - times["observe_repair"]
    check = s["check_seconds"] + times["solo"]
    return CallRecord(
        step=step, seconds=seconds, safe_steps=steps, collision_free=result.collision_free,
        reason=result.reason, sample_seconds=sample_seconds,
        search_seconds=max(0.0, seconds - sample_seconds - observe_total - repair - check
                           - times["escape"]),
        repair_seconds=repair, check_seconds=check, observe_seconds=observe_total,
        escape_seconds=times["escape"],
        expanded=s["expanded"], repairs=s["repairs"], root_conflict=bool(s["root_conflict"]),
        checks=s["checks"],
        cache_hits=s["cache_hits"], held=",".join(map(str, held)), escapes=escapes,
        in_collision=in_collision, pair_escapes=pair_escapes)


def _first_step_contacts(cands: Candidates, plan: tuple[int, ...]) -> list[set[int]]:
    """The arms of every contact of the joint plan ``plan`` at its first action: ``{i}`` for an
    arm against itself or the floor, ``{i, j}`` for a pair."""
    checker, n = cands.checker, cands.n_arms
    out = []
    for i, b in enumerate(plan):
        hit = checker.solo(i, b)
        if hit is not None and hit.step == 0:
            out.append({i})
    out += [{i, j} for i in range(n) for j in range(i + 1, n)
            if checker.pair(i, plan[i], j, plan[j]) == 0]
    return out


def _hold_first_step(cands: Candidates, plan: tuple[int, ...], hold: dict[int, int],
                     fixed=frozenset()) -> tuple[tuple[int, ...], tuple[int, ...], bool]:
    """A plan that collides at its first action, made safe for one step: the arms of every
    first-step contact switch to their hold plan (a zero plan joins ``cands`` for an arm without
    one, and ``hold`` learns its index) until no first-step contact is left but those of the
    current state itself (arms or pairs within the search's margin already, which every plan of
    theirs meets at step 0 and no holding undoes: those arms go ahead with their plans).
    The arms of ``fixed`` (a given segment, their only candidate) are never held: a contact
    between two of them is left as it is (pick-and-place's waiting rule settles it).
    Returns (the safe plan, the arms held, whether the current state has such a contact)."""
    fixed = frozenset(fixed)
    for i in range(cands.n_arms):
        if i not in hold and i not in fixed:
            hold[i] = cands.add(i, np.zeros((1, cands.horizon, 6)))[0]
    still = tuple(hold.get(i, b) for i, b in enumerate(plan))
    standing = {frozenset(c) for c in _first_step_contacts(cands, still)}
    held: set[int] = set()
    safe = plan
    while True:
        new = [c for c in _first_step_contacts(cands, safe) if frozenset(c) not in standing]
        movable = [set(c) - fixed for c in new]
        standing |= {frozenset(c) for c, m in zip(new, movable) if not m}
        if not any(movable):
            return safe, tuple(sorted(held)), bool(standing)
        for arms in movable:
            held |= arms
        safe = tuple(hold[i] if i in held else b for i, b in enumerate(plan))


NO_SEARCH = dict(samples=1, denoise_steps=10, proposals="diffusion")
"""The decentralised policy's sampling: one sample per arm, DDIM-10 (DG-MAP's DDIM-4 default was
chosen for DG-MAP, which picks the best of B; a lone sample is executed as it comes)."""


class NoSearch:
    """The decentralised diffusion policy: every arm executes its first single-model sample for
    the whole horizon, with no search and no knowledge of the other arms' plans."""

    def __init__(self, single, config: PlannerConfig = PlannerConfig(**NO_SEARCH)):
        if single.config.model != "single":
            raise ValueError("no-search needs a single-arm model")
        self.single, self.config = single, config
        self.generator = torch.Generator().manual_seed(config.seed)

    def reset(self, seed: int) -> None:
        self.generator.manual_seed(int(seed) ^ self.config.seed)

    def sample(self, policy, obs: np.ndarray) -> np.ndarray:
        """As :meth:`DGMAP.sample`."""
        return sample_segments(policy, obs, self.config, self.generator)

    def plan(self, world: World):
        t0 = time.perf_counter()
        acts = self.sample(self.single, world.observe(self.single.config.layout))
        seconds = time.perf_counter() - t0
        horizon = acts.shape[1]
        return acts, horizon, CallRecord(world.steps, seconds, horizon, False, "no-search",
                                         sample_seconds=seconds)


@dataclass
class Episode:
    task_id: str
    n_arms: int
    success: bool
    collision: collision.Collision | None
    steps: int
    calls: list[CallRecord]
    trajectory: np.ndarray
    error: str | None = None
    budget_spent: bool = False
    """The episode ended because its planning passed a budget of :func:`run_episode` (the
    nodes of ``node_budget`` or the seconds of ``plan_budget``), not at a collision, success or
    the step limit."""
    start_contact: str = "none"
    """``none``; ``capsules``: the start is in contact under the kit's capsules but clear on the
    real meshes (a foreign file's; backed out by :func:`clear_start` first, and its executed
    states judged by the meshes: :func:`dgmap.experiments.benchmark.episode_record`); ``meshes``:
    in contact on the meshes too (the episode ends there, and tables count it apart)."""
    clear_steps: int = 0
    """The steps :func:`clear_start` took (part of ``steps`` and of the trajectory)."""
    moving: bool = False
    """Run with moving targets (:func:`run_episode` ``dynamic=True``)."""
    call_clock: list[float] = field(default_factory=list)
    """Moving targets: per call, the episode clock (seconds) when it started; its targets are
    those of that moment."""
    call_latency: list[float] = field(default_factory=list)
    """Moving targets: per call, the seconds it was charged (the fixed charge, or its own wall
    time in ``latency="measured"``)."""
    call_waited: list[int] = field(default_factory=list)
    """Moving targets: per call, the control steps the arms held after the previous plan ran
    out, before this call's plan began (its latency beyond what the previous plan covered)."""
    targets: np.ndarray | None = None
    """Moving targets: ``(steps + 1, N, 7)`` the target of every executed state."""


CLEAR_BUFFER = 0.005
"""Metres: how far :func:`clear_start` backs a start's standing contacts out (each to at least
this surface distance), so that the planner's first call does not begin at touching."""
CLEAR_STEPS = 25
"""Control steps :func:`clear_start` may take (0.5 rad per joint at most: the contacts it meets
are millimetres deep, cleared in a few steps)."""


def clear_start(world: World, buffer: float = CLEAR_BUFFER, max_steps: int = CLEAR_STEPS) -> int:
    """Back a start's standing contacts (:attr:`World.standing`: the capsules in contact where the
    meshes are clear) out before any planner is called, the same for every planner: each step
    moves the arms of the contacts still closer than ``buffer`` along their surface distance's
    gradient in joint space (the sum over an arm's contacts, scaled to the world's step bound),
    halving the step up to three times where the world would call it a collision, the other arms
    standing. Stops when every such contact is ``buffer`` clear, at ``max_steps``, or when no
    step is allowed; returns the steps executed (the world judges each, as any step)."""
    keys = list(world.standing)
    step, eps = world.config.max_joint_step, 1e-5
    for done in range(max_steps):
        dist = collision.contact_distance(world.segments(), keys)
        close = [k for k in keys if dist[k] < buffer]
        if not close:
            return done
        grad = np.zeros_like(world.q)
        for key in close:
            arms = (key[1],) if key[0] != "arm" else (key[1], key[2])
            for i in arms:
                for joint in range(6):
                    q = world.q.copy()
                    q[i, joint] += eps
                    up = collision.contact_distance(world.segments(q), [key])[key]
                    grad[i, joint] += (up - dist[key]) / eps
        top = np.abs(grad).max(axis=1, keepdims=True)
        action = np.where(top > 0, step * grad / np.where(top > 0, top, 1.0), 0.0)
        for _ in range(4):
            path = np.stack([world.q, np.clip(world.q + world.clip(action), -ur5.JOINT_LIMITS,
                                              ur5.JOINT_LIMITS)])
            hit = (world.standing_hits(path, world.standing)[0] if world.standing
                   else world.motion_collision(path))
            if hit is None:
                break
            action = action / 2
        else:
            return done
        world.step(action)
    return max_steps


def _execute(world: World, actions: np.ndarray):
    """Execute ``(T, N, 6)`` actions, stopping at a collision or success: in one vectorised
    rollout in the kinematic world, step by step (physics sub-steps) in position control."""
    if world.config.dynamics == "kinematic":
        return world.rollout(actions)
    for a in actions:
        result = world.step(a)
        if result.done:
            break
    return result


LATENCY_MODES = ("measured",)
"""``latency`` of :func:`run_episode` besides seconds: ``measured``, every call charged its own
wall time (Ha et al.'s real-time benchmark; moves with the machine)."""


def latency_steps(seconds: float) -> int:
    """Control steps a call of ``seconds`` costs: its plan begins at the first 20 Hz tick at or
    after it returns (0 s: at once; up to one period: one step; 0.1 s: two)."""
    return max(0, int(np.ceil(seconds * CONTROL_HZ - 1e-9)))


def check_latency(latency) -> None:
    """``latency``: None, seconds >= 0, or 'measured'; anything else is refused by name."""
    if latency is None or latency in LATENCY_MODES:
        return
    if isinstance(latency, bool) or not isinstance(latency, (int, float)) or not latency >= 0:
        raise ValueError(f"latency must be seconds (at least 0) or 'measured', got {latency!r}")


def run_episode(planner, task: Task, world_config: WorldConfig = WorldConfig(),
                on_call=None, plan_budget: float | None = None,
                node_budget: int | None = None, dynamic: bool = False, latency=None,
                replan_steps: int | None = None) -> Episode:
    """Plan and execute until success, a collision or the step limit. A planner exception ends
    the episode as a failure that carries its message. ``on_call(world, planner, record)`` runs
    after every planning call, before its steps are executed (notebooks log from it).
    ``node_budget``: search nodes expanded (the calls' ``expanded``, summed) after which the
    episode ends unsolved (``Episode.budget_spent``), before that call's steps run: a budget
    that is the same on a busy machine as on an idle one. ``plan_budget``: the same in seconds
    of planning (the calls' own seconds), which moves with the machine's load.

    ``dynamic``: the targets move (:class:`~dgmap.world.env.World` ``moving=True``, Ha et al.'s
    dynamic benchmark) and the world runs while the planner thinks: ``latency`` (seconds per call,
    or ``"measured"``: each call's own wall time; default 0) is the time each call costs on the
    episode clock. A call starts when the plan being executed has as many steps left as the
    latency covers (the previous call's, in measured mode), and plans from the state at that
    plan's end, seeing the targets of the moment it started; the arms finish that plan, hold
    if the call returns later, then switch (:func:`latency_steps`). With ``latency=0`` it is
    the static loop with moving targets. ``replan_steps`` (moving targets only; None: every
    plan's safe steps, the static rule): the next call is due after at most this many steps of a
    plan, the same rule for every planner; a call that takes longer lets the plan run on
    meanwhile (up to its safe steps, then the arms hold)."""
    if plan_budget is not None and plan_budget <= 0:
        raise ValueError(f"plan_budget must be positive seconds or None, got {plan_budget}")
    if node_budget is not None and node_budget < 1:
        raise ValueError(f"node_budget must be a positive number of nodes or None, got {node_budget}")
    check_latency(latency)
    if (latency is not None or replan_steps is not None) and not dynamic:
        raise ValueError("latency and replan_steps belong to the moving-target benchmark's clock: "
                         "pass dynamic=True")
    if replan_steps is not None and (isinstance(replan_steps, bool) or not isinstance(replan_steps, int)
                                     or replan_steps < 1):
        raise ValueError(f"replan_steps must be a positive number of steps or None, got {replan_steps!r}")
    if hasattr(planner, "reset"):
        planner.reset(zlib.crc32(task.id.encode()))
    with World(task, world_config, moving=dynamic) as world:
        ep = _start(world, task, world_config)
        if ep is None:
            ep = (_moving_loop(planner, world, on_call, plan_budget, node_budget, latency or 0.0,
                               replan_steps) if dynamic else
                  _static_loop(planner, world, on_call, plan_budget, node_budget))
        ep.moving = dynamic
        if dynamic:
            ep.targets = world.moving_targets(np.arange(world.steps + 1))
        return ep


def _start(world: World, task: Task, world_config: WorldConfig) -> Episode | None:
    """A start in contact: on the meshes the episode ends here; under the capsules alone its
    contacts are backed out first (:func:`clear_start`). None: planning begins."""
    world.start_contact, world.clear_steps = "none", 0
    hit = world.in_collision()
    if hit is None:
        return None
    from dgmap.world import sim

    with sim.PyBulletChecker(task.base_poses, model="meshes") as meshes:
        on_meshes = meshes.in_collision(world.q, world_config.margin)
    if on_meshes:
        return Episode(task.id, task.n_arms, False, hit, 0, [], world.trajectory,
                       "start in collision", start_contact="meshes")
    world.start_contact, world.clear_steps = "capsules", clear_start(world)
    last = world.last
    if last is not None and (last.collision is not None or last.success):
        return _ended(world, [], last.success, last.collision)
    return None


def _ended(world: World, calls: list, success: bool = False, hit=None, **extra) -> Episode:
    return Episode(world.task.id, world.n_arms, bool(success), hit, world.steps, calls,
                   world.trajectory, start_contact=world.start_contact,
                   clear_steps=world.clear_steps, **extra)


def _over(world: World, roll) -> bool:
    return roll is not None and (bool(roll.success) or roll.collision is not None
                                 or world.steps >= world.config.max_steps)


def _called(planner, world: World, calls: list, on_call, spent: list, plan_budget, node_budget):
    """One planning call, its record kept and budgets counted: (actions, safe, over budget)."""
    actions, safe, record = planner.plan(world)
    if record is not None:
        calls.append(record)
    if on_call is not None:
        on_call(world, planner, record)
    spent[0] += getattr(record, "seconds", 0.0)   # a planner without records: 0
    spent[1] += getattr(record, "expanded", 0)
    over = ((plan_budget is not None and spent[0] > plan_budget)
            or (node_budget is not None and spent[1] > node_budget))
    return actions, safe, over


def _static_loop(planner, world: World, on_call, plan_budget, node_budget) -> Episode:
    calls, spent, roll = [], [0.0, 0], None
    try:
        while True:
            actions, safe, over = _called(planner, world, calls, on_call, spent, plan_budget, node_budget)
            if over:
                return _ended(world, calls, budget_spent=True)
            safe = min(safe, world.config.max_steps - world.steps)
            roll = _execute(world, np.swapaxes(actions[:, :safe], 0, 1))
            if _over(world, roll):
                break
    except Exception as e:  # noqa: BLE001 - recorded, the benchmark goes on
        return _ended(world, calls, error=f"{type(e).__name__}: {e}")
    return _ended(world, calls, roll.success, roll.collision)


def _run(world: World, actions: np.ndarray):
    """Execute ``(T, N, 6)`` actions up to the step limit; None when there are none."""
    actions = actions[:max(0, world.config.max_steps - world.steps)]
    return _execute(world, actions) if len(actions) else None


def _moving_loop(planner, world: World, on_call, plan_budget, node_budget, latency,
                 replan_steps: int | None) -> Episode:
    measured = latency == "measured"
    ahead = 0 if measured else latency_steps(latency)   # steps a call starts before the plan's end
    calls, spent, roll = [], [0.0, 0], None
    clock, charged, waited = [], [], []
    left = np.zeros((0, world.n_arms, ur5.N_JOINTS))   # the plan being executed, what remains
    extra = lambda: dict(call_clock=clock, call_latency=charged, call_waited=waited)  # noqa: E731
    try:
        while True:
            due = len(left) if replan_steps is None else min(len(left), replan_steps)
            cut = max(0, due - ahead)
            roll = _run(world, left[:cut]) or roll
            if _over(world, roll):
                break
            start = world.steps                            # the call starts here
            roll = _run(world, left[cut:cut + ahead]) or roll   # ... while the plan runs on
            if _over(world, roll):
                break
            world.show_targets(start)                      # it knows the targets of its start
            t0 = time.perf_counter()
            try:
                actions, safe, over = _called(planner, world, calls, on_call, spent, plan_budget,
                                              node_budget)
            finally:
                wall = time.perf_counter() - t0
                world.show_targets(world.steps)
            cost = latency_steps(wall if measured else latency)
            clock.append(start / CONTROL_HZ)
            charged.append(wall if measured else float(latency))
            waited.append(max(0, cost - (world.steps - start)))
            if over:
                return _ended(world, calls, budget_spent=True, **extra())
            roll = _run(world, np.zeros((waited[-1], world.n_arms, ur5.N_JOINTS))) or roll
            if _over(world, roll):
                break
            left = np.swapaxes(actions[:, :safe], 0, 1)
            if measured:
                ahead = cost
    except Exception as e:  # noqa: BLE001 - recorded, the benchmark goes on
        return _ended(world, calls, error=f"{type(e).__name__}: {e}", **extra())
    return _ended(world, calls, roll.success, roll.collision, **extra())

