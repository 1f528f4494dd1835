"""Acceptance checks of synthesised grasps with graspeval's exact metrics (PD, SIV, contact per hand part)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from graspeval.geometry.distance import surface_distance
from graspeval.metrics.penetration import penetration_depth, siv_solid
from graspeval.physics.config import SimulationError
from uvmodel.data.hand_regions import PART_NAMES, HandRegions
from uvmodel.data.synth_sd import SYNTH_SD_RULE, SynthSDSession

__all__ = ["GraspCheck", "SDSimulator", "check_grasps", "gravity_frame"]

GRASPTTA_CONTACT_M = 0.005  # GraspTTA's contact ratio: any vertex inside or within 5 mm


@dataclass(frozen=True, eq=False)
class GraspCheck:
    """Exact checks of one grasp: pd_m metres (PROTOCOLS.md default PD); siv_m3 m^3 (PROTOCOLS.md solid SIV,
    NaN when not measured); parts_in_contact: names from
    ``PART_NAMES`` with a vertex within the contact distance; in_contact: GraspTTA's definition;
    contact: (V,) bool vertices within the contact distance (inside vertices included)."""

    pd_m: float
    siv_m3: float
    parts_in_contact: tuple[str, ...]
    in_contact: bool
    contact: np.ndarray = field(repr=False)

    @property
    def n_parts_in_contact(self) -> int:
        return len(self.parts_in_contact)


def check_grasps(hand_verts: np.ndarray, geometry, regions: HandRegions, contact_m: float = 0.004,
                 hand_faces_closed: np.ndarray | None = None,
                 siv_gate: tuple[float, int] | None = None) -> list[GraspCheck]:
    """PD, SIV and contact of each grasp.

    Args:
        hand_verts: (B, V, 3) float, metres, object model frame.
        geometry: ``graspeval.metrics.penetration.ObjectGeometry`` of the object.
        regions: the hand's parts (``hand_regions``).
        contact_m: contact distance of a vertex, metres.
        hand_faces_closed: (F, 3) int, the closed (watertight) hand's triangles, for SIV; None: SIV is NaN.
        siv_gate: (max PD metres, min parts in contact): SIV (the costly check) only for grasps within both,
            NaN for the others (a rejection rule that tests PD and contact first never reads it); None: all.

    Returns:
        one ``GraspCheck`` per grasp.
    """
    hand_verts = np.asarray(hand_verts, dtype=np.float64)
    if hand_verts.ndim != 3 or hand_verts.shape[1:] != (len(regions.part), 3):
        raise ValueError(f"hand_verts: expected shape (B, {len(regions.part)}, 3), got {hand_verts.shape}")
    out = []
    for verts in hand_verts:
        pd_m, inside = penetration_depth(verts, geometry)
        cutoff = max(contact_m, GRASPTTA_CONTACT_M)
        dist = surface_distance(verts, geometry.surface, max_distance_m=cutoff).distance
        contact = inside | (dist <= contact_m)
        parts = tuple(PART_NAMES[k] for k in np.unique(regions.part[contact]))
        in_contact = bool(inside.any() or (dist <= GRASPTTA_CONTACT_M).any())
        gated = siv_gate is not None and (pd_m > siv_gate[0] or len(parts) < siv_gate[1])
        siv = float("nan") if hand_faces_closed is None or gated else siv_solid(verts, hand_faces_closed, geometry)
        out.append(GraspCheck(float(pd_m), siv, parts, in_contact, contact))
    return out


def gravity_frame(gravity: np.ndarray) -> np.ndarray:
    """(3, 3) rotation from the object frame to a frame whose +y is ``gravity`` (3,) (the SD protocol's
    camera convention); the other two axes are fixed by a deterministic choice."""
    y = np.asarray(gravity, dtype=np.float64)
    y = y / np.linalg.norm(y)
    helper = np.array([1.0, 0.0, 0.0]) if abs(y[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    x = np.cross(y, helper)
    x /= np.linalg.norm(x)
    return np.stack([x, y, np.cross(x, y)])


class SDSimulator:
    """SD of grasps of one object under a chosen gravity, by grasp synthesis' own frozen rule
    (``uvmodel.data.synth_sd.SYNTH_SD_RULE``: the scene that made the committed demo split), so that a change of
    graspeval's default SD protocol leaves synthesised datasets as they are.

    Args:
        obj: ``graspeval.assets.objects.ObjectModel`` (its committed convex parts are used).
        hand_faces: (F, 3) int, the open hand mesh's faces, as the protocol simulates it.
        rule: the frozen scene's parameters (default ``SYNTH_SD_RULE``).
    """

    def __init__(self, obj, hand_faces: np.ndarray, rule=None) -> None:
        self._obj, self._faces = obj, np.asarray(hand_faces)
        self._parts = obj.convex_parts()
        self._com = obj.vertices.mean(axis=0)
        self._session = SynthSDSession(SYNTH_SD_RULE if rule is None else rule)

    def __enter__(self) -> "SDSimulator":
        return self

    def __exit__(self, *exc) -> None:
        self._session.close()

    def sd(self, hand_verts: np.ndarray, gravity: np.ndarray) -> float:
        """SD in metres of a grasp (hand_verts (V, 3) metres, object frame) with gravity (3,) in the
        object frame; NaN when the simulation fails (a typed SimulationError)."""
        rot = gravity_frame(gravity)
        pose = np.eye(4)
        pose[:3, :3] = rot
        pose[:3, 3] = (0.0, 0.0, 0.5)
        try:
            return self._session.sd(np.asarray(hand_verts, np.float64) @ rot.T + pose[:3, 3], self._faces,
                                    self._parts, pose, self._obj.object_id, self._com)
        except SimulationError:
            return float("nan")
