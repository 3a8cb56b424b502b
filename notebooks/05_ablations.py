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
# On hard tasks at the profile's arm counts (cpu: 10 hard tasks each at 6 and 8 arms), one
# setting changed at a time from the default DG-MAP (B = 5 candidates per arm from the single-arm
# model's one-step student, the dual-arm model at DDIM-4 in Repair, Rebranch and Repair,
# kinematic world):
#
# * B, the candidates per arm and per Repair: 5, 10, 20; and B = 10 with DDIM-10 together (the
#   kit's default before the speed work);
# * the student: the single-arm diffusion model itself at DDIM-4 ("DDIM-4, no student", the
#   default before the student); the sampler rows are the diffusion model's too: DDIM with 5, 10
#   or 20 steps, DDPM with 100;
# * what the kit adds to the paper's loop: hold plans off, the deadlock breaker off, the solo
#   escape off, t* as Algorithm 1 returns it, and all of the paper as written (no hold, no
#   breaker, no escape, B = 10, DDPM-100, that t*);
# * the search: Rebranch only, Repair only;
# * the dynamics: position control (12 PyBullet sub-steps per action, collisions checked at each).

# %% tags=["parameters"]
profile = "smoke"          # smoke (minutes) | cpu (about 16 min on 2 cores) | paper (Ray, GPU)
data_dir = "data/smoke"    # task files go to data_dir/tasks
out_dir = "runs/smoke/05_ablations"
checkpoints_dir = ""       # empty: the shipped checkpoints/ folder
checkpoints_profile = None  # which models: <model>_<checkpoints_profile>.* (None: the profile's)
seed = 0
workers = None
settings = None            # None: the profile's (cpu: 12 of them); or a list of names from the table below
manifest = None            # None: the profile's (cpu, paper: the kit's data_manifest.json); "": none

# %%
import json
from pathlib import Path

import matplotlib.pyplot as plt
from IPython.display import Markdown, display

from dgmap import manifest as mf
from dgmap.experiments import ablations, benchmark, profiles, tables

out = Path(out_dir)
out.mkdir(parents=True, exist_ok=True)
ckpt = Path(checkpoints_dir) if checkpoints_dir else profiles.shipped_checkpoints()
prof = profiles.get(profile)
ap = prof.ablations
workers = workers or prof.benchmark.workers
task_dir = benchmark.make_task_set(Path(data_dir) / "tasks" / "ablation", ap.arms, ap.tasks, seed,
                                   buckets=("hard",))
chosen = ablations.check(settings or ap.settings or ablations.SETTINGS)
# The costly settings (cpu: the DDPM-100 ones) run on the first tasks of the same set.
costly = {}
if ap.costly_tasks:
    first = benchmark.make_task_set(Path(data_dir) / "tasks" / f"ablation-first{ap.costly_tasks}",
                                    ap.arms, ap.costly_tasks, seed, buckets=("hard",))
    costly = {name: first for name in chosen if name in ap.costly}
print(len(list(task_dir.glob("*.json"))), "hard tasks;", chosen)
if costly:
    print(f"on the first {ap.costly_tasks} per arm count only:", list(costly))
for name, s in ablations.SETTINGS.items():
    print(f"{name:<26} {s.planner:<15} options {s.options} world {s.world}")

# %%
# Every setting's budget is in search nodes (per call and per episode), not seconds: a row's
# result is the same on a busy machine as on an idle one.
runs = ablations.run(task_dir, out, chosen, workers, ckpt, checkpoints_profile or prof.models,
                     prof.benchmark.max_steps, task_dirs=costly, extra_options=dict(ap.options),
                     node_budget=ap.episode_nodes)
rows = ablations.summarise({name: benchmark.read_results(path) for name, path in runs.items()},
                           ap.arms)
(out / "ablations.json").write_text(json.dumps(rows, indent=1))
record_in = prof.manifest(manifest)
if record_in:
    mf.record(record_in, f"run-ablations-{profile}", "run", out / "ablations.json")
    mf.record(record_in, f"tasks-ablation-{profile}", "tasks", task_dir)
benchmark.record_runs(record_in, "ablation", runs, profile)
display(Markdown(tables.ablation_table(rows)))

# %%
fig = ablations.plot(rows)
fig.savefig(out / "ablations.png", dpi=110)
plt.show()
