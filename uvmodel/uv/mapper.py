"""UVMapper: per-vertex values <-> UV-space maps of a hand topology (rasterised atlas, cached on disk)."""

from __future__ import annotations

import functools
import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from graspeval import paths
from graspeval.assets.hand_model import HandModelData
from graspeval.files import atomic_write
from uvmodel.checks import FLOAT, check_shape
from uvmodel.render import rasterize
from uvmodel.uv import stencil
from uvmodel.uv.generated_atlas import atlas_hash, uv_hand_model, with_generated_atlas

__all__ = ["CACHE_VERSION", "SAMPLING", "UVAtlas", "UVMapper", "build_atlas", "default_cache_dir"]

# Bumped whenever ``build_atlas`` changes what it computes: old cache files are then never read.
CACHE_VERSION = 3
SAMPLING = ("fit", "bilinear")  # schemes of ``map_to_mesh``; see ``uvmodel.uv.stencil``


def default_cache_dir() -> Path:
    """``UVGRASP_CACHE_DIR``/uv when set, else <repo>/.cache/uv (git-ignored) in a checkout and
    ~/.cache/uvgrasp/uv in an installed package (never inside site-packages)."""
    root = os.environ.get("UVGRASP_CACHE_DIR")
    if root:
        return Path(root) / "uv"
    return (paths.REPO_ROOT / ".cache" if paths.IN_CHECKOUT else Path.home() / ".cache" / "uvgrasp") / "uv"


@dataclass(frozen=True, eq=False)
class UVAtlas:
    """Everything UVMapper precomputes for one (topology, resolution), numpy.

    face_index: (R, R) int64, triangle (row of ``faces``/``ft``) whose interior holds the texel
        centre; -1 outside the atlas. bary: (R, R, 3) float64, barycentrics of the texel centre in
        that triangle's UV corners (0 outside).
    sample_src: (T, K) int64 flat texel indices (r * R + c) and sample_weight: (T, K) float64 weights
        (0 = padding): the value at UV vertex t (row of ``vt``) is sum_k weight * map[src]; the
        bilinear taps, with the taps that miss the vertex's own surface replaced by an affine fit.
    copy_weight: (T,) float64, weight of each UV vertex in its mesh vertex's average (sums to 1 per
        mesh vertex); copy_vertex: (T,) int64, the mesh vertex of each UV vertex.
    patched: (T,) bool, UV vertices whose footprint needed the fit; dropped: (T,) bool, UV vertices
        given weight 0 (no own texel near them, e.g. the copies on tiny charts at low resolution).
    bilinear_index: (2, N) int64 (mesh vertex, flat texel) and bilinear_weight: (N,) float64: the
        ``bilinear`` scheme as one sparse (V, R * R) matrix (the rows above, copies averaged).
    fit_index: (2, N') int64 and fit_weight: (N',) float64: the ``fit`` scheme likewise;
        fit_blend: (V,) float64, its lambda per mesh vertex (1 = pure surface fit, 0 = bilinear).
    """

    resolution: int
    face_index: np.ndarray
    bary: np.ndarray
    sample_src: np.ndarray
    sample_weight: np.ndarray
    copy_weight: np.ndarray
    copy_vertex: np.ndarray
    patched: np.ndarray
    dropped: np.ndarray
    bilinear_index: np.ndarray
    bilinear_weight: np.ndarray
    fit_index: np.ndarray
    fit_weight: np.ndarray
    fit_blend: np.ndarray


def _rasterise_uv(vt: np.ndarray, ft: np.ndarray, res: int) -> tuple[np.ndarray, np.ndarray]:
    """Triangle and barycentrics per texel centre, with the image rasteriser on (u R, (1 - v) R, 1)."""
    verts = torch.tensor(np.c_[vt[:, 0] * res, (1.0 - vt[:, 1]) * res, np.ones(len(vt))])[None]
    eye = torch.eye(3, dtype=torch.float64)[None]
    frags = rasterize(verts, torch.tensor(np.array(ft), dtype=torch.long), eye, (res, res))
    return frags.tri_id[0].numpy().astype(np.int64), frags.bary[0].numpy().astype(np.float64)


