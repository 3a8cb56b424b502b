"""The benchmark runner: every planner by name, one JSONL record per episode, resumable.

``run_benchmark(tasks_dir, planner, out)`` plans and executes every task of a folder and writes

    out/run.json                    the run's settings (a resumed run must match them)
    out/results.jsonl               one record per finished episode (appended, flushed, fsynced)
    out/trajectories/<task>.npz     executed joint trajectory (T+1, N, 6) and per-call statistics

A trajectory is written (atomically) before its record, so a record always has its trajectory;
an interrupted run resumes where it stopped (tasks with a record are skipped). Every episode is
seeded from its task id, so the results do not depend on the worker count, the backend
(:class:`dgmap.runner.Runner`: processes or Ray) or the order. The planners are known by name
in one registry, :data:`PLANNERS`, which the CLI offers.
"""

from __future__ import annotations

import json
import os
import re
import time
from dataclasses import asdict, fields, is_dataclass
from functools import partial
from pathlib import Path
from typing import Callable

import numpy as np

from dgmap.world import tasks as tasks_mod
from dgmap.errors import DgmapError, TaskError
from dgmap.runner import Runner, check_request, claim_folder

class BenchmarkError(DgmapError):
    """Bad benchmark input: unknown planner, missing checkpoints, a mismatched resume."""


KIT = Path(__file__).resolve().parents[2]
"""The kit's folder: its shipped checkpoints/ and its data_manifest.json live here."""


def shipped_checkpoints() -> Path:
    """The kit's own ``checkpoints/`` folder (the shipped cpu models), wherever the caller runs."""
    return KIT / "checkpoints"


def checkpoint_folder(checkpoints: str | Path | None) -> Path:
    """``checkpoints`` as a folder; None: the kit's shipped checkpoints/ (from any working folder)."""
    return shipped_checkpoints() if checkpoints is None else Path(checkpoints)


def checkpoint_paths(checkpoints: str | Path | None, profile: str) -> dict[str, Path]:
    """Each model's file in the folder ``checkpoints`` (None: the kit's shipped checkpoints/,
    found from any working folder) for the models of ``profile``."""
    d = checkpoint_folder(checkpoints)
    return {"single": d / f"single_{profile}.safetensors", "dual": d / f"dual_{profile}.safetensors",
            "single-1step": d / f"single-1step_{profile}.safetensors",
            "dual-1step": d / f"dual-1step_{profile}.safetensors",
            "single-ql": d / f"single-ql_{profile}.safetensors",
            "dual-ql": d / f"dual-ql_{profile}.safetensors",
            "baseline-ld": d / f"baseline_ld_{profile}.pt", "baseline-ed": d / f"baseline_ed_{profile}.pt",
            "baseline-ld-bc": d / f"baseline_ld_bc_{profile}.pt",
            "baseline-ed-bc": d / f"baseline_ed_bc_{profile}.pt"}


def _behaviour_cloning(name: str, paths: dict[str, Path], options: dict):
    """Ha et al.'s LSTM baseline ``name`` (its options are none): DAgger on the expert, or the
    behaviour clone it starts from (``-bc``)."""
    from dgmap.experiments import baselines

    if options:
        raise BenchmarkError(f"planner {name} takes no options, got {sorted(options)}")
    return baselines.BCPlanner(baselines.load_bc(paths[name]))


def _centralized_birrt(paths: dict[str, Path], options: dict):
    """BiRRT in the joint space of all arms, executed open loop (options: max_iters, seed)."""
    from dgmap.experiments import baselines
    from dgmap.data.expert import BiRRTConfig

    unknown = set(options) - {"max_iters", "seed"}
    if unknown:
        raise BenchmarkError(f"unknown planner options {sorted(unknown)} (birrt-centralized takes max_iters, seed)")
    for key, value in options.items():
        if not _is_int(value) or value < (1 if key == "max_iters" else 0):
            raise BenchmarkError(f"planner option {key}={value!r}: expected an integer of at least "
                                 f"{1 if key == 'max_iters' else 0}")
    return baselines.CentralizedBiRRT(BiRRTConfig(max_iters=options.get("max_iters", 1500), margin=0.0),
                                      seed=options.get("seed", 0))


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


