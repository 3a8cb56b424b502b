"""Should Repair sample the dual-arm model's one-step student? Judged episode by episode.

    python tools/dual_student.py --student checkpoints/dual-1step_cpu.safetensors \
        --out runs/dual-student [--arms 4 6 8] [--per-arms 20] [--workers 2]

The conflict suite of notebook 09 (``--per-arms`` tasks per arm count, medium, seed 0: tasks
whose arms' own expert plans collide side by side, so Repair is called in almost every
episode), DG-MAP as shipped against DG-MAP with ``repair_proposals=student`` (everything else
the same), both under the suite's machine-independent budget (notebook 09's 150 search nodes a
call, 1000 an episode). The rule, fixed before the run (issue 42): adopt the student if it
loses at most 2 more tasks than it wins (only DDIM-4 solved minus only the student solved <= 2,
a non-inferiority margin of 2 tasks). Prints the pairing, the exact test, the Repair time per
Repair call of each, and the verdict.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

KIT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(KIT))

from dgmap.experiments import benchmark, beyond, profiles  # noqa: E402
from dgmap.experiments.stats import exact_paired  # noqa: E402

MARGIN = 2
"""Tasks the student may lose net of those it wins and still be adopted."""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--student", required=True, help="the dual-arm student's checkpoint")
    ap.add_argument("--out", required=True)
    ap.add_argument("--tasks", default=None, help="the suite's folder (default OUT/tasks)")
    ap.add_argument("--arms", type=int, nargs="+", default=[4, 6, 8])
    ap.add_argument("--per-arms", type=int, default=20)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    out = Path(args.out)
    folder = Path(args.tasks) if args.tasks else out / "tasks"
    draws = beyond.make_suite(folder, args.arms, args.per_arms, progress=True)
    print({n: f"{d['kept']} of {d['drawn']}" for n, d in draws.items()})
    # a checkpoint folder with the shipped models and the student beside them
    ckpt = out / "checkpoints"   # one folder for the run, so that it resumes
    ckpt.mkdir(parents=True, exist_ok=True)
    for f in profiles.shipped_checkpoints().iterdir():
        if not f.name.startswith("dual-1step") and not (ckpt / f.name).exists():
            (ckpt / f.name).symlink_to(f.resolve())
    if Path(args.student).resolve() != (ckpt / "dual-1step_cpu.safetensors").resolve():
        shutil.copy(args.student, ckpt / "dual-1step_cpu.safetensors")
    budget = dict(options={"max_nodes": profiles.CALL_NODES}, node_budget=profiles.EPISODE_NODES)
    runs = {}
    for label, extra in (("DDIM-4", {}), ("student", {"repair_proposals": "student"})):
        runs[label] = benchmark.read_results(benchmark.run_benchmark(
            folder, "dgmap", out / label, args.workers, checkpoints=ckpt, profile="cpu",
            options={**budget["options"], **extra}, node_budget=budget["node_budget"]))
    a = {r["task_id"]: r for r in runs["DDIM-4"]}
    b = {r["task_id"]: r for r in runs["student"]}
    only_a = sum(a[t]["success"] and not b[t]["success"] for t in a)
    only_b = sum(b[t]["success"] and not a[t]["success"] for t in a)
    for label, recs in runs.items():
        repairs = sum(r["repairs"] for r in recs)
        secs = sum(r["repair_seconds"] for r in recs)
        print(f"{label}: {sum(r['success'] for r in recs)}/{len(recs)} solved; {repairs} Repairs, "
              f"{1000 * secs / max(repairs, 1):.1f} ms of Repair sampling per Repair; "
              f"episodes meeting a conflict {sum(benchmark.met_conflict(r) for r in recs)}")
    for n in args.arms:
        ids = [t for t in a if a[t]["arms"] == n]
        print(f"  {n} arms: DDIM-4 {sum(a[t]['success'] for t in ids)}/{len(ids)}, "
              f"student {sum(b[t]['success'] for t in ids)}/{len(ids)}")
    adopt = only_a - only_b <= MARGIN
    print(f"only DDIM-4 {only_a}, only the student {only_b} (exact p = {exact_paired(only_a, only_b):.3g}): "
          f"net loss {only_a - only_b} against the margin {MARGIN}: "
          + ("ADOPT the student" if adopt else "keep DDIM-4 in Repair"))


if __name__ == "__main__":
    main()
