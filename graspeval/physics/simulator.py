"""The SD hook of the runner: per-sample pybullet SD (protocol), convex-hand pybullet and MuJoCo cross-check."""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from graspeval.assets.hands import load_hand_model
from graspeval.assets.objects import default_cache_dir
from graspeval.geometry.decompose import DecompositionError
from graspeval.physics.config import SimConfig, SimulationError
from graspeval.physics.hand_parts import hand_convex_parts, labels_from_weights
from graspeval.physics.jitter import JITTER_MAX_OFFSET_M, jitter_offsets, sample_jitter, translate_scene
from graspeval.physics.mujoco_config import MUJOCO_CALIBRATION
from graspeval.physics.mujoco_sd import simulate_mujoco
from graspeval.physics.obman_exact import OBMAN_EXACT_NOTE, simulate_obman_exact
from graspeval.physics.pybullet_sd import OBJECT_BODY, PybulletSession
from graspeval.physics.vhacd import VhacdConfig, vhacd_parts

__all__ = [
    "ENGINES",
    "SIMULATION_ERRORS",
    "PROTOCOLS",
    "SCREENING_NOTE",
    "SDSimulator",
    "hand_labels_for",
    "make_simulator",
]

ENGINES = ("pybullet", "mujoco")
# A sample's simulation trouble, recorded in its sim_error; any other exception is a bug and surfaces as one
# (the runner marks the sample an internal error and logs the traceback), as dm_control catches only its own.
SIMULATION_ERRORS = (SimulationError, DecompositionError)
PROTOCOLS = ("obman", "obman-vhacd", "obman-exact")
STABLE_THRESHOLD_CM = 2.0  # PROTOCOLS.md: stable when SD < 2 cm
SCREENING_NOTE = ("screening mode (--hand-geometry convex): the hand is one convex hull per hand part, not the "
                  "protocol's concave mesh; sd_cm is not comparable with published SD numbers. Its agreement with "
                  "the protocol on synthetic grasps: reports/benchmarks.md, 'SD convex-hand screening vs protocol' "
                  "(scripts/sd_convex_study.py)")

SD_STUDY = "reports/benchmarks.md, section 'SD default vs obman-exact' (scripts/sd_exact_study.py)"
# PROTOCOLS.md-style note per protocol, recorded in protocol.simulation.note and shown in the report
SD_PROTOCOL_NOTES = {
    "obman": ("obman (default): each object's committed coacd parts (hulls of at most 64 vertices), no decomposition "
              "per sample; the body built as obman_train builds it ({body}). Per-sample SD differs from the "
              "reference's because the reference decomposes the posed object with V-HACD on every sample; measured "
              "agreement with obman-exact: " + SD_STUDY),
    "obman-vhacd": ("obman-vhacd: pybullet V-HACD with the reference parameters, once per object in its model frame "
                    "(cached), then the body built as in obman ({body})"),
    "obman-exact": None,  # physics.obman_exact.OBMAN_EXACT_NOTE (imported only when used)
}

# Per worker process: one pybullet session per SimConfig, and each object's convex parts, loaded once.
_SESSIONS: dict[SimConfig, Any] = {}
_PARTS: dict[tuple[str, int], tuple[Any, list, np.ndarray]] = {}


def _session(config: SimConfig):
    if config not in _SESSIONS:
        _SESSIONS[config] = PybulletSession(config)
    return _SESSIONS[config]


def _object_parts(model: Any, protocol: str, cache_dir: str | None) -> tuple[list, np.ndarray]:
    """(convex parts, protocol COM = mean of the mesh vertices) of an ObjectModel, once per process.

    ``obman-exact`` decomposes per sample (``physics.obman_exact``); its cross-check uses the default parts.
    """
    protocol = "obman" if protocol == "obman-exact" else protocol
    key = (protocol, id(model))
    if key not in _PARTS:
        if protocol == "obman-vhacd":
            parts = vhacd_parts(model.vertices, model.faces, cache_dir=None if cache_dir is None else Path(cache_dir))
        else:
            parts = model.convex_parts(None if cache_dir is None else Path(cache_dir))
        # the model is kept in the value so that its id() is never reused while the entry lives
        _PARTS[key] = (model, parts, np.asarray(model.vertices, dtype=np.float64).mean(axis=0))
    _, parts, com = _PARTS[key]
    return parts, com


def _reason(engine: str, err: Exception) -> str:
    return f"{engine}: {type(err).__name__}: {err}"


