"""DG-MAP on your own arms: one call from base poses, start configurations and target poses (or
a task file) to the executed joint trajectory and the episode's record.

    import numpy as np
    import dgmap

    result = dgmap.plan(base_poses=[[0, 0, 0, 0, 0, 0, 1], [0.9, 0, 0, 0, 0, 1, 0]],
                        start_config=np.zeros((2, 6)), target_poses=targets)
    result.success, result.trajectory.shape   # (True, (T + 1, 2, 6))
    result.save("runs/mine")                  # trajectory.npz, record.json, episode.rrd

The convention is the kit's one, Ha et al.'s: each arm's pose is that of its UR5 ``base_link``
in the world, each target that of its ``ee_link`` (the flange's frame turned as theirs, 0.0477 m
out to the end effector's tip), both as x, y, z in metres then the quaternion x, y, z, w; a
configuration is the six joint angles in radians. The goal configurations come from IK unless
given. The shipped cpu models plan by default, found from any working folder; ``planner`` takes
any name of ``dgmap benchmark --planner`` (or a planner made by
:func:`dgmap.experiments.benchmark.make_planner`, to plan many tasks without reloading it).
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dgmap.errors import DgmapError, TaskError
from dgmap.experiments import benchmark
from dgmap.io import atomic_write_json
from dgmap.planner import Episode, run_episode
from dgmap.world import tasks as tasks_mod
from dgmap.world.config import WorldConfig


@dataclass
class PlanResult:
    """What :func:`plan` did: the task as planned, the executed trajectory ``(T + 1, N, 6)``
    (the start first), the benchmark's record of the episode and the episode itself."""

    task: tasks_mod.Task
    trajectory: np.ndarray
    record: dict
    episode: Episode
    search: list = field(default_factory=list)
    """With ``plan(..., record_search=True)``: ``(step, planning_snapshot)`` of every DG-MAP call
    (:func:`dgmap.viz.recording.planning_snapshot`), which :meth:`save` puts in the recording."""

    @property
    def success(self) -> bool:
        return self.record["success"]

    def save(self, out: str | Path) -> dict[str, Path]:
        """Write ``trajectory.npz`` (trajectory, base poses, targets), ``record.json``,
        ``task.json`` and ``episode.rrd`` (the arms' meshes' capsules over the episode, for
        ``rerun episode.rrd``) into the folder ``out``; returns their paths."""
        from dgmap.viz import recording

        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        paths = {"trajectory": out / "trajectory.npz", "record": out / "record.json",
                 "task": out / "task.json", "recording": out / "episode.rrd"}
        tmp = out / ".trajectory.tmp.npz"
        np.savez_compressed(tmp, trajectory=self.trajectory, base_poses=self.task.base_poses,
                            targets=self.task.target_eff_poses)
        os.replace(tmp, paths["trajectory"])
        atomic_write_json(paths["record"], self.record)
        atomic_write_json(paths["task"], self.task.to_json())
        r = self.record
        outcome = ("success" if r["success"] else "failed: " + ((r.get("collision") or {}).get("kind")
                   or r.get("error") or "step limit")) + f" after {r['steps']} steps"
        recording.save_episode(paths["recording"], self.task, self.trajectory,
                               calls=self.episode.calls if self.episode is not None else (),
                               outcome=outcome, search=self.search)
        return paths

    def export(self, out: str | Path, fmt: str = "csv", **retiming) -> dict[str, Path]:
        """Write the executed trajectory for a controller into the folder ``out``: retimed under
        the UR5's velocity limits and an acceleration limit (all arms on one time law), re-checked
        (limits, time stamps, the path, the kit's continuous collision check and the meshes), as
        ``trajectory.csv`` (``t`` in seconds, a column per ``arm<i>/<joint>``), ``trajectory.json``
        (a ``trajectory_msgs/JointTrajectory``'s fields) and ``trajectory.meta.json`` (base poses,
        limits, the re-check); :func:`dgmap.export.export`. ``fmt``: ``csv`` (the only one: the
        JSON comes with it). ``retiming``: ``rate`` (Hz), ``acceleration`` (rad/s^2)."""
        from dgmap import export

        if fmt != "csv":
            raise export.ExportError(f"unknown export format {fmt!r}: expected 'csv'")
        return export.export(out, self.trajectory, self.task.base_poses, **retiming)


