"""The pick-and-place scene's assets, written by the kit itself: a parallel-jaw gripper, the tote
and primitive stand-ins for the seven YCB objects of Ha et al.'s demo.

Nothing is downloaded: every URDF is generated from the numbers below into a folder
(:func:`write_assets`), so the geometry that the grasps are computed from is the geometry that
PyBullet simulates.

**The gripper lies inside the end-effector box.** The benchmark's arm carries Ha et al.'s
end-effector box on its flange (0.12 x 0.08 x 0.14 m, to 0.1377 m past the flange:
:data:`dgmap.world.ur5.EE_BOX_SIZE`, held by the capsules of :data:`dgmap.world.ur5.CAPSULES`);
every arm-arm and arm-floor check uses it, as in Ha et al.'s demo, whose Robotiq 2F-85 hangs at
the flange where their training arm has the box. A gripper inside it keeps those checks
conservative without a collision model of its own: a palm cylinder and two finger plates whose
every corner, fully open, lies within the box (``tests/test_pickplace.py`` checks the corners).
The fingers close along the box's 0.12 m side and open to :data:`MAX_OPENING` (0.104 m), so the
stand-ins take their YCB counterparts' extents where they are grasped. The grasp point sits
1 cm inside the fingertips, :data:`GRASP_PAST_EE` past the EE point (``ee_link``): every planner
target is for the EE, never for the fingers.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from dgmap.world import ur5

# The gripper, in the flange frame (z along the tool axis, fingers closing along x).
PALM_RADIUS = 0.032
PALM_LENGTH = 0.045
FINGER_HALF = (0.003, 0.005, 0.022)
"""Half extents of a finger plate (x: thickness, y: width, z: length)."""
FINGER_TIP = 0.13
"""Metres from the flange to the fingertips: 7.7 mm inside the end of the end-effector box."""
MAX_OPENING = 0.104
"""Gap between the fingers' inner faces, fully open (each outer face then 0.058 m from the axis,
2 mm inside the box's faces at +-0.06)."""
GRASP_FROM_FLANGE = FINGER_TIP - 0.01
"""The grasp point: between the fingers, 1 cm above their tips."""
GRASP_PAST_EE = GRASP_FROM_FLANGE - ur5.EE_OFFSET
"""Metres from the EE point (Ha et al.'s ``ee_link``, 0.0477 past the flange) to the grasp point,
along the tool axis (0.0723)."""
LOWEST_GRASP = max(c.b[2] + c.radius for c in ur5.CAPSULES if c.link == ur5.FLANGE_LINK) \
    - GRASP_FROM_FLANGE + 0.005
"""Metres: the lowest height of a top-down grasp point, where the capsules that cover the
end-effector box (they reach 19 mm past its end) stay 5 mm above the floor (0.042)."""
CLEARANCE = 0.004
"""Metres of free gap beside each finger when the gripper opens around an object."""

# The tote: Ha et al.'s is about 0.665 x 0.725 x 0.11 m (their ToteA mesh scaled 1.7 x 1.4 x 0.6).
TOTE_SIZE = (0.665, 0.725, 0.11)
TOTE_WALL = 0.01


@dataclass(frozen=True)
class ObjectSpec:
    """A primitive stand-in: a ``box`` of ``size`` (x, y, z) or a ``cylinder`` of ``size``
    (diameter, diameter, height), with an optional cap (a cylinder of ``cap`` = (diameter,
    height) on top, where such an object is grasped)."""

    name: str
    shape: str
    size: tuple[float, float, float]
    mass: float
    ycb: tuple[float, float, float]
    """The YCB object's extents (x, y, z) in metres, from the meshes of Ha et al.'s demo."""
    cap: tuple[float, float] | None = None
    note: str = ""

    @property
    def height(self) -> float:
        return self.size[2] + (self.cap[1] if self.cap else 0.0)

    def parts(self, centre_of_mass: bool = False) -> list[tuple[str, tuple, float]]:
        """(shape, size, centre height) of each primitive: from the bottom, or from the centre of
        mass (half the height up: the pose PyBullet reports)."""
        below = self.height / 2 if centre_of_mass else 0.0
        parts = [(self.shape, self.size, self.size[2] / 2 - below)]
        if self.cap:
            d, h = self.cap
            parts.append(("cylinder", (d, d, h), self.size[2] + h / 2 - below))
        return parts


