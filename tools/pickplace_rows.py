"""Can every object be grasped at every place of the pick-and-place rows?

    python tools/pickplace_rows.py [--scene staggered] [--objects-per-arm 3] [--yaws 4]

For each arm of the layout, each place of its row (:func:`dgmap.pickplace.run.object_places`),
each of the seven objects and ``--yaws`` yaws in [0, pi), with that cycle's dump point
(:func:`dgmap.pickplace.run.dump_points`): whether :func:`dgmap.pickplace.cycle.
cycle_phases` finds a grasp, a lift and a dump pose that work (what a trial's draw needs; a
draw that fails is redrawn). Prints a table of the places with every failure named, and exits 1
if any place has an object with no working yaw (it could never be drawn there).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from dgmap.pickplace import assets, cycle, run
from dgmap.pickplace.scene import Placement


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", default="staggered", choices=list(run.SCENES))
    ap.add_argument("--objects-per-arm", type=int, default=3)
    ap.add_argument("--yaws", type=int, default=4)
    ap.add_argument("--arms", type=int, nargs="*", default=None, help="only these arms")
    args = ap.parse_args(argv)
    bases = run.base_poses()
    dumps = run.dump_points(args.scene, args.objects_per_arm)
    yaws = np.arange(args.yaws) * np.pi / args.yaws
    worst, t0 = 1.0, time.perf_counter()
    for i, row in enumerate(run.object_places(args.scene, args.objects_per_arm)):
        if args.arms is not None and i not in args.arms:
            continue
        for m, xy in enumerate(row):
            fails, never = [], []
            for name in sorted(assets.OBJECTS):
                ok = 0
                for yaw in yaws:
                    try:
                        cycle.cycle_phases(bases[i], Placement(name, xy, float(yaw)), dumps[i][m], 0.02)
                        ok += 1
                    except cycle.GraspError:
                        fails.append(f"{name} at yaw {yaw:.2f}")
                if not ok:
                    never.append(name)
            share = 1 - len(fails) / (len(yaws) * len(assets.OBJECTS))
            worst = min(worst, share)
            print(f"arm {i} object {m} at {xy}: {share:.2f} of {len(yaws) * len(assets.OBJECTS)} "
                  f"object x yaw work; no grasp at any yaw: {never or 'none'}"
                  + (f"; failing: {', '.join(fails)}" if fails else ""), flush=True)
            if never:
                worst = -1.0
    print(f"{args.scene}, {args.objects_per_arm} per arm, {args.yaws} yaws: worst place {worst:.2f} "
          f"({time.perf_counter() - t0:.0f} s)")
    return 0 if worst >= 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
