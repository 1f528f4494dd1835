"""Find the boundary loops of a triangle mesh and close them with triangles on existing vertices."""

from __future__ import annotations

import numpy as np

from graspeval.checks import check_shape

__all__ = ["boundary_loops", "cap_holes", "triangulate_loop"]

# Relative tolerance (of the squared loop size) below which a 2-D cross product counts as zero.
_EPS = 1e-12


def _check_faces(faces: np.ndarray, key: str = "faces") -> np.ndarray:
    faces = check_shape(key, faces, ("F", 3), dtype=None)
    if faces.size and not np.issubdtype(faces.dtype, np.integer):
        raise ValueError(f"{key}: expected an integer dtype, got {faces.dtype}")
    return faces.astype(np.int64, copy=False)


def boundary_loops(faces: np.ndarray) -> list[np.ndarray]:
    """Ordered vertex loops formed by the boundary edges of a triangle mesh.

    A boundary edge belongs to exactly one face. Each loop follows its edges in the direction they
    have in their face, so for an outward-oriented mesh a loop runs the way the faces beside it wind,
    and a cap that closes it must wind the other way (``cap_holes`` does).

    Args:
        faces: (F, 3) int, vertex indices of the triangles.

    Returns:
        One (L,) int64 array per loop, L >= 3 in a manifold mesh; the last vertex connects back to
        the first (not repeated). Loops are sorted by their smallest vertex id for determinism.
    """
    faces = _check_faces(faces)
    if len(faces) == 0:
        return []
    directed = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    undirected = np.sort(directed, axis=1)
    _, inverse, counts = np.unique(undirected, axis=0, return_inverse=True, return_counts=True)
    boundary = directed[counts[inverse.reshape(-1)] == 1]
    outgoing: dict[int, list[int]] = {}
    for idx, (start, _) in enumerate(boundary.tolist()):
        outgoing.setdefault(start, []).append(idx)
    used = np.zeros(len(boundary), dtype=bool)
    loops = []
    for first in range(len(boundary)):
        if used[first]:
            continue
        loop = []
        edge = first
        while edge is not None and not used[edge]:
            used[edge] = True
            start, end = boundary[edge]
            loop.append(int(start))
            candidates = [e for e in outgoing.get(int(end), []) if not used[e]]
            edge = candidates[0] if candidates else None
        loops.append(np.asarray(loop, dtype=np.int64))
    loops.sort(key=lambda lp: int(lp.min()))
    return loops


def _project_to_plane(points: np.ndarray) -> np.ndarray:
    """(L, 3) points -> (L, 2) coordinates in their best-fit (least squares) plane."""
    centred = points - points.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    return centred @ vt[:2].T


