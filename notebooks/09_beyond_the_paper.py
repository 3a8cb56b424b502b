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
# # 09 · Beyond the paper: where every part of the method is asked to work
#
# On the paper's benchmark only a few percent of DG-MAP's episodes meet a conflict in the search,
# so the parts that resolve conflicts (Rebranch, Repair and its dual-arm model, the hold plans,
# the deadlock breaker) are rarely asked to, and the ablations of notebook 05 mostly tie. This
# notebook builds a **conflict-dense suite**: Ha et al.'s generator and buckets, the test set's
# own draws, keeping a task only when the arms' own single-arm expert plans, executed side by
# side in time, collide. There it runs one change at a time from the default, first the control
# of the paper's central claim: **Repair with the single-arm model** (Repair's new plans for the
# ego from the single-arm model on the ego's own observation, the dual-arm model switched off,
# everything else unchanged). Then no search, Rebranch only, Repair only, the kit's additions
# off one by one, t* as Algorithm 1, the paper as written, and centralized BiRRT.
#
# Each row is compared with the default **episode by episode** on the same tasks: the tasks only
# one of the two solved (the discordant pairs) and the exact test on them. The paper has no such
# table, so there is no paper column.

# %% tags=["parameters"]
profile = "smoke"          # smoke (a task, three rows) | cpu (3 x 10 tasks, 11 rows) | paper
data_dir = "data/smoke"    # the suite's task files go to data_dir/tasks/conflict
out_dir = "runs/smoke/09_beyond_the_paper"
checkpoints_dir = ""       # "": the shipped checkpoints/ folder
checkpoints_profile = None  # which models: <model>_<checkpoints_profile>.* (None: the profile's)
seed = 0
workers = None
settings = None            # None: the profile's; or names of dgmap.experiments.ablations.SETTINGS
manifest = None            # None: the profile's (cpu, paper: the kit's data_manifest.json); "": none

# %%
import json
from pathlib import Path

import matplotlib.pyplot as plt
from IPython.display import Markdown, display

from dgmap import manifest as mf
from dgmap.experiments import ablations, benchmark, beyond, profiles

out = Path(out_dir)
out.mkdir(parents=True, exist_ok=True)
ckpt = Path(checkpoints_dir) if checkpoints_dir else profiles.shipped_checkpoints()
prof = profiles.get(profile)
bp = prof.beyond
workers = workers or bp.workers
chosen = ablations.check(settings or bp.settings)
options = dict(bp.options)
print(f"{bp.per_arms} conflict tasks at each of {bp.arms} arms; settings {chosen}; "
      f"every DG-MAP row with {options}; {bp.episode_nodes} search nodes per episode")

# %% [markdown]
# ## The suite
#
# Per arm count, the share of the test set's draws whose arms' own expert plans collide side by
# side (the rest: no conflict, or no expert plan found for an arm).

# %%
task_dir = Path(data_dir) / "tasks" / "conflict"
draws = beyond.make_suite(task_dir, bp.arms, bp.per_arms, seed=seed, progress=True)
display(Markdown("| arms | kept | drawn | share kept | no conflict | no expert plan |\n|---|---|---|---|---|---|\n"
                 + "\n".join(f"| {n} | {d['kept']} | {d['drawn']} | {d['share']:.2f} | {d['no_conflict']} | "
                             f"{d['no_plan']} |" for n, d in draws.items())))

# %% [markdown]
# ## One change at a time, episode by episode against the default
#
# `episodes with a conflict`: the share of episodes with at least one call whose root plan had
# two arms in contact (`conflict_calls > 0`). `only default / only this`: the tasks that only the
# default, or only this row, solved; `exact p`: the two-sided exact test on those pairs
# (McNemar's); `Holm p`: that p-value adjusted by Holm's method over the table's rows (one
# family of tests against the same default); `differs` where the Holm p is below 0.05.
# `out of budget`: episodes ended unsolved when their search nodes passed the profile's budget
# per episode (the same for every row, in nodes: a row's result does not move with the
# machine's load; cpu: 1000 nodes, at most 150 a call).

# %%
runs = beyond.run(task_dir, out, chosen, workers, ckpt, checkpoints_profile or prof.models,
                  prof.benchmark.max_steps, options=options, costly=bp.costly,
                  costly_tasks=bp.costly_tasks, node_budget=bp.episode_nodes)
results = {name: benchmark.read_results(path) for name, path in runs.items()}
rows = beyond.paired_rows(results)
table = beyond.table(rows)
(out / "suite.md").write_text(table)
(out / "suite.json").write_text(json.dumps({"draws": draws, "options": options, "rows": rows}, indent=1))
record_in = prof.manifest(manifest)
if record_in:
    mf.record(record_in, f"run-suite-{profile}", "run", out / "suite.md")
    mf.record(record_in, f"tasks-conflict-{profile}", "tasks", task_dir)
benchmark.record_runs(record_in, "suite", runs, profile)
display(Markdown(table))
if bp.costly and bp.costly_tasks:
    print(f"{list(bp.costly)}: on the first {bp.costly_tasks} tasks per arm count, paired on those")

