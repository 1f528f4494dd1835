"""Named hand poses (flat, fist, pinch) as MANO-ordered axis-angle arrays, built from a model's rest geometry.

The flexion axis of every finger joint is derived from the model itself (bone direction x palm
normal), so the same angles give a fist on the open hand, on MANO and on either side; the left
hand's pose is the right one's mirror (axis-angle y and z negated) when its model is a mirror.
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from graspeval.assets.hand_model import HandModelData

__all__ = ["POSE_NAMES", "FINGER_JOINTS", "flexion_axes", "named_pose"]

POSE_NAMES = ("flat", "fist", "pinch")
# MANO joint ids of each finger's three joints, base to tip, and the row of its tip vertex in
# ``tip_vertex_ids`` (thumb, index, middle, ring, little).
FINGER_JOINTS = {
    "thumb": ((13, 14, 15), 0),
    "index": ((1, 2, 3), 1),
    "middle": ((4, 5, 6), 2),
    "ring": ((10, 11, 12), 3),
    "little": ((7, 8, 9), 4),
}
# Flexion angles in radians (base, middle, distal joint) per finger and pose; the thumb's angles
# are the starting point of a small solve that places its tip (see ``_place_thumb``).
_ANGLES = {
    "fist": {
        "thumb": (0.50, 0.40, 0.40),
        "index": (1.30, 1.55, 0.75),
        "middle": (1.35, 1.55, 0.75),
        "ring": (1.40, 1.50, 0.75),
        "little": (1.45, 1.45, 0.70),
    },
    "pinch": {
        "thumb": (0.50, 0.35, 0.35),
        "index": (0.70, 0.80, 0.45),
        "middle": (0.35, 0.45, 0.25),
        "ring": (0.30, 0.40, 0.25),
        "little": (0.25, 0.35, 0.20),
    },
}
# The thumb folds across the palm, towards the little finger, more than towards the palm normal.
_THUMB_ACROSS = 1.5
# Where the thumb tip goes, metres: in a pinch, this far from the index tip (tip pads touching);
# in a fist, this far out (along the palm normal) from the middle of the index and middle fingers'
# curled middle phalanges, on which the thumb rests.
_PINCH_GAP = 0.012
_FIST_THUMB_LIFT = 0.015


def _unit(v: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    if np.any(norm < 1e-12):
        raise ValueError("hand model: degenerate rest geometry (a bone or palm axis of zero length)")
    return v / norm


def _rest_geometry(model: HandModelData) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Rest joints (16, 3), tips (5, 3), palm normal (3,) pointing out of the palm, across (3,)."""
    joints = model.J_regressor @ model.v_template
    tips = model.v_template[model.tip_vertex_ids]
    index1, little1 = joints[FINGER_JOINTS["index"][0][0]], joints[FINGER_JOINTS["little"][0][0]]
    sign = 1.0 if model.side == "right" else -1.0  # mirroring a hand flips this cross product
    normal = _unit(sign * np.cross(index1 - joints[0], little1 - joints[0]))
    across = _unit(little1 - index1)
    return joints, tips, normal, across


def flexion_axes(model: HandModelData, thumb_across: float = 0.0) -> np.ndarray:
    """Unit axes about which a positive angle flexes each finger joint towards the palm.

    Args:
        model: the hand model (its rest vertices, regressor, tips and side are used).
        thumb_across: how much the thumb's flexion also sweeps it towards the little finger
            (0: straight towards the palm normal).

    Returns:
        (16, 3) float64 unit vectors in the model frame; row 0 (the wrist) is zero.
    """
    joints, tips, normal, across = _rest_geometry(model)
    axes = np.zeros((16, 3))
    for finger, (ids, tip_row) in FINGER_JOINTS.items():
        ends = [joints[ids[1]], joints[ids[2]], tips[tip_row]]
        target = normal if finger != "thumb" else _unit(normal + thumb_across * across)
        for joint, end in zip(ids, ends):
            axes[joint] = _unit(np.cross(_unit(end - joints[joint]), target))
    return axes


