"""``graspeval import`` / ``export``: dataset splits and leaderboard submissions to and from schema v1 files."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from graspeval import __version__
from graspeval.assets.hands import load_topology
from graspeval.files import atomic_write_text, sha256_file
from graspeval.io.datasets.common import DatasetError, DatasetSplit
from graspeval.io.datasets.dexycb import models_dir, read_dexycb, read_hpe_results, write_hpe_results
from graspeval.io.datasets.freihand import (freihand_index, read_freihand, read_freihand_submission,
                                            write_freihand_submission)
from graspeval.io.datasets.ho3d import read_ho3d, read_ho3d_submission, read_split_order, write_ho3d_submission
from graspeval.io.schema import file_kind, read_hand_set, write_hand_set

__all__ = ["DATASETS", "EXPORT_FORMATS", "SUBMISSION_FORMATS", "export_submission", "import_dataset",
           "import_submission", "objects_folder", "provenance_path", "read_dataset"]

DATASETS = ("freihand", "ho3d", "dexycb")
SUBMISSION_FORMATS = ("freihand-pred", "ho3d-pred", "dexycb-pred")
EXPORT_FORMATS = ("freihand", "ho3d", "dexycb")
PROVENANCE_SCHEMA = "graspeval.import/1"
N_MANO_VERTS = 778
ERR_HO3D_EVALUATION = ("HO3D's evaluation split has no hand annotation beyond the root joint (its ground truth "
                       "is held by the CodaLab server): predict on it, then `graspeval export ho3d PRED.npz --out "
                       "pred.json --order {root}/evaluation.txt` and submit pred.json")


def read_dataset(name: str, root: str | Path, split: str, mano_dir: str | Path | None = None,
                 side: str | None = None) -> DatasetSplit:
    """One split of ``name`` (``DATASETS``) in graspeval's frames; ``side`` is DexYCB's only."""
    if name not in DATASETS:
        raise DatasetError(f"dataset: expected one of {list(DATASETS)}, got {name!r}")
    if not Path(root).is_dir():
        raise DatasetError(f"{root}: not a folder (the {name} root)")
    if side is not None and name != "dexycb":
        raise DatasetError(f"--side: only DexYCB mixes right and left hands; {name} has right hands only")
    if name == "freihand":
        return read_freihand(root, split)
    if name == "ho3d":
        if split == "evaluation":
            raise DatasetError(ERR_HO3D_EVALUATION.format(root=root))
        return read_ho3d(root, split, mano_dir)
    return read_dexycb(root, split, mano_dir, side)


def objects_folder(name: str, root: Path, objects_dir: Path | None, object_ids: np.ndarray | None) -> Path | None:
    """The models folder the ground truth's poses belong to, checked to hold every object used (DexYCB:
    ``<root>/models`` by default; None when the split has no object or no folder is known)."""
    if object_ids is None:
        return None
    if name == "dexycb" and objects_dir is None:
        objects_dir = models_dir(root)
    if objects_dir is None:
        return None
    missing = sorted({str(o) for o in object_ids if not (Path(objects_dir) / str(o) / "textured_simple.obj").is_file()})
    if missing:
        raise DatasetError(f"{objects_dir}: no <id>/textured_simple.obj for {', '.join(missing[:5])}"
                           f"{' ...' if len(missing) > 5 else ''} ({name}'s poses belong to these models, "
                           "not to the bundled scans)")
    return Path(objects_dir)


def provenance_path(out: str | Path) -> Path:
    """The JSON written beside an imported file: ``gt.npz`` -> ``gt.import.json``."""
    out = Path(out)
    return out.with_name(out.name.removesuffix(".npz") + ".import.json")


def _write_provenance(out: Path, doc: dict[str, Any]) -> None:
    atomic_write_text(provenance_path(out), json.dumps({"schema": PROVENANCE_SCHEMA, "graspeval": __version__, **doc},
                                                      indent=2) + "\n")


def import_dataset(name: str, root: str | Path, split: str, out: str | Path, *, mano_dir: str | Path | None = None,
                   objects_dir: str | Path | None = None, side: str | None = None,
                   command: Sequence[str] = ()) -> dict[str, Any]:
    """Write a dataset split as a schema v1 ground-truth file (full, hand-only or joints-only) and its provenance.

    Returns:
        the provenance document: dataset, split, counts, kind, skipped frames, the evaluate command.
    """
    root, out = Path(root), Path(out)
    data = read_dataset(name, root, split, mano_dir, side)
    objects = objects_folder(name, root, None if objects_dir is None else Path(objects_dir), data.object_id)
    arrays = data.hand_set_arrays()
    write_hand_set(out, **arrays)
    kind = file_kind({k: v for k, v in arrays.items() if v is not None})
    hint = ["graspeval", "evaluate", "PRED.npz", "--gt", str(out), "--out", "RUN"]
    if objects is not None:
        hint += ["--objects", str(objects)]
    elif data.object_id is not None:  # HO3D's poses belong to the YCB-Video models, not the bundled scans
        hint += ["--objects", "YCB_VIDEO_MODELS"]
    if data.hand_model is not None and data.hand_model.startswith("mano") and kind == "full":
        hint += ["--mano-dir", "MANO_DIR"]
    hint += ["--preset", name]
    doc = {"command": list(command), "dataset": name, "split": split, "root": str(root.resolve()),
           "mano_dir": None if mano_dir is None else str(Path(mano_dir).resolve()),
           "objects_dir": None if objects is None else str(objects.resolve()), "side": side, "kind": kind,
           "n_samples": len(data), "n_skipped": len(data.skipped), "skipped": dict(data.skipped),
           "output": {"path": str(out.resolve()), "sha256": sha256_file(out)}, "evaluate": " ".join(hint)}
    _write_provenance(out, doc)
    return doc


def _gt_rows(fmt: str, gt: Any, n_entries: int, path: Path) -> np.ndarray:
    """Row of the submission for every ground-truth sample, in the ground truth's order."""
    if fmt == "freihand-pred":
        try:
            rows = np.array([freihand_index(s) for s in gt.sample_id])
        except ValueError as err:
            raise DatasetError(f"{gt.path}: {err} (import the ground truth with `graspeval import freihand`)") from None
        if rows.max() >= n_entries:
            raise DatasetError(f"{path}: {n_entries} entries, but the ground truth has sample index {rows.max()}")
        return rows
    if n_entries != len(gt):
        raise DatasetError(f"{path}: expected {len(gt)} entries (one per ground-truth sample, in its order), "
                           f"got {n_entries}")
    return np.arange(len(gt))


