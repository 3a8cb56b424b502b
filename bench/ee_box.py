"""The collision table's price of the end-effector box: the same conflict table timed on this
checkout's capsules and on an earlier commit's (by default the last one with the 0.13 m tool
capsule), alternating in one run.

The table is :mod:`bench.collision`'s fast one (8 arms of a generated 8-arm hard task, 10
candidate 16-step plans each, every arm pair's 10 x 10 first colliding motions, a fresh
:class:`dgmap.world.collision.PairwiseChecker` each time). Both sides read the same task file
(written by this checkout) and the same plans; each side runs in its own process from its own
git worktree, so each times its own capsule table, with the arms standing in the same places
(the earlier commit took DH base poses: it is given them). More capsules cost every arm-arm pair.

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
import warnings
from dgmap.world import kinematics, tasks, ur5
raw = json.load(open(sys.argv[1]))
raw.pop("sampler", None)  # read as a foreign file: a start the other capsules touch only warns
if sys.argv[3] == "dh":  # the commit before base_link poses: the same arms' DH bases
    turn = [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]]
    flat = [p[0] + p[1] for p in raw["base_poses"]]
    dh = kinematics.compose_poses(np.array(flat), np.broadcast_to(np.array(turn[0] + turn[1]), (len(flat), 7)))
    raw["base_poses"] = [[d[:3].tolist(), d[3:].tolist()] for d in dh]
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    task = tasks.parse_task(raw, sys.argv[1])
plans = make_plans(task, 10, 16, 0.02, np.random.default_rng(0))
fast_table(task, plans[:, :1, :2], 0.0)  # compile first
times = []
for _ in range(int(sys.argv[2])):
    t = time.perf_counter(); table = fast_table(task, plans, 0.0); times.append(time.perf_counter() - t)
hits = sum(int((v >= 0).sum()) for v in table.values())
print(json.dumps({"capsules": ur5.N_CAPSULES, "median": float(np.median(times)), "hits": hits}))
"""


def run_side(tree: Path, task: Path, reps: int, frames: str) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    out = subprocess.run([sys.executable, "-c", CHILD, str(task), str(reps), frames], cwd=tree,
                         env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", default="62be8a1", help="the commit to compare against")
    ap.add_argument("--rounds", type=int, default=5, help="alternations of the two sides")
    ap.add_argument("--before-frames", choices=["dh", "base_link"], default="dh",
                    help="the earlier commit's base frames (dh: before base_link poses, so the same "
                         "arms stand at the base poses turned by pi)")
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
                rows["before"].append(run_side(before, path, args.reps, args.before_frames))
                rows["now"].append(run_side(ROOT, path, args.reps, "base_link"))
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
