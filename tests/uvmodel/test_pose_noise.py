"""Structured pose noise for the VAEs' inputs: the moved hands, the calibration from predictions, the dataset
and the command."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from uvmodel.hand.layer import HandLayer
from uvmodel.train.pose_noise import PoseNoise, calibrate_pose_noise, load_pose_noise, perturb_hands
from uvmodel.uv.dataset import SynthReader

DEMO = "assets/demo"


@pytest.fixture(scope="module")
def demo():
    reader = SynthReader(DEMO)
    params = [reader.hand_params(i) for i in range(len(reader))]
    aa, betas, transl = (np.stack([p[k] for p in params]).astype(np.float64) for k in range(3))
    joints = np.stack([reader.read_joints(i) for i in range(len(reader))]).astype(np.float64)
    return reader, HandLayer(reader.hand_model, dtype=torch.float64), aa, betas, transl, joints


def test_no_noise_gives_the_labelled_hands(demo):
    reader, layer, aa, betas, transl, joints = demo
    verts, j = perturb_hands(layer, aa[:5], betas[:5], transl[:5], PoseNoise(0, 0, 0, (0, 0, 0)),
                             np.random.default_rng(0))
    labels = np.stack([reader.read(i).verts for i in range(5)])
    assert np.abs(verts.numpy() - labels).max() < 1e-6 and np.abs(j.numpy() - joints[:5]).max() < 1e-6


def test_each_term_moves_the_hand_as_documented(demo):
    _, layer, aa, betas, transl, joints = demo
    rng = lambda: np.random.default_rng(3)  # noqa: E731 (the same draws for each term)
    _, base = perturb_hands(layer, aa[:8], betas[:8], transl[:8], PoseNoise(0, 0, 0, (0, 0, 0)), rng())
    base = base.numpy()  # the labels' joints in float64 (the files hold float32)
    # translation only: every joint moves by the same vector
    _, j = perturb_hands(layer, aa[:8], betas[:8], transl[:8], PoseNoise(0, 0, 0, (0.01, 0.02, 0.03)), rng())
    shift = j.numpy() - base
    assert np.allclose(shift, shift[:, :1], atol=1e-9) and np.abs(shift).max() > 1e-3
    # rotation and scale only: about the joints' centroid, which stays put; distances scale uniformly
    _, j = perturb_hands(layer, aa[:8], betas[:8], transl[:8], PoseNoise(0, 0.2, 0.1, (0, 0, 0)), rng())
    j = j.numpy()
    assert np.allclose(j.mean(axis=1), base.mean(axis=1), atol=1e-9)
    d_new = np.linalg.norm(j[:, 0] - j[:, 12], axis=-1) / np.linalg.norm(j[:, 4] - j[:, 20], axis=-1)
    d_old = np.linalg.norm(base[:, 0] - base[:, 12], axis=-1) / np.linalg.norm(base[:, 4] - base[:, 20], axis=-1)
    assert np.allclose(d_new, d_old, rtol=1e-9)  # a similarity: ratios of distances kept
    assert np.abs(j - base).max() > 5e-3
    # articulation only: the wrist and the global orientation's bones stay, the fingers move
    _, j = perturb_hands(layer, aa[:8], betas[:8], transl[:8], PoseNoise(0.2, 0, 0, (0, 0, 0)), rng())
    j = j.numpy()
    assert np.abs(j[:, 0] - base[:, 0]).max() < 1e-9
    assert np.abs(j[:, 1:] - base[:, 1:]).max() > 5e-3


def test_calibration_recovers_a_known_noise(demo):
    """Predictions made by moving the truth with a known noise: the calibration measures it back (other draws,
    105 hands, so within sampling error), and the noised truth then has the predictions' errors."""
    _, layer, aa, betas, transl, joints = demo
    known = PoseNoise(0.12, 0.08, 0.05, (0.004, 0.006, 0.012))
    _, pred = perturb_hands(layer, aa, betas, transl, known, np.random.default_rng(11))
    noise, report = calibrate_pose_noise(layer, pred.numpy(), joints, aa, betas, transl, seed=0)
    assert noise.articulation_rad == pytest.approx(known.articulation_rad, rel=0.15)
    for got, want in zip(noise.translation_m, known.translation_m):
        assert got == pytest.approx(want, rel=0.25)
    # rotation and scale: one fitted factor on a robustly measured ratio
    assert noise.global_rad == pytest.approx(known.global_rad, rel=0.3)
    assert noise.log_scale == pytest.approx(known.log_scale, rel=0.3)
    for stat in ("pa_mpjpe_cm", "rr_mpjpe_cm"):  # fitted
        assert report["noised_truth"][stat] == pytest.approx(report["prediction"][stat], rel=0.02)
    # not fitted: a check of the model, which here is the true one
    assert report["noised_truth"]["mpjpe_cm"] == pytest.approx(report["prediction"]["mpjpe_cm"], rel=0.15)


def test_calibration_rejects_bad_shapes(demo):
    _, layer, aa, betas, transl, joints = demo
    with pytest.raises(ValueError, match=r"expected two \(N, 21, 3\) arrays"):
        calibrate_pose_noise(layer, joints[:, :20], joints, aa, betas, transl)


def test_bad_noise_values_and_files_are_named(tmp_path):
    with pytest.raises(ValueError, match="standard deviations >= 0"):
        PoseNoise(-0.1, 0, 0, (0, 0, 0))
    path = tmp_path / "noise.json"
    path.write_text(json.dumps({"schema": "something/1"}))
    with pytest.raises(ValueError, match=r"noise.json: schema: expected 'uvmodel.pose_noise/1', got 'something/1'"):
        load_pose_noise(path)
    path.write_text(json.dumps({"schema": "uvmodel.pose_noise/1", "noise": {"articulation_rad": 0.1}}))
    with pytest.raises(ValueError, match="noise: expected articulation_rad"):
        load_pose_noise(path)