def import_submission(fmt: str, path: str | Path, gt_path: str | Path, out: str | Path,
                      root: str | Path | None = None) -> dict[str, Any]:
    """A leaderboard ``pred.json`` (DexYCB: an HPE results file) as a schema v1 prediction file matched to
    ``gt_path``'s sample ids.

    The objects (id and pose) are the ground truth's when it has them: leaderboards judge the hand
    only, so the predicted hand is judged against the true object. ``root``: DexYCB only, its folder
    (the results' image ids count the split's frames).
    """
    if fmt not in SUBMISSION_FORMATS:
        raise DatasetError(f"format: expected one of {list(SUBMISSION_FORMATS)}, got {fmt!r}")
    if (root is not None) != (fmt == "dexycb-pred"):
        raise DatasetError("--root: the DexYCB folder, needed by dexycb-pred (its image ids count the split's "
                           "frames) and by no other format")
    path = Path(path)
    if fmt == "dexycb-pred":
        return _import_dexycb(path, read_hand_set(gt_path), Path(root), Path(out))
    read = read_freihand_submission if fmt == "freihand-pred" else read_ho3d_submission
    joints, verts = read(path)
    gt = read_hand_set(gt_path)
    if verts.shape[1] != N_MANO_VERTS:
        raise DatasetError(f"{path}: verts_list: expected {N_MANO_VERTS} MANO vertices per hand, got {verts.shape[1]}")
    rows = _gt_rows(fmt, gt, len(joints), path)
    hand_model = gt.hand_model if gt.hand_model in ("mano-right", "mano-left") else "mano-right"
    write_hand_set(out, sample_id=gt.sample_id, hand_verts=verts[rows], hand_model=hand_model,
                   hand_joints=joints[rows], object_id=gt.object_id, object_pose=gt.object_pose)
    return {"n_samples": int(len(rows)), "n_entries": int(len(joints)), "objects_from_gt": gt.object_id is not None}


