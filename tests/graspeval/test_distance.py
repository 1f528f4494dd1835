"""Exact surface distance on meshes that mix tiny and long thin triangles (the procedural proxies)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from graspeval.geometry.distance import SurfaceIndex, build_surface_index, surface_distance


def _distance_slow(p, tris):
    """Distance from point p to the nearest of tris (T, 3, 3): the plane foot when it falls inside a
    triangle, else the nearest point of its three edges (one point at a time, all triangles at once)."""
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    foot = p - np.einsum("ij,ij->i", p - a, n)[:, None] * n
    inside = np.ones(len(tris), bool)
    best = np.full(len(tris), np.inf)
    for x, y in ((a, b), (b, c), (c, a)):
        inside &= np.einsum("ij,ij->i", np.cross(y - x, foot - x), n) >= 0
        t = np.clip(np.einsum("ij,ij->i", p - x, y - x) / np.einsum("ij,ij->i", y - x, y - x), 0, 1)
        best = np.minimum(best, np.linalg.norm(p - (x + t[:, None] * (y - x)), axis=1))
    return float(np.where(inside, np.linalg.norm(p - foot, axis=1), best).min())


def _mixed_mesh() -> trimesh.Trimesh:
    """A 20 cm cylinder of long thin side triangles beside a subdivided sphere."""
    cyl = trimesh.creation.cylinder(radius=0.04, height=0.2, sections=16)
    ball = trimesh.creation.icosphere(subdivisions=2, radius=0.03)
    ball.apply_translation([0.09, 0.0, 0.05])
    return trimesh.util.concatenate([cyl, ball])


def test_size_classes_and_box_bound_keep_distances_exact():
    mesh = _mixed_mesh()
    rng = np.random.default_rng(0)
    near = mesh.sample(300, seed=1) + rng.normal(scale=0.004, size=(300, 3))
    points = np.concatenate([near, rng.uniform(-0.15, 0.15, size=(100, 3))])
    index = build_surface_index(mesh.vertices, mesh.faces)
    assert len(index.groups) >= 2 and index.box_lo is not None
    tris = mesh.vertices[mesh.faces]
    ref = np.array([_distance_slow(x, tris) for x in points])
    got = surface_distance(points, index)
    np.testing.assert_allclose(got.distance, ref, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(got.closest - points, axis=1), ref, atol=1e-12)
    # bit-identical to the single tree with sphere bounds only, with and without a cutoff
    plain = SurfaceIndex(index.tris, index.centroid_tree, index.radius, index.vertex_tree)
    for cut in (np.inf, 0.005):
        a, b = surface_distance(points, index, cut), surface_distance(points, plain, cut)
        assert np.array_equal(a.distance, b.distance)
    within = ref <= 0.005
    cut = surface_distance(points, index, 0.005)
    np.testing.assert_allclose(cut.distance[within], ref[within], atol=1e-12)
    # the search stops at the cutoff: a point beyond it is skipped whole (never a finite, inexact distance)
    found = np.isfinite(cut.distance)
    assert (found == within).all() and (cut.triangle[~found] == -1).all() and np.isnan(cut.closest[~found]).all()
    np.testing.assert_allclose(cut.distance[found], ref[found], atol=1e-12)
    # with every point beyond the cutoff, the nearest one is still exact (the minimum over points is)
    far = points[ref > 0.02]
    far_cut = surface_distance(far, index, 0.005)
    assert np.isfinite(far_cut.distance).sum() >= 1
    assert far_cut.distance.min() == pytest.approx(ref[ref > 0.02].min(), abs=1e-12)
