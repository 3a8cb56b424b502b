"""The ``dgmap`` command line. Bad input exits non-zero with one line naming what is wrong."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from dgmap.errors import DgmapError
from dgmap.io import atomic_write_text


def _int_at_least(low: int):
    """An argparse type: an integer of at least ``low``, or one clear error."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"must be at least {low}, got {value}")
        return value

    return parse


_positive_int, _nonnegative_int = _int_at_least(1), _int_at_least(0)


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"expected more than 0 seconds, got {text}")
    return value


def _latency(text: str):
    """--latency: 'measured' or seconds, at least 0."""
    if text == "measured":
        return text
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds or 'measured', got {text!r}") from None
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"expected at least 0 seconds, got {text}")
    return value


def _cmd_tasks(args) -> int:
    from tqdm import tqdm

    from dgmap.world import tasks

    out = Path(args.out)
    made = skipped = 0
    if args.dynamic and args.suite != "benchmark":
        raise DgmapError("--dynamic makes benchmark tasks with a moving target; the conflict suite is static")
    if args.suite == "conflict":
        from dgmap.experiments import suites

        draw = suites.conflict_tasks(args.arms, args.difficulty, args.count, args.seed, args.split)
        for task in draw.kept:
            tasks.save_task(task, out)
        if not args.quiet:
            print(f"{len(draw.kept)} conflict tasks in {out}: kept {len(draw.kept)} of {draw.drawn} "
                  f"drawn ({draw.share:.2f}; {draw.no_conflict} without a conflict, "
                  f"{draw.no_plan} without an expert plan)")
        if len(draw.kept) < args.count:
            raise DgmapError(f"only {len(draw.kept)} of {args.count} conflict tasks in {draw.drawn} draws")
        return 0
    bar = tqdm(tasks.generate_tasks(args.arms, args.difficulty, args.count, args.seed, args.split,
                                    dynamic=args.dynamic),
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


DEFAULT_MANIFEST = "data_manifest.json"
CHECKPOINTS_HELP = "folder of the models (default: the kit's shipped checkpoints/, wherever you run)"


def _cmd_collect(args) -> int:
    from dgmap.data import collect
    from dgmap import manifest

    cfg = collect.CollectConfig(kind=args.kind, seed=args.seed)
    command = "dgmap " + " ".join(sys.argv[1:]) if args.command_line is None else args.command_line
    target = args.manifest
    if target is None:  # the project's manifest, for outputs inside the project only
        target = DEFAULT_MANIFEST
        if manifest.relative_path(target, args.out) is None:
            target = None
            print(f"dgmap collect: {args.out} lies outside this project ({Path.cwd()}): the "
                  f"dataset is not recorded in {DEFAULT_MANIFEST}", file=sys.stderr)
    path = collect.collect(cfg, args.episodes, args.out, workers=args.workers, backend=args.backend,
                           manifest=target or None, command=command, progress=not args.quiet)
    if not args.quiet:
        print(f"dataset: {path}")
    return 0


def _cmd_manifest(args) -> int:
    from dgmap import manifest

    if args.action == "verify":
        problems = manifest.verify(args.manifest, args.names or None)
        for name, status, detail in problems:
            print(f"{status.upper()} {name}: {detail}")
        n = len(manifest.entries(args.manifest, args.names or None))
        missing = sum(p.status == manifest.MISSING for p in problems)
        differ = len(problems) - missing
        print(f"{n - len(problems)} of {n} artifacts match {args.manifest}; {missing} not made "
              f"yet, {differ} differ")
        return 1 if differ else 0  # an artifact not made yet is no mismatch (a fresh clone)
    entry = manifest.record(args.manifest, args.name, args.kind, args.path)
    print(f"recorded {entry['name']}: {entry['sha256'][:12]}... ({entry['bytes']} bytes)")
    return 0


def train_config(profile: str, model: str, steps: int | None = None, epochs: float | None = None):
    """The profile's training of ``model`` with an explicit ``steps`` or ``epochs`` over the
    profile's own schedule (the paper profile's 100 epochs would otherwise recompute the steps
    and override ``--steps``); both at once is refused."""
    from dataclasses import replace

    from dgmap.experiments import profiles

    if steps is not None and epochs is not None:
        raise DgmapError("--steps and --epochs: give one of them")
    cfg = profiles.train(profile, model)
    if steps is not None:
        return replace(cfg, steps=steps, epochs=None)
    if epochs is not None:
        return replace(cfg, epochs=epochs)
    return cfg


def _cmd_train(args) -> int:
    from dataclasses import replace

    from dgmap.experiments import profiles
    from dgmap.models import train

    if args.model.startswith("baseline"):
        from dgmap.experiments import baselines, dagger

        cfg = profiles.baseline(args.profile, args.model)
        overrides = {k: v for k, v in (("steps", args.steps), ("batch_size", args.batch_size),
                                       ("seed", args.seed), ("quat_convention", args.quat_convention))
                     if v is not None}
        cfg = replace(cfg, **overrides)
        if args.model.endswith("-bc"):
            if args.init:
                raise DgmapError("--init: a clone starts from nothing (--init is for baseline-ld|-ed: "
                                 "the clone DAgger starts from)")
            log = baselines.train_bc(args.data, args.out, cfg, progress=not args.quiet)
            if not args.quiet:
                print(f"checkpoint: {args.out} ({log['seconds']:.0f} s, final loss {log['loss'][-1][1]:.4f})")
            return 0
        rounds = profiles.dagger(args.profile, args.model)
        rounds = replace(rounds, **{k: v for k, v in (("workers", args.workers), ("rounds", args.rounds),
                                                      ("seed", args.seed)) if v is not None})
        result = dagger.run(args.model, args.data, args.out, cfg, rounds, init=args.init,
                            progress=not args.quiet)
        if not args.quiet:
            print(dagger.rounds_table(result["rounds"]))
            print(f"checkpoint: {args.out} (round {result['chosen_round']}, the best held-out); "
                  f"rounds: {args.out}.dagger.json")
        return 0

    if args.model.endswith("-ql"):
        from dgmap.experiments.benchmark import checkpoint_paths
        from dgmap.models import ql

        base = args.model[:-3]
        cfg = profiles.ql(args.profile, base)
        overrides = {k: v for k, v in (("steps", args.steps), ("batch_size", args.batch_size),
                                       ("seed", args.seed)) if v is not None}
        init = args.init or checkpoint_paths(profiles.shipped_checkpoints(), args.profile)[base]
        history = ql.train_ql(args.data, init, args.out, replace(cfg, **overrides),
                              progress=not args.quiet)
        if not args.quiet:
            r = history["ranking_after"]
            print(f"checkpoint: {args.out} and its critic {ql.critic_path(args.out)} "
                  f"({history['seconds']:.0f} s); held-out colliding segments ranked below free "
                  f"ones: {r.get('auc', float('nan')):.3f}")
        return 0

    cfg = train_config(args.profile, args.model, args.steps, args.epochs)
    overrides = {k: v for k, v in (("batch_size", args.batch_size), ("seed", args.seed)) if v is not None}
    model = {k: v for k, v in (("layout", args.layout), ("quat_convention", args.quat_convention))
             if v is not None}
    if model:
        overrides["model"] = replace(cfg.model, **model)
    if overrides:
        cfg = replace(cfg, **overrides)
    history = train.train(args.data, args.out, cfg, progress=not args.quiet)
    if not args.quiet:
        val = history["val"][-1][1] if history["val"] else float("nan")
        print(f"checkpoint: {args.out} ({history['seconds']:.0f} s, final train loss "
              f"{sum(history['loss'][-100:]) / len(history['loss'][-100:]):.4f}, validation {val:.4f})")
    return 0


def parse_option(item: str) -> tuple[str, object]:
    """``--option KEY=VALUE``: the value as JSON where it is JSON (5, 0.5, false, [1, 2]), else
    the text itself (ddpm, t_star)."""
    from dgmap.experiments.benchmark import BenchmarkError

    key, eq, value = item.partition("=")
    if not eq or not key:
        raise BenchmarkError(f"--option {item!r}: expected KEY=VALUE")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def _cmd_benchmark(args) -> int:
    from dgmap.experiments import benchmark

    options = dict(parse_option(item) for item in args.option or [])
    world = {k: v for k, v in (("dynamics", args.dynamics), ("max_steps", args.max_steps)) if v}
    if not args.dynamic and (args.latency is not None or args.replan_steps is not None):
        raise DgmapError("--latency and --replan-steps belong to the moving-target benchmark: add --dynamic")
    results = benchmark.run_benchmark(args.tasks, args.planner, args.out, args.workers,
                                      args.backend, args.checkpoints, args.profile, options, world or None,
                                      args.limit, not args.no_recheck, progress=not args.quiet,
                                      plan_budget=args.plan_budget, dynamic=args.dynamic,
                                      latency=args.latency, replan_steps=args.replan_steps)
    records = benchmark.read_results(results)
    if not args.quiet:
        kept, apart = benchmark.counted(records)
        ok = sum(r["success"] for r in kept)
        print(f"{results}: {ok}/{len(kept)} episodes succeeded"
              + (f" ({apart} more start in contact on the real meshes, counted apart)" if apart else ""))
    return 0


def _cmd_plan(args) -> int:
    from dgmap import api

    options = dict(parse_option(item) for item in args.option or [])
    result = api.plan(args.task, planner=args.planner, options=options, checkpoints=args.checkpoints,
                      profile=args.profile, max_steps=args.max_steps, recheck=not args.no_recheck,
                      record_search=args.record == "search")
    paths = result.save(args.out)
    r = result.record
    if args.export and r["success"]:
        retiming = {k: v for k, v in (("rate", args.rate), ("acceleration", args.acceleration)) if v}
        paths |= result.export(args.out, args.export, **retiming)
    elif args.export:
        print(f"{result.task.id}: not exported: the episode did not reach every target")
    what = "success" if r["success"] else f"failed: {(r['collision'] or {}).get('kind') or r['error'] or ('planning budget' if r.get('plan_budget_spent') else 'step limit')}"
    print(f"{result.task.id}: {what} in {r['steps']} steps ({r['calls']} planning calls, "
          f"median {r['plan_seconds_median'] or 0:.3f} s); wrote " + ", ".join(str(p) for p in paths.values()))
    return 0 if r["success"] else 1


def _cmd_conflicts(args) -> int:
    from dgmap.experiments import benchmark, evaluation
    from dgmap.models import train

    paths = benchmark.checkpoint_paths(args.checkpoints, args.profile)
    paths |= {m: Path(getattr(args, m)) for m in ("single", "dual") if getattr(args, m)}
    missing = [str(paths[m]) for m in ("single", "dual") if not paths[m].exists()]
    if missing:
        raise DgmapError(f"no checkpoint at {', '.join(missing)} (train them: make train)")
    models = {m: train.load_checkpoint(paths[m], model=m) for m in ("single", "dual")}
    picks = evaluation.conflict_states(args.states, seed=args.seed, progress=not args.quiet)
    rates = evaluation.collision_rates(models["single"], models["dual"], picks,
                                       samples=args.samples, denoise_steps=args.denoise_steps,
                                       seed=args.seed)
    print(f"{len(picks)} held-out conflict states, {rates['samples']} ego segments per model: "
          f"collision rate with the other arm: single-arm model {rates['single']:.3f}, "
          f"dual-arm model {rates['dual']:.3f} (ratio {rates['dual'] / max(rates['single'], 1e-9):.2f})")
    return 0


def _cmd_pickplace(args) -> int:
    from dgmap.pickplace import run

    config = run.PickPlaceConfig(seed=args.seed, max_steps=args.max_steps, scene=args.scene,
                                 objects_per_arm=args.objects_per_arm,
                                 **({} if args.no_progress_steps is None
                                    else {"no_progress_steps": args.no_progress_steps}))
    options = dict(parse_option(item) for item in args.option or [])
    results = run.run_pickplace(args.planner, args.trials, args.out, args.workers, args.backend,
                                args.checkpoints, args.profile, options=options, config=config,
                                progress=not args.quiet, trials_dir=args.trial_draws)
    from dgmap.experiments.benchmark import read_results

    s = run.summarise([r for r in read_results(results) if r["k"] < args.trials])
    lo, hi = s["wilson95"]
    print(f"{results}: {s['success']}/{s['trials']} trials binned every object "
          f"(Wilson 95% {lo:.3f}-{hi:.3f}); mean steps of successes {s['mean_steps']}; "
          f"failures {s['failures']}")
    return 0


def _cmd_tables(args) -> int:
    from dgmap.experiments import tables

    if args.paired:
        text = tables.paired_table(tables.load(args.results), *args.paired)
        path = Path(args.out) / f"paired-{args.paired[0]}-{args.paired[1]}.md"
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, text)
        if not args.quiet:
            print(text + str(path))
        return 0
    written = tables.render(args.results, args.out)
    if not args.quiet:
        print(tables.markdown_tables(tables.load(args.results)))
        print("\n".join(str(p) for p in written))
    return 0


