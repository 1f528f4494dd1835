"""``graspeval evaluate``: validate inputs, run the per-sample jobs, write metrics.json and per_sample.csv."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from graspeval.assets.hands import load_topology
from graspeval.files import sha256_file
from graspeval.geometry.capping import boundary_loops, cap_holes
from graspeval.io.schema import HandSet
from graspeval.metrics.penetration import PenetrationConfig
from graspeval.report.metrics_json import AUC_ZERO_M
from graspeval.report.presets import resolve_preset
from graspeval.report.run_outputs import write_run_outputs
from graspeval.runner.evaluation import RunConfig, load_inputs, run_samples, sample_jobs
from graspeval.runner.grasp_options import diversity_doc, grasp_protocol, grasp_spec
from graspeval.runner.jobs import FSCORE_THRESHOLDS_M, Simulator, WorkerSpec

__all__ = ["EvaluateConfig", "evaluate"]

SIM_UNAVAILABLE = "simulation not available yet in this version; evaluated as --no-sim"


@dataclass(frozen=True)
class EvaluateConfig(RunConfig):
    """Options of one evaluation run (protocol defaults from PROTOCOLS.md); the shared ones in ``RunConfig``."""

    penetration: PenetrationConfig = PenetrationConfig()
    simulate: bool = True  # False: --no-sim
    siv_exact: bool = False  # also siv_exact_cm3 by manifold3d booleans (watertight objects only)
    preset: str = "default"  # which metrics the report leads with (graspeval.report.presets)
    q1: bool = False  # --q1: per-sample Q1 (friction cones) and GraspTTA's graspit measure
    contact_truth: bool = False  # --contact-truth: contact precision / recall / F1 and deviation against the GT
    diversity: bool = False  # --diversity: HALO's entropy and cluster size of the predicted grasps (seeded by seed)

    @property
    def grasp_extras(self) -> tuple[str, ...]:
        """The per-sample grasp metrics asked for (runner/grasp_jobs.py GRASP_EXTRAS)."""
        return tuple(name for name, on in (("q1", self.q1), ("contact_truth", self.contact_truth)) if on)


def _closed_faces(hs: HandSet, mano_dir: Path | None) -> tuple[np.ndarray, np.ndarray, dict[str, Any], Any]:
    """(faces, closed faces, protocol entry, topology or None) of the prediction's hand."""
    if hs.hand_model != "custom":
        topo = load_topology(hs.hand_model, mano_dir)
        return topo.faces, topo.faces_closed, {"method": "topology faces_closed",
                                               "cap_faces": int(len(topo.faces_closed) - len(topo.faces))}, topo
    faces = hs.hand_faces
    if not boundary_loops(faces):
        return faces, faces, {"method": "custom hand, watertight as given", "cap_faces": 0}, None
    closed = cap_holes(hs.hand_verts[0], faces)
    return faces, closed, {"method": "custom hand capped (graspeval.geometry.capping.cap_holes, "
                                     "on the first sample's vertices)",
                           "cap_faces": int(len(closed) - len(faces))}, None


def _joints(hs: HandSet, topo: Any, mano_dir: Path | None = None) -> np.ndarray | None:
    if hs.hand_joints is not None:
        return hs.hand_joints.astype(np.float64)
    if hs.hand_verts is None:
        return None
    if topo is None and hs.kind == "hand-only" and hs.hand_model != "custom":  # no faces loaded: only the regressor
        topo = load_topology(hs.hand_model, mano_dir)
    return None if topo is None else topo.joints_from_vertices(hs.hand_verts)


def _scope(pred: HandSet, gt: HandSet | None) -> tuple[str, dict[str, str]]:
    """The evaluation's kind (``full``, ``hand-only``, ``joints-only``) and why metric groups are skipped."""
    skipped: dict[str, str] = {}
    if pred.hand_verts is None:
        skipped["geometry"] = skipped["simulation"] = "the prediction has joints only (no hand mesh)"
    elif pred.object_id is None:
        skipped["geometry"] = skipped["simulation"] = "no object in the prediction file (hand-only)"
    if gt is not None:
        if pred.hand_verts is None or gt.hand_verts is None:
            which = "prediction" if pred.hand_verts is None else "ground truth"
            skipped["vertex_accuracy"] = f"the {which} has joints only (no vertices)"
    kind = "full" if "geometry" not in skipped else "hand-only" if pred.hand_verts is not None else "joints-only"
    if kind == "hand-only" and "vertex_accuracy" in skipped:
        kind = "joints-only"
    return kind, skipped


