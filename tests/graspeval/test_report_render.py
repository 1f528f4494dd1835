"""The numpy rasteriser against a per-pixel reference, and its camera conventions."""

from __future__ import annotations

import numpy as np
import pytest

from graspeval.report.render import MeshLayer, _rasterise, fit_camera, render, render_xray


def _reference(screen: np.ndarray, depth: np.ndarray, width: int, height: int) -> np.ndarray:
    """Nearest triangle per pixel centre by brute force, depth interpolated perspective-correctly."""
    out = np.full(width * height, -1)
    for py in range(height):
        for px in range(width):
            q = np.array([px + 0.5, py + 0.5])
            best = np.inf
            for t, (a, b, c) in enumerate(screen):
                m = np.array([b - a, c - a]).T
                if abs(np.linalg.det(m)) < 1e-12:
                    continue
                l1, l2 = np.linalg.solve(m, q - a)
                l0 = 1 - l1 - l2
                if min(l0, l1, l2) < -1e-9:
                    continue
                z = 1.0 / (l0 / depth[t, 0] + l1 / depth[t, 1] + l2 / depth[t, 2])
                if z < best:
                    best, out[py * width + px] = z, t
    return out


def test_rasterise_matches_per_pixel_reference():
    rng = np.random.default_rng(3)
    w, h = 23, 17
    screen = rng.uniform(-4, 26, (12, 3, 2))
    depth = rng.uniform(1.0, 3.0, (12, 3))
    tri, bary, iz = _rasterise(screen, 1.0 / depth, w, h)
    ref = _reference(screen, depth, w, h)
    # Pixels exactly on a shared edge may go either way; random triangles make that measure zero.
    np.testing.assert_array_equal(tri, ref)
    hit = tri >= 0
    np.testing.assert_allclose(bary[hit].sum(axis=1), 1.0)
    assert hit.sum() > 50
    # the returned 1/z is the winning triangle's depth at the pixel centre (perspective-correct: the
    # barycentrics weight the corners' depths), 0 where nothing is drawn
    np.testing.assert_allclose(1.0 / iz[hit], (bary[hit] * depth[tri[hit]]).sum(axis=1), rtol=1e-9)
    assert (iz[~hit] == 0).all() and (iz[hit] > 1 / 3.0 - 1e-9).all() and (iz[hit] < 1.0 + 1e-9).all()


def test_xray_render_equals_two_renders_pixel_for_pixel():
    """render_xray rasterises each mesh once and merges by depth: the same bytes as rendering the scene and the
    front layer alone, with the two meshes interpenetrating, a tie (a shared face) and a smooth textured back."""
    rng = np.random.default_rng(0)
    ball = rng.normal(size=(200, 3))
    ball = 0.05 * ball / np.linalg.norm(ball, axis=1, keepdims=True) + [0.0, 0.0, 0.5]
    from scipy.spatial import ConvexHull

    hull = ConvexHull(ball)
    box_v = np.array([[x, y, z] for x in (-0.03, 0.08) for y in (-0.06, 0.06) for z in (0.48, 0.6)], float)
    box_f = ConvexHull(box_v).simplices
    shared = np.array([[0.1, 0.1, 0.55], [0.2, 0.1, 0.55], [0.1, 0.2, 0.55]])  # the same triangle in both layers
    front = MeshLayer(np.concatenate([ball, shared]), np.concatenate([hull.simplices, [[200, 201, 202]]]),
                      (0.9, 0.6, 0.5))
    back = MeshLayer(np.concatenate([box_v, shared]), np.concatenate([box_f, [[8, 9, 10]]]), (0.2, 0.4, 0.8),
                     smooth=False)
    pts = np.concatenate([front.vertices, back.vertices])
    for view_dir, up in (((0, 0, 1), (0, -1, 0)), ((1, 0, 0), (0, -1, 0))):
        cam = fit_camera(pts, np.array(view_dir, float), np.array(up, float), 64, 48)
        full, alone = render_xray([front, back], cam, n_front=1, supersample=2)
        np.testing.assert_array_equal(full, render([front, back], cam, supersample=2))
        np.testing.assert_array_equal(alone, render([front], cam, supersample=2))
        assert (full != alone).any(axis=2).sum() > 50  # the box shows, and hides part of the ball
    with pytest.raises(ValueError, match="n_front"):
        render_xray([front], cam)


def test_nearer_surface_wins_and_colours_are_kept():
    far = MeshLayer(np.array([[-1, -1, 3], [1, -1, 3], [0, 1, 3.0]]), np.array([[0, 1, 2]]), (1, 0, 0), smooth=False)
    near = MeshLayer(np.array([[-1, -1, 2], [1, -1, 2], [0, 1, 2.0]]), np.array([[0, 1, 2]]), (0, 0, 1), smooth=False)
    cam = fit_camera(np.array([[-1, -1, 2], [1, 1, 3.0]]), view_dir=(0, 0, 1), up=(0, -1, 0), width=40, height=40)
    for order in ([far, near], [near, far]):
        img = render(order, cam, supersample=1)
        centre = img[20, 20].astype(int)
        assert centre[2] > 100 and centre[0] == 0, centre


def test_image_axes_follow_opencv():
    # A triangle at world +x (right) and +y (down) in a camera with world -y up appears bottom right.
    v = np.array([[0.5, 0.5, 0], [0.9, 0.5, 0], [0.7, 0.9, 0.0]])
    cam = fit_camera(np.array([[-1, -1, 0], [1, 1, 0.0]]), view_dir=(0, 0, 1), up=(0, -1, 0), width=50, height=50)
    img = render([MeshLayer(v, np.array([[0, 1, 2]]), (0, 0, 0))], cam, supersample=1)
    ys, xs = np.nonzero(img.sum(axis=2) < 300)
    assert xs.mean() > 25 and ys.mean() > 25


def test_texture_is_sampled_at_face_uv():
    tex = np.zeros((2, 2, 3), np.uint8)
    tex[:, 0] = (255, 0, 0)   # left half red
    tex[:, 1] = (0, 255, 0)   # right half green
    v = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0.0]])
    f = np.array([[0, 1, 2], [0, 2, 3]])
    uv = np.array([[0, 1], [1, 1], [1, 0], [0, 0.0]])
    cam = fit_camera(v, view_dir=(0, 0, 1), up=(0, -1, 0), width=40, height=40, margin=0.9)
    img = render([MeshLayer(v, f, face_uv=uv[f], texture=tex)], cam, supersample=1)
    assert img[20, 5, 0] > 100 and img[20, 5, 1] == 0
    assert img[20, 34, 1] > 100 and img[20, 34, 0] == 0


def test_bad_layer_shape_is_refused():
    with pytest.raises(ValueError, match=r"faces \(F, 3\)"):
        render([MeshLayer(np.zeros((3, 3)), np.zeros((1, 4), int))],
               fit_camera(np.eye(3), (0, 0, 1), (0, -1, 0)))


def test_triangles_covering_no_pixel_centre_draw_nothing():
    # Slivers and specks whose bounding boxes touch pixels but contain no pixel centre (a hand shrunk to
    # a point, seen from afar): the z-buffer stays empty instead of failing.
    screen = np.array([[[0.6, 0.6], [0.9, 0.6], [0.6, 0.9]], [[2.1, 2.2], [2.3, 2.2], [2.2, 2.4]]])
    tri, bary, _ = _rasterise(screen, np.ones((2, 3)), 4, 4)
    assert (tri == -1).all() and not bary.any()
    np.testing.assert_array_equal(tri, _reference(screen, np.ones((2, 3)), 4, 4))
