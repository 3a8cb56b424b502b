"""Pick-and-place trials (the paper's Table 4): four UR5 arms bin K objects each into a shared
tote, all at once, each in its own phase of its cycles.

The scene is Ha et al.'s demo: arms at (+-0.6, +-0.6, 0.01), yaw 0 where x > 0 and pi
otherwise; each arm's first object on the floor at (1, 0), (0, -1), (0, 1), (-1, 0), the others
(``objects_per_arm`` K > 1) in a row 0.2 m apart from there (:func:`object_places`); the tote in
the middle; the grasp point released 0.5 m over (+-0.2, +-0.2). A trial draws each object (of
seven) and its yaw and the arms' start configurations (home + U(-0.4, 0.4) per joint, redrawn
while any arm collides or has its EE below 0.2 m) from ``(seed, trial)``.

One waiting rule for every planner (:func:`wait_rule`): an arm that follows a script (any arm in
a scripted phase; every arm of ``scripted-waits``) holds while its next actions would run into
another arm's, the lower index going first. No planner may pause a scripted arm otherwise.

Success: every cycle ends and every object lies in the tote. Failures: ``collision`` (arm-arm,
self or floor, by the world's capsule checks, as in the benchmark), ``knocked`` (an object not
yet picked moved: its grasp point more than :data:`KNOCK_TOL` from where it lay), ``outside``
(an object ended outside the tote), ``no progress`` (no arm's phase advanced for
``no_progress_steps``), ``timeout`` (the step limit), ``error`` (the planner raised). What the
kit itself guarantees (a start clear of collisions, the object between the fingers when they
close, the object over the tote when released) is asserted: :class:`InvariantError`.
"""

from __future__ import annotations

import json
import os
import pickle
import time
import zlib
from dataclasses import asdict, dataclass, field
from functools import partial
from pathlib import Path

import numpy as np

from dgmap.errors import DgmapError
from dgmap.pickplace import assets
from dgmap.pickplace.cycle import Cycle, GraspError, arm_phases
from dgmap.planner.loop import joint_line
from dgmap.pickplace.scene import PHYSICS_PER_STEP, Placement, Scene
from dgmap.runner import Runner, check_request, claim_folder
from dgmap.world import collision, kinematics, ur5
from dgmap.world.env import World, WorldConfig
from dgmap.world.tasks import Task

ARM_XY = ((0.6, 0.6), (0.6, -0.6), (-0.6, 0.6), (-0.6, -0.6))
OBJECT_XY = ((1.0, 0.0), (0.0, -1.0), (0.0, 1.0), (-1.0, 0.0))
DUMP_XY = ((0.2, 0.2), (0.2, -0.2), (-0.2, 0.2), (-0.2, -0.2))
SCENES = {
    # Ha et al.'s layout, the paper's: each arm's object on its own side, its dump point over its
    # own quarter of the tote; no arm's straight path crosses another's.
    "paper": (OBJECT_XY, DUMP_XY),
    # Coordination needed: the two arms of each side reach past each other for their objects,
    # one far and one near (arm 0, at x = +0.6, picks at (-0.1, 0.95); arm 2, at x = -0.6, at
    # (0.1, 0.55); the same at y < 0), so their approaches (a planner phase) cross while their
    # grasps do not touch (all four arms at their approach, pregrasp, grasp and lift poses at once
    # are collision-free in trials 0-9 of seed 0); the dump points are the paper's.
    "staggered": (((-0.1, 0.95), (-0.1, -0.95), (0.1, 0.55), (0.1, -0.55)), DUMP_XY),
}
"""Pick-and-place layouts by name (``dgmap pickplace --scene``): per arm its first object's place
and its dump point over the tote."""
ROW_STEP = 0.2
"""Metres between the objects of one arm's row (Ha et al.'s ``create_target_xyss``: 0.2 m)."""
ROWS = {
    # Ha et al.'s rows run outwards along the same lines from 1.0 m (1.0, 1.2, 1.4); at 1.4 m arm
    # 0 has no approach IK for three of the seven objects, so the kit's rows run inwards from
    # 1.0 m (1.0, 0.8, 0.6): every object has a grasp at every place of them
    # (tools/pickplace_rows.py; docs/pickplace.md).
    "paper": ((-1.0, 0.0), (0.0, 1.0), (0.0, -1.0), (1.0, 0.0)),
    # the far arm's row runs back towards it along its far line, the near arm's towards it along
    # its near line: the first objects cross as before, the later ones less
    "staggered": ((1.0, 0.0), (1.0, 0.0), (-1.0, 0.0), (-1.0, 0.0)),
}
"""Per layout and arm, the direction of its row of objects from its first."""
KNOCK_TOL = 0.005
"""Metres: an object not yet picked whose grasp point moved more than this since it settled
was knocked (by a carried or a dropped object; the arms and grippers touch nothing)."""
NO_PROGRESS_STEPS = 600
"""Control steps (30 s) without any arm's phase advancing before a trial ends as ``no
progress``: a deadlock then costs seconds, not the step limit's minutes. At 300, Baseline-LD's
slowest successes were cut (2 of its 4 such trials on the paper's layout finish at 904 and 935
steps with no limit; at 600 both do): docs/pickplace.md."""
PLANNERS = ("dgmap", "dgmap-ql", "baseline-ed", "baseline-ld", "baseline-ed-bc", "baseline-ld-bc",
            "no-search", "scripted", "scripted-waits")
