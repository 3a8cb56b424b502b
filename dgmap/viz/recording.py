"""Rerun logging of multi-arm episodes, saved as ``.rrd`` recordings.

Every arm is drawn twice: as the real UR5 (ur_description's meshes, one entity per link, and
Ha et al.'s ee_link box, placed at every step by ur_description's own joint chain), and as
:data:`dgmap.world.ur5.CAPSULES` (the one capsule table), the very geometry the collision checker
tests ("collision model", hidden by the recording's blueprint, one click to show). Entities,
under ``prefix``: ``arm{i}/links/<link>``, ``arm{i}/capsules`` and ``arm{i}/ee_path`` on the
``"step"`` timeline; ``targets`` (static). With :func:`log_metrics`: ``metrics/...`` time
series and ``log/...`` text entries on the same timeline (docs/recordings.md lists them). Open a
saved file with ``rerun episode.rrd``: it opens on its blueprint (:func:`episode_blueprint`).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from dgmap.world import collision, kinematics, ur5, ur5_mesh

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


MESH_LINKS = (*ur5_mesh.LINK_NAMES, "ee_link")
"""The link entities of each arm's real UR5: ur_description's seven links and Ha et al.'s ee_link."""


def link_transforms(q: np.ndarray, base_pose: np.ndarray) -> np.ndarray:
    """``(T, 8, 4, 4)`` world frames of one arm's :data:`MESH_LINKS` over states ``q`` ``(T, 6)``
    at ``base_pose`` ``(7,)``: ur_description's joint chain (:func:`dgmap.world.ur5_mesh.
    mesh_link_frames`, not the kit's DH kinematics), then Ha et al.'s ee_link joint."""
    base = kinematics.pose_to_matrix(np.asarray(base_pose, np.float64))
    out = np.empty((len(q), len(MESH_LINKS), 4, 4))
    for t, qt in enumerate(np.asarray(q, np.float64)):
        frames = ur5_mesh.mesh_link_frames(qt)
        out[t, :7] = base @ frames
        out[t, 7] = base @ ur5_mesh.ee_frame(qt)
    return out


@lru_cache(maxsize=None)
def _link_meshes() -> tuple:
    """Each link's triangles ``(F, 3, 3)`` in its own frame (ur_description's STL files)."""
    return tuple(ur5_mesh.read_stl(ur5_mesh.asset_dir() / "meshes" / f"{name}.stl")
                 for name in ur5_mesh.MESH_NAMES)


def log_mesh_arms(rec: rr.RecordingStream, task, trajectory: np.ndarray, prefix: str = "world",
                  step_offset: int = 0, colours=None) -> None:
    """The real UR5 of every arm: its link meshes (and the ee_link box) logged once, static, in
    their link frames, and each link's world transform at every step of ``trajectory``."""
    traj = np.asarray(trajectory, np.float64)
    n = task.n_arms
    colours = colours if colours is not None else [PALETTE[i % len(PALETTE)] for i in range(n)]
    (box_xyz, box_size) = ur5_mesh.EE_BOX
    frames = [link_transforms(traj[:, i], task.base_poses[i]) for i in range(n)]
    for i in range(n):
        tint = (0.55 * np.asarray(colours[i], float) + 0.45 * 200).astype(np.uint8)
        for name, tri in zip(ur5_mesh.LINK_NAMES, _link_meshes()):
            rec.log(f"{prefix}/arm{i}/links/{name}", rr.Mesh3D(
                vertex_positions=tri.reshape(-1, 3), triangle_indices=np.arange(3 * len(tri)).reshape(-1, 3),
                albedo_factor=tint), static=True)
        rec.log(f"{prefix}/arm{i}/links/ee_link", rr.Boxes3D(
            centers=[box_xyz], half_sizes=[np.asarray(box_size) / 2], colors=[tint],
            fill_mode="solid"), static=True)
    for t in range(len(traj)):
        rec.set_time("step", sequence=step_offset + t)
        for i in range(n):
            for k, name in enumerate(MESH_LINKS):
                f = frames[i][t, k]
                rec.log(f"{prefix}/arm{i}/links/{name}", rr.Transform3D(translation=f[:3, 3], mat3x3=f[:3, :3]))


