"""PyBullet scenes with an explicit client, and the reference collision checker.

Each :class:`BulletScene` owns its own DIRECT client, so several worlds in one process never
interfere (no global client, unlike many PyBullet helpers). Arms are loaded from the same URDF
whose capsules the fast checker uses (:mod:`dgmap.world.ur5`); :class:`PyBulletChecker` answers the same
questions as :mod:`dgmap.world.collision` with PyBullet's ``getClosestPoints``, to test it against.

PyBullet link index = our link index - 1 (the base link is -1).
"""

from __future__ import annotations

import numpy as np
import pybullet as pb

from dgmap.world import kinematics, ur5, ur5_mesh


MODELS = ("capsules", "meshes")
"""Arm models a scene can load: the kit's capsules (``dgmap/assets/ur5.urdf``) or the real UR5's
collision meshes (:mod:`dgmap.world.ur5_mesh`, one convex piece per capsule, plus Ha et al.'s end-effector box)."""

def dh_base_pose(base_pose: np.ndarray) -> np.ndarray:
    """Pose ``(7,)`` at which to load the capsule URDF (its root is the DH base) for an arm whose
    ur_description ``base_link`` stands at ``base_pose``. The mesh URDF's root is base_link
    itself: it loads at ``base_pose``."""
    return kinematics.matrix_to_pose(kinematics.base_matrix(np.asarray(base_pose, dtype=np.float64)))


def body_frames(body: int, client: int) -> np.ndarray:
    """``(L, 4, 4)`` world frames of a PyBullet body's links as PyBullet places them: its base
    first, then every link after a joint (PyBullet link = kit link - 1)."""
    pos, orn = pb.getBasePositionAndOrientation(body, physicsClientId=client)
    poses = [np.array([*pos, *orn])]
    for k in range(pb.getNumJoints(body, physicsClientId=client)):
        s = pb.getLinkState(body, k, computeForwardKinematics=True, physicsClientId=client)
        poses.append(np.array([*s[4], *s[5]]))
    return kinematics.pose_to_matrix(np.stack(poses))


class DirectClient:
    """The lifetime of one PyBullet DIRECT client (``self.client``): closed by :meth:`close`, at
    the end of a ``with`` block, or when the object goes."""

    client: int | None = None

    def close(self) -> None:
        if self.client is not None and pb.isConnected(self.client):
            pb.disconnect(self.client)
        self.client = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:  # interpreter shutdown: pybullet may be gone already
            pass


class BulletScene(DirectClient):
    """A PyBullet DIRECT client holding a floor plane and N UR5 arms at ``base_poses`` (N, 7).

    ``model`` is one of :data:`MODELS`. Both load with the kit's link numbering: PyBullet link
    index = kit link - 1 (the base is -1)."""

    def __init__(self, base_poses: np.ndarray, gravity: bool = False, model: str = "capsules"):
        if model not in MODELS:
            raise ValueError(f"unknown arm model {model!r}: expected one of {MODELS}")
        self.model = model
        self.client = pb.connect(pb.DIRECT)
        self.base_poses = np.asarray(base_poses, dtype=np.float64)
        c = self.client
        plane = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c)
        self.floor = pb.createMultiBody(0, plane, physicsClientId=c)
        if model == "capsules":
            urdf, poses = ur5.urdf_path(), [dh_base_pose(p) for p in self.base_poses]
        else:
            urdf, poses = ur5_mesh.mesh_urdf_path(), self.base_poses
        self.arms = [
            pb.loadURDF(urdf, p[:3].tolist(), p[3:].tolist(), useFixedBase=True,
                        physicsClientId=c)
            for p in poses
        ]
        if gravity:
            pb.setGravity(0, 0, -9.81, physicsClientId=c)

    @property
    def n_arms(self) -> int:
        return len(self.arms)

    def set_configs(self, q: np.ndarray) -> None:
        """Reset every arm's joints to ``q`` ``(N, 6)`` (radians), velocities to zero."""
        for arm, qa in zip(self.arms, np.asarray(q, dtype=np.float64)):
            for k in range(ur5.N_JOINTS):
                pb.resetJointState(arm, k, float(qa[k]), 0.0, physicsClientId=self.client)

    def link_frames(self, arm: int) -> np.ndarray:
        """``(L, 4, 4)`` world frames of arm ``arm``'s URDF links as PyBullet places them: the
        base first, then every link after a joint (PyBullet's own forward kinematics)."""
        return body_frames(self.arms[arm], self.client)

    def joint_positions(self) -> np.ndarray:
        """``(N, 6)`` current joint values."""
        return np.array([[s[0] for s in pb.getJointStates(a, range(ur5.N_JOINTS),
                                                         physicsClientId=self.client)]
                         for a in self.arms])


