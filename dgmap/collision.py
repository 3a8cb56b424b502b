"""Fast capsule collision checking: compiled kernels and the planner's two entry points.

An arm's state is the ``(C, 2, 3)`` array of its capsules' end points in the world
(:func:`arm_segments`), with radii from :data:`dgmap.ur5.CAPSULE_RADII`. Two capsules collide when
the distance between their surfaces is below ``margin`` (metres; 0 = touching counts only when
they overlap). Three kinds of contact: ``self`` (capsules of one arm on links at least two joints
apart, :data:`dgmap.ur5.SELF_PAIRS`), ``ground`` (the floor z = 0) and ``arm`` (any capsule of one
arm against any of another).

Entry points:

* :func:`first_collision` -- over a horizon of N arms' states, the earliest contact of any kind,
  checking **all** arm pairs.
* :class:`PairwiseChecker` -- the candidate-set checker of the DG-MAP search: every arm holds B
  candidate plans; ``pair(i, b_i, j, b_j)`` is the first colliding step of one plan pair, cached
  under the key (i, b_i, j, b_j); ``table(i, j)`` fills a whole B x B block in one kernel call.

Speed comes from numba (cache=True, so a fresh clone compiles once), bounding-sphere culling per
arm state and per capsule, and early exit at the first colliding step.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from dgmap import kinematics, ur5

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
    base = kinematics.pose_to_matrix(base_pose)
    shape = np.broadcast_shapes(q.shape[:-1], base.shape[:-2])
    q = np.ascontiguousarray(np.broadcast_to(q, (*shape, 6))).reshape(-1, 6)
    base = np.ascontiguousarray(np.broadcast_to(base, (*shape, 4, 4))).reshape(-1, 4, 4)
    out = np.empty((q.shape[0], ur5.N_CAPSULES, 2, 3))
    _segments_kernel(q, base, kinematics._DH_FIXED, ur5.CAPSULE_LINKS, ur5.CAPSULE_A,
                     ur5.CAPSULE_B, out)
    return out.reshape(*shape, ur5.N_CAPSULES, 2, 3)


@numba.njit(cache=True)
def _segments_kernel(q, base, dh, cap_links, cap_a, cap_b, out):
    """Forward kinematics straight to capsule end points, for ``q`` (M, 6), ``base`` (M, 4, 4)."""
    frames = np.empty((8, 4, 4))
    nxt = np.empty((4, 4))
    for m in range(q.shape[0]):
        cur = base[m].copy()
        frames[0] = cur
        for k in range(6):
            c, s = math.cos(q[m, k]), math.sin(q[m, k])
            for r in range(4):  # cur = cur @ Rz(q_k)
                x, y = cur[r, 0], cur[r, 1]
                cur[r, 0] = x * c + y * s
                cur[r, 1] = y * c - x * s
            frames[k + 1] = cur
            for r in range(4):  # cur = cur @ dh[k], by hand (numba's @ needs scipy's BLAS)
                for col in range(4):
                    nxt[r, col] = (cur[r, 0] * dh[k, 0, col] + cur[r, 1] * dh[k, 1, col]
                                   + cur[r, 2] * dh[k, 2, col] + cur[r, 3] * dh[k, 3, col])
            cur[:, :] = nxt
        frames[7] = cur
        for ci in range(cap_links.shape[0]):
            f = frames[cap_links[ci]]
            for r in range(3):
                out[m, ci, 0, r] = (f[r, 0] * cap_a[ci, 0] + f[r, 1] * cap_a[ci, 1]
                                    + f[r, 2] * cap_a[ci, 2] + f[r, 3])
                out[m, ci, 1, r] = (f[r, 0] * cap_b[ci, 0] + f[r, 1] * cap_b[ci, 1]
                                    + f[r, 2] * cap_b[ci, 2] + f[r, 3])


# --------------------------------------------------------------------------------------------
# Kernels


@numba.njit(cache=True, inline="always")
def _clamp01(x):
    return 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)


@numba.njit(cache=True)
def _segment_distance(p1, q1, p2, q2):
    """Distance between segments p1-q1 and p2-q2 (Ericson, Real-Time Collision Detection 5.1.9)."""
    d1x, d1y, d1z = q1[0] - p1[0], q1[1] - p1[1], q1[2] - p1[2]
    d2x, d2y, d2z = q2[0] - p2[0], q2[1] - p2[1], q2[2] - p2[2]
    rx, ry, rz = p1[0] - p2[0], p1[1] - p2[1], p1[2] - p2[2]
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
def _arm_arm_distance(sa, ca, sb, cb, radii, stop_below, cull_above):
    """Min surface distance between two arm states (capsules ``s*`` (C, 2, 3), their spheres
    ``c*`` (C + 1, 4) with row 0 the whole arm's). Returns as soon as it falls below
    ``stop_below``; capsules whose spheres are ``cull_above`` apart or more are skipped, so a
    result at or above ``cull_above`` means only "no closer pair than that"."""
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
            d = _segment_distance(sa[i, 0], sa[i, 1], sb[j, 0], sb[j, 1]) - radii[i] - radii[j]
            if d < best:
                best = d
                if best < stop_below:
                    return best
    return best


@numba.njit(cache=True)
def _arm_arm_exact(sa, sb, radii):
    ca = _spheres(sa.reshape((1,) + sa.shape), radii)[0]
    cb = _spheres(sb.reshape((1,) + sb.shape), radii)[0]
    return _arm_arm_distance(sa, ca, sb, cb, radii, -np.inf, np.inf)


@numba.njit(cache=True)
def _self_distance(seg, radii, pairs, stop_below):
    best = np.inf
    for k in range(pairs.shape[0]):
        a, b = pairs[k, 0], pairs[k, 1]
        d = _segment_distance(seg[a, 0], seg[a, 1], seg[b, 0], seg[b, 1]) - radii[a] - radii[b]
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
def _pair_first_hit(seg_i, sph_i, seg_j, sph_j, radii, margin, todo, out):
    """First colliding step of plan pairs; fills ``out[bi, bj]`` where ``todo[bi, bj]``.

    seg_*: (B, T, C, 2, 3) capsule end points; sph_*: (B, T, C + 1, 4) bounding spheres.
    """
    horizon = seg_i.shape[1]
    swept_i, swept_j = _swept(sph_i), _swept(sph_j)
    for bi in range(seg_i.shape[0]):
        for bj in range(seg_j.shape[0]):
            if not todo[bi, bj]:
                continue
            hit = -1
            dx = swept_i[bi, 0] - swept_j[bj, 0]
            dy = swept_i[bi, 1] - swept_j[bj, 1]
            dz = swept_i[bi, 2] - swept_j[bj, 2]
            if math.sqrt(dx * dx + dy * dy + dz * dz) - swept_i[bi, 3] - swept_j[bj, 3] >= margin:
                out[bi, bj] = hit  # the whole plans' swept volumes are apart
                continue
            for t in range(horizon):
                a, b = sph_i[bi, t], sph_j[bj, t]
                dx, dy, dz = a[0, 0] - b[0, 0], a[0, 1] - b[0, 1], a[0, 2] - b[0, 2]
                if math.sqrt(dx * dx + dy * dy + dz * dz) - a[0, 3] - b[0, 3] >= margin:
                    continue
                if _arm_arm_distance(seg_i[bi, t], a, seg_j[bj, t], b, radii,
                                     margin, margin) < margin:
                    hit = t
                    break
            out[bi, bj] = hit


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
                if _arm_arm_distance(segs[i, t], a, segs[j, t], b, radii,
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


def pair_table(seg_i: np.ndarray, seg_j: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """``(B_i, B_j)`` first colliding step (NO_HIT if none) of every plan of arm i against every
    plan of arm j, from their capsules ``(B, T, C, 2, 3)`` over the same horizon."""
    seg_i = _as_segments(seg_i, 5, "seg_i")
    seg_j = _as_segments(seg_j, 5, "seg_j")
    out = np.full((seg_i.shape[0], seg_j.shape[0]), NO_HIT, np.int64)
    todo = np.ones(out.shape, dtype=np.bool_)
    _pair_first_hit(seg_i, _plan_spheres(seg_i), seg_j, _plan_spheres(seg_j), _RADII,
                    float(margin), todo, out)
    return out


def _plan_spheres(segs: np.ndarray) -> np.ndarray:
    b, t = segs.shape[:2]
    return _spheres(segs.reshape(b * t, *segs.shape[2:]), _RADII).reshape(b, t, ur5.N_CAPSULES + 1, 4)


class PairwiseChecker:
    """Collision checks between candidate plans of N arms, cached by (i, b_i, j, b_j).

    Plans are given as capsule end points ``(B_i, T, C, 2, 3)`` per arm (:func:`arm_segments` of
    a joint trajectory). Arms may gain plans later (:meth:`add_plans`: Repair appends to P_i);
    the cache keeps every result already computed.

    Counters: ``checks`` (plan pairs simulated), ``hits`` (answers served from the cache).
    """

    def __init__(self, plans: list[np.ndarray], margin: float = 0.0):
        if not plans:
            raise ValueError("PairwiseChecker needs at least one arm")
        self.margin = float(margin)
        self._segs: list[np.ndarray] = []
        self._spheres: list[np.ndarray] = []
        self._solo: list[np.ndarray] = []
        self.cache: dict[tuple[int, int, int, int], int] = {}
        self.checks = 0
        self.hits = 0
        self.horizon = _as_segments(plans[0], 5, "plans[0]").shape[1]
        for p in plans:
            self._segs.append(np.empty((0, self.horizon, ur5.N_CAPSULES, 2, 3)))
            self._spheres.append(np.empty((0, self.horizon, ur5.N_CAPSULES + 1, 4)))
            self._solo.append(np.empty((0, 2), np.int64))
        for i, p in enumerate(plans):
            self.add_plans(i, p)

    @property
    def n_arms(self) -> int:
        return len(self._segs)

    def n_plans(self, i: int) -> int:
        return self._segs[i].shape[0]

    def add_plans(self, i: int, segs: np.ndarray) -> range:
        """Append plans ``(B, T, C, 2, 3)`` to arm i; returns their new plan indices."""
        segs = _as_segments(segs, 5, f"plans of arm {i}")
        if segs.shape[1] != self.horizon:
            raise ValueError(f"plans of arm {i} span {segs.shape[1]} steps, expected {self.horizon}")
        start = self.n_plans(i)
        self._segs[i] = np.concatenate([self._segs[i], segs])
        self._spheres[i] = np.concatenate([self._spheres[i], _plan_spheres(segs)])
        return range(start, self.n_plans(i))

    def solo(self, i: int, b: int) -> Collision | None:
        """First self or ground contact of plan b of arm i, or None (computed for all of the
        arm's new plans on first use)."""
        done = len(self._solo[i])
        if b >= done:
            self._solo[i] = np.concatenate([self._solo[i],
                                            solo_first_hit(self._segs[i][done:], self.margin)])
        t, kind = self._solo[i][b]
        return None if t == NO_HIT else Collision(int(t), i, i if kind == 1 else -1, _KINDS[kind])

    def pair(self, i: int, bi: int, j: int, bj: int) -> int:
        """First colliding step of plan bi of arm i against plan bj of arm j (NO_HIT if none)."""
        if i > j:
            i, bi, j, bj = j, bj, i, bi
        key = (i, bi, j, bj)
        hit = self.cache.get(key)
        if hit is not None:
            self.hits += 1
            return hit
        out = np.full((1, 1), NO_HIT, np.int64)
        _pair_first_hit(self._segs[i][bi:bi + 1], self._spheres[i][bi:bi + 1],
                        self._segs[j][bj:bj + 1], self._spheres[j][bj:bj + 1], _RADII,
                        self.margin, np.ones((1, 1), np.bool_), out)
        self.checks += 1
        self.cache[key] = int(out[0, 0])
        return int(out[0, 0])

    def table(self, i: int, j: int) -> np.ndarray:
        """``(B_i, B_j)`` first colliding steps of all plan pairs of arms i < j, in one kernel call
        for the entries not yet cached."""
        if i >= j:
            raise ValueError(f"table(i, j) needs i < j, got ({i}, {j})")
        bi_n, bj_n = self.n_plans(i), self.n_plans(j)
        out = np.full((bi_n, bj_n), NO_HIT, np.int64)
        todo = np.ones((bi_n, bj_n), np.bool_)
        for bi in range(bi_n):
            for bj in range(bj_n):
                hit = self.cache.get((i, bi, j, bj))
                if hit is not None:
                    out[bi, bj] = hit
                    todo[bi, bj] = False
        n_todo = int(todo.sum())
        if n_todo:
            _pair_first_hit(self._segs[i], self._spheres[i], self._segs[j], self._spheres[j],
                            _RADII, self.margin, todo, out)
            for bi, bj in zip(*np.nonzero(todo)):
                self.cache[(i, int(bi), j, int(bj))] = int(out[bi, bj])
        self.checks += n_todo
        self.hits += out.size - n_todo
        return out

    def full_table(self) -> dict[tuple[int, int], np.ndarray]:
        """Every pair's table, ``{(i, j): (B_i, B_j)}`` for all i < j."""
        return {(i, j): self.table(i, j) for i in range(self.n_arms)
                for j in range(i + 1, self.n_arms)}

    def first_collision(self, plan_index: tuple[int, ...]) -> Collision | None:
        """Earliest contact of the joint plan ``plan_index`` (one plan per arm), over all pairs.

        Ties at one step go to self/ground before arm pairs, then to the lower (i, j).
        """
        if len(plan_index) != self.n_arms:
            raise ValueError(f"plan_index has {len(plan_index)} entries for {self.n_arms} arms")
        return earliest_contact(self, plan_index)


def earliest_contact(checker, plan_index: tuple[int, ...]) -> Collision | None:
    """FindFirstCollision over a checker's ``solo(i, b)`` and cached ``pair(i, bi, j, bj)``:
    the earliest contact of the joint plan, ties to self/ground first, then the lower (i, j)."""
    best: Collision | None = None
    for i, b in enumerate(plan_index):
        hit = checker.solo(i, b)
        if hit is not None and (best is None or hit.step < best.step):
            best = hit
    n = len(plan_index)
    for i in range(n):
        for j in range(i + 1, n):
            t = checker.pair(i, plan_index[i], j, plan_index[j])
            if t != NO_HIT and (best is None or t < best.step):
                best = Collision(t, i, j, "arm")
    return best
