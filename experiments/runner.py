"""The experiment runner: a frozen config of terrains × planner grids × mission grids × seeds,
run on a process pool or a Dask cluster, into tidy rows in ``results/NAME/runs.csv``.

One run is one mission (:func:`replan.mission.run_mission`) of one planner with one parameter
combination on one terrain with one seed; it gives one row per phase. A run that fails gives one
row with ``status == "failed"`` and the error, never no row. Re-running an experiment skips the
runs whose ``run_id`` is in ``runs.csv`` already (resume), unless ``force``.

Process pools use the ``spawn`` start method: a script that calls :func:`run` must guard its
entry point with ``if __name__ == "__main__":``.

This module holds the driver (:func:`run`) and the command-line helpers of the experiments
built on it; the rest lives beside it: :mod:`experiments.config` (what to run),
:mod:`experiments.worker` (one run), :mod:`experiments.store` (``runs.csv``),
:mod:`experiments.executors` (where runs execute) and :mod:`experiments.analysis` (tables of
the rows).
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from experiments.config import ExperimentConfig
from experiments.executors import owned_executor, submit_all
from experiments.store import git_revision, load_runs, ordered_columns, write_runs
from experiments.worker import lost_worker_rows

__all__ = [
    "add_executor_arguments",
    "add_profile_argument",
    "executor_from_args",
    "experiment_command",
    "run",
    "run_from_args",
]


# ----------------------------------------------------------------------------- run


def _warn_if_other_revision(existing: pd.DataFrame, reused: set[str], revision: str) -> None:
    """Resume keys on the run's spec, not on the code: say when reused rows are older code's."""
    if not reused or not revision:
        return
    rows = existing[existing["run_id"].isin(reused)]
    n_runs = rows["run_id"].nunique()
    others = sorted(set(rows["git_revision"]) - {revision})
    if others:
        why = f"some made at another git revision ({', '.join(others)}; now {revision})"
    elif revision.endswith("-dirty"):
        why = f"made with uncommitted changes ({revision}), which resume cannot tell apart"
    else:
        return
    warnings.warn(
        f"{n_runs} runs are reused from runs.csv, {why}; run with force=True (--force) if "
        "the planners or the mission changed since",
        stacklevel=3,
    )


def run(
    config: ExperimentConfig,
    executor: Any = None,
    force: bool = False,
    out_dir: Path = Path("results"),
    progress: bool = True,
    retry_failed: bool = False,
) -> pd.DataFrame:
    """Run an experiment (the runs not done yet) and return all its rows.

    Parameters
    ----------
    config : ExperimentConfig
    executor : None, "serial", int, concurrent.futures.Executor or distributed.Client
        None: a process pool with one process per core; an int: a process pool of that size;
        "serial": in this process. An executor or Client given is not shut down.
    force : bool
        Run every run again (their old rows are replaced).
    out_dir : Path
        Rows go to ``out_dir/NAME/runs.csv`` (and ``runs.parquet`` if pyarrow imports).
    progress : bool
        Show a progress bar over runs.
    retry_failed : bool
        Also run again the runs whose stored row says ``failed``.

    Returns
    -------
    DataFrame
        The experiment's rows, in the order of :meth:`ExperimentConfig.runs` and then phase,
        read back from ``runs.csv`` (so fresh and resumed rows have the same types). Rows of
        other runs in the file are kept in it but not returned.

    Raises
    ------
    KeyError, ValueError
        See :meth:`ExperimentConfig.validate`; ValueError also when the results folder was
        written by an incompatible runner.
    """
    from tqdm.auto import tqdm

    config.validate()
    folder = Path(out_dir) / config.name
    existing = load_runs(folder)
    specs = config.runs()
    ids = [s.run_id for s in specs]
    if len(set(ids)) != len(ids):
        raise ValueError(f"experiment {config.name!r} lists the same run twice")
    if force:
        done: set[str] = set()
    elif retry_failed and len(existing):
        done = set(existing.loc[existing["status"] != "failed", "run_id"])
    else:
        done = set(existing["run_id"]) if len(existing) else set()
    todo = [s for s in specs if s.run_id not in done]
    context = {"experiment": config.name, "git_revision": git_revision()}
    _warn_if_other_revision(existing, done & set(ids), context["git_revision"])
    redo = {s.run_id for s in todo}
    kept = existing[~existing["run_id"].isin(redo)] if len(existing) else existing

    new_rows: list[dict] = []
    last_write = time.monotonic()

    def flush() -> None:
        parts = [f for f in (kept, pd.DataFrame(new_rows)) if len(f)]
        frame = pd.concat(parts, ignore_index=True)
        write_runs(ordered_columns(frame), folder)

    bar = tqdm(
        total=len(specs),
        initial=len(specs) - len(todo),
        desc=config.name,
        unit="run",
        disable=not progress,
    )
    try:
        if todo:
            with owned_executor(executor, len(todo)) as ex:
                for done_specs, result in submit_all(ex, todo, context):
                    if isinstance(result, BaseException):
                        result = [
                            r for s in done_specs for r in lost_worker_rows(s, result, context)
                        ]
                    new_rows.extend(result)
                    bar.update(len(done_specs))
                    if time.monotonic() - last_write > 5.0:
                        flush()
                        last_write = time.monotonic()
    finally:
        bar.close()
        if new_rows:
            flush()
    frame = load_runs(folder)
    if not len(frame):
        return frame
    frame = frame[frame["run_id"].isin(set(ids))]
    order = {run_id: k for k, run_id in enumerate(ids)}
    frame = frame.assign(_order=frame["run_id"].map(order), _row=np.arange(len(frame)))
    return (
        frame.sort_values(["_order", "_row"])
        .drop(columns=["_order", "_row"])
        .reset_index(drop=True)
    )


# ----------------------------------------------------------------------------- command line


def add_profile_argument(parser: argparse.ArgumentParser, default: str = "sea") -> None:
    """Add ``--profile``: the error profile the experiment's missions run in."""
    from replan.errors import PROFILES

    parser.add_argument(
        "--profile",
        choices=list(PROFILES),
        default=default,
        help=f"the world's errors (default {default})",
    )