"""``scripted``: no learned planner, the planner phases are straight joint moves too, blind to
the other arms (only the arms in scripted phases wait, under the rule, as with every planner).
``scripted-waits``: the same straight moves, every arm under the waiting rule in every phase:
the control that only waits."""
FAILURES = ("collision", "knocked", "outside", "no progress", "timeout", "error")


class PickPlaceError(DgmapError):
    pass


class InvariantError(PickPlaceError):
    """Something the kit guarantees by construction was false: a bug of the kit, not a failure
    of the planner (never recorded as a trial's failure)."""


def base_poses() -> np.ndarray:
    """``(4, 7)`` the arms' base poses."""
    poses = []
    for x, y in ARM_XY:
        yaw = 0.0 if x > 0 else np.pi
        poses.append([x, y, 0.01, 0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])
    return np.array(poses)


@dataclass(frozen=True)
class PickPlaceConfig:
    """What a pick-and-place run is; two runs with equal configs give the same trials."""

    seed: int = 0
    max_steps: int | None = None
    """Control steps (20 Hz) before a trial times out; None: 3000 (150 s) per object of an arm."""
    pos_tolerance: float = 0.2
    """Metres: a planner phase is over within this of its target (the paper's DG-MAP: 0.2)."""
    rot_tolerance: float = 0.5
    settle_steps: int = 240
    """Physics steps (1 s) after the last cycle, before the objects are judged."""
    scene: str = "paper"
    """The layout (:data:`SCENES`): ``paper`` (Ha et al.'s) or ``staggered`` (approaches that cross)."""
    objects_per_arm: int = 1
    """K: objects per arm, binned in K cycles one after the other (the paper's table: 1)."""
    no_progress_steps: int = NO_PROGRESS_STEPS

    def __post_init__(self):
        _scene(self.scene)
        if int(self.objects_per_arm) != self.objects_per_arm or self.objects_per_arm < 1:
            raise PickPlaceError(f"objects_per_arm must be a whole number of at least 1, got "
                                 f"{self.objects_per_arm!r}")
        if self.max_steps is not None and self.max_steps < 1:
            raise PickPlaceError(f"max_steps must be at least 1, got {self.max_steps}")
        if self.no_progress_steps < 1:
            raise PickPlaceError(f"no_progress_steps must be at least 1, got {self.no_progress_steps}")

    @property
    def step_limit(self) -> int:
        return self.max_steps or 3000 * self.objects_per_arm

    def world(self) -> WorldConfig:
        return WorldConfig(pos_tolerance=self.pos_tolerance, rot_tolerance=self.rot_tolerance,
                           max_steps=self.step_limit)


@dataclass
class Trial:
    id: str
    start: np.ndarray
    placements: list[Placement]
    cycles: list[Cycle] = field(default_factory=list)


def trial_id(seed: int, k: int, scene: str = "paper", objects_per_arm: int = 1) -> str:
    """The name of trial ``k`` of ``seed`` in ``scene`` with ``objects_per_arm`` (its files' stem)."""
    parts = ["pickplace"] + ([scene] if scene != "paper" else []) + (
        [f"k{objects_per_arm}"] if objects_per_arm != 1 else []) + [f"s{seed}", f"{k:05d}"]
    return "-".join(parts)


DUMP_SHIFTS = ((0.0, 0.0), (0.1, 0.0), (0.0, 0.1))
"""Metres towards the tote's centre (in x, in y) of an arm's dump point in its cycles 0, 1, 2
(then again): with several objects per arm each lands beside the last rather than on it."""


def dump_points(scene: str, objects_per_arm: int = 1) -> list[list[tuple[float, float]]]:
    """Per arm, the dump point of each of its cycles in ``scene``: its own (:data:`SCENES`),
    shifted by :data:`DUMP_SHIFTS` towards the tote's centre from the second cycle on."""
    return [[(round(float(x - np.sign(x) * DUMP_SHIFTS[m % 3][0]), 6),
              round(float(y - np.sign(y) * DUMP_SHIFTS[m % 3][1]), 6))
             for m in range(objects_per_arm)] for x, y in _scene(scene)[1]]


def object_places(scene: str, objects_per_arm: int = 1) -> list[list[tuple[float, float]]]:
    """Per arm, the places of its objects in ``scene``: its first (:data:`SCENES`), then along
    its row (:data:`ROWS`) every :data:`ROW_STEP` metres."""
    first = _scene(scene)[0]
    return [[(round(x + m * ROW_STEP * dx, 6), round(y + m * ROW_STEP * dy, 6))
             for m in range(objects_per_arm)]
            for (x, y), (dx, dy) in zip(first, ROWS[scene])]


def _scene(scene: str) -> tuple:
    if scene not in SCENES:
        raise PickPlaceError(f"unknown scene {scene!r}: expected one of {', '.join(SCENES)}")
    return SCENES[scene]


