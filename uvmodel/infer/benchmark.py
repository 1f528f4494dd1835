"""`uvmodel benchmark`: the paper's Table 1 on a synthetic test split, from the checkpoints to the table.

Rows (``ROWS``): the dataset's ground truth, MANO CNN, MANO Fit, RGB2UV, Hand Only and Hand+Object, plus any
``--extra NAME=FILE`` reference rows (e.g. the demo split's noisy predictions). Every number comes from
``graspeval evaluate`` (simulation and MuJoCo cross-check included) and every interval from graspeval's
paired bootstrap (``graspeval compare``); this module only schedules the work and lays out the table.

Folder layout (``out``)::

    benchmark.json        inputs (checkpoints, ground truth, with sha256), settings, timings
    data/                 only with --n: the first N samples of --data (index.json, gt.npz)
    train/<kind>/         only with --train: the training runs (and the RGB2UV maps the VAEs train on)
    rows/<row>/pred.npz   each method's schema v1 predictions (with the method's own record beside)
    evals/<row>/          each row's graspeval run folder (metrics.json, per_sample.csv, report.html)
    compare/              graspeval compare of every row against RGB2UV (compare.md, compare.html)
    table.md, table.json, table.csv, table.png

Resumable: a finished step (a row's predictions, an evaluation, a training) is kept, an unfinished one is
redone (an evaluation resumes from its own store); a folder made from other inputs or settings is refused.
Steps run in a pool of ``jobs`` processes, in dependency order (RGB2UV's maps before the refinements and the
fit), so the two CPU cores stay busy.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from uvmodel.infer.records import cast_option, changed_keys, write_json_atomic

__all__ = [
    "BENCHMARK_FORMAT",
    "BenchmarkConfig",
    "BenchmarkError",
    "COLUMNS",
    "PAPER_DEXYCB",
    "ROWS",
    "TABLE_REFINE",
    "find_models",
    "parse_options",
    "pattern_checks",
    "run_benchmark",
]

BENCHMARK_FORMAT = "uvmodel-benchmark/1"
MODEL_KINDS = ("rgb2uv", "manocnn", "graspvae", "handonly")


@dataclass(frozen=True)
class Row:
    key: str
    label: str


ROWS: tuple[Row, ...] = (
    Row("gt", "dataset ground truth"),
    Row("manocnn", "MANO CNN"),
    Row("manofit", "MANO Fit"),
    Row("rgb2uv", "RGB2UV"),
    Row("handonly", "Hand Only"),
    Row("handobject", "Hand+Object"),
)
ROW_LABEL = {r.key: r.label for r in ROWS}

# (metrics.json key, column title, unit, format); the paper's five first, then ours.
COLUMNS: tuple[tuple[str, str, str, str], ...] = (
    ("mpjpe_cm", "MPJPE", "cm", ".2f"),
    ("mpvpe_cm", "MPVPE", "cm", ".2f"),
    ("pd_mm", "PD", "mm", ".2f"),
    ("siv_cm3", "SIV", "cm^3", ".2f"),
    ("sd_cm", "SD", "cm", ".2f"),
    ("contact_iou", "contact IoU", "", ".3f"),
    ("sd_mujoco_cm", "SD MuJoCo", "cm", ".2f"),
)
PAPER_KEYS = ("mpjpe_cm", "mpvpe_cm", "pd_mm", "siv_cm3", "sd_cm")
# ../shared/PAPER.md, Table 1 (DexYCB, selected): MPJPE cm, MPVPE cm, PD mm, SIV cm^3, SD cm.
PAPER_DEXYCB: dict[str, tuple[float, float, float, float, float]] = {
    "gt": (0.0, 0.0, 4.58, 7.16, 1.48),
    "manocnn": (1.39, 1.40, 16.24, 15.38, 4.08),
    "manofit": (1.49, 1.43, 18.56, 17.60, 4.86),
    "rgb2uv": (1.20, 1.19, 7.03, 11.02, 3.28),
    "handonly": (1.09, 1.02, 6.44, 9.32, 2.98),
    "handobject": (1.29, 1.27, 5.05, 7.11, 2.64),
}
PAPER_CONTACT_IOU = 0.72  # RGB2UV's predicted contact masks on DexYCB (PAPER.md)
# The refinement setting of the table: chosen on the validation split by lowest PD (reports/sweep/README.md);
# the paper's own lr 1e-6 changes nothing measurable with these checkpoints.
TABLE_REFINE = "lr=1e-2,max_steps=100,region=proximity,w_kl=1e-4"


class BenchmarkError(ValueError):
    """Inputs, options or a benchmark folder that cannot be used (the message names them)."""


@dataclass(frozen=True)
class BenchmarkConfig:
    """Options of a benchmark run.

    refine: ``uvmodel refine`` options of Hand+Object (``RefineConfig`` fields, "name=value,..."); Hand Only
        decodes z_0 (its VAE has no object to optimise against). fit: ``uvmodel fit`` options (``FitConfig``).
    n: only the first n samples of the data (None: all). jobs: steps run at once (processes).
    workers: graspeval evaluate's processes per evaluation when jobs is 1. simulate: SD and the cross-check.
    n_boot, seed: the bootstrap's. batch_size: of prediction, refinement and fit.
    train: retrain every model from scratch with ``preset`` on ``train_data`` (``val_data``) first;
        ``epochs`` overrides the preset's.
    """

    refine: str = TABLE_REFINE
    fit: str = ""
    n: int | None = None
    jobs: int = 2
    workers: int = 2
    simulate: bool = True
    n_boot: int = 1000
    seed: int = 0
    batch_size: int = 32
    preset: str = "cpu"
    train: bool = False
    train_data: str | None = None
    val_data: str | None = None
    epochs: int | None = None


def parse_options(text: str, cls: type, where: str) -> Any:
    """``"lr=1e-2,max_steps=100"`` -> ``cls(lr=0.01, max_steps=100)`` (int, float, str fields only)."""
    known = {f.name: f for f in fields(cls)}
    defaults = cls()
    values: dict[str, Any] = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        name, sep, value = (s.strip() for s in part.partition("="))
        if not sep:
            raise BenchmarkError(f"{where} {text!r}: expected NAME=VALUE pairs separated by commas")
        if name not in known or not isinstance(getattr(defaults, name), (int, float, str)):
            simple = [n for n in known if isinstance(getattr(defaults, n), (int, float, str))]
            raise BenchmarkError(f"{where} {text!r}: unknown option {name!r}; expected one of {', '.join(simple)}")
        try:
            values[name] = cast_option(type(getattr(defaults, name)), name, value, f"{where} {text!r}")
        except ValueError as exc:
            raise BenchmarkError(str(exc)) from None
    try:
        return replace(defaults, **values)
    except ValueError as exc:
        raise BenchmarkError(f"{where} {text!r}: {exc}") from None


def find_models(folder: Path, preset: str) -> dict[str, Path]:
    """The four checkpoints of ``folder``: <kind>_<preset>.pt, else <kind>.pt, else <kind>/best.pt."""
    found, missing = {}, []
    for kind in MODEL_KINDS:
        for cand in (folder / f"{kind}_{preset}.pt", folder / f"{kind}.pt", folder / kind / "best.pt"):
            if cand.is_file():
                found[kind] = cand
                break
        else:
            missing.append(f"{kind}_{preset}.pt")
    if missing:
        raise BenchmarkError(f"--models: {folder} has no {', '.join(missing)} (expected one checkpoint per model: "
                             f"{', '.join(f'{k}_{preset}.pt' for k in MODEL_KINDS)}; or pass --train)")
    return found


# --------------------------------------------------------------------------------------------- the steps

def _quiet_console():
    from rich.console import Console

    return Console(stderr=True, quiet=True)


def _into(folder: Path, make: Callable[[Path], Any]) -> None:
    """Run ``make(tmp)`` into a fresh temporary folder, then move it to ``folder`` (a finished step is whole)."""
    tmp = folder.with_name(folder.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    make(tmp)
    shutil.rmtree(folder, ignore_errors=True)
    os.replace(tmp, folder)


def _step_predict(checkpoint: str, data: str, folder: str, maps: bool, batch_size: int) -> None:
    from uvmodel.infer.predict import run_predict

    _into(Path(folder), lambda tmp: run_predict(Path(checkpoint), Path(data), tmp / "pred.npz",
                                                tmp / "maps.npz" if maps else None, None, "cpu", batch_size,
                                                _quiet_console()))


def _step_fit(pred: str, data: str, folder: str, fit: str, batch_size: int) -> None:
    from uvmodel.infer.fit import FitConfig, run_fit

    config = parse_options(fit, FitConfig, "--fit")
    _into(Path(folder), lambda tmp: run_fit(Path(pred), tmp / "pred.npz", config, Path(data), batch_size,
                                            console=_quiet_console()))


def _step_refine(vae: str, maps: str, data: str, folder: str, refine: str, batch_size: int) -> None:
    from uvmodel.infer.refine import RefineConfig, run_refine

    config = parse_options(refine, RefineConfig, "--refine")
    _into(Path(folder), lambda tmp: run_refine(Path(vae), Path(maps), Path(data), tmp / "pred.npz", config,
                                               batch_size, "cpu", _quiet_console()))


def _step_evaluate(pred: str, gt: str, folder: str, workers: int, simulate: bool) -> None:
    from graspeval.evaluate import EvaluateConfig, evaluate

    evaluate(pred, folder, gt, EvaluateConfig(workers=workers, simulate=simulate, progress=False))


def _step_train(kind: str, data: str, val: str | None, folder: str, preset: str, epochs: int | None, seed: int,
                maps: str | None = None, val_maps: str | None = None) -> None:
    from uvmodel.train import commands

    out, val_p = Path(folder), None if val is None else Path(val)
    kw = dict(epochs=epochs, seed=seed, progress=False, log=lambda m: None)
    if kind == "rgb2uv":
        commands.run_train_rgb2uv(Path(data), val_p, out, preset, **kw)
    elif kind == "manocnn":
        commands.run_train_manocnn(Path(data), val_p, out, preset, **kw)
    else:
        commands.run_train_vae(kind, Path(data), Path(maps) if maps else None, val_p,
                               Path(val_maps) if val_maps else None, out, preset, **kw)
    (out / "done.json").write_text(json.dumps({"kind": kind, "preset": preset, "epochs": epochs}) + "\n")


def _step_maps(checkpoint: str, data: str, target: str, batch_size: int) -> None:
    """RGB2UV's maps of a training split (for the VAEs): a prediction step, its maps moved to ``target``."""
    folder = Path(target).with_suffix("")
    _step_predict(checkpoint, data, str(folder), True, batch_size)
    os.replace(folder / "maps.npz", target)


