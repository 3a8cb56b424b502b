"""Step scales of the random walk for teams beyond the paper's 8 arms (10, 12, 16).

    python tools/calibrate_teams.py [--draws 200]

The rule of ``dgmap.world.tasks.STEP_SCALES`` (the smallest scale whose acceptance in a bucket is
at least half the best one seen) over the scales 2..8, from ``--draws`` valid layouts per scale;
prints each scale's acceptance per bucket and the chosen ones (the 10-16 arm entries of
STEP_SCALES).
"""

from __future__ import annotations

import argparse

from dgmap.world import tasks


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--draws", type=int, default=200)
    parser.add_argument("--arms", type=int, nargs="+", default=[10, 12, 16])
    args = parser.parse_args()
    chosen = tasks.calibrate_step_scales(arm_counts=args.arms, draws=args.draws,
                                         scales=(2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0))
    for key, (s, r) in chosen.items():
        print(f"    {key}: {s},  # acceptance {r:.3f}")


if __name__ == "__main__":
    main()
