"""From RGB2UV's maps to a mesh: the object hint the network sees, the wrist depth by root mode, T^-1, contact;
and a whole batch of crops through the network and back to numpy meshes (``decode_batch``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from uvmodel.checks import check_shape
from uvmodel.uv.camera import UVDConfig, uvd_to_xyz
from uvmodel.uv.maps import contact_from_map

__all__ = ["DecodedHand", "decode_batch", "decode_hand", "object_hint", "wrist_depth"]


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


def wrist_depth(root: str, object_centre: torch.Tensor, root_offset: torch.Tensor,
                gt_root_depth: torch.Tensor | None = None) -> torch.Tensor:
    """(B,) wrist depth in metres: "object" = the object centre's depth (B, 3) + the predicted offset (B,);
    "gt" = ``gt_root_depth`` (B,). Shared by RGB2UV's and MANO CNN's decoding."""
    if root == "object":
        return object_centre[:, 2] + root_offset
    if root == "gt":
        if gt_root_depth is None:
            raise ValueError("root='gt' needs the ground-truth wrist depth (gt_root_depth), got None")
        return gt_root_depth
    raise ValueError(f"root: expected 'object' or 'gt', got {root!r}")


def decode_hand(mapper, uv: torch.Tensor, contact_logits: torch.Tensor, root_offset: torch.Tensor,
                K: torch.Tensor, image_size: int, root: str, object_centre: torch.Tensor,
                gt_root_depth: torch.Tensor | None = None, uvd: UVDConfig = UVDConfig(),
                contact_threshold: float = 0.5) -> DecodedHand:
    """Mesh and contact from the network's maps.

    Args:
        mapper: the topology's ``UVMapper`` at the maps' resolution R.
        uv: (B, 3, R, R) predicted P. contact_logits: (B, 1, R, R). root_offset: (B,) metres.
        K: (B, 3, 3) crop intrinsics, pixels. image_size: crop side in pixels.
        root: "object" (wrist depth = object centre depth + root_offset) or "gt" (``gt_root_depth``).
        object_centre: (B, 3) metres, crop camera. gt_root_depth: (B,) metres, needed when root is "gt".
        contact_threshold: a vertex is in contact when its sampled contact probability is at least this.
    """
    depth = wrist_depth(root, object_centre, root_offset, gt_root_depth)
    verts = uvd_to_xyz(mapper.map_to_mesh(uv), K, (image_size, image_size), depth, uvd)
    contact = contact_from_map(mapper, torch.sigmoid(contact_logits)[:, 0], contact_threshold)
    return DecodedHand(verts, contact, depth)


def decode_batch(model, mapper, topology, image, K, centre, root: str, gt_root) -> dict[str, np.ndarray]:
    """RGB2UV on one batch of crops, decoded: numpy verts (B, V, 3) and joints (B, 21, 3) float64 metres, contact
    (B, V) bool, root_depth (B,), uv, contact_prob, texture maps and K_crop (see ``uvmodel.infer.predict.Prediction``).

    Args:
        model: an ``RGB2UV`` (called as ``model(image, object_hint)``; contact at its ``contact_threshold``).
            mapper: its topology's ``UVMapper`` at R.
        topology: the ``graspeval`` hand topology (joints from vertices). image: (B, 3, S, S) crops in [0, 1].
        K: (B, 3, 3) crop intrinsics, pixels. centre: (B, 3) object centre, metres, crop camera.
        root, gt_root: as ``decode_hand``.
    """
    S = model.config.image_size
    out = model(image, object_hint(centre, K, S))
    hand = decode_hand(mapper, out.uv, out.contact_logits, out.root_offset, K, S, root, centre, gt_root,
                       contact_threshold=model.contact_threshold)
    verts = hand.verts.double().cpu().numpy()
    return {"verts": verts, "joints": topology.joints_from_vertices(verts), "contact": hand.contact.cpu().numpy(),
            "root_depth": hand.root_depth.cpu().numpy(), "uv": out.uv.cpu().numpy(),
            "contact_prob": torch.sigmoid(out.contact_logits).cpu().numpy(), "texture": out.texture.cpu().numpy(),
            "K_crop": K.cpu().numpy()}
