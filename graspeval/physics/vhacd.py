"""The ``obman-vhacd`` compatibility mode: pybullet's built-in V-HACD with the reference parameters, cached."""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import importlib.metadata
import json
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from graspeval.geometry.decompose import (
    ConvexPart,
    DecompositionError,
    _check_mesh,
    _clean_hull,
    as_stored,
    load_parts,
    mesh_hash,
    save_parts,
)

__all__ = ["VhacdConfig", "pybullet_version", "run_vhacd_file", "vhacd_cache_path", "vhacd_decompose", "vhacd_parts"]


@dataclass(frozen=True)
class VhacdConfig:
    """Keyword arguments of ``pybullet.vhacd``; defaults are obman_train's (PROTOCOLS.md)."""

    resolution: int = 1000  # voxels of the V-HACD grid (the reference's coarse setting)
    concavity: float = 0.001  # maximum concavity, metres
    planeDownsampling: int = 4  # noqa: N815 (pybullet's keyword names)
    convexhullDownsampling: int = 4  # noqa: N815
    alpha: float = 0.05  # bias toward clipping along symmetry planes
    beta: float = 0.0  # bias toward clipping along revolution axes
    maxNumVerticesPerCH: int = 64  # noqa: N815
    minVolumePerCH: float = 1e-4  # noqa: N815

    def to_dict(self) -> dict:
        """The parameters as a JSON-ready dict with stable key names."""
        return dataclasses.asdict(self)


def pybullet_version() -> str:
    """Installed pybullet version from package metadata (pybullet itself is not imported)."""
    try:
        return importlib.metadata.version("pybullet")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def _key(digest: str, config: VhacdConfig) -> str:
    payload = {"mesh_hash": digest, "vhacd": config.to_dict(), "pybullet": pybullet_version()}
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def vhacd_cache_path(cache_dir: Path, vertices: np.ndarray, faces: np.ndarray,
                     config: VhacdConfig = VhacdConfig()) -> Path:
    """Cache file of this mesh's decomposition: keyed by mesh hash, parameters and pybullet version."""
    return Path(cache_dir) / f"vhacd-{_key(mesh_hash(vertices, faces), config)[:40]}.npz"


@contextlib.contextmanager
def _quiet_stdout():
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def run_vhacd_file(src: Path, dst: Path, log: Path, config: VhacdConfig = VhacdConfig()) -> None:
    """``pybullet.vhacd`` on the OBJ file ``src``, writing the hulls to ``dst`` (may be ``src``: it is read first).

    V-HACD's progress output (printed from C on file descriptor 1) is silenced.
    """
    import pybullet

    with _quiet_stdout():
        pybullet.vhacd(str(src), str(dst), str(log), **config.to_dict())


def _read_obj_parts(path: Path) -> list[np.ndarray]:
    """Vertex sets (P, 3) of each ``o`` group of V-HACD's OBJ output (face indices are file-global)."""
    verts: list[list[float]] = []
    groups: list[list[int]] = []
    for line in path.read_text().splitlines():
        tok = line.split()
        if not tok:
            continue
        if tok[0] == "o":
            groups.append([])
        elif tok[0] == "v":
            verts.append([float(x) for x in tok[1:4]])
        elif tok[0] == "f":
            if not groups:
                groups.append([])
            groups[-1].extend(int(t.split("/")[0]) - 1 for t in tok[1:])
    v = np.asarray(verts, dtype=np.float64)
    return [v[np.unique(g)] for g in groups if g]


def vhacd_decompose(vertices: np.ndarray, faces: np.ndarray, config: VhacdConfig = VhacdConfig()) -> list[ConvexPart]:
    """Run pybullet's V-HACD on a mesh (through temporary OBJ files, as the reference did).

    vertices: (V, 3) float, metres. faces: (F, 3) int. Raises DecompositionError when V-HACD gives
    nothing usable.
    """
    v, f = _check_mesh(vertices, faces)
    with tempfile.TemporaryDirectory(prefix="graspeval-vhacd-") as tmp:
        src, dst, log = Path(tmp) / "in.obj", Path(tmp) / "out.obj", Path(tmp) / "log.txt"
        lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in v.tolist()]
        lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f.tolist()]
        src.write_text("\n".join(lines) + "\n")
        run_vhacd_file(src, dst, log, config)
        if not dst.is_file():
            raise DecompositionError("pybullet.vhacd wrote no output")
        points = _read_obj_parts(dst)
    parts = [_clean_hull(p, i) for i, p in enumerate(points) if len(p) >= 4]
    if not parts:
        raise DecompositionError("pybullet.vhacd returned no solid part")
    return parts


def vhacd_parts(vertices: np.ndarray, faces: np.ndarray, config: VhacdConfig = VhacdConfig(),
                cache_dir: Path | None = None) -> list[ConvexPart]:
    """Cached :func:`vhacd_decompose`: computed once per (mesh hash, parameters, pybullet version).

    cache_dir: default ``graspeval.assets.objects.default_cache_dir()``. The entry is written
    atomically; a corrupt or mismatching one is recomputed. Fresh parts are returned as stored.
    """
    if cache_dir is None:
        from graspeval.assets.objects import default_cache_dir

        cache_dir = default_cache_dir()
    digest = mesh_hash(vertices, faces)
    path = Path(cache_dir) / f"vhacd-{_key(digest, config)[:40]}.npz"
    record = {"mesh_hash": digest, "vhacd": config.to_dict(), "pybullet_version": pybullet_version()}
    if path.is_file():
        try:
            parts, stored = load_parts(path)
            if all(stored.get(k) == v for k, v in record.items()):
                return parts
        except (OSError, ValueError, DecompositionError):
            pass
    parts = vhacd_decompose(vertices, faces, config)
    save_parts(path, parts, {**record, "n_parts": len(parts)})
    return as_stored(parts)  # what a later run reads back, so both runs simulate the same parts
