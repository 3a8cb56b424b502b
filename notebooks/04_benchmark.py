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
# # 04 · The benchmark: 3-8 arms x easy / medium / hard, every method
#
# Tasks from the test seed namespace (never seen in training), as many per (arm count,
# difficulty) as the profile says (cpu: 34, so 102 per arm count). Methods:
#
# * `dgmap`: the method; `no-search`: every arm runs its first single-model sample (the
#   decentralised diffusion policy);
# * `baseline-ld` / `baseline-ed`: Ha et al.'s LSTM policy trained on our expert (1-2 arms /
#   1-4 arms) by **DAgger** (notebook 04_baselines), stand-ins for the paper's SAC-trained
#   baselines, not reproductions; `baseline-ld-bc` / `baseline-ed-bc`: the behaviour clones
#   DAgger starts from;
# * `birrt-centralized`: BiRRT in the joint space of all arms, open-loop, on a subset.
#
# Every run folder holds `results.jsonl` (one record per episode) and `trajectories/`; a rerun
# resumes. Every executed trajectory is re-checked by PyBullet.

# %% tags=["parameters"]
profile = "smoke"          # smoke (minutes) | cpu (about an hour on 2 cores) | paper (Ray, GPU)
data_dir = "data/smoke"    # task files go to data_dir/tasks
out_dir = "runs/smoke/04_benchmark"
checkpoints_dir = ""       # empty: the shipped checkpoints/ folder
checkpoints_profile = None  # which models: <model>_<checkpoints_profile>.* (None: the profile's)
seed = 0
planners = None            # None: the profile's (dgmap, no-search, the baselines and their clones)
workers = None             # None: the profile's
backend = None             # process | ray (None: the profile's)
manifest = None            # None: the profile's (cpu, paper: the kit's data_manifest.json); "": none

# %%
from pathlib import Path

import matplotlib.pyplot as plt
from IPython.display import Markdown, display

from dgmap import manifest as mf
from dgmap.experiments import benchmark, profiles, tables
from dgmap.viz import recording, render

out = Path(out_dir)
out.mkdir(parents=True, exist_ok=True)
ckpt = Path(checkpoints_dir) if checkpoints_dir else profiles.shipped_checkpoints()
prof = profiles.get(profile)
record_in = prof.manifest(manifest)
bp = prof.benchmark
checkpoints_profile = checkpoints_profile or prof.models
planners = list(planners or bp.planners)
workers = workers or bp.workers
backend = backend or bp.backend
task_dir = benchmark.make_task_set(Path(data_dir) / "tasks" / "test", bp.arms, bp.tasks_per_cell, seed)
print(bp)
print(len(list(task_dir.glob("*.json"))), "tasks in", task_dir)

# %% [markdown]
# ## 1. Run every method

# %%
runs = {}
world = {"max_steps": bp.max_steps}
for name in planners:
    runs[name] = benchmark.run_benchmark(task_dir, name, out / name, workers, backend, ckpt,
                                         checkpoints_profile, world=world)
rrt_tasks = benchmark.make_task_set(Path(data_dir) / "tasks" / "birrt", bp.birrt_arms,
                                    bp.birrt_tasks_per_cell, seed)
runs["birrt-centralized"] = benchmark.run_benchmark(rrt_tasks, "birrt-centralized",
                                                    out / "birrt-centralized", workers, backend,
                                                    ckpt, checkpoints_profile, world=world)
records = tables.load(list(runs.values()))
bad = [r for r in records if r["collision"] is None and r["recheck_first_collision"] is not None]
print(len(records), "episodes;", len(bad), "whose PyBullet re-check disagrees with the record")
if record_in:
    mf.record(record_in, f"tasks-test-{profile}", "tasks", task_dir)
    for name, path in runs.items():
        mf.record(record_in, f"run-benchmark-{name}-{profile}", "run", path)

# %% [markdown]
# ## 2. Results

# %%
written = tables.render(list(runs.values()), out / "tables")
display(Markdown(tables.markdown_tables(records)))
fig, axes = plt.subplots(1, 2, figsize=(12, 4))
tables.plot_success(tables.summarise(records), axes[0])
tables.plot_latency(records, "dgmap", axes[1])
plt.show()

# %% [markdown]
# One of DG-MAP's episodes in the mesh world, the largest team of the run: its start and its
# last state (every arm at its target sphere when the episode succeeded).

# %%
shown_run = runs["dgmap"] if "dgmap" in runs else next(iter(runs.values()))
shown = max(tables.load([shown_run]), key=lambda r: (r["arms"], r["success"], r["task_id"]))
frames, at = render.trajectory_frames(Path(shown_run).parent / "trajectories" / f"{shown['task_id']}.npz", 2)
fig = render.show_frames(frames, [f"{shown['planner']}, {shown['task_id']}: start",
                                  f"step {at[-1]}: {'success' if shown['success'] else 'failed'}"])
fig.savefig(out / "episode_frames.png", dpi=110, bbox_inches="tight")
plt.show()

# %% [markdown]
# ## 3. Episodes in Rerun
#
# A few episodes per method (failures first) in one recording: `rerun episodes.rrd`.

# %%
picked = tables.failures_first(runs, [task_dir, rrt_tasks], per_run=2)
for name, r, _, _ in picked:
    print(name, r["task_id"], "success" if r["success"] else f"failed: {r['collision'] or r['error']}")
recording.save_episodes(out / "episodes.rrd", [(task, trajectory) for _, _, task, trajectory in picked])
