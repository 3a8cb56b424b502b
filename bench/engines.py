"""Ways to evaluate the shipped `cpu` single-arm network for sampling, side by side in one run:
milliseconds per forward pass at 40 rows (the kit's 8-arm call) and 80 rows (the earlier one).

    python bench/engines.py                  # eager, the engine (2-D and 1-D layout), jit, bf16
    python bench/engines.py --compile        # also torch.compile (about a minute per shape)
    python bench/engines.py --busy 1         # 1 vs 2 threads with 1 busy process beside

Rows: the eager module; the kit's engine (dgmap.models.engine) in its 2-D channels-last layout
and in the 1-D one; torch.jit.trace + freeze of the eager module; bf16 autocast of it; with
``--compile`` inductor; ONNX Runtime and OpenVINO (fp32) when they are installed (they are not
dependencies of the kit).
``--busy K`` starts K processes that spin on a core each and times the engine at 1 and 2 threads.
Last, the engine's setup per sampling call (the FiLM products and the 2-D kernels): with what it
keeps of a network between calls, against remaking it at every call (as before it kept any).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402

from dgmap.models import engine  # noqa: E402
from dgmap.models.train import load_checkpoint  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def best_ms(fn, reps: int = 3, inner: int = 20) -> float:
    """The fastest of ``reps`` means over ``inner`` calls, in milliseconds (after 3 warm-up calls)."""
    with torch.no_grad():
        for _ in range(3):
            fn()
        best = float("inf")
        for _ in range(reps):
            t0 = time.perf_counter()
            for _ in range(inner):
                fn()
            best = min(best, (time.perf_counter() - t0) / inner * 1e3)
    return best


def ways(net, cond, x, k, compile_: bool) -> dict:
    """name -> a callable running one forward pass on (x, k, cond)."""
    steps = k.reshape(1)
    two_d = engine.Denoiser(net, cond, steps)
    saved, engine.TWO_D_MAX_CHANNELS = engine.TWO_D_MAX_CHANNELS, 0
    one_d = engine.Denoiser(net, cond, steps)
    engine.TWO_D_MAX_CHANNELS = saved
    ks = k.expand(x.shape[0])
    with torch.no_grad():
        frozen = torch.jit.freeze(torch.jit.trace(net, (x, ks, cond)))
    out = {"eager": lambda: net(x, k, cond),
           "engine, 2-D layout": lambda: two_d(x, 0),
           "engine, 1-D layout": lambda: one_d(x, 0),
           "jit trace + freeze": lambda: frozen(x, ks, cond)}

    def bf16():
        with torch.autocast("cpu", dtype=torch.bfloat16):
            return net(x, k, cond)

    out["bf16 autocast"] = bf16
    if compile_:
        compiled = torch.compile(net, dynamic=False)
        out["torch.compile"] = lambda: compiled(x, k, cond)
    try:
        out["ONNX Runtime"] = _onnx(net, x, ks, cond)
    except ImportError:
        pass
    try:
        out["OpenVINO fp32"] = _openvino(net, x, ks, cond)
    except ImportError:
        pass
    return out


def setup_ms(net, cond, k) -> dict:
    """Milliseconds of one sampling call's setup (``engine.Denoiser``), kept vs remade: an
    in-place ``add_(0)`` on one weight before each call changes no value but tells the engine
    the weights changed, so it remakes what it keeps (the work every call did before)."""
    steps = k.reshape(1)
    weight = next(m.weight for m in net.modules() if isinstance(m, torch.nn.Conv1d))

    def remade():
        weight.add_(0.0)
        return engine.Denoiser(net, cond, steps)

    return {"kept between calls": best_ms(lambda: engine.Denoiser(net, cond, steps)),
            "remade at every call": best_ms(remade)}


def _openvino(net, x, ks, cond):
    """The kit's optional OpenVINO engine (:class:`dgmap.models.engine.OpenVINONet`, fp32, this
    process's threads); ``pip install openvino``. Its error against the eager module is printed."""
    import numpy as np

    ov_net = engine.OpenVINONet(net, x.shape[1], x.shape[2], cond.shape[1])
    k = ks[0]
    with torch.no_grad():
        want = net(x, ks, cond).numpy()
    got = ov_net(x, k, cond).numpy()
    print(f"  OpenVINO fp32 at {x.shape[0]} rows: largest difference from eager {np.abs(got - want).max():.2e}")
    return lambda: ov_net(x, k, cond)


def _onnx(net, x, ks, cond):
    import numpy as np
    import onnxruntime as ort

    path = Path(os.environ.get("TMPDIR", "/tmp")) / f"dgmap_unet_{os.getpid()}.onnx"
    torch.onnx.export(net, (x, ks, cond), str(path), input_names=["x", "k", "c"], dynamo=False,
                      dynamic_axes={"x": {0: "b"}, "k": {0: "b"}, "c": {0: "b"}})
    options = ort.SessionOptions()
    options.intra_op_num_threads = torch.get_num_threads()
    session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    feed = {"x": x.numpy(), "k": ks.numpy().astype(np.int64), "c": cond.numpy()}
    return lambda: session.run(None, feed)


def _spin() -> None:
    while True:
        pass


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--rows", type=int, nargs="+", default=[40, 80])
    ap.add_argument("--compile", action="store_true", help="also time torch.compile (slow to build)")
    ap.add_argument("--busy", type=int, help="busy processes beside: time 1 vs 2 threads only")
    args = ap.parse_args()
    policy = load_checkpoint(ROOT / "checkpoints" / "single_cpu.safetensors", "single").eval()
    g = torch.Generator().manual_seed(0)
    k = torch.tensor(49)
    if args.busy is not None:
        spinners = [mp.Process(target=_spin, daemon=True) for _ in range(args.busy)]
        for p in spinners:
            p.start()
        try:
            for threads in (1, 2):
                torch.set_num_threads(threads)
                for rows in args.rows:
                    cond = policy.normalise_obs(torch.randn(rows, policy.config.cond_dim, generator=g))
                    d = engine.Denoiser(policy.net, cond, k.reshape(1))
                    x = torch.randn(rows, policy.config.horizon, 6, generator=g)
                    print(f"{args.busy} busy, {threads} thread(s), {rows} rows: engine "
                          f"{best_ms(lambda: d(x, 0)):.1f} ms", flush=True)
        finally:
            for p in spinners:
                p.terminate()
        return
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {args.threads} thread(s); ms per forward pass of the cpu "
          f"single-arm network (fastest of 3 x 20)")
    for rows in args.rows:
        cond = policy.normalise_obs(torch.randn(rows, policy.config.cond_dim, generator=g))
        x = torch.randn(rows, policy.config.horizon, 6, generator=g)
        for name, fn in ways(policy.net, cond, x, k, args.compile).items():
            print(f"{rows:>4} rows  {name:<20} {best_ms(fn):7.1f} ms", flush=True)
    for rows in args.rows:
        cond = policy.normalise_obs(torch.randn(rows, policy.config.cond_dim, generator=g))
        got = setup_ms(policy.net, cond, k)
        print(f"{rows:>4} rows  the engine's setup per call: " + ", ".join(
            f"{name} {ms:.1f} ms" for name, ms in got.items())
            + f" ({got['remade at every call'] / got['kept between calls']:.1f}x)", flush=True)


if __name__ == "__main__":
    main()
