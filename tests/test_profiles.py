"""One frozen Profile per name covers every stage; the Makefile passes notebooks only paths."""

import dataclasses
import re
from pathlib import Path

import pytest

from dgmap.errors import DgmapError
from dgmap.experiments import ablations, profiles

ROOT = Path(__file__).resolve().parents[1]


def test_get_returns_the_named_instances():
    assert [profiles.get(n) for n in profiles.PROFILES] == [profiles.SMOKE, profiles.CPU, profiles.PAPER]
    assert all(profiles.get(n).name == n for n in profiles.PROFILES)


def test_an_unknown_profile_is_refused_with_the_known_names():
    with pytest.raises(DgmapError, match="smoke, cpu, paper"):
        profiles.get("fast")


def test_a_profile_cannot_be_changed_in_place():
    with pytest.raises(dataclasses.FrozenInstanceError):
        profiles.CPU.evaluation = profiles.SMOKE.evaluation
    with pytest.raises(dataclasses.FrozenInstanceError):
        profiles.CPU.benchmark.workers = 8


def test_the_settings_the_makefile_used_to_pass_are_the_profiles():
    """make passed -p eval_tasks 200 -p conflict_states 100, a manifest, checkpoints/ and
    -p train_baselines True for every profile but smoke; smoke used the notebooks' defaults."""
    assert (profiles.SMOKE.evaluation.eval_tasks, profiles.SMOKE.evaluation.conflict_states) == (4, 4)
    for p in (profiles.CPU, profiles.PAPER):
        assert (p.evaluation.eval_tasks, p.evaluation.conflict_states) == (200, 100)
        assert p.ships and p.manifest() == ROOT / "data_manifest.json"
        assert p.trained_models("runs/x") == profiles.shipped_checkpoints() == ROOT / "checkpoints"
        assert p.models == p.name
    assert not profiles.SMOKE.ships and profiles.SMOKE.manifest() is None
    assert profiles.SMOKE.trained_models("runs/x") == Path("runs/x")
    assert profiles.SMOKE.models == "cpu"  # the shipped models


def test_stage_numbers_are_those_of_the_stage_profiles_before():
    assert profiles.get("smoke").collect == profiles.collect("smoke")
    assert (profiles.CPU.collect.single, profiles.CPU.collect.dual, profiles.CPU.collect.multi) == (3000, 3000, 600)
    assert (profiles.PAPER.collect.workers, profiles.PAPER.collect.backend) == (32, "ray")
    assert (profiles.CPU.train.single.steps, profiles.CPU.train.single.lr) == (2000, 5e-4)
    assert (profiles.CPU.train.dual.steps, profiles.CPU.train.dual.focus) == (1500, 1000.0)
    assert (profiles.CPU.ablations.costly_tasks, profiles.CPU.ablations.tasks) == (3, 10)
    assert (profiles.CPU.baselines.ld.steps, profiles.CPU.pickplace.trials) == (8000, 50)
    assert profiles.PAPER.train.dual.model.layout == "paper" and profiles.PAPER.train.dual.epochs == 100
    assert (profiles.CPU.benchmark.tasks_per_cell, profiles.SMOKE.benchmark.max_steps) == (34, 120)
    assert (profiles.CPU.ablations.arms, profiles.CPU.ablations.tasks) == ((6, 8), 10)
    assert (profiles.PAPER.ablations.arms, profiles.PAPER.ablations.tasks) == ((4, 6, 8), 200)
    assert (profiles.PAPER.baselines.ed.steps, profiles.SMOKE.baselines.ld.hidden) == (60000, 32)


@pytest.mark.parametrize("name", profiles.PROFILES)
def test_the_cli_accessors_read_the_profile(name):
    p = profiles.get(name)
    for model in ("single", "dual"):
        assert profiles.train(name, model) == getattr(p.train, model)
        assert profiles.train(name, model).model.model == model
    for model in ("baseline-ld", "baseline-ed"):
        assert profiles.baseline(name, model) == p.baselines.config(model)
        assert profiles.baseline(name, model).model == model


def test_an_unknown_model_is_refused_by_name():
    with pytest.raises(DgmapError, match="'triple'"):
        profiles.train("cpu", "triple")
    with pytest.raises(DgmapError, match="'baseline-xx'"):
        profiles.baseline("cpu", "baseline-xx")


@pytest.mark.parametrize("name", profiles.PROFILES)
def test_every_ablation_setting_a_profile_names_exists(name):
    chosen = profiles.get(name).ablations.settings
    assert ablations.check(chosen or ablations.SETTINGS)


def test_make_passes_the_notebooks_only_the_profile_and_folders():
    """Stage settings come from profiles.get(profile); notebook 03 still takes its models."""
    passed = set(re.findall(r"-p (\w+)", (ROOT / "Makefile").read_text()))
    assert passed == {"profile", "data_dir", "out_dir", "checkpoints_profile"}
