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
# # 03 · The planner, step by step
#
# One 4-arm hard task, one replanning call taken apart (paper, section 3.3, Algorithms 1-3):
#
# 1. the closed loop (plan, execute t* steps, observe, repeat), recorded for Rerun;
# 2. every arm's B candidate segments from the single-arm model (one batched call) plus a hold plan;
#    and the root node (each arm's cheapest sample that hits neither itself nor the floor) with
#    its first conflict, found over all arm pairs by the compiled capsule checker;
# 3. one Repair by hand: the dual-arm model, conditioned on the pair's observation;
# 4. the search of that call: nodes expanded, the tree's size, t*.

# %% tags=["parameters"]
profile = "smoke"          # smoke (minutes) | cpu (about an hour on 2 cores) | paper (Ray, GPU)
data_dir = "data/smoke"    # task files go to data_dir/tasks
out_dir = "runs/smoke/03_planner_walkthrough"
checkpoints_dir = ""       # empty: the shipped checkpoints/ folder (make reproduce: checkpoints/)
checkpoints_profile = "cpu"  # which models: <model>_<checkpoints_profile>.* (02 writes <profile>)
seed = 0
samples = 10               # B
denoise_steps = 10         # DDIM steps
task_index = 8             # which 4-arm hard test task (index in the seed's sequence)

# %%
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import rerun as rr

from dgmap.experiments import benchmark, profiles
from dgmap.viz import plots, recording
from dgmap.planner import search
from dgmap.world import tasks
from dgmap.world.env import World
from dgmap.planner import run_episode

out = Path(out_dir)
out.mkdir(parents=True, exist_ok=True)
ckpt = Path(checkpoints_dir) if checkpoints_dir else profiles.shipped_checkpoints()
planner = benchmark.make_planner("dgmap", ckpt, checkpoints_profile,
                                 {"samples": samples, "denoise_steps": denoise_steps})
print(planner.config)

# %% [markdown]
# ## 1. An episode, recorded for Rerun, and its first conflict
#
# Most replanning calls need no search at all: each arm's best sample is already clear of the
# others. The default task (the 9th 4-arm hard test task) has calls that conflict. We run the
# whole closed loop first, logging every call to Rerun (candidate EE paths, the chosen plan in
# the arm's colour, the root's first conflict as red markers) and the executed motion, and keep
# the first call whose root node collides for the sections below. Open the recording with
# `rerun walkthrough.rrd`.

# %%
task = list(tasks.generate_tasks(4, "hard", task_index + 1, seed=seed, split="test"))[-1]
spotted = {}

def on_call(world, planner, record):
    recording.log_planning_call(rec, world, planner.last, world.steps)
    hit = planner.last.root_hit
    if not spotted and hit is not None and hit.kind == "arm":
        spotted.update(last=planner.last, history=world.recent_states(), step=world.steps)

rec = rr.RecordingStream("dgmap-walkthrough")
rrd = out / "walkthrough.rrd"
rec.save(rrd)
try:
    episode = run_episode(planner, task, on_call=on_call)
    recording.log_episode(rec, task, episode.trajectory)
finally:
    rec.disconnect()
print(f"{task.id}: success {episode.success}, collision {episode.collision}, {episode.steps} steps, "
      f"{len(episode.calls)} calls -> {rrd}")
print(f"{'step':>5} {'s':>6} {'free':>5} {'t*':>3} {'expanded':>8} {'repairs':>7}")
for c in episode.calls:
    print(f"{c.step:>5} {c.seconds:>6.2f} {str(c.collision_free):>5} {c.safe_steps:>3} "
          f"{c.expanded:>8} {c.repairs:>7}")
if not spotted:
    raise SystemExit(f"no replanning call of {task.id} had a conflict: try another task_index")
last = spotted["last"]
print("first conflict at step", spotted["step"], ":", last.root_hit)
fig, ax = plt.subplots(figsize=(6, 6))
plots.plot_candidates(task, last, ax)
fig.savefig(out / "candidates.png", dpi=110)
plt.show()

# %% [markdown]
# ## 2. Candidates and the root node
#
# Per arm: B samples and the hold plan (last index). The unary cost is the appendix's: the first
# action's size plus the position and orientation residuals at the END of the segment (forward
# kinematics); the collision penalty of 10 comes on top for a colliding joint plan.

# %%
cands = last.candidates
for i in range(cands.n_arms):
    solo = [cands.checker.solo(i, b) is not None for b in range(len(cands.unary[i]))]
    print(f"arm {i}: {len(cands.unary[i])} plans, unary cost {np.round(cands.unary[i], 2)}, "
          f"self/floor hits {sum(solo)}, root picks {last.root[i]}, search chose {last.result.plan[i]}")
print("root cost", round(cands.cost(last.root, last.root_hit), 3), "first conflict", last.root_hit)

# %% [markdown]
# ## 3. One Repair by hand
#
# The ego arm of the conflict asks the dual-arm model for B new segments, conditioned on the pair's
# observation (the other arm seen from the ego's base, then the ego, two frames). We count how many
# of them clear the other arm's root plan, against the single-arm samples.

# %%
hit = last.root_hit
with World(task) as world:
    world.set_history(spotted["history"])
    fresh = search.Candidates(world.q, world.base_poses, world.targets, cands.horizon,
                              world.config.max_joint_step)
    for i in range(cands.n_arms):
        fresh.add(i, cands.actions[i][:samples + 1])
    other_plan = last.root[hit.j]
    pair_obs = world.observe_pair(hit.i, hit.j, planner.dual.config.layout)
    new = planner.sample(planner.dual, np.repeat(pair_obs[None], samples, axis=0))
    idx = fresh.add(hit.i, new)
single_clear = np.mean([fresh.checker.pair(hit.i, b, hit.j, other_plan) == -1 for b in range(samples)])
repair_clear = np.mean([fresh.checker.pair(hit.i, b, hit.j, other_plan) == -1 for b in idx])
print(f"arm {hit.i} vs arm {hit.j}'s plan: single-arm samples clear {single_clear:.0%}, "
      f"dual-arm repairs clear {repair_clear:.0%}")

# %% [markdown]
# ## 4. The search of that call

# %%
s = last.result.stats
print(f"reason {last.result.reason}; collision-free {last.result.collision_free}; "
      f"t* = {s['t_star']} (execute {last.result.safe_steps} steps)")
print(f"nodes expanded {s['expanded']}, tree size (pushed) {s['pushed'] + 1}, repairs {s['repairs']}, "
      f"pair checks {s['checks']}, cache hits {s['cache_hits']}, {s['seconds'] * 1e3:.1f} ms")
