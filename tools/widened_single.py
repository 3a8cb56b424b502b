"""A candidate single-arm model (and its one-step student) from demonstrations widened with goals
drawn by Ha et al.'s recipe, at a profile's scale, beside the shipped models (docs/tasks.md):

    python tools/widened_single.py --out /tmp/cand [--share 0.25] [--profile cpu]

Copies the shipped checkpoints into OUT/ckpt, collects the profile's single-arm demonstrations
with ``theirs_goals=SHARE`` into OUT/data/single, trains the single-arm model as notebook 02 does
and distils its student, both written over the copies in OUT/ckpt; then
``dgmap benchmark --checkpoints OUT/ckpt ...`` measures it (the dual-arm model is the shipped one).
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dgmap.data import collect  # noqa: E402
from dgmap.experiments import benchmark, profiles  # noqa: E402
from dgmap.models import distil, train  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--share", type=float, default=0.25)
    ap.add_argument("--profile", default="cpu", choices=["smoke", "cpu", "paper"])
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    prof = profiles.get(args.profile)
    root = Path(args.out)
    ckpt = root / "ckpt"
    ckpt.mkdir(parents=True, exist_ok=True)
    for f in profiles.shipped_checkpoints().glob("*"):
        if not (ckpt / f.name).exists():
            shutil.copy(f, ckpt / f.name)
    t0 = time.time()
    cfg = collect.CollectConfig(kind="single", seed=0, theirs_goals=args.share)
    data = collect.collect(cfg, prof.collect.single, root / "data" / "single", workers=args.workers)
    paths = benchmark.checkpoint_paths(ckpt, prof.models)
    fp32 = root / f"single_{prof.models}-fp32.safetensors"
    train.train(data, fp32, prof.train.config("single"))
    train.save_checkpoint(paths["single"], train.load_checkpoint(fp32, model="single"), half=True,
                          data_path=data)
    student = root / f"single-1step_{prof.models}-fp32.safetensors"
    distil.distil(paths["single"], data, student, prof.train.student)
    train.save_checkpoint(paths["single-1step"], train.load_checkpoint(student, model="single"),
                          half=True, data_path=data)
    print(f"{(time.time() - t0) / 60:.1f} min; models in {ckpt}")


if __name__ == "__main__":
    main()
