"""Expert demonstrations: tasks -> BiRRT -> actions -> replay in the world -> dataset.

Collection is split into *slots* (one kept demonstration each, or none if every attempt fails)
and *shards* (consecutive slots, the unit of parallel work and of resuming). Everything random
in slot ``s`` draws from ``SeedSequence([seed, kind, s, attempt])``, so a slot's result does not
depend on which worker ran it, on the worker count or on the backend; shards are merged in slot
order and the first ``episodes`` kept slots make the dataset. Shards run on
:class:`dgmap.runner.Runner` (local processes or Ray, one thread per worker).

Kinds:

* ``single``: one arm, no neighbours. Besides plain expert episodes, recovery episodes that start
  off the expert's path: ``perturbed`` (a point on the path plus noise), ``near_goal`` (the goal
  plus a little noise) and ``moving_away`` (a short lead-in moving away from the goal, recorded
  with ``expert = False``, then the expert from where it ended), since a policy cloned from
  straight expert lines keeps its velocity and overshoots (docs/data.md, recovery episodes).
* ``dual``: two arms whose workspaces overlap (difficulty >= 0.35, no upper cap), preferring
  tasks where the arms' independent single-arm plans collide: Repair is called in such states.
  Besides plain episodes (the joint expert from the task's start), ``conflict`` episodes: both
  arms first follow their own single-arm expert plans (what the single-arm model proposes) until
  a few steps before those plans would collide, recorded with ``expert = False``, then the joint
  expert plans from there. Plain demonstrations are mostly straight lines that the single-arm
  model already makes; the conflict ones start where Repair is called, with both arms heading
  into each other, and show the way out (docs/data.md, conflict episodes).
* ``multi``: 3 or 4 arms, any bucket, for the extended-data baseline.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass, field, replace
from functools import partial
from pathlib import Path

import numpy as np

from dgmap.world import collision, observation, tasks, ur5
from dgmap.data import dataset
from dgmap.world.env import World, WorldConfig
from dgmap.errors import DgmapError, TaskError
from dgmap.data.expert import BiRRTConfig, JointSpace, birrt, path_to_actions
from dgmap.runner import Runner, check_request, claim_folder

KINDS = ("single", "dual", "multi")


class CollectError(DgmapError):
    pass


@dataclass(frozen=True)
class CollectConfig:
    """What a collection makes. Two runs with equal configs make the same dataset."""

    kind: str
    seed: int = 0
    shard_size: int = 25
    """Slots per shard: the unit of parallel work and of resuming."""
    max_attempts: int = 10
    """Attempts per slot (each with a new task) before the slot is given up."""
    variants: tuple[float, float, float, float] = (0.5, 0.2, 0.1, 0.2)
    """Single-arm mix of plain, perturbed, near_goal and moving_away episodes."""
    perturb_std: float = 0.3
    """Radians of noise on a point of the expert path (perturbed episodes)."""
    near_goal_std: float = 0.1
    """Radians of noise on the goal (near_goal episodes)."""
    lead_in: tuple[int, int] = (3, 10)
    """Range of lead-in steps moving away from the goal (moving_away episodes)."""
    theirs_goals: float = 0.0
    """Share of single-arm episodes whose goal is drawn by Ha et al.'s recipe
    (:class:`dgmap.world.theirs.TheirRecipe`: one PyBullet IK call from home, 50 physics steps
    holding it) instead of the kit's converged IK, kept when within the limits and clear under
    the capsules: the poses their benchmark's targets come from (docs/data.md, "Goals drawn Ha et
    al.'s way")."""
    dual_min_difficulty: float = 0.35
    dual_free_keep: float = 0.03
    """Chance to keep a dual task whose independent single-arm plans do not collide."""
    dual_variants: tuple[float, float, float, float] = (0.1, 0.0, 0.0, 0.9)
    """Dual-arm mix of plain, conflict, yield and give_way episodes (a task whose plans do not
    collide is plain)."""
    max_wait: int = 60
    """Steps a yield or give_way episode's yielding arm may wait for the other to pass."""
    give_way_backoff: tuple[int, ...] = (10, 15, 20, 30, 6, 3, 0)
    """Steps a give_way episode's ego backs off along its own lead-in to a spot where it waits,
    tried in this order (each at most the lead-in's length): backing off first, a convention
    the dual-arm model can learn, where the first spot that works mixes waiting, backing off
    and going on."""
    give_way_radii: tuple[float, ...] = (0.15, 0.3, 0.6, 1.0)
    """Radians: boxes around the ego in which a give_way episode samples spots to wait at
    where backing off does not clear the other arm, tried in this order."""
    give_way_samples: int = 24
    """Spots sampled per radius."""
    conflict_gap: tuple[int, int] = (2, 12)
    """Range of steps before the independent plans' first collision at which a conflict
    episode's lead-in ends and the joint expert takes over."""
    multi_arms: tuple[int, ...] = (3, 4)
    planner: BiRRTConfig = field(default_factory=BiRRTConfig)
    world: WorldConfig = field(default_factory=WorldConfig)

    def __post_init__(self):
        if self.kind not in KINDS:
            raise CollectError(f"unknown kind {self.kind!r}: expected one of {', '.join(KINDS)}")
        if self.shard_size < 1 or self.max_attempts < 1:
            raise CollectError("shard_size and max_attempts must be at least 1")
        for name, size in (("variants", 4), ("dual_variants", 4)):
            mix = getattr(self, name)
            if len(mix) != size or abs(sum(mix) - 1.0) > 1e-9 or min(mix) < 0:
                raise CollectError(f"{name} must be a probability mix of {size}, got {mix}")
        if not 0.0 <= self.theirs_goals <= 1.0:
            raise CollectError(f"theirs_goals must be a share in [0, 1], got {self.theirs_goals}")
        if not 1 <= self.conflict_gap[0] <= self.conflict_gap[1]:
            raise CollectError(f"conflict_gap must be a range of at least 1 step, got {self.conflict_gap}")
        if self.planner.resolution != self.world.max_joint_step:
            raise CollectError("the planner's edge resolution must equal the world's "
                               "max_joint_step, so that every replayed state was checked")

    @property
    def max_arms(self) -> int:
        return {"single": 1, "dual": 2, "multi": max(self.multi_arms)}[self.kind]

    def settings(self) -> dict:
        """Everything that decides the data (not episodes, workers or backend)."""
        return json.loads(json.dumps(asdict(self)))

    @classmethod
    def from_settings(cls, s: dict) -> "CollectConfig":
        s = dict(s)
        s["planner"] = BiRRTConfig(**s["planner"])
        s["world"] = WorldConfig(**s["world"])
        for key in ("variants", "dual_variants", "conflict_gap", "lead_in", "multi_arms",
                    "give_way_backoff", "give_way_radii"):
            s[key] = tuple(s[key])
        return cls(**s)