def task_of(task=None, *, base_poses=None, start_config=None, target_poses=None, goal_config=None,
            task_id: str = "my-task") -> tasks_mod.Task:
    """The :class:`~dgmap.world.tasks.Task` of :func:`plan`'s arguments: ``task`` (a Task, a
    task file's path or its dictionary) or the arrays, checked as a task file is (shapes, joint
    limits, a start in collision), each problem one :class:`~dgmap.errors.TaskError`."""
    arrays = {"base_poses": base_poses, "start_config": start_config, "target_eff_poses": target_poses}
    given = [k for k, v in arrays.items() if v is not None]
    if task is not None:
        if given or goal_config is not None:
            raise DgmapError("plan: give a task or its arrays (base_poses, start_config, "
                             "target_poses), not both")
        if isinstance(task, tasks_mod.Task):
            return task
        if isinstance(task, dict):
            return tasks_mod.parse_task(task, task_id)
        return tasks_mod.load_task(task)
    missing = [{"target_eff_poses": "target_poses"}.get(k, k) for k, v in arrays.items() if v is None]
    if missing:
        raise DgmapError(f"plan: missing {', '.join(missing)} (or give a task)")
    raw = {k: np.asarray(v, dtype=float).tolist() for k, v in arrays.items()}
    raw["ur5_count"] = len(raw["base_poses"])
    if goal_config is not None:
        raw["goal_config"] = np.asarray(goal_config, dtype=float).tolist()
    # arrays given here are the caller's own: a start in collision is an error, not a warning
    return tasks_mod.parse_task(raw, task_id, strict_start=True)


def plan(task=None, *, base_poses=None, start_config=None, target_poses=None, goal_config=None,
         planner="dgmap", options: dict | None = None, checkpoints: str | Path | None = None,
         profile: str = "cpu", max_steps: int = 400, recheck: bool = True,
         record_search: bool = False) -> PlanResult:
    """Plan and execute one task in the kit's world (the receding-horizon loop until every arm
    is at its target, a collision or ``max_steps`` control steps at 20 Hz) and return a
    :class:`PlanResult`. ``options``: the planner's settings, as ``dgmap benchmark --option``
    (samples, denoise_steps, timeout, ...). ``recheck``: replay the executed states through
    PyBullet on the real meshes (the record's ``recheck_first_collision``)."""
    the_task = task_of(task, base_poses=base_poses, start_config=start_config,
                       target_poses=target_poses, goal_config=goal_config)
    name = planner if isinstance(planner, str) else type(planner).__name__
    made = benchmark.make_planner(planner, checkpoints, profile, options) if isinstance(planner, str) else planner
    world = WorldConfig(max_steps=max_steps)
    t0 = time.perf_counter()
    search = []

    def on_call(world_now, planner_now, call):
        last = getattr(planner_now, "last", None)
        if getattr(last, "candidates", None) is not None:
            from dgmap.viz import recording

            search.append((world_now.steps, recording.planning_snapshot(last)))

    ep = run_episode(made, the_task, world, on_call=on_call if record_search else None)
    wall = time.perf_counter() - t0
    # a start in contact under the capsules (a foreign file's) is judged by the meshes: rechecked always
    first = (benchmark.recheck_episode(the_task, ep, world.margin)
             if recheck or ep.start_contact == "capsules" else None)
    record = benchmark.episode_record(name, the_task, ep, wall, ep.error, first)
    return PlanResult(the_task, ep.trajectory, json.loads(json.dumps(record)), ep, search)
