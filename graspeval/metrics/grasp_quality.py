"""Analytic grasp quality: Ferrari-Canny Q1 with friction cones, and the GanHand / GraspTTA "graspit measure".

Convention: every array is in the object's model frame, metres; normals are unit vectors; a wrench is
(force, torque / radius), 6 numbers, dimensionless once the torque is divided by the object's radius.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from graspeval.checks import check_shape
from graspeval.geometry.distance import SurfaceIndex, surface_distance

__all__ = [
    "FRICTION_MU",
    "FRICTION_EDGES",
    "Q1_CONTACT_M",
    "GRASPIT_CONTACT_M",
    "Contacts",
    "GraspQuality",
    "friction_cone_wrenches",
    "graspit_measure",
    "grasp_contacts",
    "min_norm_in_hull",
    "q1_from_wrenches",
    "q1_grasp",
]

FRICTION_MU = 0.5  # Dex-Net's default friction coefficient
FRICTION_EDGES = 8  # Dex-Net's default number of friction cone edges
Q1_CONTACT_M = 0.004  # a hand vertex within 4 mm of the object (or inside it) touches it (HO3D's contact rule)
GRASPIT_CONTACT_M = 0.004  # GraspTTA get_contact_points: a finger touches when a vertex is < 4 mm from an object vertex
_RANK_TOL = 1e-9  # relative singular value below which the wrenches span fewer than 6 dimensions


@dataclass(frozen=True)
class Contacts:
    """One contact per touching hand part.

    points: (C, 3) float64, metres, on the object surface. normals: (C, 3) float64, unit, outward object
    normals there. parts: (C,) int64, the hand part of each contact.
    """

    points: np.ndarray
    normals: np.ndarray
    parts: np.ndarray


@dataclass(frozen=True)
class GraspQuality:
    """Q1 of one grasp: ``q1`` (0 without force closure) and the number of contacts it used."""

    q1: float
    n_contacts: int


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


def grasp_contacts(hand_verts: np.ndarray, hand_labels: np.ndarray, surface: SurfaceIndex,
                   inside: np.ndarray, threshold_m: float = Q1_CONTACT_M) -> Contacts:
    """The contacts of a hand on an object, one per hand part that touches it.

    A vertex touches when it is inside the object or within ``threshold_m`` of its surface. Each touching
    part contributes its deepest touching vertex (the most inside, else the nearest): the contact is that
    vertex's closest surface point, with the outward normal of the triangle it lies on.

    Args:
        hand_verts: (V, 3) float, metres, object model frame.
        hand_labels: (V,) int, hand part per vertex (dominant skinning weight, or surface clusters).
        surface: ``build_surface_index`` of the object (outward triangles).
        inside: (V,) bool, vertices inside the object.
        threshold_m: metres.
    """
    verts = check_shape("hand_verts", hand_verts, ("V", 3))
    labels = np.asarray(hand_labels)
    inside = np.asarray(inside)
    if labels.shape != (len(verts),) or inside.shape != (len(verts),) or inside.dtype != bool:
        raise ValueError(f"hand_labels, inside: expected ({len(verts)},) int and bool, got {labels.shape} "
                         f"{labels.dtype} and {inside.shape} {inside.dtype}")
    near = surface_distance(verts, surface, max_distance_m=threshold_m).distance <= threshold_m
    touching = np.flatnonzero(inside | near)
    sd = surface_distance(verts[touching], surface)  # exact for the deep inside vertices too (no cap)
    signed = np.where(inside[touching], -sd.distance, sd.distance)
    chosen = []
    for part in np.unique(labels[touching]):
        members = np.flatnonzero(labels[touching] == part)
        chosen.append(members[np.argmin(signed[members])])
    chosen = np.asarray(chosen, dtype=np.int64)
    tris = surface.tris[sd.triangle[chosen]]
    normals = _unit(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]))
    return Contacts(sd.closest[chosen].reshape(-1, 3), normals.reshape(-1, 3),
                    labels[touching][chosen].astype(np.int64))


def _tangents(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit tangents per unit normal (C, 3), the first from the axis least aligned with it."""
    axis = np.eye(3)[np.argmin(np.abs(n), axis=1)]
    t1 = _unit(np.cross(n, axis))
    return t1, np.cross(n, t1)


def friction_cone_wrenches(points: np.ndarray, normals: np.ndarray, center: np.ndarray, radius_m: float,
                           mu: float = FRICTION_MU, n_edges: int = FRICTION_EDGES) -> np.ndarray:
    """The wrenches of the friction cone edges of hard point contacts (Dex-Net's linearised cone).

    Edge j of a contact pushes along the inward normal plus ``mu`` times the tangent at angle 2 pi j / n_edges;
    its torque about ``center`` is divided by ``radius_m`` so that forces and torques weigh alike.

    Args:
        points: (C, 3) float, metres, contact points. normals: (C, 3) float, outward unit normals.
        center: (3,) float, metres, the torque origin (the object's centre of mass).
        radius_m: metres, the object's radius (> 0). mu: friction coefficient (>= 0; 0: one edge, the normal).
        n_edges: edges per cone (>= 3).

    Returns:
        (C * n_edges, 6) float64 (C with mu = 0): force then scaled torque.
    """
    points = check_shape("points", points, ("C", 3))
    normals = check_shape("normals", normals, (len(points), 3))
    if not radius_m > 0 or mu < 0 or n_edges < 3:
        raise ValueError(f"radius_m > 0, mu >= 0, n_edges >= 3 expected, got {radius_m}, {mu}, {n_edges}")
    inward = -_unit(normals)
    if mu == 0:
        forces = inward
        origins = points
    else:
        t1, t2 = _tangents(inward)
        angle = 2.0 * np.pi * np.arange(n_edges) / n_edges
        forces = (inward[:, None] + mu * (np.cos(angle)[None, :, None] * t1[:, None]
                                          + np.sin(angle)[None, :, None] * t2[:, None])).reshape(-1, 3)
        origins = np.repeat(points, n_edges, axis=0)
    torques = np.cross(origins - np.asarray(center, dtype=np.float64), forces) / radius_m
    return np.concatenate([forces, torques], axis=1)


