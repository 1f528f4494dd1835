"""Dataset metrics from the stored per-sample results: ``metrics.json`` and ``per_sample.csv``."""

from __future__ import annotations

import csv
import io
import json
import platform
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from graspeval import __version__
from graspeval.files import atomic_write_text
from graspeval.metrics.penetration import MODE_NOTES, PD_CONFIRM_TOL_M
from graspeval.metrics.pose import auc_pck
from graspeval.physics.crosscheck import crosscheck_summary
from graspeval.physics.jitter import run_jitter_summary
from graspeval.physics.provenance import sd_provenance
from graspeval.report.grasp_summary import EXTRA_COLUMN_UNITS, grasp_summary

__all__ = [
    "METRICS_SCHEMA",
    "METRIC_KEYS",
    "SAMPLE_COLUMNS",
    "aggregate",
    "penetration_modes",
    "per_sample_rows",
    "write_metrics",
]

METRICS_SCHEMA = "graspeval.metrics/1"
METRIC_KEYS = (
    "mpjpe_cm", "mpvpe_cm", "rr_mpjpe_cm", "rr_mpvpe_cm", "pa_mpjpe_cm", "pa_mpvpe_cm", "f5", "f15",
    "auc", "pd_mm", "siv_cm3", "siv_exact_cm3", "contact_ratio", "contact_iou", "sd_cm", "sd_std_cm", "sd_mujoco_cm",
    "sd_engine_agreement", "st_mpjpe_cm", "f5_unaligned", "f15_unaligned", "auc_unaligned", "auc_rr", "auc_st",
)
# report key -> (stored per-sample key, factor from stored units to report units)
_MEANS = {
    "mpjpe_cm": ("mpjpe_m", 100.0), "mpvpe_cm": ("mpvpe_m", 100.0),
    "rr_mpjpe_cm": ("rr_mpjpe_m", 100.0), "rr_mpvpe_cm": ("rr_mpvpe_m", 100.0),
    "pa_mpjpe_cm": ("pa_mpjpe_m", 100.0), "pa_mpvpe_cm": ("pa_mpvpe_m", 100.0),
    "f5": ("f5", 1.0), "f15": ("f15", 1.0), "pd_mm": ("pd_m", 1000.0), "siv_cm3": ("siv_m3", 1e6),
    "siv_exact_cm3": ("siv_exact_m3", 1e6),
    "contact_iou": ("contact_iou", 1.0), "sd_cm": ("sd_cm", 1.0), "sd_mujoco_cm": ("sd_mujoco_cm", 1.0),
    "st_mpjpe_cm": ("st_mpjpe_m", 100.0), "f5_unaligned": ("f5_unaligned", 1.0),
    "f15_unaligned": ("f15_unaligned", 1.0),
}
# AUC key -> the per-sample joint errors it pools: Procrustes (FreiHAND's headline), unaligned,
# root-relative (DexYCB) and scale-translation (HO3D).
_AUCS = {"auc": "pa_joint_errors_m", "auc_unaligned": "joint_errors_m", "auc_rr": "rr_joint_errors_m",
         "auc_st": "st_joint_errors_m"}
# per-sample columns of the published penetration modes (empty in the default modes)
_ARTEFACT_COLUMNS = {"pd_exact_test_mm": ("pd_exact_test_m", 1000.0), "siv_solid_cm3": ("siv_solid_m3", 1e6)}
_LISTED_IDS = 50  # sample ids listed per artefact in metrics.json (the count is always complete)
SAMPLE_COLUMNS = ("sample_id", "object_id", "status", "error", "mpjpe_cm", "mpvpe_cm", "rr_mpjpe_cm",
                  "rr_mpvpe_cm", "pa_mpjpe_cm", "pa_mpvpe_cm", "f5", "f15", "pd_mm", "siv_cm3",
                  "siv_exact_cm3", "in_contact", "contact_iou", "n_inside", "sd_cm", "sd_mujoco_cm", "sd_convex_hand_cm",
                  "sim_error", "st_mpjpe_cm", "f5_unaligned", "f15_unaligned",
                  "pd_exact_test_mm", "n_inside_unconfirmed", "cutoff_skipped_share", "siv_solid_cm3",
                  "sd_jitter_std_cm", "sd_jitter_range_cm", "sd_verdict_flips")
