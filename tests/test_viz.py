"""Rerun logging: exact capsule placement, a saved recording read back, bad input."""

import numpy as np
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from dgmap.world import collision, kinematics, tasks, ur5
from dgmap.viz import recording


def _ends_from_transforms(trans, quats, lengths):
    """End points (..., 2, 3) that Rerun draws: a = translation, b = a + R(q) (0, 0, length)."""
    z = np.zeros((*lengths.shape, 3))
    z[..., 2] = lengths
    b = trans + np.einsum("...ij,...j->...i", kinematics.quat_to_matrix(quats), z)
    return np.stack([trans, b], -2)


def test_capsule_transforms_reproduce_end_points(rng):
    segs = rng.uniform(-1, 1, (4, 50, 2, 3))
    a = np.array([0.3, -0.2, 0.5])
    special = [(0, 0, -0.7), (0, 0, 0.4), (1e-9, 0, -0.2), (0, -1e-12, 1.0), (0.3, 0.1, 0.0)]
    segs[0, : len(special), 0] = a
    segs[0, : len(special), 1] = a + np.array(special)
    trans, quats, lengths = recording.capsule_transforms(segs)
    assert trans.shape == (4, 50, 3) and quats.shape == (4, 50, 4) and lengths.shape == (4, 50)
    np.testing.assert_allclose(np.linalg.norm(quats, axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(_ends_from_transforms(trans, quats, lengths), segs, atol=1e-9)


def test_capsule_transforms_on_arm_segments_and_zero_length(rng):
    q = ur5.HOME + rng.uniform(-2, 2, (20, 6))
    segs = collision.arm_segments(q, kinematics.IDENTITY_POSE)
    ends = _ends_from_transforms(*recording.capsule_transforms(segs))
    np.testing.assert_allclose(ends, segs, atol=1e-9)
    trans, quats, lengths = recording.capsule_transforms(np.ones((1, 2, 3)))
    assert lengths[0] == 0 and np.allclose(quats[0], [0, 0, 0, 1])
    with pytest.raises(ValueError, match=r"\(\.\.\., C, 2, 3\)"):
        recording.capsule_transforms(np.ones((3, 3)))


@pytest.fixture(scope="module")
def episode():
    task = next(tasks.generate_tasks(2, "hard", 1, seed=0))
    s = np.linspace(0.0, 1.0, 10)[:, None, None]
    return task, (1 - s) * task.start_config + s * task.goal_config


def test_save_episode_writes_a_readable_recording(tmp_path, episode):
    task, traj = episode
    candidates = {"candidates": np.random.default_rng(0).uniform(-1, 1, (3, 7, 3))}
    path = recording.save_episode(tmp_path / "sub" / "ep.rrd", task, traj, extra_paths=candidates)
    assert path == tmp_path / "sub" / "ep.rrd" and path.stat().st_size > 0
    assert path.read_bytes()[:4] == b"RRF2"  # Rerun's RRD stream header (0.2x+)
    chunks = RrdReader(path).stream().to_chunks()
    timed = {c.entity_path for c in chunks if not c.is_static and "step" in c.timeline_names}
    static = {c.entity_path for c in chunks if c.is_static}
    for i in range(task.n_arms):
        assert f"/world/arm{i}/capsules" in timed and f"/world/arm{i}/ee_path" in timed
    assert {"/world/targets", "/world/targets/axes", "/world/candidates"} <= static
    rows = sum(c.num_rows for c in chunks if c.entity_path == "/world/arm0/capsules")
    assert rows == len(traj)


def test_log_markers_and_prefix(tmp_path, episode):
    task, traj = episode
    rec = rr.RecordingStream("dgmap-test")
    rec.save(tmp_path / "m.rrd")
    recording.log_episode(rec, task, traj[:3], prefix="ep7", step_offset=100, color_by_arm=False)
    recording.log_markers(rec, "ep7/conflicts", np.zeros((2, 3)), step=101)
    recording.log_markers(rec, "ep7/static_marks", np.ones((1, 3)))
    with pytest.raises(ValueError, match=r"\(K, 3\)"):
        recording.log_markers(rec, "ep7/bad", np.zeros((2, 2)))
    rec.disconnect()
    chunks = RrdReader(tmp_path / "m.rrd").stream().to_chunks()
    by_path = {c.entity_path: c for c in chunks}
    assert "/ep7/arm1/capsules" in by_path and "/ep7/conflicts" in by_path
    assert by_path["/ep7/static_marks"].is_static and not by_path["/ep7/conflicts"].is_static


def test_wrong_arm_count_raises_naming_the_shapes(tmp_path, episode):
    task, traj = episode
    bad = np.concatenate([traj, traj[:, :1]], axis=1)  # (10, 3, 6) for a 2-arm task
    with pytest.raises(ValueError, match=r"\(T, 2, 6\).*\(10, 3, 6\)"):
        recording.save_episode(tmp_path / "bad.rrd", task, bad)
    with pytest.raises(ValueError, match=r"\(10, 6\)"):
        recording.save_episode(tmp_path / "bad2.rrd", task, traj[:, 0])
    assert not list(tmp_path.iterdir())  # no partial file left behind


# --- The search tree figure (notebook 03), on a hand-built tree -------------------------------

def _hand_tree():
    """root (collides 0x1 at 9) -> 6 rebranch children of arm 0 (all collide) and 3 repair
    children of arm 1; repair child #8 is expanded once more and its rebranch child #10 is free.
    Child #7 (repair) is free but dearer than #10."""
    from dgmap.planner.search import TreeNode
    from dgmap.world.collision import Collision

    c01 = Collision(9, 0, 1, "arm")
    tree = [TreeNode(-1, (0, 0, 0), 10.7, c01, "root")]
    tree += [TreeNode(0, (m, 0, 0), 10.8 + 0.01 * m, c01, "rebranch") for m in range(1, 7)]
    tree += [TreeNode(0, (0, 11, 0), 1.5, None, "repair"),
             TreeNode(0, (0, 12, 0), 10.6, Collision(4, 1, 2, "arm"), "repair"),
             TreeNode(0, (0, 13, 0), 10.9, Collision(3, 1, 1, "self"), "repair"),
             TreeNode(8, (0, 12, 5), 0.9, None, "rebranch")]
    return tree


def _gids(fig, start):
    return {a.get_gid() for ax in fig.axes for a in ax.lines if (a.get_gid() or "").startswith(start)}


def test_tree_solution_follows_the_searchs_rule_and_the_path_leads_back_to_the_root():
    from dgmap.viz import plots

    tree = _hand_tree()
    assert plots.tree_solution(tree) == 10                  # the cheapest collision-free node
    assert plots.tree_solution(tree, (0, 11, 0)) == 7       # the node of a given plan
    assert plots.tree_path(tree, 10) == [0, 8, 10]
    no_free = [n for n in tree if n.hit is not None]       # best effort: the latest first collision
    assert plots.tree_solution(no_free) == 0
    assert plots.changed_arm(tree, 10) == 2 and plots.changed_arm(tree, 0) is None
    assert plots.successors(tree, 0, ego=1) == {"rebranch": [], "repair": [7, 8, 9]}
    with pytest.raises(ValueError, match=r"\(9, 9, 9\)"):
        plots.tree_solution(tree, (9, 9, 9))


def test_plot_search_tree_colours_edges_by_kind_highlights_the_path_and_sums_up_leaves():
    import matplotlib.pyplot as plt

    from dgmap.viz import plots

    tree = _hand_tree()
    fig = plots.plot_search_tree(tree, max_children=1)
    assert isinstance(fig, plt.Figure)
    edges = _gids(fig, "edge ")
    # Per kind the cheapest leaf of the root (#1, #7), the inner node #8 and its child #10; the
    # other leaves (rebranch #2-#6, repair #9) summed up, one line per kind.
    assert edges == {"edge 0->1 rebranch", "edge 0->7 repair", "edge 0->8 repair",
                     "edge 8->10 rebranch"}
    assert _gids(fig, "summary ") == {"summary 0 rebranch", "summary 0 repair"}
    assert _gids(fig, "solution ") == {"solution 0->8", "solution 8->10"}
    colours = {a.get_gid(): a.get_color() for ax in fig.axes for a in ax.lines}
    assert colours["edge 0->1 rebranch"] == plots.KIND_COLOURS["rebranch"]
    assert colours["edge 0->8 repair"] == plots.KIND_COLOURS["repair"]
    texts = " ".join(t.get_text() for ax in fig.axes for t in ax.texts)
    assert "+5 more rebranch" in texts and "+1 more repair" in texts
    assert "#10 arm 2→5 g=0.90 free" in texts
    assert "#8 arm 1→12 g=10.60 arm 1 × arm 2 at" in texts     # colliding: its conflict named
    plt.close(fig)


def test_plot_search_tree_rejects_a_tree_that_is_not_one():
    from dgmap.planner.search import TreeNode
    from dgmap.viz import plots

    with pytest.raises(ValueError, match="at least the root"):
        plots.plot_search_tree([])
    orphan = [TreeNode(-1, (0,), 1.0, None, "root"), TreeNode(5, (1,), 1.0, None, "rebranch")]
    with pytest.raises(ValueError, match="node 1 has parent 5"):
        plots.plot_search_tree(orphan)


def test_contact_points_lie_on_both_arms_at_the_checkers_distance(rng):
    """The star that notebook 03 draws where two arms touch: the sampled closest points of their
    capsules, at the exact kernel's surface distance (to the sampling's few millimetres)."""
    from dgmap.viz import plots

    base_a = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    for gap_x in (0.45, 0.9, 1.6):                       # overlapping, near, far apart
        base_b = np.array([-gap_x, 0.1, 0.0, 0.0, 0.0, 1.0, 0.0])
        q_a, q_b = ur5.HOME + rng.uniform(-0.5, 0.5, (2, 6))
        pa, pb, gap = plots.contact_points(q_a, base_a, q_b, base_b)
        exact = collision.arm_distance(collision.arm_segments(q_a, base_a),
                                       collision.arm_segments(q_b, base_b))
        assert gap == pytest.approx(exact, abs=5e-3)
        assert np.linalg.norm(pb - pa) == pytest.approx(abs(gap), abs=1e-9)


def test_a_rendered_frame_shows_each_arm_in_its_colour_and_moves_with_it():
    """The mesh world through TinyRenderer: the STL meshes carry zero normals (PyBullet shades
    them black whatever their colour), so the renderer's own bodies must come out in the arms'
    colours; a configuration change moves pixels; a wrong shape is refused by name."""
    from dgmap.viz import plots, render

    bases = np.array([[0, 0, 0, 0, 0, 0, 1], [0.9, 0, 0, 0, 0, 1, 0]], dtype=float)
    q = np.tile(ur5.HOME, (2, 1))
    with render.Renderer(bases, kinematics.ee_pose(q, bases), width=160, height=120) as view:
        a = view.frame(q)
        b = view.frame(q + [[0.8, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 0]])
        with pytest.raises(ValueError, match=r"\(2, 6\)"):
            view.frame(q[:1])
    assert a.shape == (120, 160, 3) and a.dtype == np.uint8
    for i in range(2):
        colour = plots.arm_colour(i) * 255
        # lit surfaces of arm i: pixels near its colour's hue (brighter or darker by shading)
        rgb = a.reshape(-1, 3).astype(float)
        cos = rgb @ colour / (np.linalg.norm(rgb, axis=1) * np.linalg.norm(colour) + 1e-9)
        assert (cos > 0.995).sum() > 100, i
    dark = (a.reshape(-1, 3).max(1) < 40).sum()
    assert dark < 0.02 * a.shape[0] * a.shape[1]     # not the black meshes of the STL normals
    assert (np.abs(a.astype(int) - b).sum(-1) > 30).sum() > 50


def test_plan_states_are_the_candidates_states_where_a_conflict_touches():
    from types import SimpleNamespace

    from dgmap.viz import render

    states = [np.arange(2 * 4 * 6, dtype=float).reshape(2, 4, 6) + 100 * i for i in range(3)]
    cands = SimpleNamespace(states=states, horizon=4)
    got = render.plan_states(cands, (1, 0, 1), 2)
    assert np.array_equal(got, np.stack([states[0][1, 2], states[1][0, 2], states[2][1, 2]]))
    assert np.array_equal(render.plan_states(cands, (0, 0, 0), 9)[0], states[0][0, 3])


def test_a_recording_holds_the_real_arms_the_numbers_over_time_and_a_blueprint(tmp_path, episode):
    from dgmap.planner import CallRecord

    task, traj = episode
    calls = [CallRecord(0, 0.05, 5, False, "nodes", sample_seconds=0.02, expanded=3, repairs=1,
                        root_conflict=True), CallRecord(5, 0.01, 5, True, "solution", expanded=1)]
    path = recording.save_episode(tmp_path / "ep.rrd", task, traj, calls=calls, outcome="success after 9 steps")
    reader = RrdReader(path)
    chunks = reader.stream().to_chunks()
    static = {c.entity_path for c in chunks if c.is_static}
    timed = {c.entity_path for c in chunks if not c.is_static and "step" in c.timeline_names}
    for i in range(task.n_arms):
        for name in recording.MESH_LINKS:          # a mesh per link, placed at every step
            assert f"/world/arm{i}/links/{name}" in static and f"/world/arm{i}/links/{name}" in timed
    rows = lambda p: sum(c.num_rows for c in chunks if c.entity_path == p and not c.is_static)  # noqa: E731
    assert rows("/world/arm1/links/wrist_3_link") == len(traj)
    assert rows("/metrics/clearance") == len(traj) and rows("/metrics/target_error/position/arm1") == len(traj)
    assert rows("/metrics/latency/total") == 2 and rows("/metrics/search/root_conflict") == 2
    assert {"/metrics/latency/sample", "/metrics/search/expanded", "/log/outcome", "/log/clearance"} <= timed
    blueprint = {c.entity_path for c in reader.stream(store=reader.blueprints()[0]).to_chunks()}
    assert "/viewport" in blueprint and any(p.endswith("/world/arm0/capsules/visualizers") for p in blueprint)


def test_the_recordings_links_put_ee_link_where_the_kits_kinematics_do(episode):
    task, traj = episode
    frames = recording.link_transforms(traj[:, 1], task.base_poses[1])      # ur_description's chain
    ee = kinematics.ee_pose(traj[:, 1], task.base_poses[1])                  # the kit's DH chain
    np.testing.assert_allclose(frames[:, -1, :3, 3], ee[:, :3], atol=1e-6)
    np.testing.assert_allclose(frames[:, -1, :3, :3], kinematics.quat_to_matrix(ee[:, 3:]), atol=1e-6)
    moved = recording.link_transforms(traj[:, 1] + [0.3, 0, 0, 0, 0, 0], task.base_poses[1])
    assert np.abs(moved[:, -1, :3, 3] - ee[:, :3]).max() > 0.05             # the check can fail
