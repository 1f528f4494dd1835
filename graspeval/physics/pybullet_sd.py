"""Simulation Displacement in pybullet: the ``obman`` protocol (concave hand) and a convex-hand screening mode."""

from __future__ import annotations

import tempfile
import time
from collections.abc import Hashable
from typing import Any
from pathlib import Path

import numpy as np

from graspeval.physics.config import (
    ERR_MESH,
    EngineUnavailableError,
    MeshRejectedError,
    SimConfig,
    SimResult,
    check_sim_inputs,
    make_result,
    object_com_model,
)
from graspeval.geometry.decompose import ConvexPart
from graspeval.physics.hand_parts import hand_convex_parts
from graspeval.physics.objfile import write_obj_f, write_parts_obj_f

__all__ = ["PybulletSession", "simulate_pybullet", "surface_faces", "ERR_NO_SURFACE", "OBJECT_BODY",
           "PYBULLET_LINEAR_DAMPING"]

PYBULLET_LINEAR_DAMPING = 0.04  # Bullet's default, kept as the reference kept it (see free_fall_distance)
ERR_NO_SURFACE = "hand has no face of non-zero area (every vertex on one point or one line)"
# How the body is built, after obman_train's run_simulation (PROTOCOLS.md); recorded in protocol.simulation.
OBJECT_BODY = ("one compound of the convex parts, rotated into the camera axes, centred on the centre of mass and "
               "read by fileName from an OBJ written with %f; identity orientation at the centre of mass; Bullet's "
               "default compound inertia (box of the whole compound's AABB + 2 mm, camera axes); the concave hand read "
               "by fileName from an OBJ written with %f; the world reset before every sample; "
               "deterministicOverlappingPairs at pybullet's default, as in the reference")


