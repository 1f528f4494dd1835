"""RGB2UV: a U-Net (torchvision ResNet encoder) from one hand crop to the UV coordinate map, contact mask and texture."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as nnf

from uvmodel.checkpoint import load_weights_only
from uvmodel.checks import check_shape

__all__ = ["BACKBONES", "DECODER_MODES", "RECORD_DEFAULTS", "ROOT_MODES", "RGB2UV", "RGB2UVConfig", "RGB2UVOutput",
           "load_backbone_weights"]

BACKBONES = ("resnet18", "resnet34", "resnet50")
ROOT_MODES = ("object", "gt")  # where T^-1 takes the wrist depth from (see RGB2UVConfig.root)
DECODER_MODES = ("separate", "shared")  # see RGB2UVConfig.decoders
# Options added after checkpoints were committed, with the value those checkpoints were made with: a stored
# config without the key means that value (the first assets/models/rgb2uv_cpu.pt, replaced on 2026-12-22 and in git
# history, had one shared decoder trunk).
RECORD_DEFAULTS = {"decoders": "shared"}
_STAGE_CHANNELS = {"resnet18": (64, 64, 128, 256, 512), "resnet34": (64, 64, 128, 256, 512),
                   "resnet50": (64, 256, 512, 1024, 2048)}
# Image normalisation of torchvision's ResNets (ImageNet statistics), so a user's pretrained weights fit.
_MEAN, _STD = (0.485, 0.456, 0.406), (0.229, 0.224, 0.225)


@dataclass(frozen=True)
class RGB2UVConfig:
    """Options of the network.

    backbone: one of ``BACKBONES`` (the paper: resnet50).
    image_size: side in pixels of the square input crop (ours: the paper gives no input size).
    uv_resolution: R, texels per side of the output maps (ours: the paper gives no UV resolution). R must be
        the bottleneck's side (image_size / 32, or / 16 with ``encoder_stages=4``) times a power of two >= 2.
    decoder_channels: output channels of the decoder stages, from the bottleneck outwards (one per
        stage; the decoder has log2(R / bottleneck side) stages, extra entries are ignored); with
        ``decoders="separate"`` each of the three decoders has these widths.
    decoders: "separate" (the paper's "three decoders": one U-Net decoder per output, P, M_con and texture,
        each with the encoder's skips, its own texel embedding and head, so a loss on one output does not
        reach the other two decoders) or "shared" (ours, the first cpu checkpoint's: one decoder trunk with
        three small heads).
    root: "object" (ours: the wrist depth is the given object centre's depth plus a regressed offset) or
        "gt" (the ground-truth wrist depth, as many published evaluations assume). Both train the root head;
        the mode decides which depth ``predict`` uses, and is recorded. A departure from the paper, whose
        RGB2UV "does not take any object information": T^-1 needs an absolute wrist depth that the paper does
        not say how it gets, and in our setting the object's 6D pose is given, so only the root head is told
        where the object centre is; the maps' decoders see the image alone.
    root_scale_m: metres per unit of the root head's raw output.
    texel_channels: channels of a learned per-texel embedding (R x R) given to the heads, 0 for none.
    encoder_stages: how many of the ResNet's five stages the encoder keeps (ours): 5, the whole ResNet
        (bottleneck at stride 32), or 4, cut after layer3 (bottleneck at stride 16). On 64 px crops layer4
        sees a 2 x 2 map yet holds 8.4 M of ResNet18's 11.2 M parameters; without it a 25 MB float16 file
        has room for wider decoders.
    coordinate_resolution: the side at which the P decoder stops (ours; None = R, the paper's single
        resolution); its 3-channel output is then upsampled bilinearly to R x R, so every map keeps R. The
        contact mask needs R = 128 (the read-back ceiling); the coordinate map is a smooth field whose round
        trip costs about a millimetre at 32, and its decoder then has two stages fewer to learn.
    contact_encoder_grad: the factor on the gradient that the contact decoder sends back into the shared
        encoder (ours; 1 = plain backpropagation). The forward pass is unchanged, and the contact decoder
        itself still gets its whole gradient: below 1 the contact term trains its own decoder at full rate
        but cannot dominate the encoder that the coordinate map needs.

    Convention (why the decoder is told where it is): the output lives in UV space, where every texel is
    one fixed point of the hand surface, but convolutions are translation-equivariant and the skip
    connections carry image-space features. Every decoder stage therefore also gets two channels of its
    texel coordinates (CoordConv), and the heads a learned embedding per texel, so a texel's output can
    depend on which part of the hand it is.
    """

    backbone: str = "resnet50"
    image_size: int = 256
    uv_resolution: int = 256
    decoder_channels: tuple[int, ...] = (256, 128, 64, 32, 32)
    root: str = "object"
    root_scale_m: float = 0.1
    texel_channels: int = 8
    decoders: str = "separate"
    encoder_stages: int = 5
    contact_encoder_grad: float = 1.0
    coordinate_resolution: int | None = None

    def __post_init__(self) -> None:
        if not 0 <= self.contact_encoder_grad <= 1:
            raise ValueError(f"contact_encoder_grad: expected a factor in [0, 1], got {self.contact_encoder_grad!r}")
        if self.contact_encoder_grad != 1 and self.decoders == "shared":
            raise ValueError("contact_encoder_grad: needs decoders='separate' (the shared trunk has no contact "
                             f"decoder of its own), got {self.contact_encoder_grad!r} with decoders='shared'")
        if self.decoders not in DECODER_MODES:
            raise ValueError(f"decoders: expected one of {DECODER_MODES}, got {self.decoders!r}")
        if self.backbone not in BACKBONES:
            raise ValueError(f"backbone: expected one of {BACKBONES}, got {self.backbone!r}")
        if self.root not in ROOT_MODES:
            raise ValueError(f"root: expected one of {ROOT_MODES}, got {self.root!r}")
        if self.encoder_stages not in (4, 5):
            raise ValueError(f"encoder_stages: expected 4 or 5, got {self.encoder_stages!r}")
        stride = self.bottleneck_stride
        if self.image_size % stride:
            raise ValueError(f"image_size: expected a multiple of {stride}, got {self.image_size}")
        ratio = self.uv_resolution * stride / self.image_size
        if ratio < 2 or ratio != 2 ** round(math.log2(ratio)):
            raise ValueError(f"uv_resolution: expected image_size / {stride} times a power of two >= 2 "
                             f"(image_size {self.image_size}), got {self.uv_resolution}")
        if self.coordinate_resolution is not None:
            c, low = self.coordinate_resolution, 2 * self.image_size // stride
            if not (low <= c <= self.uv_resolution) or self.uv_resolution % c or c != 2 ** round(math.log2(c)):
                raise ValueError(f"coordinate_resolution: expected a power of two from {low} (twice the bottleneck's "
                                 f"side) to uv_resolution {self.uv_resolution}, got {c}")
            if self.decoders == "shared" and c != self.uv_resolution:
                raise ValueError("coordinate_resolution: needs decoders='separate' (the shared trunk has one "
                                 f"resolution), got {c} with decoders='shared'")
        if len(self.decoder_channels) < self.n_stages:
            raise ValueError(f"decoder_channels: expected at least {self.n_stages} entries, "
                             f"got {len(self.decoder_channels)}")

    @property
    def bottleneck_stride(self) -> int:
        """Stride of the encoder's last kept stage: 32 (whole ResNet) or 16 (cut after layer3)."""
        return 2 ** self.encoder_stages

    @property
    def coordinate_stages(self) -> int:
        """Stages of the P decoder: ``n_stages`` less one per halving of ``coordinate_resolution`` below R."""
        c = self.coordinate_resolution or self.uv_resolution
        return self.n_stages - round(math.log2(self.uv_resolution / c))

    @property
    def n_stages(self) -> int:
        """Decoder stages: each doubles the resolution, from the bottleneck's side to uv_resolution."""
        return round(math.log2(self.uv_resolution * self.bottleneck_stride / self.image_size))


@dataclass
class RGB2UVOutput:
    """What the network predicts for a batch of B crops (R = uv_resolution).

    uv: (B, 3, R, R) float, the coordinate map P_hat (normalised u, v, d; ``uvmodel.uv.camera``).
    contact_logits: (B, 1, R, R) float, logits of the contact mask M_con.
    texture: (B, 3, R, R) float in [0, 1], the texture map.
    root_offset: (B,) float, metres, predicted wrist depth minus the object centre's depth.
    """

    uv: torch.Tensor
    contact_logits: torch.Tensor
    texture: torch.Tensor
    root_offset: torch.Tensor


def _conv_block(c_in: int, c_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(c_in, c_out, 3, padding=1, bias=False), nn.BatchNorm2d(c_out), nn.ReLU(inplace=True),
                         nn.Conv2d(c_out, c_out, 3, padding=1, bias=False), nn.BatchNorm2d(c_out), nn.ReLU(inplace=True))


class _Encoder(nn.Module):
    """A torchvision ResNet cut into its five stages (strides 2, 4, 8, 16, 32), or its first four (layer4
    removed); random initialisation."""

    def __init__(self, backbone: str, stages: int = 5) -> None:
        super().__init__()
        import torchvision  # lazy: 1.4 s on top of torch, needed only to build a network (not for its config)

        net = getattr(torchvision.models, backbone)(weights=None)
        self.net = net
        self.channels = _STAGE_CHANNELS[backbone][:stages]
        del net.fc  # no classifier: the state dict of a torchvision ResNet still loads (strict=False)
        if stages == 4:
            del net.layer4

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        n = self.net
        s1 = n.relu(n.bn1(n.conv1(x)))
        s2 = n.layer1(n.maxpool(s1))
        s3 = n.layer2(s2)
        s4 = n.layer3(s3)
        return [s1, s2, s3, s4, n.layer4(s4)] if len(self.channels) == 5 else [s1, s2, s3, s4]


class _Decoder(nn.Module):
    """Symmetric U-Net decoder: upsample x2, concatenate the encoder stage of that resolution, two convs.

    The output lives in UV space, not image space: the skip connections carry image features of the
    same resolution (resized when the UV resolution differs from the image's), as the paper's U-Net.
    """

    def __init__(self, enc_channels: tuple[int, ...], widths: tuple[int, ...], n_stages: int, image_size: int) -> None:
        super().__init__()
        last = len(enc_channels) - 1  # the bottleneck's stage
        bottleneck = image_size // 2 ** (last + 1)
        # encoder stage k (0-based) has resolution image_size / 2^(k+1); stage `last` is the bottleneck
        self.skips, blocks, c = [], [], enc_channels[last]
        for i in range(n_stages):
            res = bottleneck * 2 ** (i + 1)
            k = round(math.log2(image_size / res)) - 1  # the encoder stage at that resolution
            skip = k if 0 <= k < last else None  # none finer than the first stage (stride 2)
            self.skips.append(skip)
            c_skip = enc_channels[skip] if skip is not None else 0
            blocks.append(_conv_block(c + c_skip + 2, widths[i]))
            c = widths[i]
        self.blocks = nn.ModuleList(blocks)
        self.out_channels = c

    def forward(self, feats: list[torch.Tensor]) -> torch.Tensor:
        x = feats[-1]
        for block, skip in zip(self.blocks, self.skips):
            x = nnf.interpolate(x, scale_factor=2, mode="bilinear", align_corners=False)
            if skip is not None:
                s = feats[skip]
                if s.shape[-1] != x.shape[-1]:
                    s = nnf.interpolate(s, size=x.shape[-2:], mode="bilinear", align_corners=False)
                x = torch.cat([x, s], dim=1)
            x = block(torch.cat([x, _coords(x)], dim=1))
        return x


def _coords(x: torch.Tensor) -> torch.Tensor:
    """(B, 2, H, W) texel-centre coordinates in [-1, 1] (column, row), the CoordConv channels."""
    B, _, H, W = x.shape
    ys = (torch.arange(H, device=x.device, dtype=x.dtype) + 0.5) * 2 / H - 1
    xs = (torch.arange(W, device=x.device, dtype=x.dtype) + 0.5) * 2 / W - 1
    grid = torch.stack(torch.meshgrid(xs, ys, indexing="xy"))
    return grid[None].expand(B, 2, H, W)


def _head(c_in: int, c_out: int) -> nn.Sequential:
    """One output head on the decoder's features: a 3x3 conv of its own, then a 1x1 projection."""
    return nn.Sequential(nn.Conv2d(c_in, c_in, 3, padding=1), nn.ReLU(inplace=True), nn.Conv2d(c_in, c_out, 1))


class _Branch(nn.Module):
    """One of the paper's three decoders: a U-Net decoder over the encoder's stages, a learned texel embedding
    and an output head of ``c_out`` channels."""

    def __init__(self, config: RGB2UVConfig, enc_channels: tuple[int, ...], c_out: int,
                 stages: int | None = None) -> None:
        super().__init__()
        stages = config.n_stages if stages is None else stages
        self.decoder = _Decoder(enc_channels, config.decoder_channels, stages, config.image_size)
        e = config.texel_channels
        R = config.uv_resolution >> (config.n_stages - stages)  # this decoder's own output side
        self.texel_embedding = nn.Parameter(torch.zeros(1, e, R, R)) if e else None
        self.head = _head(self.decoder.out_channels + e, c_out)
        self.upsample = config.uv_resolution // R  # to the maps' R (1: none)

    def forward(self, feats: list[torch.Tensor]) -> torch.Tensor:
        x = self.head(_with_embedding(self.decoder(feats), self.texel_embedding))
        if self.upsample > 1:
            x = nnf.interpolate(x, scale_factor=self.upsample, mode="bilinear", align_corners=False)
        return x


def _scale_grad(x: torch.Tensor, factor: float) -> torch.Tensor:
    """x in the forward pass; the gradient through it times ``factor`` (x * f + x.detach() * (1 - f))."""
    return x * factor + x.detach() * (1 - factor)


def _with_embedding(x: torch.Tensor, embedding: torch.Tensor | None) -> torch.Tensor:
    return x if embedding is None else torch.cat([x, embedding.expand(x.shape[0], -1, -1, -1)], dim=1)


class RGB2UV(nn.Module):
    """The paper's RGB2UV: a ResNet encoder and, by default, three U-Net decoders with the encoder's skips,
    one per output (P, M_con, texture); a wrist-depth head on the bottleneck (ours, see ``RGB2UVConfig.root``).

    Layout (``decoders="separate"``; B crops of S pixels, R = uv_resolution)::

        image (B, 3, S, S) -> encoder: ResNet stages s1..s5 (strides 2 .. 32)
          s5 + skips s4..s1 -> uv_branch      (decoder, texel embedding, head) -> P_hat   (B, 3, R, R)
          s5 + skips s4..s1 -> contact_branch (decoder, texel embedding, head) -> logits  (B, 1, R, R)
          s5 + skips s4..s1 -> texture_branch (decoder, texel embedding, head) -> sigmoid (B, 3, R, R)
          mean(s5) + object hint -> root_head -> wrist depth offset (B,)

    With ``encoder_stages=4`` (the ``cpu`` preset) there is no s5: s4 (stride 16) is the bottleneck and
    s3..s1 the skips.

    ``decoders="shared"``: one ``decoder`` and ``texel_embedding`` feed ``uv_head``, ``contact_head`` and
    ``texture_head`` (the state-dict names of the first cpu checkpoint).

    Args:
        config: the ``RGB2UVConfig``.

    Attribute ``contact_threshold``: the probability at or above which a vertex read from the contact mask is
    in contact (0.5; a checkpoint's own, chosen on its validation split, when loaded with
    ``uvmodel.infer.predict.load_rgb2uv``).
    """

    def __init__(self, config: RGB2UVConfig = RGB2UVConfig()) -> None:
        super().__init__()
        self.config = config
        self.contact_threshold = 0.5
        self.encoder = _Encoder(config.backbone, config.encoder_stages)
        enc = self.encoder.channels
        if config.decoders == "separate":
            self.uv_branch = _Branch(config, enc, 3, config.coordinate_stages)
            self.contact_branch, self.texture_branch = _Branch(config, enc, 1), _Branch(config, enc, 3)
        else:
            self.decoder = _Decoder(enc, config.decoder_channels, config.n_stages, config.image_size)
            R, e = config.uv_resolution, config.texel_channels
            self.texel_embedding = nn.Parameter(torch.zeros(1, e, R, R)) if e else None
            c = self.decoder.out_channels + e
            self.uv_head, self.contact_head, self.texture_head = _head(c, 3), _head(c, 1), _head(c, 3)
        # wrist depth offset from the pooled bottleneck and where the object centre is in the crop
        self.root_head = nn.Sequential(nn.Linear(enc[-1] + 3, 256), nn.ReLU(inplace=True), nn.Linear(256, 1))
        self.register_buffer("mean", torch.tensor(_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(_STD).view(1, 3, 1, 1), persistent=False)

    def forward(self, image: torch.Tensor, object_uvd: torch.Tensor) -> RGB2UVOutput:
        """Predict the maps of a batch of crops.

        Args:
            image: (B, 3, S, S) float in [0, 1], S = ``config.image_size``, RGB.
            object_uvd: (B, 3) float: the given object centre in the crop, normalised (u, v) as
                ``uvmodel.uv.camera`` and its depth in metres (what the root head is told of the object).

        Returns:
            RGB2UVOutput (shapes in its docstring).
        """
        S = self.config.image_size
        check_shape("image", image, ("B", 3, S, S))
        check_shape("object_uvd", object_uvd, (image.shape[0], 3))
        feats = self.encoder((image - self.mean) / self.std)
        pooled = feats[-1].mean(dim=(2, 3))
        hint = torch.cat([object_uvd[:, :2], object_uvd[:, 2:] - 0.5], dim=1)  # depths of about 0.3-0.7 m
        root = self.root_head(torch.cat([pooled, hint], dim=1))[:, 0] * self.config.root_scale_m
        if self.config.decoders == "separate":
            g = self.config.contact_encoder_grad
            contact_feats = feats if g == 1 else [_scale_grad(f, g) for f in feats]
            uv, contact, texture = self.uv_branch(feats), self.contact_branch(contact_feats), self.texture_branch(feats)
        else:
            x = _with_embedding(self.decoder(feats), self.texel_embedding)
            uv, contact, texture = self.uv_head(x), self.contact_head(x), self.texture_head(x)
        return RGB2UVOutput(uv=uv, contact_logits=contact, texture=torch.sigmoid(texture), root_offset=root)


def load_backbone_weights(model: RGB2UV, path) -> list[str]:
    """Load a torchvision ResNet state dict (a local file, read with ``weights_only=True``) into the encoder.

    Returns the keys of the file that were not used (the classifier ``fc.*``, and ``layer4.*`` for an encoder
    cut after layer3). Raises ValueError when the
    file is not a state dict of the configured backbone.
    """
    state = load_weights_only(path)
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ValueError(f"{path}: expected a torchvision ResNet state dict (name -> tensor)")
    dropped = ("fc.",) if hasattr(model.encoder.net, "layer4") else ("fc.", "layer4.")  # encoder_stages=4: no layer4
    unused = sorted(k for k in state if k.startswith(dropped))
    state = {k: v for k, v in state.items() if not k.startswith(dropped)}
    try:
        missing, unexpected = model.encoder.net.load_state_dict(state, strict=False)
    except RuntimeError as exc:  # a tensor of another shape: another backbone
        raise ValueError(f"{path}: not a {model.config.backbone} state dict ({str(exc).splitlines()[0]})") from None
    if missing or unexpected:
        raise ValueError(f"{path}: not a {model.config.backbone} state dict (missing {missing[:3]}, "
                         f"unexpected {unexpected[:3]})")
    return unused
