"""The multi-arm world: dynamics, criteria, observations."""

import numpy as np
import pytest

from dgmap.world import kinematics, observation, tasks, ur5
from dgmap.world.env import SUBSTEPS, World, WorldConfig
from conftest import two_mm_start


@pytest.fixture(scope="module")
def task3():
    return next(tasks.generate_tasks(3, "hard", 1, seed=11))


def _face_to_face(distance=1.3):
    """Two arms facing each other; leaning both forwards makes them touch."""
    base = np.array([[0, 0, 0, 0, 0, 0, 1.0], [-distance, 0, 0, 0, 0, 1.0, 0.0]])
    start = np.stack([ur5.HOME, ur5.HOME])
    goal = start.copy()
    goal[:, 0] += 1.0  # somewhere else, so that no step succeeds
    target = kinematics.ee_pose(goal, base)
    return tasks.Task("face", base, start, goal, target, tasks.difficulty(base[:, :2]))


def test_kinematic_step_moves_by_the_clipped_delta(task3):
    with World(task3) as world:
        step = world.config.max_joint_step
        delta = np.zeros((3, 6))
        delta[0, 0], delta[1, 1], delta[2, 2] = 1.0, -0.5 * step, -1.0
        q0 = world.q.copy()
        result = world.step(delta)
        expected = np.clip(delta, -step, step)
        np.testing.assert_allclose(result.executed, expected, atol=1e-12)
        np.testing.assert_allclose(world.q, q0 + expected, atol=1e-12)
        assert world.trajectory.shape == (2, 3, 6)
        np.testing.assert_allclose(world.scene.joint_positions(), world.q, atol=1e-12)


def test_joint_limits_bound_the_state(task3):
    with World(task3, WorldConfig(max_joint_step=10.0)) as world:
        delta = np.zeros((3, 6))
        delta[0, 2] = 10.0
        world.step(delta)
        assert world.q[0, 2] == pytest.approx(np.pi)


def test_straight_reach_takes_a_typical_number_of_steps(task3):
    with World(task3) as world:
        steps = np.ceil(np.abs(task3.goal_config - task3.start_config).max() / world.config.max_joint_step)
        assert 10 <= steps <= 200


def test_position_control_tracks_the_target_with_12_substeps(task3):
    assert SUBSTEPS == 12
    with World(task3, WorldConfig(dynamics="position_control")) as world:
        for _ in range(150):
            result = world.step(world.goal_config - world.q)
            if result.done:
                break
        assert result.success and result.collision is None and world.at_target().all()
        assert world.steps < 150


def test_success_is_the_first_step_with_every_arm_at_target(task3):
    with World(task3) as world:
        assert not world.at_target().all()
        steps = 0
        while True:
            result = world.step(world.goal_config - world.q)
            steps += 1
            if result.done:
                break
        assert result.success and result.at_target.all()
        needed = np.ceil(np.abs(task3.goal_config - task3.start_config).max() / world.config.max_joint_step)
        assert steps <= needed
        assert result.reward == pytest.approx(np.full(3, 1.01))


def test_an_end_effector_2_cm_from_its_target_is_at_it_and_5_cm_or_0_15_rad_away_is_not(task3):
    # the world's tolerances are 0.03 m and 0.1 rad; each arm's target moved off its EE pose
    # along another axis (on a copy: the world's targets are its task's, and task3 is shared)
    task = tasks.Task(**{**task3.__dict__, "target_eff_poses": task3.target_eff_poses.copy()})
    with World(task) as world:
        ee = kinematics.ee_pose(world.q, world.base_poses)
        for metres, at in ((0.02, True), (0.05, False)):
            world.targets[:] = ee
            world.targets[:, :3] += metres * np.eye(3)
            assert list(world.at_target()) == [at] * 3, metres
        for radians, at in ((0.05, True), (0.15, False)):                      # about z
            turn = np.array([0.0, 0.0, np.sin(radians / 2), np.cos(radians / 2)])
            world.targets[:] = ee
            world.targets[:, 3:] = kinematics.quat_multiply(ee[:, 3:], turn)
            assert kinematics.rotation_distance(world.targets[:, 3:], ee[:, 3:]) == pytest.approx(radians)
            assert list(world.at_target()) == [at] * 3, radians


