"""One rendered hand-object sample: a camera with gravity along image-down, textured meshes, light, background."""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from PIL import Image
from scipy.spatial.transform import Rotation

from uvmodel.render import interpolate, rasterize, shade_lambert, texture, vertex_normals

__all__ = ["SceneConfig", "Scene", "TexturedMesh", "sample_camera", "render_scene", "textured_mesh"]

MASK_BACKGROUND, MASK_HAND, MASK_OBJECT = 0, 1, 2
# Skin tones (linear RGB multipliers of the skin texture, from light to dark), interpolated at random.
_SKIN_TONES = np.array([[1.08, 1.0, 0.97], [1.0, 0.9, 0.82], [0.86, 0.7, 0.58], [0.62, 0.46, 0.36], [0.42, 0.3, 0.23]])


@dataclass(frozen=True)
class SceneConfig:
    """Ranges of the randomised scene; angles in radians, lengths in metres."""

    focal_ratio: tuple[float, float] = (1.3, 1.8)  # focal length / image size (about 31-42 degrees of view)
    fill: tuple[float, float] = (0.55, 0.8)  # share of the image width the hand-object pair spans
    principal_jitter: float = 0.03  # principal point offset, share of the image size
    azimuth_spread: float = 1.7  # radians either side of the hand-side view (both hand and object visible)
    elevation_spread: float = 0.0  # radians: camera pitch drawn within +- this (gravity then leaves +y by it)
    ambient: tuple[float, float] = (0.25, 0.5)  # Lambert ambient share
    light_tilt: float = 1.0  # radians: light direction within this angle of the camera's axis
    brightness: tuple[float, float] = (0.8, 1.15)  # light intensity multiplier

    def __post_init__(self) -> None:
        if not (0 < self.fill[0] <= self.fill[1] < 1):
            raise ValueError(f"fill: expected 0 < lo <= hi < 1, got {self.fill}")


@dataclass(frozen=True, eq=False)
class TexturedMesh:
    """A mesh split per face corner so that UVs may differ per face.

    verts_idx: (3F,) int64 geometry vertex of each corner; uv: (3F, 2) float32 bottom-left origin;
    faces: (F, 3) int64 geometry faces; tex: (1, 3, Ht, Wt) float32 in [0, 1] or None (use ``colour``).
    """

    verts_idx: np.ndarray
    uv: np.ndarray
    faces: np.ndarray
    tex: torch.Tensor | None
    colour: np.ndarray


@functools.lru_cache(maxsize=64)
def _texture_image(path: str) -> torch.Tensor:
    image = np.asarray(Image.open(path).convert("RGB"), dtype=np.float32) / 255.0
    return torch.as_tensor(image).permute(2, 0, 1)[None].contiguous()


def textured_mesh(faces: np.ndarray, uv: np.ndarray | None, uv_faces: np.ndarray | None,
                  texture_path: Path | None, colour=(0.7, 0.7, 0.7)) -> TexturedMesh:
    """Corner-split mesh of ``faces`` (F, 3); faces beyond ``uv_faces`` (a hand's wrist cap) take the UV
    of one face corner that shares the vertex. Without a texture the mesh is drawn in ``colour``."""
    faces = np.asarray(faces, dtype=np.int64)
    corners = faces.reshape(-1)
    if uv is None or uv_faces is None or texture_path is None:
        return TexturedMesh(corners, np.zeros((len(corners), 2), np.float32), faces, None, np.asarray(colour, np.float32))
    uv_faces = np.asarray(uv_faces, dtype=np.int64)
    vert_uv = np.zeros((faces.max() + 1, 2), np.float32)
    vert_uv[faces[: len(uv_faces)].reshape(-1)] = np.asarray(uv)[uv_faces.reshape(-1)]
    corner_uv = vert_uv[corners].copy()
    corner_uv[: uv_faces.size] = np.asarray(uv)[uv_faces.reshape(-1)]
    return TexturedMesh(corners, corner_uv, faces, _texture_image(str(texture_path)), np.asarray(colour, np.float32))


