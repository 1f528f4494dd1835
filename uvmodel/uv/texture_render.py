"""Texture rendering for the self-supervised texture loss: mesh from P + texture map -> image, and S_gt."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from uvmodel.checks import check_shape
from uvmodel.render import interpolate, rasterize, silhouette
from uvmodel.render import texture as lookup
from uvmodel.uv.camera import UVDConfig
from uvmodel.uv.maps import mesh_from_coordinate_map
from uvmodel.uv.mapper import UVMapper

__all__ = ["TextureRender", "render_textured", "texture_loss_inputs"]


@dataclass(frozen=True)
class TextureRender:
    """image: (B, 3, H, W) float, the textured mesh (0 on background); mask: (B, H, W) bool, its
    silhouette; verts: (B, V, 3) metres, camera frame, the mesh that was rendered."""

    image: torch.Tensor
    mask: torch.Tensor
    verts: torch.Tensor


def render_textured(mapper: UVMapper, verts: torch.Tensor, texture: torch.Tensor, K: torch.Tensor,
                    image_size: tuple[int, int]) -> TextureRender:
    """Rasterise a hand mesh and colour every pixel from a UV texture map.

    Convention: the pixel's UV is interpolated from ``vt`` over the UV face (``ft``) of its visible
    triangle, then looked up bilinearly in ``texture`` (``uvmodel.render.texture``: v up, row 0 at
    the top, ``align_corners=False``), the same texel convention as ``UVMapper``.

    Args:
        verts: (B, V, 3) float, metres, camera frame.
        texture: (B, 3, R, R) float in [0, 1], a texture map.
        K: (B, 3, 3) float, intrinsics in pixels. image_size: (H, W) pixels.

    Returns:
        TextureRender; differentiable in ``texture`` and ``verts`` (through the barycentrics).
    """
    check_shape("verts", verts, ("B", mapper.n_verts, 3))
    check_shape("texture", texture, (verts.shape[0], 3, "R", "R"))
    frags = rasterize(verts, mapper.faces, K, image_size)
    B = verts.shape[0]
    uv = interpolate(mapper.vt.to(verts.dtype).expand(B, -1, -1), mapper.ft, frags)  # (B, H, W, 2)
    image = lookup(texture, uv.to(texture.dtype), frags.mask)
    return TextureRender(image, frags.mask, verts)


def texture_loss_inputs(mapper: UVMapper, P: torch.Tensor, texture: torch.Tensor, image: torch.Tensor,
                        gt_verts: torch.Tensor, K: torch.Tensor, root_depth: torch.Tensor,
                        config: UVDConfig = UVDConfig()) -> tuple[TextureRender, torch.Tensor, torch.Tensor]:
    """The pieces of L_texture: I_re (predicted mesh from P with the predicted texture), S_gt, I . S_gt.

    Args:
        P: (B, 3, R, R) float, predicted coordinate map (normalised, see ``uvmodel.uv.camera``).
        texture: (B, 3, R, R) float, predicted texture map.
        image: (B, 3, H, W) float in [0, 1], the input image.
        gt_verts: (B, V, 3) float, metres, camera frame, ground-truth hand (for S_gt).
        K: (B, 3, 3) float, intrinsics in pixels of ``image``.
        root_depth: (B,) float, metres, wrist depth used by T^-1.

    Returns:
        (render of the predicted mesh, S_gt (B, 1, H, W) float 0/1, the masked image I . S_gt).
    """
    check_shape("image", image, ("B", 3, "H", "W"))
    size = tuple(image.shape[2:])
    verts = mesh_from_coordinate_map(mapper, P, K, size, root_depth, config)
    rendered = render_textured(mapper, verts, texture, K, size)
    with torch.no_grad():
        s_gt = silhouette(rasterize(gt_verts, mapper.faces, K, size))[:, None].to(image.dtype)
    return rendered, s_gt, image * s_gt
