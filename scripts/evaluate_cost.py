"""Where the time of `graspeval evaluate` goes: CPU per demo sample of each part, and whole runs of N samples.

Usage: python scripts/evaluate_cost.py --out DIR [--n 5000] [--workers 2] [--write | --parts-only | --replicates K]

Measures, one process, warm (objects loaded, one warm-up call), on assets/demo's pred_medium against its ground
truth: the SD hook part by part (pybullet protocol, pybullet on the convex hand, MuJoCo: hulls, MJCF text,
compile, steps) and the per-sample job without simulation (PD, SIV, contact, accuracy). Then the demo split
tiled to ``--n`` samples through `graspeval evaluate --workers W` as a user runs it (every metric, the report),
once with both engines and once with ``--engines pybullet``: wall and CPU of each whole run.
With --write, the section "graspeval evaluate: where the time goes" of reports/benchmarks.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from _common import cpu_ms

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "assets" / "demo"
SECTION = "graspeval evaluate: where the time goes"


def sd_parts() -> dict[str, float]:
    """CPU ms per demo sample of each SD part as the SD hook runs it."""
    from graspeval.assets.hands import load_topology
    from graspeval.assets.objects import ObjectLibrary
    from graspeval.io.schema import read_hand_set
    from graspeval.physics.config import object_com_model
    from graspeval.physics.hand_parts import hand_convex_parts
    from graspeval.physics.mujoco_sd import build_mjcf, build_spec, simulate_mujoco, step_model
    from graspeval.physics.pybullet_sd import PybulletSession
    from graspeval.physics.simulator import make_simulator

    hs = read_hand_set(DEMO / "pred_medium.npz")
    faces, library = load_topology(hs.hand_model).faces, ObjectLibrary()
    sim = make_simulator(hs.hand_model)
    models = [library.get(str(o)) for o in hs.object_id]
    parts = {m.object_id: m.convex_parts() for m in models}
    com = {m.object_id: np.asarray(m.vertices, np.float64).mean(axis=0) for m in models}
    convex = dataclasses.replace(sim.config, hand_geometry="convex")
    verts = [np.asarray(v, np.float64) for v in hs.hand_verts]
    poses = [np.asarray(p, np.float64) for p in hs.object_pose]
    n = len(verts)

    def scene(i):
        oid = models[i].object_id
        return verts[i], faces, parts[oid], poses[i]

    out = {"SD hook, all three runs": cpu_ms(lambda i: sim(verts[i], faces, models[i], poses[i]), n)}
    with PybulletSession(sim.config) as protocol, PybulletSession(convex) as convex_session:
        out["pybullet protocol (concave hand)"] = cpu_ms(lambda i: protocol.simulate(
            *scene(i), object_key=models[i].object_id, object_com=com[models[i].object_id]), n)
        out["pybullet convex hand"] = cpu_ms(lambda i: convex_session.simulate(
            *scene(i), object_key=models[i].object_id, object_com=com[models[i].object_id],
            hand_labels=sim.hand_labels), n)
    out["MuJoCo (hulls, MJCF, compile, steps)"] = cpu_ms(lambda i: simulate_mujoco(
        *scene(i), convex, object_com=com[models[i].object_id], hand_labels=sim.hand_labels), n)
    out["  hand hulls (in the SD hook made once for both convex-hand runs)"] = cpu_ms(
        lambda i: hand_convex_parts(verts[i], faces, labels=sim.hand_labels), n)
    hulls = [hand_convex_parts(v, faces, labels=sim.hand_labels) for v in verts]

    def mjcf(i):
        oid = models[i].object_id
        return build_mjcf(hulls[i], parts[oid], object_com_model(parts[oid], com[oid]), poses[i], convex)

    xml = [mjcf(i) for i in range(n)]
    out["  MJCF text"] = cpu_ms(mjcf, n)
    import mujoco

    out["  MuJoCo compile"] = cpu_ms(lambda i: mujoco.MjModel.from_xml_string(xml[i]), n)
    compiled = [mujoco.MjModel.from_xml_string(x) for x in xml]
    out["  MuJoCo steps"] = cpu_ms(lambda i: step_model(compiled[i], convex), n)

    def spec(i):
        oid = models[i].object_id
        return build_spec(hulls[i], parts[oid], object_com_model(parts[oid], com[oid]), poses[i], convex).compile()

    out["  MjSpec built and compiled (compile_scene: instead of MJCF text + compile)"] = cpu_ms(spec, n)
    return out


def jobcpu_ms() -> float:
    """CPU ms per demo sample of the job without simulation (PD, SIV, contact, accuracy), warm, one process."""
    from graspeval import evaluate as ev
    from graspeval.runner.jobs import WorkerSpec, run_job

    config = ev.EvaluateConfig(simulate=False)
    pred, gt, _ = ev._load_inputs(DEMO / "pred_medium.npz", DEMO / "gt.npz", config)
    faces, closed, _, topo = ev._closed_faces(pred, None)
    jobs = ev._jobs(pred, gt, ev._joints(pred, topo), ev._joints(gt, topo), set())
    spec = WorkerSpec(hand_faces=faces, hand_faces_closed=closed)
    for job in jobs:  # every object's geometry built once, as a long run's workers hold them
        run_job(spec, job)
    return cpu_ms(lambda i: run_job(spec, jobs[i]), len(jobs))


def _tile(n: int, out: Path) -> None:
    for name in ("gt", "pred_medium"):
        with np.load(DEMO / f"{name}.npz", allow_pickle=False) as data:
            d = {k: data[k] for k in data.files}
        m = len(d["sample_id"])
        idx = np.arange(n) % m
        tiled = {k: (v[idx] if v.ndim >= 1 and len(v) == m and k != "hand_faces" else v) for k, v in d.items()}
        tiled["sample_id"] = np.array([f"{d['sample_id'][j]}-{i // m}" for i, j in enumerate(idx)])
        np.savez(out / f"{name}.npz", **tiled)


def _run(cmd: list[str]) -> tuple[float, float]:
    """(wall s, CPU s of the command and its children)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.perf_counter() - start, (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)


