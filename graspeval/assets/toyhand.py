"""A tiny synthetic hand (boxes along a MANO-ordered joint tree) in the openhand npz layout, for tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from graspeval.assets.hand_model import HandModelData
from graspeval.assets.mano import MANO_JOINT_NAMES
from graspeval.geometry.capping import cap_holes

__all__ = ["toy_hand_arrays", "toy_hand_model", "write_toy_hand"]

# Right hand in its own frame: wrist at the origin, fingers along +y, thumb towards +x, palm facing +z.
_PALM_TOP = 0.09  # metres
# (MANO joint ids of the three segments, base position, direction, segment lengths) per finger.
_FINGERS = (
    ((1, 2, 3), (0.03, _PALM_TOP, 0.0), (0.0, 1.0, 0.0), (0.040, 0.025, 0.020)),  # index
    ((4, 5, 6), (0.01, _PALM_TOP, 0.0), (0.0, 1.0, 0.0), (0.045, 0.028, 0.022)),  # middle
    ((7, 8, 9), (-0.03, _PALM_TOP, 0.0), (0.0, 1.0, 0.0), (0.030, 0.020, 0.018)),  # little
    ((10, 11, 12), (-0.01, _PALM_TOP, 0.0), (0.0, 1.0, 0.0), (0.042, 0.026, 0.020)),  # ring
    ((13, 14, 15), (0.045, 0.025, 0.0), (0.7071, 0.7071, 0.0), (0.035, 0.030, 0.025)),  # thumb
)
_TIP_ORDER = (4, 0, 1, 3, 2)  # rows of _FINGERS in the order thumb, index, middle, ring, little
_HALF = 0.008  # finger half width, metres


class _Builder:
    """Accumulates vertices, faces, skinning weights and regressor rows."""

    def __init__(self) -> None:
        self.verts: list[np.ndarray] = []
        self.faces: list[np.ndarray] = []
        self.weights: list[np.ndarray] = []
        self.regressor = np.zeros((16, 0))
        self.count = 0

    def ring(self, centre, direction, half, weight: dict[int, float], flat: float = 1.0) -> np.ndarray:
        """Four corners of a square (``flat`` < 1: a flat rectangle) around ``centre``, normal to ``direction``."""
        d = np.asarray(direction, float) / np.linalg.norm(direction)
        side = np.cross(d, [0.0, 0.0, 1.0])
        side /= np.linalg.norm(side)
        up = np.cross(side, d)
        corners = [np.asarray(centre) + half * (a * side + b * flat * up) for a, b in ((1, 1), (-1, 1), (-1, -1), (1, -1))]
        return self.add(np.array(corners), weight)

    def add(self, points: np.ndarray, weight: dict[int, float]) -> np.ndarray:
        ids = np.arange(self.count, self.count + len(points))
        row = np.zeros(16)
        for joint, value in weight.items():
            row[joint] = value
        self.verts.append(points)
        self.weights.append(np.tile(row, (len(points), 1)))
        self.count += len(points)
        return ids

    def tube(self, rings: list[np.ndarray], start_cap: np.ndarray, end_cap: np.ndarray) -> None:
        """Side faces between consecutive 4-vertex rings; caps are (k, 3) triangles, oriented later."""
        faces = [start_cap, end_cap]
        for a, b in zip(rings[:-1], rings[1:]):
            for k in range(4):
                m = (k + 1) % 4
                faces.append(np.array([[a[k], a[m], b[m]], [a[k], b[m], b[k]]]))
        self.faces.append(np.concatenate(faces))


def _orient_outward(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Flip a closed, consistently wound component so that its signed volume is positive."""
    tri = verts[faces]
    volume = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0
    return faces if volume > 0 else faces[:, ::-1]


def _build_right() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    b = _Builder()
    palm = [b.ring((0.0, y, 0.0), (0, 1, 0), 0.04, {0: 1.0}, flat=0.3) for y in (0.0, 0.03, 0.06, _PALM_TOP)]
    wrist_cap = np.array([[palm[0][0], palm[0][1], palm[0][2]], [palm[0][0], palm[0][2], palm[0][3]]])
    top_cap = np.array([[palm[-1][0], palm[-1][1], palm[-1][2]], [palm[-1][0], palm[-1][2], palm[-1][3]]])
    b.tube(palm, wrist_cap, top_cap)
    regressor = {0: palm[0]}
    tips = {}
    for row, (joints, base, direction, lengths) in enumerate(_FINGERS):
        d = np.asarray(direction) / np.linalg.norm(direction)
        starts = np.asarray(base) + d * np.concatenate([[0.0], np.cumsum(lengths)])[:, None]
        base_apex = b.add((starts[0] - 0.004 * d)[None], {0: 1.0})
        rings = []
        for k, joint in enumerate(joints):
            parent = 0 if k == 0 else joints[k - 1]
            at_joint = b.ring(starts[k], d, _HALF, {parent: 0.5, joint: 0.5})
            regressor[joint] = at_joint
            rings += [at_joint, b.ring(0.5 * (starts[k] + starts[k + 1]), d, _HALF, {joint: 1.0})]
        rings.append(b.ring(starts[3], d, _HALF * 0.8, {joints[2]: 1.0}))
        tip = b.add((starts[3] + 0.006 * d)[None], {joints[2]: 1.0})
        tips[row] = int(tip[0])
        fan = lambda apex, ring: np.array([[apex, ring[k], ring[(k + 1) % 4]] for k in range(4)])
        start_cap = fan(base_apex[0], rings[0])[:, ::-1]
        b.tube(rings, start_cap, fan(tip[0], rings[-1]))
    verts = np.concatenate(b.verts)
    faces = np.concatenate([_orient_outward(verts, f) for f in b.faces])
    faces = faces[2:]  # drop the wrist cap: the palm is the first component, its first two faces
    J_regressor = np.zeros((16, len(verts)))
    for joint, ids in regressor.items():
        J_regressor[joint, ids] = 1.0 / len(ids)
    tip_ids = np.array([tips[row] for row in _TIP_ORDER], dtype=np.int64)
    return verts, faces.astype(np.int32), np.concatenate(b.weights), J_regressor, tip_ids


