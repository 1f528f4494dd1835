"""The published codes' inside tests, reproduced on purpose with their artefacts (compatibility modes).

Convention: these functions exist to reproduce numbers that papers print, not to decide what is
inside; ``graspeval.geometry.inside.contains`` does that. Each one says where its answer can be
wrong. Units: metres; the direction is unitless.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "REFERENCE_RAY_DIRECTION",
    "REFERENCE_TOL",
    "TRIMESH_RAY_DIRECTION",
    "TRIMESH_RETRY_SEED",
    "ReferenceRayInside",
    "reference_ray_contains",
    "trimesh_ray_contains",
]

# GraspTTA and CPF ``batch_mesh_contains_points``: one ray along this (not quite unit) direction,
# held as a float32 torch tensor there, so its float32 values are used here.
REFERENCE_RAY_DIRECTION = np.array([0.4395064455, 0.617598629942, 0.652231566745], dtype=np.float32).astype(np.float64)
# trimesh's ``contains_points`` casts along the same numbers, in float64.
TRIMESH_RAY_DIRECTION = np.array([0.4395064455, 0.617598629942, 0.652231566745])
REFERENCE_TOL = 1e-7  # their ``tol_thresh``: |det| cutoff (m^2 times the direction's length) and smallest t
TRIMESH_RETRY_SEED = 0  # the retry direction of ``trimesh_ray_contains`` (trimesh draws it unseeded)
_PAIR_BUDGET = 2_000_000  # (point, triangle) pairs per chunk: about 16 MB per float64 array


@dataclass(frozen=True, eq=False)
class ReferenceRayInside:
    """inside: (M,) bool, odd number of accepted crossings; skipped: (F,) bool, the triangles that
    the |det| cutoff drops as "parallel" (no ray can cross them, hence the leaks)."""

    inside: np.ndarray
    skipped: np.ndarray

    @property
    def skipped_share(self) -> float:
        """Share of the triangles that the cutoff skips, in [0, 1]."""
        return float(self.skipped.mean()) if self.skipped.size else 0.0


def _ray_may_hit_box(points: np.ndarray, direction: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(M,) bool: the ray points + s direction, s > 0, meets the box [lo, hi] (slab test)."""
    s_in, s_out = np.zeros(len(points)), np.full(len(points), np.inf)
    for a in range(3):
        if direction[a] == 0.0:
            outside = (points[:, a] < lo[a]) | (points[:, a] > hi[a])
            s_out = np.where(outside, -np.inf, s_out)
            continue
        s0, s1 = (lo[a] - points[:, a]) / direction[a], (hi[a] - points[:, a]) / direction[a]
        s_in, s_out = np.maximum(s_in, np.minimum(s0, s1)), np.minimum(s_out, np.maximum(s0, s1))
    return s_in <= s_out


