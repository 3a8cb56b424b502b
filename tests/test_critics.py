"""The per-state judge of the QL critics (dgmap.experiments.critics): its labels are the
search's own collision checks, and its table ranks the pool of each state as the planner does."""

import numpy as np

from dgmap.experiments import critics
from tests.test_planner import FLOOR, GO, SELF, T, row_world


def test_a_sample_is_labelled_colliding_against_the_other_arms_root_plans_itself_or_the_floor():
    world = row_world((0.0, 1.4, 4.0), (1,))            # arms 0 and 1 face each other; arm 2 far off
    still = np.zeros((T, 6))
    roots = [still, GO, still]                        # arm 1's root plan leans towards arm 0
    hits, costs = critics.label_pool(world, roots, 0, np.stack([GO, still[:]]), margin=0.0)
    assert hits[0]                                    # meets arm 1's leaning plan at step 4
    hits2, costs2 = critics.label_pool(world, roots, 2, np.stack([FLOOR, still, SELF]), margin=0.0)
    assert list(hits2) == [True, False, True]         # the floor, nothing, itself
    assert np.isfinite(costs).all() and np.isfinite(costs2).all()


def test_each_rule_keeps_its_b_of_the_pool_per_state_and_is_compared_with_random_state_by_state():
    labels = np.array([[1, 1, 0, 0, 0, 0], [0, 0, 0, 0, 0, 0], [1, 0, 1, 0, 1, 0]], dtype=bool)
    costs = np.array([[0, 1, 2, 3, 4, 5], [0, 1, 2, 3, 4, 5], [5, 4, 3, 2, 1, 0]], dtype=float)
    good = np.where(labels, -1.0, 1.0)                # a critic that sees every collision
    arrays = {"single_labels": labels, "single_costs": costs, "single_score_good": good,
              "single_score_bad": -good, "single_arms": np.array([3, 3, 4]),
              "single_task": np.array(["a", "a", "b"])}
    rows = {r["rule"]: r for r in critics.table(arrays, "single", keep=2)}
    assert rows["critic:good"]["mean"] == 0.0
    assert np.isclose(rows["critic:bad"]["mean_mixed"], 1.0)
    assert np.isclose(rows["random"]["mean"], np.mean([2 / 6, 0, 3 / 6]))
    assert np.isclose(rows["cheapest"]["mean"], np.mean([1.0, 0.0, 0.5]))  # the two cheapest
    assert rows["random"]["mixed_states"] == 2 and rows["critic:good"]["states"] == 3
    assert rows["critic:good"]["better_than_random"] == 2 and rows["critic:good"]["worse_than_random"] == 0
    assert rows["critic:bad"]["worse_than_random"] == 2
    lo, hi = rows["random"]["ci"]
    assert lo <= rows["random"]["mean"] <= hi
    assert critics.table({}, "dual", keep=2) == []   # no dual states met: no rows
    assert "critic:good" in critics.markdown({"single": list(rows.values())}, 2, 6)