@dataclass(frozen=True, eq=False)
class Scene:
    """A rendered sample. image (H, W, 3) uint8; mask (H, W) uint8 (0 background, 1 hand, 2 object,
    visible pixels); K (3, 3) float64 pixels; object_pose (4, 4) float64 model -> camera (OpenCV);
    render_params: the drawn appearance values (JSON-ready)."""

    image: np.ndarray
    mask: np.ndarray
    K: np.ndarray
    object_pose: np.ndarray
    render_params: dict


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def sample_camera(rng: np.random.Generator, obj_verts: np.ndarray, hand_verts: np.ndarray, gravity: np.ndarray,
                  size: int, config: SceneConfig, view: tuple[int, int] = (0, 1)) -> tuple[np.ndarray, np.ndarray]:
    """Intrinsics K (3, 3) and the object pose (4, 4) model -> camera, with the camera's +y along ``gravity``
    (object frame), looking horizontally at the pair from the hand's side within ``azimuth_spread``.

    obj_verts (V, 3), hand_verts (Vh, 3): metres, object frame.
    view: (v, K), camera v of K of the same grasp: its azimuth is drawn in the v-th of K equal sectors
        of the spread, so K views orbit the gravity axis. (0, 1) draws over the whole spread.
    With ``elevation_spread`` > 0 the camera is pitched about its x axis by a drawn angle: gravity then
    points image-down within that angle instead of exactly along +y (the labels' ``gravity`` records it).
    """
    y = _unit(np.asarray(gravity, dtype=np.float64))
    toward_hand = hand_verts.mean(axis=0) - obj_verts.mean(axis=0)
    toward_hand -= (toward_hand @ y) * y
    if np.linalg.norm(toward_hand) < 1e-6:
        toward_hand = np.cross(y, [1.0, 0.0, 0.0] if abs(y[0]) < 0.9 else [0.0, 1.0, 0.0])
    v, n_views = view
    if not 0 <= v < n_views:
        raise ValueError(f"view: expected (v, K) with 0 <= v < K, got {view}")
    spread = config.azimuth_spread
    angle = -spread + 2 * spread * ((v + rng.uniform()) / n_views)  # (0, 1): rng.uniform(-spread, spread)
    view_from = Rotation.from_rotvec(angle * y).apply(_unit(toward_hand))  # camera side, unit, perpendicular to y
    z = -view_from
    if config.elevation_spread > 0:
        pitch = rng.uniform(-config.elevation_spread, config.elevation_spread)
        x0 = np.cross(y, z)
        y, z = Rotation.from_rotvec(pitch * x0).apply([y, z])
    x = np.cross(y, z)
    rot = np.stack([x, y, z])  # rows: camera axes in the object frame
    both = np.vstack([obj_verts, hand_verts])
    target = 0.5 * (both.min(axis=0) + both.max(axis=0))
    local = (both - target) @ rot.T
    half = np.abs(local[:, :2]).max()
    f = size * rng.uniform(*config.focal_ratio)
    depth = half * f / (0.5 * size * rng.uniform(*config.fill)) + np.abs(local[:, 2]).max()
    cx, cy = size / 2 + size * config.principal_jitter * rng.uniform(-1, 1, size=2)
    K = np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])
    pose = np.eye(4)
    pose[:3, :3] = rot
    pose[:3, 3] = np.array([0.0, 0.0, depth]) - rot @ target
    return K, pose


def _background(rng: np.random.Generator, size: int) -> np.ndarray:
    """(size, size, 3) float32: a linear gradient between two random colours plus smooth noise."""
    c0, c1 = rng.uniform(0.05, 0.95, size=(2, 3))
    angle = rng.uniform(0, 2 * np.pi)
    yy, xx = np.mgrid[0:size, 0:size] / max(size - 1, 1)
    t = np.clip(0.5 + (xx - 0.5) * np.cos(angle) + (yy - 0.5) * np.sin(angle), 0, 1)[..., None]
    grid = torch.as_tensor(rng.normal(0.0, rng.uniform(0.03, 0.12), size=(1, 3, 8, 8)), dtype=torch.float32)
    noise = torch.nn.functional.interpolate(grid, size=(size, size), mode="bicubic", align_corners=False)
    return np.clip(c0 * (1 - t) + c1 * t + noise[0].permute(1, 2, 0).numpy(), 0, 1).astype(np.float32)


