"""Will `make reproduce PROFILE=cpu` fit its budgets on this machine? A two-minute answer.

    python tools/pace.py                       # read the probes, estimate every stage
    python tools/pace.py --record FILE         # ... and keep the readings (JSON)
    python tools/pace.py --calibrate STAGES.tsv READINGS.json [READINGS.json ...]

Machines of the same kind differ a lot, and not alike for every kind of work: on one run a
training-step probe alone underestimated stage 01 (expert data: BiRRT queries in PyBullet
worlds) by 1.9x and stage 04's benchmark (planning calls) by 2.1x. So three probes, one per
kind of stage, each a fixed piece of the chain's own work timed here:

* ``train``: optimiser steps of the cpu profile's single-arm network on random batches of its
  shapes (``bench/training.py``'s loop, the kit's way: fused AdamW, EMA), steps per second;
* ``expert``: the dual-arm collector's first slots (:func:`dgmap.data.collect.run_slot`: task
  draws, BiRRT, replay in the world, observations), slots per second;
* ``plan``: DG-MAP episodes with the shipped cpu models on fixed hard 6-arm test tasks (the
  planning calls, the world's steps and checks of a benchmark), episodes per second.

Each stage is scaled by its own kind's ratio to the reading taken right before the stage ran
in the reference run (:data:`REFERENCE`). ``--calibrate`` prints the constants a new run gives:
its stage minutes (``stages.tsv``) beside the readings recorded before each part of it.

The estimate is a guide for whether to start, not a measurement: the stage table of the README
is the measurement. The pace also drifts within minutes (on 2026-12-17 the training probe read
1.67, 1.42, 1.32 steps/s within four minutes), so only an estimate well under the budget says
"start". Run it on an idle machine: a busy one understates the pace.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import sys
import time
from pathlib import Path

KIT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(KIT))
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_var] = "1"   # the expert and planning probes run as the chain's workers do: one thread
TRAIN_THREADS = os.cpu_count() or 1
"""Torch threads of the training probe: notebook 02's kernel trains with every core (no
OMP_NUM_THREADS in `make reproduce`), whatever this shell sets."""

KINDS = ("train", "expert", "plan")
"""The probes, each the pace of one kind of stage's work (units: per second)."""

STAGE_KIND = {"01_collect_data": "expert", "02_train_models": "train", "03_planner_walkthrough": "plan",
              "04_baselines": "train", "04_benchmark": "plan", "05_ablations": "plan", "06_tables": "plan",
              "07_pick_and_place": "plan", "08_diffusion_ql": "train", "09_beyond_the_paper": "plan",
              "10_moving_targets": "plan"}
"""Which probe scales each stage: the kind of work most of its minutes go to (notebook 04's
baselines and 08 mostly train; 08's benchmark rows make it a mix)."""

_PART1 = {"train": 3.69, "expert": 3.936, "plan": 3.106}
_PART2 = {"train": 3.16, "expert": 3.865, "plan": 3.015}
REFERENCE = {
    # stage: (minutes, probe readings taken right before it ran): the regeneration of issue 45
    # (docs/results.md, "The regeneration on the final code"), by `--calibrate runs/cpu/stages.tsv
    # runs/cpu/pace-part2.json PART1`, where PART1 is part 1's readings with its training probe
    # (2.264, read on one thread under OMP_NUM_THREADS=1) times 1.63, the ratio of the probe on
    # 2 threads to 1 on the idle machine (3.63/2.19, 3.69/2.22, 2.85/1.81: `python -c "import
    # sys; sys.path[:0] = ['tools', '.']; import pace; [print(t, pace.probe_train()) for t in (1, 2)
    # if not setattr(pace, 'TRAIN_THREADS', t)]"`).
    "01_collect_data": (10.3, _PART1),
    "02_train_models": (30.8, _PART1),
    "03_planner_walkthrough": (0.5, _PART1),
    "04_baselines": (15.7, _PART1),
    "04_benchmark": (25.4, _PART1),
    "05_ablations": (6.5, _PART1),
    "06_tables": (0.1, _PART1),
    "07_pick_and_place": (11.1, _PART1),
    "08_diffusion_ql": (25.8, _PART1),
    "09_beyond_the_paper": (33.8, _PART1),
    "10_moving_targets": (25.5, _PART2),
}
BUDGETS = {("01_collect_data", "07_pick_and_place"): 165.0, ("07_pick_and_place",): 40.0,
           ("08_diffusion_ql",): 45.0, ("09_beyond_the_paper",): 60.0, ("10_moving_targets",): 60.0,
           ("01_collect_data", "10_moving_targets"): 330.0}
"""Minutes on a 2-core machine: a pair is a span of stages (first, last), one stage alone its
own budget; the whole chain 01-10 in at most 330 (issue 45)."""
MARGIN = 0.8
"""Start only below this share of a budget: the pace drifts by a quarter within minutes."""

TRAIN_STEPS = 60
EXPERT_SLOTS = 40
PLAN_TASKS = 8


def probe_train(steps: int = TRAIN_STEPS) -> float:
    from bench.training import WAYS, time_steps
    from dgmap.experiments import profiles

    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(TRAIN_THREADS)
    try:
        parts = time_steps(profiles.train("cpu", "single"), WAYS["kit"], steps)
    finally:
        torch.set_num_threads(before)
    return 1.0 / sum(parts.values())


def probe_expert(slots: int = EXPERT_SLOTS) -> float:
    from dgmap.data import collect

    cfg = collect.CollectConfig(kind="dual", seed=0)
    collect.run_slot(cfg, 10**6)                      # warm-up (PyBullet, first draws), not timed
    t0 = time.perf_counter()
    for s in range(slots):
        collect.run_slot(cfg, s)
    return slots / (time.perf_counter() - t0)


