"""Bodies of `uvmodel train ...`: resolve the preset, build the datasets, run the loop, write the run folder."""

from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path

__all__ = ["run_train_rgb2uv", "rgb2uv_datasets"]


def rgb2uv_datasets(net, augment, data: Path, val: Path | None, seed: int, mapper):
    """(train, val) HandObjectDatasets of synthetic folders for RGB2UV; val None: the first 32 training
    samples without augmentation (a smoke check, said so in the log)."""
    from uvmodel.uv import DataConfig, HandObjectDataset, SynthReader

    common = dict(image_size=net.image_size, uv_resolution=net.uv_resolution, texture_target=False, seed=seed)
    train_set = HandObjectDataset(SynthReader(data), DataConfig(augment=augment, **common), mapper=mapper)
    val_reader = SynthReader(val) if val is not None else SynthReader(data)
    val_set = HandObjectDataset(val_reader, DataConfig(augment=None, **common), mapper=mapper)
    if val is None:
        import torch

        val_set = torch.utils.data.Subset(val_set, list(range(min(32, len(val_set)))))
    return train_set, val_set


def run_train_rgb2uv(data: Path, val: Path | None, out: Path, preset: str, *, epochs=None, batch_size=None, lr=None,
                     device: str = "cpu", seed: int = 0, workers: int = 0, root: str | None = None,
                     backbone_weights: Path | None = None, progress: bool = True, log=print,
                     stop_after_steps: int | None = None):
    """Train RGB2UV with a preset (``uvmodel.train.presets``) into ``out``; resumes from out/last.pt."""
    import torch

    from uvmodel.nets.rgb2uv import load_backbone_weights
    from uvmodel.train.loop import train
    from uvmodel.train.presets import rgb2uv_preset
    from uvmodel.train.rgb2uv_task import RGB2UVTask

    p = rgb2uv_preset(preset, epochs=epochs, batch_size=batch_size, lr=lr, device=device, seed=seed,
                      workers=workers, root=root)
    task = RGB2UVTask(p.net, p.weights, preset=p.name)
    if backbone_weights is not None:
        build = task.build_model

        def build_with_weights():
            model = build()
            load_backbone_weights(model, backbone_weights)
            return model

        task.build_model = build_with_weights
    train_set, val_set = rgb2uv_datasets(p.net, p.augment, data, val, seed, task.mapper)
    if val is None:
        log("no --val: validating on the first 32 training samples (not a held-out score)")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    import os

    if int(os.environ.get("RANK", 0)) == 0:
        (out / "command.json").write_text(json.dumps({
            "command": "uvmodel " + " ".join(shlex.quote(a) for a in sys.argv[1:]), "preset": p.name,
            "data": str(data), "val": None if val is None else str(val), "torch": torch.__version__,
            "backbone_weights": None if backbone_weights is None else str(backbone_weights)}, indent=1) + "\n")
    return train(task, train_set, val_set, p.train, out, progress=progress, log=log,
                 stop_after_steps=stop_after_steps)
