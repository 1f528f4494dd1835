"""Simulation options, results and typed errors shared by the pybullet and MuJoCo SD simulations."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from graspeval.physics.mujoco_config import MujocoConfig

__all__ = [
    "SimConfig",
    "SimResult",
    "SimulationError",
    "NonFiniteStateError",
    "LaunchedAwayError",
    "MeshRejectedError",
    "SimulationInputError",
    "EngineUnavailableError",
    "ERR_NON_FINITE",
    "ERR_LAUNCHED",
    "ERR_MESH",
    "HAND_GEOMETRIES",
    "free_fall_distance",
    "check_sim_inputs",
    "object_com_model",
    "object_body_parts",
    "compound_inertia_diag",
    "BULLET_COMPOUND_AABB_MARGIN",
    "make_result",
]

HAND_GEOMETRIES = ("concave", "convex")

ERR_NON_FINITE = "non-finite state: {what}"
ERR_LAUNCHED = "object launched away: displaced {dist:.3f} m in {steps} steps (bound {bound:.3f} m)"
ERR_MESH = "mesh rejected by {engine}: {what}"


class SimulationError(RuntimeError):
    """A simulation that cannot give a meaningful displacement; the message says why."""


class NonFiniteStateError(SimulationError):
    """An input or the simulated state holds NaN or Inf."""


class LaunchedAwayError(SimulationError):
    """The object moved farther than physically possible in the simulated time (solver blow-up)."""


class MeshRejectedError(SimulationError):
    """The engine refused a collision mesh (degenerate, empty, or malformed)."""


class SimulationInputError(SimulationError, ValueError):
    """A sample's scene cannot be simulated as given (wrong shapes, a non-rigid pose); also a ValueError."""


class EngineUnavailableError(SimulationError):
    """The physics engine could not be started (pybullet.connect failed)."""


@dataclass(frozen=True)
class SimConfig:
    """Options of the SD simulation; defaults are the ``obman`` protocol of PROTOCOLS.md."""

    time_step: float = 1.0 / 240.0  # seconds per step
    n_steps: int = 35  # steps simulated (0.146 s at the default time step)
    solver_iterations: int = 150  # pybullet numSolverIterations
    gravity: float = 9.8  # m/s^2
    gravity_axis: tuple[float, float, float] = (0.0, 1.0, 0.0)  # unit direction, camera frame (+y: image down)
    object_mass: float = 1.0  # kg, whatever the object's size
    hand_friction: float = 3.0  # lateral friction coefficient, dimensionless
    hand_restitution: float = 0.0  # dimensionless (pybullet only)
    object_friction: float = 3.0  # lateral friction coefficient, dimensionless
    object_restitution: float = 0.5  # dimensionless (pybullet only; MuJoCo has no restitution model)
    hand_geometry: str = "concave"  # "concave": one triangle mesh (protocol); "convex": one hull per hand part
    launch_bound: float = 1.0  # metres: a larger displacement in n_steps means the solver blew up
    mujoco: MujocoConfig = MujocoConfig()  # the cross-check's contact model, calibrated (physics/mujoco_config.py)

    def __post_init__(self) -> None:
        if self.hand_geometry not in HAND_GEOMETRIES:
            raise ValueError(f"hand_geometry: expected one of {HAND_GEOMETRIES}, got {self.hand_geometry!r}")
        axis = np.asarray(self.gravity_axis, dtype=float)
        if axis.shape != (3,) or not np.isfinite(axis).all() or np.linalg.norm(axis) == 0:
            raise ValueError(f"gravity_axis: expected a non-zero finite 3-vector, got {self.gravity_axis!r}")
        if self.n_steps < 1 or self.time_step <= 0:
            raise ValueError(f"n_steps >= 1 and time_step > 0 expected, got {self.n_steps}, {self.time_step}")

    @property
    def gravity_vector(self) -> np.ndarray:
        """(3,) float64, m/s^2, camera frame."""
        axis = np.asarray(self.gravity_axis, dtype=float)
        return self.gravity * axis / np.linalg.norm(axis)

    def to_dict(self) -> dict:
        """The options as a JSON-ready dict with stable key names."""
        return {**dataclasses.asdict(self), "mujoco": self.mujoco.to_dict()}


