"""Beyond the paper (notebook 09): every part of the method measured on the conflict-dense suite.

The suite (:func:`dgmap.experiments.suites.conflict_tasks`) keeps the test draws whose arms' own
expert plans collide side by side, so nearly every episode needs the search. Each setting of
:data:`SUITE_SETTINGS` is one change from the default (an :mod:`ablations` setting, run as its
own benchmark), compared with the default **episode by episode** on the same tasks: the
discordant pairs (tasks only one of the two solved) and the exact test on them
(:func:`dgmap.experiments.stats.exact_paired`), which resolves differences that unpaired
intervals on this many tasks cannot.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from dgmap.experiments import ablations, suites
from dgmap.experiments.benchmark import counted, met_conflict, slug
from dgmap.experiments.stats import exact_paired, holm, wilson
from dgmap.world import tasks as tasks_mod

REFERENCE = ablations.DEFAULT
SUITE_SETTINGS = (REFERENCE, "Repair with the single-arm model", "no search", "Rebranch only",
                  "Repair only", "hold plans off", "deadlock breaker off", "solo escape off",
                  "t* as Algorithm 1", "the paper as written", "centralized BiRRT",
                  "DDIM-4, no student")
"""The rows of notebook 09's table, the dual-arm model's control first: Repair's new plans from
the single-arm model on the ego's own observation (the paper's second model switched off)."""


def make_suite(folder: str | Path, arms, per_arms: int, bucket: str = "medium", seed: int = 0,
               progress: bool = False) -> dict[int, dict]:
    """The conflict suite's first ``per_arms`` tasks per arm count of ``arms`` into ``folder``
    (the same seed gives the same files), and beside it ``<folder>_draw.json``: per arm count,
    the tasks kept of those drawn and why the others were not. A draw already recorded for as
    many tasks is not drawn again."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    record = folder.parent / f"{folder.name}_draw.json"
    draws = {int(k): v for k, v in json.loads(record.read_text()).items()} if record.exists() else {}
    for n in arms:
        if draws.get(n, {}).get("kept") == per_arms:
            continue
        draw = suites.conflict_tasks(n, bucket, per_arms, seed)
        for task in draw.kept:
            tasks_mod.save_task(task, folder)
        draws[n] = {"kept": len(draw.kept), "drawn": draw.drawn, "no_conflict": draw.no_conflict,
                    "no_plan": draw.no_plan, "share": round(draw.share, 4), "bucket": bucket}
        tmp = record.with_name(f".{record.name}.tmp")
        tmp.write_text(json.dumps(draws, indent=1, sort_keys=True))
        os.replace(tmp, record)
        if progress:
            print(f"{n} arms: kept {len(draw.kept)} of {draw.drawn} draws ({draw.share:.2f})")
    return {n: draws[n] for n in arms}


def discordant(ref: dict[str, dict], recs: dict[str, dict]) -> dict:
    """On the tasks both ran (``{task id: record}`` each): how many, those only ``ref`` solved,
    those only ``recs`` solved, and how many ``ref`` solved."""
    both = set(recs) & set(ref)
    return {"paired_tasks": len(both),
            "only_ref": sum(bool(ref[t]["success"]) and not recs[t]["success"] for t in both),
            "only_this": sum(bool(recs[t]["success"]) and not ref[t]["success"] for t in both),
            "ref_on_these": sum(bool(ref[t]["success"]) for t in both)}


