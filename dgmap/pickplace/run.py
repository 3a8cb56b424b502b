"""Pick-and-place trials (the paper's Table 4): four UR5 arms bin one object each into a shared
tote, all at once, each in its own phase of its cycle.

The scene is Ha et al.'s demo: arms at (+-0.6, +-0.6, 0.01), yaw 0 where x > 0 and pi
otherwise; one object per arm on the floor at (1, 0), (0, -1), (0, 1), (-1, 0); the tote in the
middle; the grasp point released 0.5 m over (+-0.2, +-0.2). A trial draws each arm's object
(of seven) and its yaw and the arms' start configurations (home + U(-0.4, 0.4) per joint,
redrawn while any arm collides or has its EE below 0.2 m) from ``(seed, trial)``.

Success: every cycle ends and every object lies in the tote. Failures: ``collision`` (arm-arm,
self or floor, by the world's capsule checks, as in the benchmark), ``outside`` (an object
ended outside the tote), ``timeout`` (the step limit), ``error`` (the planner raised).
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
from dgmap.pickplace.cycle import Cycle, GraspError, cycle_phases, joint_line
from dgmap.pickplace.scene import Placement, Scene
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
"""Pick-and-place layouts by name (``dgmap pickplace --scene``): per arm its object's place and
its dump point over the tote."""
PLANNERS = ("dgmap", "dgmap-ql", "baseline-ed", "baseline-ld", "baseline-ed-bc", "baseline-ld-bc",
            "no-search", "scripted")
"""``scripted``: no learned planner, the planner phases are straight joint moves too (the
stand-in for tests; it knows nothing of the other arms)."""
FAILURES = ("collision", "outside", "timeout", "error", "start in collision", "missed grasp")
"""``missed grasp``: the fingers closed with the object not between them (:meth:`Scene.between_fingers`)."""


class PickPlaceError(DgmapError):
    pass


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
    max_steps: int = 3000
    """Control steps (20 Hz) before a trial times out (150 s)."""
    pos_tolerance: float = 0.2
    """Metres: a planner phase is over within this of its target (the paper's DG-MAP: 0.2)."""
    rot_tolerance: float = 0.5
    settle_steps: int = 240
    """Physics steps (1 s) after the last cycle, before the objects are judged."""
    scene: str = "paper"
    """The layout (:data:`SCENES`): ``paper`` (Ha et al.'s) or ``staggered`` (approaches that cross)."""

    def __post_init__(self):
        _scene(self.scene)

    def world(self) -> WorldConfig:
        return WorldConfig(pos_tolerance=self.pos_tolerance, rot_tolerance=self.rot_tolerance,
                           max_steps=self.max_steps)


@dataclass
class Trial:
    id: str
    start: np.ndarray
    placements: list[Placement]
    cycles: list[Cycle] = field(default_factory=list)


def trial_id(seed: int, k: int, scene: str = "paper") -> str:
    """The name of trial ``k`` of ``seed`` in ``scene`` (its files' stem)."""
    return f"pickplace-s{seed}-{k:05d}" if scene == "paper" else f"pickplace-{scene}-s{seed}-{k:05d}"


def _scene(scene: str) -> tuple:
    if scene not in SCENES:
        raise PickPlaceError(f"unknown scene {scene!r}: expected one of {', '.join(SCENES)}")
    return SCENES[scene]


def make_trial(seed: int, k: int, step: float = 0.02, scene: str = "paper") -> Trial:
    """Trial ``k`` of ``seed`` in ``scene`` (:data:`SCENES`): objects, yaws and start
    configurations drawn from ``SeedSequence([seed, 4, k])`` (the same draws in every scene),
    redrawn (same stream) until every arm has a grasp and a dump pose that work."""
    object_xy, dump_xy = _scene(scene)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 4, k]))
    bases = base_poses()
    names = sorted(assets.OBJECTS)
    for _ in range(100):
        placements = [Placement(str(rng.choice(names)), xy, float(rng.uniform(0, np.pi)))
                      for xy in object_xy]
        try:
            cycles = [Cycle(i, *cycle_phases(bases[i], p, dump_xy[i], step))
                      for i, p in enumerate(placements)]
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
    return Trial(trial_id(seed, k, scene), start, placements, cycles)


