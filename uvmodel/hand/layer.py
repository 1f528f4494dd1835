"""HandLayer: a torch module holding a hand model's buffers and posing it with linear blend skinning."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from graspeval.assets.hand_model import MANO_TO_FREIHAND, HandModelData
from graspeval.assets.hands import load_hand_model
from uvmodel.checks import check_shape
from uvmodel.hand.lbs import lbs, lbs_rotmat, pca_to_axis_angle

__all__ = ["HandOutput", "HandLayer", "hand_layer_for"]

N_JOINTS = 16


@dataclass(frozen=True)
class HandOutput:
    """Posed hand: verts (B, V, 3) and joints (B, 21, 3, FreiHAND order), metres, model frame + transl."""

    verts: torch.Tensor
    joints: torch.Tensor


class HandLayer(torch.nn.Module):
    """Linear blend skinning of a hand model (the bundled open hand or a user's MANO files).

    Args:
        model: a name from ``graspeval.assets.KNOWN_HAND_MODELS`` or a ``HandModelData``.
        mano_dir: folder with MANO_RIGHT.pkl / MANO_LEFT.pkl for the mano-* models
            (default: UVGRASP_MANO_DIR).
        dtype: float dtype of the buffers and of the expected inputs.

    Convention: the model's own frame (see ``data.frame``), metres, radians; pose in MANO's native
    joint order; the global rotation (joint 0) turns the hand about the root joint, then ``transl``
    is added, as in MANO.
    """

    def __init__(self, model: str | HandModelData = "openhand-right", mano_dir: str | Path | None = None,
                 dtype: torch.dtype = torch.float32) -> None:
        super().__init__()
        data = model if isinstance(model, HandModelData) else load_hand_model(model, mano_dir)
        if not dtype.is_floating_point:
            raise ValueError(f"dtype: expected a floating point dtype, got {dtype}")
        self.data = data
        self.name = data.name

        def buffer(name: str, array: np.ndarray | None, kind: torch.dtype) -> None:
            self.register_buffer(name, None if array is None else torch.as_tensor(np.array(array), dtype=kind))

        buffer("v_template", data.v_template, dtype)
        buffer("shapedirs", data.shapedirs, dtype)
        buffer("posedirs", data.posedirs, dtype)
        buffer("J_regressor", data.J_regressor, dtype)
        buffer("lbs_weights", data.weights, dtype)
        buffer("hands_components", data.hands_components, dtype)
        buffer("hands_mean", data.hands_mean, dtype)
        buffer("tip_vertex_ids", data.tip_vertex_ids, torch.long)
        buffer("to_freihand", MANO_TO_FREIHAND, torch.long)
        self.parents = tuple(int(p) for p in data.parents)

    @property
    def dtype(self) -> torch.dtype:
        """Float dtype of the buffers (follows ``.to(dtype)``); inputs must have it too."""
        return self.v_template.dtype

    @property
    def n_shape(self) -> int:
        """S, the number of shape coefficients ``forward`` takes."""
        return int(self.shapedirs.shape[2])

    @property
    def n_verts(self) -> int:
        return int(self.v_template.shape[0])

    @property
    def faces(self) -> np.ndarray:
        """(F, 3) int32, open at the wrist."""
        return self.data.faces

    @property
    def faces_closed(self) -> np.ndarray:
        """(F2, 3) int32, wrist capped (watertight), same vertices."""
        return self.data.faces_closed

    def forward(self, axis_angle: torch.Tensor, betas: torch.Tensor | None = None,
                transl: torch.Tensor | None = None) -> HandOutput:
        """Pose the hand.

        Args:
            axis_angle: (B, 16, 3) float, radians, MANO joint order (0 = global rotation).
            betas: (B, S) float shape coefficients, or None for the mean shape.
            transl: (B, 3) float, metres, added after the global rotation, or None.

        Returns:
            HandOutput(verts (B, V, 3), joints (B, 21, 3) in the FreiHAND order), metres.
        """
        check_shape("axis_angle", axis_angle, ("B", N_JOINTS, 3), self.dtype)
        betas = self._checked_betas(betas, transl, axis_angle)
        result = lbs(betas, axis_angle, self.v_template, self.shapedirs, self.posedirs,
                     self.J_regressor, self.parents, self.lbs_weights)
        return self._output(result.verts, result.joints, transl)

    def forward_rotmat(self, rotmat: torch.Tensor, betas: torch.Tensor | None = None,
                       transl: torch.Tensor | None = None) -> HandOutput:
        """``forward`` with the joint rotations as matrices.

        Args:
            rotmat: (B, 16, 3, 3) float rotation matrices, MANO joint order (0 = global rotation).
            betas, transl: as ``forward``.
        """
        check_shape("rotmat", rotmat, ("B", N_JOINTS, 3, 3), self.dtype)
        betas = self._checked_betas(betas, transl, rotmat)
        result = lbs_rotmat(betas, rotmat, self.v_template, self.shapedirs, self.posedirs,
                            self.J_regressor, self.parents, self.lbs_weights)
        return self._output(result.verts, result.joints, transl)

    def _checked_betas(self, betas, transl, pose: torch.Tensor) -> torch.Tensor:
        batch = pose.shape[0]
        if betas is None:
            betas = pose.new_zeros(batch, self.n_shape)
        check_shape("betas", betas, (batch, self.n_shape), self.dtype)
        if transl is not None:
            check_shape("transl", transl, (batch, 3), self.dtype)
        return betas

    def _output(self, verts: torch.Tensor, joints: torch.Tensor, transl: torch.Tensor | None) -> HandOutput:
        joints = torch.cat([joints, verts[:, self.tip_vertex_ids]], dim=1)[:, self.to_freihand]
        if transl is not None:
            verts = verts + transl[:, None]
            joints = joints + transl[:, None]
        return HandOutput(verts=verts, joints=joints)

    def pca_to_axis_angle(self, pca: torch.Tensor, global_orient: torch.Tensor | None = None,
                          add_mean: bool = True) -> torch.Tensor:
        """Full pose from MANO PCA coefficients (mano-* models only).

        Args:
            pca: (B, K) float, K <= 45, coefficients of ``hands_components``.
            global_orient: (B, 3) float, radians, or None for no global rotation.
            add_mean: add ``hands_mean`` (MANO's default, ``flat_hand_mean=False``).

        Returns:
            axis_angle: (B, 16, 3) radians, ready for ``forward``.
        """
        if self.hands_components is None:
            raise ValueError(f"pca: the hand model {self.name!r} has no PCA components (hands_components)")
        check_shape("pca", pca, ("B", "K"), self.dtype)
        fingers = pca_to_axis_angle(pca, self.hands_components, self.hands_mean if add_mean else None)
        if global_orient is None:
            global_orient = pca.new_zeros(pca.shape[0], 3)
        check_shape("global_orient", global_orient, (pca.shape[0], 3), self.dtype)
        return torch.cat([global_orient[:, None], fingers], dim=1)


def hand_layer_for(data_model: str, hand_model: str | None = None, mano_dir: str | Path | None = None) -> HandLayer:
    """The float32 HandLayer a parametric baseline drives: ``hand_model`` when given, else MANO of the data's side
    when ``mano_dir`` is given, else the data's own topology (the bundled open hand)."""
    if hand_model is None:
        side = data_model.rsplit("-", 1)[-1]
        hand_model = f"mano-{side}" if mano_dir is not None else data_model
    try:
        return HandLayer(hand_model, mano_dir=mano_dir, dtype=torch.float32)
    except FileNotFoundError as exc:
        raise ValueError(str(exc)) from None
