"""The `uvmodel` command line: hand layer utilities and the asset gallery (more commands join as the models land)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.console import Console

__all__ = ["app", "main"]

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="uvmodel: UV-based hand-object reconstruction with grasp optimisation.")
_err = Console(stderr=True, soft_wrap=True)
_MESH_SUFFIXES = (".ply", ".obj", ".stl", ".off", ".glb")
USAGE_ERROR = 2


def _print_version(value: bool) -> None:
    if value:
        from uvmodel import __version__

        typer.echo(f"uvmodel {__version__}")
        raise typer.Exit()


@app.callback()
def _root(version: bool = typer.Option(False, "--version", callback=_print_version, is_eager=True,
                                       help="Print the version and exit.")) -> None:
    """uvmodel: UV-based hand-object reconstruction with grasp optimisation."""


def _fail(message: str) -> None:
    _err.print(f"[bold red]error:[/] {message}", highlight=False)
    raise typer.Exit(USAGE_ERROR)


@app.command()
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
        _fail(f"--model: expected one of {', '.join(KNOWN_HAND_MODELS)}, got {model!r}")
    if pose not in POSE_NAMES:
        _fail(f"--pose: expected one of {', '.join(POSE_NAMES)}, got {pose!r}")
    if out.suffix.lower() not in _MESH_SUFFIXES:
        _fail(f"--out: expected a file ending in {', '.join(_MESH_SUFFIXES)}, got {str(out)!r}")
    if not out.parent.exists():
        _fail(f"--out: folder {str(out.parent)!r} does not exist")
    if mano_dir is not None and not mano_dir.is_dir():
        _fail(f"--mano-dir: {str(mano_dir)!r} is not a folder")

    import numpy as np
    import torch
    import trimesh

    from uvmodel.hand import HandLayer, named_pose

    try:
        layer = HandLayer(model, mano_dir=mano_dir, dtype=torch.float64)
    except (FileNotFoundError, ValueError) as exc:
        _fail(str(exc))
    axis_angle = torch.as_tensor(named_pose(pose, layer.data), dtype=torch.float64)[None]
    with torch.no_grad():
        verts = layer(axis_angle).verts[0].numpy()
    faces = layer.faces_closed if closed else layer.faces
    mesh = trimesh.Trimesh(np.asarray(verts), np.asarray(faces), process=False)
    try:
        mesh.export(out)
    except OSError as exc:
        _fail(f"--out: cannot write {str(out)!r}: {exc}")
    _err.print(f"wrote {out} ({model}, {pose}, {len(verts)} vertices, {len(faces)} faces)", highlight=False)


@app.command()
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
        _fail(f"--objects: {str(objects)!r} is not a folder")
    models = ("openhand-right", "openhand-left") + (("mano-right", "mano-left") if mano_dir else ())
    try:
        n_objects = len(ObjectLibrary(objects))
    except (ValueError, KeyError, OSError) as exc:
        _fail(str(exc))
    with Progress(console=_err, transient=True) as bar:
        task = bar.add_task("gallery", total=3 * len(models) + n_objects)

        def step(label: str) -> None:
            bar.update(task, advance=1, description=label)

        try:
            page = write_gallery(out, hand_models=models, objects_dir=objects, mano_dir=mano_dir, progress=step)
        except (FileNotFoundError, ValueError, KeyError) as exc:
            _fail(str(exc))
    _err.print(f"wrote {page}", highlight=False)


@app.command("grasp-quality")
def grasp_quality(
    out: Path = typer.Option(Path("reports/synth/quality.md"), "--out", help="Markdown report to write."),
    per_object: int = typer.Option(10, "--per-object", min=1, help="Grasps per object."),
    seed: int = typer.Option(0, "--seed", help="Seed of the grasp synthesis."),
    objects: Optional[str] = typer.Option(None, "--objects", help="Comma-separated object ids (default: the 21 DexYCB objects)."),
) -> None:
    """Synthesise grasps of every object and write their PD, contact ratio, SD and rejection rate."""
    from uvmodel.data.commands import run_grasp_quality

    try:
        path = run_grasp_quality(out, per_object, seed, objects, _err)
    except (KeyError, ValueError) as exc:
        _fail(str(exc))
    _err.print(f"wrote {path}", highlight=False)


@app.command()
def synth(
    out: Path = typer.Option(..., "--out", help="Dataset folder (created; a rerun with the same options resumes)."),
    n: int = typer.Option(..., "--n", min=1, help="Number of samples."),
    size: int = typer.Option(256, "--size", min=16, help="Image side in pixels."),
    seed: int = typer.Option(0, "--seed", help="Seed: the same seed gives the same bytes."),
    objects: Optional[str] = typer.Option(None, "--objects", help="Comma-separated object ids (default: the 21 DexYCB objects)."),
    image_format: str = typer.Option("png", "--format", help="Image format: png or jpg."),
    workers: int = typer.Option(1, "--workers", min=1, help="Processes (the bytes do not depend on it)."),
) -> None:
    """Write a synthetic dataset: images, masks, labels, index.json, card.md and a schema v1 gt.npz."""
    from uvmodel.data.commands import run_synth

    try:
        summary = run_synth(out, n, size, seed, objects, image_format, _err, workers)
    except (KeyError, ValueError) as exc:
        _fail(str(exc))
    _err.print(f"wrote {summary.n_written} samples to {out} ({summary.n_skipped} already there)", highlight=False)


@app.command("demo-split")
def demo_split(
    out: Path = typer.Option(Path("assets/demo"), "--out", help="Folder of the demo split."),
    n: int = typer.Option(105, "--n", min=1, help="Number of samples."),
    size: int = typer.Option(128, "--size", min=16, help="Image side in pixels."),
    seed: int = typer.Option(0, "--seed", help="Seed of the dataset and of the noisy predictions."),
) -> None:
    """Write the demo split (a small JPEG dataset) and three noisy predictions made from its ground truth."""
    from uvmodel.data.commands import run_demo_split

    try:
        paths = run_demo_split(out, n, size, seed, _err)
    except (KeyError, ValueError) as exc:
        _fail(str(exc))
    _err.print("wrote " + ", ".join(str(p) for p in paths), highlight=False)


TORCH_MODULES = ("torch", "torchvision", "kornia")  # what `pip install 'uvgrasp[torch]'` adds
ERR_NO_TORCH = "error: this uvmodel command needs {module}, which is not installed: pip install 'uvgrasp[torch]'"


def main() -> None:
    """Entry point of the ``uvmodel`` console script.

    The commands import torch when they run (``--help`` and ``--version`` do not), so a plain
    ``pip install uvgrasp`` gets one line naming the extra and exit status 2 instead of a traceback.
    """
    import sys

    try:
        app()
    except ModuleNotFoundError as exc:
        module = (exc.name or "").split(".")[0]
        if module not in TORCH_MODULES:
            raise
        print(ERR_NO_TORCH.format(module=module), file=sys.stderr)
        sys.exit(USAGE_ERROR)
