"""A planner of one's own: the interface, loading by import path, the example beside the kit's."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from dgmap import cli
from dgmap.errors import DgmapError
from dgmap.experiments import benchmark
from dgmap.planner import Planner
from dgmap.world import tasks

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def task_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tasks")
    for task in tasks.generate_tasks(3, "medium", 2, seed=4):
        tasks.save_task(task, folder)
    return folder


def test_the_example_runs_on_the_benchmark_and_writes_the_kits_records(task_dir, tmp_path):
    done = subprocess.run([sys.executable, "-m", "dgmap.cli", "benchmark", "--tasks", str(task_dir),
                           "--planner", "examples/prioritized.py:Prioritized", "--option", "max_iters=3000",
                           "--out", str(tmp_path / "p"), "--workers", "1", "--quiet"],
                          cwd=ROOT, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    records = benchmark.read_results(tmp_path / "p")
    assert len(records) == 2 and all(r["planner"].endswith("examples/prioritized.py:Prioritized") for r in records)
    builtin = benchmark.episode_record("x", tasks.load_tasks(task_dir)[0], None, 0.0, None)
    assert set(records[0]) == set(builtin)                    # the same fields as the kit's planners
    assert all(r["success"] and r["recheck_first_collision"] is None for r in records)
    assert json.loads((tmp_path / "p" / "run.json").read_text())  # a run that resumes like any other


def test_a_class_that_is_not_a_planner_is_refused_with_one_line_naming_what_it_lacks(tmp_path, capsys):
    mod = tmp_path / "mine.py"
    mod.write_text("class NoPlan:\n    def reset(self, seed):\n        pass\n")
    with pytest.raises(DgmapError, match=r"is not a planner: it has no plan\(\)") as e:
        benchmark.make_planner(f"{mod}:NoPlan")
    assert "\n" not in str(e.value)
    with pytest.raises(DgmapError, match="has no Missing"):
        benchmark.make_planner(f"{mod}:Missing")
    with pytest.raises(DgmapError, match="no file"):
        benchmark.make_planner(f"{tmp_path / 'absent.py'}:X")
    with pytest.raises(DgmapError, match=r"Prioritized\(\*\*options\) failed"):
        benchmark.make_planner(f"{ROOT / 'examples' / 'prioritized.py'}:Prioritized", options={"colour": 1})
    assert cli.main(["benchmark", "--tasks", str(tmp_path), "--planner", f"{mod}:NoPlan",
                     "--out", str(tmp_path / "o")]) == 2
    assert "is not a planner: it has no plan()" in capsys.readouterr().err


@pytest.mark.parametrize("name", sorted(benchmark.PLANNERS))
def test_every_builtin_planner_meets_the_interface(name):
    assert isinstance(benchmark.make_planner(name), Planner)


def test_compare_pairs_each_run_with_the_first_task_by_task():
    from dgmap.experiments import compare

    def rec(t, ok, bucket="easy"):
        return {"task_id": t, "success": ok, "difficulty": bucket}

    ref = [rec("a", True), rec("b", True, "hard"), rec("c", False, "hard")]
    mine = [rec("a", False), rec("b", True, "hard"), rec("c", True, "hard"),
            dict(rec("d", True), start_contact="meshes")]          # counted apart
    rows = compare.rows({"ref": ref, "mine": mine})
    assert rows[1]["episodes"] == 3 and (rows[1]["only_ref"], rows[1]["only_this"]) == (1, 1)
    assert rows[1]["p"] == 1.0 and rows[1]["buckets"]["hard"] == (2, 2)
    text = compare.table(rows)
    assert "| mine | 2/3 " in text and "| 0/1 | 2/2 | 1 / 1 (of 3) |" in text
