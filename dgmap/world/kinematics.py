"""Batched forward kinematics of the UR5 (numpy or torch) and damped-least-squares IK.

Every function takes any leading batch shape ``...`` and broadcasts the base pose against the
joint values. Poses are ``(..., 7)`` arrays: position xyz (metres) then quaternion xyzw.
The same code runs on numpy arrays and on torch tensors (the planner's batched cost uses
either); the backend follows the type of ``q``.
"""

from __future__ import annotations

import numpy as np

from dgmap.world import ur5

IDENTITY_POSE = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])


def _is_torch(x) -> bool:
    return type(x).__module__.startswith("torch")


def as_like(x, like):
    """``x`` (numpy) as an array of ``like``'s backend, dtype and device."""
    if _is_torch(like):
        import torch

        return torch.as_tensor(x, dtype=like.dtype, device=like.device)
    return np.asarray(x, dtype=like.dtype)


def array_module(x):
    if _is_torch(x):
        import torch

        return torch
    return np


# --------------------------------------------------------------------------------------------
# Quaternions and poses


def quat_to_matrix(quat):
    """``(..., 3, 3)`` rotation matrices of unit quaternions ``quat`` ``(..., 4)`` (xyzw)."""
    xp = array_module(quat)
    x, y, z, w = (quat[..., i] for i in range(4))
    rows = [
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
    ]
    return xp.stack(rows, -1).reshape(*quat.shape[:-1], 3, 3)


def matrix_to_quat(rot):
    """Unit quaternions ``(..., 4)`` (xyzw, canonical sign w >= 0) of rotations ``(..., 3, 3)``.

    Shepperd's method: pick the largest of (w, x, y, z) to divide by, so it is stable everywhere.
    """
    xp = array_module(rot)
    m = rot
    tr = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    cand = xp.stack([
        tr, m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2],
        m[..., 1, 1] - m[..., 0, 0] - m[..., 2, 2], m[..., 2, 2] - m[..., 0, 0] - m[..., 1, 1],
    ], -1)
    # Each row: 4 * (w, x, y, z) * (the chosen component), for the four choices.
    s_w = xp.stack([1 + tr, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0],
                    m[..., 1, 0] - m[..., 0, 1]], -1)
    s_x = xp.stack([m[..., 2, 1] - m[..., 1, 2], 1 + cand[..., 1], m[..., 0, 1] + m[..., 1, 0],
                    m[..., 0, 2] + m[..., 2, 0]], -1)
    s_y = xp.stack([m[..., 0, 2] - m[..., 2, 0], m[..., 0, 1] + m[..., 1, 0], 1 + cand[..., 2],
                    m[..., 1, 2] + m[..., 2, 1]], -1)
    s_z = xp.stack([m[..., 1, 0] - m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0],
                    m[..., 1, 2] + m[..., 2, 1], 1 + cand[..., 3]], -1)
    options = xp.stack([s_w, s_x, s_y, s_z], -2)  # (..., 4 choices, 4 wxyz)
    best = cand.argmax(-1)[..., None, None]
    take = np.take_along_axis if xp is np else xp.take_along_dim
    wxyz = take(options, best, -2)[..., 0, :]
    wxyz = wxyz / xp.sqrt((wxyz * wxyz).sum(-1))[..., None]
    wxyz = wxyz * xp.where(wxyz[..., :1] < 0, -1.0, 1.0)
    return xp.stack([wxyz[..., 1], wxyz[..., 2], wxyz[..., 3], wxyz[..., 0]], -1)


def canonical_quat(quat):
    """Quaternions ``(..., 4)`` xyzw with the sign chosen so that w >= 0."""
    xp = array_module(quat)
    return quat * xp.where(quat[..., 3:4] < 0, -1.0, 1.0)


def pose_to_matrix(pose):
    """``(..., 4, 4)`` homogeneous transforms of poses ``(..., 7)`` (xyz, xyzw)."""
    xp = array_module(pose)
    rot = quat_to_matrix(pose[..., 3:7])
    top = xp.concatenate([rot, pose[..., :3, None]], -1)
    bottom = xp.broadcast_to(as_like(np.array([0.0, 0.0, 0.0, 1.0]), pose), (*pose.shape[:-1], 1, 4))
    return xp.concatenate([top, bottom], -2)


def matrix_to_pose(mat):
    """Poses ``(..., 7)`` (xyz, xyzw with w >= 0) of transforms ``(..., 4, 4)``."""
    xp = array_module(mat)
    return xp.concatenate([mat[..., :3, 3], matrix_to_quat(mat[..., :3, :3])], -1)


