"""DexYCB: the S0-S3 splits as the dex-ycb-toolkit defines them, read into graspeval's frames; HPE results files.

Layout (Chao et al. 2021): ``<subject>/<sequence>/meta.yml`` (serials, num_frames, ycb_ids,
ycb_grasp_ind, mano_sides, mano_calib); per camera ``<subject>/<sequence>/<serial>/labels_%06d.npz``
(pose_y (n_obj, 3, 4) object poses, pose_m (1, 51): 3 global + 45 PCA + 3 translation, joint_3d
(1, 21, 3) metres, joint_2d (1, 21, 2); all -1 where no hand is annotated) and ``color_%06d.jpg``
(640x480); ``calibration/intrinsics/<serial>_640x480.yml``; ``calibration/mano_<calib>/mano.yml``
(betas); ``models/<ycb id>/textured_simple.obj``. Frames are in the OpenCV camera frame of each camera,
joints in the FreiHAND order. The toolkit's splits (``DexYCBDataset(setup, split)``), every subject's
100 sequences sorted by name: S0 (seen everything) sequence i in train when i % 5 != 4, else in val
(subjects 0-1) or test (subjects 2-9), all 8 cameras; S1 (unseen subjects) all sequences and cameras,
subjects 0-5 and 9 / 6 / 7-8; S2 (unseen views) all subjects and sequences, cameras 0-5 / 6 / 7;
S3 (unseen grasped objects) all subjects and cameras, sequence i by i // 5 (the grasped object's
block): in (3, 19) val, in (7, 11, 15) test, else train. A sample's toolkit index (its HPE results
``image_id``) counts every frame of the split in the order subject, sequence, camera, frame.
Its models are re-centred relative to the YCB scans: evaluate DexYCB poses with ``--objects
<root>/models``, never the bundled scans. Vertices need the user's MANO (joints only without it).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from graspeval.assets.hands import load_hand_model
from graspeval.assets.skinning import pca_to_axis_angle, skin_hand
from graspeval.io.datasets.common import DatasetError, DatasetSplit, as_array

__all__ = ["DEXYCB_SPLITS", "IMAGE_SIZE", "SERIALS", "SUBJECTS", "YCB_CLASSES", "dexycb_split", "models_dir",
           "read_dexycb", "read_hpe_results", "s0_split", "write_hpe_results"]

SUBJECTS = (
    "20200709-weiy", "20200813-ceppner", "20200820-amousavian", "20200903-ynarang", "20200908-yux",
    "20200918-ftozetoramos", "20200928-ahanda", "20201002-dieterf", "20201015-ychao", "20201022-lmanuelli",
)
SERIALS = ("836212060125", "839512060362", "840412060917", "841412060263", "932122060857", "932122060861",
           "932122061900", "932122062010")
# DexYCB's object index (ycb_ids in meta.yml) -> YCB id.
YCB_CLASSES = {
    1: "002_master_chef_can", 2: "003_cracker_box", 3: "004_sugar_box", 4: "005_tomato_soup_can",
    5: "006_mustard_bottle", 6: "007_tuna_fish_can", 7: "008_pudding_box", 8: "009_gelatin_box",
    9: "010_potted_meat_can", 10: "011_banana", 11: "019_pitcher_base", 12: "021_bleach_cleanser", 13: "024_bowl",
    14: "025_mug", 15: "035_power_drill", 16: "036_wood_block", 17: "037_scissors", 18: "040_large_marker",
    19: "051_large_clamp", 20: "052_extra_large_clamp", 21: "061_foam_brick",
}
DEXYCB_SPLITS = tuple(f"s{k}-{name}" for k in range(4) for name in ("train", "val", "test"))
SEQUENCES_PER_SUBJECT = 100
IMAGE_SIZE = (640, 480)  # width, height in pixels
_ALL = tuple(range(SEQUENCES_PER_SUBJECT))
_S3_HELD_OUT = {"val": (3, 19), "test": (7, 11, 15)}  # i // 5 of the sequences whose grasped object is unseen
# (subject indices, camera indices, sequence predicate) of each split, as dex_ycb.py defines them
_SPLITS = {
    "s0-train": (range(10), range(8), lambda i: i % 5 != 4),
    "s0-val": ((0, 1), range(8), lambda i: i % 5 == 4),
    "s0-test": (range(2, 10), range(8), lambda i: i % 5 == 4),
    "s1-train": ((0, 1, 2, 3, 4, 5, 9), range(8), lambda i: True),
    "s1-val": ((6,), range(8), lambda i: True),
    "s1-test": ((7, 8), range(8), lambda i: True),
    "s2-train": (range(10), range(6), lambda i: True),
    "s2-val": (range(10), (6,), lambda i: True),
    "s2-test": (range(10), (7,), lambda i: True),
    "s3-train": (range(10), range(8), lambda i: i // 5 not in _S3_HELD_OUT["val"] + _S3_HELD_OUT["test"]),
    "s3-val": (range(10), range(8), lambda i: i // 5 in _S3_HELD_OUT["val"]),
    "s3-test": (range(10), range(8), lambda i: i // 5 in _S3_HELD_OUT["test"]),
}


def dexycb_split(split: str) -> tuple[tuple[str, ...], tuple[str, ...], tuple[int, ...]]:
    """(subjects, camera serials, sequence indices) of a split, as the toolkit's ``DexYCBDataset(setup, split)``."""
    if split not in DEXYCB_SPLITS:
        raise DatasetError(f"split: expected one of {list(DEXYCB_SPLITS)}, got {split!r}")
    subjects, serials, keep = _SPLITS[split]
    return (tuple(SUBJECTS[i] for i in subjects), tuple(SERIALS[i] for i in serials),
            tuple(i for i in _ALL if keep(i)))


