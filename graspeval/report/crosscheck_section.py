"""The run report's simulation cross-check section, and the note that heads the report of a screening run."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from graspeval.physics.mujoco_config import MUJOCO_CALIBRATION, MujocoCalibration
from graspeval.report.markdown import Block, Callout, Figure, Gallery, Heading, Paragraph, Table, fmt_value
from graspeval.report.pictures import sample_pictures
from graspeval.report.plots import SD_PLOT_FLOOR_CM, sd_agreement_png
from graspeval.report.rundir import RunData

__all__ = [
    "BENCHMARKS_PATH",
    "STUDY_SCRIPT",
    "STUDY_SECTION",
    "calibrated_agreement",
    "calibration_sentence",
    "calibration_status",
    "DisagreeingSample",
    "ScreeningStudy",
    "crosscheck_blocks",
    "disagreeing_samples",
    "is_screening",
    "read_screening_study",
    "screening_note",
]

BENCHMARKS_PATH = Path(__file__).resolve().parents[2] / "reports" / "benchmarks.md"
STUDY_SECTION = "SD convex-hand screening vs protocol"  # written by STUDY_SCRIPT into BENCHMARKS_PATH
STUDY_SCRIPT = "scripts/sd_convex_study.py"
SCREENING_TITLE = "Screening mode (--hand-geometry convex), not the SD protocol."
SCREENING_WHAT = ("The hand was simulated as one convex hull per hand part instead of the protocol's concave "
                  "mesh, which is much faster but changes the contacts: SD (pybullet) here is not comparable "
                  "with published SD numbers or with protocol runs.")
PENDING = ("Its agreement with the protocol has not been measured yet: {why}. {script} measures it on synthetic "
           "grasps and writes it there; the next report of this run quotes it.")
COLUMNS = ("sd_cm", "sd_convex_hand_cm", "sd_mujoco_cm")


def is_screening(run: RunData) -> bool:
    """True when the run's SD (pybullet) comes from the convex-hand screening mode, not the protocol."""
    simulation = (run.metrics.get("protocol") or {}).get("simulation") or {}
    return bool(simulation) and simulation.get("mode", "protocol") != "protocol"


def _labels(screening: bool) -> dict[str, str]:
    return {"sd_cm": "pybullet convex hand (screening)" if screening else "pybullet protocol",
            "sd_convex_hand_cm": "pybullet convex hand", "sd_mujoco_cm": "MuJoCo convex hand"}


@dataclass(frozen=True)
class ScreeningStudy:
    """The study's section of reports/benchmarks.md, verbatim: its table and its other lines."""

    path: Path
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    lines: tuple[str, ...]


def _cells(line: str) -> tuple[str, ...]:
    return tuple(c.strip() for c in line.strip().strip("|").split("|"))


