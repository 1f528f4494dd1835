"""What a replicated SD costs, and why its replicates rebuild the scene rather than reset a pose.

Usage: python scripts/sd_replicate_cost.py [--n 30] [--k 4] [--seed 0] [--write]

On the first --n samples of the demo's pred_medium, in one process (pybullet, protocol ``obman``, warm):

1. where a protocol run's CPU goes: building the world (reset, the hand's and the object's OBJ files, the
   collision shapes, the bodies) against its 35 steps;
2. the shortcut the issue proposed: bodies built once and, per replicate, the world rewound with
   ``saveState``/``restoreState`` and only the two bodies' poses moved by the offset. Measured: its CPU per
   replicate, whether a rewound unperturbed run repeats the first one bit for bit, and the per-sample
   spread s_i it finds against the spread of the replicates as ``--sd-replicates`` makes them (the whole
   scene's vertices translated and the world rebuilt, ``graspeval.physics.jitter``) with the same offsets;
3. the CPU per sample of the SD hook for K = 0, 2, 4, 8 (``time.process_time``, so another process on the
   machine slows the wall clock, not this figure much).

With --write, the section "SD replicates: cost per K and the pose-reset shortcut" of reports/benchmarks.md.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from _common import demo_samples, sd_hook_cost

SECTION = "SD replicates: cost per K and the pose-reset shortcut"


def _pose_reset_runs(session, scene, offsets: np.ndarray) -> tuple[float, float, list[float], float]:
    """(build CPU s, unperturbed SD m, [SD m per offset], rewound unperturbed SD m) with the bodies built once."""
    from graspeval.physics.config import check_sim_inputs

    hand_verts, faces, model, pose, parts, com = scene
    p, cid = session._p, session._cid
    verts, faces, pose = check_sim_inputs(hand_verts, faces, parts, pose)
    rot = pose[:3, :3]
    com_start = rot @ com + pose[:3, 3]
    t0 = time.process_time()
    session._reset_world()
    session._create_hand(session._hand_shape_ids(verts, faces, None))
    hand = p.getNumBodies(physicsClientId=cid) - 1
    obj = session._create_object(session._object_shape(session._centred_parts(None, parts, com), rot), com_start)
    state = p.saveState(physicsClientId=cid)
    build = time.process_time() - t0

    def run(offset: np.ndarray | None) -> float:
        p.restoreState(state, physicsClientId=cid)
        start = com_start
        if offset is not None:
            start = com_start + offset
            p.resetBasePositionAndOrientation(hand, offset.tolist(), [0, 0, 0, 1], physicsClientId=cid)
            p.resetBasePositionAndOrientation(obj, start.tolist(), [0, 0, 0, 1], physicsClientId=cid)
        for _ in range(session.config.n_steps):
            p.stepSimulation(physicsClientId=cid)
        pos, _ = p.getBasePositionAndOrientation(obj, physicsClientId=cid)
        return float(np.linalg.norm(np.asarray(pos) - start))

    first = run(None)
    values = [run(o) for o in offsets]
    again = run(None)
    p.removeState(state, physicsClientId=cid)
    return build, first, values, again


def measure(n: int, k: int, seed: int) -> dict:
    from graspeval.physics.config import SimConfig
    from graspeval.physics.jitter import jitter_offsets, translate_scene
    from graspeval.physics.pybullet_sd import PybulletSession
    from graspeval.physics.simulator import _object_parts

    offsets = jitter_offsets(k, seed)
    rows = []
    with PybulletSession(SimConfig()) as session:
        for sid, verts, faces, model, pose in demo_samples("pred_medium")[:n]:
            parts, com = _object_parts(model, "obman", None)
            t0 = time.process_time()
            single = session.simulate(verts, faces, parts, pose, object_com=com).sd_m
            run_cpu = time.process_time() - t0
            rebuilt = [session.simulate(*translate_scene(verts, pose, o)[:1], faces, parts,
                                        translate_scene(verts, pose, o)[1], object_com=com).sd_m for o in offsets]
            t0 = time.process_time()
            build, first, reset, again = _pose_reset_runs(session, (verts, faces, model, pose, parts, com), offsets)
            reset_cpu = (time.process_time() - t0 - build) / (k + 2)
            rows.append({"sample": sid, "single_cm": 100 * single, "run_cpu_s": run_cpu, "build_cpu_s": build,
                         "reset_run_cpu_s": reset_cpu, "first_equal": first == single, "again_equal": again == single,
                         "rebuilt_cm": [100 * v for v in rebuilt], "reset_cm": [100 * v for v in reset]})
    return {"n": n, "k": k, "seed": seed, "rows": rows, "cost_ms": sd_hook_cost(n, (0, 2, 4, 8))}


def _markdown(doc: dict) -> str:
    rows, n, k = doc["rows"], doc["n"], doc["k"]
    run = 1000 * np.mean([r["run_cpu_s"] for r in rows])
    build = 1000 * np.mean([r["build_cpu_s"] for r in rows])
    reset_run = 1000 * np.mean([r["reset_run_cpu_s"] for r in rows])
    s_rebuilt = np.array([np.std([r["single_cm"], *r["rebuilt_cm"]], ddof=1) for r in rows])
    s_reset = np.array([np.std([r["single_cm"], *r["reset_cm"]], ddof=1) for r in rows])
    first = sum(r["first_equal"] for r in rows)
    again = sum(r["again_equal"] for r in rows)
    zero = int((s_reset < 1e-4).sum())
    cost = doc["cost_ms"]
    return (f"First {n} samples of pred_medium, protocol `obman`, pybullet, one process, CPU time "
            f"(`time.process_time`). Command: `.venv/bin/python scripts/sd_replicate_cost.py --n {n} --k {k} "
            f"--seed {doc['seed']} --write`.\n\n"
            "CPU per sample of the SD hook (pybullet only), ms:\n\n"
            "| K | 0 | 2 | 4 | 8 |\n|---|---|---|---|---|\n"
            f"| CPU ms per sample | {' | '.join(f'{cost[key]:.0f}' for key in sorted(cost))} |\n"
            f"| relative to K = 0 | {' | '.join(f'{cost[key] / cost[min(cost)]:.2f}' for key in sorted(cost))} |\n\n"
            f"A protocol run: {run:.0f} ms, of which building the world (reset, OBJ files, collision shapes, bodies) "
            f"is {build:.0f} ms ({100 * build / run:.0f} %) and the 35 steps the rest: a replicate costs about one "
            "run whatever is shared, because the steps are the cost.\n\n"
            f"The pose-reset shortcut (bodies built once; per replicate `restoreState` and the two bodies' poses "
            f"moved by the offset), with the same {k} offsets:\n\n"
            f"- CPU per replicate {reset_run:.0f} ms against {run:.0f} ms for a rebuilt one "
            f"({100 * (1 - reset_run / run):.0f} % less);\n"
            f"- the first run on the freshly built world equals the protocol's run on {first} / {n} samples; the run "
            f"after `restoreState` to the saved start equals it on {again} / {n}: the rewind is not exact "
            "(not traced further; Bullet's overlapping-pair and contact caches are a likely cause);\n"
            f"- the spread it finds over the set is about the same: rms s_i {np.sqrt(np.mean(s_reset ** 2)):.3f} cm "
            f"(median {np.median(s_reset):.4f} cm) against {np.sqrt(np.mean(s_rebuilt ** 2)):.3f} cm (median "
            f"{np.median(s_rebuilt):.4f} cm) for replicates as `--sd-replicates` makes them; per sample the two "
            f"disagree (correlation of s_i {np.corrcoef(s_reset, s_rebuilt)[0, 1]:.2f}; no spread at all, s_i < "
            f"1e-4 cm, on {zero} / {n} samples against {int((s_rebuilt < 1e-4).sum())} / {n}).\n\n"
            "Not adopted: it saves about a tenth of a replicate, and since the rewind is not exact its replicates "
            "start from another internal state than the protocol's run, not from the protocol's scene translated. "
            "Replicates rebuild the translated scene (`graspeval.physics.jitter.translate_scene`) in the one pybullet "
            "connection of the worker; each object's centred parts are prepared once per worker either way.\n")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=30)
    parser.add_argument("--k", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=str, default=None, help="also write the measurements here")
    parser.add_argument("--write", action="store_true", help="write the section of reports/benchmarks.md")
    args = parser.parse_args(argv)
    doc = measure(args.n, args.k, args.seed)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(doc, f, indent=1)
    md = _markdown(doc)
    print(md)
    if args.write:
        from graspeval.report.benchmark_section import machine_description, write_section

        write_section(SECTION, f"Machine: {machine_description()}.\n\n{md}")


if __name__ == "__main__":
    main()
