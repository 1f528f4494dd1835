"""obman-exact's cost against obman_train's own code, per sample, on the same machine and the same samples.

Usage: python scripts/sd_exact_cost.py --reference OBMAN_TRAIN [--n 30] [--file assets/demo/pred_medium.npz]
           [--e2e 20] [--write]

OBMAN_TRAIN: a checkout (or ``fetch``ed git directory) of hassony2/obman_train; its
mano_train/simulation/simulate.py is loaded unmodified (outside this repository; skvideo stubbed, as no video
is written) and its ``run_simulation`` called with process_sample's arguments, its testVHACD executable call
replaced by pybullet.vhacd with the same parameters (as scripts/sd_exact_study.py's reference runs).

Part 1, one process, samples interleaved, CPU time (``time.process_time``) per sample of: the reference's
``run_simulation``; graspeval's ``simulate_obman_exact`` without a hull cache (cold: V-HACD on every sample)
and with a warm one (the same poses seen before: another method on the same test set, a rerun); pybullet's
V-HACD alone on the same input (the floor of a cold run); every SD compared bit for bit with the reference's.
Part 2 (``--e2e N``): what a user waits for, start-up included: ``graspeval sd PRED --protocol obman-exact
--engines pybullet --workers 1`` on the first N samples (cold cache, then warm) against this script's
reference driver looping run_simulation over the same N samples in its own process.
``--write`` puts the tables into reports/benchmarks.md (section "obman-exact against the reference's cost").
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import io
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
import types
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SECTION = "obman-exact against the reference's cost"
E2E_BASE = 10  # samples of the smaller whole-command run (the report draws the 8 worst samples of each run)


def _simulate_py(reference: Path) -> Path:
    """mano_train/simulation/simulate.py of a checkout or of a bare git directory (git show HEAD:...)."""
    path = reference / "mano_train" / "simulation" / "simulate.py"
    if path.is_file():
        return path
    text = subprocess.run(["git", "--git-dir", str(reference), "show", "HEAD:mano_train/simulation/simulate.py"],
                          check=True, capture_output=True, text=True).stdout
    out = Path(tempfile.mkdtemp(prefix="obman-train-")) / "simulate.py"
    out.write_text(text)
    return out


def load_reference(reference: Path):
    """The reference module, unmodified but for its V-HACD executable call (pybullet.vhacd, same parameters)."""
    import pybullet as p

    from graspeval.physics.vhacd import _quiet_stdout

    for name in ("skvideo", "skvideo.io"):  # imported at the top of simulate.py, used only to write videos
        sys.modules.setdefault(name, types.ModuleType(name))
    sys.modules["skvideo"].io = sys.modules["skvideo.io"]
    spec = importlib.util.spec_from_file_location("obman_train_simulate", _simulate_py(reference))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)

    def vhacd(filename, vhacd_path, resolution=1000, concavity=0.001, planeDownsampling=4,  # noqa: N803
              convexhullDownsampling=4, alpha=0.05, beta=0.0, maxhulls=1024, pca=0, mode=0,  # noqa: N803
              maxNumVerticesPerCH=64, minVolumePerCH=0.0001):  # noqa: N803
        with _quiet_stdout():
            p.vhacd(filename, filename, os.devnull, resolution=resolution, concavity=concavity,
                    planeDownsampling=planeDownsampling, convexhullDownsampling=convexhullDownsampling,
                    alpha=alpha, beta=beta, maxNumVerticesPerCH=maxNumVerticesPerCH, minVolumePerCH=minVolumePerCH)
        return True

    module.vhacd = vhacd
    return module


def _samples(path: Path, n: int):
    from graspeval.assets.hands import load_topology
    from graspeval.assets.objects import ObjectLibrary
    from graspeval.io import read_hand_set

    hs, lib = read_hand_set(path), ObjectLibrary()
    faces = load_topology(hs.hand_model).faces
    for i in range(min(n, len(hs.sample_id))):
        yield (str(hs.sample_id[i]), hs.hand_verts[i].astype(np.float64), faces, lib.get(str(hs.object_id[i])),
               hs.object_pose[i].astype(np.float64))


def reference_sd(ref, hand_verts, faces, model, pose) -> float:
    """run_simulation with process_sample's arguments (its own defaults otherwise), in its own client."""
    import pybullet as p

    posed = model.vertices @ pose[:3, :3].T + pose[:3, 3]
    with contextlib.redirect_stdout(io.StringIO()):
        cid = p.connect(p.DIRECT)
        return float(ref.run_simulation(hand_verts, faces.astype(np.int64), posed, model.faces.astype(np.int64), cid,
                                        simulation_step=1 / 240, object_friction=3, hand_friction=3,
                                        hand_restitution=0, object_restitution=0.5, object_mass=1,
                                        vhacd_resolution=1000, save_video=False))


