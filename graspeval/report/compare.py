"""`graspeval compare`: metric table against a baseline, paired bootstrap differences and the regression gate."""

from __future__ import annotations

import json
import re
from dataclasses import asdict, dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from graspeval.physics.jitter import jitter_comparison
from graspeval.physics.provenance import provenance_of
from graspeval.report.bootstrap import paired_bootstrap_ci
from graspeval.report.rundir import METRIC_BY_KEY, METRICS, RunData

__all__ = [
    "GATE_RULES",
    "sim_noise_of",
    "paired_sim_noise",
    "with_sim_noise",
    "gate_line",
    "paired_differences",
    "COMPARE_SCHEMA",
    "CompareConfig",
    "Gate",
    "GateError",
    "RunMismatchError",
    "ZERO_TOL",
    "compare_runs",
    "evaluate_gates",
    "find_mismatches",
    "parse_gate",
    "unique_names",
]

COMPARE_SCHEMA = "graspeval.compare/1"
# Protocol entries that describe the input rather than how numbers are computed (a MANO and an
# open-hand method are comparable), and free text that says what the other entries already say.
# --sd-replicates K changes only how much simulation noise sd_cm carries (its mean over K + 1 runs estimates
# the same expected SD as a single run), so runs with different K compare; the gate accounts for their noise.
PROTOCOL_IGNORED = ("hand_model", "closed_hand", "simulation_status", "accuracy.joints", "contact_iou", "preset",
                    "evaluation", "simulation.jitter")
ERR_GATE_SYNTAX = ("--fail-on {text!r}: expected METRIC:+X (absolute, in the metric's report unit) or "
                   "METRIC:+X% (relative to the baseline), e.g. sd_cm:+5% or pd_mm:+0.5")
ERR_GATE_METRIC = "--fail-on {text!r}: unknown metric {metric!r}; known: {known}"
ERR_GATE_MISSING = "--fail-on {rule}: cannot check run {run!r}: {which} has no {metric} ({why})"
ERR_MISMATCH = ("runs are not comparable (pass --allow-mismatch to compare them anyway):\n  {problems}")
ERR_PENETRATION_MODE = ("{run}: penetration mode {kind}_mode {value} but {base} has {base_value} (a published "
                        "mode reproduces published code, artefacts included: its numbers are not the default's)")
PENETRATION_MODE_KEYS = ("pd_mode", "siv_mode")  # checked first, with their own message
_DEFAULT_MODES = {"pd_mode": "default", "siv_mode": "solid"}  # runs written before the keys existed
_GATE_RE = re.compile(r"^\s*([a-z0-9_]+)\s*:\s*\+?\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*(%?)\s*$")
_EDGE_REL_TOL = 1e-9  # a change equal to the limit up to float rounding passes the gate
# interval: fail only when the whole paired 95 % interval of the worsening lies beyond the limit (its near end
# does); mean: when the mean worsening does (the rule before intervals, noise and all)
GATE_RULES = ("interval", "mean")
ERR_GATE_RULE = "--gate: expected one of {rules}, got {rule!r}"
# Below this (report units) a baseline is float noise (aligned errors of a perfect run are ~1e-10 cm):
# no relative difference is given, and intervals within it of 0 do not count as a change.
ZERO_TOL = 1e-6


class RunMismatchError(ValueError):
    """Runs evaluated on different sample sets, ground truth or protocols."""


class GateError(ValueError):
    """A --fail-on rule that cannot be parsed or checked."""


@dataclass(frozen=True)
class Gate:
    """A regression rule: fail when a run is worse than the baseline by more than ``threshold``.

    metric: a metrics.json key (``METRICS``). threshold: >= 0, in the metric's report unit, or in
    percent of the baseline's value when ``relative``. "Worse" follows ``MetricSpec.better``:
    larger for errors (mpjpe_cm, pd_mm, siv_cm3, sd_cm, ...), smaller for scores (f5, f15, auc,
    contact_iou, contact_ratio, sd_engine_agreement).
    """

    metric: str
    threshold: float
    relative: bool
    rule: str

    def limit(self, baseline: float) -> float:
        """The largest allowed worsening, in the metric's unit."""
        return self.threshold / 100.0 * abs(baseline) if self.relative else self.threshold


def parse_gate(text: str) -> Gate:
    """``"sd_cm:+5%"`` -> relative gate; ``"pd_mm:+0.5"`` -> absolute gate. Raises GateError."""
    m = _GATE_RE.match(text)
    if m is None:
        raise GateError(ERR_GATE_SYNTAX.format(text=text))
    metric, number, percent = m.groups()
    if metric not in METRIC_BY_KEY:
        raise GateError(ERR_GATE_METRIC.format(text=text, metric=metric, known=", ".join(METRIC_BY_KEY)))
    return Gate(metric, float(number), percent == "%", f"{metric}:+{number}{percent}")


