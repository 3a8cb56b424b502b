"""Pick-and-place: the kit's own assets, grasps, the per-arm cycle in the physics world, fixed
plans in the search, and resumable runs."""

import json

import numpy as np
import pybullet as pb
import pytest

from dgmap.pickplace import assets, cycle, run
from dgmap.pickplace.scene import Placement, Scene
from dgmap.world import kinematics, ur5


def test_the_gripper_fully_open_lies_inside_the_end_effector_box_and_its_capsules():
    from dgmap.world import ur5_mesh

    pts = assets.gripper_corners(assets.MAX_OPENING)
    half = np.array(ur5.EE_BOX_SIZE) / 2
    assert (np.abs(pts - np.array(ur5.EE_BOX_CENTRE)) <= half).all()
    caps = [c for c in ur5.CAPSULES if c.link == ur5.FLANGE_LINK]
    inside = [ur5_mesh.point_segment_distance(pts, np.array(c.a), np.array(c.b)) <= c.radius for c in caps]
    assert np.any(inside, axis=0).all()
    # and the grasp point is where the docs say, past the EE (ee_link) the models know
    assert assets.GRASP_PAST_EE == pytest.approx(assets.GRASP_FROM_FLANGE - 0.0477)


def test_every_asset_loads_in_pybullet(tmp_path):
    paths = assets.write_assets(tmp_path)
    assert set(paths) == {"gripper", "tote"} | set(assets.OBJECTS)
    c = pb.connect(pb.DIRECT)
    try:
        for name, path in paths.items():
            body = pb.loadURDF(str(path), physicsClientId=c)
            assert body >= 0, name
        g = pb.loadURDF(str(paths["gripper"]), physicsClientId=c)
        assert pb.getNumJoints(g, physicsClientId=c) == 2
        assert pb.getJointInfo(g, 0, physicsClientId=c)[9] == pytest.approx(assets.MAX_OPENING / 2)
    finally:
        pb.disconnect(c)
    before = {p: p.read_text() for p in paths.values()}
    assets.write_assets(tmp_path)  # idempotent
    assert {p: p.read_text() for p in paths.values()} == before


@pytest.mark.parametrize("name", sorted(assets.OBJECTS))
def test_grasps_fit_the_gripper_and_keep_the_tool_off_the_floor(name):
    grasps = cycle.grasp_candidates(Placement(name, (1.0, 0.0), 0.4))
    assert grasps
    for g in grasps:
        assert g.width < g.opening <= assets.MAX_OPENING
        assert cycle.ee_point(g.point)[2] >= 0.005 - 1e-9  # the capsule's lowest point, pointing down
        tips = g.point[2] - (assets.FINGER_TIP - assets.GRASP_FROM_FLANGE)
        assert tips <= assets.OBJECTS[name].height - 0.005  # the fingers hold 5 mm of it at least


def test_a_held_object_moves_with_its_gripper(tmp_path):
    bases = run.base_poses()[:1]
    place = Placement("sugar_box", run.OBJECT_XY[0], 0.3)
    phases, grasp = cycle.cycle_phases(bases[0], place, run.DUMP_XY[0], 0.02)
    q = {ph.label: ph.q for ph in phases if ph.q is not None}
    with Scene(bases, [place], tmp_path) as scene:
        scene.set_arms(q["grasp"][None])
        scene.simulate(60)
        scene.attach(0, 0)
        rel = kinematics.compose_poses(kinematics.invert_pose(scene.flange_poses(q["grasp"][None])[0]),
                                       scene.object_pose(0))
        for s in np.linspace(0, 1, 40):  # grasp -> lift -> dump, one control step each
            qs = (1 - s) * q["lift"] + s * q["dump"] if s else q["lift"]
            scene.set_arms(qs[None])
            scene.simulate()
        now = kinematics.compose_poses(kinematics.invert_pose(scene.flange_poses(q["dump"][None])[0]),
                                       scene.object_pose(0))
        assert np.linalg.norm(now[:3] - rel[:3]) < 0.01
        assert kinematics.rotation_distance(now[3:], rel[3:]) < 0.05
        assert scene.object_pose(0)[2] > 0.3  # carried, not left on the floor
        scene.detach(0)
        scene.simulate(240)
        assert scene.in_tote(0)  # released over the tote, it falls in


