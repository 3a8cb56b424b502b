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
# One replanning call of DG-MAP on a 4-arm hard task, taken apart in the order of the paper's
# Algorithm 1 (section 3.3; Rebranch is Algorithm 2, Repair Algorithm 3):
#
# 0. the planning state: the closed loop runs once, and we keep its first call whose root
#    node collides;
# 1. the candidates: every arm's B segments from the single-arm model, plus a hold plan;
# 2. the root node and its first conflict (FindFirstCollision over all arm pairs);
# 3. expanding the root: one Rebranch child and one Repair child;
# 4. the search to its solution, with the whole tree;
# 5. executing t* steps of the plan;
# 6. the closed loop (plan, execute, observe, repeat) in Rerun.
#
# Every figure is saved as a PNG in `out_dir`; the Rerun recording is `out_dir/walkthrough.rrd`.

# %% tags=["parameters"]
profile = "smoke"          # smoke (minutes) | cpu (about an hour on 2 cores) | paper (Ray, GPU)
data_dir = "data/smoke"    # task files go to data_dir/tasks
out_dir = "runs/smoke/03_planner_walkthrough"
checkpoints_dir = ""       # empty: the shipped checkpoints/ folder (where 02 writes cpu and paper models)
checkpoints_profile = "cpu"  # which models: <model>_<checkpoints_profile>.* (02 writes <profile>)
seed = 0
samples = 10               # B (the kit's default is 5; see below)
denoise_steps = 10         # DDIM steps (default 4)
proposals = "diffusion"    # the single-arm diffusion model itself ("student": the kit's default, its one-step student)
threads = 0                # torch threads while sampling (0: the planner's default; 1 beside a running benchmark)
task_index = 8             # which 4-arm hard test task (index in the seed's sequence)
conflict_call = 0          # which of the episode's calls whose root collides (0: the first)

# %%
import itertools
from pathlib import Path

import matplotlib.pyplot as plt

import numpy as np
import rerun as rr

from dgmap.experiments import benchmark, profiles
from dgmap.planner import conflicts, run_episode
from dgmap.viz import plots, recording, render
from dgmap.world import collision, tasks
from dgmap.world.env import World

out = Path(out_dir)
out.mkdir(parents=True, exist_ok=True)
ckpt = Path(checkpoints_dir) if checkpoints_dir else profiles.shipped_checkpoints()
# B = 10 and DDIM-10 here, not the kit's defaults (5 and 4): this task is one of the few hard
# ones that B = 5 does not finish (with DDIM-5 it runs into the 400-step limit, conflicting at
# every call from step 80 on), while 10 and 10 solve it, after 12 calls whose root collides.
options = {"samples": samples, "denoise_steps": denoise_steps, "proposals": proposals,
           **({"threads": threads} if threads else {})}
planner = benchmark.make_planner("dgmap", ckpt, checkpoints_profile, options)
print(planner.config)


def save(fig, name):
    """Save a figure as out_dir/name (the PNGs the text points at) and show it."""
    fig.savefig(out / name, dpi=110, bbox_inches="tight")
    print("figure:", out / name)
    plt.show()


# %% [markdown]
# ## 0. One planning state
#
# DG-MAP plans in a receding horizon: each call plans T_p = 16 steps for every arm from the
# current state, the world executes t* of them, and the next call starts from there. Most calls
# need no search at all (each arm's best sample is already clear of the others), so we run the
# whole episode once and keep the first call whose root node has a conflict between two arms:
# what the planner saw and chose (`planner.last`: the candidates, the root, its first conflict,
# the search's result with its tree) and the world's state then. Every call is also logged to
# Rerun for section 6.

# %%
def on_call(world, planner, record):
    recording.log_planning_call(rec, world, planner.last, world.steps)
    hit = planner.last.root_hit
    if hit is not None and hit.kind == "arm" and len(found) <= conflict_call:
        found.append(dict(last=planner.last, record=record, history=world.recent_states(),
                          step=world.steps))

