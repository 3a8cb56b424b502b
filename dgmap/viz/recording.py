"""Rerun logging of multi-arm episodes, saved as ``.rrd`` recordings.

Every arm is drawn from :data:`dgmap.world.ur5.CAPSULES` (the one capsule table), so the recording
shows the very geometry the collision checker tests. Entities, under ``prefix``:
``arm{i}/capsules`` and ``arm{i}/ee_path`` on the ``"step"`` timeline; ``targets`` (static).
Open a saved file with ``rerun episode.rrd``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr

from dgmap.world import collision, kinematics, ur5

PALETTE = np.array([
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40),
    (148, 103, 189), (140, 86, 75), (227, 119, 194), (23, 190, 207),
], dtype=np.uint8)
"""One RGB colour per arm (arm i takes ``PALETTE[i % 8]``)."""
GREY = np.array((170, 170, 180), dtype=np.uint8)
AXIS_LENGTH = 0.08
"""Metres: length of the x/y/z arrows drawn at each target EE pose."""


def capsule_transforms(segments: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rerun placement of capsules from their end points ``segments`` ``(..., C, 2, 3)``.

    Returns translations ``(..., C, 3)`` (= end point a), quaternions xyzw ``(..., C, 4)``
    rotating +z onto ``b - a``, and lengths ``(..., C)``, so that
    ``b = a + R(quat) @ (0, 0, length)``. A zero-length capsule gets the identity rotation.
    """
    segments = np.asarray(segments, dtype=np.float64)
    if segments.shape[-2:] != (2, 3):
        raise ValueError(f"capsule_transforms needs segments (..., C, 2, 3), got {segments.shape}")
    a, b = segments[..., 0, :], segments[..., 1, :]
    lengths = np.linalg.norm(b - a, axis=-1)
    d = np.where(lengths[..., None] > 0, (b - a) / np.where(lengths > 0, lengths, 1.0)[..., None],
                 np.array([0.0, 0.0, 1.0]))
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
    zero = np.zeros_like(dz)
    # Half-way quaternion from +z to d: (z x d, 1 + z.d). Near d = -z, 1 + dz cancels, so there
    # use a half turn about x (taking +z to -z) followed by the half-way rotation from -z to d:
    # (dy, -dx, 0, 1 - dz) * (1, 0, 0, 0) = (1 - dz, 0, dx, -dy).
    up = np.stack([-dy, dx, zero, 1.0 + dz], -1)
    down = np.stack([1.0 - dz, zero, dx, -dy], -1)
    quat = np.where((dz >= 0)[..., None], up, down)
    quat /= np.linalg.norm(quat, axis=-1, keepdims=True)
    return a.copy(), quat, lengths


def _arm_colour(i: int, color_by_arm: bool) -> np.ndarray:
    return PALETTE[i % len(PALETTE)] if color_by_arm else GREY


def _checked(task, trajectory) -> np.ndarray:
    traj = np.asarray(trajectory, dtype=np.float64)
    if traj.ndim != 3 or traj.shape[1:] != (task.n_arms, ur5.N_JOINTS):
        raise ValueError(f"trajectory must be (T, {task.n_arms}, {ur5.N_JOINTS}) for task "
                         f"{task.id!r} with base_poses {task.base_poses.shape}, got {traj.shape}")
    return traj


