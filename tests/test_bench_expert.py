"""bench/expert.py: ours against OMPL's RRT-Connect runs, and every found path verifies."""

import importlib.util
from pathlib import Path

import pytest

pytest.importorskip("ompl")

BENCH = Path(__file__).resolve().parents[1] / "bench" / "expert.py"


def load_bench():
    spec = importlib.util.spec_from_file_location("bench_expert", BENCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_bench_expert_small_run(capsys):
    bench = load_bench()
    result = {}
    # dual-hard: the straight edge collides, so both planners really search (and shortcut)
    rc = bench.main(["--problems", "3", "--sets", "dual-hard", "--slots", "2", "--ompl-time", "2"],
                    result=result)
    out = capsys.readouterr().out
    assert rc == 0
    assert result["all_correct"]
    res = result["sets"]["dual-hard"]
    assert set(res) == {"ours", "ompl", "ompl-edge"}
    for planner in ("ours", "ompl"):
        r = res[planner]
        assert r["problems"] == 3
        assert r["solved"] >= 1, planner
        assert r["correct"] == r["solved"], planner  # every found path passed our checker, densified
        assert r["plans_per_s"] > 0
    assert result["drawn"]["dual-hard"]["need_search"] == 3
    assert set(result["pipeline"]) == {"dual"} and result["pipeline"]["dual"]["slots"] == 2
    assert "dual (hard only)" in out and "kept demonstrations per second" in out
    assert "ours/ompl" in out


def test_verify_rejects_a_colliding_path():
    bench = load_bench()
    import numpy as np
    from dgmap.data.expert import BiRRTConfig

    cfg = BiRRTConfig()
    (task,), _ = bench.draw_problems("dual-hard", 1, 0, cfg)
    straight = np.stack([task.start_config, task.goal_config])
    assert not bench.verify(straight, task, cfg)  # the straight edge collides, by construction
    assert not bench.verify(None, task, cfg)
    assert not bench.verify(np.stack([task.start_config, task.start_config]), task, cfg)  # wrong end
