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
    views: int = typer.Option(1, "--views", min=1, help="Cameras per grasp, orbiting about the gravity axis."),
    split: str = typer.Option("", "--split", help="train, val or test: each split's grasps come from its own seed "
                              "(none shared between splits, nor with the demo split)."),
    elevation: float = typer.Option(0.0, "--elevation", min=0.0, max=0.6,
                                    help="Camera pitch range in radians (0: gravity exactly image-down)."),
) -> None:
    """Write a synthetic dataset: images, masks, labels, index.json, card.md and a schema v1 gt.npz."""
    from uvmodel.data.commands import run_synth

    try:
        summary = run_synth(out, n, size, seed, objects, image_format, _err, workers, views, split, elevation)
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


train_app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                        help="Train a network (resumable: the same command continues a killed run).")
app.add_typer(train_app, name="train")


# the loop options of the image networks' trainings (RGB2UV, MANO CNN)
_LOOP_OPTIONS = dict(
    epochs=typer.Option(None, "--epochs", min=1, help="Override the preset's epochs."),
    batch_size=typer.Option(None, "--batch-size", min=1, help="Override the batch size (per process)."),
    lr=typer.Option(None, "--lr", min=0.0, help="Override the learning rate."),
    device=typer.Option("cpu", "--device", help="cpu, cuda, cuda:1, ..."),
    seed=typer.Option(0, "--seed", help="Seed of initialisation, shuffling and augmentation."),
    workers=typer.Option(0, "--workers", min=0, help="DataLoader worker processes."),
    root=typer.Option(None, "--root", help="Root mode recorded for prediction: object (default) or gt."),
    backbone_weights=typer.Option(None, "--backbone-weights",
                                  help="A torchvision ResNet state dict to start the encoder from."),
    resume=typer.Option(True, "--resume/--no-resume", help="Continue from OUT/last.pt when it exists."),
)


