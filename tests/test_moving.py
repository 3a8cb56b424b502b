"""The moving-target benchmark (Ha et al.'s dynamic mode): targets that move on the episode's
clock, latency charged on it, and Ha et al.'s dynamic files read as they are."""

import json

import numpy as np
import pytest

from dgmap.errors import TaskError
from dgmap.planner import CallRecord, run_episode
from dgmap.planner.loop import goal_line, latency_steps
from dgmap.world import kinematics, tasks
from dgmap.world.env import World, WorldConfig

TEN_SECONDS = WorldConfig(max_steps=200)


class Straight:
    """Every call: each arm's straight joint line to the goal configuration it is shown."""

    def plan(self, world):
        acts = np.stack([goal_line(world, i, 16) for i in range(world.n_arms)])
        return acts, 16, CallRecord(world.steps, 0.0, 16, True, "line")


class OpenLoop(Straight):
    """One straight line to the goal of the first call, then standing there."""

    def reset(self, seed):
        self.calls = 0

    def plan(self, world):
        self.calls += 1
        if self.calls == 1:
            self.goal = world.goal_config.copy()
        delta = self.goal - world.q
        n = int(np.ceil(np.abs(delta).max() / world.config.max_joint_step))
        steps = max(n, 1)
        acts = np.repeat((delta / steps)[:, None], steps, axis=1) if n else np.zeros((world.n_arms, 1, 6))
        return acts, steps, CallRecord(world.steps, 0.0, steps, True, "open loop")


@pytest.fixture(scope="module")
def task():
    """A 2-arm moving-target task whose targets travel far (more than 10 cm each)."""
    for t in tasks.generate_tasks(2, "medium", 20, seed=3, dynamic=True):
        a = kinematics.ee_pose(t.moving_from, t.base_poses)[:, :3]
        b = kinematics.ee_pose(t.moving_to, t.base_poses)[:, :3]
        if np.linalg.norm(b - a, axis=-1).min() > 0.1:
            return t
    raise AssertionError("no far-moving task in 20 draws")


def test_a_target_that_moves_away_from_a_standing_arm_is_not_reached(task):
    """Going straight to where the targets were and standing there solves the frozen task and
    fails the moving one: the targets have left by the time the arms arrive."""
    frozen = run_episode(OpenLoop(), task, TEN_SECONDS)
    assert frozen.success
    moving = run_episode(OpenLoop(), task, TEN_SECONDS, dynamic=True, latency=0.0)
    assert not moving.success and moving.collision is None and moving.steps == 200
    assert not np.allclose(moving.targets[0], moving.targets[-1])


def test_a_charged_latency_of_five_seconds_fails_what_zero_solves(task):
    zero = run_episode(Straight(), task, TEN_SECONDS, dynamic=True, latency=0.0, replan_steps=1)
    assert zero.success and zero.call_waited == [0] * len(zero.calls)
    slow = run_episode(Straight(), task, TEN_SECONDS, dynamic=True, latency=5.0, replan_steps=1)
    assert not slow.success and slow.steps == 200
    assert slow.call_clock[:2] == [0.0, 5.0] and slow.call_waited[0] == 100


def test_a_call_plans_from_where_the_arms_will_be_and_sees_the_targets_of_its_start(task):
    """At 0.1 s a call (two control steps), due every 4 steps: the first call (step 0) waits 2
    steps; the next starts after 2 steps of its plan (step 4) and plans from the state 2 steps
    on (step 6), the plan's 4th, waiting for nothing; each saw the goal of the step it started
    at."""
    seen = []

    class Watching(Straight):
        def plan(self, world):
            seen.append((world.steps, world.goal_config.copy(), world.q.copy()))
            return super().plan(world)

    ep = run_episode(Watching(), task, TEN_SECONDS, dynamic=True, latency=0.1, replan_steps=4)
    assert latency_steps(0.1) == 2 and latency_steps(0.0) == 0 and latency_steps(0.02) == 1
    assert ep.call_waited[:3] == [2, 0, 0] and ep.call_clock[:3] == pytest.approx([0.0, 0.2, 0.4])
    with World(task, TEN_SECONDS, moving=True) as world:
        for (step, goal, q), clock in zip(seen, ep.call_clock):
            assert np.allclose(goal, world.moving_goals([round(clock * 20)])[0])
            assert np.array_equal(q, ep.trajectory[step])
    assert [s for s, _, _ in seen[:3]] == [0, 6, 10]


