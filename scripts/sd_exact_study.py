"""The default SD mode (cached coacd parts) against obman-exact, and obman-exact against the reference's own code.

Usage: python scripts/sd_exact_study.py --out DIR [--synthetic 504] [--seed 3] [--workers 2]
           [--reference gt=REF_GT.json --reference pred_medium=REF_PRED.json] [--vhacd] [--translate-mm 1.5]
           [--sets gt,pred_medium,synthetic] [--write]

Runs ``graspeval sd --engines pybullet`` in ``--protocol obman`` (default) and ``--protocol obman-exact`` on the
demo ground truth, demo pred_medium and ``--synthetic`` grasps synthesised without the SD rejection rule
(scripts/sd_convex_study.py's generator, per-object files, resumable), each run into DIR/<set>/<protocol>
(resumable). ``--vhacd`` adds ``obman-vhacd`` (V-HACD once per object in its model frame, cached): the same
decomposition algorithm and parameters as obman-exact but not per pose, which separates "cached parts" from
"coacd instead of V-HACD". ``--translate-mm D`` also runs both modes on the same file with the whole scene
translated by D mm along (1, 1, 1)/sqrt(3): physics is translation-invariant, so that pair is each mode's
own noise floor (for obman-exact only V-HACD's voxel grid moves). ``--reference SET=JSON`` compares obman-exact with obman_train's own
``run_simulation`` run on the same samples (JSON: sample_id -> {"sd_cm": ...}; the reference code is not in
this repository: fetch hassony2/obman_train and call its run_simulation with process_sample's arguments,
V-HACD through pybullet.vhacd). ``--write`` puts the table into reports/benchmarks.md
(section "SD default vs obman-exact").
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SECTION = "SD default vs obman-exact"
THRESHOLD_CM = 2.0
EXACT_TOL_CM = 1e-4


def _sd(run_dir: Path) -> dict[str, float]:
    import csv

    with open(run_dir / "per_sample.csv", newline="") as fh:
        return {row["sample_id"]: float(row["sd_cm"]) for row in csv.DictReader(fh) if row.get("sd_cm")}


def pair_stats(a: dict[str, float], b: dict[str, float]) -> dict[str, float]:
    """Agreement of b with a over their common samples: stable/unstable (2 cm), Pearson r, means, |diff|."""
    ids = sorted(set(a) & set(b))
    x, y = np.array([a[i] for i in ids]), np.array([b[i] for i in ids])
    diff = np.abs(x - y)
    return {"n": len(ids), "agreement": float(np.mean((x < THRESHOLD_CM) == (y < THRESHOLD_CM))),
            "pearson_r": float(np.corrcoef(x, y)[0, 1]), "mean_a_cm": float(x.mean()), "mean_b_cm": float(y.mean()),
            "mean_rel_diff": float((y.mean() - x.mean()) / x.mean()), "median_abs_diff_cm": float(np.median(diff)),
            "within_tol": float(np.mean(diff <= EXACT_TOL_CM)), "max_abs_diff_cm": float(diff.max())}


def _run(pred: Path, out: Path, protocol: str, workers: int) -> tuple[dict[str, float], float]:
    from graspeval.sd import SDRunConfig, run_sd

    t0 = time.perf_counter()
    run_sd(pred, out, SDRunConfig(engines=("pybullet",), protocol=protocol, workers=workers, progress=False,
                                  report=False))
    return _sd(out), time.perf_counter() - t0


def translated_file(src: Path, dst: Path, offset_m: np.ndarray) -> Path:
    """``src`` with every hand vertex and object pose translated by ``offset_m`` (3,) metres."""
    from graspeval.io import read_hand_set, write_hand_set

    hs = read_hand_set(src)
    pose = hs.object_pose.astype(np.float64).copy()
    pose[:, :3, 3] += offset_m
    extra = {} if hs.hand_faces is None else {"hand_faces": hs.hand_faces}
    return write_hand_set(dst, sample_id=hs.sample_id, hand_verts=(hs.hand_verts.astype(np.float64) + offset_m)
                          .astype(np.float32), hand_model=hs.hand_model, object_id=hs.object_id,
                          object_pose=pose.astype(np.float32), **extra)


def _row(name: str, s: dict[str, float]) -> str:
    return (f"| {name} | {s['n']} | {100 * s['agreement']:.1f} % | {s['pearson_r']:.3f} | {s['mean_a_cm']:.3f} | "
            f"{s['mean_b_cm']:.3f} | {100 * s['mean_rel_diff']:+.1f} % | {s['median_abs_diff_cm']:.4f} |")


def _limits(results: dict, labels: dict) -> str:
    """The reading of the table, with its numbers: what separates the cached default from obman-exact."""
    out = []
    for name, e in results.items():
        parts = [f"default r {e['default_vs_exact']['pearson_r']:.2f}, mean "
                 f"{100 * e['default_vs_exact']['mean_rel_diff']:+.1f} %"]
        if "vhacd_vs_exact" in e:
            parts.append(f"per-object cached V-HACD (the reference's algorithm and parameters, decomposed once in "
                         f"the model frame) r {e['vhacd_vs_exact']['pearson_r']:.2f}, mean "
                         f"{100 * e['vhacd_vs_exact']['mean_rel_diff']:+.1f} %")
        if "exact_vs_moved" in e:
            parts.append(f"obman-exact against itself with the scene translated r {e['exact_vs_moved']['pearson_r']:.2f}, "
                         f"agreement {100 * e['exact_vs_moved']['agreement']:.1f} %; the default against itself "
                         f"translated r {e['default_vs_moved']['pearson_r']:.2f}, agreement "
                         f"{100 * e['default_vs_moved']['agreement']:.1f} %")
        out.append(f"{labels[name]}: " + "; ".join(parts))
    return ("; ".join(out) + ". The default and obman-exact simulate the same body and engine settings; what "
            "differs is the hulls: coacd's follow the surface (within about 1.3 mm), the reference's V-HACD at "
            "resolution 1000 (about 10 voxels per axis) is coarser and is made in each pose's axes. A cached mode "
            "cannot be expected to agree with obman-exact better than obman-exact agrees with itself when the scene "
            "is translated (only its voxel grid moves), and the cached V-HACD rows show that the reference's own algorithm and parameters, "
            "decomposed once per object instead of per pose, do not close the per-sample gap either.")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--synthetic", type=int, default=504, help="synthetic grasps (0: demo only)")
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--reference", action="append", default=[], help="SET=JSON of the reference's SD per sample")
    parser.add_argument("--reference-commit", default="", help="obman_train commit the reference JSONs came from")
    parser.add_argument("--vhacd", action="store_true", help="also obman-vhacd (per-object V-HACD, cached)")
    parser.add_argument("--translate-mm", type=float, default=0.0, help="also run on the scene translated by this")
    parser.add_argument("--sets", default="gt,pred_medium,synthetic")
    parser.add_argument("--write", action="store_true", help="write the section of reports/benchmarks.md")
    args = parser.parse_args(argv)
    from _common import OBJECTS, write_grasp_file  # scripts/ is sys.path[0] when a script runs

    args.out.mkdir(parents=True, exist_ok=True)
    files = {"gt": ROOT / "assets/demo/gt.npz", "pred_medium": ROOT / "assets/demo/pred_medium.npz"}
    if args.synthetic:
        syn = args.out / "synthetic" / "grasps.npz"
        syn.parent.mkdir(parents=True, exist_ok=True)
        if not syn.is_file():
            write_grasp_file(syn, args.synthetic, args.seed)
        files["synthetic"] = syn
    refs = dict(item.split("=", 1) for item in args.reference)
    protocols = ["obman", "obman-exact"] + (["obman-vhacd"] if args.vhacd else [])
    results: dict = {}
    for name in [s for s in args.sets.split(",") if s in files]:
        runs, walls = {}, {}
        for protocol in protocols:
            runs[protocol], walls[protocol] = _run(files[name], args.out / name / protocol, protocol, args.workers)
            print(f"{name} {protocol}: {len(runs[protocol])} samples, {walls[protocol]:.0f} s", flush=True)
        entry = {"default_vs_exact": pair_stats(runs["obman-exact"], runs["obman"]), "wall_s": walls}
        if args.translate_mm:
            moved = translated_file(files[name], args.out / name / f"moved-{args.translate_mm:g}mm.npz",
                                    np.full(3, args.translate_mm / 1000.0 / np.sqrt(3.0)))
            for protocol in ("obman", "obman-exact"):
                tag = f"{protocol}-moved"
                runs[tag], walls[tag] = _run(moved, args.out / name / tag, protocol, args.workers)
                print(f"{name} {tag}: {len(runs[tag])} samples, {walls[tag]:.0f} s", flush=True)
            entry["exact_vs_moved"] = pair_stats(runs["obman-exact"], runs["obman-exact-moved"])
            entry["default_vs_moved"] = pair_stats(runs["obman"], runs["obman-moved"])
        if args.vhacd:
            entry["vhacd_vs_exact"] = pair_stats(runs["obman-exact"], runs["obman-vhacd"])
        if name in refs:
            ref = {k: float(v["sd_cm"]) for k, v in json.loads(Path(refs[name]).read_text()).items()}
            entry["exact_vs_reference"] = pair_stats(ref, runs["obman-exact"])
            entry["default_vs_reference"] = pair_stats(ref, runs["obman"])
        results[name] = entry
        print(json.dumps(entry, indent=1), flush=True)
    (args.out / "summary.json").write_text(json.dumps(results, indent=2) + "\n")
    md = _markdown(results, args, OBJECTS)
    print(md)
    if args.write:
        from graspeval.report.benchmark_section import machine_description, write_section

        write_section(SECTION, f"Machine: {machine_description()}.\n\n{md}")


def _markdown(results: dict, args, objects) -> str:
    labels = {"gt": "demo ground truth", "pred_medium": "demo pred_medium",
              "synthetic": f"{args.synthetic} synthetic grasps, no SD rejection (seed {args.seed})"}
    lines = ["Pairs: a = first mode named, b = second; agreement = same stable/unstable verdict at 2 cm; "
             "mean diff = (mean b - mean a) / mean a.", "",
             "| set / pair (a vs b) | n | agreement | Pearson r | mean SD a cm | mean SD b cm | mean diff | "
             "median abs diff cm |", "|---|---|---|---|---|---|---|---|"]
    pairs = (("exact_vs_reference", "reference (obman_train code) vs obman-exact"),
             ("default_vs_exact", "obman-exact vs default obman"),
             ("vhacd_vs_exact", "obman-exact vs obman-vhacd (per-object V-HACD, cached)"),
             ("default_vs_reference", "reference vs default obman"),
             ("exact_vs_moved", "obman-exact vs obman-exact, scene translated (its noise floor)"),
             ("default_vs_moved", "default vs default, scene translated (its noise floor)"))
    for name, entry in results.items():
        for key, label in pairs:
            if key in entry:
                lines.append(_row(f"{labels[name]}: {label}", entry[key]))
    exact = [(labels[n], e["exact_vs_reference"]) for n, e in results.items() if "exact_vs_reference" in e]
    if exact:
        commit = f" at commit {args.reference_commit}" if args.reference_commit else ""
        lines += ["", f"Reference: hassony2/obman_train{commit}, mano_train/simulation/simulate.py `run_simulation` "
                  "(unmodified, fetched outside this repository) called per sample with process_sample's arguments; "
                  "its testVHACD executable call replaced by pybullet.vhacd with the same parameters (the function's "
                  "defaults); objects from assets/objects posed by each sample's object_pose, the open hand's faces."]
        lines += ["", "obman-exact against the reference's own code, per sample: "
                  + "; ".join(f"{n}: {100 * s['within_tol']:.1f} % of {s['n']} within {EXACT_TOL_CM:g} cm "
                              f"(max |diff| {s['max_abs_diff_cm']:.2g} cm)" for n, s in exact) + "."]
    lines += ["", "What limits the default: " + _limits(results, labels)]
    walls = "; ".join(f"{labels[n]}: " + ", ".join(f"{p} {w:.0f} s" for p, w in e["wall_s"].items())
                      for n, e in results.items())
    cmd = (f"`.venv/bin/python scripts/sd_exact_study.py --out DIR --synthetic {args.synthetic} --seed {args.seed} "
           f"--workers {args.workers}" + (" --vhacd" if args.vhacd else "")
           + (f" --translate-mm {args.translate_mm:g}" if args.translate_mm else "")
           + "".join(f" --reference {k}=REF_{k}.json" for k in dict(i.split('=', 1) for i in args.reference))
           + " --write`")
    lines += ["", f"Synthetic grasps on {', '.join(objects)}; gravity along each grasp's own direction.",
              f"Command: {cmd} (resumable).", f"Wall time of this invocation's SD runs (shared cores; 0 s: resumed complete): {walls}."]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
