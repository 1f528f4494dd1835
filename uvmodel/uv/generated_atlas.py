"""A UV atlas made at run time for a hand topology that ships without one (MANO): xatlas on the user's mesh, cached.

MANO's files (MANO_RIGHT.pkl / MANO_LEFT.pkl) hold no UVs and are not redistributable, so no atlas of
MANO's 778-vertex topology can be committed here. Instead the atlas is parametrised from the user's
own template mesh and faces by xatlas with fixed options (``XATLAS_OPTIONS``): xatlas is deterministic
for the same input and version (same bytes in separate processes), and the result is cached under
the UV cache folder, keyed by a hash of the template, the faces, the options and the xatlas version,
so every later run of the same machine reads the same atlas. A network trained on such an atlas needs
the same atlas at prediction: the same MANO files and xatlas version give it (``atlas_hash`` names it).
"""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

import numpy as np
import xatlas

from graspeval.assets.hand_model import HandModelData
from graspeval.assets.hands import load_hand_model
from graspeval.files import atomic_write

__all__ = ["ATLAS_VERSION", "ERR_NEEDS_MANO", "XATLAS_OPTIONS", "atlas_hash", "generate_uv_atlas", "uv_hand_model",
           "with_generated_atlas"]

ATLAS_VERSION = 1  # bumped when generate_uv_atlas changes what it computes
# Pack for a 1024-texel texture with 2 texels between charts (as the bundled open hand's atlas).
XATLAS_OPTIONS = {"resolution": 1024, "padding": 2, "bilinear": True}
ERR_NEEDS_MANO = ("{name}: its UV atlas is built here from MANO's own template mesh and faces "
                  "(MANO ships no UVs): {reason}")


def generate_uv_atlas(v_template: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Parametrise a triangle mesh into [0, 1]^2 with xatlas (charts cut and packed by xatlas).

    Args:
        v_template: (V, 3) float, metres, rest vertices (xatlas cuts charts by the surface's shape).
        faces: (F, 3) int, every vertex on at least one face (a vertex on none has no UV position).

    Returns:
        vt (T, 2) float32 UVs in [0, 1], T >= V (seams duplicate vertices); ft (F, 3) int32,
        row for row with ``faces``, each UV corner a copy of the same mesh vertex.
    """
    v_template, faces = np.asarray(v_template, np.float64), np.asarray(faces, np.int64)
    if v_template.ndim != 2 or v_template.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError(f"v_template, faces: expected shapes (V, 3) and (F, 3), got {v_template.shape}, {faces.shape}")
    unused = np.setdiff1d(np.arange(len(v_template)), faces.ravel())
    if unused.size:
        raise ValueError(f"faces: expected every vertex on a face (a UV atlas places vertices through their faces); "
                         f"{unused.size} of {len(v_template)} are on none, e.g. {unused[:5].tolist()}")
    atlas = xatlas.Atlas()
    atlas.add_mesh(v_template.astype(np.float32), faces.astype(np.uint32))
    pack = xatlas.PackOptions()
    for key, value in XATLAS_OPTIONS.items():
        setattr(pack, key, value)
    atlas.generate(xatlas.ChartOptions(), pack)
    vmap, ft, vt = atlas[0]
    if ft.shape != faces.shape or not np.array_equal(np.asarray(vmap)[ft], faces):
        raise ValueError("xatlas: expected the input faces back in order with the same corners")
    return np.clip(np.asarray(vt, np.float64), 0.0, 1.0).astype(np.float32), np.asarray(ft, np.int32)


def atlas_hash(vt: np.ndarray, ft: np.ndarray) -> str:
    """Short sha256 of an atlas's arrays (recorded with a run, so a prediction can check it has the same)."""
    h = hashlib.sha256()
    for a in (np.asarray(vt, np.float32), np.asarray(ft, np.int32)):
        h.update(str(a.shape).encode())
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


def _cache_key(v_template: np.ndarray, faces: np.ndarray) -> str:
    h = hashlib.sha256()
    for a in (np.asarray(v_template, np.float64), np.asarray(faces, np.int64)):
        h.update(str(a.shape).encode())
        h.update(np.ascontiguousarray(a).tobytes())
    version = getattr(xatlas, "__version__", "unknown")
    h.update(f"{sorted(XATLAS_OPTIONS.items())};xatlas={version};v={ATLAS_VERSION}".encode())
    return h.hexdigest()[:32]


def with_generated_atlas(data: HandModelData, cache_dir: str | Path | None) -> HandModelData:
    """``data`` with ``vt`` / ``ft`` from ``generate_uv_atlas`` (``data`` itself when it has an atlas).

    Args:
        data: a hand model, e.g. ``load_hand_model("mano-right", mano_dir)``.
        cache_dir: folder of ``uvatlas_<key>.npz`` (written atomically); None: no cache.
    """
    if data.vt is not None:
        return data
    path = None if cache_dir is None else Path(cache_dir) / f"uvatlas_{_cache_key(data.v_template, data.faces)}.npz"
    vt = ft = None
    if path is not None and path.is_file():
        try:
            with np.load(path, allow_pickle=False) as z:
                vt, ft = z["vt"], z["ft"]
        except (OSError, KeyError, ValueError):
            vt = ft = None  # a corrupt cache file counts as absent and is rewritten
    if vt is None or ft is None or ft.shape != data.faces.shape:
        vt, ft = generate_uv_atlas(data.v_template, data.faces)
        if path is not None:
            atomic_write(path, lambda tmp: np.savez(tmp, vt=vt, ft=ft))
    return dataclasses.replace(data, vt=vt, ft=ft)


def uv_hand_model(name: str, mano_dir: str | Path | None = None, cache_dir: str | Path | None = None) -> HandModelData:
    """A known hand model with a UV atlas: its own (open hand) or one generated from its mesh (MANO).

    Args:
        name: a name of ``graspeval.assets.KNOWN_HAND_MODELS``.
        mano_dir: the user's MANO folder (mano-* only; default ``UVGRASP_MANO_DIR``).
        cache_dir: where a generated atlas is cached (None: not cached).

    Raises:
        ValueError: a mano-* model without its files (the message says what to pass), or a mesh
            that cannot carry an atlas.
    """
    try:
        data = load_hand_model(name, mano_dir)
    except FileNotFoundError as err:
        raise ValueError(ERR_NEEDS_MANO.format(name=name, reason=err)) from None
    return with_generated_atlas(data, cache_dir)
