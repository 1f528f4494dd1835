"""Inside tests of points against triangle meshes: generalised winding number and ray crossings."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from graspeval.checks import check_shape

__all__ = [
    "InsideMethod",
    "INSIDE_METHODS",
    "LineGrid",
    "WindingClusters",
    "build_winding_clusters",
    "contains",
    "line_grid",
    "line_hits",
    "ray_crossings",
    "winding_number",
    "winding_number_exact",
]

InsideMethod = Literal["winding", "ray-parity"]
INSIDE_METHODS: tuple[str, ...] = ("winding", "ray-parity")

_FOUR_PI = 4.0 * np.pi
_PAIR_BUDGET = 2_000_000  # (point, triangle) pairs evaluated at once; bounds memory to ~200 MB
_CLUSTER_SIZE = 16  # triangles per far-field cluster (16 and 2 radii measured fastest)
_FAR_FACTOR = 2.0  # a cluster is "far" beyond this many of its radii: its dipole term is used
_AMBIGUOUS = 0.25  # approximate winding numbers within this of 1/2 are recomputed exactly


def _check_mesh(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    vertices = check_shape("vertices", vertices, ("V", 3))
    faces = np.asarray(faces)
    if faces.ndim != 2 or faces.shape[1] != 3 or not np.issubdtype(faces.dtype, np.integer):
        raise ValueError(f"faces: expected shape (F, 3) of integers, got {faces.shape} {faces.dtype}")
    if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise ValueError(f"faces: expected indices in [0, {len(vertices) - 1}], got {faces.min()}..{faces.max()}")
    return vertices, faces.astype(np.int64, copy=False)


def _check_points(points: np.ndarray) -> np.ndarray:
    return check_shape("points", points, ("M", 3))


def _solid_angles(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Signed solid angles of triangles with corners a, b, c relative to the query point (Van
    Oosterom & Strackee); each (..., 3); positive where the triangle winds counter-clockwise
    seen from the point, i.e. the point is behind an outward face."""
    la, lb, lc = (np.sqrt(np.einsum("...i,...i->...", x, x)) for x in (a, b, c))
    det = np.einsum("...i,...i->...", a, np.cross(b, c))
    den = (
        la * lb * lc
        + np.einsum("...i,...i->...", a, b) * lc
        + np.einsum("...i,...i->...", b, c) * la
        + np.einsum("...i,...i->...", c, a) * lb
    )
    return 2.0 * np.arctan2(det, den)


