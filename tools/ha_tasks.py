"""Task files in Ha et al.'s frames and layout, made apart from the kit's kinematics and checks.

    python tools/ha_tasks.py --out DIR [--arms 4 --difficulty hard --count 4 --seed 7]
                             [--recipe theirs|converged]

Each arm is ur_description's UR5 with Ha et al.'s ``ee_link`` and its box (the mesh URDF, whose
chain and end effector are transcribed from their URDFs), loaded by PyBullet at a ``base_link``
pose. Their generator's recipe (``create_task`` in their environment/targetEnv.py): per arm,
from home, a point in the arm's upper half ball (r = 0.85 sqrt(u)), position-only IK on
``ee_link`` (PyBullet's own), kept when within the joint limits and free of contact with the
floor (links from the upper arm on), itself (every link pair that is not parent and child, as pybullet_planning's
``get_self_link_pairs``) and the arms already placed, all by PyBullet on the meshes and the box.
Three configurations: ``start_config``, ``goal_config`` (an unrelated sample) and
``start_goal_config``; ``target_eff_poses`` is ``ee_link``'s pose at the last. The layout (base
positions and yaws in a difficulty bucket) is the kit's random walk: plain numbers, no frames.
The files carry their keys only (no ``sampler``, no ``frames``): the kit reads them as foreign.

Two recipes (``--recipe``):

* ``theirs`` (the default): their ``randomize_configs`` line by line: every arm back to home,
  one ``calculateInverseKinematics`` call each from there (their ``inverse_kinematics``: PyBullet's
  defaults, ``residualThreshold=1e-3``; the pose it reaches is taken whether or not it reached
  the point: the target is recorded from the configuration afterwards), 50 physics steps under
  gravity with the motors holding those joint values, then the whole draw is kept only if no
  arm violates its limits or touches the floor, itself or another arm; otherwise every arm draws
  again.
* ``converged``: the kit's first reading of it (until 2026-12-24): IK iterated 20 times and kept
  only within 1 mm of the point, the arms drawn one after the other, each redrawn alone. The
  figures of docs/results.md that cite this script were made with it.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
import pybullet as pb

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dgmap.world import tasks, ur5_mesh  # noqa: E402  (the layout sampler and the mesh URDF's path)

HOME = [-math.pi, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0]
LIMITS = [2 * math.pi, 2 * math.pi, math.pi, 2 * math.pi, 2 * math.pi, 2 * math.pi]
EE = 6  # PyBullet link index of ee_link in the mesh URDF


class Arms:
    def __init__(self, bases):
        self.c = pb.connect(pb.DIRECT)
        self.floor = pb.createMultiBody(0, pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=self.c),
                                        physicsClientId=self.c)
        self.arms = [pb.loadURDF(ur5_mesh.mesh_urdf_path(), b[:3].tolist(), b[3:].tolist(),
                                 useFixedBase=True, physicsClientId=self.c) for b in bases]
        n = pb.getNumJoints(self.arms[0], physicsClientId=self.c)
        parent = {k: pb.getJointInfo(self.arms[0], k, physicsClientId=self.c)[16] for k in range(n)}
        links = range(-1, n)
        self.pairs = [(a, b) for a in links for b in links
                      if a < b and parent.get(b) != a and parent.get(a) != b]

    def set(self, i, q):
        for k in range(6):
            pb.resetJointState(self.arms[i], k, float(q[k]), physicsClientId=self.c)

    def clear(self, i, placed):
        c, arm = self.c, self.arms[i]
        if any(pb.getClosestPoints(arm, self.floor, 0.0, linkIndexA=k, physicsClientId=c)
               for k in range(1, 7)):  # the base and shoulder stand on the floor
            return False
        for a, b in self.pairs:
            if pb.getClosestPoints(arm, arm, 0.0, linkIndexA=a, linkIndexB=b, physicsClientId=c):
                return False
        return not any(pb.getClosestPoints(arm, self.arms[j], 0.0, physicsClientId=c) for j in placed)

    def ik(self, i, point):
        self.set(i, HOME)
        q = HOME
        for _ in range(20):  # PyBullet's IK is one damped step from the current state: iterate
            q = pb.calculateInverseKinematics(self.arms[i], EE, point.tolist(), maxNumIterations=200,
                                              residualThreshold=1e-6, physicsClientId=self.c)[:6]
            self.set(i, q)
        pos = np.array(pb.getLinkState(self.arms[i], EE, computeForwardKinematics=True,
                                       physicsClientId=self.c)[4])
        return np.array(q), float(np.linalg.norm(pos - point))

    def ee_pose(self, i):
        s = pb.getLinkState(self.arms[i], EE, computeForwardKinematics=True, physicsClientId=self.c)
        return [list(s[4]), list(s[5])]

    def point(self, rng, base):
        """A point of the arm's upper half ball (their ``HemisphereWorkspace``, r = 0.85 sqrt(u))."""
        r, az, el = 0.85 * math.sqrt(rng.uniform()), 2 * math.pi * rng.uniform(), math.pi / 2 * rng.uniform()
        local = np.array([r * math.cos(el) * math.cos(az), r * math.cos(el) * math.sin(az), r * math.sin(el)])
        rot = np.array(pb.getMatrixFromQuaternion(base[3:].tolist())).reshape(3, 3)
        return base[:3] + rot @ local

    def sample_theirs(self, rng, bases, tries=2000):
        """Their ``randomize_configs``: every arm from home, one IK call, 50 physics steps holding
        it under gravity, the draw kept when every arm is within its limits and clear; else all
        again. None after ``tries`` draws."""
        c = self.c
        pb.setGravity(0, 0, -9.81, physicsClientId=c)
        for _ in range(tries):
            targets = []
            for i in range(len(bases)):
                self.set(i, HOME)
                q = pb.calculateInverseKinematics(self.arms[i], EE, self.point(rng, bases[i]).tolist(),
                                                  residualThreshold=1e-3, physicsClientId=c)[:6]
                self.set(i, q)
                targets.append(q)
            for i, q in enumerate(targets):
                pb.setJointMotorControlArray(self.arms[i], list(range(6)), pb.POSITION_CONTROL,
                                             targetPositions=list(q), physicsClientId=c)
            for _ in range(50):
                pb.stepSimulation(physicsClientId=c)
            out = np.array([[pb.getJointState(a, k, physicsClientId=c)[0] for k in range(6)]
                            for a in self.arms])
            if all(all(abs(v) <= lim for v, lim in zip(q, LIMITS)) for q in out) and all(
                    self.clear(i, [j for j in range(len(bases)) if j != i]) for i in range(len(bases))):
                return out
        return None

    def sample(self, rng, bases, tries=400):
        """One configuration per arm, the kit's first reading (``--recipe converged``): IK
        iterated and kept within 1 mm, arm after arm; None if some arm finds none."""
        out = []
        for i in range(len(bases)):
            for j, q in enumerate(out):
                self.set(j, q)
            for _ in range(tries):
                r, az, el = 0.85 * math.sqrt(rng.uniform()), 2 * math.pi * rng.uniform(), math.pi / 2 * rng.uniform()
                local = np.array([r * math.cos(el) * math.cos(az), r * math.cos(el) * math.sin(az), r * math.sin(el)])
                rot = np.array(pb.getMatrixFromQuaternion(bases[i, 3:].tolist())).reshape(3, 3)
                q, miss = self.ik(i, bases[i, :3] + rot @ local)
                if miss < 1e-3 and all(abs(v) <= lim for v, lim in zip(q, LIMITS)) and self.clear(i, range(i)):
                    out.append(q)
                    break
            else:
                return None
        return np.array(out)