# columns added after SAMPLE_COLUMNS when the run has replicates (--sd-replicates K > 0); K = 0 files keep the
# published protocol's columns byte for byte
REPLICATE_COLUMNS = ("sd_single_cm", "sd_stable_prob")
AUC_ZERO_M = 1e-12  # joint errors below this (float noise of the alignment, ~1e-16 m) count as exactly 0
STABLE_THRESHOLD_CM = 2.0  # PROTOCOLS.md: the engines agree when both are below or both above


def _values(results: Sequence[Mapping[str, Any]], key: str) -> np.ndarray:
    return np.array([r[key] for r in results if r.get(key) is not None], dtype=np.float64)


def _mean(values: np.ndarray, factor: float = 1.0) -> float | None:
    return None if values.size == 0 else float(values.mean() * factor)


def _auc(results: Sequence[Mapping[str, Any]], key: str = "pa_joint_errors_m") -> float | None:
    errors = [r[key] for r in results if r.get(key) is not None]
    if not errors:
        return None
    errors = np.array(errors, dtype=np.float64)
    # the PCK curve starts at a 0 mm threshold: without the floor a perfect prediction scores 0.995
    return auc_pck(np.where(errors < AUC_ZERO_M, 0.0, errors), 0.05, 100)


def _sd_agreement(results: Sequence[Mapping[str, Any]], threshold_cm: float) -> float | None:
    pairs = [(r["sd_cm"], r["sd_mujoco_cm"]) for r in results
             if r.get("sd_cm") is not None and r.get("sd_mujoco_cm") is not None]
    if not pairs:
        return None
    return float(np.mean([(a < threshold_cm) == (b < threshold_cm) for a, b in pairs]))


def aggregate(ok_metrics: Sequence[Mapping[str, Any]],
              stable_threshold_cm: float = STABLE_THRESHOLD_CM) -> dict[str, float | None]:
    """The dataset metrics (``METRIC_KEYS``, report units) over the samples evaluated without error.

    Means of per-sample values; ``auc``: PCK AUC over 0-50 mm of the Procrustes-aligned joint errors
    pooled over samples (``auc_unaligned``, ``auc_rr``, ``auc_st``: of the unaligned, root-relative and
    scale-translation-aligned ones); ``contact_ratio``: share of samples in contact; ``sd_std_cm``: population
    standard deviation. None where no sample has the value (no ground truth, no simulation).
    """
    out: dict[str, float | None] = dict.fromkeys(METRIC_KEYS)
    for key, (src, factor) in _MEANS.items():
        out[key] = _mean(_values(ok_metrics, src), factor)
    for auc_key, errors_key in _AUCS.items():
        out[auc_key] = _auc(ok_metrics, errors_key)
    flags = _values(ok_metrics, "in_contact")
    out["contact_ratio"] = _mean(flags)
    sd = _values(ok_metrics, "sd_cm")
    out["sd_std_cm"] = None if sd.size == 0 else float(sd.std())
    out["sd_engine_agreement"] = _sd_agreement(ok_metrics, stable_threshold_cm)
    return out