def build_atlas(vt: np.ndarray, ft: np.ndarray, faces: np.ndarray, resolution: int) -> UVAtlas:
    """Rasterise the UV atlas at ``resolution`` and precompute both sampling schemes (seconds).

    Args:
        vt: (T, 2) float UVs in [0, 1], v up. ft: (F, 3) int UV faces. faces: (F, 3) int mesh faces,
            row for row with ``ft``.
        resolution: R, texels per side.
    """
    vt, ft, faces = np.asarray(vt, np.float64), np.asarray(ft, np.int64), np.asarray(faces, np.int64)
    face_index, bary = _rasterise_uv(vt, ft, resolution)
    src, weight, patched, dropped = stencil.bilinear_uv_stencils(vt, ft, face_index)
    copy_weight, copy_vertex = stencil.copy_weights(ft, faces, dropped, len(vt))
    n_verts, n_texels = int(faces.max()) + 1, resolution * resolution
    rows = [(s[w != 0], w[w != 0]) for s, w in zip(src, weight)]
    bilinear = stencil.mesh_stencil(rows, copy_weight, copy_vertex, n_verts, n_texels)
    fit, blend = stencil.fit_blend(stencil.fit_uv_stencils(ft, face_index, bary, len(vt)), bilinear,
                                   copy_vertex, n_verts)
    return UVAtlas(resolution, face_index, bary, src, weight, copy_weight, copy_vertex, patched, dropped,
                   *_coalesced(bilinear), *_coalesced(fit), blend)


def _coalesced(matrix) -> tuple[np.ndarray, np.ndarray]:
    """(2, N) int64 row-major sorted unique (row, col) and (N,) values of a scipy sparse matrix."""
    m = matrix.tocsr()
    m.sum_duplicates()
    m.sort_indices()
    m = m.tocoo()
    return np.stack([m.row, m.col]).astype(np.int64), m.data.astype(np.float64)


def _atlas_key(vt, ft, faces, resolution: int) -> str:
    h = hashlib.sha256()
    for a in (np.asarray(vt, np.float64), np.asarray(ft, np.int64), np.asarray(faces, np.int64)):
        h.update(str(a.shape).encode())
        h.update(np.ascontiguousarray(a).tobytes())
    s = stencil
    h.update(f"R={resolution};{s.RINGS};{s.MAX_RINGS};{s.MIN_FIT};{s.WINDOW};{s.FIT_TEXELS};{s.MAX_GAIN};"
             f"{s.FIT_RINGS};{s.FIT_MAX_GAIN};{s._IDENTIFIED};v={CACHE_VERSION}".encode())
    return h.hexdigest()[:32]


_FIELDS = ("face_index", "bary", "sample_src", "sample_weight", "copy_weight", "copy_vertex", "patched",
           "dropped", "bilinear_index", "bilinear_weight", "fit_index", "fit_weight", "fit_blend")


@functools.lru_cache(maxsize=16)
def _load_or_build(key: str, cache_dir: str | None, vt_b: bytes, ft_b: bytes, faces_b: bytes,
                   n_uv: int, resolution: int) -> UVAtlas:
    vt = np.frombuffer(vt_b, np.float64).reshape(n_uv, 2)
    ft = np.frombuffer(ft_b, np.int64).reshape(-1, 3)
    faces = np.frombuffer(faces_b, np.int64).reshape(-1, 3)
    path = None if cache_dir is None else Path(cache_dir) / f"atlas_{key}.npz"
    if path is not None and path.is_file():
        try:
            with np.load(path, allow_pickle=False) as z:
                return UVAtlas(resolution, **{f: z[f] for f in _FIELDS})
        except (OSError, KeyError, ValueError):
            pass  # a corrupt cache file counts as absent and is rewritten
    atlas = build_atlas(vt, ft, faces, resolution)
    if path is not None:
        atomic_write(path, lambda tmp: np.savez(tmp, **{f: getattr(atlas, f) for f in _FIELDS}))
    return atlas


