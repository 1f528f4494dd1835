"""Tests of surface distance, solid voxels, PD and SIV: analytic sphere-in-box and slow references."""

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from graspeval.geometry.distance import build_surface_index, surface_distance, vertex_distance
from graspeval.geometry.inside import winding_number_exact
from graspeval.geometry.reference_inside import trimesh_ray_contains
from graspeval.geometry.voxel import pose_points, solid_voxelize, surface_voxel_points
from graspeval.metrics.penetration import (
    PD_MODES,
    ObjectGeometry,
    PenetrationConfig,
    hand_object_metrics,
    penetration_depth,
    penetration_depth_details,
    siv_exact,
    siv_legacy_surface,
    siv_solid,
)

HALF = 0.05  # the box object spans [-HALF, HALF]^3
R = 0.03  # the sphere "hand"


def _point_triangle_slow(p, a, b, c):
    """Distance from p to triangle abc: the plane foot if it falls inside, else the nearest edge."""
    n = np.cross(b - a, c - a)
    n = n / np.linalg.norm(n)
    foot = p - np.dot(p - a, n) * n
    signs = [np.dot(np.cross(y - x, foot - x), n) for x, y in ((a, b), (b, c), (c, a))]
    if min(signs) >= 0:
        return np.linalg.norm(p - foot)
    best = np.inf
    for x, y in ((a, b), (b, c), (c, a)):
        t = np.clip(np.dot(p - x, y - x) / np.dot(y - x, y - x), 0, 1)
        best = min(best, np.linalg.norm(p - (x + t * (y - x))))
    return best


@pytest.fixture(scope="module")
def box():
    mesh = trimesh.creation.box((2 * HALF,) * 3)
    return mesh, ObjectGeometry(mesh.vertices, mesh.faces)


def _sphere_pushed(depth, subdivisions=4, offset=(0.0, 0.0)):
    """An icosphere with a vertex at its bottom pole, pushed ``depth`` into the box's top face."""
    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=R)
    rot, _ = Rotation.align_vectors([[0.0, 0.0, -1.0]], [s.vertices[0]])
    v = rot.apply(s.vertices) + [offset[0], offset[1], HALF + R - depth]
    return v, np.asarray(s.faces)


def test_surface_distance_matches_brute_force():
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    mesh.vertices += np.random.default_rng(0).normal(scale=0.003, size=mesh.vertices.shape)
    rng = np.random.default_rng(1)
    p = rng.uniform(-0.08, 0.08, size=(25, 3))
    idx = build_surface_index(mesh.vertices, mesh.faces)
    fast = surface_distance(p, idx)
    tris = mesh.vertices[mesh.faces]
    slow = np.array([min(_point_triangle_slow(x, *t) for t in tris) for x in p])
    np.testing.assert_allclose(fast.distance, slow, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(fast.closest - p, axis=1), slow, atol=1e-12)
    cut = surface_distance(p, idx, max_distance_m=0.01)
    near = slow <= 0.01
    np.testing.assert_allclose(cut.distance[near], slow[near], atol=1e-12)
    assert cut.distance.min() == pytest.approx(slow.min())
    np.testing.assert_allclose(vertex_distance(p, idx), np.linalg.norm(p[:, None] - mesh.vertices[None], axis=2).min(1))


def test_solid_voxels_match_slow_winding():
    torus = trimesh.creation.torus(major_radius=0.035, minor_radius=0.012, major_sections=32, minor_sections=16)
    vox = solid_voxelize(torus.vertices, torus.faces, resolution=12)
    c = [vox.centres(a) for a in range(3)]
    pts = np.stack(np.meshgrid(*c, indexing="ij"), -1).reshape(-1, 3)
    slow = winding_number_exact(pts, torus.vertices, torus.faces) >= 0.5
    assert (vox.occupied.ravel() == slow).all()
    np.testing.assert_allclose(vox.pitch * 12, np.ptp(torus.vertices, axis=0))


def _pose():
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = Rotation.from_euler("xyz", [0.3, -1.0, 2.0]).as_matrix(), [0.1, -0.2, 0.5]
    return pose


@pytest.mark.parametrize("posed", [False, True])
@pytest.mark.parametrize("depth", [0.004, 0.01, 0.02])
def test_pd_sphere_in_box_is_exact_in_every_mode(box, depth, posed):
    mesh, obj = box
    v, _ = _sphere_pushed(depth)
    pose = _pose() if posed else None
    cam = v @ pose[:3, :3].T + pose[:3, 3] if posed else v
    for mode in PD_MODES:
        d = penetration_depth_details(cam, obj, mode, pose)
        # the box's 12 triangles are large: the published ray test is right here, so every mode is exact
        assert (d.inside == (v[:, 2] < HALF)).all() and (d.inside == d.inside_exact).all()
        if mode == "cpf":  # nearest box vertex is a corner; CPF's float32 |x|^2 + |y|^2 - 2 x.y at 0.5 m: ~1e-6 m
            assert d.pd_m == pytest.approx(np.sqrt(2 * HALF**2 + depth**2), abs=2e-6 if posed else 1e-7)
        else:  # inputs are rounded to float32 by the published test only; distances stay exact
            assert d.pd_m == pytest.approx(depth, abs=1e-12)
        if mode != "default":
            assert d.pd_confirmed and d.n_unconfirmed == 0 and d.n_missed == 0 and d.skipped_share == 0.0
            assert set(d.scalars()) == {"pd_exact_test_m", "n_inside_unconfirmed", "n_inside_missed",
                                        "cutoff_skipped_share"}
        assert penetration_depth(cam + pose[:3, 2] * 2 * depth if posed else v + [0, 0, 2 * depth], obj, mode,
                                 pose)[0] == 0.0


