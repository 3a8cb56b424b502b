"""The physics side of pick-and-place: a PyBullet scene with the floor, the tote, the objects and
one gripper per arm.

The arms themselves are kinematic and live in :class:`dgmap.world.env.World` (its capsule checks
decide arm-arm, self and floor collisions, as in the benchmark). Here each gripper follows its
arm's flange (placed by the kit's forward kinematics after every control step), objects are
dynamic bodies under gravity, and a held object hangs on its gripper by a fixed constraint.
Grippers collide with nothing: like the paper (and Ha et al.'s demo), contacts with the tote and
the objects are not failures, so the arms may not push them either; objects collide with the
floor, the tote and each other.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as pb

from dgmap.pickplace import assets
from dgmap.world import kinematics, ur5

PHYSICS_PER_STEP = 12
"""240 Hz physics sub-steps per 20 Hz control step (the world's position-control ratio)."""


@dataclass(frozen=True)
class Placement:
    """An object on the floor: ``name`` of :data:`dgmap.pickplace.assets.OBJECTS`, its centre
    ``xy`` and its ``yaw`` (radians)."""

    name: str
    xy: tuple[float, float]
    yaw: float

    @property
    def spec(self) -> assets.ObjectSpec:
        return assets.OBJECTS[self.name]


def yaw_quat(yaw: float) -> np.ndarray:
    return np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])


