"""Object geometry for grasp synthesis: signed distance grids (cached, differentiable lookup), surface samples and
their depth inside a hand."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as nnf
from scipy import ndimage
from scipy.spatial import cKDTree

from graspeval.files import atomic_write
from graspeval.geometry.distance import closest_points_on_triangles
from graspeval.geometry.inside import contains
from graspeval.geometry.decompose import mesh_hash
from uvmodel.checks import check_shape

__all__ = ["SDFGrid", "SDFConfig", "compute_sdf_grid", "hand_candidates", "load_or_compute_sdf", "object_intrusion",
           "sdf_cache_dir", "sdf_lookup", "surface_samples"]


@dataclass(frozen=True)
class SDFConfig:
    """How an object's signed distance field is sampled."""

    resolution: int = 64  # grid points per axis
    padding_m: float = 0.04  # metres added on every side of the object's bounding box
    band_m: float = 0.015  # metres: grid points nearer than this get a near-exact distance
    n_surface_samples: int = 100_000  # surface samples seeding the nearest-triangle search
    refine_k: int = 6  # nearest samples whose triangles are tested exactly

    def __post_init__(self) -> None:
        if self.resolution < 4:
            raise ValueError(f"resolution: expected >= 4, got {self.resolution}")
        if self.padding_m <= 0 or self.band_m <= 0:
            raise ValueError(f"padding_m, band_m: expected > 0, got {self.padding_m}, {self.band_m}")


@dataclass(frozen=True, eq=False)
class SDFGrid:
    """A signed distance field: values (R, R, R) float32 metres (negative inside), indexed [x, y, z];
    lo, hi (3,) float64 metres, the grid's corner points (values sit on a regular lattice from lo to hi)."""

    values: np.ndarray
    lo: np.ndarray
    hi: np.ndarray

    @property
    def spacing(self) -> np.ndarray:
        """(3,) metres between neighbouring grid points per axis."""
        return (self.hi - self.lo) / (np.array(self.values.shape) - 1)

    def to_torch(self, dtype: torch.dtype = torch.float32) -> "TorchSDF":
        """The grid as tensors ready for ``sdf_lookup``."""
        vol = torch.as_tensor(self.values, dtype=dtype).permute(2, 1, 0)[None, None].contiguous()
        return TorchSDF(vol, torch.as_tensor(self.lo, dtype=dtype), torch.as_tensor(self.hi, dtype=dtype))


@dataclass(frozen=True, eq=False)
class TorchSDF:
    """``SDFGrid`` as a (1, 1, Rz, Ry, Rx) volume for ``grid_sample`` with its (3,) corners in metres."""

    volume: torch.Tensor
    lo: torch.Tensor
    hi: torch.Tensor


def sdf_cache_dir() -> Path:
    """``$UVGRASP_CACHE_DIR/sdf`` or ~/.cache/uvgrasp/sdf."""
    value = os.environ.get("UVGRASP_CACHE_DIR")
    return (Path(value) if value else Path.home() / ".cache" / "uvgrasp") / "sdf"


def _unsigned_distance(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray,
                       config: SDFConfig, inband_shape: tuple[int, int, int]) -> np.ndarray:
    """Distance (M,) metres: near-exact within ``band_m`` (exact distance to the triangles of the
    nearest surface samples), extended outwards from the band by a Euclidean distance transform."""
    import trimesh  # lazy (0.5 s): only computing a grid or sampling a surface needs it

    mesh = trimesh.Trimesh(vertices, faces, process=False)
    samples, tri_of = trimesh.sample.sample_surface(mesh, config.n_surface_samples, seed=0)
    samples = np.vstack([samples, vertices])
    tri_of = np.concatenate([tri_of, _a_face_per_vertex(faces, len(vertices))])
    tree = cKDTree(samples)
    dist, idx = tree.query(points, k=config.refine_k, distance_upper_bound=config.band_m)
    band = np.isfinite(dist[:, 0])
    out = np.full(len(points), np.inf)
    bp, bi = np.flatnonzero(band), idx[band]
    ok = bi < len(samples)
    pi, ti = np.repeat(bp, config.refine_k)[ok.ravel()], tri_of[bi[ok]]
    tris = vertices[faces[ti]]
    d = np.linalg.norm(closest_points_on_triangles(points[pi], tris) - points[pi], axis=1)
    np.minimum.at(out, pi, d)
    if band.all():
        return out
    grid_band = band.reshape(inband_shape)
    spacing = (points.max(0) - points.min(0)) / (np.array(inband_shape) - 1)
    edt, nearest = ndimage.distance_transform_edt(~grid_band, sampling=spacing, return_indices=True)
    flat_nearest = np.ravel_multi_index(tuple(nearest), inband_shape).ravel()
    far = ~band
    out[far] = out[flat_nearest[far]] + edt.ravel()[far]
    return out


