"""The hand model as data: ``HandModelData`` (skinning, shapes, UVs) and ``HandTopology`` (what graspeval judges)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspeval.checks import check_indices, check_shape

__all__ = ["FREIHAND_JOINT_NAMES", "MANO_TO_FREIHAND", "N_JOINTS", "N_TIPS", "HandModelData", "HandTopology"]

N_JOINTS = 16
N_TIPS = 5
# Index into concat(16 joints in MANO order, 5 tips in the order thumb, index, middle, ring, little)
# that gives the 21 joints in the FreiHAND order: wrist; thumb, index, middle, ring, little, base to tip.
MANO_TO_FREIHAND = np.array(
    [0, 13, 14, 15, 16, 1, 2, 3, 17, 4, 5, 6, 18, 10, 11, 12, 19, 7, 8, 9, 20], dtype=np.int64
)
MANO_TO_FREIHAND.setflags(write=False)
FREIHAND_JOINT_NAMES = ("wrist",) + tuple(
    f"{finger}{k}" for finger in ("thumb", "index", "middle", "ring", "little") for k in (1, 2, 3, 4)
)


def _frozen(array: np.ndarray | None, dtype) -> np.ndarray | None:
    if array is None:
        return None
    out = np.array(array, dtype=dtype, copy=True)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class HandModelData:
    """Everything a skinned hand layer needs; arrays are read-only, floats float64, metres.

    Attributes:
        v_template: (V, 3) float, metres, rest vertices.
        faces: (F, 3) int32, open at the wrist. faces_closed: (F2, 3) int32, wrist capped, no new vertex.
        weights: (V, 16) float, skinning weights, rows sum to 1.
        parents: (16,) int64, MANO joint order, -1 for the root, parents[j] < j.
        J_regressor: (16, V) float, rest joints = J_regressor @ vertices.
        tip_vertex_ids: (5,) int64, thumb, index, middle, ring, little.
        shapedirs: (V, 3, S) float, metres per unit beta.
        posedirs: (V*3, 135) float, metres per unit of the (R - I) pose feature, or None.
        hands_components: (K, 45) float PCA basis of the 15 finger rotations, or None.
        hands_mean: (45,) float, radians, mean finger pose, or None.
        vt: (T, 2) float UVs in [0, 1] and ft: (F, 3) int32 UV faces, or None.
    """

    name: str
    side: str
    v_template: np.ndarray
    faces: np.ndarray
    faces_closed: np.ndarray
    weights: np.ndarray
    parents: np.ndarray
    joint_names: tuple[str, ...]
    J_regressor: np.ndarray
    tip_vertex_ids: np.ndarray
    shapedirs: np.ndarray
    shape_names: tuple[str, ...]
    posedirs: np.ndarray | None = None
    hands_components: np.ndarray | None = None
    hands_mean: np.ndarray | None = None
    vt: np.ndarray | None = None
    ft: np.ndarray | None = None
    frame: str = ""
    provenance: str = ""
    source: str = ""

    def __post_init__(self) -> None:
        floats = ("v_template", "weights", "J_regressor", "shapedirs", "posedirs",
                  "hands_components", "hands_mean", "vt")
        ints = {"faces": np.int32, "faces_closed": np.int32, "ft": np.int32,
                "parents": np.int64, "tip_vertex_ids": np.int64}
        for key in floats:
            object.__setattr__(self, key, _frozen(getattr(self, key), np.float64))
        for key, dtype in ints.items():
            object.__setattr__(self, key, _frozen(getattr(self, key), dtype))
        object.__setattr__(self, "joint_names", tuple(str(n) for n in self.joint_names))
        object.__setattr__(self, "shape_names", tuple(str(n) for n in self.shape_names))
        self._validate()

    @property
    def n_verts(self) -> int:
        return int(self.v_template.shape[0])

    @property
    def n_shape(self) -> int:
        return int(self.shapedirs.shape[2])

    def _validate(self) -> None:
        src = self.source or self.name
        if self.side not in ("right", "left"):
            raise ValueError(f"{src}: side: expected 'right' or 'left', got {self.side!r}")
        check_shape("v_template", self.v_template, (None, 3), dtype=None, source=src)
        n_verts = self.n_verts
        check_shape("faces", self.faces, (None, 3), dtype=None, source=src)
        check_shape("faces_closed", self.faces_closed, (None, 3), dtype=None, source=src)
        for key in ("faces", "faces_closed"):
            check_indices(key, getattr(self, key), n_verts, source=src)
        check_shape("weights", self.weights, (n_verts, N_JOINTS), dtype=None, source=src)
        sums = self.weights.sum(axis=1)
        if not np.allclose(sums, 1.0, atol=1e-4):
            worst = int(np.argmax(np.abs(sums - 1.0)))
            raise ValueError(f"{src}: weights: expected rows summing to 1, got {sums[worst]} at row {worst}")
        check_shape("parents", self.parents, (N_JOINTS,), dtype=None, source=src)
        if self.parents[0] != -1 or np.any(self.parents[1:] >= np.arange(1, N_JOINTS)) or np.any(
            self.parents[1:] < 0
        ):
            raise ValueError(
                f"{src}: parents: expected -1 for the root and 0 <= parents[j] < j, got {self.parents.tolist()}"
            )
        if len(self.joint_names) != N_JOINTS:
            raise ValueError(f"{src}: joint_names: expected {N_JOINTS} names, got {len(self.joint_names)}")
        check_shape("J_regressor", self.J_regressor, (N_JOINTS, n_verts), dtype=None, source=src)
        check_shape("tip_vertex_ids", self.tip_vertex_ids, (N_TIPS,), dtype=None, source=src)
        check_indices("tip_vertex_ids", self.tip_vertex_ids, n_verts, source=src)
        check_shape("shapedirs", self.shapedirs, (n_verts, 3, None), dtype=None, source=src)
        if len(self.shape_names) != self.n_shape:
            raise ValueError(f"{src}: shape_names: expected {self.n_shape} names, got {len(self.shape_names)}")
        if self.posedirs is not None:
            check_shape("posedirs", self.posedirs, (n_verts * 3, (N_JOINTS - 1) * 9), dtype=None, source=src)
        if self.hands_components is not None:
            check_shape("hands_components", self.hands_components, (None, (N_JOINTS - 1) * 3), dtype=None,
                        source=src)
        if self.hands_mean is not None:
            check_shape("hands_mean", self.hands_mean, ((N_JOINTS - 1) * 3,), dtype=None, source=src)
        if (self.vt is None) != (self.ft is None):
            raise ValueError(f"{src}: vt and ft: expected both or neither")
        if self.vt is not None:
            check_shape("vt", self.vt, (None, 2), dtype=None, source=src)
            check_shape("ft", self.ft, (len(self.faces), 3), dtype=None, source=src)
            check_indices("ft", self.ft, len(self.vt), source=src)

    def topology(self) -> "HandTopology":
        """The mesh connectivity and joint definition, without the skinning data."""
        return HandTopology(
            name=self.name,
            n_verts=self.n_verts,
            faces=self.faces,
            faces_closed=self.faces_closed,
            J_regressor=self.J_regressor,
            tip_vertex_ids=self.tip_vertex_ids,
            parents=self.parents,
        )


@dataclass(frozen=True, eq=False)
class HandTopology:
    """What graspeval needs to judge a hand mesh: faces, closed faces, joint regressor and tips."""

    name: str
    n_verts: int
    faces: np.ndarray
    faces_closed: np.ndarray
    J_regressor: np.ndarray
    tip_vertex_ids: np.ndarray
    parents: np.ndarray

    def joints_from_vertices(self, verts: np.ndarray) -> np.ndarray:
        """Regress 21 joints in the FreiHAND order from hand meshes.

        Args:
            verts: (N, V, 3) float, metres, any frame.

        Returns:
            (N, 21, 3) float64, metres, same frame: wrist; thumb, index, middle, ring, little, each
            base to tip, the 4th joint of each finger being its tip vertex.
        """
        verts = np.asarray(verts)
        if verts.ndim != 3 or verts.shape[1:] != (self.n_verts, 3):
            raise ValueError(f"verts: expected shape (N, {self.n_verts}, 3), got {verts.shape}")
        joints = np.einsum("jv,nvc->njc", self.J_regressor, verts.astype(np.float64, copy=False))
        tips = verts[:, self.tip_vertex_ids].astype(np.float64)
        return np.concatenate([joints, tips], axis=1)[:, MANO_TO_FREIHAND]
