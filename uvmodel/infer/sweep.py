"""`uvmodel sweep`: refine once per optimiser setting of a grid, evaluate each result with graspeval (simulation
included) and compare every setting with a baseline setting through `graspeval compare` (paired intervals,
Pareto plot, regression gates). Resumable: a setting whose refinement and evaluation are complete is not redone.

Folder layout (``out``)::

    sweep.json            inputs (checkpoint, maps, data, ground truth with their sha256) and the grid
    settings/<slug>/      refined.npz, refine.json, trajectories.csv, eval/ (a graspeval run folder)
    compare/              compare.md, compare.html, compare.json (graspeval compare, baseline first)
    summary.md, summary.csv, trajectories.png
    selection.json        only with ``select``: the setting chosen by ``uvmodel.infer.selection.RULE_TEXT`` against
                          the z_0 decode (added as the setting max_steps=0 when the grid has none), on this sweep's
                          split, with every candidate's intervals (a selection record for `uvmodel benchmark`)
"""

from __future__ import annotations

import csv
import itertools
import json
import shutil
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
from rich.console import Console

from graspeval.evaluate import EvaluateConfig, evaluate
from graspeval.files import atomic_write_text, sha256_file
from graspeval.io.schema import SchemaError
from graspeval.report.compare import (CompareConfig, compare_runs, gate_line, paired_differences, paired_sim_noise,
                                     parse_gate, sim_noise_of, with_sim_noise)
from graspeval.report.compare_report import write_compare
from graspeval.report.rundir import load_run
from uvmodel.infer.records import SD_PROTOCOL, SD_REPLICATES, cast_option, changed_keys, options_text
from uvmodel.infer.refine import RefineConfig, run_refine
from uvmodel.infer.selection import (RULE_NAME, RULE_TEXT, SELECTION_FILE, Candidate, SelectionError, apply_rule,
                                     split_fingerprint, write_selection)

__all__ = ["SWEEP_FORMAT", "SweepError", "Setting", "parse_grid", "parse_setting", "run_sweep", "settings_of"]

SWEEP_FORMAT = "uvmodel-sweep/1"
SUMMARY_METRICS = ("mpjpe_cm", "mpvpe_cm", "pd_mm", "siv_cm3", "sd_cm", "contact_iou")
PAIRED_METRICS = ("mpjpe_cm", "pd_mm", "sd_cm")
_FIELDS = {f.name: f for f in fields(RefineConfig)}


class SweepError(ValueError):
    """A grid, baseline or sweep folder that cannot be used (the message names it)."""


@dataclass(frozen=True)
class Setting:
    """One point of the grid: the options it sets (name -> value, in grid order) on top of ``base``."""

    values: tuple[tuple[str, Any], ...]

    @property
    def label(self) -> str:
        """``lr=1e-06 max_steps=100``: how the setting is named in every table."""
        return " ".join(f"{k}={_fmt(v)}" for k, v in self.values)

    @property
    def slug(self) -> str:
        """A folder name: ``lr1e-06_max_steps100``."""
        return "_".join(f"{k}{_fmt(v)}" for k, v in self.values).replace("/", "-") or "defaults"

    def config(self, base: RefineConfig) -> RefineConfig:
        return replace(base, **dict(self.values))


