"""Penetration and contact terms over the whole hand or only over a contact region (the UV mask's saving)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspeval.geometry.distance import surface_distance

__all__ = ["ContactTerms", "contact_terms", "grow_region"]


@dataclass(frozen=True)
class ContactTerms:
    """penetration_m: mean distance to the object surface of the hand vertices inside it (L_pene),
    metres, 0 when none; inside: (K,) int64 ids of those vertices; contact: (L,) int64 ids of the
    vertices within ``threshold_m`` of the surface or inside (the contact vertices); n_tested: how
    many vertices were tested."""

    penetration_m: float
    inside: np.ndarray
    contact: np.ndarray
    n_tested: int


def contact_terms(hand_verts: np.ndarray, obj, vertex_ids: np.ndarray | None = None,
                  threshold_m: float = 0.004) -> ContactTerms:
    """Inside test and surface distance for the given vertices only (all when ``vertex_ids`` is None).

    Args:
        hand_verts: (V, 3) float, metres, the object's frame.
        obj: ``graspeval.metrics.penetration.ObjectGeometry`` of the object.
        vertex_ids: optional (K,) int, the region to test (e.g. from the predicted contact mask).
        threshold_m: contact distance, metres.

    Returns:
        ContactTerms with ids into ``hand_verts``; equal to the whole-hand result whenever the
        region holds every contact vertex.
    """
    hand_verts = np.asarray(hand_verts, dtype=np.float64)
    if hand_verts.ndim != 2 or hand_verts.shape[1] != 3:
        raise ValueError(f"hand_verts: expected shape (V, 3), got {hand_verts.shape}")
    ids = np.arange(len(hand_verts)) if vertex_ids is None else np.asarray(vertex_ids, dtype=np.int64)
    points = hand_verts[ids]
    inside = obj.inside(points)
    dist = surface_distance(points, obj.surface, max_distance_m=threshold_m).distance  # exact within the threshold
    # the depth of every inside vertex, however deep (the cutoff query is exact only within the threshold)
    pene = float(surface_distance(points[inside], obj.surface).distance.mean()) if inside.any() else 0.0
    return ContactTerms(pene, ids[inside], ids[inside | (dist <= threshold_m)], len(ids))


def grow_region(faces: np.ndarray, vertex_ids: np.ndarray, n_verts: int, rings: int = 1) -> np.ndarray:
    """(K',) int64 sorted ids: the region plus ``rings`` rings of mesh neighbours (faces (F, 3) int)."""
    region = np.zeros(n_verts, dtype=bool)
    region[np.asarray(vertex_ids, dtype=np.int64)] = True
    faces = np.asarray(faces, dtype=np.int64)
    for _ in range(rings):
        region[faces[region[faces].any(axis=1)].ravel()] = True
    return np.flatnonzero(region)
