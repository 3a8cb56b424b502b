"""The real UR5: the collision meshes of ROS ``ur_description``, the geometric truth of the kit.

The kit checks collisions on capsules (:mod:`dgmap.world.ur5`, :mod:`dgmap.world.collision`) because they are
fast; this module holds what those capsules must cover. The seven collision meshes of the UR5
(``meshes/*.stl``) and its SRDF (``ur5.srdf``, the link pairs that need no self-collision check)
are copied unchanged from ``ur_description`` (BSD; as shipped in the ``example-robot-data`` 6.0.0
wheel on the package index, ``robots/ur_description``); see ``assets/ur5_description/LICENSE``.

Frames. ``ur_description``'s ``base_link`` is the DH base turned by pi about z, and the kit's
base poses are base_link's (Ha et al.'s convention); its joint origins below are copied from its
``ur5_robot.urdf``. With that, its
``wrist_3_link`` carries the DH flange and the two chains agree to 1e-11 m for the same joint
values (``tests/test_mesh.py``). Each mesh link is fixed to one kit link (``MESH_LINKS``) by a
constant transform (:func:`mesh_to_kit`), which is how the capsule fit reads the vertices.

:func:`mesh_urdf_text` writes ``assets/ur5_description/ur5_mesh.urdf``: that chain with the real
meshes plus Ha et al.'s end-effector box (``ee_link``'s box collision of their training URDF, as a
box primitive: PyBullet checks its true shape, not the capsules that cover it). :class:`dgmap.world.sim.MeshChecker`
loads it in PyBullet as an independent reference checker.
"""

from __future__ import annotations

import math
from functools import cache
from importlib.resources import files
from pathlib import Path

import numpy as np

from dgmap.world import ur5

MESH_NAMES = ("base", "shoulder", "upperarm", "forearm", "wrist1", "wrist2", "wrist3")
"""Collision meshes, one per link of ``ur_description`` (base_link .. wrist_3_link)."""
LINK_NAMES = ur5.DESCRIPTION_LINKS
MESH_LINKS = (0, 1, 2, 3, 4, 5, 6)
"""The kit link (:mod:`dgmap.world.ur5` numbering) each mesh link moves with."""

# ur_description's ur5_robot.urdf: origin (xyz, rpy) of the joint into each link 1..6, in the
# parent link's frame; every joint turns about its child's y axis except pan and wrist 2 (z).
_JOINTS = (
    ((0.0, 0.0, 0.089159), (0.0, 0.0, 0.0), (0, 0, 1)),
    ((0.0, 0.13585, 0.0), (0.0, math.pi / 2, 0.0), (0, 1, 0)),
    ((0.0, -0.1197, 0.425), (0.0, 0.0, 0.0), (0, 1, 0)),
    ((0.0, 0.0, 0.39225), (0.0, math.pi / 2, 0.0), (0, 1, 0)),
    ((0.0, 0.093, 0.0), (0.0, 0.0, 0.0), (0, 0, 1)),
    ((0.0, 0.0, 0.09465), (0.0, 0.0, 0.0), (0, 1, 0)),
)
# The DH flange in wrist_3_link's frame: 0.0823 m along its y axis, z (the tool axis) along y.
_FLANGE_IN_WRIST3 = ((0.0, 0.0823, 0.0), (-math.pi / 2, 0.0, 0.0))
# Ha et al.'s ur5_training.urdf (real-stanford/decentralized-multiarm): joint ee_fixed_joint puts
# ee_link on wrist_3_link here, and ee_link carries a box collision of this size at this origin.
EE_IN_WRIST3 = ((0.0, 0.13, 0.0), (0.0, 0.0, math.pi / 2))
EE_BOX = ((0.02, 0.0, 0.0), (0.14, 0.12, 0.08))
"""(origin in ee_link's frame, size) of their end-effector box, as their URDF writes it."""


def asset_dir() -> Path:
    """``dgmap/assets/ur5_description``: meshes, SRDF, licence, the generated mesh URDF."""
    return Path(str(files("dgmap") / "assets" / "ur5_description"))


def mesh_urdf_path() -> str:
    """Path of the committed mesh URDF (``dgmap/assets/ur5_description/ur5_mesh.urdf``)."""
    return str(asset_dir() / "ur5_mesh.urdf")


def read_stl(path: str | Path) -> np.ndarray:
    """Triangles ``(F, 3, 3)`` (metres, the mesh's frame) of a binary or ASCII STL file."""
    data = Path(path).read_bytes()
    if len(data) >= 84:
        count = int.from_bytes(data[80:84], "little")
        if len(data) == 84 + 50 * count:
            rec = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
            return np.frombuffer(data, rec, count, 84)["v"].astype(np.float64)
    text = data.decode("ascii", errors="strict")
    if not text.lstrip().startswith("solid"):
        raise ValueError(f"{path}: neither a binary nor an ASCII STL file")
    verts = [line.split()[1:4] for line in text.splitlines() if line.strip().startswith("vertex")]
    if not verts or len(verts) % 3:
        raise ValueError(f"{path}: ASCII STL without whole triangles")
    return np.array(verts, dtype=np.float64).reshape(-1, 3, 3)


