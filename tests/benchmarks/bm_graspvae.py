"""Benchmark: GraspVAE's L_pene on the contact region versus the whole hand (the paper's "about 5x" speed-up), in
the lookup that training and `uvmodel refine` use (the object's SDF grid at the hand vertices), and whether the
loss is the same; plus what one refinement step costs in all, on the demo split with the committed checkpoints."""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from graspeval.report.benchmark_section import machine_description, write_section

COMMAND = "make bench  (.venv/bin/python -m pytest -q -p no:xdist tests/benchmarks -o python_files='bm_*.py' -s)"
REPO = Path(__file__).resolve().parents[2]
DEMO = REPO / "assets" / "demo"
MODELS = REPO / "assets" / "models"
REPEATS = 5


def _median_seconds(fn, repeats: int = REPEATS) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def _demo_batch(task, model):
    from uvmodel.infer.predict import load_rgb2uv, predict_dataset, write_prediction
    from uvmodel.train.graspvae_task import VAEDataset
    from uvmodel.uv import DataConfig, HandObjectDataset, SynthReader
    from uvmodel.uv.maps_file import load_maps

    rgb, _ = load_rgb2uv(MODELS / "rgb2uv_cpu.pt")
    with tempfile.TemporaryDirectory() as tmp:
        hds = HandObjectDataset(SynthReader(DEMO), DataConfig(image_size=64, uv_resolution=32, texture_target=False))
        write_prediction(Path(tmp) / "p.npz", *predict_dataset(rgb, hds, "object"), "openhand-right", {},
                         maps=Path(tmp) / "maps.npz")
        maps = load_maps(Path(tmp) / "maps.npz")
    ds = VAEDataset(SynthReader(DEMO), task.mapper, task.image_size, maps=maps, n_points=model.config.object_points)
    return torch.utils.data.default_collate([ds[i] for i in range(len(ds))])


def test_bm_graspvae_contact_region():
    from uvmodel.infer.refine import load_vae
    from uvmodel.train import losses

    torch.manual_seed(0)
    model, task, _ = load_vae(MODELS / "graspvae_cpu.pt")
    batch = _demo_batch(task, model)
    ids = list(batch["object_id"])
    with torch.no_grad():
        cond = model.condition(batch["object_points"])
        mu, _ = model.encode(batch["maps_in"], cond)
        V0 = task.decode_verts(model.decode(mu, cond, model.offset(batch["maps_in"])), batch["K"], batch["root_hat"])
        whole0 = task.object_sdf_values(V0, batch["object_pose"], ids)
    regions = {"true contact vertices (labels)": batch["contact"].bool(),
               "predicted contact mask (committed RGB2UV)": batch["region"].bool(),
               "proximity: z_0's vertices within 4 mm": whole0 < 0.004}
    n = len(ids)

    def lookup(region):
        return lambda: losses.penetration_loss(task.object_sdf_values(V0, batch["object_pose"], ids, region), region)

    t_all = _median_seconds(lookup(None))
    z = mu.clone()

    def step(region):
        def run():
            zz = z.clone().requires_grad_(True)
            V = task.decode_verts(model.decode(zz, cond, model.offset(batch["maps_in"])), batch["K"], batch["root_hat"])
            pene = losses.penetration_loss(task.object_sdf_values(V, batch["object_pose"], ids, region), region)
            (0.5 * zz.pow(2).sum(dim=1).mean() + pene).backward()
        return run

    s_all = _median_seconds(step(None), 3)
    inside_all = whole0 < 0
    depth = (-whole0).clamp(min=0)
    per_all = (depth * inside_all).sum(1) / inside_all.sum(1).clamp(min=1)
    rows = []
    for name, region in regions.items():
        t = _median_seconds(lookup(region))
        s = _median_seconds(step(region), 3)
        inside = inside_all & region
        per = (depth * inside).sum(1) / inside.sum(1).clamp(min=1)
        same = int(torch.isclose(per, per_all, rtol=0, atol=1e-9).sum())
        holds = int(((inside_all & ~region).sum(1) == 0).sum())
        rows.append(f"| {name} | {region.sum(1).double().mean():.0f} | {t * 1e3 / n:.3f} | {t_all / t:.1f}x | "
                    f"{s * 1e3 / n:.2f} | {s_all / s:.2f}x | {holds}/{n} | {same}/{n} |")
        assert np.isfinite(t) and t > 0
    penetrating = int((inside_all.sum(1) > 0).sum())
    write_section("GraspVAE L_pene: contact region vs whole hand (uvmodel refine / training)", f"""
The committed GraspVAE (`assets/models/graspvae_cpu.pt`) on the {n} demo samples, starting hands decoded from z_0 = mu
of the committed RGB2UV's maps ({penetrating} of {n} penetrate). L_pene is looked up in the object's SDF grid (what
training and `uvmodel refine` use) at all {V0.shape[1]:,} vertices, or only at a region's vertices
(`VAETask.object_sdf_values(..., region)`). "Step" is one refinement step (decode, L_KL + L_pene, backward), the whole
batch at once; medians of {REPEATS} (steps: 3) repeats, {torch.get_num_threads()} torch threads.

| region | vertices (mean) | L_pene ms/sample | speed-up | step ms/sample | step speed-up | region holds every inside vertex | same L_pene |
|---|---|---|---|---|---|---|---|
| whole hand | {V0.shape[1]:,} | {t_all * 1e3 / n:.3f} | 1x | {s_all * 1e3 / n:.2f} | 1x | {n}/{n} | {n}/{n} |
{chr(10).join(rows)}

The lookup is a trilinear sample of a 64^3 grid, cheap next to decoding the hand and its backward pass: the region
speeds up the L_pene term, much less the step (the paper's ~5x is about an inside test on the mesh; graspeval's
winding-number version is in "UV contact region vs whole hand" above). An empty region's step is fast only because
no gradient flows back through the decoder. "Same L_pene": the region's loss equals the whole hand's, per sample
(1e-9 m): true only when the region holds every vertex inside the object. The committed RGB2UV's contact head
predicts (almost) no contact, so its region is (almost) empty and L_pene is zero there - refinement would only pull z
towards 0 - hence `--region proximity` (the contact labels' 4 mm rule applied to the starting hand), which keeps
the loss the same here.

{machine_description()}; torch {torch.__version__}; OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}. Command: `{COMMAND}`.
""")
