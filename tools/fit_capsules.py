"""Fit the kit's capsules to the real UR5's collision meshes (ROS ur_description).

    python tools/fit_capsules.py            # fit, print the table and the coverage report
    python tools/fit_capsules.py --write    # also write the mesh pieces and the mesh URDF

Each link's mesh is split into as many pieces as it gets capsules (``PLAN`` below: a start
segment per capsule, in the kit link's frame). Triangles, not vertices, are assigned: a
triangle belongs to the capsule that covers its three corners with the least radius, so every
triangle lies inside its capsule (a capsule is convex) and so does the convex hull of each piece.
The fit alternates between assigning triangles and, per capsule, the smallest-volume capsule
around its triangles' corners (Nelder-Mead over the two end points; the radius is the largest
corner distance to the segment, plus ``PAD``). The result is printed as the Python table of
``dgmap/world/ur5.py``; ``--write`` writes each piece as an STL beside the meshes
(``dgmap/assets/ur5_description/pieces/``) and the mesh URDF that loads them in PyBullet (one
convex collision shape per piece, as PyBullet makes of any mesh on a moving body).

The end effector is Ha et al.'s box (:data:`dgmap.world.ur5.EE_BOX_SIZE`), not a mesh: it is
covered by a grid of capsules along the tool axis (:func:`fit_box`), each holding its cell of
the box, with the radius that makes the farthest capsule point from the box (the bulge) least.

Deterministic: no randomness; the same meshes give the same table.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dgmap.world import ur5, ur5_mesh

PAD = 0.001
"""Metres added to every fitted radius: room for PyBullet's convex-shape margin and rounding."""

# Per mesh: (capsule name, start segment a, b in the kit link's frame). Three pieces where a link
# is a tube between two joint housings at right angles to it (one capsule around such an L or U
# shape would be ~1.5x wider than the tube), two where a link holds two joint housings at right
# angles (shoulder, wrists 1-2: radii 63-65 and 40 mm instead of 83 and 57 for one capsule).
D1, A2, A3 = ur5.D1, ur5.A2, ur5.A3
PLAN = {
    "base": [("base", (0, 0, 0.0), (0, 0.04, 0.0))],
    "shoulder": [("shoulder", (0, 0, 0.03), (0, 0, 0.1)),
                 ("shoulder_lift", (0, -0.05, D1), (0, 0.05, D1))],
    "upperarm": [("shoulder_housing", (0, 0, 0.08), (0, 0, 0.19)),
                 ("upper_arm", (-0.05, 0, 0.136), (A2 + 0.05, 0, 0.136)),
                 ("elbow_housing", (A2, 0, 0.08), (A2, 0, 0.19))],
    "forearm": [("elbow", (0, 0, -0.03), (0, 0, 0.06)),
                ("forearm", (-0.05, 0, 0.016), (A3 + 0.03, 0, 0.016)),
                ("forearm_wrist", (A3, 0, -0.02), (A3, 0, 0.05))],
    "wrist1": [("wrist_1", (0, 0, 0.07), (0, 0, 0.14)),
               ("wrist_1_housing", (0, -0.04, 0.109), (0, 0.05, 0.109))],
    "wrist2": [("wrist_2", (0, 0, 0.06), (0, 0, 0.12)),
               ("wrist_2_housing", (0, -0.05, 0.0946), (0, 0.04, 0.0946))],
    "wrist3": [("wrist_3", (0, 0, 0.05), (0, 0, 0.075))],
}


