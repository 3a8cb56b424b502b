"""docs/own_arms.md's export figure: the README's two arms planned by DG-MAP, exported, one joint drawn.

    python tools/export_figure.py [--out docs/figures/export.png] [--joint 1]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import dgmap  # noqa: E402
from dgmap import export  # noqa: E402
from dgmap.viz import plots  # noqa: E402
from dgmap.world import kinematics, ur5  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/figures/export.png")
    ap.add_argument("--joint", type=int, default=0, help="joint of arm 0 to draw (0-5)")
    args = ap.parse_args()
    # the README's example: two arms 0.9 m apart, facing each other
    bases = np.array([[0, 0, 0, 0, 0, 0, 1], [0.9, 0, 0, 0, 0, 1, 0]], dtype=float)
    start = np.tile(ur5.HOME, (2, 1))
    goals = start + [[0.6, -0.2, 0.3, 0, 0, 0], [-0.6, -0.2, 0.3, 0, 0, 0]]
    result = dgmap.plan(base_poses=bases, start_config=start,
                        target_poses=kinematics.ee_pose(goals, bases))
    law = export.retime(result.trajectory)
    report = export.check(law, result.trajectory, bases)
    j = args.joint
    fig = plots.plot_export(law.t, law.q[:, 0, j], law.qd[:, 0, j], law.qdd[:, 0, j],
                            float(export.VELOCITY_LIMITS[j]), export.ACCELERATION_LIMIT,
                            result.trajectory[:, 0, j], f"arm0/{export.JOINT_NAMES[j]}")
    fig.savefig(args.out, dpi=110)
    print(f"{'solved' if result.success else 'not solved'} in {result.record['steps']} steps "
          f"({result.record['steps'] / 20:.2f} s at 20 Hz); export {law.duration:.2f} s, slowed "
          f"{law.slowed:.2f}x after TOPP-RA, {report['max_path_deviation_rad']:.5f} rad off the path, "
          f"velocity at most {report['max_velocity_ratio']:.3f} of its limit, re-check ok: "
          f"{report['ok']}; wrote {args.out}")


if __name__ == "__main__":
    main()
