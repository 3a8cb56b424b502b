"""The QL critics judged where the planner uses them: per state, best B of the pool vs random
vs cheapest, for the QL critics and their control critics without clearance features.

    python tools/critic_table.py --tasks DIR [DIR ...] [--per-arms 4] [--data data/cpu]
                                 [--out runs/tools/critic_table]

Trains each control critic first when it is not in ``--controls`` (``ql.train_critic`` with
``CriticConfig(geometry=False, head=False)``, the profile's QL settings, on ``--data``'s
datasets: the rows the QL critic was trained on), then runs DG-MAP-QL (the shipped cpu models)
on the first ``--per-arms`` tasks of each arm count of each folder (its buckets in turn), recording every call's pools
(:mod:`dgmap.experiments.critics`; resumable), and writes ``table.md`` and ``table.json`` per
folder. The figures of docs/ql.md.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from dataclasses import replace
from itertools import zip_longest
from pathlib import Path

from dgmap.experiments import benchmark, critics, profiles
from dgmap.models import ql
from dgmap.world import tasks as tasks_mod


def control_critics(planner, profile: str, data: Path, folder: Path) -> dict:
    out = {}
    for model, actor in (("single", planner.single), ("dual", planner.dual)):
        path = folder / f"{model}-ql_{profile}-control-critic.safetensors"
        if not path.exists():
            cfg = profiles.get(profile).ql.config(model)
            cfg = replace(cfg, critic=replace(cfg.critic, geometry=False, head=False))
            h = ql.train_critic(data / model / "dataset.zarr",
                                profiles.shipped_checkpoints() / f"{model}-ql_{profile}.safetensors",
                                path, cfg)
            print(f"control critic of {model}: held-out AUC {h['ranking_before']['auc']:.3f} before, "
                  f"{h['ranking_after']['auc']:.3f} after, {h['seconds']:.0f} s")
        out[model] = ql.load_critic(path, actor)
    return out


def first_per_arms(folder: Path, k: int) -> list[Path]:
    """The first ``k`` tasks of each arm count, taken in turn from its buckets (the files of a
    benchmark set sort easy first)."""
    cells = defaultdict(list)
    for path in sorted(Path(folder).glob("*.json")):
        task = tasks_mod.load_task(path)
        cells[task.n_arms, task.bucket].append(path)
    out = []
    for n in sorted({n for n, _ in cells}):
        turns = zip_longest(*(cells[key] for key in sorted(cells) if key[0] == n))
        out += [p for row in turns for p in row if p is not None][:k]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", required=True, help="folders of task files")
    parser.add_argument("--per-arms", type=int, default=4)
    parser.add_argument("--data", default="data/cpu", help="the profile's datasets (control critics)")
    parser.add_argument("--controls", default=None, help="folder of the control critics "
                        "(default: the shipped checkpoints/)")
    parser.add_argument("--profile", default="cpu")
    parser.add_argument("--out", default="runs/tools/critic_table")
    args = parser.parse_args()
    planner = benchmark.make_planner("dgmap-ql", None, args.profile)
    controls = control_critics(planner, args.profile, Path(args.data),
                               Path(args.controls) if args.controls else profiles.shipped_checkpoints())
    judged = {m: {"QL critic": planner.critics[m], "control critic": controls[m]} for m in ("single", "dual")}
    keep, pool = planner.config.samples, planner.config.ql_pool
    for folder in args.tasks:
        files = first_per_arms(Path(folder), args.per_arms)
        out = Path(args.out) / Path(folder).name
        arrays = critics.collect_states(planner, files, judged, out / "states")
        rows = {m: critics.table(arrays, m, keep) for m in ("single", "dual")}
        text = critics.markdown(rows, keep, pool)
        (out / "table.md").write_text(f"{len(files)} tasks of {folder}\n\n{text}")
        (out / "table.json").write_text(json.dumps({"tasks": [p.name for p in files], "rows": rows}, indent=1))
        print(f"{folder}: {len(files)} tasks\n{text}")


if __name__ == "__main__":
    main()