# From task_index on, the first test task whose episode meets a conflict (most 4-arm tasks never
# do: the models' proposals are collision-free at their first call).
rrd = out / "walkthrough.rrd"
candidates = tasks.generate_tasks(4, "hard", task_index + 12, seed=seed, split="test")
for task in itertools.islice(candidates, task_index, None):
    found = []
    rec = rr.RecordingStream("dgmap-walkthrough")
    rec.save(rrd)
    try:
        episode = run_episode(planner, task, on_call=on_call)
        recording.log_episode(rec, task, episode.trajectory)
    finally:
        rec.disconnect()
    if len(found) > conflict_call:
        break
    print(f"{task.id}: {len(found)} calls whose root collides; the next task")
else:
    raise SystemExit(f"no task from index {task_index} on had {conflict_call + 1} calls whose "
                     "root collides: lower conflict_call or try another task_index")
print("walkthrough task:", task.id)
state = found[conflict_call]
last, step = state["last"], state["step"]
cands, tree = last.candidates, last.result.tree
B, n = planner.config.samples, cands.n_arms
print(f"{task.id}: {n} arms; episode: success {episode.success}, {episode.steps} steps, "
      f"{len(episode.calls)} calls")
print(f"the call at step {step}: joint values q {cands.q0.shape} rad, bases {cands.base_poses.shape}, "
      f"targets {cands.targets.shape}, history of {len(state['history'])} states (the observation's frames)")

# %% [markdown]
# ## 1. The candidates: P_i ← single-arm model(O_i)
#
# Each arm's observation O_i (its own frame history, its target, the others unseen) conditions the
# single-arm diffusion model, which samples B delta-action segments per arm: all N x B in one
# batched call. To those the kit adds a zero "hold" plan per arm (the last index, B), so an arm at
# its target can stay, or wait while another passes. The candidates of the call are P, shape
# (N, B + 1, T_p, 6) in radians per step; their states (after the world's per-step clip) give the
# end-effector paths in the figure: the whole scene on top, each arm zoomed below (arms near their
# target only jitter by a centimetre or two). Samples that hit the arm itself or the floor are set
# aside before the search (they start in the root's conflict sets K).

# %%
with World(task) as world:
    world.set_history(state["history"])
    obs = world.observe(planner.single.config.layout)
P = np.stack([cands.actions[i][:B + 1] for i in range(n)])              # (N, B + 1, T_p, 6)
ee = np.stack([plots.ee_paths(cands, i, range(B + 1)) for i in range(n)])  # (N, B + 1, T_p + 1, 3)
print("observations O:", obs.shape, "(one row per arm)")
print("candidates P:", P.shape, "delta actions (rad); the hold plan P[:, B] is zero:",
      bool(np.all(P[:, B] == 0)))
print("EE paths:", ee.shape, "metres, from the current EE through the 16 states")
K = {}
for i in range(n):
    K[i] = {b for b in range(B) if cands.checker.solo(i, b) is not None}
    print(f"arm {i}: unary cost g_i of P_{i} {np.round(cands.unary[i][:B + 1], 2)}, "
          f"self/floor hits (into K_{i}) {sorted(K[i]) or 'none'}")
save(plots.plot_candidates_3d(task, cands, n_plans=B + 1), "candidates.png")

# %% [markdown]
# ## 2. The root node and FindFirstCollision
#
# The root b_0 picks one plan per arm: its cheapest sample not set aside (the cost g_i is the
# first action's size plus the position and orientation residuals at the END of the segment). Its
# cost g adds 10 when the joint plan collides. FindFirstCollision checks every arm against itself
# and the floor and every pair of arms (N(N-1)/2 = 6 here), states and the motions between them,
# and returns the earliest contact c = (i, j, t̂): t̂ actions are safe, the next one touches. The
# figure shows every arm at step t̂ (left) and zooms on the pair (right): each arm at its current
# state (faint) and at t̂ (solid), their EE paths (solid up to t̂), and the magenta star where
# their collision capsules touch.

