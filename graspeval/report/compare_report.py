"""compare.md, self-contained compare.html and compare.json from a comparison document."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping

from graspeval.files import atomic_write_text
from graspeval.physics.provenance import sd_key_tag
from graspeval.report.compare import ZERO_TOL
from graspeval.report.html import write_html
from graspeval.report.jitter_section import compare_jitter_blocks
from graspeval.report.markdown import Block, Bullets, Figure, Heading, Paragraph, Table, fmt_value, write_markdown
from graspeval.report.plots import pareto_png
from graspeval.report.rundir import METRIC_BY_KEY, METRICS

__all__ = ["build_compare_report", "pareto_axes", "write_compare"]


def _sd_label(run: Mapping[str, Any]) -> str:
    prov = run.get("sd_provenance")
    if not prov:
        return ""
    return (f" (SD: protocol {prov['protocol']}, "
            f"{'comparable' if prov['comparable_to_published'] else 'not comparable'} to published SD)")


def _sd_key_label(result: Mapping[str, Any], key: str) -> str:
    """' [protocol; (not) comparable to published]' for an SD key when every simulated run says the same."""
    tags = {sd_key_tag(r["sd_provenance"], key) for r in result["runs"] if r.get("sd_provenance")}
    return tags.pop() if len(tags) == 1 else ""


def _runs_block(result: Mapping[str, Any]) -> list[Block]:
    boot = result["bootstrap"]
    items = [f"{r['name']}{' (baseline)' if r['name'] == result['baseline'] else ''}: {r['path']}, "
             f"{r['n_samples']} samples, {'simulated' if r['simulated'] else 'not simulated'}{_sd_label(r)}"
             for r in result["runs"]]
    items.append(f"paired differences: {boot['method']}; {boot['n_boot']} resamples, seed {boot['seed']}, "
                 f"{boot['level']:.0%} intervals")
    blocks: list[Block] = [Heading("Runs"), Bullets(tuple(items))]
    statements = dict.fromkeys((r.get("sd_provenance") or {}).get("statement") for r in result["runs"])
    blocks += [Paragraph(s, note=True) for s in statements if s]
    if result["mismatches"]:
        blocks += [Paragraph("Compared with --allow-mismatch although the runs differ:"),
                   Bullets(tuple(result["mismatches"]))]
    return blocks


def _gates_block(result: Mapping[str, Any]) -> list[Block]:
    if not result["gates"]:
        return []
    rows = []
    for g in result["gates"]:
        spec = METRIC_BY_KEY[g["metric"]]
        interval = g.get("interval")
        shown = "mean only" if interval is None else f"[{interval[0]:+{spec.fmt}}, {interval[1]:+{spec.fmt}}]"
        if g.get("sim_noise_unknown"):
            shown += " (no replicates: " + ", ".join(g["sim_noise_unknown"]) + ")"
        rows.append((g["rule"], g["run"], fmt_value(g["baseline"], spec.fmt), fmt_value(g["value"], spec.fmt),
                     f"{g['worsening']:+{spec.fmt}}", shown, fmt_value(g["limit"], spec.fmt),
                     "FAIL" if g["failed"] else "pass"))
    rule = result.get("gate_rule", "mean")
    how = ("a run fails when the whole paired 95 % interval of its worsening lies beyond the limit (its near end "
           "does); for SD the interval holds both runs' simulation noise (sd_noise_cm, from --sd-replicates) beside "
           "the sampling interval; a metric without per-sample values is judged on its mean"
           if rule == "interval" else "a run fails when its mean worsening exceeds the limit (--gate mean)")
    return [Heading("Regression gate"),
            Table(("rule", "run", "baseline", "run value", "worse by", "95 % interval of worse by", "limit", "result"),
                  tuple(rows), "gates",
                  "worse by: increase for error metrics, decrease for scores (see the direction column below); "
                  + how)]


def _shown_metrics(result: Mapping[str, Any]) -> list[str]:
    return [s.key for s in METRICS if any(r["metrics"].get(s.key) is not None for r in result["runs"])]


def _change(d: Mapping[str, Any], fmt: str) -> str:
    if d["value"] is None:
        return "-"
    if d["diff"] is None:
        return fmt_value(d["value"], fmt)
    rel = "" if d["rel"] is None else f", {d['rel']:+.1%}"
    return f"{d['value']:{fmt}} ({d['diff']:+{fmt}}{rel})"


def _metrics_block(result: Mapping[str, Any]) -> list[Block]:
    base = result["baseline"]
    others = list(result["differences"])
    base_metrics = next(r["metrics"] for r in result["runs"] if r["name"] == base)
    rows = []
    for key in _shown_metrics(result):
        spec = METRIC_BY_KEY[key]
        cells = [spec.label + _sd_key_label(result, key), spec.unit or "ratio", f"{spec.better} is better", fmt_value(base_metrics.get(key), spec.fmt)]
        cells += [_change(result["differences"][n][key], spec.fmt) for n in others]
        rows.append(tuple(cells))
    return [Heading("Metrics"),
            Table(("metric", "unit", "direction", f"{base} (baseline)", *others), tuple(rows), "metrics",
                  "each run: value (difference to the baseline, relative difference)")]


def _paired_block(result: Mapping[str, Any]) -> list[Block]:
    rows = []
    for name, per_metric in result["paired"].items():
        for key, ci in per_metric.items():
            spec = METRIC_BY_KEY[key]
            if ci["low"] > ZERO_TOL or ci["high"] < -ZERO_TOL:
                worse = (ci["mean"] > 0) == (spec.better == "lower")
                verdict = "worse" if worse else "better"
            else:
                verdict = "no clear change"
            rows.append((name, spec.label, spec.unit or "ratio", str(ci["n"]), f"{ci['mean']:+{spec.fmt}}",
                         f"[{ci['low']:+{spec.fmt}}, {ci['high']:+{spec.fmt}}]", verdict))
    level = result["bootstrap"]["level"]
    note = ("contact ratio: difference of the per-sample in-contact flags. AUC and the SD standard deviation are "
            "not means over samples and have no paired interval.")
    return [Heading("Paired per-sample differences (run minus baseline)"),
            Table(("run", "metric", "unit", "pairs", "mean difference", f"{level:.0%} CI", "verdict"), tuple(rows),
                  "paired", "verdict: the interval excludes 0 (worse or better), else no clear change; run-to-run differences "
                  "below 1e-6 of the unit are float rounding and count as none"),
            Paragraph(note, note=True)]


def pareto_axes(result: Mapping[str, Any]) -> tuple[str, bool]:
    """(accuracy metric, higher is better): MPJPE when every run has it, else the contact ratio."""
    if all(r["metrics"].get("mpjpe_cm") is not None for r in result["runs"]):
        return "mpjpe_cm", False
    return "contact_ratio", True


def _pareto_block(result: Mapping[str, Any]) -> list[Block]:
    key, higher = pareto_axes(result)
    spec = METRIC_BY_KEY[key]
    runs = result["runs"]
    png = pareto_png([r["name"] for r in runs], [r["metrics"].get(key) for r in runs],
                     [r["metrics"].get("pd_mm") for r in runs], [r["metrics"].get("sd_cm") for r in runs],
                     f"{spec.label}{' (' + spec.unit + ')' if spec.unit else ''}", higher)
    return [Heading("Accuracy against penetration and stability"),
            Figure(png, "pareto", f"Pareto plot of {spec.label} against PD and SD",
                   "red: runs on the Pareto front (no other run is better on both axes)")]


def build_compare_report(result: Mapping[str, Any]) -> list[Block]:
    """Title, runs, gate results, the metric table, paired intervals and the Pareto plot."""
    title = f"graspeval compare: {', '.join(r['name'] for r in result['runs'])}"
    return ([Heading(title, 1)] + _runs_block(result) + _gates_block(result) + _metrics_block(result)
            + _paired_block(result) + compare_jitter_blocks(result) + _pareto_block(result))


def write_compare(result: Mapping[str, Any], out_dir: str | Path) -> tuple[Path, Path, Path]:
    """Write compare.md (PNG in compare_files/), compare.html and compare.json into ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    blocks = build_compare_report(result)
    md = write_markdown(blocks, out_dir / "compare.md")
    html = write_html(blocks, out_dir / "compare.html", "graspeval compare")
    path = out_dir / "compare.json"
    atomic_write_text(path, json.dumps(result, indent=2) + "\n")
    return md, html, path
