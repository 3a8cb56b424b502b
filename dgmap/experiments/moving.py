"""Notebook 10: moving targets in real time, Ha et al.'s dynamic benchmark (docs/moving.md).

Every arm's target moves on the episode clock, linearly in joint space from its file's
``start_goal_config`` to its ``goal_config`` over 10 s (:class:`dgmap.world.env.World`
``moving=True``), and the world runs while the planner thinks (:func:`dgmap.planner.run_episode`
``dynamic=True``): every row of a table is one :func:`dgmap.experiments.benchmark.run_benchmark`
on the same task files, under the same clock, charge per call and replanning rule; rows differ
in the planner alone. Beside them, the **ceiling**: DG-MAP on the same tasks with the targets
frozen where they start, within the same 200 steps.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from dgmap.experiments import benchmark
from dgmap.experiments.benchmark import counted, read_results, slug
from dgmap.experiments.stats import exact_paired, wilson

LED = "DG-MAP, goal line and leading the target"
LED_OPTIONS = {"goal_line": True, "lead_target": True}
ROWS: tuple[tuple[str, str, dict], ...] = (
    ("DG-MAP", "dgmap", {}),
    ("DG-MAP with the goal line", "dgmap", {"goal_line": True}),
    (LED, "dgmap", LED_OPTIONS),
    ("no search", "no-search", {}),
    ("Baseline-ED (DAgger)", "baseline-ed", {}),
    ("Baseline-LD (DAgger)", "baseline-ld", {}),
    ("centralized BiRRT (Ha et al.'s expert loop)", "birrt-centralized", {}),
)
"""The fixed-latency table's rows: (label, planner, options). The goal line
(:attr:`dgmap.planner.PlannerConfig.goal_line`) is one more candidate per arm and the lead
(:attr:`~dgmap.planner.PlannerConfig.lead_target`) aims at where the target is going, both off
in the paper's method; BiRRT plans to the goal of the moment and replans by the same rule as
every row."""
CEILING = "DG-MAP, targets frozen (the ceiling)"
CEILING_LINE = "DG-MAP with the goal line, targets frozen"
"""The ceiling of the rows with the goal line (the lead does nothing on a standing target)."""
MEASURED_ROWS: tuple[tuple[str, str, dict], ...] = (
    ("DG-MAP", "dgmap", {}),
    (LED, "dgmap", LED_OPTIONS),
    ("reference (the released code's way)", "reference", {}),
    ("no search", "no-search", {}),
    ("Baseline-ED (DAgger)", "baseline-ed", {}),
    ("Baseline-LD (DAgger)", "baseline-ld", {}),
)
"""The measured-latency rows (each call charged its own wall time, one worker): the reference
samples DDPM-100 arm after arm with PyBullet checks, about a second per call and arm, so it runs
on the first ``reference_tasks`` tasks per arm count, and DG-MAP's rows are compared on those.
The policies (no search, the baselines) are here too: their calls take milliseconds, and a fixed
charge of a DG-MAP call's size costs a policy that acts one step per call a step in two."""


@dataclass(frozen=True)
class MovingRun:
    """Where a notebook-10 run put its results: ``{label: results file}`` per table."""

    tasks: Path
    fixed: dict[str, Path]
    ceiling: Path
    ceiling_line: Path
    measured: dict[str, Path]
    sweep: dict[float, Path]


def make_tasks(data_dir, arms, per_arms: int, seed: int = 0, bucket: str = "medium") -> Path:
    """``per_arms`` moving-target test tasks per arm count into ``data_dir/tasks/moving`` (as
    ``dgmap tasks --dynamic --difficulty medium`` makes them)."""
    return benchmark.make_task_set(Path(data_dir) / "tasks" / "moving", arms, per_arms, seed,
                                   buckets=(bucket,), dynamic=True)


def subset(folder: Path, out: Path, arms, per_arms: int) -> Path:
    """A folder of links to the first ``per_arms`` tasks per arm count of ``folder`` (the
    measured rows' and the sweep's tasks): the same files, fewer of them."""
    out.mkdir(parents=True, exist_ok=True)
    from dgmap.world.tasks import task_files

    files = task_files(folder)
    for n in arms:
        mine = sorted(f for f in files if re.search(rf"-{n}arm-", f.name))[:per_arms]
        for f in mine:
            link = out / f.name
            if not link.exists():
                link.symlink_to(f.resolve())
    return out