def winding_number_exact(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Generalised winding number, summing every triangle's solid angle (O(M F), chunked).

    Args:
        points: (M, 3) float, metres.
        vertices: (V, 3) float, metres.
        faces: (F, 3) int, outward (counter-clockwise seen from outside) triangles.

    Returns:
        (M,) float64: 1 inside a closed outward mesh, 0 outside, fractional near holes.
    """
    points = _check_points(points)
    vertices, faces = _check_mesh(vertices, faces)
    tris = vertices[faces]
    out = np.zeros(len(points))
    step = max(1, _PAIR_BUDGET // max(len(faces), 1))
    for s in range(0, len(points), step):
        rel = tris[None, :, :, :] - points[s : s + step, None, None, :]
        out[s : s + step] = _solid_angles(rel[..., 0, :], rel[..., 1, :], rel[..., 2, :]).sum(1)
    return out / _FOUR_PI


@dataclass(frozen=True, eq=False)
class WindingClusters:
    """Triangles grouped into spatially compact clusters for the far-field (dipole) approximation.

    tris: (C, K, 3, 3) float64 metres, triangles per cluster (padding triangles are degenerate);
    centre: (C, 3) area-weighted centroids, metres; dipole: (C, 3) sum of area vectors, m^2;
    radius: (C,) largest distance from the centre to a corner, metres.
    """

    tris: np.ndarray
    centre: np.ndarray
    dipole: np.ndarray
    radius: np.ndarray


def _morton_order(centroids: np.ndarray) -> np.ndarray:
    lo, hi = centroids.min(0), centroids.max(0)
    q = ((centroids - lo) / np.maximum(hi - lo, 1e-300) * 1023).astype(np.int64)
    code = np.zeros(len(centroids), dtype=np.int64)
    for bit in range(10):
        for axis in range(3):
            code |= ((q[:, axis] >> bit) & 1) << (3 * bit + axis)
    return np.argsort(code, kind="stable")


def build_winding_clusters(vertices: np.ndarray, faces: np.ndarray) -> WindingClusters:
    """Cluster a mesh's triangles along a Morton curve for ``winding_number``.

    Args:
        vertices: (V, 3) float, metres.
        faces: (F, 3) int.
    """
    vertices, faces = _check_mesh(vertices, faces)
    tris = vertices[faces]
    tris = tris[_morton_order(tris.mean(axis=1))]
    pad = (-len(tris)) % _CLUSTER_SIZE
    if pad:  # degenerate copies of the last corner: zero area, zero solid angle
        tris = np.concatenate([tris, np.repeat(tris[-1:, :1].repeat(3, axis=1), pad, axis=0)])
    tris = tris.reshape(-1, _CLUSTER_SIZE, 3, 3)
    area_vec = 0.5 * np.cross(tris[..., 1, :] - tris[..., 0, :], tris[..., 2, :] - tris[..., 0, :])
    area = np.linalg.norm(area_vec, axis=-1)
    weight = area.sum(1, keepdims=True)
    centroid = tris.mean(axis=2)
    centre = np.where(
        weight > 0, (area[..., None] * centroid).sum(1) / np.maximum(weight, 1e-300), centroid.mean(1)
    )
    radius = np.linalg.norm(tris - centre[:, None, None, :], axis=-1).max(axis=(1, 2))
    return WindingClusters(tris, centre, area_vec.sum(1), radius)


def _winding_chunk(points: np.ndarray, cl: WindingClusters) -> np.ndarray:
    rel_c = cl.centre[None] - points[:, None]  # (m, C, 3)
    dist = np.linalg.norm(rel_c, axis=-1)
    near = dist < _FAR_FACTOR * cl.radius[None]
    far_term = np.einsum("mci,ci->mc", rel_c, cl.dipole) / np.maximum(dist, 1e-300) ** 3
    total = np.where(near, 0.0, far_term).sum(1)
    pi, ci = np.nonzero(near)
    if len(pi):
        rel = cl.tris[ci] - points[pi, None, None, :]  # (pairs, K, 3, 3)
        omega = _solid_angles(rel[..., 0, :], rel[..., 1, :], rel[..., 2, :]).sum(1)
        total += np.bincount(pi, weights=omega, minlength=len(points))
    return total / _FOUR_PI


def winding_number(
    points: np.ndarray,
    vertices: np.ndarray,
    faces: np.ndarray,
    clusters: WindingClusters | None = None,
) -> np.ndarray:
    """Generalised winding number by a two-level (Barnes-Hut style) sum, chunked.

    Clusters farther than ``_FAR_FACTOR`` of their radius contribute their dipole term, nearer
    ones their exact solid angles; results within ``_AMBIGUOUS`` of 1/2 are recomputed exactly,
    so thresholding at 1/2 classifies as the exact sum does.

    Args:
        points: (M, 3) float, metres.
        vertices: (V, 3) float, metres.
        faces: (F, 3) int, outward triangles.
        clusters: the mesh's ``build_winding_clusters``; built here when None.

    Returns:
        (M,) float64, winding numbers (approximate away from 1/2, exact near it).
    """
    points = _check_points(points)
    cl = build_winding_clusters(vertices, faces) if clusters is None else clusters
    n_clusters, size = cl.tris.shape[:2]
    out = np.zeros(len(points))
    step = max(1, _PAIR_BUDGET // (n_clusters * 4 + 8 * size))
    for s in range(0, len(points), step):
        out[s : s + step] = _winding_chunk(points[s : s + step], cl)
    unsure = np.flatnonzero(np.abs(out - 0.5) < _AMBIGUOUS)
    if len(unsure):
        out[unsure] = winding_number_exact(points[unsure], vertices, faces)
    return out


def _bucket_triangles(uv_tris: np.ndarray, lo: np.ndarray, cell: np.ndarray, shape: tuple[int, int]):
    """CSR map from 2-D grid cells to the triangles whose projected bounding box touches them."""
    i0 = np.clip(((uv_tris[..., 0].min(1) - lo[0]) / cell[0]).astype(np.int64), 0, shape[0] - 1)
    i1 = np.clip(((uv_tris[..., 0].max(1) - lo[0]) / cell[0]).astype(np.int64), 0, shape[0] - 1)
    j0 = np.clip(((uv_tris[..., 1].min(1) - lo[1]) / cell[1]).astype(np.int64), 0, shape[1] - 1)
    j1 = np.clip(((uv_tris[..., 1].max(1) - lo[1]) / cell[1]).astype(np.int64), 0, shape[1] - 1)
    ni, nj = i1 - i0 + 1, j1 - j0 + 1
    count = ni * nj
    tri = np.repeat(np.arange(len(uv_tris)), count)
    local = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    cells = (i0[tri] + local // nj[tri]) * shape[1] + (j0[tri] + local % nj[tri])
    order = np.argsort(cells, kind="stable")
    start = np.searchsorted(cells[order], np.arange(shape[0] * shape[1] + 1))
    return tri[order], start


def _edge_in(e: np.ndarray, du: np.ndarray, dv: np.ndarray) -> np.ndarray:
    """Half-open edge rule: strictly inside, or on a 'top-left' edge, so a line through a shared
    edge or vertex counts exactly one of the triangles on the same side."""
    return (e > 0) | ((e == 0) & ((dv > 0) | ((dv == 0) & (du < 0))))


def _hits_for_pairs(lines_uv, li, tri_uv, tri_w, ti):
    p = lines_uv[li]
    a, b, c = tri_uv[ti, 0], tri_uv[ti, 1], tri_uv[ti, 2]
    area2 = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    sign = np.sign(area2)
    # Orient every projected triangle counter-clockwise so the edge rule is the same for all.
    flip = sign < 0
    b2, c2 = np.where(flip[:, None], c, b), np.where(flip[:, None], b, c)
    w = tri_w[ti]
    wb, wc = np.where(flip, w[:, 2], w[:, 1]), np.where(flip, w[:, 1], w[:, 2])
    inside = sign != 0
    bary = []
    for s, t in ((a, b2), (b2, c2), (c2, a)):
        du, dv = t[:, 0] - s[:, 0], t[:, 1] - s[:, 1]
        e = du * (p[:, 1] - s[:, 1]) - dv * (p[:, 0] - s[:, 0])
        inside &= _edge_in(e, du, dv)
        bary.append(e)
    k = np.flatnonzero(inside)
    e0, e1, e2 = (x[k] for x in bary)  # e0 faces c2, e1 faces a, e2 faces b2
    coord = (e0 * wc[k] + e1 * w[k, 0] + e2 * wb[k]) / (e0 + e1 + e2)
    return li[k], coord, sign[k].astype(np.int8)


@dataclass(frozen=True, eq=False)
class LineGrid:
    """A mesh's triangles bucketed on a 2-D grid across ``axis``, for the crossings of axis-parallel lines.

    Built by ``line_grid``; one built from the mesh alone serves every set of lines inside the mesh's
    bounding box (``covers``) with the same crossings as a grid built for those lines.
    tri_uv: (F, 3, 2) float64 metres, the triangles on the two other axes; tri_w: (F, 3) along ``axis``;
    lo, hi: (2,) the grid's extent; cell: (2,) cell size; n: cells per side; tri_of_cell, start: CSR map.
    """

    axis: int
    tri_uv: np.ndarray
    tri_w: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    cell: np.ndarray
    n: int
    tri_of_cell: np.ndarray
    start: np.ndarray

    def covers(self, lines_uv: np.ndarray) -> bool:
        """True when every line lies within the extent (the grid is then the one built for them)."""
        return bool(len(lines_uv) == 0 or ((lines_uv.min(0) >= self.lo).all() and (lines_uv.max(0) <= self.hi).all()))


def line_grid(vertices: np.ndarray, faces: np.ndarray, axis: int, lines_uv: np.ndarray | None = None) -> LineGrid:
    """The ``LineGrid`` of a mesh (F >= 1) across ``axis``, its extent the triangles' and the lines' (L, 2) if given."""
    vertices, faces = _check_mesh(vertices, faces)
    uv_axes = [k for k in range(3) if k != axis]
    tris = vertices[faces]
    tri_uv, tri_w = tris[..., uv_axes], tris[..., axis]
    lo, hi = tri_uv.reshape(-1, 2).min(0), tri_uv.reshape(-1, 2).max(0)
    if lines_uv is not None and len(lines_uv):
        lo, hi = np.minimum(lo, lines_uv.min(0)), np.maximum(hi, lines_uv.max(0))
    n = int(np.clip(np.sqrt(len(faces)), 4, 256))
    cell = np.maximum(hi - lo, 1e-12) / n * (1 + 1e-9)
    tri_of_cell, start = _bucket_triangles(tri_uv, lo, cell, (n, n))
    return LineGrid(axis, tri_uv, tri_w, lo, hi, cell, n, tri_of_cell, start)


def line_hits(
    lines_uv: np.ndarray, vertices: np.ndarray, faces: np.ndarray, axis: int, grid: LineGrid | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every crossing of axis-parallel lines with a mesh, by bucketing triangles on a 2-D grid.

    Args:
        lines_uv: (L, 2) float, metres, the lines' coordinates on the two other axes (in order).
        vertices: (V, 3) float, metres.
        faces: (F, 3) int.
        axis: 0, 1 or 2, the direction of the lines.
        grid: optional ``line_grid(vertices, faces, axis)`` kept with the mesh; used when it covers the
            lines (else a grid is built for them), with the same result.

    Returns:
        line (H,) int64, which line; coord (H,) float64 metres, where along ``axis``; sign (H,)
        int8, +1 where the face's normal has a positive ``axis`` component, else -1.
    """
    lines_uv = np.asarray(lines_uv, dtype=np.float64).reshape(-1, 2)
    empty = (np.zeros(0, np.int64), np.zeros(0), np.zeros(0, np.int8))
    if grid is None or grid.axis != axis or not grid.covers(lines_uv):
        vertices, faces = _check_mesh(vertices, faces)
        if len(lines_uv) == 0 or len(faces) == 0:
            return empty
        grid = line_grid(vertices, faces, axis, lines_uv)
    elif len(lines_uv) == 0:
        return empty
    n, start, tri_of_cell = grid.n, grid.start, grid.tri_of_cell
    ij = np.clip(((lines_uv - grid.lo) / grid.cell).astype(np.int64), 0, n - 1)
    cid = ij[:, 0] * n + ij[:, 1]
    count = start[cid + 1] - start[cid]
    out = []
    cum = np.cumsum(count)
    bounds = np.searchsorted(cum, np.arange(0, cum[-1] if len(cum) else 0, _PAIR_BUDGET), "right")
    for s, e in zip(bounds, list(bounds[1:]) + [len(lines_uv)]):
        li = np.repeat(np.arange(s, e), count[s:e])
        local = np.arange(len(li)) - np.repeat(np.cumsum(count[s:e]) - count[s:e], count[s:e])
        ti = tri_of_cell[start[cid[li]] + local]
        out.append(_hits_for_pairs(lines_uv, li, grid.tri_uv, grid.tri_w, ti))
    if not out:
        return empty
    return tuple(np.concatenate(x) for x in zip(*out))


def ray_crossings(
    points: np.ndarray, vertices: np.ndarray, faces: np.ndarray, axis: int = 0, grid: LineGrid | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Crossings of the line through each point parallel to ``axis``, split at the point.

    Args:
        points: (M, 3) float, metres.
        vertices: (V, 3) float, metres.
        faces: (F, 3) int.
        axis: 0, 1 or 2.
        grid: optional ``line_grid(vertices, faces, axis)`` (see ``line_hits``).

    Returns:
        n_ahead (M,) int64, crossings on the +axis ray; signed_ahead (M,) int64, their sum of
        normal signs (the winding number for a closed outward mesh); signed_total (M,) int64, the
        signed sum over the whole line (0 wherever the mesh is closed along the line).
    """
    points = _check_points(points)
    uv_axes = [k for k in range(3) if k != axis]
    li, coord, sign = line_hits(points[:, uv_axes], vertices, faces, axis, grid)
    ahead = coord > points[li, axis]
    m = len(points)
    n_ahead = np.bincount(li[ahead], minlength=m)
    signed_ahead = np.bincount(li[ahead], weights=sign[ahead], minlength=m).astype(np.int64)
    signed_total = np.bincount(li, weights=sign, minlength=m).astype(np.int64)
    return n_ahead, signed_ahead, signed_total


def contains(
    points: np.ndarray,
    vertices: np.ndarray,
    faces: np.ndarray,
    method: InsideMethod = "winding",
    clusters: WindingClusters | None = None,
    z_grid: LineGrid | None = None,
) -> np.ndarray:
    """Which points lie inside a mesh.

    ``winding``: generalised winding number >= 1/2 (robust to small holes and to duplicated
    faces). Points outside the mesh's bounding box are outside; inside it, the signed crossing
    count of a z-parallel line is the exact winding number wherever the mesh is closed along that
    line (signed total 0); the other points get the winding-number sum (``winding_number``).
    ``ray-parity``: odd number of crossings of a single +x ray, as trimesh's ``contains`` used
    by the reference code; a ray through a hole gives a wrong answer.

    Args:
        points: (M, 3) float, metres.
        vertices: (V, 3) float, metres.
        faces: (F, 3) int, outward triangles.
        method: ``winding`` or ``ray-parity``.
        clusters: optional precomputed ``build_winding_clusters(vertices, faces)``.
        z_grid: optional precomputed ``line_grid(vertices, faces, 2)`` (the winding method's z lines).

    Returns:
        (M,) bool.
    """
    points = _check_points(points)
    vertices, faces = _check_mesh(vertices, faces)
    if method not in INSIDE_METHODS:
        raise ValueError(f"method: expected one of {INSIDE_METHODS}, got {method!r}")
    out = np.zeros(len(points), dtype=bool)
    if len(faces) == 0:
        return out
    lo, hi = vertices[faces].reshape(-1, 3).min(0), vertices[faces].reshape(-1, 3).max(0)
    cand = np.flatnonzero(((points >= lo) & (points <= hi)).all(axis=1))
    if len(cand) == 0:
        return out
    if method == "ray-parity":
        n_ahead, _, _ = ray_crossings(points[cand], vertices, faces, axis=0)
        out[cand] = n_ahead % 2 == 1
        return out
    _, signed_ahead, signed_total = ray_crossings(points[cand], vertices, faces, axis=2, grid=z_grid)
    out[cand] = signed_ahead >= 1
    open_line = np.flatnonzero(signed_total != 0)
    if len(open_line):
        w = winding_number(points[cand[open_line]], vertices, faces, clusters)
        out[cand[open_line]] = w >= 0.5
    return out
