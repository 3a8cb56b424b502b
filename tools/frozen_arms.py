"""The failures of a DG-MAP benchmark run where one arm stood still to the end, and why.

    python tools/frozen_arms.py RUN TASKS      # RUN: a `dgmap benchmark` folder; TASKS: its task folder

For every failed episode, the arms short of their target that did not move in the last 50
executed steps; for each such arm, from its last state: how many of 50 fresh single-arm samples
(the planner's sampler) are free of the arm itself and the floor, and whether a straight joint
line to its goal configuration is (both over one horizon, checked as the planner checks its
candidates). The figures of docs/planner.md, "The solo escape".
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from dgmap.experiments.benchmark import make_planner
from dgmap.planner.cost import segment_states
from dgmap.world import collision
from dgmap.world.env import World
from dgmap.world.tasks import load_task

STILL = 50
SAMPLES = 50


def solo_free(q0: np.ndarray, base: np.ndarray, actions: np.ndarray, step: float) -> np.ndarray:
    """Whether each segment ``(B, T, 6)`` from ``q0`` stays clear of the arm itself and the floor."""
    states = segment_states(q0, actions, step)
    checker = collision.PairwiseChecker(q0[None], base[None], states.shape[1])
    checker.add_plans(0, states)
    return np.array([checker.solo(0, b) is None for b in range(len(states))])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run")
    parser.add_argument("tasks")
    parser.add_argument("--checkpoints", default="checkpoints")
    parser.add_argument("--profile", default="cpu")
    args = parser.parse_args()
    run = Path(args.run)
    planner = make_planner("dgmap", args.checkpoints, args.profile)
    planner.reset(0)
    horizon = planner.single.config.horizon
    records = [json.loads(line) for line in (run / "results.jsonl").read_text().splitlines()]
    failed = [r for r in records if not r["success"]]
    frozen = 0
    for r in failed:
        task = load_task(Path(args.tasks) / f"{r['task_id']}.json")
        traj = np.load(run / "trajectories" / f"{r['task_id']}.npz")["trajectory"]
        with World(task) as world:
            world.reset(traj[-1])
            step = world.config.max_joint_step
            short = ~world.at_target()
            still = np.abs(traj[-1] - traj[-STILL]).max(-1) == 0
            arms = np.nonzero(short & still)[0]
            frozen += bool(len(arms))
            for i in arms:
                obs = world.observe(planner.single.config.layout)[[i]]
                samples = planner.sample(planner.single, np.repeat(obs, SAMPLES, axis=0))
                free = solo_free(world.q[i], task.base_poses[i], samples, step)
                line = np.clip(world.goal_config[i] - world.q[i], -step * horizon, step * horizon) / horizon
                line_free = solo_free(world.q[i], task.base_poses[i],
                                      np.broadcast_to(line, (1, horizon, 6)), step)[0]
                print(f"{r['task_id']} arm {i}: {free.sum()}/{SAMPLES} samples free, "
                      f"straight line to the goal {'free' if line_free else 'hits'}, "
                      f"shoulder lift {world.q[i, 1]:.2f} rad")
    print(f"{len(failed)} failures, {frozen} with an arm frozen short of its target "
          f"for the last {STILL} steps")


if __name__ == "__main__":
    main()
