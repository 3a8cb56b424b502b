"""A pick-and-place trial's draw (objects, grasps, IK), made against read back from the folder
where notebook 07's first planner keeps it for the others (`run.shared_trial`), side by side.

    python bench/pickplace_draws.py [--seed 0] [--trials 3-12]

Each trial is drawn once into a temporary folder (timed: what every planner paid before the
draws were shared) and then read back (what the second and third planner pay now).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dgmap.pickplace import run  # noqa: E402


def main(argv=None) -> dict[str, float]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--trials", default="3-12", help="first-last trial numbers")
    args = ap.parse_args(argv)
    first, last = (int(x) for x in args.trials.split("-"))
    drawn, read = [], []
    with tempfile.TemporaryDirectory() as folder:
        for k in range(first, last + 1):
            t0 = time.perf_counter()
            run.shared_trial(args.seed, k, folder)
            t1 = time.perf_counter()
            run.shared_trial(args.seed, k, folder)
            t2 = time.perf_counter()
            drawn.append(t1 - t0)
            read.append(t2 - t1)
            print(f"{run.trial_id(args.seed, k)}: drawn {drawn[-1]:6.2f} s, read back {read[-1] * 1e3:6.2f} ms",
                  flush=True)
    mean_drawn, mean_read = sum(drawn) / len(drawn), sum(read) / len(read)
    print(f"{os.cpu_count()} cores, seed {args.seed}, trials {first}-{last}: drawn {mean_drawn:.2f} s on "
          f"average ({min(drawn):.1f}-{max(drawn):.1f}), read back {mean_read * 1e3:.2f} ms: "
          f"{mean_drawn / mean_read:.0f}x")
    return {"drawn": mean_drawn, "read": mean_read}


if __name__ == "__main__":
    main()
