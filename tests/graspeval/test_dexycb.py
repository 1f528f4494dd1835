"""DexYCB reader (the toolkit's S0 split), MANO vertices from pose_m, import, and joints-only scoring as hpe_eval.py."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from typer.testing import CliRunner

from graspeval.assets.hands import load_hand_model
from graspeval.assets.skinning import skin_hand
from graspeval.cli import app
from graspeval.io import read_hand_set, write_hand_set
from graspeval.io.datasets import DatasetError
from graspeval.io.datasets.dexycb import (DEXYCB_SPLITS, SERIALS, SUBJECTS, dexycb_split, read_dexycb,
                                          read_hpe_results, s0_split)
from dataset_fixtures import write_dexycb, write_mano
from official_eval import dexycb_scores

runner = CliRunner()
N_VAL = 2 * 20 * len(SERIALS)  # 2 subjects, 20 sequences each (index % 5 == 4), 8 cameras, 1 frame


@pytest.fixture(scope="module")
def dexycb(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("dexycb")
    root = tmp / "DexYCB"
    labels = write_dexycb(root, SUBJECTS[:2])
    return root, labels, write_mano(tmp / "mano")


def _cli(*args):
    return runner.invoke(app, [str(a) for a in args])


def test_s0_split_follows_the_toolkit():
    subjects, seqs = s0_split("s0-train")
    assert subjects == SUBJECTS and len(seqs) == 80 and 4 not in seqs and 3 in seqs
    subjects, seqs = s0_split("s0-val")
    assert subjects == SUBJECTS[:2] and seqs == tuple(range(4, 100, 5))
    assert s0_split("s0-test")[0] == SUBJECTS[2:]
    with pytest.raises(DatasetError, match="split: expected one of"):
        s0_split("s1-test")


def test_reader_val_split(dexycb):
    root, labels, _ = dexycb
    split = read_dexycb(root, "s0-val")
    assert len(split) == N_VAL - 1 and split.verts is None  # one frame has no hand (joint_3d all -1)
    sid = f"{SUBJECTS[1]}/20200709_141509/{SERIALS[3]}/000000"
    i = split.sample_id.tolist().index(f"dexycb/s0-val/{sid}")
    np.testing.assert_array_equal(split.joints[i], labels[sid]["joint_3d"][0])
    np.testing.assert_array_equal(split.object_pose[i][:3], labels[sid]["pose_y"][1])
    assert split.object_id[i] == "006_mustard_bottle"  # ycb_ids[ycb_grasp_ind] = 5
    np.testing.assert_array_equal(split.K[i], [[615.0, 0, 320.5], [0, 616.0, 240.5], [0, 0, 1]])
    used = {s.split("/")[3] for s in split.sample_id}
    assert used == {f"20200709_1415{q:02d}" for q in range(4, 100, 5)}  # never a training sequence
    assert list(split.skipped) == [f"dexycb/s0-val/{SUBJECTS[0]}/20200709_141509/{SERIALS[0]}/000000"]
    assert set(split.side) == {"left", "right"}
    right = read_dexycb(root, "s0-val", side="right")
    assert len(right) == len(split) - len(SERIALS) and set(right.side) == {"right"}


def test_mano_vertices_from_pca_pose(dexycb):
    root, labels, mano = dexycb
    with pytest.raises(DatasetError, match="choose 'right' or 'left'"):
        read_dexycb(root, "s0-val", mano_dir=mano)
    split = read_dexycb(root, "s0-val", mano_dir=mano, side="left")
    assert split.hand_model == "mano-left" and len(split) == len(SERIALS)
    sid = split.sample_id[0].removeprefix("dexycb/s0-val/")
    model = load_hand_model("mano-left", mano)
    pose_m = labels[sid]["pose_m"][0].astype(np.float64)
    fingers = (pose_m[3:48] @ model.hands_components[:45] + model.hands_mean).reshape(15, 3)  # flat_hand_mean=False
    axis_angle = np.vstack([pose_m[:3], fingers])[None]
    expect = skin_hand(model, axis_angle, labels[sid]["betas"][None], pose_m[None, 48:51]).verts[0]
    np.testing.assert_allclose(split.verts[0], expect, atol=1e-12)


def test_incomplete_download_is_refused(tmp_path):
    root = tmp_path / "DexYCB"
    (root / SUBJECTS[0] / "20200709_141500").mkdir(parents=True)
    write_dexycb(tmp_path / "calib_only", ())  # intrinsics only
    (root / "calibration").symlink_to(tmp_path / "calib_only" / "calibration")
    with pytest.raises(DatasetError, match="expected 100 sequences .* got 1: is the download complete"):
        read_dexycb(root, "s0-val")


def test_import_joints_only_and_score_as_hpe_eval(dexycb, tmp_path):
    root, _, _ = dexycb
    gt = tmp_path / "gt.npz"
    r = _cli("import", "dexycb", root, "--split", "s0-val", "--out", gt)
    assert r.exit_code == 2 and "models: no <id>/textured_simple.obj for 006_mustard_bottle" in r.output
    models = tmp_path / "models"
    (models / "006_mustard_bottle").mkdir(parents=True)
    trimesh.creation.box((0.05, 0.05, 0.15)).export(models / "006_mustard_bottle" / "textured_simple.obj")
    r = _cli("import", "dexycb", root, "--split", "s0-val", "--out", gt, "--objects", models)
    assert r.exit_code == 0, r.output
    truth = read_hand_set(gt)
    assert truth.kind == "joints-only" and len(truth) == N_VAL - 1 and truth.hand_model is None
    assert json.loads((tmp_path / "gt.import.json").read_text())["n_skipped"] == 1
    rng = np.random.default_rng(2)
    joints = truth.hand_joints.astype(np.float64)
    pred_joints = joints + 0.01 + 0.006 * rng.standard_normal(joints.shape)
    pred = write_hand_set(tmp_path / "pred.npz", sample_id=truth.sample_id, hand_joints=pred_joints)
    r = _cli("evaluate", pred, "--gt", gt, "--out", tmp_path / "run", "--no-progress", "--preset", "dexycb",
             "--objects", models)
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "run" / "metrics.json").read_text())
    ref = dexycb_scores(joints * 1000, read_hand_set(pred).hand_joints.astype(np.float64) * 1000)
    assert doc["mpjpe_cm"] == pytest.approx(ref["absolute"][0] / 10, rel=1e-5)
    assert doc["auc_unaligned"] == pytest.approx(ref["absolute"][1], abs=1e-6)
    assert doc["rr_mpjpe_cm"] == pytest.approx(ref["root-relative"][0] / 10, rel=1e-5)
    assert doc["auc_rr"] == pytest.approx(ref["root-relative"][1], abs=1e-6)
    assert doc["pa_mpjpe_cm"] == pytest.approx(ref["procrustes"][0] / 10, rel=1e-5)
    assert doc["auc"] == pytest.approx(ref["procrustes"][1], abs=1e-6)
    assert doc["protocol"]["evaluation"] == "joints-only"
    assert doc["mpvpe_cm"] is None and doc["f5"] is None and doc["pd_mm"] is None and doc["sd_cm"] is None
    report = (tmp_path / "run" / "report.md").read_text()
    assert "skipped: the prediction has joints only" in report


def test_s1_to_s3_follow_the_toolkit():
    """dex_ycb.py: S1 unseen subjects, S2 unseen cameras, S3 unseen grasped objects (sequence blocks i // 5)."""
    index = {s: i for i, s in enumerate(SUBJECTS)}
    cams = {s: i for i, s in enumerate(SERIALS)}
    got = {name: ([index[s] for s in subj], [cams[c] for c in ser], list(seqs))
           for name, (subj, ser, seqs) in ((n, dexycb_split(n)) for n in DEXYCB_SPLITS)}
    every, all_cams = list(range(100)), list(range(8))
    assert got["s1-train"] == ([0, 1, 2, 3, 4, 5, 9], all_cams, every)
    assert got["s1-val"] == ([6], all_cams, every) and got["s1-test"] == ([7, 8], all_cams, every)
    assert got["s2-train"] == (list(range(10)), [0, 1, 2, 3, 4, 5], every)
    assert got["s2-val"][1:] == ([6], every) and got["s2-test"][1:] == ([7], every)
    assert got["s3-val"] == (list(range(10)), all_cams, list(range(15, 20)) + list(range(95, 100)))
    assert got["s3-test"][2] == list(range(35, 40)) + list(range(55, 60)) + list(range(75, 80))
    assert len(got["s3-train"][2]) == 75 and not set(got["s3-train"][2]) & set(got["s3-val"][2] + got["s3-test"][2])
    for k in range(4):  # each setup's three splits partition (subject, camera, sequence)
        cells = [{(a, b, c) for a in got[f"s{k}-{n}"][0] for b in got[f"s{k}-{n}"][1] for c in got[f"s{k}-{n}"][2]}
                 for n in ("train", "val", "test")]
        assert sum(map(len, cells)) == len(set().union(*cells)) == 8000
    assert s0_split("s0-val") == (SUBJECTS[:2], tuple(range(4, 100, 5)))


def _toolkit_index(root, split) -> dict[str, int]:
    """Slow reference: the toolkit's enumeration (subject, sequence, camera, frame), every frame counted."""
    import yaml

    subjects, serials, seqs = dexycb_split(split)
    out, i = {}, 0
    for subject in subjects:
        names = sorted(p.name for p in (root / subject).iterdir() if p.is_dir())
        for q in seqs:
            n_frames = yaml.safe_load((root / subject / names[q] / "meta.yml").read_text())["num_frames"]
            for serial in serials:
                for f in range(n_frames):
                    out[f"dexycb/{split}/{subject}/{names[q]}/{serial}/{f:06d}"] = i
                    i += 1
    return out


def test_s1_val_reads_its_subject_with_the_toolkit_image_ids(tmp_path):
    root = tmp_path / "DexYCB"
    write_dexycb(root, [SUBJECTS[6]], labelled=lambda q: q < 10)
    with pytest.raises(DatasetError, match="labels_000000.npz: missing"):
        read_dexycb(root, "s1-val")  # S1 val is every sequence of subject 6
    write_dexycb(root, [SUBJECTS[6]], labelled=lambda q: True)
    split = read_dexycb(root, "s1-val", side="right")
    assert {s.split("/")[2] for s in split.sample_id} == {SUBJECTS[6]}
    assert len(split) == 100 * 8 - 8 - 1  # one left-handed sequence (8 cameras), one frame without a hand
    ref = _toolkit_index(root, "s1-val")
    assert split.extra["image_index"].tolist() == [ref[s] for s in split.sample_id]
    assert split.extra["image_index"][-1] == 799 and 32 not in split.extra["image_index"]  # sequence 4 is left


def test_hpe_results_export_import_round_trip_scored_as_the_toolkit_reads_them(dexycb, tmp_path):
    root, labels, _ = dexycb
    truth, ref = read_dexycb(root, "s0-val"), _toolkit_index(root, "s0-val")
    assert truth.extra["image_index"].tolist() == [ref[s] for s in truth.sample_id]
    rng = np.random.default_rng(5)
    pred_joints = truth.joints + 0.01 + 0.006 * rng.standard_normal(truth.joints.shape)
    order = rng.permutation(len(truth))  # the file's order does not matter: ids do
    pred = write_hand_set(tmp_path / "pred.npz", sample_id=truth.sample_id[order], hand_joints=pred_joints[order])
    r = _cli("export", "dexycb", pred, "--out", tmp_path / "res.txt", "--root", root)
    assert r.exit_code == 0, r.output
    # parsed as hpe_eval.py's _load_results does; ground truth as its annotation file (labels, mm, by index)
    results = {}
    for line in (tmp_path / "res.txt").read_text().splitlines():
        elems = line.split(",")
        assert len(elems) == 64
        results[int(elems[0])] = np.array(elems[1:], dtype=np.float64).reshape(21, 3)
    gt_mm = {ref[f"dexycb/s0-val/{sid}"]: lab["joint_3d"].reshape(21, 3).astype(np.float64) * 1000
             for sid, lab in labels.items() if f"dexycb/s0-val/{sid}" in ref and not np.all(lab["joint_3d"] == -1)}
    assert set(results) == set(gt_mm)
    ids = sorted(gt_mm)
    official = dexycb_scores(np.stack([gt_mm[i] for i in ids]), np.stack([results[i] for i in ids]))
    pred_back = read_hand_set(pred).hand_joints.astype(np.float64)[np.argsort(order)]  # truth's order
    ours = dexycb_scores(truth.joints * 1000, pred_back * 1000)
    for name in official:
        assert official[name] == pytest.approx(ours[name], abs=1e-5)
    back_ids, back = read_hpe_results(tmp_path / "res.txt")
    np.testing.assert_allclose(back[np.argsort(back_ids)], pred_back, atol=1e-9)
    # and back: import dexycb-pred gives the same arrays, in the ground truth's order
    gt = write_hand_set(tmp_path / "gt.npz", sample_id=truth.sample_id, hand_joints=truth.joints)
    r = _cli("import", "dexycb-pred", tmp_path / "res.txt", "--gt", gt, "--root", root, "--out", tmp_path / "back.npz")
    assert r.exit_code == 0, r.output
    again = read_hand_set(tmp_path / "back.npz")
    assert again.kind == "joints-only" and again.sample_id.tolist() == truth.sample_id.tolist()
    np.testing.assert_allclose(again.hand_joints, pred_back, atol=1e-7)
    # every annotated frame must be there (the toolkit's evaluator asserts it), and --root is needed
    short = write_hand_set(tmp_path / "short.npz", sample_id=truth.sample_id[1:], hand_joints=pred_joints[1:])
    r = _cli("export", "dexycb", short, "--out", tmp_path / "r2.txt", "--root", root)
    assert r.exit_code == 2 and "1 annotated frames of s0-val have no prediction" in r.output
    r = _cli("export", "dexycb", pred, "--out", tmp_path / "r2.txt")
    assert r.exit_code == 2 and "--root: the DexYCB folder" in r.output