@cache
def mesh_vertices(name: str) -> np.ndarray:
    """Unique vertices ``(V, 3)`` of collision mesh ``name`` (one of :data:`MESH_NAMES`), in its
    ``ur_description`` link frame (metres)."""
    if name not in MESH_NAMES:
        raise ValueError(f"no UR5 collision mesh {name!r}; the meshes are {MESH_NAMES}")
    tri = read_stl(asset_dir() / "meshes" / f"{name}.stl")
    return np.unique(tri.reshape(-1, 3).round(9), axis=0)


# --------------------------------------------------------------------------------------------
# Frames


def _rpy_matrix(rpy) -> np.ndarray:
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _transform(xyz, rpy) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = _rpy_matrix(rpy)
    t[:3, 3] = xyz
    return t


def _axis_rotation(axis, angle: float) -> np.ndarray:
    x, y, z = axis
    c, s, v = math.cos(angle), math.sin(angle), 1 - math.cos(angle)
    t = np.eye(4)
    t[:3, :3] = [[c + x * x * v, x * y * v - z * s, x * z * v + y * s],
                 [y * x * v + z * s, c + y * y * v, y * z * v - x * s],
                 [z * x * v - y * s, z * y * v + x * s, c + z * z * v]]
    return t


def mesh_link_frames(q: np.ndarray) -> np.ndarray:
    """Frames ``(7, 4, 4)`` of ``base_link .. wrist_3_link`` in the ``base_link`` frame, for one
    configuration ``q`` ``(6,)`` (radians), by ``ur_description``'s own joint chain."""
    frames = [np.eye(4)]
    for k, (xyz, rpy, axis) in enumerate(_JOINTS):
        frames.append(frames[-1] @ _transform(xyz, rpy) @ _axis_rotation(axis, float(q[k])))
    return np.stack(frames)


def flange_frame(q: np.ndarray) -> np.ndarray:
    """``(4, 4)`` flange (tool0) of ``ur_description``'s chain in the ``base_link`` frame."""
    return mesh_link_frames(q)[6] @ _transform(*_FLANGE_IN_WRIST3)


def ee_frame(q: np.ndarray) -> np.ndarray:
    """``(4, 4)`` Ha et al.'s ``ee_link`` by their joint (:data:`EE_IN_WRIST3`), in the
    ``base_link`` frame: what the kit's EE (:data:`dgmap.world.ur5.EE_IN_FLANGE`) must equal."""
    return mesh_link_frames(q)[6] @ _transform(*EE_IN_WRIST3)


@cache
def mesh_to_kit() -> np.ndarray:
    """``(7, 4, 4)``: each mesh link's frame in its kit link's frame (:data:`MESH_LINKS`); constant
    in q because both chains turn the same joints (tested at random configurations)."""
    from dgmap.world import kinematics

    q = ur5.HOME
    kit = kinematics.link_frames(q)
    mesh = mesh_link_frames(q)
    return np.stack([np.linalg.inv(kit[k]) @ mesh[m] for m, k in enumerate(MESH_LINKS)])


