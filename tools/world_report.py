"""How well the kit's capsules stand for the real UR5: coverage and the price of conservatism.

    python tools/world_report.py [--configs 200] [--states 3000] [--seed 0]

1. Coverage: at random configurations, every collision-mesh vertex of ur_description placed by
   PyBullet's forward kinematics of the mesh URDF, against the capsules of its link placed by
   the kit's: the share outside and the worst protrusion (negative: the closest any vertex comes
   to its capsules' surface from inside).
2. Self-collision price: random configurations within the joint limits that the meshes find
   free of self-contact (on the SRDF's pairs and the tool's) and the capsules reject.
3. Arm-arm and floor: random states of 2-3 arms placed close together: states the meshes find
   in contact and the capsules free (must be 0), and states the capsules reject that the meshes
   find free (the price of conservatism).
4. Ha et al.'s end-effector box: how far its capsules bulge past it, no point of it outside them
   at random configurations, and which links the true box can reach: its least distance to the
   capsules of wrist 1, wrist 2 and the forearm on a grid of (q5, q6), the joints between them
   (the other joints random), and the same for the capsules that cover it.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from dgmap.world import collision, kinematics, sim, ur5, ur5_mesh


def _random_bases(rng, n, spread):
    yaw = rng.uniform(0, 2 * np.pi, n)
    quat = np.stack([np.zeros(n), np.zeros(n), np.sin(yaw / 2), np.cos(yaw / 2)], -1)
    return np.concatenate([rng.uniform(-spread, spread, (n, 2)), np.zeros((n, 1)), quat], -1)


def coverage(rng, n_configs: int) -> None:
    base = _random_bases(rng, 1, 1.0)
    outside = {name: [0, 0, -np.inf] for name in ur5_mesh.MESH_NAMES}  # count, total, worst
    with sim.BulletScene(base, model="meshes") as scene:
        for q in rng.uniform(-ur5.JOINT_LIMITS, ur5.JOINT_LIMITS, (n_configs, 1, 6)):
            scene.set_configs(q)
            d_all = ur5_mesh.vertices_outside(scene.link_frames(0)[:7],
                                              collision.arm_segments(q[0], base[0]))
            for name, d in d_all.items():
                row = outside[name]
                row[0] += int((d > 0).sum())
                row[1] += len(d)
                row[2] = max(row[2], float(d.max()))
    print(f"1. coverage, {n_configs} random configurations (PyBullet places the meshes):")
    print("   | mesh | vertices outside | worst vertex (mm; < 0 = inside) |")
    print("   |---|---|---|")
    for name, (out, total, worst) in outside.items():
        print(f"   | {name} | {out}/{total} | {worst * 1000:+.1f} |")


def self_price(rng, n_configs: int) -> None:
    base = kinematics.IDENTITY_POSE[None]
    mesh_free = capsule_reject = 0
    with sim.PyBulletChecker(base, model="meshes") as mesh:
        for q in rng.uniform(-ur5.JOINT_LIMITS, ur5.JOINT_LIMITS, (n_configs, 1, 6)):
            s_mesh = mesh.distances(q, horizon=0.01)[0][0]
            s_caps = collision.state_distances(collision.arm_segments(q, base))[0][0]
            if s_mesh >= 0:
                mesh_free += 1
                capsule_reject += s_caps < 0
    print(f"2. self-collision, {n_configs} random configurations within the joint limits:")
    print(f"   meshes free: {mesh_free}; of those the capsules reject {capsule_reject} "
          f"({capsule_reject / max(mesh_free, 1):.1%})")


def multi_price(rng, n_states: int) -> None:
    counts = {"states": 0, "mesh contact": 0, "capsule contact": 0, "missed": 0, "stricter": 0}
    per_scene = 100
    for k in range(n_states // per_scene):
        n = 2 + k % 2
        bases = _random_bases(rng, n, 0.5)
        qs = ur5.HOME + rng.uniform(-1.5, 1.5, (per_scene, n, 6))
        segs = collision.arm_segments(qs, bases)
        with sim.PyBulletChecker(bases, model="meshes") as mesh:
            for q, seg in zip(qs, segs):
                m = mesh.in_collision(q)
                c = collision.first_collision(seg[:, None]) is not None
                counts["states"] += 1
                counts["mesh contact"] += m
                counts["capsule contact"] += c
                counts["missed"] += m and not c
                counts["stricter"] += c and not m
    free = counts["states"] - counts["mesh contact"]
    print(f"3. {counts['states']} random states of 2-3 arms 0-1.4 m apart (self, floor, arm-arm):")
    print(f"   meshes in contact: {counts['mesh contact']}; capsules in contact: "
          f"{counts['capsule contact']}")
    print(f"   meshes in contact, capsules free (missed): {counts['missed']}")
    print(f"   meshes free, capsules in contact (stricter): {counts['stricter']} of {free} "
          f"({counts['stricter'] / max(free, 1):.1%})")


def box_report(rng, grid: int = 181) -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from fit_capsules import box_bulge, box_distance

    flange_caps = np.flatnonzero(ur5.CAPSULE_LINKS == ur5.FLANGE_LINK)
    cover = [(ur5.CAPSULE_A[c], ur5.CAPSULE_B[c], ur5.CAPSULE_RADII[c]) for c in flange_caps]
    print(f"4. end-effector box ({' x '.join(f'{v:g}' for v in ur5.EE_BOX_SIZE)} m): "
          f"{len(flange_caps)} capsules of radius {cover[0][2] * 1000:.1f} mm bulge at most "
          f"{box_bulge(cover) * 1000:.1f} mm past it")
    base = kinematics.IDENTITY_POSE[None]
    worst = -np.inf
    with sim.BulletScene(base, model="meshes") as scene:
        for q in rng.uniform(-ur5.JOINT_LIMITS, ur5.JOINT_LIMITS, (200, 1, 6)):
            scene.set_configs(q)
            worst = max(worst, ur5_mesh.box_outside(scene.link_frames(0)[ur5.FLANGE_LINK],
                                                    collision.arm_segments(q[0], base[0])).max())
    print(f"   200 random configurations: the box point farthest out of its capsules "
          f"{worst * 1000:+.1f} mm (< 0 = inside)")
    q5, q6 = (a.ravel() for a in np.meshgrid(np.linspace(-np.pi, np.pi, grid),
                                             np.linspace(-np.pi, np.pi, grid)))
    q = np.zeros((len(q5), 6))
    q[:, :4] = rng.uniform(-np.pi, np.pi, (len(q5), 4))
    q[:, 4], q[:, 5] = q5, q6
    inv = np.linalg.inv(kinematics.link_frames(q)[:, ur5.FLANGE_LINK])
    segs = collision.arm_segments(q, kinematics.IDENTITY_POSE)
    t = np.linspace(0.0, 1.0, 101)
    print(f"   on a {grid} x {grid} grid of (q5, q6), least distance (mm; < 0: overlap) to the capsules of")
    print("   | link | true box | its capsules | checked |")
    print("   |---|---|---|---|")
    for link, name in ((3, "forearm"), (4, "wrist 1"), (5, "wrist 2")):
        true_d = cover_d = np.inf
        for c in np.flatnonzero(ur5.CAPSULE_LINKS == link):
            a, b = segs[:, c, 0], segs[:, c, 1]
            pts = a[:, None] + t[None, :, None] * (b - a)[:, None]
            local = np.einsum("mij,mtj->mti", inv[:, :3, :3], pts) + inv[:, None, :3, 3]
            d = box_distance(local.reshape(-1, 3)).reshape(len(q), -1).min(1) - ur5.CAPSULE_RADII[c]
            true_d = min(true_d, float(d.min()))
            for f in flange_caps:
                dd = min(collision.segment_distance(segs[m, c, 0], segs[m, c, 1], segs[m, f, 0],
                                                    segs[m, f, 1]) for m in range(0, len(q), 7))
                cover_d = min(cover_d, dd - ur5.CAPSULE_RADII[c] - ur5.CAPSULE_RADII[f])
        checked = (link, ur5.FLANGE_LINK) in ur5.SELF_LINK_PAIRS
        print(f"   | {name} | {true_d * 1000:+.1f} | {cover_d * 1000:+.1f} | {'yes' if checked else 'no'} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", type=int, default=200, help="configurations for 1 and 2 (x10)")
    ap.add_argument("--states", type=int, default=3000, help="multi-arm states for 3")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    coverage(rng, args.configs)
    self_price(rng, 10 * args.configs)
    multi_price(rng, args.states)
    box_report(rng)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
