"""Bodies of `uvmodel train ...`: resolve the preset, build the datasets, run the loop, write the run folder."""

from __future__ import annotations

import json
import os
import shlex
import sys
from dataclasses import replace
from pathlib import Path

import torch

from graspeval.files import sha256_file
from uvmodel.data.real import VAL_SPLITS, open_real_reader
from uvmodel.hand.layer import HandLayer, hand_layer_for
from uvmodel.train.graspvae_task import VAEDataset, VAETask
from uvmodel.train.loop import train
from uvmodel.train.manocnn_task import MANOCNNTask
from uvmodel.train.pose_noise import calibrate_pose_noise, load_pose_noise, pose_noise_record
from uvmodel.train.presets import manocnn_preset, rgb2uv_preset, vae_preset
from uvmodel.train.rgb2uv_task import RGB2UVTask
from uvmodel.uv import DataConfig, HandObjectDataset, SynthReader
from uvmodel.uv.mapper import UVMapper
from uvmodel.uv.maps_file import load_maps

__all__ = ["reader_datasets", "real_readers", "run_train_manocnn", "run_train_rgb2uv", "run_train_vae",
           "rgb2uv_datasets", "vae_datasets"]


def rgb2uv_datasets(net, augment, data: Path, val: Path | None, seed: int, mapper):
    """(train, val) HandObjectDatasets of synthetic folders for RGB2UV; val None: the first 32 training
    samples without augmentation (a smoke check, said so in the log)."""
    return reader_datasets(net, augment, SynthReader(data), None if val is None else SynthReader(val), seed, mapper)


def real_readers(dataset: str, root: Path, split: str | None, val_split: str | None, mano_dir, objects):
    """(train, val or None) ``uvmodel.data.real.RealReader``s of a FreiHAND / HO3D / DexYCB folder;
    ``val_split`` None: the dataset's default validation split (none for HO3D)."""
    val_split = VAL_SPLITS.get(dataset) if val_split is None else val_split
    train_reader = open_real_reader(dataset, root, split, mano_dir, objects)
    val_reader = None if val_split is None else open_real_reader(dataset, root, val_split, mano_dir, objects)
    return train_reader, val_reader


def reader_datasets(net, augment, train_reader, val_reader, seed: int, mapper):
    """(train, val) HandObjectDatasets of two SampleReaders; val_reader None: the first 32 training
    samples without augmentation."""
    common = dict(image_size=net.image_size, uv_resolution=net.uv_resolution, texture_target=False, seed=seed)
    train_set = HandObjectDataset(train_reader, DataConfig(augment=augment, **common), mapper=mapper)
    val_set = HandObjectDataset(val_reader or train_reader, DataConfig(augment=None, **common), mapper=mapper)
    if val_reader is None:
        val_set = torch.utils.data.Subset(val_set, list(range(min(32, len(val_set)))))
    return train_set, val_set


