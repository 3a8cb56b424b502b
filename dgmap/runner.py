"""The kit's one way to run many independent jobs and to resume them: local processes or Ray.

Both the expert data collection (one job per shard) and the benchmark (one job per task file)
map a module-level function over items with a :class:`Runner`, which yields ``(item, result)``
as jobs finish, in any order; the callers make results independent of that order (every job is
seeded from its item) and write each one down as it comes, so an interrupted run resumes with
the jobs not yet written. :func:`claim_folder` guards the output folder: a rerun resumes only a
run made with the same settings.

Workers run with one thread per library (``THREAD_VARS`` at 1, numba's and torch's own counts at
1): besides reproducibility this matters for speed, since on 2 cores torch with 2 threads on a
core another process holds slows down by about 30x. Jobs run in the calling process (with
``OMP_NUM_THREADS`` threads, 1 when unset) when there is one worker.
"""

from __future__ import annotations

import json
import os
import sys
from functools import partial
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator

from dgmap.errors import DgmapError
from dgmap.io import atomic_write_json

BACKENDS = ("process", "ray")
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")


def check_request(backend: str, workers: int, error: type[DgmapError] = DgmapError) -> None:
    """Refuse an unknown backend or fewer than one worker with ``error`` (the caller's kind)."""
    if backend not in BACKENDS:
        raise error(f"unknown backend {backend!r}: expected one of {', '.join(BACKENDS)}")
    if workers < 1:
        raise error(f"--workers must be at least 1, got {workers}")


def pin_threads(threads: int = 1) -> None:
    """Run this process's numerical libraries with ``threads`` threads: the variables that
    libraries loaded later read, numba's pool, and torch's when it is loaded already (one
    loaded later reads ``OMP_NUM_THREADS``)."""
    for var in THREAD_VARS:
        if var == "NUMBA_NUM_THREADS" and "numba" in sys.modules:
            # numba read it at import and re-reads its environment before every compile: a new
            # value now fails that compile (its pool is launched). Its count is set below.
            continue
        os.environ[var] = str(threads)
    try:
        import numba

        numba.set_num_threads(threads)
    except (ImportError, ValueError):  # ValueError: more than numba's pool was started with
        pass
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(threads)


def _keyed(fn: Callable, item):
    """``(item, fn(item))``: a pool's results arrive in any order."""
    return item, fn(item)


def _pinned(fn: Callable, item):
    """``fn(item)`` in a Ray worker, with one thread per library."""
    pin_threads(1)
    return fn(item)


class Runner:
    """Maps ``fn`` (a module-level function, or a ``functools.partial`` of one: it travels to
    the workers by pickle) over items on ``workers`` local processes (spawned, so no worker
    inherits the caller's state) or on a Ray cluster (``RAY_ADDRESS``, or a local one of
    ``workers`` CPUs). ``map`` yields ``(item, result)`` as jobs finish, in any order; the
    processes stay up between ``map`` calls until ``close``."""

    def __init__(self, fn: Callable[[Any], Any], backend: str = "process", workers: int = 1):
        check_request(backend, workers)
        self.fn, self.backend, self.workers = fn, backend, workers
        self._pool = None
        self._remote = None
        self._pinned_here = False

    def __enter__(self) -> "Runner":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def map(self, items: Iterable) -> Iterator[tuple[Any, Any]]:
        items = list(items)
        if not items:
            return
        if self.backend == "ray":
            yield from self._map_ray(items)
        elif self.workers == 1:
            if not self._pinned_here:
                pin_threads(int(os.environ.get("OMP_NUM_THREADS", "0")) or 1)
                self._pinned_here = True
            for item in items:
                yield item, self.fn(item)
        else:
            yield from self._start_pool().imap_unordered(partial(_keyed, self.fn), items)

    def _start_pool(self):
        if self._pool is None:
            import multiprocessing as mp

            saved = {v: os.environ.get(v) for v in THREAD_VARS}
            for v in THREAD_VARS:
                os.environ[v] = "1"  # spawned workers start with one thread each
            try:
                self._pool = mp.get_context("spawn").Pool(self.workers, initializer=pin_threads)
            finally:
                for v, old in saved.items():
                    if old is None:
                        os.environ.pop(v)
                    else:
                        os.environ[v] = old
        return self._pool

    def _map_ray(self, items: list):
        import ray

        if self._remote is None:
            os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
            address = os.environ.get("RAY_ADDRESS")
            env = {"env_vars": {v: "1" for v in THREAD_VARS}}
            if not ray.is_initialized():
                if address:
                    ray.init(address=address, runtime_env=env, log_to_driver=False)
                else:
                    ray.init(num_cpus=self.workers, include_dashboard=False, runtime_env=env,
                             log_to_driver=False)
            self._remote = ray.remote(num_cpus=1)(_pinned)
        pending = {self._remote.remote(self.fn, item): k for k, item in enumerate(items)}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            k = pending.pop(ready[0])
            yield items[k], ray.get(ready[0])

    def close(self) -> None:
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()
            self._pool = None


def claim_folder(out: str | Path, name: str, settings: dict, what: str,
                 error: type[DgmapError] = DgmapError, notes: dict | None = None) -> Path:
    """Make ``out`` the folder of a run with ``settings`` (JSON-able), or resume the run there.

    ``out/name`` holds ``{"settings": settings, **notes}`` (``notes``: what is worth knowing of
    the run but may differ on a resume), or, written before, the bare settings. A folder whose file holds other settings is refused,
    naming the settings that differ, and so is a non-empty folder without the file (it is not a
    ``what``); nothing in a refused folder is touched. Returns the file's path."""
    out = Path(out)
    path = out / name
    settings = json.loads(json.dumps(settings))  # as the file will hold them (tuples as lists)
    if path.exists():
        old = json.loads(path.read_text())
        # A file of the bare settings: a collection made before its folder was claimed here
        old = old["settings"] if "settings" in old else old
        if old != settings:
            diff = sorted(k for k in set(old) | set(settings) if old.get(k) != settings.get(k))
            raise error(f"{out} holds a {what} made with other settings (differs in: "
                        f"{', '.join(diff)}); choose another --out or delete it")
        return path
    if out.exists() and any(out.iterdir()):
        raise error(f"{out} exists and is not a dgmap {what}; choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(path, {"settings": settings, **(notes or {})})
    return path
