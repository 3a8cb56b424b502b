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
