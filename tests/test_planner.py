"""The closed loop: mechanics with small untrained models (quality is the benchmark's job)."""

import pytest
import torch

from dgmap import sim, tasks
from dgmap.diffusion import DiffusionPolicy, ModelConfig
from dgmap.env import WorldConfig
from dgmap.planner import DGMAP, PlannerConfig, run_episode
from dgmap.search import SearchConfig


@pytest.fixture(scope="module")
def models():
    torch.manual_seed(0)
    single = DiffusionPolicy(ModelConfig("single", down_dims=(16, 32, 64)), delta_max=0.02).eval()
    dual = DiffusionPolicy(ModelConfig("dual", down_dims=(16, 32, 64)), delta_max=0.02).eval()
    return single, dual


def test_an_episode_runs_and_its_record_survives_a_pybullet_recheck(models):
    task = next(tasks.generate_tasks(3, "hard", 1, seed=4))
    planner = DGMAP(*models, PlannerConfig(samples=4, denoise_steps=3,
                                           search=SearchConfig(max_nodes=50)))
    ep = run_episode(planner, task, WorldConfig(max_steps=48))
    assert ep.error is None and ep.calls
    assert ep.trajectory.shape == (ep.steps + 1, 3, 6)
    assert all(1 <= c.safe_steps <= 16 for c in ep.calls)
    with sim.PyBulletChecker(task.base_poses) as checker:
        first = checker.first_collision_step(ep.trajectory)
    assert (first is None) == (ep.collision is None)


def test_the_hold_plan_keeps_arms_still_when_nothing_else_is_free(models):
    task = next(tasks.generate_tasks(3, "hard", 1, seed=5))
    planner = DGMAP(*models, PlannerConfig(samples=2, denoise_steps=2,
                                           search=SearchConfig(max_nodes=20)))
    ep = run_episode(planner, task, WorldConfig(max_steps=16))
    assert ep.error is None and ep.collision is None  # holding is always there to choose


def test_a_planner_exception_is_recorded_as_that_episodes_failure(models):
    class Broken:
        def plan(self, world):
            raise RuntimeError("model fell over")

    task = next(tasks.generate_tasks(3, "easy", 1, seed=6))
    ep = run_episode(Broken(), task)
    assert not ep.success and "model fell over" in ep.error


def test_the_planner_refuses_swapped_models(models):
    single, dual = models
    with pytest.raises(ValueError, match="single-arm model"):
        DGMAP(dual, single)


def test_an_episode_runs_in_position_control_too(models):
    task = next(tasks.generate_tasks(3, "easy", 1, seed=7))
    planner = DGMAP(*models, PlannerConfig(samples=2, denoise_steps=2,
                                           search=SearchConfig(max_nodes=10)))
    ep = run_episode(planner, task, WorldConfig(dynamics="position_control", max_steps=20))
    assert ep.error is None
    assert ep.steps == 20 or ep.collision is not None or ep.success
    assert ep.trajectory.shape[0] == ep.steps + 1
