"""The closed loop: mechanics with small untrained models (quality is the benchmark's job), and
the planner's own rules on hand-built candidates from a scripted model."""

import numpy as np
import pytest
import torch

from dgmap.world import kinematics, sim, tasks, ur5
from dgmap.models.diffusion import DiffusionPolicy, ModelConfig
from dgmap.world.env import World, WorldConfig
from dgmap.planner import DGMAP, PlannerConfig, run_episode
from dgmap.planner.search import SearchConfig

T = 8
LEAN = np.array(ur5.HOME)
LEAN[1], LEAN[2] = -0.3, 0.2  # leaning forwards, arm stretched out (the EE box 2 cm over the floor)
GO = np.broadcast_to((LEAN - ur5.HOME) / T, (T, 6)).copy()   # two facing arms meet at step 4
JUMP = np.zeros((T, 6))
JUMP[0] = LEAN - ur5.HOME                                    # ... or at once
FLOOR = np.broadcast_to(np.array([0, -1.8, 0, 0, 0, 0]) / T, (T, 6)).copy()    # ground, step 7
SELF = np.broadcast_to(np.array([0, 0, 1.5, 1.5, 0, 0]) / T, (T, 6)).copy()    # itself, step 4
ACT = WorldConfig(max_joint_step=2.0)  # no clip: a JUMP's first action is all of it


class Scripted:
    """A stand-in for the single-arm model: every call returns the same hand-built candidates,
    ``plans[i]`` ``(B, T, 6)`` for arm i."""

    def __init__(self, plans):
        self.config = ModelConfig("single", horizon=T)
        self.plans = torch.as_tensor(np.array(plans, dtype=np.float64))

    def sample(self, obs, sampler, steps, generator, engine="fast"):
        return self.plans.reshape(-1, T, 6)


def row_world(xs, flip):
    """Arms at home in a row along x, the arms in ``flip`` turned to face -x; targets at home."""
    n = len(xs)
    bases = np.zeros((n, 7))
    bases[:, 0], bases[:, 5] = xs, 1.0  # base_link turned by pi: home reaches along +x
    for k in flip:
        bases[k, 5:] = [0.0, 1.0]  # base_link at yaw 0: home reaches along -x
    q0 = np.broadcast_to(ur5.HOME, (n, 6)).copy()
    task = tasks.Task("scripted", bases, q0, q0, kinematics.ee_pose(q0, bases), 0.0)
    return World(task, ACT)


def _plan(plans, xs, flip, **config):
    """One planning call on scripted candidates; the world after executing what it returned."""
    planner = DGMAP(Scripted(plans), None, PlannerConfig(samples=len(plans[0]), **config))
    world = row_world(xs, flip)
    actions, steps, record = planner.plan(world)
    roll = world.rollout(np.swapaxes(actions[:, :steps], 0, 1))
    return planner, actions, steps, record, roll


@pytest.fixture(scope="module")
def models():
    torch.manual_seed(0)
    single = DiffusionPolicy(ModelConfig("single", down_dims=(16, 32, 64)), max_joint_step=0.02).eval()
    dual = DiffusionPolicy(ModelConfig("dual", down_dims=(16, 32, 64)), max_joint_step=0.02).eval()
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


@pytest.mark.parametrize("hold_plan", [True, False])
def test_a_plan_that_collides_at_its_first_action_is_not_executed_the_arms_of_the_contact_hold(
        hold_plan):
    # no Rebranch: the search's best effort is the root, whose arms 0 and 1 meet at step 0
    planner, actions, steps, record, roll = _plan(
        [[JUMP], [JUMP], [JUMP]], (0.0, 1.4, 4.0), (1,), hold_plan=hold_plan,
        search=SearchConfig(rebranch=False))
    assert planner.last.result.safe_steps == 0 and not record.collision_free
    assert steps == record.safe_steps == 1 and record.held == "0,1" and not record.in_collision
    assert np.all(actions[:2] == 0) and np.all(actions[2] == JUMP)  # arm 2 was in no contact
    assert roll.collision is None


