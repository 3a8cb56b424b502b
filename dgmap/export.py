"""Trajectories a controller can take: an executed episode retimed under the arms' limits, re-checked,
and written as a CSV and as a JSON in the fields of ROS's ``trajectory_msgs/JointTrajectory``.

The kit executes a plan as joint states at 20 Hz, each step a straight joint motion of at most
0.02 rad per joint, with instant changes of velocity between steps. A controller wants time
stamps and motion inside the joints' velocity and acceleration limits. :func:`retime` takes the
team's **stacked** path (every arm's joints together, so the arms keep their relative timing and
the collision checks of the episode stay valid), puts a cubic spline through its distinct states
and time-parameterizes it by TOPP-RA (``toppra``: time-optimal along a fixed geometric path under
per-joint velocity and acceleration bounds), then slows the result uniformly if its samples pass
a limit anywhere (TOPP-RA bounds the path at its grid points; the spline's curvature between them
can ask for up to a third more acceleration). :func:`check` re-checks what it made: every sampled
state and the straight motion between consecutive samples by the kit's continuous capsule check,
every sampled state on the real meshes, each sample's distance to the executed path, the limits
and the time stamps. Why TOPP-RA and not Ruckig: docs/own_arms.md ("Retiming", measured by
``python bench/retiming.py``).

Limits (:data:`VELOCITY_LIMITS`, :data:`ACCELERATION_LIMIT`): velocities from ur_description's UR5
(3.15 rad/s for the first three joints, 3.2 for the wrists); the URDF gives no acceleration, so the
default is URScript's ``movej`` default, 1.4 rad/s^2, for every joint (conservative: the arm can
do more).
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dgmap.errors import DgmapError
from dgmap.world import collision, ur5

JOINT_NAMES = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
               "wrist_2_joint", "wrist_3_joint")
"""ur_description's names of the UR5's six joints, base to tool."""
VELOCITY_LIMITS = np.array(ur5.VELOCITY_LIMITS)
"""rad/s per joint: ur_description's UR5 URDF (its ``<limit velocity=...>``)."""
ACCELERATION_LIMIT = 1.4
"""rad/s^2 for every joint: URScript's ``movej`` default (the URDF states none)."""
CONTROL_RATE = 125.0
"""Hz: the samples of an export, the UR CB3 controller's rate."""
SUBDIVIDE = 2
"""Collinear pieces each executed step is cut into before the spline is fitted."""
PATH_TOLERANCE = 0.005
"""rad: the largest joint-space distance (max over joints) a sample may lie from the executed
path; :func:`check` reports each sample's, and the spline through 0.02-rad steps keeps within
about 0.003 on the benchmark's episodes (docs/own_arms.md)."""


class ExportError(DgmapError):
    """A trajectory that cannot be exported, or whose export fails its re-check."""