STEPS: dict[str, Callable[..., None]] = {"predict": _step_predict, "fit": _step_fit, "refine": _step_refine,
                                         "evaluate": _step_evaluate, "train": _step_train, "maps": _step_maps}


def _run_step(name: str, kind: str, kwargs: dict, threads: int) -> float:
    """In a pool process: limit torch's threads, run the step; returns its seconds. A user's mistake found by a
    step (a ValueError: bad checkpoint, invalid hands) comes back as a BenchmarkError naming the step."""
    t0 = time.perf_counter()
    if kind != "evaluate":
        import torch

        torch.set_num_threads(threads)
    try:
        STEPS[kind](**kwargs)
    except ValueError as exc:
        raise BenchmarkError(f"{name}: {exc}") from None
    return time.perf_counter() - t0


@dataclass(frozen=True)
class Step:
    name: str  # "predict rgb2uv", "evaluate handobject", ...
    kind: str
    kwargs: dict
    deps: tuple[str, ...]
    done: Path  # exists when the step has finished


def _plan(out: Path, data: Path, gt: Path, models: dict[str, Path], extra: Mapping[str, Path],
          config: BenchmarkConfig) -> list[Step]:
    steps: list[Step] = []
    rows = out / "rows"
    bs = config.batch_size
    if config.train:
        tr, val = str(config.train_data), config.val_data
        t = out / "train"
        common = dict(preset=config.preset, epochs=config.epochs, seed=config.seed)
        steps.append(Step("train rgb2uv", "train", dict(kind="rgb2uv", data=tr, val=val, folder=str(t / "rgb2uv"),
                                                         **common), (), t / "rgb2uv" / "done.json"))
        steps.append(Step("train manocnn", "train", dict(kind="manocnn", data=tr, val=val,
                                                          folder=str(t / "manocnn"), **common), (),
                          t / "manocnn" / "done.json"))
        ck = str(t / "rgb2uv" / "best.pt")
        steps.append(Step("maps train", "maps", dict(checkpoint=ck, data=tr, target=str(t / "maps_train.npz"),
                                                     batch_size=bs), ("train rgb2uv",), t / "maps_train.npz"))
        map_deps = ("maps train",)
        if val:
            steps.append(Step("maps val", "maps", dict(checkpoint=ck, data=val, target=str(t / "maps_val.npz"),
                                                       batch_size=bs), ("train rgb2uv",), t / "maps_val.npz"))
            map_deps += ("maps val",)
        for kind in ("graspvae", "handonly"):
            steps.append(Step(f"train {kind}", "train", dict(
                kind=kind, data=tr, val=val, folder=str(t / kind), maps=str(t / "maps_train.npz"),
                val_maps=str(t / "maps_val.npz") if val else None, **common), map_deps, t / kind / "done.json"))
        model_deps = {k: (f"train {k}",) for k in MODEL_KINDS}
    else:
        model_deps = {k: () for k in MODEL_KINDS}
    steps.append(Step("predict rgb2uv", "predict", dict(checkpoint=str(models["rgb2uv"]), data=str(data),
                                                         folder=str(rows / "rgb2uv"), maps=True, batch_size=bs),
                      model_deps["rgb2uv"], rows / "rgb2uv" / "pred.npz"))
    steps.append(Step("predict manocnn", "predict", dict(checkpoint=str(models["manocnn"]), data=str(data),
                                                          folder=str(rows / "manocnn"), maps=False, batch_size=bs),
                      model_deps["manocnn"], rows / "manocnn" / "pred.npz"))
    steps.append(Step("fit manofit", "fit", dict(pred=str(rows / "rgb2uv" / "pred.npz"), data=str(data),
                                                 folder=str(rows / "manofit"), fit=config.fit, batch_size=bs),
                      ("predict rgb2uv",), rows / "manofit" / "pred.npz"))
    for row, kind, setting in (("handobject", "graspvae", config.refine), ("handonly", "handonly", "")):
        steps.append(Step(f"refine {row}", "refine", dict(
            vae=str(models[kind]), maps=str(rows / "rgb2uv" / "maps.npz"), data=str(data), folder=str(rows / row),
            refine=setting, batch_size=bs), ("predict rgb2uv",) + model_deps[kind], rows / row / "pred.npz"))
    preds = {"gt": (gt, ())}
    for row in ("manocnn", "manofit", "rgb2uv", "handonly", "handobject"):
        maker = next(s.name for s in steps if s.done == rows / row / "pred.npz")
        preds[row] = (rows / row / "pred.npz", (maker,))
    for name, path in extra.items():
        preds[name] = (path, ())
    workers = config.workers if config.jobs == 1 else 1
    for row, (pred, deps) in preds.items():
        steps.append(Step(f"evaluate {row}", "evaluate", dict(pred=str(pred), gt=str(gt), folder=str(out / "evals" / row),
                                                               workers=workers, simulate=config.simulate),
                          deps, out / "evals" / row / "metrics.json"))
    return steps


