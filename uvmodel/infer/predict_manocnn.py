"""`uvmodel predict` for a MANO CNN checkpoint: dataset -> hand layer parameters -> schema v1 file and its record."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import torch
from rich.progress import Progress

from graspeval.files import sha256_file
from graspeval.io.schema import write_hand_set
from uvmodel.checkpoint import CheckpointError, load_checkpoint, model_from_checkpoint
from uvmodel.hand.layer import hand_layer_for
from uvmodel.nets.manocnn import MANOCNN, MANOCNNConfig, hand_from_params
from uvmodel.uv import DataConfig, HandObjectDataset, SynthReader
from uvmodel.uv.decode import object_hint
from uvmodel.uv.mapper import UVMapper

__all__ = ["load_manocnn", "predict_manocnn_dataset", "run_predict_manocnn"]

_MAPPER_RESOLUTION = 16  # the data pipeline builds UV targets with a mapper; MANO CNN does not use them


def load_manocnn(path: str | Path, device: str = "cpu", mano_dir: Path | None = None):
    """(model in eval mode, its hand layer, its checkpoint dict) from a MANO CNN checkpoint (weights only;
    float16 weights read back as float32). The layer is the one it was trained with (a mano-* layer needs
    the user's files: ``mano_dir`` or UVGRASP_MANO_DIR)."""
    ckpt = load_checkpoint(path, "manocnn")
    model = model_from_checkpoint(ckpt, path, MANOCNNConfig, MANOCNN, "MANO CNN")
    task = ckpt["config"]["task"]
    try:
        layer = hand_layer_for(task["data_hand_model"], task["hand_model"], mano_dir)
    except KeyError as exc:
        raise CheckpointError(f"{path}: not a usable MANO CNN checkpoint (no {exc.args[0]!r} in its config)") from None
    if layer.n_shape != model.config.n_shape:
        raise ValueError(f"{path}: trained with {model.config.n_shape} shape coefficients, the hand layer "
                         f"{layer.name} has {layer.n_shape}")
    return model.to(device).eval(), layer.to(device), ckpt


@torch.no_grad()
def predict_manocnn_dataset(model, layer, dataset, root: str, batch_size: int = 16, progress=None,
                            indices: list[int] | None = None):
    """Run MANO CNN over a HandObjectDataset without augmentation (its crop frame is the source camera's);
    ``indices``: a subset.

    Returns (sample ids, object ids, object poses (N, 4, 4), verts (N, V, 3), joints (N, 21, 3)), float32 metres.
    """
    if dataset.config.augment is not None:
        raise ValueError("dataset: expected no augmentation (DataConfig.augment=None) for prediction")
    device = next(model.parameters()).device
    S = model.config.image_size
    ids, objects, poses, verts, joints = [], [], [], [], []
    subset = dataset if indices is None else torch.utils.data.Subset(dataset, list(indices))
    for batch in torch.utils.data.DataLoader(subset, batch_size=batch_size, shuffle=False):
        b = {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}
        out = model(b["image"], object_hint(b["object_centre"], b["K"], S))
        hand = hand_from_params(layer, out, b["K"], S, root, b["object_centre"], b["root_depth"])
        verts.append(hand.verts.float().cpu().numpy())
        joints.append(hand.joints.float().cpu().numpy())
        ids += list(batch["sample_id"])
        objects += list(batch["object_id"])
        poses.append(batch["object_pose"].numpy())
        if progress:
            progress(len(batch["sample_id"]))
    return ids, objects, np.concatenate(poses), np.concatenate(verts), np.concatenate(joints)


def run_predict_manocnn(checkpoint: Path, data: Path, out: Path, root: str | None, device: str = "cpu",
                        batch_size: int = 16, console=None, mano_dir: Path | None = None) -> Path:
    """Body of `uvmodel predict` for a MANO CNN checkpoint: schema v1 file (validated by graspeval) + pred.json."""
    model, layer, ckpt = load_manocnn(checkpoint, device, mano_dir)
    root = root or model.config.root
    if root not in ("object", "gt"):
        raise ValueError(f"--root: expected 'object' or 'gt', got {root!r}")
    reader = SynthReader(data)
    R = _MAPPER_RESOLUTION
    dataset = HandObjectDataset(reader, DataConfig(image_size=model.config.image_size, uv_resolution=R,
                                                   augment=None, texture_target=False),
                                mapper=UVMapper(reader.hand_model, R))
    with Progress(console=console, transient=True) as bar:
        task = bar.add_task("predict (MANO CNN)", total=len(dataset))
        ids, objects, poses, verts, joints = predict_manocnn_dataset(
            model, layer, dataset, root, batch_size, progress=lambda n: bar.update(task, advance=n))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_hand_set(out, sample_id=ids, hand_verts=verts, hand_model=layer.name, object_id=objects,
                   object_pose=poses.astype(np.float32), hand_joints=joints)
    record = {"method": "manocnn", "checkpoint": str(checkpoint), "checkpoint_sha256": sha256_file(checkpoint),
              "preset": ckpt["config"]["task"].get("preset"), "net": ckpt["config"]["task"]["net"], "root": root,
              "root_note": ("wrist depth = the given object's centre depth + the regressed offset (image and object "
                            "pose only)" if root == "object" else "ground-truth wrist depth (as many published "
                            "evaluations assume)"),
              "data": str(data), "n_samples": len(ids), "hand_model": layer.name,
              "written": time.strftime("%Y-%m-%d %H:%M:%S")}
    out.with_name(out.stem + ".json").write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
    return out
