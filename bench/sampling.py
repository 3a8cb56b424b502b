"""Time to denoise the candidates of one replanning call: 8 arms x 10 = 80 samples in one batch.

For the `cpu` and the `paper` network (untrained weights: the arithmetic is the same), with the
full DDPM chain (100 steps) and with DDIM at the kit's default step count, side by side in one
run. Run: ``python bench/sampling.py`` (``--threads``, ``--reps``, ``--models``).
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import torch

from dgmap.models import train
from dgmap.models.diffusion import DiffusionPolicy

DDIM_STEPS = 10


def time_sampling(policy: DiffusionPolicy, batch: int, sampler: str, steps: int, reps: int) -> float:
    obs = torch.randn(batch, policy.config.cond_dim)
    policy.sample(obs[:2], sampler=sampler, steps=2)  # warm-up
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        policy.sample(obs, sampler=sampler, steps=steps, generator=torch.Generator().manual_seed(0))
        times.append(time.perf_counter() - t0)
    return sorted(times)[len(times) // 2]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--arms", type=int, default=8)
    ap.add_argument("--samples", type=int, default=10)
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--models", nargs="+", default=["single", "dual"])
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    batch = args.arms * args.samples
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__} "
          f"({args.threads} threads); batch {batch} = {args.arms} arms x {args.samples} samples")
    print(f"{'profile':8s} {'model':7s} {'down_dims':18s} {'params':>8s} {'DDPM-100':>10s} "
          f"{'DDIM-' + str(DDIM_STEPS):>10s} {'ratio':>6s}")
    for name in ("cpu", "paper"):
        for model in args.models:
            cfg = train.profile(name, model).model
            policy = DiffusionPolicy(cfg, max_joint_step=0.02).eval()
            n = sum(p.numel() for p in policy.parameters()) / 1e6
            ddpm = time_sampling(policy, batch, "ddpm", 100, args.reps)
            ddim = time_sampling(policy, batch, "ddim", DDIM_STEPS, args.reps)
            print(f"{name:8s} {model:7s} {str(list(cfg.down_dims)):18s} {n:7.1f}M {ddpm:9.2f}s "
                  f"{ddim:9.3f}s {ddpm / ddim:5.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
