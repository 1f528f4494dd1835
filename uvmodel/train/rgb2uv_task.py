"""RGB2UV as a training task: its network, the paper's loss L = L_P + L_grad + 10 L_Mcon + L_V + 10 L_texture
(+ the wrist-depth term) and a validation pass scored with graspeval's metric functions."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch

from graspeval.assets.hands import load_topology
from graspeval.metrics import contact_iou, mpjpe, mpvpe
from uvmodel.checkpoint import load_checkpoint, model_from_checkpoint
from uvmodel.nets.rgb2uv import RECORD_DEFAULTS, RGB2UV, RGB2UVConfig, load_backbone_weights
from uvmodel.train import losses
from uvmodel.uv.decode import decode_batch, decode_hand, object_hint
from uvmodel.uv.mapper import UVMapper
from uvmodel.uv.texture_render import texture_loss_inputs

__all__ = ["CONTACT_FORMS", "CONTACT_TARGETS", "CONTACT_THRESHOLDS", "TEXTURE_GEOMETRY", "LossWeights", "RGB2UVTask",
           "validate_rgb2uv"]

CONTACT_FORMS = ("l1", "bce", "dice", "bce+dice")  # see LossWeights.contact_form
TEXTURE_GEOMETRY = ("attached", "detached")  # see LossWeights.texture_geometry
CONTACT_TARGETS = ("paper", "interpolated")  # see LossWeights.contact_target
# Decision thresholds of the contact probability that validation tries; the best is stored in the checkpoint.
CONTACT_THRESHOLDS = tuple(round(0.05 * k, 2) for k in range(1, 20))


@dataclass(frozen=True)
class LossWeights:
    """Weights of the terms of RGB2UV's loss; defaults are the paper's (``root`` is ours, see ``losses.root_loss``)."""

    uv: float = 1.0
    grad: float = 1.0
    contact: float = 10.0
    verts: float = 1.0
    texture: float = 10.0
    ssim: float = 10.0  # inside L_texture: L_pixel + ssim L_SSIM
    root: float = 1.0
    # "l1": the paper's L1 on the sigmoid; "bce": losses.contact_bce_loss; "dice": losses.contact_dice_loss;
    # "bce+dice": their sum (the last three are ours, for a rare positive class)
    contact_form: str = "l1"
    contact_pos_weight: float = 10.0  # bce, bce+dice: weight of the contact texels
    # "paper": M_con, the texels of triangles whose three vertices are in contact; "interpolated" (ours): the
    # 0/1 vertex labels interpolated over the atlas as P is (values in [0, 1]); read back at the vertices the
    # second keeps far more of the labels (reports/uv/contact_ceiling.md)
    contact_target: str = "paper"
    # "attached": L_texture renders the mesh of P_hat, so its gradient reaches the coordinate map (the paper
    # does not say otherwise); "detached" (ours): the render uses P_hat.detach(), so the term trains only
    # what makes the texture (the texture decoder and, through it, the encoder)
    texture_geometry: str = "attached"

    def __post_init__(self) -> None:
        if self.contact_form not in CONTACT_FORMS:
            raise ValueError(f"--contact-loss: expected one of {', '.join(CONTACT_FORMS)}, got {self.contact_form!r}")
        if not self.contact_pos_weight > 0:
            raise ValueError(f"--contact-pos-weight: expected > 0, got {self.contact_pos_weight}")
        if self.contact_target not in CONTACT_TARGETS:
            raise ValueError(f"--contact-target: expected one of {', '.join(CONTACT_TARGETS)}, "
                             f"got {self.contact_target!r}")
        if self.texture_geometry not in TEXTURE_GEOMETRY:
            raise ValueError(f"--texture-geometry: expected one of {', '.join(TEXTURE_GEOMETRY)}, "
                             f"got {self.texture_geometry!r}")


class RGB2UVTask:
    """Args: net: the network's options. weights: the loss weights. hand_model: topology of the data;
    mapper: its UVMapper at R (None builds it); preset: the preset's name (recorded);
    backbone_weights: a torchvision ResNet state dict file the encoder starts from (None: random);
    mano_dir: the user's MANO folder when ``hand_model`` is mano-* (default ``UVGRASP_MANO_DIR``)."""

    kind = "rgb2uv"

    def __init__(self, net: RGB2UVConfig, weights: LossWeights = LossWeights(), hand_model: str = "openhand-right",
                 mapper=None, preset: str = "", backbone_weights=None, mano_dir=None, init=None) -> None:
        self.net, self.weights, self.hand_model, self.preset = net, weights, hand_model, preset
        self.backbone_weights = backbone_weights
        self.init = init  # an RGB2UV checkpoint whose weights the network starts from (fine-tuning)
        self.mapper = mapper if mapper is not None else UVMapper(hand_model, net.uv_resolution, mano_dir=mano_dir)
        self.topology = load_topology(hand_model, mano_dir)

    def build_model(self) -> RGB2UV:
        model = RGB2UV(self.net)
        if self.backbone_weights is not None:
            load_backbone_weights(model, self.backbone_weights)
        if self.init is not None:
            start = model_from_checkpoint(load_checkpoint(self.init, "rgb2uv"), self.init, RGB2UVConfig, RGB2UV,
                                          "RGB2UV", RECORD_DEFAULTS)
            if start.config != self.net:
                raise ValueError(f"--init: {self.init} is a network of other options ({start.config}) than the "
                                 f"preset's ({self.net})")
            model.load_state_dict(start.state_dict())
        return model

    def config_record(self) -> dict:
        record = {"net": asdict(self.net), "weights": asdict(self.weights), "hand_model": self.hand_model,
                  "preset": self.preset}
        if self.init is not None:
            record["init"] = str(self.init)
        return record

    def loss(self, model, batch: dict) -> tuple[torch.Tensor, dict[str, float]]:
        parts = self.terms(model, batch)
        total = sum(getattr(self.weights, k) * v for k, v in parts.items() if k != "pixel")
        return total, {k: float(v.detach()) for k, v in parts.items()}

    def terms(self, model, batch: dict) -> dict[str, torch.Tensor]:
        """The loss terms on ``batch``, unweighted (``pixel`` is a part of ``texture``, reported alone)."""
        w, S = self.weights, self.net.image_size
        mapper = self.mapper.to(batch["image"].device)
        out = model(batch["image"], object_hint(batch["object_centre"], batch["K"], S))
        M = batch["M"]
        parts = {"uv": losses.uv_loss(out.uv, batch["P"], M), "grad": losses.gradient_loss(out.uv, batch["P"], M),
                 "contact": contact_term(out.contact_logits, contact_target(mapper, batch, w), M, w)}
        gt_root = batch["root_depth"]
        # L_V and the render read the mesh from P_hat with the true wrist depth: they judge the map itself
        V_hat = decode_hand(mapper, out.uv, out.contact_logits, out.root_offset, batch["K"], S, "gt",
                            batch["object_centre"], gt_root).verts
        parts["verts"] = losses.vertex_loss(V_hat, batch["verts"])
        if w.texture > 0:
            uv = out.uv.detach() if w.texture_geometry == "detached" else out.uv
            rendered, s_gt, _ = texture_loss_inputs(mapper, uv, out.texture, batch["image"], batch["verts"],
                                                    batch["K"], gt_root)
            parts["texture"], parts["pixel"] = losses.texture_loss(rendered.image, batch["image"], s_gt, w.ssim)
        parts["root"] = losses.root_loss(batch["object_centre"][:, 2] + out.root_offset, gt_root)
        return parts

    def validate(self, model, dataset) -> dict[str, float]:
        return validate_rgb2uv(model, dataset, self.mapper, self.topology, self.net.image_size, self.net.root)

    def checkpoint_extra(self, metrics: dict[str, float]) -> dict[str, float]:
        """What a checkpoint keeps of a validation pass: the contact decision threshold chosen on it."""
        return {"contact_threshold": float(metrics["contact_threshold"])}


