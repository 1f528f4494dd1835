"""Z-buffered triangle rasterisation and attribute interpolation in torch (nvdiffrast's split)."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from uvmodel.checks import FLOAT, check_shape

__all__ = ["Fragments", "interpolate", "project", "rasterize"]

# Candidate pixels (triangle, pixel pairs) tested at once: bounds the peak memory of one chunk.
MAX_CANDIDATES = 1 << 21


@dataclass(frozen=True)
class Fragments:
    """The visible triangle per pixel.

    tri_id: (B, H, W) long, index into ``faces``; -1 = background.
    bary: (B, H, W, 3) float, perspective-correct barycentrics of the visible triangle's three vertices
        (zero on background); differentiable with respect to ``verts`` and ``K`` when they require grad.
    depth: (B, H, W) float, metres, camera z of the visible surface; 0 on background; no gradient.
    """

    tri_id: torch.Tensor
    bary: torch.Tensor
    depth: torch.Tensor

    @property
    def mask(self) -> torch.Tensor:
        """(B, H, W) bool, True where a triangle is visible."""
        return self.tri_id >= 0


def _check_inputs(verts, faces, K, image_size) -> tuple[int, int]:
    check_shape("verts", verts, ("B", "V", 3), FLOAT)
    check_shape("faces", faces, ("F", 3))
    check_shape("K", K, (verts.shape[0], 3, 3))
    if faces.dtype not in (torch.int32, torch.int64):
        raise ValueError(f"faces: expected dtype int32 or int64, got {faces.dtype}")
    if faces.numel() and (int(faces.min()) < 0 or int(faces.max()) >= verts.shape[1]):
        raise ValueError(f"faces: expected indices in [0, {verts.shape[1]}), got [{int(faces.min())}, "
                         f"{int(faces.max())}]")
    if len(image_size) != 2 or min(int(s) for s in image_size) <= 0:
        raise ValueError(f"image_size: expected (H, W) with H, W > 0, got {tuple(image_size)}")
    return int(image_size[0]), int(image_size[1])


def project(verts: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """Pinhole projection to pixel coordinates.

    Args:
        verts: (B, V, 3) float, metres, camera frame (OpenCV: x right, y down, z forward), z > 0.
        K: (B, 3, 3) float, intrinsics in pixels.

    Returns:
        (B, V, 2) float, pixels (x right, y down); pixel (row i, column j) covers [j, j+1) x [i, i+1),
        so its centre is at (j + 0.5, i + 0.5).
    """
    p = verts @ K.transpose(1, 2)
    return p[..., :2] / p[..., 2:3]


def _bary_at(tri_xy: torch.Tensor, tri_z: torch.Tensor, p: torch.Tensor):
    """Screen-space and perspective-correct barycentrics of points ``p`` (N, 2) in triangles (N, 3, 2).

    Returns (screen (N, 3), perspective (N, 3), depth (N,)); depth is camera z, from 1/z being affine
    in screen space.
    """
    a, b, c = tri_xy.unbind(1)
    area = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])

    def edge(u, v):
        return (v[:, 0] - u[:, 0]) * (p[:, 1] - u[:, 1]) - (v[:, 1] - u[:, 1]) * (p[:, 0] - u[:, 0])

    screen = torch.stack([edge(b, c), edge(c, a), edge(a, b)], dim=1) / area[:, None]
    w = screen / tri_z
    inv_z = w.sum(dim=1)
    return screen, w / inv_z[:, None], 1.0 / inv_z


def _candidates(x0, y0, nx, ny):
    """Expand per-triangle pixel boxes (origin x0, y0; size nx, ny) to (triangle index, x, y) triples."""
    counts = nx * ny
    tri = torch.repeat_interleave(torch.arange(len(counts), device=counts.device), counts)
    local = torch.arange(len(tri), device=counts.device) - (torch.cumsum(counts, 0) - counts)[tri]
    return tri, x0[tri] + local % nx[tri], y0[tri] + local // nx[tri]


def _triangle_boxes(xy, z, faces, H, W, znear):
    """Flattened (B*F) triangles that can cover a pixel centre, with their clipped pixel boxes."""
    B, F = xy.shape[0], faces.shape[0]
    tri_xy = xy[:, faces].reshape(B * F, 3, 2)
    tri_z = z[:, faces].reshape(B * F, 3)
    lo = torch.ceil(tri_xy.amin(dim=1) - 0.5).clamp(min=0)
    hi = torch.floor(tri_xy.amax(dim=1) - 0.5)
    hi = torch.minimum(hi, torch.tensor([W - 1, H - 1], dtype=hi.dtype, device=hi.device))
    a, b, c = tri_xy.unbind(1)
    area = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    # Triangles crossing the near plane are dropped whole rather than clipped: enough for objects in front.
    keep = (tri_z.amin(dim=1) > znear) & (hi >= lo).all(dim=1) & (area.abs() > 1e-12)
    keep &= torch.isfinite(tri_xy).all(dim=2).all(dim=1)
    ids = torch.nonzero(keep).squeeze(1)
    size = (hi[ids] - lo[ids] + 1).long()
    return ids, tri_xy[ids], tri_z[ids], lo[ids].long(), size


def _fragments(xy, z, faces, H, W, znear):
    """All (pixel key, depth, flat triangle id) whose pixel centre lies in a triangle, chunk by chunk."""
    ids, tri_xy, tri_z, lo, size = _triangle_boxes(xy, z, faces, H, W, znear)
    counts = size[:, 0] * size[:, 1]
    ends = torch.cumsum(counts, 0)
    keys, depths, tris = [], [], []
    start = 0
    while start < len(ids):
        # Take triangles until the chunk holds MAX_CANDIDATES pixels (always at least one triangle).
        base = ends[start - 1] if start else 0
        stop = max(int(torch.searchsorted(ends, base + MAX_CANDIDATES, right=True)), start + 1)
        sl = slice(start, stop)
        t, px, py = _candidates(lo[sl, 0], lo[sl, 1], size[sl, 0], size[sl, 1])
        p = torch.stack([px, py], dim=1).to(xy.dtype) + 0.5
        screen, _, depth = _bary_at(tri_xy[sl][t], tri_z[sl][t], p)
        inside = (screen >= 0).all(dim=1)
        flat = ids[sl][t][inside]
        b = flat // faces.shape[0]
        keys.append((b * H + py[inside]) * W + px[inside])
        depths.append(depth[inside])
        tris.append(flat)
        start = stop
    cat = lambda xs, dt: torch.cat(xs) if xs else torch.zeros(0, dtype=dt, device=xy.device)  # noqa: E731
    return cat(keys, torch.long), cat(depths, xy.dtype), cat(tris, torch.long)


def _resolve(keys, depths, tris, n_pixels):
    """Z-buffer: per pixel the nearest fragment, ties broken by the smaller triangle id."""
    zbuf = torch.full((n_pixels,), float("inf"), dtype=depths.dtype, device=depths.device)
    zbuf.scatter_reduce_(0, keys, depths, "amin")
    front = depths == zbuf[keys]
    keys, depths, tris = keys[front], depths[front], tris[front]
    idbuf = torch.full((n_pixels,), torch.iinfo(torch.long).max, dtype=torch.long, device=keys.device)
    idbuf.scatter_reduce_(0, keys, tris, "amin")
    win = tris == idbuf[keys]
    return keys[win], depths[win], tris[win]


def rasterize(verts: torch.Tensor, faces: torch.Tensor, K: torch.Tensor, image_size: tuple[int, int],
              znear: float = 1e-3) -> Fragments:
    """Rasterise triangle meshes seen by pinhole cameras.

    Convention: OpenCV camera frame (x right, y down, z forward); pixel (row i, column j) is covered
    when its centre (j + 0.5, i + 0.5), in the pixel coordinates of ``project``, lies inside the
    projected triangle (edges included, both windings, no back-face culling). Visibility is decided
    without gradient; ``bary`` of the visible pixels is recomputed with autograd when ``verts`` or
    ``K`` require grad (pixel positions fixed, as in nvdiffrast without antialiasing).

    Args:
        verts: (B, V, 3) float, metres, camera frame.
        faces: (F, 3) int32/int64, vertex indices shared by the batch.
        K: (B, 3, 3) float, intrinsics in pixels.
        image_size: (H, W) pixels.
        znear: metres; triangles with a vertex at z <= znear are dropped.

    Returns:
        Fragments with tri_id (B, H, W), bary (B, H, W, 3), depth (B, H, W).
    """
    H, W = _check_inputs(verts, faces, K, image_size)
    B, faces = verts.shape[0], faces.long()
    with torch.no_grad():
        xy, z = project(verts, K), verts[..., 2]
        keys, depths, tris = _resolve(*_fragments(xy, z, faces, H, W, znear), B * H * W)
    tri_id = torch.full((B * H * W,), -1, dtype=torch.long, device=verts.device)
    tri_id[keys] = tris % faces.shape[0]
    depth = torch.zeros(B * H * W, dtype=verts.dtype, device=verts.device)
    depth[keys] = depths
    b = keys // (H * W)
    corners = faces[tri_id[keys]]
    if verts.requires_grad or K.requires_grad:
        xy, z = project(verts, K), verts[..., 2]
    p = torch.stack([keys % W, (keys // W) % H], dim=1).to(verts.dtype) + 0.5
    _, bary_vis, _ = _bary_at(xy[b[:, None], corners], z[b[:, None], corners], p)
    bary = torch.zeros(B * H * W, 3, dtype=verts.dtype, device=verts.device).index_put((keys,), bary_vis)
    return Fragments(tri_id.view(B, H, W), bary.view(B, H, W, 3), depth.view(B, H, W))


def interpolate(attr: torch.Tensor, faces: torch.Tensor, fragments: Fragments) -> torch.Tensor:
    """Per-vertex attributes to pixels with the fragments' barycentrics.

    Differentiable with respect to ``attr`` and to ``fragments.bary`` (hence to the vertices).

    Args:
        attr: (B, V, C) float, any unit.
        faces: (F, 3) int32/int64, the faces given to ``rasterize``.
        fragments: from ``rasterize`` with the same B.

    Returns:
        (B, H, W, C) float, zero on background.
    """
    check_shape("attr", attr, (fragments.tri_id.shape[0], "V", "C"))
    check_shape("faces", faces, ("F", 3))
    B, H, W = fragments.tri_id.shape
    # Only visible pixels are gathered: a hand or object covers a small part of a typical image.
    b, i, j = torch.nonzero(fragments.mask, as_tuple=True)
    corners = faces.long()[fragments.tri_id[b, i, j]]
    values = attr[b[:, None], corners]
    visible = (values * fragments.bary[b, i, j].to(attr.dtype)[..., None]).sum(dim=1)
    return attr.new_zeros(B, H, W, attr.shape[2]).index_put((b, i, j), visible)
