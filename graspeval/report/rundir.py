"""A finished run's folder read back (metrics.json, per_sample.csv, sources.json) and the metric table."""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from graspeval.files import atomic_write_text, sha256_file

__all__ = [
    "METRICS",
    "METRIC_BY_KEY",
    "OPTIONAL_METRICS",
    "SOURCES_NAME",
    "MetricSpec",
    "RunData",
    "RunFolderError",
    "check_source",
    "load_run",
    "write_sources",
]

SOURCES_NAME = "sources.json"
SOURCES_SCHEMA = "graspeval.sources/1"
ERR_NOT_A_RUN = "{path}: not a graspeval run folder (no metrics.json; make one with `graspeval evaluate ... --out {path}`)"


@dataclass(frozen=True)
class MetricSpec:
    """How a dataset metric is shown and judged.

    key: the metrics.json key (report units). label: its name in tables. unit: the report unit
    ("" for ratios). better: "lower" (errors: a larger value is worse) or "higher" (scores).
    sample_key: the per_sample.csv column whose paired differences estimate the change of this
    metric, or None when the metric is not a mean of per-sample values (AUC is pooled, a standard
    deviation is not a mean). fmt: number format in tables.
    """

    key: str
    label: str
    unit: str
    better: str
    sample_key: str | None
    fmt: str = ".2f"


# Every metric of metrics.json, in the order of the paper's table first.
METRICS: tuple[MetricSpec, ...] = (
    MetricSpec("mpjpe_cm", "MPJPE", "cm", "lower", "mpjpe_cm"),
    MetricSpec("mpvpe_cm", "MPVPE", "cm", "lower", "mpvpe_cm"),
    MetricSpec("pd_mm", "PD", "mm", "lower", "pd_mm"),
    MetricSpec("siv_cm3", "SIV", "cm^3", "lower", "siv_cm3"),
    MetricSpec("siv_exact_cm3", "SIV exact", "cm^3", "lower", "siv_exact_cm3"),
    MetricSpec("sd_cm", "SD (pybullet)", "cm", "lower", "sd_cm"),
    MetricSpec("contact_ratio", "contact ratio", "", "higher", "in_contact", ".3f"),
    MetricSpec("contact_iou", "contact IoU", "", "higher", "contact_iou", ".3f"),
    MetricSpec("f5", "F@5mm", "", "higher", "f5", ".3f"),
    MetricSpec("f15", "F@15mm", "", "higher", "f15", ".3f"),
    MetricSpec("auc", "AUC 0-50mm", "", "higher", None, ".3f"),
    MetricSpec("rr_mpjpe_cm", "RR-MPJPE", "cm", "lower", "rr_mpjpe_cm"),
    MetricSpec("rr_mpvpe_cm", "RR-MPVPE", "cm", "lower", "rr_mpvpe_cm"),
    MetricSpec("pa_mpjpe_cm", "PA-MPJPE", "cm", "lower", "pa_mpjpe_cm"),
    MetricSpec("pa_mpvpe_cm", "PA-MPVPE", "cm", "lower", "pa_mpvpe_cm"),
    MetricSpec("sd_std_cm", "SD std", "cm", "lower", None),
    MetricSpec("sd_mujoco_cm", "SD (MuJoCo)", "cm", "lower", "sd_mujoco_cm"),
    MetricSpec("sd_engine_agreement", "engine agreement", "", "higher", None, ".3f"),
    MetricSpec("st_mpjpe_cm", "ST-MPJPE (HO3D scale-translation)", "cm", "lower", "st_mpjpe_cm"),
    MetricSpec("f5_unaligned", "F@5mm unaligned", "", "higher", "f5_unaligned", ".3f"),
    MetricSpec("f15_unaligned", "F@15mm unaligned", "", "higher", "f15_unaligned", ".3f"),
    MetricSpec("auc_unaligned", "AUC 0-50mm unaligned", "", "higher", None, ".3f"),
    MetricSpec("auc_rr", "AUC 0-50mm root-relative", "", "higher", None, ".3f"),
    MetricSpec("auc_st", "AUC 0-50mm scale-translation", "", "higher", None, ".3f"),
) + (  # the metrics a run has only when asked (--stability six, --q1, --contact-truth, --diversity): OPTIONAL_METRICS
    MetricSpec("stable6_rate", "six-direction stability (pybullet)", "", "higher", "stable6", ".3f"),
    MetricSpec("stable6_rate_mujoco", "six-direction stability (MuJoCo)", "", "higher", "stable6_mujoco", ".3f"),
    MetricSpec("stable6_engine_agreement", "six-direction engine agreement", "", "higher", None, ".3f"),
    MetricSpec("q1", "Q1 (Ferrari-Canny, friction cones)", "", "higher", "q1", ".4f"),
    MetricSpec("q1_graspit", "graspit measure (GraspTTA; lower: closer to closure)", "", "lower", "q1_graspit", ".3f"),
    MetricSpec("contact_precision", "contact precision @4mm", "", "higher", "contact_precision", ".3f"),
    MetricSpec("contact_recall", "contact recall @4mm", "", "higher", "contact_recall", ".3f"),
    MetricSpec("contact_f1", "contact F1 @4mm", "", "higher", "contact_f1", ".3f"),
    MetricSpec("contact_f1_2mm", "contact F1 @2mm", "", "higher", "contact_f1_2mm", ".3f"),
    MetricSpec("contact_dev_mm", "contact deviation (ARCTIC)", "mm", "lower", "contact_dev_mm"),
    MetricSpec("diversity_entropy", "diversity entropy (HALO)", "", "higher", None, ".3f"),
    MetricSpec("diversity_cluster_cm", "diversity cluster size (HALO)", "cm", "higher", None),
)
OPTIONAL_METRICS = frozenset(("stable6_rate", "stable6_rate_mujoco", "stable6_engine_agreement", "q1", "q1_graspit",
                              "contact_precision", "contact_recall", "contact_f1", "contact_f1_2mm", "contact_dev_mm",
                              "diversity_entropy", "diversity_cluster_cm"))
