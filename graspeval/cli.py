"""The `graspeval` command line: object library listing, prediction-file validation and evaluation."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.table import Table

__all__ = ["app", "main"]

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="Physics-checked evaluation of 3D hand-object reconstructions.")
console = Console(soft_wrap=True)
err_console = Console(stderr=True, soft_wrap=True)

EXIT_USER_ERROR = 2

ObjectsOpt = typer.Option(None, "--objects", help="Folder of extra or overriding objects: <id>.{obj,ply,stl} or a YCB tree.",
                          exists=True, file_okay=False)
ManoOpt = typer.Option(None, "--mano-dir", help="Folder with MANO_RIGHT.pkl / MANO_LEFT.pkl (or set UVGRASP_MANO_DIR).")


def _fail(lines: list[str] | str) -> None:
    """Print a user's mistake without a traceback and exit with status 2."""
    for line in [lines] if isinstance(lines, str) else lines:
        err_console.print(f"[red]error:[/red] {line}", highlight=False, markup=True, soft_wrap=True)
    raise typer.Exit(EXIT_USER_ERROR)


def _print_version(value: bool) -> None:
    if value:
        from graspeval import __version__

        typer.echo(f"graspeval {__version__}")
        raise typer.Exit()


@app.callback()
def _root(version: bool = typer.Option(False, "--version", callback=_print_version, is_eager=True,
                                       help="Print the version and exit.")) -> None:
    """Physics-checked evaluation of 3D hand-object reconstructions."""


@app.command("objects")
def objects_cmd(objects: Optional[Path] = ObjectsOpt,
                as_json: bool = typer.Option(False, "--json", help="Print JSON instead of a table.")) -> None:
    """List the object library: id, proxy, size, watertightness, volume, convex parts (--json: all metadata)."""
    from graspeval.assets.objects import ObjectLibrary

    try:
        rows = ObjectLibrary(objects).summary_rows()
    except (ValueError, KeyError, OSError) as err:
        _fail(str(err.args[0]) if err.args else str(err))
    if as_json:
        typer.echo(json.dumps(rows, indent=2))
        return
    table = Table(title=f"{len(rows)} objects",
                  caption="hulls: convex parts of the cached coacd decomposition (- = not decomposed yet)")
    table.add_column("id", no_wrap=True, min_width=max(len(r["id"]) for r in rows))
    for col in ("proxy", "verts", "faces", "watertight", "cm^3", "hulls"):
        table.add_column(col, justify="right")
    for r in rows:
        vol = "-" if r["volume_cm3"] is None else f"{r['volume_cm3']:.1f}"
        parts = "-" if r["convex_parts"] is None else str(r["convex_parts"])
        table.add_row(r["id"], "yes" if r["proxy"] else "no", str(r["vertices"]), str(r["faces"]),
                      "yes" if r["watertight"] else "no", vol, parts)
    console.print(table)


@app.command("validate")
def validate_cmd(path: Path = typer.Argument(..., help="Prediction or ground-truth file (schema v1 .npz)."),
                 objects: Optional[Path] = ObjectsOpt, mano_dir: Optional[Path] = ManoOpt) -> None:
    """Check a prediction or ground-truth file against schema v1; exit 2 listing every problem."""
    from graspeval.io import read_hand_set, SchemaError
    from graspeval.io.library import library_validators

    try:
        hand_model_verts, is_known_object = library_validators(objects, mano_dir)
    except (ValueError, OSError) as err:
        _fail(str(err))
    try:
        hs = read_hand_set(path, hand_model_verts=hand_model_verts, is_known_object=is_known_object)
    except SchemaError as err:
        _fail([str(p) for p in err.problems])
    extra = [k for k, v in (("hand_joints", hs.hand_joints), ("contact", hs.contact)) if v is not None]
    verts = "no vertices" if hs.hand_verts is None else f"{hs.hand_verts.shape[1]} vertices"
    objects = "no object" if hs.object_id is None else f"{len(set(hs.object_id.tolist()))} objects"
    kind = "" if hs.kind == "full" else f" ({hs.kind})"
    console.print(f"{path}: valid{kind}, {len(hs)} samples, hand_model {hs.hand_model!r}, {verts}, {objects}"
                  + (f", with {', '.join(extra)}" if extra else ""), highlight=False)


