"""Planning latency per replanning call: DG-MAP as the kit runs it vs the `reference`
configuration (the released code's way with the same networks: DDPM 100, arms sampled one
after another, the eager network, PyBullet checks pair by pair), on the SAME recorded planning
states, in one run, with each call's split into its parts.

    python bench/planning.py                 # 3..8 arms, 5 states of each kind, plus 6 episodes each way
    python bench/planning.py --episodes 0    # latency only
    python bench/planning.py --plot docs/figures/latency.png --json latency.json
    python bench/planning.py --arms 8 16 --episodes 0 --no-earlier --kit denoise_steps=2
                                             # the 16-arm call against the 8-arm one, a lossy option
    python bench/planning.py --arms 8 16 --episodes 0 --no-earlier \
        --column ddim3:denoise_steps=3 --column student:proposals=student
                                             # candidates side by side on the same states

Planning states are recorded by running DG-MAP on hard test-namespace tasks and keeping the
world (its 2-frame history) before a replanning call, of two kinds, each timed apart: ``free``,
a call whose root plan has no conflict (the common call), and ``repair``, a call whose search
makes at least one Repair (the dual-arm model sampling inside the search). The kind is that of
the recording planner's own call. Every planner sees each state with the same seed, the
planners taking turns state by state. Columns: the kit (and any ``--column``: the kit with
other PlannerConfig fields); the kit's search settings with the earlier default's sampling
(B = 10, DDIM-10, eager network: what the speed work started from); the reference.
s/call is the median call; the split is the MEAN call as the sum of its means (milliseconds):
sample = the single-arm model's candidates, repair = the dual-arm model's Repair samples,
check = self/floor checks and FindFirstCollision, search = bookkeeping (candidates' states and
costs, nodes), observe = building observations, escape = the solo escapes' BiRRT, other = the
rest of the call (its mean less the parts).
Success: the planners on the same small task set (one hard task per arm count by default), with
Wilson intervals.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time
from pathlib import Path

THREADS = next((a.split("=")[1] for a in sys.argv if a.startswith("--threads=")), "2")
os.environ.setdefault("OMP_NUM_THREADS", THREADS)
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from dgmap.world import tasks  # noqa: E402
from dgmap.world.env import World  # noqa: E402
from dgmap.planner import REFERENCE, PlannerConfig, run_episode  # noqa: E402
from dgmap.experiments.benchmark import make_planner  # noqa: E402
from dgmap.experiments.stats import wilson  # noqa: E402

PARTS = ("sample", "repair", "check", "search", "observe", "escape")
EARLIER = dict(samples=10, denoise_steps=10, engine="eager", proposals="diffusion")
"""The default sampling this work started from (B = 10, DDIM-10, the eager network)."""


KINDS = ("free", "repair")
"""The two kinds of planning call timed: ``free``, a call whose root plan has no conflict (no
Repair: the common call), and ``repair``, a call whose search makes at least one Repair (the
dual-arm model samples in the search: the costly call)."""


def record_states(planner, n_arms: int, count: int, seed: int, max_tasks: int = 80,
                  per_episode: int = 2) -> dict[str, list[tuple]]:
    """Per kind of call (:data:`KINDS`), ``count`` (task, history) pairs: the world (its 2-frame
    history) before a replanning call of ``planner`` in DG-MAP episodes on hard test tasks,
    classified by that call's own record; at most ``per_episode`` of a kind from one episode,
    tasks drawn until both kinds have ``count`` (or ``max_tasks`` were run)."""
    out = {kind: [] for kind in KINDS}
    for k, task in enumerate(tasks.generate_tasks(n_arms, "hard", max_tasks, seed=seed, split="test")):
        got = {kind: 0 for kind in KINDS}

        def keep(world, _planner, record):
            kind = "repair" if record.repairs > 0 else "free" if not record.root_conflict else None
            if kind and got[kind] < per_episode and len(out[kind]) < count:
                got[kind] += 1
                out[kind].append((task, world.trajectory[max(0, world.steps - 1):world.steps + 1].copy()))

        run_episode(planner, task, on_call=keep)
        if all(len(v) >= count for v in out.values()):
            break
    return out


def time_call(planner, task, hist, seed: int) -> tuple[float, dict[str, float]]:
    """Seconds of one ``plan`` call from the recorded state, and its parts (seconds)."""
    with World(task) as world:
        world.set_history(hist)
        planner.reset(seed)
        t0 = time.perf_counter()
        _, _, record = planner.plan(world)
        seconds = time.perf_counter() - t0
    return seconds, {p: getattr(record, f"{p}_seconds") for p in PARTS}


def measure(planners: dict, states) -> dict[str, dict]:
    """Per planner over ``states``: the median seconds per call, the mean call and the mean of
    each part (means add up: ``other`` is the mean call less its parts, the time between them).
    The planners take turns state by state, so a drift of the machine's pace within the run
    falls on all of them alike."""
    calls = {name: [] for name in planners}
    for k, (t, h) in enumerate(states):
        for name, planner in planners.items():
            calls[name].append(time_call(planner, t, h, k))
    out = {}
    for name, got in calls.items():
        mean = float(np.mean([c[0] for c in got]))
        parts = {p: float(np.mean([c[1][p] for c in got])) for p in PARTS}
        parts["other"] = mean - sum(parts.values())
        out[name] = {"seconds": float(np.median([c[0] for c in got])), "mean": mean, "parts": parts}
    return out


def split(got: dict) -> str:
    """The mean call as the sum of its parts, in milliseconds."""
    return f"{got['mean'] * 1e3:.0f}=" + "+".join(f"{got['parts'][p] * 1e3:.0f}" for p in (*PARTS, "other"))


def plot(rows: list[dict], path: str) -> None:
    """Seconds per call vs arms (log scale), a line per planner and kind of call, and the kit's
    mean call split into its parts, a bar per arm count and kind."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4))
    for k, name in enumerate(rows[0]["planners"]):
        for kind, style in zip(KINDS, ("o-", "s--")):
            sub = [r for r in rows if r["kind"] == kind]
            ax.plot([r["arms"] for r in sub], [r["planners"][name]["seconds"] for r in sub], style,
                    color=f"C{k}", label=f"{name}, {kind} calls")
    ax.set(yscale="log", xlabel="arms", ylabel="seconds per replanning call (median)",
           title="DG-MAP's replanning call")
    ax.legend(fontsize=7)
    labels = [f"{r['arms']} {r['kind']}" for r in rows]
    bottom = np.zeros(len(rows))
    for k, part in enumerate((*PARTS, "other")):
        vals = np.array([r["planners"]["kit"]["parts"][part] * 1e3 for r in rows])
        bx.bar(labels, vals, bottom=bottom, color=f"C{k}", label=part)
        bottom += vals
    bx.set(xlabel="arms, kind of call", ylabel="milliseconds (mean call, its parts)",
           title="the kit's call, split")
    bx.tick_params(axis="x", labelrotation=30)
    bx.legend(fontsize=7)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def _kit_options(pairs: list[str]) -> dict:
    """``KEY=VALUE`` strings (read as ``dgmap benchmark --option`` reads them) as PlannerConfig
    fields."""
    from dgmap.cli import parse_option

    fields = {f.name for f in dataclasses.fields(PlannerConfig)}
    out = dict(parse_option(pair) for pair in pairs)
    unknown = sorted(set(out) - fields)
    if unknown:
        raise SystemExit(f"--kit {unknown}: not PlannerConfig fields; expected some of {sorted(fields)}")
    return out


