"""The ``obman-exact`` compatibility mode: obman_train's SD simulation reproduced step for step, V-HACD per sample."""

from __future__ import annotations

import hashlib
import json
import tempfile
import time
import zlib
from pathlib import Path

import numpy as np

from graspeval.files import atomic_write_bytes
from graspeval.geometry.decompose import DecompositionError
from graspeval.physics.config import (EngineUnavailableError, SimConfig, SimResult, SimulationInputError,
                                      check_sim_inputs, make_result)
from graspeval.physics.objfile import write_obj_f
from graspeval.physics.pybullet_sd import create_collision_shape
from graspeval.physics.vhacd import VhacdConfig, pybullet_version, run_vhacd_file

__all__ = ["OBMAN_EXACT_NOTE", "hull_cache_path", "simulate_obman_exact"]

OBMAN_EXACT_NOTE = (
    "obman-exact: obman_train mano_train/simulation/simulate.py run_simulation reproduced step for step: a fresh "
    "pybullet client per sample; enableFileCaching 0, numSolverIterations and fixedTimeStep set, "
    "deterministicOverlappingPairs left at pybullet's default; hand and object written to OBJ files with %f "
    "(micrometre rounding); the hand read back by fileName as a concave triangle mesh; the object's vertices posed "
    "in the camera frame, centred on their mean and decomposed per sample by pybullet's built-in V-HACD with the "
    "reference parameters; the V-HACD output loaded by fileName as one compound, body at the vertex mean with "
    "identity orientation and Bullet's default compound inertia (the box of the whole compound's AABB, camera axes); "
    "SD = |final base position - vertex mean|. The reference called the testVHACD executable; here pybullet.vhacd "
    "with the same parameters. V-HACD's output is cached by the exact bytes of its input file (with its parameters "
    "and the pybullet version), so a pose seen before (another method on the same test set, a rerun) skips it "
    "and gets the same hulls byte for byte.")


def hull_cache_path(cache_dir: Path, obj_bytes: bytes, vhacd: VhacdConfig = VhacdConfig()) -> Path:
    """Cache file of V-HACD's output for this exact input file: keyed by its bytes, parameters, pybullet version."""
    digest = hashlib.sha256(obj_bytes)
    digest.update(json.dumps({"vhacd": vhacd.to_dict(), "pybullet": pybullet_version()}, sort_keys=True).encode())
    return Path(cache_dir) / "obman-exact" / f"hulls-{digest.hexdigest()[:40]}.obj.z"


def _hulls(obj_file: Path, hulls: Path, vhacd: VhacdConfig, cache_dir: Path | None) -> None:
    """V-HACD of ``obj_file`` into ``hulls``, from the cache when this input was decomposed before."""
    cached = None if cache_dir is None else hull_cache_path(cache_dir, obj_file.read_bytes(), vhacd)
    if cached is not None and cached.is_file():
        try:
            hulls.write_bytes(zlib.decompress(cached.read_bytes()))
            return
        except zlib.error:  # a damaged entry is made again
            pass
    # the reference wrote the hulls over its input; a separate file shows a failure (same content otherwise)
    run_vhacd_file(obj_file, hulls, hulls.with_suffix(".log"), vhacd)
    if not hulls.is_file() or hulls.stat().st_size == 0:
        raise DecompositionError("pybullet.vhacd wrote no output")
    if cached is not None:
        try:
            cached.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_bytes(cached, zlib.compress(hulls.read_bytes(), 6))
        except OSError:  # a read-only or full cache costs speed, never the result
            pass


def _body(p, cid: int, shape: int, mass: float, position: list[float], friction: float, restitution: float) -> int:
    body = p.createMultiBody(baseMass=mass, basePosition=position, baseCollisionShapeIndex=shape,
                             physicsClientId=cid)
    p.changeDynamics(body, -1, lateralFriction=friction, restitution=restitution, physicsClientId=cid)
    return body


