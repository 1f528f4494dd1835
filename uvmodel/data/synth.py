"""The synthetic dataset writer behind `uvmodel synth`: grasp banks, per-sample renders and labels, index, card, gt.npz."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

from graspeval.assets.objects import DEXYCB_OBJECT_IDS
from graspeval.files import atomic_write_text
from uvmodel.data.synth_files import write_card, write_gt, write_index
from uvmodel.data.synth_pool import write_samples_in_pool
from uvmodel.data.synth_samples import (HAND_MODEL, LABEL_KEYS, SynthConfig, load_assets, load_bank,
                                        make_sample, plan_samples, sample_id, torch_threads)

__all__ = ["SynthConfig", "SynthSummary", "write_dataset", "sample_id", "LABEL_KEYS", "HAND_MODEL"]


@dataclass(frozen=True)
class SynthSummary:
    """What a run did: samples written now and skipped (already complete), per-object counts."""

    out: str
    n_written: int
    n_skipped: int
    counts: dict


def write_dataset(out: Path, config: SynthConfig, progress=None, workers: int = 1) -> SynthSummary:
    """Write (or complete) a dataset in ``out``; see the layout in ``card.md``.

    progress: optional callable(description) called once per sample handled.
    workers: processes; 1 runs in this process, more in a pool of spawned workers (one task per
    object's grasp bank, then one per sample). Not part of the dataset's options (config.json).
    A sample whose labels file exists is skipped, so an interrupted run resumes; samples are drawn
    from (seed, index) alone and torch runs on one thread in every process (its float sums depend on
    the thread count), so the same config gives the same bytes in any order, with any ``workers``,
    on any number of cores.
    """
    if int(workers) < 1:
        raise ValueError(f"workers: expected >= 1, got {workers}")
    if not config.objects:
        config = SynthConfig(**{**{f: getattr(config, f) for f in config.__dataclass_fields__},
                                "objects": tuple(DEXYCB_OBJECT_IDS)})
    out = Path(out)
    _check_or_write_config(out, config)
    bank = None
    if config.bank:
        from uvmodel.data.bank import read_bank

        bank = read_bank(config.bank)
    plan = plan_samples(config, bank)
    need = {oid: 1 + max(k for o, k in plan if o == oid) for oid in set(o for o, _ in plan)}
    todo = [i for i in range(len(plan)) if not (out / "labels" / f"{sample_id(i)}.npz").is_file()]
    step = (lambda index: progress(f"{sample_id(index)} {plan[index][0]}")) if progress else (lambda index: None)
    for index in sorted(set(range(len(plan))) - set(todo)):
        step(index)
    if int(workers) > 1 and len(todo) > 1:
        missing = set() if bank is not None else {oid for oid in {plan[i][0] for i in todo}
                                                  if load_bank(out / "grasps" / f"{oid}.npz", need[oid]) is None}
        write_samples_in_pool(out, config, plan, todo, need, missing, int(workers), step)
    elif todo:
        with torch_threads(1):
            assets, banks = load_assets(), {}
            for index in todo:
                make_sample(out, index, *plan[index], config, assets, banks, need)
                step(index)
    counts = write_index(out, plan, config)
    write_gt(out, plan)
    write_card(out, config, counts, bank, plan)
    return SynthSummary(str(out), len(todo), len(plan) - len(todo), counts)


# Options added after the demo split was made; left out of config.json at their defaults, so a dataset
# made before them (assets/demo) keeps its bytes and the same command still resumes into it.
_LATER_DEFAULTS = {"views": 1, "split": "", "bank_sha256": ""}
_LATER_SCENE_DEFAULTS = {"elevation_spread": 0.0}
_LATER_GRASP_DEFAULTS = {"normals_refresh": 1, "adaptive_oversample": False, "min_acceptance": 0.15}


def config_record(config: SynthConfig) -> str:
    """The JSON of config.json: every option, less those of ``_LATER_DEFAULTS`` that keep their default."""
    record = asdict(config)
    del record["bank"]  # where the bank file lies is not part of the dataset (its hash is)
    for key, default in _LATER_DEFAULTS.items():
        if record[key] == default:
            del record[key]
    for group, defaults in (("scene", _LATER_SCENE_DEFAULTS), ("grasp", _LATER_GRASP_DEFAULTS)):
        for key, default in defaults.items():
            if record[group][key] == default:
                del record[group][key]
    return json.dumps(record, sort_keys=True, indent=1)


def _check_or_write_config(out: Path, config: SynthConfig) -> None:
    """config.json records the run; a rerun with different options into the same folder is refused."""
    record = config_record(config)
    path = out / "config.json"
    if path.is_file() and path.read_text() != record:
        raise ValueError(f"{out}: holds a dataset made with other options (config.json differs); "
                         f"use a new --out or the same options")
    out.mkdir(parents=True, exist_ok=True)
    if not path.is_file():
        atomic_write_text(path, record)
