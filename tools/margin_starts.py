"""Sort task files by their start: in contact under the kit's capsules (and on the meshes?) or not.

    python tools/margin_starts.py --out DIR SRC [SRC ...]

For every ``*.json`` under each SRC folder (Ha et al.'s files, e.g. of tools/ha_tasks.py), the
start's contacts under the capsules (kind), and whether PyBullet finds it in contact on the real
meshes. Links every file into ``DIR/contact/<src>/`` (the capsules call its start in contact) or
``DIR/clear/<src>/``, so that ``dgmap benchmark --tasks DIR/contact`` and ``DIR/clear`` compare
the two groups on the same planner, and prints and writes the counts to ``DIR/starts.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dgmap.world import collision, sim, tasks  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("sources", nargs="+")
    args = ap.parse_args(argv)
    out = Path(args.out)
    counts = {}
    for src in map(Path, args.sources):
        row = {"files": 0, "capsules": 0, "meshes": 0, "kinds": {}}
        for f in tasks.task_files(src):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # the start-in-collision warning: counted here
                task = tasks.load_task(f)
            row["files"] += 1
            group = "clear"
            if task.start_in_collision:
                group = "contact"
                row["capsules"] += 1
                for kind, _, _ in collision.state_contacts(
                        collision.arm_segments(task.start_config, task.base_poses)):
                    row["kinds"][kind] = row["kinds"].get(kind, 0) + 1
                with sim.PyBulletChecker(task.base_poses, model="meshes") as meshes:
                    row["meshes"] += meshes.in_collision(task.start_config)
            link = out / group / src.name / f.relative_to(src)
            link.parent.mkdir(parents=True, exist_ok=True)
            if not link.exists():
                os.symlink(f.resolve(), link)
        counts[src.name] = row
        print(src.name, row, flush=True)
    total = {k: sum(r[k] for r in counts.values()) for k in ("files", "capsules", "meshes")}
    print(f"in all: {total['capsules']} of {total['files']} starts in contact under the capsules, "
          f"{total['meshes']} of them on the meshes too")
    (out / "starts.json").write_text(json.dumps({"sources": counts, "total": total}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
