"""Six-direction stability: the SD scene with gravity in turn along +-x, +-y, +-z of the object's model frame.

DexGraspNet rotates the whole scene so that gravity acts along the six axes of the object frame; GenDexGrasp
applies an acceleration along the same axes and passes a direction when the object moves less than 2 cm.
Here the hand is static (a reconstructed hand does not squeeze), the scene is the SD protocol's, and only
the gravity vector changes between the six runs, each from the same start.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from graspeval.physics.config import SimConfig, SimulationError
from graspeval.physics.hand_parts import hand_convex_parts
from graspeval.physics.mujoco_sd import compile_scene, step_model
from graspeval.physics.pybullet_sd import PybulletSession

__all__ = ["DIRECTIONS", "DIRECTION_KEYS", "STABILITY_ENGINES", "STABLE6_THRESHOLD_CM", "SixDirectionStability",
           "gravity_axes", "stability_fields"]

DIRECTIONS = ("+x", "-x", "+y", "-y", "+z", "-z")
DIRECTION_KEYS = ("px", "nx", "py", "ny", "pz", "nz")  # the per-direction column names' suffixes
STABILITY_ENGINES = ("pybullet", "mujoco")
STABLE6_THRESHOLD_CM = 2.0  # GenDexGrasp: a direction holds when the object moves less than 2 cm
_AXES = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0], [0, 0, 1.0], [0, 0, -1.0]])

# Per worker process: one pybullet session per base configuration (gravity set per run), each object's parts.
_SESSIONS: dict[SimConfig, PybulletSession] = {}
_PARTS: dict[tuple[int, str | None], tuple[Any, list, np.ndarray]] = {}


def gravity_axes(object_pose: np.ndarray) -> np.ndarray:
    """(6, 3) float64 unit gravity directions in the camera frame: +x, -x, +y, -y, +z, -z of the model frame.

    object_pose: (4, 4) object model frame -> camera frame.
    """
    rot = np.asarray(object_pose, dtype=np.float64)[:3, :3]
    return _AXES @ rot.T


def stability_fields(engine_suffix: str = "") -> tuple[str, ...]:
    """The per-sample keys of one engine: stable6, stable6_count and the six displacements (cm)."""
    return (f"stable6{engine_suffix}", f"stable6_count{engine_suffix}",
            *(f"disp6{engine_suffix}_{k}_cm" for k in DIRECTION_KEYS))


def _parts(model: Any, cache_dir: str | None) -> tuple[list, np.ndarray]:
    key = (id(model), cache_dir)
    if key not in _PARTS:  # the model is kept in the value so that its id() is never reused while it lives
        parts = model.convex_parts(None if cache_dir is None else Path(cache_dir))
        _PARTS[key] = (model, parts, np.asarray(model.vertices, dtype=np.float64).mean(axis=0))
    return _PARTS[key][1], _PARTS[key][2]


def _session(config: SimConfig) -> PybulletSession:
    base = dataclasses.replace(config, gravity_axis=(0.0, 1.0, 0.0))
    if base not in _SESSIONS:
        _SESSIONS[base] = PybulletSession(base)
    return _SESSIONS[base]


def _verdict(disp_cm: list[float | None], threshold_cm: float, suffix: str) -> dict[str, Any]:
    out: dict[str, Any] = {f"disp6{suffix}_{k}_cm": d for k, d in zip(DIRECTION_KEYS, disp_cm)}
    if any(d is None for d in disp_cm):
        out[f"stable6{suffix}"] = out[f"stable6_count{suffix}"] = None
    else:
        count = sum(d < threshold_cm for d in disp_cm)
        out[f"stable6{suffix}"] = int(count == 6)
        out[f"stable6_count{suffix}"] = int(count)
    return out


@dataclass(frozen=True, eq=False)
class SixDirectionStability:
    """Picklable per-sample hook (``graspeval.runner.jobs.Simulator``) of the six-direction test.

    pybullet runs the SD protocol's scene (``config.hand_geometry``: the concave hand by default) once per
    direction; MuJoCo compiles the convex-hand scene once and steps it six times with the gravity vector
    changed; as the SD's cross-check, pybullet also runs that convex hand (``_convex_hand``), so the engines are
    compared apart from the hand's geometry. Duration: ``config.n_steps`` x ``config.time_step`` (the SD's 35 x
    1/240 s by default, so the six runs cost six SD runs; GenDexGrasp uses 50 x 1/60 s). Returns
    ``stability_fields()`` (pybullet), ``stability_fields("_convex_hand")`` and ``stability_fields("_mujoco")``
    (with MuJoCo) and ``stable6_error`` (each failed direction's reason, or None).
    """

    config: SimConfig = SimConfig()
    engines: tuple[str, ...] = STABILITY_ENGINES
    hand_labels: np.ndarray | None = field(default=None, repr=False)  # (V,) int hand part per vertex
    threshold_cm: float = STABLE6_THRESHOLD_CM
    cache_dir: str | None = None

    def __post_init__(self) -> None:
        if not self.engines or any(e not in STABILITY_ENGINES for e in self.engines):
            raise ValueError(f"engines: expected a non-empty subset of {STABILITY_ENGINES}, got {self.engines!r}")
        if not self.threshold_cm > 0:
            raise ValueError(f"--stability-threshold: expected > 0 cm, got {self.threshold_cm}")

    @property
    def protocol(self) -> dict[str, Any]:
        """Every parameter that changes a number, for metrics.json ``protocol.stability``."""
        cfg = self.config.to_dict()
        cfg.pop("gravity_axis")
        return {"directions": list(DIRECTIONS), "frame": "object model frame", "engines": list(self.engines),
                "threshold_cm": self.threshold_cm, "duration_s": self.config.n_steps * self.config.time_step,
                "scene": cfg, "hand": "static; pybullet: the SD protocol's hand (hand_geometry), MuJoCo: one convex "
                                      "hull per hand part",
                "source": "DexGraspNet isaac_validator (six gravity directions of the object frame), GenDexGrasp "
                          "(< 2 cm passes); duration: the SD protocol's (obman), so six directions cost six SD runs",
                "note": "static version of the robot-hand validators: the hand does not squeeze first"}

    def _labels(self, n: int) -> np.ndarray | None:
        return self.hand_labels if self.hand_labels is not None and len(self.hand_labels) == n else None

    def _pybullet(self, config: SimConfig, args: tuple, com: np.ndarray, key: Any, axes: np.ndarray,
                  errors: list[str], name: str, hand_parts: list | None = None) -> list:
        session = _session(config)
        labels = self._labels(len(args[0]))
        disp: list[float | None] = []
        for direction, axis in zip(DIRECTIONS, axes):
            # a session reads its config when it resets the world: the gravity of this direction
            session.config = dataclasses.replace(config, gravity_axis=tuple(float(a) for a in axis))
            try:
                disp.append(100.0 * session.simulate(*args, object_key=key, object_com=com, hand_labels=labels,
                                                     hand_parts=hand_parts).sd_m)
            except SimulationError as err:
                errors.append(f"{name} {direction}: {type(err).__name__}: {err}")
                disp.append(None)
        return disp

    def _mujoco(self, args: tuple, com: np.ndarray, axes: np.ndarray, errors: list[str], hulls: list) -> list:
        convex = dataclasses.replace(self.config, hand_geometry="convex")
        labels = self._labels(len(args[0]))
        try:
            model = compile_scene(*args, convex, object_com=com, hand_labels=labels, hand_parts=hulls)
        except SimulationError as err:
            errors.append(f"mujoco: {type(err).__name__}: {err}")
            return [None] * 6
        disp: list[float | None] = []
        for name, axis in zip(DIRECTIONS, axes):
            cfg = dataclasses.replace(convex, gravity_axis=tuple(float(a) for a in axis))
            model.opt.gravity[:] = cfg.gravity_vector
            try:
                start, end, _ = step_model(model, cfg)
                disp.append(100.0 * float(np.linalg.norm(end - start)))
            except SimulationError as err:
                errors.append(f"mujoco {name}: {type(err).__name__}: {err}")
                disp.append(None)
        return disp

    def __call__(self, hand_verts: np.ndarray, hand_faces: np.ndarray, model: Any,
                 object_pose: np.ndarray) -> dict[str, Any]:
        """The six runs of one sample. hand_verts: (V, 3) metres, camera frame; object_pose: (4, 4)."""
        parts, com = _parts(model, self.cache_dir)
        axes = gravity_axes(object_pose)
        args = (hand_verts, hand_faces, parts, object_pose)
        errors: list[str] = []
        out: dict[str, Any] = {}
        key = (model.object_id, id(model))
        if "pybullet" in self.engines:
            out |= _verdict(self._pybullet(self.config, args, com, key, axes, errors, "pybullet"), self.threshold_cm, "")
        if "mujoco" in self.engines:
            hulls = hand_convex_parts(hand_verts, hand_faces, labels=self._labels(len(hand_verts)))
            if self.config.hand_geometry != "convex":  # the same convex hand in pybullet: engine apart from geometry
                convex = dataclasses.replace(self.config, hand_geometry="convex")
                out |= _verdict(self._pybullet(convex, args, com, key, axes, errors, "pybullet convex hand", hulls),
                                self.threshold_cm, "_convex_hand")
            out |= _verdict(self._mujoco(args, com, axes, errors, hulls), self.threshold_cm, "_mujoco")
        out["stable6_error"] = "; ".join(errors) if errors else None
        return out
