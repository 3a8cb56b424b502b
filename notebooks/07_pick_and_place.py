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
# # 07 · Pick-and-place (the paper's Table 4)
#
# Four UR5 arms at the corners of a tote each pick one object off the floor and drop it into
# the tote, all at once, each in its own phase: the planner drives the arms in their planner
# phases (to the approach pose, to the tote) while the arms in scripted phases (down to the
# grasp, lift, lower, release, home) enter the search as fixed plans, their scripted segment
# their only candidate. The gripper, the tote and the objects are the kit's own primitives
# (`dgmap.pickplace.assets`: which are stand-ins and how they differ from YCB). A trial
# succeeds when every object ends in the tote with no arm-arm, self or floor collision.
#
# Steps are 20 Hz control steps; the paper's steps are not said to be the same unit (x12 gives
# 240 Hz physics steps), so compare success, and steps only between the rows of our table.

# %% tags=["parameters"]
profile = "smoke"          # smoke (a trial per planner) | cpu (50 trials each, < 45 min on 2 cores) | paper
data_dir = "data/smoke"
out_dir = "runs/smoke/07_pick_and_place"
checkpoints_dir = ""       # "": the shipped checkpoints/ folder
checkpoints_profile = None  # which models: <model>_<checkpoints_profile>.* (None: the profile's)
trials = None              # None: the profile's
planners = None            # None: the profile's (DG-MAP, the baselines, the no-search and scripted controls)
scenes = None              # None: the profile's (both): "paper" (Ha et al.'s layout), "staggered" (the approaches cross)
workers = None
seed = 0
recordings = 2             # Rerun recordings of the first trials of each planner
manifest = None            # None: the profile's (cpu, paper: the kit's data_manifest.json); "": none

# %%
import json
from pathlib import Path

import matplotlib.pyplot as plt
from IPython.display import Markdown, display

from dgmap import manifest as mf
from dgmap.experiments import benchmark, profiles
from dgmap.pickplace import assets, run
from dgmap.viz import render

prof = profiles.get(profile)
pp = prof.pickplace
trials = trials or pp.trials
planners = list(planners or pp.planners)
workers = workers or pp.workers
scenes = list(scenes or pp.scenes)
ckpt = Path(checkpoints_dir) if checkpoints_dir else profiles.shipped_checkpoints()
models = checkpoints_profile or prof.models
out = Path(out_dir)
out.mkdir(parents=True, exist_ok=True)
print(f"{trials} trials x {planners}, {workers} workers, models {ckpt}/*_{models}")
display(Markdown("| object | stand-in | YCB extents (m) | note |\n|---|---|---|---|\n" + "\n".join(
    f"| {o.name} | {o.shape} {'x'.join(f'{v:.3f}' for v in o.size)}"
    f"{' + cap ' + 'x'.join(f'{v:.3f}' for v in o.cap) if o.cap else ''} | "
    f"{'x'.join(f'{v:.3f}' for v in o.ycb)} | {o.note} |" for o in assets.OBJECTS.values())))

# %% [markdown]
# ## The trials
#
# Each planner runs the same trials (objects, yaws and start configurations drawn from the seed
# and the trial's number; the first planner's run draws them into `trial_draws/`, the others read
# them); a run resumes where it stopped.

# %%
results = {scene: {} for scene in scenes}
for scene in scenes:
    config = run.PickPlaceConfig(seed=seed, scene=scene)
    here = out if scene == "paper" else out / scene
    for name in planners:
        options = dict(pp.dgmap_options) if name.startswith("dgmap") else None
        results[scene][name] = run.run_pickplace(name, trials, here / name, workers, checkpoints=ckpt,
                                                 profile=models, options=options, config=config,
                                                 trials_dir=here / "trial_draws")

# %% [markdown]
# ## Table 4
#
# On the paper's layout first (Ha et al.'s, the paper's numbers beside ours), then on the
# kit's `staggered` layout, which is not the paper's: there the two arms of each side reach past
# each other to a far and a near object, so their approaches (a planner phase) cross. The two
# controls tell luck from coordination: `scripted` (straight joint moves, blind to the other
# arms) and `no-search` (each arm's first single-model sample, no search). On the paper's layout
# both bin almost every trial, so its table shows reaching and grasping, not coordination; on
# the staggered one the scripted control collides in most trials, and what a planner bins
# beyond it is coordination.

# %%
rows = {}
record_in = prof.manifest(manifest)
for scene in scenes:
    table, rows[scene] = run.table4(results[scene], trials, scene)
    here = out if scene == "paper" else out / scene
    stem = "table4" if scene == "paper" else f"table4-{scene}"
    (out / f"{stem}.md").write_text(table)
    (out / f"{stem}.json").write_text(json.dumps(rows[scene], indent=1))
    if record_in:
        suffix = "" if scene == "paper" else f"-{scene}"
        for name, path in results[scene].items():
            mf.record(record_in, f"run-pickplace{suffix}-{name}-{profile}", "run", path)
        mf.record(record_in, f"run-{stem}-{profile}", "run", out / f"{stem}.md")
    display(Markdown(table))
drawn = rows[scenes[0]][planners[0]]["objects_drawn"]   # the same draws for every planner and scene
print(f"objects drawn over {trials} trials x 4 arms:", drawn,
      "| never drawn:", [o for o, k in drawn.items() if not k] or "none")

# %% [markdown]
# ## Recordings
#
# `rerun <file>.rrd`: the arms' capsules, the fingers, the objects and the tote on the `step`
# timeline, each arm's phase starts as text logs.

# %%
for name, path in results[scenes[0]].items():
    recs = sorted(benchmark.read_results(path), key=lambda r: r["k"])[:recordings]
    for r in recs:
        rrd = run.save_recording(Path(path).parent / "trials" / f"{r['trial']}.npz",
                                 out / f"{name}_{r['trial']}.rrd")
        print(name, r["trial"], "success" if r["success"] else r["failure"], rrd)

# %% [markdown]
# ## A trial in the mesh world
#
# DG-MAP's first trial of each layout as a filmstrip (PyBullet's TinyRenderer): the real UR5s, the
# tote and the objects where the physics put them, from the start to the trial's last step.

# %%
for scene in scenes:
    first = "dgmap" if "dgmap" in results[scene] else next(iter(results[scene]))
    path = results[scene][first]
    r = min(benchmark.read_results(path), key=lambda r: r["k"])
    frames, at = run.filmstrip(Path(path).parent / "trials" / f"{r['trial']}.npz", 4)
    fig = render.show_frames(frames, [f"{first}, {r['trial']}: step {t}" for t in at])
    fig.savefig(out / f"filmstrip-{scene}.png", dpi=110, bbox_inches="tight")
    plt.show()
