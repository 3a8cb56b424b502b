"""Size and time of an episode's recording, with the real arms and the numbers over time and without.

    python bench/recording.py [--arms 8] [--seed 0]

Plans one medium test task with DG-MAP (the shipped cpu models), then saves its recording two
ways side by side: as ``dgmap plan`` writes it (mesh arms, capsules, EE paths, targets, the
time series, the blueprint) and the capsules-only recording the kit wrote before. Prints bytes
per step of each, the seconds each took to write, and the ratio; a 400-step episode's size is
extrapolated from bytes per step.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import dgmap  # noqa: E402
import rerun as rr  # noqa: E402
from dgmap.viz import recording  # noqa: E402
from dgmap.world import tasks  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arms", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    task = next(tasks.generate_tasks(args.arms, "medium", 1, seed=args.seed))
    result = dgmap.plan(task, recheck=False)
    steps = len(result.trajectory)
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        full = recording.save_episode(Path(d) / "full.rrd", task, result.trajectory,
                                      calls=result.episode.calls, outcome="success")
        t1 = time.perf_counter()
        bare = Path(d) / "bare.rrd"           # what the kit wrote before: log_episode's capsules alone
        rec = rr.RecordingStream("dgmap")
        rec.save(bare)
        recording.log_episode(rec, task, result.trajectory, meshes=False)
        rec.disconnect()
        t2 = time.perf_counter()
        a, b = full.stat().st_size, bare.stat().st_size
    print(f"{args.arms} arms, {steps} states: full {a / steps / 1e3:.1f} kB/step ({a / 1e6:.2f} MB, "
          f"{t1 - t0:.2f} s to write; 400 steps ~ {a / steps * 401 / 1e6:.0f} MB) | capsules only "
          f"{b / steps / 1e3:.1f} kB/step ({t2 - t1:.2f} s) | full / capsules only {a / b:.1f}x size, "
          f"{(t1 - t0) / (t2 - t1):.1f}x time")


if __name__ == "__main__":
    main()
