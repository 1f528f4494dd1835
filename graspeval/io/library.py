"""Checks of a file against the libraries: known hand topologies and known objects."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from graspeval.assets.hands import KNOWN_HAND_MODELS, load_topology
from graspeval.assets.objects import ObjectLibrary

__all__ = ["MANO_N_VERTS", "library_validators"]

MANO_N_VERTS = 778


def library_validators(objects_dir: Path | None = None, mano_dir: Path | None = None
                       ) -> tuple[Callable[[str], int | None], Callable[[str], bool]]:
    """(hand_model -> vertex count, object_id -> known) for ``validate_arrays`` / ``read_hand_set``.

    The hand check raises KeyError naming the known models for an unknown name. MANO's vertex count is
    known without its files, so validating a MANO prediction does not need ``mano_dir``.
    """
    library = ObjectLibrary(objects_dir)

    def hand_model_verts(name: str) -> int | None:
        if name not in KNOWN_HAND_MODELS:
            raise KeyError("known models: " + ", ".join(KNOWN_HAND_MODELS) + ", custom")
        if name.startswith("mano-"):
            return MANO_N_VERTS
        return load_topology(name, mano_dir).n_verts

    return hand_model_verts, library.__contains__
