"""Closed-loop use of a diffusion policy on its own: single-arm episodes, held-out reaching, and
how often sampled segments hit the other arm on conflict states (the models' figures).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from dgmap.planner.cost import segment_states, single_arm_cost
from dgmap.world import collision, kinematics, ur5
from dgmap.world.env import World, WorldConfig
from dgmap.world.tasks import Task


@dataclass
class EpisodeResult:
    success: bool
    steps: int
    collision: collision.Collision | None
    final_pos_error: float
    final_rot_error: float
    calls: int
    trajectory: np.ndarray


def single_arm_episode(policy, task: Task, samples: int = 10, sampler: str = "ddim",
                       denoise_steps: int = 10, execute: int = 16, seed: int = 0,
                       world_config: WorldConfig = WorldConfig()) -> EpisodeResult:
    """One arm driven by the policy alone: at each call sample ``samples`` segments, keep the
    cheapest, execute its first ``execute`` actions; until success, collision or 400 steps."""
    if task.n_arms != 1:
        raise ValueError(f"single_arm_episode needs a one-arm task, got {task.n_arms} arms")
    g = torch.Generator().manual_seed(seed)
    layout = policy.config.layout
    calls = 0
    with World(task, world_config) as world:
        while True:
            obs = torch.as_tensor(world.observe(layout), dtype=torch.float32)
            acts = policy.sample(obs.expand(samples, -1), sampler=sampler, steps=denoise_steps,
                                 generator=g).double().numpy()
            calls += 1
            states = segment_states(world.q[0], acts, world_config.max_joint_step)
            best = int(np.argmin(single_arm_cost(world.q[0], states, acts, task.base_poses[0],
                                                 task.target_eff_poses[0])))
            roll = world.rollout(acts[best, :execute, None, :])
            done = roll.success or roll.collision is not None or world.steps >= world_config.max_steps
            if done:
                break
        ee = kinematics.ee_pose(world.q[0], task.base_poses[0])
        return EpisodeResult(
            roll.success, world.steps, roll.collision,
            float(np.linalg.norm(ee[:3] - task.target_eff_poses[0, :3])),
            float(kinematics.rotation_distance(ee[3:], task.target_eff_poses[0, 3:])),
            calls, world.trajectory)


def conflict_states(count: int, seed: int = 0, progress: bool = False):
    """``count`` held-out dual-arm conflict states, ``[(task, t, states)]``: from held-out
    give_way episodes (:func:`dgmap.data.collect.conflict_demonstrations`), ``t`` is the step
    where the expert takes over, a few steps before the arms' own single-arm plans would
    collide (at least 1, so that the two-frame history is a real one), and ``states``
    ``(T + 1, 2, 6)`` the episode's states: arm 0 the ego, arm 1 the other, which keeps to its
    own single-arm plan throughout (as a fixed plan does in Repair)."""
    from dgmap.data.collect import conflict_demonstrations

    return [(task, max(n_lead, 1), states)
            for task, states, n_lead in conflict_demonstrations(count, seed, progress=progress)]


def collision_rates(single, dual, picks, samples: int = 10, denoise_steps: int = 10, seed: int = 0,
                    world_config: WorldConfig = WorldConfig()) -> dict:
    """How often the ego arm's sampled segments hit the other arm, from the single-arm model
    (own frames) and from the dual-arm model (paired frames), on the same conflict states. The
    other arm follows its demonstration meanwhile (on :func:`conflict_states`, its own plan)."""
    g = torch.Generator().manual_seed(seed)
    hits = {"single": 0, "dual": 0}
    total = 0
    for task, t, states in picks:
        with World(task, world_config) as world:
            world.reset(states[t - 1])
            world.rollout((states[t] - states[t - 1])[None])  # one step: a real 2-frame history
            horizon = min(single.config.horizon, len(states) - 1 - t)
            if horizon < 1:
                continue
            other = states[t + 1:t + 1 + horizon, 1]
            for name, policy in (("single", single), ("dual", dual)):
                if name == "single":
                    obs = world.observe(policy.config.layout)[0]
                else:
                    obs = world.observe_pair(0, 1, policy.config.layout)
                obs = torch.as_tensor(obs, dtype=torch.float32).expand(samples, -1)
                acts = policy.sample(obs, steps=denoise_steps, generator=g).double().numpy()
                ego = segment_states(world.q[0], acts[:, :horizon], world_config.max_joint_step)
                ego = np.concatenate([np.broadcast_to(world.q[0], (samples, 1, 6)), ego], 1)
                table = collision.pair_table(ego, task.base_poses[0],
                                             np.concatenate([world.q[1:2], other])[None],
                                             task.base_poses[1])
                hits[name] += int((table[:, 0] != collision.NO_HIT).sum())
            total += samples
    return {name: h / max(total, 1) for name, h in hits.items()} | {"samples": total}


def evaluate_single_arm(policy, count: int, seed: int = 0, samples: int = 10, execute: int = 16,
                        denoise_steps: int = 10, progress: bool = True) -> dict:
    """Closed-loop single-arm reaching on ``count`` held-out tasks (split 'test', a seed
    namespace apart from the training data): success rate with its Wilson interval, median
    steps, final errors."""
    from dgmap.world import tasks as tk
    from dgmap.experiments.stats import wilson

    made = tk.generate_tasks(1, "easy", count, seed=seed, split="test")
    if progress:
        from tqdm import tqdm

        made = tqdm(made, total=count, desc=f"single-arm reaches, best of {samples}")
    results = [single_arm_episode(policy, t, samples=samples, execute=execute,
                                  denoise_steps=denoise_steps, seed=seed + k)
               for k, t in enumerate(made)]
    wins = sum(r.success for r in results)
    return {
        "tasks": count, "samples": samples, "execute": execute, "success": wins / count,
        "wilson95": wilson(wins, count), "collisions": sum(r.collision is not None for r in results),
        "median_steps": float(np.median([r.steps for r in results if r.success])) if wins else None,
        "final_pos_error_median": float(np.median([r.final_pos_error for r in results])),
        "final_rot_error_median": float(np.median([r.final_rot_error for r in results])),
        "results": results,
    }
