"""Tests of the bundled YCB object library and of user object folders (no coacd on real objects)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull

from graspeval.assets.objects import (
    DEXYCB_OBJECT_IDS,
    ObjectFileError,
    ObjectLibrary,
    UnknownObjectError,
)
from graspeval.paths import OBJECTS_DIR
from graspeval.geometry.decompose import DecomposeConfig, mesh_hash

SUMMARY_KEYS = {"id", "name", "proxy", "source", "vertices", "faces", "watertight", "volume_cm3", "convex_parts"}


@pytest.fixture(scope="module")
def library():
    return ObjectLibrary()


def test_library_holds_the_21_dexycb_objects_in_order(library):
    assert len(DEXYCB_OBJECT_IDS) == 21
    assert library.ids() == DEXYCB_OBJECT_IDS
    proxies = [oid for oid in library.ids() if library.get(oid).proxy]
    assert len(proxies) == 11
    real = set(library.ids()) - set(proxies)
    assert real == set(DEXYCB_OBJECT_IDS[:9]) | {"035_power_drill"}


@pytest.mark.parametrize("object_id", DEXYCB_OBJECT_IDS)
def test_object_mesh_is_in_metres_and_metadata_matches(library, object_id):
    obj = library.get(object_id)
    assert obj.vertices.dtype == np.float64 and obj.vertices.shape[1] == 3
    assert obj.faces.dtype == np.int32 and obj.faces.max() < len(obj.vertices)
    extent = obj.vertices.max(axis=0) - obj.vertices.min(axis=0)
    assert 0.02 <= extent.max() <= 0.40
    mesh = trimesh.Trimesh(obj.vertices, obj.faces, process=False)
    assert obj.meta["n_vertices"] == len(obj.vertices) and obj.meta["n_faces"] == len(obj.faces)
    assert obj.watertight == bool(mesh.is_watertight and mesh.is_winding_consistent)
    assert obj.volume_cm3 == pytest.approx(mesh.volume * 1e6, rel=1e-3)
    assert obj.mass_kg is not None and 0.01 < obj.mass_kg < 2.0
    assert obj.meta["frame"] and obj.licence and obj.source
    if obj.proxy:
        assert obj.watertight and obj.volume_cm3 > 0
        assert obj.texture_path is None and len(obj.meta["colour"]) == 3
        assert len(obj.faces) <= 4000
    else:
        assert obj.texture_path is not None and obj.texture_path.is_file()
        assert obj.uv is not None and obj.uv.uv_faces.shape == obj.faces.shape
        assert obj.uv.uv.min() >= 0.0 and obj.uv.uv.max() <= 1.0


@pytest.mark.parametrize("object_id", DEXYCB_OBJECT_IDS)
def test_committed_decomposition_matches_mesh_and_is_convex(library, object_id):
    obj = library.get(object_id)
    record = json.loads((OBJECTS_DIR / object_id / "convex.json").read_text())
    assert record["mesh_hash"] == mesh_hash(obj.vertices, obj.faces) == obj.meta["mesh_hash"]
    assert record["config"] == DecomposeConfig().to_dict()
    parts = obj.committed_convex_parts()
    assert parts is not None and len(parts) == record["n_parts"]
    total = 0.0
    for part in parts:
        assert 4 <= part.n_vertices <= 64
        hull = ConvexHull(part.vertices)
        # every stored vertex is a hull vertex, so the stored part is its own convex hull
        assert len(hull.vertices) == part.n_vertices
        assert trimesh.Trimesh(part.vertices, part.faces, process=False).volume == pytest.approx(hull.volume, rel=1e-4)
        total += hull.volume
    if obj.watertight:
        assert 0.5 < total / (obj.volume_cm3 * 1e-6) < 3.0


def test_summary_rows_list_every_object_without_coacd(library, monkeypatch):
    import coacd

    monkeypatch.setattr(coacd, "run_coacd", lambda *a, **k: pytest.fail("listing ran coacd"))
    rows = ObjectLibrary().summary_rows()
    assert [r["id"] for r in rows] == list(DEXYCB_OBJECT_IDS)
    for row in rows:
        assert set(row) == SUMMARY_KEYS
        assert row["convex_parts"] >= 1
    json.dumps(rows)


def test_unknown_id_names_it_and_lists_close_matches(library):
    with pytest.raises(UnknownObjectError) as info:
        library.get("025_mugg")
    message = str(info.value)
    assert "025_mugg" in message and "025_mug" in message
    assert isinstance(info.value, KeyError)
    with pytest.raises(UnknownObjectError, match="061_foam_brick"):
        library.get("foam")
    with pytest.raises(UnknownObjectError, match="close matches: none"):
        library.get("zzzzzz")


def _write_box(path, size_m):
    trimesh.creation.box([size_m, size_m / 2, size_m / 3]).export(path)


def test_user_folder_adds_an_object_and_caches_its_parts(tmp_path, monkeypatch):
    import coacd

    objects = tmp_path / "objects"
    objects.mkdir()
    _write_box(objects / "my_box.obj", 0.05)
    cache = tmp_path / "cache"
    lib = ObjectLibrary(objects, cache_dir=cache)
    assert "my_box" in lib and "025_mug" in lib
    assert lib.ids()[:21] == DEXYCB_OBJECT_IDS and lib.ids()[-1] == "my_box"
    box = lib.get("my_box")
    assert box.watertight and box.volume_cm3 == pytest.approx(50 * 25 * 50 / 3 / 1000, rel=1e-6)
    assert box.mass_kg is None and not box.proxy
    row = [r for r in lib.summary_rows() if r["id"] == "my_box"][0]
    assert row["convex_parts"] is None  # not decomposed yet, and listing does not decompose
    calls = []
    monkeypatch.setattr(coacd, "run_coacd", lambda mesh, **kw: calls.append(1) or [(box.vertices, box.faces)])
    assert len(lib.convex_parts("my_box")) == 1
    assert len(ObjectLibrary(objects, cache_dir=cache).convex_parts("my_box")) == 1
    assert len(calls) == 1
    assert [r for r in ObjectLibrary(objects, cache_dir=cache).summary_rows() if r["id"] == "my_box"][0][
        "convex_parts"] == 1


def test_user_ycb_tree_overrides_a_bundled_object(tmp_path):
    tree = tmp_path / "ycb" / "025_mug" / "google_16k"
    tree.mkdir(parents=True)
    _write_box(tree / "textured.obj", 0.08)
    lib = ObjectLibrary(tmp_path / "ycb", cache_dir=tmp_path / "cache")
    mug = lib.get("025_mug")
    assert len(mug.vertices) == 8 and mug.mass_kg == pytest.approx(0.118)
    assert lib.is_user_object("025_mug") and not lib.is_user_object("024_bowl")


def test_millimetre_mesh_is_rejected_naming_the_file(tmp_path):
    _write_box(tmp_path / "big_box.stl", 50.0)
    lib = ObjectLibrary(tmp_path, cache_dir=tmp_path / "cache")
    with pytest.raises(ObjectFileError, match=r"big_box\.stl.*millimetres"):
        lib.get("big_box")


def test_cache_dir_follows_environment(tmp_path, monkeypatch):
    from graspeval.assets.objects import default_cache_dir

    monkeypatch.setenv("UVGRASP_CACHE_DIR", str(tmp_path / "c"))
    assert default_cache_dir() == tmp_path / "c"
    monkeypatch.delenv("UVGRASP_CACHE_DIR")
    assert default_cache_dir().parts[-3:] == (".cache", "uvgrasp", "convex")


@pytest.mark.parametrize("object_id", ["002_master_chef_can", "009_gelatin_box", "006_mustard_bottle"])
def test_uv_reads_the_texture_bottom_left(object_id):
    # The scans' textures have large black padding (30-48 % of the image); UVs read in the documented
    # bottom-left convention must land on the painted part. Read top-down, 13-56 % land in the padding.
    from PIL import Image

    obj = ObjectLibrary().get(object_id)
    tex = np.asarray(Image.open(obj.texture_path).convert("RGB")).astype(int)
    h, w = tex.shape[:2]
    rows = np.clip(((1.0 - obj.uv.uv[:, 1]) * h).astype(int), 0, h - 1)
    cols = np.clip((obj.uv.uv[:, 0] * w).astype(int), 0, w - 1)
    black = tex[rows, cols].sum(axis=1) < 30
    assert black.mean() < 0.01


def _outside_hulls_m(points: np.ndarray, parts, bound_m: float) -> np.ndarray:
    """Exact distance from each point to the union of convex parts (0 inside one of them), for the
    points within ``bound_m`` of some part; inf for the others (parts farther are pruned by their box)."""
    from graspeval.geometry.distance import build_surface_index, surface_distance

    outside = np.ones(len(points), bool)
    for part in parts:
        eq = ConvexHull(part.vertices).equations
        outside &= (points @ eq[:, :3].T + eq[:, 3]).max(axis=1) > 1e-9
    dist = np.where(outside, np.inf, 0.0)
    idx = np.flatnonzero(outside)
    for part in parts:
        lo, hi = part.vertices.min(axis=0) - bound_m, part.vertices.max(axis=0) + bound_m
        near = idx[((points[idx] >= lo) & (points[idx] <= hi)).all(axis=1)]
        if len(near):
            d = surface_distance(points[near], build_surface_index(part.vertices, part.faces)).distance
            dist[near] = np.minimum(dist[near], d)
    return dist


@pytest.mark.parametrize("object_id", DEXYCB_OBJECT_IDS)
def test_convex_parts_follow_the_surface(object_id):
    # Hulls are reduced to 64 vertices greedily; with coacd's own decimation the boxes' surfaces stood
    # up to 12 mm outside their hulls, so a hand touching a box could miss it in the simulation.
    lib = ObjectLibrary()
    obj = lib.get(object_id)
    dist = _outside_hulls_m(obj.vertices, lib.convex_parts(object_id), bound_m=0.002)
    assert dist.max() < 0.002, f"{object_id}: a mesh vertex lies {dist.max() * 1e3:.2f} mm outside every hull"


def test_an_empty_library_is_an_error_naming_the_folder(tmp_path):
    with pytest.raises(ObjectFileError, match=r"object library is empty: .*" + tmp_path.name):
        ObjectLibrary(bundled_dir=tmp_path / "missing")
    (tmp_path / "user").mkdir()
    with pytest.raises(ObjectFileError, match=r"and no mesh in .*user"):
        ObjectLibrary(tmp_path / "user", bundled_dir=tmp_path)


def test_a_user_folder_alone_is_a_library(tmp_path):
    trimesh.creation.box((0.05, 0.05, 0.05)).export(tmp_path / "my_box.stl")
    lib = ObjectLibrary(tmp_path, cache_dir=tmp_path / "cache", bundled_dir=tmp_path / "missing")
    assert lib.ids() == ("my_box",)


def test_unreadable_object_metadata_names_the_file(tmp_path):
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "meta.json").write_text("{not json")
    lib = ObjectLibrary(bundled_dir=tmp_path)
    with pytest.raises(ObjectFileError, match=r"broken/meta.json: object library cannot be read"):
        lib.summary_rows()
