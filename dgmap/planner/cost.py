"""The cost of a candidate segment, and the states it reaches.

The cost of a candidate segment (the paper's appendix, per arm)::

    g = ||dq(t)||                       magnitude of the segment's first action
      + d_pos(FK(q(t + T_p)), goal)     position residual at the END of the segment (metres)
      + d_rot(FK(q(t + T_p)), goal)     orientation residual there (radians)
      + 10 if the segment collides      (here: with the arm itself or the floor)

predicted by forward kinematics from the current state; the released code scored residuals at
the current state, which makes them the same for every candidate.
"""

from __future__ import annotations

import numpy as np

from dgmap.world import collision, kinematics
from dgmap.world.ur5 import segment_states  # noqa: F401  (the planner's name for it)

COLLISION_PENALTY = 10.0


def unary_cost(states: np.ndarray, actions: np.ndarray, base_pose: np.ndarray,
               target: np.ndarray) -> np.ndarray:
    """The collision-free part of the cost ``(B,)`` of B segments of one arm (states and actions
    ``(B, T, 6)``): first action's size + position and orientation residuals at the end."""
    ee = kinematics.ee_pose(states[:, -1], base_pose)
    pos = np.linalg.norm(ee[:, :3] - target[:3], axis=-1)
    rot = kinematics.rotation_distance(ee[:, 3:], target[3:])
    return np.linalg.norm(actions[:, 0], axis=-1) + pos + rot


def single_arm_cost(q0: np.ndarray, states: np.ndarray, actions: np.ndarray,
                    base_pose: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Cost ``(B,)`` of B candidate segments of one arm alone, from its current joint values
    ``q0`` (6,): the unary cost plus the penalty for segments that hit the arm itself or the
    floor, at a state or on the way (continuous checking)."""
    checker = collision.PairwiseChecker(np.asarray(q0)[None], np.asarray(base_pose)[None],
                                        states.shape[1])
    checker.add_plans(0, states)
    hits = np.array([checker.solo(0, b) is not None for b in range(len(states))])
    return unary_cost(states, actions, base_pose, target) + COLLISION_PENALTY * hits


