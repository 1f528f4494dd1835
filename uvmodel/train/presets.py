"""Named training presets, resolved in one place: network options, data options and loop options per preset."""

from __future__ import annotations

from dataclasses import dataclass, replace

from uvmodel.nets.graspvae import GraspVAEConfig
from uvmodel.nets.manocnn import MANOCNNConfig
from uvmodel.nets.rgb2uv import RGB2UVConfig
from uvmodel.train.graspvae_task import VAEWeights
from uvmodel.train.loop import TrainConfig
from uvmodel.train.rgb2uv_task import LossWeights
from uvmodel.uv.augment import AugmentConfig

__all__ = ["PRESET_NAMES", "MANOCNNPreset", "Preset", "VAEPreset", "manocnn_preset", "rgb2uv_preset", "vae_preset"]

PRESET_NAMES = ("paper", "cpu", "tiny")


@dataclass(frozen=True)
class Preset:
    """A resolved preset: the network, the training loop, the data augmentation and the loss weights."""

    name: str
    net: RGB2UVConfig
    train: TrainConfig
    augment: AugmentConfig | None
    weights: LossWeights = LossWeights()


# Measured on the 2-core development machine (reports/benchmarks.md, bm_rgb2uv): see the README for why
# the cpu preset is what it is. The paper preset is the paper's where the paper gives a value: ResNet50, three
# decoders, batch 64, 80 epochs, Adam 1e-4 divided by 10 at epochs 20, 40 and 60, L = L_P + L_grad + 10 L_Mcon
# + L_V + 10 L_texture with the L1 contact term on M_con. Ours (the paper gives none): 256 px crops, R 256, the
# decoder widths, the texel embedding, the wrist-depth head and its weight.
_RGB2UV = {
    "paper": Preset("paper", RGB2UVConfig("resnet50", 256, 256, (256, 128, 64, 32, 32)),
                    TrainConfig(epochs=80, batch_size=64, lr=1e-4, milestones=(20, 40, 60)), AugmentConfig()),
    # Three decoders at R 128: the contact ceiling (reports/uv/contact_ceiling.md) is 0.96 vertex IoU at R 128
    # with the interpolated target and 0.78 at R 64 (the paper's M_con rule: 0.70 and 0.51 at the best read-back
    # threshold, 0.86 even at infinite R). Widths: the whole ResNet18 is 11.2 M parameters of the 12.5 M that a
    # 25 MB float16 file holds, which left each decoder (32, 32, 16, 16, 8, 8) (the first bank run,
    # assets/models/README.md). Cut after layer3 (layer4 saw a 2 x 2 map of the 64 px crop and held 8.4 M
    # parameters), the encoder is 2.8 M and each decoder gets 4x the width at 8 and 16 texels, (128, 64, 16, 8, 8),
    # and a 4-channel texel embedding: 5.3 M parameters, 0.81 s per training step of the network against 0.69.
    # The contact decoder's gradient reaches the shared encoder at 0.1: at 1, on the first bank run's best
    # checkpoint, the contact term's gradient on the encoder was 3.1x L_P's (norms 0.184 / 0.060 on one batch,
    # scripts/rgb2uv_grad_shares.py), so the encoder served the contact mask first; the contact decoder itself
    # still learns at full rate.
    # The coordinate map is decoded at 32 and upsampled to 128 (coordinate_resolution): with the P decoder also
    # going to 128, validation root-relative MPJPE was 4.26 / 4.02 cm after epochs 1 / 2 (the first bank run,
    # whole ResNet and narrow decoders: 4.81 / 4.42); with P at 32, 5.60 / 3.18, and 2.20 after the third
    # (assets/models/rgb2uv_cpu.pt, committed as rgb2uv_cpu_bank.pt: on validation the shared-trunk file's equal on pose, contact IoU 0.275
    # where it has 0). The contact mask keeps 128.
    "cpu": Preset("cpu", RGB2UVConfig("resnet18", 64, 128, (128, 64, 16, 8, 8), texel_channels=4,
                                      encoder_stages=4, contact_encoder_grad=0.1, coordinate_resolution=32),
                  # 3 epochs of the bank's 21,420 training images (1,339 steps each at about 1.1 steps/s on 2
                  # cores, about 65 minutes), Adam 1e-3 divided by 10 for the last epoch (the first bank run had 4)
                  TrainConfig(epochs=3, batch_size=16, lr=1e-3, milestones=(2,), checkpoint_every=50),
                  AugmentConfig(scale=(0.9, 1.1), rotation_rad=0.3, shift=0.05),
                  # L_texture (about 3: 1 - SSIM is about 0.3 times 10) at the paper's weight 10 was 97 % of
                  # the loss, at weight 1 still 88 %, and the map did not learn (val MPJPE 7-9 cm root-relative
                  # after 2-4 epochs); at 0.1 it is about as large as the other terms together. Rendered on the
                  # detached map, it trains the texture decoder and the encoder, never the coordinate map.
                  # Contact: a positive-weighted BCE plus Dice on the interpolated labels (the paper's L1 on
                  # M_con learned "no contact anywhere": contact texels are 0.8 % of the atlas).
                  # Its weight is 1, not the paper's 10 (the paper's 10 is for its L1): at 10, after one epoch on the
                  # bank, the contact term was 95 % of the loss and its gradient on the shared encoder 3.4 x L_P's
                  # (11 x at initialisation), and validation MPJPE was 7.4 cm root-relative where the shared-trunk
                  # preset had reached 4.1 cm in fewer steps (assets/models/README.md).
                  LossWeights(contact=1.0, texture=0.1, contact_form="bce+dice", contact_target="interpolated",
                              texture_geometry="detached")),
    "tiny": Preset("tiny", RGB2UVConfig("resnet18", 64, 16, (16, 16, 8)),
                   TrainConfig(epochs=2, batch_size=4, lr=1e-3, steps_per_epoch=3, checkpoint_every=2), None),
}


