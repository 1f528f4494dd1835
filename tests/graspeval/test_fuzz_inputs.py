"""Fuzz: a prediction file where a third of the samples are corrupt in many ways never crashes a run.

Strict mode exits 2 listing every problem; ``--skip-invalid`` exits 0, lists each bad sample with its
reason and scores every other sample exactly as a run on the clean samples alone does. Valid files whose
hands are absurd (collapsed, flattened, exploded, 8 m away) are scored, and their pictures are drawn or
noted, never a failed run.
"""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from graspeval.cli import app
from graspeval.evaluate import EvaluateConfig, evaluate

from fuzz_inputs import write_fuzz_files

runner = CliRunner()
FREE_FALL_PYBULLET_CM = 10.684157  # 35 steps, Bullet's default damping (test_pybullet_sd's analytic case)


@pytest.fixture(scope="module")
def fuzz(tmp_path_factory):
    return write_fuzz_files(tmp_path_factory.mktemp("fuzz"))


def _evaluate(*args):
    return runner.invoke(app, ["evaluate", *map(str, args)])


def _rows(folder):
    with open(folder / "per_sample.csv", newline="", encoding="utf-8") as fh:
        return {r["sample_id"]: r for r in csv.DictReader(fh)}


def test_the_file_is_corrupt_enough(fuzz):
    n = len(fuzz.scored) + len(fuzz.invalid) + 1  # "dup" is two rows
    assert len(fuzz.invalid) / n >= 0.10 and len(set(fuzz.invalid.values())) >= 6


def test_strict_mode_lists_every_problem_and_writes_nothing(fuzz, tmp_path):
    result = _evaluate(fuzz.pred, "--gt", fuzz.gt, "--out", tmp_path / "run", "--no-sim")
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    lines = result.output.splitlines()
    for sid, reason in fuzz.invalid.items():
        assert any(f"sample {sid!r}" in line and reason in line for line in lines), (sid, reason)
    assert not (tmp_path / "run" / "metrics.json").exists()


def test_skip_invalid_scores_the_others_exactly_as_a_clean_run(fuzz, tmp_path):
    skip, clean = tmp_path / "skip", tmp_path / "clean"
    result = _evaluate(fuzz.pred, "--gt", fuzz.gt, "--out", skip, "--no-sim", "--skip-invalid")
    assert result.exit_code == 0, result.output
    # the absurd hands are valid files: the clean run is strict
    evaluate(fuzz.clean_pred, clean, fuzz.clean_gt, EvaluateConfig(progress=False, simulate=False, report=False))
    doc = json.loads((skip / "metrics.json").read_text())
    listed = {i["sample_id"]: " ".join(i["reasons"]) for i in doc["invalid"]}
    assert set(listed) == set(fuzz.invalid)
    for sid, reason in fuzz.invalid.items():
        assert reason in listed[sid], (sid, listed[sid])
    rows, clean_rows = _rows(skip), _rows(clean)
    assert set(rows) == set(clean_rows) == set(fuzz.scored)
    for sid in fuzz.scored:
        assert rows[sid] == clean_rows[sid], sid
        assert rows[sid]["status"] == "ok", rows[sid]
    clean_doc = json.loads((clean / "metrics.json").read_text())
    assert doc["mpvpe_cm"] == clean_doc["mpvpe_cm"] and doc["pd_mm"] == clean_doc["pd_mm"]
    md = (skip / "report.md").read_text(encoding="utf-8")
    assert md.count("| invalid input (skipped) |") == len(fuzz.invalid)


def test_absurd_hands_are_simulated_or_their_failure_recorded(fuzz, tmp_path):
    """Pictures of the worst samples by SD are drawn; a hand with no surface fails its simulation with the
    reason, and a hand that touches nothing lets the object fall freely. Ids with markup stay text."""
    from graspeval.physics.simulator import make_simulator

    with np.load(fuzz.clean_pred) as data:
        arrays = {k: data[k] for k in data.files}
    markup = next(s for s in fuzz.scored if "<b>" in s)
    keep = np.isin(arrays["sample_id"], ["collapsed", "speck", "flattened", "exploded", "far_away", markup])
    for key in ("sample_id", "hand_verts", "object_id", "object_pose", "hand_joints"):
        arrays[key] = arrays[key][keep]
    path = tmp_path / "absurd.npz"
    np.savez(path, **arrays)
    simulator = make_simulator(str(arrays["hand_model"]), engines=("pybullet",))
    evaluate(path, tmp_path / "run", None, EvaluateConfig(progress=False), simulator=simulator)
    rows = _rows(tmp_path / "run")
    assert "no face of non-zero area" in rows["collapsed"]["sim_error"] and rows["collapsed"]["sd_cm"] == ""
    for sid in ("exploded", "far_away"):
        assert float(rows[sid]["sd_cm"]) == pytest.approx(FREE_FALL_PYBULLET_CM, abs=1e-4), sid
    assert rows["flattened"]["sd_cm"] != ""
    md = (tmp_path / "run" / "report.md").read_text(encoding="utf-8")
    assert md.count("](report_files/worst_") == 5, md  # the collapsed one has no SD, so it is not ranked
    assert "picture not drawn" not in md
    html = (tmp_path / "run" / "report.html").read_text(encoding="utf-8")
    assert "<b>markup</b>" not in html and "&lt;b&gt;markup&lt;/b&gt;" in html


def test_custom_faces_that_repeat_a_vertex_are_refused(fuzz, tmp_path):
    """A face with a repeated index is no triangle (and its hole cannot be capped): the file is refused
    with one line naming the key and the first bad face, in strict and skip-invalid mode alike."""
    from graspeval.assets.hands import load_topology

    with np.load(fuzz.clean_pred) as data:
        arrays = {k: data[k] for k in data.files}
    faces = load_topology(str(arrays["hand_model"])).faces
    arrays["hand_model"] = np.asarray("custom")
    arrays["hand_faces"] = np.concatenate([faces, [[0, 0, 1], [5, 5, 5]]]).astype(np.int32)
    path = tmp_path / "custom.npz"
    np.savez(path, **arrays)
    for extra in ([], ["--skip-invalid"]):
        result = _evaluate(path, "--out", tmp_path / "run", "--no-sim", *extra)
        assert result.exit_code == 2 and "Traceback" not in result.output
        assert f"key 'hand_faces': expected triangles of three distinct vertices, got 2 faces that repeat an " \
               f"index (first: row {len(faces)}, [0, 0, 1])" in result.output
