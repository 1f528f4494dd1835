"""Tests of MPJPE / MPVPE, F-score and PCK AUC against loops and analytic cases."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from graspeval.metrics.pose import auc_pck, fscore, fscores, mpjpe, mpvpe, pck_curve


def test_translation_by_one_cm():
    rng = np.random.default_rng(0)
    gt = rng.normal(size=(5, 21, 3)) * 0.05
    pred = gt + np.array([0.01, 0.0, 0.0])
    np.testing.assert_allclose(mpjpe(pred, gt), 0.01, rtol=1e-12)
    for alignment in ("root", "procrustes", "scale_translation"):
        np.testing.assert_allclose(mpjpe(pred, gt, alignment), 0.0, atol=1e-12)
    verts = rng.normal(size=(5, 100, 3)) * 0.05
    np.testing.assert_allclose(mpvpe(verts + [0, 0.01, 0], verts), 0.01, rtol=1e-12)
    aligned = mpvpe(verts + [0, 0.01, 0], verts, "root", pred_joints=pred + [0, 0.01, 0], gt_joints=pred)
    np.testing.assert_allclose(aligned, 0.0, atol=1e-12)


def test_mpjpe_matches_loop():
    rng = np.random.default_rng(1)
    pred, gt = rng.normal(size=(4, 21, 3)), rng.normal(size=(4, 21, 3))
    slow = [np.mean([np.linalg.norm(pred[n, j] - gt[n, j]) for j in range(21)]) for n in range(4)]
    np.testing.assert_allclose(mpjpe(pred, gt), slow)
    slow_rr = [np.mean([np.linalg.norm((pred[n, j] - pred[n, 0]) - (gt[n, j] - gt[n, 0])) for j in range(21)])
               for n in range(4)]
    np.testing.assert_allclose(mpjpe(pred, gt, "root"), slow_rr)


def test_procrustes_mpvpe_removes_similarity():
    rng = np.random.default_rng(2)
    gt = rng.normal(size=(3, 200, 3)) * 0.05
    rot = Rotation.random(3, random_state=3).as_matrix()
    pred = 0.8 * np.einsum("nij,npj->npi", rot, gt) + 0.1
    np.testing.assert_allclose(mpvpe(pred, gt, "procrustes"), 0.0, atol=1e-12)
    assert (mpvpe(pred, gt) > 0.01).all()


def test_mpvpe_needs_joints_for_root():
    with pytest.raises(ValueError, match="pred_joints"):
        mpvpe(np.zeros((1, 5, 3)), np.zeros((1, 5, 3)), "root")


def _fscore_slow(pred, gt, th):
    d_pred = np.array([min(np.linalg.norm(p - g) for g in gt) for p in pred])
    d_gt = np.array([min(np.linalg.norm(g - p) for p in pred) for g in gt])
    pr, rc = np.mean(d_pred < th), np.mean(d_gt < th)
    return 0.0 if pr + rc == 0 else 2 * pr * rc / (pr + rc)


def test_fscore_matches_loop_and_extremes():
    rng = np.random.default_rng(4)
    gt = rng.uniform(0, 0.05, size=(2, 60, 3))
    pred = gt + rng.normal(scale=0.004, size=gt.shape)
    for th in (0.005, 0.015):
        fast = fscore(pred, gt, th)
        np.testing.assert_allclose(fast, [_fscore_slow(pred[i], gt[i], th) for i in range(2)])
    np.testing.assert_allclose(fscore(gt, gt, 0.005), 1.0)
    np.testing.assert_allclose(fscore(gt + 1.0, gt, 0.005), 0.0)
    np.testing.assert_allclose(fscore(2.0 * gt + 1.0, gt, 0.005, "procrustes"), 1.0)


def test_fscores_equal_fscore_at_each_threshold():
    rng = np.random.default_rng(3)
    gt = rng.normal(scale=0.05, size=(3, 60, 3))
    pred = gt + rng.normal(scale=0.006, size=gt.shape)
    thresholds = (0.002, 0.005, 0.015)
    for alignment in ("none", "procrustes"):
        many = fscores(pred, gt, thresholds, alignment)
        assert many.shape == (3, 3) and len(np.unique(many)) > 3
        for j, t in enumerate(thresholds):
            assert np.array_equal(many[:, j], fscore(pred, gt, t, alignment))


def test_auc_extremes_and_trapezoid():
    assert auc_pck(np.zeros((10, 21))) == pytest.approx(1.0)
    assert auc_pck(np.full((10, 21), 0.051)) == pytest.approx(0.0)
    # Errors uniform at 25 mm: PCK is a step at 25 mm, the area about one half.
    assert auc_pck(np.full((3, 21), 0.025)) == pytest.approx(0.5, abs=0.011)
    rng = np.random.default_rng(5)
    err = rng.uniform(0, 0.06, size=(7, 21))
    thresholds, pck = pck_curve(err)
    slow_pck = [np.mean([np.mean(err[:, j] <= t) for j in range(21)]) for t in np.linspace(0, 0.05, 100)]
    np.testing.assert_allclose(pck, slow_pck)
    slow_auc = sum((pck[i] + pck[i + 1]) / 2 * (thresholds[i + 1] - thresholds[i]) for i in range(99)) / 0.05
    assert auc_pck(err) == pytest.approx(slow_auc)
