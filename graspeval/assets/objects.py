"""The object library: the 21 DexYCB objects bundled in assets/objects/ plus a user's own meshes."""

from __future__ import annotations

import difflib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from graspeval.paths import OBJECTS_DIR
from graspeval.geometry.decompose import (
    ConvexPart,
    DecomposeConfig,
    DecompositionError,
    find_cached,
    load_or_decompose,
    load_parts,
    mesh_hash,
)

__all__ = [
    "DEXYCB_OBJECT_IDS",
    "ObjectModel",
    "UVData",
    "ObjectLibrary",
    "UnknownObjectError",
    "ObjectFileError",
    "default_cache_dir",
    "load_mesh_file",
]

DEXYCB_OBJECT_IDS: tuple[str, ...] = (
    "002_master_chef_can", "003_cracker_box", "004_sugar_box", "005_tomato_soup_can",
    "006_mustard_bottle", "007_tuna_fish_can", "008_pudding_box", "009_gelatin_box",
    "010_potted_meat_can", "011_banana", "019_pitcher_base", "021_bleach_cleanser", "024_bowl",
    "025_mug", "035_power_drill", "036_wood_block", "037_scissors", "040_large_marker",
    "051_large_clamp", "052_extra_large_clamp", "061_foam_brick",
)

MAX_EXTENT_M = 2.0  # a bounding box beyond this means the file is in millimetres
MESH_SUFFIXES = (".obj", ".ply", ".stl")
YCB_TREE_FILES = ("google_16k/textured.obj", "textured_simple.obj")

ERR_UNKNOWN = "unknown object id {object_id!r}; close matches: {matches}"
ERR_MILLIMETRES = ("{path}: bounding box of {extent:.3f} exceeds {limit} m; object meshes must be in "
                   "metres (this looks like millimetres: divide the coordinates by 1000)")
ERR_EMPTY = ("the object library is empty: no <id>/meta.json under {bundled}{user}; reinstall uvgrasp "
             "(its wheel carries the 21 objects) or point UVGRASP_ASSETS_DIR at a folder holding objects/ "
             "(now {env})")
ERR_UNREADABLE = "{path}: object library cannot be read: {reason}"
ERR_STALE = ("{object_id}: committed convex decomposition was made for mesh {stored}, the mesh is {actual}; "
             "rebuild with scripts/build_objects.py")


class UnknownObjectError(KeyError):
    """An object id that the library does not hold; the message lists close matches."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class ObjectFileError(ValueError):
    """A user's object file that cannot be used (unreadable, empty, or not in metres)."""


@dataclass(frozen=True, eq=False)
class UVData:
    """Texture coordinates of the render mesh.

    uv: (T, 2) float32 in [0, 1], origin at the image's bottom-left (OpenGL convention).
    uv_faces: (F, 3) int32 indices into ``uv``, one row per row of the object's ``faces``.
    """

    uv: np.ndarray
    uv_faces: np.ndarray


@dataclass(frozen=True, eq=False)
class ObjectModel:
    """One object.

    vertices: (V, 3) float64, metres, object model frame (``meta["frame"]`` says which).
    faces: (F, 3) int32, outward winding.
    mass_kg: published mass in kilograms, or None for a user mesh of unknown mass.
    volume_cm3: enclosed volume in cm^3 (meaningful when ``watertight``).
    """

    object_id: str
    name: str
    vertices: np.ndarray
    faces: np.ndarray
    mass_kg: float | None
    proxy: bool
    watertight: bool
    volume_cm3: float
    source: str
    licence: str
    meta: dict = field(default_factory=dict)
    texture_path: Path | None = None
    uv: UVData | None = None
    convex_path: Path | None = None  # committed decomposition (bundled objects only)

    @property
    def mesh_hash(self) -> str:
        """SHA-256 of the mesh (see graspeval.geometry.decompose.mesh_hash)."""
        return mesh_hash(self.vertices, self.faces)

    def committed_convex_parts(self) -> list[ConvexPart] | None:
        """The committed decomposition, or None when the object has none. Never runs coacd.

        Raises DecompositionError when it was made for a different mesh.
        """
        if self.convex_path is None or not self.convex_path.is_file():
            return None
        parts, _ = load_parts(self.convex_path)
        record_path = self.convex_path.with_suffix(".json")
        stored = json.loads(record_path.read_text()).get("mesh_hash") if record_path.is_file() else None
        if stored != self.mesh_hash:
            raise DecompositionError(ERR_STALE.format(object_id=self.object_id, stored=stored, actual=self.mesh_hash))
        return parts

    def convex_parts(self, cache_dir: Path | None = None,
                     config: DecomposeConfig = DecomposeConfig()) -> list[ConvexPart]:
        """Convex parts: the committed ones when present, else coacd through the cache (slow once)."""
        parts = self.committed_convex_parts()
        if parts is not None:
            return parts
        return load_or_decompose(self.vertices, self.faces, config, cache_dir or default_cache_dir())


