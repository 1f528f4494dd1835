"""The one evaluation runner of ``evaluate`` and ``sd``: inputs read and paired, per-sample jobs, the results store.

Both commands share ``RunConfig``: its options (workers, Dask scheduler, every SD option) mean the
same in both. What differs is only what each sample computes (``WorkerSpec.geometry_metrics``) and
the protocol record each command writes.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from graspeval.io.library import library_validators
from graspeval.io.schema import HandSet, Problem, SchemaError, read_hand_set
from graspeval.physics.config import SimConfig
from graspeval.physics.simulator import ENGINES, STABLE_THRESHOLD_CM, SDSimulator, hand_labels_for, make_simulator
from graspeval.physics.stability import STABLE6_THRESHOLD_CM, SixDirectionStability
from graspeval.runner.execute import run_jobs
from graspeval.runner.jobs import SampleJob, WorkerSpec
from graspeval.runner.store import ResultStore, StoredResult

__all__ = ["AUTO_SAMPLES_PER_WORKER", "AUTO_WORKERS", "STABILITY_MODES", "Inputs", "RunConfig", "load_inputs",
           "resolve_workers", "run_samples", "sample_jobs"]

STABILITY_MODES = ("off", "six")
AUTO_WORKERS = "auto"  # --workers auto: one process per core this process may use
ERR_WORKERS = "--workers: expected a whole number >= 1 or 'auto', got {value!r}"


AUTO_SAMPLES_PER_WORKER = 16  # auto starts a worker process per 16 samples at most: a spawn costs seconds


def resolve_workers(value: int | str, n_samples: int | None = None) -> int:
    """``'auto'`` -> the cores this process may run on (at most one per ``AUTO_SAMPLES_PER_WORKER`` of
    ``n_samples`` when given, so a handful of samples runs in this process); a number >= 1 as it is;
    ValueError otherwise."""
    if isinstance(value, str) and value.strip().lower() == AUTO_WORKERS:
        try:
            cores = max(1, len(os.sched_getaffinity(0)))
        except AttributeError:  # no sched_getaffinity (macOS)
            cores = max(1, os.cpu_count() or 1)
        return cores if n_samples is None else max(1, min(cores, n_samples // AUTO_SAMPLES_PER_WORKER))
    try:
        n = int(value)
    except (TypeError, ValueError):
        raise ValueError(ERR_WORKERS.format(value=value)) from None
    if n < 1 or (isinstance(value, float) and value != n):
        raise ValueError(ERR_WORKERS.format(value=value))
    return n


@dataclass(frozen=True)
class RunConfig:
    """Options that ``graspeval evaluate`` and ``graspeval sd`` share, with one meaning in both.

    The SD fields are those of ``graspeval.physics.simulator.make_simulator``; their defaults are the
    ``obman`` protocol with the MuJoCo cross-check.
    """

    objects_dir: Path | None = None  # extra or overriding objects
    mano_dir: Path | None = None  # the user's MANO folder (mano-* predictions)
    workers: int | str = 1  # processes, or "auto" (one per core); the numbers do not depend on it
    scheduler: str | None = None  # Dask scheduler address (tcp://host:8786); None: local processes
    skip_invalid: bool = False  # evaluate the valid samples, list the others in metrics.json
    progress: bool = True  # progress bar on stderr
    report: bool = True  # write report.md + report.html (graspeval report DIR rebuilds them)
    engines: tuple[str, ...] = ENGINES  # "pybullet" gives sd_cm; "mujoco" adds the convex-hand cross-check
    protocol: str = "obman"  # SD protocol: obman | obman-vhacd | obman-exact (graspeval.physics.simulator)
    hand_geometry: str = "concave"  # "convex": screening mode, one hull per hand part
    failure_value_m: float | None = None  # metres (GraspTTA: 0.10); None: a failure has no SD
    stable_threshold_cm: float = STABLE_THRESHOLD_CM  # cross-check: stable when SD < this, cm
    sim: SimConfig = SimConfig()  # engine parameters (its hand_geometry is replaced by the one above)
    cache_dir: Path | None = None  # decompositions (default graspeval.assets.objects.default_cache_dir())
    sd_replicates: int = 0  # K extra pybullet runs per sample, the scene translated; sd_cm their mean (physics.jitter)
    seed: int = 0  # the replicate offsets' seed
    stability: str = "off"  # "six": the six-direction test (physics/stability.py) beside SD
    stability_threshold_cm: float = STABLE6_THRESHOLD_CM  # a direction holds when the object moves less, cm
    stability_steps: int | None = None  # steps of each direction's run (sim.time_step each); None: the SD's

    def stability_hook(self, hand_model: str) -> SixDirectionStability | None:
        """The six-direction hook these options describe (``--stability six``), or None when it is off."""
        if self.stability not in STABILITY_MODES:
            raise ValueError(f"--stability: expected one of {', '.join(STABILITY_MODES)}, got {self.stability!r}")
        if self.stability == "off":
            return None
        sim = dataclasses.replace(self.sim, hand_geometry=self.hand_geometry)
        if self.stability_steps is not None:
            if self.stability_steps < 1:
                raise ValueError(f"--stability-steps: expected >= 1, got {self.stability_steps}")
            sim = dataclasses.replace(sim, n_steps=int(self.stability_steps))
        return SixDirectionStability(config=sim, engines=self.engines, hand_labels=hand_labels_for(hand_model, self.mano_dir),
                                     threshold_cm=float(self.stability_threshold_cm),
                                     cache_dir=None if self.cache_dir is None else str(self.cache_dir))

    def simulator(self, hand_model: str) -> SDSimulator:
        """The SD hook these options describe, for a prediction file's hand model."""
        return make_simulator(hand_model, self.mano_dir, engines=self.engines, protocol=self.protocol,
                              hand_geometry=self.hand_geometry, failure_value_m=self.failure_value_m,
                              stable_threshold_cm=self.stable_threshold_cm, config=self.sim,
                              cache_dir=self.cache_dir, jitter=self.sd_replicates, seed=self.seed)


