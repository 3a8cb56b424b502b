"""Closed-loop use of a diffusion policy: candidate segments, their cost, and episodes.

The cost of a candidate segment (the paper's appendix, per arm)::

    g = ||dq(t)||                       magnitude of the segment's first action
      + d_pos(FK(q(t + T_p)), goal)     position residual at the END of the segment (metres)
      + d_rot(FK(q(t + T_p)), goal)     orientation residual there (radians)
      + 10 if the segment collides      (here: with the arm itself or the floor)

predicted by forward kinematics from the current state; the released code scored residuals at
the current state, which makes them the same for every candidate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from dgmap import collision, kinematics, ur5
from dgmap.env import World, WorldConfig
from dgmap.tasks import Task

COLLISION_PENALTY = 10.0


def segment_states(q0: np.ndarray, actions: np.ndarray, max_step: float) -> np.ndarray:
    """States after each action ``(..., T, 6)`` from ``q0`` ``(..., 6)``, with the world's clip
    and joint limits applied step by step."""
    steps = np.clip(actions, -max_step, max_step)
    out = np.empty_like(steps)
    q = np.broadcast_to(q0, steps[..., 0, :].shape).copy()
    for t in range(steps.shape[-2]):
        q = np.clip(q + steps[..., t, :], -ur5.JOINT_LIMITS, ur5.JOINT_LIMITS)
        out[..., t, :] = q
    return out


def unary_cost(states: np.ndarray, actions: np.ndarray, base_pose: np.ndarray,
               target: np.ndarray) -> np.ndarray:
    """The collision-free part of the cost ``(B,)`` of B segments of one arm (states and actions
    ``(B, T, 6)``): first action's size + position and orientation residuals at the end."""
    ee = kinematics.ee_pose(states[:, -1], base_pose)
    pos = np.linalg.norm(ee[:, :3] - target[:3], axis=-1)
    rot = kinematics.rotation_distance(ee[:, 3:], target[3:])
    return np.linalg.norm(actions[:, 0], axis=-1) + pos + rot


def single_arm_cost(states: np.ndarray, actions: np.ndarray, base_pose: np.ndarray,
                    target: np.ndarray) -> np.ndarray:
    """Cost ``(B,)`` of B candidate segments of one arm alone: the unary cost plus the penalty
    for segments that hit the arm itself or the floor."""
    solo = collision.solo_first_hit(collision.arm_segments(states, base_pose))[:, 0]
    return (unary_cost(states, actions, base_pose, target)
            + COLLISION_PENALTY * (solo != collision.NO_HIT))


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
            best = int(np.argmin(single_arm_cost(states, acts, task.base_poses[0],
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


def conflict_states(data, count: int, seed: int = 0):
    """Up to ``count`` states of dual-arm demonstrations where the two arms come closest:
    ``[(task, t, states)]`` with the demonstration's states ``(T + 1, 2, 6)``."""
    rng = np.random.default_rng(seed)
    sources = np.unique(data.meta["source"])
    picks = []
    for task, states in data.demonstrations(sources=sources[rng.permutation(len(sources))[:count]]):
        segs = collision.arm_segments(states, task.base_poses)
        gaps = np.array([collision.arm_distance(s[0], s[1]) for s in segs])
        t = int(np.argmin(gaps[:-1]))
        picks.append((task, max(t - 8, 1), states))
    return picks


def collision_rates(single, dual, picks, samples: int = 10, denoise_steps: int = 10, seed: int = 0,
                    world_config: WorldConfig = WorldConfig()) -> dict:
    """How often the ego arm's sampled segments hit the other arm, from the single-arm model
    (own frames) and from the dual-arm model (paired frames), on the same conflict states. The
    other arm follows its demonstration meanwhile."""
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
    from dgmap import tasks as tk
    from dgmap.stats import wilson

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