def log_episode(rec: rr.RecordingStream, task, trajectory: np.ndarray, *, prefix: str = "world",
                step_offset: int = 0, color_by_arm: bool = True,
                extra_paths: dict[str, np.ndarray] | None = None) -> None:
    """Log one episode of ``task`` into the recording stream ``rec``.

    Static: z-up view coordinates, a floor, the target EE poses (points and x/y/z arrows) and
    ``extra_paths`` (entity name under ``prefix`` -> EE paths ``(K, T', 3)``, e.g. candidate
    plans) as line strips. Per step t of ``trajectory`` ``(T, N, 6)`` (radians), at
    ``step_offset + t`` on the ``"step"`` timeline: each arm's capsules
    (``{prefix}/arm{i}/capsules``) and its EE path up to t (``{prefix}/arm{i}/ee_path``).
    """
    traj, n = _checked(task, trajectory), task.n_arms
    bases = np.asarray(task.base_poses, dtype=np.float64)
    segs = collision.arm_segments(traj, bases)                      # (T, N, C, 2, 3)
    trans, quats, lengths = capsule_transforms(segs)
    ee = kinematics.ee_pose(traj, bases)[..., :3]                   # (T, N, 3)
    colours = [_arm_colour(i, color_by_arm) for i in range(n)]

    rec.log(prefix, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    floor = rr.Boxes3D(centers=[(0.0, 0.0, -0.005)], half_sizes=[(2.0, 2.0, 0.005)],
                       colors=[(200, 200, 200, 80)])
    rec.log(f"{prefix}/floor", floor, static=True)
    targets = np.asarray(task.target_eff_poses, dtype=np.float64)
    axes = kinematics.quat_to_matrix(targets[:, 3:7]) * AXIS_LENGTH  # columns: the pose's x, y, z
    rec.log(f"{prefix}/targets", rr.Points3D(targets[:, :3], radii=0.015, colors=colours,
                                             labels=[f"arm{i}" for i in range(n)]), static=True)
    rec.log(f"{prefix}/targets/axes", rr.Arrows3D(
        origins=np.repeat(targets[:, :3], 3, axis=0),
        vectors=np.swapaxes(axes, 1, 2).reshape(-1, 3),
        colors=np.tile(np.array([(255, 0, 0), (0, 255, 0), (0, 0, 255)], np.uint8), (n, 1))),
        static=True)
    for name, paths in (extra_paths or {}).items():
        paths = np.asarray(paths, dtype=np.float64)
        if paths.ndim != 3 or paths.shape[-1] != 3:
            raise ValueError(f"extra_paths[{name!r}] must be (K, T', 3), got {paths.shape}")
        rec.log(f"{prefix}/{name}", rr.LineStrips3D(list(paths), radii=0.003), static=True)

    radii = ur5.CAPSULE_RADII.astype(np.float32)
    for t in range(len(traj)):
        rec.set_time("step", sequence=step_offset + t)
        for i in range(n):
            rec.log(f"{prefix}/arm{i}/capsules", rr.Capsules3D(
                lengths=lengths[t, i], radii=radii, translations=trans[t, i],
                quaternions=quats[t, i], colors=np.tile(colours[i], (ur5.N_CAPSULES, 1))))
            rec.log(f"{prefix}/arm{i}/ee_path",
                    rr.LineStrips3D([ee[: t + 1, i]], radii=0.004, colors=[colours[i]]))


def save_episode(path: str | Path, task, trajectory: np.ndarray, application_id: str = "dgmap",
                 **log_kwargs) -> Path:
    """Log the episode (see :func:`log_episode`, which takes ``log_kwargs``) into a new
    recording stream, save it to ``path`` (``.rrd``) and return the path."""
    _checked(task, trajectory)  # before the file is created
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(application_id)
    rec.save(path)  # the file sink must be set before anything is logged
    try:
        log_episode(rec, task, trajectory, **log_kwargs)
    finally:
        rec.disconnect()  # flushes and writes the footer; flush() alone leaves the file partial
    return path


def log_markers(rec: rr.RecordingStream, name: str, points: np.ndarray, step: int | None = None,
                color=(255, 0, 0)) -> None:
    """Points ``(K, 3)`` (e.g. conflicts) as markers at entity ``name``: at ``step`` on the
    ``"step"`` timeline, or static when ``step`` is None."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"log_markers needs points (K, 3), got {points.shape}")
    if step is not None:
        rec.set_time("step", sequence=step)
    rec.log(name, rr.Points3D(points, radii=0.02, colors=[color]), static=step is None)


def save_episodes(path: str | Path, episodes: list, application_id: str = "dgmap") -> Path:
    """Several episodes ``[(task, trajectory), ...]`` one after another on the ``"step"``
    timeline, each under its own prefix ``episode{k}`` (cleared when the next one starts)."""
    for task, traj in episodes:
        _checked(task, traj)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(application_id)
    rec.save(path)
    try:
        offset = 0
        for k, (task, traj) in enumerate(episodes):
            if k:
                rec.set_time("step", sequence=offset)
                rec.log(f"episode{k - 1}", rr.Clear(recursive=True))
            log_episode(rec, task, traj, prefix=f"episode{k}", step_offset=offset)
            offset += len(traj)
    finally:
        rec.disconnect()
    return path


def log_planning_call(rec: rr.RecordingStream, world, last, step: int, prefix: str = "plans") -> None:
    """One DG-MAP replanning call at ``step``: every arm's candidate EE paths (the chosen one in
    the arm's colour, the rest grey, repairs included), and the root node's first conflict as
    red markers at the two arms' EE positions at the conflict step."""
    cands = last.candidates
    rec.set_time("step", sequence=step)
    for i in range(cands.n_arms):
        ee = kinematics.ee_pose(cands.states[i], cands.base_poses[i])[..., :3]   # (B, T, 3)
        paths = np.concatenate([np.broadcast_to(kinematics.ee_pose(cands.q0[i], cands.base_poses[i])[:3],
                                                (len(ee), 1, 3)), ee], 1)
        chosen = last.result.plan[i]
        colours = np.tile(GREY, (len(paths), 1))
        colours[chosen] = _arm_colour(i, True)
        radii = np.full(len(paths), 0.002)
        radii[chosen] = 0.006
        rec.log(f"{prefix}/arm{i}", rr.LineStrips3D(list(paths), colors=colours, radii=radii))
    hit = last.root_hit
    if hit is not None and hit.kind == "arm":
        pts = [kinematics.ee_pose(cands.states[a][last.root[a], hit.step], cands.base_poses[a])[:3]
               for a in (hit.i, hit.j)]
        rec.log(f"{prefix}/conflict", rr.Points3D(np.array(pts), radii=0.03, colors=[(255, 0, 0)]))
    else:
        rec.log(f"{prefix}/conflict", rr.Clear(recursive=False))
