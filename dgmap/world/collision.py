"""Fast capsule collision checking: compiled kernels and the planner's two entry points.

An arm's state is the ``(C, 2, 3)`` array of its capsules' end points in the world
(:func:`arm_segments`), with radii from :data:`dgmap.world.ur5.CAPSULE_RADII`. Two capsules collide when
the distance between their surfaces is below ``margin`` (metres; 0 = touching counts only when
they overlap). Three kinds of contact: ``self`` (capsules of one arm on links at least two joints
apart, :data:`dgmap.world.ur5.SELF_PAIRS`), ``ground`` (the floor z = 0) and ``arm`` (any capsule of one
arm against any of another).

Entry points:

* :func:`first_collision` -- over a horizon of N arms' states, the earliest contact of any kind,
  checking **all** arm pairs.
* :class:`PairwiseChecker` -- the candidate-set checker of the DG-MAP search: every arm holds B
  candidate plans; ``pair(i, b_i, j, b_j)`` is the first colliding step of one plan pair, cached
  under the key (i, b_i, j, b_j); ``table(i, j)`` fills a whole B x B block in one kernel call.

Speed comes from numba (cache=True, so a fresh clone compiles once), bounding-sphere culling per
arm state and per capsule, early exit at the first colliding step, and in the candidate tables a
bisection of close motions that computes each of its points once (:func:`_arm_motion_hits`: the
answers of the plain one, :func:`_motion_hits`, at a third of its cost near contacts).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from dgmap.world import kinematics, ur5

NO_HIT = -1
"""Returned as the step of a pair or plan that never collides within the horizon."""

_RADII = ur5.CAPSULE_RADII.astype(np.float64)
_SELF = ur5.SELF_PAIRS
_GROUND = ur5.GROUND_CAPSULES


class Collision(NamedTuple):
    """The first contact found: at ``step`` (index into the states), between arm ``i`` and ``j``.

    kind is ``"arm"`` (i < j), ``"self"`` (j == i) or ``"ground"`` (j == -1).
    """

    step: int
    i: int
    j: int
    kind: str


def arm_segments(q: np.ndarray, base_pose: np.ndarray) -> np.ndarray:
    """Capsule end points ``(..., C, 2, 3)`` of configurations ``q`` ``(..., 6)`` at
    ``base_pose`` ``(..., 7)`` (broadcast). The compiled twin of
    ``kinematics.capsule_segments(kinematics.link_frames(q, base_pose))``, tested equal to it."""
    q = np.asarray(q, dtype=np.float64)
    base_pose = np.asarray(base_pose, dtype=np.float64)
    if q.shape[-1:] != (ur5.N_JOINTS,) or base_pose.shape[-1:] != (7,):
        raise ValueError(f"arm_segments needs q (..., 6) and base_pose (..., 7), got "
                         f"{q.shape} and {base_pose.shape}")
    base = kinematics.base_matrix(base_pose)
    shape = np.broadcast_shapes(q.shape[:-1], base.shape[:-2])
    q = np.ascontiguousarray(np.broadcast_to(q, (*shape, 6))).reshape(-1, 6)
    base = np.ascontiguousarray(np.broadcast_to(base, (*shape, 4, 4))).reshape(-1, 4, 4)
    out = np.empty((q.shape[0], ur5.N_CAPSULES, 2, 3))
    _segments_kernel(q, base, kinematics.DH_FIXED, ur5.CAPSULE_LINKS, ur5.CAPSULE_A,
                     ur5.CAPSULE_B, out)
    return out.reshape(*shape, ur5.N_CAPSULES, 2, 3)


@numba.njit(cache=True)
def _segments_kernel(q, base, dh, cap_links, cap_a, cap_b, out):
    """Forward kinematics straight to capsule end points, for ``q`` (M, 6), ``base`` (M, 4, 4)."""
    frames = np.empty((8, 4, 4))
    nxt = np.empty((4, 4))
    for m in range(q.shape[0]):
        _fk_segments(q[m], base[m], dh, cap_links, cap_a, cap_b, frames, nxt, out[m])


@numba.njit(cache=True)
def _fk_segments(q, base, dh, cap_links, cap_a, cap_b, frames, nxt, out):
    """Capsule end points ``out`` (C, 2, 3) of one configuration ``q`` (6,) at ``base`` (4, 4);
    ``frames`` (8, 4, 4) and ``nxt`` (4, 4) are scratch. Element by element, with no array made,
    copied whole or viewed: the bisection of a motion calls it for every point it looks at."""
    for r in range(4):
        for col in range(4):
            frames[0, r, col] = base[r, col]
            nxt[r, col] = base[r, col]
    for k in range(6):
        c, s = math.cos(q[k]), math.sin(q[k])
        for r in range(4):  # frame k + 1 = nxt @ Rz(q_k)
            x, y = nxt[r, 0], nxt[r, 1]
            frames[k + 1, r, 0] = x * c + y * s
            frames[k + 1, r, 1] = y * c - x * s
            frames[k + 1, r, 2] = nxt[r, 2]
            frames[k + 1, r, 3] = nxt[r, 3]
        for r in range(4):  # nxt = frame k + 1 @ dh[k], by hand (numba's @ needs scipy's BLAS)
            for col in range(4):
                nxt[r, col] = (frames[k + 1, r, 0] * dh[k, 0, col]
                               + frames[k + 1, r, 1] * dh[k, 1, col]
                               + frames[k + 1, r, 2] * dh[k, 2, col]
                               + frames[k + 1, r, 3] * dh[k, 3, col])
    for r in range(4):
        for col in range(4):
            frames[7, r, col] = nxt[r, col]
    for ci in range(cap_links.shape[0]):
        f = cap_links[ci]
        for r in range(3):
            out[ci, 0, r] = (frames[f, r, 0] * cap_a[ci, 0] + frames[f, r, 1] * cap_a[ci, 1]
                             + frames[f, r, 2] * cap_a[ci, 2] + frames[f, r, 3])
            out[ci, 1, r] = (frames[f, r, 0] * cap_b[ci, 0] + frames[f, r, 1] * cap_b[ci, 1]
                             + frames[f, r, 2] * cap_b[ci, 2] + frames[f, r, 3])


# --------------------------------------------------------------------------------------------
# Kernels


@numba.njit(cache=True, inline="always")
def _clamp01(x):
    return 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)


@numba.njit(cache=True)
def segment_distance(p1, q1, p2, q2):
    """Distance between segments p1-q1 and p2-q2 (Ericson, Real-Time Collision Detection 5.1.9)."""
    return _segment_distance(p1[0], p1[1], p1[2], q1[0], q1[1], q1[2],
                             p2[0], p2[1], p2[2], q2[0], q2[1], q2[2])


@numba.njit(cache=True, inline="always")
def _axis_distance(sa, i, sb, j):
    """:func:`segment_distance` of capsule i's axis in state ``sa`` (C, 2, 3) and capsule j's in
    ``sb``, read in place: a view of each end point would cost a reference count apiece."""
    return _segment_distance(sa[i, 0, 0], sa[i, 0, 1], sa[i, 0, 2], sa[i, 1, 0], sa[i, 1, 1],
                             sa[i, 1, 2], sb[j, 0, 0], sb[j, 0, 1], sb[j, 0, 2], sb[j, 1, 0],
                             sb[j, 1, 1], sb[j, 1, 2])


@numba.njit(cache=True, inline="always")
def _segment_distance(p1x, p1y, p1z, q1x, q1y, q1z, p2x, p2y, p2z, q2x, q2y, q2z):
    d1x, d1y, d1z = q1x - p1x, q1y - p1y, q1z - p1z
    d2x, d2y, d2z = q2x - p2x, q2y - p2y, q2z - p2z
    rx, ry, rz = p1x - p2x, p1y - p2y, p1z - p2z
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    eps = 1e-12
    if a <= eps and e <= eps:
        s = 0.0
        t = 0.0
    elif a <= eps:
        s = 0.0
        t = _clamp01(f / e)
    else:
        c = d1x * rx + d1y * ry + d1z * rz
        if e <= eps:
            t = 0.0
            s = _clamp01(-c / a)
        else:
            b = d1x * d2x + d1y * d2y + d1z * d2z
            denom = a * e - b * b
            s = _clamp01((b * f - c * e) / denom) if denom > eps else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t = 0.0
                s = _clamp01(-c / a)
            elif t > 1.0:
                t = 1.0
                s = _clamp01((b - c) / a)
    dx = rx + d1x * s - d2x * t
    dy = ry + d1y * s - d2y * t
    dz = rz + d1z * s - d2z * t
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@numba.njit(cache=True)
def _sphere(seg, radii):
    """Bounding sphere (cx, cy, cz, r) of one arm state's capsules ``seg`` (C, 2, 3)."""
    n = seg.shape[0]
    lo = np.empty(3)
    hi = np.empty(3)
    for k in range(3):
        lo[k] = seg[0, 0, k]
        hi[k] = seg[0, 0, k]
    for c in range(n):
        for e in range(2):
            for k in range(3):
                v = seg[c, e, k]
                lo[k] = min(lo[k], v)
                hi[k] = max(hi[k], v)
    cx, cy, cz = (lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, (lo[2] + hi[2]) / 2
    r2 = 0.0
    rmax = 0.0
    for c in range(n):
        rmax = max(rmax, radii[c])
        for e in range(2):
            dx, dy, dz = seg[c, e, 0] - cx, seg[c, e, 1] - cy, seg[c, e, 2] - cz
            r2 = max(r2, dx * dx + dy * dy + dz * dz)
    return cx, cy, cz, math.sqrt(r2) + rmax


@numba.njit(cache=True)
def _spheres(segs, radii):
    """Bounding spheres of states ``segs`` ``(M, C, 2, 3)``: ``(M, C + 1, 4)``, row 0 the whole
    arm's, rows 1.. each capsule's."""
    out = np.empty((segs.shape[0], segs.shape[1] + 1, 4))
    for m in range(segs.shape[0]):
        cx, cy, cz, r = _sphere(segs[m], radii)
        out[m, 0, 0], out[m, 0, 1], out[m, 0, 2], out[m, 0, 3] = cx, cy, cz, r
        _capsule_spheres(segs[m], radii, out[m, 1:])
    return out


@numba.njit(cache=True)
def _capsule_spheres(seg, radii, out):
    """Per-capsule bounding spheres of one state ``seg`` (C, 2, 3) into ``out`` (C, 4)."""
    for c in range(seg.shape[0]):
        hx = 0.5 * (seg[c, 1, 0] - seg[c, 0, 0])
        hy = 0.5 * (seg[c, 1, 1] - seg[c, 0, 1])
        hz = 0.5 * (seg[c, 1, 2] - seg[c, 0, 2])
        out[c, 0] = seg[c, 0, 0] + hx
        out[c, 1] = seg[c, 0, 1] + hy
        out[c, 2] = seg[c, 0, 2] + hz
        out[c, 3] = math.sqrt(hx * hx + hy * hy + hz * hz) + radii[c]


@numba.njit(cache=True)
def _arm_arm_distance(sa, ca, ra, sb, cb, rb, stop_below, cull_above):
    """Min surface distance between two arm states (capsules ``s*`` (C, 2, 3) of radii ``r*``
    (C,), their spheres ``c*`` (C + 1, 4) with row 0 the whole arm's). Returns as soon as it
    falls below ``stop_below``; capsules whose spheres are ``cull_above`` apart or more are
    skipped, so a result at or above ``cull_above`` means only "no closer pair than that"."""
    best = np.inf
    n = sa.shape[0]
    for i in range(n):
        # Capsule i of a against the whole of b first: most rows end here.
        dx, dy, dz = ca[i + 1, 0] - cb[0, 0], ca[i + 1, 1] - cb[0, 1], ca[i + 1, 2] - cb[0, 2]
        lower = math.sqrt(dx * dx + dy * dy + dz * dz) - ca[i + 1, 3] - cb[0, 3]
        if lower >= best or lower >= cull_above:
            continue
        for j in range(n):
            dx, dy, dz = (ca[i + 1, 0] - cb[j + 1, 0], ca[i + 1, 1] - cb[j + 1, 1],
                          ca[i + 1, 2] - cb[j + 1, 2])
            lower = math.sqrt(dx * dx + dy * dy + dz * dz) - ca[i + 1, 3] - cb[j + 1, 3]
            if lower >= best or lower >= cull_above:
                continue
            d = _axis_distance(sa, i, sb, j) - ra[i] - rb[j]
            if d < best:
                best = d
                if best < stop_below:
                    return best
    return best


@numba.njit(cache=True)
def _arm_arm_exact(sa, sb, radii):
    ca = _spheres(sa.reshape((1,) + sa.shape), radii)[0]
    cb = _spheres(sb.reshape((1,) + sb.shape), radii)[0]
    return _arm_arm_distance(sa, ca, radii, sb, cb, radii, -np.inf, np.inf)


@numba.njit(cache=True)
def _self_distance(seg, radii, pairs, stop_below, grow=None):
    """Min distance over the self pairs of one state ``seg`` (C, 2, 3), each pair k's less
    ``grow[k]`` when given (a motion's relative bound); returns as soon as it is below
    ``stop_below``."""
    best = np.inf
    for k in range(pairs.shape[0]):
        a, b = pairs[k, 0], pairs[k, 1]
        d = _axis_distance(seg, a, seg, b) - radii[a] - radii[b]
        if grow is not None:
            d -= grow[k]
        if d < best:
            best = d
            if best < stop_below:
                return best
    return best


@numba.njit(cache=True)
def _ground_distance(seg, radii, caps):
    best = np.inf
    for k in range(caps.shape[0]):
        c = caps[k]
        d = min(seg[c, 0, 2], seg[c, 1, 2]) - radii[c]
        best = min(best, d)
    return best


@numba.njit(cache=True)
def _solo_first_hit(segs, radii, pairs, caps, margin):
    """First self or ground contact per plan: ``segs`` (B, T, C, 2, 3) -> (B, 2) of
    (step or -1, kind code 1 self / 2 ground)."""
    out = np.full((segs.shape[0], 2), -1, np.int64)
    for b in range(segs.shape[0]):
        for t in range(segs.shape[1]):
            if _ground_distance(segs[b, t], radii, caps) < margin:
                out[b, 0], out[b, 1] = t, 2
                break
            if _self_distance(segs[b, t], radii, pairs, margin) < margin:
                out[b, 0], out[b, 1] = t, 1
                break
    return out


@numba.njit(cache=True)
def _swept(sph):
    """One sphere per plan ``(B, 4)`` holding its arm spheres over the horizon ``sph[:, :, 0]``."""
    out = np.empty((sph.shape[0], 4))
    for b in range(sph.shape[0]):
        horizon = sph.shape[1]
        cx = cy = cz = 0.0
        for t in range(horizon):
            cx += sph[b, t, 0, 0] / horizon
            cy += sph[b, t, 0, 1] / horizon
            cz += sph[b, t, 0, 2] / horizon
        r = 0.0
        for t in range(horizon):
            dx, dy, dz = sph[b, t, 0, 0] - cx, sph[b, t, 0, 1] - cy, sph[b, t, 0, 2] - cz
            r = max(r, math.sqrt(dx * dx + dy * dy + dz * dz) + sph[b, t, 0, 3])
        out[b, 0], out[b, 1], out[b, 2], out[b, 3] = cx, cy, cz, r
    return out


@numba.njit(cache=True)
def _first_collision(segs, radii, pairs, caps, margin):
    """Earliest contact over states ``segs`` (N, T, C, 2, 3): (step, i, j, kind code) or step -1.

    kind code: 0 arm, 1 self, 2 ground. Within a step: each arm's self and ground first, in arm
    order, then arm pairs (i, j) in lexicographic order.
    """
    n, horizon = segs.shape[0], segs.shape[1]
    for t in range(horizon):
        for i in range(n):
            if _ground_distance(segs[i, t], radii, caps) < margin:
                return t, i, -1, 2
            if _self_distance(segs[i, t], radii, pairs, margin) < margin:
                return t, i, i, 1
        sph = _spheres(segs[:, t], radii)
        for i in range(n):
            for j in range(i + 1, n):
                a, b = sph[i], sph[j]
                dx, dy, dz = a[0, 0] - b[0, 0], a[0, 1] - b[0, 1], a[0, 2] - b[0, 2]
                if math.sqrt(dx * dx + dy * dy + dz * dz) - a[0, 3] - b[0, 3] >= margin:
                    continue
                if _arm_arm_distance(segs[i, t], a, radii, segs[j, t], b, radii,
                                     margin, margin) < margin:
                    return t, i, j, 0
    return -1, -1, -1, 0


@numba.njit(cache=True)
def _state_distances(segs, radii, pairs, caps):
    """Exact minimum surface distances of one multi-arm state ``segs`` (N, C, 2, 3).

    Returns (self (N,), ground (N,), arm (N, N) with inf on the diagonal).
    """
    n = segs.shape[0]
    s = np.empty(n)
    g = np.empty(n)
    a = np.full((n, n), np.inf)
    for i in range(n):
        s[i] = _self_distance(segs[i], radii, pairs, -np.inf)
        g[i] = _ground_distance(segs[i], radii, caps)
        for j in range(i + 1, n):
            a[i, j] = _arm_arm_exact(segs[i], segs[j], radii)
            a[j, i] = a[i, j]
    return s, g, a


# --------------------------------------------------------------------------------------------
# Motions: continuous checking between states
#
# A motion is the straight line in joint space from q0 to q1 (what the world executes in one
# step). Every point of capsule c then travels at most mu_c = sum_k |q1_k - q0_k| * REACH[c, k]
# (REACH: a bound on the distance from joint k's axis to any point of the capsule, in every
# pose); for a self pair, seen from the lower link, only the joints after it count. So over
# the first half of the motion each capsule stays within mu_c / 2 of where it is
# at q0, over the second half within mu_c / 2 of where it is at q1: if both end states are
# clear with every radius grown by mu_c / 2, the whole motion is. When that test fails but the
# end states themselves are clear, the motion is bisected (forward kinematics of the midpoint)
# until each piece passes, a state in between collides, or a piece moves less than
# MOTION_TOL (then it counts as a collision: conservative by at most that much).

MOTION_TOL = 1e-4
"""Metres: a motion piece whose capsules move less than this and still cannot be cleared counts
as a collision, so a motion reported as colliding comes closer than ``margin + MOTION_TOL``."""
_MOTION_VISITS = 512
"""Bisection pieces per motion before it counts as a collision (never reached in practice)."""


@numba.njit(cache=True)
def _motion_mu(q0, q1, reach, out):
    """Path-length bound ``out`` (C,) of every capsule over the motion q0 -> q1 (6,)."""
    for c in range(reach.shape[0]):
        acc = 0.0
        for k in range(6):
            acc += abs(q1[k] - q0[k]) * reach[c, k]
        out[c] = acc


@numba.njit(cache=True)
def _kind_distance(kind, sa, ra, sb, rb, radii, grow, pairs, caps, stop_below):
    """Distance of one state for a contact kind: 0 arm a (radii ``ra``) vs arm b (``rb``), 1 a's
    self (``radii``, each pair p's distance less ``grow[p]``), 2 a (``ra``) vs the floor."""
    if kind == 0:
        ca = _spheres(sa.reshape((1,) + sa.shape), ra)[0]
        cb = _spheres(sb.reshape((1,) + sb.shape), rb)[0]
        return _arm_arm_distance(sa, ca, ra, sb, cb, rb, stop_below, stop_below)
    if kind == 1:
        return _self_distance(sa, radii, pairs, stop_below, grow)
    return _ground_distance(sa, ra, caps)


@numba.njit(cache=True)
def _self_motion_mu(q0, q1, links, reach, pairs, out):
    """Relative path-length bound ``out`` (P,) of each self pair over the motion q0 -> q1: seen
    from the lower capsule's link, only the joints after that link move the other capsule."""
    for k in range(pairs.shape[0]):
        a, b = pairs[k, 0], pairs[k, 1]
        acc = 0.0
        for j in range(links[a], 6):  # joint j turns link j + 1 and on
            acc += abs(q1[j] - q0[j]) * reach[b, j]
        out[k] = acc


@numba.njit(cache=True)
def _motion_hits(kind, qa0, qa1, ba, qb0, qb1, bb, sa0, sa1, sb0, sb1, margin, model):
    """Whether the motion of arm a (qa0 -> qa1, base ``ba`` (4, 4), end capsules ``sa0``,
    ``sa1``) collides, for contact ``kind`` (with arm b's motion when kind is 0)."""
    dh, links, cap_a, cap_b, radii, reach, pairs, caps = model
    n_caps = radii.shape[0]
    mu_a = np.zeros(n_caps)
    mu_b = np.zeros(n_caps)
    mu_p = np.zeros(pairs.shape[0])
    if kind == 1:
        _self_motion_mu(qa0, qa1, links, reach, pairs, mu_p)
    else:
        _motion_mu(qa0, qa1, reach, mu_a)
        if kind == 0:
            _motion_mu(qb0, qb1, reach, mu_b)
    none = np.zeros(pairs.shape[0])
    ra = radii + 0.5 * mu_a
    rb = radii + 0.5 * mu_b
    gp = 0.5 * mu_p
    if (_kind_distance(kind, sa0, ra, sb0, rb, radii, gp, pairs, caps, margin) >= margin
            and _kind_distance(kind, sa1, ra, sb1, rb, radii, gp, pairs, caps, margin) >= margin):
        return False
    if (_kind_distance(kind, sa0, radii, sb0, radii, radii, none, pairs, caps, margin) < margin
            or _kind_distance(kind, sa1, radii, sb1, radii, radii, none, pairs, caps, margin) < margin):
        return True
    mu_max = max(mu_a.max(), mu_b.max(), mu_p.max())
    lo = np.empty(64)
    hi = np.empty(64)
    lo[0], hi[0], lo[1], hi[1] = 0.5, 1.0, 0.0, 0.5
    top = 2
    frames = np.empty((8, 4, 4))
    nxt = np.empty((4, 4))
    sa = np.empty_like(sa0)
    sb = np.empty_like(sb0)
    qa = np.empty(6)
    qb = np.empty(6)
    visits = 0
    while top > 0:
        top -= 1
        s0, s1 = lo[top], hi[top]
        w = s1 - s0
        visits += 1
        if visits > _MOTION_VISITS:
            return True
        ra = radii + 0.5 * w * mu_a
        rb = radii + 0.5 * w * mu_b
        gp = 0.5 * w * mu_p
        clear = True
        for e in range(2):
            s = s0 if e == 0 else s1
            for k in range(6):
                qa[k] = qa0[k] + s * (qa1[k] - qa0[k])
                qb[k] = qb0[k] + s * (qb1[k] - qb0[k])
            _fk_segments(qa, ba, dh, links, cap_a, cap_b, frames, nxt, sa)
            if kind == 0:
                _fk_segments(qb, bb, dh, links, cap_a, cap_b, frames, nxt, sb)
            if _kind_distance(kind, sa, ra, sb, rb, radii, gp, pairs, caps, margin) < margin:
                if _kind_distance(kind, sa, radii, sb, radii, radii, none, pairs, caps,
                                  margin) < margin:
                    return True  # a state on the way collides
                clear = False
                break
        if clear:
            continue
        if w * mu_max < MOTION_TOL or top + 2 > lo.shape[0]:
            return True
        mid = 0.5 * (s0 + s1)
        lo[top], hi[top] = mid, s1  # the later half waits; the earlier one is looked at first
        lo[top + 1], hi[top + 1] = s0, mid
        top += 2
    return False


@numba.njit(cache=True)
def _state_pair_distance(sa, ca, sb, cb, radii, cull):
    """Distance of two arm states (capsules ``s*``, spheres ``c*``), exact below ``cull``; at or
    above it only a lower bound (whole-arm spheres first, then capsule spheres)."""
    dx, dy, dz = ca[0, 0] - cb[0, 0], ca[0, 1] - cb[0, 1], ca[0, 2] - cb[0, 2]
    lower = math.sqrt(dx * dx + dy * dy + dz * dz) - ca[0, 3] - cb[0, 3]
    if lower >= cull:
        return lower
    return _arm_arm_distance(sa, ca, radii, sb, cb, radii, -np.inf, cull)


@numba.njit(cache=True)
def _pair_motion_clear(seg_a, sph_a, mu_a, seg_b, sph_b, mu_b, t, radii, margin):
    """The fast path of a pair's motion t (states t -> t + 1 of ``seg_*`` (T+1, C, 2, 3) with
    spheres ``sph_*`` (T+1, C+1, 4)): True when both end states are ``margin`` apart with every
    capsule grown by half the larger motion bound ``mu_*`` of its arm (coarser than
    :func:`_motion_hits`' per-capsule growth, but on precomputed spheres). False means: look
    closer."""
    need = margin + 0.5 * (mu_a + mu_b)
    for e in range(t, t + 2):
        a, b = sph_a[e, 0], sph_b[e, 0]
        dx, dy, dz = a[0] - b[0], a[1] - b[1], a[2] - b[2]
        if math.sqrt(dx * dx + dy * dy + dz * dz) - a[3] - b[3] >= need:
            continue
        if _arm_arm_distance(seg_a[e], sph_a[e], radii, seg_b[e], sph_b[e], radii,
                             need, need) < need:
            return False
    return True


@numba.njit(cache=True)
def _first_motion_collision(q, base, segs, sph, mu_max, margin, model):
    """Earliest colliding motion of N arms: ``q`` (N, T+1, 6) states, ``base`` (N, 4, 4),
    ``segs`` (N, T+1, C, 2, 3), ``sph`` (N, T+1, C+1, 4), ``mu_max`` (N, T) the largest capsule
    bound of each motion. Returns (t, i, j, kind code) for motion t (state t -> t + 1), or t -1.
    Within a motion: each arm's floor then self contact, in arm order, then arm pairs."""
    n, horizon = q.shape[0], q.shape[1] - 1
    for t in range(horizon):
        for i in range(n):
            for kind in (2, 1):
                if _motion_hits(kind, q[i, t], q[i, t + 1], base[i], q[i, t], q[i, t + 1],
                                base[i], segs[i, t], segs[i, t + 1], segs[i, t], segs[i, t + 1],
                                margin, model):
                    return t, i, (-1 if kind == 2 else i), kind
        for i in range(n):
            for j in range(i + 1, n):
                if _pair_motion_clear(segs[i], sph[i], mu_max[i, t], segs[j], sph[j], mu_max[j, t],
                                      t, model[4], margin):
                    continue
                if _motion_hits(0, q[i, t], q[i, t + 1], base[i], q[j, t], q[j, t + 1], base[j],
                                segs[i, t], segs[i, t + 1], segs[j, t], segs[j, t + 1],
                                margin, model):
                    return t, i, j, 0
    return -1, -1, -1, 0


_BOUND_SLACK = 1e-9
"""Metres taken off a lower bound of a distance so that its rounding cannot lift it above the
exact value's."""


@numba.njit(cache=True)
def _solo_state(seg, radii, pairs, caps, half, low, gap, exact, mid):
    """What the floor and self tests of one state ``seg`` (C, 2, 3) need whatever the motion:
    the lowest axis height ``low`` (G,) of each floor capsule, and for each self pair a lower
    bound ``gap`` (P,) of its surface distance, from the capsules' midpoints ``mid`` (C, 3, a
    buffer) and half lengths ``half`` (C,); ``exact`` (P,) is False until :func:`_solo_gap` puts
    the exact distance there (the sums of :func:`_self_distance`)."""
    for k in range(caps.shape[0]):
        c = caps[k]
        low[k] = min(seg[c, 0, 2], seg[c, 1, 2])
    for c in range(seg.shape[0]):
        for k in range(3):
            mid[c, k] = 0.5 * (seg[c, 0, k] + seg[c, 1, k])
    for k in range(pairs.shape[0]):
        a, b = pairs[k, 0], pairs[k, 1]
        dx, dy, dz = mid[a, 0] - mid[b, 0], mid[a, 1] - mid[b, 1], mid[a, 2] - mid[b, 2]
        gap[k] = (math.sqrt(dx * dx + dy * dy + dz * dz) - half[a] - half[b] - radii[a] - radii[b]
                  - _BOUND_SLACK)
        exact[k] = False


@numba.njit(cache=True)
def _solo_gap(seg, radii, pairs, k, gap, exact):
    """Self pair k's surface distance in state ``seg``: exact, computed once."""
    if not exact[k]:
        a, b = pairs[k, 0], pairs[k, 1]
        gap[k] = _axis_distance(seg, a, seg, b) - radii[a] - radii[b]
        exact[k] = True
    return gap[k]


@numba.njit(cache=True)
def _solo_motion_hits(q, base, segs, margin, model, out):
    """First floor or self contact of each plan's motions: ``q`` (B, T+1, 6), ``segs``
    (B, T+1, C, 2, 3) -> ``out`` (B, 2) of (motion or -1, kind code 1 self / 2 ground).

    The answers of :func:`_motion_hits` per motion, floor then self (the rule of
    :func:`_first_motion_collision` for one arm), with its first test (both end states clear
    with the motion's growth) done here on each state's floor heights and self-pair distances,
    computed once per state rather than once per motion that ends there, and without its
    buffers; a self pair's exact distance is computed only where a lower bound of it (from the
    capsules' midpoints) does not already clear the test. Only a motion that fails the test goes
    to :func:`_motion_hits`, which repeats it with the same sums and goes on to bisect."""
    dh, links, cap_a, cap_b, radii, reach, pairs, caps = model
    n_caps, n_ground, n_pairs = radii.shape[0], caps.shape[0], pairs.shape[0]
    half = np.empty(n_caps)  # a capsule's axis is rigid in its link: its half length is fixed
    for c in range(n_caps):
        dx, dy, dz = cap_b[c, 0] - cap_a[c, 0], cap_b[c, 1] - cap_a[c, 1], cap_b[c, 2] - cap_a[c, 2]
        half[c] = 0.5 * math.sqrt(dx * dx + dy * dy + dz * dz)
    low = np.empty((2, n_ground))
    gap = np.empty((2, n_pairs))
    exact = np.zeros((2, n_pairs), np.bool_)
    mid = np.empty((n_caps, 3))
    mu = np.empty(n_caps)
    mu_p = np.empty(n_pairs)
    for b in range(q.shape[0]):
        out[b, 0], out[b, 1] = -1, -1
        _solo_state(segs[b, 0], radii, pairs, caps, half, low[0], gap[0], exact[0], mid)
        for t in range(q.shape[1] - 1):
            now, nxt = t % 2, (t + 1) % 2
            _solo_state(segs[b, t + 1], radii, pairs, caps, half, low[nxt], gap[nxt], exact[nxt], mid)
            q0, q1 = q[b, t], q[b, t + 1]
            for kind in (2, 1):
                clear = True
                if kind == 2:
                    _motion_mu(q0, q1, reach, mu)
                    for k in range(n_ground):
                        r = radii[caps[k]] + 0.5 * mu[caps[k]]
                        if low[now, k] - r < margin or low[nxt, k] - r < margin:
                            clear = False
                            break
                else:
                    _self_motion_mu(q0, q1, links, reach, pairs, mu_p)
                    for k in range(n_pairs):
                        grow = 0.5 * mu_p[k]
                        if gap[now, k] - grow < margin and (
                                _solo_gap(segs[b, t], radii, pairs, k, gap[now], exact[now]) - grow < margin):
                            clear = False
                            break
                        if gap[nxt, k] - grow < margin and (
                                _solo_gap(segs[b, t + 1], radii, pairs, k, gap[nxt], exact[nxt]) - grow < margin):
                            clear = False
                            break
                if clear:
                    continue
                if _motion_hits(kind, q0, q1, base, q0, q1, base, segs[b, t], segs[b, t + 1],
                                segs[b, t], segs[b, t + 1], margin, model):
                    out[b, 0], out[b, 1] = t, kind
                    break
            if out[b, 0] >= 0:
                break


@numba.njit(cache=True)
def _swept_motion(sph, mu_max):
    """One sphere per plan ``(B, 4)`` holding its whole-arm spheres ``sph[:, :, 0]`` over all
    states, grown by half the plan's largest motion bound ``mu_max`` (B, T)."""
    out = _swept(sph)
    for b in range(sph.shape[0]):
        grow = 0.0
        for t in range(mu_max.shape[1]):
            grow = max(grow, mu_max[b, t])
        out[b, 3] += 0.5 * grow
    return out


# --------------------------------------------------------------------------------------------
# The arm-arm motion test of the candidate tables
#
# It takes the decisions of _motion_hits (kind 0) in the same order -- the same pieces, the same
# end points, the same sums, the same visit and stack limits -- so its answers are that
# function's; only the cost of an end point falls. Near a contact most of a table's time goes to
# bisecting motions that pass within a few centimetres (at the world's step the motion bounds
# grow a wrist capsule by 2-4 cm), and there the same work was done over and over: two pieces
# share each midpoint, every test recomputed the forward kinematics of both arms and summed the
# capsule pairs again, and arm a's motion is bisected anew against each plan of arm b. Here
# a point's forward kinematics are computed once per table, and the short list of capsule pairs
# that could touch there (sphere bounds, at the widest growth the point is tested with) once per
# motion test, with their axis distances; a narrower test, and the test of the state itself, only
# go down that list. A point that cleared a width clears every narrower one and one that failed
# fails every wider one (the grown distances fall as the width grows), so no test is summed
# twice. The helpers index their arrays in place: numba counts a reference for every view, and
# those counts were half of the time.

_POINTS = _MOTION_VISITS + 4
"""Points one arm-arm motion test may look at: the two end states as given, the bisection's end
at 1 and first midpoint, and one midpoint per piece split."""
_POINT_PAIRS = 1 << 15
"""Capsule pairs listed over all points of one motion test; a point whose list no longer fits
is tested the long way (the sums of :func:`_kind_distance`), with the same answers."""
_FK_SLOTS = 16
"""Bisection points per plan and motion whose forward kinematics a table keeps (arm a's motion t
of plan b is bisected against every plan of arm b, mostly at the same points)."""
_P_S, _P_LIST, _P_CLEARED, _P_FAILED, _P_START, _P_END, _P_READY, _P_WIDEST, _P_STATE = range(9)
"""Columns of a point's row in ``pt``: where on the motion; the width its pair list holds (-inf:
none; nan: tested the long way); the widest width it cleared; the narrowest it failed; its
list's slice of the pair buffer; whether its forward kinematics are done; the widest piece it can
end (its list is made for that one, whichever piece asks first); whether the state itself
collides (-1: not known yet). The row after the last point holds the buffer's fill level."""
_V_MU_A, _V_MU_B, _V_HALF, _V_RADII, _V_REACH_A, _V_REACH_B, _V_NEAR = range(7)
"""Rows of ``vec``, one column per capsule: the motion bounds of arms a and b, the half length
and radius, scratch for the sphere bounds of a and b, and a list of capsules of b."""


@numba.njit(cache=True)
def _motion_work(model, n_points):
    """Scratch of :func:`_arm_motion_hits` for ``n_points`` points, allocated once per table
    (few arrays: numba counts a reference for every array a function is handed): per arm and
    point the capsules ``seg`` (2, P, C, 2, 3) and ``geo`` (2, P, C + 2, 3), their midpoints
    then the low and high corners of the box of their end points; the points' rows ``pt``
    (P + 1, 9); the pair buffer ``cand`` (3, K): capsule of a, capsule of b, axis distance;
    ``vec`` (7, C); forward kinematics' scratch (joints, frames, one more frame); the stack of
    pieces (lo, hi, lo's point, hi's point)."""
    cap_a, cap_b, radii = model[2], model[3], model[4]
    n = cap_a.shape[0]
    vec = np.zeros((7, n))
    for c in range(n):  # a capsule's axis is rigid in its link: its half length is fixed
        dx, dy, dz = cap_b[c, 0] - cap_a[c, 0], cap_b[c, 1] - cap_a[c, 1], cap_b[c, 2] - cap_a[c, 2]
        vec[_V_HALF, c] = 0.5 * math.sqrt(dx * dx + dy * dy + dz * dz)
        vec[_V_RADII, c] = radii[c]
    return (np.empty((2, n_points, n, 2, 3)), np.empty((2, n_points, n + 2, 3)),
            np.zeros((n_points + 1, 9)), np.empty((3, _POINT_PAIRS if n_points else 0)), vec,
            np.empty(6), np.empty((8, 4, 4)), np.empty((4, 4)), np.empty((4, 64)))


@numba.njit(cache=True)
def _fk_cache(n_a, n_b, horizon, n_caps):
    """Forward kinematics kept over one table of arms a and b: the points ``s`` (nan: a free
    slot) ``(2, B, T, K)`` of each arm's plans' motions and their capsules
    ``(2, B, T, K, C, 2, 3)`` (B the larger plan count)."""
    n = max(n_a, n_b)
    return (np.full((2, n, horizon, _FK_SLOTS), np.nan),
            np.empty((2, n, horizon, _FK_SLOTS, n_caps, 2, 3)))


@numba.njit(cache=True, inline="always")
def _point_new(p, s, widest, pt):
    pt[p, _P_S], pt[p, _P_LIST], pt[p, _P_CLEARED], pt[p, _P_FAILED] = s, -np.inf, -1.0, np.inf
    pt[p, _P_READY], pt[p, _P_WIDEST], pt[p, _P_STATE] = 0.0, widest, -1.0


@numba.njit(cache=True, inline="always")
def _point_geometry(a, p, seg, geo):
    """Arm ``a``'s capsule midpoints and end-point box at point ``p``, from its capsules."""
    n = seg.shape[2]
    for k in range(3):
        lo = hi = seg[a, p, 0, 0, k]
        for c in range(n):
            u, v = seg[a, p, c, 0, k], seg[a, p, c, 1, k]
            geo[a, p, c, k] = 0.5 * (u + v)
            if u > v:
                u, v = v, u
            if u < lo:
                lo = u
            if v > hi:
                hi = v
        geo[a, p, n, k], geo[a, p, n + 1, k] = lo, hi


@numba.njit(cache=True, inline="always")
def _box_gap(x, y, z, geo, a, p, n):
    """Distance from the point (x, y, z) to arm ``a``'s end-point box at point ``p`` (0 inside)."""
    dx = max(geo[a, p, n, 0] - x, 0.0, x - geo[a, p, n + 1, 0])
    dy = max(geo[a, p, n, 1] - y, 0.0, y - geo[a, p, n + 1, 1])
    dz = max(geo[a, p, n, 2] - z, 0.0, z - geo[a, p, n + 1, 2])
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@numba.njit(cache=True)
def _point_list(p, w, margin, seg, geo, pt, cand, vec):
    """List point ``p``'s capsule pairs that could be closer than ``margin`` at width ``w``
    (radii grown by half ``w`` times each capsule's motion bound, and so at every narrower width
    too), with their axis distances. False when the buffer is full."""
    n = seg.shape[2]
    ra_max = rb_max = 0.0
    for c in range(n):  # how far each capsule's surface reaches from its axis' midpoint
        ra = vec[_V_RADII, c] + (0.5 * w) * vec[_V_MU_A, c]
        rb = vec[_V_RADII, c] + (0.5 * w) * vec[_V_MU_B, c]
        vec[_V_REACH_A, c] = vec[_V_HALF, c] + ra
        vec[_V_REACH_B, c] = vec[_V_HALF, c] + rb
        ra_max, rb_max = max(ra_max, ra), max(rb_max, rb)
    n_near = 0
    for j in range(n):  # b's capsules that could reach a's box
        if (_box_gap(geo[1, p, j, 0], geo[1, p, j, 1], geo[1, p, j, 2], geo, 0, p, n)
                - vec[_V_REACH_B, j] - ra_max - _BOUND_SLACK < margin):
            vec[_V_NEAR, n_near] = j
            n_near += 1
    start = end = int(pt[pt.shape[0] - 1, 0])
    for i in range(n if n_near else 0):
        if (_box_gap(geo[0, p, i, 0], geo[0, p, i, 1], geo[0, p, i, 2], geo, 1, p, n)
                - vec[_V_REACH_A, i] - rb_max - _BOUND_SLACK >= margin):
            continue
        for m in range(n_near):
            j = int(vec[_V_NEAR, m])
            far = margin + vec[_V_REACH_A, i] + vec[_V_REACH_B, j] + _BOUND_SLACK
            dx = geo[0, p, i, 0] - geo[1, p, j, 0]
            dy = geo[0, p, i, 1] - geo[1, p, j, 1]
            dz = geo[0, p, i, 2] - geo[1, p, j, 2]
            if far > 0.0 and dx * dx + dy * dy + dz * dz >= far * far * (1.0 + 1e-12):
                continue  # the midpoints' spheres are apart (squared, with room for rounding)
            if end == cand.shape[1]:
                return False
            cand[0, end], cand[1, end] = i, j
            cand[2, end] = _segment_distance(
                seg[0, p, i, 0, 0], seg[0, p, i, 0, 1], seg[0, p, i, 0, 2], seg[0, p, i, 1, 0],
                seg[0, p, i, 1, 1], seg[0, p, i, 1, 2], seg[1, p, j, 0, 0], seg[1, p, j, 0, 1],
                seg[1, p, j, 0, 2], seg[1, p, j, 1, 0], seg[1, p, j, 1, 1], seg[1, p, j, 1, 2])
            end += 1
    pt[p, _P_LIST], pt[p, _P_START], pt[p, _P_END] = w, start, end
    pt[pt.shape[0] - 1, 0] = end
    return True


@numba.njit(cache=True)
def _point_clears(p, w, margin, seg, geo, pt, cand, vec):
    """Whether point ``p`` clears width ``w``: every capsule pair ``margin`` apart with the radii
    of :func:`_motion_hits` at that width (``radii + 0.5 * w * mu``; ``w`` 0: the state itself),
    by its sums (``segment_distance(...) - ra[i] - rb[j]``)."""
    if w <= pt[p, _P_CLEARED]:
        return True
    if w >= pt[p, _P_FAILED]:
        return False
    if pt[p, _P_LIST] < w and not _point_list(p, max(w, pt[p, _P_WIDEST]), margin, seg, geo,
                                              pt, cand, vec):
        pt[p, _P_LIST] = np.nan
    clear = True
    if np.isnan(pt[p, _P_LIST]):  # the long way: _kind_distance's sums, grown radii in vec
        ra, rb, radii = vec[_V_REACH_A], vec[_V_REACH_B], vec[_V_RADII]
        for c in range(radii.shape[0]):
            ra[c] = radii[c] + (0.5 * w) * vec[_V_MU_A, c]
            rb[c] = radii[c] + (0.5 * w) * vec[_V_MU_B, c]
        sa, sb = seg[0, p], seg[1, p]
        ca = _spheres(sa.reshape((1,) + sa.shape), ra)[0]
        cb = _spheres(sb.reshape((1,) + sb.shape), rb)[0]
        clear = _arm_arm_distance(sa, ca, ra, sb, cb, rb, margin, margin) >= margin
    else:
        for k in range(int(pt[p, _P_START]), int(pt[p, _P_END])):
            i, j = int(cand[0, k]), int(cand[1, k])
            if (cand[2, k] - (vec[_V_RADII, i] + (0.5 * w) * vec[_V_MU_A, i])
                    - (vec[_V_RADII, j] + (0.5 * w) * vec[_V_MU_B, j]) < margin):
                clear = False
                break
    if clear:
        pt[p, _P_CLEARED] = w
    else:
        pt[p, _P_FAILED] = w
    return clear


@numba.njit(cache=True)
def _point_test(p, w, margin, seg, geo, pt, cand, vec):
    """Point ``p`` at width ``w``: 0 it clears, 1 it does not but its state is clear, 2 its
    state collides (:func:`_motion_hits`' two tests of an end point, one call)."""
    if _point_clears(p, w, margin, seg, geo, pt, cand, vec):
        return 0
    if pt[p, _P_STATE] < 0.0:
        pt[p, _P_STATE] = 0.0 if _point_clears(p, 0.0, margin, seg, geo, pt, cand, vec) else 1.0
    return 1 if pt[p, _P_STATE] == 0.0 else 2


@numba.njit(cache=True)
def _arm_motion_hits(qa0, qa1, ba, qb0, qb1, bb, sa0, sa1, sb0, sb1, margin, model, work,
                     fk, plan_a, plan_b, t):
    """Whether arm a's motion (qa0 -> qa1, base ``ba`` (4, 4), end capsules ``sa0``, ``sa1``)
    collides with arm b's: the answer of ``_motion_hits(0, ...)`` with the same arguments, on
    the scratch ``work`` of :func:`_motion_work`; the motions are motion ``t`` of ``plan_a`` and
    ``plan_b`` in the forward kinematics ``fk`` kept over the table (:func:`_fk_cache`)."""
    seg, geo, pt, cand, vec, q, frames, nxt, stack = work
    keys, kept = fk
    n = seg.shape[2]
    _motion_mu(qa0, qa1, model[5], vec[_V_MU_A])
    _motion_mu(qb0, qb1, model[5], vec[_V_MU_B])
    pt[pt.shape[0] - 1, 0] = 0  # the pair buffer is empty
    for p, s_a, s_b in ((0, sa0, sb0), (1, sa1, sb1)):  # the end states, as given
        for c in range(n):
            for e in range(2):
                for x in range(3):
                    seg[0, p, c, e, x] = s_a[c, e, x]
                    seg[1, p, c, e, x] = s_b[c, e, x]
        _point_geometry(0, p, seg, geo)
        _point_geometry(1, p, seg, geo)
        _point_new(p, np.nan, 1.0, pt)
        pt[p, _P_READY] = 1.0
    if (_point_clears(0, 1.0, margin, seg, geo, pt, cand, vec)
            and _point_clears(1, 1.0, margin, seg, geo, pt, cand, vec)):
        return False
    if (not _point_clears(0, 0.0, margin, seg, geo, pt, cand, vec)
            or not _point_clears(1, 0.0, margin, seg, geo, pt, cand, vec)):
        return True
    mu_max = 0.0
    for c in range(vec.shape[1]):
        mu_max = max(mu_max, vec[_V_MU_A, c], vec[_V_MU_B, c])
    # The pieces of _motion_hits as (lo, hi, lo's point, hi's point). Its point at 0 is the start
    # state as given (q0 + 0 * (q1 - q0) is q0); the one at 1 is not (q0 + (q1 - q0) may round
    # off q1), so it is computed as there.
    _point_new(2, 1.0, 0.5, pt)
    _point_new(3, 0.5, 0.5, pt)
    stack[0, 0], stack[1, 0], stack[2, 0], stack[3, 0] = 0.5, 1.0, 3, 2
    stack[0, 1], stack[1, 1], stack[2, 1], stack[3, 1] = 0.0, 0.5, 0, 3
    top, n_points, visits = 2, 4, 0
    while top > 0:
        top -= 1
        s0, s1, p0, p1 = stack[0, top], stack[1, top], int(stack[2, top]), int(stack[3, top])
        w = s1 - s0
        visits += 1
        if visits > _MOTION_VISITS:
            return True
        clear = True
        for e in range(2):
            p = p0 if e == 0 else p1
            if pt[p, _P_READY] == 0.0:  # each arm's capsules there: kept, or computed and kept
                s = pt[p, _P_S]
                for a in range(2):
                    plan = plan_a if a == 0 else plan_b
                    slot = -1
                    for k in range(_FK_SLOTS):
                        if keys[a, plan, t, k] == s or np.isnan(keys[a, plan, t, k]):
                            slot = k
                            break
                    if slot >= 0 and keys[a, plan, t, slot] == s:
                        for c in range(n):
                            for f in range(2):
                                for x in range(3):
                                    seg[a, p, c, f, x] = kept[a, plan, t, slot, c, f, x]
                    else:
                        for k in range(6):  # the forward kinematics of _motion_hits
                            q[k] = (qa0[k] + s * (qa1[k] - qa0[k]) if a == 0
                                    else qb0[k] + s * (qb1[k] - qb0[k]))
                        _fk_segments(q, ba if a == 0 else bb, model[0], model[1], model[2],
                                     model[3], frames, nxt, seg[a, p])
                        if slot >= 0:
                            keys[a, plan, t, slot] = s
                            for c in range(n):
                                for f in range(2):
                                    for x in range(3):
                                        kept[a, plan, t, slot, c, f, x] = seg[a, p, c, f, x]
                    _point_geometry(a, p, seg, geo)
                pt[p, _P_READY] = 1.0
            test = _point_test(p, w, margin, seg, geo, pt, cand, vec)
            if test == 2:
                return True  # a state on the way collides
            if test == 1:
                clear = False
                break
        if clear:
            continue
        if w * mu_max < MOTION_TOL or top + 2 > stack.shape[1]:
            return True
        mid = 0.5 * (s0 + s1)
        _point_new(n_points, mid, 0.5 * w, pt)
        # the later half waits; the earlier one is looked at first
        stack[0, top], stack[1, top], stack[2, top], stack[3, top] = mid, s1, n_points, p1
        stack[0, top + 1], stack[1, top + 1] = s0, mid
        stack[2, top + 1], stack[3, top + 1] = p0, n_points
        n_points += 1
        top += 2
    return False


@numba.njit(cache=True)
def _pair_motion_hits(q_i, base_i, seg_i, sph_i, mu_i, q_j, base_j, seg_j, sph_j, mu_j,
                      margin, model, todo, out):
    """First colliding motion of plan pairs of arms i and j; fills ``out[bi, bj]`` where
    ``todo[bi, bj]``. q_*: (B, T+1, 6) states from the shared start; seg_*: (B, T+1, C, 2, 3);
    sph_*: (B, T+1, C+1, 4); mu_*: (B, T) each motion's largest capsule bound."""
    horizon = q_i.shape[1] - 1
    swept_i, swept_j = _swept_motion(sph_i, mu_i), _swept_motion(sph_j, mu_j)
    work = _motion_work(model, 0)  # (allocated in full when a motion needs a close look)
    fk = _fk_cache(0, 0, 0, 0)
    for bi in range(q_i.shape[0]):
        for bj in range(q_j.shape[0]):
            if not todo[bi, bj]:
                continue
            hit = -1
            dx = swept_i[bi, 0] - swept_j[bj, 0]
            dy = swept_i[bi, 1] - swept_j[bj, 1]
            dz = swept_i[bi, 2] - swept_j[bj, 2]
            if math.sqrt(dx * dx + dy * dy + dz * dz) - swept_i[bi, 3] - swept_j[bj, 3] >= margin:
                out[bi, bj] = hit  # the whole plans' swept volumes are apart
                continue
            # Each state's distance once (exact below ``cull``, else only "at least cull"); a
            # motion is cleared when both of its states are further apart than its growth.
            cull = margin
            for t in range(horizon):
                cull = max(cull, margin + 0.5 * (mu_i[bi, t] + mu_j[bj, t]))
            d_next = _state_pair_distance(seg_i[bi, 0], sph_i[bi, 0], seg_j[bj, 0], sph_j[bj, 0],
                                          model[4], cull)
            for t in range(horizon):
                d_prev = d_next
                d_next = _state_pair_distance(seg_i[bi, t + 1], sph_i[bi, t + 1], seg_j[bj, t + 1],
                                              sph_j[bj, t + 1], model[4], cull)
                if min(d_prev, d_next) >= margin + 0.5 * (mu_i[bi, t] + mu_j[bj, t]):
                    continue
                if fk[0].shape[1] == 0:
                    work = _motion_work(model, _POINTS)
                    fk = _fk_cache(q_i.shape[0], q_j.shape[0], horizon, seg_i.shape[2])
                if _arm_motion_hits(q_i[bi, t], q_i[bi, t + 1], base_i, q_j[bj, t],
                                    q_j[bj, t + 1], base_j, seg_i[bi, t], seg_i[bi, t + 1],
                                    seg_j[bj, t], seg_j[bj, t + 1], margin, model, work,
                                    fk, bi, bj, t):
                    hit = t
                    break
            out[bi, bj] = hit


@numba.njit(cache=True)
def _pair_state_hits(seg_i, sph_i, seg_j, sph_j, radii, margin, out):
    """First plan state in contact of every plan pair of two arms, states only (the motions
    between them are not looked at): ``out[bi, bj]`` = t when state t + 1 (after action t) is
    the first closer than ``margin``, else -1. seg_*: (B, T+1, C, 2, 3) from the shared start,
    whose state 0 is not checked; sph_*: (B, T+1, C+1, 4)."""
    horizon = seg_i.shape[1] - 1
    swept_i, swept_j = _swept(sph_i[:, 1:]), _swept(sph_j[:, 1:])
    for bi in range(seg_i.shape[0]):
        for bj in range(seg_j.shape[0]):
            out[bi, bj] = -1
            dx = swept_i[bi, 0] - swept_j[bj, 0]
            dy = swept_i[bi, 1] - swept_j[bj, 1]
            dz = swept_i[bi, 2] - swept_j[bj, 2]
            if math.sqrt(dx * dx + dy * dy + dz * dz) - swept_i[bi, 3] - swept_j[bj, 3] >= margin:
                continue  # the plans' states are apart over the whole horizon
            for t in range(horizon):
                if _state_pair_distance(seg_i[bi, t + 1], sph_i[bi, t + 1], seg_j[bj, t + 1],
                                        sph_j[bj, t + 1], radii, margin) < margin:
                    out[bi, bj] = t
                    break


def _reach_table() -> np.ndarray:
    """``(C, 6)``: for capsule c and joint k, a bound on the distance from joint k's axis to any
    point of the capsule in every pose (0 where the joint does not move it): the joint's link
    origin to the capsule's link origin along the chain's fixed offsets, plus the farther end
    point and the radius."""
    offsets = np.linalg.norm(kinematics.DH_FIXED[:, :3, 3], axis=-1)  # link k+1 -> k+2
    out = np.zeros((ur5.N_CAPSULES, ur5.N_JOINTS))
    for c, cap in enumerate(ur5.CAPSULES):
        tip = max(np.linalg.norm(cap.a), np.linalg.norm(cap.b)) + cap.radius
        for k in range(ur5.N_JOINTS):  # joint k turns link k + 1 and everything after it
            if cap.link >= k + 1:
                out[c, k] = offsets[k:cap.link - 1].sum() + tip
    return out


REACH = _reach_table()
"""``(C, 6)`` metres: the lever of joint k on capsule c (:func:`_reach_table`)."""
_MODEL = (kinematics.DH_FIXED, ur5.CAPSULE_LINKS, ur5.CAPSULE_A, ur5.CAPSULE_B, _RADII, REACH,
          _SELF, _GROUND)


_KINDS = ("arm", "self", "ground")


# --------------------------------------------------------------------------------------------
# Public API


def _as_segments(segs: np.ndarray, ndim: int, what: str) -> np.ndarray:
    segs = np.ascontiguousarray(segs, dtype=np.float64)
    if segs.ndim != ndim or segs.shape[-3:] != (ur5.N_CAPSULES, 2, 3):
        lead = ", ".join(["?"] * (ndim - 3))
        raise ValueError(f"{what} must have shape ({lead}, {ur5.N_CAPSULES}, 2, 3), "
                         f"got {segs.shape}")
    return segs


def first_collision(segments: np.ndarray, margin: float = 0.0) -> Collision | None:
    """Earliest contact of any kind over a horizon of N arms, checking all pairs.

    segments: ``(N, T, C, 2, 3)`` capsule end points of every arm at every step (see
    :func:`arm_segments`). Returns the :class:`Collision` at the smallest step, or None.
    """
    segs = _as_segments(segments, 5, "segments")
    t, i, j, kind = _first_collision(segs, _RADII, _SELF, _GROUND, float(margin))
    return None if t < 0 else Collision(int(t), int(i), int(j), _KINDS[kind])


def state_distances(segments: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimum surface distances (metres) of one state ``(N, C, 2, 3)``: self (N,), ground (N,),
    arm-arm (N, N) (inf on the diagonal). Negative means penetration."""
    return _state_distances(_as_segments(segments, 4, "segments"), _RADII, _SELF, _GROUND)


def arm_distance(seg_a: np.ndarray, seg_b: np.ndarray) -> float:
    """Minimum surface distance (metres) between two arm states ``(C, 2, 3)``."""
    return _arm_arm_exact(_as_segments(seg_a, 3, "seg_a"), _as_segments(seg_b, 3, "seg_b"), _RADII)


def solo_first_hit(segments: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """First self or ground contact of each plan ``(B, T, C, 2, 3)``: ``(B, 2)`` rows of
    (step or NO_HIT, kind code: 1 self, 2 ground)."""
    return _solo_first_hit(_as_segments(segments, 5, "segments"), _RADII, _SELF, _GROUND,
                           float(margin))


def pair_table(states_i: np.ndarray, base_i: np.ndarray, states_j: np.ndarray,
               base_j: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """``(B_i, B_j)`` first colliding motion (NO_HIT if none) of every trajectory of arm i
    against every trajectory of arm j: ``states_*`` ``(B, T+1, 6)`` (radians; index 0 is each
    trajectory's start) at ``base_*`` ``(7,)``. Motion t is states t -> t + 1, checked
    continuously (:func:`first_motion_collision`'s rule), arm against arm only."""
    states_i = _as_states(states_i, 3, "states_i")
    states_j = _as_states(states_j, 3, "states_j")
    if states_i.shape[1] != states_j.shape[1] or states_i.shape[1] < 2:
        raise ValueError(f"states_i and states_j need the same horizon of at least 2 states, got "
                         f"{states_i.shape[1]} and {states_j.shape[1]}")
    arrays = [(_as_states(q, 3, "states"), np.ascontiguousarray(kinematics.base_matrix(
        np.asarray(b, np.float64))), *_motion_arrays(q, b))
        for q, b in ((states_i, base_i), (states_j, base_j))]
    (qi, bi, si, pi, mi), (qj, bj, sj, pj, mj) = arrays
    out = np.full((len(qi), len(qj)), NO_HIT, np.int64)
    _pair_motion_hits(qi, bi, si, pi, mi, qj, bj, sj, pj, mj, float(margin), _MODEL,
                      np.ones(out.shape, np.bool_), out)
    return out


def motion_bounds(q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """``(..., C)`` metres: how far any point of each capsule can travel on the straight joint
    motion from ``q0`` to ``q1`` ``(..., 6)`` (radians), whatever the pose."""
    return np.abs(np.asarray(q1, np.float64) - np.asarray(q0, np.float64)) @ REACH.T


def _as_states(states: np.ndarray, ndim: int, what: str) -> np.ndarray:
    states = np.ascontiguousarray(states, dtype=np.float64)
    if states.ndim != ndim or states.shape[-1] != ur5.N_JOINTS:
        lead = ", ".join(["?"] * (ndim - 1))
        raise ValueError(f"{what} must have shape ({lead}, 6), got {states.shape}")
    return states


def _motion_arrays(states: np.ndarray, base_pose: np.ndarray):
    """Capsules, whole-arm spheres and largest motion bounds of trajectories ``(..., T+1, 6)``
    of one arm at ``base_pose`` (7,) (or one base per leading row, ``(..., 1, 7)``)."""
    segs = arm_segments(states, base_pose)
    lead = segs.shape[:-3]
    sph = _spheres(segs.reshape(-1, ur5.N_CAPSULES, 2, 3), _RADII).reshape(*lead, ur5.N_CAPSULES + 1, 4)
    mu_max = np.ascontiguousarray(motion_bounds(states[..., :-1, :], states[..., 1:, :]).max(-1))
    return segs, sph, mu_max


def first_motion_collision(states: np.ndarray, base_poses: np.ndarray,
                           margin: float = 0.0) -> Collision | None:
    """Earliest contact of N arms moving through ``states`` ``(N, T+1, 6)`` (radians; states[:, 0]
    is where they start) at ``base_poses`` ``(N, 7)``: the states **and the straight joint
    motions between them**, all pairs, self and floor. The :class:`Collision`'s step is the
    motion's index t (states t -> t + 1, i.e. the t-th action); None if every motion is clear.
    A start state in collision is a collision of motion 0."""
    states = _as_states(states, 3, "states")
    base_poses = np.asarray(base_poses, dtype=np.float64)
    if base_poses.shape != (states.shape[0], 7):
        raise ValueError(f"base_poses must have shape ({states.shape[0]}, 7), got {base_poses.shape}")
    if states.shape[1] < 2:
        raise ValueError(f"states need a start and at least one more state, got {states.shape[1]}")
    segs, sph, mu_max = _motion_arrays(states, base_poses[:, None])
    base = np.ascontiguousarray(kinematics.base_matrix(base_poses))
    t, i, j, kind = _first_motion_collision(states, base, segs, sph, mu_max, float(margin), _MODEL)
    return None if t < 0 else Collision(int(t), int(i), int(j), _KINDS[kind])


def kind_motion_hit(kind: str, qa: np.ndarray, base_a: np.ndarray, qb: np.ndarray | None = None,
                    base_b: np.ndarray | None = None, margin: float = 0.0) -> bool:
    """Whether one motion collides in contact ``kind`` alone (``"ground"``, ``"self"`` of arm a,
    or ``"arm"`` between arms a and b): ``qa``, ``qb`` ``(2, 6)`` the motion's two states
    (radians), ``base_*`` ``(7,)``. The rule of :func:`first_motion_collision` for that one kind
    and pair; the world uses it to check every contact but those standing at a start."""
    code = _KINDS.index(kind)
    if (code == 0) != (qb is not None):
        raise ValueError("an arm contact needs the other arm's motion; self and ground none")
    qa = _as_states(qa, 2, "qa")
    qb = qa if qb is None else _as_states(qb, 2, "qb")
    base_b = base_a if base_b is None else base_b
    ba = np.ascontiguousarray(kinematics.base_matrix(np.asarray(base_a, np.float64)))
    bb = np.ascontiguousarray(kinematics.base_matrix(np.asarray(base_b, np.float64)))
    sa, sb = arm_segments(qa, base_a), arm_segments(qb, base_b)
    return bool(_motion_hits(code, qa[0], qa[1], ba, qb[0], qb[1], bb, sa[0], sa[1], sb[0], sb[1],
                             float(margin), _MODEL))


def state_contacts(segments: np.ndarray, margin: float = 0.0) -> dict[tuple[str, int, int], float]:
    """Every contact of one state ``(N, C, 2, 3)`` within ``margin``: ``{(kind, i, j): surface
    distance}``, keys as :class:`Collision`'s (``("ground", i, -1)``, ``("self", i, i)``,
    ``("arm", i, j)`` with i < j)."""
    self_d, ground_d, arm_d = state_distances(segments)
    n = len(self_d)
    out = {("ground", i, -1): float(ground_d[i]) for i in range(n) if ground_d[i] < margin}
    out |= {("self", i, i): float(self_d[i]) for i in range(n) if self_d[i] < margin}
    out |= {("arm", i, j): float(arm_d[i, j]) for i in range(n) for j in range(i + 1, n)
            if arm_d[i, j] < margin}
    return out


def contact_distance(segments: np.ndarray, keys) -> dict[tuple[str, int, int], float]:
    """The surface distances of contacts ``keys`` (:func:`state_contacts`'s) in state
    ``(N, C, 2, 3)``."""
    self_d, ground_d, arm_d = state_distances(segments)
    pick = {"ground": lambda i, j: ground_d[i], "self": lambda i, j: self_d[i],
            "arm": lambda i, j: arm_d[i, j]}
    return {k: float(pick[k[0]](k[1], k[2])) for k in keys}


class PairwiseChecker:
    """Collision checks between candidate plans of N arms, cached by (i, b_i, j, b_j).

    Every arm starts at ``start`` ``(N, 6)`` (its current joint values) at ``base_poses``
    ``(N, 7)``; plans are joint trajectories ``(B, T, 6)`` from there (the states after each of
    T actions). Every check covers the states and the motions between them, from the start on
    (:func:`first_motion_collision`'s rule); a result is the index of the first colliding
    motion (= action), or NO_HIT. Arms may gain plans later (:meth:`add_plans`: Repair appends
    to P_i); the cache keeps every result already computed.

    Counters: ``checks`` (plan pairs simulated), ``hits`` (answers served from the cache).
    """

    def __init__(self, start: np.ndarray, base_poses: np.ndarray, horizon: int,
                 margin: float = 0.0):
        self.start = _as_states(start, 2, "start")
        self.base_poses = np.asarray(base_poses, dtype=np.float64)
        if self.base_poses.shape != (len(self.start), 7):
            raise ValueError(f"base_poses must have shape ({len(self.start)}, 7), "
                             f"got {self.base_poses.shape}")
        if horizon < 1:
            raise ValueError(f"horizon must be at least 1 step, got {horizon}")
        self.horizon, self.margin = int(horizon), float(margin)
        self._base = np.ascontiguousarray(kinematics.base_matrix(self.base_poses))
        n, t1 = len(self.start), self.horizon + 1
        self._q = [np.empty((0, t1, ur5.N_JOINTS)) for _ in range(n)]
        self._segs = [np.empty((0, t1, ur5.N_CAPSULES, 2, 3)) for _ in range(n)]
        self._spheres = [np.empty((0, t1, ur5.N_CAPSULES + 1, 4)) for _ in range(n)]
        self._mu = [np.empty((0, self.horizon)) for _ in range(n)]
        self._solo = [np.empty((0, 2), np.int64) for _ in range(n)]
        self.cache: dict[tuple[int, int, int, int], int] = {}
        self._blocks: set[tuple[int, int]] = set()  # arm pairs (i < j) with an entry in the cache
        self.checks = 0
        self.hits = 0

    @property
    def n_arms(self) -> int:
        return len(self._q)

    def n_plans(self, i: int) -> int:
        return self._q[i].shape[0]

    def add_plans(self, i: int, states: np.ndarray) -> range:
        """Append plans ``(B, T, 6)`` (joint values after each action) to arm i; returns their
        new plan indices."""
        states = _as_states(states, 3, f"plans of arm {i}")
        if states.shape[1] != self.horizon:
            raise ValueError(f"plans of arm {i} span {states.shape[1]} steps, expected {self.horizon}")
        q = np.concatenate([np.broadcast_to(self.start[i], (len(states), 1, 6)), states], 1)
        segs, sph, mu = _motion_arrays(q, self.base_poses[i])
        start = self.n_plans(i)
        self._q[i] = np.concatenate([self._q[i], q])
        self._segs[i] = np.concatenate([self._segs[i], segs])
        self._spheres[i] = np.concatenate([self._spheres[i], sph])
        self._mu[i] = np.concatenate([self._mu[i], mu])
        return range(start, self.n_plans(i))

    def solo(self, i: int, b: int) -> Collision | None:
        """First self or floor contact of plan b of arm i, or None (computed for all of the
        arm's new plans on first use)."""
        done = len(self._solo[i])
        if b >= done:
            out = np.empty((self.n_plans(i) - done, 2), np.int64)
            _solo_motion_hits(self._q[i][done:], self._base[i], self._segs[i][done:],
                              self.margin, _MODEL, out)
            self._solo[i] = np.concatenate([self._solo[i], out])
        t, kind = self._solo[i][b]
        return None if t == NO_HIT else Collision(int(t), i, i if kind == 1 else -1, _KINDS[kind])

    def _run(self, i: int, bi: slice, j: int, bj: slice, todo: np.ndarray, out: np.ndarray) -> None:
        _pair_motion_hits(self._q[i][bi], self._base[i], self._segs[i][bi], self._spheres[i][bi],
                          self._mu[i][bi], self._q[j][bj], self._base[j], self._segs[j][bj],
                          self._spheres[j][bj], self._mu[j][bj], self.margin, _MODEL, todo, out)

    def pair(self, i: int, bi: int, j: int, bj: int) -> int:
        """First colliding motion of plan bi of arm i against plan bj of arm j (NO_HIT if none)."""
        if i > j:
            i, bi, j, bj = j, bj, i, bi
        key = (i, bi, j, bj)
        hit = self.cache.get(key)
        if hit is not None:
            self.hits += 1
            return hit
        out = np.full((1, 1), NO_HIT, np.int64)
        self._run(i, slice(bi, bi + 1), j, slice(bj, bj + 1), np.ones((1, 1), np.bool_), out)
        self.checks += 1
        self.cache[key] = int(out[0, 0])
        self._blocks.add((i, j))
        return int(out[0, 0])

    def table(self, i: int, j: int) -> np.ndarray:
        """``(B_i, B_j)`` first colliding motions of all plan pairs of arms i < j, in one kernel
        call for the entries not yet cached."""
        if i >= j:
            raise ValueError(f"table(i, j) needs i < j, got ({i}, {j})")
        bi_n, bj_n = self.n_plans(i), self.n_plans(j)
        out = np.full((bi_n, bj_n), NO_HIT, np.int64)
        todo = np.ones((bi_n, bj_n), np.bool_)
        if (i, j) in self._blocks:  # (a fresh block, the common case, skips B_i x B_j look-ups)
            for bi in range(bi_n):
                for bj in range(bj_n):
                    hit = self.cache.get((i, bi, j, bj))
                    if hit is not None:
                        out[bi, bj] = hit
                        todo[bi, bj] = False
        n_todo = int(todo.sum())
        if n_todo:
            self._run(i, slice(None), j, slice(None), todo, out)
            rows, cols = np.nonzero(todo)
            self.cache.update(zip([(i, bi, j, bj) for bi, bj in zip(rows.tolist(), cols.tolist())],
                                  out[rows, cols].tolist()))
            self._blocks.add((i, j))
        self.checks += n_todo
        self.hits += out.size - n_todo
        return out

    def state_table(self, i: int, j: int) -> np.ndarray:
        """``(B_i, B_j)`` first plan **state** in contact of every plan pair of arms i < j (the
        index of the action that reaches it; NO_HIT if none): states only, as a checker that
        samples states sees them, without the motions between them and without the cache. Not
        what the search uses (:meth:`table` covers the motions too); it is the like-for-like
        row of ``bench/collision.py`` against PyBullet, which checks states only."""
        if i >= j:
            raise ValueError(f"state_table(i, j) needs i < j, got ({i}, {j})")
        out = np.empty((self.n_plans(i), self.n_plans(j)), np.int64)
        _pair_state_hits(self._segs[i], self._spheres[i], self._segs[j], self._spheres[j],
                         _RADII, self.margin, out)
        return out

    def full_table(self) -> dict[tuple[int, int], np.ndarray]:
        """Every pair's table, ``{(i, j): (B_i, B_j)}`` for all i < j."""
        return {(i, j): self.table(i, j) for i in range(self.n_arms)
                for j in range(i + 1, self.n_arms)}


