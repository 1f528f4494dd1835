"""Prediction and ground-truth files, schema v1: reading, validation and writing."""

from __future__ import annotations

import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Mapping

import numpy as np

__all__ = [
    "SCHEMA_VERSION",
    "MAX_ABS_COORD_M",
    "Problem",
    "SchemaError",
    "FILE_KINDS",
    "HandSet",
    "file_kind",
    "read_hand_set",
    "validate_arrays",
    "write_hand_set",
]

SCHEMA_VERSION = 1
# Any coordinate beyond this (metres) means the file is almost surely in millimetres.
MAX_ABS_COORD_M = 10.0
# A rigid 4x4 object pose must have an orthonormal rotation to this tolerance.
ROTATION_TOL = 1e-3

REQUIRED_KEYS = ("sample_id", "hand_verts", "hand_model", "object_id", "object_pose")
OPTIONAL_KEYS = ("hand_joints", "hand_faces", "contact")
KNOWN_KEYS = REQUIRED_KEYS + OPTIONAL_KEYS
# Besides full files, two reduced kinds (still schema v1; the kind follows from the keys):
# "hand-only" omits object_id and object_pose (FreiHAND has no object): accuracy only, no contact,
# penetration or SD; "joints-only" has hand_joints and no hand_verts (HO3D or DexYCB ground truth
# without the user's MANO): MPJPE, PCK and AUC only. Its object keys and hand_model are optional.
FILE_KINDS = ("full", "hand-only", "joints-only")
OBJECT_KEYS = ("object_id", "object_pose")
_KIND_REQUIRED = {"hand-only": ("sample_id", "hand_verts", "hand_model"), "joints-only": ("sample_id", "hand_joints")}