def make_trial(seed: int, k: int, step: float = 0.02, scene: str = "paper",
               objects_per_arm: int = 1) -> Trial:
    """Trial ``k`` of ``seed`` in ``scene`` (:data:`SCENES`) with ``objects_per_arm`` objects per
    arm: objects, yaws and start configurations drawn from ``SeedSequence([seed, 4, k])`` (the
    same draws in every scene; with one object per arm, the draws of the paper's table),
    redrawn (same stream) until every arm has a grasp and a dump pose that work for each of its
    objects. The placements run arm by arm: arm i's objects are ``i * K`` to ``i * K + K - 1``."""
    dumps = dump_points(scene, objects_per_arm)
    places = object_places(scene, objects_per_arm)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 4, k]))
    bases = base_poses()
    names = sorted(assets.OBJECTS)
    K = objects_per_arm
    for _ in range(100):
        placements = [Placement(str(rng.choice(names)), xy, float(rng.uniform(0, np.pi)))
                      for row in places for xy in row]
        try:
            cycles = [Cycle(i, *arm_phases(bases[i], placements[i * K:(i + 1) * K],
                                           list(range(i * K, (i + 1) * K)), dumps[i], step))
                      for i in range(len(bases))]
        except GraspError:
            continue
        break
    else:
        raise PickPlaceError(f"trial {k} of seed {seed}: no grasps in 100 draws")
    while True:
        start = ur5.HOME + rng.uniform(-0.4, 0.4, (4, 6))
        ee = kinematics.ee_pose(start, bases)
        segs = collision.arm_segments(start, bases)
        if (ee[:, 2] > 0.2).all() and collision.first_collision(segs[:, None]) is None:
            break
    return Trial(trial_id(seed, k, scene, objects_per_arm), start, placements, cycles)


def shared_trial(seed: int, k: int, folder: str | Path | None, scene: str = "paper",
                 objects_per_arm: int = 1) -> Trial:
    """:func:`make_trial`, made once per ``folder`` for every planner that runs trial ``k``
    (``folder``/``<id>.pkl``, written atomically before the trial runs: a trial mutates its
    cycles). Drawing a trial's grasps and IK costs 2-20 s (mean 6.6 over trials 3-12 of seed 0:
    ``python bench/pickplace_draws.py``), as much as a DG-MAP trial itself; the three planners of notebook 07 share the draws.
    ``folder`` None: made here, not kept."""
    if folder is None:
        return make_trial(seed, k, scene=scene, objects_per_arm=objects_per_arm)
    path = Path(folder) / f"{trial_id(seed, k, scene, objects_per_arm)}.pkl"
    if path.exists():
        with open(path, "rb") as f:
            kept = pickle.load(f)  # the run's own file (a cache; delete the folder to redraw)
        if all(hasattr(c, "grasps") for c in kept.cycles):
            return kept
        # drawn by a kit before cycles of several objects: drawn again (the same draw) below
    trial = make_trial(seed, k, scene=scene, objects_per_arm=objects_per_arm)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        pickle.dump(trial, f)
    os.replace(tmp, path)
    return trial


def trial_task(trial: Trial) -> Task:
    """The world's task: the arms, their start and their first targets (the approach poses)."""
    goals = np.stack([c.phases[0].q for c in trial.cycles])
    targets = kinematics.ee_pose(goals, base_poses())
    return Task(trial.id, base_poses(), trial.start.copy(), goals, targets, 0.0)


def _set_targets(world: World, cycles: list[Cycle]) -> None:
    """Every arm aims at its current phase's target (:attr:`Cycle.target_q`: a scripted arm at
    the end of its scripted phase), in the search's costs and the goal-layout observation
    (q_goal - q) alike. Set before every planner call."""
    for c in cycles:
        q = c.target_q
        world.goal_config[c.arm] = q
        world.targets[c.arm] = kinematics.ee_pose(q, world.base_poses[c.arm])


def wait_rule(q: np.ndarray, base_poses: np.ndarray, plans: np.ndarray, subject,
              margin: float = 0.0) -> tuple[np.ndarray, dict[int, int]]:
    """The waiting rule, the same for every planner: each arm of ``subject`` (the arms that
    follow a script), in index order, holds still when its next actions would run into another
    arm (continuous arm-arm check over ``plans`` ``(N, H, 6)``, every arm's next actions from
    ``q`` ``(N, 6)`` as announced: a scripted arm's segment, a planner's plan, zeros past its
    end): into the motion of an arm not in ``subject`` or of one already decided, or into an arm
    of ``subject`` not yet decided standing where it is. So the lower index goes first, unless
    its way is blocked even by the other standing still. Returns the plans with the holds
    applied (a held arm's all zeros) and ``{arm: the arm it waits for}``. The plans of the arms
    not in ``subject`` are never changed."""
    plans = np.array(plans, dtype=np.float64)
    subject = sorted(set(subject))
    n, horizon = plans.shape[:2]
    # each arm's two ways, computed once: plan 0 as announced, plan 1 standing where it is
    checker = collision.PairwiseChecker(q, base_poses, horizon, margin)
    for i in range(n):
        checker.add_plans(i, np.stack([q[i] + np.cumsum(plans[i], axis=0), np.broadcast_to(q[i], (horizon, 6))]))
    way = {i: 0 for i in range(n) if i not in subject}    # decided: moving as announced
    held: dict[int, int] = {}
    for i in subject:
        if plans[i].any():
            hits = [(t, j) for j in range(n) if j != i
                    if (t := checker.pair(i, 0, j, way.get(j, 1))) != collision.NO_HIT]
            if hits:
                plans[i] = 0.0
                held[i] = min(hits)[1]
        way[i] = 1 if i in held else 0
    return plans, held


