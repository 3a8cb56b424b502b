"""One-step students of the diffusion models: proposals in one network pass. The planner draws
its candidates from the single-arm model's; a dual-arm student was measured and not adopted
(docs/models.md, "The one-step students").

DDIM with eta = 0 is a deterministic map from the chain's start noise to the actions. The
student learns that map of its teacher (knowledge distillation, Luhman & Luhman 2021): for
observations of the training windows and fresh noise, the teacher's DDIM-``teacher_steps``
actions are the target, and the student, the teacher's network and weights to start with, is
trained to give them in one pass from the same noise (mean squared error, normalised actions)::

    noise z ~ N(0, I)   --teacher: DDIM-4, 4 passes-->   a = teacher(z | o)
    noise z             --student: 1 pass at k = K-1-->  student(z | o)  ~  a

So the student keeps the teacher's diversity (different noise, different plans) at a quarter
of the passes: :func:`diversity` measures it on held-out observations, the spread of the B plans
from B noises against the teacher's from the same noises (a student that ignores its noise
scores 0; ``python -m dgmap.models.distil`` for the shipped pair). Its checkpoint is a model of
``prediction='sample'`` (:class:`dgmap.models.diffusion.ModelConfig`), loaded and sampled like
any other; its history holds the held-out distance to the teacher beside what DDIM-1 and
DDIM-2 of the teacher itself give (what fewer steps cost without distillation).
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch

from dgmap.data import dataset as ds
from dgmap.io import checkout_relative
from dgmap.models.diffusion import DiffusionPolicy
from dgmap.models.train import (WindowDraws, device, ema_of, load_checkpoint, save_checkpoint,
                                update, window_observations)
from dgmap.models.windows import Windows, split_streams


@dataclass(frozen=True)
class DistilConfig:
    """One distillation run."""

    teacher_steps: int = 4
    """DDIM steps of the teacher's targets: the planner's default (PlannerConfig.denoise_steps)."""
    pairs: int = 100_000
    """(observation, noise, teacher's actions) training pairs, made once before training."""
    steps: int = 2000
    batch_size: int = 256
    lr: float = 2e-4
    weight_decay: float = 1e-6
    warmup_steps: int = 100
    ema_decay: float = 0.999
    ema_power: float | None = 0.75
    val_pairs: int = 2048
    """Held-out pairs (from the validation demonstrations) for the distance to the teacher."""
    val_every: int = 250
    val_fraction: float = 0.05
    """The teacher's split of demonstrations (TrainConfig.val_fraction), so held-out stays held out."""
    seed: int = 0
    chunk: int = 2048
    """Rows per teacher call while making the pairs."""
    focus: float = 1.0
    """Sampling weight of the windows just after a lead-in (TrainConfig.focus, drawn by the
    training's :class:`dgmap.models.train.WindowDraws`): the dual-arm model's pairs where Repair
    calls it, as its training drew its batches."""
    focus_span: int = 16

    def __post_init__(self):
        for name in ("teacher_steps", "pairs", "steps", "batch_size", "val_pairs", "val_every", "chunk"):
            if getattr(self, name) < 1:
                raise ValueError(f"DistilConfig.{name} must be at least 1, got {getattr(self, name)}")

    def to_dict(self) -> dict:
        return asdict(self)


@torch.no_grad()
def teacher_pairs(teacher: DiffusionPolicy, windows: Windows, count: int, config: DistilConfig,
                  seed: int, progress: bool = False) -> dict[str, torch.Tensor]:
    """``count`` pairs from windows drawn as training draws them (:class:`WindowDraws`, with
    ``config``'s focus; ``seed``'s generators): ``obs`` ``(count, cond_dim)`` (the kit's
    observations), ``noise`` ``(count, T_p, 6)`` and ``target`` ``(count, T_p, 6)``, the teacher's
    DDIM-``config.teacher_steps`` actions from that noise, normalised to [-1, 1]."""
    idx = WindowDraws(windows, replace(config, batch_size=count, seed=seed)).next()
    g = torch.Generator().manual_seed(seed)
    steps, chunk = config.teacher_steps, config.chunk
    dev = teacher.max_joint_step.device
    out = {"obs": [], "noise": [], "target": []}
    shape = (teacher.config.horizon, teacher.config.action_dim)
    starts = range(0, count, chunk)
    if progress:
        from tqdm import tqdm

        starts = tqdm(starts, desc=f"teacher DDIM-{steps} targets", unit="chunk")
    for a in starts:
        obs = torch.from_numpy(window_observations(windows, idx[a:a + chunk])).to(dev)
        noise = torch.randn((len(obs), *shape), generator=g).to(dev)
        actions = teacher.sample(obs, "ddim", steps, noise=noise)
        out["obs"].append(obs)
        out["noise"].append(noise)
        out["target"].append(actions / teacher.max_joint_step)
    return {k: torch.cat(v) for k, v in out.items()}


@torch.no_grad()
def distance(policy: DiffusionPolicy, pairs: dict[str, torch.Tensor], steps: int | None = None) -> float:
    """Mean squared distance (normalised actions) of ``policy``'s actions from the pairs' noise
    to their targets: a one-step student's (``steps`` None), or a diffusion model's own
    DDIM-``steps``."""
    actions = policy.sample(pairs["obs"], "ddim", steps or 1, noise=pairs["noise"])
    return float(torch.mean((actions / policy.max_joint_step - pairs["target"]) ** 2))


def distil(teacher_path: str | Path, data_path: str | Path, out: str | Path,
           config: DistilConfig = DistilConfig(), progress: bool = True) -> dict:
    """A one-step student of the checkpoint ``teacher_path`` (either model) on the windows of the
    dataset it was trained on (``data_path``); writes ``out`` (.safetensors) and
    ``out``.history.json; returns the history (losses; held-out distances to the teacher of the
    student during training and of the teacher's own DDIM-1 and DDIM-2)."""
    from diffusers.optimization import get_cosine_schedule_with_warmup

    torch.manual_seed(config.seed)
    dev = device()
    teacher = load_checkpoint(teacher_path, map_location=dev)
    if teacher.config.prediction != "epsilon":
        raise ValueError(f"{teacher_path}: already a one-step student; distil a diffusion model")
    data = ds.load_dataset(data_path, require=("obs", "action", "expert"))
    train_streams, val_streams = split_streams(data, config.val_fraction, config.seed)
    windows = Windows(data, teacher.config, train_streams)
    pairs = teacher_pairs(teacher, windows, config.pairs, config, config.seed, progress)
    val = None
    if len(val_streams):
        val = teacher_pairs(teacher, Windows(data, teacher.config, val_streams), config.val_pairs,
                            config, config.seed + 1)
    history = {"config": config.to_dict(), "teacher": checkout_relative(teacher_path), "loss": [], "val": []}
    if val is not None:
        history["teacher_ddim"] = {str(s): distance(teacher, val, s) for s in (1, 2)}
    model = teacher.config.model
    student = DiffusionPolicy(replace(teacher.config, prediction="sample"),
                              float(teacher.max_joint_step)).to(dev)
    student.load_state_dict(teacher.state_dict())
    del teacher
    if val is not None:
        history["val"].append((0, distance(student, val)))
    ema = ema_of(student, config.ema_decay, config.ema_power)
    opt = torch.optim.AdamW(student.net.parameters(), lr=config.lr, weight_decay=config.weight_decay,
                            fused=True)
    sched = get_cosine_schedule_with_warmup(opt, config.warmup_steps, config.steps)
    rng = np.random.default_rng(config.seed)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=config.steps, desc=f"distil {model}", unit="step")
    t0 = time.perf_counter()
    student.train()
    for step in range(config.steps):
        idx = torch.from_numpy(rng.integers(0, config.pairs, config.batch_size))
        cond = student.normalise_obs(pairs["obs"][idx])
        got = student.one_step(pairs["noise"][idx], cond, engine="eager")
        loss = torch.nn.functional.mse_loss(got, pairs["target"][idx])
        history["loss"].append(update(loss, opt, sched, ema, student))
        if val is not None and ((step + 1) % config.val_every == 0 or step + 1 == config.steps):
            history["val"].append((step + 1, distance(ema.module.eval(), val)))
        if bar is not None:
            bar.update(1)
            if step % 20 == 0:
                bar.set_postfix(loss=f"{np.mean(history['loss'][-50:]):.4f}")
    if bar is not None:
        bar.close()
    history["seconds"] = time.perf_counter() - t0
    save_checkpoint(out, ema.module.eval(), data_path=data_path,
                    extra={"distil": config.to_dict(), "teacher": checkout_relative(teacher_path)})
    Path(f"{out}.history.json").write_text(json.dumps(history))
    return history


