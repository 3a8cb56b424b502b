"""Runs side by side, task by task: ``python -m dgmap.experiments.compare REF_RUN RUN [RUN ...]``.

Each argument is a run folder of ``dgmap benchmark`` (or its ``results.jsonl``). For every run:
tasks solved of those it ran [Wilson 95%], per difficulty bucket; and against the first run, on the
tasks both ran, the tasks only the first solved, only this one solved, and the exact paired test
on them (McNemar's, exact). Episodes whose start is in contact on the real meshes are left out.
The paired counts of docs/own_planner.md come from here.
"""

from __future__ import annotations

import sys
from pathlib import Path

from dgmap.experiments.benchmark import counted, read_results
from dgmap.experiments.beyond import discordant
from dgmap.experiments.stats import exact_paired, wilson


def rows(runs: dict[str, list[dict]]) -> list[dict]:
    """One row per run (``{name: records}``, the first the reference): solved, per bucket, and
    the paired counts against the reference."""
    names = list(runs)
    ref = {r["task_id"]: r for r in counted(runs[names[0]])[0]}
    out = []
    for name in names:
        recs = {r["task_id"]: r for r in counted(runs[name])[0]}
        ok = sum(bool(r["success"]) for r in recs.values())
        buckets = {}
        for r in recs.values():
            k, n = buckets.get(r["difficulty"], (0, 0))
            buckets[r["difficulty"]] = (k + bool(r["success"]), n + 1)
        row = {"run": name, "solved": ok, "episodes": len(recs), "wilson": wilson(ok, len(recs)),
               "buckets": buckets}
        if name != names[0]:
            d = discordant(ref, recs)
            row |= {"paired": d["paired_tasks"], "only_ref": d["only_ref"], "only_this": d["only_this"],
                    "p": exact_paired(d["only_ref"], d["only_this"])}
        out.append(row)
    return out


def table(rows_: list[dict]) -> str:
    seen = {b for r in rows_ for b in r["buckets"]}
    buckets = [b for b in ("easy", "medium", "hard", "crowded") if b in seen] + sorted(
        (b for b in seen if b not in ("easy", "medium", "hard", "crowded")), key=str)
    lines = ["| run | solved [Wilson 95%] | " + " | ".join(str(b) for b in buckets)
             + f" | vs {rows_[0]['run']}: only it / only this (of tasks) | exact p |",
             "|---|---|" + "---|" * len(buckets) + "---|---|"]
    for r in rows_:
        cells = [f"{r['buckets'].get(b, (0, 0))[0]}/{r['buckets'].get(b, (0, 0))[1]}" for b in buckets]
        pair = (f"{r['only_ref']} / {r['only_this']} (of {r['paired']})", f"{r['p']:.3g}") if "p" in r else ("(the reference)", "-")
        lines.append(f"| {r['run']} | {r['solved']}/{r['episodes']} [{r['wilson'][0]:.2f}, {r['wilson'][1]:.2f}] | "
                     + " | ".join(cells) + f" | {pair[0]} | {pair[1]} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) < 2:
        print(__doc__)
        return 2
    runs = {Path(a).name if Path(a).is_dir() else Path(a).parent.name: read_results(a) for a in argv}
    print(table(rows(runs)), end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
