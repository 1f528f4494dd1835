"""The report of one run (report.md + self-contained report.html), rebuilt from the run folder alone."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from graspeval.assets.objects import ObjectLibrary
from graspeval.physics.provenance import provenance_of, sd_key_tag
from graspeval.report.crosscheck_section import (BENCHMARKS_PATH, calibrated_agreement, crosscheck_blocks, is_screening,
                                                 screening_note)
from graspeval.report.html import write_html
from graspeval.report.grasp_section import grasp_blocks
from graspeval.report.jitter_section import jitter_blocks
from graspeval.report.markdown import (Block, Bullets, Figure, Gallery, Heading, Paragraph, Table, fmt_value,
                                       write_markdown)
from graspeval.report.pictures import worst_sample_pictures
from graspeval.report.plots import histogram_png, scatter_png
from graspeval.report.presets import PRESETS, resolve_preset
from graspeval.report.rundir import METRIC_BY_KEY, METRICS, OPTIONAL_METRICS, RunData, load_run

__all__ = ["HEADLINE", "build_run_report", "penetration_note", "write_report"]

# The paper's table first (MPJPE/MPVPE cm, PD mm, SIV cm^3, SD cm), then contact and accuracy scores.
HEADLINE = PRESETS["default"].headline
_ACCURACY = {"mpjpe_cm", "mpvpe_cm", "rr_mpjpe_cm", "rr_mpvpe_cm", "pa_mpjpe_cm", "pa_mpvpe_cm", "f5", "f15", "auc",
             "contact_iou"}
_SIM = {"sd_cm", "sd_std_cm", "sd_mujoco_cm", "sd_engine_agreement"}
# metric -> the group of metrics.json's protocol.skipped whose reason explains its absence
_SKIP_GROUPS = {"geometry": {"pd_mm", "siv_cm3", "siv_exact_cm3", "contact_ratio", "contact_iou"},
                "simulation": _SIM,
                "vertex_accuracy": {"mpvpe_cm", "rr_mpvpe_cm", "pa_mpvpe_cm", "f5", "f15", "f5_unaligned", "f15_unaligned"},
                "joint_accuracy": {"mpjpe_cm", "rr_mpjpe_cm", "pa_mpjpe_cm", "st_mpjpe_cm", "auc", "auc_unaligned",
                                   "auc_rr", "auc_st"}}


def _why_missing(key: str, run: RunData) -> str:
    m = run.metrics
    skipped = (m.get("protocol") or {}).get("skipped") or {}
    for group, keys in _SKIP_GROUPS.items():
        if key in keys and skipped.get(group):
            return f"skipped: {skipped[group]}"
    if key in _SIM:
        if m.get("n_sim_failed") and m.get("n_sim_failed") == m.get("n_ok"):
            return "simulation failed on every sample"
        status = (m.get("protocol") or {}).get("simulation_status") or "off"
        return "not simulated" if key in ("sd_cm", "sd_std_cm") or status != "on" else "not computed"
    if key in _ACCURACY and not (m.get("protocol") or {}).get("accuracy"):
        return "no ground truth"
    return "not computed"


def _cell(key: str, run: RunData) -> str:
    spec, value = METRIC_BY_KEY[key], run.metrics.get(key)
    if value is None:
        return _why_missing(key, run)
    if key == "sd_cm" and run.metrics.get("sd_std_cm") is not None:
        return f"{value:{spec.fmt}} ± {run.metrics['sd_std_cm']:{spec.fmt}}"
    if key in ("sd_mujoco_cm", "sd_engine_agreement"):  # beside every cross-check number, what was measured
        return (f"{fmt_value(value, spec.fmt)} (MuJoCo vs pybullet protocol on held-out calibration grasps: "
                f"{calibrated_agreement(run, 'protocol_vs_mujoco')})")
    return fmt_value(value, spec.fmt)


def _pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def _ids(entry: Mapping[str, Any]) -> str:
    shown = ", ".join(entry["sample_ids"][:12])
    more = entry["n"] - min(entry["n"], 12)
    return f"{entry['n']}" + (f" ({shown}{f' and {more} more' if more else ''})" if entry["n"] else "")


def _pd_measured(m: Mapping[str, Any]) -> str:
    return (f"Measured on this run: the cutoff skips {_pct(m['cutoff_skipped_share_mean'])} of the object's "
            f"triangles on average (at most {_pct(m['cutoff_skipped_share_max'])}); samples with inside vertices "
            f"the exact test does not confirm: {_ids(m['inside_unconfirmed'])} of {m['n_samples']} "
            f"({m['n_inside_vertices_unconfirmed']} vertices); samples whose PD it does not confirm: "
            f"{_ids(m['pd_unconfirmed'])}; PD {m['pd_mm']:.2f} mm here, {m['pd_exact_test_mm']:.2f} mm with the "
            f"exact inside test")


def penetration_note(run: RunData) -> list[Block]:
    """Top-of-report note of a run in a published penetration mode: what it reproduces, its artefact,
    and the artefact as measured on the run (``metrics.json`` ``penetration_modes``)."""
    modes = run.metrics.get("penetration_modes") or {}
    pd, siv = modes.get("pd") or {}, modes.get("siv") or {}
    if pd.get("mode", "default") == "default" and siv.get("mode", "solid") == "solid":
        return []
    lines = []
    if pd.get("mode", "default") != "default":
        line = f"PD mode {pd['mode']}: reproduces {pd.get('reproduces')}. Artefact: {pd.get('artefact')}."
        if pd.get("measured"):
            line += " " + _pd_measured(pd["measured"]) + "."
        lines.append(line)
    if siv.get("mode", "solid") != "solid":
        line = f"SIV mode {siv['mode']}: reproduces {siv.get('reproduces')}. Artefact: {siv.get('artefact')}."
        if siv.get("measured"):
            m = siv["measured"]
            line += f" Measured on this run: SIV {m['siv_cm3']:.3f} cm^3, {m['siv_solid_cm3']:.3f} cm^3 solid."
        lines.append(line)
    return [Heading("Published penetration modes", 2),
            Paragraph("This run reproduces published code, artefacts included; the default modes measure "
                      "what these numbers mean to measure.", note=True), Bullets(tuple(lines))]


def _summary(run: RunData) -> list[Block]:
    m = run.metrics
    protocol = m.get("protocol") or {}
    lines = [f"samples evaluated: {m.get('n_samples')} ({m.get('n_ok')} ok, {len(m.get('failed') or [])} failed); "
             f"invalid, skipped: {m.get('n_invalid')}; simulation failures: {m.get('n_sim_failed')}",
             f"simulation: {protocol.get('simulation_status', 'unknown')}"
             + (" (screening mode: convex hand, see the note above)" if is_screening(run) else ""),
             f"ground truth: {'yes' if protocol.get('accuracy') else 'no (plausibility only)'}"]
    if protocol.get("evaluation", "full") != "full" or protocol.get("skipped"):
        lines.append(f"evaluation: {protocol.get('evaluation', 'full')}; "
                     + "; ".join(f"{g.replace('_', ' ')} skipped: {r}" for g, r in (protocol.get("skipped") or {}).items()))
    if run.sources:
        for key in ("pred", "gt"):
            if run.sources.get(key):
                lines.append(f"{key}: {run.sources[key]['path']}")
    versions = m.get("versions") or {}
    lines.append("versions: " + ", ".join(f"{k} {v}" for k, v in versions.items()))
    return [Bullets(tuple(lines))]


def _label(key: str, provenance: Mapping[str, Any] | None) -> str:
    """A metric's label; an SD's with its protocol and whether published SD compares with it."""
    return METRIC_BY_KEY[key].label + sd_key_tag(provenance, key)


def _headline(run: RunData) -> list[Block]:
    preset = resolve_preset((run.metrics.get("protocol") or {}).get("preset"))
    provenance = provenance_of(run.metrics)
    rows = tuple((_label(k, provenance), _cell(k, run), METRIC_BY_KEY[k].unit or "ratio") for k in preset.headline)
    rest = tuple((_label(s.key, provenance), _cell(s.key, run), s.unit or "ratio") for s in METRICS
                 if s.key not in preset.headline
                 and not (s.key in OPTIONAL_METRICS and run.metrics.get(s.key) is None))  # not asked: not listed
    caption = "SD: mean ± standard deviation over samples. Dataset PD is the mean of per-sample maxima."
    if provenance:
        caption += " " + provenance["statement"]
    if preset.name != "default":
        caption = f"Preset {preset.name}: {preset.description}. " + caption
    return [Heading("Headline"),
            Table(("metric", "value", "unit"), rows, "headline", caption),
            Heading("All metrics", 3), Table(("metric", "value", "unit"), rest, "all-metrics")]


def _flatten(value: Any, prefix: str = "") -> list[tuple[str, str]]:
    if isinstance(value, Mapping):
        out: list[tuple[str, str]] = []
        for k, v in value.items():
            out += _flatten(v, f"{prefix}.{k}" if prefix else str(k))
        return out
    return [(prefix, "null" if value is None else value if isinstance(value, str) else json.dumps(value))]


def _protocol(run: RunData) -> list[Block]:
    rows = tuple(row for row in _flatten(run.metrics.get("protocol") or {}) if row[0] != "simulation.note")
    modes = run.metrics.get("penetration_modes") or {}
    lines = tuple(f"{kind}_mode {m['mode']}: reproduces {m.get('reproduces')}; artefact: {m.get('artefact')}"
                  for kind, m in modes.items() if m)
    sd_note = ((run.metrics.get("protocol") or {}).get("simulation") or {}).get("note")
    lines += (f"SD protocol {sd_note}",) if sd_note else ()
    return [Heading("Protocol"), Table(("parameter", "value"), rows, "protocol")] + ([Bullets(lines)] if lines else [])


def _proxies(run: RunData, object_ids: list[str]) -> dict[str, str]:
    objects_dir = (run.sources or {}).get("objects_dir")
    try:
        library = ObjectLibrary(None if objects_dir is None else Path(objects_dir))
    except (OSError, ValueError) as err:
        return dict.fromkeys(object_ids, f"? ({err})")
    out = {}
    for oid in object_ids:
        try:
            out[oid] = "proxy" if library.get(oid).proxy else "scan"
        except (KeyError, OSError, ValueError):
            out[oid] = "unknown"
    return out


def _per_object(run: RunData) -> list[Block]:
    columns = [("pd_mm", "PD mm"), ("siv_cm3", "SIV cm^3"), ("in_contact", "contact ratio"), ("sd_cm", "SD cm"),
               ("mpjpe_cm", "MPJPE cm")]
    ok = [r for r in run.rows if r.get("status") == "ok"]
    columns = [c for c in columns if any(r.get(c[0], "") != "" for r in ok)]
    by_object: dict[str, list[Mapping[str, str]]] = {}
    for r in ok:
        by_object.setdefault(r.get("object_id", ""), []).append(r)
    kinds = _proxies(run, sorted(by_object))
    rows = []
    for oid in sorted(by_object):
        cells = [oid, kinds[oid], str(len(by_object[oid]))]
        for key, _ in columns:
            vals = [float(r[key] == "True") if key == "in_contact" else float(r[key])
                    for r in by_object[oid] if r.get(key, "") != ""]
            cells.append(fmt_value(np.mean(vals) if vals else None, ".3f" if key == "in_contact" else ".2f"))
        rows.append(tuple(cells))
    note = ("kind: 'scan' is a YCB scan; 'proxy' is a procedural stand-in built to the published YCB "
            "dimensions (its numbers are not comparable with results on the real mesh).")
    return [Heading("Per object"), Table(("object", "kind", "samples", *(c[1] for c in columns)), tuple(rows),
                                         "per-object"), Paragraph(note, note=True)]


def _distributions(run: RunData) -> list[Block]:
    figs = []
    for key, label in (("pd_mm", "PD (mm), per-sample maximum depth"), ("siv_cm3", "SIV (cm^3)"),
                       ("sd_cm", "SD (cm), pybullet")):
        values = list(run.values(key).values())
        if values:
            figs.append(Figure(histogram_png(values, label, f"{key}: {len(values)} samples"), f"hist_{key}",
                               f"histogram of {label}"))
    blocks: list[Block] = [Heading("Distributions"), Gallery(tuple(figs))]
    if not run.simulated:
        blocks.append(Paragraph(f"SD histogram: {_why_missing('sd_cm', run)} "
                                f"({(run.metrics.get('protocol') or {}).get('simulation_status', 'off')}).", note=True))
    acc_key = "mpjpe_cm" if run.values("mpjpe_cm") else "mpvpe_cm"
    acc, pd = run.values(acc_key), run.values("pd_mm")
    ids = [s for s in pd if s in acc]
    blocks.append(Heading("Accuracy against penetration", 3))
    if ids:
        label = METRIC_BY_KEY[acc_key].label
        blocks.append(Figure(scatter_png([pd[s] for s in ids], [acc[s] for s in ids], "PD (mm)", f"{label} (cm)",
                                         f"{label} against PD, one point per sample"), "scatter_accuracy_pd",
                             f"{label} against PD"))
    elif (run.metrics.get("protocol") or {}).get("evaluation", "full") != "full":
        blocks.append(Paragraph(f"No penetration in a {run.metrics['protocol']['evaluation']} evaluation, so "
                                "there is nothing to plot.", note=True))
    else:
        blocks.append(Paragraph("No ground truth: accuracy is not measured, so there is nothing to plot.", note=True))
    return blocks


def _worst(run: RunData, k: int) -> list[Block]:
    kind = (run.metrics.get("protocol") or {}).get("evaluation", "full")
    if kind != "full":
        return [Heading("Worst samples"), Paragraph(f"No pictures: a {kind} evaluation has no penetration or "
                                                    "simulation to rank samples by, nor an object to draw.", note=True)]
    pictures = worst_sample_pictures(run, k)
    by = "SD" if run.simulated else "PD (not simulated)"
    blocks: list[Block] = [Heading(f"The {k} worst samples by {by}"),
                           Paragraph("Hand (skin colour; red: vertices inside the object) and object in the "
                                     "camera frame, seen along the camera axis and from the side (+x); parts of "
                                     "the hand hidden by the object show through it, faded.", note=True)]
    if pictures.unavailable:
        return blocks + [Paragraph(pictures.unavailable)]
    figs = tuple(Figure(png, f"worst_{i + 1}", f"sample {s.sample_id}", f"#{i + 1} {s.caption()}")
                 for i, (s, png) in enumerate(pictures.drawn))
    return blocks + [Gallery(figs)] + [Paragraph(n, note=True) for n in pictures.notes]


def _problems(run: RunData) -> list[Block]:
    m = run.metrics
    rows = [(i["sample_id"], "invalid input (skipped)", "; ".join(i.get("reasons") or [])) for i in m.get("invalid") or []]
    rows += [(f["sample_id"], "evaluation failed", f.get("error") or "") for f in m.get("failed") or []]
    rows += [(r["sample_id"], "simulation failed", r["sim_error"]) for r in run.rows if r.get("sim_error")]
    blocks: list[Block] = [Heading("Invalid and failed samples")]
    if not rows:
        return blocks + [Paragraph("None: every sample was valid and evaluated.")]
    return blocks + [Table(("sample_id", "stage", "reason"), tuple(rows), "problems")]


def build_run_report(run: RunData, k_worst: int = 8, benchmarks_path: str | Path = BENCHMARKS_PATH) -> list[Block]:
    """The report's blocks: published-penetration-mode note, screening note (convex-hand runs), summary,
    headline, per object, plots, worst samples, simulation cross-check, problems, protocol.

    benchmarks_path: reports/benchmarks.md, whose convex-vs-protocol study a screening run's note quotes.
    """
    return ([Heading(f"graspeval report: {run.name}", 1)] + penetration_note(run)
            + screening_note(run, benchmarks_path) + _summary(run) + _headline(run) + _per_object(run)
            + _distributions(run) + _worst(run, k_worst) + crosscheck_blocks(run, k_worst) + jitter_blocks(run)
            + grasp_blocks(run)
            + _problems(run) + _protocol(run))


def write_report(run_dir: str | Path, k_worst: int = 8) -> tuple[Path, Path]:
    """Write ``report.md`` (PNGs in ``report_files/``) and self-contained ``report.html`` into the run folder."""
    run = load_run(run_dir)
    blocks = build_run_report(run, k_worst)
    md = write_markdown(blocks, run.path / "report.md")
    html = write_html(blocks, run.path / "report.html", f"graspeval report: {run.name}")
    return md, html
