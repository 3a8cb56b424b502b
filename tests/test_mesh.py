"""The capsules against the real UR5: ur_description's collision meshes, placed by PyBullet."""

import numpy as np
import pytest
from conftest import random_base_poses

from dgmap.world import collision, kinematics, sim, ur5, ur5_mesh


def test_the_mesh_chain_carries_the_dh_flange_at_every_configuration(rng):
    for q in rng.uniform(-ur5.JOINT_LIMITS, ur5.JOINT_LIMITS, (200, 6)):
        np.testing.assert_allclose(ur5_mesh.flange_frame(q), kinematics.link_frames(q)[ur5.FLANGE_LINK],
                                   atol=1e-11)
        kit = kinematics.link_frames(q)
        mesh = ur5_mesh.mesh_link_frames(q)
        for m, k in enumerate(ur5_mesh.MESH_LINKS):
            np.testing.assert_allclose(np.linalg.inv(kit[k]) @ mesh[m], ur5_mesh.mesh_to_kit()[m],
                                       atol=1e-11)


def test_pybullet_places_the_mesh_urdf_where_the_kit_places_its_arm(rng):
    bases = random_base_poses(rng, 2)
    with sim.BulletScene(bases, model="meshes") as scene:
        for q in rng.uniform(-np.pi, np.pi, (20, 2, 6)):
            scene.set_configs(q)
            for i in range(2):
                ours = kinematics.link_frames(q[i], bases[i])[list(ur5_mesh.MESH_LINKS)] @ ur5_mesh.mesh_to_kit()
                np.testing.assert_allclose(scene.link_frames(i)[:7], ours, atol=5e-6)


def test_every_mesh_vertex_lies_inside_a_capsule_of_its_link_at_random_configurations(rng):
    """Vertices placed by PyBullet's own forward kinematics of the mesh URDF; capsules by ours."""
    bases = random_base_poses(rng, 1)
    worst = -np.inf
    with sim.BulletScene(bases, model="meshes") as scene:
        for q in rng.uniform(-ur5.JOINT_LIMITS, ur5.JOINT_LIMITS, (50, 1, 6)):
            scene.set_configs(q)
            outside = ur5_mesh.vertices_outside(scene.link_frames(0)[:7],
                                                collision.arm_segments(q[0], bases[0]))
            worst = max(worst, max(d.max() for d in outside.values()))
    assert worst <= 0.0, f"a mesh vertex lies {worst * 1000:.2f} mm outside every capsule of its link"


def test_the_capsules_hold_ha_et_als_end_effector_box_at_random_configurations(rng):
    """The box as PyBullet places it on the mesh URDF (its exact primitive on their ee_link, by
    their joint's numbers), against the flange's capsules as the kit places them: no point more
    than 1 mm outside (in fact none outside: the fit holds every corner, plus its 1 mm pad)."""
    bases = random_base_poses(rng, 1)
    worst = -np.inf
    with sim.BulletScene(bases, model="meshes") as scene:
        for q in rng.uniform(-ur5.JOINT_LIMITS, ur5.JOINT_LIMITS, (50, 1, 6)):
            scene.set_configs(q)
            ee = scene.link_frames(0)[7]  # PyBullet link 6: their ee_link
            worst = max(worst, ur5_mesh.box_outside(ee, collision.arm_segments(q[0], bases[0])).max())
    assert worst <= 0.0, f"a point of the box lies {worst * 1000:.2f} mm outside its capsules"
    # the box of Ha et al.'s URDF: 0.14 x 0.12 x 0.08 m, from 2.3 mm behind the flange
    pts = ur5_mesh.box_surface_points()
    np.testing.assert_allclose(pts.min(0), (-0.05, -0.06, -0.04), atol=1e-12)
    np.testing.assert_allclose(pts.max(0), (0.09, 0.06, 0.04), atol=1e-12)
    flange = pts @ ur5.EE_ROTATION.T + ur5.EE_IN_FLANGE[:3, 3]
    np.testing.assert_allclose(flange.min(0), (-0.06, -0.04, -0.0023), atol=1e-12)
    np.testing.assert_allclose(flange.max(0), (0.06, 0.04, 0.1377), atol=1e-12)


