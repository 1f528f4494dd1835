"""The bias of the cached SD protocols against obman-exact, with intervals, as a function of the prediction's error.

Usage: python scripts/sd_bias_study.py --out DIR [--replicates 4] [--workers 2] [--pushed 42]
           [--rows reports/table/rows] [--write]

Sets: the demo's ground truth and its three prediction files (assets/demo), and ``pushed``: the first
``--pushed`` ground-truth hands moved toward their object's centre by 0, 3, 6, 9, 12 and 15 mm (PD from 0 to
beyond 15 mm, the range of published methods). Each set is simulated by ``graspeval sd --engines pybullet``
in ``obman`` (the default: committed coacd parts), ``obman-vhacd`` (V-HACD once per object, cached) and
``obman-exact`` (obman_train step for step, V-HACD on every pose), each with ``--sd-replicates K`` so that
every mean carries its simulation noise; PD and MPJPE come from ``graspeval evaluate --no-sim`` against the
ground truth. ``--rows DIR`` adds ``uvmodel benchmark``'s rows (DIR/ROW/pred.npz: Table 1's methods on the demo
split) as sets, and compares every pair of rows under each protocol: do the cached protocols order methods as
obman-exact does? All runs resume (DIR/<set>/<mode>).

Per set and mode: the mean paired difference mode - obman-exact with its 95 % interval (paired bootstrap
over samples, widened in quadrature by both runs' simulation noise, as ``graspeval compare`` does), and the
same pooled over all sets in bins of PD (the sets share scenes, so the bins describe; their n overstates the
independent samples). ``--write`` puts the table into reports/benchmarks.md (section
"SD bias against obman-exact") and the plot into reports/sd_bias.png.
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SECTION = "SD bias against obman-exact"
PLOT = ROOT / "reports" / "sd_bias.png"
MODES = ("obman", "obman-vhacd", "obman-exact")
PUSH_MM = (0.0, 4.0, 8.0, 12.0, 16.0, 20.0)
PD_BINS_MM = (0.0, 1.0, 3.0, 6.0, 10.0, np.inf)
LABELS = {"gt": "demo ground truth", "pred_small": "demo pred_small", "pred_medium": "demo pred_medium",
          "pred_large": "demo pred_large", "pushed": "ground truth pushed 0-20 mm into the object"}


def pushed_file(gt: Path, dst: Path, n: int) -> Path:
    """The first ``n`` ground-truth hands moved toward their object's vertex mean by each of PUSH_MM (mm)."""
    from graspeval.assets.objects import ObjectLibrary
    from graspeval.io import read_hand_set, write_hand_set

    hs, lib = read_hand_set(gt), ObjectLibrary()
    ids, verts, joints, objs, poses = [], [], [], [], []
    for i in range(min(n, len(hs.sample_id))):
        pose = hs.object_pose[i].astype(np.float64)
        centre = lib.get(str(hs.object_id[i])).vertices.mean(axis=0) @ pose[:3, :3].T + pose[:3, 3]
        hand = hs.hand_verts[i].astype(np.float64)
        direction = centre - hand.mean(axis=0)
        direction /= np.linalg.norm(direction)
        for mm in PUSH_MM:
            shift = direction * mm / 1000.0
            ids.append(f"{hs.sample_id[i]}-push{mm:02.0f}")
            verts.append(hand + shift)
            joints.append(hs.hand_joints[i].astype(np.float64) + shift)
            objs.append(str(hs.object_id[i]))
            poses.append(pose)
    return write_hand_set(dst, sample_id=ids, hand_verts=np.array(verts, np.float32), hand_model=hs.hand_model,
                          object_id=objs, object_pose=np.array(poses, np.float32),
                          hand_joints=np.array(joints, np.float32))


def pushed_gt(gt: Path, dst: Path, n: int) -> Path:
    """The ground truth of ``pushed``: each sample's unmoved hand under the pushed ids."""
    from graspeval.io import read_hand_set, write_hand_set

    hs = read_hand_set(gt)
    idx = [i for i in range(min(n, len(hs.sample_id))) for _ in PUSH_MM]
    return write_hand_set(dst, sample_id=[f"{hs.sample_id[i]}-push{mm:02.0f}" for i in range(min(n, len(hs.sample_id)))
                                          for mm in PUSH_MM],
                          hand_verts=hs.hand_verts[idx], hand_model=hs.hand_model,
                          object_id=[str(hs.object_id[i]) for i in idx], object_pose=hs.object_pose[idx],
                          hand_joints=hs.hand_joints[idx])