_TYPES = {"int": (_is_int, "an integer"), "float": (lambda v: _is_int(v) or isinstance(v, float), "a number"),
          "bool": (lambda v: isinstance(v, bool), "true or false"), "str": (lambda v: isinstance(v, str), "a name")}


def _check_options(options: dict, classes) -> None:
    """Each option's value against the type its dataclass field declares (``samples=2.5``,
    ``hold_plan=1`` are refused here with the option's name, not deep inside a worker)."""
    for key, value in options.items():
        declared = next((f.type for c in classes for f in fields(c) if f.name == key), None)
        if isinstance(declared, type):       # a module without postponed annotations
            declared = declared.__name__
        if not isinstance(declared, str):
            continue
        kinds = [k.strip() for k in declared.split("|")]
        if value is None and "None" in kinds:
            continue
        tests = [_TYPES[k] for k in kinds if k in _TYPES]
        if tests and not any(test(value) for test, _ in tests):
            raise BenchmarkError(f"planner option {key}={value!r}: expected "
                                 + " or ".join(what for _, what in tests))


def _configured(make):
    """``make()``, a planner's settings, with their own checks (samples >= 1, a known sampler)
    turned into the benchmark's one-line error."""
    try:
        return make()
    except ValueError as e:
        raise BenchmarkError(f"planner options: {e}") from None


def _diffusion(kind: str, paths: dict[str, Path], options: dict):
    """A planner of the diffusion models: ``kind`` 'no-search', 'dgmap' (Rebranch and Repair),
    'rebranch' or 'repair' (that one only) or 'reference' (the released code's way). Options:
    PlannerConfig and SearchConfig fields."""
    from dataclasses import replace

    from dgmap import planner
    from dgmap.planner import search
    from dgmap.models.train import load_checkpoint

    search_names = {f.name for f in fields(search.SearchConfig)}
    plan_names = {f.name for f in fields(planner.PlannerConfig)} - {"search"}
    if kind == "ql":
        return _diffusion_ql(paths, options)
    unknown = set(options) - search_names - plan_names - {"max_iters"}
    if unknown:
        raise BenchmarkError(f"unknown planner options {sorted(unknown)}")
    _check_options(options, (planner.PlannerConfig, search.SearchConfig))
    s_opts = {k: v for k, v in options.items() if k in search_names}
    p_opts = {k: v for k, v in options.items() if k in plan_names}
    if kind == "no-search":
        cfg = _configured(lambda: planner.PlannerConfig(**{**planner.NO_SEARCH, **p_opts}))
        return planner.NoSearch(_single(paths, cfg), cfg)
    if kind == "rebranch":
        s_opts["repair"] = False
    if kind == "repair":
        s_opts["rebranch"] = False
    base = planner.REFERENCE if kind == "reference" else planner.PlannerConfig()
    cfg = _configured(lambda: replace(base, search=replace(base.search, **s_opts), **p_opts))
    single = _single(paths, cfg)
    dual_path = paths["dual-1step" if cfg.repair_proposals == "student" else "dual"]
    if cfg.repair_proposals == "student" and not dual_path.exists():
        raise BenchmarkError(f"repair_proposals=student: no dual-arm student at {dual_path} (the chain "
                             "distils only the single-arm one; make it with dgmap.models.distil.distil"
                             f"({paths['dual']}, <the dual-arm dataset>, {dual_path}): docs/moving.md)")
    dual = None if not cfg.search.repair or cfg.repair_model == "single" else load_checkpoint(
        dual_path, "dual", layout=single.config.layout).eval()
    return planner.DGMAP(single, dual, cfg)


def _single(paths: dict[str, Path], cfg):
    """The single-arm model ``cfg.proposals`` names: the diffusion model or its one-step student."""
    from dgmap.models.train import load_checkpoint

    return load_checkpoint(paths["single-1step" if cfg.proposals == "student" else "single"], "single").eval()


QL_POOL = 5
"""DG-MAP with the QL models draws this many times B samples per arm (and per Repair request)
and keeps the critic's best B: the paper's 50 of which the best 10."""


