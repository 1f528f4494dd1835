"""GraspVAE / Hand Only modules and the KL and penetration losses (GraspVAE issue, first part)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from uvmodel.nets.graspvae import GraspVAE, GraspVAEConfig, PointNet
from uvmodel.train import losses


@pytest.mark.parametrize("R,conditioned,with_contact", [(32, True, False), (64, False, True), (16, True, True)])
def test_shapes(R, conditioned, with_contact):
    torch.manual_seed(0)
    cfg = GraspVAEConfig(uv_resolution=R, latent=16, conditioned=conditioned, with_contact=with_contact,
                         decoder_channels=(16, 8, 8, 8))
    net = GraspVAE(cfg)
    maps = torch.rand(2, cfg.in_channels, R, R)
    pts = torch.rand(2, 50, 3) * 0.1 if conditioned else None
    out = net(maps, pts)
    assert out.uv.shape == (2, 3, R, R) and out.mu.shape == (2, 16) and out.z.shape == (2, 16)
    det = net(maps, pts, sample=False)
    assert torch.equal(det.z, det.mu)
    if conditioned:
        with pytest.raises(ValueError, match="needs the object's points"):
            net(maps, None)
    else:
        assert net.pointnet is None


def test_pointnet_is_order_invariant():
    torch.manual_seed(0)
    net = PointNet(32)
    pts = torch.rand(1, 40, 3)
    perm = pts[:, torch.randperm(40)]
    assert torch.allclose(net(pts), net(perm), atol=1e-6)


def test_bad_options_and_shapes():
    with pytest.raises(ValueError, match="multiple of 8"):
        GraspVAEConfig(uv_resolution=30)
    net = GraspVAE(GraspVAEConfig(uv_resolution=16, latent=8, conditioned=False, decoder_channels=(8, 8, 8, 8)))
    with pytest.raises(ValueError, match=r"maps: expected shape \(B, 4, 16, 16\)"):
        net(torch.rand(1, 3, 16, 16))


def test_kl_loss_known_values_and_gradcheck():
    mu = torch.zeros(3, 4, dtype=torch.float64)
    assert losses.kl_loss(mu, torch.zeros_like(mu)).item() == 0.0
    assert losses.kl_loss(mu + 1.0, torch.zeros_like(mu)).item() == pytest.approx(0.5 * 4)
    x = torch.rand(2, 3, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda m: losses.kl_loss(m, m * 0.3), (x,))


def test_penetration_loss_mean_inside_depth_and_region():
    sdf = torch.tensor([[-0.002, -0.004, 0.01, 0.0], [0.01, 0.02, 0.03, 0.04]], dtype=torch.float64)
    # sample 0: inside vertices at 2 and 4 mm -> 3 mm; sample 1: none inside -> 0
    assert losses.penetration_loss(sdf).item() == pytest.approx(0.5 * 0.003)
    region = torch.tensor([[True, False, True, True], [True] * 4])
    assert losses.penetration_loss(sdf, region).item() == pytest.approx(0.5 * 0.002)
    x = (sdf - 0.001).requires_grad_(True)  # no value exactly at 0 (the kink)
    assert torch.autograd.gradcheck(lambda s: losses.penetration_loss(s), (x,))


def test_penetration_loss_from_the_sdf_grid_agrees_with_graspeval_pd():
    """The SDF grid lookup (what L_pene differentiates) against graspeval's exact depth on the same meshes:
    the deepest inside vertex's depth agrees with graspeval's PD within the grid's interpolation error."""
    from graspeval.assets.objects import ObjectLibrary
    from graspeval.metrics import ObjectGeometry, penetration_depth
    from uvmodel.data.sdf import SDFConfig, compute_sdf_grid, sdf_lookup

    obj = ObjectLibrary().get("061_foam_brick")
    centre = obj.vertices.mean(axis=0)
    grid = compute_sdf_grid(obj.vertices, obj.faces, SDFConfig(resolution=48, n_surface_samples=20_000))
    rng = np.random.default_rng(0)
    # points around the brick's centre: some inside at various depths, some outside
    pts = centre + rng.uniform(-0.05, 0.05, size=(200, 3))
    values = sdf_lookup(grid.to_torch(torch.float64), torch.as_tensor(pts[None]))[0]
    inside = (values < 0).numpy()
    assert 20 < inside.sum() < 190
    pd_m, exact_inside = penetration_depth(pts, ObjectGeometry(obj.vertices, obj.faces))
    assert np.mean(exact_inside == inside) > 0.97  # the grid's inside test matches graspeval's winding number
    assert float(np.max(-values.numpy())) == pytest.approx(pd_m, abs=2e-3)  # deepest vertex: PD