def test_a_scripted_cycle_bins_all_four_objects(tmp_path):
    trial = run.make_trial(0, 0)
    rec = run.run_trial(run.ScriptedPlanner(), trial, run.PickPlaceConfig(), tmp_path)
    assert rec["success"] and rec["failure"] is None and rec["binned"] == 4
    assert rec["phases"] == ["done"] * 4
    for log in rec["phase_log"]:  # every arm went through every phase, in order
        labels = [lab for _, lab in log]
        assert labels == [ph.label for ph in trial.cycles[0].phases]
        assert [s for s, _ in log] == sorted(s for s, _ in log)
    arrays = rec["arrays"]
    assert arrays["trajectory"].shape == (rec["steps"] + 1, 4, 6)
    assert len(arrays["object_poses"]) == rec["steps"] + 1


def test_trials_are_reproducible_and_start_clear_and_high():
    # seed 0's trials 11 and 8 draw in under 2 s each (trials take 2-20 s: grasps and IK)
    a, b = run.make_trial(0, 11), run.make_trial(0, 11)
    assert np.array_equal(a.start, b.start) and a.placements == b.placements
    assert (kinematics.ee_pose(a.start, run.base_poses())[:, 2] > 0.2).all()
    assert not np.array_equal(a.start, run.make_trial(0, 8).start)


def _same(a, b) -> bool:
    """Equal values, arrays and dataclasses compared field by field."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(a, b)
    if isinstance(a, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if hasattr(a, "__dataclass_fields__"):
        return type(a) is type(b) and all(_same(getattr(a, f), getattr(b, f)) for f in a.__dataclass_fields__)
    return a == b


def test_the_planners_share_each_trials_draw(tmp_path, monkeypatch):
    fresh = run.make_trial(0, 11)
    first = run.shared_trial(0, 11, tmp_path)
    assert [p.name for p in tmp_path.iterdir()] == [f"{fresh.id}.pkl"]
    monkeypatch.setattr(run, "make_trial", lambda *a: pytest.fail("a kept trial was drawn again"))
    again = run.shared_trial(0, 11, tmp_path)
    for trial in (first, again):
        assert trial.id == fresh.id and _same(trial, fresh)
    assert again is not first  # its own copy: a trial's cycles change as it runs


def test_dgmap_plans_around_fixed_arms_and_never_repairs_them():
    from dgmap.experiments import benchmark, profiles
    from dgmap.world.env import World

    planner = benchmark.make_planner("dgmap", profiles.shipped_checkpoints(), "cpu")
    trial = run.make_trial(0, 1)
    world = World(run.trial_task(trial), run.PickPlaceConfig().world())
    seg = np.tile(np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.02]), (16, 1))  # turn the last wrist joint
    for _ in range(4):
        acts, steps, _ = planner.plan(world, fixed={2: seg})
        # its segment is its only candidate: no samples, no Repair, no zero plan (the waiting
        # rule, outside the planner, decides whether it waits)
        assert np.array_equal(acts[2], seg) and len(planner.last.candidates.actions[2]) == 1
        assert all(len(planner.last.candidates.actions[i]) > 2 for i in (0, 1, 3))
        world.rollout(np.swapaxes(acts[:, :steps], 0, 1))


def test_a_run_resumes_without_redoing_trials_and_names_bad_input(tmp_path):
    out = tmp_path / "run"
    cheap = run.PickPlaceConfig(seed=5)  # its trials 0 and 1 draw in 8 s (seed 0's: 16)
    res = run.run_pickplace("scripted", 1, out, progress=False, config=cheap)
    first = res.read_text()
    kept = out / "trials" / f"{json.loads(first)['trial']}.npz"
    written = kept.stat().st_mtime_ns
    res = run.run_pickplace("scripted", 2, out, progress=False, config=cheap)
    recs = [json.loads(line) for line in res.read_text().splitlines()]
    assert res.read_text().startswith(first) and sorted(r["k"] for r in recs) == [0, 1]
    assert kept.stat().st_mtime_ns == written                 # trial 0 was not run again
    assert (out / "trials" / f"{recs[1]['trial']}.npz").exists()
    # the scripted control bins all four objects of both draws (the paper's layout needs no
    # coordination); a trial's steps are those of its last arm to finish
    for r in recs:
        assert r["success"] and r["failure"] is None and r["binned"] == len(r["objects"]) == 4
        assert r["phases"] == ["done"] * 4 and r["steps"] == max(log[-1][0] for log in r["phase_log"])
    s = run.summarise(recs)
    assert (s["trials"], s["success"], s["objects_binned"]) == (2, 2, 8)
    assert s["mean_steps"] == (recs[0]["steps"] + recs[1]["steps"]) / 2
    with pytest.raises(run.PickPlaceError, match="unknown planner"):
        run.run_pickplace("telepathy", 1, tmp_path / "x", progress=False)
    with pytest.raises(run.PickPlaceError, match="other settings"):
        run.run_pickplace("scripted", 1, out, config=run.PickPlaceConfig(seed=0), progress=False)
    rrd = run.save_recording(out / "trials" / f"{recs[0]['trial']}.npz", tmp_path / "t.rrd")
    assert rrd.stat().st_size > 10_000


def test_what_the_kit_guarantees_is_asserted_not_recorded_as_a_failure(tmp_path):
    """make_trial draws only starts clear of collisions and exact grasp poses: a start in
    collision, or fingers that close above the object (arm 0's grasp move replaced by its
    pregrasp, 0.10 m higher), is a bug of the kit (InvariantError), not a trial's failure."""
    from dataclasses import replace

    trial = run.make_trial(0, 0)
    start = trial.start.copy()
    start[0] = [0.0, 0.4, 0.0, 0.0, 0.0, 0.0]      # arm 0's upper arm tilted below the floor
    with pytest.raises(run.InvariantError, match="start is in collision"):
        run.run_trial(run.ScriptedPlanner(), replace(trial, start=start), run.PickPlaceConfig(), tmp_path)
    phases = {p.label: p for p in trial.cycles[0].phases}
    phases["grasp"].q = phases["pregrasp"].q.copy()
    with pytest.raises(run.InvariantError, match="not between them"):
        run.run_trial(run.ScriptedPlanner(), trial, run.PickPlaceConfig(), tmp_path / "b")
    assert "start in collision" not in run.FAILURES and "missed grasp" not in run.FAILURES


