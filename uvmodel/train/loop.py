"""The one training loop of every uvmodel network: epochs, validation, history, curves, checkpoints, resume, DDP."""

from __future__ import annotations

import csv
import json
import math
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Protocol

import numpy as np
import torch
from tqdm import tqdm

from graspeval.files import atomic_write
from uvmodel.checkpoint import CheckpointError, load_checkpoint, save_checkpoint

__all__ = ["RunSummary", "Task", "TrainConfig", "TrainingInterrupted", "lr_at", "train"]

ERR_OTHER_RUN = ("{run}: holds a run made with other options ({key}: {old!r} there, {new!r} now); "
                 "use a new --out, or the same options to resume")


@dataclass(frozen=True)
class TrainConfig:
    """Options of the loop (a preset fills them; ``uvmodel.train.presets``).

    epochs: passes over the training set. batch_size: samples per step and process.
    lr: Adam's learning rate at epoch 0; multiplied by ``gamma`` at each epoch of ``milestones``.
    seed: model initialisation, shuffling and augmentation all derive from it.
    workers: DataLoader processes (0 = load in the training process).
    device: "cpu", "cuda", "cuda:1", ...
    checkpoint_every: also write last.pt every this many steps (0: at the end of each epoch only).
    steps_per_epoch: cap on the steps of one epoch (None: the whole training set).
    """

    epochs: int
    batch_size: int
    lr: float
    milestones: tuple[int, ...] = ()
    gamma: float = 0.1
    seed: int = 0
    workers: int = 0
    device: str = "cpu"
    checkpoint_every: int = 0
    steps_per_epoch: int | None = None

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1 or not self.lr > 0:
            raise ValueError(f"epochs >= 1, batch_size >= 1 and lr > 0 expected, got {self.epochs}, "
                             f"{self.batch_size}, {self.lr}")


class Task(Protocol):
    """A network as the loop sees it: how to build it, its loss on a batch, and its validation."""

    kind: str  # "rgb2uv", "graspvae", ...

    def build_model(self) -> torch.nn.Module: ...

    def config_record(self) -> dict:
        """JSON-ready options that a resumed run must share (network, data, preset)."""
        ...

    def loss(self, model: torch.nn.Module, batch: dict) -> tuple[torch.Tensor, dict[str, float]]:
        """(total loss, its named parts as floats) of one batch."""
        ...

    def validate(self, model: torch.nn.Module, loader) -> dict[str, float]:
        """Validation metrics; the key ``score`` (lower is better) picks best.pt."""
        ...

    # Optional: ``checkpoint_extra(metrics) -> dict`` of numbers a checkpoint keeps from the validation pass
    # that preceded it (RGB2UV: the contact decision threshold chosen on the validation split).


@dataclass(frozen=True)
class RunSummary:
    """What ``train`` did: epochs and steps run now, where it resumed from, the best validation score."""

    run_dir: str
    epochs_run: int
    steps_run: int
    resumed_from: tuple[int, int] | None
    best_score: float
    seconds: float


class TrainingInterrupted(RuntimeError):
    """Raised by ``train`` when its ``stop_after_steps`` is reached (tests simulate a kill with it)."""


def lr_at(config: TrainConfig, epoch: int) -> float:
    """Learning rate of ``epoch`` (0-based): lr x gamma^(milestones passed)."""
    return config.lr * config.gamma ** sum(1 for m in config.milestones if epoch >= m)


def _dist() -> tuple[int, int]:
    """(rank, world size) of a torchrun launch; (0, 1) otherwise."""
    return int(os.environ.get("RANK", 0)), int(os.environ.get("WORLD_SIZE", 1))


def _epoch_batches(n: int, config: TrainConfig, epoch: int, rank: int, world: int) -> list[list[int]]:
    """This process's batches of ``epoch``: a permutation from (seed, epoch), cut into equal shards per
    process, then into batches (the last may be smaller; dropped when it would hold one sample)."""
    order = np.random.default_rng([config.seed, epoch, 17]).permutation(n)
    per = len(order) // world
    shard = order[rank * per:(rank + 1) * per].tolist()
    batches = [shard[i:i + config.batch_size] for i in range(0, len(shard), config.batch_size)]
    if len(batches) > 1 and len(batches[-1]) == 1:
        batches.pop()  # BatchNorm cannot train on one sample
    return batches[:config.steps_per_epoch] if config.steps_per_epoch else batches