def parse_column(text: str) -> tuple[str, dict]:
    """``NAME:KEY=VALUE,KEY=VALUE`` -> (NAME, PlannerConfig fields)."""
    name, _, pairs = text.partition(":")
    if not name or not pairs:
        raise SystemExit(f"--column {text!r}: expected NAME:KEY=VALUE[,KEY=VALUE...]")
    return name, _kit_options(pairs.split(","))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoints", help="folder of the models (default: the kit's shipped checkpoints/)")
    ap.add_argument("--profile", default="cpu")
    ap.add_argument("--states", type=int, default=5,
                    help="recorded planning states per arm count and kind of call (free, repair)")
    ap.add_argument("--arms", type=int, nargs="+", default=[3, 4, 5, 6, 7, 8])
    ap.add_argument("--episodes", type=int, default=6,
                    help="hard tasks for the success comparison (spread over the arm counts)")
    ap.add_argument("--threads", default=THREADS, help="torch threads for every planner (--threads=N)")
    ap.add_argument("--no-earlier", action="store_true", help="skip the earlier default's column")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--plot", help="write the latency figure here (PNG)")
    ap.add_argument("--json", help="write the measured rows here")
    ap.add_argument("--kit", action="append", default=[], metavar="KEY=VALUE",
                    help="a PlannerConfig field of the kit's column, e.g. denoise_steps=2 (repeatable)")
    ap.add_argument("--column", action="append", default=[], metavar="NAME:KEY=VALUE[,...]",
                    help="one more kit column with these PlannerConfig fields, timed on the same "
                         "states in the same run, e.g. ddim3:denoise_steps=3 (repeatable)")
    args = ap.parse_args()
    threads = int(args.threads)
    torch.set_num_threads(threads)
    def make(name: str, **options):
        return make_planner(name, args.checkpoints, args.profile, {"threads": threads, **options})

    kit_options = _kit_options(args.kit)
    planners = {"kit": make("dgmap", **kit_options)}
    columns = dict(map(parse_column, args.column))
    for name, options in columns.items():
        if name in ("kit", "earlier", "reference"):
            raise SystemExit(f"--column {name!r}: that name is taken")
        planners[name] = make("dgmap", **{**kit_options, **options})
    recorder = make("dgmap") if kit_options else planners["kit"]
    if not args.no_earlier:
        planners["earlier"] = make("dgmap", **{**kit_options, **EARLIER})
    planners["reference"] = make("reference")
    k = planners["kit"].config
    for name, options in columns.items():
        print(f"{name}: the kit with {options}")
    print(f"{platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__} with "
          f"{threads} thread(s) for every planner")
    earlier = "earlier: B = 10, DDIM-10, eager network; " if "earlier" in planners else ""
    sampling = (f"the one-step student (Repair: {k.sampler.upper()}-{k.denoise_steps})"
                if k.proposals == "student" else f"{k.sampler.upper()}-{k.denoise_steps}")
    print(f"kit: B = {k.samples}, {sampling}, {k.engine} network, all "
          f"arms in one batch, compiled checks; {earlier}reference: B = {REFERENCE.samples}, "
          f"DDPM-{REFERENCE.denoise_steps}, eager network, arm by arm, PyBullet pair by pair")
    print(f"split in ms, the mean call = {'+'.join((*PARTS, 'other'))} (means: they add up); "
          "s/call: the median; ratios: of the medians")
    fast = [name for name in planners if name not in ("earlier", "reference")]
    head = f"{'arms':>4} {'kind':>6} {'n':>2} " + " ".join(f"{name + ' s/call':>15} {'split':>26}" for name in planners)
    head += "".join(f" {'ref/' + name:>10}" for name in fast)
    head += f" {'vs earlier':>10}" if "earlier" in planners else ""
    if 8 in args.arms and max(args.arms) > 8:
        head += "".join(f" {name + ' vs 8':>12}" for name in fast)
    print(head)
    rows = []
    for n in args.arms:
        # recorded by the default planner, whatever --kit sets: runs with different --kit
        # options time the same states
        by_kind = record_states(recorder, n, args.states, args.seed + n)
        for kind, states in by_kind.items():
            if len(states) < args.states:
                print(f"{n:>4} {kind:>6}: only {len(states)} such states found", flush=True)
            if not states:
                continue
            got = measure(planners, states)
            rows.append({"arms": n, "kind": kind, "states": len(states), "planners": got})
            row = f"{n:>4} {kind:>6} {len(states):>2} " + " ".join(
                f"{g['seconds']:>15.3f} {split(g):>26}" for g in got.values())
            row += "".join(f" {got['reference']['seconds'] / got[name]['seconds']:>9.1f}x" for name in fast)
            if "earlier" in planners:
                row += f" {got['earlier']['seconds'] / got['kit']['seconds']:>9.1f}x"
            eight = next((r for r in rows if r["arms"] == 8 and r["kind"] == kind), None)
            if eight is not None and n > 8:
                row += "".join(f" {got[name]['seconds'] / eight['planners'][name]['seconds']:>11.2f}x"
                               for name in fast)
            print(row, flush=True)
    if args.plot:
        plot(rows, args.plot)
    success = {}
    if args.episodes:
        per = max(1, args.episodes // len(args.arms))
        task_set = [t for n in args.arms for t in tasks.generate_tasks(n, "hard", per,
                                                                       seed=args.seed + 100 + n,
                                                                       split="test")]
        for name, planner in planners.items():
            t0 = time.perf_counter()
            ok = sum(run_episode(planner, t).success for t in task_set)
            success[name] = [ok, len(task_set)]
            lo, hi = wilson(ok, len(task_set))
            print(f"success {name:>9}: {ok}/{len(task_set)} (Wilson 95% {lo:.2f}-{hi:.2f}) "
                  f"in {time.perf_counter() - t0:.0f} s", flush=True)

    if args.json:
        Path(args.json).write_text(json.dumps({
            "machine": platform.machine(), "cores": os.cpu_count(), "threads": threads,
            "torch": torch.__version__, "rows": rows, "success": success}, indent=1))


if __name__ == "__main__":
    main()
