"""Time one training step of the RGB2UV network alone (forward, backward, Adam) for the decoder candidates of the
cpu preset's card (assets/models/README.md, "Network step cost").

Usage: .venv/bin/python scripts/rgb2uv_step_cost.py [NAME ...]   (default: all)

Batch 16 of random 64 px crops, a stand-in loss on every output; 2 warm-up steps, the mean of the next 5. Only
the network: no data loading, no L_V decode, no texture render. Run it on a quiet machine (the card's figures:
the 2-core development machine, nothing else running).
"""

from __future__ import annotations

import sys
import time

import torch

from uvmodel.nets.rgb2uv import RGB2UV, RGB2UVConfig


def _cut(widths, texel=4, **kw) -> RGB2UVConfig:
    return RGB2UVConfig("resnet18", 64, 128, widths, texel_channels=texel, encoder_stages=4, **kw)


CANDIDATES = {
    "first-bank-run": RGB2UVConfig("resnet18", 64, 128, (32, 32, 16, 16, 8, 8), texel_channels=2),
    "128-64-32-16-8": _cut((128, 64, 32, 16, 8)),
    "192-96-48-16-8": _cut((192, 96, 48, 16, 8)),
    "256-128-64-16-8": _cut((256, 128, 64, 16, 8)),
    "128-64-16-8-8": _cut((128, 64, 16, 8, 8)),
    "256-128-32-8-8": _cut((256, 128, 32, 8, 8)),
    "256-128-16-8-8": _cut((256, 128, 16, 8, 8), texel=2),
    "cpu-preset": _cut((128, 64, 16, 8, 8), contact_encoder_grad=0.1, coordinate_resolution=32),
}


def step_seconds(config: RGB2UVConfig, warmup: int = 2, steps: int = 5) -> float:
    torch.manual_seed(0)
    model = RGB2UV(config)
    opt = torch.optim.Adam(model.parameters())
    x, hint = torch.rand(16, 3, 64, 64), torch.rand(16, 3)
    for i in range(warmup + steps):
        if i == warmup:
            start = time.perf_counter()
        out = model(x, hint)
        loss = out.uv.square().mean() + out.contact_logits.mean() + out.texture.mean() + out.root_offset.mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    return (time.perf_counter() - start) / steps


def main() -> None:
    names = sys.argv[1:] or list(CANDIDATES)
    unknown = [n for n in names if n not in CANDIDATES]
    if unknown:
        sys.exit(f"unknown candidate {unknown[0]!r}; expected one of {', '.join(CANDIDATES)}")
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    for name in names:
        model_params = sum(p.numel() for p in RGB2UV(CANDIDATES[name]).parameters())
        print(f"{name:18s} {step_seconds(CANDIDATES[name]):.3f} s/step  {model_params / 1e6:.2f} M parameters",
              flush=True)


if __name__ == "__main__":
    main()
