"""``graspeval evaluate``: validate inputs, run the per-sample jobs, write metrics.json and per_sample.csv."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from graspeval.files import sha256_file
from graspeval.io.schema import HandSet, Problem, SchemaError
from graspeval.metrics.penetration import PenetrationConfig
from graspeval.report.metrics_json import AUC_ZERO_M
from graspeval.runner.jobs import FSCORE_THRESHOLDS_M, SampleJob, Simulator, WorkerSpec

__all__ = ["EvaluateConfig", "evaluate"]

SIM_UNAVAILABLE = "simulation not available yet in this version; evaluated as --no-sim"


@dataclass(frozen=True)
class EvaluateConfig:
    """Options of one evaluation run (protocol defaults from PROTOCOLS.md)."""

    penetration: PenetrationConfig = PenetrationConfig()
    objects_dir: Path | None = None  # extra or overriding objects
    mano_dir: Path | None = None  # the user's MANO folder (mano-* predictions)
    workers: int = 1  # processes
    skip_invalid: bool = False  # evaluate the valid samples, list the others in metrics.json
    simulate: bool = True  # False: --no-sim
    progress: bool = True  # progress bar on stderr
    report: bool = True  # write report.md + report.html (graspeval report DIR rebuilds them)
    siv_exact: bool = False  # also siv_exact_cm3 by manifold3d booleans (watertight objects only)
    preset: str = "default"  # which metrics the report leads with (graspeval.report.presets)
    sd_jitter: int = 0  # K extra pybullet runs per sample with the scene translated (graspeval.physics.jitter)
    seed: int = 0  # the jitter offsets' seed
    sd_protocol: str = "obman"  # SD protocol: obman | obman-vhacd | obman-exact (graspeval.physics.simulator)
    sd_engines: tuple[str, ...] = ("pybullet", "mujoco")  # pybullet SD and the MuJoCo cross-check (--engines)


def _read(path: Path, config: EvaluateConfig) -> HandSet:
    from graspeval.io import read_hand_set
    from graspeval.io.library import library_validators

    hand_model_verts, known = library_validators(config.objects_dir, config.mano_dir)
    return read_hand_set(path, skip_invalid=config.skip_invalid, hand_model_verts=hand_model_verts,
                         is_known_object=known)


def _closed_faces(hs: HandSet, mano_dir: Path | None) -> tuple[np.ndarray, np.ndarray, dict[str, Any], Any]:
    """(faces, closed faces, protocol entry, topology or None) of the prediction's hand."""
    from graspeval.geometry.capping import boundary_loops, cap_holes

    if hs.hand_model != "custom":
        from graspeval.assets.hands import load_topology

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
        from graspeval.assets.hands import load_topology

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


def _match(pred: HandSet, gt: HandSet) -> tuple[dict[str, list[str]], list[Problem]]:
    """Per-sample reasons that pair prediction and ground truth fails; file-level problems."""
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


def _jobs(pred: HandSet, gt: HandSet | None, pred_joints, gt_joints, skip: set[str]) -> list[SampleJob]:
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
    }


def _load_inputs(pred_path: Path, gt_path: Path | None, config: EvaluateConfig):
    """(pred, gt, invalid reasons); raises SchemaError with every problem unless skipping."""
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
    return pred, gt, reasons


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
    from graspeval.report.metrics_json import write_metrics
    from graspeval.runner.execute import run_jobs
    from graspeval.runner.store import ResultStore

    pred_path, gt_path = Path(pred_path), None if gt_path is None else Path(gt_path)
    from graspeval.report.presets import resolve_preset

    resolve_preset(config.preset)
    pred, gt, reasons = _load_inputs(pred_path, gt_path, config)
    scope = _scope(pred, gt)
    if gt is None and pred.hand_verts is None:
        raise ValueError(f"{pred_path}: a joints-only prediction has nothing to judge without --gt (no mesh, no object)")
    if not config.simulate or "simulation" in scope[1]:
        simulator = None
    elif simulator is None:  # the obman protocol with the MuJoCo cross-check (graspeval sd for options)
        from graspeval.physics.simulator import make_simulator

        simulator = make_simulator(pred.hand_model, config.mano_dir, jitter=config.sd_jitter, seed=config.seed,
                                   protocol=config.sd_protocol, engines=config.sd_engines)
    if scope[0] == "full":
        faces, faces_closed, closed, topo = _closed_faces(pred, config.mano_dir)
    else:  # no penetration, contact or simulation: the mesh's faces are not needed
        faces = faces_closed = np.zeros((0, 3), np.int32)
        closed, topo = {"method": f"none ({scope[0]} evaluation)", "cap_faces": 0}, None
    gt_joints = None if gt is None else _joints(gt, topo, config.mano_dir)
    jobs = _jobs(pred, gt, _joints(pred, topo, config.mano_dir), gt_joints, set(reasons))
    protocol = _protocol(config, pred, closed, gt is not None, simulator, scope)
    inputs = {"pred": sha256_file(pred_path), "gt": None if gt_path is None else sha256_file(gt_path),
              "objects_dir": None if config.objects_dir is None else str(Path(config.objects_dir).resolve())}
    spec = WorkerSpec(hand_faces=faces, hand_faces_closed=faces_closed, penetration=config.penetration,
                      objects_dir=config.objects_dir, simulator=simulator, siv_exact=config.siv_exact)
    with ResultStore(out_dir, {k: v for k, v in protocol.items() if k != "simulation_status"}, inputs) as store:
        run_jobs(jobs, spec, store, config.workers, config.progress)
        wanted = {j.sample_id for j in jobs}
        results = [r for r in store.all_results() if r.sample_id in wanted]
    invalid = [{"sample_id": sid, "reasons": r} for sid, r in reasons.items()]
    object_ids = {str(s): "" if pred.object_id is None else str(pred.object_id[i]) for i, s in enumerate(pred.sample_id)}
    doc = write_metrics(out_dir, results, object_ids, protocol, invalid)
    from graspeval.report.rundir import write_sources

    write_sources(out_dir, pred_path, gt_path, config.objects_dir, config.mano_dir)
    if config.report:
        from graspeval.report.run_report import write_report

        write_report(out_dir)
    return doc