def _albedo(mesh: TexturedMesh, frag_uv: torch.Tensor, mask: torch.Tensor, tint: np.ndarray) -> torch.Tensor:
    """(1, H, W, 3) albedo of one mesh's pixels."""
    if mesh.tex is None:
        colour = torch.as_tensor(mesh.colour * tint, dtype=torch.float32)
        return colour.expand(*frag_uv.shape[:3], 3) * mask[..., None]
    out = texture(mesh.tex, frag_uv, mask).permute(0, 2, 3, 1)
    return out * torch.as_tensor(tint, dtype=torch.float32)


def render_scene(rng: np.random.Generator, obj_verts: np.ndarray, obj_mesh: TexturedMesh, hand_verts: np.ndarray,
                 hand_mesh: TexturedMesh, gravity: np.ndarray, size: int, config: SceneConfig = SceneConfig(),
                 view: tuple[int, int] = (0, 1)) -> Scene:
    """Draw a camera, light, skin tone and background, and render the hand holding the object.

    Args:
        rng: the sample's generator (everything random is drawn from it, in a fixed order).
        obj_verts: (V, 3) metres, object model frame; obj_mesh: its ``textured_mesh``.
        hand_verts: (Vh, 3) metres, object model frame; hand_mesh: the hand's ``textured_mesh``.
        gravity: (3,) direction in the object frame; it becomes the camera's +y (image down).
        size: image side in pixels.
        view: (v, K), camera v of K of the same grasp (``sample_camera``).
    """
    K, pose = sample_camera(rng, obj_verts, hand_verts, gravity, size, config, view)
    tone_at = rng.uniform(0, len(_SKIN_TONES) - 1)
    lo = int(np.floor(tone_at))
    skin = _SKIN_TONES[lo] + (tone_at - lo) * (_SKIN_TONES[min(lo + 1, len(_SKIN_TONES) - 1)] - _SKIN_TONES[lo])
    obj_tint = rng.uniform(0.9, 1.1, size=3)
    light = Rotation.from_rotvec(_unit(rng.normal(size=3)) * config.light_tilt * rng.random()).apply([0, 0, -1.0])
    ambient, brightness = rng.uniform(*config.ambient), rng.uniform(*config.brightness)
    background = _background(rng, size)

    cam = lambda v: np.asarray(v, np.float64) @ pose[:3, :3].T + pose[:3, 3]  # noqa: E731
    parts = [(cam(obj_verts), obj_mesh, obj_tint), (cam(hand_verts), hand_mesh, skin)]
    corners, uvs, normals, offset = [], [], [], 0
    for verts, mesh, _ in parts:
        v = torch.as_tensor(verts, dtype=torch.float32)[None]
        n = vertex_normals(v, torch.as_tensor(mesh.faces))[0]
        corners.append(v[0, mesh.verts_idx])
        normals.append(n[mesh.verts_idx])
        uvs.append(torch.as_tensor(mesh.uv))
        offset += len(mesh.verts_idx)
    n_obj_faces = len(obj_mesh.verts_idx) // 3
    all_verts = torch.cat(corners)[None]
    faces = torch.arange(len(all_verts[0])).view(-1, 3)
    frags = rasterize(all_verts, faces, torch.as_tensor(K, dtype=torch.float32)[None], (size, size))
    attrs = interpolate(torch.cat([torch.cat(uvs), torch.cat(normals)], dim=1)[None], faces, frags)
    is_obj = frags.mask & (frags.tri_id < n_obj_faces)
    is_hand = frags.mask & (frags.tri_id >= n_obj_faces)
    albedo = _albedo(obj_mesh, attrs[..., :2], is_obj, obj_tint) + _albedo(hand_mesh, attrs[..., :2], is_hand, skin)
    light_t = torch.as_tensor(light, dtype=torch.float32)[None]
    shaded = shade_lambert(attrs[..., 2:], light_t, albedo.clamp(0, 1), ambient)[0].numpy() * brightness
    image = np.where(frags.mask[0, ..., None].numpy(), shaded, background)
    mask = np.where(is_hand[0].numpy(), MASK_HAND, np.where(is_obj[0].numpy(), MASK_OBJECT, MASK_BACKGROUND))
    params = {"skin_tone": [float(s) for s in skin], "light_dir": [float(x) for x in light],
              "ambient": float(ambient), "brightness": float(brightness)}
    return Scene((np.clip(image, 0, 1) * 255 + 0.5).astype(np.uint8), mask.astype(np.uint8), K, pose, params)
