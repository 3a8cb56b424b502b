"""The UR5 model and its forward/inverse kinematics."""

import numpy as np
import pybullet as pb
import pytest
import torch
from conftest import random_poses

from dgmap.world import collision, kinematics, sim, ur5


def test_committed_urdf_is_the_one_generated_from_the_capsule_table():
    with open(ur5.urdf_path()) as f:
        assert f.read() == ur5.urdf_text()


def test_fk_at_zero_puts_the_flange_where_the_dh_table_says():
    """In the DH base (link 0) the DH table's point; the base pose is base_link's, turned by pi."""
    frames = kinematics.link_frames(np.zeros(6))
    flange = (np.linalg.inv(frames[0]) @ frames[ur5.FLANGE_LINK])[:3, 3]
    expected = [ur5.A2 + ur5.A3, -(ur5.D4 + ur5.D6), ur5.D1 - ur5.D5]
    np.testing.assert_allclose(flange, expected, atol=1e-12)
    np.testing.assert_allclose(flange, [-0.817, -0.191, -0.005], atol=1e-3)
    np.testing.assert_allclose(frames[ur5.FLANGE_LINK, :3, 3], [0.817, 0.191, -0.005], atol=1e-3)


def test_fk_equals_pybullet_link_states_over_1000_random_configurations_and_bases(rng):
    n = 1000
    q = rng.uniform(-ur5.JOINT_LIMITS, ur5.JOINT_LIMITS, (n, 6))
    bases = random_poses(rng, n)
    frames = kinematics.link_frames(q, bases)
    client = pb.connect(pb.DIRECT)
    try:
        body = pb.loadURDF(ur5.urdf_path(), useFixedBase=True, physicsClientId=client)
        worst_pos = worst_rot = 0.0
        for k in range(n):
            dh = sim.dh_base_pose(bases[k])  # the URDF's root is the DH base
            pb.resetBasePositionAndOrientation(body, dh[:3].tolist(), dh[3:].tolist(),
                                               physicsClientId=client)
            for j in range(6):
                pb.resetJointState(body, j, q[k, j], physicsClientId=client)
            for link in range(1, ur5.N_LINKS):
                state = pb.getLinkState(body, link - 1, computeForwardKinematics=True,
                                        physicsClientId=client)
                worst_pos = max(worst_pos, np.abs(np.array(state[4]) - frames[k, link, :3, 3]).max())
                rot = np.array(pb.getMatrixFromQuaternion(state[5])).reshape(3, 3)
                worst_rot = max(worst_rot, np.abs(rot - frames[k, link, :3, :3]).max())
    finally:
        pb.disconnect(client)
    assert worst_pos < 1e-6
    assert worst_rot < 1e-6


def test_home_is_upright_and_collision_free():
    frames = kinematics.link_frames(ur5.HOME)
    shoulder, elbow = frames[2, :3, 3], frames[3, :3, 3]
    upper_arm = elbow - shoulder
    assert upper_arm[2] > 0.99 * abs(ur5.A2)  # the upper arm points straight up
    assert frames[ur5.EE_LINK, 2, 3] > 0.2  # the tool is well off the floor
    segs = collision.arm_segments(ur5.HOME, kinematics.IDENTITY_POSE)
    self_d, ground_d, _ = collision.state_distances(segs[None])
    assert self_d[0] > 0.0 and ground_d[0] > 0.0
    with sim.PyBulletChecker(kinematics.IDENTITY_POSE[None]) as checker:
        assert not checker.in_collision(ur5.HOME[None])


def test_torch_fk_equals_numpy_fk(rng):
    q = rng.uniform(-3, 3, (4, 5, 6))
    bases = random_poses(rng, 4)[:, None]
    ours = kinematics.link_frames(q, bases)
    theirs = kinematics.link_frames(torch.tensor(q), torch.tensor(bases)).numpy()
    np.testing.assert_allclose(theirs, ours, atol=1e-12)
    ee = kinematics.ee_pose(torch.tensor(q), torch.tensor(bases)).numpy()
    np.testing.assert_allclose(ee, kinematics.ee_pose(q, bases), atol=1e-12)


def test_compiled_capsule_fk_equals_the_numpy_reference(rng):
    q = rng.uniform(-3, 3, (7, 3, 6))
    bases = random_poses(rng, 7)[:, None]
    np.testing.assert_allclose(collision.arm_segments(q, bases),
                               kinematics.capsule_segments(kinematics.link_frames(q, bases)),
                               atol=1e-12)


