"""Spawned worker processes of `uvmodel synth`: one object's grasp bank or one sample per task."""

from __future__ import annotations

import collections
import multiprocessing
import pickle
import signal
import sys
import traceback
from multiprocessing.connection import wait
from pathlib import Path
from typing import Callable

import torch

from uvmodel.data.synth_samples import grasp_bank, load_assets, make_sample

__all__ = ["ERR_WORKER_DIED", "write_samples_in_pool"]

ERR_WORKER_DIED = "synth worker process died ({how}) on {task}; rerun the same command to resume"


def _worker_main(conn, out: Path, config, need: dict[str, int]) -> None:
    """A worker: initialise once, then run the tasks it receives until told to stop (None) or the parent goes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle: it stops the workers
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(1))  # unwinds, so atomic_write removes its temp file
    torch.set_num_threads(1)  # the bytes depend on torch's thread count: 1 everywhere (see write_dataset)
    assets = load_assets()
    banks: dict[str, dict] = {}
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):  # the parent died (killed): finished files are complete, stop
            return
        if task is None:
            return
        try:
            conn.send((task, _run(task, out, config, need, assets, banks)))
        except (BrokenPipeError, OSError):  # the parent died while this task ran: its files are written
            return


def _run(task: tuple, out: Path, config, need: dict[str, int], assets, banks: dict) -> Exception | None:
    """Run one task; returns None, or the exception it raised (picklable, with the worker's traceback)."""
    try:
        if task[0] == "bank":
            grasp_bank(out, task[1], need[task[1]], config, assets)
        else:
            make_sample(out, task[1], task[2], task[3], config, assets, banks, need)
        return None
    except Exception as exc:  # noqa: BLE001 - re-raised in the parent
        text = traceback.format_exc()
        try:
            pickle.dumps(exc)
        except Exception:  # noqa: BLE001 - an exception that does not pickle travels as its text
            return RuntimeError(f"in a synth worker on {task}:\n{text}")
        exc.add_note(f"in a synth worker on {task}:\n{text}")
        return exc


class _Worker:
    """One spawned worker process, its pipe and the task it holds (None when idle)."""

    def __init__(self, ctx, out: Path, config, need: dict[str, int]) -> None:
        self.conn, child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(target=_worker_main, args=(child, out, config, need), daemon=True)
        self.proc.start()
        child.close()
        self.task: tuple | None = None

    def send(self, task: tuple) -> None:
        self.task = task
        self.conn.send(task)

    def receive(self):
        """The (task, error) the worker sent back; raises RuntimeError when the worker died instead."""
        try:
            return self.conn.recv()
        except (EOFError, OSError):
            self.proc.join()
            code = self.proc.exitcode
            how = f"signal {-code}" if code is not None and code < 0 else f"exit code {code}"
            raise RuntimeError(ERR_WORKER_DIED.format(how=how, task=self.task)) from None

    def stop(self, now: bool) -> None:
        """Let the worker finish (``now`` False) or terminate it mid-task (an abandoned run)."""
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


def write_samples_in_pool(out: Path, config, plan: list[tuple[str, int]], todo: list[int], need: dict[str, int],
                          missing_banks: set[str], workers: int, progress: Callable[[int], None]) -> None:
    """Write samples ``todo`` of ``plan`` with ``workers`` spawned processes.

    Each object's grasp bank in ``missing_banks`` is synthesised by one task (one worker, no duplicate
    work, no race on grasps/<object>.npz); that object's samples are queued once it is written. Bank
    tasks go first: they are the long ones and unblock the samples. ``progress(index)`` is called in
    this process as each sample is written. On an error or Ctrl-C the workers are terminated; every
    file is written atomically, so the folder resumes.
    """
    by_object: dict[str, list[int]] = collections.defaultdict(list)
    for index in todo:
        by_object[plan[index][0]].append(index)
    banks = collections.deque(("bank", oid) for oid in by_object if oid in missing_banks)
    samples = collections.deque(("sample", i, *plan[i]) for oid in by_object if oid not in missing_banks
                                for i in by_object[oid])
    ctx = multiprocessing.get_context("spawn")  # no fork of a parent holding torch threads
    pool = [_Worker(ctx, out, config, need) for _ in range(min(workers, len(todo)))]
    finished = False
    try:
        while True:
            for w in pool:
                if w.task is None and (banks or samples):
                    w.send(banks.popleft() if banks else samples.popleft())
            busy = {w.conn: w for w in pool if w.task is not None}
            if not busy:
                break
            for conn in wait(list(busy)):
                w = busy[conn]
                task, error = w.receive()
                w.task = None
                if error is not None:
                    raise error
                if task[0] == "bank":
                    samples.extend(("sample", i, *plan[i]) for i in by_object[task[1]])
                else:
                    progress(task[1])
        finished = True
    finally:
        for w in pool:
            w.stop(now=not finished)