def shared_trial(seed: int, k: int, folder: str | Path | None, scene: str = "paper") -> Trial:
    """:func:`make_trial`, made once per ``folder`` for every planner that runs trial ``k``
    (``folder``/``<id>.pkl``, written atomically before the trial runs: a trial mutates its
    cycles). Drawing a trial's grasps and IK costs 2-20 s (mean 6.6 over trials 3-12 of seed 0:
    ``python bench/pickplace_draws.py``), as much as a DG-MAP trial itself; the three planners of notebook 07 share the draws.
    ``folder`` None: made here, not kept."""
    if folder is None:
        return make_trial(seed, k, scene=scene)
    path = Path(folder) / f"{trial_id(seed, k, scene)}.pkl"
    if path.exists():
        with open(path, "rb") as f:
            return pickle.load(f)  # the run's own file (a cache; delete the folder to redraw)
    trial = make_trial(seed, k, scene=scene)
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
    """Each arm in a planner phase aims at its phase's target (the goal-layout observation's
    q_goal - q too)."""
    for c in cycles:
        if c.planned:
            world.goal_config[c.arm] = c.phase.q
            world.targets[c.arm] = kinematics.ee_pose(c.phase.q, world.base_poses[c.arm])


class ScriptedPlanner:
    """The planner phases as straight joint moves to their targets (no models, no knowledge of
    the other arms): the stand-in planner of the tests."""

    def reset(self, seed: int) -> None:
        pass

    def plan(self, world: World, fixed=None):
        horizon = 16
        acts = np.stack([joint_line(world.q[i], world.goal_config[i], horizon,
                                    world.config.max_joint_step) for i in range(world.n_arms)])
        for i, seg in (fixed or {}).items():
            acts[i] = seg
        return acts, horizon, None


def _plan(planner, world: World, fixed: dict[int, np.ndarray]):
    """One call: DG-MAP plans around the fixed arms; a planner that knows nothing of fixed plans
    plans every arm and the fixed ones execute their script instead."""
    from dgmap.planner import DGMAP

    if isinstance(planner, (DGMAP, ScriptedPlanner)):
        return planner.plan(world, fixed)
    acts, steps, record = planner.plan(world)
    acts = np.array(acts)
    for i, seg in fixed.items():
        acts[i] = seg[:acts.shape[1]]
    return acts, steps, record


def run_trial(planner, trial: Trial, config: PickPlaceConfig, asset_dir: str | Path) -> dict:
    """Run one trial; returns its record and, under ``"arrays"``, what a recording needs
    (trajectory, object poses and finger gaps per step, phase starts)."""
    task = trial_task(trial)
    cycles = trial.cycles
    horizon = 16
    if hasattr(planner, "reset"):
        planner.reset(zlib.crc32(trial.id.encode()))
    calls, failure, t0 = [], None, time.perf_counter()
    with World(task, config.world()) as world, Scene(task.base_poses, trial.placements, asset_dir) as scene:
        step = world.config.max_joint_step
        scene.openings = np.array([c.opening() for c in cycles])
        scene.set_arms(world.q)
        scene.simulate(60)  # objects settle on the floor
        poses, gaps = [scene.object_poses()], [scene.openings.copy()]
        for c in cycles:
            c.log.append((0, c.phase.label))
        hit = world.in_collision()
        if hit is not None:
            failure = "start in collision"   # a failure of the draw, not of the planner
        try:
            while failure is None and not all(c.done for c in cycles):
                fixed = {c.arm: c.segment(world.q[c.arm], horizon, step) for c in cycles if not c.planned}
                acts, k, record = _plan(planner, world, fixed)
                if record is not None:
                    calls.append(record.seconds)
                for t in range(max(1, min(k, acts.shape[1]))):
                    result = world.step(acts[:, t])
                    at = world.at_target()
                    changed = False
                    for c in cycles:
                        before = c.index
                        event = c.advance(world.q[c.arm], bool(at[c.arm]) and c.planned, world.steps)
                        if event == "attach":
                            if not scene.between_fingers(c.arm, c.arm):
                                failure = "missed grasp"
                                break
                            scene.attach(c.arm, c.arm)
                        elif event == "detach":
                            scene.detach(c.arm)
                        changed |= c.index != before
                    if failure is not None:
                        break
                    scene.openings = np.array([c.opening() for c in cycles])
                    scene.set_arms(world.q)
                    scene.simulate()
                    poses.append(scene.object_poses())
                    gaps.append(scene.openings.copy())
                    if result.collision is not None:
                        failure, hit = "collision", result.collision
                        break
                    if world.steps >= config.max_steps:
                        failure = "timeout"
                        break
                    if changed:
                        _set_targets(world, cycles)
                        break
        except Exception as e:  # noqa: BLE001 - recorded, the run goes on
            failure, hit = "error", f"{type(e).__name__}: {e}"
        if failure is None:
            scene.simulate(config.settle_steps)
            poses[-1] = scene.object_poses()
        binned = [scene.in_tote(k) for k in range(len(trial.placements))]
        if failure is None and not all(binned):
            failure = "outside"
        arrays = {"trajectory": world.trajectory, "object_poses": np.array(poses),
                  "gaps": np.array(gaps), "base_poses": task.base_poses}
    record = {
        "trial": trial.id, "success": failure is None, "failure": failure,
        "collision": None if not isinstance(hit, collision.Collision) else hit._asdict(),
        "error": hit if failure == "error" else None,
        "steps": int(world.steps), "binned": int(sum(binned)),
        "objects": [p.name for p in trial.placements],
        "phases": [c.phase.label for c in cycles], "calls": len(calls),
        "plan_seconds_median": float(np.median(calls)) if calls else None,
        "wall_seconds": round(time.perf_counter() - t0, 3),
        "phase_log": [[[int(s), lab] for s, lab in c.log] for c in cycles],
    }
    return record | {"arrays": arrays}