def test_the_ee_is_ha_et_als_ee_link_in_every_configuration(rng):
    """The generated capsule URDF's ee_link, as PyBullet places it, 0.0477 m past the flange on
    its tool axis and turned as Ha et al.'s (x along the tool axis, y = -x and z = -y of the
    flange); and the kit's EE equals their ee_link by ur_description's chain and their joint."""
    bases = random_base_poses(rng, 1)
    with sim.BulletScene(bases) as scene:
        for q in rng.uniform(-ur5.JOINT_LIMITS, ur5.JOINT_LIMITS, (50, 1, 6)):
            scene.set_configs(q)
            frames = scene.link_frames(0)
            rel = np.linalg.inv(frames[ur5.FLANGE_LINK]) @ frames[ur5.EE_LINK]
            assert abs(np.linalg.norm(rel[:3, 3]) - 0.0477) < 5e-4 and abs(rel[2, 3] - 0.0477) < 5e-4
            want = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
            angle = np.degrees(np.arccos(np.clip((np.trace(want.T @ rel[:3, :3]) - 1) / 2, -1, 1)))
            assert angle < 1.0
            theirs = kinematics.pose_to_matrix(bases[0]) @ ur5_mesh.ee_frame(q[0])
            np.testing.assert_allclose(frames[ur5.EE_LINK], theirs, atol=1e-6)
    # Ha et al.'s home: ee_link at (-0.487, -0.109, 0.384) with the base at the origin
    np.testing.assert_allclose(kinematics.ee_pose(ur5.HOME)[:3], (-0.487, -0.109, 0.384), atol=1e-3)


def test_every_piece_lies_inside_its_capsule_and_the_pieces_make_up_the_mesh():
    tri = {name: ur5_mesh.read_stl(ur5_mesh.asset_dir() / "meshes" / f"{name}.stl")
           for name in ur5_mesh.MESH_NAMES}
    for m, name in enumerate(ur5_mesh.MESH_NAMES):
        pieces = ur5_mesh.pieces(name)
        caps = np.flatnonzero(ur5.CAPSULE_LINKS == ur5_mesh.MESH_LINKS[m])
        assert len(pieces) == len(caps)
        parts = [ur5_mesh.read_stl(p) for p in pieces]
        assert sum(len(p) for p in parts) == len(tri[name])
        t = ur5_mesh.mesh_to_kit()[m]
        for part, c in zip(parts, caps):
            v = part.reshape(-1, 3) @ t[:3, :3].T + t[:3, 3]
            assert (ur5_mesh.point_segment_distance(v, ur5.CAPSULE_A[c], ur5.CAPSULE_B[c])
                    <= ur5.CAPSULE_RADII[c]).all()


def test_the_committed_mesh_urdf_is_the_generated_one():
    with open(ur5_mesh.mesh_urdf_path()) as f:
        assert f.read() == ur5_mesh.mesh_urdf_text()


def test_self_collision_pairs_follow_the_srdf():
    off = ur5.srdf_disabled_pairs()
    assert (1, 2) in off and (3, 5) in off and (0, 3) not in off
    assert not off & set(ur5.SELF_LINK_PAIRS)
    mesh_links = set(ur5_mesh.MESH_LINKS)
    enabled = {(a, b) for a in mesh_links for b in mesh_links if a < b} - off
    assert enabled <= set(ur5.SELF_LINK_PAIRS)


@pytest.mark.parametrize("n_arms", [2, 3])
def test_the_mesh_reference_never_finds_a_contact_the_capsules_missed(rng, n_arms):
    """On many random states near contact, the capsules' distances are never above the meshes'
    where the meshes are apart (so capsules free implies meshes free), every mesh overlap is a
    capsule overlap, and states with a mesh contact are capsule contacts. (Penetration depths of
    two overlaps are not ordered: PyBullet's box-against-hull depth can exceed the capsules'.)"""
    mesh_hits = capsule_hits = 0
    for _ in range(10):
        bases = random_base_poses(rng, n_arms, spread=0.45)
        qs = ur5.HOME + rng.uniform(-1.5, 1.5, (60, n_arms, 6))
        segs = collision.arm_segments(qs, bases)
        with sim.PyBulletChecker(bases, model="meshes") as mesh:
            for q, seg in zip(qs, segs):
                cs, cg, ca = collision.state_distances(seg)
                ms, mg, ma = mesh.distances(q, horizon=0.05)
                for ours, theirs in ((cs, ms), (cg, mg), (ca, ma)):
                    near = np.isfinite(theirs) & (theirs >= 0)
                    assert (ours[near] <= theirs[near] + 1e-6).all()
                    assert (ours[theirs < 0] < 0).all()  # depths of two overlaps need not order
                mesh_hit = mesh.in_collision(q)
                capsule_hit = collision.first_collision(seg[:, None]) is not None
                assert capsule_hit or not mesh_hit
                mesh_hits += mesh_hit
                capsule_hits += capsule_hit
    assert mesh_hits > 20  # the states do reach contact
