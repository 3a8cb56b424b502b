"""Time to denoise the candidates of one 8-arm replanning call, side by side in one run: the
eager network (as Diffusion Policy writes it) against the kit's sampling engine
(dgmap.models.engine), at the earlier default (8 x 10 rows, DDIM-10), with the full DDPM chain,
and at the planner's default (8 x 5 rows, DDIM-4); and torch's Mish against the engine's.

For the `cpu` and the `paper` network (untrained weights: the arithmetic is the same).
Run: ``python bench/sampling.py`` (``--threads``, ``--reps``, ``--models``, ``--profiles``).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402

from dgmap.experiments import profiles  # noqa: E402
from dgmap.models import engine  # noqa: E402
from dgmap.models.diffusion import DiffusionPolicy  # noqa: E402
from dgmap.planner import PlannerConfig  # noqa: E402


def time_sampling(policy: DiffusionPolicy, batch: int, sampler: str, steps: int, reps: int,
                  engine_name: str) -> float:
    """Median seconds of one ``sample`` call of ``batch`` rows."""
    obs = torch.randn(batch, policy.config.cond_dim)
    policy.sample(obs[:2], sampler=sampler, steps=2, engine=engine_name)  # warm-up
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        policy.sample(obs, sampler=sampler, steps=steps, generator=torch.Generator().manual_seed(0),
                      engine=engine_name)
        times.append(time.perf_counter() - t0)
    return sorted(times)[len(times) // 2]


def time_mish(reps: int = 200) -> tuple[float, float]:
    """Seconds per call of torch's Mish and the engine's on one 80 x 64 x 16 activation."""
    x = torch.randn(80, 64, 16) * 3
    out = []
    for fn in (F.mish, engine.mish):
        for _ in range(10):
            fn(x)
        t0 = time.perf_counter()
        for _ in range(reps):
            fn(x)
        out.append((time.perf_counter() - t0) / reps)
    return out[0], out[1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--arms", type=int, default=8)
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--models", nargs="+", default=["single", "dual"])
    ap.add_argument("--profiles", nargs="+", default=["cpu", "paper"])
    ap.add_argument("--no-ddpm", action="store_true", help="skip the DDPM-100 column")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__} "
          f"({args.threads} threads); {args.arms} arms")
    torch_mish, fast_mish = time_mish()
    print(f"Mish on 80 x 64 x 16: torch {torch_mish * 1e6:.0f} us, engine {fast_mish * 1e6:.0f} us "
          f"({torch_mish / fast_mish:.1f}x)")
    kit = PlannerConfig()
    default = f"B={kit.samples} DDIM-{kit.denoise_steps} fast"
    cols = [("DDPM-100 eager", 10, "ddpm", 100, "eager"), ("DDIM-10 eager", 10, "ddim", 10, "eager"),
            ("DDIM-10 fast", 10, "ddim", 10, "fast"),
            (default, kit.samples, kit.sampler, kit.denoise_steps, kit.engine)]
    if args.no_ddpm:
        cols = cols[1:]
    print(f"{'profile':8s} {'model':7s} {'params':>8s} " + " ".join(f"{c[0]:>16s}" for c in cols)
          + f" {'engine':>7s} {'default':>8s}")
    for name in args.profiles:
        for model in args.models:
            cfg = profiles.train(name, model).model
            policy = DiffusionPolicy(cfg, max_joint_step=0.02).eval()
            n = sum(p.numel() for p in policy.parameters()) / 1e6
            t = {c[0]: time_sampling(policy, args.arms * c[1], c[2], c[3], args.reps, c[4])
                 for c in cols}
            print(f"{name:8s} {model:7s} {n:7.1f}M " + " ".join(f"{t[c[0]]:>15.3f}s" for c in cols)
                  + f" {t['DDIM-10 eager'] / t['DDIM-10 fast']:>6.2f}x"
                  + f" {t['DDIM-10 eager'] / t[default]:>7.1f}x", flush=True)
    print(f"engine: DDIM-10 eager / DDIM-10 fast; default: DDIM-10 eager at B = 10 / the kit's "
          f"default ({default})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