def test_region_lookup_equals_the_masked_whole_hand_lookup_and_its_gradient():
    """object_sdf_values with a region looks up only the region's vertices; L_pene and its gradient are those of
    the whole-hand lookup masked by the region."""
    from uvmodel.train.graspvae_task import VAETask
    from uvmodel.train.presets import vae_preset

    p = vae_preset("tiny", True)
    task = VAETask(p.net, p.image_size)
    gen = torch.Generator().manual_seed(0)
    B, V = 3, 50
    pose = torch.eye(4, dtype=torch.float64).repeat(B, 1, 1)
    pose[:, :3, 3] = torch.tensor([0.0, 0.0, 0.5], dtype=torch.float64)
    ids = ["003_cracker_box", "011_banana", "003_cracker_box"]
    verts = (pose[:, None, :3, 3] + 0.06 * (torch.rand(B, V, 3, generator=gen, dtype=torch.float64) - 0.5))
    region = torch.rand(B, V, generator=gen) < 0.3
    a = verts.clone().requires_grad_(True)
    whole = task.object_sdf_values(a, pose, ids)
    la = losses.penetration_loss(whole, region)
    la.backward()
    b = verts.clone().requires_grad_(True)
    part = task.object_sdf_values(b, pose, ids, region)
    lb = losses.penetration_loss(part, region)
    lb.backward()
    assert torch.equal(part[region], whole[region]) and torch.isinf(part[~region]).all()
    assert (whole < 0).any() and la.item() > 0  # some vertices are inside: the comparison can fail
    assert lb.item() == pytest.approx(la.item(), abs=1e-15)
    assert torch.allclose(a.grad, b.grad, atol=1e-15)


def test_residual_centroid_is_translation_equivariant_and_needs_its_offset():
    """residual "centroid": moving P_hat by a constant inside the atlas mask moves the decoded map by that constant
    (the latent does not change); without the option the same shift changes the latent."""
    torch.manual_seed(0)
    R = 16
    M = (torch.rand(1, 1, R, R) > 0.4).float().expand(2, 1, R, R)
    P = torch.rand(2, 3, R, R) * M
    shift = torch.tensor([0.2, -0.1, 0.05]).view(1, 3, 1, 1)
    for centre in (True, False):
        net = GraspVAE(GraspVAEConfig(uv_resolution=R, latent=8, conditioned=False, decoder_channels=(8, 8, 8, 8),
                                      residual="centroid" if centre else "none")).eval()
        a = net(torch.cat([P, M], 1), sample=False)
        b = net(torch.cat([(P + shift) * M, M], 1), sample=False)
        if centre:
            assert torch.allclose(a.mu, b.mu, atol=1e-5)
            assert torch.allclose(b.uv - a.uv, shift.expand_as(a.uv), atol=1e-5)
            c = net.offset(torch.cat([P, M], 1))
            assert torch.allclose(c[:, :, 0, 0], (P * M).sum((2, 3)) / M.sum((2, 3)))
            with pytest.raises(ValueError, match="offset: residual 'centroid'"):
                net.decode(a.mu, None)
        else:
            assert net.offset(torch.cat([P, M], 1)) is None
            assert not torch.allclose(a.mu, b.mu, atol=1e-3)


def test_residual_map_starts_as_the_identity_and_learns_a_correction():
    """residual "map": the untrained network returns P_hat exactly; 20 optimiser steps move it towards a target
    (0.1 away: the error falls by at least 40 %)."""
    torch.manual_seed(0)
    R = 16
    net = GraspVAE(GraspVAEConfig(uv_resolution=R, latent=8, conditioned=False, decoder_channels=(8, 8, 8, 8),
                                  residual="map"))
    maps = torch.cat([torch.rand(2, 3, R, R), torch.ones(2, 1, R, R)], 1)
    out = net(maps)
    assert torch.equal(out.uv, maps[:, :3])
    target = maps[:, :3] + 0.1
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    for _ in range(20):
        opt.zero_grad()
        (net(maps).uv - target).abs().mean().backward()
        opt.step()
    assert float((net(maps, sample=False).uv - target).abs().mean().detach()) < 0.06
    with pytest.raises(ValueError, match="residual: expected one of none, centroid, map"):
        GraspVAEConfig(residual="skip")


