"""Contact against the truth: per-vertex precision, recall and F1, and ARCTIC's contact deviation."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspeval.checks import check_shape

__all__ = ["CONTACT_PRF_THRESHOLDS_M", "CDEV_THRESHOLD_M", "ContactPRF", "contact_deviation", "contact_prf"]

CONTACT_PRF_THRESHOLDS_M = (0.004, 0.002)  # the 4 mm contact rule (HO3D) and a stricter 2 mm one
CDEV_THRESHOLD_M = 0.003  # ARCTIC: true hand-object pairs within 3 mm


@dataclass(frozen=True)
class ContactPRF:
    """Per-vertex contact precision, recall and F1 of one sample, each in [0, 1]."""

    precision: float
    recall: float
    f1: float


def contact_prf(pred: np.ndarray, gt: np.ndarray) -> ContactPRF:
    """Precision, recall and F1 of predicted against true per-vertex contact.

    Convention for empty sets (as ``contact_iou``'s): no predicted and no true contact agree perfectly
    (1, 1, 1); an empty predicted set has precision 1 only when the truth is empty too, else 0 (and recall
    likewise), so a prediction that touches nothing never scores as a precise one.

    Args:
        pred: (V,) bool, predicted contact. gt: (V,) bool, true contact.
    """
    pred, gt = np.asarray(pred), np.asarray(gt)
    if pred.dtype != bool or gt.dtype != bool or pred.ndim != 1 or pred.shape != gt.shape:
        raise ValueError(f"pred, gt: expected two (V,) bool arrays of one shape, got {pred.shape} {pred.dtype} "
                         f"and {gt.shape} {gt.dtype}")
    tp, n_pred, n_gt = int((pred & gt).sum()), int(pred.sum()), int(gt.sum())
    if n_pred == 0 and n_gt == 0:
        return ContactPRF(1.0, 1.0, 1.0)
    precision = tp / n_pred if n_pred else 0.0
    recall = tp / n_gt if n_gt else 0.0
    return ContactPRF(precision, recall, 2.0 * tp / (n_pred + n_gt))


def contact_deviation(pred_verts: np.ndarray, gt_distance_m: np.ndarray, gt_object_points: np.ndarray,
                      threshold_m: float = CDEV_THRESHOLD_M) -> float | None:
    """ARCTIC's contact deviation: over the true contact pairs, the mean distance of the predicted hand vertex
    to its object point.

    A true pair is a hand vertex whose true distance to the object is at most ``threshold_m``, with its object
    point (ARCTIC: the nearest object vertex); both hands are in the object's model frame (each brought there by
    its own object pose), so the object point moves with the predicted object.

    Args:
        pred_verts: (V, 3) float, metres, predicted hand, object model frame (predicted pose).
        gt_distance_m: (V,) float, metres, true hand vertex -> object point distances.
        gt_object_points: (V, 3) float, metres, model frame, each true vertex's object point (NaN where
            farther than the threshold is allowed).
        threshold_m: metres.

    Returns:
        metres, or None when the truth has no contact pair.
    """
    pred_verts = check_shape("pred_verts", pred_verts, ("V", 3))
    gt_distance_m = check_shape("gt_distance_m", gt_distance_m, (len(pred_verts),))
    gt_object_points = check_shape("gt_object_points", gt_object_points, (len(pred_verts), 3))
    pairs = gt_distance_m <= threshold_m
    if not pairs.any():
        return None
    return float(np.linalg.norm(pred_verts[pairs] - gt_object_points[pairs], axis=1).mean())
