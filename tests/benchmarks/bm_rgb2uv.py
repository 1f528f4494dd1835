"""Benchmark: RGB2UV inference images/s and training samples/s on this CPU (cpu and paper presets), and the share
of a training step that the texture loss (render + SSIM) takes."""

from __future__ import annotations

import os
import time

import numpy as np
import torch

from uvmodel.uv.decode import object_hint
from uvmodel.train.commands import rgb2uv_datasets
from uvmodel.train.presets import rgb2uv_preset
from uvmodel.train.rgb2uv_task import RGB2UVTask, LossWeights

from graspeval.report.benchmark_section import machine_description, write_section

COMMAND = "make bench  (.venv/bin/python -m pytest -q -p no:xdist tests/benchmarks -o python_files='bm_*.py' -s)"
# (preset, training batch, inference batch, training steps timed): the paper's batch of 64 at 256 px does not
# fit a quick CPU measurement, so its per-sample figures come from smaller batches.
CASES = (("cpu", 16, 32, 6), ("paper", 4, 8, 3))


def _batch(name: str, n: int):
    p = rgb2uv_preset(name)
    task = RGB2UVTask(p.net, p.weights)
    train_set, _ = rgb2uv_datasets(p.net, p.augment, "assets/demo", None, 0, task.mapper)
    return p, task, torch.utils.data.default_collate([train_set[i] for i in range(n)])


def _step_seconds(task, model, batch, steps: int) -> float:
    opt = torch.optim.Adam(model.parameters(), 1e-4)
    times = []
    for i in range(steps + 1):
        t = time.perf_counter()
        loss, _ = task.loss(model, batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if i:  # the first step warms up
            times.append(time.perf_counter() - t)
    return float(np.median(times))


@torch.no_grad()
def _infer_seconds(model, batch, S: int, repeats: int = 3) -> float:
    model.eval()
    hint = object_hint(batch["object_centre"], batch["K"], S)
    model(batch["image"], hint)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        model(batch["image"], hint)
        times.append(time.perf_counter() - t)
    model.train()
    return float(np.median(times))


def test_bm_rgb2uv():
    rows = []
    for name, train_b, infer_b, steps in CASES:
        p, task, batch = _batch(name, max(train_b, infer_b))
        torch.manual_seed(0)
        model = task.build_model()
        tb = {k: v[:train_b] for k, v in batch.items()}
        ib = {k: v[:infer_b] for k, v in batch.items()}
        step = _step_seconds(task, model, tb, steps)
        no_tex = RGB2UVTask(p.net, LossWeights(**{**p.weights.__dict__, "texture": 0.0}), mapper=task.mapper)
        step_no_tex = _step_seconds(no_tex, model, tb, steps)
        infer = _infer_seconds(model, ib, p.net.image_size)
        share = max(step - step_no_tex, 0.0) / step
        rows.append(f"| {name} | {p.net.backbone}, {p.net.image_size} px, R {p.net.uv_resolution} | "
                    f"{sum(q.numel() for q in model.parameters()) / 1e6:.1f} M | {infer_b / infer:.1f} (batch {infer_b}) | "
                    f"{train_b / step:.1f} (batch {train_b}) | {step:.2f} s | {100 * share:.0f} % |")
        print(rows[-1])
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    table = "\n".join([
        "| preset | network | parameters | inference images/s | training samples/s | step | texture loss share |",
        "|---|---|---|---|---|---|---|", *rows])
    write_section("uvmodel RGB2UV: inference and training throughput on this CPU", f"""
Machine: {machine_description()}; torch {torch.__version__}, {torch.get_num_threads()} threads, CPU, float32;
load average after the run {load} (other jobs on the same cores inflate these figures).

Command: `{COMMAND}`

Demo-split crops through the preset's own data pipeline (augmented as in training). Training: median of
the timed steps after one warm-up, forward + the full loss + backward + Adam step, on a batch that is
already loaded. Inference: the network's forward alone (eval mode). "Texture loss share": the step time
minus the same step with the texture weight at 0 (no render, no SSIM), over the step time. The paper
preset's batch (64) is not timed here; its per-sample figures come from the batch shown.

{table}
""")