OBJECTS: dict[str, ObjectSpec] = {o.name: o for o in (
    ObjectSpec("bleach_cleanser", "box", (0.102, 0.068, 0.220), 0.6, (0.102, 0.068, 0.251),
               cap=(0.032, 0.031), note="grasped by its cap"),
    ObjectSpec("cube", "box", (0.050, 0.050, 0.050), 0.2, (0.050, 0.050, 0.050)),
    ObjectSpec("mustard_bottle", "box", (0.097, 0.067, 0.165), 0.5, (0.097, 0.067, 0.191),
               cap=(0.030, 0.026), note="grasped by its cap"),
    ObjectSpec("potted_meat_can", "box", (0.102, 0.060, 0.084), 0.35, (0.102, 0.060, 0.084)),
    ObjectSpec("power_drill", "box", (0.184, 0.057, 0.187), 0.9, (0.184, 0.057, 0.187),
               note="a box of its extents"),
    ObjectSpec("sugar_box", "box", (0.049, 0.094, 0.176), 0.5, (0.049, 0.094, 0.176)),
    ObjectSpec("tomato_soup_can", "cylinder", (0.068, 0.068, 0.102), 0.35, (0.068, 0.068, 0.102)),
)}


def _inertia(mass: float, size) -> str:
    x, y, z = size
    return (f'<inertia ixx="{mass * (y * y + z * z) / 12:.6g}" iyy="{mass * (x * x + z * z) / 12:.6g}" '
            f'izz="{mass * (x * x + y * y) / 12:.6g}" ixy="0" ixz="0" iyz="0"/>')


def _geometry(shape: str, size) -> str:
    if shape == "box":
        return f'<box size="{size[0]:.6g} {size[1]:.6g} {size[2]:.6g}"/>'
    return f'<cylinder radius="{size[0] / 2:.6g}" length="{size[2]:.6g}"/>'


def _shape(kind: str, shape: str, size, z: float, rgba: str = "") -> str:
    material = f'<material name="m"><color rgba="{rgba}"/></material>' if rgba and kind == "visual" else ""
    return (f'<{kind}><origin xyz="0 0 {z:.6g}"/><geometry>{_geometry(shape, size)}</geometry>'
            f'{material}</{kind}>')


def object_urdf(spec: ObjectSpec, rgba: str = "0.8 0.5 0.2 1") -> str:
    """The stand-in's URDF: its base frame at the bottom centre, z up."""
    body = "".join(_shape(k, s, sz, z, rgba) for s, sz, z in spec.parts() for k in ("visual", "collision"))
    return (f'<?xml version="1.0"?><robot name="{spec.name}"><link name="base">'
            f'<contact><lateral_friction value="1.0"/></contact>'
            f'<inertial><origin xyz="0 0 {spec.height / 2:.6g}"/><mass value="{spec.mass}"/>'
            f'{_inertia(spec.mass, (*spec.size[:2], spec.height))}</inertial>{body}</link></robot>')


def tote_boxes() -> list[tuple[tuple, tuple]]:
    """(size, centre) of the tote's five boxes, a floor and four walls, in its base frame (the
    bottom centre)."""
    x, y, z = TOTE_SIZE
    w = TOTE_WALL
    return [((x, y, w), (0, 0, w / 2)),
            ((w, y, z), (x / 2 - w / 2, 0, z / 2)), ((w, y, z), (-x / 2 + w / 2, 0, z / 2)),
            ((x, w, z), (0, y / 2 - w / 2, z / 2)), ((x, w, z), (0, -y / 2 + w / 2, z / 2))]


def tote_urdf() -> str:
    """A static open box: a floor and four walls, its base frame at the bottom centre."""
    boxes = tote_boxes()
    body = "".join(
        f'<{k}><origin xyz="{c[0]:.6g} {c[1]:.6g} {c[2]:.6g}"/><geometry>'
        f'<box size="{s[0]:.6g} {s[1]:.6g} {s[2]:.6g}"/></geometry>'
        + ('<material name="tote"><color rgba="0.3 0.4 0.9 1"/></material>' if k == "visual" else "")
        + f'</{k}>' for s, c in boxes for k in ("visual", "collision"))
    return (f'<?xml version="1.0"?><robot name="tote"><link name="base"><inertial><mass value="0"/>'
            f'<inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/></inertial>{body}</link></robot>')


