"""Notebook 09's crowded table alone (the same call as its cell), for a profile:

    python tools/crowded_table.py [--profile cpu] [--data data/cpu] [--out runs/cpu/09_beyond_the_paper]

Makes the crowded bucket's test tasks (difficulty in (0.5, 1], Ha et al.'s plain walk) in
DATA/tasks/crowded, runs every row of dgmap.experiments.beyond.CROWDED_ROWS on them into
OUT/crowded/<row> (resuming what is there) and writes OUT/crowded.md and crowded.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dgmap.experiments import benchmark, beyond, profiles  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="cpu", choices=["smoke", "cpu", "paper"])
    ap.add_argument("--data", default=None)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    prof = profiles.get(args.profile)
    bp = prof.beyond
    data = args.data or f"data/{args.profile}"
    out = Path(args.out or f"runs/{args.profile}/09_beyond_the_paper")
    rows = [r for r in beyond.CROWDED_ROWS if bp.crowded_rows is None or r[0] in bp.crowded_rows]
    t0 = time.time()
    _, runs = beyond.run_crowded(data, out / "crowded", bp.crowded_arms, bp.crowded_per_arms,
                                 bp.workers, profiles.shipped_checkpoints(), prof.models,
                                 prof.benchmark.max_steps, 0, rows=rows,
                                 dgmap_options=dict(bp.options), node_budget=bp.episode_nodes)
    results = {label: benchmark.read_results(path) for label, path in runs.items()}
    table = beyond.crowded_rows(results, bp.crowded_arms)
    md = beyond.crowded_table(table)
    (out / "crowded.md").write_text(md)
    (out / "crowded.json").write_text(json.dumps(table, indent=1))
    print(md)
    print(f"{(time.time() - t0) / 60:.1f} min")


if __name__ == "__main__":
    main()
