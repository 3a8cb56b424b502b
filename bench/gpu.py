"""The paper profile on an accelerator: training steps per second of the paper-size networks
(down_dims [256, 512, 1024], batch 4096) and the latency of one 8-arm sampling call, on CUDA.

    python bench/gpu.py                              # on a machine with a CUDA GPU
    python bench/gpu.py --device cpu --profile smoke --steps 2   # the same code path, anywhere

Random batches of the model's shapes (the arithmetic does not depend on the data). Prints one
line per model and writes the figures as JSON to ``--out`` when given. Never a test dependency:
the suite runs its code on the CPU with the smoke profile only (tests/test_bench.py).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402

from dgmap.experiments import profiles  # noqa: E402
from dgmap.models.diffusion import DiffusionPolicy  # noqa: E402


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


SAMPLERS = (("ddim", 10), ("ddim", 4), ("ddpm", 100))


def measure(profile: str, model: str, device: torch.device, steps: int, batch: int | None,
            samplers=SAMPLERS) -> dict:
    config = profiles.train(profile, model)
    batch = batch or config.batch_size
    policy = DiffusionPolicy(config.model, 0.02).to(device)
    opt = torch.optim.AdamW(policy.net.parameters(), lr=config.lr, fused=True)
    obs = torch.rand(batch, config.model.cond_dim, device=device)
    act = (torch.rand(batch, config.model.horizon, 6, device=device) - 0.5) * 0.04
    for k in range(steps + 2):
        if k == 2:
            sync(device)
            t0 = time.perf_counter()
        loss = policy.compute_loss(obs, act)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    sync(device)
    rate = steps / (time.perf_counter() - t0)
    policy.eval()
    rows = torch.rand(80, config.model.cond_dim, device=device)   # 8 arms x B = 10
    out = {"model": model, "profile": profile, "down_dims": list(config.model.down_dims),
           "batch": batch, "train_steps_per_s": rate,
           "params_M": sum(p.numel() for p in policy.net.parameters()) / 1e6}
    for sampler, n in samplers:
        policy.sample(rows[:2], sampler=sampler, steps=n)                # warm-up
        sync(device)
        t0 = time.perf_counter()
        policy.sample(rows, sampler=sampler, steps=n, generator=None)
        sync(device)
        out[f"call_80_rows_{sampler}{n}_s"] = time.perf_counter() - t0
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--profile", default="paper")
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--batch", type=int, help="training batch (default: the profile's)")
    ap.add_argument("--out", help="write the figures here as JSON")
    args = ap.parse_args()
    device = torch.device(args.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise SystemExit("bench/gpu.py: no CUDA device here (use --device cpu to try the code path)")
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else platform.processor()
    print(f"{name}; torch {torch.__version__}; profile {args.profile}")
    results = []
    for model in ("single", "dual"):
        r = measure(args.profile, model, device, args.steps, args.batch)
        results.append(r)
        print(f"{model}: {r['params_M']:.1f} M parameters, {r['train_steps_per_s']:.2f} steps/s at batch "
              f"{r['batch']}; 80-row call: DDIM-10 {r['call_80_rows_ddim10_s']:.3f} s, DDIM-4 "
              f"{r['call_80_rows_ddim4_s']:.3f} s, DDPM-100 {r['call_80_rows_ddpm100_s']:.3f} s",
              flush=True)
    if args.out:
        Path(args.out).write_text(json.dumps({"device": name, "results": results}, indent=1))


if __name__ == "__main__":
    main()
