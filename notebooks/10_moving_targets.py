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
# # 10 · Moving targets in real time (Ha et al.'s dynamic benchmark)
#
# The paper motivates DG-MAP by Ha et al.'s requirements: scalable, adaptable, closed-loop. Their
# benchmark has a dynamic mode: every arm's target moves, over the episode's 10 s, linearly in
# joint space from its file's `start_goal_config` to its `goal_config` (the target pose is the
# forward kinematics of that), and an episode succeeds when every arm is at its current target
# at one moment, without a collision, within 10 s. The planner runs while the world runs: a
# slow call is time the targets move on without it.
#
# Here every call is charged on the episode clock: a **fixed** charge per call (the tables: the
# same for every planner, so they do not move with the machine), or its **measured** wall time
# (Ha et al.'s real-time way; a documented run, not a headline). A call plans from the state the
# arms will be in when it returns (the plan being executed runs on meanwhile), sees the targets
# of the moment it started, and is due after at most `replan_steps` steps of a plan, the same
# rule for every planner (`dgmap.planner.run_episode(..., dynamic=True)`).
#
# First the **ceiling**: the same tasks with the targets frozen where they start, within the
# same 200 steps. Then the table, the latency sweep, the measured rows and one episode to look at.

# %% tags=["parameters"]
profile = "smoke"          # smoke (2 tasks) | cpu (20 tasks at each of 2-10 arms) | paper
data_dir = "data/smoke"    # the moving-target task files go to data_dir/tasks/moving
out_dir = "runs/smoke/10_moving_targets"
checkpoints_dir = ""       # "": the shipped checkpoints/ folder
checkpoints_profile = None  # which models: <model>_<checkpoints_profile>.* (None: the profile's)
seed = 0
workers = None
manifest = None            # None: the profile's (cpu, paper: the kit's data_manifest.json); "": none

# %%
import json
from pathlib import Path

import numpy as np
from IPython.display import Markdown, display

from dgmap import manifest as mf
from dgmap.experiments import benchmark, moving, profiles
from dgmap.planner import run_episode
from dgmap.viz import recording, render
from dgmap.world import tasks
from dgmap.world.env import WorldConfig

out = Path(out_dir)
out.mkdir(parents=True, exist_ok=True)
ckpt = Path(checkpoints_dir) if checkpoints_dir else profiles.shipped_checkpoints()
prof = profiles.get(profile)
mp = prof.moving
models = checkpoints_profile or prof.models
workers = workers or mp.workers
record_in = prof.manifest(manifest)
print(f"{mp.per_arms} moving-target tasks at each of {mp.arms} arms; {mp.latency} s charged per call, "
      f"a call due every {mp.replan_steps} steps; sweep {mp.sweep_latencies} s at {mp.sweep_arms} arms")

# %% [markdown]
# ## The tasks
#
# The kit's own medium layouts, each arm's three configurations drawn as Ha et al.'s
# `create_task` draws them (start, goal, start_goal): the target starts at start_goal's pose and
# ends at goal's (`dgmap tasks --dynamic`). Their speed as Ha et al.'s `compute_speed` writes it
# (it assumes 20-s episodes: the targets here move twice as fast as the figure).

# %%
run = moving.run(data_dir, out, mp.arms, mp.per_arms, workers, ckpt, models, mp.latency,
                 mp.replan_steps, mp.sweep_arms, mp.sweep_latencies, mp.reference_tasks, seed=seed)
made = tasks.load_tasks(run.tasks)
speeds = {n: [t.dynamic_speed["speed"]["mean"] * 2 for t in made if t.n_arms == n] for n in mp.arms}
display(Markdown("| arms | tasks | mean target speed over 10 s, m/s (median of tasks) |\n|---|---|---|\n"
                 + "\n".join(f"| {n} | {len(v)} | {np.median(v):.3f} |" for n, v in speeds.items())))

# %% [markdown]
# ## The table: fixed charge per call, every planner alike
#
# One row per planner on the same tasks, under the same clock, charge and replanning rule; the
# last rows are the ceilings (DG-MAP, and DG-MAP with the goal line, with the targets frozen
# where they start, 200 steps: the lead does nothing on a standing target). The
# second table gives the failures and, against DG-MAP, the tasks only one of the two solved.
# Ha et al. report above 90% success for 10 arms with moving targets (their abstract; their own
# policy, world speed and files).

