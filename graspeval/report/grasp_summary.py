"""metrics.json keys and per_sample.csv columns of the metrics beyond SD: Q1, contact against the truth, stability."""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from graspeval.physics.stability import DIRECTION_KEYS, stability_fields

__all__ = ["CONTACT_TRUTH_COLUMNS", "EXTRA_COLUMN_UNITS", "Q1_COLUMNS", "STABILITY_COLUMNS", "grasp_summary"]

Q1_COLUMNS = ("q1", "q1_contacts", "q1_graspit")
CONTACT_TRUTH_COLUMNS = ("contact_precision", "contact_recall", "contact_f1", "contact_precision_2mm",
                         "contact_recall_2mm", "contact_f1_2mm", "contact_dev_mm")
STABILITY_COLUMNS = stability_fields("") + stability_fields("_convex_hand") + stability_fields("_mujoco") + ("stable6_error",)
# column -> (stored per-sample key, factor to report units), for the columns that change unit
EXTRA_COLUMN_UNITS = {"contact_dev_mm": ("contact_dev_m", 1000.0)}


def _values(ok: Sequence[Mapping[str, Any]], key: str) -> np.ndarray:
    return np.array([m[key] for m in ok if m.get(key) is not None], dtype=np.float64)


def _mean(values: np.ndarray, factor: float = 1.0) -> float | None:
    return None if values.size == 0 else float(values.mean() * factor)


def _q1(ok: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    q1, graspit = _values(ok, "q1"), _values(ok, "q1_graspit")
    return {"q1": _mean(q1), "q1_force_closure": _mean((q1 > 0).astype(float)), "q1_graspit": _mean(graspit),
            "q1_graspit_n": int(graspit.size)}


def _contact_truth(ok: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    out = {key: _mean(_values(ok, key)) for key in CONTACT_TRUTH_COLUMNS if key != "contact_dev_mm"}
    out["contact_dev_mm"] = _mean(_values(ok, "contact_dev_m"), 1000.0)
    return out


def _rates(ok: Sequence[Mapping[str, Any]], suffix: str, threshold_cm: float) -> dict[str, Any]:
    stable = _values(ok, f"stable6{suffix}")
    out: dict[str, Any] = {f"stable6_rate{suffix}": _mean(stable),
                           f"stable6_count{suffix}": _mean(_values(ok, f"stable6_count{suffix}"))}
    for k in DIRECTION_KEYS:
        out[f"stable6_rate{suffix}_{k}"] = _mean((_values(ok, f"disp6{suffix}_{k}_cm") < threshold_cm).astype(float))
    return out


def _agreement(ok: Sequence[Mapping[str, Any]], threshold_cm: float, a: str, b: str) -> dict[str, Any]:
    """Share of samples whose verdicts of runs ``a`` and ``b`` (field suffixes) agree, stable6 and per direction."""
    both = [m for m in ok if m.get(f"stable6{a}") is not None and m.get(f"stable6{b}") is not None]
    out: dict[str, Any] = {"n": len(both), "stable6": _mean(np.array([m[f"stable6{a}"] == m[f"stable6{b}"]
                                                                       for m in both], dtype=float))}
    for k in DIRECTION_KEYS:
        pairs = [(m[f"disp6{a}_{k}_cm"], m[f"disp6{b}_{k}_cm"]) for m in both]
        out[k] = _mean(np.array([(x < threshold_cm) == (y < threshold_cm) for x, y in pairs], dtype=float))
    return out


def grasp_summary(ok: Sequence[Mapping[str, Any]], protocol: Mapping[str, Any]) -> tuple[dict[str, Any], tuple[str, ...]]:
    """(metrics.json keys, extra per_sample.csv columns) of the metrics the run asked for; ({}, ()) for none.

    ok: per-sample metrics of the samples evaluated without error. protocol: the run's protocol (its
    ``q1``, ``contact_truth`` and ``stability`` entries say what was asked).

    Keys: q1 (mean), q1_force_closure (share with q1 > 0), q1_graspit (mean over the samples where a finger
    touches) and q1_graspit_n; contact_precision / recall / f1 (+ _2mm) and contact_dev_mm (means);
    stable6_rate (mean of stable6), stable6_count (mean), stable6_rate_<dir> per direction, the same with
    _convex_hand (pybullet on MuJoCo's convex hand) and _mujoco, stable6_engine_agreement (share of samples whose
    stable6 verdicts agree, protocol against MuJoCo) and stable6_agreement (each pair of runs, per direction, n).
    """
    doc: dict[str, Any] = {}
    columns: tuple[str, ...] = ()
    if protocol.get("q1"):
        doc |= _q1(ok)
        columns += Q1_COLUMNS
    if protocol.get("contact_truth"):
        doc |= _contact_truth(ok)
        columns += CONTACT_TRUTH_COLUMNS
    stability = protocol.get("stability")
    if stability:
        threshold = float(stability["threshold_cm"])
        doc |= _rates(ok, "", threshold)
        columns += stability_fields("")
        if "mujoco" in stability["engines"]:
            convex = any(m.get("stable6_convex_hand") is not None for m in ok)
            for suffix in ("_convex_hand", "_mujoco") if convex else ("_mujoco",):
                doc |= _rates(ok, suffix, threshold)
                columns += stability_fields(suffix)
            pairs = {"protocol_vs_mujoco": ("", "_mujoco")}
            if convex:
                pairs |= {"convex_hand_vs_mujoco": ("_convex_hand", "_mujoco"), "protocol_vs_convex_hand": ("", "_convex_hand")}
            doc["stable6_agreement"] = {name: _agreement(ok, threshold, a, b) for name, (a, b) in pairs.items()}
            doc["stable6_engine_agreement"] = doc["stable6_agreement"]["protocol_vs_mujoco"]["stable6"]
        doc["n_stable6_failed"] = sum(1 for m in ok if m.get("stable6_error") is not None)
        columns += ("stable6_error",)
    return doc, columns
