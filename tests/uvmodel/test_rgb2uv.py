"""RGB2UV: output shapes per configuration, option checks, local backbone weights, the decode path on exact maps."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from uvmodel.nets.rgb2uv import RGB2UV, RGB2UVConfig, load_backbone_weights
from uvmodel.checkpoint import CheckpointError


@pytest.mark.parametrize("backbone,S,R", [("resnet18", 64, 32), ("resnet18", 64, 64), ("resnet34", 64, 16),
                                          ("resnet50", 64, 8)])
def test_output_shapes(backbone, S, R):
    torch.manual_seed(0)
    net = RGB2UV(RGB2UVConfig(backbone, S, R, (16, 16, 8, 8, 8)))
    out = net(torch.rand(2, 3, S, S), torch.tensor([[0.0, 0.1, 0.5], [0.2, -0.1, 0.4]]))
    assert out.uv.shape == (2, 3, R, R) and out.contact_logits.shape == (2, 1, R, R)
    assert out.texture.shape == (2, 3, R, R) and out.root_offset.shape == (2,)
    assert float(out.texture.detach().min()) >= 0 and float(out.texture.detach().max()) <= 1


@pytest.mark.parametrize("kwargs,message", [
    (dict(backbone="vgg16"), "backbone: expected one of"),
    (dict(root="wrist"), "root: expected one of"),
    (dict(image_size=100), "image_size: expected a multiple of 32"),
    (dict(image_size=64, uv_resolution=48), "uv_resolution: expected"),
    (dict(image_size=64, uv_resolution=2), "uv_resolution: expected"),
    (dict(image_size=64, uv_resolution=64, decoder_channels=(8, 8)), "decoder_channels: expected at least 5"),
    (dict(encoder_stages=3), "encoder_stages: expected 4 or 5"),
    (dict(contact_encoder_grad=1.5), "contact_encoder_grad: expected a factor in"),
    (dict(image_size=64, uv_resolution=64, decoder_channels=(8,) * 5, coordinate_resolution=48),
     "coordinate_resolution: expected a power of two from 4"),
    (dict(image_size=64, uv_resolution=64, decoder_channels=(8,) * 5, coordinate_resolution=2),
     "coordinate_resolution: expected a power of two"),
    (dict(image_size=64, uv_resolution=64, decoder_channels=(8,) * 5, coordinate_resolution=16, decoders="shared"),
     "coordinate_resolution: needs decoders='separate'"),
    (dict(contact_encoder_grad=0.1, decoders="shared"), "contact_encoder_grad: needs decoders='separate'"),
    (dict(image_size=72, encoder_stages=4), "image_size: expected a multiple of 16"),
    (dict(image_size=64, uv_resolution=4, encoder_stages=4), "uv_resolution: expected image_size / 16"),
])
def test_bad_options(kwargs, message):
    with pytest.raises(ValueError, match=message):
        RGB2UVConfig(**kwargs)


def test_encoder_cut_after_layer3():
    """encoder_stages=4: no layer4 (no parameter of it, none in the state dict), the bottleneck is layer3's
    stride-16 map, one decoder stage fewer for the same R, and the same output shapes."""
    torch.manual_seed(0)
    full = RGB2UV(RGB2UVConfig("resnet18", 64, 32, (16, 16, 8, 8)))
    cut = RGB2UV(RGB2UVConfig("resnet18", 64, 32, (16, 16, 8), encoder_stages=4))
    assert cut.config.n_stages == 3 and full.config.n_stages == 4
    assert not any(k.startswith("encoder.net.layer4") for k in cut.state_dict())
    assert any(k.startswith("encoder.net.layer4") for k in full.state_dict())
    assert cut.root_head[0].in_features == 256 + 3 and full.root_head[0].in_features == 512 + 3
    n_layer4 = sum(p.numel() for p in full.encoder.net.layer4.parameters())
    assert sum(p.numel() for p in cut.encoder.parameters()) == sum(p.numel() for p in full.encoder.parameters()) - n_layer4
    feats = cut.encoder(torch.rand(2, 3, 64, 64))
    assert [f.shape[-1] for f in feats] == [32, 16, 8, 4]
    out = cut(torch.rand(2, 3, 64, 64), torch.zeros(2, 3))
    assert out.uv.shape == (2, 3, 32, 32) and out.contact_logits.shape == (2, 1, 32, 32)
    # the first decoder stage (4 -> 8 texels) takes layer2's stride-8 map as its skip
    assert cut.uv_branch.decoder.skips == [2, 1, 0]


def test_coordinate_map_at_a_lower_resolution_is_upsampled_to_R():
    """coordinate_resolution = R / 4: the P decoder has two stages fewer and a texel embedding of its own side,
    its output is the bilinear upsampling of a (R / 4)-map to R (so constant over nothing finer), and the
    contact and texture maps keep R."""
    torch.manual_seed(0)
    net = RGB2UV(RGB2UVConfig("resnet18", 64, 32, (16, 16, 8, 8), encoder_stages=4, texel_channels=2,
                              coordinate_resolution=8))
    assert net.config.coordinate_stages == 1 and len(net.uv_branch.decoder.blocks) == 1
    assert len(net.contact_branch.decoder.blocks) == 3
    assert net.uv_branch.texel_embedding.shape[-1] == 8 and net.contact_branch.texel_embedding.shape[-1] == 32
    x, hint = torch.rand(2, 3, 64, 64), torch.zeros(2, 3)
    out = net(x, hint)
    assert out.uv.shape == (2, 3, 32, 32) and out.contact_logits.shape == (2, 1, 32, 32)
    feats = net.encoder((x - net.mean) / net.std)
    b = net.uv_branch
    low = b.head(torch.cat([b.decoder(feats), b.texel_embedding.expand(2, -1, -1, -1)], dim=1))
    assert low.shape[-1] == 8
    assert torch.allclose(out.uv, torch.nn.functional.interpolate(low, scale_factor=4, mode="bilinear",
                                                                  align_corners=False), atol=1e-6)


def test_contact_encoder_grad_scales_only_what_reaches_the_encoder():
    """contact_encoder_grad = g: same outputs; the contact term's gradient on the encoder is g times plain
    backpropagation's, on the contact decoder it is the whole gradient, and the other terms are untouched."""
    x, hint = torch.rand(2, 3, 64, 64), torch.zeros(2, 3)
    grads = {}
    for g in (1.0, 0.25):
        torch.manual_seed(0)
        net = RGB2UV(RGB2UVConfig("resnet18", 64, 16, (8, 8, 8), contact_encoder_grad=g))
        out = net(x, hint)
        for name, term in (("contact", out.contact_logits.square().mean()), ("uv", out.uv.square().mean())):
            net.zero_grad()
            term.backward(retain_graph=True)
            head = net.contact_branch.head[2].weight.grad
            grads[g, name] = (out.uv.detach().clone(), net.encoder.net.conv1.weight.grad.clone(),
                              None if head is None else head.clone())
    assert torch.equal(grads[1.0, "uv"][0], grads[0.25, "uv"][0])
    assert torch.allclose(grads[0.25, "contact"][1], 0.25 * grads[1.0, "contact"][1], rtol=1e-4, atol=1e-9)
    assert torch.allclose(grads[0.25, "contact"][2], grads[1.0, "contact"][2], rtol=1e-5)
    assert torch.allclose(grads[0.25, "uv"][1], grads[1.0, "uv"][1], rtol=1e-5)
    assert float(grads[1.0, "contact"][1].abs().max()) > 0


