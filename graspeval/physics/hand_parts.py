"""Convex hand parts for simulation: one hull per skinning part, or per surface cluster for a custom hand."""

from __future__ import annotations

import numpy as np

from graspeval.geometry.decompose import ConvexPart

__all__ = [
    "N_HAND_PARTS",
    "labels_from_weights",
    "labels_from_surface_clusters",
    "convex_parts_from_labels",
    "hand_convex_parts",
]

N_HAND_PARTS = 16  # MANO / openhand joints, one skinning part each
MIN_CLUSTER_VERTS = 8  # a surface cluster smaller than this gives a sliver hull
_COPLANAR_TOL = 1e-9  # m: points closer than this to their best-fit plane count as coplanar


def _check_verts(verts: np.ndarray) -> np.ndarray:
    v = np.asarray(verts, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"hand_verts: expected (V, 3) float, got {v.shape}")
    return v


def labels_from_weights(weights: np.ndarray) -> np.ndarray:
    """Part label per vertex: its dominant skinning weight.

    weights: (V, J) float skinning weights. Returns (V,) int64 in [0, J).
    """
    w = np.asarray(weights)
    if w.ndim != 2:
        raise ValueError(f"weights: expected (V, J) float, got {w.shape}")
    return np.argmax(w, axis=1).astype(np.int64)


def _edge_graph(verts: np.ndarray, faces: np.ndarray):
    from scipy.sparse import coo_matrix

    f = np.asarray(faces, dtype=np.int64)
    edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    length = np.linalg.norm(verts[edges[:, 0]] - verts[edges[:, 1]], axis=1)
    length = np.maximum(length, 1e-12)  # zero-length edges would vanish from a sparse matrix
    n = verts.shape[0]
    graph = coo_matrix((length, (edges[:, 0], edges[:, 1])), shape=(n, n)).tocsr()
    return graph.maximum(graph.T)


def labels_from_surface_clusters(verts: np.ndarray, faces: np.ndarray,
                                 n_parts: int = N_HAND_PARTS) -> np.ndarray:
    """Part label per vertex for a hand without skinning weights: geodesic clusters on the surface graph.

    Each connected component gets a share of ``n_parts`` proportional to its vertex count (at least one,
    at most one per ``MIN_CLUSTER_VERTS`` vertices). Seeds are chosen by farthest-point sampling in
    geodesic (edge-path) distance, starting from the component's lowest vertex index, and every vertex
    joins its geodesically nearest seed. Clusters are therefore compact along the surface: two fingers
    that touch in space but not on the surface fall into different clusters, so the hulls respect the
    hand's concavity far better than one hull around the whole hand. Deterministic.

    verts: (V, 3) float, metres. faces: (F, 3) int. Returns (V,) int64 labels in [0, n_clusters).
    """
    from scipy.sparse.csgraph import connected_components, dijkstra

    v = _check_verts(verts)
    graph = _edge_graph(v, faces)
    n_comp, comp = connected_components(graph, directed=False)
    labels = np.full(v.shape[0], -1, dtype=np.int64)
    next_label = 0
    for c in range(n_comp):
        members = np.flatnonzero(comp == c)
        k = int(round(n_parts * members.size / v.shape[0]))
        k = max(1, min(k, members.size // MIN_CLUSTER_VERTS))
        seeds = [int(members[0])]
        dist = dijkstra(graph, directed=False, indices=seeds[0])
        for _ in range(k - 1):
            seeds.append(int(members[np.argmax(dist[members])]))
            dist = np.minimum(dist, dijkstra(graph, directed=False, indices=seeds[-1]))
        _, _, sources = dijkstra(graph, directed=False, indices=seeds, min_only=True,
                                 return_predecessors=True)
        seed_label = {s: next_label + i for i, s in enumerate(seeds)}
        labels[members] = [seed_label[int(s)] for s in sources[members]]
        next_label += k
    return labels


def _is_solid(points: np.ndarray) -> bool:
    if points.shape[0] < 4:
        return False
    centred = points - points.mean(axis=0)
    singular = np.linalg.svd(centred, compute_uv=False)
    return bool(singular[-1] / np.sqrt(points.shape[0]) > _COPLANAR_TOL)


def _hull(points: np.ndarray) -> ConvexPart:
    # scipy's qhull directly: trimesh.convex_hull adds ~2 ms of mesh processing per part.
    from scipy.spatial import ConvexHull

    hull = ConvexHull(points)
    simplices = hull.simplices.copy()
    a, b, c = (points[simplices[:, i]] for i in range(3))
    flip = np.einsum("ij,ij->i", np.cross(b - a, c - a), hull.equations[:, :3]) < 0
    simplices[flip] = simplices[flip][:, ::-1]
    keep = np.unique(simplices)
    remap = np.full(points.shape[0], -1, dtype=np.int64)
    remap[keep] = np.arange(keep.size)
    return ConvexPart(points[keep].copy(), remap[simplices].astype(np.int32))


def convex_parts_from_labels(verts: np.ndarray, labels: np.ndarray) -> list[ConvexPart]:
    """One convex hull per label of the (posed) vertices, in label order; faces wound outward.

    verts: (V, 3) float, metres, any frame (the hulls are in the same frame). labels: (V,) int.
    Parts with fewer than 4 non-coplanar points are skipped (they have no volume to collide with).
    """
    v = _check_verts(verts)
    lab = np.asarray(labels)
    if lab.shape != (v.shape[0],):
        raise ValueError(f"labels: expected ({v.shape[0]},) int, got {lab.shape}")
    return [_hull(v[lab == value]) for value in np.unique(lab) if _is_solid(v[lab == value])]


def hand_convex_parts(verts: np.ndarray, faces: np.ndarray, labels: np.ndarray | None = None,
                      weights: np.ndarray | None = None) -> list[ConvexPart]:
    """Convex parts of a posed hand: by ``labels`` if given, else by dominant ``weights``, else by surface
    clusters (``labels_from_surface_clusters``).

    verts: (V, 3) float, metres. faces: (F, 3) int. labels: (V,) int. weights: (V, J) float.
    """
    if labels is None:
        labels = labels_from_weights(weights) if weights is not None else \
            labels_from_surface_clusters(verts, faces)
    return convex_parts_from_labels(verts, labels)
