"""The kit's three profiles, one frozen dataclass per stage.

* ``smoke``: tests and CI, seconds to minutes.
* ``cpu``: a full, honest run on a 2-core machine, in hours. The defaults serve this user.
* ``paper``: the paper's scale (a GPU for training, Ray for data and benchmark).

Notebooks take a ``profile`` parameter and read their stage's settings from here; any single
value can still be overridden from the notebook's parameters cell.
"""

from __future__ import annotations

from dataclasses import dataclass

from dgmap.data.collect import CollectProfile
from dgmap.errors import DgmapError
from dgmap.experiments.baselines import BCConfig
from dgmap.models.train import ModelConfig, TrainConfig

PROFILES = ("smoke", "cpu", "paper")


def check(profile: str) -> str:
    """``profile`` itself, or a DgmapError naming the profiles there are."""
    if profile not in PROFILES:
        raise DgmapError(f"unknown profile {profile!r}: expected one of {', '.join(PROFILES)}")
    return profile


COLLECT = {
    "smoke": CollectProfile(single=20, dual=8, multi=4, workers=1),
    # About 3000 + 3000 for the training issue, in minutes on 2 cores (README: figures).
    "cpu": CollectProfile(single=3000, dual=3000, multi=600, workers=2),
    # Ha et al. scale is hundreds of thousands of steps per kind: use a Ray cluster.
    "paper": CollectProfile(single=100_000, dual=100_000, multi=20_000, workers=32, backend="ray"),
}


def collect(profile: str) -> CollectProfile:
    return COLLECT[check(profile)]


@dataclass(frozen=True)
class BenchmarkProfile:
    """The 3-8 arm benchmark (notebook 04) and the ablations (notebook 05)."""

    arms: tuple[int, ...]
    tasks_per_cell: int
    """Tasks per (arm count, difficulty); 34 gives 102 per arm count."""
    planners: tuple[str, ...]
    workers: int
    backend: str = "process"
    birrt_arms: tuple[int, ...] = (3, 4)
    birrt_tasks_per_cell: int = 1
    ablation_arms: tuple[int, ...] = (6, 8)
    ablation_tasks: int = 2
    """Hard tasks per arm count for each ablation setting."""
    ablations: tuple[str, ...] | None = None
    """Names of the ablation settings to run (notebook 05); None: all of them."""
    max_steps: int = 400


MAIN_PLANNERS = ("dgmap", "no-search", "baseline-ld", "baseline-ed")

BENCHMARK = {
    "smoke": BenchmarkProfile(arms=(3, 4), tasks_per_cell=1, planners=MAIN_PLANNERS, workers=1,
                              birrt_arms=(3,), ablation_arms=(4,), ablation_tasks=1, max_steps=120,
                              ablations=("default (B=10, DDIM-10)", "B=5", "DDIM-5",
                                         "Rebranch only", "Repair only", "position control")),
    # 612 tasks x 4 planners plus BiRRT on 3-5 arms: about an hour on 2 cores (README).
    "cpu": BenchmarkProfile(arms=(3, 4, 5, 6, 7, 8), tasks_per_cell=34, planners=MAIN_PLANNERS,
                            workers=2, birrt_arms=(3, 4, 5, 6, 7, 8), birrt_tasks_per_cell=4,
                            ablation_arms=(6, 8), ablation_tasks=20),
    # The paper's 3000 tasks per arm count (1000 per bucket), on a Ray cluster.
    "paper": BenchmarkProfile(arms=(3, 4, 5, 6, 7, 8), tasks_per_cell=1000, planners=MAIN_PLANNERS,
                              workers=32, backend="ray", birrt_arms=(3, 4, 5, 6),
                              birrt_tasks_per_cell=50, ablation_arms=(4, 6, 8), ablation_tasks=200),
}


def benchmark(profile: str) -> BenchmarkProfile:
    return BENCHMARK[check(profile)]


def train(name: str, model: str) -> TrainConfig:
    """The training profile ``smoke``, ``cpu`` or ``paper`` for ``model`` single|dual."""
    check(name)
    if name == "smoke":
        return TrainConfig(ModelConfig(model=model, down_dims=(32, 64, 128)), batch_size=64,
                           steps=40, warmup_steps=5, val_every=20)
    if name == "cpu":
        # The largest network and schedule that trains in under 30 minutes on 2 cores
        # (DESIGN.md section 7: [64, 128, 256] forward at batch 80 in ~29 ms).
        # 4500 steps at batch 256 take about 24 minutes here; lr 5e-4 instead of the paper's
        # 1e-4 because this budget is ~100x fewer samples than the paper's 100 epochs.
        return TrainConfig(ModelConfig(model=model, down_dims=(64, 128, 256)), batch_size=256,
                           steps=4500, lr=5e-4, warmup_steps=300)
    # Table 3 of the paper: [256, 512, 1024], batch 4096, 100 epochs, the paper's layout.
    return TrainConfig(ModelConfig(model=model, layout="paper", down_dims=(256, 512, 1024)),
                       batch_size=4096, epochs=100, warmup_steps=500)


def baseline(name: str, model: str) -> BCConfig:
    """The behaviour-cloning profile of Ha et al.'s baseline ``model`` (baseline-ld|-ed)."""
    check(name)
    if name == "smoke":
        return BCConfig(model, hidden=32, mlp=32, steps=30, batch_size=64)
    if name == "cpu":
        return BCConfig(model)
    return BCConfig(model, steps=60000, batch_size=2048)


def shipped_checkpoints() -> "Path":
    """The kit's own ``checkpoints/`` folder (the shipped cpu models), wherever the caller runs."""
    from pathlib import Path

    return Path(__file__).resolve().parents[2] / "checkpoints"
