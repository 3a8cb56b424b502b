"""DAgger for Ha et al.'s baselines: the behaviour clone, then rounds that learn from its mistakes.

A behaviour clone has only seen the expert's states, so one early error leads it where it has
never been. DAgger (Ross et al. 2011) fixes that with the expert in the loop: each round rolls
out the current policy, mixed with the expert (each step executes the expert's action with
chance ``beta``, decaying over the rounds), on training-seed tasks of the arm counts the baseline
may see (LD: 1-2 arms, ED: 1-4), labels **every visited state** of every arm with the expert's
action from that state, adds them to the data and trains on.

**The label.** The kit's centralized BiRRT (:mod:`dgmap.data.expert`) from the joint state of
all arms to their goals; each arm's label is the first step of that plan, in the demonstrations'
units (a delta of at most ``max_joint_step`` per joint). Near a contact the expert's 5 mm margin
refuses the state itself, and those are the states DAgger needs most: there the label is the same
planner at margin 0 (the world's own contact test). A state neither finds a plan from is left
unlabelled and counted. While the executed step is the expert's own, the rest of its plan stays
the label (the next state lies on it), so only states the policy moved to are replanned. Each
task's randomness (its layout, the coin of ``beta``, the planner's samples) is seeded from the
task, so labels do not depend on the worker count.

A rollout ends where the world ends it (a collision, the step limit, success); its states up to
there are labelled. After each round the policy is trained on the demonstrations and the
aggregate of every round's states (a batch draws ``share`` of its rows from the latter), and
judged on held-out tasks of the same arm counts; the best round by held-out success is the
result, and the table of rounds goes beside the checkpoint (``<out>.dagger.json``).
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, replace
from functools import partial
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from dgmap.data import expert
from dgmap.errors import DgmapError
from dgmap.experiments import baselines
from dgmap.io import atomic_write_json, checkout_relative
from dgmap.runner import Runner, check_request, claim_folder
from dgmap.world import tasks as tasks_mod

ARMS = {"baseline-ld": (1, 2), "baseline-ed": (1, 2, 3, 4)}
"""The arm counts each baseline's data holds, and so those of its rollouts and held-out tasks."""


class DAggerError(DgmapError):
    """A DAgger run that cannot go on (bad input, a folder of another run)."""


@dataclass(frozen=True)
class DAggerConfig:
    rounds: int = 4
    """DAgger rounds after the clone (round 0); 0: the clone alone."""
    tasks: int = 64
    """Rollout tasks per round, spread evenly over the baseline's arm counts."""
    beta: float = 0.5
    """Chance that a step of round 1 executes the expert's action instead of the policy's."""
    beta_decay: float = 0.5
    """beta of round r: beta * beta_decay ** (r - 1)."""
    steps: int = 2000
    """Optimiser steps per round."""
    scratch: bool = False
    """Retrain each round from a fresh network (else fine-tune the previous round's)."""
    lr: float = 3e-4
    """Learning rate of a round's training (cosine to 0 over its steps)."""
    share: float = 0.5
    """Share of each batch drawn from the rollout states (the rest from the demonstrations)."""
    held_out: int = 16
    """Held-out (val-seed) tasks per arm count on which each round is judged."""
    max_steps: int = 400
    """The rollouts' and held-out episodes' step limit (the benchmark's)."""
    label_iters: int = 1500
    """The labelling BiRRT's iteration cap (the centralized baseline's)."""
    workers: int = 1
    backend: str = "process"
    """Where the rollouts run: local processes or a Ray cluster (:mod:`dgmap.runner`)."""
    seed: int = 0

    def __post_init__(self):
        check_request(self.backend, self.workers, DAggerError)
        for name in ("rounds", "held_out"):
            if getattr(self, name) < 0:
                raise ValueError(f"DAggerConfig.{name} must be at least 0, got {getattr(self, name)}")
        for name in ("tasks", "steps", "max_steps", "label_iters", "workers"):
            if getattr(self, name) < 1:
                raise ValueError(f"DAggerConfig.{name} must be at least 1, got {getattr(self, name)}")
        for name in ("beta", "beta_decay", "share"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"DAggerConfig.{name} must lie in [0, 1], got {getattr(self, name)}")

    def beta_of(self, round_: int) -> float:
        return self.beta * self.beta_decay ** (round_ - 1)


# -- tasks -----------------------------------------------------------------------------------------