def test_holding_grows_to_the_arms_of_each_new_first_step_contact():
    # holding arms 0 and 1 leaves arm 2 reaching into arm 1's back at step 0
    planner, actions, steps, record, roll = _plan(
        [[JUMP], [JUMP], [JUMP]], (0.0, 1.4, 2.4), (1, 2), hold_plan=False,
        search=SearchConfig(rebranch=False))
    assert steps == 1 and record.held == "0,1,2" and np.all(actions[:, 0] == 0)
    assert roll.collision is None


def test_a_current_state_in_contact_is_recorded_and_the_plan_goes_ahead_one_step():
    # a 2 m search margin: every state, holding included, counts as a contact with the floor
    planner, actions, steps, record, roll = _plan(
        [[GO], [GO]], (0.0, 1.4), (1,), hold_plan=False, search=SearchConfig(margin=2.0))
    assert steps == 1 and record.in_collision and record.held == ""
    assert np.all(actions == GO)


def test_a_contact_of_the_current_state_does_not_let_another_first_step_contact_through():
    # arms 0, 1 stand 71 mm apart (inside the 0.1 m search margin: every plan of theirs
    # "collides" at step 0, holding too); arms 2, 3 leap into each other at step 0. Holding
    # 0 and 1 cannot clear their contact, but 2 and 3 must still hold: they were executed before.
    still = np.zeros((T, 6))
    planner, actions, steps, record, roll = _plan(
        [[still], [still], [JUMP], [JUMP]], (0.0, 1.0, 4.0, 5.4), (1, 3), hold_plan=False,
        search=SearchConfig(rebranch=False, margin=0.1))
    assert steps == 1 and record.in_collision and record.held == "2,3"
    assert np.all(actions[:, 0] == 0)
    assert roll.collision is None


@pytest.mark.parametrize("bad", [FLOOR, SELF], ids=["floor", "self"])
def test_a_sample_that_hits_the_floor_or_itself_is_never_in_a_search_node(bad):
    # Its first contact (step 7 or 4) comes later than the arms' (step 3): kept, it would be the
    # best effort that the search returns
    planner, actions, steps, record, roll = _plan(
        [[GO, bad], [GO, GO]], (0.0, 1.4), (1,), hold_plan=False)
    last = planner.last
    assert last.candidates.checker.solo(0, 1) is not None
    assert last.result.plan[0] == 0 and np.all(actions[0] == GO)
    assert not any(k[:2] == (0, 1) for k in last.candidates.checker.cache)
    assert record.expanded == 2  # the root and its one Rebranch child (arm 1's other GO)


@pytest.mark.parametrize("hold_plan", [True, False])
def test_an_arm_whose_every_sample_is_pruned_holds_or_keeps_the_sample_that_hits_latest(hold_plan):
    # no Rebranch: the arm's plan is the one it keeps
    planner, actions, steps, record, roll = _plan(
        [[FLOOR, SELF], [GO, GO]], (0.0, 4.0), (1,), hold_plan=hold_plan,
        search=SearchConfig(rebranch=False))
    if hold_plan:
        assert np.all(actions[0] == 0) and steps == T and record.collision_free
    else:
        assert np.all(actions[0] == FLOOR) and steps == 7  # up to its contact with the floor


@pytest.mark.parametrize("execute", ["plan", "t_star"])
def test_t_star_as_algorithm_1_cuts_even_a_collision_free_plan_at_the_first_conflict_met(execute):
    # the root (GO, GO) meets at step 4; one arm holding is collision-free
    planner, actions, steps, record, roll = _plan([[GO], [GO]], (0.0, 1.4), (1,), execute=execute)
    assert record.collision_free and planner.last.result.stats["t_star"] == 4
    assert steps == (4 if execute == "t_star" else T)
    assert roll.collision is None


@pytest.mark.parametrize("breaker,executed", [(True, T), (False, T), (True, 3)],
                         ids=["breaker", "no-breaker", "part-of-the-plan-executed"])
