"""The paper's Tables 1-2 and the benchmark figures, from ``results.jsonl`` records.

Success per (planner, arm count, difficulty); the "average" is the unweighted mean of the three
buckets, as in the paper (a bucket without episodes counts as missing, not as 0). Intervals are
Wilson 95% intervals on the pooled episodes of an arm count (the buckets are equal-sized in the
kit's task sets, so the pooled rate equals the average up to rounding).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from dgmap.errors import DgmapError
from dgmap.experiments.benchmark import QL_GRID, counted, met_conflict, read_results
from dgmap.experiments.stats import exact_paired, holm, wilson
from dgmap.world.tasks import Task, load_task

BUCKETS = ("easy", "medium", "hard")
ARMS = (3, 4, 5, 6, 7, 8)
LATENCY_PARTS = ("sample_seconds", "repair_seconds", "check_seconds", "search_seconds",
                 "observe_seconds", "escape_seconds")
"""A replanning call's parts (``CallRecord``); records made before observation (or the solo
escape) was timed on its own lack ``observe_seconds`` (``escape_seconds``): 0 here, it was inside
sampling and Repair (the search)."""

# Tables 1 and 2 of the paper (success rates; None where the paper prints "-": no successes).
PAPER = {
    "dgmap": {3: (0.984, 0.975, 0.965), 4: (0.981, 0.969, 0.953), 5: (0.972, 0.958, 0.905),
              6: (0.976, 0.921, 0.888), 7: (0.955, 0.918, 0.907), 8: (0.951, 0.933, 0.888)},
    "baseline-ld": {3: (0.349, 0.426, 0.460), 4: (0.032, 0.024, 0.060), 5: (0.224, 0.0, 0.0),
                    6: (0.145, 0.011, 0.008), 7: (0.113, 0.0, 0.0), 8: (0.067, 0.0, 0.0)},
    "baseline-ed": {3: (0.980, 0.973, 0.943), 4: (0.973, 0.961, 0.950), 5: (0.963, 0.947, 0.891),
                    6: (0.950, 0.887, 0.882), 7: (0.950, 0.913, 0.891), 8: (0.951, 0.911, 0.859)},
}
PAPER_AVERAGE = {
    "dgmap": (0.975, 0.968, 0.945, 0.928, 0.926, 0.924),
    "baseline-ld": (0.412, 0.039, 0.075, 0.055, 0.038, 0.022),
    "baseline-ed": (0.965, 0.961, 0.934, 0.906, 0.917, 0.907),
}
# Table 5 of the paper: average success of DG-MAP with the DiffusionQL models; and its
# pick-and-place variant (success, steps), beside DG-MAP's (0.890, 5390).
PAPER_QL_AVERAGE = (0.973, 0.970, 0.955, 0.923, 0.924, 0.919)
PAPER_QL_PICKPLACE = (0.908, 5254)
LABELS = {"dgmap": "DG-MAP", "dgmap-ql": "DG-MAP (DiffusionQL models)", "dgmap-rebranch": "DG-MAP (Rebranch only)",
          "dgmap-repair": "DG-MAP (Repair only)", "no-search": "No search",
          "baseline-ld": "Baseline-LD (DAgger)", "baseline-ld-bc": "Baseline-LD (BC)",
          "baseline-ed": "Baseline-ED (DAgger)", "baseline-ed-bc": "Baseline-ED (BC)",
          "birrt-centralized": "BiRRT (centralized)", "reference": "DG-MAP (reference config)",
          "dgmap-ddim4": "DG-MAP (BC models, DDIM-4, no student)",
          "dgmap-bc-critic": "DG-MAP (BC models, the QL critic keeps 5 of 25)",
          "dgmap-ql-first": "DG-MAP (QL models, first 5 of 5)"}


def load(paths) -> list[dict]:
    """Records of all given results, the last record winning per (planner, task)."""
    by_key = {}
    for r in read_results(*([paths] if isinstance(paths, (str, Path)) else paths)):
        by_key[(r["planner"], r["task_id"])] = r
    return list(by_key.values())


def summarise(records: list[dict]) -> dict:
    """``{planner: {arms: {bucket|'all': (successes, episodes)}}}``; episodes whose start is in
    contact on the real meshes are left out (:func:`dgmap.experiments.benchmark.counted`)."""
    out: dict = {}
    for r in counted(records)[0]:
        cell = out.setdefault(r["planner"], {}).setdefault(int(r["arms"]), {})
        for key in (r["difficulty"], "all"):
            k, n = cell.get(key, (0, 0))
            cell[key] = (k + int(bool(r["success"])), n + 1)
    return out


def average(cell: dict) -> float | None:
    rates = [cell[b][0] / cell[b][1] for b in BUCKETS if b in cell and cell[b][1]]
    return float(np.mean(rates)) if rates else None


def _fmt(x, digits=3) -> str:
    return "n/a" if x is None else f"{x:.{digits}f}"


def paper_table(summary: dict, baseline: str, fmt: str = "md") -> str:
    """Table 1 (baseline-ld) or 2 (baseline-ed): ours and the paper's per bucket and average."""
    cols = ["Arms"]
    for b in BUCKETS + ("average",):
        cols += [f"{b} {LABELS[baseline].split(' ')[0]}", f"{b} DG-MAP"]
    rows = []
    for n in ARMS:
        row = [str(n)]
        for j, b in enumerate(BUCKETS + ("average",)):
            for planner in (baseline, "dgmap"):
                cell = summary.get(planner, {}).get(n, {})
                ours = average(cell) if b == "average" else (
                    cell[b][0] / cell[b][1] if b in cell and cell[b][1] else None)
                paper = (PAPER_AVERAGE[planner][ARMS.index(n)] if b == "average"
                         else PAPER[planner][n][j])
                row.append(f"{_fmt(ours)} ({_fmt(paper)})")
        rows.append(row)
    return _render(cols, rows, fmt, f"Success, ours (paper), {LABELS[baseline]} vs DG-MAP")