def _finger_chain(joints: np.ndarray, tips: np.ndarray, pose: np.ndarray, finger: str) -> np.ndarray:
    """Posed positions (4, 3) of a finger's three joints and tip under ``pose`` (wrist fixed).

    The tip is carried rigidly by the distal joint, as the tip vertex is (weight 1) in the models.
    """
    ids, tip_row = FINGER_JOINTS[finger]
    rest = np.vstack([joints[list(ids)], tips[tip_row]])
    out = [rest[0]]
    rot = np.eye(3)
    for k, joint in enumerate(ids):
        rot = rot @ Rotation.from_rotvec(pose[joint]).as_matrix()
        out.append(out[-1] + rot @ (rest[k + 1] - rest[k]))
    return np.array(out)


def _place_thumb(model: HandModelData, pose: np.ndarray, axes: np.ndarray, name: str) -> np.ndarray:
    """Solve the thumb's rotations (pose rows 13-15) so that its tip reaches the pose's target.

    The unknowns are expressed in a basis built from the model (the flexion axis and the thumb
    bone, signed by side), so the left hand's solution is the mirror of the right's.
    """
    joints, tips, normal, _ = _rest_geometry(model)
    sign = 1.0 if model.side == "right" else -1.0
    (base, middle, distal), _ = FINGER_JOINTS["thumb"]
    bone = _unit(joints[middle] - joints[base])
    basis = np.stack([axes[base], sign * bone, sign * _unit(np.cross(bone, axes[base]))])
    if name == "pinch":
        index = _finger_chain(joints, tips, pose, "index")[3]
    else:
        pip_dip = [_finger_chain(joints, tips, pose, f)[1:3].mean(axis=0) for f in ("index", "middle")]
        target = np.mean(pip_dip, axis=0) + _FIST_THUMB_LIFT * normal
    start = np.array([np.linalg.norm(pose[base]), 0.0, 0.0,
                      np.linalg.norm(pose[middle]), np.linalg.norm(pose[distal])])

    def thumb_pose(x: np.ndarray) -> np.ndarray:
        out = pose.copy()
        out[base] = x[:3] @ basis
        out[middle], out[distal] = x[3] * axes[middle], x[4] * axes[distal]
        return out

    def cost(x: np.ndarray) -> float:
        tip = _finger_chain(joints, tips, thumb_pose(x), "thumb")[3]
        miss = (np.linalg.norm(tip - index) - _PINCH_GAP) ** 2 if name == "pinch" else np.sum((tip - target) ** 2)
        return float(miss / 1e-4 + 1e-3 * np.sum((x - start) ** 2))  # cm^2, plus a weak pull to the start

    bounds = [(-1.5, 1.5)] * 3 + [(0.0, 1.3)] * 2
    best = minimize(cost, start, method="L-BFGS-B", bounds=bounds)
    return thumb_pose(best.x)


def named_pose(name: str, model: HandModelData) -> np.ndarray:
    """A named pose for ``model``.

    Args:
        name: one of ``POSE_NAMES``: ``flat`` (rest), ``fist`` (fingers curled into the palm, the
            thumb over the index and middle fingers), ``pinch`` (index tip and thumb tip touching).
        model: the hand model whose frame the axes are expressed in.

    Returns:
        axis_angle: (16, 3) float64, radians, MANO joint order, no global rotation.
    """
    if name not in POSE_NAMES:
        raise ValueError(f"pose: expected one of {list(POSE_NAMES)}, got {name!r}")
    return _named_pose_cached(name, model).copy()


@functools.lru_cache(maxsize=32)
def _named_pose_cached(name: str, model: HandModelData) -> np.ndarray:
    """``named_pose`` for one model object (hashed by identity; loaded models are cached too)."""
    pose = np.zeros((16, 3))
    if name == "flat":
        return pose
    axes = flexion_axes(model, _THUMB_ACROSS)
    for finger, angles in _ANGLES[name].items():
        for joint, angle in zip(FINGER_JOINTS[finger][0], angles):
            pose[joint] = angle * axes[joint]
    return _place_thumb(model, pose, axes, name)
