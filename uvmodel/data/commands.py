"""Bodies of the `uvmodel` data commands (grasp-quality, synth, demo-split), kept out of the CLI module."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

from rich.progress import Progress

from graspeval.assets.objects import DEXYCB_OBJECT_IDS, ObjectLibrary
from uvmodel.data.demo import NOISE_LEVELS, write_noisy_predictions
from uvmodel.data.grasps import GraspSynthConfig
from uvmodel.data.quality import measure_grasp_quality, write_quality_report
from uvmodel.data.scene import SceneConfig
from uvmodel.data.synth import SynthConfig, write_dataset

__all__ = ["run_bank", "run_demo_split", "run_grasp_quality", "run_synth"]


def _object_ids(objects: str | None) -> list[str]:
    if objects is None:
        return list(DEXYCB_OBJECT_IDS)
    ids = [o.strip() for o in objects.split(",") if o.strip()]
    library = ObjectLibrary()
    unknown = [o for o in ids if o not in library]
    if unknown or not ids:
        raise ValueError(f"--objects: expected ids from the object library, got unknown {unknown or objects!r}")
    return ids


def _command_line() -> str:
    return "uvmodel " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def run_grasp_quality(out: Path, per_object: int, seed: int, objects: str | None, console) -> Path:
    """Measure the grasp-synthesis quality over ``objects`` and write the report; returns its path."""
    ids = _object_ids(objects)
    config = GraspSynthConfig()
    with Progress(console=console, transient=True) as bar:
        task = bar.add_task("grasps", total=len(ids))

        def step(object_id, grasp_set) -> None:
            bar.update(task, advance=1, description=f"{object_id} ({grasp_set.n_rejected} rejected)")

        quality = measure_grasp_quality(ids, per_object, seed, config, progress=step)
    return write_quality_report(out, quality, _command_line(), config)


def run_synth(out: Path, n: int, size: int, seed: int, objects: str | None, image_format: str, console,
              workers: int = 1, views: int = 1, split: str = "", elevation: float = 0.0, bank: Path | None = None):
    """Write (or resume) a dataset with a progress bar, in ``workers`` processes; returns the ``SynthSummary``.

    views: cameras per grasp; split: "", "train", "val" or "test" (the grasp seed's offset; with ``bank``, the
    bank's rows of that split); elevation: radians, the camera pitch range (0 keeps gravity exactly image-down);
    bank: a grasp bank file (``uvmodel bank``) to render from instead of synthesising grasps.
    """
    from graspeval.files import sha256_file

    chosen = tuple(_object_ids(objects)) if (objects is not None or bank is None) else ()
    bank_options = {} if bank is None else {"bank": str(bank), "bank_sha256": sha256_file(bank)}
    config = SynthConfig(n=n, size=size, seed=seed, objects=chosen, image_format=image_format,
                         views=views, split=split, scene=SceneConfig(elevation_spread=elevation), **bank_options)
    with Progress(console=console, transient=True) as bar:
        task = bar.add_task("synth", total=n)
        return write_dataset(out, config, progress=lambda label: bar.update(task, advance=1, description=label),
                             workers=workers)


def run_bank(out: Path, n: int, seed: int, objects: str | None, val_share: float, workers: int, console) -> Path:
    """Synthesise a grasp bank (``uvmodel.data.bank.make_bank``) with a progress bar; returns its path."""
    from uvmodel.data.bank import make_bank

    ids = tuple(_object_ids(objects))
    with Progress(console=console, transient=True) as bar:
        task = bar.add_task("bank", total=len(ids))

        def step(object_id, counts) -> None:
            bar.update(task, advance=1, description=f"{object_id} ({counts['grasps']} grasps, "
                                                    f"{counts['rejected']} rejected)")

        return make_bank(out, n, seed, ids, val_share=val_share, workers=workers, command=_command_line(),
                         progress=step)


def run_demo_split(out: Path, n: int, size: int, seed: int, console) -> list[Path]:
    """The demo split: a JPEG dataset in ``out`` plus its three noisy predictions; returns the files written."""
    run_synth(out, n, size, seed, None, "jpg", console)
    return [write_noisy_predictions(out, out / f"pred_{level.name}.npz", level, seed)
            for level in NOISE_LEVELS]
