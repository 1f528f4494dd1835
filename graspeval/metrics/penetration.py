"""Penetration depth (PD), solid intersection volume (SIV) and the per-sample hand-object metrics."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Mapping

import numpy as np

from graspeval.checks import check_shape
from graspeval.geometry.distance import build_surface_index, surface_distance
from graspeval.geometry.inside import LineGrid, build_winding_clusters, contains, line_grid
from graspeval.geometry.reference_inside import reference_ray_contains, trimesh_ray_contains
from graspeval.geometry.voxel import SolidVoxels, count_inside, pose_points, solid_voxelize, surface_voxel_points
from graspeval.metrics.contact import contact_vertices, in_contact

__all__ = [
    "MODE_NOTES",
    "PD_CONFIRM_TOL_M",
    "PD_MODES",
    "REMOVED_PD_MODES",
    "SIV_MODES",
    "HandObjectMetrics",
    "ObjectGeometry",
    "PenetrationConfig",
    "PenetrationDepth",
    "hand_object_metrics",
    "penetration_depth",
    "penetration_depth_details",
    "siv_exact",
    "siv_legacy_surface",
    "siv_solid",
]

PdMode = Literal["default", "grasptta", "cpf"]
SivMode = Literal["solid", "legacy-surface"]
PD_MODES: tuple[str, ...] = ("default", "grasptta", "cpf")
SIV_MODES: tuple[str, ...] = ("solid", "legacy-surface")
REMOVED_PD_MODES = {
    "ray-parity": ("pd_mode 'ray-parity' was removed: its exact +x ray equals 'default' on watertight meshes and "
                   "reproduced no published number; use 'grasptta' for the published single-ray test "
                   "(GraspTTA, obman) or 'cpf' for CPF's"),
}
PD_CONFIRM_TOL_M = 1e-9  # a mode's PD and the exact test's PD closer than this (metres) agree

# What each mode reproduces and what its artefact does; metrics.json and the report quote these.
MODE_NOTES: dict[str, dict[str, str]] = {
    "pd:default": {
        "reproduces": "PD as obman, GraspTTA and CPF define it (deepest hand vertex inside the object, its distance "
                      "to the object surface) with an exact inside test (generalised winding number)",
        "artefact": "none known; published PD is higher where the published ray test leaks (see pd_mode grasptta)"},
    "pd:grasptta": {
        "reproduces": "GraspTTA metric/penetration.py load_batch_info (obman's PD): batch_mesh_contains_points "
                      "(one ray along (0.4395064455, 0.617598629942, 0.652231566745) in the camera frame) and "
                      "trimesh.proximity.closest_point on the posed object",
        "artefact": "triangles with |det| < 1e-7 are skipped as parallel; rays leak through the gaps, so hand "
                    "vertices outside the object count as inside and PD is inflated"},
    "pd:cpf": {
        "reproduces": "CPF hocontact/utils/collisionutils.py penetration_loss_hand_in_obj as scripts/fit_geo.py "
                      "reports it (square root of the largest squared distance): the same ray test as grasptta, "
                      "distance to the nearest object vertex in its float32 arithmetic",
        "artefact": "the ray test's leaks (as grasptta); the vertex distance exceeds the surface distance by up "
                    "to the mesh's vertex spacing; float32 cancellation in |x|^2 + |y|^2 - 2 x.y moves a 1 mm "
                    "depth by up to a few per cent"},
    "siv:solid": {
        "reproduces": "the solid intersection volume the paper describes (CPF solid_intersection_volume on an "
                      "80^3 object grid)",
        "artefact": "voxel discretisation only (each boundary voxel counts whole or not at all)"},
    "siv:legacy-surface": {
        "reproduces": "GraspTTA metric/intersect.py get_sample_intersect_volume (obman's intersect_vox): surface "
                      "voxels at 5 mm of the object posed in the camera frame, inside the open hand by trimesh's "
                      "contains, times pitch^3",
        "artefact": "only surface voxels count: an overlap deeper than a voxel is undercounted, a shallow one "
                    "overcounted (a 2 mm overlap: 2.6 cm^3 against 0.52 exact); rays through the open wrist "
                    "can misclassify voxels"},
}


@dataclass(frozen=True)
class PenetrationConfig:
    """Options of PD, SIV and contact; defaults are the protocol's (PROTOCOLS.md, ``MODE_NOTES``)."""

    pd_mode: PdMode = "default"  # inside test and distance: default | grasptta | cpf
    siv_mode: SivMode = "solid"  # solid | legacy-surface
    voxel_resolution: int = 80  # solid SIV: voxels per axis over the object's bounding box
    legacy_pitch_m: float = 0.005  # legacy-surface SIV: trimesh voxel pitch, metres
    contact_threshold_m: float = 0.004  # per-vertex contact distance, metres
    contact_ratio_threshold_m: float = 0.005  # sample-in-contact distance, metres
    contact_include_inside: bool = False  # count vertices inside the object as contact vertices

    def __post_init__(self) -> None:
        if self.pd_mode in REMOVED_PD_MODES:
            raise ValueError(REMOVED_PD_MODES[self.pd_mode])
        if self.pd_mode not in PD_MODES:
            raise ValueError(f"pd_mode: expected one of {PD_MODES}, got {self.pd_mode!r}")
        if self.siv_mode not in SIV_MODES:
            raise ValueError(f"siv_mode: expected one of {SIV_MODES}, got {self.siv_mode!r}")
        if int(self.voxel_resolution) < 1:
            raise ValueError(f"voxel_resolution: expected >= 1, got {self.voxel_resolution}")
        for name in ("legacy_pitch_m", "contact_threshold_m", "contact_ratio_threshold_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: expected > 0, got {getattr(self, name)}")


