"""The planner on one's own arms: the README's example, `dgmap plan`, and their bad input."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import dgmap
from dgmap.errors import DgmapError, TaskError
from dgmap.world import kinematics, ur5

ROOT = Path(__file__).resolve().parents[1]


def _readme_example() -> str:
    text = (ROOT / "README.md").read_text()
    section = text[text.index("## Planning for your own arms"):]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


@pytest.fixture(scope="module")
def example(tmp_path_factory):
    """The README's example as written, run in a fresh folder (so its runs/my_arms lands there)."""
    here = tmp_path_factory.mktemp("example")
    code = _readme_example()
    assert len(code.strip().splitlines()) <= 12
    namespace: dict = {}
    cwd = os.getcwd()
    os.chdir(here)
    try:
        exec(compile(code, "README.md", "exec"), namespace)
    finally:
        os.chdir(cwd)
    return here, namespace


def test_the_readme_example_plans_both_arms_to_their_targets_and_saves_the_episode(example):
    here, ns = example
    result = ns["result"]
    assert result.success and result.record["collision"] is None
    assert result.record["recheck_first_collision"] is None   # PyBullet on the meshes agrees
    traj = result.trajectory
    assert traj.shape[1:] == (2, 6) and np.allclose(traj[0], ns["start"])
    reached = kinematics.ee_pose(traj[-1], ns["bases"])
    assert np.linalg.norm(reached[:, :3] - ns["targets"][:, :3], axis=-1).max() <= 0.03
    assert np.abs(np.diff(traj, axis=0)).max() <= 0.02 + 1e-9      # the world's clip per step
    saved = here / "runs" / "my_arms"
    assert np.array_equal(np.load(saved / "trajectory.npz")["trajectory"], traj)
    assert json.loads((saved / "record.json").read_text())["steps"] == len(traj) - 1


def test_dgmap_plan_writes_a_trajectory_a_record_and_a_recording_rerun_verifies(example, tmp_path):
    here, ns = example
    task = here / "runs" / "my_arms" / "task.json"
    done = subprocess.run([sys.executable, "-m", "dgmap.cli", "plan", str(task), "--out", str(tmp_path / "p"),
                           "--export", "csv"], cwd=tmp_path, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "success" in done.stdout
    record = json.loads((tmp_path / "p" / "record.json").read_text())
    executed = np.load(tmp_path / "p" / "trajectory.npz")["trajectory"]
    assert record["success"] and record["steps"] == len(executed) - 1
    from dgmap import export  # the controller's files: a t column, arm<i>/<joint> columns, JointTrajectory JSON

    names, rows = export.read_csv(tmp_path / "p" / "trajectory.csv")
    assert names[:2] == ["arm0/shoulder_pan_joint", "arm0/shoulder_lift_joint"] and len(names) == 12
    assert rows[0, 0] == 0.0 and np.all(np.diff(rows[:, 0]) > 0)
    np.testing.assert_allclose(rows[-1, 1:], executed[-1].ravel(), atol=1e-8)
    jt = json.loads((tmp_path / "p" / "trajectory.json").read_text())
    assert jt["joint_names"] == names and len(jt["points"]) == len(rows)
    assert export.meta(tmp_path / "p" / "trajectory.meta.json")["check"]["ok"]
    rerun = Path(sys.executable).with_name("rerun")
    verified = subprocess.run([str(rerun), "rrd", "verify", str(tmp_path / "p" / "episode.rrd")],
                              capture_output=True, text=True, env={**os.environ, "RERUN_ANALYTICS": "false"})
    assert verified.returncode == 0, verified.stderr[-2000:]


def test_plan_names_what_is_wrong_with_its_input():
    bases = np.array([[0, 0, 0, 0, 0, 0, 1], [0.9, 0, 0, 0, 0, 1, 0]])
    start = np.tile(ur5.HOME, (2, 1))
    targets = kinematics.ee_pose(start, bases)
    with pytest.raises(DgmapError, match="missing target_poses"):
        dgmap.plan(base_poses=bases, start_config=start)
    with pytest.raises(DgmapError, match="not both"):
        dgmap.plan("some_task.json", base_poses=bases)
    with pytest.raises(TaskError, match="start_config"):
        dgmap.plan(base_poses=bases, start_config=start[:1], target_poses=targets)
    on_top = bases.copy()
    on_top[1, :3] = 0.05                 # the second arm's base inside the first
    with pytest.raises(TaskError, match="collision"):
        dgmap.plan(base_poses=on_top, start_config=start, target_poses=targets)


def test_a_start_2_mm_over_the_floor_on_the_meshes_is_backed_out_and_solved_by_the_default_planner():
    """The capsules call it in contact (1.2 mm into the floor), the meshes clear: the kit backs it
    out the same for every planner, then plans; the record says the meshes judged it."""
    from conftest import two_mm_start

    record = dgmap.plan(two_mm_start(), recheck=False).record  # such an episode is rechecked anyway
    assert record["start_contact"] == "capsules" and record["judged_by"] == "meshes"
    assert 1 <= record["clear_steps"] <= 3 and record["recheck_first_collision"] is None
    assert record["success"] and record["collision"] is None


def test_a_start_in_contact_on_the_meshes_too_ends_at_once_and_is_counted_apart():
    from dgmap.experiments import benchmark
    from dgmap.world import tasks

    raw = next(tasks.generate_tasks(1, "easy", 1, seed=5)).to_json()
    raw.pop("sampler"), raw.pop("frames")
    raw["start_config"] = [[-np.pi, 0.3, -1.2, -1.5, -np.pi / 2, 0.0]]  # 10 cm into the floor
    with pytest.warns(UserWarning, match="ground collision"):
        task = tasks.parse_task(raw, "deep.json")
    record = dgmap.plan(task, planner="no-search").record
    assert record["start_contact"] == "meshes" and not record["success"] and record["steps"] == 0
    kept, apart = benchmark.counted([record, dict(record, start_contact="capsules")])
    assert apart == 1 and len(kept) == 1


def test_the_pair_escape_moves_a_parked_arm_aside_in_a_standoff(tmp_path):
    """A crowded 2-arm task where the arm short of its target meets the other parked at its own,
    call after call: with the pair escape both get a two-arm BiRRT's steps and the task is
    solved; without it (the default) no escape is offered and the episode runs to the limit."""
    from dgmap.world import tasks

    task = list(tasks.generate_tasks(2, "crowded", 27, seed=0))[26]
    plain = dgmap.plan(task, options={"max_nodes": 150}, recheck=False).record
    result = dgmap.plan(task, options={"max_nodes": 150, "pair_escape": 2}, recheck=False, record_search=True)
    escaped = result.record
    assert plain["pair_escapes"] == 0 and not plain["success"] and plain["steps"] == 400
    assert escaped["pair_escapes"] >= 1 and escaped["success"] and escaped["collision"] is None
    # its recording holds the search of every call: candidates, Repair's plans, the contacts met
    assert len(result.search) == escaped["calls"]
    assert any(len(s["conflicts"]) for _, s in result.search) and any(any(s["repair"]) for _, s in result.search)
    from rerun.chunk import RrdReader

    path = result.save(tmp_path)["recording"]
    paths = {c.entity_path for c in RrdReader(path).stream().to_chunks()}
    assert {"/plans/arm0", "/plans/arm1", "/plans/conflicts", "/world/arm0/links/ee_link"} <= paths