@train_app.command("rgb2uv")
def train_rgb2uv(
    data: Path = typer.Option(..., "--data", help="Training dataset folder (`uvmodel synth --split train`)."),
    val: Optional[Path] = typer.Option(None, "--val", help="Validation dataset folder (`uvmodel synth --split val`)."),
    out: Path = typer.Option(..., "--out", help="Run folder: last.pt, best.pt, history.csv, curves.png."),
    preset: str = typer.Option("cpu", "--preset", help="paper, cpu or tiny (uvmodel.train.presets)."),
    epochs: Optional[int] = _LOOP_OPTIONS["epochs"], batch_size: Optional[int] = _LOOP_OPTIONS["batch_size"],
    lr: Optional[float] = _LOOP_OPTIONS["lr"], device: str = _LOOP_OPTIONS["device"], seed: int = _LOOP_OPTIONS["seed"],
    workers: int = _LOOP_OPTIONS["workers"], root: Optional[str] = _LOOP_OPTIONS["root"],
    backbone_weights: Optional[Path] = _LOOP_OPTIONS["backbone_weights"], resume: bool = _LOOP_OPTIONS["resume"],
    init: Optional[Path] = typer.Option(None, "--init", help="Start from this RGB2UV checkpoint's weights "
                                        "(fine-tuning; a fresh optimiser and schedule)."),
    contact_loss: Optional[str] = typer.Option(None, "--contact-loss",
                                               help="l1 (the paper's, the presets') or bce (weighted, ours)."),
    contact_pos_weight: Optional[float] = typer.Option(None, "--contact-pos-weight",
                                                       help="bce: weight of the contact texels."),
    dataset: str = typer.Option("synth", "--dataset", help="synth (--data is a `uvmodel synth` folder), or "
                                "freihand, ho3d, dexycb (--data is the dataset's root, see the README)."),
    split: Optional[str] = typer.Option(None, "--split", help="Real datasets: training split (default training, "
                                        "train, s0-train)."),
    val_split: Optional[str] = typer.Option(None, "--val-split", help="Real datasets: validation split of the same "
                                            "root (default evaluation, none, s0-val)."),
    mano_dir: Optional[Path] = typer.Option(None, "--mano-dir", help="Real datasets: folder with MANO_RIGHT.pkl "
                                            "(vertices, and the UV atlas built from it; default $UVGRASP_MANO_DIR)."),
    objects: Optional[Path] = typer.Option(None, "--objects", help="Real datasets: the object models the poses "
                                           "belong to (HO3D: YCB-Video models; DexYCB: default ROOT/models)."),
) -> None:
    """Train RGB2UV (U-Net: UV coordinate map, contact mask, texture) on synthetic data or FreiHAND / HO3D / DexYCB."""
    from uvmodel.checkpoint import CheckpointError
    from uvmodel.train.commands import run_train_rgb2uv

    real = ("freihand", "ho3d", "dexycb")
    if dataset not in ("synth", *real):
        _fail(f"--dataset: expected synth, {', '.join(real)}, got {dataset!r}")
    if dataset == "synth":
        for name, folder in (("--data", data), ("--val", val)):
            if folder is not None and not (folder / "index.json").is_file():
                _fail(f"{name}: {str(folder)!r} is not a dataset folder (no index.json)")
        given = [n for n, v in (("--split", split), ("--val-split", val_split), ("--mano-dir", mano_dir),
                                ("--objects", objects)) if v is not None]
        if given:
            _fail(f"{', '.join(given)}: only with --dataset freihand, ho3d or dexycb")
    else:
        if val is not None:
            _fail(f"--val: a synthetic folder; with --dataset {dataset} choose --val-split of the same root")
        for name, folder in (("--data", data), ("--mano-dir", mano_dir), ("--objects", objects)):
            if folder is not None and not folder.is_dir():
                _fail(f"{name}: {str(folder)!r} is not a folder")
    if backbone_weights is not None and not backbone_weights.is_file():
        _fail(f"--backbone-weights: {str(backbone_weights)!r} is not a file")
    if init is not None and not init.is_file():
        _fail(f"--init: {str(init)!r} is not a file")
    if not resume and (out / "last.pt").exists():
        _fail(f"--out: {str(out)!r} already holds a run (last.pt); use another folder or --resume")
    try:
        summary = run_train_rgb2uv(data, val, out, preset, epochs=epochs, batch_size=batch_size, lr=lr, device=device,
                                   seed=seed, workers=workers, root=root, backbone_weights=backbone_weights,
                                   log=lambda m: _err.print(m, highlight=False), init=init,
                                   contact_loss=contact_loss, contact_pos_weight=contact_pos_weight, dataset=dataset,
                                   split=split, val_split=val_split, mano_dir=mano_dir, objects=objects)
    except (CheckpointError, ValueError) as exc:
        _fail(str(exc))
    _err.print(f"trained {summary.epochs_run} epochs ({summary.steps_run} steps, {summary.seconds:.0f} s); "
               f"best validation score {summary.best_score:.3f}; {out}/best.pt", highlight=False)


def _train_vae(kind: str, data: Path, maps: Optional[Path], val: Optional[Path], val_maps: Optional[Path], out: Path,
               preset: str, epochs, batch_size, lr, device, seed, workers, noise, pene_region) -> None:
    from uvmodel.checkpoint import CheckpointError
    from uvmodel.train.commands import run_train_vae

    for name, folder in (("--data", data), ("--val", val)):
        if folder is not None and not (folder / "index.json").is_file():
            _fail(f"{name}: {str(folder)!r} is not a dataset folder (no index.json)")
    for name, path in (("--maps", maps), ("--val-maps", val_maps)):
        if path is not None and not path.is_file():
            _fail(f"{name}: {str(path)!r} is not a file (`uvmodel predict --save-maps` writes one)")
    if pene_region not in ("contact", "all"):
        _fail(f"--pene-region: expected contact or all, got {pene_region!r}")
    try:
        summary = run_train_vae(kind, data, maps, val, val_maps, out, preset, epochs=epochs, batch_size=batch_size,
                                lr=lr, device=device, seed=seed, workers=workers, noise=noise,
                                pene_region=pene_region, log=lambda m: _err.print(m, highlight=False))
    except (CheckpointError, ValueError) as exc:
        _fail(str(exc))
    _err.print(f"trained {summary.epochs_run} epochs ({summary.steps_run} steps, {summary.seconds:.0f} s); "
               f"best validation score {summary.best_score:.3f}; {out}/best.pt", highlight=False)


