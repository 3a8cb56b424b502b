import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np
import pytest

from dgmap.world import kinematics
from dgmap.world import tasks as _tasks


def random_base_poses(rng, n, spread=1.0):
    """``(n, 7)`` base poses on the floor with random yaw, spread over +-spread metres."""
    yaw = rng.uniform(0, 2 * np.pi, n)
    quat = kinematics.canonical_quat(
        np.stack([np.zeros(n), np.zeros(n), np.sin(yaw / 2), np.cos(yaw / 2)], -1))
    return np.concatenate([rng.uniform(-spread, spread, (n, 2)), np.zeros((n, 1)), quat], -1)


def random_poses(rng, n):
    """``(n, 7)`` fully random poses (any orientation), for FK against PyBullet."""
    quat = rng.normal(size=(n, 4))
    quat /= np.linalg.norm(quat, axis=-1, keepdims=True)
    return np.concatenate([rng.uniform(-2, 2, (n, 3)), kinematics.canonical_quat(quat)], -1)


TWO_MM_LIFT = 0.06254211256900816
"""Shoulder lift at which the upper arm's mesh is 2.0 mm over the floor (PyBullet, bisected) with
the elbow at -1.2 rad: its capsule is 1.2 mm into the floor."""


def two_mm_start(task_seed: int = 5) -> _tasks.Task:
    """A kit 1-arm task whose start is replaced by the upper arm 2 mm over the floor on the meshes
    (a foreign file's start: the kit's capsules call it in contact)."""
    raw = next(_tasks.generate_tasks(1, "easy", 1, seed=task_seed)).to_json()
    raw.pop("sampler"), raw.pop("frames")
    raw["start_config"] = [[-np.pi, TWO_MM_LIFT, -1.2, -1.5, -np.pi / 2, 0.0]]
    with pytest.warns(UserWarning, match="ground collision"):
        return _tasks.parse_task(raw, "two-mm.json")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def pytest_collection_modifyitems(items):
    """The notebooks' file first: its smoke chain (`make reproduce PROFILE=smoke`, about 5 of the
    suite's 12 serial minutes) then runs beside the rest under `make test`'s workers instead of
    starting last and running alone."""
    items.sort(key=lambda item: item.path.name != "test_notebooks.py")
