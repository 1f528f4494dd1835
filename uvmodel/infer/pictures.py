"""Pictures of predicted hand meshes beside the ground truth: camera view over the image, and a side view."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from PIL import Image, ImageDraw

from graspeval.assets.hands import load_topology
from graspeval.assets.objects import ObjectLibrary
from graspeval.io.schema import read_hand_set
from graspeval.metrics.penetration import ObjectGeometry, penetration_depth_details
from uvmodel.render import render_mesh

__all__ = ["write_prediction_sheet", "write_refine_sheet", "write_texture_contact_sheet"]

_GT_RGB, _PRED_RGB = (0.35, 0.8, 0.35), (0.9, 0.35, 0.3)


def _render(verts_list, colours, faces, K, size, background=None, ambient: float = 0.35) -> np.ndarray:
    """(size, size, 3) uint8: the meshes (each (V, 3) metres, camera frame) drawn together with their colours
    (each an RGB, or (V, 3) per vertex)."""
    V = len(verts_list[0])
    verts = torch.as_tensor(np.concatenate(verts_list), dtype=torch.float32)[None]
    all_faces = torch.cat([torch.as_tensor(faces, dtype=torch.long) + i * V for i in range(len(verts_list))])
    cols = torch.as_tensor(np.concatenate([np.broadcast_to(np.asarray(c, np.float64), (V, 3)) for c in colours]),
                           dtype=torch.float32)[None]
    out = render_mesh(verts, all_faces, torch.as_tensor(K, dtype=torch.float32)[None], (size, size), cols,
                      ambient=ambient)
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


def write_texture_contact_sheet(data: str | Path, pred_file: str | Path, maps_file: str | Path, out: str | Path,
                                sample_ids: list[str], size: int = 192) -> Path:
    """A PNG with one row per sample, each panel a window about the true hand: image | the predicted mesh
    rendered with the predicted texture map, from the camera | the texture map itself (R x R, atlas texels only)
    | contact on the predicted mesh from the camera: predicted and true (yellow), predicted only (red), true only
    (green), neither (skin).

    data: a ``uvmodel synth`` folder; pred_file: RGB2UV's schema v1 file on those samples (its ``contact``);
    maps_file: the ``--save-maps`` file of the same run (its ``texture``).
    """
    from uvmodel.uv import UVMapper
    from uvmodel.uv.texture_render import render_textured

    data = Path(data)
    pred = read_hand_set(pred_file)
    with np.load(maps_file, allow_pickle=False) as m:
        texture, map_ids = m["texture"], [str(s) for s in m["sample_id"]]
    mapper = UVMapper(str(pred.hand_model), texture.shape[-1])
    atlas = mapper.mask.numpy()
    index = {r["id"]: r for r in json.loads((data / "index.json").read_text())["samples"]}
    faces = load_topology(str(pred.hand_model)).faces
    pos, mpos = {sid: i for i, sid in enumerate(pred.sample_id)}, {sid: i for i, sid in enumerate(map_ids)}
    rows = []
    for sid in sample_ids:
        rec = index[sid]
        image = np.asarray(Image.open(data / rec["image"]).convert("RGB"))
        with np.load(data / rec["labels"], allow_pickle=False) as lab:
            K, true = lab["K"].astype(np.float64), lab["contact"].astype(bool)
            px = lab["hand_verts"].astype(np.float64) @ K.T
        pv = pred.hand_verts[pos[sid]].astype(np.float64)
        # a square window 1.6 x the true hand's image extent: every panel shows the hand, not the whole frame
        px = px[:, :2] / px[:, 2:3]
        centre, side = (px.min(0) + px.max(0)) / 2, 1.6 * float((px.max(0) - px.min(0)).max())
        x0, y0 = centre - side / 2
        Ks = K.copy()
        Ks[0, 2], Ks[1, 2] = K[0, 2] - x0, K[1, 2] - y0
        Ks[:2] *= size / side
        window = Image.fromarray(image).crop((int(round(x0)), int(round(y0)), int(round(x0 + side)),
                                              int(round(y0 + side))))
        bg = np.asarray(window.resize((size, size), Image.BILINEAR), np.float32) / 255.0
        tex = texture[mpos[sid]].astype(np.float32) / 255.0
        shown = render_textured(mapper, torch.as_tensor(pv, dtype=torch.float32)[None], torch.as_tensor(tex)[None],
                                torch.as_tensor(Ks, dtype=torch.float32)[None], (size, size))
        textured = np.where(shown.mask[0].numpy()[..., None], shown.image[0].permute(1, 2, 0).numpy(), 1.0)
        tex_img = np.where(atlas[..., None], tex.transpose(1, 2, 0), 0.25)
        tex_img = np.asarray(Image.fromarray((tex_img * 255).astype(np.uint8)).resize((size, size), Image.NEAREST))
        said = pred.contact[pos[sid]].astype(bool) if pred.contact is not None else np.zeros(len(pv), bool)
        colours = np.tile(np.array(_HAND_RGB), (len(pv), 1))
        colours[said & true], colours[said & ~true], colours[~said & true] = (0.95, 0.85, 0.1), (0.9, 0.2, 0.2), \
            (0.2, 0.75, 0.3)
        contact = _render([pv], [colours], faces, Ks, size, ambient=0.5)
        rows.append(np.hstack([(bg * 255).astype(np.uint8), (np.clip(textured, 0, 1) * 255).astype(np.uint8),
                               tex_img, contact]))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.vstack(rows)).save(out)
    return out


_HAND_RGB, _INSIDE_RGB, _OBJECT_RGB = (0.85, 0.72, 0.6), (0.9, 0.1, 0.1), (0.55, 0.7, 0.9)


def _raster(parts, K, size) -> tuple[np.ndarray, np.ndarray]:
    """(image (size, size, 3) float in [0, 1], mask (size, size) bool) of several meshes drawn together, each
    (verts (V, 3) metres camera frame, faces (F, 3), colours (V, 3))."""
    offsets = np.cumsum([0] + [len(v) for v, _, _ in parts])
    verts = torch.as_tensor(np.concatenate([v for v, _, _ in parts]), dtype=torch.float32)[None]
    faces = torch.cat([torch.as_tensor(np.asarray(f, dtype=np.int64)) + int(o) for (_, f, _), o in zip(parts, offsets)])
    cols = torch.as_tensor(np.concatenate([c for _, _, c in parts]), dtype=torch.float32)[None]
    out = render_mesh(verts, faces, torch.as_tensor(K, dtype=torch.float32)[None], (size, size), cols, ambient=0.35)
    return out.image[0].permute(1, 2, 0).numpy(), out.mask[0].numpy().astype(bool)


def _render_parts(parts, K, size, background=None, xray: int | None = None) -> np.ndarray:
    """(size, size, 3) uint8 of ``_raster``'s meshes over ``background`` (white when None); ``xray``: index of a
    part that is also shown where the others hide it (half and half)."""
    image, mask = _raster(parts, K, size)
    base = np.ones((size, size, 3), np.float32) if background is None else background
    shown = np.where(mask[..., None], 0.8 * image + 0.2 * base if background is not None else image, base)
    if xray is not None:
        alone, alone_mask = _raster([parts[xray]], K, size)
        shown = np.where(alone_mask[..., None], 0.45 * shown + 0.55 * alone, shown)
    return (np.clip(shown, 0, 1) * 255).astype(np.uint8)


def write_refine_sheet(data: str | Path, runs: list[tuple[str, str | Path]], out: str | Path, sample_ids: list[str],
                       size: int = 160, objects: str | None = None) -> Path:
    """A PNG with one row per sample: the image, then for each run (e.g. RGB2UV, then refined) the hand and the
    object from the camera and from the side; hand vertices inside the object (graspeval's winding-number test,
    the one PD uses) in red, with the count and PD written under the views.

    runs: (label, schema v1 file) pairs on the same samples. data: the dataset folder (images, K).
    """
    data = Path(data)
    sets = [(label, read_hand_set(path)) for label, path in runs]
    index = {r["id"]: r for r in json.loads((data / "index.json").read_text())["samples"]}
    faces = load_topology(str(sets[0][1].hand_model)).faces
    library = ObjectLibrary() if objects is None else ObjectLibrary(Path(objects))
    geoms: dict[str, tuple] = {}
    rows = []
    for sid in sample_ids:
        rec = index[sid]
        image = np.asarray(Image.open(data / rec["image"]).convert("RGB"))
        with np.load(data / rec["labels"], allow_pickle=False) as lab:
            K = lab["K"].astype(np.float64)
        Ks = K.copy()
        Ks[:2] *= size / image.shape[0]
        bg = np.asarray(Image.fromarray(image).resize((size, size), Image.BILINEAR), np.float32) / 255.0
        tiles = [(bg * 255).astype(np.uint8)]
        for label, hs in sets:
            i = list(hs.sample_id).index(sid)
            oid, pose = str(hs.object_id[i]), hs.object_pose[i].astype(np.float64)
            if oid not in geoms:
                model = library.get(oid)
                geoms[oid] = (model, ObjectGeometry(model.vertices, model.faces))
            model, geom = geoms[oid]
            hand = hs.hand_verts[i].astype(np.float64)
            pd = penetration_depth_details(hand, geom, "default", pose)
            cols = np.tile(_HAND_RGB, (len(hand), 1))
            cols[pd.inside] = _INSIDE_RGB
            obj = model.vertices @ pose[:3, :3].T + pose[:3, 3]
            ocol = np.tile(_OBJECT_RGB, (len(obj), 1))
            scene = [(obj, model.faces, ocol), (hand, faces, cols)]
            cam = _render_parts(scene, Ks, size, bg, xray=1)
            # side: 90 degrees about the image's down axis, about the hand, far enough for hand and object
            centre = hand.mean(axis=0)
            R = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
            near = np.linalg.norm(obj - centre, axis=1) < 0.2
            extent = max(np.abs((hand - centre) @ R.T)[:, :2].max(), np.abs((obj[near] - centre) @ R.T)[:, :2].max(
                initial=0.0)) * 1.15
            dist = 1.0
            f = size / 2 / extent * dist
            Kside = np.array([[f, 0.0, size / 2], [0.0, f, size / 2], [0.0, 0.0, 1.0]])
            to_side = lambda v: ((v - centre) @ R.T) + np.array([0.0, 0.0, dist])  # noqa: E731
            side = _render_parts([(to_side(v), fc, c) for v, fc, c in scene], Kside, size, xray=1)
            for tile in (cam, side):
                pic = Image.fromarray(tile)
                ImageDraw.Draw(pic).text((3, size - 13), f"{label}: {int(pd.inside.sum())} in, PD {pd.pd_m * 1000:.1f} mm",
                                         fill=(0, 0, 0))
                tiles.append(np.asarray(pic))
        rows.append(np.hstack(tiles))
    header = Image.new("RGB", (rows[0].shape[1], 16), "white")
    draw = ImageDraw.Draw(header)
    draw.text((3, 2), "image", fill=(0, 0, 0))
    for j, (label, _) in enumerate(sets):
        draw.text((3 + size * (1 + 2 * j), 2), f"{label}: camera | side (red: hand vertices inside the object)",
                  fill=(0, 0, 0))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.vstack([np.asarray(header)] + rows)).save(out)
    return out
