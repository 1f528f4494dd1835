"""The paper's UV maps of a posed hand: coordinate map P, hand mask M, contact mask M_con, texture map."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as nnf

from graspeval.geometry.distance import surface_distance
from graspeval.metrics.contact import contact_vertices
from graspeval.metrics.penetration import ObjectGeometry
from uvmodel.checks import check_shape
from uvmodel.render import project, rasterize
from uvmodel.uv.camera import UVDConfig, uvd_to_xyz, xyz_to_uvd
from uvmodel.uv.mapper import UVMapper

__all__ = [
    "CONTACT_THRESHOLD_M",
    "TextureConfig",
    "TextureMap",
    "contact_from_map",
    "contact_labels",
    "contact_map",
    "coordinate_map",
    "mesh_from_coordinate_map",
    "texture_map",
]

CONTACT_THRESHOLD_M = 0.004  # a vertex within 4 mm of the object surface is a contact vertex


def coordinate_map(mapper: UVMapper, verts: torch.Tensor, K: torch.Tensor, image_size: tuple[int, int],
                   root_depth: torch.Tensor, config: UVDConfig = UVDConfig()) -> torch.Tensor:
    """P: the normalised (u, v, d) of every vertex (``xyz_to_uvd``) interpolated over the UV atlas.

    Args:
        mapper: the hand topology's UVMapper (R x R).
        verts: (B, V, 3) float, metres, camera frame.
        K: (B, 3, 3) float, intrinsics in pixels. image_size: (H, W) pixels.
        root_depth: (B,) float, metres, camera z of the wrist joint.
        config: depth normalisation.

    Returns:
        (B, 3, R, R) float, channels (u, v, d), 0 outside ``mapper.mask`` (M).
    """
    return mapper.mesh_to_map(xyz_to_uvd(verts, K, image_size, root_depth, config))


def mesh_from_coordinate_map(mapper: UVMapper, P: torch.Tensor, K: torch.Tensor, image_size: tuple[int, int],
                             root_depth: torch.Tensor, config: UVDConfig = UVDConfig()) -> torch.Tensor:
    """Vertices from P: ``map_to_mesh`` then T^-1 (``uvd_to_xyz``); arguments as ``coordinate_map``.

    Returns:
        (B, V, 3) metres, camera frame; differentiable in ``P``.
    """
    return uvd_to_xyz(mapper.map_to_mesh(P), K, image_size, root_depth, config)


def contact_labels(hand_verts: np.ndarray, obj_verts: np.ndarray, obj_faces: np.ndarray,
                   threshold_m: float = CONTACT_THRESHOLD_M) -> np.ndarray:
    """Contact vertices: hand vertices within ``threshold_m`` of the object surface or inside it.

    Args:
        hand_verts: (V, 3) float, metres. obj_verts: (Vo, 3) float, metres, same frame.
        obj_faces: (Fo, 3) int, outward triangles.
        threshold_m: metres (4 mm, the HO3D contact rule).

    Returns:
        (V,) bool.
    """
    obj = ObjectGeometry(obj_verts, obj_faces)
    hand_verts = np.asarray(hand_verts, dtype=np.float64)
    dist = surface_distance(hand_verts, obj.surface, max_distance_m=threshold_m).distance
    return contact_vertices(dist, obj.inside(hand_verts), threshold_m)


def contact_map(mapper: UVMapper, contact: torch.Tensor) -> torch.Tensor:
    """M_con: 1 on the texels of triangles whose three vertices are all contact vertices.

    Args:
        contact: (B, V) bool, contact vertices.

    Returns:
        (B, R, R) float 0/1 (0 outside the atlas).
    """
    if not isinstance(contact, torch.Tensor) or contact.dtype != torch.bool:
        raise ValueError(f"contact: expected a bool torch.Tensor, got {getattr(contact, 'dtype', type(contact))}")
    check_shape("contact", contact, ("B", mapper.n_verts))
    filled = contact[:, mapper.faces].all(dim=2)  # (B, F)
    index = mapper.face_index.clamp(min=0)
    return (filled[:, index] & mapper.mask).to(torch.get_default_dtype())


def contact_from_map(mapper: UVMapper, m_con: torch.Tensor, threshold: float = 0.5) -> torch.Tensor:
    """Contact vertices read back from a (predicted) contact mask: sampled value >= ``threshold``.

    Args:
        m_con: (B, R, R) float in [0, 1].
        threshold: in (0, 1].

    Returns:
        (B, V) bool.
    """
    check_shape("m_con", m_con, ("B", mapper.resolution, mapper.resolution))
    return mapper.map_to_mesh(m_con[:, None])[..., 0] >= threshold


@dataclass(frozen=True)
class TextureConfig:
    """Visibility rule of the texture map."""

    depth_tolerance_m: float = 0.004  # a texel is shown when the z-buffer at its pixel is this close
    min_facing: float = 0.0  # a texel is back-facing when cos(normal, towards camera) <= this

    def __post_init__(self) -> None:
        if not self.depth_tolerance_m > 0:
            raise ValueError(f"depth_tolerance_m: expected > 0, got {self.depth_tolerance_m}")


@dataclass(frozen=True)
class TextureMap:
    """texture: (B, 3, R, R) float, image colour where each texel projects, 0 where not visible;
    visible: (B, R, R) bool, texels in the atlas, front-facing and unoccluded."""

    texture: torch.Tensor
    visible: torch.Tensor


def _texel_visibility(mapper, verts, K, image_size, occluders, config):
    """(B, R, R) bool visibility and (B, R, R, 2) pixel positions of every texel's surface point."""
    faces = mapper.faces
    scene_v, scene_f = verts, faces
    if occluders is not None:
        occ_v, occ_f = occluders
        check_shape("occluder verts", occ_v, (verts.shape[0], "Vo", 3))
        scene_v = torch.cat([verts, occ_v.to(verts.dtype)], dim=1)
        scene_f = torch.cat([faces, occ_f.long() + verts.shape[1]])
    frags = rasterize(scene_v.detach(), scene_f, K.detach(), image_size)
    points = mapper.mesh_to_map(verts.detach()).permute(0, 2, 3, 1)  # (B, R, R, 3), 0 off the atlas
    # Off-atlas texels get a harmless point in front of the camera (a NaN grid breaks grid_sample).
    points = torch.where(mapper.mask[..., None], points, points.new_tensor([0.0, 0.0, 1.0]))
    px = project(points.flatten(1, 2), K.detach()).view_as(points[..., :2])
    tri = verts.detach()[:, faces]
    normals = torch.linalg.cross(tri[:, :, 1] - tri[:, :, 0], tri[:, :, 2] - tri[:, :, 0], dim=-1)
    n_texel = normals[:, mapper.face_index.clamp(min=0)]  # (B, R, R, 3)
    facing = -(nnf.normalize(n_texel, dim=-1) * nnf.normalize(points, dim=-1)).sum(-1) > config.min_facing
    H, W = int(image_size[0]), int(image_size[1])
    col, row = px[..., 0].floor().long(), px[..., 1].floor().long()
    on_image = (col >= 0) & (col < W) & (row >= 0) & (row < H)
    b = torch.arange(verts.shape[0], device=verts.device)[:, None, None].expand_as(col)
    zbuf = frags.depth[b, row.clamp(0, H - 1), col.clamp(0, W - 1)]
    covered = frags.tri_id[b, row.clamp(0, H - 1), col.clamp(0, W - 1)] >= 0
    # The pixel must show this surface: not something nearer (occluded), nor something behind or
    # the background (a point on the silhouette edge that projects just off the hand).
    shown = covered & ((points[..., 2] - zbuf).abs() <= config.depth_tolerance_m)
    return mapper.mask & facing & on_image & shown, px


