"""DAgger for the baselines: the expert's labels, one round at the smoke scale, resuming."""

import json

import numpy as np
import pytest
import torch

from dgmap.data import collect, expert
from dgmap.data.collect import CollectConfig
from dgmap.experiments import baselines, dagger, profiles
from dgmap.world import tasks


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    """A tiny expert dataset of every kind (the baselines' demonstrations)."""
    root = tmp_path_factory.mktemp("dagger")
    for kind, episodes in (("single", 8), ("dual", 4), ("multi", 2)):
        collect.collect(CollectConfig(kind=kind, shard_size=4), episodes, root / kind, progress=False)
    return root


def _two_arm_task():
    return next(tasks.generate_tasks(2, "medium", 1, seed=3, split="val"))


def test_the_label_is_the_first_step_of_the_centralized_expert_plan_and_its_rest_is_followed():
    task = _two_arm_task()
    labeller = dagger.ExpertLabeller(task.base_poses, task.goal_config, np.random.default_rng(7))
    first = labeller.label(task.start_config)
    plan = expert.birrt(task.start_config, task.goal_config,
                        expert.JointSpace(task.base_poses, expert.BiRRTConfig(max_iters=1500)),
                        np.random.default_rng(7))
    steps = expert.path_to_actions(plan.path, expert.BiRRTConfig.resolution)
    np.testing.assert_array_equal(first, steps[0])
    assert np.abs(first).max() <= expert.BiRRTConfig.resolution + 1e-12
    # the arms took the expert's step: the label is the plan's next one, without replanning
    np.testing.assert_array_equal(labeller.label(task.start_config + first), steps[1])
    assert labeller.counts == {"planned": 1, "followed": 1, "margin_0": 0, "failed": 0}
    # the arms went elsewhere: a new plan from there
    labeller.label(task.start_config)
    assert labeller.counts["planned"] == 2


def test_a_state_the_expert_margin_refuses_is_labelled_at_margin_0_and_one_in_contact_not_at_all():
    task = _two_arm_task()
    wide = dagger.ExpertLabeller(task.base_poses, task.goal_config, np.random.default_rng(0),
                                 margin=5.0)  # no state keeps 5 m from the floor
    assert wide.label(task.start_config) is not None
    assert wide.counts["margin_0"] == 1 and wide.counts["planned"] == 0
    touching = expert.JointSpace(task.base_poses, expert.BiRRTConfig(margin=0.0))
    rng = np.random.default_rng(1)
    inside = next(q for q in (rng.uniform(-np.pi, np.pi, (2, 6)) for _ in range(1000))
                  if touching.first_hit(q[None]) == 0)        # a state in contact
    labeller = dagger.ExpertLabeller(task.base_poses, task.goal_config, np.random.default_rng(0))
    assert labeller.label(inside) is None and labeller.counts["failed"] == 1


def test_one_round_labels_the_visited_states_grows_the_data_and_moves_the_policy(demos, tmp_path):
    bc = profiles.baseline("smoke", "baseline-ed")
    cfg = profiles.dagger("smoke", "baseline-ed")
    assert cfg.rounds == 1
    out = tmp_path / "ed.pt"
    result = dagger.run("baseline-ed", demos, out, bc, cfg, progress=False, work=tmp_path / "work")
    table = result["rounds"]
    assert [e["round"] for e in table] == [0, 1]
    r1 = table[1]
    assert r1["labelled"] > 0 and r1["aggregate"] == r1["labelled"]
    assert r1["labels"]["planned"] >= r1["rollout_tasks"]     # one plan at least per rollout
    rows = np.load(tmp_path / "work" / "round_1.npz")
    assert sum(len(rows[k]) for k in rows.files if k.startswith("act")) == r1["labelled"]
    assert {int(k.split("_")[1]) for k in rows.files} <= set(dagger.ARMS["baseline-ed"])
    assert max(np.abs(rows[k]).max() for k in rows.files if k.startswith("act")) <= 0.02 + 1e-9
    clone = baselines.load_bc(tmp_path / "work" / "round_0.pt").state_dict()
    after = baselines.load_bc(tmp_path / "work" / "round_1.pt").state_dict()
    assert any(not torch.equal(clone[k], after[k]) for k in clone)
    chosen = baselines.load_bc(out)                               # the best round, loadable
    assert chosen.config.model == "baseline-ed"
    saved = json.loads((tmp_path / "ed.pt.dagger.json").read_text())
    assert saved["chosen_round"] == result["chosen_round"] and len(saved["rounds"]) == 2
    for e in table:
        assert set(e["held_out"]) == {"1", "2", "3", "4"}
    assert "| round | beta |" in dagger.rounds_table(table)

    # a rerun resumes: nothing is rolled out or trained again
    stamp = (tmp_path / "work" / "round_1.pt").stat().st_mtime_ns
    again = dagger.run("baseline-ed", demos, out, bc, cfg, progress=False, work=tmp_path / "work")
    assert again["rounds"] == table
    assert (tmp_path / "work" / "round_1.pt").stat().st_mtime_ns == stamp
    # other settings in the same folder are refused
    with pytest.raises(dagger.DAggerError, match="other settings"):
        dagger.run("baseline-ed", demos, out, bc, dagger.DAggerConfig(rounds=2, tasks=4, held_out=1,
                   steps=20, max_steps=60), progress=False, work=tmp_path / "work")


