"""Anatomical joint frames, joint limits and a pose prior of a hand model, for fitting the hand layer (MANO Fit).

Convention: each finger joint's axis-angle is split into three components in a frame built from the model's
rest geometry: flexion (about ``uvmodel.hand.poses.flexion_axes``, positive towards the palm), spread (about
the axis orthogonal to the flexion axis and the bone: sideways for the four fingers) and twist (about the
bone). The components are the axis-angle's projections on those axes, which is exactly how the synthetic
grasps are built (``uvmodel.data.hand_regions.PoseBasis``: flexion + spread + thumb twist/opposition).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from graspeval.assets.hand_model import HandModelData
from uvmodel.hand.poses import FINGER_JOINTS, flexion_axes

__all__ = ["JointLimits", "PosePrior", "anatomical_angles", "joint_frames", "limit_excess", "prior_energy"]

_THUMB_ACROSS = 1.5  # as uvmodel.hand.poses and the grasp basis: the thumb flexes across the palm


@dataclass(frozen=True)
class JointLimits:
    """Bounds in radians of (flexion, spread, twist) per finger joint level (base, middle, distal), for the four
    fingers and the thumb. Wider than the synthetic grasps' own bounds (flexion -0.15..1.6 / 0..1.8 / 0..1.3,
    spread +-0.25, thumb twist +-0.6 and opposition +-0.9), so they bound the fit without biasing it there."""

    finger_lo: tuple[tuple[float, float, float], ...] = ((-0.5, -0.45, -0.3), (-0.2, -0.15, -0.15), (-0.3, -0.15, -0.15))
    finger_hi: tuple[tuple[float, float, float], ...] = ((1.8, 0.45, 0.3), (2.0, 0.15, 0.15), (1.6, 0.15, 0.15))
    thumb_lo: tuple[tuple[float, float, float], ...] = ((-0.8, -1.2, -1.0), (-0.4, -0.4, -0.4), (-0.4, -0.2, -0.2))
    thumb_hi: tuple[tuple[float, float, float], ...] = ((1.6, 1.2, 1.0), (1.3, 0.4, 0.4), (1.5, 0.2, 0.2))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi): (15, 3) float64 radians per MANO finger joint 1..15 and component (flexion, spread, twist)."""
        lo, hi = np.zeros((15, 3)), np.zeros((15, 3))
        for finger, (ids, _) in FINGER_JOINTS.items():
            src_lo, src_hi = (self.thumb_lo, self.thumb_hi) if finger == "thumb" else (self.finger_lo, self.finger_hi)
            for level, joint in enumerate(ids):
                lo[joint - 1], hi[joint - 1] = src_lo[level], src_hi[level]
        return lo, hi


@dataclass(frozen=True)
class PosePrior:
    """Zero-mean independent Gaussian on the anatomical angles (the flat hand is the mean): standard deviations in
    radians of flexion, spread and twist. The open hand ships no pose statistics (MANO's PCA prior needs MANO's
    files), so the prior is this simple one for every model; energy = sum over the 45 angles of (angle / std)^2."""

    std_flex: float = 1.0
    std_spread: float = 0.3
    std_twist: float = 0.3

    def stds(self) -> np.ndarray:
        return np.array([self.std_flex, self.std_spread, self.std_twist])


def joint_frames(model: HandModelData) -> np.ndarray:
    """(15, 3, 3) float64 orthonormal frames of MANO finger joints 1..15: rows flexion, spread, twist axes.

    Args:
        model: the hand model (rest vertices, regressor, tip ids and side are used).
    """
    flex = flexion_axes(model, _THUMB_ACROSS)
    joints = np.asarray(model.J_regressor) @ np.asarray(model.v_template)
    tips = np.asarray(model.v_template)[np.asarray(model.tip_vertex_ids)]
    frames = np.zeros((15, 3, 3))
    for finger, (ids, tip_row) in FINGER_JOINTS.items():
        ends = [joints[ids[1]], joints[ids[2]], tips[tip_row]]
        for joint, end in zip(ids, ends):
            bone = end - joints[joint]
            bone /= np.linalg.norm(bone)
            f = flex[joint]
            s = np.cross(bone, f)
            frames[joint - 1] = np.stack([f, s / np.linalg.norm(s), bone])
    return frames


def anatomical_angles(finger_axis_angle: torch.Tensor, frames: torch.Tensor) -> torch.Tensor:
    """Project finger axis-angles on the joint frames.

    Args:
        finger_axis_angle: (B, 15, 3) float, radians, MANO joints 1..15 in the model frame.
        frames: (15, 3, 3) float, ``joint_frames``.

    Returns:
        (B, 15, 3) radians: flexion, spread, twist.
    """
    return torch.einsum("jrk,bjk->bjr", frames, finger_axis_angle)


def limit_excess(angles: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    """(B,) rad^2: sum of squared excess of ``angles`` (B, 15, 3) beyond [lo, hi] (15, 3); 0 inside the limits."""
    return (torch.relu(lo - angles) ** 2 + torch.relu(angles - hi) ** 2).sum(dim=(1, 2))


def prior_energy(angles: torch.Tensor, stds: torch.Tensor) -> torch.Tensor:
    """(B,) unitless: sum of (angle / std)^2 over the 45 anatomical angles (``PosePrior``), stds (3,) radians."""
    return ((angles / stds) ** 2).sum(dim=(1, 2))
