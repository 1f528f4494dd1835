"""`uvmodel predict`: RGB2UV over a dataset (or a user's images) -> schema v1 prediction file, its record, UV maps."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from rich.progress import Progress

from graspeval.assets.hands import load_topology
from graspeval.files import sha256_file
from graspeval.io.schema import write_hand_set
from uvmodel.checkpoint import load_checkpoint, model_from_checkpoint
from uvmodel.infer.predict_manocnn import run_predict_manocnn
from uvmodel.nets.rgb2uv import RECORD_DEFAULTS, RGB2UV, RGB2UVConfig
from uvmodel.uv import DataConfig, HandObjectDataset, SynthReader
from uvmodel.uv.augment import crop_view, warp_image
from uvmodel.uv.augment import hand_box as box_of
from uvmodel.uv.dataset import library_mesh
from uvmodel.uv.decode import decode_batch
from uvmodel.uv.mapper import UVMapper
from uvmodel.uv.maps_file import carry_map

__all__ = ["Prediction", "load_rgb2uv", "predict_dataset", "predict_images", "run_predict", "write_prediction"]


@dataclass
class Prediction:
    """RGB2UV's output for N samples (camera frame of the given images, metres).

    verts: (N, V, 3) float32; joints: (N, 21, 3) float32; contact: (N, V) bool; root_depth: (N,) metres;
    uv: (N, 3, R, R) float32 P_hat; contact_prob: (N, 1, R, R) float32; texture: (N, 3, R, R) float32 in [0, 1];
    K_crop: (N, 3, 3) the crops' intrinsics (what P_hat's (u, v) refer to); image_size: crop side, pixels.
    """

    verts: np.ndarray
    joints: np.ndarray
    contact: np.ndarray
    root_depth: np.ndarray
    uv: np.ndarray
    contact_prob: np.ndarray
    texture: np.ndarray
    K_crop: np.ndarray
    image_size: int


def load_rgb2uv(path: str | Path, device: str = "cpu"):
    """(model in eval mode, its checkpoint dict) from an RGB2UV checkpoint (weights only; float16 weights
    are read back as float32). A config without ``decoders`` is the shared trunk (``RECORD_DEFAULTS``); the
    contact decision threshold is the checkpoint's ``contact_threshold`` (chosen on the validation split by
    the training loop), 0.5 when the file has none."""
    ckpt = load_checkpoint(path, "rgb2uv")
    model = model_from_checkpoint(ckpt, path, RGB2UVConfig, RGB2UV, "RGB2UV", RECORD_DEFAULTS)
    model.contact_threshold = float(ckpt.get("contact_threshold", 0.5))
    return model.to(device).eval(), ckpt


def _stack(parts: list[dict], S: int) -> Prediction:
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    return Prediction(cat["verts"].astype(np.float32), cat["joints"].astype(np.float32), cat["contact"].astype(bool),
                      cat["root_depth"].astype(np.float64), cat["uv"].astype(np.float32),
                      cat["contact_prob"].astype(np.float32), cat["texture"].astype(np.float32),
                      cat["K_crop"].astype(np.float64), S)


def _resampled(part: dict, source, target) -> dict:
    """A batch's maps (P_hat, M_con (B, 1, R, R), texture) carried from ``source``'s R to ``target``'s through the
    mesh, as ``resample_maps`` carries a whole file."""
    return {**part, "uv": carry_map(part["uv"], source, target),
            "contact_prob": carry_map(part["contact_prob"], source, target),
            "texture": np.clip(carry_map(part["texture"], source, target), 0.0, 1.0)}


@torch.no_grad()
def predict_dataset(model, dataset, root: str, batch_size: int = 16, progress=None,
                    indices: list[int] | None = None,
                    maps_resolution: int | None = None) -> tuple[list[str], list[str], np.ndarray, Prediction]:
    """Run ``model`` over a HandObjectDataset without augmentation (its crop camera is the source camera
    moved in the image plane only, so its frame is the source camera's); ``indices``: a subset.
    ``maps_resolution``: keep the maps at this R instead of the network's (each batch carried through the mesh
    as it is made, so a large split's maps fit in memory: at R 128, 21,420 samples' maps take about 10 GB).

    Returns (sample ids, object ids, object poses (N, 4, 4), Prediction). ``progress(n)`` after each batch.
    """
    if dataset.config.augment is not None:
        raise ValueError("dataset: expected no augmentation (DataConfig.augment=None) for prediction")
    device = next(model.parameters()).device
    mapper = dataset.mapper.to(device)
    topology = load_topology(dataset.reader.hand_model)
    subset = dataset if indices is None else torch.utils.data.Subset(dataset, list(indices))
    loader = torch.utils.data.DataLoader(subset, batch_size=batch_size, shuffle=False)
    target = None
    if maps_resolution is not None and maps_resolution != mapper.resolution:
        target = UVMapper(dataset.reader.hand_model, maps_resolution, sampling=mapper.sampling)
        source = UVMapper(dataset.reader.hand_model, mapper.resolution, sampling=mapper.sampling)
    ids, objects, poses, parts = [], [], [], []
    for batch in loader:
        part = decode_batch(model, mapper, topology, batch["image"].to(device), batch["K"].to(device),
                            batch["object_centre"].to(device), root, batch["root_depth"].to(device))
        parts.append(part if target is None else _resampled(part, source, target))
        ids += list(batch["sample_id"])
        objects += list(batch["object_id"])
        poses.append(batch["object_pose"].numpy())
        if progress:
            progress(len(batch["sample_id"]))
    return ids, objects, np.concatenate(poses), _stack(parts, model.config.image_size)


@torch.no_grad()
def predict_images(model, images, K, object_id: list[str], object_pose, hand_box=None, root_depth=None,
                   hand_model: str = "openhand-right", objects_dir=None) -> Prediction:
    """RGB2UV on a user's own images.

    Args:
        images: (B, H, W, 3) uint8 RGB (numpy or tensor) or (B, 3, H, W) float in [0, 1].
        K: (B, 3, 3) float, intrinsics in pixels. object_id: B object ids of the library (or ``objects_dir``).
        object_pose: (B, 4, 4) float, object model -> camera (OpenCV), metres.
        hand_box: (B, 4) float pixels (x0, y0, x1, y1) of the hand; None: the box of the projected object,
            which the hand holds (the crop then covers the object at 1.5 x its size).
        root_depth: (B,) metres, the wrist depth, to decode in "gt" root mode; None: the model's root head.

    Returns:
        Prediction in the images' camera frame.
    """
    images = torch.as_tensor(np.array(images) if isinstance(images, np.ndarray) else images)
    if images.dtype == torch.uint8:
        images = images.permute(0, 3, 1, 2).float() / 255.0
    B = images.shape[0]
    K, object_pose = np.asarray(K, np.float64), np.asarray(object_pose, np.float64)
    if K.shape != (B, 3, 3) or object_pose.shape != (B, 4, 4) or len(object_id) != B:
        raise ValueError(f"expected K (B, 3, 3), object_pose (B, 4, 4) and B object ids for B = {B} images, got "
                         f"{K.shape}, {object_pose.shape}, {len(object_id)}")
    S = model.config.image_size
    crops, Ks, centres = [], [], []
    for b in range(B):
        mesh = library_mesh(None if objects_dir is None else str(objects_dir), object_id[b])
        if mesh is None:
            raise ValueError(f"object_id[{b}]: {object_id[b]!r} is not in the object library")
        ov = np.asarray(mesh[0], np.float64) @ object_pose[b, :3, :3].T + object_pose[b, :3, 3]
        if hand_box is None:
            px = ov @ K[b].T
            centre_px, side = box_of(px[:, :2] / px[:, 2:3])
        else:
            x0, y0, x1, y1 = np.asarray(hand_box[b], np.float64)
            centre_px, side = np.array([(x0 + x1) / 2, (y0 + y1) / 2]), max(x1 - x0, y1 - y0)
        view = crop_view(K[b], centre_px, 1.5 * max(side, 1.0), S)
        crops.append(warp_image(images[b], K[b], view))
        Ks.append(view.K)
        centres.append(ov.mean(axis=0))
    device = next(model.parameters()).device
    mapper = UVMapper(hand_model, model.config.uv_resolution).to(device)
    gt = None if root_depth is None else torch.as_tensor(np.asarray(root_depth), dtype=torch.float32, device=device)
    part = decode_batch(model, mapper, load_topology(hand_model), torch.stack(crops).to(device),
                         torch.as_tensor(np.stack(Ks), dtype=torch.float32, device=device),
                         torch.as_tensor(np.stack(centres), dtype=torch.float32, device=device),
                         "object" if gt is None else "gt", gt)
    return _stack([part], S)


def write_prediction(out: Path, ids, objects, poses, pred: Prediction, hand_model: str, record: dict,
                     maps: Path | None = None, contact_threshold: float = 0.5) -> Path:
    """Write the schema v1 file (validated by graspeval first), pred.json beside it and, with ``maps``, the UV maps
    (with ``contact_threshold``, the probability at which the network's contact decision was made)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_hand_set(out, sample_id=ids, hand_verts=pred.verts, hand_model=hand_model, object_id=objects,
                   object_pose=poses.astype(np.float32), hand_joints=pred.joints, contact=pred.contact)
    if maps is not None:
        np.savez_compressed(maps, sample_id=np.asarray(ids), uv=pred.uv, contact_prob=pred.contact_prob.astype(np.float16),
                            texture=(pred.texture * 255 + 0.5).astype(np.uint8), K_crop=pred.K_crop,
                            root_depth=pred.root_depth, image_size=np.asarray(pred.image_size),
                            object_id=np.asarray(objects), object_pose=poses.astype(np.float32),
                            contact_threshold=np.asarray(float(contact_threshold)))
    out.with_name(out.stem + ".json").write_text(json.dumps({**record, "written": time.strftime("%Y-%m-%d %H:%M:%S"),
                                                             "maps": None if maps is None else str(maps)},
                                                            indent=1, sort_keys=True) + "\n")
    return out