def q1_from_wrenches(wrenches: np.ndarray) -> float:
    """Ferrari-Canny Q1 (L1): the radius of the largest origin-centred ball inside the wrenches' convex hull.

    0 when the origin is not strictly inside the hull (no force closure), including every wrench set that
    spans fewer than 6 dimensions.

    Args:
        wrenches: (W, 6) float.
    """
    from scipy.spatial import ConvexHull, QhullError

    w = check_shape("wrenches", wrenches, ("W", 6))
    if len(w) < 7:
        return 0.0
    singular = np.linalg.svd(w - w.mean(axis=0), compute_uv=False)
    if singular[-1] <= _RANK_TOL * max(singular[0], 1e-300):
        return 0.0
    try:
        hull = ConvexHull(w)
    except QhullError:
        return 0.0
    offsets = hull.equations[:, -1]  # unit outward normal . x + offset <= 0 inside
    return float(-offsets.max()) if offsets.max() < 0 else 0.0


def q1_grasp(hand_verts: np.ndarray, hand_labels: np.ndarray, surface: SurfaceIndex, inside: np.ndarray,
             center: np.ndarray, radius_m: float, mu: float = FRICTION_MU, n_edges: int = FRICTION_EDGES,
             threshold_m: float = Q1_CONTACT_M) -> GraspQuality:
    """Q1 of a hand on an object: ``grasp_contacts`` -> ``friction_cone_wrenches`` -> ``q1_from_wrenches``.

    Arguments as those functions (object model frame, metres); ``center``: (3,) the centre of mass,
    ``radius_m`` the object's radius about it.
    """
    contacts = grasp_contacts(hand_verts, hand_labels, surface, inside, threshold_m)
    if len(contacts.points) == 0:
        return GraspQuality(0.0, 0)
    wrenches = friction_cone_wrenches(contacts.points, contacts.normals, center, radius_m, mu, n_edges)
    return GraspQuality(q1_from_wrenches(wrenches), len(contacts.points))


def min_norm_in_hull(columns: np.ndarray) -> float:
    """The smallest norm of a point in the convex hull of ``columns`` (K, D), exactly, for small K.

    Every non-empty subset's affine minimum-norm point is found from its KKT system; the smallest one
    with non-negative weights is the answer (K <= 12: 4,095 subsets at most).
    """
    g = check_shape("columns", columns, ("K", "D"))
    k = len(g)
    if not 1 <= k <= 12:
        raise ValueError(f"columns: expected 1 to 12 points, got {k}")
    best = np.inf
    for size in range(1, k + 1):
        for subset in itertools.combinations(range(k), size):
            p = g[list(subset)]
            kkt = np.zeros((size + 1, size + 1))
            kkt[:size, :size] = 2.0 * p @ p.T
            kkt[:size, size] = kkt[size, :size] = 1.0
            rhs = np.zeros(size + 1)
            rhs[size] = 1.0
            sol = np.linalg.lstsq(kkt, rhs, rcond=None)[0][:size]
            if sol.min() < -1e-12:
                continue
            best = min(best, float(np.linalg.norm(sol @ p)))
    return best


def graspit_measure(hand_verts: np.ndarray, hand_faces: np.ndarray, object_verts: np.ndarray,
                    finger_groups: tuple[np.ndarray, ...], threshold_m: float = GRASPIT_CONTACT_M) -> float | None:
    """GanHand / GraspTTA's "graspit measure", computed as their code computes it.

    A finger touches when one of its vertices is nearer than ``threshold_m`` to an object *vertex*; its
    force is the normalised mean of the (unnormalised) normals of the hand faces around its nearest vertex,
    its torque zero. The score is the distance from the origin to the convex hull of those forces: 0 when
    the normals surround the origin, a violation distance otherwise (not Q1: no cone, no torque).

    Args:
        hand_verts: (V, 3) float, metres; object_verts: (M, 3) float, metres, the same frame.
        hand_faces: (F, 3) int, the hand as given (open), wound outward.
        finger_groups: vertex ids per finger (GraspTTA: index, middle, ring, little, thumb).

    Returns:
        the measure, or None when no finger touches (their code has no value then).
    """
    from scipy.spatial import cKDTree

    verts = check_shape("hand_verts", hand_verts, ("V", 3))
    obj = check_shape("object_verts", object_verts, ("M", 3))
    faces = np.asarray(hand_faces, dtype=np.int64)
    tree = cKDTree(obj)
    forces = []
    for group in finger_groups:
        group = np.asarray(group, dtype=np.int64)
        dist = tree.query(verts[group])[0]
        if dist.min() >= threshold_m:
            continue
        nearest = group[np.argmin(dist)]
        around = faces[(faces == nearest).any(axis=1)]
        tri = verts[around]
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]).mean(axis=0)
        forces.append(normal / np.linalg.norm(normal))
    if not forces:
        return None
    return min_norm_in_hull(np.asarray(forces))