def _fmt(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def _cast(name: str, text: str, where: str) -> Any:
    if name not in _FIELDS:
        raise SweepError(f"{where}: unknown option {name!r}; expected one of {', '.join(_FIELDS)}")
    try:
        return cast_option(type(getattr(RefineConfig(), name)), name, text, where)
    except ValueError as exc:
        raise SweepError(str(exc)) from None


def parse_grid(axes: Sequence[str]) -> list[tuple[str, list[Any]]]:
    """``["lr=1e-6,1e-4", "max_steps=100,1000"]`` -> [("lr", [1e-6, 1e-4]), ("max_steps", [100, 1000])].

    Raises SweepError for an unknown option, a value of the wrong type, an empty or repeated axis.
    """
    grid, seen = [], set()
    for axis in axes:
        name, sep, values = axis.partition("=")
        name = name.strip()
        where = f"--grid {axis!r}"
        if not sep or not values.strip():
            raise SweepError(f"{where}: expected NAME=V1,V2,..., e.g. lr=1e-6,1e-4")
        if name in seen:
            raise SweepError(f"{where}: {name} is given twice")
        seen.add(name)
        parsed = [_cast(name, v.strip(), where) for v in values.split(",")]
        if len(set(parsed)) != len(parsed):
            raise SweepError(f"{where}: a value is repeated")
        grid.append((name, parsed))
    if not grid:
        raise SweepError("--grid: at least one axis expected, e.g. --grid lr=1e-6,1e-4")
    return grid


def parse_setting(text: str, grid: list[tuple[str, list[Any]]]) -> Setting:
    """A ``--baseline "lr=1e-6,max_steps=1000"``: every grid axis must be given (other options are the sweep's)."""
    given = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        name, sep, value = part.partition("=")
        if not sep:
            raise SweepError(f"--baseline {text!r}: expected NAME=V pairs separated by commas")
        given[name.strip()] = _cast(name.strip(), value.strip(), f"--baseline {text!r}")
    names = [n for n, _ in grid]
    missing, extra = [n for n in names if n not in given], [n for n in given if n not in names]
    if missing or extra:
        raise SweepError(f"--baseline {text!r}: expected a value for each grid axis ({', '.join(names)}); "
                         f"missing {missing or 'none'}, not in the grid {extra or 'none'}")
    return Setting(tuple((n, given[n]) for n in names))


def settings_of(grid: list[tuple[str, list[Any]]]) -> list[Setting]:
    """The grid's settings, in order (the last axis varies fastest)."""
    names = [n for n, _ in grid]
    return [Setting(tuple(zip(names, combo))) for combo in itertools.product(*(v for _, v in grid))]


def default_baseline(grid: list[tuple[str, list[Any]]], base: RefineConfig) -> Setting:
    """The paper's setting on the grid's axes: ``base``'s value of each axis."""
    return Setting(tuple((n, getattr(base, n)) for n, _ in grid))


def _inputs_record(vae: Path, maps: Path, data: Path, gt: Path, base: RefineConfig, simulate: bool,
                   sd_replicates: int, sd_protocol: str = SD_PROTOCOL) -> dict:
    return {"format": SWEEP_FORMAT, "vae_sha256": sha256_file(vae), "maps_sha256": sha256_file(maps),
            "gt_sha256": sha256_file(gt), "data": str(Path(data).resolve()), "base_settings": asdict(base),
            "simulate": simulate, "sd_replicates": sd_replicates, "sd_protocol": sd_protocol}


def _complete(folder: Path) -> bool:
    """Refined and evaluated, or found invalid (the folder's name and sweep.json fix the settings)."""
    return ((folder / "refine.json").is_file() and (folder / "eval" / "metrics.json").is_file()) or \
        (folder / INVALID).is_file()


INVALID = "invalid.txt"  # a setting whose refined hands graspeval refuses: the problems, one per line


def run_sweep(vae: Path, maps: Path, data: Path, gt: Path, out: Path, grid: list[tuple[str, list[Any]]], *,
              baseline: Setting | None = None, gates: Sequence[str] = (), base: RefineConfig = RefineConfig(),
              workers: int = 1, simulate: bool = True, sd_replicates: int = SD_REPLICATES, batch_size: int = 32,
              device: str = "cpu",
              progress: bool = True, log: Callable[[str], None] = print, n_boot: int = 1000,
              select: bool = False, sd_protocol: str = SD_PROTOCOL) -> dict:
    """Refine, evaluate and compare every setting of ``grid``; returns the compare document (gates included).

    The baseline (default: ``base``'s values on the grid's axes, the paper's) is added to the settings when
    the grid does not hold it. A sweep folder made from other inputs is refused (SweepError), so a rerun of
    the same command only does the settings not finished. ``select``: also choose a setting by
    ``uvmodel.infer.selection.RULE_TEXT`` (the z_0 decode, max_steps=0, is added when no setting is one) and write
    selection.json; the document then holds it under "selection".
    """
    parsed_gates = tuple(parse_gate(g) for g in gates)  # a malformed gate fails before any work
    settings = settings_of(grid)
    baseline = baseline or default_baseline(grid, base)
    if baseline not in settings:
        settings.insert(0, baseline)
        log(f"baseline {baseline.label} is not in the grid: added")
    z0 = next((s for s in settings if s.config(base).max_steps == 0), None) if select else None
    if select and z0 is None:
        z0 = Setting((("max_steps", 0),))
        settings.append(z0)
        log(f"the z_0 decode ({z0.label}), the selection rule's reference, is not in the grid: added")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    record = _inputs_record(vae, maps, data, gt, base, simulate, sd_replicates, sd_protocol)
    sweep_json = out / "sweep.json"
    diff = changed_keys(sweep_json, record)
    if diff:
        raise SweepError(f"--out: {out} holds a sweep of other inputs ({', '.join(diff)} differ); use another folder")
    record["grid"] = [[n, v] for n, v in grid]
    record["baseline"] = baseline.label
    atomic_write_text(sweep_json, json.dumps(record, indent=1) + "\n")

    console = Console(stderr=True, quiet=not progress)
    for i, setting in enumerate(settings, 1):
        folder = out / "settings" / setting.slug
        if _complete(folder):
            log(f"[{i}/{len(settings)}] {setting.label}: done before, kept")
            continue
        try:
            if not (folder / "refine.json").is_file():  # refine.json is written last: a finished refinement
                log(f"[{i}/{len(settings)}] {setting.label}: refine")
                shutil.rmtree(folder / "eval", ignore_errors=True)  # an evaluation of an unfinished file
                run_refine(vae, maps, data, folder / "refined.npz", setting.config(base), batch_size, device,
                           console)
            log(f"[{i}/{len(settings)}] {setting.label}: evaluate")
            evaluate(folder / "refined.npz", folder / "eval", gt,
                     EvaluateConfig(workers=workers, simulate=simulate, progress=progress,
                                    sd_replicates=sd_replicates, protocol=sd_protocol))
        except SchemaError as err:  # e.g. an exploding learning rate: a result of the sweep, not a crash
            problems = [str(p) for p in err.problems]
            folder.mkdir(parents=True, exist_ok=True)
            (folder / INVALID).write_text("\n".join(problems) + "\n")
            log(f"[{i}/{len(settings)}] {setting.label}: refined hands are invalid ({len(problems)} problems, "
                f"first: {problems[0]})")

    invalid = {s.label: (out / "settings" / s.slug / INVALID).read_text().splitlines()[0]
               for s in settings if (out / "settings" / s.slug / INVALID).is_file()}
    if baseline.label in invalid:
        raise SweepError(f"--baseline {baseline.label}: its refined hands are invalid ({invalid[baseline.label]}); "
                         "nothing to compare with")
    ordered = [baseline] + [s for s in settings if s != baseline and s.label not in invalid]
    runs = [load_run(out / "settings" / s.slug / "eval") for s in ordered]
    if len(runs) > 1:
        result = compare_runs(runs, CompareConfig(baseline=0, gates=parsed_gates,
                                                  names=tuple(s.label for s in ordered), n_boot=n_boot))
        write_compare(result, out / "compare")
    else:
        result = {"baseline": baseline.label, "runs": [], "paired": {}, "gates": []}
    # a setting with invalid output fails every gate: it is worse than any number
    result["invalid"] = invalid
    result["gates"] = list(result["gates"]) + [
        {"rule": g.rule, "run": label, "metric": g.metric, "failed": True, "invalid": problem}
        for g in parsed_gates for label, problem in invalid.items()]
    if select:
        if z0.label in invalid:
            raise SweepError(f"--select: the z_0 decode's hands are invalid ({invalid[z0.label]}); nothing to judge "
                             "the settings against")
        result["selection"] = _select(out, ordered, runs, z0, base, data, gt, simulate, sd_replicates, n_boot, vae)
        log(f"selection ({RULE_NAME}): {result['selection']['label']}; wrote {out / SELECTION_FILE}")
    _write_summary(out, ordered, result)
    _plot_trajectories(out, ordered)
    return result


def _select(out: Path, ordered: list[Setting], runs: list, z0: Setting, base: RefineConfig, data: Path, gt: Path,
            simulate: bool, sd_replicates: int, n_boot: int, vae: Path) -> dict:
    """Apply the selection rule to the evaluated settings (against the z_0 decode) and write selection.json;
    returns its "refine" entry."""
    ref = runs[ordered.index(z0)]
    candidates = []
    for s, run in zip(ordered, runs):
        d_mpjpe = d_sd = None
        if s != z0:
            diffs = paired_differences(ref, run, CompareConfig(n_boot=n_boot))
            d_mpjpe, d_sd = diffs.get("mpjpe_cm"), diffs.get("sd_cm") if simulate else None
            noise = sim_noise_of((ref, run)) if d_sd is not None else None
            if noise is not None:
                d_sd = {**with_sim_noise(d_sd, noise), "sim_noise": noise}
        if run.metrics.get("pd_mm") is None or run.metrics.get("mpjpe_cm") is None:
            raise SweepError(f"--select: setting {s.label} has no PD or MPJPE (no ground truth?)")
        candidates.append(Candidate(s.label, options_text(s.config(base)), run.metrics["pd_mm"],
                                    run.metrics["mpjpe_cm"], d_mpjpe, d_sd))
    try:
        chosen, verdicts = apply_rule(candidates, with_sd=simulate)
    except SelectionError as exc:
        raise SweepError(str(exc)) from None
    setting = ordered[[c.label for c in candidates].index(chosen.label)]
    noise = ("not simulated: SD is not in the criterion" if not simulate else
             f"SD replicated (--sd-replicates {sd_replicates}): its intervals hold both runs' simulation noise"
             if sd_replicates > 0 else "SD single runs (--sd-replicates 0): its simulation noise is not measured, "
             "its intervals are the sampling bootstrap's only")
    entry = {"value": chosen.value, "label": chosen.label, "config": asdict(setting.config(base)),
             "chosen_on": split_fingerprint(data, gt), "rule": RULE_NAME, "rule_text": RULE_TEXT,
             "criterion": ["pd_mm", "mpjpe_cm"] + (["sd_cm"] if simulate else []), "sd": noise,
             "reference": z0.label, "n_boot": n_boot, "vae_sha256": sha256_file(vae), "by": "uvmodel sweep --select",
             "candidates": verdicts}
    write_selection(out / SELECTION_FILE, {"refine": entry})
    return entry


def _write_summary(out: Path, ordered: list[Setting], result: dict) -> None:
    """summary.csv (one row per setting) and summary.md (the table a reader starts with)."""
    rows = []
    for s in ordered:
        rec = json.loads((out / "settings" / s.slug / "refine.json").read_text())
        metrics = json.loads((out / "settings" / s.slug / "eval" / "metrics.json").read_text())
        row = {"setting": s.label, **{k: v for k, v in s.values}, "refine_s": rec["seconds"],
               "steps_mean": rec["steps_mean"], "steps_max": rec["steps_max"]}
        row.update({k: metrics.get(k) for k in SUMMARY_METRICS})
        paired = result["paired"].get(s.label, {})
        for k in PAIRED_METRICS:
            ci = paired.get(k)
            if ci is not None and k == "sd_cm":  # SD: the sampling interval widened by both runs' simulation noise
                ci = with_sim_noise(ci, paired_sim_noise(result, k, s.label)[0])
            row[f"d_{k}"] = None if ci is None else ci["mean"]
            row[f"d_{k}_low"] = None if ci is None else ci["low"]
            row[f"d_{k}_high"] = None if ci is None else ci["high"]
        rows.append(row)
    with (out / "summary.csv").open("w", newline="") as fh:
        # every setting's options (the z_0 decode of --select sets max_steps alone), blank where a setting has none
        writer = csv.DictWriter(fh, fieldnames=list(dict.fromkeys(k for r in rows for k in r)), restval="")
        writer.writeheader()
        writer.writerows(rows)

    def num(v, fmt=".3f"):
        return "n/a" if v is None else format(v, fmt)

    def ci(r, k):
        if r["setting"] == ordered[0].label:
            return "baseline"
        if r[f"d_{k}"] is None:
            return "n/a"
        mark = "" if r[f"d_{k}_low"] <= 0 <= r[f"d_{k}_high"] else " *"
        return f"{r[f'd_{k}']:+.3f} [{r[f'd_{k}_low']:+.3f}, {r[f'd_{k}_high']:+.3f}]{mark}"

    lines = [f"# uvmodel sweep: {len(ordered)} settings, baseline {ordered[0].label}", "",
             "Every setting refines the same RGB2UV maps; each is scored by `graspeval evaluate` and compared with "
             "the baseline by `graspeval compare` (compare/compare.md, compare/compare.html). Differences are "
             "setting minus baseline with paired bootstrap 95 % intervals (for SD widened in quadrature by both runs' "
             "simulation noise, sd_noise_cm, as compare's gates); `*` marks an interval that excludes 0.",
             "", "| setting | refine s | steps mean / max | MPJPE cm | MPVPE cm | PD mm | SIV cm^3 | SD cm | "
             "contact IoU | dMPJPE cm | dPD mm | dSD cm |", "|" + "---|" * 13]
    for r in rows:
        lines.append(f"| {r['setting']} | {r['refine_s']:.1f} | {r['steps_mean']:.1f} / {r['steps_max']} | "
                     f"{num(r['mpjpe_cm'])} | {num(r['mpvpe_cm'])} | {num(r['pd_mm'])} | {num(r['siv_cm3'])} | "
                     f"{num(r['sd_cm'])} | {num(r['contact_iou'])} | {ci(r, 'mpjpe_cm')} | {ci(r, 'pd_mm')} | "
                     f"{ci(r, 'sd_cm')} |")
    for label, problem in result.get("invalid", {}).items():
        lines.append(f"| {label} | invalid output, not evaluated: {problem} |" + " |" * 11)
    sel = result.get("selection")
    if sel is not None:
        lines += ["", f"Selection ({sel['rule']}, {SELECTION_FILE}): **{sel['label']}**, {sel['rule_text']}. "
                  f"Criterion: {', '.join(sel['criterion'])}; {sel['sd']}."]
        lines += [f"- {v['label']}: excluded, {v['excluded_because']}" for v in sel["candidates"] if not v["admissible"]]
    failed = [g for g in result.get("gates", []) if g["failed"]]
    if result.get("gates"):
        lines += ["", f"Gates: {len(result['gates']) - len(failed)} passed, {len(failed)} failed."]
        lines += [f"- {gate_text(g)}" for g in failed]
    lines += ["", "![mean L_pene and L_KL along the optimisation](trajectories.png)", ""]
    (out / "summary.md").write_text("\n".join(lines))


def gate_text(check: dict) -> str:
    """A gate check as a line: graspeval's wording, or the setting's invalid output."""
    if "invalid" in check:
        return f"FAIL {check['rule']}: run {check['run']}: invalid output ({check['invalid']})"

    return gate_line(check)


def _plot_trajectories(out: Path, ordered: list[Setting]) -> None:
    """trajectories.png: mean L_pene (mm) and mean L_KL over the samples at each step, one line per setting
    (a sample that stopped keeps its last value)."""
    import matplotlib  # lazy (0.5 s with pyplot): only the end of a sweep draws

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for s in ordered:
        path = out / "settings" / s.slug / "trajectories.csv"
        last: dict[str, tuple[float, float]] = {}
        by_step: dict[int, dict[str, tuple[float, float]]] = {}
        with path.open() as fh:
            for row in csv.DictReader(fh):
                by_step.setdefault(int(row["step"]), {})[row["sample_id"]] = (float(row["pene_m"]), float(row["kl"]))
        if not by_step:
            continue
        steps = sorted(by_step)
        pene, kl = [], []
        for t in steps:
            last.update(by_step[t])
            vals = np.array(list(last.values()))
            pene.append(vals[:, 0].mean() * 1000)
            kl.append(vals[:, 1].mean())
        axes[0].plot(steps, pene, label=s.label)
        axes[1].plot(steps, kl, label=s.label)
    axes[0].set(xlabel="step", ylabel="mean L_pene (mm)", title="penetration term")
    axes[1].set(xlabel="step", ylabel="mean L_KL", title="KL term")
    for ax in axes:
        ax.set_xscale("symlog", linthresh=10)
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(out / "trajectories.png", dpi=110)
    plt.close(fig)
