"""Will `make reproduce PROFILE=cpu` fit its budgets on this machine? A one-minute answer.

    python tools/pace.py [--steps 60]

Machines of the same kind differ a lot: the cpu profile's single-arm model has trained at 3.7,
2.9, 1.8, 1.45 and 1.3 optimiser steps per second on this kit's 2-core machines, and the other
stages slow with it (at 11:16 UTC on 2026-12-17 the expert collection ran 1.46x slower and
training 1.24x slower than in the run at 6a316de that morning; at 15:00, 1.23x and 1.45x). This times the cpu profile's training step on random batches of
its shapes (``bench/training.py``'s loop, the kit's way: fused AdamW, EMA) and scales the
chain's stage minutes, estimated at the pace of the end-to-end run at 6a316de (1.8 steps/s),
by the ratio. The estimate is a guide for whether to start, not a measurement: the stage table
of the README is the measurement. The pace also drifts within minutes (on 2026-12-17: 1.67,
then a real `dgmap train` at 1.42, then 1.32, in four minutes; a run started after readings of
1.50-1.77 trained at 1.24), so only an estimate well under the budget says "start".
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
from pathlib import Path

KIT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(KIT))

from bench.training import WAYS, time_steps  # noqa: E402
from dgmap.experiments import profiles  # noqa: E402

REFERENCE_PACE = 1.8
"""Steps per second of the cpu profile's training in the end-to-end run at 6a316de."""

_TRAIN_STEPS = profiles.CPU.train.single.steps + profiles.CPU.train.dual.steps
_STUDENT = profiles.CPU.train.student
_STUDENT_PAIR_MINUTES = 3.0 * _STUDENT.pairs / 100_000 * 1.99 / REFERENCE_PACE
"""The student's teacher targets: 3 min for 100,000 pairs measured on 2026-12-20 beside its
2000 training steps at 1.99 steps/s."""

STAGES = {
    # stage: (minutes at REFERENCE_PACE, where the figure comes from)
    "01 expert data": (22.7, "18.1 min measured with Ha et al.'s end effector (make collect "
                       "PROFILE=cpu on a fresh clone at 15acd6c, 2026-12-19, single 80 s, dual 895 s, "
                       "multi 51 s) where this script read 2.26 steps/s; 11.1 with the thin tool at 6a316de"),
    "02 two diffusion models": ((_TRAIN_STEPS + _STUDENT.steps) / REFERENCE_PACE / 60 + 6.2
                                + _STUDENT_PAIR_MINUTES + 1.0,
                                f"{_TRAIN_STEPS} steps (the cpu profile's two models) and the student's "
                                f"{_STUDENT.steps} (16.8 min measured at 1.99 steps/s, the same step cost) at "
                                f"{REFERENCE_PACE} steps/s, plus that run's 6.2 min of evaluations, the "
                                "student's teacher targets and about 1 min for its reaching check"),
    "03 walkthrough": (0.4, "measured"),
    # Notebook 04_baselines: the clones (6.0 + 8.7 min measured at about 2.4 steps/s on the new
    # world's cpu data) and the DAgger rounds of the cpu profile (ED 3, LD 2: 13.0 + 3.9 min measured
    # on 2026-12-20 where this script read 3.17 steps/s; docs/baselines.md).
    "04 baselines": ((6.0 + 8.7) * 2.4 / REFERENCE_PACE + (13.0 + 3.9) * 3.17 / REFERENCE_PACE,
                     "the clones 6.0 + 8.7 min at about 2.4 steps/s, DAgger ED 13.0 + LD 3.9 min at 3.17"),
    "04 benchmark": (40.9 - 8.1 + (6.2 + 4.5) * 2.4 / REFERENCE_PACE,
                     "that run's 44.6 min, less 3.7 for cloning 8000 steps not 12,000, less the "
                     "clones' 8.1 (now in 04 baselines), plus the clones' runs on the 612 tasks "
                     "(6.2 + 4.5 min measured on 2 workers at about 2.4 steps/s)"),
    "05 ablations": (13.5, "that run's 16.1 for 11 settings, +0.4 for a 12th, -3.0 with the two DDPM-100 rows on 3 tasks per arm count, not 5"),
    "06 tables": (0.1, "measured"),
    "07 pick-and-place": (19.1 * 3.37 / REFERENCE_PACE,
                          "both layouts x six planners x 50 trials and the staggered layout with three "
                          "objects per arm x six planners x 20 trials: 19.1 min measured on a clone at "
                          "3315b28 (2026-12-24, 2 workers, 12.0 min until an asset-writing race stopped "
                          "it, 7.1 min resumed; a whole run at 72ba5ae took 11.9), this script reading "
                          "3.37 steps/s right after"),
}
MOVING_MINUTES = 42.7
"""Stage 10's minutes: the run at a92011e (36.5), the rows added at c38b43c (5.7) and the
8-arm filmstrip at 3b159e3 (0.4)."""
LATER = {
    # stages with budgets of their own, after 01-07
    "08 DiffusionQL": (25.0 * 1.52 / REFERENCE_PACE,
                       "25.0 min measured on the clone of the run at a480456 (b51f3be, 2026-12-17), "
                       "where the training ran at about 1.52 steps/s"),
    "09 beyond the paper": (34.4 * 3.17 / REFERENCE_PACE,
                            "34.4 min measured on a clone at bad9a60 (2026-12-20) with a fresh-clone "
                            "make test beside it for 17 min; the pace was not read that hour, this "
                            "machine's of that morning was 3.17 steps/s"),
    "10 moving targets": (MOVING_MINUTES,
                          "measured on a clone at a92011e, c38b43c and 3b159e3 (2026-12-25, 2 workers; the "
                          "machine shared with a distillation and a conflict-suite run for most of "
                          "it, so an overestimate; the pace was not read)"),
}
LATER_BUDGETS = {"08 DiffusionQL": 45.0, "09 beyond the paper": 60.0, "10 moving targets": 60.0}
STAGE_BUDGETS = {"07 pick-and-place": 40.0}
"""Stages of 01-07 with a budget of their own (minutes on 2 cores; issue 39: stage 07)."""
BUDGET = 165.0
"""Minutes for stages 01-07 on a 2-core machine (150, then 165 once the DAgger baselines and
Table 4's controls joined them)."""
MARGIN = 0.8
"""Start only below this share of the budget: the pace drifts by a quarter within minutes."""


