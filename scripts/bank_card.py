"""The card of a grasp bank (`uvmodel bank`): how it was made and its quality, from the bank file alone.

Usage: python scripts/bank_card.py --bank assets/grasps/bank.npz [--render DIR] [--out assets/grasps/bank.md]
           [--wall-s S --cpu-s S] [--write]

Reads the bank (``uvmodel.data.bank.read_bank``) and writes a Markdown card: the command and seed of its record,
grasps per object and split, candidates and rejections, synthesis seconds, and the distribution of its
acceptance checks (PD, SIV, SD under the bank's frozen SD scene, hand parts in contact). ``--render DIR``:
a dataset rendered from the bank (``uvmodel synth --bank ...``) whose first 16 images are tiled into
``<card>_sheet.jpg`` beside the card (``uvmodel.data.synth_files.write_contact_sheet``). ``--wall-s`` /
``--cpu-s``: the bank command's wall and CPU seconds as measured (e.g. by GNU time: user + system), stated in
the card; with ``--write`` also as a section of reports/benchmarks.md ("grasp bank: the committed run").
"""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _dist(values: np.ndarray, unit: str, fmt: str = ".2f") -> str:
    q = np.quantile(values, [0.5, 0.9, 1.0])
    return (f"mean {values.mean():{fmt}}, median {q[0]:{fmt}}, 90th percentile {q[1]:{fmt}}, max {q[2]:{fmt}} "
            f"{unit}")


SECTION = "grasp bank: the committed run"


def _made_in(n: int, wall_s: float | None, cpu_s: float | None) -> str | None:
    if wall_s is None or cpu_s is None:
        return None
    return (f"{wall_s / 60:.1f} min wall, {cpu_s:.0f} CPU s in all processes ({n / cpu_s:.2f} grasps per CPU "
            f"second, {cpu_s / wall_s:.2f} cores busy on average)")


def card(bank_path: Path, sheet: str | None, made_in: str | None = None) -> str:
    from uvmodel.data.bank import BANK_FORMAT, read_bank

    bank = read_bank(bank_path)
    record = json.loads(str(bank["record"]))
    n = len(bank["object_id"])
    objects = list(dict.fromkeys(bank["object_id"].tolist()))
    split = bank["split"]
    counts = record.get("objects", {})
    seconds = sum(c.get("seconds", 0.0) for c in counts.values())
    candidates = sum(c.get("candidates", 0) for c in counts.values())
    rejected = sum(c.get("rejected", 0) for c in counts.values())
    digest = hashlib.sha256(bank_path.read_bytes()).hexdigest()
    shown = bank_path.resolve().relative_to(ROOT) if bank_path.resolve().is_relative_to(ROOT) else bank_path
    lines = [f"# Grasp bank `{shown}`", "",
             f"Format `{BANK_FORMAT}` (`uvmodel.data.bank`): per grasp only its parameters (hand pose, shape and "
             "translation in the object's frame, object id and pose, gravity direction) and the values of the "
             "checks that accepted it; images, hands and contact labels are rebuilt from them by "
             "`uvmodel synth --bank` on any machine.", "",
             f"- File: {bank_path.stat().st_size / 1e6:.2f} MB, sha256 `{digest[:16]}...`; hand layer "
             f"`{bank['hand_model']}`.",
             f"- Made by: `{record.get('command', '?')}` (seed {record.get('seed')}, validation share "
             f"{record.get('val_share')}); synthesis options in the file's `record`.",
             f"- Grasps: {n} over {len(objects)} objects; train {int((split == 'train').sum())}, val "
             f"{int((split == 'val').sum())} (split drawn per grasp from the seed; no grasp is shared with the "
             f"demo split or a `uvmodel synth` split: the bank's grasps come from seed {record.get('grasp_seed')}).",
             f"- Candidates: {candidates}, rejected {rejected} ({100 * rejected / max(candidates, 1):.0f} %); "
             f"synthesis time summed over objects: {seconds / 60:.1f} min (wall time of each object's task)"
             + (f"; the whole command: {made_in}." if made_in else "."),
             "",
             "Acceptance checks (the demo split's rules: PD <= 3 mm, SIV <= 1 cm^3, >= 3 hand parts within 4 mm, "
             "SD <= 2 cm in the synthesis' frozen SD scene):", "",
             f"- PD: {_dist(1000 * bank['pd_m'], 'mm')}",
             f"- SIV: {_dist(1e6 * bank['siv_m3'], 'cm^3', '.3f')}",
             f"- SD: {_dist(100 * bank['sd_m'], 'cm')}",
             f"- hand parts in contact: {_dist(bank['n_parts_in_contact'].astype(float), 'parts', '.1f')}", "",
             "| object | grasps | train | val | candidates | rejected | seconds |", "|---|---|---|---|---|---|---|"]
    for oid in objects:
        mine = bank["object_id"] == oid
        c = counts.get(oid, {})
        lines.append(f"| {oid} | {int(mine.sum())} | {int((mine & (split == 'train')).sum())} | "
                     f"{int((mine & (split == 'val')).sum())} | {c.get('candidates', '-')} | {c.get('rejected', '-')} | "
                     f"{c.get('seconds', '-')} |")
    if sheet:
        lines += ["", f"![the first 16 images rendered from the bank]({sheet})", "",
                  "The first 16 images of a dataset rendered from the bank (objects in turn)."]
    lines += ["", "Source and licence: synthesised by this repository's code (`uvmodel bank`) with the bundled open "
              "hand and the YCB objects of assets/objects (see their cards); the bank is this repository's (its "
              "licence).", "", "Card written by `scripts/bank_card.py`."]
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bank", type=Path, required=True)
    parser.add_argument("--render", type=Path, default=None)
    parser.add_argument("--out", type=Path, default=None, help="card file (default: BANK with suffix .md)")
    parser.add_argument("--wall-s", type=float, default=None, help="the bank command's wall seconds, as measured")
    parser.add_argument("--cpu-s", type=float, default=None, help="its CPU seconds (user + system), as measured")
    parser.add_argument("--write", action="store_true", help="also write the timing into reports/benchmarks.md")
    args = parser.parse_args(argv)
    out = args.out or args.bank.with_suffix(".md")
    name = None
    if args.render is not None:
        from uvmodel.data.synth_files import write_contact_sheet

        name = write_contact_sheet(args.render, out.with_name(out.stem + "_sheet.jpg")).name
    from uvmodel.data.bank import read_bank

    bank = read_bank(args.bank)
    made_in = _made_in(len(bank["object_id"]), args.wall_s, args.cpu_s)
    out.write_text(card(args.bank, name, made_in))
    print(f"wrote {out}")
    if args.write and made_in:
        from graspeval.report.benchmark_section import machine_description, write_section

        record = json.loads(str(bank["record"]))
        write_section(SECTION, f"Machine: {machine_description()}.\n\n`{record['command']}` (the committed "
                      f"assets/grasps/bank.npz, card assets/grasps/bank.md): {len(bank['object_id'])} grasps in "
                      f"{made_in}, measured with GNU time; the issue's budget is 60 minutes for 6,000 on 2 cores. "
                      "Other jobs shared the two cores during the run, so the wall time is an upper bound. Rates per "
                      "object and option set: section 'grasp synthesis: grasps per second'.\n"
                      f"Command: `.venv/bin/python scripts/bank_card.py --bank assets/grasps/bank.npz --wall-s "
                      f"{args.wall_s:g} --cpu-s {args.cpu_s:g} --write`.")


if __name__ == "__main__":
    main()
