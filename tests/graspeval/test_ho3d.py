"""HO3D reader (Python-2 pickles, OpenGL frame, HO3D joint order), import, export and scoring as HO3D's eval.py."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from PIL import Image
from typer.testing import CliRunner

from graspeval.assets.hands import load_hand_model
from graspeval.assets.skinning import axis_angle_to_rotmat, skin_hand
from graspeval.cli import app
from graspeval.io import read_hand_set
from graspeval.io.datasets import DatasetError
from graspeval.io.datasets.common import FREIHAND_TO_HO3D, HO3D_TO_FREIHAND
from graspeval.io.datasets.ho3d import read_ho3d, read_ho3d_meta
from dataset_fixtures import HO3D_OBJECT, write_ho3d, write_mano
from official_eval import freihand_scores

runner = CliRunner()
FLIP = np.array([1.0, -1.0, -1.0])
TRAIN_WITH_HAND = ["MC1/0000", "MC1/0001", "SM1/0000"]


@pytest.fixture()
def ho3d(tmp_path):
    root = tmp_path / "HO3D_v3"
    metas = write_ho3d(root)
    return root, metas, write_mano(tmp_path / "mano")


def _cli(*args):
    return runner.invoke(app, [str(a) for a in args])


def test_joint_orders_are_inverse_and_match_the_names():
    assert np.array_equal(HO3D_TO_FREIHAND[FREIHAND_TO_HO3D], np.arange(21))
    # FreiHAND thumb MCP (1) is HO3D's joint 13 (MANO thumb1); FreiHAND middle MCP (9) is HO3D's 4
    assert HO3D_TO_FREIHAND[1] == 13 and HO3D_TO_FREIHAND[9] == 4 and HO3D_TO_FREIHAND[4] == 16


def test_meta_pickles_are_python2_latin1_and_read_restricted(ho3d):
    root, metas, _ = ho3d
    raw = (root / "train" / "MC1" / "meta" / "0000.pkl").read_bytes()
    assert raw[:2] == b"\x80\x02" and b"numpy.core.multiarray" in raw and b"U\x07objName" in raw
    meta = read_ho3d_meta(root / "train" / "MC1" / "meta" / "0000.pkl")
    np.testing.assert_array_equal(meta["handJoints3D"], metas["MC1/0000"]["handJoints3D"])
    assert meta["objName"] == HO3D_OBJECT and meta["objLabel"] == 5


def test_forbidden_global_in_a_meta_is_refused_without_running_it(ho3d, tmp_path):
    root, _, _ = ho3d
    marker = tmp_path / "pwned"
    (root / "train" / "MC1" / "meta" / "0001.pkl").write_bytes(b"cos\nsystem\n(S'touch " + str(marker).encode() + b"'\ntR.")
    with pytest.raises(DatasetError, match=r"0001.pkl: cannot read this HO3D annotation pickle \(forbidden global in pickle: os.system\)"):
        read_ho3d(root, "train")
    assert not marker.exists()


def test_reader_converts_frame_and_joint_order(ho3d):
    root, metas, mano = ho3d
    split = read_ho3d(root, "train")
    assert split.sample_id.tolist() == [f"ho3d/train/{i}" for i in TRAIN_WITH_HAND]
    assert split.verts is None and split.hand_model is None
    assert split.skipped == {"SM1/0001": "no hand annotation (handPose, handBeta, handTrans, handJoints3D missing)"}
    meta = metas["SM1/0000"]
    joints_gl = meta["handJoints3D"]
    np.testing.assert_allclose(split.joints[2, 0], joints_gl[0] * FLIP)  # wrist
    np.testing.assert_allclose(split.joints[2, 1], joints_gl[13] * FLIP)  # thumb MCP
    np.testing.assert_allclose(split.joints[2, 20], joints_gl[20] * FLIP)  # little tip
    # object: a model point p lands at flip(R p + t), in front of the camera (z > 0 in OpenCV)
    p = np.array([0.01, 0.02, 0.03])
    rot = axis_angle_to_rotmat(meta["objRot"].reshape(3))
    pose = split.object_pose[2]
    np.testing.assert_allclose(pose[:3, :3] @ p + pose[:3, 3], (rot @ p + meta["objTrans"]) * FLIP, atol=1e-12)
    assert pose[2, 3] > 0 and split.object_id.tolist() == [HO3D_OBJECT] * 3
    assert split.image_path[2].suffix == ".png" and split.image_path[0].suffix == ".jpg"  # v2 png, v3 jpg
    assert Image.open(split.image_path[0]).size == (640, 480)
    np.testing.assert_array_equal(split.K[0], meta["camMat"])
    with_mano = read_ho3d(root, "train", mano)
    model = load_hand_model("mano-right", mano)
    expect = skin_hand(model, meta["handPose"].reshape(1, 16, 3), meta["handBeta"][None], meta["handTrans"][None])
    np.testing.assert_allclose(with_mano.verts[2], expect.verts[0] * FLIP, atol=1e-12)
    assert with_mano.hand_model == "mano-right"


def test_evaluation_split_keeps_root_and_box_and_import_explains(ho3d, tmp_path):
    root, metas, _ = ho3d
    split = read_ho3d(root, "evaluation")
    assert split.joints is None and split.sample_id.tolist() == ["ho3d/evaluation/SM5/0000", "ho3d/evaluation/SM5/0003"]
    np.testing.assert_allclose(split.extra["root_joint"][0], metas["SM5/0000"]["handJoints3D"] * FLIP)
    np.testing.assert_array_equal(split.extra["hand_bbox"][1], [100.0, 120.0, 300.0, 330.0])
    r = _cli("import", "ho3d", root, "--split", "evaluation", "--out", tmp_path / "gt.npz")
    assert r.exit_code == 2 and "ground truth is held by the CodaLab server" in r.output


def _objects(tmp_path):
    folder = tmp_path / "ycb_models"
    (folder / HO3D_OBJECT).mkdir(parents=True)
    trimesh.creation.box((0.04, 0.04, 0.1)).export(folder / HO3D_OBJECT / "textured_simple.obj")
    return folder


def _submission(root, metas, mano, tmp_path):
    """pred.json in HO3D's frame and order: the true hands rotated, scaled, shifted and noised."""
    model = load_hand_model("mano-right", mano)
    rng = np.random.default_rng(3)
    xyz = np.stack([metas[i]["handJoints3D"] for i in TRAIN_WITH_HAND])
    verts = np.concatenate([skin_hand(model, metas[i]["handPose"].reshape(1, 16, 3), metas[i]["handBeta"][None],
                                      metas[i]["handTrans"][None]).verts for i in TRAIN_WITH_HAND])
    rot = axis_angle_to_rotmat(np.array([0.0, 0.15, 0.0]))
    centre = xyz.mean(axis=(0, 1))
    xyz_p = 0.9 * (xyz - centre) @ rot.T + centre + 0.003 * rng.standard_normal(xyz.shape)
    verts_p = 0.9 * (verts - centre) @ rot.T + centre + 0.003 * rng.standard_normal(verts.shape)
    path = tmp_path / "pred.json"
    path.write_text(json.dumps([xyz_p.tolist(), verts_p.tolist()]))
    return path, (xyz, verts, xyz_p, verts_p)


