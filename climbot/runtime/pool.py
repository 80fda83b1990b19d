"""The process pool every parallel command uses: one worker per task at most, workers
that die with their parent, and a stop that loses nothing that had finished.

Inside `on_dask(client)`, the same calls send their tasks to a Dask distributed
cluster instead (`--scheduler tcp://host:port` on optimise, plan, pareto and design).
The tasks and their results are the same plain data either way, so a record does not
depend on where it was solved.  `climbot sweep` keeps its own Dask path, which also
reports the points that a lost worker's retry started again."""

from __future__ import annotations

import math
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from contextvars import ContextVar

from climbot.runtime import interrupts
from climbot.runtime.errors import InputError, SolveFailed

_CLIENT: ContextVar = ContextVar("climbot_dask_client", default=None)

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


def connect(scheduler: str, timeout: float | None = None):
    """A Dask client of the scheduler at `scheduler` (tcp://host:port), waiting at most
    `timeout` seconds for it (default: $CLIMBOT_DASK_TIMEOUT, else 10).

    Raises:
        InputError: `distributed` is not installed (with the install command), or the
            scheduler does not answer within `timeout` seconds.
    """
    if timeout is None:
        text = os.environ.get("CLIMBOT_DASK_TIMEOUT", "10")
        try:
            timeout = float(text)
        except ValueError:
            timeout = math.nan
        if not (math.isfinite(timeout) and timeout > 0):
            raise InputError(f"CLIMBOT_DASK_TIMEOUT = {text!r} is invalid: give the "
                             f"seconds to wait for a scheduler, > 0 (default 10)")
    try:
        from distributed import Client
    except ImportError:
        raise InputError("--scheduler needs Dask's distributed package: pip install "
                         "'climbot[dask]' (or run without --scheduler on a local pool)"
                         ) from None
    try:
        return Client(scheduler, timeout=f"{timeout}s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise InputError(f"--scheduler {scheduler}: no Dask scheduler answered within "
                         f"{timeout:g} s ({type(exc).__name__}); give the address of a "
                         f"running one, tcp://host:port") from None


@contextmanager
def on_dask(client):
    """Inside the block, `run_parallel` sends every task to the Dask `client` (a
    `distributed.Client`; None: the local pool, as outside the block)."""
    token = _CLIENT.set(client)
    try:
        yield client
    finally:
        _CLIENT.reset(token)


def dask_client():
    """The Dask client `run_parallel` uses here (None: the local pool)."""
    return _CLIENT.get()


def concurrency(workers: int) -> int:
    """Tasks `run_parallel` runs at once: `workers`, or on Dask the cluster's threads
    (for the progress's ETA)."""
    client = _CLIENT.get()
    if client is None:
        return workers
    return max(1, sum(client.nthreads().values()))


def _on_dask_worker(fn, task):
    for var in THREAD_VARIABLES:  # a Dask worker's process: 1 unless its owner chose
        os.environ.setdefault(var, "1")
    return fn(task)


def _run_dask(client, fn, tasks: list):
    """run_parallel on a Dask cluster: each task one future, yielded as it finishes."""
    from distributed import KilledWorker
    from distributed import as_completed as dask_completed
    futures = {client.submit(_on_dask_worker, fn, t, pure=False): i
               for i, t in enumerate(tasks)}
    try:
        for fut in dask_completed(list(futures)):
            try:
                result = fut.result()
            except KilledWorker as exc:
                raise SolveFailed(f"Dask lost every worker that ran one of these tasks "
                                  f"({exc}); what had finished is kept, and the same "
                                  f"command resumes") from None
            yield tasks[futures[fut]], result
    except BaseException:
        client.cancel(list(futures))
        raise


def run_parallel(fn, tasks: list, workers: int):
    """Yield (task, fn(task)) in the order they finish, on min(workers, len(tasks))
    forked processes; with one worker or one task, in this process, in order, each
    under `worker_environment` (so a task's result does not depend on where it ran).
    Inside `on_dask`, every task goes to the Dask cluster instead, whatever `workers`.

    On any exception, an interrupt, or the caller leaving the loop, the workers are
    terminated at once and the pending tasks cancelled; what was yielded stays yielded.
    """
    if not tasks:
        return
    client = _CLIENT.get()
    if client is not None:
        yield from _run_dask(client, fn, tasks)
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
