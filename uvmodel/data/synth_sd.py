"""The SD rejection rule of grasp synthesis, frozen: the pybullet scene that made the committed demo split.

graspeval's ``obman`` protocol may change how it builds the simulated body (it did on 2026-12-15, commit
04d514b, to follow obman_train); a dataset must not. Grasp synthesis therefore keeps its own copy of the scene
that graspeval's ``PybulletSession`` built when assets/demo was made (commit aa5ff49, 2026-12-12), with every
parameter written out here rather than taken from graspeval's ``SimConfig`` defaults. Its SD is graspeval's
protocol in its parameters (time step, steps, solver iterations, gravity, mass, friction, restitution) but
not in its body construction, so it is a rejection rule, not a number to compare with published SD.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Hashable
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from graspeval.physics.config import ERR_LAUNCHED, ERR_NON_FINITE, LaunchedAwayError, NonFiniteStateError
from graspeval.physics.pybullet_sd import create_collision_shape

__all__ = ["SYNTH_SD_RULE", "SynthSDRule", "SynthSDSession"]


@dataclass(frozen=True)
class SynthSDRule:
    """Every parameter of the frozen scene; units in the comments. Gravity is along the camera frame's +y."""

    time_step: float = 1.0 / 240.0  # seconds per step
    n_steps: int = 35  # steps simulated
    solver_iterations: int = 150  # pybullet numSolverIterations
    gravity: float = 9.8  # m/s^2 along +y
    object_mass: float = 1.0  # kg
    hand_friction: float = 3.0  # lateral friction coefficient
    hand_restitution: float = 0.0
    object_friction: float = 3.0  # lateral friction coefficient
    object_restitution: float = 0.5
    launch_bound_m: float = 1.0  # metres: a larger displacement is a solver blow-up (SD NaN: rejected)
    reset_after_shapes: int = 256  # the world (and its cached object shapes) is reset after this many hand shapes
    source: str = "graspeval.physics.pybullet_sd.PybulletSession at commit aa5ff49 (2026-12-12)"

    @property
    def body(self) -> str:
        """How the scene is built, in words (the dataset card's line)."""
        return ("pybullet DIRECT, deterministicOverlappingPairs on; the open hand a static concave triangle mesh given "
                "by its vertices; the object one multibody (first convex part the base, the others fixed links, all "
                "frames at the centre of mass = mean of the mesh vertices), oriented by the object pose, each link "
                "1/n of the mass and of the sum of the parts' AABB-box inertias in model axes; each object's shapes "
                "built once per session, bodies removed after each grasp")

    def to_dict(self) -> dict:
        """JSON-ready dict with stable key names."""
        return {**dataclasses.asdict(self), "body": self.body}


SYNTH_SD_RULE = SynthSDRule()


def _box_inertia_diag(parts: list, com: np.ndarray, mass: float) -> np.ndarray:
    """(3,) kg m^2 about ``com``, model axes: each part's AABB box with mass / n (no parallel-axis term), summed."""
    total = np.zeros(3)
    share = mass / len(parts)
    for part in parts:
        sq = np.ptp(np.asarray(part.vertices, dtype=np.float64) - com, axis=0) ** 2
        total += share / 12.0 * np.array([sq[1] + sq[2], sq[0] + sq[2], sq[0] + sq[1]])
    return total