def run(data_dir, out, arms, per_arms: int, workers: int, checkpoints, models: str, latency: float,
        replan_steps: int, sweep_arms, sweep_latencies, reference_tasks: int, seed: int = 0,
        rows=ROWS, measured_rows=MEASURED_ROWS) -> MovingRun:
    """Every table of notebook 10 (each run resumes): the fixed-latency rows and the ceiling on
    all tasks, the measured rows on the first ``reference_tasks`` per arm count (one worker, so
    a call's wall time is its own), DG-MAP with the goal line and the lead (:data:`LED`) at each
    charge of ``sweep_latencies`` on the tasks of ``sweep_arms``."""
    out = Path(out)
    folder = make_tasks(data_dir, arms, per_arms, seed)
    moving = dict(dynamic=True, replan_steps=replan_steps)
    common = dict(checkpoints=checkpoints, profile=models)
    fixed = {label: benchmark.run_benchmark(folder, planner, out / "fixed" / slug(label), workers,
                                            options=options, latency=latency, **moving, **common)
             for label, planner, options in rows}
    frozen = {"max_steps": benchmark.MOVING_MAX_STEPS}
    ceiling = benchmark.run_benchmark(folder, "dgmap", out / "ceiling", workers, world=frozen, **common)
    ceiling_line = benchmark.run_benchmark(folder, "dgmap", out / "ceiling-goal-line", workers,
                                           options={"goal_line": True}, world=frozen, **common)
    few = subset(folder, out / "tasks-measured", arms, reference_tasks)
    measured = {label: benchmark.run_benchmark(few, planner, out / "measured" / slug(label), 1,
                                               options=options, latency="measured", **moving, **common)
                for label, planner, options in measured_rows}
    swept = subset(folder, out / "tasks-sweep", sweep_arms, per_arms)
    sweep = {}
    for charge in sweep_latencies:
        if charge == latency and fixed.get(LED) is not None:   # that row, already run on every task
            sweep[charge] = fixed[LED]                          # (sweep_rows keeps sweep_arms)
            continue
        sweep[charge] = benchmark.run_benchmark(swept, "dgmap", out / "sweep" / f"latency-{charge:g}",
                                                workers, options=LED_OPTIONS, latency=charge,
                                                **moving, **common)
    return MovingRun(folder, fixed, ceiling, ceiling_line, measured, sweep)


def _by_arms(records, arms) -> dict[int, list[dict]]:
    kept, _ = counted(records)
    return {n: [r for r in kept if r["arms"] == n] for n in arms}


