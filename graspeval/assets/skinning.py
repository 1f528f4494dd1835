"""Linear blend skinning of a hand model in numpy: dataset ground truth (HO3D, DexYCB) from MANO parameters.

Convention: metres and radians; pose in MANO's native joint order (0 = global rotation about the
root joint), ``transl`` added after the rotation, as MANO (and ``uvmodel.hand.lbs``, its torch twin).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspeval.assets.hand_model import MANO_TO_FREIHAND, HandModelData

__all__ = ["SkinnedHand", "axis_angle_to_rotmat", "pca_to_axis_angle", "skin_hand"]

N_JOINTS = 16
_SMALL_ANGLE_SQ = 1e-12  # below this squared angle (rad^2) Rodrigues' coefficients use their limits


@dataclass(frozen=True)
class SkinnedHand:
    """Posed hands: verts (B, V, 3) and joints (B, 21, 3, FreiHAND order), float64, metres."""

    verts: np.ndarray
    joints: np.ndarray


def axis_angle_to_rotmat(axis_angle: np.ndarray) -> np.ndarray:
    """Rotation matrices from axis-angle vectors (Rodrigues).

    Args:
        axis_angle: (..., 3) float, radians (direction = axis, norm = angle).

    Returns:
        rotmat: (..., 3, 3) float64.
    """
    aa = np.asarray(axis_angle, dtype=np.float64)
    if aa.shape[-1:] != (3,):
        raise ValueError(f"axis_angle: expected shape (..., 3), got {aa.shape}")
    theta_sq = (aa * aa).sum(-1)
    small = theta_sq < _SMALL_ANGLE_SQ
    theta = np.sqrt(np.where(small, 1.0, theta_sq))
    a = np.where(small, 1.0, np.sin(theta) / theta)
    b = np.where(small, 0.5, (1.0 - np.cos(theta)) / np.where(small, 1.0, theta_sq))
    x, y, z = aa[..., 0], aa[..., 1], aa[..., 2]
    zero = np.zeros_like(x)
    k = np.stack([zero, -z, y, z, zero, -x, -y, x, zero], axis=-1).reshape(aa.shape[:-1] + (3, 3))
    return np.eye(3) + a[..., None, None] * k + b[..., None, None] * (k @ k)


def pca_to_axis_angle(pca: np.ndarray, model: HandModelData, add_mean: bool = True) -> np.ndarray:
    """Finger rotations from MANO PCA coefficients (DexYCB's ``pose_m``, manopth ``use_pca``).

    Args:
        pca: (B, K) float, K <= the model's number of components.
        model: a MANO model with ``hands_components`` (K_max, 45) and ``hands_mean`` (45,).
        add_mean: add ``hands_mean`` (MANO's ``flat_hand_mean=False``, DexYCB's setting).

    Returns:
        (B, 15, 3) float64, radians, the 15 finger joints in MANO order.
    """
    if model.hands_components is None:
        raise ValueError(f"pca: the hand model {model.name!r} has no PCA components (hands_components)")
    pca = np.asarray(pca, dtype=np.float64)
    if pca.ndim != 2 or pca.shape[1] > model.hands_components.shape[0]:
        raise ValueError(f"pca: expected shape (B, K) with K <= {model.hands_components.shape[0]}, got {pca.shape}")
    pose = pca @ model.hands_components[: pca.shape[1]]
    if add_mean and model.hands_mean is not None:
        pose = pose + model.hands_mean
    return pose.reshape(-1, 15, 3)


def _world_transforms(rotmats: np.ndarray, rest_joints: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """(B, J, 4, 4) transforms of rest-pose points to posed points, composed along the chain."""
    batch = rotmats.shape[0]
    rel = rest_joints.copy()
    rel[:, 1:] -= rest_joints[:, parents[1:]]
    local = np.zeros((batch, N_JOINTS, 4, 4))
    local[:, :, :3, :3] = rotmats
    local[:, :, :3, 3] = rel
    local[:, :, 3, 3] = 1.0
    world = np.empty_like(local)
    world[:, 0] = local[:, 0]
    for j in range(1, N_JOINTS):
        world[:, j] = world[:, parents[j]] @ local[:, j]
    out = world.copy()
    out[:, :, :3, 3] -= np.einsum("bjik,bjk->bji", world[:, :, :3, :3], rest_joints)
    return out


def skin_hand(model: HandModelData, axis_angle: np.ndarray, betas: np.ndarray | None = None,
              transl: np.ndarray | None = None) -> SkinnedHand:
    """Pose a hand model: shape blend, pose correctives, kinematic chain, skinning, translation.

    Args:
        model: the hand model (a user's MANO via ``load_hand_model('mano-right', mano_dir)``).
        axis_angle: (B, 16, 3) float, radians, MANO joint order, joint 0 the global rotation.
        betas: (B, S') float shape coefficients with S' <= S (missing ones are 0), or None.
        transl: (B, 3) float, metres, added last, or None.

    Returns:
        SkinnedHand: verts (B, V, 3) and joints (B, 21, 3) in the FreiHAND order (regressed
        joints plus the model's fingertip vertices), metres, the model's frame plus ``transl``.
    """
    aa = np.asarray(axis_angle, dtype=np.float64)
    if aa.ndim != 3 or aa.shape[1:] != (N_JOINTS, 3):
        raise ValueError(f"axis_angle: expected shape (B, {N_JOINTS}, 3), got {aa.shape}")
    batch = aa.shape[0]
    full = np.zeros((batch, model.n_shape))
    if betas is not None:
        betas = np.asarray(betas, dtype=np.float64)
        if betas.ndim != 2 or betas.shape[0] != batch or betas.shape[1] > model.n_shape:
            raise ValueError(f"betas: expected shape ({batch}, <= {model.n_shape}), got {betas.shape}")
        full[:, : betas.shape[1]] = betas
    v_shaped = model.v_template + np.einsum("bs,vcs->bvc", full, model.shapedirs)
    rest_joints = np.einsum("jv,bvc->bjc", model.J_regressor, v_shaped)
    rotmats = axis_angle_to_rotmat(aa)
    v_posed = v_shaped
    if model.posedirs is not None:
        feature = (rotmats[:, 1:] - np.eye(3)).reshape(batch, -1)
        v_posed = v_shaped + (feature @ model.posedirs.T).reshape(batch, -1, 3)
    transforms = _world_transforms(rotmats, rest_joints, model.parents)
    blended = np.einsum("vj,bjik->bvik", model.weights, transforms)
    verts = np.einsum("bvik,bvk->bvi", blended[:, :, :3, :3], v_posed) + blended[:, :, :3, 3]
    posed_joints = np.einsum("bjik,bjk->bji", transforms[:, :, :3, :3], rest_joints) + transforms[:, :, :3, 3]
    joints = np.concatenate([posed_joints, verts[:, model.tip_vertex_ids]], axis=1)[:, MANO_TO_FREIHAND]
    if transl is not None:
        transl = np.asarray(transl, dtype=np.float64)
        if transl.shape != (batch, 3):
            raise ValueError(f"transl: expected shape ({batch}, 3), got {transl.shape}")
        verts = verts + transl[:, None]
        joints = joints + transl[:, None]
    return SkinnedHand(verts=verts, joints=joints)
