"""``evaluate``'s grasp metrics beyond SD (--q1, --contact-truth, --diversity): worker spec, protocol records, diversity."""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from graspeval.assets.hands import load_hand_model
from graspeval.metrics.contact_truth import CDEV_THRESHOLD_M, CONTACT_PRF_THRESHOLDS_M
from graspeval.metrics.diversity import DIVERSITY_CLUSTERS, DIVERSITY_RESTARTS, diversity
from graspeval.metrics.grasp_quality import FRICTION_EDGES, FRICTION_MU, GRASPIT_CONTACT_M, Q1_CONTACT_M
from graspeval.physics.hand_parts import labels_from_weights
from graspeval.runner.grasp_jobs import GraspSpec

__all__ = ["FINGERS", "diversity_doc", "finger_groups", "grasp_protocol", "grasp_spec"]

# GraspTTA's finger order in get_contact_points, and the skinning joints (MANO order names) of each finger
FINGERS = (("index", "index"), ("middle", "middle"), ("ring", "ring"), ("little", "pinky"), ("thumb", "thumb"))


def finger_groups(hand_model: str, mano_dir: Any = None) -> tuple[np.ndarray, ...]:
    """Vertex ids per finger (index, middle, ring, little, thumb): the vertices whose dominant skinning weight is
    one of that finger's three joints; () for a custom hand (no skinning)."""
    if hand_model == "custom":
        return ()
    model = load_hand_model(hand_model, mano_dir)
    labels = labels_from_weights(model.weights)
    groups = []
    for _, prefix in FINGERS:
        joints = [j for j, name in enumerate(model.joint_names) if name.startswith(prefix)]
        groups.append(np.flatnonzero(np.isin(labels, joints)))
    return tuple(groups)


def grasp_spec(extras: Sequence[str], hand_model: str, mano_dir: Any, include_inside: bool) -> GraspSpec:
    """The worker's ``GraspSpec`` for the asked extras ("q1", "contact_truth"); none asked: no hand model is read."""
    if not extras:
        return GraspSpec()
    labels = None if hand_model == "custom" else labels_from_weights(load_hand_model(hand_model, mano_dir).weights)
    return GraspSpec(extras=tuple(extras), hand_labels=labels,
                     finger_groups=finger_groups(hand_model, mano_dir) if "q1" in extras else (),
                     include_inside=include_inside)


def grasp_protocol(extras: Sequence[str], hand_model: str) -> dict[str, Any]:
    """metrics.json ``protocol`` entries of the asked extras (PROTOCOLS.md's terms)."""
    out: dict[str, Any] = {}
    if "q1" in extras:
        out["q1"] = {
            "definition": "Ferrari-Canny L1 (Dex-Net ferrari_canny_L1): radius of the largest origin-centred ball in "
                          "the convex hull of the contact wrenches, 0 when the origin is not strictly inside",
            "friction_mu": FRICTION_MU, "cone_edges": FRICTION_EDGES, "contact_m": Q1_CONTACT_M,
            "contacts": "hand vertices within contact_m of the object surface or inside it; one contact per hand "
                        "part (" + ("surface clusters of the custom hand" if hand_model == "custom" else
                                    "dominant skinning weight") + "), at its deepest vertex's closest surface point "
                        "with that triangle's outward normal",
            "torque": "about the object's centre of mass (mean of its mesh vertices), divided by the object's radius "
                      "(largest vertex distance from that centre)",
            "graspit": None if hand_model == "custom" else {
                "reproduces": "GanHand utils/evaluation_metrics.py, GraspTTA metric/grasp_score.py graspit_measure",
                "contact_m": GRASPIT_CONTACT_M,
                "definition": "per finger (index, middle, ring, little, thumb: vertices by dominant skinning weight), "
                              "touching when a vertex is nearer than contact_m to an object vertex; force = normalised "
                              "mean of the hand face normals at its nearest vertex, torque 0; score = distance from "
                              "the origin to the convex hull of those forces (a force-closure violation distance, not "
                              "Q1; lower is better); null when no finger touches"}}
    if "contact_truth" in extras:
        out["contact_truth"] = {
            "thresholds_m": list(CONTACT_PRF_THRESHOLDS_M),
            "contact": "per vertex, from both hands' own distances to the object at their own poses (the "
                       "contact_vertex rule), not from the files' contact keys",
            "empty_sets": "no predicted and no true contact: 1, 1, 1; one side empty: 0",
            "deviation": {"reproduces": "ARCTIC src/utils/eval_modules.py contact deviation",
                          "pairs_m": CDEV_THRESHOLD_M,
                          "definition": "true hand vertices within pairs_m of their nearest object vertex (ARCTIC's "
                                        "pairs); per sample the mean distance of the predicted vertex to that object "
                                        "vertex, both at the predicted pose; null without pairs"}}
    return out


def diversity_doc(joints_m: np.ndarray | None, hand_model: str, seed: int) -> dict[str, Any]:
    """metrics.json's ``diversity_entropy``, ``diversity_cluster_cm`` and ``diversity`` (protocol and counts).

    joints_m: (N, 21, 3) float, metres, the evaluated predictions' joints, or None (none known).
    """
    side = "left" if hand_model.endswith("-left") else "right"  # the topology's name says it (no MANO files needed)
    protocol = {"reproduces": "HALO halo/evaluate_cluster.py diversity()",
                "features": "21 joints canonicalised to the hand's frame (wrist origin, middle root bone -y, "
                            "normal of middle and index root bones +z), cm, 63 numbers",
                "clusters": DIVERSITY_CLUSTERS, "restarts": DIVERSITY_RESTARTS, "seed": int(seed),
                "initialisation": "each restart draws clusters distinct grasps with numpy.random.RandomState(seed) "
                                  "(scipy.cluster.vq.kmeans' draw); the lowest distortion is kept",
                "entropy": "scipy.stats.entropy of the histogram of cluster labels, nats",
                "cluster_cm": "mean distance of a grasp to its cluster centre, cm", "side": side}
    if joints_m is None or len(joints_m) < DIVERSITY_CLUSTERS:
        n = 0 if joints_m is None else len(joints_m)
        return {"diversity_entropy": None, "diversity_cluster_cm": None,
                "diversity": {**protocol, "n_grasps": n, "n_clusters": None,
                              "skipped": f"needs joints of at least {DIVERSITY_CLUSTERS} grasps, got {n}"}}
    d = diversity(100.0 * np.asarray(joints_m, dtype=np.float64), seed=seed, side=side)
    return {"diversity_entropy": d.entropy, "diversity_cluster_cm": d.cluster_cm,
            "diversity": {**protocol, "n_grasps": d.n_grasps, "n_clusters": d.n_clusters}}
