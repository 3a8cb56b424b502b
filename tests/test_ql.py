"""DiffusionQL: the reward of a segment, the critic's data, a critic that learns what a collision
costs, and a planner that keeps the critic's best samples."""

import numpy as np
import pytest
import torch

from dgmap.data import collect, dataset
from dgmap.data.collect import CollectConfig
from dgmap.models import ql
from dgmap.models.diffusion import DiffusionPolicy, ModelConfig
from dgmap.models.train import window_observations
from dgmap.models.windows import Windows, split_streams
from dgmap.world import kinematics, ur5
from dgmap.world.ur5 import segment_states


@pytest.fixture(scope="module")
def give_way(tmp_path_factory):
    """16 give-way demonstrations: the Repair situation, where carrying on collides."""
    cfg = CollectConfig(kind="dual", seed=3, dual_free_keep=0.0, dual_variants=(0.0, 0.0, 0.0, 1.0),
                        shard_size=4)
    path = collect.collect(cfg, 16, tmp_path_factory.mktemp("ql") / "dual", progress=False)
    data = dataset.load_dataset(path)
    data.source = path
    return data


BASE = np.array([0.0, 0, 0, 0, 0, 0, 1])


def test_a_segment_into_the_floor_ends_with_the_contact_penalty():
    q0 = ur5.HOME.copy()
    actions = np.zeros((16, 6))
    actions[:, 1] = 0.2  # the shoulder drives the arm down
    path = np.concatenate([q0[None], segment_states(q0, actions, 0.2)])[None]
    far = np.array([5.0, 5, 5, 0, 0, 0, 1])
    r, done, hit = ql.segment_reward(path, BASE[None], far[None])
    assert done and hit
    k = int(np.argmin(r))
    assert r[k] == pytest.approx(-0.05) and (r[k + 1:] == 0).all() and (r[:k] == 0).all()


def test_a_segment_that_reaches_the_target_ends_with_the_success_bonus():
    q0 = ur5.HOME.copy()
    actions = np.full((16, 6), 0.002)
    states = segment_states(q0, actions, 0.02)
    target = kinematics.ee_pose(states[9])        # reached after the 10th action
    path = np.concatenate([q0[None], states])[None]
    r, done, hit = ql.segment_reward(path, BASE[None], target[None])
    assert done and not hit
    assert r.argmax() <= 9 and r.max() == pytest.approx(1.01)
    assert (r[r.argmax() + 1:] == 0).all()


MODEL = ModelConfig(model="dual", down_dims=(32, 64, 128))


@pytest.fixture(scope="module")
def critic_sets(give_way):
    """The critic's rows from 3/4 of the demonstrations and, held out, from the other 1/4."""
    train_s, val_s = split_streams(give_way, 0.25, 0)
    w_train, w_val = Windows(give_way, MODEL, train_s), Windows(give_way, MODEL, val_s)
    cfg = ql.QLConfig(perturbed=3)
    return (ql.critic_data(give_way, w_train, 10_000, cfg),
            ql.critic_data(give_way, w_val, 10_000, cfg), w_train)


def test_the_critics_data_replay_the_expert_and_score_perturbed_segments_truly(critic_sets):
    train, _, windows = critic_sets
    assert (train.kind == 0).sum() == len(windows)
    assert (train.kind == 2).sum() >= 0.05 * len(train)   # carrying on collides on give-way states
    expert = train.kind == 0
    assert (train.ret[expert] >= 0).all()                  # the expert never collides
    bad = train.ret[train.kind == 2]                       # a contact costs (a colliding segment
    assert bad.mean() < 0 < train.ret[expert].mean() + 1e-9  # may first earn +0.01 a step at its target)
    assert (bad < train.ret[expert].max()).all()
    assert train.done[train.kind == 2].all()
    free = (train.kind == 1) & ~train.done
    assert np.isfinite(train.next_obs[free]).all() and (np.abs(train.next_obs[free]).sum(1) > 0).all()


