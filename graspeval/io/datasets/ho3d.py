"""HO3D v2 and v3: annotation pickles read safely into graspeval's frames, and the leaderboard submission format.

Layout (Hampali et al. 2020, the ho3d toolkit): ``{train,evaluation}.txt`` list ``<seq>/<frame>``;
``{split}/<seq>/meta/<frame>.pkl`` (Python-2 pickles, latin1) and ``{split}/<seq>/rgb/<frame>.{png,jpg}``
(640x480; v2 png, v3 jpg). A training meta holds handPose (48: global + 15 finger axis-angles, the
full pose), handBeta (10), handTrans (3), handJoints3D (21, 3), camMat (3, 3), objRot (Rodrigues),
objTrans, objName; an evaluation meta only the root joint (handJoints3D (3,)) and handBoundingBox.
Everything is in an OpenGL camera frame and HO3D's joint order: the reader converts to OpenCV and
the FreiHAND order, the submission writer back. Pickles are read only through the restricted
unpickler. Hand vertices need the user's MANO (joints only without it); objects are YCB-Video models
(``models/<objName>/textured_simple.obj``), to be given to ``evaluate --objects``.
"""

from __future__ import annotations

import json
import pickle
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from graspeval.assets.hands import load_hand_model
from graspeval.assets.skinning import skin_hand
from graspeval.io.datasets.common import (FREIHAND_TO_HO3D, HO3D_TO_FREIHAND, DatasetError, DatasetSplit, as_array,
                                          opengl_to_opencv_points, opengl_to_opencv_pose, read_xyz_verts_submission,
                                          rodrigues)
from graspeval.safe_pickle import read_pickle_dict

__all__ = ["HO3D_SPLITS", "IMAGE_SIZE", "read_ho3d", "read_ho3d_meta", "read_ho3d_submission",
           "read_split_order", "write_ho3d_submission"]

HO3D_SPLITS = ("train", "evaluation")
IMAGE_SIZE = (640, 480)  # width, height in pixels
_TRAIN_KEYS = ("handPose", "handBeta", "handTrans", "handJoints3D")


def read_ho3d_meta(path: str | Path) -> dict[str, Any]:
    """One ``meta/<frame>.pkl`` through the restricted unpickler; DatasetError when it is refused."""
    try:
        return read_pickle_dict(path)
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError) as err:
        raise DatasetError(f"{path}: cannot read this HO3D annotation pickle ({err})") from None


def _frame_ids(root: Path, split: str) -> list[str]:
    listing = root / f"{split}.txt"
    if listing.is_file():
        ids = [line.strip() for line in listing.read_text().splitlines() if line.strip()]
    else:
        ids = sorted(f"{p.parent.parent.name}/{p.stem}" for p in (root / split).glob("*/meta/*.pkl"))
    if not ids:
        raise DatasetError(f"{root}: no {split}.txt and no {split}/<seq>/meta/*.pkl (is this an HO3D folder?)")
    for fid in ids:
        if fid.count("/") != 1:
            raise DatasetError(f"{listing}: expected lines '<seq>/<frame>', got {fid!r}")
    return ids


def _image(root: Path, split: str, fid: str) -> Path:
    seq, frame = fid.split("/")
    for ext in ("jpg", "png"):
        path = root / split / seq / "rgb" / f"{frame}.{ext}"
        if path.is_file():
            return path
    return root / split / seq / "rgb" / f"{frame}.jpg"


def _object(meta: dict[str, Any], where: str) -> tuple[str | None, np.ndarray | None]:
    if meta.get("objName") is None or meta.get("objRot") is None or meta.get("objTrans") is None:
        return None, None
    rot = rodrigues(as_array(np.reshape(meta["objRot"], -1), (3,), f"{where}: objRot"))
    return str(meta["objName"]), opengl_to_opencv_pose(rot, as_array(meta["objTrans"], (3,), f"{where}: objTrans"))


def read_ho3d(root: str | Path, split: str = "train", mano_dir: str | Path | None = None) -> DatasetSplit:
    """Read one HO3D split (v2 or v3; the layout is the same).

    Args:
        root: the folder holding ``train.txt`` / ``evaluation.txt`` and ``train/`` / ``evaluation/``.
        split: ``train`` or ``evaluation``.
        mano_dir: the user's MANO folder (MANO_RIGHT.pkl); with it the vertices are computed from
            handPose / handBeta / handTrans, without it the split is joints only.

    Returns:
        DatasetSplit, OpenCV frame, FreiHAND joint order, metres; objects as in the metas. The
        evaluation split has joints None and ``extra`` root_joint (N, 3) and hand_bbox (N, 4).
        Training frames without hand annotations are listed in ``skipped``.
    """
    root = Path(root)
    if split not in HO3D_SPLITS:
        raise DatasetError(f"split: expected one of {list(HO3D_SPLITS)}, got {split!r}")
    rows: list[dict[str, Any]] = []
    skipped: dict[str, str] = {}
    for fid in _frame_ids(root, split):
        seq, frame = fid.split("/")
        path = root / split / seq / "meta" / f"{frame}.pkl"
        if not path.is_file():
            raise DatasetError(f"{path}: missing (listed in {split}.txt)")
        meta = read_ho3d_meta(path)
        where = str(path)
        row: dict[str, Any] = {"id": fid, "K": as_array(meta.get("camMat"), (3, 3), f"{where}: camMat")}
        row["object_id"], row["object_pose"] = _object(meta, where)
        if split == "evaluation":
            row["root"] = opengl_to_opencv_points(as_array(meta.get("handJoints3D"), (3,), f"{where}: handJoints3D"))
            bbox = meta.get("handBoundingBox")
            row["bbox"] = np.full(4, np.nan) if bbox is None else as_array(bbox, (4,), f"{where}: handBoundingBox")
        else:
            absent = [k for k in _TRAIN_KEYS if meta.get(k) is None]
            if absent:
                skipped[fid] = f"no hand annotation ({', '.join(absent)} missing)"
                continue
            joints = as_array(meta["handJoints3D"], (21, 3), f"{where}: handJoints3D")
            row["joints"] = opengl_to_opencv_points(joints)[HO3D_TO_FREIHAND]
            row["pose"] = as_array(meta["handPose"], (48,), f"{where}: handPose")
            row["beta"] = as_array(meta["handBeta"], (None,), f"{where}: handBeta")
            row["trans"] = as_array(meta["handTrans"], (3,), f"{where}: handTrans")
        rows.append(row)
    if not rows:
        raise DatasetError(f"{root}: {split}: no sample with hand annotations")
    return _split(root, split, rows, skipped, mano_dir)