def test_collision_ends_the_episode_and_names_the_arms():
    task = _face_to_face()
    with World(task) as world:
        lean = np.array(ur5.HOME)
        lean[1], lean[2] = -0.3, 0.3
        for _ in range(200):
            result = world.step(np.stack([lean, lean]) - world.q)
            if result.done:
                break
        assert result.collision is not None and not result.success
        assert (result.collision.i, result.collision.j, result.collision.kind) == (0, 1, "arm")
        np.testing.assert_allclose(result.reward, [-0.05, -0.05])
        assert world.recheck() == len(world.trajectory) - 1  # PyBullet agrees on when


def test_two_worlds_in_one_process_do_not_interfere(task3):
    a, b = World(task3), World(task3)
    try:
        assert a.scene.client != b.scene.client
        before = b.scene.joint_positions()
        a.step(np.full((3, 6), 0.02))
        np.testing.assert_array_equal(b.scene.joint_positions(), before)
        assert not np.allclose(a.scene.joint_positions(), before)
    finally:
        a.close()
        b.close()


def test_observation_layout_and_frames(task3):
    with World(task3) as world:
        obs = world.observe("paper")
        assert obs.shape == (3, 114)
        w = 57
        np.testing.assert_array_equal(obs[:, :w], obs[:, w:])  # before any step: repeated frame
        frame = observation.to_convention(obs[:, w:], "paper", "w-positive")  # as kinematics signs
        np.testing.assert_allclose(frame[:, :6], world.q)
        np.testing.assert_allclose(frame[:, 50:57], np.tile(kinematics.IDENTITY_POSE, (3, 1)), atol=1e-12)
        for i in range(3):  # EE and target in the arm's own base frame
            to_base = kinematics.invert_pose(task3.base_poses[i])
            ee = kinematics.compose_poses(to_base, kinematics.ee_pose(world.q[i], task3.base_poses[i]))
            np.testing.assert_allclose(frame[i, 6:13], ee, atol=1e-12)
            tgt = kinematics.compose_poses(to_base, task3.target_eff_poses[i])
            np.testing.assert_allclose(frame[i, 13:20], tgt, atol=1e-12)
        goal = world.observe("goal")
        assert goal.shape == (3, 126)
        np.testing.assert_allclose(goal[:, -6:], world.goal_config - world.q)
        np.testing.assert_allclose(goal[:, :57], obs[:, :57])


def test_history_is_oldest_frame_first(task3):
    with World(task3) as world:
        first = world.observe()[:, 57:]
        world.step(np.full((3, 6), 0.01))
        obs = world.observe()
        np.testing.assert_allclose(obs[:, :57], first)
        np.testing.assert_allclose(obs[:, 57:60], world.q[:, :3])


def test_paired_observation_is_time_major_other_then_ego(task3):
    with World(task3) as world:
        world.step(np.full((3, 6), 0.01))
        single = world.observe("goal")
        pair = world.observe_pair(0, 2, "goal")
        w = observation.frame_width("goal")
        assert pair.shape == (4 * w,)
        np.testing.assert_allclose(pair[w:2 * w], single[0, :w])          # ego, oldest frame
        np.testing.assert_allclose(pair[3 * w:], single[0, w:])           # ego, newest frame
        other = pair[2 * w:3 * w]
        np.testing.assert_allclose(other[:6], world.q[2])
        rel = kinematics.compose_poses(kinematics.invert_pose(task3.base_poses[0]), task3.base_poses[2])
        np.testing.assert_allclose(other[50:57], rel, atol=1e-12)       # the other's base, ego frame
        assert world.observe_pair(0, 1).shape == (228,)