# --------------------------------------------------------------------------------------------
# One demonstration


def _rng(cfg: CollectConfig, slot: int, attempt: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([cfg.seed, KINDS.index(cfg.kind), slot, attempt]))


class _Reject(Exception):
    """An attempt that yields no demonstration (the reason is counted)."""


def _expert_actions(task: tasks.Task, start: np.ndarray, cfg: CollectConfig, rng, stats) -> np.ndarray:
    space = JointSpace(task.base_poses, cfg.planner)
    t0 = time.perf_counter()
    plan = birrt(start, task.goal_config, space, rng)
    stats["plan_seconds"] += time.perf_counter() - t0
    stats["plan_iterations"] += plan.stats.iterations
    if not plan.ok:
        raise _Reject("planner")
    return path_to_actions(plan.path, cfg.planner.resolution)


def _along(path_actions: np.ndarray, start: np.ndarray, frac: float) -> np.ndarray:
    """The state a fraction ``frac`` of the way along an action sequence from ``start``."""
    k = int(frac * len(path_actions))
    return start + path_actions[:k].sum(0)


def _their_goal(task, rng, tries: int = 50):
    """``task`` with its goal and target drawn by Ha et al.'s recipe (within the limits and
    clear under the capsules; the start unchanged)."""
    from dgmap.world import kinematics, theirs

    with theirs.TheirRecipe(task.base_poses[0]) as recipe:
        for _ in range(tries):
            q = recipe.draw(rng)[None]
            if ur5.check_limits(q).all() and collision.first_collision(
                    collision.arm_segments(q, task.base_poses)[:, None]) is None:
                return replace(task, goal_config=q,
                               target_eff_poses=kinematics.ee_pose(q, task.base_poses))
    raise _Reject("their_goal")