BOX_GRID = (4, 2)
"""Cells of the end-effector box across the tool axis (x, y), one capsule each. Measured
(``fit_box`` over grids, bulge = the farthest capsule point from the box, 1 mm pad excluded, at
the least-bulge radius): 1 x 1 43 mm, 2 x 1 29, 3 x 1 29, 2 x 2 21, 3 x 2 15, 4 x 2 14."""
FOREARM_CLEARANCE = 0.0135
"""Metres the true box keeps from the forearm's wrist-end capsule where it comes nearest: its
+-y faces when wrist 2 folds the tool back along the forearm (q5 near +-pi; 13.5-13.8 mm on the
330 arm starts of the quick subset)."""
EXPERT_MARGIN = 0.005
"""Metres: the expert's clearance (``dgmap.data.expert.PlannerConfig.margin``), the largest of
the kit's checks."""
# The cover's bulge past the box's +-y faces, pad included, stays EXPERT_MARGIN + 1 mm under
# FOREARM_CLEARANCE, so the cover neither hits the forearm where the real box does not nor
# comes within the expert's margin of it there. Measured on the way: a 2 x 2 cover (radius 42.1,
# bulge 21.4 mm) overlapped that capsule in 65 of the 330 starts; 3 x 2 at 32.3 mm (bulge 17.9,
# 1 mm under the clearance) in none, but came within 5 mm of it in 32 of 60 generated two-arm
# starts and goals, where the expert gives up at once (21,161 of 29,656 dual collection attempts
# failed so). Under the margin: 4 x 1 30 mm of bulge, 4 x 2 17.7 (8 capsules), 5 x 2 14.3 (10),
# 6 x 2 14.7 (12): 4 x 2 at radius 26.5 mm (27.5 with the pad) bulges no more than 3 x 2 did.


def box_distance(points: np.ndarray) -> np.ndarray:
    """Distance ``(P,)`` of points ``(P, 3)`` (flange frame) outside the end-effector box."""
    half = np.array(ur5.EE_BOX_SIZE) / 2
    d = np.abs(points - np.array(ur5.EE_BOX_CENTRE)) - half
    return np.linalg.norm(np.maximum(d, 0.0), axis=-1)


def _sphere_directions(n: int = 4000) -> np.ndarray:
    """``(n, 3)`` unit vectors spread evenly over the sphere (a Fibonacci lattice)."""
    k = np.arange(n) + 0.5
    z = 1 - 2 * k / n
    phi = np.pi * (1 + 5 ** 0.5) * k
    rho = np.sqrt(1 - z * z)
    return np.stack([rho * np.cos(phi), rho * np.sin(phi), z], -1)


def box_bulge(caps) -> float:
    """Metres: the farthest point of capsules ``[(a, b, r)]`` (flange frame) from the box."""
    dirs = _sphere_directions()
    worst = 0.0
    for a, b, r in caps:
        a, b = np.asarray(a), np.asarray(b)
        for t in np.linspace(0.0, 1.0, 21):
            worst = max(worst, float(box_distance(a + t * (b - a) + r * dirs).max()))
    return worst


def box_cover(grid, radius: float):
    """Capsules ``[(a, b, r)]`` along the tool axis, one per cell of ``grid`` (nx, ny) across it,
    each holding its cell: the cell's corners lie on the capsule's end spheres, so the segment
    stops ``sqrt(r^2 - rho^2)`` short of the box's end faces (rho: the cell's half diagonal)."""
    size, centre = np.array(ur5.EE_BOX_SIZE), np.array(ur5.EE_BOX_CENTRE)
    w = size[:2] / np.array(grid)
    rho = float(np.hypot(*(w / 2)))
    if radius < rho:
        raise ValueError(f"radius {radius} cannot hold a {w[0]} x {w[1]} m cell")
    inset = (radius * radius - rho * rho) ** 0.5
    lo, hi = centre - size / 2, centre + size / 2
    caps = []
    for i in range(grid[0]):
        for j in range(grid[1]):
            x, y = lo[0] + w[0] * (i + 0.5), lo[1] + w[1] * (j + 0.5)
            caps.append(((x, y, lo[2] + inset), (x, y, hi[2] - inset), radius))
    return caps


