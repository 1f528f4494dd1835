"""Benchmark of SD: per-sample cost vs the physical floor and vs the reference's cost structure, 1 and 2 workers."""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from graspeval.report.benchmark_section import machine_description, write_section

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "graspeval"))
from sd_samples import placements, write_placements  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
OBJECTS = ("006_mustard_bottle", "003_cracker_box", "036_wood_block", "011_banana", "025_mug", "061_foam_brick")
N = 36
N_RUN = 144  # end-to-end runs: enough samples that worker start-up (~1.5 s) does not dominate
SEED = 0


def _samples():
    from graspeval.assets.hands import load_topology
    from graspeval.assets.objects import ObjectLibrary

    ids, verts, poses, objs = placements(N, SEED, OBJECTS)
    lib = ObjectLibrary()
    models = {o: lib.get(o) for o in OBJECTS}
    return ids, verts.astype(np.float64), poses.astype(np.float64), objs, models, load_topology("openhand-right").faces


def _step(p, cid, n_steps):
    for _ in range(n_steps):
        p.stepSimulation(physicsClientId=cid)


def _floor(verts, poses, objs, models, faces) -> float:
    """Bare pybullet in one process: build the concave hand and the object compound, step 35 times."""
    import pybullet as p
    from scipy.spatial.transform import Rotation

    cid = p.connect(p.DIRECT)
    p.setPhysicsEngineParameter(fixedTimeStep=1 / 240, numSolverIterations=150, physicsClientId=cid)
    p.setGravity(0, 9.8, 0, physicsClientId=cid)
    parts = {o: [pt.vertices - m.vertices.mean(0) for pt in m.convex_parts()] for o, m in models.items()}
    start = time.perf_counter()
    for v, pose, o in zip(verts, poses, objs):
        hand_shape = p.createCollisionShape(p.GEOM_MESH, vertices=v.tolist(), indices=faces.reshape(-1).tolist(),
                                            flags=p.GEOM_FORCE_CONCAVE_TRIMESH, physicsClientId=cid)
        hand = p.createMultiBody(0, hand_shape, physicsClientId=cid)
        shapes = [p.createCollisionShape(p.GEOM_MESH, vertices=pv.tolist(), physicsClientId=cid) for pv in parts[o]]
        com = pose[:3, :3] @ models[o].vertices.mean(0) + pose[:3, 3]
        m = len(shapes) - 1
        body = p.createMultiBody(1.0 / len(shapes), shapes[0], basePosition=com.tolist(),
                                 baseOrientation=Rotation.from_matrix(pose[:3, :3]).as_quat().tolist(),
                                 linkMasses=[1.0 / len(shapes)] * m, linkCollisionShapeIndices=shapes[1:],
                                 linkVisualShapeIndices=[-1] * m, linkPositions=[[0, 0, 0]] * m,
                                 linkOrientations=[[0, 0, 0, 1]] * m, linkInertialFramePositions=[[0, 0, 0]] * m,
                                 linkInertialFrameOrientations=[[0, 0, 0, 1]] * m, linkParentIndices=[0] * m,
                                 linkJointTypes=[p.JOINT_FIXED] * m, linkJointAxis=[[0, 0, 1]] * m,
                                 physicsClientId=cid)
        _step(p, cid, 35)
        p.removeBody(body, physicsClientId=cid)
        p.removeBody(hand, physicsClientId=cid)
    p.disconnect(physicsClientId=cid)
    return (time.perf_counter() - start) / len(verts)


def _reference(verts, poses, objs, models, faces, n: int) -> float:
    """obman_train's structure: per sample, V-HACD of the object and both meshes re-read from temporary files."""
    import pybullet as p
    from scipy.spatial.transform import Rotation

    from graspeval.physics.vhacd import VhacdConfig, _quiet_stdout

    start = time.perf_counter()
    for v, pose, o in list(zip(verts, poses, objs))[:n]:
        with tempfile.TemporaryDirectory() as tmp:
            cid = p.connect(p.DIRECT)
            p.setPhysicsEngineParameter(fixedTimeStep=1 / 240, numSolverIterations=150, physicsClientId=cid)
            p.setGravity(0, 9.8, 0, physicsClientId=cid)
            hand_obj, obj_obj, out = Path(tmp, "hand.obj"), Path(tmp, "obj.obj"), Path(tmp, "vhacd.obj")
            _write_obj(hand_obj, v, faces)
            _write_obj(obj_obj, models[o].vertices, models[o].faces)
            with _quiet_stdout():
                p.vhacd(str(obj_obj), str(out), str(Path(tmp, "log.txt")), **VhacdConfig().to_dict())
            hand_shape = p.createCollisionShape(p.GEOM_MESH, fileName=str(hand_obj),
                                                flags=p.GEOM_FORCE_CONCAVE_TRIMESH, physicsClientId=cid)
            p.createMultiBody(0, hand_shape, physicsClientId=cid)
            shape = p.createCollisionShape(p.GEOM_MESH, fileName=str(out), physicsClientId=cid)
            p.createMultiBody(1.0, shape, basePosition=pose[:3, 3].tolist(),
                              baseOrientation=Rotation.from_matrix(pose[:3, :3]).as_quat().tolist(),
                              physicsClientId=cid)
            _step(p, cid, 35)
            p.disconnect(physicsClientId=cid)
    return (time.perf_counter() - start) / n


def _write_obj(path: Path, v, f) -> None:
    lines = [f"v {a} {b} {c}" for a, b, c in np.asarray(v).tolist()]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in np.asarray(f).tolist()]
    path.write_text("\n".join(lines) + "\n")