def texture_map(mapper: UVMapper, image: torch.Tensor, verts: torch.Tensor, K: torch.Tensor,
                occluders: tuple[torch.Tensor, torch.Tensor] | None = None,
                config: TextureConfig = TextureConfig()) -> TextureMap:
    """T(x_P) = I(u, v): the image sampled where each texel's surface point projects, if visible.

    Convention: bilinear image sampling at the projected point (``grid_sample``,
    ``align_corners=False``, pixel centres at j + 0.5 as ``uvmodel.render.project``). A texel is
    visible when its triangle faces the camera and the z-buffer of the hand (plus ``occluders``,
    e.g. the object) at the pixel it falls in is within the tolerance of its depth: the pixel shows
    this surface, not an occluder in front nor anything behind.

    Args:
        image: (B, 3, H, W) float in [0, 1].
        verts: (B, V, 3) float, metres, camera frame (the ground-truth hand).
        K: (B, 3, 3) float, intrinsics in pixels of ``image``.
        occluders: optional (verts (B, Vo, 3) metres camera frame, faces (Fo, 3) int).
        config: the visibility rule.

    Returns:
        TextureMap; the texture is differentiable in ``image``.
    """
    check_shape("image", image, ("B", 3, "H", "W"))
    check_shape("verts", verts, (image.shape[0], mapper.n_verts, 3))
    check_shape("K", K, (image.shape[0], 3, 3))
    H, W = image.shape[2:]
    visible, px = _texel_visibility(mapper, verts, K, (H, W), occluders, config)
    grid = torch.stack([2 * px[..., 0] / W - 1, 2 * px[..., 1] / H - 1], dim=-1).to(image.dtype)
    tex = nnf.grid_sample(image, grid, mode="bilinear", padding_mode="border", align_corners=False)
    return TextureMap(tex * visible[:, None].to(image.dtype), visible)
