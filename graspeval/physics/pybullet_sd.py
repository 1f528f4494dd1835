"""Simulation Displacement in pybullet: the ``obman`` protocol (concave hand) and a convex-hand screening mode."""

from __future__ import annotations

import time
from collections.abc import Hashable

import numpy as np

from graspeval.physics.config import (
    ERR_MESH,
    MeshRejectedError,
    SimConfig,
    SimResult,
    box_inertia_diag,
    check_sim_inputs,
    make_result,
    object_com_model,
)
from graspeval.physics.decompose import ConvexPart
from graspeval.physics.hand_parts import hand_convex_parts

__all__ = ["PybulletSession", "simulate_pybullet", "surface_faces", "ERR_NO_SURFACE", "PYBULLET_LINEAR_DAMPING"]

PYBULLET_LINEAR_DAMPING = 0.04  # Bullet's default, kept as the reference kept it (see free_fall_distance)
# pybullet refuses to free a collision shape once a body has used it, even after removeBody; the
# session therefore resets the whole world (dropping its object cache) after this many hand shapes.
RESET_AFTER_SHAPES = 256
ERR_NO_SURFACE = "hand has no face of non-zero area (every vertex on one point or one line)"


def surface_faces(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """The faces of non-zero area: (F', 3) int32 from verts (V, 3) float64 metres and faces (F, 3).

    A face whose corners coincide (or lie exactly on one line) is no surface, and Bullet would still collide it as a
    point or a segment (a hand collapsed onto one point then pushes the object about). Dropping only
    exactly-zero areas leaves every ordinary mesh as it is, bit for bit.
    """
    tri = verts[faces]
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    return faces[area2 > 0]


def _quat_xyzw(rot: np.ndarray) -> list[float]:
    from scipy.spatial.transform import Rotation

    return [float(x) for x in Rotation.from_matrix(rot).as_quat()]


class PybulletSession:
    """One pybullet DIRECT client for many samples; caches each object's convex collision shapes.

    Use as a context manager (or call ``close``). ``simulate`` builds the hand, places the object,
    steps, and removes both bodies again, so consecutive samples do not see each other.
    """

    def __init__(self, config: SimConfig = SimConfig()):
        import pybullet

        self.config = config
        self._p = pybullet
        self._cid = pybullet.connect(pybullet.DIRECT)
        if self._cid < 0:
            raise RuntimeError("pybullet.connect(DIRECT) failed")
        self._object_shapes: dict[Hashable, tuple[list[int], np.ndarray]] = {}
        self._spent_shapes = 0
        self._reset_world()

    def _reset_world(self) -> None:
        self._p.resetSimulation(physicsClientId=self._cid)
        self._p.setPhysicsEngineParameter(
            fixedTimeStep=self.config.time_step, numSolverIterations=self.config.solver_iterations,
            deterministicOverlappingPairs=1, physicsClientId=self._cid)
        self._p.setGravity(*self.config.gravity_vector.tolist(), physicsClientId=self._cid)
        self._object_shapes.clear()
        self._spent_shapes = 0

    def __enter__(self) -> "PybulletSession":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Disconnect the client; idempotent."""
        if self._cid is not None:
            self._p.disconnect(physicsClientId=self._cid)
            self._cid = None
            self._object_shapes.clear()

    def _shape(self, **kwargs) -> int:
        try:
            sid = self._p.createCollisionShape(physicsClientId=self._cid, **kwargs)
        except self._p.error as exc:
            raise MeshRejectedError(ERR_MESH.format(engine="pybullet", what=str(exc))) from exc
        if sid < 0:
            raise MeshRejectedError(ERR_MESH.format(engine="pybullet", what="createCollisionShape returned -1"))
        return sid

    def _object_shape_ids(self, key: Hashable | None, parts: list[ConvexPart],
                          com: np.ndarray) -> list[int]:
        cached = self._object_shapes.get(key) if key is not None else None
        if cached is not None and np.array_equal(cached[1], com):
            return cached[0]
        ids = [self._shape(shapeType=self._p.GEOM_MESH,
                           vertices=(np.asarray(part.vertices, dtype=np.float64) - com).tolist())
               for part in parts]
        if key is not None:
            self._object_shapes[key] = (ids, com)
        return ids

    def _hand_shape_ids(self, verts: np.ndarray, faces: np.ndarray,
                        hand_labels: np.ndarray | None) -> list[int]:
        if self.config.hand_geometry == "concave":
            faces = surface_faces(verts, faces)
            if not len(faces):
                raise MeshRejectedError(ERR_MESH.format(engine="pybullet", what=ERR_NO_SURFACE))
            return [self._shape(shapeType=self._p.GEOM_MESH, vertices=verts.tolist(),
                                indices=faces.reshape(-1).tolist(),
                                flags=self._p.GEOM_FORCE_CONCAVE_TRIMESH)]
        parts = hand_convex_parts(verts, faces, labels=hand_labels)
        if not parts:
            raise MeshRejectedError(ERR_MESH.format(engine="pybullet", what="hand has no solid convex part"))
        return [self._shape(shapeType=self._p.GEOM_MESH, vertices=part.vertices.tolist()) for part in parts]

    def _create_object(self, shape_ids: list[int], com_cam: np.ndarray, quat: list[float],
                       inertia: np.ndarray) -> int:
        # One rigid multibody: the first part is the base, the others fixed links. Every link frame and
        # inertial frame sits at the centre of mass, so the body's COM is the base position exactly;
        # each link gets 1/n of ``inertia`` so the total is the one MuJoCo is given.
        p, n = self._p, len(shape_ids)
        share = self.config.object_mass / n
        m = n - 1
        body = p.createMultiBody(
            baseMass=share, baseCollisionShapeIndex=shape_ids[0], basePosition=com_cam.tolist(),
            baseOrientation=quat, linkMasses=[share] * m, linkCollisionShapeIndices=shape_ids[1:],
            linkVisualShapeIndices=[-1] * m, linkPositions=[[0, 0, 0]] * m,
            linkOrientations=[[0, 0, 0, 1]] * m, linkInertialFramePositions=[[0, 0, 0]] * m,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * m, linkParentIndices=[0] * m,
            linkJointTypes=[p.JOINT_FIXED] * m, linkJointAxis=[[0, 0, 1]] * m, physicsClientId=self._cid)
        for link in range(-1, m):
            p.changeDynamics(body, link, lateralFriction=self.config.object_friction,
                             restitution=self.config.object_restitution,
                             localInertiaDiagonal=(inertia / n).tolist(), physicsClientId=self._cid)
        return body

    def _create_hand(self, shape_ids: list[int]) -> list[int]:
        bodies = []
        for sid in shape_ids:
            body = self._p.createMultiBody(baseMass=0, baseCollisionShapeIndex=sid, physicsClientId=self._cid)
            self._p.changeDynamics(body, -1, lateralFriction=self.config.hand_friction,
                                   restitution=self.config.hand_restitution, physicsClientId=self._cid)
            bodies.append(body)
        return bodies

    def simulate(self, hand_verts: np.ndarray, hand_faces: np.ndarray, object_parts: list[ConvexPart],
                 object_pose: np.ndarray, *, object_key: Hashable | None = None,
                 object_com: np.ndarray | None = None, hand_labels: np.ndarray | None = None) -> SimResult:
        """Simulate one sample; see ``simulate_pybullet`` for the arguments.

        object_key: any hashable naming the object (its id); its collision shapes are built once per
        session and reused. Pass None to build them afresh.
        """
        if self._cid is None:
            raise RuntimeError("PybulletSession is closed")
        start = time.perf_counter()
        if self._spent_shapes >= RESET_AFTER_SHAPES:
            self._reset_world()
        verts, faces, pose = check_sim_inputs(hand_verts, hand_faces, object_parts, object_pose)
        com = object_com_model(object_parts, object_com)
        com_start = pose[:3, :3] @ com + pose[:3, 3]
        hand_shapes = self._hand_shape_ids(verts, faces, hand_labels)
        bodies = self._create_hand(hand_shapes)
        object_shapes: list[int] = []
        try:
            object_shapes = self._object_shape_ids(object_key, object_parts, com)
            inertia = box_inertia_diag(object_parts, com, self.config.object_mass)
            obj = self._create_object(object_shapes, com_start, _quat_xyzw(pose[:3, :3]), inertia)
            bodies.append(obj)
            for _ in range(self.config.n_steps):
                self._p.stepSimulation(physicsClientId=self._cid)
            pos, quat = self._p.getBasePositionAndOrientation(obj, physicsClientId=self._cid)
        finally:
            for body in bodies:
                self._p.removeBody(body, physicsClientId=self._cid)
            self._spent_shapes += len(hand_shapes) + (len(object_shapes) if object_key is None else 0)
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
