"""Statistics of `uvmodel benchmark`'s table: the rows and columns, every value's interval, the paired differences
and the paper's pattern checked claim by claim (graspeval's bootstrap and compare; no metric code of its own)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from graspeval.physics.mujoco_config import MUJOCO_CALIBRATION
from graspeval.physics.provenance import provenance_of
from graspeval.report.bootstrap import paired_bootstrap_ci
from graspeval.report.compare import CompareConfig, compare_runs, paired_differences, sim_noise_of, with_sim_noise
from graspeval.report.compare_report import write_compare
from graspeval.report.rundir import METRIC_BY_KEY, load_run
from uvmodel.infer.selection import shown_split

__all__ = ["ALIGNED", "BENCHMARK_FORMAT", "CHECK_KEYS", "COLUMNS", "PAPER_CONTACT_IOU", "PAPER_DEXYCB", "PAPER_KEYS",
           "PAPER_OBJECTIVE_ROW", "PATTERN_PAIRS", "ROWS", "ROW_LABEL", "Row", "SELECTABLE", "build_table", "count_checks",
           "pattern_checks"]

BENCHMARK_FORMAT = "uvmodel-benchmark/1"


@dataclass(frozen=True)
class Row:
    """A method's row: its key (the folder names under rows/ and evals/) and its label in the table."""

    key: str
    label: str


ROWS: tuple[Row, ...] = (
    Row("gt", "dataset ground truth"),
    Row("manocnn", "MANO CNN"),
    Row("manofit", "MANO Fit"),
    Row("rgb2uv", "RGB2UV"),
    Row("handonly", "Hand Only"),
    Row("handobject", "Hand+Object"),
)
# Beside Hand+Object when its setting is not the paper's objective: the same optimiser on L_KL + L_pene over the
# contact region (uvmodel.infer.refine.paper_objective), so the table shows what the paper's own objective does.
PAPER_OBJECTIVE_ROW = Row("handobject_paper", "Hand+Object, paper's objective")
ROW_LABEL = {r.key: r.label for r in ROWS + (PAPER_OBJECTIVE_ROW,)}

# (metrics.json key, column title, unit, format): pose accuracy both ways (absolute, camera frame; Procrustes-aligned,
# FreiHAND's align_w_scale), then the paper's physics columns, then ours.
COLUMNS: tuple[tuple[str, str, str, str], ...] = (
    ("mpjpe_cm", "MPJPE", "cm", ".2f"),
    ("pa_mpjpe_cm", "PA-MPJPE", "cm", ".2f"),
    ("mpvpe_cm", "MPVPE", "cm", ".2f"),
    ("pa_mpvpe_cm", "PA-MPVPE", "cm", ".2f"),
    ("pd_mm", "PD", "mm", ".2f"),
    ("siv_cm3", "SIV", "cm^3", ".2f"),
    ("sd_cm", "SD", "cm", ".2f"),
    ("contact_iou", "contact IoU", "", ".3f"),
    ("sd_mujoco_cm", "SD MuJoCo", "cm", ".2f"),
)
PAPER_KEYS = ("mpjpe_cm", "mpvpe_cm", "pd_mm", "siv_cm3", "sd_cm")
# The paper does not say how its MPJPE and MPVPE were aligned (PAPER.md): a claim about them is checked on both
# variants; the paper's change on its own numbers stands beside each.
ALIGNED = {"pa_mpjpe_cm": "mpjpe_cm", "pa_mpvpe_cm": "mpvpe_cm"}
CHECK_KEYS = ("mpjpe_cm", "pa_mpjpe_cm", "mpvpe_cm", "pa_mpvpe_cm", "pd_mm", "siv_cm3", "sd_cm")
# ../shared/PAPER.md, Table 1 (DexYCB, selected): MPJPE cm, MPVPE cm, PD mm, SIV cm^3, SD cm.
PAPER_DEXYCB: dict[str, tuple[float, float, float, float, float]] = {
    "gt": (0.0, 0.0, 4.58, 7.16, 1.48),
    "manocnn": (1.39, 1.40, 16.24, 15.38, 4.08),
    "manofit": (1.49, 1.43, 18.56, 17.60, 4.86),
    "rgb2uv": (1.20, 1.19, 7.03, 11.02, 3.28),
    "handonly": (1.09, 1.02, 6.44, 9.32, 2.98),
    "handobject": (1.29, 1.27, 5.05, 7.11, 2.64),
}
# The settings of the table a selection record may choose (uvmodel.infer.selection), with their words in the table.
SELECTABLE = {"refine": "Hand+Object's refinement", "fit": "MANO Fit's options", "checkpoints": "the checkpoints"}
PAPER_CONTACT_IOU = 0.72  # RGB2UV's predicted contact masks on DexYCB (PAPER.md)