def toy_hand_arrays(side: str = "right", name: str | None = None, with_posedirs: bool = False,
                    with_pca: bool = False, seed: int = 0) -> dict[str, np.ndarray]:
    """The arrays of a ~110-vertex toy hand in the openhand npz layout (metres, MANO joint order).

    The left hand is the right one mirrored in x (faces re-wound, shape and pose correctives
    mirrored), so a mirrored pose gives an exactly mirrored mesh. ``seed`` drives the random
    pose correctives and PCA basis, which exist only when asked for.
    """
    if side not in ("right", "left"):
        raise ValueError(f"side: expected 'right' or 'left', got {side!r}")
    verts, faces, weights, J_regressor, tip_ids = _build_right()
    n_verts = len(verts)
    shapedirs = np.zeros((n_verts, 3, 2))
    shapedirs[:, :, 0] = 0.1 * verts  # beta0: 10 % larger per unit
    shapedirs[:, 1, 1] = 0.2 * np.clip(verts[:, 1] - _PALM_TOP, 0.0, None)  # beta1: longer fingers
    rng = np.random.default_rng(seed)
    mirror = np.array([-1.0, 1.0, 1.0]) if side == "left" else np.ones(3)
    out: dict[str, np.ndarray] = {}
    if with_posedirs:
        posedirs = 1e-3 * rng.standard_normal((n_verts, 3, 15, 3, 3))
        sign = mirror[None, :, None, None, None] * mirror[None, None, None, :, None] * mirror[None, None, None, None, :]
        out["posedirs"] = (posedirs * sign).reshape(n_verts * 3, 135).astype(np.float32)
    if with_pca:
        q, _ = np.linalg.qr(rng.standard_normal((45, 45)))
        out["hands_components"] = q.T.astype(np.float32)
        out["hands_mean"] = (0.1 * rng.standard_normal(45)).astype(np.float32)
    verts = verts * mirror
    shapedirs = shapedirs * mirror[None, :, None]
    if side == "left":
        faces = faces[:, ::-1].copy()
    uv = verts[:, :2] - verts[:, :2].min(axis=0)
    out.update(
        name=np.array(name or f"toyhand-{side}"),
        side=np.array(side),
        v_template=verts.astype(np.float32),
        faces=faces.astype(np.int32),
        faces_closed=cap_holes(verts, faces, max_holes=1),
        weights=weights.astype(np.float32),
        parents=np.array([-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14], dtype=np.int64),
        joint_names=np.array(MANO_JOINT_NAMES),
        J_regressor=J_regressor.astype(np.float32),
        tip_vertex_ids=tip_ids,
        shapedirs=shapedirs.astype(np.float32),
        shape_names=np.array(["scale", "finger_length"]),
        vt=(uv / uv.max()).astype(np.float32),
        ft=faces.astype(np.int32),
        frame=np.array("toy hand frame: wrist at origin, fingers +y, palm faces +z (right); left mirrored in x"),
        provenance=np.array("synthetic toy hand generated by graspeval.assets.toyhand (tests only)"),
    )
    return out


def toy_hand_model(side: str = "right", **kwargs) -> HandModelData:
    """``toy_hand_arrays`` as a validated ``HandModelData``."""
    arrays = toy_hand_arrays(side, **kwargs)
    scalars = {key: str(arrays.pop(key)) for key in ("name", "side", "frame", "provenance")}
    arrays["joint_names"] = tuple(arrays["joint_names"].tolist())
    arrays["shape_names"] = tuple(arrays["shape_names"].tolist())
    return HandModelData(**scalars, **arrays, source="toyhand")


def write_toy_hand(path: str | Path, side: str = "right", **kwargs) -> Path:
    """Write ``toy_hand_arrays`` to an npz file (loadable with ``allow_pickle=False``)."""
    path = Path(path)
    np.savez(path, **toy_hand_arrays(side, **kwargs))
    return path