class ObjectGeometry:
    """One object mesh (model frame) with its search structures, built once and reused per sample.

    Holds the surface index (KD-trees) and winding clusters; solid voxels per resolution are
    computed on first use and kept.

    Args:
        vertices: (V, 3) float, metres, object model frame.
        faces: (F, 3) int, outward triangles.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        self.vertices = np.asarray(vertices, dtype=np.float64)
        self.faces = np.asarray(faces).astype(np.int64)
        self.surface = build_surface_index(self.vertices, self.faces)
        self.clusters = build_winding_clusters(self.vertices, self.faces)
        self._solid: dict[int, SolidVoxels] = {}
        self._z_grid: LineGrid | None = None  # the inside test's z-line buckets, made on first use

    def solid_voxels(self, resolution: int = 80) -> SolidVoxels:
        """The object's solid voxelisation at ``resolution``^3 (cached)."""
        if resolution not in self._solid:
            self._solid[resolution] = solid_voxelize(self.vertices, self.faces, resolution)
        return self._solid[resolution]

    def inside(self, points: np.ndarray, method: str = "winding") -> np.ndarray:
        """(M,) bool, ``contains`` of (M, 3) points (metres) with the cached clusters."""
        if method == "winding" and self._z_grid is None:  # the only method that crosses z lines
            self._z_grid = line_grid(self.vertices, self.faces, 2)
        return contains(points, self.vertices, self.faces, method, self.clusters, self._z_grid)


def _check_hand(hand_verts: np.ndarray, hand_faces: np.ndarray | None = None, name: str = "hand_faces_closed") -> np.ndarray:
    hand_verts = check_shape("hand_verts", hand_verts, ("V", 3))
    if hand_faces is not None:
        f = np.asarray(hand_faces)
        if f.ndim != 2 or f.shape[1] != 3 or (f.size and f.max() >= len(hand_verts)):
            raise ValueError(f"{name}: expected shape (F, 3) indexing {len(hand_verts)} vertices, got {f.shape}")
    return hand_verts


def _check_pose(object_pose: np.ndarray | None) -> np.ndarray:
    if object_pose is None:
        return np.eye(4)
    return check_shape("object_pose", object_pose, (4, 4))