def _matching_gt(gt: Path, pred: Path, dst: Path) -> Path:
    """``gt``, or its samples of ``pred`` (written to ``dst``) when the prediction holds only some of them."""
    from graspeval.io import read_hand_set, write_hand_set

    want, hs = list(read_hand_set(pred).sample_id), read_hand_set(gt)
    if list(hs.sample_id) == want:
        return gt
    idx = [list(hs.sample_id).index(i) for i in want]
    return write_hand_set(dst, sample_id=want, hand_verts=hs.hand_verts[idx], hand_model=hs.hand_model,
                          object_id=[hs.object_id[i] for i in idx], object_pose=hs.object_pose[idx],
                          hand_joints=hs.hand_joints[idx])


def _rows(run_dir: Path) -> dict[str, dict[str, str]]:
    with open(run_dir / "per_sample.csv", newline="") as fh:
        return {row["sample_id"]: row for row in csv.DictReader(fh)}


def _float(row: dict[str, str], key: str) -> float | None:
    value = row.get(key, "")
    return float(value) if value not in ("", None) else None


def run_set(name: str, pred: Path, gt: Path, out: Path, replicates: int, workers: int) -> dict:
    """Every mode's SD run and the geometry run of one set; {mode: {sample: (sd, std)}, 'pd', 'mpjpe', walls}."""
    from graspeval.evaluate import EvaluateConfig, evaluate
    from graspeval.sd import SDRunConfig, run_sd

    data: dict = {"wall_s": {}}
    for mode in MODES:
        t0 = time.perf_counter()
        metrics = run_sd(pred, out / mode, SDRunConfig(engines=("pybullet",), protocol=mode, workers=workers,
                                                       sd_replicates=replicates, progress=False, report=False))
        wall_file = out / mode / "first_wall_s.txt"  # the first (not resumed) run's wall time, for the report
        if not wall_file.is_file():
            wall_file.write_text(f"{time.perf_counter() - t0:.1f}\n")
        data["wall_s"][mode] = float(wall_file.read_text())
        rows = _rows(out / mode)
        data[mode] = {i: (_float(r, "sd_cm"), _float(r, "sd_jitter_std_cm")) for i, r in rows.items()
                      if _float(r, "sd_cm") is not None}
        data[mode + "_noise"] = metrics.get("sd_noise_cm")
        print(f"{name} {mode}: {len(data[mode])} samples, {data['wall_s'][mode]:.0f} s", flush=True)
    evaluate(pred, out / "geometry", _matching_gt(gt, pred, out / "gt.npz"),
             EvaluateConfig(simulate=False, workers=workers, progress=False, report=False))
    geo = _rows(out / "geometry")
    data["pd"] = {i: _float(r, "pd_mm") for i, r in geo.items()}
    data["mpjpe"] = {i: _float(r, "mpjpe_cm") for i, r in geo.items()}
    return data


def paired_values(a_runs: dict, b_runs: dict, ids: list[str], replicates: int, seed: int = 0) -> dict:
    """b - a over ``ids`` ({sample: (sd, std)} each): mean, its 95 % interval (bootstrap, widened by both runs'
    simulation noise as graspeval compare widens it)."""
    from graspeval.physics.jitter import noise_half_width
    from graspeval.report.bootstrap import paired_bootstrap_ci
    from graspeval.report.compare import with_sim_noise

    a = np.array([a_runs[i][0] for i in ids])
    b = np.array([b_runs[i][0] for i in ids])
    ci = paired_bootstrap_ci(b - a, seed=seed)
    noise = float(np.hypot(*(noise_half_width(np.array([r[i][1] or 0.0 for i in ids]), replicates)
                             for r in (a_runs, b_runs))))
    wide = with_sim_noise({"mean": ci.mean, "low": ci.low, "high": ci.high}, noise)
    return {"n": len(ids), "mean_a_cm": float(a.mean()), "mean_b_cm": float(b.mean()),
            "diff_cm": float(wide["mean"]), "low_cm": float(wide["low"]), "high_cm": float(wide["high"]),
            "sim_noise_cm": noise, "rel": float(wide["mean"] / a.mean()), "rel_low": float(wide["low"] / a.mean()),
            "rel_high": float(wide["high"] / a.mean()),
            "agreement": float(np.mean((a < 2.0) == (b < 2.0))), "pearson_r": float(np.corrcoef(a, b)[0, 1])}


