"""The per-sample job: PD, SIV, contact and (with ground truth) accuracy of one hand-object sample."""

from __future__ import annotations

import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from graspeval.assets.objects import ObjectLibrary
from graspeval.geometry.distance import surface_distance
from graspeval.metrics.contact import contact_iou, contact_vertices
from graspeval.metrics.penetration import ObjectGeometry, PenetrationConfig, hand_object_metrics, siv_exact
from graspeval.metrics.pose import fscores, mpvpe, point_errors
from graspeval.physics.simulator import SIMULATION_ERRORS
from graspeval.runner.grasp_jobs import GraspSpec, grasp_metrics

__all__ = [
    "DATA_ERRORS",
    "ERR_INTERNAL",
    "SIM_FIELDS",
    "JobResult",
    "SampleJob",
    "Simulator",
    "WorkerSpec",
    "run_job",
]

# Per-sample simulation fields; None while the simulation is off (the SD hook fills them).
SIM_FIELDS = ("sd_cm", "sd_mujoco_cm", "sd_convex_hand_cm", "sim_error")
FSCORE_THRESHOLDS_M = (0.005, 0.015)
# Per-sample fields of the replicated SD (--sd-replicates K > 0; graspeval.physics.jitter.sample_jitter)
REPLICATE_FIELDS = ("sd_single_cm", "sd_jitter_cm", "sd_jitter_std_cm", "sd_jitter_range_cm", "sd_verdict_flips",
                    "sd_stable_prob")

# A simulator takes (hand_verts (V, 3) metres camera frame, hand_faces (F, 3), object model,
# object_pose (4, 4)) and returns a mapping with some of sd_cm, sd_mujoco_cm, sd_convex_hand_cm.
# It raises one of ``SIMULATION_ERRORS`` (graspeval.physics.simulator) to report a simulation failure: the
# message goes to ``sim_error`` and the sample stays ok. It may also return ``sim_error`` itself (a partial
# failure: one engine failed, the others gave values). Any other exception is a bug: the sample is marked
# an internal error (``ERR_INTERNAL``) and the traceback goes to the run's errors.log.
Simulator = Callable[[np.ndarray, np.ndarray, Any, np.ndarray], Mapping[str, float | None]]


@dataclass(frozen=True)
class WorkerSpec:
    """What every worker process is initialised with once (picklable)."""

    hand_faces: np.ndarray = field(repr=False)  # (F, 3) int, the hand mesh as given (open)
    hand_faces_closed: np.ndarray = field(repr=False)  # (F2, 3) int, watertight hand for inside tests
    penetration: PenetrationConfig = PenetrationConfig()
    objects_dir: Path | None = None  # extra or overriding object folder
    simulator: Simulator | None = None  # top-level callable (picklable); None: simulation off
    geometry_metrics: bool = True  # False: simulation only (``graspeval sd``), no PD / SIV / contact / accuracy
    siv_exact: bool = False  # also the exact intersection volume by manifold3d booleans (siv_exact_m3)
    grasp: GraspSpec = GraspSpec()  # --q1, --contact-truth (runner/grasp_jobs.py); none by default
    stability: Simulator | None = None  # --stability six (physics/stability.py); None: off


@dataclass(frozen=True, eq=False)
class SampleJob:
    """One sample. Arrays float, metres, camera frame; ``gt_*`` None without ground truth.

    hand_verts: (V, 3), or None (joints only); hand_joints: (21, 3) or None (custom hand without joints);
    object_id None and object_pose None for a hand without object; object_pose: (4, 4) object model
    frame -> camera frame; contact: (V,) bool or None.
    """

    position: int
    sample_id: str
    object_id: str | None
    hand_verts: np.ndarray | None
    object_pose: np.ndarray | None
    hand_joints: np.ndarray | None = None
    contact: np.ndarray | None = None
    gt_verts: np.ndarray | None = None
    gt_joints: np.ndarray | None = None
    gt_object_pose: np.ndarray | None = None
    gt_contact: np.ndarray | None = None


# Errors a sample's own data can cause (a bad mesh file, an array of the wrong shape); any other exception
# escaping a job is a bug of graspeval or of a simulator hook and is reported as one.
DATA_ERRORS = (ValueError, KeyError, OSError) + SIMULATION_ERRORS
ERR_INTERNAL = "internal error (a bug, not a property of the sample; traceback in errors.log): "


@dataclass(frozen=True)
class JobResult:
    """A job's outcome; ``metrics`` holds JSON values in metres / m^3 (see ``run_job``)."""

    position: int
    sample_id: str
    status: str  # "ok" or "failed"
    metrics: Mapping[str, Any]
    error: str | None = None
    traceback: str | None = None  # the failure's traceback (the runner appends it to the run's errors.log)


_OBJECTS: dict[tuple[str | None, str], tuple[Any, ObjectGeometry]] = {}
_LIBRARIES: dict[str | None, Any] = {}