def test_the_deadlock_breaker_bars_the_hold_plan_of_an_arm_that_held_short_of_its_target(
        breaker, executed, monkeypatch):
    # executed < T: the caller cut the plan short (pick-and-place at a phase change); the
    # planner still remembers who held
    from dgmap.planner import loop

    planner = DGMAP(Scripted([[GO], [GO]]), None, PlannerConfig(samples=1, deadlock_breaker=breaker))
    world = row_world((0.0, 1.4), (1,))
    lean = np.broadcast_to(LEAN, (2, 6))
    world.targets[:] = kinematics.ee_pose(lean, world.base_poses)  # both arms short of it
    actions, steps, _ = planner.plan(world)
    held = [i for i in range(2) if np.all(actions[i] == 0)]
    assert len(held) == 1 and steps == T
    world.rollout(np.swapaxes(actions[:, :executed], 0, 1))
    seen = []

    def spy(cands, repair, config, initial, excluded):
        seen.append({i: set(e) for i, e in excluded.items()})
        return search_fn(cands, repair, config, initial, excluded)

    search_fn = loop.dg_search
    monkeypatch.setattr(loop, "dg_search", spy)
    planner.plan(world)
    hold_index = 1  # the one sample, then the hold plan
    assert (hold_index in seen[0][held[0]]) == breaker


@pytest.mark.parametrize("first,second,kept", [(5, 2, "first"), (2, 5, "second"), (3, 3, "first")],
                         ids=["first-better", "second-better", "tie-first"])
def test_the_deadlock_breakers_second_search_gets_the_time_left_and_the_better_result_stays(
        first, second, kept, monkeypatch):
    from dgmap.planner import loop
    from dgmap.planner.search import SearchResult

    planner = DGMAP(Scripted([[GO], [GO]]), None,
                    PlannerConfig(samples=1, search=SearchConfig(timeout=1.0)))
    world = row_world((0.0, 1.4), (1,))
    world.targets[:] = kinematics.ee_pose(np.broadcast_to(LEAN, (2, 6)), world.base_poses)
    actions, _, _ = planner.plan(world)          # one arm holds short of its target
    held = next(i for i in range(2) if np.all(actions[i] == 0))
    world.rollout(np.swapaxes(actions, 0, 1))
    budgets, plans = [], []
    hold_index = 1                               # the one sample, then the hold plan

    def fake(cands, repair, config, initial, excluded):
        # the breaker's search: the root (both arms move), not free, safe for `first` steps;
        # the second, with every hold plan allowed: the held arm holds again, safe for `second`
        budgets.append((config.timeout, config.max_nodes))
        stats = dict(expanded=3, repairs=0, repair_seconds=0.0, check_seconds=0.0, seconds=0.4,
                     checks=0, cache_hits=0, t_star=2, root_conflict=True)
        if len(budgets) == 1:
            plans.append(tuple(initial))
            return SearchResult(plans[-1], first, False, "nodes", stats)
        plans.append(tuple(hold_index if i == held else b for i, b in enumerate(initial)))
        return SearchResult(plans[-1], second, False, "timeout", stats)

    monkeypatch.setattr(loop, "dg_search", fake)
    actions, steps, record = planner.plan(world)
    # the second search's seconds and nodes: what the first left of the call's
    assert budgets == [(1.0, 5000), (pytest.approx(0.6), 4997)] and plans[0] != plans[1]
    assert record.expanded == 6                  # the work of both, whichever result stays
    assert steps == record.safe_steps == max(first, second)
    assert planner.last.result.plan == plans[0 if kept == "first" else 1]
    assert record.reason == {"first": "nodes", "second": "timeout"}[kept]
    assert np.all(actions[held] == 0) == (kept == "second")     # the executed plan is the kept one


@pytest.mark.parametrize("escape", [True, False])
def test_an_arm_whose_every_sample_hits_itself_escapes_along_a_solo_birrt(escape):
    from dgmap.world import collision

    world = row_world((0.0,), ())
    world.goal_config[:] = LEAN                       # short of its target, which is LEAN's pose
    world.targets[:] = kinematics.ee_pose(world.goal_config, world.base_poses)
    planner = DGMAP(Scripted([[SELF, SELF]]), None, PlannerConfig(samples=2, escape=escape))
    actions, steps, record = planner.plan(world)
    if not escape:
        assert record.escapes == 0 and np.all(actions == 0)   # it holds, as it would forever
        return
    assert record.escapes == 1 and steps == T
    states = np.concatenate([world.q[None, 0], world.q[0] + np.cumsum(actions[0], 0)])
    assert collision.first_motion_collision(states[None], world.base_poses) is None
    assert np.abs(states[-1] - LEAN).max() < np.abs(world.q[0] - LEAN).max()  # on its way


