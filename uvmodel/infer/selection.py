"""Selection records: which split chose each setting of Table 1 and by which rule (`uvmodel sweep --select` writes
one), the rule itself, and the refusal to score a split that chose a setting (`uvmodel benchmark --selection`).

A selection record is a small JSON file::

    {"format": "uvmodel-selection/1",
     "settings": {"refine": {"value": "lr=0.01,max_steps=100,...",     # what `uvmodel benchmark --refine` takes
                             "chosen_on": {split fingerprint},          # the split whose scores chose it
                             "rule": "lowest-pd-no-worse-than-z0", "rule_text": "...", "criterion": [...],
                             "candidates": [...]}}}                     # every setting judged, with its intervals

A split's fingerprint (``split_fingerprint``) is its folder, the folder it is a subset of (``uvmodel benchmark
--n`` writes ``subset_of``), the sha256 of its ground truth and one short hash per sample of the ground truth's
content (sample id, object, object pose and hand vertices), so a copy of the test split in another folder, or
part of it, is recognised as well as the same path. Sample ids alone are not enough: every split numbers its
samples from 000000.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from graspeval.files import sha256_file

__all__ = ["RULE_NAME", "RULE_TEXT", "SELECTION_FILE", "SELECTION_FORMAT", "Candidate", "SelectionError",
           "apply_rule", "read_selection", "refuse_test_split", "shown_split", "split_fingerprint", "split_overlap",
           "write_selection"]

SELECTION_FORMAT = "uvmodel-selection/1"
SELECTION_FILE = "selection.json"
RULE_NAME = "lowest-pd-no-worse-than-z0"
RULE_TEXT = ("the lowest mean PD among the settings whose MPJPE and SD are not worse than the z_0 decode (the VAE's "
             "decode of the encoder mean, max_steps=0) beyond their intervals: a setting is excluded when the paired "
             "95 % interval of its difference to the z_0 decode lies wholly above 0 (SD's interval widened in "
             "quadrature by both runs' simulation noise, graspeval's sd_noise_cm); ties go to the lower mean MPJPE, "
             "then to the earlier setting; the z_0 decode is itself a candidate, so the rule may choose not to refine")
ERR_TEST_SPLIT = ("--selection {file}: setting {setting!r} was chosen on {chosen} and the test split is {test}: "
                  "{why}; a setting must be chosen on a split that the table does not score (e.g. the validation "
                  "split)")


class SelectionError(ValueError):
    """A selection record that cannot be used, or one that names the split being scored (the message says which)."""


def _sample_hashes(gt: Path) -> list[str]:
    """One 16-hex-digit hash per sample of a schema v1 file (id, object, pose, hand vertices), sorted."""
    try:
        with np.load(gt, allow_pickle=False) as f:
            ids, verts = f["sample_id"], f["hand_verts"]
            objects = f["object_id"] if "object_id" in f.files else np.array([""] * len(ids))
            poses = f["object_pose"] if "object_pose" in f.files else np.zeros((len(ids), 4, 4), np.float32)
            out = []
            for i in range(len(ids)):
                h = hashlib.sha256(f"{ids[i]}\0{objects[i]}\0".encode())
                h.update(np.ascontiguousarray(poses[i], dtype=np.float32).tobytes())
                h.update(np.ascontiguousarray(verts[i], dtype=np.float32).tobytes())
                out.append(h.hexdigest()[:16])
    except (OSError, ValueError, KeyError) as exc:
        raise SelectionError(f"{gt}: not a schema v1 ground-truth file ({exc})") from None
    return sorted(out)


def _portable(path: str | Path) -> str:
    """A folder as a record stores it: relative to the working directory when inside it (a committed record
    names no path of the machine that made it), else absolute. ``split_overlap`` resolves it back."""
    p = Path(path).resolve()
    try:
        return str(p.relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(p)


def split_fingerprint(data: Path, gt: Path) -> dict[str, Any]:
    """What identifies a split: {"data", "subset_of", "gt_sha256", "n_samples", "samples_sha256",
    "sample_hashes"} of a `uvmodel synth` folder ``data`` (its index.json) and its ground truth ``gt``; the two
    folders as ``_portable`` stores them."""
    data = Path(data)
    index = data / "index.json"
    subset_of = json.loads(index.read_text()).get("subset_of") if index.is_file() else None
    hashes = _sample_hashes(Path(gt))
    return {"data": _portable(data), "subset_of": None if subset_of is None else _portable(subset_of),
            "gt_sha256": sha256_file(gt),
            "n_samples": len(hashes), "samples_sha256": hashlib.sha256("\n".join(hashes).encode()).hexdigest(),
            "sample_hashes": hashes}


def split_overlap(a: Mapping[str, Any], b: Mapping[str, Any]) -> str | None:
    """Why the splits of fingerprints ``a`` and ``b`` are (in part) the same split, or None when they share
    nothing: the same folder, one a subset of the other's folder, the same ground truth, shared samples. Relative
    folders are taken from the working directory (where `make demo` runs and the committed records were made)."""
    def folders(fp: Mapping[str, Any]) -> set[str]:
        return {str(Path(f).resolve()) for f in (fp["data"], fp.get("subset_of")) if f is not None}

    folders_a, folders_b = folders(a), folders(b)
    if str(Path(a["data"]).resolve()) == str(Path(b["data"]).resolve()):
        return "the same folder"
    if folders_a & folders_b:
        return "both are (subsets of) the same folder"
    if a["gt_sha256"] == b["gt_sha256"]:
        return "the same ground-truth file (sha256)"
    shared = set(a["sample_hashes"]) & set(b["sample_hashes"])
    if shared:
        return f"{len(shared)} of its {a['n_samples']} samples are in the test split (same ids, objects and hands)"
    return None


def shown_split(fp: Mapping[str, Any], shown_path=lambda p: p) -> dict[str, Any]:
    """A fingerprint as a table records it: its folder (through ``shown_path``), size and hashes, not the
    per-sample hashes."""
    return {"data": shown_path(fp["data"]), "n_samples": fp["n_samples"], "gt_sha256": fp["gt_sha256"],
            "samples_sha256": fp["samples_sha256"],
            **({"subset_of": shown_path(fp["subset_of"])} if fp.get("subset_of") else {})}


def write_selection(path: Path, settings: Mapping[str, Mapping[str, Any]]) -> Path:
    """Write a selection record: ``settings`` maps a setting's name ("refine", ...) to its entry (value,
    chosen_on, rule, ...)."""
    path = Path(path)
    path.write_text(json.dumps({"format": SELECTION_FORMAT, "settings": settings}, indent=1) + "\n")
    return path


def read_selection(paths: Sequence[Path]) -> dict[str, dict[str, Any]]:
    """The settings of one or more selection records, name -> entry (with ``file``: where it came from).

    Raises SelectionError for a missing or malformed file, or a setting that two files both name.
    """
    settings: dict[str, dict[str, Any]] = {}
    for path in map(Path, paths):
        try:
            doc = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise SelectionError(f"--selection {path}: not a readable JSON file ({exc})") from None
        if not isinstance(doc, dict) or doc.get("format") != SELECTION_FORMAT or not isinstance(doc.get("settings"),
                                                                                                  dict):
            raise SelectionError(f"--selection {path}: not a selection record (expected format {SELECTION_FORMAT!r} "
                                 "and a 'settings' object, as `uvmodel sweep --select` writes)")
        for name, entry in doc["settings"].items():
            fp = entry.get("chosen_on") if isinstance(entry, dict) else None
            if not isinstance(fp, dict) or "value" not in entry or not {"data", "gt_sha256", "sample_hashes"} <= set(fp):
                raise SelectionError(f"--selection {path}: setting {name!r} has no value or no split fingerprint "
                                     "(chosen_on: data, gt_sha256, sample_hashes)")
            if name in settings:
                raise SelectionError(f"--selection {path}: setting {name!r} is also chosen by {settings[name]['file']}")
            settings[name] = {**entry, "file": str(path)}
    return settings


def refuse_test_split(settings: Mapping[str, Mapping[str, Any]], test: Mapping[str, Any]) -> None:
    """SelectionError when any setting was chosen on (part of) the test split of fingerprint ``test``."""
    for name, entry in settings.items():
        why = split_overlap(entry["chosen_on"], test)
        if why is not None:
            raise SelectionError(ERR_TEST_SPLIT.format(file=entry["file"], setting=name,
                                                       chosen=entry["chosen_on"]["data"], test=test["data"], why=why))


@dataclass(frozen=True)
class Candidate:
    """A setting judged by the rule: its label and value (options text), its mean PD and MPJPE (mm, cm), and its
    paired 95 % intervals against the z_0 decode (``mean``, ``low``, ``high``; SD's with the simulation noise;
    None for the z_0 decode itself, or for SD without simulation)."""

    label: str
    value: str
    pd_mm: float
    mpjpe_cm: float
    d_mpjpe: Mapping[str, float] | None
    d_sd: Mapping[str, float] | None


def apply_rule(candidates: Sequence[Candidate], with_sd: bool) -> tuple[Candidate, list[dict[str, Any]]]:
    """RULE_TEXT applied to ``candidates`` (the z_0 decode among them, with no intervals): the chosen one, and
    per candidate its verdict (admissible, why not). ``with_sd``: SD is in the criterion (the sweep simulated);
    a candidate without an SD interval is then excluded, unless it is the z_0 decode."""
    if not candidates:
        raise SelectionError("selection: no valid setting to choose from")
    verdicts, admissible = [], []
    for c in candidates:
        why = []
        if c.d_mpjpe is not None and c.d_mpjpe["low"] > 0:
            why.append(f"MPJPE worse than the z_0 decode, {c.d_mpjpe['mean']:+.3f} "
                       f"[{c.d_mpjpe['low']:+.3f}, {c.d_mpjpe['high']:+.3f}] cm")
        if with_sd and c.d_mpjpe is not None:
            if c.d_sd is None:
                why.append("no SD interval")
            elif c.d_sd["low"] > 0:
                why.append(f"SD worse than the z_0 decode, {c.d_sd['mean']:+.3f} "
                           f"[{c.d_sd['low']:+.3f}, {c.d_sd['high']:+.3f}] cm")
        verdicts.append({"label": c.label, "value": c.value, "pd_mm": c.pd_mm, "mpjpe_cm": c.mpjpe_cm,
                         "d_mpjpe_cm": None if c.d_mpjpe is None else dict(c.d_mpjpe),
                         "d_sd_cm": None if c.d_sd is None else dict(c.d_sd),
                         "admissible": not why, "excluded_because": "; ".join(why) or None})
        if not why:
            admissible.append(c)
    if not admissible:
        raise SelectionError("selection: no admissible setting (the z_0 decode must be among the candidates)")
    chosen = min(admissible, key=lambda c: (c.pd_mm, c.mpjpe_cm, candidates.index(c)))
    for v in verdicts:
        v["chosen"] = v["label"] == chosen.label
    return chosen, verdicts
