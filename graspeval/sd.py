"""``graspeval sd``: the simulation alone (SD in pybullet and MuJoCo), resumable, local pool or Dask."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from graspeval.assets.hands import load_topology
from graspeval.files import sha256_file
from graspeval.physics.simulator import ENGINES
from graspeval.report.run_outputs import write_run_outputs
from graspeval.runner.evaluation import RunConfig, load_inputs, run_samples, sample_jobs
from graspeval.runner.jobs import WorkerSpec

__all__ = ["SDRunConfig", "run_sd", "parse_engines"]


@dataclass(frozen=True)
class SDRunConfig(RunConfig):
    """Options of one ``graspeval sd`` run: exactly ``RunConfig``'s (the same as ``graspeval evaluate``'s)."""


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
    loses only the samples in flight). Every worker is a child process, so a crash in a native
    library loses only its sample. Raises SchemaError for invalid input (unless ``skip_invalid``),
    StoreMismatchError when ``out_dir`` holds a run with other options or inputs.

    Returns:
        the metrics.json document (sd_cm, sd_std_cm, sd_mujoco_cm, sd_engine_agreement, n_sim_failed,
        sd_crosscheck, protocol.simulation; the geometry and accuracy metrics are null; with
        ``config.stability == "six"`` also stable6_rate and the six-direction keys, protocol.stability).
    """
    pred_path = Path(pred_path)
    inputs = load_inputs(pred_path, None, config)
    pred = inputs.pred
    if pred.kind != "full":
        raise ValueError(f"{pred_path}: a {pred.kind} file: simulation needs a hand mesh and an object")
    simulator = config.simulator(pred.hand_model)
    faces = pred.hand_faces if pred.hand_model == "custom" else load_topology(pred.hand_model, config.mano_dir).faces
    jobs = sample_jobs(pred, None, None, None, set(inputs.reasons))
    protocol = {"command": "sd", "hand_model": pred.hand_model, "simulation": simulator.protocol}
    stability = config.stability_hook(pred.hand_model)  # --directions six; None: the SD alone
    if stability is not None:
        protocol["stability"] = stability.protocol
    hashes = {"pred": sha256_file(pred_path),
              "objects_dir": None if config.objects_dir is None else str(Path(config.objects_dir).resolve())}
    spec = WorkerSpec(hand_faces=faces, hand_faces_closed=faces, objects_dir=config.objects_dir,
                      simulator=simulator, geometry_metrics=False, stability=stability)
    results = run_samples(out_dir, jobs, spec, protocol, hashes, config, isolated=True)
    object_ids = {str(s): str(o) for s, o in zip(pred.sample_id, pred.object_id)}
    return write_run_outputs(out_dir, results, object_ids, {**protocol, "simulation_status": "on"}, inputs.reasons,
                             pred_path, None, config.objects_dir, config.mano_dir, config.report)
