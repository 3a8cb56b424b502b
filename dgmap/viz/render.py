"""Pictures of the real arms: the mesh world rendered headless by PyBullet's TinyRenderer (CPU).

Every other figure of the kit is a stick figure or a recording of capsules; these frames show the
scene a reader would see: the UR5's ``ur_description`` meshes, each arm in its colour of the
plots and recordings, Ha et al.'s end-effector box, the floor, the targets as small spheres, and
any extra bodies (the pick-and-place tote and objects). A 640 x 480 frame of two arms takes a
few tenths of a second on one core.

The meshes' STL files carry zero facet normals, so PyBullet shades them black whatever their
colour; the renderer makes its own visual bodies from the triangles with each face's normal and
places them at the links' frames of ``ur_description``'s chain (:mod:`dgmap.world.ur5_mesh`).

    frame = render.frame(task.base_poses, q, targets=task.target_eff_poses)   # (H, W, 3) uint8
    render.show_frames([frame_a, frame_b], ["start", "end"])
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np
import pybullet as pb

from dgmap.viz.plots import arm_colour
from dgmap.world import kinematics, sim, ur5_mesh

FLOOR_RGBA = (0.88, 0.88, 0.86, 1.0)
TARGET_RADIUS = 0.025


@cache
def _mesh(name: str) -> tuple[list, list, list]:
    """Vertices, indices and normals of collision mesh ``name``, three vertices per face, each
    with the face's normal (the STL's own normals are zero)."""
    tri = ur5_mesh.read_stl(ur5_mesh.asset_dir() / "meshes" / f"{name}.stl")
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    return (tri.reshape(-1, 3).tolist(), list(range(3 * len(tri))), np.repeat(n, 3, axis=0).tolist())


def _camera(base_poses: np.ndarray, reach: float = 0.85) -> tuple[list, float]:
    """A look-at point over the middle of the bases and a distance that holds every arm's reach."""
    xy = np.asarray(base_poses)[:, :2]
    centre = xy.mean(0)
    spread = float(np.max(np.linalg.norm(xy - centre, axis=1))) + reach
    return [float(centre[0]), float(centre[1]), 0.2], 1.8 * spread


def _image(client: int, target: list, distance: float, yaw: float, pitch: float,
           width: int, height: int) -> np.ndarray:
    view = pb.computeViewMatrixFromYawPitchRoll(target, distance, yaw, pitch, 0.0, 2,
                                                physicsClientId=client)
    proj = pb.computeProjectionMatrixFOV(40.0, width / height, 0.05, 30.0, physicsClientId=client)
    _, _, rgba, _, _ = pb.getCameraImage(width, height, view, proj, renderer=pb.ER_TINY_RENDERER,
                                         lightDirection=[0.4, -0.6, 1.0], shadow=0,
                                         physicsClientId=client)
    return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[..., :3]