def _diffusion_ql(paths: dict[str, Path], options: dict, actor: str = "ql", pick: str = "critic"):
    """DG-MAP on the DiffusionQL models (:mod:`dgmap.models.ql`): their actors sample
    ``ql_pool`` (default :data:`QL_POOL` x B) segments, their critics keep the best B. Every
    cell of Table 5's grid samples the same way (the diffusion models by DDIM-4, no student):
    ``actor`` 'ql' (the fine-tuned actors) or 'bc' (the behaviour-cloned ones they started from),
    ``pick`` 'critic' (the QL critics keep the best B of the pool) or 'first' (no critic: the B
    samples are the candidates). The QL critics judge the BC actors' samples as well as the QL
    actors': their TD targets are the data's own next segments, never an actor's samples."""
    from dataclasses import replace

    from dgmap import planner
    from dgmap.models import ql
    from dgmap.models.train import load_checkpoint
    from dgmap.planner import search

    search_names = {f.name for f in fields(search.SearchConfig)}
    plan_names = {f.name for f in fields(planner.PlannerConfig)} - {"search"}
    unknown = set(options) - search_names - plan_names
    if unknown:
        raise BenchmarkError(f"unknown planner options {sorted(unknown)}")
    _check_options(options, (planner.PlannerConfig, search.SearchConfig))
    p_opts = {k: v for k, v in options.items() if k in plan_names}
    s_opts = {k: v for k, v in options.items() if k in search_names}
    if p_opts.get("proposals") == "student":
        raise BenchmarkError("planner option proposals='student': the DiffusionQL actors have no "
                             "one-step student, and Table 5's grid samples every cell the same way")
    if pick == "first" and p_opts.get("ql_pool"):
        raise BenchmarkError("planner option ql_pool: this planner keeps its first B samples, no critic ranks a pool")
    base = replace(planner.PlannerConfig(), proposals="diffusion")
    samples = p_opts.get("samples", base.samples)
    if pick == "critic":
        p_opts.setdefault("ql_pool", QL_POOL * samples)
    cfg = _configured(lambda: replace(base, search=replace(base.search, **s_opts), **p_opts))
    names = {"ql": ("single-ql", "dual-ql"), "bc": ("single", "dual")}[actor]
    single = load_checkpoint(paths[names[0]], "single").eval()
    dual = load_checkpoint(paths[names[1]], "dual", layout=single.config.layout).eval()
    critics = None
    if pick == "critic":
        critics = {"single": ql.load_critic(ql.critic_path(paths["single-ql"]), single),
                   "dual": ql.load_critic(ql.critic_path(paths["dual-ql"]), dual)}
    return planner.DGMAP(single, dual, cfg, critics)


QL_GRID = {"dgmap-ddim4": ("bc", "first"), "dgmap-bc-critic": ("bc", "critic"),
           "dgmap-ql-first": ("ql", "first"), "dgmap-ql": ("ql", "critic")}
"""Table 5's grid, actor (BC / QL) x pick (the QL critic keeps B of its pool / the first B of B),
every cell sampled by DDIM-4 without the student: planner name -> (actor, pick).
``dgmap-ddim4`` is DG-MAP's "DDIM-4, no student" planner (the student's teacher); the default
``dgmap`` (the one-step student) beside it is the sampler's control."""


def ql_grid_checkpoints(folder: str | Path, bc: dict[str, Path], trained: dict[str, Path],
                        profile: str) -> Path:
    """A folder in which every cell of :data:`QL_GRID` finds its models: links to the
    behaviour-cloned models ``bc`` (``{"single": path, "dual": path}``, those the QL models were
    fine-tuned from) and to the QL models ``trained`` (``{"single-ql": path, "dual-ql": path}``)
    with their critics, under ``profile``'s names (they may live in two folders, as at the smoke
    profile: the shipped cpu models and the stage's own fine-tunes)."""
    from dgmap.models import ql

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    names = checkpoint_paths(folder, profile)
    links = {names[m]: Path(bc[m]) for m in ("single", "dual")}
    for m in ("single-ql", "dual-ql"):
        links[names[m]] = Path(trained[m])
        links[ql.critic_path(names[m])] = ql.critic_path(trained[m])
    for link, target in links.items():
        if link.exists() and link.resolve() == target.resolve():
            continue
        if link.exists() and not link.is_symlink():
            raise BenchmarkError(f"{link}: a model file, not a link to {target}: give Table 5's "
                                 "grid a folder of its own")
        if link.is_symlink():
            link.unlink()
        link.symlink_to(target.resolve())
    return folder


