"""The multi-arm task benchmark of Ha et al. 2020: layouts, difficulty, start/goal sampling, files.

A task is N UR5 arms at fixed base poses, a collision-free start configuration and a goal
configuration per arm, and each arm's target EE pose (= FK of its goal). Files are one JSON per
task with Ha et al.'s keys (``base_poses``, ``start_config``, ``goal_config``,
``target_eff_poses``, ``ur5_count``, ``difficulty``, ``id``) and nested ``[[xyz], [xyzw]]``
poses; DG-MAP's spellings (``target_eef_poses``, ``arm_count``) load as they are.

Frames, Ha et al.'s, everywhere: ``base_poses`` are poses of ur_description's ``base_link`` (the DH
base turned by pi about z) and ``target_eff_poses`` poses of their ``ee_link`` (0.0477 m past the
flange, :data:`dgmap.world.ur5.EE_IN_FLANGE`), so their benchmark files load as they are. The
kit's own files say so (``"frames": "base_link/ee_link"``); a kit file without that key was
written in the kit's earlier frames (DH base poses, the EE a tool tip 0.13 m past the flange
with the flange's orientation) and is converted on loading, with a warning: its bases turned by
pi, its targets the new EE pose of its ``goal_config`` (which reached the old target).

The goal of Ha et al.'s files: their generator (``create_task`` in environment/targetEnv.py)
samples three configurations, ``start_config``, ``goal_config`` and ``start_goal_config``, and
takes ``target_eff_poses`` from the last one; their ``goal_config`` is unrelated to the target.
So a file's goal is, per arm, its ``start_goal_config`` or else its ``goal_config``, whichever
reaches the target within the world's success tolerance (0.03 m, 0.1 rad); when some arm has
neither, the file loads with a warning and no goal (the world finds goals by IK, seeded at home).

Difficulty (Ha et al.): per base i, a 0.05 m grid over [x +- 0.85] x [y +- 0.85] x [0, 0.85);
volume_i = grid points within 0.85 m of base i, intersection_i = those also within 0.85 m of
another base; difficulty = max_i intersection_i / volume_i. Buckets: easy [0, 0.35],
medium (0.35, 0.45], hard (0.45, 0.5]; for evaluation only, crowded (0.5, 1.0]
(Ha et al.'s plain walk at step scale 1; :data:`EVAL_BUCKETS`).

Layouts: Ha et al.'s random walk (b0 ~ U[-1, 1]^2, b_k = b_{k-1} + s U[-1, 1]^2, all pairwise
distances > 0.3 m, yaw ~ U[0, 2 pi)) with a step scale s chosen per arm count and bucket
(:data:`STEP_SCALES`): their s = 1 cannot make an easy, medium or hard layout of 8 arms (the
difficulty never falls below 0.58), so we widen the walk and keep only layouts whose true
difficulty lies in the bucket. Each file records the sampler and its scale.
"""

from __future__ import annotations

import json
import math
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dgmap.world import collision, kinematics, ur5
from dgmap.world.config import WorldConfig
from dgmap.errors import TaskError
from dgmap.io import atomic_write_json

FRAMES = "base_link/ee_link"
"""The value of the kit's task files' ``frames`` key: Ha et al.'s base and end-effector frames."""
REACH = 0.85
"""Metres: the workspace radius used by the difficulty grid and the target sampler."""
MIN_BASE_DISTANCE = 0.3
BUCKETS: dict[str, tuple[float, float]] = {
    "easy": (0.0, 0.35), "medium": (0.35, 0.45), "hard": (0.45, 0.5),
}
"""Difficulty buckets as (lo, hi]: easy also takes 0. The paper's three: they make the training
data, the DAgger rollouts and the paper's tables."""
EVAL_BUCKETS: dict[str, tuple[float, float]] = {"crowded": (0.5, 1.0)}
"""Buckets for evaluation only (notebook 09): ``crowded``, the layouts above the paper's buckets
that Ha et al.'s plain walk (step scale 1) mostly makes at 3 arms and more. No stage that makes
training data or DAgger rollouts draws from them (they iterate :data:`BUCKETS`)."""
SPLITS = ("train", "val", "test")
"""Seed namespaces: the same seed gives unrelated tasks in different splits."""