def _check_same_run(run_dir: Path, saved: dict, record: dict) -> None:
    for key in sorted(set(saved) | set(record)):
        if saved.get(key) != record.get(key):
            raise CheckpointError(ERR_OTHER_RUN.format(run=run_dir, key=key, old=saved.get(key), new=record.get(key)))


def _to_device(batch: dict, device: torch.device) -> dict:
    return {k: v.to(device, non_blocking=True) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}


class _History:
    """RUN/history.csv (one row per epoch, appended; a resumed run keeps the rows before it) and curves.png."""

    def __init__(self, run_dir: Path) -> None:
        self.path = run_dir / "history.csv"

    def rows(self) -> list[dict]:
        if not self.path.is_file():
            return []
        with self.path.open() as fh:
            return list(csv.DictReader(fh))

    def append(self, row: dict, upto_epoch: int) -> None:
        rows = [r for r in self.rows() if int(r["epoch"]) < upto_epoch] + [{k: str(v) for k, v in row.items()}]
        keys = list(dict.fromkeys(k for r in rows for k in r))

        def write(tmp: Path) -> None:
            with tmp.open("w", newline="") as fh:
                writer = csv.DictWriter(fh, fieldnames=keys, restval="")
                writer.writeheader()
                writer.writerows(rows)

        atomic_write(self.path, write)
        self.plot(rows)

    def plot(self, rows: list[dict]) -> None:
        import matplotlib  # lazy (0.5 s with pyplot): only a finished epoch draws

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        epochs = [int(r["epoch"]) + 1 for r in rows]
        val_keys = [k for k in rows[-1] if k.startswith("val_") and k != "val_score"]
        fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
        axes[0].plot(epochs, [float(r["train_loss"]) for r in rows], marker="o", label="train loss")
        axes[0].set_yscale("log")
        axes[0].set_xlabel("epoch")
        axes[0].legend()
        for k in val_keys:
            axes[1].plot(epochs, [float(r[k]) if r.get(k) else math.nan for r in rows], marker="o", label=k[4:])
        axes[1].set_xlabel("epoch")
        axes[1].set_title("validation")
        axes[1].legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(self.path.parent / "curves.png", dpi=90)
        plt.close(fig)


def _loader(dataset, batches: list[list[int]], workers: int):
    return torch.utils.data.DataLoader(dataset, batch_sampler=batches, num_workers=workers,
                                       persistent_workers=False)