def kit_frame_vertices() -> list[np.ndarray]:
    """Each mesh's vertices ``(V, 3)`` in the frame of its kit link: what the capsules must cover."""
    out = []
    for m, name in enumerate(MESH_NAMES):
        v = mesh_vertices(name)
        t = mesh_to_kit()[m]
        out.append(v @ t[:3, :3].T + t[:3, 3])
    return out


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances ``(...)`` of points ``p`` ``(..., 3)`` to the segment a-b ``(3,)`` (metres)."""
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-18), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def vertices_outside(mesh_frames: np.ndarray, segments: np.ndarray) -> dict[str, np.ndarray]:
    """Per mesh, how far each vertex lies outside the nearest capsule of its kit link (metres;
    negative: inside), for one arm: ``mesh_frames`` ``(7, 4, 4)`` the world frames of base_link ..
    wrist_3_link (from any forward kinematics), ``segments`` ``(C, 2, 3)`` the kit's capsules
    (:func:`dgmap.world.collision.arm_segments`) of the same configuration."""
    out = {}
    for m, name in enumerate(MESH_NAMES):
        world = mesh_vertices(name) @ mesh_frames[m, :3, :3].T + mesh_frames[m, :3, 3]
        out[name] = _outside(world, segments, MESH_LINKS[m])
    return out


def box_surface_points(per_edge: int = 9) -> np.ndarray:
    """``(P, 3)`` points on the surface of Ha et al.'s end-effector box, its corners among them,
    in ``ee_link``'s frame as their URDF places the box (:data:`EE_BOX`; a ``per_edge`` x
    ``per_edge`` grid on each face)."""
    origin, size = (np.array(v) for v in EE_BOX)
    g = np.linspace(-1.0, 1.0, per_edge)
    u, v = (a.ravel() for a in np.meshgrid(g, g))
    faces = []
    for axis in range(3):
        others = [k for k in range(3) if k != axis]
        for side in (-1.0, 1.0):
            p = np.empty((len(u), 3))
            p[:, axis], p[:, others[0]], p[:, others[1]] = side, u, v
            faces.append(p)
    return np.unique(np.concatenate(faces), axis=0) * size / 2 + origin


def box_outside(ee: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """How far each point of :func:`box_surface_points` lies outside the nearest capsule of the
    flange link (metres; negative: inside), for one arm: ``ee`` ``(4, 4)`` the frame of
    ``ee_link`` in the world (from any forward kinematics), ``segments`` ``(C, 2, 3)`` the kit's
    capsules."""
    return _outside(box_surface_points() @ ee[:3, :3].T + ee[:3, 3], segments, ur5.FLANGE_LINK)


def _outside(points: np.ndarray, segments: np.ndarray, link: int) -> np.ndarray:
    """Distance ``(P,)`` of world ``points`` outside the nearest capsule of kit ``link``."""
    caps = np.flatnonzero(ur5.CAPSULE_LINKS == link)
    return np.min([point_segment_distance(points, *segments[c]) - ur5.CAPSULE_RADII[c] for c in caps],
                  axis=0)


# --------------------------------------------------------------------------------------------
# The mesh URDF


def _fmt(v) -> str:
    return " ".join(f"{x:.12g}" for x in v)


def pieces(mesh: str) -> list[Path]:
    """The convex pieces of collision mesh ``mesh`` (``pieces/<mesh>_<k>.stl``, one per capsule
    of its link, written by ``tools/fit_capsules.py --write``)."""
    return sorted((asset_dir() / "pieces").glob(f"{mesh}_*.stl"))


def mesh_urdf_text() -> str:
    """The real UR5 for PyBullet: ur_description's chain, its collision meshes as the fit's pieces
    (paths relative to the URDF), the kit's joint limits and masses, and Ha et al.'s ``ee_link``
    with its box collision, transcribed from their URDF (:data:`EE_IN_WRIST3`, :data:`EE_BOX`):
    the exact box primitive, PyBullet link 6 (it moves with the kit's link 7, the flange).

    PyBullet collides a mesh on a moving body as the convex hull of its vertices, so one hull per
    link would make L-shaped links (a tube between two housings) much fatter than the real arm;
    one hull per piece follows the mesh closely, and every piece lies inside its capsule.

    Its root is ``base_link``: it loads at the base pose itself (the kit's one convention)."""
    out = ['<?xml version="1.0"?>',
           "<!-- Generated by dgmap.world.ur5_mesh.mesh_urdf_text(); do not edit. Meshes: ROS",
           "     ur_description (BSD), see LICENSE beside this file. -->",
           '<robot name="ur5_meshes">']
    for k, (link, mesh) in enumerate(zip(LINK_NAMES, MESH_NAMES)):
        mass = ur5.LINK_MASSES[k]
        out.append(f'  <link name="{link}"><inertial><origin xyz="0 0 0" rpy="0 0 0"/>'
                   f'<mass value="{mass}"/><inertia ixx="{0.01 * mass:.6g}" ixy="0" ixz="0" '
                   f'iyy="{0.01 * mass:.6g}" iyz="0" izz="{0.01 * mass:.6g}"/></inertial>'
                   + "".join(f'<collision><geometry><mesh filename="pieces/{p.name}"/></geometry>'
                             '</collision>' for p in pieces(mesh))
                   + f'<visual><geometry><mesh filename="meshes/{mesh}.stl"/></geometry></visual>'
                   '</link>')
    for k, (xyz, rpy, axis) in enumerate(_JOINTS):
        lim = ur5.JOINT_LIMITS[k]
        out.append(f'  <joint name="{ur5.JOINT_NAMES[k]}_joint" type="revolute">'
                   f'<parent link="{LINK_NAMES[k]}"/><child link="{LINK_NAMES[k + 1]}"/>'
                   f'<origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/><axis xyz="{_fmt(axis)}"/>'
                   f'<limit lower="{-lim:.12g}" upper="{lim:.12g}" effort="{ur5.EFFORT_LIMITS[k]}" '
                   f'velocity="{ur5.VELOCITY_LIMITS[k]}"/></joint>')
    (origin, size), (xyz, rpy) = EE_BOX, EE_IN_WRIST3
    box = f'<origin xyz="{_fmt(origin)}" rpy="0 0 0"/><geometry><box size="{_fmt(size)}"/></geometry>'
    out.append(f'  <link name="ee_link"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.01"/>'
               '<inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/></inertial>'
               f'<collision>{box}</collision><visual>{box}</visual></link>')
    out.append(f'  <joint name="ee_fixed_joint" type="fixed"><parent link="wrist_3_link"/>'
               f'<child link="ee_link"/><origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/></joint>')
    out.append("</robot>")
    return "\n".join(out) + "\n"
