"""Bodies of `uvmodel train ...`: resolve the preset, build the datasets, run the loop, write the run folder."""

from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path

__all__ = ["load_maps", "run_train_manocnn", "run_train_rgb2uv", "run_train_vae", "rgb2uv_datasets",
           "vae_datasets"]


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

    from uvmodel.train.loop import train
    from uvmodel.train.presets import rgb2uv_preset
    from uvmodel.train.rgb2uv_task import RGB2UVTask

    p = rgb2uv_preset(preset, epochs=epochs, batch_size=batch_size, lr=lr, device=device, seed=seed,
                      workers=workers, root=root)
    task = RGB2UVTask(p.net, p.weights, preset=p.name, backbone_weights=backbone_weights)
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


def load_maps(path: Path | None) -> dict | None:
    """The arrays of a ``uvmodel predict --save-maps`` file (numpy, no pickles), or None."""
    import numpy as np

    if path is None:
        return None
    with np.load(path, allow_pickle=False) as data:
        missing = [k for k in ("sample_id", "uv", "contact_prob", "root_depth", "image_size") if k not in data.files]
        if missing:
            raise ValueError(f"{path}: not a `uvmodel predict --save-maps` file (missing {', '.join(missing)})")
        return {k: data[k] for k in data.files}


def vae_datasets(preset, data: Path, maps: Path | None, val: Path | None, val_maps: Path | None, noise: float,
                 seed: int, mapper):
    """(train, val) VAEDatasets; val None: the first 32 training samples (a smoke check)."""
    import torch

    from uvmodel.train.graspvae_task import VAEDataset
    from uvmodel.uv import SynthReader

    kw = dict(image_size=preset.image_size, noise=noise, n_points=preset.net.object_points, seed=seed,
              with_contact=preset.net.with_contact)
    train_set = VAEDataset(SynthReader(data), mapper, maps=load_maps(maps), **kw)
    if val is None:
        return train_set, torch.utils.data.Subset(train_set, list(range(min(32, len(train_set)))))
    return train_set, VAEDataset(SynthReader(val), mapper, maps=load_maps(val_maps), **kw)


def run_train_vae(kind: str, data: Path, maps: Path | None, val: Path | None, val_maps: Path | None, out: Path,
                  preset: str, *, epochs=None, batch_size=None, lr=None, device: str = "cpu", seed: int = 0,
                  workers: int = 0, noise: float = 0.02, pene_region: str = "contact", progress: bool = True,
                  log=print, stop_after_steps: int | None = None):
    """Train GraspVAE (``kind`` "graspvae") or Hand Only ("handonly") into ``out``; resumes from out/last.pt."""
    import json
    import os

    from uvmodel.train.graspvae_task import VAETask
    from uvmodel.train.loop import train
    from uvmodel.train.presets import vae_preset

    if kind not in ("graspvae", "handonly"):
        raise ValueError(f"kind: expected 'graspvae' or 'handonly', got {kind!r}")
    p = vae_preset(preset, kind == "graspvae", epochs=epochs, batch_size=batch_size, lr=lr, device=device,
                   seed=seed, workers=workers)
    task = VAETask(p.net, p.image_size, pene_region=pene_region, preset=p.name,
                   data={"maps": maps is not None, "noise": None if maps is not None else noise})
    train_set, val_set = vae_datasets(p, data, maps, val, val_maps, noise, seed, task.mapper)
    if val is None:
        log("no --val: validating on the first 32 training samples (not a held-out score)")
    if maps is None:
        log(f"no --maps: the input maps are the ground truth plus noise ({noise} per vertex, normalised units)")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if int(os.environ.get("RANK", 0)) == 0:
        (out / "command.json").write_text(json.dumps({
            "command": "uvmodel " + " ".join(shlex.quote(a) for a in sys.argv[1:]), "kind": kind, "preset": p.name,
            "data": str(data), "maps": None if maps is None else str(maps), "val": None if val is None else str(val),
            "val_maps": None if val_maps is None else str(val_maps), "noise": noise}, indent=1) + "\n")
    return train(task, train_set, val_set, p.train, out, progress=progress, log=log,
                 stop_after_steps=stop_after_steps)


def run_train_manocnn(data: Path, val: Path | None, out: Path, preset: str, *, hand_model: str | None = None,
                      mano_dir: Path | None = None, epochs=None, batch_size=None, lr=None, device: str = "cpu",
                      seed: int = 0, workers: int = 0, root: str | None = None, backbone_weights: Path | None = None,
                      progress: bool = True, log=print, stop_after_steps: int | None = None):
    """Train MANO CNN with the RGB2UV preset of the same name into ``out``; resumes from out/last.pt.

    The hand layer: see ``hand_layer_for``. With a layer of another topology than the data's (a user's MANO on
    the open-hand synthetic data), only the 21 joints are supervised (said in the log and the run's config).
    """
    import os

    import torch

    from graspeval.io.hashing import sha256_file
    from uvmodel.hand.layer import hand_layer_for
    from uvmodel.train.loop import train
    from uvmodel.train.manocnn_task import MANOCNNTask
    from uvmodel.train.presets import manocnn_preset
    from uvmodel.uv import SynthReader
    from uvmodel.uv.mapper import UVMapper

    data_model = SynthReader(data).hand_model
    layer = hand_layer_for(data_model, hand_model, mano_dir)
    p = manocnn_preset(preset, layer.n_shape, epochs=epochs, batch_size=batch_size, lr=lr, device=device, seed=seed,
                       workers=workers, root=root)
    task = MANOCNNTask(p.net, layer, data_model, preset=p.name, backbone_weights=backbone_weights)
    train_set, val_set = rgb2uv_datasets(p.rgb2uv, p.augment, data, val, seed, UVMapper(data_model, p.rgb2uv.uv_resolution))
    if val is None:
        log("no --val: validating on the first 32 training samples (not a held-out score)")
    if task.supervision == "joints":
        log(f"hand layer {layer.name} has not the data's topology ({data_model}): training on the 21 joints only")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    source = Path(layer.data.source) if layer.data.source else None
    if int(os.environ.get("RANK", 0)) == 0:
        (out / "command.json").write_text(json.dumps({
            "command": "uvmodel " + " ".join(shlex.quote(a) for a in sys.argv[1:]), "kind": "manocnn",
            "preset": p.name, "data": str(data), "val": None if val is None else str(val), "torch": torch.__version__,
            "hand_model": layer.name, "hand_model_file": None if source is None else str(source),
            "hand_model_sha256": sha256_file(source) if source is not None and source.is_file() else None,
            "backbone_weights": None if backbone_weights is None else str(backbone_weights)}, indent=1) + "\n")
    return train(task, train_set, val_set, p.train, out, progress=progress, log=log,
                 stop_after_steps=stop_after_steps)
