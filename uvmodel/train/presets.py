"""Named training presets, resolved in one place: network options, data options and loop options per preset."""

from __future__ import annotations

from dataclasses import dataclass, replace

from uvmodel.nets.rgb2uv import RGB2UVConfig
from uvmodel.train.loop import TrainConfig
from uvmodel.train.rgb2uv_task import LossWeights
from uvmodel.uv.augment import AugmentConfig

__all__ = ["PRESET_NAMES", "Preset", "rgb2uv_preset"]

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
# the cpu preset is what it is. The paper preset is the paper's: ResNet50, 256 px, R 256, batch 64,
# 80 epochs, Adam 1e-4 divided by 10 at epochs 20, 40 and 60.
_RGB2UV = {
    "paper": Preset("paper", RGB2UVConfig("resnet50", 256, 256, (256, 128, 64, 32, 32)),
                    TrainConfig(epochs=80, batch_size=64, lr=1e-4, milestones=(20, 40, 60)), AugmentConfig()),
    "cpu": Preset("cpu", RGB2UVConfig("resnet18", 64, 32, (96, 64, 32, 32)),
                  TrainConfig(epochs=20, batch_size=16, lr=1e-3, milestones=(15,), checkpoint_every=50),
                  AugmentConfig(scale=(0.9, 1.1), rotation_rad=0.3, shift=0.05),
                  # L_texture (about 3: 1 - SSIM is about 0.3 times 10) at the paper's weight 10 was 97 % of
                  # the loss, at weight 1 still 88 %, and the map did not learn (val MPJPE 7-9 cm root-relative
                  # after 2-4 epochs); at 0.1 it is about as large as the other terms together
                  LossWeights(texture=0.1)),
    "tiny": Preset("tiny", RGB2UVConfig("resnet18", 64, 16, (16, 16, 8)),
                   TrainConfig(epochs=2, batch_size=4, lr=1e-3, steps_per_epoch=3, checkpoint_every=2), None),
}


def rgb2uv_preset(name: str, **overrides) -> Preset:
    """The named preset with loop options overridden (``epochs``, ``batch_size``, ``lr``, ``seed``, ``workers``,
    ``device``; None values are ignored) and, with ``root``, the root mode."""
    if name not in _RGB2UV:
        raise ValueError(f"--preset: expected one of {', '.join(PRESET_NAMES)}, got {name!r}")
    preset = _RGB2UV[name]
    root = overrides.pop("root", None)
    train = replace(preset.train, **{k: v for k, v in overrides.items() if v is not None})
    net = replace(preset.net, root=root) if root else preset.net
    return replace(preset, train=train, net=net)
