"""`uvmodel refine`'s options beside the paper's objective, on an analytic scene (a latent that is the hand's
translation, a sphere's exact signed distance): the attraction term moves a hand that does not touch the sphere onto
it while the paper's objective leaves it, and stop "clear" freezes a sample that penetrates nothing while a
penetrating one moves until clear (L_attract itself: tests/uvmodel/test_losses.py)."""

from __future__ import annotations

from dataclasses import asdict
from types import SimpleNamespace

import pytest
import torch

from uvmodel.infer.refine import RefineConfig, refine_batch

CENTRE = torch.tensor([0.05, 0.0, 0.0], dtype=torch.float64)
RADIUS = 0.02
# a small rigid "hand": four points within 2 mm of its origin
TEMPLATE = torch.tensor([[0.0, 0.0, 0.0], [0.0, 0.002, 0.0], [0.0, 0.0, 0.002], [-0.002, 0.0, 0.0]],
                        dtype=torch.float64)


class TranslationVAE(torch.nn.Module):
    """A conditioned 'VAE' whose latent (B, 3) is the hand's translation in metres: z_0 = the input, De(z) = z."""

    config = SimpleNamespace(conditioned=True)

    def condition(self, points):
        return points.new_zeros(points.shape[0], 1)

    def encode(self, maps_in, cond):
        return maps_in.clone(), None

    def offset(self, maps_in):
        return None  # the paper's decoder: nothing added to De(z)

    def decode(self, z, cond, offset=None):
        return z


class SphereTask:
    """Decodes z to TEMPLATE + z and answers the exact signed distance of the sphere (CENTRE, RADIUS); +inf outside
    ``where``, as the real task does."""

    def decode_verts(self, z, K, root):
        return TEMPLATE[None] + z[:, None, :]

    def object_sdf_values(self, verts, object_pose, object_id, where=None):
        values = (verts - CENTRE).norm(dim=-1) - RADIUS
        return values if where is None else torch.where(where, values, torch.full_like(values, float("inf")))


def _batch(z0):
    z0 = torch.tensor(z0, dtype=torch.float64)
    B = len(z0)
    return {"maps_in": z0, "object_points": torch.zeros(B, 8, 3, dtype=torch.float64), "K": None, "root_hat": None,
            "object_pose": torch.eye(4, dtype=torch.float64).expand(B, 4, 4), "object_id": ["sphere"] * B,
            "region": torch.ones(B, len(TEMPLATE), dtype=torch.bool)}


def _gap(verts):
    """(B,) metres: the nearest hand point's signed distance to the sphere."""
    return ((torch.as_tensor(verts) - CENTRE).norm(dim=-1) - RADIUS).amin(dim=1)


def test_attraction_moves_a_hand_that_does_not_touch_onto_the_sphere():
    """The hand starts 9 mm off the sphere at z_0 = 0, where L_KL has no gradient and L_pene is 0: the paper's
    objective cannot move it; with L_attract it moves along +x (towards the centre) until it touches."""
    model, task = TranslationVAE(), SphereTask()
    z0 = [[0.021, 0.0, 0.0]]
    start = float(_gap(TEMPLATE[None] + torch.tensor(z0, dtype=torch.float64))[0])
    assert start == pytest.approx(0.009)
    # plain gradient steps (SGD): the move is the gradient's direction, not Adam's per-coordinate sign
    paper = RefineConfig(lr=2e-4, max_steps=100, tol=0.0, region="all", w_kl=0.0, optimizer="sgd")
    res = refine_batch(model, task, _batch(z0), paper, ["s"])
    assert float(_gap(res.verts)[0]) == pytest.approx(start, abs=1e-12)
    pulled = RefineConfig(**{**asdict(paper), "w_attract": 1.0})
    res = refine_batch(model, task, _batch(z0), pulled, ["s"])
    moved = torch.as_tensor(res.verts)[0, 0] - torch.tensor(z0[0], dtype=torch.float64)
    assert moved[0] > 0.005 and moved[1:].abs().max() < 1e-3  # along the line to the centre
    assert abs(float(_gap(res.verts)[0])) < 0.0005 < start  # it touches (within a step of the surface)
    # its trajectory records the attraction term, falling from the starting mean distance
    attract = [row[6] for row in res.trajectory]
    assert attract[0] == pytest.approx(0.009 + 0.001 * 0.5, abs=2e-3) and attract[-1] < 0.3 * attract[0]
    # out of reach, nothing pulls
    far = RefineConfig(**{**asdict(pulled), "attract_reach_m": 0.005})
    res = refine_batch(model, task, _batch(z0), far, ["s"])
    assert float(_gap(res.verts)[0]) == pytest.approx(start, abs=1e-12)


def test_stop_clear_freezes_a_sample_that_penetrates_nothing():
    """Two samples, L_KL on: the clear one keeps z_0 exactly with stop "clear" (the paper's tol rule moves it
    towards the mean hand); the penetrating one moves until nothing is inside, then stops."""
    model, task = TranslationVAE(), SphereTask()
    z0 = [[-0.01, 0.0, 0.0], [0.034, 0.0, 0.0]]  # 2.0 cm off the sphere; 4 mm inside it
    batch = _batch(z0)
    start = TEMPLATE[None] + torch.tensor(z0, dtype=torch.float64)[:, None, :]
    assert float(_gap(start)[0]) > 0 and float(_gap(start)[1]) < -0.003
    paper = RefineConfig(lr=1e-3, max_steps=200, tol=0.0, region="all", w_kl=1e-3)
    res = refine_batch(model, task, batch, paper, ["clear", "inside"])
    assert torch.as_tensor(res.verts)[0].sub(start[0]).abs().max() > 1e-3  # the tol rule lets L_KL move it
    stop = RefineConfig(**{**asdict(paper), "stop": "clear"})
    res = refine_batch(model, task, batch, stop, ["clear", "inside"])
    assert int(res.steps[0]) == 0 and torch.equal(torch.as_tensor(res.verts)[0], start[0])
    assert 0 < int(res.steps[1]) < stop.max_steps
    assert float(_gap(res.verts)[1]) >= 0  # it stopped once clear ...
    rows = [r for r in res.trajectory if r[0] == "inside"]
    assert [r[5] for r in rows][-1] == 0 and all(r[5] > 0 for r in rows[:-1])  # ... at its first clear step
    with pytest.raises(ValueError, match="stop"):
        RefineConfig(stop="never")
    with pytest.raises(ValueError, match="w_attract"):
        RefineConfig(w_attract=-1.0)