def surface_faces(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """The faces of non-zero area: (F', 3) int32 from verts (V, 3) float64 metres and faces (F, 3).

    A face whose corners coincide (or lie exactly on one line) is no surface, and Bullet would still collide it as a
    point or a segment (a hand collapsed onto one point then pushes the object about). Dropping only
    exactly-zero areas leaves every ordinary mesh as it is, bit for bit.
    """
    tri = verts[faces]
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    return faces[area2 > 0]


def create_collision_shape(p: Any, cid: int, **kwargs) -> int:
    """``p.createCollisionShape`` on client ``cid``; a mesh pybullet refuses raises MeshRejectedError."""
    try:
        sid = p.createCollisionShape(physicsClientId=cid, **kwargs)
    except p.error as exc:
        raise MeshRejectedError(ERR_MESH.format(engine="pybullet", what=str(exc))) from exc
    if sid < 0:
        raise MeshRejectedError(ERR_MESH.format(engine="pybullet", what="createCollisionShape returned -1"))
    return sid


class PybulletSession:
    """One pybullet DIRECT client for many samples, its world reset before each (as obman_train's fresh client).

    Use as a context manager (or call ``close``). ``simulate`` builds the hand and the object body the way
    the reference does (``OBJECT_BODY``) and steps; each object's centred parts are prepared once per key.
    """

    def __init__(self, config: SimConfig = SimConfig()):
        import pybullet

        self.config = config
        self._p = pybullet
        self._cid = pybullet.connect(pybullet.DIRECT)
        if self._cid < 0:
            raise EngineUnavailableError("pybullet.connect(DIRECT) failed")
        self._tmp = tempfile.TemporaryDirectory(prefix="graspeval-pybullet-")
        self._centred: dict[Hashable, tuple[list[tuple[np.ndarray, np.ndarray]], np.ndarray]] = {}

    def _reset_world(self) -> None:
        p = self._p
        p.resetSimulation(physicsClientId=self._cid)
        # file caching off: every sample rewrites the same two file names
        p.setPhysicsEngineParameter(enableFileCaching=0, fixedTimeStep=self.config.time_step,
                                    numSolverIterations=self.config.solver_iterations, physicsClientId=self._cid)
        p.setGravity(*self.config.gravity_vector.tolist(), physicsClientId=self._cid)

    def __enter__(self) -> "PybulletSession":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Disconnect the client and remove its files; idempotent."""
        if self._cid is not None:
            self._p.disconnect(physicsClientId=self._cid)
            self._cid = None
            self._centred.clear()
            self._tmp.cleanup()

    def _shape(self, **kwargs) -> int:
        return create_collision_shape(self._p, self._cid, **kwargs)

    def _centred_parts(self, key: Hashable | None, parts: list[ConvexPart],
                       com: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        cached = self._centred.get(key) if key is not None else None
        if cached is not None and np.array_equal(cached[1], com):
            return cached[0]
        centred = [(np.asarray(part.vertices, dtype=np.float64) - com, np.asarray(part.faces)) for part in parts]
        if key is not None:
            self._centred[key] = (centred, com)
        return centred

    def _object_shape(self, centred: list[tuple[np.ndarray, np.ndarray]], rot: np.ndarray) -> int:
        path = Path(self._tmp.name) / "object.obj"
        write_parts_obj_f(path, [(v @ rot.T, f) for v, f in centred])
        return self._shape(shapeType=self._p.GEOM_MESH, fileName=str(path))

    def _hand_shape_ids(self, verts: np.ndarray, faces: np.ndarray, hand_labels: np.ndarray | None,
                        hand_parts: list[ConvexPart] | None = None) -> list[int]:
        if self.config.hand_geometry == "concave":
            faces = surface_faces(verts, faces)
            if not len(faces):
                raise MeshRejectedError(ERR_MESH.format(engine="pybullet", what=ERR_NO_SURFACE))
            path = Path(self._tmp.name) / "hand.obj"
            write_obj_f(path, verts, faces)
            return [self._shape(shapeType=self._p.GEOM_MESH, fileName=str(path),
                                flags=self._p.GEOM_FORCE_CONCAVE_TRIMESH)]
        parts = hand_convex_parts(verts, faces, labels=hand_labels) if hand_parts is None else hand_parts
        if not parts:
            raise MeshRejectedError(ERR_MESH.format(engine="pybullet", what="hand has no solid convex part"))
        return [self._shape(shapeType=self._p.GEOM_MESH, vertices=part.vertices.tolist()) for part in parts]

    def _create_object(self, shape: int, com_cam: np.ndarray) -> int:
        # identity orientation and no inertia given: Bullet's default for a compound, as in the reference
        p = self._p
        body = p.createMultiBody(baseMass=self.config.object_mass, baseCollisionShapeIndex=shape,
                                 basePosition=com_cam.tolist(), physicsClientId=self._cid)
        p.changeDynamics(body, -1, lateralFriction=self.config.object_friction,
                         restitution=self.config.object_restitution, physicsClientId=self._cid)
        return body

    def _create_hand(self, shape_ids: list[int]) -> None:
        for sid in shape_ids:
            body = self._p.createMultiBody(baseMass=0, baseCollisionShapeIndex=sid, physicsClientId=self._cid)
            self._p.changeDynamics(body, -1, lateralFriction=self.config.hand_friction,
                                   restitution=self.config.hand_restitution, physicsClientId=self._cid)

    def simulate(self, hand_verts: np.ndarray, hand_faces: np.ndarray, object_parts: list[ConvexPart],
                 object_pose: np.ndarray, *, object_key: Hashable | None = None,
                 object_com: np.ndarray | None = None, hand_labels: np.ndarray | None = None,
                 hand_parts: list[ConvexPart] | None = None) -> SimResult:
        """Simulate one sample; see ``simulate_pybullet`` for the arguments.

        object_key: any hashable naming the object (its id); its parts are centred on the centre of mass
        once per session and reused. Pass None to prepare them afresh.
        hand_parts: with ``hand_geometry == "convex"``, the hand's convex parts if already made
        (``hand_convex_parts(hand_verts, hand_faces, labels=hand_labels)``, shared with the MuJoCo run);
        None: made here. Ignored for the concave hand.
        """
        if self._cid is None:
            raise RuntimeError("PybulletSession is closed")
        start = time.perf_counter()
        verts, faces, pose = check_sim_inputs(hand_verts, hand_faces, object_parts, object_pose)
        com = object_com_model(object_parts, object_com)
        rot = pose[:3, :3]
        com_start = rot @ com + pose[:3, 3]
        self._reset_world()
        self._create_hand(self._hand_shape_ids(verts, faces, hand_labels, hand_parts))
        obj = self._create_object(self._object_shape(self._centred_parts(object_key, object_parts, com), rot),
                                  com_start)
        for _ in range(self.config.n_steps):
            self._p.stepSimulation(physicsClientId=self._cid)
        pos, quat = self._p.getBasePositionAndOrientation(obj, physicsClientId=self._cid)
        return make_result("pybullet", self.config, com_start, np.asarray(pos), np.asarray(quat),
                           time.perf_counter() - start)


def simulate_pybullet(hand_verts: np.ndarray, hand_faces: np.ndarray, object_parts: list[ConvexPart],
                      object_pose: np.ndarray, config: SimConfig = SimConfig(), *,
                      object_com: np.ndarray | None = None,
                      hand_labels: np.ndarray | None = None) -> SimResult:
    """SD of one sample in a fresh pybullet client (the ``obman`` protocol with the default config).

    hand_verts: (V, 3) float, metres, camera frame. hand_faces: (F, 3) int.
    object_parts: convex parts, object model frame. object_pose: (4, 4) model -> camera.
    object_com: (3,) metres, model frame; default the mean of the parts' vertices (pass the mean of the
    object mesh's vertices for the protocol). hand_labels: (V,) int part per vertex, used only when
    ``config.hand_geometry == "convex"`` (default: surface clusters, see ``hand_parts``).
    Raises NonFiniteStateError, LaunchedAwayError, MeshRejectedError (all SimulationError).
    """
    with PybulletSession(config) as session:
        return session.simulate(hand_verts, hand_faces, object_parts, object_pose,
                                object_com=object_com, hand_labels=hand_labels)