@dataclass(frozen=True)
class Inputs:
    """A run's inputs read and paired: the prediction, the ground truth (or None), the samples left out and why."""

    pred: HandSet
    gt: HandSet | None
    reasons: Mapping[str, list[str]]  # sample_id -> why it is not evaluated


def _read(path: Path, config: RunConfig) -> HandSet:
    hand_model_verts, known = library_validators(config.objects_dir, config.mano_dir)
    return read_hand_set(path, skip_invalid=config.skip_invalid, hand_model_verts=hand_model_verts,
                         is_known_object=known)


def _match(pred: HandSet, gt: HandSet) -> tuple[dict[str, list[str]], list[Problem]]:
    """Per-sample reasons that pairing prediction and ground truth fails; file-level problems."""
    if pred.hand_verts is not None and gt.hand_verts is not None and pred.hand_verts.shape[1] != gt.hand_verts.shape[1]:
        return {}, [Problem(gt.path, "hand_verts", f"expected {pred.hand_verts.shape[1]} vertices per hand "
                            f"(as the prediction), got {gt.hand_verts.shape[1]}")]
    reasons: dict[str, list[str]] = {}
    gidx, pidx = gt.index_of(), pred.index_of()
    for sid, i in pidx.items():
        if sid in gt.invalid:
            reasons.setdefault(sid, []).extend(f"ground truth {r}" for r in gt.invalid[sid])
        elif sid not in gidx:
            reasons.setdefault(sid, []).append(f"sample_id: no ground truth with this id in {gt.path}")
        elif gt.object_id is not None and pred.object_id is not None and \
                str(gt.object_id[gidx[sid]]) != str(pred.object_id[i]):
            reasons.setdefault(sid, []).append(
                f"object_id: expected {gt.object_id[gidx[sid]]!r} (ground truth), got {pred.object_id[i]!r}")
    for sid in gidx:
        if sid not in pidx and sid not in pred.invalid:
            reasons.setdefault(sid, []).append(f"sample_id: ground truth without a prediction in {pred.path}")
    return reasons, []


