"""`--sd-jitter K`: SD re-run under sub-millimetre translations of the whole scene; statistics and reports."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from sd_samples import write_placements
from typer.testing import CliRunner

from graspeval.cli import app
from graspeval.physics.jitter import (
    jitter_comparison,
    jitter_offsets,
    run_jitter_summary,
    sample_jitter,
    translate_scene,
)

runner = CliRunner()


def test_offsets_come_from_the_seed_and_stay_sub_millimetre():
    a, b = jitter_offsets(5, seed=3), jitter_offsets(5, seed=3)
    assert a.shape == (5, 3) and np.array_equal(a, b) and not np.array_equal(a, jitter_offsets(5, seed=4))
    assert np.abs(a).max() <= 0.0005 and len(np.unique(a)) == 15
    assert jitter_offsets(0, seed=0).shape == (0, 3)
    with pytest.raises(ValueError, match="sub-millimetre"):
        jitter_offsets(2, seed=0, max_offset_m=0.002)
    with pytest.raises(ValueError, match="K >= 0"):
        jitter_offsets(-1, seed=0)


def test_translate_scene_moves_hand_and_object_together():
    pose = np.eye(4)
    pose[:3, 3] = [0.1, 0.2, 0.5]
    hv, moved = translate_scene(np.zeros((4, 3)), pose, [1e-4, 0.0, -2e-4])
    assert np.allclose(hv, [1e-4, 0.0, -2e-4]) and np.allclose(moved[:3, 3], [0.1001, 0.2, 0.4998])
    assert pose[0, 3] == 0.1  # the input is not changed


def test_sample_statistics():
    out = sample_jitter(1.5, [2.5, None, 1.0], threshold_cm=2.0)
    assert out["sd_jitter_cm"] == [2.5, None, 1.0]  # the failed re-run is kept as None ...
    assert out["sd_jitter_range_cm"] == pytest.approx(1.5)  # ... and left out of the statistics
    assert out["sd_jitter_std_cm"] == pytest.approx(np.std([1.5, 2.5, 1.0], ddof=1))
    assert out["sd_verdict_flips"] is True
    assert sample_jitter(0.5, [0.7, 1.9], 2.0)["sd_verdict_flips"] is False
    assert sample_jitter(0.5, [None], 2.0)["sd_jitter_std_cm"] is None


def test_run_summary_and_comparison():
    rows = [{"sd_cm": 1.0, **sample_jitter(1.0, [1.0, 1.0], 2.0)},
            {"sd_cm": 3.0, **sample_jitter(3.0, [1.0, 5.0], 2.0)},
            {"sd_cm": None, "sim_error": "pybullet: failed"}]
    doc = run_jitter_summary(rows, 2, 0.0005)
    assert doc["n"] == 2 and doc["n_flips"] == 1 and doc["flip_rate"] == 0.5
    assert doc["mean_sd_noise_cm"] == pytest.approx(np.sqrt(0.0 + 4.0) / 2)  # s = 0 and 2 cm
    assert doc["mean_sd_ci95_cm"] == pytest.approx([2.0 - 1.96 * 1.0, 2.0 + 1.96 * 1.0], abs=1e-3)
    assert doc["replicate_mean_sd_cm"] == [2.0, 1.0, 3.0]
    assert run_jitter_summary(rows, 0, 0.0005) is None
    near = jitter_comparison(doc, doc, 1.5)
    assert near["noise_cm"] == pytest.approx(np.sqrt(2.0)) and near["within_noise"] is True
    assert jitter_comparison(doc, doc, 3.0)["within_noise"] is False
    assert jitter_comparison(doc, None, 1.0) is None


def test_rerun_of_a_translated_scene_is_the_simulation_of_that_scene():
    """The slow reference: each stored jitter value equals a direct simulation of the translated scene."""
    from sd_samples import placements

    from graspeval.assets.hands import load_topology
    from graspeval.assets.objects import ObjectLibrary
    from graspeval.physics.simulator import make_simulator

    ids, verts, poses, objs = placements(1, seed=2)
    faces = load_topology("openhand-right").faces
    model = ObjectLibrary().get(str(objs[0]))
    plain = make_simulator("openhand-right", engines=("pybullet",))
    jittered = make_simulator("openhand-right", engines=("pybullet",), jitter=2, seed=7)
    out = jittered(verts[0], faces, model, poses[0])
    assert out["sd_cm"] == plain(verts[0], faces, model, poses[0])["sd_cm"]  # the protocol value is unchanged
    for value, offset in zip(out["sd_jitter_cm"], jitter_offsets(2, seed=7)):
        hv, pose = translate_scene(verts[0], poses[0], offset)
        assert value == plain(hv, faces, model, pose)["sd_cm"]
    # far from the hand the object falls freely: translation changes nothing but float rounding
    far = verts[0] + [0.0, -1.0, 0.0]
    free = jittered(far, faces, model, poses[0])
    assert free["sd_jitter_range_cm"] < 1e-9 and free["sd_verdict_flips"] is False


def test_sd_command_with_jitter_reports_and_compares(tmp_path):
    pred = write_placements(tmp_path / "pred.npz", 3, seed=0)
    base = ["sd", str(pred), "--engines", "pybullet", "--no-progress"]
    for name, extra in (("plain", []), ("jitter", ["--sd-jitter", "2", "--seed", "5"])):
        result = runner.invoke(app, [*base, "--out", str(tmp_path / name), *extra])
        assert result.exit_code == 0, result.output
    plain = list(csv.DictReader((tmp_path / "plain" / "per_sample.csv").open()))
    rows = list(csv.DictReader((tmp_path / "jitter" / "per_sample.csv").open()))
    assert [r["sd_cm"] for r in rows] == [r["sd_cm"] for r in plain]
    assert all(r["sd_jitter_std_cm"] != "" and r["sd_verdict_flips"] in ("True", "False") for r in rows)
    assert all(r["sd_jitter_std_cm"] == "" for r in plain)
    doc = json.loads((tmp_path / "jitter" / "metrics.json").read_text())
    assert doc["sd_jitter"]["k"] == 2 and doc["sd_jitter"]["n"] == 3
    assert doc["protocol"]["simulation"]["jitter"]["seed"] == 5
    assert json.loads((tmp_path / "plain" / "metrics.json").read_text())["sd_jitter"] is None
    assert "SD noise under sub-millimetre translation" in (tmp_path / "jitter" / "report.md").read_text()
    # a run with jitter compares with one without (the protocol value is the same) and with itself
    result = runner.invoke(app, ["compare", str(tmp_path / "plain"), str(tmp_path / "jitter"), "--out",
                                 str(tmp_path / "cmp")])
    assert result.exit_code == 0, result.output
    assert json.loads((tmp_path / "cmp" / "compare.json").read_text())["sd_jitter"] == {"jitter": None}
    result = runner.invoke(app, ["compare", str(tmp_path / "jitter"), str(tmp_path / "jitter"), "--out",
                                 str(tmp_path / "self")])
    assert result.exit_code == 0, result.output
    verdict = next(iter(json.loads((tmp_path / "self" / "compare.json").read_text())["sd_jitter"].values()))
    assert verdict["diff_cm"] == 0.0 and verdict["within_noise"] is True
    assert "within the simulation's noise" in (tmp_path / "self" / "compare.md").read_text()
    result = runner.invoke(app, ["sd", str(pred), "--out", str(tmp_path / "bad"), "--sd-jitter", "2",
                                 "--engines", "mujoco", "--no-progress"])
    assert result.exit_code == 2 and "--sd-jitter" in result.output and "Traceback" not in result.output


def test_evaluate_takes_the_same_option(tmp_path):
    pred = write_placements(tmp_path / "pred.npz", 2, seed=3)
    result = runner.invoke(app, ["evaluate", str(pred), "--out", str(tmp_path / "run"), "--sd-jitter", "1",
                                 "--seed", "2", "--no-progress"])
    assert result.exit_code == 0, result.output
    doc = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert doc["sd_jitter"]["k"] == 1 and doc["sd_jitter"]["n"] == 2
    assert doc["protocol"]["simulation"]["jitter"]["offsets_m"] == jitter_offsets(1, seed=2).tolist()
