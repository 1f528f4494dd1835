"""What every finished evaluation writes: metrics.json, per_sample.csv, sources.json and the report."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

from graspeval.report.metrics_json import write_metrics
from graspeval.report.run_report import write_report
from graspeval.report.rundir import write_sources

__all__ = ["write_run_outputs"]


def write_run_outputs(out_dir: str | Path, results: Sequence[Any], object_ids: Mapping[str, str],
                      protocol: Mapping[str, Any], invalid: Mapping[str, list[str]], pred_path: Path,
                      gt_path: Path | None, objects_dir: Path | None, mano_dir: Path | None,
                      report: bool, extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Write the run's files into ``out_dir`` and return the metrics.json document.

    Args:
        results: ``StoredResult`` per evaluated sample, in input order.
        object_ids: sample_id -> object_id ("" for a hand without object).
        protocol: every parameter of the run (metrics.json ``protocol``).
        invalid: sample_id -> why it was not evaluated.
        report: also write report.md and report.html.
        extra: set-level metrics.json keys computed outside the per-sample jobs (--diversity), or None.
    """
    rows = [{"sample_id": sid, "reasons": r} for sid, r in invalid.items()]
    doc = write_metrics(out_dir, results, object_ids, protocol, rows, extra)
    write_sources(out_dir, pred_path, gt_path, objects_dir, mano_dir)
    if report:
        write_report(out_dir)
    return doc