def methods_table(summary: dict, fmt: str = "md") -> str:
    """Every planner's average success per arm count, with the Wilson interval and episodes."""
    cols = ["Method"] + [f"{n} arms" for n in ARMS]
    rows = []
    for planner in [p for p in LABELS if p in summary]:
        row = [LABELS[planner]]
        for n in ARMS:
            cell = summary[planner].get(n)
            if not cell:
                row.append("")
                continue
            k, m = cell["all"]
            lo, hi = wilson(k, m)
            row.append(f"{_fmt(average(cell))} [{lo:.2f}, {hi:.2f}] n={m}")
        rows.append(row)
    return _render(cols, rows, fmt, "Average success per arm count [Wilson 95%] (episodes)")


HEADLINE = ("dgmap", "baseline-ed", "baseline-ld", "no-search", "birrt-centralized",
            "baseline-ed-bc", "baseline-ld-bc")
"""The front page's rows: the paper's three methods, then the controls and the clones."""


def headline_table(summary: dict, fmt: str = "md") -> str:
    """Tables 1-2 in one: each method's average success per arm count, the paper's in
    parentheses where it has one (DG-MAP and the two baselines), our lowest Wilson bound over
    the arm counts at the end."""
    cols = ["Method"] + [f"{n} arms" for n in ARMS] + ["episodes per arm count", "lowest Wilson 95% bound"]
    rows = []
    for planner in [p for p in HEADLINE if p in summary]:
        row, lows, counts = [LABELS[planner]], [], set()
        for j, n in enumerate(ARMS):
            cell = summary[planner].get(n)
            if not cell:
                row.append("")
                continue
            ours = _fmt(average(cell))
            paper = PAPER_AVERAGE.get(planner)
            row.append(f"{ours} ({_fmt(paper[j])})" if paper else ours)
            lows.append(wilson(*cell["all"])[0])
            counts.add(cell["all"][1])
        row.append(", ".join(str(c) for c in sorted(counts)))
        row.append(f"{min(lows):.2f}" if lows else "")
        rows.append(row)
    return _render(cols, rows, fmt, "Average success per arm count, ours (the paper's)")


