"""The real benchmarks (FreiHAND, HO3D v2/v3, DexYCB) as RGB2UV training samples: graspeval's readers as SampleReaders.

Each split is read by ``graspeval.io.datasets`` (OpenCV camera frame, metres, FreiHAND joint order,
MANO's 778 vertices) and handed to ``uvmodel.uv.HandObjectDataset`` sample by sample. The UV targets
need the hand mesh: FreiHAND stores it; HO3D and DexYCB give it only through the user's MANO
(``mano_dir``), and a joints-only split is refused. MANO's topology has no shipped UV atlas: the
mapper generates one from the user's MANO files (``uvmodel.uv.generated_atlas``), so every dataset
needs ``mano_dir`` for training. Contact labels (4 mm, as the synthetic data) come from the object
models the dataset's poses belong to (DexYCB's ``<root>/models``, HO3D's YCB-Video models given as
``objects``); FreiHAND has no object: no contact, and the object hint is the zero point (the network
then learns the absolute wrist depth). The readers have no segmentation: hand and object masks are
empty (training does not use them). DexYCB is read with its right-hand sequences only (one topology).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from graspeval import paths
from graspeval.io.datasets import read_dataset
from graspeval.io.datasets.convert import objects_folder
from uvmodel.uv.dataset import RawSample, library_mesh
from uvmodel.uv.maps import contact_labels

__all__ = ["ERR_JOINTS_ONLY", "ERR_NO_OBJECTS", "REAL_DATASETS", "TRAIN_SPLITS", "VAL_SPLITS", "RealReader",
           "open_real_reader"]

REAL_DATASETS = ("freihand", "ho3d", "dexycb")
TRAIN_SPLITS = {"freihand": "training", "ho3d": "train", "dexycb": "s0-train"}
# HO3D's evaluation split has no hand annotation (its ground truth is on the server): no default val split.
VAL_SPLITS = {"freihand": "evaluation", "ho3d": None, "dexycb": "s0-val"}
ERR_JOINTS_ONLY = ("{dataset} {split}: joints only, no hand vertices: RGB2UV's targets (P, M_con, L_V) are "
                   "built from the mesh; {how}")
ERR_NO_OBJECTS = ("{dataset} {split}: the object hint and the contact labels need the models its poses belong "
                  "to: pass --objects (the YCB-Video models folder, <id>/textured_simple.obj)")


class RealReader:
    """A ``uvmodel.uv.dataset.SampleReader`` over one ``graspeval.io.datasets.DatasetSplit``.

    Args:
        split: a split with vertices (``verts`` not None) and joints.
        objects: the folder of the object models its poses belong to (``graspeval --objects`` layout),
            or None when the split has no object.

    ``read`` gives image (H, W, 3) uint8 as stored, seg zeros (no segmentation), verts (778, 3) and
    joints (21, 3) float32 metres in the camera frame, K (3, 3) float32, object_id ("" without an
    object), object_pose (4, 4) float32 (identity without an object), contact (778,) bool.
    """

    def __init__(self, split, objects: str | Path | None = None) -> None:
        if split.verts is None or split.joints is None:
            how = "this split has no hand annotations to train on"
            if split.joints is not None:
                how = ("its vertices come from the MANO parameters: pass --mano-dir (the folder with "
                       "MANO_RIGHT.pkl) or set UVGRASP_MANO_DIR")
            raise ValueError(ERR_JOINTS_ONLY.format(dataset=split.dataset, split=split.split, how=how))
        if split.object_id is not None and objects is None:
            raise ValueError(ERR_NO_OBJECTS.format(dataset=split.dataset, split=split.split))
        self.split, self.hand_model = split, str(split.hand_model)
        self._objects = None if objects is None else str(Path(objects).resolve())
        self._contact: dict[int, np.ndarray] = {}

    def __len__(self) -> int:
        return len(self.split)

    def object_mesh(self, object_id: str) -> tuple[np.ndarray, np.ndarray] | None:
        if not object_id:
            return None
        return library_mesh(self._objects, object_id)

    def read(self, index: int) -> RawSample:
        s = self.split
        path = Path(s.image_path[index])
        if not path.is_file():
            raise ValueError(f"{s.sample_id[index]}: image {path} missing")
        image = np.array(Image.open(path).convert("RGB"))
        verts = s.verts[index].astype(np.float32)
        if s.object_id is None:
            object_id, pose = "", np.eye(4, dtype=np.float32)
        else:
            object_id, pose = str(s.object_id[index]), s.object_pose[index].astype(np.float32)
        return RawSample(str(s.sample_id[index]), image, np.zeros(image.shape[:2], np.uint8), verts,
                         s.joints[index].astype(np.float32), s.K[index].astype(np.float32), object_id, pose,
                         self._contact_of(index, object_id, pose))

    def _contact_of(self, index: int, object_id: str, pose: np.ndarray) -> np.ndarray:
        """(778,) bool hand vertices within 4 mm of (or inside) the posed object; computed once per sample."""
        if index not in self._contact:
            mesh = self.object_mesh(object_id)
            if mesh is None:
                contact = np.zeros(self.split.verts.shape[1], bool)
            else:
                posed = np.asarray(mesh[0], np.float64) @ pose[:3, :3].T.astype(np.float64) + pose[:3, 3]
                contact = contact_labels(self.split.verts[index], posed, np.asarray(mesh[1]))
            self._contact[index] = contact
        return self._contact[index]


def open_real_reader(dataset: str, root: str | Path, split: str | None = None, mano_dir: str | Path | None = None,
                     objects: str | Path | None = None) -> RealReader:
    """One split of a real dataset as a RealReader.

    Args:
        dataset: one of ``REAL_DATASETS``. root: its folder (the published layout).
        split: the split's name (default ``TRAIN_SPLITS[dataset]``).
        mano_dir: the user's MANO folder (HO3D and DexYCB vertices; every dataset's UV atlas); default
            ``UVGRASP_MANO_DIR``.
        objects: HO3D: the YCB-Video models folder (required); DexYCB: default ``<root>/models``.

    Raises:
        ValueError (``graspeval.io.datasets.DatasetError`` among them) naming the file or option.
    """
    mano_dir = paths.mano_dir_from_env() if mano_dir is None else mano_dir
    if dataset not in REAL_DATASETS:
        raise ValueError(f"--dataset: expected one of {', '.join(REAL_DATASETS)}, got {dataset!r}")
    split = TRAIN_SPLITS[dataset] if split is None else split
    side = "right" if dataset == "dexycb" and mano_dir is not None else None
    data = read_dataset(dataset, root, split, mano_dir, side)
    folder = objects_folder(dataset, Path(root), None if objects is None else Path(objects), data.object_id)
    return RealReader(data, folder)
