"""Helpers the study scripts share (run as `python scripts/NAME.py`, so this folder is on sys.path)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

__all__ = ["OBJECTS", "ROOT", "cpu_ms", "demo_samples", "sd_hook_cost", "write_grasp_file"]

ROOT = Path(__file__).resolve().parents[1]

OBJECTS = ("006_mustard_bottle", "003_cracker_box", "004_sugar_box", "011_banana", "025_mug",
           "061_foam_brick", "021_bleach_cleanser", "035_power_drill")


def _camera_pose(gravity: np.ndarray) -> np.ndarray:
    """(4, 4) object -> camera with the object's ``gravity`` direction mapped to camera +y, 0.5 m ahead."""
    from scipy.spatial.transform import Rotation

    g = np.asarray(gravity, np.float64) / np.linalg.norm(gravity)
    rot, _ = Rotation.align_vectors([[0.0, 1.0, 0.0]], [g])
    pose = np.eye(4)
    pose[:3, :3] = rot.as_matrix()
    pose[:3, 3] = [0.0, 0.0, 0.5]
    return pose


def write_grasp_file(path: Path, n: int, seed: int) -> Path:
    """Synthesise about ``n`` grasps spread over OBJECTS and write them as a prediction file."""
    from graspeval.io import write_hand_set
    from uvmodel.data.grasps import GraspSynthConfig, synthesize_grasps

    # No SD rejection: the study needs unstable grasps as well as stable ones, or the agreement rate
    # would only say how often both modes call a stable grasp stable.
    config = GraspSynthConfig(max_sd_m=None)

    per = int(np.ceil(n / len(OBJECTS)))
    ids, verts, poses, objs = [], [], [], []
    for oid in OBJECTS:
        part = path.parent / f"grasps-nosd-{oid}-{per}-{seed}.npz"  # per object, so an interrupted study resumes
        if not part.is_file():
            t0 = time.perf_counter()
            gs = synthesize_grasps(oid, per, seed, config)
            print(f"{oid}: {len(gs)} grasps in {time.perf_counter() - t0:.0f} s", flush=True)
            np.savez(part.with_suffix(".tmp.npz"), verts=gs.verts, gravity=gs.gravity)
            part.with_suffix(".tmp.npz").replace(part)
        with np.load(part) as data:
            g_verts, g_gravity = data["verts"], data["gravity"]
        for i in range(len(g_verts)):
            pose = _camera_pose(g_gravity[i])
            verts.append(g_verts[i].astype(np.float64) @ pose[:3, :3].T + pose[:3, 3])
            poses.append(pose)
            ids.append(f"{oid}-{i:04d}")
            objs.append(oid)
    return write_hand_set(path, sample_id=ids[:n], hand_verts=np.array(verts[:n], np.float32),
                          hand_model="openhand-right", object_id=objs[:n], object_pose=np.array(poses[:n], np.float32))


def demo_samples(name: str) -> list[tuple]:
    """(sample_id, hand_verts (V, 3) float64, faces, object model, object_pose (4, 4) float64) of a demo file."""
    from graspeval.assets.hands import load_topology
    from graspeval.assets.objects import ObjectLibrary
    from graspeval.io.schema import read_hand_set

    hs = read_hand_set(ROOT / "assets" / "demo" / f"{name}.npz")
    if hs.hand_model != "openhand-right":
        raise ValueError(f"{name}: expected the demo split's openhand-right hands, got {hs.hand_model!r}")
    faces = load_topology(hs.hand_model).faces
    library = ObjectLibrary()
    return [(str(sid), hs.hand_verts[i].astype(np.float64), faces, library.get(str(hs.object_id[i])),
             hs.object_pose[i].astype(np.float64)) for i, sid in enumerate(hs.sample_id)]


def sd_hook_cost(n: int, ks: tuple[int, ...]) -> dict[int, float]:
    """CPU ms per sample of the SD hook (pybullet only) for each K, in this process, on pred_medium's first n."""
    from graspeval.physics.simulator import make_simulator

    samples = demo_samples("pred_medium")[:n]
    out = {}
    for k in ks:
        sim = make_simulator("openhand-right", engines=("pybullet",), jitter=k, seed=0)
        sim(*samples[0][1:])  # warm: session and parts
        t0 = time.process_time()
        for _, *scene in samples:
            sim(*scene)
        out[k] = 1000.0 * (time.process_time() - t0) / n
    return out


def cpu_ms(fn, n: int) -> float:
    """Mean CPU milliseconds of fn(i) over i < n (one warm-up call first)."""
    fn(0)
    start = time.process_time()
    for i in range(n):
        fn(i)
    return 1000.0 * (time.process_time() - start) / n
