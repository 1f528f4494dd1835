"""The one worker pool: crash-isolated spawned processes, one task each at a time, dependencies, retry on death.

graspeval's evaluation (one sample per task), uvmodel's dataset synthesis (grasp banks, then the
samples that need them) and ``uvmodel benchmark``'s steps all run on it.
"""

from __future__ import annotations

import collections
import multiprocessing
import pickle
import signal
import sys
import traceback
from dataclasses import dataclass
from multiprocessing.connection import wait
from typing import Any, Callable, Iterable, Iterator

__all__ = ["DependencyError", "Task", "TaskOutcome", "how_it_died", "run_tasks"]

ERR_DEPENDENCY = "not run: it needs {dep}, which {what}"


class DependencyError(RuntimeError):
    """A task was not run because a task it depends on failed or its worker died."""


@dataclass(frozen=True, eq=False)
class Task:
    """One unit of work: ``payload`` (picklable) goes to the worker function once every ``deps`` key is done."""

    key: str  # unique within one run_tasks call
    payload: Any = None
    deps: tuple[str, ...] = ()


@dataclass(frozen=True)
class TaskOutcome:
    """What became of a task: its value, the exception it raised in the worker, or how its worker died."""

    task: Task
    value: Any = None
    error: BaseException | None = None  # raised by the function (the worker's traceback is in a note)
    died: str | None = None  # "signal SIGSEGV", "exit code 1": the worker died on it in every attempt
    attempts: int = 1

    @property
    def ok(self) -> bool:
        return self.error is None and self.died is None


def how_it_died(exitcode: int | None) -> str:
    """A process exit code in words: 'signal SIGSEGV' or 'exit code 3'."""
    if exitcode is not None and exitcode < 0:
        try:
            return f"signal {signal.Signals(-exitcode).name}"
        except ValueError:
            return f"signal {-exitcode}"
    return f"exit code {exitcode}"


def _portable(exc: BaseException, key: str) -> BaseException:
    """The exception with the worker's traceback as a note, or a RuntimeError carrying its text if it won't pickle."""
    text = f"in a worker process on task {key!r}:\n{traceback.format_exc()}"
    try:
        pickle.loads(pickle.dumps(exc))
    except Exception:  # noqa: BLE001 - any exception that does not round-trip travels as its text
        return RuntimeError(text)
    exc.add_note(text)
    return exc