def read_screening_study(path: str | Path = BENCHMARKS_PATH) -> tuple[ScreeningStudy | None, str]:
    """(study, "") from the section ``STUDY_SECTION`` of ``path``, or (None, why it is not there)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError:
        return None, f"{path} does not exist"
    found = re.search(re.escape(f"<!-- begin: {STUDY_SECTION} -->") + r"(.*?)"
                      + re.escape(f"<!-- end: {STUDY_SECTION} -->"), text, re.S)
    if found is None:
        return None, f"{path} has no section '{STUDY_SECTION}'"
    table = [ln for ln in found.group(1).splitlines() if ln.strip().startswith("|")]
    lines = tuple(ln.strip() for ln in found.group(1).splitlines()
                  if ln.strip() and not ln.strip().startswith(("|", "#")))
    body = [_cells(ln) for ln in table[1:] if not set(ln.strip()) <= set("|-: ")]
    if not table or not body:
        return None, f"{path}, section '{STUDY_SECTION}', has no table of results"
    return ScreeningStudy(path, _cells(table[0]), tuple(body), lines), ""


def screening_note(run: RunData, benchmarks_path: str | Path = BENCHMARKS_PATH) -> list[Block]:
    """For a screening run, the note that opens its report; [] for a protocol run.

    Every figure in the note is copied verbatim from the study's section of ``benchmarks_path``;
    without that section the note says the study is pending and names the script that measures it.
    """
    if not is_screening(run):
        return []
    study, why = read_screening_study(benchmarks_path)
    if study is None:
        return [Callout(SCREENING_TITLE, f"{SCREENING_WHAT} {PENDING.format(why=why, script=STUDY_SCRIPT)}")]
    quoted = "; ".join(f"{row[0]}: " + ", ".join(f"{h} {c}" for h, c in zip(study.header[1:], row[1:]))
                       for row in study.rows)
    root = BENCHMARKS_PATH.parents[1]
    shown = study.path.relative_to(root) if study.path.is_relative_to(root) else study.path
    where = f"{shown}, section '{STUDY_SECTION}' ({STUDY_SCRIPT})"
    return [Callout(SCREENING_TITLE, f"{SCREENING_WHAT} Measured agreement with the protocol, from {where}: "
                                     f"{quoted}."),
            Table(study.header, study.rows, "screening-study", " ".join(study.lines))]


@dataclass(frozen=True)
class DisagreeingSample:
    """A sample on which pybullet (sd_cm) and MuJoCo disagree on stable vs unstable; SDs in cm (None: failed)."""

    sample_id: str
    object_id: str
    sd: Mapping[str, float | None]
    screening: bool = False

    def caption(self) -> str:
        """Id, object and the sample's SDs, each named by engine and hand geometry."""
        labels = _labels(self.screening)
        shown = [c for c in COLUMNS if not (self.screening and c == "sd_convex_hand_cm")]
        sds = "; ".join(f"SD {labels[c]} {fmt_value(self.sd.get(c), '.2f', 'failed')} cm" for c in shown)
        return f"{self.sample_id} ({self.object_id}): {sds}"


def _float(cell: str | None) -> float | None:
    return None if cell in ("", None) else float(cell)


def disagreeing_samples(run: RunData, k: int = 8) -> tuple[DisagreeingSample, ...]:
    """Up to ``k`` of ``sd_crosscheck.disagreeing_ids``, largest |SD MuJoCo - SD pybullet| first (ties by id)."""
    ids = set((run.metrics.get("sd_crosscheck") or {}).get("disagreeing_ids") or [])
    screening = is_screening(run)
    picked = [DisagreeingSample(r["sample_id"], r.get("object_id", ""), {c: _float(r.get(c)) for c in COLUMNS},
                                screening) for r in run.rows if r["sample_id"] in ids]

    def gap(s: DisagreeingSample) -> float:
        a, b = s.sd["sd_cm"], s.sd["sd_mujoco_cm"]
        return 0.0 if a is None or b is None else abs(b - a)

    return tuple(sorted(picked, key=lambda s: (-gap(s), s.sample_id))[: int(k)])


def _pairs(doc: Mapping[str, Any], screening: bool) -> list[tuple[str, Mapping[str, Any]]]:
    # in a screening run sd_cm already is the convex hand: the geometry pair compares a column with
    # itself and the engine pair repeats protocol_vs_mujoco, so only the latter is shown
    names = ("protocol_vs_mujoco",) if screening else ("geometry", "engine", "protocol_vs_mujoco")
    return [(n, doc["pairs"][n]) for n in names if n in doc.get("pairs", {})]


def calibration_status(run: RunData, calibration: MujocoCalibration = MUJOCO_CALIBRATION
                       ) -> tuple[MujocoCalibration | None, str]:
    """(calibration, "") when the run simulated MuJoCo with the calibrated parameters, else (None, why not)."""
    simulation = (run.metrics.get("protocol") or {}).get("simulation") or {}
    recorded = simulation.get("mujoco")
    if recorded is None:
        return None, "this run does not record its MuJoCo parameters (it predates the calibration)"
    if not calibration.applies_to(recorded):
        return None, "this run's MuJoCo parameters are not the calibrated ones, so no measured agreement applies"
    return calibration, ""


