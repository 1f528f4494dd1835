"""Pictures of a run's samples: hand and object in the camera frame, from the camera and the side."""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from graspeval.assets.hands import load_topology
from graspeval.assets.objects import ObjectLibrary
from graspeval.io import read_hand_set
from graspeval.metrics.penetration import ObjectGeometry
from graspeval.report.render import MeshLayer, fit_camera, render_xray
from graspeval.report.rundir import RunData, check_source

__all__ = ["Pictures", "WorstSample", "sample_picture", "sample_pictures", "worst_sample_pictures", "worst_samples"]

HAND_COLOR = (0.86, 0.70, 0.58)
INSIDE_COLOR = (0.85, 0.10, 0.10)  # hand vertices inside the object
OBJECT_COLOR = (0.55, 0.65, 0.78)  # objects without texture or colour in their metadata
GHOST = 0.45  # opacity of the hand drawn through the object where the object hides it
# (view direction, up) in the camera frame (OpenCV: x right, y down, z forward)
VIEWS = {"camera view": ((0.0, 0.0, 1.0), (0.0, -1.0, 0.0)),
         "side view (from +x)": ((-1.0, 0.0, 0.0), (0.0, -1.0, 0.0))}
SHOWN_COLUMNS = (("pd_mm", "PD", "mm"), ("siv_cm3", "SIV", "cm^3"), ("sd_cm", "SD", "cm"),
                 ("mpjpe_cm", "MPJPE", "cm"), ("contact_iou", "contact IoU", ""))


@dataclass(frozen=True)
class Pictures:
    """Pictures of picked samples for a report section.

    drawn: (item, PNG) for every picked sample that could be drawn, in the picked order.
    notes: one line per picked sample that could not be drawn, naming it and why (a report shows them
        as text; a picture that fails never fails the run).
    unavailable: why no picture at all could be drawn (inputs gone or changed), else None.
    """

    drawn: tuple[tuple[Any, bytes], ...] = ()
    notes: tuple[str, ...] = ()
    unavailable: str | None = None


@dataclass(frozen=True)
class WorstSample:
    """A sample picked for the report: ``by`` is the ranking column (sd_cm or pd_mm), ``value`` its value."""

    sample_id: str
    object_id: str
    by: str
    value: float
    row: Mapping[str, str]

    def caption(self) -> str:
        """Id, object and the sample's numbers, in report units."""
        parts = [f"{self.sample_id} ({self.object_id})"]
        for key, label, unit in SHOWN_COLUMNS:
            cell = self.row.get(key, "")
            if cell != "":
                parts.append(f"{label} {float(cell):.2f}{' ' + unit if unit else ''}")
            elif key == "sd_cm":
                parts.append("SD not simulated" if not self.row.get("sim_error") else
                             f"SD failed: {self.row['sim_error']}")
        return "; ".join(parts)


def worst_samples(run: RunData, k: int = 8) -> tuple[WorstSample, ...]:
    """The ``k`` ok samples with the largest SD when the run was simulated, else the largest PD.

    Ties are broken by sample_id, so the choice is stable.
    """
    by = "sd_cm" if run.simulated else "pd_mm"
    values = run.values(by)
    rows = {r["sample_id"]: r for r in run.rows}
    ranked = sorted(values.items(), key=lambda kv: (-kv[1], kv[0]))[: int(k)]
    return tuple(WorstSample(sid, rows[sid].get("object_id", ""), by, v, rows[sid]) for sid, v in ranked)


def _object_layer(model: Any, pose: np.ndarray) -> MeshLayer:
    verts = np.asarray(model.vertices, np.float64) @ pose[:3, :3].T + pose[:3, 3]
    if model.uv is not None and model.texture_path is not None and Path(model.texture_path).is_file():
        from PIL import Image

        with Image.open(model.texture_path) as im:
            texture = np.asarray(im.convert("RGB"))
        return MeshLayer(verts, model.faces, face_uv=model.uv.uv[model.uv.uv_faces], texture=texture)
    colour = model.meta.get("colour") or OBJECT_COLOR
    return MeshLayer(verts, model.faces, color=tuple(float(c) for c in colour[:3]), smooth=False)


def _label(image: np.ndarray, text: str) -> np.ndarray:
    from PIL import Image, ImageDraw

    im = Image.fromarray(image)
    ImageDraw.Draw(im).text((6, 4), text, fill=(60, 60, 60))
    return np.asarray(im)