def reference_ray_contains(
    points: np.ndarray,
    triangles: np.ndarray,
    direction: np.ndarray = REFERENCE_RAY_DIRECTION,
    tol: float = REFERENCE_TOL,
) -> ReferenceRayInside:
    """GraspTTA's and CPF's ``batch_mesh_contains_points`` (Moeller-Trumbore on one fixed ray).

    Per triangle v0 v1 v2 with e1 = v1 - v0, e2 = v2 - v0: det = e1 . (d x e2); triangles with
    |det| < tol are skipped as parallel (an absolute threshold: small triangles of a fine scan fall
    under it at any angle); u, v, t use 1 / (det + tol / 10) as the references do; a crossing
    counts when 0 < u < 1, 0 < v < 1 - u (strict) and t >= tol. A point is inside when the count
    is odd. Inputs are rounded to float32 first, as the references' ``.float()`` does; arithmetic
    is float64. The test depends on the frame: pass points and triangles in the frame the
    reference used (the camera frame). Rays leak through skipped triangles, so points outside the
    mesh can come out inside; that is the artefact this function keeps.

    Args:
        points: (M, 3) float, metres.
        triangles: (F, 3, 3) float, metres, the mesh's triangle corners.
        direction: (3,) float, the ray direction (the references' by default).
        tol: the references' ``tol_thresh``.

    Returns:
        ``ReferenceRayInside``.
    """
    pts = np.asarray(points, dtype=np.float32).astype(np.float64)
    tri = np.asarray(triangles, dtype=np.float32).astype(np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points: expected shape (M, 3), got {pts.shape}")
    if tri.ndim != 3 or tri.shape[1:] != (3, 3):
        raise ValueError(f"triangles: expected shape (F, 3, 3), got {tri.shape}")
    d = np.asarray(direction, dtype=np.float64).reshape(3)
    inside = np.zeros(len(pts), dtype=bool)
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    pvec = np.cross(d, e2)
    det = np.einsum("fi,fi->f", e1, pvec)
    skipped = np.abs(det) < tol
    keep = ~skipped
    if not keep.any() or len(pts) == 0:
        return ReferenceRayInside(inside, skipped)
    # u, v, t are affine in the point: u = (p - v0) . pvec / det', v = (p - v0) . (e1 x d) / det',
    # t = (p - v0) . (e1 x e2) / det' (triple-product identities). Centring removes cancellation.
    centre = tri.reshape(-1, 3).mean(axis=0)
    invdet = 1.0 / (det[keep] + 0.1 * tol)
    rows = np.stack([pvec[keep], np.cross(e1[keep], d), np.cross(e1[keep], e2[keep])]) * invdet[None, :, None]
    v0 = tri[keep, 0] - centre
    offset = -np.einsum("kfi,fi->kf", rows, v0)
    # The accepted region is the triangle scaled about v0 by det / det' <= 1.1: a box 10 % of the
    # largest triangle larger than the mesh's holds every crossing.
    corners = tri[keep].reshape(-1, 3)
    margin = 0.1 * np.ptp(tri[keep], axis=1).max() + 1e-9
    cand = np.flatnonzero(_ray_may_hit_box(pts, d, corners.min(0) - margin, corners.max(0) + margin))
    step = max(1, _PAIR_BUDGET // max(int(keep.sum()), 1))
    for s in range(0, len(cand), step):
        idx = cand[s : s + step]
        p = pts[idx] - centre
        u = p @ rows[0].T + offset[0]
        v = p @ rows[1].T + offset[1]
        t = p @ rows[2].T + offset[2]
        hit = (u > 0) & (u < 1) & (v > 0) & (u + v < 1) & (t >= tol)
        inside[idx] = hit.sum(axis=1) % 2 == 1
    return ReferenceRayInside(inside, skipped)


def _bidirectional_parity(intersector, points: np.ndarray, direction: np.ndarray):
    """(inside by the forward ray, forward and backward parities agree, one direction hit nothing)."""
    dirs = np.tile(direction, (len(points), 1))
    _, index_ray, _ = intersector.intersects_location(np.vstack((points, points)), np.vstack((dirs, -dirs)),
                                                      multiple_hits=True)
    hits = np.bincount(index_ray, minlength=2 * len(points)).reshape(2, -1)
    odd = hits % 2 == 1
    return odd[0], odd[0] == odd[1], (hits == 0).any(axis=0)


def trimesh_ray_contains(
    points: np.ndarray, vertices: np.ndarray, faces: np.ndarray, seed: int = TRIMESH_RETRY_SEED
) -> np.ndarray:
    """``trimesh.Trimesh(vertices, faces).contains(points)`` as obman and GraspTTA call it, made
    deterministic.

    trimesh (native ray engine) casts a ray both ways from each point
    inside the mesh's bounding box (TRIMESH_RAY_DIRECTION) and counts unique hit locations: equal parities decide; unequal
    ones with a direction that hit nothing give outside; the rest are cast once more along a
    random direction, which trimesh draws unseeded and which is drawn here from ``seed``. On an
    open mesh (a hand with its wrist open) a ray through the opening gives a wrong answer; that is
    the published behaviour.

    Args:
        points: (M, 3) float, metres.
        vertices: (V, 3) float, metres.
        faces: (F, 3) int.
        seed: seeds the retry direction.

    Returns:
        (M,) bool.
    """
    import trimesh
    from trimesh.ray.ray_triangle import RayMeshIntersector

    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points: expected shape (M, 3), got {pts.shape}")
    out = np.zeros(len(pts), dtype=bool)
    mesh = trimesh.Trimesh(vertices=np.asarray(vertices, dtype=np.float64), faces=np.asarray(faces))
    if len(mesh.faces) == 0:
        return out
    cand = np.flatnonzero(trimesh.bounds.contains(mesh.bounds, pts))
    if len(cand) == 0:
        return out
    intersector = RayMeshIntersector(mesh)
    odd, agree, free = _bidirectional_parity(intersector, pts[cand], TRIMESH_RAY_DIRECTION)
    out[cand[agree]] = odd[agree]
    broken = cand[~agree & ~free]
    if len(broken):
        rng = np.random.default_rng(seed)
        retry = rng.random(3) - 0.5
        odd, agree, _ = _bidirectional_parity(intersector, pts[broken], retry / np.linalg.norm(retry))
        out[broken[agree]] = odd[agree]
    return out
