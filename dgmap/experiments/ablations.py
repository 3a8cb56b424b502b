"""The ablations (notebook 05): DG-MAP with one setting changed at a time, on hard tasks.

Each setting runs as a benchmark of its own in ``out/setting<k>`` (``k``: its place in
:data:`SETTINGS`, so a folder keeps its meaning whichever settings a profile runs, and a rerun
resumes). Its rows, one per (setting, arm count), are what ``ablations.json`` holds and
``tables.ablation_table`` renders.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dgmap.errors import DgmapError
from dgmap.experiments import benchmark
from dgmap.experiments.stats import wilson


@dataclass(frozen=True)
class Setting:
    """One ablation: a planner with its options and the world it runs in."""

    planner: str
    options: dict = field(default_factory=dict)
    """PlannerConfig / SearchConfig fields changed from the default."""
    world: dict = field(default_factory=dict)
    """WorldConfig fields changed from the benchmark's world."""


DEFAULT = "default (B=5, one-step student)"
"""The kit's default planner's row: every other row changes one thing from it."""
_D = {"proposals": "diffusion"}
"""The rows of the diffusion model's own sampling (B, DDIM steps, DDPM) sample the single-arm
diffusion model itself, not its one-step student."""

SETTINGS = {
    DEFAULT: Setting("dgmap"),
    "B=10": Setting("dgmap", {"samples": 10}),
    "B=20": Setting("dgmap", {"samples": 20}),
    "DDIM-10": Setting("dgmap", {**_D, "denoise_steps": 10}),
    "DDIM-20": Setting("dgmap", {**_D, "denoise_steps": 20}),
    "DDPM-100": Setting("dgmap", {**_D, "sampler": "ddpm", "denoise_steps": 100}),
    "Rebranch only": Setting("dgmap-rebranch"),
    "Repair only": Setting("dgmap-repair"),
    "position control": Setting("dgmap", world={"dynamics": "position_control"}),
    "B=10, DDIM-10 (the default before)": Setting("dgmap", {**_D, "samples": 10, "denoise_steps": 10}),
    "hold plans off": Setting("dgmap", {"hold_plan": False}),
    "deadlock breaker off": Setting("dgmap", {"deadlock_breaker": False}),
    "t* as Algorithm 1": Setting("dgmap", {"execute": "t_star"}),
    "DDIM-5": Setting("dgmap", {**_D, "denoise_steps": 5}),
    "the paper as written": Setting("dgmap", {**_D, "hold_plan": False, "deadlock_breaker": False,
                                              "escape": False, "samples": 10, "sampler": "ddpm",
                                              "denoise_steps": 100, "execute": "t_star"}),
    # New settings go last: a setting's run folder is named by its index here.
    "solo escape off": Setting("dgmap", {"escape": False}),
    # notebook 09's controls (dgmap.experiments.beyond)
    "Repair with the single-arm model": Setting("dgmap", {"repair_model": "single"}),
    "no search": Setting("no-search"),
    "centralized BiRRT": Setting("birrt-centralized"),
    # the student's control: its teacher, the single-arm diffusion model at DDIM-4 (the default
    # before the student)
    "DDIM-4, no student": Setting("dgmap", {**_D}),
}


def check(names) -> list[str]:
    """``names`` as a list, or a DgmapError naming those that are not settings."""
    unknown = [n for n in names if n not in SETTINGS]
    if unknown:
        raise DgmapError(f"unknown ablation settings {unknown}: expected some of {list(SETTINGS)}")
    return list(names)


def run(task_dir: str | Path, out: str | Path, names, workers: int, checkpoints: str | Path,
        models: str, max_steps: int, task_dirs: dict[str, str | Path] | None = None,
        extra_options: dict | None = None, plan_budget: float | None = None,
        node_budget: int | None = None) -> dict[str, Path]:
    """Run the settings ``names`` on every task in ``task_dir`` (or, for a setting named in
    ``task_dirs``, in its own folder: the profile's costly settings run on the first few tasks);
    ``{name: results file}``. ``extra_options``: planner settings added to every DG-MAP setting
    (a setting's own options win); ``node_budget``: search nodes per episode, ``plan_budget``:
    seconds of planning per episode (:func:`dgmap.planner.run_episode`), for every setting."""
    out = Path(out)
    task_dirs = task_dirs or {}
    results = {}
    for name in check(names):
        s = SETTINGS[name]
        options = ({**(extra_options or {}), **s.options} if s.planner.startswith("dgmap")
                   else s.options)
        results[name] = benchmark.run_benchmark(
            task_dirs.get(name, task_dir), s.planner, out / f"setting{list(SETTINGS).index(name)}", workers,
            checkpoints=checkpoints, profile=models, options=options,
            world={"max_steps": max_steps, **s.world}, plan_budget=plan_budget,
            node_budget=node_budget)
    return results


def summarise(results: dict[str, list[dict]], arms) -> list[dict]:
    """One row per (setting, arm count) from each setting's episode records: successes of
    episodes with the Wilson 95% interval, the median over episodes of their median seconds per
    replanning call, and the median steps of the successful ones (None where there are none).
    Episodes whose start is in contact on the real meshes are left out (``meshes_starts``)."""
    from dgmap.experiments.benchmark import counted

    rows = []
    for name, records in results.items():
        for n in arms:
            sub, apart = counted([r for r in records if r["arms"] == n])
            ok = sum(bool(r["success"]) for r in sub)
            lo, hi = wilson(ok, len(sub))
            per_call = [r["plan_seconds_median"] for r in sub if r["plan_seconds_median"] is not None]
            steps = [r["steps"] for r in sub if r["success"]]
            rows.append({"setting": name, "arms": n, "success": ok, "episodes": len(sub),
                         "wilson": [round(lo, 3), round(hi, 3)],
                         "median_s_per_call": float(np.median(per_call)) if per_call else None,
                         "median_steps": float(np.median(steps)) if steps else None,
                         "meshes_starts": apart})
    return rows


def plot(rows: list[dict]):
    """Success and median seconds per call, a bar per setting and arm count; returns the figure."""
    import matplotlib.pyplot as plt

    names = list(dict.fromkeys(r["setting"] for r in rows))
    arms = list(dict.fromkeys(r["arms"] for r in rows))
    width = 0.7 / len(arms)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    for k, n in enumerate(arms):
        sub = [next(r for r in rows if r["setting"] == s and r["arms"] == n) for s in names]
        x = np.arange(len(names)) + width * k
        axes[0].bar(x, [r["success"] / max(r["episodes"], 1) for r in sub], width, label=f"{n} arms")
        axes[1].bar(x, [r["median_s_per_call"] or 0 for r in sub], width, label=f"{n} arms")
    for ax, label in zip(axes, ("success", "median seconds per replanning call")):
        ax.set_xticks(np.arange(len(names)) + width * (len(arms) - 1) / 2, names, rotation=40, ha="right")
        ax.set_ylabel(label)
        ax.legend()
    fig.tight_layout()
    return fig