def _protocol(config: EvaluateConfig, pred: HandSet, closed: dict[str, Any], with_gt: bool,
              simulator: Simulator | None, scope: tuple[str, dict[str, str]] = ("full", {})) -> dict[str, Any]:
    pen = asdict(config.penetration)
    if simulator is None and "simulation" in scope[1]:
        sim_status = f"skipped: {scope[1]['simulation']}"
    elif simulator is None:
        sim_status = "disabled (--no-sim)" if not config.simulate else SIM_UNAVAILABLE
    else:
        sim_status = "on"
    return {
        **pen,
        "thresholds": {"contact_vertex_m": pen["contact_threshold_m"],
                       "contact_ratio_m": pen["contact_ratio_threshold_m"],
                       "fscore_m": list(FSCORE_THRESHOLDS_M), "auc_range_m": [0.0, 0.05], "auc_steps": 100,
                       "auc_zero_m": AUC_ZERO_M},
        "accuracy": None if not with_gt else {
            "fscore_alignment": "procrustes", "auc_alignment": "procrustes",
            "fscore_unaligned": "f5_unaligned, f15_unaligned: no alignment",
            "auc_variants": "auc_unaligned: none; auc_rr: wrist subtracted; auc_st: HO3D align_sc_tr "
                            "(scale from wrist -> middle MCP, wrist moved onto the true wrist)",
            "joints": "from the file" if pred.hand_joints is not None else "regressed from vertices"},
        "contact_iou": None if not with_gt else (
            "per vertex; predicted contact from the prediction's 'contact' key, else its own distances "
            "(<= contact_vertex_m); true contact from the ground truth's 'contact' key, else the true hand's "
            "distances to the object at its true pose"),
        "siv_exact": ("manifold3d boolean intersection of the closed hand and the object (watertight objects; "
                      "null otherwise)") if config.siv_exact else None,
        "hand_model": pred.hand_model,
        "closed_hand": closed,
        "simulation": None if simulator is None else getattr(simulator, "protocol", {"simulator": repr(simulator)}),
        "simulation_status": sim_status,
        "evaluation": scope[0],
        "skipped": dict(scope[1]),
        "preset": config.preset,
    } | _extra_protocol(config, pred, scope)


def _extra_protocol(config: EvaluateConfig, pred: HandSet, scope: tuple[str, dict[str, str]]) -> dict[str, Any]:
    """Protocol entries of the metrics beyond the paper's, only when asked (other runs keep their record)."""
    out: dict[str, Any] = {}
    if scope[0] == "full":
        out |= grasp_protocol(config.grasp_extras, pred.hand_model)
    if config.simulate and "simulation" not in scope[1] and config.stability != "off":
        out["stability"] = config.stability_hook(pred.hand_model).protocol
    return out


def evaluate(pred_path: str | Path, out_dir: str | Path, gt_path: str | Path | None = None,
             config: EvaluateConfig = EvaluateConfig(), simulator: Simulator | None = None) -> dict[str, Any]:
    """Evaluate a prediction file (schema v1), optionally against ground truth matched by sample_id.

    Nothing is written when the inputs are invalid (``SchemaError`` lists every problem) unless
    ``config.skip_invalid``. Results stream into ``out_dir/results.sqlite``, so a rerun into the
    same folder resumes (``StoreMismatchError`` when protocol or inputs differ).

    Args:
        pred_path: predictions. gt_path: ground truth, or None for plausibility only.
        out_dir: the run's folder (metrics.json, per_sample.csv, results.sqlite).
        config: options. simulator: the SD hook (see ``graspeval.runner.jobs.Simulator``); None: off.

    Returns:
        the metrics.json document.
    """
    pred_path, gt_path = Path(pred_path), None if gt_path is None else Path(gt_path)
    resolve_preset(config.preset)
    if config.stability != "off" and not config.simulate:
        raise ValueError("--stability six: the six-direction test runs the simulation, expected no --no-sim")
    if config.contact_truth and gt_path is None:
        raise ValueError("--contact-truth: compares the contact with the ground truth, expected --gt")
    inputs = load_inputs(pred_path, gt_path, config)
    pred, gt, reasons = inputs.pred, inputs.gt, inputs.reasons
    scope = _scope(pred, gt)
    if gt is None and pred.hand_verts is None:
        raise ValueError(f"{pred_path}: a joints-only prediction has nothing to judge without --gt (no mesh, no object)")
    if not config.simulate or "simulation" in scope[1]:
        simulator = None
    elif simulator is None:  # the SD options of the config (default: obman with the MuJoCo cross-check)
        simulator = config.simulator(pred.hand_model)
    if scope[0] == "full":
        faces, faces_closed, closed, topo = _closed_faces(pred, config.mano_dir)
    else:  # no penetration, contact or simulation: the mesh's faces are not needed
        faces = faces_closed = np.zeros((0, 3), np.int32)
        closed, topo = {"method": f"none ({scope[0]} evaluation)", "cap_faces": 0}, None
    gt_joints = None if gt is None else _joints(gt, topo, config.mano_dir)
    jobs = sample_jobs(pred, gt, _joints(pred, topo, config.mano_dir), gt_joints, set(reasons))
    protocol = _protocol(config, pred, closed, gt is not None, simulator, scope)
    hashes = {"pred": sha256_file(pred_path), "gt": None if gt_path is None else sha256_file(gt_path),
              "objects_dir": None if config.objects_dir is None else str(Path(config.objects_dir).resolve())}
    full = scope[0] == "full"
    stability = config.stability_hook(pred.hand_model) if simulator is not None else None
    spec = WorkerSpec(hand_faces=faces, hand_faces_closed=faces_closed, penetration=config.penetration,
                      objects_dir=config.objects_dir, simulator=simulator, siv_exact=config.siv_exact,
                      grasp=grasp_spec(config.grasp_extras if full else (), pred.hand_model, config.mano_dir,
                                       config.penetration.contact_include_inside),
                      stability=stability)
    results = run_samples(out_dir, jobs, spec, {k: v for k, v in protocol.items() if k != "simulation_status"},
                          hashes, config)
    object_ids = {str(s): "" if pred.object_id is None else str(pred.object_id[i]) for i, s in enumerate(pred.sample_id)}
    extra = None
    if config.diversity:
        evaluated = {r.sample_id for r in results if r.status == "ok"}
        joints = [j.hand_joints for j in jobs if j.sample_id in evaluated and j.hand_joints is not None]
        extra = diversity_doc(np.asarray(joints) if joints else None, pred.hand_model, config.seed)
    return write_run_outputs(out_dir, results, object_ids, protocol, reasons, pred_path, gt_path, config.objects_dir,
                             config.mano_dir, config.report, extra)
