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
# # 02 · The two diffusion models
#
# epsilon_theta1 proposes each arm's next T_p = 16 delta-joint actions from its own two
# observation frames; epsilon_theta2 proposes ego-arm actions that resolve a conflict, conditioned
# on the paired frames of the ego and the conflicting arm (paper, section 3). Both are Diffusion
# Policy's 1-D conv UNet with FiLM conditioning, trained as DDPMs (K = 100, squared-cosine
# schedule, epsilon prediction) and sampled with DDIM in a few steps.
#
# 1. the data as the models see it: windows of 2 frames and 16 actions;
# 2. training both models (loss curves);
# 3. denoising one candidate, step by step (matplotlib and Rerun);
# 4. quality: the single-arm model alone reaching held-out targets in closed loop, and the
#    dual-arm model against the single-arm one on the same conflict states;
# 5. checkpoints;
# 6. the single-arm model's one-step student, which proposes the planner's candidates in one
#    network pass instead of four.

# %% tags=["parameters"]
profile = "smoke"          # smoke (seconds) | cpu (< 30 min per model on 2 cores) | paper (a GPU)
data_dir = "data/smoke"    # datasets from notebook 01 (made here if missing)
out_dir = "runs/smoke/02_train_models"
checkpoints_dir = ""       # "": the profile's (cpu, paper: checkpoints/; smoke: out_dir)
train_models = True        # False: load the shipped (fp16) checkpoints from checkpoints_dir instead
eval_tasks = None          # held-out single-arm tasks (None: the profile's; cpu: 200)
conflict_states = None     # dual-arm conflict states for the collision comparison (None: the profile's)
samples = None             # B: candidates per call (None: the profile's)
denoise_steps = None       # DDIM steps (None: the profile's)
seed = 0
manifest = None            # None: the profile's (cpu, paper: the kit's data_manifest.json); "": none

# %%
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import torch

from dgmap.data import collect, dataset
from dgmap import manifest as mf
from dgmap.io import checkout_relative
from dgmap.viz import plots, recording
from dgmap.planner import cost
from dgmap.experiments import benchmark, evaluation, profiles
from dgmap.models import train
from dgmap.models.windows import Windows

prof = profiles.get(profile)
record_in = prof.manifest(manifest)
eval_tasks = eval_tasks or prof.evaluation.eval_tasks
conflict_states = conflict_states or prof.evaluation.conflict_states
samples = samples or prof.evaluation.samples
denoise_steps = denoise_steps or prof.evaluation.denoise_steps
out = Path(out_dir)
out.mkdir(parents=True, exist_ok=True)
ckpt_dir = Path(checkpoints_dir) if checkpoints_dir else prof.trained_models(out_dir)
ckpt_dir.mkdir(parents=True, exist_ok=True)
# The fp16 copy (section 5) is the checkpoint the planners read; the fp32 weights training
# writes keep their own name, so neither overwrites the other.
fp16 = {m: benchmark.checkpoint_paths(ckpt_dir, profile)[m] for m in ("single", "dual")}
fp32 = {m: path.with_name(f"{path.stem}-fp32{path.suffix}") for m, path in fp16.items()}
data_paths = {kind: Path(data_dir) / kind / "dataset.zarr" for kind in ("single", "dual")}
if not all(p.exists() for p in data_paths.values()):
    collect.collect_all(prof.collect, data_dir, seed=seed, name=profile)
configs = {m: prof.train.config(m) for m in ("single", "dual")}
for m, c in configs.items():
    print(m, c)
print(prof.evaluation, "| manifest:", record_in)

# %% [markdown]
# ## 1. Windows
#
# A window starting at step t: frames o(t-1), o(t) (the first frame repeated at a stream's start)
# and actions a(t)..a(t+15), padded with zero deltas past the stream's end: an arm at its goal
# stays there. The goal-augmented layout adds q_goal - q to every frame (a quick prototype reached
# 0% of targets with the paper's 57 numbers alone and 95.5% with the goal added;
# docs/observations.md, "The goal-augmented layout").

# %%
for m, c in configs.items():
    w = Windows(dataset.load_dataset(data_paths[m]), c.model)
    idx = np.arange(3)
    print(f"{m}: {len(w)} windows; obs {w.obs(idx).shape} (2 frames x {c.model.frame_width}), "
          f"actions {w.actions(idx).shape}")

# %% [markdown]
# ## 2. Training

# %%
histories, policies = {}, {}
for m, c in configs.items():
    if train_models:
        histories[m] = train.train(data_paths[m], fp32[m], c)
    policies[m] = train.load_checkpoint(fp32[m] if train_models else fp16[m], model=m)
if histories:
    fig = plots.plot_training(histories)
    fig.savefig(out / "training.png", dpi=110)
    plt.show()
    for m, h in histories.items():
        print(f"{m}: {h['config']['steps']} steps in {h['seconds'] / 60:.1f} min; "
              f"last validation loss {h['val'][-1][1]:.4f}")

# %% [markdown]
# ## 3. Denoising one candidate
#
# From pure noise to a segment in 10 DDIM steps (trailing spacing: the first step is k = 99),
# for one held-out observation. The Rerun recording shows all B candidates as EE paths from the
# arm's state.

