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
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