PLANNERS: dict[str, Callable[[dict[str, Path], dict], object]] = {
    "dgmap": partial(_diffusion, "dgmap"),
    "dgmap-ql": partial(_diffusion, "ql"),
    **{name: partial(_diffusion_ql, actor=actor, pick=pick) for name, (actor, pick) in QL_GRID.items()
       if name != "dgmap-ql"},
    "dgmap-rebranch": partial(_diffusion, "rebranch"),
    "dgmap-repair": partial(_diffusion, "repair"),
    "no-search": partial(_diffusion, "no-search"),
    "baseline-ld": partial(_behaviour_cloning, "baseline-ld"),
    "baseline-ed": partial(_behaviour_cloning, "baseline-ed"),
    "baseline-ld-bc": partial(_behaviour_cloning, "baseline-ld-bc"),
    "baseline-ed-bc": partial(_behaviour_cloning, "baseline-ed-bc"),
    "birrt-centralized": _centralized_birrt,
    "reference": partial(_diffusion, "reference"),
}
"""Every planner the benchmark (and the CLI's ``--planner``) knows: name -> factory(checkpoint
paths, options). ``reference``: DG-MAP planned the released code's way (DDPM 100, arms one
after another, PyBullet pair by pair) with the same networks."""


def make_planner(name: str, checkpoints: str | Path | None = None, profile: str = "cpu",
                 options: dict | None = None):
    """The planner called ``name`` (a key of :data:`PLANNERS`). ``options``: for the diffusion
    planners PlannerConfig fields (samples, sampler, denoise_steps, hold_plan, seed) and
    SearchConfig fields (timeout, max_nodes, margin); for birrt-centralized max_iters and seed."""
    if is_import_path(name):
        return load_planner(name, options)
    if name not in PLANNERS:
        raise BenchmarkError(f"unknown planner {name!r}: expected one of {', '.join(PLANNERS)}, "
                             "or a planner of one's own as path/to/file.py:Class or module:Class")
    return PLANNERS[name](checkpoint_paths(checkpoints, profile), dict(options or {}))


def is_import_path(name: str) -> bool:
    """Whether ``name`` names a planner class of one's own (``file.py:Class``, ``module:Class``)."""
    return ":" in name and name not in PLANNERS


def load_planner(name: str, options: dict | None = None):
    """The planner class ``name`` (``path/to/file.py:Class`` or ``package.module:Class``) made
    with ``options`` as keyword arguments, checked against
    :class:`dgmap.planner.protocol.Planner`; one :class:`BenchmarkError` naming what is wrong."""
    import importlib
    import importlib.util

    from dgmap.planner.protocol import check_planner

    where, _, cls_name = name.rpartition(":")
    try:
        if where.endswith(".py"):
            path = Path(where)
            if not path.is_file():
                raise BenchmarkError(f"planner {name!r}: no file {where}")
            spec = importlib.util.spec_from_file_location(f"dgmap_user_{abs(hash(str(path.resolve())))}", path)
            module = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(module)
        else:
            module = importlib.import_module(where)
    except BenchmarkError:
        raise
    except Exception as e:  # noqa: BLE001 - the user's module: name it and its error
        raise BenchmarkError(f"planner {name!r}: importing {where} failed: {type(e).__name__}: {e}") from None
    cls = getattr(module, cls_name, None)
    if cls is None:
        raise BenchmarkError(f"planner {name!r}: {where} has no {cls_name}")
    try:
        planner = cls(**dict(options or {}))
    except TypeError as e:
        raise BenchmarkError(f"planner {name!r}: {cls_name}(**options) failed: {e}") from None
    try:
        check_planner(planner, name)
    except TypeError as e:
        raise BenchmarkError(str(e)) from None
    return planner


