"""FindFirstCollision (the paper's Algorithm 1, line "FindFirstCollision(b)").

Given one plan per arm, the earliest contact of the joint plan over **all** arm pairs (the
released code only ever looked at the pair (0, 1)), plus each arm against itself and the floor.
It reads a checker that answers per arm and per pair, and caches the pairs:

* ``checker.solo(i, b)``: the first self or floor contact of plan b of arm i, or None;
* ``checker.pair(i, b_i, j, b_j)``: the first colliding motion of the two plans, or NO_HIT.

:class:`dgmap.world.collision.PairwiseChecker` (the compiled capsule kernels, states and the
motions between them) and :class:`dgmap.world.sim.PyBulletPairChecker` (the released code's
way, PyBullet pair by pair) both are such checkers.
"""

from __future__ import annotations

from dgmap.world.collision import NO_HIT, Collision


def find_first_collision(checker, plan_index: tuple[int, ...]) -> Collision | None:
    """The earliest contact of the joint plan ``plan_index`` (one plan index per arm), or None.

    Ties at one step go to self/floor contacts before arm pairs, then to the lower (i, j).
    """
    if len(plan_index) != checker.n_arms:
        raise ValueError(f"plan_index has {len(plan_index)} entries for {checker.n_arms} arms")
    best: Collision | None = None
    for i, b in enumerate(plan_index):
        hit = checker.solo(i, b)
        if hit is not None and (best is None or hit.step < best.step):
            best = hit
    n = len(plan_index)
    for i in range(n):
        for j in range(i + 1, n):
            t = checker.pair(i, plan_index[i], j, plan_index[j])
            if t != NO_HIT and (best is None or t < best.step):
                best = Collision(t, i, j, "arm")
    return best
