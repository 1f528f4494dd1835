"""Grasp banks: the format round trip, a tiny bank rendered into the same bytes twice (one process and two),
the labels rebuilt from the parameters, splits by grasp, and a bank synthesised from a seed no split uses."""

from __future__ import annotations

import hashlib
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from uvmodel.data.bank import (BANK_SEED_OFFSET, bank_rows, make_bank, per_object_counts, read_bank,
                               write_bank)
from uvmodel.data.synth import SynthConfig, write_dataset
from uvmodel.data.synth_samples import SPLIT_SEED_OFFSET

DEMO = Path("assets/demo")
DEMO_IDS = ("000000", "000005", "000010")  # three demo grasps of three objects


def _demo_rows() -> dict[str, np.ndarray]:
    """Bank rows made of demo grasps in their camera frame: object_pose is then the demo's object pose."""
    labels = [dict(np.load(DEMO / "labels" / f"{i}.npz", allow_pickle=False)) for i in DEMO_IDS]
    pose = np.stack([lab["object_pose"] for lab in labels]).astype(np.float32)
    n = len(labels)
    return {"object_id": np.array([str(lab["object_id"]) for lab in labels]),
            "hand_axis_angle": np.stack([lab["hand_axis_angle"] for lab in labels]),
            "hand_betas": np.stack([lab["hand_betas"] for lab in labels]),
            "hand_transl": np.stack([lab["hand_transl"] for lab in labels]), "object_pose": pose,
            "gravity": np.einsum("nji,nj->ni", pose[:, :3, :3], np.stack([lab["gravity"] for lab in labels])),
            "pd_m": np.zeros(n, np.float32), "siv_m3": np.zeros(n, np.float32), "sd_m": np.zeros(n, np.float32),
            "n_parts_in_contact": np.full(n, 3, np.int8), "split": np.array(["train", "val", "train"])}


@pytest.fixture(scope="module")
def tiny_bank(tmp_path_factory) -> Path:
    return write_bank(tmp_path_factory.mktemp("bank") / "bank.npz", [_demo_rows()], {"command": "test"})