def test_an_object_on_the_floor_is_not_in_the_tote_and_one_in_it_or_on_a_pile_in_it_is(tmp_path):
    """Scene.in_tote could not say no before: every test's objects ended in the tote. Objects on
    the floor where they were placed are out; one dropped into the tote is in, and so is one
    resting on it (a pile higher than the walls); one dropped beside the tote is out."""
    import pybullet as pb

    from dgmap.pickplace.scene import Placement, Scene

    places = [Placement("cube", (1.0, 0.0), 0.0), Placement("sugar_box", (0.0, -1.0), 0.0),
              Placement("potted_meat_can", (0.0, 1.0), 0.0), Placement("cube", (-1.0, 0.0), 0.0)]
    with Scene(run.base_poses(), places, tmp_path) as scene:
        scene.simulate(60)
        assert scene.in_tote_all() == set() and not any(scene.in_tote(k) for k in range(4))
        for k, xyz in ((1, (0.1, 0.1, 0.2)), (2, (0.1, 0.1, 0.45)), (3, (0.0, 0.55, 0.3))):
            pb.resetBasePositionAndOrientation(scene.objects[k], xyz, [0, 0, 0, 1],
                                               physicsClientId=scene.client)
            scene.simulate(240)
        bottom = pb.getAABB(scene.objects[2], physicsClientId=scene.client)[0][2]
        assert bottom > assets.TOTE_SIZE[2]              # the can lies on the box, above the walls
        assert scene.in_tote_all() == {1, 2} and not scene.in_tote(0) and not scene.in_tote(3)