def calibrated_agreement(run: RunData, pair: str, calibration: MujocoCalibration = MUJOCO_CALIBRATION) -> str:
    """The calibration's held-out agreement for one cross-check pair (``PAIRS`` name), as a table cell."""
    cal, _ = calibration_status(run, calibration)
    if cal is None:
        return "not measured"
    if pair == "geometry":
        return f"{cal.geometry_agreement:.3f}"
    if pair == "engine" or is_screening(run):  # in a screening run sd_cm is the convex hand already
        return f"{cal.engine_agreement:.3f} (r {cal.engine_pearson_r:.3f})"
    return f"{cal.protocol_agreement:.3f} (r {cal.protocol_pearson_r:.3f})"


def calibration_sentence(run: RunData, calibration: MujocoCalibration = MUJOCO_CALIBRATION) -> str:
    """What MuJoCo's agreement with pybullet was measured to be, for the report, or why it does not apply."""
    cal, why = calibration_status(run, calibration)
    if cal is None:
        return f"Measured agreement of the engines: none applies ({why})."
    return (f"MuJoCo's contact parameters were calibrated against pybullet ({cal.where}); on {cal.n_heldout} "
            f"held-out synthetic grasps the two engines agree on stable vs unstable for {cal.engine_agreement:.3f} "
            f"of the samples on the same convex hand (Pearson r {cal.engine_pearson_r:.3f}), and MuJoCo agrees "
            f"with the pybullet protocol for {cal.protocol_agreement:.3f} (r {cal.protocol_pearson_r:.3f}); "
            f"the convex hand itself agrees with the protocol's concave hand for {cal.geometry_agreement:.3f} in "
            "pybullet, which bounds the latter." + _version_note(run, cal))


def _version_note(run: RunData, cal: MujocoCalibration) -> str:
    """A sentence when the run's MuJoCo is not the one the calibration measured (its numbers move with the version)."""
    used = (run.metrics.get("versions") or {}).get("mujoco")
    if not cal.mujoco_version or used is None or used == cal.mujoco_version:
        return ""
    return (f" That agreement was measured with MuJoCo {cal.mujoco_version}; this run used MuJoCo {used}, whose "
            "per-sample numbers differ slightly (reports/benchmarks.md, section 'MuJoCo cross-check calibration').")


def _stats_table(doc: Mapping[str, Any], screening: bool, run: RunData) -> Table:
    labels, threshold = _labels(screening), float(doc["stable_threshold_cm"])
    rows = []
    for name, p in _pairs(doc, screening):
        n, wrong = int(p["n"]), len(p["disagreeing_ids"])
        rate = "-" if p["agreement_rate"] is None else f"{p['agreement_rate']:.3f} ({n - wrong}/{n})"
        rows.append((f"{labels[p['reference']]} vs {labels[p['compared']]}", p["meaning"], str(n), rate,
                     fmt_value(p["pearson_r"], ".3f", "undefined"), fmt_value(p["mean_abs_diff_cm"]),
                     fmt_value(p["max_abs_diff_cm"]), str(wrong), calibrated_agreement(run, name)))
    header = ("pair", "what it isolates", "samples", f"agreement at {threshold:g} cm", "Pearson r",
              "mean |diff| cm", "max |diff| cm", "disagreements", "measured agreement (held-out calibration)")
    caption = (f"Agreement: both SDs on the same side of {threshold:g} cm (stable below). Pearson r is "
               "undefined with fewer than 2 samples or a constant column. Samples where an engine failed are "
               "left out of its pairs. Measured agreement: the same pair on the held-out synthetic grasps of the "
               f"MuJoCo calibration ({MUJOCO_CALIBRATION.where}; Pearson r in brackets); 'not measured' when this "
               "run's MuJoCo parameters are not the calibrated ones.")
    return Table(header, tuple(rows), "crosscheck", caption)


def _ids_lines(doc: Mapping[str, Any], screening: bool, limit: int = 40) -> list[Block]:
    labels, out = _labels(screening), []
    for _, p in _pairs(doc, screening):
        ids = list(p["disagreeing_ids"])
        if ids:
            more = f" and {len(ids) - limit} more" if len(ids) > limit else ""
            out.append(f"{labels[p['reference']]} vs {labels[p['compared']]}: {', '.join(ids[:limit])}{more}")
    return [Paragraph("Disagreeing samples: " + "; ".join(out) + ".", note=True)] if out else []


