"""Wall time of the whole test suite, side by side in one run: serial (``pytest -q``) against
what ``make test`` runs (``pytest -q -n auto --dist loadfile``: one worker per core, each test
file on one worker, the notebooks' smoke chain first).

Run it in a clone whose ``.venv`` is built (``make venv``), nothing else running; it takes the
two suites' time together (about 20 minutes on 2 cores). Both must pass.
Run: ``python bench/suite.py`` (``--order parallel-first|serial-first``).
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WAYS = {"serial": [], "parallel": ["-n", "auto", "--dist", "loadfile"]}


def run_suite(extra: list[str]) -> tuple[float, str]:
    """Seconds of one whole-suite run and pytest's last line; a failing suite is an error."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *extra],
                          cwd=ROOT, env=env, capture_output=True, text=True)
    seconds = time.perf_counter() - t0
    last = done.stdout.strip().splitlines()[-1] if done.stdout.strip() else ""
    if done.returncode != 0:
        raise SystemExit(f"the {' '.join(extra) or 'serial'} suite failed (rc {done.returncode}): "
                         f"{last}\n{done.stdout[-3000:]}")
    return seconds, last


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--order", choices=["parallel-first", "serial-first"], default="parallel-first")
    args = ap.parse_args(argv)
    order = ["parallel", "serial"] if args.order == "parallel-first" else ["serial", "parallel"]
    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"python {platform.python_version()}")
    seconds = {}
    for way in order:
        seconds[way], last = run_suite(WAYS[way])
        print(f"{way:9s} {seconds[way]:7.1f} s   {re.sub(r'=+', '', last).strip()}", flush=True)
    print(f"serial / parallel: {seconds['serial'] / seconds['parallel']:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