# %%
fig = beyond.plot(rows)
fig.savefig(out / "suite.png", dpi=110, bbox_inches="tight")
plt.show()

# %% [markdown]
# Per arm count (success of each row):

# %%
per_arms = {n: {r["setting"]: r for r in beyond.paired_rows(results, arms=(n,))} for n in bp.arms}
display(Markdown("| setting | " + " | ".join(f"{n} arms" for n in bp.arms) + " |\n|---|"
                 + "---|" * len(bp.arms) + "\n" + "\n".join(
                     f"| {name} | " + " | ".join(f"{per_arms[n][name]['success']}/{per_arms[n][name]['episodes']}"
                                                  for n in bp.arms) + " |" for name in results)))

# %% [markdown]
# ## Teams of 10, 12 and 16 arms
#
# The paper stops at 8 arms. Layouts for larger teams come from the same random walk, its step
# scale calibrated per arm count and bucket by the rule of the 3-8 arm ones
# (`tools/calibrate_teams.py`); every bucket is filled. DG-MAP with the shipped cpu models (trained
# on 3-8 arm data: these teams are beyond its training too), the decentralised policy without
# search, and centralized BiRRT in the joint space of all arms (on the first tasks of each cell).

# %%
team_runs = beyond.run_teams(data_dir, out / "teams", bp.team_arms, bp.team_tasks_per_cell,
                             bp.team_birrt_per_cell, workers, ckpt, checkpoints_profile or prof.models,
                             prof.benchmark.max_steps, seed)
team_results = {p: benchmark.read_results(path) for p, path in team_runs.items()}
team_rows = beyond.team_rows(team_results, bp.team_arms)
team_table = beyond.team_table(team_rows)
(out / "teams.md").write_text(team_table)
(out / "teams.json").write_text(json.dumps(team_rows, indent=1))
if record_in:
    mf.record(record_in, f"run-teams-{profile}", "run", out / "teams.md")
    mf.record(record_in, f"tasks-teams-{profile}", "tasks", Path(data_dir) / "teams")
benchmark.record_runs(record_in, "teams", team_runs, profile)
display(Markdown(team_table))

# %% [markdown]
# ## Latency per call against the arm count
#
# The median seconds per replanning call of each DG-MAP episode: the 3-8 arm benchmark of
# notebook 04 (when its run is in `benchmark_dir`) and the teams above. `python bench/planning.py
# --arms 3 4 5 6 7 8 10 12 16` times the same on recorded states, side by side with the released
# code's way.

# %%
bench_dir = Path(out_dir).parent / "04_benchmark" / "dgmap" / "results.jsonl"
earlier = benchmark.read_results(bench_dir) if bench_dir.exists() else []
fig = beyond.latency_plot(earlier + team_results["dgmap"],
                          f"DG-MAP ({'3-8 arms: notebook 04; ' if earlier else ''}teams: above)")
fig.savefig(out / "latency_arms.png", dpi=110, bbox_inches="tight")
plt.show()

# %% [markdown]
# ## The crowded bucket: layouts above the paper's difficulties
#
# The paper's buckets stop at difficulty 0.5; Ha et al.'s generator with its plain walk (step
# scale 1) makes mostly layouts above that from 3 arms on. The kit's `crowded` bucket, (0.5, 1],
# is drawn that way, for **evaluation only**: no stage that makes training data or DAgger rollouts
# draws from it. Every planner on the same tasks: DG-MAP (with the suite's budgets in nodes above),
# the decentralised policy without search, centralized BiRRT at its default 1500 iterations and at
# ten times that, and the DAgger baselines. A task that no row solves, not even BiRRT at 10x, is
# counted apart as possibly unsolvable; each cell is solved of the others, with its Wilson 95%
# interval. Below it: how the failures fell (collision / step limit / node budget / BiRRT's "no
# path" / another error), and each row against DG-MAP task by task.

# %%
chosen_crowded = [r for r in beyond.CROWDED_ROWS if bp.crowded_rows is None or r[0] in bp.crowded_rows]
crowded_dir, crowded_runs = beyond.run_crowded(
    data_dir, out / "crowded", bp.crowded_arms, bp.crowded_per_arms, workers, ckpt,
    checkpoints_profile or prof.models, prof.benchmark.max_steps, seed, rows=chosen_crowded,
    dgmap_options=options, node_budget=bp.episode_nodes)
crowded_results = {label: benchmark.read_results(path) for label, path in crowded_runs.items()}
crowded = beyond.crowded_rows(crowded_results, bp.crowded_arms)
crowded_md = beyond.crowded_table(crowded)
(out / "crowded.md").write_text(crowded_md)
(out / "crowded.json").write_text(json.dumps(crowded, indent=1))
if record_in:
    mf.record(record_in, f"run-crowded-{profile}", "run", out / "crowded.md")
    mf.record(record_in, f"tasks-crowded-{profile}", "tasks", crowded_dir)
benchmark.record_runs(record_in, "crowded", crowded_runs, profile)
display(Markdown(crowded_md))