def file_kind(arrays: Mapping[str, np.ndarray]) -> str:
    """``full``, ``hand-only`` or ``joints-only`` (``FILE_KINDS``) from the keys a file holds."""
    if "hand_verts" not in arrays and "hand_joints" in arrays:
        return "joints-only"
    if "hand_verts" in arrays and not any(k in arrays for k in OBJECT_KEYS):
        return "hand-only"
    return "full"


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a file; ``sample_id`` is None for a problem of the whole file."""

    path: str
    key: str
    message: str
    sample_id: str | None = None

    def __str__(self) -> str:
        where = f"sample {self.sample_id!r}, " if self.sample_id is not None else ""
        return f"{self.path}: {where}key {self.key!r}: {self.message}"


class SchemaError(ValueError):
    """A file that does not follow schema v1; ``problems`` lists every problem found."""

    def __init__(self, problems: Iterable[Problem]):
        self.problems = tuple(problems)
        lines = [str(p) for p in self.problems]
        super().__init__("\n".join(lines) if lines else "invalid file")


@dataclass(frozen=True)
class HandSet:
    """Hand meshes of N samples with their objects, as stored in a schema v1 file.

    Attributes:
        path: the file it was read from.
        sample_id: (N,) str, unique.
        hand_verts: (N, V, 3) float32, metres, camera frame; None in a joints-only file.
        hand_model: topology name (``openhand-right``, ``mano-right``, ...) or ``custom``; may be
            None in a joints-only file.
        object_id: (N,) str; None in a hand-only file (and optional in a joints-only one).
        object_pose: (N, 4, 4) float32, object model frame -> camera frame, metres; None with object_id.
        hand_joints: (N, 21, 3) float32, metres, FreiHAND order, or None.
        hand_faces: (F, 3) int32 for a ``custom`` topology, else None.
        contact: (N, V) bool per-vertex contact, or None.
        invalid: sample_id -> reasons, for samples dropped by ``skip_invalid``.
    """

    path: str
    sample_id: np.ndarray
    hand_verts: np.ndarray | None
    hand_model: str | None
    object_id: np.ndarray | None
    object_pose: np.ndarray | None
    hand_joints: np.ndarray | None = None
    hand_faces: np.ndarray | None = None
    contact: np.ndarray | None = None
    invalid: Mapping[str, tuple[str, ...]] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.sample_id.shape[0])

    @property
    def kind(self) -> str:
        """``full``, ``hand-only`` (no object) or ``joints-only`` (no vertices); see ``FILE_KINDS``."""
        if self.hand_verts is None:
            return "joints-only"
        return "hand-only" if self.object_id is None else "full"

    def index_of(self) -> dict[str, int]:
        """sample_id -> row index."""
        return {str(s): i for i, s in enumerate(self.sample_id)}


def _describe(a: np.ndarray) -> str:
    return f"shape {tuple(a.shape)} dtype {a.dtype}"


def _load_npz(path: Path) -> dict[str, np.ndarray]:
    if not path.exists():
        raise SchemaError([Problem(str(path), "-", "file does not exist")])
    if not zipfile.is_zipfile(path):
        raise SchemaError([Problem(str(path), "-", "not an .npz archive (expected np.savez output)")])
    out: dict[str, np.ndarray] = {}
    problems = []
    with np.load(path, allow_pickle=False) as data:
        for key in data.files:
            try:
                out[key] = data[key]
            except ValueError:
                problems.append(Problem(
                    str(path), key,
                    "stored as a pickled object array, which is not read for safety; "
                    "store strings as a unicode array, e.g. np.array(ids, dtype=str)"))
    if problems:
        raise SchemaError(problems)
    return out


def _sample_count(arrays: Mapping[str, np.ndarray], path: str) -> tuple[int, Problem | None]:
    """N from ``sample_id``, or the problem with it (not a 1-D str array, or empty)."""
    sid = arrays["sample_id"]
    if sid.ndim != 1 or sid.dtype.kind not in "US":
        return 0, Problem(path, "sample_id", f"expected (N,) str, got {_describe(sid)}")
    if sid.shape[0] == 0:
        return 0, Problem(path, "sample_id", "expected at least one sample, got 0")
    return int(sid.shape[0]), None


def _check_file_level(arrays: Mapping[str, np.ndarray], path: str, n_verts: int | None) -> list[Problem]:
    """Problems that make the whole file unusable: missing keys, shapes, dtypes."""
    p: list[Problem] = []
    kind = file_kind(arrays)
    if kind != "full":
        return _check_reduced(arrays, path, n_verts, kind)
    for key in REQUIRED_KEYS:
        if key not in arrays:
            p.append(Problem(path, key, "missing (required keys: " + ", ".join(REQUIRED_KEYS) + ")"))
    if p:
        return p
    n, problem = _sample_count(arrays, path)
    if problem:
        return [problem]
    hm = arrays["hand_model"]
    if hm.shape != () or hm.dtype.kind not in "US":
        p.append(Problem(path, "hand_model", f"expected a () str, got {_describe(hm)}"))
    hv = arrays["hand_verts"]
    if hv.ndim != 3 or hv.shape[0] != n or hv.shape[2] != 3 or hv.dtype.kind != "f":
        p.append(Problem(path, "hand_verts", f"expected ({n}, V, 3) float, got {_describe(hv)}"))
    elif n_verts is not None and hv.shape[1] != n_verts:
        p.append(Problem(path, "hand_verts",
                         f"hand_model {str(hm)!r} has {n_verts} vertices, got {hv.shape[1]}"))
    expect = {
        "object_id": ((n,), "US", f"({n},) str"),
        "object_pose": ((n, 4, 4), "f", f"({n}, 4, 4) float"),
    }
    if "hand_joints" in arrays:
        expect["hand_joints"] = ((n, 21, 3), "f", f"({n}, 21, 3) float")
    if "contact" in arrays and hv.ndim == 3:
        expect["contact"] = ((n, hv.shape[1]), "b", f"({n}, {hv.shape[1]}) bool")
    for key, (shape, kinds, text) in expect.items():
        a = arrays[key]
        if a.shape != shape or a.dtype.kind not in kinds:
            p.append(Problem(path, key, f"expected {text}, got {_describe(a)}"))
    for key in sorted(set(arrays) - set(KNOWN_KEYS)):
        p.append(Problem(path, key, "unknown key (known: " + ", ".join(KNOWN_KEYS) + ")"))
    return p


def _check_reduced(arrays: Mapping[str, np.ndarray], path: str, n_verts: int | None, kind: str) -> list[Problem]:
    """File-level problems of a hand-only or joints-only file (see ``FILE_KINDS``)."""
    p = [Problem(path, key, f"missing (required keys of a {kind} file: " + ", ".join(_KIND_REQUIRED[kind]) + ")")
         for key in _KIND_REQUIRED[kind] if key not in arrays]
    if kind == "joints-only" and (("object_id" in arrays) != ("object_pose" in arrays)):
        missing = "object_pose" if "object_id" in arrays else "object_id"
        p.append(Problem(path, missing, "missing: object_id and object_pose come together"))
    if p:
        return p
    n, problem = _sample_count(arrays, path)
    if problem:
        return [problem]
    hv = arrays.get("hand_verts")
    expect = {"hand_joints": ((n, 21, 3), "f", f"({n}, 21, 3) float"),
              "object_id": ((n,), "US", f"({n},) str"), "object_pose": ((n, 4, 4), "f", f"({n}, 4, 4) float")}
    if hv is not None:
        if hv.ndim != 3 or hv.shape[0] != n or hv.shape[2] != 3 or hv.dtype.kind != "f":
            p.append(Problem(path, "hand_verts", f"expected ({n}, V, 3) float, got {_describe(hv)}"))
        elif n_verts is not None and hv.shape[1] != n_verts:
            p.append(Problem(path, "hand_verts", f"hand_model {str(arrays['hand_model'])!r} has {n_verts} "
                                                 f"vertices, got {hv.shape[1]}"))
        elif "contact" in arrays:
            expect["contact"] = ((n, hv.shape[1]), "b", f"({n}, {hv.shape[1]}) bool")
    elif "contact" in arrays:
        p.append(Problem(path, "contact", "per-vertex contact needs hand_verts (a joints-only file has none)"))
    hm = arrays.get("hand_model")
    if hm is not None and (hm.shape != () or hm.dtype.kind not in "US"):
        p.append(Problem(path, "hand_model", f"expected a () str, got {_describe(hm)}"))
    for key, (shape, kinds, text) in expect.items():
        a = arrays.get(key)
        if a is not None and (a.shape != shape or a.dtype.kind not in kinds):
            p.append(Problem(path, key, f"expected {text}, got {_describe(a)}"))
    for key in sorted(set(arrays) - set(KNOWN_KEYS)):
        p.append(Problem(path, key, "unknown key (known: " + ", ".join(KNOWN_KEYS) + ")"))
    return p


def _check_faces(arrays: Mapping[str, np.ndarray], path: str) -> list[Problem]:
    if "hand_model" not in arrays or "hand_verts" not in arrays:
        return []  # a joints-only file has no mesh
    model = str(arrays["hand_model"])
    faces = arrays.get("hand_faces")
    if model != "custom":
        return []
    if faces is None:
        return [Problem(path, "hand_faces", "required when hand_model is 'custom'")]
    if faces.ndim != 2 or faces.shape[1] != 3 or faces.dtype.kind not in "iu":
        return [Problem(path, "hand_faces", f"expected (F, 3) int, got {_describe(faces)}")]
    n_verts = arrays["hand_verts"].shape[1]
    if faces.size and (faces.min() < 0 or faces.max() >= n_verts):
        return [Problem(path, "hand_faces",
                        f"indices must be in [0, {n_verts - 1}], got [{faces.min()}, {faces.max()}]")]
    repeated = np.flatnonzero((faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2])
                              | (faces[:, 0] == faces[:, 2]))
    if repeated.size:
        return [Problem(path, "hand_faces", f"expected triangles of three distinct vertices, got {repeated.size} "
                        f"faces that repeat an index (first: row {repeated[0]}, {faces[repeated[0]].tolist()})")]
    return []


def _check_pose(pose: np.ndarray) -> str | None:
    if not np.allclose(pose[3], [0.0, 0.0, 0.0, 1.0], atol=ROTATION_TOL):
        return f"last row must be [0, 0, 0, 1], got {np.round(pose[3], 4).tolist()}"
    rot = pose[:3, :3].astype(np.float64)
    err = np.abs(rot @ rot.T - np.eye(3)).max()
    if err > ROTATION_TOL or np.linalg.det(rot) < 0:
        return (f"rotation part must be orthonormal with det +1 (max |R R^T - I| = {err:.2e}, "
                f"det = {np.linalg.det(rot):.3f})")
    return None


def _check_samples(arrays: Mapping[str, np.ndarray], path: str,
                   is_known_object: Callable[[str], bool] | None) -> list[Problem]:
    """Problems of single samples: duplicates, NaN/Inf, millimetres, bad poses, unknown objects."""
    p: list[Problem] = []
    ids = [str(s) for s in arrays["sample_id"]]
    seen: dict[str, int] = {}
    for i, s in enumerate(ids):
        if s in seen:
            p.append(Problem(path, "sample_id", f"duplicate id (rows {seen[s]} and {i})", s))
        else:
            seen[s] = i
        if not s.strip() or any(ord(ch) < 32 or ord(ch) == 127 for ch in s):
            p.append(Problem(path, "sample_id", "expected a non-empty id without control characters "
                             f"(newline, tab, ...), got {s!r}", s))
    for key in ("hand_verts", "hand_joints", "object_pose"):
        if key not in arrays:
            continue
        a = arrays[key]
        flat = a.reshape(a.shape[0], -1)
        finite = np.isfinite(flat).all(axis=1)
        for i in np.flatnonzero(~finite):
            p.append(Problem(path, key, f"contains {int((~np.isfinite(flat[i])).sum())} NaN or Inf values", ids[i]))
        coord = flat if key != "object_pose" else a[:, :3, 3]
        big = np.abs(np.where(np.isfinite(coord), coord, 0)).reshape(a.shape[0], -1).max(axis=1)
        for i in np.flatnonzero(big > MAX_ABS_COORD_M):
            p.append(Problem(path, key,
                             f"coordinate of {big[i]:.4g} beyond {MAX_ABS_COORD_M:g} m: "
                             "values look like millimetres; schema v1 is in metres", ids[i]))
    poses = arrays.get("object_pose", np.zeros((0, 4, 4)))
    for i in range(poses.shape[0]):
        if np.isfinite(poses[i]).all():
            msg = _check_pose(poses[i])
            if msg:
                p.append(Problem(path, "object_pose", msg, ids[i]))
    if is_known_object is not None and "object_id" in arrays:
        for i, oid in enumerate(str(o) for o in arrays["object_id"]):
            if not is_known_object(oid):
                p.append(Problem(path, "object_id", f"unknown object {oid!r} (see `graspeval objects`)", ids[i]))
    return p


def validate_arrays(arrays: Mapping[str, np.ndarray], path: str = "<arrays>", *,
                    hand_model_verts: Callable[[str], int | None] | None = None,
                    is_known_object: Callable[[str], bool] | None = None) -> list[Problem]:
    """Every problem of a schema v1 file's arrays; an empty list means valid.

    Args:
        arrays: key -> array, as loaded from the file.
        path: named in every problem.
        hand_model_verts: topology name -> its vertex count; raises KeyError for an unknown name,
            returns None where the count is not known. None skips the topology checks.
        is_known_object: object_id -> whether the object library resolves it. None skips the check.
    """
    n_verts = None
    if hand_model_verts is not None and "hand_model" in arrays and arrays["hand_model"].shape == ():
        model = str(arrays["hand_model"])
        if model != "custom":
            try:
                n_verts = hand_model_verts(model)
            except KeyError as err:
                return [Problem(path, "hand_model", f"unknown hand model {model!r}: {err.args[0]}")]
    problems = _check_file_level(arrays, path, n_verts)
    if problems:
        return problems
    problems = _check_faces(arrays, path)
    if problems:
        return problems
    return _check_samples(arrays, path, is_known_object)


def read_hand_set(path: str | Path, *, skip_invalid: bool = False,
                  hand_model_verts: Callable[[str], int | None] | None = None,
                  is_known_object: Callable[[str], bool] | None = None) -> HandSet:
    """Read and validate a prediction or ground-truth file (schema v1).

    Raises SchemaError listing every problem. With ``skip_invalid``, problems of single samples drop
    those samples (recorded in ``HandSet.invalid``) while problems of the whole file still raise.
    """
    path = Path(path)
    arrays = _load_npz(path)
    problems = validate_arrays(arrays, str(path), hand_model_verts=hand_model_verts,
                               is_known_object=is_known_object)
    file_level = [q for q in problems if q.sample_id is None]
    if file_level or (problems and not skip_invalid):
        raise SchemaError(problems)
    invalid: dict[str, list[str]] = {}
    for q in problems:
        invalid.setdefault(q.sample_id, []).append(f"{q.key}: {q.message}")
    ids = arrays["sample_id"].astype(str)
    keep = ~np.isin(ids, list(invalid)) if invalid else np.ones(len(ids), bool)
    if not keep.any():
        raise SchemaError(problems)
    rows = lambda key: arrays[key][keep] if key in arrays else None  # noqa: E731
    return HandSet(
        path=str(path),
        sample_id=ids[keep],
        hand_verts=None if "hand_verts" not in arrays else rows("hand_verts").astype(np.float32),
        hand_model=None if "hand_model" not in arrays else str(arrays["hand_model"]),
        object_id=None if "object_id" not in arrays else arrays["object_id"][keep].astype(str),
        object_pose=None if "object_pose" not in arrays else rows("object_pose").astype(np.float32),
        hand_joints=None if "hand_joints" not in arrays else rows("hand_joints").astype(np.float32),
        hand_faces=None if "hand_faces" not in arrays else arrays["hand_faces"].astype(np.int32),
        contact=None if "contact" not in arrays else rows("contact").astype(bool),
        invalid={k: tuple(v) for k, v in invalid.items()},
    )


def write_hand_set(path: str | Path, *, sample_id: Iterable[str], hand_verts: np.ndarray | None = None,
                   hand_model: str | None = None, object_id: Iterable[str] | None = None,
                   object_pose: np.ndarray | None = None,
                   hand_joints: np.ndarray | None = None, hand_faces: np.ndarray | None = None,
                   contact: np.ndarray | None = None) -> Path:
    """Write a schema v1 file (compressed .npz) after validating it; returns the path.

    Arrays as in ``HandSet``: hand_verts (N, V, 3) metres, object_pose (N, 4, 4), etc. Leave out
    object_id and object_pose for a hand-only file, hand_verts (with hand_joints given) for a
    joints-only one.
    """
    path = Path(path)
    arrays: dict[str, np.ndarray] = {"sample_id": np.asarray(list(sample_id), dtype=str)}
    if hand_verts is not None:
        arrays["hand_verts"] = np.asarray(hand_verts, dtype=np.float32)
    if hand_model is not None:
        arrays["hand_model"] = np.asarray(hand_model, dtype=str)
    if object_id is not None:
        arrays["object_id"] = np.asarray(list(object_id), dtype=str)
    if object_pose is not None:
        arrays["object_pose"] = np.asarray(object_pose, dtype=np.float32)
    if hand_joints is not None:
        arrays["hand_joints"] = np.asarray(hand_joints, dtype=np.float32)
    if hand_faces is not None:
        arrays["hand_faces"] = np.asarray(hand_faces, dtype=np.int32)
    if contact is not None:
        arrays["contact"] = np.asarray(contact, dtype=bool)
    problems = validate_arrays(arrays, str(path))
    if problems:
        raise SchemaError(problems)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(path)
    return path
