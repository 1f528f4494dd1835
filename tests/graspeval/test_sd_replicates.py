"""`--sd-replicates K` (formerly --sd-jitter): SD re-run under sub-millimetre translations of the whole scene,
its replicated mean, noise and verdict probability; K = 0 is the protocol's single run bit for bit."""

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
    noise_half_width,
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
    assert out["sd_cm"] == pytest.approx(5.0 / 3) and out["sd_single_cm"] == 1.5  # the mean of the runs that ran
    assert out["sd_stable_prob"] == pytest.approx(2 / 3) and out["sd_verdict_flips"] is True
    assert sample_jitter(0.5, [0.7, 1.9], 2.0)["sd_verdict_flips"] is False
    alone = sample_jitter(0.5, [None], 2.0)
    assert alone["sd_jitter_std_cm"] is None and alone["sd_cm"] == 0.5 and alone["sd_stable_prob"] == 1.0


def test_noise_half_width_is_the_replicated_means_standard_error():
    stds = np.array([0.0, 2.0, 1.0, 1.0])
    assert noise_half_width(stds, 0) == pytest.approx(1.959963984540054 * np.sqrt(6.0) / 4)
    assert noise_half_width(stds, 3) == pytest.approx(noise_half_width(stds, 0) / 2)  # K + 1 = 4 runs each
    rng = np.random.default_rng(0)  # the slow reference: the spread of many simulated set means
    true, s, k = rng.uniform(0, 3, 50), rng.uniform(0, 1, 50), 4
    means = [(true[:, None] + s[:, None] * rng.normal(size=(50, k + 1))).mean(axis=1).mean() for _ in range(4000)]
    assert 1.96 * np.std(means) == pytest.approx(noise_half_width(s, k), rel=0.05)


def test_run_summary_and_comparison():
    rows = [sample_jitter(1.0, [1.0, 1.0], 2.0), sample_jitter(3.0, [1.0, 5.0], 2.0),
            {"sd_cm": None, "sim_error": "pybullet: failed"}]
    doc = run_jitter_summary(rows, 2, 0.0005)
    assert doc["n"] == 2 and doc["n_flips"] == 1 and doc["flip_rate"] == 0.5
    assert doc["mean_sd_cm"] == pytest.approx(2.0)  # replicated means 1 and 3
    assert doc["mean_sd_noise_cm"] == pytest.approx(np.sqrt(0.0 + 4.0) / 2)  # s = 0 and 2 cm, single runs
    assert doc["sd_noise_cm"] == pytest.approx(1.959963984540054 * np.sqrt(4.0 / 3) / 2)  # means of 3 runs
    assert doc["mean_sd_ci95_cm"] == pytest.approx([2.0 - doc["sd_noise_cm"], 2.0 + doc["sd_noise_cm"]])
    assert doc["replicate_mean_sd_cm"] == [2.0, 1.0, 3.0]  # the unperturbed runs first
    assert run_jitter_summary(rows, 0, 0.0005) is None
    near = jitter_comparison(doc, doc, 1.5)
    assert near["limit_cm"] == pytest.approx(np.sqrt(2.0) * doc["sd_noise_cm"]) and near["within_noise"] is True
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
    single = plain(verts[0], faces, model, poses[0])["sd_cm"]
    assert out["sd_single_cm"] == single  # the unperturbed run is the protocol's, bit for bit
    values = [single]
    for value, offset in zip(out["sd_jitter_cm"], jitter_offsets(2, seed=7)):
        hv, pose = translate_scene(verts[0], poses[0], offset)
        assert value == plain(hv, faces, model, pose)["sd_cm"]
        values.append(value)
    assert out["sd_cm"] == float(np.mean(values))
    # far from the hand the object falls freely: translation changes nothing but float rounding
    far = verts[0] + [0.0, -1.0, 0.0]
    free = jittered(far, faces, model, poses[0])
    assert free["sd_jitter_range_cm"] < 1e-9 and free["sd_verdict_flips"] is False


def test_sd_command_with_replicates_reports_and_compares(tmp_path):
    pred = write_placements(tmp_path / "pred.npz", 3, seed=0)
    base = ["sd", str(pred), "--engines", "pybullet", "--no-progress"]
    for name, extra in (("plain", []), ("zero", ["--sd-replicates", "0"]),
                        ("replicated", ["--sd-replicates", "2", "--seed", "5"]), ("alias", ["--sd-jitter", "2",
                                                                                            "--seed", "5"])):
        result = runner.invoke(app, [*base, "--out", str(tmp_path / name), *extra])
        assert result.exit_code == 0, result.output
    plain = list(csv.DictReader((tmp_path / "plain" / "per_sample.csv").open()))
    rows = list(csv.DictReader((tmp_path / "replicated" / "per_sample.csv").open()))
    for name in ("per_sample.csv", "metrics.json"):  # K = 0 is today's single run, file for file
        a, b = (tmp_path / "plain" / name).read_text(), (tmp_path / "zero" / name).read_text()
        assert a == b or name == "metrics.json" and json.loads(a)["sd_cm"] == json.loads(b)["sd_cm"]
    assert "sd_single_cm" not in plain[0] and "sd_noise_cm" not in json.loads((tmp_path / "plain" / "metrics.json")
                                                                               .read_text())
    assert [r["sd_single_cm"] for r in rows] == [r["sd_cm"] for r in plain]
    assert all(r["sd_jitter_std_cm"] != "" and r["sd_verdict_flips"] in ("True", "False") for r in rows)
    assert all(0.0 <= float(r["sd_stable_prob"]) <= 1.0 for r in rows)
    doc = json.loads((tmp_path / "replicated" / "metrics.json").read_text())
    assert doc["sd_jitter"]["k"] == 2 and doc["sd_jitter"]["n"] == 3 and doc["sd_noise_cm"] > 0
    assert doc["sd_single_cm"] == pytest.approx(np.mean([float(r["sd_cm"]) for r in plain]))
    assert doc["sd_cm"] == pytest.approx(np.mean([float(r["sd_cm"]) for r in rows]))
    assert doc["protocol"]["simulation"]["jitter"]["seed"] == 5
    assert (tmp_path / "alias" / "per_sample.csv").read_text() == (tmp_path / "replicated" / "per_sample.csv").read_text()
    assert json.loads((tmp_path / "plain" / "metrics.json").read_text())["sd_jitter"] is None
    assert "Replicated SD and its simulation noise" in (tmp_path / "replicated" / "report.md").read_text()
    # a replicated run compares with a single-run one (the same expected SD, less noise) and with itself
    result = runner.invoke(app, ["compare", str(tmp_path / "plain"), str(tmp_path / "replicated"), "--out",
                                 str(tmp_path / "cmp"), "--fail-on", "sd_cm:+5%"])
    assert "simulation noise unknown for baseline" in result.output
    assert json.loads((tmp_path / "cmp" / "compare.json").read_text())["sd_jitter"] == {"replicated": None}
    result = runner.invoke(app, ["compare", str(tmp_path / "replicated"), str(tmp_path / "replicated"), "--out",
                                 str(tmp_path / "self")])
    assert result.exit_code == 0, result.output
    verdict = next(iter(json.loads((tmp_path / "self" / "compare.json").read_text())["sd_jitter"].values()))
    assert verdict["diff_cm"] == 0.0 and verdict["within_noise"] is True
    assert "within the simulation's noise" in (tmp_path / "self" / "compare.md").read_text()