@dataclass(frozen=True, eq=False)
class PenetrationDepth:
    """PD of one sample in one mode, with what the exact inside test says about it.

    pd_m: metres, the mode's PD (0 when no vertex is inside); inside: (V,) bool, the mode's inside
    vertices; inside_exact: (V,) bool, the exact (winding-number) test's. For ``grasptta`` and ``cpf``
    (None otherwise): skipped_share, share of the object's triangles the reference cutoff skips in
    this pose; pd_exact_m, metres, the mode's distance over the vertices the exact test puts inside;
    n_unconfirmed, vertices the mode counts inside and the exact test does not; n_missed, the reverse.
    """

    pd_m: float
    inside: np.ndarray
    inside_exact: np.ndarray
    skipped_share: float | None = None
    pd_exact_m: float | None = None
    n_unconfirmed: int | None = None
    n_missed: int | None = None

    @property
    def pd_confirmed(self) -> bool:
        """The exact inside test gives the same PD (always True in the default mode)."""
        return self.pd_exact_m is None or abs(self.pd_m - self.pd_exact_m) <= PD_CONFIRM_TOL_M

    def scalars(self) -> dict[str, float | int]:
        """The artefact fields under stable JSON key names (empty in the default mode)."""
        if self.pd_exact_m is None:
            return {}
        return {"pd_exact_test_m": self.pd_exact_m, "n_inside_unconfirmed": self.n_unconfirmed,
                "n_inside_missed": self.n_missed, "cutoff_skipped_share": self.skipped_share}


def _deepest(points: np.ndarray, obj: ObjectGeometry) -> float:
    """The default distance: exact, to the object surface (points in the model frame)."""
    return float(surface_distance(points, obj.surface).distance.max()) if len(points) else 0.0


