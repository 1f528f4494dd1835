"""RGB2UV maps for tests: an untrained tiny RGB2UV (seed 0) run on the first demo samples, saved as
`uvmodel predict --save-maps` saves them."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import torch

DEMO = Path("assets/demo")


def write_tiny_maps(folder: Path, n: int) -> Path:
    """folder/maps.npz (and folder/p.npz, the predictions) of the first ``n`` demo samples; returns the maps file."""
    from uvmodel.infer.predict import load_rgb2uv, predict_dataset, write_prediction
    from uvmodel.nets.rgb2uv import RGB2UV
    from uvmodel.checkpoint import save_checkpoint
    from uvmodel.train.presets import rgb2uv_preset
    from uvmodel.uv import DataConfig, HandObjectDataset, SynthReader

    net = rgb2uv_preset("tiny").net
    torch.manual_seed(0)
    save_checkpoint(folder / "r.pt", kind="rgb2uv", config={"task": {"net": asdict(net)}},
                    model=RGB2UV(net).state_dict())
    model, _ = load_rgb2uv(folder / "r.pt")
    ds = HandObjectDataset(SynthReader(DEMO), DataConfig(image_size=64, uv_resolution=16, texture_target=False))
    write_prediction(folder / "p.npz", *predict_dataset(model, ds, "object", indices=range(n)), "openhand-right", {},
                     maps=folder / "maps.npz")
    return folder / "maps.npz"