def _single_start(task, cfg, rng, stats):
    """(start state, lead-in actions) of a single-arm episode of a random variant."""
    variant = int(rng.choice(len(cfg.variants), p=cfg.variants))
    goal, start = task.goal_config, task.start_config
    space = JointSpace(task.base_poses, cfg.planner)
    lead = np.zeros((0, 1, 6))
    if variant == 1:  # perturbed: a point on the expert path plus noise
        ref = _expert_actions(task, start, cfg, rng, stats)
        start = _along(ref, start, rng.uniform(0.1, 0.9)) + rng.normal(0, cfg.perturb_std, start.shape)
    elif variant == 2:  # near the goal
        start = goal + rng.normal(0, cfg.near_goal_std, goal.shape)
    elif variant == 3:  # moving away from the goal, from somewhere on the expert path
        ref = _expert_actions(task, start, cfg, rng, stats)
        begin = _along(ref, start, rng.uniform(0.0, 0.9))
        away = begin - goal
        away /= max(np.abs(away).max(), 1e-9)
        n = int(rng.integers(cfg.lead_in[0], cfg.lead_in[1] + 1))
        step = cfg.world.max_joint_step * rng.uniform(0.5, 1.0)
        lead = np.broadcast_to(away * step, (n, 1, 6)) + rng.normal(0, 0.2 * step, (n, 1, 6))
        lead = np.clip(lead, -cfg.world.max_joint_step, cfg.world.max_joint_step)
        states = begin + np.cumsum(lead, axis=0)
        if space.first_hit(np.concatenate([begin[None], states])) >= 0:
            raise _Reject("lead_in")
        start = begin
    if space.first_hit(start[None]) >= 0:
        raise _Reject("start")
    return variant, start, lead


def _independent_plans(task, cfg, rng, stats) -> tuple[np.ndarray, int | None]:
    """The arms' own single-arm expert plans executed together: the states ``(N, T + 1, 6)``
    (an arm that has arrived waits at its goal) and the index of their first colliding state,
    or None where they do not collide."""
    actions = []
    for i in range(task.n_arms):
        solo = tasks.Task(task.id, task.base_poses[i:i + 1], task.start_config[i:i + 1],
                          task.goal_config[i:i + 1], task.target_eff_poses[i:i + 1], 0.0)
        actions.append(_expert_actions(solo, solo.start_config, cfg, rng, stats)[:, 0])
    horizon = max(len(a) for a in actions)
    q = np.stack([np.concatenate([task.start_config[i][None],
                                  task.start_config[i] + np.cumsum(np.pad(a, ((0, horizon - len(a)), (0, 0))), 0)])
                  for i, a in enumerate(actions)])
    hit = collision.first_collision(collision.arm_segments(q, task.base_poses[:, None]))
    return q, (None if hit is None else hit.step)


def independent_plans(task, rng, cfg: CollectConfig | None = None) -> tuple[np.ndarray, int | None] | None:
    """The arms' own single-arm expert plans (BiRRT, each arm alone) executed side by side in
    time, the test the dual-arm data uses to find conflicting tasks: the states ``(N, T + 1, 6)``
    and the index of their first colliding state (None: they do not collide); None where some
    arm's own plan is not found."""
    cfg = cfg or CollectConfig(kind="dual")
    try:
        return _independent_plans(task, cfg, rng, {"plan_seconds": 0.0, "plan_iterations": 0})
    except _Reject:
        return None


def conflict_lead(q: np.ndarray, hit: int, cfg: CollectConfig, rng) -> np.ndarray:
    """The lead-in of a conflict episode: the independent plans' actions up to a random gap
    of ``conflict_gap`` steps before their first colliding state ``hit``, ``(L, N, 6)``."""
    gap = int(rng.integers(cfg.conflict_gap[0], cfg.conflict_gap[1] + 1))
    steps = max(hit - gap, 0)
    return np.diff(q[:, :steps + 1], axis=1).transpose(1, 0, 2)


def yield_actions(q: np.ndarray, start: int, base_poses: np.ndarray, max_wait: int) -> np.ndarray | None:
    """A yield episode's expert from state ``start`` of the arms' own plans ``q`` ``(2, T + 1, 6)``:
    the arm farther from its goal (joint distance) waits, the other carries on along its own
    plan; after the fewest steps of waiting (1..``max_wait``) that make the two clear of each
    other, the waiting arm follows its own plan too. ``(T', 2, 6)`` actions, or None."""
    rest = np.abs(q[:, -1] - q[:, start]).sum(-1)
    yielder = int(np.argmax(rest))
    goer = 1 - yielder
    own = [q[i, start:] for i in range(2)]
    for wait in range(1, max_wait + 1):
        y = np.concatenate([np.repeat(own[yielder][:1], wait, 0), own[yielder]])
        g = own[goer]
        length = max(len(y), len(g))
        y, g = _held(y, length), _held(g, length)
        states = np.stack([y, g] if yielder == 0 else [g, y])
        if collision.first_motion_collision(states, base_poses) is None:
            return np.diff(states, axis=1).transpose(1, 0, 2)
    return None