def per_sample(args) -> dict:
    from graspeval.physics.objfile import write_obj_f
    from graspeval.physics.obman_exact import simulate_obman_exact
    from graspeval.physics.vhacd import run_vhacd_file

    ref = load_reference(args.reference)
    cpu = {"reference": [], "cold": [], "warm": [], "vhacd": []}
    diffs, ids = [], []
    work = Path(tempfile.mkdtemp(prefix="sd-exact-cost-"))
    os.chdir(work)  # the reference writes its temporary OBJ files under ./tmp/objs
    cache = work / "cache"
    for sid, hv, faces, model, pose in _samples(args.file, args.n):
        t = time.process_time()
        expected = reference_sd(ref, hv, faces, model, pose)
        cpu["reference"].append(time.process_time() - t)
        t = time.process_time()
        cold = simulate_obman_exact(hv, faces, model.vertices, model.faces, pose).sd_m
        cpu["cold"].append(time.process_time() - t)
        simulate_obman_exact(hv, faces, model.vertices, model.faces, pose, cache_dir=cache)  # fills the cache
        t = time.process_time()
        warm = simulate_obman_exact(hv, faces, model.vertices, model.faces, pose, cache_dir=cache).sd_m
        cpu["warm"].append(time.process_time() - t)
        posed = model.vertices @ pose[:3, :3].T + pose[:3, 3]
        src = work / "in.obj"
        write_obj_f(src, posed - posed.mean(axis=0), model.faces)
        t = time.process_time()
        run_vhacd_file(src, work / "out.obj", work / "log.txt")
        cpu["vhacd"].append(time.process_time() - t)
        diffs.append(max(abs(cold - expected), abs(warm - expected)))
        ids.append(sid)
    ms = {k: 1000.0 * float(np.mean(v)) for k, v in cpu.items()}
    cache_kb = sum(f.stat().st_size for f in (cache / "obman-exact").iterdir()) / 1000.0 / len(ids)
    return {"n": len(ids), "cpu_ms": ms, "max_abs_diff_m": float(max(diffs)), "cache_kb_per_sample": cache_kb}


def _driver(args) -> None:
    """Reference driver (a separate process): run_simulation over the first N samples, SD per sample to stdout."""
    ref = load_reference(args.reference)
    os.chdir(tempfile.mkdtemp(prefix="obman-train-driver-"))
    out = {sid: reference_sd(ref, hv, faces, model, pose) for sid, hv, faces, model, pose in _samples(args.file, args.e2e)}
    print(json.dumps(out))


def _timed(cmd: list[str], env: dict) -> tuple[float, float, str]:
    """(wall s, CPU s of the child and its children, stdout) of one command."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    proc = subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=ROOT, env=env)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime), proc.stdout


def _e2e_once(args, work: Path, n: int) -> dict:
    """Whole commands on the first n samples: the reference driver, then graspeval with a cold and a warm cache."""
    import csv

    from graspeval.io import read_hand_set, write_hand_set

    hs = read_hand_set(args.file)
    folder = work / f"n{n}"
    folder.mkdir(parents=True, exist_ok=True)
    pred = write_hand_set(folder / "pred.npz", sample_id=hs.sample_id[:n], hand_verts=hs.hand_verts[:n],
                          hand_model=hs.hand_model, object_id=hs.object_id[:n], object_pose=hs.object_pose[:n])
    env = {**os.environ, "UVGRASP_CACHE_DIR": str(folder / "cache")}
    out: dict = {}
    wall, cpu, stdout = _timed([sys.executable, __file__, "--driver", "--reference", str(args.reference),
                                "--file", str(args.file), "--e2e", str(n)], os.environ)
    out["reference"] = {"wall_s": wall, "cpu_s": cpu}
    reference = json.loads(stdout.strip().splitlines()[-1])
    for label in ("cold", "warm"):
        wall, cpu, _ = _timed([str(Path(sys.executable).with_name("graspeval")), "sd", str(pred), "--protocol",
                               "obman-exact", "--engines", "pybullet", "--workers", "1", "--no-progress", "--out",
                               str(folder / label)], env)
        with open(folder / label / "per_sample.csv", newline="") as fh:
            got = {r["sample_id"]: float(r["sd_cm"]) for r in csv.DictReader(fh)}  # graspeval's 100 x sd_m
        out[label] = {"wall_s": wall, "cpu_s": cpu,
                      "max_abs_diff_m": max(abs(got[k] - 100.0 * v) for k, v in reference.items()) / 100.0}
    return out


def end_to_end(args) -> dict:
    """Whole commands on B = E2E_BASE and on N samples: marginal per sample = (T(N) - T(B)) / (N - B), start-up =
    T(B) - B x marginal. B is at least the report's eight worst-sample pictures, so both runs draw as many."""
    work = Path(tempfile.mkdtemp(prefix="sd-exact-e2e-"))
    base, many = _e2e_once(args, work, E2E_BASE), _e2e_once(args, work, args.e2e)
    out: dict = {"n": args.e2e, "base": E2E_BASE}
    for key in ("reference", "cold", "warm"):
        marginal = {u: (many[key][u] - base[key][u]) / (args.e2e - E2E_BASE) for u in ("wall_s", "cpu_s")}
        out[key] = {**many[key], "marginal_wall_s": marginal["wall_s"], "marginal_cpu_s": marginal["cpu_s"],
                    "startup_wall_s": base[key]["wall_s"] - E2E_BASE * marginal["wall_s"],
                    "startup_cpu_s": base[key]["cpu_s"] - E2E_BASE * marginal["cpu_s"]}
    return out