def _step(p, cid: int, config: SimConfig, hand_file: Path, faces: np.ndarray, obj_file: Path,
          com: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Build the reference's world in client ``cid``, step it; (final position (3,), quaternion (4,))."""
    p.resetSimulation(physicsClientId=cid)
    p.setPhysicsEngineParameter(enableFileCaching=0, physicsClientId=cid)
    p.setPhysicsEngineParameter(numSolverIterations=config.solver_iterations, physicsClientId=cid)
    p.setPhysicsEngineParameter(fixedTimeStep=config.time_step, physicsClientId=cid)
    p.setGravity(*config.gravity_vector.tolist(), physicsClientId=cid)
    hand = create_collision_shape(p, cid, shapeType=p.GEOM_MESH, fileName=str(hand_file), flags=p.GEOM_FORCE_CONCAVE_TRIMESH,
                  indices=faces.reshape(-1).tolist())
    _body(p, cid, hand, 0.0, [0.0, 0.0, 0.0], config.hand_friction, config.hand_restitution)
    shape = create_collision_shape(p, cid, shapeType=p.GEOM_MESH, fileName=str(obj_file))
    obj = _body(p, cid, shape, config.object_mass, com.tolist(), config.object_friction, config.object_restitution)
    for _ in range(config.n_steps):
        p.stepSimulation(physicsClientId=cid)
    pos, quat = p.getBasePositionAndOrientation(obj, physicsClientId=cid)
    return np.asarray(pos, dtype=np.float64), np.asarray(quat, dtype=np.float64)


def simulate_obman_exact(hand_verts: np.ndarray, hand_faces: np.ndarray, object_verts: np.ndarray,
                         object_faces: np.ndarray, object_pose: np.ndarray, config: SimConfig = SimConfig(),
                         vhacd: VhacdConfig = VhacdConfig(), cache_dir: str | Path | None = None) -> SimResult:
    """SD of one sample exactly as obman_train computes it (see ``OBMAN_EXACT_NOTE``).

    hand_verts: (V, 3) float, metres, camera frame; hand_faces: (F, 3) int, the open hand as given (no face
    dropped, as in the reference). object_verts: (Vo, 3) float, metres, object model frame; object_faces:
    (Fo, 3) int. object_pose: (4, 4) model -> camera. config: engine parameters (hand_geometry must be
    "concave"). cache_dir: where V-HACD outputs are kept (``hull_cache_path``); None: no cache. Raises
    ValueError for bad inputs, DecompositionError when V-HACD writes nothing, MeshRejectedError,
    NonFiniteStateError, LaunchedAwayError.
    """
    import pybullet as p

    if config.hand_geometry != "concave":
        raise ValueError(f"obman-exact: expected hand_geometry 'concave', got {config.hand_geometry!r}")
    start = time.perf_counter()
    obj_v = np.asarray(object_verts, dtype=np.float64)
    if obj_v.ndim != 2 or obj_v.shape[1] != 3 or len(obj_v) < 4 or not np.isfinite(obj_v).all():
        raise SimulationInputError(f"object_verts: expected (V>=4, 3) finite float, metres, got {obj_v.shape}")
    verts, faces, pose = check_sim_inputs(hand_verts, hand_faces, [obj_v], object_pose)
    posed = obj_v @ pose[:3, :3].T + pose[:3, 3]
    com = np.mean(posed, axis=0)
    with tempfile.TemporaryDirectory(prefix="graspeval-obman-exact-") as tmp:
        hand_file, obj_file, hulls = Path(tmp) / "hand.obj", Path(tmp) / "obj.obj", Path(tmp) / "hulls.obj"
        write_obj_f(hand_file, verts, faces)
        write_obj_f(obj_file, posed - com, np.asarray(object_faces))
        _hulls(obj_file, hulls, vhacd, None if cache_dir is None else Path(cache_dir))
        cid = p.connect(p.DIRECT)
        if cid < 0:
            raise EngineUnavailableError("pybullet.connect(DIRECT) failed")
        try:
            pos, quat = _step(p, cid, config, hand_file, faces, hulls, com)
        finally:
            p.disconnect(physicsClientId=cid)
    return make_result("pybullet", config, com, pos, quat, time.perf_counter() - start)
