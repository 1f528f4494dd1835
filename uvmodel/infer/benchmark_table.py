"""The words of `uvmodel benchmark`'s table: table.md, table.csv, table.json and table.png from the statistics'
document, with the notes on particular checkpoints read from the file beside them (``TABLE_NOTES``)."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any, Mapping

from graspeval.files import atomic_write_text
from graspeval.paths import MODELS_DIR
from graspeval.physics.provenance import sd_statement
from uvmodel.infer.benchmark_stats import (CHECK_KEYS, COLUMNS, PAPER_CONTACT_IOU, PAPER_OBJECTIVE_ROW, ROW_LABEL,
                                           SELECTABLE, count_checks, pattern_checks)

__all__ = ["TABLE_NOTES", "read_notes", "write_table"]

# Our reading of why a claim does not hold with the committed checkpoints: prose about them, kept beside their
# model cards (assets/models/README.md) and quoted by the table.
TABLE_NOTES = MODELS_DIR / "table_notes.md"


_TITLE = {k: t for k, t, *_ in COLUMNS}


def _who(pair: str) -> str:
    """"rgb2uv-handonly" -> "Hand Only vs RGB2UV" (the change is the first's, relative to the second)."""
    a = pair.split("-")
    return f"{ROW_LABEL.get(a[1], a[1])} vs {ROW_LABEL.get(a[0], a[0])}" if len(a) == 2 else ROW_LABEL.get(a[0], a[0])


def _fmt_cell(cell: Mapping[str, Any], fmt: str) -> str:
    v = cell.get("value")
    if v is None:
        return "—"
    ci = cell.get("ci")
    if ci is None:
        return format(v, fmt)
    return f"{format(v, fmt)} [{format(ci['low'], fmt)}, {format(ci['high'], fmt)}]"


EDGE = "†"  # a verdict within the simulation noise of its edge (benchmark_stats._robust)


def _edge(check: Mapping[str, Any]) -> str:
    return "" if check.get("robust", True) else f" {EDGE}"


def _edge_count(judged: list[Mapping[str, Any]]) -> str:
    """", of which 1 holding and 2 not within the simulation noise of their edge (†)", or nothing."""
    edge = [c for c in judged if not c.get("robust", True)]
    if not edge:
        return ""
    held = sum(c["holds"] for c in edge)
    verdicts, lie = ("verdict", "lies") if len(edge) == 1 else ("verdicts", "lie")
    return (f"; {len(edge)} {verdicts} ({held} holding, {len(edge) - held} not) {lie} within the simulation noise of "
            f"their edge ({EDGE}) and may differ on another machine")


def read_notes(path: Path = TABLE_NOTES) -> dict[str, str]:
    """The notes of a notes file: the first word of each ``##`` heading -> the lines below it joined by spaces."""
    notes: dict[str, list[str]] = {}
    lines: list[str] | None = None
    for line in Path(path).read_text().splitlines():
        if line.startswith("## "):
            lines = notes.setdefault(line[3:].split()[0], [])
        elif lines is not None and line.strip():
            lines.append(line.strip())
    return {name: " ".join(text) for name, text in notes.items()}


def _replicates_sentence(doc: Mapping[str, Any]) -> str:
    """How SD was replicated (graspeval --sd-replicates), or nothing for single runs."""
    jitter = (doc.get("protocol") or {}).get("jitter")
    if not jitter:
        return ""
    k = jitter["k"]
    return (f" SD is each sample's mean over {k + 1} runs (`--sd-replicates {k}`: the scene translated by offsets of "
            f"at most {1000 * jitter['max_offset_m']:.1f} mm per axis, seed {jitter['seed']}), since a single run is "
            "chaotic at the last bit of its input (reports/benchmarks.md, 'SD chaos under float-level "
            "perturbation'); the SD column's intervals are the sampling bootstrap of those means widened in quadrature "
            "by the row's simulation noise (graspeval's sd_noise_cm), the SD pattern checks' intervals by both rows'. "
            f"{EDGE} marks a check whose deciding end lies within sqrt(2) x that noise of 0: a rerun on another "
            "machine may give the other verdict (uvmodel.infer.benchmark_stats._robust).")


def _sd_protocol(doc: Mapping[str, Any]) -> str:
    return str((doc.get("protocol") or {}).get("name", "obman"))


def _provenance_sentence(doc: Mapping[str, Any]) -> str:
    """graspeval's one sentence on which protocol the SD columns come from and whether published SD compares."""
    text = sd_statement(doc.get("protocol"), runs=False)  # the replicates have their own sentence
    return "" if text is None else " " + text


def write_table(out: Path, doc: dict[str, Any], notes_file: Path = TABLE_NOTES) -> None:
    """table.json, table.csv, table.md and table.png from ``build_table``'s document; the checks' ``reason``
    is the text of their note in ``notes_file``."""
    notes, checks = read_notes(notes_file), pattern_checks(doc)
    missing = sorted({c["reason"] for c in checks if c["reason"] and c["reason"] not in notes})
    if missing:
        raise ValueError(f"{notes_file}: no note {', '.join(missing)} (expected a '## NAME' section for each)")
    doc["checks"] = [{**c, "reason": notes[c["reason"]] if c["reason"] else None} for c in checks]
    doc["check_counts"] = count_checks(doc["checks"])
    atomic_write_text(out / "table.json", json.dumps(doc, indent=1) + "\n")
    with open(out / "table.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["row", "source"] + [f"{k}" for k, *_ in COLUMNS] + [f"{k}_low" for k, *_ in COLUMNS]
                   + [f"{k}_high" for k, *_ in COLUMNS] + ["sd_engine_agreement", "n_samples"])
        for r in doc["rows"]:
            c = r["cells"]
            w.writerow([r["row"], "ours"] + [c[k]["value"] for k, *_ in COLUMNS]
                       + [c[k]["ci"]["low"] if c[k]["ci"] else "" for k, *_ in COLUMNS]
                       + [c[k]["ci"]["high"] if c[k]["ci"] else "" for k, *_ in COLUMNS]
                       + [c["sd_engine_agreement"]["value"], r["n_samples"]])
            if r["paper_dexycb"]:
                p = r["paper_dexycb"]
                w.writerow([r["row"], "paper DexYCB"] + [p.get(k, "") for k, *_ in COLUMNS]
                           + [""] * (2 * len(COLUMNS)) + ["", ""])
    (out / "table.md").write_text(_markdown(doc))
    _plot(out / "table.png", doc)


def _markdown(doc: Mapping[str, Any]) -> str:
    cal = doc["mujoco_calibration"]
    n = doc["n_samples"]
    head = "| method | " + " | ".join(f"{t} ({u})" if u else t for _, t, u, _ in COLUMNS) + " | engines agree |"
    lines = [
        "# Table 1 on our benchmark (`uvmodel benchmark`)", "",
        f"Test split: `{doc['data']}`{doc['subset']} ({n} synthetic images of the bundled open hand holding the 21 YCB objects "
        "of DexYCB). Checkpoints: " + ", ".join(f"`{p}`" for p in doc["models"].values()) + ".",
        f"Hand+Object: `uvmodel refine` with `{doc['refine']}`; Hand Only: its VAE's decode of z_0; MANO Fit: "
        f"`uvmodel fit` ({doc['fit']}).", *_paper_objective_lines(doc), "", *_selection_lines(doc.get("selection")),
        f"Every number is `graspeval evaluate`'s (SD: the `{_sd_protocol(doc)}` pybullet protocol; SD MuJoCo: the "
        "cross-check on convex hand parts), every interval graspeval's seeded paired bootstrap (95 %, "
        f"{doc['bootstrap']['n_boot']} resamples): [low, high] of the row's mean. The rows in *italics* are the "
        "paper's, **on DexYCB: another dataset** (real images, MANO hands), beside ours for the pattern, not for "
        "the values." + _replicates_sentence(doc) + _provenance_sentence(doc), "",
        head, "|" + "---|" * (len(COLUMNS) + 2),
    ]
    for r in doc["rows"]:
        c = r["cells"]
        agree = c["sd_engine_agreement"]["value"]
        label = r["label"] + (" (reference)" if r["reference"] else "")
        lines.append(f"| {label} | " + " | ".join(_fmt_cell(c[k], fmt) for k, _, _, fmt in COLUMNS)
                     + f" | {'—' if agree is None else format(agree, '.2f')} |")
        if r["paper_dexycb"]:
            p = r["paper_dexycb"]
            vals = [format(p[k], fmt) if k in p else "" for k, _, _, fmt in COLUMNS]
            if r["row"] == "rgb2uv":
                vals[[k for k, *_ in COLUMNS].index("contact_iou")] = f"{PAPER_CONTACT_IOU:.2f}"
            lines.append("| *paper, DexYCB* | " + " | ".join(f"*{v}*" if v else "" for v in vals) + " | |")
    lines += [
        "",
        f"The MuJoCo cross-check is a second engine on a simpler hand (convex parts), not a second SD: on the "
        f"calibration's held-out synthetic grasps ({cal['n_heldout']}) it agrees with pybullet on the same convex "
        f"hand for {cal['engine_agreement']:.1%} of stable/unstable verdicts and with the protocol for "
        f"{cal['protocol_agreement']:.1%} ({cal['where']}). 'engines agree': the share of this row's samples on the "
        "same side of 2 cm in both.", "",
        "Contact IoU scores a method's predicted contact mask against the true one: RGB2UV's own mask, carried by "
        "the rows built on its maps (Hand Only, Hand+Object, MANO Fit); a file without a mask (MANO CNN, the "
        "reference rows without one) is scored on graspeval's 4 mm proximity rule applied to its hand.", "",
        "## Does the paper's pattern hold here?", "",
        "Each claim of PAPER.md, checked with the paired 95 % interval of the per-sample differences (same "
        "samples, same bootstrap as `graspeval compare`). A cell gives the paper's change on DexYCB, ours with its "
        "paired interval of the difference of means (in the metric's unit), and whether the claim holds here: "
        "**yes** when the interval lies on the claimed side of 0, *n.s.* when it holds 0, **no** when it lies on "
        "the other side. Changes are the first method's, relative to the second.", "",
        "The paper does not say how its MPJPE and MPVPE are aligned: a claim about them is checked on the absolute "
        "(camera-frame) and on the Procrustes-aligned (PA-) variant, each against the paper's change of its one "
        "number.", "",
        "| claim | " + " | ".join(f"{t}" for k, t, *_ in COLUMNS if k in CHECK_KEYS) + " |",
        "|---|" + "---|" * len(CHECK_KEYS),
    ]
    groups: dict[tuple[str, str], dict[str, Any]] = {}
    for ck in doc["checks"]:
        groups.setdefault((ck["claim"], ck["pair"]), {})[ck["metric"]] = ck
    for (claim, pair), by_metric in groups.items():
        a = pair.split("-")
        who = _who(pair)
        cells = []
        keys = CHECK_KEYS if len(a) == 2 else ()
        for key in keys:
            ck = by_metric.get(key)
            if ck is None:
                cells.append("")
                continue
            verdict = "**yes**" if ck["holds"] else ("*n.s.*" if ck["observed"] == "n.s." else
                                                     "n/a" if ck["observed"] == "n/a" else "**no**")
            cells.append(f"paper {ck['paper']}; ours {ck['ours'] or '—'}: {verdict}{_edge(ck)}")
        if len(a) == 1:
            ck = next(iter(by_metric.values()))
            lines.append(f"| {claim} ({who}) | paper {ck['paper']}, ours {ck['ours'] or '—'}: "
                         f"{'**yes**' if ck['holds'] else '**no**'} |" + " |" * (len(CHECK_KEYS) - 1))
        else:
            lines.append(f"| {claim} ({who}) | " + " | ".join(cells) + " |")
    lines += ["", "In short:", ""]
    for (claim, pair), by_metric in groups.items():
        judged = [c for c in by_metric.values() if c["observed"] != "n/a"]
        yes = [_TITLE.get(c["metric"], c["metric"]) + _edge(c) for c in judged if c["holds"]]
        no = [_TITLE.get(c["metric"], c["metric"]) + _edge(c) for c in judged if not c["holds"]]
        verdict = ("holds" if not no else "does not hold" if not yes else
                   f"holds on {', '.join(yes)}; not on {', '.join(no)}")
        lines.append(f"- {claim} ({_who(pair)}): {verdict if judged else 'not judged (no values)'}.")
    lines += ["", "Where it does not hold, the likely reason (our reading, not measured by this table):", ""]
    seen = set()
    for ck in doc["checks"]:
        if ck["holds"] or ck["observed"] == "n/a" or ck["reason"] in seen:
            continue
        seen.add(ck["reason"])
        same = [c for c in doc["checks"] if c["reason"] == ck["reason"] and not c["holds"] and c["observed"] != "n/a"]
        by_claim: dict[str, list[str]] = {}
        for c in same:
            by_claim.setdefault(f"{c['claim']} ({_who(c['pair'])})", []).append(_TITLE.get(c["metric"], c["metric"]))
        where = "; ".join(f"{k}: {', '.join(v)}" for k, v in by_claim.items())
        lines.append(f"- {where}: {ck['reason']}.")
    judged = [c for c in doc["checks"] if c["observed"] != "n/a"]
    lines += [
        "", f"{sum(c['holds'] for c in judged)} of {len(judged)} checks hold"
        + (f" ({len(doc['checks']) - len(judged)} not judged: no value)" if len(judged) < len(doc["checks"]) else "")
        + _edge_count(judged) + ".", _counts_line(doc["check_counts"]), "",
        "## Files", "",
        "`table.json` (every value, interval and check), `table.csv`, `table.png`; the rows' graspeval reports "
        "under `evals/<row>/report.html` and the comparison against RGB2UV under `compare/compare.html` (in the "
        "benchmark's folder, not committed).", "",
    ]
    return "\n".join(lines)


def _counts_line(counts: Mapping[str, Mapping[str, int]]) -> str:
    """The paper's claims counted once per alignment of MPJPE and MPVPE (benchmark_stats.count_checks)."""
    a, p = counts["absolute"], counts["procrustes"]
    return (f"Counting each claim once: with absolute MPJPE and MPVPE {a['held']} of {a['judged']} hold "
            f"({a['held_without_manofit']} of the {a['judged_without_manofit']} without MANO Fit); with the "
            f"Procrustes-aligned ones {p['held']} of {p['judged']} ({p['held_without_manofit']} of "
            f"{p['judged_without_manofit']}).")


def _paper_objective_lines(doc: Mapping[str, Any]) -> list[str]:
    """One sentence when Hand+Object's setting is not the paper's objective and the table has its row."""
    if doc.get("refine_paper") is None:
        return []
    return [f"Hand+Object's setting is not the paper's objective (L_KL + L_pene over the predicted contact region, "
            f"weights 1, no attraction, the tol stop): the row *{ROW_LABEL[PAPER_OBJECTIVE_ROW.key]}* refines with "
            f"{_setting_value(doc['refine_paper'])}, the same optimiser on the paper's objective."]


def _setting_value(value: Any) -> str:
    if isinstance(value, Mapping):
        return ", ".join(f"{k} `{v[:12] if len(str(v)) == 64 else v}`" for k, v in value.items())
    return f"`{value}`" if value else "the defaults"


def _selection_lines(selection: Mapping[str, Any] | None) -> list[str]:
    """Which split chose each setting, from the selection records (table.json's "selection"), never asserted."""
    if selection is None:
        return []
    test = selection["test_split"]
    lines = ["How the settings were chosen (table.json's `selection`; `uvmodel benchmark` refuses a selection record "
             f"whose split shares its folder, its ground truth or any sample with the scored data, `{test['data']}`: "
             f"{test['n_samples']} samples, ground truth sha256 {test['gt_sha256'][:12]}):", ""]
    for name, entry in selection["settings"].items():
        words = SELECTABLE.get(name, name)
        split = entry.get("chosen_on")
        if split is not None:
            text = (f"- {words}: {_setting_value(entry['value'])}, chosen on `{split['data']}` ({split['n_samples']} "
                    f"samples, ground truth sha256 {split['gt_sha256'][:12]}) by the rule {entry.get('rule', '?')}")
            text += f": {entry['rule_text']}" if entry.get("rule_text") else ""
            if entry.get("criterion"):  # a checkpoints record (no simulation in its rule) has no "sd" entry
                text += f" (criterion: {', '.join(entry['criterion'])}" + (f"; {entry['sd']})" if entry.get("sd") else ")")
            text += f"; record `{entry['file']}`." if entry.get("file") else "."
            if entry.get("same_graspvae") is False:
                text += " It was chosen with another GraspVAE checkpoint than this table's (sha256 differs)."
        else:
            text = (f"- {words}: {_setting_value(entry['value'])} ({entry.get('source', 'given')}); no selection "
                    "record names the split that chose it.")
        for key, split_name in (("train_data_overlap", "training"), ("val_data_overlap", "validation")):
            if entry.get(key):
                text += f" Its {split_name} split and the test split overlap: {entry[key]}."
        lines.append(text)
    if not any(e.get("chosen_on") for e in selection["settings"].values()):
        lines.append("- No setting of this table comes with a selection record (`--selection`): which split chose "
                     "them is not recorded, and nothing here shows that the test split did not.")
    return lines + [""]


def _plot(path: Path, doc: Mapping[str, Any]) -> None:
    """MPJPE against PD and SD, ours (with intervals) beside the paper's DexYCB values."""
    import matplotlib  # lazy (0.5 s with pyplot): only the table's figure needs it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 4.2))
    for ax, key, title in ((axes[0], "pd_mm", "PD (mm)"), (axes[1], "sd_cm", "SD (cm)")):
        for r in doc["rows"]:
            c = r["cells"]
            x, y = c["mpjpe_cm"], c[key]
            if x["value"] is None or y["value"] is None:
                continue
            xe = None if not x["ci"] else [[x["value"] - x["ci"]["low"]], [x["ci"]["high"] - x["value"]]]
            ye = None if not y["ci"] else [[y["value"] - y["ci"]["low"]], [y["ci"]["high"] - y["value"]]]
            ax.errorbar(x["value"], y["value"], xerr=xe, yerr=ye, fmt="o", capsize=3,
                        alpha=0.5 if r["reference"] else 1.0)
            ax.annotate(r["label"], (x["value"], y["value"]), textcoords="offset points", xytext=(5, 5), fontsize=8)
        ax.set_xlabel("MPJPE (cm)")
        ax.set_ylabel(title)
        ax.set_title(f"ours: MPJPE vs {title.split()[0]} (95 % intervals)")
        ax.grid(alpha=0.3)
    ax = axes[2]
    for r in doc["rows"]:
        p = r["paper_dexycb"]
        if p:
            ax.plot(p["mpjpe_cm"], p["pd_mm"], "s", color="grey")
            ax.annotate(r["label"], (p["mpjpe_cm"], p["pd_mm"]), textcoords="offset points", xytext=(5, 5),
                        fontsize=8)
    ax.set_xlabel("MPJPE (cm)")
    ax.set_ylabel("PD (mm)")
    ax.set_title("paper, DexYCB (another dataset)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
