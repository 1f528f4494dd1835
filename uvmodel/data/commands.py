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

__all__ = ["run_demo_split", "run_grasp_quality", "run_synth"]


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
              workers: int = 1, views: int = 1, split: str = "", elevation: float = 0.0):
    """Write (or resume) a dataset with a progress bar, in ``workers`` processes; returns the ``SynthSummary``.

    views: cameras per grasp; split: "", "train", "val" or "test" (the grasp seed's offset);
    elevation: radians, the camera pitch range (0 keeps gravity exactly image-down).
    """
    config = SynthConfig(n=n, size=size, seed=seed, objects=tuple(_object_ids(objects)), image_format=image_format,
                         views=views, split=split, scene=SceneConfig(elevation_spread=elevation))
    with Progress(console=console, transient=True) as bar:
        task = bar.add_task("synth", total=n)
        return write_dataset(out, config, progress=lambda label: bar.update(task, advance=1, description=label),
                             workers=workers)


def run_demo_split(out: Path, n: int, size: int, seed: int, console) -> list[Path]:
    """The demo split: a JPEG dataset in ``out`` plus its three noisy predictions; returns the files written."""
    run_synth(out, n, size, seed, None, "jpg", console)
    return [write_noisy_predictions(out, out / f"pred_{level.name}.npz", level, seed)
            for level in NOISE_LEVELS]