def log_metrics(rec: rr.RecordingStream, task, trajectory: np.ndarray, calls=(), outcome: str | None = None,
                step_offset: int = 0, world_config=None) -> None:
    """Numbers over time on the ``"step"`` timeline. Per step: ``metrics/clearance`` (the
    smallest surface distance between two arms' capsules, metres) and, whenever the closest pair
    changes, ``log/clearance``; per arm ``metrics/target_error/position/arm{i}`` (metres) and
    ``metrics/target_error/orientation/arm{i}`` (radians). Per planning call of ``calls``
    (:class:`dgmap.planner.CallRecord`, or anything with such fields) at its step:
    ``metrics/latency/{total,sample,repair,check,search}`` (seconds), ``metrics/search/expanded``,
    ``metrics/search/repairs`` and ``metrics/search/root_conflict`` (1 when the root collided).
    ``outcome``: a ``log/outcome`` entry at the last step."""
    traj = np.asarray(trajectory, np.float64)
    n = task.n_arms
    segs = collision.arm_segments(traj, task.base_poses)                   # (T, N, C, 2, 3)
    ee = kinematics.ee_pose(traj, task.base_poses)                          # (T, N, 7)
    targets = np.asarray(task.target_eff_poses, np.float64)
    pos_err = np.linalg.norm(ee[..., :3] - targets[:, :3], axis=-1)
    rot_err = kinematics.rotation_distance(ee[..., 3:], targets[:, 3:])
    pair = None
    for t in range(len(traj)):
        rec.set_time("step", sequence=step_offset + t)
        if n > 1:
            _, _, arm = collision.state_distances(segs[t])
            i, j = np.unravel_index(int(np.argmin(arm)), arm.shape)
            rec.log("metrics/clearance", rr.Scalars(float(arm[i, j])))
            if (min(i, j), max(i, j)) != pair:
                pair = (int(min(i, j)), int(max(i, j)))
                rec.log("log/clearance", rr.TextLog(f"closest pair: arms {pair[0]} and {pair[1]}, "
                                                    f"{arm[i, j]:.3f} m", level="DEBUG"))
        for a in range(n):
            rec.log(f"metrics/target_error/position/arm{a}", rr.Scalars(float(pos_err[t, a])))
            rec.log(f"metrics/target_error/orientation/arm{a}", rr.Scalars(float(rot_err[t, a])))
    for c in calls or ():
        rec.set_time("step", sequence=step_offset + int(getattr(c, "step", 0)))
        rec.log("metrics/latency/total", rr.Scalars(float(getattr(c, "seconds", 0.0))))
        for part in ("sample", "repair", "check", "search"):
            rec.log(f"metrics/latency/{part}", rr.Scalars(float(getattr(c, f"{part}_seconds", 0.0))))
        rec.log("metrics/search/expanded", rr.Scalars(float(getattr(c, "expanded", 0))))
        rec.log("metrics/search/repairs", rr.Scalars(float(getattr(c, "repairs", 0))))
        rec.log("metrics/search/root_conflict", rr.Scalars(float(bool(getattr(c, "root_conflict", False)))))
    if outcome:
        rec.set_time("step", sequence=step_offset + len(traj) - 1)
        rec.log("log/outcome", rr.TextLog(outcome, level="INFO"))


