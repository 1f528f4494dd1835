"""How chaotic is SD? Per-sample SD under float-level perturbations of the demo files, and the set size it asks for.

Usage: python scripts/sd_chaos_study.py --out DIR [--workers 2] [--k 8] [--seed 0] [--write]

For the demo ground truth and the three noisy prediction files (assets/demo), runs the SD protocol
(pybullet, `obman`) on the file as given and on three perturbed copies: Gaussian noise of sigma 1e-7 m and
1e-6 m on every hand vertex (float32 rounding of a camera-frame coordinate is about 3e-8 m), and a rigid
0.1 mm shift of the whole scene (hand and object pose together). Per perturbation: how many samples'
SD changes by more than 0.01 and 0.5 cm, the largest change, the stable/unstable (2 cm) verdict flips, the
per-sample correlation and the change of the set's mean. Then K replicates per sample (`--sd-replicates K`,
the scene translated by sub-millimetre offsets) give each sample's simulation noise s_i, from which the
number of samples a set needs before its mean SD is stable to 0.05 cm (95 %) follows:
n >= (1.96 rms(s) / 0.05)^2 for single runs, divided by K + 1 for the replicated mean. Finally the CPU cost
per sample of K = 0, 2, 4, 8 (the SD hook in this process, pybullet only). Everything goes to DIR
(resumable runs) and, with --write, to reports/benchmarks.md ("SD chaos under float-level perturbation").
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from _common import ROOT, demo_samples, sd_hook_cost

FILES = ("gt", "pred_small", "pred_medium", "pred_large")
PERTURBATIONS = (("vertex noise 1e-7 m", "noise7"), ("vertex noise 1e-6 m", "noise6"), ("rigid shift 0.1 mm", "shift"))
SECTION = "SD chaos under float-level perturbation"
STABLE_CM = 2.0
TARGET_CM = 0.05
Z95 = 1.959963984540054


def _perturbed(src: Path, dst: Path, kind: str, seed: int) -> Path:
    """A copy of a schema v1 file with its hand vertices (or the whole scene) perturbed; float32 as stored."""
    from graspeval.io.schema import read_hand_set, write_hand_set

    if dst.is_file():
        return dst
    hs = read_hand_set(src)
    verts = hs.hand_verts.astype(np.float64)
    pose = hs.object_pose.astype(np.float64).copy()
    rng = np.random.default_rng(seed)
    if kind in ("noise7", "noise6"):
        verts = verts + rng.normal(0.0, 1e-7 if kind == "noise7" else 1e-6, size=verts.shape)
    else:
        direction = rng.normal(size=3)
        shift = 1e-4 * direction / np.linalg.norm(direction)
        verts = verts + shift
        pose[:, :3, 3] += shift
    write_hand_set(dst, sample_id=hs.sample_id, hand_verts=verts.astype(np.float32), hand_model=hs.hand_model,
                   object_id=hs.object_id, object_pose=pose.astype(np.float32))
    return dst


def _sd(pred: Path, out: Path, workers: int, replicates: int = 0, seed: int = 0) -> dict[str, dict]:
    """sample_id -> per-sample row of `graspeval sd` (pybullet only)."""
    from graspeval.report.rundir import load_run
    from graspeval.sd import SDRunConfig, run_sd

    run_sd(pred, out, SDRunConfig(engines=("pybullet",), workers=workers, progress=False, report=False,
                                  sd_replicates=replicates, seed=seed))
    return {r["sample_id"]: r for r in load_run(out).rows}


def _values(rows: dict[str, dict], key: str = "sd_cm") -> dict[str, float]:
    return {s: float(r[key]) for s, r in rows.items() if r.get(key) not in (None, "")}


def _change(base: dict[str, float], other: dict[str, float]) -> dict:
    ids = [s for s in base if s in other]
    a, b = np.array([base[s] for s in ids]), np.array([other[s] for s in ids])
    d = np.abs(b - a)
    flips = int(((a < STABLE_CM) != (b < STABLE_CM)).sum())
    return {"n": len(ids), "n_over_0.01": int((d > 0.01).sum()), "n_over_0.5": int((d > 0.5).sum()),
            "max_cm": float(d.max()), "flips": flips, "r": float(np.corrcoef(a, b)[0, 1]),
            "mean_shift_cm": float(b.mean() - a.mean())}


def _noise(rows: dict[str, dict], k: int) -> dict:
    """Per-sample simulation noise from K replicates: rms of s_i and the set sizes for TARGET_CM."""
    stds = np.array([float(r["sd_jitter_std_cm"]) for r in rows.values() if r.get("sd_jitter_std_cm") not in (None, "")])
    rms = float(np.sqrt((stds ** 2).mean()))
    single = int(np.ceil((Z95 * rms / TARGET_CM) ** 2))
    return {"k": k, "n": int(stds.size), "rms_std_cm": rms, "median_std_cm": float(np.median(stds)),
            "share_noisy_0.1": float((stds > 0.1).mean()), "n_needed_single": single,
            "n_needed_replicated": {kk: int(np.ceil(single / (kk + 1))) for kk in (2, 4, 8)}}


def _ulp(name: str) -> dict[str, dict]:
    """Per-sample SD (the hook in this process) of a demo file as given against one float64 ulp on every hand
    vertex coordinate, and against one ulp on the object pose's translation: what the last bit does."""
    from graspeval.physics.simulator import make_simulator

    sim = make_simulator("openhand-right", engines=("pybullet",))
    base, hand, pose = {}, {}, {}
    for sid, v, faces, model, p in demo_samples(name):
        base[sid] = sim(v, faces, model, p)["sd_cm"]
        again = sim(v.copy(), faces, model, p.copy())["sd_cm"]
        if again != base[sid]:
            raise AssertionError(f"{name} {sid}: the same float64 input gave {base[sid]} and {again}")
        hand[sid] = sim(np.nextafter(v, np.inf), faces, model, p)["sd_cm"]
        moved = p.copy()
        moved[:3, 3] = np.nextafter(moved[:3, 3], np.inf)
        pose[sid] = sim(v, faces, model, moved)["sd_cm"]
    clean = {s: b for s, b in base.items() if b is not None}
    return {"hand": _change(clean, {s: v for s, v in hand.items() if v is not None}),
            "pose": _change(clean, {s: v for s, v in pose.items() if v is not None})}


