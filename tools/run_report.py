"""Every table of one `make reproduce` run in one Markdown page, its figures beside it.

    python tools/run_report.py RUNS_DIR --out docs/run.md [--figures docs/figures/run]

RUNS_DIR is a run's folder (``runs/cpu``): the time per stage (``stages.tsv``) against the
stages' budgets, Tables 1-2 in one (``tables.headline_table`` on notebook 04's results), then
each notebook's tables as the notebook wrote them (06's Tables 1-2 and
ablations, 07's Table 4 on both layouts and with three objects per arm, 08's Table 5, its paired comparison and its critics,
09's conflict-dense suite, teams and crowded bucket, 10's moving-target tables). A file
``commits.tsv`` in RUNS_DIR (stage, commit: a run split in parts) adds each stage's commit to
the stage table. With ``--figures`` the notebooks' main figures are copied
there and linked. A table the run has not written yet is named as missing, so a page made
mid-run says how far the run got.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
from pathlib import Path

KIT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(KIT))

from dgmap import io  # noqa: E402
from dgmap.experiments import tables  # noqa: E402

BUDGETS = {"01-07": 165.0, "08": 45.0, "09": 60.0, "10": 60.0, "01-10": 330.0}
"""Minutes on a 2-core machine for stages 01-07, 08, 09, 10 and the whole chain (the issues'
budgets)."""

TABLES = [
    ("Tables 1-2: the benchmark, 3-8 arms (notebooks 04, 06)", "06_tables/tables.md"),
    ("Ablations (notebook 05)", "06_tables/ablations.md"),
    ("Table 4: pick-and-place, the paper's layout (notebook 07)", "07_pick_and_place/table4.md"),
    ("Table 4: pick-and-place, the staggered layout (notebook 07)", "07_pick_and_place/table4-staggered.md"),
    ("Table 4 beyond the paper: three objects per arm, the staggered layout (notebook 07)",
     "07_pick_and_place/table4-staggered-k3.md"),
    ("Table 5: DiffusionQL (notebook 08)", "08_diffusion_ql/table5.md"),
    ("Table 5's grid: actor x pick, one factor at a time (notebook 08)", "08_diffusion_ql/table5_grid.md"),
    ("Table 5, episode by episode (notebook 08)", "08_diffusion_ql/paired.md"),
    ("Table 5 on pick-and-place (notebook 08)", "08_diffusion_ql/table5_pickplace.md"),
    ("DiffusionQL's critics (notebook 08)", "08_diffusion_ql/critics.md"),
    ("Beyond the paper: the conflict-dense suite (notebook 09)", "09_beyond_the_paper/suite.md"),
    ("Beyond the paper: teams of 10-16 arms (notebook 09)", "09_beyond_the_paper/teams.md"),
    ("Beyond the paper: the crowded bucket (notebook 09)", "09_beyond_the_paper/crowded.md"),
    ("Moving targets: every call charged the same (notebook 10)", "10_moving_targets/moving.md"),
    ("Moving targets: each call charged its own wall time (notebook 10)", "10_moving_targets/measured.md"),
]

FIGURES = [
    "01_collect_data/collection.png", "02_train_models/training.png", "02_train_models/student.png",
    "03_planner_walkthrough/conflict_render.png", "04_baselines/dagger_rounds.png",
    "04_benchmark/episode_frames.png", "05_ablations/ablations.png", "06_tables/success_vs_arms.png",
    "06_tables/latency_vs_arms.png", "07_pick_and_place/filmstrip-paper.png",
    "07_pick_and_place/filmstrip-staggered.png", "08_diffusion_ql/training.png",
    "09_beyond_the_paper/suite.png", "09_beyond_the_paper/latency_arms.png",
    "10_moving_targets/latency_sweep.png", "10_moving_targets/filmstrip.png",
]


def stage_rows(stages: Path) -> list[str]:
    """The stage table: each stage's minutes (its last run, where it ran twice) and, where the
    run folder has a ``commits.tsv``, its commit; the sums of the budgeted groups against their
    budgets."""
    latest = tables.stage_minutes(stages)
    commits = {}
    if (stages.parent / "commits.tsv").exists():
        commits = dict(line.split("\t")[:2] for line in (stages.parent / "commits.tsv").read_text().splitlines()
                       if line.strip())
    rows = ["| stage | minutes | commit |" if commits else "| stage | minutes |", "|---|---|---|" if commits else "|---|---|"]
    rows += [f"| {stage} | {minutes:.1f} |" + (f" {commits.get(stage, '')} |" if commits else "")
             for stage, minutes in latest.items()]
    groups = {"01-07": [s for s in latest if s[:2] <= "07"], "08": [s for s in latest if s[:2] == "08"],
              "09": [s for s in latest if s[:2] == "09"], "10": [s for s in latest if s[:2] == "10"],
              "01-10": list(latest)}
    pad = " |" if commits else ""
    for group, members in groups.items():
        if members:
            total = sum(latest[s] for s in members)
            rows.append(f"| **stages {group}** | **{total:.1f}** (budget {BUDGETS[group]:.0f}) |{pad}")
    return rows


def report(runs: Path, figures: Path | None, page: Path) -> str:
    if not runs.is_dir():
        raise SystemExit(f"{runs}: no such run folder")
    lines = [f"# The run in `{runs}`", ""]
    stages = runs / "stages.tsv"
    lines += ["## Time per stage", ""]
    lines += stage_rows(stages) if stages.exists() else [f"(no `{stages}` yet)"]
    results = sorted((runs / "04_benchmark").glob("*/results.jsonl"))
    lines += ["", "## Tables 1-2 in one: average success per arm count, ours (the paper's)", ""]
    lines.append(tables.headline_table(tables.summarise(tables.load(results))).strip() if results
                 else "(not written yet: `04_benchmark/*/results.jsonl`)")
    for title, rel in TABLES:
        lines += ["", f"## {title}", ""]
        path = runs / rel
        lines.append(path.read_text().strip() if path.exists() else f"(not written yet: `{rel}`)")
    if figures is not None:
        figures.mkdir(parents=True, exist_ok=True)
        shown = []
        for rel in FIGURES:
            path = runs / rel
            if path.exists():
                dest = figures / rel.replace("/", "-")
                shutil.copyfile(path, dest)
                shown.append(f"![{rel}]({os.path.relpath(dest, page.parent)})")
        lines += ["", "## Figures", ""] + shown
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path, help="a run's folder, e.g. runs/cpu")
    ap.add_argument("--out", type=Path, required=True, help="the Markdown page to write")
    ap.add_argument("--figures", type=Path, help="copy the run's main figures here and link them")
    args = ap.parse_args(argv)
    io.atomic_write_text(args.out, report(args.runs, args.figures, args.out))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