def _schedule(steps: list[Step], jobs: int, log: Callable[[str], None]) -> dict[str, float]:
    """Run the unfinished steps, ``jobs`` at a time, each when its dependencies are done; returns seconds per step."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    threads = max(1, (os.cpu_count() or 1) // max(1, jobs))
    pending = {s.name: s for s in steps if not s.done.exists()}
    finished = {s.name for s in steps if s.done.exists()}
    for s in steps:
        if s.name in finished:
            log(f"{s.name}: done before, kept")
    seconds: dict[str, float] = {}
    if not pending:
        return seconds
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")  # torch and pybullet in fresh processes, never forked
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  transient=False) as bar, ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
        job = bar.add_task("benchmark", total=len(pending))
        running: dict[Any, Step] = {}
        while pending or running:
            ready = [s for s in pending.values() if all(d in finished for d in s.deps)]
            for s in ready[:max(0, jobs - len(running))]:
                del pending[s.name]
                running[pool.submit(_run_step, s.name, s.kind, s.kwargs, threads)] = s
                bar.console.log(f"{s.name}: started")
            if not running:
                missing = sorted({d for s in pending.values() for d in s.deps if d not in finished})
                raise BenchmarkError(f"steps wait for steps that never run: {', '.join(missing)}")
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for fut in done:
                s = running.pop(fut)
                seconds[s.name] = fut.result()  # a failed step raises here; finished steps are kept
                finished.add(s.name)
                bar.console.log(f"{s.name}: done in {seconds[s.name]:.0f} s")
                bar.update(job, advance=1)
    return seconds


# --------------------------------------------------------------------------------------------- the run

def _subset(data: Path, gt: Path, out: Path, n: int) -> tuple[Path, Path]:
    """out/data: the first n samples of data (index.json naming the original files) and of gt.npz."""
    index = json.loads((data / "index.json").read_text())
    records = index["samples"][:n]
    if len(records) < n:
        raise BenchmarkError(f"--n {n}: {data} has only {len(index['samples'])} samples")
    folder = out / "data"
    folder.mkdir(parents=True, exist_ok=True)
    recs = [{k: (str((data / v).resolve()) if k in ("image", "mask", "labels") else v) for k, v in r.items()}
            for r in records]
    sub = {**{k: v for k, v in index.items() if k != "samples"}, "n": n, "subset_of": str(data.resolve()),
           "samples": recs}
    (folder / "index.json").write_text(json.dumps(sub, indent=1) + "\n")
    _subset_file(gt, [r["id"] for r in records], folder / "gt.npz", f"{data}/index.json")
    return folder, folder / "gt.npz"


def _subset_file(src: Path, ids: Sequence[str], dst: Path, where: str) -> Path:
    """dst: the samples ``ids`` of the schema v1 file src, in that order."""
    import numpy as np

    from graspeval.io.schema import read_hand_set, write_hand_set

    hs = read_hand_set(src)
    pos = hs.index_of()
    absent = [i for i in ids if i not in pos]
    if absent:
        raise BenchmarkError(f"{src}: no hands for samples {', '.join(absent[:5])} of {where}")
    sel = np.array([pos[i] for i in ids])
    pick = lambda a: None if a is None else a[sel]  # noqa: E731
    return write_hand_set(dst, sample_id=list(ids), hand_verts=pick(hs.hand_verts), hand_model=hs.hand_model,
                          object_id=pick(hs.object_id), object_pose=pick(hs.object_pose),
                          hand_joints=pick(hs.hand_joints), hand_faces=hs.hand_faces, contact=pick(hs.contact))


def _record(data: Path, gt: Path, models: dict[str, Path] | None, extra: Mapping[str, Path],
            config: BenchmarkConfig) -> dict[str, Any]:
    from graspeval.files import sha256_file

    doc = {"format": BENCHMARK_FORMAT, "data": str(data.resolve()), "gt_sha256": sha256_file(gt),
           "extra": {k: sha256_file(v) for k, v in extra.items()},
           "settings": {k: v for k, v in asdict(config).items() if k not in ("jobs", "workers")}}
    if models is not None:
        doc["models"] = {k: sha256_file(p) for k, p in models.items()}
    return doc


def run_benchmark(data: Path, models_dir: Path | None, out: Path, config: BenchmarkConfig = BenchmarkConfig(), *,
                  extra: Mapping[str, Path] | None = None, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Predict, refine, fit, evaluate and compare every row, then write the table; returns table.json's document.

    ``data``: a ``uvmodel synth`` folder with its gt.npz (e.g. assets/demo). ``models_dir``: the checkpoints
    (``find_models``); unused with ``config.train``. ``extra``: reference rows, name -> schema v1 file.
    """
    from uvmodel.infer.fit import FitConfig
    from uvmodel.infer.refine import RefineConfig

    data, out, extra = Path(data), Path(out), {k: Path(v) for k, v in (extra or {}).items()}
    gt = data / "gt.npz"
    if not (data / "index.json").is_file() or not gt.is_file():
        raise BenchmarkError(f"--data: {data} is not a test split (expected index.json and gt.npz, as "
                             "`uvmodel synth` writes them)")
    parse_options(config.refine, RefineConfig, "--refine")  # a malformed option fails before any work
    parse_options(config.fit, FitConfig, "--fit")
    clash = [k for k in extra if k in ROW_LABEL or not k.replace("_", "").replace("-", "").isalnum()]
    if clash:
        raise BenchmarkError(f"--extra: row names must be new (not {', '.join(ROW_LABEL)}) and plain "
                             f"(letters, digits, - and _), got {', '.join(clash)}")
    for name, path in extra.items():
        if not path.is_file():
            raise BenchmarkError(f"--extra {name}={path}: not a file")
    if config.train:
        if not config.train_data or not (Path(config.train_data) / "index.json").is_file():
            raise BenchmarkError(f"--train: --train-data must be a `uvmodel synth` folder, got {config.train_data!r}")
        if config.val_data and not (Path(config.val_data) / "index.json").is_file():
            raise BenchmarkError(f"--val-data: {config.val_data!r} is not a dataset folder (no index.json)")
        t = out / "train"
        models = {k: t / k / "best.pt" for k in MODEL_KINDS}
        record_models = None
    else:
        if models_dir is None:
            raise BenchmarkError("--models: expected the checkpoints' folder (or --train)")
        models = find_models(Path(models_dir), config.preset)
        record_models = models
    if config.n is not None and config.n < 2:
        raise BenchmarkError(f"--n: expected at least 2 samples (the intervals need pairs), got {config.n}")

    out.mkdir(parents=True, exist_ok=True)
    record = _record(data, gt, record_models, extra, config)
    path = out / "benchmark.json"
    diff = changed_keys(path, record)
    if diff:
        raise BenchmarkError(f"--out: {out} holds a benchmark of other inputs or settings ({', '.join(diff)} "
                             "differ); use another folder")
    timings = json.loads(path.read_text()).get("seconds", {}) if path.is_file() else {}
    write_json_atomic(path, {**record, "seconds": timings})
    run_data, run_gt = (data, gt) if config.n is None else _subset(data, gt, out, config.n)
    if config.n is not None:  # the reference rows on the same samples
        ids = [r["id"] for r in json.loads((run_data / "index.json").read_text())["samples"]]
        extra = {k: _subset_file(v, ids, run_data / f"extra_{k}.npz", f"--n {config.n}") for k, v in extra.items()}
    steps = _plan(out, run_data, run_gt, models, extra, config)
    t0 = time.perf_counter()
    seconds = _schedule(steps, config.jobs, log)
    timings.update({k: round(v, 1) for k, v in seconds.items()})
    if seconds:
        timings["wall (last run)"] = round(time.perf_counter() - t0, 1)
    write_json_atomic(path, {**record, "seconds": timings})
    names = [r.key for r in ROWS] + list(extra)
    doc = build_table(out, names, config, models, data)
    write_table(out, doc)  # no timings in the table: the same inputs give the same files (benchmark.json has them)
    return {**doc, "seconds": timings}