_VAE_OPTIONS = dict(
    data=typer.Option(..., "--data", help="Training dataset folder."),
    maps=typer.Option(None, "--maps", help="RGB2UV's maps of --data (`uvmodel predict --save-maps`); "
                      "default: the ground-truth maps plus noise."),
    val=typer.Option(None, "--val", help="Validation dataset folder."),
    val_maps=typer.Option(None, "--val-maps", help="RGB2UV's maps of --val."),
    out=typer.Option(..., "--out", help="Run folder."),
    preset=typer.Option("cpu", "--preset", help="paper, cpu or tiny."),
    epochs=typer.Option(None, "--epochs", min=1), batch_size=typer.Option(None, "--batch-size", min=1),
    lr=typer.Option(None, "--lr", min=0.0), device=typer.Option("cpu", "--device"),
    seed=typer.Option(0, "--seed"), workers=typer.Option(0, "--workers", min=0),
    noise=typer.Option(0.02, "--noise", min=0.0, help="Without --maps: per-vertex noise of the input map (normalised)."),
)


@train_app.command("graspvae")
def train_graspvae(
    data: Path = _VAE_OPTIONS["data"], maps: Optional[Path] = _VAE_OPTIONS["maps"],
    val: Optional[Path] = _VAE_OPTIONS["val"], val_maps: Optional[Path] = _VAE_OPTIONS["val_maps"],
    out: Path = _VAE_OPTIONS["out"], preset: str = _VAE_OPTIONS["preset"],
    epochs: Optional[int] = _VAE_OPTIONS["epochs"], batch_size: Optional[int] = _VAE_OPTIONS["batch_size"],
    lr: Optional[float] = _VAE_OPTIONS["lr"], device: str = _VAE_OPTIONS["device"], seed: int = _VAE_OPTIONS["seed"],
    workers: int = _VAE_OPTIONS["workers"], noise: float = _VAE_OPTIONS["noise"],
    pene_region: str = typer.Option("contact", "--pene-region", help="contact (inside test on the contact region) or all."),
) -> None:
    """Train GraspVAE (Hand+Object): L_P + L_grad + L_V + 0.001 L_KL + L_pene, conditioned on the object's points."""
    _train_vae("graspvae", data, maps, val, val_maps, out, preset, epochs, batch_size, lr, device, seed, workers,
               noise, pene_region)


@train_app.command("handonly")
def train_handonly(
    data: Path = _VAE_OPTIONS["data"], maps: Optional[Path] = _VAE_OPTIONS["maps"],
    val: Optional[Path] = _VAE_OPTIONS["val"], val_maps: Optional[Path] = _VAE_OPTIONS["val_maps"],
    out: Path = _VAE_OPTIONS["out"], preset: str = _VAE_OPTIONS["preset"],
    epochs: Optional[int] = _VAE_OPTIONS["epochs"], batch_size: Optional[int] = _VAE_OPTIONS["batch_size"],
    lr: Optional[float] = _VAE_OPTIONS["lr"], device: str = _VAE_OPTIONS["device"], seed: int = _VAE_OPTIONS["seed"],
    workers: int = _VAE_OPTIONS["workers"], noise: float = _VAE_OPTIONS["noise"],
) -> None:
    """Train the Hand Only VAE: the same network without the object, trained without L_pene."""
    _train_vae("handonly", data, maps, val, val_maps, out, preset, epochs, batch_size, lr, device, seed, workers,
               noise, "all")


