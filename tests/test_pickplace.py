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
        assert np.array_equal(acts[2], seg) or not acts[2].any()  # its segment, or held
        # its segment is its only candidate: no samples, no Repair (a zero plan only if held)
        assert len(planner.last.candidates.actions[2]) <= 2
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


def test_a_trial_that_starts_in_collision_fails_as_such_without_planning(tmp_path):
    from dataclasses import replace

    trial = run.make_trial(0, 0)
    start = trial.start.copy()
    start[0] = [0.0, 0.4, 0.0, 0.0, 0.0, 0.0]      # arm 0's upper arm tilted below the floor
    bad = replace(trial, start=start)
    rec = run.run_trial(run.ScriptedPlanner(), bad, run.PickPlaceConfig(), tmp_path)
    assert rec["failure"] == "start in collision" and not rec["success"]
    assert rec["steps"] == 0 and rec["calls"] == 0 and rec["collision"] is not None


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
