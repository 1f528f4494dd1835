"""Tests for the `uvmodel` command line: `uvmodel hand` writes posed meshes; bad input exits 2 cleanly."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from typer.testing import CliRunner

from graspeval import paths
from graspeval.assets import hands
from graspeval.assets.toyhand import write_toy_hand
from uvmodel.cli import app

runner = CliRunner()


@pytest.fixture()
def toy_assets(tmp_path, monkeypatch):
    monkeypatch.setattr(paths, "HANDS_DIR", tmp_path)
    write_toy_hand(tmp_path / "openhand_right.npz", "right", name="openhand-right")
    hands._load_cached.cache_clear()
    yield tmp_path
    hands._load_cached.cache_clear()


@pytest.mark.parametrize("pose", ["flat", "fist", "pinch"])
def test_hand_writes_a_posed_mesh(toy_assets, pose):
    out = toy_assets / f"{pose}.ply"
    result = runner.invoke(app, ["hand", "--model", "openhand-right", "--pose", pose, "--out", str(out), "--closed"])
    assert result.exit_code == 0, result.output
    mesh = trimesh.load(out, process=False)
    model = hands.load_hand_model("openhand-right")
    assert mesh.vertices.shape == (model.n_verts, 3)
    assert len(mesh.faces) == len(model.faces_closed) and mesh.is_watertight
    moved = np.abs(mesh.vertices - model.v_template).max()
    assert (moved < 1e-6) if pose == "flat" else (moved > 0.01)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--model", "bogus"], "--model: expected one of openhand-right, openhand-left, mano-right, mano-left, got 'bogus'"),
        (["--pose", "wave"], "--pose: expected one of flat, fist, pinch, got 'wave'"),
        (["--out", "hand.txt"], "--out: expected a file ending in .ply"),
        (["--out", "/no/such/folder/hand.ply"], "--out: folder '/no/such/folder' does not exist"),
        (["--model", "mano-right", "--mano-dir", "/no/such/mano"], "--mano-dir: '/no/such/mano' is not a folder"),
    ],
)
def test_bad_input_exits_2_without_traceback(toy_assets, args, message):
    argv = ["hand", "--out", str(toy_assets / "hand.ply")] + args
    result = runner.invoke(app, argv)
    assert result.exit_code == 2
    assert message in result.output
    assert "Traceback" not in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)


def test_missing_mano_explains_how_to_point_to_it(toy_assets, monkeypatch):
    monkeypatch.delenv("UVGRASP_MANO_DIR", raising=False)
    result = runner.invoke(app, ["hand", "--model", "mano-left", "--out", str(toy_assets / "h.ply")])
    assert result.exit_code == 2
    assert "--mano-dir DIR or the UVGRASP_MANO_DIR environment variable" in result.output
    assert "Traceback" not in result.output


def test_synth_workers_default_to_the_machine_cores(monkeypatch, tmp_path):
    """`--workers auto` (the default) is os.cpu_count(); a number is taken as it is; the rest exits 2. (That the
    bytes do not depend on the count: tests/uvmodel/test_synth.py, one worker against two.)"""
    import uvmodel.data.commands as commands

    seen = []
    monkeypatch.setattr(commands, "run_synth", lambda *args: seen.append(args[7]) or _Summary())
    monkeypatch.setattr("os.cpu_count", lambda: 7)
    for extra, want in (([], 7), (["--workers", "auto"], 7), (["--workers", "3"], 3)):
        result = runner.invoke(app, ["synth", "--out", str(tmp_path / "d"), "--n", "2", *extra])
        assert result.exit_code == 0, result.output
        assert seen.pop() == want
    for bad in ("0", "two"):
        result = runner.invoke(app, ["synth", "--out", str(tmp_path / "d"), "--n", "2", "--workers", bad])
        assert result.exit_code == 2 and "--workers: expected a number >= 1 or auto" in result.output
        assert not seen


class _Summary:
    n_written, n_skipped = 2, 0