def test_bad_input_shape_is_named():
    net = RGB2UV(RGB2UVConfig("resnet18", 64, 16, (8, 8, 8)))
    with pytest.raises(ValueError, match=r"image: expected shape \(B, 3, 64, 64\)"):
        net(torch.rand(1, 3, 32, 32), torch.zeros(1, 3))


def test_backbone_weights_from_a_local_file(tmp_path):
    import torchvision

    torch.manual_seed(1)
    resnet = torchvision.models.resnet18(weights=None)
    path = tmp_path / "resnet18.pth"
    torch.save(resnet.state_dict(), path)
    net = RGB2UV(RGB2UVConfig("resnet18", 64, 16, (8, 8, 8)))
    unused = load_backbone_weights(net, path)
    assert unused == ["fc.bias", "fc.weight"]
    assert torch.equal(net.encoder.net.layer4[1].conv2.weight, resnet.layer4[1].conv2.weight)
    cut = RGB2UV(RGB2UVConfig("resnet18", 64, 16, (8, 8), encoder_stages=4))
    unused = load_backbone_weights(cut, path)
    assert unused[:2] == ["fc.bias", "fc.weight"] and all(k.startswith("layer4.") for k in unused[2:]) and unused[2:]
    assert torch.equal(cut.encoder.net.layer3[1].conv2.weight, resnet.layer3[1].conv2.weight)
    torch.save(torchvision.models.resnet34(weights=None).state_dict(), tmp_path / "r34.pth")
    with pytest.raises(ValueError, match="not a resnet18 state dict"):
        load_backbone_weights(net, tmp_path / "r34.pth")


