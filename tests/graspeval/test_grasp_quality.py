"""Tests of Q1 (Ferrari-Canny with friction cones) and the graspit measure, on analytic grasps."""

import itertools

import numpy as np
import pytest
import trimesh

from graspeval.geometry.distance import build_surface_index
from graspeval.metrics.grasp_quality import (
    friction_cone_wrenches,
    grasp_contacts,
    graspit_measure,
    min_norm_in_hull,
    q1_from_wrenches,
    q1_grasp,
)
from graspeval.metrics.penetration import ObjectGeometry

AXES = np.concatenate([np.eye(3), -np.eye(3)])


def _random_rotation(seed):
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def test_hull_inradius_of_cross_polytope_and_cube():
    # the cross-polytope's facets lie at 1/sqrt(6) from its centre; the cube's at 1
    assert q1_from_wrenches(np.concatenate([np.eye(6), -np.eye(6)])) == pytest.approx(1 / np.sqrt(6), abs=1e-12)
    cube = np.array(list(itertools.product([-1.0, 1.0], repeat=6)))
    assert q1_from_wrenches(cube) == pytest.approx(1.0, abs=1e-12)
    assert q1_from_wrenches(0.25 * cube) == pytest.approx(0.25, abs=1e-12)


def test_hull_without_the_origin_or_degenerate_is_zero():
    cube = np.array(list(itertools.product([-1.0, 1.0], repeat=6)))
    assert q1_from_wrenches(cube + 1.5) == 0.0  # origin outside
    assert q1_from_wrenches(cube + 1.0) == 0.0  # origin on a facet: no margin
    flat = cube.copy()
    flat[:, 5] = 0.0  # spans 5 dimensions only
    assert q1_from_wrenches(flat) == 0.0
    assert q1_from_wrenches(np.eye(6)) == 0.0  # fewer than 7 wrenches never enclose a 6-D ball


def test_friction_cone_edges():
    points = np.array([[0.0, 0.0, 0.02]])
    normals = np.array([[0.0, 0.0, 1.0]])  # outward: the finger pushes along -z
    w = friction_cone_wrenches(points, normals, np.zeros(3), 0.02, mu=0.5, n_edges=8)
    assert w.shape == (8, 6)
    np.testing.assert_allclose(w[:, 2], -1.0)
    np.testing.assert_allclose(np.linalg.norm(w[:, :2], axis=1), 0.5)
    # torque of an edge at (0, 0, r) about the centre, divided by r: e_z x f
    np.testing.assert_allclose(w[:, 3:], np.cross([0.0, 0.0, 1.0], w[:, :3]), atol=1e-15)
    angles = np.sort(np.mod(np.arctan2(w[:, 1], w[:, 0]), 2 * np.pi))
    np.testing.assert_allclose(np.diff(angles), 2 * np.pi / 8)
    assert friction_cone_wrenches(points, normals, np.zeros(3), 0.02, mu=0.0).shape == (1, 6)


def _sphere_q1(points, mu=0.5, radius=0.03, n_edges=8, centre=np.zeros(3)):
    normals = points / np.linalg.norm(points, axis=1, keepdims=True)
    return q1_from_wrenches(friction_cone_wrenches(points + centre, normals, centre, radius, mu, n_edges))


def test_two_antipodal_contacts_on_a_sphere_have_no_force_closure():
    # two hard point contacts cannot resist a torque about the line through them, whatever the friction
    assert _sphere_q1(0.03 * np.array([[1.0, 0, 0], [-1.0, 0, 0]])) == 0.0


def test_frictionless_contacts_on_a_sphere_resist_no_torque():
    assert _sphere_q1(0.03 * AXES, mu=0.0) == 0.0


def test_one_sided_contacts_are_zero():
    pts = 0.03 * np.array([[1.0, 0, 0], [0.8, 0.6, 0], [0.8, 0, 0.6], [0.8, -0.6, 0], [0.8, 0, -0.6]])
    assert _sphere_q1(pts) == 0.0


def test_three_contacts_on_a_disc_rim():
    angles = 2 * np.pi * np.arange(3) / 3
    rim = 0.03 * np.stack([np.cos(angles), np.sin(angles), np.zeros(3)], axis=1)
    assert _sphere_q1(rim, mu=0.0) == 0.0  # normals through the centre: no torque about the disc's axis
    q = _sphere_q1(rim, mu=0.5)
    assert q > 0.01  # friction closes the grasp
    # the hull's support function bounds its inradius from above in every direction
    w = friction_cone_wrenches(rim, rim / 0.03, np.zeros(3), 0.03, 0.5)
    u = np.random.default_rng(0).normal(size=(20000, 6))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    support = (u @ w.T).max(axis=1)
    assert q <= support.min() + 1e-12
    assert support.min() < 1.2 * q


def test_six_contacts_invariant_to_rotation_and_scale():
    q = _sphere_q1(0.03 * AXES)
    assert q > 0
    assert _sphere_q1(0.03 * AXES, centre=np.array([0.1, -0.2, 0.3])) == pytest.approx(q, rel=1e-9)
    assert _sphere_q1(0.3 * AXES, radius=0.3) == pytest.approx(q, rel=1e-9)  # torques scaled by the radius
    # the 8-edge cone turns with its tangent basis; a fine cone is (nearly) the round one, which does not
    rot = _random_rotation(3)
    assert _sphere_q1(0.03 * AXES @ rot.T, n_edges=24) == pytest.approx(_sphere_q1(0.03 * AXES, n_edges=24), rel=0.01)
    assert _sphere_q1(0.03 * AXES, mu=1.0) > q  # a wider cone, a larger ball


def _pad(centre, half=0.001):
    box = trimesh.creation.box((2 * half,) * 3)
    return np.asarray(box.vertices) + centre, np.asarray(box.faces)