def test_kl_weight_reaches_the_task_and_its_recorded_config(tmp_path, monkeypatch):
    """train handonly --kl-weight: the task's weights (what the run's config records, and what a resume is
    compared with) carry it; without it the preset's. The loop itself is replaced: its recording and resume
    checks are tested with the pose-noise run (tests/uvmodel/test_pose_noise.py)."""
    from types import SimpleNamespace

    from typer.testing import CliRunner

    import uvmodel.train.commands as commands
    from uvmodel.cli import app
    from uvmodel.train.presets import vae_preset

    seen = []

    def fake_train(task, train_set, val_set, config, out, **kw):
        seen.append(task.config_record())
        return SimpleNamespace(epochs_run=0, steps_run=0, seconds=0.0, best_score=float("nan"))

    monkeypatch.setattr(commands, "train", fake_train)
    for extra in (["--kl-weight", "1e-4"], []):
        result = CliRunner().invoke(app, ["train", "handonly", "--data", "assets/demo", "--out", str(tmp_path / "r"),
                                          "--preset", "tiny", *extra])
        assert result.exit_code == 0, result.output
    assert seen[0]["weights"]["kl"] == 1e-4 and seen[0]["net"]["residual"] == "none"
    assert seen[1]["weights"]["kl"] == vae_preset("tiny", False).weights.kl == 1e-3
    assert vae_preset("cpu", True).weights.kl == 1e-4 and vae_preset("cpu", True).net.residual == "map"
    with pytest.raises(ValueError, match="--kl-weight: expected >= 0"):
        commands.run_train_vae("handonly", "assets/demo", None, None, None, tmp_path / "x", "tiny", kl_weight=-1.0)


def test_predict_maps_resolution_equals_resampling_the_full_maps(tmp_path):
    """predict_dataset(maps_resolution=8): each batch's maps carried through the mesh equal the whole file at the
    network's R carried by resample_maps afterwards; the hands themselves do not change."""
    from pathlib import Path

    from tiny_maps import write_tiny_maps
    from uvmodel.infer.predict import load_rgb2uv, predict_dataset
    from uvmodel.uv import DataConfig, HandObjectDataset, SynthReader
    from uvmodel.uv.mapper import UVMapper
    from uvmodel.uv.maps_file import resample_maps

    write_tiny_maps(tmp_path, 1)

    model, _ = load_rgb2uv(tmp_path / "r.pt")
    ds = HandObjectDataset(SynthReader(Path("assets/demo")), DataConfig(image_size=64, uv_resolution=16,
                                                                        texture_target=False))
    _, _, _, full = predict_dataset(model, ds, "object", batch_size=2, indices=range(3))
    _, _, _, low = predict_dataset(model, ds, "object", batch_size=2, indices=range(3), maps_resolution=8)
    assert low.uv.shape == (3, 3, 8, 8) and full.uv.shape == (3, 3, 16, 16)
    ref = resample_maps({"uv": full.uv, "contact_prob": full.contact_prob}, UVMapper("openhand-right", 8),
                        "openhand-right")
    assert np.allclose(low.uv, ref["uv"], atol=1e-6) and np.allclose(low.contact_prob, ref["contact_prob"], atol=1e-6)
    assert np.array_equal(low.verts, full.verts)


def test_predict_maps_resolution_needs_save_maps_and_a_valid_r(tmp_path):
    from uvmodel.infer.predict import run_predict

    for maps, r in ((None, 32), (tmp_path / "m.npz", 4)):
        with pytest.raises(ValueError, match="--maps-resolution: expected >= 8 and --save-maps"):
            run_predict("assets/models/rgb2uv_cpu.pt", "assets/demo", tmp_path / "p.npz", maps, None,
                        maps_resolution=r)