def _object(objects_dir: Path | None, object_id: str) -> tuple[Any, ObjectGeometry]:
    """The object model and its geometry, built once per object per process."""
    key = (None if objects_dir is None else str(objects_dir), object_id)
    if key not in _OBJECTS:
        if key[0] not in _LIBRARIES:
            _LIBRARIES[key[0]] = ObjectLibrary(objects_dir)
        model = _LIBRARIES[key[0]].get(object_id)
        _OBJECTS[key] = (model, ObjectGeometry(model.vertices, model.faces))
    return _OBJECTS[key]


def _to_model_frame(verts: np.ndarray, pose: np.ndarray) -> np.ndarray:
    pose = np.asarray(pose, dtype=np.float64)
    return (np.asarray(verts, dtype=np.float64) - pose[:3, 3]) @ pose[:3, :3]


def _gt_contact(job: SampleJob, geom: ObjectGeometry, config: PenetrationConfig) -> np.ndarray:
    """GT per-vertex contact: the file's, else from the GT hand's distances to the object at its GT pose."""
    if job.gt_contact is not None:
        return np.asarray(job.gt_contact, dtype=bool)
    verts = _to_model_frame(job.gt_verts, job.gt_object_pose)
    dist = surface_distance(verts, geom.surface, max_distance_m=config.contact_threshold_m).distance
    inside = geom.inside(verts) if config.contact_include_inside else None
    return contact_vertices(dist, inside, config.contact_threshold_m)


VERTEX_ACCURACY_KEYS = ("mpvpe_m", "pa_mpvpe_m", "rr_mpvpe_m", "f5", "f15", "f5_unaligned", "f15_unaligned")
JOINT_ACCURACY_KEYS = ("mpjpe_m", "rr_mpjpe_m", "pa_mpjpe_m", "st_mpjpe_m", "joint_errors_m", "rr_joint_errors_m",
                       "pa_joint_errors_m", "st_joint_errors_m")
GEOMETRY_KEYS = ("pd_m", "siv_m3", "in_contact", "min_distance_m", "n_inside", "n_contact_vertices", "contact_iou",
                 "siv_exact_m3")


def _vertex_accuracy(job: SampleJob) -> dict[str, Any]:
    """MPVPE (absolute, Procrustes) and F-scores, Procrustes-aligned (FreiHAND's headline) and unaligned."""
    pv, gv = job.hand_verts[None].astype(np.float64), job.gt_verts[None].astype(np.float64)
    out: dict[str, Any] = {"mpvpe_m": float(mpvpe(pv, gv)[0]), "pa_mpvpe_m": float(mpvpe(pv, gv, "procrustes")[0])}
    for suffix, alignment in (("", "procrustes"), ("_unaligned", "none")):
        for t, f in zip(FSCORE_THRESHOLDS_M, fscores(pv, gv, FSCORE_THRESHOLDS_M, alignment)[0]):
            out[f"f{round(t * 1000)}{suffix}"] = float(f)
    return out


def _joint_accuracy(job: SampleJob) -> dict[str, Any]:
    """MPJPE absolute, root-relative, Procrustes and HO3D's scale-translation, with per-joint errors (PCK AUCs)."""
    pj, gj = job.hand_joints[None].astype(np.float64), job.gt_joints[None].astype(np.float64)
    out: dict[str, Any] = {}
    for name, alignment in (("", "none"), ("rr_", "root"), ("pa_", "procrustes"), ("st_", "scale_translation")):
        errors = point_errors(pj, gj, alignment)[0]
        out[f"{name}mpjpe_m"] = float(errors.mean())
        out[f"{name}joint_errors_m"] = [float(e) for e in errors]
    return out


def _accuracy(job: SampleJob) -> dict[str, Any]:
    """Every accuracy metric the sample's arrays allow; None for the others (no vertices or no joints)."""
    has_verts = job.hand_verts is not None and job.gt_verts is not None
    has_joints = job.hand_joints is not None and job.gt_joints is not None
    out: dict[str, Any] = dict.fromkeys(VERTEX_ACCURACY_KEYS + JOINT_ACCURACY_KEYS)
    if has_verts:
        out |= _vertex_accuracy(job)
    if has_joints:
        out |= _joint_accuracy(job)
    if has_verts and has_joints:
        pv, gv = job.hand_verts[None].astype(np.float64), job.gt_verts[None].astype(np.float64)
        pj, gj = job.hand_joints[None].astype(np.float64), job.gt_joints[None].astype(np.float64)
        out["rr_mpvpe_m"] = float(mpvpe(pv, gv, "root", pj, gj)[0])
    return out


