"""MANO Fit: joint frames, limits and prior; fitting vertices posed from known parameters recovers them; noise
degrades the fit gracefully; `uvmodel fit` writes a valid file and fit.json; CLI mistakes exit 2."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from uvmodel.hand import HandLayer
from uvmodel.hand.limits import JointLimits, PosePrior, anatomical_angles, joint_frames, limit_excess, prior_energy
from uvmodel.infer.fit import FitConfig, fit_hand

DEMO = Path("assets/demo")
REPO = Path(__file__).resolve().parents[2]
FAST = FitConfig(adam_steps=100, lbfgs_steps=60)  # enough for these two-sample batches (seconds)


@pytest.fixture(scope="module")
def layer():
    return HandLayer("openhand-right", dtype=torch.float64)


def _known_hands(layer, n: int, seed: int):
    """Hands posed from parameters drawn inside the joint limits: (axis_angle, betas, transl, HandOutput)."""
    rng = np.random.default_rng(seed)
    lo, hi = JointLimits().bounds()
    angles = rng.uniform(0.7 * lo, 0.7 * hi)[None].repeat(n, 0) * rng.uniform(0.5, 1.0, (n, 1, 1))
    fingers = np.einsum("jrk,bjr->bjk", joint_frames(layer.data), angles)
    glob = Rotation.random(n, random_state=seed).as_rotvec()
    aa = torch.tensor(np.concatenate([glob[:, None], fingers], axis=1))
    betas = torch.tensor(rng.uniform(-0.9, 0.9, (n, layer.n_shape)))
    transl = torch.tensor(rng.normal(0.0, 0.05, (n, 3)) + [0.0, 0.0, 0.5])
    with torch.no_grad():
        return aa, betas, transl, layer(aa, betas, transl)


def test_joint_frames_limits_and_prior_by_hand(layer):
    frames = joint_frames(layer.data)
    assert np.allclose(np.einsum("jab,jcb->jac", frames, frames), np.eye(3), atol=1e-12)
    # a pure flexion of 0.5 rad about joint 1's flexion axis reads back as (0.5, 0, 0)
    aa = torch.zeros(1, 15, 3, dtype=torch.float64)
    aa[0, 0] = 0.5 * torch.tensor(frames[0, 0])
    angles = anatomical_angles(aa, torch.tensor(frames))
    assert torch.allclose(angles[0, 0], torch.tensor([0.5, 0.0, 0.0], dtype=torch.float64))
    lo, hi = (torch.tensor(b) for b in JointLimits().bounds())
    assert limit_excess(angles, lo, hi).item() == 0.0
    over = angles.clone()
    over[0, 0, 0] = hi[0, 0] + 0.1  # 0.1 rad past the index base's flexion limit
    over[0, 4, 1] = lo[4, 1] - 0.2
    assert limit_excess(over, lo, hi).item() == pytest.approx(0.1 ** 2 + 0.2 ** 2)
    stds = torch.tensor(PosePrior().stds())
    assert prior_energy(angles, stds).item() == pytest.approx((0.5 / 1.0) ** 2)


def test_fit_recovers_known_parameters_below_a_millimetre(layer):
    aa, betas, transl, hand = _known_hands(layer, 2, seed=3)
    res = fit_hand(layer, hand.verts, FAST)
    err = np.linalg.norm(res.verts - hand.verts.numpy(), axis=-1) * 1000
    assert err.mean(axis=1).max() < 1.0 and np.allclose(res.residual_mm, err.mean(axis=1))
    assert np.linalg.norm(res.joints - hand.joints.numpy(), axis=-1).max() * 1000 < 2.0
    # the parameters themselves: the returned ones pose the returned mesh, and the pose is the true one
    with torch.no_grad():
        again = layer(torch.tensor(res.axis_angle), torch.tensor(res.betas), torch.tensor(res.transl)).verts.numpy()
    assert np.abs(again - res.verts).max() < 1e-9
    rot_err = (Rotation.from_rotvec(res.axis_angle[:, 0]).inv() * Rotation.from_rotvec(aa[:, 0].numpy())).magnitude()
    assert rot_err.max() < 0.02  # radians
    assert np.median(np.abs(res.axis_angle[:, 1:] - aa[:, 1:].numpy())) < 0.02
    assert (res.limit_excess == 0).all()
    # deterministic
    assert np.array_equal(fit_hand(layer, hand.verts, FAST).verts, res.verts)


def test_noisy_targets_degrade_the_fit_gracefully(layer):
    _, _, _, hand = _known_hands(layer, 2, seed=4)
    rng = np.random.default_rng(0)
    errors = []
    for sigma in (0.0, 0.002, 0.005):  # metres per coordinate
        noisy = hand.verts + torch.tensor(rng.normal(0.0, sigma, hand.verts.shape))
        res = fit_hand(layer, noisy, FAST)
        errors.append(float((np.linalg.norm(res.verts - hand.verts.numpy(), axis=-1) * 1000).mean()))
        if sigma:  # the residual is about the noise (3D RMS sigma sqrt 3), the error to the clean hand far below it
            assert res.rms_mm.mean() == pytest.approx(1000 * sigma * 3 ** 0.5, rel=0.15)
            assert errors[-1] < 0.4 * 1000 * sigma * 3 ** 0.5
    assert errors[0] < errors[1] < errors[2]


def test_fit_checks_its_targets(layer):
    with pytest.raises(ValueError, match=r"targets: expected shape \(B, 1646, 3\)"):
        fit_hand(layer, torch.zeros(1, 21, 3, dtype=torch.float64))
    with pytest.raises(ValueError, match="adam_steps, lbfgs_steps, restarts >= 0"):
        FitConfig(adam_steps=0, lbfgs_steps=0)


def _cli(*args):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run([sys.executable, "-m", "uvmodel", *args], capture_output=True, text=True, env=env, cwd=REPO)


def _few_samples(tmp_path: Path, n: int = 2) -> Path:
    """The demo ground truth's first n samples as a prediction file (meshes of the open hand)."""
    from graspeval.io.schema import read_hand_set, write_hand_set

    gt = read_hand_set(DEMO / "gt.npz")
    path = tmp_path / "pred.npz"
    write_hand_set(path, sample_id=gt.sample_id[:n], hand_verts=gt.hand_verts[:n], hand_model=gt.hand_model,
                   object_id=gt.object_id[:n], object_pose=gt.object_pose[:n], contact=gt.contact[:n])
    return path


