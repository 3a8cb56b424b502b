"""The DG-MAP search's conflict table, timed with the fast checker and with PyBullet's best pattern.

8 arms of a generated 8-arm hard task, 10 random candidate 16-step plans each (smooth motions
from the task's start towards random configurations), and the whole table the search may need:
28 arm pairs x 10 x 10 plan pairs x 16 steps, each entry the first colliding step.

* fast: :class:`dgmap.world.collision.PairwiseChecker` (forward kinematics of every plan included,
  a fresh checker each repetition so nothing comes from its cache), which checks the states
  **and the motions between them** (continuous checking, from the start state on).
* pybullet: all 80 candidates loaded as bodies, collision filter groups so that candidates of
  one arm ignore each other, then per step: reset every joint, one ``performCollisionDetection``
  pass, read the contacts. States only: PyBullet has no continuous check between them.

Prints both times (median of the repetitions), their ratio, and how the tables compare: the
fast table must never report a contact later than PyBullet's (that would be a contact missed);
it may report one earlier, on the motion into a state (what checking states alone misses).
Run: ``python bench/collision.py`` (``--help`` for the knobs).
"""

from __future__ import annotations

import argparse
import os
import platform
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import pybullet as pb  # noqa: E402

from dgmap.world import collision, tasks, ur5


def make_plans(task, n_plans: int, horizon: int, max_step: float, rng) -> np.ndarray:
    """``(N, B, T, 6)`` plans: from the start, straight in joint space towards a random
    configuration, each joint at most ``max_step`` per step (the world's clip, as the search's
    candidates are)."""
    q0 = task.start_config[:, None, None, :]
    far = rng.uniform(-np.pi, np.pi, (task.n_arms, n_plans, 1, 6))
    step = np.clip((far - q0) / horizon, -max_step, max_step)
    return q0 + np.arange(1, horizon + 1)[None, None, :, None] * step


def fast_table(task, plans, margin):
    checker = collision.PairwiseChecker(task.start_config, task.base_poses, plans.shape[2], margin)
    for i, p in enumerate(plans):
        checker.add_plans(i, p)
    return checker.full_table()


class BulletPattern:
    """All candidates as bodies in one client; one collision pass per step."""

    def __init__(self, task, n_plans: int):
        self.client = pb.connect(pb.DIRECT)
        self.n_plans = n_plans
        self.bodies = []  # bodies[i][b]
        for i, base in enumerate(task.base_poses):
            row = []
            for _ in range(n_plans):
                body = pb.loadURDF(ur5.urdf_path(), base[:3].tolist(), base[3:].tolist(),
                                   useFixedBase=True, physicsClientId=self.client)
                for link in range(-1, pb.getNumJoints(body, physicsClientId=self.client)):
                    pb.setCollisionFilterGroupMask(body, link, 1 << i, 0xFFFF ^ (1 << i),
                                                   physicsClientId=self.client)
                row.append(body)
            self.bodies.append(row)
        self.owner = {body: (i, b) for i, row in enumerate(self.bodies) for b, body in enumerate(row)}

    def table(self, plans, margin):
        n, horizon = len(self.bodies), plans.shape[2]
        out = {(i, j): np.full((self.n_plans, self.n_plans), collision.NO_HIT)
               for i in range(n) for j in range(i + 1, n)}
        c = self.client
        for t in range(horizon):
            for i, row in enumerate(self.bodies):
                for b, body in enumerate(row):
                    for k in range(ur5.N_JOINTS):
                        pb.resetJointState(body, k, plans[i, b, t, k], physicsClientId=c)
            pb.performCollisionDetection(physicsClientId=c)
            for pt in pb.getContactPoints(physicsClientId=c):
                if pt[8] >= margin:
                    continue
                (i, bi), (j, bj) = self.owner[pt[1]], self.owner[pt[2]]
                if i > j:
                    i, bi, j, bj = j, bj, i, bi
                if out[(i, j)][bi, bj] == collision.NO_HIT:
                    out[(i, j)][bi, bj] = t
        return out

    def close(self):
        pb.disconnect(self.client)


def median_time(fn, reps):
    times = []
    for _ in range(reps):
        start = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times)), result


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--arms", type=int, default=8)
    ap.add_argument("--plans", type=int, default=10)
    ap.add_argument("--horizon", type=int, default=16)
    ap.add_argument("--max-step", type=float, default=0.02,
                    help="radians per step and joint at most (the world's clip)")
    ap.add_argument("--difficulty", default="hard")
    ap.add_argument("--margin", type=float, default=0.0)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    task = next(tasks.generate_tasks(args.arms, args.difficulty, 1, args.seed, split="test"))
    plans = make_plans(task, args.plans, args.horizon, args.max_step, np.random.default_rng(args.seed))
    fast_table(task, plans[:, :1, :2], args.margin)  # compile / load the numba kernels first

    bullet = BulletPattern(task, args.plans)
    t_fast, fast = median_time(lambda: fast_table(task, plans, args.margin), args.reps)
    t_pb, ref = median_time(lambda: bullet.table(plans, args.margin), args.reps)
    bullet.close()

    entries = sum(v.size for v in fast.values())
    colliding = sum(int((v != collision.NO_HIT).sum()) for v in fast.values())
    def first(table):  # NO_HIT sorts after every step
        return np.where(table == collision.NO_HIT, np.iinfo(np.int64).max, table)

    later = sum(int((first(fast[k]) > first(ref[k])).sum()) for k in fast)
    earlier = sum(int((first(fast[k]) < first(ref[k])).sum()) for k in fast)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"python {platform.python_version()}")
    print(f"task {task.id} (difficulty {task.difficulty:.3f}); {len(fast)} arm pairs x "
          f"{args.plans} x {args.plans} plan pairs x {args.horizon} steps; "
          f"{colliding}/{entries} plan pairs collide")
    print(f"fast checker (numba capsules, continuous): {1e3 * t_fast:8.2f} ms")
    print(f"pybullet (80 bodies, 1 pass/step, states): {1e3 * t_pb:8.2f} ms")
    print(f"ratio: {t_pb / t_fast:.1f}x faster")
    print(f"entries where the fast table finds a contact later than PyBullet (missed): {later}")
    print(f"entries where it finds one earlier, between states: {earlier}")
    return 0 if later == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
