"""Linear blend skinning as pure torch functions: Rodrigues, blend shapes, joint regression, kinematic chain.

Convention: metres and radians; joints in the model's kinematic order (MANO's native order for the
hands here); each joint's rotation is expressed in the rest frame and composed along the chain,
so the root rotation turns the whole hand about the root joint.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import torch

from uvmodel.checks import check_shape

__all__ = [
    "SkinningResult",
    "batch_rodrigues",
    "blend_shapes",
    "vertices2joints",
    "pose_features",
    "batch_rigid_transform",
    "lbs",
    "lbs_rotmat",
    "pca_to_axis_angle",
]

# Below this squared angle (radians^2) Rodrigues' coefficients come from their Taylor series,
# which keeps values and gradients exact at and near zero rotation.
_SMALL_ANGLE_SQ = 1e-6


@dataclass(frozen=True)
class SkinningResult:
    """Output of ``lbs``: posed vertices, posed joints and each joint's world transform."""

    verts: torch.Tensor  # (B, V, 3) metres
    joints: torch.Tensor  # (B, J, 3) metres
    transforms: torch.Tensor  # (B, J, 4, 4) rest frame -> posed frame, about each rest joint


def _skew(v: torch.Tensor) -> torch.Tensor:
    """(B, 3) -> (B, 3, 3) cross-product matrices."""
    zero = torch.zeros_like(v[:, 0])
    x, y, z = v.unbind(dim=1)
    return torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], dim=1).view(-1, 3, 3)


def batch_rodrigues(axis_angle: torch.Tensor) -> torch.Tensor:
    """Rotation matrices from axis-angle vectors.

    R = I + a K + b K^2 with K the cross-product matrix of the (unnormalised) vector,
    a = sin(t)/t and b = (1 - cos t)/t^2; both come from Taylor series for tiny t, so the result
    is exact and differentiable at zero rotation.

    Args:
        axis_angle: (B, 3) float, radians (direction = axis, norm = angle).

    Returns:
        rotmat: (B, 3, 3), same dtype and device.
    """
    check_shape("axis_angle", axis_angle, ("B", 3))
    theta_sq = (axis_angle * axis_angle).sum(dim=1)
    small = theta_sq < _SMALL_ANGLE_SQ
    safe_sq = torch.where(small, torch.ones_like(theta_sq), theta_sq)
    theta = torch.sqrt(safe_sq)
    a = torch.where(small, 1.0 - theta_sq / 6.0 + theta_sq**2 / 120.0, torch.sin(theta) / theta)
    half_sin = torch.sin(0.5 * theta)
    b = torch.where(small, 0.5 - theta_sq / 24.0 + theta_sq**2 / 720.0, 2.0 * half_sin**2 / safe_sq)
    k = _skew(axis_angle)
    eye = torch.eye(3, dtype=axis_angle.dtype, device=axis_angle.device).expand_as(k)
    return eye + a[:, None, None] * k + b[:, None, None] * (k @ k)


def blend_shapes(betas: torch.Tensor, shapedirs: torch.Tensor) -> torch.Tensor:
    """Per-vertex shape offsets.

    Args:
        betas: (B, S) float, shape coefficients (unitless).
        shapedirs: (V, 3, S) float, metres per unit beta.

    Returns:
        (B, V, 3) offsets, metres.
    """
    return torch.einsum("bs,vcs->bvc", betas, shapedirs)


def vertices2joints(J_regressor: torch.Tensor, vertices: torch.Tensor) -> torch.Tensor:
    """Joints as fixed linear combinations of vertices.

    Args:
        J_regressor: (J, V) float.
        vertices: (B, V, 3) float, metres.

    Returns:
        (B, J, 3) joints, metres.
    """
    return torch.einsum("jv,bvc->bjc", J_regressor, vertices)


def pose_features(rotmats: torch.Tensor) -> torch.Tensor:
    """MANO's 'lrotmin' pose feature: (R - I) of every non-root joint, row-major.

    Args:
        rotmats: (B, J, 3, 3) rotation matrices.

    Returns:
        (B, (J - 1) * 9) features; zero at the rest pose.
    """
    eye = torch.eye(3, dtype=rotmats.dtype, device=rotmats.device)
    return (rotmats[:, 1:] - eye).flatten(start_dim=1)


