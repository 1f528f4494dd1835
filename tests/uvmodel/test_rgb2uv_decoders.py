"""RGB2UV's three decoders: what each loss term reaches (exact zeros), the shared-trunk option, the committed
checkpoint (shared trunk) still loading, and the contact decision threshold kept in checkpoints."""

from __future__ import annotations

from dataclasses import asdict, replace
from pathlib import Path

import pytest
import torch

from uvmodel.nets.rgb2uv import RGB2UV, RGB2UVConfig
from uvmodel.train import losses
from uvmodel.train.presets import rgb2uv_preset
from uvmodel.train.rgb2uv_task import LossWeights, RGB2UVTask, contact_term

DEMO = Path("assets/demo")
CFG = RGB2UVConfig("resnet18", 64, 16, (8, 8, 8))


def _grads(module: torch.nn.Module) -> list[torch.Tensor | None]:
    return [p.grad for p in module.parameters()]


def _all_zero(module) -> bool:
    """No parameter of ``module`` got a gradient, or every gradient is exactly zero."""
    return all(g is None or not bool(g.any()) for g in _grads(module))


def _any_nonzero(module) -> bool:
    return any(g is not None and bool(g.any()) for g in _grads(module))


def _contact_batch(B=2, R=16, seed=0):
    g = torch.Generator().manual_seed(seed)
    M_con = (torch.rand(B, 1, R, R, generator=g) > 0.9).float()
    return torch.rand(B, 3, 64, 64, generator=g), torch.rand(B, 3, generator=g), M_con, torch.ones(1, 1, R, R)


@pytest.mark.parametrize("form", ["l1", "bce", "dice", "bce+dice"])
def test_the_contact_loss_reaches_only_the_contact_decoder_and_the_encoder(form):
    torch.manual_seed(0)
    net = RGB2UV(CFG)
    assert CFG.decoders == "separate"
    image, hint, M_con, M = _contact_batch()
    out = net(image, hint)
    contact_term(out.contact_logits, M_con, M.expand(2, 1, 16, 16), LossWeights(contact_form=form)).backward()
    assert _all_zero(net.uv_branch) and _all_zero(net.texture_branch) and _all_zero(net.root_head)
    assert _any_nonzero(net.contact_branch) and _any_nonzero(net.encoder)
    # the P decoder's own loss, for contrast, reaches it (and not the contact decoder)
    net.zero_grad(set_to_none=True)
    losses.uv_loss(net(image, hint).uv, torch.zeros(2, 3, 16, 16), M.expand(2, 1, 16, 16)).backward()
    assert _any_nonzero(net.uv_branch) and _all_zero(net.contact_branch)


def test_with_the_shared_trunk_the_contact_loss_moves_the_coordinate_decoder():
    torch.manual_seed(0)
    net = RGB2UV(replace(CFG, decoders="shared"))
    image, hint, M_con, M = _contact_batch()
    contact_term(net(image, hint).contact_logits, M_con, M, LossWeights(contact_form="bce")).backward()
    assert _any_nonzero(net.decoder) and _all_zero(net.uv_head) and _all_zero(net.texture_head)


def test_three_decoders_have_their_own_skips_and_weights():
    net = RGB2UV(CFG)
    names = {k.split(".")[0] for k in net.state_dict()}
    assert {"uv_branch", "contact_branch", "texture_branch", "encoder", "root_head"} <= names
    assert "decoder" not in names
    for branch in (net.uv_branch, net.contact_branch, net.texture_branch):
        assert branch.decoder.skips == [3, 2, 1]  # every stage (R 4, 8, 16) gets the encoder stage of its size
    assert net.uv_branch.decoder.blocks[0][0].weight.data_ptr() != net.contact_branch.decoder.blocks[0][0].weight.data_ptr()
    with pytest.raises(ValueError, match="decoders: expected one of"):
        RGB2UVConfig(decoders="two")


def test_committed_checkpoint_has_three_decoders_and_its_validation_threshold():
    from uvmodel.infer.predict import load_rgb2uv

    model, ckpt = load_rgb2uv("assets/models/rgb2uv_cpu.pt")
    net = ckpt["config"]["task"]["net"]
    assert net["decoders"] == "separate" and net["encoder_stages"] == 4 and net["coordinate_resolution"] == 32
    assert model.contact_threshold == 0.75  # chosen on the validation split, stored in the file
    with torch.no_grad():
        out = model(torch.rand(1, 3, 64, 64), torch.tensor([[0.0, 0.0, 0.5]]))
    assert out.uv.shape == (1, 3, 128, 128) and torch.isfinite(out.uv).all()
    # the presets' networks are the paper's three decoders
    assert all(rgb2uv_preset(n).net.decoders == "separate" for n in ("paper", "cpu", "tiny"))
    assert rgb2uv_preset("tiny", decoders="shared").net.decoders == "shared"