def probe_plan(count: int = PLAN_TASKS) -> float:
    from dgmap.experiments import benchmark
    from dgmap.planner import run_episode
    from dgmap.world import tasks

    planner = benchmark.make_planner("dgmap", benchmark.shipped_checkpoints(), "cpu")
    chosen = list(tasks.generate_tasks(6, "hard", count + 1, seed=0, split="test"))
    run_episode(planner, chosen[0])                   # warm-up (models, PyBullet), not timed
    t0 = time.perf_counter()
    for task in chosen[1:]:
        run_episode(planner, task)
    return count / (time.perf_counter() - t0)


PROBES = {"train": probe_train, "expert": probe_expert, "plan": probe_plan}


def read_probes() -> dict[str, float]:
    readings = {}
    for kind in KINDS:
        t0 = time.perf_counter()
        readings[kind] = PROBES[kind]()
        print(f"  probe {kind:<7} {readings[kind]:7.3f} /s  ({time.perf_counter() - t0:.0f} s)", flush=True)
    readings["load"] = os.getloadavg()[0]
    readings["when"] = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    readings["machine"] = (f"{platform.machine()}, {os.cpu_count()} cores; training probe on {TRAIN_THREADS} "
                           "torch threads, the others on 1")
    return readings


def scale(stage: str, readings: dict) -> float:
    """The factor on the reference minutes of ``stage``: the reference reading of its kind over
    the reading here (the training probe's where the reference has no reading of that kind)."""
    _, ref = REFERENCE[stage]
    kind = STAGE_KIND[stage] if STAGE_KIND[stage] in ref else "train"
    return ref[kind] / readings[kind]


def estimate(readings: dict) -> dict[str, float]:
    return {stage: minutes * scale(stage, readings) for stage, (minutes, _) in REFERENCE.items()}


def report(minutes: dict[str, float]) -> list[str]:
    stages = list(REFERENCE)
    lines = []
    for stage in stages:
        kind = STAGE_KIND[stage]
        lines.append(f"  {stage:<24} {minutes[stage]:6.1f} min  (probe: {kind}; {REFERENCE[stage][0]:.1f} in the reference run)")
    for span, budget in BUDGETS.items():
        first, last = span[0], span[-1]
        chosen = stages[stages.index(first):stages.index(last) + 1]
        total = sum(minutes[s] for s in chosen)
        name = first[:2] if len(chosen) == 1 else f"{first[:2]}-{last[:2]}"
        verdict = ("fits" if total <= MARGIN * budget else f"is within {(1 - MARGIN) * 100:.0f}% of"
                   if total <= budget else f"does not fit (over by {total - budget:.0f} min)")
        lines.append(f"  stages {name:<8} {total:6.1f} min: {verdict} the {budget:.0f}-minute budget")
    return lines


def calibrate(stages_tsv: str, readings_files: list[str]) -> dict[str, tuple[float, dict]]:
    """The REFERENCE of a run: each stage's minutes from ``stages_tsv`` beside the readings
    taken before the part of the run it belongs to. A readings file may name the stages it
    was read before (``"stages": [...]``); one without covers every stage not yet covered."""
    rows = [r for r in csv.reader(Path(stages_tsv).read_text().splitlines(), delimiter="\t") if r]
    got = {name: float(sec) / 60 for name, sec, *_ in rows}
    parts = [json.loads(Path(f).read_text()) for f in readings_files]
    out = {}
    for stage, minutes in got.items():
        reading = next((p for p in parts if stage in p.get("stages", ())), None) or \
            next((p for p in parts if "stages" not in p), None)
        if reading is None:
            raise SystemExit(f"{stage}: no readings file names it (and none covers every stage)")
        out[stage] = (round(minutes, 1), {k: round(reading[k], 3) for k in KINDS})
    return out


def main(argv=None) -> dict[str, float] | None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--record", help="write the probes' readings here (JSON)")
    ap.add_argument("--stages", nargs="*", default=None,
                    help="with --record: the stages these readings are taken before (default: all)")
    ap.add_argument("--calibrate", nargs="+", metavar=("STAGES_TSV", "READINGS"),
                    help="a run's stages.tsv and the readings files of its parts: print REFERENCE")
    args = ap.parse_args(argv)
    if args.calibrate:
        if len(args.calibrate) < 2:
            ap.error("--calibrate needs a stages.tsv and at least one readings file")
        ref = calibrate(args.calibrate[0], args.calibrate[1:])
        print("REFERENCE = {")
        for stage, (minutes, reading) in ref.items():
            print(f"    {stage!r}: ({minutes}, {reading}),")
        print("}")
        return None
    load = os.getloadavg()[0]
    if load > 0.5:
        print(f"warning: the machine is busy (load {load:.1f} over the last minute): the probes "
              "share the cores with it, and the pace below is understated", file=sys.stderr)
    readings = read_probes()
    if args.record:
        if args.stages:
            unknown = [s for s in args.stages if s not in REFERENCE]
            if unknown:
                ap.error(f"--stages: unknown stages {unknown} (known: {list(REFERENCE)})")
            readings["stages"] = args.stages
        Path(args.record).parent.mkdir(parents=True, exist_ok=True)
        Path(args.record).write_text(json.dumps(readings, indent=1) + "\n")
    minutes = estimate(readings)
    print(f"{readings['machine']}, load {readings['load']:.1f}:")
    print("\n".join(report(minutes)))
    return minutes


if __name__ == "__main__":
    main()
