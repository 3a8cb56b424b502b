"""The one-step student: it learns its teacher's DDIM map, loads as a 'sample' model and
plans in one network pass."""

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from dgmap.data import collect
from dgmap.data.collect import CollectConfig
from dgmap.experiments import profiles
from dgmap.models import distil
from dgmap.models import train as tr
from dgmap.models.diffusion import DiffusionPolicy, ModelConfig


@pytest.fixture(scope="module")
def teacher(tmp_path_factory):
    """A smoke-sized single-arm model on 8 demonstrations, and their dataset."""
    root = tmp_path_factory.mktemp("distil")
    data = collect.collect(CollectConfig(kind="single", seed=4, shard_size=4), 8, root / "single",
                           progress=False)
    path = root / "single.safetensors"
    tr.train(data, path, profiles.SMOKE.train.single, progress=False)
    return path, data


def test_the_student_moves_towards_its_teacher_and_loads_as_a_one_step_model(teacher, tmp_path):
    path, data = teacher
    cfg = distil.DistilConfig(pairs=512, steps=200, batch_size=64, lr=1e-3, warmup_steps=5,
                              val_pairs=128, val_every=100, chunk=256)
    out = tmp_path / "single-1step.safetensors"
    history = distil.distil(path, data, out, cfg, progress=False)
    (_, before), (_, after) = history["val"][0], history["val"][-1]
    assert after < 0.5 * before, history["val"]
    assert json.loads((tmp_path / "single-1step.safetensors.history.json").read_text())["val"] == \
        [list(v) for v in history["val"]]
    student = tr.load_checkpoint(out, "single")
    assert student.config.prediction == "sample"
    obs = torch.randn(6, student.config.cond_dim)
    a = student.sample(obs, generator=torch.Generator().manual_seed(1))
    b = student.sample(obs, steps=7, generator=torch.Generator().manual_seed(1))  # steps: not used
    assert a.shape == (6, 16, 6) and torch.equal(a, b)
    assert a.abs().max() <= float(student.max_joint_step) + 1e-7
    # the fast engine's one pass equals the module's
    noise = torch.randn(6, 16, 6, generator=torch.Generator().manual_seed(2))
    cond = student.normalise_obs(obs)
    assert torch.allclose(student.one_step(noise, cond), student.one_step(noise, cond, "eager"),
                          atol=1e-4)


def test_a_one_step_model_refuses_the_diffusion_loss_and_a_second_distillation(teacher, tmp_path):
    student = DiffusionPolicy(ModelConfig(down_dims=(16, 32, 64), prediction="sample"), 0.02)
    with pytest.raises(ValueError, match="one-step student"):
        student.compute_loss(torch.zeros(2, student.config.cond_dim), torch.zeros(2, 16, 6))
    path = tr.save_checkpoint(tmp_path / "student.safetensors", student)
    with pytest.raises(ValueError, match="already a one-step student"):
        distil.distil(path, teacher[1], tmp_path / "again.safetensors",
                      distil.DistilConfig(pairs=8, steps=1, val_pairs=8), progress=False)
    with pytest.raises(ValueError, match="prediction"):
        ModelConfig(prediction="x0")
    with pytest.raises(ValueError, match="DistilConfig.pairs"):
        distil.DistilConfig(pairs=0)


def test_the_teachers_own_fewer_steps_are_measured_against_its_targets(teacher):
    path, data = teacher
    policy = tr.load_checkpoint(path, "single")
    from dgmap.data import dataset as ds
    from dgmap.models.windows import Windows

    windows = Windows(ds.load_dataset(data), policy.config)
    cfg = distil.DistilConfig(teacher_steps=4)
    pairs = distil.teacher_pairs(policy, windows, 64, cfg, seed=0)
    assert distil.distance(policy, pairs, 4) < 1e-10       # its own DDIM-4 from the same noise
    assert distil.distance(policy, pairs, 1) > distil.distance(policy, pairs, 3)
    again = distil.teacher_pairs(policy, windows, 64, cfg, seed=0)
    assert all(torch.equal(pairs[k], again[k]) for k in pairs)
    assert np.isfinite(distil.distance(policy, pairs, 2))