def _simulate(spec: WorkerSpec, job: SampleJob, model: Any) -> dict[str, Any]:
    out: dict[str, Any] = dict.fromkeys(SIM_FIELDS)
    if spec.simulator is None:
        return out
    try:
        values = spec.simulator(np.asarray(job.hand_verts, np.float64), spec.hand_faces, model,
                                np.asarray(job.object_pose, np.float64))
    except SIMULATION_ERRORS as err:  # a simulation failure is recorded, never fatal; anything else is a bug
        out["sim_error"] = f"{type(err).__name__}: {err}"
        return out
    for key in SIM_FIELDS[:-1]:
        value = values.get(key)
        out[key] = None if value is None else float(value)
    out["sim_error"] = values.get("sim_error")
    out |= {k: v for k, v in values.items() if k in REPLICATE_FIELDS}  # --sd-replicates K
    return out


def _stability(spec: WorkerSpec, job: SampleJob, model: Any) -> dict[str, Any]:
    """The six-direction test's fields (--stability six); nothing when it is off, so other runs keep their keys."""
    if spec.stability is None:
        return {}
    try:
        return dict(spec.stability(np.asarray(job.hand_verts, np.float64), spec.hand_faces, model,
                                   np.asarray(job.object_pose, np.float64)))
    except SIMULATION_ERRORS as err:  # recorded, never fatal, as the SD's
        return {"stable6_error": f"{type(err).__name__}: {err}"}


def _metrics(spec: WorkerSpec, job: SampleJob) -> dict[str, Any]:
    if job.object_id is None or job.hand_verts is None:  # hand-only or joints-only: accuracy alone
        return dict.fromkeys(GEOMETRY_KEYS + SIM_FIELDS) | (_accuracy(job) if _has_gt(job) else {})
    model, geom = _object(spec.objects_dir, job.object_id)
    if not spec.geometry_metrics:
        return _simulate(spec, job, model) | _stability(spec, job, model)
    hom = hand_object_metrics(job.hand_verts, spec.hand_faces_closed, geom, spec.penetration, job.object_pose,
                             spec.hand_faces)
    out: dict[str, Any] = dict(hom.scalars())
    out["n_contact_vertices"] = int(hom.contact_vertices.sum())
    iou = None
    if job.gt_verts is not None and job.gt_object_pose is not None:
        pred_contact = hom.contact_vertices if job.contact is None else np.asarray(job.contact, dtype=bool)
        iou = float(contact_iou(pred_contact, _gt_contact(job, geom, spec.penetration)))
    if _has_gt(job):
        out |= _accuracy(job)
    out["contact_iou"] = iou
    out["siv_exact_m3"] = _siv_exact(spec, job, model) if spec.siv_exact else None
    if spec.grasp.extras:
        out |= grasp_metrics(spec.grasp, job, geom, spec.hand_faces)
    return out | _simulate(spec, job, model) | _stability(spec, job, model)


def _has_gt(job: SampleJob) -> bool:
    return job.gt_verts is not None or job.gt_joints is not None


def _siv_exact(spec: WorkerSpec, job: SampleJob, model: Any) -> float | None:
    """Exact hand-object intersection volume (m^3), or None when the object mesh is not watertight."""
    if not model.watertight:
        return None
    hand = _to_model_frame(job.hand_verts, job.object_pose)
    return float(siv_exact(hand, spec.hand_faces_closed, model.vertices, model.faces))


def run_job(spec: WorkerSpec, job: SampleJob) -> JobResult:
    """Evaluate one sample; any error becomes a ``failed`` result with its reason, never an exception.

    ``metrics`` keys: pd_m, siv_m3, in_contact, min_distance_m, n_inside, n_contact_vertices,
    contact_iou (None without GT), siv_exact_m3 (None unless asked for or with an open object); with GT: mpjpe_m, rr_mpjpe_m, pa_mpjpe_m,
    st_mpjpe_m (HO3D's scale-translation), mpvpe_m, rr_mpvpe_m, pa_mpvpe_m (metres; joint ones None without
    joints, vertex ones None without vertices), f5, f15 (Procrustes-aligned, FreiHAND), f5_unaligned,
    f15_unaligned, joint_errors_m / rr_ / pa_ / st_joint_errors_m (21 floats each, for the PCK AUCs); and
    ``SIM_FIELDS`` (None when simulation is off). A sample without object or vertices (hand-only or
    joints-only) has only the accuracy keys set, the geometry ones None.

    A sample whose own data fails (``DATA_ERRORS``) is ``failed`` with the reason; any other exception is
    a bug, recorded as ``failed`` with ``ERR_INTERNAL`` before the reason. Both carry the traceback.
    """
    try:
        return JobResult(job.position, job.sample_id, "ok", _metrics(spec, job))
    except Exception as err:  # one bad sample never stops the run
        last = traceback.extract_tb(err.__traceback__)[-1]
        where = f" (at {Path(last.filename).name}:{last.lineno})"
        kind = "" if isinstance(err, DATA_ERRORS) else ERR_INTERNAL
        return JobResult(job.position, job.sample_id, "failed", {}, f"{kind}{type(err).__name__}: {err}{where}",
                         traceback.format_exc())
