"""Exact point-to-mesh-surface distances and closest points, pruned by KD-trees."""

from __future__ import annotations

from dataclasses import dataclass
from itertools import chain

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["SurfaceIndex", "SurfaceDistance", "build_surface_index", "closest_points_on_triangles",
           "surface_distance", "vertex_distance"]

_SEED_TRIANGLES = 8  # nearest centroids whose exact distances give each point's upper bound
_PAIR_BUDGET = 1_000_000
_MAX_SIZE_CLASS = 8  # triangles up to 2^8 times the median radius get a class of their own, larger ones share


@dataclass(frozen=True, eq=False)
class SurfaceIndex:
    """Precomputed search structure of one mesh surface.

    tris: (F, 3, 3) float64 metres; centroid_tree: cKDTree over the (F, 3) triangle centroids;
    radius: (F,) float64 metres, each triangle's bounding-sphere radius about its centroid;
    vertex_tree: cKDTree over the (V, 3) vertices.
    """

    tris: np.ndarray
    centroid_tree: cKDTree
    radius: np.ndarray
    vertex_tree: cKDTree
    # (triangle ids, cKDTree over their centroids, their largest radius) per size class, so that a few
    # large triangles (procedural meshes) do not widen every point's search to the whole mesh
    groups: tuple[tuple[np.ndarray, cKDTree, float], ...] = ()
    box_lo: np.ndarray | None = None  # (F, 3) float64 metres, each triangle's axis-aligned bounding box
    box_hi: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class SurfaceDistance:
    """distance (M,) float64 metres (inf where skipped); closest (M, 3) float64 metres (nan where
    skipped); triangle (M,) int64 face index (-1 where skipped)."""

    distance: np.ndarray
    closest: np.ndarray
    triangle: np.ndarray


