"""The expert: BiRRT (RRT-Connect) in the joint space of k arms, and paths turned into actions.

Every edge is checked at the resolution of the world's action clip (``max_joint_step`` on every
joint), and a demonstration moves along the path at exactly those states, so each state the
replayed demonstration passes through has been checked. An edge's states are checked in one call
of the compiled checker (:func:`dgmap.world.collision.first_collision`), which stops at the first
contact. Caps are iteration counts, not seconds, so data never depends on machine load.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dgmap.world import collision, ur5


@dataclass(frozen=True)
class BiRRTConfig:
    """Settings of the expert planner."""

    max_iters: int = 4000
    """Tree extensions before giving up (each grows one tree and tries to connect the other)."""
    extend: float = 0.6
    """Radians: the longest step of an extension, in the max-norm over all joints."""
    goal_bias: float = 0.1
    """Chance that a sample is the other tree's root instead of a random configuration."""
    shortcut_iters: int = 60
    """Random shortcut attempts on the found path."""
    resolution: float = 0.02
    """Radians: the edge interpolation step, checked states every this much on every joint, and
    so the largest step of the actions that walk the path (:func:`path_to_actions`). A setting of
    the planner, not of the world: the collection requires it to equal the world's per-step
    bound ``WorldConfig.max_joint_step``, so that the world replays the checked states unclipped."""
    margin: float = 0.005
    """Metres of clearance the expert keeps (the world counts contact at 0)."""
    sample_slack: float = 1.0
    """Radians around the box spanned by start and goal in which random samples are drawn
    (within the joint limits): joint-limit-wide sampling wastes most samples."""

    def __post_init__(self):
        for name in ("max_iters", "extend", "resolution"):
            if not getattr(self, name) > 0:
                raise ValueError(f"BiRRTConfig.{name} must be positive, got {getattr(self, name)}")


@dataclass
class PlanStats:
    iterations: int = 0
    edge_checks: int = 0
    states_checked: int = 0
    nodes: int = 0
    shortcuts: int = 0


@dataclass
class Plan:
    """A found path ``(P, k, 6)`` of waypoints (start and goal included) and what it took."""

    path: np.ndarray | None
    stats: PlanStats = field(default_factory=PlanStats)

    @property
    def ok(self) -> bool:
        return self.path is not None


class JointSpace:
    """Collision checks for k arms at fixed bases, on states ``(M, k, 6)``."""

    def __init__(self, base_poses: np.ndarray, config: BiRRTConfig = BiRRTConfig()):
        self.base_poses = np.asarray(base_poses, dtype=np.float64)
        self.config = config
        self.stats = PlanStats()

    @property
    def k(self) -> int:
        return len(self.base_poses)

    def first_hit(self, states: np.ndarray, start: np.ndarray | None = None) -> int:
        """Index of the first state ``(M, k, 6)`` in collision or off the joint limits; -1 if none.

        With ``start`` ``(k, 6)``, the motions start -> states[0] -> states[1] ... are checked
        too (continuously, :func:`dgmap.world.collision.first_motion_collision`), and the index is that
        of the first state the arms cannot reach safely."""
        self.stats.states_checked += len(states)
        off = ~ur5.check_limits(states).all(-1)
        if start is None:
            segs = collision.arm_segments(states, self.base_poses)   # (M, k, C, 2, 3)
            hit = collision.first_collision(np.swapaxes(segs, 0, 1), self.config.margin)
        else:
            path = np.concatenate([np.asarray(start, np.float64)[None], states])  # (M + 1, k, 6)
            hit = collision.first_motion_collision(np.swapaxes(path, 0, 1), self.base_poses,
                                                   self.config.margin)
        first = hit.step if hit is not None else -1
        if off.any():
            first = int(np.argmax(off)) if first < 0 else min(first, int(np.argmax(off)))
        return first

    def interpolate(self, a: np.ndarray, b: np.ndarray, include_start: bool = False) -> np.ndarray:
        """States from a to b ``(k, 6)`` every ``resolution`` on every joint: ``(n, k, 6)``,
        ending at b (and starting at a if ``include_start``)."""
        n = max(1, int(np.ceil(np.abs(b - a).max() / self.config.resolution - 1e-9)))
        frac = np.arange(0 if include_start else 1, n + 1) / n
        return a + frac[:, None, None] * (b - a)

    def edge_free(self, a: np.ndarray, b: np.ndarray) -> bool:
        self.stats.edge_checks += 1
        return self.first_hit(self.interpolate(a, b), start=a) < 0

    def furthest_free(self, a: np.ndarray, b: np.ndarray) -> np.ndarray | None:
        """The last checked state on the way from a to b before the first contact (b itself if
        the edge is free), or None if even the first step collides."""
        self.stats.edge_checks += 1
        states = self.interpolate(a, b)
        first = self.first_hit(states, start=a)
        if first < 0:
            return b
        return states[first - 1] if first > 0 else None


