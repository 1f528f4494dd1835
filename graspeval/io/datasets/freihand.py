"""FreiHAND: the published layout read into graspeval's frames, and its leaderboard submission format.

Layout (Zimmermann et al. 2019, the freihand toolkit): ``training_{K,mano,xyz,scale,verts}.json`` and
``evaluation_{K,scale,xyz,verts}.json`` at the root (one entry per sample), images
``{training,evaluation}/rgb/%08d.jpg`` (224x224; the 32,560 training samples come in 4 appearance
versions, version v of sample i is image i + v * 32560). Points are metres in the OpenCV camera
frame, joints in the FreiHAND order (this project's), vertices in MANO's topology: no MANO file is
needed. No object. Submission ``pred.json``: ``[xyz_list, verts_list]`` in the split's order, metres.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from graspeval.io.datasets.common import DatasetError, DatasetSplit, as_array, load_json, read_xyz_verts_submission

__all__ = [
    "FREIHAND_SPLITS",
    "IMAGE_SIZE",
    "N_TRAINING",
    "freihand_index",
    "read_freihand",
    "read_freihand_submission",
    "write_freihand_submission",
]

FREIHAND_SPLITS = ("training", "evaluation")
N_TRAINING = 32560  # unique training samples; each has 4 appearance versions
N_VERSIONS = 4
IMAGE_SIZE = (224, 224)  # width, height in pixels
N_MANO_VERTS = 778


def freihand_index(sample_id: str) -> int:
    """The dataset index in a ``freihand/<split>/%08d`` sample id; ValueError for any other id."""
    parts = str(sample_id).split("/")
    if len(parts) != 3 or parts[0] != "freihand" or parts[1] not in FREIHAND_SPLITS or not parts[2].isdigit():
        raise ValueError(f"sample_id: expected 'freihand/<training|evaluation>/<8 digits>', got {sample_id!r}")
    return int(parts[2])


def read_freihand(root: str | Path, split: str = "evaluation", version: int = 0) -> DatasetSplit:
    """Read one FreiHAND split.

    Args:
        root: the folder holding ``<split>_*.json`` and ``<split>/rgb/``.
        split: ``training`` or ``evaluation``.
        version: training appearance version 0..3 (which image each sample points to).

    Returns:
        DatasetSplit with K (N, 3, 3), joints (N, 21, 3) and verts (N, 778, 3) metres, OpenCV frame;
        hand_model ``mano-right``; no object. Raises DatasetError naming a missing or malformed file.
    """
    root = Path(root)
    if split not in FREIHAND_SPLITS:
        raise DatasetError(f"split: expected one of {list(FREIHAND_SPLITS)}, got {split!r}")
    if not 0 <= version < (N_VERSIONS if split == "training" else 1):
        raise DatasetError(f"version: expected 0..{N_VERSIONS - 1} for training, 0 for evaluation, got {version}")
    ks = load_json(root / f"{split}_K.json", "camera intrinsics")
    n = len(ks)
    arrays = {"K": as_array(ks, (n, 3, 3), str(root / f"{split}_K.json"))}
    for key, shape in (("xyz", (n, 21, 3)), ("verts", (n, N_MANO_VERTS, 3))):
        path = root / f"{split}_{key}.json"
        value = load_json(path, f"{key} annotations (the evaluation ones came with the 2020 release)")
        if len(value) != n:
            raise DatasetError(f"{path}: expected {n} entries (as {split}_K.json), got {len(value)}")
        arrays[key] = as_array(value, shape, str(path))
    offset = version * N_TRAINING if split == "training" else 0
    images = tuple(root / split / "rgb" / f"{i + offset:08d}.jpg" for i in range(n))
    return DatasetSplit(
        dataset="freihand", split=split, sample_id=np.array([f"freihand/{split}/{i:08d}" for i in range(n)]),
        image_path=images, K=arrays["K"], joints=arrays["xyz"], verts=arrays["verts"], hand_model="mano-right",
        object_id=None, object_pose=None, side=np.full(n, "right"))


def read_freihand_submission(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """A FreiHAND ``pred.json``: ``[xyz_list, verts_list]``.

    Returns:
        joints (N, 21, 3) and verts (N, V, 3) float64, metres, in the split's order.
    """
    joints, verts = read_xyz_verts_submission(path, "FreiHAND")
    return joints, verts


def _lists(array: np.ndarray) -> list[Any]:
    return np.asarray(array, dtype=np.float64).tolist()


def write_freihand_submission(path: str | Path, sample_id: Sequence[str], joints: np.ndarray,
                              verts: np.ndarray) -> Path:
    """Write ``pred.json`` for FreiHAND's server: entry k is the sample with index k.

    Args:
        sample_id: N ids ``freihand/<split>/%08d`` covering indices 0..N-1 exactly, in any order.
        joints: (N, 21, 3) float, metres, FreiHAND order. verts: (N, V, 3) float, metres.
    """
    index = np.array([freihand_index(s) for s in sample_id])
    missing = sorted(set(range(len(index))) - set(index.tolist()))
    if missing or len(set(index.tolist())) != len(index):
        raise ValueError(f"sample_id: expected the indices 0..{len(index) - 1} once each (the server scores "
                         f"entry k as sample k); missing {missing[:5]}{' ...' if len(missing) > 5 else ''}")
    order = np.argsort(index)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps([_lists(np.asarray(joints)[order]), _lists(np.asarray(verts)[order])]))
    return path