def test_the_staggered_scene_needs_coordination_and_the_paper_scene_does_not(tmp_path):
    """The layout of Table 4's second variant: the scripted control (straight joint moves, blind
    to the other arms) collides there, two arms of one side during their approach (a planner
    phase), while the same draw in the paper's layout bins everything; and all four arms at
    their grasp poses at once are clear (a planner can solve it by waiting)."""
    from dgmap.world import collision

    paper = run.make_trial(0, 3)
    staggered = run.make_trial(0, 3, scene="staggered")
    assert staggered.id != paper.id and [p.name for p in staggered.placements] == [p.name for p in paper.placements]
    rec = run.run_trial(run.ScriptedPlanner(), staggered, run.PickPlaceConfig(scene="staggered"), tmp_path)
    assert rec["failure"] == "collision" and rec["collision"]["kind"] == "arm"
    pair = {rec["collision"]["i"], rec["collision"]["j"]}
    assert pair in ({0, 2}, {1, 3})                      # the two arms of one side
    assert any(rec["phases"][i] == "approach" for i in pair)
    grasps = np.stack([{p.label: p for p in c.phases}["grasp"].q for c in staggered.cycles])
    assert collision.first_collision(collision.arm_segments(grasps, run.base_poses())[:, None]) is None
    assert run.run_trial(run.ScriptedPlanner(), paper, run.PickPlaceConfig(), tmp_path / "p")["success"]
    with pytest.raises(run.PickPlaceError, match="unknown scene 'diagonal'"):
        run.PickPlaceConfig(scene="diagonal")


def test_a_grasp_is_attached_only_with_the_object_between_the_fingers(tmp_path):
    """Scene.between_fingers: the grasp point (on the tool axis between the fingertips) inside
    the object; the same gripper 5 cm to the side, or 3 cm above the object's top, is refused."""
    from dgmap.pickplace.scene import Placement, Scene

    place = Placement("sugar_box", (1.0, 0.0), 0.0)
    with Scene(run.base_poses(), [place, Placement("cube", (0.0, -1.0), 0.0),
                                  Placement("cube", (0.0, 1.0), 0.0), Placement("cube", (-1.0, 0.0), 0.0)],
               tmp_path) as scene:
        top = place.spec.height
        down = [1.0, 0.0, 0.0, 0.0]                      # tool z pointing down
        import pybullet as pb

        def put(x, y, grasp_z):
            pb.resetBasePositionAndOrientation(scene.grippers[0], [x, y, grasp_z + assets.GRASP_FROM_FLANGE],
                                               down, physicsClientId=scene.client)

        put(1.0, 0.0, top - 0.01)
        assert scene.between_fingers(0, 0)
        put(1.05, 0.0, top - 0.01)
        assert not scene.between_fingers(0, 0)
        put(1.0, 0.0, top + 0.03)
        assert not scene.between_fingers(0, 0)


def test_on_the_staggered_layout_the_scripted_control_waits_under_the_rule_and_passes(tmp_path):
    """scripted-waits, the control that only waits: the same straight moves as the scripted
    control, every arm under the waiting rule; on the draw where the blind one collides (its
    arms 0 and 2 at step 8) it holds arms and bins all four objects."""
    trial = run.make_trial(0, 3, scene="staggered")
    config = run.PickPlaceConfig(scene="staggered")
    blind = run.run_trial(run.ScriptedPlanner(), trial, config, tmp_path)
    assert blind["failure"] == "collision" and sum(blind["held_steps"]) == 0
    waits = run.run_trial(run.ScriptedPlanner(waits=True), run.make_trial(0, 3, scene="staggered"),
                          config, tmp_path / "w")
    assert waits["success"] and waits["binned"] == 4 and min(waits["held_steps"][2:]) > 0
    for arm, (step, other, mine, theirs) in waits["last_waits"].items():
        assert int(arm) != other and 0 <= step <= waits["steps"] and mine and theirs


def test_every_arms_target_in_the_search_is_its_current_phases(tmp_path):
    """Before every planner call each arm's goal (and so its cost and its goal-layout
    observation) is its current phase's end: a scripted arm's the end of its scripted move, not
    the approach it last planned to."""
    seen = []

    class Spy(run.ScriptedPlanner):
        def plan(self, world, fixed=None):
            seen.append([(c.phase.kind, np.array_equal(world.goal_config[c.arm], c.target_q),
                          np.allclose(world.targets[c.arm], kinematics.ee_pose(c.target_q, world.base_poses[c.arm])))
                         for c in trial.cycles])
            return super().plan(world, fixed)

    trial = run.make_trial(0, 0)
    assert run.run_trial(Spy(), trial, run.PickPlaceConfig(), tmp_path)["success"]
    kinds = {kind for call in seen for kind, _, _ in call}
    assert {"plan", "move", "grip"} <= kinds
    assert all(goal and target for call in seen for _, goal, target in call)


