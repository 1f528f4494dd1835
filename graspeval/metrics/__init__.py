"""Metrics: pose and shape accuracy, penetration (PD, SIV) and contact."""

from graspeval.metrics.contact import contact_iou, contact_ratio, contact_vertices, in_contact
from graspeval.metrics.penetration import (
    MODE_NOTES,
    PD_MODES,
    SIV_MODES,
    HandObjectMetrics,
    ObjectGeometry,
    PenetrationConfig,
    PenetrationDepth,
    hand_object_metrics,
    penetration_depth,
    penetration_depth_details,
    siv_exact,
    siv_legacy_surface,
    siv_solid,
)
from graspeval.metrics.pose import ALIGNMENTS, align, auc_pck, fscore, mpjpe, mpvpe, pck_curve, point_errors

__all__ = [
    "ALIGNMENTS",
    "MODE_NOTES",
    "PD_MODES",
    "SIV_MODES",
    "HandObjectMetrics",
    "ObjectGeometry",
    "PenetrationConfig",
    "PenetrationDepth",
    "align",
    "auc_pck",
    "contact_iou",
    "contact_ratio",
    "contact_vertices",
    "fscore",
    "hand_object_metrics",
    "in_contact",
    "mpjpe",
    "mpvpe",
    "pck_curve",
    "penetration_depth",
    "penetration_depth_details",
    "point_errors",
    "siv_exact",
    "siv_legacy_surface",
    "siv_solid",
]
