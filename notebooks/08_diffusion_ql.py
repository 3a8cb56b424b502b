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
# # 08 · DG-MAP with DiffusionQL models (the paper's Table 5)
#
# The paper retrains both models with Diffusion Q-learning (Wang et al. 2023): a critic scores
# whole action segments, the actor's loss adds "score well" to "imitate the expert", and the
# planner draws 50 samples per arm and keeps the critic's best 10. The released code never
# trains its critic. Here (`dgmap.models.ql`):
#
# 1. the critic's data: the expert's segments with their returns (Ha et al.'s reward), and
#    perturbed segments from the same states with their *true* returns, collisions included;
# 2. training: the critic alone, then actor and critic together, from the behaviour-cloned
#    models of notebook 02;
# 3. what the critic learned: held-out colliding segments against free ones, beside a control
#    critic trained the same way without the clearance features;
# 4. Table 5 on notebook 04's tasks, like for like: both columns sample by DDIM-4, and the grid
#    actor (BC / QL) x pick (the critic keeps 5 of 25 / the first 5 of 5) says which of actor,
#    pick and sampler makes a difference; then the pick-and-place variant on notebook 07's trials.

# %% tags=["parameters"]
profile = "smoke"          # smoke (seconds) | cpu (< 45 min on 2 cores) | paper
data_dir = "data/smoke"    # datasets from notebook 01 (made here if missing)
out_dir = "runs/smoke/08_diffusion_ql"
checkpoints_dir = ""       # "": the profile's (cpu, paper: checkpoints/; smoke: out_dir)
init_dir = ""              # the behaviour-cloned models to start from ("": the shipped checkpoints/)
train_models = True        # False: read the QL models already in checkpoints_dir
benchmark_dir = ""         # notebook 04's run, for DG-MAP's rows ("": out_dir/../04_benchmark)
pickplace_dir = ""         # notebook 07's run, for DG-MAP's pick-and-place row ("": ../07_pick_and_place)
workers = None
seed = 0
manifest = None            # None: the profile's (cpu, paper: the kit's data_manifest.json); "": none

# %%
import json
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from IPython.display import Markdown, display

from dgmap import manifest as mf
from dgmap.data import collect
from dgmap.experiments import benchmark, critics, profiles, tables
from dgmap.models import ql
from dgmap.pickplace import run as pickplace

prof = profiles.get(profile)
bp = prof.benchmark
workers = workers or bp.workers
out = Path(out_dir)
out.mkdir(parents=True, exist_ok=True)
ckpt = Path(checkpoints_dir) if checkpoints_dir else prof.trained_models(out_dir)
init = benchmark.checkpoint_paths(Path(init_dir) if init_dir else profiles.shipped_checkpoints(),
                                  prof.models)
paths = benchmark.checkpoint_paths(ckpt, prof.models)
record_in = prof.manifest(manifest)
data_paths = {kind: Path(data_dir) / kind / "dataset.zarr" for kind in ("single", "dual")}
if not all(p.exists() for p in data_paths.values()):
    collect.collect_all(prof.collect, data_dir, seed=seed, name=profile)
for m in ("single", "dual"):
    print(m, prof.ql.config(m), "from", init[m])

# %% [markdown]
# ## 1-2. The critics' data and training

# %%
histories = {}
for m in ("single", "dual"):
    target = paths[f"{m}-ql"]
    if train_models or not target.exists():
        histories[m] = ql.train_ql(data_paths[m], init[m], target, prof.ql.config(m))
    else:
        histories[m] = json.loads(Path(f"{target}.history.json").read_text())
    if record_in:
        for name, p in ((f"checkpoint-{m}-ql-{profile}", target),
                        (f"checkpoint-{m}-ql-critic-{profile}", ql.critic_path(target))):
            mf.record(record_in, name, "checkpoint", p, model=f"{m}-ql", profile=profile,
                      command=f"make reproduce PROFILE={profile} (notebook 08)")
        mf.record(record_in, f"history-{m}-ql-{profile}", "run", Path(f"{target}.history.json"))
