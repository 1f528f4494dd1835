"""Does Table 1 survive float-level noise? The finished benchmark re-evaluated with every prediction perturbed.

Usage: python scripts/table_noise_study.py --table reports/table --out DIR [--sigma 1e-6] [--seed 0]
       [--extra NAME=FILE ...] [--jobs 2] [--write]

Copies a finished `uvmodel benchmark` folder (its rows' predictions, not its evaluations), adds Gaussian
noise of --sigma metres to every predicted hand vertex (the method rows and the --extra reference rows; the
ground-truth row stays as it is), and runs the same benchmark on the copy, so that only the evaluations
are redone: what another machine's float rounding does to the table, at a larger scale (float32 rounding
of a camera-frame coordinate is about 3e-8 m). Then, cell by cell, whether each value lies inside the
other table's 95 % interval, and whether any pattern check changes its verdict; with --write, the result
goes to reports/benchmarks.md ("Table 1 under float-level perturbation").
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SECTION = "Table 1 under float-level perturbation"
KEPT = ("rows", "data", "train")  # what the copy keeps: the predictions (and a --n subset, a --train run)


def _perturb(path: Path, dst: Path, sigma: float, rng: np.random.Generator) -> Path:
    from graspeval.io.schema import read_hand_set, write_hand_set

    hs = read_hand_set(path)
    verts = hs.hand_verts.astype(np.float64) + rng.normal(0.0, sigma, size=hs.hand_verts.shape)
    tmp = dst.with_name(dst.stem + ".perturbed.npz")
    write_hand_set(tmp, sample_id=hs.sample_id, hand_verts=verts.astype(np.float32), hand_model=hs.hand_model,
                   object_id=hs.object_id, object_pose=hs.object_pose, contact=hs.contact,
                   hand_faces=hs.hand_faces if hs.hand_model == "custom" else None)
    tmp.replace(dst)
    return dst


def _inside(value: float | None, ci: dict | None) -> bool | None:
    if value is None or ci is None:
        return None
    return ci["low"] - 1e-12 <= value <= ci["high"] + 1e-12


def _compare(a: dict, b: dict) -> dict:
    """Cells of b outside a's interval and of a outside b's; pattern checks whose verdict differs."""
    rows_a = {r["row"]: r for r in a["rows"]}
    out, total = [], 0
    for rb in b["rows"]:
        ra = rows_a[rb["row"]]
        for key, cb in rb["cells"].items():
            ca = ra["cells"].get(key)
            if ca is None or cb.get("ci") is None or ca.get("ci") is None:
                continue
            total += 1
            if not _inside(cb["value"], ca["ci"]) or not _inside(ca["value"], cb["ci"]):
                out.append({"row": rb["row"], "metric": key, "before": ca["value"], "after": cb["value"],
                            "before_ci": [ca["ci"]["low"], ca["ci"]["high"]],
                            "after_ci": [cb["ci"]["low"], cb["ci"]["high"]]})
    checks_a = {(c["claim"], c["pair"], c["metric"]): c for c in a["checks"]}
    flips = [{"claim": c["claim"], "metric": c["metric"], "before": checks_a[k]["ours"], "after": c["ours"],
              "robust": bool(c.get("robust", True) and checks_a[k].get("robust", True))}
             for c in b["checks"] if (k := (c["claim"], c["pair"], c["metric"])) in checks_a
             and c["holds"] != checks_a[k]["holds"]]
    edge = sum(not c.get("robust", True) for c in b["checks"])
    shifts = {f"{rb['row']}.{key}": cb["value"] - rows_a[rb["row"]]["cells"][key]["value"]
              for rb in b["rows"] for key, cb in rb["cells"].items()
              if cb.get("value") is not None and rows_a[rb["row"]]["cells"].get(key, {}).get("value") is not None}
    return {"cells": total, "outside": out, "check_flips": flips, "n_checks": len(b["checks"]),
            "robust_flips": sum(f["robust"] for f in flips), "edge_after": edge,
            "edge_before": sum(not c.get("robust", True) for c in a["checks"]),
            "holds_before": sum(c["holds"] for c in a["checks"]), "holds_after": sum(c["holds"] for c in b["checks"]),
            "largest_sd_shift_cm": max((abs(v) for k, v in shifts.items() if k.endswith(".sd_cm")), default=None),
            "largest_mpjpe_shift_cm": max((abs(v) for k, v in shifts.items() if k.endswith(".mpjpe_cm")), default=None)}


def _noise_note(cell: dict) -> str:
    """", its sd_noise_cm 0.222 and 0.031 cm, largest per-sample range of its runs 59.3 and 5.1 cm" for SD cells."""
    if not cell.get("sd_noise_cm") or None in cell["sd_noise_cm"] + cell["max_range_cm"]:
        return ""
    (na, nb), (ra, rb) = cell["sd_noise_cm"], cell["max_range_cm"]
    return (f"; the row's simulation noise sd_noise_cm {na:.3f} and {nb:.3f} cm, the largest per-sample range of its "
            f"K + 1 runs {ra:.1f} and {rb:.1f} cm")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--table", type=Path, default=ROOT / "reports" / "table")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--data", type=Path, default=ROOT / "assets" / "demo")
    parser.add_argument("--models", type=Path, default=ROOT / "assets" / "models")
    parser.add_argument("--sigma", type=float, default=1e-6)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--extra", action="append", default=[], help="NAME=FILE, as the benchmark was run")
    parser.add_argument("--write", action="store_true")
    args = parser.parse_args(argv)
    src, dst = args.table, args.out
    before = json.loads((src / "table.json").read_text())
    settings = json.loads((src / "benchmark.json").read_text())["settings"]
    dst.mkdir(parents=True, exist_ok=True)
    for name in KEPT:
        if (src / name).is_dir() and not (dst / name).exists():
            shutil.copytree(src / name, dst / name)
    rng = np.random.default_rng(args.seed)
    marker = dst / "perturbed.json"
    extras = {}
    for item in args.extra:
        name, _, path = item.partition("=")
        extras[name] = dst / "extras" / f"{name}.npz"
    if not marker.is_file():
        for pred in sorted((dst / "rows").glob("*/pred.npz")):
            _perturb(pred, pred, args.sigma, rng)
        for item in args.extra:
            name, _, path = item.partition("=")
            extras[name].parent.mkdir(parents=True, exist_ok=True)
            _perturb(Path(path), extras[name], args.sigma, rng)
        marker.write_text(json.dumps({"sigma_m": args.sigma, "seed": args.seed}) + "\n")
    command = [sys.executable, "-m", "uvmodel", "benchmark", "--data", str(args.data), "--models", str(args.models),
               "--out", str(dst), "--jobs", str(args.jobs), "--refine", settings["refine"],
               "--sd-replicates", str(settings.get("sd_replicates", 0))]
    if settings.get("fit"):
        command += ["--fit", settings["fit"]]
    for name, path in extras.items():
        command += ["--extra", f"{name}={path}"]
    subprocess.run(command, check=True)
    after = json.loads((dst / "table.json").read_text())
    result = _compare(before, after)
    for cell in result["outside"]:  # an SD cell: how much simulation noise each table saw in that row
        if cell["metric"] == "sd_cm":
            docs = [json.loads((d / "evals" / cell["row"] / "metrics.json").read_text()) for d in (src, dst)]
            cell["sd_noise_cm"] = [m.get("sd_noise_cm") for m in docs]
            cell["max_range_cm"] = [(m.get("sd_jitter") or {}).get("max_range_cm") for m in docs]
    (dst / "noise_study.json").write_text(json.dumps(result, indent=1) + "\n")
    outside = "; ".join(f"{c['row']} {c['metric']} {c['before']:.3f} -> {c['after']:.3f} (intervals "
                        f"[{c['before_ci'][0]:.3f}, {c['before_ci'][1]:.3f}] and [{c['after_ci'][0]:.3f}, "
                        f"{c['after_ci'][1]:.3f}])" + _noise_note(c) for c in result["outside"]) or "none"
    flips = "; ".join(f"{f['claim']} ({f['metric']}): {f['before']} -> {f['after']}"
                      + ("" if f["robust"] else ", at the edge (†) in at least one table")
                      for f in result["check_flips"]) or "none"
    md = (f"`{src}` (SD replicates K = {settings.get('sd_replicates', 0)}) against the same benchmark with Gaussian "
          f"noise of {args.sigma:g} m on every predicted hand vertex (seed {args.seed}; the ground-truth row as it "
          f"is), only the evaluations redone. Command: `.venv/bin/python scripts/table_noise_study.py --table "
          f"{src} --out DIR --sigma {args.sigma:g} --seed {args.seed}" + "".join(f" --extra {e}" for e in args.extra)
          + " --write`.\n\n"
          f"- cells with an interval: {result['cells']}; a value outside the other table's 95 % interval: "
          f"{len(result['outside'])} ({outside})\n"
          f"- pattern checks that change their verdict: {len(result['check_flips'])} of {result['n_checks']} "
          f"({flips}); holding before {result['holds_before']}, after {result['holds_after']}; verdicts within the "
          f"simulation noise of their edge (†) before {result['edge_before']}, after {result['edge_after']}; changes "
          f"of a verdict outside that noise in both tables: {result['robust_flips']}\n"
          f"- largest change of a row's mean SD: {result['largest_sd_shift_cm']:.3f} cm; of a row's MPJPE: "
          f"{result['largest_mpjpe_shift_cm']:.4f} cm\n")
    print(md)
    if args.write:
        from graspeval.report.benchmark_section import machine_description, write_section

        write_section(SECTION, f"Machine: {machine_description()}.\n\n{md}")


if __name__ == "__main__":
    main()
