"""The `uvmodel` commands from checkpoints to predictions and the table: refine, sweep, fit, predict, benchmark
(registered by ``uvmodel.cli``)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from uvmodel.cli_common import err, fail
from uvmodel.infer.records import SD_PROTOCOL, SD_PROTOCOLS, SD_REPLICATES  # light: json and math only

SdReplicatesOpt = typer.Option(SD_REPLICATES, "--sd-replicates", min=0, help="graspeval's --sd-replicates in every "
                               "evaluation: SD as the mean of K + 1 runs per sample, its simulation noise in the "
                               "intervals and gates (0: the protocol's single run).")

SdProtocolOpt = typer.Option(SD_PROTOCOL, "--sd-protocol", help="graspeval's --protocol in every evaluation: "
                              f"{', '.join(SD_PROTOCOLS)} (default {SD_PROTOCOL}, the published protocol: graspeval's "
                              "default obman ranks methods that differ in penetration differently).")


def _check_sd_protocol(value: str) -> None:
    if value not in SD_PROTOCOLS:
        fail(f"--sd-protocol: expected one of {', '.join(SD_PROTOCOLS)}, got {value!r}")


__all__ = ["benchmark", "fit", "predict", "refine", "sweep"]

# Each command imports what it needs when it runs (numpy, torch, graspeval, the uvmodel modules): `uvmodel --help`
# and a plain `pip install uvgrasp` without torch must stay light.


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
    w_attract: float = typer.Option(0.0, "--w-attract", min=0.0, help="Ours: weight of L_attract, the mean distance "
                                    "of the contact region's vertices outside the object (within --attract-reach) "
                                    "to its surface, pulling the contact onto the object (0: the paper's objective)."),
    attract_reach: float = typer.Option(0.02, "--attract-reach", help="Region vertices farther than this from the "
                                        "object (metres) are not pulled."),
    stop: str = typer.Option("tol", "--stop", help="tol (the paper's: loss change < --tol) or clear (ours: also stop a "
                             "sample once none of its region's vertices is inside the object; with --w-attract, once "
                             "its L_attract <= --touch as well)."),
    touch: float = typer.Option(0.002, "--touch", help="--stop clear with --w-attract: the L_attract (metres) at "
                                "which a clear sample counts as touching."),
    seed: int = typer.Option(0, "--seed"),
    batch_size: int = typer.Option(32, "--batch-size", min=1), device: str = typer.Option("cpu", "--device"),
) -> None:
    """Refine hands in GraspVAE's latent space against the known object (Hand Only: decode without optimising)."""
    from graspeval.io.schema import SchemaError
    from uvmodel.infer.refine import RefineConfig, run_refine
    from uvmodel.checkpoint import CheckpointError

    if not (data / "index.json").is_file():
        fail(f"--data: {str(data)!r} is not a dataset folder (no index.json)")
    if not maps.is_file():
        fail(f"--maps: {str(maps)!r} is not a file (`uvmodel predict --save-maps` writes one)")
    try:
        config = RefineConfig(lr=lr, tol=tol, max_steps=max_steps, w_kl=w_kl, w_pene=w_pene, optimizer=optimizer,
                              region=region, proximity_m=proximity, w_attract=w_attract,
                              attract_reach_m=attract_reach, stop=stop, touch_m=touch, seed=seed)
        path = run_refine(vae, maps, data, out, config, batch_size, device, err)
    except (CheckpointError, SchemaError, ValueError) as exc:
        fail(str(exc))
    err.print(f"wrote {path}, {path.parent / 'refine.json'}, {path.parent / 'trajectories.csv'}", highlight=False)