def test_decode_of_exact_maps_gives_the_mesh_back():
    """T^-1 of the ground-truth P (what a perfect network predicts) with the true wrist depth is the mesh,
    to the UV representation's round-trip error at R = 64 (0.57 mm mean in reports/benchmarks.md)."""
    from uvmodel.uv.decode import decode_hand
    from uvmodel.uv import DataConfig, HandObjectDataset, SynthReader

    ds = HandObjectDataset(SynthReader("assets/demo"), DataConfig(image_size=64, uv_resolution=64,
                                                                  texture_target=False))
    batch = torch.utils.data.default_collate([ds[i] for i in range(3)])
    logits = torch.where(batch["M_con"] > 0.5, 20.0, -20.0)
    hand = decode_hand(ds.mapper, batch["P"].double(), logits.double(), torch.zeros(3, dtype=torch.float64),
                       batch["K"].double(), 64, "gt", batch["object_centre"].double(), batch["root_depth"].double())
    err_mm = 1000 * (hand.verts - batch["verts"].double()).norm(dim=-1)
    assert float(err_mm.mean()) < 1.5 and float(err_mm.max()) < 15
    # contact read back from the exact mask: nearly every labelled vertex (thin triangles may miss texels)
    agree = (hand.contact == batch["contact"]).double().mean()
    assert float(agree) > 0.97
    # "object" mode adds the regressed offset to the object centre's depth
    off = batch["root_depth"].double() - batch["object_centre"][:, 2].double()
    obj = decode_hand(ds.mapper, batch["P"].double(), logits.double(), off, batch["K"].double(), 64, "object",
                      batch["object_centre"].double())
    assert torch.allclose(obj.verts, hand.verts, atol=1e-7)
    with pytest.raises(ValueError, match="root='gt' needs"):
        decode_hand(ds.mapper, batch["P"], logits, off.float(), batch["K"], 64, "gt", batch["object_centre"])


def test_checkpoint_that_would_run_code_is_refused(tmp_path):
    """A pickle whose unpickling calls os.system: refused with a clear message, and the code never runs."""
    import os

    from uvmodel.infer.predict import load_rgb2uv

    marker = tmp_path / "pwned"

    class Payload:
        def __reduce__(self):
            return os.system, (f"touch {marker}",)

    path = tmp_path / "evil.pt"
    torch.save({"format": "uvgrasp-checkpoint-1", "model": Payload()}, path)
    with pytest.raises(CheckpointError, match="refused"):
        load_rgb2uv(path)
    assert not marker.exists()
    np.save(tmp_path / "x.npy", np.zeros(3))
    with pytest.raises(CheckpointError, match="not a uvmodel checkpoint"):
        load_rgb2uv(tmp_path / "x.npy")
    with pytest.raises(CheckpointError, match="no such file"):
        load_rgb2uv(tmp_path / "missing.pt")