def test_the_spread_of_plans_is_their_mean_pairwise_distance_along_the_paths_in_radians():
    hold, go = torch.zeros(16, 6), torch.zeros(16, 6)
    go[:, 0] = 0.01                              # joint 0 at 0.01 rad per step: 0.01 t apart at step t
    spread = distil.plan_spread(torch.stack([torch.stack([hold, go]), torch.stack([go, go])]))
    assert spread.tolist() == pytest.approx([0.01 * 17 / 2, 0.0])           # mean of 0.01 t, t = 1..16
    three = distil.plan_spread(torch.stack([hold, go, 2 * go])[None])        # pairs 1, 1 and 2 apart
    assert three.item() == pytest.approx(4 / 3 * 0.01 * 17 / 2)
    with pytest.raises(ValueError, match="B >= 2"):
        distil.plan_spread(go[None, None])


class _AtSteps:
    """A diffusion model sampled at DDIM-``steps`` whatever it is asked for."""

    def __init__(self, policy, steps):
        self.policy, self.config, self.steps = policy, policy.config, steps

    def sample(self, obs, sampler="ddim", steps=10, noise=None):
        return self.policy.sample(obs, sampler, self.steps, noise=noise)


def test_a_student_that_ignores_its_noise_is_flagged_and_the_shipped_one_keeps_its_teachers_diversity():
    shipped = profiles.shipped_checkpoints()
    teacher = tr.load_checkpoint(shipped / "single_cpu.safetensors", "single").eval()
    student = tr.load_checkpoint(shipped / "single-1step_cpu.safetensors", "single").eval()
    obs = distil.heldout_observations(teacher, tasks=4, calls=2)
    assert obs.shape == (8, teacher.config.cond_dim)
    kept = distil.diversity(student, teacher, obs)                 # B = 5, the teacher at DDIM-4
    assert kept.keeps_diversity and kept.teacher > 0.01            # radians apart, on average
    assert kept.to_teacher < kept.teacher      # nearer its teacher's plan from the same noise than
    #                                            two of the teacher's plans are to each other

    class Deaf:
        """The shipped student answering every noise with its plan from zero noise."""

        config = student.config

        def sample(self, obs, sampler="ddim", steps=10, noise=None):
            return student.sample(obs, sampler, steps, noise=torch.zeros_like(noise))

    deaf = distil.diversity(Deaf(), teacher, obs)
    assert deaf.student < 1e-9 and not deaf.keeps_diversity and deaf.teacher == kept.teacher
    itself = distil.diversity(_AtSteps(teacher, 4), teacher, obs)  # the teacher as its own student
    assert itself.ratio == pytest.approx(1.0) and itself.to_teacher < 1e-9


def test_repair_samples_a_dual_student_when_asked_and_refuses_an_unknown_source(tmp_path):
    """``repair_proposals=student`` gives Repair the one-step dual-arm model (a model that
    predicts the sample, from its own checkpoint ``dual-1step_<profile>``): here one distilled
    for a few steps from the shipped dual-arm model; a folder without it, or another name, is
    refused by name."""
    from dgmap.experiments.benchmark import BenchmarkError, checkpoint_paths, make_planner

    with_student, without = tmp_path / "with", tmp_path / "without"
    for folder in (with_student, without):                   # every shipped model but a dual student
        folder.mkdir()
        for f in profiles.shipped_checkpoints().iterdir():
            if not f.name.startswith("dual-1step"):
                (folder / f.name).symlink_to(f)
    shipped = checkpoint_paths(None, "cpu")["dual"]
    data = collect.collect(CollectConfig(kind="dual", seed=4, shard_size=2), 2, tmp_path / "dual", progress=False)
    distil.distil(shipped, data, checkpoint_paths(with_student, "cpu")["dual-1step"],
                  replace(profiles.get("smoke").train.student, pairs=32, steps=2, val_pairs=8, chunk=32),
                  progress=False)
    planner = make_planner("dgmap", checkpoints=with_student, options={"repair_proposals": "student"})
    assert planner.dual.config.model == "dual" and planner.dual.config.prediction == "sample"
    assert make_planner("dgmap", checkpoints=with_student).dual.config.prediction != "sample"
    with pytest.raises(BenchmarkError, match="dual-arm student"):
        make_planner("dgmap", checkpoints=without, options={"repair_proposals": "student"})
    with pytest.raises(BenchmarkError, match="repair_proposals"):
        make_planner("dgmap", options={"repair_proposals": "fast"})
