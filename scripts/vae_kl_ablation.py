"""Short Hand Only (or GraspVAE) runs at several L_KL weights and decoder residuals, the same data, seed and
steps: does the decode of z_0 beat its input on validation?  Issue 23's ablation of a prior that does not
denoise.

    .venv/bin/python scripts/vae_kl_ablation.py --data data/train --val data/val \
        --val-maps runs/val2/maps_val.npz --pose-noise runs/val2/pose_noise_hyb.json \
        --out runs/ablate_kl --steps 300 --kl 1e-3 1e-4 1e-5 --residual none centroid map --report reports/vae/kl_ablation.md

Each run trains into OUT/kl_<w>_<residual>/ (resumable: a finished run is read back, not retrained); the table (decode
against input, absolute / root-relative / PA MPJPE in cm, and the last training L_KL in nats) goes to --report.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

from uvmodel.nets.graspvae import RESIDUALS
from uvmodel.train.commands import run_train_vae


def _last_row(run: Path) -> dict:
    with open(run / "history.csv", newline="") as f:
        return list(csv.DictReader(f))[-1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kind", default="handonly", choices=("handonly", "graspvae"))
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--val", type=Path, required=True)
    ap.add_argument("--val-maps", type=Path, required=True)
    ap.add_argument("--pose-noise", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--steps", type=int, default=300, help="training steps per run (one epoch of this length)")
    ap.add_argument("--kl", type=float, nargs="+", default=[1e-3, 1e-4, 1e-5])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--residual", nargs="+", default=["none"], choices=RESIDUALS,
                    help="GraspVAEConfig.residual of the runs (none: the paper's De(z (+) O))")
    ap.add_argument("--report", type=Path, required=True)
    args = ap.parse_args()

    for mode, w in ((m, w) for m in args.residual for w in args.kl):
        run = args.out / f"kl_{w:g}_{mode}"
        if not (run / "history.csv").is_file():
            run_train_vae(args.kind, args.data, None, args.val, args.val_maps, run, "cpu", epochs=1, seed=args.seed,
                          noise=0.0, pene_region="all" if args.kind == "handonly" else "contact",
                          pose_noise=args.pose_noise, kl_weight=w, steps_per_epoch=args.steps, residual=mode)
        r = _last_row(run)
        print(f"residual {mode}, kl {w:g}: decode {float(r['val_mpjpe_cm']):.2f} / {float(r['val_mpjpe_rr_cm']):.2f} / "
              f"{float(r['val_pa_mpjpe_cm']):.2f} cm, input {float(r['val_input_mpjpe_cm']):.2f} / "
              f"{float(r['val_input_mpjpe_rr_cm']):.2f} / {float(r['val_input_pa_mpjpe_cm']):.2f}", flush=True)

    lines = [f"# {args.kind}: decode of z_0 against its input, by L_KL weight and decoder residual", "",
             f"One run each ({args.out}/kl_<weight>_<residual>/, every run found there): {args.steps} steps of batch 32 "
             f"at lr 1e-3, seed {args.seed}, inputs = the true hands moved by `{args.pose_noise}`; validation = "
             f"`{args.val}` read through `{args.val_maps}` (RGB2UV's own maps). MPJPE in cm (absolute / root-relative "
             "/ PA). Residual (`GraspVAEConfig.residual`): *none* is the paper's P = De(z (+) O); *centroid* encodes "
             "P_hat minus its centroid and adds the centroid back; *map* is P = P_hat + De(z (+) O) (both ours).", "",
             "| residual | L_KL weight | decode | input | decode - input (abs. / root-rel. / PA) | train L_KL (nats) |",
             "|---|---|---|---|---|---|"]
    for run in sorted(args.out.glob("kl_*_*/history.csv"), key=lambda p: (p.parent.name.split("_")[2],
                                                                          -float(p.parent.name.split("_")[1]))):
        _, w, mode = run.parent.name.split("_")
        r = _last_row(run.parent)
        d = [float(r[k]) for k in ("val_mpjpe_cm", "val_mpjpe_rr_cm", "val_pa_mpjpe_cm")]
        i = [float(r[k]) for k in ("val_input_mpjpe_cm", "val_input_mpjpe_rr_cm", "val_input_pa_mpjpe_cm")]
        lines.append(f"| {mode} | {w} | {d[0]:.2f} / {d[1]:.2f} / {d[2]:.2f} | {i[0]:.2f} / {i[1]:.2f} / {i[2]:.2f} | "
                     + " / ".join(f"{x - y:+.2f}" for x, y in zip(d, i)) + f" | {float(r['train_kl']):.1f} |")
    lines += ["", "Command: `.venv/bin/python scripts/vae_kl_ablation.py " + " ".join(
        [f"--kind {args.kind}", f"--data {args.data}", f"--val {args.val}", f"--val-maps {args.val_maps}",
         f"--pose-noise {args.pose_noise}", f"--out {args.out}", f"--steps {args.steps}",
         "--kl " + " ".join(f"{w:g}" for w in args.kl), "--residual " + " ".join(args.residual), f"--seed {args.seed}", f"--report {args.report}"]) + "`", ""]
    args.report.parent.mkdir(parents=True, exist_ok=True)
    args.report.write_text("\n".join(lines))
    print(f"wrote {args.report}")


if __name__ == "__main__":
    main()