def table_rows(results: dict[str, list[dict]], arms, reference: str = "DG-MAP") -> list[dict]:
    """Per row and arm count: successes, episodes, the Wilson interval, the failure kinds
    (collision / the 10-s limit / error) and, against ``reference``, the tasks only one of the
    two solved with the exact test on them."""
    ref = {r["task_id"]: r for r in counted(results.get(reference, []))[0]}
    out = []
    for label, records in results.items():
        for n, recs in _by_arms(records, arms).items():
            ok = sum(bool(r["success"]) for r in recs)
            lo, hi = wilson(ok, len(recs))
            row = {"row": label, "arms": n, "success": ok, "episodes": len(recs),
                   "rate": ok / len(recs) if recs else float("nan"), "wilson": [round(lo, 3), round(hi, 3)],
                   "collisions": sum(bool(r["collision"]) for r in recs),
                   "errors": sum(bool(r["error"]) for r in recs)}
            row["time_limit"] = len(recs) - ok - row["collisions"] - row["errors"]
            lat = [r["latency_median"] for r in recs if r.get("latency_median") is not None]
            if lat:
                row["latency_median"] = sorted(lat)[len(lat) // 2]
            if label != reference and ref:
                mine = {r["task_id"]: r for r in recs}
                both = [t for t in mine if t in ref]
                only_ref = sum(ref[t]["success"] and not mine[t]["success"] for t in both)
                only_this = sum(mine[t]["success"] and not ref[t]["success"] for t in both)
                row |= {"only_ref": only_ref, "only_this": only_this, "p": exact_paired(only_ref, only_this)}
            out.append(row)
    return out


def markdown(rows: list[dict], paired: bool = True, latency: bool = False) -> str:
    """A table of :func:`table_rows`: per row and arm count, solved / episodes; with ``paired``
    a second table of the failure kinds and the discordant pairs against the reference."""
    arms = list(dict.fromkeys(r["arms"] for r in rows))
    labels = list(dict.fromkeys(r["row"] for r in rows))
    by = {(r["row"], r["arms"]): r for r in rows}
    head = ["| row | " + " | ".join(f"{n} arms" for n in arms) + " |", "|---|" + "---|" * len(arms)]
    lines = list(head)
    for label in labels:
        cells = []
        for n in arms:
            r = by.get((label, n))
            if r is None or not r["episodes"]:
                cells.append("")
                continue
            cell = f"{r['success']}/{r['episodes']} ({r['rate']:.2f})"
            if latency and "latency_median" in r:
                cell += f", {r['latency_median'] * 1000:.0f} ms"
            cells.append(cell)
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    if not paired:
        return "\n".join(lines) + "\n"
    lines += ["", "Failures (collision / 10-s limit / error) and the tasks only the first row / only "
              "this row solved (exact p):", "", *head]
    for label in labels:
        cells = []
        for n in arms:
            r = by.get((label, n))
            if r is None:
                cells.append("")
                continue
            cell = f"{r['collisions']} / {r['time_limit']} / {r['errors']}"
            if "only_ref" in r:
                cell += f"; {r['only_ref']} / {r['only_this']} (p {r['p']:.2g})"
            cells.append(cell)
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def fixed_table(run_: MovingRun, arms) -> tuple[list[dict], str]:
    """The fixed-latency rows with the ceilings as the last rows."""
    results = {label: read_results(path) for label, path in run_.fixed.items()}
    results[CEILING] = read_results(run_.ceiling)
    results[CEILING_LINE] = read_results(run_.ceiling_line)
    rows = table_rows(results, arms)
    return rows, markdown(rows)


def measured_table(run_: MovingRun, arms) -> tuple[list[dict], str]:
    results = {label: read_results(path) for label, path in run_.measured.items()}
    rows = table_rows(results, arms)
    return rows, markdown(rows, latency=True)


def sweep_rows(run_: MovingRun, arms) -> list[dict]:
    """Per charged latency and arm count: DG-MAP's successes."""
    out = []
    for charge, path in run_.sweep.items():
        for n, recs in _by_arms(read_results(path), arms).items():
            ok = sum(bool(r["success"]) for r in recs)
            lo, hi = wilson(ok, len(recs))
            out.append({"latency": charge, "arms": n, "success": ok, "episodes": len(recs),
                        "rate": ok / len(recs) if recs else float("nan"), "wilson": [lo, hi]})
    return out


def plot_sweep(rows: list[dict], ceiling: dict[int, float] | None = None):
    """Success against the charged seconds per call, one line per arm count (Wilson bands), the
    frozen-target ceiling dashed."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    for n in sorted({r["arms"] for r in rows}):
        mine = sorted((r for r in rows if r["arms"] == n), key=lambda r: r["latency"])
        x = [max(r["latency"], 0.005) for r in mine]
        line, = ax.plot(x, [r["rate"] for r in mine], "o-", label=f"{n} arms")
        ax.fill_between(x, [r["wilson"][0] for r in mine], [r["wilson"][1] for r in mine],
                        color=line.get_color(), alpha=0.15)
        if ceiling and n in ceiling:
            ax.axhline(ceiling[n], color=line.get_color(), ls="--", lw=1)
    ax.set_xscale("log")
    ax.set_xlabel("seconds charged per planning call (0 drawn at 0.005)")
    ax.set_ylabel("success, moving targets")
    ax.set_ylim(0, 1.02)
    ax.set_title("DG-MAP, goal line + lead: what a call's latency costs\n(dashed: DG-MAP, targets frozen)",
                 fontsize=10)
    ax.legend()
    fig.tight_layout()
    return fig