def main(argv=None) -> float:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=60, help="timed training steps")
    args = ap.parse_args(argv)
    load = os.getloadavg()[0]
    if load > 0.5:
        print(f"warning: the machine is busy (load {load:.1f} over the last minute): torch's two threads "
              "share the cores with it, and the pace below is understated", file=sys.stderr)
    config = profiles.train("cpu", "single")
    parts = time_steps(config, WAYS["kit"], args.steps)
    pace = 1.0 / sum(parts.values())
    scale = REFERENCE_PACE / pace
    print(f"{platform.machine()}, {os.cpu_count()} cores: the cpu profile trains at {pace:.2f} steps/s "
          f"here ({REFERENCE_PACE} in the run at 6a316de): stages x {scale:.2f}")
    total = 0.0
    for stage, (minutes, source) in STAGES.items():
        total += minutes * scale
        print(f"  {stage:<24} {minutes * scale:6.1f} min   ({minutes:.1f} at {REFERENCE_PACE} steps/s: {source})")
    if total <= MARGIN * BUDGET:
        verdict = "fits"
    elif total <= BUDGET:
        verdict = f"is within {(1 - MARGIN) * 100:.0f}% of"
    else:
        verdict = f"does not fit (over by {total - BUDGET:.0f} min)"
    print(f"  {'estimate, 01-07':<24} {total:6.1f} min: {verdict} the {BUDGET:.0f}-minute budget")
    for stage, budget in STAGE_BUDGETS.items():
        minutes = STAGES[stage][0] * scale
        fits = "fits" if minutes <= MARGIN * budget else "is near or over"
        print(f"  {stage:<24} {minutes:6.1f} min: {fits} its own {budget:.0f}-minute budget")
    for stage, (minutes, source) in LATER.items():
        fits = "fits" if minutes * scale <= MARGIN * LATER_BUDGETS[stage] else "is near or over"
        print(f"  {stage:<24} {minutes * scale:6.1f} min   ({source}): {fits} its "
              f"{LATER_BUDGETS[stage]:.0f}-minute budget")
    print(f"  break-even pace: {REFERENCE_PACE * sum(m for m, _ in STAGES.values()) / BUDGET:.2f} steps/s")
    return total


if __name__ == "__main__":
    main()
