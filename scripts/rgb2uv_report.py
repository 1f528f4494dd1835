"""Score an RGB2UV checkpoint on the demo split and write reports/rgb2uv/ (metrics table, pictures, curves).

Usage: .venv/bin/python scripts/rgb2uv_report.py CKPT [--run RUN_DIR] [--data assets/demo] [--out reports/rgb2uv]
       [--work /tmp/rgb2uv_report] [--workers 2]

Runs, with the project's own commands: `uvmodel predict` in both root modes, `graspeval evaluate` on each
(the simulation on the `object` mode run), the prediction and texture / contact sheets of six samples, and copies the run's
history.csv / curves.png when --run is given. The prediction files stay in --work (not committed).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROWS = (("mpjpe_cm", "MPJPE cm"), ("rr_mpjpe_cm", "root-relative MPJPE cm"), ("pa_mpjpe_cm", "PA-MPJPE cm"),
        ("mpvpe_cm", "MPVPE cm"), ("rr_mpvpe_cm", "root-relative MPVPE cm"), ("f5", "F@5 mm (PA)"),
        ("f15", "F@15 mm (PA)"), ("auc", "AUC 0-50 mm (PA)"), ("pd_mm", "PD mm"), ("siv_cm3", "SIV cm^3"),
        ("contact_iou", "contact IoU"), ("contact_ratio", "contact ratio"), ("sd_cm", "SD cm"))


def _run(cmd: list[str]) -> float:
    print("+", " ".join(cmd), flush=True)
    t = time.perf_counter()
    subprocess.run(cmd, check=True)
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--run", type=Path)
    ap.add_argument("--data", type=Path, default=Path("assets/demo"))
    ap.add_argument("--out", type=Path, default=Path("reports/rgb2uv"))
    ap.add_argument("--work", type=Path, default=Path("/tmp/rgb2uv_report"))
    ap.add_argument("--workers", default="2")
    args = ap.parse_args()
    bin_dir = Path(sys.executable).parent
    args.work.mkdir(parents=True, exist_ok=True)
    args.out.mkdir(parents=True, exist_ok=True)
    metrics, seconds = {}, {}
    for root in ("object", "gt"):
        pred = args.work / f"pred_{root}.npz"
        seconds[f"predict_{root}"] = _run([str(bin_dir / "uvmodel"), "predict", "--checkpoint", args.checkpoint,
                                           "--data", str(args.data), "--out", str(pred), "--root", root,
                                           "--save-maps", str(args.work / f"maps_{root}.npz")])
        ev = args.work / f"eval_{root}"
        shutil.rmtree(ev, ignore_errors=True)
        cmd = [str(bin_dir / "graspeval"), "evaluate", str(pred), "--gt", str(args.data / "gt.npz"), "--out",
               str(ev), "--workers", args.workers, "--no-progress"] + ([] if root == "object" else ["--no-sim"])
        seconds[f"evaluate_{root}"] = _run(cmd)
        metrics[root] = json.loads((ev / "metrics.json").read_text())
    from graspeval.files import sha256_file
    from uvmodel.infer.pictures import write_prediction_sheet, write_texture_contact_sheet

    ids = json.loads((args.data / "index.json").read_text())["samples"]
    pick = [ids[i]["id"] for i in (0, 17, 33, 50, 71, 96)]
    write_prediction_sheet(args.data, args.work / "pred_object.npz", args.out / "predictions.png", pick)
    write_texture_contact_sheet(args.data, args.work / "pred_object.npz", args.work / "maps_object.npz",
                                args.out / "texture_contact.png", pick)
    if args.run is not None:
        for name in ("history.csv", "curves.png"):
            shutil.copy(args.run / name, args.out / name)
    fmt = lambda v: "-" if v is None else f"{v:.3f}"  # noqa: E731
    table = ["| metric | root `object` (image + object pose) | root `gt` (true wrist depth) |", "|---|---|---|"]
    table += [f"| {label} | {fmt(metrics['object'].get(k))} | {fmt(metrics['gt'].get(k))} |" for k, label in ROWS]
    sim = metrics["object"]["protocol"].get("simulation_status", "")
    ckpt_threshold = json.loads((args.work / "pred_object.json").read_text()).get("contact_threshold", 0.5)
    text = f"""# RGB2UV on the demo split

Checkpoint `{args.checkpoint}` (sha256 `{sha256_file(args.checkpoint)}`), scored on `{args.data}`
({metrics['object']['n_samples']} samples, never trained on) with `graspeval evaluate` against `gt.npz`.
Made by `.venv/bin/python scripts/rgb2uv_report.py {args.checkpoint}{' --run ' + str(args.run) if args.run else ''}`
on {time.strftime('%Y-%m-%d')}; predict {seconds['predict_object']:.0f} s, evaluate {seconds['evaluate_object']:.0f} s
(simulation: {sim or 'pybullet protocol + MuJoCo cross-check'}).

{chr(10).join(table)}

`predictions.png`: per row, the input image, the predicted mesh (red) over it, ground truth (green) and
prediction from the camera, and both from the side (90 degrees about image-down). `texture_contact.png`: per
row, the image, the predicted mesh rendered with the predicted texture map, that map (R x R, grey outside the
atlas), and contact on the predicted mesh (yellow: predicted and true, red: predicted only, green: true only,
decided at the checkpoint's threshold {ckpt_threshold}). `curves.png` and
`history.csv`: the training run (train losses, validation MPJPE / MPVPE / contact IoU per epoch).
"""
    (args.out / "README.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
