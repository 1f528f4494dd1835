"""MPJPE (absolute / root-relative / PA, cm) of prediction files against a ground truth, and each one's paired
bootstrap difference to a base file: the validation figures of the VAE cards (assets/models/README.md).

    .venv/bin/python scripts/paired_mpjpe.py --gt data/val/gt.npz --base runs/val2/pred_hyb.npz \
        runs/valsel/handonly_maps/pred.npz runs/valsel/handonly_pn3/pred.npz
    .venv/bin/python scripts/paired_mpjpe.py --gt data/train/gt.npz runs/maps32/train_pred.npz   # no base: means only

Intervals: 95 %, 2,000 resamples of the samples per alignment, one generator per file (seed 0) drawn in the order
absolute, root-relative, PA.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from graspeval.io import read_hand_set
from graspeval.metrics import mpjpe

ALIGN = (("absolute", "none"), ("root-rel.", "root"), ("PA", "procrustes"))


def per_sample(pred: Path, gt) -> dict[str, np.ndarray]:
    """Per-sample MPJPE in cm, in the ground truth's sample order, per alignment."""
    hs = read_hand_set(pred)
    pos = gt.index_of()
    missing = [s for s in hs.sample_id if s not in pos]
    if missing:
        raise SystemExit(f"{pred}: sample {missing[0]!r} is not in the ground truth")
    idx = np.array([pos[s] for s in hs.sample_id])
    order = np.argsort(idx)
    return {name: 100 * mpjpe(hs.hand_joints, gt.hand_joints[idx], a)[order] for name, a in ALIGN}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gt", type=Path, required=True)
    ap.add_argument("--base", type=Path)
    ap.add_argument("pred", type=Path, nargs="+")
    args = ap.parse_args()
    gt = read_hand_set(args.gt)
    base = per_sample(args.base, gt) if args.base else None
    for pred in args.pred:
        e = per_sample(pred, gt)
        parts, rng = [], np.random.default_rng(0)
        for name, _ in ALIGN:
            text = f"{name} {e[name].mean():.3f}"
            if base is not None:
                if len(base[name]) != len(e[name]):
                    raise SystemExit(f"{pred}: {len(e[name])} samples, the base has {len(base[name])}")
                d = e[name] - base[name]
                boot = [d[rng.integers(0, len(d), len(d))].mean() for _ in range(2000)]
                lo, hi = np.percentile(boot, [2.5, 97.5])
                text += f" ({d.mean():+.4f} [{lo:+.4f}, {hi:+.4f}])"
            parts.append(text)
        print(f"{pred} ({len(e['absolute'])} samples): " + ", ".join(parts) + " cm")


if __name__ == "__main__":
    main()
