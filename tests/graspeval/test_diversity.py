"""Tests of HALO's grasp diversity: canonical joints, seeded k-means, entropy and cluster size."""

import numpy as np
import pytest

from graspeval.metrics.diversity import canonical_joints, diversity, diversity_from_centres


def _rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def _hands(n, rng, spread=3.0):
    return rng.normal(scale=spread, size=(n, 21, 3))


def test_canonical_frame():
    rng = np.random.default_rng(0)
    c = canonical_joints(_hands(4, rng))
    np.testing.assert_allclose(c[:, 0], 0.0, atol=1e-12)  # wrist at the origin
    np.testing.assert_allclose(c[:, 9, [0, 2]], 0.0, atol=1e-12)  # middle MCP on the y axis ...
    assert (c[:, 9, 1] < 0).all()  # ... towards -y
    np.testing.assert_allclose(c[:, 5, 2], 0.0, atol=1e-12)  # index MCP in the xy plane (normal along z)
    assert (c[:, 5, 0] > 0).all()  # (middle x index) along +z puts the index on +x


def test_canonical_joints_ignore_the_global_pose():
    rng = np.random.default_rng(1)
    hands = _hands(5, rng)
    moved = np.stack([h @ _rotation(rng).T + rng.normal(size=3) for h in hands])
    np.testing.assert_allclose(canonical_joints(moved), canonical_joints(hands), atol=1e-10)
    mirrored = hands * [1.0, -1.0, 1.0]
    np.testing.assert_allclose(canonical_joints(mirrored, "left"), canonical_joints(hands), atol=1e-10)


def test_twenty_separate_grasp_kinds_give_log20():
    rng = np.random.default_rng(2)
    kinds = _hands(20, rng, spread=5.0)
    hands = np.repeat(kinds, 6, axis=0) + rng.normal(scale=1e-3, size=(120, 21, 3))
    x = canonical_joints(hands).reshape(120, -1)
    d = diversity_from_centres(x, x[::6])  # started from one grasp of each kind: every grasp near its kind
    assert d.entropy == pytest.approx(np.log(20), abs=1e-12)
    assert d.cluster_cm < 0.05  # noise of 1e-3 cm per coordinate, 63 coordinates
    assert (d.n_grasps, d.n_clusters) == (120, 20)
    seeded = diversity(hands, seed=0)  # random starts may merge kinds (k-means' local minima), never exceed
    assert np.log(10) < seeded.entropy <= np.log(20) + 1e-12


def test_identical_grasps_have_no_diversity():
    hands = np.repeat(_hands(1, np.random.default_rng(3)), 30, axis=0)
    d = diversity(hands)
    assert (d.entropy, d.cluster_cm, d.n_clusters) == (0.0, 0.0, 1)  # empty centres are dropped


def test_seeded_and_equal_to_one_run_from_the_same_centres():
    rng = np.random.default_rng(4)
    hands = _hands(60, rng)
    assert diversity(hands, seed=7) == diversity(hands, seed=7)
    x = canonical_joints(hands).reshape(60, -1)
    start = x[np.random.RandomState(5).choice(60, size=20, replace=False)]
    one = diversity(hands, seed=5, restarts=1)
    assert diversity_from_centres(x, start) == one


def test_bad_input():
    with pytest.raises(ValueError, match="at least 20 grasps"):
        diversity(np.zeros((19, 21, 3)))
    with pytest.raises(ValueError, match="joints: expected shape"):
        canonical_joints(np.zeros((3, 16, 3)))
