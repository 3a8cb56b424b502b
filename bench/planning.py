"""Planning latency per replanning call: DG-MAP as the kit runs it vs the `reference`
configuration (the released code's way with the same networks: DDPM 100, arms sampled one
after another, PyBullet checks pair by pair), on the SAME recorded planning states, in one run.

    python bench/planning.py                 # 3..8 arms, 3 states each, plus 6 episodes each way
    python bench/planning.py --episodes 0    # latency only

Planning states are recorded by running DG-MAP on hard test-namespace tasks and keeping the
world (its 2-frame history) at a few replanning calls. Both planners see each state with the
same seed. Success: both planners on the same small task set, with Wilson intervals.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

THREADS = next((a.split("=")[1] for a in sys.argv if a.startswith("--threads=")), "2")
os.environ.setdefault("OMP_NUM_THREADS", THREADS)
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from dgmap.world import tasks
from dgmap.world.env import World  # noqa: E402
from dgmap.planner import DGMAP, REFERENCE, PlannerConfig, run_episode  # noqa: E402
from dgmap.experiments.stats import wilson  # noqa: E402
from dgmap.models.train import load_checkpoint  # noqa: E402


def record_states(planner, n_arms: int, count: int, seed: int) -> list[tuple]:
    """(task, history) pairs: the world before ``count`` replanning calls of DG-MAP episodes."""
    out = []
    for task in tasks.generate_tasks(n_arms, "hard", count, seed=seed, split="test"):
        ep = run_episode(planner, task)
        steps = [c.step for c in ep.calls][:3] or [0]
        t = steps[len(out) % len(steps)]
        hist = ep.trajectory[max(0, t - 1):t + 1]
        out.append((task, hist))
    return out


def time_call(planner, task, hist, seed: int) -> float:
    with World(task) as world:
        world.set_history(hist)
        planner.reset(seed)
        t0 = time.perf_counter()
        planner.plan(world)
        return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoints", default="checkpoints")
    ap.add_argument("--profile", default="cpu")
    ap.add_argument("--states", type=int, default=3, help="recorded planning states per arm count")
    ap.add_argument("--arms", type=int, nargs="+", default=[3, 4, 5, 6, 7, 8])
    ap.add_argument("--episodes", type=int, default=6,
                    help="hard tasks for the success comparison (spread over the arm counts)")
    ap.add_argument("--threads", default=THREADS, help="torch threads for both (--threads=N)")
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    torch.set_num_threads(int(os.environ["OMP_NUM_THREADS"]))
    d = Path(args.checkpoints)
    single = load_checkpoint(d / f"single_{args.profile}.safetensors", "single").eval()
    dual = load_checkpoint(d / f"dual_{args.profile}.safetensors", "dual").eval()
    fast, ref = DGMAP(single, dual, PlannerConfig()), DGMAP(single, dual, REFERENCE)
    print(f"torch threads {torch.get_num_threads()}; kit: DDIM-{fast.config.denoise_steps}, all arms "
          f"in one batch, compiled checks; reference: DDPM-{REFERENCE.denoise_steps}, arm by arm, "
          f"PyBullet pair by pair; B = {fast.config.samples}")
    print(f"{'arms':>4} {'states':>6} {'kit s/call':>11} {'reference s/call':>17} {'ratio':>7}")
    for n in args.arms:
        states = record_states(fast, n, args.states, args.seed + n)
        kit = [time_call(fast, t, h, k) for k, (t, h) in enumerate(states)]
        refs = [time_call(ref, t, h, k) for k, (t, h) in enumerate(states)]
        print(f"{n:>4} {len(states):>6} {np.median(kit):>11.3f} {np.median(refs):>17.3f} "
              f"{np.median(refs) / np.median(kit):>6.1f}x", flush=True)
    if args.episodes:
        per = max(1, args.episodes // len(args.arms))
        task_set = [t for n in args.arms for t in tasks.generate_tasks(n, "hard", per,
                                                                       seed=args.seed + 100 + n,
                                                                       split="test")]
        for name, planner in (("kit", fast), ("reference", ref)):
            t0 = time.perf_counter()
            ok = sum(run_episode(planner, t).success for t in task_set)
            lo, hi = wilson(ok, len(task_set))
            print(f"success {name:>9}: {ok}/{len(task_set)} (Wilson 95% {lo:.2f}-{hi:.2f}) "
                  f"in {time.perf_counter() - t0:.0f} s", flush=True)


if __name__ == "__main__":
    main()
