"""The benchmarks' own scoring conventions, re-implemented from their documented behaviour as test oracles.

FreiHAND eval.py and HO3D eval.py: per sample, ``align_w_scale`` (centre, divide by the Frobenius norm
+ 1e-8, ``scipy.linalg.orthogonal_procrustes`` - reflections allowed -, rescale) of joints on joints
and vertices on vertices; F-scores with strict ``<`` both ways on the raw and on the aligned vertices;
EvalUtil: per keypoint mean error and PCK ``<=`` over ``linspace(0, 0.05, 100)``, AUC by the trapezoid
rule / the range, then the mean over keypoints. HO3D adds ``align_sc_tr`` (scale from joint 0 to joint 4
of its order, wrist moved onto the true wrist). dex-ycb-toolkit hpe_eval.py: joints in mm, absolute,
root-relative and Procrustes, AUC over 0-50 mm.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import orthogonal_procrustes
from scipy.spatial import cKDTree


def align_w_scale(gt: np.ndarray, pred: np.ndarray) -> np.ndarray:
    t1, t2 = gt.mean(0), pred.mean(0)
    g, p = gt - t1, pred - t2
    s1 = np.linalg.norm(g) + 1e-8
    s2 = np.linalg.norm(p) + 1e-8
    g, p = g / s1, p / s2
    rot, s = orthogonal_procrustes(g, p)
    return (p @ rot.T) * s * s1 + t1


def align_sc_tr_ho3d_order(gt: np.ndarray, pred: np.ndarray) -> np.ndarray:
    s = np.linalg.norm(pred[4] - pred[0])
    p = pred / s if s > 0 else pred.copy()
    p = p * np.linalg.norm(gt[4] - gt[0])
    return p - p[0:1] + gt[0:1]


def fscore(gt: np.ndarray, pred: np.ndarray, th: float) -> float:
    d_gt = cKDTree(pred).query(gt)[0]
    d_pred = cKDTree(gt).query(pred)[0]
    recall, precision = np.mean(d_pred < th), np.mean(d_gt < th)
    return 0.0 if recall + precision == 0 else float(2 * recall * precision / (recall + precision))


def measures(errors: np.ndarray, vmax: float = 0.05, steps: int = 100) -> tuple[float, float]:
    """EvalUtil.get_measures from (N, K) errors: (mean over keypoints of the mean error, mean AUC)."""
    thresholds = np.linspace(0.0, vmax, steps)
    norm = np.trapezoid(np.ones_like(thresholds), thresholds)
    aucs = [np.trapezoid([np.mean(errors[:, k] <= t) for t in thresholds], thresholds) / norm
            for k in range(errors.shape[1])]
    return float(np.mean(errors.mean(0))), float(np.mean(aucs))


def freihand_scores(xyz, verts, xyz_pred, verts_pred, sc_tr: bool = False) -> dict[str, float]:
    """scores.txt of FreiHAND's (or with ``sc_tr``, HO3D's) eval.py for lists of per-sample arrays (metres)."""
    err = {k: [] for k in ("xyz", "xyz_al", "xyz_st", "mesh", "mesh_al")}
    f = {k: [] for k in ("f5", "f15", "f5_al", "f15_al")}
    for g, v, gp, vp in zip(xyz, verts, xyz_pred, verts_pred):
        err["xyz"].append(np.linalg.norm(g - gp, axis=1))
        err["xyz_al"].append(np.linalg.norm(g - align_w_scale(g, gp), axis=1))
        if sc_tr:
            err["xyz_st"].append(np.linalg.norm(g - align_sc_tr_ho3d_order(g, gp), axis=1))
        err["mesh"].append(np.linalg.norm(v - vp, axis=1))
        va = align_w_scale(v, vp)
        err["mesh_al"].append(np.linalg.norm(v - va, axis=1))
        for t in (5, 15):
            f[f"f{t}"].append(fscore(v, vp, t / 1000))
            f[f"f{t}_al"].append(fscore(v, va, t / 1000))
    out = {}
    for key, values in err.items():
        if values:
            out[f"{key}_mean3d"], out[f"{key}_auc3d"] = measures(np.array(values))
    return out | {f"f_score_{k}": float(np.mean(v)) for k, v in f.items()}


def dexycb_scores(joints_mm: np.ndarray, pred_mm: np.ndarray) -> dict[str, tuple[float, float]]:
    """hpe_eval.py: (MPJPE mm, AUC) absolute, root-relative and Procrustes, AUC over 0-50 mm."""
    ab = np.linalg.norm(joints_mm - pred_mm, axis=2)
    rr = np.linalg.norm((joints_mm - joints_mm[:, :1]) - (pred_mm - pred_mm[:, :1]), axis=2)
    pa = np.stack([np.linalg.norm(g - align_w_scale(g, p), axis=1) for g, p in zip(joints_mm, pred_mm)])
    return {name: measures(e, 50.0, 100) for name, e in (("absolute", ab), ("root-relative", rr), ("procrustes", pa))}