def rgb2uv_preset(name: str, **overrides) -> Preset:
    """The named preset with loop options overridden (``epochs``, ``batch_size``, ``lr``, ``seed``, ``workers``,
    ``device``; None values are ignored), with ``root`` the root mode, ``decoders`` (separate|shared) the
    network's decoders, ``contact_loss`` (``rgb2uv_task.CONTACT_FORMS``) / ``contact_pos_weight`` the contact
    term's form, ``contact_target`` (paper|interpolated) its target and ``texture_geometry`` (attached|detached) what L_texture's gradient reaches."""
    if name not in _RGB2UV:
        raise ValueError(f"--preset: expected one of {', '.join(PRESET_NAMES)}, got {name!r}")
    preset = _RGB2UV[name]
    net_options = {k: v for k in ("root", "decoders") if (v := overrides.pop(k, None)) is not None}
    loss = {k: v for k, v in (("contact_form", overrides.pop("contact_loss", None)),
                              ("contact_pos_weight", overrides.pop("contact_pos_weight", None)),
                              ("contact_target", overrides.pop("contact_target", None)),
                              ("texture_geometry", overrides.pop("texture_geometry", None))) if v is not None}
    train = replace(preset.train, **{k: v for k, v in overrides.items() if v is not None})
    return replace(preset, train=train, net=replace(preset.net, **net_options),
                   weights=replace(preset.weights, **loss))


@dataclass(frozen=True)
class VAEPreset:
    """A resolved GraspVAE / Hand Only preset: the network, the loop, and the crop size of the RGB2UV maps
    it reads (the matching RGB2UV preset's image size) and the loss weights."""

    name: str
    net: GraspVAEConfig
    train: TrainConfig
    image_size: int
    weights: VAEWeights = VAEWeights()


_VAE = {
    # the paper: latent 128, maps of the paper RGB2UV (256 px, R 256), Adam 1e-4 / 10 at 20, 40, 60
    "paper": VAEPreset("paper", GraspVAEConfig(uv_resolution=256, latent=128),
                       TrainConfig(epochs=80, batch_size=64, lr=1e-4, milestones=(20, 40, 60)), 256),
    # maps of the cpu RGB2UV (64 px crops, R 32)
    # (decoder 128-64-32-32: with the ResNet18 encoder the float16 file stays under 25 MB); ours, not the paper's:
    # P = P_hat + De(z (+) O) and L_KL at 1e-4 (reports/vae/kl_ablation.md: with the paper's De(z (+) O) the decode of
    # z_0 is worse than its input after 300 steps at every weight tried), 3 epochs with lr / 10 for the last
    "cpu": VAEPreset("cpu", GraspVAEConfig(uv_resolution=32, latent=128, object_points=512,
                                           decoder_channels=(128, 64, 32, 32), residual="map"),
                     TrainConfig(epochs=3, batch_size=32, lr=1e-3, milestones=(2,), checkpoint_every=50), 64,
                     VAEWeights(kl=1e-4)),
    "tiny": VAEPreset("tiny", GraspVAEConfig(uv_resolution=16, latent=16, object_points=64,
                                             object_features=32, decoder_channels=(16, 16, 8, 8)),
                      TrainConfig(epochs=2, batch_size=4, lr=1e-3, steps_per_epoch=3, checkpoint_every=2), 64),
}


def vae_preset(name: str, conditioned: bool, **overrides) -> VAEPreset:
    """The named GraspVAE (``conditioned``) or Hand Only preset, loop options overridden as ``rgb2uv_preset``."""
    if name not in _VAE:
        raise ValueError(f"--preset: expected one of {', '.join(PRESET_NAMES)}, got {name!r}")
    p = _VAE[name]
    train = replace(p.train, **{k: v for k, v in overrides.items() if v is not None})
    return replace(p, train=train, net=replace(p.net, conditioned=conditioned))


@dataclass(frozen=True)
class MANOCNNPreset:
    """A resolved MANO CNN preset: the network, the loop and the augmentation of the RGB2UV preset of the same
    name (same backbone, crop, epochs, batch, learning rate), and that preset's RGB2UV options (its data
    pipeline's UV resolution; the maps themselves are not used)."""

    name: str
    net: MANOCNNConfig
    train: TrainConfig
    augment: AugmentConfig | None
    rgb2uv: RGB2UVConfig


def manocnn_preset(name: str, n_shape: int, **overrides) -> MANOCNNPreset:
    """The MANO CNN counterpart of ``rgb2uv_preset(name)``: its backbone, image size, root mode, loop options
    and augmentation; ``n_shape`` is the hand layer's shape count. Overrides as ``rgb2uv_preset``."""
    p = rgb2uv_preset(name, **overrides)
    hidden = 64 if name == "tiny" else 512
    net = MANOCNNConfig(p.net.backbone, p.net.image_size, n_shape, hidden, p.net.root, p.net.root_scale_m)
    return MANOCNNPreset(p.name, net, p.train, p.augment, p.net)
