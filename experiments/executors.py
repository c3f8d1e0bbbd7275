"""Where runs execute: in this process, on a process pool (``spawn``) or on a Dask cluster.

:func:`submit_all` submits :func:`experiments.worker.execute_run`, a module-level function, so
that a pool or Dask worker can unpickle it by name.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
from collections.abc import Iterator, Mapping
from concurrent.futures import Executor, ProcessPoolExecutor
from typing import Any

from experiments import worker
from experiments.config import RunSpec

__all__ = ["owned_executor", "submit_all"]


def _is_dask(executor: Any) -> bool:
    return type(executor).__module__.split(".")[0] == "distributed"


def submit_all(
    executor: Any, specs: list[RunSpec], context: Mapping[str, Any]
) -> Iterator[tuple[list, Any]]:
    """Yield ``(specs of a finished task, its rows or the exception)`` as tasks finish."""
    if executor == "serial":
        for spec in specs:
            yield [spec], worker.execute_run(spec, context)
        return
    if _is_dask(executor):
        from distributed import as_completed as dask_completed

        futures = {
            executor.submit(worker.execute_run, spec, context, pure=False): spec for spec in specs
        }
        waiting = dask_completed(futures)
    elif isinstance(executor, Executor):
        from concurrent.futures import as_completed

        futures = {executor.submit(worker.execute_run, spec, context): spec for spec in specs}
        waiting = as_completed(futures)
    else:
        raise TypeError(
            "executor must be None, 'serial', an int (processes), a concurrent.futures "
            f"Executor or a distributed Client; got {type(executor).__name__}"
        )
    try:
        for future in waiting:
            try:
                yield [futures[future]], future.result()
            except Exception as exc:  # a lost worker: the run is recorded as failed
                yield [futures[future]], exc
    finally:
        for future in futures:
            future.cancel()


@contextlib.contextmanager
def owned_executor(executor: Any, n_runs: int) -> Iterator[Any]:
    """The executor to use; a process pool made here is shut down here."""
    if executor is None or (isinstance(executor, int) and not isinstance(executor, bool)):
        workers = executor or os.cpu_count() or 1
        workers = max(1, min(workers, n_runs))
        if workers == 1:
            yield "serial"
            return
        pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))
        try:
            yield pool
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        return
    yield executor