def _custom_hand(centres):
    """A custom hand made of small cubes (one hand part each), as a file with hand_model 'custom' has it."""
    verts, faces = [], []
    for k, c in enumerate(centres):
        v, f = _pad(np.asarray(c, dtype=float))
        faces.append(f + 8 * k)
        verts.append(v)
    return np.concatenate(verts), np.concatenate(faces), np.repeat(np.arange(len(centres)), 8)


@pytest.fixture(scope="module")
def ball():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.03)
    return ObjectGeometry(sphere.vertices, sphere.faces)


@pytest.mark.parametrize("which, expect_positive", [("six", True), ("one", False), ("antipodal", False)])
def test_custom_hand_pads_on_a_sphere(ball, which, expect_positive):
    axes = {"six": AXES, "one": AXES[:1], "antipodal": AXES[[0, 3]]}[which]
    verts, _, labels = _custom_hand(0.0325 * axes)  # pads 1.5 mm off the surface: in contact
    inside = ball.inside(verts)
    result = q1_grasp(verts, labels, ball.surface, inside, np.zeros(3), 0.03)
    assert result.n_contacts == len(axes)
    if expect_positive:  # the faceted sphere gives nearly the analytic six-contact value
        assert result.q1 == pytest.approx(_sphere_q1(0.03 * AXES), rel=0.05)
    else:
        assert result.q1 == 0.0


def test_contacts_one_per_part_and_far_parts_ignored(ball):
    verts, _, labels = _custom_hand(np.array([[0.0325, 0, 0], [0.0, 0.05, 0]]))
    c = grasp_contacts(verts, labels, ball.surface, ball.inside(verts))
    assert c.parts.tolist() == [0]
    np.testing.assert_allclose(np.linalg.norm(c.points, axis=1), 0.03, atol=5e-4)
    np.testing.assert_allclose(c.normals @ [1.0, 0, 0], 1.0, atol=0.01)  # outward, radial


def test_min_norm_in_hull():
    assert min_norm_in_hull(np.array([[3.0, 4.0]])) == pytest.approx(5.0)
    assert min_norm_in_hull(np.array([[1.0, 0.0], [-1.0, 0.0]])) == pytest.approx(0.0, abs=1e-12)
    theta = 0.7
    two = np.array([[1.0, 0, 0], [np.cos(theta), np.sin(theta), 0]])
    assert min_norm_in_hull(two) == pytest.approx(np.cos(theta / 2))
    # against a dense grid of convex weights
    pts = np.random.default_rng(1).normal(size=(3, 3)) + [2.0, 0, 0]
    a = np.linspace(0, 1, 401)
    wa, wb = np.meshgrid(a, a)
    ok = wa + wb <= 1
    weights = np.stack([wa[ok], wb[ok], 1 - wa[ok] - wb[ok]], axis=1)
    brute = np.linalg.norm(weights @ pts, axis=1).min()
    assert min_norm_in_hull(pts) == pytest.approx(brute, abs=2e-3)
    assert min_norm_in_hull(pts) <= brute + 1e-12


def _finger(normal, at):
    """One triangle whose outward normal is ``normal``, its first vertex at ``at``."""
    normal = np.asarray(normal, float) / np.linalg.norm(normal)
    t1 = np.cross(normal, [0.3, 0.5, 0.7])
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(normal, t1)
    return np.array([at, at + 0.01 * t1, at + 0.01 * t2])


def test_graspit_measure_of_known_normals():
    normals = [[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0], [0, 0, -1.0]]
    fingers = [_finger(n, 0.1 * k * np.ones(3)) for k, n in enumerate(normals)]
    verts = np.concatenate(fingers)
    faces = np.arange(len(verts)).reshape(-1, 3)
    groups = tuple(np.arange(3 * k, 3 * k + 3) for k in range(len(fingers)))
    touching = verts[::3] + [0.001, 0, 0]  # an object vertex 1 mm from each finger's first vertex
    assert graspit_measure(verts, faces, touching, groups) == pytest.approx(0.0, abs=1e-12)
    # fingers 2 and 3 alone: normals +y and +z, 90 degrees apart -> cos(45 degrees)
    assert graspit_measure(verts, faces, touching[[2, 3]], groups) == pytest.approx(np.cos(np.pi / 4))
    assert graspit_measure(verts, faces, touching[:1] + 1.0, groups) is None  # no finger within 4 mm
    assert graspit_measure(verts, faces, verts[:1] + [0.0041, 0, 0], groups) is None  # 4.1 mm: not touching


def test_bad_input():
    with pytest.raises(ValueError, match="wrenches: expected shape"):
        q1_from_wrenches(np.zeros((10, 5)))
    with pytest.raises(ValueError, match="radius_m > 0"):
        friction_cone_wrenches(np.zeros((1, 3)), np.ones((1, 3)), np.zeros(3), 0.0)
    with pytest.raises(ValueError, match="hand_labels, inside"):
        grasp_contacts(np.zeros((4, 3)), np.zeros(3, int), build_surface_index(np.eye(3), np.array([[0, 1, 2]])),
                       np.zeros(4, bool))


def test_a_part_deep_inside_still_gives_its_surface_contact(ball):
    # a pad 1 cm inside the sphere: farther than 4 mm from the surface, but inside, so it touches
    verts, _, labels = _custom_hand(np.array([[0.02, 0, 0]]))
    c = grasp_contacts(verts, labels, ball.surface, ball.inside(verts))
    assert c.parts.tolist() == [0]
    assert np.isfinite(c.points).all()
    np.testing.assert_allclose(np.linalg.norm(c.points, axis=1), 0.03, atol=5e-4)
