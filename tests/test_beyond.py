"""Notebook 09's table: the conflict suite's rows paired with the default episode by episode."""

import pytest

from dgmap.experiments import ablations, beyond, profiles
from dgmap.experiments.stats import exact_paired


def test_the_exact_paired_test_weighs_only_the_discordant_pairs():
    assert exact_paired(0, 0) == 1.0
    assert exact_paired(5, 0) == pytest.approx(2 / 32)         # five of five one way
    assert exact_paired(6, 0) == pytest.approx(2 / 64) and exact_paired(0, 6) == exact_paired(6, 0)
    assert exact_paired(3, 3) == 1.0
    assert exact_paired(10, 1) == pytest.approx(2 * 12 / 2 ** 11)


def _rec(task, ok, arms=4, expanded=0, repairs=0, conflict_calls=0):
    return {"task_id": task, "success": ok, "arms": arms, "expanded": expanded, "repairs": repairs, "steps": 100,
            "plan_seconds_median": 0.1, "calls": 3, "conflict_calls": conflict_calls}


def test_rows_pair_each_setting_with_the_default_on_the_tasks_both_ran():
    ref = [_rec(f"t{k}", True, expanded=5, repairs=2, conflict_calls=1) for k in range(8)]
    # every root expanded, only two with a conflict: nodes expanded are not conflicts met
    worse = [_rec(f"t{k}", k >= 7, expanded=3, conflict_calls=int(k < 2)) for k in range(8)]
    sub = [_rec("t0", True), _rec("t1", False, arms=6)]                   # a costly row: two tasks
    rows = {r["setting"]: r for r in beyond.paired_rows(
        {beyond.REFERENCE: ref, "worse": worse, "costly": sub})}
    assert rows[beyond.REFERENCE]["success"] == 8 and "p" not in rows[beyond.REFERENCE]
    assert rows[beyond.REFERENCE]["conflict_share"] == 1.0 and rows[beyond.REFERENCE]["repairs_per_episode"] == 2
    w = rows["worse"]
    assert (w["only_default"], w["only_this"], w["paired_tasks"]) == (7, 0, 8)
    assert w["conflict_share"] == 0.25
    assert w["p"] == pytest.approx(2 / 128) and w["wilson"][1] < 0.7
    c = rows["costly"]
    assert c["paired_tasks"] == 2 and c["default_on_these"] == 2 and c["only_default"] == 1
    rrt = [dict(_rec("t0", True, expanded=500), planner="birrt-centralized")]
    rows["birrt"] = beyond.paired_rows({beyond.REFERENCE: ref, "birrt": rrt})[1]
    assert rows["birrt"]["conflict_share"] is None       # no DG-MAP search, no conflict counters
    by4 = {r["setting"]: r for r in beyond.paired_rows({beyond.REFERENCE: ref, "costly": sub}, arms=(4,))}
    assert by4["costly"]["episodes"] == 1
    # two rows against the default: Holm multiplies the smaller p by 2
    assert w["p_holm"] == pytest.approx(2 * w["p"]) and c["p_holm"] == 1.0
    text = beyond.table(list(rows.values()))
    assert "| worse | 1/8" in text and "| yes |" in text and "(the reference)" in text
    assert "| birrt | 1/1 = 1.000 [0.21, 1.00] | - | - |" in text


def test_every_profiles_suite_rows_are_settings_the_default_first():
    for prof in (profiles.SMOKE, profiles.CPU, profiles.PAPER):
        assert ablations.check(prof.beyond.settings)[0] == beyond.REFERENCE
        assert set(prof.beyond.costly) <= set(prof.beyond.settings)
    assert set(beyond.SUITE_SETTINGS) <= set(ablations.SETTINGS)


def test_team_rows_pair_the_other_planners_with_dgmap_per_arm_count():
    dg = [_rec("a", True, arms=10), _rec("b", True, arms=10), _rec("c", False, arms=16)]
    rrt = [_rec("a", False, arms=10), _rec("c", True, arms=16)]
    rows = beyond.team_rows({"dgmap": dg, "birrt-centralized": rrt}, (10, 16))
    by = {(r["planner"], r["arms"]): r for r in rows}
    assert by["dgmap", 10]["success"] == 2 and by["dgmap", 16]["rate"] == 0.0
    assert (by["birrt-centralized", 10]["only_dgmap"], by["birrt-centralized", 10]["dgmap_on_these"]) == (1, 1)
    assert by["birrt-centralized", 16]["only_this"] == 1
    text = beyond.team_table(rows)
    assert "| dgmap | 2/2" in text and "(DG-MAP 1 on these)" in text


def test_crowded_rows_count_the_tasks_no_row_solves_apart_and_name_each_failure():
    dg = [_rec("a", True, arms=3), _rec("b", False, arms=3), _rec("c", False, arms=3)]
    dg[1] |= {"collision": {"step": 3, "i": 0, "j": 1, "kind": "arm"}}
    rrt = [_rec("a", True, arms=3), dict(_rec("b", True, arms=3)), _rec("c", False, arms=3)]
    rrt[2] |= {"error": "PlanningFailed: BiRRT found no path in 1500 iterations (2.0 s)"}
    dg[2] |= {"plan_budget_spent": True}
    rows = {(r["row"], r["arms"]): r for r in beyond.crowded_rows({"DG-MAP": dg, "BiRRT": rrt}, (3,))}
    d, b = rows["DG-MAP", 3], rows["BiRRT", 3]
    # c: no row solved it, so it is counted apart; DG-MAP solved 1 of the 2 some row solved
    assert (d["solvable"], d["unsolved_by_all"], d["success"]) == (2, 1, 1)
    assert d["rate_solvable"] == 0.5 and b["rate_solvable"] == 1.0
    assert d["failures"]["collision"] == 1 and d["failures"]["budget"] == 1
    assert b["failures"]["no path"] == 1 and sum(b["failures"].values()) == 1
    assert (b["only_ref"], b["only_this"]) == (0, 1) and b["p"] == 1.0
    text = beyond.crowded_table(list(rows.values()))
    assert "| DG-MAP | 1/2 " in text and "| possibly unsolvable (no row solves them) | 1 |" in text
    assert beyond.crowded_failure(_rec("x", False)) == "step limit"