def _split(root: Path, split: str, rows: list[dict[str, Any]], skipped: dict[str, str],
           mano_dir: str | Path | None) -> DatasetSplit:
    n = len(rows)
    has_object = all(r["object_id"] is not None for r in rows)
    verts = joints = None
    extra: dict[str, np.ndarray] = {}
    if split == "evaluation":
        extra = {"root_joint": np.stack([r["root"] for r in rows]), "hand_bbox": np.stack([r["bbox"] for r in rows])}
    else:
        joints = np.stack([r["joints"] for r in rows])
        if mano_dir is not None:
            verts = _mano_verts(rows, mano_dir)
    return DatasetSplit(
        dataset="ho3d", split=split, sample_id=np.array([f"ho3d/{split}/{r['id']}" for r in rows]),
        image_path=tuple(_image(root, split, r["id"]) for r in rows), K=np.stack([r["K"] for r in rows]),
        joints=joints, verts=verts, hand_model=None if verts is None else "mano-right",
        object_id=np.array([r["object_id"] for r in rows]) if has_object else None,
        object_pose=np.stack([r["object_pose"] for r in rows]) if has_object else None,
        side=np.full(n, "right"), extra=extra, skipped=skipped)


def _mano_verts(rows: list[dict[str, Any]], mano_dir: str | Path) -> np.ndarray:
    """(N, 778, 3) vertices, OpenCV frame: MANO posed by the full pose (no mean added), then moved."""
    model = load_hand_model("mano-right", mano_dir)
    pose = np.stack([r["pose"] for r in rows]).reshape(-1, 16, 3)
    n_beta = min(model.n_shape, min(len(r["beta"]) for r in rows))
    betas = np.stack([r["beta"][:n_beta] for r in rows])
    out = skin_hand(model, pose, betas, np.stack([r["trans"] for r in rows]))
    return opengl_to_opencv_points(out.verts)


def read_ho3d_submission(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """An HO3D ``pred.json`` (``[xyz_list, verts_list]``, OpenGL frame, HO3D joint order) in graspeval's frames.

    Returns:
        joints (N, 21, 3) FreiHAND order and verts (N, V, 3), float64, metres, OpenCV frame.
    """
    joints, verts = read_xyz_verts_submission(path, "HO3D")
    return opengl_to_opencv_points(joints)[:, HO3D_TO_FREIHAND], opengl_to_opencv_points(verts)


def read_split_order(path: str | Path) -> list[str]:
    """Sample ids ``ho3d/evaluation/<seq>/<frame>`` in the order of an ``evaluation.txt``."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: missing (HO3D's evaluation.txt)")
    return [f"ho3d/{path.stem}/{line.strip()}" for line in path.read_text().splitlines() if line.strip()]


def write_ho3d_submission(path: str | Path, sample_id: Sequence[str], joints: np.ndarray, verts: np.ndarray,
                          order: Sequence[str] | None = None) -> Path:
    """Write ``pred.json`` for HO3D's server: OpenGL frame, HO3D joint order, metres.

    Args:
        sample_id: N ids. joints: (N, 21, 3) float, metres, FreiHAND order, OpenCV frame.
        verts: (N, V, 3) float, metres, OpenCV frame.
        order: the ids in the server's order (``read_split_order`` of evaluation.txt); every one must
            be in ``sample_id``. None keeps the file's order.
    """
    index = {str(s): i for i, s in enumerate(sample_id)}
    if order is not None:
        missing = [s for s in order if s not in index]
        if missing:
            raise ValueError(f"sample_id: {len(missing)} ids of the split order have no prediction, e.g. {missing[:3]}")
        rows = np.array([index[s] for s in order], dtype=np.int64)
    else:
        rows = np.arange(len(index))
    xyz = opengl_to_opencv_points(np.asarray(joints)[rows])[:, FREIHAND_TO_HO3D]
    mesh = opengl_to_opencv_points(np.asarray(verts)[rows])
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps([xyz.tolist(), mesh.tolist()]))
    return path