def test_three_objects_per_arm_run_three_cycles_each_and_bin_twelve(tmp_path):
    trial = run.make_trial(0, 1, objects_per_arm=3)
    assert trial.id == "pickplace-k3-s0-00001" and len(trial.placements) == 12
    rows = run.object_places("paper", 3)
    assert [p.xy for p in trial.placements] == [xy for row in rows for xy in row]
    # one object per arm draws the paper table's trial exactly
    assert [p.name for p in run.make_trial(0, 1).placements] == [p.name for p in run.make_trial(0, 1, objects_per_arm=1).placements]
    rec = run.run_trial(run.ScriptedPlanner(waits=True), trial, run.PickPlaceConfig(objects_per_arm=3), tmp_path)
    assert rec["success"] and rec["binned"] == 12 and rec["objects_per_arm"] == 3
    for log in rec["phase_log"]:
        labels = [lab for _, lab in log]
        assert labels.count("approach") == 3 and labels.count("open") == 3 and labels[-1] == "done"
    assert rec["physics_steps"] == 12 * rec["steps"]
    with pytest.raises(run.PickPlaceError, match="objects_per_arm"):
        run.PickPlaceConfig(objects_per_arm=0)


def test_an_object_knocked_by_a_dropped_one_ends_the_trial_as_knocked(tmp_path):
    """An object no arm has picked yet that moves is knocked: here a bleach bottle standing in
    the tote beside arm 0's dump point, hit by the can arm 0 drops."""
    from dataclasses import replace

    from dgmap.pickplace.scene import Placement

    trial = run.make_trial(0, 0)
    extra = replace(trial, placements=trial.placements + [Placement("bleach_cleanser", (0.26, 0.2), 0.0)])
    rec = run.run_trial(run.ScriptedPlanner(waits=True), extra, run.PickPlaceConfig(), tmp_path)
    assert rec["failure"] == "knocked" and rec["knocked"] == 4 and not rec["success"]
    assert rec["phases"][0] == "open"                    # right after arm 0 let go


def test_a_deadlock_ends_as_no_progress_and_says_who_waits_for_whom(tmp_path):
    """Straight moves that block each other (the scripted-waits control, three objects per arm
    on the staggered layout, draw 0): the trial ends once no arm's phase has advanced for
    no_progress_steps, with the two arms waiting for each other named."""
    config = run.PickPlaceConfig(scene="staggered", objects_per_arm=3, no_progress_steps=100)
    rec = run.run_trial(run.ScriptedPlanner(waits=True), run.make_trial(0, 0, scene="staggered", objects_per_arm=3),
                        config, tmp_path)
    assert rec["failure"] == "no progress"
    assert rec["steps"] - rec["last_progress"]["step"] == 100
    waits = {int(a): w for a, w in rec["last_waits"].items() if w[0] >= rec["steps"] - 16}
    assert any(waits.get(j, [None, None])[1] == i for i, (_, j, _, _) in waits.items())  # a pair


def test_the_cli_runs_the_control_that_only_waits_with_three_objects_for_a_seed_of_ones_own(tmp_path, capsys):
    from dgmap import cli

    out = tmp_path / "mine"
    assert cli.main(["pickplace", "--planner", "scripted-waits", "--scene", "staggered",
                     "--objects-per-arm", "3", "--trials", "1", "--seed", "5", "--out", str(out),
                     "--quiet"]) == 0
    rec = json.loads((out / "results.jsonl").read_text())
    assert rec["trial"] == "pickplace-staggered-k3-s5-00000" and len(rec["objects"]) == 12
    printed = capsys.readouterr().out
    assert f"{int(rec['success'])}/1 trials binned every object" in printed and "no progress" in printed


def test_mutual_waits_names_only_arms_waiting_for_each_other_at_the_end():
    rec = {"steps": 600, "last_waits": {"0": [590, 2, "approach", "approach"],
                                        "2": [590, 0, "approach", "approach"],
                                        "1": [595, 3, "lift", "home"], "3": [100, 1, "home", "lift"]}}
    assert run.mutual_waits(rec) == [(0, 2, "approach", "approach")]   # 3's wait is long over
    assert run.mutual_waits({"steps": 600, "last_waits": {"1": [599, 3, "a", "b"]}}) == []
