"""What the EMA's warm-up changes: one training run, three sets of weights.

    python tools/ema_check.py DATA --model dual [--steps 2000] [--single SINGLE] [--out DIR]

Trains the cpu profile's ``--model`` on the dataset DATA (``--steps`` optimiser steps, the
profile's batch, learning rate, schedule and focus) once, and keeps beside the raw weights two
averages of them: the fixed decay 0.999 from the first update (the kit's until 2026-12-17) and
the warm-up ``min(0.999, 1 - (1 + k) ** -0.75)`` (``TrainConfig.ema_power``). Prints each one's
validation loss every 250 steps and writes the three checkpoints to ``--out``. For the dual-arm
model with ``--single SINGLE``, also the collision rate of each one's ego segments with the
other arm on 100 held-out give-way states against SINGLE's (as ``dgmap conflicts`` counts it).
The figures of docs/models.md, "EMA weights".
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from dgmap.data import dataset as ds
from dgmap.experiments import evaluation, profiles
from dgmap.models import train as tr
from dgmap.models.windows import Windows, split_streams


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data")
    parser.add_argument("--model", choices=("single", "dual"), default="dual")
    parser.add_argument("--steps", type=int, default=None)
    parser.add_argument("--single", default=None)
    parser.add_argument("--states", type=int, default=100)
    parser.add_argument("--out", default="runs/tools/ema_check")
    args = parser.parse_args()
    config = profiles.train("cpu", args.model)
    if args.steps:
        config = replace(config, steps=args.steps)
    torch.manual_seed(config.seed)
    data = ds.load_dataset(args.data, require=("obs", "action", "expert"))
    max_joint_step = float(data.attrs["settings"]["world"]["max_joint_step"])
    train_streams, val_streams = split_streams(data, config.val_fraction, config.seed)
    windows = Windows(data, config.model, train_streams)
    val = Windows(data, config.model, val_streams)
    policy = tr.new_policy(config, windows, max_joint_step)
    averages = {"fixed 0.999": tr.ema_of(policy, 0.999), "warm-up": tr.ema_of(policy, 0.999, 0.75)}
    opt = torch.optim.AdamW(policy.net.parameters(), lr=config.lr, weight_decay=config.weight_decay,
                            fused=True)
    from diffusers.optimization import get_cosine_schedule_with_warmup

    sched = get_cosine_schedule_with_warmup(opt, config.warmup_steps, config.steps)
    draws = tr.WindowDraws(windows, config)
    print("| step | minutes | train loss (last 250) | val: fixed 0.999 | val: warm-up | val: raw |")
    print("|---|---|---|---|---|---|")
    t0, losses = time.perf_counter(), []
    for step in range(config.steps):
        idx = draws.next()
        loss = policy.compute_loss(torch.from_numpy(tr.window_observations(windows, idx)),
                                   torch.from_numpy(windows.actions(idx)))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        for ema in averages.values():
            ema.update_parameters(policy)
        losses.append(loss.item())
        if (step + 1) % 250 == 0 or step + 1 == config.steps:
            v = [tr.validation_loss(m, val, seed=config.seed)
                 for m in (averages["fixed 0.999"].module, averages["warm-up"].module, policy)]
            print(f"| {step + 1} | {(time.perf_counter() - t0) / 60:.1f} | {np.mean(losses[-250:]):.4f} | "
                  + " | ".join(f"{x:.4f}" for x in v) + " |", flush=True)
    out = Path(args.out)
    weights = {"fixed 0.999": averages["fixed 0.999"].module, "warm-up": averages["warm-up"].module,
               "raw": policy}
    paths = {}
    for name, m in weights.items():
        paths[name] = tr.save_checkpoint(out / f"{args.model}_{name.replace(' ', '_')}.safetensors", m,
                                         data_path=args.data, extra={"train": config.to_dict()})
    if args.model == "dual" and args.single:
        single = tr.load_checkpoint(args.single, model="single")
        picks = evaluation.conflict_states(args.states, seed=0, progress=False)
        print(f"\n{len(picks)} held-out give-way states, 10 DDIM-10 segments per state and model:\n")
        print("| dual-arm weights | its collision rate | the single-arm model's | ratio |\n|---|---|---|---|")
        for name, p in paths.items():
            r = evaluation.collision_rates(single, tr.load_checkpoint(p, model="dual"), picks,
                                           samples=10, denoise_steps=10, seed=0)
            print(f"| {name} | {r['dual']:.3f} | {r['single']:.3f} | {r['dual'] / max(r['single'], 1e-9):.2f} |",
                  flush=True)


if __name__ == "__main__":
    main()
