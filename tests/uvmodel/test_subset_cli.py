"""`uvmodel subset`: the first N samples of a dataset folder, marked as a subset for selection records."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from graspeval.io import read_hand_set
from uvmodel.cli import app
from uvmodel.infer.selection import split_fingerprint, split_overlap

DEMO = Path("assets/demo")


def test_subset_cuts_index_and_ground_truth_and_is_not_disjoint_from_its_folder(tmp_path):
    result = CliRunner().invoke(app, ["subset", "--data", str(DEMO), "--n", "7", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    index = json.loads((tmp_path / "data" / "index.json").read_text())
    full = json.loads((DEMO / "index.json").read_text())
    assert [r["id"] for r in index["samples"]] == [r["id"] for r in full["samples"][:7]]
    assert index["subset_of"] == str(DEMO.resolve())
    assert Path(index["samples"][0]["image"]).is_file()  # names the original files
    assert read_hand_set(tmp_path / "data" / "gt.npz").sample_id.tolist() == [r["id"] for r in full["samples"][:7]]
    sub = split_fingerprint(tmp_path / "data", tmp_path / "data" / "gt.npz")
    whole = split_fingerprint(DEMO, DEMO / "gt.npz")
    assert split_overlap(sub, whole) is not None  # a subset of the test split may not choose a setting for it


def test_subset_errors_name_the_folder_and_count(tmp_path):
    result = CliRunner().invoke(app, ["subset", "--data", str(DEMO), "--n", "100000", "--out", str(tmp_path)])
    assert result.exit_code == 2 and "has only 105 samples" in result.output and "Traceback" not in result.output
    result = CliRunner().invoke(app, ["subset", "--data", str(tmp_path), "--n", "3", "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and "is not a dataset folder" in result.output