def _distances_trimesh(points_cam: np.ndarray, obj_cam: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """GraspTTA's distance: ``trimesh.proximity.closest_point`` on the posed object, (M,) metres. It is
    not always the nearest point (a few micrometres too far on 2 of the 105 demo samples): kept as is."""
    import trimesh

    return np.asarray(trimesh.proximity.closest_point(trimesh.Trimesh(obj_cam, faces), points_cam)[1])


def _distances_cpf(points_cam: np.ndarray, obj_cam: np.ndarray) -> np.ndarray:
    """CPF's distance in its float32 arithmetic, (M,) metres: squared distances as |x|^2 + |y|^2 - 2 x.y
    (``batch_pairwise_dist``), the nearest object vertex per point, then the square root (of the
    largest, in CPF: the same, as the root is monotonic). The cancellation costs about 1e-8 m^2, up to
    a few per cent of a 1 mm depth; a negative square (a point on a vertex) gives 0 where torch gives NaN."""
    x, y = points_cam.astype(np.float32), obj_cam.astype(np.float32)
    sq = ((x * x).sum(axis=1)[:, None] + (y * y).sum(axis=1)[None, :]) - np.float32(2.0) * (x @ y.T)
    return np.sqrt(np.maximum(sq.min(axis=1), np.float32(0.0))).astype(np.float64)


def penetration_depth_details(
    hand_verts: np.ndarray, obj: ObjectGeometry, mode: PdMode = "default", object_pose: np.ndarray | None = None
) -> PenetrationDepth:
    """PD: the largest distance from a hand vertex inside the object to the object.

    ``default``: winding-number inside test, exact surface distance. ``grasptta``: the published
    single-ray test (``reference_ray_contains``) run in the camera frame, trimesh's closest-point
    distance on the posed object (as GraspTTA). ``cpf``: the same ray test, distance to the nearest
    object vertex in CPF's float32 arithmetic. In the two published modes the exact inside test runs
    as well, with the mode's own distance, so ``pd_exact_m`` differs from ``pd_m`` by the inside
    test's artefact alone.

    Args:
        hand_verts: (V, 3) float, metres, camera frame (the object's model frame when
            ``object_pose`` is None).
        obj: the object, model frame.
        mode: one of ``PD_MODES``.
        object_pose: optional (4, 4) float, object model frame -> camera frame.

    Returns:
        ``PenetrationDepth``.
    """
    hand_cam = _check_hand(hand_verts)
    if mode in REMOVED_PD_MODES:
        raise ValueError(REMOVED_PD_MODES[mode])
    if mode not in PD_MODES:
        raise ValueError(f"mode: expected one of {PD_MODES}, got {mode!r}")
    pose = _check_pose(object_pose)
    hand = hand_cam if object_pose is None else (hand_cam - pose[:3, 3]) @ pose[:3, :3]
    exact_inside = obj.inside(hand)
    if mode == "default":
        return PenetrationDepth(_deepest(hand[exact_inside], obj), exact_inside, exact_inside)
    obj_cam = pose_points(obj.vertices, pose)
    ref = reference_ray_contains(hand_cam, obj_cam[obj.faces])
    dist = np.zeros(len(hand_cam))
    either = ref.inside | exact_inside
    if either.any():  # the mode's distance, computed once for both inside sets
        pts = hand_cam[either]
        dist[either] = _distances_cpf(pts, obj_cam) if mode == "cpf" else _distances_trimesh(pts, obj_cam, obj.faces)
    return PenetrationDepth(float(dist[ref.inside].max(initial=0.0)), ref.inside, exact_inside, ref.skipped_share,
                            float(dist[exact_inside].max(initial=0.0)), int((ref.inside & ~exact_inside).sum()),
                            int((exact_inside & ~ref.inside).sum()))


def penetration_depth(
    hand_verts: np.ndarray, obj: ObjectGeometry, mode: PdMode = "default", object_pose: np.ndarray | None = None
) -> tuple[float, np.ndarray]:
    """``penetration_depth_details`` as (pd_m float metres, inside (V,) bool)."""
    d = penetration_depth_details(hand_verts, obj, mode, object_pose)
    return d.pd_m, d.inside


def siv_solid(hand_verts: np.ndarray, hand_faces_closed: np.ndarray, obj: ObjectGeometry, resolution: int = 80) -> float:
    """SIV: object voxel centres (solid, resolution^3 over its bounding box) inside the closed hand.

    Args:
        hand_verts: (V, 3) float, metres, in the object's frame.
        hand_faces_closed: (F, 3) int, the closed (watertight) hand's outward triangles.
        obj: the object.
        resolution: voxels per axis.

    Returns:
        float, m^3.
    """
    hand_verts = _check_hand(hand_verts, hand_faces_closed)
    vox = obj.solid_voxels(resolution)
    return count_inside(vox, hand_verts, hand_faces_closed) * vox.voxel_volume_m3


def siv_legacy_surface(
    hand_verts: np.ndarray, hand_faces: np.ndarray, obj: ObjectGeometry, pitch_m: float = 0.005,
    object_pose: np.ndarray | None = None,
) -> float:
    """obman / GraspTTA SIV (``get_sample_intersect_volume``): the surface voxels (trimesh's
    ``voxelized(pitch)``) of the object posed in the camera frame, counted inside the hand by
    trimesh's ray test (``trimesh_ray_contains``), times pitch^3. Kept to reproduce published numbers
    (``MODE_NOTES["siv:legacy-surface"]`` says what is wrong with them).

    Args:
        hand_verts: (V, 3) float, metres, camera frame (the object's model frame when
            ``object_pose`` is None).
        hand_faces: (F, 3) int, the hand as the published code used it (open at the wrist).
        obj: the object, model frame.
        pitch_m: voxel edge, metres.
        object_pose: optional (4, 4) float, object model frame -> camera frame.

    Returns:
        float, m^3.
    """
    hand_verts = _check_hand(hand_verts, hand_faces, "hand_faces")
    pts = surface_voxel_points(pose_points(obj.vertices, _check_pose(object_pose)), obj.faces, pitch_m)
    return int(trimesh_ray_contains(pts, hand_verts, hand_faces).sum()) * pitch_m**3


def siv_exact(hand_verts: np.ndarray, hand_faces_closed: np.ndarray, obj_verts: np.ndarray, obj_faces: np.ndarray) -> float:
    """Exact volume of the intersection of two watertight meshes by manifold3d booleans.

    Args:
        hand_verts: (V, 3) float, metres; hand_faces_closed: (F, 3) int, watertight.
        obj_verts: (Vo, 3) float, metres, same frame; obj_faces: (Fo, 3) int, watertight.

    Returns:
        float, m^3. Raises ValueError naming the mesh that manifold3d rejects.
    """
    import manifold3d

    solids = []
    for name, v, f in (("hand", hand_verts, hand_faces_closed), ("object", obj_verts, obj_faces)):
        mesh = manifold3d.Mesh(
            vert_properties=np.ascontiguousarray(v, dtype=np.float32),
            tri_verts=np.ascontiguousarray(f, dtype=np.uint32),
        )
        solid = manifold3d.Manifold(mesh)
        if solid.status() != manifold3d.Error.NoError:
            raise ValueError(f"{name} mesh: expected watertight (manifold), got {solid.status()}")
        solids.append(solid)
    return float((solids[0] ^ solids[1]).volume())


@dataclass(frozen=True, eq=False)
class HandObjectMetrics:
    """Per-sample results. Scalars in metres / m^3; arrays over the V hand vertices."""

    pd_m: float  # penetration depth, metres
    siv_m3: float  # intersection volume, m^3
    in_contact: bool  # any vertex inside (exact test) or within contact_ratio_threshold_m
    min_distance_m: float  # smallest vertex-to-surface distance, metres (0 when a vertex is inside)
    n_inside: int  # hand vertices inside the object (by the PD mode's test)
    contact_vertices: np.ndarray = field(repr=False)  # (V,) bool
    inside_vertices: np.ndarray = field(repr=False)  # (V,) bool, by the PD mode's test
    artefact: Mapping[str, float | int] = field(default_factory=dict)  # published modes: see ``scalars``

    def scalars(self) -> dict[str, float | int | bool]:
        """The scalar fields under stable JSON key names; the published modes add theirs
        (``PenetrationDepth.scalars``; ``siv_solid_m3`` with legacy-surface SIV)."""
        return {"pd_m": self.pd_m, "siv_m3": self.siv_m3, "in_contact": self.in_contact,
                "min_distance_m": self.min_distance_m, "n_inside": self.n_inside, **self.artefact}


def hand_object_metrics(
    hand_verts: np.ndarray,
    hand_faces_closed: np.ndarray,
    obj: ObjectGeometry,
    config: PenetrationConfig = PenetrationConfig(),
    object_pose: np.ndarray | None = None,
    hand_faces: np.ndarray | None = None,
) -> HandObjectMetrics:
    """PD, SIV and contact of one sample.

    Contact always uses the exact inside test: the published contact ratio (GraspTTA) matches it,
    and a leak of the published ray test would put a distant hand in contact.

    Args:
        hand_verts: (V, 3) float, metres; camera frame when ``object_pose`` is given, else the
            object's model frame.
        hand_faces_closed: (F, 3) int, the closed hand's outward triangles.
        obj: the object, model frame (build one ``ObjectGeometry`` per object, reuse it).
        config: the protocol options.
        object_pose: optional (4, 4) float, object model frame -> camera frame; the hand is
            brought into the model frame, so the solid voxel grid is the object's own (the
            published modes work in the camera frame, as their code did).
        hand_faces: optional (F2, 3) int, the hand as given (open at the wrist), which
            legacy-surface SIV tests against as the published code did; None: the closed faces.

    Returns:
        ``HandObjectMetrics``.
    """
    hand_cam = _check_hand(hand_verts, hand_faces_closed)
    pose = _check_pose(object_pose)
    hand = hand_cam if object_pose is None else (hand_cam - pose[:3, 3]) @ pose[:3, :3]
    pd = penetration_depth_details(hand_cam, obj, config.pd_mode, object_pose)
    artefact: dict[str, float | int] = dict(pd.scalars())
    cutoff = max(config.contact_threshold_m, config.contact_ratio_threshold_m)
    dist = surface_distance(hand, obj.surface, max_distance_m=cutoff).distance
    if config.siv_mode == "solid":
        siv = siv_solid(hand, hand_faces_closed, obj, config.voxel_resolution)
    else:
        open_faces = hand_faces_closed if hand_faces is None else hand_faces
        siv = siv_legacy_surface(hand_cam, open_faces, obj, config.legacy_pitch_m, object_pose)
        artefact["siv_solid_m3"] = float(siv_solid(hand, hand_faces_closed, obj, config.voxel_resolution))
    exact = pd.inside_exact
    contact = contact_vertices(dist, exact if config.contact_include_inside else None, config.contact_threshold_m)
    return HandObjectMetrics(
        pd_m=pd.pd_m,
        siv_m3=float(siv),
        in_contact=in_contact(dist, exact, config.contact_ratio_threshold_m),
        min_distance_m=0.0 if exact.any() else float(dist.min()),
        n_inside=int(pd.inside.sum()),
        contact_vertices=contact,
        inside_vertices=pd.inside,
        artefact=artefact,
    )