def test_submission_scores_as_ho3d_eval_and_round_trips(ho3d, tmp_path):
    root, metas, mano = ho3d
    objects = _objects(tmp_path)
    gt, pred = tmp_path / "gt.npz", tmp_path / "pred.npz"
    r = _cli("import", "ho3d", root, "--split", "train", "--out", gt, "--mano-dir", mano, "--objects", objects)
    assert r.exit_code == 0, r.output
    assert read_hand_set(gt).kind == "full" and f"--objects {objects}" in r.output
    sub, (xyz, verts, xyz_p, verts_p) = _submission(root, metas, mano, tmp_path)
    r = _cli("import", "ho3d-pred", sub, "--gt", gt, "--out", pred)
    assert r.exit_code == 0 and "objects from the ground truth" in r.output, r.output
    r = _cli("evaluate", pred, "--gt", gt, "--out", tmp_path / "run", "--no-progress", "--no-sim",
             "--objects", objects, "--mano-dir", mano, "--preset", "ho3d")
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "run" / "metrics.json").read_text())
    ref = freihand_scores(xyz, verts, xyz_p, verts_p, sc_tr=True)
    assert doc["pa_mpjpe_cm"] == pytest.approx(ref["xyz_al_mean3d"] * 100, rel=1e-5)
    assert doc["auc"] == pytest.approx(ref["xyz_al_auc3d"], abs=1e-6)
    assert doc["st_mpjpe_cm"] == pytest.approx(ref["xyz_st_mean3d"] * 100, rel=1e-5)
    assert doc["auc_st"] == pytest.approx(ref["xyz_st_auc3d"], abs=1e-6)
    assert doc["mpjpe_cm"] == pytest.approx(ref["xyz_mean3d"] * 100, rel=1e-5)
    assert doc["pa_mpvpe_cm"] == pytest.approx(ref["mesh_al_mean3d"] * 100, rel=1e-5)
    assert doc["f5"] == pytest.approx(ref["f_score_f5_al"], abs=1e-9)
    assert doc["f15_unaligned"] == pytest.approx(ref["f_score_f15"], abs=1e-9)
    assert doc["st_mpjpe_cm"] != pytest.approx(doc["pa_mpjpe_cm"], rel=1e-2)  # distinct alignments
    assert doc["protocol"]["evaluation"] == "full" and doc["pd_mm"] is not None  # the true object is there
    # export in HO3D's frame and order, then import again: the same arrays
    out = tmp_path / "export" / "pred.json"
    r = _cli("export", "ho3d", pred, "--out", out, "--order", root / "train.txt")
    assert r.exit_code == 2 and "1 ids of the split order have no prediction, e.g. ['ho3d/train/SM1/0001']" in r.output
    order = tmp_path / "lists" / "train.txt"  # the server's order: here the reverse of the file's
    order.parent.mkdir()
    order.write_text("".join(f"{i}\n" for i in reversed(TRAIN_WITH_HAND)))
    assert _cli("export", "ho3d", pred, "--out", out, "--order", order).exit_code == 0
    exported = json.loads(out.read_text())
    np.testing.assert_allclose(np.array(exported[0]), xyz_p[::-1], atol=1e-6)
    assert _cli("export", "ho3d", pred, "--out", out).exit_code == 0
    exported = json.loads(out.read_text())
    np.testing.assert_allclose(np.array(exported[0]), xyz_p, atol=1e-6)  # float32 storage in between
    again = tmp_path / "again.npz"
    assert _cli("import", "ho3d-pred", out, "--gt", gt, "--out", again).exit_code == 0
    a, b = read_hand_set(pred), read_hand_set(again)
    for key in ("sample_id", "hand_verts", "hand_joints", "object_pose"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key))


def test_import_without_mano_is_joints_only(ho3d, tmp_path):
    root, _, _ = ho3d
    gt = tmp_path / "gt.npz"
    r = _cli("import", "ho3d", root, "--split", "train", "--out", gt)
    assert r.exit_code == 0, r.output
    hs = read_hand_set(gt)
    assert hs.kind == "joints-only" and hs.hand_verts is None and hs.object_id is not None
    assert "--objects YCB_VIDEO_MODELS" in r.output
    r = _cli("import", "ho3d", root, "--split", "train", "--out", gt, "--objects", tmp_path)
    assert r.exit_code == 2 and f"no <id>/textured_simple.obj for {HO3D_OBJECT}" in r.output