def add_executor_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--force``, ``--retry-failed``, ``--workers``, ``--serial``, ``--dask-local`` and
    ``--scheduler`` and ``--out`` to an experiment's parser."""
    parser.add_argument("--force", action="store_true", help="run again the runs done already")
    parser.add_argument("--retry-failed", action="store_true", help="run failed runs again")
    parser.add_argument("--out", type=Path, default=Path("results"), help="results root")
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--workers", type=int, metavar="N", help="process pool of N (all cores)")
    group.add_argument("--serial", action="store_true", help="run in this process")
    group.add_argument(
        "--dask-local", type=int, metavar="N", help="a Dask LocalCluster of N single-thread workers"
    )
    group.add_argument("--scheduler", metavar="URL", help="a Dask scheduler, tcp://host:8786")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


@contextlib.contextmanager
def executor_from_args(args: argparse.Namespace) -> Iterator[Any]:
    """The executor chosen by :func:`add_executor_arguments`'s options (closed on exit)."""
    if getattr(args, "serial", False):
        yield "serial"
    elif getattr(args, "dask_local", None) or getattr(args, "scheduler", None):
        try:
            from distributed import Client, LocalCluster
        except ImportError as exc:  # pragma: no cover - it is a dependency
            raise ValueError("the Dask options need `pip install 'dask[distributed]'`") from exc
        if args.scheduler:
            with Client(args.scheduler) as client:
                yield client
        else:
            if args.dask_local < 1:
                raise ValueError(f"--dask-local needs at least 1 worker; got {args.dask_local}")
            with (
                LocalCluster(n_workers=args.dask_local, threads_per_worker=1) as cluster,
                Client(cluster) as client,
            ):
                yield client
    else:
        yield getattr(args, "workers", None)


def run_from_args(config: ExperimentConfig, args: argparse.Namespace) -> tuple[pd.DataFrame, float]:
    """:func:`run` with the executor and options of :func:`add_executor_arguments`; returns the
    rows and the wall-clock seconds it took."""
    clock = time.perf_counter()
    with executor_from_args(args) as executor:
        rows = run(
            config,
            executor=executor,
            force=args.force,
            out_dir=args.out,
            progress=not args.no_progress,
            retry_failed=args.retry_failed,
        )
    return rows, time.perf_counter() - clock


def experiment_command(
    argv: Sequence[str] | None,
    *,
    name: str,
    description: str,
    quick_help: str,
    config: Callable[[argparse.Namespace], ExperimentConfig],
    report: Callable[[pd.DataFrame, Path, bool, float], Sequence[str]],
    seeds: Sequence[int] | None = None,
    profile: str = "sea",
    failed_columns: Sequence[str] = (),
) -> int:
    """The ``main(argv)`` of an experiment on the runner: parse the options, run, report.

    The options are ``--quick``, ``--seeds`` (when ``seeds``, the default ones, is given),
    ``--profile`` (default ``profile``) and those of :func:`add_executor_arguments`. The
    experiment ``config(args)`` is run by :func:`run_from_args`, then
    ``report(rows, folder, quick, wall_s)`` writes its outputs into ``folder`` (``--out/NAME``),
    prints what it found and returns the names of the files it wrote. The failed runs are
    printed (their ``failed_columns``, when given), and a last line says what was written.
    """
    parser = argparse.ArgumentParser(prog=f"replan experiment {name}", description=description)
    parser.add_argument("--quick", action="store_true", help=quick_help)
    if seeds is not None:
        parser.add_argument("--seeds", type=int, nargs="+", help=f"seeds (default {seeds})")
    add_profile_argument(parser, profile)
    add_executor_arguments(parser)
    args = parser.parse_args(argv)
    cfg = config(args)
    rows, wall_s = run_from_args(cfg, args)
    folder = args.out / name
    written = report(rows, folder, args.quick, wall_s)
    if failed_columns:
        failed = rows.loc[rows["status"] == "failed", list(failed_columns)]
        if len(failed):
            print(f"\n{len(failed)} failed runs:\n{failed.to_string(index=False)}")
    print(
        f"\n{len(cfg.runs())} runs in {wall_s:.0f} s; wrote {folder}/runs.csv, {', '.join(written)}"
    )
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit("experiments.runner is a library; run `replan experiment NAME`")
