"""`uvmodel train ...`: the training commands of every network (RGB2UV, GraspVAE, Hand Only, MANO CNN)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from uvmodel.cli_common import err, fail

__all__ = ["train_app"]

# Each command imports what it needs when it runs (numpy, torch, graspeval, the uvmodel modules): `uvmodel --help`
# and a plain `pip install uvgrasp` without torch must stay light.

train_app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                        help="Train a network (resumable: the same command continues a killed run).")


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


def _check_run_files(out: Path, resume: bool, **files: Path | None) -> None:
    """Each given file exists (named by its option), and --out holds no run unless --resume."""
    for name, path in files.items():
        if path is not None and not path.is_file():
            fail(f"--{name.replace('_', '-')}: {str(path)!r} is not a file")
    if not resume and (out / "last.pt").exists():
        fail(f"--out: {str(out)!r} already holds a run (last.pt); use another folder or --resume")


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
    contact_loss: Optional[str] = typer.Option(None, "--contact-loss", help="l1 (the paper's, the paper "
                                               "preset's), bce (positive-weighted), dice or bce+dice (ours)."),
    contact_pos_weight: Optional[float] = typer.Option(None, "--contact-pos-weight",
                                                       help="bce, bce+dice: weight of the contact texels."),
    decoders: Optional[str] = typer.Option(None, "--decoders", help="separate (the paper's three decoders) or "
                                           "shared (one trunk, three heads); default: the preset's."),
    contact_target: Optional[str] = typer.Option(None, "--contact-target", help="paper (M_con: triangles with "
                                                 "three contact vertices) or interpolated (the vertex labels "
                                                 "interpolated over the atlas)."),
    texture_geometry: Optional[str] = typer.Option(None, "--texture-geometry", help="attached (L_texture's "
                                                   "gradient reaches P) or detached (it trains only the texture)."),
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
        fail(f"--dataset: expected synth, {', '.join(real)}, got {dataset!r}")
    if dataset == "synth":
        for name, folder in (("--data", data), ("--val", val)):
            if folder is not None and not (folder / "index.json").is_file():
                fail(f"{name}: {str(folder)!r} is not a dataset folder (no index.json)")
        given = [n for n, v in (("--split", split), ("--val-split", val_split), ("--mano-dir", mano_dir),
                                ("--objects", objects)) if v is not None]
        if given:
            fail(f"{', '.join(given)}: only with --dataset freihand, ho3d or dexycb")
    else:
        if val is not None:
            fail(f"--val: a synthetic folder; with --dataset {dataset} choose --val-split of the same root")
        for name, folder in (("--data", data), ("--mano-dir", mano_dir), ("--objects", objects)):
            if folder is not None and not folder.is_dir():
                fail(f"{name}: {str(folder)!r} is not a folder")
    _check_run_files(out, resume, backbone_weights=backbone_weights, init=init)
    try:
        summary = run_train_rgb2uv(data, val, out, preset, epochs=epochs, batch_size=batch_size, lr=lr, device=device,
                                   seed=seed, workers=workers, root=root, backbone_weights=backbone_weights,
                                   log=lambda m: err.print(m, highlight=False), init=init,
                                   contact_loss=contact_loss, contact_pos_weight=contact_pos_weight,
                                   decoders=decoders, texture_geometry=texture_geometry,
                                   contact_target=contact_target, dataset=dataset,
                                   split=split, val_split=val_split, mano_dir=mano_dir, objects=objects)
    except (CheckpointError, ValueError) as exc:
        fail(str(exc))
    err.print(f"trained {summary.epochs_run} epochs ({summary.steps_run} steps, {summary.seconds:.0f} s); "
               f"best validation score {summary.best_score:.3f}; {out}/best.pt", highlight=False)


def _train_vae(kind: str, data: Path, maps: Optional[Path], val: Optional[Path], val_maps: Optional[Path], out: Path,
               preset: str, epochs, batch_size, lr, device, seed, workers, noise, pene_region,
               pose_noise: Optional[Path] = None, kl_weight: Optional[float] = None) -> None:
    from uvmodel.checkpoint import CheckpointError
    from uvmodel.train.commands import run_train_vae

    for name, folder in (("--data", data), ("--val", val)):
        if folder is not None and not (folder / "index.json").is_file():
            fail(f"{name}: {str(folder)!r} is not a dataset folder (no index.json)")
    for name, path in (("--maps", maps), ("--val-maps", val_maps)):
        if path is not None and not path.is_file():
            fail(f"{name}: {str(path)!r} is not a file (`uvmodel predict --save-maps` writes one)")
    if pose_noise is not None and not pose_noise.is_file():
        fail(f"--pose-noise: {str(pose_noise)!r} is not a file (`uvmodel train pose-noise` writes one)")
    if pene_region not in ("contact", "all"):
        fail(f"--pene-region: expected contact or all, got {pene_region!r}")
    try:
        summary = run_train_vae(kind, data, maps, val, val_maps, out, preset, epochs=epochs, batch_size=batch_size,
                                lr=lr, device=device, seed=seed, workers=workers, noise=noise,
                                pene_region=pene_region, log=lambda m: err.print(m, highlight=False),
                                pose_noise=pose_noise, kl_weight=kl_weight)
    except (CheckpointError, ValueError) as exc:
        fail(str(exc))
    err.print(f"trained {summary.epochs_run} epochs ({summary.steps_run} steps, {summary.seconds:.0f} s); "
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
    pose_noise=typer.Option(None, "--pose-noise", help="Without --maps: move the true hands first by this structured "
                            "noise (a file of `uvmodel train pose-noise`, measured on RGB2UV's validation errors)."),
    kl_weight=typer.Option(None, "--kl-weight", min=0.0, help="Weight of L_KL (default: the paper's 0.001); "
                           "recorded in the run's config."),
)


@train_app.command("graspvae")
def train_graspvae(
    data: Path = _VAE_OPTIONS["data"], maps: Optional[Path] = _VAE_OPTIONS["maps"],
    val: Optional[Path] = _VAE_OPTIONS["val"], val_maps: Optional[Path] = _VAE_OPTIONS["val_maps"],
    out: Path = _VAE_OPTIONS["out"], preset: str = _VAE_OPTIONS["preset"],
    epochs: Optional[int] = _VAE_OPTIONS["epochs"], batch_size: Optional[int] = _VAE_OPTIONS["batch_size"],
    lr: Optional[float] = _VAE_OPTIONS["lr"], device: str = _VAE_OPTIONS["device"], seed: int = _VAE_OPTIONS["seed"],
    workers: int = _VAE_OPTIONS["workers"], noise: float = _VAE_OPTIONS["noise"],
    pose_noise: Optional[Path] = _VAE_OPTIONS["pose_noise"],
    kl_weight: Optional[float] = _VAE_OPTIONS["kl_weight"],
    pene_region: str = typer.Option("contact", "--pene-region", help="contact (inside test on the contact region) or all."),
) -> None:
    """Train GraspVAE (Hand+Object): L_P + L_grad + L_V + 0.001 L_KL + L_pene, conditioned on the object's points."""
    _train_vae("graspvae", data, maps, val, val_maps, out, preset, epochs, batch_size, lr, device, seed, workers,
               noise, pene_region, pose_noise, kl_weight)