def ql_table(summary: dict, fmt: str = "md", bc: str = "dgmap-ddim4") -> str:
    """Table 5: average success per arm count of DG-MAP with the behaviour-cloned models (planner
    ``bc``: by default at DDIM-4 without the student, as the QL actors sample) and with the
    DiffusionQL ones (their critic keeps 5 of 25), ours (paper), with our episodes' Wilson
    intervals."""
    cols = ["Arms", "DG-MAP (BC models)", "DG-MAP (QL models)", "difference"]
    rows = []
    for j, n in enumerate(ARMS):
        row, avg = [str(n)], []
        for planner, paper in ((bc, PAPER_AVERAGE["dgmap"][j]), ("dgmap-ql", PAPER_QL_AVERAGE[j])):
            cell = summary.get(planner, {}).get(n)
            if not cell:
                row.append(f"n/a ({_fmt(paper)})")
                avg.append(None)
                continue
            lo, hi = wilson(*cell["all"])
            avg.append(average(cell))
            row.append(f"{_fmt(avg[-1])} ({_fmt(paper)}) [{lo:.2f}, {hi:.2f}] n={cell['all'][1]}")
        diff = None if None in avg else avg[1] - avg[0]
        row.append(f"{'n/a' if diff is None else f'{diff:+.3f}'} "
                   f"({PAPER_QL_AVERAGE[j] - PAPER_AVERAGE['dgmap'][j]:+.3f})")
        rows.append(row)
    how = ("both at DDIM-4, the BC models without the student, the QL critic keeping 5 of 25"
           if bc == "dgmap-ddim4" else f"BC models: {LABELS.get(bc, bc)}")
    return _render(cols, rows, fmt, f"Table 5: average success, ours (paper) [Wilson 95% of all "
                                    f"our episodes]; {how}")


QL_GRID_CELLS = tuple((name, actor.upper(), {"first": "first 5 of 5", "critic": "critic keeps 5 of 25"}[pick])
                      for name, (actor, pick) in QL_GRID.items())
"""Table 5's grid (:data:`dgmap.experiments.benchmark.QL_GRID`): planner, actor, pick; every
cell samples by DDIM-4 without the student."""
QL_GRID_PAIRS = (
    ("actor, with the critic's pick", "dgmap-bc-critic", "dgmap-ql"),
    ("actor, first 5 of 5", "dgmap-ddim4", "dgmap-ql-first"),
    ("pick, BC actor", "dgmap-ddim4", "dgmap-bc-critic"),
    ("pick, QL actor", "dgmap-ql-first", "dgmap-ql"),
    ("sampler: the student against DDIM-4 (BC, first 5 of 5)", "dgmap", "dgmap-ddim4"),
    ("all three (Table 5 before: the student against QL with its critic)", "dgmap", "dgmap-ql"),
)
"""The grid's paired comparisons: what changes, planner A, planner B (one factor at a time,
and the old Table 5's comparison, which changed all three)."""


def ql_grid_table(records: list[dict], fmt: str = "md") -> str:
    """Table 5's grid: success of each cell of :data:`QL_GRID_CELLS` and of the default planner
    (the one-step student) per arm count, then each comparison of :data:`QL_GRID_PAIRS` episode
    by episode on the tasks both ran: the tasks only A / only B solved, the exact paired p-value
    (:func:`~dgmap.experiments.stats.exact_paired`) and its Holm adjustment over the comparisons
    made, and how the failures ended. Cells or comparisons without records are left out."""
    by = {}
    for r in records:
        by.setdefault(r["planner"], {})[r["task_id"]] = r
    cells = [(p, f"{actor}, {pick}") for p, actor, pick in QL_GRID_CELLS] + [("dgmap", "BC, the default (student, 5)")]
    cells = [(p, name) for p, name in cells if p in by]
    if not cells:
        raise DgmapError("no records of Table 5's grid")
    rows = []
    for n in [*ARMS, None]:
        row = ["all" if n is None else str(n)]
        for p, _ in cells:
            rs = [r for r in by[p].values() if n is None or int(r["arms"]) == n]
            row.append(f"{sum(r['success'] for r in rs)}/{len(rs)}" if rs else "n/a")
        if any(c != "n/a" for c in row[1:]):
            rows.append(row)
    grid = _render(["Arms", *(name for _, name in cells)], rows, fmt,
                   "Table 5's grid: tasks solved, actor x pick at DDIM-4 (no student), and the default")
    pairs, body = [], []
    for what, a, b in QL_GRID_PAIRS:
        if a not in by or b not in by:
            continue
        shared = sorted(set(by[a]) & set(by[b]))
        sa = np.array([by[a][t]["success"] for t in shared], bool)
        sb = np.array([by[b][t]["success"] for t in shared], bool)
        only_a, only_b = int((sa & ~sb).sum()), int((sb & ~sa).sum())
        pairs.append(exact_paired(only_a, only_b))

        def failures(p):
            f = [_failure(by[p][t]) for t in shared]
            return " / ".join(str(f.count(k)) for k in ("collision", "step limit", "error"))

        body.append([what, LABELS.get(a, a), LABELS.get(b, b), str(len(shared)),
                     f"{sa.sum()} / {sb.sum()}", f"{only_a} / {only_b}", f"{pairs[-1]:.3g}",
                     f"{failures(a)}; {failures(b)}"])
    for row, adjusted in zip(body, holm(pairs)):
        row.insert(7, f"{adjusted:.3g}")
    paired = _render(["What changes", "A", "B", "Tasks", "Solved: A / B", "Only A / only B", "exact p",
                      f"Holm-adjusted p ({len(body)} comparisons)",
                      "Failures A; B (collision / step limit / error)"], body, fmt,
                     "Table 5's grid, one factor at a time: the same tasks, episode by episode")
    return grid + "\n" + paired