class _BesideParked(JointSpace):
    """The joint space of one arm (``moving``, index in ``base_poses``) beside another arm held
    at ``parked`` ``(6,)``: the planner moves only the first, every check sees both."""

    def __init__(self, base_poses: np.ndarray, moving: int, parked: np.ndarray, config: BiRRTConfig):
        super().__init__(base_poses, config)
        self.moving, self.parked = moving, np.asarray(parked, np.float64)

    def _both(self, states: np.ndarray) -> np.ndarray:
        out = np.empty((len(states), 2, 6))
        out[:, self.moving], out[:, 1 - self.moving] = states[:, 0], self.parked
        return out

    def first_hit(self, states: np.ndarray, start: np.ndarray | None = None) -> int:
        return super().first_hit(self._both(states), None if start is None else self._both(start[None])[0])


def give_way_actions(q: np.ndarray, start: int, base_poses: np.ndarray, ego: int,
                     cfg: CollectConfig, rng, stats) -> np.ndarray | None:
    """A give_way episode's expert from state ``start`` of the arms' own plans ``q``
    ``(2, T + 1, 6)``: the other arm does not yield (it carries on along its own plan and stays
    at its goal), and the ``ego`` gets out of its way. The ego moves to a spot that the other
    arm's whole remaining motion passes clear of: back along the way it came
    (``give_way_backoff`` steps, in that order) or, failing that, straight to a random
    configuration near where it is (``give_way_radii``, the smallest first); it waits there the
    fewest steps after which its path to the goal clears the other arm's motion, then goes. The
    path is a BiRRT to its goal with the other arm parked at its own goal, so the two stay clear
    once both have arrived. Every state and motion of both arms is checked, at the expert's
    margin. ``(T', 2, 6)`` actions, or None if no escape works."""
    other, res, margin = 1 - ego, cfg.planner.resolution, cfg.planner.margin
    going = q[other, start:]                        # the other's own plan from here, then its goal
    here = q[ego, start]
    alone = JointSpace(base_poses[ego:ego + 1], cfg.planner)      # self and floor contacts
    backs = list(dict.fromkeys(min(b, start) for b in cfg.give_way_backoff))
    escapes = [q[ego, start - b:start + 1][::-1] for b in backs]
    for radius in cfg.give_way_radii:
        spots = np.clip(here + rng.uniform(-radius, radius, (cfg.give_way_samples, 6)),
                        -ur5.JOINT_LIMITS, ur5.JOINT_LIMITS)
        escapes += [alone.interpolate(here[None], spot[None], include_start=True)[:, 0] for spot in spots]
    # which escapes (the move, then holding still) the other arm's motion passes clear of
    horizon = max(len(going), max(len(e) for e in escapes))
    hold = np.stack([_held(e, horizon) for e in escapes])
    clear = collision.pair_table(hold, base_poses[ego], _held(going, horizon)[None], base_poses[other],
                                 margin)[:, 0] == collision.NO_HIT
    # a short budget: a spot the BiRRT cannot leave quickly is rarely the only one
    space = _BesideParked(base_poses, ego, q[other, -1],
                          replace(cfg.planner, max_iters=min(cfg.planner.max_iters, 500)))
    tries = 0
    for k in np.flatnonzero(clear):
        escape = escapes[k]
        hit = (alone.first_hit(escape[1:, None], start=escape[:1]) if len(escape) > 1
               else alone.first_hit(escape[:, None]))
        if hit >= 0:
            continue
        tries += 1
        if tries > 2:
            return None
        t0 = time.perf_counter()
        plan = birrt(escape[-1:], q[ego, -1][None], space, rng)
        stats["plan_seconds"] += time.perf_counter() - t0
        stats["plan_iterations"] += plan.stats.iterations
        if not plan.ok:
            continue
        onward = escape[-1] + np.cumsum(path_to_actions(plan.path, res)[:, 0], 0)
        for wait in range(len(going) + 1):
            mine = np.concatenate([escape, np.repeat(escape[-1:], wait, 0), onward])
            length = max(len(mine), len(going))
            both = np.empty((2, length, 6))
            both[ego], both[other] = _held(mine, length), _held(going, length)
            if collision.first_motion_collision(both, base_poses, margin) is None:
                return np.diff(both, axis=1).transpose(1, 0, 2)
    return None


