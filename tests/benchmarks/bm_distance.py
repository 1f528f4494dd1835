"""Benchmark: exact surface distance per demo sample, size-class index with box bounds vs one KD-tree."""

from __future__ import annotations

import os
import time

import numpy as np

from graspeval.assets.objects import ObjectLibrary
from graspeval.geometry.distance import SurfaceIndex, surface_distance
from graspeval.io import read_hand_set
from graspeval.metrics.penetration import ObjectGeometry
from graspeval.paths import ASSETS_DIR

from graspeval.report.benchmark_section import machine_description, write_section

CUTOFF_M = 0.005  # what hand_object_metrics asks for (contact distance)
REPEATS = 3
COMMAND = "make bench  (.venv/bin/python -m pytest -q -p no:xdist tests/benchmarks/bm_distance.py -s)"


def test_bm_surface_distance():
    hs = read_hand_set(ASSETS_DIR / "demo" / "pred_medium.npz")
    library, geoms = ObjectLibrary(), {}
    per_object: dict[str, list[tuple[float, float]]] = {}
    for i, oid in enumerate(str(o) for o in hs.object_id):
        if oid not in geoms:
            model = library.get(oid)
            geoms[oid] = ObjectGeometry(model.vertices, model.faces)
        index = geoms[oid].surface
        single = SurfaceIndex(index.tris, index.centroid_tree, index.radius, index.vertex_tree)
        pose = hs.object_pose[i].astype(np.float64)
        local = (hs.hand_verts[i].astype(np.float64) - pose[:3, 3]) @ pose[:3, :3]
        best = [np.inf, np.inf]
        for _ in range(REPEATS):  # interleaved, so both see the same machine load
            for k, ix in enumerate((index, single)):
                t0 = time.perf_counter()
                d = surface_distance(local, ix, max_distance_m=CUTOFF_M).distance
                best[k] = min(best[k], time.perf_counter() - t0)
                if k == 0:
                    grouped = d
        assert np.array_equal(grouped, surface_distance(local, single, max_distance_m=CUTOFF_M).distance)
        per_object.setdefault(oid, []).append((best[0], best[1]))
    times = np.array([t for v in per_object.values() for t in v])
    new, old = 1000 * times.mean(axis=0)
    rows = sorted(per_object.items(), key=lambda kv: -np.mean([t[1] for t in kv[1]]))[:8]
    table = "\n".join(f"| {oid} | {len(v)} | {1000 * np.mean([t[0] for t in v]):.1f} | "
                      f"{1000 * np.mean([t[1] for t in v]):.1f} |" for oid, v in rows)
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    md = (f"Machine: {machine_description()}; load average after the run {load} (other jobs on the same cores "
          f"inflate the times, not the ratio).\nCommand: `{COMMAND}`.\n\n"
          f"Exact hand-vertex to object-surface distances ({CUTOFF_M * 1000:g} mm cutoff, as in hand_object_metrics) "
          f"for the {len(hs)} samples of assets/demo/pred_medium.npz, best of {REPEATS}, both indexes interleaved; "
          f"distances bit-identical. Mean per sample: size classes + box bounds {new:.1f} ms, one KD-tree with "
          f"sphere bounds {old:.1f} ms ({old / new:.2f}x).\n\n"
          "| slowest objects before | samples | now ms | before ms |\n|---|---|---|---|\n" + table + "\n")
    write_section("surface distance (bm_distance)", md)
    print(md)
