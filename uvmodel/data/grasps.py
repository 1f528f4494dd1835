"""Grasp synthesis: sample approaches, optimise hand pose/shape/translation against an object's SDF and surface,
reject bad grasps."""

from __future__ import annotations

import time
import zlib
from dataclasses import dataclass

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from graspeval.assets.objects import ObjectLibrary
from graspeval.metrics.penetration import ObjectGeometry
from uvmodel.data.grasp_checks import GraspCheck, SDSimulator, check_grasps
from uvmodel.data.hand_regions import HandRegions, PoseBasis, hand_regions, pose_basis
from uvmodel.data.sdf import (SDFConfig, TorchSDF, hand_candidates, load_or_compute_sdf, object_intrusion, sdf_lookup,
                              surface_samples)
from uvmodel.hand import HandLayer, batch_rodrigues
from uvmodel.render import vertex_normals

__all__ = ["GraspSet", "GraspSynthConfig", "synthesize_grasps"]


@dataclass(frozen=True)
class GraspSynthConfig:
    """Options of grasp synthesis; lengths in metres, angles in radians."""

    n_steps: int = 250  # Adam steps per batch
    lr_pose: float = 0.03  # Adam step size of finger angles and global rotation, radians
    lr_transl: float = 0.002  # Adam step size of the translation, metres
    lr_betas: float = 0.02  # Adam step size of the shape coefficients
    canonical_prob: float = 0.75  # share of approaches along the object's middle axis (palm on its side)
    approach_jitter: float = 0.45  # radians of random tilt of a canonical approach direction
    roll_jitter: float = 0.35  # radians of random roll about the approach direction
    offset_m: tuple[float, float] = (0.01, 0.025)  # initial palm distance from the surface, metres
    preshape: tuple[float, float] = (0.1, 0.4)  # initial finger closure, share of the closed pose
    betas_std: float = 0.35  # std of the sampled shape coefficients (kept within +-0.9)
    w_pad: float = 1.0  # attraction of each finger pad's nearest vertex to the surface, per mm
    w_palm: float = 0.5  # attraction of the palm's nearest vertex, per mm
    w_repulse: float = 0.3  # penetration of every vertex beyond the margin, per mm per vertex
    repulse_ramp: float = 6.0  # the repulsion weight grows linearly to this multiple by the last step
    margin_m: float = 0.0015  # vertices are pushed this far out of the surface
    w_intrude: float = 1.0  # object surface inside the hand, per mm depth per cm^2 of object surface (ramped; 0: off)
    intrude_radius_m: float = 0.012  # object points farther than this from every hand vertex are ignored
    intrude_margin_m: float = 0.0005  # object points are pushed this far out of the hand surface
    n_object_points: int = 3000  # object surface samples (area-weighted, seeded) for that term
    intrude_refresh: int = 10  # steps between searches of each object point's nearest hand vertices
    w_limits: float = 50.0  # squared excess over the joint limits, per rad^2
    w_prior: float = 0.3  # squared distance of the finger pose from the closed pose, per rad^2
    w_betas: float = 1.0  # squared drift of betas from their sampled values
    gravity_cone: float = 0.8  # radians: gravity is drawn within this angle of "into the palm"
    max_pd_m: float = 0.003  # rejection: deepest hand vertex inside the object, metres
    max_siv_m3: float | None = 1e-6  # rejection: solid intersection volume (PROTOCOLS.md SIV), m^3; None: skip
    max_sd_m: float | None = 0.02  # rejection: simulation displacement (PROTOCOLS.md SD), metres; None: skip
    min_parts_in_contact: int = 3  # rejection: digits + palm with a vertex within contact_m
    contact_m: float = 0.004  # contact distance of a vertex, metres (HO3D definition)
    max_rounds: int = 5  # resampling rounds before giving up on the missing grasps
    oversample: float = 1.5  # each round optimises this many candidates per missing grasp
    # Speed options (added after the demo split; their defaults make the grasps the demo split was made with):
    normals_refresh: int = 1  # steps between updates of the hand normals that orient the object-into-hand term
    adaptive_oversample: bool = False  # later rounds: missing / (acceptance so far) candidates, not oversample x
    min_acceptance: float = 0.15  # adaptive_oversample: the acceptance rate assumed at the least

    def __post_init__(self) -> None:
        if self.normals_refresh < 1 or not 0 < self.min_acceptance <= 1:
            raise ValueError(f"normals_refresh >= 1 and min_acceptance in (0, 1] expected, got "
                             f"{self.normals_refresh}, {self.min_acceptance}")
        if self.n_steps < 1 or self.max_rounds < 1 or self.oversample < 1:
            raise ValueError(f"n_steps, max_rounds >= 1 and oversample >= 1 expected, got "
                             f"{self.n_steps}, {self.max_rounds}, {self.oversample}")
        if self.n_object_points < 1 or self.intrude_refresh < 1 or not self.intrude_radius_m > 0:
            raise ValueError(f"n_object_points, intrude_refresh >= 1 and intrude_radius_m > 0 expected, got "
                             f"{self.n_object_points}, {self.intrude_refresh}, {self.intrude_radius_m}")