# %%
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

# %% [markdown]
# ## 4. Quality
#
# **Single-arm reaching.** The single-arm model alone drives one arm in the world, closed loop:
# at each call it samples B candidates, the cheapest by the appendix cost (action size + position
# and orientation residuals at the segment's end + a collision penalty) is executed in full, then
# it observes and samples again, for at most 400 steps. Tasks come from the test seed namespace.
# 8-arm success compounds per arm (0.90 over 8 arms needs about 0.987 per arm), so this has to be
# near-perfect.

# %%
reach = evaluation.evaluate_single_arm(policies["single"], eval_tasks, seed=seed, samples=samples,
                                    denoise_steps=denoise_steps)
reach1 = evaluation.evaluate_single_arm(policies["single"], eval_tasks, seed=seed, samples=1,
                                     denoise_steps=denoise_steps)
for name, r in (("best of %d" % samples, reach), ("one sample", reach1)):
    lo, hi = r["wilson95"]
    print(f"{name:12s}: success {r['success']:.3f} [{lo:.3f}, {hi:.3f}] over {r['tasks']} tasks; "
          f"median steps {r['median_steps']}; median final error {r['final_pos_error_median']:.4f} m, "
          f"{r['final_rot_error_median']:.4f} rad; collisions {r['collisions']}")

# %% [markdown]
# **Conflict resolution.** On the same dual-arm states where the expert's two arms came closest,
# the share of the ego arm's sampled segments that hit the other arm (which follows its
# demonstration meanwhile), from the single-arm model and from the dual-arm model.

# %%
picks = evaluation.conflict_states(conflict_states, seed=seed, progress=True)
rates = evaluation.collision_rates(policies["single"], policies["dual"], picks, samples=samples,
                                denoise_steps=denoise_steps, seed=seed)
print(f"collision rate with the other arm: single-arm model {rates['single']:.3f}, "
      f"dual-arm model {rates['dual']:.3f} ({rates['samples']} samples each)")

# %% [markdown]
# ## 5. Checkpoints (half precision, normalisers in full)
#
# The models trained here, beside their fp32 weights (`<model>_<profile>-fp32.safetensors`,
# not shipped).

# %%
for m in histories:
    path = train.save_checkpoint(fp16[m], policies[m], half=True, data_path=data_paths[m])
    size = path.stat().st_size / 1e6
    if record_in:
        mf.record(record_in, f"checkpoint-{m}-{profile}", "checkpoint", path, model=m, profile=profile,
                  config=policies[m].config.to_dict(), dataset=checkout_relative(data_paths[m]))
    print(f"{m}: {path} ({size:.1f} MB), from {fp32[m]}")

# %% [markdown]
# ## 6. The one-step student
#
# DDIM is a deterministic map from the chain's start noise to the actions. A student with the
# teacher's network and weights learns that map of the checkpoint just written: for training
# observations and fresh noise, the teacher's DDIM-4 actions are its target, and it gives them
# in one pass from the same noise (knowledge distillation; `dgmap.models.distil`). The planner's
# default draws its candidates from the student (`PlannerConfig.proposals`), so a call samples in
# a quarter of the passes. The dashed lines: the teacher's own DDIM-1 and DDIM-2 from the same
# noise, what fewer steps cost without a student.

# %%
from dgmap.models import distil

student_path = benchmark.checkpoint_paths(ckpt_dir, profile)["single-1step"]
student_fp32 = student_path.with_name(f"{student_path.stem}-fp32{student_path.suffix}")
if train_models:
    student_history = distil.distil(fp16["single"], data_paths["single"], student_fp32, prof.train.student)
    fig = plots.plot_distillation(student_history)
    fig.savefig(out / "student.png", dpi=110)
    plt.show()
    print(f"{student_history['config']['steps']} steps in {student_history['seconds'] / 60:.1f} min; "
          f"held-out distance to the teacher {student_history['val'][-1][1]:.4f} "
          f"(teacher's DDIM-2: {student_history['teacher_ddim']['2']:.4f})")
student = train.load_checkpoint(student_fp32 if train_models else student_path, model="single")
reach_student = evaluation.evaluate_single_arm(student, eval_tasks, seed=seed, samples=samples)
lo, hi = reach_student["wilson95"]
print(f"student, best of {samples}: success {reach_student['success']:.3f} [{lo:.3f}, {hi:.3f}] "
      f"over {reach_student['tasks']} tasks (the teacher's: {reach['success']:.3f})")
if train_models:
    path = train.save_checkpoint(student_path, student, half=True, data_path=data_paths["single"])
    history_path = Path(f"{path}.history.json")           # its history beside it (the teacher's path in it)
    history_path.write_text(Path(f"{student_fp32}.history.json").read_text())
    if record_in:
        mf.record(record_in, f"checkpoint-single-1step-{profile}", "checkpoint", path, model="single",
                  profile=profile, config=student.config.to_dict(),
                  dataset=checkout_relative(data_paths["single"]), teacher=checkout_relative(fp16["single"]))
        mf.record(record_in, f"checkpoint-single-1step-{profile}-history", "history", history_path)
    print(f"student: {path} ({path.stat().st_size / 1e6:.1f} MB)")