def _held(states: np.ndarray, length: int) -> np.ndarray:
    """``states`` ``(T, 6)`` then the last one held until ``length`` states."""
    return np.concatenate([states, np.repeat(states[-1:], length - len(states), 0)])


def _attempt(cfg: CollectConfig, slot: int, rng, stats):
    """(task, variant, world rollout, lead-in steps, labelled arms) of one attempt, or _Reject.
    The labelled arms are those whose streams are demonstrations (None: every arm); in a
    give_way episode only the ego's: the other arm's own plan is context."""
    task_id = f"{cfg.kind}-s{cfg.seed}-{slot:07d}"
    expert, labelled = None, None
    if cfg.kind == "single":
        task = tasks.generate_task(1, "easy", rng, task_id)
        if cfg.theirs_goals and rng.uniform() < cfg.theirs_goals:  # (no draw at 0: same data)
            task = _their_goal(task, rng)
        variant, start, lead = _single_start(task, cfg, rng, stats)
    elif cfg.kind == "dual":
        task = tasks.generate_task(2, (cfg.dual_min_difficulty, 1.0), rng, task_id)
        q, hit = _independent_plans(task, cfg, rng, stats)
        if hit is None and rng.uniform() >= cfg.dual_free_keep:
            raise _Reject("no_conflict")
        variant, start, lead = 0, task.start_config, np.zeros((0, 2, 6))
        if hit is not None:
            kind = int(rng.choice(4, p=cfg.dual_variants))
            if kind:
                lead = conflict_lead(q, hit, cfg, rng)
                variant = dataset.VARIANTS.index(("conflict", "yield", "give_way")[kind - 1])
            if kind == 2:
                expert = yield_actions(q, len(lead), task.base_poses, cfg.max_wait)
                if expert is None:
                    raise _Reject("yield")
            elif kind == 3:
                ego = int(rng.integers(2))
                expert = give_way_actions(q, len(lead), task.base_poses, ego, cfg, rng, stats)
                if expert is None:
                    raise _Reject("give_way")
                labelled = (ego,)
    else:
        n = int(rng.choice(cfg.multi_arms))
        bucket = str(rng.choice(list(tasks.BUCKETS)))
        task = tasks.generate_task(n, bucket, rng, task_id)
        variant, start, lead = 0, task.start_config, np.zeros((0, n, 6))
    lead_end = start + lead.sum(0)
    if expert is None:
        expert = _expert_actions(task, lead_end, cfg, rng, stats)
    actions = np.concatenate([lead, expert])
    task = replace(task, start_config=start)
    with World(task, cfg.world) as world:
        if world.at_target().all():
            raise _Reject("at_target")
        roll = world.rollout(actions)
    if roll.collision is not None or not roll.success or len(roll.executed) <= len(lead):
        raise _Reject("replay")
    return task, variant, roll, len(lead), labelled


def _record(task, variant, roll, n_lead, labelled, cfg) -> dict:
    """One stream per arm: observations, labels and the task, padded to the kind's max arms.
    Steps before ``n_lead``, and every step of an arm not in ``labelled`` (None: all), are
    recorded with ``expert = False``."""
    states = roll.states[:-1]  # the state before each action
    n, steps = task.n_arms, len(roll.executed)
    others = cfg.max_arms - 1
    streams = []
    for i in range(n):
        obs = observation.arm_observation(states[:, i], task.base_poses[i], task.target_eff_poses[i])
        s = {
            "obs": obs, "goal_delta": task.goal_config[i] - states[:, i],
            "action": roll.executed[:, i], "reward": roll.reward[:, i],
            "terminal": np.arange(steps) == steps - 1,
            "expert": (np.arange(steps) >= n_lead) & (labelled is None or i in labelled),
        }
        if others:
            o_obs = np.full((steps, others, observation.LAYOUTS["paper"]), np.nan)
            o_goal = np.full((steps, others, 6), np.nan)
            for k, j in enumerate(j for j in range(n) if j != i):
                o_obs[:, k] = observation.arm_observation(states[:, j], task.base_poses[j],
                                                          task.target_eff_poses[j], task.base_poses[i])
                o_goal[:, k] = task.goal_config[j] - states[:, j]
            s["others_obs"], s["others_goal_delta"] = o_obs, o_goal
        pad = cfg.max_arms - n

        def padded(a):
            return np.concatenate([a, np.full((pad, a.shape[1]), np.nan)])

        s["meta"] = {"ego": i, "n_arms": n, "variant": variant, "difficulty": task.difficulty,
                     "base_poses": padded(task.base_poses), "start_config": padded(task.start_config),
                     "goal_config": padded(task.goal_config),
                     "target_eff_poses": padded(task.target_eff_poses)}
        streams.append(s)
    return {"streams": streams, "steps": steps}