def build_parser() -> argparse.ArgumentParser:
    from dgmap.world import tasks

    parser = argparse.ArgumentParser(prog="dgmap", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("tasks", help="generate benchmark tasks (Ha et al.'s generator)")
    p.add_argument("--arms", type=_positive_int, required=True, help="arms per task")
    p.add_argument("--difficulty", choices=[*tasks.BUCKETS, *tasks.EVAL_BUCKETS], required=True,
                   help="a paper bucket, or crowded (0.5, 1]: for evaluation only, never in the "
                        "training data")
    p.add_argument("--count", type=_positive_int, required=True, help="tasks to make")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--split", choices=tasks.SPLITS, default="test",
                   help="seed namespace: train, val and test never share a task")
    p.add_argument("--out", required=True, help="folder for the task files (one JSON each)")
    p.add_argument("--suite", choices=["benchmark", "conflict"], default="benchmark",
                   help="conflict: only the draws whose arms' own expert plans collide side by side")
    p.add_argument("--dynamic", action="store_true",
                   help="a moving target per arm, as Ha et al.'s create_task draws it: start, goal and "
                        "start_goal configurations; the target moves from start_goal to goal over 10 s "
                        "(dgmap benchmark --dynamic)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(run=_cmd_tasks)

    from dgmap.data.collect import KINDS
    from dgmap.runner import BACKENDS

    p = sub.add_parser("collect", help="collect expert demonstrations (BiRRT) into a dataset")
    p.add_argument("--kind", choices=KINDS, required=True)
    p.add_argument("--episodes", type=_positive_int, required=True, help="demonstrations to keep")
    p.add_argument("--workers", type=_positive_int, default=1)
    p.add_argument("--backend", choices=BACKENDS, default="process",
                   help="ray: the cluster at RAY_ADDRESS if set, else a local one")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="collection folder (shards, dataset.zarr)")
    p.add_argument("--manifest", default=None,
                   help="manifest to record the dataset in; it must hold --out in its folder "
                        "('' for none; default: data_manifest.json when --out lies inside the "
                        "current folder, else none)")
    p.add_argument("--command-line", default=None, help=argparse.SUPPRESS)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(run=_cmd_collect)

    p = sub.add_parser("train", help="train a diffusion model (or a baseline) on expert data")
    p.add_argument("--model", choices=["single", "dual", "single-ql", "dual-ql", "baseline-ld",
                                       "baseline-ed", "baseline-ld-bc", "baseline-ed-bc"],
                   required=True, help="baseline-ld|-ed: DAgger on the expert (the profile's "
                   "rounds after a clone); baseline-ld-bc|-ed-bc: the behaviour clone alone")
    p.add_argument("--profile", choices=["smoke", "cpu", "paper"], default="cpu")
    p.add_argument("--data", required=True,
                   help="single|dual: dataset.zarr; baselines: the data folder holding "
                        "single/, dual/ (and multi/ for baseline-ed)")
    p.add_argument("--out", required=True, help="checkpoint path (.safetensors; baselines .pt)")
    p.add_argument("--layout", choices=["paper", "goal"], default=None,
                   help="observation layout (default: the profile's)")
    from dgmap.world.observation import CONVENTION, QUAT_CONVENTIONS

    p.add_argument("--quat-convention", choices=QUAT_CONVENTIONS, default=None,
                   help=f"sign of the observation's quaternions (default {CONVENTION}; "
                        "w-positive: the kit's first, that of the shipped checkpoints)")
    p.add_argument("--init", default=None,
                   help="single-ql|dual-ql: the behaviour-cloned checkpoint to start from "
                        "(default: the shipped <model>_<profile>.safetensors); baseline-ld|-ed: "
                        "the clone DAgger starts from (default: one cloned first)")
    p.add_argument("--rounds", type=_nonnegative_int, default=None,
                   help="baseline-ld|-ed: DAgger rounds (default: the profile's)")
    p.add_argument("--workers", type=_positive_int, default=None,
                   help="baseline-ld|-ed: processes for the rollouts (default: the profile's)")
    p.add_argument("--steps", type=_positive_int, default=None,
                   help="optimiser steps (single-ql|dual-ql: the joint actor-critic steps)")
    p.add_argument("--epochs", type=float, default=None, help="instead of --steps")
    p.add_argument("--batch-size", type=_positive_int, default=None)
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(run=_cmd_train)

    from dgmap.experiments.benchmark import DEFAULT_LATENCY, MOVING_REPLAN_STEPS, PLANNERS

    p = sub.add_parser("benchmark", help="run a planner on every task of a folder (resumable)")
    p.add_argument("--tasks", required=True, help="folder of task files (dgmap tasks)")
    p.add_argument("--planner", required=True, metavar="NAME",
                   help=f"one of {', '.join(PLANNERS)}, or a planner of one's own: path/to/file.py:Class "
                        "or module:Class (docs/own_planner.md)")
    p.add_argument("--out", required=True, help="run folder: results.jsonl, trajectories/")
    p.add_argument("--workers", type=_positive_int, default=1)
    p.add_argument("--backend", choices=BACKENDS, default="process")
    p.add_argument("--checkpoints", default=None, help=CHECKPOINTS_HELP)
    p.add_argument("--profile", choices=["smoke", "cpu", "paper"], default="cpu",
                   help="which checkpoints: <model>_<profile>.safetensors")
    p.add_argument("--option", action="append", metavar="KEY=VALUE",
                   help="planner setting, e.g. samples=5, denoise_steps=20, sampler=ddpm, timeout=10")
    p.add_argument("--dynamics", choices=["kinematic", "position_control"], default=None)
    p.add_argument("--limit", type=_positive_int, default=None, help="only the first N tasks")
    p.add_argument("--plan-budget", type=_positive_float, default=None, metavar="SECONDS",
                   help="seconds of planning per episode, after which it ends unsolved "
                        "(notebook 09's rows; default: none)")
    p.add_argument("--max-steps", type=_positive_int, default=None,
                   help="control steps (20 Hz) per episode (default 400; 200 with --dynamic)")
    p.add_argument("--dynamic", action="store_true",
                   help="moving targets (Ha et al.'s dynamic benchmark; files of dgmap tasks --dynamic): "
                        "the world runs while the planner thinks (docs/moving.md)")
    p.add_argument("--latency", type=_latency, default=None, metavar="SECONDS|measured",
                   help=f"with --dynamic: seconds charged per call (default {DEFAULT_LATENCY}), or "
                        "measured: each call's own wall time (moves with the machine)")
    p.add_argument("--replan-steps", type=_positive_int, default=None,
                   help=f"with --dynamic: the next call is due after at most this many steps of a "
                        f"plan (default {MOVING_REPLAN_STEPS})")
    p.add_argument("--no-recheck", action="store_true",
                   help="skip the PyBullet re-check of every executed trajectory")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(run=_cmd_benchmark)

    p = sub.add_parser("plan", help="plan one task file (your own arms: docs/own_arms.md) and write the "
                                    "trajectory, the record and a Rerun recording")
    p.add_argument("task", help="a task file (Ha et al.'s base_link / ee_link poses; dgmap tasks writes them)")
    p.add_argument("--out", required=True, help="folder: trajectory.npz, record.json, task.json, episode.rrd")
    p.add_argument("--planner", default="dgmap", metavar="NAME",
                   help="as for dgmap benchmark (a built-in name or file.py:Class)")
    p.add_argument("--option", action="append", metavar="KEY=VALUE", help="as for dgmap benchmark")
    p.add_argument("--checkpoints", default=None, help=CHECKPOINTS_HELP)
    p.add_argument("--profile", choices=["smoke", "cpu", "paper"], default="cpu",
                   help="which models: <model>_<profile>.*")
    p.add_argument("--max-steps", type=_positive_int, default=400, help="control steps (20 Hz)")
    p.add_argument("--no-recheck", action="store_true", help="skip the PyBullet re-check on the meshes")
    p.add_argument("--record", choices=["search"], default=None,
                   help="search: the recording also holds every call's candidates, Repair's plans and "
                        "the contacts met in the search (larger; off by default)")
    p.add_argument("--export", choices=["csv"], default=None,
                   help="also write the trajectory for a controller, retimed under the joints' limits "
                        "and re-checked: trajectory.csv and trajectory.json (a JointTrajectory's fields)")
    p.add_argument("--rate", type=float, default=None, help="the export's samples per second (125)")
    p.add_argument("--acceleration", type=float, default=None,
                   help="the export's acceleration limit, rad/s^2 for every joint (1.4: URScript's movej)")
    p.set_defaults(run=_cmd_plan)

    p = sub.add_parser("conflicts", help="how often each model's ego segments hit the other arm "
                                         "on held-out dual-arm conflict states")
    p.add_argument("--checkpoints", default=None, help=CHECKPOINTS_HELP)
    p.add_argument("--profile", choices=["smoke", "cpu", "paper"], default="cpu",
                   help="which models: <model>_<profile>.safetensors")
    p.add_argument("--single", default=None, help="a single-arm checkpoint instead of the profile's")
    p.add_argument("--dual", default=None, help="a dual-arm checkpoint instead of the profile's")
    p.add_argument("--states", type=_positive_int, default=100)
    p.add_argument("--samples", type=_positive_int, default=10, help="B: segments per state")
    p.add_argument("--denoise-steps", type=_positive_int, default=10, help="DDIM steps")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(run=_cmd_conflicts)

    from dgmap.pickplace.run import PLANNERS as PP_PLANNERS

    p = sub.add_parser("pickplace", help="4-arm pick-and-place trials into one tote (Table 4; resumable)")
    p.add_argument("--planner", choices=PP_PLANNERS, required=True)
    p.add_argument("--trials", type=_positive_int, required=True)
    p.add_argument("--workers", type=_positive_int, default=1)
    p.add_argument("--backend", choices=BACKENDS, default="process")
    p.add_argument("--out", required=True, help="run folder (results.jsonl, trials/)")
    p.add_argument("--checkpoints", default=None, help=CHECKPOINTS_HELP)
    p.add_argument("--profile", choices=["smoke", "cpu", "paper"], default="cpu",
                   help="which models: <model>_<profile>.*")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-steps", type=_positive_int, default=None,
                   help="control steps per trial (default: 3000 per object of an arm)")
    p.add_argument("--objects-per-arm", type=_positive_int, default=1,
                   help="objects each arm bins, one cycle each, in a row (the paper's table: 1)")
    p.add_argument("--no-progress-steps", type=_positive_int, default=None,
                   help="end a trial as 'no progress' once no arm's phase advanced for this many "
                        "control steps (default: dgmap.pickplace.run.NO_PROGRESS_STEPS)")
    from dgmap.pickplace.run import SCENES

    p.add_argument("--option", action="append", metavar="KEY=VALUE",
                   help="planner setting as for dgmap benchmark, e.g. timeout=5 (notebook 07's cpu profile)")
    p.add_argument("--scene", choices=list(SCENES), default="paper",
                   help="the layout: paper (Ha et al.'s) or staggered (the arms' approaches cross)")
    p.add_argument("--trial-draws", default=None,
                   help="a folder where each trial's draw (objects, grasps, IK) is kept for the other "
                        "planners' runs of the same seed (notebook 07's trial_draws/)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(run=_cmd_pickplace)

    p = sub.add_parser("tables", help="the paper's Tables 1-2 and figures from benchmark results")
    p.add_argument("results", nargs="+", help="results.jsonl files or run folders")
    p.add_argument("--out", required=True, help="folder for tables.md, tables.tex and plots")
    p.add_argument("--paired", nargs=2, metavar=("A", "B"), default=None,
                   help="instead: planner B against A episode by episode on the tasks both ran "
                        "(paired-A-B.md), e.g. --paired dgmap dgmap-ql")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(run=_cmd_tables)

    p = sub.add_parser("manifest", help="check or add artifacts of data_manifest.json")
    p.add_argument("action", choices=["verify", "add"])
    p.add_argument("names", nargs="*", help="verify: only these artifacts")
    p.add_argument("--manifest", default=DEFAULT_MANIFEST)
    p.add_argument("--name", help="add: the artifact's name")
    p.add_argument("--kind", default="run", help="add: tasks, dataset, checkpoint or run")
    p.add_argument("--path", help="add: the file or folder")
    p.set_defaults(run=_cmd_manifest)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if getattr(args, "checkpoints", "") is None:   # found from any working folder, not ./checkpoints
        from dgmap.experiments.profiles import shipped_checkpoints

        args.checkpoints = str(shipped_checkpoints())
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
