"""How often should the moving-target benchmark's calls be due? DG-MAP at a few ``replan_steps``.

    python tools/moving_replan.py [--arms 2 4 8] [--tasks 4] [--latency 0.05] [--steps 1 2 4 8]

DG-MAP (the shipped models, its defaults) on the first ``--tasks`` moving-target tasks per arm
count (``dgmap tasks --dynamic --difficulty medium --seed 0``), at each ``replan_steps`` of
``--steps`` under the same charge per call: successes, steps and calls per episode, wall time.
The paper executes a collision-free plan whole (16 steps); on a moving target every step of a
plan aims at where the target was when the call began.

``--trace``: the first task of the first arm count only, at the first ``--steps`` (16: every
plan whole), each arm's distance to its moving target every 10 steps (how far the paper's
DG-MAP trails: ``--arms 2 --tasks 1 --latency 0 --steps 16 --trace``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dgmap.experiments.benchmark import MOVING_MAX_STEPS, make_planner  # noqa: E402
from dgmap.planner import run_episode  # noqa: E402
from dgmap.world import tasks  # noqa: E402
from dgmap.world.env import WorldConfig  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arms", type=int, nargs="+", default=[2, 4, 8])
    ap.add_argument("--tasks", type=int, default=4)
    ap.add_argument("--latency", type=float, default=0.05)
    ap.add_argument("--steps", type=int, nargs="+", default=[1, 2, 4, 8])
    ap.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                    help="a DG-MAP option, e.g. goal_line=true")
    ap.add_argument("--trace", action="store_true", help="per-arm distance to the target over time")
    args = ap.parse_args()
    options = {k: {"true": True, "false": False}.get(v, v) for k, v in (o.split("=", 1) for o in args.option)}
    planner = make_planner("dgmap", options=options)
    world = WorldConfig(max_steps=MOVING_MAX_STEPS)
    if args.trace:
        import numpy as np

        from dgmap.world import kinematics

        task = next(tasks.generate_tasks(args.arms[0], "medium", 1, seed=0, dynamic=True))
        ep = run_episode(planner, task, world, dynamic=True, latency=args.latency, replan_steps=args.steps[0])
        ee = kinematics.ee_pose(ep.trajectory, task.base_poses)
        gap = np.linalg.norm(ee[..., :3] - ep.targets[..., :3], axis=-1)
        print(f"{task.id}: {'solved' if ep.success else 'not solved'} in {ep.steps} steps; metres to "
              "the moving target per arm:")
        for k in range(0, ep.steps + 1, 10):
            print(f"  step {k:3d}: " + " ".join(f"{g:.3f}" for g in gap[k]))
        return
    for n in args.arms:
        made = list(tasks.generate_tasks(n, "medium", args.tasks, seed=0, dynamic=True))
        for k in args.steps:
            t0 = time.perf_counter()
            eps = [run_episode(planner, t, world, dynamic=True, latency=args.latency, replan_steps=k)
                   for t in made]
            print(f"{n} arms, replan_steps {k}: {sum(e.success for e in eps)}/{len(eps)} solved; steps "
                  f"{[e.steps for e in eps]}; calls {[len(e.calls) for e in eps]}; "
                  f"{time.perf_counter() - t0:.1f} s", flush=True)


if __name__ == "__main__":
    main()
