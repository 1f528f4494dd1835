"""The RGB2UV losses: zero at the target, a known shift gives that shift, gradcheck in float64, bad shapes."""

from __future__ import annotations

import pytest
import torch

from uvmodel.train import losses


def _maps(B=2, C=3, R=6, seed=0, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    P = torch.rand(B, C, R, R, generator=g, dtype=dtype)
    M = (torch.rand(1, 1, R, R, generator=g) > 0.3).to(dtype).expand(B, 1, R, R).contiguous()
    return P, M


def test_uv_loss_zero_at_target_and_equals_a_known_shift():
    P, M = _maps()
    assert losses.uv_loss(P, P, M).item() == 0.0
    assert losses.uv_loss(P + 0.25, P, M).item() == pytest.approx(0.25, abs=1e-12)
    # texels outside M do not count: a change there leaves the loss at 0
    off = P + 5.0 * (1 - M)
    assert losses.uv_loss(off, P, M).item() == pytest.approx(0.0, abs=1e-12)


def test_gradient_loss_ignores_constant_shifts_and_sees_a_ramp():
    P, M = _maps()
    assert losses.gradient_loss(P + 0.7, P, M).item() == pytest.approx(0.0, abs=1e-12)
    R = P.shape[-1]
    ramp = torch.arange(R, dtype=P.dtype).view(1, 1, 1, R)  # +1 per column: |d/dx| = 1, d/dy = 0
    full = torch.ones_like(M)
    assert losses.gradient_loss(P + ramp, P, full).item() == pytest.approx(0.5, abs=1e-12)


def test_contact_loss_is_l1_of_the_sigmoid():
    logits = torch.tensor([[[[0.0, 100.0], [-100.0, 0.0]]]], dtype=torch.float64)
    target = torch.tensor([[[[1.0, 1.0], [0.0, 0.0]]]], dtype=torch.float64)
    M = torch.ones(1, 1, 2, 2, dtype=torch.float64)
    assert losses.contact_loss(logits, target, M).item() == pytest.approx((0.5 + 0 + 0 + 0.5) / 4, abs=1e-12)


def test_contact_bce_weights_the_contact_texels_and_ignores_texels_off_the_atlas():
    import math

    logits = torch.tensor([[[[0.0, 0.0], [0.0, 5.0]]]], dtype=torch.float64)
    target = torch.tensor([[[[1.0, 0.0], [0.0, 1.0]]]], dtype=torch.float64)
    M = torch.tensor([[[[1.0, 1.0], [1.0, 0.0]]]], dtype=torch.float64)  # the last texel is off the atlas
    # texels: contact at p = 0.5 (weight 4), no contact at p = 0.5, no contact at p = 0.5; mean over M's 3 texels
    expected = (4 * math.log(2) + math.log(2) + math.log(2)) / 3
    assert losses.contact_bce_loss(logits, target, M, pos_weight=4.0).item() == pytest.approx(expected, abs=1e-12)
    assert losses.contact_bce_loss(logits, target, M, pos_weight=1.0).item() == pytest.approx(math.log(2), abs=1e-12)
    # unlike the L1, predicting "no contact" everywhere costs more than the truth when contact is rare
    rare = torch.zeros(1, 1, 16, 16, dtype=torch.float64)
    rare[..., 3, 3] = 1.0
    full = torch.ones_like(rare)
    none = torch.full_like(rare, -8.0)
    truth = torch.where(rare > 0, 8.0, -8.0)
    assert losses.contact_bce_loss(none, rare, full, 10.0) > losses.contact_bce_loss(truth, rare, full, 10.0)
    with pytest.raises(ValueError, match="pos_weight"):
        losses.contact_bce_loss(logits, target, M, pos_weight=0.0)


def test_contact_dice_is_one_minus_the_soft_overlap_per_sample():
    logits = torch.tensor([[[[40.0, 40.0], [-40.0, 0.0]]]], dtype=torch.float64)
    target = torch.tensor([[[[1.0, 0.0], [0.0, 1.0]]]], dtype=torch.float64)
    M = torch.tensor([[[[1.0, 1.0], [1.0, 0.0]]]], dtype=torch.float64)  # the last texel is off the atlas
    # on the atlas: p = (1, 1, 0), target (1, 0, 0): 1 - (2 * 1 + 1) / (2 + 1 + 1)
    assert losses.contact_dice_loss(logits, target, M).item() == pytest.approx(1 - 3 / 4, abs=1e-12)
    # a perfect mask of rare contact is near 0; "no contact anywhere" near 1 (the L1's optimum is not Dice's)
    rare = torch.zeros(1, 1, 16, 16, dtype=torch.float64)
    rare[..., 3, 3:6] = 1.0
    full = torch.ones_like(rare)
    assert losses.contact_dice_loss(torch.where(rare > 0, 30.0, -30.0), rare, full).item() < 1e-6
    assert losses.contact_dice_loss(torch.full_like(rare, -30.0), rare, full).item() == pytest.approx(0.75, abs=1e-6)
    assert losses.contact_loss(torch.full_like(rare, -30.0), rare, full) < losses.contact_loss(torch.zeros_like(rare), rare, full)
    with pytest.raises(ValueError, match="smooth"):
        losses.contact_dice_loss(logits, target, M, smooth=0.0)


def test_vertex_and_root_losses_in_metres():
    V = torch.rand(2, 10, 3, dtype=torch.float64)
    assert losses.vertex_loss(V, V).item() == 0.0
    assert losses.vertex_loss(V + torch.tensor([0.01, 0.0, 0.0], dtype=V.dtype), V).item() == pytest.approx(0.01 / 3)
    z = torch.tensor([0.5, 0.6], dtype=torch.float64)
    assert losses.root_loss(z + 0.02, z).item() == pytest.approx(0.02)


def test_texture_loss_zero_when_the_render_equals_the_masked_image():
    g = torch.Generator().manual_seed(1)
    image = torch.rand(1, 3, 24, 24, generator=g, dtype=torch.float64)
    sil = torch.zeros(1, 1, 24, 24, dtype=torch.float64)
    sil[..., 6:18, 4:20] = 1
    total, pixel = losses.texture_loss(image * sil, image, sil)
    assert total.item() == pytest.approx(0.0, abs=1e-4) and pixel.item() == 0.0  # kornia: SSIM(x, x) = 1 - 2e-6
    shifted, pixel = losses.texture_loss((image * sil + 0.1).clamp(0, 1), image, sil, ssim_weight=0.0)
    assert pixel.item() > 0.05 and shifted.item() == pytest.approx(pixel.item())


@pytest.mark.parametrize("name", ["uv", "grad", "contact", "bce", "dice", "texture"])
def test_gradcheck_float64(name):
    P, M = _maps(B=1, R=5, seed=3)
    target = torch.rand_like(P)
    fn = {"uv": lambda x: losses.uv_loss(x, target, M),
          "grad": lambda x: losses.gradient_loss(x, target, M),
          "contact": lambda x: losses.contact_loss(x[:, :1], target[:, :1], M),
          "bce": lambda x: losses.contact_bce_loss(x[:, :1], (target[:, :1] > 0.5).double(), M, 3.0),
          "dice": lambda x: losses.contact_dice_loss(x[:, :1], (target[:, :1] > 0.5).double(), M),
          "texture": lambda x: losses.texture_loss(x.clamp(0.01, 0.99), target, M, ssim_weight=1.0)[0]}[name]
    x = (P * 0.8 + 0.1).requires_grad_(True)  # away from |.| kinks at 0 (random inputs, not equal to target)
    assert torch.autograd.gradcheck(fn, (x,), eps=1e-6, atol=1e-5)


def test_gradcheck_vertex_loss():
    V = torch.rand(1, 4, 3, dtype=torch.float64)
    x = (V + 0.3).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda v: losses.vertex_loss(v, V), (x,))