def run_predict(checkpoint: Path, data: Path, out: Path, maps: Path | None, root: str | None, device: str = "cpu",
                batch_size: int = 16, console=None, mano_dir: Path | None = None,
                maps_resolution: int | None = None) -> Path:
    """Body of `uvmodel predict`: checkpoint + synthetic dataset folder -> schema v1 file, pred.json, maps
    (at ``maps_resolution`` when given: ``predict_dataset``).

    A MANO CNN checkpoint goes to ``uvmodel.infer.predict_manocnn`` (no maps: it predicts parameters)."""
    if load_checkpoint(checkpoint).get("kind") == "manocnn":
        if maps is not None:
            raise ValueError("--save-maps: a MANO CNN checkpoint predicts hand parameters, not UV maps")
        return run_predict_manocnn(checkpoint, data, out, root, device, batch_size, console, mano_dir)
    if maps_resolution is not None and (maps is None or maps_resolution < 8):
        raise ValueError(f"--maps-resolution: expected >= 8 and --save-maps, got {maps_resolution}"
                         + ("" if maps is not None else " without --save-maps"))

    model, ckpt = load_rgb2uv(checkpoint, device)
    net = model.config
    root = root or net.root
    if root not in ("object", "gt"):
        raise ValueError(f"--root: expected 'object' or 'gt', got {root!r}")
    reader = SynthReader(data)
    mapper = UVMapper(reader.hand_model, net.uv_resolution)
    dataset = HandObjectDataset(reader, DataConfig(image_size=net.image_size, uv_resolution=net.uv_resolution,
                                                   augment=None, texture_target=False), mapper=mapper)
    with Progress(console=console, transient=True) as bar:
        task = bar.add_task("predict", total=len(dataset))
        ids, objects, poses, pred = predict_dataset(model, dataset, root, batch_size,
                                                    progress=lambda n: bar.update(task, advance=n),
                                                    maps_resolution=maps_resolution)
    record = {"checkpoint": str(checkpoint), "checkpoint_sha256": sha256_file(checkpoint),
              "preset": ckpt["config"]["task"].get("preset"), "net": ckpt["config"]["task"]["net"], "root": root,
              "root_note": ("wrist depth = the given object's centre depth + the regressed offset (image and object "
                            "pose only)" if root == "object" else "ground-truth wrist depth (as many published "
                            "evaluations assume)"),
              "data": str(data), "n_samples": len(ids), "hand_model": reader.hand_model,
              "maps_resolution": int(pred.uv.shape[-1])}
    record["contact_threshold"] = float(model.contact_threshold)
    return write_prediction(out, ids, objects, poses, pred, reader.hand_model, record, maps, model.contact_threshold)
