"""`graspeval compare` refuses to mix full, hand-only and joints-only runs unless --allow-mismatch."""

from __future__ import annotations

from typer.testing import CliRunner

from graspeval.cli import app
from graspeval.report.metrics_json import write_metrics
from graspeval.runner.store import StoredResult

runner = CliRunner()


def _run(path, kind):
    protocol = {"pd_mode": "default", "hand_model": "mano-right", "simulation": None,
                "simulation_status": "disabled (--no-sim)", "accuracy": {"fscore_alignment": "procrustes"}}
    if kind is not None:
        protocol |= {"evaluation": kind, "preset": "freihand" if kind == "hand-only" else "default"}
    results = [StoredResult(f"s{i}", i, "ok", {"mpjpe_m": 0.01 * (i + 1), "pa_joint_errors_m": [0.001] * 21}, None)
               for i in range(3)]
    path.mkdir(parents=True)
    write_metrics(path, results, {f"s{i}": "" for i in range(3)}, protocol, [])
    return path


def test_kinds_are_not_mixed_unless_asked(tmp_path):
    full, old, hand = _run(tmp_path / "full", "full"), _run(tmp_path / "old", None), _run(tmp_path / "hand", "hand-only")
    r = runner.invoke(app, ["compare", str(full), str(hand), "--out", str(tmp_path / "c1")])
    assert r.exit_code == 2 and "hand: a hand-only evaluation, full a full one" in r.output
    # a run from before the kinds existed is a full one; the preset alone never makes runs incomparable
    r = runner.invoke(app, ["compare", str(old), str(full), "--out", str(tmp_path / "c2")])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["compare", str(full), str(hand), "--out", str(tmp_path / "c3"), "--allow-mismatch"])
    assert r.exit_code == 0, r.output