@train_app.command("manocnn")
def train_manocnn(
    data: Path = typer.Option(..., "--data", help="Training dataset folder (`uvmodel synth --split train`)."),
    val: Optional[Path] = typer.Option(None, "--val", help="Validation dataset folder (`uvmodel synth --split val`)."),
    out: Path = typer.Option(..., "--out", help="Run folder: last.pt, best.pt, history.csv, curves.png."),
    preset: str = typer.Option("cpu", "--preset", help="paper, cpu or tiny: the RGB2UV preset of that name's backbone, "
                               "crop and loop options."),
    hand_model: Optional[str] = typer.Option(None, "--hand-model", help="Hand layer: openhand-right, mano-right, ... "
                                             "(default: the data's; mano-<side> with --mano-dir)."),
    mano_dir: Optional[Path] = typer.Option(None, "--mano-dir", help="Folder with MANO_RIGHT.pkl / MANO_LEFT.pkl "
                                            "(default: $UVGRASP_MANO_DIR)."),
    epochs: Optional[int] = _LOOP_OPTIONS["epochs"], batch_size: Optional[int] = _LOOP_OPTIONS["batch_size"],
    lr: Optional[float] = _LOOP_OPTIONS["lr"], device: str = _LOOP_OPTIONS["device"], seed: int = _LOOP_OPTIONS["seed"],
    workers: int = _LOOP_OPTIONS["workers"], root: Optional[str] = _LOOP_OPTIONS["root"],
    backbone_weights: Optional[Path] = _LOOP_OPTIONS["backbone_weights"], resume: bool = _LOOP_OPTIONS["resume"],
) -> None:
    """Train MANO CNN (the parametric baseline): hand layer parameters (6D rotations, shape, wrist) from the crop."""
    from graspeval.assets.hands import KNOWN_HAND_MODELS
    from uvmodel.checkpoint import CheckpointError
    from uvmodel.train.commands import run_train_manocnn

    for name, folder in (("--data", data), ("--val", val)):
        if folder is not None and not (folder / "index.json").is_file():
            _fail(f"{name}: {str(folder)!r} is not a dataset folder (no index.json)")
    if hand_model is not None and hand_model not in KNOWN_HAND_MODELS:
        _fail(f"--hand-model: expected one of {', '.join(KNOWN_HAND_MODELS)}, got {hand_model!r}")
    if mano_dir is not None and not mano_dir.is_dir():
        _fail(f"--mano-dir: {str(mano_dir)!r} is not a folder")
    if backbone_weights is not None and not backbone_weights.is_file():
        _fail(f"--backbone-weights: {str(backbone_weights)!r} is not a file")
    if not resume and (out / "last.pt").exists():
        _fail(f"--out: {str(out)!r} already holds a run (last.pt); use another folder or --resume")
    try:
        summary = run_train_manocnn(data, val, out, preset, hand_model=hand_model, mano_dir=mano_dir, epochs=epochs,
                                    batch_size=batch_size, lr=lr, device=device, seed=seed, workers=workers, root=root,
                                    backbone_weights=backbone_weights, log=lambda m: _err.print(m, highlight=False))
    except (CheckpointError, ValueError) as exc:
        _fail(str(exc))
    _err.print(f"trained {summary.epochs_run} epochs ({summary.steps_run} steps, {summary.seconds:.0f} s); "
               f"best validation score {summary.best_score:.3f}; {out}/best.pt", highlight=False)