def paired_rows(results: dict[str, list[dict]], reference: str = REFERENCE,
                arms=None) -> list[dict]:
    """One row per setting of ``results`` (``{setting: episode records}``), on the tasks it ran
    (``arms``: only those arm counts): successes with the Wilson 95% interval, the share of
    episodes whose search met a conflict, Repairs per episode, and against ``reference`` on the
    tasks both ran: the tasks only the reference solved, those only this setting solved, the
    exact test's p-value and its Holm-adjusted value over every row compared (``p_holm``: the
    table's rows are one family of tests against the same default)."""
    def keep(recs):
        return {r["task_id"]: r for r in counted(recs)[0] if arms is None or r["arms"] in arms}

    ref = keep(results[reference]) if reference in results else {}
    rows = []
    for name, records in results.items():
        recs = keep(records)
        searched = all(str(r.get("planner", "dgmap")).startswith("dgmap") for r in recs.values())
        ok = sum(bool(r["success"]) for r in recs.values())
        lo, hi = wilson(ok, len(recs))
        row = {"setting": name, "episodes": len(recs), "success": ok,
               "rate": ok / len(recs) if recs else float("nan"), "wilson": [round(lo, 3), round(hi, 3)],
               # the search's counters: a planner without DG-MAP's search has none
               "conflict_share": (float(np.mean([met_conflict(r) for r in recs.values()]))
                                  if recs and searched else None),
               "budget_spent": sum(bool(r.get("plan_budget_spent")) for r in recs.values()),
               "repairs_per_episode": (float(np.mean([r.get("repairs", 0) for r in recs.values()]))
                                       if recs and searched else None),
               "median_s_per_call": (float(np.median(calls)) if (calls := [
                   r["plan_seconds_median"] for r in recs.values()
                   if r.get("plan_seconds_median") is not None]) else None)}
        if name != reference and ref:
            d = discordant(ref, recs)
            row |= {"paired_tasks": d["paired_tasks"], "only_default": d["only_ref"],
                    "only_this": d["only_this"], "p": exact_paired(d["only_ref"], d["only_this"]),
                    "default_on_these": d["ref_on_these"]}
        rows.append(row)
    tested = [r for r in rows if "p" in r]
    for r, adjusted in zip(tested, holm([r["p"] for r in tested])):
        r["p_holm"] = adjusted   # one family: every row against the default
    return rows