def _ours(verts, poses, objs, models, faces, engines) -> tuple[float, float]:
    """Per-sample cost of the SD hook in this process (warm caches): (seconds, first-sample seconds)."""
    from graspeval.physics.simulator import make_simulator

    sim = make_simulator("openhand-right", engines=engines)
    t0 = time.perf_counter()
    sim(verts[0], faces, models[objs[0]], poses[0])
    first = time.perf_counter() - t0
    start = time.perf_counter()
    for v, pose, o in zip(verts, poses, objs):
        sim(v, faces, models[o], pose)
    return (time.perf_counter() - start) / len(verts), first


def _mujoco(verts, poses, objs, models, faces) -> tuple[float, float]:
    """Cross-check cost per sample: (MuJoCo incl. hand hulls + compile, pybullet on the convex hand)."""
    import dataclasses

    from graspeval.physics import SimConfig, simulate_mujoco
    from graspeval.physics.simulator import _session, hand_labels_for

    labels = hand_labels_for("openhand-right")
    conf = dataclasses.replace(SimConfig(), hand_geometry="convex")
    out = []
    for run in ("mujoco", "pybullet"):
        start = time.perf_counter()
        for v, pose, o in zip(verts, poses, objs):
            m = models[o]
            if run == "mujoco":
                simulate_mujoco(v, faces, m.convex_parts(), pose, conf, object_com=m.vertices.mean(0), hand_labels=labels)
            else:
                _session(conf).simulate(v, faces, m.convex_parts(), pose, object_key=o,
                                        object_com=m.vertices.mean(0), hand_labels=labels)
        out.append((time.perf_counter() - start) / len(verts))
    return out[0], out[1]


def _runs(tmp: Path, pred: Path, n: int) -> dict[int, float]:
    """samples/s of `graspeval sd` end to end (process start-up included), pybullet only, 1 and 2 workers."""
    from graspeval.sd import SDRunConfig, run_sd

    rates = {}
    for workers in (1, 2):
        start = time.perf_counter()
        run_sd(pred, tmp / f"w{workers}", SDRunConfig(workers=workers, engines=("pybullet",), progress=False,
                                                       report=False))
        rates[workers] = n / (time.perf_counter() - start)
    a, b = ((tmp / f"w{w}" / "per_sample.csv").read_text() for w in (1, 2))
    assert a == b, "1 and 2 workers disagree"
    return rates


def _demo_runs(tmp: Path) -> str:
    """The same end-to-end rates on the committed demo split's ground truth, when it exists."""
    gt = ROOT / "assets" / "demo" / "gt.npz"
    if not gt.is_file():
        return "The demo split (assets/demo/gt.npz) is absent: no demo-set figure."
    with np.load(gt, allow_pickle=False) as data:
        n = len(data["sample_id"])
    rates = _runs(tmp / "demo", gt, n)
    return (f"On the demo split's ground truth ({n} synthetic grasps, assets/demo/gt.npz): 1 worker "
            f"{rates[1]:.1f} samples/s, 2 workers {rates[2]:.1f} samples/s.")


def test_bm_sd(tmp_path):
    ids, verts, poses, objs, models, faces = _samples()
    # interleaved and repeated, best of each, so that the load of other jobs biases neither side
    floors, ourses = [], []
    for _ in range(2):
        floors.append(_floor(verts, poses, objs, models, faces))
        ourses.append(_ours(verts, poses, objs, models, faces, ("pybullet",)))
    floor = min(floors)
    ours, first = min(ourses)
    full, _ = _ours(verts, poses, objs, models, faces, ("pybullet", "mujoco"))
    mj, pb_convex = _mujoco(verts, poses, objs, models, faces)
    n_ref = 12
    ref = _reference(verts, poses, objs, models, faces, n_ref)
    pred = write_placements(tmp_path / "pred.npz", N_RUN, SEED, OBJECTS)
    rates = _runs(tmp_path, pred, N_RUN)
    demo = _demo_runs(tmp_path)
    md = f"""
Machine: {machine_description()}; load average after the run {', '.join(f'{x:.2f}' for x in os.getloadavg())}
(other jobs on the same cores inflate absolute times); floor and SD hook measured interleaved, twice, best of each.
Command: `make bench` (`pytest -p no:xdist tests/benchmarks -o python_files='bm_*.py' -s`).

{N} seeded placements (`tests/graspeval/sd_samples.py`, seed {SEED}) of the open hand (3,266 triangles, the
protocol's concave mesh) under {', '.join(OBJECTS)} (committed coacd parts, <= 64 vertices per hull).

| what | ms per sample |
|---|---|
| physical floor: bare pybullet, build hand + object bodies, 35 steps, one process | {floor * 1e3:.1f} |
| `SDSimulator`, pybullet protocol only (session reused, object parts cached) | {ours * 1e3:.1f} (ratio to floor {ours / floor:.2f}) |
| same, first sample of a process (session start, parts loaded) | {first * 1e3:.1f} |
| `SDSimulator`, protocol + cross-check (convex-hand pybullet + MuJoCo) | {full * 1e3:.1f} |
| MuJoCo cross-check alone (hand hulls, MJCF compile, 35 steps) | {mj * 1e3:.1f} |
| pybullet on the convex hand alone (screening mode) | {pb_convex * 1e3:.1f} |
| reference cost structure (V-HACD res. 1000 + temporary OBJ files per sample), first {n_ref} samples | {ref * 1e3:.1f} |

Speed-up of caching and reuse over the reference structure: {ref / ours:.1f}x (protocol only).

`graspeval sd` end to end, pybullet only, {N_RUN} placements (same generator), worker start-up included (bit-identical results):
1 worker {rates[1]:.1f} samples/s, 2 workers {rates[2]:.1f} samples/s.
{demo}
"""
    write_section("SD simulation (bm_sd)", md)
    print(md)
