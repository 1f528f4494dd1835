"""Pose and shape accuracy: MPJPE, MPVPE (absolute, root-relative, aligned), F-score, PCK AUC."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np
from scipy.spatial import cKDTree

from graspeval.checks import check_shape
from graspeval.geometry.alignment import align_procrustes, align_scale_translation

__all__ = [
    "ALIGNMENTS",
    "Alignment",
    "align",
    "auc_pck",
    "fscore",
    "fscores",
    "mpjpe",
    "mpvpe",
    "pck_curve",
    "point_errors",
]

Alignment = Literal["none", "root", "procrustes", "scale_translation"]
ALIGNMENTS: tuple[str, ...] = ("none", "root", "procrustes", "scale_translation")
ROOT_INDEX = 0  # the wrist, first of the 21 joints
# HO3D's align_sc_tr scales by the wrist -> middle MCP bone: joints (0, 4) of HO3D's order, which
# are joints (0, 9) of the FreiHAND order used here.
HO3D_SCALE_JOINTS = (0, 9)


def _check_points(name: str, value: np.ndarray, n: int | None = None) -> np.ndarray:
    return check_shape(name, value, ("N" if n is None else n, "P", 3))


def align(
    pred: np.ndarray,
    gt: np.ndarray,
    alignment: Alignment,
    pred_joints: np.ndarray | None = None,
    gt_joints: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The (pred, gt) pair after one of the protocol alignments.

    ``root`` subtracts the wrist (joint 0) from both sets; ``procrustes`` aligns ``pred`` onto
    ``gt`` by a similarity transform fitted on the points themselves (FreiHAND aligns vertices
    on vertices); ``scale_translation`` is HO3D's wrist-anchored scale from the joints (wrist -> middle MCP,
    ``HO3D_SCALE_JOINTS`` in the FreiHAND order).

    Args:
        pred: (N, P, 3) float, metres, predicted joints or vertices.
        gt: (N, P, 3) float, metres, true joints or vertices.
        alignment: one of ``ALIGNMENTS``.
        pred_joints: (N, 21, 3) float, metres; the joints that define ``root`` and
            ``scale_translation`` when ``pred`` are vertices; default ``pred``.
        gt_joints: (N, 21, 3) float, metres, as ``pred_joints`` for the ground truth.

    Returns:
        (pred, gt), each (N, P, 3) float64, metres.
    """
    pred = _check_points("pred", pred)
    gt = _check_points("gt", gt, len(pred))
    if gt.shape != pred.shape:
        raise ValueError(f"gt: expected shape {pred.shape} (as pred), got {gt.shape}")
    if alignment not in ALIGNMENTS:
        raise ValueError(f"alignment: expected one of {ALIGNMENTS}, got {alignment!r}")
    if alignment == "none":
        return pred, gt
    if alignment == "procrustes":
        return align_procrustes(pred, gt), gt
    if (pred_joints is None) != (gt_joints is None):
        raise ValueError("pred_joints, gt_joints: expected both or neither")
    pj = pred if pred_joints is None else _check_points("pred_joints", pred_joints, len(pred))
    gj = gt if gt_joints is None else _check_points("gt_joints", gt_joints, len(pred))
    if alignment == "root":
        return pred - pj[:, ROOT_INDEX, None], gt - gj[:, ROOT_INDEX, None]
    return align_scale_translation(pj, gj, scale_indices=HO3D_SCALE_JOINTS, points=pred), gt


def point_errors(
    pred: np.ndarray,
    gt: np.ndarray,
    alignment: Alignment = "none",
    pred_joints: np.ndarray | None = None,
    gt_joints: np.ndarray | None = None,
) -> np.ndarray:
    """Euclidean error per point after ``align`` (same arguments).

    Returns:
        (N, P) float64, metres.
    """
    p, g = align(pred, gt, alignment, pred_joints, gt_joints)
    return np.linalg.norm(p - g, axis=2)


def mpjpe(pred_joints: np.ndarray, gt_joints: np.ndarray, alignment: Alignment = "none") -> np.ndarray:
    """Mean per-joint position error per sample.

    Args:
        pred_joints: (N, 21, 3) float, metres, wrist first.
        gt_joints: (N, 21, 3) float, metres.
        alignment: one of ``ALIGNMENTS``.

    Returns:
        (N,) float64, metres.
    """
    return point_errors(pred_joints, gt_joints, alignment).mean(axis=1)


