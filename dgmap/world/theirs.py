"""Ha et al.'s configuration recipe (``randomize_configs`` in their environment/targetEnv.py),
for the demonstrations whose goals are drawn their way (:mod:`dgmap.data.collect`).

Their generator does not solve IK to convergence: every arm is set to home, its joints are
**set** to one ``calculateInverseKinematics`` call from there (PyBullet's defaults,
``residualThreshold=1e-3``) towards a point of its upper half ball, whether or not that reaches
the point, the motors are told to hold those values, 50 physics steps run under gravity, and
the configuration is what the joints read afterwards (the target pose is then read from it).
One call from home lands in poses the kit's converged IK reaches less often (the arm folded back
over its base: docs/tasks.md, "Their generator's recipe"). This module draws one arm's
configuration that way on the real meshes (:func:`dgmap.world.ur5_mesh.mesh_urdf_path`); the
kit keeps only draws its own capsules find clear, as its generator does.
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as pb

from dgmap.world import sim, ur5

EE_LINK = 6
"""PyBullet link index of ``ee_link`` in the mesh URDF (the kit's link 7)."""
HOLD_STEPS = 50
"""Physics steps their recipe runs with the motors holding the IK result, under gravity."""


def hemisphere_point(rng: np.random.Generator, base_pose: np.ndarray) -> np.ndarray:
    """A world point of the arm's upper half ball (their ``HemisphereWorkspace``: r = 0.85
    sqrt(u), azimuth and elevation uniform), ``(3,)``."""
    r = 0.85 * math.sqrt(rng.uniform())
    az, el = 2 * math.pi * rng.uniform(), math.pi / 2 * rng.uniform()
    local = np.array([r * math.cos(el) * math.cos(az), r * math.cos(el) * math.sin(az), r * math.sin(el)])
    rot = np.array(pb.getMatrixFromQuaternion(np.asarray(base_pose[3:], float).tolist())).reshape(3, 3)
    return np.asarray(base_pose[:3], float) + rot @ local


class TheirRecipe:
    """One arm at ``base_pose`` (7,) in a PyBullet scene of its own (the real meshes, gravity on),
    drawing configurations their way. Use as a context manager."""

    def __init__(self, base_pose: np.ndarray):
        self.base_pose = np.asarray(base_pose, np.float64)
        self.scene = sim.BulletScene(self.base_pose[None], gravity=True, model="meshes")
        self.arm, self.client = self.scene.arms[0], self.scene.client

    def draw(self, rng: np.random.Generator) -> np.ndarray:
        """One configuration ``(6,)``: home, one IK call towards a random point, 50 physics
        steps holding it; not checked for limits or contact (the caller's rule)."""
        c, arm = self.client, self.arm
        self.scene.set_configs(np.asarray(ur5.HOME)[None])
        q = pb.calculateInverseKinematics(arm, EE_LINK, hemisphere_point(rng, self.base_pose).tolist(),
                                          residualThreshold=1e-3, physicsClientId=c)[:ur5.N_JOINTS]
        self.scene.set_configs(np.asarray(q)[None])
        pb.setJointMotorControlArray(arm, list(range(ur5.N_JOINTS)), pb.POSITION_CONTROL,
                                     targetPositions=list(q), physicsClientId=c)
        for _ in range(HOLD_STEPS):
            pb.stepSimulation(physicsClientId=c)
        return self.scene.joint_positions()[0]

    def close(self) -> None:
        self.scene.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
