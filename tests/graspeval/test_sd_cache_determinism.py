"""The same `graspeval sd` command gives the same bytes on a cold cache (decomposing) and a warm one (reading)."""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest
from sd_samples import placements
from typer.testing import CliRunner

from graspeval.cli import app
from graspeval.io import write_hand_set

runner = CliRunner()
USER_OBJECT = "my_block"  # the bundled wood block's mesh, given as a user object: decomposed on first use


@pytest.fixture(scope="module")
def user_files(tmp_path_factory):
    from graspeval.assets.objects import ObjectLibrary

    root = tmp_path_factory.mktemp("user")
    model = ObjectLibrary().get("036_wood_block")
    (root / "objects").mkdir()
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in np.asarray(model.vertices, np.float64).tolist()]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in np.asarray(model.faces).tolist()]
    (root / "objects" / f"{USER_OBJECT}.obj").write_text("\n".join(lines) + "\n")
    ids, verts, poses, _ = placements(3, seed=4, objects=("036_wood_block",))
    pred = write_hand_set(root / "pred.npz", sample_id=ids, hand_verts=verts, hand_model="openhand-right",
                          object_id=[USER_OBJECT] * len(ids), object_pose=poses)
    return root / "objects", pred


@pytest.mark.parametrize("protocol", ["obman", "obman-vhacd"])
def test_cold_and_warm_cache_runs_are_byte_identical(user_files, tmp_path, monkeypatch, protocol):
    objects, pred = user_files
    cache = tmp_path / "cache"
    monkeypatch.setenv("UVGRASP_CACHE_DIR", str(cache))
    outputs = []
    for run in ("cold", "warm"):
        result = runner.invoke(app, ["sd", str(pred), "--out", str(tmp_path / run), "--objects", str(objects),
                                     "--protocol", protocol, "--engines", "pybullet", "--no-progress"])
        assert result.exit_code == 0, result.output
        outputs.append((tmp_path / run / "per_sample.csv").read_bytes())
        if run == "cold":
            assert len(list(cache.glob("*.npz"))) == 1  # the decomposition was made by this run
    assert outputs[0] == outputs[1]
    rows = list(csv.DictReader(io.StringIO(outputs[0].decode())))
    assert len(rows) == 3 and all(r["sd_cm"] != "" and r["sim_error"] == "" for r in rows)
