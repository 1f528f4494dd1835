"""Convex-hand screening vs the obman protocol on synthetic grasps: stable/unstable agreement and SD distance.

Usage: python scripts/sd_convex_study.py --n 1000 --out reports/sd_convex_study [--workers 2] [--seed 0]

Synthesises grasps (uvmodel.data.grasps) on several objects, writes them as a schema v1 prediction file
in camera frames whose +y is each grasp's gravity, runs ``graspeval sd`` (protocol concave hand, convex
hand in pybullet and MuJoCo) into OUT/run (resumable), and writes the agreement of the convex hand with
the protocol into reports/benchmarks.md (section "SD convex-hand screening vs protocol").
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from _common import OBJECTS, write_grasp_file  # scripts/ is sys.path[0] when a script runs

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=ROOT / "reports" / "sd_convex_study")
    args = parser.parse_args(argv)
    from graspeval.physics.mujoco_config import MujocoConfig
    from graspeval.sd import SDRunConfig, run_sd

    args.out.mkdir(parents=True, exist_ok=True)
    pred = args.out / "grasps.npz"
    if not pred.is_file():
        write_grasp_file(pred, args.n, args.seed)
    t0 = time.perf_counter()
    doc = run_sd(pred, args.out / "run", SDRunConfig(workers=args.workers, progress=False))
    wall = time.perf_counter() - t0
    geo = doc["sd_crosscheck"]["pairs"]["geometry"]
    eng = doc["sd_crosscheck"]["pairs"]["protocol_vs_mujoco"]
    md = (f"{doc['n_samples']} synthetic grasps (uvmodel.data.grasps, seed {args.seed}) on {', '.join(OBJECTS)}; "
          f"gravity along each grasp's own direction; grasps synthesised without the SD rejection rule, so "
          f"stable and unstable ones both occur. SD protocol mean {doc['sd_cm']:.2f} cm. Both pybullet runs use the "
          "current default `obman` body construction (since 2026-12-15, commit 04d514b: one compound in camera axes "
          "read from a %f OBJ, Bullet's compound inertia), MuJoCo the same body with the calibrated `MujocoConfig` "
          f"(`{MujocoConfig()}`).\n"
          f"Command: `.venv/bin/python scripts/sd_convex_study.py --n {args.n} --seed {args.seed} "
          f"--workers {args.workers} --out DIR` (resumable; grasp synthesis dominates the time).\n\n"
          "| pair | n | stable/unstable agreement (2 cm) | Pearson r | mean abs diff cm | max abs diff cm |\n"
          "|---|---|---|---|---|---|\n")
    for name, p in (("convex hand vs protocol (pybullet)", geo), ("MuJoCo convex vs protocol", eng)):
        md += (f"| {name} | {p['n']} | {p['agreement_rate']:.3f} | {p['pearson_r']:.3f} | "
               f"{p['mean_abs_diff_cm']:.2f} | {p['max_abs_diff_cm']:.2f} |\n")
    md += f"\nSimulation failures: {doc['n_sim_failed']}. Wall time of the SD run: {wall:.0f} s ({args.workers} workers).\n"
    from graspeval.report.benchmark_section import machine_description, write_section

    write_section("SD convex-hand screening vs protocol", f"Machine: {machine_description()}.\n\n{md}")
    (args.out / "summary.json").write_text(json.dumps(doc["sd_crosscheck"], indent=2) + "\n")
    print(md)


if __name__ == "__main__":
    main()