@train_app.command("handonly")
def train_handonly(
    data: Path = _VAE_OPTIONS["data"], maps: Optional[Path] = _VAE_OPTIONS["maps"],
    val: Optional[Path] = _VAE_OPTIONS["val"], val_maps: Optional[Path] = _VAE_OPTIONS["val_maps"],
    out: Path = _VAE_OPTIONS["out"], preset: str = _VAE_OPTIONS["preset"],
    epochs: Optional[int] = _VAE_OPTIONS["epochs"], batch_size: Optional[int] = _VAE_OPTIONS["batch_size"],
    lr: Optional[float] = _VAE_OPTIONS["lr"], device: str = _VAE_OPTIONS["device"], seed: int = _VAE_OPTIONS["seed"],
    workers: int = _VAE_OPTIONS["workers"], noise: float = _VAE_OPTIONS["noise"],
    pose_noise: Optional[Path] = _VAE_OPTIONS["pose_noise"],
    kl_weight: Optional[float] = _VAE_OPTIONS["kl_weight"],
) -> None:
    """Train the Hand Only VAE: the same network without the object, trained without L_pene."""
    _train_vae("handonly", data, maps, val, val_maps, out, preset, epochs, batch_size, lr, device, seed, workers,
               noise, "all", pose_noise, kl_weight)


@train_app.command("pose-noise")
def train_pose_noise(
    pred: Path = typer.Argument(..., help="RGB2UV's predictions of a validation folder (`uvmodel predict --out`)."),
    data: Path = typer.Option(..., "--data", help="That validation folder (the truth and the hands' parameters)."),
    out: Path = typer.Option(..., "--out", help="JSON file to write (read by --pose-noise)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the draws of the articulation search."),
) -> None:
    """Measure the structured noise (hand translation, global rotation and scale, finger-joint rotations) that
    moves the true hands as RGB2UV errs on a validation split: the VAEs' training inputs (--pose-noise)."""
    from uvmodel.train.commands import run_pose_noise

    if not pred.is_file():
        fail(f"PRED: {str(pred)!r} is not a file")
    if not (data / "index.json").is_file():
        fail(f"--data: {str(data)!r} is not a dataset folder (no index.json)")
    try:
        record = run_pose_noise(pred, data, out, seed)
    except ValueError as exc:
        fail(str(exc))
    n, r = record["noise"], record["report"]

    def errors(e: dict) -> str:
        return " / ".join(f"{e[k]:.2f}" for k in ("mpjpe_cm", "rr_mpjpe_cm", "pa_mpjpe_cm"))

    err.print(f"pose noise: articulation {n['articulation_rad']:.4f} rad, global {n['global_rad']:.4f} rad, "
              f"log-scale {n['log_scale']:.4f}, centroid {', '.join(f'{1000 * t:.1f}' for t in n['translation_m'])} mm "
              f"(x, y, z); MPJPE / root-rel. / PA cm: prediction {errors(r['prediction'])}, noised truth "
              f"{errors(r['noised_truth'])}; {out}", highlight=False)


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
            fail(f"{name}: {str(folder)!r} is not a dataset folder (no index.json)")
    if hand_model is not None and hand_model not in KNOWN_HAND_MODELS:
        fail(f"--hand-model: expected one of {', '.join(KNOWN_HAND_MODELS)}, got {hand_model!r}")
    if mano_dir is not None and not mano_dir.is_dir():
        fail(f"--mano-dir: {str(mano_dir)!r} is not a folder")
    _check_run_files(out, resume, backbone_weights=backbone_weights)
    try:
        summary = run_train_manocnn(data, val, out, preset, hand_model=hand_model, mano_dir=mano_dir, epochs=epochs,
                                    batch_size=batch_size, lr=lr, device=device, seed=seed, workers=workers, root=root,
                                    backbone_weights=backbone_weights, log=lambda m: err.print(m, highlight=False))
    except (CheckpointError, ValueError) as exc:
        fail(str(exc))
    err.print(f"trained {summary.epochs_run} epochs ({summary.steps_run} steps, {summary.seconds:.0f} s); "
               f"best validation score {summary.best_score:.3f}; {out}/best.pt", highlight=False)
