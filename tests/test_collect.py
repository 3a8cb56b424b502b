"""Expert demonstrations: correctness of every kept demonstration, determinism, resuming."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from dgmap.data import collect, dataset
from dgmap.world import kinematics, sim
from dgmap import manifest
from dgmap.data.collect import CollectConfig, CollectError

SMALL = {"shard_size": 4}


def _files(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def collected(tmp_path_factory):
    """Small datasets of every kind, made once for the module."""
    root = tmp_path_factory.mktemp("collect")
    out = {}
    for kind, episodes in (("single", 12), ("dual", 6), ("multi", 3)):
        out[kind] = collect.collect(CollectConfig(kind=kind, **SMALL), episodes, root / kind,
                                    workers=1, progress=False)
    return out


@pytest.mark.parametrize("kind", ["single", "dual", "multi"])
def test_every_kept_demonstration_replays_collision_free_in_pybullet_and_ends_at_target(collected, kind):
    data = dataset.load_dataset(collected[kind])
    count = 0
    for task, states in data.demonstrations():
        count += 1
        with sim.PyBulletChecker(task.base_poses) as checker:
            assert checker.first_collision_step(states) is None
        ee = kinematics.ee_pose(states[-1], task.base_poses)
        target = task.target_eff_poses
        assert np.linalg.norm(ee[:, :3] - target[:, :3], axis=-1).max() <= 0.03 + 1e-4
        assert kinematics.rotation_distance(ee[:, 3:], target[:, 3:]).max() <= 0.1 + 1e-3
        assert np.abs(np.diff(states, axis=0)).max() <= 0.02 + 1e-6
    assert count == data.attrs["episodes"]
    for e in range(data.n_streams):
        s = data.stream(e)
        assert s["terminal"][-1] and not s["terminal"][:-1].any()
    if kind != "single":
        assert data.data["others_obs"].shape[1] == (1 if kind == "dual" else 3)


def test_single_arm_data_has_recovery_episodes(collected):
    data = dataset.load_dataset(collected["single"])
    variants = set(data.meta["variant"].tolist())
    assert 0 in variants and len(variants) >= 3
    lead = ~data.data["expert"]
    assert lead.any() and (data.data["expert"].sum() > lead.sum())


def test_dual_data_prefers_conflicting_tasks_and_overlapping_workspaces(collected):
    data = dataset.load_dataset(collected["dual"])
    assert (data.meta["difficulty"] >= 0.35).all()
    assert data.n_streams == 2 * data.attrs["episodes"]


def test_aconflict_lead_in_follows_the_own_plans_to_a_few_steps_before_their_collision():
    cfg = CollectConfig(kind="dual", conflict_gap=(2, 5))
    rng = np.random.default_rng(0)
    q = np.cumsum(rng.uniform(-0.02, 0.02, (2, 40, 6)), axis=1)
    for _ in range(20):
        lead = collect.conflict_lead(q, 30, cfg, rng)
        assert lead.shape[1:] == (2, 6) and 25 <= len(lead) <= 28
        assert np.allclose(q[:, 0] + lead.sum(0), q[:, len(lead)])
    assert len(collect.conflict_lead(q, 1, cfg, rng)) == 0  # a collision at once: no lead-in


def test_in_a_yield_episode_the_arm_farther_from_its_goal_waits_for_the_other():
    demos = collect.conflict_demonstrations(4, seed=3, variant="yield")
    for task, states, n_lead in demos:
        rest = np.abs(task.goal_config - states[n_lead]).sum(-1)
        yielder = int(np.argmax(rest))
        moves = np.abs(np.diff(states[n_lead:], axis=0)).max(-1)          # (T, 2)
        assert moves[0, yielder] == 0 and moves[0, 1 - yielder] > 0     # it waits, the other goes
        first = int(np.argmax(moves[:, yielder] > 0))
        assert first >= 1 and (moves[:first, yielder] == 0).all()       # then it goes too


@pytest.mark.parametrize("variant", ["conflict", "give_way"])
def test_held_out_conflict_episodes_replay_collision_free_from_the_task_start(variant):
    mix = tuple(float(v == variant) for v in ("plain", "conflict", "yield", "give_way"))
    cfg = CollectConfig(kind="dual", seed=collect.HELDOUT_SEED + 7, dual_free_keep=0.0,
                        dual_variants=mix, **SMALL)
    demos = collect.conflict_demonstrations(3, cfg=cfg, variant=variant)
    assert len(demos) == 3
    for task, states, n_lead in demos:
        assert np.array_equal(states[0], task.start_config) and 0 <= n_lead < len(states) - 1
        assert np.abs(np.diff(states, axis=0)).max() <= 0.02 + 1e-6
        with sim.PyBulletChecker(task.base_poses) as checker:
            assert checker.first_collision_step(states) is None
    with pytest.raises(CollectError, match="held-out"):
        collect.conflict_demonstrations(1, cfg=CollectConfig(kind="dual", seed=0))
    with pytest.raises(CollectError, match="conflict variant"):
        collect.conflict_demonstrations(1, variant="plain")


def test_in_a_give_way_episode_the_other_arm_keeps_going_and_the_ego_gets_out_of_its_way():
    demos = collect.conflict_demonstrations(4, seed=5)      # give_way: arm 0 the ego
    for task, states, n_lead in demos:
        moves = np.abs(np.diff(states[n_lead:], axis=0)).max(-1)           # (T, 2)
        arrived = np.abs(states[n_lead:-1, 1] - task.goal_config[1]).max(-1) < 1e-9
        assert (moves[~arrived, 1] > 0).all()          # the other never waits before its goal
        # the ego's own plan would have kept it heading on; it backs off, waits or steps aside
        heading = states[n_lead, 0] - states[n_lead - 1, 0] if n_lead else None
        first = states[n_lead + 1, 0] - states[n_lead, 0]
        if heading is not None and np.abs(heading).max() > 0:
            assert not np.allclose(first, heading)


def test_give_way_data_labels_only_the_ego(tmp_path):
    cfg = CollectConfig(kind="dual", seed=5, dual_free_keep=0.0,
                        dual_variants=(0.0, 0.0, 0.0, 1.0), **SMALL)
    data = dataset.load_dataset(collect.collect(cfg, 4, tmp_path / "dual", progress=False))
    assert (data.meta["variant"] == dataset.VARIANTS.index("give_way")).all()
    labelled = [bool(data.stream(e)["expert"].any()) for e in range(data.n_streams)]
    assert data.n_streams == 8 and sum(labelled) == 4  # one stream of each pair
    for e in range(0, 8, 2):
        assert labelled[e] != labelled[e + 1]


def test_dual_data_mixes_plain_and_conflict_episodes(tmp_path):
    cfg = CollectConfig(kind="dual", seed=5, dual_variants=(0.1, 0.9, 0.0, 0.0), **SMALL)
    data = dataset.load_dataset(collect.collect(cfg, 8, tmp_path / "dual", progress=False))
    variants = data.meta["variant"].tolist()
    given = dataset.VARIANTS.index("conflict")
    assert set(variants) <= {0, given} and given in variants
    lead = ~data.data["expert"]
    assert lead.any()  # conflict lead-ins are context, not labels
    with pytest.raises(CollectError, match="dual_variants"):
        CollectConfig(kind="dual", dual_variants=(0.5, 0.6, 0.0, 0.0))
    with pytest.raises(CollectError, match="dual_variants"):
        CollectConfig(kind="dual", dual_variants=(0.5, 0.5))
    with pytest.raises(CollectError, match="conflict_gap"):
        CollectConfig(kind="dual", conflict_gap=(0, 4))


def test_worker_counts_give_byte_identical_datasets(tmp_path):
    cfg = CollectConfig(kind="single", seed=3, **SMALL)
    a = collect.collect(cfg, 10, tmp_path / "w1", workers=1, progress=False)
    b = collect.collect(cfg, 10, tmp_path / "w2", workers=2, progress=False)
    assert _files(a) == _files(b)


def test_ray_backend_gives_the_same_dataset(tmp_path, monkeypatch):
    pytest.importorskip("ray")
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")
    cfg = CollectConfig(kind="dual", seed=4, **SMALL)
    a = collect.collect(cfg, 4, tmp_path / "proc", workers=1, progress=False)
    import ray

    try:
        b = collect.collect(cfg, 4, tmp_path / "ray", workers=2, backend="ray", progress=False)
    finally:
        ray.shutdown()
    assert _files(a) == _files(b)


def test_an_interrupted_collection_resumes_with_nothing_lost_or_duplicated(tmp_path):
    args = [sys.executable, "-m", "dgmap.cli", "collect", "--kind", "single", "--episodes", "120",
            "--seed", "5", "--workers", "1", "--manifest", "", "--quiet"]
    killed = tmp_path / "killed"
    proc = subprocess.Popen(args + ["--out", str(killed)], start_new_session=True)
    deadline = time.time() + 120
    while len(list((killed / "shards").glob("shard_*.npz"))) < 2 and time.time() < deadline:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    shards_before = len(list((killed / "shards").glob("shard_*.npz")))
    assert 2 <= shards_before and not (killed / "dataset.zarr").exists()
    subprocess.run(args + ["--out", str(killed)], check=True, timeout=300)
    whole = tmp_path / "whole"
    subprocess.run(args + ["--out", str(whole)], check=True, timeout=300)
    assert _files(killed / "dataset.zarr") == _files(whole / "dataset.zarr")
    meta = dataset.load_dataset(killed / "dataset.zarr").meta
    assert len(np.unique(meta["source"])) == 120 == len(meta["source"])
    assert np.all(np.diff(meta["source"]) > 0)


def test_dataset_round_trips(tmp_path):
    rng = np.random.default_rng(0)
    data = {"obs": rng.normal(size=(7, 57)).astype(np.float32), "terminal": np.arange(7) % 3 == 2}
    meta = {"episode_ends": np.array([3, 7]), "ego": np.array([0, 1])}
    path = dataset.write_dataset(tmp_path / "d.zarr", data, meta, {"kind": "test"})
    back = dataset.load_dataset(path)
    for k in data:
        np.testing.assert_array_equal(back.data[k], data[k])
        assert back.data[k].dtype == data[k].dtype
    np.testing.assert_array_equal(back.meta["episode_ends"], [3, 7])
    assert back.attrs["kind"] == "test" and back.n_streams == 2 and back.n_steps == 7
    np.testing.assert_array_equal(back.stream(1)["obs"], data["obs"][3:])


def test_manifest_verify_catches_a_changed_byte(tmp_path, collected):
    target = tmp_path / "copy.zarr"
    import shutil

    shutil.copytree(collected["single"], target)
    mf = tmp_path / "data_manifest.json"
    manifest.record(mf, "single", "dataset", target, episodes=12)
    assert manifest.verify(mf) == []
    victim = sorted(p for p in target.rglob("*") if p.is_file() and p.stat().st_size > 100)[0]
    raw = bytearray(victim.read_bytes())
    raw[len(raw) // 2] ^= 0x01
    victim.write_bytes(bytes(raw))
    problems = manifest.verify(mf)
    assert [(p.name, p.status) for p in problems] == [("single", manifest.DIFFERS)]
    assert "sha256 of" in problems[0].detail
    proc = subprocess.run([sys.executable, "-m", "dgmap.cli", "manifest", "verify", "--manifest", str(mf)],
                          capture_output=True, text=True)
    assert proc.returncode == 1 and "DIFFERS single" in proc.stdout


def test_manifest_verify_tells_an_artifact_not_made_yet_from_one_that_differs(tmp_path, capsys):
    from dgmap import cli

    (tmp_path / "made.txt").write_text("made")
    (tmp_path / "later").mkdir()
    (tmp_path / "later" / "f.txt").write_text("x")
    mf = tmp_path / "data_manifest.json"
    manifest.record(mf, "made", "run", tmp_path / "made.txt")
    manifest.record(mf, "later", "dataset", tmp_path / "later")
    (tmp_path / "later" / "f.txt").unlink()
    (tmp_path / "later").rmdir()  # as on a fresh clone: data/ was never made
    assert manifest.verify(mf) == [manifest.Problem("later", manifest.MISSING,
                                                    f"{tmp_path / 'later'} does not exist")]
    assert cli.main(["manifest", "verify", "--manifest", str(mf)]) == 0  # no mismatch
    out = capsys.readouterr().out
    assert "NOT MADE YET later" in out and "DIFFERS" not in out
    assert "1 of 2 artifacts match" in out and "1 not made yet, 0 differ" in out
    (tmp_path / "made.txt").write_text("changed")
    assert cli.main(["manifest", "verify", "made", "--manifest", str(mf)]) == 1
    assert "DIFFERS made" in capsys.readouterr().out
    assert cli.main(["manifest", "verify", "nothing", "--manifest", str(mf)]) == 2
    assert "no artifacts named ['nothing']" in capsys.readouterr().err


def test_a_manifest_records_only_artifacts_inside_its_folder_by_relative_path(tmp_path, capsys):
    from dgmap import cli

    project, outside = tmp_path / "project", tmp_path / "elsewhere"
    (project / "data").mkdir(parents=True)
    outside.mkdir()
    (project / "data" / "a.txt").write_text("a")
    (outside / "b.txt").write_text("b")
    mf = project / "data_manifest.json"
    assert manifest.record(mf, "a", "run", project / "data" / "a.txt")["path"] == "data/a.txt"
    with pytest.raises(manifest.ManifestError, match="lies outside .*project"):
        manifest.record(mf, "b", "run", outside / "b.txt")
    assert cli.main(["manifest", "add", "--manifest", str(mf), "--name", "b",
                     "--path", str(outside / "b.txt")]) == 2
    assert "lies outside" in capsys.readouterr().err
    assert [a["name"] for a in manifest.load(mf)["artifacts"]] == ["a"]
    # collect with a manifest refuses an output outside it before doing any work
    with pytest.raises(manifest.ManifestError, match="lies outside"):
        collect.collect(CollectConfig(kind="single", **SMALL), 2, outside / "c", manifest=mf,
                        progress=False)
    assert not (outside / "c").exists()


def test_collect_records_in_the_projects_manifest_only_outputs_inside_the_project(
        tmp_path, monkeypatch, capsys):
    from dgmap import cli

    seen = []
    monkeypatch.setattr(collect, "collect", lambda *a, manifest=None, **k: seen.append(manifest) or "d")
    project = tmp_path / "project"
    project.mkdir()
    monkeypatch.chdir(project)
    base = ["collect", "--kind", "single", "--episodes", "2", "--quiet", "--out"]
    assert cli.main(base + ["data/single"]) == 0
    assert cli.main(base + [str(tmp_path / "scratch")]) == 0  # a temporary folder, say
    assert "not recorded in data_manifest.json" in capsys.readouterr().err
    assert cli.main(base + ["data/single", "--manifest", ""]) == 0
    assert seen == ["data_manifest.json", None, None]


def test_a_collection_inside_the_project_is_recorded_by_relative_path(tmp_path):
    mf = tmp_path / "data_manifest.json"
    path = collect.collect(CollectConfig(kind="single", seed=9, **SMALL), 2, tmp_path / "data" / "s",
                           manifest=mf, progress=False)
    (entry,) = manifest.load(mf)["artifacts"]
    assert entry["path"] == "data/s/dataset.zarr" and entry["name"] == "dataset-single-s9"
    assert manifest.verify(mf) == [] and path.exists()


def test_an_output_folder_with_other_settings_is_refused_and_left_alone(tmp_path):
    out = tmp_path / "c"
    collect.collect(CollectConfig(kind="single", seed=1, **SMALL), 4, out, progress=False)
    before = _files(out)
    with pytest.raises(CollectError, match="other settings.*seed"):
        collect.collect(CollectConfig(kind="single", seed=2, **SMALL), 4, out, progress=False)
    with pytest.raises(CollectError, match="other settings.*kind"):
        collect.collect(CollectConfig(kind="dual", seed=1, **SMALL), 4, out, progress=False)
    assert _files(out) == before
    stranger = tmp_path / "stranger"
    stranger.mkdir()
    (stranger / "notes.txt").write_text("mine")
    with pytest.raises(CollectError, match="not a dgmap collection"):
        collect.collect(CollectConfig(kind="single", **SMALL), 4, stranger, progress=False)


def test_a_collection_whose_settings_file_holds_the_bare_settings_still_resumes(tmp_path):
    # collect.json as collections wrote it before the folder guard was shared with the benchmark
    cfg = CollectConfig(kind="single", seed=1, **SMALL)
    out = tmp_path / "c"
    collect.collect(cfg, 4, out, progress=False)
    (out / "collect.json").write_text(json.dumps(cfg.settings()))
    whole = collect.collect(cfg, 8, tmp_path / "whole", progress=False)
    assert _files(collect.collect(cfg, 8, out, progress=False)) == _files(whole)
    with pytest.raises(CollectError, match="other settings.*seed"):
        collect.collect(CollectConfig(kind="single", seed=2, **SMALL), 4, out, progress=False)


@pytest.mark.parametrize("kwargs, message", [
    ({"episodes": 0}, "episodes"), ({"episodes": 3, "workers": 0}, "workers"),
    ({"episodes": 3, "backend": "slurm"}, "backend"),
])
def test_bad_collection_requests_are_named_errors(tmp_path, kwargs, message):
    with pytest.raises(CollectError, match=message):
        collect.collect(CollectConfig(kind="single"), out=tmp_path / "x", progress=False, **kwargs)


def test_unknown_kind_is_a_named_error():
    with pytest.raises(CollectError, match="unknown kind 'triple'"):
        CollectConfig(kind="triple")


@pytest.mark.parametrize("argv", [["--kind", "triple"], ["--kind", "single", "--episodes", "-3"],
                                  ["--kind", "single", "--backend", "slurm"]])
def test_cli_refuses_bad_input_without_a_traceback(tmp_path, argv):
    base = ["--episodes", "2", "--out", str(tmp_path / "o")]
    proc = subprocess.run([sys.executable, "-m", "dgmap.cli", "collect", *base, *argv],
                          capture_output=True, text=True)
    assert proc.returncode != 0 and "Traceback" not in proc.stderr and "error" in proc.stderr
