"""Crash isolation: a worker that segfaults loses only its sample, retried once, then recorded as failed."""

from __future__ import annotations

import csv

import pytest
from sd_samples import write_placements

from graspeval.runner.execute import CRASH_ENV, CRASH_ONCE_ENV
from graspeval.sd import SDRunConfig, run_sd

N = 6
CONFIG = SDRunConfig(workers=2, engines=("pybullet",), progress=False)


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    root = tmp_path_factory.mktemp("crash")
    pred = write_placements(root / "pred.npz", N, seed=2)
    run_sd(pred, root / "clean", CONFIG)
    return pred, {r["sample_id"]: r for r in csv.DictReader((root / "clean" / "per_sample.csv").open())}


def _rows(out):
    return {r["sample_id"]: r for r in csv.DictReader((out / "per_sample.csv").open())}


def test_segfaulting_sample_fails_alone(clean, tmp_path, monkeypatch):
    pred, ref = clean
    monkeypatch.setenv(CRASH_ENV, "g0002")
    doc = run_sd(pred, tmp_path / "crash", CONFIG)
    assert doc["n_samples"] == N and doc["n_ok"] == N - 1 and doc["n_sim_failed"] == 1
    assert len(doc["failed"]) == 1 and doc["failed"][0]["sample_id"] == "g0002"
    assert "signal SIGSEGV" in doc["failed"][0]["error"] and "2 times" in doc["failed"][0]["error"]
    rows = _rows(tmp_path / "crash")
    assert rows["g0002"]["status"] == "failed" and rows["g0002"]["sd_cm"] == ""
    assert {k: v for k, v in rows.items() if k != "g0002"} == {k: v for k, v in ref.items() if k != "g0002"}


def test_a_crash_once_is_retried_and_succeeds(clean, tmp_path, monkeypatch):
    pred, ref = clean
    monkeypatch.setenv(CRASH_ENV, "g0004")
    monkeypatch.setenv(CRASH_ONCE_ENV, str(tmp_path))
    doc = run_sd(pred, tmp_path / "run", CONFIG)
    assert (tmp_path / "crashed-g0004").is_file()  # it did crash
    assert doc["failed"] == [] and doc["n_sim_failed"] == 0
    assert _rows(tmp_path / "run") == ref