class Renderer(sim.DirectClient):
    """A scene of arms at ``base_poses`` (Ha et al.'s ``base_link`` poses) kept open to render
    many configurations (a filmstrip, an episode) without rebuilding it. ``client`` is the
    PyBullet client: put more visual bodies into it (the pick-and-place tote and objects)."""

    def __init__(self, base_poses: np.ndarray, targets: np.ndarray | None = None,
                 width: int = 640, height: int = 480, yaw: float = 35.0, pitch: float = -42.0,
                 look_at=None, distance: float | None = None):
        self.base = kinematics.pose_to_matrix(np.asarray(base_poses, dtype=np.float64))
        self.client = c = pb.connect(pb.DIRECT)
        floor = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[20, 20, 0.005], rgbaColor=FLOOR_RGBA,
                                     physicsClientId=c)
        pb.createMultiBody(0, baseVisualShapeIndex=floor, basePosition=[0, 0, -0.005], physicsClientId=c)
        (box_origin, box_size) = ur5_mesh.EE_BOX
        self._box = np.eye(4)
        self._box[:3, 3] = box_origin
        self.bodies = []   # per arm: one body per mesh link, then the end-effector box
        for i in range(len(self.base)):
            rgba = [*arm_colour(i).tolist(), 1.0]
            shapes = [pb.createVisualShape(pb.GEOM_MESH, vertices=v, indices=k, normals=nrm, rgbaColor=rgba,
                                           physicsClientId=c)
                      for v, k, nrm in map(_mesh, ur5_mesh.MESH_NAMES)]
            shapes.append(pb.createVisualShape(pb.GEOM_BOX, halfExtents=[x / 2 for x in box_size],
                                               rgbaColor=[0.25, 0.25, 0.25, 1.0], physicsClientId=c))
            self.bodies.append([pb.createMultiBody(0, baseVisualShapeIndex=s, physicsClientId=c) for s in shapes])
        self.target_bodies = []
        for i, t in enumerate([] if targets is None else np.asarray(targets)):
            shape = pb.createVisualShape(pb.GEOM_SPHERE, radius=TARGET_RADIUS,
                                         rgbaColor=[*arm_colour(i).tolist(), 1.0], physicsClientId=c)
            self.target_bodies.append(pb.createMultiBody(0, baseVisualShapeIndex=shape,
                                                         basePosition=t[:3].tolist(), physicsClientId=c))
        auto_target, auto_distance = _camera(base_poses)
        self.look_at = list(look_at) if look_at is not None else auto_target
        self.distance = distance or auto_distance
        self.width, self.height, self.yaw, self.pitch = width, height, yaw, pitch

    def pose(self, q: np.ndarray) -> None:
        """Put the arms' meshes at configurations ``q`` ``(N, 6)``."""
        q = np.asarray(q, dtype=np.float64)
        if q.shape != (len(self.base), 6):
            raise ValueError(f"configurations of shape {q.shape}: expected ({len(self.base)}, 6)")
        for base, qa, bodies in zip(self.base, q, self.bodies):
            links = base @ ur5_mesh.mesh_link_frames(qa)
            frames = [*links, base @ ur5_mesh.ee_frame(qa) @ self._box]
            for body, pose in zip(bodies, kinematics.matrix_to_pose(np.stack(frames))):
                pb.resetBasePositionAndOrientation(body, pose[:3].tolist(), pose[3:].tolist(),
                                                   physicsClientId=self.client)

    def place_targets(self, targets: np.ndarray) -> None:
        """Move the target spheres to ``targets`` ``(N, 7)`` (a moving target's frame)."""
        for body, t in zip(self.target_bodies, np.asarray(targets)):
            pb.resetBasePositionAndOrientation(body, t[:3].tolist(), [0, 0, 0, 1], physicsClientId=self.client)

    def frame(self, q: np.ndarray) -> np.ndarray:
        """``(height, width, 3)`` uint8: the arms at configurations ``q`` ``(N, 6)``."""
        self.pose(q)
        return _image(self.client, self.look_at, self.distance, self.yaw, self.pitch,
                      self.width, self.height)


def frame(base_poses: np.ndarray, q: np.ndarray, targets: np.ndarray | None = None, **view) -> np.ndarray:
    """One rendered frame of the arms at ``base_poses`` in configurations ``q`` (see :class:`Renderer`)."""
    with Renderer(base_poses, targets, **view) as r:
        return r.frame(q)


def filmstrip(base_poses: np.ndarray, trajectory: np.ndarray, count: int = 4,
              targets: np.ndarray | None = None, **view) -> tuple[list[np.ndarray], list[int]]:
    """``count`` frames of a trajectory ``(T + 1, N, 6)`` evenly spaced from its first state to
    its last, and their step indices. ``targets``: ``(N, 7)``, or ``(T + 1, N, 7)`` for a moving
    target (each frame shows the targets of its step)."""
    trajectory = np.asarray(trajectory)
    steps = sorted({int(round(s)) for s in np.linspace(0, len(trajectory) - 1, count)})
    moving = targets is not None and np.ndim(targets) == 3
    with Renderer(base_poses, targets[0] if moving else targets, **view) as r:
        frames = []
        for s in steps:
            if moving:
                r.place_targets(targets[s])
            frames.append(r.frame(trajectory[s]))
        return frames, steps


def show_frames(frames: list[np.ndarray], titles: list[str] | None = None, width: float = 4.0):
    """The frames side by side in one matplotlib figure (returned)."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(frames), figsize=(width * len(frames), width * 0.75), squeeze=False)
    for k, (ax, img) in enumerate(zip(axes[0], frames)):
        ax.imshow(img)
        ax.set_axis_off()
        if titles:
            ax.set_title(titles[k], fontsize=10)
    fig.tight_layout()
    return fig


def plan_states(cands, plan: tuple[int, ...], step: int) -> np.ndarray:
    """``(N, 6)``: each arm's state after ``step + 1`` actions of its plan in ``plan`` (a
    search node's choice over the candidates ``cands``), where a conflict found at ``step``
    touches."""
    return np.stack([cands.states[i][b, min(step, cands.horizon - 1)] for i, b in enumerate(plan)])


def trajectory_frames(trajectory_file: str | Path, count: int = 2, **view) -> tuple[list[np.ndarray], list[int]]:
    """:func:`filmstrip` of a benchmark episode's ``trajectories/<task>.npz``."""
    z = np.load(trajectory_file)
    return filmstrip(z["base_poses"], z["trajectory"], count, targets=z["targets"], **view)