# Step scale of the random walk per (arm count, bucket): the smallest scale (the most compact
# layouts, where arms interact most) whose acceptance is at least half the best one seen over
# scales 0.75..4, measured with 400 layouts per scale: `python -m dgmap.world.tasks --calibrate`.
# Acceptance at the chosen scale: 4% to 63%. Other arm counts use Ha et al.'s plain walk (s = 1).
STEP_SCALES: dict[tuple[int, str], float] = {
    (3, "easy"): 2.0, (3, "medium"): 1.0, (3, "hard"): 1.0,
    (4, "easy"): 2.0, (4, "medium"): 1.25, (4, "hard"): 1.25,
    (5, "easy"): 2.5, (5, "medium"): 1.5, (5, "hard"): 1.25,
    (6, "easy"): 2.5, (6, "medium"): 2.0, (6, "hard"): 2.0,
    (7, "easy"): 3.0, (7, "medium"): 2.0, (7, "hard"): 2.0,
    (8, "easy"): 3.0, (8, "medium"): 2.5, (8, "hard"): 2.5,
    # Beyond the paper's 8 arms (notebook 09), by the same rule from 200 layouts per scale over
    # 2..8 (tools/calibrate_teams.py, 2026-12-20); acceptance 6-56%: at s = 1 a 16-arm medium
    # layout was not found in 20000 draws.
    (9, "easy"): 4.0, (9, "medium"): 2.5, (9, "hard"): 2.5,   # 2026-12-25, for the moving-target benchmark's 1-10
    (10, "easy"): 4.0, (10, "medium"): 3.0, (10, "hard"): 2.5,
    (12, "easy"): 5.0, (12, "medium"): 2.5, (12, "hard"): 3.0,
    (16, "easy"): 6.0, (16, "medium"): 4.0, (16, "hard"): 4.0,
}


def _grid() -> tuple[np.ndarray, np.ndarray]:
    # Offsets from the base: 35 x 35 x 17 points, rounded so that each is the double nearest
    # its decimal value (an accumulated arange would decide points at exactly 0.85 m by noise).
    xy = np.round(0.05 * np.arange(-17, 18), 10)
    z = np.round(0.05 * np.arange(0, 17), 10)
    g = np.stack(np.meshgrid(xy, xy, z, indexing="ij"), -1).reshape(-1, 3)
    return g, g[np.linalg.norm(g, axis=-1) < REACH]


_GRID, _GRID_IN = _grid()


def difficulty(base_xy: np.ndarray) -> float:
    """Ha et al.'s difficulty of a layout: base positions ``(N, 2)`` or ``(N, 3)`` (metres).

    Only points within reach of base i count (the volume), so the grid is cut to them once;
    a point is in the intersection when it is within reach of any other base too.
    """
    b = np.asarray(base_xy, dtype=np.float64)[:, :2]
    n = len(b)
    if n < 2:
        return 0.0
    best = 0.0
    for i in range(n):
        others = [j for j in range(n) if j != i and np.linalg.norm(b[j] - b[i]) < 2 * REACH]
        if not others:
            continue
        shared = np.zeros(len(_GRID_IN), dtype=bool)
        for j in others:
            off = np.array([*(b[i] - b[j]), 0.0])
            shared |= np.linalg.norm(_GRID_IN + off, axis=-1) < REACH
        best = max(best, shared.sum() / len(_GRID_IN))
    return float(best)


def bucket_of(d: float) -> str | None:
    """Name of the bucket that difficulty ``d`` falls in (``crowded`` above 0.5), or None above 1."""
    for name, (lo, hi) in {**BUCKETS, **EVAL_BUCKETS}.items():
        if (lo < d or (name == "easy" and d >= lo)) and d <= hi:
            return name
    return None


def _bucket_range(name: str) -> tuple[float, float]:
    known = {**BUCKETS, **EVAL_BUCKETS}
    if name not in known:
        raise TaskError(f"unknown difficulty {name!r}: expected one of {', '.join(known)}",
                        field="difficulty")
    return known[name]


# --------------------------------------------------------------------------------------------
# The task


class StartContactWarning(UserWarning):
    """A foreign file's start in contact under the kit's capsules (one per file from
    :func:`parse_task`; :func:`load_tasks` and the benchmark sum them up in one line)."""


