"""`uvmodel synth` in spawned worker processes (graspeval's worker pool): one task per object's grasp bank, then
one per sample."""

from __future__ import annotations

import collections
import contextlib
from pathlib import Path
from typing import Callable

import torch

from graspeval.runner.pool import Task, run_tasks
from uvmodel.data.synth_samples import grasp_bank, load_assets, make_sample

__all__ = ["ERR_WORKER_DIED", "write_samples_in_pool"]

ERR_WORKER_DIED = "synth worker process died ({how}) on {task}; rerun the same command to resume"


def _init_worker(out: Path, config, need: dict[str, int]) -> tuple:
    """A worker's state, made once: the run's inputs, the assets and its cache of grasp banks."""
    torch.set_num_threads(1)  # the bytes depend on torch's thread count: 1 everywhere (see write_dataset)
    return out, config, need, load_assets(), {}


def _run(state: tuple, task: tuple) -> None:
    """One task in a worker: ("bank", object id) or ("sample", index, object id, grasp number)."""
    out, config, need, assets, banks = state
    if task[0] == "bank":
        grasp_bank(out, task[1], need[task[1]], config, assets)
    else:
        make_sample(out, task[1], task[2], task[3], config, assets, banks, need)


def write_samples_in_pool(out: Path, config, plan: list[tuple[str, int]], todo: list[int], need: dict[str, int],
                          missing_banks: set[str], workers: int, progress: Callable[[int], None]) -> None:
    """Write samples ``todo`` of ``plan`` with ``workers`` spawned processes.

    Each object's grasp bank in ``missing_banks`` is synthesised by one task (one worker, no duplicate
    work, no race on grasps/<object>.npz); that object's samples depend on it. Bank tasks go first: they
    are the long ones and unblock the samples. ``progress(index)`` is called in this process as each
    sample is written. A task's error is raised here as it was raised in the worker (with the worker's
    traceback as a note); a worker that dies raises RuntimeError (``ERR_WORKER_DIED``, no retry); either
    way, or on Ctrl-C, the workers are terminated. Every file is written atomically, so the folder resumes.
    """
    by_object: dict[str, list[int]] = collections.defaultdict(list)
    for index in todo:
        by_object[plan[index][0]].append(index)
    tasks = [Task(f"bank {oid}", ("bank", oid)) for oid in by_object if oid in missing_banks]
    for banked in (False, True):  # samples whose bank is there first, then those waiting for theirs
        tasks += [Task(f"sample {i}", ("sample", i, *plan[i]), (f"bank {oid}",) if banked else ())
                  for oid in by_object if (oid in missing_banks) == banked for i in by_object[oid]]
    pool = run_tasks(tasks, _run, init=_init_worker, init_args=(out, config, need),
                     workers=min(workers, len(todo)), max_attempts=1)
    with contextlib.closing(pool) as outcomes:  # leaving early (an error, Ctrl-C) terminates the workers
        for outcome in outcomes:
            if outcome.died is not None:
                raise RuntimeError(ERR_WORKER_DIED.format(how=outcome.died, task=outcome.task.payload))
            if outcome.error is not None:
                raise outcome.error
            if outcome.task.payload[0] == "sample":
                progress(outcome.task.payload[1])
