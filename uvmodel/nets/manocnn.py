"""MANO CNN, the paper's parametric baseline: a ResNet regressing a hand layer's parameters from one hand crop."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as nnf

from uvmodel.checks import check_shape
from uvmodel.nets.rgb2uv import BACKBONES, ROOT_MODES
from uvmodel.uv.camera import uvd_to_xyz
from uvmodel.uv.decode import wrist_depth

__all__ = ["MANOCNN", "MANOCNNConfig", "MANOCNNOutput", "ManoHand", "hand_from_params", "rot6d_to_rotmat"]

_FEATURES = {"resnet18": 512, "resnet34": 512, "resnet50": 2048}
# torchvision's ImageNet statistics, as RGB2UV normalises its input (a user's pretrained weights fit both)
_MEAN, _STD = (0.485, 0.456, 0.406), (0.229, 0.224, 0.225)
_N_JOINTS = 16
_WRIST = 0


@dataclass(frozen=True)
class MANOCNNConfig:
    """Options of the network.

    backbone: one of ``BACKBONES`` (the same as the RGB2UV preset it is compared with).
    image_size: side in pixels of the square input crop (the same crop as RGB2UV's).
    n_shape: S, shape coefficients regressed (the hand layer's count: 9 for the open hand, 10 for MANO).
    hidden: width of the regression MLP on the pooled features.
    root: "object" (wrist depth = the given object centre's depth + a regressed offset) or "gt" (the
        ground-truth wrist depth): RGB2UV's root modes, recorded and used by ``predict``.
    root_scale_m: metres per unit of the root offset's raw output (as ``RGB2UVConfig.root_scale_m``).
    """

    backbone: str = "resnet50"
    image_size: int = 256
    n_shape: int = 9
    hidden: int = 512
    root: str = "object"
    root_scale_m: float = 0.1

    def __post_init__(self) -> None:
        if self.backbone not in BACKBONES:
            raise ValueError(f"backbone: expected one of {BACKBONES}, got {self.backbone!r}")
        if self.root not in ROOT_MODES:
            raise ValueError(f"root: expected one of {ROOT_MODES}, got {self.root!r}")
        if self.image_size % 32 or self.n_shape < 0 or self.hidden < 1:
            raise ValueError(f"image_size a multiple of 32, n_shape >= 0 and hidden >= 1 expected, got "
                             f"{self.image_size}, {self.n_shape}, {self.hidden}")

    @property
    def n_outputs(self) -> int:
        """16 x 6 rotation values, S shape coefficients, wrist (u, v), wrist depth offset."""
        return _N_JOINTS * 6 + self.n_shape + 3


@dataclass
class MANOCNNOutput:
    """The network's parameters for a batch of B crops.

    rotmat: (B, 16, 3, 3) local joint rotations, MANO joint order (0: global rotation, crop camera frame).
    betas: (B, S) shape coefficients.
    wrist_uv: (B, 2) the wrist's image position, normalised as ``uvmodel.uv.camera`` (-1, 1: crop edges).
    root_offset: (B,) metres, wrist depth minus the object centre's depth.
    """

    rotmat: torch.Tensor
    betas: torch.Tensor
    wrist_uv: torch.Tensor
    root_offset: torch.Tensor


def rot6d_to_rotmat(x: torch.Tensor) -> torch.Tensor:
    """Rotation matrices from the continuous 6D representation (Zhou et al., CVPR 2019).

    The two 3-vectors are the first two columns before Gram-Schmidt; the third is their cross product.

    Args:
        x: (..., 6) float.

    Returns:
        (..., 3, 3) rotation matrices (det +1), differentiable.
    """
    if x.shape[-1] != 6:
        raise ValueError(f"x: expected shape (..., 6), got {tuple(x.shape)}")
    a1, a2 = x[..., :3], x[..., 3:]
    b1 = nnf.normalize(a1, dim=-1)
    b2 = nnf.normalize(a2 - (b1 * a2).sum(dim=-1, keepdim=True) * b1, dim=-1)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


class MANOCNN(nn.Module):
    """ResNet encoder (randomly initialised, or ``load_backbone_weights``) -> pooled features + the object
    hint -> MLP -> 16 rotations (6D), S shape coefficients, the wrist's (u, v) and depth offset.

    The attribute layout (``encoder.net``, ``config.backbone``) is RGB2UV's, so
    ``uvmodel.nets.rgb2uv.load_backbone_weights`` loads a torchvision state dict into either.
    """

    def __init__(self, config: MANOCNNConfig = MANOCNNConfig()) -> None:
        super().__init__()
        import torchvision  # lazy: 1.4 s on top of torch, needed only to build a network (not for its config)

        self.config = config
        self.encoder = nn.Module()
        self.encoder.net = getattr(torchvision.models, config.backbone)(weights=None)
        del self.encoder.net.fc
        c = _FEATURES[config.backbone] + 3
        self.head = nn.Sequential(nn.Linear(c, config.hidden), nn.ReLU(inplace=True),
                                  nn.Linear(config.hidden, config.hidden), nn.ReLU(inplace=True),
                                  nn.Linear(config.hidden, config.n_outputs))
        # start at the rest pose (identity rotations), the mean shape and the crop centre
        last = self.head[-1]
        with torch.no_grad():
            last.weight.mul_(0.01)
            last.bias.zero_()
            last.bias[:_N_JOINTS * 6].copy_(torch.tensor([1.0, 0, 0, 0, 1, 0]).repeat(_N_JOINTS))
        self.register_buffer("mean", torch.tensor(_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(_STD).view(1, 3, 1, 1), persistent=False)

    def features(self, image: torch.Tensor) -> torch.Tensor:
        """(B, C) globally pooled last-stage features of normalised crops."""
        n = self.encoder.net
        x = n.maxpool(n.relu(n.bn1(n.conv1((image - self.mean) / self.std))))
        return n.layer4(n.layer3(n.layer2(n.layer1(x)))).mean(dim=(2, 3))

    def forward(self, image: torch.Tensor, object_uvd: torch.Tensor) -> MANOCNNOutput:
        """Regress the hand layer's parameters.

        Args:
            image: (B, 3, S, S) float in [0, 1], S = ``config.image_size``, RGB.
            object_uvd: (B, 3) float, the given object centre: normalised (u, v) in the crop and its depth in
                metres (``uvmodel.uv.decode.object_hint``, what RGB2UV is told).
        """
        S, n_s = self.config.image_size, self.config.n_shape
        check_shape("image", image, ("B", 3, S, S))
        check_shape("object_uvd", object_uvd, (image.shape[0], 3))
        hint = torch.cat([object_uvd[:, :2], object_uvd[:, 2:] - 0.5], dim=1)  # depths of about 0.3-0.7 m
        y = self.head(torch.cat([self.features(image), hint], dim=1))
        k = _N_JOINTS * 6
        return MANOCNNOutput(rotmat=rot6d_to_rotmat(y[:, :k].reshape(-1, _N_JOINTS, 6)), betas=y[:, k:k + n_s],
                             wrist_uv=y[:, k + n_s:k + n_s + 2],
                             root_offset=y[:, -1] * self.config.root_scale_m)


@dataclass
class ManoHand:
    """verts: (B, V, 3), joints: (B, 21, 3, FreiHAND order) metres, crop camera; root_depth: (B,) the depth used."""

    verts: torch.Tensor
    joints: torch.Tensor
    root_depth: torch.Tensor


def hand_from_params(layer, out: MANOCNNOutput, K: torch.Tensor, image_size: int, root: str,
                     object_centre: torch.Tensor, gt_root_depth: torch.Tensor | None = None) -> ManoHand:
    """The hand mesh of MANO CNN's parameters in the crop camera frame.

    The layer poses the hand about its wrist; the wrist is then put at the back-projection of ``wrist_uv``
    at the root mode's depth, as RGB2UV's T^-1 puts its wrist.

    Args:
        layer: a ``uvmodel.hand.HandLayer`` with ``out.betas.shape[1]`` shape coefficients, of ``out``'s dtype.
        out: the network's output. K: (B, 3, 3) crop intrinsics, pixels. image_size: crop side, pixels.
        root: "object" (object centre depth + root_offset) or "gt" (``gt_root_depth``).
        object_centre: (B, 3) metres, crop camera. gt_root_depth: (B,) metres, needed when root is "gt".
    """
    depth = wrist_depth(root, object_centre, out.root_offset, gt_root_depth)
    hand = layer.forward_rotmat(out.rotmat, out.betas)
    uvd = torch.cat([out.wrist_uv, torch.zeros_like(out.wrist_uv[:, :1])], dim=1)[:, None]
    wrist = uvd_to_xyz(uvd, K, (image_size, image_size), depth)  # (B, 1, 3)
    shift = wrist - hand.joints[:, _WRIST:_WRIST + 1]
    return ManoHand(hand.verts + shift, hand.joints + shift, depth)