def sweep(
    vae: Path = typer.Option(..., "--vae", help="GraspVAE checkpoint."),
    maps: Path = typer.Option(..., "--maps", help="RGB2UV's maps of --data (`uvmodel predict --save-maps`)."),
    data: Path = typer.Option(..., "--data", help="Dataset folder the maps were predicted on."),
    gt: Path = typer.Option(..., "--gt", help="Ground truth (schema v1) the settings are scored against."),
    out: Path = typer.Option(..., "--out", help="Sweep folder (resumable): settings/, compare/, summary.md."),
    grid: list[str] = typer.Option(..., "--grid", help="NAME=V1,V2,... (a refine option: lr, tol, max_steps, "
                                   "w_kl, w_pene, optimizer, region, proximity_m, w_attract, attract_reach_m, stop, "
                                   "touch_m, seed). Repeatable: the product."),
    baseline: Optional[str] = typer.Option(None, "--baseline", help="The setting the others are compared with, "
                                           "e.g. \"lr=1e-6,max_steps=1000\" (default: the paper's)."),
    fail_on: Optional[list[str]] = typer.Option(None, "--fail-on", help="As `graspeval compare`: METRIC:+X or "
                                                "METRIC:+X%; exit 1 when a setting is worse by more. Repeatable."),
    region: str = typer.Option("contact", "--region", help="The region of settings that do not sweep it."),
    max_steps: int = typer.Option(1000, "--max-steps", min=0, help="max_steps of settings that do not sweep it."),
    workers: int = typer.Option(1, "--workers", min=1, help="graspeval evaluate's worker processes."),
    no_sim: bool = typer.Option(False, "--no-sim", help="Skip the simulation (SD) in the evaluations."),
    sd_replicates: int = SdReplicatesOpt,
    sd_protocol: str = SdProtocolOpt,
    batch_size: int = typer.Option(32, "--batch-size", min=1), device: str = typer.Option("cpu", "--device"),
    n_boot: int = typer.Option(1000, "--n-boot", min=1, help="Bootstrap resamples of the comparison."),
    select: bool = typer.Option(False, "--select", help="Also choose a setting by the selection rule (lowest PD "
                                "among those whose MPJPE and SD are not worse than the z_0 decode beyond their "
                                "intervals; uvmodel.infer.selection.RULE_TEXT) and write OUT/selection.json for "
                                "`uvmodel benchmark --selection`. Run it on a validation split, never the test split."),
) -> None:
    """Compare latent-optimisation settings: refine per setting, `graspeval evaluate` each, `graspeval compare`."""
    from graspeval.io.schema import SchemaError
    from graspeval.report.compare import GateError, RunMismatchError
    from graspeval.runner.store import StoreMismatchError
    from uvmodel.infer.refine import RefineConfig
    from uvmodel.infer.sweep import SweepError, gate_text, parse_grid, parse_setting, run_sweep
    from uvmodel.checkpoint import CheckpointError

    if not (data / "index.json").is_file():
        fail(f"--data: {str(data)!r} is not a dataset folder (no index.json)")
    _check_sd_protocol(sd_protocol)
    for name, path in (("--vae", vae), ("--maps", maps), ("--gt", gt)):
        if not path.is_file():
            fail(f"{name}: {str(path)!r} is not a file")
    try:
        axes = parse_grid(grid)
        base = parse_setting(baseline, axes) if baseline else None
        result = run_sweep(vae, maps, data, gt, out, axes, baseline=base, gates=fail_on or (),
                           base=RefineConfig(region=region, max_steps=max_steps), workers=workers,
                           simulate=not no_sim, sd_replicates=sd_replicates, batch_size=batch_size, device=device,
                           n_boot=n_boot, select=select, sd_protocol=sd_protocol,
                           log=lambda m: err.print(m, highlight=False, markup=False))
    except (SweepError, GateError, RunMismatchError, StoreMismatchError, CheckpointError, SchemaError,
            ValueError) as exc:
        fail(str(exc))
    err.print(f"wrote {out / 'summary.md'}, {out / 'compare' / 'compare.html'}", highlight=False)
    for g in result["gates"]:
        err.print(gate_text(g), highlight=False, markup=False)
    for label, problem in result["invalid"].items():
        err.print(f"setting {label}: invalid output, not evaluated ({problem})", highlight=False, markup=False)
    if any(g["failed"] for g in result["gates"]):
        raise typer.Exit(1)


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
        fail(f"--pred: {str(pred)!r} is not a file (`uvmodel predict` writes one)")
    if out.suffix != ".npz":
        fail(f"--out: expected a file ending in .npz, got {str(out)!r}")
    if data is not None and not (data / "index.json").is_file():
        fail(f"--data: {str(data)!r} is not a dataset folder (no index.json)")
    if hand_model is not None and hand_model not in KNOWN_HAND_MODELS:
        fail(f"--hand-model: expected one of {', '.join(KNOWN_HAND_MODELS)}, got {hand_model!r}")
    if mano_dir is not None and not mano_dir.is_dir():
        fail(f"--mano-dir: {str(mano_dir)!r} is not a folder")
    try:
        config = FitConfig(adam_steps=adam_steps, lbfgs_steps=steps, restarts=restarts, seed=seed, w_prior=w_prior,
                           w_limits=w_limits)
        path = run_fit(pred, out, config, data, batch_size, mano_dir, hand_model, err)
    except (SchemaError, ValueError) as exc:
        fail(str(exc))
    err.print(f"wrote {path}, {path.parent / 'fit.json'}, {path.with_name(path.stem + '_params.npz')}",
               highlight=False)


