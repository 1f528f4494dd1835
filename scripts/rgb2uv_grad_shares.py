"""How much of the shared encoder's gradient each RGB2UV loss term makes, on one batch of a training folder.

Usage: .venv/bin/python scripts/rgb2uv_grad_shares.py [CKPT] [--data data/train] [--preset cpu] [--contact-weight W]

Per term of ``RGB2UVTask.terms`` (uv = L_P, grad, contact = L_Mcon, verts = L_V, texture, root; each times the
preset's weight, or W for the contact term): its value and the norm
of its gradient on the encoder's parameters, at CKPT's weights (a training run's last.pt / best.pt) or at the
preset's initialisation (seed 0) without one. Sixteen samples, every 100th of the folder, augmented as in training.
It is the measurement behind the cpu preset's contact weight (uvmodel/train/presets.py).
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import torch

from uvmodel.checkpoint import load_checkpoint, model_from_checkpoint
from uvmodel.nets.rgb2uv import RECORD_DEFAULTS, RGB2UV, RGB2UVConfig
from uvmodel.train.commands import rgb2uv_datasets
from uvmodel.train.presets import rgb2uv_preset
from uvmodel.train.rgb2uv_task import RGB2UVTask


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint", nargs="?")
    ap.add_argument("--data", default="data/train")
    ap.add_argument("--preset", default="cpu")
    ap.add_argument("--contact-weight", type=float)
    args = ap.parse_args()
    torch.manual_seed(0)
    p = rgb2uv_preset(args.preset)
    w = p.weights if args.contact_weight is None else replace(p.weights, contact=args.contact_weight)
    if args.checkpoint:  # the checkpoint's own network (the preset may have changed since it was trained)
        model = model_from_checkpoint(load_checkpoint(args.checkpoint, "rgb2uv"), args.checkpoint, RGB2UVConfig,
                                      RGB2UV, "RGB2UV", RECORD_DEFAULTS)
        p = replace(p, net=model.config)
    task = RGB2UVTask(p.net, w, preset=args.preset)
    if not args.checkpoint:
        model = task.build_model()
    train_set, _ = rgb2uv_datasets(p.net, p.augment, args.data, args.data, 0, task.mapper)
    batch = torch.utils.data.default_collate([train_set[i] for i in range(0, 100 * 16, 100)])
    encoder = [q for n, q in model.named_parameters() if n.startswith("encoder")]
    terms = {k: getattr(w, k) * v for k, v in task.terms(model, batch).items() if k != "pixel"}
    print(f"{args.checkpoint or 'initialisation'}, preset {args.preset}, contact weight {w.contact:g}")
    for name, term in terms.items():
        model.zero_grad()
        term.backward(retain_graph=True)
        norm = torch.sqrt(sum((q.grad ** 2).sum() for q in encoder if q.grad is not None)).item()
        print(f"{name:10s} weighted value {term.item():9.4f}  encoder gradient norm {norm:.4g}")


if __name__ == "__main__":
    main()