def per_sample_rows(results: Sequence[Any], object_ids: Mapping[str, str],
                    columns: Sequence[str] = SAMPLE_COLUMNS) -> list[dict[str, Any]]:
    """One row per stored result (``StoredResult``), ``columns``, report units, None as ''."""
    rows = []
    for r in results:
        m = r.metrics
        row: dict[str, Any] = {"sample_id": r.sample_id, "object_id": object_ids.get(r.sample_id, ""),
                               "status": r.status, "error": r.error or ""}
        for key in columns[4:]:
            src, factor = _MEANS.get(key) or _ARTEFACT_COLUMNS.get(key) or EXTRA_COLUMN_UNITS.get(key) or (key, None)
            value = m.get(src)
            if value is not None and factor is not None:
                value = float(value) * factor
            row[key] = "" if value is None else value
        rows.append(row)
    return rows


def _ids_where(ok: Sequence[Mapping[str, Any]], test) -> dict[str, Any]:
    ids = [m["sample_id"] for m in ok if test(m)]
    return {"n": len(ids), "sample_ids": ids[:_LISTED_IDS], "listed": min(len(ids), _LISTED_IDS)}


def penetration_modes(ok: Sequence[Mapping[str, Any]], protocol: Mapping[str, Any]) -> dict[str, Any]:
    """What the run's PD and SIV modes reproduce, their known artefact, and the artefact as measured on
    this run (published modes only).

    Args:
        ok: per-sample metrics of the samples evaluated without error, each with its ``sample_id``.
        protocol: the run's protocol (``pd_mode``, ``siv_mode``).

    Returns:
        {"pd": {...}, "siv": {...}}, each with mode, reproduces, artefact and measured (None in the
        default modes). PD measured: cutoff_skipped_share mean and max (share of the object's
        triangles the published cutoff skips, per sample), the samples with inside vertices the
        exact test does not confirm and those whose PD it does not confirm (count and ids), and the
        mean PD by the exact test. SIV measured: the mean solid SIV of the same samples.
    """
    pd_mode, siv_mode = protocol.get("pd_mode", "default"), protocol.get("siv_mode", "solid")
    out: dict[str, Any] = {"pd": {"mode": pd_mode, **MODE_NOTES.get(f"pd:{pd_mode}", {}), "measured": None},
                           "siv": {"mode": siv_mode, **MODE_NOTES.get(f"siv:{siv_mode}", {}), "measured": None}}
    rows = [m for m in ok if m.get("pd_exact_test_m") is not None]
    if rows:
        share = _values(rows, "cutoff_skipped_share")
        out["pd"]["measured"] = {
            "n_samples": len(rows),
            "cutoff_skipped_share_mean": float(share.mean()), "cutoff_skipped_share_max": float(share.max()),
            "inside_unconfirmed": _ids_where(rows, lambda m: m["n_inside_unconfirmed"] > 0),
            "n_inside_vertices_unconfirmed": int(_values(rows, "n_inside_unconfirmed").sum()),
            "inside_missed": _ids_where(rows, lambda m: m["n_inside_missed"] > 0),
            "pd_unconfirmed": _ids_where(rows, lambda m: abs(m["pd_m"] - m["pd_exact_test_m"]) > PD_CONFIRM_TOL_M),
            "pd_mm": _mean(_values(rows, "pd_m"), 1000.0),
            "pd_exact_test_mm": _mean(_values(rows, "pd_exact_test_m"), 1000.0),
        }
    rows = [m for m in ok if m.get("siv_solid_m3") is not None]
    if rows:
        out["siv"]["measured"] = {"n_samples": len(rows), "siv_cm3": _mean(_values(rows, "siv_m3"), 1e6),
                                  "siv_solid_cm3": _mean(_values(rows, "siv_solid_m3"), 1e6)}
    return out


# packages whose numerics a run's numbers depend on (the engines above all: SD moves with their versions)
NUMERIC_PACKAGES = ("scipy", "pybullet", "mujoco", "coacd", "manifold3d")


def _versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    import trimesh  # heavy: only when a run's metrics are written

    out = {"graspeval": __version__, "numpy": np.__version__, "trimesh": trimesh.__version__,
           "python": platform.python_version()}
    for name in NUMERIC_PACKAGES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "not installed"
    out["machine"] = platform.machine()
    return out