def load_inputs(pred_path: Path, gt_path: Path | None, config: RunConfig) -> Inputs:
    """Read the prediction (and ground truth) and pair them by sample_id.

    Raises SchemaError with every problem of both files, unless ``config.skip_invalid`` (then the
    invalid and unpaired samples are in ``Inputs.reasons``); file-level problems always raise.
    """
    problems: list[Problem] = []
    pred = gt = None
    for which, path in (("pred", pred_path), ("gt", gt_path)):
        if path is None:
            continue
        try:
            hs = _read(path, config)
        except SchemaError as err:
            problems.extend(err.problems)
            continue
        pred, gt = (hs, gt) if which == "pred" else (pred, hs)
    if problems:
        raise SchemaError(problems)
    reasons: dict[str, list[str]] = {k: list(v) for k, v in pred.invalid.items()}
    if gt is not None:
        pair, file_level = _match(pred, gt)
        if file_level:
            raise SchemaError(file_level)
        if pair and not config.skip_invalid:
            raise SchemaError([Problem(str(pred_path), "sample_id", "; ".join(r), sid) for sid, r in pair.items()])
        for sid, r in pair.items():
            reasons.setdefault(sid, []).extend(r)
    return Inputs(pred, gt, reasons)


def sample_jobs(pred: HandSet, gt: HandSet | None, pred_joints: np.ndarray | None, gt_joints: np.ndarray | None,
                skip: set[str]) -> list[SampleJob]:
    """One job per prediction sample not in ``skip``, with its ground truth when there is one.

    pred_joints, gt_joints: (N, 21, 3) float, metres, camera frame, or None (no joints).
    """
    gidx = gt.index_of() if gt is not None else {}
    jobs = []
    for i, sid in enumerate(str(s) for s in pred.sample_id):
        if sid in skip:
            continue
        g = gidx.get(sid)
        gt_part: dict[str, Any] = {}
        if g is not None:
            gt_part = {"gt_verts": None if gt.hand_verts is None else gt.hand_verts[g],
                       "gt_object_pose": None if gt.object_pose is None else gt.object_pose[g],
                       "gt_joints": None if gt_joints is None else gt_joints[g],
                       "gt_contact": None if gt.contact is None else gt.contact[g]}
        jobs.append(SampleJob(
            position=i, sample_id=sid, object_id=None if pred.object_id is None else str(pred.object_id[i]),
            hand_verts=None if pred.hand_verts is None else pred.hand_verts[i],
            object_pose=None if pred.object_pose is None else pred.object_pose[i],
            hand_joints=None if pred_joints is None else pred_joints[i],
            contact=None if pred.contact is None else pred.contact[i], **gt_part))
    return jobs


def run_samples(out_dir: str | Path, jobs: list[SampleJob], spec: WorkerSpec, protocol: Mapping[str, Any],
                inputs: Mapping[str, Any], config: RunConfig, *, isolated: bool = False) -> list[StoredResult]:
    """Run the jobs not in ``out_dir``'s results store yet (resume) and return every job's stored result.

    ``protocol`` and ``inputs`` identify the run: a store made with others raises StoreMismatchError.
    ``isolated``: even one worker runs in a child process (a crash loses only its sample).
    """
    with ResultStore(out_dir, protocol, inputs) as store:
        workers = resolve_workers(config.workers, len(jobs))
        run_jobs(jobs, spec, store, workers, config.progress, isolated=isolated, scheduler=config.scheduler)
        wanted = {j.sample_id for j in jobs}
        return [r for r in store.all_results() if r.sample_id in wanted]
