"""The ablations' settings, their rows (ablations.json) and the table notebook 06 renders."""

import pytest

from dgmap.errors import DgmapError
from dgmap.experiments import ablations, tables


def record(arms, success, steps=100, per_call=0.5):
    return {"arms": arms, "success": success, "steps": steps, "plan_seconds_median": per_call}


def test_rows_count_successes_and_take_medians_per_setting_and_arm_count():
    results = {"B=10": [record(4, True, 100, 0.2), record(4, True, 300, None), record(4, False, 400, 0.6),
                       record(6, False, 400, 1.0)],
               "DDIM-10": [record(4, True, 50, 0.1)]}
    rows = ablations.summarise(results, arms=(4, 6))
    assert [(r["setting"], r["arms"]) for r in rows] == [("B=10", 4), ("B=10", 6), ("DDIM-10", 4), ("DDIM-10", 6)]
    b5 = rows[0]
    assert (b5["success"], b5["episodes"]) == (2, 3)
    assert b5["median_steps"] == 200.0  # of the successful episodes only
    assert b5["median_s_per_call"] == pytest.approx(0.4)  # episodes without a call left out
    assert 0 < b5["wilson"][0] < 2 / 3 < b5["wilson"][1] < 1
    assert rows[1]["median_steps"] is None and rows[1]["success"] == 0
    assert rows[3] == {"setting": "DDIM-10", "arms": 6, "success": 0, "episodes": 0, "wilson": [0.0, 1.0],
                       "median_s_per_call": None, "median_steps": None, "meshes_starts": 0}


def test_unknown_settings_are_named():
    with pytest.raises(DgmapError, match="'B=7'"):
        ablations.check(["B=10", "B=7"])
    assert ablations.check(("B=10",)) == ["B=10"]


def test_the_table_shows_missing_medians_as_na():
    """A setting with no successes, or no replanning call, has no medians (notebook 06 failed on it)."""
    rows = ablations.summarise({"Repair only": [record(8, False, 400, None)]}, arms=(8,))
    md = tables.ablation_table(rows)
    assert "| Setting | Arms | Success | Wilson 95% | Median s / call | Median steps |" in md
    assert "| Repair only | 8 | 0/1 | 0.00-0.79 | n/a | n/a |" in md
    assert r"\begin{tabular}" in tables.ablation_table(rows, "tex")


def test_the_plot_has_a_bar_per_setting_and_arm_count():
    import matplotlib

    matplotlib.use("Agg")
    rows = ablations.summarise({"B=10": [record(4, True)], "B=20": [record(6, True)],
                                "DDPM-100": [record(4, False)]}, arms=(4, 6))
    fig = ablations.plot(rows)
    success, latency = fig.axes
    assert len(success.patches) == len(latency.patches) == 3 * 2
    assert [t.get_text() for t in success.get_xticklabels()] == ["B=10", "B=20", "DDPM-100"]


def test_the_costly_settings_run_on_a_prefix_of_the_same_tasks(tmp_path):
    """profiles.CPU runs its DDPM-100 rows on the first 10 tasks per arm count: a smaller task
    set with the same seed is a prefix of the full one, file for file."""
    from dgmap.experiments import benchmark, profiles

    full = benchmark.make_task_set(tmp_path / "full", (3,), 3, seed=4, buckets=("hard",))
    first = benchmark.make_task_set(tmp_path / "first", (3,), 2, seed=4, buckets=("hard",))
    small = {p.name: p.read_bytes() for p in first.glob("*.json")}
    assert len(small) == 2
    assert all((full / name).read_bytes() == data for name, data in small.items())
    cpu = profiles.CPU.ablations
    assert set(cpu.costly) <= set(ablations.SETTINGS) and cpu.costly_tasks < cpu.tasks
