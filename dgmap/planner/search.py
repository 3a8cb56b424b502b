"""The DG-MAP search (paper, Algorithms 1-3): conflict resolution over candidate plans.

Every arm i holds candidate delta-action segments P_i (sampled from the single-arm model, plus
a zero "hold" plan). A node picks one plan per arm, b = (b_1..b_N), and carries the conflict
sets K = (K_1..K_N) of plan indices that failed in its ancestors. Nodes leave a min-heap in
order of the appendix cost::

    g(b) = sum_i ( ||dq_i^{b_i}(t)|| + d_pos_i + d_rot_i )   residuals at the segment's END (FK)
         + 10 if the combined segment has any collision

Expanding a node: FindFirstCollision over ALL arm pairs -> (i, j, t_hat); t* = min(t*, t_hat);
then, for both arms of the conflict, Rebranch (children with each other existing plan of the
arm not in its conflict set) and Repair (the dual-arm model, conditioned on the pair, samples B
new plans for the arm; they join P_i and give children). A collision-free node ends the search;
so do an empty frontier, the node budget and the timeout, which return the best node made so
far, expanded or still in the frontier: a collision-free one first (the cheapest), else the one
whose first collision comes latest (then the cheapest). Every node is collision-checked when it
is made, so a child waiting in the frontier is ranked on what is known of it, not on a guess.

The models are outside this module: the caller gives the initial candidates and a ``repair``
function, so the search can be tested on hand-built candidate sets.
"""

from __future__ import annotations

import heapq
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from dgmap.world import collision
from dgmap.planner.conflicts import find_first_collision
from dgmap.planner.cost import COLLISION_PENALTY, segment_states, unary_cost


@dataclass(frozen=True)
class SearchConfig:
    timeout: float = 60.0
    """Seconds (the paper's); the best effort comes back when it runs out."""
    max_nodes: int = 5000
    """Node expansions before giving up (a budget independent of machine speed)."""
    rebranch: bool = True
    repair: bool = True
    margin: float = 0.0


class Candidates:
    """Candidate plans of every arm from the current state, with what the search needs of them.

    q0: ``(N, 6)`` current joint values; base_poses, targets: ``(N, 7)``. Plans are added as
    delta actions ``(B, T, 6)``; their states (after the world's clip), capsules, unary cost and
    self/ground collisions are computed once, and the pairwise checker learns of them.
    """

    def __init__(self, q0: np.ndarray, base_poses: np.ndarray, targets: np.ndarray,
                 horizon: int, max_step: float, margin: float = 0.0, checker: str = "compiled"):
        self.q0, self.base_poses, self.targets = q0, base_poses, targets
        self.horizon, self.max_step = horizon, max_step
        n = len(q0)
        self.actions: list[np.ndarray] = [np.empty((0, horizon, 6)) for _ in range(n)]
        self.states: list[np.ndarray] = [np.empty((0, horizon, 6)) for _ in range(n)]
        self.unary: list[np.ndarray] = [np.empty(0) for _ in range(n)]
        if checker == "compiled":
            self.checker = collision.PairwiseChecker(q0, base_poses, horizon, margin)
        elif checker == "pybullet":  # the reference configuration: the released code's way
            from dgmap.world import sim

            self.checker = sim.PyBulletPairChecker(base_poses, horizon, margin)
        else:
            raise ValueError(f"unknown collision checker {checker!r}: expected 'compiled' or 'pybullet'")
        self.compiled = checker == "compiled"

    @property
    def n_arms(self) -> int:
        return len(self.q0)

    def add(self, i: int, actions: np.ndarray) -> range:
        """Append plans ``(B, T, 6)`` to arm i; returns their indices."""
        actions = np.asarray(actions, dtype=np.float64)
        states = segment_states(self.q0[i], actions, self.max_step)
        unary = unary_cost(states, actions, self.base_poses[i], self.targets[i])
        self.actions[i] = np.concatenate([self.actions[i], actions])
        self.states[i] = np.concatenate([self.states[i], states])
        self.unary[i] = np.concatenate([self.unary[i], unary])
        return self.checker.add_plans(i, states)

    def close(self) -> None:
        if not self.compiled:
            self.checker.close()

    def first_collision(self, b: tuple[int, ...]) -> collision.Collision | None:
        """FindFirstCollision of the joint plan ``b`` (:mod:`dgmap.planner.conflicts`)."""
        return find_first_collision(self.checker, b)

    def cost(self, b: tuple[int, ...], hit: collision.Collision | None) -> float:
        return float(sum(self.unary[i][bi] for i, bi in enumerate(b))
                     + (COLLISION_PENALTY if hit is not None else 0.0))


