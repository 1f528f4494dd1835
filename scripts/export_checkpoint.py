"""Export a training checkpoint for committing: the model's state dict in float16 plus its config (no optimiser).

Usage: .venv/bin/python scripts/export_checkpoint.py RUN/best.pt assets/models/rgb2uv_cpu.pt
Prints the size and sha256 of the written file (for the model card in assets/models/README.md).
"""

from __future__ import annotations

import sys
from pathlib import Path

import torch

from graspeval.files import sha256_file
from uvmodel.checkpoint import load_checkpoint, save_checkpoint


def main(src: str, dst: str) -> None:
    ckpt = load_checkpoint(src)
    state = {k: v.half() if v.is_floating_point() else v for k, v in ckpt["model"].items()}
    extra = {k: ckpt[k] for k in ("contact_threshold",) if k in ckpt}  # chosen on the validation split
    path = save_checkpoint(dst, kind=ckpt["kind"], config=ckpt["config"], model=state,
                           epoch=ckpt.get("epoch", 0), best_score=ckpt.get("best_score", float("nan")),
                           source_sha256=sha256_file(src), **extra)
    print(f"{path}: {Path(path).stat().st_size / 1e6:.2f} MB, sha256 {sha256_file(path)}")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2])