@dataclass(frozen=True)
class SimResult:
    """Outcome of one simulated sample.

    sd_m: displacement of the object's centre of mass, metres.
    com_start, com_end: (3,) centre of mass, metres, camera frame.
    orientation_end: (4,) final orientation quaternion (x, y, z, w), camera frame; the body starts with identity
    orientation in both engines (its parts posed in camera axes), so it is the rotation since the start.
    """

    engine: str
    sd_m: float
    com_start: tuple[float, float, float]
    com_end: tuple[float, float, float]
    orientation_end: tuple[float, float, float, float]
    n_steps: int
    wall_time_s: float
    hand_geometry: str

    def to_dict(self) -> dict:
        """JSON-ready dict with stable key names (floats and lists only)."""
        out = dataclasses.asdict(self)
        for key in ("com_start", "com_end", "orientation_end"):
            out[key] = [float(x) for x in out[key]]
        return out

    @classmethod
    def from_dict(cls, data: dict) -> "SimResult":
        """Inverse of ``to_dict``."""
        fields = {f.name for f in dataclasses.fields(cls)}
        kw = {k: data[k] for k in fields}
        for key in ("com_start", "com_end", "orientation_end"):
            kw[key] = tuple(float(x) for x in kw[key])
        return cls(**kw)


def free_fall_distance(config: SimConfig, damping_k1: float = 0.0, damping_k2: float = 0.0) -> float:
    """Distance in metres an unsupported body falls in ``config.n_steps`` semi-implicit Euler steps.

    Each step: v += dt * (g - k1 v - k2 |v| v); x += v dt. Bullet's multibodies damp this way with
    k1 = k2 = their linearDamping (0.04 by default); MuJoCo has no damping (k1 = k2 = 0), which gives
    g dt^2 n (n + 1) / 2.
    """
    g, dt = config.gravity, config.time_step
    v = x = 0.0
    for _ in range(config.n_steps):
        v += dt * (g - damping_k1 * v - damping_k2 * abs(v) * v)
        x += v * dt
    return x