def predict(
    checkpoint: Path = typer.Option(..., "--checkpoint", help="RGB2UV or MANO CNN checkpoint (best.pt, last.pt or assets/models/*.pt)."),
    data: Path = typer.Option(..., "--data", help="Dataset folder (e.g. assets/demo)."),
    out: Path = typer.Option(..., "--out", help="Schema v1 prediction file to write (pred.json is written beside it)."),
    save_maps: Optional[Path] = typer.Option(None, "--save-maps", help="Also keep P_hat, M_con and the texture map (npz)."),
    maps_resolution: Optional[int] = typer.Option(None, "--maps-resolution", min=8, help="Keep the maps at this R "
                                                  "(e.g. a VAE's 32) instead of the network's: carried through the mesh "
                                                  "batch by batch, so a large split's maps fit in memory."),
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
        fail(f"--data: {str(data)!r} is not a dataset folder (no index.json)")
    if out.suffix != ".npz":
        fail(f"--out: expected a file ending in .npz, got {str(out)!r}")
    if mano_dir is not None and not mano_dir.is_dir():
        fail(f"--mano-dir: {str(mano_dir)!r} is not a folder")
    try:
        path = run_predict(checkpoint, data, out, save_maps, root, device, batch_size, err, mano_dir, maps_resolution)
    except (CheckpointError, SchemaError, ValueError) as exc:
        fail(str(exc))
    err.print(f"wrote {path}" + (f" and {save_maps}" if save_maps else ""), highlight=False)


def benchmark(
    data: Path = typer.Option(..., "--data", help="Test split: a `uvmodel synth` folder with gt.npz (e.g. assets/demo)."),
    models: Optional[Path] = typer.Option(None, "--models", help="Folder of the checkpoints: rgb2uv, manocnn, "
                                          "graspvae, handonly as <kind>_<preset>.pt (e.g. assets/models)."),
    out: Path = typer.Option(..., "--out", help="Benchmark folder (resumable): table.md, table.json, table.csv, "
                             "table.png; rows/, evals/, compare/."),
    extra: Optional[list[str]] = typer.Option(None, "--extra", help="NAME=FILE: a reference row (schema v1 "
                                              "predictions on the same samples). Repeatable."),
    refine: Optional[str] = typer.Option(None, "--refine", help="Hand+Object's `uvmodel refine` options, NAME=V,... "
                                         "(default: the --selection record's, else "
                                         "uvmodel.infer.benchmark.TABLE_REFINE, which no record backs)."),
    fit: Optional[str] = typer.Option(None, "--fit", help="MANO Fit's options, NAME=V,... (adam_steps, lbfgs_steps, "
                                      "w_prior, ...; default: the --selection record's, else `uvmodel fit`'s)."),
    selection: Optional[list[Path]] = typer.Option(None, "--selection", help="A selection record (`uvmodel sweep "
                                                   "--select` writes OUT/selection.json): the settings it names are "
                                                   "used and table.json records the split that chose each; refused "
                                                   "when that split is (part of) --data. Repeatable."),
    n: Optional[int] = typer.Option(None, "--n", min=2, help="Only the first N samples of --data."),
    jobs: int = typer.Option(2, "--jobs", min=1, help="Steps run at once (processes)."),
    workers: int = typer.Option(2, "--workers", min=1, help="graspeval evaluate's processes (with --jobs 1)."),
    no_sim: bool = typer.Option(False, "--no-sim", help="Skip the simulation (no SD columns)."),
    sd_replicates: int = SdReplicatesOpt,
    sd_protocol: str = SdProtocolOpt,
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
    from uvmodel.infer.benchmark import BenchmarkConfig, BenchmarkError, run_benchmark
    from uvmodel.checkpoint import CheckpointError

    if models is not None and not models.is_dir():
        fail(f"--models: {str(models)!r} is not a folder")
    _check_sd_protocol(sd_protocol)
    if not train and (train_data or val_data or epochs):
        fail("--train-data, --val-data, --epochs: only with --train")
    pairs = {}
    for item in extra or []:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            fail(f"--extra {item!r}: expected NAME=FILE, e.g. noisy=assets/demo/pred_medium.npz")
        if name in pairs:
            fail(f"--extra {item!r}: row {name!r} is given twice")
        pairs[name] = Path(path)
    try:
        config = BenchmarkConfig(refine=refine, fit=fit, selection=tuple(str(p) for p in selection or ()), n=n, jobs=jobs,
                                 workers=workers, simulate=not no_sim, sd_replicates=sd_replicates,
                                 sd_protocol=sd_protocol, n_boot=n_boot, seed=seed,
                                 batch_size=batch_size, preset=preset, train=train,
                                 train_data=None if train_data is None else str(train_data),
                                 val_data=None if val_data is None else str(val_data), epochs=epochs)
        run_benchmark(data, models, out, config, extra=pairs, log=lambda m: err.print(m, highlight=False,
                                                                                      markup=False))
    except (BenchmarkError, CheckpointError, SchemaError, RunMismatchError, StoreMismatchError, ValueError) as exc:
        fail(str(exc))
    err.print(f"wrote {out / 'table.md'} (and table.json, table.csv, table.png); reports: "
               f"{out / 'evals'}/<row>/report.html, {out / 'compare' / 'compare.html'}", highlight=False)