def load_quietly(path, root=None) -> "Task":
    """:func:`load_task` with its :class:`StartContactWarning` held back (the caller counts
    ``Task.start_in_collision`` itself)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", StartContactWarning)
        return load_task(path, root)


def warn_start_contacts(tasks_: list, where: str) -> None:
    """One warning for every task of ``tasks_`` whose start the capsules call in contact."""
    hits = [t.id for t in tasks_ if t.start_in_collision]
    if hits:
        shown = ", ".join(hits[:3]) + (", ..." if len(hits) > 3 else "")
        warnings.warn(f"{where}: {len(hits)} of {len(tasks_)} task files start in contact under the "
                      f"kit's capsules ({shown}): each episode asks the real meshes and, where they "
                      "are clear, backs the contacts out before planning (docs/tasks.md, \"Starts in "
                      "the capsules' margin\")", StartContactWarning, stacklevel=3)


@dataclass(frozen=True)
class Task:
    """One benchmark task for N arms. Arrays: poses ``(N, 7)`` (xyz, xyzw), configs ``(N, 6)``."""

    id: str
    base_poses: np.ndarray
    start_config: np.ndarray
    goal_config: np.ndarray | None
    target_eff_poses: np.ndarray
    difficulty: float
    sampler: dict = field(default_factory=dict)
    start_in_collision: bool = False
    """Only for foreign files: our capsule model finds the start in collision (see load_task)."""
    ignored: tuple[str, ...] = ()
    """Keys of its file that neither Ha et al.'s loader nor the kit reads (ignored; named once
    per run by :func:`load_tasks` and the benchmark's check of its files)."""
    moving_from: np.ndarray | None = None
    """``(N, 6)`` or None: where a moving target starts (the file's ``start_goal_config``, Ha et
    al.'s dynamic tasks). With :attr:`moving_to` the task runs in the moving-target benchmark
    (:class:`dgmap.world.env.World` ``moving=True``): the target at time t is the forward
    kinematics of ``moving_from + min(t / 10 s, 1) (moving_to - moving_from)``."""
    moving_to: np.ndarray | None = None
    """``(N, 6)`` or None: where a moving target ends (the file's ``goal_config`` when it also
    has ``start_goal_config``)."""
    dynamic_speed: object = None
    """The file's ``dynamic_speed`` as written (Ha et al.'s ``compute_speed``, which assumes a
    20-s episode; informational: the world moves targets by the clock, not by it)."""

    @property
    def n_arms(self) -> int:
        return len(self.base_poses)

    @property
    def bucket(self) -> str | None:
        return bucket_of(self.difficulty)

    @property
    def moving(self) -> bool:
        """Whether the task can run with a moving target (it has where it starts and ends)."""
        return self.moving_from is not None and self.moving_to is not None

    def to_json(self) -> dict:
        def pose_list(poses):
            return [[p[:3].tolist(), p[3:].tolist()] for p in poses]

        out = {
            "id": self.id, "ur5_count": self.n_arms, "difficulty": self.difficulty,
            "base_poses": pose_list(self.base_poses), "start_config": self.start_config.tolist(),
            "goal_config": None if self.goal_config is None else self.goal_config.tolist(),
            "target_eff_poses": pose_list(self.target_eff_poses),
        }
        if self.moving:  # Ha et al.'s dynamic keys: start_goal_config reaches the target
            out["start_goal_config"] = self.moving_from.tolist()
            out["goal_config"] = self.moving_to.tolist()
            out["dynamic_speed"] = self.dynamic_speed
        if self.sampler:
            out["sampler"] = self.sampler
            out["frames"] = FRAMES
        return out


def save_task(task: Task, folder: str | Path) -> Path:
    """Write ``task`` as ``folder/<id>.json`` atomically; returns the path."""
    path = Path(folder) / f"{task.id}.json"
    atomic_write_json(path, task.to_json())
    return path


_ALIASES = {"target_eef_poses": "target_eff_poses", "arm_count": "ur5_count"}
READ_KEYS = ("start_config", "base_poses", "goal_config", "target_eff_poses", "start_goal_config",
             "difficulty", "dynamic_speed")
"""The keys Ha et al.'s loader reads (``Task.from_file`` in their environment/tasks.py); the first
four are required, ``difficulty`` is computed when absent."""
KIT_KEYS = ("ur5_count", "id", "sampler", "frames", "task_path")
"""Keys also known here: written by Ha et al.'s ``to_json`` or the kit's, never required (the id
comes from the file's name, the arm count from the arrays)."""
REFUSED_KEYS = {
    "obstacles": "static obstacles are not in the kit's world (its capsule checker and mesh check "
                 "know only the arms and the floor), so the task cannot be judged as its authors "
                 "meant; remove the key only if the obstacles do not matter",
}
"""Keys of forks' files that change the world: refused by name rather than ignored."""


def _array(raw: dict, key: str, shape: tuple[int, ...], path: str) -> np.ndarray:
    try:
        value = raw[key]
    except KeyError:
        raise TaskError("missing", path=path, field=key) from None
    try:
        if shape[-1] == 7:  # poses: [[xyz], [xyzw]] per arm, or 7 flat numbers
            value = [list(p[0]) + list(p[1]) if len(p) == 2 else list(p) for p in value]
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise TaskError("not an array of numbers", path=path, field=key) from None
    if arr.shape != shape:
        raise TaskError(f"expected shape {shape}, got {arr.shape}", path=path, field=key)
    if not np.all(np.isfinite(arr)):
        raise TaskError("contains NaN or infinity", path=path, field=key)
    if shape[-1] == 7:
        norms = np.linalg.norm(arr[:, 3:], axis=-1)
        if np.any(norms < 1e-6):
            raise TaskError(f"quaternion of zero norm for arm {int(np.argmin(norms))}",
                            path=path, field=key)
        off = np.abs(norms - 1.0) > 1e-12  # keep unit quaternions bit-exact, so files round-trip
        arr[off, 3:] /= norms[off, None]
        arr[:, 3:] = kinematics.canonical_quat(arr[:, 3:])
    return arr


def _optional_configs(raw: dict, key: str, n: int, path: str) -> np.ndarray | None:
    """``(n, 6)`` configurations of ``key``, NaN rows for arms given as null (Ha et al. write
    ``start_goal_config`` as nulls for tasks that have none); None when absent or all null."""
    value = raw.get(key)
    if value is None or (isinstance(value, list) and all(v is None for v in value)):
        return None
    given = [v is not None for v in value] if isinstance(value, list) else None
    if given is not None:
        value = [v if v is not None else [0.0] * 6 for v in value]
    arr = _array({key: value}, key, (n, 6), path)
    if given is not None:
        arr[~np.array(given)] = np.nan
    return arr