# -- diversity ----------------------------------------------------------------------------------

KEEPS_DIVERSITY = 0.5
"""A student keeps its teacher's diversity when the spread of its B plans is at least this share
of the teacher's from the same noises (:attr:`Diversity.keeps_diversity`): one that has learnt
the teacher's mean plan instead of its map from the noise comes out near 0."""


@torch.no_grad()
def heldout_observations(policy: DiffusionPolicy, tasks: int = 16, calls: int = 4, execute: int = 8,
                         steps: int = 4, seed: int = 0) -> torch.Tensor:
    """Observations ``(M, cond_dim)`` in ``policy``'s layout that no training saw: ``tasks``
    single-arm reaching tasks of the 'test' split (a seed namespace apart from the training data,
    as :func:`dgmap.experiments.evaluation.evaluate_single_arm`'s), each driven by one
    DDIM-``steps`` sample of ``policy`` per call, ``execute`` steps of it, for up to ``calls``
    calls; the observation before every call. M is at most ``tasks * calls`` (an episode that
    reaches its target or collides sooner gives fewer); the first of each task has no motion in
    its history, the others a real one."""
    from dgmap.world import tasks as tk
    from dgmap.world.env import World

    g = torch.Generator().manual_seed(seed)
    dev = policy.max_joint_step.device
    out = []
    for task in tk.generate_tasks(1, "easy", tasks, seed=seed, split="test"):
        with World(task) as world:
            for _ in range(calls):
                obs = torch.as_tensor(world.observe(policy.config.layout), dtype=torch.float32)
                out.append(obs)
                acts = policy.sample(obs.to(dev), "ddim", steps, generator=g).double().cpu().numpy()
                roll = world.rollout(acts[0, :execute, None, :])            # (execute, 1, 6)
                if roll.success or roll.collision is not None:
                    break
    return torch.cat(out)


