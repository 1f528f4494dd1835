"""A small numpy z-buffer rasteriser for report pictures of hands and objects (no GPU, no torch).

Convention: cameras follow the OpenCV frame (x right, y down, z forward); pixel (0, 0) is the top-left
pixel and its centre is at (0.5, 0.5). Distances are in metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["MeshLayer", "Camera", "fit_camera", "render", "render_xray", "vertex_normals"]

# Upper bound on candidate pixels processed at once, to bound memory (about 100 bytes each).
_CHUNK_PIXELS = 3_000_000


@dataclass(frozen=True)
class MeshLayer:
    """A triangle mesh to draw.

    Attributes:
        vertices: (V, 3) float, metres, world frame.
        faces: (F, 3) int.
        color: (3,) float in [0, 1], used when neither texture nor vertex_colors is given.
        vertex_colors: (V, 3) float in [0, 1] or None.
        face_uv: (F, 3, 2) float UV per face corner in [0, 1] (v up, as in OBJ files) or None.
        texture: (H, W, 3) uint8 or None; sampled at face_uv (nearest texel).
        smooth: interpolate vertex normals (True) or shade each face flat (False).
    """

    vertices: np.ndarray
    faces: np.ndarray
    color: tuple[float, float, float] = (0.7, 0.7, 0.7)
    vertex_colors: np.ndarray | None = None
    face_uv: np.ndarray | None = None
    texture: np.ndarray | None = None
    smooth: bool = True


@dataclass(frozen=True)
class Camera:
    """A pinhole camera: world -> camera rotation and translation, intrinsics in pixels.

    Attributes:
        rotation: (3, 3) float, world -> camera (OpenCV frame).
        translation: (3,) float, metres; x_cam = rotation @ x_world + translation.
        fx, fy, cx, cy: intrinsics in pixels.
        width, height: image size in pixels.
    """

    rotation: np.ndarray
    translation: np.ndarray
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    near: float = field(default=1e-3)

    def scaled(self, factor: int) -> "Camera":
        """The same view at ``factor`` times the resolution."""
        return Camera(self.rotation, self.translation, self.fx * factor, self.fy * factor,
                      self.cx * factor, self.cy * factor, self.width * factor, self.height * factor,
                      self.near)


def fit_camera(points: np.ndarray, view_dir: np.ndarray, up: np.ndarray, width: int = 320,
               height: int = 320, fov_deg: float = 30.0, margin: float = 1.15) -> Camera:
    """A camera looking along ``view_dir`` that frames all ``points``.

    Args:
        points: (P, 3) float, metres, world frame: what must be in view.
        view_dir: (3,) float, direction the camera looks in (world frame).
        up: (3,) float, world direction that appears up in the image.
    """
    points = np.asarray(points, dtype=np.float64)
    z = np.asarray(view_dir, dtype=np.float64)
    z = z / np.linalg.norm(z)
    x = np.cross(-np.asarray(up, dtype=np.float64), z)
    if np.linalg.norm(x) < 1e-8:
        raise ValueError(f"up {up!r} must not be parallel to view_dir {view_dir!r}")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    rotation = np.stack([x, y, z])
    centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
    radius = max(float(np.linalg.norm(points - centre, axis=1).max()), 1e-6) * margin
    half = np.tan(np.deg2rad(fov_deg) / 2.0)
    distance = radius / half
    f = 0.5 * min(width, height) / half
    translation = -rotation @ centre + np.array([0.0, 0.0, distance])
    return Camera(rotation, translation, f, f, width / 2.0, height / 2.0, width, height,
                  near=max(distance - 2 * radius, 1e-4))


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals: (V, 3) float64 from vertices (V, 3) and faces (F, 3)."""
    v = np.asarray(vertices, dtype=np.float64)
    tri = v[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    vn = np.zeros_like(v)
    for k in range(3):
        np.add.at(vn, faces[:, k], fn)
    norm = np.linalg.norm(vn, axis=1, keepdims=True)
    return vn / np.where(norm > 0, norm, 1.0)


def _rasterise(screen: np.ndarray, inv_z: np.ndarray, width: int, height: int):
    """Z-buffer triangles. screen (T, 3, 2) pixels, inv_z (T, 3) 1/depth.

    Returns per pixel (H*W,): triangle id (-1 for none), perspective-correct barycentrics (H*W, 3) and the
    nearest surface's 1/depth (0 for none). Of two surfaces at the same depth the lower triangle id wins.
    """
    n_pix = width * height
    best_iz = np.zeros(n_pix)  # 1/z of the nearest surface; 0 = empty (infinitely far)
    best_tri = np.full(n_pix, -1, dtype=np.int64)
    best_bary = np.zeros((n_pix, 3))
    lo = np.floor(screen.min(axis=1) - 0.5).astype(np.int64)
    hi = np.ceil(screen.max(axis=1) - 0.5).astype(np.int64)
    lo = np.maximum(lo, 0)
    hi = np.minimum(hi, [width - 1, height - 1])
    span = np.maximum(hi - lo + 1, 0)
    count = span[:, 0] * span[:, 1]
    a, b, c = screen[:, 0], screen[:, 1], screen[:, 2]
    area = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    valid = (count > 0) & (np.abs(area) > 1e-12)
    tris = np.flatnonzero(valid)
    bounds = np.cumsum(count[tris])
    start = 0
    while start < len(tris):
        stop = int(np.searchsorted(bounds, (bounds[start - 1] if start else 0) + _CHUNK_PIXELS, "right"))
        stop = max(stop, start + 1)
        chunk = tris[start:stop]
        start = stop
        reps = count[chunk]
        t = np.repeat(chunk, reps)
        first = np.cumsum(reps) - reps
        off = np.arange(reps.sum()) - np.repeat(first, reps)
        w = span[t, 0]
        px = lo[t, 0] + off % w
        py = lo[t, 1] + off // w
        qx, qy = px + 0.5, py + 0.5
        w0 = ((b[t, 0] - qx) * (c[t, 1] - qy) - (b[t, 1] - qy) * (c[t, 0] - qx)) / area[t]
        w1 = ((c[t, 0] - qx) * (a[t, 1] - qy) - (c[t, 1] - qy) * (a[t, 0] - qx)) / area[t]
        w2 = 1.0 - w0 - w1
        inside = (w0 >= -1e-9) & (w1 >= -1e-9) & (w2 >= -1e-9)
        t, px, py = t[inside], px[inside], py[inside]
        if not len(t):  # thin or far triangles whose boxes cover pixel centres none of them contains
            continue
        bary = np.stack([w0[inside], w1[inside], w2[inside]], axis=1)
        iz = (bary * inv_z[t]).sum(axis=1)
        pix = py * width + px
        order = np.lexsort((-iz, pix))  # per pixel, nearest (largest 1/z) first
        pix_sorted = pix[order]
        keep = order[np.r_[True, pix_sorted[1:] != pix_sorted[:-1]]]
        pix, iz, t, bary = pix[keep], iz[keep], t[keep], bary[keep]
        closer = iz > best_iz[pix]
        pix, iz, t, bary = pix[closer], iz[closer], t[closer], bary[closer]
        best_iz[pix] = iz
        best_tri[pix] = t
        pc = bary * inv_z[t]
        best_bary[pix] = pc / pc.sum(axis=1, keepdims=True)
    return best_tri, best_bary, best_iz


def _layer_arrays(layers: list[MeshLayer]):
    verts, normals, colors = [], [], []
    for layer in layers:
        v = np.asarray(layer.vertices, dtype=np.float64)
        f = np.asarray(layer.faces, dtype=np.int64)
        if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
            raise ValueError(f"MeshLayer expects vertices (V, 3) and faces (F, 3), got "
                             f"{v.shape} and {f.shape}")
        tri = v[f]
        if layer.smooth:
            normals.append(vertex_normals(v, f)[f])
        else:
            fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-20)
            normals.append(np.repeat(fn[:, None], 3, axis=1))
        colors.append(_corner_colors(layer, f))
        verts.append(tri)
    return np.concatenate(verts), np.concatenate(normals), colors


