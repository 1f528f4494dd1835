"""Texture lookup, silhouettes, Lambertian shading and a one-call mesh renderer on top of rasterize."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as nnf

from uvmodel.checks import check_shape
from uvmodel.render.rasterize import Fragments, interpolate, rasterize

__all__ = ["RenderOutput", "render_mesh", "shade_lambert", "silhouette", "texture", "vertex_normals"]

DEFAULT_COLOR = 0.7  # grey albedo of a mesh rendered without vertex colours


@dataclass(frozen=True)
class RenderOutput:
    """A shaded render: image (B, 3, H, W) float in [0, 1], zero on background; mask (B, H, W) bool;
    depth (B, H, W) float metres (0 on background); the fragments it came from."""

    image: torch.Tensor
    mask: torch.Tensor
    depth: torch.Tensor
    fragments: Fragments


def texture(tex: torch.Tensor, uv: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Bilinear texture lookup, differentiable with respect to ``tex`` and ``uv``.

    Convention: u runs left to right and v bottom to top (OpenGL / OBJ ``vt``), so (0, 0) is the
    bottom-left corner of the texture's first column; ``align_corners=False``: [0, 1] spans the outer
    edges of the texels, texel (row r, column c) has its centre at u = (c + 0.5) / Wt,
    v = 1 - (r + 0.5) / Ht; outside [0, 1] the border texel is repeated.

    Args:
        tex: (B, C, Ht, Wt) float, texture image, row 0 at the top.
        uv: (B, H, W, 2) float, texture coordinates in [0, 1].
        mask: optional (B, H, W) bool; pixels where it is False are set to zero.

    Returns:
        (B, C, H, W) float.
    """
    check_shape("tex", tex, ("B", "C", "Ht", "Wt"))
    check_shape("uv", uv, (tex.shape[0], "H", "W", 2))
    if mask is not None:
        check_shape("mask", mask, uv.shape[:3])
    grid = torch.stack([uv[..., 0] * 2 - 1, (1 - uv[..., 1]) * 2 - 1], dim=-1).to(tex.dtype)
    out = nnf.grid_sample(tex, grid, mode="bilinear", padding_mode="border", align_corners=False)
    if mask is not None:
        out = out * mask[:, None].to(out.dtype)
    return out


def silhouette(fragments: Fragments) -> torch.Tensor:
    """(B, H, W) float, 1 where a triangle is visible and 0 elsewhere (hard, no gradient)."""
    return fragments.mask.to(fragments.depth.dtype)


def vertex_normals(verts: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """Area-weighted unit vertex normals, outward for counter-clockwise faces (right-handed frame).

    Args:
        verts: (B, V, 3) float, metres.
        faces: (F, 3) int32/int64.

    Returns:
        (B, V, 3) float, unit length (zero for vertices in no face).
    """
    check_shape("verts", verts, ("B", "V", 3))
    check_shape("faces", faces, ("F", 3))
    faces = faces.long()
    tri = verts[:, faces]
    face_n = torch.linalg.cross(tri[:, :, 1] - tri[:, :, 0], tri[:, :, 2] - tri[:, :, 0], dim=-1)
    normals = torch.zeros_like(verts)
    for k in range(3):
        normals = normals.index_add(1, faces[:, k], face_n)
    return nnf.normalize(normals, dim=-1, eps=1e-12)


def shade_lambert(normals: torch.Tensor, light_dir: torch.Tensor, albedo: torch.Tensor,
                  ambient: float = 0.3) -> torch.Tensor:
    """Lambertian shading: albedo * (ambient + (1 - ambient) * max(0, n . l)).

    Args:
        normals: (B, H, W, 3) float, camera frame; normalised here (zero normals give ambient only).
        light_dir: (B, 3) float, camera frame, direction from the surface towards the light
            (normalised here); (0, 0, -1) is a light at the camera.
        albedo: (B, H, W, C) float, reflectance in [0, 1].
        ambient: fraction of light reaching every pixel regardless of orientation, in [0, 1].

    Returns:
        (B, H, W, C) float.
    """
    check_shape("normals", normals, ("B", "H", "W", 3))
    check_shape("light_dir", light_dir, (normals.shape[0], 3))
    check_shape("albedo", albedo, (*normals.shape[:3], "C"))
    if not 0.0 <= ambient <= 1.0:
        raise ValueError(f"ambient: expected a value in [0, 1], got {ambient}")
    n = nnf.normalize(normals, dim=-1, eps=1e-12)
    light = nnf.normalize(light_dir, dim=-1)
    cos = (n * light[:, None, None, :]).sum(dim=-1).clamp(min=0.0)
    return albedo * (ambient + (1.0 - ambient) * cos)[..., None]


def render_mesh(verts: torch.Tensor, faces: torch.Tensor, K: torch.Tensor, image_size: tuple[int, int],
                vertex_colors: torch.Tensor | None = None, light_dir: torch.Tensor | None = None,
                ambient: float = 0.3) -> RenderOutput:
    """Rasterise, interpolate vertex colours and normals, and shade with one directional light.

    Args:
        verts: (B, V, 3) float, metres, camera frame (OpenCV: x right, y down, z forward).
        faces: (F, 3) int32/int64.
        K: (B, 3, 3) float, intrinsics in pixels.
        image_size: (H, W) pixels.
        vertex_colors: optional (B, V, 3) float in [0, 1]; default uniform grey.
        light_dir: optional (B, 3) float, towards the light; default (0, 0, -1), a light at the camera.
        ambient: see ``shade_lambert``.

    Returns:
        RenderOutput; the image is differentiable with respect to ``vertex_colors`` and ``verts``.
    """
    fragments = rasterize(verts, faces, K, image_size)
    B = verts.shape[0]
    if vertex_colors is None:
        vertex_colors = torch.full_like(verts, DEFAULT_COLOR)
    check_shape("vertex_colors", vertex_colors, (B, verts.shape[1], 3))
    if light_dir is None:
        light_dir = verts.new_tensor([0.0, 0.0, -1.0]).expand(B, 3)
    normals = interpolate(vertex_normals(verts, faces), faces, fragments)
    colors = interpolate(vertex_colors, faces, fragments)
    image = shade_lambert(normals, light_dir, colors, ambient) * fragments.mask[..., None]
    return RenderOutput(image.permute(0, 3, 1, 2), fragments.mask, fragments.depth, fragments)
