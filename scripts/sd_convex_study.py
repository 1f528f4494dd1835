"""Convex-hand screening vs the obman protocol on synthetic grasps: stable/unstable agreement and SD distance.

Usage: python scripts/sd_convex_study.py --n 1000 --out reports/sd_convex_study [--workers 2] [--seed 0]

Synthesises grasps (uvmodel.data.grasps) on several objects, writes them as a schema v1 prediction file
in camera frames whose +y is each grasp's gravity, runs ``graspeval sd`` (protocol concave hand, convex
hand in pybullet and MuJoCo) into OUT/run (resumable), and writes the agreement of the convex hand with
the protocol into reports/benchmarks.md (section "SD convex-hand screening vs protocol").
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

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


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=ROOT / "reports" / "sd_convex_study")
    args = parser.parse_args(argv)
    from graspeval.physics.mujoco_config import MujocoConfig
    from graspeval.sd import SDRunConfig, run_sd

    args.out.mkdir(parents=True, exist_ok=True)
    pred = args.out / "grasps.npz"
    if not pred.is_file():
        write_grasp_file(pred, args.n, args.seed)
    t0 = time.perf_counter()
    doc = run_sd(pred, args.out / "run", SDRunConfig(workers=args.workers, progress=False))
    wall = time.perf_counter() - t0
    geo = doc["sd_crosscheck"]["pairs"]["geometry"]
    eng = doc["sd_crosscheck"]["pairs"]["protocol_vs_mujoco"]
    md = (f"{doc['n_samples']} synthetic grasps (uvmodel.data.grasps, seed {args.seed}) on {', '.join(OBJECTS)}; "
          f"gravity along each grasp's own direction; grasps synthesised without the SD rejection rule, so "
          f"stable and unstable ones both occur. SD protocol mean {doc['sd_cm']:.2f} cm. Both pybullet runs use the "
          "current default `obman` body construction (since 2026-12-15, commit 04d514b: one compound in camera axes "
          "read from a %f OBJ, Bullet's compound inertia), MuJoCo the same body with the calibrated `MujocoConfig` "
          f"(`{MujocoConfig()}`).\n"
          f"Command: `.venv/bin/python scripts/sd_convex_study.py --n {args.n} --seed {args.seed} "
          f"--workers {args.workers} --out DIR` (resumable; grasp synthesis dominates the time).\n\n"
          "| pair | n | stable/unstable agreement (2 cm) | Pearson r | mean abs diff cm | max abs diff cm |\n"
          "|---|---|---|---|---|---|\n")
    for name, p in (("convex hand vs protocol (pybullet)", geo), ("MuJoCo convex vs protocol", eng)):
        md += (f"| {name} | {p['n']} | {p['agreement_rate']:.3f} | {p['pearson_r']:.3f} | "
               f"{p['mean_abs_diff_cm']:.2f} | {p['max_abs_diff_cm']:.2f} |\n")
    md += f"\nSimulation failures: {doc['n_sim_failed']}. Wall time of the SD run: {wall:.0f} s ({args.workers} workers).\n"
    sys.path.insert(0, str(ROOT / "tests" / "benchmarks"))
    from _report import machine_description, write_section

    write_section("SD convex-hand screening vs protocol", f"Machine: {machine_description()}.\n\n{md}")
    (args.out / "summary.json").write_text(json.dumps(doc["sd_crosscheck"], indent=2) + "\n")
    print(md)


if __name__ == "__main__":
    main()
