"""Report sections of the metrics beyond SD: six-direction stability, Q1, contact against the truth, diversity."""

from __future__ import annotations

from typing import Any

import numpy as np

from graspeval.physics.stability import DIRECTION_KEYS, DIRECTIONS
from graspeval.report.markdown import Block, Figure, Gallery, Heading, Paragraph, Table, fmt_value
from graspeval.report.plots import grouped_bars_png, histogram_png, scatter_png
from graspeval.report.rundir import RunData

__all__ = ["grasp_blocks"]


def _stability(run: RunData) -> list[Block]:
    protocol = (run.metrics.get("protocol") or {}).get("stability")
    if not protocol:
        return []
    m = run.metrics
    engines = [("pybullet (SD hand)", "")]
    if m.get("stable6_rate_convex_hand") is not None:
        engines.append(("pybullet (convex hand)", "_convex_hand"))
    if "mujoco" in protocol["engines"]:
        engines.append(("MuJoCo (convex hand)", "_mujoco"))
    rates = [[m.get(f"stable6_rate{s}_{k}") for k in DIRECTION_KEYS] for _, s in engines]
    rows = tuple((label, fmt_value(m.get(f"stable6_rate{s}"), ".3f"), fmt_value(m.get(f"stable6_count{s}"), ".2f"),
                  *(fmt_value(r, ".3f") for r in rate)) for (label, s), rate in zip(engines, rates))
    blocks: list[Block] = [
        Heading("Six-direction stability"),
        Paragraph(f"The SD scene with the hand static and gravity in turn along {', '.join(DIRECTIONS)} of the object's "
                  f"model frame, each run from the same start for {protocol['duration_s']:.3f} s; a direction holds when "
                  f"the object moves less than {protocol['threshold_cm']:g} cm, stable6 when all six hold. "
                  "Robot-hand validators (DexGraspNet, GenDexGrasp) squeeze the hand first; a reconstructed hand is "
                  "static, so this is the static version."),
        Table(("engine", "stable6 rate", "mean directions held", *(f"holds {d}" for d in DIRECTIONS)), rows,
              "stability", "rates over the samples whose six runs all succeeded"),
        Figure(grouped_bars_png([f"g {d}" for d in DIRECTIONS], rates, [e for e, _ in engines], "share of samples held",
                                "gravity along the object's model axes", "share of samples held per gravity direction"),
               "stability_directions", "per-direction stability bar chart")]
    agreement = m.get("stable6_agreement") or {}
    names = {"protocol_vs_mujoco": "pybullet (SD hand) vs MuJoCo", "convex_hand_vs_mujoco":
             "pybullet vs MuJoCo, same convex hand", "protocol_vs_convex_hand": "SD hand vs convex hand, pybullet"}
    rows = tuple((names.get(n, n), str(a["n"]), fmt_value(a["stable6"], ".3f"), *(fmt_value(a[k], ".3f")
                                                                                  for k in DIRECTION_KEYS))
                 for n, a in agreement.items())
    if rows:
        blocks.append(Table(("pair", "samples", "stable6 agrees", *(f"{d} agrees" for d in DIRECTIONS)), rows,
                            "stability-agreement", "MuJoCo collides one convex hull per hand part: the convex-hand "
                            "pybullet run separates the engine from the hand's geometry"))
    return blocks


def _q1(run: RunData) -> list[Block]:
    protocol = (run.metrics.get("protocol") or {}).get("q1")
    if not protocol:
        return []
    m = run.metrics
    q1 = list(run.values("q1").values())
    figs = []
    if q1:
        figs.append(Figure(histogram_png(q1, "Q1 (dimensionless; 0: no force closure)", f"Q1: {len(q1)} samples"),
                           "hist_q1", "histogram of Q1"))
    graspit = list(run.values("q1_graspit").values())
    if graspit:
        figs.append(Figure(histogram_png(graspit, "graspit measure (GraspTTA; 0: normals surround the origin)",
                                         f"graspit measure: {len(graspit)} samples"), "hist_q1_graspit",
                           "histogram of the graspit measure"))
    text = (f"Q1 (Ferrari-Canny): friction cones mu {protocol['friction_mu']} with {protocol['cone_edges']} edges, one "
            f"contact per hand part within {1000 * protocol['contact_m']:g} mm of the object or inside it, torques "
            f"divided by the object's radius. Mean Q1 {fmt_value(m.get('q1'), '.4f')}; share in force closure "
            f"(Q1 > 0) {fmt_value(m.get('q1_force_closure'), '.3f')}. The graspit measure is what GanHand and GraspTTA "
            f"report (averaged normals, no cone, no torque): mean {fmt_value(m.get('q1_graspit'), '.3f')} over the "
            f"{m.get('q1_graspit_n')} samples where a finger touches; it is a distance to closure, not Q1.")
    return [Heading("Grasp quality: Q1"), Paragraph(text)] + ([Gallery(tuple(figs))] if figs else [])


def _contact_truth(run: RunData) -> list[Block]:
    if not (run.metrics.get("protocol") or {}).get("contact_truth"):
        return []
    m = run.metrics
    rows = tuple((f"{t} mm", fmt_value(m.get(f"contact_precision{s}"), ".3f"), fmt_value(m.get(f"contact_recall{s}"),
                                                                                         ".3f"),
                  fmt_value(m.get(f"contact_f1{s}"), ".3f")) for t, s in (("4", ""), ("2", "_2mm")))
    blocks: list[Block] = [
        Heading("Contact against the truth"),
        Table(("rule", "precision", "recall", "F1"), rows, "contact-truth",
              "per vertex, both hands' own distances to the object at their own poses; means over samples"),
        Paragraph(f"Contact deviation (ARCTIC): {fmt_value(m.get('contact_dev_mm'), '.2f')} mm, the mean distance of "
                  "the predicted hand vertex to the object vertex of each true contact pair (a true hand vertex within 3 mm of "
                  "its nearest object vertex).")]
    p, r = run.values("contact_precision"), run.values("contact_recall")
    ids = [s for s in p if s in r]
    if ids:
        blocks.append(Figure(scatter_png([r[s] for s in ids], [p[s] for s in ids], "recall @4mm", "precision @4mm",
                                         "contact precision against recall, one point per sample"),
                             "scatter_contact_pr", "contact precision against recall"))
    return blocks


def _diversity(run: RunData) -> list[Block]:
    doc: Any = run.metrics.get("diversity")
    if not doc:
        return []
    m = run.metrics
    text = (f"HALO's diversity of the {doc['n_grasps']} predicted grasps: entropy {fmt_value(m.get('diversity_entropy'), '.3f')} "
            f"(of at most ln {doc['clusters']} = {np.log(doc['clusters']):.3f}), cluster size "
            f"{fmt_value(m.get('diversity_cluster_cm'), '.2f')} cm; k-means with {doc['clusters']} clusters on the "
            f"canonicalised joints, {doc['restarts']} seeded restarts (seed {doc['seed']}).")
    if doc.get("skipped"):
        text = f"Diversity not computed: {doc['skipped']}."
    return [Heading("Grasp diversity"), Paragraph(text)]


def grasp_blocks(run: RunData) -> list[Block]:
    """The sections of the metrics the run asked for (none for a run without them)."""
    return _stability(run) + _q1(run) + _contact_truth(run) + _diversity(run)
