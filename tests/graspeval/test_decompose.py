"""Tests of graspeval.geometry.decompose: coacd on a tiny L-shape, the cache, atomic writes."""

from __future__ import annotations

import dataclasses

import coacd
import numpy as np
import pytest
import trimesh

from graspeval import files
from graspeval.geometry import decompose as dec
from graspeval.geometry.decompose import DecomposeConfig, reduce_hull


@pytest.fixture(scope="module")
def l_shape():
    """An L of two 10 x 2 x 2 cm boxes, watertight, metres."""
    a = trimesh.creation.box([0.10, 0.02, 0.02])
    a.apply_translation([0.05, 0.01, 0.01])
    b = trimesh.creation.box([0.02, 0.10, 0.02])
    b.apply_translation([0.01, 0.05, 0.01])
    mesh = trimesh.boolean.union([a, b], engine="manifold")
    assert mesh.is_watertight
    return np.asarray(mesh.vertices), np.asarray(mesh.faces, dtype=np.int32)


@pytest.fixture(scope="module")
def l_parts(l_shape):
    return dec.decompose(*l_shape, dec.DecomposeConfig())


def test_config_defaults_follow_protocol():
    cfg = dec.DecomposeConfig()
    assert cfg.decimate is True and cfg.max_ch_vertex == 64 and cfg.seed == 0
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.threshold = 0.1  # type: ignore[misc]


def test_decompose_l_shape_gives_convex_hulls_covering_it(l_shape, l_parts):
    verts, faces = l_shape
    assert len(l_parts) >= 2  # an L is not convex
    total = 0.0
    for part in l_parts:
        assert part.n_vertices <= 64
        hull = trimesh.Trimesh(part.vertices, part.faces, process=False)
        assert hull.is_watertight and hull.volume > 0
        assert hull.is_convex
        total += hull.volume
    volume = trimesh.Trimesh(verts, faces).volume
    assert 0.9 * volume < total < 1.3 * volume


def test_decompose_is_deterministic(l_shape, l_parts):
    again = dec.decompose(*l_shape, dec.DecomposeConfig())
    assert len(again) == len(l_parts)
    for a, b in zip(again, l_parts):
        np.testing.assert_array_equal(a.vertices, b.vertices)


def test_bad_input_raises_value_error_naming_key():
    with pytest.raises(ValueError, match="vertices"):
        dec.mesh_hash(np.zeros((5, 2)), np.zeros((4, 3), dtype=np.int32))
    with pytest.raises(ValueError, match="faces"):
        dec.mesh_hash(np.zeros((5, 3)), np.full((4, 3), 9, dtype=np.int32))


def test_hull_too_large_raises_decomposition_error(l_shape, monkeypatch):
    rng = np.random.default_rng(0)
    sphere = rng.normal(size=(200, 3))
    sphere /= np.linalg.norm(sphere, axis=1, keepdims=True)
    monkeypatch.setattr(coacd, "run_coacd", lambda mesh, **kw: [(sphere, np.zeros((1, 3), int))])
    with pytest.raises(dec.DecompositionError, match="max_ch_vertex"):
        dec.decompose(*l_shape, dec.DecomposeConfig(hull_reduction="coacd"))
    # The default greedy reduction brings the same hull down to the limit instead.
    (part,) = dec.decompose(*l_shape, dec.DecomposeConfig())
    assert part.n_vertices == 64


def test_coacd_failure_is_typed(l_shape, monkeypatch):
    def boom(mesh, **kw):
        raise RuntimeError("inner failure")

    monkeypatch.setattr(coacd, "run_coacd", boom)
    with pytest.raises(dec.DecompositionError, match="inner failure"):
        dec.decompose(*l_shape, dec.DecomposeConfig())


def test_mesh_hash_is_stable_across_float_width(l_shape):
    verts, faces = l_shape
    h32 = dec.mesh_hash(verts.astype(np.float32), faces)
    assert h32 == dec.mesh_hash(verts.astype(np.float32).astype(np.float64), faces.astype(np.int64))
    moved = verts.copy()
    moved[0, 0] += 1e-4
    assert dec.mesh_hash(moved, faces) != h32


def test_pack_unpack_round_trip(l_parts):
    back = dec.unpack_parts(dec.pack_parts(l_parts))
    assert len(back) == len(l_parts)
    for a, b in zip(back, l_parts):
        np.testing.assert_allclose(a.vertices, b.vertices, atol=1e-7)
        np.testing.assert_array_equal(a.faces, b.faces)


@pytest.fixture()
def counting_coacd(monkeypatch, l_parts):
    """Replace coacd.run_coacd by a counter returning the L-shape's parts (fast)."""
    calls = []

    def fake(mesh, **kwargs):
        calls.append(kwargs)
        return [(p.vertices, p.faces) for p in l_parts]

    monkeypatch.setattr(coacd, "run_coacd", fake)
    return calls


