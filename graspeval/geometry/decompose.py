"""Convex decomposition of object meshes with coacd, cached on disk by mesh hash and parameters."""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.metadata
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from graspeval.files import atomic_write

__all__ = [
    "DecomposeConfig",
    "ConvexPart",
    "DecompositionError",
    "decompose",
    "reduce_hull",
    "HULL_REDUCTIONS",
    "mesh_hash",
    "coacd_version",
    "cache_key",
    "cache_path",
    "find_cached",
    "load_or_decompose",
    "pack_parts",
    "unpack_parts",
    "as_stored",
    "save_parts",
    "load_parts",
    "decomposition_record",
]

_ERR_SHAPE = "{key}: expected {expected}, got {actual}"
_ERR_HULL_SIZE = "coacd returned a hull of {n} vertices (part {i}); max_ch_vertex is {limit}"


class DecompositionError(RuntimeError):
    """A convex decomposition failed, produced unusable hulls, or a stored one is corrupt."""


HULL_REDUCTIONS = ("greedy", "coacd")

# Directions whose extreme points seed the greedy hull reduction (axes, face and corner diagonals).
_SEED_DIRECTIONS = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [1, -1, 0], [1, 0, 1], [1, 0, -1],
                             [0, 1, 1], [0, 1, -1], [1, 1, 1], [1, 1, -1], [1, -1, 1], [-1, 1, 1]], dtype=float)


@dataclass(frozen=True)
class DecomposeConfig:
    """Parameters handed to ``coacd.run_coacd``; defaults follow PROTOCOLS.md (hulls of <= 64 vertices)."""

    threshold: float = 0.05  # concavity threshold, dimensionless (coacd normalises the mesh to a unit box)
    max_convex_hull: int = -1  # -1: no limit on the number of parts
    preprocess_mode: str = "auto"  # "auto" | "on" | "off": manifold remeshing before cutting
    preprocess_resolution: int = 50  # voxels per side of the preprocessing remesh
    resolution: int = 2000  # samples per part for the concavity metric
    mcts_nodes: int = 20
    mcts_iterations: int = 150
    mcts_max_depth: int = 3
    pca: bool = False
    merge: bool = True
    decimate: bool = True  # reduce every hull to at most max_ch_vertex vertices
    max_ch_vertex: int = 64  # the reference's maxNumVerticesPerCH
    # How hulls are reduced to max_ch_vertex: "greedy" keeps coacd's full hulls and picks vertices that
    # minimise how far the mesh pokes out of the reduced hull (p95 0.3-0.9 mm, max <= 1.3 mm on the
    # boxes and the mustard bottle); "coacd" uses coacd's own decimation (p95 2.4-3.9 mm, max 4-12 mm).
    hull_reduction: str = "greedy"
    extrude: bool = False
    extrude_margin: float = 0.01
    apx_mode: str = "ch"
    seed: int = 0  # coacd's random seed, fixed so that a rebuild gives the same parts

    def to_dict(self) -> dict:
        """The parameters as a JSON-ready dict with stable key names."""
        return dataclasses.asdict(self)

    def coacd_kwargs(self) -> dict:
        """The keyword arguments of ``coacd.run_coacd`` (the reduction is ours when greedy)."""
        if self.hull_reduction not in HULL_REDUCTIONS:
            raise ValueError(f"hull_reduction: expected one of {HULL_REDUCTIONS}, got {self.hull_reduction!r}")
        kwargs = self.to_dict()
        del kwargs["hull_reduction"]
        if self.hull_reduction == "greedy":
            kwargs["decimate"] = False
        return kwargs


@dataclass(frozen=True, eq=False)
class ConvexPart:
    """One convex hull.

    vertices: (P, 3) float64, metres, the object model frame.
    faces: (Q, 3) int32 indices into ``vertices``, outward (counter-clockwise) winding.
    """

    vertices: np.ndarray
    faces: np.ndarray

    @property
    def n_vertices(self) -> int:
        """Number of hull vertices."""
        return int(self.vertices.shape[0])


def _check_mesh(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    v = np.asarray(vertices)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] < 4:
        raise ValueError(_ERR_SHAPE.format(key="vertices", expected="(V>=4, 3) float", actual=v.shape))
    if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] < 4 or not np.issubdtype(f.dtype, np.integer):
        raise ValueError(
            _ERR_SHAPE.format(key="faces", expected="(F>=4, 3) integer", actual=f"{f.shape} {f.dtype}")
        )
    if not np.all(np.isfinite(v)):
        raise ValueError(_ERR_SHAPE.format(key="vertices", expected="finite values", actual="NaN or Inf"))
    if f.min() < 0 or f.max() >= v.shape[0]:
        raise ValueError(
            _ERR_SHAPE.format(key="faces", expected=f"indices in [0, {v.shape[0]})",
                              actual=f"[{f.min()}, {f.max()}]")
        )
    return v.astype(np.float64), f.astype(np.int32)


