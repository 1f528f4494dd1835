"""Solid voxelisation on a bounding-box grid and counting of voxel centres inside a closed mesh."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspeval.geometry.inside import _check_mesh, line_hits, winding_number

__all__ = ["SolidVoxels", "count_inside", "inside_on_columns", "pose_points", "solid_voxelize", "surface_voxel_points"]


@dataclass(frozen=True, eq=False)
class SolidVoxels:
    """A solid voxelisation: voxel (i, j, k) has its centre at origin + (ijk + 1/2) * pitch.

    origin: (3,) float64 metres, the grid's lower corner (the mesh's bounding-box minimum);
    pitch: (3,) float64 metres, voxel edge per axis (bounding-box extent / resolution);
    occupied: (nx, ny, nz) bool, centres inside the mesh.
    """

    origin: np.ndarray
    pitch: np.ndarray
    occupied: np.ndarray

    @property
    def voxel_volume_m3(self) -> float:
        """Volume of one voxel, m^3."""
        return float(np.prod(self.pitch))

    def centres(self, axis: int) -> np.ndarray:
        """(n_axis,) float64 metres, the voxel-centre coordinates along ``axis``."""
        n = self.occupied.shape[axis]
        return self.origin[axis] + (np.arange(n) + 0.5) * self.pitch[axis]


def inside_on_columns(
    columns_xy: np.ndarray, z: np.ndarray, vertices: np.ndarray, faces: np.ndarray
) -> np.ndarray:
    """Inside test of the points (x, y, z_k) of z-parallel columns (a scanline over a grid).

    Per column, the signed crossings above each point give its winding number exactly where the
    mesh is closed along the column (signed total 0); other columns, e.g. through a hole, fall
    back to the generalised winding number of their points.

    Args:
        columns_xy: (C, 2) float, metres, the columns' x and y.
        z: (K,) float, metres, increasing, the points' z (the same in every column).
        vertices: (V, 3) float, metres.
        faces: (F, 3) int, outward triangles.

    Returns:
        (C, K) bool, inside (winding number >= 1/2).
    """
    vertices, faces = _check_mesh(vertices, faces)
    columns_xy = np.asarray(columns_xy, dtype=np.float64).reshape(-1, 2)
    z = np.asarray(z, dtype=np.float64)
    n_col, n_z = len(columns_xy), len(z)
    col, coord, sign = line_hits(columns_xy, vertices, faces, axis=2)
    # A hit at height c adds its sign to the winding of every point below it: z_k < c.
    below = np.searchsorted(z, coord, side="left")
    diff = np.zeros((n_col, n_z + 1), dtype=np.int64)
    np.add.at(diff, (col, np.zeros_like(col)), sign)
    np.add.at(diff, (col, below), -sign.astype(np.int64))
    winding = np.cumsum(diff[:, :n_z], axis=1)
    inside = winding >= 1
    total = np.bincount(col, weights=sign, minlength=n_col)
    open_cols = np.flatnonzero(total != 0)
    if len(open_cols):
        pts = np.concatenate(
            [np.repeat(columns_xy[open_cols], n_z, axis=0), np.tile(z, len(open_cols))[:, None]], axis=1
        )
        inside[open_cols] = (winding_number(pts, vertices, faces) >= 0.5).reshape(-1, n_z)
    return inside


def solid_voxelize(vertices: np.ndarray, faces: np.ndarray, resolution: int = 80) -> SolidVoxels:
    """Voxelise a mesh solidly on a resolution^3 grid spanning its bounding box.

    Args:
        vertices: (V, 3) float, metres.
        faces: (F, 3) int, outward triangles (small holes tolerated, see ``inside_on_columns``).
        resolution: voxels per axis.

    Returns:
        ``SolidVoxels`` whose occupied voxels have their centre inside the mesh.
    """
    vertices, faces = _check_mesh(vertices, faces)
    if int(resolution) < 1:
        raise ValueError(f"resolution: expected an integer >= 1, got {resolution}")
    used = vertices[np.unique(faces)]
    origin = used.min(axis=0)
    pitch = np.maximum(used.max(axis=0) - origin, 1e-12) / resolution
    centres = [origin[a] + (np.arange(resolution) + 0.5) * pitch[a] for a in range(3)]
    gx, gy = np.meshgrid(centres[0], centres[1], indexing="ij")
    cols = np.stack([gx.ravel(), gy.ravel()], axis=1)
    occupied = inside_on_columns(cols, centres[2], vertices, faces)
    return SolidVoxels(origin, pitch, occupied.reshape(resolution, resolution, resolution))


def count_inside(voxels: SolidVoxels, vertices: np.ndarray, faces: np.ndarray) -> int:
    """Number of occupied voxel centres that lie inside a second (closed) mesh.

    Only the columns and layers within the second mesh's bounding box are tested.

    Args:
        voxels: the solid voxelisation (of the object).
        vertices: (V, 3) float, metres, the second mesh (the closed hand).
        faces: (F, 3) int, its outward triangles.

    Returns:
        int, the count.
    """
    vertices, faces = _check_mesh(vertices, faces)
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    ranges = []
    for a in range(3):
        c = voxels.centres(a)
        i0, i1 = np.searchsorted(c, lo[a], "left"), np.searchsorted(c, hi[a], "right")
        if i0 >= i1:
            return 0
        ranges.append((i0, i1))
    (x0, x1), (y0, y1), (z0, z1) = ranges
    occ = voxels.occupied[x0:x1, y0:y1, z0:z1]
    keep = occ.any(axis=2)
    if not keep.any():
        return 0
    gx, gy = np.meshgrid(voxels.centres(0)[x0:x1], voxels.centres(1)[y0:y1], indexing="ij")
    cols = np.stack([gx[keep], gy[keep]], axis=1)
    inside = inside_on_columns(cols, voxels.centres(2)[z0:z1], vertices, faces)
    return int((inside & occ[keep]).sum())


def pose_points(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Points of a model frame in the camera frame: ``points @ R.T + t``.

    Args:
        points: (M, 3) float, metres, model frame.
        pose: (4, 4) float, model frame -> camera frame.

    Returns:
        (M, 3) float64, metres, camera frame.
    """
    pose = np.asarray(pose, dtype=np.float64)
    if pose.shape != (4, 4):
        raise ValueError(f"pose: expected shape (4, 4), got {pose.shape}")
    return np.asarray(points, dtype=np.float64) @ pose[:3, :3].T + pose[:3, 3]


def surface_voxel_points(vertices: np.ndarray, faces: np.ndarray, pitch_m: float = 0.005) -> np.ndarray:
    """Centres of trimesh's surface voxels, ``trimesh.Trimesh(vertices, faces).voxelized(pitch).points``
    as obman and GraspTTA compute them (the mesh subdivided until every edge is under pitch / 2, its
    vertices rounded to a grid whose voxel centres are integer multiples of the pitch).

    The grid is fixed in the frame of ``vertices``, so the answer depends on the frame: the
    published code voxelised the object posed in the camera frame, once per sample.

    Args:
        vertices: (V, 3) float, metres.
        faces: (F, 3) int.
        pitch_m: voxel edge, metres.

    Returns:
        (P, 3) float64, metres, in the frame of ``vertices``.
    """
    import trimesh

    vertices, faces = _check_mesh(vertices, faces)
    if not pitch_m > 0:
        raise ValueError(f"pitch_m: expected > 0, got {pitch_m}")
    mesh = trimesh.Trimesh(vertices, faces)  # processed (duplicate vertices merged) as the reference's
    return np.asarray(mesh.voxelized(pitch=pitch_m).points, dtype=np.float64)