# %%
fixed_rows, fixed_md = moving.fixed_table(run, mp.arms)
(out / "moving.md").write_text(fixed_md)
(out / "moving.json").write_text(json.dumps(fixed_rows, indent=1))
if record_in:
    mf.record(record_in, f"tasks-moving-{profile}", "tasks", run.tasks)
    mf.record(record_in, f"run-moving-{profile}", "run", out / "moving.md")
benchmark.record_runs(record_in, "moving", {**run.fixed, moving.CEILING: run.ceiling,
                                            moving.CEILING_LINE: run.ceiling_line}, profile)
display(Markdown(fixed_md))

# %% [markdown]
# ## What a call's latency costs
#
# DG-MAP with the goal line and the lead (the row that tracks moving targets) at each charge
# per call, on the tasks of the sweep's arm counts; dashed, the ceiling.

# %%
sweep = moving.sweep_rows(run, mp.sweep_arms)
ceiling = {r["arms"]: r["rate"] for r in fixed_rows if r["row"] == moving.CEILING}
fig = moving.plot_sweep(sweep, ceiling)
fig.savefig(out / "latency_sweep.png", dpi=120)
(out / "sweep.json").write_text(json.dumps(sweep, indent=1))
if record_in:
    mf.record(record_in, f"run-moving-sweep-{profile}", "run", out / "sweep.json")
benchmark.record_runs(record_in, "moving-sweep", {f"latency-{c:g}": p for c, p in run.sweep.items()}, profile)
display(Markdown("| seconds per call | " + " | ".join(f"{n} arms" for n in mp.sweep_arms) + " |\n|---|"
                 + "---|" * len(mp.sweep_arms) + "\n" + "\n".join(
                     f"| {c:g} | " + " | ".join(f"{r['success']}/{r['episodes']}" for r in sweep
                                                if r["latency"] == c) + " |" for c in mp.sweep_latencies)))

# %% [markdown]
# ## Measured latency: each call charged its own wall time
#
# One worker, so a call's time is its own; on the first tasks of each arm count, since the
# reference (the released code's way: DDPM-100, arms one after another, PyBullet checks) costs
# about a second per call and arm. The cells give successes and the median call's seconds.
# These figures move with the machine.

# %%
measured_rows, measured_md = moving.measured_table(run, mp.arms)
(out / "measured.md").write_text(measured_md)
(out / "measured.json").write_text(json.dumps(measured_rows, indent=1))
if record_in:
    mf.record(record_in, f"run-moving-measured-{profile}", "run", out / "measured.md")
benchmark.record_runs(record_in, "moving-measured", run.measured, profile)
display(Markdown(measured_md))

# %% [markdown]
# ## One episode to look at
#
# The first 8-arm task (the largest team when there is none), DG-MAP with the goal line and
# the lead, the fixed charge: a filmstrip (the targets as
# spheres where they are at each frame) and a Rerun recording with the moving targets
# (`.venv/bin/rerun runs/.../10_moving_targets/episode.rrd`).

# %%
team = 8 if 8 in mp.arms else max(mp.arms)
shown = sorted((t for t in made if t.n_arms == team), key=lambda t: t.id)[0]
planner = benchmark.make_planner("dgmap", ckpt, models, moving.LED_OPTIONS)
ep = run_episode(planner, shown, WorldConfig(max_steps=benchmark.MOVING_MAX_STEPS), dynamic=True,
                 latency=mp.latency, replan_steps=mp.replan_steps)
print(f"{shown.id}: {'success' if ep.success else 'failed'} after {ep.steps} steps, {len(ep.calls)} calls")
frames, steps = render.filmstrip(shown.base_poses, ep.trajectory, count=4, targets=ep.targets)
strip = render.show_frames(frames, [f"t = {s / 20:.1f} s" for s in steps])
strip.savefig(out / "filmstrip.png", dpi=100)
recording.save_episode(out / "episode.rrd", shown, ep.trajectory, calls=ep.calls,
                       outcome="success" if ep.success else "failed", moving_targets=ep.targets)