def _bucket(n_arms: int, index: int) -> str:
    """One arm: easy (difficulty 0); two: medium / hard, as the dual-arm data (difficulty above
    0.35); more: the three buckets in turn."""
    if n_arms == 1:
        return "easy"
    names = ("medium", "hard") if n_arms == 2 else tuple(tasks_mod.BUCKETS)
    return names[index % len(names)]


def task_items(model: str, cfg: DAggerConfig, round_: int) -> list[tuple]:
    """The round's rollout tasks as ``(kind, arms, bucket, index)``; ``kind`` 'eval' for the
    held-out ones (round 0 has only those: the clone is judged, not rolled out)."""
    arms = ARMS[model]
    items = []
    if round_ > 0:
        for i in range(cfg.tasks):
            n = arms[i % len(arms)]
            k = (round_ - 1) * cfg.tasks + i // len(arms)
            items.append(("roll", n, _bucket(n, k), k))
    for n in arms:
        items += [("eval", n, _bucket(n, k), k) for k in range(cfg.held_out)]
    return items


def make_task(item: tuple, seed: int) -> tasks_mod.Task:
    kind, n, bucket, index = item
    split = "train" if kind == "roll" else "val"
    rng = np.random.default_rng(tasks_mod.task_seed(seed, split, n, bucket, index))
    return tasks_mod.generate_task(n, bucket, rng, f"dagger-{tasks_mod.task_id(seed, split, n, bucket, index)}")


# -- the labelling rollout ------------------------------------------------------------------------

class ExpertLabeller:
    """The expert's action from a state of all arms ``(N, 6)``: the first step of the
    centralized BiRRT to their goals (margin ``margin``, then 0), the rest of that plan kept
    while the arms follow it."""

    COUNTS = ("planned", "followed", "margin_0", "failed")
    """Labels from a new plan, from the plan being followed, from a plan at margin 0; states
    without one."""

    def __init__(self, base_poses: np.ndarray, goal: np.ndarray, rng: np.random.Generator,
                 max_iters: int = 1500, margin: float = expert.BiRRTConfig.margin):
        self.goal, self.rng = np.asarray(goal, float), rng
        self.spaces = [expert.JointSpace(base_poses, expert.BiRRTConfig(max_iters=max_iters, margin=m))
                       for m in dict.fromkeys((margin, 0.0))]
        self._plan, self._at = None, None
        self.counts = dict.fromkeys(self.COUNTS, 0)

    def label(self, q: np.ndarray) -> np.ndarray | None:
        """``(N, 6)`` the expert's step from ``q``, or None when no plan is found from it."""
        q = np.asarray(q, float)
        if self._plan is not None and len(self._plan) and np.allclose(q, self._at, atol=1e-9):
            self.counts["followed"] += 1
        else:
            self._plan = None
            for k, space in enumerate(self.spaces):
                found = expert.birrt(q, self.goal, space, self.rng)
                if found.ok:
                    self._plan = expert.path_to_actions(found.path, space.config.resolution)
                    self.counts["margin_0" if k else "planned"] += 1
                    break
            if self._plan is None:
                self.counts["failed"] += 1
                return None
        step, self._plan = self._plan[0], self._plan[1:]
        self._at = q + step
        return step


class DAggerRollout:
    """A planner for :func:`dgmap.planner.run_episode`: each step it records every arm's
    observation sequence with the expert's label, then executes the expert's action with chance
    ``beta``, else the policy's (one step per call)."""

    def __init__(self, policy: baselines.LSTMPolicy, task: tasks_mod.Task, beta: float,
                 rng: np.random.Generator, max_iters: int):
        self.policy, self.beta, self.rng = policy, beta, rng
        self.bc = baselines.BCPlanner(policy)
        goal = task.goal_config
        self.expert = ExpertLabeller(task.base_poses, goal, rng, max_iters)
        self.seqs, self.labels = [], []
        self.unlabelled = 0
        self.expert_steps = 0

    def plan(self, world):
        seq = self.bc.sequences(world)
        label = self.expert.label(world.q)
        coin = self.rng.uniform()
        if label is None:
            self.unlabelled += world.n_arms
        else:
            self.seqs.append(seq)
            self.labels.append(label.astype(np.float32))
            if coin < self.beta:
                self.expert_steps += 1
                return label[:, None], 1, None   # the expert's step: no need to ask the policy
        with torch.no_grad():
            action = self.policy(torch.from_numpy(seq)).double().numpy()
        return action[:, None], 1, None


