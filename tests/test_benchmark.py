"""The benchmark runner, the baselines and the tables, with small untrained (or tiny) models."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from dgmap.experiments import baselines, benchmark, profiles, tables
from dgmap.world import sim, tasks
from dgmap.models.diffusion import DiffusionPolicy, ModelConfig
from dgmap.models.train import save_checkpoint


@pytest.fixture(scope="module")
def ckpts(tmp_path_factory):
    """Untrained tiny diffusion models and a tiny baseline, as <model>_smoke checkpoints."""
    d = tmp_path_factory.mktemp("ckpt")
    torch.manual_seed(0)
    for model in ("single", "dual"):
        policy = DiffusionPolicy(ModelConfig(model, down_dims=(8, 16, 32)), max_joint_step=0.02)
        save_checkpoint(d / f"{model}_smoke.safetensors", policy)
    student = DiffusionPolicy(ModelConfig("single", down_dims=(8, 16, 32), prediction="sample"), 0.02)
    save_checkpoint(d / "single-1step_smoke.safetensors", student)
    for name in ("ld", "ed"):
        cfg = profiles.baseline("smoke", f"baseline-{name}")
        baselines.save_bc(d / f"baseline_{name}_smoke.pt", baselines.LSTMPolicy(cfg, 0.02))
    return d


@pytest.fixture(scope="module")
def task_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("tasks")
    for n, bucket, seed in ((3, "easy", 1), (3, "hard", 2), (4, "medium", 3)):
        for t in tasks.generate_tasks(n, bucket, 1, seed=seed, split="test"):
            tasks.save_task(t, d)
    return d


FAST = {"samples": 2, "denoise_steps": 2, "max_nodes": 20}
SHORT = {"max_steps": 24}


def _run(task_dir, out, ckpts, planner="dgmap", **kw):
    kw.setdefault("options", FAST if planner.startswith(("dgmap", "no-")) else None)
    kw.setdefault("world", SHORT)
    return benchmark.run_benchmark(task_dir, planner, out, checkpoints=ckpts, profile="smoke",
                                   progress=False, **kw)


def test_an_interrupted_benchmark_resumes_without_repeating_an_episode(task_dir, ckpts, tmp_path):
    out = tmp_path / "run"
    _run(task_dir, out, ckpts, limit=2)
    first = benchmark.read_results(out)
    assert len(first) == 2
    with open(out / "results.jsonl", "a") as f:
        f.write('{"task_id": "torn')  # a run killed mid-write
    _run(task_dir, out, ckpts)
    records = benchmark.read_results(out)
    assert sorted(r["task_id"] for r in records) == sorted(p.stem for p in task_dir.glob("*.json"))
    assert records[:2] == first  # kept as they were
    for r in records:
        assert {"task_id", "planner", "arms", "difficulty", "success", "collision", "steps",
                "plan_seconds_median"} <= set(r)
        assert (out / "trajectories" / f"{r['task_id']}.npz").exists()


def test_a_run_made_under_other_planner_defaults_is_not_resumed(task_dir, ckpts, tmp_path,
                                                                monkeypatch):
    from dgmap import planner

    out = tmp_path / "run"
    _run(task_dir, out, ckpts, limit=1)
    run = json.loads((out / "run.json").read_text())
    assert run["settings"]["planner_config"]["samples"] == FAST["samples"]
    assert run["settings"]["planner_config"]["engine"] == "fast"
    _run(task_dir, out, ckpts, limit=2)  # the same settings: resumes
    assert len(benchmark.read_results(out)) == 2
    monkeypatch.setattr(planner.PlannerConfig, "__init__", _with_default(planner.PlannerConfig,
                                                                         engine="eager"))
    with pytest.raises(benchmark.BenchmarkError, match="settings"):
        _run(task_dir, out, ckpts)


def _with_default(cls, **defaults):
    """``cls.__init__`` with some defaults changed (as a new kit version would)."""
    init = cls.__init__

    def changed(self, *a, **kw):
        init(self, *a, **{**defaults, **kw})

    return changed


def test_recorded_trajectories_recheck_collision_free_in_pybullet_where_the_record_says_so(
        task_dir, ckpts, tmp_path):
    out = tmp_path / "run"
    _run(task_dir, out, ckpts)
    for r in benchmark.read_results(out):
        saved = np.load(out / "trajectories" / f"{r['task_id']}.npz")
        with sim.PyBulletChecker(saved["base_poses"]) as checker:
            first = checker.first_collision_step(saved["trajectory"])
        assert saved["trajectory"].shape[0] == r["steps"] + 1
        if r["collision"] is None:
            assert first is None and r["recheck_first_collision"] is None
        else:
            assert first is not None


def test_results_do_not_depend_on_the_worker_count(task_dir, ckpts, tmp_path):
    one = benchmark.read_results(_run(task_dir, tmp_path / "w1", ckpts))
    two = benchmark.read_results(_run(task_dir, tmp_path / "w2", ckpts, workers=2))
    key = lambda r: (r["task_id"], r["success"], r["steps"], json.dumps(r["collision"]))  # noqa: E731
    assert sorted(map(key, one)) == sorted(map(key, two))


@pytest.mark.parametrize("planner", ["no-search", "dgmap-rebranch", "dgmap-repair", "baseline-ld",
                                     "baseline-ed", "birrt-centralized", "reference"])
def test_every_planner_runs_by_name(task_dir, ckpts, tmp_path, planner):
    options = {"max_iters": 200} if planner == "birrt-centralized" else (
        {"samples": 2, "denoise_steps": 2, "max_nodes": 5} if planner == "reference" else None)
    out = _run(task_dir, tmp_path / planner, ckpts, planner, limit=1,
               **({"options": options} if options else {}))
    (rec,) = benchmark.read_results(out)
    assert rec["planner"] == planner
    assert rec["error"] is None or (planner == "birrt-centralized" and "BiRRT" in rec["error"])
    assert rec["steps"] >= 0 and rec["calls"] >= 1


def test_centralized_birrt_solves_an_easy_task_open_loop(task_dir, ckpts, tmp_path):
    out = _run(task_dir, tmp_path / "rrt", ckpts, "birrt-centralized", limit=1,
               world={"max_steps": 400})
    (rec,) = benchmark.read_results(out)
    assert rec["success"] and rec["calls"] == 1 and rec["collision"] is None


def test_bad_benchmark_input_gets_one_named_error(task_dir, ckpts, tmp_path):
    with pytest.raises(benchmark.BenchmarkError, match="unknown planner 'cbs'"):
        _run(task_dir, tmp_path / "x", ckpts, "cbs")
    (tmp_path / "empty").mkdir()
    with pytest.raises(benchmark.BenchmarkError, match="no task files"):
        _run(tmp_path / "empty", tmp_path / "x", ckpts)
    with pytest.raises(Exception, match="no such checkpoint"):
        benchmark.run_benchmark(task_dir, "dgmap", tmp_path / "y", checkpoints=tmp_path,
                                progress=False)
    with pytest.raises(benchmark.BenchmarkError, match="unknown planner options"):
        _run(task_dir, tmp_path / "x", ckpts, options={"beam": 3})
    _run(task_dir, tmp_path / "z", ckpts, limit=1)
    with pytest.raises(benchmark.BenchmarkError, match="other settings"):
        _run(task_dir, tmp_path / "z", ckpts, options={**FAST, "samples": 3}, limit=1)


def test_a_checkpoint_of_the_wrong_layout_is_refused(ckpts, tmp_path):
    for model in ("single", "dual", "single-1step"):
        (tmp_path / f"{model}_smoke.safetensors").write_bytes(
            (ckpts / f"{model}_smoke.safetensors").read_bytes())
    paper = DiffusionPolicy(ModelConfig("dual", layout="paper", down_dims=(8, 16, 32)), 0.02)
    save_checkpoint(tmp_path / "dual_smoke.safetensors", paper)
    with pytest.raises(Exception, match="layout 'paper', but 'goal' is needed"):
        benchmark.make_planner("dgmap", tmp_path, "smoke")


def test_baseline_sequences_put_neighbours_far_to_near_and_the_ego_last(task_dir):
    from dgmap.world.env import World

    task = tasks.load_tasks(task_dir)[-1]  # 4 arms
    with World(task) as world:
        seqs = baselines.BCPlanner(None).sequences(world)
        assert seqs.shape == (4, 4, baselines.ELEMENT)
        for ego in range(4):
            ego_obs = world.observe("goal")[ego]
            assert np.allclose(seqs[ego, -1], ego_obs, atol=1e-5)
            base = seqs[ego, :-1, baselines.W + 50:baselines.W + 53]  # neighbour bases, ego frame
            d = np.linalg.norm(base, axis=-1)
            assert np.all(np.diff(d) <= 1e-6)


def test_tables_average_buckets_unweighted_and_print_the_papers_numbers():
    recs = [{"planner": "dgmap", "task_id": f"t{i}", "arms": 3, "difficulty": b, "success": s,
             "steps": 50, "plan_seconds_median": 0.1, "calls": 2, "sample_seconds": 0.1,
             "repair_seconds": 0.0, "check_seconds": 0.0, "search_seconds": 0.0}
            for i, (b, s) in enumerate([("easy", True), ("easy", True), ("medium", False),
                                        ("hard", True)])]
    s = tables.summarise(recs)
    assert s["dgmap"][3]["easy"] == (2, 2) and s["dgmap"][3]["all"] == (3, 4)
    assert tables.average(s["dgmap"][3]) == pytest.approx((1 + 0 + 1) / 3)
    md = tables.paper_table(s, "baseline-ld")
    assert "0.667 (0.975)" in md and "n/a (0.412)" in md
    assert r"\begin{tabular}" in tables.paper_table(s, "baseline-ed", "tex")


def test_a_task_given_only_by_target_poses_gets_its_goals_from_ik_and_plans(task_dir, ckpts, tmp_path):
    from dataclasses import replace

    from dgmap.world import kinematics
    from dgmap.world.env import World

    task = tasks.load_tasks(task_dir)[0]
    bare = replace(task, goal_config=None, id="no-goals")
    with World(bare) as world:
        reached = kinematics.ee_pose(world.goal_config, task.base_poses)
    assert np.allclose(reached[:, :3], task.target_eff_poses[:, :3], atol=1e-3)
    (tmp_path / "t").mkdir()
    tasks.save_task(bare, tmp_path / "t")
    (rec,) = benchmark.read_results(_run(tmp_path / "t", tmp_path / "run", ckpts))
    assert rec["error"] is None and rec["task_id"] == "no-goals"


def test_all_frames_equals_one_arm_observation_per_reference_and_arm(task_dir):
    from dgmap.world import observation
    from dgmap.world.env import World

    task = tasks.load_tasks(task_dir)[-1]
    with World(task) as world:
        q = world.q + 0.1
        allf = observation.all_frames(q, world.base_poses, world.targets, world.goal_config, "goal")
        for r in range(task.n_arms):
            for i in range(task.n_arms):
                one = observation.arm_observation(q[i], world.base_poses[i], world.targets[i],
                                                  world.base_poses[r], world.goal_config[i], "goal")
                assert np.allclose(allf[r, i], one, atol=1e-9)


def test_a_baseline_checkpoint_records_its_quaternion_convention(task_dir, tmp_path):
    """New baselines record the new convention; a .pt without it (the shipped ones) is the
    legacy one and sees, from the kit's new observations, what it was trained on."""
    from dgmap.world import observation
    from dgmap.world.env import World

    cfg = profiles.baseline("smoke", "baseline-ld")
    assert cfg.quat_convention == observation.CONVENTION
    path = baselines.save_bc(tmp_path / "new.pt", baselines.LSTMPolicy(cfg, 0.02))
    assert baselines.load_bc(path).config.quat_convention == observation.CONVENTION
    blob = torch.load(path, weights_only=True)
    del blob["config"]["quat_convention"]
    torch.save(blob, tmp_path / "old.pt")
    old = baselines.load_bc(tmp_path / "old.pt")
    assert old.config.quat_convention == observation.LEGACY_CONVENTION
    task = tasks.load_tasks(task_dir)[-1]
    with World(task) as world:
        new = torch.from_numpy(baselines.BCPlanner(old).sequences(world))
    legacy = observation.to_convention(new, "goal", observation.LEGACY_CONVENTION)
    assert not torch.equal(new, legacy)
    with torch.no_grad():
        assert torch.equal(old(new), old(legacy))


