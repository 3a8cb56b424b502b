import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np
import pytest

from dgmap.world import kinematics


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


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def pytest_collection_modifyitems(items):
    """The notebooks' file first: its smoke chain (`make reproduce PROFILE=smoke`, about 5 of the
    suite's 12 serial minutes) then runs beside the rest under `make test`'s workers instead of
    starting last and running alone."""
    items.sort(key=lambda item: item.path.name != "test_notebooks.py")