def paired(data: dict, mode: str, ids: list[str], replicates: int) -> dict:
    """mode - obman-exact over ``ids`` of one set."""
    out = paired_values(data["obman-exact"], data[mode], ids, replicates)
    return out | {"mean_exact_cm": out["mean_a_cm"], "mean_mode_cm": out["mean_b_cm"]}


def row_pairs(sets: dict[str, dict], replicates: int) -> list[dict]:
    """Every pair of table rows: b - a in each mode, and whether the modes give the same verdict."""
    rows = [n for n in sets if n.startswith("row_")]
    out = []
    for k, a in enumerate(rows):
        for b in rows[k + 1:]:
            ids = sorted(set(_common(sets[a])) & set(_common(sets[b])))
            entry = {"a": a[4:], "b": b[4:], "n": len(ids)}
            for mode in MODES:
                entry[mode] = paired_values(sets[a][mode], sets[b][mode], ids, replicates)
            verdicts = {m: _verdict(entry[m]) for m in MODES}
            entry["verdicts"] = verdicts
            entry["same_as_exact"] = {m: verdicts[m] == verdicts["obman-exact"] for m in ("obman", "obman-vhacd")}
            out.append(entry)
    return out


def _common(data: dict) -> list[str]:
    ids = set(data["obman-exact"]) & set(data["obman"]) & set(data["obman-vhacd"])
    return sorted(i for i in ids if data["pd"].get(i) is not None)


def analyse(sets: dict[str, dict], replicates: int) -> dict:
    out: dict = {"sets": {}, "bins": []}
    for name, data in sets.items():
        ids = _common(data)
        out["sets"][name] = {"pd_mm": float(np.mean([data["pd"][i] for i in ids])),
                             "mpjpe_cm": (float(np.mean([data["mpjpe"][i] for i in ids]))
                                          if all(data["mpjpe"].get(i) is not None for i in ids) else None),
                             **{m: paired(data, m, ids, replicates) for m in ("obman", "obman-vhacd")},
                             "wall_s": data["wall_s"]}
    pooled: dict = {m: {} for m in MODES} | {"pd": {}}
    for name, data in sets.items():
        for i in _common(data):
            for m in MODES:
                pooled[m][f"{name}/{i}"] = data[m][i]
            pooled["pd"][f"{name}/{i}"] = data["pd"][i]
    for lo, hi in zip(PD_BINS_MM[:-1], PD_BINS_MM[1:]):
        ids = sorted(i for i, pd in pooled["pd"].items() if lo <= pd < hi)
        if len(ids) < 5:
            continue
        out["bins"].append({"pd_low_mm": lo, "pd_high_mm": None if np.isinf(hi) else hi,
                            "pd_mean_mm": float(np.mean([pooled["pd"][i] for i in ids])),
                            **{m: paired(pooled, m, ids, replicates) for m in ("obman", "obman-vhacd")}})
    out["row_pairs"] = row_pairs(sets, replicates)
    return out


def _label(name: str) -> str:
    return LABELS.get(name) or f"Table 1 row {name[4:]}"


def _cell(s: dict) -> str:
    return (f"{s['diff_cm']:+.3f} [{s['low_cm']:+.3f}, {s['high_cm']:+.3f}] "
            f"({100 * s['rel']:+.0f} % [{100 * s['rel_low']:+.0f}, {100 * s['rel_high']:+.0f}])")


def _verdict(s: dict) -> str:
    return "lower" if s["high_cm"] < 0 else "higher" if s["low_cm"] > 0 else "not resolved"