def test_cache_hit_does_not_call_coacd(l_shape, tmp_path, counting_coacd):
    cfg = dec.DecomposeConfig()
    first = dec.load_or_decompose(*l_shape, cfg, tmp_path)
    second = dec.load_or_decompose(*l_shape, cfg, tmp_path)
    assert len(counting_coacd) == 1
    # Greedy reduction: coacd returns full hulls, reduced to max_ch_vertex afterwards.
    assert counting_coacd[0]["max_ch_vertex"] == 64 and counting_coacd[0]["decimate"] is False
    assert len(first) == len(second)
    for a, b in zip(first, second):  # a fresh decomposition is exactly what the cache gives back
        assert a.vertices.dtype == b.vertices.dtype and a.faces.dtype == b.faces.dtype
        assert a.vertices.tobytes() == b.vertices.tobytes() and a.faces.tobytes() == b.faces.tobytes()
    files = list(tmp_path.iterdir())
    assert len(files) == 1 and files[0].suffix == ".npz"
    assert dec.find_cached(*l_shape, cfg, tmp_path) is not None


def test_cache_key_changes_with_config_and_version(l_shape, tmp_path, counting_coacd, monkeypatch):
    digest = dec.mesh_hash(*l_shape)
    base = dec.cache_key(digest, dec.DecomposeConfig())
    assert base != dec.cache_key(digest, dec.DecomposeConfig(threshold=0.1))
    assert base != dec.cache_key(digest, dec.DecomposeConfig(seed=1))
    dec.load_or_decompose(*l_shape, dec.DecomposeConfig(), tmp_path)
    dec.load_or_decompose(*l_shape, dec.DecomposeConfig(threshold=0.1), tmp_path)
    assert len(counting_coacd) == 2
    monkeypatch.setattr(dec, "coacd_version", lambda: "0.0.0-other")
    assert dec.cache_key(digest, dec.DecomposeConfig()) != base
    assert dec.find_cached(*l_shape, dec.DecomposeConfig(), tmp_path) is None


def test_write_failure_leaves_no_partial_file(l_shape, tmp_path, counting_coacd, monkeypatch):
    def broken_savez(path, **arrays):
        with open(path, "wb") as fh:
            fh.write(b"PK\x03\x04 partial")
        raise OSError("disk full")

    monkeypatch.setattr(dec.np, "savez", broken_savez)
    with pytest.raises(OSError, match="disk full"):
        dec.load_or_decompose(*l_shape, dec.DecomposeConfig(), tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_interrupted_rename_leaves_no_file(l_shape, tmp_path, counting_coacd, monkeypatch):
    def no_replace(src, dst):
        raise KeyboardInterrupt

    monkeypatch.setattr(files.os, "replace", no_replace)
    with pytest.raises(KeyboardInterrupt):
        dec.load_or_decompose(*l_shape, dec.DecomposeConfig(), tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_corrupt_cache_entry_is_recomputed(l_shape, tmp_path, counting_coacd):
    cfg = dec.DecomposeConfig()
    path = dec.cache_path(tmp_path, *l_shape, cfg)
    path.write_bytes(b"not an npz")
    parts = dec.load_or_decompose(*l_shape, cfg, tmp_path)
    assert len(counting_coacd) == 1 and len(parts) >= 2
    assert dec.find_cached(*l_shape, cfg, tmp_path) is not None


def _outside_distance(points: np.ndarray, hull_points: np.ndarray) -> np.ndarray:
    """Distance of each point beyond the supporting planes of the hull of ``hull_points`` (0 inside)."""
    from scipy.spatial import ConvexHull

    eq = ConvexHull(hull_points).equations
    return np.maximum((points @ eq[:, :3].T + eq[:, 3]).max(axis=1), 0.0)


def test_reduce_hull_recovers_a_box_exactly():
    rng = np.random.default_rng(0)
    corners = np.array([[x, y, z] for x in (0, 0.1) for y in (0, 0.05) for z in (0, 0.2)], float)
    face_points = rng.uniform(0, 1, (500, 3)) * [0.1, 0.05, 0.2]
    face_points[np.arange(500), rng.integers(0, 3, 500)] = 0.0  # on three of the faces
    reduced = reduce_hull(np.vstack([corners, face_points]), 8)
    assert len(reduced) == 8
    np.testing.assert_allclose(np.sort(reduced, axis=0), np.sort(corners, axis=0))


def test_reduce_hull_is_closer_than_a_random_subset():
    rng = np.random.default_rng(1)
    sphere = rng.normal(size=(2000, 3))
    sphere /= np.linalg.norm(sphere, axis=1, keepdims=True)
    for k in (16, 64):
        reduced = reduce_hull(sphere, k)
        assert len(reduced) == k
        assert all((np.abs(sphere - r).sum(axis=1) < 1e-12).any() for r in reduced)  # a subset
        greedy_err = _outside_distance(sphere, reduced).max()
        random_err = _outside_distance(sphere, sphere[rng.choice(2000, k, replace=False)]).max()
        assert greedy_err < random_err
    assert _outside_distance(sphere, reduce_hull(sphere, 64)).max() < _outside_distance(sphere, reduce_hull(sphere, 16)).max()


def test_reduce_hull_rejects_too_few_vertices():
    with pytest.raises(ValueError, match="max_vertices"):
        reduce_hull(np.eye(3), 3)


def test_greedy_reduction_asks_coacd_for_full_hulls():
    assert DecomposeConfig().coacd_kwargs()["decimate"] is False
    assert "hull_reduction" not in DecomposeConfig().coacd_kwargs()
    assert DecomposeConfig(hull_reduction="coacd").coacd_kwargs()["decimate"] is True
    with pytest.raises(ValueError, match="hull_reduction"):
        DecomposeConfig(hull_reduction="magic").coacd_kwargs()
