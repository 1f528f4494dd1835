"""Hand models and topologies (bundled openhand npz files, a user's MANO pickles) with numpy alone."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from graspeval import paths
from graspeval.assets.hand_model import HandModelData, HandTopology
from graspeval.assets.mano import load_mano

__all__ = ["KNOWN_HAND_MODELS", "hand_model_from_npz", "load_hand_model", "load_topology"]

KNOWN_HAND_MODELS = ("openhand-right", "openhand-left", "mano-right", "mano-left")

_NPZ_REQUIRED = (
    "name", "side", "v_template", "faces", "faces_closed", "weights", "parents", "joint_names",
    "J_regressor", "tip_vertex_ids", "shapedirs", "shape_names", "frame", "provenance",
)


def _npz_str(npz, key: str) -> str:
    return str(np.asarray(npz[key]).reshape(()))


def hand_model_from_npz(path: str | Path) -> HandModelData:
    """Read and validate one hand model npz (the openhand layout; see ARCHITECTURE.md)."""
    path = Path(path)
    with np.load(path, allow_pickle=False) as npz:
        missing = [key for key in _NPZ_REQUIRED if key not in npz.files]
        if missing:
            raise ValueError(f"{path}: missing keys {missing}")
        optional = {key: npz[key] for key in ("posedirs", "hands_components", "hands_mean", "vt", "ft")
                    if key in npz.files}
        return HandModelData(
            name=_npz_str(npz, "name"),
            side=_npz_str(npz, "side"),
            v_template=npz["v_template"],
            faces=npz["faces"],
            faces_closed=npz["faces_closed"],
            weights=npz["weights"],
            parents=npz["parents"],
            joint_names=tuple(npz["joint_names"].tolist()),
            J_regressor=npz["J_regressor"],
            tip_vertex_ids=npz["tip_vertex_ids"],
            shapedirs=npz["shapedirs"],
            shape_names=tuple(npz["shape_names"].tolist()),
            frame=_npz_str(npz, "frame"),
            provenance=_npz_str(npz, "provenance"),
            source=str(path),
            **optional,
        )


def _split_name(name: str) -> tuple[str, str]:
    if name not in KNOWN_HAND_MODELS:
        raise ValueError(f"hand model: expected one of {list(KNOWN_HAND_MODELS)}, got {name!r}")
    family, side = name.split("-")
    return family, side


@functools.lru_cache(maxsize=8)
def _load_cached(name: str, location: str | None) -> HandModelData:
    family, side = _split_name(name)
    if family == "mano":
        return load_mano(location, side)
    path = Path(location) / f"openhand_{side}.npz"
    if not path.is_file():
        raise FileNotFoundError(
            f"{path} not found: the bundled open hand is built by scripts/build_openhand.py "
            "and committed under assets/hands/"
        )
    data = hand_model_from_npz(path)
    if data.name != name or data.side != side:
        raise ValueError(f"{path}: name/side: expected {name!r}/{side!r}, got {data.name!r}/{data.side!r}")
    return data


def _location(name: str, mano_dir: str | Path | None) -> str | None:
    family, _ = _split_name(name)
    if family == "openhand":
        return str(paths.HANDS_DIR)
    mano_dir = mano_dir if mano_dir is not None else paths.mano_dir_from_env()
    return None if mano_dir is None else str(Path(mano_dir).expanduser().resolve())


def load_hand_model(name: str, mano_dir: str | Path | None = None) -> HandModelData:
    """Load a known hand model (cached, read-only arrays).

    Args:
        name: one of ``KNOWN_HAND_MODELS``.
        mano_dir: the folder with the user's MANO_RIGHT.pkl / MANO_LEFT.pkl (mano-* only);
            defaults to ``UVGRASP_MANO_DIR``.

    Raises:
        ValueError: unknown name or invalid contents (the message names the file and key).
        FileNotFoundError: the openhand npz or the MANO folder/file is missing.
    """
    return _load_cached(name, _location(name, mano_dir))


@functools.lru_cache(maxsize=8)
def _topology_cached(name: str, location: str | None) -> HandTopology:
    return _load_cached(name, location).topology()


def load_topology(name: str, mano_dir: str | Path | None = None) -> HandTopology:
    """The cached ``HandTopology`` of a known hand model (see ``load_hand_model``)."""
    return _topology_cached(name, _location(name, mano_dir))