@dataclass(frozen=True, eq=False)
class GraspSet:
    """Accepted grasps of one object, object model frame, MANO conventions of ``HandLayer``.

    axis_angle: (N, 16, 3) float32 radians (row 0: global rotation about the root joint).
    betas: (N, S) float32. transl: (N, 3) float32 metres.
    verts: (N, V, 3) float32 metres. joints: (N, 21, 3) float32 metres (FreiHAND order).
    gravity: (N, 3) float32 unit direction of gravity in the object frame under which the grasp was
    simulated (the dataset's cameras put it along their +y, as the SD protocol expects).
    sd_m: (N,) float32 metres, the SD of each grasp under that gravity (NaN when not simulated).
    checks: the ``GraspCheck`` of each accepted grasp. n_candidates: grasps optimised in total;
    n_rejected: those that failed the checks (accepted surplus beyond ``n`` is dropped, not counted).
    wall_s: seconds spent.
    """

    object_id: str
    axis_angle: np.ndarray
    betas: np.ndarray
    transl: np.ndarray
    verts: np.ndarray
    joints: np.ndarray
    gravity: np.ndarray
    sd_m: np.ndarray
    checks: tuple[GraspCheck, ...]
    n_candidates: int
    n_rejected: int
    wall_s: float

    def __len__(self) -> int:
        return len(self.axis_angle)

    @property
    def rejection_rate(self) -> float:
        return self.n_rejected / max(self.n_candidates, 1)


