"""The DG-MAP search on hand-built candidate sets (no models): Rebranch, Repair, cost, t*."""

import numpy as np
import pytest

from dgmap.world import kinematics, ur5
from dgmap.planner.search import Candidates, SearchConfig, dg_search

T = 8
LEAN = np.array(ur5.HOME)
LEAN[1], LEAN[2] = -0.3, 0.2  # leaning forwards, arm stretched out (the EE box 2 cm over the floor)


def _plan(target):
    """Straight to ``target`` from home over T steps: (T, 6) deltas."""
    return np.broadcast_to((target - ur5.HOME) / T, (T, 6)).copy()


HOLD, GO = np.zeros((T, 6)), _plan(LEAN)


def _scene(xs, flip):
    """Arms in a row along x; the arms in ``flip`` are turned to face -x (yaw pi)."""
    n = len(xs)
    bases = np.zeros((n, 7))
    bases[:, 0], bases[:, 5] = xs, 1.0  # base_link turned by pi: home reaches along +x
    for k in flip:
        bases[k, 5:] = [0.0, 1.0]  # base_link at yaw 0: home reaches along -x
    q0 = np.broadcast_to(ur5.HOME, (n, 6)).copy()
    targets = kinematics.ee_pose(q0, bases)
    return q0, bases, targets


def _cands(sets, xs=(0.0, 1.4, 4.0), flip=(1,)):
    q0, bases, targets = _scene(xs, flip)
    c = Candidates(q0, bases, targets, horizon=T, max_joint_step=1.0)
    for i, plans in enumerate(sets):
        c.add(i, np.stack(plans))
    return c


def test_two_leaning_arms_collide_and_one_alone_does_not():
    c = _cands([[GO], [GO], [HOLD]])
    assert c.first_collision((0, 0, 0)).kind == "arm"
    c2 = _cands([[GO], [HOLD], [HOLD]])
    assert c2.first_collision((0, 0, 0)) is None


def test_search_finds_the_solution_that_only_rebranch_reaches():
    c = _cands([[GO, HOLD], [GO, HOLD], [HOLD]])
    res = dg_search(c, repair=None)
    assert res.collision_free and res.reason == "solution"
    assert res.plan in {(0, 1, 0), (1, 0, 0), (1, 1, 0)}
    assert res.safe_steps == T
    no_rebranch = dg_search(_cands([[GO, HOLD], [GO, HOLD], [HOLD]]), repair=None,
                            config=SearchConfig(rebranch=False))
    assert not no_rebranch.collision_free


def test_search_finds_the_solution_that_only_repair_reaches():
    calls = []

    def repair(requests, node):
        calls.append(requests)
        return [np.stack([HOLD]) for _ in requests]

    c = _cands([[GO], [GO], [HOLD]])
    res = dg_search(c, repair=repair)
    assert res.collision_free and res.stats["repairs"] >= 1
    assert calls[0] == [(0, 1), (1, 0)]  # both arms of the conflict, in one call
    assert len(c.unary[0]) == 2 and len(c.unary[1]) == 2  # the repaired plans joined P_ego
    none = dg_search(_cands([[GO], [GO], [HOLD]]), repair=None)
    assert not none.collision_free and none.reason == "frontier"


def test_the_tree_holds_every_node_made_with_its_parent_and_how_it_was_made():
    # Repair answers GO (still colliding) for both arms first, then HOLD: the solution is a
    # grandchild of the root, made by Repair from the root's Rebranch child
    answers = iter([GO, GO, HOLD, HOLD])

    def repair(requests, node):
        return [np.stack([next(answers)]) for _ in requests]

    res = dg_search(_cands([[GO, GO], [GO], [HOLD]]), repair=repair)
    made = [(t.parent, t.b, t.made_by) for t in res.tree]
    assert made == [(-1, (0, 0, 0), "root"),
                    (0, (1, 0, 0), "rebranch"),   # arm 0's other sampled plan
                    (0, (2, 0, 0), "repair"),     # the repaired plans join P_0 and P_1
                    (0, (0, 1, 0), "repair"),
                    (1, (1, 1, 0), "rebranch"),   # arm 1's repaired plan, from node 1
                    (1, (3, 0, 0), "repair"),
                    (1, (1, 2, 0), "repair")]
    assert [t.hit is None for t in res.tree] == [False] * 5 + [True] * 2
    assert res.tree[0].hit.kind == "arm" and res.tree[0].cost > 10.0  # the collision penalty
    assert res.reason == "solution" and res.plan == (3, 0, 0)


def test_conflicts_between_later_pairs_are_found_and_resolved():
    # arms 1 and 2 are the close pair here: a checker of (0, 1) only would miss it
    c = _cands([[HOLD], [GO, HOLD], [GO]], xs=(-5.0, 0.0, 1.4), flip=(2,))
    assert c.first_collision((0, 0, 0)).i == 1 and c.first_collision((0, 0, 0)).j == 2
    res = dg_search(c, repair=None)
    assert res.collision_free and res.plan == (0, 1, 0)
    assert (1, 0, 2, 0) in c.checker.cache


@pytest.mark.parametrize("xs,first,later", [((0.0, 1.0, 2.2), (4, 1, 2), (7, 0, 1)),
                                             ((0.0, 0.9, 2.2), (4, 0, 1), (6, 1, 2))],
                         ids=["earlier-pair-checked-last", "earlier-pair-checked-first"])