def _mean_ci(values: Mapping[str, float], n_boot: int, seed: int) -> dict[str, Any] | None:
    if not values:
        return None
    v = np.array(list(values.values()), dtype=np.float64)
    return paired_bootstrap_ci(v, n_boot, seed).to_json()


def build_table(out: Path, names: Sequence[str], config, models: Mapping[str, Path],
                config_data: Path, selection: Mapping[str, Any] | None = None,
                paper_refine: str | None = None) -> dict[str, Any]:
    """Load every row's evaluation, run graspeval compare (baseline RGB2UV), collect values and intervals.

    config: the run's ``BenchmarkConfig`` (its n_boot, seed, n, refine and fit are read). selection: which split
    chose each setting (``uvmodel.infer.benchmark_settings.resolve_settings``'s document, machine paths in it; shown here as the
    table shows paths). paper_refine: the refine options of the paper's-objective row when there is one.
    """
    runs = {name: load_run(out / "evals" / name) for name in names}
    order = ["rgb2uv"] + [n for n in names if n != "rgb2uv"]
    result = compare_runs([runs[n] for n in order], CompareConfig(
        baseline=0, names=tuple(order), n_boot=config.n_boot, seed=config.seed))
    write_compare(result, out / "compare")
    rows = []
    for name in names:
        run = runs[name]
        cells = {}
        for key, *_ in COLUMNS:
            spec = METRIC_BY_KEY[key]
            cells[key] = {"value": run.metrics.get(key), "ci": _mean_ci(run.values(spec.sample_key), config.n_boot,
                                                                          config.seed)}
        noise = run.metrics.get("sd_noise_cm")
        if noise is not None and cells["sd_cm"]["ci"] is not None:
            # replicated SD: the row's sampling interval widened in quadrature by its own simulation noise, so
            # that a rerun on another machine (the same samples, another draw of that noise) falls inside it
            cells["sd_cm"]["ci"] = {**with_sim_noise(cells["sd_cm"]["ci"], noise), "sim_noise": noise}
        cells["sd_engine_agreement"] = {"value": run.metrics.get("sd_engine_agreement"), "ci": None}
        rows.append({"row": name, "label": ROW_LABEL.get(name, name), "reference": name not in ROW_LABEL,
                     "n_samples": run.metrics.get("n_samples"), "n_failed": len(run.metrics.get("failed", [])),
                     "cells": cells, "paper_dexycb": (dict(zip(PAPER_KEYS, PAPER_DEXYCB[name]))
                                                      if name in PAPER_DEXYCB else None)})
    pairs = {}
    for a, b in PATTERN_PAIRS:
        if a in runs and b in runs:
            pairs[f"{a}-{b}"] = _paired(runs[a], runs[b], config)
    cal = MUJOCO_CALIBRATION
    return {
        "format": BENCHMARK_FORMAT, "n_samples": runs["gt"].metrics.get("n_samples"),
        "data": _shown_path(out, Path(config_data)), "subset": "" if config.n is None else f", first {config.n} samples",
        "models": {k: _shown_path(out, p) for k, p in models.items()},
        "refine": config.refine, "fit": config.fit or "FitConfig defaults",
        "refine_paper": paper_refine,
        "simulated": all(r.simulated for r in runs.values()),
        "protocol": runs["rgb2uv"].metrics.get("protocol", {}).get("simulation"),
        # which protocol the SD columns come from and whether published SD compares with them
        "sd_provenance": provenance_of(runs["rgb2uv"].metrics),
        "mujoco_calibration": {"n_heldout": cal.n_heldout, "engine_agreement": cal.engine_agreement,
                               "protocol_agreement": cal.protocol_agreement, "where": cal.where},
        "bootstrap": {"n_boot": config.n_boot, "seed": config.seed, "level": 0.95,
                      "method": "graspeval.report.bootstrap.paired_bootstrap_ci: row values for a row's interval, "
                                "per-sample differences (paired by sample_id) for a difference"},
        "rows": rows, "paired": pairs, "compare_baseline": "rgb2uv",
        "selection": None if selection is None else _shown_selection(out, selection),
    }


