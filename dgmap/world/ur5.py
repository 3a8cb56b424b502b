"""The UR5 arm: kinematic parameters, joint limits and the one capsule table.

Every consumer of the arm's shape reads :data:`CAPSULES`: the URDF that PyBullet loads
(:func:`urdf_text`, committed as ``dgmap/assets/ur5.urdf``), the compiled collision kernels
(:mod:`dgmap.world.collision`) and the Rerun shapes. So PyBullet and the fast checker test the very
same geometry.

Frames. The URDF's link ``k`` (k = 1..6) is the standard DH frame ``k-1`` rotated by joint
``k`` about its z axis; joint ``k+1`` then sits at the fixed offset
``Tz(d_k) Tx(a_k) Rx(alpha_k)``. Link 7 is the flange (DH frame 6), link 8 Ha et al.'s
``ee_link``, the end effector (EE): :data:`EE_IN_FLANGE`, 0.0477 m past the flange on the tool
axis, turned against it. Link 0 is the DH base; a base pose is always the pose of
ur_description's ``base_link`` (:data:`DH_BASE_IN_BASE_LINK`: the DH base turned by pi), as in
Ha et al.'s task files. At q = 0 the flange is at (a2 + a3, -(d4 + d6), d1 - d5) =
(-0.817, -0.191, -0.005) m in the DH base, (0.817, 0.191, -0.005) m in base_link.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

# Standard DH table of the UR5 (metres, radians). a2 and a3 are negative in this convention.
D1, A2, A3, D4, D5, D6 = 0.089159, -0.425, -0.39225, 0.10915, 0.09465, 0.0823
DH_D = np.array([D1, 0.0, 0.0, D4, D5, D6])
DH_A = np.array([0.0, A2, A3, 0.0, 0.0, 0.0])
DH_ALPHA = np.array([math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0])

# Ha et al.'s end effector and base, from ``assets/ur5/ur5_training.urdf`` of
# real-stanford/decentralized-multiarm (the arm of their benchmark, which the released DG-MAP code
# loads too): joint ``ee_fixed_joint`` puts link ``ee_link`` at xyz (0, 0.13, 0), rpy (0, 0, pi/2)
# on ``wrist_3_link``, whose ``tool0`` (the flange, DH frame 6) is at (0, 0.0823, 0), rpy
# (-pi/2, 0, 0). So in the flange frame ``ee_link`` is Rx(pi/2) Ty(0.13 - 0.0823) Rz(pi/2):
EE_OFFSET = 0.13 - 0.0823
"""Metres from the flange to the EE (``ee_link``) along the tool axis: 0.0477."""
EE_ROTATION = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
"""``ee_link``'s axes in the flange frame (columns): x = the tool axis (0, 0, 1), y = (-1, 0, 0),
z = (0, -1, 0); a turn of 120 degrees about (1, -1, 1)."""
EE_IN_FLANGE = np.eye(4)
EE_IN_FLANGE[:3, :3] = EE_ROTATION
EE_IN_FLANGE[2, 3] = EE_OFFSET
"""``(4, 4)`` the EE frame in the flange frame: the one table of the flange -> EE transform."""
# Their URDF's root is ``base_link`` (a ``world`` link fixed to it at identity), ur_description's
# base_link, which is the DH base turned by pi about z (its fixed joint to link ``base``, the DH
# base, has rpy (0, 0, -pi)). So task files' ``base_poses`` are poses of base_link; the kit takes
# base poses in that one convention everywhere and turns them to the DH base it computes in.
DH_BASE_IN_BASE_LINK = np.diag([-1.0, -1.0, 1.0, 1.0])
"""``(4, 4)`` the DH base (the kit's link 0) in ur_description's ``base_link`` frame: Rz(pi)."""
# And ``ee_link`` carries a box collision of 0.14 x 0.12 x 0.08 m at (0.02, 0, 0) in its own
# frame: 0.02 m along the tool axis, so in the flange frame (z = the tool axis) the box is:
EE_BOX_CENTRE = (0.0, 0.0, EE_OFFSET + 0.02)
"""Centre of Ha et al.'s end-effector box in the flange frame (metres): 0.0677 along the tool axis."""
EE_BOX_SIZE = (0.12, 0.08, 0.14)
"""Edge lengths of the box along the flange frame's x, y, z (metres): it spans z = -0.0023 .. 0.1377."""

N_JOINTS = 6
N_LINKS = 9
"""Links 0..8: the DH base, the six joint links, the flange, ``ee_link`` (the EE)."""
EE_LINK = 8
FLANGE_LINK = 7

JOINT_NAMES = (
    "shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3",
)
JOINT_LIMITS = np.array([2 * math.pi, 2 * math.pi, math.pi, 2 * math.pi, 2 * math.pi, 2 * math.pi])
"""Symmetric limits |q_k| <= JOINT_LIMITS[k] (radians): +-2 pi, elbow +-pi (Ha et al.)."""
HOME = np.array([-math.pi, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0])
"""Ha et al.'s home configuration: upper arm up, forearm level, tool pointing down."""

# Dynamics (position_control mode only): public UR5 masses (kg) and effort limits (N m).
LINK_MASSES = (4.0, 3.7, 8.393, 2.275, 1.219, 1.219, 0.1879, 0.05, 0.01)
EFFORT_LIMITS = (150.0, 150.0, 150.0, 28.0, 28.0, 28.0)
VELOCITY_LIMITS = (3.15, 3.15, 3.15, 3.2, 3.2, 3.2)


class Capsule(NamedTuple):
    """A capsule fixed to one link: the segment a -> b (link frame, metres) swept by a sphere."""

    name: str
    link: int
    a: tuple[float, float, float]
    b: tuple[float, float, float]
    radius: float


# The collision model: capsules that hold the real UR5. Fitted by ``tools/fit_capsules.py`` to the
# collision meshes of ROS ur_description (dgmap/assets/ur5_description, BSD), in the kit link's
# frame: every mesh triangle lies inside a capsule of its own link (radii include a 1 mm pad;
# ``tests/test_mesh.py`` checks the committed numbers against the meshes). Two or three capsules
# where a link is a tube between joint housings at right angles, one where it is compact. On the
# flange, eight capsules along the tool axis hold Ha et al.'s end-effector box (EE_BOX_SIZE; one
# per cell of a 4 x 2 grid across it, bulging 17.7 mm past the box at most, plus the pad, and so
# little past its +-y faces that they keep the expert's margin from the forearm where the true box
# does: ``fit_capsules.fit_box``). They replace the kit's earlier 0.13 m tool capsule.
CAPSULES: tuple[Capsule, ...] = (
    Capsule("base", 0, (-0.0000, -0.0001, 0.0055), (-0.0000, 0.0361, 0.0055), 0.0752),
    Capsule("shoulder", 1, (0.0000, 0.0000, 0.0469), (0.0005, 0.0017, 0.0968), 0.0639),
    Capsule("shoulder_lift", 1, (-0.0001, -0.0434, 0.0890), (0.0001, -0.0009, 0.1185), 0.0654),
    Capsule("shoulder_housing", 2, (0.0002, 0.0001, 0.0924), (-0.0045, -0.0001, 0.1709), 0.0637),
    Capsule("upper_arm", 2, (-0.0142, 0.0000, 0.1359), (-0.4073, 0.0001, 0.1358), 0.0597),
    Capsule("elbow_housing", 2, (-0.4249, 0.0001, 0.0925), (-0.4204, -0.0002, 0.1703), 0.0639),
    Capsule("elbow", 3, (-0.0170, -0.0009, 0.0381), (0.0001, -0.0001, 0.0585), 0.0608),
    Capsule("forearm", 3, (-0.0284, 0.0001, 0.0132), (-0.3659, 0.0017, 0.0165), 0.0436),
    Capsule("forearm_wrist", 3, (-0.3908, -0.0001, -0.0175), (-0.3924, -0.0002, 0.0511), 0.0412),
    Capsule("wrist_1", 4, (0.0000, -0.0000, 0.0777), (-0.0000, 0.0049, 0.1092), 0.0413),
    Capsule("wrist_1_housing", 4, (0.0001, -0.0343, 0.1091), (-0.0002, 0.0339, 0.1081), 0.0410),
    Capsule("wrist_2", 5, (-0.0000, 0.0000, 0.0615), (0.0003, -0.0066, 0.0946), 0.0408),
    Capsule("wrist_2_housing", 5, (0.0002, -0.0344, 0.0931), (-0.0000, 0.0352, 0.0946), 0.0408),
    Capsule("wrist_3", 6, (-0.0000, 0.0001, 0.0610), (0.0001, -0.0032, 0.0614), 0.0411),
    Capsule("ee_box_0", 7, (-0.0450, -0.0200, 0.0065), (-0.0450, -0.0200, 0.1289), 0.0276),
    Capsule("ee_box_1", 7, (-0.0450, 0.0200, 0.0065), (-0.0450, 0.0200, 0.1289), 0.0276),
    Capsule("ee_box_2", 7, (-0.0150, -0.0200, 0.0065), (-0.0150, -0.0200, 0.1289), 0.0276),
    Capsule("ee_box_3", 7, (-0.0150, 0.0200, 0.0065), (-0.0150, 0.0200, 0.1289), 0.0276),
    Capsule("ee_box_4", 7, (0.0150, -0.0200, 0.0065), (0.0150, -0.0200, 0.1289), 0.0276),
    Capsule("ee_box_5", 7, (0.0150, 0.0200, 0.0065), (0.0150, 0.0200, 0.1289), 0.0276),
    Capsule("ee_box_6", 7, (0.0450, -0.0200, 0.0065), (0.0450, -0.0200, 0.1289), 0.0276),
    Capsule("ee_box_7", 7, (0.0450, 0.0200, 0.0065), (0.0450, 0.0200, 0.1289), 0.0276),
)
N_CAPSULES = len(CAPSULES)
CAPSULE_LINKS = np.array([c.link for c in CAPSULES], dtype=np.int64)
CAPSULE_RADII = np.array([c.radius for c in CAPSULES])
CAPSULE_A = np.array([c.a for c in CAPSULES])
CAPSULE_B = np.array([c.b for c in CAPSULES])

DESCRIPTION_LINKS = ("base_link", "shoulder_link", "upper_arm_link", "forearm_link",
                     "wrist_1_link", "wrist_2_link", "wrist_3_link")
"""ur_description's link names of the kit's links 0..6 (link 7, the flange, carries Ha et al.'s end-effector box)."""


def srdf_disabled_pairs() -> set[tuple[int, int]]:
    """Kit link pairs ``(a, b)``, a < b, that ur_description's ``ur5.srdf`` disables for
    self-collision (adjacent links and those its authors found can never touch)."""
    import xml.etree.ElementTree as ET
    from importlib.resources import files

    index = {name: k for k, name in enumerate(DESCRIPTION_LINKS)}
    root = ET.parse(str(files("dgmap") / "assets" / "ur5_description" / "ur5.srdf")).getroot()
    return {tuple(sorted((index[d.get("link1")], index[d.get("link2")])))
            for d in root.iter("disable_collisions")}


# The end-effector box's pairs, which the SRDF cannot know. It is fixed to wrist 3 (link 6: one
# rigid body). Against wrist 1 and wrist 2 the true box can never touch: on a 181 x 181 grid of
# (q5, q6), the only joints between them, it stays 12.2 mm from wrist 1's capsules and 4.0 mm from
# wrist 2's (``python tools/world_report.py``, section 4), and those capsules hold the meshes. The
# cover bulges past the box toward wrist 2 (9.3 mm into its capsules at worst), so checking that
# pair would reject poses the real arm takes; it is left out with wrist 1's (4.2 mm clear of the
# cover, less than some margins). Checked against links 0..3, which the true box can reach
# (43.6 mm into the forearm's capsules at worst).
_EE_UNCHECKED = {(4, 7), (5, 7), (6, 7)}


def _self_link_pairs() -> list[tuple[int, int]]:
    off = srdf_disabled_pairs() | _EE_UNCHECKED
    links = sorted(set(CAPSULE_LINKS.tolist()))
    return [(a, b) for a in links for b in links if a < b and (a, b) not in off]


SELF_LINK_PAIRS = _self_link_pairs()
"""Link pairs checked for self-collision: those the SRDF enables, and the end-effector box against 0..3."""


def _self_pairs() -> np.ndarray:
    return np.array([(i, j) for i, ci in enumerate(CAPSULES) for j, cj in enumerate(CAPSULES)
                     if i < j and (ci.link, cj.link) in SELF_LINK_PAIRS], dtype=np.int64)


SELF_PAIRS = _self_pairs()
"""(P, 2) capsule index pairs checked for self-collision (:data:`SELF_LINK_PAIRS`)."""
GROUND_CAPSULES = np.array([i for i, c in enumerate(CAPSULES) if c.link >= 2], dtype=np.int64)
"""Capsules checked against the floor (z = 0): links 2 and up. The base and shoulder stand on
it by design. (Link 2's shoulder housing lies along the shoulder axis, 0.089 m up, and stays
21-26 mm above the floor in every pose: a floor margin above 21 mm would be a permanent
collision. The world's margin is 0 and the expert's 5 mm.)"""

_UPPER_Z, _FORE_Z = 0.136, 0.016  # the first model's link offsets (observation points)

# The observation's 10 link points (Ha et al. use link centres of mass; any fixed points along
# the chain serve). Frozen here, apart from the collision model, so that refitting the capsules
# does not change what the models see: the centres of the first collision model's eight moving
# capsules (link, point in the link frame; on the flange the centre of the end-effector box), then
# the flange and the EE.
OBS_POINT_LINKS = np.array([1, 2, 3, 3, 4, 5, 6, 7, FLANGE_LINK, EE_LINK], dtype=np.int64)
OBS_POINT_OFFSETS = np.array([
    (0.0, -0.06, D1), (A2 / 2, 0.0, _UPPER_Z), (0.0, 0.0, (_FORE_Z + _UPPER_Z) / 2),
    (A3 / 2, 0.0, _FORE_Z), (0.0, 0.0, (_FORE_Z + D4) / 2), (0.0, 0.0, D5 / 2),
    (0.0, 0.0, (D6 - 0.02) / 2), EE_BOX_CENTRE,
    (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
])
OBS_POINTS = len(OBS_POINT_LINKS)
"""Observation link points: fixed points on links 1..7, the flange and the EE (10)."""


# --------------------------------------------------------------------------------------------
# URDF


def _rpy_z_to(direction: np.ndarray) -> tuple[float, float, float]:
    """Roll-pitch-yaw (URDF's fixed-axis XYZ) of a rotation taking +z to ``direction``."""
    d = direction / np.linalg.norm(direction)
    pitch = math.atan2(math.hypot(d[0], d[1]), d[2])
    yaw = math.atan2(d[1], d[0]) if abs(d[2]) < 1.0 - 1e-12 else 0.0
    # R = Rz(yaw) Ry(pitch) maps z to (cos yaw sin pitch, sin yaw sin pitch, cos pitch).
    return 0.0, pitch, yaw


def matrix_rpy(rot: np.ndarray) -> tuple[float, float, float]:
    """URDF roll-pitch-yaw (fixed-axis XYZ: R = Rz(yaw) Ry(pitch) Rx(roll)) of a rotation matrix."""
    pitch = math.asin(-max(-1.0, min(1.0, float(rot[2, 0]))))
    if abs(math.cos(pitch)) > 1e-9:
        return (math.atan2(rot[2, 1], rot[2, 2]), pitch, math.atan2(rot[1, 0], rot[0, 0]))
    return (math.atan2(-rot[1, 2], rot[1, 1]), pitch, 0.0)


def _fmt(v) -> str:
    return " ".join(f"{x:.9g}" for x in v)


def _joint_origin(k: int) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Origin of URDF joint k+1 (k = 0..5 is the DH row) in link k's frame: Tz(d) Tx(a) Rx(alpha)."""
    return (DH_A[k], 0.0, DH_D[k]), (DH_ALPHA[k], 0.0, 0.0)


def urdf_text() -> str:
    """The UR5 URDF, written from the DH table and :data:`CAPSULES` (collision and visual). Its
    root is the DH base (link ``base``): load it at a base_link pose composed with
    :data:`DH_BASE_IN_BASE_LINK` (:func:`dgmap.world.sim.dh_base_pose`)."""
    names = ["base", *(f"{n}_link" for n in JOINT_NAMES), "flange", "ee_link"]
    out = ['<?xml version="1.0"?>', "<!-- Generated by dgmap.world.ur5.urdf_text(); do not edit. -->",
           '<robot name="ur5_capsules">']
    for link in range(N_LINKS):
        out.append(f'  <link name="{names[link]}">')
        mass = LINK_MASSES[link]
        out.append(f'    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="{mass}"/>'
                   f'<inertia ixx="{0.01 * mass:.6g}" ixy="0" ixz="0" iyy="{0.01 * mass:.6g}" '
                   f'iyz="0" izz="{0.01 * mass:.6g}"/></inertial>')
        for cap in (c for c in CAPSULES if c.link == link):
            a, b = np.array(cap.a), np.array(cap.b)
            centre, length = (a + b) / 2, float(np.linalg.norm(b - a))
            rpy = _rpy_z_to(b - a) if length > 0 else (0.0, 0.0, 0.0)
            shape = f'<capsule radius="{cap.radius}" length="{length:.9g}"/>'
            origin = f'<origin xyz="{_fmt(centre)}" rpy="{_fmt(rpy)}"/>'
            out.append(f"    <collision name=\"{cap.name}\">{origin}<geometry>{shape}</geometry></collision>")
            out.append(f"    <visual name=\"{cap.name}\">{origin}<geometry>{shape}</geometry>"
                       '<material name="grey"><color rgba="0.7 0.7 0.75 1"/></material></visual>')
        out.append("  </link>")
    for k, name in enumerate(JOINT_NAMES):
        xyz, rpy = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)) if k == 0 else _joint_origin(k - 1)
        lim = JOINT_LIMITS[k]
        out.append(f'  <joint name="{name}_joint" type="revolute"><parent link="{names[k]}"/>'
                   f'<child link="{names[k + 1]}"/><origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/>'
                   f'<axis xyz="0 0 1"/><limit lower="{-lim:.9g}" upper="{lim:.9g}" '
                   f'effort="{EFFORT_LIMITS[k]}" velocity="{VELOCITY_LIMITS[k]}"/></joint>')
    xyz, rpy = _joint_origin(5)
    out.append(f'  <joint name="flange_joint" type="fixed"><parent link="{names[6]}"/>'
               f'<child link="flange"/><origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/></joint>')
    out.append('  <joint name="ee_fixed_joint" type="fixed"><parent link="flange"/><child link="ee_link"/>'
               f'<origin xyz="{_fmt(EE_IN_FLANGE[:3, 3])}" rpy="{_fmt(matrix_rpy(EE_ROTATION))}"/></joint>')
    out.append("</robot>")
    return "\n".join(out) + "\n"


def urdf_path() -> str:
    """Path of the committed URDF (``dgmap/assets/ur5.urdf``)."""
    from importlib.resources import files

    return str(files("dgmap") / "assets" / "ur5.urdf")


def check_limits(q: np.ndarray) -> np.ndarray:
    """``(...,)`` bool: configurations ``q`` ``(..., 6)`` (radians) within the joint limits."""
    return np.all(np.abs(q) <= JOINT_LIMITS, axis=-1)


def segment_states(q0: np.ndarray, actions: np.ndarray, max_joint_step: float) -> np.ndarray:
    """States after each action ``(..., T, 6)`` from ``q0`` ``(..., 6)``, with the world's clip
    (+-``max_joint_step`` radians per joint and step) and joint limits applied step by step."""
    steps = np.clip(actions, -max_joint_step, max_joint_step)
    out = np.empty_like(steps)
    q = np.broadcast_to(q0, steps[..., 0, :].shape).copy()
    for t in range(steps.shape[-2]):
        q = np.clip(q + steps[..., t, :], -JOINT_LIMITS, JOINT_LIMITS)
        out[..., t, :] = q
    return out
