"""Contact metrics: per-vertex contact, whether a sample is in contact, contact IoU."""

from __future__ import annotations

import numpy as np

from graspeval.checks import check_shape

__all__ = ["contact_iou", "contact_ratio", "contact_vertices", "in_contact"]


def _check_distance(distance_m: np.ndarray, inside: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    distance_m = check_shape("distance_m", distance_m, ("V",))
    if inside is None:
        return distance_m, np.zeros(distance_m.shape, dtype=bool)
    inside = np.asarray(inside)
    if inside.shape != distance_m.shape or inside.dtype != bool:
        raise ValueError(f"inside: expected shape {distance_m.shape} bool, got {inside.shape} {inside.dtype}")
    return distance_m, inside


def contact_vertices(
    distance_m: np.ndarray, inside: np.ndarray | None = None, threshold_m: float = 0.004
) -> np.ndarray:
    """Hand vertices in contact: within ``threshold_m`` of the object surface (HO3D, 4 mm).

    Args:
        distance_m: (V,) float, metres, unsigned distance of each hand vertex to the object surface.
        inside: optional (V,) bool, vertices inside the object; when given they count as in
            contact whatever their depth.
        threshold_m: metres.

    Returns:
        (V,) bool.
    """
    distance_m, inside = _check_distance(distance_m, inside)
    return (distance_m <= threshold_m) | inside


def in_contact(distance_m: np.ndarray, inside: np.ndarray, threshold_m: float = 0.005) -> bool:
    """GraspTTA's sample-level contact: any hand vertex inside the object or within 5 mm of it.

    Args:
        distance_m: (V,) float, metres, distance of each hand vertex to the object surface.
        inside: (V,) bool, vertices inside the object.
        threshold_m: metres.
    """
    distance_m, inside = _check_distance(distance_m, inside)
    return bool(inside.any() or (distance_m <= threshold_m).any())


def contact_ratio(in_contact_flags: np.ndarray) -> float:
    """Share of samples in contact.

    Args:
        in_contact_flags: (N,) bool, N >= 1.
    """
    flags = np.asarray(in_contact_flags)
    if flags.ndim != 1 or len(flags) == 0 or flags.dtype != bool:
        raise ValueError(f"in_contact_flags: expected shape (N,) bool with N >= 1, got {flags.shape} {flags.dtype}")
    return float(flags.mean())


def contact_iou(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Intersection over union of predicted and true contact, over the last axis.

    When neither marks any element the two agree perfectly and the IoU is defined as 1.

    Args:
        pred: (..., V) bool, predicted contact (vertices, or flattened valid texels).
        gt: (..., V) bool, true contact, the same shape.

    Returns:
        (...) float64 in [0, 1] (a 0-d array for 1-D inputs).
    """
    pred, gt = np.asarray(pred), np.asarray(gt)
    if pred.dtype != bool or gt.dtype != bool:
        raise ValueError(f"pred, gt: expected bool arrays, got {pred.dtype} and {gt.dtype}")
    if pred.shape != gt.shape or pred.ndim == 0:
        raise ValueError(f"gt: expected shape {pred.shape} (as pred, at least 1-D), got {gt.shape}")
    inter = (pred & gt).sum(axis=-1)
    union = (pred | gt).sum(axis=-1)
    return np.where(union > 0, inter / np.maximum(union, 1), 1.0)