# -- one job ---------------------------------------------------------------------------------------

_POLICY: dict = {}


def _policy(path: str) -> baselines.LSTMPolicy:
    stamp = (path, Path(path).stat().st_mtime_ns)
    if _POLICY.get("stamp") != stamp:
        _POLICY["policy"], _POLICY["stamp"] = baselines.load_bc(path), stamp
    return _POLICY["policy"]


def run_item(spec: dict, item: tuple) -> dict:
    """One rollout (labelled) or held-out episode of ``spec``'s policy; seeded from the item."""
    from dgmap.planner import run_episode
    from dgmap.world.env import WorldConfig

    kind, n, bucket, index = item
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # the same floats on any worker count
    t0 = time.perf_counter()
    try:
        try:
            task = make_task(item, spec["seed"])
        except tasks_mod.TaskError as e:
            return {"item": list(item), "skipped": str(e)}
        policy = _policy(spec["policy"])
        world = WorldConfig(max_steps=spec["max_steps"])
        out = {"item": list(item), "arms": n}
        if kind == "eval":
            ep = run_episode(baselines.BCPlanner(policy), task, world)
        else:
            rng = np.random.default_rng([spec["seed"], spec["round"], n, index])
            roller = DAggerRollout(policy, task, spec["beta"], rng, spec["label_iters"])
            ep = run_episode(roller, task, world)
            out["seq"] = np.concatenate(roller.seqs).astype(np.float32) if roller.seqs else \
                np.zeros((0, n, baselines.ELEMENT), np.float32)
            out["act"] = np.concatenate(roller.labels) if roller.labels else np.zeros((0, 6), np.float32)
            out["unlabelled"] = roller.unlabelled
            out["expert_steps"] = roller.expert_steps
            out["labels"] = roller.expert.counts
        out.update(success=bool(ep.success), steps=int(ep.steps), error=ep.error,
                   collision=None if ep.collision is None else _contact(ep.collision),
                   seconds=time.perf_counter() - t0)
        return out
    finally:
        torch.set_num_threads(threads)


def _contact(hit) -> str:
    """The kind of a world contact: arm-arm, self or floor."""
    return "floor" if hit.j == -1 else "self" if hit.j == hit.i else "arm-arm"


# -- the run ---------------------------------------------------------------------------------------

def _round_paths(work: Path, r: int) -> tuple[Path, Path]:
    return work / f"round_{r}.pt", work / f"round_{r}.npz"


def _save_rows(path: Path, groups: dict) -> None:
    tmp = path.with_name(f".{path.name}.tmp.npz")
    np.savez(tmp, **{f"{kind}_{L}": a for L, (s, act) in groups.items() for kind, a in
                     (("seq", s), ("act", act))})
    tmp.replace(path)


def _load_rows(path: Path) -> dict:
    with np.load(path) as z:
        lengths = sorted({int(k.split("_")[1]) for k in z.files})
        return {L: (z[f"seq_{L}"], z[f"act_{L}"]) for L in lengths}


def _judge(results: list[dict], arms) -> dict:
    held = [r for r in results if r["item"][0] == "eval" and "skipped" not in r]
    per = {}
    for n in arms:
        mine = [r for r in held if r["arms"] == n]
        per[str(n)] = sum(r["success"] for r in mine) / max(len(mine), 1)
    kinds = {}
    for r in held:
        if not r["success"]:
            k = r["collision"] or ("step limit" if r["error"] is None else "error")
            kinds[k] = kinds.get(k, 0) + 1
    return {"held_out": per, "held_out_mean": float(np.mean(list(per.values()))),
            "held_out_tasks": len(held), "failures": kinds}