def finger_x(opening: float) -> float:
    """The centre of a finger plate along x for a gap ``opening`` between the inner faces."""
    return opening / 2 + FINGER_HALF[0]


def gripper_urdf() -> str:
    """The gripper: a palm cylinder on the flange and two prismatic finger plates (joint value:
    the gap between the inner faces over two, 0 closed .. MAX_OPENING / 2 open). Its base frame
    is the flange frame."""
    hx, hy, hz = FINGER_HALF
    finger_z = FINGER_TIP - hz
    fingers = ""
    for k, sign in enumerate((1, -1)):
        fingers += (
            f'<link name="finger{k}"><inertial><mass value="0.02"/>'
            f'<inertia ixx="1e-6" iyy="1e-6" izz="1e-6" ixy="0" ixz="0" iyz="0"/></inertial>'
            + "".join(f'<{t}><origin xyz="{sign * hx:.6g} 0 0"/><geometry><box size="{2 * hx:.6g} '
                      f'{2 * hy:.6g} {2 * hz:.6g}"/></geometry>'
                      + ('<material name="f"><color rgba="0.2 0.2 0.2 1"/></material>' if t == "visual" else "")
                      + f'</{t}>' for t in ("visual", "collision"))
            + f'</link><joint name="finger{k}_joint" type="prismatic"><parent link="palm"/>'
            f'<child link="finger{k}"/><origin xyz="0 0 {finger_z:.6g}"/>'
            f'<axis xyz="{sign} 0 0"/><limit lower="0" upper="{MAX_OPENING / 2:.6g}" effort="50" velocity="0.2"/>'
            f'</joint>')
    palm = "".join(f'<{t}><origin xyz="0 0 {PALM_LENGTH / 2:.6g}"/><geometry><cylinder radius="{PALM_RADIUS}" '
                   f'length="{PALM_LENGTH}"/></geometry>'
                   + ('<material name="p"><color rgba="0.5 0.5 0.5 1"/></material>' if t == "visual" else "")
                   + f'</{t}>' for t in ("visual", "collision"))
    return (f'<?xml version="1.0"?><robot name="gripper"><link name="palm"><inertial><mass value="0"/>'
            f'<inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/></inertial>{palm}</link>'
            f'{fingers}</robot>')


def gripper_corners(opening: float = MAX_OPENING):
    """Every corner of the gripper's parts in the flange frame at gap ``opening``, ``(K, 3)``:
    the palm's rim (sampled) and both fingers' eight corners."""
    import numpy as np

    angles = np.linspace(0, 2 * np.pi, 32, endpoint=False)
    rim = np.stack([PALM_RADIUS * np.cos(angles), PALM_RADIUS * np.sin(angles)], -1)
    palm = np.concatenate([np.c_[rim, np.full(32, z)] for z in (0.0, PALM_LENGTH)])
    hx, hy, hz = FINGER_HALF
    fingers = []
    for sign in (1, -1):
        cx, cz = sign * finger_x(opening), FINGER_TIP - hz
        fingers += [(cx + a * hx, b * hy, cz + c * hz) for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)]
    return np.concatenate([palm, np.array(fingers)])


def write_assets(folder: str | Path) -> dict[str, Path]:
    """Write every URDF into ``folder`` (atomically, idempotent); ``{name: path}`` with the
    names ``gripper``, ``tote`` and each of :data:`OBJECTS`."""
    import os

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    texts = {"gripper": gripper_urdf(), "tote": tote_urdf()}
    texts |= {name: object_urdf(spec) for name, spec in OBJECTS.items()}
    paths = {}
    for name, text in texts.items():
        path = folder / f"{name}.urdf"
        if not path.exists() or path.read_text() != text:
            # a name of this process's own: two workers writing the same folder at once each
            # replace the file with their own complete copy (a shared name raced: one worker's
            # replace took the other's temporary file away)
            tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
            tmp.write_text(text)
            os.replace(tmp, path)
        paths[name] = path
    return paths
