"""Hand vertex regions (finger pads, palm, parts) and the reduced finger-pose basis used by grasp synthesis."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from graspeval.assets.hand_model import HandModelData
from uvmodel.hand.poses import FINGER_JOINTS, flexion_axes, named_pose
from uvmodel.render import vertex_normals

__all__ = ["PART_NAMES", "HandRegions", "PoseBasis", "hand_regions", "pose_basis"]

# Digit parts in the order used for contact counting; "palm" is every vertex skinned mainly to the wrist.
PART_NAMES = ("thumb", "index", "middle", "ring", "little", "palm")
_THUMB_ACROSS = 1.5  # as in uvmodel.hand.poses: the thumb flexes across the palm
_PAD_COS = 0.5  # a distal-phalanx vertex is a pad when its rest normal is this close to the pad direction
_PALM_COS = 0.7
_PALM_X_M = (0.02, 0.085)  # metres along +x (wrist -> middle finger): the palm's central band


@dataclass(frozen=True, eq=False)
class HandRegions:
    """Vertex groups of a hand model (indices into its V vertices).

    pads: five (P_f,) int64 arrays, the palmar side of each distal phalanx (thumb, index, middle,
        ring, little). palm: (P,) int64, the palm's central palmar vertices.
    part: (V,) int64 digit part per vertex, an index into ``PART_NAMES``.
    palm_centre: (3,) float64 metres, rest frame, the mean of ``palm``.
    """

    pads: tuple[np.ndarray, ...]
    palm: np.ndarray
    part: np.ndarray
    palm_centre: np.ndarray


@dataclass(frozen=True, eq=False)
class PoseBasis:
    """Reduced finger pose, radians: 15 flexion angles, 4 spreads, and the thumb base's twist and opposition.

    flex_axes: (15, 3) the flexion axis of each finger joint (MANO joints 1..15).
    spread_axes: (4, 3) axes of the index, middle, ring, little base joints' sideways motion.
    thumb_basis: (2, 3) rows: the thumb base's bone axis (twist) and the cross of bone and flexion
        axis (opposition); with its flexion axis they make an orthonormal basis.
    thumb_rest: (2,) twist and opposition of the model's pinch pose (a natural opposition).
    closed_flex: (15,) flexion angles of a closed hand: the fingers' from the fist pose, the thumb's from
        the pinch pose (its tip meets the index finger).
    """

    flex_axes: torch.Tensor
    spread_axes: torch.Tensor
    thumb_basis: torch.Tensor
    thumb_rest: torch.Tensor
    closed_flex: torch.Tensor

    def axis_angle(self, flex: torch.Tensor, spread: torch.Tensor, thumb: torch.Tensor) -> torch.Tensor:
        """(B, 16, 3) MANO axis-angle with zero global rotation.

        flex: (B, 15) radians per joint 1..15; spread: (B, 4) radians; thumb: (B, 2) twist, opposition.
        """
        extra = torch.zeros_like(flex[..., None] * self.flex_axes)
        extra[:, _SPREAD_ROWS] = spread[..., None] * self.spread_axes
        extra[:, _THUMB_ROW] = thumb @ self.thumb_basis
        pose = flex[..., None] * self.flex_axes + extra
        return torch.cat([pose.new_zeros(pose.shape[0], 1, 3), pose], dim=1)


# Rows (joint - 1) of the base joints of index, middle, ring, little in the 15-joint finger pose.
_SPREAD_ROWS = [FINGER_JOINTS[f][0][0] - 1 for f in ("index", "middle", "ring", "little")]
_THUMB_ROW = FINGER_JOINTS["thumb"][0][0] - 1


def _rest_normals(model: HandModelData) -> np.ndarray:
    verts = torch.as_tensor(np.array(model.v_template), dtype=torch.float64)[None]
    return vertex_normals(verts, torch.as_tensor(np.array(model.faces_closed)).long())[0].numpy()


def hand_regions(model: HandModelData) -> HandRegions:
    """Pads, palm and digit parts of a right or left hand picked by position and normal in the rest frame."""
    verts = np.asarray(model.v_template)
    normals = _rest_normals(model)
    dominant = np.asarray(model.weights).argmax(axis=1)
    side = 1.0 if model.side == "right" else -1.0  # the thumb is on -z for the right hand
    palmar = np.array([0.0, -1.0, 0.0])
    part = np.full(len(verts), PART_NAMES.index("palm"), dtype=np.int64)
    pads = []
    for k, finger in enumerate(PART_NAMES[:5]):
        ids = FINGER_JOINTS[finger][0]
        part[np.isin(dominant, ids)] = k
        direction = palmar if finger != "thumb" else np.array([0.0, -1.0, 0.7 * side]) / np.hypot(1.0, 0.7)
        pad = np.flatnonzero((dominant == ids[2]) & (normals @ direction > _PAD_COS))
        if len(pad) == 0:
            raise ValueError(f"hand model {model.name!r}: no pad vertices found on the {finger}")
        pads.append(pad)
    palm = np.flatnonzero((dominant == 0) & (normals @ palmar > _PALM_COS)
                          & (verts[:, 0] > _PALM_X_M[0]) & (verts[:, 0] < _PALM_X_M[1]))
    if len(palm) == 0:
        raise ValueError(f"hand model {model.name!r}: no palm vertices found")
    return HandRegions(tuple(pads), palm, part, verts[palm].mean(axis=0))


def pose_basis(model: HandModelData, dtype: torch.dtype = torch.float32) -> PoseBasis:
    """The reduced finger-pose basis of ``model`` (axes from its rest geometry, see uvmodel.hand.poses)."""
    axes = flexion_axes(model, _THUMB_ACROSS)
    joints = np.asarray(model.J_regressor) @ np.asarray(model.v_template)
    sign = 1.0 if model.side == "right" else -1.0
    base, middle, _ = FINGER_JOINTS["thumb"][0]
    bone = joints[middle] - joints[base]
    bone /= np.linalg.norm(bone)
    opp = np.cross(bone, axes[base])
    thumb_basis = np.stack([sign * bone, sign * opp / np.linalg.norm(opp)])
    normal = np.array([0.0, -1.0, 0.0])  # palm normal in the rest frame: spreading turns about it
    spread_axes = np.stack([normal * sign] * 4)
    fist = named_pose("fist", model)[1:]
    pinch = named_pose("pinch", model)
    closed_flex = np.einsum("jk,jk->j", fist, axes[1:])
    thumb_rows = [j - 1 for j in FINGER_JOINTS["thumb"][0]]
    closed_flex[thumb_rows] = np.einsum("jk,jk->j", pinch[1:][thumb_rows], axes[1:][thumb_rows])
    as_t = lambda a: torch.as_tensor(np.ascontiguousarray(a), dtype=dtype)  # noqa: E731
    return PoseBasis(as_t(axes[1:]), as_t(spread_axes), as_t(thumb_basis), as_t(thumb_basis @ pinch[base]),
                     as_t(closed_flex))
