"""Read a user's own MANO pickles (MANO_RIGHT.pkl, MANO_LEFT.pkl) safely, without chumpy or code execution."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from graspeval.assets.hand_model import HandModelData
from graspeval.geometry.capping import cap_holes
from graspeval.safe_pickle import RestrictedUnpickler, read_pickle_dict

__all__ = [
    "MANO_TIP_VERTEX_IDS",
    "MANO_FILE_NAMES",
    "MANO_JOINT_NAMES",
    "ManoUnpickler",
    "read_mano_pickle",
    "find_mano_file",
    "load_mano",
]

# Fingertip vertices in the order thumb, index, middle, ring, little: the manopth / manotorch ids
# (FreiHAND uses 744/320/443/555/672; see PROTOCOLS.md).
MANO_TIP_VERTEX_IDS = (745, 317, 444, 556, 673)
MANO_FILE_NAMES = {"right": "MANO_RIGHT.pkl", "left": "MANO_LEFT.pkl"}
# MANO's native joint order: wrist, then index, middle, little, ring, thumb (three joints each).
MANO_JOINT_NAMES = (
    "wrist",
    "index1", "index2", "index3",
    "middle1", "middle2", "middle3",
    "little1", "little2", "little3",
    "ring1", "ring2", "ring3",
    "thumb1", "thumb2", "thumb3",
)

_NOT_SHIPPED = (
    "MANO cannot be shipped with this project (its licence forbids redistribution); download it "
    "from https://mano.is.tue.mpg.de and point to the folder holding {files} with --mano-dir DIR "
    "or the UVGRASP_MANO_DIR environment variable."
)


# The restricted unpickler lives in graspeval.safe_pickle (HO3D's annotation pickles use it too).
ManoUnpickler = RestrictedUnpickler


def read_mano_pickle(path: str | Path) -> dict[str, Any]:
    """Read a MANO pickle (latin1 Python-2 format) into a dict of numpy arrays and plain values.

    chumpy and scipy are never imported and no code from the file runs (see ``RestrictedUnpickler``).

    Args:
        path: a ``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl`` file.

    Returns:
        The pickled dict with chumpy and sparse members converted to dense numpy arrays.

    Raises:
        pickle.UnpicklingError: the file names a global outside the allowed numpy/chumpy/scipy set,
            or its top level is not a dict.
    """
    return read_pickle_dict(path)


def find_mano_file(mano_dir: str | Path | None, side: str) -> Path:
    """The MANO pickle of one side in ``mano_dir`` (or its ``models/`` subfolder).

    Raises:
        FileNotFoundError: no folder given, or the file is not there; the message says how to
            point to MANO.
    """
    if side not in MANO_FILE_NAMES:
        raise ValueError(f"side: expected one of {sorted(MANO_FILE_NAMES)}, got {side!r}")
    name = MANO_FILE_NAMES[side]
    if mano_dir is None:
        raise FileNotFoundError("No MANO folder given. " + _NOT_SHIPPED.format(files=name))
    mano_dir = Path(mano_dir)
    for candidate in (mano_dir / name, mano_dir / "models" / name):
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(f"{name} not found in {mano_dir}. " + _NOT_SHIPPED.format(files=name))


def _parents_from_kintree(kintree: np.ndarray, path: Path) -> np.ndarray:
    kintree = np.asarray(kintree)
    if kintree.ndim != 2 or kintree.shape[0] != 2:
        raise ValueError(f"{path}: kintree_table: expected shape (2, J), got {kintree.shape}")
    ids = kintree[1].astype(np.int64)
    if not np.array_equal(ids, np.arange(kintree.shape[1])):
        raise ValueError(f"{path}: kintree_table: expected joint ids 0..J-1 in row 1, got {ids.tolist()}")
    parents = kintree[0].astype(np.int64)
    parents[0] = -1  # stored as 2**32 - 1 in the unsigned table
    return parents


def load_mano(mano_dir: str | Path | None, side: str) -> HandModelData:
    """Load a user's MANO model of one side as ``HandModelData`` (arrays in metres, float64).

    Fingertips are the manopth ids ``MANO_TIP_VERTEX_IDS``; ``faces_closed`` caps the wrist hole
    with ``cap_holes`` (no new vertex); ``posedirs`` is reshaped to (V*3, 135).
    """
    path = find_mano_file(mano_dir, side)
    raw = read_mano_pickle(path)
    required = ("v_template", "f", "weights", "posedirs", "J_regressor", "kintree_table", "shapedirs")
    missing = [key for key in required if key not in raw]
    if missing:
        raise ValueError(f"{path}: missing keys {missing}; found {sorted(raw)}")
    v_template = np.asarray(raw["v_template"], dtype=np.float64)
    faces = np.asarray(raw["f"]).astype(np.int32)
    posedirs = np.asarray(raw["posedirs"], dtype=np.float64)
    if posedirs.ndim != 3:
        raise ValueError(f"{path}: posedirs: expected shape (V, 3, P), got {posedirs.shape}")
    shapedirs = np.asarray(raw["shapedirs"], dtype=np.float64)
    components = raw.get("hands_components")
    mean = raw.get("hands_mean")
    return HandModelData(
        name=f"mano-{side}",
        side=side,
        v_template=v_template,
        faces=faces,
        faces_closed=cap_holes(v_template, faces, max_holes=1),
        weights=np.asarray(raw["weights"], dtype=np.float64),
        parents=_parents_from_kintree(raw["kintree_table"], path),
        joint_names=MANO_JOINT_NAMES,
        J_regressor=np.asarray(raw["J_regressor"], dtype=np.float64),
        tip_vertex_ids=np.asarray(MANO_TIP_VERTEX_IDS, dtype=np.int64),
        shapedirs=shapedirs,
        shape_names=tuple(f"beta{i}" for i in range(shapedirs.shape[-1] if shapedirs.ndim == 3 else 0)),
        posedirs=posedirs.reshape(-1, posedirs.shape[-1]),
        hands_components=None if components is None else np.asarray(components, dtype=np.float64),
        hands_mean=None if mean is None else np.asarray(mean, dtype=np.float64).reshape(-1),
        frame="MANO model frame as stored in the pickle (metres)",
        provenance=f"user's own MANO file {path} (not redistributable; fingertips {MANO_TIP_VERTEX_IDS})",
        source=str(path),
    )
