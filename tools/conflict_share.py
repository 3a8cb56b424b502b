"""How conflict-dense is the conflict suite, measured where conflicts happen: a suite drawn with a
seed of one's own (not the notebooks'), the default, "Rebranch only" and "no search" rows of
notebook 09 on it, with the cpu profile's budgets, and per row the share of episodes with at
least one call whose root plan had two arms in contact (``conflict_calls > 0``).

    python tools/conflict_share.py --arms 5 --tasks 20 --seed 2026 --out runs/conflict-share

The suite's selection uses no planner under test (the arms' own expert plans colliding side by
side, :func:`dgmap.experiments.suites.conflict_tasks`), so the share is a measurement, not true by
construction. Resumes: the suite's files and each row's run folder are kept.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dgmap.experiments import ablations, benchmark, beyond, profiles  # noqa: E402

ROWS = (ablations.DEFAULT, "Rebranch only", "no search")


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--arms", type=int, nargs="+", default=[5])
    ap.add_argument("--tasks", type=int, default=20, help="suite tasks per arm count")
    ap.add_argument("--seed", type=int, default=2026, help="the suite's seed (the notebooks use 0)")
    ap.add_argument("--out", default="runs/conflict-share")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--profile", default="cpu", help="whose budgets and step limit (cpu)")
    args = ap.parse_args(argv)
    prof = profiles.get(args.profile)
    bp = prof.beyond
    out = Path(args.out)
    draws = beyond.make_suite(out / "tasks", args.arms, args.tasks, seed=args.seed, progress=True)
    runs = beyond.run(out / "tasks", out, ROWS, args.workers, profiles.shipped_checkpoints(), prof.models,
                      prof.benchmark.max_steps, options=dict(bp.options), node_budget=bp.episode_nodes)
    results = {name: benchmark.read_results(path) for name, path in runs.items()}
    rows = beyond.paired_rows(results)
    print(f"suite seed {args.seed}: " + ", ".join(f"{n} arms {d['kept']} of {d['drawn']} draws"
                                                  for n, d in draws.items()))
    for row, (name, recs) in zip(rows, results.items()):
        share = row["conflict_share"]   # None for a planner without DG-MAP's search
        calls = sum(r["calls"] for r in recs)
        conflict_calls = sum(r["conflict_calls"] for r in recs)
        print(f"{name}: {len(recs)} episodes, "
              + (f"{share * len(recs):.0f} with a conflict ({share:.2f}), {conflict_calls} of {calls} calls"
                 if share is not None else "no search: no root to count")
              + f"; {sum(r['success'] for r in recs)} solved")
    print(beyond.table(rows))
    return rows


if __name__ == "__main__":
    main()
