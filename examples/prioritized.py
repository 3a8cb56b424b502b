"""A planner of one's own on the kit's benchmark: prioritized planning with the kit's BiRRT.

    dgmap benchmark --tasks DIR --planner examples/prioritized.py:Prioritized --out runs/prio

A classical multi-agent baseline that none of the paper's tables has. The arms plan one after
another in a fixed order (arm 0 first); each plans alone, with the kit's BiRRT in its own joint
space, around what the arms before it will sweep: every state of their committed paths is an
obstacle for all of its path (a swept volume, so the arms may run their paths at the same time,
each at its own pace). An arm also keeps clear of where the arms after it start and end, so that
they can still leave and arrive. One call plans the whole team, executed open loop; an arm that
finds no path fails the episode (the record says so).

It uses only what ``dgmap.planner.protocol`` gives a planner: the world's public state
(``q``, ``base_poses``, ``goal_config``, ``config``) and the kit's collision checks; it never
steps the world. Read in five minutes, from ``plan`` down.
"""

from __future__ import annotations

import time

import numpy as np

from dgmap.data.expert import BiRRTConfig, JointSpace, birrt, path_to_actions
from dgmap.planner import CallRecord
from dgmap.world import collision


class AroundOthers(JointSpace):
    """One arm's joint space with other arms' states as static obstacles: ``others`` is a list of
    (base pose (7,), states (S, 6)) of arms standing or sweeping there."""

    def __init__(self, base_pose, others, config):
        super().__init__(np.asarray(base_pose)[None], config)
        self.others = [(np.asarray(b, float), np.asarray(s, float)) for b, s in others if len(s)]

    def first_hit(self, states, start=None):
        first = super().first_hit(states, start)               # self, floor, joint limits
        limit = len(states) if first < 0 else first
        for base, sweep in self.others:
            # each of our states against every obstacle state: a (M, S) table of states
            ours = np.repeat(states[:limit, 0][:, None], 2, axis=1)     # (M, 2, 6): standing still
            theirs = np.repeat(sweep[:, None], 2, axis=1)               # (S, 2, 6)
            hit = collision.pair_table(ours, self.base_poses[0], theirs, base, self.config.margin)
            rows = np.nonzero((hit != collision.NO_HIT).any(axis=1))[0]
            if len(rows):
                limit = int(rows[0])
        return -1 if limit == len(states) and first < 0 else limit


class Prioritized:
    """Arms in index order, each a BiRRT around the earlier arms' swept paths and the later arms'
    starts and goals. ``max_iters``: BiRRT extensions per arm; ``seed``: the planner's own."""

    def __init__(self, max_iters: int = 2000, seed: int = 0):
        self.config = BiRRTConfig(max_iters=int(max_iters), margin=0.0)
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)

    def reset(self, seed: int) -> None:
        self.rng = np.random.default_rng([self.seed, int(seed)])

    def plan(self, world):
        t0 = time.perf_counter()
        n, step = world.n_arms, world.config.max_joint_step
        config = BiRRTConfig(max_iters=self.config.max_iters, margin=0.0, resolution=step)
        paths, swept, iterations = [], [], 0
        for i in range(n):
            later = [(world.base_poses[j], np.stack([world.q[j], world.goal_config[j]]))
                     for j in range(i + 1, n)]
            space = AroundOthers(world.base_poses[i], swept + later, config)
            found = birrt(world.q[i:i + 1], world.goal_config[i:i + 1], space, self.rng)
            iterations += found.stats.iterations
            if not found.ok:
                raise RuntimeError(f"prioritized: arm {i} found no path around arms 0-{i - 1}'s "
                                   f"sweeps and the others' starts and goals")
            acts = path_to_actions(found.path, step)[:, 0]                   # (T_i, 6)
            paths.append(acts)
            states = world.q[i] + np.cumsum(np.concatenate([np.zeros((1, 6)), acts]), axis=0)
            swept.append((world.base_poses[i], states))
        horizon = max(len(a) for a in paths)
        actions = np.zeros((n, horizon, 6))
        for i, a in enumerate(paths):
            actions[i, :len(a)] = a                # an arm that arrives first waits at its goal
        seconds = time.perf_counter() - t0
        return actions, horizon, CallRecord(world.steps, seconds, horizon, True, "solution",
                                            search_seconds=seconds, expanded=iterations)
