"""Pictures of predicted hand meshes beside the ground truth: camera view over the image, and a side view."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

__all__ = ["write_prediction_sheet"]

_GT_RGB, _PRED_RGB = (0.35, 0.8, 0.35), (0.9, 0.35, 0.3)


def _render(verts_list, colours, faces, K, size, background=None) -> np.ndarray:
    """(size, size, 3) uint8: the meshes (each (V, 3) metres, camera frame) drawn together with their colours."""
    from uvmodel.render import render_mesh

    V = len(verts_list[0])
    verts = torch.as_tensor(np.concatenate(verts_list), dtype=torch.float32)[None]
    all_faces = torch.cat([torch.as_tensor(faces, dtype=torch.long) + i * V for i in range(len(verts_list))])
    cols = torch.as_tensor(np.concatenate([np.tile(c, (V, 1)) for c in colours]), dtype=torch.float32)[None]
    out = render_mesh(verts, all_faces, torch.as_tensor(K, dtype=torch.float32)[None], (size, size), cols,
                      ambient=0.35)
    image = out.image[0].permute(1, 2, 0).numpy()
    mask = out.mask[0].numpy()[..., None]
    base = np.full_like(image, 1.0) if background is None else background
    return (np.clip(np.where(mask, 0.75 * image + 0.25 * base if background is not None else image, base), 0, 1)
            * 255).astype(np.uint8)


def _side_camera(gt: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(R, K, centre, distance m): a camera looking at the true hand from its side (90 degrees about image-down)."""
    centre = gt.mean(axis=0)
    R = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])  # turn about the camera's y axis
    local = (gt - centre) @ R.T
    extent = np.abs(local[:, :2]).max() * 1.4
    f = size / 2 / extent * 0.35
    K = np.array([[f, 0.0, size / 2], [0.0, f, size / 2], [0.0, 0.0, 1.0]])
    return R, K, centre, 0.35


def write_prediction_sheet(data: str | Path, pred_file: str | Path, out: str | Path, sample_ids: list[str],
                           size: int = 192) -> Path:
    """A PNG with one row per sample: image | predicted mesh (red) over the image | ground truth (green) and
    prediction (red) from the camera | both from the side (90 degrees about image-down, about the true hand).

    data: a ``uvmodel synth`` folder (images, labels); pred_file: a schema v1 file on the same samples.
    """
    from PIL import Image

    from graspeval.assets.hands import load_topology
    from graspeval.io.schema import read_hand_set

    data = Path(data)
    pred = read_hand_set(pred_file)
    index = {r["id"]: r for r in json.loads((data / "index.json").read_text())["samples"]}
    faces = load_topology(str(pred.hand_model)).faces
    pos = {sid: i for i, sid in enumerate(pred.sample_id)}
    rows = []
    for sid in sample_ids:
        rec = index[sid]
        image = np.asarray(Image.open(data / rec["image"]).convert("RGB"))
        with np.load(data / rec["labels"], allow_pickle=False) as lab:
            gt, K = lab["hand_verts"].astype(np.float64), lab["K"].astype(np.float64)
        pv = pred.hand_verts[pos[sid]].astype(np.float64)
        scale = size / image.shape[0]
        Ks = K.copy()
        Ks[:2] *= scale
        bg = np.asarray(Image.fromarray(image).resize((size, size), Image.BILINEAR), np.float32) / 255.0
        over = _render([pv], [_PRED_RGB], faces, Ks, size, bg)
        both = _render([gt, pv], [_GT_RGB, _PRED_RGB], faces, Ks, size)
        R, Kside, centre, dist = _side_camera(gt, size)
        side = [((v - centre) @ R.T) + np.array([0.0, 0.0, dist]) for v in (gt, pv)]
        side_img = _render(side, [_GT_RGB, _PRED_RGB], faces, Kside, size)
        rows.append(np.hstack([(bg * 255).astype(np.uint8), over, both, side_img]))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.vstack(rows)).save(out)
    return out
