"""The fast capsule checker against PyBullet, and the planner's two entry points."""

import numpy as np
import pytest
from conftest import random_base_poses, random_poses

from dgmap.world import collision, kinematics, sim, tasks, ur5
from dgmap.planner.conflicts import find_first_collision
from dgmap.world.env import World, WorldConfig


def _pair_scene(rng, n_states):
    """Two arms 0.45-0.9 m apart in random configurations: about half in or near contact."""
    bases = np.array([[0, 0, 0, 0, 0, 0, 1.0], [0.0, 0, 0, 0, 0, 0, 1.0]])
    dist, heading, yaw = rng.uniform(0.45, 0.9), rng.uniform(0, 2 * np.pi), rng.uniform(0, 2 * np.pi)
    bases[1, :2] = dist * np.cos(heading), dist * np.sin(heading)
    bases[1, 5:] = np.sin(yaw / 2), np.cos(yaw / 2)
    q = ur5.HOME + rng.uniform(-1.2, 1.2, (n_states, 2, 6))
    return bases, q


@pytest.mark.parametrize("margin", [0.0, 0.02])
def test_fast_verdicts_equal_pybullet_closest_points_on_10000_configurations(rng, margin):
    verdicts_fast, verdicts_ref, near_margin, disagree_far = [], [], [], 0
    per_scene = 500
    for _ in range(10_000 // per_scene):
        bases, qs = _pair_scene(rng, per_scene)
        segs = collision.arm_segments(qs, bases)
        with sim.PyBulletChecker(bases) as checker:
            for q, seg in zip(qs, segs):
                self_d, ground_d, arm_d = collision.state_distances(seg)
                d_fast = min(self_d.min(), ground_d.min(), arm_d[0, 1])
                fast = d_fast < margin
                ref = checker.in_collision(q, margin)
                assert fast == (collision.first_collision(seg[:, None], margin) is not None)
                verdicts_fast.append(fast)
                verdicts_ref.append(ref)
                # (the floor is left out: link 2's shoulder housing is always 21-26 mm above it)
                near_margin.append(min(self_d.min(), arm_d[0, 1]) < margin + 0.02)
                if fast != ref and abs(d_fast - margin) > 1e-4:
                    disagree_far += 1
    fast, ref = np.array(verdicts_fast), np.array(verdicts_ref)
    assert len(fast) == 10_000
    assert 0.2 < np.mean(near_margin) < 0.85  # a good share in or near contact
    assert 0.3 < fast.mean() < 0.85  # (0.79 at margin 0.02 with the end-effector box)
    assert disagree_far == 0
    assert (fast != ref).sum() <= 5  # any disagreement lies within 1e-4 m of the margin


def test_fast_distances_equal_pybullet_distances(rng):
    bases, qs = _pair_scene(rng, 300)
    with sim.PyBulletChecker(bases) as checker:
        for q in qs:
            ref = checker.distances(q, horizon=5.0)
            ours = collision.state_distances(collision.arm_segments(q, bases))
            for a, b in zip(ours, ref):
                np.testing.assert_allclose(a, b, atol=1e-6)


def test_segment_distance_matches_dense_sampling(rng):
    for _ in range(300):
        p1, q1, p2, q2 = rng.normal(size=(4, 3))
        if rng.uniform() < 0.2:
            q2 = p2 + (q1 - p1) * rng.uniform(0.5, 2)  # parallel segments
        s = np.linspace(0, 1, 400)
        a = p1 + s[:, None] * (q1 - p1)
        b = p2 + s[:, None] * (q2 - p2)
        brute = np.linalg.norm(a[:, None] - b[None], axis=-1).min()
        d = collision.segment_distance(p1, q1, p2, q2)
        assert d <= brute + 1e-12
        assert brute - d < 5e-3


def _crossing_plans():
    """Four arms in a row; arms 2 and 3 (1.4 m apart, facing each other) both lean forwards at
    step 5 and touch; either alone leaning would miss the other by 0.05 m."""
    bases = np.array([[x, 0, 0, 0, 0, 1.0, 0.0] for x in (0.0, 3.0, 6.0, 7.4)])  # reaching +x
    bases[3, 5:] = [0.0, 1.0]  # arm 3 (base_link at yaw 0, reaching -x) faces arm 2
    horizon = 8
    q = np.broadcast_to(ur5.HOME, (4, horizon, 6)).copy()
    reach = np.array(ur5.HOME)
    reach[1], reach[2] = -0.3, 0.2  # lean forwards, arm stretched out, the EE box over the floor
    for t in range(5, horizon):
        q[2, t] = reach
        q[3, t] = reach
    return bases, q


def test_first_collision_checks_all_pairs_and_returns_the_earliest():
    bases, q = _crossing_plans()
    segs = collision.arm_segments(q, bases[:, None])
    hit = collision.first_collision(segs)
    assert hit == collision.Collision(5, 2, 3, "arm")  # found beyond the pair (0, 1)
    assert collision.first_collision(segs[:2]) is None
    assert collision.first_collision(segs[:, :5]) is None


def test_first_collision_reports_self_and_ground_contacts():
    q = np.array(ur5.HOME)
    q[1] = 0.4  # shoulder tipped forward and down: the upper arm goes below the floor
    segs = collision.arm_segments(np.stack([ur5.HOME, q])[None], kinematics.IDENTITY_POSE)
    hit = collision.first_collision(segs)
    assert hit == collision.Collision(1, 0, -1, "ground")
    folded = np.array(ur5.HOME)
    folded[2] = np.pi  # elbow folded back onto the upper arm and base
    folded[1] = -np.pi / 2 + 0.3
    hit = collision.first_collision(collision.arm_segments(folded[None, None], kinematics.IDENTITY_POSE))
    assert hit is not None and hit.kind in ("self", "ground")


def _dense_first_hit(qi, base_i, qj, base_j, per_motion=40):
    """Reference: first motion (T+1 states each) whose densely sampled states collide, and the
    smallest arm distance seen on the way up to it."""
    closest = np.inf
    for t in range(len(qi) - 1):
        s = np.linspace(0, 1, per_motion + 1)[:, None]
        si = collision.arm_segments(qi[t] + s * (qi[t + 1] - qi[t]), base_i)
        sj = collision.arm_segments(qj[t] + s * (qj[t + 1] - qj[t]), base_j)
        d = min(collision.arm_distance(a, b) for a, b in zip(si, sj))
        closest = min(closest, d)
        if d < 0:
            return t, closest
    return collision.NO_HIT, closest


def test_pair_table_finds_every_contact_that_dense_sampling_finds(rng):
    """Sound (no contact between states is missed) and tight (a reported motion that dense
    sampling finds free comes within a millimetre)."""
    bases = np.array([[0, 0, 0, 0, 0, 0, 1.0], [-1.05, 0, 0, 0, 0, 1.0, 0.0]])  # face to face
    plans = ur5.HOME + np.cumsum(rng.uniform(-0.12, 0.12, (2, 6, 13, 6)), axis=2)
    table = collision.pair_table(plans[0], bases[0], plans[1], bases[1])
    for bi in range(6):
        for bj in range(6):
            dense, closest = _dense_first_hit(plans[0, bi], bases[0], plans[1, bj], bases[1])
            if dense != collision.NO_HIT:
                assert table[bi, bj] != collision.NO_HIT and table[bi, bj] <= dense
            if table[bi, bj] != collision.NO_HIT and (dense == collision.NO_HIT or table[bi, bj] < dense):
                _, closest = _dense_first_hit(plans[0, bi, :table[bi, bj] + 2], bases[0],
                                              plans[1, bj, :table[bi, bj] + 2], bases[1], 400)
                assert closest < 1e-3
    assert (table != collision.NO_HIT).any() and (table == collision.NO_HIT).any()


def test_a_step_whose_end_states_are_free_but_whose_motion_passes_through_another_arm_is_caught():
    bases = np.array([[0, 0, 0, 0, 0, 0, 1.0], [-0.9, 0, 0, 0, 0, 1.0, 0.0]])
    q0 = np.array([[-3.821, -2.182, 2.346, -1.072, -1.289, 0.492],
                   [-3.016, -1.32, 1.493, -0.874, -2.019, 0.869]])
    q1 = q0.copy()
    q1[1, 0] -= 0.35  # arm 1's shoulder pan sweeps its forearm through arm 0
    path = np.stack([q0, q1], 1)                                     # (2 arms, 2 states, 6)
    assert collision.first_collision(collision.arm_segments(path, bases[:, None])) is None
    s = np.linspace(0, 1, 41)[:, None, None]
    on_the_way = collision.arm_segments(q0 + s * (q1 - q0), bases)  # (41, 2, C, 2, 3)
    assert min(collision.arm_distance(a, b) for a, b in on_the_way) < 0
    assert collision.first_motion_collision(path, bases) == collision.Collision(0, 0, 1, "arm")
    assert collision.pair_table(path[0][None], bases[0], path[1][None], bases[1])[0, 0] == 0
    checker = collision.PairwiseChecker(q0, bases, horizon=1)
    checker.add_plans(0, q0[0][None, None])
    checker.add_plans(1, q1[1][None, None])
    assert find_first_collision(checker, (0, 0)) == collision.Collision(0, 0, 1, "arm")
    # The world executes the same motion as one step (with its 0.02 rad clip lifted).
    task = tasks.Task("sweep", bases, q0, q1, kinematics.ee_pose(q1, bases), 0.5)
    with World(task, WorldConfig(max_joint_step=0.35)) as world:
        assert world.step(q1 - q0).collision == collision.Collision(0, 0, 1, "arm")


def test_first_motion_collision_sees_self_and_floor_contacts_on_the_way():
    base = kinematics.IDENTITY_POSE[None]
    down = np.array(ur5.HOME)
    down[1] = 0.0  # upper arm level: the wrist points at the floor
    free = np.array(ur5.HOME)
    path = np.stack([free, free + 0.5 * (down - free), free])[None]  # out and back
    hit = collision.first_motion_collision(path, base)
    states_hit = collision.first_collision(collision.arm_segments(path, base[:, None]))
    assert hit is not None and hit.kind in ("ground", "self") and hit.step <= 1
    assert states_hit is None or hit.step <= states_hit.step


@pytest.mark.parametrize("margin", [0.0, 0.02])
def test_checker_solo_answers_as_the_one_arm_motion_check_on_plans_that_hit_and_miss(rng, margin):
    """The checker's own self/floor test (each state's sums once) gives the motion and kind of
    first_motion_collision on that arm alone, for every plan."""
    base = kinematics.IDENTITY_POSE
    start = np.array(ur5.HOME)
    steps = rng.uniform(-0.03, 0.03, (300, 16, 6))  # small steps: a test off by a little shows
    steps[:100, :, 1] += rng.uniform(0.02, 0.1, (100, 1))  # the shoulder lowers: floor
    steps[100:200, :, 3] += rng.uniform(0.05, 0.2, (100, 1))  # the wrist folds onto the forearm: self
    plans = start + np.cumsum(steps, axis=1)
    checker = collision.PairwiseChecker(start[None], base[None], horizon=16, margin=margin)
    checker.add_plans(0, plans)
    kinds = set()
    for b in range(len(plans)):
        path = np.concatenate([start[None], plans[b]])[None]
        want = collision.first_motion_collision(path, base[None], margin=margin)
        got = checker.solo(0, b)
        assert got == want, b
        kinds.add(None if want is None else want.kind)
    assert kinds >= {None, "self", "ground"}  # all three answers were asked for


def _facing_plans(rng, margin, step, noise):
    """Two arms at home 3.5 cm apart, face to face, 12 plans each of 16 steps of at most
    ``step`` per joint (a random heading plus noise), in a fresh checker."""
    bases = np.array([[0, 0, 0, 0, 0, 0, 1.0], [-0.95, 0, 0, 0, 0, 1.0, 0.0]])
    start = np.stack([ur5.HOME, ur5.HOME])
    heading = rng.uniform(-1, 1, (2, 12, 1, 6))
    steps = np.clip(step * heading + rng.normal(0, noise, (2, 12, 16, 6)), -step, step)
    plans = start[:, None, None] + np.cumsum(steps, axis=2)
    checker = collision.PairwiseChecker(start, bases, horizon=16, margin=margin)
    for i in range(2):
        checker.add_plans(i, plans[i])
    return bases, start, plans, checker


@pytest.mark.parametrize("margin", [0.0, 0.02])
def test_checker_tables_answer_as_the_all_arms_motion_check_on_close_motions(rng, margin):
    """The tables' own bisection (each point's kinematics and capsule pairs computed once) gives
    the motion of first_motion_collision (the plain bisection) on every plan pair of two arms
    that start 3.5 cm apart and move at the world's step: contacts, near misses, clear pairs."""
    bases, start, plans, checker = _facing_plans(rng, margin, step=0.02, noise=0.005)
    table = checker.table(0, 1)
    near_misses = 0
    for bi, bj in np.ndindex(table.shape):
        path = np.stack([np.concatenate([start[i][None], plans[i, b]])
                         for i, b in ((0, bi), (1, bj))])
        want = collision.first_motion_collision(path, bases, margin)
        assert want is None or want.kind == "arm"
        assert table[bi, bj] == (collision.NO_HIT if want is None else want.step), (bi, bj)
        if want is None:
            segs = collision.arm_segments(path, bases[:, None])
            near_misses += min(collision.arm_distance(a, b) for a, b in zip(*segs)) < margin + 0.01
    assert 0.2 < (table != collision.NO_HIT).mean() < 0.8 and near_misses > 0


@pytest.mark.parametrize("margin", [0.0, 0.02])
def test_checker_state_table_finds_the_first_state_in_contact_and_no_later_than_the_motions(rng, margin):
    """states only (bench/collision.py's like-for-like row against PyBullet): the first plan
    state closer than the margin by the exact distance, never the start; and never before the
    continuous table's motion, which it must miss on some pairs (contacts between states)."""
    bases, start, plans, checker = _facing_plans(rng, margin, step=0.06, noise=0.01)
    states, motions = checker.state_table(0, 1), checker.table(0, 1)
    segs = [collision.arm_segments(plans[i], bases[i]) for i in range(2)]
    for bi, bj in np.ndindex(states.shape):
        close = [t for t in range(16) if collision.arm_distance(segs[0][bi, t], segs[1][bj, t]) < margin]
        assert states[bi, bj] == (close[0] if close else collision.NO_HIT), (bi, bj)
    hit = states != collision.NO_HIT
    assert 0.1 < hit.mean() < 0.9
    assert (motions[hit] != collision.NO_HIT).all() and (motions[hit] <= states[hit]).all()
    assert ((motions != collision.NO_HIT) & (~hit | (motions < states))).any()
    with pytest.raises(ValueError, match="needs i < j"):
        checker.state_table(1, 0)


def test_the_pybullet_checkers_hold_the_capsule_arms_where_the_kits_kinematics_put_them(rng):
    """Both PyBullet checkers (the reference and the released code's way) load the capsule URDF,
    whose root is the DH base, at sim.dh_base_pose: every link's frame is the kit's forward
    kinematics, for bases in any pose."""
    bases = random_poses(rng, 3)
    q = rng.uniform(-np.pi, np.pi, (3, 6))
    for scene in (sim.PyBulletChecker(bases), sim.PyBulletPairChecker(bases, horizon=1)):
        with scene:
            scene.set_configs(q)
            for i in range(3):
                np.testing.assert_allclose(scene.link_frames(i),
                                           kinematics.link_frames(q[i], bases[i]), atol=1e-6)


def test_checker_caches_by_arm_and_plan_of_both_arms(rng):
    bases = random_base_poses(rng, 4, spread=0.6)
    start = np.broadcast_to(ur5.HOME, (4, 6))
    plans = ur5.HOME + np.cumsum(rng.uniform(-0.1, 0.1, (4, 3, 10, 6)), axis=2)
    checker = collision.PairwiseChecker(start, bases, horizon=10)
    for i in range(4):
        checker.add_plans(i, plans[i])
    tables = checker.full_table()
    assert set(tables) == {(i, j) for i in range(4) for j in range(i + 1, 4)}
    keys = set(checker.cache)
    assert keys == {(i, bi, j, bj) for (i, j) in tables for bi in range(3) for bj in range(3)}
    # Each key holds its own pair's answer, not the answer of (0, 1) with the same plan indices.
    full = np.concatenate([np.broadcast_to(ur5.HOME, (4, 3, 1, 6)), plans], 2)
    for (i, bi, j, bj), hit in checker.cache.items():
        assert hit == collision.pair_table(full[i, bi:bi + 1], bases[i], full[j, bj:bj + 1], bases[j])[0, 0]
    checks = checker.checks
    assert checker.pair(2, 1, 0, 2) == checker.cache[(0, 2, 2, 1)]  # order of the arms is free
    assert checker.checks == checks and checker.hits > 0


def test_checker_appends_plans_and_finds_the_earliest_conflict_of_a_joint_plan():
    bases, q = _crossing_plans()
    checker = collision.PairwiseChecker(q[:, 0], bases, horizon=q.shape[1] - 1)
    for i in range(4):
        checker.add_plans(i, q[i, 1:][None])
    hit = find_first_collision(checker, (0, 0, 0, 0))
    assert (hit.i, hit.j, hit.kind) == (2, 3, "arm")
    states_hit = collision.first_collision(collision.arm_segments(q, bases[:, None]))
    assert hit.step <= states_hit.step - 1  # motion t ends in state t + 1
    # Arm 3 gains a plan that stays where it starts: the joint plan (0, 0, 0, 1) is free.
    new = checker.add_plans(3, np.broadcast_to(q[3, 0], (1, q.shape[1] - 1, 6)))
    assert list(new) == [1]
    assert find_first_collision(checker, (0, 0, 0, 1)) is None


def test_margin_turns_near_misses_into_collisions():
    bases = np.array([[0, 0, 0, 0, 0, 0, 1.0], [-1.2, 0, 0, 0, 0, 1.0, 0.0]])
    q = np.broadcast_to(ur5.HOME, (2, 2, 6))
    segs = collision.arm_segments(q, bases[:, None])
    gap = collision.arm_distance(segs[0, 0], segs[1, 0])
    assert gap > 0
    assert collision.pair_table(q[0:1], bases[0], q[1:2], bases[1], margin=gap - 1e-3)[0, 0] == collision.NO_HIT
    assert collision.pair_table(q[0:1], bases[0], q[1:2], bases[1], margin=gap + 1e-3)[0, 0] == 0


def test_motion_bounds_hold_on_sampled_motions(rng):
    """No point of any capsule travels further than its bound on a straight joint motion."""
    for _ in range(200):
        q0 = rng.uniform(-np.pi, np.pi, 6)
        q1 = q0 + rng.uniform(-0.05, 0.05, 6)
        s = np.linspace(0, 1, 50)[:, None]
        segs = collision.arm_segments(q0 + s * (q1 - q0), kinematics.IDENTITY_POSE)
        travelled = np.linalg.norm(np.diff(segs, axis=0), axis=-1).sum(0).max(-1)  # (C,)
        assert (travelled <= collision.motion_bounds(q0, q1) + 1e-12).all()


def test_shape_errors_name_the_argument():
    with pytest.raises(ValueError, match="segments"):
        collision.first_collision(np.zeros((2, 3, 4)))
