"""Where the time of `graspeval evaluate` goes: CPU per demo sample of each part, the report, and the whole run.

Usage: python scripts/evaluate_cost.py --out DIR [--n 200] [--workers 2] [--write]

Measures, one process, on assets/demo's pred_medium against its ground truth: the SD hook (pybullet protocol,
pybullet on the convex hand, MuJoCo with its hand hulls and MJCF text) part by part, the per-sample job without
simulation (PD, SIV, contact, accuracy), and the report; then the demo split tiled to ``--n`` samples through
`graspeval evaluate --workers W` (wall and CPU of the whole run), and what that gives for 5,000 samples.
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

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "assets" / "demo"
SECTION = "graspeval evaluate: where the time goes"


def _cpu_ms(fn, n: int) -> float:
    """Mean CPU milliseconds of fn(i) over i < n (one warm-up call first)."""
    fn(0)
    start = time.process_time()
    for i in range(n):
        fn(i)
    return 1000.0 * (time.process_time() - start) / n


def sd_parts() -> dict[str, float]:
    """CPU ms per demo sample of each SD part as the SD hook runs it."""
    from graspeval.assets.hands import load_topology
    from graspeval.assets.objects import ObjectLibrary
    from graspeval.io.schema import read_hand_set
    from graspeval.physics.config import object_com_model
    from graspeval.physics.hand_parts import hand_convex_parts
    from graspeval.physics.mujoco_sd import build_mjcf, simulate_mujoco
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

    out = {"SD hook, all three runs": _cpu_ms(lambda i: sim(verts[i], faces, models[i], poses[i]), n)}
    with PybulletSession(sim.config) as protocol, PybulletSession(convex) as convex_session:
        out["pybullet protocol (concave hand)"] = _cpu_ms(lambda i: protocol.simulate(
            *scene(i), object_key=models[i].object_id, object_com=com[models[i].object_id]), n)
        out["pybullet convex hand"] = _cpu_ms(lambda i: convex_session.simulate(
            *scene(i), object_key=models[i].object_id, object_com=com[models[i].object_id],
            hand_labels=sim.hand_labels), n)
    out["MuJoCo (hulls, MJCF, compile, steps)"] = _cpu_ms(lambda i: simulate_mujoco(
        *scene(i), convex, object_com=com[models[i].object_id], hand_labels=sim.hand_labels), n)
    out["  hand hulls (made again for MuJoCo)"] = _cpu_ms(
        lambda i: hand_convex_parts(verts[i], faces, labels=sim.hand_labels), n)
    hulls = [hand_convex_parts(v, faces, labels=sim.hand_labels) for v in verts]
    out["  MJCF text"] = _cpu_ms(lambda i: build_mjcf(hulls[i], parts[models[i].object_id], object_com_model(
        parts[models[i].object_id], com[models[i].object_id]), poses[i], convex), n)
    return out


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


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--n", type=int, default=200)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--write", action="store_true")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    load_before = os.getloadavg()[0]
    parts = sd_parts()
    _tile(args.n, args.out)
    exe = str(Path(sys.executable).parent / "graspeval")
    common = [args.out / "pred_medium.npz", "--gt", args.out / "gt.npz"]
    runs = {}
    for label, extra in (("no simulation, 1 worker", ["--no-sim", "--workers", "1"]),
                         (f"everything, {args.workers} workers", ["--workers", str(args.workers)])):
        run_dir = args.out / label.replace(" ", "_").replace(",", "")
        shutil.rmtree(run_dir, ignore_errors=True)
        runs[label] = _run([exe, "evaluate", *map(str, common), "--out", str(run_dir), *extra])
    report_dir = args.out / f"everything_{args.workers}_workers"
    runs["graspeval report DIR (rebuild)"] = _run([exe, "report", str(report_dir)])
    runs["report of the --no-sim run"] = _run([exe, "report", str(args.out / "no_simulation_1_worker")])
    nosim_wall, nosim_cpu = runs["no simulation, 1 worker"]
    job_cpu = nosim_cpu - runs["report of the --no-sim run"][1]
    report_wall = runs["graspeval report DIR (rebuild)"][0]
    per_sample = (runs[f"everything, {args.workers} workers"][0] - report_wall) / args.n
    sum_cpu = parts["SD hook, all three runs"] + 1000 * job_cpu / args.n
    all_wall, all_cpu = runs[f"everything, {args.workers} workers"]
    rows = "".join(f"| {k} | {v:.1f} |\n" for k, v in parts.items())
    md = (f"CPU per sample, one process, demo pred_medium (105 samples) against its ground truth:\n\n"
          "| part | CPU ms per sample |\n|---|---|\n" + rows
          + f"| job without simulation (PD, SIV, contact, accuracy, reading, storing: the --no-sim run below less "
          f"its report, / {args.n}) | {1000 * job_cpu / args.n:.1f} |\n\n"
          f"The demo split tiled to {args.n} samples: `graspeval evaluate --no-sim`, 1 worker: "
          f"{nosim_wall:.0f} s wall, {nosim_cpu:.0f} s CPU; everything (both engines, the report), {args.workers} "
          f"workers: {all_wall:.0f} s wall, {all_cpu:.0f} s CPU; the report alone (rebuilt): {report_wall:.0f} s wall, "
          f"{runs['graspeval report DIR (rebuild)'][1]:.0f} s CPU. Less the report, {per_sample:.3f} s wall per sample, "
          f"so 5,000 samples would take about {(5000 * per_sample + report_wall) / 60:.1f} min; 8 minutes leave "
          f"{1000 * (480 - report_wall) / 5000:.0f} ms wall per sample, {args.workers * (480 - report_wall) / 5:.0f} ms of CPU with "
          f"{args.workers} workers, against {sum_cpu:.0f} ms now (SD hook + job).\n"
          f"Command: `.venv/bin/python scripts/evaluate_cost.py --out DIR --n {args.n} --workers {args.workers} --write`.\n")
    md += (f"Load average (1 min) {load_before:.1f} before and {os.getloadavg()[0]:.1f} after: wall times are only "
           "meaningful when both are below the number of cores.\n")
    print(md)
    if args.write:
        sys.path.insert(0, str(ROOT / "tests" / "benchmarks"))
        from _report import machine_description, write_section

        write_section(SECTION, f"Machine: {machine_description()}.\n\n{md}")


if __name__ == "__main__":
    main()