def timing_table(records: list[dict], fmt: str = "md") -> str:
    """Median steps of successful episodes and median planning time per replanning call."""
    cols = ["Method", "Arms", "Episodes", "Median steps (success)", "Median s / call",
            "Sampling %", "Repair %", "Checking %", "Search %", "Observing %", "Escape %",
            "Episodes with a conflict",
            "Failures: collision / step limit / error"]
    rows = []
    groups: dict = {}
    for r in records:
        groups.setdefault((r["planner"], int(r["arms"])), []).append(r)
    for planner in [p for p in LABELS if any(k[0] == p for k in groups)]:
        for n in ARMS:
            rs = groups.get((planner, n))
            if not rs:
                continue
            steps = [r["steps"] for r in rs if r["success"]]
            per_call = [r["plan_seconds_median"] for r in rs if r["plan_seconds_median"] is not None]
            split = np.array([[r.get(k, 0.0) for k in LATENCY_PARTS] for r in rs]).sum(0)
            share = split / split.sum() * 100 if split.sum() > 0 else np.zeros(len(LATENCY_PARTS))
            rows.append([LABELS[planner], str(n), str(len(rs)),
                         f"{np.median(steps):.0f}" if steps else "n/a",
                         f"{np.median(per_call):.3f}" if per_call else "n/a",
                         *(f"{s:.0f}" for s in share),
                         str(sum(met_conflict(r) for r in rs)),
                         " / ".join(str(sum(_failure(r) == k for r in rs))
                                    for k in ("collision", "step limit", "error"))])
    return _render(cols, rows, fmt, "Steps and planning latency")


def paired_table(records: list[dict], a: str = "dgmap", b: str = "dgmap-ql", fmt: str = "md") -> str:
    """Planner ``b`` against ``a`` episode by episode, on the tasks both ran, per arm count:
    which solved it, the steps of the episodes both solved, and how hard the search worked
    (calls, nodes expanded and Repairs per episode, episodes with a Repair, median planning
    seconds per call)."""
    by = {p: {r["task_id"]: r for r in records if r["planner"] == p} for p in (a, b)}
    shared = sorted(set(by[a]) & set(by[b]))
    if not shared:
        raise DgmapError(f"no task ran with both {a!r} and {b!r}")
    la, lb = LABELS.get(a, a), LABELS.get(b, b)
    cols = ["Arms", "Episodes", "Solved: both / only A / only B / neither", "Mean steps, both solved",
            "Calls", "Nodes expanded", "Repairs", "Episodes with a Repair", "Median s / call"]
    rows = []
    for n in [*ARMS, None]:
        ids = [t for t in shared if n is None or int(by[a][t]["arms"]) == n]
        if not ids:
            continue
        ra, rb = [by[a][t] for t in ids], [by[b][t] for t in ids]
        sa, sb = np.array([r["success"] for r in ra], bool), np.array([r["success"] for r in rb], bool)
        both = sa & sb

        def pair(key, rs_a=ra, rs_b=rb, mask=None, digits=1):
            va = [r.get(key) or 0 for k, r in enumerate(rs_a) if mask is None or mask[k]]
            vb = [r.get(key) or 0 for k, r in enumerate(rs_b) if mask is None or mask[k]]
            if not va:
                return "n/a"
            return f"{np.mean(va):.{digits}f} / {np.mean(vb):.{digits}f}"

        def median_call(rs):
            v = [r["plan_seconds_median"] for r in rs if r.get("plan_seconds_median") is not None]
            return f"{np.median(v):.3f}" if v else "n/a"

        rows.append(["all" if n is None else str(n), str(len(ids)),
                     f"{both.sum()} / {(sa & ~sb).sum()} / {(sb & ~sa).sum()} / {(~sa & ~sb).sum()}",
                     pair("steps", mask=both, digits=0), pair("calls"), pair("expanded"),
                     pair("repairs", digits=2),
                     f"{sum((r.get('repairs') or 0) > 0 for r in ra)} / {sum((r.get('repairs') or 0) > 0 for r in rb)}",
                     f"{median_call(ra)} / {median_call(rb)}"])
    return _render(cols, rows, fmt, f"A = {la}, B = {lb}: episode by episode on the same tasks "
                                    "(each cell A / B; calls to Repairs: means per episode)")