def _first_kept(cfg: CollectConfig, slot: int, stats: dict):
    """The first attempt of ``slot`` that yields a demonstration (``_attempt``'s tuple) or None."""
    for attempt in range(cfg.max_attempts):
        stats["attempts"] += 1
        rng = _rng(cfg, slot, attempt)
        try:
            return _attempt(cfg, slot, rng, stats)
        except (_Reject, TaskError) as e:
            reason = str(e) if isinstance(e, _Reject) else "task"
            stats["rejects"][reason] = stats["rejects"].get(reason, 0) + 1
    return None


def _new_stats(slot: int) -> dict:
    return {"slot": slot, "attempts": 0, "rejects": {}, "plan_seconds": 0.0, "plan_iterations": 0}


def run_slot(cfg: CollectConfig, slot: int) -> tuple[dict | None, dict]:
    """The demonstration of one slot (or None) and its statistics."""
    stats = _new_stats(slot)
    t0 = time.perf_counter()
    kept = _first_kept(cfg, slot, stats)
    rec = None if kept is None else _record(*kept, cfg)
    stats.update(kept=rec is not None, steps=rec["steps"] if rec else 0,
                 seconds=time.perf_counter() - t0)
    return rec, stats


HELDOUT_SEED = 10_000
"""Collection seeds from here on are held out: training data uses the profile's seed (0)."""


HELDOUT_VARIANTS = ("conflict", "yield", "give_way")


def conflict_demonstrations(count: int, seed: int = 0, progress: bool = False,
                            cfg: CollectConfig | None = None, variant: str = "give_way") -> list[tuple]:
    """``count`` held-out dual-arm conflict episodes, ``[(task, states (T + 1, 2, 6), n_lead)]``:
    the same generator as the dual-arm data (every episode of ``variant``) under the collection
    seed ``HELDOUT_SEED + seed``, so no task is one the models were trained on. ``states[n_lead]``
    is where the expert takes over, a few steps before the arms' own plans would collide. In a
    give_way episode the arms are ordered so that arm 0 is the ego that gives way and arm 1 the
    other, which follows its own single-arm plan throughout."""
    if variant not in HELDOUT_VARIANTS:
        raise CollectError(f"unknown conflict variant {variant!r}: expected one of "
                           f"{', '.join(HELDOUT_VARIANTS)}")
    mix = tuple(float(v == variant) for v in ("plain",) + HELDOUT_VARIANTS)
    cfg = cfg or CollectConfig(kind="dual", seed=HELDOUT_SEED + seed, dual_free_keep=0.0,
                               dual_variants=mix)
    if cfg.kind != "dual" or cfg.seed < HELDOUT_SEED:
        raise CollectError(f"held-out conflict episodes need kind 'dual' and a seed of at least "
                           f"{HELDOUT_SEED}, got {cfg.kind!r} and {cfg.seed}")
    out, slot = [], 0
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=count, desc=f"held-out {variant} states", unit="state")
    while len(out) < count:
        kept = _first_kept(cfg, slot, _new_stats(slot))
        slot += 1
        if kept is None or kept[1] != dataset.VARIANTS.index(variant):
            continue
        task, _, roll, n_lead, labelled = kept
        states = roll.states
        if labelled is not None and labelled[0] != 0:     # the ego first
            order = [labelled[0], 1 - labelled[0]]
            task = replace(task, base_poses=task.base_poses[order], start_config=task.start_config[order],
                           goal_config=task.goal_config[order],
                           target_eff_poses=task.target_eff_poses[order])
            states = states[:, order]
        out.append((task, states, n_lead))
        if bar is not None:
            bar.update()
    if bar is not None:
        bar.close()
    return out


# --------------------------------------------------------------------------------------------
# Shards


def _shard_path(out: Path, shard: int) -> Path:
    return out / "shards" / f"shard_{shard:06d}.npz"