def episode_blueprint(n_arms: int, prefix: str = "world") -> rrb.Blueprint:
    """The layout a recording opens on: the 3-D view (the capsules, the collision model, hidden:
    show them from the entity tree), beside the time series of latency, clearance and target
    error and the text log."""
    hidden = {f"{prefix}/arm{i}/capsules": rrb.EntityBehavior(visible=False) for i in range(n_arms)}
    return rrb.Blueprint(rrb.Horizontal(
        rrb.Spatial3DView(origin=prefix, name="arms", overrides=hidden),
        rrb.Vertical(rrb.TimeSeriesView(origin="metrics/latency", name="latency per call (s)"),
                     rrb.TimeSeriesView(origin="metrics/clearance", name="smallest clearance between arms (m)"),
                     rrb.TimeSeriesView(origin="metrics/target_error/position", name="distance to target (m)"),
                     rrb.TextLogView(origin="log", name="log")),
        column_shares=[3, 2]), collapse_panels=True)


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
                extra_paths: dict[str, np.ndarray] | None = None, meshes: bool = True,
                moving_targets: np.ndarray | None = None) -> None:
    """Log one episode of ``task`` into the recording stream ``rec``.

    Static: z-up view coordinates, a floor, the target EE poses (points and x/y/z arrows) and
    ``extra_paths`` (entity name under ``prefix`` -> EE paths ``(K, T', 3)``, e.g. candidate
    plans) as line strips. Per step t of ``trajectory`` ``(T, N, 6)`` (radians), at
    ``step_offset + t`` on the ``"step"`` timeline: each arm's capsules
    (``{prefix}/arm{i}/capsules``) and its EE path up to t (``{prefix}/arm{i}/ee_path``);
    with ``meshes``, the real UR5's links too (:func:`log_mesh_arms`). ``moving_targets``
    ``(T, N, 7)`` (a moving-target episode, :attr:`dgmap.planner.Episode.targets`): the targets
    are logged at every step where they are then, not once.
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
    if moving_targets is not None and np.shape(moving_targets) != (len(traj), n, 7):
        raise ValueError(f"moving_targets must be ({len(traj)}, {n}, 7), got {np.shape(moving_targets)}")

    def log_targets(targets: np.ndarray, static: bool) -> None:
        axes = kinematics.quat_to_matrix(targets[:, 3:7]) * AXIS_LENGTH  # columns: the pose's x, y, z
        rec.log(f"{prefix}/targets", rr.Points3D(targets[:, :3], radii=0.015, colors=colours,
                                                 labels=[f"arm{i}" for i in range(n)]), static=static)
        rec.log(f"{prefix}/targets/axes", rr.Arrows3D(
            origins=np.repeat(targets[:, :3], 3, axis=0),
            vectors=np.swapaxes(axes, 1, 2).reshape(-1, 3),
            colors=np.tile(np.array([(255, 0, 0), (0, 255, 0), (0, 0, 255)], np.uint8), (n, 1))),
            static=static)

    if moving_targets is None:
        log_targets(np.asarray(task.target_eff_poses, dtype=np.float64), static=True)
    for name, paths in (extra_paths or {}).items():
        paths = np.asarray(paths, dtype=np.float64)
        if paths.ndim != 3 or paths.shape[-1] != 3:
            raise ValueError(f"extra_paths[{name!r}] must be (K, T', 3), got {paths.shape}")
        rec.log(f"{prefix}/{name}", rr.LineStrips3D(list(paths), radii=0.003), static=True)

    if meshes:
        log_mesh_arms(rec, task, traj, prefix, step_offset, colours)
    radii = ur5.CAPSULE_RADII.astype(np.float32)
    for t in range(len(traj)):
        rec.set_time("step", sequence=step_offset + t)
        if moving_targets is not None:
            log_targets(np.asarray(moving_targets[t], dtype=np.float64), static=False)
        for i in range(n):
            rec.log(f"{prefix}/arm{i}/capsules", rr.Capsules3D(
                lengths=lengths[t, i], radii=radii, translations=trans[t, i],
                quaternions=quats[t, i], colors=np.tile(colours[i], (ur5.N_CAPSULES, 1))))
            rec.log(f"{prefix}/arm{i}/ee_path",
                    rr.LineStrips3D([ee[: t + 1, i]], radii=0.004, colors=[colours[i]]))


def save_episode(path: str | Path, task, trajectory: np.ndarray, application_id: str = "dgmap",
                 calls=(), outcome: str | None = None, search=(), **log_kwargs) -> Path:
    """Log the episode (see :func:`log_episode`, which takes ``log_kwargs``), its numbers over
    time (:func:`log_metrics`: ``calls``, the episode's planning-call records, and ``outcome``),
    the search of every call when given (``search``: ``(step, planning_snapshot)`` pairs) and the
    blueprint it opens on into a new recording stream, save it to ``path`` (``.rrd``) and return
    the path."""
    _checked(task, trajectory)  # before the file is created
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(application_id)
    rec.save(path)  # the file sink must be set before anything is logged
    try:
        rec.send_blueprint(episode_blueprint(task.n_arms, log_kwargs.get("prefix", "world")))
        log_episode(rec, task, trajectory, **log_kwargs)
        log_metrics(rec, task, trajectory, calls, outcome, log_kwargs.get("step_offset", 0))
        for step, snap in search:     # (step, planning_snapshot) of every call, when recorded
            log_planning_snapshot(rec, snap, log_kwargs.get("step_offset", 0) + step)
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


REPAIR_COLOUR = np.array((230, 0, 230), dtype=np.uint8)
"""Repair's plans (the dual-arm model's new plans for an ego) in the search's recordings."""