def _announced(acts: np.ndarray, fixed: dict[int, np.ndarray], horizon: int) -> np.ndarray:
    """``(N, horizon, 6)`` every arm's next actions as the rule sees them: a fixed arm's whole
    segment, a planner's plan padded with zeros (the arm stands at its plan's end)."""
    out = np.zeros((len(acts), horizon, 6))
    m = min(horizon, acts.shape[1])
    out[:, :m] = acts[:, :m]
    for i, seg in fixed.items():
        out[i] = seg[:horizon]
    return out


class ScriptedPlanner:
    """The planner phases as straight joint moves to their targets (no models, no knowledge of
    the other arms). ``waits``: every arm is under the waiting rule in every phase
    (``scripted-waits``, the control that only waits); otherwise, as with every planner, only
    the arms in scripted phases are."""

    def __init__(self, waits: bool = False):
        self.waits = waits

    def reset(self, seed: int) -> None:
        pass

    def plan(self, world: World, fixed=None):
        horizon = 16
        acts = np.stack([joint_line(world.q[i], world.goal_config[i], horizon,
                                    world.config.max_joint_step) for i in range(world.n_arms)])
        for i, seg in (fixed or {}).items():
            acts[i] = seg
        return acts, horizon, None


def _takes_segments(planner) -> bool:
    """Does ``planner`` plan around the scripted arms' segments (DG-MAP, the scripted controls)?"""
    from dgmap.planner import DGMAP

    return isinstance(planner, (DGMAP, ScriptedPlanner))


def _plan(planner, world: World, fixed: dict[int, np.ndarray]):
    """One call: DG-MAP plans around the fixed arms' segments; a planner that knows nothing of
    fixed plans plans every arm and the fixed ones execute their script instead."""
    if _takes_segments(planner):
        return planner.plan(world, fixed)
    acts, steps, record = planner.plan(world)
    acts = np.array(acts)
    for i, seg in fixed.items():
        acts[i] = seg[:acts.shape[1]]
    return acts, steps, record


def _grasp_points(trial: Trial) -> np.ndarray:
    """``(M, 3)`` each object's planned grasp point (world frame, where it was placed; the top of
    one no arm picks)."""
    out = np.array([[p.xy[0], p.xy[1], p.spec.height] for p in trial.placements])  # unpicked: its top
    for c in trial.cycles:
        for k, ph in enumerate(c.phases):
            if ph.kind == "grip" and ph.close:
                out[ph.obj] = c.grasps[ph.cycle].point
    return out


