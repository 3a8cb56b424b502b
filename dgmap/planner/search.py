"""The DG-MAP search (paper, Algorithms 1-3): conflict resolution over candidate plans.

Every arm i holds candidate delta-action segments P_i (sampled from the single-arm model, plus
a zero "hold" plan). A node picks one plan per arm, b = (b_1..b_N), and carries the conflict
sets K = (K_1..K_N) of plan indices that failed in its ancestors. Nodes leave a min-heap in
order of the appendix cost::

    g(b) = sum_i ( ||dq_i^{b_i}(t)|| + d_pos_i + d_rot_i )   residuals at the segment's END (FK)
         + 10 if the combined segment has any collision

Expanding a node: FindFirstCollision over ALL arm pairs -> (i, j, t_hat); t* = min(t*, t_hat);
then, for both arms of the conflict, ``rebranch`` (Algorithm 2: children with each other
existing plan of the arm not in its conflict set) and ``repair`` (Algorithm 3: the dual-arm model,
conditioned on the pair, samples B new plans for the arm; they join P_i and give children). A collision-free node ends the search;
so do an empty frontier, the node budget and the timeout, which return the best node made so
far, expanded or still in the frontier: a collision-free one first (the cheapest), else the one
whose first collision comes latest (then the cheapest). Every node is collision-checked when it
is made, so a child waiting in the frontier is ranked on what is known of it, not on a guess.
The result carries the search tree: every node made, with its parent and how it was made.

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
    timeout: float | None = None
    """Seconds of wall clock per call, None for no cap (the paper's is 60). A cap in seconds
    makes a result depend on the machine's load, so the kit's tables bound a call by
    ``max_nodes`` alone; the seconds are still recorded."""
    max_nodes: int = 5000
    """Node expansions per call before giving up: the budget of every table row, the same on
    a busy machine as on an idle one (docs/planner.md, "Budgets in nodes")."""
    rebranch: bool = True
    repair: bool = True
    margin: float = 0.0

    def __post_init__(self):
        # a timeout of 0: the deadlock breaker's second search when the first spent the call's
        # seconds (with no node left it does not run)
        if self.timeout is not None and not self.timeout >= 0:
            raise ValueError(f"timeout must be at least 0 seconds or None, got {self.timeout}")
        if self.max_nodes < 1:
            raise ValueError(f"max_nodes must be at least 1, got {self.max_nodes}")
        if self.margin < 0:
            raise ValueError(f"margin must be at least 0, got {self.margin}")
        if not (self.rebranch or self.repair):
            raise ValueError("rebranch and repair cannot both be off (that is no-search)")


class Candidates:
    """Candidate plans of every arm from the current state, with what the search needs of them.

    q0: ``(N, 6)`` current joint values; base_poses, targets: ``(N, 7)``; max_joint_step: the
    world's clip (radians per joint and step). Plans are added as delta actions ``(B, T, 6)``;
    their states (after the clip), capsules, unary cost and self/ground collisions are computed
    once, and the pairwise checker learns of them.
    """

    def __init__(self, q0: np.ndarray, base_poses: np.ndarray, targets: np.ndarray,
                 horizon: int, max_joint_step: float, margin: float = 0.0,
                 checker: str = "compiled"):
        self.q0, self.base_poses, self.targets = q0, base_poses, targets
        self.horizon, self.max_joint_step = horizon, max_joint_step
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
        states = segment_states(self.q0[i], actions, self.max_joint_step)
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
    """The node's index in the search's tree (the heap's tie-breaker: the older node first)."""
    b: tuple[int, ...] = field(compare=False)
    conflicts: tuple[frozenset, ...] = field(compare=False)
    hit: collision.Collision | None = field(compare=False, default=None)


@dataclass(frozen=True)
class TreeNode:
    """One node of the search tree as it was made (no arrays: a notebook draws the tree)."""

    parent: int
    """The index of the node it was made from in ``SearchResult.tree``; -1 for the root."""
    b: tuple[int, ...]
    """The plan index per arm."""
    cost: float
    hit: collision.Collision | None
    """Its first collision (FindFirstCollision when it was made), None when collision-free."""
    made_by: str
    """'root', 'rebranch' or 'repair'."""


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
    tree: list[TreeNode] = field(default_factory=list)
    """Every node made, in the order made (a node's ``order`` is its index here)."""


RepairFn = Callable[[list[tuple[int, int]], Node], list[np.ndarray | None]]
"""repair([(ego, other), ...], node) -> new plans (B, T, 6) per request (or None). The search
asks for both arms of a conflict in one call, so that a model can sample them in one batch."""


class Search:
    """The state of one search: the frontier (a min-heap of nodes), the index tuples seen, the
    tree of every node made, the best node so far and the statistics."""

    def __init__(self, cands: Candidates):
        self.cands = cands
        self.frontier: list[Node] = []
        self.seen: set[tuple[int, ...]] = set()
        self.tree: list[TreeNode] = []
        self.best: Node | None = None
        self.stats = {"expanded": 0, "pushed": 0, "repairs": 0, "rebranches": 0,
                      "repair_seconds": 0.0, "check_seconds": 0.0}

    def make(self, b: tuple[int, ...], conflicts: tuple[frozenset, ...], parent: int,
             made_by: str) -> Node:
        """The node ``b`` with conflict sets ``conflicts``, collision-checked, into the tree and
        the frontier."""
        t = time.perf_counter()
        hit = self.cands.first_collision(b)
        self.stats["check_seconds"] += time.perf_counter() - t
        node = Node(self.cands.cost(b, hit), len(self.tree), b, conflicts, hit)
        self.tree.append(TreeNode(parent, b, node.cost, hit, made_by))
        self.seen.add(b)
        heapq.heappush(self.frontier, node)
        horizon = self.cands.horizon
        if self.best is None or _rank(node, horizon) < _rank(self.best, horizon):
            self.best = node  # the best effort covers the frontier too, not only expanded nodes
        return node

    def children(self, node: Node, ego: int, plans, kappa: frozenset, made_by: str) -> None:
        """The children of ``node`` that give arm ``ego`` each plan of ``plans`` and the conflict
        set ``kappa``; an index tuple already seen is not made again."""
        for m in plans:
            b = node.b[:ego] + (m,) + node.b[ego + 1:]
            if b in self.seen:
                continue  # duplicate index tuples are explored once
            conflicts = node.conflicts[:ego] + (kappa,) + node.conflicts[ego + 1:]
            self.make(b, conflicts, node.order, made_by)
            self.stats["pushed"] += 1

    def expand(self, node: Node, config: SearchConfig, sample: RepairFn | None) -> None:
        """Algorithm 1's expansion of a colliding node: kappa_i = K_i + {b_i} for each arm of its
        first collision (one arm for a self or floor contact), then Rebranch for both arms and,
        for a contact between arms, Repair for both (in one model call)."""
        hit = node.hit
        pair = (hit.i,) if hit.kind != "arm" else (hit.i, hit.j)
        kappas = {ego: node.conflicts[ego] | {node.b[ego]} for ego in pair}
        if config.rebranch:
            for ego in pair:
                rebranch(self, node, ego, kappas[ego])
        if config.repair and sample is not None and hit.kind == "arm":
            repair(self, node, [(hit.i, hit.j, kappas[hit.i]), (hit.j, hit.i, kappas[hit.j])],
                   sample)


def rebranch(search: Search, node: Node, ego: int, kappa: frozenset) -> None:
    """Rebranch(ego, kappa), Algorithm 2: the children of ``node`` with each existing plan of
    arm ``ego`` (in P_ego) that is not in its conflict set ``kappa``."""
    search.stats["rebranches"] += 1
    others = [m for m in range(len(search.cands.unary[ego])) if m not in kappa]
    search.children(node, ego, others, kappa, "rebranch")


def repair(search: Search, node: Node, requests: list[tuple[int, int, frozenset]],
           sample: RepairFn) -> None:
    """Repair(ego, other, kappa), Algorithm 3, for each request: the dual-arm model, conditioned
    on the pair's observation, samples B new plans for ``ego``; they are appended to P_ego and
    give the children of ``node`` with conflict set ``kappa``. ``sample`` serves every request
    in one call (one batch)."""
    t = time.perf_counter()
    news = sample([(ego, other) for ego, other, _ in requests], node)
    search.stats["repair_seconds"] += time.perf_counter() - t
    for (ego, _, kappa), new in zip(requests, news):
        if new is not None and len(new):
            search.stats["repairs"] += 1
            search.children(node, ego, list(search.cands.add(ego, new)), kappa, "repair")


def dg_search(cands: Candidates, repair: RepairFn | None = None,
              config: SearchConfig = SearchConfig(), initial: tuple[int, ...] | None = None,
              excluded: dict[int, set] | None = None) -> SearchResult:
    """Algorithm 1. ``repair``: the dual-arm model's sampler for Repair (None: no Repair).
    ``initial``: the root's plan per arm (the first candidate of each if None). ``excluded``:
    plan indices per arm that start in the root's conflict sets K (so no node of the search
    uses them)."""
    t0 = time.perf_counter()
    n = cands.n_arms
    search = Search(cands)
    excluded = excluded or {}
    search.make(tuple(initial) if initial is not None else (0,) * n,
                tuple(frozenset(excluded.get(i, ())) for i in range(n)), -1, "root")
    stats = search.stats
    t_star = cands.horizon
    reason = "frontier"
    while search.frontier:
        if config.timeout is not None and time.perf_counter() - t0 > config.timeout:
            reason = "timeout"
            break
        if stats["expanded"] >= config.max_nodes:
            reason = "nodes"
            break
        node = heapq.heappop(search.frontier)
        stats["expanded"] += 1
        if node.hit is None:
            search.best, reason = node, "solution"
            break
        t_star = min(t_star, node.hit.step)
        search.expand(node, config, repair)
    stats["seconds"] = time.perf_counter() - t0
    stats["checks"], stats["cache_hits"] = cands.checker.checks, cands.checker.hits
    stats["t_star"] = t_star
    root = search.tree[0].hit
    stats["root_conflict"] = root is not None and root.kind == "arm"
    best = search.best
    free = best.hit is None
    return SearchResult(best.b, cands.horizon if free else max(best.hit.step, 0), free, reason,
                        stats, search.tree)


def _rank(node: Node, horizon: int) -> tuple[int, float]:
    """Best-effort order, smallest first: collision-free, then the latest first collision, then
    the cost."""
    return (-(horizon + 1) if node.hit is None else -node.hit.step, node.cost)
