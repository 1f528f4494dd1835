"""FreiHAND reader, import of a split and of a submission, export, and scoring as FreiHAND's eval.py scores."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from graspeval.cli import app
from graspeval.io import read_hand_set
from graspeval.io.datasets import DatasetError
from graspeval.io.datasets.freihand import N_TRAINING, read_freihand
from dataset_fixtures import write_freihand
from official_eval import freihand_scores

runner = CliRunner()


@pytest.fixture()
def root(tmp_path):
    data = write_freihand(tmp_path / "FreiHAND_pub_v2")
    return tmp_path / "FreiHAND_pub_v2", data


def _cli(*args):
    return runner.invoke(app, [str(a) for a in args])


def test_reads_the_published_layout(root):
    path, data = root
    split = read_freihand(path, "evaluation")
    assert len(split) == 6 and split.hand_model == "mano-right" and split.object_id is None
    assert split.sample_id[3] == "freihand/evaluation/00000003"
    np.testing.assert_array_equal(split.joints, data["evaluation"]["xyz"])
    np.testing.assert_array_equal(split.verts, data["evaluation"]["verts"])
    np.testing.assert_array_equal(split.K, data["evaluation"]["K"])
    assert split.image_path[5] == path / "evaluation" / "rgb" / "00000005.jpg"
    assert Image.open(split.image_path[5]).size == (224, 224)
    training = read_freihand(path, "training", version=2)  # appearance version 2 of sample i: i + 2 * 32560
    assert training.image_path[1] == path / "training" / "rgb" / f"{1 + 2 * N_TRAINING:08d}.jpg"


def test_missing_or_malformed_files_are_named(root):
    path, _ = root
    (path / "evaluation_verts.json").unlink()
    with pytest.raises(DatasetError, match="evaluation_verts.json: missing"):
        read_freihand(path, "evaluation")
    (path / "training_xyz.json").write_text(json.dumps([[[0.0, 0.0]] * 21] * 3))
    with pytest.raises(DatasetError, match=r"training_xyz.json: expected shape \(3, 21, 3\), got \(3, 21, 2\)"):
        read_freihand(path, "training")
    with pytest.raises(DatasetError, match="split: expected one of"):
        read_freihand(path, "test")


def _submission(data, tmp_path, seed=1):
    rng = np.random.default_rng(seed)
    xyz, verts = data["evaluation"]["xyz"], data["evaluation"]["verts"]
    angle = 0.2
    rot = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    # a rotated, scaled, shifted and noisy prediction: alignment matters for every score
    xyz_p = 1.1 * xyz @ rot.T + 0.01 + 0.004 * rng.standard_normal(xyz.shape)
    verts_p = 1.1 * verts @ rot.T + 0.01 + 0.004 * rng.standard_normal(verts.shape)
    path = tmp_path / "pred.json"
    path.write_text(json.dumps([xyz_p.tolist(), verts_p.tolist()]))
    return path, xyz_p, verts_p


def test_submission_scores_as_freihand_eval(root, tmp_path):
    path, data = root
    gt, pred = tmp_path / "gt.npz", tmp_path / "pred.npz"
    r = _cli("import", "freihand", path, "--split", "evaluation", "--out", gt)
    assert r.exit_code == 0, r.output
    assert read_hand_set(gt).kind == "hand-only"
    provenance = json.loads((tmp_path / "gt.import.json").read_text())
    assert provenance["kind"] == "hand-only" and provenance["n_samples"] == 6 and "--preset freihand" in provenance["evaluate"]
    sub, xyz_p, verts_p = _submission(data, tmp_path)
    r = _cli("import", "freihand-pred", sub, "--gt", gt, "--out", pred)
    assert r.exit_code == 0, r.output
    r = _cli("evaluate", pred, "--gt", gt, "--out", tmp_path / "run", "--no-progress", "--preset", "freihand")
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "run" / "metrics.json").read_text())
    ref = freihand_scores(data["evaluation"]["xyz"], data["evaluation"]["verts"], xyz_p, verts_p)
    # float32 storage of the schema file: 1e-7 m on hand coordinates
    assert doc["pa_mpjpe_cm"] == pytest.approx(ref["xyz_al_mean3d"] * 100, rel=1e-5)
    assert doc["auc"] == pytest.approx(ref["xyz_al_auc3d"], abs=1e-6)
    assert doc["mpjpe_cm"] == pytest.approx(ref["xyz_mean3d"] * 100, rel=1e-5)
    assert doc["auc_unaligned"] == pytest.approx(ref["xyz_auc3d"], abs=1e-6)
    assert doc["pa_mpvpe_cm"] == pytest.approx(ref["mesh_al_mean3d"] * 100, rel=1e-5)
    assert doc["mpvpe_cm"] == pytest.approx(ref["mesh_mean3d"] * 100, rel=1e-5)
    assert doc["f5"] == pytest.approx(ref["f_score_f5_al"], abs=1e-9)
    assert doc["f15"] == pytest.approx(ref["f_score_f15_al"], abs=1e-9)
    assert doc["f5_unaligned"] == pytest.approx(ref["f_score_f5"], abs=1e-9)
    assert doc["f15_unaligned"] == pytest.approx(ref["f_score_f15"], abs=1e-9)
    assert 0 < ref["f_score_f5"] < ref["f_score_f5_al"] < 1  # the fixture is neither trivial nor hopeless
    # hand-only: no object, so no penetration, contact or simulation, and the report says why
    assert doc["protocol"]["evaluation"] == "hand-only" and doc["pd_mm"] is None and doc["sd_cm"] is None
    report = (tmp_path / "run" / "report.md").read_text()
    assert "skipped: no object in the prediction file (hand-only)" in report
    headline = report.split("## Headline")[1].split("###")[0]
    assert headline.index("PA-MPJPE") < headline.index("F@5mm") < headline.index("| MPJPE")


def test_export_then_import_gives_the_same_arrays(root, tmp_path):
    path, data = root
    gt, pred, again = tmp_path / "gt.npz", tmp_path / "pred.npz", tmp_path / "again.npz"
    assert _cli("import", "freihand", path, "--split", "evaluation", "--out", gt).exit_code == 0
    sub, _, _ = _submission(data, tmp_path)
    assert _cli("import", "freihand-pred", sub, "--gt", gt, "--out", pred).exit_code == 0
    r = _cli("export", "freihand", pred, "--out", tmp_path / "out" / "pred.json")
    assert r.exit_code == 0, r.output
    exported = json.loads((tmp_path / "out" / "pred.json").read_text())
    assert len(exported) == 2 and np.array(exported[0]).shape == (6, 21, 3) and np.array(exported[1]).shape == (6, 778, 3)
    assert _cli("import", "freihand-pred", tmp_path / "out" / "pred.json", "--gt", gt, "--out", again).exit_code == 0
    a, b = read_hand_set(pred), read_hand_set(again)
    for key in ("sample_id", "hand_verts", "hand_joints"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
    assert a.hand_model == b.hand_model == "mano-right"


def test_user_mistakes_exit_2_with_one_line(root, tmp_path):
    path, data = root
    gt = tmp_path / "gt.npz"
    assert _cli("import", "freihand", path, "--split", "evaluation", "--out", gt).exit_code == 0
    r = _cli("import", "freihand-pred", tmp_path / "nothing.json", "--gt", gt, "--out", tmp_path / "p.npz")
    assert r.exit_code == 2 and "nothing.json: missing" in r.output and "Traceback" not in r.output
    short = tmp_path / "short.json"
    short.write_text(json.dumps([data["evaluation"]["xyz"][:2].tolist(), data["evaluation"]["verts"][:2].tolist()]))
    r = _cli("import", "freihand-pred", short, "--gt", gt, "--out", tmp_path / "p.npz")
    assert r.exit_code == 2 and "2 entries, but the ground truth has sample index 5" in r.output
    r = _cli("import", "freihand", path, "--out", gt)
    assert r.exit_code == 2 and "--split NAME is required" in r.output
    r = _cli("import", "coco", path, "--split", "x", "--out", gt)
    assert r.exit_code == 2 and "FORMAT: expected one of" in r.output
