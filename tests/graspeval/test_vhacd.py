"""Tests of the obman-vhacd mode: pybullet V-HACD with the reference parameters, cached per object."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from graspeval.physics import vhacd
from graspeval.physics.vhacd import VhacdConfig, vhacd_cache_path, vhacd_decompose, vhacd_parts


def _l_shape():
    """An L of two 2 cm boxes: concave, so V-HACD may split it; tiny, so it runs in well under a second."""
    a = trimesh.creation.box((0.04, 0.02, 0.02))
    b = trimesh.creation.box((0.02, 0.02, 0.04))
    b.apply_translation([-0.01, 0.0, 0.02])
    mesh = trimesh.util.concatenate([a, b])
    return np.asarray(mesh.vertices), np.asarray(mesh.faces)


def test_reference_parameters():
    assert VhacdConfig().to_dict() == {
        "resolution": 1000, "concavity": 0.001, "planeDownsampling": 4, "convexhullDownsampling": 4,
        "alpha": 0.05, "beta": 0.0, "maxNumVerticesPerCH": 64, "minVolumePerCH": 1e-4}


def test_parts_are_closed_convex_hulls_within_the_mesh_bounds():
    v, f = _l_shape()
    parts = vhacd_decompose(v, f)
    assert parts
    for part in parts:
        assert part.n_vertices <= 64
        hull = trimesh.Trimesh(part.vertices, part.faces)
        assert hull.is_watertight and hull.volume > 0
        assert np.all(part.vertices >= v.min(0) - 2e-3) and np.all(part.vertices <= v.max(0) + 2e-3)


def test_cached_once_then_read_back(tmp_path, monkeypatch):
    v, f = _l_shape()
    first = vhacd_parts(v, f, cache_dir=tmp_path)
    path = vhacd_cache_path(tmp_path, v, f)
    assert path.is_file() and [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary left

    def boom(*args, **kwargs):
        raise AssertionError("V-HACD ran although the decomposition is cached")

    monkeypatch.setattr(vhacd, "vhacd_decompose", boom)
    again = vhacd_parts(v, f, cache_dir=tmp_path)
    assert len(again) == len(first)
    for a, b in zip(first, again):
        # the fresh parts are returned as stored, so cold and warm runs simulate the same bytes
        assert a.vertices.tobytes() == b.vertices.tobytes() and a.faces.tobytes() == b.faces.tobytes()


def test_key_depends_on_parameters_mesh_and_pybullet_version(tmp_path, monkeypatch):
    v, f = _l_shape()
    base = vhacd_cache_path(tmp_path, v, f)
    assert vhacd_cache_path(tmp_path, v, f, VhacdConfig(resolution=2000)) != base
    assert vhacd_cache_path(tmp_path, v * 1.01, f) != base
    monkeypatch.setattr(vhacd, "pybullet_version", lambda: "0.0.0")
    assert vhacd_cache_path(tmp_path, v, f) != base


def test_corrupt_cache_entry_is_recomputed(tmp_path):
    v, f = _l_shape()
    path = vhacd_cache_path(tmp_path, v, f)
    path.write_bytes(b"not an npz")
    assert vhacd_parts(v, f, cache_dir=tmp_path)
    assert path.stat().st_size > 100


def test_sd_in_obman_vhacd_mode(tmp_path, monkeypatch):
    from sd_samples import write_placements

    from graspeval.sd import SDRunConfig, run_sd

    monkeypatch.setenv("UVGRASP_CACHE_DIR", str(tmp_path / "cache"))
    pred = write_placements(tmp_path / "pred.npz", 2, seed=1, objects=("061_foam_brick",))
    doc = run_sd(pred, tmp_path / "run", SDRunConfig(protocol="obman-vhacd", engines=("pybullet",), progress=False))
    assert doc["protocol"]["simulation"]["name"] == "obman-vhacd" and doc["n_sim_failed"] == 0
    assert doc["sd_cm"] is not None and doc["sd_mujoco_cm"] is None
    assert any(p.name.startswith("vhacd-") for p in (tmp_path / "cache").iterdir())
    with pytest.raises(ValueError, match="protocol"):
        run_sd(pred, tmp_path / "bad", SDRunConfig(protocol="vhacd"))