def test_the_critics_loss_falls_and_it_ranks_held_out_colliding_segments_below_free_ones(critic_sets):
    torch.manual_seed(0)
    train, val, windows = critic_sets
    policy = DiffusionPolicy(MODEL, 0.02)
    policy.fit_normaliser(torch.from_numpy(window_observations(windows, np.arange(len(windows)))))
    critic = ql.SegmentCritic(policy, ql.CriticConfig(hidden=(128, 128)))
    before = ql.ranking(critic, val)
    fit = ql.CriticFit(critic, train, lr=1e-3, batch_size=128)
    # held-out AUC 0.71 at 1000 steps, 0.755 at 2000, 0.71 at 3000 and 4000 with Ha et al.'s end
    # effector (0.83 and 0.92 at 1000 and 2000 with the kit's earlier 0.13 m tool; docs/ql.md)
    losses = [fit.step() for _ in range(2000)]
    assert np.mean(losses[-50:]) < 0.5 * np.mean(losses[:50])
    after = ql.ranking(critic, val)
    assert after["colliding"] >= 20
    assert after["auc"] > 0.7 and after["auc"] > before["auc"] + 0.2
    assert after["mean_colliding"] < after["mean_expert"]


class _Scores:
    """A stand-in critic: a segment's score is the sum of its first action."""

    def score(self, obs, segments):
        return segments[:, 0].sum(-1)


def test_the_planner_keeps_the_critics_best_samples():
    from dgmap.planner import DGMAP, PlannerConfig

    single = DiffusionPolicy(ModelConfig(model="single", down_dims=(32, 64, 128)), 0.02)
    planner = DGMAP(single, None, PlannerConfig(samples=2, ql_pool=5), critics={"single": _Scores()})
    acts = np.zeros((3, 5, 16, 6))
    acts[:, :, 0, 0] = np.array([[0.1, 0.5, 0.3, 0.2, 0.4]] * 3) * np.arange(1, 4)[:, None]
    best = planner.best_by_critic("single", np.zeros((3, 10)), acts)
    assert best.shape == (3, 2, 16, 6)
    np.testing.assert_allclose(best[:, :, 0, 0] / np.arange(1, 4)[:, None], [[0.5, 0.4]] * 3)
    with pytest.raises(ValueError, match="ql_pool"):
        DGMAP(single, None, PlannerConfig(samples=2), critics={"single": _Scores()})
    with pytest.raises(ValueError, match="critics"):
        DGMAP(single, None, PlannerConfig(samples=2, ql_pool=5))


def test_a_control_critic_trains_on_the_qls_own_rows_without_clearances(give_way, tmp_path):
    """ql.train_critic: the critic of a QL run alone (the control of docs/ql.md), on the rows
    train_ql would build from the same settings, written with its history."""
    from dgmap.models.train import save_checkpoint

    torch.manual_seed(0)
    actor = DiffusionPolicy(MODEL, 0.02)
    save_checkpoint(tmp_path / "actor.safetensors", actor)
    cfg = ql.QLConfig(windows=300, critic_steps=20, steps=5, batch_size=32,
                      critic=ql.CriticConfig(hidden=(32, 32), geometry=False, head=False))
    h = ql.train_critic(give_way.source, tmp_path / "actor.safetensors", tmp_path / "c.safetensors",
                        cfg, progress=False)
    _, rows, held_out = ql.critic_sets(give_way.source, MODEL, cfg)
    assert h["critic_rows"] == len(rows) and h["colliding_share"] == float((rows.kind == 2).mean())
    assert len(h["critic_loss"]) == 25
    assert h["ranking_after"]["colliding"] == int((held_out.kind == 2).sum())
    critic = ql.load_critic(tmp_path / "c.safetensors", actor)
    assert not critic.config.geometry and (tmp_path / "c.safetensors.history.json").exists()