# The options `evaluate` and `sd` share (graspeval.runner.evaluation.RunConfig): one meaning in both.
WorkersOpt = typer.Option("auto", "--workers", help="Worker processes: a number, or auto (one per core). The numbers do not depend on it.")
SchedulerOpt = typer.Option(None, "--scheduler", help="Dask scheduler address, e.g. tcp://host:8786 (instead of local processes).")
SkipInvalidOpt = typer.Option(False, "--skip-invalid", help="Evaluate the valid samples; list the others in metrics.json.")
EnginesOpt = typer.Option("pybullet,mujoco", "--engines", help="pybullet (SD) and/or mujoco (the convex-hand cross-check, about a quarter of the time); pybullet alone skips the cross-check.")
ProtocolOpt = typer.Option("obman", "--protocol", help="SD protocol: obman (cached coacd parts) | obman-vhacd (pybullet V-HACD, reference parameters) | obman-exact (obman_train step for step, V-HACD per sample: slow).")
HandGeometryOpt = typer.Option("concave", "--hand-geometry", help="SD hand: concave (protocol) | convex (screening: one hull per hand part).")
FailureValueOpt = typer.Option(None, "--failure-value", help="SD in metres given to a failed sample (GraspTTA: 0.10); failures are still counted.")
StableThresholdOpt = typer.Option(2.0, "--stable-threshold", help="Cross-check: stable when SD < this, cm.")
SdReplicatesOpt = typer.Option(0, "--sd-replicates", "--sd-jitter", min=0, help="K extra SD runs per sample, the whole scene translated by sub-millimetre offsets: sd_cm is the mean of the K + 1 runs, metrics.json gives sd_noise_cm (the simulation's noise of the mean). 0: the protocol's single run. --sd-jitter is an older name for it.")
SeedOpt = typer.Option(0, "--seed", help="Seed of the --sd-replicates offsets.")
NoProgressOpt = typer.Option(False, "--no-progress", help="No progress bar.")
StabilityThresholdOpt = typer.Option(2.0, "--stability-threshold", help="Six-direction test: a direction holds when the object moves less than this, cm (GenDexGrasp: 2).")
StabilityStepsOpt = typer.Option(None, "--stability-steps", help="Six-direction test: steps per direction at the SD time step (default: the SD's 35, so six directions cost six SD runs; GenDexGrasp's 50 x 1/60 s is 200 here).")


def _run_options(workers: str, scheduler: str | None, objects: Path | None, mano_dir: Path | None, skip_invalid: bool,
                 engines: str, protocol: str, hand_geometry: str, failure_value: float | None,
                 stable_threshold: float, sd_replicates: int, seed: int, no_progress: bool, stability: str = "off",
                 stability_threshold: float = 2.0, stability_steps: int | None = None) -> dict:
    """The shared options as RunConfig fields (ValueError naming the option on a bad value)."""
    from graspeval.runner.evaluation import resolve_workers
    from graspeval.sd import parse_engines

    resolve_workers(workers)
    return dict(workers=workers, scheduler=scheduler, objects_dir=objects, mano_dir=mano_dir,
                skip_invalid=skip_invalid, engines=parse_engines(engines), protocol=protocol,
                hand_geometry=hand_geometry, failure_value_m=failure_value, stable_threshold_cm=stable_threshold,
                sd_replicates=sd_replicates, seed=seed, progress=not no_progress, stability=stability,
                stability_threshold_cm=stability_threshold, stability_steps=stability_steps)