def fit_box(grid=BOX_GRID):
    """The least-bulge cover of the box on ``grid`` whose bulge past the box's +-y faces (plus the
    pad) stays :data:`EXPERT_MARGIN` + 1 mm under :data:`FOREARM_CLEARANCE`: radii from the
    cells' half diagonal up by 0.5 mm steps, the one whose :func:`box_bulge` is smallest.
    Returns (capsules, bulge)."""
    w = np.array(ur5.EE_BOX_SIZE[:2]) / np.array(grid)
    rho = float(np.hypot(*(w / 2)))
    side = FOREARM_CLEARANCE - EXPERT_MARGIN - 0.001 - PAD + w[1] / 2  # the largest radius: y bulge = r - w_y / 2
    radii = [r for r in rho + 0.0005 * np.arange(81) if r <= side + 1e-12]
    if not radii:
        raise ValueError(f"a {grid} grid cannot keep {FOREARM_CLEARANCE} m from the forearm")
    best = min((box_bulge(box_cover(grid, r)), r) for r in radii)
    return box_cover(grid, best[1]), best[0]


def capsule_volume(a, b, r) -> float:
    return float(np.pi * r * r * np.linalg.norm(b - a) + 4.0 / 3.0 * np.pi * r ** 3)


def nelder_mead(f, x0: np.ndarray, step: float, iters: int = 1500) -> np.ndarray:
    """Minimise ``f`` from ``x0`` (standard coefficients 1, 2, 0.5, 0.5)."""
    n = len(x0)
    simplex = np.vstack([x0] + [x0 + step * e for e in np.eye(n)])
    values = np.array([f(x) for x in simplex])
    for _ in range(iters):
        order = np.argsort(values)
        simplex, values = simplex[order], values[order]
        centre = simplex[:-1].mean(0)
        xr = centre + (centre - simplex[-1])
        fr = f(xr)
        if fr < values[0]:
            xe = centre + 2 * (centre - simplex[-1])
            fe = f(xe)
            simplex[-1], values[-1] = (xe, fe) if fe < fr else (xr, fr)
        elif fr < values[-2]:
            simplex[-1], values[-1] = xr, fr
        else:
            xc = centre + 0.5 * (simplex[-1] - centre)
            fc = f(xc)
            if fc < values[-1]:
                simplex[-1], values[-1] = xc, fc
            else:
                simplex[1:] = simplex[0] + 0.5 * (simplex[1:] - simplex[0])
                values[1:] = [f(x) for x in simplex[1:]]
        if np.ptp(values) < 1e-12:
            break
    return simplex[np.argmin(values)]


def fit_capsule(points: np.ndarray, a0, b0) -> tuple[np.ndarray, np.ndarray, float]:
    """Smallest-volume capsule (a, b, r) holding ``points`` ``(P, 3)``, from segment a0-b0."""
    def volume(x):
        a, b = x[:3], x[3:]
        return capsule_volume(a, b, ur5_mesh.point_segment_distance(points, a, b).max())

    x = np.concatenate([a0, b0]).astype(np.float64)
    for step in (0.02, 0.005, 0.001):  # restarts shake Nelder-Mead out of a collapsed simplex
        x = nelder_mead(volume, x, step)
    a, b = x[:3], x[3:]
    return a, b, float(ur5_mesh.point_segment_distance(points, a, b).max())


def fit_link(triangles: np.ndarray, plan) -> tuple[list, np.ndarray]:
    """Capsules ``[(name, a, b, r)]`` and each triangle's capsule ``(F,)`` for one mesh."""
    segs = [(np.array(a, float), np.array(b, float)) for _, a, b in plan]
    corners = triangles  # (F, 3, 3)
    if len(plan) == 1:
        a, b, r = fit_capsule(corners.reshape(-1, 3), *segs[0])
        return [(plan[0][0], a, b, r)], np.zeros(len(triangles), np.int64)
    radii = np.zeros(len(plan))
    owner = None
    for _ in range(8):
        # A triangle's need from a capsule: the radius that would take in all three corners.
        need = np.stack([ur5_mesh.point_segment_distance(corners, a, b).max(-1) for a, b in segs], -1)
        new_owner = np.argmin(need - radii, -1)
        if owner is not None and np.array_equal(owner, new_owner):
            break
        owner = new_owner
        fitted = []
        for k, (a, b) in enumerate(segs):
            pts = corners[owner == k].reshape(-1, 3)
            fitted.append(fit_capsule(pts, a, b) if len(pts) else (a, b, 0.0))
        segs = [(a, b) for a, b, _ in fitted]
        radii = np.array([r for _, _, r in fitted])
    # The final assignment defines the pieces; each capsule is refitted to hold exactly its own.
    out = []
    for k, (name, _, _) in enumerate(plan):
        pts = corners[owner == k].reshape(-1, 3)
        a, b, r = fit_capsule(pts, *segs[k])
        out.append((name, a, b, r))
    return out, owner