class SynthSDSession:
    """One pybullet DIRECT client for the SD of many grasps, built as ``SynthSDRule.body`` says.

    Use as a context manager (or call ``close``). The world is reset on start and after every
    ``reset_after_shapes`` hand shapes (pybullet does not free a shape once a body has used it), which is part
    of the frozen rule: a session's results depend on the order of its grasps exactly as they did.
    """

    def __init__(self, rule: SynthSDRule = SYNTH_SD_RULE):
        import pybullet  # lazy: a session is the only user (and pybullet prints its banner on import)

        self.rule = rule
        self._p = pybullet
        self._cid = pybullet.connect(pybullet.DIRECT)
        if self._cid < 0:
            raise RuntimeError("pybullet.connect(DIRECT) failed")
        self._object_shapes: dict[Hashable, tuple[list[int], np.ndarray]] = {}
        self._spent_shapes = 0
        self._reset_world()

    def _reset_world(self) -> None:
        p, r = self._p, self.rule
        p.resetSimulation(physicsClientId=self._cid)
        p.setPhysicsEngineParameter(fixedTimeStep=r.time_step, numSolverIterations=r.solver_iterations,
                                    deterministicOverlappingPairs=1, physicsClientId=self._cid)
        p.setGravity(0.0, r.gravity, 0.0, physicsClientId=self._cid)
        self._object_shapes.clear()
        self._spent_shapes = 0

    def __enter__(self) -> "SynthSDSession":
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
        return create_collision_shape(self._p, self._cid, **kwargs)

    def _object_shape_ids(self, key: Hashable, parts: list, com: np.ndarray) -> list[int]:
        cached = self._object_shapes.get(key)
        if cached is not None and np.array_equal(cached[1], com):
            return cached[0]
        ids = [self._shape(shapeType=self._p.GEOM_MESH,
                           vertices=(np.asarray(part.vertices, dtype=np.float64) - com).tolist()) for part in parts]
        self._object_shapes[key] = (ids, com)
        return ids

    def _create_object(self, shape_ids: list[int], com_cam: np.ndarray, quat: list[float],
                       inertia: np.ndarray) -> int:
        p, r, n = self._p, self.rule, len(shape_ids)
        share, m = r.object_mass / n, n - 1
        body = p.createMultiBody(
            baseMass=share, baseCollisionShapeIndex=shape_ids[0], basePosition=com_cam.tolist(),
            baseOrientation=quat, linkMasses=[share] * m, linkCollisionShapeIndices=shape_ids[1:],
            linkVisualShapeIndices=[-1] * m, linkPositions=[[0, 0, 0]] * m,
            linkOrientations=[[0, 0, 0, 1]] * m, linkInertialFramePositions=[[0, 0, 0]] * m,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * m, linkParentIndices=[0] * m,
            linkJointTypes=[p.JOINT_FIXED] * m, linkJointAxis=[[0, 0, 1]] * m, physicsClientId=self._cid)
        for link in range(-1, m):
            p.changeDynamics(body, link, lateralFriction=r.object_friction, restitution=r.object_restitution,
                             localInertiaDiagonal=(inertia / n).tolist(), physicsClientId=self._cid)
        return body

    def sd(self, hand_verts: np.ndarray, hand_faces: np.ndarray, object_parts: list, object_pose: np.ndarray,
           object_key: Hashable, object_com: np.ndarray) -> float:
        """SD in metres of one grasp.

        hand_verts: (V, 3) float, metres, camera frame. hand_faces: (F, 3) int. object_parts: the object's convex
        parts (``ConvexPart``), model frame. object_pose: (4, 4) model -> camera, rigid. object_key: names the
        object (its shapes are built once per session). object_com: (3,) metres, model frame.
        Raises graspeval's ``NonFiniteStateError``, ``LaunchedAwayError`` or ``MeshRejectedError``.
        """
        if self._cid is None:
            raise RuntimeError("SynthSDSession is closed")
        p, r = self._p, self.rule
        if self._spent_shapes >= r.reset_after_shapes:
            self._reset_world()
        verts = np.asarray(hand_verts, dtype=np.float64)
        faces = np.asarray(hand_faces).astype(np.int32)
        pose = np.asarray(object_pose, dtype=np.float64)
        com = np.asarray(object_com, dtype=np.float64)
        if not (np.isfinite(verts).all() and np.isfinite(pose).all()):
            raise NonFiniteStateError(ERR_NON_FINITE.format(what="hand_verts or object_pose holds NaN or Inf"))
        com_start = pose[:3, :3] @ com + pose[:3, 3]
        hand = self._shape(shapeType=p.GEOM_MESH, vertices=verts.tolist(), indices=faces.reshape(-1).tolist(),
                           flags=p.GEOM_FORCE_CONCAVE_TRIMESH)
        bodies = [p.createMultiBody(baseMass=0, baseCollisionShapeIndex=hand, physicsClientId=self._cid)]
        p.changeDynamics(bodies[0], -1, lateralFriction=r.hand_friction, restitution=r.hand_restitution,
                         physicsClientId=self._cid)
        try:
            shapes = self._object_shape_ids(object_key, object_parts, com)
            quat = [float(x) for x in Rotation.from_matrix(pose[:3, :3]).as_quat()]
            bodies.append(self._create_object(shapes, com_start, quat,
                                              _box_inertia_diag(object_parts, com, r.object_mass)))
            for _ in range(r.n_steps):
                p.stepSimulation(physicsClientId=self._cid)
            pos, orn = p.getBasePositionAndOrientation(bodies[-1], physicsClientId=self._cid)
        finally:
            for body in bodies:
                p.removeBody(body, physicsClientId=self._cid)
            self._spent_shapes += 1
        if not (np.isfinite(pos).all() and np.isfinite(orn).all()):
            raise NonFiniteStateError(ERR_NON_FINITE.format(what="pybullet object state after stepping"))
        sd = float(np.linalg.norm(np.asarray(pos) - com_start))
        if sd > r.launch_bound_m:
            raise LaunchedAwayError(ERR_LAUNCHED.format(dist=sd, steps=r.n_steps, bound=r.launch_bound_m))
        return sd
