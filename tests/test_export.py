"""The controller's export (dgmap.export): retimed under the limits, on the executed path, re-checked."""

import json

import numpy as np
import pytest

from dgmap import export
from dgmap.data.expert import BiRRTConfig, JointSpace, birrt, path_to_actions
from dgmap.world import tasks
from dgmap.world.env import World


@pytest.fixture(scope="module")
def executed():
    """A 3-arm test task executed by the expert (BiRRT in the joint space of all arms) in the
    kit's world: its 20 Hz states and base poses."""
    task = next(tasks.generate_tasks(3, "medium", 1, seed=2))
    space = JointSpace(task.base_poses, BiRRTConfig(max_iters=3000))
    found = birrt(task.start_config, task.goal_config, space, np.random.default_rng(0))
    assert found.ok
    with World(task) as world:
        roll = world.rollout(path_to_actions(found.path, world.config.max_joint_step))
    assert roll.success
    return roll.states, task.base_poses


def test_the_retimed_law_keeps_the_limits_the_path_and_the_clearance(executed):
    traj, base = executed
    law = export.retime(traj)
    report = export.check(law, traj, base)
    assert report["ok"], report
    assert report["max_velocity_ratio"] <= 1 + 1e-9 and report["max_acceleration_ratio"] <= 1 + 1e-9
    assert report["max_path_deviation_rad"] <= export.PATH_TOLERANCE and report["ends_at_rest"]
    assert np.allclose(np.diff(law.t)[:-1], 1 / export.CONTROL_RATE)      # 125 Hz samples
    np.testing.assert_allclose(law.q[0], traj[0], atol=1e-12)
    np.testing.assert_allclose(law.q[-1], traj[-1], atol=1e-12)


def test_the_check_says_no_to_a_law_too_fast_off_the_path_or_in_contact(executed):
    traj, base = executed
    law = export.retime(traj)
    fast = export.Retimed(law.t / 2, law.q, law.qd * 2, law.qdd * 4, law.velocity, law.acceleration, 1.0)
    report = export.check(fast, traj, base, meshes=False)
    assert not report["ok"] and report["max_acceleration_ratio"] > 3.9
    off = export.Retimed(law.t, law.q + 0.01, law.qd, law.qdd, law.velocity, law.acceleration, 1.0)
    assert export.check(off, traj, base, meshes=False)["max_path_deviation_rad"] > 0.009
    crossed = np.array(base)
    crossed[1, :3] = crossed[0, :3]          # the second arm's base on the first's: every sample in contact
    inside = export.check(law, traj, crossed)
    assert not inside["ok"] and inside["capsule_collision"] is not None
    assert inside["mesh_collision_sample"] == 0
    with pytest.raises(export.ExportError, match="fails its re-check"):
        export.export("unused", traj, crossed)


def test_the_export_writes_a_csv_and_the_fields_of_a_joint_trajectory(executed, tmp_path):
    traj, base = executed
    paths = export.export(tmp_path, traj, base, rate=50.0)
    names, rows = export.read_csv(paths["csv"])
    assert names == [f"arm{i}/{j}" for i in range(3) for j in export.JOINT_NAMES]
    assert rows.shape[1] == 1 + 18 and np.all(np.diff(rows[:, 0]) > 0)
    jt = json.loads(paths["json"].read_text())
    first, last = jt["points"][0], jt["points"][-1]
    assert first["time_from_start"] == {"sec": 0, "nanosec": 0} and last["velocities"] == [0.0] * 18
    t_last = last["time_from_start"]["sec"] + last["time_from_start"]["nanosec"] / 1e9
    assert t_last == pytest.approx(rows[-1, 0], abs=1e-6)
    meta = export.meta(paths["meta"])
    assert meta["rate_hz"] == 50.0 and meta["acceleration_limits_rad_s2"] == [1.4] * 6
    assert meta["velocity_limits_rad_s"] == [3.15, 3.15, 3.15, 3.2, 3.2, 3.2] and meta["check"]["ok"]
    with pytest.raises(export.ExportError, match="trajectory must be finite"):
        export.retime(np.zeros((5, 2)))