def _signed_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _ear_quality(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Smallest-angle proxy of triangles (a, b, c), each (K, 2): 4*sqrt(3)*area / sum of squared sides."""
    cross = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    sides = ((b - a) ** 2).sum(1) + ((c - b) ** 2).sum(1) + ((a - c) ** 2).sum(1)
    return 2.0 * np.sqrt(3.0) * cross / np.maximum(sides, 1e-300)


def _find_ears(poly: np.ndarray, ids: np.ndarray, order: list[int], eps: float) -> np.ndarray:
    """Positions in ``order`` whose vertex is a convex ear with no other polygon vertex inside."""
    idx = np.asarray(order)
    a, b, c = poly[np.roll(idx, 1)], poly[idx], poly[np.roll(idx, -1)]
    cross = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    convex = np.flatnonzero(cross > eps)
    if len(convex) == 0:
        return convex
    pts = poly[idx]  # (n, 2)
    tri = np.stack([a[convex], b[convex], c[convex]], axis=1)  # (K, 3, 2)
    inside = np.ones((len(convex), len(idx)), dtype=bool)
    for k in range(3):
        p, q = tri[:, k, None, :], tri[:, (k + 1) % 3, None, :]
        side = (q[..., 0] - p[..., 0]) * (pts[None, :, 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (
            pts[None, :, 0] - p[..., 0]
        )
        inside &= side >= -eps
    # The ear's own corners (and repeated copies of the same vertex id) never block it.
    corner_ids = np.stack(
        [ids[np.roll(idx, 1)][convex], ids[idx][convex], ids[np.roll(idx, -1)][convex]], axis=1
    )
    inside &= (ids[idx][None, :, None] != corner_ids[:, None, :]).all(axis=2)
    return convex[~inside.any(axis=1)]


def _edge(a: int, b: int) -> tuple[int, int]:
    return (a, b) if a < b else (b, a)


def _fan_apex(loop: np.ndarray, order: list[int], forbidden: set) -> int:
    """Position in ``order`` whose fan creates the fewest chords that already exist."""
    ids = [int(loop[i]) for i in order]
    n = len(ids)
    clashes = [sum(_edge(ids[k], ids[(k + j) % n]) in forbidden for j in range(2, n - 1)) for k in range(n)]
    return int(np.argmin(clashes))


def triangulate_loop(points: np.ndarray, loop: np.ndarray, existing_edges: set | None = None) -> np.ndarray:
    """Triangulate one closed loop of existing vertices, winding the same way as the loop.

    The loop is projected on its best-fit plane and cut by ear clipping, always taking the
    best-shaped ear whose new chord is not already an edge of the mesh (a chord that exists, as
    beside a triangle hanging on the boundary by one edge, would make that edge non-manifold);
    when no valid ear remains (a projection that crosses itself, as a strongly non-planar loop
    can give), the rest is closed by a fan from the vertex with the fewest such clashes.

    Args:
        points: (L, 3) float, metres, positions of the loop's vertices in loop order.
        loop: (L,) int, the vertex ids, L >= 3.
        existing_edges: (min id, max id) pairs already in the mesh; updated with the new chords.

    Returns:
        (L - 2, 3) int64 triangles of vertex ids; each triangle's edges on the loop run in the
        loop's direction.
    """
    loop = np.asarray(loop, dtype=np.int64)
    points = np.asarray(points, dtype=np.float64)
    if loop.ndim != 1 or len(loop) < 3:
        raise ValueError(f"loop: expected shape (L,) with L >= 3, got {loop.shape}")
    if points.shape != (len(loop), 3):
        raise ValueError(f"points: expected shape ({len(loop)}, 3), got {points.shape}")
    forbidden = existing_edges if existing_edges is not None else set()
    poly = _project_to_plane(points)
    if _signed_area(poly) < 0:  # ear clipping wants a counter-clockwise polygon: mirror it
        poly[:, 1] = -poly[:, 1]
    eps = _EPS * float(np.ptp(poly, axis=0).max() ** 2 + 1e-300)
    order = list(range(len(loop)))
    tris: list[tuple[int, int, int]] = []
    while len(order) > 3:
        n = len(order)
        ears = [int(e) for e in _find_ears(poly, loop, order, eps)
                if _edge(int(loop[order[(e - 1) % n]]), int(loop[order[(e + 1) % n]])) not in forbidden]
        if not ears:
            break
        prev = [order[(e - 1) % n] for e in ears]
        nxt = [order[(e + 1) % n] for e in ears]
        cur = [order[e] for e in ears]
        best = int(np.argmax(_ear_quality(poly[prev], poly[cur], poly[nxt])))
        tris.append((prev[best], cur[best], nxt[best]))  # in loop order, whatever the mirroring
        forbidden.add(_edge(int(loop[prev[best]]), int(loop[nxt[best]])))
        order.pop(ears[best])
    if len(order) > 3:
        apex = _fan_apex(loop, order, forbidden)
        order = order[apex:] + order[:apex]
    tris.extend((order[0], order[i], order[i + 1]) for i in range(1, len(order) - 1))
    for i in range(2, len(order) - 1):
        forbidden.add(_edge(int(loop[order[0]]), int(loop[order[i]])))
    return loop[np.asarray(tris, dtype=np.int64)]


def cap_holes(vertices: np.ndarray, faces: np.ndarray, max_holes: int | None = None) -> np.ndarray:
    """Close every boundary loop of a mesh with triangles that use only its existing vertices.

    Each loop is triangulated on its best-fit plane (``triangulate_loop``) and wound against the
    loop, so a consistently oriented mesh with outward normals stays consistent and outward; no
    cap edge repeats an edge the mesh already has, so a manifold mesh stays manifold.

    Args:
        vertices: (V, 3) float, metres.
        faces: (F, 3) int, vertex indices, open along one or more boundary loops.
        max_holes: the most loops expected; more raises ValueError (None: no limit).

    Returns:
        (F2, 3) int32, the input faces followed by the cap triangles; no vertex is added.
    """
    vertices = np.asarray(vertices)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise ValueError(f"vertices: expected shape (V, 3), got {vertices.shape}")
    faces = _check_faces(faces)
    if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise ValueError(
            f"faces: expected indices in [0, {len(vertices) - 1}], "
            f"got range [{faces.min()}, {faces.max()}]"
        )
    loops = boundary_loops(faces)
    if max_holes is not None and len(loops) > max_holes:
        raise ValueError(f"faces: expected at most {max_holes} boundary loops, got {len(loops)}")
    caps = [faces]
    edges = {_edge(a, b) for a, b in faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2).tolist()}
    for loop in loops:
        if len(loop) < 3:
            raise ValueError(f"faces: boundary loop with {len(loop)} vertices cannot be capped")
        reverse = loop[::-1]
        caps.append(triangulate_loop(vertices[reverse], reverse, edges))
    return np.concatenate(caps, axis=0).astype(np.int32)
