"""``graspeval sd``: the simulation alone (SD in pybullet and MuJoCo), resumable, local pool or Dask."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from graspeval.physics.config import SimConfig
from graspeval.physics.simulator import ENGINES, STABLE_THRESHOLD_CM, make_simulator

__all__ = ["SDRunConfig", "run_sd", "parse_engines"]


@dataclass(frozen=True)
class SDRunConfig:
    """Options of one ``graspeval sd`` run; defaults are the ``obman`` protocol with the MuJoCo cross-check."""

    engines: tuple[str, ...] = ENGINES  # "pybullet" gives sd_cm; "mujoco" adds the convex-hand cross-check
    protocol: str = "obman"  # or "obman-vhacd" (pybullet's V-HACD with the reference parameters, cached)
    hand_geometry: str = "concave"  # "convex": screening mode, one hull per hand part
    failure_value_m: float | None = None  # metres (GraspTTA: 0.10); None: a failure has no SD
    stable_threshold_cm: float = STABLE_THRESHOLD_CM  # cross-check: stable when SD < this, cm
    sim: SimConfig = SimConfig()  # engine parameters (its hand_geometry is replaced by the one above)
    workers: int = 1  # worker processes (always child processes: a crash loses only its sample)
    scheduler: str | None = None  # Dask scheduler address; None: local processes
    objects_dir: Path | None = None
    mano_dir: Path | None = None
    cache_dir: Path | None = None  # decompositions (default graspeval.assets.objects.default_cache_dir())
    report: bool = True  # write report.md + report.html (graspeval report DIR rebuilds them)
    skip_invalid: bool = False
    progress: bool = True
    sd_jitter: int = 0  # K extra pybullet runs per sample with the scene translated (graspeval.physics.jitter)
    seed: int = 0  # the jitter offsets' seed


def parse_engines(text: str) -> tuple[str, ...]:
    """'pybullet,mujoco' -> ('pybullet', 'mujoco'); ValueError naming the unknown engine."""
    engines = tuple(e.strip() for e in text.split(",") if e.strip())
    bad = [e for e in engines if e not in ENGINES]
    if bad or not engines:
        raise ValueError(f"--engines: expected a comma-separated subset of {','.join(ENGINES)}, got {text!r}")
    return tuple(dict.fromkeys(engines))


def run_sd(pred_path: str | Path, out_dir: str | Path, config: SDRunConfig = SDRunConfig()) -> dict[str, Any]:
    """Simulate every valid sample of a prediction file; write metrics.json and per_sample.csv in ``out_dir``.

    Results stream into ``out_dir/results.sqlite``: rerunning the same command resumes (a killed run
    loses only the samples in flight). Raises SchemaError for invalid input (unless ``skip_invalid``),
    StoreMismatchError when ``out_dir`` holds a run with other options or inputs.

    Returns:
        the metrics.json document (sd_cm, sd_std_cm, sd_mujoco_cm, sd_engine_agreement, n_sim_failed,
        sd_crosscheck, protocol.simulation; the geometry and accuracy metrics are null).
    """
    from graspeval.assets.hands import load_topology
    from graspeval.evaluate import EvaluateConfig, _jobs, _load_inputs
    from graspeval.files import sha256_file
    from graspeval.report.metrics_json import write_metrics
    from graspeval.runner.jobs import WorkerSpec
    from graspeval.runner.execute import run_jobs
    from graspeval.runner.store import ResultStore

    pred_path = Path(pred_path)
    read = EvaluateConfig(objects_dir=config.objects_dir, mano_dir=config.mano_dir, skip_invalid=config.skip_invalid)
    pred, _, reasons = _load_inputs(pred_path, None, read)
    if pred.kind != "full":
        raise ValueError(f"{pred_path}: a {pred.kind} file: simulation needs a hand mesh and an object")
    simulator = make_simulator(pred.hand_model, config.mano_dir, engines=config.engines, protocol=config.protocol,
                               hand_geometry=config.hand_geometry, failure_value_m=config.failure_value_m,
                               stable_threshold_cm=config.stable_threshold_cm, config=config.sim,
                               cache_dir=config.cache_dir, jitter=config.sd_jitter, seed=config.seed)
    faces = pred.hand_faces if pred.hand_model == "custom" else load_topology(pred.hand_model, config.mano_dir).faces
    jobs = _jobs(pred, None, None, None, set(reasons))
    protocol = {"command": "sd", "hand_model": pred.hand_model, "simulation": simulator.protocol}
    inputs = {"pred": sha256_file(pred_path),
              "objects_dir": None if config.objects_dir is None else str(Path(config.objects_dir).resolve())}
    spec = WorkerSpec(hand_faces=faces, hand_faces_closed=faces, objects_dir=config.objects_dir,
                      simulator=simulator, geometry_metrics=False)
    with ResultStore(out_dir, protocol, inputs) as store:
        run_jobs(jobs, spec, store, config.workers, config.progress, isolated=True, scheduler=config.scheduler)
        wanted = {j.sample_id for j in jobs}
        results = [r for r in store.all_results() if r.sample_id in wanted]
    invalid = [{"sample_id": sid, "reasons": r} for sid, r in reasons.items()]
    object_ids = {str(s): str(o) for s, o in zip(pred.sample_id, pred.object_id)}
    doc = write_metrics(out_dir, results, object_ids, {**protocol, "simulation_status": "on"}, invalid)
    from graspeval.report.rundir import write_sources

    write_sources(out_dir, pred_path, None, config.objects_dir, config.mano_dir)
    if config.report:
        from graspeval.report.run_report import write_report

        write_report(out_dir)
    return doc
