"""Per-arm observations (docs/observations.md) as pure functions of joint values.

Layout of one arm's frame, all but the joint values in the reference arm's base frame
(p' = R_base^T (p - base_pos)); quaternions xyzw, signed by :data:`CONVENTION` (below):

    [ q (6) | EE pose (7) | target EE pose (7) | 10 link points (30) | base pose (7) ]   = 57
    layout "goal" appends                                      [ q_goal - q (6) ]      = 63

The reference frame is the arm's own base for its own observation (so its base pose is the
identity) and the ego arm's base for a neighbour seen from the ego (T_{j->i}(o_j)).

History and pairing (time-major, written down once here and tested):

    single:  [ o_i(t-1) | o_i(t) ]                                  (2 * W,)  114 or 126
    paired:  [ o_j->i(t-1) | o_i(t-1) | o_j->i(t) | o_i(t) ]        (4 * W,)  228 or 252

with W the per-frame width. The oldest frame comes first; before an episode's first step the
first frame is repeated.

Quaternion sign (q and -q are one rotation; a network must see one of them, and the choice
should not jump between nearly equal poses):

* ``home-hemisphere`` (:data:`CONVENTION`): the base orientation has w >= 0; the EE and target
  orientations of arm j lie in the hemisphere of arm j's home EE orientation seen from the
  reference base, ``<q, b (x) q_home> >= 0`` with b that base orientation and q_home the EE
  orientation at ``ur5.HOME`` in the arm's own base frame (tool straight down). For the arm's own
  frame b is the identity, so its EE and target satisfy ``<q, q_home> >= 0``; a neighbour's are
  the product of its base quaternion and its own-frame ones, so they move continuously with it.
  No task target lies within 0.1 of this boundary (``python -m dgmap.world.tasks --quat-boundary``).
* ``w-positive`` (:data:`LEGACY_CONVENTION`, the kit's first): every quaternion has w >= 0.
  Every tool-down orientation has w = 0, so about a fifth of task targets have |w| < 0.1 and the
  sign flips between nearly equal poses. Checkpoints that record no convention used this one.

Base orientations stay w >= 0 in both: they are rotations about z, and any hemisphere cuts the
full circle of yaws somewhere; w >= 0 cuts it at a neighbour turned by 180 degrees, which is
fixed for a whole task.
"""

from __future__ import annotations

import numpy as np

from dgmap.world import kinematics, ur5

LAYOUTS = {"paper": 57, "goal": 63}
"""Observation layouts and their per-frame width."""
N_FRAMES = 2

QUAT_CONVENTIONS = ("home-hemisphere", "w-positive")
CONVENTION = "home-hemisphere"
"""The sign convention the observation builders write and new training records."""
LEGACY_CONVENTION = "w-positive"
"""The convention of checkpoints (and datasets) that record none."""
WORLDS = ("ee_link", "tool")
WORLD = "ee_link"
"""The world the observation builders describe: Ha et al.'s EE (``ee_link``) and base_link base
poses. Models record the world they were trained in."""
LEGACY_WORLD = "tool"
"""The kit's earlier world (checkpoints that record none): the EE a tool tip 0.13 m past the
flange with the flange's orientation, base poses of the DH base. Its models see inputs (EE pose,
targets, base poses, the EE point) that differ from this world's: retrain them."""


def check_world(world: str, what: str) -> None:
    """Warn once per call when ``what`` (a checkpoint) was trained in another world than this one."""
    import warnings

    if world not in WORLDS:
        raise ValueError(f"{what}: unknown world {world!r}: expected one of {WORLDS}")
    if world != WORLD:
        warnings.warn(f"{what} was trained in the kit's earlier world (a 0.13 m tool tip as the EE, "
                      "DH base poses); this world's observations differ (Ha et al.'s ee_link and "
                      "base_link): retrain it on data collected now", stacklevel=3)