def make_task_set(folder: str | Path, arms, per_cell: int, seed: int = 0, split: str = "test",
                  buckets=("easy", "medium", "hard"), progress: bool = False, dynamic: bool = False) -> Path:
    """``per_cell`` tasks per (arm count, bucket) into ``folder`` (as ``dgmap tasks`` makes them:
    the same seed gives the same files; files already there are kept); ``dynamic``: with moving
    targets (``dgmap tasks --dynamic``)."""
    folder = Path(folder)
    for n in arms:
        for bucket in buckets:
            names = [folder / f"{tasks_mod.task_id(seed, split, n, bucket, k, dynamic)}.json"
                     for k in range(per_cell)]
            if all(p.exists() for p in names):
                continue
            for task in tasks_mod.generate_tasks(n, bucket, per_cell, seed, split, dynamic=dynamic):
                if not (folder / f"{task.id}.json").exists():
                    tasks_mod.save_task(task, folder)
            if progress:
                print(f"tasks: {n} arms, {bucket}: {per_cell}")
    return folder


# -- one episode ---------------------------------------------------------------------------------

MOVING_MAX_STEPS = 200
"""The moving-target benchmark's step limit: 10 s at 20 Hz, Ha et al.'s dynamic episode limit."""
DEFAULT_LATENCY = 0.1
"""Seconds charged per call in the moving-target benchmark unless told otherwise: the kit's
8-arm call rounded up to the control period it fits in (docs/moving.md)."""
MOVING_REPLAN_STEPS = 4
"""Steps of a plan after which the moving-target benchmark's next call is due, for every planner
(docs/moving.md, "Replanning")."""

_WORKER: dict = {}
"""This process's planner and the spec it was made from (a worker plans many tasks)."""


def _planner_for(spec: dict):
    key = json.dumps(spec, sort_keys=True)
    if _WORKER.get("key") != key:
        _WORKER["planner"] = make_planner(spec["planner"], spec["checkpoints"], spec["profile"],
                                          spec["options"])
        _WORKER["key"] = key
    return _WORKER["planner"]


def run_one(spec: dict, task_path: str) -> dict:
    """Plan one task; writes its trajectory file and returns its record."""
    from dgmap.world.env import WorldConfig
    from dgmap.planner import run_episode

    task = tasks_mod.load_quietly(task_path, spec.get("tasks"))  # counted once by check_task_files
    world = WorldConfig(**spec["world"])
    t0 = time.perf_counter()
    try:
        moving = spec.get("moving")   # absent: the static benchmark (earlier runs' specs)
        ep = run_episode(_planner_for(spec), task, world, plan_budget=spec.get("plan_budget"),
                         node_budget=spec.get("node_budget"), dynamic=moving is not None,
                         **(moving or {}))
    except Exception as e:  # noqa: BLE001 - a planner that cannot even start: this episode fails
        return episode_record(spec["planner"], task, None, time.perf_counter() - t0, f"{type(e).__name__}: {e}")
    wall = time.perf_counter() - t0
    # an episode from a start in contact under the capsules is judged by the meshes: rechecked always
    recheck = (recheck_episode(task, ep, world.margin)
               if spec.get("recheck", True) or ep.start_contact == "capsules" else None)
    out = Path(spec["out"]) / "trajectories"
    out.mkdir(parents=True, exist_ok=True)
    calls = {f"call_{k}": np.array([getattr(c, k) for c in ep.calls]) for k in
             (getattr(ep.calls[0], "__dataclass_fields__", {}) if ep.calls else ())}
    tmp = out / f".{task.id}.tmp.npz"
    if ep.moving:   # the target of every state, and each call's clock, charge and wait
        calls |= {"targets_moving": ep.targets, "call_clock": np.array(ep.call_clock),
                  "call_latency": np.array(ep.call_latency), "call_waited": np.array(ep.call_waited)}
    np.savez_compressed(tmp, trajectory=ep.trajectory, base_poses=task.base_poses,
                        targets=task.target_eff_poses, **calls)
    os.replace(tmp, out / f"{task.id}.npz")
    return episode_record(spec["planner"], task, ep, wall, ep.error, recheck)


def counted(records: list[dict]) -> tuple[list[dict], int]:
    """The records a table counts, and how many it leaves apart: episodes whose start is in
    contact on the real meshes (``start_contact == "meshes"``: no planner can move from there;
    a foreign file's, as the kit's generator refuses such starts)."""
    kept = [r for r in records if r.get("start_contact", "none") != "meshes"]
    return kept, len(records) - len(kept)


