"""One sample of `uvmodel synth`: the plan, grasp banks, the render and labels of a sample (written atomically).

Shared by the dataset writer (``uvmodel.data.synth``) and its worker pool (``uvmodel.data.synth_pool``),
which both import this module (the writer imports the pool, never the reverse).
"""

from __future__ import annotations

import contextlib
import functools
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from PIL import Image
from scipy.spatial.transform import Rotation

from graspeval.assets.objects import ObjectLibrary
from graspeval.files import atomic_write
from graspeval.paths import HANDS_DIR
from uvmodel.data.grasps import GraspSynthConfig, synthesize_grasps
from uvmodel.data.scene import SceneConfig, render_scene, textured_mesh
from uvmodel.hand import HandLayer

__all__ = ["CONTACT_M", "HAND_MODEL", "LABEL_KEYS", "SPLIT_SEED_OFFSET", "SynthConfig",
           "grasp_bank", "grasp_seed", "load_assets", "load_bank", "make_sample", "plan_samples", "sample_id",
           "torch_threads"]

HAND_MODEL = "openhand-right"
CONTACT_M = 0.004  # contact labels: hand vertices within 4 mm of the object (HO3D / the paper)
# Arrays of labels/<id>.npz (camera frame, metres, radians).
LABEL_KEYS = ("hand_verts", "hand_joints", "hand_axis_angle", "hand_betas", "hand_transl", "object_pose", "K",
              "contact", "gravity")


# The grasps of split s are synthesised with seed + SPLIT_SEED_OFFSET[s]: no grasp is shared between the
# splits of one seed, nor with the demo split (seed 0, no split). Images still draw from (seed, index).
SPLIT_SEED_OFFSET = {"": 0, "train": 1_000_000, "val": 2_000_000, "test": 3_000_000}


@dataclass(frozen=True)
class SynthConfig:
    """What `uvmodel synth` writes."""

    n: int  # samples
    size: int = 256  # image side, pixels
    seed: int = 0  # everything derives from it (grasps per object, each sample from (seed, index))
    views: int = 1  # cameras per grasp, orbiting about the gravity axis (sample i shows grasp i // views)
    split: str = ""  # "", "train", "val" or "test": the grasps of each split come from their own seed
    objects: tuple[str, ...] = ()  # object ids; empty: the 21 DexYCB objects
    image_format: str = "png"  # "png" or "jpg" (quality 92)
    grasp: GraspSynthConfig = field(default_factory=GraspSynthConfig)
    scene: SceneConfig = field(default_factory=SceneConfig)
    # Render from a grasp bank (``uvmodel.data.bank``) instead of synthesising grasps: ``bank`` is its path (not
    # recorded: the dataset does not depend on where the file lies), ``bank_sha256`` its hash (recorded);
    # ``split`` then picks the bank's rows of that split ("" all), ``objects`` (when given) its rows of them.
    bank: str = ""
    bank_sha256: str = ""

    def __post_init__(self) -> None:
        if self.n < 1 or self.size < 16:
            raise ValueError(f"n >= 1 and size >= 16 expected, got n={self.n}, size={self.size}")
        if self.image_format not in ("png", "jpg"):
            raise ValueError(f"image_format: expected 'png' or 'jpg', got {self.image_format!r}")
        if self.views < 1:
            raise ValueError(f"views: expected >= 1, got {self.views}")
        if self.split not in SPLIT_SEED_OFFSET:
            raise ValueError(f"split: expected one of {sorted(SPLIT_SEED_OFFSET)}, got {self.split!r}")
        if bool(self.bank) != bool(self.bank_sha256):
            raise ValueError("bank and bank_sha256: expected both or neither")


def sample_id(index: int) -> str:
    return f"{index:06d}"


