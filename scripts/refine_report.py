"""Score GraspVAE refinement and Hand Only against RGB2UV on the demo split; write reports/refine/.

Usage: .venv/bin/python scripts/refine_report.py [--rgb2uv assets/models/rgb2uv_cpu.pt]
       [--graspvae assets/models/graspvae_cpu.pt] [--handonly assets/models/handonly_cpu.pt] [--data assets/demo]
       [--setting lr=1e-2,max_steps=100,region=proximity,w_kl=1e-4] [--out reports/refine] [--work /tmp/refine_report]
       [--workers 2] [--samples 6]

With the project's own commands: `uvmodel predict --save-maps` (RGB2UV), `uvmodel refine` with the Hand Only
checkpoint (decodes z_0) and with GraspVAE at --setting, `graspeval evaluate` on each (simulation included),
`graspeval compare` with RGB2UV as the baseline (paired bootstrap 95 % intervals), and before / after pictures.
Every step is skipped when its output exists in --work (resumable); the prediction files stay there.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROWS = (("mpjpe_cm", "MPJPE cm"), ("rr_mpjpe_cm", "RR-MPJPE cm"), ("pa_mpjpe_cm", "PA-MPJPE cm"),
        ("mpvpe_cm", "MPVPE cm"), ("pd_mm", "PD mm"), ("siv_cm3", "SIV cm^3"), ("sd_cm", "SD cm"),
        ("contact_iou", "contact IoU"), ("contact_ratio", "contact ratio"))
PAIRED = ("mpjpe_cm", "mpvpe_cm", "pd_mm", "siv_cm3", "sd_cm")


def _run(cmd: list[str]) -> float:
    print("+", " ".join(cmd), flush=True)
    t = time.perf_counter()
    subprocess.run(cmd, check=True)
    return time.perf_counter() - t


def _setting_args(text: str) -> list[str]:
    args = []
    for part in filter(None, text.split(",")):
        name, _, value = part.partition("=")
        flag = {"proximity_m": "--proximity"}.get(name, "--" + name.replace("_", "-"))
        args += [flag, value]
    return args


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rgb2uv", default="assets/models/rgb2uv_cpu.pt")
    ap.add_argument("--graspvae", default="assets/models/graspvae_cpu.pt")
    ap.add_argument("--handonly", default="assets/models/handonly_cpu.pt")
    ap.add_argument("--data", type=Path, default=Path("assets/demo"))
    # chosen on the validation split (reports/sweep/README.md): the lowest PD
    ap.add_argument("--setting", default="lr=1e-2,max_steps=100,region=proximity,w_kl=1e-4")
    ap.add_argument("--out", type=Path, default=Path("reports/refine"))
    ap.add_argument("--work", type=Path, default=Path("/tmp/refine_report"))
    ap.add_argument("--workers", default="2")
    ap.add_argument("--samples", type=int, default=6)
    args = ap.parse_args()
    uv, ge = str(Path(sys.executable).parent / "uvmodel"), str(Path(sys.executable).parent / "graspeval")
    w = args.work
    w.mkdir(parents=True, exist_ok=True)
    args.out.mkdir(parents=True, exist_ok=True)
    seconds = {}
    if not (w / "maps.npz").is_file():
        seconds["predict"] = _run([uv, "predict", "--checkpoint", args.rgb2uv, "--data", str(args.data), "--out",
                                   str(w / "rgb2uv.npz"), "--save-maps", str(w / "maps.npz")])
    runs = {"RGB2UV": w / "rgb2uv.npz", "Hand Only": w / "handonly" / "refined.npz",
            "Hand+Object": w / "graspvae" / "refined.npz"}
    if not (w / "handonly" / "refine.json").is_file():
        seconds["refine_handonly"] = _run([uv, "refine", "--vae", args.handonly, "--maps", str(w / "maps.npz"),
                                           "--data", str(args.data), "--out", str(runs["Hand Only"])])
    if not (w / "graspvae" / "refine.json").is_file():
        seconds["refine_graspvae"] = _run([uv, "refine", "--vae", args.graspvae, "--maps", str(w / "maps.npz"),
                                           "--data", str(args.data), "--out", str(runs["Hand+Object"]),
                                           "--batch-size", "105"] + _setting_args(args.setting))
    evals = {}
    for name, pred in runs.items():
        ev = w / ("eval_" + name.replace(" ", "_").replace("+", "_").lower())
        if not (ev / "metrics.json").is_file():
            seconds["evaluate " + name] = _run([ge, "evaluate", str(pred), "--gt", str(args.data / "gt.npz"),
                                                "--out", str(ev), "--workers", args.workers, "--no-progress"])
        evals[name] = ev
    from graspeval.report.compare import CompareConfig, compare_runs
    from graspeval.report.compare_report import write_compare
    from graspeval.report.rundir import load_run

    result = compare_runs([load_run(p) for p in evals.values()], CompareConfig(names=tuple(evals)))
    write_compare(result, w / "compare")
    for name in ("compare.md", "compare.json"):  # run folders named as --work gave them, not this machine's paths
        text = (w / "compare" / name).read_text().replace(str(w.resolve()), str(args.work))
        (args.out / name).write_text(text)
    import shutil

    if (w / "compare" / "compare_files").is_dir():
        shutil.copytree(w / "compare" / "compare_files", args.out / "compare_files", dirs_exist_ok=True)

    from uvmodel.infer.pictures import write_refine_sheet

    metrics = {n: json.loads((p / "metrics.json").read_text()) for n, p in evals.items()}
    # the samples the refinement changed most in PD, and the first ids: what it does and what it usually does
    per = {}
    for name in ("RGB2UV", "Hand+Object"):
        import csv

        with (evals[name] / "per_sample.csv").open() as fh:
            per[name] = {r["sample_id"]: float(r["pd_mm"] or 0) for r in csv.DictReader(fh)}
    changed = sorted(per["RGB2UV"], key=lambda s: per["Hand+Object"].get(s, 0) - per["RGB2UV"][s])
    picks = list(dict.fromkeys(changed[: args.samples // 2] + sorted(per["RGB2UV"])[: args.samples - args.samples // 2]))
    write_refine_sheet(args.data, [("RGB2UV", runs["RGB2UV"]), ("Hand+Object", runs["Hand+Object"]),
                                   ("Hand Only", runs["Hand Only"])], args.out / "before_after.png", picks)
    record = json.loads((w / "graspvae" / "refine.json").read_text())
    lines = ["# GraspVAE refinement and Hand Only vs RGB2UV (demo split)", "",
             f"Written by `.venv/bin/python scripts/refine_report.py --setting {args.setting}` (all defaults: the "
             "committed checkpoints, the demo split's 105 samples, never trained on). Each row is scored by "
             "`graspeval evaluate` (simulation included) and compared with RGB2UV by `graspeval compare` "
             "(`compare.md`; differences are row minus RGB2UV, paired bootstrap 95 % intervals, `*`: the interval "
             "excludes 0).", "",
             f"Hand+Object setting: {args.setting} ({record['steps_mean']:.0f} steps on average, "
             f"{record['seconds']:.0f} s for 105 samples); Hand Only decodes z_0 = mu (no optimisation).", "",
             "| metric | " + " | ".join(metrics) + " |", "|---|" + "---|" * len(metrics)]
    for key, label in ROWS:
        lines.append(f"| {label} | " + " | ".join("n/a" if metrics[n].get(key) is None else f"{metrics[n][key]:.3f}"
                                                  for n in metrics) + " |")
    lines += ["", "| vs RGB2UV | " + " | ".join(f"d{k}" for k in PAIRED) + " |", "|---|" + "---|" * len(PAIRED)]
    for name in list(metrics)[1:]:
        cells = []
        for k in PAIRED:
            ci = result["paired"][name].get(k)
            if ci is None:
                cells.append("n/a")
                continue
            star = "" if ci["low"] <= 0 <= ci["high"] else " *"
            rel = ci["mean"] / metrics["RGB2UV"][k] * 100 if metrics["RGB2UV"].get(k) else float("nan")
            cells.append(f"{ci['mean']:+.3f} [{ci['low']:+.3f}, {ci['high']:+.3f}] ({rel:+.0f} %){star}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines += ["", "What these numbers say, against the issue's aims, and why: [findings.md](findings.md) (written by hand)."]
    lines += ["", "![RGB2UV, refined (Hand+Object) and Hand Only: camera and side views; red: hand vertices inside "
              "the object](before_after.png)", "", f"Samples shown: {', '.join(picks)} (the first "
              f"{args.samples // 2} changed most in PD by the refinement, then the first ids).", ""]
    (args.out / "README.md").write_text("\n".join(lines))
    (args.out / "timings.json").write_text(json.dumps(seconds, indent=1) + "\n")
    print(f"wrote {args.out / 'README.md'}")


if __name__ == "__main__":
    main()