def met_conflict(record: dict) -> bool:
    """Whether an episode met a conflict: at least one of its calls had a root plan with a
    contact between two arms (``conflict_calls``, from each call's ``root_conflict``). The one
    definition of the kit's tables and notebooks. Nodes expanded cannot tell it: every call's
    root is expanded, a free one included."""
    if "conflict_calls" not in record:
        raise BenchmarkError(f"episode {record.get('task_id')!r} of {record.get('planner')!r} has no "
                             "'conflict_calls': its run predates the count (rerun it)")
    return record["conflict_calls"] > 0


def recheck_episode(task, ep, margin: float = 0.0) -> int | None:
    """The independent re-check of an executed episode: PyBullet on the real UR5's meshes, state
    by state; the first colliding state, or None (also for an episode that made no step)."""
    if not ep.steps:
        return None
    from dgmap.world import sim

    with sim.PyBulletChecker(task.base_poses, model="meshes") as checker:
        return checker.first_collision_step(ep.trajectory, margin)


def episode_record(planner: str, task, ep, wall: float, error: str | None, recheck: int | None = None) -> dict:
    """The benchmark's record of one episode (a line of ``results.jsonl``): ``planner``'s name,
    the task, the :class:`~dgmap.planner.Episode` (None: the planner did not start), its wall
    seconds, the error, and the PyBullet re-check's first colliding state (None: none).
    ``start_contact`` (none / capsules / meshes, :attr:`~dgmap.planner.Episode.start_contact`):
    an episode from a start the capsules call in contact and the meshes clear succeeds only if
    the meshes find none of its states in contact (``judged_by``: meshes); one from a start in
    contact on the meshes is counted apart by every table (:func:`counted`)."""
    calls = ep.calls if ep is not None else []
    start = ep.start_contact if ep is not None else "none"
    success = bool(ep.success) if ep is not None else False
    if start == "capsules":  # its first states were judged by the meshes alone: so is the episode
        success = success and recheck is None
    secs = np.array([getattr(c, "seconds", 0.0) for c in calls]) if calls else np.zeros(0)
    total = lambda k: float(sum(getattr(c, k, 0) for c in calls))  # noqa: E731 (a planner's own record may lack some)
    return {
        "task_id": task.id, "planner": planner, "arms": task.n_arms,
        "difficulty": task.bucket, "difficulty_value": round(float(task.difficulty), 4),
        "success": success,
        "start_contact": start, "clear_steps": ep.clear_steps if ep is not None else 0,
        "judged_by": "meshes" if start == "capsules" else "capsules",
        "collision": None if ep is None or ep.collision is None else ep.collision._asdict(),
        "steps": ep.steps if ep is not None else 0,
        "calls": len(calls),
        "plan_seconds_median": float(np.median(secs)) if len(secs) else None,
        "plan_seconds_mean": float(secs.mean()) if len(secs) else None,
        "plan_seconds_max": float(secs.max()) if len(secs) else None,
        "plan_seconds_total": float(secs.sum()),
        "sample_seconds": total("sample_seconds"), "repair_seconds": total("repair_seconds"),
        "check_seconds": total("check_seconds"), "search_seconds": total("search_seconds"),
        "observe_seconds": total("observe_seconds"), "escape_seconds": total("escape_seconds"),
        "expanded": int(total("expanded")), "repairs": int(total("repairs")),
        "conflict_calls": int(sum(bool(getattr(c, "root_conflict", False)) for c in calls)),
        "checks": int(total("checks")), "cache_hits": int(total("cache_hits")),
        "escapes": int(total("escapes")),
        "pair_escapes": int(sum(getattr(c, "pair_escapes", 0) for c in calls)),
        "collision_free_calls": int(sum(bool(getattr(c, "collision_free", False)) for c in calls)),
        "recheck_first_collision": recheck,
        "plan_budget_spent": bool(ep is not None and ep.budget_spent),
        "wall_seconds": round(wall, 3), "error": error,
        **(_moving_fields(ep) if ep is not None and ep.moving else {}),
    }


