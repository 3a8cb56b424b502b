"""Picking benchmark episodes to show: their tasks and trajectories, failures first."""

import json

import numpy as np
import pytest

from dgmap.errors import DgmapError
from dgmap.experiments import stats, tables
from dgmap.world import tasks


@pytest.fixture
def two_folders(tmp_path):
    """Two task folders (as the benchmark's main and BiRRT sets), one 3-arm task in each."""
    found = {}
    for name, seed in (("test", 1), ("birrt", 2)):
        task = next(tasks.generate_tasks(3, "easy", 1, seed=seed, split="test"))
        tasks.save_task(task, tmp_path / name)
        found[name] = task
    return tmp_path / "test", tmp_path / "birrt", found


def test_a_task_is_found_in_whichever_folder_holds_it(two_folders):
    main, birrt, made = two_folders
    assert tables.find_task(made["birrt"].id, [main, birrt]).id == made["birrt"].id
    with pytest.raises(DgmapError, match="no test-9arm"):
        tables.find_task("test-9arm", [main, birrt])


def test_failures_come_first_and_episodes_without_a_trajectory_are_left_out(two_folders, tmp_path):
    main, birrt, made = two_folders
    run = tmp_path / "run"
    (run / "trajectories").mkdir(parents=True)
    ids = [made["test"].id, made["birrt"].id, "test-3arm-a-never-saved"]  # sorts first among the failures
    records = [{"task_id": ids[0], "success": True}, {"task_id": ids[1], "success": False},
               {"task_id": ids[2], "success": False}]
    (run / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    for k in (0, 1):
        np.savez(run / "trajectories" / f"{ids[k]}.npz", trajectory=np.full((5, 3, 6), k, float))
    picked = tables.failures_first({"dgmap": run / "results.jsonl"}, [main, birrt], per_run=3)
    assert [(name, r["task_id"]) for name, r, _, _ in picked] == [("dgmap", ids[1]), ("dgmap", ids[0])]
    assert picked[0][2].id == ids[1] and picked[0][3].shape == (5, 3, 6) and picked[0][3].max() == 1
    assert len(tables.failures_first({"dgmap": run / "results.jsonl"}, [main, birrt], per_run=1)) == 0


def test_the_stage_table_counts_a_restarted_stage_once_with_its_last_run(tmp_path):
    path = tmp_path / "stages.tsv"
    path.write_text("01_collect_data\t60\n02_train_models\t600\n04_benchmark\t300\n04_benchmark\t120\n")
    md = tables.stage_table(path)
    assert "| 04_benchmark | 2.0 |" in md and "| 04_benchmark | 5.0 |" not in md
    assert "| total | 13.0 |" in md


def _episode(planner, task, arms, success, steps, repairs, median=0.1):
    return {"planner": planner, "task_id": task, "arms": arms, "success": success, "steps": steps,
            "calls": steps // 15, "expanded": steps // 10, "repairs": repairs,
            "plan_seconds_median": median}


def test_the_paired_table_compares_two_planners_on_the_tasks_both_ran():
    records = [_episode("dgmap", "t0", 3, True, 60, 0), _episode("dgmap-ql", "t0", 3, True, 90, 2),
               _episode("dgmap", "t1", 3, True, 30, 1), _episode("dgmap-ql", "t1", 3, False, 300, 0),
               _episode("dgmap", "t2", 4, False, 300, 3),            # only one planner ran t2
               _episode("dgmap", "t3", 4, False, 300, 0), _episode("dgmap-ql", "t3", 4, True, 150, 1)]
    rows = {line.split(" | ")[0].strip("| "): line.split(" | ")
            for line in tables.paired_table(records).splitlines() if line.startswith("| ")}
    assert rows["3"][1:4] == ["2", "1 / 1 / 0 / 0", "60 / 90"]      # steps only where both solved
    assert rows["4"][1:3] == ["1", "0 / 0 / 1 / 0"]
    assert rows["all"][6:8] == ["0.33 / 1.00", "1 / 2"]             # t2 is left out
    with pytest.raises(DgmapError, match="dgmap-ql"):
        tables.paired_table(records[:1])


def test_the_headline_table_puts_the_papers_average_beside_ours_and_only_where_it_has_one():
    records = []
    for planner, wins in (("dgmap", (True, True, False)), ("no-search", (True, False, False))):
        for bucket, won in zip(tables.BUCKETS, wins):
            records.append({"planner": planner, "task_id": f"{bucket}-0", "arms": 3,
                            "difficulty": bucket, "success": won})
    rows = {line.split(" | ")[0].strip("| "): line.split(" | ")
            for line in tables.headline_table(tables.summarise(records)).splitlines()
            if line.startswith("| ") and "---" not in line}
    assert list(rows)[1:] == ["DG-MAP", "No search"]                  # the paper's methods first
    assert rows["DG-MAP"][1] == "0.667 (0.975)"                       # the paper's 3-arm average
    assert rows["No search"][1] == "0.333"                            # no paper column for a control
    assert rows["No search"][-2:] == ["3", "0.06 |"]                  # 3 episodes; Wilson's lower bound


def test_the_run_report_gathers_a_runs_tables_and_names_those_not_written_yet(tmp_path):
    """tools/run_report.py: the stage table against the budgets, each notebook's table as it
    wrote it, a missing one named, a figure copied and linked relative to the page."""
    import subprocess
    import sys
    from pathlib import Path

    runs = tmp_path / "runs" / "cpu"
    (runs / "06_tables").mkdir(parents=True)
    (runs / "06_tables" / "tables.md").write_text("| Method | 3 arms |\n|---|---|\n| DG-MAP | 0.99 |\n")
    (runs / "06_tables" / "success_vs_arms.png").write_bytes(b"png")
    (runs / "stages.tsv").write_text("01_collect_data\t600\n02_train_models\t1200\n09_beyond_the_paper\t1800\n")
    page = tmp_path / "docs" / "run.md"
    tool = Path(__file__).resolve().parents[1] / "tools" / "run_report.py"
    subprocess.run([sys.executable, str(tool), str(runs), "--out", str(page),
                    "--figures", str(tmp_path / "docs" / "figures" / "run")], check=True)
    text = page.read_text()
    assert "| 02_train_models | 20.0 |" in text
    assert "| **stages 01-07** | **30.0** (budget 165) |" in text
    assert "| **stages 01-10** | **60.0** (budget 330) |" in text and "commit" not in text.split("## Tables")[0]
    assert "| DG-MAP | 0.99 |" in text
    assert "(not written yet: `07_pick_and_place/table4.md`)" in text
    assert "![06_tables/success_vs_arms.png](figures/run/06_tables-success_vs_arms.png)" in text
    assert (tmp_path / "docs" / "figures" / "run" / "06_tables-success_vs_arms.png").read_bytes() == b"png"
    (runs / "commits.tsv").write_text("01_collect_data\tabc1234\n02_train_models\tdef5678\n")  # a run in parts
    subprocess.run([sys.executable, str(tool), str(runs), "--out", str(page)], check=True)
    text = page.read_text()
    assert "| 01_collect_data | 10.0 | abc1234 |" in text and "| 09_beyond_the_paper | 30.0 |  |" in text


def test_the_exact_paired_test_stays_exact_past_a_thousand_discordant_pairs():
    import math

    def log_space(a, b):                     # the same two-sided tail, summed with lgamma
        n, k = a + b, min(a, b)
        logs = [math.lgamma(n + 1) - math.lgamma(i + 1) - math.lgamma(n - i + 1) - n * math.log(2)
                for i in range(k + 1)]
        top = max(logs)
        return min(1.0, 2 * math.exp(top) * sum(math.exp(v - top) for v in logs))

    assert stats.exact_paired(2, 0) == 0.5 and stats.exact_paired(7, 1) == 2 * 9 / 2 ** 8
    assert stats.exact_paired(1024, 0) == 2.0 ** -1023           # where 2.0 ** n overflowed
    assert stats.exact_paired(600, 500) == pytest.approx(log_space(600, 500), rel=1e-9)
    assert 1e-4 < stats.exact_paired(600, 500) < 1e-2               # about 3 standard deviations
    assert stats.exact_paired(5000, 5000) == 1.0 and stats.exact_paired(20000, 0) == 0.0
    with pytest.raises(ValueError, match="at least 0"):
        stats.exact_paired(-1, 3)


def test_holm_multiplies_the_ith_smallest_p_by_m_minus_i_keeps_their_order_and_caps_at_one():
    # sorted 0.005, 0.01, 0.03, 0.04 times 4, 3, 2, 1: 0.02, 0.03, 0.06, 0.04 -> 0.06 (step-down)
    assert stats.holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert stats.holm([0.3, 0.6, 0.9]) == pytest.approx([0.9, 1.0, 1.0])
    assert stats.holm([0.02]) == [0.02] and stats.holm([]) == []
    with pytest.raises(ValueError, match="in \\[0, 1\\]"):
        stats.holm([0.5, 1.5])
