"""The speed scripts' code paths run (their figures are machine-dependent and not asserted):
bench/training.py and bench/gpu.py on the CPU at the smoke profile."""

import importlib.util
from pathlib import Path

import numpy as np
import torch

from dgmap.world import ur5

BENCH = Path(__file__).resolve().parents[1] / "bench"


def load(name: str):
    spec = importlib.util.spec_from_file_location(f"bench_{name}", BENCH / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_bench_training_times_every_way(capsys):
    rate = load("training").main(["--profile", "smoke", "--steps", "1", "--threads", "1"])
    assert set(rate) == {"before", "kit", "kit + engine Mish", "kit + bf16 autocast"}
    assert all(r > 0 for r in rate.values())
    assert "kit / before" in capsys.readouterr().out


def test_bench_gpu_runs_on_the_cpu():
    r = load("gpu").measure("smoke", "single", torch.device("cpu"), steps=1, batch=8,
                            samplers=(("ddim", 2),))
    assert r["train_steps_per_s"] > 0 and r["call_80_rows_ddim2_s"] > 0


def test_bench_engines_every_way_predicts_the_same_noise_shape():
    from dgmap.models.train import load_checkpoint

    mod = load("engines")
    policy = load_checkpoint(mod.ROOT / "checkpoints" / "single_cpu.safetensors", "single").eval()
    cond = policy.normalise_obs(torch.rand(2, policy.config.cond_dim))
    x, k = torch.randn(2, policy.config.horizon, 6), torch.tensor(49)
    with torch.no_grad():
        eager = policy.net(x, k, cond)
        for name, fn in mod.ways(policy.net, cond, x, k, compile_=False).items():
            out = torch.as_tensor(fn()[0] if name == "ONNX Runtime" else fn()).float()
            assert out.shape == eager.shape, name
            assert (out - eager).abs().max() < (0.2 if name == "bf16 autocast" else 1e-3), name


def test_bench_planning_reads_its_extra_columns():
    import pytest

    mod = load("planning")
    assert mod.parse_column("ddim3:denoise_steps=3,samples=4") == ("ddim3", {"denoise_steps": 3, "samples": 4})
    assert mod.parse_column("s:proposals=student") == ("s", {"proposals": "student"})
    with pytest.raises(SystemExit, match="NAME:KEY=VALUE"):
        mod.parse_column("ddim3")
    with pytest.raises(SystemExit, match="not PlannerConfig fields"):
        mod.parse_column("x:beam=3")


def test_bench_collision_loads_every_candidate_where_the_kits_kinematics_put_it():
    """Its one-pass PyBullet pattern holds every candidate's links at the kit's forward
    kinematics, for any base pose: the capsule URDF's root is the DH base, not base_link, and a
    bench that loads it at base_link sees contacts that are not there."""
    import numpy as np
    from conftest import random_poses

    from dgmap.world import kinematics

    rng = np.random.default_rng(0)
    bases = random_poses(rng, 3)
    bullet = load("collision").BulletPattern(bases, n_plans=2)
    try:
        for i in range(3):
            for b in range(2):
                q = rng.uniform(-np.pi, np.pi, 6)
                bullet.set_state(i, b, q)
                np.testing.assert_allclose(bullet.link_frames(i, b),
                                           kinematics.link_frames(q, bases[i]), atol=1e-6)
    finally:
        bullet.close()


def test_bench_collision_finds_contacts_and_agrees_with_pybullet_on_every_entry(capsys):
    """At a small size: the table with contacts has at least 5% of its plan pairs colliding, the
    one from the start none, and the fast tables agree with PyBullet's on every entry."""
    result = {}
    assert load("collision").main(["--arms", "3", "--plans", "3", "--reps", "1"], result) == 0
    contacts, clear = result["with contacts"], result["without contacts"]
    assert contacts["colliding"] >= 0.05 * contacts["entries"] and clear["colliding"] == 0
    assert contacts["differ"] == clear["differ"] == 0
    assert contacts["pybullet_ways_equal"] and clear["pybullet_ways_equal"]
    assert "PyBullet pair by pair" in capsys.readouterr().out


def test_bench_retiming_ruckig_keeps_the_path_stopping_and_takes_longer_than_toppra():
    from dgmap import export

    bench = load("retiming")
    s = np.linspace(0, 1, 21)[:, None]
    corner = np.concatenate([s * [0.4, 0, 0, 0, 0, 0], [0.4, 0, 0, 0, 0, 0] + s[1:] * [0, 0.4, 0, 0, 0, 0]])
    traj = (np.asarray(ur5.HOME) + corner)[:, None]                       # (41, 1, 6): an L in joint space
    t, q = bench.ruckig_chain(traj)
    assert export.path_deviation(q.reshape(len(q), 1, 6), traj).max() < 1e-9
    assert np.all(np.diff(t) > 0) and t[-1] > export.retime(traj).duration
