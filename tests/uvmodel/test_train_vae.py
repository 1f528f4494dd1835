"""GraspVAE and Hand Only on the tiny preset: from ground truth plus noise and from RGB2UV's saved maps,
resume, the recorded data, the CLI's user mistakes."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from tiny_maps import write_tiny_maps
from uvmodel.checkpoint import CheckpointError, load_checkpoint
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
    sub = write_tiny_maps(tmp_path, 12)  # the maps decide the samples: the 12 predicted ones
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


def test_maps_of_another_resolution_and_their_contact_threshold(tmp_path):
    """A VAE reads an RGB2UV of another R (its maps carried through the mesh) and takes the contact region at
    the threshold the maps file records (the RGB2UV checkpoint's, chosen on its validation split)."""
    from uvmodel.train.graspvae_task import VAEDataset
    from uvmodel.uv import SynthReader, UVMapper
    from uvmodel.uv.maps_file import load_maps

    maps = load_maps(write_tiny_maps(tmp_path, 2))  # R 16, as the tiny RGB2UV
    assert float(maps["contact_threshold"]) == 0.5  # the untrained network's (no validation yet)
    reader, mapper = SynthReader(DEMO), UVMapper("openhand-right", 8)
    regions = {}
    for threshold in (0.0, 1.01):
        item = VAEDataset(reader, mapper, 64, maps={**maps, "contact_threshold": np.asarray(threshold)})[0]
        assert item["maps_in"].shape == (4, 8, 8) and int(item["maps_in"].shape[-1]) == mapper.resolution
        regions[threshold] = item["region"]
    assert bool(regions[0.0].all()) and not bool(regions[1.01].any())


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


def test_refine_lowers_penetration_and_hand_only_decodes_without_steps(tmp_path):
    """`refine_batch` on tiny models: with a large learning rate L_pene + L_KL falls along the trajectory; a
    stopped sample keeps its latent; Hand Only takes no step; the CLI writes the file and its records."""
    import json

    from uvmodel.infer.refine import RefineConfig, load_vae, refine_batch
    from uvmodel.train.commands import vae_datasets
    from uvmodel.train.presets import vae_preset

    for kind in ("graspvae", "handonly"):
        run_train_vae(kind, DEMO, None, None, None, tmp_path / kind, "tiny", **quiet)
    model, task, _ = load_vae(tmp_path / "graspvae" / "best.pt")
    p = vae_preset("tiny", True)
    ds, _ = vae_datasets(p, DEMO, None, None, None, 0.05, 0, task.mapper)
    batch = torch.utils.data.default_collate([ds[i] for i in range(6)])
    ids = list(batch["sample_id"])
    res = refine_batch(model, task, batch, RefineConfig(lr=0.05, max_steps=15, tol=0.0, region="all"), ids)
    first = {r[0]: r[2] for r in res.trajectory if r[1] == 0}
    last = {r[0]: r[2] for r in res.trajectory if r[1] == 15}
    assert sum(last.values()) < sum(first.values())  # the objective goes down
    assert res.verts.shape == (6, 1646, 3) and (res.steps == 15).all()
    still = refine_batch(model, task, batch, RefineConfig(lr=0.05, max_steps=15, tol=1e9, region="all"), ids)
    assert (still.steps == 1).all()  # one step measures the change, then every sample stops
    zero = refine_batch(model, task, batch, RefineConfig(max_steps=0), ids)
    assert (zero.steps == 0).all() and not np.allclose(still.verts, zero.verts)  # z_0 = mu, decoded as is
    with torch.no_grad():
        mean_mesh = task.decode_verts(model(batch["maps_in"], batch["object_points"], sample=False).uv,
                                      batch["K"], batch["root_hat"])
    assert np.allclose(zero.verts, mean_mesh.double().numpy(), atol=1e-6)
    ho, ho_task, _ = load_vae(tmp_path / "handonly" / "best.pt")
    res = refine_batch(ho, ho_task, batch, RefineConfig(lr=0.05, max_steps=15), ids)
    assert (res.steps == 0).all() and res.trajectory == []
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    maps = write_tiny_maps(tmp_path, 4)
    out = tmp_path / "ref" / "refined.npz"
    cmd = [sys.executable, "-m", "uvmodel", "refine", "--vae", str(tmp_path / "graspvae" / "best.pt"), "--maps",
           str(maps), "--data", str(DEMO), "--out", str(out), "--lr", "0.01", "--max-steps", "3", "--region", "all"]
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=REPO)
    assert res.returncode == 0, res.stderr[-2000:]
    record = json.loads((out.parent / "refine.json").read_text())
    assert record["settings"]["lr"] == 0.01 and record["n_samples"] == 4 and record["kind"] == "graspvae"
    rows = (out.parent / "trajectories.csv").read_text().splitlines()
    assert rows[0] == "sample_id,step,total,kl,pene_m,deepest_m,attract_m" and len(rows) == 1 + 4 * 4
    from graspeval.io.schema import read_hand_set

    assert len(read_hand_set(out).sample_id) == 4


