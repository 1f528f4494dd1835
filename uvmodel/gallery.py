"""The asset gallery: pictures of the hand in a few poses and of every object beside its convex parts."""

from __future__ import annotations

import html
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from matplotlib.colors import hsv_to_rgb
from PIL import Image, ImageDraw, ImageFont

from graspeval.assets.objects import ObjectLibrary, ObjectModel
from graspeval.report.render import MeshLayer, fit_camera, render
from uvmodel.hand import POSE_NAMES, HandLayer, named_pose

__all__ = ["GalleryEntry", "write_gallery", "object_picture", "hand_picture"]

SKIN = (0.87, 0.67, 0.55)
VIEW_SIZE = 300


@dataclass(frozen=True)
class GalleryEntry:
    """One picture of the gallery: its PNG file name and caption."""

    filename: str
    title: str
    caption: str


def _label(img: np.ndarray, text: str) -> np.ndarray:
    pil = Image.fromarray(img)
    draw = ImageDraw.Draw(pil)
    try:
        font = ImageFont.load_default(size=14)
    except TypeError:  # Pillow without FreeType
        font = ImageFont.load_default()
    draw.text((6, 4), text, fill=(30, 30, 30), font=font)
    return np.asarray(pil)


def _part_colors(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    hues = (np.arange(n) * 0.618034 + rng.uniform()) % 1.0
    return hsv_to_rgb(np.stack([hues, np.full(n, 0.55), np.full(n, 0.9)], axis=1))


def _object_layer(obj: ObjectModel) -> MeshLayer:
    colour = tuple(obj.meta.get("colour") or obj.meta.get("color") or (0.75, 0.75, 0.72))
    if obj.texture_path is not None and obj.uv is not None:
        texture = np.asarray(Image.open(obj.texture_path).convert("RGB"))
        return MeshLayer(obj.vertices, obj.faces, face_uv=obj.uv.uv[obj.uv.uv_faces], texture=texture)
    return MeshLayer(obj.vertices, obj.faces, color=colour[:3])


def object_picture(library: ObjectLibrary, object_id: str) -> np.ndarray:
    """(H, 2W, 3) uint8: the object (textured where it has a texture) beside its convex parts."""
    obj = library.get(object_id)
    parts = library.convex_parts(object_id)
    colors = _part_colors(len(parts))
    part_layers = [MeshLayer(p.vertices, p.faces, color=tuple(c), smooth=False) for p, c in zip(parts, colors)]
    extent = obj.vertices.max(axis=0) - obj.vertices.min(axis=0)
    up = np.eye(3)[int(np.argmax(extent))]
    view = np.array([1.0, 0.8, 0.9]) - 1.7 * up
    cam = fit_camera(obj.vertices, view_dir=view, up=up, width=VIEW_SIZE, height=VIEW_SIZE)
    left = _label(render([_object_layer(obj)], cam), f"{object_id}{' (proxy)' if obj.proxy else ''}")
    right = _label(render(part_layers, cam), f"{len(parts)} convex parts")
    return np.concatenate([left, right], axis=1)


def hand_picture(verts: np.ndarray, faces: np.ndarray, joints: np.ndarray | None,
                 views: list[tuple[str, tuple, tuple]]) -> np.ndarray:
    """(H, n_views * W, 3) uint8 pictures of one hand.

    Args:
        verts: (V, 3) float, metres. faces: (F, 3) int. joints: (21, 3) float, metres, or None.
        views: (label, view_dir, up) per picture, directions in the hand's frame.
    """
    layers = [MeshLayer(verts, faces, color=SKIN)]
    images = []
    for label, view_dir, up in views:
        cam = fit_camera(verts, view_dir=view_dir, up=up, width=VIEW_SIZE, height=VIEW_SIZE)
        img = render(layers, cam)
        if joints is not None:
            img = _draw_skeleton(img, joints, cam)
        images.append(_label(img, label))
    return np.concatenate(images, axis=1)


# Bones of the 21-joint FreiHAND skeleton: wrist to each finger base, then along each finger.
_BONES = [(0, 1 + 4 * f) for f in range(5)] + [(1 + 4 * f + k, 2 + 4 * f + k) for f in range(5) for k in range(3)]
_FINGER_RGB = [(200, 40, 40), (230, 150, 30), (40, 160, 60), (40, 90, 200), (150, 60, 180)]


def _draw_skeleton(img: np.ndarray, joints: np.ndarray, cam) -> np.ndarray:
    p = joints @ cam.rotation.T + cam.translation
    uv = np.stack([cam.fx * p[:, 0] / p[:, 2] + cam.cx, cam.fy * p[:, 1] / p[:, 2] + cam.cy], axis=1)
    pil = Image.fromarray(img)
    draw = ImageDraw.Draw(pil)
    for a, b in _BONES:
        colour = _FINGER_RGB[(b - 1) // 4]
        draw.line([tuple(uv[a]), tuple(uv[b])], fill=colour, width=2)
    for i, (x, y) in enumerate(uv):
        colour = (20, 20, 20) if i == 0 else _FINGER_RGB[(i - 1) // 4]
        draw.ellipse([x - 3, y - 3, x + 3, y + 3], fill=colour)
    return np.asarray(pil)


def _write_html(out_dir: Path, entries: list[GalleryEntry]) -> Path:
    items = "\n".join(
        f'<figure><figcaption><b>{html.escape(e.title)}</b> {html.escape(e.caption)}</figcaption>'
        f'<img src="{html.escape(e.filename)}" alt="{html.escape(e.title)}"></figure>' for e in entries)
    page = (
        "<!doctype html><html><head><meta charset='utf-8'><title>uvgrasp assets</title>"
        "<style>body{font-family:sans-serif;margin:2em;background:#fafafa}figure{margin:0 0 1.5em 0}"
        "img{border:1px solid #ccc;background:#fff;max-width:100%}</style></head><body>"
        "<h1>uvgrasp asset gallery</h1><p>The bundled open hand in a few poses and every object of the "
        "library beside the convex parts that the simulation collides. Generated by <code>make demo</code>."
        f"</p>{items}</body></html>")
    path = out_dir / "index.html"
    path.write_text(page)
    return path


def _posed_hands(model_name: str, mano_dir: Path | None):
    """(pose name, verts (V, 3), joints (21, 3), faces) for every named pose of one model."""
    layer = HandLayer(model_name, mano_dir=mano_dir, dtype=torch.float64)
    poses = torch.as_tensor(np.stack([named_pose(n, layer.data) for n in POSE_NAMES]), dtype=torch.float64)
    with torch.no_grad():
        out = layer(poses)
    faces = np.asarray(layer.data.faces)
    return [(n, out.verts[i].numpy(), out.joints[i].numpy(), faces) for i, n in enumerate(POSE_NAMES)]


# Views in the hand frame (+x towards the fingers, palm towards -y; see the hand npz's `frame`).
HAND_VIEWS = [("back", (0.0, -1.0, 0.0), (1.0, 0.0, 0.0)),
              ("palm", (0.0, 1.0, 0.0), (1.0, 0.0, 0.0)),
              ("side", (0.15, 0.3, -1.0), (1.0, 0.0, 0.0))]


def write_gallery(out_dir: Path, hand_models: tuple[str, ...] = ("openhand-right", "openhand-left"),
                  objects_dir: Path | None = None, mano_dir: Path | None = None,
                  object_ids: tuple[str, ...] | None = None, progress=None) -> Path:
    """Write one PNG per picture and ``index.html`` into ``out_dir``; returns the HTML path.

    ``progress``: optional callable(description) called before each picture (for a progress bar).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    entries: list[GalleryEntry] = []
    for model_name in hand_models:
        for pose, verts, joints, faces in _posed_hands(model_name, mano_dir):
            if progress:
                progress(f"{model_name} {pose}")
            views = HAND_VIEWS if not model_name.endswith("left") else [
                (label, (-d[0], d[1], d[2]), (-u[0], u[1], u[2])) for label, d, u in HAND_VIEWS]
            img = hand_picture(verts, faces, joints, views)
            name = f"hand_{model_name}_{pose}.png"
            Image.fromarray(img).save(out_dir / name)
            entries.append(GalleryEntry(name, f"{model_name}, {pose}",
                                        f"{len(verts)} vertices, {len(faces)} faces; 21 joints drawn "
                                        "(wrist black; thumb red, index orange, middle green, ring blue, little purple)"))
    library = ObjectLibrary(objects_dir)
    for object_id in object_ids or library.ids():
        if progress:
            progress(object_id)
        img = object_picture(library, object_id)
        name = f"object_{object_id}.png"
        Image.fromarray(img).save(out_dir / name)
        obj = library.get(object_id)
        entries.append(GalleryEntry(name, object_id,
                                    f"{'procedural proxy' if obj.proxy else 'real YCB scan'}, "
                                    f"{len(obj.faces)} faces, {obj.volume_cm3:.0f} cm^3, source: {obj.source}"))
    return _write_html(out_dir, entries)