def test_table_5s_grid_crosses_the_actor_with_the_pick_and_samples_every_cell_by_ddim4(tmp_path):
    """benchmark.QL_GRID: BC or QL actors, the QL critic's best B of its pool or the first B,
    all four at DDIM-4 without the student; their models may live in two folders."""
    from dgmap.experiments import benchmark
    from dgmap.models.train import save_checkpoint

    saved = {}
    for k, (name, model) in enumerate([("single", "single"), ("dual", "dual"),
                                       ("single-ql", "single"), ("dual-ql", "dual")]):
        torch.manual_seed(k)
        policy = DiffusionPolicy(ModelConfig(model=model, down_dims=(32, 64, 128)), 0.02)
        folder = tmp_path / ("bc" if "ql" not in name else "ql")
        saved[name] = save_checkpoint(folder / f"{name}_cpu.safetensors", policy)
        if "ql" in name:
            ql.save_critic(ql.critic_path(saved[name]), ql.SegmentCritic(policy, ql.CriticConfig(hidden=(16,))))
    grid = benchmark.ql_grid_checkpoints(tmp_path / "grid", {m: saved[m] for m in ("single", "dual")},
                                         {m: saved[m] for m in ("single-ql", "dual-ql")}, "cpu")
    assert benchmark.ql_grid_checkpoints(grid, {m: saved[m] for m in ("single", "dual")},
                                         {m: saved[m] for m in ("single-ql", "dual-ql")}, "cpu") == grid
    first = lambda p: next(p.net.parameters()).detach().flatten()[:8]  # noqa: E731
    from dgmap.models.train import load_checkpoint

    weights = {name: first(load_checkpoint(path)) for name, path in saved.items()}
    for name, (actor, pick) in benchmark.QL_GRID.items():
        planner = benchmark.make_planner(name, grid, "cpu")
        cfg = planner.config
        assert cfg.proposals == "diffusion" and cfg.sampler == "ddim" and cfg.denoise_steps == 4
        assert cfg.samples == 5 and cfg.ql_pool == (25 if pick == "critic" else 0)
        assert bool(planner.critics) == (pick == "critic")
        own = "single" if actor == "bc" else "single-ql"
        assert torch.equal(first(planner.single), weights[own]), name
        assert torch.equal(first(planner.dual), weights[own.replace("single", "dual")]), name
    # the first B of B at DDIM-4 is DG-MAP's "DDIM-4, no student" planner
    ddim4 = benchmark.make_planner("dgmap", grid, "cpu", {"proposals": "diffusion"})
    assert benchmark.make_planner("dgmap-ddim4", grid, "cpu").config == ddim4.config
    with pytest.raises(benchmark.BenchmarkError, match="ql_pool"):
        benchmark.make_planner("dgmap-ql-first", grid, "cpu", {"ql_pool": 25})


def test_table_5s_grid_pairs_one_factor_at_a_time_on_the_same_tasks():
    from dgmap.experiments import stats, tables

    def rec(planner, k, arms, success, collision=None):
        return {"planner": planner, "task_id": f"t{k}", "arms": arms, "difficulty": "easy",
                "success": success, "error": None, "collision": collision, "steps": 100}

    solved = {"dgmap": range(20), "dgmap-ddim4": range(20), "dgmap-bc-critic": range(19),
              "dgmap-ql-first": range(12), "dgmap-ql": range(12)}   # the actor loses 7-8 tasks
    records = [rec(p, k, 3 + k % 2, k in ok) for p, ok in solved.items() for k in range(20)]
    records[-1]["collision"] = {"step": 5}                # a QL failure that collided
    text = tables.ql_grid_table(records)
    assert "| all | 20/20 | 19/20 | 12/20 | 12/20 | 20/20 |" in text
    rows = {line.split(" | ")[0].lstrip("| "): line for line in text.splitlines() if " | " in line}
    assert "| 7 / 0 | " in rows["actor, with the critic's pick"]
    assert f"| {stats.exact_paired(7, 0):.3g} |" in rows["actor, with the critic's pick"]
    assert "| 8 / 0 | " in rows["actor, first 5 of 5"] and "| 0 / 0 | 1 |" in rows["pick, QL actor"]
    assert "| 0 / 0 | 1 |" in rows["sampler: the student against DDIM-4 (BC, first 5 of 5)"]
    assert "0 / 1 / 0; 1 / 7 / 0" in rows["actor, with the critic's pick"]
    assert "6 comparisons" in text
    table5 = tables.ql_table(tables.summarise(records))
    assert "DDIM-4" in table5 and "| 3 | 1.000 (0.975)" in table5   # the BC column is dgmap-ddim4's


def test_a_control_critic_records_the_actor_it_was_trained_against(give_way, tmp_path):
    """critics.train_control: the control critic of docs/ql.md beside its QL actor, trained
    without clearances, its history naming the actor by hash, so a critic table can tell a
    control of these actors from one of actors since replaced."""
    from dgmap.experiments import critics
    from dgmap.models.train import save_checkpoint

    torch.manual_seed(0)
    path = save_checkpoint(tmp_path / "dual-ql_cpu.safetensors", DiffusionPolicy(MODEL, 0.02))
    cfg = ql.QLConfig(windows=300, critic_steps=20, steps=5, batch_size=32,
                      critic=ql.CriticConfig(hidden=(32, 32)))
    h = critics.train_control(give_way.source, path, cfg, progress=False)
    control = critics.control_path(path)
    assert not ql.load_critic(control, DiffusionPolicy(MODEL, 0.02)).config.geometry
    assert len(h["critic_loss"]) == 25 and critics.trained_against(control, path) is True
    torch.manual_seed(1)
    save_checkpoint(path, DiffusionPolicy(MODEL, 0.02))       # the actor retrained
    assert critics.trained_against(control, path) is False
