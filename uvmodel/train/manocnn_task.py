"""MANO CNN as a training task: its network, the loss on vertices and joints (metres) through the hand layer
(+ RGB2UV's wrist-depth term), and a validation pass scored with graspeval's metric functions."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch

from graspeval.assets.hands import load_topology
from graspeval.metrics import mpjpe, mpvpe
from uvmodel.nets.manocnn import MANOCNN, MANOCNNConfig, hand_from_params
from uvmodel.nets.rgb2uv import load_backbone_weights
from uvmodel.train import losses
from uvmodel.uv.decode import object_hint

__all__ = ["MANOCNNTask", "MANOCNNWeights", "supervision"]


@dataclass(frozen=True)
class MANOCNNWeights:
    """Weights of the loss terms (the paper names the baseline only; vertices and joints weigh alike here)."""

    verts: float = 1.0
    joints: float = 1.0
    root: float = 1.0


def supervision(layer_model: str, data_model: str) -> str:
    """"verts+joints" when the hand layer has the data's topology, else "joints": a user's MANO layer
    trained on open-hand data has no vertex correspondence, but the 21 joints mean the same points."""
    return "verts+joints" if layer_model == data_model else "joints"


class MANOCNNTask:
    """MANO CNN as a task of the shared loop (``uvmodel.train.loop``).

    Args:
        net: the network's options (``net.n_shape`` must be the layer's shape count).
        layer: the ``uvmodel.hand.HandLayer`` the parameters drive (float32).
        data_model: the dataset's hand topology (``reader.hand_model``); the vertex loss needs the layer's.
        weights: the loss weights. preset: the preset's name (recorded).
        backbone_weights: a torchvision ResNet state dict file the encoder starts from (None: random).
    """

    kind = "manocnn"

    def __init__(self, net: MANOCNNConfig, layer, data_model: str = "openhand-right",
                 weights: MANOCNNWeights = MANOCNNWeights(), preset: str = "", backbone_weights=None) -> None:
        if layer.n_shape != net.n_shape:
            raise ValueError(f"net.n_shape: expected the hand layer's {layer.n_shape} shape coefficients, "
                             f"got {net.n_shape}")
        self.net, self.layer, self.weights, self.preset = net, layer, weights, preset
        self.data_model, self.backbone_weights = data_model, backbone_weights
        self.supervision = supervision(layer.name, data_model)
        self.topology = load_topology(data_model)

    def build_model(self) -> MANOCNN:
        model = MANOCNN(self.net)
        if self.backbone_weights is not None:
            load_backbone_weights(model, self.backbone_weights)
        return model

    def config_record(self) -> dict:
        return {"net": asdict(self.net), "weights": asdict(self.weights), "hand_model": self.layer.name,
                "data_hand_model": self.data_model, "supervision": self.supervision, "preset": self.preset}

    def hand(self, model, batch: dict, root: str):
        """The predicted hand (``ManoHand``) of a batch of dataset items in ``root`` mode."""
        S = self.net.image_size
        self.layer = self.layer.to(batch["image"].device)
        out = model(batch["image"], object_hint(batch["object_centre"], batch["K"], S))
        return out, hand_from_params(self.layer, out, batch["K"], S, root, batch["object_centre"], batch["root_depth"])

    def loss(self, model, batch: dict) -> tuple[torch.Tensor, dict[str, float]]:
        w = self.weights
        # vertices and joints from the true wrist depth judge pose, shape and image position; depth has its own term
        out, hand = self.hand(model, batch, "gt")
        parts = {"joints": losses.vertex_loss(hand.joints, batch["joints"])}
        if self.supervision == "verts+joints":
            parts["verts"] = losses.vertex_loss(hand.verts, batch["verts"])
        parts["root"] = losses.root_loss(batch["object_centre"][:, 2] + out.root_offset, batch["root_depth"])
        total = sum(getattr(w, k) * v for k, v in parts.items())
        return total, {k: float(v.detach()) for k, v in parts.items()}

    def validate(self, model, dataset) -> dict[str, float]:
        """MPJPE (absolute, root-relative) and, with the data's topology, MPVPE in cm, in the net's root mode;
        ``score`` is the root-relative MPJPE in cm (RGB2UV's score)."""
        device = next(model.parameters()).device
        pv, pj, gv, gj = [], [], [], []
        for batch in torch.utils.data.DataLoader(dataset, batch_size=16, shuffle=False):
            b = {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}
            _, hand = self.hand(model, b, self.net.root)
            pv.append(hand.verts.double().cpu().numpy())
            pj.append(hand.joints.double().cpu().numpy())
            gv.append(batch["verts"].double().numpy())
            gj.append(batch["joints"].double().numpy())
        pj, gj = np.concatenate(pj), np.concatenate(gj)
        rr = 100 * float(mpjpe(pj, gj, "root").mean())
        out = {"mpjpe_cm": 100 * float(mpjpe(pj, gj, "none").mean()), "mpjpe_rr_cm": rr}
        if self.supervision == "verts+joints":
            out["mpvpe_cm"] = 100 * float(mpvpe(np.concatenate(pv), np.concatenate(gv), "none").mean())
        return {**out, "score": rr}
