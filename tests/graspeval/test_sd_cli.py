"""End-to-end tests of `graspeval sd`: metrics, per-sample columns, protocol record, failures, workers."""

from __future__ import annotations

import csv
import dataclasses
import json

import pytest
from sd_samples import write_placements
from typer.testing import CliRunner

from graspeval.cli import app
from graspeval.physics.config import SimConfig
from graspeval.physics.simulator import SCREENING_NOTE
from graspeval.sd import SDRunConfig, parse_engines, run_sd

runner = CliRunner()
N = 6


@pytest.fixture(scope="module")
def pred(tmp_path_factory):
    return write_placements(tmp_path_factory.mktemp("sd") / "pred.npz", N, seed=0)


def _sd(*args):
    return runner.invoke(app, ["sd", *map(str, args), "--no-progress"])


def _rows(out):
    return list(csv.DictReader((out / "per_sample.csv").open()))


def test_sd_writes_both_engines_and_the_protocol(pred, tmp_path):
    r = _sd(pred, "--out", tmp_path)
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert doc["n_samples"] == N and doc["n_sim_failed"] == 0 and doc["pd_mm"] is None
    for key in ("sd_cm", "sd_std_cm", "sd_mujoco_cm", "sd_engine_agreement"):
        assert doc[key] is not None, key
    assert 0.0 <= doc["sd_cm"] <= 10.8 and 0.0 <= doc["sd_engine_agreement"] <= 1.0
    sim = doc["protocol"]["simulation"]
    assert set(SimConfig().to_dict()) <= set(sim) and sim["engines"] == ["pybullet", "mujoco"]
    assert sim["name"] == "obman" and sim["mode"] == "protocol" and sim["n_steps"] == 35
    assert sim["hand_parts"] == "dominant skinning weight"
    assert sim["mujoco"] == SimConfig().mujoco.to_dict() and "mujoco_calibration" in sim
    prov = doc["sd_provenance"]  # every SD says its protocol and whether published SD compares with it
    assert prov["protocol"] == "obman" and prov["comparable_to_published"] is False
    assert not any(v["comparable_to_published"] for v in prov["keys"].values())
    report = (tmp_path / "report.md").read_text()
    assert prov["statement"] in report and "SD (pybullet) [obman; not comparable to published]" in report
    assert "SD (MuJoCo) [cross-check; not comparable to published]" in report
    cross = doc["sd_crosscheck"]
    assert cross["pairs"]["protocol_vs_mujoco"]["n"] == N
    assert cross["pairs"]["protocol_vs_mujoco"]["agreement_rate"] == doc["sd_engine_agreement"]
    rows = _rows(tmp_path)
    assert [r["sample_id"] for r in rows] == [f"g{i:04d}" for i in range(N)]
    for row in rows:
        assert row["sim_error"] == "" and row["status"] == "ok"
        assert all(float(row[k]) >= 0 for k in ("sd_cm", "sd_mujoco_cm", "sd_convex_hand_cm"))


def test_one_and_two_workers_are_bit_identical(pred, tmp_path):
    one = run_sd(pred, tmp_path / "one", SDRunConfig(workers=1, progress=False))
    two = run_sd(pred, tmp_path / "two", SDRunConfig(workers=2, progress=False))
    assert (tmp_path / "one" / "per_sample.csv").read_text() == (tmp_path / "two" / "per_sample.csv").read_text()
    assert {k: v for k, v in one.items() if k != "versions"} == {k: v for k, v in two.items() if k != "versions"}


def test_convex_screening_mode_says_so(pred, tmp_path):
    r = _sd(pred, "--out", tmp_path, "--hand-geometry", "convex", "--engines", "pybullet")
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "metrics.json").read_text())
    sim = doc["protocol"]["simulation"]
    assert sim["mode"] == SCREENING_NOTE and sim["hand_geometry"] == "convex" and "screening" in sim["mode"]
    assert doc["sd_mujoco_cm"] is None and doc["sd_cm"] is not None
    assert all(r["sd_cm"] == r["sd_convex_hand_cm"] for r in _rows(tmp_path))
    # The run's report opens with the screening note, before the headline numbers.
    report = (tmp_path / "report.md").read_text()
    assert "screening" in report.lower() and report.lower().index("screening") < report.index("Headline")
    assert (tmp_path / "report.html").is_file() and (tmp_path / "sources.json").is_file()


def test_failures_are_recorded_counted_and_substituted_only_when_asked(pred, tmp_path):
    tight = dataclasses.replace(SimConfig(), launch_bound=0.02)  # anything moving > 2 cm "launched away"
    plain = run_sd(pred, tmp_path / "a", SDRunConfig(sim=tight, engines=("pybullet",), progress=False))
    rows = _rows(tmp_path / "a")
    failed = [r for r in rows if r["sim_error"]]
    assert failed and plain["n_sim_failed"] == len(failed) and plain["n_samples"] == N
    assert all(r["sim_error"].startswith("pybullet: LaunchedAwayError: object launched away") for r in failed)
    assert all(r["sd_cm"] == "" and r["status"] == "ok" for r in failed)
    subst = run_sd(pred, tmp_path / "b", SDRunConfig(sim=tight, engines=("pybullet",), failure_value_m=0.10,
                                                      progress=False))
    assert subst["n_sim_failed"] == len(failed) and subst["protocol"]["simulation"]["failure_value_m"] == 0.10
    rows_b = _rows(tmp_path / "b")
    assert all(float(r["sd_cm"]) == pytest.approx(10.0) for r in rows_b if r["sim_error"])
    values = [float(r["sd_cm"]) for r in rows_b]
    assert subst["sd_cm"] == pytest.approx(sum(values) / N)


def test_bad_options_exit_2_without_traceback(pred, tmp_path):
    for args in (["--engines", "pybullet,bullet"], ["--protocol", "nope"], ["--hand-geometry", "round"]):
        r = _sd(pred, "--out", tmp_path / "x", *args)
        assert r.exit_code == 2 and "Traceback" not in r.output, (args, r.output)
    assert parse_engines("mujoco, pybullet,mujoco") == ("mujoco", "pybullet")
