"""Hand layer: linear blend skinning of the bundled open hand or a user's MANO model (torch)."""

from uvmodel.hand.layer import HandLayer, HandOutput
from uvmodel.hand.lbs import (
    SkinningResult,
    batch_rigid_transform,
    batch_rodrigues,
    blend_shapes,
    lbs,
    lbs_rotmat,
    pca_to_axis_angle,
    pose_features,
    vertices2joints,
)
from uvmodel.hand.poses import POSE_NAMES, named_pose

__all__ = [
    "HandLayer",
    "HandOutput",
    "POSE_NAMES",
    "SkinningResult",
    "batch_rigid_transform",
    "batch_rodrigues",
    "blend_shapes",
    "lbs",
    "lbs_rotmat",
    "named_pose",
    "pca_to_axis_angle",
    "pose_features",
    "vertices2joints",
]