# --------------------------------------------------------------------------------------------- the table

def _mean_ci(values: Mapping[str, float], n_boot: int, seed: int) -> dict[str, Any] | None:
    import numpy as np

    from graspeval.report.bootstrap import paired_bootstrap_ci

    if not values:
        return None
    v = np.array(list(values.values()), dtype=np.float64)
    return paired_bootstrap_ci(v, n_boot, seed).to_json()


def build_table(out: Path, names: Sequence[str], config: BenchmarkConfig, models: Mapping[str, Path],
                config_data: Path) -> dict[str, Any]:
    """Load every row's evaluation, run graspeval compare (baseline RGB2UV), collect values and intervals."""
    from graspeval.physics.mujoco_config import MUJOCO_CALIBRATION
    from graspeval.report.compare import CompareConfig, compare_runs
    from graspeval.report.compare_report import write_compare
    from graspeval.report.rundir import METRIC_BY_KEY, load_run

    runs = {name: load_run(out / "evals" / name) for name in names}
    order = ["rgb2uv"] + [n for n in names if n != "rgb2uv"]
    result = compare_runs([runs[n] for n in order], CompareConfig(
        baseline=0, names=tuple(order), n_boot=config.n_boot, seed=config.seed))
    write_compare(result, out / "compare")
    rows = []
    for name in names:
        run = runs[name]
        cells = {}
        for key, *_ in COLUMNS:
            spec = METRIC_BY_KEY[key]
            cells[key] = {"value": run.metrics.get(key), "ci": _mean_ci(run.values(spec.sample_key), config.n_boot,
                                                                          config.seed)}
        cells["sd_engine_agreement"] = {"value": run.metrics.get("sd_engine_agreement"), "ci": None}
        rows.append({"row": name, "label": ROW_LABEL.get(name, name), "reference": name not in ROW_LABEL,
                     "n_samples": run.metrics.get("n_samples"), "n_failed": len(run.metrics.get("failed", [])),
                     "cells": cells, "paper_dexycb": (dict(zip(PAPER_KEYS, PAPER_DEXYCB[name]))
                                                      if name in PAPER_DEXYCB else None)})
    pairs = {}
    for a, b in PATTERN_PAIRS:
        if a in runs and b in runs:
            pairs[f"{a}-{b}"] = _paired(runs[a], runs[b], config)
    cal = MUJOCO_CALIBRATION
    return {
        "format": BENCHMARK_FORMAT, "n_samples": runs["gt"].metrics.get("n_samples"),
        "data": _shown_path(out, Path(config_data)), "subset": "" if config.n is None else f", first {config.n} samples",
        "models": {k: _shown_path(out, p) for k, p in models.items()},
        "refine": config.refine, "fit": config.fit or "FitConfig defaults",
        "simulated": all(r.simulated for r in runs.values()),
        "protocol": runs["rgb2uv"].metrics.get("protocol", {}).get("simulation"),
        "mujoco_calibration": {"n_heldout": cal.n_heldout, "engine_agreement": cal.engine_agreement,
                               "protocol_agreement": cal.protocol_agreement, "where": cal.where},
        "bootstrap": {"n_boot": config.n_boot, "seed": config.seed, "level": 0.95,
                      "method": "graspeval.report.bootstrap.paired_bootstrap_ci: row values for a row's interval, "
                                "per-sample differences (paired by sample_id) for a difference"},
        "rows": rows, "paired": pairs, "compare_baseline": "rgb2uv",
    }


