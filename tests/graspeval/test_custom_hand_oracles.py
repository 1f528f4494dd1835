"""Q1 and six-direction stability of custom hands (``hand_model custom``) whose answers need no simulator.

The hand is six small pads, one per face of a 5 cm cube; a sample moves the pads it does not use 1 m away.
"""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import trimesh
from typer.testing import CliRunner

from graspeval.cli import app
from graspeval.io import write_hand_set

runner = CliRunner()
HALF = 0.025
SIDES = [(a, s) for a in range(3) for s in (1, -1)]  # +x, -x, +y, -y, +z, -z
# sample -> the pads that touch the cube (the others far away)
SAMPLES = {"cage": range(6), "one": [0], "pair": [0, 1], "far": []}


def _hand(near, gap=0.0005):
    verts, faces = [], []
    for k, (axis, sign) in enumerate(SIDES):
        ext = np.full(3, 0.04)
        ext[axis] = 0.004
        centre = np.zeros(3)
        centre[axis] = sign * (HALF + 0.002 + gap) if k in near else 1.0 + k
        box = trimesh.creation.box(ext)
        verts.append(np.asarray(box.vertices) + centre + [0, 0, 0.5])
        faces.append(np.asarray(box.faces) + 8 * k)
    return np.concatenate(verts), np.concatenate(faces)


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    folder = tmp_path_factory.mktemp("custom")
    trimesh.creation.box((2 * HALF,) * 3).export(folder / "cube.obj")
    hands = [_hand(near) for near in SAMPLES.values()]
    pose = np.eye(4)
    pose[2, 3] = 0.5
    pred = write_hand_set(folder / "pred.npz", sample_id=list(SAMPLES), hand_verts=np.stack([h[0] for h in hands]),
                          hand_model="custom", hand_faces=hands[0][1].astype(np.int32), object_id=["cube"] * 4,
                          object_pose=np.stack([pose] * 4))
    return folder, pred


def _rows(out):
    return {r["sample_id"]: r for r in csv.DictReader((out / "per_sample.csv").open())}


def test_q1_of_custom_pads(setup, tmp_path):
    folder, pred = setup
    r = runner.invoke(app, ["evaluate", str(pred), "--out", str(tmp_path), "--objects", str(folder), "--no-sim",
                            "--q1", "--workers", "1", "--no-progress"])
    assert r.exit_code == 0, r.output
    rows = _rows(tmp_path)
    assert [int(rows[s]["q1_contacts"]) for s in SAMPLES] == [6, 1, 2, 0]
    assert float(rows["cage"]["q1"]) > 0.05  # six frictional contacts on the six faces: force closure
    for s in ("one", "pair", "far"):  # one side; two contacts (no torque about their line); none
        assert float(rows[s]["q1"]) == 0.0, s
    assert rows["cage"]["q1_graspit"] == ""  # a custom hand has no fingers to group
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert doc["q1_force_closure"] == 0.25 and doc["protocol"]["q1"]["graspit"] is None


def test_stability_of_custom_pads(setup, tmp_path):
    folder, pred = setup
    r = runner.invoke(app, ["sd", str(pred), "--out", str(tmp_path), "--objects", str(folder), "--directions", "six",
                            "--workers", "1", "--no-progress"])
    assert r.exit_code == 0, r.output
    rows = _rows(tmp_path)
    for suffix in ("", "_convex_hand", "_mujoco"):
        counts = {s: int(rows[s][f"stable6_count{suffix}"]) for s in SAMPLES}
        assert counts["cage"] == 6 and rows["cage"][f"stable6{suffix}"] == "1"  # closed in: held every way
        assert counts["far"] == 0  # nothing holds it: it falls every way
        assert counts["one"] == 1 and float(rows["one"][f"disp6{suffix}_px_cm"]) < 2.0  # only towards the pad
    doc = json.loads((tmp_path / "metrics.json").read_text())
    # (the pair, 0.5 mm clear of two opposite faces, is no oracle: the cube may turn and wedge between them)
    assert doc["stable6_rate"] == np.mean([int(r["stable6"]) for r in rows.values()])