def run(model: str, data_dir: str | Path, out: str | Path, bc: baselines.BCConfig,
        cfg: DAggerConfig, init: str | Path | None = None, progress: bool = True,
        work: str | Path | None = None) -> dict:
    """DAgger for ``model`` (baseline-ld|baseline-ed): round 0 is ``init`` (a clone's checkpoint)
    or a clone trained here with ``bc``; then ``cfg.rounds`` rounds. Writes the best round's
    policy to ``out`` and the rounds' table to ``<out>.dagger.json``; each round's policy and
    labelled states go to ``work`` (default ``data_dir/dagger/<out's stem>``: data, kept out of
    git; a rerun with the same settings resumes there). Returns the table."""
    if model not in ARMS:
        raise DAggerError(f"unknown baseline {model!r}: expected one of {', '.join(ARMS)}")
    out = Path(out)
    work = Path(work) if work is not None else Path(data_dir) / "dagger" / out.stem
    # how many processes ran it is no setting of the result (labels are seeded per task)
    rounds = {k: v for k, v in asdict(cfg).items() if k not in ("workers", "backend")}
    settings = {"model": model, "bc": asdict(bc), "dagger": rounds,
                "init": None if init is None else checkout_relative(init), "data": checkout_relative(data_dir)}
    claim_folder(work, "settings.json", settings, "DAgger run", DAggerError)
    rounds_path = work / "rounds.json"
    table = json.loads(rounds_path.read_text()) if rounds_path.exists() else []

    demos, max_joint_step, _ = baselines.demonstrations(data_dir, model)
    rows: dict = {}
    for r in range(cfg.rounds + 1):
        entry = table[r] if r < len(table) else {"round": r, "beta": 1.0 if r == 0 else cfg.beta_of(r)}
        here_pt, here_rows = _round_paths(work, r)
        if r == 0 and not here_pt.exists():
            t0 = time.perf_counter()
            if init is not None:
                clone = baselines.load_bc(init)
            else:
                clone = baselines.fit(baselines.new_policy(bc, max_joint_step, demos), [(1.0, demos)],
                                      bc.steps, bc.lr, bc.batch_size, np.random.default_rng(bc.seed),
                                      progress, f"{model} clone")[0]
            baselines.save_bc(here_pt, clone)
            entry["train_seconds"] = time.perf_counter() - t0
        elif r > 0 and here_pt.exists():
            rows = baselines.merge([rows, _load_rows(here_rows)])   # a round of an earlier run
        elif r > 0:
            prev = _round_paths(work, r - 1)[0]
            spec = {"policy": str(prev), "seed": cfg.seed, "round": r, "beta": entry["beta"],
                    "max_steps": cfg.max_steps, "label_iters": cfg.label_iters}
            t0 = time.perf_counter()
            rolled = run_items(spec, [i for i in task_items(model, cfg, r) if i[0] == "roll"], cfg,
                          progress, f"{model} round {r}: rollouts")
            rolled = [x for x in rolled if "seq" in x]
            new = baselines.merge([{x["arms"]: (x["seq"], x["act"])} for x in rolled if len(x["act"])])
            _save_rows(here_rows, new)
            entry.update(rollout_seconds=time.perf_counter() - t0, rollout_tasks=len(rolled),
                         rollout_success=sum(x["success"] for x in rolled) / max(len(rolled), 1),
                         labelled=int(sum(len(x["act"]) for x in rolled)),
                         unlabelled=int(sum(x["unlabelled"] for x in rolled)),
                         expert_steps=int(sum(x["expert_steps"] for x in rolled)),
                         labels={k: sum(x["labels"][k] for x in rolled) for k in ExpertLabeller.COUNTS})
            rows = baselines.merge([rows, new])
            t0 = time.perf_counter()
            if cfg.scratch:
                start, steps = baselines.new_policy(bc, max_joint_step, demos), bc.steps
            else:
                start, steps = baselines.load_bc(prev), cfg.steps
            sources = [(1.0 - cfg.share, demos), (cfg.share, rows)] if rows else [(1.0, demos)]
            policy, _ = baselines.fit(start, sources, steps, cfg.lr if not cfg.scratch else bc.lr,
                                      bc.batch_size, np.random.default_rng([bc.seed, r]), progress,
                                      f"{model} round {r}: training")
            baselines.save_bc(here_pt, policy)
            entry.update(train_seconds=time.perf_counter() - t0,
                         aggregate=int(sum(len(a) for _, a in rows.values())))
        if "held_out" not in entry:
            spec = {"policy": str(here_pt), "seed": cfg.seed, "round": r, "beta": 0.0,
                    "max_steps": cfg.max_steps, "label_iters": cfg.label_iters}
            t0 = time.perf_counter()
            held = run_items(spec, [i for i in task_items(model, cfg, r) if i[0] == "eval"], cfg,
                        progress, f"{model} round {r}: held-out")
            entry.update(_judge(held, ARMS[model]), eval_seconds=time.perf_counter() - t0)
        table[r:r + 1] = [entry]
        atomic_write_json(rounds_path, table)
    best = max(range(len(table)), key=lambda k: (table[k]["held_out_mean"], k))
    chosen = baselines.load_bc(_round_paths(work, best)[0])
    baselines.save_bc(out, chosen, extra={"dagger": {"round": best, "rounds": table}})
    atomic_write_json(table_path(out),
                      {"model": model, "chosen_round": best, "settings": settings, "rounds": table})
    return {"chosen_round": best, "rounds": table}