def test_the_solo_escapes_time_is_a_part_of_its_own_in_the_calls_split_not_the_searchs(monkeypatch):
    import time

    world = row_world((0.0,), ())
    world.goal_config[:] = LEAN
    world.targets[:] = kinematics.ee_pose(world.goal_config, world.base_poses)
    from dgmap.planner import loop

    planner = DGMAP(Scripted([[SELF, SELF]]), None, PlannerConfig(samples=2, escape=True))
    real = loop.birrt

    def slow(*args):
        time.sleep(0.3)
        return real(*args)

    monkeypatch.setattr(loop, "birrt", slow)   # the escape's BiRRT
    _, _, record = planner.plan(world)
    assert record.escapes == 1 and record.escape_seconds >= 0.3 and record.search_seconds < 0.3


def test_the_hold_plan_is_never_the_roots_choice_even_where_it_is_the_cheapest_plan():
    # an arm at its target: standing still costs least, yet the root takes its sample (the
    # search reaches the hold plan by Rebranch, when the arm must give way)
    planner = DGMAP(Scripted([[GO]]), None, PlannerConfig(samples=1, hold_plan=True))
    world = row_world((0.0,), ())
    planner.plan(world)
    cands, root = planner.last.candidates, planner.last.root
    hold = 1                                   # the sample, then the hold plan
    assert np.all(cands.actions[0][hold] == 0)
    assert cands.unary[0][hold] < cands.unary[0][0]
    assert root == (0,)


def test_fixed_arms_keep_their_segments_and_the_waiting_rule_not_the_search_holds_one():
    """Pick-and-place's fixed arms (a scripted phase): their segment is their only candidate and
    the search never changes or holds it, even when two of them meet (facing arms whose segments
    meet at step 4); whether one waits is the waiting rule's, the same for every planner: the
    lower index goes, the other stands until the way is clear."""
    from dgmap.pickplace.run import wait_rule

    planner = DGMAP(Scripted([[GO], [GO]]), None, PlannerConfig(samples=1))
    world = row_world((0.0, 1.4), (1,))
    actions, steps, record = planner.plan(world, fixed={0: GO, 1: GO})
    assert np.array_equal(actions[0], GO) and np.array_equal(actions[1], GO)
    assert [len(planner.last.candidates.actions[i]) for i in range(2)] == [1, 1]
    assert not record.collision_free and record.held == ""
    # an arm outside the rule (a planner's) is never changed: the scripted one waits for it
    acts, held = wait_rule(world.q, world.base_poses, actions, subject=[0])
    assert held == {0: 1} and np.array_equal(acts[1], GO) and not acts[0].any()
    acts, held = wait_rule(world.q, world.base_poses, actions, subject=[0, 1])
    assert held == {1: 0} and np.array_equal(acts[0], GO) and not acts[1].any()
    assert world.rollout(np.swapaxes(acts, 0, 1)).collision is None
    # an arm whose way is clear goes (no contact on its way: nothing held)
    apart = row_world((0.0, 3.0), (1,))
    assert wait_rule(apart.q, apart.base_poses, actions, subject=[0, 1])[1] == {}


def test_an_episode_ends_unsolved_when_its_planning_time_passes_the_budget():
    """run_episode(plan_budget=S): the calls' own seconds, summed; the call that passes it is not
    executed, and the episode says why it ended."""
    from types import SimpleNamespace

    class Slow:
        def plan(self, world):
            return np.zeros((world.n_arms, T, 6)), 1, SimpleNamespace(seconds=4.0)

    task = row_world((0.0,), ()).task
    task = tasks.Task("slow", task.base_poses, task.start_config, task.goal_config + 0.5,
                      kinematics.ee_pose(task.goal_config + 0.5, task.base_poses), 0.0)
    ep = run_episode(Slow(), task, WorldConfig(max_steps=50), plan_budget=10.0)
    assert ep.budget_spent and not ep.success and len(ep.calls) == 3 and ep.steps == 2
    assert not run_episode(Slow(), task, WorldConfig(max_steps=5)).budget_spent   # the step limit
    with pytest.raises(ValueError, match="plan_budget"):
        run_episode(Slow(), task, plan_budget=0)


