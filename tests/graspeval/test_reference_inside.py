"""Tests of the published codes' inside tests: a literal per-pair loop as oracle, the leak on purpose."""

import numpy as np
import pytest
import trimesh
from leaky_meshes import SIDE, leaky_box

from graspeval.geometry.inside import contains
from graspeval.geometry.reference_inside import (
    REFERENCE_RAY_DIRECTION,
    REFERENCE_TOL,
    reference_ray_contains,
    trimesh_ray_contains,
)



def _slow_reference(point, triangles):
    """The published batch_mesh_contains_points for one point, pair by pair, as written there:
    float32 inputs, pvec = d x e2, det = e1 . pvec, parallel below tol, invdet = 1 / (det + tol / 10),
    strict barycentric bounds, t >= tol."""
    d, tol = REFERENCE_RAY_DIRECTION, REFERENCE_TOL
    p = np.float32(point).astype(np.float64)
    hits = 0
    for v0, v1, v2 in np.float32(triangles).astype(np.float64):
        e1, e2 = v1 - v0, v2 - v0
        pvec = np.cross(d, e2)
        det = e1 @ pvec
        if abs(det) < tol:
            continue
        invdet = 1.0 / (det + 0.1 * tol)
        tvec = p - v0
        u = (tvec @ pvec) * invdet
        qvec = np.cross(tvec, e1)
        v = (d @ qvec) * invdet
        t = (e2 @ qvec) * invdet
        hits += bool(0 < u < 1 and v > 0 and u + v < 1 and t >= tol)
    return hits % 2 == 1


@pytest.fixture(scope="module")
def noisy_sphere():
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    mesh.vertices += np.random.default_rng(0).normal(scale=0.002, size=mesh.vertices.shape)
    return mesh


def test_vectorised_equals_the_literal_loop(noisy_sphere):
    rng = np.random.default_rng(1)
    # inside, outside, beyond the bounding box on both sides (the ray only goes one way)
    p = np.concatenate([rng.uniform(-0.08, 0.08, size=(60, 3)), rng.normal(scale=0.02, size=(20, 3))])
    tris = noisy_sphere.vertices[noisy_sphere.faces] + [0.1, -0.05, 0.5]  # away from the origin, as a camera sees it
    got = reference_ray_contains(p + [0.1, -0.05, 0.5], tris)
    slow = np.array([_slow_reference(x, tris) for x in p + [0.1, -0.05, 0.5]])
    assert (got.inside == slow).all()
    # big triangles: nothing is skipped and the published test is right on a closed mesh
    assert not got.skipped.any()
    assert (got.inside == contains(p, noisy_sphere.vertices, noisy_sphere.faces)).all()


def test_chunking_does_not_change_answers(noisy_sphere, monkeypatch):
    import graspeval.geometry.reference_inside as ri

    p = np.random.default_rng(2).uniform(-0.06, 0.06, size=(50, 3))
    tris = noisy_sphere.vertices[noisy_sphere.faces]
    whole = reference_ray_contains(p, tris).inside
    monkeypatch.setattr(ri, "_PAIR_BUDGET", 7 * len(tris))  # 7 points per chunk
    assert (reference_ray_contains(p, tris).inside == whole).all()


def test_small_triangles_leak_where_the_exact_test_does_not():
    verts, faces, n_top = leaky_box()
    tris = verts[faces]
    res = reference_ray_contains(np.zeros((0, 3)), tris)
    assert res.skipped[:n_top].all() and not res.skipped[n_top:].any()
    assert res.skipped_share == pytest.approx(n_top / len(faces))
    centre = np.full(3, SIDE / 2)
    d = REFERENCE_RAY_DIRECTION
    # outside, below the cube: the ray enters through a large face and leaves through the skipped top
    below = centre - d * (0.007 / d[2])
    # inside: the only crossing ahead is the skipped top, so the published test says outside
    inside = centre
    # outside, beside the cube, ray missing it: both tests agree
    beside = centre + [0.0, -0.02, 0.0]
    pts = np.stack([below, inside, beside])
    got = reference_ray_contains(pts, tris).inside
    exact = contains(pts, verts, faces)
    assert got.tolist() == [True, False, False]
    assert exact.tolist() == [False, True, False]
    assert [_slow_reference(x, tris) for x in pts] == got.tolist()