def markdown(part1: dict, part2: dict | None, args) -> str:
    ms = part1["cpu_ms"]
    ref = ms["reference"]
    lines = [f"One process, {part1['n']} samples of `{args.file.relative_to(ROOT) if args.file.is_absolute() else args.file}` "
             "interleaved, CPU ms per sample (`time.process_time`):", "",
             "| run | CPU ms per sample | against the reference |", "|---|---|---|"]
    names = {"reference": "obman_train `run_simulation` (the reference's own code)",
             "cold": "graspeval obman-exact, cold (V-HACD on every sample)",
             "warm": "graspeval obman-exact, warm hull cache (pose seen before)",
             "vhacd": "pybullet V-HACD alone on the same input (a cold run's floor)"}
    for key in ("reference", "cold", "warm", "vhacd"):
        lines.append(f"| {names[key]} | {ms[key]:.0f} | {ms[key] / ref:.2f} x |")
    lines += ["", f"Every SD equal to the reference's: max |difference| {part1['max_abs_diff_m']:.1e} m over cold and "
              f"warm runs. Hull cache: {part1['cache_kb_per_sample']:.1f} kB per sample (zlib)."]
    if part2:
        lines += ["", f"What a user waits for, start-up included: each command on the first {part2['base']} samples and "
                  f"on the first {part2['n']} (one process each, graspeval with one worker and its report); "
                  f"marginal per sample = (T({part2['n']}) - T({part2['base']})) / {part2['n'] - part2['base']}, "
                  f"start-up = T({part2['base']}) - {part2['base']} x marginal:", "",
                  f"| command | wall s, {part2['n']} samples | CPU s | start-up CPU s | marginal CPU s per sample | "
                  "max abs diff to the reference m |", "|---|---|---|---|---|---|"]
        names2 = {"reference": "reference driver (this script `--driver`: imports, then run_simulation per sample)",
                  "cold": "`graspeval sd --protocol obman-exact --engines pybullet --workers 1`, cold cache",
                  "warm": "the same, warm cache (the run repeated)"}
        for key in ("reference", "cold", "warm"):
            e = part2[key]
            diff = "-" if key == "reference" else f"{e['max_abs_diff_m']:.1e}"
            lines.append(f"| {names2[key]} | {e['wall_s']:.1f} | {e['cpu_s']:.1f} | {e['startup_cpu_s']:.1f} | "
                         f"{e['marginal_cpu_s']:.3f} | {diff} |")
    lines += ["", f"Reading: cold (V-HACD on every pose), graspeval's obman-exact costs {ms['cold'] / ref:.2f} x the "
              f"reference's own code per sample; V-HACD alone is {ms['vhacd'] / ref:.2f} x, so a cold run cannot "
              "reach half the reference's cost without another V-HACD (other numbers). With the hull cache warm (a "
              "pose decomposed before: another method on the same test set, a rerun, the rows and replicates of "
              f"`uvmodel benchmark`, which share poses) it costs {ms['warm'] / ref:.2f} x, the same numbers bit for "
              "bit."]
    load = os.getloadavg()[0]
    lines += ["", f"Load average (1 min) at the end: {load:.1f} on {os.cpu_count()} cores (CPU times of interleaved "
              "runs are comparable with each other; wall times only when the load is below the core count).",
              f"Command: `.venv/bin/python scripts/sd_exact_cost.py --reference OBMAN_TRAIN --n {args.n} "
              f"--e2e {args.e2e} --write` (OBMAN_TRAIN: hassony2/obman_train at commit cc9dd72, outside the "
              "repository)."]
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reference", type=Path, required=True, help="hassony2/obman_train checkout or git dir")
    parser.add_argument("--file", type=Path, default=ROOT / "assets" / "demo" / "pred_medium.npz")
    parser.add_argument("--n", type=int, default=30)
    parser.add_argument("--e2e", type=int, default=0, help="also time whole commands on this many samples")
    parser.add_argument("--driver", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--write", action="store_true")
    args = parser.parse_args(argv)
    args.file = args.file.resolve()
    if args.driver:
        _driver(args)
        return
    part1 = per_sample(args)
    if args.e2e and args.e2e <= E2E_BASE:
        parser.error(f"--e2e: expected more than {E2E_BASE} samples, got {args.e2e}")
    part2 = end_to_end(args) if args.e2e else None
    md = markdown(part1, part2, args)
    print(md)
    if args.write:
        from graspeval.report.benchmark_section import machine_description, write_section

        write_section(SECTION, f"Machine: {machine_description()}.\n\n{md}")


if __name__ == "__main__":
    main()