def test_goal_configuration_comes_from_ik_when_a_task_has_none(task3):
    bare = tasks.Task(**{**task3.__dict__, "goal_config": None})
    with World(bare) as world:
        ee = kinematics.ee_pose(world.goal_config, task3.base_poses)
        assert np.linalg.norm(ee[:, :3] - task3.target_eff_poses[:, :3], axis=-1).max() < 1e-3
        assert kinematics.rotation_distance(ee[:, 3:], task3.target_eff_poses[:, 3:]).max() < 1e-2


@pytest.mark.parametrize("bad", [np.zeros((2, 6)), np.full((3, 6), np.nan)])
def test_bad_actions_are_named_errors(task3, bad):
    with World(task3) as world, pytest.raises(ValueError, match="action"):
        world.step(bad)


def test_bad_world_settings_are_named_errors():
    with pytest.raises(ValueError, match="dynamics"):
        WorldConfig(dynamics="teleport")
    with pytest.raises(ValueError, match="max_joint_step"):
        WorldConfig(max_joint_step=0.0)


def test_rollout_equals_stepping_one_action_at_a_time(task3):
    rng = np.random.default_rng(3)
    actions = np.broadcast_to((task3.goal_config - task3.start_config) / 60, (80, 3, 6)).copy()
    actions += rng.normal(0, 0.003, actions.shape)
    with World(task3) as a, World(task3) as b:
        roll = a.rollout(actions)
        rewards, executed = [], []
        for act in actions:
            r = b.step(act)
            rewards.append(r.reward)
            executed.append(r.executed)
            if r.done:
                break
        assert roll.success == r.success
        assert (roll.collision is None) == (r.collision is None)
        np.testing.assert_allclose(roll.states, b.trajectory, atol=1e-12)
        np.testing.assert_allclose(roll.executed, np.array(executed), atol=1e-12)
        np.testing.assert_allclose(roll.reward, np.array(rewards), atol=1e-12)
        assert a.steps == b.steps


def test_rollout_stops_at_the_first_collision():
    task = _face_to_face()
    lean = np.array(ur5.HOME)
    lean[1], lean[2] = -0.3, 0.3
    actions = np.broadcast_to((lean - ur5.HOME) / 40, (100, 2, 6))
    with World(task) as a, World(task) as b:
        roll = a.rollout(actions)
        for act in actions:
            r = b.step(act)
            if r.done:
                break
        assert roll.collision == r.collision._replace(step=b.steps - 1)
        assert len(roll.executed) == b.steps


def test_a_start_contact_may_not_deepen_but_may_back_out_until_clear():
    task = two_mm_start()
    from dgmap.world import sim

    with sim.PyBulletChecker(task.base_poses, model="meshes") as meshes:
        s, g, _ = meshes.distances(task.start_config, horizon=0.1)
    assert g[0] == pytest.approx(0.002, abs=1e-6) and s[0] > 0.01  # clear on the meshes
    with World(task) as world:
        assert list(world.standing) == [("ground", 0, -1)]
        assert world.standing["ground", 0, -1] == pytest.approx(-0.0012, abs=1e-4)
        down = np.zeros((1, 6))
        down[0, 1] = 0.005                       # the upper arm further into the floor
        hit = world.step(down).collision
        assert hit is not None and (hit.kind, hit.i) == ("ground", 0)
        world.reset()
        still = world.step(np.zeros((1, 6)))     # standing still does not deepen it
        assert still.collision is None and world.standing
        up = -np.eye(6)[None, 1] * 0.02          # lifting: allowed, and clear after one step
        assert world.step(up).collision is None and not world.standing
        back = world.step(-up)                   # back down: the usual rules hold again
        assert back.collision is not None and back.collision.kind == "ground"
    with World(task) as world:                   # the vectorised rollout keeps the same rule
        roll = world.rollout(np.stack([np.zeros((1, 6)), up, -up, -up]))
        assert roll.collision is not None and roll.collision.step == 2 and len(roll.executed) == 3
    kit = next(tasks.generate_tasks(1, "easy", 1, seed=5))
    with World(kit) as world:                    # the kit's own tasks stand in no contact
        assert world.standing == {}
