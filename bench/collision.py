"""The DG-MAP search's conflict table, with contacts and without: the fast checker against PyBullet.

The task is the first of the conflict suite for ``--arms`` arms (:func:`dgmap.experiments.suites.
conflict_tasks`: the arms' own expert plans, executed side by side, collide). Every arm gets
``--plans`` candidate plans of ``--horizon`` steps: its expert's next actions, plan 0 as they are
and the others with Gaussian noise, every action clipped to the world's step
(``WorldConfig.max_joint_step``), as the search's candidates are. The whole table the search may
need (every arm pair x plans x plans, each entry the first colliding step) is computed twice:

* **with contacts**: from the experts' state ``--lead`` steps before their first collision;
* **without contacts**: from the task's start.

Each table is timed (CPU time, median of ``--reps``) with

* fast: :class:`dgmap.world.collision.PairwiseChecker` (forward kinematics of every plan
  included, a fresh checker each repetition so nothing comes from its cache), which checks the
  states **and the motions between them** (continuous checking);
* PyBullet pair by pair, the released code's way (:class:`dgmap.world.sim.PyBulletPairChecker`):
  one plan pair at a time, step by step, ``getClosestPoints`` of the two arms, to the first
  contact;
* PyBullet in one pass per step, its best pattern here: every candidate a body (at
  :func:`dgmap.world.sim.dh_base_pose`, where the capsule URDF's root goes), collision filter
  groups so that the candidates of one arm ignore each other, one ``performCollisionDetection``
  per step.

Both PyBullet ways check states only. The answers are compared entry by entry: an entry agrees
when both tables hold the same step, or when the fast one holds an earlier step and PyBullet,
sampling that motion densely, finds the contact on it (the contact between states that checking
states alone misses) or finds the arms closer than the margin plus the fast checker's tolerance
(:data:`dgmap.world.collision.MOTION_TOL`, 0.1 mm: a motion it cannot clear to that counts as a
collision). Any other entry differs, and the script exits 1.
Run: ``python bench/collision.py`` (``--help`` for the knobs).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import subprocess
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import pybullet as pb  # noqa: E402

from dgmap.data import collect  # noqa: E402
from dgmap.experiments import suites  # noqa: E402
from dgmap.world import collision, sim, tasks, ur5  # noqa: E402
from dgmap.world.config import WorldConfig  # noqa: E402

DENSE = 64
"""States PyBullet samples on a motion where the fast table reports a contact it did not see."""


def conflict_moment(n_arms: int, bucket: str, seed: int):
    """The conflict suite's first task for ``n_arms`` arms in ``bucket`` (seed ``seed``), its
    arms' own expert plans as the suite drew them (states ``(N, L + 1, 6)``, radians) and the
    index of their first colliding state."""
    task = suites.conflict_tasks(n_arms, bucket, 1, seed).kept[0]
    draw = int(task.id.rsplit("-", 1)[1])  # the suite keeps the test task of its draw's id
    assert tasks.task_id(seed, "test", n_arms, bucket, draw) == task.id
    expert, hit = collect.independent_plans(task, np.random.default_rng([seed, n_arms, draw, 1]))
    if hit is None:
        raise SystemExit(f"{task.id}: the experts' plans do not collide; the suite's draw changed")
    return task, expert, hit


def candidates(expert: np.ndarray, start: int, n_plans: int, horizon: int, max_step: float,
               noise: float, rng) -> np.ndarray:
    """``(N, B, T, 6)`` plans from state ``start`` of the experts' states ``expert``
    ``(N, L + 1, 6)``: each arm's next ``horizon`` expert actions (an arm whose plan has ended
    holds still), plan 0 as they are, the others plus Gaussian noise of ``noise * max_step`` per
    joint, every action clipped to ``max_step`` radians (the world's clip)."""
    n = len(expert)
    steps = np.minimum(np.arange(start, start + horizon + 1), expert.shape[1] - 1)
    actions = np.broadcast_to(np.diff(expert[:, steps], axis=1)[:, None],
                              (n, n_plans, horizon, ur5.N_JOINTS)).copy()
    actions[:, 1:] += rng.normal(0.0, noise * max_step, actions[:, 1:].shape)
    return expert[:, start, None, None] + np.cumsum(np.clip(actions, -max_step, max_step), 2)


def make_plans(task, n_plans: int, horizon: int, max_step: float, rng) -> np.ndarray:
    """``(N, B, T, 6)`` plans: from the start, straight in joint space towards a random
    configuration, each joint at most ``max_step`` per step (bench/ee_box.py's table, which
    imports it)."""
    q0 = task.start_config[:, None, None, :]
    far = rng.uniform(-np.pi, np.pi, (task.n_arms, n_plans, 1, 6))
    step = np.clip((far - q0) / horizon, -max_step, max_step)
    return q0 + np.arange(1, horizon + 1)[None, None, :, None] * step


def fast_table(task, plans, margin):
    """The kit's checker, fresh, from ``task``'s start: ``{(i, j): (B, B)}`` first colliding
    motions (NO_HIT if none) of plans ``(N, B, T, 6)``."""
    return _fresh_checker(task, plans, margin).full_table()


def _fresh_checker(task, plans, margin) -> collision.PairwiseChecker:
    """A new checker (no cache) from ``task``'s start holding the plans ``(N, B, T, 6)``."""
    checker = collision.PairwiseChecker(task.start_config, task.base_poses, plans.shape[2], margin)
    for i, p in enumerate(plans):
        checker.add_plans(i, p)
    return checker


def fast_state_table(task, plans, margin):
    """The kit's checker, fresh, states only (:meth:`PairwiseChecker.state_table`): what
    PyBullet's two ways compute, with the same forward kinematics included as :func:`fast_table`."""
    checker, n = _fresh_checker(task, plans, margin), len(plans)
    return {(i, j): checker.state_table(i, j) for i in range(n) for j in range(i + 1, n)}


def pair_by_pair_table(checker: sim.PyBulletPairChecker, n_plans: int):
    """The released code's way: every plan pair of every arm pair through
    ``checker.pair`` (its cache cleared first, so every pair is simulated)."""
    checker.cache.clear()
    n = checker.n_arms
    return {(i, j): np.array([[checker.pair(i, bi, j, bj) for bj in range(n_plans)]
                              for bi in range(n_plans)])
            for i in range(n) for j in range(i + 1, n)}


class BulletPattern:
    """Every candidate plan of every arm a body in one DIRECT client, one collision pass a step."""

    def __init__(self, base_poses: np.ndarray, n_plans: int):
        self.client = pb.connect(pb.DIRECT)
        self.n_plans = n_plans
        self.bodies = []  # bodies[i][b]: arm i's candidate b
        for i, base in enumerate(np.asarray(base_poses, dtype=np.float64)):
            root = sim.dh_base_pose(base)  # the capsule URDF's root is the DH base, not base_link
            row = []
            for _ in range(n_plans):
                body = pb.loadURDF(ur5.urdf_path(), root[:3].tolist(), root[3:].tolist(),
                                   useFixedBase=True, physicsClientId=self.client)
                for link in range(-1, pb.getNumJoints(body, physicsClientId=self.client)):
                    pb.setCollisionFilterGroupMask(body, link, 1 << i, 0xFFFF ^ (1 << i),
                                                   physicsClientId=self.client)
                row.append(body)
            self.bodies.append(row)
        self.owner = {body: (i, b) for i, row in enumerate(self.bodies)
                      for b, body in enumerate(row)}

    def set_state(self, i: int, b: int, q: np.ndarray) -> None:
        """Arm i's candidate b to joint values ``q`` (6,) (radians)."""
        for k in range(ur5.N_JOINTS):
            pb.resetJointState(self.bodies[i][b], k, float(q[k]), physicsClientId=self.client)

    def link_frames(self, i: int, b: int) -> np.ndarray:
        """``(L, 4, 4)`` world frames of arm i's candidate b as PyBullet places them: its root,
        then every link after a joint (PyBullet link = kit link - 1)."""
        return sim.body_frames(self.bodies[i][b], self.client)

    def table(self, plans: np.ndarray, margin: float):
        """``{(i, j): (B, B)}`` first step whose state is in contact (NO_HIT if none), for plans
        ``(N, B, T, 6)``."""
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


def compare(fast, ref, start, plans, checker: sim.PyBulletPairChecker, margin: float) -> dict:
    """Entry by entry: ``equal``; where the fast table's step is earlier, PyBullet samples that
    motion at :data:`DENSE` states: ``between`` (it finds the contact there) or ``within_tol``
    (the arms come closer than ``margin + collision.MOTION_TOL`` there: the fast checker counts a
    motion it cannot clear to that tolerance as a collision); ``differ``: the rest."""
    counts = {"equal": 0, "between": 0, "within_tol": 0, "differ": 0}
    for (i, j), table in fast.items():
        for bi, bj in np.ndindex(table.shape):
            f, r = int(table[bi, bj]), int(ref[(i, j)][bi, bj])
            if f == r:
                counts["equal"] += 1
                continue
            closest = np.inf
            if f != collision.NO_HIT and (r == collision.NO_HIT or f < r):
                q0 = [start[a] if f == 0 else plans[a, b, f - 1] for a, b in ((i, bi), (j, bj))]
                q1 = [plans[i, bi, f], plans[j, bj, f]]
                closest = min(_distance(checker, i, j, q0[0] + s * (q1[0] - q0[0]),
                                        q0[1] + s * (q1[1] - q0[1]), margin)
                              for s in np.linspace(0.0, 1.0, DENSE))
            if closest < margin:
                counts["between"] += 1
            elif closest < margin + collision.MOTION_TOL:
                counts["within_tol"] += 1
            else:
                counts["differ"] += 1
    return counts


def _distance(checker, i, j, qi, qj, margin) -> float:
    """PyBullet's distance between arms i and j at joint values ``qi``, ``qj`` (inf beyond
    ``margin`` + 1 mm)."""
    for arm, q in ((i, qi), (j, qj)):
        for k in range(ur5.N_JOINTS):
            pb.resetJointState(checker.arms[arm], k, float(q[k]), physicsClientId=checker.client)
    pts = pb.getClosestPoints(checker.arms[i], checker.arms[j], margin + 1e-3,
                              physicsClientId=checker.client)
    return min((p[8] for p in pts), default=np.inf)


def median_time(fn, reps):
    """Median CPU seconds of ``reps`` calls of ``fn`` (CPU time, not wall time: on a shared
    machine the other processes' share of the cores drops out), and its last result. Both
    checkers run on one thread."""
    times, result = [], None
    for _ in range(reps):
        start = time.process_time()
        result = fn()
        times.append(time.process_time() - start)
    return float(np.median(times)), result


def measure(task, plans, margin, reps) -> dict:
    """Time one table (plans ``(N, B, T, 6)`` from ``task``'s start) every way and compare the
    answers."""
    n_plans, base_poses = plans.shape[1], task.base_poses
    fast_table(task, plans[:, :1, :2], margin)  # compile / load the numba kernels
    fast_state_table(task, plans[:, :1, :2], margin)
    t_fast, fast = median_time(lambda: fast_table(task, plans, margin), reps)
    t_states, states = median_time(lambda: fast_state_table(task, plans, margin), reps)
    pair = sim.PyBulletPairChecker(base_poses, plans.shape[2], margin)
    for i, p in enumerate(plans):
        pair.add_plans(i, p)
    t_pair, ref = median_time(lambda: pair_by_pair_table(pair, n_plans), reps)
    bullet = BulletPattern(base_poses, n_plans)
    t_pass, ref_pass = median_time(lambda: bullet.table(plans, margin), reps)
    bullet.close()
    counts = compare(fast, ref, task.start_config, plans, pair, margin)
    pair.close()
    return {"entries": sum(v.size for v in fast.values()),
            "colliding": sum(int((v != collision.NO_HIT).sum()) for v in fast.values()),
            "fast_s": t_fast, "states_s": t_states, "pair_s": t_pair, "pass_s": t_pass,
            "pybullet_ways_equal": all(np.array_equal(ref[k], ref_pass[k]) for k in ref),
            "states_differ": sum(int((states[k] != ref[k]).sum()) for k in ref),
            **counts}


def machine() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        name = next(line.split(":", 1)[1].strip() for line in out.splitlines()
                    if line.startswith("Model name"))
    except (OSError, subprocess.CalledProcessError, StopIteration):
        name = platform.processor() or platform.machine()
    return f"{name}, {os.cpu_count()} cores, python {platform.python_version()}"


def parse(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--arms", type=int, default=4)
    ap.add_argument("--difficulty", default="medium", help="the conflict suite's bucket")
    ap.add_argument("--plans", type=int, default=10, help="candidate plans per arm")
    ap.add_argument("--horizon", type=int, default=16, help="steps per plan")
    ap.add_argument("--lead", type=int, default=8,
                    help="the table with contacts starts this many steps before the experts' "
                         "first collision")
    ap.add_argument("--noise", type=float, default=0.5,
                    help="candidates' noise per joint and step, in units of the world's step")
    ap.add_argument("--margin", type=float, default=0.0)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    return ap.parse_args(argv)


def main(argv=None, result: dict | None = None) -> int:
    """Run the benchmark and print it; 0 if the fast table agrees with PyBullet's on every entry
    of both tables. ``result``, if given, is filled with the figures per table."""
    args = parse(argv)
    max_step = WorldConfig().max_joint_step
    task, expert, hit = conflict_moment(args.arms, args.difficulty, args.seed)
    first = collision.first_collision(collision.arm_segments(expert[:, hit:hit + 1],
                                                             task.base_poses[:, None]))
    moments = {"with contacts": max(hit - args.lead, 0), "without contacts": 0}
    rng = np.random.default_rng(args.seed)
    figures = {}
    for name, step in moments.items():
        plans = candidates(expert, step, args.plans, args.horizon, max_step, args.noise, rng)
        there = dataclasses.replace(task, start_config=expert[:, step])
        figures[name] = {"step": step, **measure(there, plans, args.margin, args.reps)}
    if result is not None:
        result.update(figures)

    n_pairs = args.arms * (args.arms - 1) // 2
    print(f"machine: {machine()}")
    print(f"task {task.id} (difficulty {task.difficulty:.3f}): the experts' plans collide at "
          f"step {hit} (arms {first.i} and {first.j}); {args.arms} arms x {args.plans} plans x "
          f"{args.horizon} steps of at most {max_step} rad per joint; {n_pairs} arm pairs x "
          f"{args.plans} x {args.plans} plan pairs per table")
    print(f"{'':34}" + "".join(f"{name:>20}" for name in figures))
    rows = [
        ("starts at the experts' step", lambda f: f"{f['step']}"),
        ("plan pairs colliding", lambda f: f"{f['colliding']}/{f['entries']} "
                                           f"({100 * f['colliding'] / f['entries']:.1f}%)"),
        ("fast (numba, continuous)", lambda f: f"{1e3 * f['fast_s']:.2f} ms"),
        ("PyBullet pair by pair (released)", lambda f: f"{1e3 * f['pair_s']:.1f} ms"),
        ("  ratio", lambda f: f"{f['pair_s'] / f['fast_s']:.1f}x"),
        ("PyBullet one pass per step", lambda f: f"{1e3 * f['pass_s']:.1f} ms"),
        ("  ratio", lambda f: f"{f['pass_s'] / f['fast_s']:.1f}x"),
        ("fast, states only (like PyBullet)", lambda f: f"{1e3 * f['states_s']:.2f} ms"),
        ("  PyBullet one pass / it", lambda f: f"{f['pass_s'] / f['states_s']:.1f}x"),
        ("  its entries != PyBullet's", lambda f: f"{f['states_differ']}"),
        ("continuous: entries equal", lambda f: f"{f['equal']}"),
        ("fast earlier: contact between*", lambda f: f"{f['between']}"),
        ("fast earlier: within 0.1 mm*", lambda f: f"{f['within_tol']}"),
        ("entries that differ", lambda f: f"{f['differ']}"),
    ]
    for label, cell in rows:
        print(f"{label:34}" + "".join(f"{cell(f):>20}" for f in figures.values()))
    print(f"* the fast table reports a motion before PyBullet's first state in contact; on {DENSE} "
          f"states along it PyBullet finds a contact, or the arms closer than the margin + "
          f"{1e3 * collision.MOTION_TOL:g} mm (the fast checker's tolerance for a motion it cannot "
          f"clear). Both PyBullet ways give the same tables: "
          f"{all(f['pybullet_ways_equal'] for f in figures.values())}")
    return 0 if all(f["differ"] == 0 and f["states_differ"] == 0 for f in figures.values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