def birrt(start: np.ndarray, goal: np.ndarray, space: JointSpace, rng: np.random.Generator) -> Plan:
    """RRT-Connect from ``start`` to ``goal`` (both ``(k, 6)`` radians), then shortcutting.

    Each iteration extends one tree by at most ``extend`` towards a sample (goal-biased towards
    the other tree's root), then greedily connects the other tree to the new node along one
    straight edge (as far as it is free). Trees swap roles every iteration.
    """
    cfg = space.config
    space.stats = stats = PlanStats()
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    if space.first_hit(start[None]) >= 0 or space.first_hit(goal[None]) >= 0:
        return Plan(None, stats)
    if space.edge_free(start, goal):
        return Plan(np.stack([start, goal]), stats)
    lo = np.maximum(np.minimum(start, goal) - cfg.sample_slack, -ur5.JOINT_LIMITS)
    hi = np.minimum(np.maximum(start, goal) + cfg.sample_slack, ur5.JOINT_LIMITS)
    trees = [_Tree(start), _Tree(goal)]
    for it in range(cfg.max_iters):
        stats.iterations = it + 1
        grow, other = trees[it % 2], trees[1 - it % 2]
        target = other.nodes[0] if rng.uniform() < cfg.goal_bias else rng.uniform(lo, hi)
        near = grow.nearest(target)
        step = target - grow.nodes[near]
        scale = np.abs(step).max()
        if scale > cfg.extend:
            step = step * (cfg.extend / scale)
        new = space.furthest_free(grow.nodes[near], grow.nodes[near] + step)
        if new is None:
            continue
        new_id = grow.add(new, near)
        # Connect: the other tree's nearest node straight towards the new one.
        o_near = other.nearest(new)
        reach = space.furthest_free(other.nodes[o_near], new)
        if reach is None:
            continue
        if np.array_equal(reach, new):
            a_path = grow.path_to(new_id)
            b_path = other.path_to(o_near)
            path = a_path[::-1] + b_path if it % 2 == 0 else b_path[::-1] + a_path
            stats.nodes = len(trees[0].nodes) + len(trees[1].nodes)
            path = shortcut(np.array(path), space, rng)
            return Plan(path, stats)
        other.add(reach, o_near)
    stats.nodes = len(trees[0].nodes) + len(trees[1].nodes)
    return Plan(None, stats)


class _Tree:
    def __init__(self, root: np.ndarray):
        self._nodes = np.empty((64, *root.shape))
        self._nodes[0] = root
        self._flat = self._nodes.reshape(64, -1)
        self.parent = [-1]
        self.n = 1

    @property
    def nodes(self) -> np.ndarray:
        return self._nodes[: self.n]

    def add(self, q: np.ndarray, parent: int) -> int:
        if self.n == len(self._nodes):
            grown = np.empty((2 * self.n, *q.shape))
            grown[: self.n] = self._nodes[: self.n]
            self._nodes, self._flat = grown, grown.reshape(2 * self.n, -1)
        self._nodes[self.n] = q
        self.parent.append(parent)
        self.n += 1
        return self.n - 1

    def nearest(self, q: np.ndarray) -> int:
        """Nearest node in the max-norm over all joints (the metric of the step bound)."""
        return int(np.argmin(np.abs(self._flat[: self.n] - q.reshape(-1)).max(-1)))

    def path_to(self, i: int) -> list[np.ndarray]:
        """Nodes from node i back to the root."""
        out = []
        while i >= 0:
            out.append(self._nodes[i].copy())
            i = self.parent[i]
        return out


def shortcut(path: np.ndarray, space: JointSpace, rng: np.random.Generator) -> np.ndarray:
    """Random shortcutting: join two waypoints directly where that edge is free."""
    path = list(path)
    for _ in range(space.config.shortcut_iters):
        if len(path) <= 2:
            break
        i, j = sorted(rng.choice(len(path), 2, replace=False))
        if j - i < 2:
            continue
        if space.edge_free(path[i], path[j]):
            path = path[: i + 1] + path[j:]
            space.stats.shortcuts += 1
    return np.array(path)


def path_to_actions(path: np.ndarray, resolution: float) -> np.ndarray:
    """Delta-joint actions ``(T, k, 6)`` that walk ``path`` ``(P, k, 6)`` through the same
    states the planner checked (every ``resolution`` on every joint along each edge)."""
    states = [path[0][None]]
    for a, b in zip(path[:-1], path[1:]):
        n = max(1, int(np.ceil(np.abs(b - a).max() / resolution - 1e-9)))
        states.append(a + (np.arange(1, n + 1) / n)[:, None, None] * (b - a))
    states = np.concatenate(states)
    return np.diff(states, axis=0)