def s0_split(split: str) -> tuple[tuple[str, ...], tuple[int, ...]]:
    """(subjects, sequence indices) of an S0 split, as the toolkit's ``DexYCBDataset('s0', ...)``."""
    if not split.startswith("s0-") or split not in DEXYCB_SPLITS:
        raise DatasetError(f"split: expected one of {list(DEXYCB_SPLITS[:3])}, got {split!r}")
    subjects, _, sequences = dexycb_split(split)
    return subjects, sequences


def models_dir(root: str | Path) -> Path:
    """DexYCB's own object models folder (``<root>/models``), for ``evaluate --objects``."""
    return Path(root) / "models"


def _yaml(path: Path) -> dict[str, Any]:
    import yaml  # PyYAML (a declared dependency)

    if not path.is_file():
        raise DatasetError(f"{path}: missing")
    try:
        # the C loader when PyYAML has it: about 10x faster on a meta.yml
        doc = yaml.load(path.read_text(), Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    except yaml.YAMLError as err:
        raise DatasetError(f"{path}: cannot read it as YAML ({err})") from None
    if not isinstance(doc, dict):
        raise DatasetError(f"{path}: expected a mapping at the top level, got {type(doc).__name__}")
    return doc


def _intrinsics(root: Path, serial: str) -> np.ndarray:
    path = root / "calibration" / "intrinsics" / f"{serial}_{IMAGE_SIZE[0]}x{IMAGE_SIZE[1]}.yml"
    color = _yaml(path).get("color") or {}
    try:
        return np.array([[color["fx"], 0.0, color["ppx"]], [0.0, color["fy"], color["ppy"]], [0.0, 0.0, 1.0]])
    except KeyError as err:
        raise DatasetError(f"{path}: color: missing {err.args[0]!r} (expected fx, fy, ppx, ppy)") from None


def _sequences(root: Path, subject: str) -> list[str]:
    folder = root / subject
    if not folder.is_dir():
        raise DatasetError(f"{folder}: missing (subject {subject} of the split)")
    names = sorted(p.name for p in folder.iterdir() if p.is_dir())
    if len(names) != SEQUENCES_PER_SUBJECT:
        raise DatasetError(f"{folder}: expected {SEQUENCES_PER_SUBJECT} sequences (the splits are by sequence "
                           f"index), got {len(names)}: is the download complete?")
    return names


def _load_label(path: Path) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise DatasetError(f"{path}: missing")
    with np.load(path, allow_pickle=False) as npz:
        missing = [k for k in ("pose_y", "pose_m", "joint_3d") if k not in npz.files]
        if missing:
            raise DatasetError(f"{path}: missing keys {missing}; found {sorted(npz.files)}")
        return {k: npz[k] for k in ("pose_y", "pose_m", "joint_3d")}


def _sequence_rows(root: Path, split: str, subject: str, seq: str, serials: tuple[str, ...], side: str | None,
                   skipped: dict[str, str], offset: int) -> tuple[list[dict[str, Any]], int]:
    """The annotated frames of one sequence (``side``'s only) and the number of frames it adds to the
    split's toolkit index (every frame of every camera, annotated or not, ``side`` or not)."""
    meta = _yaml(root / subject / seq / "meta.yml")
    where = root / subject / seq / "meta.yml"
    try:
        ycb_ids, grasp = list(meta["ycb_ids"]), int(meta["ycb_grasp_ind"])
        hand_side, calib, n_frames = str(meta["mano_sides"][0]), str(meta["mano_calib"][0]), int(meta["num_frames"])
    except (KeyError, TypeError, IndexError, ValueError) as err:
        raise DatasetError(f"{where}: expected ycb_ids, ycb_grasp_ind, mano_sides, mano_calib, num_frames ({err})") from None
    if ycb_ids[grasp] not in YCB_CLASSES:
        raise DatasetError(f"{where}: ycb_ids[{grasp}] = {ycb_ids[grasp]} is not a DexYCB object index (1..21)")
    if side is not None and hand_side != side:
        return [], len(serials) * n_frames
    betas = as_array(_yaml(root / "calibration" / f"mano_{calib}" / "mano.yml").get("betas"), (None,),
                     str(root / "calibration" / f"mano_{calib}" / "mano.yml"))
    rows = []
    for c, serial in enumerate(serials):
        for frame in range(n_frames):
            sid = f"dexycb/{split}/{subject}/{seq}/{serial}/{frame:06d}"
            label_path = root / subject / seq / serial / f"labels_{frame:06d}.npz"
            label = _load_label(label_path)
            joints = as_array(label["joint_3d"], (1, 21, 3), f"{label_path}: joint_3d")[0]
            if np.all(joints == -1):
                skipped[sid] = "no hand annotated (joint_3d all -1)"
                continue
            pose_y = as_array(label["pose_y"], (len(ycb_ids), 3, 4), f"{label_path}: pose_y")
            rows.append({"id": sid, "serial": serial, "joints": joints, "side": hand_side, "betas": betas,
                         "pose_m": as_array(label["pose_m"], (1, 51), f"{label_path}: pose_m")[0],
                         "object_id": YCB_CLASSES[ycb_ids[grasp]],
                         "object_pose": np.vstack([pose_y[grasp], [0.0, 0.0, 0.0, 1.0]]),
                         "image": root / subject / seq / serial / f"color_{frame:06d}.jpg",
                         "image_index": offset + c * n_frames + frame})
    return rows, len(serials) * n_frames


def read_dexycb(root: str | Path, split: str = "s0-test", mano_dir: str | Path | None = None,
                side: str | None = None) -> DatasetSplit:
    """Read one split of DexYCB (S0-S3, as the toolkit defines them).

    Args:
        root: the DexYCB folder (``$DEX_YCB_DIR``: subjects, ``calibration/``, ``models/``).
        split: one of ``DEXYCB_SPLITS``: ``s0-train`` ... ``s3-test``.
        mano_dir: the user's MANO folder; with it the vertices come from pose_m (PCA with the mean
            pose, as the toolkit's MANO layer) and the sequence's betas. A file holds one hand model,
            so vertices need ``side``.
        side: ``right`` or ``left`` keeps that hand's sequences; None keeps both (joints only).

    Returns:
        DatasetSplit, OpenCV frame of each camera, metres, FreiHAND joint order; object = the
        grasped one (ycb_grasp_ind) with its pose_y. Frames without a hand are in ``skipped``.
        ``extra["image_index"]`` (N,) int64: each sample's index in the toolkit's dataset of the split
        (the ``image_id`` of its HPE results file).
    """
    root = Path(root)
    if side not in (None, "right", "left"):
        raise DatasetError(f"side: expected 'right', 'left' or None (both), got {side!r}")
    if mano_dir is not None and side is None:
        raise DatasetError("side: vertices from MANO need one hand model per file: choose 'right' or 'left'")
    subjects, serials, seq_index = dexycb_split(split)
    intrinsics = {s: _intrinsics(root, s) for s in serials}
    rows: list[dict[str, Any]] = []
    skipped: dict[str, str] = {}
    offset = 0
    for subject in subjects:
        names = _sequences(root, subject)
        for i in seq_index:
            seq_rows, n_frames = _sequence_rows(root, split, subject, names[i], serials, side, skipped, offset)
            rows += seq_rows
            offset += n_frames
    if not rows:
        raise DatasetError(f"{root}: {split}: no frame with an annotated {side or ''} hand".replace("  ", " "))
    verts = None if mano_dir is None else _mano_verts(rows, mano_dir, side)
    return DatasetSplit(
        dataset="dexycb", split=split, sample_id=np.array([r["id"] for r in rows]),
        image_path=tuple(r["image"] for r in rows), K=np.stack([intrinsics[r["serial"]] for r in rows]),
        joints=np.stack([r["joints"] for r in rows]), verts=verts,
        hand_model=None if verts is None else f"mano-{side}",
        object_id=np.array([r["object_id"] for r in rows]), object_pose=np.stack([r["object_pose"] for r in rows]),
        side=np.array([r["side"] for r in rows]), skipped=skipped,
        extra={"image_index": np.array([r["image_index"] for r in rows], dtype=np.int64)})


def _mano_verts(rows: list[dict[str, Any]], mano_dir: str | Path, side: str) -> np.ndarray:
    """(N, 778, 3) metres: global rotation, 45 PCA coefficients with the mean pose, betas, translation."""
    model = load_hand_model(f"mano-{side}", mano_dir)
    pose_m = np.stack([r["pose_m"] for r in rows])
    fingers = pca_to_axis_angle(pose_m[:, 3:48], model, add_mean=True)
    axis_angle = np.concatenate([pose_m[:, None, :3], fingers], axis=1)
    n_beta = min(model.n_shape, min(len(r["betas"]) for r in rows))
    betas = np.stack([r["betas"][:n_beta] for r in rows])
    return skin_hand(model, axis_angle, betas, pose_m[:, 48:51]).verts


HPE_FIELDS = 1 + 21 * 3  # image_id, then x, y, z of the 21 joints


def write_hpe_results(path: str | Path, image_index: np.ndarray, joints: np.ndarray) -> Path:
    """Write the toolkit's hand pose estimation results file (``evaluate_hpe.py --res_file``).

    One line per sample: ``image_id`` (the sample's index in the split, ``extra["image_index"]``), then
    the 63 numbers x1, y1, z1, ..., x21, y21, z21 in millimetres, camera frame, FreiHAND joint order
    (the toolkit's), comma-separated; lines sorted by image_id.

    Args:
        image_index: (N,) int, unique. joints: (N, 21, 3) float, metres, OpenCV camera frame.
    """
    index = np.asarray(image_index, dtype=np.int64)
    joints = np.asarray(joints, dtype=np.float64)
    if index.ndim != 1 or joints.shape != (len(index), 21, 3):
        raise ValueError(f"joints: expected shape ({len(index)}, 21, 3) for {len(index)} image ids, got {joints.shape}")
    if len(np.unique(index)) != len(index):
        raise ValueError("image_index: expected each image id once")
    order = np.argsort(index)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", encoding="ascii") as f:
        for i in order:
            f.write(f"{index[i]}," + ",".join(f"{v:.6f}" for v in 1000.0 * joints[i].ravel()) + "\n")
    return path


def read_hpe_results(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """An HPE results file as the toolkit reads it: (image_index (N,) int64, joints (N, 21, 3) float64 metres)."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: missing (DexYCB HPE results file)")
    ids, joints = [], []
    for k, line in enumerate(path.read_text(encoding="ascii").splitlines(), start=1):
        if not line.strip():
            continue
        elems = line.split(",")
        if len(elems) != HPE_FIELDS:
            raise DatasetError(f"{path}: line {k}: expected {HPE_FIELDS} comma-separated numbers, got {len(elems)}")
        try:
            ids.append(int(elems[0]))
            joints.append(np.array(elems[1:], dtype=np.float64).reshape(21, 3) / 1000.0)
        except ValueError as err:
            raise DatasetError(f"{path}: line {k}: {err}") from None
    if len(set(ids)) != len(ids):
        raise DatasetError(f"{path}: an image_id appears twice")
    return np.array(ids, dtype=np.int64), np.array(joints).reshape(-1, 21, 3)
