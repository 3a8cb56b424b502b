"""One row per run and planner of the quick subset (``make quick``): success, failures by kind,
episodes with a conflict in the search, Repairs, and success per arm count.

    python tools/quick_summary.py LABEL=RUN_DIR [LABEL=RUN_DIR ...]

RUN_DIR is a ``runs/quick`` folder (its ``dgmap/`` and ``no-search/`` results); the rows are a
markdown table for the README's before/after comparisons.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ARMS = range(3, 9)


def rows(label: str, run: Path) -> list[str]:
    out = []
    for planner in ("dgmap", "no-search"):
        path = run / planner / "results.jsonl"
        if not path.exists():
            raise SystemExit(f"{path}: no such results file")
        recs = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
        won = sum(bool(r["success"]) for r in recs)
        hits = [r["collision"]["kind"] for r in recs if r.get("collision")]
        kinds = ", ".join(f"{k} {hits.count(k)}" for k in ("arm", "self", "ground") if k in hits)
        limit = sum(not r["success"] and not r.get("collision") and not r.get("error") for r in recs)
        conflict = sum(r.get("expanded", 0) > r["calls"] for r in recs)
        repairs = sum(r.get("repairs", 0) for r in recs)
        per_arm = ", ".join(str(sum(bool(r["success"]) for r in recs if r["arms"] == n)) for n in ARMS)
        out.append(f"| {label} | {planner} | {won}/{len(recs)} | {len(hits)} ({kinds or '-'}) | "
                   f"{limit} | {conflict} | {repairs} | {per_arm} |")
    return out


def main(argv=None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if not args or any("=" not in a for a in args):
        raise SystemExit(__doc__)
    print("| world | planner | success | collisions (kind) | step limit | episodes with a conflict | "
          "Repairs | success at 3..8 arms (of 10) |")
    print("|---|---|---|---|---|---|---|---|")
    for arg in args:
        label, run = arg.split("=", 1)
        print("\n".join(rows(label, Path(run))))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