def test_refine_proximity_region(tmp_path):
    """--region proximity: z_0's vertices within proximity_m of the object (or inside). At 1 m it holds every
    vertex (the same run as "all"); at 0 m only z_0's inside vertices, so step 0 is still the same loss."""
    from uvmodel.infer.refine import RefineConfig, load_vae, refine_batch
    from uvmodel.train.commands import vae_datasets
    from uvmodel.train.presets import vae_preset

    run_train_vae("graspvae", DEMO, None, None, None, tmp_path / "g", "tiny", **quiet)
    model, task, _ = load_vae(tmp_path / "g" / "best.pt")
    ds, _ = vae_datasets(vae_preset("tiny", True), DEMO, None, None, None, 0.05, 0, task.mapper)
    batch = torch.utils.data.default_collate([ds[i] for i in range(6)])
    ids = list(batch["sample_id"])
    z0 = refine_batch(model, task, batch, RefineConfig(max_steps=0), ids).verts
    batch["object_pose"][:, :3, 3] = torch.as_tensor(z0.mean(axis=1), dtype=batch["object_pose"].dtype)  # into the hand
    kw = dict(lr=0.05, max_steps=5, tol=0.0)
    every = refine_batch(model, task, batch, RefineConfig(region="all", **kw), ids)
    wide = refine_batch(model, task, batch, RefineConfig(region="proximity", proximity_m=1.0, **kw), ids)
    rows = lambda r: np.array([row[2:] for row in r.trajectory])  # noqa: E731
    assert np.allclose(every.verts, wide.verts, atol=1e-9) and np.allclose(rows(every), rows(wide), atol=1e-9)
    tight = refine_batch(model, task, batch, RefineConfig(region="proximity", proximity_m=0.0, **kw), ids)
    step0 = lambda r: np.array([row[2:] for row in r.trajectory if row[1] == 0])  # noqa: E731
    assert not np.allclose(rows(tight), rows(every), atol=1e-9)  # later steps differ: the region is smaller
    assert np.allclose(step0(tight), step0(every), atol=1e-9)
    assert (step0(every)[:, 2] > 0).sum() >= 3  # samples penetrate: the equality can fail
    with pytest.raises(ValueError, match="region: expected one of contact, proximity, all"):
        RefineConfig(region="near")


def test_refine_lbfgs_lowers_the_objective_and_keeps_stopped_samples(tmp_path):
    from uvmodel.infer.refine import RefineConfig, load_vae, refine_batch
    from uvmodel.train.commands import vae_datasets
    from uvmodel.train.presets import vae_preset

    run_train_vae("graspvae", DEMO, None, None, None, tmp_path / "g", "tiny", **quiet)
    model, task, _ = load_vae(tmp_path / "g" / "best.pt")
    ds, _ = vae_datasets(vae_preset("tiny", True), DEMO, None, None, None, 0.05, 0, task.mapper)
    batch = torch.utils.data.default_collate([ds[i] for i in range(4)])
    ids = list(batch["sample_id"])
    res = refine_batch(model, task, batch, RefineConfig(optimizer="lbfgs", lr=1.0, max_steps=5, tol=0.0,
                                                        region="all"), ids)
    first = np.array([r[2] for r in res.trajectory if r[1] == 0])
    last = np.array([r[2] for r in res.trajectory if r[1] == 5])
    assert (last < first).all()  # every sample's objective fell (L_KL of z_0 = mu is > 0)
    again = refine_batch(model, task, batch, RefineConfig(optimizer="lbfgs", lr=1.0, max_steps=5, tol=0.0,
                                                          region="all"), ids)
    assert np.array_equal(res.verts, again.verts)  # deterministic
    still = refine_batch(model, task, batch, RefineConfig(optimizer="lbfgs", lr=1.0, max_steps=5, tol=1e9,
                                                          region="all"), ids)
    zero = refine_batch(model, task, batch, RefineConfig(max_steps=0), ids)
    assert (still.steps == 1).all() and not np.allclose(still.verts, zero.verts)