@dataclass(frozen=True)
class CompareConfig:
    """Options of a comparison. baseline: index into the runs. n_boot, seed, level: the bootstrap's."""

    baseline: int = 0
    gates: tuple[Gate, ...] = ()
    gate_rule: str = "interval"  # GATE_RULES
    allow_mismatch: bool = False
    seed: int = 0
    n_boot: int = 1000
    level: float = 0.95
    names: tuple[str, ...] = field(default=())  # display names; default: unique folder names


def _flat(value: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(value, Mapping):
        out: dict[str, Any] = {}
        for k, v in value.items():
            out |= _flat(v, f"{prefix}.{k}" if prefix else str(k))
        return out
    return {prefix: value}


def _protocol_view(run: RunData) -> dict[str, Any]:
    flat = _flat(run.metrics.get("protocol") or {})
    return {k: v for k, v in flat.items() if not any(k == p or k.startswith(p + ".") for p in PROTOCOL_IGNORED)}


def _ids(run: RunData) -> set[str]:
    return {r["sample_id"] for r in run.rows}


def _few(ids: set[str]) -> str:
    shown = sorted(ids)[:5]
    return ", ".join(shown) + (f" and {len(ids) - 5} more" if len(ids) > 5 else "")


def _evaluation_kind(run: RunData) -> str:
    """``full``, ``hand-only`` or ``joints-only``; runs from before these kinds existed are full."""
    return str((run.metrics.get("protocol") or {}).get("evaluation") or "full")


def find_mismatches(runs: Sequence[RunData], names: Sequence[str], baseline: int = 0) -> list[str]:
    """One line per difference from the baseline in sample set, ground-truth file or protocol."""
    base, problems = runs[baseline], []
    base_ids, base_proto = _ids(base), _protocol_view(base)
    base_gt = ((base.sources or {}).get("gt") or {}).get("sha256")
    for i, run in enumerate(runs):
        if i == baseline:
            continue
        ids = _ids(run)
        if ids != base_ids:
            problems.append(f"{names[i]}: evaluated on other samples than {names[baseline]} "
                            f"({len(ids)} vs {len(base_ids)}; only in {names[i]}: {_few(ids - base_ids) or 'none'}; "
                            f"only in {names[baseline]}: {_few(base_ids - ids) or 'none'})")
        gt = ((run.sources or {}).get("gt") or {}).get("sha256")
        if base_gt and gt and gt != base_gt:
            problems.append(f"{names[i]}: evaluated against a different ground-truth file than {names[baseline]}")
        kind, base_kind = _evaluation_kind(run), _evaluation_kind(base)
        if kind != base_kind:
            problems.append(f"{names[i]}: a {kind} evaluation, {names[baseline]} a {base_kind} one "
                            "(hand-only and joints-only runs lack the metrics that need an object or vertices)")
        proto = _protocol_view(run)
        for key in PENETRATION_MODE_KEYS:
            value, base_value = proto.get(key, _DEFAULT_MODES[key]), base_proto.get(key, _DEFAULT_MODES[key])
            if value != base_value:
                problems.append(ERR_PENETRATION_MODE.format(run=names[i], kind=key[:-5], value=json.dumps(value),
                                                            base=names[baseline], base_value=json.dumps(base_value)))
        for key in sorted(set(proto) | set(base_proto)):
            if key in PENETRATION_MODE_KEYS:
                continue
            if proto.get(key) != base_proto.get(key):
                problems.append(f"{names[i]}: protocol {key} = {json.dumps(proto.get(key))}, "
                                f"{names[baseline]} has {json.dumps(base_proto.get(key))}")
    return problems


def unique_names(runs: Sequence[RunData]) -> tuple[str, ...]:
    """Folder names, with parent folders prefixed until they are unique."""
    depth = 1
    while True:
        names = tuple("/".join(r.path.resolve().parts[-depth:]) for r in runs)
        if len(set(names)) == len(names) or depth > 8:
            return names
        depth += 1


def paired_differences(base: RunData, run: RunData, config: CompareConfig = CompareConfig()) -> dict[str, Any]:
    """Per metric with per-sample values: the paired bootstrap interval of run - base (samples matched on
    sample_id, the baseline's row order), as compare.json's "paired" holds it."""
    out = {}
    for spec in METRICS:
        if spec.sample_key is None:
            continue
        a, b = base.values(spec.sample_key), run.values(spec.sample_key)
        common = [sid for sid in a if sid in b]  # the baseline's row order: the resamples depend on it
        if not common:
            continue
        diffs = np.array([b[s] - a[s] for s in common])
        out[spec.key] = paired_bootstrap_ci(diffs, config.n_boot, config.seed, config.level).to_json()
    return out


def _differences(base: RunData, run: RunData) -> dict[str, Any]:
    out = {}
    for spec in METRICS:
        a, b = base.metrics.get(spec.key), run.metrics.get(spec.key)
        diff = None if a is None or b is None else b - a
        rel = None if diff is None or abs(a) < ZERO_TOL else diff / abs(a)
        worse = None if diff is None else (diff > 0 if spec.better == "lower" else diff < 0)
        out[spec.key] = {"baseline": a, "value": b, "diff": diff, "rel": rel, "worse": worse}
    return out


def paired_sim_noise(result: Mapping[str, Any], metric: str, name: str) -> tuple[float, list[str]]:
    """The simulation-noise half-width (95 %) to add to the paired interval of ``metric`` for run ``name``.

    For sd_cm: sqrt(a^2 + b^2) of the baseline's and the run's ``sd_noise_cm`` (replicated runs); a run
    without replicates contributes nothing, and is named in the returned list. Other metrics: 0.
    """
    if metric != "sd_cm":
        return 0.0, []
    noise = result.get("sd_noise", {})
    values = {"baseline " + result["baseline"]: noise.get(result["baseline"]), "run " + name: noise.get(name)}
    known = [float(v) for v in values.values() if v is not None]
    return float(np.sqrt(sum(v * v for v in known))), [which for which, v in values.items() if v is None]


def with_sim_noise(ci: Mapping[str, Any], noise: float) -> dict[str, Any]:
    """A paired interval (``mean``, ``low``, ``high``) with each side widened in quadrature by ``noise``, a 95 %
    simulation-noise half-width in the same unit (sd_noise_cm of the two runs, combined: ``sim_noise``)."""
    mean, low, high = ci["mean"], ci["low"], ci["high"]
    return {**ci, "low": mean - float(np.hypot(mean - low, noise)), "high": mean + float(np.hypot(high - mean, noise))}


def sim_noise_of(runs: Sequence[RunData]) -> float | None:
    """sqrt(sum of the runs' sd_noise_cm^2), or None when a run has no replicates (its noise is not measured)."""
    halves = [r.metrics.get("sd_noise_cm") for r in runs]
    return None if any(h is None for h in halves) else float(np.sqrt(sum(h * h for h in halves)))


def _worsening_interval(result: Mapping[str, Any], gate: Gate, name: str, better: str) -> dict[str, Any] | None:
    """The paired 95 % interval of the worsening (positive = worse), widened in quadrature by the simulation's
    noise for SD, or None when the metric has no per-sample values (then the gate judges the mean)."""
    ci = result["paired"].get(name, {}).get(gate.metric)
    if ci is None:
        return None
    noise, unknown = paired_sim_noise(result, gate.metric, name)
    wide = with_sim_noise(ci, noise)
    mean, low, high = wide["mean"], wide["low"], wide["high"]
    if better == "higher":
        mean, low, high = -mean, -high, -low
    return {"mean": mean, "low": low, "high": high, "sim_noise": noise, "sim_noise_unknown": unknown}


def evaluate_gates(result: Mapping[str, Any], gates: Sequence[Gate], rule: str = "interval") -> list[dict[str, Any]]:
    """One entry per (gate, non-baseline run): baseline, value, worsening and its interval, limit, failed.

    ``rule`` "interval" (default): a run fails only when the whole paired 95 % interval of its worsening
    (signed so that positive is worse; the sampling interval of compare's paired bootstrap, for SD widened
    in quadrature by both runs' simulation noise, ``sd_noise_cm``) lies beyond the limit, i.e. its near end
    does; a metric without per-sample values (AUC, engine agreement) is judged on its mean. ``rule`` "mean":
    fails when the mean worsening exceeds the limit. A change equal to the limit up to float rounding
    passes. Raises GateError when a value is missing.
    """
    if rule not in GATE_RULES:
        raise GateError(ERR_GATE_RULE.format(rules=", ".join(GATE_RULES), rule=rule))
    checks = []
    for gate in gates:
        spec = METRIC_BY_KEY[gate.metric]
        for name, diffs in result["differences"].items():
            d = diffs[gate.metric]
            for which, value in (("the baseline", d["baseline"]), ("it", d["value"])):
                if value is None:
                    raise GateError(ERR_GATE_MISSING.format(rule=gate.rule, run=name, which=which, metric=gate.metric,
                                                            why="not simulated or failed" if "sd" in gate.metric
                                                            else "no ground truth or not computed"))
            worsening = d["diff"] if spec.better == "lower" else -d["diff"]
            limit = gate.limit(d["baseline"])
            tol = _EDGE_REL_TOL * max(1.0, abs(d["baseline"]), abs(d["value"]))
            interval = _worsening_interval(result, gate, name, spec.better) if rule == "interval" else None
            judged = worsening if interval is None else interval["low"]
            checks.append({"rule": gate.rule, "run": name, "metric": gate.metric, "better": spec.better,
                           "baseline": d["baseline"], "value": d["value"], "worsening": worsening,
                           "interval": None if interval is None else [interval["low"], interval["high"]],
                           "sim_noise": None if interval is None else interval["sim_noise"],
                           "sim_noise_unknown": [] if interval is None else interval["sim_noise_unknown"],
                           "judged_on": "mean" if interval is None else "interval",
                           "limit": limit, "failed": bool(judged > limit + tol)})
    return checks


def gate_line(check: Mapping[str, Any]) -> str:
    """One line per gate check, as `graspeval compare` prints it: ``FAIL rule: run r: metric v vs baseline b ...``."""
    unit = METRIC_BY_KEY[check["metric"]].unit
    unit = f" {unit}" if unit else ""
    verdict = "FAIL" if check["failed"] else "pass"
    interval = check.get("interval")
    if interval is None:
        how = f", judged on the mean (limit {check['limit']:.4g}{unit})"
    else:
        noise = f", simulation noise +-{check['sim_noise']:.3g}{unit} included" if check.get("sim_noise") else ""
        unknown = (f", simulation noise unknown for {' and '.join(check['sim_noise_unknown'])} (no replicates)"
                   if check.get("sim_noise_unknown") else "")
        how = (f", 95 % interval [{interval[0]:+.4g}, {interval[1]:+.4g}]{unit}{noise}{unknown}; fails when its near "
               f"end exceeds the limit {check['limit']:.4g}{unit}")
    return (f"{verdict} {check['rule']}: run {check['run']}: {check['metric']} {check['value']:.4g}{unit} vs baseline "
            f"{check['baseline']:.4g}{unit}, worse by {check['worsening']:+.4g}{unit}{how}")


def compare_runs(runs: Sequence[RunData], config: CompareConfig = CompareConfig()) -> dict[str, Any]:
    """The comparison document (compare.json): runs, differences to the baseline, paired bootstrap
    intervals (run minus baseline, per sample matched on sample_id, report units), gates.

    Raises RunMismatchError unless the runs share samples, ground truth and protocol (or
    ``config.allow_mismatch``); GateError when a gate's metric is missing.
    """
    if len(runs) < 2:
        raise ValueError(f"runs: expected at least 2 run folders, got {len(runs)}")
    if not 0 <= config.baseline < len(runs):
        raise ValueError(f"baseline: expected an index in [0, {len(runs)}), got {config.baseline}")
    names = config.names or unique_names(runs)
    mismatches = find_mismatches(runs, names, config.baseline)
    if mismatches and not config.allow_mismatch:
        raise RunMismatchError(ERR_MISMATCH.format(problems="\n  ".join(mismatches)))
    base = runs[config.baseline]
    others = [i for i in range(len(runs)) if i != config.baseline]
    result: dict[str, Any] = {
        "schema": COMPARE_SCHEMA,
        "baseline": names[config.baseline],
        "runs": [{"name": n, "path": str(r.path.resolve()), "n_samples": r.metrics.get("n_samples"),
                  "simulated": r.simulated, "metrics": {s.key: r.metrics.get(s.key) for s in METRICS},
                  "sd_provenance": provenance_of(r.metrics) if r.simulated else None}
                 for n, r in zip(names, runs)],
        "directions": {s.key: s.better for s in METRICS},
        "units": {s.key: s.unit for s in METRICS},
        "bootstrap": {"method": "percentile, paired by sample_id, mean of (run - baseline)",
                      "n_boot": config.n_boot, "seed": config.seed, "level": config.level},
        "mismatches": mismatches,
        "differences": {names[i]: _differences(base, runs[i]) for i in others},
        "paired": {names[i]: paired_differences(base, runs[i], config) for i in others},
    }
    result["sd_jitter"] = {names[i]: jitter_comparison(base.metrics.get("sd_jitter"), runs[i].metrics.get("sd_jitter"),
                                                       result["differences"][names[i]]["sd_cm"]["diff"]) for i in others}
    result["sd_noise"] = {n: r.metrics.get("sd_noise_cm") for n, r in zip(names, runs)}
    result["gate_rule"] = config.gate_rule
    result["gates"] = evaluate_gates(result, config.gates, config.gate_rule)
    result["gates_spec"] = [asdict(g) for g in config.gates]
    return result