# The control critics: the same network, rows and TD updates without the clearance features,
# against these actors (tools/critic_table.py judges both kinds state by state: docs/ql.md)
controls = {}
for m in ("single", "dual"):
    target = critics.control_path(paths[f"{m}-ql"])
    if train_models or not target.exists():
        controls[m] = critics.train_control(data_paths[m], paths[f"{m}-ql"], prof.ql.config(m))
    else:
        controls[m] = json.loads(Path(f"{target}.history.json").read_text())
    if record_in:
        mf.record(record_in, f"checkpoint-{m}-ql-control-critic-{profile}", "checkpoint", target,
                  model=f"{m}-ql", profile=profile, command=f"make reproduce PROFILE={profile} (notebook 08)")
        mf.record(record_in, f"history-{m}-ql-control-critic-{profile}", "run", Path(f"{target}.history.json"))
fig, axes = plt.subplots(1, 2, figsize=(11, 3.5))
for m, h in histories.items():
    c = np.convolve(h["critic_loss"], np.ones(25) / 25, mode="valid")
    axes[0].semilogy(c, label=m)
    if h["bc_loss"]:
        axes[1].plot(np.convolve(h["bc_loss"], np.ones(10) / 10, mode="valid"), label=f"{m}: BC")
        axes[1].plot(np.convolve(h["q_loss"], np.ones(10) / 10, mode="valid"), "--", label=f"{m}: Q term")
axes[0].set(title="critic TD loss (25-step mean)", xlabel="update")
axes[1].set(title="actor losses in the joint phase", xlabel="update")
for ax in axes:
    ax.legend()
fig.tight_layout()
fig.savefig(out / "training.png", dpi=110)
plt.show()

# %% [markdown]
# ## 3. What the critic learned
#
# On perturbed segments of held-out demonstrations: the chance that a colliding segment scores
# below a free one (AUC; 0.5 is chance), before and after training, and the mean scores; the
# control critic (no clearance features) on the same rows.

# %%
lines = ["| model | critic rows (colliding) | AUC before | AUC after | mean Q: expert | free perturbed | colliding | minutes |",
         "|---|---|---|---|---|---|---|---|"]
for m in histories:
    for name, h in ((m, histories[m]), (f"{m}, control (no clearances)", controls[m])):
        b, a = h["ranking_before"], h["ranking_after"]
        lines.append(f"| {name} | {h['critic_rows']} ({h['colliding_share']:.1%}) | {b.get('auc', float('nan')):.3f} | "
                     f"{a.get('auc', float('nan')):.3f} | {a['mean_expert']:.3f} | "
                     f"{a['mean_free_perturbed']:.3f} | {a['mean_colliding']:.3f} | {h['seconds'] / 60:.1f} |")
critic_table = "\n".join(lines) + "\n"
(out / "critics.md").write_text(critic_table)
display(Markdown(critic_table))

# %% [markdown]
# ## 4. Table 5 and the pick-and-place variant
#
# The QL actors have no one-step student, so Table 5 compares like with like: DG-MAP with the
# behaviour-cloned models at DDIM-4 without the student (the student's teacher) against DG-MAP
# with the QL models at DDIM-4, whose critic keeps 5 of 25 samples. Around it, on the same tasks
# of notebook 04 (same folder, same seeds), the grid actor (BC / QL) x pick (the QL critic keeps
# 5 of 25 / the first 5 of 5), all at DDIM-4: the BC actors with the QL critics' pick use the
# same critics, which judge any actor's samples (their TD targets are the data's own next
# segments). The default planner (the one-step student) is the sampler's control; its rows are
# read from notebook 04's run (run here when it is missing).

# %%
per_cell = prof.ql.tasks_per_cell or bp.tasks_per_cell
task_dir = benchmark.make_task_set(Path(data_dir) / "tasks" / ("test" if per_cell == bp.tasks_per_cell else "ql"),
                                   bp.arms, per_cell, seed)
bench_dir = Path(benchmark_dir) if benchmark_dir else out.parent / "04_benchmark"
grid_models = benchmark.ql_grid_checkpoints(out / "grid-models", init,
                                            {m: paths[m] for m in ("single-ql", "dual-ql")}, prof.models)
columns = ("dgmap-ddim4", "dgmap-ql")   # Table 5's; the other two cells: prof.ql.grid_tasks
runs = {name: benchmark.run_benchmark(task_dir, name, out / name, workers, bp.backend, grid_models,
                                      prof.models, world={"max_steps": bp.max_steps},
                                      options={"ql_pool": prof.ql.pool} if pick == "critic" else {},
                                      limit=None if name in columns else prof.ql.grid_tasks or None)
        for name, (_, pick) in benchmark.QL_GRID.items()}
