"""The collision table's price of the end-effector box: the same conflict table timed on this
checkout's capsules and on an earlier commit's (by default the last one with the 0.13 m tool
capsule), alternating in one run.

The table is :mod:`bench.collision`'s fast one (8 arms of a generated 8-arm hard task, 10
candidate 16-step plans each, every arm pair's 10 x 10 first colliding motions, a fresh
:class:`dgmap.world.collision.PairwiseChecker` each time). Both sides read the same task file
(written by this checkout) and the same plans; each side runs in its own process from its own
git worktree, so each times its own capsule table. More capsules cost every arm-arm pair.

    python bench/ee_box.py [--before 62be8a1] [--rounds 5]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, os, sys, time
os.environ.setdefault("NUMBA_NUM_THREADS", "1")
import numpy as np
sys.path.insert(0, "bench")
from collision import fast_table, make_plans
from dgmap.world import tasks, ur5
task = tasks.load_task(sys.argv[1])
plans = make_plans(task, 10, 16, 0.02, np.random.default_rng(0))
fast_table(task, plans[:, :1, :2], 0.0)  # compile first
times = []
for _ in range(int(sys.argv[2])):
    t = time.perf_counter(); table = fast_table(task, plans, 0.0); times.append(time.perf_counter() - t)
hits = sum(int((v >= 0).sum()) for v in table.values())
print(json.dumps({"capsules": ur5.N_CAPSULES, "median": float(np.median(times)), "hits": hits}))
"""


def run_side(tree: Path, task: Path, reps: int) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    out = subprocess.run([sys.executable, "-c", CHILD, str(task), str(reps)], cwd=tree, env=env,
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", default="62be8a1", help="the commit to compare against")
    ap.add_argument("--rounds", type=int, default=5, help="alternations of the two sides")
    ap.add_argument("--reps", type=int, default=5, help="tables per side and round")
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    from dgmap.world import tasks

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        task = next(tasks.generate_tasks(8, "hard", 1, 0, split="test"))
        path = tasks.save_task(task, tmp)
        before = tmp / "before"
        subprocess.run(["git", "worktree", "add", "--detach", "-q", str(before), args.before],
                       cwd=ROOT, check=True)
        try:
            rows = {"before": [], "now": []}
            for _ in range(args.rounds):
                rows["before"].append(run_side(before, path, args.reps))
                rows["now"].append(run_side(ROOT, path, args.reps))
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(before)], cwd=ROOT, check=True)
    med = {k: sorted(r["median"] for r in v)[len(v) // 2] for k, v in rows.items()}
    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores; 8 arms, "
          f"10 plans x 16 steps, 28 pair tables; median of {args.rounds} rounds x {args.reps}")
    for k in ("before", "now"):
        r = rows[k][0]
        print(f"  {k:6s} ({args.before if k == 'before' else 'this checkout'}): {r['capsules']} capsules, "
              f"{med[k] * 1000:.1f} ms per table, {r['hits']} colliding plan pairs")
    print(f"  ratio now / before: {med['now'] / med['before']:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
