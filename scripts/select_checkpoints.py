"""Choose Table 1's checkpoints on a validation split and write the selection record `uvmodel benchmark --selection`
reads (its "checkpoints" setting: one sha256 per kind, the split that chose them, the rule and every candidate).

    .venv/bin/python scripts/select_checkpoints.py --data data/val --gt data/val/gt.npz --out selection.json \
        --candidate rgb2uv:assets/models/rgb2uv_cpu.pt:runs/val/rgb2uv.npz \
        --candidate handonly:runs/a/handonly.pt:runs/val/handonly_a/pred.npz ...

Each candidate is KIND:CHECKPOINT:PREDICTION, the prediction being that checkpoint's output on --data (`uvmodel
predict` for RGB2UV; `uvmodel refine --max-steps 0`, the decode of z_0, for the VAEs). The record beside the
prediction (pred.json / refine.json) must name the checkpoint's sha256, so a prediction of another file is refused.
Rule: per kind, the lowest mean absolute MPJPE on the split (ties: the first given).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from graspeval.files import sha256_file
from graspeval.io import read_hand_set
from graspeval.metrics import mpjpe
from uvmodel.infer.selection import split_fingerprint, write_selection

RULE = "lowest-val-mpjpe"
RULE_TEXT = ("per kind, the checkpoint whose output on the validation split has the lowest mean absolute MPJPE "
             "(RGB2UV: its prediction; Hand Only and GraspVAE: the decode of z_0, before any refinement); ties go to "
             "the candidate given first")


def _record_sha(pred: Path) -> str | None:
    for side in (pred.with_name(pred.stem + ".json"), pred.parent / "refine.json"):
        if side.is_file():
            doc = json.loads(side.read_text())
            return doc.get("checkpoint_sha256") or doc.get("vae_sha256")
    return None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--gt", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--candidate", action="append", required=True, help="KIND:CHECKPOINT:PREDICTION")
    args = ap.parse_args()

    gt = read_hand_set(args.gt)
    pos = gt.index_of()
    candidates = []
    for text in args.candidate:
        parts = text.split(":")
        if len(parts) != 3:
            print(f"--candidate {text!r}: expected KIND:CHECKPOINT:PREDICTION", file=sys.stderr)
            return 2
        kind, ckpt, pred = parts[0], Path(parts[1]), Path(parts[2])
        sha = sha256_file(ckpt)
        if _record_sha(pred) != sha:
            print(f"--candidate {text!r}: {pred}'s record names checkpoint {_record_sha(pred)}, not {ckpt} ({sha})",
                  file=sys.stderr)
            return 2
        hs = read_hand_set(pred)
        missing = [s for s in hs.sample_id if s not in pos]
        if missing or len(hs.sample_id) != len(gt.sample_id):
            print(f"--candidate {text!r}: {pred} holds {len(hs.sample_id)} samples, expected the {len(gt.sample_id)} "
                  f"of {args.gt}", file=sys.stderr)
            return 2
        g = gt.hand_joints[[pos[s] for s in hs.sample_id]]
        figures = {f"{name}_cm": round(100 * float(mpjpe(hs.hand_joints, g, align).mean()), 4)
                   for name, align in (("mpjpe", "none"), ("mpjpe_rr", "root"), ("pa_mpjpe", "procrustes"))}
        candidates.append({"kind": kind, "checkpoint": str(ckpt), "sha256": sha, "prediction": str(pred), **figures})

    chosen: dict[str, dict] = {}
    for c in candidates:
        if c["kind"] not in chosen or c["mpjpe_cm"] < chosen[c["kind"]]["mpjpe_cm"]:
            chosen[c["kind"]] = c
    for c in candidates:
        c["chosen"] = chosen[c["kind"]] is c
        print(f"{c['kind']:9s} {c['checkpoint']}: MPJPE {c['mpjpe_cm']:.3f} / root-rel. {c['mpjpe_rr_cm']:.3f} / "
              f"PA {c['pa_mpjpe_cm']:.3f} cm" + ("  <- chosen" if c["chosen"] else ""))
    entry = {"value": {k: c["sha256"] for k, c in sorted(chosen.items())},
             "chosen_on": split_fingerprint(args.data, args.gt), "rule": RULE, "rule_text": RULE_TEXT,
             "criterion": ["mpjpe_cm"], "candidates": candidates}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_selection(args.out, {"checkpoints": entry})
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