def kit_frame_triangles() -> list[np.ndarray]:
    """Each mesh's triangles ``(F, 3, 3)`` in its kit link's frame."""
    out = []
    for m, name in enumerate(ur5_mesh.MESH_NAMES):
        tri = ur5_mesh.read_stl(ur5_mesh.asset_dir() / "meshes" / f"{name}.stl")
        t = ur5_mesh.mesh_to_kit()[m]
        out.append(tri @ t[:3, :3].T + t[:3, 3])
    return out


def write_stl(path: Path, triangles: np.ndarray) -> None:
    """Binary STL of triangles ``(F, 3, 3)``; normals from the corners' order."""
    tri = np.asarray(triangles, np.float32)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
    rec = np.zeros(len(tri), np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")]))
    rec["n"], rec["v"] = n, tri
    header = b"dgmap mesh piece (ur_description, BSD)".ljust(80, b" ")
    path.write_bytes(header + len(tri).to_bytes(4, "little") + rec.tobytes())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="write the pieces and the mesh URDF")
    args = ap.parse_args(argv)
    rows, pieces = [], {}
    for m, (name, tri) in enumerate(zip(ur5_mesh.MESH_NAMES, kit_frame_triangles())):
        caps, owner = fit_link(tri, PLAN[name])
        link = ur5_mesh.MESH_LINKS[m]
        # Pieces are stored in the mesh's own frame, as the URDF's meshes are.
        raw = ur5_mesh.read_stl(ur5_mesh.asset_dir() / "meshes" / f"{name}.stl")
        for k, (cname, a, b, r) in enumerate(caps):
            rows.append((cname, link, a, b, r + PAD))
            pieces[f"{name}_{k}"] = raw[owner == k]
            print(f"{cname:17s} link {link}  triangles {int((owner == k).sum()):4d}  "
                  f"radius {r * 1000:6.1f} mm  length {np.linalg.norm(b - a) * 1000:6.1f} mm  "
                  f"volume {capsule_volume(a, b, r) * 1e6:7.0f} cm^3")
    caps, bulge = fit_box()
    for k, (a, b, r) in enumerate(caps):
        rows.append((f"ee_box_{k}", ur5.FLANGE_LINK, np.array(a), np.array(b), r + PAD))
    print(f"ee box: {BOX_GRID[0]} x {BOX_GRID[1]} capsules of radius {caps[0][2] * 1000:.1f} mm, "
          f"bulging at most {bulge * 1000:.1f} mm past the box (+{PAD * 1000:.0f} mm pad)")
    print("\n# Fitted by tools/fit_capsules.py to ur_description's UR5 collision meshes "
          f"(radii include a {PAD * 1000:.0f} mm pad).")
    for cname, link, a, b, r in rows:
        fa = ", ".join(f"{x:.4f}" for x in a)
        fb = ", ".join(f"{x:.4f}" for x in b)
        print(f'    Capsule("{cname}", {link}, ({fa}), ({fb}), {np.ceil(r * 1e4) / 1e4:.4f}),')
    if args.write:
        out = ur5_mesh.asset_dir() / "pieces"
        out.mkdir(exist_ok=True)
        for old in out.glob("*.stl"):
            old.unlink()
        for key, tri in pieces.items():
            write_stl(out / f"{key}.stl", tri)
        print(f"wrote {len(pieces)} pieces into {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