def test_fk_keeps_any_leading_batch_shape(rng):
    q = rng.uniform(-3, 3, (2, 3, 4, 6))
    assert kinematics.link_frames(q).shape == (2, 3, 4, ur5.N_LINKS, 4, 4)
    assert kinematics.ee_pose(q).shape == (2, 3, 4, 7)
    assert kinematics.link_points(kinematics.link_frames(q)).shape == (2, 3, 4, ur5.OBS_POINTS, 3)
    assert kinematics.capsule_segments(kinematics.link_frames(q)).shape == (2, 3, 4, ur5.N_CAPSULES, 2, 3)


def test_quaternions_round_trip_with_canonical_sign(rng):
    quat = rng.normal(size=(500, 4))
    quat /= np.linalg.norm(quat, axis=-1, keepdims=True)
    back = kinematics.matrix_to_quat(kinematics.quat_to_matrix(quat))
    assert np.all(back[:, 3] >= 0)
    np.testing.assert_allclose(back, kinematics.canonical_quat(quat), atol=1e-10)
    np.testing.assert_allclose(kinematics.rotation_distance(quat, -quat), 0.0, atol=1e-6)


def test_position_ik_reaches_sampled_targets(rng):
    # Targets that are reachable by construction: FK of random configurations near home.
    q_true = ur5.HOME + rng.uniform(-1.0, 1.0, (200, 6))
    bases = random_poses(rng, 200)
    target = kinematics.ee_pose(q_true, bases)[:, :3]
    q, ok = kinematics.solve_ik(target, bases)
    assert ok.mean() > 0.95
    reached = kinematics.ee_pose(q, bases)[:, :3]
    assert np.linalg.norm(reached - target, axis=-1)[ok].max() < 1e-4


def test_full_pose_ik_reaches_position_and_orientation(rng):
    q_true = ur5.HOME + rng.uniform(-0.5, 0.5, (100, 6))
    bases = random_poses(rng, 100)
    target = kinematics.ee_pose(q_true, bases)
    q, ok = kinematics.solve_ik(target[:, :3], bases, target_quat=target[:, 3:], iters=400)
    assert ok.mean() > 0.9
    got = kinematics.ee_pose(q[ok], bases[ok])
    assert np.linalg.norm(got[:, :3] - target[ok, :3], axis=-1).max() < 1e-4
    assert kinematics.rotation_distance(got[:, 3:], target[ok, 3:]).max() < 2e-3


def test_full_pose_ik_never_calls_a_half_turn_converged(rng):
    """The small-angle rotation error 0.5 sum(r_i x t_i) is sin(angle) times the axis: zero at a
    half turn as at none. Seeded at a configuration whose EE is at the target position but turned
    by 180 degrees, IK once stopped at once and said converged (pick-and-place grasps with the
    tool tilted 55 degrees from top-down came from it)."""
    q0 = ur5.HOME + rng.uniform(-0.5, 0.5, (40, 6))
    bases = random_poses(rng, 40)
    pose = kinematics.ee_pose(q0, bases)
    axes = rng.normal(size=(40, 3))
    axes /= np.linalg.norm(axes, axis=-1, keepdims=True)
    half_turn = np.concatenate([axes, np.zeros((40, 1))], -1)          # (axis, w = 0): 180 degrees
    target = kinematics.canonical_quat(kinematics.compose_poses(
        np.concatenate([np.zeros((40, 3)), pose[:, 3:]], -1),
        np.concatenate([np.zeros((40, 3)), half_turn], -1))[:, 3:])
    q, ok = kinematics.solve_ik(pose[:, :3], bases, q0=q0, target_quat=target, iters=400)
    got = kinematics.ee_pose(q, bases)
    assert np.all(kinematics.rotation_distance(got[ok, 3:], target[ok]) < 2e-3)
    assert not np.any(ok & (kinematics.rotation_distance(got[:, 3:], target) > 1.0))


@pytest.mark.parametrize("bad", [np.zeros(5), np.zeros((3, 7))])
def test_capsule_fk_rejects_wrong_joint_counts(bad):
    with pytest.raises(ValueError, match=r"q \(\.\.\., 6\)"):
        collision.arm_segments(bad, kinematics.IDENTITY_POSE)