@app.command()
def refine(
    vae: Path = typer.Option(..., "--vae", help="GraspVAE (Hand+Object) or Hand Only checkpoint."),
    maps: Path = typer.Option(..., "--maps", help="RGB2UV's maps of --data (`uvmodel predict --save-maps`)."),
    data: Path = typer.Option(..., "--data", help="Dataset folder the maps were predicted on."),
    out: Path = typer.Option(..., "--out", help="Schema v1 file; refine.json and trajectories.csv go beside it."),
    lr: float = typer.Option(1e-6, "--lr", help="Learning rate (the paper: 1e-6)."),
    tol: float = typer.Option(1e-6, "--tol", help="A sample stops when its loss changes by less than this."),
    max_steps: int = typer.Option(1000, "--max-steps", min=0, help="At most this many steps."),
    w_kl: float = typer.Option(1.0, "--w-kl"), w_pene: float = typer.Option(1.0, "--w-pene"),
    optimizer: str = typer.Option("adam", "--optimizer", help="adam, sgd or lbfgs (then --lr 1 is usual)."),
    region: str = typer.Option("contact", "--region", help="Where the inside test runs: contact (the predicted "
                               "contact mask, the paper's), proximity (z_0's vertices within --proximity of the "
                               "object) or all."),
    proximity: float = typer.Option(0.004, "--proximity", help="Distance of the proximity region, metres."),
    seed: int = typer.Option(0, "--seed"),
    batch_size: int = typer.Option(32, "--batch-size", min=1), device: str = typer.Option("cpu", "--device"),
) -> None:
    """Refine hands in GraspVAE's latent space against the known object (Hand Only: decode without optimising)."""
    from graspeval.io.schema import SchemaError
    from uvmodel.infer.refine import RefineConfig, run_refine
    from uvmodel.checkpoint import CheckpointError

    if not (data / "index.json").is_file():
        _fail(f"--data: {str(data)!r} is not a dataset folder (no index.json)")
    if not maps.is_file():
        _fail(f"--maps: {str(maps)!r} is not a file (`uvmodel predict --save-maps` writes one)")
    try:
        config = RefineConfig(lr=lr, tol=tol, max_steps=max_steps, w_kl=w_kl, w_pene=w_pene, optimizer=optimizer,
                              region=region, proximity_m=proximity, seed=seed)
        path = run_refine(vae, maps, data, out, config, batch_size, device, _err)
    except (CheckpointError, SchemaError, ValueError) as exc:
        _fail(str(exc))
    _err.print(f"wrote {path}, {path.parent / 'refine.json'}, {path.parent / 'trajectories.csv'}", highlight=False)


