"""The dataset-level files of `uvmodel synth`: index.json, gt.npz (schema v1) and card.md, built from the labels."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np
from PIL import Image

from graspeval.files import atomic_write_text
from graspeval.io.schema import write_hand_set
from uvmodel.data.synth_samples import HAND_MODEL, grasp_seed, sample_id
from uvmodel.data.synth_sd import SYNTH_SD_RULE

__all__ = ["LAYOUT", "write_card", "write_contact_sheet", "write_gt", "write_index"]

LAYOUT = """\
| path | content |
|---|---|
| `images/<id>.png` (or `.jpg`) | RGB image, `size` x `size` |
| `masks/<id>.png` | uint8 visible-pixel labels: 0 background, 1 hand, 2 object |
| `labels/<id>.npz` | `hand_verts` (V, 3), `hand_joints` (21, 3, FreiHAND order) metres, camera frame (OpenCV); `hand_axis_angle` (16, 3) radians, `hand_betas` (S,), `hand_transl` (3,) metres: `HandLayer("openhand-right")` of them gives `hand_verts`; `object_pose` (4, 4) model -> camera; `K` (3, 3) pixels; `contact` (V,) bool, vertices within 4 mm of the object; `gravity` (3,) camera frame (= +y); `object_id`, `grasp_index`, `render_params` (JSON) |
| `grasps/<object>.npz` | the grasp bank the samples were drawn from (object frame) with PD, SD, rejection counts |
| `index.json` | one record per sample: id, object, grasp, files |
| `gt.npz` | graspeval schema v1 ground truth of all samples (`graspeval evaluate` scores predictions against it) |
| `config.json` | the options of the run (a rerun into the folder must use the same) |
"""


def _label(out: Path, sid: str) -> dict[str, np.ndarray]:
    with np.load(out / "labels" / f"{sid}.npz", allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


def write_index(out: Path, plan: list[tuple[str, int]], config) -> dict[str, int]:
    """Write index.json; returns the number of samples per object."""
    records = [{"id": sample_id(i), "object_id": oid, "grasp": k,
                "image": f"images/{sample_id(i)}.{config.image_format}", "mask": f"masks/{sample_id(i)}.png",
                "labels": f"labels/{sample_id(i)}.npz"} for i, (oid, k) in enumerate(plan)]
    text = json.dumps({"n": len(records), "size": config.size, "seed": config.seed, "samples": records}, indent=1)
    atomic_write_text(out / "index.json", text + "\n")
    return dict(sorted(Counter(oid for oid, _ in plan).items()))


def write_gt(out: Path, plan: list[tuple[str, int]]) -> Path:
    """Write gt.npz (schema v1, openhand-right, camera frame) from the labels files."""
    ids = [sample_id(i) for i in range(len(plan))]
    labels = [_label(out, sid) for sid in ids]
    return write_hand_set(out / "gt.npz", sample_id=ids, hand_verts=np.stack([x["hand_verts"] for x in labels]),
                          hand_model=HAND_MODEL, object_id=[str(x["object_id"]) for x in labels],
                          object_pose=np.stack([x["object_pose"] for x in labels]),
                          hand_joints=np.stack([x["hand_joints"] for x in labels]),
                          contact=np.stack([x["contact"] for x in labels]))


def _grasp_rows(out: Path, counts: dict[str, int]) -> list[str]:
    rows = []
    for oid in counts:
        with np.load(out / "grasps" / f"{oid}.npz", allow_pickle=False) as bank:
            rows.append(f"| {oid} | {counts[oid]} | {len(bank['verts'])} | {int(bank['n_candidates'])} | "
                        f"{int(bank['n_rejected'])} | {1000 * float(bank['pd_m'].mean()):.2f} | "
                        f"{100 * float(np.nanmean(bank['sd_m'])):.2f} |")
    return rows


def _views_lines(config) -> list[str]:
    """Card lines for the options added after the demo split (none at their defaults, so its card keeps its bytes)."""
    lines = []
    if config.views > 1:
        lines.append(f"- Views: {config.views} cameras per grasp (samples {config.views} g .. {config.views} g + "
                     f"{config.views - 1} show grasp g), azimuths stratified over the spread so they orbit the gravity axis.")
    if config.scene.elevation_spread > 0:
        lines.append(f"- Elevation: camera pitch within +-{config.scene.elevation_spread:.2f} rad, so gravity points "
                     "image-down within that angle (each label's `gravity` is exact).")
    if config.split and not config.bank_sha256:  # a bank's split is its rows' (see the bank lines)
        lines.append(f"- Split `{config.split}`: grasps synthesised with seed {grasp_seed(config)} (seed + the split's "
                     "offset), so no grasp is shared with the other splits or the demo split.")
    return lines


def _sd_rule_lines(grasp_config) -> list[str]:
    """The card's line on the SD rule of the rejection (and of the table's mean SD), when SD rejects."""
    if grasp_config.max_sd_m is None:
        return []

    r = SYNTH_SD_RULE
    return [f"- SD of the rejection rule and of the table below: grasp synthesis' own frozen scene "
            f"(`uvmodel.data.synth_sd.SYNTH_SD_RULE`, {r.source}): {r.n_steps} steps of {1 / r.time_step:.0f} Hz, "
            f"{r.solver_iterations} solver iterations, gravity {r.gravity} m/s^2 along the camera's +y, "
            f"{r.object_mass} kg, friction {r.hand_friction} (hand) and {r.object_friction} (object), restitution "
            f"{r.hand_restitution} and {r.object_restitution}; {r.body}. It stays as it is when graspeval's default SD "
            "protocol changes, so it is not graspeval's `sd_cm` of the same grasp."]


def _bank_lines(config, bank: dict, plan: list[tuple[str, int]], counts: dict[str, int]) -> list[str]:
    """The card's grasp paragraph and counts table for a dataset rendered from a grasp bank."""
    record = json.loads(str(bank["record"]))
    lines = [f"- Grasps: rows of the grasp bank with sha256 `{config.bank_sha256}` (`uvmodel.data.bank`; made by "
             f"`{record.get('command', '')}`, grasp seed {record.get('grasp_seed')}), split "
             f"`{config.split or 'all'}`: parameters only, the hand rebuilt with the float64 hand layer and the "
             "contact labels with graspeval's exact distances. No grasp is synthesised here.", ""]
    table = ["| object | samples | grasps | mean PD mm | mean SD cm |", "|---|---|---|---|---|"]
    for oid in counts:
        rows = sorted({k for o, k in plan if o == oid})
        table.append(f"| {oid} | {counts[oid]} | {len(rows)} | {1000 * float(bank['pd_m'][rows].mean()):.2f} | "
                     f"{100 * float(np.nanmean(bank['sd_m'][rows])):.2f} |")
    return lines + table