HOME_EE_QUAT = kinematics.ee_pose(ur5.HOME)[3:]
"""The EE (``ee_link``) orientation at ``ur5.HOME`` in the base_link frame: (1/sqrt 2, 0,
-1/sqrt 2, 0), its x axis (the tool axis) straight down."""
EE_QUAT, TARGET_QUAT, BASE_QUAT = slice(9, 13), slice(16, 20), slice(53, 57)
"""Where the quaternions sit in a frame."""


def frame_width(layout: str) -> int:
    if layout not in LAYOUTS:
        raise ValueError(f"unknown observation layout {layout!r}: expected one of {list(LAYOUTS)}")
    return LAYOUTS[layout]


def _check_convention(convention: str) -> None:
    if convention not in QUAT_CONVENTIONS:
        raise ValueError(f"unknown quaternion convention {convention!r}: expected one of "
                         f"{list(QUAT_CONVENTIONS)}")


def _quat_product(a, b):
    """Hamilton product ``a b`` of quaternions ``(..., 4)`` xyzw, numpy or torch."""
    ax, ay, az, aw = (a[..., i] for i in range(4))
    bx, by, bz, bw = (b[..., i] for i in range(4))
    return kinematics.array_module(a).stack([
        aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz], -1)


def to_convention(obs, layout: str, convention: str = CONVENTION):
    """Observations ``(..., k W)`` (k frames of ``layout``, numpy or torch) with every
    quaternion re-signed to ``convention``; nothing else changes.

    The sign is a function of each frame alone (its base quaternion gives a neighbour's
    hemisphere), so this maps either convention to the other, and is the identity on frames
    already in ``convention``: a checkpoint's inputs are put into its own convention with it.
    """
    _check_convention(convention)
    width = frame_width(layout)
    if obs.shape[-1] % width:
        raise ValueError(f"observations of width {obs.shape[-1]} are not frames of layout "
                         f"{layout!r} ({width} numbers each)")
    xp = kinematics.array_module(obs)
    f = obs.reshape(*obs.shape[:-1], obs.shape[-1] // width, width)

    def signed(quat, flip):  # where, not a product with +-1.0: keeps float32 float32
        return xp.where(flip, -quat, quat)

    base = signed(f[..., BASE_QUAT], f[..., BASE_QUAT.stop - 1:BASE_QUAT.stop] < 0)
    if convention == LEGACY_CONVENTION:
        ee, target = (signed(f[..., s], f[..., s.stop - 1:s.stop] < 0) for s in (EE_QUAT, TARGET_QUAT))
    else:
        ref = _quat_product(base, kinematics.as_like(HOME_EE_QUAT, base))
        ee, target = (signed(f[..., s], (f[..., s] * ref).sum(-1, keepdims=True) < 0)
                      for s in (EE_QUAT, TARGET_QUAT))
    parts = [f[..., :EE_QUAT.start], ee, f[..., EE_QUAT.stop:TARGET_QUAT.start], target,
             f[..., TARGET_QUAT.stop:BASE_QUAT.start], base, f[..., BASE_QUAT.stop:]]
    return xp.concatenate(parts, -1).reshape(obs.shape)


def arm_observation(q: np.ndarray, base_pose: np.ndarray, target_pose: np.ndarray,
                    frame_pose: np.ndarray | None = None, q_goal: np.ndarray | None = None,
                    layout: str = "paper", convention: str = CONVENTION) -> np.ndarray:
    """One arm's observation ``(..., W)``.

    q: ``(..., 6)`` joint values (radians). base_pose, target_pose: ``(7,)`` world poses of the
    arm's base and its target EE pose. frame_pose: ``(7,)`` world pose of the reference base
    (the arm's own base if None). q_goal: ``(6,)``, needed by layout "goal". convention: the
    quaternions' sign (:data:`QUAT_CONVENTIONS`).
    """
    _check_convention(convention)
    width = frame_width(layout)
    q = np.asarray(q, dtype=np.float64)
    frame_pose = base_pose if frame_pose is None else frame_pose
    to_frame = kinematics.invert_pose(np.asarray(frame_pose, dtype=np.float64))
    frames = kinematics.link_frames(q, base_pose)
    batch = q.shape[:-1]
    ee = kinematics.compose_poses(to_frame, kinematics.matrix_to_pose(frames[..., ur5.EE_LINK, :, :]))
    target = np.broadcast_to(kinematics.compose_poses(to_frame, np.asarray(target_pose, float)),
                             (*batch, 7))
    points = kinematics.transform_points(to_frame, kinematics.link_points(frames))
    base = np.broadcast_to(kinematics.compose_poses(to_frame, np.asarray(base_pose, float)),
                           (*batch, 7))
    parts = [q, ee, target, points.reshape(*batch, 3 * ur5.OBS_POINTS), base]
    if layout == "goal":
        if q_goal is None:
            raise ValueError("layout 'goal' needs the arm's goal configuration q_goal")
        parts.append(np.asarray(q_goal, dtype=np.float64) - q)
    out = np.concatenate(parts, -1)
    assert out.shape[-1] == width
    return to_convention(out, layout, convention)


def padded_history(items) -> list:
    """The last ``N_FRAMES`` of ``items`` (states or frames, oldest first); fewer than that are
    padded by repeating the oldest, as at an episode's first step."""
    recent = list(items[-N_FRAMES:])
    if not recent:
        raise ValueError("no observation frames")
    return [recent[0]] * (N_FRAMES - len(recent)) + recent


def stack_history(frames: list[np.ndarray]) -> np.ndarray:
    """The last ``N_FRAMES`` frames ``(..., W)`` concatenated oldest first ``(..., 2 W)``,
    padded as :func:`padded_history` does."""
    return np.concatenate(padded_history(frames), -1)


def all_frames(q: np.ndarray, base_poses: np.ndarray, targets: np.ndarray,
               q_goal: np.ndarray | None = None, layout: str = "paper",
               convention: str = CONVENTION) -> np.ndarray:
    """Every arm seen from every arm's base at once: ``(N_ref, N, W)``, entry ``[r, i]`` equal to
    ``arm_observation(q[i], base_poses[i], targets[i], frame_pose=base_poses[r], q_goal[i])``
    (one forward kinematics per arm; the Ha et al. baselines read all of them every step)."""
    _check_convention(convention)
    width = frame_width(layout)
    q = np.asarray(q, dtype=np.float64)
    n = len(q)
    frames = kinematics.link_frames(q, base_poses)                                 # (N, 9, 4, 4)
    ee = kinematics.matrix_to_pose(frames[:, ur5.EE_LINK])                         # (N, 7)
    points = kinematics.link_points(frames)                                        # (N, 10, 3)
    to_frame = kinematics.invert_pose(np.asarray(base_poses, np.float64))[:, None]  # (R, 1, 7)
    parts = [np.broadcast_to(q, (n, n, 6)),
             kinematics.compose_poses(to_frame, np.broadcast_to(ee, (n, n, 7))),
             kinematics.compose_poses(to_frame, np.broadcast_to(targets, (n, n, 7))),
             kinematics.transform_points(to_frame, np.broadcast_to(points, (n, n, ur5.OBS_POINTS, 3))
                                         ).reshape(n, n, 3 * ur5.OBS_POINTS),
             kinematics.compose_poses(to_frame, np.broadcast_to(base_poses, (n, n, 7)))]
    if layout == "goal":
        if q_goal is None:
            raise ValueError("layout 'goal' needs the arms' goal configurations q_goal")
        parts.append(np.broadcast_to(np.asarray(q_goal, np.float64) - q, (n, n, 6)))
    out = np.concatenate(parts, -1)
    assert out.shape[-1] == width
    return to_convention(out, layout, convention)