@app.command()
def sweep(
    vae: Path = typer.Option(..., "--vae", help="GraspVAE checkpoint."),
    maps: Path = typer.Option(..., "--maps", help="RGB2UV's maps of --data (`uvmodel predict --save-maps`)."),
    data: Path = typer.Option(..., "--data", help="Dataset folder the maps were predicted on."),
    gt: Path = typer.Option(..., "--gt", help="Ground truth (schema v1) the settings are scored against."),
    out: Path = typer.Option(..., "--out", help="Sweep folder (resumable): settings/, compare/, summary.md."),
    grid: list[str] = typer.Option(..., "--grid", help="NAME=V1,V2,... (a refine option: lr, tol, max_steps, "
                                   "w_kl, w_pene, optimizer, region, proximity_m, seed). Repeatable: the product."),
    baseline: Optional[str] = typer.Option(None, "--baseline", help="The setting the others are compared with, "
                                           "e.g. \"lr=1e-6,max_steps=1000\" (default: the paper's)."),
    fail_on: Optional[list[str]] = typer.Option(None, "--fail-on", help="As `graspeval compare`: METRIC:+X or "
                                                "METRIC:+X%; exit 1 when a setting is worse by more. Repeatable."),
    region: str = typer.Option("contact", "--region", help="The region of settings that do not sweep it."),
    max_steps: int = typer.Option(1000, "--max-steps", min=0, help="max_steps of settings that do not sweep it."),
    workers: int = typer.Option(1, "--workers", min=1, help="graspeval evaluate's worker processes."),
    no_sim: bool = typer.Option(False, "--no-sim", help="Skip the simulation (SD) in the evaluations."),
    batch_size: int = typer.Option(32, "--batch-size", min=1), device: str = typer.Option("cpu", "--device"),
    n_boot: int = typer.Option(1000, "--n-boot", min=1, help="Bootstrap resamples of the comparison."),
) -> None:
    """Compare latent-optimisation settings: refine per setting, `graspeval evaluate` each, `graspeval compare`."""
    from graspeval.io.schema import SchemaError
    from graspeval.report.compare import GateError, RunMismatchError
    from graspeval.runner.store import StoreMismatchError
    from uvmodel.infer.refine import RefineConfig
    from uvmodel.infer.sweep import SweepError, gate_text, parse_grid, parse_setting, run_sweep
    from uvmodel.checkpoint import CheckpointError

    if not (data / "index.json").is_file():
        _fail(f"--data: {str(data)!r} is not a dataset folder (no index.json)")
    for name, path in (("--vae", vae), ("--maps", maps), ("--gt", gt)):
        if not path.is_file():
            _fail(f"{name}: {str(path)!r} is not a file")
    try:
        axes = parse_grid(grid)
        base = parse_setting(baseline, axes) if baseline else None
        result = run_sweep(vae, maps, data, gt, out, axes, baseline=base, gates=fail_on or (),
                           base=RefineConfig(region=region, max_steps=max_steps), workers=workers,
                           simulate=not no_sim, batch_size=batch_size, device=device, n_boot=n_boot,
                           log=lambda m: _err.print(m, highlight=False, markup=False))
    except (SweepError, GateError, RunMismatchError, StoreMismatchError, CheckpointError, SchemaError,
            ValueError) as exc:
        _fail(str(exc))
    _err.print(f"wrote {out / 'summary.md'}, {out / 'compare' / 'compare.html'}", highlight=False)
    for g in result["gates"]:
        _err.print(gate_text(g), highlight=False, markup=False)
    for label, problem in result["invalid"].items():
        _err.print(f"setting {label}: invalid output, not evaluated ({problem})", highlight=False, markup=False)
    if any(g["failed"] for g in result["gates"]):
        raise typer.Exit(1)


@app.command()
def fit(
    pred: Path = typer.Option(..., "--pred", help="RGB2UV's prediction file (`uvmodel predict`), schema v1."),
    out: Path = typer.Option(..., "--out", help="Schema v1 file; fit.json and <stem>_params.npz go beside it."),
    data: Optional[Path] = typer.Option(None, "--data", help="Dataset folder the prediction was made on (checked: "
                                        "every sample must be in it; recorded)."),
    adam_steps: int = typer.Option(200, "--adam-steps", min=0, help="Adam steps before L-BFGS."),
    steps: int = typer.Option(100, "--steps", min=0, help="L-BFGS iterations after Adam."),
    restarts: int = typer.Option(0, "--restarts", min=0, help="Extra perturbed starts per sample (best kept)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the restarts' perturbations."),
    w_prior: float = typer.Option(0.01, "--w-prior", min=0.0, help="Weight of the pose prior (mm^2 per unit)."),
    w_limits: float = typer.Option(1000.0, "--w-limits", min=0.0, help="Weight of the joint limits (mm^2 per rad^2)."),
    hand_model: Optional[str] = typer.Option(None, "--hand-model", help="Layer to fit (default: the prediction's "
                                             "topology; mano-<side> with --mano-dir, fitted to the 21 joints)."),
    mano_dir: Optional[Path] = typer.Option(None, "--mano-dir", help="Folder with MANO_RIGHT.pkl / MANO_LEFT.pkl."),
    batch_size: int = typer.Option(32, "--batch-size", min=1),
) -> None:
    """MANO Fit: fit the hand layer's parameters to RGB2UV's predicted vertices (Adam, then L-BFGS; limits, prior)."""
    from graspeval.assets.hands import KNOWN_HAND_MODELS
    from graspeval.io.schema import SchemaError
    from uvmodel.infer.fit import FitConfig, run_fit

    if not pred.is_file():
        _fail(f"--pred: {str(pred)!r} is not a file (`uvmodel predict` writes one)")
    if out.suffix != ".npz":
        _fail(f"--out: expected a file ending in .npz, got {str(out)!r}")
    if data is not None and not (data / "index.json").is_file():
        _fail(f"--data: {str(data)!r} is not a dataset folder (no index.json)")
    if hand_model is not None and hand_model not in KNOWN_HAND_MODELS:
        _fail(f"--hand-model: expected one of {', '.join(KNOWN_HAND_MODELS)}, got {hand_model!r}")
    if mano_dir is not None and not mano_dir.is_dir():
        _fail(f"--mano-dir: {str(mano_dir)!r} is not a folder")
    try:
        config = FitConfig(adam_steps=adam_steps, lbfgs_steps=steps, restarts=restarts, seed=seed, w_prior=w_prior,
                           w_limits=w_limits)
        path = run_fit(pred, out, config, data, batch_size, mano_dir, hand_model, _err)
    except (SchemaError, ValueError) as exc:
        _fail(str(exc))
    _err.print(f"wrote {path}, {path.parent / 'fit.json'}, {path.with_name(path.stem + '_params.npz')}",
               highlight=False)