def write_card(out: Path, config, counts: dict[str, int], bank: dict | None = None,
               plan: list[tuple[str, int]] | None = None) -> Path:
    """Write card.md: provenance, layout, parameter ranges, counts per object, seed (with ``bank``, the bank's
    rows ``plan`` used instead of the synthesis' rules)."""
    if bank is not None:
        return _write_bank_card(out, config, counts, bank, plan)
    g, s = config.grasp, config.scene
    lines = [
        "# Synthetic hand-object dataset", "",
        f"Made by `uvmodel synth` (uvgrasp) with seed {config.seed}: {config.n} samples, {config.size} x "
        f"{config.size} pixels, hand model `openhand-right`, {len(counts)} objects of the bundled library.", "",
        "## Layout", "", LAYOUT,
        "## How a sample is made", "",
        "- Grasp: an approach (direction, mostly along the object's middle principal axis, tilted up to "
        f"{g.approach_jitter:.2f} rad; roll within {g.roll_jitter:.2f} rad of the fingers wrapping across the long axis; "
        f"palm {1000 * g.offset_m[0]:.0f}-{1000 * g.offset_m[1]:.0f} mm off the surface), a pre-shape "
        f"({g.preshape[0]:.2f}-{g.preshape[1]:.2f} of a closed hand), betas ~ N(0, {g.betas_std}) clipped to +-0.9, "
        f"then {g.n_steps} Adam steps against the object's SDF. Rejected when PD > {1000 * g.max_pd_m:.1f} mm, "
        + (f"SIV > {1e6 * g.max_siv_m3:.1f} cm^3, " if g.max_siv_m3 is not None else "")
        + f"fewer than {g.min_parts_in_contact} hand parts in contact, or SD > {100 * (g.max_sd_m or np.nan):.1f} cm "
        "under the sample's gravity.",
        *_sd_rule_lines(g),
        f"- Camera: +y (image down) along gravity, drawn within {g.gravity_cone:.2f} rad of \"into the palm\"; "
        f"looking horizontally at the pair from the hand's side (azimuth within +-{s.azimuth_spread:.2f} rad); "
        f"focal length {s.focal_ratio[0]}-{s.focal_ratio[1]} x size; the pair spans {s.fill[0]}-{s.fill[1]} of the image.",
        *_views_lines(config),
        f"- Appearance: object texture (or its catalogue colour) tinted 0.9-1.1; skin texture times a skin tone "
        f"between light and dark; one directional light within {s.light_tilt} rad of the camera axis, ambient "
        f"{s.ambient[0]}-{s.ambient[1]}, intensity {s.brightness[0]}-{s.brightness[1]}; background a random "
        "two-colour gradient with smooth noise.",
        "- Sample i draws everything from `numpy.random.default_rng([seed, i, 7])`; grasps per object from "
        "`[seed, crc32(object id)]`: the same seed gives the same bytes, in any order and after a resume.", "",
        "## Counts per object", "",
        "| object | samples | grasps | candidates | rejected | mean PD mm | mean SD cm |", "|---|---|---|---|---|---|---|",
        *_grasp_rows(out, counts), "",
    ]
    path = out / "card.md"
    atomic_write_text(path, "\n".join(lines))
    return path