@pytest.mark.parametrize("name", ["ld", "ed"])
def test_a_shipped_baseline_of_the_bound_under_its_old_name_loads_it_as_max_joint_step(
        name, tmp_path):
    shipped = Path(__file__).resolve().parents[1] / "checkpoints" / f"baseline_{name}_cpu.pt"
    old = torch.load(shipped, map_location="cpu", weights_only=True)
    # the shipped baselines now carry max_joint_step: write one the old way
    if "max_joint_step" in old:
        old["delta_max"] = old.pop("max_joint_step")
    path = tmp_path / "old.pt"
    torch.save(old, path)
    policy = baselines.load_bc(path)
    assert policy.max_joint_step == pytest.approx(0.02)
    saved = torch.load(baselines.save_bc(tmp_path / "new.pt", policy), weights_only=True)
    assert saved["max_joint_step"] == policy.max_joint_step and "delta_max" not in saved


def test_every_task_file_is_checked_before_the_first_episode(task_dir, ckpts, tmp_path):
    import shutil

    folder = tmp_path / "tasks"
    shutil.copytree(task_dir, folder)
    good = sorted(folder.glob("*.json"))
    (folder / "zz-broken.json").write_text("{ not json")
    raw = json.loads(good[0].read_text())
    del raw["start_config"]
    (folder / "zz-no-start.json").write_text(json.dumps(raw))
    # ids come from file names (as Ha et al.'s loader), a subfolder's in front: sub/twin.json
    # and sub-twin.json are both 'sub-twin'
    (folder / "sub").mkdir()
    (folder / "sub" / "twin.json").write_text(good[1].read_text())
    (folder / "sub-twin.json").write_text(good[1].read_text())
    with pytest.raises(benchmark.BenchmarkError) as err:
        _run(folder, tmp_path / "run", ckpts)
    msg = str(err.value)
    assert "3 problem(s) in the 7 task files; nothing was run" in msg
    assert f"{folder / 'zz-broken.json'}: not valid JSON" in msg
    assert f"{folder / 'zz-no-start.json'}: field 'start_config': missing" in msg
    assert f"{folder / 'sub-twin.json'}: task id 'sub-twin' is also the id of {folder / 'sub' / 'twin.json'}" in msg
    assert not (tmp_path / "run").exists()  # no episode ran, no run folder was made