@app.command()
def predict(
    checkpoint: Path = typer.Option(..., "--checkpoint", help="RGB2UV or MANO CNN checkpoint (best.pt, last.pt or assets/models/*.pt)."),
    data: Path = typer.Option(..., "--data", help="Dataset folder (e.g. assets/demo)."),
    out: Path = typer.Option(..., "--out", help="Schema v1 prediction file to write (pred.json is written beside it)."),
    save_maps: Optional[Path] = typer.Option(None, "--save-maps", help="Also keep P_hat, M_con and the texture map (npz)."),
    root: Optional[str] = typer.Option(None, "--root", help="object (wrist depth from the given object) or gt; default: the checkpoint's."),
    device: str = typer.Option("cpu", "--device", help="cpu, cuda, ..."),
    batch_size: int = typer.Option(16, "--batch-size", min=1),
    mano_dir: Optional[Path] = typer.Option(None, "--mano-dir", help="MANO CNN trained on a user's MANO: the folder "
                                            "with MANO_RIGHT.pkl (default: $UVGRASP_MANO_DIR)."),
) -> None:
    """Predict hand meshes and contact from images with RGB2UV (or meshes with MANO CNN); writes a file
    `graspeval evaluate` scores."""
    from graspeval.io.schema import SchemaError
    from uvmodel.infer.predict import run_predict
    from uvmodel.checkpoint import CheckpointError

    if not (data / "index.json").is_file():
        _fail(f"--data: {str(data)!r} is not a dataset folder (no index.json)")
    if out.suffix != ".npz":
        _fail(f"--out: expected a file ending in .npz, got {str(out)!r}")
    if mano_dir is not None and not mano_dir.is_dir():
        _fail(f"--mano-dir: {str(mano_dir)!r} is not a folder")
    try:
        path = run_predict(checkpoint, data, out, save_maps, root, device, batch_size, _err, mano_dir)
    except (CheckpointError, SchemaError, ValueError) as exc:
        _fail(str(exc))
    _err.print(f"wrote {path}" + (f" and {save_maps}" if save_maps else ""), highlight=False)


