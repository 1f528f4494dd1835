"""The one worker pool (graspeval.runner.pool): dependencies, errors, deaths and retries, per-worker state."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest

from graspeval.runner.pool import DependencyError, Task, run_tasks


def _init(folder: str) -> dict:
    """Per-worker state: counts its own init by a marker file per process."""
    Path(folder, f"init-{os.getpid()}").touch()
    return {"folder": folder, "pid": os.getpid()}


def _work(state: dict, payload: tuple) -> tuple:
    """payload (what, value): 'square', 'fail', 'die' (segfault), 'die-once' (segfault the first time)."""
    what, value = payload
    if what == "fail":
        raise ValueError(f"bad value {value}")
    if what == "die":
        os.kill(os.getpid(), signal.SIGSEGV)
    if what == "die-once":
        marker = Path(state["folder"], f"died-{value}")
        if not marker.exists():
            marker.touch()
            os.kill(os.getpid(), signal.SIGSEGV)
    Path(state["folder"], f"ran-{value}").write_text(str(len(list(Path(state["folder"]).glob("ran-*")))))
    return value * value, state["pid"]


def test_values_errors_and_state_once_per_worker(tmp_path):
    tasks = [Task(f"t{i}", ("square", i)) for i in range(6)] + [Task("bad", ("fail", 7))]
    outcomes = {o.task.key: o for o in run_tasks(tasks, _work, workers=2, init=_init, init_args=(str(tmp_path),))}
    assert sorted(outcomes) == sorted(t.key for t in tasks)
    assert all(outcomes[f"t{i}"].ok and outcomes[f"t{i}"].value[0] == i * i for i in range(6))
    bad = outcomes["bad"]
    assert not bad.ok and isinstance(bad.error, ValueError) and "bad value 7" in str(bad.error)
    assert any("in a worker process on task 'bad'" in note for note in bad.error.__notes__)
    assert len(list(tmp_path.glob("init-*"))) == 2  # init ran once in each of the two workers


def test_dependencies_run_after_their_task_and_failures_block_dependants(tmp_path):
    tasks = [Task("child", ("square", 2), deps=("parent",)), Task("parent", ("square", 1)),
             Task("broken", ("fail", 3)), Task("orphan", ("square", 4), deps=("broken",)),
             Task("grand-orphan", ("square", 5), deps=("orphan",))]
    outcomes = {o.task.key: o for o in run_tasks(tasks, _work, workers=2, init=_init, init_args=(str(tmp_path),))}
    order = {v: int((tmp_path / f"ran-{v}").read_text()) for v in (1, 2)}
    assert order[1] < order[2]  # the parent ran first although listed second
    assert isinstance(outcomes["orphan"].error, DependencyError)
    assert "'broken'" in str(outcomes["orphan"].error)
    assert isinstance(outcomes["grand-orphan"].error, DependencyError)
    assert not (tmp_path / "ran-4").exists() and not (tmp_path / "ran-5").exists()


def test_a_dead_worker_is_replaced_and_its_task_retried(tmp_path):
    tasks = [Task("once", ("die-once", 3)), Task("always", ("die", 4)), Task("fine", ("square", 5))]
    outcomes = {o.task.key: o for o in run_tasks(tasks, _work, workers=1, init=_init, init_args=(str(tmp_path),),
                                                 max_attempts=2)}
    assert outcomes["once"].ok and outcomes["once"].value[0] == 9 and outcomes["once"].attempts == 2
    assert outcomes["always"].died == "signal SIGSEGV" and outcomes["always"].attempts == 2
    assert outcomes["fine"].ok


def test_no_retry_with_one_attempt(tmp_path):
    outcomes = list(run_tasks([Task("once", ("die-once", 3))], _work, workers=1, init=_init,
                              init_args=(str(tmp_path),), max_attempts=1))
    assert outcomes[0].died == "signal SIGSEGV" and outcomes[0].attempts == 1


def test_closing_early_terminates_the_workers(tmp_path):
    it = run_tasks([Task(f"t{i}", ("square", i)) for i in range(20)], _work, workers=2, init=_init,
                   init_args=(str(tmp_path),))
    first = next(it)
    assert first.ok
    it.close()
    ran = len(list(tmp_path.glob("ran-*")))
    assert ran < 20


@pytest.mark.parametrize("tasks, message", [
    ([Task("a", None), Task("a", None)], "unique keys"),
    ([Task("a", None, deps=("b",))], "name no task"),
    ([Task("a", None, deps=("b",)), Task("b", None, deps=("a",))], "dependency cycle"),
])
def test_bad_task_lists_are_refused(tasks, message, tmp_path):
    with pytest.raises(ValueError, match=message):
        list(run_tasks(tasks, _work, workers=1, init=_init, init_args=(str(tmp_path),)))


def test_workers_auto_is_the_cores_but_not_more_than_the_samples_ask_for(monkeypatch):
    import os

    from graspeval.runner.evaluation import AUTO_SAMPLES_PER_WORKER, resolve_workers

    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1, 2, 3}, raising=False)
    assert resolve_workers("auto") == 4 and resolve_workers("AUTO") == 4 and resolve_workers(3) == 3
    assert resolve_workers("auto", 10) == 1  # a handful of samples: this process, no spawn
    assert resolve_workers("auto", 2 * AUTO_SAMPLES_PER_WORKER) == 2 and resolve_workers("auto", 10_000) == 4
    for bad in ("many", 0, -2, 1.5):
        with pytest.raises(ValueError, match="--workers: expected a whole number >= 1 or 'auto'"):
            resolve_workers(bad)