class PyBulletChecker(BulletScene):
    """Reference collision checks by PyBullet's closest-point queries: on the same capsules as
    the compiled checker (``model="capsules"``, to test the kernels), or on the real UR5's
    meshes (``model="meshes"``, the independent reference the capsules must be conservative
    against). Self-collision is checked on :data:`dgmap.world.ur5.SELF_LINK_PAIRS` in both."""

    def _min_distance(self, body_a, body_b, horizon, link_a=None, link_b=None) -> float:
        kwargs = {} if link_a is None else {"linkIndexA": link_a}
        if link_b is not None:
            kwargs["linkIndexB"] = link_b
        pts = pb.getClosestPoints(body_a, body_b, horizon, physicsClientId=self.client, **kwargs)
        return min((p[8] for p in pts), default=np.inf)

    def distances(self, q: np.ndarray, horizon: float = 0.1):
        """Min surface distances of state ``q`` (N, 6): self (N,), ground (N,), arm-arm (N, N).

        Distances at or above ``horizon`` (metres) come back as inf, as PyBullet only reports
        pairs closer than that.
        """
        self.set_configs(q)
        n = self.n_arms
        self_d, ground_d, arm_d = np.full(n, np.inf), np.full(n, np.inf), np.full((n, n), np.inf)
        for i, arm in enumerate(self.arms):
            self_d[i] = min(self._min_distance(arm, arm, horizon, a - 1, b - 1)
                            for a, b in ur5.SELF_LINK_PAIRS)
            ground_d[i] = min(self._min_distance(arm, self.floor, horizon, link - 1)
                              for link in sorted({ur5.CAPSULES[c].link for c in ur5.GROUND_CAPSULES}))
            for j in range(i + 1, n):
                arm_d[i, j] = arm_d[j, i] = self._min_distance(arm, self.arms[j], horizon)
        return self_d, ground_d, arm_d

    def in_collision(self, q: np.ndarray, margin: float = 0.0) -> bool:
        """Whether state ``q`` (N, 6) has any self, ground or arm contact closer than ``margin``."""
        s, g, a = self.distances(q, horizon=max(margin, 0.0) + 1e-3)
        return bool(np.any(s < margin) or np.any(g < margin) or np.any(a < margin))

    def first_collision_step(self, trajectory: np.ndarray, margin: float = 0.0) -> int | None:
        """First step of ``trajectory`` (T, N, 6) in collision, or None: to re-check a record."""
        for t, q in enumerate(np.asarray(trajectory)):
            if self.in_collision(q, margin):
                return t
        return None


class PyBulletPairChecker(PyBulletChecker):
    """The released code's way of checking candidate plans: PyBullet, one arm pair at a time,
    step by step. Same interface and cache key (i, b_i, j, b_j) as
    :class:`dgmap.world.collision.PairwiseChecker`, but plans are joint trajectories ``(B, T, 6)``.
    Only the ``reference`` planner configuration uses it, for the latency comparison."""

    def __init__(self, base_poses: np.ndarray, horizon: int, margin: float = 0.0):
        super().__init__(base_poses)
        self.horizon, self.margin = horizon, float(margin)
        self._states = [np.empty((0, horizon, ur5.N_JOINTS)) for _ in self.arms]
        self._solo: list[list] = [[] for _ in self.arms]
        self.cache: dict[tuple[int, int, int, int], int] = {}
        self.checks = self.hits = 0

    def n_plans(self, i: int) -> int:
        return len(self._states[i])

    def add_plans(self, i: int, states: np.ndarray) -> range:
        start = self.n_plans(i)
        self._states[i] = np.concatenate([self._states[i], np.asarray(states, np.float64)])
        return range(start, self.n_plans(i))

    def _set(self, i: int, q: np.ndarray) -> None:
        for k in range(ur5.N_JOINTS):
            pb.resetJointState(self.arms[i], k, float(q[k]), 0.0, physicsClientId=self.client)

    def solo(self, i: int, b: int):
        from dgmap.world.collision import Collision

        while len(self._solo[i]) <= b:
            plan, hit = self._states[i][len(self._solo[i])], None
            arm, h = self.arms[i], self.margin + 1e-3
            links = sorted({ur5.CAPSULES[c].link for c in ur5.GROUND_CAPSULES})
            for t, q in enumerate(plan):
                self._set(i, q)
                if min(self._min_distance(arm, arm, h, a - 1, c - 1)
                       for a, c in ur5.SELF_LINK_PAIRS) < self.margin:
                    hit = Collision(t, i, i, "self")
                elif min(self._min_distance(arm, self.floor, h, k - 1) for k in links) < self.margin:
                    hit = Collision(t, i, -1, "ground")
                if hit is not None:
                    break
            self._solo[i].append(hit)
        return self._solo[i][b]

    def pair(self, i: int, bi: int, j: int, bj: int) -> int:
        if i > j:
            i, bi, j, bj = j, bj, i, bi
        key = (i, bi, j, bj)
        if key in self.cache:
            self.hits += 1
            return self.cache[key]
        self.checks += 1
        hit = -1
        for t in range(self.horizon):
            self._set(i, self._states[i][bi, t])
            self._set(j, self._states[j][bj, t])
            if self._min_distance(self.arms[i], self.arms[j], self.margin + 1e-3) < self.margin:
                hit = t
                break
        self.cache[key] = hit
        return hit