def test_benchmark_options_parse_as_json_or_as_text():
    """--option values: JSON where they are JSON, else the text (t_star once raised a traceback)."""
    from dgmap import cli

    assert cli.parse_option("execute=t_star") == ("execute", "t_star")
    assert cli.parse_option("hold_plan=false") == ("hold_plan", False)
    assert cli.parse_option("samples=5") == ("samples", 5)
    assert cli.parse_option("sampler=ddpm") == ("sampler", "ddpm")
    with pytest.raises(benchmark.BenchmarkError, match="KEY=VALUE"):
        cli.parse_option("samples")


@pytest.mark.parametrize("planner, option, named", [
    ("dgmap", "samples=-3", "samples"), ("dgmap", "samples=2.5", "samples=2.5"),
    ("dgmap", "hold_plan=1", "hold_plan=1"), ("dgmap", "sampler=ddpx", "ddpx"),
    ("dgmap", "timeout=-1", "timeout"), ("no-search", "denoise_steps=0", "denoise_steps"),
    ("dgmap-ql", "max_nodes=0", "max_nodes"), ("birrt-centralized", "max_iters=-1", "max_iters"),
    ("birrt-centralized", "samples=3", "samples"), ("baseline-ed", "samples=3", "samples")])
def test_a_bad_planner_option_is_refused_by_name(planner, option, named):
    """Every planner's options are checked where the planner is made (the shipped models: the
    default folder), with the benchmark's error naming the option, not a ValueError or a
    failure deep inside a worker."""
    from dgmap import cli

    with pytest.raises(benchmark.BenchmarkError, match=named):
        benchmark.make_planner(planner, None, "cpu", dict([cli.parse_option(option)]))