def _shown_selection(out: Path, selection: Mapping[str, Any]) -> dict[str, Any]:
    """The selection document with the splits' and checkpoints' paths as the table shows paths."""
    shown = lambda p: _shown_path(out, Path(p))  # noqa: E731
    settings = {}
    for name, entry in selection["settings"].items():
        e = dict(entry)
        if e.get("chosen_on") is not None:
            e["chosen_on"] = shown_split(e["chosen_on"], shown)
        if "file" in e:
            e["file"] = shown(e["file"])
        if name == "checkpoints" and isinstance(e["value"], dict) and e.get("chosen_on") is None:
            e["value"] = {k: shown(v) for k, v in e["value"].items()}
        settings[name] = e
    return {"test_split": shown_split(selection["test_split"], shown),
            "records": [shown(p) for p in selection["records"]], "settings": settings}


def _shown_path(out: Path, path: Path) -> str:
    """A path as the table shows it: relative to the working directory when under it (no machine paths)."""
    p = Path(path).resolve()
    try:
        return str(p.relative_to(Path.cwd().resolve()))
    except ValueError:
        return p.name


# (row, minus row) pairs whose paired differences the pattern checks use: b - a.
PATTERN_PAIRS: tuple[tuple[str, str], ...] = (
    ("rgb2uv", "handonly"), ("rgb2uv", "handobject"), ("handonly", "handobject"),
    ("manocnn", "rgb2uv"), ("manofit", "rgb2uv"), ("manocnn", "handonly"), ("manofit", "handonly"),
)


def _paired(a, b, config) -> dict[str, Any]:
    """graspeval compare's paired intervals of b - a on the table's metrics, with the relative change of the means;
    for SD, widened by both rows' simulation noise when they were replicated (as compare's SD gate)."""
    diffs = paired_differences(a, b, CompareConfig(n_boot=config.n_boot, seed=config.seed))
    out = {}
    for key in CHECK_KEYS + ("contact_iou",):
        if key not in diffs:
            continue
        vb = b.values(METRIC_BY_KEY[key].sample_key)
        base = float(np.mean([v for s, v in a.values(METRIC_BY_KEY[key].sample_key).items() if s in vb]))
        ci = diffs[key]
        noise = sim_noise_of((a, b)) if key == "sd_cm" else None
        if noise is not None:  # replicated SD: the simulation's noise of both rows beside the sampling interval
            ci = {**with_sim_noise(ci, noise), "sim_noise": noise}
        out[key] = {**ci, "rel": ci["mean"] / abs(base) if abs(base) > 1e-9 else None}
    return out


def _robust(ci: Mapping[str, Any] | None, want: str) -> bool:
    """Whether a verdict on ``ci`` would stand on another machine: False when its deciding end (``high`` for
    "lower", ``low`` for "higher") lies within sqrt(2) x the pair's simulation-noise half-width of 0.

    Another run of the same samples draws the simulation noise again: the difference of the two runs'
    differences has a 95 % half-width of sqrt(2) x ``sim_noise`` (both draws independent), so a verdict whose
    deciding end is nearer 0 than that may flip between machines. Without simulation noise (every metric but
    replicated SD) a verdict is robust: the float-level change of MPJPE between machines is 0.002 cm
    (reports/benchmarks.md, 'Table 1 under float-level perturbation').
    """
    if ci is None or not ci.get("sim_noise"):
        return True
    end = ci["high"] if want == "lower" else ci["low"]
    return bool(abs(end) > np.sqrt(2.0) * ci["sim_noise"])


def _direction(ci: Mapping[str, Any] | None) -> str:
    """"lower" / "higher" when the interval excludes 0, "n.s." when it does not."""
    if ci is None:
        return "n/a"
    if ci["high"] < 0:
        return "lower"
    if ci["low"] > 0:
        return "higher"
    return "n.s."


def _rel(ci: Mapping[str, Any], key: str) -> str:
    """``-79 % (-5.71 [-10.6, -2.7] mm)``: the relative change of the means, the paired interval in the unit."""
    unit = METRIC_BY_KEY[key].unit
    absolute = f"{ci['mean']:+.2f} [{ci['low']:+.2f}, {ci['high']:+.2f}]{' ' + unit if unit else ''}"
    return absolute if ci.get("rel") is None else f"{100 * ci['rel']:+.0f} % ({absolute})"


