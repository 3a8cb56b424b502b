"""The observation's quaternion sign conventions: continuity near the tasks' poses, the legacy
convention, and re-signing between them."""

import numpy as np
import pytest
import torch

from dgmap.world import kinematics, observation, tasks, ur5
from conftest import random_base_poses

QUATS = (observation.EE_QUAT, observation.TARGET_QUAT, observation.BASE_QUAT)


def _pair(d, bases, convention):
    """all_frames of every arm at HOME + d and at HOME - d (1e-3 rad apart where |d| = 5e-4),
    each arm's target its EE pose there."""
    out = []
    for sign in (1, -1):
        q = np.tile(ur5.HOME + sign * d, (len(bases), 1))
        out.append(observation.all_frames(q, bases, kinematics.ee_pose(q, bases), q, "goal",
                                          convention))
    return out


@pytest.mark.parametrize("joint", range(6))
def test_poses_1e3_rad_apart_around_home_give_nearby_observations(joint, rng):
    bases = random_base_poses(rng, 3)
    d = np.zeros(6)
    d[joint] = 5e-4
    a, b = _pair(d, bases, observation.CONVENTION)
    assert np.abs(a - b).max() < 1e-2  # own frames and neighbours seen from every base
    a, b = _pair(d, bases, observation.LEGACY_CONVENTION)
    assert np.abs(a - b).max() > 1.0  # w >= 0 flips the tool-down quaternions (w = 0 at home)


def test_no_task_target_lies_near_the_home_hemisphere_boundary():
    made = [t for n in (3, 6) for t in tasks.generate_tasks(n, "hard", 2, seed=0)]
    f = np.concatenate([observation.all_frames(t.goal_config, t.base_poses, t.target_eff_poses)
                        .reshape(-1, 57) for t in made])
    ref = kinematics.quat_multiply(f[:, observation.BASE_QUAT], observation.HOME_EE_QUAT)
    for s in (observation.EE_QUAT, observation.TARGET_QUAT):
        assert np.all((f[:, s] * ref).sum(-1) > 0.1)  # w >= 0 has ~20% of them within 0.1


def _frames(rng, convention, n=4, states=20):
    bases = random_base_poses(rng, n)
    targets = kinematics.ee_pose(ur5.HOME + rng.normal(0, 0.5, (n, 6)), bases)
    q = ur5.HOME + rng.normal(0, 0.8, (states, n, 6))
    return np.stack([observation.all_frames(s, bases, targets, s, "goal", convention) for s in q])


def test_the_legacy_convention_is_selectable_and_both_re_sign_into_each_other():
    new = _frames(np.random.default_rng(7), observation.CONVENTION)
    old = _frames(np.random.default_rng(7), observation.LEGACY_CONVENTION)  # the same states
    for s in QUATS:
        assert np.all(old[..., s.stop - 1] >= 0)  # w >= 0 everywhere
    assert np.all(new[..., observation.BASE_QUAT.stop - 1] >= 0)  # bases: w >= 0 in both
    np.testing.assert_array_equal(observation.to_convention(new, "goal", "w-positive"), old)
    np.testing.assert_array_equal(observation.to_convention(old, "goal"), new)
    np.testing.assert_array_equal(observation.to_convention(new, "goal"), new)  # idempotent
    keep = np.ones(63, dtype=bool)
    for s in QUATS:
        keep[s] = False
    np.testing.assert_array_equal(new[..., keep], old[..., keep])  # only signs differ
    for s in QUATS:
        np.testing.assert_allclose(np.abs(new[..., s]), np.abs(old[..., s]))


def test_every_builder_takes_the_convention(rng):
    bases = random_base_poses(rng, 2)
    q = ur5.HOME + rng.normal(0, 0.3, (2, 6))
    targets = kinematics.ee_pose(q, bases)
    for conv in observation.QUAT_CONVENTIONS:
        allf = observation.all_frames(q, bases, targets, q, "goal", conv)
        for r in range(2):
            for i in range(2):
                one = observation.arm_observation(q[i], bases[i], targets[i], bases[r], q[i], "goal",
                                                  conv)
                np.testing.assert_allclose(allf[r, i], one, atol=1e-12)
        single = observation.arm_observation(q[0], bases[0], targets[0], layout="paper", convention=conv)
        np.testing.assert_allclose(single, allf[0, 0, :57], atol=1e-12)
    with pytest.raises(ValueError, match="unknown quaternion convention 'xyzw'"):
        observation.arm_observation(q[0], bases[0], targets[0], convention="xyzw")


def test_re_signing_keeps_backend_dtype_and_shape(rng):
    obs = _frames(rng, observation.LEGACY_CONVENTION)[:, 0, :2].reshape(20, 126).astype(np.float32)
    out = observation.to_convention(obs, "goal")
    assert out.dtype == np.float32 and out.shape == obs.shape
    t = observation.to_convention(torch.from_numpy(obs), "goal")
    assert t.dtype == torch.float32
    np.testing.assert_array_equal(t.numpy(), out)
    with pytest.raises(ValueError, match="width 100"):
        observation.to_convention(np.zeros((2, 100)), "goal")