def test_python_entry_point_on_full_images(tmp_path):
    """load_rgb2uv + predict_images on a full demo image with K and the object's pose: the crop it makes
    equals the dataset's (same hand box), so the mesh equals `uvmodel predict`'s for that sample."""
    from PIL import Image

    from uvmodel.infer.predict import load_rgb2uv, predict_dataset, predict_images
    from uvmodel.checkpoint import save_checkpoint
    from uvmodel.uv import DataConfig, HandObjectDataset, SynthReader

    torch.manual_seed(0)
    cfg = RGB2UVConfig("resnet18", 64, 16, (8, 8, 8))
    net = RGB2UV(cfg)
    from dataclasses import asdict

    save_checkpoint(tmp_path / "m.pt", kind="rgb2uv", config={"task": {"net": asdict(cfg)}}, model=net.state_dict())
    model, _ = load_rgb2uv(tmp_path / "m.pt")
    reader = SynthReader("assets/demo")
    raw = reader.read(4)
    with np.load("assets/demo/labels/000004.npz") as lab:
        px = lab["hand_verts"] @ lab["K"].T
    px = px[:, :2] / px[:, 2:]
    box = np.array([[*px.min(0), *px.max(0)]])
    out = predict_images(model, np.asarray(Image.open("assets/demo/images/000004.jpg"))[None], raw.K[None],
                         [raw.object_id], raw.object_pose[None], hand_box=box)
    assert out.verts.shape == (1, 1646, 3) and out.joints.shape == (1, 21, 3) and out.contact.shape == (1, 1646)
    ds = HandObjectDataset(reader, DataConfig(image_size=64, uv_resolution=16, texture_target=False))
    _, _, _, ref = predict_dataset(model, ds, "object", indices=[4])
    assert np.allclose(out.verts, ref.verts, atol=2e-3)  # crops differ only by the box rule's rounding
    with pytest.raises(ValueError, match="expected K"):
        predict_images(model, np.zeros((1, 64, 64, 3), np.uint8), np.eye(3)[None], ["x", "y"], np.eye(4)[None])


def test_texture_contact_sheet_shows_the_predicted_texture_and_contact(tmp_path):
    """The sheet of scripts/rgb2uv_report.py: one row per sample, four panels; the texture panel coloured from the
    maps file on the atlas; the contact panel yellow where prediction and truth agree on contact, green where only
    the truth has it (here the true hands, predicted contact = the truth on sample 17, none on sample 1)."""
    from PIL import Image

    from graspeval.io.schema import read_hand_set, write_hand_set
    from tiny_maps import DEMO, write_tiny_maps
    from uvmodel.infer.pictures import write_texture_contact_sheet

    maps = write_tiny_maps(tmp_path, 18)
    gt = read_hand_set(DEMO / "gt.npz")
    rows = [list(gt.sample_id).index(s) for s in ("000017", "000001")]
    said = gt.contact[rows].copy()
    said[1] = False
    write_hand_set(tmp_path / "hands.npz", sample_id=gt.sample_id[rows], hand_verts=gt.hand_verts[rows],
                   hand_model=str(gt.hand_model), object_id=gt.object_id[rows], object_pose=gt.object_pose[rows],
                   contact=said)
    out = write_texture_contact_sheet(DEMO, tmp_path / "hands.npz", maps, tmp_path / "sheet.png",
                                      ["000017", "000001"], size=96)
    sheet = np.asarray(Image.open(out).convert("RGB")).astype(int)
    assert sheet.shape == (192, 384, 3)
    assert (np.abs(sheet[:96, 192:288] - 64).sum(-1) > 0).mean() > 0.2  # atlas texels are not the grey background
    r, g, b = (sheet[..., 288:384, c] for c in range(3))
    yellow, green = (r > b + 60) & (g > b + 60), (g > r + 30) & (g > b + 30)
    assert yellow[:96].any() and not green[:96].any()
    assert green[96:].any() and not yellow[96:].any()