def plan_spread(actions: torch.Tensor) -> torch.Tensor:
    """Mean pairwise distance of the B plans of each observation: ``actions`` ``(M, B, T_p, 6)``
    radians -> ``(M,)`` radians. A pair's distance is the joint-space (L2 over the 6 joints)
    distance of the states its two plans lead to from the same start (the actions summed),
    averaged over the T_p steps; the B (B - 1) / 2 pairs are then averaged."""
    if actions.ndim != 4 or actions.shape[1] < 2:
        raise ValueError(f"plan_spread needs (M, B, T_p, 6) actions with B >= 2, got {tuple(actions.shape)}")
    paths = actions.double().cumsum(2)
    b = actions.shape[1]
    i, j = torch.triu_indices(b, b, 1)
    return torch.linalg.vector_norm(paths[:, i] - paths[:, j], dim=-1).mean((1, 2))


@dataclass(frozen=True)
class Diversity:
    """The spread of B plans per observation (:func:`plan_spread`), averaged over observations."""

    student: float
    """Radians: the student's B plans from B noises."""
    teacher: float
    """Radians: the teacher's DDIM plans from the same noises."""
    to_teacher: float
    """Radians: each student plan from the teacher's from the same noise (the states' joint-space
    distance averaged over the T_p steps, then over plans): below ``teacher`` when the student
    follows the teacher's map from the noise rather than one plan for any noise."""
    observations: int
    samples: int
    """B."""

    @property
    def ratio(self) -> float:
        """The student's spread over the teacher's (nan when the teacher's is 0)."""
        return self.student / self.teacher if self.teacher > 0 else float("nan")

    @property
    def keeps_diversity(self) -> bool:
        """The ratio is at least :data:`KEEPS_DIVERSITY` (False for nan)."""
        return self.ratio >= KEEPS_DIVERSITY


@torch.no_grad()
def diversity(student: DiffusionPolicy, teacher: DiffusionPolicy, obs: torch.Tensor, samples: int = 5,
              teacher_steps: int = 4, seed: int = 0) -> Diversity:
    """How different the ``samples`` plans of ``student`` are for each observation of ``obs``
    ``(M, cond_dim)`` (as Rebranch gets them: one row per candidate, each its own noise), against
    ``teacher``'s DDIM-``teacher_steps`` plans from the same noises (``seed``'s). ``student`` is
    sampled as the planner samples it (one pass for a one-step student; a diffusion model given
    as student runs DDIM-1)."""
    if samples < 2:
        raise ValueError(f"diversity needs at least 2 samples per observation, got {samples}")
    dev = teacher.max_joint_step.device
    rows = obs.to(dev).repeat_interleave(samples, 0)
    shape = (len(rows), teacher.config.horizon, teacher.config.action_dim)
    noise = torch.randn(shape, generator=torch.Generator().manual_seed(seed)).to(dev)
    per_obs = (len(obs), samples, *shape[1:])
    mine = student.sample(rows, "ddim", 1, noise=noise).view(per_obs).double()
    theirs = teacher.sample(rows, "ddim", teacher_steps, noise=noise).view(per_obs).double()
    apart = torch.linalg.vector_norm(mine.cumsum(2) - theirs.cumsum(2), dim=-1).mean()
    return Diversity(float(plan_spread(mine).mean()), float(plan_spread(theirs).mean()), float(apart),
                     len(obs), samples)


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(
        description="The one-step student's diversity: the mean pairwise distance of its B plans "
                    "against its teacher's from the same noises, on held-out observations.")
    parser.add_argument("--student", default="checkpoints/single-1step_cpu.safetensors")
    parser.add_argument("--teacher", default="checkpoints/single_cpu.safetensors")
    parser.add_argument("--tasks", type=int, default=64)
    parser.add_argument("--calls", type=int, default=4)
    parser.add_argument("--samples", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    teacher = load_checkpoint(args.teacher).eval()
    student = load_checkpoint(args.student).eval()
    obs = heldout_observations(teacher, args.tasks, args.calls, seed=args.seed)
    d = diversity(student, teacher, obs, args.samples, seed=args.seed)
    print(f"{d.observations} held-out observations ({args.tasks} test-split reaching tasks), "
          f"B = {d.samples}: mean pairwise distance of the plans {d.student:.4f} rad (student) "
          f"against {d.teacher:.4f} rad (teacher, DDIM-4, the same noises): ratio {d.ratio:.3f}, "
          f"keeps its diversity (>= {KEEPS_DIVERSITY}): {d.keeps_diversity}; a student plan from the "
          f"teacher's from the same noise: {d.to_teacher:.4f} rad")