def check_sim_inputs(hand_verts: np.ndarray, hand_faces: np.ndarray, object_parts: list,
                     object_pose: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validate one sample's inputs; returns float64 verts (V, 3), int32 faces (F, 3), float64 pose (4, 4).

    Raises SimulationInputError (a ValueError) for wrong shapes or a non-rigid pose, NonFiniteStateError for NaN/Inf input.
    """
    v = np.asarray(hand_verts, dtype=np.float64)
    f = np.asarray(hand_faces)
    pose = np.asarray(object_pose, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] < 4:
        raise SimulationInputError(f"hand_verts: expected (V>=4, 3) float, metres, got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or not np.issubdtype(f.dtype, np.integer):
        raise SimulationInputError(f"hand_faces: expected (F, 3) int, got {f.shape} {f.dtype}")
    if f.size and (f.min() < 0 or f.max() >= v.shape[0]):
        raise SimulationInputError(f"hand_faces: expected indices in [0, {v.shape[0]}), got [{f.min()}, {f.max()}]")
    if pose.shape != (4, 4):
        raise SimulationInputError(f"object_pose: expected (4, 4) float, got {pose.shape}")
    if not object_parts:
        raise SimulationInputError("object_parts: expected at least one ConvexPart, got none")
    if not np.isfinite(v).all():
        raise NonFiniteStateError(ERR_NON_FINITE.format(what="hand_verts holds NaN or Inf"))
    if not np.isfinite(pose).all():
        raise NonFiniteStateError(ERR_NON_FINITE.format(what="object_pose holds NaN or Inf"))
    rot = pose[:3, :3]
    if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-4) or np.linalg.det(rot) < 0:
        raise SimulationInputError("object_pose: expected a rigid transform (orthonormal rotation, det +1)")
    return v, f.astype(np.int32), pose


def object_com_model(object_parts: list, object_com: np.ndarray | None) -> np.ndarray:
    """(3,) float64 centre of mass in the object model frame, metres.

    ``object_com`` when given (the protocol: the mean of the object mesh's vertices), else the mean of
    all convex-part vertices.
    """
    if object_com is not None:
        com = np.asarray(object_com, dtype=np.float64)
        if com.shape != (3,) or not np.isfinite(com).all():
            raise SimulationInputError(f"object_com: expected (3,) finite float, metres, got {com.shape}")
        return com
    return np.concatenate([np.asarray(p.vertices, dtype=np.float64) for p in object_parts]).mean(axis=0)


BULLET_COMPOUND_AABB_MARGIN = 0.002  # metres per side: pybullet's convex-hull margin plus the compound's, measured


def compound_inertia_diag(vertices: np.ndarray, mass: float,
                          margin: float = BULLET_COMPOUND_AABB_MARGIN) -> np.ndarray:
    """(3,) inertia diagonal in kg m^2, body axes: Bullet's default for a compound of convex hulls.

    btCompoundShape::calculateLocalInertia takes the box of the whole compound's AABB (every part's vertices
    together, ``vertices`` (N, 3) metres in the body's axes), each side grown by ``margin``; no parallel-axis
    term. The ``obman`` protocol's pybullet body gets this from Bullet itself (identity orientation: camera
    axes); MuJoCo's cross-check body is given it (``object_body_parts``), so both simulate the same rigid body.
    """
    ext = np.ptp(np.asarray(vertices, dtype=np.float64), axis=0) + 2.0 * margin
    sq = ext ** 2
    return mass / 12.0 * np.array([sq[1] + sq[2], sq[0] + sq[2], sq[0] + sq[1]])


def object_body_parts(object_parts: list, com: np.ndarray,
                      rot: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """The object body's parts as the ``obman`` protocol's pybullet body holds them: [(verts (P, 3) float64,
    metres, body axes = camera axes, origin at the centre of mass; faces (T, 3) int)].

    Each part's vertices minus ``com`` (3,) (model frame, metres), rotated by ``rot`` (3, 3) (the object pose's
    rotation, model -> camera) and rounded as pybullet reads them back from the ``%f`` OBJ it is given
    (``objfile.read_back_f``). The body sits at the camera-frame centre of mass with identity orientation;
    its inertia is ``compound_inertia_diag`` of all these vertices together.
    """
    from graspeval.physics.objfile import read_back_f

    com = np.asarray(com, dtype=np.float64)
    rot = np.asarray(rot, dtype=np.float64)
    return [(read_back_f((np.asarray(p.vertices, dtype=np.float64) - com) @ rot.T), np.asarray(p.faces))
            for p in object_parts]


def make_result(engine: str, config: SimConfig, com_start: np.ndarray, com_end: np.ndarray,
                quat_xyzw: np.ndarray, wall: float) -> SimResult:
    """Check the final state and build the result; raises NonFiniteStateError or LaunchedAwayError.

    com_start, com_end: (3,) metres, camera frame. quat_xyzw: (4,) final orientation. wall: seconds.
    """
    if not (np.isfinite(com_end).all() and np.isfinite(quat_xyzw).all()):
        raise NonFiniteStateError(ERR_NON_FINITE.format(what=f"{engine} object state after stepping"))
    sd = float(np.linalg.norm(com_end - com_start))
    if sd > config.launch_bound:
        raise LaunchedAwayError(ERR_LAUNCHED.format(dist=sd, steps=config.n_steps, bound=config.launch_bound))
    return SimResult(engine=engine, sd_m=sd, com_start=tuple(float(x) for x in com_start),
                     com_end=tuple(float(x) for x in com_end),
                     orientation_end=tuple(float(x) for x in quat_xyzw), n_steps=config.n_steps,
                     wall_time_s=float(wall), hand_geometry=config.hand_geometry)
