"""Per-arm observations (DESIGN.md section 3) as pure functions of joint values.

Layout of one arm's frame, all but the joint values in the reference arm's base frame
(p' = R_base^T (p - base_pos)); quaternions xyzw with w >= 0:

    [ q (6) | EE pose (7) | target EE pose (7) | 10 link points (30) | base pose (7) ]   = 57
    layout "goal" appends                                      [ q_goal - q (6) ]      = 63

The reference frame is the arm's own base for its own observation (so its base pose is the
identity) and the ego arm's base for a neighbour seen from the ego (T_{j->i}(o_j)).

History and pairing (time-major, written down once here and tested):

    single:  [ o_i(t-1) | o_i(t) ]                                  (2 * W,)  114 or 126
    paired:  [ o_j->i(t-1) | o_i(t-1) | o_j->i(t) | o_i(t) ]        (4 * W,)  228 or 252

with W the per-frame width. The oldest frame comes first; before an episode's first step the
first frame is repeated.
"""

from __future__ import annotations

import numpy as np

from dgmap import kinematics, ur5

LAYOUTS = {"paper": 57, "goal": 63}
"""Observation layouts and their per-frame width."""
N_FRAMES = 2


def frame_width(layout: str) -> int:
    if layout not in LAYOUTS:
        raise ValueError(f"unknown observation layout {layout!r}: expected one of {list(LAYOUTS)}")
    return LAYOUTS[layout]


def arm_observation(q: np.ndarray, base_pose: np.ndarray, target_pose: np.ndarray,
                    frame_pose: np.ndarray | None = None, q_goal: np.ndarray | None = None,
                    layout: str = "paper") -> np.ndarray:
    """One arm's observation ``(..., W)``.

    q: ``(..., 6)`` joint values (radians). base_pose, target_pose: ``(7,)`` world poses of the
    arm's base and its target EE pose. frame_pose: ``(7,)`` world pose of the reference base
    (the arm's own base if None). q_goal: ``(6,)``, needed by layout "goal".
    """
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
    return out


def stack_history(frames: list[np.ndarray]) -> np.ndarray:
    """The last ``N_FRAMES`` frames ``(..., W)`` concatenated oldest first ``(..., 2 W)``;
    fewer frames than that are padded by repeating the oldest."""
    if not frames:
        raise ValueError("no observation frames")
    recent = list(frames[-N_FRAMES:])
    recent = [recent[0]] * (N_FRAMES - len(recent)) + recent
    return np.concatenate(recent, -1)


def all_frames(q: np.ndarray, base_poses: np.ndarray, targets: np.ndarray,
               q_goal: np.ndarray | None = None, layout: str = "paper") -> np.ndarray:
    """Every arm seen from every arm's base at once: ``(N_ref, N, W)``, entry ``[r, i]`` equal to
    ``arm_observation(q[i], base_poses[i], targets[i], frame_pose=base_poses[r], q_goal[i])``
    (one forward kinematics per arm; the Ha et al. baselines read all of them every step)."""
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
    return out