@app.command()
def benchmark(
    data: Path = typer.Option(..., "--data", help="Test split: a `uvmodel synth` folder with gt.npz (e.g. assets/demo)."),
    models: Optional[Path] = typer.Option(None, "--models", help="Folder of the checkpoints: rgb2uv, manocnn, "
                                          "graspvae, handonly as <kind>_<preset>.pt (e.g. assets/models)."),
    out: Path = typer.Option(..., "--out", help="Benchmark folder (resumable): table.md, table.json, table.csv, "
                             "table.png; rows/, evals/, compare/."),
    extra: Optional[list[str]] = typer.Option(None, "--extra", help="NAME=FILE: a reference row (schema v1 "
                                              "predictions on the same samples). Repeatable."),
    refine: str = typer.Option(None, "--refine", help="Hand+Object's `uvmodel refine` options, NAME=V,... "
                               "(default: the table's setting, uvmodel.infer.benchmark.TABLE_REFINE)."),
    fit: str = typer.Option("", "--fit", help="MANO Fit's options, NAME=V,... (adam_steps, lbfgs_steps, w_prior, "
                            "...; default: `uvmodel fit`'s)."),
    n: Optional[int] = typer.Option(None, "--n", min=2, help="Only the first N samples of --data."),
    jobs: int = typer.Option(2, "--jobs", min=1, help="Steps run at once (processes)."),
    workers: int = typer.Option(2, "--workers", min=1, help="graspeval evaluate's processes (with --jobs 1)."),
    no_sim: bool = typer.Option(False, "--no-sim", help="Skip the simulation (no SD columns)."),
    n_boot: int = typer.Option(1000, "--n-boot", min=1, help="Bootstrap resamples of every interval."),
    seed: int = typer.Option(0, "--seed", help="Seed of the bootstrap and of any training."),
    batch_size: int = typer.Option(32, "--batch-size", min=1),
    preset: str = typer.Option("cpu", "--preset", help="Which checkpoints of --models (<kind>_<preset>.pt), or "
                               "the preset --train trains with (paper, cpu, tiny)."),
    train: bool = typer.Option(False, "--train", help="Retrain all four models from scratch with --preset on "
                               "--train-data first (RGB2UV, its maps, GraspVAE, Hand Only, MANO CNN)."),
    train_data: Optional[Path] = typer.Option(None, "--train-data", help="--train: the training split."),
    val_data: Optional[Path] = typer.Option(None, "--val-data", help="--train: the validation split."),
    epochs: Optional[int] = typer.Option(None, "--epochs", min=1, help="--train: override the preset's epochs."),
) -> None:
    """The paper's Table 1 on a test split: every method predicted, refined or fitted, each row scored by
    `graspeval evaluate` and compared by `graspeval compare`; writes table.md with the paper's DexYCB rows beside."""
    from graspeval.io.schema import SchemaError
    from graspeval.report.compare import RunMismatchError
    from graspeval.runner.store import StoreMismatchError
    from uvmodel.infer.benchmark import TABLE_REFINE, BenchmarkConfig, BenchmarkError, run_benchmark
    from uvmodel.checkpoint import CheckpointError

    if models is not None and not models.is_dir():
        _fail(f"--models: {str(models)!r} is not a folder")
    if not train and (train_data or val_data or epochs):
        _fail("--train-data, --val-data, --epochs: only with --train")
    pairs = {}
    for item in extra or []:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            _fail(f"--extra {item!r}: expected NAME=FILE, e.g. noisy=assets/demo/pred_medium.npz")
        if name in pairs:
            _fail(f"--extra {item!r}: row {name!r} is given twice")
        pairs[name] = Path(path)
    try:
        config = BenchmarkConfig(refine=TABLE_REFINE if refine is None else refine, fit=fit, n=n, jobs=jobs,
                                 workers=workers, simulate=not no_sim, n_boot=n_boot, seed=seed,
                                 batch_size=batch_size, preset=preset, train=train,
                                 train_data=None if train_data is None else str(train_data),
                                 val_data=None if val_data is None else str(val_data), epochs=epochs)
        run_benchmark(data, models, out, config, extra=pairs, log=lambda m: _err.print(m, highlight=False,
                                                                                      markup=False))
    except (BenchmarkError, CheckpointError, SchemaError, RunMismatchError, StoreMismatchError, ValueError) as exc:
        _fail(str(exc))
    _err.print(f"wrote {out / 'table.md'} (and table.json, table.csv, table.png); reports: "
               f"{out / 'evals'}/<row>/report.html, {out / 'compare' / 'compare.html'}", highlight=False)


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