def _rotation_to(y_dir: np.ndarray, x_hint: np.ndarray) -> np.ndarray:
    """(3, 3) rotation whose columns are the hand's x, y, z axes in the object frame: y along
    ``y_dir`` (the back of the hand faces away from the object), x as close to ``x_hint`` as allowed."""
    y = y_dir / np.linalg.norm(y_dir)
    x = x_hint - (x_hint @ y) * y
    if np.linalg.norm(x) < 1e-6:
        x = np.cross(y, [1.0, 0.0, 0.0] if abs(y[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    return np.stack([x, y, np.cross(x, y)], axis=1)


def _random_unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _tilt(d: np.ndarray, angle: float, rng: np.random.Generator) -> np.ndarray:
    """``d`` turned by ``angle`` radians towards a random perpendicular direction."""
    perp = np.cross(d, _random_unit(rng))
    perp /= np.linalg.norm(perp)
    return np.cos(angle) * d + np.sin(angle) * perp


def _surface_along(sdf: TorchSDF, centre: np.ndarray, d: np.ndarray, reach: float) -> np.ndarray:
    """The outermost point on the ray centre + t d (t in [0, reach]) where the SDF is <= 0."""
    t = np.linspace(0.0, reach, 200)
    pts = torch.as_tensor(centre + t[:, None] * d, dtype=sdf.volume.dtype)[None]
    values = sdf_lookup(sdf, pts)[0].numpy()
    hit = np.flatnonzero(values <= 0.0)
    return centre + t[hit[-1] if len(hit) else int(np.argmin(values))] * d


def _sample_approach(rng, sdf, vertices, regions, basis, n_shape, config):
    """One initial grasp: (rotation (3, 3), palm position (3,), flex (15,), betas (S,))."""
    centre = vertices.mean(axis=0)
    _, _, axes = np.linalg.svd(vertices - centre, full_matrices=False)  # rows: long, middle, short
    if rng.random() < config.canonical_prob:
        d = _tilt(axes[1] * rng.choice([-1.0, 1.0]), config.approach_jitter * rng.random(), rng)
    else:
        d = _random_unit(rng)
    # The hand's z (thumb to little finger) along the long axis: the fingers wrap across the object.
    z_hint = axes[0] * rng.choice([-1.0, 1.0])
    x_hint = np.cross(d, z_hint)
    x_hint = _tilt(x_hint / max(np.linalg.norm(x_hint), 1e-9), config.roll_jitter * rng.random(), rng)
    rot = _rotation_to(d, x_hint)
    reach = float(np.linalg.norm(vertices - centre, axis=1).max()) + 0.01
    surface = _surface_along(sdf, centre, d, reach)
    palm = surface + d * rng.uniform(*config.offset_m)
    flex = basis.closed_flex.numpy() * rng.uniform(*config.preshape)
    betas = np.clip(rng.normal(scale=config.betas_std, size=n_shape), -0.9, 0.9)
    return rot, palm, flex, betas


# Flexion limits (radians) per joint row 0..14 (MANO joints 1..15): base, middle, distal per finger.
_FLEX_LO = torch.tensor([-0.15, 0.0, 0.0] * 4 + [-0.4, -0.2, -0.2])
_FLEX_HI = torch.tensor([1.6, 1.8, 1.3] * 4 + [1.2, 1.0, 1.3])
_SPREAD_MAX = 0.25  # radians of sideways motion of a finger's base joint
_THUMB_LO = torch.tensor([-0.6, -0.9])  # thumb base twist, opposition
_THUMB_HI = torch.tensor([0.6, 0.9])


def _limit_penalty(flex, spread, thumb):
    def excess(x, lo, hi):
        return (torch.relu(lo - x) ** 2 + torch.relu(x - hi) ** 2).sum(dim=-1)

    return (excess(flex, _FLEX_LO.to(flex), _FLEX_HI.to(flex)) + excess(spread, -_SPREAD_MAX, _SPREAD_MAX)
            + excess(thumb, _THUMB_LO.to(thumb), _THUMB_HI.to(thumb)))


_N_CANDIDATES = 8  # nearest hand vertices kept per object point between searches
_REACH_SLACK_M = 0.01  # searches look this far beyond intrude_radius_m: the hand moves between them


@dataclass
class _Surface:
    """Object surface samples for the object-into-hand term, with their current hand-vertex candidates."""

    points: torch.Tensor  # (N, 3) metres, object frame
    area_cm2: float  # object surface each point stands for, cm^2
    hand_faces: torch.Tensor  # (F, 3) int64, the closed hand's outward triangles (for the normals)
    candidates: tuple | None = None  # from hand_candidates, refreshed during the optimisation


@dataclass
class _Batch:
    """Optimisation variables of B grasps (leaf tensors)."""

    rot0: torch.Tensor  # (B, 3, 3) initial rotation, fixed
    drot: torch.Tensor  # (B, 3) axis-angle correction in the hand frame
    palm: torch.Tensor  # (B, 3) palm centre, metres, object frame
    flex: torch.Tensor  # (B, 15)
    spread: torch.Tensor  # (B, 4)
    thumb: torch.Tensor  # (B, 2)
    betas: torch.Tensor  # (B, S)
    betas0: torch.Tensor  # (B, S) sampled values, fixed

    def rotation(self) -> torch.Tensor:
        return self.rot0 @ batch_rodrigues(self.drot)


def _place(layer: HandLayer, basis: PoseBasis, regions: HandRegions, batch: _Batch) -> torch.Tensor:
    """(B, V, 3) hand vertices in the object frame: pose in the hand frame, turned about the palm centre."""
    pose = basis.axis_angle(batch.flex, batch.spread, batch.thumb)
    local = layer(pose, batch.betas).verts
    centre = local[:, regions.palm].mean(dim=1, keepdim=True)
    return (local - centre) @ batch.rotation().transpose(1, 2) + batch.palm[:, None]


def _loss(verts, sdf, surface, regions, basis, batch, config, ramp, normals=None):
    d_mm = sdf_lookup(sdf, verts) * 1000.0
    pads = torch.stack([d_mm[:, torch.as_tensor(p)].min(dim=1).values for p in regions.pads], dim=1)
    palm = d_mm[:, torch.as_tensor(regions.palm)].min(dim=1).values
    attract = config.w_pad * pads.abs().sum(dim=1) + config.w_palm * palm.abs()
    repulse = config.w_repulse * ramp * torch.relu(config.margin_m * 1000.0 - d_mm).sum(dim=1)
    intrude = 0.0
    if config.w_intrude > 0:
        if normals is None:
            with torch.no_grad():  # the normal only orients the test; the gradient acts through the vertex
                normals = vertex_normals(verts, surface.hand_faces)
        intrude_mm = object_intrusion(surface.points, verts, normals, surface.candidates, config.intrude_radius_m,
                                      config.intrude_margin_m) * 1000.0
        intrude = config.w_intrude * ramp * surface.area_cm2 * intrude_mm
    limits = config.w_limits * _limit_penalty(batch.flex, batch.spread, batch.thumb)
    prior = config.w_prior * ((batch.flex - basis.closed_flex) ** 2).sum(dim=1) \
        + config.w_prior * ((batch.thumb - basis.thumb_rest) ** 2).sum(dim=1)
    shape = config.w_betas * ((batch.betas - batch.betas0) ** 2).sum(dim=1)
    return (attract + repulse + intrude + limits + prior + shape).sum()


def _optimise(layer, basis, regions, sdf, surface: _Surface, batch: _Batch, config: GraspSynthConfig) -> None:
    """Adam over the batch's variables in place."""
    opt = torch.optim.Adam([
        {"params": [batch.drot, batch.flex, batch.spread, batch.thumb], "lr": config.lr_pose},
        {"params": [batch.palm], "lr": config.lr_transl},
        {"params": [batch.betas], "lr": config.lr_betas},
    ])
    normals = None
    for step in range(config.n_steps):
        ramp = 1.0 + (config.repulse_ramp - 1.0) * step / max(config.n_steps - 1, 1)
        opt.zero_grad()
        verts = _place(layer, basis, regions, batch)
        if config.w_intrude > 0 and step % config.intrude_refresh == 0:
            surface.candidates = hand_candidates(surface.points, verts, _N_CANDIDATES,
                                                 config.intrude_radius_m + _REACH_SLACK_M)
        if config.w_intrude > 0 and config.normals_refresh > 1 and step % config.normals_refresh == 0:
            with torch.no_grad():  # the hand turns little in a few steps: the normals are reused until the next
                normals = vertex_normals(verts, surface.hand_faces)
        loss = _loss(verts, sdf, surface, regions, basis, batch, config, ramp, normals)
        loss.backward()
        opt.step()


def _layer_params(layer, basis, regions, batch):
    """MANO-convention (axis_angle (B, 16, 3), transl (B, 3)) reproducing ``_place`` with ``layer``."""
    with torch.no_grad():
        placed = _place(layer, basis, regions, batch)
        pose = basis.axis_angle(batch.flex, batch.spread, batch.thumb)
        rotvec = Rotation.from_matrix(batch.rotation().double().numpy()).as_rotvec()
        pose[:, 0] = torch.as_tensor(rotvec, dtype=pose.dtype)
        unshifted = layer(pose, batch.betas).verts
        transl = (placed - unshifted).mean(dim=1)
    return pose, transl


def _new_batch(inits, dtype) -> _Batch:
    rot, palm, flex, betas = (np.stack(x) for x in zip(*inits))
    t = lambda a, grad=True: torch.tensor(a, dtype=dtype, requires_grad=grad)  # noqa: E731
    n = len(inits)
    return _Batch(t(rot, False), t(np.zeros((n, 3))), t(palm), t(flex), t(np.zeros((n, 4))),
                  t(np.zeros((n, 2))), t(betas), t(betas, False))


def synthesize_grasps(object_id: str, n: int, seed: int, config: GraspSynthConfig = GraspSynthConfig(),
                      layer: HandLayer | None = None, library=None) -> GraspSet:
    """Synthesise ``n`` accepted grasps of one object (fewer when ``max_rounds`` runs out).

    Args:
        object_id: an id of the object library.
        n: number of grasps wanted.
        seed: all randomness derives from it and ``object_id``; same inputs, same grasps.
        config: options.
        layer: the hand layer (default the float32 openhand-right).
        library: ``graspeval.assets.objects.ObjectLibrary`` (default the bundled one).

    Returns:
        ``GraspSet`` in the object's model frame.
    """
    if n < 1:
        raise ValueError(f"n: expected >= 1, got {n}")
    start = time.perf_counter()
    layer = layer or HandLayer("openhand-right")
    obj = (library or ObjectLibrary()).get(object_id)
    sdf = load_or_compute_sdf(obj.vertices, obj.faces, SDFConfig()).to_torch(layer.dtype)
    geometry = ObjectGeometry(obj.vertices, obj.faces)
    points, area_m2 = surface_samples(obj.vertices, obj.faces, config.n_object_points, _stable_id(object_id))
    surface = _Surface(torch.as_tensor(points, dtype=layer.dtype), area_m2 * 1e4,
                       torch.as_tensor(np.array(layer.data.faces_closed), dtype=torch.int64))
    regions, basis = hand_regions(layer.data), pose_basis(layer.data, layer.dtype)
    rng = np.random.default_rng([seed, _stable_id(object_id)])
    gravity_rng = np.random.default_rng([seed, _stable_id(object_id), 1])
    kept: list[dict] = []
    n_candidates = n_failed = 0
    with SDSimulator(obj, layer.faces) as simulator:
        for _ in range(config.max_rounds):
            missing = n - len(kept)
            if missing <= 0:
                break
            m = _round_size(missing, n_candidates, n_candidates - n_failed, config)
            batch = _new_batch([_sample_approach(rng, sdf, obj.vertices, regions, basis, layer.n_shape, config)
                                for _ in range(m)], layer.dtype)
            _optimise(layer, basis, regions, sdf, surface, batch, config)
            candidates = _candidates(layer, basis, regions, batch, gravity_rng, config)
            n_candidates += m
            verts = np.stack([c["verts"] for c in candidates]).astype(np.float64)
            checks = check_grasps(verts, geometry, regions, config.contact_m, layer.data.faces_closed,
                                  siv_gate=(config.max_pd_m, config.min_parts_in_contact))
            for cand, check in zip(candidates, checks):
                cand["check"] = check
                if _accept(cand, simulator, config):
                    kept.append(cand)
                else:
                    n_failed += 1
    kept = kept[:n]
    if not kept:
        raise RuntimeError(f"{object_id}: no grasp passed the checks in {n_candidates} candidates")
    stack = lambda k: np.stack([c[k] for c in kept]).astype(np.float32)  # noqa: E731
    return GraspSet(object_id, stack("axis_angle"), stack("betas"), stack("transl"), stack("verts"),
                    stack("joints"), stack("gravity"), stack("sd_m"), tuple(c["check"] for c in kept),
                    n_candidates, n_failed, time.perf_counter() - start)


def _round_size(missing: int, tried: int, passed: int, config: GraspSynthConfig) -> int:
    """Candidates to optimise in the next round: ``oversample`` x missing, or with ``adaptive_oversample`` after
    the first round missing / (the acceptance rate so far, at least ``min_acceptance``) x 1.1."""
    if not config.adaptive_oversample or tried == 0:
        return int(np.ceil(missing * config.oversample))
    rate = max(passed / tried, config.min_acceptance)
    return int(np.ceil(missing / rate * 1.1))


def _candidates(layer, basis, regions, batch, gravity_rng, config) -> list[dict]:
    """The optimised batch as per-grasp dicts of numpy arrays, each with its drawn gravity direction."""
    pose, transl = _layer_params(layer, basis, regions, batch)
    with torch.no_grad():
        out = layer(pose, batch.betas.detach(), transl)
    rot = batch.rotation().detach().double().numpy()
    out_list = []
    for i in range(len(pose)):
        into_palm = rot[i][:, 1]  # the back of the hand's direction: the object rests on the palm
        gravity = _tilt(into_palm, config.gravity_cone * np.sqrt(gravity_rng.random()), gravity_rng)
        out_list.append({"axis_angle": pose[i].numpy(), "betas": batch.betas[i].detach().numpy(),
                         "transl": transl[i].numpy(), "verts": out.verts[i].numpy(),
                         "joints": out.joints[i].numpy(), "gravity": gravity, "sd_m": np.nan})
    return out_list


def _accept(cand: dict, simulator: "SDSimulator", config: GraspSynthConfig) -> bool:
    """PD, SIV and contact first (cheap); the simulation only for grasps that pass them."""
    check = cand["check"]
    if check.pd_m > config.max_pd_m or check.n_parts_in_contact < config.min_parts_in_contact:
        return False
    if config.max_siv_m3 is not None and check.siv_m3 > config.max_siv_m3:
        return False
    if config.max_sd_m is None:
        return True
    cand["sd_m"] = simulator.sd(cand["verts"], cand["gravity"])
    return bool(np.isfinite(cand["sd_m"]) and cand["sd_m"] <= config.max_sd_m)


def _stable_id(text: str) -> int:
    """A process-independent integer for a string (Python's hash() is salted per process)."""
    return zlib.crc32(text.encode())