METRIC_BY_KEY: dict[str, MetricSpec] = {m.key: m for m in METRICS}


class RunFolderError(ValueError):
    """A folder that is not a finished run, or whose files cannot be read."""


@dataclass(frozen=True)
class RunData:
    """One run, as its folder holds it.

    metrics: the metrics.json document. rows: per_sample.csv rows (str -> str, '' for none).
    sources: sources.json (input paths and hashes) or None for a run written before it existed.
    """

    path: Path
    metrics: Mapping[str, Any]
    rows: tuple[Mapping[str, str], ...] = field(repr=False)
    sources: Mapping[str, Any] | None = None

    @property
    def name(self) -> str:
        """The folder's name."""
        return self.path.name

    def values(self, column: str, ok_only: bool = True) -> dict[str, float]:
        """sample_id -> float value of a per_sample.csv column (empty cells left out)."""
        out = {}
        for r in self.rows:
            if ok_only and r.get("status") != "ok":
                continue
            cell = r.get(column, "")
            if cell not in ("", None):
                out[r["sample_id"]] = _number(cell)
        return out

    @property
    def simulated(self) -> bool:
        """True when at least one sample has a pybullet SD."""
        return bool(self.values("sd_cm"))


def _number(cell: str) -> float:
    if cell in ("True", "False"):
        return 1.0 if cell == "True" else 0.0
    return float(cell)


def load_run(path: str | Path) -> RunData:
    """Read a run folder; raises RunFolderError naming the missing or unreadable file."""
    path = Path(path)
    metrics_path = path / "metrics.json"
    if not metrics_path.is_file():
        raise RunFolderError(ERR_NOT_A_RUN.format(path=path))
    try:
        metrics = json.loads(metrics_path.read_text(encoding="utf-8"))
        with open(path / "per_sample.csv", newline="", encoding="utf-8") as f:
            rows = tuple(csv.DictReader(f))
    except (OSError, json.JSONDecodeError) as err:
        raise RunFolderError(f"{path}: cannot read the run's files ({err})") from err
    if metrics.get("schema") != "graspeval.metrics/1":
        raise RunFolderError(f"{metrics_path}: schema: expected 'graspeval.metrics/1', got {metrics.get('schema')!r}")
    sources_path = path / SOURCES_NAME
    sources = json.loads(sources_path.read_text(encoding="utf-8")) if sources_path.is_file() else None
    return RunData(path, metrics, rows, sources)


def _entry(path: str | Path | None) -> dict[str, Any] | None:
    if path is None:
        return None
    path = Path(path).resolve()
    return {"path": str(path), "sha256": sha256_file(path) if path.is_file() else None}


def write_sources(out_dir: str | Path, pred: str | Path, gt: str | Path | None = None,
                  objects_dir: str | Path | None = None, mano_dir: str | Path | None = None) -> dict[str, Any]:
    """Record where a run's inputs live (absolute paths, sha256) in ``out_dir/sources.json``.

    The report reads them back to draw the worst samples, so ``graspeval report DIR`` needs only
    the folder (and the input files where they were).
    """
    doc = {"schema": SOURCES_SCHEMA, "pred": _entry(pred), "gt": _entry(gt),
           "objects_dir": None if objects_dir is None else str(Path(objects_dir).resolve()),
           "mano_dir": None if mano_dir is None else str(Path(mano_dir).resolve())}
    out = Path(out_dir) / SOURCES_NAME
    atomic_write_text(out, json.dumps(doc, indent=2) + "\n")
    return doc


def check_source(entry: Mapping[str, Any] | None) -> tuple[Path | None, str | None]:
    """(path, None) when the recorded input file is still there unchanged, else (None, reason)."""
    if entry is None:
        return None, "no input file recorded"
    path = Path(entry["path"])
    if not path.is_file():
        return None, f"{path} is no longer there"
    if entry.get("sha256") and sha256_file(path) != entry["sha256"]:
        return None, f"{path} changed since the run (sha256 differs)"
    return path, None