def _corner_colors(layer: MeshLayer, f: np.ndarray):
    """(F, 3, 3) corner colours, or a (texture, face_uv) pair sampled per pixel later."""
    if layer.texture is not None and layer.face_uv is not None:
        return (np.asarray(layer.texture), np.asarray(layer.face_uv, dtype=np.float64))
    if layer.vertex_colors is not None:
        return np.asarray(layer.vertex_colors, dtype=np.float64)[f]
    return np.broadcast_to(np.asarray(layer.color, dtype=np.float64), (len(f), 3, 3))


def _shade_colors(colors, layer_of_tri, local_tri, bary):
    out = np.zeros((len(bary), 3))
    for i, c in enumerate(colors):
        sel = layer_of_tri == i
        if not sel.any():
            continue
        lt, b = local_tri[sel], bary[sel]
        if isinstance(c, tuple):
            tex, fuv = c
            uv = (fuv[lt] * b[:, :, None]).sum(axis=1)
            h, w = tex.shape[:2]
            tx = np.clip((uv[:, 0] % 1.0) * w, 0, w - 1).astype(np.int64)
            ty = np.clip((1.0 - uv[:, 1] % 1.0) * h, 0, h - 1).astype(np.int64)
            out[sel] = tex[ty, tx, :3] / 255.0
        else:
            out[sel] = (c[lt] * b[:, :, None]).sum(axis=1)
    return out