def _reaches(q: np.ndarray | None, base: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``(N,)`` whether each arm's configuration puts its EE at its target, within the world's
    success tolerance (False for a missing configuration or a NaN row)."""
    if q is None:
        return np.zeros(len(base), dtype=bool)
    tol = WorldConfig()
    ee = kinematics.ee_pose(q, base)
    pos = np.linalg.norm(ee[:, :3] - target[:, :3], axis=-1)
    rot = kinematics.rotation_distance(ee[:, 3:], target[:, 3:])
    return (pos <= tol.pos_tolerance) & (rot <= tol.rot_tolerance)


def _goal_config(start_goal: np.ndarray | None, goal: np.ndarray | None, base: np.ndarray,
                 target: np.ndarray, path: str) -> np.ndarray | None:
    """Per arm the first of ``start_goal`` and ``goal`` that reaches the target; None (goals by
    IK) with a warning naming ``path`` when some arm has neither."""
    by_start_goal, by_goal = _reaches(start_goal, base, target), _reaches(goal, base, target)
    missing = np.nonzero(~(by_start_goal | by_goal))[0]
    if not len(missing):
        return np.array([start_goal[i] if by_start_goal[i] else goal[i] for i in range(len(base))])
    if start_goal is not None or goal is not None:
        warnings.warn(f"{path}: for arms {missing.tolist()} neither start_goal_config nor "
                      "goal_config reaches target_eff_poses within the success tolerance "
                      "(0.03 m, 0.1 rad); the goals come from IK seeded at home instead",
                      stacklevel=3)
    return None


def _from_earlier_frames(base: np.ndarray, goal: np.ndarray | None,
                         path: str) -> tuple[np.ndarray, np.ndarray]:
    """Base poses and targets of a kit file written in its earlier frames (no ``frames`` key):
    its bases were DH bases (base_link = DH base turned by pi), its targets the old tool tip; the
    goal configurations reached them, so the targets become their ee_link poses."""
    if goal is None:
        raise TaskError("a kit task file in the earlier frames (no 'frames' key) needs goal_config "
                        "to convert its targets to ee_link poses; regenerate it with dgmap tasks",
                        path=path, field="frames")
    warnings.warn(f"{path}: written in the kit's earlier frames (DH base poses, a 0.13 m tool tip "
                  "as the EE); converted to base_link poses and ee_link targets of its goal_config",
                  stacklevel=4)
    turn = kinematics.invert_pose(kinematics.matrix_to_pose(ur5.DH_BASE_IN_BASE_LINK))
    base = kinematics.compose_poses(base, np.broadcast_to(turn, base.shape))
    return base, kinematics.ee_pose(goal, base)


def parse_task(raw: dict, path: str = "<task>", strict_start: bool | None = None,
               task_id: str | None = None) -> Task:
    """Validate a task dictionary (ours, Ha et al.'s or DG-MAP's spelling) into a :class:`Task`.

    Every problem raises :class:`TaskError` naming ``path`` and the field. A start in collision
    is an error for our own files (they carry ``sampler``) and with ``strict_start`` (a caller's
    own arrays, :func:`dgmap.api.plan`); a foreign file loads with a warning and
    ``start_in_collision=True``, since its authors' collision model is not ours.

    As Ha et al.'s loader reads: ``start_config``, ``base_poses``, ``goal_config`` and
    ``target_eff_poses`` required, ``start_goal_config`` (nulls allowed), ``difficulty``
    (computed when absent) and ``dynamic_speed`` (kept as written, informational) optional; with
    ``start_goal_config`` given for every arm the task also has a moving target, from there to
    ``goal_config`` (:attr:`Task.moving_from`, :attr:`Task.moving_to`); the arm
    count from the arrays (``ur5_count``, when given, must agree); ``task_id`` (a file's name)
    over the ``id`` key. Keys that change the world (:data:`REFUSED_KEYS`) are refused by
    name; every other key is ignored and listed in the task's ``ignored``.
    """
    if not isinstance(raw, dict):
        raise TaskError("not a JSON object", path=path)
    raw = {_ALIASES.get(k, k): v for k, v in raw.items()}
    for key, why in REFUSED_KEYS.items():
        if raw.get(key):  # an empty list changes nothing
            raise TaskError(f"not supported: {why}", path=path, field=key)
    speed = raw.get("dynamic_speed")
    if isinstance(speed, bool) or not (speed is None or isinstance(speed, (int, float, dict))):
        raise TaskError(f"must be a number, an object (Ha et al.'s compute_speed) or null, got "
                        f"{speed!r}", path=path, field="dynamic_speed")
    ignored = tuple(sorted(k for k in raw if k not in READ_KEYS and k not in KIT_KEYS))
    n = raw.get("ur5_count")
    if n is not None and (not isinstance(n, int) or isinstance(n, bool) or n < 1):
        raise TaskError(f"must be a positive integer, got {n!r}", path=path, field="ur5_count")
    if "start_config" not in raw:
        raise TaskError("missing", path=path, field="start_config")
    counted = raw["start_config"]
    if not isinstance(counted, list) or not counted:
        raise TaskError("must be a non-empty list of joint configurations", path=path,
                        field="start_config")
    if n is None:
        n = len(counted)  # Ha et al.'s loader takes the arm count from the arrays
    else:
        lengths = {len(v) for k in ("start_config", "base_poses", "target_eff_poses")
                   if isinstance(v := raw.get(k), list)}
        if len(lengths) == 1 and n not in lengths:  # the arrays agree with each other, not with it
            raise TaskError(f"says {n} arms, but the arrays hold {lengths.pop()}", path=path,
                            field="ur5_count")
    base = _array(raw, "base_poses", (n, 7), path)
    start = _array(raw, "start_config", (n, 6), path)
    target = _array(raw, "target_eff_poses", (n, 7), path)
    goal = None if raw.get("goal_config") is None else _array(raw, "goal_config", (n, 6), path)
    start_goal = _optional_configs(raw, "start_goal_config", n, path)
    for key, q in (("start_config", start), ("goal_config", goal), ("start_goal_config", start_goal)):
        if q is not None and not np.all(ur5.check_limits(q[~np.isnan(q).any(-1)])):
            raise TaskError("outside the joint limits (+-2 pi, elbow +-pi)", path=path, field=key)
    d = raw.get("difficulty")
    if d is None:
        d = difficulty(base[:, :3])
    elif not isinstance(d, (int, float)) or isinstance(d, bool) or not math.isfinite(d):
        raise TaskError(f"must be a finite number, got {d!r}", path=path, field="difficulty")
    sampler = raw.get("sampler") or {}
    frames = raw.get("frames")
    if frames is not None and frames != FRAMES:
        raise TaskError(f"unknown frames {frames!r}; this kit reads {FRAMES!r} (Ha et al.'s "
                        "base_link base poses and ee_link targets)", path=path, field="frames")
    if sampler and frames is None:
        base, target = _from_earlier_frames(base, goal, path)
    moving = start_goal is not None and goal is not None and not np.isnan(start_goal).any()
    moving_from, moving_to = (start_goal, goal) if moving else (None, None)
    goal = _goal_config(start_goal, goal, base, target, path)
    task = Task(id=str(raw.get("id", Path(path).stem)) if task_id is None else task_id,
                base_poses=base, start_config=start, goal_config=goal, target_eff_poses=target,
                difficulty=float(d), sampler=sampler, ignored=ignored, moving_from=moving_from,
                moving_to=moving_to, dynamic_speed=speed)
    hit = collision.first_collision(collision.arm_segments(start, base)[:, None])
    if hit is not None:
        what = f"arm {hit.i} in {hit.kind} collision" + (f" with arm {hit.j}" if hit.kind == "arm" else "")
        if sampler if strict_start is None else strict_start:
            raise TaskError(f"start is in collision ({what})", path=path, field="start_config")
        warnings.warn(f"{path}: start is in collision under dgmap's capsule model ({what}); "
                      "loaded with start_in_collision=True", StartContactWarning, stacklevel=2)
        task = Task(**{**task.__dict__, "start_in_collision": True})
    return task


def load_task(path: str | Path, root: str | Path | None = None) -> Task:
    """Read and validate one task file (see :func:`parse_task`). With ``root``, a folder above
    it, a file in a subfolder of ``root`` has the subfolders in its id (``sub-<id>``): Ha et al.'s
    benchmark download repeats ids across its folders."""
    if root is not None:
        sub = _relative(Path(path), Path(root)).parent.parts
        task = load_task(path)
        return Task(**{**task.__dict__, "id": "-".join((*sub, task.id))}) if sub else task
    path = str(path)
    try:
        with open(path) as f:
            raw = json.load(f)
    except FileNotFoundError:
        raise TaskError("no such file", path=path) from None
    except json.JSONDecodeError as e:
        raise TaskError(f"not valid JSON ({e})", path=path) from None
    return parse_task(raw, path, task_id=Path(path).stem)  # the id of the file's (or link's) name


def _relative(path: Path, root: Path) -> Path:
    """``path`` below ``root`` as written (a symlinked file or folder keeps its link's name;
    resolving would give its target's, or fail outside ``root``)."""
    try:
        return path.relative_to(root)
    except ValueError:
        pass
    try:  # the same folder spelt another way (relative, through a link above it)
        return Path(os.path.abspath(path)).relative_to(os.path.abspath(root))
    except ValueError:
        raise TaskError(f"not inside the task folder {root}", path=str(path)) from None


def task_files(folder: str | Path) -> list[Path]:
    """The ``*.json`` files in ``folder`` and its subfolders, symlinked ones followed (each folder
    once), sorted by relative path; as Ha et al.'s ``TaskLoader``, names containing ``config``
    are not tasks and are skipped."""
    folder = Path(folder)
    out, seen = [], set()
    for here, dirs, files in os.walk(folder, followlinks=True):
        real = os.path.realpath(here)
        if real in seen:  # a link back up the tree
            dirs[:] = []
            continue
        seen.add(real)
        out += [Path(here) / f for f in files if f.endswith(".json") and "config" not in f]
    return sorted(out, key=lambda f: f.relative_to(folder).parts)


def warn_ignored(ignored, where: str) -> None:
    """One warning naming every key ignored over a run's task files (their ``Task.ignored``,
    one tuple per file) and in how many files, if any."""
    counts: dict[str, int] = {}
    for keys in ignored:
        for key in keys:
            counts[key] = counts.get(key, 0) + 1
    if counts:
        keys = ", ".join(f"{k!r} ({v} file{'s' if v > 1 else ''})" for k, v in sorted(counts.items()))
        warnings.warn(f"{where}: ignored keys that neither Ha et al.'s loader nor the kit reads: "
                      f"{keys}", stacklevel=3)


def load_tasks(folder: str | Path) -> list[Task]:
    """Every ``*.json`` task in ``folder`` and its subfolders (Ha et al.'s benchmark download is
    one folder per arm count), sorted by relative path. A task in a subfolder has that subfolder
    in its id (``sub-<id>``), so ids stay unique; two files with the same id are an error."""
    folder = Path(folder)
    files = task_files(folder)
    if not files:
        raise TaskError("no task files (*.json) found, subfolders included", path=str(folder))
    out, seen = [], {}
    for f in files:
        task = load_quietly(f, folder)
        if task.id in seen:
            raise TaskError(f"task id {task.id!r} is also that of {seen[task.id]}", path=str(f),
                            field="id")
        seen[task.id] = f
        out.append(task)
    warn_ignored([t.ignored for t in out], str(folder))
    warn_start_contacts(out, str(folder))
    return out


# --------------------------------------------------------------------------------------------
# The generator


def _random_walk(rng: np.random.Generator, n: int, scale: float) -> np.ndarray:
    steps = rng.uniform(-1.0, 1.0, (n, 2))
    steps[1:] *= scale
    return np.cumsum(steps, axis=0)


def sample_layout(rng: np.random.Generator, n: int, lo: float, hi: float, scale: float,
                  max_draws: int = 20000) -> tuple[np.ndarray, float]:
    """Base poses ``(n, 7)`` from the scaled random walk whose difficulty lies in (lo, hi]
    (or equals lo = 0), and that difficulty. Raises TaskError after ``max_draws`` draws."""
    for _ in range(max_draws):
        xy = _random_walk(rng, n, scale)
        gaps = np.linalg.norm(xy[:, None] - xy[None], axis=-1)[np.triu_indices(n, 1)]
        if np.any(gaps <= MIN_BASE_DISTANCE):
            continue
        d = difficulty(xy)
        if (lo < d or d == lo == 0.0) and d <= hi:
            yaw = rng.uniform(0.0, 2 * math.pi, n)
            quat = kinematics.canonical_quat(
                np.stack([np.zeros(n), np.zeros(n), np.sin(yaw / 2), np.cos(yaw / 2)], -1))
            return np.concatenate([xy, np.zeros((n, 1)), quat], -1), d
    raise TaskError(f"no {n}-arm layout with difficulty in ({lo}, {hi}] within {max_draws} "
                    f"draws of the random walk at step scale {scale}", field="difficulty")


def _hemisphere_points(rng: np.random.Generator, count: int) -> np.ndarray:
    """``(count, 3)`` points in the upper half ball of radius REACH (base frame), Ha et al.'s way."""
    r = REACH * np.sqrt(rng.uniform(size=count))
    az = 2 * math.pi * rng.uniform(size=count)
    el = (math.pi / 2) * rng.uniform(size=count)
    return np.stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el)], -1)


