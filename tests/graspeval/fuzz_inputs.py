"""A prediction file with many kinds of corrupt samples beside clean ones (for the fuzz tests)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

DEMO = Path(__file__).resolve().parents[2] / "assets" / "demo"
N_CLEAN = 8


def _load(name: str) -> dict[str, np.ndarray]:
    with np.load(DEMO / name, allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


def _corruptions():
    """(sample id, expected reason substring or None when the sample is valid and must be scored, change)."""

    def edit(fn):
        def apply(v, pose, joints, oid):
            v, pose, joints = v.copy(), pose.copy(), joints.copy()
            out = fn(v, pose, joints)  # new (verts, pose, joints), or None after editing in place
            return (*(out if out is not None else (v, pose, joints)), oid)
        return apply

    def at(key, index, value):
        def fn(v, pose, joints):
            {"v": v, "pose": pose, "joints": joints}[key][index] = value
        return edit(fn)

    def stretch(v, pose, joints):
        pose[:3, :3] *= 1.2

    def hand(fn):
        return edit(lambda v, pose, joints: (fn(v), pose, joints))

    def mm(v, pose, joints):
        pose[:3, 3] *= 1000
        return v * 1000, pose, joints * 1000

    def reflect(v, pose, joints):
        pose[:3, 0] *= -1

    def shear(v, pose, joints):
        pose[0, 1] += 0.3

    def half(v):
        out = v.copy()
        out[: len(v) // 2] = v[0]  # half the hand on one point: hundreds of zero-area faces
        return out

    def far(v, pose, joints):
        return v + [0.0, 0.0, 8.0], pose, joints + [0.0, 0.0, 8.0]

    same = edit(lambda v, pose, joints: None)
    return [
        ("nan_verts", "NaN or Inf", at("v", (7, 1), np.nan)),
        ("inf_pose", "NaN or Inf", at("pose", (1, 3), np.inf)),
        ("nan_joints", "NaN or Inf", at("joints", 3, np.nan)),
        ("millimetres", "millimetres", edit(mm)),
        ("unknown_object", "unknown object", lambda v, pose, joints, oid: (v, pose, joints, "999_teapot")),
        ("non_rigid", "orthonormal", edit(stretch)),
        ("sheared", "orthonormal", edit(shear)),
        ("reflected", "det +1", edit(reflect)),
        ("dup", "duplicate id", same),
        ("dup", "duplicate id", hand(lambda v: v + 0.01)),
        ("new\nline", "control character", same),
        ("tab\tid", "control character", same),
        ("", "empty", same),
        # valid files whose hands are absurd: scored (a method's failure counts against it), never a crash
        ("collapsed", None, hand(lambda v: np.broadcast_to(v.mean(axis=0), v.shape).copy())),
        ("speck", None, hand(lambda v: (v - v.mean(axis=0)) * 1e-4 + v.mean(axis=0))),  # 0.02 mm across
        ("half_collapsed", None, hand(half)),
        ("flattened", None, hand(lambda v: np.c_[v[:, :2], np.full(len(v), v[:, 2].mean())])),
        ("exploded", None, hand(lambda v: (v - v.mean(axis=0)) * 20 + v.mean(axis=0))),
        ("far_away", None, edit(far)),
        ("<b>markup</b> & \"quotes\"", None, same),
    ]


@dataclass(frozen=True)
class FuzzFiles:
    """pred/gt with corrupt samples; clean_pred/clean_gt with only the samples that must be scored."""

    pred: Path
    gt: Path
    clean_pred: Path
    clean_gt: Path
    invalid: dict[str, str]  # sample id -> expected reason substring
    scored: tuple[str, ...]  # every sample id the skip-invalid run must score


def write_fuzz_files(folder: Path) -> FuzzFiles:
    """Write the fuzz prediction file (demo predictions, >= 10 % corrupt) and its ground truth."""
    pred, gt = _load("pred_medium.npz"), _load("gt.npz")
    rows = []  # (id, reason, verts, pose, joints, object_id, ground-truth row)
    for i in range(N_CLEAN + len(_corruptions())):
        rows.append((str(pred["sample_id"][i]), None, pred["hand_verts"][i].astype(np.float64),
                     pred["object_pose"][i].astype(np.float64), pred["hand_joints"][i].astype(np.float64),
                     str(pred["object_id"][i]), i))
    for k, (sid, reason, change) in enumerate(_corruptions()):
        _, _, v, pose, joints, oid, g = rows[N_CLEAN + k]
        rows[N_CLEAN + k] = (sid, reason, *change(v, pose, joints, oid), g)
    # interleave corrupt rows among the clean ones so positions differ from the clean-only file
    order = []
    clean, bad = rows[:N_CLEAN], rows[N_CLEAN:]
    for i, r in enumerate(clean):
        order.append(r)
        if i < len(bad):
            order.append(bad[i])
    order += bad[len(clean):]
    invalid = {r[0]: r[1] for r in order if r[1] is not None}
    scored = tuple(r[0] for r in order if r[1] is None)

    def write(path: Path, rs, source: dict, with_joints: bool):
        arrays = {
            "sample_id": np.array([r[0] for r in rs], dtype=str),
            "hand_verts": np.array([r[2] for r in rs], dtype=np.float32),
            "hand_model": np.asarray(str(source["hand_model"])),
            "object_id": np.array([r[5] for r in rs], dtype=str),
            "object_pose": np.array([r[3] for r in rs], dtype=np.float32),
        }
        if with_joints:
            arrays["hand_joints"] = np.array([r[4] for r in rs], dtype=np.float32)
        np.savez(path, **arrays)
        return path

    def gt_rows(rs):
        seen, out = set(), []
        for r in rs:
            if r[0] in seen or r[1] in ("control character", "empty"):
                continue
            seen.add(r[0])
            g = r[6]
            out.append((r[0], None, gt["hand_verts"][g], gt["object_pose"][g], gt["hand_joints"][g],
                        str(gt["object_id"][g]), g))
        return out

    good = [r for r in order if r[1] is None]
    return FuzzFiles(
        pred=write(folder / "pred.npz", order, pred, True), gt=write(folder / "gt.npz", gt_rows(order), gt, True),
        clean_pred=write(folder / "clean_pred.npz", good, pred, True),
        clean_gt=write(folder / "clean_gt.npz", gt_rows(good), gt, True), invalid=invalid, scored=scored)
