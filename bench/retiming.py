"""Retiming an executed episode for a controller: TOPP-RA (toppra) against Ruckig, side by side.

    python bench/retiming.py [--arms 1 4] [--episodes 5] [--seed 0]

For each arm count, ``--episodes`` test tasks planned by DG-MAP (the shipped cpu models), each
executed trajectory (20 Hz states) retimed under the UR5's velocity limits and URScript's default
acceleration (:mod:`dgmap.export`) two ways:

* **toppra**: :func:`dgmap.export.retime`, time-optimal along a cubic spline through the states
  (every step cut in two), all arms on one law, slowed uniformly where a sample passes a limit;
* **ruckig**: its open edition plans state to state (intermediate waypoints are its Pro
  edition's), so the path is kept only by a rest-to-rest motion from each state to the next
  (each synchronised over the joints: a straight joint line), chained.

Printed per arm count, the medians: seconds to compute, the trajectory's duration (and the kit's
own 20 Hz execution's), the largest distance of a 125 Hz sample from the executed path, and the
duration ratio ruckig / toppra. The answer that decides (docs/own_arms.md): which one keeps the
executed path, which is faster to run.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dgmap import export  # noqa: E402


def ruckig_chain(trajectory: np.ndarray, rate: float = export.CONTROL_RATE):
    """Rest-to-rest Ruckig motions between consecutive distinct states, chained: (t, q)."""
    from ruckig import InputParameter, Result, Ruckig, Synchronization, Trajectory

    way = export.distinct_states(trajectory)
    dof = way.shape[1]
    n = dof // 6
    otg = Ruckig(dof)
    inp = InputParameter(dof)
    inp.max_velocity = np.tile(export.VELOCITY_LIMITS, n).tolist()
    inp.max_acceleration = [export.ACCELERATION_LIMIT] * dof
    inp.max_jerk = [float("inf")] * dof
    inp.synchronization = Synchronization.Phase  # every joint on one straight line per motion
    times, points, start = [0.0], [way[0]], 0.0
    for a, b in zip(way[:-1], way[1:]):
        inp.current_position, inp.target_position = a.tolist(), b.tolist()
        inp.current_velocity = inp.target_velocity = [0.0] * dof
        inp.current_acceleration = inp.target_acceleration = [0.0] * dof
        traj = Trajectory(dof)
        if otg.calculate(inp, traj) not in (Result.Working, Result.Finished):
            raise RuntimeError("ruckig found no motion")
        for s in np.arange(1.0 / rate, traj.duration, 1.0 / rate):
            points.append(np.array(traj.at_time(s)[0]))
            times.append(start + s)
        start += traj.duration
        points.append(b)
        times.append(start)
    return np.array(times), np.array(points)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arms", type=int, nargs="+", default=[1, 4])
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    import dgmap
    from dgmap.world import tasks

    for n in args.arms:
        rows = []
        bucket = "easy" if n == 1 else "medium"
        for task in tasks.generate_tasks(n, bucket, args.episodes, seed=args.seed):
            result = dgmap.plan(task, recheck=False)
            traj = result.trajectory
            t0 = time.perf_counter()
            law = export.retime(traj)
            t1 = time.perf_counter()
            rt, rq = ruckig_chain(traj)
            t2 = time.perf_counter()
            rows.append((t1 - t0, law.duration, export.path_deviation(law.q, traj).max(),
                         t2 - t1, rt[-1], export.path_deviation(rq.reshape(len(rq), n, 6), traj).max(),
                         (len(traj) - 1) / 20.0))
        m = np.median(np.array(rows), axis=0)
        print(f"{n} arms, {len(rows)} episodes (medians): executed at 20 Hz {m[6]:.2f} s | "
              f"toppra {m[0]:.3f} s to compute, {m[1]:.2f} s long, {m[2]:.5f} rad off the path | "
              f"ruckig {m[3]:.3f} s, {m[4]:.2f} s long, {m[5]:.5f} rad off | ruckig / toppra "
              f"duration {m[4] / m[1]:.1f}x", flush=True)


if __name__ == "__main__":
    main()
