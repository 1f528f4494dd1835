"""The maps file of `uvmodel predict --save-maps` (RGB2UV's P_hat, M_con, texture per sample), read back."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

__all__ = ["MAPS_KEYS", "carry_map", "load_maps", "resample_maps"]

MAPS_KEYS = ("sample_id", "uv", "contact_prob", "root_depth", "image_size")  # what a reader needs of the file


def load_maps(path: Path | None) -> dict | None:
    """The arrays of a ``uvmodel predict --save-maps`` file (numpy, no pickles), or None."""
    if path is None:
        return None
    with np.load(path, allow_pickle=False) as data:
        missing = [k for k in MAPS_KEYS if k not in data.files]
        if missing:
            raise ValueError(f"{path}: not a `uvmodel predict --save-maps` file (missing {', '.join(missing)})")
        return {k: data[k] for k in data.files}


def carry_map(a: np.ndarray, source, target) -> np.ndarray:
    """Maps (B, C, R0, R0) at ``source``'s R carried to ``target``'s (float32): read at the vertices
    (``map_to_mesh``), written at the new R (``mesh_to_map``)."""
    with torch.no_grad():
        verts = source.map_to_mesh(torch.as_tensor(np.asarray(a, np.float64)))
        return target.mesh_to_map(verts).numpy().astype(np.float32)


def resample_maps(maps: dict, mapper, hand_model: str) -> dict:
    """The maps of a file at another R than ``mapper``'s, carried to ``mapper.resolution`` through the mesh.

    P_hat and the contact probability are read at the vertices at the file's R (``map_to_mesh``, the same read
    that decodes RGB2UV's hand) and written at ``mapper``'s R (``mesh_to_map``, as every target map is made), so
    the result is the map of the hand RGB2UV predicted, not an image resize that would blend texels across the
    atlas' seams. ``hand_model``: the name ``mapper`` was made for. Other arrays are kept; ``resampled_from`` records the file's R. A file at ``mapper``'s R is
    returned as it is.
    """
    R0 = int(maps["uv"].shape[-1])
    if R0 == mapper.resolution:
        return maps
    from uvmodel.uv.mapper import UVMapper

    source = UVMapper(hand_model, R0, sampling=mapper.sampling)
    if source.n_verts != mapper.n_verts:
        raise ValueError(f"maps: made for a hand of {source.n_verts} vertices; expected {mapper.n_verts}")

    prob = np.asarray(maps["contact_prob"], np.float64).reshape(len(maps["uv"]), 1, R0, R0)
    return {**maps, "uv": carry_map(maps["uv"], source, mapper), "contact_prob": carry_map(prob, source, mapper),
            "resampled_from": np.asarray(R0)}