bc = bench_dir / "dgmap" / "results.jsonl"
runs["dgmap"] = bc if bc.exists() else benchmark.run_benchmark(
    task_dir, "dgmap", out / "dgmap", workers, bp.backend, profiles.shipped_checkpoints(),
    prof.models, world={"max_steps": bp.max_steps})
ids = {p.stem for p in task_dir.glob("*.json")}
records = [r for r in tables.load(list(runs.values())) if r["task_id"] in ids]
table5 = tables.ql_table(tables.summarise(records))
(out / "table5.md").write_text(table5)
if record_in:
    for name in benchmark.QL_GRID:
        mf.record(record_in, f"run-benchmark-{name}-{profile}", "run", runs[name])
    mf.record(record_in, f"run-table5-{profile}", "run", out / "table5.md")
display(Markdown(table5))

# %% [markdown]
# The grid: which of actor, pick and sampler makes the difference. Each comparison changes one
# of them on the same tasks, episode by episode (the exact paired test on the tasks only one
# solved, Holm-adjusted over the comparisons); the last row is the comparison Table 5 made
# before, which changed all three at once.

# %%
grid = tables.ql_grid_table(records)
(out / "table5_grid.md").write_text(grid)
if record_in:
    mf.record(record_in, f"run-table5-grid-{profile}", "run", out / "table5_grid.md")
display(Markdown(grid))

# %% [markdown]
# Table 5's two columns episode by episode: the same tasks planned by both (A: the
# behaviour-cloned models at DDIM-4, B: the QL ones with their critic): which solved them, in
# how many steps, and how much search it took.

# %%
paired = tables.paired_table(records, "dgmap-ddim4", "dgmap-ql")
(out / "paired.md").write_text(paired)
if record_in:
    mf.record(record_in, f"run-table5-paired-{profile}", "run", out / "paired.md")
display(Markdown(paired))

# %%
pp = prof.pickplace
trials = prof.ql.pickplace_trials or pp.trials
pp_dir = Path(pickplace_dir) if pickplace_dir else out.parent / "07_pick_and_place"
draws = pp_dir / "trial_draws"   # notebook 07's trials, drawn once for every planner
# both rows with notebook 07's budget per call (nodes), the same for DG-MAP and DG-MAP-QL
pp_runs = {"dgmap-ql": pickplace.run_pickplace("dgmap-ql", trials, out / "pickplace-ql", pp.workers,
                                               checkpoints=ckpt, profile=prof.models,
                                               options=dict(pp.dgmap_options),
                                               config=pickplace.PickPlaceConfig(seed=seed),
                                               trials_dir=draws)}
own = pp_dir / "dgmap" / "results.jsonl"
pp_runs["dgmap"] = own if own.exists() else pickplace.run_pickplace(
    "dgmap", trials, out / "pickplace", pp.workers, checkpoints=profiles.shipped_checkpoints(),
    profile=prof.models, options=dict(pp.dgmap_options), config=pickplace.PickPlaceConfig(seed=seed),
    trials_dir=draws)
paper = {"dgmap": (0.890, 5390), "dgmap-ql": tables.PAPER_QL_PICKPLACE}
lines = ["| Method | Success (ours) | Wilson 95% | Mean steps of successes (ours, 20 Hz) | Paper: success | Paper: steps |",
         "|---|---|---|---|---|---|"]
for name in ("dgmap", "dgmap-ql"):
    s = pickplace.summarise([r for r in benchmark.read_results(pp_runs[name]) if r["k"] < trials])
    steps = f"{s['mean_steps']:.0f}" if s["mean_steps"] else "n/a"
    lines.append(f"| {tables.LABELS[name]} | {s['success']}/{s['trials']} = {s['rate']:.3f} | "
                 f"{s['wilson95'][0]:.3f}-{s['wilson95'][1]:.3f} | {steps} | {paper[name][0]:.3f} | "
                 f"{paper[name][1]} |")
table5pp = "**Pick-and-place with the QL models**\n\n" + "\n".join(lines) + "\n"
(out / "table5_pickplace.md").write_text(table5pp)
if record_in:
    mf.record(record_in, f"run-pickplace-dgmap-ql-{profile}", "run", pp_runs["dgmap-ql"])
    mf.record(record_in, f"run-table5-pickplace-{profile}", "run", out / "table5_pickplace.md")
display(Markdown(table5pp))