def ablation_table(rows: list[dict], fmt: str = "md") -> str:
    """The ablations' rows (``dgmap.experiments.ablations.summarise``) as a table."""
    cols = ["Setting", "Arms", "Success", "Wilson 95%", "Median s / call", "Median steps"]
    body = [[r["setting"], str(r["arms"]), f"{r['success']}/{r['episodes']}",
             f"{r['wilson'][0]:.2f}-{r['wilson'][1]:.2f}", _fmt(r["median_s_per_call"]),
             _fmt(r["median_steps"], 0)] for r in rows]
    return _render(cols, body, fmt, "Ablations on hard tasks, one setting changed at a time")


def _failure(r: dict) -> str | None:
    if r["success"]:
        return None
    return "error" if r.get("error") else "collision" if r.get("collision") else "step limit"


def _render(cols, rows, fmt, caption) -> str:
    if fmt == "md":
        lines = [f"**{caption}**", "", "| " + " | ".join(cols) + " |",
                 "|" + "|".join("---" for _ in cols) + "|"]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        return "\n".join(lines) + "\n"
    esc = lambda s: s.replace("%", r"\%").replace("_", r"\_")  # noqa: E731
    lines = [r"\begin{table}[ht]", r"\centering", r"\resizebox{\textwidth}{!}{%",
             r"\begin{tabular}{@{}" + "l" * len(cols) + "@{}}", r"\toprule",
             " & ".join(esc(c) for c in cols) + r" \\ \midrule"]
    lines += [" & ".join(esc(c) for c in r) + r" \\" for r in rows]
    lines += [r"\bottomrule", r"\end{tabular}}", rf"\caption{{{esc(caption)}}}", r"\end{table}"]
    return "\n".join(lines) + "\n"


def markdown_tables(records: list[dict]) -> str:
    s = summarise(records)
    parts = [methods_table(s)]
    for baseline in ("baseline-ld", "baseline-ed"):
        if "dgmap" in s or baseline in s:
            parts.append(paper_table(s, baseline))
    parts.append(timing_table(records))
    return "\n".join(parts)


def stage_minutes(path: str | Path) -> dict[str, float]:
    """Minutes per stage of ``make reproduce`` from its ``stages.tsv`` (stage, seconds), in the
    order the stages first ran. A stage that ran more than once (an interrupted run, restarted)
    counts with its last run, and keeps its place."""
    latest: dict[str, float] = {}
    for line in Path(path).read_text().splitlines():
        if not line.strip():
            continue
        stage, seconds = line.split("\t")[:2]
        latest[stage] = float(seconds) / 60
    return latest


def stage_table(path: str | Path) -> str:
    """The time per stage of ``make reproduce`` (:func:`stage_minutes`) as a table."""
    rows, total = [], 0.0
    for stage, minutes in stage_minutes(path).items():
        total += minutes * 60
        rows.append([stage, f"{minutes:.1f}"])
    rows.append(["total", f"{total / 60:.1f}"])
    return _render(["Stage", "Minutes"], rows, "md", "Time per stage")


def find_task(task_id: str, folders) -> Task:
    """The task ``task_id`` from the first of ``folders`` that holds ``<task_id>.json``."""
    folders = [Path(f) for f in folders]
    for folder in folders:
        if (folder / f"{task_id}.json").exists():
            return load_task(folder / f"{task_id}.json")
    raise DgmapError(f"task {task_id!r}: no {task_id}.json in {', '.join(map(str, folders))}")