# %%
b0 = last.root
hit = conflicts.find_first_collision(cands.checker, b0)   # = cands.first_collision(b0)
assert hit == last.root_hit == tree[0].hit
print(f"root b_0 = {b0}, cost g = {cands.cost(b0, hit):.3f}, first collision c = {hit}")
print("first colliding motion of each pair under b_0 (-: none):")
for i in range(n):
    for j in range(i + 1, n):
        t = cands.checker.pair(i, b0[i], j, b0[j])
        print(f"  arms {i}-{j}: {'-' if t == collision.NO_HIT else t}")
save(plots.plot_conflict_3d(task, cands, b0, hit), "conflict.png")

# %% [markdown]
# The same conflict in the mesh world: the arms now (left) and at t̂ under b_0 (right), where the
# root's plans touch.

# %%
with render.Renderer(task.base_poses, task.target_eff_poses) as view:
    shots = [view.frame(cands.q0), view.frame(render.plan_states(cands, b0, hit.step))]
save(render.show_frames(shots, ["now", f"t̂ = {hit.step}: {plots.conflict_text(hit, tex=False)}"]),
     "conflict_render.png")

# %% [markdown]
# ## 3. Expanding the root: Rebranch and Repair
#
# The root collides, so it is expanded. For arm i of the conflict, κ_i = K_i ∪ {b_i}: its plan in
# the root joins its conflict set. **Rebranch(i, κ_i)** (Algorithm 2) makes one child per plan of
# P_i not in κ_i: the same joint plan with arm i's plan swapped. **Repair(i, j, κ_i)**
# (Algorithm 3) asks the dual-arm model, conditioned on the pair's observation (arm j seen from
# i's base, then i itself), for B new plans of arm i; they are appended to P_i and give B more
# children. Both are done for arm j too, and every child is collision-checked when it is made
# (`dgmap.planner.search.rebranch` and `repair`). The figure looks at the arm of the conflict
# whose child leads to the plan the search returns (section 4): its plans in the root's children
# against the other arm's root plan, grey its other single-arm samples (Rebranch), dashed the
# dual-arm model's new plans (Repair); the cheapest child of each kind is drawn thick.

# %%
# The arm to look at: the one whose child of the root leads to the returned plan (else i).
to_solution = plots.tree_path(tree, plots.tree_solution(tree, last.result.plan))
ego = plots.changed_arm(tree, to_solution[1]) if len(to_solution) > 1 else hit.i
ego = ego if ego in (hit.i, hit.j) else hit.i
other = hit.j if ego == hit.i else hit.i
with World(task) as world:
    world.set_history(state["history"])
    pair_obs = world.observe_pair(ego, other, planner.dual.config.layout)
print(f"paired observation of arm {ego} against arm {other}:", pair_obs.shape)
for arm in (ego, other):
    kids = plots.successors(tree, 0, arm)
    print(f"arm {arm}: kappa_{arm} = K_{arm} | {{b_{arm}}} = {sorted(K[arm] | {b0[arm]})}; "
          f"Rebranch children {len(kids['rebranch'])}, Repair children {len(kids['repair'])}")
kids = plots.successors(tree, 0, ego)
repaired = [tree[k].b[ego] for k in kids["repair"]]
print(f"the Repair plans of this expansion {cands.actions[ego][repaired].shape}, appended to P_{ego}: "
      f"{B + 1} plans before the search, {len(cands.actions[ego])} after it")
for kind in [kind for kind in ("rebranch", "repair") if kids[kind]]:
    k = min(kids[kind], key=lambda m: tree[m].cost)
    print(f"cheapest {kind} child #{k}: b = {tree[k].b}, g = {tree[k].cost:.3f}, "
          f"first collision {tree[k].hit}")
clear = {kind: np.mean([cands.checker.pair(ego, tree[k].b[ego], other, b0[other]) == collision.NO_HIT
                        for k in kids[kind]]) for kind in kids}