def _scatter(run: RunData, threshold: float, screening: bool) -> list[Block]:
    labels = _labels(screening)
    shown = ("sd_mujoco_cm",) if screening else ("sd_mujoco_cm", "sd_convex_hand_cm")
    ref = run.values("sd_cm")
    columns = {c: run.values(c) for c in shown}  # each column read once (not once per sample)
    ids = [s for s in sorted(ref) if all(s in v for v in columns.values())]
    if not ids:
        return []
    panels = [([columns[c][s] for s in ids], f"SD {labels[c]} (cm)") for c in shown]
    png = sd_agreement_png([ref[s] for s in ids], panels, f"SD {labels['sd_cm']} (cm)", threshold)
    caption = (f"{len(ids)} samples with every SD. Dashed: the {threshold:g} cm stable/unstable threshold; "
               f"dotted: equal SD; red: the two disagree on stable vs unstable. Log axes, SDs below "
               f"{SD_PLOT_FLOOR_CM:g} cm drawn at {SD_PLOT_FLOOR_CM:g} cm.")
    return [Figure(png, "crosscheck_scatter", "SD pybullet against SD MuJoCo and convex-hand pybullet", caption)]


def _pictures(run: RunData, k: int, screening: bool) -> list[Block]:
    picked = disagreeing_samples(run, k)
    total = len((run.metrics.get("sd_crosscheck") or {}).get("disagreeing_ids") or [])
    labels = _labels(screening)
    head = Heading(f"Samples where {labels['sd_cm']} and MuJoCo disagree", 3)
    if total == 0:
        return [head, Paragraph("None: the engines agree on stable vs unstable for every sample.")]
    if not picked:
        return [head, Paragraph(f"{total} samples disagree; no pictures were asked for.")]
    shown = (f"{len(picked)} of {total}, largest |SD MuJoCo - SD pybullet| first; "
             if total > len(picked) else "")
    note = Paragraph(f"{shown}same views as the worst samples.", note=True)
    pictures = sample_pictures(run, picked)
    if pictures.unavailable:
        return [head, note, Paragraph(pictures.unavailable)]
    figs = tuple(Figure(png, f"disagree_{i + 1}", f"sample {s.sample_id}", f"#{i + 1} {s.caption()}")
                 for i, (s, png) in enumerate(pictures.drawn))
    return [head, note, Gallery(figs)] + [Paragraph(n, note=True) for n in pictures.notes]


def crosscheck_blocks(run: RunData, k: int = 8) -> list[Block]:
    """The "Simulation cross-check" section: statistics per pair, SD scatter, disagreeing samples' pictures.

    Without ``sd_crosscheck`` in metrics.json the section says why (not simulated, or pybullet only).
    """
    head: list[Block] = [Heading("Simulation cross-check")]
    doc = run.metrics.get("sd_crosscheck")
    if not doc:
        simulation = (run.metrics.get("protocol") or {}).get("simulation") or {}
        status = (run.metrics.get("protocol") or {}).get("simulation_status") or "off"
        if not run.simulated:
            why = f"Not simulated (simulation: {status}), so there is nothing to cross-check."
        else:
            why = (f"Not run: engines {', '.join(simulation.get('engines') or ['pybullet'])}; "
                   "`--engines pybullet,mujoco` adds the MuJoCo cross-check.")
        return head + [Paragraph(why)]
    screening = is_screening(run)
    intro = ("This run simulated only the convex-hand screening scene, so the cross-check compares the two "
             "engines on the same convex hand; it says nothing about agreement with the protocol."
             if screening else
             "The same scene in MuJoCo, which collides convex geometry, so the hand enters as convex parts; "
             "pybullet on that same convex hand separates the geometry difference from the engine difference.")
    return (head + [Paragraph(f"{intro} {calibration_sentence(run)}"), _stats_table(doc, screening, run)] + _ids_lines(doc, screening)
            + _scatter(run, float(doc["stable_threshold_cm"]), screening) + _pictures(run, k, screening))