def test_fit_cli_writes_schema_v1_and_its_record(tmp_path):
    from graspeval.io.schema import read_hand_set

    pred = _few_samples(tmp_path)
    out = tmp_path / "fit" / "fit.npz"
    res = _cli("fit", "--pred", str(pred), "--out", str(out), "--data", str(DEMO), "--adam-steps", "60",
               "--steps", "40")
    assert res.returncode == 0, res.stderr[-2000:]
    hs = read_hand_set(out)
    src = read_hand_set(pred)
    assert list(hs.sample_id) == list(src.sample_id) and hs.hand_model == "openhand-right"
    assert np.array_equal(hs.object_pose, src.object_pose) and np.array_equal(hs.contact, src.contact)
    record = json.loads((out.parent / "fit.json").read_text())
    assert record["config"]["lbfgs_steps"] == 40 and record["targets"] == "vertices" and len(record["samples"]) == 2
    per = [s["residual_mm"] for s in record["samples"]]
    assert all(0 <= r < 5 for r in per)  # the demo's own hands: the layer made them (limits may pull a little)
    with np.load(out.parent / "fit_params.npz", allow_pickle=False) as params:
        assert params["axis_angle"].shape == (2, 16, 3) and params["betas"].shape == (2, 9)


def test_fit_cli_user_mistakes_exit_2_without_traceback(tmp_path):
    pred = _few_samples(tmp_path)
    other = tmp_path / "other"
    other.mkdir()
    (other / "index.json").write_text(json.dumps({"samples": []}))
    cases = [
        (["fit", "--pred", str(tmp_path / "none.npz"), "--out", str(tmp_path / "f.npz")], "--pred: "),
        (["fit", "--pred", str(pred), "--out", str(tmp_path / "f.txt")], "--out: expected a file ending in .npz"),
        (["fit", "--pred", str(pred), "--out", str(tmp_path / "f.npz"), "--data", str(other)],
         "2 samples of"),
        (["fit", "--pred", str(DEMO / "index.json"), "--out", str(tmp_path / "f.npz")], "index.json"),
    ]
    for args, message in cases:
        res = _cli(*args)
        assert res.returncode == 2 and message in res.stderr and "Traceback" not in res.stderr, (args, res.stderr)


def test_a_users_mano_is_fitted_to_the_joints(tmp_path):
    """Another topology than the prediction's (a user's MANO for open-hand meshes): the fit uses the 21 joints."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("dataset_fixtures", REPO / "tests/graspeval/dataset_fixtures.py")
    fixtures = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(fixtures)
    mano = fixtures.write_mano(tmp_path / "mano", sides=("right",))
    pred = _few_samples(tmp_path, 1)
    out = tmp_path / "fit.npz"
    res = _cli("fit", "--pred", str(pred), "--out", str(out), "--mano-dir", str(mano), "--adam-steps", "30",
               "--steps", "20")
    assert res.returncode == 0, res.stderr[-2000:]
    record = json.loads((tmp_path / "fit.json").read_text())
    assert record["hand_model"] == "mano-right" and record["targets"].startswith("joints")
    with np.load(out, allow_pickle=False) as f:
        assert f["hand_verts"].shape == (1, 778, 3) and "contact" not in f.files


def test_restarts_keep_the_best_start_per_sample(layer):
    _, _, _, hand = _known_hands(layer, 2, seed=5)
    config = FitConfig(adam_steps=20, lbfgs_steps=10, restarts=2, seed=1)
    res = fit_hand(layer, hand.verts, config)
    assert res.verts.shape == (2, 1646, 3) and res.axis_angle.shape == (2, 16, 3)
    assert np.array_equal(fit_hand(layer, hand.verts, config).energy, res.energy)  # the seed fixes the starts
    other = fit_hand(layer, hand.verts, FitConfig(adam_steps=20, lbfgs_steps=10, restarts=2, seed=2))
    assert not np.array_equal(other.energy, res.energy)