def _digest(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _config(bank: Path, split: str = "train", n: int = 4) -> SynthConfig:
    from graspeval.files import sha256_file

    return SynthConfig(n=n, size=48, seed=3, views=2, split=split, image_format="jpg", bank=str(bank),
                       bank_sha256=sha256_file(bank))


def test_bank_format_round_trip_and_checks(tiny_bank, tmp_path):
    bank = read_bank(tiny_bank)
    assert str(bank["format"]) == "uvgrasp-grasp-bank-1" and len(bank["object_id"]) == 3
    assert json.loads(str(bank["record"])) == {"command": "test"}
    assert list(bank_rows(bank, "train")) == [0, 2] and list(bank_rows(bank, "val")) == [1]
    assert list(bank_rows(bank, "", (str(bank["object_id"][2]),))) == [2]
    with np.load(tiny_bank, allow_pickle=False) as f:  # numbers and strings only
        assert all(f[k].dtype != object for k in f.files)
    bad = {k: v for k, v in bank.items() if k != "sd_m"}
    np.savez(tmp_path / "bad.npz", **bad)
    with pytest.raises(ValueError, match="not a grasp bank .*missing \\['sd_m'\\]"):
        read_bank(tmp_path / "bad.npz")
    np.savez(tmp_path / "short.npz", **{**bank, "hand_transl": bank["hand_transl"][:2]})
    with pytest.raises(ValueError, match="hand_transl: expected shape \\(3, 3\\)"):
        read_bank(tmp_path / "short.npz")
    assert per_object_counts(5, ("a", "b", "c")) == {"a": 2, "b": 2, "c": 1}
    # rows come objects in turn, so the first n of them are balanced (as `uvmodel synth` without a bank)
    rows = {"object_id": np.array(list("aaabbc")), "split": np.array(["train"] * 5 + ["val"])}
    assert list(bank_rows(rows, "")) == [0, 3, 5, 1, 4, 2] and list(bank_rows(rows, "train")) == [0, 3, 1, 4, 2]


def test_a_tiny_bank_renders_the_same_bytes_in_one_process_and_in_two(tiny_bank, tmp_path):
    config = _config(tiny_bank)
    write_dataset(tmp_path / "one", config, workers=1)
    write_dataset(tmp_path / "two", config, workers=2)
    a, b = _digest(tmp_path / "one"), _digest(tmp_path / "two")
    assert len(a) == 3 * 4 + 4 and a == b  # images, masks, labels per sample + index, gt, card, config
    record = json.loads((tmp_path / "one" / "config.json").read_text())
    assert "bank" not in record and record["bank_sha256"] == config.bank_sha256  # the path is not recorded
    assert not (tmp_path / "one" / "grasps").exists()  # nothing synthesised
    # train rows 0 and 2, two views each; the labels hold the bank row
    index = json.loads((tmp_path / "one" / "index.json").read_text())
    assert [r["grasp"] for r in index["samples"]] == [0, 0, 2, 2]
    assert "grasp bank with sha256" in (tmp_path / "one" / "card.md").read_text()


def test_labels_rebuilt_from_the_parameters_are_the_grasp(tiny_bank, tmp_path):
    """The rendered sample's hand is the demo grasp moved by the new camera: its vertices equal the demo's
    mapped through (new object pose) (demo object pose)^-1; its contact labels are the demo's."""
    write_dataset(tmp_path / "val", _config(tiny_bank, "val", n=2), workers=1)
    lab = dict(np.load(tmp_path / "val" / "labels" / "000001.npz", allow_pickle=False))
    demo = dict(np.load(DEMO / "labels" / f"{DEMO_IDS[1]}.npz", allow_pickle=False))
    move = lab["object_pose"].astype(np.float64) @ np.linalg.inv(demo["object_pose"].astype(np.float64))
    expected = demo["hand_verts"] @ move[:3, :3].T + move[:3, 3]
    assert np.abs(lab["hand_verts"] - expected).max() < 2e-5
    assert int(lab["grasp_index"]) == 1 and str(lab["object_id"]) == str(demo["object_id"])
    assert (lab["contact"] == demo["contact"]).mean() > 0.995 and lab["contact"].any()
    g = lab["object_pose"][:3, :3].astype(np.float64) @ read_bank(tiny_bank)["gravity"][1]
    assert np.allclose(g, lab["gravity"], atol=1e-5) and np.allclose(lab["gravity"], [0, 1, 0], atol=1e-5)


def test_a_changed_bank_is_refused(tiny_bank, tmp_path):
    from uvmodel.data.synth_samples import make_sample

    other = write_bank(tmp_path / "other.npz", [_demo_rows()], {"command": "other"})
    config = replace(_config(tiny_bank), bank=str(other))
    with pytest.raises(ValueError, match="not the bank this dataset was made from"):
        make_sample(tmp_path, 0, "x", 0, config, (None, None, None, None), {}, {})


def test_make_bank_synthesises_from_a_seed_no_split_uses(tmp_path, isolated_cache):
    from uvmodel.data.bank import BANK_SYNTH
    from uvmodel.data.grasps import synthesize_grasps

    assert BANK_SEED_OFFSET not in SPLIT_SEED_OFFSET.values()
    quick = replace(BANK_SYNTH, n_steps=30, max_sd_m=None, max_rounds=2)
    oid = "025_mug"
    path = make_bank(tmp_path / "b.npz", 2, 4, (oid,), config=quick, command="test")
    bank = read_bank(path)
    record = json.loads(str(bank["record"]))
    assert record["grasp_seed"] == 4 + BANK_SEED_OFFSET and record["objects"][oid]["grasps"] == len(bank["object_id"])
    ref = synthesize_grasps(oid, 2, 4 + BANK_SEED_OFFSET, quick)
    assert np.array_equal(bank["hand_axis_angle"], ref.axis_angle) and np.array_equal(bank["hand_transl"], ref.transl)
    assert (tmp_path / "b.npz.parts" / f"{oid}.npz").is_file()  # a rerun resumes from it
    again = make_bank(tmp_path / "b.npz", 2, 4, (oid,), config=quick, command="test")
    assert np.array_equal(read_bank(again)["hand_axis_angle"], bank["hand_axis_angle"])
    with pytest.raises(ValueError, match="made with other options"):
        make_bank(tmp_path / "b.npz", 2, 4, (oid,), config=replace(quick, n_steps=1), command="test")


def test_cli_synth_from_a_bank_and_its_errors(tiny_bank, tmp_path):
    from typer.testing import CliRunner

    from uvmodel.cli import app

    runner = CliRunner()
    out = tmp_path / "ds"
    args = ["synth", "--bank", str(tiny_bank), "--split", "val", "--out", str(out), "--n", "1", "--size", "32",
            "--workers", "1", "--format", "jpg"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert json.loads((out / "index.json").read_text())["samples"][0]["grasp"] == 1
    missing = runner.invoke(app, ["synth", "--bank", str(tmp_path / "none.npz"), "--out", str(out), "--n", "1"])
    assert missing.exit_code == 2 and "--bank: " in missing.output and "is not a file" in missing.output
    np.save(tmp_path / "junk.npy", np.zeros(2))
    (tmp_path / "junk.npz").write_bytes((tmp_path / "junk.npy").read_bytes())
    junk = runner.invoke(app, ["synth", "--bank", str(tmp_path / "junk.npz"), "--out", str(tmp_path / "j"), "--n", "1"])
    assert junk.exit_code == 2 and "not a grasp bank" in junk.output and "Traceback" not in junk.output
    bad = runner.invoke(app, ["bank", "--out", str(tmp_path / "b.txt"), "--n", "2"])
    assert bad.exit_code == 2 and "--out: expected a file ending in .npz" in bad.output
