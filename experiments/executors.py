"""Where runs execute: in this process, on a process pool (``spawn``) or on a Dask cluster.

:func:`execute` runs a list of runs and yields each one's rows as it finishes. On a process pool
it makes itself (``executor`` None or an int), it survives dead workers: a worker killed (by the
out-of-memory killer, a crash in native code) breaks the pool, and the runs the pool had not
finished are run again on a new one. The runs that were running when a pool died are retried
one at a time, after the others, so that a run that kills its worker every time takes no other
run with it; after ``retries`` more deaths it is given up (a :class:`WorkerLost`). It stops at
once on ``KeyboardInterrupt`` (or when the consumer closes it): pending runs are cancelled and
the pool's processes terminated, never waited for.

Workers ignore SIGINT (a Ctrl-C reaches the whole process group): the main process decides
how to stop them. Tasks are module-level functions, so that a pool or Dask worker can unpickle
them by name.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import shutil
import signal
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator, Mapping
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

from experiments import worker
from experiments.config import RunSpec

__all__ = [
    "WorkerLost",
    "execute",
    "hard_stop_on_interrupt",
    "interrupt_once_then_stop",
    "make_pool",
    "submit_all",
]

#: Processes of the pools :func:`execute` has running, for :func:`hard_stop_on_interrupt`.
_LIVE_PROCESSES: dict[int, multiprocessing.process.BaseProcess] = {}


class WorkerLost(RuntimeError):
    """A run's worker process died before it returned (killed, or crashed in native code)."""


def _is_dask(executor: Any) -> bool:
    return type(executor).__module__.split(".")[0] == "distributed"


#: How often a pool worker looks whether the process that started it is still there, seconds.
PARENT_WATCH_S = 1.0


def _watch_parent(parent: int) -> None:
    """End this worker once its parent is gone (it is then another process's child): a main
    process killed by SIGKILL, an out-of-memory kill or a container stop leaves no worker
    running on, holding its memory, for good."""
    while True:
        time.sleep(PARENT_WATCH_S)
        if os.getppid() != parent:
            os._exit(1)


def _init_worker(initializer: Callable | None, initargs: tuple) -> None:
    """A pool worker's start: Ctrl-C is the main process's business, a watch on the parent
    (:func:`_watch_parent`), then ``initializer``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(
        target=_watch_parent, args=(os.getppid(),), name="watch-parent", daemon=True
    ).start()
    if initializer is not None:
        initializer(*initargs)


def make_pool(
    workers: int, initializer: Callable | None = None, initargs: tuple = ()
) -> ProcessPoolExecutor:
    """A ``spawn`` process pool of ``workers`` processes that ignore SIGINT."""
    return ProcessPoolExecutor(
        workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_init_worker,
        initargs=(initializer, initargs),
    )


def _run_marked(spec: RunSpec, context: Mapping[str, Any], marker: str) -> list[dict]:
    """:func:`experiments.worker.execute_run`, leaving ``marker`` behind when it starts (so
    that the runs a dead pool was running can be told from those it had not started)."""
    Path(marker).touch()
    return worker.execute_run(spec, context)


def _kill_live_processes() -> None:
    for process in list(_LIVE_PROCESSES.values()):
        with contextlib.suppress(Exception):
            process.kill()


def _stop_now(signum=None, frame=None) -> None:  # pragma: no cover - in the subprocess tests
    """Kill the pools' processes and end this process (exit code 130)."""
    _kill_live_processes()
    os.write(2, b"\ninterrupted again: stopped at once\n")
    os._exit(130)


@contextlib.contextmanager
def _sigint_handler(handler: Callable) -> Iterator[None]:
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    try:
        previous = signal.signal(signal.SIGINT, handler)
    except ValueError:  # pragma: no cover - not the main interpreter
        yield
        return
    try:
        yield
    finally:
        signal.signal(
            signal.SIGINT, previous if previous is not None else signal.default_int_handler
        )


@contextlib.contextmanager
def interrupt_once_then_stop() -> Iterator[None]:
    """While the block runs, the first Ctrl-C (SIGINT) raises ``KeyboardInterrupt`` as usual,
    and from then on a Ctrl-C kills the pools' processes and ends this process at once (exit
    code 130): the second Ctrl-C does not wait for the first one's clean stop. The switch is
    made in the signal handler itself, so no second Ctrl-C can slip in between. Only in the
    main thread (elsewhere the block runs as it is)."""

    def first(signum, frame):
        signal.signal(signal.SIGINT, _stop_now)
        raise KeyboardInterrupt

    with _sigint_handler(first):
        yield


@contextlib.contextmanager
def hard_stop_on_interrupt() -> Iterator[None]:
    """While the block runs, a Ctrl-C (SIGINT) kills the pools' processes and ends this process
    at once (exit code 130): the second Ctrl-C, while the first one is being handled. Only in
    the main thread (elsewhere the block runs as it is)."""
    with _sigint_handler(_stop_now):
        yield