def run_shard(settings: dict, shard: int) -> dict:
    """Every slot of one shard: arrays ready to write, plus per-slot statistics."""
    cfg = CollectConfig.from_settings(settings)
    slots = range(shard * cfg.shard_size, (shard + 1) * cfg.shard_size)
    streams, stream_slot, stats = [], [], []
    for slot in slots:
        rec, st = run_slot(cfg, slot)
        stats.append(st)
        if rec is not None:
            streams.extend(rec["streams"])
            stream_slot.extend([slot] * len(rec["streams"]))
    arrays = {"stream_slot": np.array(stream_slot, dtype=np.int64),
              "n_kept": np.array(len(set(stream_slot))),
              "stream_length": np.array([len(s["obs"]) for s in streams], dtype=np.int64)}
    keys = [k for k in dataset.STEP_KEYS + dataset.OTHER_KEYS if streams and k in streams[0]]
    for k in keys:
        arrays[k] = np.concatenate([s[k] for s in streams])
    for k in dataset.META_KEYS[1:]:
        if streams:
            arrays[f"meta_{k}"] = np.array([s["meta"][k] for s in streams])
    arrays["stats_json"] = np.array(json.dumps(stats))
    return arrays


def _write_shard(out: Path, shard: int, arrays: dict) -> None:
    path = _shard_path(out, shard)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, path)


def _read_shard(out: Path, shard: int) -> dict | None:
    path = _shard_path(out, shard)
    if not path.exists():
        return None
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


# --------------------------------------------------------------------------------------------
# The whole collection


def _warm_kernels() -> None:
    """Compile (or load from cache) the numba kernels once before workers start."""
    task = next(tasks.generate_tasks(2, "easy", 1, seed=0, split="val"))
    JointSpace(task.base_poses).first_hit(task.start_config[None])


def collect(cfg: CollectConfig, episodes: int, out: str | Path, workers: int = 1,
            backend: str = "process", manifest: str | Path | None = None,
            command: str | None = None, progress: bool = True) -> Path:
    """Collect until ``episodes`` demonstrations are kept; returns the dataset's path
    (``out/dataset.zarr``). Finished shards in ``out/shards`` are reused on a rerun. With a
    ``manifest``, ``out`` must lie inside its folder (checked before any work)."""
    if episodes < 1:
        raise CollectError(f"--episodes must be at least 1, got {episodes}")
    check_request(backend, workers, CollectError)
    out = Path(out)
    if manifest:
        from dgmap import manifest as mf

        mf.check_inside(manifest, out)
    claim_folder(out, "collect.json", cfg.settings(), "collection", CollectError)
    _warm_kernels()
    settings = cfg.settings()
    done: dict[int, dict] = {}
    shard = 0
    while (s := _read_shard(out, shard)) is not None:
        done[shard] = s
        shard += 1
    bar = _progress(progress, episodes)
    totals = np.sum([_shard_totals(a) for a in done.values()], axis=0).tolist() if done else [0, 0]
    _update_bar(bar, done, episodes, totals)
    try:
        with Runner(partial(run_shard, settings), backend, workers) as runner:
            while _kept(done) < episodes:
                # Slots keep a demonstration nearly always (each has max_attempts tries).
                rate = max(_kept(done) / (len(done) * cfg.shard_size), 0.2) if done else 1.0
                missing = episodes - _kept(done)
                wave = max(workers, int(np.ceil(missing / (rate * cfg.shard_size))))
                todo = [k for k in range(wave + len(done) + 1) if k not in done][:wave]
                for k, arrays in runner.map(todo):
                    _write_shard(out, k, arrays)
                    done[k] = arrays
                    totals = [a + b for a, b in zip(totals, _shard_totals(arrays))]
                    _update_bar(bar, done, episodes, totals)
    finally:
        if bar is not None:
            bar.close()
    path = _merge(out, done, episodes, cfg)
    if manifest:
        data = dataset.load_dataset(path)
        mf.record(manifest, f"dataset-{cfg.kind}-s{cfg.seed}", "dataset", path,
                  episodes=episodes, streams=data.n_streams, steps=data.n_steps,
                  command=command, params={**settings, "episodes": episodes})
    return path


def _kept(done: dict[int, dict]) -> int:
    """Kept demonstrations in the shards done so far, counting only the unbroken prefix."""
    total, k = 0, 0
    while k in done:
        shard = done[k]
        total += int(shard["n_kept"]) if "n_kept" in shard else len(np.unique(shard["stream_slot"]))
        k += 1
    return total


def _progress(enabled: bool, episodes: int):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=episodes, desc="demonstrations", unit="ep")


def _shard_totals(arrays: dict) -> tuple[int, int]:
    """(planned attempts, kept slots) of one shard: dual tasks skipped for having no conflict
    are choices, not expert failures."""
    stats = json.loads(str(arrays["stats_json"]))
    return (sum(s["attempts"] - s["rejects"].get("no_conflict", 0) for s in stats),
            sum(s["kept"] for s in stats))


