"""GraspVAE (conditional VAE over the UV coordinate map, conditioned on the object's points) and the Hand Only VAE."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn as nn

from uvmodel.checks import check_shape

__all__ = ["GraspVAE", "GraspVAEConfig", "GraspVAEOutput", "PointNet", "RESIDUALS"]

RESIDUALS = ("none", "centroid", "map")


@dataclass(frozen=True)
class GraspVAEConfig:
    """Options of GraspVAE / Hand Only.

    uv_resolution: R of the maps it encodes and decodes (a multiple of 8: the decoder starts at R / 8).
    latent: size of z (the paper: 128).
    conditioned: True for Hand+Object (GraspVAE), False for Hand Only (no object input at all).
    in_channels: channels of the encoder input: P_hat (3) and the atlas mask M (1), plus M_con (1) when
        ``with_contact``.
    with_contact: also give the encoder the predicted contact mask.
    object_points: points sampled on the object's surface per sample (the condition O).
    object_features: size of the PointNet feature of O.
    decoder_channels: channels of the decoder's start grid and of its three transposed convolutions.
    residual: what the decoder's map is added to (``GraspVAE.offset``); "none" and "centroid" / "map" are ours,
        not the paper's:
        "none": nothing, the paper's P = De(z (+) O);
        "centroid": the centroid c of P_hat over the atlas mask (the mean (u, v, d) of the hand's texels); the
            encoder sees P_hat - c, so the latent holds the hand's shape and not where P_hat put it in the crop;
        "map": P_hat itself, P = P_hat + De(z (+) O): the decoder's last layer starts at zero, so an untrained
            network returns its input, and training learns only the correction (the encoder sees P_hat).
    """

    uv_resolution: int = 64
    latent: int = 128
    conditioned: bool = True
    with_contact: bool = False
    object_points: int = 512
    object_features: int = 256
    decoder_channels: tuple[int, int, int, int] = (256, 128, 64, 32)
    residual: str = "none"

    def __post_init__(self) -> None:
        if self.residual not in RESIDUALS:
            raise ValueError(f"residual: expected one of {', '.join(RESIDUALS)}, got {self.residual!r}")
        if self.uv_resolution % 8 or self.uv_resolution < 8:
            raise ValueError(f"uv_resolution: expected a multiple of 8, got {self.uv_resolution}")
        if self.latent < 1 or self.object_points < 1:
            raise ValueError(f"latent, object_points: expected >= 1, got {self.latent}, {self.object_points}")

    @property
    def in_channels(self) -> int:
        return 4 + int(self.with_contact)


@dataclass
class GraspVAEOutput:
    """uv: (B, 3, R, R) decoded coordinate map; mu, logvar: (B, latent) of q(z | P_hat, O); z: (B, latent)."""

    uv: torch.Tensor
    mu: torch.Tensor
    logvar: torch.Tensor
    z: torch.Tensor


class PointNet(nn.Module):
    """A shared per-point MLP and max pooling: (B, N, 3) points in metres -> (B, C) feature.

    Points are divided by ``scale_m`` so the MLP sees values of about one.
    """

    def __init__(self, out_features: int = 256, scale_m: float = 0.1) -> None:
        super().__init__()
        self.scale_m = scale_m
        self.mlp = nn.Sequential(nn.Conv1d(3, 64, 1), nn.ReLU(inplace=True), nn.Conv1d(64, 128, 1),
                                 nn.ReLU(inplace=True), nn.Conv1d(128, out_features, 1))

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        check_shape("points", points, ("B", "N", 3))
        return self.mlp((points / self.scale_m).transpose(1, 2)).amax(dim=2)


class GraspVAE(nn.Module):
    """En(P_hat (+ M, M_con), O) -> (mu, logvar); De(z (+) O) -> P.

    Encoder: a torchvision ResNet18 whose first convolution takes ``in_channels``; its pooled feature,
    concatenated with the PointNet feature of O (GraspVAE only), gives mu and logvar. Decoder: a linear
    layer from z (+) O to a grid of R / 8 x R / 8 x c0, then three stride-2 transposed convolutions
    (each doubling the side: R / 8 -> R / 4 -> R / 2 -> R), then a 3x3 convolution to (u, v, d).
    """

    def __init__(self, config: GraspVAEConfig = GraspVAEConfig()) -> None:
        super().__init__()
        import torchvision  # lazy: 1.4 s on top of torch, needed only to build a network (not for its config)

        self.config = c = config
        net = torchvision.models.resnet18(weights=None)
        net.conv1 = nn.Conv2d(c.in_channels, 64, 7, 2, 3, bias=False)
        net.fc = nn.Identity()
        self.encoder = net
        self.pointnet = PointNet(c.object_features) if c.conditioned else None
        cond = c.object_features if c.conditioned else 0
        self.to_stats = nn.Linear(512 + cond, 2 * c.latent)
        c0, c1, c2, c3 = c.decoder_channels
        self.grid = c.uv_resolution // 8
        self.from_latent = nn.Linear(c.latent + cond, c0 * self.grid * self.grid)
        layers = []
        for a, b in ((c0, c1), (c1, c2), (c2, c3)):
            layers += [nn.ConvTranspose2d(a, b, 4, stride=2, padding=1), nn.BatchNorm2d(b), nn.ReLU(inplace=True)]
        self.deconv = nn.Sequential(*layers, nn.Conv2d(c3, 3, 3, padding=1))
        if c.residual == "map":  # an untrained network returns P_hat: training learns the correction only
            nn.init.zeros_(self.deconv[-1].weight)
            nn.init.zeros_(self.deconv[-1].bias)

    def condition(self, object_points: torch.Tensor | None) -> torch.Tensor | None:
        """The PointNet feature of O: (B, object_features), or None for Hand Only."""
        if self.pointnet is None:
            return None
        if object_points is None:
            raise ValueError("object_points: GraspVAE (conditioned) needs the object's points, got None")
        return self.pointnet(object_points)

    def offset(self, maps: torch.Tensor) -> torch.Tensor | None:
        """What ``decode(..., offset)`` adds to the decoder's map (``config.residual``): None ("none"), the
        centroid of P_hat over its atlas mask (channel 3 of ``maps``) as (B, 3, 1, 1) ("centroid"; ``encode``
        subtracts it from P_hat), or P_hat itself (B, 3, R, R) ("map")."""
        mode = self.config.residual
        if mode == "none":
            return None
        P, M = maps[:, :3], maps[:, 3:4]
        if mode == "map":
            return P
        return (P * M).sum(dim=(2, 3), keepdim=True) / M.sum(dim=(2, 3), keepdim=True).clamp_min(1.0)

    def encode(self, maps: torch.Tensor, cond: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        """maps: (B, in_channels, R, R) -> (mu, logvar), each (B, latent)."""
        R = self.config.uv_resolution
        check_shape("maps", maps, ("B", self.config.in_channels, R, R))
        if self.config.residual == "centroid":  # P_hat relative to its centroid, inside the mask (outside stays 0)
            maps = torch.cat([(maps[:, :3] - self.offset(maps)) * maps[:, 3:4], maps[:, 3:]], dim=1)
        feat = self.encoder(maps)
        if cond is not None:
            feat = torch.cat([feat, cond], dim=1)
        mu, logvar = self.to_stats(feat).chunk(2, dim=1)
        return mu, logvar.clamp(-20.0, 10.0)

    def decode(self, z: torch.Tensor, cond: torch.Tensor | None, offset: torch.Tensor | None = None) -> torch.Tensor:
        """z: (B, latent) -> the coordinate map (B, 3, R, R); ``offset``: ``self.offset(maps)`` of the input
        (required unless ``config.residual`` is "none": the decoder's map is relative to it)."""
        check_shape("z", z, ("B", self.config.latent))
        if self.config.residual != "none" and offset is None:
            raise ValueError(f"offset: residual {self.config.residual!r} decodes relative to the input; "
                             "expected self.offset(maps)")
        x = z if cond is None else torch.cat([z, cond], dim=1)
        c0 = self.config.decoder_channels[0]
        out = self.deconv(self.from_latent(x).view(-1, c0, self.grid, self.grid))
        return out if offset is None else out + offset

    def forward(self, maps: torch.Tensor, object_points: torch.Tensor | None = None,
                sample: bool = True) -> GraspVAEOutput:
        """Encode and decode; ``sample`` draws z = mu + sigma eps (training), else z = mu.

        Args:
            maps: (B, in_channels, R, R): P_hat (normalised u, v, d), the atlas mask M (and M_con).
            object_points: (B, N, 3) metres, the object's surface points in the camera frame relative to
                the predicted wrist; None for Hand Only.
        """
        cond = self.condition(object_points)
        mu, logvar = self.encode(maps, cond)
        z = mu + torch.randn_like(mu) * (0.5 * logvar).exp() if sample else mu
        return GraspVAEOutput(self.decode(z, cond, self.offset(maps)), mu, logvar, z)
