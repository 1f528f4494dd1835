"""`uvmodel benchmark`: the paper's Table 1 on a synthetic test split, from the checkpoints to the table.

Rows (``ROWS``): the dataset's ground truth, MANO CNN, MANO Fit, RGB2UV, Hand Only and Hand+Object, then, when
Hand+Object's setting is not the paper's objective, Hand+Object with the paper's objective on the same optimiser
(``PAPER_OBJECTIVE_ROW``, ``paper_refine``), plus any
``--extra NAME=FILE`` reference rows (e.g. the demo split's noisy predictions). Every number comes from
``graspeval evaluate`` (simulation and MuJoCo cross-check included) and every interval from graspeval's
paired bootstrap (``graspeval compare``). This module schedules the work (the steps and their runner);
``uvmodel.infer.benchmark_stats`` collects the values, intervals and pattern checks, and
``uvmodel.infer.benchmark_table`` writes the table (its notes on particular checkpoints come from a file
beside them, ``benchmark_table.TABLE_NOTES``).

Folder layout (``out``)::

    benchmark.json        inputs (checkpoints, ground truth, selection records, with sha256), settings, timings
    data/                 only with --n: the first N samples of --data (index.json, gt.npz)
    train/<kind>/         only with --train: the training runs (and the RGB2UV maps the VAEs train on)
    rows/<row>/pred.npz   each method's schema v1 predictions (with the method's own record beside)
    evals/<row>/          each row's graspeval run folder (metrics.json, per_sample.csv, report.html)
    compare/              graspeval compare of every row against RGB2UV (compare.md, compare.html)
    table.md, table.json, table.csv, table.png

Settings come from selection records (``--selection``, ``uvmodel.infer.selection``; resolved by
``uvmodel.infer.benchmark_settings``): each names the split that chose a setting and the rule; the run is refused
when a record's split is (part of) the test split, and table.json's "selection" says, for every setting (refine,
fit, checkpoints), which split chose it, or that none is recorded.

Resumable: a finished step (a row's predictions, an evaluation, a training) is kept, an unfinished one is
redone (an evaluation resumes from its own store); a folder made from other inputs or settings is refused.
Steps run in ``jobs`` worker processes of graspeval's pool (``graspeval.runner.pool.run_tasks``), in dependency
order (RGB2UV's maps before the refinements and the fit), so the two CPU cores stay busy.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from contextlib import closing
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Sequence

import numpy as np
import torch
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from graspeval.evaluate import EvaluateConfig, evaluate
from graspeval.files import atomic_write_text, sha256_file
from graspeval.io.schema import read_hand_set, write_hand_set
from graspeval.runner.pool import Task, TaskOutcome, run_tasks
from uvmodel.infer.benchmark_settings import (TABLE_REFINE, BenchmarkError, paper_refine, parse_options,
                                              resolve_settings)
from uvmodel.infer.benchmark_stats import BENCHMARK_FORMAT, PAPER_OBJECTIVE_ROW, ROW_LABEL, ROWS, build_table
from uvmodel.infer.benchmark_table import write_table
from uvmodel.infer.fit import FitConfig, run_fit
from uvmodel.infer.predict import run_predict
from uvmodel.infer.records import SD_PROTOCOL, SD_REPLICATES, changed_keys
from uvmodel.infer.refine import RefineConfig, run_refine
from uvmodel.train import commands

__all__ = ["BenchmarkConfig", "BenchmarkError", "TABLE_REFINE", "find_models", "parse_options", "run_benchmark"]

MODEL_KINDS = ("rgb2uv", "manocnn", "graspvae", "handonly")
ERR_STEP_DIED = "{step}: its worker process died ({how}); rerun the same command to resume (finished steps are kept)"
@dataclass(frozen=True)
class BenchmarkConfig:
    """Options of a benchmark run.

    refine: ``uvmodel refine`` options of Hand+Object (``RefineConfig`` fields, "name=value,..."); None: the
        selection record's, else TABLE_REFINE. Hand Only decodes z_0 (its VAE has no object to optimise against).
        fit: ``uvmodel fit`` options (``FitConfig``); None: the selection record's, else FitConfig's defaults.
    selection: selection records (``uvmodel.infer.selection``; `uvmodel sweep --select` writes one): the settings
        they name are used, and recorded with the split that chose them; one chosen on the test split is refused.
    n: only the first n samples of the data (None: all). jobs: steps run at once (worker processes; 1: one after
        another in this process).
    workers: graspeval evaluate's processes per evaluation when jobs is 1. simulate: SD and the cross-check.
    sd_replicates: K replicates of every sample's SD (graspeval --sd-replicates; SD_REPLICATES by default, the
        choice measured in reports/benchmarks.md, "SD chaos under float-level perturbation").
    sd_protocol: graspeval's --protocol in every evaluation (SD_PROTOCOL, obman-exact, by default: the published
        protocol, so that the SD columns compare like with like with published SD and rank rows as it does).
    n_boot, seed: the bootstrap's. batch_size: of prediction, refinement and fit.
    train: retrain every model from scratch with ``preset`` on ``train_data`` (``val_data``) first;
        ``epochs`` overrides the preset's.
    """

    refine: str | None = None
    fit: str | None = None
    selection: tuple[str, ...] = ()
    n: int | None = None
    jobs: int = 2
    workers: int = 2
    simulate: bool = True
    sd_replicates: int = SD_REPLICATES
    sd_protocol: str = SD_PROTOCOL
    n_boot: int = 1000
    seed: int = 0
    batch_size: int = 32
    preset: str = "cpu"
    train: bool = False
    train_data: str | None = None
    val_data: str | None = None
    epochs: int | None = None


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
    _into(Path(folder), lambda tmp: run_predict(Path(checkpoint), Path(data), tmp / "pred.npz",
                                                tmp / "maps.npz" if maps else None, None, "cpu", batch_size,
                                                _quiet_console()))


def _step_fit(pred: str, data: str, folder: str, fit: str, batch_size: int) -> None:
    config = parse_options(fit, FitConfig, "--fit")
    _into(Path(folder), lambda tmp: run_fit(Path(pred), tmp / "pred.npz", config, Path(data), batch_size,
                                            console=_quiet_console()))


def _step_refine(vae: str, maps: str, data: str, folder: str, refine: str, batch_size: int) -> None:
    config = parse_options(refine, RefineConfig, "--refine")
    _into(Path(folder), lambda tmp: run_refine(Path(vae), Path(maps), Path(data), tmp / "pred.npz", config,
                                               batch_size, "cpu", _quiet_console()))


def _step_evaluate(pred: str, gt: str, folder: str, workers: int, simulate: bool, sd_replicates: int,
                   sd_protocol: str = SD_PROTOCOL) -> None:
    evaluate(pred, folder, gt, EvaluateConfig(workers=workers, simulate=simulate, progress=False,
                                              sd_replicates=sd_replicates, protocol=sd_protocol))


def _step_train(kind: str, data: str, val: str | None, folder: str, preset: str, epochs: int | None, seed: int,
                maps: str | None = None, val_maps: str | None = None) -> None:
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


def _run_step(state: None, step: tuple[str, str, dict, int]) -> float:
    """In a pool worker (``state``: none kept) or, with one job, in this process: limit torch's threads, run the
    step (name, kind, kwargs, threads); returns its seconds. A user's mistake found by a step (a ValueError: bad
    checkpoint, invalid hands) comes back as a BenchmarkError naming the step."""
    name, kind, kwargs, threads = step
    t0 = time.perf_counter()
    if kind != "evaluate":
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
    paper = paper_refine(config.refine)
    refined = [("handobject", "graspvae", config.refine), ("handonly", "handonly", "")]
    if paper is not None:
        refined.append((PAPER_OBJECTIVE_ROW.key, "graspvae", paper))
    for row, kind, setting in refined:
        steps.append(Step(f"refine {row}", "refine", dict(
            vae=str(models[kind]), maps=str(rows / "rgb2uv" / "maps.npz"), data=str(data), folder=str(rows / row),
            refine=setting, batch_size=bs), ("predict rgb2uv",) + model_deps[kind], rows / row / "pred.npz"))
    preds = {"gt": (gt, ())}
    made = ("manocnn", "manofit", "rgb2uv", "handonly", "handobject") + ((PAPER_OBJECTIVE_ROW.key,) if paper is not None else ())
    for row in made:
        maker = next(s.name for s in steps if s.done == rows / row / "pred.npz")
        preds[row] = (rows / row / "pred.npz", (maker,))
    for name, path in extra.items():
        preds[name] = (path, ())
    workers = config.workers if config.jobs == 1 else 1
    for row, (pred, deps) in preds.items():
        steps.append(Step(f"evaluate {row}", "evaluate", dict(pred=str(pred), gt=str(gt), folder=str(out / "evals" / row),
                                                               workers=workers, simulate=config.simulate,
                                                               sd_replicates=config.sd_replicates,
                                                               sd_protocol=config.sd_protocol),
                          deps, out / "evals" / row / "metrics.json"))
    return steps


def _one_after_another(tasks: list[Task]) -> Iterator[TaskOutcome]:
    """The steps in this process, in ``_plan``'s order (a dependency order); torch's thread count restored after."""
    before = torch.get_num_threads()
    try:
        for task in tasks:
            yield TaskOutcome(task, value=_run_step(None, task.payload))
    finally:
        torch.set_num_threads(before)


def _schedule(steps: list[Step], jobs: int, log: Callable[[str], None]) -> dict[str, float]:
    """Run the unfinished steps in ``jobs`` worker processes, each once its dependencies are done; returns seconds
    per step. The first step that fails (or whose worker dies) stops the run: the steps still running are
    terminated, every finished one is kept."""
    threads = max(1, (os.cpu_count() or 1) // max(1, jobs))
    pending = [s for s in steps if not s.done.exists()]
    finished = {s.name for s in steps if s.done.exists()}
    for s in steps:
        if s.name in finished:
            log(f"{s.name}: done before, kept")
    seconds: dict[str, float] = {}
    if not pending:
        return seconds
    names = {s.name for s in pending}
    missing = sorted({d for s in pending for d in s.deps if d not in names and d not in finished})
    if missing:
        raise BenchmarkError(f"steps wait for steps that never run: {', '.join(missing)}")
    tasks = [Task(s.name, (s.name, s.kind, s.kwargs, threads), tuple(d for d in s.deps if d in names)) for s in pending]
    # one job: the steps one after another in this process (pool workers cannot start an evaluation's own pool)
    run = _one_after_another(tasks) if jobs == 1 else run_tasks(tasks, _run_step, workers=jobs, max_attempts=1)
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  transient=False) as bar, closing(run) as done:
        job = bar.add_task("benchmark", total=len(pending))
        for outcome in done:
            name = outcome.task.key
            if outcome.died is not None:
                raise RuntimeError(ERR_STEP_DIED.format(step=name, how=outcome.died))
            if outcome.error is not None:
                raise outcome.error
            seconds[name] = outcome.value
            bar.console.log(f"{name}: done in {seconds[name]:.0f} s")
            bar.update(job, advance=1)
    return seconds


# --------------------------------------------------------------------------------------------- the run

def subset_split(data: Path, gt: Path, out: Path, n: int) -> tuple[Path, Path]:
    """out/data: the first n samples of data (index.json naming the original files and ``subset_of``, the folder
    it is cut from, which selection records compare) and of gt.npz. Raises BenchmarkError when data has fewer."""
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
    doc = {"format": BENCHMARK_FORMAT, "data": str(data.resolve()), "gt_sha256": sha256_file(gt),
           "extra": {k: sha256_file(v) for k, v in extra.items()},
           "settings": {k: v for k, v in asdict(config).items() if k not in ("jobs", "workers", "selection")},
           "selection": {p: sha256_file(p) for p in config.selection}}
    if models is not None:
        doc["models"] = {k: sha256_file(p) for k, p in models.items()}
    return doc


def run_benchmark(data: Path, models_dir: Path | None, out: Path, config: BenchmarkConfig = BenchmarkConfig(), *,
                  extra: Mapping[str, Path] | None = None, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Predict, refine, fit, evaluate and compare every row, then write the table; returns table.json's document.

    ``data``: a ``uvmodel synth`` folder with its gt.npz (e.g. assets/demo). ``models_dir``: the checkpoints
    (``find_models``); unused with ``config.train``. ``extra``: reference rows, name -> schema v1 file.
    """
    data, out, extra = Path(data), Path(out), {k: Path(v) for k, v in (extra or {}).items()}
    gt = data / "gt.npz"
    if not (data / "index.json").is_file() or not gt.is_file():
        raise BenchmarkError(f"--data: {data} is not a test split (expected index.json and gt.npz, as "
                             "`uvmodel synth` writes them)")
    for given, cls, where in ((config.refine, RefineConfig, "--refine"), (config.fit, FitConfig, "--fit")):
        if given is not None:  # a malformed option fails before any work
            parse_options(given, cls, where)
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
    config, selection = resolve_settings(config, data, gt, models, config.train)

    out.mkdir(parents=True, exist_ok=True)
    record = _record(data, gt, record_models, extra, config)
    path = out / "benchmark.json"
    diff = changed_keys(path, record)
    if diff:
        raise BenchmarkError(f"--out: {out} holds a benchmark of other inputs or settings ({', '.join(diff)} "
                             "differ); use another folder")
    timings = json.loads(path.read_text()).get("seconds", {}) if path.is_file() else {}
    atomic_write_text(path, json.dumps({**record, "seconds": timings}, indent=1) + "\n")
    run_data, run_gt = (data, gt) if config.n is None else subset_split(data, gt, out, config.n)
    if config.n is not None:  # the reference rows on the same samples
        ids = [r["id"] for r in json.loads((run_data / "index.json").read_text())["samples"]]
        extra = {k: _subset_file(v, ids, run_data / f"extra_{k}.npz", f"--n {config.n}") for k, v in extra.items()}
    steps = _plan(out, run_data, run_gt, models, extra, config)
    t0 = time.perf_counter()
    seconds = _schedule(steps, config.jobs, log)
    timings.update({k: round(v, 1) for k, v in seconds.items()})
    if seconds:
        timings["wall (last run)"] = round(time.perf_counter() - t0, 1)
    atomic_write_text(path, json.dumps({**record, "seconds": timings}, indent=1) + "\n")
    paper = paper_refine(config.refine)
    names = [r.key for r in ROWS] + ([PAPER_OBJECTIVE_ROW.key] if paper is not None else []) + list(extra)
    doc = build_table(out, names, config, models, data, selection, paper)
    write_table(out, doc)  # no timings in the table: the same inputs give the same files (benchmark.json has them)
    return {**doc, "seconds": timings}
