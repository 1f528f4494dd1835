"""Camera transform T: camera-frame points <-> normalised (u, v, d) of the UV coordinate map, and T^-1."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from uvmodel.checks import check_shape

__all__ = ["UVDConfig", "estimate_root_depth", "uvd_to_xyz", "xyz_to_uvd"]


@dataclass(frozen=True)
class UVDConfig:
    """Normalisation of the coordinate map P the network sees.

    depth_scale_m: metres per unit of d; d = (z - z_root) / depth_scale_m. A hand reaches about
        0.2 m from its wrist, so d stays in [-1, 1].
    """

    depth_scale_m: float = 0.2

    def __post_init__(self) -> None:
        if not self.depth_scale_m > 0:
            raise ValueError(f"depth_scale_m: expected > 0, got {self.depth_scale_m}")


def _check_common(points, K, image_size, root_depth, points_name):
    check_shape(points_name, points, ("B", "N", 3))
    B = points.shape[0]
    check_shape("K", K, (B, 3, 3))
    check_shape("root_depth", root_depth, (B,))
    if len(image_size) != 2 or min(int(s) for s in image_size) <= 0:
        raise ValueError(f"image_size: expected (H, W) with H, W > 0, got {tuple(image_size)}")
    return int(image_size[0]), int(image_size[1])


def xyz_to_uvd(xyz: torch.Tensor, K: torch.Tensor, image_size: tuple[int, int], root_depth: torch.Tensor,
               config: UVDConfig = UVDConfig()) -> torch.Tensor:
    """T: camera-frame points to the normalised (u, v, d) stored in the coordinate map P.

    Convention: OpenCV camera (x right, y down, z forward); pixel coordinates as
    ``uvmodel.render.project`` (pixel (row i, column j) covers [j, j+1) x [i, i+1)); then
    u = 2 x_px / W - 1 and v = 2 y_px / H - 1 (``align_corners=False``: -1 and 1 are the outer
    image edges, v grows downwards like the image rows), d = (z - root_depth) / depth_scale_m.

    Args:
        xyz: (B, N, 3) float, metres, camera frame, z > 0.
        K: (B, 3, 3) float, intrinsics in pixels of the image the network sees (the crop).
        image_size: (H, W) pixels of that image.
        root_depth: (B,) float, metres, camera z of the wrist joint.
        config: the depth scale.

    Returns:
        (B, N, 3) normalised (u, v, d); differentiable in ``xyz``, ``K`` and ``root_depth``.
    """
    H, W = _check_common(xyz, K, image_size, root_depth, "xyz")
    p = xyz @ K.transpose(1, 2)
    px = p[..., :2] / p[..., 2:3]
    size = xyz.new_tensor([W, H])
    d = (xyz[..., 2] - root_depth[:, None]) / config.depth_scale_m
    return torch.cat([2 * px / size - 1, d[..., None]], dim=-1)


def uvd_to_xyz(uvd: torch.Tensor, K: torch.Tensor, image_size: tuple[int, int], root_depth: torch.Tensor,
               config: UVDConfig = UVDConfig()) -> torch.Tensor:
    """T^-1: normalised (u, v, d) back to camera-frame points (conventions of ``xyz_to_uvd``).

    Needs the wrist depth: the ground-truth one under the benchmark protocol (the object pose is
    given in the camera frame, so is the scene's depth), ``estimate_root_depth`` otherwise.

    Args:
        uvd: (B, N, 3) float, normalised.
        K: (B, 3, 3) float, intrinsics in pixels.
        image_size: (H, W) pixels.
        root_depth: (B,) float, metres.
        config: the depth scale used by ``xyz_to_uvd``.

    Returns:
        (B, N, 3) metres, camera frame; differentiable in all tensors.
    """
    H, W = _check_common(uvd, K, image_size, root_depth, "uvd")
    size = uvd.new_tensor([W, H])
    px = (uvd[..., :2] + 1) * size / 2
    z = uvd[..., 2] * config.depth_scale_m + root_depth[:, None]
    homog = torch.cat([px, torch.ones_like(px[..., :1])], dim=-1)
    rays = homog @ torch.linalg.inv(K).transpose(1, 2)  # K^-1 [x_px, y_px, 1] (one 3x3 inverse per sample:
    # several times faster than a batched solve against N right-hand sides, forward and backward)
    return rays * (z / rays[..., 2])[..., None]


def estimate_root_depth(uvd: torch.Tensor, K: torch.Tensor, image_size: tuple[int, int], edges: torch.Tensor,
                        rest_length_sq: torch.Tensor, config: UVDConfig = UVDConfig()) -> torch.Tensor:
    """Wrist depth that gives the mesh its known size: sum of squared edge lengths = the rest one.

    Each back-projected point is a_i (z_root + dz_i) with a_i = K^-1 [x, y, 1] / (row 3), so an edge
    is p z_root + q and the condition is the quadratic |p|^2 z^2 + 2 p.q z + |q|^2 = L^2, solved
    for its larger root. Exact when the edges keep their rest lengths (poses bend, LBS barely
    stretches).

    Args:
        uvd: (B, N, 3) float, normalised (u, v, d).
        K: (B, 3, 3) float, intrinsics in pixels.
        image_size: (H, W) pixels.
        edges: (E, 2) long, point index pairs (the mesh edges).
        rest_length_sq: (B,) float, metres^2, the sum of squared edge lengths of the hand's shape.
        config: the depth scale.

    Returns:
        (B,) metres.
    """
    check_shape("edges", edges, ("E", 2))
    check_shape("rest_length_sq", rest_length_sq, (uvd.shape[0],))
    ones = uvd.new_ones(uvd.shape[0])
    # With root depth 0 and depth scale folded in, T^-1 gives a_i dz_i; with d = 0, z = 1 gives a_i.
    flat = torch.cat([uvd[..., :2], torch.zeros_like(uvd[..., 2:])], dim=-1)
    a = uvd_to_xyz(flat, K, image_size, ones, config)
    q_pts = a * (uvd[..., 2:] * config.depth_scale_m)
    p = a[:, edges[:, 0]] - a[:, edges[:, 1]]
    q = q_pts[:, edges[:, 0]] - q_pts[:, edges[:, 1]]
    pa, pb, pc = (p * p).sum((1, 2)), 2 * (p * q).sum((1, 2)), (q * q).sum((1, 2)) - rest_length_sq
    disc = (pb * pb - 4 * pa * pc).clamp(min=0)
    return (-pb + disc.sqrt()) / (2 * pa)