def _shown_path(out: Path, path: Path) -> str:
    """A path as the table shows it: relative to the working directory when under it (no machine paths)."""
    p = Path(path).resolve()
    try:
        return str(p.relative_to(Path.cwd().resolve()))
    except ValueError:
        return p.name


# (row, minus row) pairs whose paired differences the pattern checks use: b - a.
PATTERN_PAIRS: tuple[tuple[str, str], ...] = (
    ("rgb2uv", "handonly"), ("rgb2uv", "handobject"), ("handonly", "handobject"),
    ("manocnn", "rgb2uv"), ("manofit", "rgb2uv"), ("manocnn", "handonly"), ("manofit", "handonly"),
)


def _paired(a, b, config: BenchmarkConfig) -> dict[str, Any]:
    """graspeval compare's paired intervals of b - a on the table's metrics, with the relative change of the means."""
    import numpy as np

    from graspeval.report.compare import CompareConfig, paired_differences
    from graspeval.report.rundir import METRIC_BY_KEY

    diffs = paired_differences(a, b, CompareConfig(n_boot=config.n_boot, seed=config.seed))
    out = {}
    for key in PAPER_KEYS + ("contact_iou",):
        if key not in diffs:
            continue
        vb = b.values(METRIC_BY_KEY[key].sample_key)
        base = float(np.mean([v for s, v in a.values(METRIC_BY_KEY[key].sample_key).items() if s in vb]))
        out[key] = {**diffs[key], "rel": diffs[key]["mean"] / abs(base) if abs(base) > 1e-9 else None}
    return out