def test_find_first_collision_returns_the_earliest_of_two_contacts_whichever_pair_it_is(xs, first, later):
    # arm 1 holds between the two others, which lean towards it: the nearer one touches it first
    from dgmap.planner.conflicts import find_first_collision
    from dgmap.world.collision import NO_HIT, Collision

    c = _cands([[GO], [HOLD], [GO]], xs=xs, flip=(2,))
    plan = (0, 0, 0)
    assert c.checker.pair(later[1], 0, later[2], 0) == later[0]     # the other contact, later
    assert c.checker.pair(0, 0, 2, 0) == NO_HIT and all(c.checker.solo(i, 0) is None for i in range(3))
    assert find_first_collision(c.checker, plan) == Collision(*first, "arm")
    assert c.first_collision(plan) == Collision(*first, "arm")


def test_node_cost_is_the_appendix_formula():
    c = _cands([[GO, HOLD], [GO, HOLD], [HOLD]])
    q0, bases, targets = c.q0, c.base_poses, c.targets
    b = (0, 0, 0)
    expected = 0.0
    for i, bi in enumerate(b):
        acts = c.actions[i][bi]
        end = q0[i] + acts.sum(0)
        ee = kinematics.ee_pose(end, bases[i])
        expected += (np.linalg.norm(acts[0]) + np.linalg.norm(ee[:3] - targets[i, :3])
                     + kinematics.rotation_distance(ee[3:], targets[i, 3:]))
    hit = c.first_collision(b)
    assert hit is not None
    assert c.cost(b, hit) == pytest.approx(expected + 10.0)
    assert c.cost((1, 1, 0), None) == pytest.approx(0.0, abs=1e-6)  # holding at home = at target


def test_t_star_is_the_earliest_conflict_of_the_expanded_nodes_not_of_every_node_made():
    # one expansion: the root (first contact at step 4) is expanded; its Rebranch children,
    # which lean faster and meet at step 2, are made but never expanded
    c = _cands([[GO, GO * 1.5], [GO, GO * 1.5], [HOLD]])
    res = dg_search(c, repair=None, config=SearchConfig(max_nodes=1))
    root, *children = res.tree
    assert res.stats["expanded"] == 1 and root.hit.step == 4
    assert children and all(n.hit is not None and n.hit.step < 4 for n in children)
    assert res.stats["t_star"] == 4
    more = dg_search(_cands([[GO, GO * 1.5], [GO, GO * 1.5], [HOLD]]), repair=None,
                     config=SearchConfig(max_nodes=2))
    assert more.stats["t_star"] == 2       # a child expanded too: its earlier contact counts


def test_timeout_returns_the_best_effort():
    c = _cands([[GO], [GO], [HOLD]])
    res = dg_search(c, repair=None, config=SearchConfig(timeout=0.0))
    assert res.reason == "timeout" and not res.collision_free
    assert res.plan == (0, 0, 0) and 0 < res.safe_steps < T


def test_a_timeout_after_a_collision_free_child_was_made_returns_that_child(monkeypatch):
    from dgmap.planner import search as search_mod

    clock = [0.0]
    monkeypatch.setattr(search_mod.time, "perf_counter", lambda: clock[0])
    expand = search_mod.Search.expand

    def slow_expand(self, node, config, sample):
        expand(self, node, config, sample)
        clock[0] += 100.0                  # the root's expansion used up the time

    monkeypatch.setattr(search_mod.Search, "expand", slow_expand)
    c = _cands([[GO, HOLD], [GO, HOLD], [HOLD]])
    res = dg_search(c, repair=None, config=SearchConfig(timeout=50.0))
    assert res.reason == "timeout" and res.stats["expanded"] == 1
    assert res.collision_free and res.safe_steps == T and res.plan in {(0, 1, 0), (1, 0, 0)}


def test_a_search_out_of_nodes_returns_the_collision_free_child_it_pushed_but_never_expanded():
    c = _cands([[GO, HOLD], [GO, HOLD], [HOLD]])
    res = dg_search(c, repair=None, config=SearchConfig(max_nodes=1))
    assert res.reason == "nodes" and res.stats["expanded"] == 1 and res.stats["pushed"] >= 2
    assert res.collision_free and res.safe_steps == T
    assert res.plan in {(0, 1, 0), (1, 0, 0)}  # the root's Rebranch children, cheapest first


def test_the_reference_pybullet_checker_finds_the_same_first_collisions(rng):
    """The `reference` configuration checks pair by pair in PyBullet; on random candidate sets
    it must agree with the compiled checker (same step, same pair), so the latency comparison
    compares equal searches."""
    q0, bases, targets = _scene((0.0, 1.4, 2.8), flip=(1,))
    plans = [np.stack([_plan(LEAN) * s + rng.normal(0, 0.01, (T, 6)) for s in (0.0, 0.5, 1.0)])
             for _ in range(3)]
    sets = {}
    for name in ("compiled", "pybullet"):
        c = Candidates(q0, bases, targets, horizon=T, max_joint_step=1.0, checker=name)
        for i, p in enumerate(plans):
            c.add(i, p)
        sets[name] = [c.first_collision(b) for b in np.ndindex(3, 3, 3)]
        c.close()
    assert sets["compiled"] == sets["pybullet"]
    assert any(h is not None for h in sets["compiled"]) and any(h is None for h in sets["compiled"])


def test_a_search_with_no_time_left_is_a_valid_setting_and_a_negative_one_is_not():
    """The deadlock breaker's second search gets the call's time left, which can be 0 (a
    pick-and-place trial once ended in "timeout must be positive, got 0.0")."""
    from dgmap.planner.search import SearchConfig

    assert SearchConfig(timeout=0.0).timeout == 0.0
    with pytest.raises(ValueError, match="timeout must be at least 0"):
        SearchConfig(timeout=-1.0)
    with pytest.raises(ValueError, match="both be off"):
        SearchConfig(rebranch=False, repair=False)
