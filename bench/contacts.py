"""How many contacts a state-only check misses on executed benchmark trajectories.

    python bench/contacts.py RUN_DIR [RUN_DIR ...]

Every ``trajectories/*.npz`` of the run folders (``dgmap benchmark`` writes them) is replayed
through the kit's checker twice: states only (:func:`dgmap.world.collision.first_collision` per state)
and continuously (:func:`dgmap.world.collision.first_motion_collision` per step, the motion between
two states included). Prints, over all steps and episodes: steps whose state is in contact,
steps whose end states are free but whose motion is not (what checking states alone misses),
and the episodes with each. Useful on trajectories executed by an older, state-only world.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from dgmap.world import collision


def contacts(trajectory: np.ndarray, base_poses: np.ndarray) -> tuple[int, int]:
    """(states in contact, motions in contact between free states) of ``trajectory`` (T, N, 6)."""
    segs = collision.arm_segments(trajectory, base_poses)                   # (T, N, C, 2, 3)
    state_hit = np.array([collision.first_collision(s[:, None]) is not None for s in segs])
    between = 0
    for t in range(len(trajectory) - 1):
        if state_hit[t] or state_hit[t + 1]:
            continue
        path = np.swapaxes(trajectory[t:t + 2], 0, 1)                       # (N, 2, 6)
        between += collision.first_motion_collision(path, base_poses) is not None
    return int(state_hit.sum()), between


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="benchmark run folders (with trajectories/)")
    args = ap.parse_args(argv)
    files = sorted(f for run in args.runs for f in Path(run).glob("trajectories/*.npz"))
    if not files:
        raise SystemExit(f"no trajectories/*.npz under {', '.join(args.runs)}")
    steps = states = between = ep_states = ep_between = 0
    for f in files:
        with np.load(f) as z:
            traj, bases = z["trajectory"], z["base_poses"]
        s, b = contacts(traj, bases)
        steps += len(traj) - 1
        states, between = states + s, between + b
        ep_states += s > 0
        ep_between += b > 0 and s == 0
    print(f"{len(files)} trajectories, {steps} steps, current collision model ({collision.__name__})")
    print(f"states in contact: {states} (in {ep_states} episodes)")
    print(f"motions in contact between two free states: {between} "
          f"(in {ep_between} episodes with no state contact at all)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
