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
# # 01 · Expert demonstrations
#
# DG-MAP's two diffusion models learn by imitation: the single-arm model from single-arm BiRRT
# plans, the dual-arm model from dual-arm BiRRT plans in shared workspaces (paper, section 3; the
# setup of Ha et al. 2020). This notebook walks through how one demonstration is made, then
# collects the datasets of the chosen profile and looks at them:
#
# 1. a task: bases, start, goal, difficulty;
# 2. the expert: BiRRT (RRT-Connect) in the joint space of all arms of the task;
# 3. from path to demonstration: actions at the world's step bound, replayed in the world;
# 4. collection: many demonstrations in parallel, deterministic and resumable;
# 5. what was collected: lengths, planning time, expert success, joint coverage;
# 6. a Rerun recording of a few demonstrations.

# %% tags=["parameters"]
profile = "smoke"          # smoke (seconds) | cpu (minutes on 2 cores) | paper (a Ray cluster)
data_dir = "data/smoke"    # the datasets go to data_dir/<kind> (data/ is not in git)
out_dir = "runs/smoke/01_collect_data"  # figures and recordings of this run
seed = 0
workers = None             # None: the profile's
manifest = None            # None: the profile's (cpu, paper: the kit's data_manifest.json); "": none

# %%
import time
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from dgmap.data import collect, dataset, expert
from dgmap.viz import plots, recording, render
from dgmap.experiments import profiles
from dgmap.world import tasks
from dgmap.world.env import World

prof = profiles.get(profile)
record_in = prof.manifest(manifest)
out = Path(out_dir)
out.mkdir(parents=True, exist_ok=True)
print(profile, prof.collect, "| manifest:", record_in)

# %% [markdown]
# ## 1. A task
#
# A dual-arm task drawn as the collector draws them: two bases whose workspaces overlap
# (difficulty at least 0.35, Ha et al.'s measure: the share of one arm's reachable grid that
# another arm reaches too), a collision-free start and goal per arm (position-only IK seeded at
# home), and each arm's target EE pose = FK of its goal.

# %%
task = tasks.generate_task(2, (0.35, 1.0), np.random.default_rng(seed), "walkthrough")
plots.plot_layout(task)
plt.show()
print("difficulty", round(task.difficulty, 3))
print("start (rad)", task.start_config.round(2))
print("goal  (rad)", task.goal_config.round(2))

# %% [markdown]
# The same task in the mesh world (PyBullet's TinyRenderer, headless): the real UR5s with Ha et
# al.'s end-effector box, at the start and at the goal, each target a sphere of its arm's colour.

# %%
with render.Renderer(task.base_poses, task.target_eff_poses) as view:
    shots = [view.frame(task.start_config), view.frame(task.goal_config)]
render.show_frames(shots, ["start", "goal (the target spheres sit inside the boxes)"])
plt.show()

# %% [markdown]
# ## 2. The expert: BiRRT in the joint space of both arms
#
# RRT-Connect over the 12 joints: a straight edge is tried first; otherwise two trees grow from
# start and goal, each extension checked at the world's action bound (0.02 rad on every joint)
# in one call of the compiled capsule checker, then random shortcuts smooth the path. The cap is
# an iteration count, so data never depends on how busy the machine is.

# %%
space = expert.JointSpace(task.base_poses)
plan = expert.birrt(task.start_config, task.goal_config, space, np.random.default_rng(seed))
print("found:", plan.ok, "| waypoints:", None if plan.path is None else plan.path.shape)
print(plan.stats)
# The expert gives up within its iteration cap on some tasks (the collector skips them): for
# the walkthrough, draw the next task until it plans one.
draws = 1
while not plan.ok and draws < 20:
    task = tasks.generate_task(2, (0.35, 1.0), np.random.default_rng([seed, draws]), "walkthrough")
    space = expert.JointSpace(task.base_poses)
    plan = expert.birrt(task.start_config, task.goal_config, space, np.random.default_rng(seed))
    draws += 1
if draws > 1:
    print(f"draw {draws} is the first the expert plans:", plan.path.shape, plan.stats)
    plots.plot_layout(task)
    plt.show()

# %% [markdown]
# ## 3. From path to demonstration
#
# The path becomes delta-joint actions that pass through exactly the states the planner checked.
# The world replays them; only a replay that ends at the targets with no collision is kept, and
# the label recorded is the delta the world actually executed.

# %%
actions = expert.path_to_actions(plan.path, space.config.resolution)
with World(task) as world:
    roll = world.rollout(actions)
print(f"{len(actions)} actions; success={roll.success}; collision={roll.collision}")
print("largest executed delta (rad):", float(np.abs(roll.executed).max()))
print("reward per arm, last step:", roll.reward[-1])

# %% [markdown]
# ## 4. Collecting the datasets
#
# `collect_all` runs the three kinds of the profile: `single` (with recovery episodes that start
# off the expert's path), `dual` (preferring tasks where the arms' own single-arm plans collide)
# and `multi` (3-4 arms, for the extended-data baseline). Work is cut into shards of slots; every
# slot draws from its own seed, so the data are the same for any worker count or backend; shards
# are written as they finish, and rerunning this cell resumes. The same from a shell:
# `dgmap collect --kind dual --episodes 3000 --workers 2 --out data/cpu/dual`.

# %%
result = collect.collect_all(prof.collect, data_dir, seed=seed, workers=workers, manifest=record_in,
                             name=profile)
for kind, r in result.items():
    print(f"{kind:6s} {r['episodes']:7d} demonstrations in {r['seconds']:7.1f} s -> {r['path']}")

# %% [markdown]
# ## 5. What was collected

# %%
folders = {kind: Path(data_dir) / kind for kind in collect.KINDS}
for kind, s in plots.collection_summary(folders).items():
    print(kind, s)
fig = plots.plot_collection(folders)
fig.savefig(out / "collection.png", dpi=110)
plt.show()

# %%
# One stream per arm: the layout every consumer reads (dgmap/dataset.py has the table).
dual = dataset.load_dataset(folders["dual"] / "dataset.zarr")
for key, value in dual.data.items():
    print(f"data/{key:18s} {value.shape} {value.dtype}")
print("streams:", dual.n_streams, "steps:", dual.n_steps)

# %% [markdown]
# ## 6. A Rerun recording
#
# A few dual-arm demonstrations, arms as the very capsules the checker tests, EE paths and
# targets on a `step` timeline. Open it with `rerun <file>` (the viewer comes with rerun-sdk:
# `.venv/bin/rerun runs/smoke/01_collect_data/demos.rrd`).

# %%
episodes = list(dual.demonstrations(limit=3))
rrd = recording.save_episodes(out / "demos.rrd", episodes)
print("recording:", rrd, f"({rrd.stat().st_size / 1e3:.0f} kB)")
