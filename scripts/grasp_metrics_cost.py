"""CPU per sample of the metrics beyond SD (issue 24) beside the SD they are judged against.

Usage: python scripts/grasp_metrics_cost.py [--file pred_medium] [--n 20]

One process, warm (objects loaded, one warm-up call per part), on the first ``--n`` samples of assets/demo's
``--file`` against its ground truth, CPU milliseconds per sample (time.process_time, so other load on the
machine does not count): the SD (pybullet protocol; MuJoCo convex hand), the six-direction test (pybullet:
six protocol runs; MuJoCo: one compile, six steppings), Q1, the graspit measure, contact against the truth;
and the diversity of the whole file once. Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from _common import cpu_ms

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "assets" / "demo"


def main() -> None:
    from graspeval.assets.hands import load_topology
    from graspeval.metrics.diversity import diversity
    from graspeval.physics.simulator import hand_labels_for, make_simulator
    from graspeval.physics.stability import SixDirectionStability
    from graspeval.runner.grasp_jobs import GraspSpec, grasp_metrics
    from graspeval.runner.grasp_options import grasp_spec
    from graspeval.assets.objects import ObjectLibrary
    from graspeval.metrics.penetration import ObjectGeometry
    from graspeval.runner.jobs import SampleJob

    ap = argparse.ArgumentParser()
    ap.add_argument("--file", default="pred_medium")
    ap.add_argument("--n", type=int, default=20)
    args = ap.parse_args()
    pred, gt = np.load(DEMO / f"{args.file}.npz"), np.load(DEMO / "gt.npz")
    n = min(args.n, len(pred["sample_id"]))
    faces = load_topology("openhand-right").faces
    labels = hand_labels_for("openhand-right")
    lib, geoms = ObjectLibrary(), {}
    for oid in {str(o) for o in pred["object_id"][:n]}:
        model = lib.get(oid)
        geoms[oid] = (model, ObjectGeometry(model.vertices, model.faces))
    models = [geoms[str(pred["object_id"][i])] for i in range(n)]
    hv = [pred["hand_verts"][i].astype(np.float64) for i in range(n)]
    pose = [pred["object_pose"][i].astype(np.float64) for i in range(n)]
    jobs = [SampleJob(i, str(pred["sample_id"][i]), str(pred["object_id"][i]), hv[i], pose[i],
                      gt_verts=gt["hand_verts"][i], gt_object_pose=gt["object_pose"][i]) for i in range(n)]
    sd_bullet = make_simulator("openhand-right", engines=("pybullet",))
    sd_mujoco = make_simulator("openhand-right", engines=("mujoco",))
    six_bullet = SixDirectionStability(engines=("pybullet",), hand_labels=labels)
    six_mujoco = SixDirectionStability(engines=("mujoco",), hand_labels=labels)
    q1 = grasp_spec(("q1",), "openhand-right", None, False)
    q1_only = GraspSpec(extras=("q1",), hand_labels=labels)
    truth = GraspSpec(extras=("contact_truth",))
    rows = [
        ("SD, pybullet protocol (1 run)", cpu_ms(lambda i: sd_bullet(hv[i], faces, models[i][0], pose[i]), n)),
        ("six directions, pybullet protocol (6 runs)",
         cpu_ms(lambda i: six_bullet(hv[i], faces, models[i][0], pose[i]), n)),
        ("SD cross-check, MuJoCo + pybullet convex hand", cpu_ms(lambda i: sd_mujoco(hv[i], faces, models[i][0], pose[i]), n)),
        ("six directions, cross-check: pybullet convex hand x 6 + MuJoCo (1 compile, 6 steppings)",
         cpu_ms(lambda i: six_mujoco(hv[i], faces, models[i][0], pose[i]), n)),
        ("Q1 + graspit measure", cpu_ms(lambda i: grasp_metrics(q1, jobs[i], models[i][1], faces), n)),
        ("Q1 alone", cpu_ms(lambda i: grasp_metrics(q1_only, jobs[i], models[i][1], faces), n)),
        ("contact P/R/F1 (4, 2 mm) + deviation", cpu_ms(lambda i: grasp_metrics(truth, jobs[i], models[i][1], faces), n)),
    ]
    joints = 100.0 * pred["hand_joints"].astype(np.float64)
    start = time.process_time()
    diversity(joints, seed=0)
    whole = 1000.0 * (time.process_time() - start)
    print(f"| part ({args.file}, {n} samples, CPU ms per sample) | ms |\n|---|---|")
    for name, ms in rows:
        print(f"| {name} | {ms:.1f} |")
    print(f"| diversity of all {len(joints)} grasps, once per run | {whole:.1f} (whole set) |")


if __name__ == "__main__":
    main()