def _moving_fields(ep) -> dict:
    """A moving-target episode's clock: seconds charged per call (median, total) and the steps
    its arms held waiting for late calls."""
    from dgmap.world.env import CONTROL_HZ

    lat = np.array(ep.call_latency)
    return {"moving": True, "clock_seconds": ep.steps / CONTROL_HZ,
            "latency_median": float(np.median(lat)) if len(lat) else None,
            "latency_total": float(lat.sum()), "waited_steps": int(sum(ep.call_waited))}


# -- the run --------------------------------------------------------------------------------------

def slug(label: str) -> str:
    """A row's label as a folder or manifest name: "DG-MAP + goal line" -> "dg-map-goal-line"."""
    return re.sub(r"[^a-z0-9]+", "-", label.lower()).strip("-")


def record_runs(manifest: str | Path | None, stage: str, runs: dict, profile: str) -> None:
    """Each run's results.jsonl in ``manifest`` as ``run-<stage>-<slug(row)>-<profile>`` (none
    when ``manifest`` is None or empty): a notebook records every row it ran, not its tables
    alone."""
    if not manifest:
        return
    from dgmap import manifest as mf

    for name, path in runs.items():
        mf.record(manifest, f"run-{stage}-{slug(str(name))}-{profile}", "run", path)


def read_results(*paths: str | Path) -> list[dict]:
    """Records of one or more ``results.jsonl`` files (or run folders). A torn last line (a run
    killed mid-write) is skipped."""
    out = []
    for p in paths:
        p = Path(p)
        p = p / "results.jsonl" if p.is_dir() else p
        if not p.exists():
            raise BenchmarkError(f"{p}: no results file")
        if p.suffix != ".jsonl":
            raise BenchmarkError(f"{p}: not a results file (results.jsonl or a run folder)")
        for line in p.read_text().splitlines():
            if not line.strip():
                continue
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    return out


def check_task_files(files: list[Path], root: str | Path | None = None,
                     moving: bool = False) -> dict[Path, str]:
    """Load every task file before the first episode; returns each file's task id. One
    BenchmarkError names every file that does not load (and what is wrong), every task id
    used twice (a resumed run would skip the second) and, with ``moving``, every file without a
    moving target."""
    ids, bad, ignored, loaded = {}, [], [], []
    for f in files:
        try:
            task = tasks_mod.load_quietly(f, root)
        except TaskError as e:
            bad.append(str(e))
            continue
        ids[f] = task.id
        ignored.append(task.ignored)
        loaded.append(task)
        if moving and not task.moving:
            bad.append(f"{f}: no moving target (start_goal_config and goal_config for every arm): "
                       "make such files with `dgmap tasks --dynamic`")
    tasks_mod.warn_ignored(ignored, str(root or "the task files"))
    tasks_mod.warn_start_contacts(loaded, str(root or "the task files"))
    seen: dict[str, Path] = {}
    for f, task_id in ids.items():
        if task_id in seen:
            bad.append(f"{f}: task id {task_id!r} is also the id of {seen[task_id]}")
        seen.setdefault(task_id, f)
    if bad:
        raise BenchmarkError(f"{len(bad)} problem(s) in the {len(files)} task files; nothing was "
                             "run:\n  " + "\n  ".join(bad))
    return ids