def mpvpe(
    pred_verts: np.ndarray,
    gt_verts: np.ndarray,
    alignment: Alignment = "none",
    pred_joints: np.ndarray | None = None,
    gt_joints: np.ndarray | None = None,
) -> np.ndarray:
    """Mean per-vertex position error per sample.

    Args:
        pred_verts: (N, V, 3) float, metres.
        gt_verts: (N, V, 3) float, metres.
        alignment: one of ``ALIGNMENTS``; ``root`` and ``scale_translation`` need the joints.
        pred_joints: (N, 21, 3) float, metres (wrist and HO3D's scale segment).
        gt_joints: (N, 21, 3) float, metres.

    Returns:
        (N,) float64, metres.
    """
    if alignment in ("root", "scale_translation") and pred_joints is None:
        raise ValueError(f"pred_joints: required for MPVPE with alignment {alignment!r}, got None")
    return point_errors(pred_verts, gt_verts, alignment, pred_joints, gt_joints).mean(axis=1)


def fscore(
    pred_verts: np.ndarray,
    gt_verts: np.ndarray,
    threshold_m: float,
    alignment: Alignment = "none",
) -> np.ndarray:
    """F-score between predicted and true vertex sets at a distance threshold (FreiHAND).

    Precision: share of predicted points whose nearest true point is closer than the threshold;
    recall: the same from the true points; F = 2 P R / (P + R), 0 when both are 0. Strict ``<``
    as in FreiHAND. ``alignment`` may be ``none`` or ``procrustes`` (FreiHAND reports the latter).

    Args:
        pred_verts: (N, V, 3) float, metres.
        gt_verts: (N, V2, 3) float, metres (V2 == V when aligning).
        threshold_m: distance threshold, metres (0.005 and 0.015 in the protocol).
        alignment: ``none`` or ``procrustes``.

    Returns:
        (N,) float64 in [0, 1].
    """
    return fscores(pred_verts, gt_verts, (threshold_m,), alignment)[:, 0]


def fscores(
    pred_verts: np.ndarray,
    gt_verts: np.ndarray,
    thresholds_m: Sequence[float],
    alignment: Alignment = "none",
) -> np.ndarray:
    """``fscore`` at several thresholds, the nearest-point distances computed once per sample.

    Args:
        pred_verts: (N, V, 3) float, metres. gt_verts: (N, V2, 3) float, metres (V2 == V when aligning).
        thresholds_m: T distance thresholds, metres. alignment: ``none`` or ``procrustes``.

    Returns:
        (N, T) float64 in [0, 1].
    """
    pred = _check_points("pred_verts", pred_verts)
    gt = _check_points("gt_verts", gt_verts, len(pred))
    if alignment not in ("none", "procrustes"):
        raise ValueError(f"alignment: expected 'none' or 'procrustes', got {alignment!r}")
    if alignment == "procrustes":
        pred, gt = align(pred, gt, "procrustes")
    out = np.zeros((len(pred), len(thresholds_m)))
    # nearest distances beyond the largest threshold are never counted: the search stops there (inf)
    bound = float(max(thresholds_m, default=0.0))
    for i in range(len(pred)):
        d_pred, _ = cKDTree(gt[i]).query(pred[i], distance_upper_bound=bound)
        d_gt, _ = cKDTree(pred[i]).query(gt[i], distance_upper_bound=bound)
        for j, threshold in enumerate(thresholds_m):
            precision = float(np.mean(d_pred < threshold))
            recall = float(np.mean(d_gt < threshold))
            if precision + recall > 0:
                out[i, j] = 2.0 * precision * recall / (precision + recall)
    return out


def _check_errors(errors: np.ndarray) -> np.ndarray:
    return check_shape("errors", errors, ("N", "P"))


def pck_curve(
    errors: np.ndarray, max_threshold_m: float = 0.05, steps: int = 100
) -> tuple[np.ndarray, np.ndarray]:
    """Percentage of correct keypoints over thresholds 0..max (FreiHAND's EvalUtil, ``<=``).

    Args:
        errors: (N, P) float, metres, per-sample per-point errors (e.g. ``point_errors``).
        max_threshold_m: the largest threshold, metres.
        steps: number of thresholds, ``np.linspace(0, max, steps)``.

    Returns:
        thresholds (steps,) float64, metres; pck (steps,) float64 in [0, 1], the mean over points
        of each point's share of samples within the threshold.
    """
    errors = _check_errors(errors)
    thresholds = np.linspace(0.0, max_threshold_m, steps)
    pck = (errors[None, :, :] <= thresholds[:, None, None]).mean(axis=1).mean(axis=1)
    return thresholds, pck


def auc_pck(errors: np.ndarray, max_threshold_m: float = 0.05, steps: int = 100) -> float:
    """Area under the PCK curve by the trapezoid rule, divided by the threshold range: in [0, 1].

    FreiHAND averages per-keypoint AUCs; with every point visible in every sample that equals
    the AUC of the mean curve computed here (the integral is linear).

    Args:
        errors: (N, P) float, metres.
        max_threshold_m: the curve spans 0..max_threshold_m metres.
        steps: number of thresholds.

    Returns:
        float in [0, 1].
    """
    thresholds, pck = pck_curve(errors, max_threshold_m, steps)
    return float(np.trapezoid(pck, thresholds) / np.trapezoid(np.ones_like(thresholds), thresholds))