def test_a_call_records_a_conflict_only_where_its_root_plan_has_two_arms_in_contact():
    """``root_conflict`` is what "an episode met a conflict" counts (``conflict_calls``). A free
    root is expanded too (``expanded`` is 1), so nodes expanded cannot tell the two apart."""
    from dgmap.experiments.benchmark import episode_record, met_conflict
    from dgmap.planner.loop import Episode

    *_, free, _ = _plan([[GO], [GO]], (0.0, 4.0), (1,))                  # far apart
    *_, met, _ = _plan([[GO], [GO]], (0.0, 1.4), (1,))                   # they meet at step 4
    *_, floor, _ = _plan([[FLOOR]], (0.0,), (), hold_plan=False, escape=False)   # only the floor
    assert free.expanded == 1 and not free.root_conflict
    assert met.root_conflict and met.expanded > 1
    assert not floor.root_conflict
    task = row_world((0.0, 4.0), (1,)).task
    records = [episode_record("dgmap", task, Episode("t", 2, True, None, 8, calls, np.zeros((9, 2, 6))),
                              1.0, None) for calls in ([free, free], [free, met, free])]
    assert [r["conflict_calls"] for r in records] == [0, 1]
    assert [met_conflict(r) for r in records] == [False, True]
    with pytest.raises(Exception, match="conflict_calls"):          # a record from before the count
        met_conflict({"task_id": "old", "planner": "dgmap", "expanded": 3})


def test_an_episode_ends_unsolved_when_its_search_nodes_pass_the_node_budget():
    from types import SimpleNamespace

    class Busy:
        def plan(self, world):
            return np.zeros((world.n_arms, T, 6)), 1, SimpleNamespace(seconds=0.0, expanded=40)

    task = row_world((0.0,), ()).task
    task = tasks.Task("busy", task.base_poses, task.start_config, task.goal_config + 0.5,
                      kinematics.ee_pose(task.goal_config + 0.5, task.base_poses), 0.0)
    ep = run_episode(Busy(), task, WorldConfig(max_steps=50), node_budget=100)
    assert ep.budget_spent and not ep.success and len(ep.calls) == 3 and ep.steps == 2
    with pytest.raises(ValueError, match="node_budget"):
        run_episode(Busy(), task, node_budget=0)


def _spin(stop):
    while not stop.is_set():
        pass


def test_a_row_with_its_budget_in_nodes_gives_the_same_episode_on_a_loaded_machine(models):
    """The tables' budgets are nodes (per call and per episode), not seconds: the same episode,
    call for call, with another process holding a core as without. The node budget binds here
    (the episode ends on it), so a budget that read the clock would be what moved."""
    import multiprocessing as mp

    task = next(tasks.generate_tasks(4, "hard", 1, seed=7))
    config = PlannerConfig(samples=3, denoise_steps=2, search=SearchConfig(max_nodes=6))

    def episode():
        ep = run_episode(DGMAP(*models, config), task, WorldConfig(max_steps=400), node_budget=12)
        return ep, [(c.step, c.expanded, c.repairs, c.safe_steps, c.root_conflict) for c in ep.calls]

    idle, idle_calls = episode()
    stop = mp.Event()
    hog = mp.Process(target=_spin, args=(stop,), daemon=True)
    hog.start()
    try:
        loaded, loaded_calls = episode()
    finally:
        stop.set()
        hog.join(5)
    assert idle.budget_spent and sum(c.expanded for c in idle.calls) > 12
    assert loaded_calls == idle_calls
    assert (loaded.success, loaded.steps, loaded.budget_spent) == (idle.success, idle.steps, idle.budget_spent)
    assert np.array_equal(loaded.trajectory, idle.trajectory)