def run_train_rgb2uv(data: Path, val: Path | None, out: Path, preset: str, *, epochs=None, batch_size=None, lr=None,
                     device: str = "cpu", seed: int = 0, workers: int = 0, root: str | None = None,
                     backbone_weights: Path | None = None, progress: bool = True, log=print,
                     stop_after_steps: int | None = None, init: Path | None = None,
                     contact_loss: str | None = None, contact_pos_weight: float | None = None,
                     decoders: str | None = None, texture_geometry: str | None = None,
                     contact_target: str | None = None, dataset: str = "synth", split: str | None = None,
                     val_split: str | None = None, mano_dir: Path | None = None, objects: Path | None = None):
    """Train RGB2UV with a preset (``uvmodel.train.presets``) into ``out``; resumes from out/last.pt.

    ``dataset`` "synth": ``data`` / ``val`` are ``uvmodel synth`` folders; "freihand", "ho3d", "dexycb":
    ``data`` is the dataset's root, read with ``split`` / ``val_split`` (``uvmodel.data.real``), MANO's
    topology with the atlas generated from ``mano_dir``, object models from ``objects``. ``init``: a checkpoint
    the weights start from; ``contact_loss`` / ``contact_pos_weight``: the contact term's form; ``decoders``,
    ``texture_geometry``, ``contact_target``: override the preset's (``rgb2uv_preset``).
    """
    p = rgb2uv_preset(preset, epochs=epochs, batch_size=batch_size, lr=lr, device=device, seed=seed,
                      workers=workers, root=root, contact_loss=contact_loss, contact_pos_weight=contact_pos_weight,
                      decoders=decoders, texture_geometry=texture_geometry, contact_target=contact_target)
    if dataset == "synth":
        task = RGB2UVTask(p.net, p.weights, preset=p.name, backbone_weights=backbone_weights, init=init)
        train_set, val_set = rgb2uv_datasets(p.net, p.augment, data, val, seed, task.mapper)
        held_out = val is not None
    else:  # the readers first: a joints-only split is refused before the atlas is made
        readers = real_readers(dataset, data, split, val_split, mano_dir, objects)
        task = RGB2UVTask(p.net, p.weights, hand_model=readers[0].hand_model, preset=p.name,
                          backbone_weights=backbone_weights, mano_dir=mano_dir, init=init)
        train_set, val_set = reader_datasets(p.net, p.augment, *readers, seed, task.mapper)
        held_out = readers[1] is not None
    if not held_out:
        log(f"no {'--val' if dataset == 'synth' else 'validation split'}: validating on the first 32 training "
            "samples (not a held-out score)")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if int(os.environ.get("RANK", 0)) == 0:
        (out / "command.json").write_text(json.dumps({
            "command": "uvmodel " + " ".join(shlex.quote(a) for a in sys.argv[1:]), "preset": p.name,
            "data": str(data), "val": None if val is None else str(val), "torch": torch.__version__,
            "backbone_weights": None if backbone_weights is None else str(backbone_weights),
            "init": None if init is None else str(init),
            "dataset": dataset, "split": split, "val_split": val_split,
            "mano_dir": None if mano_dir is None else str(mano_dir), "objects": None if objects is None else str(objects),
            "hand_model": task.hand_model, "uv_atlas": task.mapper.atlas_hash}, indent=1) + "\n")
    return train(task, train_set, val_set, p.train, out, progress=progress, log=log,
                 stop_after_steps=stop_after_steps)


def vae_datasets(preset, data: Path, maps: Path | None, val: Path | None, val_maps: Path | None, noise: float,
                 seed: int, mapper, pose_noise=None):
    """(train, val) VAEDatasets; val None: the first 32 training samples (a smoke check). ``pose_noise`` moves
    the true hands of every set that has no maps file."""
    kw = dict(image_size=preset.image_size, noise=noise, n_points=preset.net.object_points, seed=seed,
              with_contact=preset.net.with_contact)
    train_set = VAEDataset(SynthReader(data), mapper, maps=load_maps(maps),
                           pose_noise=None if maps is not None else pose_noise, **kw)
    if val is None:
        return train_set, torch.utils.data.Subset(train_set, list(range(min(32, len(train_set)))))
    return train_set, VAEDataset(SynthReader(val), mapper, maps=load_maps(val_maps),
                                 pose_noise=None if val_maps is not None else pose_noise, **kw)


