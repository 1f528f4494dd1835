"""Tests of the inside tests (winding number, ray crossings) against analytic solids and references."""

import numpy as np
import pytest
import trimesh

from graspeval.geometry.inside import (
    build_winding_clusters,
    contains,
    line_grid,
    line_hits,
    ray_crossings,
    winding_number,
    winding_number_exact,
)
from graspeval.geometry.voxel import inside_on_columns

R = 0.05


def _slow_winding(p, v, f):
    """Sum of solid angles, one triangle at a time (L'Huilier-free Van Oosterom formula)."""
    total = 0.0
    for tri in v[f]:
        a, b, c = tri - p
        la, lb, lc = np.linalg.norm(a), np.linalg.norm(b), np.linalg.norm(c)
        num = np.dot(a, np.cross(b, c))
        den = la * lb * lc + np.dot(a, b) * lc + np.dot(b, c) * la + np.dot(c, a) * lb
        total += 2 * np.arctan2(num, den)
    return total / (4 * np.pi)


def _slow_ray_parity(p, v, f):
    """Moeller-Trumbore along +x for one point, every triangle."""
    hits = 0
    d = np.array([1.0, 0.0, 0.0])
    for a, b, c in v[f]:
        e1, e2 = b - a, c - a
        h = np.cross(d, e2)
        det = np.dot(e1, h)
        if abs(det) < 1e-15:
            continue
        s = p - a
        u = np.dot(s, h) / det
        q = np.cross(s, e1)
        w = np.dot(d, q) / det
        t = np.dot(e2, q) / det
        hits += (u >= 0) and (w >= 0) and (u + w <= 1) and (t > 0)
    return hits % 2 == 1


@pytest.fixture(scope="module")
def sphere():
    return trimesh.creation.icosphere(subdivisions=3, radius=R)


def _far_from(points, dist_to_surface, margin):
    return np.abs(dist_to_surface) > margin


def test_winding_matches_slow_sum():
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=R)
    rng = np.random.default_rng(0)
    p = rng.uniform(-1.3 * R, 1.3 * R, size=(40, 3))
    slow = np.array([_slow_winding(x, sphere.vertices, sphere.faces) for x in p])
    np.testing.assert_allclose(winding_number_exact(p, sphere.vertices, sphere.faces), slow, atol=1e-10)
    fast = winding_number(p, sphere.vertices, sphere.faces)
    assert np.abs(fast - slow).max() < 0.05  # far field is a dipole approximation
    assert ((fast >= 0.5) == (slow >= 0.5)).all()


@pytest.mark.parametrize("method", ["winding", "ray-parity"])
def test_analytic_sphere_box_torus(sphere, method):
    rng = np.random.default_rng(1)
    p = rng.uniform(-1.2 * R, 1.2 * R, size=(3000, 3))
    # icosphere chords lie within R (1 - cos) of the sphere; keep points away from that band
    r = np.linalg.norm(p, axis=1)
    far = (r < 0.97 * R) | (r > R * 1.001)
    assert (contains(p, sphere.vertices, sphere.faces, method)[far] == (r < R)[far]).all()
    box = trimesh.creation.box((0.04, 0.06, 0.08))
    inside_box = (np.abs(p) < [0.02, 0.03, 0.04]).all(axis=1)
    assert (contains(p, box.vertices, box.faces, method) == inside_box).all()
    torus = trimesh.creation.torus(major_radius=0.035, minor_radius=0.012, major_sections=96, minor_sections=48)
    rho = np.hypot(np.hypot(p[:, 0], p[:, 1]) - 0.035, p[:, 2])
    far = np.abs(rho - 0.012) > 0.0005
    assert (contains(p, torus.vertices, torus.faces, method)[far] == (rho < 0.012)[far]).all()


def test_ray_parity_matches_slow_moeller_trumbore():
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=R)
    rng = np.random.default_rng(2)
    p = rng.uniform(-1.2 * R, 1.2 * R, size=(60, 3))
    slow = np.array([_slow_ray_parity(x, sphere.vertices, sphere.faces) for x in p])
    assert (contains(p, sphere.vertices, sphere.faces, "ray-parity") == slow).all()


