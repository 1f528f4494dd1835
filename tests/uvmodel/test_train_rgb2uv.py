"""Training RGB2UV on the tiny preset: run folder, weights-only checkpoints, kill + resume gives the same weights,
a changed option is refused, `uvmodel train` / `uvmodel predict` end to end, two DDP processes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from uvmodel.checkpoint import CheckpointError, load_checkpoint
from uvmodel.train.commands import rgb2uv_datasets
from uvmodel.train.loop import TrainingInterrupted, lr_at, train
from uvmodel.train.presets import rgb2uv_preset
from uvmodel.train.rgb2uv_task import RGB2UVTask

DEMO = Path("assets/demo")
REPO = Path(__file__).resolve().parents[2]


def _setup(**overrides):
    p = rgb2uv_preset("tiny", **overrides)
    task = RGB2UVTask(p.net, preset="tiny")
    train_set, val_set = rgb2uv_datasets(p.net, p.augment, DEMO, DEMO, 0, task.mapper)
    val_set = torch.utils.data.Subset(val_set, [0, 1, 2, 3])
    return p, task, train_set, val_set


def _weights(run: Path) -> dict:
    return load_checkpoint(run / "last.pt", "rgb2uv")["model"]


def test_tiny_run_writes_its_folder(tmp_path):
    p, task, train_set, val_set = _setup()
    summary = train(task, train_set, val_set, p.train, tmp_path / "run", progress=False, log=lambda m: None)
    run = tmp_path / "run"
    assert summary.epochs_run == 2 and summary.steps_run == 6 and summary.resumed_from is None
    rows = (run / "history.csv").read_text().splitlines()
    assert rows[0].startswith("epoch,lr,train_loss") and len(rows) == 3
    assert {"val_mpjpe_rr_cm", "val_contact_iou", "train_texture"} <= set(rows[0].split(","))
    assert (run / "curves.png").stat().st_size > 1000
    last = load_checkpoint(run / "last.pt", "rgb2uv")  # weights_only=True inside
    assert last["epoch"] == 2 and last["config"]["task"]["preset"] == "tiny"
    best = load_checkpoint(run / "best.pt", "rgb2uv")
    scores = [float(dict(zip(rows[0].split(","), r.split(",")))["val_score"]) for r in rows[1:]]
    assert best["best_score"] == pytest.approx(min(scores))
    # a second call finds the run complete and trains nothing
    again = train(task, train_set, val_set, p.train, run, progress=False, log=lambda m: None)
    assert again.epochs_run == 0 and again.resumed_from == (2, 0)


def test_killed_run_resumes_to_the_same_weights(tmp_path):
    p, task, train_set, val_set = _setup()
    train(task, train_set, val_set, p.train, tmp_path / "whole", progress=False, log=lambda m: None)
    with pytest.raises(TrainingInterrupted):  # killed after step 3 of 6; last.pt holds step 2 (checkpoint_every=2)
        train(task, train_set, val_set, p.train, tmp_path / "killed", progress=False, log=lambda m: None,
              stop_after_steps=3)
    assert load_checkpoint(tmp_path / "killed" / "last.pt")["step_in_epoch"] == 2
    resumed = train(task, train_set, val_set, p.train, tmp_path / "killed", progress=False, log=lambda m: None)
    assert resumed.resumed_from == (0, 2)
    a, b = _weights(tmp_path / "whole"), _weights(tmp_path / "killed")
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)
    # the same run, another seed: different weights (the comparison above can fail)
    p2, task2, train2, val2 = _setup(seed=1)
    train(task2, train2, val2, p2.train, tmp_path / "other", progress=False, log=lambda m: None)
    c = _weights(tmp_path / "other")
    assert not all(torch.equal(a[k], c[k]) for k in a)


def test_resuming_with_other_options_is_refused(tmp_path):
    p, task, train_set, val_set = _setup()
    with pytest.raises(TrainingInterrupted):
        train(task, train_set, val_set, p.train, tmp_path / "run", progress=False, log=lambda m: None,
              stop_after_steps=2)
    p2, task2, train2, val2 = _setup(lr=5e-4)
    with pytest.raises(CheckpointError, match=r"holds a run made with other options \(train: "):
        train(task2, train2, val2, p2.train, tmp_path / "run", progress=False, log=lambda m: None)


def test_init_starts_from_a_checkpoints_weights_and_the_contact_form_is_recorded(tmp_path):
    p, task, train_set, val_set = _setup()
    train(task, train_set, val_set, p.train, tmp_path / "first", progress=False, log=lambda m: None)
    start = _weights(tmp_path / "first")
    p2 = rgb2uv_preset("tiny", contact_loss="bce", contact_pos_weight=5.0)
    task2 = RGB2UVTask(p2.net, p2.weights, preset="tiny", init=tmp_path / "first" / "last.pt")
    model = task2.build_model()
    assert all(torch.equal(model.state_dict()[k], start[k]) for k in start)
    assert not all(torch.equal(RGB2UVTask(p.net).build_model().state_dict()[k], start[k]) for k in start)
    with pytest.raises(TrainingInterrupted):
        train(task2, train_set, val_set, p2.train, tmp_path / "tuned", progress=False, log=lambda m: None,
              stop_after_steps=2)
    record = load_checkpoint(tmp_path / "tuned" / "last.pt")["config"]["task"]
    assert record["weights"]["contact_form"] == "bce" and record["weights"]["contact_pos_weight"] == 5.0
    assert record["init"].endswith("last.pt")
    # a network of other options is refused
    p3 = rgb2uv_preset("cpu")
    with pytest.raises(ValueError, match="--init: .* other options"):
        RGB2UVTask(p3.net, init=tmp_path / "first" / "last.pt").build_model()


def test_learning_rate_schedule_is_the_papers():
    cfg = rgb2uv_preset("paper").train
    assert [lr_at(cfg, e) for e in (0, 19, 20, 39, 40, 60, 79)] == pytest.approx(
        [1e-4, 1e-4, 1e-5, 1e-5, 1e-6, 1e-7, 1e-7])
    assert rgb2uv_preset("paper").net.backbone == "resnet50" and cfg.batch_size == 64 and cfg.epochs == 80


def _cli(*args, **kw):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run([sys.executable, "-m", "uvmodel", *args], capture_output=True, text=True, env=env,
                          cwd=REPO, **kw)


@pytest.mark.slow
def test_train_then_predict_then_evaluate(tmp_path):
    run = tmp_path / "run"
    res = _cli("train", "rgb2uv", "--data", str(DEMO), "--out", str(run), "--preset", "tiny")
    assert res.returncode == 0, res.stderr[-2000:]
    assert "not a held-out score" in res.stderr
    pred, maps = tmp_path / "pred.npz", tmp_path / "maps.npz"
    res = _cli("predict", "--checkpoint", str(run / "best.pt"), "--data", str(DEMO), "--out", str(pred),
               "--save-maps", str(maps))
    assert res.returncode == 0, res.stderr[-2000:]
    record = json.loads((tmp_path / "pred.json").read_text())
    assert record["root"] == "object" and len(record["checkpoint_sha256"]) == 64 and record["n_samples"] == 105
    from graspeval.io.schema import read_hand_set

    hs = read_hand_set(pred)
    assert len(hs.sample_id) == 105 and hs.contact is not None and np.isfinite(hs.hand_verts).all()
    with np.load(maps, allow_pickle=False) as m:
        assert m["uv"].shape == (105, 3, 16, 16) and m["texture"].dtype == np.uint8
        assert float(m["contact_threshold"]) == record["contact_threshold"] and 0 < record["contact_threshold"] < 1
    res = subprocess.run([sys.executable, "-c", "from graspeval.cli import main; main()", "evaluate", str(pred),
                          "--gt", str(DEMO / "gt.npz"), "--out", str(tmp_path / "eval"), "--no-sim",
                          "--no-progress"], capture_output=True, text=True, cwd=REPO,
                         env={**os.environ, "PYTHONPATH": str(REPO)})
    assert res.returncode == 0, res.stderr[-2000:]
    metrics = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    assert json.dumps(metrics).count("mpjpe") > 0
    # the gt root mode is recorded and differs in the absolute position only
    res = _cli("predict", "--checkpoint", str(run / "best.pt"), "--data", str(DEMO), "--out",
               str(tmp_path / "pred_gt.npz"), "--root", "gt")
    assert res.returncode == 0 and json.loads((tmp_path / "pred_gt.json").read_text())["root"] == "gt"


def test_cli_user_mistakes_exit_2_without_traceback(tmp_path):
    res = _cli("train", "rgb2uv", "--data", str(tmp_path), "--out", str(tmp_path / "r"), "--preset", "tiny")
    assert res.returncode == 2 and "is not a dataset folder" in res.stderr and "Traceback" not in res.stderr
    res = _cli("train", "rgb2uv", "--data", str(DEMO), "--out", str(tmp_path / "r"), "--preset", "huge")
    assert res.returncode == 2 and "--preset: expected one of paper, cpu, tiny" in res.stderr
    (tmp_path / "evil.pt").write_bytes(b"not a checkpoint")
    res = _cli("predict", "--checkpoint", str(tmp_path / "evil.pt"), "--data", str(DEMO), "--out",
               str(tmp_path / "p.npz"))
    assert res.returncode == 2 and "not a uvmodel checkpoint" in res.stderr and "Traceback" not in res.stderr


@pytest.mark.slow
def test_two_ddp_processes_on_cpu(tmp_path):
    """torchrun with 2 CPU processes (gloo): one run folder, world size 2 recorded, each process half the data."""
    run = tmp_path / "ddp"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2", "-m", "uvmodel",
           "train", "rgb2uv", "--data", str(DEMO), "--out", str(run), "--preset", "tiny"]
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=REPO, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    ckpt = load_checkpoint(run / "last.pt", "rgb2uv")
    assert ckpt["config"]["world_size"] == 2 and ckpt["epoch"] == 2
    assert len((run / "history.csv").read_text().splitlines()) == 3
