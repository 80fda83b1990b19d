"""The process pool every parallel command uses: one worker per task at most, workers
that die with their parent, and a stop that loses nothing that had finished."""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager

from climbot.runtime import interrupts

THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
"""Set to 1 wherever a task runs: the workers are the parallelism, and a solve's record
(its `threads`) is the same whichever process solved it."""


def _init_worker() -> None:
    os.environ.update({var: "1" for var in THREAD_VARIABLES})
    interrupts.die_with_parent()


@contextmanager
def worker_environment():
    """Run a task in this process as a worker would: THREAD_VARIABLES at 1 for the
    block's duration, restored after it."""
    saved = {var: os.environ.get(var) for var in THREAD_VARIABLES}
    os.environ.update({var: "1" for var in THREAD_VARIABLES})
    try:
        yield
    finally:
        for var, value in saved.items():
            if value is None:
                os.environ.pop(var, None)
            else:
                os.environ[var] = value


def run_parallel(fn, tasks: list, workers: int):
    """Yield (task, fn(task)) in the order they finish, on min(workers, len(tasks))
    forked processes; with one worker or one task, in this process, in order, each
    under `worker_environment` (so a task's result does not depend on where it ran).

    On any exception, an interrupt, or the caller leaving the loop, the workers are
    terminated at once and the pending tasks cancelled; what was yielded stays yielded.
    """
    if not tasks:
        return
    if workers <= 1 or len(tasks) <= 1:
        for task in tasks:
            with worker_environment():
                result = fn(task)
            yield task, result
        return
    pool = ProcessPoolExecutor(max_workers=min(workers, len(tasks)), initializer=_init_worker)
    try:
        futures = {pool.submit(fn, t): t for t in tasks}
        for fut in as_completed(futures):
            yield futures[fut], fut.result()
    except BaseException:
        manager = getattr(pool, "_executor_manager_thread", None)
        for proc in list(getattr(pool, "_processes", {}).values()):
            proc.terminate()  # a worker mid-solve would otherwise finish its queue first
        pool.shutdown(wait=False, cancel_futures=True)
        if manager is not None:
            # Python 3.11's exit hook wakes every manager thread still registered, through
            # a pipe the thread closed when it ended: an "Exception ignored" traceback on
            # the way out.  Let it end, and drop it, before the exception travels on.
            manager.join(timeout=5.0)
            del manager
        raise
    pool.shutdown()