def failures_first(runs: dict[str, str | Path], task_folders, per_run: int = 2) -> list[tuple]:
    """Up to ``per_run`` episodes of each run (name: its results file), failures first, then by
    task id: ``(name, record, task, trajectory (T+1, N, 6) rad)``, the task found in
    ``task_folders``. Episodes whose trajectory file is missing are left out."""
    picked = []
    for name, results in runs.items():
        records = sorted(read_results(results), key=lambda r: (r["success"], r["task_id"]))
        for r in records[:per_run]:
            saved = Path(results).parent / "trajectories" / f"{r['task_id']}.npz"
            if saved.exists():
                picked.append((name, r, find_task(r["task_id"], task_folders),
                               np.load(saved)["trajectory"]))
    return picked


def plot_success(summary: dict, ax=None):
    import matplotlib.pyplot as plt

    ax = ax or plt.gca()
    for i, planner in enumerate(p for p in LABELS if p in summary):
        arms = [n for n in ARMS if n in summary[planner]]
        avg = [average(summary[planner][n]) for n in arms]
        ci = np.array([wilson(*summary[planner][n]["all"]) for n in arms])
        ax.errorbar(arms, avg, yerr=[np.array(avg) - ci[:, 0], ci[:, 1] - np.array(avg)],
                    marker="o", capsize=3, color=f"C{i}", label=LABELS[planner])
        if planner in PAPER_AVERAGE:
            ax.plot(ARMS, PAPER_AVERAGE[planner], ls=":", color=f"C{i}",
                    label=f"{LABELS[planner].split(' (')[0]} (paper)")
    ax.set(xlabel="arms", ylabel="success (average over difficulties)", ylim=(-0.02, 1.02),
           title="Success vs arm count")
    ax.legend(fontsize=7)
    return ax


def plot_latency(records: list[dict], planner: str = "dgmap", ax=None):
    """Mean planning time per replanning call vs arms, split into its parts (stacked)."""
    import matplotlib.pyplot as plt

    ax = ax or plt.gca()
    parts = LATENCY_PARTS
    arms = sorted({int(r["arms"]) for r in records if r["planner"] == planner})
    bottom = np.zeros(len(arms))
    for k, part in enumerate(parts):
        vals = []
        for n in arms:
            rs = [r for r in records if r["planner"] == planner and int(r["arms"]) == n]
            calls = sum(r["calls"] for r in rs)
            vals.append(sum(r.get(part, 0.0) for r in rs) / max(calls, 1))
        ax.bar(arms, vals, bottom=bottom, label=part.replace("_seconds", ""), color=f"C{k}")
        bottom += np.array(vals)
    ax.set(xlabel="arms", ylabel="seconds per replanning call (mean)",
           title=f"{LABELS.get(planner, planner)}: planning time per call")
    ax.legend(fontsize=8)
    return ax


def render(results, out: str | Path) -> list[Path]:
    """tables.md, tables.tex, summary.json, success_vs_arms.png, latency_vs_arms.png in ``out``."""
    # no matplotlib.use("Agg") here: in a notebook it switched the kernel's backend, and every
    # figure after it (notebook 04's) showed nothing; headless, matplotlib picks Agg by itself
    import matplotlib.pyplot as plt

    from dgmap.io import atomic_write_text

    records = load(results)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    s = summarise(records)
    written = []
    atomic_write_text(out / "tables.md", markdown_tables(records))
    tex = [methods_table(s, "tex")] + [paper_table(s, b, "tex") for b in ("baseline-ld", "baseline-ed")]
    atomic_write_text(out / "tables.tex", "\n".join(tex + [timing_table(records, "tex")]))
    atomic_write_text(out / "summary.json", json.dumps(
        {p: {str(n): {b: list(v) for b, v in c.items()} | {"average": average(c)}
             for n, c in arms.items()} for p, arms in s.items()}, indent=1))
    written += [out / "tables.md", out / "tables.tex", out / "summary.json"]
    fig, ax = plt.subplots(figsize=(6, 4))
    plot_success(s, ax)
    fig.tight_layout()
    fig.savefig(out / "success_vs_arms.png", dpi=120)
    plt.close(fig)
    written.append(out / "success_vs_arms.png")
    planners = [p for p in ("dgmap", "reference") if p in s]
    if planners:
        fig, axes = plt.subplots(1, len(planners), figsize=(6 * len(planners), 4), squeeze=False)
        for ax, p in zip(axes[0], planners):
            plot_latency(records, p, ax)
        fig.tight_layout()
        fig.savefig(out / "latency_vs_arms.png", dpi=120)
        plt.close(fig)
        written.append(out / "latency_vs_arms.png")
    return written