@app.command("evaluate")
def evaluate_cmd(pred: Path = typer.Argument(..., help="Prediction file (schema v1 .npz)."),
                 out: Path = typer.Option(..., "--out", help="Run folder: metrics.json, per_sample.csv, results.sqlite (resumable)."),
                 gt: Optional[Path] = typer.Option(None, "--gt", help="Ground truth (schema v1), matched by sample_id; adds accuracy metrics."),
                 objects: Optional[Path] = ObjectsOpt, mano_dir: Optional[Path] = ManoOpt,
                 workers: str = WorkersOpt, scheduler: Optional[str] = SchedulerOpt,
                 skip_invalid: bool = SkipInvalidOpt,
                 no_sim: bool = typer.Option(False, "--no-sim", help="Skip the simulation (SD)."),
                 pd_mode: str = typer.Option("default", "--pd-mode", help="default | grasptta | cpf (published ray test, artefacts included; see README)"),
                 siv_mode: str = typer.Option("solid", "--siv-mode", help="solid | legacy-surface (GraspTTA surface voxels, posed object, open hand)"),
                 siv_exact: bool = typer.Option(False, "--siv-exact", help="Also siv_exact_cm3: exact intersection volume by mesh booleans (watertight objects)."),
                 engines: str = EnginesOpt, sd_protocol: str = ProtocolOpt, hand_geometry: str = HandGeometryOpt,
                 failure_value: Optional[float] = FailureValueOpt, stable_threshold: float = StableThresholdOpt,
                 sd_replicates: int = SdReplicatesOpt, seed: int = SeedOpt, no_progress: bool = NoProgressOpt,
                 preset: str = typer.Option("default", "--preset", help="Metrics the report leads with: default | freihand | ho3d | dexycb."),
                 q1: bool = typer.Option(False, "--q1", help="Also q1 (Ferrari-Canny, friction cones mu 0.5, 8 edges) and q1_graspit (GraspTTA's graspit measure) per sample."),
                 contact_truth: bool = typer.Option(False, "--contact-truth", help="With --gt: contact precision, recall, F1 at 4 mm and 2 mm, and ARCTIC's contact deviation (mm)."),
                 diversity: bool = typer.Option(False, "--diversity", help="HALO's diversity of the predicted grasps: entropy and cluster size (k-means, 20 clusters, seeded by --seed)."),
                 stability: str = typer.Option("off", "--stability", help="off | six: also the six-direction test (gravity along +-x, +-y, +-z of the object frame), stable6 per sample, stable6_rate."),
                 stability_threshold: float = StabilityThresholdOpt, stability_steps: Optional[int] = StabilityStepsOpt) -> None:
    """Score predictions: PD, SIV, contact (and SD); with --gt also MPJPE, MPVPE, F-scores, AUC."""
    from graspeval.evaluate import EvaluateConfig, evaluate
    from graspeval.io import SchemaError
    from graspeval.metrics.penetration import PenetrationConfig
    from graspeval.runner.store import StoreMismatchError

    try:
        shared = _run_options(workers, scheduler, objects, mano_dir, skip_invalid, engines, sd_protocol, hand_geometry,
                              failure_value, stable_threshold, sd_replicates, seed, no_progress, stability,
                              stability_threshold, stability_steps)
        config = EvaluateConfig(penetration=PenetrationConfig(pd_mode=pd_mode, siv_mode=siv_mode),
                                simulate=not no_sim, siv_exact=siv_exact, preset=preset, q1=q1,
                                contact_truth=contact_truth, diversity=diversity, **shared)
        doc = evaluate(pred, out, gt, config)
    except SchemaError as err:
        _fail([str(p) for p in err.problems])
    except (StoreMismatchError, ValueError, FileNotFoundError) as err:
        _fail(str(err))
    console.print(f"{out / 'metrics.json'}: {doc['n_samples']} samples ({len(doc['failed'])} failed, "
                  f"{doc['n_invalid']} invalid skipped)", highlight=False)


@app.command("sd")
def sd_cmd(pred: Path = typer.Argument(..., help="Prediction file (schema v1 .npz)."),
           out: Path = typer.Option(..., "--out", help="Run folder: metrics.json, per_sample.csv, results.sqlite (resumable)."),
           engines: str = EnginesOpt, workers: str = WorkersOpt, scheduler: Optional[str] = SchedulerOpt,
           objects: Optional[Path] = ObjectsOpt, mano_dir: Optional[Path] = ManoOpt,
           protocol: str = ProtocolOpt, hand_geometry: str = HandGeometryOpt,
           failure_value: Optional[float] = FailureValueOpt, stable_threshold: float = StableThresholdOpt,
           skip_invalid: bool = SkipInvalidOpt, sd_replicates: int = SdReplicatesOpt, seed: int = SeedOpt,
           no_progress: bool = NoProgressOpt,
           directions: str = typer.Option("one", "--directions", help="one: SD (gravity along the protocol's axis) | six: also the six-direction test (stable6)."),
           stability_threshold: float = StabilityThresholdOpt, stability_steps: Optional[int] = StabilityStepsOpt) -> None:
    """Simulation Displacement alone: pybullet (obman protocol) and the MuJoCo cross-check; a crash loses only its sample."""
    from graspeval.io import SchemaError
    from graspeval.runner.store import StoreMismatchError
    from graspeval.sd import SDRunConfig, run_sd

    try:
        if directions not in ("one", "six"):
            raise ValueError(f"--directions: expected one or six, got {directions!r}")
        config = SDRunConfig(**_run_options(workers, scheduler, objects, mano_dir, skip_invalid, engines, protocol,
                                            hand_geometry, failure_value, stable_threshold, sd_replicates, seed,
                                            no_progress, "six" if directions == "six" else "off",
                                            stability_threshold, stability_steps))
        doc = run_sd(pred, out, config)
    except SchemaError as err:
        _fail([str(p) for p in err.problems])
    except (StoreMismatchError, ValueError, FileNotFoundError) as err:
        _fail(str(err))
    sd = "-" if doc["sd_cm"] is None else f"{doc['sd_cm']:.2f}"
    six = "" if doc.get("stable6_rate") is None else f", stable6 {doc['stable6_rate']:.3f}"
    console.print(f"{out / 'metrics.json'}: {doc['n_samples']} samples, SD {sd} cm{six}, "
                  f"{doc['n_sim_failed']} simulation failures", highlight=False)


