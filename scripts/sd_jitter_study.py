"""SD's own noise on the demo split: `graspeval sd --sd-jitter K` on its ground truth and a noisy prediction.

Usage: python scripts/sd_jitter_study.py --k 4 --out DIR [--workers 2] [--seed 0] [--protocol obman]

Runs the SD protocol (pybullet only) with K extra runs per sample, the whole scene translated by
sub-millimetre offsets, on assets/demo/gt.npz and assets/demo/pred_medium.npz (resumable, into DIR/<name>),
and writes the per-run noise into reports/benchmarks.md (section "SD noise under sub-millimetre translation").
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FILES = (("demo ground truth", "gt.npz"), ("demo pred_medium", "pred_medium.npz"))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--k", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--protocol", default="obman")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    from graspeval.sd import SDRunConfig, run_sd

    rows, summaries = [], {}
    for label, name in FILES:
        config = SDRunConfig(engines=("pybullet",), protocol=args.protocol, workers=args.workers, progress=False,
                             sd_jitter=args.k, seed=args.seed)
        t0 = time.perf_counter()
        doc = run_sd(ROOT / "assets" / "demo" / name, args.out / Path(name).stem, config)
        wall = time.perf_counter() - t0
        j = doc["sd_jitter"]
        summaries[name] = j
        lo, hi = j["mean_sd_ci95_cm"]
        reps = ", ".join(f"{v:.3f}" for v in j["replicate_mean_sd_cm"] or [])
        rows.append(f"| {label} | {j['n']} | {j['n_flips']} ({j['flip_rate']:.1%}) | {j['mean_sd_cm']:.3f} | "
                    f"[{lo:.3f}, {hi:.3f}] | {j['median_std_cm']:.2g} | {j['max_range_cm']:.2f} | {reps} | {wall:.0f} s |")
    body = ("the current default body construction (since 2026-12-15, commit 04d514b: one compound of the parts in "
            "camera axes and the hand, each read from an OBJ written with %f, Bullet's compound inertia), "
            if args.protocol == "obman" else "")
    md = (f"Protocol `{args.protocol}` (pybullet; {body}reproducible with this script), K = {args.k} extra runs per "
          f"sample, offsets uniform in "
          f"[-0.5, 0.5] mm per axis from seed {args.seed}; the same offsets for every sample.\n"
          f"Command: `.venv/bin/python scripts/sd_jitter_study.py --k {args.k} --seed {args.seed} "
          f"--workers {args.workers} --protocol {args.protocol} --out DIR`.\n\n"
          "| file | samples | verdict flips (2 cm) | mean SD cm | 95 % noise interval cm | median per-sample std cm | "
          "max range cm | mean SD per offset (protocol first) | wall |\n|---|---|---|---|---|---|---|---|---|\n"
          + "\n".join(rows) + "\n\nNoise interval: mean SD +- 1.96 sqrt(sum_i s_i^2) / n, s_i the standard deviation "
          "of sample i over its K + 1 runs; it is the simulation's own noise, not the data set's sampling interval. "
          "The hand's OBJ holds camera-frame coordinates rounded to micrometres (%f), so a translated scene is also a "
          "slightly different hand.\n")
    from graspeval.report.benchmark_section import machine_description, write_section

    write_section("SD noise under sub-millimetre translation", f"Machine: {machine_description()}.\n\n{md}")
    (args.out / "summary.json").write_text(json.dumps(summaries, indent=2) + "\n")
    print(md)


if __name__ == "__main__":
    main()