def test_shared_edges_and_vertices_counted_once():
    box = trimesh.creation.box((0.02, 0.02, 0.02))
    # Lines through the box's face diagonals and corners: each hits shared edges / vertices.
    p = np.array([[-0.05, 0.0, 0.0], [-0.05, 0.005, 0.005], [-0.05, 0.01, 0.01], [-0.05, 0.0, 0.01]])
    n_ahead, signed_ahead, total = ray_crossings(p, box.vertices, box.faces, axis=0)
    assert (signed_ahead == 0).all() and (total == 0).all()
    assert n_ahead[0] == 2 and n_ahead[1] == 2


def test_winding_tolerates_a_missing_face_ray_parity_may_not(sphere):
    # One small hole where +x rays from inside leave the sphere.
    drop = int(np.argmax(sphere.vertices[sphere.faces].mean(axis=1)[:, 0]))
    faces = np.delete(sphere.faces, drop, axis=0)
    tri = sphere.vertices[sphere.faces[drop]]
    # Points inside the sphere on the +x and z lines that pass through the hole.
    centre = tri.mean(axis=0)
    p = np.array([[c, centre[1], centre[2]] for c in np.linspace(-0.5, 0.5, 9) * np.sqrt(R**2 - centre[1] ** 2 - centre[2] ** 2)])
    q = np.array([[centre[0], centre[1], c] for c in np.linspace(-0.5, 0.5, 9) * np.sqrt(R**2 - centre[0] ** 2 - centre[1] ** 2)])
    pts = np.concatenate([p, q])
    assert contains(pts, sphere.vertices, faces, "winding").all()
    assert (winding_number(pts, sphere.vertices, faces) > 0.5).all()
    parity = contains(p, sphere.vertices, faces, "ray-parity")
    assert not parity.all()  # the +x rays through the hole miss their exit crossing


def test_columns_match_pointwise(sphere):
    xs = np.linspace(-1.1 * R, 1.1 * R, 9)
    cols = np.stack(np.meshgrid(xs, xs, indexing="ij"), -1).reshape(-1, 2)
    z = np.linspace(-1.1 * R, 1.1 * R, 11)
    grid = inside_on_columns(cols, z, sphere.vertices, sphere.faces)
    pts = np.concatenate([np.repeat(cols, len(z), 0), np.tile(z, len(cols))[:, None]], 1)
    exact = winding_number_exact(pts, sphere.vertices, sphere.faces) >= 0.5
    assert (grid.ravel() == exact).all()
    holed = inside_on_columns(cols, z, sphere.vertices, sphere.faces[1:])
    assert (holed.ravel() == (winding_number_exact(pts, sphere.vertices, sphere.faces[1:]) >= 0.5)).all()


def test_a_kept_line_grid_gives_the_same_crossings_and_inside_test():
    # an open, dented mesh: some z lines see an unclosed surface and go to the winding-number fallback
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=R)
    mesh.vertices[mesh.vertices[:, 0] > 0.03] *= 0.7
    faces = mesh.faces[np.arange(len(mesh.faces)) % 97 != 0]
    rng = np.random.default_rng(4)
    points = rng.uniform(-1.3 * R, 1.3 * R, size=(600, 3))
    grid = line_grid(mesh.vertices, faces, 2)
    fresh = contains(points, mesh.vertices, faces, "winding")
    assert 50 < fresh.sum() < 550
    assert np.array_equal(contains(points, mesh.vertices, faces, "winding", z_grid=grid), fresh)
    inside_box = points[(np.abs(points) <= R * 0.99).all(axis=1)][:, :2]
    for a, b in zip(line_hits(inside_box, mesh.vertices, faces, 2, grid), line_hits(inside_box, mesh.vertices, faces, 2)):
        assert np.array_equal(a, b)
    # lines beyond the grid's extent (or across another axis) are not served by it: a grid is built for them
    assert not grid.covers(points[:, :2])
    for a, b in zip(line_hits(points[:, :2], mesh.vertices, faces, 2, grid), line_hits(points[:, :2], mesh.vertices, faces, 2)):
        assert np.array_equal(a, b)
    for a, b in zip(line_hits(points[:, 1:], mesh.vertices, faces, 0, grid), line_hits(points[:, 1:], mesh.vertices, faces, 0)):
        assert np.array_equal(a, b)


def test_bad_input_raises(sphere):
    with pytest.raises(ValueError, match="points: expected shape"):
        contains(np.zeros((3, 2)), sphere.vertices, sphere.faces)
    with pytest.raises(ValueError, match="method"):
        contains(np.zeros((3, 3)), sphere.vertices, sphere.faces, "embree")
    with pytest.raises(ValueError, match="faces"):
        build_winding_clusters(sphere.vertices, sphere.faces[:, :2])
