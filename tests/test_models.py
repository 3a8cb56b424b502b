"""The diffusion models: network shapes, training, sampling, EMA and checkpoints."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from dgmap.experiments import profiles
from dgmap.models import train as tr
from dgmap.models.diffusion import DiffusionPolicy, ModelConfig
from dgmap.models.unet import ConditionalUnet1D

GOLDEN = Path(__file__).parent / "data" / "golden_unet.npz"
SMALL = (16, 32, 64)


@pytest.mark.parametrize("model, layout, width", [
    ("single", "paper", 114), ("single", "goal", 126), ("dual", "paper", 228), ("dual", "goal", 252)])
def test_shapes_for_every_model_and_layout(model, layout, width):
    cfg = ModelConfig(model=model, layout=layout, down_dims=SMALL)
    assert cfg.cond_dim == width
    policy = DiffusionPolicy(cfg, max_joint_step=0.02)
    obs = torch.randn(5, width)
    out = policy.sample(obs, steps=3)
    assert out.shape == (5, 16, 6)
    assert out.abs().max() <= 0.02 + 1e-7
    assert policy.compute_loss(obs, torch.zeros(5, 16, 6)).shape == ()


def test_paper_network_has_about_67_million_parameters():
    net = ConditionalUnet1D(6, 228, (256, 512, 1024))
    n = sum(p.numel() for p in net.parameters())
    assert 60e6 < n < 75e6


def _toy(n=512, seed=0, obs_noise=1.0):
    """One-mode toy data: whatever the observation, the actions are a fixed ramp."""
    g = torch.Generator().manual_seed(seed)
    obs = obs_noise * torch.randn(n, 126, generator=g)
    mode = torch.linspace(-0.015, 0.015, 16)[:, None].expand(16, 6)
    return obs, mode.expand(n, 16, 6).clone(), mode


def _fit(policy, obs, act, steps, lr=1e-3, seed=0):
    torch.manual_seed(seed)
    opt = torch.optim.AdamW(policy.net.parameters(), lr=lr)
    losses = []
    for _ in range(steps):
        idx = torch.randint(0, len(obs), (64,))
        loss = policy.compute_loss(obs[idx], act[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    return losses


def test_loss_falls_when_overfitting_a_tiny_dataset():
    # the network's initial weights from a seed of their own, not from whatever the worker ran
    # before this file (an unseeded init once left the ratio at 0.509 in one suite and not another)
    torch.manual_seed(0)
    obs, act, _ = _toy(64)
    policy = DiffusionPolicy(ModelConfig(down_dims=SMALL), max_joint_step=0.02)
    policy.fit_normaliser(obs)
    losses = _fit(policy, obs, act, 150)
    assert np.mean(losses[-20:]) < 0.5 * np.mean(losses[:20])


@pytest.fixture(scope="module")
def toy_policy():
    obs, act, mode = _toy()  # the observation varies but says nothing: one mode
    policy = DiffusionPolicy(ModelConfig(down_dims=(32, 64, 128)), max_joint_step=0.02)
    policy.fit_normaliser(obs)
    # 500 steps: the DDIM-10 samples' mean error 0.0024 rad and bias 0.0009 at 500 and 800 alike
    # (1 thread; the bars below are 0.004 and 0.002), for 3/8 less of the suite's slowest fixture
    _fit(policy, obs, act, 500)
    return policy.eval(), obs, mode


@pytest.mark.parametrize("sampler, steps", [("ddpm", 100), ("ddim", 10)])
def test_ddpm_and_ddim_samples_land_on_the_one_mode(toy_policy, sampler, steps):
    policy, obs, mode = toy_policy
    g = torch.Generator().manual_seed(1)
    out = policy.sample(obs[:32], sampler=sampler, steps=steps, generator=g)
    err = (out - mode).abs()
    assert err.mean() < 0.004  # the mode spans +-0.015 rad; untrained samples are ~0.01 off
    assert (out.mean(0) - mode).abs().mean() < 0.002  # no bias: the samples centre on the mode


def test_ddim_uses_trailing_timesteps():
    policy = DiffusionPolicy(ModelConfig(down_dims=SMALL), max_joint_step=0.02)
    policy.ddim_scheduler.set_timesteps(10)
    assert int(policy.ddim_scheduler.timesteps[0]) == 99


def test_checkpoint_round_trip_is_exact(tmp_path, toy_policy):
    policy, _, _ = toy_policy
    obs = torch.randn(3, 126)
    path = tr.save_checkpoint(tmp_path / "m.safetensors", policy)
    back = tr.load_checkpoint(path, model="single", layout="goal")
    for (k, a), (_, b) in zip(policy.state_dict().items(), back.state_dict().items()):
        assert torch.equal(a, b), k
    x, k = torch.randn(3, 16, 6), torch.tensor([5, 50, 99])
    assert torch.equal(policy.net(x, k, obs[:3]), back.net(x, k, obs[:3]))




def test_a_checkpoint_of_the_bound_under_its_old_name_loads_it_as_max_joint_step(tmp_path, toy_policy):
    # Checkpoints written before the rename carry the bound as ``delta_max``, in the metadata and
    # as a tensor: rewrite a new one that way and load it.
    from safetensors import safe_open
    from safetensors.torch import save_file

    path = tr.save_checkpoint(tmp_path / "m.safetensors", toy_policy[0])
    with safe_open(str(path), framework="pt") as f:
        meta = dict(f.metadata())
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    meta["delta_max"] = meta.pop("max_joint_step")
    tensors["delta_max"] = tensors.pop("max_joint_step")
    old = tmp_path / "old.safetensors"
    save_file(tensors, str(old), metadata=meta)
    policy = tr.load_checkpoint(old, toy_policy[0].config.model)
    assert float(policy.max_joint_step) == pytest.approx(0.02)
    assert "delta_max" not in policy.state_dict()


def test_a_new_checkpoint_names_the_bound_max_joint_step_only(tmp_path, toy_policy):
    from safetensors import safe_open

    path = tr.save_checkpoint(tmp_path / "m.safetensors", toy_policy[0])
    with safe_open(str(path), framework="pt") as f:
        meta, keys = f.metadata(), set(f.keys())
    assert float(meta["max_joint_step"]) == pytest.approx(0.02) and "delta_max" not in meta
    assert "max_joint_step" in keys and "delta_max" not in keys


def test_half_precision_checkpoints_keep_normalisers_exact(tmp_path, toy_policy):
    policy, _, _ = toy_policy
    obs = torch.randn(3, 126)
    path = tr.save_checkpoint(tmp_path / "h.safetensors", policy, half=True)
    back = tr.load_checkpoint(path)
    assert torch.equal(back.obs_min, policy.obs_min) and torch.equal(back.obs_max, policy.obs_max)
    x, k = torch.randn(3, 16, 6), torch.tensor([5, 50, 99])
    assert torch.allclose(policy.net(x, k, obs[:3]), back.net(x, k, obs[:3]), atol=5e-2)


def test_golden_network_output_and_sample():
    torch.manual_seed(0)
    policy = DiffusionPolicy(ModelConfig(down_dims=SMALL), max_joint_step=0.02)
    g = torch.Generator().manual_seed(0)
    obs = torch.randn(2, 126, generator=g)
    x = torch.randn(2, 16, 6, generator=g)
    eps = policy.net(x, torch.tensor([3, 77]), obs).detach()
    sample = policy.sample(obs, steps=5, generator=torch.Generator().manual_seed(0))
    if not GOLDEN.exists():  # first run writes the pin; commit it
        np.savez(GOLDEN, eps=eps.numpy(), sample=sample.numpy())
    golden = np.load(GOLDEN)
    np.testing.assert_allclose(eps.numpy(), golden["eps"], atol=1e-5)
    np.testing.assert_allclose(sample.numpy(), golden["sample"], atol=1e-6)


def test_bad_checkpoints_are_named_errors(tmp_path, toy_policy):
    policy, _, _ = toy_policy
    path = tr.save_checkpoint(tmp_path / "m.safetensors", policy)
    with pytest.raises(tr.CheckpointError, match="'single' model, but a 'dual'"):
        tr.load_checkpoint(path, model="dual")
    with pytest.raises(tr.CheckpointError, match="layout 'goal', but 'paper'"):
        tr.load_checkpoint(path, layout="paper")
    broken = tmp_path / "broken.safetensors"
    broken.write_bytes(path.read_bytes()[: len(path.read_bytes()) // 2])
    with pytest.raises(tr.CheckpointError, match="not a readable"):
        tr.load_checkpoint(broken)
    with pytest.raises(tr.CheckpointError, match="no such checkpoint"):
        tr.load_checkpoint(tmp_path / "none.safetensors")


def test_bad_model_configs_are_named_errors():
    with pytest.raises(ValueError, match="unknown model 'triple'"):
        ModelConfig(model="triple")
    with pytest.raises(ValueError, match="divisible by 4"):
        ModelConfig(horizon=10)
    with pytest.raises(ValueError, match="layout"):
        ModelConfig(layout="images")


@pytest.fixture(scope="module")
def tiny_single(tmp_path_factory):
    from dgmap.data import collect

    out = tmp_path_factory.mktemp("tiny")
    return collect.collect(collect.CollectConfig(kind="single", seed=2, shard_size=3), 3, out, progress=False)


def _trained(tiny_single, tmp_path, decay, name):
    from dataclasses import replace

    cfg = replace(profiles.train("smoke", "single"), steps=8, ema_decay=decay, ema_power=None,
                  val_every=4)
    path = tmp_path / name
    tr.train(tiny_single, path, cfg, progress=False)
    return cfg, tr.load_checkpoint(path)


def test_the_checkpoint_holds_the_ema_weights(tiny_single, tmp_path):
    cfg, frozen = _trained(tiny_single, tmp_path, 1.0, "frozen.safetensors")  # EMA never moves
    torch.manual_seed(cfg.seed)
    init = DiffusionPolicy(cfg.model, max_joint_step=0.02)
    for (k, a), b in zip(init.net.state_dict().items(), frozen.net.state_dict().values()):
        assert torch.equal(a, b), k  # the raw weights trained for 8 steps; the EMA stayed at init
    _, moving = _trained(tiny_single, tmp_path, 0.0, "raw.safetensors")  # EMA = the raw weights
    assert any(not torch.equal(a, b) for a, b in zip(init.net.state_dict().values(),
                                                     moving.net.state_dict().values()))


def test_the_ema_warm_up_forgets_the_first_weights():
    # decay at the k-th update: min(cap, 1 - (1 + k) ** -0.75); the first update copies
    net = torch.nn.Linear(1, 1, bias=False)
    ema = tr.ema_of(net, 0.999, 0.75)
    seen = []
    for k, w in enumerate([1.0, 2.0, 3.0]):
        with torch.no_grad():
            net.weight.fill_(w)
        ema.update_parameters(net)
        seen.append(float(ema.module.weight))
    d1, d2 = 1 - 2 ** -0.75, 1 - 3 ** -0.75
    assert seen[0] == 1.0
    assert seen[1] == pytest.approx(d1 * 1.0 + (1 - d1) * 2.0)
    assert seen[2] == pytest.approx(d2 * seen[1] + (1 - d2) * 3.0)
    fixed = tr.ema_of(net, 0.999)                    # no power: 0.999 from the first update
    fixed.update_parameters(net)
    with torch.no_grad():
        net.weight.fill_(5.0)
    fixed.update_parameters(net)
    assert float(fixed.module.weight) == pytest.approx(0.999 * 3.0 + 0.001 * 5.0)


def test_training_on_data_of_the_wrong_kind_or_an_empty_dataset_is_a_named_error(tiny_single, tmp_path):
    from dgmap.data import dataset

    with pytest.raises(dataset.DatasetError, match="other arm"):
        tr.train(tiny_single, tmp_path / "x.safetensors", profiles.train("smoke", "dual"), progress=False)
    with pytest.raises(dataset.DatasetError, match="no dataset"):
        tr.train(tmp_path / "nothing.zarr", tmp_path / "x.safetensors", profiles.train("smoke", "single"),
                 progress=False)


def test_a_checkpoint_records_its_quaternion_convention(tmp_path):
    from safetensors.torch import load_file, safe_open, save_file

    from dgmap.world import observation

    for conv in observation.QUAT_CONVENTIONS:
        policy = DiffusionPolicy(ModelConfig(down_dims=SMALL, quat_convention=conv), max_joint_step=0.02)
        path = tr.save_checkpoint(tmp_path / f"{conv}.safetensors", policy)
        assert tr.load_checkpoint(path).config.quat_convention == conv
    assert ModelConfig().quat_convention == observation.CONVENTION  # new models: the new one
    # a checkpoint written before the field existed (the shipped ones) is the legacy convention
    with safe_open(str(path), framework="pt") as f:
        meta = f.metadata()
    cfg = json.loads(meta["config"])
    del cfg["quat_convention"]
    save_file(load_file(str(path)), str(tmp_path / "old.safetensors"),
              metadata={**meta, "config": json.dumps(cfg)})
    old = tr.load_checkpoint(tmp_path / "old.safetensors")
    assert old.config.quat_convention == observation.LEGACY_CONVENTION
    with pytest.raises(ValueError, match="unknown quaternion convention"):
        ModelConfig(quat_convention="w-negative")


def test_a_legacy_checkpoint_sees_the_observations_it_was_trained_on(tmp_path):
    """A single-arm model written before conventions were recorded (none in its config: w >= 0)
    gets the same condition and samples from the kit's new-convention observations as from the
    legacy ones. The shipped model, rewritten without its convention, stands in for one."""
    import json
    from safetensors import safe_open
    from safetensors.torch import save_file
    from dgmap.world import observation, tasks
    from dgmap.experiments import profiles
    from dgmap.world.env import World

    with safe_open(str(profiles.shipped_checkpoints() / "single_cpu.safetensors"), framework="pt") as f:
        meta = dict(f.metadata())
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    cfg = json.loads(meta["config"])
    cfg.pop("quat_convention", None)
    meta["config"] = json.dumps(cfg)
    save_file(tensors, str(tmp_path / "legacy.safetensors"), metadata=meta)
    policy = tr.load_checkpoint(tmp_path / "legacy.safetensors")
    assert policy.config.quat_convention == observation.LEGACY_CONVENTION
    task = next(tasks.generate_tasks(3, "medium", 1, seed=5))
    with World(task) as world:
        new = world.observe(policy.config.layout)
    old = observation.to_convention(new, policy.config.layout, observation.LEGACY_CONVENTION)
    assert not np.array_equal(new, old)  # this task's quaternions differ in sign
    new, old = (torch.as_tensor(o, dtype=torch.float32) for o in (new, old))
    assert torch.equal(policy.normalise_obs(new), policy.normalise_obs(old))
    a, b = (policy.sample(o, steps=2, generator=torch.Generator().manual_seed(0)) for o in (new, old))
    assert torch.equal(a, b)


def test_training_records_the_new_convention_and_re_signs_legacy_data(tiny_single, tmp_path):
    from dgmap.data import dataset
    from dgmap.world import observation
    from dgmap.models.windows import Windows

    _, policy = _trained(tiny_single, tmp_path, 0.99, "new.safetensors")
    assert policy.config.quat_convention == observation.CONVENTION
    data = dataset.load_dataset(tiny_single)
    assert data.attrs["quat_convention"] == observation.CONVENTION
    # a dataset collected before the convention existed: w >= 0 quaternions
    old = dataset.Dataset({**data.data, "obs": observation.to_convention(
        data.data["obs"], "paper", observation.LEGACY_CONVENTION)}, data.meta, data.attrs)
    assert not np.array_equal(old.data["obs"], data.data["obs"])
    idx = np.arange(len(Windows(data, policy.config)))
    np.testing.assert_array_equal(tr.window_observations(Windows(old, policy.config), idx),
                                  Windows(data, policy.config).obs(idx))


def test_dgmap_conflicts_prints_both_models_rates_on_held_out_states(tmp_path, capsys):
    """The README's command for the conflict-resolution figure, on the shipped models."""
    from dgmap import cli

    args = ["conflicts", "--checkpoints", str(profiles.shipped_checkpoints()), "--profile", "cpu",
            "--states", "2", "--samples", "2", "--denoise-steps", "2", "--quiet"]
    assert cli.main(args) == 0
    out = capsys.readouterr().out
    assert "2 held-out conflict states, 4 ego segments per model" in out
    assert "single-arm model" in out and "dual-arm model" in out
    assert cli.main(["conflicts", "--checkpoints", str(tmp_path), "--quiet"]) == 2
    assert "no checkpoint at" in capsys.readouterr().err
    shipped = profiles.shipped_checkpoints()
    assert cli.main(["conflicts", "--checkpoints", str(tmp_path), "--single",
                     str(shipped / "single_cpu.safetensors"), "--dual", str(shipped / "dual_cpu.safetensors"),
                     "--states", "2", "--samples", "2", "--denoise-steps", "2", "--quiet"]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == out.splitlines()[-1]  # the same models


def test_an_explicit_steps_wins_over_the_paper_profiles_epochs(tiny_single, tmp_path):
    """The paper profile trains by epochs (100), which would recompute the steps and override
    ``dgmap train --steps``; an explicit --steps (or --epochs) wins, both at once is refused,
    and the paper-size network trains for exactly those steps."""
    from dataclasses import replace

    from dgmap.cli import train_config
    from dgmap.errors import DgmapError
    from dgmap.experiments import profiles
    from dgmap.models import train as tr

    assert profiles.train("paper", "single").epochs == 100
    cfg = train_config("paper", "single", steps=2)
    assert cfg.steps == 2 and cfg.epochs is None and cfg.model.down_dims == (256, 512, 1024)
    assert train_config("paper", "single", epochs=0.5).epochs == 0.5
    with pytest.raises(DgmapError, match="one of them"):
        train_config("paper", "single", steps=2, epochs=1.0)
    history = tr.train(tiny_single, tmp_path / "paper.safetensors",
                       replace(cfg, batch_size=8, warmup_steps=1, val_every=1000), progress=False)
    assert len(history["loss"]) == 2


def test_the_paper_profile_trains_every_network_for_two_steps_and_plans_a_task(tmp_path_factory):
    """No GPU has run the paper profile: its networks (both diffusion models at paper size, the
    one-step student, the baselines' paper LSTMs) train for an explicit 2 steps on tiny data
    (the profile's schedules and batches otherwise), and DG-MAP and both baselines plan a 3-arm
    task with them, so a user with a GPU finds the profile working."""
    from dataclasses import replace

    from dgmap.cli import train_config
    from dgmap.data import collect
    from dgmap.experiments import baselines, benchmark
    from dgmap.models import distil, train as tr
    from dgmap.planner import run_episode
    from dgmap.world import tasks
    from dgmap.world.env import WorldConfig

    root = tmp_path_factory.mktemp("paper")
    data, ckpt = root / "data", root / "checkpoints"
    made = {kind: collect.collect(collect.CollectConfig(kind=kind, seed=3, shard_size=3), count, data / kind,
                                  progress=False) for kind, count in (("single", 3), ("dual", 2), ("multi", 2))}
    paths = benchmark.checkpoint_paths(ckpt, "paper")
    for model in ("single", "dual"):
        cfg = train_config("paper", model, steps=2)
        assert cfg.model.down_dims == (256, 512, 1024)
        history = tr.train(made[model], paths[model], replace(cfg, batch_size=8, warmup_steps=1, val_every=1000),
                           progress=False)
        assert len(history["loss"]) == 2 and np.isfinite(history["loss"]).all()
    student = replace(profiles.get("paper").train.student, pairs=16, steps=2, batch_size=8, warmup_steps=1, val_pairs=8, val_every=1000, chunk=8)
    distil.distil(paths["single"], made["single"], paths["single-1step"], student, progress=False)
    for name in ("baseline-ld", "baseline-ed"):
        cfg = profiles.baseline("paper", name)
        assert cfg.hidden == 256 and cfg.batch_size == 2048
        log = baselines.train_bc(data, paths[name], replace(cfg, steps=2, batch_size=8), progress=False)
        assert paths[name].exists(), log
    task = tasks.generate_task(3, "easy", np.random.default_rng(0), "paper-3arm")
    for planner in ("dgmap", "baseline-ld", "baseline-ed"):
        ep = run_episode(benchmark.make_planner(planner, ckpt, "paper"), task, WorldConfig(max_steps=6))
        assert ep.error is None and ep.calls and ep.steps > 0, (planner, ep.error)  # it planned and moved