def table(rows: list[dict], alpha: float = 0.05) -> str:
    """Markdown: a row per setting, its paired comparison with the default, and whether it
    differs at ``alpha`` after Holm's correction over the rows."""
    lines = ["| setting | success [Wilson 95%] | episodes with a conflict | Repairs / episode | "
             "median s / call | out of budget | vs default: only default / only this (of tasks) "
             "| exact p | Holm p | differs |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        call = f"{r['median_s_per_call']:.3f}" if r["median_s_per_call"] is not None else "-"
        if "p" in r:
            vs = f"{r['only_default']} / {r['only_this']} (of {r['paired_tasks']})"
            p, p_holm = f"{r['p']:.3g}", f"{r['p_holm']:.3g}"
            differs = "yes" if r["p_holm"] < alpha else "no"
        else:
            vs, p, p_holm, differs = "(the reference)", "-", "-", "-"
        conflict = "-" if r["conflict_share"] is None else f"{r['conflict_share']:.2f}"
        repairs = "-" if r["repairs_per_episode"] is None else f"{r['repairs_per_episode']:.1f}"
        lines.append(f"| {r['setting']} | {r['success']}/{r['episodes']} = {r['rate']:.3f} "
                     f"[{r['wilson'][0]:.2f}, {r['wilson'][1]:.2f}] | {conflict} | {repairs} | {call} | "
                     f"{r.get('budget_spent', 0)} | {vs} | {p} | {p_holm} | {differs} |")
    return "\n".join(lines) + "\n"


def plot(rows: list[dict]):
    """Success with its Wilson interval per setting, the default's rate as a line; the figure."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 4))
    x = np.arange(len(rows))
    rate = np.array([r["rate"] for r in rows])
    err = np.array([[r["rate"] - r["wilson"][0], r["wilson"][1] - r["rate"]] for r in rows]).T
    colours = ["tab:red" if r.get("p_holm", 1.0) < 0.05 else "tab:blue" for r in rows]
    ax.bar(x, rate, yerr=err, color=colours, capsize=3)
    if rows and "p" not in rows[0]:
        ax.axhline(rows[0]["rate"], color="k", lw=0.8, ls="--", label=rows[0]["setting"])
        ax.legend(loc="lower left")
    ax.set_xticks(x, [r["setting"] for r in rows], rotation=35, ha="right")
    ax.set_ylabel("success on the conflict suite")
    ax.set_ylim(0, 1.05)
    ax.set_title("red: differs from the default in the paired exact test (Holm p < 0.05)")
    fig.tight_layout()
    return fig


def run(task_dir, out, names, workers, checkpoints, models, max_steps, options=None,
        costly=(), costly_tasks=None, plan_budget=None, node_budget=None) -> dict[str, Path]:
    """The settings ``names`` on the suite in ``task_dir`` (:func:`ablations.run`); the ``costly``
    ones on its first ``costly_tasks`` tasks per arm count (copies in ``out/costly_tasks``).
    ``options``: planner settings added to every DG-MAP setting (the suite's per-call cap);
    ``node_budget``: search nodes per episode, ``plan_budget``: seconds of planning per episode,
    for every row."""
    task_dirs = {}
    if costly and costly_tasks:
        sub = Path(out) / "costly_tasks"
        sub.mkdir(parents=True, exist_ok=True)
        by_arms: dict[int, list[Path]] = {}
        for path in sorted(Path(task_dir).glob("*.json")):
            by_arms.setdefault(tasks_mod.load_task(path).n_arms, []).append(path)
        for paths in by_arms.values():
            for path in paths[:costly_tasks]:
                if not (sub / path.name).exists():
                    (sub / path.name).write_bytes(path.read_bytes())
        task_dirs = {name: sub for name in costly}
    return ablations.run(task_dir, out, names, workers, checkpoints, models, max_steps, task_dirs,
                         extra_options=options, plan_budget=plan_budget, node_budget=node_budget)


# -- teams beyond the paper's 8 arms ----------------------------------------------------------

TEAM_PLANNERS = ("dgmap", "no-search", "birrt-centralized")
"""DG-MAP, the decentralised policy with no search, and centralized BiRRT (on a subset)."""


def run_teams(data_dir, out, arms, per_cell: int, birrt_per_cell: int, workers: int, checkpoints,
              models: str, max_steps: int, seed: int = 0, planners=TEAM_PLANNERS) -> dict[str, Path]:
    """Teams of ``arms`` (10, 12, 16): ``per_cell`` test tasks per (arm count, bucket) in
    ``data_dir/teams`` (BiRRT on the first ``birrt_per_cell`` of them, in ``data_dir/teams-birrt``),
    each planner a benchmark run of its own in ``out/<planner>``; ``{planner: results file}``."""
    from dgmap.experiments import benchmark

    tasks = benchmark.make_task_set(Path(data_dir) / "teams", arms, per_cell, seed)
    birrt = benchmark.make_task_set(Path(data_dir) / "teams-birrt", arms, birrt_per_cell, seed)
    return {p: benchmark.run_benchmark(birrt if p == "birrt-centralized" else tasks, p, Path(out) / p,
                                       workers, checkpoints=checkpoints, profile=models,
                                       world={"max_steps": max_steps})
            for p in planners}


def team_rows(results: dict[str, list[dict]], arms) -> list[dict]:
    """Per planner and arm count (:func:`ablations.summarise`'s rows, with ``planner`` and
    ``rate``): successes with the Wilson 95% interval, the median over episodes of their median
    seconds per call; DG-MAP's tasks paired with each other planner's where both ran (only
    DG-MAP / only the other)."""
    rows = []
    ref = {r["task_id"]: r for r in results.get("dgmap", [])}
    for row in ablations.summarise(results, arms):
        name, n = row["setting"], row["arms"]
        row |= {"planner": name, "rate": row["success"] / row["episodes"] if row["episodes"] else float("nan")}
        if name != "dgmap" and ref:
            d = discordant(ref, {r["task_id"]: r for r in results[name] if r["arms"] == n})
            row |= {"only_dgmap": d["only_ref"], "only_this": d["only_this"],
                    "dgmap_on_these": d["ref_on_these"]}
        rows.append(row)
    return rows


def team_table(rows: list[dict]) -> str:
    arms = list(dict.fromkeys(r["arms"] for r in rows))
    lines = ["| planner | " + " | ".join(f"{n} arms" for n in arms) + " |",
             "|---|" + "---|" * len(arms)]
    for name in dict.fromkeys(r["planner"] for r in rows):
        cells = []
        for n in arms:
            r = next(r for r in rows if r["planner"] == name and r["arms"] == n)
            cell = f"{r['success']}/{r['episodes']} [{r['wilson'][0]:.2f}, {r['wilson'][1]:.2f}]"
            if "dgmap_on_these" in r and r["episodes"]:
                cell += f" (DG-MAP {r['dgmap_on_these']} on these)"
            cells.append(cell)
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


CROWDED_ROWS: tuple[tuple[str, str, dict], ...] = (
    ("DG-MAP", "dgmap", {}),
    ("DG-MAP with the pair escape", "dgmap", {"pair_escape": 2}),
    ("no search", "no-search", {}),
    ("centralized BiRRT", "birrt-centralized", {}),
    ("centralized BiRRT, 10x iterations", "birrt-centralized", {"max_iters": 15000}),
    ("Baseline-ED (DAgger)", "baseline-ed", {}),
    ("Baseline-LD (DAgger)", "baseline-ld", {}),
)
"""The crowded table's rows: (label, planner, options). BiRRT's default is 1500 iterations
(:class:`dgmap.experiments.baselines.CentralizedBiRRT`); its second row has ten times that. The
pair escape (:attr:`dgmap.planner.PlannerConfig.pair_escape`, off by default) from a standoff's
second call in a row."""
CROWDED_FAILURES = ("collision", "step limit", "budget", "no path", "error")


def crowded_failure(r: dict) -> str | None:
    """How an episode of the crowded table failed (None: it did not): a collision, the step
    limit, the search's node budget per episode, BiRRT giving up within its iterations, or
    another error (a start in collision included)."""
    if r["success"]:
        return None
    if r.get("collision"):
        return "collision"
    if r.get("plan_budget_spent"):
        return "budget"
    if r.get("error"):
        return "no path" if "found no path" in r["error"] else "error"
    return "step limit"


def run_crowded(data_dir, out, arms, per_arms: int, workers: int, checkpoints, models: str,
                max_steps: int, seed: int = 0, rows=CROWDED_ROWS, dgmap_options=None,
                node_budget: int | None = None) -> tuple[Path, dict[str, Path]]:
    """The crowded bucket (difficulty in (0.5, 1], Ha et al.'s plain walk, for evaluation only):
    ``per_arms`` test tasks per arm count of ``arms`` into ``data_dir/tasks/crowded``, every row
    of ``rows`` a benchmark run of its own in ``out/<label>``. DG-MAP's rows take
    ``dgmap_options`` and the per-episode ``node_budget`` (BiRRT's budget is its iterations, the
    policies' the step limit). Returns (the task folder, ``{label: results file}``)."""
    from dgmap.experiments import benchmark

    folder = benchmark.make_task_set(Path(data_dir) / "tasks" / "crowded", arms, per_arms, seed,
                                     buckets=("crowded",))
    runs = {}
    for label, planner, options in rows:
        searched = planner.startswith("dgmap")
        runs[label] = benchmark.run_benchmark(
            folder, planner, Path(out) / slug(label), workers,
            checkpoints=checkpoints, profile=models,
            options={**(dict(dgmap_options or {}) if searched else {}), **options},
            world={"max_steps": max_steps}, node_budget=node_budget if searched else None)
    return folder, runs


def crowded_rows(results: dict[str, list[dict]], arms, reference: str = "DG-MAP") -> list[dict]:
    """Per row and arm count: successes of all tasks and of the tasks some row solved (a task
    no row solves, BiRRT at 10x included, is possibly unsolvable and counted apart), the failure
    kinds (:data:`CROWDED_FAILURES`), and against ``reference`` the tasks only one of the two
    solved with the exact test on them."""
    results = {label: counted(recs)[0] for label, recs in results.items()}
    solved_by_some = {r["task_id"] for recs in results.values() for r in recs if r["success"]}
    ref = {r["task_id"]: r for r in results.get(reference, [])}
    out = []
    for label, records in results.items():
        for n in arms:
            recs = {r["task_id"]: r for r in records if r["arms"] == n}
            solvable = [t for t in recs if t in solved_by_some]
            ok = sum(bool(r["success"]) for r in recs.values())
            kinds = [crowded_failure(r) for r in recs.values()]
            lo, hi = wilson(ok, len(solvable))
            row = {"row": label, "arms": n, "episodes": len(recs), "success": ok,
                   "solvable": len(solvable), "unsolved_by_all": len(recs) - len(solvable),
                   "rate_solvable": ok / len(solvable) if solvable else float("nan"),
                   "wilson_solvable": [round(lo, 3), round(hi, 3)],
                   "failures": {k: kinds.count(k) for k in CROWDED_FAILURES}}
            if label != reference and ref:
                d = discordant({t: r for t, r in ref.items() if r["arms"] == n}, recs)
                row |= {"only_ref": d["only_ref"], "only_this": d["only_this"],
                        "p": exact_paired(d["only_ref"], d["only_this"])}
            out.append(row)
    return out


def crowded_table(rows: list[dict], reference: str = "DG-MAP") -> str:
    """The crowded table in markdown: per row and arm count, solved of the tasks some row
    solved, with the Wilson interval; then the failure kinds and the pairing with the reference."""
    arms = list(dict.fromkeys(r["arms"] for r in rows))
    first = next(r for r in rows)
    lines = ["| row | " + " | ".join(f"{n} arms" for n in arms) + " |", "|---|" + "---|" * len(arms)]
    by = {(r["row"], r["arms"]): r for r in rows}
    labels = list(dict.fromkeys(r["row"] for r in rows))
    for label in labels:
        cells = []
        for n in arms:
            r = by[label, n]
            cells.append(f"{r['success']}/{r['solvable']} [{r['wilson_solvable'][0]:.2f}, "
                         f"{r['wilson_solvable'][1]:.2f}]")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines.append("| possibly unsolvable (no row solves them) | "
                 + " | ".join(str(by[first["row"], n]["unsolved_by_all"]) for n in arms) + " |")
    lines += ["", "Failures (" + " / ".join(CROWDED_FAILURES) + ") and, against " + reference
              + ", the tasks only " + reference + " / only this row solved (exact p):", "",
              "| row | " + " | ".join(f"{n} arms" for n in arms) + " |", "|---|" + "---|" * len(arms)]
    for label in labels:
        cells = []
        for n in arms:
            r = by[label, n]
            cell = " / ".join(str(r["failures"][k]) for k in CROWDED_FAILURES)
            if "only_ref" in r:
                cell += f"; {r['only_ref']} / {r['only_this']} (p {r['p']:.2g})"
            cells.append(cell)
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def latency_plot(records: list[dict], title: str = "DG-MAP"):
    """Median seconds per replanning call against the arm count, one point per episode and the
    median per arm count; the figure."""
    import matplotlib.pyplot as plt

    by = {}
    for r in records:
        if r.get("plan_seconds_median") is not None:
            by.setdefault(r["arms"], []).append(r["plan_seconds_median"])
    arms = sorted(by)
    fig, ax = plt.subplots(figsize=(7, 4))
    for n in arms:
        ax.scatter([n] * len(by[n]), by[n], s=8, alpha=0.3, color="tab:blue")
    ax.plot(arms, [np.median(by[n]) for n in arms], "o-", color="tab:red", label="median over episodes")
    ax.set_xlabel("arms")
    ax.set_ylabel("median seconds per replanning call")
    ax.set_xticks(arms)
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    return fig