def sample_configs(rng: np.random.Generator, base_poses: np.ndarray, per_round: int = 16,
                   max_rounds: int = 50) -> np.ndarray:
    """One collision-free configuration ``(N, 6)`` for arms at ``base_poses`` ``(N, 7)``.

    Each arm, in order: sample points in its hemisphere, solve position-only IK seeded at home,
    and keep the first solution that converged, is within the joint limits, and has no self,
    ground or arm contact with the arms already placed. A round solves ``per_round`` candidates
    for every arm not yet placed in one batched IK call.
    """
    n = len(base_poses)
    chosen: list[np.ndarray] = []
    placed: list[np.ndarray] = []
    for _ in range(max_rounds):
        first = len(chosen)
        if first == n:
            break
        bases = base_poses[first:]
        world = kinematics.transform_points(bases, _hemisphere_points(rng, (n - first) * per_round)
                                            .reshape(n - first, per_round, 3))
        q, ok = kinematics.solve_ik(world, bases[:, None])
        ok &= ur5.check_limits(q)
        segs = collision.arm_segments(q, bases[:, None])  # (arms, per_round, C, 2, 3)
        solo = collision.solo_first_hit(segs.reshape(-1, 1, *segs.shape[2:]))[:, 0]
        ok &= (solo == collision.NO_HIT).reshape(ok.shape)
        for k in range(n - first):
            pick = next((c for c in np.nonzero(ok[k])[0]
                         if all(collision.arm_distance(segs[k, c], p) >= 0.0 for p in placed)), None)
            if pick is None:
                break  # this arm found no place beside the others: a new round from here
            chosen.append(q[k, pick])
            placed.append(segs[k, pick])
    if len(chosen) < n:
        raise TaskError(f"could not place {n} collision-free arms in {max_rounds} rounds")
    return np.array(chosen)