def test_pd_grasptta_reports_its_leak():
    """A 1 cm box whose top face is a fine grid (triangles under the published cutoff): a hand vertex
    below the box counts as inside for the published test, not for the exact one."""
    from leaky_meshes import leaky_box  # the same mesh the inside tests use

    from graspeval.geometry.reference_inside import REFERENCE_RAY_DIRECTION as d

    verts, faces, n_top = leaky_box()
    obj = ObjectGeometry(verts, faces)
    centre = np.full(3, 0.005)
    hand = np.stack([centre - d * (0.007 / d[2]), centre + [0.0, 0.0, 0.0049]])  # a leak; a true inside vertex
    g = penetration_depth_details(hand, obj, "grasptta")
    assert g.inside.tolist() == [True, False] and g.inside_exact.tolist() == [False, True]
    assert g.n_unconfirmed == 1 and g.n_missed == 1 and not g.pd_confirmed
    assert g.pd_exact_m == pytest.approx(0.0001, abs=1e-12)
    assert g.pd_m == pytest.approx(surface_distance(hand[:1], obj.surface).distance[0])
    assert g.skipped_share == pytest.approx(n_top / len(faces))
    assert penetration_depth_details(hand, obj).pd_m == pytest.approx(0.0001, abs=1e-12)


@pytest.mark.parametrize("depth,offset", [(0.004, (0.0003, -0.0007)), (0.01, (0.0, 0.0)), (0.02, (-0.0011, 0.0004))])
def test_siv_sphere_in_box(box, depth, offset):
    mesh, obj = box
    v, f = _sphere_pushed(depth, subdivisions=5, offset=offset)
    cap = np.pi * depth**2 * (3 * R - depth) / 3
    exact = siv_exact(v, f, mesh.vertices, mesh.faces)
    assert exact == pytest.approx(cap, rel=0.01)  # only the icosphere's chords differ from the sphere
    solid = siv_solid(v, f, obj, 80)
    # Grid tolerance: of the ~2 pi R h / (px py) voxels the curved boundary cuts, each is counted
    # whole or not at all, an error within +-v/2, so about sqrt(N / 12) v if independent; allow 4x.
    pitch = np.full(3, 2 * HALF / 80)
    n_cut = 2 * np.pi * R * depth / (pitch[0] * pitch[1])
    assert abs(solid - exact) <= 4 * np.sqrt(n_cut / 12) * np.prod(pitch)



def _trimesh_contains_where_determined(points, verts, faces):
    """trimesh's own ``contains``, and where it is determined: not the "broken" points (forward and
    backward ray parities differ, both rays hit), which trimesh re-casts along an unseeded random
    direction."""
    from trimesh.ray.ray_triangle import RayMeshIntersector

    from graspeval.geometry.reference_inside import TRIMESH_RAY_DIRECTION as d

    mesh = trimesh.Trimesh(verts, faces)
    n = len(points)
    _, ray, _ = RayMeshIntersector(mesh).intersects_location(np.vstack([points, points]),
                                                             np.vstack([np.tile(d, (n, 1)), np.tile(-d, (n, 1))]))
    hits = np.bincount(ray, minlength=2 * n).reshape(2, n)
    broken = (hits[0] % 2 != hits[1] % 2) & (hits > 0).all(axis=0)
    return mesh.contains(points), ~broken


@pytest.mark.parametrize("depth", [0.004, 0.02])
def test_siv_legacy_surface_is_the_published_pipeline(box, depth):
    mesh, obj = box
    v, f = _sphere_pushed(depth, subdivisions=3, offset=(0.0003, -0.0007))
    legacy = siv_legacy_surface(v, f, obj, 0.005)
    solid = siv_solid(v, f, obj, 80)
    # a 2 cm overlap is deeper than a voxel: surface voxels undercount it; a 4 mm one is overcounted
    assert (legacy < solid) if depth > 0.005 else (legacy > solid)
    pose = _pose()
    cam = v @ pose[:3, :3].T + pose[:3, 3]
    posed = siv_legacy_surface(cam, f, obj, 0.005, pose)
    assert posed != legacy  # the camera's grid is not the model's
    for hand, obj_v, value in ((v, mesh.vertices, legacy), (cam, mesh.vertices @ pose[:3, :3].T + pose[:3, 3], posed)):
        pts = trimesh.Trimesh(obj_v, mesh.faces).voxelized(0.005).points  # the published code's voxels
        ours = trimesh_ray_contains(pts, hand, f)
        assert value == pytest.approx(ours.sum() * 0.005**3, abs=1e-15)
        theirs, determined = _trimesh_contains_where_determined(pts, hand, f)
        assert (ours[determined] == theirs[determined]).all() and determined.mean() > 0.95


