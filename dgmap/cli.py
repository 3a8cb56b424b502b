"""The ``dgmap`` command line. Bad input exits non-zero with one line naming what is wrong."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from dgmap.errors import DgmapError


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _cmd_tasks(args) -> int:
    from tqdm import tqdm

    from dgmap import tasks

    out = Path(args.out)
    made = skipped = 0
    bar = tqdm(tasks.generate_tasks(args.arms, args.difficulty, args.count, args.seed, args.split),
               total=args.count, desc=f"{args.arms} arms, {args.difficulty}", unit="task",
               disable=args.quiet)
    for task in bar:
        path = out / f"{task.id}.json"
        if path.exists():  # made by an earlier, interrupted run: the same seed gives the same task
            skipped += 1
            continue
        tasks.save_task(task, out)
        made += 1
    if not args.quiet:
        print(f"{made} tasks written, {skipped} already there, in {out}")
    return 0


def _cmd_collect(args) -> int:
    from dgmap import collect

    cfg = collect.CollectConfig(kind=args.kind, seed=args.seed)
    command = "dgmap " + " ".join(sys.argv[1:]) if args.command_line is None else args.command_line
    path = collect.collect(cfg, args.episodes, args.out, workers=args.workers, backend=args.backend,
                           manifest=args.manifest, command=command, progress=not args.quiet)
    if not args.quiet:
        print(f"dataset: {path}")
    return 0


def _cmd_manifest(args) -> int:
    from dgmap import manifest

    if args.action == "verify":
        problems = manifest.verify(args.manifest, args.names or None)
        for name, problem in problems:
            print(f"DIFFERS {name}: {problem}")
        n = len(manifest.load(args.manifest)["artifacts"])
        print(f"{n - len(problems)} of {n} artifacts match {args.manifest}")
        return 1 if problems else 0
    entry = manifest.record(args.manifest, args.name, args.kind, args.path)
    print(f"recorded {entry['name']}: {entry['sha256'][:12]}... ({entry['bytes']} bytes)")
    return 0


def _cmd_train(args) -> int:
    from dataclasses import replace

    from dgmap import train

    cfg = train.profile(args.profile, args.model)
    overrides = {k: v for k, v in (("steps", args.steps), ("batch_size", args.batch_size),
                                   ("seed", args.seed)) if v is not None}
    if args.layout is not None:
        overrides["model"] = replace(cfg.model, layout=args.layout)
    if overrides:
        cfg = replace(cfg, **overrides)
    history = train.train(args.data, args.out, cfg, progress=not args.quiet, epochs=args.epochs)
    if not args.quiet:
        val = history["val"][-1][1] if history["val"] else float("nan")
        print(f"checkpoint: {args.out} ({history['seconds']:.0f} s, final train loss "
              f"{sum(history['loss'][-100:]) / len(history['loss'][-100:]):.4f}, validation {val:.4f})")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from dgmap import tasks

    parser = argparse.ArgumentParser(prog="dgmap", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("tasks", help="generate benchmark tasks (Ha et al.'s generator)")
    p.add_argument("--arms", type=_positive_int, required=True, help="arms per task")
    p.add_argument("--difficulty", choices=list(tasks.BUCKETS), required=True)
    p.add_argument("--count", type=_positive_int, required=True, help="tasks to make")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--split", choices=tasks.SPLITS, default="test",
                   help="seed namespace: train, val and test never share a task")
    p.add_argument("--out", required=True, help="folder for the task files (one JSON each)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(run=_cmd_tasks)

    from dgmap.collect import BACKENDS, KINDS

    p = sub.add_parser("collect", help="collect expert demonstrations (BiRRT) into a dataset")
    p.add_argument("--kind", choices=KINDS, required=True)
    p.add_argument("--episodes", type=_positive_int, required=True, help="demonstrations to keep")
    p.add_argument("--workers", type=_positive_int, default=1)
    p.add_argument("--backend", choices=BACKENDS, default="process",
                   help="ray: the cluster at RAY_ADDRESS if set, else a local one")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="collection folder (shards, dataset.zarr)")
    p.add_argument("--manifest", default="data_manifest.json",
                   help="manifest to record the dataset in ('' for none)")
    p.add_argument("--command-line", default=None, help=argparse.SUPPRESS)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(run=_cmd_collect)

    p = sub.add_parser("train", help="train a diffusion model on a demonstration dataset")
    p.add_argument("--model", choices=["single", "dual"], required=True)
    p.add_argument("--profile", choices=["smoke", "cpu", "paper"], default="cpu")
    p.add_argument("--data", required=True, help="dataset.zarr (collect --kind single|dual)")
    p.add_argument("--out", required=True, help="checkpoint path (.safetensors)")
    p.add_argument("--layout", choices=["paper", "goal"], default=None,
                   help="observation layout (default: the profile's)")
    p.add_argument("--steps", type=_positive_int, default=None)
    p.add_argument("--epochs", type=float, default=None, help="instead of --steps")
    p.add_argument("--batch-size", type=_positive_int, default=None)
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(run=_cmd_train)

    p = sub.add_parser("manifest", help="check or add artifacts of data_manifest.json")
    p.add_argument("action", choices=["verify", "add"])
    p.add_argument("names", nargs="*", help="verify: only these artifacts")
    p.add_argument("--manifest", default="data_manifest.json")
    p.add_argument("--name", help="add: the artifact's name")
    p.add_argument("--kind", default="run", help="add: tasks, dataset, checkpoint or run")
    p.add_argument("--path", help="add: the file or folder")
    p.set_defaults(run=_cmd_manifest)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except DgmapError as e:
        print(f"dgmap {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"dgmap {args.command}: interrupted; finished files are kept, rerun to resume",
              file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
