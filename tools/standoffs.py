"""Why the failed episodes of a benchmark run ended short: which arm, beside whom.

    python tools/standoffs.py RUN_DIR TASK_DIR

For every failed episode of RUN_DIR/results.jsonl (its trajectory in RUN_DIR/trajectories), each
arm not at its target at the end: its nearest neighbour and their surface distance (the kit's
capsules), whether that neighbour is at its own target, whether the stuck arm's goal is free
against everyone's last state (if so, the way there is blocked, not the goal), and how far each
arm moved in the last 100 steps (radians, largest joint). The summary counts the standoffs: a
stuck arm within 10 cm of a neighbour parked at its target, with its goal free.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dgmap.world import collision, tasks  # noqa: E402
from dgmap.world.env import World  # noqa: E402


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print(__doc__)
        return 2
    run, task_dir = map(Path, argv)
    failed = standoffs = budget = 0
    for line in (run / "results.jsonl").read_text().splitlines():
        r = json.loads(line)
        if r["success"] or r.get("start_contact") == "meshes":
            continue
        failed += 1
        task = tasks.load_task(task_dir / f"{r['task_id']}.json")
        traj = np.load(run / "trajectories" / f"{r['task_id']}.npz")["trajectory"]
        with World(task) as world:
            at = world.at_target_batch(traj[-1:])[0]
            goal = world.goal_config
        _, _, arm = collision.state_distances(collision.arm_segments(traj[-1], task.base_poses))
        moved = np.abs(traj[-1] - traj[max(0, len(traj) - 101)]).max(-1)
        how = "node budget" if r.get("plan_budget_spent") else "collision" if r["collision"] else "step limit"
        budget += how == "node budget"
        found = False
        for i in np.nonzero(~at)[0]:
            near = int(np.argmin(arm[i]))
            q = traj[-1].copy()
            q[i] = goal[i]
            free = collision.first_collision(collision.arm_segments(q, task.base_poses)[:, None]) is None
            found |= bool(arm[i, near] < 0.1 and at[near] and free)
            print(f"{r['task_id']} ({how}, {r['conflict_calls']}/{r['calls']} calls with a conflict): "
                  f"arm {i} short, nearest arm {near} at {arm[i, near]:.3f} m"
                  f"{' (at its target)' if at[near] else ''}; its goal {'free' if free else 'taken'} "
                  f"now; moved in the last 100 steps: {np.round(moved, 2).tolist()}")
        standoffs += found
    print(f"{failed} failed episodes; {standoffs} standoffs (a stuck arm within 10 cm of a neighbour "
          f"parked at its target, its goal free); {budget} ended at the node budget")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
