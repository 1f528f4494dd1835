"""What the dataset readers share: the split they return, frame and joint-order conversions, JSON loading."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from graspeval.assets.hand_model import MANO_TO_FREIHAND

__all__ = [
    "DatasetError",
    "DatasetSplit",
    "FREIHAND_TO_HO3D",
    "HO3D_TO_FREIHAND",
    "OPENGL_TO_OPENCV",
    "as_array",
    "load_json",
    "opengl_to_opencv_points",
    "opengl_to_opencv_pose",
    "read_xyz_verts_submission",
    "rodrigues",
]

# HO3D stores points in an OpenGL camera frame (y up, z backwards); OpenCV's is y down, z forward.
# The change is a rotation by pi about x (det +1), its own inverse.
OPENGL_TO_OPENCV = np.diag([1.0, -1.0, -1.0])
OPENGL_TO_OPENCV.setflags(write=False)
# HO3D's 21 joints are MANO's 16 (wrist; index, middle, little, ring, thumb) then the five tips
# thumb..little: exactly the array MANO_TO_FREIHAND indexes into.
HO3D_TO_FREIHAND = MANO_TO_FREIHAND
FREIHAND_TO_HO3D = np.argsort(MANO_TO_FREIHAND)
FREIHAND_TO_HO3D.setflags(write=False)


class DatasetError(ValueError):
    """A dataset folder or file that does not follow the published layout; the message names it."""


@dataclass(frozen=True, eq=False)
class DatasetSplit:
    """One split of a dataset, in graspeval's frames (OpenCV camera frame, metres, FreiHAND joint order).

    Attributes:
        dataset: ``freihand``, ``ho3d`` or ``dexycb``. split: the split's name.
        sample_id: (N,) str, ``<dataset>/<split>/<dataset's own id>``.
        image_path: N paths of the RGB images (not opened by the reader).
        K: (N, 3, 3) float64 camera intrinsics (pixels), for the OpenCV frame.
        joints: (N, 21, 3) float64, metres, or None (HO3D's evaluation split).
        verts: (N, 778, 3) float64, metres, MANO topology, or None (no MANO given).
        hand_model: ``mano-right`` / ``mano-left`` for the vertices, or None without them.
        object_id: (N,) str or None (FreiHAND). object_pose: (N, 4, 4) float64 model -> camera, or None.
        side: (N,) str, ``right`` / ``left``.
        extra: per-sample arrays a reader keeps besides (HO3D evaluation: ``root_joint`` (N, 3) metres,
            ``hand_bbox`` (N, 4) pixels).
        skipped: dataset id -> reason, for samples the reader left out (e.g. frames without a hand).
    """

    dataset: str
    split: str
    sample_id: np.ndarray
    image_path: tuple[Path, ...]
    K: np.ndarray
    joints: np.ndarray | None
    verts: np.ndarray | None
    hand_model: str | None
    object_id: np.ndarray | None
    object_pose: np.ndarray | None
    side: np.ndarray
    extra: Mapping[str, np.ndarray] = field(default_factory=dict)
    skipped: Mapping[str, str] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.sample_id.shape[0])

    def hand_set_arrays(self) -> dict[str, Any]:
        """Keyword arguments of ``graspeval.io.write_hand_set`` (full, hand-only or joints-only file)."""
        if self.joints is None and self.verts is None:
            raise DatasetError(f"{self.dataset} {self.split}: no hand annotations (joints or vertices) to write")
        out: dict[str, Any] = {"sample_id": self.sample_id, "hand_joints": self.joints}
        if self.verts is not None:
            out |= {"hand_verts": self.verts, "hand_model": self.hand_model}
        if self.object_id is not None:
            out |= {"object_id": self.object_id, "object_pose": self.object_pose}
        return out


def load_json(path: Path, what: str) -> Any:
    """A JSON file of the dataset; DatasetError naming it when missing or unreadable."""
    if not path.is_file():
        raise DatasetError(f"{path}: missing ({what})")
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except (OSError, json.JSONDecodeError) as err:
        raise DatasetError(f"{path}: cannot read it as JSON ({err})") from err


def as_array(value: Any, shape: tuple, where: str) -> np.ndarray:
    """``value`` as float64 of exactly ``shape`` (None entries match any size); DatasetError otherwise."""
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise DatasetError(f"{where}: expected numbers of shape {shape}, got {type(value).__name__} ({err})") from None
    if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape)):
        wanted = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise DatasetError(f"{where}: expected shape {wanted}, got {a.shape}")
    return a


def opengl_to_opencv_points(points: np.ndarray) -> np.ndarray:
    """(..., 3) points from the OpenGL camera frame to OpenCV's (y and z negated); also the inverse."""
    return np.asarray(points, dtype=np.float64) @ OPENGL_TO_OPENCV


def rodrigues(axis_angle: np.ndarray) -> np.ndarray:
    """(3,) or (3, 1) axis-angle (radians, OpenCV's Rodrigues vector) -> (3, 3) rotation matrix."""
    from graspeval.assets.skinning import axis_angle_to_rotmat

    return axis_angle_to_rotmat(np.asarray(axis_angle, dtype=np.float64).reshape(3))


def opengl_to_opencv_pose(rotmat: np.ndarray, transl: np.ndarray) -> np.ndarray:
    """(4, 4) object model -> OpenCV camera transform from a model -> OpenGL camera rotation (3, 3) and translation (3,)."""
    pose = np.eye(4)
    pose[:3, :3] = OPENGL_TO_OPENCV @ rotmat
    pose[:3, 3] = OPENGL_TO_OPENCV @ np.asarray(transl, dtype=np.float64).reshape(3)
    return pose


def read_xyz_verts_submission(path: str | Path, what: str) -> tuple[np.ndarray, np.ndarray]:
    """The ``[xyz_list, verts_list]`` of a leaderboard pred.json (FreiHAND's and HO3D's layout), as stored.

    Returns joints (N, 21, 3) and verts (N, V, 3) float64, in the file's frame and joint order.
    """
    path = Path(path)
    doc = load_json(path, f"{what} submission")
    if not isinstance(doc, list) or len(doc) != 2 or len(doc[0]) != len(doc[1]):
        raise DatasetError(f"{path}: expected [xyz_list, verts_list] of equal lengths ({what} pred.json)")
    n = len(doc[0])
    return as_array(doc[0], (n, 21, 3), f"{path}: xyz_list"), as_array(doc[1], (n, None, 3), f"{path}: verts_list")
