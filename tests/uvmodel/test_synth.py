"""Tests of `uvmodel synth` on a tiny dataset: layout, labels vs the hand layer, gt.npz, resume, same bytes, demo noise."""

import hashlib
import json

import numpy as np
import pytest
import torch
from PIL import Image

from graspeval.io.schema import read_hand_set
from uvmodel.data.demo import NOISE_LEVELS, write_noisy_predictions
from uvmodel.data.grasps import GraspSynthConfig
from uvmodel.data.scene import MASK_HAND, MASK_OBJECT
from uvmodel.data.synth import SynthConfig, write_dataset
from uvmodel.hand import HandLayer

CONFIG = SynthConfig(n=3, size=64, seed=5, objects=("061_foam_brick",),
                     grasp=GraspSynthConfig(n_steps=30, max_rounds=3, oversample=1.0))


pytestmark = pytest.mark.usefixtures("isolated_cache")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("ds")
    summary = write_dataset(out, CONFIG)
    return out, summary


def _digest(folder):
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def test_layout_and_index(dataset):
    out, summary = dataset
    assert summary.n_written == 3 and summary.counts == {"061_foam_brick": 3}
    index = json.loads((out / "index.json").read_text())
    assert [r["id"] for r in index["samples"]] == ["000000", "000001", "000002"]
    for record in index["samples"]:
        image = np.asarray(Image.open(out / record["image"]))
        mask = np.asarray(Image.open(out / record["mask"]))
        assert image.shape == (64, 64, 3) and mask.shape == (64, 64)
        assert (mask == MASK_HAND).sum() > 20 and (mask == MASK_OBJECT).sum() > 20  # both visible
    assert "061_foam_brick | 3 |" in (out / "card.md").read_text()


def test_labels_agree_with_the_hand_layer_and_the_camera(dataset):
    out, _ = dataset
    layer = HandLayer("openhand-right")
    with np.load(out / "labels" / "000001.npz") as lab:
        verts = layer(torch.as_tensor(lab["hand_axis_angle"][None]), torch.as_tensor(lab["hand_betas"][None]),
                      torch.as_tensor(lab["hand_transl"][None])).verts[0].numpy()
        assert np.allclose(verts, lab["hand_verts"], atol=1e-5)
        assert np.allclose(lab["gravity"], [0.0, 1.0, 0.0], atol=1e-5)  # the SD protocol's gravity
        uv = lab["hand_verts"] @ lab["K"].T
        uv = uv[:, :2] / uv[:, 2:]
        assert (uv > -5).all() and (uv < 69).all()  # the hand projects into the image
        assert lab["contact"].any() and lab["contact"].shape == (layer.n_verts,)


def test_gt_is_schema_v1(dataset):
    out, _ = dataset
    gt = read_hand_set(out / "gt.npz")
    assert len(gt) == 3 and gt.hand_model == "openhand-right"


def test_resume_rewrites_only_missing_samples_with_the_same_bytes(dataset):
    out, _ = dataset
    before = _digest(out)
    (out / "labels" / "000002.npz").unlink()
    (out / "images" / "000002.png").unlink()
    summary = write_dataset(out, CONFIG)
    assert (summary.n_written, summary.n_skipped) == (1, 2)
    assert _digest(out) == before


def test_other_options_into_the_same_folder_are_refused(dataset):
    out, _ = dataset
    with pytest.raises(ValueError, match="config.json differs"):
        write_dataset(out, SynthConfig(n=4, size=64, seed=5, objects=CONFIG.objects, grasp=CONFIG.grasp))


def test_noisy_predictions_are_schema_v1_and_ordered_by_noise(dataset, tmp_path):
    out, _ = dataset
    gt = read_hand_set(out / "gt.npz")
    errors = []
    for level in NOISE_LEVELS:
        path = write_noisy_predictions(out, tmp_path / f"{level.name}.npz", level, seed=1)
        pred = read_hand_set(path)
        assert pred.sample_id.tolist() == gt.sample_id.tolist()
        errors.append(np.linalg.norm(np.load(path)["hand_joints"] - np.load(out / "gt.npz")["hand_joints"], axis=-1).mean())
        again = write_noisy_predictions(out, tmp_path / "again.npz", level, seed=1)
        assert np.array_equal(np.load(again)["hand_verts"], np.load(path)["hand_verts"])
    assert errors[0] < errors[1] < errors[2]


def test_two_workers_write_the_same_bytes_as_one(dataset, tmp_path):
    out, _ = dataset
    pooled = tmp_path / "pooled"
    summary = write_dataset(pooled, CONFIG, workers=2)
    assert (summary.n_written, summary.n_skipped) == (3, 0)
    assert _digest(pooled) == _digest(out)
    # The worker count is not an option of the dataset: a rerun with another count resumes the folder.
    (pooled / "labels" / "000001.npz").unlink()
    assert write_dataset(pooled, CONFIG, workers=1).n_written == 1
    assert _digest(pooled) == _digest(out)


def test_a_worker_error_reaches_the_caller_and_stops_the_pool(tmp_path):
    config = SynthConfig(n=2, size=64, seed=5, objects=("061_foam_brick", "no_such_object"), grasp=CONFIG.grasp)
    with pytest.raises(KeyError, match="no_such_object") as info:
        write_dataset(tmp_path, config, workers=2)
    assert any("in a worker process on task 'bank no_such_object'" in note for note in info.value.__notes__)
    assert not list(tmp_path.rglob("*.tmp*"))  # the terminated worker removed its partial file, if any
    with pytest.raises(ValueError, match="workers: expected >= 1"):
        write_dataset(tmp_path, config, workers=0)


def test_samples_wait_for_their_bank_and_a_dead_worker_stops_the_run(monkeypatch, tmp_path):
    """The pool's tasks: each missing bank, then its samples depending on it; a worker's death is not retried and
    raises ERR_WORKER_DIED (the pool itself, graspeval.runner.pool, is tested in tests/graspeval/test_pool.py)."""
    import uvmodel.data.synth_pool as synth_pool
    from graspeval.runner.pool import TaskOutcome

    seen = {}

    def fake_run_tasks(tasks, fn, **options):
        seen.update(options, tasks=[(t.key, t.deps) for t in tasks])
        yield TaskOutcome(tasks[0], died="signal SIGKILL")

    monkeypatch.setattr(synth_pool, "run_tasks", fake_run_tasks)
    plan = [("061_foam_brick", 0), ("011_banana", 0), ("061_foam_brick", 1)]
    with pytest.raises(RuntimeError) as info:
        synth_pool.write_samples_in_pool(tmp_path, CONFIG, plan, [0, 1, 2], {"061_foam_brick": 2, "011_banana": 1},
                                         {"061_foam_brick"}, 2, lambda index: None)
    assert str(info.value) == synth_pool.ERR_WORKER_DIED.format(how="signal SIGKILL", task=("bank", "061_foam_brick"))
    assert seen["max_attempts"] == 1 and seen["workers"] == 2
    assert seen["tasks"] == [("bank 061_foam_brick", ()), ("sample 1", ()), ("sample 0", ("bank 061_foam_brick",)),
                             ("sample 2", ("bank 061_foam_brick",))]