def _markdown(changes: dict, noise: dict, cost: dict, args) -> str:
    rows = []
    for name in FILES:  # the file perturbations (changes["ulp"] is its own table)
        for label, key in PERTURBATIONS:
            c = changes[name][key]
            rows.append(f"| {name} | {label} | {c['n_over_0.01']} / {c['n']} | {c['n_over_0.5']} | {c['max_cm']:.2f} | "
                        f"{c['flips']} | {c['r']:.3f} | {c['mean_shift_cm']:+.3f} |")
    nrows = [f"| {name} | {n['rms_std_cm']:.3f} | {n['median_std_cm']:.4f} | {n['share_noisy_0.1']:.0%} | "
             f"{n['n_needed_single']} | " + " | ".join(str(n['n_needed_replicated'][k]) for k in (2, 4, 8)) + " |"
             for name, n in noise.items()]
    crow = " | ".join(f"{cost[k]:.0f}" for k in sorted(cost))
    urows = [f"| {name} | {label} | {c['n_over_0.01']} / {c['n']} | {c['n_over_0.5']} | {c['max_cm']:.2f} | "
             f"{c['flips']} | {c['r']:.3f} | {c['mean_shift_cm']:+.3f} |"
             for name, u in changes.get("ulp", {}).items()
             for label, c in (("1 ulp, every hand vertex", u["hand"]), ("1 ulp, object translation", u["pose"]))]
    ulp = ("" if not urows else "\n\nThe last bit (float64, the SD hook called in one process; the same input twice "
           "gives the same SD bit for bit on every sample, checked):\n\n| file | perturbation | SD changed > 0.01 cm | "
           "> 0.5 cm | largest change cm | verdict flips | r | mean shift cm |\n|---|---|---|---|---|---|---|---|\n"
           + "\n".join(urows))
    return (f"Protocol `obman`, pybullet only. Command: `.venv/bin/python scripts/sd_chaos_study.py --out DIR "
            f"--workers {args.workers} --k {args.k} --seed {args.seed} --write`.\n\n"
            "Per-sample SD of each file against the same file perturbed (2 cm verdict; r: per-sample Pearson "
            "correlation; mean shift: change of the set's mean SD):\n\n"
            "| file | perturbation | SD changed > 0.01 cm | > 0.5 cm | largest change cm | verdict flips | r | "
            "mean shift cm |\n|---|---|---|---|---|---|---|---|\n" + "\n".join(rows) + ulp + "\n\n"
            f"Simulation noise per sample from K = {args.k} replicates (whole scene translated by offsets uniform in "
            "[-0.5, 0.5] mm per axis; s_i the standard deviation of sample i over its K + 1 runs), and the samples "
            f"a set needs before the 95 % simulation-noise half-width of its mean SD is at most {TARGET_CM} cm "
            "(n >= (1.96 rms(s) / 0.05)^2; with replicates the per-sample mean's noise is s_i / sqrt(K + 1)):\n\n"
            "| file | rms s_i cm | median s_i cm | samples with s_i > 0.1 cm | n, single run | n, K = 2 | n, K = 4 | "
            "n, K = 8 |\n|---|---|---|---|---|---|---|---|\n" + "\n".join(nrows) + "\n\n"
            f"CPU per sample of the SD hook (pybullet, first {args.cost_n} samples of pred_medium, one process, warm), "
            f"ms, K = {', '.join(str(k) for k in sorted(cost))}: {crow}.\n")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--k", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cost-n", type=int, default=30)
    parser.add_argument("--write", action="store_true", help="write the section of reports/benchmarks.md")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    changes, noise = {}, {}
    for name in FILES:
        src = ROOT / "assets" / "demo" / f"{name}.npz"
        base = _values(_sd(src, args.out / name / "base", args.workers))
        changes[name] = {}
        for i, (_, key) in enumerate(PERTURBATIONS):
            pert = _perturbed(src, args.out / name / f"{key}.npz", key, args.seed + i)
            changes[name][key] = _change(base, _values(_sd(pert, args.out / name / key, args.workers)))
        noise[name] = _noise(_sd(src, args.out / name / f"replicates{args.k}", args.workers, args.k, args.seed), args.k)
        print(name, json.dumps(changes[name]), json.dumps(noise[name]), flush=True)
    changes["ulp"] = {name: _ulp(name) for name in ("gt", "pred_medium")}
    print("ulp", json.dumps(changes["ulp"]), flush=True)
    cost = sd_hook_cost(args.cost_n, (0, 2, 4, 8))
    (args.out / "summary.json").write_text(json.dumps({"changes": changes, "noise": noise, "cost_ms": cost},
                                                      indent=2) + "\n")
    md = _markdown(changes, noise, cost, args)
    print(md)
    if args.write:
        from graspeval.report.benchmark_section import machine_description, write_section

        write_section(SECTION, f"Machine: {machine_description()}.\n\n{md}")


if __name__ == "__main__":
    main()
