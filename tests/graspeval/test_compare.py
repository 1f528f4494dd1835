"""`graspeval compare`: seeded paired bootstrap, the regression gate at its edges, mismatch refusal, outputs."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from typer.testing import CliRunner

from graspeval.cli import app
from graspeval.report.bootstrap import paired_bootstrap_ci
from graspeval.report.compare import GateError, parse_gate
from graspeval.report.metrics_json import write_metrics
from graspeval.report.plots import pareto_front
from graspeval.runner.store import StoredResult

runner = CliRunner()
PROTOCOL = {"pd_mode": "default", "siv_mode": "solid", "hand_model": "openhand-right", "simulation": None,
            "simulation_status": "disabled (--no-sim)", "accuracy": {"fscore_alignment": "procrustes"}}


def _reference_ci(diffs, n_boot, seed, level):
    """One resample at a time: the obvious version of the vectorised bootstrap."""
    rng = np.random.default_rng(seed)
    means = [diffs[rng.integers(0, len(diffs), size=len(diffs))].mean() for _ in range(n_boot)]
    return np.quantile(means, [(1 - level) / 2, (1 + level) / 2])


def test_bootstrap_matches_the_loop_reference_and_is_seeded():
    diffs = np.random.default_rng(4).normal(0.3, 1.0, 57)
    ci = paired_bootstrap_ci(diffs, n_boot=300, seed=11)
    np.testing.assert_allclose([ci.low, ci.high], _reference_ci(diffs, 300, 11, 0.95), rtol=0, atol=1e-12)
    assert ci.mean == pytest.approx(diffs.mean()) and ci.n == 57 and ci.seed == 11
    assert paired_bootstrap_ci(diffs, n_boot=300, seed=11) == ci
    assert paired_bootstrap_ci(diffs, n_boot=300, seed=12) != ci


def test_bootstrap_interval_contains_the_true_mean_difference():
    rng = np.random.default_rng(0)
    true = 0.7
    a = rng.normal(5.0, 2.0, 400)
    b = a + rng.normal(true, 0.5, 400)  # paired: b - a has mean 0.7
    ci = paired_bootstrap_ci(b - a, n_boot=2000, seed=3)
    assert ci.low < true < ci.high and ci.high - ci.low < 0.2
    # coverage over many synthetic data sets is close to the nominal 95 %
    hits = 0
    for k in range(200):
        d = rng.normal(true, 1.0, 40)
        c = paired_bootstrap_ci(d, n_boot=400, seed=k)
        hits += c.low <= true <= c.high
    assert 0.88 <= hits / 200 <= 0.99


@pytest.mark.parametrize("bad", [np.array([]), np.array([1.0, np.nan]), np.zeros((2, 2))])
def test_bootstrap_rejects_bad_input(bad):
    with pytest.raises(ValueError, match="diffs: expected"):
        paired_bootstrap_ci(bad)


def test_parse_gate():
    g = parse_gate("sd_cm:+5%")
    assert (g.metric, g.threshold, g.relative) == ("sd_cm", 5.0, True) and g.limit(2.0) == pytest.approx(0.1)
    g = parse_gate("pd_mm:+0.5")
    assert (g.metric, g.threshold, g.relative) == ("pd_mm", 0.5, False) and g.limit(100.0) == 0.5
    for text, message in (("sd_cm:-5%", "expected METRIC:\\+X"), ("sd_cm", "expected"), ("nope:+1", "unknown metric")):
        with pytest.raises(GateError, match=message):
            parse_gate(text)


def test_pareto_front():
    front = pareto_front([1.0, 2.0, 3.0, 2.5], [3.0, 1.0, 0.5, 2.0], y_higher_is_better=False)
    assert front.tolist() == [True, True, True, False]


def _run(path, pd_mm, sd_cm=None, f5=None, ids=None, protocol=PROTOCOL):
    """A run folder with known per-sample values (metrics.json and per_sample.csv as evaluate writes them)."""
    ids = ids or [f"s{i}" for i in range(len(pd_mm))]
    results = []
    for i, sid in enumerate(ids):
        m = {"pd_m": pd_mm[i] / 1000, "siv_m3": 0.0, "in_contact": True, "n_inside": 0,
             "sd_cm": None if sd_cm is None else sd_cm[i], "f5": None if f5 is None else f5[i]}
        results.append(StoredResult(sid, i, "ok", m, None))
    path.mkdir(parents=True)
    write_metrics(path, results, dict.fromkeys(ids, "036_wood_block"), protocol, [])
    return path


def _compare(*args):
    return runner.invoke(app, ["compare", *map(str, args)])


@pytest.mark.parametrize("run_sd, code", [([1.05, 3.15], 0), ([1.05, 3.1502], 1), ([0.5, 1.0], 0)])
def test_relative_gate_at_the_edge(tmp_path, run_sd, code):
    base = _run(tmp_path / "base", [1.0, 1.0], sd_cm=[1.0, 3.0])  # SD 2.0 cm
    other = _run(tmp_path / "other", [1.0, 1.0], sd_cm=run_sd)  # 2.1 cm: exactly +5 %
    # the edge of the limit itself, on the mean (--gate mean); the interval rule's edge: test_compare_gates_noise.py
    r = _compare(base, other, "--out", tmp_path / "cmp", "--fail-on", "sd_cm:+5%", "--gate", "mean")
    assert r.exit_code == code, r.output
    if code:
        assert "FAIL sd_cm:+5%: run other" in r.output


@pytest.mark.parametrize("run_pd, code", [([1.5, 1.5], 0), ([1.5, 1.504], 1)])
def test_absolute_gate_at_the_edge(tmp_path, run_pd, code):
    base = _run(tmp_path / "base", [1.0, 1.0])
    other = _run(tmp_path / "other", run_pd)
    r = _compare(base, other, "--out", tmp_path / "cmp", "--fail-on", "pd_mm:+0.5", "--gate", "mean")
    assert r.exit_code == code, r.output


@pytest.mark.parametrize("run_f5, code", [([0.85, 0.85], 0), ([0.84, 0.84], 1), ([1.0, 1.0], 0)])
def test_gate_on_a_score_fails_when_it_drops(tmp_path, run_f5, code):
    base = _run(tmp_path / "base", [1.0, 1.0], f5=[0.9, 0.9])
    other = _run(tmp_path / "other", [1.0, 1.0], f5=run_f5)
    r = _compare(base, other, "--out", tmp_path / "cmp", "--fail-on", "f5:+0.05")
    assert r.exit_code == code, r.output


def test_gate_names_the_failing_run_and_uses_the_baseline_option(tmp_path):
    a = _run(tmp_path / "a", [1.0, 1.0])
    b = _run(tmp_path / "b", [1.2, 1.2])
    c = _run(tmp_path / "c", [3.0, 3.0])
    r = _compare(b, c, "--baseline", a, "--out", tmp_path / "cmp", "--fail-on", "pd_mm:+50%")
    assert r.exit_code == 1
    assert "FAIL pd_mm:+50%: run c" in r.output and "pass pd_mm:+50%: run b" in r.output
    doc = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    assert doc["baseline"] == "a" and set(doc["differences"]) == {"b", "c"}


def test_gate_on_a_missing_metric_is_an_error(tmp_path):
    base = _run(tmp_path / "base", [1.0, 1.0])
    other = _run(tmp_path / "other", [1.0, 1.0])
    r = _compare(base, other, "--out", tmp_path / "cmp", "--fail-on", "sd_cm:+5%")
    assert r.exit_code == 2 and "has no sd_cm" in r.output and "Traceback" not in r.output
    r = _compare(base, other, "--out", tmp_path / "cmp", "--fail-on", "sd_cm:5 percent")
    assert r.exit_code == 2 and "expected METRIC:+X" in r.output


def test_mismatched_runs_are_refused_unless_allowed(tmp_path):
    base = _run(tmp_path / "base", [1.0, 2.0])
    other_ids = _run(tmp_path / "ids", [1.0, 2.0], ids=["s0", "x7"])
    other_protocol = _run(tmp_path / "proto", [1.0, 2.0], protocol={**PROTOCOL, "pd_mode": "cpf"})
    legacy_siv = _run(tmp_path / "legacy", [1.0, 2.0], protocol={**PROTOCOL, "siv_mode": "legacy-surface"})
    no_keys = _run(tmp_path / "old", [1.0, 2.0], protocol={k: v for k, v in PROTOCOL.items() if not k.endswith("_mode")})
    same_but_mano = _run(tmp_path / "mano", [1.0, 2.0], protocol={**PROTOCOL, "hand_model": "mano-right"})
    r = _compare(base, other_ids, "--out", tmp_path / "c1")
    assert r.exit_code == 2 and "other samples" in r.output and "x7" in r.output and "--allow-mismatch" in r.output
    assert not (tmp_path / "c1").exists()
    r = _compare(base, other_protocol, "--out", tmp_path / "c2")
    assert r.exit_code == 2 and "penetration mode pd_mode" in r.output and '"cpf"' in r.output
    assert "protocol pd_mode" not in r.output  # said once, by the penetration-mode check
    r = _compare(base, legacy_siv, "--out", tmp_path / "c5")
    assert r.exit_code == 2 and "penetration mode siv_mode" in r.output and '"legacy-surface"' in r.output
    assert _compare(base, no_keys, "--out", tmp_path / "c6").exit_code == 0  # a run from before the keys: default
    assert _compare(base, same_but_mano, "--out", tmp_path / "c3").exit_code == 0  # the input, not the protocol
    r = _compare(base, other_ids, other_protocol, "--out", tmp_path / "c4", "--allow-mismatch")
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "c4" / "compare.json").read_text())
    assert len(doc["mismatches"]) == 2 and doc["paired"]["ids"]["pd_mm"]["n"] == 1


def test_outputs_and_paired_intervals(tmp_path):
    rng = np.random.default_rng(1)
    pd_a = rng.uniform(0, 5, 30)
    pd_b = pd_a + rng.normal(1.0, 0.3, 30)
    base = _run(tmp_path / "base", list(pd_a), sd_cm=list(pd_a / 2))
    other = _run(tmp_path / "other", list(pd_b), sd_cm=list(pd_a / 2 + 0.1))
    r = _compare(base, other, "--out", tmp_path / "cmp", "--seed", "7", "--n-boot", "500")
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    assert doc["schema"] == "graspeval.compare/1" and doc["bootstrap"]["seed"] == 7
    ci = doc["paired"]["other"]["pd_mm"]
    expected = paired_bootstrap_ci((pd_b - pd_a), n_boot=500, seed=7)
    assert ci["low"] == pytest.approx(expected.low) and ci["high"] == pytest.approx(expected.high)
    assert ci["low"] < 1.0 < ci["high"] and ci["n"] == 30
    assert doc["differences"]["other"]["pd_mm"]["diff"] == pytest.approx((pd_b - pd_a).mean())
    assert doc["directions"]["pd_mm"] == "lower" and doc["directions"]["f5"] == "higher"
    html = (tmp_path / "cmp" / "compare.html").read_text()
    assert 'id="metrics"' in html and 'id="paired"' in html and "<script" not in html
    assert len(re.findall(r'src="data:image/png;base64,', html)) == 1  # the Pareto plot
    md = (tmp_path / "cmp" / "compare.md").read_text()
    assert "(compare_files/pareto.png)" in md and (tmp_path / "cmp" / "compare_files" / "pareto.png").is_file()
    again = tmp_path / "again"
    assert _compare(base, other, "--out", again, "--seed", "7", "--n-boot", "500").exit_code == 0
    again_doc = json.loads((again / "compare.json").read_text())
    assert again_doc["paired"] == doc["paired"]


def test_compare_needs_two_runs_and_run_folders(tmp_path):
    base = _run(tmp_path / "base", [1.0])
    r = _compare(base, "--out", tmp_path / "cmp")
    assert r.exit_code == 2 and "at least 2" in r.output
    r = _compare(base, tmp_path, "--out", tmp_path / "cmp")
    assert r.exit_code == 2 and "not a graspeval run folder" in r.output


def test_each_run_says_which_sd_protocol_and_whether_comparable(tmp_path):
    from graspeval.physics.simulator import SDSimulator

    sims = {"obman": SDSimulator().protocol, "obman-exact": SDSimulator(protocol_name="obman-exact").protocol}
    runs = {name: _run(tmp_path / name, [1.0, 2.0], sd_cm=[0.5, 1.5], protocol=PROTOCOL | {"simulation": sim})
            for name, sim in sims.items()}
    r = _compare(runs["obman"], runs["obman-exact"], "--out", tmp_path / "cmp", "--allow-mismatch")
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    flags = {run["name"]: run["sd_provenance"]["comparable_to_published"] for run in doc["runs"]}
    assert list(flags.values()) == [False, True]
    md = (tmp_path / "cmp" / "compare.md").read_text()
    assert "(SD: protocol obman, not comparable to published SD)" in md
    assert "(SD: protocol obman-exact, comparable to published SD)" in md
    assert "SD comes from protocol obman and is not comparable" in md and "SD comes from protocol obman-exact" in md
