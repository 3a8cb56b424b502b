"""Builds notebooks/*.ipynb from the cell texts below: `python tools/build_notebooks.py`."""

from pathlib import Path

from build_notebooks_planner import NB03, NB04, NB05, NB06
from nb import write

ROOT = Path(__file__).resolve().parents[1] / "notebooks"

NB01 = [
    ("md", """
# 01 · Expert demonstrations

DG-MAP's two diffusion models learn by imitation: the single-arm model from single-arm BiRRT
plans, the dual-arm model from dual-arm BiRRT plans in shared workspaces (paper, section 3; the
setup of Ha et al. 2020). This notebook walks through how one demonstration is made, then
collects the datasets of the chosen profile and looks at them:

1. a task: bases, start, goal, difficulty;
2. the expert: BiRRT (RRT-Connect) in the joint space of all arms of the task;
3. from path to demonstration: actions at the world's step bound, replayed in the world;
4. collection: many demonstrations in parallel, deterministic and resumable;
5. what was collected: lengths, planning time, expert success, joint coverage;
6. a Rerun recording of a few demonstrations.
"""),
    ("params", """
profile = "smoke"          # smoke (seconds) | cpu (minutes on 2 cores) | paper (a Ray cluster)
data_dir = "data/smoke"    # the datasets go to data_dir/<kind> (data/ is not in git)
out_dir = "runs/smoke/01_collect_data"  # figures and recordings of this run
seed = 0
workers = None             # None: the profile's
manifest = ""              # e.g. "data_manifest.json" to record the datasets (make does for cpu)
"""),
    ("code", """
import time
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from dgmap.data import collect, dataset, expert
from dgmap.viz import plots, recording
from dgmap.experiments import profiles
from dgmap.world import tasks
from dgmap.world.env import World

out = Path(out_dir)
out.mkdir(parents=True, exist_ok=True)
print(profile, profiles.collect(profile))
"""),
    ("md", """
## 1. A task

A dual-arm task drawn as the collector draws them: two bases whose workspaces overlap
(difficulty at least 0.35, Ha et al.'s measure: the share of one arm's reachable grid that
another arm reaches too), a collision-free start and goal per arm (position-only IK seeded at
home), and each arm's target EE pose = FK of its goal.
"""),
    ("code", """
task = tasks.generate_task(2, (0.35, 1.0), np.random.default_rng(seed), "walkthrough")
plots.plot_layout(task)
plt.show()
print("difficulty", round(task.difficulty, 3))
print("start (rad)", task.start_config.round(2))
print("goal  (rad)", task.goal_config.round(2))
"""),
    ("md", """
## 2. The expert: BiRRT in the joint space of both arms

RRT-Connect over the 12 joints: a straight edge is tried first; otherwise two trees grow from
start and goal, each extension checked at the world's action bound (0.02 rad on every joint)
in one call of the compiled capsule checker, then random shortcuts smooth the path. The cap is
an iteration count, so data never depends on how busy the machine is.
"""),
    ("code", """
space = expert.JointSpace(task.base_poses)
plan = expert.birrt(task.start_config, task.goal_config, space, np.random.default_rng(seed))
print("found:", plan.ok, "| waypoints:", None if plan.path is None else plan.path.shape)
print(plan.stats)
"""),
    ("md", """
## 3. From path to demonstration

The path becomes delta-joint actions that pass through exactly the states the planner checked.
The world replays them; only a replay that ends at the targets with no collision is kept, and
the label recorded is the delta the world actually executed.
"""),
    ("code", """
actions = expert.path_to_actions(plan.path, space.config.resolution)
with World(task) as world:
    roll = world.rollout(actions)
print(f"{len(actions)} actions; success={roll.success}; collision={roll.collision}")
print("largest executed delta (rad):", float(np.abs(roll.executed).max()))
print("reward per arm, last step:", roll.reward[-1])
"""),
    ("md", """
## 4. Collecting the datasets

`collect_all` runs the three kinds of the profile: `single` (with recovery episodes that start
off the expert's path), `dual` (preferring tasks where the arms' own single-arm plans collide)
and `multi` (3-4 arms, for the extended-data baseline). Work is cut into shards of slots; every
slot draws from its own seed, so the data are the same for any worker count or backend; shards
are written as they finish, and rerunning this cell resumes. The same from a shell:
`dgmap collect --kind dual --episodes 3000 --workers 2 --out data/cpu/dual`.
"""),
    ("code", """
result = collect.collect_all(profiles.collect(profile), data_dir, seed=seed, workers=workers, manifest=manifest or None, name=profile)
for kind, r in result.items():
    print(f"{kind:6s} {r['episodes']:7d} demonstrations in {r['seconds']:7.1f} s -> {r['path']}")
"""),
    ("md", "## 5. What was collected"),
    ("code", """
folders = {kind: Path(data_dir) / kind for kind in collect.KINDS}
for kind, s in plots.collection_summary(folders).items():
    print(kind, s)
fig = plots.plot_collection(folders)
fig.savefig(out / "collection.png", dpi=110)
plt.show()
"""),
    ("code", """
# One stream per arm: the layout every consumer reads (dgmap/dataset.py has the table).
dual = dataset.load_dataset(folders["dual"] / "dataset.zarr")
for key, value in dual.data.items():
    print(f"data/{key:18s} {value.shape} {value.dtype}")
print("streams:", dual.n_streams, "steps:", dual.n_steps)
"""),
    ("md", """
## 6. A Rerun recording

A few dual-arm demonstrations, arms as the very capsules the checker tests, EE paths and
targets on a `step` timeline. Open it with `rerun <file>` (the viewer comes with rerun-sdk:
`.venv/bin/rerun runs/smoke/01_collect_data/demos.rrd`).
"""),
    ("code", """
episodes = list(dual.demonstrations(limit=3))
rrd = recording.save_episodes(out / "demos.rrd", episodes)
print("recording:", rrd, f"({rrd.stat().st_size / 1e3:.0f} kB)")
"""),
]