def _a_face_per_vertex(faces: np.ndarray, n_verts: int) -> np.ndarray:
    """(V,) one face containing each vertex (0 for a vertex in no face)."""
    owner = np.zeros(n_verts, dtype=np.int64)
    owner[faces.ravel()] = np.repeat(np.arange(len(faces)), 3)
    return owner


def compute_sdf_grid(vertices: np.ndarray, faces: np.ndarray, config: SDFConfig = SDFConfig()) -> SDFGrid:
    """Sample a mesh's signed distance on a regular grid over its padded bounding box.

    The sign comes from graspeval's winding-number inside test (robust to small holes).

    Args:
        vertices: (V, 3) float, metres, object model frame.
        faces: (F, 3) int, outward triangles.
        config: resolution, padding, accuracy band.

    Returns:
        ``SDFGrid`` (distances in metres, negative inside).
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        raise ValueError(f"mesh: expected vertices (V, 3) and faces (F>0, 3), got {vertices.shape}, {faces.shape}")
    lo, hi = vertices.min(0) - config.padding_m, vertices.max(0) + config.padding_m
    r = config.resolution
    axes = [np.linspace(lo[i], hi[i], r) for i in range(3)]
    points = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    dist = _unsigned_distance(points, vertices, faces, config, (r, r, r))
    inside = contains(points, vertices, faces, "winding")
    values = np.where(inside, -dist, dist).reshape(r, r, r).astype(np.float32)
    return SDFGrid(values, lo, hi)


def load_or_compute_sdf(vertices: np.ndarray, faces: np.ndarray, config: SDFConfig = SDFConfig(),
                        cache_dir: Path | None = None) -> SDFGrid:
    """``compute_sdf_grid`` through an on-disk cache keyed by mesh hash and config (atomic writes).

    cache_dir: default ``sdf_cache_dir()``. A 64^3 grid of a 16k-triangle scan takes some seconds
    to compute and 1 MB to store.
    """
    key = f"{mesh_hash(vertices, faces)[:20]}_r{config.resolution}_p{config.padding_m:g}_b{config.band_m:g}" \
          f"_s{config.n_surface_samples}_k{config.refine_k}"
    folder = cache_dir or sdf_cache_dir()
    path = folder / f"{key}.npz"
    if path.is_file():
        with np.load(path, allow_pickle=False) as data:
            return SDFGrid(data["values"], data["lo"], data["hi"])
    grid = compute_sdf_grid(vertices, faces, config)
    atomic_write(path, lambda tmp: np.savez(tmp, values=grid.values, lo=grid.lo, hi=grid.hi))
    return grid


def sdf_lookup(sdf: TorchSDF, points: torch.Tensor) -> torch.Tensor:
    """Trilinear signed distance at query points, differentiable with respect to ``points``.

    Outside the grid the border value plus the distance to the grid's box is returned (positive,
    an upper bound that still points back towards the object).

    Args:
        sdf: from ``SDFGrid.to_torch`` (same dtype as ``points``).
        points: (B, P, 3) float, metres, object model frame.

    Returns:
        (B, P) float, metres, negative inside.
    """
    check_shape("points", points, ("B", "P", 3))
    clamped = torch.maximum(torch.minimum(points, sdf.hi), sdf.lo)
    outside = (points - clamped).norm(dim=-1)
    norm = (clamped - sdf.lo) / (sdf.hi - sdf.lo) * 2 - 1
    grid = norm[:, None, None]  # (B, 1, 1, P, 3), x y z order as grid_sample wants
    vol = sdf.volume.expand(points.shape[0], -1, -1, -1, -1)
    values = nnf.grid_sample(vol, grid, mode="bilinear", padding_mode="border", align_corners=True)
    return values[:, 0, 0, 0] + outside


def surface_samples(vertices: np.ndarray, faces: np.ndarray, n: int, seed: int) -> tuple[np.ndarray, float]:
    """Points drawn uniformly by area on a mesh's surface (the same points for the same seed).

    Args:
        vertices: (V, 3) float, metres, object model frame.
        faces: (F, 3) int.
        n: number of points.
        seed: the sampler's seed.

    Returns:
        points (n, 3) float64 metres, and the surface area each point stands for, m^2.
    """
    import trimesh  # lazy (0.5 s): only computing a grid or sampling a surface needs it

    if n < 1:
        raise ValueError(f"n: expected >= 1, got {n}")
    mesh = trimesh.Trimesh(np.asarray(vertices, np.float64), np.asarray(faces, np.int64), process=False)
    points, _ = trimesh.sample.sample_surface(mesh, n, seed=seed)
    return np.asarray(points, np.float64), float(mesh.area) / n


def hand_candidates(points: torch.Tensor, hand_verts: torch.Tensor, k: int, reach_m: float):
    """The hand vertices nearest to each object point, for the points within reach of each hand.

    Args:
        points: (N, 3) float, metres, object frame.
        hand_verts: (B, V, 3) float, metres, same frame (no gradient is taken).
        k: vertices kept per point (at most V).
        reach_m: points whose nearest vertex is farther than this, metres, are left out.

    Returns:
        pair_b (M,) int64 grasp and pair_p (M,) int64 point of each kept pair; knn (M, k) int64 vertex
        ids, nearest first (a point with fewer than k vertices in reach repeats its nearest).
    """
    pts = points.detach().double().numpy()
    rows = []
    for b, verts in enumerate(hand_verts.detach().double().numpy()):
        near_box = np.all((pts > verts.min(0) - reach_m) & (pts < verts.max(0) + reach_m), axis=1)
        ids = np.flatnonzero(near_box)
        dist, idx = cKDTree(verts).query(pts[ids], k=k, distance_upper_bound=reach_m)
        dist, idx = dist.reshape(len(ids), k), idx.reshape(len(ids), k)
        keep = np.isfinite(dist[:, 0])
        idx = np.where(np.isfinite(dist), idx, idx[:, :1])[keep]
        rows.append((np.full(int(keep.sum()), b), ids[keep], idx))
    as_long = lambda i: torch.as_tensor(np.concatenate([r[i] for r in rows]).astype(np.int64))  # noqa: E731
    knn = torch.as_tensor(np.concatenate([r[2] for r in rows]).reshape(-1, k).astype(np.int64))
    return as_long(0), as_long(1), knn


def object_intrusion(points: torch.Tensor, hand_verts: torch.Tensor, hand_normals: torch.Tensor,
                     candidates, radius_m: float, margin_m: float = 0.0) -> torch.Tensor:
    """Depth of object points on the inner side of the hand surface, summed per grasp.

    A point p within ``radius_m`` of its nearest hand vertex v (unit outward normal n) counts
    relu(margin_m - (p - v) . n): thin object parts that pass between the hand's vertices, which the
    SDF of the object cannot see, are caught on the hand's side. Differentiable with respect to all
    three tensors (the nearest vertex is picked without gradient).

    Args:
        points: (N, 3) float, metres, object frame.
        hand_verts: (B, V, 3) float, metres, same frame. hand_normals: (B, V, 3) unit, outward.
        candidates: ``hand_candidates(points, hand_verts, ...)``; None: every point against every
            vertex (the slow reference, B * N * V memory).
        radius_m: metres; margin_m: metres.

    Returns:
        (B,) float, metres (a sum over points).
    """
    if points.ndim != 2 or points.shape[1] != 3 or hand_verts.ndim != 3 or hand_verts.shape != hand_normals.shape:
        raise ValueError(f"points (N, 3), hand_verts and hand_normals (B, V, 3) expected, got "
                         f"{tuple(points.shape)}, {tuple(hand_verts.shape)}, {tuple(hand_normals.shape)}")
    n_b, n_v = hand_verts.shape[:2]
    if candidates is None:
        pair_b = torch.arange(n_b).repeat_interleave(len(points))
        pair_p = torch.arange(len(points)).repeat(n_b)
        candidates = (pair_b, pair_p, torch.arange(n_v).expand(len(pair_b), n_v))
    pair_b, pair_p, knn = candidates
    p = points[pair_p]
    with torch.no_grad():
        d2 = ((p[:, None] - hand_verts[pair_b[:, None], knn]) ** 2).sum(dim=-1)
        nearest = knn.gather(1, d2.argmin(dim=1, keepdim=True))[:, 0]
    offset = p - hand_verts[pair_b, nearest]
    depth = torch.relu(margin_m - (offset * hand_normals[pair_b, nearest]).sum(dim=-1))
    depth = torch.where(offset.norm(dim=-1) < radius_m, depth, torch.zeros_like(depth))
    return depth.new_zeros(n_b).index_add(0, pair_b, depth)