def _write_bank_card(out: Path, config, counts: dict[str, int], bank: dict, plan: list[tuple[str, int]]) -> Path:
    s = config.scene
    lines = [
        "# Synthetic hand-object dataset (rendered from a grasp bank)", "",
        f"Made by `uvmodel synth --bank` (uvgrasp) with seed {config.seed}: {config.n} samples, {config.size} x "
        f"{config.size} pixels, hand model `openhand-right`, {len(counts)} objects of the bundled library.", "",
        "## Layout", "", LAYOUT.replace("the grasp bank the samples were drawn from (object frame) with PD, SD, "
                                        "rejection counts", "(none: the grasps are the bank's rows)"),
        "## How a sample is made", "",
        f"- Camera: +y (image down) along the grasp's gravity; azimuth within +-{s.azimuth_spread:.2f} rad; focal "
        f"length {s.focal_ratio[0]}-{s.focal_ratio[1]} x size; the pair spans {s.fill[0]}-{s.fill[1]} of the image.",
        *_views_lines(config),
        "- Sample i draws everything else from `numpy.random.default_rng([seed, i, 7])`: the same bank and "
        "options give the same bytes, in any order, with any number of workers and after a resume.", "",
        "## Grasps and counts per object", "", *_bank_lines(config, bank, plan, counts), "",
    ]
    path = out / "card.md"
    atomic_write_text(path, "\n".join(lines))
    return path


def write_contact_sheet(dataset: Path, out: Path, n: int = 16, columns: int = 4) -> Path:
    """A PNG grid of the first ``n`` images of a dataset (the one a person looks at)."""
    index = json.loads((Path(dataset) / "index.json").read_text())
    images = [np.asarray(Image.open(Path(dataset) / r["image"]).convert("RGB")) for r in index["samples"][:n]]
    if not images:
        raise ValueError(f"{dataset}: no samples")
    rows = [np.hstack(images[k:k + columns] + [np.zeros_like(images[0])] * (columns - len(images[k:k + columns])))
            for k in range(0, len(images), columns)]
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.vstack(rows)).save(out)
    return Path(out)