@dataclass(frozen=True, eq=False)
class SDSimulator:
    """Picklable SD hook (``graspeval.runner.jobs.Simulator``): returns sd_cm, sd_convex_hand_cm, sd_mujoco_cm.

    sd_cm: pybullet with ``config.hand_geometry`` (the ``obman`` protocol when "concave").
    sd_convex_hand_cm, sd_mujoco_cm: the cross-check (``"mujoco" in engines``): pybullet and MuJoCo on
    the same convex hand parts. A simulation failure (``SIMULATION_ERRORS``) never raises: each engine's
    typed error is returned in ``sim_error`` ("engine: ErrorType: reason"); any other exception is a bug
    and propagates; with ``failure_value_m`` a failed sd_cm is replaced by
    that value (GraspTTA's 0.10 m) and the error is still returned, so the report counts it.
    With ``jitter`` K > 0 (``--sd-replicates K``) the pybullet run is repeated K times with the whole scene
    translated by sub-millimetre offsets from ``seed`` (``graspeval.physics.jitter``): sd_cm becomes the mean
    over the K + 1 runs, and sd_single_cm (the unperturbed run), sd_jitter_cm (K values), sd_jitter_std_cm,
    sd_jitter_range_cm, sd_verdict_flips and sd_stable_prob are added. K = 0 is the protocol's single run.
    """

    config: SimConfig = SimConfig()
    engines: tuple[str, ...] = ENGINES
    protocol_name: str = "obman"
    hand_labels: np.ndarray | None = field(default=None, repr=False)  # (V,) int hand part per vertex
    failure_value_m: float | None = None  # metres; None: a failed sample has no SD
    stable_threshold_cm: float = STABLE_THRESHOLD_CM  # cross-check: stable when SD < this, cm
    cache_dir: str | None = None  # decomposition cache (default graspeval.assets.objects.default_cache_dir)
    jitter: int = 0  # --sd-jitter K: K extra pybullet runs per sample, the scene translated (physics/jitter.py)
    jitter_max_offset_m: float = JITTER_MAX_OFFSET_M  # per axis, metres
    seed: int = 0  # the jitter offsets' seed

    def __post_init__(self) -> None:
        bad = [e for e in self.engines if e not in ENGINES]
        if bad or not self.engines:
            raise ValueError(f"engines: expected a non-empty subset of {ENGINES}, got {self.engines!r}")
        if self.protocol_name not in PROTOCOLS:
            raise ValueError(f"protocol: expected one of {PROTOCOLS}, got {self.protocol_name!r}")
        if self.failure_value_m is not None and not (np.isfinite(self.failure_value_m) and self.failure_value_m >= 0):
            raise ValueError(f"failure_value: expected a finite value >= 0 in metres, got {self.failure_value_m}")
        jitter_offsets(self.jitter, self.seed, self.jitter_max_offset_m)  # raises ValueError naming the option
        if self.protocol_name == "obman-exact" and self.screening:
            raise ValueError("--protocol obman-exact: reproduces the reference's concave hand, expected "
                             "--hand-geometry concave, got convex")
        if self.jitter and "pybullet" not in self.engines:
            raise ValueError("--sd-jitter: re-runs the pybullet protocol, expected 'pybullet' in --engines, "
                             f"got {','.join(self.engines)}")

    @property
    def screening(self) -> bool:
        """True when sd_cm comes from the convex hand (not the protocol)."""
        return self.config.hand_geometry == "convex"

    @property
    def protocol(self) -> dict[str, Any]:
        """Every parameter that changes a number, for metrics.json ``protocol.simulation``."""
        doc: dict[str, Any] = {"name": self.protocol_name, "engines": list(self.engines),
                               **self.config.to_dict(), "failure_value_m": self.failure_value_m,
                               "stable_threshold_cm": self.stable_threshold_cm,
                               "object_com": "mean of the object mesh vertices",
                               "hand_parts": "dominant skinning weight" if self.hand_labels is not None
                               else "surface clusters (custom hand without weights)"}
        doc["gravity_axis"] = list(doc["gravity_axis"])
        if "mujoco" in self.engines:
            doc["mujoco_calibration"] = MUJOCO_CALIBRATION.where
        doc["mode"] = SCREENING_NOTE if self.screening else "protocol"
        if self.protocol_name == "obman-exact":
            doc["note"] = OBMAN_EXACT_NOTE
            doc["obman_exact"] = {"vhacd": VhacdConfig().to_dict(),
                                  "cross_check_parts": "the default mode's committed coacd parts"}
        else:
            doc["note"] = SD_PROTOCOL_NOTES[self.protocol_name].format(body=OBJECT_BODY)
        if self.jitter:  # only then, so that runs without jitter keep their protocol record
            doc["jitter"] = {"k": self.jitter, "max_offset_m": self.jitter_max_offset_m, "seed": self.seed,
                             "offsets_m": jitter_offsets(self.jitter, self.seed, self.jitter_max_offset_m).tolist(),
                             "what": "whole scene (hand and object) translated by each offset and the pybullet SD "
                                     "re-run; sd_cm is the mean over the unperturbed run and the K re-runs, "
                                     "sd_single_cm the unperturbed run alone"}
        return doc

    def _labels(self, n_verts: int) -> np.ndarray | None:
        if self.hand_labels is None or len(self.hand_labels) != n_verts:
            return None
        return self.hand_labels

    def _jitter(self, sd_cm: float, run, hand_verts: np.ndarray, object_pose: np.ndarray,
                errors: list[str]) -> dict[str, Any]:
        """sd_jitter_* of one sample: ``run(hand_verts, object_pose)`` per offset (physics/jitter.py)."""
        values: list[float | None] = []
        for k, offset in enumerate(jitter_offsets(self.jitter, self.seed, self.jitter_max_offset_m)):
            try:
                values.append(100.0 * run(*translate_scene(hand_verts, object_pose, offset)).sd_m)
            except SIMULATION_ERRORS as err:  # a failed re-run is recorded and left out of the spread
                errors.append(_reason(f"pybullet jitter {k + 1}", err))
                values.append(None)
        return sample_jitter(sd_cm, values, self.stable_threshold_cm)

    def __call__(self, hand_verts: np.ndarray, hand_faces: np.ndarray, model: Any,
                 object_pose: np.ndarray) -> dict[str, Any]:
        """SD of one sample. hand_verts: (V, 3) metres, camera frame; model: ObjectModel; object_pose: (4, 4)."""
        parts, com = _object_parts(model, self.protocol_name, self.cache_dir)
        labels = self._labels(len(hand_verts))
        key = (self.protocol_name, model.object_id, id(model))
        args = (hand_verts, hand_faces, parts, object_pose)
        out: dict[str, Any] = {"sd_cm": None, "sd_convex_hand_cm": None, "sd_mujoco_cm": None}
        errors: list[str] = []
        convex = dataclasses.replace(self.config, hand_geometry="convex")
        runs = []

        def protocol_run(hv: np.ndarray, pose: np.ndarray):
            if self.protocol_name == "obman-exact":
                return simulate_obman_exact(hv, hand_faces, model.vertices, model.faces, pose, self.config,
                                            cache_dir=self.cache_dir or default_cache_dir())
            return _session(self.config).simulate(hv, hand_faces, parts, pose, object_key=key, object_com=com,
                                                  hand_labels=labels)

        if "pybullet" in self.engines:
            runs.append(("sd_cm", "pybullet", lambda: protocol_run(hand_verts, object_pose)))
        if "mujoco" in self.engines:
            # the convex hand, made once for both engines (inside each run's try: a failure is each run's)
            hulls = functools.cache(lambda: hand_convex_parts(hand_verts, hand_faces, labels=labels))
            if not self.screening:
                runs.append(("sd_convex_hand_cm", "pybullet convex hand", lambda: _session(convex).simulate(
                    *args, object_key=key, object_com=com, hand_labels=labels, hand_parts=hulls())))
            runs.append(("sd_mujoco_cm", "mujoco", lambda: simulate_mujoco(
                *args, convex, object_com=com, hand_labels=labels, hand_parts=hulls())))
        for name, engine, run in runs:
            try:
                out[name] = 100.0 * run().sd_m
            except SIMULATION_ERRORS as err:  # every simulation failure is recorded per sample with its reason
                errors.append(_reason(engine, err))
        if self.jitter and out["sd_cm"] is not None:
            out |= self._jitter(out["sd_cm"], protocol_run, hand_verts, object_pose, errors)
        if self.screening and out["sd_cm"] is not None:
            out["sd_convex_hand_cm"] = out["sd_cm"]
        if out["sd_cm"] is None and "pybullet" in self.engines and self.failure_value_m is not None:
            out["sd_cm"] = 100.0 * self.failure_value_m
        out["sim_error"] = "; ".join(errors) if errors else None
        return out


