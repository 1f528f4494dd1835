"""OBJ files written as obman_train's ``save_obj`` writes them (``%f``: micrometre rounding), for pybullet to read."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["read_back_f", "write_obj_f", "write_parts_obj_f"]


def _lines(verts: np.ndarray, faces: np.ndarray, first: int) -> list[str]:
    lines = ["v %f %f %f" % (x, y, z) for x, y, z in np.asarray(verts).tolist()]
    return lines + ["f %d %d %d" % (a, b, c) for a, b, c in (np.asarray(faces) + first).tolist()]


def read_back_f(values: np.ndarray) -> np.ndarray:
    """float64 array of ``values``' shape: what a reader of a ``%f`` OBJ gets back (micrometre rounding, exactly).

    ``%f`` of the returned values gives the same text again, so writing them changes nothing.
    """
    flat = np.asarray(values, dtype=np.float64).reshape(-1)
    return np.array(" ".join("%f" % x for x in flat.tolist()).split(), dtype=np.float64).reshape(np.shape(values))


def write_obj_f(path: Path, verts: np.ndarray, faces: np.ndarray) -> None:
    """One mesh: vertices with ``%f`` (6 decimals), faces 1-based. verts: (V, 3) float, metres; faces: (F, 3) int."""
    Path(path).write_text("\n".join(_lines(verts, faces, 1)) + "\n")


def write_parts_obj_f(path: Path, parts: list[tuple[np.ndarray, np.ndarray]]) -> None:
    """Convex parts as V-HACD writes them: one ``o`` group per part, face indices global and 1-based.

    parts: [(verts (P, 3) float metres, faces (T, 3) int indexing that part's verts)]. pybullet loads such a
    file by ``fileName`` as one compound of convex hulls, one hull per group.
    """
    lines: list[str] = []
    first = 1
    for k, (verts, faces) in enumerate(parts):
        lines.append(f"o convex_{k}")
        lines += _lines(verts, faces, first)
        first += len(verts)
    Path(path).write_text("\n".join(lines) + "\n")
