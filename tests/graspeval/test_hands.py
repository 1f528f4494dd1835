"""Tests for graspeval.assets.hands: model data validation, topologies, FreiHAND joint order, loading."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from graspeval import paths
from graspeval.assets import hands
from graspeval.assets.hand_model import FREIHAND_JOINT_NAMES, MANO_TO_FREIHAND
from graspeval.assets.hands import KNOWN_HAND_MODELS, hand_model_from_npz, load_hand_model, load_topology
from graspeval.assets.mano import MANO_JOINT_NAMES
from graspeval.assets.toyhand import toy_hand_arrays, toy_hand_model, write_toy_hand

REAL = {side: paths.HANDS_DIR / f"openhand_{side}.npz" for side in ("right", "left")}
needs_real = pytest.mark.skipif(
    not all(p.is_file() for p in REAL.values()),
    reason="assets/hands/openhand_{right,left}.npz not built yet (scripts/build_openhand.py)",
)


@pytest.fixture(autouse=True)
def _fresh_cache():
    hands._load_cached.cache_clear()
    hands._topology_cached.cache_clear()
    yield
    hands._load_cached.cache_clear()
    hands._topology_cached.cache_clear()


def test_mano_to_freihand_matches_joint_names():
    names = MANO_JOINT_NAMES + ("thumb4", "index4", "middle4", "ring4", "little4")
    assert sorted(MANO_TO_FREIHAND.tolist()) == list(range(21))
    assert tuple(names[i] for i in MANO_TO_FREIHAND) == FREIHAND_JOINT_NAMES
    assert FREIHAND_JOINT_NAMES[:5] == ("wrist", "thumb1", "thumb2", "thumb3", "thumb4")
    assert not MANO_TO_FREIHAND.flags.writeable


def test_joints_from_vertices_in_freihand_order():
    model = toy_hand_model()
    topo = model.topology()
    rng = np.random.default_rng(0)
    verts = model.v_template[None] + 0.01 * rng.standard_normal((3, model.n_verts, 3))
    joints = topo.joints_from_vertices(verts)
    assert joints.shape == (3, 21, 3)
    # slow reference: regress each MANO joint, append the tips, reorder by names
    for n in range(3):
        mano = {name: model.J_regressor[j] @ verts[n] for j, name in enumerate(MANO_JOINT_NAMES)}
        for finger, tip in zip(("thumb", "index", "middle", "ring", "little"), model.tip_vertex_ids):
            mano[f"{finger}4"] = verts[n, tip]
        expected = np.array([mano[name] for name in FREIHAND_JOINT_NAMES])
        np.testing.assert_allclose(joints[n], expected, atol=1e-12)
    with pytest.raises(ValueError, match=rf"verts: expected shape \(N, {model.n_verts}, 3\), got \({model.n_verts}, 3\)"):
        topo.joints_from_vertices(verts[0])


def test_toy_model_is_consistent():
    for side in ("right", "left"):
        model = toy_hand_model(side, with_posedirs=True, with_pca=True)
        closed = trimesh.Trimesh(model.v_template, model.faces_closed, process=False)
        assert closed.is_watertight and closed.is_winding_consistent and closed.volume > 0
        assert len(model.faces_closed) == len(model.faces) + 2  # the 4-vertex wrist loop
        assert not model.v_template.flags.writeable
        np.testing.assert_allclose(model.J_regressor.sum(axis=1), 1.0)
    with pytest.raises(AttributeError):
        model.name = "other"


def test_npz_round_trip_and_loading(tmp_path, monkeypatch):
    monkeypatch.setattr(paths, "HANDS_DIR", tmp_path)
    for side in ("right", "left"):
        write_toy_hand(tmp_path / f"openhand_{side}.npz", side, name=f"openhand-{side}", with_posedirs=True)
    model = load_hand_model("openhand-left")
    assert model.name == "openhand-left" and model.side == "left"
    assert model.source == str(tmp_path / "openhand_left.npz")
    assert model.posedirs.shape == (model.n_verts * 3, 135)
    assert load_hand_model("openhand-left") is model  # cached
    topo = load_topology("openhand-right")
    assert load_topology("openhand-right") is topo
    assert topo.name == "openhand-right" and topo.faces_closed.dtype == np.int32


def test_unknown_and_missing_models(tmp_path, monkeypatch):
    with pytest.raises(ValueError, match=r"hand model: expected one of \['openhand-right'.*got 'mano'"):
        load_hand_model("mano")
    monkeypatch.setattr(paths, "HANDS_DIR", tmp_path)
    with pytest.raises(FileNotFoundError, match="build_openhand.py"):
        load_hand_model("openhand-right")
    write_toy_hand(tmp_path / "openhand_right.npz", "right")  # name stays toyhand-right
    with pytest.raises(ValueError, match="name/side: expected 'openhand-right'/'right', got 'toyhand-right'"):
        load_hand_model("openhand-right")


@pytest.mark.parametrize(
    "key, change, message",
    [
        ("weights", lambda a: a[:, :15], r"weights: expected shape \(166, 16\), got \(166, 15\)"),
        ("weights", lambda a: a * 2, "weights: expected rows summing to 1, got 2.0"),
        ("faces", lambda a: a + 1000, r"faces: expected indices in \[0, 165\]"),
        ("J_regressor", lambda a: a.T, r"J_regressor: expected shape \(16, 166\)"),
        ("parents", lambda a: a[::-1].copy(), "parents: expected -1 for the root"),
        ("shapedirs", lambda a: a[:, :2], r"shapedirs: expected shape \(166, 3, \*\)"),
        ("tip_vertex_ids", lambda a: a[:4], r"tip_vertex_ids: expected shape \(5,\)"),
        ("ft", lambda a: a[:-1], r"ft: expected shape \(306, 3\)"),
    ],
)
def test_invalid_npz_names_file_and_key(tmp_path, key, change, message):
    arrays = toy_hand_arrays("right")
    arrays[key] = change(arrays[key])
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    with pytest.raises(ValueError, match=rf"{path}: {message}"):
        hand_model_from_npz(path)


def test_missing_npz_key(tmp_path):
    arrays = toy_hand_arrays("right")
    del arrays["faces_closed"]
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(ValueError, match=r"bad.npz: missing keys \['faces_closed'\]"):
        hand_model_from_npz(tmp_path / "bad.npz")


def test_known_names():
    assert KNOWN_HAND_MODELS == ("openhand-right", "openhand-left", "mano-right", "mano-left")


@needs_real
@pytest.mark.parametrize("name", ["openhand-right", "openhand-left"])
def test_real_openhand_loads(name):
    model = load_hand_model(name)
    topo = load_topology(name)
    assert model.name == name and model.joint_names and model.n_shape > 0
    closed = trimesh.Trimesh(model.v_template, model.faces_closed, process=False)
    assert closed.is_watertight and closed.is_winding_consistent and closed.volume > 0
    assert closed.vertices.shape[0] == model.n_verts  # capping added no vertex
    np.testing.assert_allclose(model.J_regressor.sum(axis=1), 1.0, atol=1e-5)
    assert model.J_regressor.min() >= 0
    joints = topo.joints_from_vertices(model.v_template[None])[0]
    np.testing.assert_allclose(joints[[4, 8, 12, 16, 20]], model.v_template[model.tip_vertex_ids])
    extent = np.ptp(model.v_template, axis=0).max()
    assert 0.12 < extent < 0.30, f"hand extent {extent} m: expected metres"