def hand_labels_for(hand_model: str, mano_dir: str | Path | None = None) -> np.ndarray | None:
    """(V,) int64 hand part per vertex by dominant skinning weight; None for a ``custom`` hand."""
    if hand_model == "custom":
        return None
    return labels_from_weights(load_hand_model(hand_model, mano_dir).weights)


def make_simulator(hand_model: str, mano_dir: str | Path | None = None, *, engines=ENGINES,
                   protocol: str = "obman", hand_geometry: str = "concave",
                   failure_value_m: float | None = None, stable_threshold_cm: float = STABLE_THRESHOLD_CM,
                   config: SimConfig = SimConfig(), cache_dir: str | Path | None = None, jitter: int = 0,
                   jitter_max_offset_m: float = JITTER_MAX_OFFSET_M, seed: int = 0) -> SDSimulator:
    """The SD hook for a prediction file's hand model, with the ``obman`` protocol by default."""
    return SDSimulator(config=dataclasses.replace(config, hand_geometry=hand_geometry), engines=tuple(engines),
                       protocol_name=protocol, hand_labels=hand_labels_for(hand_model, mano_dir),
                       failure_value_m=failure_value_m, stable_threshold_cm=float(stable_threshold_cm),
                       cache_dir=None if cache_dir is None else str(cache_dir), jitter=int(jitter),
                       jitter_max_offset_m=float(jitter_max_offset_m), seed=int(seed))