@dataclass(order=True)
class Node:
    cost: float
    order: int
    b: tuple[int, ...] = field(compare=False)
    conflicts: tuple[frozenset, ...] = field(compare=False)
    hit: collision.Collision | None = field(compare=False, default=None)


@dataclass
class SearchResult:
    """The chosen plan per arm and how far it is safe to execute."""

    plan: tuple[int, ...]
    safe_steps: int
    """t*: the horizon when the plan is collision-free, else the steps before its first contact."""
    collision_free: bool
    reason: str
    """'solution', 'frontier', 'nodes' or 'timeout'. After 'nodes' or 'timeout' the plan can still
    be collision-free: a child found free but not yet expanded."""
    stats: dict


RepairFn = Callable[[list[tuple[int, int]], Node], list[np.ndarray | None]]
"""repair([(ego, other), ...], node) -> new plans (B, T, 6) per request (or None). The search
asks for both arms of a conflict in one call, so that a model can sample them in one batch."""


def dg_search(cands: Candidates, repair: RepairFn | None = None,
              config: SearchConfig = SearchConfig(), initial: tuple[int, ...] | None = None,
              excluded: dict[int, set] | None = None) -> SearchResult:
    """Algorithm 1. ``initial``: the root's plan per arm (the first candidate of each if None).
    ``excluded``: plan indices per arm that start in the root's conflict sets K (so no node
    of the search uses them)."""
    t0 = time.perf_counter()
    n = cands.n_arms
    stats = {"expanded": 0, "pushed": 0, "repairs": 0, "rebranches": 0, "repair_seconds": 0.0,
             "check_seconds": 0.0}
    counter = 0
    best: Node | None = None

    def make(b, conflicts):
        nonlocal counter, best
        t = time.perf_counter()
        hit = cands.first_collision(b)
        stats["check_seconds"] += time.perf_counter() - t
        counter += 1
        node = Node(cands.cost(b, hit), counter, b, conflicts, hit)
        if best is None or _rank(node, cands.horizon) < _rank(best, cands.horizon):
            best = node  # the best effort covers the frontier too, not only expanded nodes
        return node

    root_b = tuple(initial) if initial is not None else (0,) * n
    excluded = excluded or {}
    frontier = [make(root_b, tuple(frozenset(excluded.get(i, ())) for i in range(n)))]
    seen = {root_b}
    t_star = cands.horizon
    reason = "frontier"

    def push(node, ego, plans, kappa):
        for p in plans:
            b = node.b[:ego] + (p,) + node.b[ego + 1:]
            if b in seen:
                continue  # duplicate index tuples are explored once
            seen.add(b)
            conflicts = node.conflicts[:ego] + (kappa,) + node.conflicts[ego + 1:]
            heapq.heappush(frontier, make(b, conflicts))
            stats["pushed"] += 1

    while frontier:
        if time.perf_counter() - t0 > config.timeout:
            reason = "timeout"
            break
        if stats["expanded"] >= config.max_nodes:
            reason = "nodes"
            break
        node = heapq.heappop(frontier)
        stats["expanded"] += 1
        if node.hit is None:
            best, reason = node, "solution"
            break
        hit = node.hit
        t_star = min(t_star, hit.step)
        pair = (hit.i,) if hit.kind != "arm" else (hit.i, hit.j)
        kappas = {ego: node.conflicts[ego] | {node.b[ego]} for ego in pair}
        if config.rebranch:
            for ego in pair:
                stats["rebranches"] += 1
                push(node, ego, [p for p in range(len(cands.unary[ego])) if p not in kappas[ego]],
                     kappas[ego])
        if config.repair and repair is not None and hit.kind == "arm":
            t = time.perf_counter()
            news = repair([(hit.i, hit.j), (hit.j, hit.i)], node)  # both arms in one model call
            stats["repair_seconds"] += time.perf_counter() - t
            for ego, new in zip(pair, news):
                if new is not None and len(new):
                    stats["repairs"] += 1
                    push(node, ego, list(cands.add(ego, new)), kappas[ego])
    stats["seconds"] = time.perf_counter() - t0
    stats["checks"], stats["cache_hits"] = cands.checker.checks, cands.checker.hits
    stats["t_star"] = t_star
    free = best.hit is None
    return SearchResult(best.b, cands.horizon if free else max(best.hit.step, 0), free, reason, stats)


def _rank(node: Node, horizon: int) -> tuple[int, float]:
    """Best-effort order, smallest first: collision-free, then the latest first collision, then
    the cost."""
    return (-(horizon + 1) if node.hit is None else -node.hit.step, node.cost)
