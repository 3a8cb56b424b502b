"""Cells of notebooks 03-06 (the planner, the benchmark, the ablations, the tables)."""

COMMON_PARAMS = '''
profile = "smoke"          # smoke (minutes) | cpu (about an hour on 2 cores) | paper (Ray, GPU)
data_dir = "data/smoke"    # task files go to data_dir/tasks
out_dir = "runs/smoke/{name}"
checkpoints_dir = ""       # empty: the shipped checkpoints/ folder (make reproduce: checkpoints/)
checkpoints_profile = "cpu"  # which models: <model>_<checkpoints_profile>.* (02 writes <profile>)
seed = 0
'''

NB03 = [
    ("md", """
# 03 · The planner, step by step

One 4-arm hard task, one replanning call taken apart (paper, section 3.3, Algorithms 1-3):

1. the closed loop (plan, execute t* steps, observe, repeat), recorded for Rerun;
2. every arm's B candidate segments from the single-arm model (one batched call) plus a hold plan;
   and the root node (each arm's cheapest sample that hits neither itself nor the floor) with
   its first conflict, found over all arm pairs by the compiled capsule checker;
3. one Repair by hand: the dual-arm model, conditioned on the pair's observation;
4. the search of that call: nodes expanded, the tree's size, t*.
"""),
    ("params", COMMON_PARAMS.format(name="03_planner_walkthrough") + '''samples = 10               # B
denoise_steps = 10         # DDIM steps
task_index = 8             # which 4-arm hard test task (index in the seed's sequence)
'''),
    ("code", """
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
"""),
    ("md", """
## 1. An episode, recorded for Rerun, and its first conflict

Most replanning calls need no search at all: each arm's best sample is already clear of the
others. The default task (the 9th 4-arm hard test task) has calls that conflict. We run the
whole closed loop first, logging every call to Rerun (candidate EE paths, the chosen plan in
the arm's colour, the root's first conflict as red markers) and the executed motion, and keep
the first call whose root node collides for the sections below. Open the recording with
`rerun walkthrough.rrd`.
"""),
    ("code", """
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
"""),
    ("md", """
## 2. Candidates and the root node

Per arm: B samples and the hold plan (last index). The unary cost is the appendix's: the first
action's size plus the position and orientation residuals at the END of the segment (forward
kinematics); the collision penalty of 10 comes on top for a colliding joint plan.
"""),
    ("code", """
cands = last.candidates
for i in range(cands.n_arms):
    solo = [cands.checker.solo(i, b) is not None for b in range(len(cands.unary[i]))]
    print(f"arm {i}: {len(cands.unary[i])} plans, unary cost {np.round(cands.unary[i], 2)}, "
          f"self/floor hits {sum(solo)}, root picks {last.root[i]}, search chose {last.result.plan[i]}")
print("root cost", round(cands.cost(last.root, last.root_hit), 3), "first conflict", last.root_hit)
"""),
    ("md", """
## 3. One Repair by hand

The ego arm of the conflict asks the dual-arm model for B new segments, conditioned on the pair's
observation (the other arm seen from the ego's base, then the ego, two frames). We count how many
of them clear the other arm's root plan, against the single-arm samples.
"""),
    ("code", """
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
"""),
    ("md", "## 4. The search of that call"),
    ("code", """
s = last.result.stats
print(f"reason {last.result.reason}; collision-free {last.result.collision_free}; "
      f"t* = {s['t_star']} (execute {last.result.safe_steps} steps)")
print(f"nodes expanded {s['expanded']}, tree size (pushed) {s['pushed'] + 1}, repairs {s['repairs']}, "
      f"pair checks {s['checks']}, cache hits {s['cache_hits']}, {s['seconds'] * 1e3:.1f} ms")
"""),
]

