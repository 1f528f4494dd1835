"""Small FreiHAND / HO3D / DexYCB folders written in exactly the published layouts, and a MANO-structured model.

Layouts (file names, JSON nesting, pickle protocol and encoding, npz keys, image sizes) follow the
datasets' own toolkits; the values are random but plausible (metres, hands ~0.5 m in front of the camera).
"""

from __future__ import annotations

import json
import pickle
import struct
from pathlib import Path

import numpy as np
from PIL import Image

from graspeval.assets.toyhand import toy_hand_arrays

N_MANO_VERTS = 778


def write_jpg(path: Path, size: tuple[int, int]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.new("RGB", size, (120, 90, 60)).save(path, format="JPEG" if path.suffix == ".jpg" else "PNG")


def hand_points(rng: np.random.Generator, n: int, n_points: int, centre=(0.0, 0.0, 0.5)) -> np.ndarray:
    """(n, n_points, 3) points in a 10 cm box around ``centre`` (metres)."""
    return np.asarray(centre) + 0.1 * (rng.random((n, n_points, 3)) - 0.5)


def intrinsics(f: float, cx: float, cy: float) -> np.ndarray:
    return np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])


# --- MANO -------------------------------------------------------------------------------------------

def _ball(n_verts: int, first: int, rings: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """A closed UV sphere of ``n_verts`` vertices (2 poles + rings x segments, radius 1 cm, 4 cm below
    the origin) and its outward triangles, numbered from ``first``."""
    segments = (n_verts - 2) // rings
    if rings * segments + 2 != n_verts:
        raise ValueError(f"n_verts: expected 2 + a multiple of {rings}, got {n_verts}")
    theta = np.pi * np.arange(1, rings + 1) / (rings + 1)
    phi = 2 * np.pi * np.arange(segments) / segments
    t, p = np.meshgrid(theta, phi, indexing="ij")
    ring = np.c_[np.sin(t.ravel()) * np.cos(p.ravel()), np.sin(t.ravel()) * np.sin(p.ravel()), np.cos(t.ravel())]
    verts = 0.01 * np.vstack([[0.0, 0.0, 1.0], ring, [0.0, 0.0, -1.0]]) + [0.0, -0.04, 0.0]
    k = np.arange(segments)
    at = lambda r, s: 1 + r * segments + s % segments  # noqa: E731
    faces = [np.c_[np.zeros(segments, int), at(0, k), at(0, k + 1)],
             np.c_[np.full(segments, n_verts - 1), at(rings - 1, k + 1), at(rings - 1, k)]]
    for r in range(rings - 1):
        faces += [np.c_[at(r, k), at(r + 1, k), at(r + 1, k + 1)], np.c_[at(r, k), at(r + 1, k + 1), at(r, k + 1)]]
    return verts, first + np.vstack(faces)


def mano_like_dict(seed: int = 0, full_faces: bool = False) -> dict:
    """A dict with MANO_RIGHT.pkl's keys and shapes: the toy hand padded to MANO's 778 vertices.

    full_faces: the padding is a closed ball, so every vertex is on a face (as in MANO, and as a UV
    atlas needs); otherwise the padding vertices are random points on no face.
    """
    toy = toy_hand_arrays("right")
    rng = np.random.default_rng(seed)
    n_extra = N_MANO_VERTS - len(toy["v_template"])
    padding = 0.01 * rng.random((n_extra, 3))
    faces = toy["faces"]
    if full_faces:
        padding, ball_faces = _ball(n_extra, len(toy["v_template"]))
        faces = np.vstack([faces, ball_faces])
    v_template = np.vstack([toy["v_template"], padding])
    return {
        "v_template": v_template,
        "f": faces.astype(np.uint32),
        "weights": np.vstack([toy["weights"], np.tile(np.eye(16)[0], (n_extra, 1))]),
        "posedirs": 1e-3 * rng.standard_normal((N_MANO_VERTS, 3, 135)),
        "J_regressor": np.hstack([toy["J_regressor"], np.zeros((16, n_extra))]),
        "kintree_table": np.vstack([toy["parents"], np.arange(16)]).astype(np.uint32),
        "shapedirs": 1e-3 * rng.standard_normal((N_MANO_VERTS, 3, 10)),
        "hands_components": np.linalg.qr(rng.standard_normal((45, 45)))[0],
        "hands_mean": 0.1 * rng.standard_normal(45),
    }


def write_mano(folder: Path, sides=("right", "left"), full_faces: bool = False) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for k, side in enumerate(sides):
        data = mano_like_dict(seed=k, full_faces=full_faces)
        (folder / f"MANO_{side.upper()}.pkl").write_bytes(pickle.dumps(data, protocol=2))
    return folder


# --- Python-2 pickles (HO3D's meta files) ---------------------------------------------------------------

class _Py2Pickler(pickle._Pickler):
    """Protocol 2 as Python 2 wrote it: text and bytes as 8-bit strings (BINSTRING), read back with latin1."""

    dispatch = pickle._Pickler.dispatch.copy()

    def _save_binstring(self, data: bytes) -> None:
        if len(data) < 256:
            self.write(pickle.SHORT_BINSTRING + bytes([len(data)]) + data)
        else:
            self.write(pickle.BINSTRING + struct.pack("<i", len(data)) + data)

    def save_bytes(self, obj):
        self._save_binstring(obj)
        self.memoize(obj)

    def save_str(self, obj):
        self._save_binstring(obj.encode("latin-1"))
        self.memoize(obj)

    dispatch[bytes] = save_bytes
    dispatch[str] = save_str


def py2_pickle(obj) -> bytes:
    import io

    buf = io.BytesIO()
    _Py2Pickler(buf, protocol=2).dump(obj)
    # the module path numpy had when HO3D was pickled
    return buf.getvalue().replace(b"numpy._core.multiarray", b"numpy.core.multiarray")


# --- FreiHAND -------------------------------------------------------------------------------------------

def write_freihand(root: Path, n_eval: int = 6, n_train: int = 3, seed: int = 0) -> dict:
    """``evaluation_{K,scale,xyz,verts}.json``, ``training_{K,mano,xyz,scale,verts}.json``, ``*/rgb/%08d.jpg``."""
    rng = np.random.default_rng(seed)
    root.mkdir(parents=True, exist_ok=True)
    out = {}
    for split, n in (("evaluation", n_eval), ("training", n_train)):
        xyz, verts = hand_points(rng, n, 21), hand_points(rng, n, N_MANO_VERTS)
        ks = [intrinsics(500.0 + i, 112.0, 112.0) for i in range(n)]
        files = {"K": [k.tolist() for k in ks], "xyz": xyz.tolist(), "verts": verts.tolist(),
                 "scale": [0.03] * n}
        if split == "training":
            files["mano"] = [[rng.standard_normal(61).tolist()] for _ in range(n)]
        for key, value in files.items():
            (root / f"{split}_{key}.json").write_text(json.dumps(value))
        for i in range(n):
            write_jpg(root / split / "rgb" / f"{i:08d}.jpg", (224, 224))
        out[split] = {"xyz": xyz, "verts": verts, "K": np.array(ks)}
    return out


# --- HO3D -----------------------------------------------------------------------------------------------

HO3D_OBJECT = "006_mustard_bottle"


def ho3d_train_meta(rng: np.random.Generator, with_hand: bool = True) -> dict:
    meta = {
        "camMat": intrinsics(614.0, 320.0, 240.0),
        "objRot": 0.3 * rng.standard_normal((3, 1)),
        "objTrans": np.array([0.02, -0.01, -0.5]) + 0.01 * rng.standard_normal(3),  # OpenGL: in front is -z
        "objName": HO3D_OBJECT,
        "objLabel": np.int64(5),
        "objCorners3D": rng.standard_normal((8, 3)),
        "handPose": 0.2 * rng.standard_normal(48),
        "handBeta": 0.5 * rng.standard_normal(10),
        "handTrans": np.array([0.0, 0.0, -0.5]) + 0.01 * rng.standard_normal(3),
        "handJoints3D": np.array([0.0, 0.0, -0.5]) + 0.05 * rng.standard_normal((21, 3)),
    }
    if not with_hand:
        for key in ("handPose", "handBeta", "handTrans", "handJoints3D"):
            meta[key] = None
    return meta


def write_ho3d(root: Path, seed: int = 0) -> dict:
    """train/{seq}/{rgb,meta}, evaluation/{seq}/{rgb,meta}, train.txt, evaluation.txt (v3: jpg; seq 'SM1' png as v2)."""
    rng = np.random.default_rng(seed)
    metas: dict[str, dict] = {}
    train = [("MC1", "0000"), ("MC1", "0001"), ("SM1", "0000"), ("SM1", "0001")]
    for seq, frame in train:
        meta = ho3d_train_meta(rng, with_hand=(seq, frame) != ("SM1", "0001"))
        metas[f"{seq}/{frame}"] = meta
        path = root / "train" / seq / "meta" / f"{frame}.pkl"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(py2_pickle(meta))
        write_jpg(root / "train" / seq / "rgb" / f"{frame}.{'png' if seq == 'SM1' else 'jpg'}", (640, 480))
    (root / "train.txt").write_text("".join(f"{s}/{f}\n" for s, f in train))
    evaluation = [("SM5", "0000"), ("SM5", "0003")]
    for seq, frame in evaluation:
        meta = {"camMat": intrinsics(614.0, 320.0, 240.0), "handJoints3D": np.array([0.01, 0.02, -0.5]),
                "handBoundingBox": np.array([100.0, 120.0, 300.0, 330.0]), "objRot": np.zeros((3, 1)),
                "objTrans": np.array([0.0, 0.0, -0.5]), "objName": HO3D_OBJECT}
        metas[f"{seq}/{frame}"] = meta
        path = root / "evaluation" / seq / "meta" / f"{frame}.pkl"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(py2_pickle(meta))
        write_jpg(root / "evaluation" / seq / "rgb" / f"{frame}.jpg", (640, 480))
    (root / "evaluation.txt").write_text("".join(f"{s}/{f}\n" for s, f in evaluation))
    return metas


# --- DexYCB ---------------------------------------------------------------------------------------------

def write_dexycb(root: Path, subjects, seed: int = 0, num_frames: int = 1, images: bool = False,
                 labelled=lambda q: q % 5 == 4) -> dict:
    """Subjects with 100 sequences each; labels for the sequences ``labelled`` (by index) picks, by default
    the S0 val/test ones (index % 5 == 4).

    Sequence index 4 of the first subject is left-handed; frame 0 of camera 0 of sequence 9 has no hand.
    images: also write each labelled frame's ``color_%06d.jpg`` (640x480).
    """
    import yaml

    from graspeval.io.datasets.dexycb import SERIALS

    rng = np.random.default_rng(seed)
    for serial in SERIALS:
        path = root / "calibration" / "intrinsics" / f"{serial}_640x480.yml"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(yaml.safe_dump({"color": {"fx": 615.0, "fy": 616.0, "ppx": 320.5, "ppy": 240.5},
                                        "depth": {"fx": 615.0, "fy": 616.0, "ppx": 320.5, "ppy": 240.5}}))
    calib = "20200709_subject_1"
    betas = (0.3 * rng.standard_normal(10)).tolist()
    (root / "calibration" / f"mano_{calib}").mkdir(parents=True, exist_ok=True)
    (root / "calibration" / f"mano_{calib}" / "mano.yml").write_text(yaml.safe_dump({"betas": betas}))
    labels = {}
    for s_i, subject in enumerate(subjects):
        for q in range(100):
            seq = f"20200709_1415{q:02d}"
            seq_dir = root / subject / seq
            side = "left" if (s_i == 0 and q == 4) else "right"
            seq_dir.mkdir(parents=True, exist_ok=True)
            (seq_dir / "meta.yml").write_text(yaml.safe_dump({
                "serials": list(SERIALS), "num_frames": num_frames, "ycb_ids": [2, 5, 14], "ycb_grasp_ind": 1,
                "mano_sides": [side], "mano_calib": [calib]}))
            if not labelled(q):
                continue
            for c, serial in enumerate(SERIALS):
                for f in range(num_frames):
                    rot = np.linalg.qr(rng.standard_normal((3, 3)))[0]
                    rot *= np.sign(np.linalg.det(rot))
                    pose_y = np.stack([np.hstack([rot, [[0.0], [0.0], [0.6]]])] * 3).astype(np.float32)
                    pose_m = np.concatenate([0.3 * rng.standard_normal(48), [0.0, 0.0, 0.55]])[None].astype(np.float32)
                    joint_3d = (np.array([0.0, 0.0, 0.55]) + 0.05 * rng.standard_normal((1, 21, 3))).astype(np.float32)
                    if s_i == 0 and q == 9 and c == 0 and f == 0:
                        joint_3d[:] = -1
                        pose_m[:] = 0
                    sid = f"{subject}/{seq}/{serial}/{f:06d}"
                    labels[sid] = {"pose_y": pose_y, "pose_m": pose_m, "joint_3d": joint_3d, "side": side,
                                   "betas": np.array(betas)}
                    (seq_dir / serial).mkdir(exist_ok=True)
                    np.savez_compressed(seq_dir / serial / f"labels_{f:06d}.npz", seg=np.zeros((480, 640), np.uint8),
                                        pose_y=pose_y, pose_m=pose_m, joint_3d=joint_3d,
                                        joint_2d=np.zeros((1, 21, 2), np.float32))
                    if images:
                        write_jpg(seq_dir / serial / f"color_{f:06d}.jpg", (640, 480))
    return labels