def invert_pose(pose: np.ndarray) -> np.ndarray:
    """Inverse of poses ``(..., 7)``."""
    rot = quat_to_matrix(pose[..., 3:7])
    quat = pose[..., 3:7] * np.array([-1.0, -1.0, -1.0, 1.0])
    pos = -np.einsum("...ji,...j->...i", rot, pose[..., :3])
    return np.concatenate([pos, canonical_quat(quat)], -1)


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` of quaternions ``(..., 4)`` xyzw."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ], -1)


def transform_points(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points ``(..., P, 3)`` mapped by poses ``(..., 7)``: ``R p + t``."""
    rot = quat_to_matrix(pose[..., 3:7])
    return np.einsum("...ij,...pj->...pi", rot, points) + pose[..., None, :3]


def compose_poses(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pose ``a * b`` ``(..., 7)``: first ``b``, then ``a``."""
    pos = transform_points(a, b[..., None, :3])[..., 0, :]
    return np.concatenate([pos, canonical_quat(quat_multiply(a[..., 3:7], b[..., 3:7]))], -1)


def rotation_distance(qa, qb):
    """Angle (radians) between orientations ``(..., 4)``: 2 arccos |<qa, qb>|."""
    xp = array_module(qa)
    dot = xp.abs((qa * qb).sum(-1))
    return 2 * xp.arccos(xp.clip(dot, 0.0, 1.0))


# --------------------------------------------------------------------------------------------
# Forward kinematics

# Fixed transform of DH row k: Tz(d_k) Tx(a_k) Rx(alpha_k); and the flange -> EE transform.
DH_FIXED = np.zeros((6, 4, 4))
for _k in range(6):
    _ca, _sa = np.cos(ur5.DH_ALPHA[_k]), np.sin(ur5.DH_ALPHA[_k])
    DH_FIXED[_k] = [[1, 0, 0, ur5.DH_A[_k]], [0, _ca, -_sa, 0], [0, _sa, _ca, ur5.DH_D[_k]],
                     [0, 0, 0, 1]]
DH_FIXED[np.abs(DH_FIXED) < 1e-15] = 0.0

def base_matrix(base_pose):
    """``(..., 4, 4)`` the DH base frames (the kit's link 0) of arms whose ur_description
    ``base_link`` stands at ``base_pose`` ``(..., 7)``: the one place the convention turns."""
    return pose_to_matrix(base_pose) @ as_like(ur5.DH_BASE_IN_BASE_LINK, base_pose)


def _rotate_z(frame, c, s):
    """``frame @ Rz(theta)`` for ``frame`` ``(..., 4, 4)``, given cos and sin ``(...)``."""
    xp = array_module(frame)
    x, y = frame[..., :, 0], frame[..., :, 1]
    cols = [x * c[..., None] + y * s[..., None], y * c[..., None] - x * s[..., None],
            frame[..., :, 2], frame[..., :, 3]]
    return xp.stack(cols, -1)


def link_frames(q, base_pose=None):
    """World frames of the URDF's links 0..8: ``(..., 9, 4, 4)`` (link 0 the DH base, 7 the
    flange, 8 the EE, Ha et al.'s ``ee_link``).

    q: ``(..., 6)`` joint values (radians). base_pose: ``(..., 7)`` or ``(7,)``, the pose of
    ur_description's ``base_link`` (the DH base turned by pi about z); identity if None.
    """
    xp = array_module(q)
    batch = q.shape[:-1]
    if base_pose is None:
        base_pose = as_like(IDENTITY_POSE, q)
    base = xp.broadcast_to(base_matrix(as_like(base_pose, q)), (*batch, 4, 4))
    cos, sin = xp.cos(q), xp.sin(q)
    frames = [base]
    dh = as_like(DH_FIXED, q)
    current = base
    for k in range(6):
        link = _rotate_z(current, cos[..., k], sin[..., k])
        frames.append(link)
        current = link @ dh[k]
    frames.append(current)  # flange = DH frame 6
    frames.append(current @ as_like(ur5.EE_IN_FLANGE, q))
    return xp.stack(frames, -3)


def ee_pose(q, base_pose=None):
    """End-effector (``ee_link``) pose ``(..., 7)`` of configurations ``q`` ``(..., 6)``."""
    return matrix_to_pose(link_frames(q, base_pose)[..., ur5.EE_LINK, :, :])


def capsule_segments(frames):
    """Capsule end points in the world: ``(..., C, 2, 3)`` from link frames ``(..., 9, 4, 4)``."""
    f = frames[..., ur5.CAPSULE_LINKS, :, :]  # (..., C, 4, 4)
    ends = as_like(np.stack([ur5.CAPSULE_A, ur5.CAPSULE_B], 1), frames)  # (C, 2, 3)
    rot, trans = f[..., None, :3, :3], f[..., None, :3, 3]
    return (rot @ ends[..., None])[..., 0] + trans


def link_points(frames):
    """The 10 observation points ``(..., 10, 3)`` (:data:`dgmap.world.ur5.OBS_POINT_OFFSETS`)."""
    f = frames[..., ur5.OBS_POINT_LINKS, :, :]  # (..., 10, 4, 4)
    offsets = as_like(ur5.OBS_POINT_OFFSETS, frames)
    return (f[..., :3, :3] @ offsets[..., None])[..., 0] + f[..., :3, 3]


# --------------------------------------------------------------------------------------------
# Inverse kinematics


def jacobian(frames: np.ndarray) -> np.ndarray:
    """Geometric EE Jacobian ``(..., 6, 6)`` (rows: linear xyz, angular xyz) from link frames."""
    axes = frames[..., 1:7, :3, 2]      # joint k turns about z of link k+1
    origins = frames[..., 1:7, :3, 3]
    ee = frames[..., ur5.EE_LINK, None, :3, 3]
    lin = np.cross(axes, ee - origins)
    return np.concatenate([np.swapaxes(lin, -1, -2), np.swapaxes(axes, -1, -2)], -2)


def _rotation_error(rot: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Small-angle rotation vector ``(..., 3)`` (world frame) taking ``rot`` to ``target``."""
    return 0.5 * np.cross(rot, target, axis=-2).sum(-1)


def solve_ik(target_pos: np.ndarray, base_pose: np.ndarray, q0: np.ndarray | None = None,
             target_quat: np.ndarray | None = None, iters: int = 200, damping: float = 0.05,
             max_step: float = 0.3, tol_pos: float = 1e-4, tol_rot: float = 1e-3):
    """Damped-least-squares IK for a batch of targets.

    target_pos: ``(..., 3)`` world EE positions (metres). base_pose: ``(..., 7)`` or ``(7,)``.
    q0: seed ``(..., 6)`` (home if None). target_quat: ``(..., 4)`` xyzw, or None for
    position-only IK (Ha et al.'s task generator). Returns ``(q, converged)``: ``(..., 6)``
    radians and ``(...)`` bool. A converged solution may still violate the joint limits; see
    :func:`dgmap.world.ur5.check_limits`.
    """
    target_pos = np.asarray(target_pos, dtype=np.float64)
    batch = target_pos.shape[:-1]
    q = np.array(np.broadcast_to(ur5.HOME if q0 is None else q0, (*batch, 6)), dtype=np.float64)
    base_pose = np.broadcast_to(np.asarray(base_pose, dtype=np.float64), (*batch, 7))
    target_rot = None if target_quat is None else quat_to_matrix(np.asarray(target_quat, float))
    dim = 3 if target_rot is None else 6
    eye = np.eye(dim) * damping**2
    done = np.zeros(batch, dtype=bool)
    for _ in range(iters):
        frames = link_frames(q, base_pose)
        err_pos = target_pos - frames[..., ur5.EE_LINK, :3, 3]
        conv = np.linalg.norm(err_pos, axis=-1) < tol_pos
        err = err_pos
        jac = jacobian(frames)[..., :dim, :]
        if target_rot is not None:
            rot = frames[..., ur5.EE_LINK, :3, :3]
            err_rot = _rotation_error(rot, target_rot)
            # The small-angle error vanishes at a half turn too (sin 180 = 0): also ask that the
            # angle itself is small, trace(R^T T) = 1 + 2 cos(angle).
            conv &= (np.linalg.norm(err_rot, axis=-1) < tol_rot) & \
                (np.einsum("...ij,...ij->...", rot, target_rot) > 1.0 + 2.0 * np.cos(tol_rot))
            err = np.concatenate([err_pos, err_rot], -1)
        done = conv
        if done.all():
            break
        jjt = jac @ np.swapaxes(jac, -1, -2) + eye
        dq = np.einsum("...ji,...j->...i", jac, np.linalg.solve(jjt, err[..., None])[..., 0])
        scale = np.maximum(1.0, np.abs(dq).max(-1, keepdims=True) / max_step)
        q = np.where(done[..., None], q, q + dq / scale)
    return q, done