def generate_task(n_arms: int, bucket: str | tuple[float, float], rng: np.random.Generator,
                  task_id: str, max_layouts: int = 50, dynamic: bool = False) -> Task:
    """One task: a layout in the bucket (name or (lo, hi]), then start and goal configurations.
    ``dynamic``: a third configuration after them, as Ha et al.'s ``create_task`` draws start,
    goal and start_goal in that order: the target starts at the third (its forward kinematics)
    and moves to the second (:attr:`Task.moving_from`, :attr:`Task.moving_to`); the first two
    draws are the static task's, so a dynamic task's target ends where the static one's is."""
    lo, hi = _bucket_range(bucket) if isinstance(bucket, str) else bucket
    name = bucket if isinstance(bucket, str) else f"({lo}, {hi}]"
    scale = step_scale(n_arms, bucket if isinstance(bucket, str) else None)
    for _ in range(max_layouts):
        base, d = sample_layout(rng, n_arms, lo, hi, scale)
        try:
            start = sample_configs(rng, base)
            goal = sample_configs(rng, base)
            start_goal = sample_configs(rng, base) if dynamic else None
        except TaskError:
            continue  # a layout too cramped for collision-free configurations: draw another
        sampler = {"name": "random_walk", "step_scale": scale, "bucket": name}
        if dynamic:
            return Task(task_id, base, start, start_goal, kinematics.ee_pose(start_goal, base), d,
                        {**sampler, "dynamic": True}, moving_from=start_goal, moving_to=goal,
                        dynamic_speed=dynamic_speed(start_goal, goal, base))
        target = kinematics.ee_pose(goal, base)
        return Task(task_id, base, start, goal, target, d, sampler)