def plan_samples(config: SynthConfig, bank: dict | None = None) -> list[tuple[str, int]]:
    """(object id, grasp number) of every sample: objects in turn, so counts differ by at most one;
    with ``views`` K, samples K i .. K i + K - 1 show the same grasp from K cameras.

    With a ``bank`` (``uvmodel.data.bank.read_bank``): (object id, bank row), the rows of the config's split
    (and objects) in ``bank_rows`` order (objects in turn), samples K i .. K i + K - 1 showing the i-th of them
    (cycling when n asks for more)."""
    if bank is not None:
        from uvmodel.data.bank import bank_rows

        rows = bank_rows(bank, config.split, config.objects)
        if not len(rows):
            raise ValueError(f"bank: no grasp of split {config.split!r} and objects {config.objects}")
        picked = [int(rows[(i // config.views) % len(rows)]) for i in range(config.n)]
        return [(str(bank["object_id"][r]), r) for r in picked]
    objects = config.objects
    return [(objects[(i // config.views) % len(objects)], (i // config.views) // len(objects))
            for i in range(config.n)]


def grasp_seed(config: SynthConfig) -> int:
    """The seed of the grasp synthesis: ``seed`` plus the split's offset (``SPLIT_SEED_OFFSET``)."""
    return config.seed + SPLIT_SEED_OFFSET[config.split]


def load_bank(path: Path, n: int) -> dict[str, np.ndarray] | None:
    """The stored bank when it holds ``n`` grasps (or all its synthesis could find), else None."""
    if not path.is_file():
        return None
    with np.load(path, allow_pickle=False) as data:
        if len(data["verts"]) >= n or bool(data["exhausted"]):
            return {k: data[k] for k in data.files}
    return None


def grasp_bank(out: Path, object_id: str, n: int, config: SynthConfig, assets) -> dict[str, np.ndarray]:
    """The object's grasps (synthesised once, stored in grasps/<id>.npz, reused on a rerun)."""
    path = out / "grasps" / f"{object_id}.npz"
    bank = load_bank(path, n)
    if bank is not None:
        return bank
    grasps = synthesize_grasps(object_id, n, grasp_seed(config), config.grasp, layer=assets[0], library=assets[1])
    bank = {"axis_angle": grasps.axis_angle, "betas": grasps.betas, "transl": grasps.transl,
            "verts": grasps.verts, "joints": grasps.joints, "gravity": grasps.gravity, "sd_m": grasps.sd_m,
            "pd_m": np.array([c.pd_m for c in grasps.checks], np.float32),
            "contact": np.stack([c.contact for c in grasps.checks]),
            "n_candidates": np.array(grasps.n_candidates), "n_rejected": np.array(grasps.n_rejected),
            "exhausted": np.array(len(grasps) < n)}
    atomic_write(path, lambda p: np.savez_compressed(p, **bank))
    return bank


def _camera_hand_params(layer, bank: dict, k: int, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hand axis-angle (16, 3) and translation (3,) that put the grasp in the camera frame."""
    axis_angle = bank["axis_angle"][k].astype(np.float64).copy()
    rot = pose[:3, :3] @ Rotation.from_rotvec(axis_angle[0]).as_matrix()
    axis_angle[0] = Rotation.from_matrix(rot).as_rotvec()
    verts_cam = bank["verts"][k].astype(np.float64) @ pose[:3, :3].T + pose[:3, 3]
    with torch.no_grad():
        unshifted = layer(torch.as_tensor(axis_angle[None], dtype=layer.dtype),
                          torch.as_tensor(bank["betas"][k][None], dtype=layer.dtype)).verts[0].double().numpy()
    return axis_angle, (verts_cam - unshifted).mean(axis=0)


def _write_sample(out: Path, index: int, object_id: str, bank: dict, k: int, config: SynthConfig, assets,
                  grasp_index: int | None = None) -> None:
    """Render sample ``index`` from its own generator and write image, mask, then labels (the completion mark);
    ``grasp_index``: what the labels call the grasp (default ``k``)."""
    layer, library, hand_mesh, object_meshes = assets
    obj = library.get(object_id)
    rng = np.random.default_rng([config.seed, index, 7])
    scene = render_scene(rng, obj.vertices, object_meshes(object_id), bank["verts"][k], hand_mesh,
                         bank["gravity"][k], config.size, config.scene, view=(index % config.views, config.views))
    sid = sample_id(index)
    pose = scene.object_pose
    axis_angle, transl = _camera_hand_params(layer, bank, k, pose)
    cam = lambda v: (v.astype(np.float64) @ pose[:3, :3].T + pose[:3, 3]).astype(np.float32)  # noqa: E731
    image_path = out / "images" / f"{sid}.{config.image_format}"
    fmt = {"png": ("PNG", {"optimize": False}), "jpg": ("JPEG", {"quality": 92})}[config.image_format]
    atomic_write(image_path, lambda p: Image.fromarray(scene.image).save(p, fmt[0], **fmt[1]))
    atomic_write(out / "masks" / f"{sid}.png", lambda p: Image.fromarray(scene.mask).save(p, "PNG"))
    labels = {"hand_verts": cam(bank["verts"][k]), "hand_joints": cam(bank["joints"][k]),
              "hand_axis_angle": axis_angle.astype(np.float32), "hand_betas": bank["betas"][k],
              "hand_transl": transl.astype(np.float32), "object_pose": pose.astype(np.float32),
              "K": scene.K.astype(np.float32), "contact": bank["contact"][k],
              "gravity": (pose[:3, :3] @ bank["gravity"][k]).astype(np.float32),
              "object_id": np.asarray(object_id), "grasp_index": np.asarray(k if grasp_index is None else grasp_index),
              "render_params": np.asarray(json.dumps(scene.render_params, sort_keys=True))}
    atomic_write(out / "labels" / f"{sid}.npz", lambda p: np.savez_compressed(p, **labels))


def load_assets():
    """Hand layer, object library, the hand's textured mesh and a cached object-mesh factory."""
    layer = HandLayer(HAND_MODEL)
    library = ObjectLibrary()
    data = layer.data
    hand_mesh = textured_mesh(data.faces_closed, data.vt, data.ft, HANDS_DIR / "openhand_skin.png")

    @functools.lru_cache(maxsize=None)
    def object_mesh(object_id: str):
        o = library.get(object_id)
        return textured_mesh(o.faces, o.uv.uv if o.uv else None, o.uv.uv_faces if o.uv else None, o.texture_path,
                             o.meta.get("colour", (0.7, 0.7, 0.7)))

    return layer, library, hand_mesh, object_mesh


def make_sample(out: Path, index: int, object_id: str, k: int, config: SynthConfig, assets, banks: dict,
                 need: dict[str, int]) -> None:
    """Write sample ``index`` (grasp ``k`` of ``object_id``), loading or synthesising the bank into ``banks``;
    with ``config.bank``, grasp ``k`` is that bank's row, rebuilt from its parameters."""
    if config.bank:
        _write_sample(out, index, object_id, _bank_grasp(config, k, assets, banks), 0, config, assets, grasp_index=k)
        return
    if object_id not in banks:
        banks[object_id] = grasp_bank(out, object_id, need[object_id], config, assets)
    bank = banks[object_id]
    _write_sample(out, index, object_id, bank, k % len(bank["verts"]), config, assets)


def _bank_grasp(config: SynthConfig, row: int, assets, cache: dict) -> dict:
    """Row ``row`` of the config's bank (read once per process, its hash checked) as a one-grasp bank dict."""
    from graspeval.files import sha256_file
    from uvmodel.data.bank import bank_grasp, read_bank

    if "bank" not in cache:
        if sha256_file(config.bank) != config.bank_sha256:
            raise ValueError(f"--bank: {config.bank} is not the bank this dataset was made from (sha256 differs)")
        cache["bank"], cache["layer64"], cache["geometries"] = (read_bank(config.bank),
                                                                 HandLayer(HAND_MODEL, dtype=torch.float64), {})
    return bank_grasp(cache["bank"], row, cache["layer64"], assets[1], CONTACT_M, cache["geometries"])


@contextlib.contextmanager
def torch_threads(n: int):
    """Run torch with ``n`` intra-op threads, then restore the previous count."""
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