def test_the_cli_finds_the_shipped_models_from_any_folder_and_refuses_an_option_in_one_line(
        task_dir, tmp_path):
    """`dgmap benchmark --option samples=-3` once ended in a ValueError traceback, and from a
    folder other than the checkout in "checkpoints/single_cpu.safetensors: no such checkpoint"
    (the shipped models looked up relative to the working folder). From an empty folder with
    the default checkpoints the shipped models load, then the option is refused in one line."""
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-m", "dgmap.cli", "benchmark", "--tasks", str(task_dir),
                           "--planner", "dgmap", "--out", str(tmp_path / "run"), "--option", "samples=-3"],
                          cwd=tmp_path, capture_output=True, text=True)
    err = [line for line in done.stderr.splitlines() if not line.startswith("pybullet build time")]
    assert done.returncode == 2 and len(err) == 1 and "samples" in err[0], done.stderr[-2000:]
    assert "no such checkpoint" not in err[0] and not (tmp_path / "run" / "results.jsonl").exists()


def test_repair_with_the_single_arm_model_is_the_control_without_the_second_model(task_dir, ckpts, tmp_path):
    """`--option repair_model=single`: Repair's new ego plans come from the single-arm model on
    the ego's own observation (the dual-arm model is not even loaded); everything else as DG-MAP."""
    from dgmap.planner import PlannerConfig, run_episode
    from dgmap.world.env import WorldConfig

    from dgmap.experiments import suites

    made = benchmark.make_planner("dgmap", None, "cpu", {"repair_model": "single", "max_nodes": 200})
    assert made.dual is None and made.config.repair_model == "single" and made.config.search.repair
    drawn = []
    made.sample = lambda policy, obs, _orig=made.sample: drawn.append(policy) or _orig(policy, obs)
    task = suites.conflict_tasks(3, "medium", 1).kept[0]     # the shipped models meet a conflict here
    repairs = sum(c.repairs for c in run_episode(made, task, WorldConfig(max_steps=60)).calls)
    assert repairs > 0 and drawn and all(p is made.single for p in drawn)
    with pytest.raises(ValueError, match="repair_model"):
        PlannerConfig(repair_model="triple")