def dynamic_speed(moving_from: np.ndarray, moving_to: np.ndarray, base_poses: np.ndarray,
                  episode_seconds: float = 20.0, slices: int = 100) -> dict:
    """Ha et al.'s ``compute_speed``, for the ``dynamic_speed`` key of a file: per arm, the
    end effector's displacement over the first of ``slices`` steps of the joint-space line,
    divided by ``episode_seconds / slices`` (their default of 20 s: the moving-target benchmark
    runs 10 s, so its targets move twice as fast as these figures say); max, mean and min over
    the arms, in m/s and rad/s."""
    a = kinematics.ee_pose(moving_from, base_poses)
    b = kinematics.ee_pose(moving_from + (moving_to - moving_from) / slices, base_poses)
    dt = episode_seconds / slices
    lin = np.linalg.norm(b[:, :3] - a[:, :3], axis=-1) / dt
    ang = kinematics.rotation_distance(b[:, 3:], a[:, 3:]) / dt
    stats = lambda v: {"max": float(v.max()), "mean": float(v.mean()), "min": float(v.min())}  # noqa: E731
    return {"speed": stats(lin), "angular-speed": stats(ang)}
    raise TaskError(f"could not make a {n_arms}-arm {name} task within {max_layouts} layouts")


def step_scale(n_arms: int, bucket: str | None) -> float:
    """Random-walk step scale for ``n_arms`` in ``bucket`` (see :data:`STEP_SCALES`)."""
    return STEP_SCALES.get((n_arms, bucket), 1.0) if bucket else 1.0


def task_seed(seed: int, split: str, n_arms: int, bucket: str, index: int) -> np.random.SeedSequence:
    """The seed of task ``index`` of a set: independent of the set's size, so sets nest."""
    if split not in SPLITS:
        raise TaskError(f"unknown split {split!r}: expected one of {', '.join(SPLITS)}", field="split")
    tag = sum(ord(c) * 31**k for k, c in enumerate(bucket)) % (2**31)
    return np.random.SeedSequence([int(seed), SPLITS.index(split), n_arms, tag, index])


def task_id(seed: int, split: str, n_arms: int, bucket: str, index: int, dynamic: bool = False) -> str:
    return f"{split}-{n_arms}arm-{bucket}-s{seed}-{index:05d}" + ("-dynamic" if dynamic else "")


