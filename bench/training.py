"""Training throughput: optimiser steps per second of one diffusion model, as `dgmap train` runs
them now (fused AdamW) and as it ran them before (AdamW's default), side by side in one run,
with each step's split; and two ways measured and not taken: the sampling engine's Mish (with
its own gradient) and bf16 autocast.

    python bench/training.py                       # the cpu profile's single-arm model, batch 256
    python bench/training.py --data data/cpu/single_arm.h5   # also time drawing real batches

The arithmetic does not depend on the data, so batches are random tensors of the model's shapes;
``--data`` adds the time to draw and convert a batch of real windows (what `dgmap train` does
before every step).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn  # noqa: E402

from dgmap.experiments import profiles  # noqa: E402
from dgmap.models.diffusion import DiffusionPolicy  # noqa: E402
from dgmap.models.engine import use_fast_mish  # noqa: E402

WAYS = {"before": dict(fast_mish=False, fused=False, bf16=False),
        "kit": dict(fast_mish=False, fused=True, bf16=False),
        "kit + engine Mish": dict(fast_mish=True, fused=True, bf16=False),
        "kit + bf16 autocast": dict(fast_mish=False, fused=True, bf16=True)}


def time_steps(config, way: dict, steps: int, seed: int = 0) -> dict[str, float]:
    """Seconds per step of forward, backward, optimiser and EMA, over ``steps`` steps (after 2
    warm-up steps)."""
    torch.manual_seed(seed)
    policy = DiffusionPolicy(config.model, 0.02)
    if way["fast_mish"]:
        use_fast_mish(policy.net)
    opt = torch.optim.AdamW(policy.net.parameters(), lr=config.lr, weight_decay=config.weight_decay,
                            fused=way["fused"])
    ema = AveragedModel(policy, multi_avg_fn=get_ema_multi_avg_fn(config.ema_decay), use_buffers=True)
    g = torch.Generator().manual_seed(seed)
    obs = torch.rand(config.batch_size, config.model.cond_dim, generator=g)
    act = (torch.rand(config.batch_size, config.model.horizon, 6, generator=g) - 0.5) * 0.04
    parts = dict(forward=0.0, backward=0.0, optimiser=0.0, ema=0.0)
    for k in range(steps + 2):
        t0 = time.perf_counter()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=way["bf16"]):
            loss = policy.compute_loss(obs, act)
        t1 = time.perf_counter()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        t2 = time.perf_counter()
        opt.step()
        t3 = time.perf_counter()
        ema.update_parameters(policy)
        t4 = time.perf_counter()
        if k >= 2:
            for name, dt in zip(parts, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
                parts[name] += dt / steps
    return parts


def time_batches(path: str, config, reps: int = 50) -> float:
    """Seconds to draw one batch of real windows as `dgmap train` does."""
    from dgmap.data import dataset as ds
    from dgmap.models.train import window_observations
    from dgmap.models.windows import Windows, split_streams

    data = ds.load_dataset(path, require=("obs", "action", "expert"))
    streams, _ = split_streams(data, config.val_fraction, config.seed)
    windows = Windows(data, config.model, streams)
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    for _ in range(reps):
        idx = rng.integers(0, len(windows), config.batch_size)
        torch.from_numpy(window_observations(windows, idx))
        torch.from_numpy(windows.actions(idx))
    return (time.perf_counter() - t0) / reps


def main(argv=None) -> dict[str, float]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--profile", default="cpu")
    ap.add_argument("--model", default="single", choices=("single", "dual"))
    ap.add_argument("--steps", type=int, default=20, help="timed steps per way")
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--data", help="a dataset file: also time drawing real batches")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    config = profiles.train(args.profile, args.model)
    print(f"{platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__} with "
          f"{args.threads} thread(s); {args.profile} {args.model} model "
          f"{list(config.model.down_dims)}, batch {config.batch_size}")
    print(f"{'way':>20} {'steps/s':>8} {'forward':>8} {'backward':>9} {'optimiser':>10} {'ema':>6}  (ms)")
    rate = {}
    for name, way in WAYS.items():
        parts = time_steps(config, way, args.steps)
        rate[name] = 1.0 / sum(parts.values())
        print(f"{name:>20} {rate[name]:>8.2f} " + " ".join(
            f"{parts[p] * 1e3:>{w}.0f}" for p, w in zip(parts, (8, 9, 10, 6))), flush=True)
    print(f"kit / before: {rate['kit'] / rate['before']:.2f}x; engine Mish / kit: "
          f"{rate['kit + engine Mish'] / rate['kit']:.2f}x; bf16 autocast / kit: "
          f"{rate['kit + bf16 autocast'] / rate['kit']:.2f}x")
    if args.data:
        print(f"drawing one batch of real windows: {time_batches(args.data, config) * 1e3:.1f} ms")
    return rate


if __name__ == "__main__":
    main()