# -- a whole run -------------------------------------------------------------------------------

_WORKER: dict = {}


def _planner(spec: dict):
    key = json.dumps(spec, sort_keys=True)
    if _WORKER.get("key") != key:
        if spec["planner"] == "scripted":
            _WORKER["planner"] = ScriptedPlanner()
        else:
            from dgmap.experiments.benchmark import make_planner

            _WORKER["planner"] = make_planner(spec["planner"], spec["checkpoints"], spec["profile"],
                                              spec["options"])
        _WORKER["key"] = key
    return _WORKER["planner"]


def run_one(spec: dict, k: int, trials_dir: str | None = None) -> dict:
    """Trial ``k`` of a run: its arrays into ``out/trials/<id>.npz``, its record returned."""
    config = PickPlaceConfig(**spec["config"])
    trial = shared_trial(config.seed, k, trials_dir, config.scene)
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
    if planner != "scripted":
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
                "scripted": ("control: scripted", None, None)}
"""Table 4's rows: our label, and the paper's success and mean steps (its layout only)."""


def table4(results: dict[str, str | Path], trials: int, scene: str = "paper") -> tuple[str, dict]:
    """Table 4 of the runs ``results`` (planner -> run folder or results file), their first
    ``trials`` trials, in Markdown (the paper's numbers beside ours on its own layout only),
    and each planner's :func:`summarise`."""
    from dgmap.experiments.benchmark import read_results

    rows, lines = {}, [
        "| Method | Success (ours) | Wilson 95% | Mean steps of successes (ours, 20 Hz) | "
        "Failures: " + " / ".join(FAILURES) + " | Paper: success | Paper: steps |",
        "|---|---|---|---|---|---|---|"]
    for name, path in results.items():
        s = rows[name] = summarise([r for r in read_results(path) if r["k"] < trials])
        label, p_success, p_steps = PAPER_TABLE4.get(name, (name, None, None))
        if scene != "paper":
            p_success = p_steps = None
        steps = f"{s['mean_steps']:.0f}" if s["mean_steps"] else "n/a"
        lines.append(f"| {label} | {s['success']}/{s['trials']} = {s['rate']:.3f} | "
                     f"{s['wilson95'][0]:.3f}-{s['wilson95'][1]:.3f} | {steps} | "
                     + " / ".join(str(s["failures"][f]) for f in FAILURES) + " | "
                     f"{'' if p_success is None else f'{p_success:.3f}'} | {p_steps or ''} |")
    title = "four-arm pick-and-place" + ("" if scene == "paper" else f", the {scene} layout")
    return f"**Table 4: {title}**\n\n" + "\n".join(lines) + "\n", rows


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