def sample_picture(hand_verts: np.ndarray, hand_faces: np.ndarray, model: Any, object_pose: np.ndarray,
                   inside: np.ndarray | None = None, size: int = 260) -> bytes:
    """PNG of hand and object, camera view and side view side by side.

    Args:
        hand_verts: (V, 3) float, metres, camera frame. hand_faces: (F, 3) int.
        model: ``ObjectModel`` (vertices in its model frame, texture or colour).
        object_pose: (4, 4) float, object model frame -> camera frame.
        inside: (V,) bool, hand vertices inside the object (drawn red), or None. Parts of the
            hand hidden by the object are blended in at ``GHOST`` opacity.
        size: pixels per view (square).
    """
    hand_verts = np.asarray(hand_verts, np.float64)
    pose = np.asarray(object_pose, np.float64)
    if hand_verts.ndim != 2 or hand_verts.shape[1] != 3 or pose.shape != (4, 4):
        raise ValueError(f"hand_verts, object_pose: expected (V, 3) and (4, 4), got {hand_verts.shape} and {pose.shape}")
    colors = np.broadcast_to(np.asarray(HAND_COLOR), hand_verts.shape).copy()
    if inside is not None:
        colors[np.asarray(inside, bool)] = INSIDE_COLOR
    layers = [MeshLayer(hand_verts, np.asarray(hand_faces), vertex_colors=colors), _object_layer(model, pose)]
    points = np.concatenate([hand_verts, layers[1].vertices])
    views = []
    for name, (view_dir, up) in VIEWS.items():
        camera = fit_camera(points, np.array(view_dir), np.array(up), size, size)
        # X-ray: the hand alone, blended in where the object hides it, so penetrating parts show
        image, hand = render_xray(layers, camera, n_front=1, supersample=2)
        hidden = (hand != 255).any(axis=2) & (np.abs(hand.astype(int) - image).sum(axis=2) > 0)
        image[hidden] = (GHOST * hand[hidden] + (1 - GHOST) * image[hidden]).astype(np.uint8)
        views.append(_label(image, name))
    gap = np.full((size, 4, 3), 255, np.uint8)
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.concatenate([views[0], gap, views[1]], axis=1)).save(buf, format="PNG")
    return buf.getvalue()


def _load_inputs(run: RunData):
    """(HandSet, hand faces, object library) of the run's predictions, or raise ValueError with why not."""
    if run.sources is None:
        raise ValueError(f"{run.path} has no sources.json (made before reports recorded their inputs)")
    path, why = check_source(run.sources.get("pred"))
    if path is None:
        raise ValueError(why)
    hs = read_hand_set(path, skip_invalid=True)
    if hs.hand_faces is not None:
        faces = hs.hand_faces
    else:
        faces = load_topology(hs.hand_model, run.sources.get("mano_dir")).faces
    objects_dir = run.sources.get("objects_dir")
    return hs, faces, ObjectLibrary(None if objects_dir is None else Path(objects_dir))


def _draw(hs: Any, faces: np.ndarray, library: Any, geoms: dict[str, Any], i: int, object_id: str,
          size: int) -> bytes:
    model = library.get(object_id)
    if object_id not in geoms:
        geoms[object_id] = ObjectGeometry(model.vertices, model.faces)
    pose = hs.object_pose[i].astype(np.float64)
    local = (hs.hand_verts[i].astype(np.float64) - pose[:3, 3]) @ pose[:3, :3]
    return sample_picture(hs.hand_verts[i], faces, model, pose, geoms[object_id].inside(local), size)


def sample_pictures(run: RunData, picked: Sequence[Any], size: int = 260) -> Pictures:
    """Pictures of items with ``sample_id`` and ``object_id``.

    ``unavailable`` says why when the run's predictions cannot be read back (the report still has every
    number); a sample whose picture cannot be drawn (a degenerate or far-away hand the renderer cannot
    frame) gets a line in ``notes`` instead of a picture.
    """
    if not picked:
        return Pictures(unavailable="no evaluated sample")
    try:
        hs, faces, library = _load_inputs(run)
    except Exception as err:
        return Pictures(unavailable=f"pictures unavailable: {err}")
    index = hs.index_of()
    geoms: dict[str, Any] = {}
    drawn, notes = [], []
    for s in picked:
        if s.sample_id not in index:
            return Pictures(unavailable=f"pictures unavailable: sample {s.sample_id} is not in "
                                        f"{run.sources['pred']['path']}")
        try:
            drawn.append((s, _draw(hs, faces, library, geoms, index[s.sample_id], s.object_id, size)))
        except Exception as err:  # a picture is an illustration: its failure must not fail the report
            notes.append(f"sample {s.sample_id!r}: picture not drawn ({type(err).__name__}: {err})")
    return Pictures(tuple(drawn), tuple(notes))


def worst_sample_pictures(run: RunData, k: int = 8, size: int = 260) -> Pictures:
    """Pictures of the ``k`` worst samples (see ``worst_samples`` and ``sample_pictures``)."""
    return sample_pictures(run, worst_samples(run, k), size)