def _paper_rel(a: str, b: str, key: str) -> str:
    i = PAPER_KEYS.index(ALIGNED.get(key, key))
    pa, pb = PAPER_DEXYCB[a][i], PAPER_DEXYCB[b][i]
    return f"{100 * (pb - pa) / pa:+.0f} %"


def pattern_checks(doc: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The paper's pattern (PAPER.md), point by point: for each claim the paper's change, ours with its paired
    95 % interval, whether it holds here (the interval on the claimed side of 0), and where it does not, the
    name of the note that gives the likely reason (``reason``; the notes are prose about particular
    checkpoints, kept beside them: ``uvmodel.infer.benchmark_table.TABLE_NOTES``)."""
    pairs = doc["paired"]
    rows = {r["row"]: r for r in doc["rows"]}
    checks = []

    def add(claim: str, pair: str, key: str, want: str, note: str) -> None:
        a, b = pair.split("-")
        ci = pairs.get(pair, {}).get(key)
        got = _direction(ci)
        holds = got == want
        checks.append({"claim": claim, "pair": pair, "metric": key, "alignment": _alignment(key), "expected": want,
                       "observed": got,
                       "holds": holds, "robust": _robust(ci, want), "paper": _paper_rel(a, b, key),
                       "ours": None if ci is None else _rel(ci, key), "reason": None if holds else note})

    pose = ("mpjpe_cm", "pa_mpjpe_cm", "mpvpe_cm", "pa_mpvpe_cm")
    for key in pose:
        add("Hand Only improves pose accuracy (about 10 %)", "rgb2uv-handonly", key, "lower", "handonly_decode")
    for key in pose:
        add("Hand+Object trades some pose accuracy", "rgb2uv-handobject", key, "higher", "handobject_accuracy")
    hold_note = {"pd_mm": "handobject_penetration", "siv_cm3": "handobject_penetration", "sd_cm": "handobject_sd"}
    for key in ("pd_mm", "siv_cm3", "sd_cm"):
        add("Hand+Object lowers PD, SIV and SD clearly", "rgb2uv-handobject", key, "lower", hold_note[key])
    for base in ("manocnn", "manofit"):
        for uv in ("rgb2uv", "handonly"):
            for key in CHECK_KEYS:
                add(f"{ROW_LABEL[uv]} beats {ROW_LABEL[base]}", f"{base}-{uv}", key, "lower", _mano_note(base, key))
    iou = rows.get("rgb2uv", {}).get("cells", {}).get("contact_iou", {}).get("value")
    checks.append({"claim": f"RGB2UV's predicted contact reaches an IoU of about {PAPER_CONTACT_IOU:.0%}",
                   "pair": "rgb2uv", "metric": "contact_iou", "expected": f"about {PAPER_CONTACT_IOU}",
                   "observed": None if iou is None else f"{iou:.3f}", "paper": f"{PAPER_CONTACT_IOU:.2f}",
                   "ours": None if iou is None else f"{iou:.3f}",
                   "holds": iou is not None and iou >= PAPER_CONTACT_IOU - 0.1, "robust": True, "alignment": None,
                   "reason": "rgb2uv_contact" if iou is None or iou < PAPER_CONTACT_IOU - 0.1 else None})
    return checks


def count_checks(checks: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, int]]:
    """Per alignment ("absolute", "procrustes"): how many of the checks judged on it hold, of all and of those
    without MANO Fit. A check on a pose metric counts for its own alignment only, the others for both, so each
    alignment counts the paper's claims once (28 checks, 18 without MANO Fit)."""
    out = {}
    for alignment in ("absolute", "procrustes"):
        mine = [c for c in checks if c.get("alignment") in (None, alignment) and c["observed"] != "n/a"]
        nofit = [c for c in mine if "manofit" not in c["pair"]]
        out[alignment] = {"held": sum(bool(c["holds"]) for c in mine), "judged": len(mine),
                          "held_without_manofit": sum(bool(c["holds"]) for c in nofit),
                          "judged_without_manofit": len(nofit)}
    return out


def _alignment(key: str) -> str | None:
    """"procrustes" for an aligned pose metric, "absolute" for a camera-frame one, None for the others."""
    return "procrustes" if key in ALIGNED else "absolute" if key in ALIGNED.values() else None


def _mano_note(base: str, key: str) -> str:
    """The note on why a UV method may not beat a MANO baseline on ``key``."""
    if key in ("mpjpe_cm", "mpvpe_cm") or key in ALIGNED:
        return "manofit_pose" if base == "manofit" else "manocnn_pose"
    return "mano_physics"