def table_path(checkpoint: str | Path) -> Path:
    """Where the rounds' table of a DAgger checkpoint lies: ``<checkpoint>.dagger.json``."""
    checkpoint = Path(checkpoint)
    return checkpoint.with_name(checkpoint.name + ".dagger.json")


def load_table(checkpoint: str | Path) -> dict:
    """The rounds' table of a DAgger checkpoint (model, chosen_round, settings, rounds)."""
    path = table_path(checkpoint)
    if not path.exists():
        raise DAggerError(f"{path}: no DAgger table (a clone, or trained before DAgger)")
    return json.loads(path.read_text())


def run_items(spec: dict, items: list, cfg: DAggerConfig, progress: bool = False, desc: str = "") -> list[dict]:
    """:func:`run_item` over ``items`` on ``cfg.workers`` processes, sorted by item."""
    results = []
    with Runner(partial(run_item, spec), cfg.backend, min(cfg.workers, max(len(items), 1))) as runner:
        for _, res in tqdm(runner.map(items), total=len(items), desc=desc, disable=not progress,
                           mininterval=2):
            results.append(res)
    results.sort(key=lambda x: tuple(x["item"]))
    return results


def rounds_table(table: list[dict]) -> str:
    """The rounds as a markdown table (held-out success per arm count, labels, time)."""
    arms = list(table[0]["held_out"])
    head = ("| round | beta | " + " | ".join(f"{a} arm{'s' if a != '1' else ''}" for a in arms)
            + " | mean | labelled states | unlabelled | rollout success | minutes |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for e in table:
        mins = sum(e.get(k, 0.0) for k in ("rollout_seconds", "train_seconds", "eval_seconds")) / 60
        lines.append(f"| {e['round']} | {e['beta']:.3g} | "
                     + " | ".join(f"{e['held_out'][a]:.2f}" for a in arms)
                     + f" | {e['held_out_mean']:.3f} | {e.get('labelled', '-')} | "
                     f"{e.get('unlabelled', '-')} | "
                     + (f"{e['rollout_success']:.2f}" if "rollout_success" in e else "-")
                     + f" | {mins:.1f} |")
    return "\n".join(lines)


def prepare_baselines(data_dir: str | Path, paths: dict[str, Path], profile, train: bool,
                      record_in: str | Path | None = None) -> dict[str, dict]:
    """Notebook 04_baselines: for Baseline-LD and -ED, the behaviour clone (``paths[name-bc]``)
    and DAgger from it (``paths[name]``) on the expert data of ``data_dir`` with the settings of
    ``profile`` (a :class:`~dgmap.experiments.profiles.Profile`), when ``train`` or when the
    checkpoint is missing; what is trained is recorded in the manifest ``record_in``. Returns
    each baseline's rounds' table (those of the checkpoints found, if they have one)."""
    from dgmap import manifest as mf

    tables = {}
    for name in ARMS:
        clone, path = paths[f"{name}-bc"], paths[name]
        if train or not clone.exists():
            log = baselines.train_bc(data_dir, clone, profile.baselines.config(name))
            print(f"{name}-bc", baselines.describe(log))
            if record_in:  # only a baseline trained here: the shipped ones are already listed
                mf.record(record_in, f"checkpoint-{name}-bc-{profile.name}", "checkpoint", clone)
        if train or not path.exists():
            run(name, data_dir, path, profile.baselines.config(name), profile.baselines.dagger(name),
                init=clone)
            if record_in:
                mf.record(record_in, f"checkpoint-{name}-{profile.name}", "checkpoint", path)
                mf.record(record_in, f"dagger-{name}-{profile.name}", "run", table_path(path))
        print(name, path, "from", clone)
        if table_path(path).exists():
            tables[name] = load_table(path)
    return tables