def mesh_hash(vertices: np.ndarray, faces: np.ndarray) -> str:
    """SHA-256 of a mesh as float32 vertices and int32 faces (little-endian), hex.

    vertices: (V, 3) float, metres. faces: (F, 3) int.
    Float32 is used so that a mesh stored as float32 and the same mesh widened to float64 agree.
    """
    v, f = _check_mesh(vertices, faces)
    h = hashlib.sha256()
    h.update(f"V{v.shape[0]}F{f.shape[0]};".encode())
    h.update(np.ascontiguousarray(v, dtype="<f4").tobytes())
    h.update(np.ascontiguousarray(f, dtype="<i4").tobytes())
    return h.hexdigest()


def coacd_version() -> str:
    """Installed coacd version, read from package metadata (coacd itself is not imported)."""
    try:
        return importlib.metadata.version("coacd")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def _clean_hull(points: np.ndarray, index: int) -> ConvexPart:
    """Re-hull coacd's output so every part is a closed convex mesh with outward faces."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = ConvexHull(points)
    except QhullError as exc:
        raise DecompositionError(f"part {index}: degenerate hull of {len(points)} points: {exc}") from exc
    used = np.unique(hull.simplices)
    remap = np.full(points.shape[0], -1, dtype=np.int64)
    remap[used] = np.arange(used.size)
    verts = points[used]
    faces = remap[hull.simplices]
    # qhull's simplices have no fixed orientation; orient each face away from the centroid.
    centre = verts.mean(axis=0)
    tri = verts[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    flip = np.einsum("ij,ij->i", normal, tri[:, 0] - centre) < 0
    faces[flip] = faces[flip][:, ::-1]
    return ConvexPart(vertices=verts, faces=faces.astype(np.int32))


def reduce_hull(points: np.ndarray, max_vertices: int) -> np.ndarray:
    """A subset of at most ``max_vertices`` hull vertices whose hull stays close to the full hull.

    points: (P, 3) float, metres. Returns (K, 3), K <= max_vertices. Starts from the extreme points
    along 13 directions, then repeatedly adds the point farthest outside the current hull (a greedy
    bound on the one-sided Hausdorff distance from the full hull to the reduced one).
    """
    from scipy.spatial import ConvexHull

    if max_vertices < 4:
        raise ValueError(f"max_vertices: expected >= 4, got {max_vertices}")
    pts = np.asarray(points, dtype=np.float64)
    pts = pts[ConvexHull(pts).vertices]
    if len(pts) <= max_vertices:
        return pts
    proj = pts @ _SEED_DIRECTIONS.T
    chosen = list(dict.fromkeys(np.concatenate([proj.argmax(axis=0), proj.argmin(axis=0)]).tolist()))
    chosen = chosen[:max_vertices]
    while len(chosen) < max_vertices:
        eq = ConvexHull(pts[chosen]).equations
        outside = (pts @ eq[:, :3].T + eq[:, 3]).max(axis=1)
        far = int(outside.argmax())
        if outside[far] <= 1e-12:
            break
        chosen.append(far)
    return pts[chosen]


def decompose(vertices: np.ndarray, faces: np.ndarray, config: DecomposeConfig = DecomposeConfig()) -> list[ConvexPart]:
    """Decompose a mesh into convex parts with coacd (slow: seconds to a minute per object).

    vertices: (V, 3) float, metres. faces: (F, 3) int.
    Returns the parts; raises DecompositionError when coacd fails or a hull exceeds
    ``config.max_ch_vertex`` vertices while ``config.decimate`` is set.
    """
    import coacd

    v, f = _check_mesh(vertices, faces)
    coacd.set_log_level("error")
    try:
        raw = coacd.run_coacd(coacd.Mesh(v, f), **config.coacd_kwargs())
    except Exception as exc:  # coacd raises bare RuntimeErrors from C++
        raise DecompositionError(f"coacd failed: {exc}") from exc
    if not raw:
        raise DecompositionError("coacd returned no parts")
    points = [np.asarray(pv, dtype=np.float64) for pv, _pf in raw]
    if config.decimate and config.hull_reduction == "greedy":
        points = [reduce_hull(p, config.max_ch_vertex) for p in points]
    parts = [_clean_hull(p, i) for i, p in enumerate(points)]
    if config.decimate:
        for i, part in enumerate(parts):
            if part.n_vertices > config.max_ch_vertex:
                raise DecompositionError(
                    _ERR_HULL_SIZE.format(n=part.n_vertices, i=i, limit=config.max_ch_vertex)
                )
    return parts


def pack_parts(parts: list[ConvexPart]) -> dict[str, np.ndarray]:
    """Concatenate parts into the stored arrays.

    Returns part_vertices (sum P, 3) float32 metres, part_vertex_offsets (n+1,) int64,
    part_faces (sum Q, 3) int32 local to each part, part_face_offsets (n+1,) int64.
    """
    nv = np.cumsum([0] + [p.vertices.shape[0] for p in parts]).astype(np.int64)
    nf = np.cumsum([0] + [p.faces.shape[0] for p in parts]).astype(np.int64)
    return {
        "part_vertices": np.concatenate([p.vertices for p in parts]).astype(np.float32),
        "part_vertex_offsets": nv,
        "part_faces": np.concatenate([p.faces for p in parts]).astype(np.int32),
        "part_face_offsets": nf,
    }


def unpack_parts(arrays) -> list[ConvexPart]:
    """Inverse of :func:`pack_parts` for a mapping of the four stored arrays."""
    try:
        pv, vo = arrays["part_vertices"], arrays["part_vertex_offsets"]
        pf, fo = arrays["part_faces"], arrays["part_face_offsets"]
    except KeyError as exc:
        raise DecompositionError(f"stored decomposition lacks key {exc}") from exc
    if vo.shape != fo.shape or vo[-1] != pv.shape[0] or fo[-1] != pf.shape[0]:
        raise DecompositionError("stored decomposition offsets do not match its arrays")
    return [
        ConvexPart(vertices=pv[vo[i]:vo[i + 1]].astype(np.float64), faces=pf[fo[i]:fo[i + 1]].astype(np.int32))
        for i in range(vo.shape[0] - 1)
    ]


def save_parts(path: Path, parts: list[ConvexPart], record: dict) -> None:
    """Write parts and their JSON record (a 0-d string array ``record``) to ``path`` atomically."""
    arrays = pack_parts(parts)
    arrays["record"] = np.array(json.dumps(record, sort_keys=True))
    atomic_write(path, lambda tmp: np.savez(tmp, **arrays))


def load_parts(path: Path) -> tuple[list[ConvexPart], dict]:
    """Read a file written by :func:`save_parts` (or a committed convex.npz); returns (parts, record)."""
    with np.load(path, allow_pickle=False) as data:
        record = json.loads(str(data["record"])) if "record" in data.files else {}
        return unpack_parts(data), record


def cache_key(mesh_digest: str, config: DecomposeConfig) -> str:
    """Key of a decomposition: SHA-256 over (mesh hash, parameters, coacd version)."""
    payload = json.dumps(
        {"mesh_hash": mesh_digest, "config": config.to_dict(), "coacd": coacd_version()}, sort_keys=True
    )
    return hashlib.sha256(payload.encode()).hexdigest()


def cache_path(cache_dir: Path, vertices: np.ndarray, faces: np.ndarray, config: DecomposeConfig) -> Path:
    """File in ``cache_dir`` where the decomposition of this mesh with ``config`` lives."""
    return Path(cache_dir) / f"{cache_key(mesh_hash(vertices, faces), config)[:40]}.npz"


def decomposition_record(digest: str, config: DecomposeConfig, parts: list[ConvexPart]) -> dict:
    """The JSON record stored beside a decomposition: hash, parameters, coacd version, part counts."""
    return {
        "mesh_hash": digest,
        "config": config.to_dict(),
        "coacd_version": coacd_version(),
        "n_parts": len(parts),
        "max_hull_vertices": max(p.n_vertices for p in parts),
    }


def find_cached(vertices, faces, config: DecomposeConfig, cache_dir: Path) -> list[ConvexPart] | None:
    """The cached decomposition when one matches (mesh hash, config, coacd version), else None.

    Never runs coacd. A corrupt or mismatching cache file counts as absent.
    """
    digest = mesh_hash(vertices, faces)
    path = Path(cache_dir) / f"{cache_key(digest, config)[:40]}.npz"
    if not path.is_file():
        return None
    try:
        parts, record = load_parts(path)
    except (OSError, ValueError, DecompositionError):
        return None
    expected = {"mesh_hash": digest, "config": config.to_dict(), "coacd_version": coacd_version()}
    if any(record.get(k) != v for k, v in expected.items()):
        return None
    return parts


def load_or_decompose(vertices, faces, config: DecomposeConfig, cache_dir: Path) -> list[ConvexPart]:
    """Cached :func:`decompose`: reuse the entry for (mesh hash, config, coacd version) or compute and store it.

    vertices: (V, 3) float, metres. faces: (F, 3) int. cache_dir: created when missing.
    The entry is written atomically, so an interrupted run leaves no partial file. Fresh parts are returned
    as they are stored (float32 vertices widened again), so a run that decomposes simulates exactly the
    parts a later run reads back.
    """
    cached = find_cached(vertices, faces, config, cache_dir)
    if cached is not None:
        return cached
    parts = decompose(vertices, faces, config)
    digest = mesh_hash(vertices, faces)
    path = Path(cache_dir) / f"{cache_key(digest, config)[:40]}.npz"
    save_parts(path, parts, decomposition_record(digest, config, parts))
    return as_stored(parts)


def as_stored(parts: list[ConvexPart]) -> list[ConvexPart]:
    """The parts exactly as ``load_parts`` gives them back after ``save_parts`` (same order, values, dtypes)."""
    return unpack_parts(pack_parts(parts))
