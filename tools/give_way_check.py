"""Does the dual-arm model back off where its give-way demonstrations do?

    python tools/give_way_check.py DUAL_DATA DUAL_MODEL [--single SINGLE_MODEL]

DUAL_DATA: a dual dataset.zarr; DUAL_MODEL: a dual-arm checkpoint. Prints (1) how the expert's
first labelled action of each give-way episode relates to the last lead-in step (straight back:
cosine with its negative above 0.9; a wait; anything else), (2) the same for the model's sampled
first action on 200 of those hand-over windows of its own data, and, with ``--single``, (3) the
two models' collision rates with the other arm on 40 give-way states regenerated from the
training seed (0) beside 40 held-out ones. The figures of docs/data.md, "Why the dual-arm model
does not back off".
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from dgmap.data import collect, dataset
from dgmap.data.collect import CollectConfig
from dgmap.experiments import evaluation
from dgmap.models.train import load_checkpoint, window_observations
from dgmap.models.windows import Windows

BACK = 0.9


def cosine(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a * b).sum(-1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1) + 1e-12)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data")
    parser.add_argument("dual")
    parser.add_argument("--single", default=None)
    args = parser.parse_args()
    dual = load_checkpoint(args.dual, model="dual")
    data = dataset.load_dataset(args.data)
    windows = Windows(data, dual.config)
    first = np.nonzero(windows.after_lead == 0)[0]          # hand-over windows (labelled streams)
    obs = window_observations(windows, first)
    width = dual.config.frame_width // dual.config.arms
    ego_now = dual.config.frame_width + width                 # frames: [other | ego](t-1), then (t)
    lead = obs[:, ego_now:ego_now + 6] - obs[:, width:width + 6]
    label = windows.actions(first)[:, 0]
    back = cosine(label, -lead) > BACK
    wait = np.abs(label).max(-1) < 1e-4
    print(f"expert, {len(first)} hand-overs: back off {back.mean():.2f}, wait {wait.mean():.2f}, "
          f"other {1 - back.mean() - wait.mean():.2f}")
    pick = first[:200]
    sampled = dual.sample(torch.as_tensor(window_observations(windows, pick)), steps=10,
                          generator=torch.Generator().manual_seed(0)).numpy()
    c = cosine(sampled[:, 0], -lead[:200])
    print(f"model, {len(pick)} of them: mean cosine of its first action with the back-off on the "
          f"expert's back-off rows {c[back[:200]].mean():.2f}, samples that back off {(c > BACK).mean():.2f}")
    if args.single:
        single = load_checkpoint(args.single, model="single")
        held = evaluation.conflict_states(40)
        collect.HELDOUT_SEED = 0   # the same generator under the training data's seed
        cfg = CollectConfig(kind="dual", seed=0, dual_free_keep=0.0, dual_variants=(0.0, 0.0, 0.0, 1.0))
        own = [(t, max(k, 1), s) for t, s, k in collect.conflict_demonstrations(40, cfg=cfg)]
        for name, picks in (("training seed", own), ("held out", held)):
            print(name, evaluation.collision_rates(single, dual, picks))


if __name__ == "__main__":
    main()
