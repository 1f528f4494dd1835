"""Bundled assets: the YCB object library (and the hand topologies)."""

from graspeval.assets.objects import (
    DEXYCB_OBJECT_IDS,
    ObjectFileError,
    ObjectLibrary,
    ObjectModel,
    UnknownObjectError,
    UVData,
    default_cache_dir,
    load_mesh_file,
)
from graspeval.assets.hand_model import FREIHAND_JOINT_NAMES, MANO_TO_FREIHAND, HandModelData, HandTopology
from graspeval.assets.hands import KNOWN_HAND_MODELS, hand_model_from_npz, load_hand_model, load_topology
from graspeval.assets.mano import MANO_TIP_VERTEX_IDS, read_mano_pickle

__all__ = [
    "DEXYCB_OBJECT_IDS",
    "ObjectFileError",
    "ObjectLibrary",
    "ObjectModel",
    "UnknownObjectError",
    "UVData",
    "default_cache_dir",
    "load_mesh_file",
    "FREIHAND_JOINT_NAMES",
    "KNOWN_HAND_MODELS",
    "MANO_TIP_VERTEX_IDS",
    "MANO_TO_FREIHAND",
    "HandModelData",
    "HandTopology",
    "hand_model_from_npz",
    "load_hand_model",
    "load_topology",
    "read_mano_pickle",
]
