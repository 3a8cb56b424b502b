"""Does the segment critic tell colliding segments from free ones, with and without clearances?

    python tools/critic_ranking.py [--demos 16] [--steps 300 600 1000 2000] [--model dual]

Collects ``--demos`` give-way demonstrations (the Repair situation, seed 3, as
``tests/test_ql.py`` does; ``--model single`` takes plain single-arm ones), builds the critic's
data on three quarters of them and a held-out set on the rest (:func:`dgmap.models.ql.critic_data`,
3 perturbed segments per window), and trains three critics side by side on the same batches: the
plain MLP on (observation, segment), one that also sees the segment's clearances
(``CriticConfig.geometry``) and one with a head on the clearances alone (``CriticConfig.head``). Prints the AUC of held-out colliding against free segments, and on
the training rows, after each of ``--steps``. The figures of docs/ql.md.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from dgmap.data import collect, dataset
from dgmap.data.collect import CollectConfig
from dgmap.models import ql
from dgmap.models.diffusion import DiffusionPolicy, ModelConfig
from dgmap.models.train import window_observations
from dgmap.models.windows import Windows, split_streams


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--demos", type=int, default=16)
    parser.add_argument("--steps", type=int, nargs="+", default=[300, 600, 1000, 2000])
    parser.add_argument("--model", choices=("single", "dual"), default="dual")
    parser.add_argument("--out", default="runs/tools/critic_ranking")
    args = parser.parse_args()
    torch.manual_seed(0)
    if args.model == "dual":
        cfg = CollectConfig(kind="dual", seed=3, dual_free_keep=0.0, dual_variants=(0.0, 0.0, 0.0, 1.0),
                            shard_size=4)
    else:
        cfg = CollectConfig(kind="single", seed=3, shard_size=4)
    t0 = time.perf_counter()
    data = dataset.load_dataset(collect.collect(cfg, args.demos, f"{args.out}/{args.model}", progress=False))
    mc = ModelConfig(model=args.model, down_dims=(32, 64, 128))
    train_s, val_s = split_streams(data, 0.25, 0)
    w_train, w_val = Windows(data, mc, train_s), Windows(data, mc, val_s)
    qc = ql.QLConfig(perturbed=3)
    train, val = ql.critic_data(data, w_train, 10_000, qc), ql.critic_data(data, w_val, 10_000, qc)
    print(f"{args.demos} {args.model} demonstrations, critic rows: {len(train)} training "
          f"({(train.kind == 2).mean():.1%} colliding), {len(val)} held out "
          f"({(val.kind == 2).mean():.1%}); {time.perf_counter() - t0:.0f} s")
    policy = DiffusionPolicy(mc, 0.02)
    policy.fit_normaliser(torch.from_numpy(window_observations(w_train, np.arange(len(w_train)))))
    fits = {}
    names = {(False, False): "plain MLP", (True, False): "clearances as inputs, no head",
             (True, True): "clearances and their own head"}
    for geometry, head in names:
        torch.manual_seed(0)
        critic = ql.SegmentCritic(policy, ql.CriticConfig(hidden=(128, 128), geometry=geometry, head=head))
        fits[geometry, head] = ql.CriticFit(critic, train, lr=1e-3, batch_size=128, seed=0)
    print("| critic | steps | TD loss (last 50) | AUC, training rows | AUC, held out | s per step |")
    print("|---|---|---|---|---|---|")
    done, losses, seconds = 0, {g: [] for g in fits}, {g: 0.0 for g in fits}
    for target in sorted(args.steps):
        for g, fit in fits.items():
            t = time.perf_counter()
            losses[g] += [fit.step() for _ in range(target - done)]
            seconds[g] += time.perf_counter() - t
            tr, va = ql.ranking(fit.critic, fit.data), ql.ranking(fit.critic, val.with_clearances(fit.critic))
            name = names[g]
            print(f"| {name} | {target} | {np.mean(losses[g][-50:]):.5f} | {tr['auc']:.3f} | "
                  f"{va['auc']:.3f} | {seconds[g] / target:.4f} |", flush=True)
        done = target


if __name__ == "__main__":
    main()