def default_cache_dir() -> Path:
    """Where decompositions of user objects go: ``$UVGRASP_CACHE_DIR`` or ~/.cache/uvgrasp/convex."""
    value = os.environ.get("UVGRASP_CACHE_DIR")
    return Path(value) if value else Path.home() / ".cache" / "uvgrasp" / "convex"


def load_mesh_file(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a user mesh (.obj/.ply/.stl, metres) and weld it.

    Returns vertices (V, 3) float64 metres and faces (F, 3) int32. Raises ObjectFileError naming the
    file when it cannot be read, is empty, or its bounding box exceeds 2 m (millimetres).
    """
    import trimesh

    path = Path(path)
    try:
        loaded = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for bad files
        raise ObjectFileError(f"{path}: cannot read mesh: {exc}") from exc
    if loaded.vertices.shape[0] < 4 or loaded.faces.shape[0] < 4:
        raise ObjectFileError(f"{path}: expected a triangle mesh, got {loaded.vertices.shape[0]} vertices, "
                              f"{loaded.faces.shape[0]} faces")
    mesh = trimesh.Trimesh(np.asarray(loaded.vertices, dtype=np.float64), np.asarray(loaded.faces), process=True)
    extent = float(np.max(mesh.extents))
    if not np.isfinite(extent) or extent > MAX_EXTENT_M:
        raise ObjectFileError(ERR_MILLIMETRES.format(path=path, extent=extent, limit=MAX_EXTENT_M))
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int32)


def _find_user_files(objects_dir: Path) -> dict[str, Path]:
    """Map object id -> mesh file in a flat folder or a YCB tree; the tree wins over a flat file."""
    if not objects_dir.is_dir():
        raise ObjectFileError(f"{objects_dir}: objects folder does not exist")
    found: dict[str, Path] = {}
    for item in sorted(objects_dir.iterdir()):
        if item.is_file() and item.suffix.lower() in MESH_SUFFIXES:
            found.setdefault(item.stem, item)
        elif item.is_dir():
            for rel in YCB_TREE_FILES:
                if (item / rel).is_file():
                    found[item.name] = item / rel
                    break
    return found


def _read_meta(folder: Path) -> dict:
    path = folder / "meta.json"
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ObjectFileError(ERR_UNREADABLE.format(path=path, reason=exc)) from exc


def _find_bundled(bundled_dir: Path) -> set[str]:
    """Ids of the bundled objects (folders holding meta.json); none when the folder is absent."""
    try:
        if not bundled_dir.is_dir():
            return set()
        return {p.name for p in bundled_dir.iterdir() if (p / "meta.json").is_file()}
    except OSError as exc:
        raise ObjectFileError(ERR_UNREADABLE.format(path=bundled_dir, reason=exc)) from exc


def _load_bundled(folder: Path) -> ObjectModel:
    meta = _read_meta(folder)
    with np.load(folder / "mesh.npz", allow_pickle=False) as data:
        vertices = data["vertices"].astype(np.float64)
        faces = data["faces"].astype(np.int32)
        uv = UVData(data["uv"], data["uv_faces"]) if "uv" in data.files else None
    texture = folder / meta["texture"] if meta.get("texture") else None
    return ObjectModel(
        object_id=meta["id"], name=meta["name"], vertices=vertices, faces=faces, mass_kg=meta["mass_kg"],
        proxy=bool(meta["proxy"]), watertight=bool(meta["watertight"]), volume_cm3=float(meta["volume_cm3"]),
        source=meta["source"], licence=meta["licence"], meta=meta, texture_path=texture, uv=uv,
        convex_path=folder / "convex.npz",
    )


def _load_user(object_id: str, path: Path, bundled_meta: dict | None) -> ObjectModel:
    import trimesh

    vertices, faces = load_mesh_file(path)
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    watertight = bool(mesh.is_watertight and mesh.is_winding_consistent)
    base = bundled_meta or {}
    meta = {"id": object_id, "name": base.get("name", object_id), "source": str(path), "user": True,
            "frame": "as in the user's file (metres)", "proxy": False}
    return ObjectModel(
        object_id=object_id, name=meta["name"], vertices=vertices, faces=faces,
        mass_kg=base.get("mass_kg"), proxy=False, watertight=watertight,
        volume_cm3=float(mesh.volume) * 1e6, source=str(path), licence="user supplied", meta=meta,
    )


class ObjectLibrary:
    """Objects by id: the bundled 21, plus or overridden by a user's folder. Loads lazily, caches.

    Raises ObjectFileError (a ValueError) when the library would be empty or cannot be read.

    objects_dir: optional flat folder of ``<id>.{obj,ply,stl}`` or a YCB tree
    (``<id>/google_16k/textured.obj`` or ``<id>/textured_simple.obj``), meshes in metres.
    cache_dir: where user-object decompositions are stored (default :func:`default_cache_dir`).
    """

    def __init__(self, objects_dir: Path | None = None, cache_dir: Path | None = None,
                 bundled_dir: Path = OBJECTS_DIR, config: DecomposeConfig = DecomposeConfig()) -> None:
        self._bundled_dir = Path(bundled_dir)
        self._cache_dir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
        self._config = config
        self._user_files = _find_user_files(Path(objects_dir)) if objects_dir is not None else {}
        bundled = _find_bundled(self._bundled_dir)
        if not bundled and not self._user_files:
            user = "" if objects_dir is None else f" and no mesh in {objects_dir}"
            env = os.environ.get("UVGRASP_ASSETS_DIR")
            raise ObjectFileError(ERR_EMPTY.format(bundled=self._bundled_dir, user=user,
                                                   env=repr(env) if env else "unset"))
        self._bundled = bundled
        order = [i for i in DEXYCB_OBJECT_IDS if i in bundled | set(self._user_files)]
        rest = sorted((bundled | set(self._user_files)) - set(order))
        self._ids = tuple(order + rest)
        self._models: dict[str, ObjectModel] = {}
        self._parts: dict[str, list[ConvexPart]] = {}

    def ids(self) -> tuple[str, ...]:
        """All object ids: DexYCB order first, then any others sorted."""
        return self._ids

    def __contains__(self, object_id: object) -> bool:
        return object_id in self._ids

    def __len__(self) -> int:
        return len(self._ids)

    def is_user_object(self, object_id: str) -> bool:
        """True when the object comes from the user's folder (bundled or not)."""
        return object_id in self._user_files

    def _check(self, object_id: str) -> None:
        if object_id in self._ids:
            return
        query = str(object_id).lower()
        matches = difflib.get_close_matches(query, self._ids, n=3, cutoff=0.5)
        matches += [i for i in self._ids if query and query in i and i not in matches]
        raise UnknownObjectError(ERR_UNKNOWN.format(object_id=object_id, matches=", ".join(matches[:5]) or "none"))

    def get(self, object_id: str) -> ObjectModel:
        """The object with this id; raises UnknownObjectError (a KeyError) naming close matches."""
        self._check(object_id)
        if object_id not in self._models:
            if object_id in self._user_files:
                meta = _read_meta(self._bundled_dir / object_id) if object_id in self._bundled else None
                model = _load_user(object_id, self._user_files[object_id], meta)
            else:
                model = _load_bundled(self._bundled_dir / object_id)
            self._models[object_id] = model
        return self._models[object_id]

    def convex_parts(self, object_id: str) -> list[ConvexPart]:
        """Convex parts of an object: committed for bundled ones, cached coacd for user ones."""
        if object_id not in self._parts:
            self._parts[object_id] = self.get(object_id).convex_parts(self._cache_dir, self._config)
        return self._parts[object_id]

    def _n_parts(self, object_id: str) -> int | None:
        if object_id in self._parts:
            return len(self._parts[object_id])
        if object_id in self._user_files:
            model = self.get(object_id)
            parts = find_cached(model.vertices, model.faces, self._config, self._cache_dir)
            return None if parts is None else len(parts)
        record = self._bundled_dir / object_id / "convex.json"
        return json.loads(record.read_text())["n_parts"] if record.is_file() else None

    def summary_rows(self) -> list[dict]:
        """One row per object: id, name, proxy, source, vertices, faces, watertight, volume_cm3,
        convex_parts (None when not decomposed yet). Never runs coacd; bundled rows read metadata only."""
        rows = []
        for oid in self._ids:
            if oid in self._user_files:
                m = self.get(oid)
                row = {"id": oid, "name": m.name, "proxy": m.proxy, "source": m.source,
                       "vertices": int(m.vertices.shape[0]), "faces": int(m.faces.shape[0]),
                       "watertight": m.watertight, "volume_cm3": round(m.volume_cm3, 3)}
            else:
                meta = _read_meta(self._bundled_dir / oid)
                row = {"id": oid, "name": meta["name"], "proxy": bool(meta["proxy"]), "source": meta["source"],
                       "vertices": meta["n_vertices"], "faces": meta["n_faces"],
                       "watertight": bool(meta["watertight"]), "volume_cm3": meta["volume_cm3"]}
            row["convex_parts"] = self._n_parts(oid)
            rows.append(row)
        return rows
