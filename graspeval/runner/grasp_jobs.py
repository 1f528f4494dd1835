"""The per-sample part of the grasp metrics asked for with --q1 and --contact-truth (graspeval.metrics)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from graspeval.geometry.distance import surface_distance
from graspeval.metrics.contact import contact_vertices
from graspeval.metrics.contact_truth import CDEV_THRESHOLD_M, CONTACT_PRF_THRESHOLDS_M, contact_deviation, contact_prf
from graspeval.metrics.grasp_quality import FRICTION_EDGES, FRICTION_MU, Q1_CONTACT_M, graspit_measure, q1_grasp
from graspeval.metrics.penetration import ObjectGeometry
from graspeval.physics.hand_parts import labels_from_surface_clusters

__all__ = ["CONTACT_TRUTH_KEYS", "GRASP_EXTRAS", "Q1_KEYS", "GraspSpec", "grasp_metrics"]

GRASP_EXTRAS = ("q1", "contact_truth")
Q1_KEYS = ("q1", "q1_contacts", "q1_graspit")
CONTACT_TRUTH_KEYS = ("contact_precision", "contact_recall", "contact_f1", "contact_precision_2mm",
                      "contact_recall_2mm", "contact_f1_2mm", "contact_dev_m")


@dataclass(frozen=True)
class GraspSpec:
    """What the grasp metrics need beyond the sample (picklable, built once per run).

    extras: a subset of ``GRASP_EXTRAS``. hand_labels: (V,) int hand part per vertex (Q1's grouping; None:
    each sample's surface clusters, for a custom hand).
    finger_groups: vertex ids of index, middle, ring, little, thumb (the graspit measure), or () for a
    hand without fingers known (custom). include_inside: the run's contact rule counts inside vertices.
    """

    extras: tuple[str, ...] = ()
    hand_labels: np.ndarray | None = field(default=None, repr=False)
    finger_groups: tuple[np.ndarray, ...] = field(default=(), repr=False)
    include_inside: bool = False
    mu: float = FRICTION_MU
    n_edges: int = FRICTION_EDGES

    def __post_init__(self) -> None:
        bad = [e for e in self.extras if e not in GRASP_EXTRAS]
        if bad:
            raise ValueError(f"grasp metrics: expected a subset of {GRASP_EXTRAS}, got {self.extras!r}")


def _model_frame(verts: np.ndarray, pose: np.ndarray) -> np.ndarray:
    pose = np.asarray(pose, dtype=np.float64)
    return (np.asarray(verts, dtype=np.float64) - pose[:3, 3]) @ pose[:3, :3]


def _q1(spec: GraspSpec, hand: np.ndarray, geom: ObjectGeometry, hand_faces: np.ndarray) -> dict[str, Any]:
    labels = spec.hand_labels
    if labels is None:  # a custom hand: its surface clusters, as the SD's convex hand has them
        labels = labels_from_surface_clusters(hand, hand_faces)
    elif len(labels) != len(hand):
        raise ValueError(f"q1: expected a hand part label per vertex ({len(hand)}), got {len(labels)}")
    com = geom.vertices.mean(axis=0)  # the SD protocol's centre of mass
    radius = float(np.linalg.norm(geom.vertices - com, axis=1).max())
    quality = q1_grasp(hand, labels, geom.surface, geom.inside(hand), com, radius, spec.mu, spec.n_edges,
                       Q1_CONTACT_M)
    return {"q1": quality.q1, "q1_contacts": quality.n_contacts}


def _contacts(verts: np.ndarray, geom: ObjectGeometry, threshold_m: float, include_inside: bool) -> np.ndarray:
    dist = surface_distance(verts, geom.surface, max_distance_m=threshold_m).distance
    return contact_vertices(dist, geom.inside(verts) if include_inside else None, threshold_m)


def _contact_truth(spec: GraspSpec, hand: np.ndarray, gt_hand: np.ndarray, geom: ObjectGeometry) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for threshold, suffix in zip(CONTACT_PRF_THRESHOLDS_M, ("", "_2mm")):
        prf = contact_prf(_contacts(hand, geom, threshold, spec.include_inside),
                          _contacts(gt_hand, geom, threshold, spec.include_inside))
        out |= {f"contact_precision{suffix}": prf.precision, f"contact_recall{suffix}": prf.recall,
                f"contact_f1{suffix}": prf.f1}
    # ARCTIC pairs each true hand vertex with its nearest object vertex (its object point moves with the object)
    distance, nearest = geom.surface.vertex_tree.query(gt_hand)
    out["contact_dev_m"] = contact_deviation(hand, distance, geom.vertices[nearest], CDEV_THRESHOLD_M)
    return out


def grasp_metrics(spec: GraspSpec, job: Any, geom: ObjectGeometry, hand_faces: np.ndarray) -> dict[str, Any]:
    """The asked grasp metrics of one sample (a ``SampleJob`` with an object and vertices).

    Keys: with "q1", ``Q1_KEYS`` (q1 dimensionless, q1_contacts a count, q1_graspit GraspTTA's measure in
    the camera frame as their code has it, None for a hand without finger groups or without a touching
    finger); with "contact_truth" and ground truth, ``CONTACT_TRUTH_KEYS`` (contact_dev_m metres, None
    without true contact pairs), all None without ground truth.
    """
    out: dict[str, Any] = {}
    hand = _model_frame(job.hand_verts, job.object_pose)
    if "q1" in spec.extras:
        out |= _q1(spec, hand, geom, hand_faces)
        out["q1_graspit"] = None if not spec.finger_groups else graspit_measure(
            np.asarray(job.hand_verts, np.float64), hand_faces, _camera_frame(geom.vertices, job.object_pose),
            spec.finger_groups)
    if "contact_truth" in spec.extras:
        out |= dict.fromkeys(CONTACT_TRUTH_KEYS)
        if job.gt_verts is not None and job.gt_object_pose is not None:
            out |= _contact_truth(spec, hand, _model_frame(job.gt_verts, job.gt_object_pose), geom)
    return out


def _camera_frame(verts: np.ndarray, pose: np.ndarray) -> np.ndarray:
    pose = np.asarray(pose, dtype=np.float64)
    return verts @ pose[:3, :3].T + pose[:3, 3]