@dataclass(frozen=True)
class Retimed:
    """A retimed team trajectory: ``t`` ``(K,)`` seconds from 0, strictly increasing; ``q`` and
    ``qd`` ``(K, N, 6)`` positions (rad) and velocities (rad/s); ``qdd`` accelerations."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    velocity: np.ndarray
    """``(6,)`` the velocity limits it keeps (rad/s)."""
    acceleration: np.ndarray
    """``(6,)`` the acceleration limits it keeps (rad/s^2)."""
    slowed: float
    """The uniform slow-down applied after TOPP-RA (1: none)."""

    @property
    def duration(self) -> float:
        return float(self.t[-1])


def distinct_states(trajectory: np.ndarray) -> np.ndarray:
    """The stacked states ``(P, N * 6)`` of ``trajectory`` ``(T + 1, N, 6)`` without repeats
    (steps where every arm held)."""
    flat = np.asarray(trajectory, np.float64).reshape(len(trajectory), -1)
    keep = np.r_[True, np.abs(np.diff(flat, axis=0)).max(axis=1) > 1e-12]
    return flat[keep]


def retime(trajectory: np.ndarray, rate: float = CONTROL_RATE,
           velocity: np.ndarray = VELOCITY_LIMITS,
           acceleration: float | np.ndarray = ACCELERATION_LIMIT) -> Retimed:
    """The executed ``trajectory`` ``(T + 1, N, 6)`` (radians, the kit's 20 Hz states) as a
    time law under per-joint ``velocity`` (rad/s, ``(6,)``) and ``acceleration`` (rad/s^2,
    a number or ``(6,)``) limits, every arm on one clock, sampled at ``rate`` Hz (the last
    sample at the end, at rest)."""
    import toppra
    import toppra.algorithm
    import toppra.constraint

    toppra.setup_logging("WARNING")
    trajectory = np.asarray(trajectory, np.float64)
    if trajectory.ndim != 3 or trajectory.shape[-1] != ur5.N_JOINTS or not np.isfinite(trajectory).all():
        raise ExportError(f"trajectory must be finite (T + 1, N, 6) radians, got shape {trajectory.shape}")
    if rate <= 0:
        raise ExportError(f"rate must be positive Hz, got {rate}")
    n = trajectory.shape[1]
    vel = np.broadcast_to(np.asarray(velocity, np.float64), (ur5.N_JOINTS,)).copy()
    acc = np.broadcast_to(np.asarray(acceleration, np.float64), (ur5.N_JOINTS,)).copy()
    if (vel <= 0).any() or (acc <= 0).any():
        raise ExportError("velocity and acceleration limits must be positive")
    way = distinct_states(trajectory)
    if len(way) < 2:  # nothing moved: one sample at rest
        q = trajectory[:1]
        zero = np.zeros_like(q)
        return Retimed(np.zeros(1), q, zero, zero, vel, acc, 1.0)
    # each step cut in SUBDIVIDE collinear pieces: the spline through them keeps to the straight
    # motions and bends only near the corners between them
    f = (np.arange(SUBDIVIDE) / SUBDIVIDE)[None, :, None]
    way = np.concatenate([(way[:-1, None] + f * np.diff(way, axis=0)[:, None]).reshape(-1, way.shape[1]),
                          way[-1:]])
    ss = np.r_[0.0, np.cumsum(np.abs(np.diff(way, axis=0)).max(axis=1))]
    v_all, a_all = np.tile(vel, n), np.tile(acc, n)
    path = toppra.SplineInterpolator(ss, way)
    grid = ss
    solver = toppra.algorithm.TOPPRA(
        [toppra.constraint.JointVelocityConstraint(np.stack([-v_all, v_all], 1)),
         toppra.constraint.JointAccelerationConstraint(np.stack([-a_all, a_all], 1))],
        path, gridpoints=grid, parametrizer="ParametrizeConstAccel")
    law = solver.compute_trajectory()
    if law is None:
        raise ExportError("TOPP-RA found no time law for this path under the limits")
    # Between grid points the spline can ask for more than TOPP-RA bounded at them: slow the
    # whole law uniformly by k (velocities / k, accelerations / k^2) until the samples keep both.
    k = 1.0
    for _ in range(20):
        t = np.r_[np.arange(0.0, law.duration * k, 1.0 / rate), law.duration * k]
        t = t[np.r_[np.diff(t) > 1e-9, True]]
        s = t / k
        q, qd, qdd = law(s), law(s, 1) / k, law(s, 2) / k**2
        over = max(float(np.max(np.abs(qd) / v_all)), float(np.sqrt(np.max(np.abs(qdd) / a_all))))
        if over <= 1.0:
            break
        k *= over * 1.0001
    else:
        raise ExportError("the retimed samples keep passing the limits after 20 slow-downs")
    q[0], q[-1] = way[0], way[-1]           # the spline's ends are the path's, to rounding
    qd[-1] = 0.0
    shape = (len(t), n, ur5.N_JOINTS)
    return Retimed(t, q.reshape(shape), qd.reshape(shape), qdd.reshape(shape), vel, acc, k)


def path_deviation(points: np.ndarray, trajectory: np.ndarray) -> np.ndarray:
    """``(K,)`` each stacked point's distance (rad, the largest over joints) to the executed
    path, the polyline through ``trajectory`` ``(T + 1, N, 6)``'s states. ``points``
    ``(K, N, 6)``."""
    way = distinct_states(trajectory)
    pts = np.asarray(points, np.float64).reshape(len(points), -1)
    if len(way) == 1:
        return np.abs(pts - way[0]).max(axis=1)
    best = np.full(len(pts), np.inf)
    for a, b in zip(way[:-1], way[1:]):
        ab = b - a
        u = np.clip((pts - a) @ ab / (ab @ ab), 0.0, 1.0)
        best = np.minimum(best, np.abs(pts - (a + u[:, None] * ab)).max(axis=1))
    return best


def check(retimed: Retimed, trajectory: np.ndarray, base_poses: np.ndarray,
          tolerance: float = PATH_TOLERANCE, meshes: bool = True) -> dict:
    """Re-check ``retimed`` against the executed ``trajectory`` of arms at ``base_poses``:
    time stamps strictly increasing from 0; every sample within the velocity and acceleration
    limits (1e-9 slack); every sample within ``tolerance`` of the executed path; every sample
    and the straight motion between consecutive samples clear by the kit's continuous capsule
    check; every sample clear on the real meshes (``meshes``). Returns the measures and
    ``ok``; :func:`export` refuses to write a trajectory whose ``ok`` is False."""
    t, q = retimed.t, retimed.q
    deviation = path_deviation(q, trajectory)
    hit = (collision.first_motion_collision(np.swapaxes(q, 0, 1), base_poses) if len(q) > 1
           else collision.first_collision(collision.arm_segments(q[0], base_poses)[:, None]))
    mesh_hit = None
    if meshes:
        from dgmap.world import sim

        with sim.PyBulletChecker(base_poses, model="meshes") as checker:
            mesh_hit = checker.first_collision_step(q)
    out = {
        "samples": len(t), "duration_s": float(t[-1]), "slowed": retimed.slowed,
        "times_increasing": bool(t[0] == 0.0 and np.all(np.diff(t) > 0)),
        "max_velocity_ratio": float(np.max(np.abs(retimed.qd) / retimed.velocity)),
        "max_acceleration_ratio": float(np.max(np.abs(retimed.qdd) / retimed.acceleration)),
        "max_path_deviation_rad": float(deviation.max()),
        "capsule_collision": None if hit is None else hit._asdict(),
        "mesh_collision_sample": mesh_hit,
        "ends_at_rest": bool(np.all(retimed.qd[-1] == 0.0)),
    }
    out["ok"] = bool(out["times_increasing"] and out["max_velocity_ratio"] <= 1 + 1e-9
                     and out["max_acceleration_ratio"] <= 1 + 1e-9
                     and out["max_path_deviation_rad"] <= tolerance
                     and hit is None and mesh_hit is None)
    return out


def joint_names(n_arms: int) -> list[str]:
    """``arm<i>/<joint>`` for every arm and joint, in the stacked order."""
    return [f"arm{i}/{name}" for i in range(n_arms) for name in JOINT_NAMES]


def joint_trajectory(retimed: Retimed) -> dict:
    """The fields of a ``trajectory_msgs/JointTrajectory``: ``joint_names`` and ``points``, each
    with ``positions``, ``velocities`` and ``time_from_start`` (``sec``, ``nanosec``)."""
    k, n = retimed.q.shape[:2]
    points = []
    for t, q, qd in zip(retimed.t, retimed.q.reshape(k, -1), retimed.qd.reshape(k, -1)):
        sec = int(np.floor(t))
        points.append({"positions": q.tolist(), "velocities": qd.tolist(),
                       "time_from_start": {"sec": sec, "nanosec": int(round((t - sec) * 1e9))}})
        if points[-1]["time_from_start"]["nanosec"] == 1_000_000_000:
            points[-1]["time_from_start"] = {"sec": sec + 1, "nanosec": 0}
    return {"joint_names": joint_names(n), "points": points}


def export(out: str | Path, trajectory: np.ndarray, base_poses: np.ndarray,
           rate: float = CONTROL_RATE, acceleration: float = ACCELERATION_LIMIT,
           stem: str = "trajectory") -> dict[str, Path]:
    """Retime, re-check and write ``<stem>.csv`` (a ``t`` column in seconds, then one position
    column per joint, ``arm<i>/<joint>``), ``<stem>.json`` (a ``JointTrajectory``'s fields) and
    ``<stem>.meta.json`` (the base poses, the limits, the rate, the kit's version and the
    re-check) into the folder ``out``. A trajectory whose re-check fails is not written: the
    error says which measure failed."""
    from importlib.metadata import version

    from dgmap.io import atomic_write_json, atomic_write_text

    trajectory = np.asarray(trajectory, np.float64)
    base_poses = np.asarray(base_poses, np.float64)
    if base_poses.shape != (trajectory.shape[1], 7):
        raise ExportError(f"base_poses must be ({trajectory.shape[1]}, 7), got {base_poses.shape}")
    law = retime(trajectory, rate, acceleration=acceleration)
    report = check(law, trajectory, base_poses)
    if not report["ok"]:
        failed = {k: v for k, v in report.items() if k not in ("samples", "duration_s", "slowed")}
        raise ExportError(f"the retimed trajectory fails its re-check: {failed}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    names = joint_names(trajectory.shape[1])
    rows = [["t", *names]]
    rows += [[f"{t:.6f}", *(f"{v:.9f}" for v in q)] for t, q in zip(law.t, law.q.reshape(len(law.t), -1))]
    import io

    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(rows)
    paths = {"csv": out / f"{stem}.csv", "json": out / f"{stem}.json", "meta": out / f"{stem}.meta.json"}
    atomic_write_text(paths["csv"], buf.getvalue())
    atomic_write_json(paths["json"], joint_trajectory(law))
    atomic_write_json(paths["meta"], {
        "dgmap_version": version("dgmap"), "rate_hz": rate, "joint_names": names,
        "base_poses": [[p[:3].tolist(), p[3:].tolist()] for p in base_poses],
        "velocity_limits_rad_s": law.velocity.tolist(),
        "acceleration_limits_rad_s2": law.acceleration.tolist(),
        "limits_source": "velocity: ur_description's UR5 URDF; acceleration: URScript movej's "
                         "default (the URDF states none)",
        "retiming": "TOPP-RA (toppra) on a cubic spline through the executed states, all arms on "
                    "one time law", "check": report})
    return paths


def read_csv(path: str | Path) -> tuple[list[str], np.ndarray]:
    """The joint names and the ``(K, 1 + 6 N)`` numbers (``t`` first) of an exported CSV."""
    with open(path) as f:
        rows = list(csv.reader(f))
    return rows[0][1:], np.array(rows[1:], dtype=np.float64)


def meta(path: str | Path) -> dict:
    return json.loads(Path(path).read_text())
