"""OBJ files written as obman_train's ``save_obj`` writes them (``%f``: micrometre rounding), for pybullet to read."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["read_back_f", "write_obj_f", "write_parts_obj_f"]


def _text(verts: np.ndarray, faces: np.ndarray, first: int) -> str:
    """'v %f %f %f' lines, then 'f %d %d %d' lines (indices from ``first``), each ending in a newline."""
    v = np.asarray(verts, dtype=np.float64).reshape(-1, 3)
    f = (np.asarray(faces) + first).reshape(-1, 3)
    return ("v %f %f %f\n" * len(v)) % tuple(v.ravel().tolist()) + ("f %d %d %d\n" * len(f)) % tuple(f.ravel().tolist())


def read_back_f(values: np.ndarray) -> np.ndarray:
    """float64 array of ``values``' shape: what a reader of a ``%f`` OBJ gets back (micrometre rounding, exactly).

    ``%f`` of the returned values gives the same text again, so writing them changes nothing.
    """
    flat = np.asarray(values, dtype=np.float64).reshape(-1)
    return np.array(" ".join("%f" % x for x in flat.tolist()).split(), dtype=np.float64).reshape(np.shape(values))


def write_obj_f(path: Path, verts: np.ndarray, faces: np.ndarray) -> None:
    """One mesh: vertices with ``%f`` (6 decimals), faces 1-based. verts: (V, 3) float, metres; faces: (F, 3) int."""
    Path(path).write_text(_text(verts, faces, 1))


def write_parts_obj_f(path: Path, parts: list[tuple[np.ndarray, np.ndarray]]) -> None:
    """Convex parts as V-HACD writes them: one ``o`` group per part, face indices global and 1-based.

    parts: [(verts (P, 3) float metres, faces (T, 3) int indexing that part's verts)]. pybullet loads such a
    file by ``fileName`` as one compound of convex hulls, one hull per group.
    """
    chunks: list[str] = []
    first = 1
    for k, (verts, faces) in enumerate(parts):
        chunks.append(f"o convex_{k}\n" + _text(verts, faces, first))
        first += len(verts)
    Path(path).write_text("".join(chunks))
