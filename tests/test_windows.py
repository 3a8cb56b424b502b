"""Training windows see exactly what the planner will observe (one layout, train and infer)."""

import numpy as np
import pytest

from dgmap.data import collect, dataset
from dgmap.data.collect import CollectConfig
from dgmap.models.diffusion import ModelConfig
from dgmap.world.env import World
from dgmap.models.windows import Windows, split_streams


@pytest.fixture(scope="module")
def dual(tmp_path_factory):
    out = tmp_path_factory.mktemp("dual")
    path = collect.collect(CollectConfig(kind="dual", seed=9, shard_size=3), 3, out, progress=False)
    return dataset.load_dataset(path)


@pytest.mark.parametrize("layout", ["paper", "goal"])
@pytest.mark.parametrize("model", ["single", "dual"])
def test_window_observations_equal_what_the_world_shows_the_planner(dual, model, layout):
    cfg = ModelConfig(model=model, layout=layout, down_dims=(16, 32, 64))
    windows = Windows(dual, cfg)
    task, states = next(dual.demonstrations())
    streams = np.nonzero(dual.meta["source"] == dual.meta["source"][0])[0]
    checked = 0
    for ego in (0, 1):
        offset = dual.stream_slices()[streams[ego]].start
        if not (windows.first == offset).any():
            continue          # a give_way episode's other arm: context, no windows
        checked += 1
        lead = int(windows.t[windows.first == offset].min()) - offset  # a conflict episode's lead-in
        for t in (lead, lead + 1, lead + 7):
            with World(task) as world:
                for k in range(t):  # replay the demonstration up to step t
                    world.rollout((states[k + 1] - states[k])[None])
                seen = world.observe(layout)[ego] if model == "single" else \
                    world.observe_pair(ego, 1 - ego, layout)
            idx = np.nonzero(windows.t == offset + t)[0]
            np.testing.assert_allclose(windows.obs(idx)[0], seen, atol=2e-5)
    assert checked


def test_actions_past_the_end_are_zero_deltas(dual):
    cfg = ModelConfig(model="single", down_dims=(16, 32, 64))
    windows = Windows(dual, cfg)
    last = np.nonzero(windows.t == windows.end - 1)[0][:1]
    acts = windows.actions(last)[0]
    assert np.abs(acts[0]).max() > 0 and np.all(acts[1:] == 0)


def test_validation_split_keeps_both_arms_of_a_demonstration_together(dual):
    train, val = split_streams(dual, 0.34, seed=0)
    src = dual.meta["source"]
    assert set(src[train]).isdisjoint(src[val]) and len(val) >= 2


def test_windows_after_a_lead_in_can_be_drawn_more_often(dual):
    """The dual-arm model's focus: the windows where a conflict episode hands over to the expert."""
    windows = Windows(dual, ModelConfig(model="dual", down_dims=(16, 32, 64)))
    assert (~dual.data["expert"]).any()  # the fixture has conflict episodes
    w = windows.weights(5.0, 16)
    near = w == 5.0
    assert near.any() and (~near).any()
    starts = windows.t[near] - windows.first[near]
    assert (starts > 0).all()  # only streams with a lead-in, never a plain episode's start
    assert (windows.after_lead[near] < 16).all() and (windows.after_lead[~near] != 0).all()
    assert np.array_equal(windows.weights(1.0, 16), np.ones(len(windows)))


def test_the_dual_model_refuses_single_arm_data(tmp_path):
    path = collect.collect(CollectConfig(kind="single", seed=1, shard_size=2), 2, tmp_path, progress=False)
    with pytest.raises(dataset.DatasetError, match="other arm"):
        Windows(dataset.load_dataset(path), ModelConfig(model="dual", down_dims=(16, 32, 64)))
