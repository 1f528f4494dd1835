"""Batched similarity (Procrustes) and scale-translation alignment of predicted to true point sets."""

from __future__ import annotations

import numpy as np

from graspeval.checks import check_shape

__all__ = ["align_procrustes", "align_scale_translation", "procrustes_transform"]

# Guards the division by a collapsed set's norm. FreiHAND adds 1e-8 to both norms instead, which
# biases the scale by about 1e-8 / norm (nm errors on a hand); a floor keeps exact cases exact.
_SCALE_EPS = 1e-12


def _check_pair(pred: np.ndarray, gt: np.ndarray, min_points: int = 1) -> tuple[np.ndarray, np.ndarray]:
    pred = check_shape("pred", pred, ("N", "P", 3))
    gt = np.asarray(gt, dtype=np.float64)
    if gt.shape != pred.shape:
        raise ValueError(f"gt: expected shape {pred.shape} (as pred), got {gt.shape}")
    if pred.shape[1] < min_points:
        raise ValueError(f"pred: expected at least {min_points} points, got {pred.shape[1]}")
    return pred, gt


def procrustes_transform(
    pred: np.ndarray, gt: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Similarity transform (s, R, t) that maps ``pred`` onto ``gt`` in the least-squares sense.

    FreiHAND's ``align_w_scale``: centre both sets, divide each by its Frobenius norm, solve the
    orthogonal Procrustes problem, rescale. Unlike ``scipy.linalg.orthogonal_procrustes`` (which
    FreiHAND calls), R is a proper rotation (det R = +1): a mirrored prediction is not "undone"
    by a reflection (Umeyama's sign correction).

    Args:
        pred: (N, P, 3) float, metres, predicted points.
        gt: (N, P, 3) float, metres, true points in the same order.

    Returns:
        scale (N,) float64; rotmat (N, 3, 3) float64; translation (N, 3) float64, metres; such
        that ``scale[:, None, None] * pred @ rotmat.transpose(0, 2, 1) + translation[:, None]``
        is the aligned prediction.
    """
    pred, gt = _check_pair(pred, gt)
    mu_p, mu_g = pred.mean(axis=1), gt.mean(axis=1)
    p0, g0 = pred - mu_p[:, None], gt - mu_g[:, None]
    s_p = np.maximum(np.linalg.norm(p0, axis=(1, 2)), _SCALE_EPS)
    s_g = np.maximum(np.linalg.norm(g0, axis=(1, 2)), _SCALE_EPS)
    p0 /= s_p[:, None, None]
    g0 /= s_g[:, None, None]
    cov = np.einsum("npi,npj->nij", g0, p0)  # (N, 3, 3), gt x pred
    u, sigma, vt = np.linalg.svd(cov)
    sign = np.sign(np.linalg.det(u @ vt))
    sign[sign == 0] = 1.0
    d = np.ones((len(pred), 3))
    d[:, 2] = sign
    rotmat = np.einsum("nij,nj,njk->nik", u, d, vt)  # maps centred pred to centred gt
    scale_unit = (sigma * d).sum(axis=1)  # optimal scale between the unit-norm sets
    scale = scale_unit * s_g / s_p
    translation = mu_g - scale[:, None] * np.einsum("nij,nj->ni", rotmat, mu_p)
    return scale, rotmat, translation


def align_procrustes(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """``pred`` moved onto ``gt`` by the best similarity transform (see ``procrustes_transform``).

    Args:
        pred: (N, P, 3) float, metres.
        gt: (N, P, 3) float, metres.

    Returns:
        (N, P, 3) float64, metres, the aligned prediction.
    """
    scale, rotmat, translation = procrustes_transform(pred, gt)
    pred = np.asarray(pred, dtype=np.float64)
    return scale[:, None, None] * np.einsum("nij,npj->npi", rotmat, pred) + translation[:, None]


def align_scale_translation(
    pred: np.ndarray,
    gt: np.ndarray,
    scale_indices: tuple[int, int] = (0, 4),
    anchor_index: int = 0,
    points: np.ndarray | None = None,
) -> np.ndarray:
    """Scale and translate ``pred`` as HO3D's ``align_sc_tr``.

    The scale is the ratio of the lengths of one reference segment (points ``scale_indices``; the
    default (0, 4) is HO3D's own, wrist -> middle MCP in HO3D's joint order; in the FreiHAND order the
    same bone is (0, 9), see ``graspeval.metrics.pose.HO3D_SCALE_JOINTS``), then the anchor
    point (the wrist) of the prediction is moved onto that of the ground truth. No rotation.

    Args:
        pred: (N, J, 3) float, metres, predicted reference points (joints).
        gt: (N, J, 3) float, metres, true reference points.
        scale_indices: the two point indices whose distance fixes the scale.
        anchor_index: the point index brought into coincidence.
        points: optional (N, P, 3) float, metres, predicted points to move with the same transform
            (e.g. vertices aligned through their joints); default ``pred`` itself.

    Returns:
        (N, J, 3) or (N, P, 3) float64, metres, the aligned ``pred`` (or ``points``).
    """
    pred, gt = _check_pair(pred, gt, min_points=max(*scale_indices, anchor_index) + 1)
    moved = pred if points is None else np.asarray(points, dtype=np.float64)
    if moved.ndim != 3 or moved.shape[0] != pred.shape[0] or moved.shape[2] != 3:
        raise ValueError(f"points: expected shape ({pred.shape[0]}, P, 3), got {moved.shape}")
    a, b = scale_indices
    len_p = np.linalg.norm(pred[:, b] - pred[:, a], axis=1)
    len_g = np.linalg.norm(gt[:, b] - gt[:, a], axis=1)
    # HO3D leaves a degenerate prediction unscaled by its own length; keep that behaviour.
    scale = np.where(len_p > 0, len_g / np.where(len_p > 0, len_p, 1.0), len_g)
    anchor_p = pred[:, anchor_index]
    return scale[:, None, None] * (moved - anchor_p[:, None]) + gt[:, anchor_index][:, None]