NB02 = [
    ("md", """
# 02 · The two diffusion models

epsilon_theta1 proposes each arm's next T_p = 16 delta-joint actions from its own two
observation frames; epsilon_theta2 proposes ego-arm actions that resolve a conflict, conditioned
on the paired frames of the ego and the conflicting arm (paper, section 3). Both are Diffusion
Policy's 1-D conv UNet with FiLM conditioning, trained as DDPMs (K = 100, squared-cosine
schedule, epsilon prediction) and sampled with DDIM in a few steps.

1. the data as the models see it: windows of 2 frames and 16 actions;
2. training both models (loss curves);
3. denoising one candidate, step by step (matplotlib and Rerun);
4. quality: the single-arm model alone reaching held-out targets in closed loop, and the
   dual-arm model against the single-arm one on the same conflict states;
5. checkpoints.
"""),
    ("params", """
profile = "smoke"          # smoke (seconds) | cpu (< 30 min per model on 2 cores) | paper (a GPU)
data_dir = "data/smoke"    # datasets from notebook 01 (made here if missing)
out_dir = "runs/smoke/02_train_models"
checkpoints_dir = ""       # where the trained checkpoints go ("" = out_dir); make uses checkpoints/
train_models = True        # False: load the checkpoints from checkpoints_dir instead
eval_tasks = 4             # held-out single-arm tasks (the cpu run uses 200)
conflict_states = 4        # dual-arm conflict states for the collision comparison
samples = 10               # B: candidates per call
denoise_steps = 10         # DDIM steps
seed = 0
manifest = ""              # e.g. "data_manifest.json" to record the checkpoints
"""),
    ("code", """
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import torch

from dgmap.data import collect, dataset
from dgmap import manifest as mf
from dgmap.viz import plots, recording
from dgmap.planner import cost
from dgmap.experiments import evaluation, profiles
from dgmap.models import train
from dgmap.models.windows import Windows

out = Path(out_dir)
out.mkdir(parents=True, exist_ok=True)
ckpt_dir = Path(checkpoints_dir or out_dir)
ckpt_dir.mkdir(parents=True, exist_ok=True)
data_paths = {kind: Path(data_dir) / kind / "dataset.zarr" for kind in ("single", "dual")}
if not all(p.exists() for p in data_paths.values()):
    collect.collect_all(profiles.collect(profile), data_dir, seed=seed, name=profile)
configs = {m: profiles.train(profile, m) for m in ("single", "dual")}
for m, c in configs.items():
    print(m, c)
"""),
    ("md", """
## 1. Windows

A window starting at step t: frames o(t-1), o(t) (the first frame repeated at a stream's start)
and actions a(t)..a(t+15), padded with zero deltas past the stream's end: an arm at its goal
stays there. The goal-augmented layout adds q_goal - q to every frame (a quick prototype reached
0% of targets with the paper's 57 numbers alone and 95.5% with the goal added; DESIGN.md
section 8).
"""),
    ("code", """
for m, c in configs.items():
    w = Windows(dataset.load_dataset(data_paths[m]), c.model)
    idx = np.arange(3)
    print(f"{m}: {len(w)} windows; obs {w.obs(idx).shape} (2 frames x {c.model.frame_width}), "
          f"actions {w.actions(idx).shape}")
"""),
    ("md", "## 2. Training"),
    ("code", """
histories, policies = {}, {}
for m, c in configs.items():
    path = ckpt_dir / f"{m}_{profile}.safetensors"
    if train_models:
        histories[m] = train.train(data_paths[m], path, c)
    policies[m] = train.load_checkpoint(path, model=m)
if histories:
    fig = plots.plot_training(histories)
    fig.savefig(out / "training.png", dpi=110)
    plt.show()
    for m, h in histories.items():
        print(f"{m}: {h['config']['steps']} steps in {h['seconds'] / 60:.1f} min; "
              f"last validation loss {h['val'][-1][1]:.4f}")
"""),
    ("md", """
## 3. Denoising one candidate

From pure noise to a segment in 10 DDIM steps (trailing spacing: the first step is k = 99),
for one held-out observation. The Rerun recording shows all B candidates as EE paths from the
arm's state.
"""),
    ("code", """
from dgmap.world import tasks
from dgmap.world.env import World

task = next(tasks.generate_tasks(1, "easy", 1, seed=seed, split="test"))
policy = policies["single"]
with World(task) as world:
    obs = torch.as_tensor(world.observe(policy.config.layout), dtype=torch.float32)
    trace = []
    cands = policy.sample(obs.expand(samples, -1), steps=denoise_steps, trace=trace,
                          generator=torch.Generator().manual_seed(seed)).double().numpy()
    fig = plots.plot_denoising(trace, joint=0)
    fig.savefig(out / "denoising.png", dpi=110)
    plt.show()
    states = cost.segment_states(world.q[0], cands, world.config.max_joint_step)
    from dgmap.world import kinematics
    ee_paths = kinematics.ee_pose(states, task.base_poses[0])[..., :3]
    best = int(np.argmin(cost.single_arm_cost(world.q[0], states, cands, task.base_poses[0], task.target_eff_poses[0])))
    traj = np.concatenate([world.q[None], states[best][:, None]])
rrd = recording.save_episode(out / "candidates.rrd", task, traj, extra_paths={"candidates": ee_paths})
print("cheapest candidate:", best, "| recording:", rrd)
"""),
    ("md", """
## 4. Quality

**Single-arm reaching.** The single-arm model alone drives one arm in the world, closed loop:
at each call it samples B candidates, the cheapest by the appendix cost (action size + position
and orientation residuals at the segment's end + a collision penalty) is executed in full, then
it observes and samples again, for at most 400 steps. Tasks come from the test seed namespace.
8-arm success compounds per arm (0.90 over 8 arms needs about 0.987 per arm), so this has to be
near-perfect.
"""),
    ("code", """
reach = evaluation.evaluate_single_arm(policies["single"], eval_tasks, seed=seed, samples=samples,
                                    denoise_steps=denoise_steps)
reach1 = evaluation.evaluate_single_arm(policies["single"], eval_tasks, seed=seed, samples=1,
                                     denoise_steps=denoise_steps)
for name, r in (("best of %d" % samples, reach), ("one sample", reach1)):
    lo, hi = r["wilson95"]
    print(f"{name:12s}: success {r['success']:.3f} [{lo:.3f}, {hi:.3f}] over {r['tasks']} tasks; "
          f"median steps {r['median_steps']}; median final error {r['final_pos_error_median']:.4f} m, "
          f"{r['final_rot_error_median']:.4f} rad; collisions {r['collisions']}")
"""),
    ("md", """
**Conflict resolution.** On the same dual-arm states where the expert's two arms came closest,
the share of the ego arm's sampled segments that hit the other arm (which follows its
demonstration meanwhile), from the single-arm model and from the dual-arm model.
"""),
    ("code", """
picks = evaluation.conflict_states(dataset.load_dataset(data_paths["dual"]), conflict_states, seed=seed)
rates = evaluation.collision_rates(policies["single"], policies["dual"], picks, samples=samples,
                                denoise_steps=denoise_steps, seed=seed)
print(f"collision rate with the other arm: single-arm model {rates['single']:.3f}, "
      f"dual-arm model {rates['dual']:.3f} ({rates['samples']} samples each)")
"""),
    ("md", "## 5. Checkpoints (half precision, normalisers in full)"),
    ("code", """
for m, p in policies.items():
    path = train.save_checkpoint(ckpt_dir / f"{m}_{profile}.safetensors", p, half=True,
                                 data_path=data_paths[m])
    size = path.stat().st_size / 1e6
    if manifest:
        mf.record(manifest, f"checkpoint-{m}-{profile}", "checkpoint", path, model=m, profile=profile,
                  config=p.config.to_dict(), dataset=str(data_paths[m]))
    print(f"{m}: {path} ({size:.1f} MB)")
"""),
]

if __name__ == "__main__":
    books = {"01_collect_data": NB01, "02_train_models": NB02, "03_planner_walkthrough": NB03,
             "04_benchmark": NB04, "05_ablations": NB05, "06_tables": NB06}
    for name, cells in books.items():
        write(ROOT / f"{name}.ipynb", cells)
        print("wrote", ROOT / f"{name}.ipynb")
