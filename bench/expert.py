"""The expert planner's speed: our BiRRT against OMPL's RRT-Connect, side by side on the same problems.

Four problem sets, each ``--problems`` problems, identical for every planner (fixed seed):

* ``single (as drawn)``: the collector's single-arm tasks, ``generate_task(1, "easy", ...)``, in
  the collector's own stream (slot s, attempt 0 of ``CollectConfig(kind="single", seed)``).
* ``single (hard only)``: the tasks of that stream whose straight edge start -> goal is in
  collision (and whose start and goal are free), drawn by rejection: most drawn tasks are solved
  by the straight edge alone, which says little about a planner.
* ``dual (as drawn)`` / ``dual (hard only)``: the same for two arms,
  ``generate_task(2, (0.35, 1.0), ...)`` (the collector also prefers dual tasks whose independent
  single-arm plans collide; that filter is not applied here).

Planners (every one with our collision model and margin, :meth:`dgmap.data.expert.JointSpace.first_hit`):

* ``ours``: :func:`dgmap.data.expert.birrt` with the default :class:`~dgmap.data.expert.BiRRTConfig`
  (iteration-capped, random shortcutting).
* ``ompl``: OMPL's ``RRTConnect`` in a ``RealVectorStateSpace`` of dimension 6k bounded by the
  joint limits; its state validity checker calls ``first_hit`` on one state; the validity checking
  resolution is ``resolution / maximum extent`` so that edges are checked every 0.02 rad
  (Euclidean, hence at most 0.02 rad on every joint); range = our ``extend``; capped by time
  (``--ompl-time`` seconds per problem: OMPL has no iteration cap); then path simplification.
* ``ompl-edge``: the same, but with a motion validator that checks each edge in one batched call
  of our checker (``JointSpace.edge_free``, our interpolation): what RRT-Connect itself costs
  without one Python callback per checked state.

Every found path is verified with our checker on the densified path (``JointSpace.interpolate``
between consecutive waypoints, start and goal exact); a path that fails counts as not correct.
Plans per second = solved problems / planning time over all problems of a set (failures' time
included; task generation and verification not timed). A drawn task can have its start or goal in
collision at the planner's 5 mm margin (the task generator checks at 0 m): no planner solves it,
ours rejects it at once, OMPL's RRT-Connect spends its whole time cap when the goal is the invalid
end; the ratio is printed with and without such problems (the hard sets exclude them).
Mean path length = the Euclidean joint-space length (radians, over all 6k joints) over the
problems every planner solved.

Last, kept demonstrations per second of the whole pipeline (:func:`dgmap.data.collect.run_slot`:
tasks, planning, replay in the world, observations) over ``--slots`` slots per kind, one process.

Run: ``OMP_NUM_THREADS=1 python bench/expert.py`` (``--help`` for the knobs).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
from ompl import base as ob  # noqa: E402
from ompl import geometric as og  # noqa: E402
from ompl import util as ou  # noqa: E402

from dgmap.data import collect
from dgmap.world import tasks, ur5
from dgmap.errors import TaskError  # noqa: E402
from dgmap.data.expert import BiRRTConfig, JointSpace, birrt  # noqa: E402

SETS = {  # name: (kind, n_arms, bucket, hard only)
    "single-drawn": ("single", 1, "easy", False),
    "single-hard": ("single", 1, "easy", True),
    "dual-drawn": ("dual", 2, (0.35, 1.0), False),
    "dual-hard": ("dual", 2, (0.35, 1.0), True),
}
LABELS = {"single-drawn": "single (as drawn)", "single-hard": "single (hard only)",
          "dual-drawn": "dual (as drawn)", "dual-hard": "dual (hard only)"}
PLANNERS = ("ours", "ompl", "ompl-edge")
TARGETS = {"single": 20.0, "dual": 5.0}
"""Kept demonstrations per second per core the collector must reach."""

_ompl_seeded = False


# --------------------------------------------------------------------------------------------
# Problems


def draw_problems(name: str, count: int, seed: int, cfg: BiRRTConfig, max_draws_per_problem: int = 600):
    """``count`` tasks of set ``name`` and how many tasks were drawn for them."""
    kind, n_arms, bucket, hard_only = SETS[name]
    out, slot = [], 0
    while len(out) < count:
        if slot >= max_draws_per_problem * count:
            raise RuntimeError(f"{name}: only {len(out)} of {count} problems in {slot} drawn tasks")
        rng = np.random.default_rng(np.random.SeedSequence([seed, collect.KINDS.index(kind), slot, 0]))
        slot += 1
        try:
            task = tasks.generate_task(n_arms, bucket, rng, f"{kind}-s{seed}-{slot - 1:07d}")
        except TaskError:
            continue
        if hard_only:
            space = JointSpace(task.base_poses, cfg)
            ends = np.stack([task.start_config, task.goal_config])
            if space.first_hit(ends) >= 0 or space.edge_free(task.start_config, task.goal_config):
                continue
        out.append(task)
    return out, slot


def needs_search(task, cfg: BiRRTConfig) -> bool:
    """Is the straight edge start -> goal in collision (or an end invalid)?"""
    space = JointSpace(task.base_poses, cfg)
    return space.first_hit(task.start_config[None]) >= 0 or not space.edge_free(task.start_config,
                                                                                 task.goal_config)


# --------------------------------------------------------------------------------------------
# Planners


def plan_ours(task, cfg: BiRRTConfig, rng, args) -> np.ndarray | None:
    space = JointSpace(task.base_poses, cfg)
    return birrt(task.start_config, task.goal_config, space, rng).path


def _to_array(state, n: int) -> np.ndarray:
    return np.array([state[i] for i in range(n)])


class _EdgeValidator(ob.MotionValidator):
    """OMPL motion checks as one batched call of our edge check (our interpolation)."""

    def __init__(self, si, space: JointSpace):
        super().__init__(si)
        self.space = space
        self.n = 6 * space.k

    def checkMotion(self, a, b):  # noqa: N802 (OMPL's name)
        k = self.space.k
        return self.space.edge_free(_to_array(a, self.n).reshape(k, 6), _to_array(b, self.n).reshape(k, 6))


def ompl_space(k: int) -> ob.RealVectorStateSpace:
    """R^(6k) bounded by the joint limits."""
    n = 6 * k
    space = ob.RealVectorStateSpace(n)
    bounds = ob.RealVectorBounds(n)
    lim = np.tile(ur5.JOINT_LIMITS, k)
    for i in range(n):
        bounds.setLow(i, float(-lim[i]))
        bounds.setHigh(i, float(lim[i]))
    space.setBounds(bounds)
    return space


def ompl_resolution(k: int, cfg: BiRRTConfig) -> float:
    """The validity checking resolution (a fraction of the space's maximum extent) that checks
    edges every ``cfg.resolution`` radians."""
    return cfg.resolution / ompl_space(k).getMaximumExtent()


def plan_ompl(task, cfg: BiRRTConfig, rng, args, batched_edges: bool = False) -> np.ndarray | None:
    k = task.n_arms
    n = 6 * k
    space = JointSpace(task.base_poses, cfg)
    sspace = ompl_space(k)
    si = ob.SpaceInformation(sspace)

    def valid(state) -> bool:
        return space.first_hit(_to_array(state, n).reshape(1, k, 6)) < 0

    si.setStateValidityChecker(valid)
    si.setStateValidityCheckingResolution(cfg.resolution / sspace.getMaximumExtent())
    validator = _EdgeValidator(si, space) if batched_edges else None
    if validator is not None:
        si.setMotionValidator(validator)
    si.setup()
    planner = og.RRTConnect(si)
    planner.setRange(cfg.extend)
    ss = og.SimpleSetup(si)
    ss.setPlanner(planner)
    start, goal = si.allocState(), si.allocState()
    for i, (a, b) in enumerate(zip(task.start_config.reshape(-1), task.goal_config.reshape(-1))):
        start[i], goal[i] = float(a), float(b)
    ss.setStartAndGoalStates(start, goal)
    status = ss.solve(args.ompl_time)
    path = None
    if status.getStatus() == ob.PlannerStatus.EXACT_SOLUTION and ss.haveExactSolutionPath():
        if args.ompl_simplify == "full" and not batched_edges:
            ss.simplifySolution()  # PathSimplifier::simplifyMax
        else:  # random vertex-pair shortcuts, as many attempts as ours, over the whole path
            og.PathSimplifier(si).reduceVertices(ss.getSolutionPath(), cfg.shortcut_iters,
                                                 cfg.shortcut_iters, 1.0)
        states = ss.getSolutionPath().getStates()
        path = np.array([_to_array(s, n) for s in states]).reshape(-1, k, 6)
    return path


def plan_ompl_edge(task, cfg, rng, args):
    return plan_ompl(task, cfg, rng, args, batched_edges=True)


PLAN = {"ours": plan_ours, "ompl": plan_ompl, "ompl-edge": plan_ompl_edge}


def verify(path: np.ndarray | None, task, cfg: BiRRTConfig) -> bool:
    """Start and goal exact, and every state of the densified path free under our checker."""
    if path is None or len(path) < 2:
        return False
    if not (np.allclose(path[0], task.start_config, atol=1e-9, rtol=0)
            and np.allclose(path[-1], task.goal_config, atol=1e-6, rtol=0)):
        return False
    space = JointSpace(task.base_poses, cfg)
    dense = np.concatenate([path[:1]] + [space.interpolate(a, b) for a, b in zip(path[:-1], path[1:])])
    return space.first_hit(dense) < 0


def path_length(path: np.ndarray) -> float:
    flat = path.reshape(len(path), -1)
    return float(np.linalg.norm(np.diff(flat, axis=0), axis=-1).sum())


# --------------------------------------------------------------------------------------------
# Benchmark


def ends_free(task, cfg: BiRRTConfig) -> bool:
    """Are start and goal free at the planner's margin? (If not, no planner can solve it.)"""
    space = JointSpace(task.base_poses, cfg)
    return space.first_hit(np.stack([task.start_config, task.goal_config])) < 0


def run_set(name: str, problems, cfg: BiRRTConfig, args) -> dict:
    res = {}
    free = [ends_free(t, cfg) for t in problems]
    for planner in args.planners:  # warm-up on the first problem (JIT, first calls), not timed
        PLAN[planner](problems[0], cfg, np.random.default_rng(0), args)
    for planner in args.planners:
        times, paths = [], []
        for i, task in enumerate(problems):
            rng = np.random.default_rng(np.random.SeedSequence([args.seed, 7, i]))
            t0 = time.perf_counter()
            path = PLAN[planner](task, cfg, rng, args)
            times.append(time.perf_counter() - t0)
            paths.append(path)
        solved = [p is not None for p in paths]
        correct = [verify(p, t, cfg) for p, t in zip(paths, problems)]
        total = float(sum(times))
        total_free = float(sum(t for t, f in zip(times, free) if f))
        res[planner] = {"problems": len(problems), "solved": int(sum(solved)), "correct": int(sum(correct)),
                        "all_correct": all(c for c, s in zip(correct, solved) if s),
                        "seconds": total, "plans_per_s": sum(solved) / total if total > 0 else 0.0,
                        "ms_per_problem": 1e3 * total / len(problems),
                        "ends_free": int(sum(free)), "seconds_ends_free": total_free,
                        "plans_per_s_ends_free": sum(s for s, f in zip(solved, free) if f) / total_free
                        if total_free > 0 else 0.0,
                        "times": times,
                        "lengths": [path_length(p) if p is not None else None for p in paths]}
    both = [i for i in range(len(problems)) if all(res[p]["lengths"][i] is not None for p in res)]
    for r in res.values():
        r["mean_length"] = float(np.mean([r["lengths"][i] for i in both])) if both else float("nan")
        r["length_over"] = len(both)
    return res


def pipeline(kind: str, slots: int, seed: int) -> dict:
    cfg = collect.CollectConfig(kind=kind, seed=seed)
    collect.run_slot(cfg, 10**6)  # warm-up (JIT, PyBullet), not timed
    t0 = time.perf_counter()
    kept = sum(collect.run_slot(cfg, s)[0] is not None for s in range(slots))
    wall = time.perf_counter() - t0
    return {"slots": slots, "kept": kept, "seconds": wall, "kept_per_s": kept / wall,
            "target": TARGETS[kind], "met": kept / wall >= TARGETS[kind]}


def parse(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--problems", type=int, default=30, help="problems per set")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sets", nargs="+", choices=list(SETS), default=list(SETS))
    ap.add_argument("--planners", nargs="+", choices=PLANNERS, default=list(PLANNERS))
    ap.add_argument("--ompl-time", type=float, default=1.0, help="OMPL's time cap per problem (s)")
    ap.add_argument("--ompl-simplify", choices=("shortcut", "full"), default="shortcut",
                    help="shortcut: PathSimplifier.reduceVertices with our shortcut attempts; "
                         "full: SimpleSetup.simplifySolution() (simplifyMax); ompl-edge always shortcut")
    ap.add_argument("--slots", type=int, default=40,
                    help="run_slot slots per kind for kept demonstrations per second (0: skip)")
    args = ap.parse_args(argv)
    if args.problems < 1:
        ap.error("--problems must be at least 1")
    return args


def main(argv=None, result: dict | None = None) -> int:
    """Run the benchmark and print it; 0 if every found path of every planner verified correct.
    ``result``, if given, is filled with the figures."""
    global _ompl_seeded
    args = parse(argv)
    ou.setLogLevel(ou.LOG_ERROR)  # no per-solve INFO lines
    if not _ompl_seeded:  # OMPL seeds its generators once per process (and rejects seed 0)
        ou.RNG.setSeed(args.seed + 1)
        _ompl_seeded = True
    cfg = BiRRTConfig()
    t_start = time.perf_counter()
    sets, drawn = {}, {}
    for name in args.sets:
        problems, n_drawn = draw_problems(name, args.problems, args.seed, cfg)
        drawn[name] = {"drawn": n_drawn, "need_search": sum(needs_search(t, cfg) for t in problems)}
        sets[name] = run_set(name, problems, cfg, args)
    kinds = [k for k in TARGETS if any(SETS[s][0] == k for s in args.sets)]
    pipe = {k: pipeline(k, args.slots, args.seed) for k in kinds} if args.slots > 0 else {}
    all_correct = all(r["all_correct"] for s in sets.values() for r in s.values())

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores "
          f"(load {load:.2f}), python {platform.python_version()}, one process, "
          f"OMP/NUMBA threads {os.environ.get('OMP_NUM_THREADS')}/{os.environ.get('NUMBA_NUM_THREADS')}")
    print(f"ours: BiRRT max_iters={cfg.max_iters}, extend={cfg.extend} rad (max-norm), "
          f"shortcut_iters={cfg.shortcut_iters}, edges every {cfg.resolution} rad on every joint, "
          f"margin {cfg.margin} m; samples in the start-goal box +-{cfg.sample_slack} rad")
    res_txt = ", ".join(f"{k} arm{'s' if k > 1 else ''} {ompl_resolution(k, cfg):.3e}"
                        for k in sorted({SETS[s][1] for s in args.sets}))
    print(f"ompl {_ompl_version()}: RRTConnect, range {cfg.extend} "
          f"(Euclidean), capped at {args.ompl_time} s per problem (time, not iterations), "
          f"samples in the joint limits; validity resolution {res_txt} (= {cfg.resolution} rad "
          f"Euclidean); simplify: "
          + ("reduceVertices(" + f"{cfg.shortcut_iters}, {cfg.shortcut_iters}, 1.0)"
             if args.ompl_simplify == "shortcut" else "simplifySolution() (ompl-edge: reduceVertices)"))
    print("ompl-edge: ompl with each edge checked in one batched call of our checker "
          "(our interpolation) instead of one callback per state")
    print()
    print(f"{'set':20s}{'planner':11s}{'solved':>8s}{'plans/s':>10s}{'ms/problem':>12s}"
          f"{'mean path (rad)':>17s}{'correct':>9s}")
    for name, res in sets.items():
        for planner, r in res.items():
            print(f"{LABELS[name]:20s}{planner:11s}{r['solved']:>5d}/{r['problems']:<2d}"
                  f"{r['plans_per_s']:10.1f}{r['ms_per_problem']:12.2f}{r['mean_length']:17.3f}"
                  f"{r['correct']:>6d}/{r['solved']:<2d}")
    print()
    for name, res in sets.items():
        d, first = drawn[name], next(iter(res.values()))
        line = f"{LABELS[name]:20s}plans/s {_ratios(res, 'plans_per_s')}"
        n_bad = first["problems"] - first["ends_free"]
        if n_bad:
            spent = ", ".join(f"{p} {r['seconds'] - r['seconds_ends_free']:.2f} s" for p, r in res.items())
            line += (f" ({n_bad} with start or goal in collision at the {cfg.margin} m margin, "
                     f"unsolvable; time on them: {spent}; without them: "
                     f"{_ratios(res, 'plans_per_s_ends_free')})")
        print(line)
        print(f"{'':20s}{d['need_search'] - n_bad}/{args.problems} with free ends need more than the "
              f"straight edge; {d['drawn']} tasks drawn; mean path over the {first['length_over']} "
              f"problems every planner solved")
    if pipe:
        line = " ".join(f"{k} {p['kept_per_s']:.1f}/s (target {p['target']:g}: "
                        f"{'met' if p['met'] else 'NOT met'}; {p['kept']}/{p['slots']} slots kept in "
                        f"{p['seconds']:.1f} s)" for k, p in pipe.items())
        print(f"kept demonstrations per second (ours, full pipeline, one core): {line}")
    print(f"all found paths verified: {'yes' if all_correct else 'NO'}; "
          f"total {time.perf_counter() - t_start:.1f} s")
    if result is not None:
        result.update(sets=sets, drawn=drawn, pipeline=pipe, all_correct=all_correct)
    return 0 if all_correct else 1


def _ompl_version() -> str:
    try:
        from importlib.metadata import version
        return version("ompl")
    except Exception:  # noqa: BLE001 (a build without metadata)
        return "?"


def _ratios(res: dict, key: str) -> str:
    """"ours/<planner> <ratio of key>" for every other planner."""
    if "ours" not in res:
        return "-"
    out = [f"ours/{p} {_ratio(res['ours'][key], r[key])}" for p, r in res.items() if p != "ours"]
    return ", ".join(out) or "-"


def _ratio(a: float, b: float) -> str:
    return f"{a / b:.1f}x" if b > 0 else "inf"


if __name__ == "__main__":
    sys.exit(main())
