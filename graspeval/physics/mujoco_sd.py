"""Simulation Displacement in MuJoCo, the cross-check engine: the same scene with a convex-part hand."""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from graspeval.physics.config import (
    ERR_MESH,
    ERR_NON_FINITE,
    MeshRejectedError,
    NonFiniteStateError,
    SimConfig,
    SimResult,
    check_sim_inputs,
    compound_inertia_diag,
    make_result,
    object_body_parts,
    object_com_model,
)
from graspeval.geometry.decompose import ConvexPart
from graspeval.physics.hand_parts import hand_convex_parts

__all__ = ["build_mjcf", "build_spec", "compile_scene", "configure_model", "simulate_mujoco", "step_model"]

_TORSIONAL_FRICTION = 0.005  # MuJoCo defaults for the second and third friction coefficients
_ROLLING_FRICTION = 0.0001


def _floats(values) -> str:
    return " ".join(repr(float(x)) for x in np.asarray(values, dtype=np.float64).reshape(-1))


def _geom(mesh: str, friction: float, config: SimConfig) -> str:
    mj = config.mujoco
    return (f'<geom type="mesh" mesh="{mesh}" friction="{friction!r} {_TORSIONAL_FRICTION} {_ROLLING_FRICTION}" '
            f'margin="{mj.margin_m!r}" solref="{_floats(mj.solref)}" solimp="{_floats(mj.solimp)}"/>')


def _frictions(config: SimConfig) -> tuple[float, float]:
    """(hand, object) sliding friction of the MuJoCo geoms: ``config.mujoco.friction`` on both sides when set."""
    mj = config.mujoco
    if mj.friction is None:
        return config.hand_friction, config.object_friction
    return mj.friction, mj.friction


def _cone(name: str):
    """MuJoCo's enum of a ``MujocoConfig.cone`` (validated there)."""
    import mujoco

    return {"pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL, "elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC}[name]


def build_mjcf(hand_parts: list[ConvexPart], object_parts: list[ConvexPart], object_com: np.ndarray,
               object_pose: np.ndarray, config: SimConfig = SimConfig()) -> str:
    """MJCF of one sample: static hand hulls in the world, the object a free body at its COM.

    hand_parts: convex parts, metres, camera frame. object_parts: model frame. object_com: (3,) model
    frame. object_pose: (4, 4) model -> camera. Mesh vertices are inline, no files are written.
    The object body is the pybullet protocol's (``config.object_body_parts``): its parts in camera axes,
    identity orientation at the camera-frame COM, Bullet's compound inertia (``compound_inertia_diag``).
    Contact parameters and the MuJoCo time step (``time_step / substeps``) come from ``config.mujoco``.
    """
    mj = config.mujoco
    rot = object_pose[:3, :3]
    com_cam = rot @ object_com + object_pose[:3, 3]
    hand_friction, object_friction = _frictions(config)
    assets, hand_geoms, object_geoms = [], [], []
    for i, part in enumerate(hand_parts):
        assets.append(f'<mesh name="h{i}" vertex="{_floats(part.vertices)}"/>')
        hand_geoms.append(_geom(f"h{i}", hand_friction, config))
    body_parts = object_body_parts(object_parts, object_com, rot)
    for i, (verts, _) in enumerate(body_parts):
        assets.append(f'<mesh name="o{i}" vertex="{_floats(verts)}"/>')
        object_geoms.append(_geom(f"o{i}", object_friction, config))
    inertia = compound_inertia_diag(np.concatenate([v for v, _ in body_parts]), config.object_mass)
    return "\n".join([
        '<mujoco model="sd">',
        # one compile per sample in a worker process: MuJoCo's compiler threads cost CPU and give the same model
        '<compiler usethread="false"/>',
        f'<option timestep="{config.time_step / mj.substeps!r}" gravity="{_floats(config.gravity_vector)}" '
        f'integrator="Euler" cone="{mj.cone}" impratio="{mj.impratio!r}"/>',
        "<asset>", *assets, "</asset>",
        "<worldbody>", *hand_geoms,
        f'<body name="object" pos="{_floats(com_cam)}">',
        '<freejoint name="object"/>',
        f'<inertial pos="0 0 0" mass="{config.object_mass!r}" diaginertia="{_floats(inertia)}"/>',
        *object_geoms,
        "</body>", "</worldbody>", "</mujoco>",
    ])