def test_vae_dataset_moves_the_input_not_the_target():
    from uvmodel.train.graspvae_task import VAEDataset
    from uvmodel.uv.mapper import UVMapper

    reader, mapper = SynthReader(DEMO), UVMapper("openhand-right", 16)
    plain = VAEDataset(reader, mapper, 64, noise=0.0)
    zero = VAEDataset(reader, mapper, 64, noise=0.0, pose_noise=PoseNoise(0, 0, 0, (0, 0, 0)))
    moved = VAEDataset(reader, mapper, 64, noise=0.0, pose_noise=PoseNoise(0.1, 0.05, 0.03, (0.005, 0.005, 0.01)))
    a, b, c = plain[3], zero[3], moved[3]
    assert torch.allclose(a["maps_in"], b["maps_in"], atol=1e-5) and float(abs(a["root_hat"] - b["root_hat"])) < 1e-6
    assert torch.equal(c["P"], a["P"]) and torch.equal(c["verts"], a["verts"])
    assert float((c["maps_in"][:3] - a["P"]).abs().mean()) > 1e-3
    assert float(abs(c["root_hat"] - a["root_hat"])) > 1e-5
    assert torch.equal(moved[3]["maps_in"], c["maps_in"])  # deterministic given (seed, epoch, index)
    moved.set_epoch(1)
    assert not torch.equal(moved[3]["maps_in"], c["maps_in"])
    with pytest.raises(ValueError, match="expected no pose noise with maps"):
        VAEDataset(reader, mapper, 64, maps={"image_size": 64}, pose_noise=PoseNoise(0, 0, 0, (0, 0, 0)))


def test_pose_noise_command(tmp_path, demo):
    from uvmodel.cli import app

    _, layer, aa, betas, transl, joints = demo
    with np.load(f"{DEMO}/gt.npz", allow_pickle=False) as gt:
        ids = gt["sample_id"]
    _, pred = perturb_hands(layer, aa, betas, transl, PoseNoise(0.1, 0.05, 0.04, (0.004, 0.004, 0.01)),
                            np.random.default_rng(5))
    np.savez(tmp_path / "pred.npz", sample_id=ids, hand_joints=pred.numpy().astype(np.float32))
    out = tmp_path / "noise.json"
    runner = CliRunner()
    result = runner.invoke(app, ["train", "pose-noise", str(tmp_path / "pred.npz"), "--data", DEMO, "--out", str(out)])
    assert result.exit_code == 0, result.output
    noise, record = load_pose_noise(out)
    assert noise.articulation_rad == pytest.approx(0.1, rel=0.2)
    assert record["source"]["data"] == DEMO and record["report"]["samples"] == len(ids)
    np.savez(tmp_path / "bad.npz", sample_id=ids)
    result = runner.invoke(app, ["train", "pose-noise", str(tmp_path / "bad.npz"), "--data", DEMO, "--out", str(out)])
    assert result.exit_code != 0 and "hand_joints: expected a predictions file" in result.output
    assert "Traceback" not in result.output
    result = runner.invoke(app, ["train", "graspvae", "--data", DEMO, "--maps", str(tmp_path / "pred.npz"),
                                 "--pose-noise", str(out), "--out", str(tmp_path / "run"), "--preset", "tiny"])
    assert result.exit_code != 0 and "expected one of the two" in result.output


def test_tiny_vae_training_with_pose_noise_records_it_and_scores_its_input(tmp_path):
    """Hand Only on the demo folder with a pose-noise file: the run records the noise (a resume must use the
    same), and validation scores the input map beside the decode."""
    import csv

    from uvmodel.checkpoint import CheckpointError, load_checkpoint
    from uvmodel.train.commands import run_train_vae
    from uvmodel.train.pose_noise import pose_noise_record

    noise = PoseNoise(0.15, 0.1, 0.05, (0.005, 0.005, 0.01))
    path = tmp_path / "noise.json"
    path.write_text(json.dumps(pose_noise_record(noise, {}, {"test": True})))
    run_train_vae("handonly", DEMO, None, None, None, tmp_path / "run", "tiny", progress=False, log=lambda m: None,
                  noise=0.0, pose_noise=path)
    rows = list(csv.DictReader(open(tmp_path / "run" / "history.csv")))
    # the validation set here is training samples moved by the noise: their input is centimetres off
    assert float(rows[-1]["val_input_mpjpe_rr_cm"]) > 0.5 and float(rows[-1]["val_input_pa_mpjpe_cm"]) > 0.3
    assert "val_pa_mpjpe_cm" in rows[-1]
    data = load_checkpoint(tmp_path / "run" / "best.pt", "handonly")["config"]["task"]["data"]
    assert data["pose_noise"]["articulation_rad"] == 0.15 and data["noise"] == 0.0
    other = tmp_path / "other.json"
    other.write_text(json.dumps(pose_noise_record(PoseNoise(0.3, 0.2, 0.1, (0.01, 0.01, 0.02)), {}, {"test": True})))
    with pytest.raises(CheckpointError, match="holds a run made with other options"):
        run_train_vae("handonly", DEMO, None, None, None, tmp_path / "run", "tiny", progress=False,
                      log=lambda m: None, noise=0.0, pose_noise=other)
