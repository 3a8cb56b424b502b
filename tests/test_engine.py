"""The sampling engine (dgmap.models.engine) against the eager module it stands in for: the same
noise predictions and the same samples within float32 rounding, on the shipped networks and on
untrained ones, with both samplers; and the planner's control of torch's thread count."""

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from dgmap.models.diffusion import DiffusionPolicy, ModelConfig
from dgmap.models.engine import Denoiser, mish
from dgmap.models.train import load_checkpoint
from dgmap.planner import DGMAP, PlannerConfig
from dgmap.world import tasks
from dgmap.world.env import World

EPS_TOLERANCE = 1e-4
"""Absolute, on predicted noise whose entries are of order 1 (float32 rounding is ~1e-6)."""
SAMPLE_TOLERANCE = 1e-5
"""Radians, on sampled delta actions (at most 0.02 rad each)."""


def test_mish_by_one_exponential_equals_torchs_mish():
    x = torch.cat([torch.linspace(-60, 60, 20001), torch.tensor([-1e4, 1e4, 0.0])])
    ref = F.mish(x.double()).float()
    got = mish(x)
    assert torch.allclose(got, ref, rtol=1e-6, atol=1e-6)
    assert torch.isfinite(got).all()


def test_the_engines_mish_has_torchs_gradient():
    from dgmap.models.engine import Mish

    x = torch.linspace(-30, 30, 6001, dtype=torch.float64, requires_grad=True)
    F.mish(x).sum().backward()
    xf = x.detach().float().requires_grad_()
    Mish()(xf).sum().backward()
    assert torch.allclose(xf.grad.double(), x.grad, atol=1e-5)


def _policies():
    torch.manual_seed(0)
    yield DiffusionPolicy(ModelConfig("single", down_dims=(16, 32, 64)), max_joint_step=0.02).eval()
    yield DiffusionPolicy(ModelConfig("dual", down_dims=(16, 32, 64)), max_joint_step=0.02).eval()
    yield load_checkpoint("checkpoints/single_cpu.safetensors", "single").eval()
    yield load_checkpoint("checkpoints/dual_cpu.safetensors", "dual").eval()


@pytest.mark.parametrize("two_d", [True, False], ids=["2-D layout", "1-D layout"])
@pytest.mark.parametrize("k", range(4), ids=["single-small", "dual-small", "single-cpu", "dual-cpu"])
def test_the_denoiser_predicts_the_eager_networks_noise(k, two_d, monkeypatch):
    from dgmap.models import engine

    monkeypatch.setattr(engine, "TWO_D_MAX_CHANNELS", 10_000 if two_d else 0)
    policy = list(_policies())[k]
    g = torch.Generator().manual_seed(k)
    obs = torch.randn(12, policy.config.cond_dim, generator=g)
    cond = policy.normalise_obs(obs)
    timesteps = torch.tensor([99, 71, 30, 1, 0])
    denoiser = Denoiser(policy.net, cond, timesteps)
    assert denoiser.two_d == two_d
    x = torch.randn(12, policy.config.horizon, 6, generator=g)
    with torch.no_grad():
        for s, t in enumerate(timesteps):
            eager = policy.net(x, t, cond)
            err = (denoiser(x, s) - eager).abs().max().item()
            assert err < EPS_TOLERANCE, f"step {int(t)}: {err}"
            assert eager.abs().mean() > 0.05  # a real prediction, not zeros on both sides


@pytest.mark.parametrize("sampler,steps", [("ddim", 5), ("ddpm", 100)])
def test_fast_sampling_equals_eager_sampling(sampler, steps):
    policy = load_checkpoint("checkpoints/single_cpu.safetensors", "single").eval()
    obs = torch.randn(6, policy.config.cond_dim, generator=torch.Generator().manual_seed(1))
    out = {engine: policy.sample(obs, sampler=sampler, steps=steps, engine=engine,
                                 generator=torch.Generator().manual_seed(2))
           for engine in ("fast", "eager")}
    assert (out["fast"] - out["eager"]).abs().max() < SAMPLE_TOLERANCE
    assert out["eager"].abs().max() > 1e-3


@pytest.mark.parametrize("model", ["single", "dual"])
def test_openvino_sampling_equals_eager_sampling(model):
    pytest.importorskip("openvino")
    policy = load_checkpoint(f"checkpoints/{model}_cpu.safetensors", model).eval()
    obs = torch.randn(9, policy.config.cond_dim, generator=torch.Generator().manual_seed(1))
    out = {engine: policy.sample(obs, sampler="ddim", steps=4, engine=engine,
                                 generator=torch.Generator().manual_seed(2))
           for engine in ("openvino", "eager")}
    assert (out["openvino"] - out["eager"]).abs().max() < SAMPLE_TOLERANCE
    assert out["eager"].abs().max() > 1e-3
    assert policy.openvino() is policy.openvino()        # converted once per policy


def test_an_unknown_engine_is_refused():
    policy = next(_policies())
    with pytest.raises(ValueError, match="unknown engine 'onnx'"):
        policy.sample(torch.zeros(1, policy.config.cond_dim), engine="onnx")
    with pytest.raises(ValueError, match="unknown engine"):
        PlannerConfig(engine="onnx")
    with pytest.raises(ValueError, match="threads must be at least 1"):
        PlannerConfig(threads=0)


def test_the_planner_samples_with_its_own_thread_count_and_restores_the_callers():
    single, dual = list(_policies())[:2]
    seen = []
    forward = single.net.forward

    def spy(*a):
        seen.append(torch.get_num_threads())
        return forward(*a)

    single.net.forward = spy
    task = next(tasks.generate_tasks(3, "easy", 1, seed=1))
    before = torch.get_num_threads()
    other = 2 if before == 1 else 1
    planner = DGMAP(single, dual, PlannerConfig(samples=2, denoise_steps=2, threads=other,
                                                engine="eager"))
    with World(task) as world:
        planner.plan(world)
    assert seen and set(seen) == {other}
    assert torch.get_num_threads() == before
    assert np.isfinite(planner.last.candidates.actions[0]).all()


def test_the_denoiser_sees_weights_changed_after_its_first_call():
    # the FiLM products and 2-D kernels are kept per network: a weight changed in place (an
    # optimiser step, load_state_dict) or replaced must be seen by the next call
    policy = next(_policies())
    g = torch.Generator().manual_seed(3)
    cond = policy.normalise_obs(torch.randn(4, policy.config.cond_dim, generator=g))
    x, k = torch.randn(4, policy.config.horizon, 6, generator=g), torch.tensor([50])
    Denoiser(policy.net, cond, k)(x, 0)
    with torch.no_grad():
        for p in policy.net.parameters():
            p.add_(0.05 * torch.randn(p.shape, generator=g))
        policy.net.down[0][0].film[1].weight = torch.nn.Parameter(
            policy.net.down[0][0].film[1].weight * 1.5)
        eager = policy.net(x, k[0], cond)
    assert (Denoiser(policy.net, cond, k)(x, 0) - eager).abs().max() < EPS_TOLERANCE