def run_train_vae(kind: str, data: Path, maps: Path | None, val: Path | None, val_maps: Path | None, out: Path,
                  preset: str, *, epochs=None, batch_size=None, lr=None, device: str = "cpu", seed: int = 0,
                  workers: int = 0, noise: float = 0.02, pene_region: str = "contact", progress: bool = True,
                  log=print, stop_after_steps: int | None = None, pose_noise: Path | None = None,
                  kl_weight: float | None = None, steps_per_epoch: int | None = None,
                  residual: str | None = None):
    """Train GraspVAE (``kind`` "graspvae") or Hand Only ("handonly") into ``out``; resumes from out/last.pt.
    ``pose_noise``: a file of ``uvmodel train pose-noise``; without maps the true hands are moved by it.
    ``kl_weight``: the weight of L_KL (default: the preset's); ``steps_per_epoch``: a shorter epoch and
    ``residual`` the network's option of that name, instead of the preset's (ablations)."""
    if kind not in ("graspvae", "handonly"):
        raise ValueError(f"kind: expected 'graspvae' or 'handonly', got {kind!r}")
    p = vae_preset(preset, kind == "graspvae", epochs=epochs, batch_size=batch_size, lr=lr, device=device,
                   seed=seed, workers=workers, steps_per_epoch=steps_per_epoch)
    if kl_weight is not None and not kl_weight >= 0:
        raise ValueError(f"--kl-weight: expected >= 0, got {kl_weight}")
    weights = p.weights if kl_weight is None else replace(p.weights, kl=float(kl_weight))
    if residual is not None:
        p = replace(p, net=replace(p.net, residual=residual))
    structured = None
    if pose_noise is not None:
        if maps is not None:
            raise ValueError("--pose-noise: the training inputs are RGB2UV's maps (--maps); expected one of the two")
        structured, _ = load_pose_noise(pose_noise)
    inputs = {"maps": maps is not None, "noise": None if maps is not None else noise}
    if structured is not None:  # recorded, so a resumed run must use the same
        inputs["pose_noise"] = structured.as_dict()
    task = VAETask(p.net, p.image_size, weights=weights, pene_region=pene_region, preset=p.name, data=inputs)
    train_set, val_set = vae_datasets(p, data, maps, val, val_maps, noise, seed, task.mapper, structured)
    if val is None:
        log("no --val: validating on the first 32 training samples (not a held-out score)")
    if maps is None:
        log(f"no --maps: the input maps are the ground truth plus noise ({noise} per vertex, normalised units)"
            + ("" if structured is None else f", the hands first moved by {structured}"))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if int(os.environ.get("RANK", 0)) == 0:
        (out / "command.json").write_text(json.dumps({
            "command": "uvmodel " + " ".join(shlex.quote(a) for a in sys.argv[1:]), "kind": kind, "preset": p.name,
            "data": str(data), "maps": None if maps is None else str(maps), "val": None if val is None else str(val),
            "val_maps": None if val_maps is None else str(val_maps), "noise": noise,
            "pose_noise": None if pose_noise is None else str(pose_noise)}, indent=1) + "\n")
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


def run_pose_noise(pred: Path, data: Path, out: Path, seed: int = 0) -> dict:
    """Measure the VAEs' structured training noise from RGB2UV's predictions ``pred`` (``uvmodel predict``) of the
    validation folder ``data`` and write it to ``out`` (JSON, ``uvmodel.train.pose_noise``); returns the record.
    Raises ValueError naming the file, key or sample on bad input."""
    import numpy as np

    pred = Path(pred)
    try:
        with np.load(pred, allow_pickle=False) as f:
            missing = [k for k in ("sample_id", "hand_joints") if k not in f]
            if missing:
                raise ValueError(f"{pred}: {missing[0]}: expected a predictions file of `uvmodel predict`, found "
                                 f"keys {sorted(f)}")
            ids, joints = [str(s) for s in f["sample_id"]], np.asarray(f["hand_joints"], np.float64)
    except (OSError, EOFError) as exc:
        raise ValueError(f"{pred}: not a readable .npz file ({exc})") from None
    if joints.ndim != 3 or joints.shape[1:] != (21, 3) or len(joints) != len(ids):
        raise ValueError(f"{pred}: hand_joints: expected shape ({len(ids)}, 21, 3), got {joints.shape}")
    reader = SynthReader(data)
    where = {r["id"]: i for i, r in enumerate(reader.records)}
    unknown = [s for s in ids if s not in where]
    if unknown:
        raise ValueError(f"{pred}: sample {unknown[0]!r} is not in {data} ({len(unknown)} of {len(ids)} unknown)")
    gt, aa, betas, transl = [], [], [], []
    for s in ids:
        index = where[s]
        gt.append(reader.read_joints(index))
        a, b, t = reader.hand_params(index)
        aa.append(a), betas.append(b), transl.append(t)
    layer = HandLayer(reader.hand_model, dtype=torch.float64)
    noise, report = calibrate_pose_noise(layer, joints, np.stack(gt), np.stack(aa), np.stack(betas),
                                         np.stack(transl), seed=seed)
    record = pose_noise_record(noise, report, {"predictions": str(pred), "predictions_sha256": sha256_file(pred),
                                               "data": str(data), "split": "validation (the folder given)"})
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(record, indent=1) + "\n")
    return record