class Scene:
    """The PyBullet side of one trial (its own DIRECT client)."""

    def __init__(self, base_poses: np.ndarray, placements: list[Placement], asset_dir: str | Path):
        paths = assets.write_assets(asset_dir)
        self.client = c = pb.connect(pb.DIRECT)
        self.base_poses = np.asarray(base_poses, dtype=np.float64)
        pb.setGravity(0, 0, -9.81, physicsClientId=c)
        pb.setTimeStep(1.0 / 240.0, physicsClientId=c)
        plane = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c)
        self.floor = pb.createMultiBody(0, plane, physicsClientId=c)
        self.tote = pb.loadURDF(str(paths["tote"]), [0, 0, 0], useFixedBase=True, physicsClientId=c)
        self.placements = list(placements)
        self.objects = [pb.loadURDF(str(paths[p.name]), [p.xy[0], p.xy[1], 0.0],
                                    yaw_quat(p.yaw).tolist(), physicsClientId=c)
                        for p in placements]
        self.grippers = [pb.loadURDF(str(paths["gripper"]), useFixedBase=True, physicsClientId=c)
                         for _ in self.base_poses]
        for g in self.grippers:
            for link in range(-1, pb.getNumJoints(g, physicsClientId=c)):
                pb.setCollisionFilterGroupMask(g, link, 0, 0, physicsClientId=c)
        self.openings = np.full(len(self.grippers), assets.MAX_OPENING)
        self.held: dict[int, tuple[int, int]] = {}
        """arm -> (object index, constraint id)."""

    # -- the grippers follow the arms ----------------------------------------------------------

    def flange_poses(self, q: np.ndarray) -> np.ndarray:
        """``(N, 7)`` world poses of every arm's flange at ``q`` ``(N, 6)``."""
        frames = kinematics.link_frames(np.asarray(q, dtype=np.float64), self.base_poses)
        return kinematics.matrix_to_pose(frames[:, ur5.FLANGE_LINK])

    def set_arms(self, q: np.ndarray) -> None:
        """Put every gripper on its arm's flange at ``q`` and its fingers at its opening."""
        c = self.client
        flanges = self.flange_poses(q)
        for g, pose, gap in zip(self.grippers, flanges, self.openings):
            pb.resetBasePositionAndOrientation(g, pose[:3].tolist(), pose[3:].tolist(),
                                               physicsClientId=c)
            for k in range(2):
                pb.resetJointState(g, k, float(gap / 2), physicsClientId=c)
        for arm, (_, cid) in self.held.items():
            pose = flanges[arm]
            pb.changeConstraint(cid, pose[:3].tolist(), pose[3:].tolist(), maxForce=1000.0,
                                physicsClientId=c)

    def simulate(self, steps: int = PHYSICS_PER_STEP) -> None:
        for _ in range(steps):
            pb.stepSimulation(physicsClientId=self.client)

    # -- grasping -------------------------------------------------------------------------------

    def attach(self, arm: int, obj: int) -> None:
        """Hold object ``obj`` where it is, relative to arm ``arm``'s gripper (a fixed
        constraint from the world frame that follows the flange: :meth:`set_arms`)."""
        if arm in self.held:
            raise ValueError(f"arm {arm} already holds object {self.held[arm][0]}")
        c = self.client
        flange = np.concatenate(pb.getBasePositionAndOrientation(self.grippers[arm], physicsClientId=c))
        body = self.object_pose(obj)
        rel = kinematics.compose_poses(kinematics.invert_pose(body), flange)  # flange in the object's frame
        cid = pb.createConstraint(self.objects[obj], -1, -1, -1, pb.JOINT_FIXED, [0, 0, 0],
                                  rel[:3].tolist(), flange[:3].tolist(),
                                  childFrameOrientation=flange[3:].tolist(),
                                  parentFrameOrientation=rel[3:].tolist(), physicsClientId=c)
        pb.changeConstraint(cid, maxForce=1000.0, physicsClientId=c)
        self.held[arm] = (obj, cid)

    def between_fingers(self, arm: int, obj: int, tolerance: float = 0.01) -> bool:
        """Does object ``obj`` lie between arm ``arm``'s fingers: is the grasp point (on the
        tool axis, :data:`~dgmap.pickplace.assets.GRASP_FROM_FLANGE` past the flange, between the
        fingers 1 cm above their tips) inside one of the object's parts, within ``tolerance``?
        Checked before an object is attached, so a grasp that closes beside the object (an arm
        that stopped short, an object knocked over) is not carried to the tote."""
        c = self.client
        flange = np.concatenate(pb.getBasePositionAndOrientation(self.grippers[arm], physicsClientId=c))
        point = kinematics.transform_points(flange, np.array([[0.0, 0.0, assets.GRASP_FROM_FLANGE]]))[0]
        local = kinematics.transform_points(kinematics.invert_pose(self.object_pose(obj)), point[None])[0]
        for shape, size, zc in self.placements[obj].spec.parts(centre_of_mass=True):
            x, y, z = local[0], local[1], local[2] - zc
            inside_z = abs(z) <= size[2] / 2 + tolerance
            if shape == "cylinder":
                inside_xy = np.hypot(x, y) <= size[0] / 2 + tolerance
            else:
                inside_xy = abs(x) <= size[0] / 2 + tolerance and abs(y) <= size[1] / 2 + tolerance
            if inside_xy and inside_z:
                return True
        return False

    def detach(self, arm: int) -> None:
        obj, cid = self.held.pop(arm)
        pb.removeConstraint(cid, physicsClientId=self.client)

    # -- what the scene shows -------------------------------------------------------------------

    def object_pose(self, obj: int) -> np.ndarray:
        """``(7,)`` the pose of the object's centre of mass (PyBullet's base frame: the link frame
        of a stand-in is at its bottom, its centre of mass half its height above)."""
        pos, orn = pb.getBasePositionAndOrientation(self.objects[obj], physicsClientId=self.client)
        return np.array([*pos, *orn])

    def object_poses(self) -> np.ndarray:
        return np.stack([self.object_pose(k) for k in range(len(self.objects))])

    def in_tote(self, obj: int) -> bool:
        """Does the object lie in the tote: its centre of mass within the inner faces of the walls,
        and either its lowest point (PyBullet's bounding box) below their top or a contact with an
        object that lies in the tote (a pile)? A tall object standing in the tote counts although
        its centre of mass may lie above the walls (an upright bleach bottle's is at 0.135 m, the
        walls' top at 0.11), and so does one fallen against a wall (its bounding box then reaches
        into the wall). An object on the floor lies outside the walls' inner faces."""
        return obj in self.in_tote_all()

    def in_tote_all(self) -> set[int]:
        """The objects that lie in the tote (:meth:`in_tote`'s rule, piles followed down)."""
        x, y, z = assets.TOTE_SIZE
        w = assets.TOTE_WALL
        c = self.client
        inside, low = set(), set()
        for k, body in enumerate(self.objects):
            centre = self.object_pose(k)[:3]
            if abs(centre[0]) < x / 2 - w and abs(centre[1]) < y / 2 - w:
                inside.add(k)
                if pb.getAABB(body, physicsClientId=c)[0][2] < z:
                    low.add(k)
        found, todo = set(low), list(low)
        while todo:
            k = todo.pop()
            for m in inside - found:
                if pb.getContactPoints(self.objects[k], self.objects[m], physicsClientId=c):
                    found.add(m)
                    todo.append(m)
        return found

    def close(self) -> None:
        if self.client is not None:
            pb.disconnect(physicsClientId=self.client)
            self.client = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
