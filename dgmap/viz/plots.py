"""Figures the notebooks show: task layouts and what a collection gathered."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from dgmap.data import collect, dataset
from dgmap.world import ur5
from dgmap.world.tasks import REACH, Task


def plot_layout(task: Task, ax=None):
    """Top view of a task: bases with their reach circles, targets, arm indices."""
    ax = ax or plt.gca()
    for i, (base, target) in enumerate(zip(task.base_poses, task.target_eff_poses)):
        c = f"C{i}"
        ax.add_patch(plt.Circle(base[:2], REACH, color=c, alpha=0.12))
        ax.plot(*base[:2], "s", color=c)
        ax.plot(*target[:2], "*", color=c, markersize=12)
        ax.annotate(f"arm {i}", base[:2], textcoords="offset points", xytext=(5, 5))
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set(title=f"{task.id}: difficulty {task.difficulty:.2f}", xlabel="x (m)", ylabel="y (m)")
    return ax


def collection_summary(folders: dict[str, str | Path]) -> dict[str, dict]:
    """Per kind: kept demonstrations, attempts, expert success rate (kept per attempt that was
    planned: dual tasks skipped for having no conflict do not count), rejects by reason,
    planning seconds per demonstration (median), steps per demonstration (median)."""
    out = {}
    for kind, folder in folders.items():
        stats = collect.shard_stats(folder)
        kept = [s for s in stats if s["kept"]]
        rejects: dict[str, int] = {}
        for s in stats:
            for reason, n in s["rejects"].items():
                rejects[reason] = rejects.get(reason, 0) + n
        attempts = sum(s["attempts"] for s in stats)
        planned = attempts - rejects.get("no_conflict", 0)  # skipped by choice, not failures
        out[kind] = {
            "kept": len(kept), "attempts": attempts,
            "expert_success": len(kept) / max(planned, 1), "rejects": rejects,
            "plan_seconds_median": float(np.median([s["plan_seconds"] for s in kept])) if kept else None,
            "steps_median": float(np.median([s["steps"] for s in kept])) if kept else None,
        }
    return out


def plot_collection(folders: dict[str, str | Path]):
    """Four panels: demonstration lengths, planning time, expert success and joint coverage."""
    fig, axes = plt.subplots(1, 4, figsize=(18, 3.8))
    summary = collection_summary(folders)
    for k, (kind, folder) in enumerate(folders.items()):
        stats = [s for s in collect.shard_stats(folder) if s["kept"]]
        axes[0].hist([s["steps"] for s in stats], bins=30, alpha=0.6, label=kind)
        axes[1].hist(np.log10([max(s["plan_seconds"], 1e-5) for s in stats]), bins=30, alpha=0.6,
                     label=kind)
        data = dataset.load_dataset(Path(folder) / "dataset.zarr")
        q = data.data["obs"][:, :ur5.N_JOINTS]
        if k == 0:
            axes[3].hist2d(q[:, 0], q[:, 1], bins=60, cmap="viridis")
            axes[3].set(title=f"joint coverage ({kind}): q1 vs q2", xlabel="q1 (rad)", ylabel="q2 (rad)")
    kinds = list(summary)
    axes[2].bar(kinds, [summary[k]["expert_success"] for k in kinds], color=[f"C{i}" for i in range(len(kinds))])
    axes[2].set(title="expert success per planned attempt", ylim=(0, 1))
    axes[0].set(title="demonstration length", xlabel="steps")
    axes[1].set(title="planning time per demonstration", xlabel="log10 seconds")
    for ax in axes[:2]:
        ax.legend()
    fig.tight_layout()
    return fig


def plot_training(histories: dict[str, dict]):
    """Training loss (smoothed) and validation loss per model."""
    fig, axes = plt.subplots(1, len(histories), figsize=(6 * len(histories), 3.6), squeeze=False)
    for ax, (name, h) in zip(axes[0], histories.items()):
        loss = np.asarray(h["loss"])
        k = max(1, len(loss) // 100)
        smooth = np.convolve(loss, np.ones(k) / k, mode="valid")
        ax.plot(np.arange(len(smooth)) + k, smooth, label="train (smoothed)")
        if h["val"]:
            steps, val = zip(*h["val"])
            ax.plot(steps, val, "o-", label="validation")
        ax.set(yscale="log", xlabel="step", ylabel="noise MSE", title=f"{name} model")
        ax.legend()
    fig.tight_layout()
    return fig


def plot_denoising(trace: list, joint: int = 0, every: int = 1):
    """One joint's 16-step delta sequence across the denoising steps, noise to sample."""
    fig, ax = plt.subplots(figsize=(7, 3.6))
    shown = trace[::every] + ([trace[-1]] if (len(trace) - 1) % every else [])
    cmap = plt.get_cmap("viridis")
    for n, (k, x) in enumerate(shown):
        ax.plot(np.asarray(x[0, :, joint]), color=cmap(n / max(1, len(shown) - 1)), label=f"k={k}")
    ax.set(xlabel="action index in the segment", ylabel=f"delta q{joint + 1} (rad)",
           title="denoising one candidate (dark: noisy, light: final)")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    return fig


def plot_candidates(task: Task, last, ax=None):
    """Top view of one replanning call: every arm's candidate EE paths (grey; the chosen plan in
    the arm's colour; repaired plans included) and the root node's first conflict (red cross)."""
    from dgmap.world import kinematics

    ax = ax or plt.gca()
    plot_layout(task, ax)
    cands = last.candidates
    for i in range(cands.n_arms):
        ee = kinematics.ee_pose(cands.states[i], cands.base_poses[i])[..., :3]
        for b, path in enumerate(ee):
            chosen = last.result is not None and b == last.result.plan[i]
            ax.plot(path[:, 0], path[:, 1], color=f"C{i}" if chosen else "0.6",
                    lw=2.5 if chosen else 0.8, zorder=3 if chosen else 2)
    hit = last.root_hit
    if hit is not None and hit.kind == "arm":
        for a in (hit.i, hit.j):
            p = kinematics.ee_pose(cands.states[a][last.root[a], hit.step], cands.base_poses[a])
            ax.plot(p[0], p[1], "x", color="red", ms=12, mew=3, zorder=4)
    ax.set_title(f"{task.id}: candidates (chosen in colour), first conflict x")
    return ax
