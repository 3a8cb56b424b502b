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
# Four UR5 arms at the corners of a tote each pick objects off the floor and drop them into
# the tote, all at once, each in its own phase: the planner drives the arms in their planner
# phases (to the approach pose, to the tote) while the arms in scripted phases (down to the
# grasp, lift, lower, release, home) follow their script; DG-MAP plans the other arms around a
# scripted arm's segment, its only candidate. Whether a scripted arm waits is one rule for every
# planner (`run.wait_rule`: it holds while its next actions would run into another arm, the
# lower index going first). The gripper, the tote and the objects are the kit's own primitives
# (`dgmap.pickplace.assets`: which are stand-ins and how they differ from YCB). A trial
# succeeds when every object ends in the tote with no arm-arm, self or floor collision and no
# object knocked before its arm picks it.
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
planners = None            # None: the profile's (DG-MAP, the baselines, the no-search, scripted and scripted-waits controls)
scenes = None              # None: the profile's (both): "paper" (Ha et al.'s layout), "staggered" (the approaches cross)
several = None             # None: the profile's tables with several objects per arm, [(scene, objects per arm, trials)]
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
several = [tuple(x) for x in (pp.several if several is None else several)]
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
tables = [(scene, 1, trials) for scene in scenes] + several
results = {}
for scene, k, n in tables:
    config = run.PickPlaceConfig(seed=seed, scene=scene, objects_per_arm=k)
    here = run.table_folder(out, scene, k)
    results[scene, k] = {}
    for name in planners:
        options = dict(pp.dgmap_options) if name.startswith("dgmap") else None
        results[scene, k][name] = run.run_pickplace(name, n, here / name, workers, checkpoints=ckpt,
                                                    profile=models, options=options, config=config,
                                                    trials_dir=here / "trial_draws")

# %% [markdown]
# ## Table 4
#
# On the paper's layout first (Ha et al.'s, the paper's numbers beside ours), then on the
# kit's `staggered` layout, which is not the paper's: there the two arms of each side reach past
# each other to a far and a near object, so their approaches (a planner phase) cross; then the
# staggered layout with three objects per arm, binned in three cycles each, where the arms meet
# in every pair of phases and a carried object can knock one still on the floor. The controls
# tell luck and waiting from coordination: `scripted` (straight joint moves, blind to the other
# arms but for the rule), `scripted-waits` (the same moves, every arm under the waiting rule)
# and `no-search` (each arm's first single-model sample, no search). Each table ends with every
# planner's paired counts against `scripted-waits`: what a planner bins beyond waiting.

# %%
rows = {}
record_in = prof.manifest(manifest)
for scene, k, n in tables:
    table, rows[scene, k] = run.table4(results[scene, k], n, scene, k)
    stem = run.table_stem(scene, k)
    (out / f"{stem}.md").write_text(table)
    (out / f"{stem}.json").write_text(json.dumps(rows[scene, k], indent=1))
    if record_in:
        suffix = stem.removeprefix("table4")
        for name, path in results[scene, k].items():
            mf.record(record_in, f"run-pickplace{suffix}-{name}-{profile}", "run", path)
        mf.record(record_in, f"run-{stem}-{profile}", "run", out / f"{stem}.md")
    display(Markdown(table))
longest = {key: run.longest_stall(recs) for key, recs in results.items()}
print("the longest wait for progress (control steps) in a successful trial, per table:",
      {f"{s} x{k}": v for (s, k), v in longest.items()}, f"(the no-progress limit: {run.NO_PROGRESS_STEPS})")
drawn = rows[tables[0][:2]][planners[0]]["objects_drawn"]   # the same draws for every planner and scene
print(f"objects drawn over {trials} trials x 4 arms:", drawn,
      "| never drawn:", [o for o, k in drawn.items() if not k] or "none")

# %% [markdown]
# ## Recordings
#
# `rerun <file>.rrd`: the arms' capsules, the fingers, the objects and the tote on the `step`
# timeline, each arm's phase starts as text logs.

# %%
for name, path in results[tables[0][:2]].items():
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
    first = "dgmap" if "dgmap" in results[scene, 1] else next(iter(results[scene, 1]))
    path = results[scene, 1][first]
    r = min(benchmark.read_results(path), key=lambda r: r["k"])
    frames, at = run.filmstrip(Path(path).parent / "trials" / f"{r['trial']}.npz", 4)
    fig = render.show_frames(frames, [f"{first}, {r['trial']}: step {t}" for t in at])
    fig.savefig(out / f"filmstrip-{scene}.png", dpi=110, bbox_inches="tight")
    plt.show()