def run_benchmark(tasks_dir: str | Path, planner: str, out: str | Path, workers: int = 1,
                  backend: str = "process", checkpoints: str | Path | None = None,
                  profile: str = "cpu", options: dict | None = None, world: dict | None = None,
                  limit: int | None = None, recheck: bool = True, progress: bool = True,
                  plan_budget: float | None = None, node_budget: int | None = None,
                  dynamic: bool = False, latency=None, replan_steps: int | None = None) -> Path:
    """Run ``planner`` on every task in ``tasks_dir`` (the first ``limit``); returns the
    results file. Resumes a run already in ``out``. ``node_budget``: search nodes expanded per
    episode, ``plan_budget``: seconds of planning per episode (:func:`dgmap.planner.run_episode`);
    None: no limit but the step limit. ``dynamic``: the moving-target benchmark
    (:func:`dgmap.planner.run_episode`'s ``dynamic``, ``latency``, ``replan_steps``; its step
    limit :data:`MOVING_MAX_STEPS` unless ``world`` sets one); every task must have a moving
    target."""
    from tqdm import tqdm

    from dgmap.world.env import WorldConfig

    if is_import_path(planner):
        where, _, cls_name = planner.rpartition(":")
        if where.endswith(".py"):  # the workers import it by an absolute path
            planner = f"{Path(where).resolve()}:{cls_name}"
        load_planner(planner, options)  # refused here, before any worker starts, if it is not one
    elif planner not in PLANNERS:
        raise BenchmarkError(f"unknown planner {planner!r}: expected one of {', '.join(PLANNERS)}, "
                             "or a planner of one's own as path/to/file.py:Class or module:Class")
    check_request(backend, workers, BenchmarkError)
    files = tasks_mod.task_files(tasks_dir)
    if not files:
        raise BenchmarkError(f"{tasks_dir}: no task files (*.json), subfolders included")
    files = files[:limit]
    ids = check_task_files(files, tasks_dir, moving=dynamic)
    world = dict(world or {})
    if dynamic:
        world.setdefault("max_steps", MOVING_MAX_STEPS)
    world = asdict(WorldConfig(**world))
    out = Path(out)
    spec = {"planner": planner, "checkpoints": str(checkpoint_folder(checkpoints)), "profile": profile,
            "options": dict(options or {}), "world": world, "recheck": recheck,
            "out": str(out.resolve()), "tasks": str(Path(tasks_dir).resolve())}
    if plan_budget is not None:   # absent otherwise: earlier runs' settings stay the same
        if plan_budget <= 0:
            raise BenchmarkError(f"plan_budget must be positive seconds, got {plan_budget}")
        spec["plan_budget"] = float(plan_budget)
    if node_budget is not None:
        if int(node_budget) != node_budget or node_budget < 1:
            raise BenchmarkError(f"node_budget must be a positive whole number of nodes, got {node_budget}")
        spec["node_budget"] = int(node_budget)
    if dynamic:
        from dgmap.planner import loop

        try:
            loop.check_latency(latency)
        except ValueError as e:
            raise BenchmarkError(str(e)) from None
        if replan_steps is not None and (int(replan_steps) != replan_steps or replan_steps < 1):
            raise BenchmarkError(f"replan_steps must be a positive number of steps, got {replan_steps}")
        spec["moving"] = {"latency": DEFAULT_LATENCY if latency is None else latency,
                          "replan_steps": MOVING_REPLAN_STEPS if replan_steps is None else int(replan_steps)}
    elif latency is not None or replan_steps is not None:
        raise BenchmarkError("latency and replan_steps belong to the moving-target benchmark: add dynamic")
    made = make_planner(planner, checkpoints, profile, options)  # bad names, checkpoints fail here
    settings = {k: v for k, v in spec.items() if k not in ("out", "tasks")}
    # The planner's whole configuration, defaults included: a run resumes only with the same
    # effective settings, not merely the same options (a changed default is a new run).
    config = getattr(made, "config", None)
    if is_dataclass(config):
        settings["planner_config"] = json.loads(json.dumps(asdict(config)))
    claim_folder(out, "run.json", settings, "benchmark run", BenchmarkError,
                 notes={"tasks": str(tasks_dir)})
    results = out / "results.jsonl"
    drop_torn_tail(results)
    done = {r["task_id"] for r in read_results(results)} if results.exists() else set()
    todo = [f for f in files if ids[f] not in done]
    bar = tqdm(total=len(files), initial=len(files) - len(todo), desc=planner, unit="episode",
               disable=not progress)
    with Runner(partial(run_one, spec), backend, workers) as runner:
        append_records(results, (rec for _, rec in runner.map([str(f) for f in todo])), bar)
    bar.close()
    return results


def append_records(results: Path, records, bar=None) -> None:
    """Append each record of ``records`` to ``results`` as one JSON line, flushed to disk before
    the next (a run killed between two loses neither), updating the progress ``bar``."""
    with open(results, "a") as sink:
        for rec in records:
            sink.write(json.dumps(rec) + "\n")
            sink.flush()
            os.fsync(sink.fileno())
            if bar is not None:
                bar.update()
                bar.set_postfix(success=rec["success"])


def drop_torn_tail(path: Path) -> None:
    """Cut a half-written last line (a run killed mid-write) so that appends start clean."""
    if not path.exists():
        return
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        with open(path, "r+b") as f:
            f.truncate(data.rfind(b"\n") + 1)