def test_a_file_with_start_goal_config_runs_its_target_from_there_to_goal_config(tmp_path, task):
    """Ha et al.'s dynamic keys: the target at step k is the forward kinematics of
    start_goal + min(k / 200, 1) (goal - start_goal); the static benchmark keeps the target of
    the file; a file without start_goal_config has no moving target, said by name."""
    raw = task.to_json()
    raw.pop("sampler"), raw.pop("frames")
    raw["dynamic_speed"] = {"speed": {"max": 0.1, "mean": 0.1, "min": 0.1}}
    path = tmp_path / "theirs.json"
    path.write_text(json.dumps(raw))
    theirs = tasks.load_task(path)
    assert theirs.moving and np.allclose(theirs.moving_to, task.moving_to)
    assert theirs.dynamic_speed == raw["dynamic_speed"]
    with World(theirs, TEN_SECONDS, moving=True) as world:
        ends = world.moving_targets([0, 100, 200, 300])
        assert np.allclose(ends[0], kinematics.ee_pose(task.moving_from, task.base_poses))
        mid = kinematics.ee_pose((task.moving_from + task.moving_to) / 2, task.base_poses)
        assert np.allclose(ends[1], mid) and np.allclose(ends[2], ends[3])
        assert np.allclose(ends[2], kinematics.ee_pose(task.moving_to, task.base_poses))
        world.step(np.zeros((2, 6)))
        assert np.allclose(world.targets, world.moving_targets([1])[0])
    with World(theirs, TEN_SECONDS) as still:
        still.step(np.zeros((2, 6)))
        assert np.array_equal(still.targets, theirs.target_eff_poses)
    static = next(tasks.generate_tasks(2, "medium", 1, seed=3))
    assert not static.moving
    with pytest.raises(TaskError, match="no moving target"):
        World(static, TEN_SECONDS, moving=True)
    with pytest.raises(ValueError, match="latency"):
        run_episode(Straight(), task, TEN_SECONDS, dynamic=True, latency=-1)


def test_the_goal_line_and_the_lead_aim_where_they_say(task):
    """The goal line reaches the goal configuration at the world's full step and stops there;
    the lead moves the goal on by the velocity seen between two calls for the steps since the
    targets' moment plus the steps between calls, and leads neither a first call nor a jump."""
    from types import SimpleNamespace

    from dgmap.planner.loop import DGMAP

    with World(task, TEN_SECONDS, moving=True) as world:
        line = goal_line(world, 0, 200)
        far = np.abs(world.goal_config[0] - world.q[0]).max()
        moved = np.count_nonzero(np.abs(line).max(-1))
        assert moved == int(np.ceil(far / 0.02)) and np.abs(line).max() <= 0.02 + 1e-12
        assert np.allclose(world.q[0] + line.sum(0), world.goal_config[0])
        me = SimpleNamespace(_seen=None)
        assert DGMAP.led_goal(me, world) is None                 # a first call: nothing seen
        for _ in range(6):
            world.step(np.zeros((2, 6)))
        world.show_targets(4)                                      # a call at step 6, targets of 4
        me._seen = (0, world.moving_goals([0])[0], 2)              # the last: targets of 0, state 2
        led = DGMAP.led_goal(me, world)
        v = (world.moving_goals([4])[0] - world.moving_goals([0])[0]) / 4
        assert np.allclose(led, world.moving_goals([4])[0] + v * ((6 - 4) + (6 - 2)))
        me._seen = (0, world.moving_goals([0])[0] + 1.0, 2)        # a jump of a radian: not led
        assert DGMAP.led_goal(me, world) is None


def test_the_benchmark_refuses_a_moving_run_on_static_files_and_latency_without_it(tmp_path):
    from dgmap.cli import main
    from dgmap.experiments.benchmark import BenchmarkError, run_benchmark

    static = tmp_path / "static"
    tasks.save_task(next(tasks.generate_tasks(2, "medium", 1, seed=3)), static)
    with pytest.raises(BenchmarkError, match="no moving target.*dgmap tasks --dynamic"):
        run_benchmark(static, "dgmap", tmp_path / "run", dynamic=True)
    with pytest.raises(BenchmarkError, match="moving-target benchmark"):
        run_benchmark(static, "dgmap", tmp_path / "run", latency=0.1)
    assert main(["benchmark", "--tasks", str(static), "--planner", "dgmap", "--out",
                 str(tmp_path / "run"), "--latency", "0.1"]) != 0
    with pytest.raises(SystemExit):
        main(["benchmark", "--tasks", str(static), "--planner", "dgmap", "--out",
              str(tmp_path / "run"), "--dynamic", "--latency", "soon"])
