"""Benchmark: milliseconds per 256x256 image for uvmodel.render's rasterize + interpolate (hand, object)."""

from __future__ import annotations

import os
import time

import numpy as np
import torch

from graspeval.paths import HANDS_DIR, OBJECTS_DIR
from uvmodel.render import interpolate, rasterize

from graspeval.report.benchmark_section import machine_description, write_section

SIZE = 256
FOCAL_PX = 600.0  # hand and bottle at 0.5 m fill about a third of the image, like a cropped sample
DISTANCE_M = 0.5
REPEATS = 15
COMMAND = "make bench  (.venv/bin/python -m pytest -q -p no:xdist tests/benchmarks -o python_files='bm_*.py' -s)"


def _meshes():
    hand = np.load(HANDS_DIR / "openhand_right.npz")
    obj = np.load(OBJECTS_DIR / "006_mustard_bottle" / "mesh.npz")
    hand_v = torch.tensor(hand["v_template"], dtype=torch.float32)
    obj_v = torch.tensor(obj["vertices"], dtype=torch.float32)
    hand_f = torch.tensor(hand["faces"].astype(np.int64))
    obj_f = torch.tensor(obj["faces"].astype(np.int64))
    # Hand beside the object, both centred together on the optical axis at DISTANCE_M.
    hand_v = hand_v - hand_v.mean(0) + torch.tensor([-0.06, 0.0, -0.03])
    obj_v = obj_v - obj_v.mean(0) + torch.tensor([0.04, 0.0, 0.0])
    both_v, both_f = torch.cat([hand_v, obj_v]), torch.cat([hand_f, obj_f + len(hand_v)])
    return {"hand (1,646 V / 3,266 F)": (hand_v, hand_f),
            "mustard bottle (8,194 V / 16,384 F)": (obj_v, obj_f),
            "hand + bottle (19,650 F)": (both_v, both_f)}


def _batch(verts, batch, seed=0):
    """``batch`` seeded random rotations of the mesh about its centre, placed at DISTANCE_M."""
    g = torch.Generator().manual_seed(seed)
    axis_angle = (torch.rand(batch, 3, generator=g) - 0.5) * 1.0
    angle = axis_angle.norm(dim=1, keepdim=True)
    k = axis_angle / angle
    kx = torch.zeros(batch, 3, 3)
    kx[:, 0, 1], kx[:, 0, 2], kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    kx = kx - kx.transpose(1, 2)
    s, c = angle.sin()[..., None], angle.cos()[..., None]
    rot = torch.eye(3) + s * kx + (1 - c) * kx @ kx
    return verts @ rot.transpose(1, 2) + torch.tensor([0.0, 0.0, DISTANCE_M])


def _intrinsics(batch):
    K = torch.tensor([[FOCAL_PX, 0.0, SIZE / 2], [0.0, FOCAL_PX, SIZE / 2], [0.0, 0.0, 1.0]])
    return K.expand(batch, 3, 3)


def _times_ms(fn):
    """(median, best) milliseconds of REPEATS calls after one warm-up, and the last result."""
    fn()
    times = []
    for _ in range(REPEATS):
        t = time.perf_counter()
        out = fn()
        times.append((time.perf_counter() - t) * 1e3)
    return float(np.median(times)), min(times), out


def test_bm_render():
    rows = []
    for name, (verts, faces) in _meshes().items():
        colors = torch.rand(verts.shape[0], 3, generator=torch.Generator().manual_seed(0))
        for batch in (1, 8):
            v, K = _batch(verts, batch), _intrinsics(batch)
            attr = colors.expand(batch, -1, -1)
            r_ms, r_best, frags = _times_ms(lambda: rasterize(v, faces, K, (SIZE, SIZE)))
            i_ms, i_best, _ = _times_ms(lambda: interpolate(attr, faces, frags))
            coverage = float(frags.mask.float().mean()) * 100
            rows.append(f"| {name} | {batch} | {r_ms / batch:.1f} ({r_best / batch:.1f}) | "
                        f"{i_ms / batch:.2f} ({i_best / batch:.2f}) | {(r_ms + i_ms) / batch:.1f} "
                        f"({(r_best + i_best) / batch:.1f}) | {coverage:.0f} % |")
            print(rows[-1])
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    table = "\n".join([
        "| mesh | batch | rasterize ms/image | interpolate (C=3) ms/image | total ms/image | pixels covered |",
        "|---|---|---|---|---|---|", *rows])
    write_section("uvmodel.render: rasterize + interpolate, 256x256", f"""
Machine: {machine_description()}; torch {torch.__version__}, {torch.get_num_threads()} threads, CPU, float32;
load average after the run {load} (other jobs on the same cores inflate these figures).

Command: `{COMMAND}`

Meshes from assets/ (openhand_right v_template / faces, 006_mustard_bottle mesh.npz) centred
{DISTANCE_M} m in front of a pinhole camera (f = {FOCAL_PX:.0f} px, principal point at the image centre),
each batch element under its own seeded random rotation; median (best) of {REPEATS} runs after one
warm-up, divided by the batch size. `interpolate` reuses the fragments (per-vertex colours, 3 channels).

{table}
""")