def _direction(ci: Mapping[str, Any] | None) -> str:
    """"lower" / "higher" when the interval excludes 0, "n.s." when it does not."""
    if ci is None:
        return "n/a"
    if ci["high"] < 0:
        return "lower"
    if ci["low"] > 0:
        return "higher"
    return "n.s."


def _rel(ci: Mapping[str, Any], key: str) -> str:
    """``-79 % (-5.71 [-10.6, -2.7] mm)``: the relative change of the means, the paired interval in the unit."""
    from graspeval.report.rundir import METRIC_BY_KEY

    unit = METRIC_BY_KEY[key].unit
    absolute = f"{ci['mean']:+.2f} [{ci['low']:+.2f}, {ci['high']:+.2f}]{' ' + unit if unit else ''}"
    return absolute if ci.get("rel") is None else f"{100 * ci['rel']:+.0f} % ({absolute})"


def _paper_rel(a: str, b: str, key: str) -> str:
    i = PAPER_KEYS.index(key)
    pa, pb = PAPER_DEXYCB[a][i], PAPER_DEXYCB[b][i]
    return f"{100 * (pb - pa) / pa:+.0f} %"


def pattern_checks(doc: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The paper's pattern (PAPER.md), point by point: for each claim the paper's change, ours with its paired
    95 % interval, whether it holds here (the interval on the claimed side of 0), and where it does not, the
    likely reason."""
    pairs = doc["paired"]
    rows = {r["row"]: r for r in doc["rows"]}
    checks = []

    def add(claim: str, pair: str, key: str, want: str, reason: str) -> None:
        a, b = pair.split("-")
        ci = pairs.get(pair, {}).get(key)
        got = _direction(ci)
        holds = got == want
        checks.append({"claim": claim, "pair": pair, "metric": key, "expected": want, "observed": got,
                       "holds": holds, "paper": _paper_rel(a, b, key), "ours": None if ci is None else _rel(ci, key),
                       "reason": None if holds else reason})

    vae_recon = ("the VAE decodes z_0 of RGB2UV's own map, and its reconstruction of that map is worse than the map "
                 "itself (a 10-epoch CPU VAE; reports/refine/findings.md), so decoding adds error instead of "
                 "removing it")
    for key in ("mpjpe_cm", "mpvpe_cm"):
        add("Hand Only improves pose accuracy (about 10 %)", "rgb2uv-handonly", key, "lower",
            vae_recon)
    for key in ("mpjpe_cm", "mpvpe_cm"):
        add("Hand+Object trades some pose accuracy", "rgb2uv-handobject", key, "higher",
            "the latent optimisation moved the hands too little to cost accuracy measurably")
    hold_reason = {
        "pd_mm": "the optimisation cannot push the hands out of the object (check the setting: reports/sweep)",
        "siv_cm3": "the optimisation cannot push the hands out of the object (check the setting: reports/sweep)",
        "sd_cm": ("L_pene only pushes vertices out of the object; no term of the objective keeps the fingers on the "
                  "object or rewards support, so lower penetration does not make the grasp hold better, and the "
                  "VAE's decode itself loosens contacts (reports/refine/findings.md)"),
    }
    for key in ("pd_mm", "siv_cm3", "sd_cm"):
        add("Hand+Object lowers PD, SIV and SD clearly", "rgb2uv-handobject", key, "lower",
            hold_reason[key])
    for base in ("manocnn", "manofit"):
        for uv in ("rgb2uv", "handonly"):
            for key in PAPER_KEYS:
                add(f"{ROW_LABEL[uv]} beats {ROW_LABEL[base]}", f"{base}-{uv}", key, "lower", _mano_reason(base, key))
    iou = rows.get("rgb2uv", {}).get("cells", {}).get("contact_iou", {}).get("value")
    checks.append({"claim": f"RGB2UV's predicted contact reaches an IoU of about {PAPER_CONTACT_IOU:.0%}",
                   "pair": "rgb2uv", "metric": "contact_iou", "expected": f"about {PAPER_CONTACT_IOU}",
                   "observed": None if iou is None else f"{iou:.3f}", "paper": f"{PAPER_CONTACT_IOU:.2f}",
                   "ours": None if iou is None else f"{iou:.3f}",
                   "holds": iou is not None and iou >= PAPER_CONTACT_IOU - 0.1,
                   "reason": ("the committed RGB2UV's contact head predicts (almost) no contact at the 0.5 threshold: "
                              "contact texels are a few per cent of the map and the paper's L1 loss lets an empty "
                              "mask score well (assets/models/README.md)")
                   if iou is None or iou < PAPER_CONTACT_IOU - 0.1 else None})
    return checks


def _mano_reason(base: str, key: str) -> str:
    """Our reading of why a UV method does not beat a MANO baseline on ``key`` (shown only where it does not)."""
    if key in ("mpjpe_cm", "mpvpe_cm"):
        if base == "manofit":
            return ("MANO Fit is fitted to RGB2UV's own vertices; with the bundled open hand as the layer (the same "
                    "topology, no MANO shape space to fall short of) the fit reproduces them closely, and its joint "
                    "limits and pose prior remove some implausible poses: it inherits RGB2UV's accuracy or "
                    "improves it slightly")
        return ("on synthetic images of one open hand, regressing its 16 joint rotations is as easy as regressing "
                "a UV map; the paper's gap comes with real images, MANO's shape space and DexYCB's variety, which "
                "this split does not have")
    return ("PD, SIV and SD follow where the fingers end relative to the object's surface, which none of these "
            "methods sees (only Hand+Object uses the object); with pose errors of similar size at the contact, "
            "the hand's representation does not change them measurably here")


_TITLE = {k: t for k, t, *_ in COLUMNS}


def _who(pair: str) -> str:
    """"rgb2uv-handonly" -> "Hand Only vs RGB2UV" (the change is the first's, relative to the second)."""
    a = pair.split("-")
    return f"{ROW_LABEL.get(a[1], a[1])} vs {ROW_LABEL.get(a[0], a[0])}" if len(a) == 2 else ROW_LABEL.get(a[0], a[0])


def _fmt_cell(cell: Mapping[str, Any], fmt: str) -> str:
    v = cell.get("value")
    if v is None:
        return "—"
    ci = cell.get("ci")
    if ci is None:
        return format(v, fmt)
    return f"{format(v, fmt)} [{format(ci['low'], fmt)}, {format(ci['high'], fmt)}]"


def write_table(out: Path, doc: dict[str, Any]) -> None:
    """table.json, table.csv, table.md and table.png from ``build_table``'s document."""
    doc["checks"] = pattern_checks(doc)
    write_json_atomic(out / "table.json", doc)
    with open(out / "table.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["row", "source"] + [f"{k}" for k, *_ in COLUMNS] + [f"{k}_low" for k, *_ in COLUMNS]
                   + [f"{k}_high" for k, *_ in COLUMNS] + ["sd_engine_agreement", "n_samples"])
        for r in doc["rows"]:
            c = r["cells"]
            w.writerow([r["row"], "ours"] + [c[k]["value"] for k, *_ in COLUMNS]
                       + [c[k]["ci"]["low"] if c[k]["ci"] else "" for k, *_ in COLUMNS]
                       + [c[k]["ci"]["high"] if c[k]["ci"] else "" for k, *_ in COLUMNS]
                       + [c["sd_engine_agreement"]["value"], r["n_samples"]])
            if r["paper_dexycb"]:
                p = r["paper_dexycb"]
                w.writerow([r["row"], "paper DexYCB"] + [p.get(k, "") for k, *_ in COLUMNS]
                           + [""] * (2 * len(COLUMNS)) + ["", ""])
    (out / "table.md").write_text(_markdown(doc))
    _plot(out / "table.png", doc)


def _markdown(doc: Mapping[str, Any]) -> str:
    cal = doc["mujoco_calibration"]
    n = doc["n_samples"]
    head = "| method | " + " | ".join(f"{t} ({u})" if u else t for _, t, u, _ in COLUMNS) + " | engines agree |"
    lines = [
        "# Table 1 on our benchmark (`uvmodel benchmark`)", "",
        f"Test split: `{doc['data']}`{doc['subset']} ({n} synthetic images of the bundled open hand holding the 21 YCB objects "
        "of DexYCB; never used for training or for choosing a setting). Checkpoints: "
        + ", ".join(f"`{p}`" for p in doc["models"].values()) + ".",
        f"Hand+Object: `uvmodel refine` with `{doc['refine']}` (chosen on the validation split, reports/sweep); "
        f"Hand Only: its VAE's decode of z_0; MANO Fit: `uvmodel fit` ({doc['fit']}).", "",
        "Every number is `graspeval evaluate`'s (SD: the `obman` pybullet protocol; SD MuJoCo: the cross-check on "
        "convex hand parts), every interval graspeval's seeded paired bootstrap (95 %, "
        f"{doc['bootstrap']['n_boot']} resamples): [low, high] of the row's mean. The rows in *italics* are the "
        "paper's, **on DexYCB: another dataset** (real images, MANO hands), beside ours for the pattern, not for "
        "the values.", "",
        head, "|" + "---|" * (len(COLUMNS) + 2),
    ]
    for r in doc["rows"]:
        c = r["cells"]
        agree = c["sd_engine_agreement"]["value"]
        label = r["label"] + (" (reference)" if r["reference"] else "")
        lines.append(f"| {label} | " + " | ".join(_fmt_cell(c[k], fmt) for k, _, _, fmt in COLUMNS)
                     + f" | {'—' if agree is None else format(agree, '.2f')} |")
        if r["paper_dexycb"]:
            p = r["paper_dexycb"]
            vals = [format(p[k], fmt) if k in p else "" for k, _, _, fmt in COLUMNS]
            if r["row"] == "rgb2uv":
                vals[[k for k, *_ in COLUMNS].index("contact_iou")] = f"{PAPER_CONTACT_IOU:.2f}"
            lines.append("| *paper, DexYCB* | " + " | ".join(f"*{v}*" if v else "" for v in vals) + " | |")
    lines += [
        "",
        f"The MuJoCo cross-check is a second engine on a simpler hand (convex parts), not a second SD: on the "
        f"calibration's held-out synthetic grasps ({cal['n_heldout']}) it agrees with pybullet on the same convex "
        f"hand for {cal['engine_agreement']:.1%} of stable/unstable verdicts and with the protocol for "
        f"{cal['protocol_agreement']:.1%} ({cal['where']}). 'engines agree': the share of this row's samples on the "
        "same side of 2 cm in both.", "",
        "Contact IoU scores a method's predicted contact mask against the true one: RGB2UV's own mask, carried by "
        "the rows built on its maps (Hand Only, Hand+Object, MANO Fit); a file without a mask (MANO CNN, the "
        "reference rows without one) is scored on graspeval's 4 mm proximity rule applied to its hand.", "",
        "## Does the paper's pattern hold here?", "",
        "Each claim of PAPER.md, checked with the paired 95 % interval of the per-sample differences (same "
        "samples, same bootstrap as `graspeval compare`). A cell gives the paper's change on DexYCB, ours with its "
        "paired interval of the difference of means (in the metric's unit), and whether the claim holds here: "
        "**yes** when the interval lies on the claimed side of 0, *n.s.* when it holds 0, **no** when it lies on "
        "the other side. Changes are the first method's, relative to the second.", "",
        "| claim | " + " | ".join(f"{t}" for k, t, *_ in COLUMNS if k in PAPER_KEYS) + " |",
        "|---|" + "---|" * len(PAPER_KEYS),
    ]
    groups: dict[tuple[str, str], dict[str, Any]] = {}
    for ck in doc["checks"]:
        groups.setdefault((ck["claim"], ck["pair"]), {})[ck["metric"]] = ck
    for (claim, pair), by_metric in groups.items():
        a = pair.split("-")
        who = _who(pair)
        cells = []
        keys = PAPER_KEYS if len(a) == 2 else ()
        for key in keys:
            ck = by_metric.get(key)
            if ck is None:
                cells.append("")
                continue
            verdict = "**yes**" if ck["holds"] else ("*n.s.*" if ck["observed"] == "n.s." else
                                                     "n/a" if ck["observed"] == "n/a" else "**no**")
            cells.append(f"paper {ck['paper']}; ours {ck['ours'] or '—'}: {verdict}")
        if len(a) == 1:
            ck = next(iter(by_metric.values()))
            lines.append(f"| {claim} ({who}) | paper {ck['paper']}, ours {ck['ours'] or '—'}: "
                         f"{'**yes**' if ck['holds'] else '**no**'} |" + " |" * (len(PAPER_KEYS) - 1))
        else:
            lines.append(f"| {claim} ({who}) | " + " | ".join(cells) + " |")
    lines += ["", "In short:", ""]
    for (claim, pair), by_metric in groups.items():
        judged = [c for c in by_metric.values() if c["observed"] != "n/a"]
        yes = [_TITLE.get(c["metric"], c["metric"]) for c in judged if c["holds"]]
        no = [_TITLE.get(c["metric"], c["metric"]) for c in judged if not c["holds"]]
        verdict = ("holds" if not no else "does not hold" if not yes else
                   f"holds on {', '.join(yes)}; not on {', '.join(no)}")
        lines.append(f"- {claim} ({_who(pair)}): {verdict if judged else 'not judged (no values)'}.")
    lines += ["", "Where it does not hold, the likely reason (our reading, not measured by this table):", ""]
    seen = set()
    for ck in doc["checks"]:
        if ck["holds"] or ck["observed"] == "n/a" or ck["reason"] in seen:
            continue
        seen.add(ck["reason"])
        same = [c for c in doc["checks"] if c["reason"] == ck["reason"] and not c["holds"] and c["observed"] != "n/a"]
        by_claim: dict[str, list[str]] = {}
        for c in same:
            by_claim.setdefault(f"{c['claim']} ({_who(c['pair'])})", []).append(_TITLE.get(c["metric"], c["metric"]))
        where = "; ".join(f"{k}: {', '.join(v)}" for k, v in by_claim.items())
        lines.append(f"- {where}: {ck['reason']}.")
    judged = [c for c in doc["checks"] if c["observed"] != "n/a"]
    lines += [
        "", f"{sum(c['holds'] for c in judged)} of {len(judged)} checks hold"
        + (f" ({len(doc['checks']) - len(judged)} not judged: no value)." if len(judged) < len(doc["checks"]) else ".")
        , "",
        "## Files", "",
        "`table.json` (every value, interval and check), `table.csv`, `table.png`; the rows' graspeval reports "
        "under `evals/<row>/report.html` and the comparison against RGB2UV under `compare/compare.html` (in the "
        "benchmark's folder, not committed).", "",
    ]
    return "\n".join(lines)


def _plot(path: Path, doc: Mapping[str, Any]) -> None:
    """MPJPE against PD and SD, ours (with intervals) beside the paper's DexYCB values."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 4.2))
    for ax, key, title in ((axes[0], "pd_mm", "PD (mm)"), (axes[1], "sd_cm", "SD (cm)")):
        for r in doc["rows"]:
            c = r["cells"]
            x, y = c["mpjpe_cm"], c[key]
            if x["value"] is None or y["value"] is None:
                continue
            xe = None if not x["ci"] else [[x["value"] - x["ci"]["low"]], [x["ci"]["high"] - x["value"]]]
            ye = None if not y["ci"] else [[y["value"] - y["ci"]["low"]], [y["ci"]["high"] - y["value"]]]
            ax.errorbar(x["value"], y["value"], xerr=xe, yerr=ye, fmt="o", capsize=3,
                        alpha=0.5 if r["reference"] else 1.0)
            ax.annotate(r["label"], (x["value"], y["value"]), textcoords="offset points", xytext=(5, 5), fontsize=8)
        ax.set_xlabel("MPJPE (cm)")
        ax.set_ylabel(title)
        ax.set_title(f"ours: MPJPE vs {title.split()[0]} (95 % intervals)")
        ax.grid(alpha=0.3)
    ax = axes[2]
    for r in doc["rows"]:
        p = r["paper_dexycb"]
        if p:
            ax.plot(p["mpjpe_cm"], p["pd_mm"], "s", color="grey")
            ax.annotate(r["label"], (p["mpjpe_cm"], p["pd_mm"]), textcoords="offset points", xytext=(5, 5),
                        fontsize=8)
    ax.set_xlabel("MPJPE (cm)")
    ax.set_ylabel("PD (mm)")
    ax.set_title("paper, DexYCB (another dataset)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