def generate_tasks(n_arms: int, bucket: str, count: int, seed: int, split: str = "test",
                   dynamic: bool = False):
    """Yield ``count`` reproducible tasks for ``n_arms`` arms in ``bucket`` (a generator, so a
    caller can write each as it comes and show progress). ``dynamic``: with a moving target
    (:func:`generate_task`), from the same seeds (task k's layout, start and final target are
    static task k's)."""
    if not isinstance(n_arms, int) or n_arms < 1:
        raise TaskError(f"arm count must be a positive integer, got {n_arms!r}", field="arms")
    if count < 1:
        raise TaskError(f"count must be at least 1, got {count}", field="count")
    _bucket_range(bucket)
    if n_arms == 1 and bucket != "easy":
        raise TaskError("a single arm has difficulty 0: only 'easy' exists", field="difficulty")
    for k in range(count):
        rng = np.random.default_rng(task_seed(seed, split, n_arms, bucket, k))
        yield generate_task(n_arms, bucket, rng, task_id(seed, split, n_arms, bucket, k, dynamic),
                            dynamic=dynamic)


def calibrate_step_scales(arm_counts=range(3, 9), scales=(0.75, 1.0, 1.25, 1.5, 2.0, 2.5, 3.0, 4.0),
                          draws: int = 400, seed: int = 0) -> dict[tuple[int, str], tuple[float, float]]:
    """For each arm count and bucket, the chosen step scale and its acceptance rate, from
    ``draws`` valid random-walk layouts per scale: the smallest scale whose acceptance is at
    least half the best one. Prints a table as it goes."""
    rng = np.random.default_rng(seed)
    rates_by: dict[tuple[int, str], list[tuple[float, float]]] = {}
    for n in arm_counts:
        for s in scales:
            ds = []
            while len(ds) < draws:
                xy = _random_walk(rng, n, s)
                gaps = np.linalg.norm(xy[:, None] - xy[None], axis=-1)[np.triu_indices(n, 1)]
                if np.all(gaps > MIN_BASE_DISTANCE):
                    ds.append(difficulty(xy))
            rates = {b: float(np.mean([bucket_of(d) == b for d in ds])) for b in BUCKETS}
            print(f"arms {n} scale {s:4.2f} " + " ".join(f"{b} {r:.3f}" for b, r in rates.items()),
                  flush=True)
            for b, r in rates.items():
                rates_by.setdefault((n, b), []).append((s, r))
    chosen = {}
    for key, pairs in rates_by.items():
        top = max(r for _, r in pairs)
        chosen[key] = next((s, r) for s, r in pairs if r >= 0.5 * top)
    return chosen


if __name__ == "__main__":
    import sys

    if "--reach" in sys.argv:
        step = WorldConfig().max_joint_step
        for n, bucket in ((1, "easy"), (3, "medium"), (8, "hard")):
            made = list(generate_tasks(n, bucket, 300 // n, seed=1, split="val"))
            steps = np.concatenate([np.ceil(np.abs(t.goal_config - t.start_config).max(-1) / step)
                                    for t in made])
            lo, mid, hi = np.percentile(steps, [10, 50, 90])
            print(f"{n} arms {bucket}: straight reach at {step} rad/step takes {mid:.0f} steps "
                  f"(10%-90%: {lo:.0f}-{hi:.0f}) over {len(steps)} arms")
    if "--quat-boundary" in sys.argv:
        from dgmap.world import observation

        # How close the observation's target quaternions come to each sign convention's boundary
        # (dgmap/observation.py), on the cpu test task set (34 per cell, seed 0).
        margins: dict[str, list] = {}
        for n in range(3, 9):
            for bucket in BUCKETS:
                for t in generate_tasks(n, bucket, 34, seed=0, split="test"):
                    f = observation.all_frames(t.goal_config, t.base_poses, t.target_eff_poses)
                    own, other = np.eye(n, dtype=bool), ~np.eye(n, dtype=bool)
                    tq, bq = f[..., observation.TARGET_QUAT], f[..., observation.BASE_QUAT]
                    ref = kinematics.quat_multiply(bq, observation.HOME_EE_QUAT)
                    for key, value in (
                            ("own target, w-positive: |w|", np.abs(tq[own][:, 3])),
                            ("own target, home-hemisphere: |<q, q_home>|", np.abs((tq[own] * ref[own]).sum(-1))),
                            ("neighbour target, w-positive: |w|", np.abs(tq[other][:, 3])),
                            ("neighbour target, home-hemisphere: |<q, b q_home>|",
                             np.abs((tq[other] * ref[other]).sum(-1))),
                            ("neighbour target, q_home's own hemisphere: |<q, q_home>|",
                             np.abs(tq[other] @ observation.HOME_EE_QUAT)),
                            ("neighbour base (w >= 0 in both): |w|", np.abs(bq[other][:, 3]))):
                        margins.setdefault(key, []).append(value)
        for key, parts in margins.items():
            m = np.concatenate(parts)
            print(f"{key:58s} within 0.1 of the boundary: {np.mean(m < 0.1):6.1%} of {len(m)} "
                  f"(smallest {m.min():.3f})")
    if "--calibrate" in sys.argv:
        for key, (s, r) in calibrate_step_scales().items():
            print(f"    {key}: {s},  # acceptance {r:.3f}")
