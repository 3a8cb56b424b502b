"""Candidate segments, their cost, and the Wilson interval used in reports."""

import numpy as np
import pytest

from dgmap.world import kinematics, tasks, ur5
from dgmap.planner import cost
from dgmap.experiments.stats import wilson


@pytest.fixture(scope="module")
def task1():
    return next(tasks.generate_tasks(1, "easy", 1, seed=2, split="test"))


def test_segment_states_apply_the_clip_and_the_limits():
    q0 = np.zeros(6)
    q0[2] = np.pi - 0.01
    acts = np.zeros((1, 4, 6))
    acts[0, :, 0] = 1.0   # clipped to the step bound
    acts[0, :, 2] = 0.02  # the elbow stops at its limit
    states = cost.segment_states(q0, acts, 0.02)
    np.testing.assert_allclose(states[0, :, 0], [0.02, 0.04, 0.06, 0.08])
    assert states[0, -1, 2] == pytest.approx(np.pi)


def test_cost_follows_the_appendix_formula(task1):
    base, target = task1.base_poses[0], task1.target_eff_poses[0]
    q0 = task1.start_config[0]
    toward = (task1.goal_config[0] - q0) / 16
    acts = np.stack([np.broadcast_to(toward, (16, 6)), np.zeros((16, 6))])
    states = cost.segment_states(q0, acts, 1.0)
    g = cost.single_arm_cost(q0, states, acts, base, target)
    for b in range(2):
        ee = kinematics.ee_pose(states[b, -1], base)
        expected = (np.linalg.norm(acts[b, 0]) + np.linalg.norm(ee[:3] - target[:3])
                    + kinematics.rotation_distance(ee[3:], target[3:]))
        assert g[b] == pytest.approx(expected)
    assert g[0] < g[1]  # the segment that ends at the goal is cheaper


def test_cost_adds_the_penalty_once_for_a_colliding_segment(task1):
    base, target = task1.base_poses[0], task1.target_eff_poses[0]
    q = np.array(ur5.HOME)
    down = np.zeros((1, 16, 6))
    down[0, :, 1] = 0.2  # shoulder tips forwards into the floor
    states = cost.segment_states(q, down, 1.0)
    free = cost.segment_states(q, np.zeros((1, 16, 6)), 1.0)
    c_hit = cost.single_arm_cost(q, states, down, base, target)[0]
    ee = kinematics.ee_pose(states[0, -1], base)
    plain = (np.linalg.norm(down[0, 0]) + np.linalg.norm(ee[:3] - target[:3])
             + kinematics.rotation_distance(ee[3:], target[3:]))
    assert c_hit == pytest.approx(plain + cost.COLLISION_PENALTY)
    assert cost.single_arm_cost(q, free, np.zeros((1, 16, 6)), base, target)[0] < cost.COLLISION_PENALTY


def test_wilson_interval_matches_known_values():
    lo, hi = wilson(98, 100)
    assert lo == pytest.approx(0.9300, abs=1e-3) and hi == pytest.approx(0.9945, abs=1e-3)
    assert wilson(0, 10)[0] == 0.0 and wilson(10, 10)[1] == 1.0