def batch_rigid_transform(
    rotmats: torch.Tensor, joints: torch.Tensor, parents: Sequence[int]
) -> tuple[torch.Tensor, torch.Tensor]:
    """Compose local joint rotations along the kinematic chain.

    Args:
        rotmats: (B, J, 3, 3) local rotations (in the rest frame).
        joints: (B, J, 3) rest joint positions, metres.
        parents: J ints, -1 for the root, parents[j] < j.

    Returns:
        posed_joints: (B, J, 3), metres.
        transforms: (B, J, 4, 4) mapping rest-pose points to posed points for each joint.
    """
    n_joints = joints.shape[1]
    rel = joints.clone()
    rel[:, 1:] = joints[:, 1:] - joints[:, list(parents[1:])]
    local = torch.cat([rotmats, rel[..., None]], dim=3)  # (B, J, 3, 4)
    bottom = torch.zeros_like(local[:, :, :1, :])
    bottom[..., 3] = 1.0
    local = torch.cat([local, bottom], dim=2)  # (B, J, 4, 4)
    chain = [local[:, 0]]
    for j in range(1, n_joints):
        chain.append(chain[parents[j]] @ local[:, j])
    world = torch.stack(chain, dim=1)
    posed_joints = world[:, :, :3, 3]
    # subtract the rotated rest joint so that each transform acts on rest-pose coordinates
    offset = torch.einsum("bjik,bjk->bji", world[:, :, :3, :3], joints)
    transforms = world.clone()
    transforms[:, :, :3, 3] = posed_joints - offset
    return posed_joints, transforms


def lbs(
    betas: torch.Tensor,
    axis_angle: torch.Tensor,
    v_template: torch.Tensor,
    shapedirs: torch.Tensor,
    posedirs: torch.Tensor | None,
    J_regressor: torch.Tensor,
    parents: Sequence[int],
    lbs_weights: torch.Tensor,
) -> SkinningResult:
    """Shape blend, joint regression, pose correctives, kinematic chain and skinning.

    Args:
        betas: (B, S) float, shape coefficients.
        axis_angle: (B, J, 3) float, radians, local joint rotations (joint 0 = global rotation
            about the root joint).
        v_template: (V, 3) float, metres.
        shapedirs: (V, 3, S) float, metres per unit beta.
        posedirs: (V * 3, (J - 1) * 9) float, metres per unit of ``pose_features``, or None.
        J_regressor: (J, V) float.
        parents: J ints, -1 for the root.
        lbs_weights: (V, J) float, rows sum to 1.

    Returns:
        SkinningResult with verts (B, V, 3) and joints (B, J, 3) in metres (no translation).
    """
    batch, n_joints = axis_angle.shape[:2]
    rotmats = batch_rodrigues(axis_angle.reshape(-1, 3)).view(batch, n_joints, 3, 3)
    return lbs_rotmat(betas, rotmats, v_template, shapedirs, posedirs, J_regressor, parents, lbs_weights)


def lbs_rotmat(
    betas: torch.Tensor,
    rotmats: torch.Tensor,
    v_template: torch.Tensor,
    shapedirs: torch.Tensor,
    posedirs: torch.Tensor | None,
    J_regressor: torch.Tensor,
    parents: Sequence[int],
    lbs_weights: torch.Tensor,
) -> SkinningResult:
    """``lbs`` with the local joint rotations given as matrices (a network's 6D output, no axis-angle).

    Args:
        rotmats: (B, J, 3, 3) float, local joint rotations (joint 0 = global rotation about the root joint).
        the others: as ``lbs``.
    """
    batch = rotmats.shape[0]
    v_shaped = v_template + blend_shapes(betas, shapedirs)
    rest_joints = vertices2joints(J_regressor, v_shaped)
    v_posed = v_shaped
    if posedirs is not None:
        v_posed = v_shaped + (pose_features(rotmats) @ posedirs.T).view(batch, -1, 3)
    posed_joints, transforms = batch_rigid_transform(rotmats, rest_joints, parents)
    blended = torch.einsum("vj,bjik->bvik", lbs_weights, transforms)  # (B, V, 4, 4)
    verts = torch.einsum("bvik,bvk->bvi", blended[:, :, :3, :3], v_posed) + blended[:, :, :3, 3]
    return SkinningResult(verts=verts, joints=posed_joints, transforms=transforms)


def pca_to_axis_angle(coeffs: torch.Tensor, components: torch.Tensor, mean: torch.Tensor | None) -> torch.Tensor:
    """Finger rotations from MANO's PCA coefficients.

    Args:
        coeffs: (B, K) float, PCA coefficients, K <= the number of components.
        components: (K_max, 45) float, rows are the PCA basis (MANO ``hands_components``).
        mean: (45,) float, radians, added to the result (MANO ``hands_mean``), or None (flat mean).

    Returns:
        (B, 15, 3) axis-angle of the 15 finger joints, radians.
    """
    if coeffs.ndim != 2 or coeffs.shape[1] > components.shape[0]:
        raise ValueError(
            f"coeffs: expected shape (B, K) with K <= {components.shape[0]}, got {tuple(coeffs.shape)}"
        )
    pose = coeffs @ components[: coeffs.shape[1]]
    if mean is not None:
        pose = pose + mean
    return pose.view(-1, 15, 3)