def contact_target(mapper, batch: dict, w: LossWeights) -> torch.Tensor:
    """(B, 1, R, R) target of the contact head: the batch's M_con ("paper") or its vertex labels ``contact``
    (B, V) interpolated over the atlas ("interpolated", 0 off the atlas)."""
    if w.contact_target == "paper":
        return batch["M_con"]
    return mapper.mesh_to_map(batch["contact"].to(batch["M_con"].dtype)[..., None])


def contact_term(contact_logits: torch.Tensor, M_con: torch.Tensor, M: torch.Tensor, w: LossWeights) -> torch.Tensor:
    """L_Mcon in the form ``w.contact_form`` (shapes as ``losses.contact_loss``)."""
    if w.contact_form == "l1":
        return losses.contact_loss(contact_logits, M_con, M)
    term = 0.0
    if "bce" in w.contact_form:
        term = term + losses.contact_bce_loss(contact_logits, M_con, M, w.contact_pos_weight)
    if "dice" in w.contact_form:
        term = term + losses.contact_dice_loss(contact_logits, M_con, M)
    return term


def validate_rgb2uv(model, dataset, mapper, topology, image_size: int, root: str, batch_size: int = 16) -> dict:
    """MPJPE (absolute and root-relative), MPVPE (cm) and contact IoU of ``model`` on ``dataset`` in ``root``
    mode, with graspeval's metric functions; ``score`` is the root-relative MPJPE in cm.

    Contact: ``contact_iou_05`` at the threshold 0.5; ``contact_threshold`` the one of ``CONTACT_THRESHOLDS``
    with the highest mean IoU on this set (the first of equals), and ``contact_iou`` at it."""
    device = next(model.parameters()).device
    mapper = mapper.to(device)
    loader = torch.utils.data.DataLoader(dataset, batch_size=batch_size, shuffle=False)
    pred_v, pred_j, pred_c, gt_v, gt_j, gt_c = [], [], [], [], [], []
    for batch in loader:
        out = decode_batch(model, mapper, topology, batch["image"].to(device), batch["K"].to(device),
                           batch["object_centre"].to(device), root, batch["root_depth"].to(device))
        pred_v.append(out["verts"])
        pred_j.append(out["joints"])
        prob = torch.as_tensor(out["contact_prob"], device=device)
        pred_c.append(mapper.map_to_mesh(prob)[..., 0].cpu().numpy())
        gt_v.append(batch["verts"].double().numpy())
        gt_j.append(batch["joints"].double().numpy())
        gt_c.append(batch["contact"].numpy())
    pv, pj, gv, gj = (np.concatenate(x) for x in (pred_v, pred_j, gt_v, gt_j))
    rr = 100 * float(mpjpe(pj, gj, "root").mean())
    prob, truth = np.concatenate(pred_c), np.concatenate(gt_c).astype(bool)
    ious = [float(np.mean(contact_iou(prob >= t, truth))) for t in CONTACT_THRESHOLDS]
    best = int(np.argmax(ious))
    return {"mpjpe_cm": 100 * float(mpjpe(pj, gj, "none").mean()), "mpjpe_rr_cm": rr,
            "mpvpe_cm": 100 * float(mpvpe(pv, gv, "none").mean()),
            "contact_iou": ious[best], "contact_threshold": CONTACT_THRESHOLDS[best],
            "contact_iou_05": ious[CONTACT_THRESHOLDS.index(0.5)], "score": rr}
