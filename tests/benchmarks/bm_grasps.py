"""Benchmark: grasps per second of grasp synthesis, the demo split's rules against the grasp bank's speed options."""

from __future__ import annotations

import os
import time

import numpy as np
import torch
import torch._dynamo  # noqa: F401  (the first Adam imports it, 4 s: not part of the rate)

from graspeval.report.benchmark_section import machine_description, write_section
from uvmodel.data.bank import BANK_SYNTH
from uvmodel.data.grasps import GraspSynthConfig, synthesize_grasps
from uvmodel.hand import HandLayer

OBJECTS = ("006_mustard_bottle", "025_mug", "004_sugar_box")
PER_OBJECT = 8
SEED = 0
COMMAND = "make bench  (.venv/bin/python -m pytest -q -p no:xdist tests/benchmarks -o python_files='bm_*.py' -s)"
BANK_GRASPS = 6000


def _run(config) -> dict:
    layer = HandLayer("openhand-right")
    cpu0 = time.process_time()
    sets = [synthesize_grasps(oid, PER_OBJECT, SEED, config, layer=layer) for oid in OBJECTS]
    cpu = time.process_time() - cpu0
    n = sum(len(s) for s in sets)
    seconds = sum(s.wall_s for s in sets)
    return {"grasps": n, "seconds": seconds, "cpu_s": cpu, "rate": n / cpu,
            "candidates": sum(s.n_candidates for s in sets), "rejected": sum(s.n_rejected for s in sets),
            "pd_mm": 1000 * float(np.mean([c.pd_m for s in sets for c in s.checks])),
            "parts": float(np.mean([c.n_parts_in_contact for s in sets for c in s.checks])),
            "sd_cm": 100 * float(np.nanmean(np.concatenate([s.sd_m for s in sets])))}


def test_bm_grasps():
    before = torch.get_num_threads()
    torch.set_num_threads(1)  # as `uvmodel synth` and `uvmodel bank` run (their bytes depend on it)
    try:
        rows, rates = [], {}
        for name, config in (("demo split's rules (`GraspSynthConfig()`)", GraspSynthConfig()),
                             ("grasp bank (`uvmodel.data.bank.BANK_SYNTH`)", BANK_SYNTH)):
            r = _run(config)
            rates[name] = r["rate"]
            rows.append(f"| {name} | {r['grasps']} | {r['candidates']} | {100 * r['rejected'] / r['candidates']:.0f} % "
                        f"| {r['cpu_s']:.1f} | {r['seconds']:.1f} | {r['rate']:.3f} | {r['pd_mm']:.2f} | "
                        f"{r['sd_cm']:.2f} | {r['parts']:.1f} | {BANK_GRASPS / (2 * r['rate']) / 60:.0f} |")
            print(rows[-1])
    finally:
        torch.set_num_threads(before)
    speedup = list(rates.values())[1] / list(rates.values())[0]
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    table = "\n".join([
        "| synthesis | grasps | candidates | rejected | CPU seconds | wall seconds | grasps per CPU second | mean PD mm | "
        f"mean SD cm | parts in contact | minutes for {BANK_GRASPS:,} grasps, 2 workers |",
        "|---|---|---|---|---|---|---|---|---|---|---|", *rows])
    write_section("grasp synthesis: grasps per second", f"""
Machine: {machine_description()}; torch {torch.__version__}, 1 thread (as `uvmodel synth` / `uvmodel bank` run);
load average after the run {load} (other jobs on the same cores inflate these figures).

Command: `{COMMAND}`

`synthesize_grasps` for {PER_OBJECT} accepted grasps of each of {', '.join(OBJECTS)} (seed {SEED}), one
process: Adam against the object's SDF, then PD, contact and SIV, then SD (the rejection rules are the same in
both rows: PD <= 3 mm, SIV <= 1 cm^3, >= 3 parts in contact, SD <= 2 cm). The first row is synthesis as the
demo split was made, the same grasps bit for bit as before the bank (at commit 59edc35 the same run took 60.1
CPU s, 0.399 grasps per CPU second). The bank's options: 150 Adam steps per candidate instead of 250, the hand
normals that orient the object-into-hand term refreshed every 10 steps instead of every step, and rounds after
the first sized by the acceptance so far (fewer small rounds). In both rows SIV is computed only for candidates
that pass PD and contact (the rule never reads it for the others). Rates are per CPU second of this process (`time.process_time`), which other jobs on
the machine disturb far less than the wall time; the last column assumes two workers on two free cores at that
rate (one object per task). Speed-up of the bank's options over the demo split's rules: {speedup:.2f} x.

{table}
""")