@pytest.mark.parametrize("flip,bary,hit", [(False, 0.46, False), (True, 0.52, True)])
def test_det_offset_scales_the_barycentric_bounds(flip, bary, hit):
    """Just above the cutoff, 1 / (det + tol / 10) scales u and v by det / (det + tol / 10): by 1.105
    for det = -1.05e-7 (a point inside the triangle is missed), by 0.913 for det = +1.05e-7 (a
    point outside it is hit)."""
    d = REFERENCE_RAY_DIRECTION
    leg = np.sqrt(2 * 1.05e-7 / (2 * d[2]))  # |det| = 2 area d_z for a triangle in a z-plane
    v0, v1, v2 = np.array([0.1, 0.2, 0.5]), np.array([0.1 + leg, 0.2, 0.5]), np.array([0.1, 0.2 + leg, 0.5])
    tri = np.array([[v0, v2, v1] if flip else [v0, v1, v2]])
    e1, e2 = tri[0, 1] - tri[0, 0], tri[0, 2] - tri[0, 0]
    det = e1 @ np.cross(d, e2)
    assert abs(det) == pytest.approx(1.05e-7, rel=1e-3) and (det > 0) == flip
    p = v0 + bary * (v1 - v0) + bary * (v2 - v0) - 0.01 * d  # below the plane, its ray goes up through it
    got = reference_ray_contains(p[None], tri).inside[0]
    assert got == hit == _slow_reference(p, tri)


def test_trimesh_ray_contains_equals_trimesh_on_a_closed_mesh(noisy_sphere):
    p = np.random.default_rng(3).uniform(-0.07, 0.07, size=(300, 3))
    ours = trimesh_ray_contains(p, noisy_sphere.vertices, noisy_sphere.faces)
    assert (ours == trimesh.Trimesh(noisy_sphere.vertices, noisy_sphere.faces).contains(p)).all()
    assert (ours == contains(p, noisy_sphere.vertices, noisy_sphere.faces)).all()


def _exit_z(p, d, radius):
    """z where the ray p + s d (s > 0) leaves the sphere |x| = radius, p inside it."""
    b = p @ d / (d @ d)
    s = -b + np.sqrt(b**2 - (p * p).sum(1) / (d @ d) + radius**2 / (d @ d))
    return p[:, 2] + s * d[2]


def test_trimesh_ray_contains_on_an_open_mesh_is_deterministic(noisy_sphere):
    faces = noisy_sphere.faces[noisy_sphere.triangles_center[:, 2] < 0.04]  # a hole at the top
    p = np.random.default_rng(4).uniform(-0.04, 0.04, size=(1500, 3))
    p = p[np.linalg.norm(p, axis=1) < 0.04]
    first = trimesh_ray_contains(p, noisy_sphere.vertices, faces)
    assert (trimesh_ray_contains(p, noisy_sphere.vertices, faces) == first).all()
    d = np.array([0.4395064455, 0.617598629942, 0.652231566745])
    # both rays leave through the shell, well below the hole: the answer is right (inside)
    shell = np.maximum(_exit_z(p, d, 0.052), _exit_z(p, -d, 0.052)) < 0.025
    assert shell.sum() > 20 and first[shell].all()
    # the forward ray leaves through the hole, the backward one through the shell: trimesh says outside
    hole = (_exit_z(p, d, 0.048) > 0.046) & (_exit_z(p, -d, 0.052) < 0.025)
    assert hole.sum() > 5 and not first[hole].any()


def test_bad_shapes_raise():
    with pytest.raises(ValueError, match="points"):
        reference_ray_contains(np.zeros((3, 2)), np.zeros((1, 3, 3)))
    with pytest.raises(ValueError, match="triangles"):
        reference_ray_contains(np.zeros((3, 3)), np.zeros((1, 3)))