def train(task: Task, train_set, val_set, config: TrainConfig, run_dir: str | Path, *, progress: bool = True,
          stop_after_steps: int | None = None, log: Callable[[str], None] = print) -> RunSummary:
    """Train ``task``'s network on ``train_set`` (a dataset with ``set_epoch``), resuming from RUN/last.pt.

    Every epoch ends with a validation pass on ``val_set`` (rank 0), a row in RUN/history.csv, RUN/curves.png,
    RUN/last.pt and, when the score improved, RUN/best.pt. A run killed at any moment resumes from its last
    checkpoint with the same command: the order of batches and every augmentation are drawn from
    (seed, epoch, index), so on a CPU the resumed run ends with the same weights as an uninterrupted one.
    Under torchrun (WORLD_SIZE > 1) the same loop runs with DistributedDataParallel (gloo on CPU, nccl on
    GPUs), each process on its shard of every epoch; rank 0 writes the files.

    stop_after_steps: raise ``TrainingInterrupted`` after this many steps of this call (for tests).
    """
    run_dir = Path(run_dir)
    rank, world = _dist()
    device = torch.device(config.device)
    if world > 1 and not torch.distributed.is_initialized():
        torch.distributed.init_process_group("nccl" if device.type == "cuda" else "gloo")
        if device.type == "cuda":
            device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", 0)))
            torch.cuda.set_device(device)
    record = {"task": task.config_record(), "train": {k: v for k, v in asdict(config).items()
                                                      if k not in ("workers", "device", "checkpoint_every")},
              "world_size": world}
    torch.manual_seed(config.seed)
    model = task.build_model().to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
    start_epoch, start_step, best, resumed = 0, 0, math.inf, None
    last = run_dir / "last.pt"
    if last.is_file():
        ckpt = load_checkpoint(last, task.kind)
        _check_same_run(run_dir, ckpt["config"], json.loads(json.dumps(record)))
        model.load_state_dict(ckpt["model"])
        optimizer.load_state_dict(ckpt["optimizer"])
        start_epoch, start_step, best = int(ckpt["epoch"]), int(ckpt["step_in_epoch"]), float(ckpt["best_score"])
        resumed = (start_epoch, start_step)
        if rank == 0:
            log(f"resuming {run_dir} at epoch {start_epoch + 1}, step {start_step}")
    net = model
    if world > 1:
        net = torch.nn.parallel.DistributedDataParallel(model, device_ids=[device.index] if device.type == "cuda" else None)
    history = _History(run_dir)
    if rank == 0:
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "config.json").write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")

    kept = {k: ckpt[k] for k in ckpt if k in _EXTRA_KEYS} if resumed else {}  # the last validation's extras

    def checkpoint(epoch: int, step: int) -> None:
        if rank == 0:
            save_checkpoint(last, kind=task.kind, config=record, model=model.state_dict(),
                            optimizer=optimizer.state_dict(), epoch=epoch, step_in_epoch=step, best_score=best,
                            **kept)

    t0, steps_run, epochs_run = time.perf_counter(), 0, 0
    for epoch in range(start_epoch, config.epochs):
        for group in optimizer.param_groups:
            group["lr"] = lr_at(config, epoch)
        train_set.set_epoch(epoch)
        batches = _epoch_batches(len(train_set), config, epoch, rank, world)
        first = start_step if epoch == start_epoch else 0
        net.train()
        sums: dict[str, float] = {}
        bar = _progress(len(batches), first, f"epoch {epoch + 1}/{config.epochs}", progress and rank == 0)
        for step, batch in enumerate(_loader(train_set, batches[first:], config.workers), start=first):
            # torch's own generator (a VAE's sampling, dropout) restarts from (seed, epoch, step, rank) at every
            # step, so a resumed run draws what the uninterrupted one drew
            torch.manual_seed(int(np.random.default_rng([config.seed, epoch, step, rank, 5]).integers(2 ** 62)))
            loss, parts = task.loss(net, _to_device(batch, device))
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            steps_run += 1
            for k, v in {"loss": float(loss.detach()), **parts}.items():
                sums[k] = sums.get(k, 0.0) + v
            bar.update(1)
            bar.set_postfix(loss=f"{sums['loss'] / (step + 1 - first):.4f}")
            if config.checkpoint_every and (step + 1) % config.checkpoint_every == 0 and step + 1 < len(batches):
                checkpoint(epoch, step + 1)
            if stop_after_steps is not None and steps_run >= stop_after_steps:  # a kill: nothing more is saved
                bar.close()
                raise TrainingInterrupted(f"stopped after {steps_run} steps (epoch {epoch + 1}, step {step + 1})")
        bar.close()
        n_done = max(len(batches) - first, 1)
        row = {"epoch": epoch, "lr": lr_at(config, epoch), **{f"train_{k}": v / n_done for k, v in sums.items()}}
        if rank == 0:
            model.eval()
            with torch.no_grad():
                metrics = task.validate(model, val_set)
            row.update({f"val_{k}": v for k, v in metrics.items()})
            row["seconds"] = round(time.perf_counter() - t0, 1)
            history.append(row, upto_epoch=epoch)
            improved = metrics["score"] < best
            best = min(best, metrics["score"])
            kept = _checkpoint_extra(task, metrics)
            checkpoint(epoch + 1, 0)
            if improved:
                save_checkpoint(run_dir / "best.pt", kind=task.kind, config=record, model=model.state_dict(),
                                epoch=epoch + 1, best_score=best, **kept)
            log(f"epoch {epoch + 1}: train loss {row['train_loss']:.4f}, "
                + ", ".join(f"{k} {v:.4g}" for k, v in metrics.items()))
        if world > 1:
            torch.distributed.barrier()
        epochs_run += 1
    return RunSummary(str(run_dir), epochs_run, steps_run, resumed, best, time.perf_counter() - t0)


def _checkpoint_extra(task, metrics: dict) -> dict:
    extra = task.checkpoint_extra(metrics) if hasattr(task, "checkpoint_extra") else {}
    unknown = set(extra) - set(_EXTRA_KEYS)
    if unknown:
        raise ValueError(f"checkpoint_extra: expected keys among {_EXTRA_KEYS}, got {sorted(unknown)}")
    return extra


_EXTRA_KEYS = ("contact_threshold",)  # what a task may add to its checkpoints (kept across a resume)


def _progress(total: int, done: int, desc: str, enabled: bool):
    return tqdm(total=total, initial=done, desc=desc, disable=not enabled, leave=False, dynamic_ncols=True)
