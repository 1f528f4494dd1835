"""Training/evaluation samples for RGB2UV: a dataset reader plus consistent crop/augmentation and the UV targets."""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np
import torch
from PIL import Image, ImageDraw

from graspeval.assets.objects import ObjectLibrary, UnknownObjectError
from uvmodel.uv.augment import AugmentConfig, View, colour_jitter, crop_view, draw_view_params, hand_box, warp_image
from uvmodel.uv.camera import UVDConfig
from uvmodel.uv.mapper import UVMapper
from uvmodel.uv.maps import TextureConfig, contact_map, coordinate_map, texture_map

__all__ = ["SAMPLE_KEYS", "DataConfig", "HandObjectDataset", "RawSample", "SampleReader", "SynthReader", "library_mesh",
           "write_sample_sheet"]

# Keys of a dataset item (see ``HandObjectDataset.__getitem__`` for shapes and units).
SAMPLE_KEYS = ("sample_id", "index", "image", "hand_mask", "object_mask", "P", "M", "M_con", "texture",
               "texture_visible", "verts", "joints", "contact", "K", "root_depth", "object_id", "object_pose",
               "object_centre")
_WRIST = 0  # joint order: wrist first (ARCHITECTURE.md)
_ERR_SHAPE = "{sample}: {key}: expected shape {expected}, got {actual}"


@dataclass(frozen=True)
class DataConfig:
    """How a sample becomes a network input and its targets.

    image_size: side in pixels of the square image the network sees (the hand crop).
    uv_resolution: R, texels per side of P, M, M_con and the texture maps.
    crop_pad: crop side = crop_pad x the longest side of the box of the projected hand vertices
        (the ground-truth box, as benchmark protocols give it), divided by the augmentation zoom.
    augment: None (evaluation: deterministic crop, no rotation, no colour change) or the random changes.
    seed: base of every sample's generators, ``(seed, epoch, index)``.
    occlude_with_object: the object mesh hides texels of the texture target (needs the reader's meshes).
    texture_target: compute ``texture`` / ``texture_visible`` (the texture map of the image); training
        does not need them (L_texture is self-supervised), so it switches them off: the item then has
        neither key.
    """

    image_size: int = 256
    uv_resolution: int = 256
    crop_pad: float = 1.5
    augment: AugmentConfig | None = None
    seed: int = 0
    occlude_with_object: bool = True
    texture_target: bool = True
    uvd: UVDConfig = field(default_factory=UVDConfig)
    texture: TextureConfig = field(default_factory=TextureConfig)

    def __post_init__(self) -> None:
        if self.image_size < 8 or self.uv_resolution < 4:
            raise ValueError(f"image_size >= 8 and uv_resolution >= 4 expected, got {self.image_size}, "
                             f"{self.uv_resolution}")
        if not self.crop_pad > 0:
            raise ValueError(f"crop_pad: expected > 0, got {self.crop_pad}")


@dataclass(frozen=True)
class RawSample:
    """One sample as stored, before any crop (camera frame, OpenCV, metres).

    image: (H, W, 3) uint8 RGB. seg: (H, W) uint8, 0 background, 1 hand, 2 object (visible pixels).
    verts: (V, 3) float32, metres. joints: (21, 3) float32, metres, wrist first.
    K: (3, 3) float32, pixels. object_pose: (4, 4) float32, object model -> camera.
    contact: (V,) bool, hand vertices within 4 mm of the object.
    """

    sample_id: str
    image: np.ndarray
    seg: np.ndarray
    verts: np.ndarray
    joints: np.ndarray
    K: np.ndarray
    object_id: str
    object_pose: np.ndarray
    contact: np.ndarray


class SampleReader(Protocol):
    """What a dataset layout provides (synthetic now; FreiHAND / HO3D / DexYCB readers later)."""

    hand_model: str

    def __len__(self) -> int: ...

    def read(self, index: int) -> RawSample: ...

    def object_mesh(self, object_id: str) -> tuple[np.ndarray, np.ndarray] | None:
        """(verts (Vo, 3) metres model frame, faces (Fo, 3) int) or None when unknown."""
        ...


