"""Ha et al.'s benchmark generator, difficulty measure and task files."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from dgmap import cli, io
from dgmap.world import collision, kinematics, tasks
from dgmap.errors import TaskError


def brute_force_difficulty(bases_xy):
    """Ha et al.'s definition written out point by point, no shortcuts. Grid points are taken
    as offsets from base i (so points exactly 0.85 m away are decided the same way)."""
    n = len(bases_xy)
    if n < 2:
        return 0.0
    steps_xy = [round(-0.85 + 0.05 * k, 10) for k in range(35)]
    steps_z = [round(0.05 * k, 10) for k in range(17)]
    best = 0.0
    for i, (bx, by) in enumerate(bases_xy):
        volume = shared = 0
        for dx in steps_xy:
            for dy in steps_xy:
                for z in steps_z:
                    if math.hypot(dx, dy, z) >= 0.85:
                        continue
                    volume += 1
                    if any(math.hypot(dx + (bx - ox), dy + (by - oy), z) < 0.85
                           for j, (ox, oy) in enumerate(bases_xy) if j != i):
                        shared += 1
        best = max(best, shared / volume)
    return best


def test_difficulty_matches_a_brute_force_recomputation(rng):
    for n in (2, 3, 4):
        for _ in range(2):
            xy = rng.uniform(-0.9, 0.9, (n, 2))
            assert tasks.difficulty(xy) == pytest.approx(brute_force_difficulty(xy.tolist()), abs=1e-12)
    assert tasks.difficulty(np.array([[0.0, 0.0]])) == 0.0
    assert tasks.difficulty(np.array([[0.0, 0.0], [1.71, 0.0]])) == 0.0


def test_buckets_follow_ha_et_al():
    assert tasks.bucket_of(0.0) == "easy" and tasks.bucket_of(0.35) == "easy"
    assert tasks.bucket_of(0.36) == "medium" and tasks.bucket_of(0.45) == "medium"
    assert tasks.bucket_of(0.46) == "hard" and tasks.bucket_of(0.5) == "hard"
    assert tasks.bucket_of(0.51) == "crowded" and tasks.bucket_of(1.0) == "crowded"
    assert "crowded" not in tasks.BUCKETS  # what the training data and DAgger rollouts draw from


def test_the_crowded_bucket_is_ha_et_als_plain_walk_above_the_papers_buckets():
    made = list(tasks.generate_tasks(4, "crowded", 2, seed=3))
    for t in made:
        assert 0.5 < t.difficulty <= 1.0 and t.bucket == "crowded"
        assert t.sampler == {"name": "random_walk", "step_scale": 1.0, "bucket": "crowded"}
    with pytest.raises(TaskError, match="unknown difficulty 'packed'.*crowded"):
        next(tasks.generate_tasks(4, "packed", 1, seed=3))


def _check_task(task, n, bucket):
    assert task.n_arms == n
    lo, hi = tasks.BUCKETS[bucket]
    assert tasks.bucket_of(task.difficulty) == bucket and lo <= task.difficulty <= hi
    assert task.difficulty == pytest.approx(tasks.difficulty(task.base_poses[:, :2]))
    xy = task.base_poses[:, :2]
    assert np.all(np.linalg.norm(xy[:, None] - xy[None], axis=-1)[np.triu_indices(n, 1)] > 0.3)
    for q in (task.start_config, task.goal_config):
        assert collision.first_collision(collision.arm_segments(q, task.base_poses)[:, None]) is None
        assert np.all(np.abs(q) <= 2 * np.pi) and np.all(np.abs(q[:, 2]) <= np.pi)
    np.testing.assert_allclose(task.target_eff_poses, kinematics.ee_pose(task.goal_config, task.base_poses))
    assert task.sampler["name"] == "random_walk" and task.sampler["step_scale"] > 0


@pytest.mark.parametrize("n", range(3, 9))
@pytest.mark.parametrize("bucket", ["easy", "medium", "hard"])
def test_20_tasks_fill_every_cell(n, bucket):
    made = list(tasks.generate_tasks(n, bucket, 20, seed=7))
    assert len(made) == 20 and len({t.id for t in made}) == 20
    for task in made:
        _check_task(task, n, bucket)


@pytest.mark.parametrize("n", [10, 12, 16])
@pytest.mark.parametrize("bucket", ["easy", "medium", "hard"])
def test_teams_beyond_the_paper_fill_every_cell_with_their_own_step_scale(n, bucket):
    made = list(tasks.generate_tasks(n, bucket, 3, seed=7))
    for task in made:
        _check_task(task, n, bucket)
        assert task.sampler["step_scale"] == tasks.STEP_SCALES[(n, bucket)] > 1.0


def test_task_sets_are_reproducible_and_nest():
    a = list(tasks.generate_tasks(3, "hard", 3, seed=1))
    b = list(tasks.generate_tasks(3, "hard", 5, seed=1))
    for x, y in zip(a, b):
        assert x.to_json() == y.to_json()
    c = next(tasks.generate_tasks(3, "hard", 1, seed=2))
    d = next(tasks.generate_tasks(3, "hard", 1, seed=1, split="train"))
    assert c.to_json()["base_poses"] != a[0].to_json()["base_poses"]
    assert d.to_json()["base_poses"] != a[0].to_json()["base_poses"]


def test_a_request_that_cannot_fill_says_so():
    with pytest.raises(TaskError, match="within 50 draws"):
        tasks.sample_layout(np.random.default_rng(0), 8, 0.0, 0.35, scale=1.0, max_draws=50)
    with pytest.raises(TaskError, match="only 'easy'"):
        next(tasks.generate_tasks(1, "hard", 1, seed=0))


def test_task_files_round_trip(tmp_path):
    task = next(tasks.generate_tasks(4, "medium", 1, seed=3))
    path = tasks.save_task(task, tmp_path)
    raw = json.loads(path.read_text())
    assert set(raw) >= {"base_poses", "start_config", "goal_config", "target_eff_poses",
                        "ur5_count", "difficulty", "id"}
    assert len(raw["base_poses"][0]) == 2 and len(raw["base_poses"][0][1]) == 4  # [[xyz], [xyzw]]
    back = tasks.load_task(path)
    assert back.to_json() == task.to_json()


def test_dgmap_spellings_load_as_they_are(tmp_path):
    task = next(tasks.generate_tasks(3, "easy", 1, seed=3))
    raw = task.to_json()
    raw["target_eef_poses"] = raw.pop("target_eff_poses")
    raw["arm_count"] = raw.pop("ur5_count")
    del raw["sampler"]
    (tmp_path / "foreign.json").write_text(json.dumps(raw))
    back = tasks.load_task(tmp_path / "foreign.json")
    np.testing.assert_allclose(back.target_eff_poses, task.target_eff_poses)
    assert back.n_arms == 3 and not back.start_in_collision


def _colliding_raw():
    task = next(tasks.generate_tasks(3, "hard", 1, seed=3))
    raw = task.to_json()
    raw["base_poses"][1] = [raw["base_poses"][0][0], raw["base_poses"][0][1]]  # two arms in one spot
    for key in ("start_config", "goal_config", "target_eff_poses"):  # arm 1 a copy of arm 0
        raw[key][1] = raw[key][0]
    return raw


def test_a_foreign_file_in_collision_loads_with_a_warning_and_a_flag(tmp_path):
    raw = _colliding_raw()
    del raw["sampler"]
    (tmp_path / "ha.json").write_text(json.dumps(raw))
    with pytest.warns(UserWarning, match="start is in collision"):
        task = tasks.load_task(tmp_path / "ha.json")
    assert task.start_in_collision


def _bad(raw, key, value):
    raw = dict(raw)
    if value is KeyError:
        del raw[key]
    else:
        raw[key] = value
    return raw


@pytest.fixture(scope="module")
def good_raw():
    return next(tasks.generate_tasks(3, "medium", 1, seed=5)).to_json()


@pytest.mark.parametrize("key, value, message", [
    ("start_config", KeyError, "missing"),
    ("base_poses", KeyError, "missing"),
    ("ur5_count", 4, "says 4 arms, but the arrays hold 3"),
    ("start_config", [[0.0] * 6] * 2, r"expected shape \(3, 6\)"),
    ("goal_config", [[0.0] * 5] * 3, r"expected shape \(3, 6\)"),
    ("start_config", [[float("nan")] * 6] * 3, "NaN"),
    ("target_eff_poses", [[[0, 0, 0], [0, 0, 0, 0]]] * 3, "zero norm"),
    ("difficulty", "hard", "finite number"),
    ("ur5_count", 0, "positive integer"),
    ("start_config", [[9.0] * 6] * 3, "joint limits"),
])
def test_malformed_tasks_raise_one_error_naming_file_and_field(tmp_path, good_raw, key, value, message):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(_bad(good_raw, key, value)))
    with pytest.raises(TaskError, match=message) as err:
        tasks.load_task(path)
    assert str(path) in str(err.value) and f"'{key}'" in str(err.value)


def test_our_own_task_in_collision_is_an_error(tmp_path):
    path = tmp_path / "ours.json"
    path.write_text(json.dumps(_colliding_raw()))
    with pytest.raises(TaskError, match="start_config.*collision"):
        tasks.load_task(path)


def test_unknown_difficulty_is_a_named_error():
    with pytest.raises(TaskError, match="unknown difficulty 'insane'"):
        next(tasks.generate_tasks(3, "insane", 1, seed=0))


def test_cli_writes_tasks_and_resumes(tmp_path, capsys):
    args = ["tasks", "--arms", "3", "--difficulty", "hard", "--count", "2", "--seed", "4",
            "--out", str(tmp_path), "--quiet"]
    assert cli.main(args) == 0
    files = sorted(tmp_path.glob("*.json"))
    assert len(files) == 2
    first = files[0].read_text()
    files[1].unlink()  # as if the run had stopped after one task
    assert cli.main(args) == 0
    assert files[0].read_text() == first and files[1].exists()


def test_cli_bad_input_exits_nonzero_with_one_message_and_no_traceback(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    for argv in (["tasks", "--arms", "3", "--difficulty", "insane", "--count", "1", "--out", "x"],
                 ["tasks", "--arms", "0", "--difficulty", "easy", "--count", "1", "--out", "x"],
                 ["tasks", "--arms", "1", "--difficulty", "hard", "--count", "1", "--out", str(tmp_path)]):
        proc = subprocess.run([sys.executable, "-m", "dgmap.cli", *argv], capture_output=True, text=True)
        assert proc.returncode != 0
        assert "Traceback" not in proc.stderr and "error" in proc.stderr


def test_interrupted_writes_leave_no_half_written_file(tmp_path, monkeypatch):
    def fail(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(io.os, "replace", fail)
    with pytest.raises(KeyboardInterrupt):
        io.atomic_write_json(tmp_path / "task.json", {"a": 1})
    assert list(tmp_path.iterdir()) == []


def _ha_file(tmp_path, name, **overrides):
    """A task file in Ha et al.'s layout (environment/tasks.py ``Task.to_json``): their generator
    samples start_config, goal_config and start_goal_config, and the target is FK of the last."""
    task = next(tasks.generate_tasks(3, "medium", 1, seed=6))
    unrelated = tasks.sample_configs(np.random.default_rng(1), task.base_poses)  # a third sample
    path = tmp_path / f"{name}.json"

    def poses(p):
        return [[x[:3].tolist(), x[3:].tolist()] for x in p]

    raw = {"target_eff_poses": poses(task.target_eff_poses),
           "start_goal_config": task.goal_config.tolist(), "start_config": task.start_config.tolist(),
           "goal_config": unrelated.tolist(), "base_poses": poses(task.base_poses),
           "difficulty": task.difficulty, "dynamic_speed": None, "ur5_count": 3, "id": name,
           "task_path": f"/their/benchmark/{name}.json", **overrides}
    raw = {k: v for k, v in raw.items() if v is not KeyError}
    path.write_text(json.dumps(raw))
    return path, task, unrelated


def _misses(q, task):
    ee = kinematics.ee_pose(q, task.base_poses)
    return (np.linalg.norm(ee[:, :3] - task.target_eff_poses[:, :3], axis=-1),
            kinematics.rotation_distance(ee[:, 3:], task.target_eff_poses[:, 3:]))


def test_ha_et_al_files_take_the_goal_from_start_goal_config(tmp_path):
    path, task, unrelated = _ha_file(tmp_path, "ha_task_0")
    assert _misses(unrelated, task)[0].min() > 0.03  # their goal_config is not the target's
    loaded = tasks.load_task(path)
    np.testing.assert_array_equal(loaded.goal_config, task.goal_config)
    pos, rot = _misses(loaded.goal_config, task)
    assert pos.max() < 1e-9 and rot.max() < 1e-6
    assert loaded.id == "ha_task_0"


@pytest.mark.parametrize("start_goal", [KeyError, [None, None, None]])
def test_a_goal_config_that_misses_the_target_is_replaced_by_ik_with_a_warning(tmp_path, start_goal):
    from dgmap.world.env import World

    path, task, _ = _ha_file(tmp_path, "no_start_goal", start_goal_config=start_goal)
    with pytest.warns(UserWarning, match=rf"{path}: for arms \[0, 1, 2\] neither") as record:
        loaded = tasks.load_task(path)
    assert len(record) == 1
    assert loaded.goal_config is None
    with World(loaded) as world:
        pos, rot = _misses(world.goal_config, task)
    assert pos.max() < 1e-3 and rot.max() < 1e-2  # IK seeded at home reaches the target


def test_each_arm_takes_whichever_config_reaches_its_target(tmp_path):
    path, task, unrelated = _ha_file(tmp_path, "mixed")
    raw = json.loads(path.read_text())
    raw["start_goal_config"][1] = None
    raw["goal_config"][1] = task.goal_config[1].tolist()  # arm 1: only goal_config matches
    path.write_text(json.dumps(raw))
    loaded = tasks.load_task(path)
    np.testing.assert_array_equal(loaded.goal_config, task.goal_config)
    raw["start_goal_config"] = [[9.0] * 6] * 3
    path.write_text(json.dumps(raw))
    with pytest.raises(TaskError, match="start_goal_config.*joint limits"):
        tasks.load_task(path)


def _ha_frames_file(tmp_path, name, rng, n=3):
    """A task file in Ha et al.'s frames and layout, made from their definitions and not the
    kit's kinematics: base_poses of ur_description's base_link, target_eff_poses = the pose of
    their ee_link (ur_description's joint chain plus their ee_fixed_joint) at start_goal_config,
    goal_config an unrelated sample, no 'sampler' and no 'frames' key."""
    from dgmap.world import ur5_mesh

    yaw = rng.uniform(0, 2 * np.pi, n)
    xy = np.stack([np.arange(n) * 1.2, np.zeros(n)], -1)
    bases = np.concatenate([xy, np.zeros((n, 1)), np.zeros((n, 2)), np.sin(yaw / 2)[:, None],
                            np.cos(yaw / 2)[:, None]], -1)
    start, start_goal, unrelated = (tasks.sample_configs(rng, bases) for _ in range(3))
    targets = []
    for b, q in zip(bases, start_goal):
        world = kinematics.pose_to_matrix(b) @ ur5_mesh.ee_frame(q)
        targets.append(kinematics.matrix_to_pose(world))
    raw = {"ur5_count": n, "difficulty": 0.0, "id": name,
           "base_poses": [[b[:3].tolist(), b[3:].tolist()] for b in bases],
           "start_config": start.tolist(), "goal_config": unrelated.tolist(),
           "start_goal_config": start_goal.tolist(),
           "target_eff_poses": [[t[:3].tolist(), t[3:].tolist()] for t in targets]}
    path = tmp_path / f"{name}.json"
    path.write_text(json.dumps(raw))
    return path, bases, start_goal, np.array(targets)


def test_files_in_ha_et_als_frames_load_as_they_are(tmp_path, rng):
    import warnings

    path, bases, start_goal, targets = _ha_frames_file(tmp_path, "ha_frames", rng)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no IK fallback, no conversion
        task = tasks.load_task(path)
    np.testing.assert_array_equal(task.goal_config, start_goal)
    ee = kinematics.ee_pose(task.goal_config, task.base_poses)  # the kit's EE where they put it
    np.testing.assert_allclose(ee[:, :3], targets[:, :3], atol=1e-9)
    assert kinematics.rotation_distance(ee[:, 3:], targets[:, 3:]).max() < 1e-6
    np.testing.assert_allclose(task.base_poses[:, :3], bases[:, :3])


def test_a_kit_file_in_the_earlier_frames_is_converted_with_a_warning(tmp_path):
    task = next(tasks.generate_tasks(3, "medium", 1, seed=3))
    raw = task.to_json()
    del raw["frames"]
    # the earlier kit: DH base poses (base_link turned by pi) and some other targets
    turn = kinematics.matrix_to_pose(np.diag([-1.0, -1.0, 1.0, 1.0]))
    old_bases = kinematics.compose_poses(task.base_poses, np.broadcast_to(turn, (3, 7)))
    raw["base_poses"] = [[b[:3].tolist(), b[3:].tolist()] for b in old_bases]
    raw["target_eff_poses"] = [[[0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0]]] * 3
    (tmp_path / "old.json").write_text(json.dumps(raw))
    with pytest.warns(UserWarning, match="earlier frames"):
        back = tasks.load_task(tmp_path / "old.json")
    np.testing.assert_allclose(back.base_poses, task.base_poses, atol=1e-12)
    np.testing.assert_allclose(back.target_eff_poses, task.target_eff_poses, atol=1e-9)
    raw["frames"] = "dh/tool"
    (tmp_path / "odd.json").write_text(json.dumps(raw))
    with pytest.raises(TaskError, match="unknown frames"):
        tasks.load_task(tmp_path / "odd.json")


def test_a_folder_with_subfolders_loads_with_unique_ids(tmp_path, rng):
    for sub in ("4", "6"):
        (tmp_path / sub).mkdir()
        _ha_frames_file(tmp_path / sub, "0", rng, n=2)
    loaded = tasks.load_tasks(tmp_path)
    assert [t.id for t in loaded] == ["4-0", "6-0"]


def test_the_conflict_suite_keeps_test_tasks_whose_own_expert_plans_collide():
    """`dgmap tasks --suite conflict`: a kept task is the test task of the same id, its arms'
    single-arm expert plans collide side by side, and every draw before it was refused for a
    reason (no conflict, or no expert plan); the draw does not depend on anything but the seed."""
    from dgmap.data import collect
    from dgmap.experiments import suites

    draw = suites.conflict_tasks(3, "medium", 1, seed=0)
    (task,) = draw.kept
    assert draw.drawn == draw.no_conflict + draw.no_plan + 1 and 0 < draw.share < 1
    index = int(task.id.rsplit("-", 1)[1])
    same = list(tasks.generate_tasks(3, "medium", index + 1, seed=0, split="test"))[-1]
    assert same.id == task.id and np.array_equal(same.start_config, task.start_config)
    q, hit = collect.independent_plans(task, np.random.default_rng([0, 3, index, 1]))
    assert hit is not None and 0 < hit < q.shape[1]
    again = suites.conflict_tasks(3, "medium", 1, seed=0)
    assert again.kept[0].id == task.id and again.drawn == draw.drawn
    with pytest.raises(TaskError, match="at least 2 arms"):
        suites.conflict_tasks(1, "easy", 1)


def test_ha_et_al_files_load_as_their_loader_reads_them_and_the_run_names_what_it_ignored(tmp_path):
    """Their loader reads four keys (and start_goal_config, difficulty, dynamic_speed when
    present), takes the id from the file's name and ignores every other key; their TaskLoader
    skips names with "config". A folder of such files without ur5_count or id, with a key of
    their fork, a symlinked file and a symlinked folder loads, each id its link's own name, and
    names the ignored key once; a key that changes the world (obstacles) is refused by name;
    dynamic_speed is kept as written (informational), a value of another kind refused."""
    import warnings

    folder = tmp_path / "theirs"
    folder.mkdir()
    path, task, _ = _ha_file(folder, "7", ur5_count=KeyError, id=KeyError, difficulty=KeyError,
                             camera_seed=3)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    other, _, _ = _ha_file(elsewhere, "target", ur5_count=KeyError, id="not-its-name")
    (folder / "linked.json").symlink_to(other)
    (folder / "sub").symlink_to(elsewhere, target_is_directory=True)
    (folder / "env_config.json").write_text("{}")          # not a task, by their rule
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        loaded = tasks.load_tasks(folder)
    assert [t.id for t in loaded] == ["7", "linked", "sub-target"]
    assert loaded[0].n_arms == 3 and loaded[0].difficulty == pytest.approx(task.difficulty)
    named = [str(w.message) for w in caught if "ignored keys" in str(w.message)]
    assert len(named) == 1 and "'camera_seed' (1 file)" in named[0] and "task_path" not in named[0]
    assert loaded[0].ignored == ("camera_seed",) and loaded[1].ignored == ()
    bad, _, _ = _ha_file(tmp_path, "with_obstacles", obstacles=[{"urdf": "box.urdf"}])
    with pytest.raises(TaskError, match="'obstacles'.*not supported"):
        tasks.load_task(bad)
    assert tasks.load_task(_ha_file(tmp_path, "empty_obstacles", obstacles=[])[0]).n_arms == 3
    moving, _, _ = _ha_file(tmp_path, "moving", dynamic_speed=0.1)
    assert tasks.load_task(moving).dynamic_speed == 0.1
    odd, _, _ = _ha_file(tmp_path, "odd_speed", dynamic_speed="fast")
    with pytest.raises(TaskError, match="'dynamic_speed'"):
        tasks.load_task(odd)


def test_the_benchmark_loads_their_folder_and_names_what_it_ignored_once(tmp_path):
    from dgmap.experiments import benchmark

    folder = tmp_path / "theirs"
    folder.mkdir()
    for name in ("0", "1"):
        _ha_file(folder, name, ur5_count=KeyError, id=KeyError, rendering=True)
    with pytest.warns(UserWarning, match=r"'rendering' \(2 files\)") as record:
        ids = benchmark.check_task_files(tasks.task_files(folder), folder)
    assert sorted(ids.values()) == ["0", "1"]
    assert sum("ignored keys" in str(w.message) for w in record) == 1


def test_a_folder_with_starts_in_the_capsules_margin_is_named_in_one_warning(tmp_path):
    import warnings

    from conftest import two_mm_start

    for k in range(2):
        (tmp_path / f"margin{k}.json").write_text(json.dumps(two_mm_start(task_seed=5 + k).to_json()))
    tasks.save_task(next(tasks.generate_tasks(1, "easy", 1, seed=9)), tmp_path)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        loaded = tasks.load_tasks(tmp_path)
    said = [str(w.message) for w in caught if issubclass(w.category, tasks.StartContactWarning)]
    assert len(said) == 1 and "2 of 3 task files start in contact" in said[0]
    assert sum(t.start_in_collision for t in loaded) == 2