REPLICATE_SECTION = "graspeval evaluate: the cost of replicated SD"


def replicate_runs(args, load_before: float) -> None:
    """Whole `graspeval evaluate` runs of the tiled demo with single and replicated SD: wall, CPU, per sample."""
    _tile(args.n, args.out)
    exe = str(Path(sys.executable).parent / "graspeval")
    runs = {}
    for k in (0, args.replicates):
        run_dir = args.out / f"k{k}"
        shutil.rmtree(run_dir, ignore_errors=True)
        runs[k] = _run([exe, "evaluate", str(args.out / "pred_medium.npz"), "--gt", str(args.out / "gt.npz"),
                        "--workers", str(args.workers), "--no-progress", "--sd-replicates", str(k),
                        "--out", str(run_dir)])
    cores = os.cpu_count() or 1
    md = (f"The demo split tiled to {args.n:,} samples, `graspeval evaluate PRED --gt GT --workers {args.workers} "
          "--sd-replicates K` (both engines, every metric, the report). Command: `.venv/bin/python "
          f"scripts/evaluate_cost.py --out DIR --n {args.n} --workers {args.workers} --replicates {args.replicates} "
          "--write`.\n\n| K | wall | CPU | CPU per sample | 5,000 samples at this CPU per sample on "
          f"{cores} cores (estimate) |\n|---|---|---|---|---|\n"
          + "".join(f"| {k} | {w / 60:.1f} min ({w:.0f} s) | {c:.0f} s | {1000 * c / args.n:.0f} ms | "
                    f"{5000 * c / args.n / cores / 60:.0f} min |\n" for k, (w, c) in runs.items())
          + f"\nLoad average (1 min) {load_before:.1f} before and {os.getloadavg()[0]:.1f} after: wall times are "
          "only meaningful when both are below the number of cores; the estimate assumes every core busy.\n")
    print(md)
    if args.write:
        from graspeval.report.benchmark_section import machine_description, write_section

        write_section(REPLICATE_SECTION, f"Machine: {machine_description()}.\n\n{md}")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--n", type=int, default=5000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--write", action="store_true")
    parser.add_argument("--parts-only", action="store_true", help="print the CPU per SD part and stop (no whole runs)")
    parser.add_argument("--replicates", type=int, default=None, metavar="K",
                        help="instead: whole runs of --n samples with --sd-replicates 0 and K (both engines), "
                             "written as the section 'graspeval evaluate: the cost of replicated SD'")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    load_before = os.getloadavg()[0]
    if args.replicates is not None:
        return replicate_runs(args, load_before)
    parts = sd_parts()
    if args.parts_only:
        print("".join(f"| {k} | {v:.1f} |\n" for k, v in parts.items()))
        return
    job = jobcpu_ms()
    _tile(args.n, args.out)
    exe = str(Path(sys.executable).parent / "graspeval")
    common = [args.out / "pred_medium.npz", "--gt", args.out / "gt.npz", "--workers", str(args.workers),
              "--no-progress"]
    runs = {}
    for label, extra in (("both engines (default)", []), ("--engines pybullet", ["--engines", "pybullet"])):
        run_dir = args.out / ("both" if not extra else "pybullet")
        shutil.rmtree(run_dir, ignore_errors=True)
        runs[label] = _run([exe, "evaluate", *map(str, common), "--out", str(run_dir), *extra])
    runs["graspeval report DIR (rebuilt)"] = _run([exe, "report", str(args.out / "both")])
    rows = "".join(f"| {k} | {v:.1f} |\n" for k, v in parts.items())
    warm = parts["SD hook, all three runs"] + job
    md = ("CPU per sample, one process, warm, demo pred_medium (105 samples) against its ground truth:\n\n"
          "| part | CPU ms per sample |\n|---|---|\n" + rows
          + f"| job without simulation (PD, SIV, contact, accuracy) | {job:.1f} |\n"
          f"| everything: SD hook + job | {warm:.1f} |\n\n"
          f"The demo split tiled to {args.n:,} samples, `graspeval evaluate PRED --gt GT --workers {args.workers}` "
          "as a user runs it (reading, every metric, both engines unless said, metrics.json, the report):\n\n"
          "| run | wall | CPU | wall per sample |\n|---|---|---|---|\n"
          + "".join(f"| {k} | {w / 60:.1f} min ({w:.0f} s) | {c:.0f} s | {1000 * w / args.n:.0f} ms |\n"
                    for k, (w, c) in runs.items() if not k.startswith("graspeval report"))
          + f"\nThe report alone (`graspeval report DIR`, rebuilt on the first run): "
          f"{runs['graspeval report DIR (rebuilt)'][0]:.0f} s wall.\n"
          f"Command: `.venv/bin/python scripts/evaluate_cost.py --out DIR --n {args.n} --workers {args.workers} --write`.\n")
    md += (f"Load average (1 min) {load_before:.1f} before and {os.getloadavg()[0]:.1f} after: wall times are only "
           "meaningful when both are below the number of cores.\n")
    print(md)
    if args.write:
        from graspeval.report.benchmark_section import machine_description, write_section

        write_section(SECTION, f"Machine: {machine_description()}.\n\n{md}")


if __name__ == "__main__":
    main()