_SOLIMP_TAIL = (0.5, 2.0)  # MuJoCo's defaults of solimp's last two numbers (the MJCF gives the first three)


def build_spec(hand_parts: list[ConvexPart], object_parts: list[ConvexPart], object_com: np.ndarray,
               object_pose: np.ndarray, config: SimConfig = SimConfig()):
    """The ``mujoco.MjSpec`` of the scene ``build_mjcf`` writes, built without text (arguments as ``build_mjcf``).

    Compiles to the same model as ``build_mjcf``'s MJCF, field for field (tests/graspeval/test_mujoco_sd.py),
    without formatting every vertex as text and parsing it back: about 5 ms of the cross-check per sample
    (reports/benchmarks.md, "graspeval evaluate: where the time goes"). ``build_mjcf`` stays the readable form.
    """
    import mujoco

    mj = config.mujoco
    rot = object_pose[:3, :3]
    com_cam = rot @ object_com + object_pose[:3, 3]
    hand_friction, object_friction = _frictions(config)
    spec = mujoco.MjSpec()
    spec.compiler.usethread = False
    spec.option.timestep = config.time_step / mj.substeps
    spec.option.gravity = np.asarray(config.gravity_vector, dtype=np.float64)
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
    spec.option.cone = _cone(mj.cone)
    spec.option.impratio = mj.impratio
    solimp = [*(float(x) for x in mj.solimp), *_SOLIMP_TAIL[len(mj.solimp) - 3:]]

    def add(parent, name: str, verts: np.ndarray, friction: float) -> None:
        mesh = spec.add_mesh()
        mesh.name = name
        mesh.uservert = np.asarray(verts, dtype=np.float64).reshape(-1)
        geom = parent.add_geom()
        geom.type = mujoco.mjtGeom.mjGEOM_MESH
        geom.meshname = name
        geom.friction = [friction, _TORSIONAL_FRICTION, _ROLLING_FRICTION]
        geom.margin = mj.margin_m
        geom.solref = [float(x) for x in mj.solref]
        geom.solimp = solimp

    for i, part in enumerate(hand_parts):
        add(spec.worldbody, f"h{i}", part.vertices, hand_friction)
    body_parts = object_body_parts(object_parts, object_com, rot)
    body = spec.worldbody.add_body()
    body.name = "object"
    body.pos = com_cam
    body.add_freejoint().name = "object"
    body.explicitinertial = True
    body.mass = config.object_mass
    body.ipos = [0.0, 0.0, 0.0]
    body.inertia = compound_inertia_diag(np.concatenate([v for v, _ in body_parts]), config.object_mass)
    for i, (verts, _) in enumerate(body_parts):
        add(body, f"o{i}", verts, object_friction)
    return spec


def configure_model(model, config: SimConfig = SimConfig()) -> None:
    """Set ``config``'s time step, gravity, friction and ``config.mujoco`` contact parameters on a compiled
    ``build_mjcf`` model, in place: the same model as compiling ``build_mjcf(..., config)``.

    A calibration compiles each scene once and re-parameterises it per candidate (geometry is untouched).
    """
    mj = config.mujoco
    model.opt.timestep = config.time_step / mj.substeps
    model.opt.gravity[:] = config.gravity_vector
    model.opt.cone = _cone(mj.cone)
    model.opt.impratio = mj.impratio
    hand = model.geom_bodyid == 0  # hand hulls are world geoms, the object's belong to its body
    model.geom_friction[:, 0] = np.where(hand, *_frictions(config))
    model.geom_margin[:] = mj.margin_m
    model.geom_solref[:] = mj.solref
    model.geom_solimp[:, :3] = mj.solimp