def export_submission(fmt: str, pred_path: str | Path, out: str | Path, order: str | Path | None = None,
                      mano_dir: str | Path | None = None, root: str | Path | None = None) -> dict[str, Any]:
    """Write a prediction file (schema v1) as the leaderboard's ``pred.json`` (DexYCB: the HPE results file).

    Args:
        fmt: ``freihand``, ``ho3d`` or ``dexycb`` (``EXPORT_FORMATS``).
        order: HO3D only: its ``evaluation.txt``; the server scores entries in that order.
        mano_dir: where joints are not in the file, they are regressed from the vertices (MANO for mano-*).
        root: DexYCB only: the dataset folder (the results' image ids count the split's frames).
    """
    if fmt not in EXPORT_FORMATS:
        raise DatasetError(f"format: expected one of {list(EXPORT_FORMATS)}, got {fmt!r}")
    if (root is not None) != (fmt == "dexycb"):
        raise DatasetError("--root: the DexYCB folder, needed by dexycb (its image ids count the split's frames) "
                           "and by no other format")
    hs = read_hand_set(pred_path)
    if hs.hand_verts is None and fmt != "dexycb":
        raise DatasetError(f"{pred_path}: a joints-only file: the {fmt} server needs vertices too (verts_list)")
    joints = hs.hand_joints
    if joints is None:
        if hs.hand_model in (None, "custom"):
            raise DatasetError(f"{pred_path}: no hand_joints and a custom hand: no joints to export")
        joints = load_topology(hs.hand_model, mano_dir).joints_from_vertices(hs.hand_verts)
    if fmt == "dexycb":
        if order is not None:
            raise DatasetError("--order: DexYCB's image ids come from the split itself; leave --order out")
        return _export_dexycb(Path(pred_path), hs.sample_id, joints, Path(root), Path(out))
    if fmt == "freihand":
        if order is not None:
            raise DatasetError("--order: FreiHAND's order is the sample index in the id; leave --order out")
        write_freihand_submission(out, hs.sample_id, joints, hs.hand_verts)
    else:
        write_ho3d_submission(out, hs.sample_id, joints, hs.hand_verts,
                              None if order is None else read_split_order(order))
    return {"n_samples": len(hs), "n_verts": int(hs.hand_verts.shape[1])}


def _split_of_ids(where: Path, sample_id: np.ndarray) -> str:
    """The one DexYCB split named by ``dexycb/<split>/<subject>/<sequence>/<serial>/<frame>`` ids."""
    splits = sorted({str(s).split("/")[1] if str(s).startswith("dexycb/") and str(s).count("/") == 5 else "?"
                     for s in sample_id})
    if len(splits) != 1 or splits[0] == "?":
        raise DatasetError(f"{where}: sample_id: expected 'dexycb/<split>/<subject>/<sequence>/<serial>/<frame>' "
                           f"ids of one split (as `graspeval import dexycb` writes), got splits {splits[:4]}")
    return splits[0]


def _dexycb_image_index(root: Path, split: str) -> dict[str, int]:
    gt = read_dexycb(root, split)
    return {str(s): int(i) for s, i in zip(gt.sample_id, gt.extra["image_index"])}


def _import_dexycb(path: Path, gt: Any, root: Path, out: Path) -> dict[str, Any]:
    """An HPE results file as a joints-only prediction file, one row per ground-truth sample."""
    image_ids, joints = read_hpe_results(path)
    index = _dexycb_image_index(root, _split_of_ids(Path(gt.path), gt.sample_id))
    row_of = {int(i): k for k, i in enumerate(image_ids)}
    missing = [str(s) for s in gt.sample_id if str(s) not in index or index[str(s)] not in row_of]
    if missing:
        raise DatasetError(f"{path}: no line for {len(missing)} ground-truth samples, e.g. {missing[:2]}")
    rows = np.array([row_of[index[str(s)]] for s in gt.sample_id], dtype=np.int64)
    write_hand_set(out, sample_id=gt.sample_id, hand_joints=joints[rows], object_id=gt.object_id,
                   object_pose=gt.object_pose)
    return {"n_samples": int(len(rows)), "n_entries": int(len(image_ids)), "objects_from_gt": gt.object_id is not None}


def _export_dexycb(pred_path: Path, sample_id: np.ndarray, joints: np.ndarray, root: Path, out: Path) -> dict[str, Any]:
    """The HPE results file of one split: every annotated frame of it predicted, each under its toolkit index."""
    split = _split_of_ids(pred_path, sample_id)
    index = _dexycb_image_index(root, split)
    unknown = [str(s) for s in sample_id if str(s) not in index]
    if unknown:
        raise DatasetError(f"{pred_path}: {len(unknown)} ids are not annotated frames of {split}, e.g. {unknown[:2]}")
    missing = sorted(set(index) - {str(s) for s in sample_id})
    if missing:
        raise DatasetError(f"{pred_path}: {len(missing)} annotated frames of {split} have no prediction, e.g. "
                           f"{missing[:2]} (the toolkit's evaluator needs every one)")
    write_hpe_results(out, np.array([index[str(s)] for s in sample_id]), joints)
    return {"n_samples": int(len(sample_id)), "n_verts": 0, "split": split}
