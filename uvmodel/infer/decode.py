"""From RGB2UV's maps to a mesh: the object hint the network sees, the wrist depth by root mode, T^-1, contact."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from uvmodel.checks import check_shape
from uvmodel.uv.camera import UVDConfig, uvd_to_xyz
from uvmodel.uv.maps import contact_from_map

__all__ = ["DecodedHand", "decode_hand", "object_hint"]


def object_hint(object_centre: torch.Tensor, K: torch.Tensor, image_size: int) -> torch.Tensor:
    """What RGB2UV is told of the given object: its centre's normalised (u, v) in the crop and depth.

    Args:
        object_centre: (B, 3) float, metres, crop camera frame.
        K: (B, 3, 3) float, crop intrinsics in pixels. image_size: the crop side in pixels.

    Returns:
        (B, 3): u, v normalised as ``uvmodel.uv.camera`` (-1 and 1 the crop's edges), z in metres.
    """
    check_shape("object_centre", object_centre, ("B", 3))
    check_shape("K", K, (object_centre.shape[0], 3, 3))
    p = (K @ object_centre[:, :, None])[:, :, 0]
    uv = 2 * (p[:, :2] / p[:, 2:3].clamp(min=1e-6)) / image_size - 1
    return torch.cat([uv, object_centre[:, 2:]], dim=1)


@dataclass
class DecodedHand:
    """verts: (B, V, 3) metres, crop camera; contact: (B, V) bool; root_depth: (B,) metres, the depth used."""

    verts: torch.Tensor
    contact: torch.Tensor
    root_depth: torch.Tensor


def decode_hand(mapper, uv: torch.Tensor, contact_logits: torch.Tensor, root_offset: torch.Tensor,
                K: torch.Tensor, image_size: int, root: str, object_centre: torch.Tensor,
                gt_root_depth: torch.Tensor | None = None, uvd: UVDConfig = UVDConfig()) -> DecodedHand:
    """Mesh and contact from the network's maps.

    Args:
        mapper: the topology's ``UVMapper`` at the maps' resolution R.
        uv: (B, 3, R, R) predicted P. contact_logits: (B, 1, R, R). root_offset: (B,) metres.
        K: (B, 3, 3) crop intrinsics, pixels. image_size: crop side in pixels.
        root: "object" (wrist depth = object centre depth + root_offset) or "gt" (``gt_root_depth``).
        object_centre: (B, 3) metres, crop camera. gt_root_depth: (B,) metres, needed when root is "gt".
    """
    if root == "object":
        depth = object_centre[:, 2] + root_offset
    elif root == "gt":
        if gt_root_depth is None:
            raise ValueError("root='gt' needs the ground-truth wrist depth (gt_root_depth), got None")
        depth = gt_root_depth
    else:
        raise ValueError(f"root: expected 'object' or 'gt', got {root!r}")
    verts = uvd_to_xyz(mapper.map_to_mesh(uv), K, (image_size, image_size), depth, uvd)
    contact = contact_from_map(mapper, torch.sigmoid(contact_logits)[:, 0])
    return DecodedHand(verts, contact, depth)