def test_rollout_labels_do_not_depend_on_the_worker_count(demos, tmp_path):
    bc = profiles.baseline("smoke", "baseline-ld")
    policy = baselines.new_policy(bc, 0.02, baselines.demonstrations(demos, "baseline-ld")[0])
    path = baselines.save_bc(tmp_path / "p.pt", policy)
    cfg = dagger.DAggerConfig(rounds=1, tasks=4, held_out=0, max_steps=30)
    items = dagger.task_items("baseline-ld", cfg, 1)
    spec = {"policy": str(path), "seed": 0, "round": 1, "beta": 0.5, "max_steps": 30, "label_iters": 1500}
    one = dagger.run_items(spec, items, cfg, False, "")
    two = dagger.run_items(spec, items, dagger.DAggerConfig(rounds=1, tasks=4, held_out=0, workers=2), False, "")
    assert [x["item"] for x in one] == [x["item"] for x in two]
    for a, b in zip(one, two):
        np.testing.assert_array_equal(a["act"], b["act"])
        np.testing.assert_array_equal(a["seq"], b["seq"])


def test_bad_dagger_settings_are_refused_by_name():
    with pytest.raises(ValueError, match="share"):
        dagger.DAggerConfig(share=1.5)
    with pytest.raises(ValueError, match="tasks"):
        dagger.DAggerConfig(tasks=0)


def test_a_rounds_labels_are_the_experts_steps_from_the_states_its_rollout_visited(
        demos, tmp_path, monkeypatch):
    import dgmap.planner

    bc = profiles.baseline("smoke", "baseline-ld")
    policy = baselines.new_policy(bc, 0.02, baselines.demonstrations(demos, "baseline-ld")[0])
    path = baselines.save_bc(tmp_path / "p.pt", policy)
    asked, episodes = [], []
    real_label, real_run = dagger.ExpertLabeller.label, dgmap.planner.run_episode

    def label(self, q):                  # the expert, watched: where it was asked, what it said
        step = real_label(self, q)
        asked.append((np.array(q, float), step))
        return step

    def run_episode(*args, **kwargs):
        episodes.append(real_run(*args, **kwargs))
        return episodes[-1]

    monkeypatch.setattr(dagger.ExpertLabeller, "label", label)
    monkeypatch.setattr(dgmap.planner, "run_episode", run_episode)
    cfg = dagger.DAggerConfig(rounds=1, tasks=4, held_out=0, max_steps=30)
    item = next(i for i in dagger.task_items("baseline-ld", cfg, 1) if i[1] == 2)
    spec = {"policy": str(path), "seed": 0, "round": 1, "beta": 0.5, "max_steps": 30, "label_iters": 1500}
    out = dagger.run_item(spec, item)
    # asked once at every state the arms went through, before its step
    assert len(asked) == out["steps"] and out["steps"] > 10
    np.testing.assert_array_equal(np.stack([q for q, _ in asked]), episodes[0].trajectory[:len(asked)])
    said = [step for _, step in asked if step is not None]
    np.testing.assert_array_equal(out["act"], np.concatenate(said).astype(np.float32))
    # the arms moved by both, and the policy's own actions differ from the expert's: a round
    # that stored the policy's action as the label fails above
    assert 0 < out["expert_steps"] < len(said)
    with torch.no_grad():
        own = policy(torch.from_numpy(out["seq"])).numpy()
    assert np.abs(own - out["act"]).max() > 1e-3
