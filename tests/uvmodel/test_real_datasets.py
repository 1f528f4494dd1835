"""FreiHAND / HO3D / DexYCB as RGB2UV training data: the atlas generated for MANO's topology, the readers'
samples (frames, contact against an analytic box), the clear refusals, and `uvmodel train rgb2uv --dataset`."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh
from typer.testing import CliRunner

# the dataset fixtures (published layouts) live beside the graspeval reader tests
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "graspeval"))
from dataset_fixtures import HO3D_OBJECT, write_dexycb, write_freihand, write_ho3d, write_mano  # noqa: E402

from graspeval.assets.hands import load_hand_model  # noqa: E402
from graspeval.io.datasets.dexycb import SUBJECTS  # noqa: E402
from uvmodel.cli import app  # noqa: E402
from uvmodel.data.real import RealReader, open_real_reader  # noqa: E402
from uvmodel.uv import DataConfig, HandObjectDataset, UVMapper  # noqa: E402
from uvmodel.uv import generated_atlas  # noqa: E402
from uvmodel.uv.generated_atlas import generate_uv_atlas, uv_hand_model, with_generated_atlas  # noqa: E402

R = 16  # the tiny preset's UV resolution
BOX_HALF = np.array([0.05, 0.04, 0.03])  # metres: the object model of the fixtures, a box about its origin
runner = CliRunner()


def _write_box_models(folder: Path, object_ids) -> Path:
    for object_id in object_ids:
        (folder / object_id).mkdir(parents=True, exist_ok=True)
        trimesh.creation.box(extents=2 * BOX_HALF).export(folder / object_id / "textured_simple.obj")
    return folder


@pytest.fixture(scope="module")
def roots(tmp_path_factory, isolated_cache):
    tmp = tmp_path_factory.mktemp("real")
    write_freihand(tmp / "FreiHAND")
    write_ho3d(tmp / "HO3D")
    write_dexycb(tmp / "DexYCB", SUBJECTS[:2], images=True)
    _write_box_models(tmp / "DexYCB" / "models", ["006_mustard_bottle"])
    return {"freihand": tmp / "FreiHAND", "ho3d": tmp / "HO3D", "dexycb": tmp / "DexYCB",
            "mano": write_mano(tmp / "mano", full_faces=True), "partial_mano": write_mano(tmp / "partial"),
            "ycb": _write_box_models(tmp / "ycb_video", [HO3D_OBJECT]), "cache": tmp / "uvcache"}


@pytest.fixture(scope="module")
def mapper(roots):
    return UVMapper("mano-right", R, cache_dir=roots["cache"], mano_dir=roots["mano"])


def test_generated_atlas_is_deterministic_covers_every_face_and_is_cached(roots, monkeypatch):
    mano = load_hand_model("mano-right", roots["mano"])
    vt, ft = generate_uv_atlas(mano.v_template, mano.faces)
    again = generate_uv_atlas(mano.v_template, mano.faces)
    np.testing.assert_array_equal(vt, again[0])
    np.testing.assert_array_equal(ft, again[1])
    assert ft.shape == mano.faces.shape and vt.min() >= 0 and vt.max() <= 1
    # every UV corner is a copy of the mesh vertex at that corner: one UV vertex never serves two mesh vertices
    owner = np.full(len(vt), -1)
    owner[ft.ravel()] = mano.faces.ravel()
    assert np.array_equal(owner[ft], mano.faces)
    # cached: the second call reads the file and never runs xatlas
    first = with_generated_atlas(mano, roots["cache"] / "t")
    monkeypatch.setattr(generated_atlas, "generate_uv_atlas", lambda *a: pytest.fail("rebuilt a cached atlas"))
    second = with_generated_atlas(mano, roots["cache"] / "t")
    np.testing.assert_array_equal(first.vt, second.vt)
    assert len(list((roots["cache"] / "t").glob("uvatlas_*.npz"))) == 1


def test_generated_atlas_round_trips_a_real_hand_mesh_as_well_as_a_shipped_atlas():
    """The open hand's own (MakeHuman) atlas against one generated from its mesh: per-vertex values through
    the maps and back, at R 64; the generated one may lose at most 0.3 mm more on average."""
    hand = load_hand_model("openhand-right")
    generated = with_generated_atlas(dataclasses.replace(hand, vt=None, ft=None), None)
    verts = torch.as_tensor(np.array(hand.v_template))[None]
    errors = []
    for data in (hand, generated):
        m = UVMapper(data, 64, cache_dir=False)
        errors.append(float((m.map_to_mesh(m.mesh_to_map(verts)) - verts).norm(dim=-1).mean()))
    assert errors[1] < errors[0] + 3e-4 and errors[1] < 1e-3, errors


def test_atlas_needs_mano_and_a_mesh_with_every_vertex_on_a_face(roots, tmp_path):
    with pytest.raises(ValueError, match="mano-right: its UV atlas is built here from MANO's own template mesh"):
        uv_hand_model("mano-right", tmp_path)
    with pytest.raises(ValueError, match="faces: expected every vertex on a face"):
        uv_hand_model("mano-right", roots["partial_mano"])


def test_freihand_samples_feed_the_training_dataset(roots, mapper):
    reader = open_real_reader("freihand", roots["freihand"], "evaluation")
    raw = reader.read(2)
    expected = json.loads((roots["freihand"] / "evaluation_verts.json").read_text())[2]
    np.testing.assert_allclose(raw.verts, expected, atol=1e-6)
    assert raw.image.shape == (224, 224, 3) and raw.object_id == "" and not raw.contact.any()
    ds = HandObjectDataset(reader, DataConfig(image_size=64, uv_resolution=R, texture_target=False), mapper=mapper)
    item = ds[2]
    # projecting the crop's vertices with the crop's K lands on the crop (the targets follow the image)
    px = item["verts"].double() @ item["K"].double().T
    px = px[:, :2] / px[:, 2:]
    assert px.min() > 0 and px.max() < 64
    assert item["P"].shape == (3, R, R) and torch.isfinite(item["P"]).all()
    assert float(item["object_centre"].abs().max()) == 0.0  # no object: the hint is the zero point


def _box_contact(hand_verts: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Analytic oracle: vertices inside the box or within 4 mm of it (distance to an axis-aligned box)."""
    local = (hand_verts - pose[:3, 3]) @ pose[:3, :3]
    return np.linalg.norm(np.maximum(np.abs(local) - BOX_HALF, 0.0), axis=1) <= 0.004


