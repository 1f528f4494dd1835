"""The `uvmodel` commands of the hand model, the asset gallery and the synthetic data: hand, gallery,
grasp-quality, synth, demo-split (registered by ``uvmodel.cli``)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Optional

import typer

from uvmodel.cli_common import err, fail

__all__ = ["bank", "demo_split", "gallery", "grasp_quality", "hand", "synth", "worker_count"]

# Each command imports what it needs when it runs (numpy, torch, graspeval, the uvmodel modules): `uvmodel --help`
# and a plain `pip install uvgrasp` without torch must stay light.

_MESH_SUFFIXES = (".ply", ".obj", ".stl", ".off", ".glb")


def worker_count(text: str) -> int:
    """``--workers``: a number >= 1, or ``auto``: the machine's cores (``os.cpu_count()``)."""
    if text == "auto":
        return os.cpu_count() or 1
    try:
        count = int(text)
    except ValueError:
        count = 0
    if count < 1:
        fail(f"--workers: expected a number >= 1 or auto, got {text!r}")
    return count


def hand(
    out: Path = typer.Option(..., "--out", help="Mesh file to write (.ply, .obj, .stl, .off, .glb)."),
    model: str = typer.Option("openhand-right", "--model", help="openhand-right, openhand-left, mano-right, mano-left."),
    pose: str = typer.Option("flat", "--pose", help="Named pose: flat, fist or pinch."),
    closed: bool = typer.Option(False, "--closed/--open", help="Write the wrist-capped (watertight) mesh."),
    mano_dir: Optional[Path] = typer.Option(None, "--mano-dir", help="Folder with MANO_RIGHT.pkl / MANO_LEFT.pkl (default: $UVGRASP_MANO_DIR)."),
) -> None:
    """Write the hand posed in a named pose as a mesh (metres, the model's frame)."""
    from graspeval.assets.hands import KNOWN_HAND_MODELS
    from uvmodel.hand.poses import POSE_NAMES

    if model not in KNOWN_HAND_MODELS:
        fail(f"--model: expected one of {', '.join(KNOWN_HAND_MODELS)}, got {model!r}")
    if pose not in POSE_NAMES:
        fail(f"--pose: expected one of {', '.join(POSE_NAMES)}, got {pose!r}")
    if out.suffix.lower() not in _MESH_SUFFIXES:
        fail(f"--out: expected a file ending in {', '.join(_MESH_SUFFIXES)}, got {str(out)!r}")
    if not out.parent.exists():
        fail(f"--out: folder {str(out.parent)!r} does not exist")
    if mano_dir is not None and not mano_dir.is_dir():
        fail(f"--mano-dir: {str(mano_dir)!r} is not a folder")

    import numpy as np
    import torch
    import trimesh

    from uvmodel.hand import HandLayer, named_pose

    try:
        layer = HandLayer(model, mano_dir=mano_dir, dtype=torch.float64)
    except (FileNotFoundError, ValueError) as exc:
        fail(str(exc))
    axis_angle = torch.as_tensor(named_pose(pose, layer.data), dtype=torch.float64)[None]
    with torch.no_grad():
        verts = layer(axis_angle).verts[0].numpy()
    faces = layer.faces_closed if closed else layer.faces
    mesh = trimesh.Trimesh(np.asarray(verts), np.asarray(faces), process=False)
    try:
        mesh.export(out)
    except OSError as exc:
        fail(f"--out: cannot write {str(out)!r}: {exc}")
    err.print(f"wrote {out} ({model}, {pose}, {len(verts)} vertices, {len(faces)} faces)", highlight=False)


def gallery(
    out: Path = typer.Option(Path("reports/assets"), "--out", help="Folder for index.html and the PNGs."),
    objects: Optional[Path] = typer.Option(None, "--objects", help="Extra or overriding objects (see `graspeval objects`)."),
    mano_dir: Optional[Path] = typer.Option(None, "--mano-dir", help="Also draw mano-right/mano-left from this folder."),
) -> None:
    """Write the asset gallery: the hands in flat, fist and pinch poses; every object beside its convex parts."""
    from rich.progress import Progress

    from graspeval.assets.objects import ObjectLibrary
    from uvmodel.gallery import write_gallery

    if objects is not None and not objects.is_dir():
        fail(f"--objects: {str(objects)!r} is not a folder")
    models = ("openhand-right", "openhand-left") + (("mano-right", "mano-left") if mano_dir else ())
    try:
        n_objects = len(ObjectLibrary(objects))
    except (ValueError, KeyError, OSError) as exc:
        fail(str(exc))
    with Progress(console=err, transient=True) as bar:
        task = bar.add_task("gallery", total=3 * len(models) + n_objects)

        def step(label: str) -> None:
            bar.update(task, advance=1, description=label)

        try:
            page = write_gallery(out, hand_models=models, objects_dir=objects, mano_dir=mano_dir, progress=step)
        except (FileNotFoundError, ValueError, KeyError) as exc:
            fail(str(exc))
    err.print(f"wrote {page}", highlight=False)


def grasp_quality(
    out: Path = typer.Option(Path("reports/synth/quality.md"), "--out", help="Markdown report to write."),
    per_object: int = typer.Option(10, "--per-object", min=1, help="Grasps per object."),
    seed: int = typer.Option(0, "--seed", help="Seed of the grasp synthesis."),
    objects: Optional[str] = typer.Option(None, "--objects", help="Comma-separated object ids (default: the 21 DexYCB objects)."),
) -> None:
    """Synthesise grasps of every object and write their PD, contact ratio, SD and rejection rate."""
    from uvmodel.data.commands import run_grasp_quality

    try:
        path = run_grasp_quality(out, per_object, seed, objects, err)
    except (KeyError, ValueError) as exc:
        fail(str(exc))
    err.print(f"wrote {path}", highlight=False)