def test_solid_siv_matches_slow_count(box):
    mesh, obj = box
    v, f = _sphere_pushed(0.012, subdivisions=2, offset=(0.0004, 0.0002))
    vox = obj.solid_voxels(40)
    c = [vox.centres(a) for a in range(3)]
    pts = np.stack(np.meshgrid(*c, indexing="ij"), -1).reshape(-1, 3)
    pts = pts[vox.occupied.ravel() & (pts[:, 2] > HALF - 0.013)]
    slow = (winding_number_exact(pts, v, f) >= 0.5).sum() * vox.voxel_volume_m3
    assert siv_solid(v, f, obj, 40) == pytest.approx(slow, rel=1e-12)


def test_hand_object_metrics_and_pose_invariance(box):
    mesh, obj = box
    v, f = _sphere_pushed(0.006)
    m = hand_object_metrics(v, f, obj)
    assert m.pd_m == pytest.approx(0.006)
    assert m.in_contact and m.min_distance_m == 0.0 and m.n_inside == int((v[:, 2] < HALF).sum())
    slow_d = np.abs(HALF - v[:, 2])  # the sphere sits over the middle of the top face
    assert (m.contact_vertices == (slow_d <= 0.004)).all()
    rot = Rotation.from_euler("xyz", [0.3, -1.0, 2.0]).as_matrix()
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = rot, [0.1, -0.2, 0.5]
    moved = hand_object_metrics(v @ rot.T + pose[:3, 3], f, obj, object_pose=pose)
    assert moved.pd_m == pytest.approx(m.pd_m) and moved.siv_m3 == pytest.approx(m.siv_m3)
    assert (moved.contact_vertices == m.contact_vertices).all()
    for pd_mode in ("grasptta", "cpf"):
        compat = hand_object_metrics(v @ rot.T + pose[:3, 3], f, obj, PenetrationConfig(pd_mode, "legacy-surface"),
                                     pose, f)
        assert compat.in_contact and (compat.contact_vertices == m.contact_vertices).all()
        assert compat.n_inside == m.n_inside and compat.artefact["n_inside_unconfirmed"] == 0
        assert compat.artefact["siv_solid_m3"] == pytest.approx(m.siv_m3)
        assert set(compat.scalars()) == set(m.scalars()) | {"pd_exact_test_m", "n_inside_unconfirmed",
                                                            "n_inside_missed", "cutoff_skipped_share", "siv_solid_m3"}
    away = hand_object_metrics(v + [0, 0, 0.02], f, obj)
    assert away.pd_m == 0.0 and away.siv_m3 == 0.0 and not away.in_contact
    assert away.min_distance_m == pytest.approx(0.014)
    assert set(away.scalars()) == {"pd_m", "siv_m3", "in_contact", "min_distance_m", "n_inside"}


def test_posed_voxelisation_of_a_rotated_box_counts_the_shell():
    """A box rotated in its model frame, posed back to axis-aligned in the camera frame: its surface
    voxels there are the shell of a 9 x 7 x 5 block (faces at 0.24, 8.24; 0.26, 6.26; 0.22, 4.22
    pitches: rounding gives indices 0..8, 0..6, 0..4), 9*7*5 - 7*5*3 = 210 voxels."""
    pitch = 0.005
    lo, size = np.array([0.0012, 0.0013, 0.0011]), np.array([0.04, 0.03, 0.02])
    cam_box = trimesh.creation.box(size)
    cam_box.vertices += lo + size / 2
    rot = Rotation.from_euler("zyx", [0.5, 0.3, -0.2]).as_matrix()
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = rot, [0.02, -0.01, 0.3]
    model_v = (cam_box.vertices - pose[:3, 3]) @ rot  # the model frame: rotated, off the camera grid
    posed = surface_voxel_points(pose_points(model_v, pose), cam_box.faces, pitch)
    assert len(posed) == 9 * 7 * 5 - 7 * 5 * 3
    idx = np.round(posed / pitch).astype(int)
    assert (idx.min(0) == 0).all() and (idx.max(0) == [8, 6, 4]).all()
    assert len(surface_voxel_points(model_v, cam_box.faces, pitch)) != len(posed)  # the frame matters
    ref = trimesh.Trimesh(cam_box.vertices, cam_box.faces).voxelized(pitch).points
    assert {tuple(r) for r in np.round(ref / pitch).astype(int)} == {tuple(r) for r in idx}


def test_config_validation():
    with pytest.raises(ValueError, match="pd_mode"):
        PenetrationConfig(pd_mode="fast")
    with pytest.raises(ValueError, match="'ray-parity' was removed.*use 'grasptta'"):
        PenetrationConfig(pd_mode="ray-parity")
    with pytest.raises(ValueError, match="siv_mode"):
        PenetrationConfig(siv_mode="exact")
    with pytest.raises(ValueError, match="hand_verts"):
        penetration_depth(np.zeros((5, 2)), ObjectGeometry(np.eye(3), np.array([[0, 1, 2]])))