def make(n, bucket, index, seed, recipe="theirs"):
    rng = np.random.default_rng([seed, n, index])
    lo, hi = tasks.BUCKETS[bucket]
    while True:
        bases, d = tasks.sample_layout(rng, n, lo, hi, tasks.step_scale(n, bucket))
        arms = Arms(bases)
        try:
            draw = arms.sample_theirs if recipe == "theirs" else arms.sample
            configs = [draw(rng, bases) for _ in range(3)]
            if any(c is None for c in configs):
                continue
            start, goal, start_goal = configs
            for i, q in enumerate(start_goal):
                arms.set(i, q)
            targets = [arms.ee_pose(i) for i in range(n)]
        finally:
            pb.disconnect(arms.c)
        return {"id": f"ha-{n}arm-{bucket}-{index}", "ur5_count": n, "difficulty": d,
                "base_poses": [[b[:3].tolist(), b[3:].tolist()] for b in bases],
                "start_config": start.tolist(), "goal_config": goal.tolist(),
                "start_goal_config": start_goal.tolist(), "target_eff_poses": targets}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--arms", type=int, default=4)
    ap.add_argument("--difficulty", choices=list(tasks.BUCKETS), default="hard")
    ap.add_argument("--count", type=int, default=4)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--recipe", choices=["theirs", "converged"], default="theirs")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for k in range(args.count):
        raw = make(args.arms, args.difficulty, k, args.seed, args.recipe)
        (out / f"{raw['id']}.json").write_text(json.dumps(raw))
        print(out / f"{raw['id']}.json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
