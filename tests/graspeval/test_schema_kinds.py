"""Hand-only and joints-only schema v1 files: kinds told apart by their keys, each checked, full files unchanged."""

from __future__ import annotations

import re

import numpy as np
import pytest

from graspeval.io import SchemaError, file_kind, read_hand_set, validate_arrays, write_hand_set

N = 3


def _joints(seed=0):
    return np.random.default_rng(seed).uniform(-0.1, 0.1, (N, 21, 3)).astype(np.float32)


def test_hand_only_round_trip(tmp_path):
    verts = np.random.default_rng(1).uniform(-0.1, 0.1, (N, 778, 3)).astype(np.float32)
    path = write_hand_set(tmp_path / "h.npz", sample_id=["a", "b", "c"], hand_verts=verts, hand_model="mano-right",
                          hand_joints=_joints())
    hs = read_hand_set(path, hand_model_verts=lambda name: 778, is_known_object=lambda o: False)
    assert hs.kind == "hand-only" and hs.object_id is None and hs.object_pose is None
    np.testing.assert_array_equal(hs.hand_verts, verts)
    with np.load(path) as npz:
        assert sorted(npz.files) == ["hand_joints", "hand_model", "hand_verts", "sample_id"]


def test_joints_only_round_trip_with_and_without_objects(tmp_path):
    path = write_hand_set(tmp_path / "j.npz", sample_id=["a", "b", "c"], hand_joints=_joints())
    hs = read_hand_set(path)
    assert hs.kind == "joints-only" and hs.hand_verts is None and hs.hand_model is None and hs.object_id is None
    pose = np.tile(np.eye(4, dtype=np.float32), (N, 1, 1))
    path = write_hand_set(tmp_path / "jo.npz", sample_id=["a", "b", "c"], hand_joints=_joints(),
                          object_id=["006_mustard_bottle"] * N, object_pose=pose)
    hs = read_hand_set(path, is_known_object=lambda o: o == "006_mustard_bottle")
    assert hs.kind == "joints-only" and hs.object_id.tolist() == ["006_mustard_bottle"] * N


def test_kind_follows_the_keys():
    base = {"sample_id": np.array(["a"]), "hand_joints": np.zeros((1, 21, 3), np.float32)}
    assert file_kind(base) == "joints-only"
    assert file_kind(base | {"hand_verts": np.zeros((1, 5, 3))}) == "hand-only"
    assert file_kind(base | {"hand_verts": np.zeros((1, 5, 3)), "object_id": np.array(["x"])}) == "full"
    assert file_kind({"sample_id": np.array(["a"])}) == "full"  # nothing to judge: the full file's keys are missing


@pytest.mark.parametrize("arrays, message", [
    ({"hand_joints": np.zeros((N, 20, 3), np.float32)}, r"hand_joints': expected \(3, 21, 3\) float, got shape \(3, 20, 3\)"),
    ({"hand_joints": np.zeros((N, 21, 3), np.float32), "object_id": np.array(["x"] * N)},
     r"'object_pose': missing: object_id and object_pose come together"),
    ({"hand_joints": np.zeros((N, 21, 3), np.float32), "contact": np.zeros((N, 5), bool)},
     r"'contact': per-vertex contact needs hand_verts"),
    ({"hand_verts": np.zeros((N, 5, 3), np.float32)}, r"'hand_model': missing \(required keys of a hand-only file"),
    ({"hand_joints": np.full((N, 21, 3), 50.0, np.float32)}, r"values look like millimetres"),
])
def test_reduced_files_name_their_problem(arrays, message):
    problems = validate_arrays({"sample_id": np.array(["a", "b", "c"])} | arrays, "f.npz")
    assert problems and any(re.search(message, str(p)) for p in problems), [str(p) for p in problems]


def test_full_file_missing_object_pose_is_still_an_error(tmp_path):
    arrays = {"sample_id": np.array(["a"]), "hand_verts": np.zeros((1, 5, 3), np.float32),
              "hand_model": np.array("custom"), "object_id": np.array(["x"])}
    problems = validate_arrays(arrays, "f.npz")
    assert [p.key for p in problems] == ["object_pose"] and "missing (required keys" in problems[0].message
    with pytest.raises(SchemaError):
        write_hand_set(tmp_path / "x.npz", sample_id=["a"], hand_verts=np.zeros((1, 5, 3)), hand_model="custom",
                       object_id=["x"])


def test_cli_validate_and_sd_on_reduced_files(tmp_path):
    from typer.testing import CliRunner

    from graspeval.cli import app

    path = write_hand_set(tmp_path / "j.npz", sample_id=["a", "b", "c"], hand_joints=_joints())
    r = CliRunner().invoke(app, ["validate", str(path)])
    assert r.exit_code == 0 and "valid (joints-only), 3 samples" in r.output and "no vertices, no object" in r.output
    r = CliRunner().invoke(app, ["sd", str(path), "--out", str(tmp_path / "run"), "--no-progress"])
    assert r.exit_code == 2 and "a joints-only file: simulation needs a hand mesh and an object" in r.output
    r = CliRunner().invoke(app, ["evaluate", str(path), "--out", str(tmp_path / "run2"), "--no-progress"])
    assert r.exit_code == 2 and "a joints-only prediction has nothing to judge without --gt" in r.output