def _check_raw(raw: RawSample, n_verts: int) -> None:
    """ValueError naming the sample and key unless the arrays have the documented shapes."""
    H, W = raw.image.shape[:2]
    expected = {"image": (H, W, 3), "seg": (H, W), "verts": (n_verts, 3), "joints": (21, 3), "K": (3, 3),
                "object_pose": (4, 4), "contact": (n_verts,)}
    for key, shape in expected.items():
        actual = np.shape(getattr(raw, key))
        if actual != shape:
            raise ValueError(_ERR_SHAPE.format(sample=raw.sample_id, key=key, expected=shape, actual=actual))


class SynthReader:
    """Reader of the ``uvmodel synth`` layout (``uvmodel.data.synth_files.LAYOUT``): index.json,
    images/, masks/, labels/<id>.npz; object meshes from the bundled library (or ``objects``)."""

    hand_model = "openhand-right"

    def __init__(self, root: str | Path, objects: str | Path | None = None) -> None:
        self.root = Path(root)
        path = self.root / "index.json"
        if not path.is_file():
            raise ValueError(f"{self.root}: expected a synthetic dataset (index.json), found none")
        self.records = json.loads(path.read_text())["samples"]
        self._objects = objects

    def __len__(self) -> int:
        return len(self.records)

    def read(self, index: int) -> RawSample:
        rec = self.records[index]
        image = np.array(Image.open(self.root / rec["image"]).convert("RGB"))
        seg = np.array(Image.open(self.root / rec["mask"]))
        with np.load(self.root / rec["labels"], allow_pickle=False) as lab:
            return RawSample(rec["id"], image, seg, lab["hand_verts"], lab["hand_joints"], lab["K"],
                             str(lab["object_id"]), lab["object_pose"], lab["contact"].astype(bool))

    def object_mesh(self, object_id: str) -> tuple[np.ndarray, np.ndarray] | None:
        return library_mesh(None if self._objects is None else str(self._objects), object_id)

    def read_joints(self, index: int) -> np.ndarray:
        """(21, 3) metres, camera frame: sample ``index``'s true joints (without reading its image)."""
        with np.load(self.root / self.records[index]["labels"], allow_pickle=False) as lab:
            return lab["hand_joints"]

    def hand_params(self, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The hand's parameters of sample ``index``, as the labels store them (camera frame): axis_angle
        (16, 3) radians, betas (S,), transl (3,) metres; the hand layer of ``hand_model`` gives the labels'
        vertices back from them. Raises ValueError naming the file and key when one is missing."""
        path = self.root / self.records[index]["labels"]
        with np.load(path, allow_pickle=False) as lab:
            missing = [k for k in ("hand_axis_angle", "hand_betas", "hand_transl") if k not in lab]
            if missing:
                raise ValueError(f"{path}: {missing[0]}: expected the hand's parameters, found keys {sorted(lab)}")
            return lab["hand_axis_angle"], lab["hand_betas"], lab["hand_transl"]


@functools.lru_cache(maxsize=64)
def library_mesh(objects: str | None, object_id: str) -> tuple[np.ndarray, np.ndarray] | None:
    try:
        obj = _library(objects).get(object_id)
    except UnknownObjectError:
        return None
    return obj.vertices, obj.faces


@functools.lru_cache(maxsize=4)
def _library(objects: str | None):
    return ObjectLibrary() if objects is None else ObjectLibrary(Path(objects))


class HandObjectDataset(torch.utils.data.Dataset):
    """Network inputs and UV targets of a reader's samples, cropped around the hand and augmented.

    Convention (how the augmentation stays consistent): the crop, zoom and in-plane rotation are
    one new camera (``uvmodel.uv.augment.crop_view``) with the same centre as the source camera,
    turned about its optical axis by the drawn angle, with new intrinsics K. The image is resampled
    into it, and the 3D labels (verts, joints, object pose) are ROTATED with the camera
    (X' = R X), so K keeps the pinhole form (no skew) and depths are unchanged. Every target
    (P, M_con, texture, masks) is then built from the new camera: projecting ``verts`` with ``K``
    lands on the image's hand. Colour jitter changes the image (and the texture target, sampled
    from the network's input image) only.

    Randomness: sample ``index`` in epoch ``epoch`` (``set_epoch``) draws its geometry from
    ``numpy.random.default_rng([seed, epoch, index, 0])`` and its colour from
    ``[seed, epoch, index, 1]``: same seed, epoch and index give the same item, in any worker.

    Args:
        reader: a ``SampleReader``.
        config: the ``DataConfig``.
        mapper: the hand topology's UVMapper at ``config.uv_resolution``; None builds it (disk cached).
    """

    def __init__(self, reader: SampleReader, config: DataConfig = DataConfig(), mapper=None) -> None:
        self.reader, self.config, self.epoch = reader, config, 0
        self.mapper = mapper if mapper is not None else UVMapper(reader.hand_model, config.uv_resolution)
        if self.mapper.resolution != config.uv_resolution:
            raise ValueError(f"mapper: expected resolution {config.uv_resolution}, got {self.mapper.resolution}")

    def __len__(self) -> int:
        return len(self.reader)

    def set_epoch(self, epoch: int) -> None:
        """Draw new augmentations: the generators are keyed by (seed, epoch, index)."""
        self.epoch = int(epoch)

    def view_of(self, raw: RawSample, rng: np.random.Generator) -> View:
        """The output camera of a sample: hand-box crop, then the drawn zoom, rotation and shift."""
        cfg = self.config
        verts = raw.verts.astype(np.float64)
        px = verts @ raw.K.astype(np.float64).T
        centre, side = hand_box(px[:, :2] / px[:, 2:3])
        zoom, angle, shift = draw_view_params(rng, cfg.augment)
        side = max(side, 1.0) * cfg.crop_pad / zoom
        return crop_view(raw.K, centre + shift * side, side, cfg.image_size, angle)

    def __getitem__(self, index: int) -> dict:
        """One sample; tensors float32 unless stated, S = ``image_size``, R = ``uv_resolution``:

        sample_id str; index int; image (3, S, S) in [0, 1]; hand_mask, object_mask (1, S, S) 0/1
        (the visible-pixel segmentation, warped with nearest sampling); P (3, R, R) normalised
        (u, v, d) (``uvmodel.uv.camera``); M (1, R, R) atlas mask; M_con (1, R, R) contact mask;
        texture (3, R, R) image colours of the visible texels, 0 elsewhere; texture_visible (1, R, R);
        verts (V, 3), joints (21, 3) metres, camera frame of the crop; contact (V,) bool; K (3, 3)
        pixels of the crop; root_depth () metres (wrist z, what T^-1 needs); object_id str;
        object_pose (4, 4) object model -> crop camera; object_centre (3,) metres, crop camera, the
        mean of the object's mesh vertices (the pose's translation when the reader has no mesh).
        """
        if not 0 <= index < len(self):
            raise IndexError(f"index {index} out of range for {len(self)} samples")
        raw = self.reader.read(index)
        _check_raw(raw, self.mapper.n_verts)
        seed = [self.config.seed, self.epoch, int(index)]
        view = self.view_of(raw, np.random.default_rng(seed + [0]))
        image = warp_image(torch.as_tensor(raw.image, dtype=torch.float32).permute(2, 0, 1) / 255.0, raw.K, view)
        seg = warp_image(torch.as_tensor(raw.seg, dtype=torch.float32)[None], raw.K, view, mode="nearest")
        if self.config.augment is not None and self.config.augment.has_colour:
            image = colour_jitter(image, np.random.default_rng(seed + [1]), self.config.augment)
        rot4 = np.eye(4)
        rot4[:3, :3] = view.rotation
        verts = raw.verts.astype(np.float64) @ view.rotation.T
        joints = raw.joints.astype(np.float64) @ view.rotation.T
        pose = rot4 @ raw.object_pose.astype(np.float64)
        out = {"sample_id": raw.sample_id, "index": int(index), "image": image,
               "hand_mask": (seg == 1).float(), "object_mask": (seg == 2).float(),
               **self._uv_targets(image, verts, joints, raw, pose, view),
               "verts": torch.as_tensor(verts, dtype=torch.float32),
               "joints": torch.as_tensor(joints, dtype=torch.float32),
               "contact": torch.as_tensor(raw.contact, dtype=torch.bool),
               "K": torch.as_tensor(view.K, dtype=torch.float32),
               "root_depth": torch.tensor(joints[_WRIST, 2], dtype=torch.float32),
               "object_id": raw.object_id, "object_pose": torch.as_tensor(pose, dtype=torch.float32),
               "object_centre": torch.as_tensor(self._object_centre(raw.object_id, pose), dtype=torch.float32)}
        return out

    def _object_centre(self, object_id: str, pose: np.ndarray) -> np.ndarray:
        """(3,) metres, camera frame: the posed mean of the object's mesh vertices."""
        mesh = self.reader.object_mesh(object_id)
        centre = np.zeros(3) if mesh is None else np.asarray(mesh[0], np.float64).mean(axis=0)
        return pose[:3, :3] @ centre + pose[:3, 3]

    def _uv_targets(self, image, verts, joints, raw, pose, view) -> dict[str, torch.Tensor]:
        """P, M, M_con and the visible texture, computed in float64 from the crop camera."""
        cfg, mapper = self.config, self.mapper
        v = torch.as_tensor(verts)[None]
        K = torch.as_tensor(view.K)[None]
        size = (view.size, view.size)
        root = torch.tensor([joints[_WRIST, 2]], dtype=torch.float64)
        P = coordinate_map(mapper, v, K, size, root, cfg.uvd)
        m_con = contact_map(mapper, torch.as_tensor(raw.contact, dtype=torch.bool)[None])
        maps = {"P": P[0].float(), "M": mapper.mask[None].float(), "M_con": m_con.float()}
        if not cfg.texture_target:
            return maps
        occluders = None
        mesh = self.reader.object_mesh(raw.object_id) if cfg.occlude_with_object else None
        if mesh is not None:
            ov = np.asarray(mesh[0], np.float64) @ pose[:3, :3].T + pose[:3, 3]
            occluders = (torch.as_tensor(ov)[None], torch.as_tensor(np.asarray(mesh[1], np.int64)))
        tex = texture_map(mapper, image[None].double(), v, K, occluders, cfg.texture)
        return {**maps, "texture": tex.texture[0].float(), "texture_visible": tex.visible.float()}



# Bones of the 21-joint skeleton (wrist first, then each finger base to tip) and one colour per finger.
_BONES = [(0, 1 + 4 * f) for f in range(5)] + [(1 + 4 * f + k, 2 + 4 * f + k) for f in range(5) for k in range(3)]
_FINGER_RGB = [(200, 40, 40), (230, 150, 30), (40, 160, 60), (40, 90, 200), (150, 60, 180)]


def _sheet_row(item: dict, tile: int) -> np.ndarray:
    """image + projected joints | hand mask over image | P as colours | M_con | texture, each tile x tile."""
    def up(chw: torch.Tensor) -> Image.Image:
        arr = (chw.clamp(0, 1).permute(1, 2, 0).numpy() * 255).astype(np.uint8)
        arr = np.repeat(arr, 3, axis=2) if arr.shape[2] == 1 else arr
        return Image.fromarray(arr).resize((tile, tile), Image.NEAREST)

    image, S = item["image"], item["image"].shape[-1]
    px = item["joints"].double() @ item["K"].double().T
    px = (px[:, :2] / px[:, 2:]).numpy() * tile / S
    pic = up(image)
    draw = ImageDraw.Draw(pic)
    for a, b in _BONES:
        draw.line([tuple(px[a]), tuple(px[b])], fill=_FINGER_RGB[(max(a, b) - 1) // 4], width=2)
    for j, (x, y) in enumerate(px):
        draw.ellipse([x - 2, y - 2, x + 2, y + 2], fill=(255, 255, 255) if j == 0 else _FINGER_RGB[(j - 1) // 4])
    overlay = image * 0.5 + 0.5 * item["hand_mask"] * image.new_tensor([0.0, 1.0, 0.0])[:, None, None]
    M = item["M"]
    p_col = (item["P"] * 0.5 + 0.5) * M
    m_con = 0.25 * M + 0.75 * item["M_con"]
    tiles = [pic, up(overlay), up(p_col), up(m_con), up(item["texture"])]
    return np.hstack([np.asarray(t) for t in tiles])


def write_sample_sheet(dataset: HandObjectDataset, indices: list[int], epochs: list[int], out: str | Path,
                       tile: int = 160) -> Path:
    """A PNG with one row per (index, epoch): the image with the joints projected with the item's K,
    the hand mask (green) over the image, P as (u, v, d) * 0.5 + 0.5 colours, M_con (white on the
    grey atlas) and the visible texture. Restores the dataset's epoch afterwards."""
    saved, rows = dataset.epoch, []
    try:
        for index in indices:
            for epoch in epochs:
                dataset.set_epoch(epoch)
                rows.append(_sheet_row(dataset[index], tile))
    finally:
        dataset.set_epoch(saved)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.vstack(rows)).save(out)
    return out