def synth(
    out: Path = typer.Option(..., "--out", help="Dataset folder (created; a rerun with the same options resumes)."),
    n: int = typer.Option(..., "--n", min=1, help="Number of samples."),
    size: int = typer.Option(256, "--size", min=16, help="Image side in pixels."),
    seed: int = typer.Option(0, "--seed", help="Seed: the same seed gives the same bytes."),
    objects: Optional[str] = typer.Option(None, "--objects", help="Comma-separated object ids (default: the 21 DexYCB objects)."),
    image_format: str = typer.Option("png", "--format", help="Image format: png or jpg."),
    workers: str = typer.Option("auto", "--workers", help="Processes: a number, or auto (the machine's cores); "
                                "the bytes do not depend on it."),
    views: int = typer.Option(1, "--views", min=1, help="Cameras per grasp, orbiting about the gravity axis."),
    split: str = typer.Option("", "--split", help="train, val or test: each split's grasps come from its own seed "
                              "(none shared between splits, nor with the demo split)."),
    elevation: float = typer.Option(0.0, "--elevation", min=0.0, max=0.6,
                                    help="Camera pitch range in radians (0: gravity exactly image-down)."),
    bank_file: Optional[Path] = typer.Option(None, "--bank", help="Render the grasps of this grasp bank (`uvmodel "
                                             "bank`; --split picks its rows) instead of synthesising grasps."),
) -> None:
    """Write a synthetic dataset: images, masks, labels, index.json, card.md and a schema v1 gt.npz."""
    from uvmodel.data.commands import run_synth

    processes = worker_count(workers)
    if bank_file is not None and not bank_file.is_file():
        fail(f"--bank: {str(bank_file)!r} is not a file")
    try:
        summary = run_synth(out, n, size, seed, objects, image_format, err, processes, views, split, elevation,
                            bank_file)
    except (KeyError, ValueError) as exc:
        fail(str(exc))
    err.print(f"wrote {summary.n_written} samples to {out} ({summary.n_skipped} already there)", highlight=False)


def bank(
    out: Path = typer.Option(..., "--out", help="Bank file to write (.npz; OUT.parts/ keeps finished objects)."),
    n: int = typer.Option(..., "--n", min=1, help="Grasps in all, shared out over the objects in turn."),
    seed: int = typer.Option(0, "--seed", help="Seed of the synthesis and of the train/val split."),
    objects: Optional[str] = typer.Option(None, "--objects", help="Comma-separated object ids (default: the 21 DexYCB objects)."),
    val_share: float = typer.Option(0.1, "--val-share", min=0.0, max=0.9, help="Share of grasps in the val split."),
    workers: str = typer.Option("auto", "--workers", help="Processes (one object per task): a number, or auto."),
) -> None:
    """Synthesise physically checked grasps and store their parameters as a grasp bank (`uvmodel synth --bank`)."""
    from uvmodel.data.commands import run_bank

    if out.suffix != ".npz":
        fail(f"--out: expected a file ending in .npz, got {str(out)!r}")
    try:
        path = run_bank(out, n, seed, objects, val_share, worker_count(workers), err)
    except (KeyError, ValueError, RuntimeError) as exc:
        fail(str(exc))
    err.print(f"wrote {path}", highlight=False)


def demo_split(
    out: Path = typer.Option(Path("assets/demo"), "--out", help="Folder of the demo split."),
    n: int = typer.Option(105, "--n", min=1, help="Number of samples."),
    size: int = typer.Option(128, "--size", min=16, help="Image side in pixels."),
    seed: int = typer.Option(0, "--seed", help="Seed of the dataset and of the noisy predictions."),
) -> None:
    """Write the demo split (a small JPEG dataset) and three noisy predictions made from its ground truth."""
    from uvmodel.data.commands import run_demo_split

    try:
        paths = run_demo_split(out, n, size, seed, err)
    except (KeyError, ValueError) as exc:
        fail(str(exc))
    err.print("wrote " + ", ".join(str(p) for p in paths), highlight=False)


def subset(
    data: Path = typer.Option(..., "--data", help="A dataset folder (`uvmodel synth`) with its gt.npz."),
    n: int = typer.Option(..., "--n", min=1, help="Number of samples: the folder's first N."),
    out: Path = typer.Option(..., "--out", help="Folder to write OUT/data/ (index.json and gt.npz) into."),
) -> None:
    """Cut a dataset folder to its first N samples (e.g. a validation subset for `uvmodel sweep`): OUT/data/ holds
    an index.json naming the original images and labels, with `subset_of` (what selection records check), and the
    matching part of gt.npz."""
    from uvmodel.infer.benchmark import BenchmarkError, subset_split

    gt = data / "gt.npz"
    if not (data / "index.json").is_file() or not gt.is_file():
        fail(f"--data: {str(data)!r} is not a dataset folder with its gt.npz (`uvmodel synth` writes both)")
    try:
        folder, _ = subset_split(data, gt, out, n)
    except (BenchmarkError, ValueError) as exc:
        fail(str(exc))
    err.print(f"wrote {folder} ({n} samples of {data})", highlight=False)
