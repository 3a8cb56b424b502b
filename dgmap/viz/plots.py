"""Figures the notebooks show: task layouts, what a collection gathered, training, and one
replanning call of DG-MAP in 3-D with its search tree."""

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


def plot_distillation(history: dict):
    """A one-step student's distillation (:func:`dgmap.models.distil.distil`): its training loss
    and its held-out distance to the teacher's DDIM actions, beside the teacher's own DDIM-1
    and DDIM-2 from the same noise (what fewer steps cost without a student)."""
    fig, ax = plt.subplots(figsize=(6, 3.6))
    loss = np.asarray(history["loss"])
    k = max(1, len(loss) // 100)
    ax.plot(np.arange(len(loss) - k + 1) + k, np.convolve(loss, np.ones(k) / k, mode="valid"),
            label="train (smoothed)")
    if history["val"]:
        steps, val = zip(*history["val"])
        ax.plot(steps, val, "o-", label="student, held out")
    teacher = history["config"]["teacher_steps"]
    for (s, d), style in zip(sorted(history.get("teacher_ddim", {}).items()), ("--", ":")):
        ax.axhline(d, color="k", ls=style, lw=1, label=f"teacher DDIM-{s}")
    ax.set(yscale="log", xlabel="step", ylabel=f"MSE to the teacher's DDIM-{teacher}",
           title="the one-step student")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def plot_dagger(runs: dict[str, list[dict]]):
    """DAgger's curve per baseline: held-out success per arm count and their mean against the
    round (round 0: the behaviour clone), with the labelled states gathered so far."""
    fig, axes = plt.subplots(1, len(runs), figsize=(6 * len(runs), 3.6), squeeze=False)
    for ax, (name, table) in zip(axes[0], runs.items()):
        rounds = [e["round"] for e in table]
        for arms in table[0]["held_out"]:
            ax.plot(rounds, [e["held_out"][arms] for e in table], ".-", alpha=0.6,
                    label=f"{arms} arm{'s' if arms != '1' else ''}")
        ax.plot(rounds, [e["held_out_mean"] for e in table], "ko-", lw=2, label="mean")
        ax.set(xlabel="round (0: the clone)", ylabel="held-out success", ylim=(-0.02, 1.02),
               title=name, xticks=rounds)
        twin = ax.twinx()
        twin.bar(rounds, [e.get("aggregate", 0) for e in table], alpha=0.15, color="C7")
        twin.set_ylabel("labelled arm-states (aggregate)")
        ax.set_zorder(twin.get_zorder() + 1)
        ax.patch.set_visible(False)
        ax.legend(fontsize=8, loc="lower right")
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


# --- One replanning call in 3-D and its search tree (notebook 03, in the order of Algorithm 1) ---
#
# The 3-D figures read a call's candidates (``dgmap.planner.search.Candidates``: q0, base_poses,
# states) and the search tree (``SearchResult.tree``: parent, b, cost, hit, made_by) by their
# public fields only. An arm is drawn as a stick through its link frames, in the colours of the
# Rerun recording; contacts are placed on the collision capsules (``ur5.CAPSULES``), the very
# geometry FindFirstCollision tests. Zoomed panels clip what leaves their box.

KIND_COLOURS = {"root": "0.25", "rebranch": "tab:blue", "repair": "tab:orange"}
"""Edge colour per way a node was made (the root has no edge)."""
SOLUTION_COLOUR = "gold"
CONTACT_COLOUR = "magenta"
"""Contacts and first collisions: no arm's colour (arm 3 is red)."""


def arm_colour(i: int) -> np.ndarray:
    """Arm i's RGB colour in [0, 1], the one the Rerun recordings use."""
    from dgmap.viz.recording import PALETTE

    return PALETTE[i % len(PALETTE)] / 255.0


def ee_paths(cands, i: int, plans=None) -> np.ndarray:
    """End-effector positions ``(K, T + 1, 3)`` (metres) of arm i's plans ``plans`` (indices into
    its candidates; default all), from its current state (index 0) through the T states."""
    from dgmap.world import kinematics

    plans = range(len(cands.states[i])) if plans is None else list(plans)
    states = cands.states[i][list(plans)]                                    # (K, T, 6)
    start = np.broadcast_to(cands.q0[i], (len(states), 1, 6))
    return kinematics.ee_pose(np.concatenate([start, states], 1), cands.base_poses[i])[..., :3]


def arm_stick(q: np.ndarray, base_pose: np.ndarray) -> np.ndarray:
    """The arm at joint values ``q`` ``(6,)`` (radians) as a polyline ``(2 C, 3)`` (metres)
    through its collision capsules' axes, base to tool (``ur5.CAPSULES`` runs link by link, so
    the short hops between one capsule's end and the next one's start stay inside the arm)."""
    from dgmap.world import collision

    return collision.arm_segments(np.asarray(q, dtype=np.float64), base_pose).reshape(-1, 3)


def draw_arm(ax, q: np.ndarray, base_pose: np.ndarray, color, lw: float = 3.0,
             alpha: float = 1.0, label: str | None = None) -> np.ndarray:
    """Draw the arm at ``q`` on 3-D axes (see :func:`arm_stick`); returns its points."""
    pts = arm_stick(q, base_pose)
    ax.plot(*pts.T, color=color, lw=lw, alpha=alpha, solid_capstyle="round",
            solid_joinstyle="round", label=label, axlim_clip=True)
    return pts


def contact_points(q_a: np.ndarray, base_a: np.ndarray, q_b: np.ndarray,
                   base_b: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Where two arms come closest on their capsules: points ``(3,)`` on arm a's and arm b's
    surfaces (metres) and the gap between them (negative: they overlap). The capsule axes are
    sampled every few millimetres, which is plenty for a marker in a figure."""
    from dgmap.world import collision, ur5

    s = np.linspace(0.0, 1.0, 41)[:, None]
    pts, radii = [], np.repeat(ur5.CAPSULE_RADII, len(s))
    for q, base in ((q_a, base_a), (q_b, base_b)):
        segs = collision.arm_segments(np.asarray(q, dtype=np.float64), base)         # (C, 2, 3)
        pts.append((segs[:, None, 0] * (1 - s) + segs[:, None, 1] * s).reshape(-1, 3))
    d = np.linalg.norm(pts[0][:, None] - pts[1][None], axis=-1)
    k, m = np.unravel_index(np.argmin(d - radii[:, None] - radii[None]), d.shape)
    u = (pts[1][m] - pts[0][k]) / max(d[k, m], 1e-12)
    return pts[0][k] + radii[k] * u, pts[1][m] - radii[m] * u, float(d[k, m] - radii[k] - radii[m])


def scene_axes(task: Task, ax=None, figsize=(12, 6)):
    """3-D axes for ``task`` (a new figure when ``ax`` is None): every base (square on the floor)
    and target (star) in its arm's colour. Call :func:`fit_3d` once everything is drawn."""
    if ax is None:
        ax = plt.figure(figsize=figsize).add_subplot(projection="3d")
    for i, (base, target) in enumerate(zip(task.base_poses, task.target_eff_poses)):
        ax.scatter(*base[:3], marker="s", s=40, color=arm_colour(i), axlim_clip=True)
        ax.scatter(*target[:3], marker="*", s=220, color=arm_colour(i), edgecolor="k", lw=0.6,
                   zorder=6, axlim_clip=True)
    ax.set(xlabel="x (m)", ylabel="y (m)", zlabel="z (m)")
    return ax


def fit_3d(ax, points: np.ndarray, pad: float = 0.1, floor: bool = True) -> None:
    """Limits around ``points`` ``(..., 3)`` (metres, plus ``pad``; with ``floor`` the floor
    z = 0 too), one scale on all three axes so that distances read true."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    lo, hi = p.min(0) - pad, p.max(0) + pad
    if floor:
        lo[2] = min(lo[2], 0.0)
    ax.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]), zlim=(lo[2], hi[2]))
    ax.set_box_aspect(hi - lo)


def _draw_paths(ax, paths: np.ndarray, color, lw: float = 1.0, alpha: float = 0.85,
                ls: str = "-", label: str | None = None, dots: bool = False) -> None:
    """EE paths ``(K, T + 1, 3)`` (``dots``: a dot per state); one that does not move (a hold
    plan) as a ring."""
    for n, path in enumerate(paths):
        lab = label if n == 0 else None
        if np.ptp(path, axis=0).max() < 1e-6:
            ax.scatter(*path[0], s=110, facecolor="none", edgecolor=color, lw=1.8, label=lab,
                       axlim_clip=True)
        else:
            ax.plot(*path.T, color=color, lw=lw, alpha=alpha, ls=ls, label=lab, axlim_clip=True,
                    marker="." if dots else None, ms=3)


def _panels(n: int, top: bool = True, figsize=None):
    """A figure with a wide 3-D panel on top (``top``) and ``n`` small ones below, four a row."""
    cols = min(n, 4)
    rows = -(-n // cols)
    fig = plt.figure(figsize=figsize or (4.2 * cols, 4.2 * rows + (5.5 if top else 0)))
    grid = fig.add_gridspec(rows + top, cols, height_ratios=([1.35] if top else []) + [1] * rows)
    overview = fig.add_subplot(grid[0, :], projection="3d") if top else None
    small = [fig.add_subplot(grid[top + k // cols, k % cols], projection="3d") for k in range(n)]
    return fig, overview, small


def plot_candidates_3d(task: Task, cands, n_plans: int | None = None):
    """Algorithm 1's first lines in 3-D: on top, the whole scene, every arm at its current state
    with the EE paths of its first ``n_plans`` candidates (default all) in its colour; below, one
    panel per arm zoomed on its paths and target. A plan that does not move (the hold plan) is
    a ring at the EE. Returns the figure."""
    fig, top, small = _panels(cands.n_arms)
    scene_axes(task, top)
    everything = [task.base_poses[:, :3], task.target_eff_poses[:, :3]]
    for i, ax in enumerate(small):
        c = arm_colour(i)
        plans = range(n_plans or len(cands.states[i]))
        paths = ee_paths(cands, i, plans)
        for a, alpha in ((top, 0.5), (ax, 0.35)):
            everything.append(draw_arm(a, cands.q0[i], cands.base_poses[i], c, lw=2.5, alpha=alpha))
            _draw_paths(a, paths, c, dots=a is ax)
        scene_axes(task, ax)
        near = np.concatenate([paths.reshape(-1, 3), task.target_eff_poses[i, None, :3]])
        fit_3d(ax, near, pad=0.1 * np.ptp(near, axis=0).max() + 0.005, floor=False)
        g = cands.unary[i][list(plans)]
        ax.tick_params(labelsize=7)
        ax.locator_params(nbins=4)
        span = np.ptp(paths.reshape(-1, 3), axis=0).max()
        ax.set_title(f"arm {i}: {len(paths)} plans, g {g.min():.2f}–{g.max():.2f}, EE paths "
                     f"within {span * 100:.0f} cm", fontsize=10)
        everything.append(paths.reshape(-1, 3))
    top.view_init(elev=35, azim=-65)
    fit_3d(top, np.concatenate(everything))
    top.set_title(f"{task.id}: every arm now and its candidates' EE paths (ring: the hold plan; "
                  f"star: its target); below, zoomed on each arm's paths (a dot per step)")
    fig.tight_layout()
    return fig


def _legend_row(ax, ncol: int = 3) -> None:
    """The 3-D figures' legend: rows at the foot of the figure, clear of the scene (call it
    after ``tight_layout``)."""
    fig = ax.figure
    handles, labels = ax.get_legend_handles_labels()
    rows = -(-len(labels) // ncol)
    fig.subplots_adjust(bottom=0.035 * rows + 0.03)
    fig.legend(handles, labels, loc="lower center", bbox_to_anchor=(0.5, 0.0), ncol=ncol,
               fontsize=9, frameon=False)


def _hit_arms(hit) -> tuple[int, ...]:
    return (hit.i,) if hit.kind != "arm" else (hit.i, hit.j)


def conflict_text(hit, tex: bool = True) -> str:
    """A collision in words: 'arm 0 × arm 1 at t̂=9', 'arm 2 self at t̂=3', 'free' for None."""
    if hit is None:
        return "free"
    what = {"arm": f"arm {hit.i} × arm {hit.j}", "self": f"arm {hit.i} self",
            "ground": f"arm {hit.i} floor"}[hit.kind]
    hat = r"$\hat t$" if tex else "t̂"
    return f"{what} at {hat}={hit.step}"


def plot_conflict_3d(task: Task, cands, b: tuple[int, ...], hit):
    """FindFirstCollision of the joint plan ``b`` (one plan index per arm) in 3-D. Left: the
    whole scene, every arm at the state that motion t̂ = ``hit.step`` (the first colliding one)
    reaches, the arms of the conflict solid and the others faint. Right: zoomed on the contact,
    the two arms at their current state (faint) and at t̂ (solid), their EE paths in ``b``
    (solid up to t̂, dotted after) and the contact (the closest points of their capsules, a
    magenta star). Returns the figure."""
    if hit is None:
        raise ValueError(f"b = {b} has no collision to show")
    arms = _hit_arms(hit)
    fig = plt.figure(figsize=(15, 6.5))
    wide = scene_axes(task, fig.add_subplot(1, 2, 1, projection="3d"))
    zoom = scene_axes(task, fig.add_subplot(1, 2, 2, projection="3d"))
    t = hit.step
    q_hat = [cands.states[i][b[i], t] for i in range(cands.n_arms)]
    everything = [task.base_poses[:, :3]]
    for i in range(cands.n_arms):
        everything.append(draw_arm(wide, q_hat[i], cands.base_poses[i], arm_colour(i),
                                   lw=3.0 if i in arms else 2.0, alpha=1.0 if i in arms else 0.3))
    near = []
    for i in arms:
        c = arm_colour(i)
        path = ee_paths(cands, i, [b[i]])[0]                                 # (T + 1, 3)
        zoom.plot(*path[: t + 2].T, color=c, lw=1.8, marker=".", ms=5,
                  label=f"arm {i}: EE path of plan {b[i]}", axlim_clip=True)
        zoom.plot(*path[t + 1:].T, color=c, lw=1.2, ls=":", axlim_clip=True)
        draw_arm(zoom, cands.q0[i], cands.base_poses[i], c, lw=2.0, alpha=0.25)
        near.append(draw_arm(zoom, q_hat[i], cands.base_poses[i], c, lw=4.0))
        near.append(path)
    if hit.kind == "arm":
        pa, pb, gap = contact_points(q_hat[hit.i], cands.base_poses[hit.i], q_hat[hit.j],
                                     cands.base_poses[hit.j])
        where = (pa + pb) / 2
        label = (f"contact: the capsules {'overlap' if gap < 0 else 'are'} {abs(gap) * 100:.1f} cm"
                 f"{'' if gap < 0 else ' apart'} at this state")
    else:  # a floor contact at the arm's lowest point; a self contact marked at its tool
        stick = arm_stick(q_hat[hit.i], cands.base_poses[hit.i])
        where = stick[np.argmin(stick[:, 2])] if hit.kind == "ground" else stick[-1]
        label = f"arm {hit.i}'s {'lowest point' if hit.kind == 'ground' else 'tool'}"
    for ax in (wide, zoom):
        ax.scatter(*where, marker="*", s=420, color=CONTACT_COLOUR, edgecolor="k", zorder=7,
                   label=label if ax is zoom else None, axlim_clip=True)
    wide.view_init(elev=35, azim=-65)
    fit_3d(wide, np.concatenate(everything))
    box = np.concatenate(near)
    box = box[np.linalg.norm(box - where, axis=-1) < 0.45]  # zoom: what is near the contact
    fit_3d(zoom, np.concatenate([box, where[None]]), pad=0.08, floor=False)
    wide.set_title(f"every arm at $\\hat t$={t} under b = {tuple(int(x) for x in b)}")
    zoom.set_title(f"first collision: {conflict_text(hit)} (faint: now; solid: at $\\hat t$)")
    fig.tight_layout()
    _legend_row(zoom, ncol=3)
    return fig


def changed_arm(tree, k: int) -> int | None:
    """The arm whose plan node k changed from its parent's (None for the root)."""
    parent = tree[k].parent
    if parent < 0:
        return None
    return next((i for i, (x, y) in enumerate(zip(tree[parent].b, tree[k].b)) if x != y), None)


def successors(tree, parent: int, ego: int | None = None) -> dict[str, list[int]]:
    """The children of tree node ``parent`` (that change arm ``ego``'s plan, if given), by how
    they were made: ``{'rebranch': [tree indices], 'repair': [...]}``, in the order made."""
    out: dict[str, list[int]] = {"rebranch": [], "repair": []}
    for k, node in enumerate(tree):
        if node.parent == parent and (ego is None or changed_arm(tree, k) == ego):
            out[node.made_by].append(k)
    return out


def plot_successors_3d(task: Task, cands, tree, parent: int, ego: int,
                       show: tuple[int, int] | None = None):
    """Rebranch and Repair for arm ``ego`` at tree node ``parent`` (which collides with another
    arm), in one 3-D axes zoomed on the conflict: the other arm at the conflict step t̂ with its
    plan in ``parent`` and the contact (magenta star); the ego's EE paths in its Rebranch
    children (its other single-arm samples, grey) and in its Repair children (the dual-arm
    model's new plans, dashed in the ego's colour), each ending in a green dot when its child is
    collision-free and a black cross when not. ``show``: one Rebranch and one Repair child
    (tree indices; default the cheapest of each kind), drawn thick, with the ego arm at t̂
    under each (grey, and in its colour). Returns the figure."""
    node = tree[parent]
    hit = node.hit
    if hit is None or hit.kind != "arm" or ego not in (hit.i, hit.j):
        raise ValueError(f"node {parent} has no conflict between arm {ego} and another: {hit}")
    other = hit.j if ego == hit.i else hit.i
    kids = successors(tree, parent, ego)
    if show is None:
        show = tuple(min(kids[k], key=lambda m: tree[m].cost) if kids[k] else -1
                     for k in ("rebranch", "repair"))
    t = hit.step
    ax = scene_axes(task, figsize=(11, 8))
    c_ego, c_other = arm_colour(ego), arm_colour(other)
    q_other = cands.states[other][node.b[other], t]
    q_ego = cands.states[ego][node.b[ego], t]
    pa, pb, _ = contact_points(q_ego, cands.base_poses[ego], q_other, cands.base_poses[other])
    where = (pa + pb) / 2
    other_stick = draw_arm(ax, q_other, cands.base_poses[other], c_other, lw=4.5,
                           label=f"arm {other} at $\\hat t$ (plan {node.b[other]})")
    ax.scatter(*where, marker="*", s=420, color=CONTACT_COLOUR, edgecolor="k", zorder=7,
               label=f"the contact of #{parent} at $\\hat t$={t}", axlim_clip=True)
    parent_stick = draw_arm(ax, q_ego, cands.base_poses[ego], c_ego, lw=2.5, alpha=0.3,
                            label=f"arm {ego} at $\\hat t$ in #{parent} (plan {node.b[ego]}): collides")
    pts = [where[None], other_stick[-10:], parent_stick[-10:]]
    styles = {"rebranch": dict(color="0.5", ls="-"), "repair": dict(color=c_ego, ls="--")}
    names = {"rebranch": f"Rebranch: arm {ego}'s other single-arm samples",
             "repair": "Repair: the dual-arm model's new plans"}
    for kind, members in kids.items():
        for n, k in enumerate(members):
            thick = k in show
            path = ee_paths(cands, ego, [tree[k].b[ego]])
            _draw_paths(ax, path, lw=3.0 if thick else 1.1, alpha=1.0 if thick else 0.75,
                        label=names[kind] if n == 0 else None, **styles[kind])
            free = tree[k].hit is None
            ax.scatter(*path[0, -1], marker="o" if free else "x", s=80 if thick else 25,
                       color="tab:green" if free else "k", zorder=6, axlim_clip=True)
            pts.append(path[0])
            if thick:
                q = cands.states[ego][tree[k].b[ego], t]
                stick = draw_arm(ax, q, cands.base_poses[ego], styles[kind]["color"], lw=3.0,
                                 alpha=0.9, label=f"arm {ego} at $\\hat t$ in #{k} ({kind}, plan "
                                 f"{tree[k].b[ego]}): g={tree[k].cost:.2f}, "
                                 f"{conflict_text(tree[k].hit)}")
                pts.append(stick[-10:])
    fit_3d(ax, np.concatenate(pts), pad=0.08, floor=False)
    ax.set_title(f"expanding node #{parent}: arm {ego}'s plans in its children, against arm "
                 f"{other}\n(EE path end: green dot = the child is collision-free, x = it "
                 f"collides; thick: arm {ego} at $\\hat t$ in one child of each kind)")
    ax.figure.tight_layout()
    _legend_row(ax, ncol=2)
    return ax.figure


def plot_execution_3d(task: Task, cands, plan: tuple[int, ...], steps: int,
                      executed: np.ndarray | None = None):
    """The receding horizon. On top, the whole scene: every arm's EE path in the chosen
    ``plan``, the ``steps`` (t*) the world executes solid and the rest of the horizon dotted
    (replanned), each arm at its current state (faint) and after t* steps (solid), where the
    next call starts. Below, one panel per arm zoomed on its path (a dot per step). ``executed``
    ``(<= steps + 1, N, 6)``: the world's states over those steps, as black crosses on the
    paths. Returns the figure."""
    from dgmap.world import kinematics

    fig, top, small = _panels(cands.n_arms)
    scene_axes(task, top)
    world_ee = None
    if executed is not None:
        world_ee = kinematics.ee_pose(np.asarray(executed, dtype=np.float64),
                                      task.base_poses)[..., :3]              # (S, N, 3)
    pts = [task.base_poses[:, :3], task.target_eff_poses[:, :3]]
    for i, ax in enumerate(small):
        c = arm_colour(i)
        scene_axes(task, ax)
        path = ee_paths(cands, i, [plan[i]])[0]
        q_end = cands.states[i][plan[i], steps - 1] if steps else cands.q0[i]
        for a in (top, ax):
            a.plot(*path[: steps + 1].T, color=c, lw=2.5, marker="." if a is ax else None, ms=5,
                   label=f"arm {i}: plan {plan[i]}" if a is top else None, axlim_clip=True)
            a.plot(*path[steps:].T, color=c, lw=1.2, ls=":", axlim_clip=True)
            draw_arm(a, cands.q0[i], cands.base_poses[i], c, lw=2.0, alpha=0.25)
            stick = draw_arm(a, q_end, cands.base_poses[i], c, lw=3.0)
            if world_ee is not None:
                a.scatter(*world_ee[:, i].T, marker="x", s=14 if a is top else 30, color="k",
                          label="the world's states" if a is top and i == 0 else None,
                          zorder=6, axlim_clip=True)
        pts += [path, stick]
        near = np.concatenate([path, task.target_eff_poses[i, None, :3]])
        fit_3d(ax, near, pad=0.1 * np.ptp(near, axis=0).max() + 0.005, floor=False)
        ax.tick_params(labelsize=7)
        ax.locator_params(nbins=4)
        moved = np.linalg.norm(path[steps] - path[0])
        ax.set_title(f"arm {i}: plan {plan[i]}, EE moves {moved * 100:.1f} cm in t* steps",
                     fontsize=10)
    top.view_init(elev=35, azim=-65)
    fit_3d(top, np.concatenate(pts))
    top.set_title(f"execute t* = {steps} of {len(cands.states[0][0])} steps (solid; dotted: "
                  f"replanned); the arms faint now, solid after t*; below, each arm's EE path zoomed")
    fig.tight_layout()
    _legend_row(top, ncol=cands.n_arms + 1)
    return fig


def tree_solution(tree, plan: tuple[int, ...] | None = None) -> int:
    """The index in ``tree`` of the node the search returned: the node with plan tuple ``plan``,
    or (None) the search's own rule read from the tree: the cheapest collision-free node, else
    the one whose first collision comes latest, then the cheapest, then the oldest."""
    if not tree:
        raise ValueError("an empty search tree has no solution")
    if plan is not None:
        found = [k for k, node in enumerate(tree) if tuple(node.b) == tuple(plan)]
        if not found:
            raise ValueError(f"no node of the tree ({len(tree)} nodes) has the plan {tuple(plan)}")
        return found[0]
    return min(range(len(tree)), key=lambda k: (tree[k].hit is not None,
                                                 -tree[k].hit.step if tree[k].hit else 0,
                                                 tree[k].cost, k))


def tree_path(tree, k: int) -> list[int]:
    """Tree indices from the root to node ``k``."""
    path = [k]
    while tree[path[-1]].parent >= 0:
        path.append(tree[path[-1]].parent)
    return path[::-1]


def _check_tree(tree) -> None:
    if not tree:
        raise ValueError("plot_search_tree needs a tree with at least the root")
    for k, node in enumerate(tree):
        if (k == 0) != (node.parent < 0) or node.parent >= k:
            raise ValueError(f"tree node {k} has parent {node.parent}: the root must be node 0 "
                             f"and every other node made after its parent")
        if node.made_by not in KIND_COLOURS:
            raise ValueError(f"tree node {k} was made by {node.made_by!r}: expected "
                             f"{', '.join(KIND_COLOURS)}")


def plot_search_tree(tree, plan: tuple[int, ...] | None = None, max_children: int = 4, ax=None):
    """The search tree (``SearchResult.tree``), root on the left, one column per depth.

    Each node: its index (the order made), the arm and plan it changed, its cost g and its first
    collision (a black cross and 'arm i × arm j at t̂', or a green dot and 'free'). Edges are
    coloured by how the child was made (:data:`KIND_COLOURS`: Rebranch, Repair); the path from
    the root to the returned node (:func:`tree_solution` of ``plan``) is drawn thick in gold.
    Per parent and kind, the ``max_children`` cheapest leaves are drawn and the others summed
    up in one line ('+k more ...'); nodes with children and the solution path are always drawn.
    Returns the figure."""
    _check_tree(tree)
    best = tree_solution(tree, plan)
    on_path = set(tree_path(tree, best))
    children: dict[int, list[int]] = {k: [] for k in range(len(tree))}
    for k, node in enumerate(tree[1:], 1):
        children[node.parent].append(k)
    # What each parent shows: per kind, the kept children (inner nodes, the solution path and
    # the cheapest leaves) in the order made, then one summary row for the rest.
    rows: dict[int, list] = {}
    for k, kids in children.items():
        shown = []
        for kind in ("rebranch", "repair"):
            mine = [m for m in kids if tree[m].made_by == kind]
            leaves = sorted((m for m in mine if not children[m] and m not in on_path),
                            key=lambda m: (tree[m].cost, m))
            keep = set(leaves[:max_children]) | {m for m in mine if children[m] or m in on_path}
            shown += sorted(keep)
            rest = [m for m in mine if m not in keep]
            if rest:
                shown.append((kind, rest))
        rows[k] = shown
    # Layout: leaves (and summaries) take consecutive rows top-down; a parent sits at the middle
    # of its children's rows.
    pos: dict = {}
    row = [0]

    def place(item, depth: int) -> float:
        if isinstance(item, tuple) or not rows[item]:
            y = -row[0]
            row[0] += 1
        else:
            ys = [place(child, depth + 1) for child in rows[item]]
            y = (max(ys) + min(ys)) / 2
        pos[item if not isinstance(item, tuple) else (item[0], item[1][0])] = (depth, y)
        return y

    place(0, 0)
    depth = max(x for x, _ in pos.values())
    if ax is None:
        _, ax = plt.subplots(figsize=(3.6 * (depth + 1) + 1.0, 0.3 * row[0] + 1.6))
    fig = ax.figure
    for k, items in rows.items():
        if k not in pos:
            continue  # a leaf summed up in its parent's '+k more' line
        x0, y0 = pos[k]
        for item in items:
            if isinstance(item, tuple):
                kind, rest = item
                x1, y1 = pos[(kind, rest[0])]
                ax.plot([x0, x1], [y0, y1], color=KIND_COLOURS[kind], lw=0.8, ls="--",
                        alpha=0.7, gid=f"summary {k} {kind}")
                costs = [tree[m].cost for m in rest]
                free = sum(tree[m].hit is None for m in rest)
                ax.text(x1, y1, f"  +{len(rest)} more {kind}: g {min(costs):.2f}–{max(costs):.2f}, "
                        f"{free} free", va="center", fontsize=7, color="0.35")
                continue
            x1, y1 = pos[item]
            if item in on_path:
                ax.plot([x0, x1], [y0, y1], color=SOLUTION_COLOUR, lw=6, alpha=0.8,
                        solid_capstyle="round", zorder=1, gid=f"solution {k}->{item}")
            ax.plot([x0, x1], [y0, y1], color=KIND_COLOURS[tree[item].made_by], lw=1.3,
                    zorder=2, gid=f"edge {k}->{item} {tree[item].made_by}")
    for k, (x, y) in pos.items():
        if isinstance(k, tuple):
            continue
        node = tree[k]
        free = node.hit is None
        ax.scatter([x], [y], marker="o" if free else "X", s=140 if k == best else 45,
                   color="tab:green" if free else "k", zorder=4,
                   edgecolor=SOLUTION_COLOUR if k in on_path else "none", lw=2)
        arm = changed_arm(tree, k)
        what = f"b={tuple(int(v) for v in node.b)}" if arm is None else f"arm {arm}→{node.b[arm]}"
        label = f"#{k} {node.made_by if arm is None else ''} {what}  g={node.cost:.2f}  {conflict_text(node.hit)}"
        ax.text(x, y + 0.18, " ".join(label.split()), fontsize=7, ha="left", va="bottom",
                color="k" if k in on_path or children[k] else "0.3", zorder=5,
                bbox=dict(facecolor="white", edgecolor="none", alpha=0.75, pad=0.5))
    handles = [plt.Line2D([], [], color=KIND_COLOURS[kind], lw=1.5, label=kind)
               for kind in ("rebranch", "repair")]
    handles += [plt.Line2D([], [], color=SOLUTION_COLOUR, lw=6, alpha=0.8, label="returned path"),
                plt.Line2D([], [], marker="X", color="k", ls="none", label="collides"),
                plt.Line2D([], [], marker="o", color="tab:green", ls="none", label="free")]
    ax.legend(handles=handles, loc="lower left", fontsize=8, ncol=5, bbox_to_anchor=(0, 1.0))
    ax.set_xlim(-0.3, depth + 1.0)
    ax.set_ylim(-row[0] + 0.3, 0.9)
    ax.set_xticks(range(depth + 1), [f"depth {d}" for d in range(depth + 1)])
    ax.set_yticks([])
    for side in ("left", "right", "top"):
        ax.spines[side].set_visible(False)
    ax.set_title(f"search tree: {len(tree)} nodes made, {sum(1 for v in children.values() if v)} "
                 f"with children; returned #{best} ({conflict_text(tree[best].hit)})", pad=28)
    fig.tight_layout()
    return fig


def plot_export(t: np.ndarray, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, v_limit: float,
                a_limit: float, executed: np.ndarray, label: str = "arm0/shoulder_pan_joint"):
    """One joint of an export (:mod:`dgmap.export`): its position against time beside the
    executed 20 Hz states (``executed`` ``(T + 1,)``, spread evenly over the export's duration),
    its velocity against its limit and its acceleration against its limit; ``t``, ``q``, ``qd``,
    ``qdd`` ``(K,)``. Returns the figure."""
    fig, axes = plt.subplots(3, 1, figsize=(8, 6.5), sharex=True)
    axes[0].plot(t, q, label="exported (retimed)")
    axes[0].plot(np.linspace(0, t[-1], len(executed)), executed, ".", ms=3, alpha=0.6,
                 label="executed states (20 Hz), spread evenly over the export's time")
    axes[0].set_ylabel(f"{label}\n(rad)")
    for ax, y, limit, unit, what in ((axes[1], qd, v_limit, "rad/s", "velocity limit (URDF)"),
                                     (axes[2], qdd, a_limit, "rad/s$^2$", "acceleration limit")):
        ax.plot(t, y)
        for sign in (1, -1):
            ax.axhline(sign * limit, color="C3", ls="--", label=what if sign > 0 else None)
        ax.set_ylabel(unit)
    axes[2].set_xlabel("time (s)")
    for ax in axes:
        ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    return fig