class UVMapper(torch.nn.Module):
    """Per-vertex values to UV maps and back for one hand topology at one resolution.

    Convention: texel (row r, column c) of an R x R map has its centre at u = (c + 0.5) / R,
    v = 1 - (r + 0.5) / R (v up, row 0 at the top, as the texture image and ``uvmodel.render.texture``);
    bilinear sampling uses ``grid_sample(align_corners=False)``, for which [0, 1] spans the outer
    edges of the border texels. A texel belongs to the atlas (``mask``) when its centre lies in a UV
    triangle. Values are not normalised here (see ``uvmodel.uv.camera`` for the coordinate map's
    scaling). "Sampling P at a vertex's UV position" (the paper's V_hat) is, by default
    (``sampling="fit"``), a fixed linear stencil over the texels of the vertex's own triangles: the
    value at the vertex of the least-squares piecewise-linear fit to them, blended towards the
    bilinear sample only as far as needed never to amplify i.i.d. texel noise more than bilinear
    sampling does (``uvmodel.uv.stencil``). It inverts ``mesh_to_map`` exactly where the texels
    determine the vertex (most vertices at R = 256), where bilinear sampling of the piecewise-linear
    map errs to first order in the texel size. ``sampling="bilinear"`` keeps plain (patched)
    bilinear sampling for comparison. Both are linear in the map, so differentiable.

    Args:
        hand_model: a name from ``graspeval.assets.KNOWN_HAND_MODELS`` or a ``HandModelData``; one
            without UVs (MANO) gets an atlas generated from its mesh (``uvmodel.uv.generated_atlas``).
        resolution: R, texels per side.
        cache_dir: folder of the atlas cache (keyed by a hash of vt, ft, faces, R and the algorithm
            version); None = ``default_cache_dir()``; False = no disk cache.
        sampling: ``map_to_mesh``'s scheme, one of ``SAMPLING``: "fit" (default) or "bilinear".
        mano_dir: the user's MANO folder for a mano-* name (default ``UVGRASP_MANO_DIR``).
    """

    def __init__(self, hand_model: str | HandModelData = "openhand-right", resolution: int = 256,
                 cache_dir: str | Path | None | bool = None, sampling: str = "fit",
                 mano_dir: str | Path | None = None) -> None:
        super().__init__()
        if sampling not in SAMPLING:
            raise ValueError(f"sampling: expected one of {SAMPLING}, got {sampling!r}")
        if int(resolution) < 4:
            raise ValueError(f"resolution: expected >= 4, got {resolution}")
        folder = None if cache_dir is False else str(cache_dir if cache_dir not in (None, True)
                                                     else default_cache_dir())
        data = (with_generated_atlas(hand_model, folder) if isinstance(hand_model, HandModelData)
                else uv_hand_model(hand_model, mano_dir, folder))
        self.resolution, self.n_verts, self.name, self.sampling = int(resolution), data.n_verts, data.name, sampling
        self.atlas_hash = atlas_hash(data.vt, data.ft)
        vt, ft, faces = (np.array(data.vt, np.float64), np.array(data.ft, np.int64),
                         np.array(data.faces, np.int64))
        self.atlas = _load_or_build(_atlas_key(vt, ft, faces, self.resolution), folder, vt.tobytes(),
                                    ft.tobytes(), faces.tobytes(), len(vt), self.resolution)
        a = self.atlas
        flat = np.flatnonzero(a.face_index.ravel() >= 0)
        self.register_buffer("faces", torch.as_tensor(faces))
        self.register_buffer("ft", torch.as_tensor(ft))
        self.register_buffer("vt", torch.as_tensor(vt))
        self.register_buffer("mask", torch.as_tensor(a.face_index >= 0))
        self.register_buffer("face_index", torch.as_tensor(a.face_index))
        self.register_buffer("texel_flat", torch.as_tensor(flat))
        self.register_buffer("texel_corners", torch.as_tensor(faces[a.face_index.ravel()[flat]]))
        self.register_buffer("texel_bary", torch.as_tensor(a.bary.reshape(-1, 3)[flat]))
        self.register_buffer("sample_src", torch.as_tensor(a.sample_src))
        self.register_buffer("sample_weight", torch.as_tensor(a.sample_weight))
        self.register_buffer("copy_weight", torch.as_tensor(a.copy_weight))
        self.register_buffer("copy_vertex", torch.as_tensor(a.copy_vertex))
        index, weight = (a.fit_index, a.fit_weight) if sampling == "fit" else (a.bilinear_index, a.bilinear_weight)
        self.register_buffer("stencil_index", torch.as_tensor(index))  # (2, N) mesh vertex, flat texel
        self.register_buffer("stencil_weight", torch.as_tensor(weight))  # (N,)

    @property
    def vt_grid(self) -> torch.Tensor:
        """(1, 1, T, 2) float64 ``grid_sample`` coordinates of the UV vertices: (2u - 1, 1 - 2v)."""
        return torch.stack([self.vt[:, 0] * 2 - 1, 1 - 2 * self.vt[:, 1]], dim=-1)[None, None]

    def mesh_to_map(self, values: torch.Tensor) -> torch.Tensor:
        """Interpolate per-vertex values over each UV triangle (barycentric, linear in ``values``).

        Args:
            values: (B, V, C) float, any unit.

        Returns:
            (B, C, R, R), same dtype; 0 on texels outside the atlas (``~mask``).
        """
        check_shape("values", values, ("B", self.n_verts, "C"), FLOAT)
        B, _, C = values.shape
        R = self.resolution
        picked = values[:, self.texel_corners]  # (B, N, 3, C)
        inside = (picked * self.texel_bary.to(values.dtype)[None, :, :, None]).sum(dim=2)
        out = values.new_zeros(B, R * R, C).index_copy(1, self.texel_flat, inside)
        return out.transpose(1, 2).reshape(B, C, R, R)

    def sample_uv_vertices(self, maps: torch.Tensor) -> torch.Tensor:
        """Bilinear samples of the maps at every UV vertex (row of ``vt``), patched footprints.

        Equal to ``grid_sample(maps, vt_grid, align_corners=False)`` wherever the four texels
        around a UV vertex lie on its own surface (triangles within ``stencil.RINGS`` rings of it in
        the UV mesh); a tap that falls outside the atlas, off the map, or on another part of the
        surface (a neighbouring finger unfolded beside it) is replaced by the least-squares plane
        through the vertex's own texels in a window of ``stencil.WINDOW`` texels: a per-vertex
        dilation of the islands, exact for maps that are linear over the vertex's neighbourhood.
        Linear in ``maps``. Seam copies averaged with ``copy_weight``, this is the "bilinear" scheme.

        Args:
            maps: (B, C, R, R) float.

        Returns:
            (B, C, T).
        """
        R = self.resolution
        check_shape("maps", maps, ("B", "C", R, R), FLOAT)
        flat = maps.flatten(2)
        return (flat[:, :, self.sample_src] * self.sample_weight.to(maps.dtype)).sum(dim=-1)

    def map_to_mesh(self, maps: torch.Tensor) -> torch.Tensor:
        """Per-vertex values from maps: one sparse (V, R * R) stencil of the ``sampling`` scheme.

        Args:
            maps: (B, C, R, R) float.

        Returns:
            (B, V, C), same dtype; linear (so differentiable) in ``maps``.
        """
        R = self.resolution
        check_shape("maps", maps, ("B", "C", R, R), FLOAT)
        B, C = maps.shape[:2]
        matrix = torch.sparse_coo_tensor(self.stencil_index, self.stencil_weight.to(maps.dtype),
                                         (self.n_verts, R * R), is_coalesced=True,
                                         check_invariants=False)  # coalesced when built
        out = torch.sparse.mm(matrix, maps.reshape(B * C, R * R).T)  # (V, B * C)
        return out.T.reshape(B, C, self.n_verts).transpose(1, 2)

    def extra_repr(self) -> str:
        return (f"{self.name}, resolution={self.resolution}, sampling={self.sampling}, "
                f"texels in atlas={int(self.mask.sum())}")
