"""Run sample jobs in this process, on the crash-isolating worker pool, or on Dask; stream results to the store."""

from __future__ import annotations

import os
import signal
from typing import Iterable, Iterator, Sequence

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from graspeval.runner.jobs import JobResult, SampleJob, WorkerSpec, run_job
from graspeval.runner.pool import Task, run_tasks
from graspeval.runner.store import ResultStore

__all__ = ["CRASH_ENV", "CRASH_ONCE_ENV", "ERRORS_LOG", "ERR_CRASHED", "MAX_ATTEMPTS", "isolated_results", "run_jobs"]

ERRORS_LOG = "errors.log"  # in the run folder: the traceback of every failed sample, appended as they come

# Test-only hooks: a worker process given the sample with this id kills itself with SIGSEGV; with
# CRASH_ONCE_ENV naming a folder, only the first time (it leaves a marker file there).
CRASH_ENV = "GRASPEVAL_TEST_CRASH_SAMPLE"
CRASH_ONCE_ENV = "GRASPEVAL_TEST_CRASH_ONCE_DIR"
MAX_ATTEMPTS = 2  # a sample whose worker dies is retried once, then recorded as failed
ERR_CRASHED = "worker process died ({how}) on this sample {n} times; recorded as failed"


def _maybe_crash(sample_id: str) -> None:
    if os.environ.get(CRASH_ENV) != sample_id:
        return
    once = os.environ.get(CRASH_ONCE_ENV)
    if once is not None:
        marker = os.path.join(once, f"crashed-{sample_id}")
        if os.path.exists(marker):
            return
        open(marker, "w").close()
    os.kill(os.getpid(), signal.SIGSEGV)


def _keep_spec(spec: WorkerSpec) -> WorkerSpec:
    return spec


def _sample_task(spec: WorkerSpec, job: SampleJob) -> JobResult:
    _maybe_crash(job.sample_id)
    return run_job(spec, job)


def isolated_results(jobs: Sequence[SampleJob], spec: WorkerSpec, workers: int) -> Iterator[JobResult]:
    """Results of ``jobs`` (in completion order) from ``workers`` processes of the worker pool.

    A worker that dies (a segfault in a native library) loses only its own sample: the sample is
    retried once, then recorded ``failed`` with the reason (``ERR_CRASHED``). Workers keep their
    caches (objects, simulator sessions) across samples.
    """
    tasks = [Task(str(k), job) for k, job in enumerate(jobs)]
    for outcome in run_tasks(tasks, _sample_task, workers=workers, init=_keep_spec, init_args=(spec,),
                             max_attempts=MAX_ATTEMPTS):
        job = outcome.task.payload
        if outcome.died is not None:
            yield JobResult(job.position, job.sample_id, "failed", {},
                            ERR_CRASHED.format(how=outcome.died, n=outcome.attempts))
        elif outcome.error is not None:  # run_job returns every sample's error: this is a bug of the runner
            raise outcome.error
        else:
            yield outcome.value


def _results(jobs: Sequence[SampleJob], spec: WorkerSpec, workers: int, isolated: bool,
             scheduler: str | None) -> Iterator[JobResult]:
    if scheduler is not None:
        from graspeval.runner.dask_runner import dask_results  # distributed is heavy: only for --scheduler

        yield from dask_results(jobs, spec, scheduler)
    elif workers == 1 and not isolated:
        for job in jobs:
            yield run_job(spec, job)
    else:
        yield from isolated_results(jobs, spec, workers)


def run_jobs(jobs: Iterable[SampleJob], spec: WorkerSpec, store: ResultStore, workers: int = 1,
             progress: bool = True, *, isolated: bool = False, scheduler: str | None = None) -> int:
    """Run the jobs whose sample is not in ``store`` yet; store each result as it finishes.

    Numbers do not depend on ``workers`` or ``scheduler``: each job is a pure function of its inputs.

    Args:
        jobs: the samples (their ``position`` orders the stored results).
        spec: the worker initialisation (faces, protocol, object folder, simulator hook).
        store: the run's results store; ids already there are skipped (resume).
        workers: processes; 1 runs in this process unless ``isolated``.
        progress: show a progress bar (on stderr).
        isolated: run even a single worker in a child process, so a crash loses only its sample.
        scheduler: a Dask scheduler address (``tcp://host:8786``): run the jobs on that cluster.

    Returns:
        the number of samples evaluated now.
    """
    if int(workers) < 1:
        raise ValueError(f"workers: expected >= 1, got {workers}")
    done = store.done_ids()
    todo = [j for j in jobs if j.sample_id not in done]
    if not todo:
        return 0
    workers = min(int(workers), len(todo))
    columns = (TextColumn("evaluating"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
    with Progress(*columns, console=Console(stderr=True), disable=not progress,
                  transient=True) as bar:
        task = bar.add_task("evaluate", total=len(todo))
        for result in _results(todo, spec, workers, isolated, scheduler):
            store.put(result.sample_id, result.position, result.status, result.metrics, result.error)
            if result.traceback is not None:
                _log_failure(store.path.parent / ERRORS_LOG, result)
            bar.advance(task)
    return len(todo)


def _log_failure(path, result: JobResult) -> None:
    """Append a failed sample's reason and traceback to the run's errors.log."""
    with open(path, "a", encoding="utf-8") as fh:
        fh.write(f"--- sample {result.sample_id}: {result.error}\n{result.traceback.rstrip()}\n")