def replicate_metrics(ok: Sequence[Mapping[str, Any]], summary: Mapping[str, Any]) -> dict[str, Any]:
    """metrics.json keys of a replicated run: ``sd_noise_cm`` (95 % half-width of mean SD from the simulation
    alone), ``sd_single_cm`` (mean of the unperturbed runs, the published protocol's number on the same
    samples) and ``sd_stable_prob`` (mean per-sample probability of the stable verdict over the runs)."""
    single = _values(ok, "sd_single_cm")
    prob = _values(ok, "sd_stable_prob")
    return {"sd_noise_cm": summary.get("sd_noise_cm"), "sd_single_cm": float(single.mean()) if single.size else None,
            "sd_stable_prob": float(prob.mean()) if prob.size else None}


def write_metrics(out_dir: str | Path, results: Sequence[Any], object_ids: Mapping[str, str],
                  protocol: Mapping[str, Any], invalid: Sequence[Mapping[str, Any]],
                  extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Write ``metrics.json`` and ``per_sample.csv`` atomically into ``out_dir``; return the JSON dict.

    Args:
        results: ``StoredResult`` per evaluated sample, in input order.
        object_ids: sample_id -> object_id.
        protocol: every parameter of the run.
        invalid: [{"sample_id", "reasons"}] for samples skipped before evaluation.
        extra: set-level keys computed by the caller (--diversity), added as they are; None: none.
    """
    out_dir = Path(out_dir)
    ok = [r.metrics for r in results if r.status == "ok"]
    simulation = protocol.get("simulation") or {}
    threshold = float(simulation.get("stable_threshold_cm", STABLE_THRESHOLD_CM))
    # with the simulation on, a sample that failed as a whole (e.g. its worker crashed) has no SD either
    lost = sum(1 for r in results if r.status != "ok") if simulation else 0
    doc: dict[str, Any] = {
        "schema": METRICS_SCHEMA,
        "n_samples": len(results),
        "n_ok": len(ok),
        "n_invalid": len(invalid),
        "n_sim_failed": sum(1 for m in ok if m.get("sim_error") is not None) + lost,
    }
    doc |= aggregate(ok, threshold)
    doc["sd_provenance"] = sd_provenance(simulation)  # which protocol each SD is, comparable to published or not
    doc["sd_crosscheck"] = crosscheck_summary(
        [{"sample_id": r.sample_id, **r.metrics} for r in results if r.status == "ok"], threshold)
    doc["penetration_modes"] = penetration_modes(
        [{"sample_id": r.sample_id, **r.metrics} for r in results if r.status == "ok"], protocol)
    jitter = simulation.get("jitter") or {}
    doc["sd_jitter"] = run_jitter_summary(ok, int(jitter.get("k", 0)), float(jitter.get("max_offset_m", 0.0)))
    columns = SAMPLE_COLUMNS
    if doc["sd_jitter"] is not None:  # replicated SD: its single-run mean, noise and verdict probability
        columns = SAMPLE_COLUMNS + REPLICATE_COLUMNS
        doc |= replicate_metrics(ok, doc["sd_jitter"])
    grasp_doc, grasp_columns = grasp_summary(ok, protocol)  # only what the run asked for (--q1, --stability, ...)
    doc |= grasp_doc | dict(extra or {})
    columns = columns + grasp_columns
    doc["protocol"] = dict(protocol)
    doc["invalid"] = [dict(i) for i in invalid]
    doc["failed"] = [{"sample_id": r.sample_id, "error": r.error} for r in results if r.status != "ok"]
    doc["versions"] = _versions()
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(columns), lineterminator="\n")
    writer.writeheader()
    writer.writerows(per_sample_rows(results, object_ids, columns))
    atomic_write_text(out_dir / "per_sample.csv", buf.getvalue())
    atomic_write_text(out_dir / "metrics.json", json.dumps(doc, indent=2) + "\n")
    return doc