@app.command("report")
def report_cmd(run: Path = typer.Argument(..., help="A run folder written by `graspeval evaluate`.")) -> None:
    """Rebuild report.md and the self-contained report.html of a run from its folder."""
    from graspeval.report.rundir import RunFolderError
    from graspeval.report.run_report import write_report

    try:
        md, html = write_report(run)
    except RunFolderError as err:
        _fail(str(err))
    console.print(f"{md}\n{html}", highlight=False)


@app.command("compare")
def compare_cmd(runs: list[Path] = typer.Argument(..., help="Run folders (from `graspeval evaluate`)."),
                out: Path = typer.Option(..., "--out", help="Folder for compare.md, compare.html, compare.json."),
                baseline: Optional[Path] = typer.Option(None, "--baseline", help="The run the others are compared with (default: the first)."),
                fail_on: Optional[list[str]] = typer.Option(None, "--fail-on", help="METRIC:+X (absolute, report unit) or METRIC:+X% (of the baseline): exit 1 when a run is worse by more. Repeatable."),
                gate: str = typer.Option("interval", "--gate", help="interval: fail only when the whole paired 95 % interval of the worsening (for SD with both runs' simulation noise) lies beyond the limit; mean: when the mean worsening does."),
                allow_mismatch: bool = typer.Option(False, "--allow-mismatch", help="Compare runs on different samples, ground truth or protocols."),
                seed: int = typer.Option(0, "--seed", help="Seed of the bootstrap."),
                n_boot: int = typer.Option(1000, "--n-boot", min=1, help="Bootstrap resamples.")) -> None:
    """Compare runs with a baseline: metric table, paired bootstrap intervals, Pareto plot; optional regression gate."""
    from graspeval.report.compare import (CompareConfig, GateError, RunMismatchError, compare_runs, gate_line,
                                          parse_gate)
    from graspeval.report.compare_report import write_compare
    from graspeval.report.rundir import RunFolderError, load_run

    try:
        gates = tuple(parse_gate(g) for g in fail_on or [])
        paths = [Path(r) for r in runs]
        if baseline is not None and baseline.resolve() not in [p.resolve() for p in paths]:
            paths.insert(0, baseline)
        base = 0 if baseline is None else [p.resolve() for p in paths].index(baseline.resolve())
        loaded = [load_run(p) for p in paths]
        result = compare_runs(loaded, CompareConfig(baseline=base, gates=gates, gate_rule=gate,
                                                    allow_mismatch=allow_mismatch, seed=seed, n_boot=n_boot))
    except (GateError, RunMismatchError, RunFolderError, ValueError) as err:
        _fail(str(err))
    files = write_compare(result, out)
    console.print("\n".join(str(f) for f in files), highlight=False)
    failed = [g for g in result["gates"] if g["failed"]]
    for g in result["gates"]:
        (err_console if g["failed"] else console).print(gate_line(g), highlight=False, markup=False)
    if failed:
        raise typer.Exit(1)


from graspeval.cli_datasets import register as _register_dataset_commands  # noqa: E402

_register_dataset_commands(app, _fail, console)


def main() -> None:
    """Console-script entry point."""
    app()


if __name__ == "__main__":
    main()
