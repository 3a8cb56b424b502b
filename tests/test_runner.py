"""The runner's thread pinning in the calling process (one worker: jobs run in-process)."""

import os
import subprocess
import sys


def test_pinning_threads_in_process_leaves_numba_able_to_compile(tmp_path):
    """numba re-reads its environment before every compile and refuses a new NUMBA_NUM_THREADS
    once its pool is launched: pinning must not change that variable (a fresh clone, whose
    kernels are not cached yet, failed every benchmark episode with one worker)."""
    code = (
        "import numba\n"
        "from dgmap import runner\n"
        "runner.pin_threads(1)\n"
        "assert numba.get_num_threads() == 1\n"
        "f = numba.njit(lambda x: x + 1)\n"
        "assert f(1) == 2\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_NUM_THREADS"}
    env["NUMBA_CACHE_DIR"] = str(tmp_path)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