def planning_snapshot(last) -> dict:
    """What a recording shows of one DG-MAP call (:class:`dgmap.planner.LastCall`), as plain
    arrays: per arm its candidates' EE paths ``(B, T + 1, 3)``, the chosen plan, the plans Repair
    made (``repair``: indices), and every contact met in the search (``conflicts``: rows of
    arm i, arm j, step, and the midpoint of the two EE positions there)."""
    cands, result = last.candidates, last.result
    n = cands.n_arms
    paths, repaired = [], [set() for _ in range(n)]
    for i in range(n):
        ee = kinematics.ee_pose(cands.states[i], cands.base_poses[i])[..., :3]        # (B, T, 3)
        start = kinematics.ee_pose(cands.q0[i], cands.base_poses[i])[:3]
        paths.append(np.concatenate([np.broadcast_to(start, (len(ee), 1, 3)), ee], 1))
    for node in result.tree:
        if node.made_by == "repair":
            parent = result.tree[node.parent].b
            for i in range(n):
                if node.b[i] != parent[i]:
                    repaired[i].add(node.b[i])
    seen, conflicts = set(), []
    for node in result.tree:
        hit = node.hit
        if hit is None or hit.kind != "arm" or (hit.i, hit.j, hit.step) in seen:
            continue
        seen.add((hit.i, hit.j, hit.step))
        mid = 0.5 * (paths[hit.i][node.b[hit.i], hit.step + 1] + paths[hit.j][node.b[hit.j], hit.step + 1])
        conflicts.append((hit.i, hit.j, hit.step, *mid))
    return {"paths": paths, "chosen": tuple(int(b) for b in result.plan),
            "repair": [sorted(r) for r in repaired], "conflicts": np.array(conflicts).reshape(-1, 6)}


def log_planning_snapshot(rec: rr.RecordingStream, snap: dict, step: int, prefix: str = "plans") -> None:
    """One call's :func:`planning_snapshot` at ``step``: each arm's candidate EE paths
    (``{prefix}/arm{i}``: the chosen one thick in the arm's colour, Repair's in magenta, the rest
    grey) and the contacts met in the search (``{prefix}/conflicts``: red points labelled
    ``i-j @ t``)."""
    rec.set_time("step", sequence=step)
    for i, paths in enumerate(snap["paths"]):
        colours = np.tile(GREY, (len(paths), 1))
        colours[list(snap["repair"][i])] = REPAIR_COLOUR
        colours[snap["chosen"][i]] = _arm_colour(i, True)
        radii = np.full(len(paths), 0.002)
        radii[snap["chosen"][i]] = 0.006
        rec.log(f"{prefix}/arm{i}", rr.LineStrips3D(list(paths), colors=colours, radii=radii))
    c = snap["conflicts"]
    if len(c):
        rec.log(f"{prefix}/conflicts", rr.Points3D(c[:, 3:], radii=0.025, colors=[(255, 0, 0)],
                                                   labels=[f"{int(i)}-{int(j)} @ {int(t)}" for i, j, t in c[:, :3]]))
    else:
        rec.log(f"{prefix}/conflicts", rr.Clear(recursive=False))


def log_planning_call(rec: rr.RecordingStream, world, last, step: int, prefix: str = "plans") -> None:
    """One DG-MAP replanning call at ``step`` (:func:`planning_snapshot` of ``last``, logged by
    :func:`log_planning_snapshot`): every arm's candidates, Repair's plans, the search's contacts."""
    log_planning_snapshot(rec, planning_snapshot(last), step, prefix)