def _abort(pool: ProcessPoolExecutor, processes: list) -> None:
    """Stop a pool now: cancel what has not started, terminate the processes, never wait on a
    run (``shutdown(wait=True)`` would wait for the running ones, for good if one hangs)."""
    with hard_stop_on_interrupt():
        every = processes + list((pool._processes or {}).values())
        processes = list({id(p): p for p in every}.values())
        pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            with contextlib.suppress(Exception):
                process.terminate()
        for process in processes:
            with contextlib.suppress(Exception):
                process.join(timeout=3.0)
                if process.is_alive():
                    process.kill()
                    process.join(timeout=1.0)


def _pooled(
    workers: int, specs: list[RunSpec], context: Mapping[str, Any], retries: int
) -> Iterator[tuple[RunSpec, Any]]:
    """Run ``specs`` on process pools of up to ``workers``, a new pool after a dead one."""
    attempts: Counter[str] = Counter()  # deaths of a pool while the run was running on it
    pending = list(specs)
    markers = Path(tempfile.mkdtemp(prefix="replan-runs-"))
    generation = 0
    try:
        while pending:
            generation += 1
            fresh = [s for s in pending if not attempts[s.run_id]]
            # the suspects of an earlier death run one at a time, once the others are done,
            # the least suspect first
            suspects = sorted(pending, key=lambda s: attempts[s.run_id])
            batch, size = (fresh, workers) if fresh else (suspects, 1)
            waiting = [s for s in pending if s not in batch]
            marker = {s.run_id: markers / f"{s.run_id}.{generation}" for s in batch}
            lost: list[RunSpec] = []
            pool = make_pool(max(1, min(size, len(batch))))
            processes: list = []
            try:
                futures = {
                    pool.submit(_run_marked, s, context, str(marker[s.run_id])): s for s in batch
                }
                processes = list((pool._processes or {}).values())
                _LIVE_PROCESSES.update({id(p): p for p in processes})
                for future in as_completed(futures):
                    spec = futures[future]
                    try:
                        rows = future.result()
                    except BrokenProcessPool:
                        lost.append(spec)
                        continue
                    except (KeyboardInterrupt, GeneratorExit):
                        raise
                    except BaseException as exc:  # rows that do not unpickle, a SystemExit
                        yield spec, exc
                        continue
                    yield spec, rows
            except BaseException:
                _abort(pool, processes)
                raise
            else:
                if lost:
                    _abort(pool, processes)
                else:
                    pool.shutdown(wait=True)
            finally:
                for process in processes:
                    _LIVE_PROCESSES.pop(id(process), None)
            started = [s for s in lost if marker[s.run_id].exists()]
            for spec in started or lost:  # none marked: the pool died before any run began
                attempts[spec.run_id] += 1
            retry = []
            for spec in lost:
                if attempts[spec.run_id] > retries:
                    yield (
                        spec,
                        WorkerLost(
                            f"its worker process died {attempts[spec.run_id]} times (killed, "
                            "e.g. out of memory, or crashed)"
                        ),
                    )
                else:
                    retry.append(spec)
            order = {s.run_id: k for k, s in enumerate(specs)}
            pending = sorted(waiting + retry, key=lambda s: order[s.run_id])
    finally:
        shutil.rmtree(markers, ignore_errors=True)


def submit_all(
    executor: Any, specs: list[RunSpec], context: Mapping[str, Any]
) -> Iterator[tuple[list, Any]]:
    """Yield ``(specs of a finished task, its rows or the exception)`` as tasks finish, on an
    executor given (``"serial"``, a ``concurrent.futures`` Executor or a Dask Client): no
    retries, and pending tasks are cancelled when the consumer stops."""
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


def cores() -> int:
    """The cores this process may run on (its CPU affinity, else the machine's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not on Linux
        return os.cpu_count() or 1


#: How many local worker processes a core may carry: a run keeps a core busy and holds about
#: 0.4 GB, so more only queue for the cores and spend memory.
WORKERS_PER_CORE = 2


def check_workers(workers: int, option: str = "workers") -> int:
    """``workers`` if it is at most :data:`WORKERS_PER_CORE` per core of this machine, else a
    ``ValueError`` naming ``option`` (checked before any process starts)."""
    limit = WORKERS_PER_CORE * cores()
    if workers > limit:
        raise ValueError(
            f"{option}={workers}: this machine has {cores()} cores; ask for at most {limit} "
            f"local workers ({WORKERS_PER_CORE} per core: each run keeps a core busy and holds "
            "about 0.4 GB)"
        )
    return workers


def execute(
    executor: Any, specs: list[RunSpec], context: Mapping[str, Any], retries: int = 2
) -> Iterator[tuple[RunSpec, Any]]:
    """Yield ``(spec, its rows or the exception that lost it)`` as runs finish.

    ``executor`` None: a process pool with one process per core; an int: a process pool of
    that size (1: in this process); both retry the runs of dead workers (see the module's
    docstring). ``"serial"``, an Executor or a Dask Client given: as :func:`submit_all`.
    Close the generator (or let it raise) to stop: nothing is waited for.
    """
    if executor is None or (isinstance(executor, int) and not isinstance(executor, bool)):
        workers = max(1, min(check_workers(executor or cores()), len(specs)))
        if workers > 1:
            yield from _pooled(workers, specs, context, retries)
            return
        executor = "serial"
    for done, result in submit_all(executor, specs, context):
        for spec in done:
            yield spec, result
