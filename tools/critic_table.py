"""The QL critics judged where the planner uses them: per state, best B of the pool vs random
vs cheapest, for the QL critics and their control critics without clearance features.

    python tools/critic_table.py --tasks DIR [DIR ...] [--per-arms 4] [--controls DIR]
                                 [--data data/cpu] [--out runs/tools/critic_table]

Judges the QL models of ``--checkpoints`` (default: the shipped cpu models in checkpoints/) and
the control critics of ``--controls`` (default: the same folder; notebook 08 trains them there
against its QL actors, :func:`dgmap.experiments.critics.train_control`). A missing control is
trained first, from ``--data``'s datasets (the rows the QL critic was trained on). Then runs
DG-MAP-QL on the first ``--per-arms`` tasks of each arm count of each folder (its buckets in
turn), recording every call's pools (:mod:`dgmap.experiments.critics`; resumable), and writes
``table.md`` and ``table.json`` per folder: each rule's colliding share with 95% intervals that
resample tasks, and its colliding picks against the exact distribution of a random pick of the
same pools. ``table.md`` names the critics it judged and whether each control was trained
against the actor it judges. The figures of docs/ql.md.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from itertools import zip_longest
from pathlib import Path

from dgmap.experiments import benchmark, critics, profiles
from dgmap.models import ql
from dgmap.world import tasks as tasks_mod


def control_critics(planner, profile: str, models: Path, controls: Path, data: Path) -> tuple[dict, list[str]]:
    """The control critic of each QL actor in ``models`` from ``controls`` (trained there when
    missing), and a line per critic saying which files were judged."""
    out, notes = {}, []
    for model, actor in (("single", planner.single), ("dual", planner.dual)):
        actor_path = models / f"{model}-ql_{profile}.safetensors"
        path = critics.control_path(controls / actor_path.name)
        if not path.exists():
            h = critics.train_control(data / model / "dataset.zarr", actor_path,
                                      profiles.get(profile).ql.config(model), out=path)
            print(f"control critic of {model}: held-out AUC {h['ranking_before']['auc']:.3f} before, "
                  f"{h['ranking_after']['auc']:.3f} after, {h['seconds']:.0f} s")
        out[model] = ql.load_critic(path, actor)
        against = {True: "trained against this actor", False: "trained against another actor",
                   None: "its history records no actor hash (trained before notebook 08 made the "
                         "controls): not known to be this actor's"}[critics.trained_against(path, actor_path)]
        notes += [f"- {model}: QL critic `{ql.critic_path(actor_path)}` of the actor `{actor_path}`",
                  f"- {model}: control critic `{path}`, {against}"]
    return out, notes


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
    parser.add_argument("--checkpoints", default=None, help="folder of the QL models "
                        "(default: the shipped checkpoints/)")
    parser.add_argument("--controls", default=None, help="folder of the control critics "
                        "(default: --checkpoints)")
    parser.add_argument("--data", default="data/cpu", help="the profile's datasets (to train a "
                        "missing control critic)")
    parser.add_argument("--profile", default="cpu")
    parser.add_argument("--out", default="runs/tools/critic_table")
    args = parser.parse_args()
    models = benchmark.checkpoint_folder(args.checkpoints)
    planner = benchmark.make_planner("dgmap-ql", models, args.profile)
    controls, notes = control_critics(planner, args.profile, models,
                                      Path(args.controls) if args.controls else models, Path(args.data))
    judged = {m: {"QL critic": planner.critics[m], "control critic": controls[m]} for m in ("single", "dual")}
    keep, pool = planner.config.samples, planner.config.ql_pool
    for folder in args.tasks:
        files = first_per_arms(Path(folder), args.per_arms)
        out = Path(args.out) / Path(folder).name
        arrays = critics.collect_states(planner, files, judged, out / "states")
        rows = {m: critics.table(arrays, m, keep) for m in ("single", "dual")}
        text = critics.markdown(rows, keep, pool)
        head = f"{len(files)} tasks of {folder}; the critics judged:\n\n" + "\n".join(notes)
        (out / "table.md").write_text(f"{head}\n\n{text}")
        (out / "table.json").write_text(json.dumps({"tasks": [p.name for p in files], "critics": notes,
                                                    "rows": rows}, indent=1))
        print(f"{head}\n\n{text}")


if __name__ == "__main__":
    main()