def test_a_checkpoint_written_before_the_decoders_option_loads_as_the_shared_trunk(tmp_path):
    """A stored config without "decoders" (the first committed file's) means the shared trunk it was made with."""
    from dataclasses import asdict

    from uvmodel.checkpoint import save_checkpoint
    from uvmodel.infer.predict import load_rgb2uv
    from uvmodel.nets.rgb2uv import RGB2UV

    cfg = rgb2uv_preset("tiny", decoders="shared").net
    torch.manual_seed(0)
    state = RGB2UV(cfg).state_dict()
    record = {k: v for k, v in asdict(cfg).items() if k != "decoders"}
    save_checkpoint(tmp_path / "old.pt", kind="rgb2uv", config={"task": {"net": record}}, model=state)
    model, _ = load_rgb2uv(tmp_path / "old.pt")
    assert model.config.decoders == "shared" and hasattr(model, "decoder") and model.contact_threshold == 0.5


def _demo_batch(p):
    from uvmodel.train.commands import rgb2uv_datasets

    task = RGB2UVTask(p.net, p.weights, preset="tiny")
    train_set, _ = rgb2uv_datasets(p.net, None, DEMO, DEMO, 0, task.mapper)
    return task, torch.utils.data.default_collate([train_set[i] for i in range(2)])


@pytest.mark.parametrize("geometry", ["detached", "attached"])
def test_the_texture_loss_on_a_detached_map_trains_only_the_texture(geometry):
    """L_texture alone (every other weight 0): on the detached map no gradient reaches the P decoder; on the
    attached map (the paper's render of P_hat) it does. Either way it reaches the texture decoder."""
    zero = dict(uv=0.0, grad=0.0, contact=0.0, verts=0.0, root=0.0, texture=1.0)
    p = rgb2uv_preset("tiny", texture_geometry=geometry)
    p = replace(p, weights=replace(p.weights, **zero))
    task, batch = _demo_batch(p)
    torch.manual_seed(0)
    model = task.build_model()
    total, parts = task.loss(model, batch)
    assert parts["texture"] > 0
    total.backward()
    assert _any_nonzero(model.texture_branch) and _all_zero(model.contact_branch)
    assert _all_zero(model.uv_branch) == (geometry == "detached")


def test_interpolated_contact_target_is_the_labels_over_the_atlas():
    p = rgb2uv_preset("tiny", contact_target="interpolated")
    task, batch = _demo_batch(p)
    from uvmodel.train.rgb2uv_task import contact_target

    target = contact_target(task.mapper, batch, p.weights)
    assert target.shape == batch["M_con"].shape and float(target.max()) == pytest.approx(1.0)
    assert bool(((target > 0) | (batch["M_con"] == 0)).all())  # covers every M_con texel, and more
    assert float(target.sum()) > float(batch["M_con"].sum())
    assert torch.equal(contact_target(task.mapper, batch, LossWeights()), batch["M_con"])


def test_the_contact_threshold_chosen_on_validation_is_kept_in_the_checkpoints(tmp_path):
    from uvmodel.checkpoint import load_checkpoint, save_checkpoint
    from uvmodel.infer.predict import load_rgb2uv
    from uvmodel.train.commands import rgb2uv_datasets
    from uvmodel.train.loop import train
    from uvmodel.train.rgb2uv_task import CONTACT_THRESHOLDS

    p = rgb2uv_preset("tiny", contact_loss="bce")
    task = RGB2UVTask(p.net, p.weights, preset="tiny")
    train_set, val_set = rgb2uv_datasets(p.net, p.augment, DEMO, DEMO, 0, task.mapper)
    val_set = torch.utils.data.Subset(val_set, [0, 1, 2, 3])
    train(task, train_set, val_set, replace(p.train, epochs=1), tmp_path / "run", progress=False, log=lambda m: None)
    best = load_checkpoint(tmp_path / "run" / "best.pt", "rgb2uv")
    last = load_checkpoint(tmp_path / "run" / "last.pt", "rgb2uv")
    assert best["contact_threshold"] in CONTACT_THRESHOLDS and last["contact_threshold"] == best["contact_threshold"]
    rows = (tmp_path / "run" / "history.csv").read_text().splitlines()
    assert {"val_contact_threshold", "val_contact_iou_05"} <= set(rows[0].split(","))
    model, _ = load_rgb2uv(tmp_path / "run" / "best.pt")
    assert model.contact_threshold == best["contact_threshold"]
    # predict decodes at the model's threshold: a threshold of 1 + eps marks no vertex
    save_checkpoint(tmp_path / "m.pt", kind="rgb2uv", config={"task": {"net": asdict(p.net)}},
                    model=model.state_dict(), contact_threshold=1.01)
    strict, _ = load_rgb2uv(tmp_path / "m.pt")
    from uvmodel.infer.predict import predict_dataset
    from uvmodel.uv import DataConfig, HandObjectDataset, SynthReader

    ds = HandObjectDataset(SynthReader(DEMO), DataConfig(image_size=64, uv_resolution=16, texture_target=False))
    assert not predict_dataset(strict, ds, "object", indices=[0, 1])[3].contact.any()