def reading(result: dict) -> str:
    """The section's findings in words, from its numbers."""
    parts = []
    for mode in ("obman", "obman-vhacd"):
        resolved = [b for b in result["bins"] if _verdict(b[mode]) != "not resolved"]
        if not resolved:
            parts.append(f"{mode}: no PD bin's interval excludes 0 (relative differences "
                         f"{min(100 * b[mode]['rel'] for b in result['bins']):+.0f} to "
                         f"{max(100 * b[mode]['rel'] for b in result['bins']):+.0f} %)")
        else:
            parts.append(f"{mode}: {_verdict(resolved[0][mode])} than obman-exact from PD {resolved[0]['pd_low_mm']:g} "
                         f"mm on (" + ", ".join(f"{100 * b[mode]['rel']:+.0f} % at {b['pd_mean_mm']:.1f} mm"
                                                 for b in resolved) + "), unresolved below")
    pairs = result["row_pairs"]
    if pairs:
        for mode in ("obman", "obman-vhacd"):
            wrong = [e for e in pairs if not e["same_as_exact"][mode]]
            common = set.intersection(*({e["a"], e["b"]} for e in wrong)) if wrong else set()
            which = (f"; every other pair involves {', '.join(sorted(common))}" if common else
                     "; the others: " + ", ".join(f"{e['a']} vs {e['b']}" for e in wrong) if wrong else "")
            parts.append(f"on Table 1's rows {mode} gives obman-exact's verdict on {len(pairs) - len(wrong)} of "
                         f"{len(pairs)} pairs{which}")
    return "; ".join(parts) + "."