def test_dexycb_and_ho3d_contact_labels_follow_the_posed_models(roots):
    dex = open_real_reader("dexycb", roots["dexycb"], "s0-val", roots["mano"])  # models default to ROOT/models
    assert set(dex.split.side) == {"right"} and dex.hand_model == "mano-right"
    ho3d = open_real_reader("ho3d", roots["ho3d"], "train", roots["mano"], roots["ycb"])
    hits = 0
    for reader, indices in ((dex, range(0, len(dex), 40)), (ho3d, range(len(ho3d)))):
        for i in indices:
            raw = reader.read(i)
            oracle = _box_contact(raw.verts.astype(np.float64), raw.object_pose.astype(np.float64))
            assert (raw.contact != oracle).sum() <= 2, (reader.split.dataset, i)  # a vertex exactly at 4 mm
            hits += int(oracle.sum())
    assert hits > 0  # the fixtures put hands against the boxes


def test_joints_only_and_missing_models_are_refused_clearly(roots):
    with pytest.raises(ValueError, match="ho3d train: joints only, no hand vertices.*--mano-dir"):
        open_real_reader("ho3d", roots["ho3d"], "train", None, roots["ycb"])
    with pytest.raises(ValueError, match="dexycb s0-val: joints only"):
        open_real_reader("dexycb", roots["dexycb"], "s0-val")
    with pytest.raises(ValueError, match="ho3d train: the object hint and the contact labels need the models"):
        open_real_reader("ho3d", roots["ho3d"], "train", roots["mano"])
    with pytest.raises(ValueError, match="evaluation split has no hand annotation"):
        open_real_reader("ho3d", roots["ho3d"], "evaluation", roots["mano"], roots["ycb"])
    split = open_real_reader("freihand", roots["freihand"]).split
    with pytest.raises(ValueError, match="joints only"):
        RealReader(dataclasses.replace(split, verts=None))


@pytest.mark.parametrize("dataset", ["freihand", "ho3d"])
def test_cli_trains_rgb2uv_on_a_real_dataset(roots, dataset, tmp_path):
    extra = ["--objects", roots["ycb"]] if dataset == "ho3d" else []
    args = ["train", "rgb2uv", "--dataset", dataset, "--data", roots[dataset], "--mano-dir", roots["mano"],
            "--out", tmp_path / "run", "--preset", "tiny", "--epochs", "1", "--batch-size", "2", *extra]
    result = runner.invoke(app, [str(a) for a in args])
    assert result.exit_code == 0, result.output
    record = json.loads((tmp_path / "run" / "command.json").read_text())
    assert record["dataset"] == dataset and record["hand_model"] == "mano-right"
    assert record["uv_atlas"] == UVMapper("mano-right", R, cache_dir=False, mano_dir=roots["mano"]).atlas_hash
    rows = (tmp_path / "run" / "history.csv").read_text().splitlines()
    assert len(rows) == 2 and np.isfinite(float(dict(zip(rows[0].split(","), rows[1].split(",")))["val_score"]))


def test_cli_refuses_real_dataset_mistakes_in_one_line(roots, tmp_path):
    base = ["train", "rgb2uv", "--out", str(tmp_path / "run"), "--preset", "tiny"]
    cases = [(["--dataset", "coco", "--data", str(roots["ho3d"])], "--dataset: expected synth, freihand"),
             (["--dataset", "ho3d", "--data", str(roots["ho3d"]), "--objects", str(roots["ycb"])], "joints only"),
             (["--dataset", "freihand", "--data", str(roots["freihand"]), "--mano-dir", str(tmp_path)],
              "MANO_RIGHT.pkl not found"),
             (["--data", str(roots["freihand"]), "--mano-dir", str(roots["mano"])], "no index.json")]
    for args, message in cases:
        result = runner.invoke(app, base + args)
        assert result.exit_code == 2 and message in result.output and "Traceback" not in result.output, result.output
