"""Diversity of a set of grasps, HALO's definition: k-means of canonicalised joints, entropy and cluster size."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspeval.checks import check_shape

__all__ = ["DIVERSITY_CLUSTERS", "DIVERSITY_RESTARTS", "Diversity", "canonical_joints", "diversity",
           "diversity_from_centres"]

DIVERSITY_CLUSTERS = 20  # HALO evaluate_cluster.py: cls_num = 20
DIVERSITY_RESTARTS = 20  # scipy.cluster.vq.kmeans' default iter: k-means from 20 initialisations, the best kept
_WRIST, _INDEX_MCP, _MIDDLE_MCP = 0, 5, 9  # the file order (wrist, thumb, index, middle, ring, little)


@dataclass(frozen=True)
class Diversity:
    """entropy: of the cluster histogram, nats. cluster_cm: mean distance of a grasp to its centre, cm.
    n_grasps and n_clusters (k-means drops a centre left without members)."""

    entropy: float
    cluster_cm: float
    n_grasps: int
    n_clusters: int


def canonical_joints(joints: np.ndarray, side: str = "right") -> np.ndarray:
    """Joints in the hand's own frame (HALO's ``transform_to_canonical``): the wrist at the origin, the
    middle finger's root bone along -y, the normal of the middle and index root bones along +z.

    A left hand is mirrored (y negated) first, as HALO does.

    Args:
        joints: (N, 21, 3) float, any unit, file joint order (wrist first, then thumb, index, middle, ring,
            little, base to tip).
        side: "right" or "left".

    Returns:
        (N, 21, 3) float64, the input's unit.
    """
    j = check_shape("joints", joints, ("N", 21, 3)).copy()
    if side not in ("right", "left"):
        raise ValueError(f"side: expected 'right' or 'left', got {side!r}")
    if side == "left":
        j[..., 1] *= -1.0
    j = j - j[:, _WRIST:_WRIST + 1]
    middle = j[:, _MIDDLE_MCP] / np.linalg.norm(j[:, _MIDDLE_MCP], axis=1, keepdims=True)
    index = j[:, _INDEX_MCP] / np.linalg.norm(j[:, _INDEX_MCP], axis=1, keepdims=True)
    z = np.cross(middle, index)
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    y = -middle
    x = np.cross(y, z)
    rot = np.stack([x, y, z], axis=1)  # rows: the canonical axes in the input frame
    return np.einsum("nab,njb->nja", rot, j)


def diversity_from_centres(features: np.ndarray, centres: np.ndarray) -> Diversity:
    """k-means (scipy.cluster.vq.kmeans, one run from ``centres``) then HALO's entropy and cluster size.

    Args:
        features: (N, D) float, one grasp per row (63 joint coordinates in cm for HALO).
        centres: (K, D) float, the initial centres.
    """
    from scipy.cluster.vq import kmeans

    x = check_shape("features", features, ("N", "D"))
    c = check_shape("centres", centres, ("K", x.shape[1]))
    return _histogram_entropy(x, kmeans(x, c)[0])


def diversity(joints_cm: np.ndarray, seed: int = 0, n_clusters: int = DIVERSITY_CLUSTERS,
              side: str = "right", restarts: int = DIVERSITY_RESTARTS) -> Diversity:
    """HALO's diversity of a set of grasps, seeded.

    The joints are canonicalised (``canonical_joints``) and flattened to 63 numbers in cm; k-means with
    ``n_clusters`` centres runs from ``restarts`` initialisations, each ``n_clusters`` distinct grasps drawn by
    ``numpy.random.RandomState(seed)``, keeping the lowest distortion: scipy's ``kmeans(x, k, rng=RandomState(seed))``,
    which is HALO's call after ``numpy.random.seed(seed)``. Then the entropy of the cluster histogram and the
    mean distance of each grasp to its centre.

    Args:
        joints_cm: (N, 21, 3) float, cm, any frame, file joint order; N >= n_clusters.
        seed: the initialisation's seed.
    """
    from scipy.cluster.vq import kmeans

    j = check_shape("joints_cm", joints_cm, ("N", 21, 3))
    if len(j) < n_clusters:
        raise ValueError(f"joints_cm: expected at least {n_clusters} grasps (one per cluster), got {len(j)}")
    x = canonical_joints(j, side).reshape(len(j), -1)
    rs = np.random.RandomState(seed)
    best, best_distortion = None, np.inf
    for _ in range(restarts):  # scipy's kmeans(x, k) loop, written out so that the draws are stated
        codes, distortion = kmeans(x, x[rs.choice(len(x), size=n_clusters, replace=False)])
        if distortion < best_distortion:
            best, best_distortion = codes, distortion
    return _histogram_entropy(x, best)


def _histogram_entropy(x: np.ndarray, codes: np.ndarray) -> Diversity:
    from scipy.cluster.vq import vq
    from scipy.stats import entropy

    labels, dist = vq(x, codes)
    counts, _ = np.histogram(labels, len(codes))  # HALO: histogram of the labels with one bin per centre
    return Diversity(float(entropy(counts)), float(np.mean(dist)), len(x), len(codes))