NB04 = [
    ("md", """
# 04 · The benchmark: 3-8 arms x easy / medium / hard, every method

Tasks from the test seed namespace (never seen in training), as many per (arm count,
difficulty) as the profile says (cpu: 34, so 102 per arm count). Methods:

* `dgmap`: the method; `no-search`: every arm runs its first single-model sample (the
  decentralised diffusion policy);
* `baseline-ld` / `baseline-ed`: Ha et al.'s LSTM policy, **behaviour-cloned** on our expert data
  (1-2 arms / 1-4 arms): stand-ins for the paper's SAC-trained baselines, not reproductions;
* `birrt-centralized`: BiRRT in the joint space of all arms, open-loop, on a subset.

Every run folder holds `results.jsonl` (one record per episode) and `trajectories/`; a rerun
resumes. Every executed trajectory is re-checked by PyBullet.
"""),
    ("params", COMMON_PARAMS.format(name="04_benchmark") + '''planners = None            # None: the profile's (dgmap, no-search, baseline-ld, baseline-ed)
workers = None             # None: the profile's
backend = None             # process | ray (None: the profile's)
train_baselines = False    # True: behaviour-clone the baselines on data_dir first (make reproduce)
'''),
    ("code", """
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from IPython.display import Markdown, display

from dgmap.experiments import baselines, benchmark, profiles, tables
from dgmap.viz import recording

out = Path(out_dir)
out.mkdir(parents=True, exist_ok=True)
ckpt = Path(checkpoints_dir) if checkpoints_dir else profiles.shipped_checkpoints()
bp = profiles.benchmark(profile)
planners = list(planners or bp.planners)
workers = workers or bp.workers
backend = backend or bp.backend
task_dir = benchmark.make_task_set(Path(data_dir) / "tasks" / "test", bp.arms, bp.tasks_per_cell, seed)
print(bp)
print(len(list(task_dir.glob("*.json"))), "tasks in", task_dir)
"""),
    ("md", "## 1. The baselines (behaviour cloning)"),
    ("code", """
for name in ("baseline-ld", "baseline-ed"):
    path = benchmark.checkpoint_paths(ckpt, checkpoints_profile)[name]
    if train_baselines or not path.exists():
        log = baselines.train_bc(data_dir, path, profiles.baseline(profile, name))
        print(name, baselines.describe(log))
    print(name, path)
"""),
    ("md", "## 2. Run every method"),
    ("code", """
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
"""),
    ("md", "## 3. Results"),
    ("code", """
written = tables.render(list(runs.values()), out / "tables")
display(Markdown(tables.markdown_tables(records)))
fig, axes = plt.subplots(1, 2, figsize=(12, 4))
tables.plot_success(tables.summarise(records), axes[0])
tables.plot_latency(records, "dgmap", axes[1])
plt.show()
"""),
    ("md", """
## 4. Episodes in Rerun

A few episodes per method (failures first) in one recording: `rerun episodes.rrd`.
"""),
    ("code", """
picked = []
for name, path in runs.items():
    rs = sorted(benchmark.read_results(path), key=lambda r: (r["success"], r["task_id"]))[:2]
    for r in rs:
        saved = Path(path).parent / "trajectories" / f"{r['task_id']}.npz"
        if saved.exists():
            from dgmap.world import tasks as tk
            task = tk.load_task(task_dir / f"{r['task_id']}.json") if (task_dir / f"{r['task_id']}.json").exists() \\
                else tk.load_task(rrt_tasks / f"{r['task_id']}.json")
            picked.append((task, np.load(saved)["trajectory"]))
            print(name, r["task_id"], "success" if r["success"] else f"failed: {r['collision'] or r['error']}")
recording.save_episodes(out / "episodes.rrd", picked)
"""),
]

NB05 = [
    ("md", """
# 05 · Ablations

On hard tasks at the profile's arm counts (cpu: 20 hard tasks each at 6 and 8 arms), one
setting changed at a time from the default DG-MAP (B = 10, DDIM-10, Rebranch and Repair,
kinematic world):

* B, the candidates per arm and per Repair: 5, 10, 20;
* the sampler: DDIM with 5, 10 or 20 steps, DDPM with 100;
* the search: Rebranch only, Repair only;
* the dynamics: position control (12 PyBullet sub-steps per action, collisions checked at each).
"""),
    ("params", COMMON_PARAMS.format(name="05_ablations") + '''workers = None
settings = None            # None: the profile's (cpu: all); or a list of names from the table below
'''),
    ("code", """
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
"""),
    ("code", """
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
"""),
    ("code", """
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
"""),
]

NB06 = [
    ("md", """
# 06 · Tables

Everything that goes into the README's results section, from the runs of notebooks 04 and 05:
Tables 1 and 2 of the paper with the paper's numbers in brackets beside ours, every method's
average success with Wilson intervals, steps and planning latency, the ablations, and the time
each stage of `make reproduce` took.
"""),
    ("params", '''
profile = "smoke"
data_dir = "data/smoke"
out_dir = "runs/smoke/06_tables"
runs_dir = ""              # "" = the folder above out_dir (runs/<profile>)
'''),
    ("code", """
import json
from pathlib import Path

from IPython.display import Image, Markdown, display

from dgmap.experiments import tables

out = Path(out_dir)
out.mkdir(parents=True, exist_ok=True)
runs = Path(runs_dir) if runs_dir else out.parent
results = sorted((runs / "04_benchmark").glob("*/results.jsonl"))
print("results:", [str(p) for p in results])
written = tables.render(results, out) if results else []
if results:
    display(Markdown((out / "tables.md").read_text()))
    display(Image(str(out / "success_vs_arms.png")))
    if (out / "latency_vs_arms.png").exists():
        display(Image(str(out / "latency_vs_arms.png")))
"""),
    ("code", """
abl = runs / "05_ablations" / "ablations.json"
if abl.exists():
    rows = json.loads(abl.read_text())
    lines = ["| Setting | Arms | Success | Wilson 95% | Median s / call | Median steps |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        steps = f"{r['median_steps']:.0f}" if r["median_steps"] else "n/a"
        lines.append(f"| {r['setting']} | {r['arms']} | {r['success']}/{r['episodes']} | "
                     f"{r['wilson'][0]:.2f}-{r['wilson'][1]:.2f} | "
                     f"{r['median_s_per_call']:.3f} | {steps} |")
    (out / "ablations.md").write_text("\\n".join(lines) + "\\n")
    display(Markdown("\\n".join(lines)))
stages = runs / "stages.tsv"
if stages.exists():
    display(Markdown(tables.stage_table(stages)))
"""),
]