def _update_bar(bar, done, episodes, totals) -> None:
    if bar is None:
        return
    attempts, kept = totals
    bar.n = min(_kept(done), episodes)
    elapsed = bar.format_dict["elapsed"] or 1e-9
    bar.set_postfix(expert_success=f"{kept / max(attempts, 1):.2f}", shards=len(done),
                    rate=f"{kept / elapsed:.1f}/s")
    bar.refresh()


def _merge(out: Path, done: dict[int, dict], episodes: int, cfg: CollectConfig) -> Path:
    """The first ``episodes`` kept demonstrations, in slot order, as one zarr store."""
    parts, kept = [], 0
    for k in sorted(done):
        arrays = done[k]
        slots = arrays["stream_slot"]
        uniq = np.unique(slots)
        take = uniq[: max(0, episodes - kept)]
        n_streams = int(np.isin(slots, take).sum())  # streams of one slot are contiguous
        parts.append((arrays, n_streams))
        kept += len(take)
        if kept >= episodes:
            break
    data: dict[str, list] = {}
    meta: dict[str, list] = {k: [] for k in dataset.META_KEYS}
    lengths = []
    for arrays, n_streams in parts:
        length = arrays["stream_length"][:n_streams]
        steps = int(length.sum())
        lengths.append(length)
        for k in dataset.STEP_KEYS + dataset.OTHER_KEYS:
            if k in arrays:
                data.setdefault(k, []).append(arrays[k][:steps])
        meta["source"].append(arrays["stream_slot"][:n_streams])
        for k in dataset.META_KEYS[1:]:
            if f"meta_{k}" in arrays:
                meta[k].append(arrays[f"meta_{k}"][:n_streams])
    cast = {"terminal": bool, "expert": bool}
    data_out = {k: np.concatenate(v).astype(cast.get(k, np.float32)) for k, v in data.items()}
    meta_out = {"episode_ends": np.cumsum(np.concatenate(lengths)).astype(np.int64)}
    for k, v in meta.items():
        arr = np.concatenate(v)
        meta_out[k] = arr.astype(np.int64) if k in ("source", "ego", "n_arms", "variant") else arr
    attrs = {"dgmap_dataset": 1, "kind": cfg.kind, "episodes": episodes,
             "settings": cfg.settings(), "variants": list(dataset.VARIANTS),
             "layout": "see dgmap/dataset.py", "quat_convention": observation.CONVENTION}
    return dataset.write_dataset(out / "dataset.zarr", data_out, meta_out, attrs)


def shard_stats(out: str | Path) -> list[dict]:
    """Per-slot statistics of every finished shard (attempts, rejects, planning time, steps)."""
    out, stats, k = Path(out), [], 0
    while (s := _read_shard(out, k)) is not None:
        stats.extend(json.loads(str(s["stats_json"])))
        k += 1
    return stats


@dataclass(frozen=True)
class CollectProfile:
    """Expert data: kept demonstrations per kind, and where the work runs."""

    single: int
    """Single-arm demonstrations (the single-arm model's data), recovery episodes included."""
    dual: int
    """Dual-arm demonstrations (two streams each: the dual-arm model's data)."""
    multi: int
    """3-4 arm demonstrations, for the extended-data baseline only."""
    workers: int
    backend: str = "process"
    theirs_goals: float = 0.0
    """Share of single-arm demonstrations whose goal is drawn by Ha et al.'s recipe
    (:attr:`CollectConfig.theirs_goals`)."""



def collect_all(plan: CollectProfile, data_dir: str | Path, seed: int = 0,
                workers: int | None = None, manifest: str | Path | None = None,
                progress: bool = True, name: str = "") -> dict[str, dict]:
    """Collect the three datasets of a profile's ``plan`` (``dgmap.experiments.profiles.collect``)
    into ``data_dir/<kind>``; ``name`` (the profile's) goes into the manifest's command.

    Returns per kind: ``{"path", "seconds", "episodes"}``. Reruns resume.
    """
    out = {}
    for kind in KINDS:
        episodes = getattr(plan, kind)
        t0 = time.perf_counter()
        extra = {"theirs_goals": plan.theirs_goals} if kind == "single" and plan.theirs_goals else {}
        path = collect(CollectConfig(kind=kind, seed=seed, **extra), episodes, Path(data_dir) / kind,
                       workers=workers or plan.workers, backend=plan.backend, manifest=manifest,
                       command=f"dgmap.data.collect.collect_all(profiles.collect({name!r}), seed={seed})",
                       progress=progress)
        out[kind] = {"path": path, "seconds": time.perf_counter() - t0, "episodes": episodes}
    return out
