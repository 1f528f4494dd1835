"""Tests of contact precision / recall / F1 against the truth and of ARCTIC's contact deviation."""

import numpy as np
import pytest

from graspeval.metrics.contact_truth import contact_deviation, contact_prf


def test_prf_matches_counting_loop():
    rng = np.random.default_rng(0)
    for _ in range(20):
        pred, gt = rng.random(60) < 0.3, rng.random(60) < 0.3
        tp = sum(p and g for p, g in zip(pred, gt))
        r = contact_prf(pred, gt)
        assert r.precision == pytest.approx(tp / pred.sum())
        assert r.recall == pytest.approx(tp / gt.sum())
        assert r.f1 == pytest.approx(2 * r.precision * r.recall / (r.precision + r.recall))


def test_prf_edge_cases():
    none, all_ = np.zeros(5, bool), np.ones(5, bool)
    assert contact_prf(none, none) == contact_prf(all_, all_)
    assert (contact_prf(none, none).precision, contact_prf(none, none).f1) == (1.0, 1.0)
    r = contact_prf(none, all_)  # touches nothing where the truth touches: not precise, no recall
    assert (r.precision, r.recall, r.f1) == (0.0, 0.0, 0.0)
    r = contact_prf(all_, np.array([True, False, False, False, False]))
    assert (r.precision, r.recall, r.f1) == (0.2, 1.0, pytest.approx(1 / 3))


def test_contact_deviation_analytic():
    # true hand 1 mm and 2 mm off a plane z = 0 (object points below them), a third vertex 5 mm off: not a pair
    gt_points = np.array([[0.0, 0, 0], [0.01, 0, 0], [0.02, 0, 0]])
    gt_dist = np.array([0.001, 0.002, 0.005])
    pred = gt_points + [0.0, 0.0, 0.004]  # predicted hand 4 mm above each object point
    assert contact_deviation(pred, gt_dist, gt_points) == pytest.approx(0.004)
    pred[1] += [0.003, 0, 0]  # one vertex also slid 3 mm: 5 mm from its point
    assert contact_deviation(pred, gt_dist, gt_points) == pytest.approx((0.004 + 0.005) / 2)
    assert contact_deviation(pred, np.full(3, 0.01), gt_points) is None
    with np.errstate(invalid="ignore"):  # NaN points beyond the threshold are never read
        far = gt_points.copy()
        far[2] = np.nan
        assert contact_deviation(pred, gt_dist, far) == pytest.approx(0.0045)


def test_bad_input():
    with pytest.raises(ValueError, match="expected two"):
        contact_prf(np.zeros(3, bool), np.zeros(4, bool))
    with pytest.raises(ValueError, match="gt_distance_m: expected shape"):
        contact_deviation(np.zeros((3, 3)), np.zeros(4), np.zeros((3, 3)))