def _worker_main(conn, fn: Callable[[Any, Any], Any], init: Callable[..., Any] | None, init_args: tuple) -> None:
    """A worker: initialise once, then run the tasks it receives until told to stop (None) or the parent goes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle: it stops the workers
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(1))  # unwinds, so an atomic writer removes its temporary
    state = None if init is None else init(*init_args)
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):  # the parent died: nothing left to report to
            return
        if message is None:
            return
        key, payload = message
        try:
            reply = ("ok", fn(state, payload))
        except Exception as exc:  # noqa: BLE001 - handed to the parent, which decides
            reply = ("error", _portable(exc, key))
        try:
            conn.send(reply)
        except (BrokenPipeError, OSError):  # the parent died while this task ran
            return


class _Worker:
    """One spawned worker process, its pipe and the task it holds (None when idle)."""

    def __init__(self, ctx, fn, init, init_args) -> None:
        self.conn, child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(target=_worker_main, args=(child, fn, init, init_args), daemon=True)
        self.proc.start()
        child.close()
        self.task: Task | None = None

    def send(self, task: Task) -> None:
        self.task = task
        self.conn.send((task.key, task.payload))

    def stop(self, now: bool) -> None:
        """Let the worker finish (``now`` False: it is idle) or terminate it mid-task (an abandoned run)."""
        try:
            if now:
                self.proc.terminate()
            else:
                self.conn.send(None)
        except (BrokenPipeError, OSError):
            pass
        self.proc.join(timeout=10)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join()
        self.conn.close()


def _check_tasks(tasks: list[Task]) -> None:
    keys = [t.key for t in tasks]
    repeated = sorted(k for k, n in collections.Counter(keys).items() if n > 1)
    if repeated:
        raise ValueError(f"tasks: expected unique keys, got {repeated[:5]} more than once")
    known = set(keys)
    unknown = sorted({d for t in tasks for d in t.deps if d not in known})
    if unknown:
        raise ValueError(f"tasks: dependencies name no task of this run: {unknown[:5]}")


def run_tasks(tasks: Iterable[Task], fn: Callable[[Any, Any], Any], *, workers: int,
              init: Callable[..., Any] | None = None, init_args: tuple = (),
              max_attempts: int = 2) -> Iterator[TaskOutcome]:
    """Outcomes of ``tasks`` (in completion order), each run as ``fn(state, task.payload)`` in a spawned worker.

    Each worker calls ``state = init(*init_args)`` once (None without ``init``) and keeps it, with any
    cache it fills, across its tasks. A worker holds one task at a time, so a worker that dies (a
    segfault in a native library) loses only that task: it is replaced and the task retried until
    ``max_attempts``, then yielded with ``died``. A task is sent once every task it depends on has
    finished ok, ready tasks in the given order; the dependants of a task that did not finish ok are
    yielded with a ``DependencyError`` and never run. An exception inside ``fn`` is yielded as
    ``error``, never raised here. Exhausting the iterator stops the workers; closing it early (the
    caller raised, or Ctrl-C) terminates them at once.

    Args:
        tasks: the work; keys unique, every dependency a key of this call.
        fn, init: module-level callables (they are pickled into spawned processes).
        workers: processes (at most one per task).
        max_attempts: tries per task when its worker dies (1: no retry).
    """
    tasks = list(tasks)
    _check_tasks(tasks)
    if int(workers) < 1:
        raise ValueError(f"workers: expected >= 1, got {workers}")
    if int(max_attempts) < 1:
        raise ValueError(f"max_attempts: expected >= 1, got {max_attempts}")
    waiting = collections.deque(tasks)
    finished_ok: set[str] = set()
    finished_bad: dict[str, str] = {}
    deaths: collections.Counter[str] = collections.Counter()
    ctx = multiprocessing.get_context("spawn")  # no fork of a parent holding threads or SQLite handles
    pool = [_Worker(ctx, fn, init, init_args) for _ in range(min(int(workers), len(tasks)))]
    retry: collections.deque[Task] = collections.deque()
    completed = False
    n_bad = 0
    try:
        while True:
            while len(finished_bad) != n_bad:  # until no dependant of a failed task is left waiting
                n_bad = len(finished_bad)
                for t in [t for t in waiting if any(d in finished_bad for d in t.deps)]:
                    waiting.remove(t)
                    dep = next(d for d in t.deps if d in finished_bad)
                    finished_bad[t.key] = "was not run"
                    yield TaskOutcome(t, error=DependencyError(ERR_DEPENDENCY.format(dep=repr(dep),
                                                                                     what=finished_bad[dep])))
            for w in pool:
                if w.task is not None:
                    continue
                if retry:
                    w.send(retry.popleft())
                    continue
                ready = next((t for t in waiting if all(d in finished_ok for d in t.deps)), None)
                if ready is not None:
                    waiting.remove(ready)
                    w.send(ready)
            busy = [w for w in pool if w.task is not None]
            if not busy:
                if waiting:  # only possible with a dependency cycle
                    raise ValueError(f"tasks: dependency cycle among {[t.key for t in waiting][:5]}")
                completed = True
                return
            ready_handles = set(wait([w.conn for w in busy] + [w.proc.sentinel for w in busy]))
            for i, w in enumerate(pool):
                if w.task is None or (w.conn not in ready_handles and w.proc.sentinel not in ready_handles):
                    continue
                task = w.task
                try:
                    kind, value = w.conn.recv()
                except (EOFError, OSError):  # the worker died holding the task
                    w.proc.join()
                    how = how_it_died(w.proc.exitcode)
                    w.task = None
                    w.stop(now=True)
                    pool[i] = _Worker(ctx, fn, init, init_args)
                    deaths[task.key] += 1
                    if deaths[task.key] < max_attempts:
                        retry.append(task)
                    else:
                        finished_bad[task.key] = f"died ({how})"
                        yield TaskOutcome(task, died=how, attempts=deaths[task.key])
                    continue
                w.task = None
                attempts = deaths[task.key] + 1
                if kind == "ok":
                    finished_ok.add(task.key)
                    yield TaskOutcome(task, value=value, attempts=attempts)
                else:
                    finished_bad[task.key] = f"failed ({type(value).__name__})"
                    yield TaskOutcome(task, error=value, attempts=attempts)
    finally:
        for w in pool:
            w.stop(now=not completed)
