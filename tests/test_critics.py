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


def test_each_rule_keeps_its_b_of_the_pool_per_state_and_is_judged_against_random_picks_of_it():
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
    assert rows["random"]["tasks"] == 2 and rows["random"]["mixed_tasks"] == 2
    assert rows["critic:good"]["picks"] == 0 and rows["critic:bad"]["picks"] == 4
    assert np.isclose(rows["critic:good"]["expected"], (2 + 3) * 2 / 6)
    assert np.isclose(rows["critic:good"]["diff"], -np.mean([2 / 6, 3 / 6]))
    # a random 2 of pools of 6 holding 2 and 3 colliding samples keeps none with chance
    # C(4,2)/C(6,2) * C(3,2)/C(6,2) = 6/15 * 3/15: the exact null, two-sided
    assert np.isclose(rows["critic:good"]["p"], 2 * (6 / 15) * (3 / 15))
    lo, hi = rows["random"]["ci"]
    assert lo <= rows["random"]["mean"] <= hi
    assert critics.table({}, "dual", keep=2) == []   # no dual states met: no rows
    text = critics.markdown({"single": list(rows.values())}, 2, 6)
    assert "| good |" in text and "single (3 of 2 tasks)" in text


def _one_colliding_sample_each(rng, states=98, tasks=14, pool=25):
    """Pools of ``pool`` samples, one of them colliding, at ``states`` states of ``tasks`` tasks:
    where a random 5 of 25 keeps no colliding sample 80% of the time."""
    labels = np.zeros((states, pool), dtype=bool)
    labels[np.arange(states), rng.integers(0, pool, states)] = True
    return {"single_labels": labels, "single_costs": rng.random((states, pool)),
            "single_arms": np.full(states, 4), "single_task": np.arange(states) % tasks}


def test_a_critic_that_picks_at_random_is_rejected_at_no_more_than_the_nominal_rate():
    rng = np.random.default_rng(0)
    rejected = 0
    for _ in range(200):
        arrays = _one_colliding_sample_each(rng)
        arrays["single_score_noise"] = rng.random(arrays["single_labels"].shape)
        row = next(r for r in critics.table(arrays, "single", keep=5, draws=200)
                   if r["rule"] == "critic:noise")
        rejected += row["p"] < 0.05
    assert rejected <= 20                             # 10% of 200 at alpha 0.05


def test_a_critic_that_avoids_colliding_samples_is_rejected():
    rng = np.random.default_rng(1)
    for _ in range(20):
        arrays = _one_colliding_sample_each(rng)
        labels = arrays["single_labels"]
        # it sees the collision in two states of three, and is random in the third
        sees = rng.random(len(labels)) < 2 / 3
        arrays["single_score_seer"] = np.where(sees[:, None] & labels, -1.0, rng.random(labels.shape))
        row = next(r for r in critics.table(arrays, "single", keep=5, draws=200)
                   if r["rule"] == "critic:seer")
        assert row["p"] < 0.05 and row["picks"] < row["expected"]
        assert row["ci_diff"][1] < 0                  # fewer colliding picks than random, by task


def test_the_intervals_resample_tasks_not_states():
    # 100 states of task "a" where the critic keeps only colliding samples, 100 of "b" where it
    # keeps none: two tasks say little, whatever the count of their states
    labels = np.zeros((200, 4), dtype=bool)
    labels[:, :2] = True
    score = np.where(labels, 1.0, -1.0)
    score[100:] *= -1
    arrays = {"single_labels": labels, "single_costs": np.zeros((200, 4)), "single_score_c": score,
              "single_arms": np.full(200, 3), "single_task": np.repeat(["a", "b"], 100)}
    row = next(r for r in critics.table(arrays, "single", keep=2) if r["rule"] == "critic:c")
    assert row["mean"] == 0.5
    assert row["ci"][0] == 0.0 and row["ci"][1] == 1.0   # a state bootstrap: about [0.43, 0.57]


def test_the_sum_of_hypergeometric_counts_is_the_exact_null_of_a_random_pick():
    from dgmap.experiments import stats

    pmf = stats.hypergeometric_sum_pmf([25, 25, 6, 6], [1, 0, 6, 2], 5)
    assert np.isclose(pmf.sum(), 1.0) and len(pmf) == 21
    assert np.isclose(pmf[:5].sum(), 0.0)             # the all-colliding pool adds 5 to every total
    one = stats.hypergeometric_pmf(25, 1, 5)
    assert np.isclose(one[0], 0.8) and np.isclose(one[1], 0.2)
    rng = np.random.default_rng(0)
    draws = [sum(rng.permutation(np.r_[np.ones(m), np.zeros(p - m)])[:5].sum()
                 for p, m in ((25, 1), (25, 0), (6, 6), (6, 2))) for _ in range(20000)]
    counts = np.bincount(np.array(draws, dtype=int), minlength=21) / 20000
    assert np.abs(counts - pmf).max() < 0.01          # what random picks of those pools give
    assert stats.random_pick_p(int(np.argmax(pmf)), [25, 25, 6, 6], [1, 0, 6, 2], 5) == 1.0


def test_a_control_critic_names_the_actor_it_was_trained_against(tmp_path):
    from dgmap.models import ql

    actor = tmp_path / "single-ql_cpu.safetensors"
    assert critics.control_path(actor) == tmp_path / "single-ql_cpu-control-critic.safetensors"
    cfg = critics.control_config(ql.QLConfig())
    assert not cfg.critic.geometry and not cfg.critic.head
    assert cfg.critic.hidden == ql.QLConfig().critic.hidden and cfg.steps == ql.QLConfig().steps
