"""Whether two benchmark runs gave the same results: records and executed trajectories.

    python tools/compare_runs.py RUN_A RUN_B      # run folders of `dgmap benchmark` (or parents)

Every ``results.jsonl`` below each folder is read, records are matched by (planner, task), and
for each pair the outcome fields (success, steps, collision, calls, nodes expanded, repairs) and
the trajectory file are compared; timings are not. Prints the counts and every difference;
exits 1 when anything differs. Used to show that a change moved no result (README: the quick
subset before and after the package's re-layout).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

FIELDS = ("success", "steps", "collision", "calls", "expanded", "repairs")


def records(root: Path) -> dict[tuple[str, str], tuple[dict, Path]]:
    out = {}
    for results in sorted(root.rglob("results.jsonl")):
        for line in results.read_text().splitlines():
            r = json.loads(line)
            out[(r["planner"], r["task_id"])] = (
                {k: r.get(k) for k in FIELDS}, results.parent / "trajectories" / f"{r['task_id']}.npz")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    args = ap.parse_args(argv)
    a, b = records(args.a), records(args.b)
    if not a:
        raise SystemExit(f"no results.jsonl under {args.a}")
    same_records = same_paths = 0
    for key, (rec, path) in sorted(a.items()):
        other = b.get(key)
        if other is None:
            print(f"{key}: only in {args.a}")
            continue
        if rec == other[0]:
            same_records += 1
        else:
            print(f"{key}: {rec} vs {other[0]}")
        if path.exists() and other[1].exists() and np.array_equal(
                np.load(path)["trajectory"], np.load(other[1])["trajectory"]):
            same_paths += 1
        else:
            print(f"{key}: trajectories differ (or are missing)")
    print(f"{same_records}/{len(a)} records identical ({', '.join(FIELDS)}); "
          f"{same_paths}/{len(a)} trajectories identical")
    return 0 if same_records == same_paths == len(a) == len(b) else 1


if __name__ == "__main__":
    sys.exit(main())