def _in_own_frames(poses: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``(M, 3)`` each point of ``points`` in the frame of its object at ``poses`` ``(M, 7)``."""
    return np.stack([kinematics.transform_points(kinematics.invert_pose(pose), pt[None])[0]
                     for pose, pt in zip(poses, points)])


def _moved(pose_now: np.ndarray, local: np.ndarray, point: np.ndarray) -> float:
    """How far a point fixed to an object (``local`` in its frame, ``point`` where it was) is
    from where it was, the object now at ``pose_now`` ``(7,)``, metres."""
    return float(np.linalg.norm(kinematics.transform_points(pose_now, local[None])[0] - point))


def run_trial(planner, trial: Trial, config: PickPlaceConfig, asset_dir: str | Path) -> dict:
    """Run one trial; returns its record and, under ``"arrays"``, what a recording needs
    (trajectory, object poses and finger gaps per step, phase starts)."""
    task = trial_task(trial)
    cycles = trial.cycles
    horizon = 16
    everyone = isinstance(planner, ScriptedPlanner) and planner.waits
    if hasattr(planner, "reset"):
        planner.reset(zlib.crc32(trial.id.encode()))
    calls, failure, hit, t0 = [], None, None, time.perf_counter()
    held_steps = np.zeros(len(cycles), np.int64)
    last_wait: dict[int, list] = {}
    progress = {"step": 0, "arm": None, "from": None, "to": None}
    points = _grasp_points(trial)
    picked: set[int] = set()                    # objects attached once (no longer on the floor)
    knocked = None
    with World(task, config.world()) as world, Scene(task.base_poses, trial.placements, asset_dir) as scene:
        step = world.config.max_joint_step
        scene.openings = np.array([c.opening() for c in cycles])
        scene.set_arms(world.q)
        scene.simulate(60)  # objects settle on the floor
        settled = scene.object_poses()
        local = _in_own_frames(settled, points)
        poses, gaps = [settled], [scene.openings.copy()]
        for c in cycles:
            c.log.append((0, c.phase.label))
        start_hit = world.in_collision()
        if start_hit is not None:
            raise InvariantError(f"{trial.id}: the start is in collision ({start_hit}); make_trial "
                                 f"draws only starts clear of collisions")
        try:
            while failure is None and not all(c.done for c in cycles):
                _set_targets(world, cycles)
                fixed = {c.arm: c.segment(world.q[c.arm], horizon, step) for c in cycles if not c.planned}
                subject = range(len(cycles)) if everyone else list(fixed)
                waits: dict[int, int] = {}
                while True:
                    # the planner is told the scripted arms' segments as the rule leaves them (a
                    # held arm's: standing still); one that takes no segments plans the same
                    acts, k, record = _plan(planner, world, fixed)
                    if record is not None:
                        calls.append(record.seconds)
                    k = max(1, min(k, acts.shape[1]))
                    acts = np.asarray(acts, dtype=np.float64)
                    _, new = wait_rule(world.q, world.base_poses, _announced(acts, fixed, horizon), subject)
                    acts = acts[:, :k].copy()
                    for i in {**waits, **new}:
                        acts[i] = 0.0
                    fresh = {i: j for i, j in new.items() if i not in waits}
                    waits.update(new)
                    if not fresh or not _takes_segments(planner):
                        break
                    fixed.update({i: np.zeros((horizon, 6)) for i in fresh if i in fixed})
                for i, j in waits.items():
                    held_steps[i] += k
                    last_wait[i] = [int(world.steps), j, cycles[i].phase.label, cycles[j].phase.label]
                for t in range(k):
                    result = world.step(acts[:, t])
                    at = world.at_target()
                    changed = False
                    for c in cycles:
                        before = c.index
                        event = c.advance(world.q[c.arm], bool(at[c.arm]) and c.planned, world.steps)
                        if event == "attach":
                            obj = c.phases[before].obj
                            if not scene.between_fingers(c.arm, obj):
                                raise InvariantError(
                                    f"{trial.id}: arm {c.arm} closed its fingers with object {obj} "
                                    f"not between them (its grasp pose is exact, the object unmoved)")
                            scene.attach(c.arm, obj)
                            picked.add(obj)
                        elif event == "detach":
                            obj = scene.held[c.arm][0]
                            x, y, _ = assets.TOTE_SIZE
                            centre = scene.object_pose(obj)[:3]
                            if not (abs(centre[0]) < x / 2 and abs(centre[1]) < y / 2):
                                raise InvariantError(f"{trial.id}: arm {c.arm} released object {obj} "
                                                     f"at {centre.round(3).tolist()}, not over the tote")
                            scene.detach(c.arm)
                        if c.index != before:
                            changed = True
                            progress = {"step": int(world.steps), "arm": c.arm,
                                        "from": c.phases[before].label, "to": c.phase.label}
                    scene.openings = np.array([c.opening() for c in cycles])
                    scene.set_arms(world.q)
                    scene.simulate()
                    now = scene.object_poses()
                    poses.append(now)
                    gaps.append(scene.openings.copy())
                    if result.collision is not None:
                        failure, hit = "collision", result.collision
                        break
                    for obj in range(len(points)):
                        if obj not in picked and _moved(now[obj], local[obj], points[obj]) > KNOCK_TOL:
                            failure, knocked = "knocked", obj
                            break
                    if failure is not None:
                        break
                    if world.steps >= config.step_limit:
                        failure = "timeout"
                        break
                    if world.steps - progress["step"] >= config.no_progress_steps:
                        failure = "no progress"
                        break
                    if changed:
                        break
        except InvariantError:
            raise
        except Exception as e:  # noqa: BLE001 - recorded, the run goes on
            failure, hit = "error", f"{type(e).__name__}: {e}"
        if failure is None:
            scene.simulate(config.settle_steps)
            poses[-1] = scene.object_poses()
        inside = scene.in_tote_all()
        binned = [k in inside for k in range(len(trial.placements))]
        if failure is None and not all(binned):
            failure = "outside"
        arrays = {"trajectory": world.trajectory, "object_poses": np.array(poses),
                  "gaps": np.array(gaps), "base_poses": task.base_poses}
    record = {
        "trial": trial.id, "success": failure is None, "failure": failure,
        "collision": None if not isinstance(hit, collision.Collision) else hit._asdict(),
        "error": hit if failure == "error" else None,
        "knocked": knocked,
        "steps": int(world.steps), "physics_steps": int(world.steps) * PHYSICS_PER_STEP,
        "binned": int(sum(binned)), "objects_per_arm": config.objects_per_arm,
        "objects": [p.name for p in trial.placements],
        "phases": [c.phase.label for c in cycles], "calls": len(calls),
        "plan_seconds_median": float(np.median(calls)) if calls else None,
        "wall_seconds": round(time.perf_counter() - t0, 3),
        "held_steps": held_steps.tolist(),
        "last_progress": progress,
        "last_waits": {str(i): w for i, w in sorted(last_wait.items())},
        "phase_log": [[[int(s), lab] for s, lab in c.log] for c in cycles],
    }
    return record | {"arrays": arrays}


# -- a whole run -------------------------------------------------------------------------------

_WORKER: dict = {}


def _planner(spec: dict):
    key = json.dumps(spec, sort_keys=True)
    if _WORKER.get("key") != key:
        if spec["planner"] in ("scripted", "scripted-waits"):
            _WORKER["planner"] = ScriptedPlanner(waits=spec["planner"] == "scripted-waits")
        else:
            from dgmap.experiments.benchmark import make_planner

            _WORKER["planner"] = make_planner(spec["planner"], spec["checkpoints"], spec["profile"],
                                              spec["options"])
        _WORKER["key"] = key
    return _WORKER["planner"]


def run_one(spec: dict, k: int, trials_dir: str | None = None) -> dict:
    """Trial ``k`` of a run: its arrays into ``out/trials/<id>.npz``, its record returned."""
    config = PickPlaceConfig(**spec["config"])
    trial = shared_trial(config.seed, k, trials_dir, config.scene, config.objects_per_arm)
    out = Path(spec["out"])
    rec = run_trial(_planner(spec), trial, config, out / "assets")
    arrays = rec.pop("arrays")
    folder = out / "trials"
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / f".{trial.id}.tmp.npz"
    np.savez_compressed(tmp, **arrays, phase_log=json.dumps(rec["phase_log"]),
                        objects=np.array(rec["objects"]))
    os.replace(tmp, folder / f"{trial.id}.npz")
    return rec | {"k": k, "planner": spec["planner"]}


def run_pickplace(planner: str, trials: int, out: str | Path, workers: int = 1,
                  backend: str = "process", checkpoints: str | Path | None = None,
                  profile: str = "cpu", options: dict | None = None,
                  config: PickPlaceConfig = PickPlaceConfig(), progress: bool = True,
                  trials_dir: str | Path | None = None) -> Path:
    """Run ``trials`` trials with ``planner``; returns ``out/results.jsonl``. Resumes a run
    already in ``out`` (the same settings), without redoing finished trials. ``trials_dir``: a
    folder where the trials' draws are kept for the other planners' runs (:func:`shared_trial`)."""
    from tqdm import tqdm

    from dgmap.experiments.benchmark import append_records, drop_torn_tail, read_results

    if planner not in PLANNERS:
        raise PickPlaceError(f"unknown planner {planner!r}: expected one of {', '.join(PLANNERS)}")
    if trials < 1:
        raise PickPlaceError(f"--trials must be at least 1, got {trials}")
    check_request(backend, workers, PickPlaceError)
    out = Path(out)
    from dgmap.experiments.benchmark import checkpoint_folder

    spec = {"planner": planner, "checkpoints": str(checkpoint_folder(checkpoints)), "profile": profile,
            "options": dict(options or {}), "config": asdict(config), "out": str(out.resolve())}
    if not planner.startswith("scripted"):
        _planner(spec)  # bad names and missing checkpoints fail here, before any trial
    claim_folder(out, "run.json", {k: v for k, v in spec.items() if k != "out"},
                 "pick-and-place run", PickPlaceError)
    results = out / "results.jsonl"
    drop_torn_tail(results)
    done = {r["k"] for r in read_results(results)} if results.exists() else set()
    todo = [k for k in range(trials) if k not in done]
    bar = tqdm(total=trials, initial=trials - len(todo), desc=f"pick-and-place {planner}",
               unit="trial", disable=not progress)
    shared = None if trials_dir is None else str(Path(trials_dir).resolve())
    with Runner(partial(run_one, spec, trials_dir=shared), backend, workers) as runner:
        append_records(results, (rec for _, rec in runner.map(todo)), bar)
    bar.close()
    return results


def summarise(records: list[dict]) -> dict:
    """Success with its Wilson interval, mean steps over successes, failures by kind."""
    from dgmap.experiments.stats import wilson

    n = len(records)
    wins = [r for r in records if r["success"]]
    return {"trials": n, "success": len(wins), "rate": len(wins) / n if n else 0.0,
            "wilson95": wilson(len(wins), n) if n else (0.0, 1.0),
            "mean_steps": float(np.mean([r["steps"] for r in wins])) if wins else None,
            "failures": {f: sum(r["failure"] == f for r in records) for f in FAILURES},
            "objects_binned": sum(r["binned"] for r in records),
            "objects_drawn": object_counts(records)}


PAPER_TABLE4 = {"dgmap": ("DG-MAP", 0.890, 5390), "baseline-ed": ("Baseline-ED (DAgger)", 0.714, 6018),
                "baseline-ld": ("Baseline-LD (DAgger)", 0.375, 4479),
                "no-search": ("control: no search", None, None),
                "scripted": ("control: scripted", None, None),
                "scripted-waits": ("control: scripted, waits", None, None)}
"""Table 4's rows: our label, and the paper's success and mean steps (its layout only)."""


def paired(records_a: list[dict], records_b: list[dict]) -> dict:
    """Paired successes of two planners on the same trials (by ``k``): both, only a, only b,
    neither, and the exact two-sided p of only a against only b (:func:`stats.exact_paired`)."""
    from dgmap.experiments.beyond import discordant
    from dgmap.experiments.stats import exact_paired

    a = {r["k"]: r for r in records_a}
    b = {r["k"]: r for r in records_b}
    d = discordant(b, a)
    if d["paired_tasks"] != len(a) or d["paired_tasks"] != len(b):
        raise PickPlaceError(f"paired counts need the same trials: {len(a)} and {len(b)} records, "
                             f"{d['paired_tasks']} in common")
    only_a, only_b, both = d["only_this"], d["only_ref"], d["ref_on_these"] - d["only_ref"]
    return {"trials": d["paired_tasks"], "both": both, "only_a": only_a, "only_b": only_b,
            "neither": d["paired_tasks"] - both - only_a - only_b, "p": exact_paired(only_a, only_b)}


def table4(results: dict[str, str | Path], trials: int, scene: str = "paper",
           objects_per_arm: int = 1, against: str = "scripted-waits") -> tuple[str, dict]:
    """Table 4 of the runs ``results`` (planner -> run folder or results file), their first
    ``trials`` trials, in Markdown (the paper's numbers beside ours on its own layout with one
    object per arm only), each planner's :func:`summarise`, and under ``"paired"`` every other
    planner's paired counts against ``against`` (the control that only waits) when it ran."""
    from dgmap.experiments.benchmark import read_results

    rows, lines = {}, [
        "| Method | Success (ours) | Wilson 95% | Mean steps of successes (ours, 20 Hz; 240 Hz) | "
        "Failures: " + " / ".join(FAILURES) + " | Paper: success | Paper: steps |",
        "|---|---|---|---|---|---|---|"]
    records = {name: [r for r in read_results(path) if r["k"] < trials] for name, path in results.items()}
    for name, recs in records.items():
        s = rows[name] = summarise(recs)
        label, p_success, p_steps = PAPER_TABLE4.get(name, (name, None, None))
        if scene != "paper" or objects_per_arm != 1:
            p_success = p_steps = None
        steps = (f"{s['mean_steps']:.0f}; {s['mean_steps'] * PHYSICS_PER_STEP:.0f}"
                 if s["mean_steps"] else "n/a")
        lines.append(f"| {label} | {s['success']}/{s['trials']} = {s['rate']:.3f} | "
                     f"{s['wilson95'][0]:.3f}-{s['wilson95'][1]:.3f} | {steps} | "
                     + " / ".join(str(s["failures"][f]) for f in FAILURES) + " | "
                     f"{'' if p_success is None else f'{p_success:.3f}'} | {p_steps or ''} |")
    pairs = {}
    if against in records:
        lines += ["", f"Paired against {PAPER_TABLE4.get(against, (against,))[0]} on the same trials:", "",
                  "| Method | both | only it | only the control | neither | exact p |",
                  "|---|---|---|---|---|---|"]
        for name, recs in records.items():
            if name == against:
                continue
            c = pairs[name] = paired(recs, records[against])
            lines.append(f"| {PAPER_TABLE4.get(name, (name,))[0]} | {c['both']} | {c['only_a']} | "
                         f"{c['only_b']} | {c['neither']} | {c['p']:.2g} |")
    rows = {**rows, "paired": pairs} if pairs else rows
    title = "four-arm pick-and-place" + ("" if scene == "paper" else f", the {scene} layout") + (
        "" if objects_per_arm == 1 else f", {objects_per_arm} objects per arm")
    return f"**Table 4: {title}**\n\n" + "\n".join(lines) + "\n", rows


def table_folder(out: str | Path, scene: str, objects_per_arm: int = 1) -> Path:
    """Notebook 07's folder of one table's runs: ``out`` for the paper's layout with one object
    per arm, ``out/<scene>`` for another layout, ``out/<scene>-k<K>`` with K objects per arm."""
    out = Path(out)
    if objects_per_arm == 1:
        return out if scene == "paper" else out / scene
    return out / f"{scene}-k{objects_per_arm}"


def table_stem(scene: str, objects_per_arm: int = 1) -> str:
    """The file stem of one table of notebook 07 (``table4``, ``table4-staggered``, ...)."""
    return "table4" + ("" if scene == "paper" else f"-{scene}") + (
        "" if objects_per_arm == 1 else f"-k{objects_per_arm}")


def mutual_waits(record: dict, within: int = 20) -> list[tuple[int, int, str, str]]:
    """The arm pairs of a trial's record that were waiting for each other at its end (each one's
    last wait under the rule, in its ``last_waits``, within ``within`` steps of the end and
    naming the other): ``(i, j, i's phase, j's phase)`` with i < j."""
    last = {int(a): w for a, w in record["last_waits"].items() if w[0] >= record["steps"] - within}
    return [(i, j, w[2], w[3]) for i, w in sorted(last.items()) if (j := w[1]) > i
            and last.get(j, [None, None])[1] == i]


def longest_stall(results: dict[str, str | Path]) -> int:
    """The longest stretch of control steps without any arm's phase advancing in a successful
    trial of the runs ``results`` (planner -> results file): how close the successes came to
    the no-progress limit."""
    from dgmap.experiments.benchmark import read_results

    longest = 0
    for path in results.values():
        for r in read_results(path):
            if r["success"]:
                steps = sorted({s for log in r["phase_log"] for s, _ in log})
                longest = max([longest] + [b - a for a, b in zip(steps, steps[1:])])
    return longest


def object_counts(records: list[dict]) -> dict[str, int]:
    """How often each of the seven objects was drawn over the trials of ``records`` (0 for one
    never drawn): every planner of a seed runs the same draws, so one run's counts are all's."""
    counts = {name: 0 for name in assets.OBJECTS}
    for r in records:
        for name in r.get("objects") or []:
            counts[name] += 1
    return counts


# -- recordings --------------------------------------------------------------------------------


def save_recording(trial_file: str | Path, path: str | Path) -> Path:
    """A Rerun recording of one finished trial (its ``trials/<id>.npz``): the arms' capsules,
    the grippers' fingers, the objects and the tote on the ``step`` timeline, and each arm's
    phase starts as text logs."""
    import rerun as rr

    from dgmap.viz import recording

    z = np.load(trial_file)
    traj, poses, gaps, bases = z["trajectory"], z["object_poses"], z["gaps"], z["base_poses"]
    names = [str(n) for n in z["objects"]]
    log = json.loads(str(z["phase_log"]))
    task = Task(Path(trial_file).stem, bases, traj[0], traj[0],
                kinematics.ee_pose(traj[0], bases), 0.0)
    placements = [Placement(n, xy, 0.0) for n, xy in zip(names, OBJECT_XY)]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream("dgmap-pickplace")
    rec.save(path)
    try:
        recording.log_episode(rec, task, traj, prefix="world")
        x, y, h = assets.TOTE_SIZE
        rec.log("world/tote", rr.Boxes3D(centers=[(0, 0, h / 2)], half_sizes=[(x / 2, y / 2, h / 2)],
                                         colors=[(70, 100, 230)], fill_mode="majorwireframe"), static=True)
        flanges = kinematics.matrix_to_pose(kinematics.link_frames(traj, bases)[..., ur5.FLANGE_LINK, :, :])
        hx, hy, hz = assets.FINGER_HALF
        for t in range(len(traj)):
            rec.set_time("step", sequence=t)
            for k, (pl, pose) in enumerate(zip(placements, poses[min(t, len(poses) - 1)])):
                for m, (shape, size, zc) in enumerate(pl.spec.parts(centre_of_mass=True)):
                    centre = kinematics.transform_points(pose, np.array([[0.0, 0.0, zc]]))[0]
                    half = (size[0] / 2, size[1] / 2, size[2] / 2)
                    rec.log(f"world/objects/{k}_{names[k]}/part{m}", rr.Boxes3D(
                        centers=[centre], half_sizes=[half], quaternions=[pose[3:]],
                        colors=[(220, 140, 50)]))
            for i in range(len(bases)):
                gap = gaps[min(t, len(gaps) - 1), i]
                local = np.array([[s * assets.finger_x(gap), 0.0, assets.FINGER_TIP - hz] for s in (1, -1)])
                centres = kinematics.transform_points(flanges[t, i], local)
                rec.log(f"world/arm{i}/fingers", rr.Boxes3D(
                    centers=centres, half_sizes=[(hx, hy, hz)] * 2,
                    quaternions=[flanges[t, i, 3:]] * 2, colors=[(40, 40, 40)]))
        for i, starts in enumerate(log):
            for step, label in starts:
                rec.set_time("step", sequence=int(step))
                rec.log(f"phases/arm{i}", rr.TextLog(f"arm {i}: {label}"))
    finally:
        rec.disconnect()
    return path


def filmstrip(trial_file: str | Path, count: int = 4, **view) -> tuple[list[np.ndarray], list[int]]:
    """``count`` rendered frames of one finished trial (its ``trials/<id>.npz``), evenly spaced
    from its first step to its last: the arms' meshes, the tote and the objects where they were
    (:mod:`dgmap.viz.render`; ``view``: its camera settings). Returns the frames and their steps."""
    import pybullet as pb

    from dgmap.viz import render

    z = np.load(trial_file)
    traj, poses, bases = z["trajectory"], z["object_poses"], z["base_poses"]
    names = [str(n) for n in z["objects"]]
    steps = sorted({int(round(s)) for s in np.linspace(0, len(traj) - 1, count)})
    view = {"look_at": [0.0, 0.0, 0.1], "distance": 2.9, "pitch": -45.0, **view}
    frames = []
    with render.Renderer(bases, **view) as r:
        c = r.client
        for size, centre in assets.tote_boxes():
            shape = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[v / 2 for v in size],
                                         rgbaColor=[0.3, 0.4, 0.9, 1.0], physicsClientId=c)
            pb.createMultiBody(0, baseVisualShapeIndex=shape, basePosition=list(centre), physicsClientId=c)
        parts = []   # (object, body, height of the part's centre above the object's centre of mass)
        for k, name in enumerate(names):
            for shape_kind, size, zc in assets.OBJECTS[name].parts(centre_of_mass=True):
                if shape_kind == "cylinder":
                    shape = pb.createVisualShape(pb.GEOM_CYLINDER, radius=size[0] / 2, length=size[2],
                                                 rgbaColor=[0.95, 0.65, 0.2, 1.0], physicsClientId=c)
                else:
                    shape = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[v / 2 for v in size],
                                                 rgbaColor=[0.95, 0.65, 0.2, 1.0], physicsClientId=c)
                parts.append((k, pb.createMultiBody(0, baseVisualShapeIndex=shape, physicsClientId=c), zc))
        for t in steps:
            for k, body, zc in parts:
                pose = poses[min(t, len(poses) - 1), k]
                centre = kinematics.transform_points(pose, np.array([[0.0, 0.0, zc]]))[0]
                pb.resetBasePositionAndOrientation(body, centre.tolist(), pose[3:].tolist(), physicsClientId=c)
            frames.append(r.frame(traj[t]))
    return frames, steps