def test_bad_shapes_name_the_argument():
    P, M = _maps()
    with pytest.raises(ValueError, match=r"target: expected shape \(2, 3, 6, 6\)"):
        losses.uv_loss(P, P[:, :2], M)
    with pytest.raises(ValueError, match="mask"):
        losses.uv_loss(P, P, M[:, :, :3])


def test_attraction_loss_matches_a_loop_and_passes_gradcheck():
    """L_attract: per sample the mean SDF of the region's vertices outside and within reach; +inf (not looked up)
    never pulled; float64 gradcheck."""
    attraction_loss = losses.attraction_loss
    g = torch.Generator().manual_seed(0)
    values = (torch.rand(3, 7, generator=g, dtype=torch.float64) - 0.3) * 0.04
    values[0, 0] = float("inf")  # not looked up: never pulled, no NaN
    region = torch.rand(3, 7, generator=g) > 0.3
    region[2] = False  # a sample without region: 0
    got = attraction_loss(values, region, 0.02)
    for b in range(3):
        near = [float(values[b, v]) for v in range(7) if region[b, v] and 0 < values[b, v] < 0.02]
        assert float(got[b]) == pytest.approx(sum(near) / len(near) if near else 0.0)
    assert float(got[2]) == 0.0 and torch.isfinite(got).all()
    finite = values.clone()
    finite[0, 0] = 0.05
    torch.autograd.gradcheck(lambda x: attraction_loss(x, region, 0.02), (finite.requires_grad_(True),))
    with pytest.raises(ValueError, match="reach_m"):
        attraction_loss(values, region, 0.0)