@dataclass
class _Scene:
    """Layers projected by one camera: what rasterising and shading them needs."""

    idx: np.ndarray  # (T,) ids of the triangles in front of the camera
    screen: np.ndarray  # (T, 3, 2) pixels
    inv_z: np.ndarray  # (T, 3)
    normals: np.ndarray  # (all triangles, 3, 3) corner normals, world frame
    colors: list
    layer_of_tri: np.ndarray
    local_tri: np.ndarray


def _project(layers: list[MeshLayer], cam: Camera) -> _Scene:
    tri_world, tri_normals, colors = _layer_arrays(layers)
    n_per_layer = [len(np.asarray(layer.faces)) for layer in layers]
    layer_of_tri = np.repeat(np.arange(len(layers)), n_per_layer)
    local_tri = np.arange(len(layer_of_tri)) - np.repeat(np.cumsum(n_per_layer) - n_per_layer, n_per_layer)
    p_cam = tri_world @ cam.rotation.T + cam.translation
    z = p_cam[..., 2]
    idx = np.flatnonzero((z > cam.near).all(axis=1))
    zc = z[idx]
    screen = np.stack([cam.fx * p_cam[idx, :, 0] / zc + cam.cx, cam.fy * p_cam[idx, :, 1] / zc + cam.cy], -1)
    return _Scene(idx, screen, 1.0 / zc, tri_normals, colors, layer_of_tri, local_tri)


def _shade(scene: _Scene, tri: np.ndarray, bary: np.ndarray, cam: Camera, image: np.ndarray,
           where: np.ndarray | None = None) -> None:
    """Write the shaded colour of every pixel hit (``tri >= 0``, and ``where`` if given) into ``image`` (H*W, 3)."""
    hit = np.flatnonzero(tri >= 0 if where is None else (tri >= 0) & where)
    t = scene.idx[tri[hit]]
    b = bary[hit]
    n = (scene.normals[t] * b[:, :, None]).sum(axis=1)
    n = n @ cam.rotation.T
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-20)
    key = np.array([-0.5, -0.6, -0.62])
    key /= np.linalg.norm(key)
    light = 0.25 + 0.45 * np.abs(n[:, 2]) + 0.35 * np.abs(n @ key)
    base = _shade_colors(scene.colors, scene.layer_of_tri[t], scene.local_tri[t], b)
    image[hit] = np.clip(base * light[:, None], 0.0, 1.0)


def _finish(image: np.ndarray, camera: Camera, supersample: int) -> np.ndarray:
    image = image.reshape(camera.height * supersample, camera.width * supersample, 3)
    if supersample > 1:
        s = supersample
        image = image.reshape(camera.height, s, camera.width, s, 3).mean(axis=(1, 3))
    return (image * 255.0 + 0.5).astype(np.uint8)


def render(layers: list[MeshLayer], camera: Camera, background=(1.0, 1.0, 1.0),
           supersample: int = 2) -> np.ndarray:
    """Draw the layers as seen by ``camera``: returns (H, W, 3) uint8.

    Two-sided Lambert shading from a headlight plus a key light from the upper left; every pixel is
    ``supersample``^2 samples averaged (anti-aliasing).
    """
    if not layers:
        raise ValueError("render needs at least one MeshLayer")
    cam = camera.scaled(supersample)
    scene = _project(layers, cam)
    tri, bary, _ = _rasterise(scene.screen, scene.inv_z, cam.width, cam.height)
    image = np.empty((cam.width * cam.height, 3))
    image[:] = background
    _shade(scene, tri, bary, cam, image)
    return _finish(image, camera, supersample)


def render_xray(layers: list[MeshLayer], camera: Camera, n_front: int = 1, background=(1.0, 1.0, 1.0),
                supersample: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """``(render(layers), render(layers[:n_front]))``, the same pixels, each layer rasterised once.

    The first ``n_front`` layers and the others are z-buffered apart and merged per pixel by depth (the front
    layers win a tie, as they do in one z-buffer), so a picture that shows what the back layers hide (the
    report's see-through hand) costs one rasterisation of each mesh instead of two of the front ones.
    """
    if not 0 < n_front < len(layers):
        raise ValueError(f"n_front: expected 1 to {len(layers) - 1} of {len(layers)} layers, got {n_front}")
    cam = camera.scaled(supersample)
    front, back = _project(layers[:n_front], cam), _project(layers[n_front:], cam)
    tf, bf, izf = _rasterise(front.screen, front.inv_z, cam.width, cam.height)
    tb, bb, izb = _rasterise(back.screen, back.inv_z, cam.width, cam.height)
    alone = np.empty((cam.width * cam.height, 3))
    alone[:] = background
    _shade(front, tf, bf, cam, alone)
    wins = (tf >= 0) & (izf >= izb)
    full = alone.copy()
    full[(tf >= 0) & ~wins] = background
    _shade(back, tb, bb, cam, full, where=~wins)
    return _finish(full, camera, supersample), _finish(alone, camera, supersample)
