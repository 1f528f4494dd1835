"""GraspVAE and Hand Only on the tiny preset: from ground truth plus noise and from RGB2UV's saved maps,
resume, the recorded data, the CLI's user mistakes."""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
import torch

from uvmodel.train.checkpoint import CheckpointError, load_checkpoint
from uvmodel.train.commands import run_train_vae
from uvmodel.train.loop import TrainingInterrupted

DEMO = Path("assets/demo")
REPO = Path(__file__).resolve().parents[2]
quiet = dict(progress=False, log=lambda m: None)


@pytest.mark.parametrize("kind", ["graspvae", "handonly"])
def test_tiny_training_from_noisy_ground_truth(tmp_path, kind):
    summary = run_train_vae(kind, DEMO, None, None, None, tmp_path / "run", "tiny", **quiet)
    assert summary.epochs_run == 2 and summary.steps_run == 6
    header = (tmp_path / "run" / "history.csv").read_text().splitlines()[0].split(",")
    assert {"train_uv", "train_kl", "val_mpjpe_rr_cm", "val_pene_mm"} <= set(header)
    assert ("train_pene" in header) == (kind == "graspvae")  # Hand Only is trained without L_pene
    ckpt = load_checkpoint(tmp_path / "run" / "best.pt", kind)
    assert ckpt["config"]["task"]["net"]["conditioned"] == (kind == "graspvae")
    assert ckpt["config"]["task"]["data"] == {"maps": False, "noise": 0.02}


def test_resume_gives_the_same_weights_and_other_noise_is_refused(tmp_path):
    run_train_vae("graspvae", DEMO, None, None, None, tmp_path / "whole", "tiny", **quiet)
    with pytest.raises(TrainingInterrupted):
        run_train_vae("graspvae", DEMO, None, None, None, tmp_path / "killed", "tiny", stop_after_steps=3, **quiet)
    run_train_vae("graspvae", DEMO, None, None, None, tmp_path / "killed", "tiny", **quiet)
    a = load_checkpoint(tmp_path / "whole" / "last.pt")["model"]
    b = load_checkpoint(tmp_path / "killed" / "last.pt")["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    with pytest.raises(CheckpointError, match="other options"):
        run_train_vae("graspvae", DEMO, None, None, None, tmp_path / "killed", "tiny", noise=0.05, **quiet)


def test_training_on_rgb2uv_maps(tmp_path):
    """The paper's setting: the VAE reads RGB2UV's own predicted maps (`uvmodel predict --save-maps`)."""
    from uvmodel.infer.predict import load_rgb2uv, predict_dataset, write_prediction
    from uvmodel.nets.rgb2uv import RGB2UV
    from uvmodel.train.checkpoint import save_checkpoint
    from uvmodel.train.presets import rgb2uv_preset
    from uvmodel.uv import DataConfig, HandObjectDataset, SynthReader

    net = rgb2uv_preset("tiny").net
    torch.manual_seed(0)
    save_checkpoint(tmp_path / "r.pt", kind="rgb2uv", config={"task": {"net": asdict(net)}},
                    model=RGB2UV(net).state_dict())
    model, _ = load_rgb2uv(tmp_path / "r.pt")
    ds = HandObjectDataset(SynthReader(DEMO), DataConfig(image_size=64, uv_resolution=16, texture_target=False))
    ids, objs, poses, pred = predict_dataset(model, ds, "object", indices=range(12))
    write_prediction(tmp_path / "p.npz", ids, objs, poses, pred, "openhand-right", {}, maps=tmp_path / "maps.npz")
    # the maps decide the samples: the 12 predicted ones
    sub = tmp_path / "maps.npz"
    summary = run_train_vae("graspvae", DEMO, sub, None, None, tmp_path / "run", "tiny", batch_size=2,
                            epochs=1, **quiet)
    assert summary.steps_run == 3  # tiny caps an epoch at 3 steps; 12 samples in batches of 2 would be 6
    with np.load(sub) as m:
        arrays = {k: m[k] for k in m.files}
    arrays["sample_id"] = np.array(["nope"] + list(arrays["sample_id"][1:]))
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(ValueError, match="1 samples are not in the dataset folder \\(first 'nope'\\)"):
        run_train_vae("graspvae", DEMO, tmp_path / "bad.npz", None, None, tmp_path / "bad", "tiny", **quiet)
    assert load_checkpoint(tmp_path / "run" / "last.pt")["config"]["task"]["data"] == {"maps": True, "noise": None}


def test_cli_mistakes_exit_2(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    res = subprocess.run([sys.executable, "-m", "uvmodel", "train", "graspvae", "--data", str(DEMO), "--maps",
                          str(tmp_path / "none.npz"), "--out", str(tmp_path / "r")], capture_output=True, text=True,
                         env=env, cwd=REPO)
    assert res.returncode == 2 and "--maps:" in res.stderr and "Traceback" not in res.stderr
    (tmp_path / "x.npz").write_bytes(b"")
    np.savez(tmp_path / "x.npz", a=np.zeros(2))
    res = subprocess.run([sys.executable, "-m", "uvmodel", "train", "handonly", "--data", str(DEMO), "--maps",
                          str(tmp_path / "x.npz"), "--out", str(tmp_path / "r"), "--preset", "tiny"],
                         capture_output=True, text=True, env=env, cwd=REPO)
    assert res.returncode == 2 and "not a `uvmodel predict --save-maps` file" in res.stderr
