"""End to end: evaluate --q1 --contact-truth --diversity, sd --directions six, their report and compare entries."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from sd_samples import write_placements
from typer.testing import CliRunner

from graspeval.assets.hands import load_topology
from graspeval.assets.objects import ObjectLibrary
from graspeval.cli import app
from graspeval.metrics.diversity import diversity
from graspeval.metrics.grasp_quality import graspit_measure, q1_grasp
from graspeval.metrics.penetration import ObjectGeometry
from graspeval.physics.simulator import hand_labels_for
from graspeval.physics.stability import DIRECTION_KEYS
from graspeval.report.grasp_summary import CONTACT_TRUTH_COLUMNS, Q1_COLUMNS, STABILITY_COLUMNS
from graspeval.report.rundir import METRIC_BY_KEY
from graspeval.runner.grasp_options import finger_groups

runner = CliRunner()
DEMO = Path(__file__).resolve().parents[2] / "assets" / "demo"
N = 20  # diversity needs one grasp per cluster


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("grasp")
    out = {}
    for name in ("gt", "pred_medium"):
        d = dict(np.load(DEMO / f"{name}.npz"))
        np.savez(folder / f"{name}.npz", **{k: v[:N] if v.ndim and len(v) == 105 else v for k, v in d.items()})
        out[name] = folder / f"{name}.npz"
    return out


def _evaluate(pred, out, *args):
    r = runner.invoke(app, ["evaluate", str(pred), "--out", str(out), "--no-sim", "--workers", "1", "--no-progress",
                            *map(str, args)])
    assert r.exit_code == 0, r.output
    return json.loads((out / "metrics.json").read_text()), list(csv.DictReader((out / "per_sample.csv").open()))


@pytest.fixture(scope="module")
def truth_run(files, tmp_path_factory):
    """The ground truth judged against itself, with every new option."""
    return _evaluate(files["gt"], tmp_path_factory.mktemp("self"), "--gt", files["gt"], "--q1", "--contact-truth",
                     "--diversity")


def test_the_truth_against_itself(truth_run, files):
    doc, rows = truth_run
    for key in ("contact_precision", "contact_recall", "contact_f1", "contact_f1_2mm"):
        assert doc[key] == 1.0, key
    # deviation of the truth from itself: each true pair's own distance (hand vertex to its nearest object vertex,
    # ARCTIC's pairs), so the mean of those distances <= 3 mm
    gt = np.load(files["gt"])
    lib, expected = ObjectLibrary(), []
    for i in range(N):
        model = lib.get(str(gt["object_id"][i]))
        pose = gt["object_pose"][i].astype(np.float64)
        hand = (gt["hand_verts"][i].astype(np.float64) - pose[:3, 3]) @ pose[:3, :3]
        d = np.linalg.norm(hand[:, None] - model.vertices[None], axis=2).min(axis=1)  # to the nearest object vertex
        if (d <= 0.003).any():
            expected.append(d[d <= 0.003].mean())
    assert doc["contact_dev_mm"] == pytest.approx(1000 * np.mean(expected), rel=1e-9)
    assert set(Q1_COLUMNS + CONTACT_TRUTH_COLUMNS) <= set(rows[0])


def test_q1_and_graspit_columns_are_the_functions(truth_run, files):
    doc, rows = truth_run
    gt = np.load(files["gt"])
    faces = load_topology("openhand-right").faces
    labels, groups = hand_labels_for("openhand-right"), finger_groups("openhand-right")
    lib = ObjectLibrary()
    for i in (0, 7):
        model = lib.get(str(gt["object_id"][i]))
        geom = ObjectGeometry(model.vertices, model.faces)
        pose = gt["object_pose"][i].astype(np.float64)
        cam = gt["hand_verts"][i].astype(np.float64)
        hand = (cam - pose[:3, 3]) @ pose[:3, :3]
        com = geom.vertices.mean(axis=0)
        q = q1_grasp(hand, labels, geom.surface, geom.inside(hand), com,
                     np.linalg.norm(geom.vertices - com, axis=1).max())
        assert float(rows[i]["q1"]) == q.q1 and int(rows[i]["q1_contacts"]) == q.n_contacts
        g = graspit_measure(cam, faces, geom.vertices @ pose[:3, :3].T + pose[:3, 3], groups)
        assert (rows[i]["q1_graspit"] == "") if g is None else float(rows[i]["q1_graspit"]) == pytest.approx(g)
    q1 = [float(r["q1"]) for r in rows]
    assert doc["q1"] == pytest.approx(np.mean(q1)) and doc["q1_force_closure"] == np.mean([q > 0 for q in q1])


def test_diversity_is_the_seeded_function(truth_run, files):
    doc, _ = truth_run
    d = diversity(100 * np.load(files["gt"])["hand_joints"].astype(np.float64), seed=0)
    assert (doc["diversity_entropy"], doc["diversity_cluster_cm"]) == (d.entropy, d.cluster_cm)
    assert doc["diversity"]["n_grasps"] == N and doc["diversity"]["seed"] == 0


def test_report_sections_and_compare_directions(truth_run, files, tmp_path):
    _, _ = _evaluate(files["pred_medium"], tmp_path / "pred", "--gt", files["gt"], "--q1", "--contact-truth")
    md = (tmp_path / "pred" / "report.md").read_text()
    assert "## Grasp quality: Q1" in md and "## Contact against the truth" in md
    assert (tmp_path / "pred" / "report_files" / "hist_q1.png").stat().st_size > 1000
    for key in ("stable6_rate", "q1", "contact_f1", "diversity_entropy"):
        assert METRIC_BY_KEY[key].better == "higher", key
    r = runner.invoke(app, ["compare", str(tmp_path / "pred"), str(tmp_path / "pred"), "--out", str(tmp_path / "cmp"),
                            "--allow-mismatch"])
    assert r.exit_code == 0, r.output
    cmp = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    assert cmp["directions"]["contact_f1"] == "higher" and cmp["directions"]["contact_dev_mm"] == "lower"


def test_runs_without_the_options_have_none_of_their_keys(files, tmp_path):
    doc, rows = _evaluate(files["pred_medium"], tmp_path, "--gt", files["gt"])
    new = set(Q1_COLUMNS + CONTACT_TRUTH_COLUMNS + STABILITY_COLUMNS) | {"diversity", "diversity_entropy",
                                                                         "stable6_rate"}
    assert not new & set(doc) and not new & set(doc["protocol"]) and not new & set(rows[0])
    assert "Q1" not in (tmp_path / "report.md").read_text()


def test_contact_truth_needs_the_truth(files, tmp_path):
    r = runner.invoke(app, ["evaluate", str(files["pred_medium"]), "--out", str(tmp_path), "--no-sim",
                            "--contact-truth", "--no-progress"])
    assert r.exit_code == 2 and "--contact-truth" in r.output


def test_sd_six_directions(tmp_path):
    pred = write_placements(tmp_path / "pred.npz", 3, seed=0)
    r = runner.invoke(app, ["sd", str(pred), "--out", str(tmp_path / "six"), "--directions", "six", "--workers", "1",
                            "--no-progress"])
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "six" / "metrics.json").read_text())
    rows = list(csv.DictReader((tmp_path / "six" / "per_sample.csv").open()))
    assert doc["protocol"]["stability"]["directions"] == ["+x", "-x", "+y", "-y", "+z", "-z"]
    for suffix in ("", "_convex_hand", "_mujoco"):
        held = [[float(r[f"disp6{suffix}_{k}_cm"]) < 2.0 for k in DIRECTION_KEYS] for r in rows]
        assert [int(r[f"stable6_count{suffix}"]) for r in rows] == [sum(h) for h in held]
        assert [int(r[f"stable6{suffix}"]) for r in rows] == [int(all(h)) for h in held]
        assert doc[f"stable6_rate{suffix}"] == pytest.approx(np.mean([all(h) for h in held]))
        for j, k in enumerate(DIRECTION_KEYS):
            assert doc[f"stable6_rate{suffix}_{k}"] == pytest.approx(np.mean([h[j] for h in held]))
    both = [int(r["stable6"]) == int(r["stable6_mujoco"]) for r in rows]
    assert doc["stable6_engine_agreement"] == pytest.approx(np.mean(both))
    same = [int(r["stable6_convex_hand"]) == int(r["stable6_mujoco"]) for r in rows]
    assert doc["stable6_agreement"]["convex_hand_vs_mujoco"]["stable6"] == pytest.approx(np.mean(same))
    md = (tmp_path / "six" / "report.md").read_text()
    assert "## Six-direction stability" in md and "stability_directions.png" in md
