"""A closed mesh on which the published single-ray inside test leaks (shared by the inside and PD tests)."""

import numpy as np
import trimesh

SIDE = 0.01  # the leaky box: a 1 cm cube
GRID = 30  # its top face as a GRID x GRID grid: triangles of 5.6e-8 m^2, |det| 7.2e-8 < 1e-7


def leaky_box() -> tuple[np.ndarray, np.ndarray, int]:
    """A closed 1 cm cube whose top face is a fine grid (T-junctions at its rim, no gap): the
    published cutoff skips every top triangle, the other ten are large.

    Returns:
        vertices (V, 3) metres, faces (F, 3) outward, the number of top triangles (the first ones).
    """
    s = np.linspace(0.0, SIDE, GRID + 1)
    gx, gy = np.meshgrid(s, s, indexing="ij")
    top_v = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, SIDE)], axis=1)
    idx = np.arange(gx.size).reshape(GRID + 1, GRID + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    top_f = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])  # counter-clockwise from +z
    box = trimesh.creation.box((SIDE,) * 3)
    box.vertices += SIDE / 2
    keep = ~np.isclose(box.vertices[box.faces].mean(axis=1)[:, 2], SIDE)  # drop the box's own top
    verts = np.concatenate([top_v, box.vertices])
    faces = np.concatenate([top_f, box.faces[keep] + len(top_v)])
    return verts, faces, len(top_f)