def build_surface_index(vertices: np.ndarray, faces: np.ndarray) -> SurfaceIndex:
    """Build the ``SurfaceIndex`` of a mesh.

    Args:
        vertices: (V, 3) float, metres.
        faces: (F, 3) int, F >= 1.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise ValueError(f"vertices: expected shape (V, 3), got {vertices.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        raise ValueError(f"faces: expected shape (F, 3) with F >= 1, got {faces.shape}")
    tris = vertices[faces.astype(np.int64)]
    centroid = tris.mean(axis=1)
    radius = np.linalg.norm(tris - centroid[:, None], axis=2).max(axis=1)
    return SurfaceIndex(tris, cKDTree(centroid), radius, cKDTree(vertices), _size_groups(centroid, radius),
                        tris.min(axis=1), tris.max(axis=1))


def _size_groups(centroid: np.ndarray, radius: np.ndarray) -> tuple[tuple[np.ndarray, cKDTree, float], ...]:
    """Triangles in classes of bounding radius a factor 2 apart (relative to the median), one tree each."""
    scale = max(float(np.median(radius)), 1e-12)
    cls = np.clip(np.floor(np.log2(np.maximum(radius, 1e-12) / scale)), -1, _MAX_SIZE_CLASS).astype(np.int64)
    groups = []
    for c in np.unique(cls):
        ids = np.flatnonzero(cls == c)
        groups.append((ids, cKDTree(centroid[ids]), float(radius[ids].max())))
    return tuple(groups)


def closest_points_on_triangles(points: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Closest point on each triangle to the paired point (Ericson, Real-Time Collision
    Detection 5.1.5: Voronoi regions of vertices, edges and face).

    Args:
        points: (K, 3) float, metres.
        tris: (K, 3, 3) float, metres, the paired triangles' corners.

    Returns:
        (K, 3) float64, metres.
    """
    p = np.asarray(points, dtype=np.float64)
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = np.einsum("ki,ki->k", ab, ap), np.einsum("ki,ki->k", ac, ap)
    bp = p - b
    d3, d4 = np.einsum("ki,ki->k", ab, bp), np.einsum("ki,ki->k", ac, bp)
    cp = p - c
    d5, d6 = np.einsum("ki,ki->k", ab, cp), np.einsum("ki,ki->k", ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v_face, w_face = vb / denom, vc / denom
        t_ab, t_ac = d1 / (d1 - d3), d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    out = a + v_face[:, None] * ab + w_face[:, None] * ac
    # Later assignments win: order from the face interior out to the vertices.
    on_bc = (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)
    out[on_bc] = b[on_bc] + t_bc[on_bc, None] * (c - b)[on_bc]
    on_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    out[on_ac] = a[on_ac] + t_ac[on_ac, None] * ac[on_ac]
    on_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    out[on_ab] = a[on_ab] + t_ab[on_ab, None] * ab[on_ab]
    for mask, corner in (((d6 >= 0) & (d5 <= d6), c), ((d3 >= 0) & (d4 <= d3), b), ((d1 <= 0) & (d2 <= 0), a)):
        out[mask] = corner[mask]
    bad = ~np.isfinite(out).all(axis=1)  # degenerate triangle: fall back to its nearest corner
    if bad.any():
        corners = tris[bad]
        k = np.argmin(np.linalg.norm(corners - p[bad, None], axis=2), axis=1)
        out[bad] = corners[np.arange(len(k)), k]
    return out


def _pair_min(points, tris, pi, ti, m):
    """Per point, the nearest of its candidate triangles (pairs pi, ti)."""
    best_d = np.full(m, np.inf)
    best_t = np.full(m, -1, dtype=np.int64)
    best_q = np.full((m, 3), np.nan)
    for s in range(0, len(pi), _PAIR_BUDGET):
        p_, t_ = pi[s : s + _PAIR_BUDGET], ti[s : s + _PAIR_BUDGET]
        q = closest_points_on_triangles(points[p_], tris[t_])
        d = np.linalg.norm(points[p_] - q, axis=1)
        order = np.lexsort((d, p_))
        first = np.ones(len(order), dtype=bool)
        first[1:] = p_[order][1:] != p_[order][:-1]
        sel = order[first]
        better = d[sel] < best_d[p_[sel]]
        sel = sel[better]
        best_d[p_[sel]], best_t[p_[sel]], best_q[p_[sel]] = d[sel], t_[sel], q[sel]
    return best_d, best_q, best_t


def _groups(index: SurfaceIndex) -> tuple[tuple[np.ndarray, cKDTree, float], ...]:
    return index.groups or ((np.arange(len(index.tris)), index.centroid_tree, float(index.radius.max())),)


def _candidates(index: SurfaceIndex, points: np.ndarray, keep: np.ndarray,
                upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(point ids, triangle ids) of every triangle whose bounding sphere may come within ``upper``."""
    pis, tis = [], []
    for ids, tree, rmax in _groups(index):
        balls = tree.query_ball_point(points, upper + rmax)
        counts = np.fromiter(map(len, balls), dtype=np.int64, count=len(points))
        local = np.fromiter(chain.from_iterable(balls), dtype=np.int64, count=int(counts.sum()))
        pis.append(np.repeat(keep, counts))
        tis.append(ids[local])
    return np.concatenate(pis), np.concatenate(tis)


def surface_distance(
    points: np.ndarray, index: SurfaceIndex, max_distance_m: float = np.inf
) -> SurfaceDistance:
    """Exact (unsigned) distance from each point to the mesh surface, with its closest point.

    Each point's distance is bounded above by its exact distance to the triangles of its nearest
    centroids; only triangles whose bounding sphere (or box) comes within that bound, and within the
    cap below, are then tested.

    Args:
        points: (M, 3) float, metres.
        index: ``build_surface_index`` of the mesh.
        max_distance_m: metres; the search reaches no farther than the cap max(max_distance_m, the
            nearest point's upper bound), and a point with no surface within the cap is skipped
            (distance inf, closest nan, triangle -1). The single nearest point overall is always
            exact, so the minimum over the points is exact; every finite distance returned is exact.

    Returns:
        ``SurfaceDistance``; exact for every point within ``max_distance_m``.
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points: expected shape (M, 3), got {points.shape}")
    m, n_tri = len(points), len(index.tris)
    if m == 0:
        return SurfaceDistance(np.zeros(0), np.zeros((0, 3)), np.zeros(0, np.int64))
    k = min(_SEED_TRIANGLES, n_tri)
    if np.isfinite(max_distance_m):
        # per size class, the nearest centroid less the class's largest radius: no triangle is nearer
        lower = np.full(m, np.inf)
        for _, tree, rmax in _groups(index):
            lower = np.minimum(lower, tree.query(points)[0] - rmax)
        # upper bounds only where the cutoff may be reached (else at the point that may come nearest):
        # the cap they give is at least the nearest point's distance, which keeps that point exact
        seeded = np.flatnonzero(lower <= max_distance_m)
        if not len(seeded):
            seeded = np.array([int(np.argmin(lower))])
    else:
        lower = np.full(m, -np.inf)  # every point is searched
        seeded = np.arange(m)
    _, seed = index.centroid_tree.query(points[seeded], k=k)
    upper_seeded, _, _ = _pair_min(points[seeded], index.tris, np.repeat(np.arange(len(seeded)), k),
                                   seed.reshape(len(seeded), k).ravel(), len(seeded))
    # A point whose distance exceeds the cap is skipped, so no search needs to reach beyond it.
    cap = max(max_distance_m, float(upper_seeded.min()))
    keep = np.flatnonzero(lower <= cap)
    reach = np.full(m, cap)
    reach[seeded] = np.minimum(upper_seeded, cap)
    pi, ti = _candidates(index, points[keep], keep, reach[keep])
    p = points[pi]
    cand = np.linalg.norm(p - index.centroid_tree.data[ti], axis=1) - index.radius[ti]
    if index.box_lo is not None:  # the box is the tighter bound for long thin triangles
        gap = np.maximum(index.box_lo[ti] - p, 0.0) + np.maximum(p - index.box_hi[ti], 0.0)
        cand = np.maximum(cand, np.linalg.norm(gap, axis=1))
    ok = cand <= reach[pi]
    d, q, t = _pair_min(points, index.tris, pi[ok], ti[ok], m)
    far = d > cap  # no triangle within the cap: farther than max_distance_m (or never searched)
    far[np.setdiff1d(np.arange(m), keep)] = True
    d[far], t[far], q[far] = np.inf, -1, np.nan
    return SurfaceDistance(d, q, t)


def vertex_distance(points: np.ndarray, index: SurfaceIndex) -> np.ndarray:
    """Distance from each point to the nearest mesh vertex (CPF's penetration-depth convention).

    Args:
        points: (M, 3) float, metres.
        index: ``build_surface_index`` of the mesh.

    Returns:
        (M,) float64, metres.
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points: expected shape (M, 3), got {points.shape}")
    return index.vertex_tree.query(points)[0]
