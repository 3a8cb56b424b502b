# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.8
#   kernelspec:
#     display_name: dgmap (.venv)
#     language: python
#     name: dgmap
# ---

# %% [markdown]
# # 05 · Ablations
#
# On hard tasks at the profile's arm counts (cpu: 20 hard tasks each at 6 and 8 arms), one
# setting changed at a time from the default DG-MAP (B = 10, DDIM-10, Rebranch and Repair,
# kinematic world):
#
# * B, the candidates per arm and per Repair: 5, 10, 20;
# * the sampler: DDIM with 5, 10 or 20 steps, DDPM with 100;
# * the search: Rebranch only, Repair only;
# * the dynamics: position control (12 PyBullet sub-steps per action, collisions checked at each).

# %% tags=["parameters"]
profile = "smoke"          # smoke (minutes) | cpu (about an hour on 2 cores) | paper (Ray, GPU)
data_dir = "data/smoke"    # task files go to data_dir/tasks
out_dir = "runs/smoke/05_ablations"
checkpoints_dir = ""       # empty: the shipped checkpoints/ folder (make reproduce: checkpoints/)
checkpoints_profile = "cpu"  # which models: <model>_<checkpoints_profile>.* (02 writes <profile>)
seed = 0
workers = None
settings = None            # None: the profile's (cpu: all); or a list of names from the table below

# %%
import json
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from dgmap.experiments import benchmark, profiles, tables
from dgmap.experiments.stats import wilson

out = Path(out_dir)
out.mkdir(parents=True, exist_ok=True)
ckpt = Path(checkpoints_dir) if checkpoints_dir else profiles.shipped_checkpoints()
bp = profiles.benchmark(profile)
workers = workers or bp.workers
task_dir = benchmark.make_task_set(Path(data_dir) / "tasks" / "ablation", bp.ablation_arms,
                                   bp.ablation_tasks, seed, buckets=("hard",))
ABLATIONS = {  # name: (planner, planner options, world settings)
    "default (B=10, DDIM-10)": ("dgmap", {}, {}),
    "B=5": ("dgmap", {"samples": 5}, {}),
    "B=20": ("dgmap", {"samples": 20}, {}),
    "DDIM-5": ("dgmap", {"denoise_steps": 5}, {}),
    "DDIM-20": ("dgmap", {"denoise_steps": 20}, {}),
    "DDPM-100": ("dgmap", {"sampler": "ddpm", "denoise_steps": 100}, {}),
    "Rebranch only": ("dgmap-rebranch", {}, {}),
    "Repair only": ("dgmap-repair", {}, {}),
    "position control": ("dgmap", {}, {"dynamics": "position_control"}),
}
chosen = list(settings or bp.ablations or ABLATIONS)
print(len(list(task_dir.glob("*.json"))), "hard tasks;", chosen)

# %%
rows = []
for k, name in enumerate(chosen):
    planner, options, world = ABLATIONS[name]
    path = benchmark.run_benchmark(task_dir, planner, out / f"setting{list(ABLATIONS).index(name)}",
                                   workers, checkpoints=ckpt, profile=checkpoints_profile,
                                   options=options, world={"max_steps": bp.max_steps, **world})
    rs = benchmark.read_results(path)
    for n in bp.ablation_arms:
        sub = [r for r in rs if r["arms"] == n]
        ok = sum(r["success"] for r in sub)
        lo, hi = wilson(ok, len(sub))
        per_call = [r["plan_seconds_median"] for r in sub if r["plan_seconds_median"] is not None]
        rows.append({"setting": name, "arms": n, "success": ok, "episodes": len(sub),
                     "wilson": [round(lo, 3), round(hi, 3)],
                     "median_s_per_call": float(np.median(per_call)) if per_call else None,
                     "median_steps": float(np.median([r["steps"] for r in sub if r["success"]]))
                     if ok else None})
(out / "ablations.json").write_text(json.dumps(rows, indent=1))
print(f"{'setting':<26} {'arms':>4} {'success':>9} {'Wilson 95%':>12} {'s/call':>7} {'steps':>6}")
for r in rows:
    print(f"{r['setting']:<26} {r['arms']:>4} {r['success']:>4}/{r['episodes']:<4} "
          f"{r['wilson'][0]:.2f}-{r['wilson'][1]:.2f} {r['median_s_per_call'] or float('nan'):>7.3f} "
          f"{r['median_steps'] or float('nan'):>6.0f}")

# %%
fig, axes = plt.subplots(1, 2, figsize=(12, 4))
names = list(dict.fromkeys(r["setting"] for r in rows))
for k, n in enumerate(bp.ablation_arms):
    sub = [next(r for r in rows if r["setting"] == s and r["arms"] == n) for s in names]
    x = np.arange(len(names)) + 0.35 * k
    axes[0].bar(x, [r["success"] / max(r["episodes"], 1) for r in sub], 0.35, label=f"{n} arms")
    axes[1].bar(x, [r["median_s_per_call"] or 0 for r in sub], 0.35, label=f"{n} arms")
for ax, label in zip(axes, ("success", "median seconds per replanning call")):
    ax.set_xticks(np.arange(len(names)) + 0.17, names, rotation=40, ha="right")
    ax.set_ylabel(label)
    ax.legend()
fig.tight_layout()
fig.savefig(out / "ablations.png", dpi=110)
plt.show()
