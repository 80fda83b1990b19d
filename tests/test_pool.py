"""The process pool: a task sees the same environment wherever it runs."""

import os

import pytest

from climbot.runtime.pool import THREAD_VARIABLES, run_parallel


def _environment(task):
    return task, {var: os.environ.get(var) for var in THREAD_VARIABLES}, os.getpid()


@pytest.mark.parametrize("workers, tasks", [(1, [1, 2, 3]), (2, [1]), (2, [1, 2, 3])])
def test_a_task_runs_with_one_thread_in_a_worker_or_in_this_process(monkeypatch, workers,
                                                                      tasks):
    """In a worker or in this process (one worker or one task), each task sees the thread
    variables at 1; in this process they are restored after it, and the tasks run in
    order."""
    monkeypatch.setenv("OMP_NUM_THREADS", "4")
    monkeypatch.delenv("MKL_NUM_THREADS", raising=False)
    out = list(run_parallel(_environment, tasks, workers))
    assert sorted(t for t, _ in out) == tasks
    for _, (_, env, _) in out:
        assert env == {var: "1" for var in THREAD_VARIABLES}
    here = workers <= 1 or len(tasks) <= 1
    assert all((pid == os.getpid()) is here for _, (_, _, pid) in out)
    if here:
        assert [t for t, _ in out] == tasks
    assert os.environ["OMP_NUM_THREADS"] == "4" and "MKL_NUM_THREADS" not in os.environ