def step_model(model, config: SimConfig = SimConfig()) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step a compiled scene for the protocol's simulated time: (com_start, com_end, quat_xyzw), metres.

    Raises NonFiniteStateError on MuJoCo's bad-acceleration warning (after which it would silently reset).
    """
    import mujoco

    data = mujoco.MjData(model)
    com_start = data.qpos[:3].copy()
    for _ in range(config.n_steps * config.mujoco.substeps):
        mujoco.mj_step(model, data)
    bad = data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number
    if bad or not np.isfinite(data.qpos).all():
        raise NonFiniteStateError(ERR_NON_FINITE.format(what="mujoco reported a bad acceleration"))
    w, x, y, z = data.qpos[3:7]
    return com_start, data.qpos[:3].copy(), np.array([x, y, z, w])


def compile_scene(hand_verts: np.ndarray, hand_faces: np.ndarray, object_parts: list[ConvexPart],
                  object_pose: np.ndarray, config: SimConfig = SimConfig(), *, object_com: np.ndarray | None = None,
                  hand_labels: np.ndarray | None = None, hand_parts: list[ConvexPart] | None = None):
    """The compiled ``mujoco.MjModel`` of one sample (arguments as ``simulate_mujoco``); MeshRejectedError when
    MuJoCo refuses a mesh or the hand has no solid part."""
    verts, faces, pose = check_sim_inputs(hand_verts, hand_faces, object_parts, object_pose)
    com = object_com_model(object_parts, object_com)
    hand = hand_convex_parts(verts, faces, labels=hand_labels) if hand_parts is None else hand_parts
    if not hand:
        raise MeshRejectedError(ERR_MESH.format(engine="mujoco", what="hand has no solid convex part"))
    try:
        return build_spec(hand, object_parts, com, pose, config).compile()
    except ValueError as exc:
        raise MeshRejectedError(ERR_MESH.format(engine="mujoco", what=str(exc).strip())) from exc


def simulate_mujoco(hand_verts: np.ndarray, hand_faces: np.ndarray, object_parts: list[ConvexPart],
                    object_pose: np.ndarray, config: SimConfig = SimConfig(), *,
                    object_com: np.ndarray | None = None,
                    hand_labels: np.ndarray | None = None,
                    hand_parts: list[ConvexPart] | None = None) -> SimResult:
    """SD of one sample in MuJoCo; same arguments as ``simulate_pybullet``.

    hand_parts: the hand's convex parts if already made (``hand_convex_parts(hand_verts, hand_faces,
    labels=hand_labels)``, as the SD hook shares them with the convex-hand pybullet run); None: made here.

    The hand is always convex parts (``hand_labels`` or surface clusters); ``config.hand_geometry``
    does not apply and the result says "convex".
    Raises NonFiniteStateError (including MuJoCo's bad-acceleration warning, after which MuJoCo would
    silently reset the state), LaunchedAwayError, MeshRejectedError.

    MuJoCo collides the convex hull of every mesh geom, so the hand always enters as one hull per hand
    part (``hand_parts``); the object body is the pybullet protocol's (``build_mjcf``). Contacts are MuJoCo's soft
    constraints with the calibrated ``SimConfig.mujoco`` (``MujocoConfig``: elliptic cone, a contact margin standing
    in for Bullet's 1 mm hull margins; reports/benchmarks.md, "MuJoCo cross-check calibration", has the search and
    the agreement it reaches). MuJoCo has no restitution, and the protocol needs none: Bullet multiplies the two
    restitutions (0.5 x 0 = 0). Friction is per geom (sliding, torsional, rolling) and MuJoCo combines a pair by the
    maximum, where Bullet multiplies (3 x 3 = 9); ``MujocoConfig.friction`` sets both sides (the calibration chose
    9). The integrator is semi-implicit Euler, no damping,
    so free fall is exactly g dt^2 n (n + 1) / 2 with one substep.
    """
    start = time.perf_counter()
    model = compile_scene(hand_verts, hand_faces, object_parts, object_pose, config, object_com=object_com,
                          hand_labels=hand_labels, hand_parts=hand_parts)
    com_start, com_end, quat = step_model(model, config)
    conf = dataclasses.replace(config, hand_geometry="convex")
    return make_result("mujoco", conf, com_start, com_end, quat, time.perf_counter() - start)