print(f"arm {ego}'s plans clear of arm {other}'s root plan: Rebranch {clear['rebranch']:.0%}, "
      f"Repair {clear['repair']:.0%}")
save(plots.plot_successors_3d(task, cands, tree, 0, ego), "successors.png")

# %% [markdown]
# ## 4. The search to its solution
#
# All children wait in the frontier, a min-heap on g. The search pops the cheapest node: a
# collision-free one is the solution; a colliding one is expanded as above (and t* becomes the
# earliest t̂ met). The tree below is every node the search made: its index (the order made),
# the arm and plan it changed, its cost and its first collision; blue edges are Rebranch, orange
# Repair, and the gold path leads from the root to the node returned. Per parent and kind only
# the cheapest leaves are drawn; the others are summed up in one line.

# %%
result = last.result
best = plots.tree_solution(tree, result.plan)
path = plots.tree_path(tree, best)
print(f"tree: {len(tree)} nodes; expanded {result.stats['expanded']}; reason {result.reason!r}; "
      f"returned node #{best}, b = {result.plan}, collision-free {result.collision_free}")
print(f"{'node':>5} {'parent':>6} {'made by':>9}  {'b':<16} {'g':>7}  first collision")
inner = {node.parent for node in tree}
for k, node in enumerate(tree):
    if k in inner or k in path:
        print(f"{k:>5} {node.parent:>6} {node.made_by:>9}  {str(node.b):<16} {node.cost:>7.3f}  {node.hit}")
fig = plots.plot_search_tree(tree, result.plan)
save(fig, "search_tree.png")

# %% [markdown]
# ## 5. Executing t*
#
# The search returns one plan per arm and t*. In Algorithm 1, t* is the earliest conflict met
# anywhere in the search; the kit executes the whole horizon when the returned plan is
# collision-free (`safe_steps` = T_p) and otherwise the t̂ steps before its first contact (a
# deviation from the paper, documented with the planner). The world executes those steps and the
# next call plans from where the arms are then. The black crosses are the states the world
# actually reached: they sit on the planned paths (zoomed per arm below the scene).

# %%
steps = state["record"].safe_steps
chosen = np.stack([cands.actions[i][b] for i, b in enumerate(result.plan)])   # (N, T_p, 6)
executed = episode.trajectory[step:step + steps + 1]                        # (<= t* + 1, N, 6)
planned = np.stack([cands.states[i][b] for i, b in enumerate(result.plan)]).swapaxes(0, 1)
print(f"Algorithm 1's t* = {result.stats['t_star']}; executed steps {steps} of T_p = {cands.horizon}"
      f"{'; arms ' + state['record'].held + ' held' if state['record'].held else ''}")
print("chosen plans:", chosen.shape, "-> executed actions", chosen[:, :steps].swapaxes(0, 1).shape)
print("world states over those steps:", executed.shape, "; largest difference from the plan's "
      f"states {np.abs(executed[1:] - planned[:len(executed) - 1]).max():.1e} rad")
save(plots.plot_execution_3d(task, cands, result.plan, steps, executed), "execution.png")

# %% [markdown]
# ## 6. The closed loop in Rerun
#
# The call above was one of many: plan, execute t* steps, observe, repeat until every arm is at its
# target. The recording holds every call (candidate EE paths, the chosen plan in the arm's colour,
# the root's first conflict as red markers) and the executed motion of the arms' capsules on the
# `step` timeline. Open it with `rerun walkthrough.rrd`.

# %%
print(f"{task.id}: success {episode.success}, collision {episode.collision}, {episode.steps} steps, "
      f"{len(episode.calls)} calls -> {rrd}")
print(f"{'step':>5} {'s':>6} {'free':>5} {'t*':>3} {'expanded':>8} {'repairs':>7}")
for c in episode.calls:
    mark = "  <- sections 1-5" if c.step == step else ""
    print(f"{c.step:>5} {c.seconds:>6.2f} {str(c.collision_free):>5} {c.safe_steps:>3} "
          f"{c.expanded:>8} {c.repairs:>7}{mark}")