def markdown(result: dict, args) -> str:
    lines = ["Difference = mode - obman-exact in mean SD, cm (and relative to obman-exact's mean), 95 % interval: "
             "paired bootstrap over samples widened in quadrature by both runs' simulation noise "
             f"(--sd-replicates {args.replicates}). \"lower\": the interval lies below 0.", "",
             "| set | n | PD mm | MPJPE cm | SD obman-exact cm | obman - exact | | obman-vhacd - exact | |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, s in result["sets"].items():
        mp = "-" if s["mpjpe_cm"] is None else f"{s['mpjpe_cm']:.2f}"
        lines.append(f"| {_label(name)} | {s['obman']['n']} | {s['pd_mm']:.2f} | {mp} | "
                     f"{s['obman']['mean_exact_cm']:.3f} | {_cell(s['obman'])} | {_verdict(s['obman'])} | "
                     f"{_cell(s['obman-vhacd'])} | {_verdict(s['obman-vhacd'])} |")
    lines += ["", "Pooled over the sets, by the prediction's PD:", "",
              "| PD bin mm | n | PD mean mm | SD obman-exact cm | obman - exact | | obman-vhacd - exact | |",
              "|---|---|---|---|---|---|---|---|"]
    for b in result["bins"]:
        hi = "" if b["pd_high_mm"] is None else f"{b['pd_high_mm']:g}"
        lines.append(f"| {b['pd_low_mm']:g}-{hi} | {b['obman']['n']} | {b['pd_mean_mm']:.2f} | "
                     f"{b['obman']['mean_exact_cm']:.3f} | {_cell(b['obman'])} | {_verdict(b['obman'])} | "
                     f"{_cell(b['obman-vhacd'])} | {_verdict(b['obman-vhacd'])} |")
    if result["row_pairs"]:
        lines += ["", "Table 1's rows (reports/table/rows, the same samples and object poses) against each other, "
                  "b - a in mean SD, cm, under each protocol; can the cached protocols reorder methods?", "",
                  "| a | b | obman | obman-vhacd | obman-exact | obman's verdict = exact's | vhacd's = exact's |",
                  "|---|---|---|---|---|---|---|"]
        for e in result["row_pairs"]:
            cells = " | ".join(f"{e[m]['diff_cm']:+.3f} [{e[m]['low_cm']:+.3f}, {e[m]['high_cm']:+.3f}] "
                               f"{e['verdicts'][m]}" for m in MODES)
            lines.append(f"| {e['a']} | {e['b']} | {cells} | {'yes' if e['same_as_exact']['obman'] else 'NO'} | "
                         f"{'yes' if e['same_as_exact']['obman-vhacd'] else 'NO'} |")
        for m in ("obman", "obman-vhacd"):
            same = sum(e["same_as_exact"][m] for e in result["row_pairs"])
            lines.append(f"\n{m}: the same verdict as obman-exact on {same} of {len(result['row_pairs'])} pairs.")
    lines += ["", "Reading: " + reading(result)]
    walls = "; ".join(f"{_label(n)}: " + ", ".join(f"{m} {w:.0f} s" for m, w in s["wall_s"].items())
                      for n, s in result["sets"].items())
    lines += ["", f"Plot: `reports/sd_bias.png`. pushed: the first {args.pushed} ground-truth hands of assets/demo "
              f"moved toward the object's vertex mean by {', '.join(f'{x:g}' for x in PUSH_MM)} mm.",
              f"Command: `.venv/bin/python scripts/sd_bias_study.py --out DIR --replicates {args.replicates} "
              f"--pushed {args.pushed} --workers {args.workers}"
              + (" --rows reports/table/rows" if args.rows else "") + " --write` (resumable).",
              f"Wall time of each SD run when first made ({args.workers} workers, other jobs on the same cores): {walls}."]
    return "\n".join(lines)


def plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    colours = {"obman": "tab:blue", "obman-vhacd": "tab:orange"}
    for k, mode in enumerate(("obman", "obman-vhacd")):
        x = np.array([b["pd_mean_mm"] for b in result["bins"]]) + (k - 0.5) * 0.25
        for ax, key, lo, hi in ((axes[0], "diff_cm", "low_cm", "high_cm"), (axes[1], "rel", "rel_low", "rel_high")):
            scale = 100.0 if key == "rel" else 1.0
            y = np.array([b[mode][key] for b in result["bins"]]) * scale
            err = np.array([[b[mode][key] - b[mode][lo], b[mode][hi] - b[mode][key]] for b in result["bins"]]).T * scale
            ax.errorbar(x, y, yerr=err, fmt="o-", capsize=4, color=colours[mode], label=f"{mode} - obman-exact")
    for ax, label in ((axes[0], "mean SD difference, cm"), (axes[1], "relative to obman-exact's mean, %")):
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_xlabel("prediction's PD (bin mean), mm")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle("SD of the cached protocols against obman-exact (the published code), by PD; 95 % intervals "
                 "with simulation noise")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--replicates", type=int, default=4)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--pushed", type=int, default=42, help="ground-truth samples pushed into their object")
    parser.add_argument("--sets", default="gt,pred_small,pred_medium,pred_large,pushed")
    parser.add_argument("--rows", type=Path, default=None,
                        help="uvmodel benchmark's rows folder (ROW/pred.npz each): its rows become sets row_ROW")
    parser.add_argument("--write", action="store_true")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    demo = ROOT / "assets" / "demo"
    files = {k: (demo / f"{k}.npz", demo / "gt.npz") for k in ("gt", "pred_small", "pred_medium", "pred_large")}
    if "pushed" in args.sets.split(","):
        push = args.out / "pushed" / "pred.npz"
        push.parent.mkdir(parents=True, exist_ok=True)
        if not push.is_file():
            pushed_file(demo / "gt.npz", push, args.pushed)
            pushed_gt(demo / "gt.npz", push.with_name("gt.npz"), args.pushed)
        files["pushed"] = (push, push.with_name("gt.npz"))
    names = args.sets.split(",")
    if args.rows is not None:
        for pred in sorted(args.rows.glob("*/pred.npz")):
            files[f"row_{pred.parent.name}"] = (pred, demo / "gt.npz")
            names.append(f"row_{pred.parent.name}")
    sets = {name: run_set(name, *files[name], args.out / name, args.replicates, args.workers) for name in names}
    result = analyse(sets, args.replicates)
    (args.out / "summary.json").write_text(json.dumps(result, indent=2) + "\n")
    md = markdown(result, args)
    print(md)
    plot(result, args.out / "sd_bias.png")
    if args.write:
        from graspeval.report.benchmark_section import machine_description, write_section

        plot(result, PLOT)
        write_section(SECTION, f"Machine: {machine_description()}.\n\n{md}")


if __name__ == "__main__":
    main()
