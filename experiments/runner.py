"""The experiment runner: a frozen config of terrains × planner grids × mission grids × seeds,
run on a process pool or a Dask cluster, into tidy rows in ``results/NAME/runs.sqlite``
(exported to ``runs.csv`` when it ends).

One run is one mission (:func:`replan.mission.run_mission`) of one planner with one parameter
combination on one terrain with one seed; it gives one row per phase. A run that fails gives one
row with ``status == "failed"`` and the error, never no row. Re-running an experiment skips the
runs whose ``run_id`` is stored already, complete (resume), unless ``force``. Each run's rows
go into the database in one transaction as it finishes, so that concurrent runs into one
folder, a Ctrl-C, a killed worker or a crash lose no finished run (:mod:`experiments.store`);
a run whose worker died is retried on a new pool (:mod:`experiments.executors`).

Process pools use the ``spawn`` start method: a script that calls :func:`run` must guard its
entry point with ``if __name__ == "__main__":``.

This module holds the driver (:func:`run`) and the command-line helpers of the experiments
built on it; the rest lives beside it: :mod:`experiments.config` (what to run),
:mod:`experiments.worker` (one run), :mod:`experiments.store` (``runs.sqlite``),
:mod:`experiments.executors` (where runs execute) and :mod:`experiments.analysis` (tables of
the rows).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import re
import sys
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from experiments.cli_vehicle import add_vehicle_option, resolve_profile, vehicle_from_args
from experiments.config import ExperimentConfig, vehicle_digest
from experiments.executors import check_workers, execute, interrupt_once_then_stop
from experiments.store import commit_runs, export_runs, git_revision, load_runs, prune_runs
from experiments.worker import lost_worker_rows
from replan.errors import DEFAULT_PROFILE
from replan.validation import Integer, arg_type, seed_arg
from replan.vehicle import TRI_TON, Vehicle

__all__ = [
    "Interrupted",
    "add_executor_arguments",
    "add_profile_argument",
    "executor_from_args",
    "experiment_command",
    "failed_runs",
    "report_failures",
    "run",
    "run_from_args",
    "with_vehicle",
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
        f"{n_runs} runs are reused from the results store, {why}; run with force=True (--force) if "
        "the planners or the mission changed since",
        stacklevel=3,
    )


class Interrupted(KeyboardInterrupt):
    """:func:`run` stopped by a Ctrl-C: the runs finished before it are saved.

    Attributes
    ----------
    folder : Path
        The results folder.
    saved : int
        Runs finished (and saved) before the interruption.
    remaining : int
        Runs of the experiment not done.
    """

    def __init__(self, folder: Path, saved: int, remaining: int):
        self.folder, self.saved, self.remaining = folder, saved, remaining
        done = (
            f"the {saved} runs finished before it are saved in {folder}"
            if saved
            else "no run had finished"
        )
        super().__init__(
            f"interrupted: {done}; {remaining} runs are not done (run the same command again "
            "to resume)"
        )


class _Saver:
    """Rows waiting to go into the store: each run's are committed (one transaction, whose
    cost does not grow with the store) as soon as it finishes, so that even a SIGKILL of this
    process loses no run reported finished."""

    def __init__(self, folder: Path):
        self.folder = folder
        self.rows: list[dict] = []
        self.lost: list[dict] = []

    def flush(self) -> None:
        if self.rows or self.lost:
            commit_runs(self.folder, self.rows, if_absent=self.lost)
            self.rows, self.lost = [], []  # only once they are in


def run(
    config: ExperimentConfig,
    executor: Any = None,
    force: bool = False,
    out_dir: Path = Path("results"),
    progress: bool = True,
    retry_failed: bool = False,
    retries: int = 2,
) -> pd.DataFrame:
    """Run an experiment (the runs not done yet) and return all its rows.

    Each run's rows go into ``out_dir/NAME/runs.sqlite`` in one transaction as it finishes:
    runs of other processes into the same folder are kept
    (:func:`experiments.store.commit_runs`); ``runs.csv`` is exported when it ends. A run's
    old rows are replaced only once its new ones are in, so an interrupted ``force`` loses
    nothing.

    Parameters
    ----------
    config : ExperimentConfig
    executor : None, "serial", int, concurrent.futures.Executor or distributed.Client
        None: a process pool with one process per core; an int: a process pool of that size;
        "serial": in this process. An executor or Client given is not shut down (nor are the
        runs of its dead workers retried).
    force : bool
        Run every run again (their old rows are replaced).
    out_dir : Path
        Rows go to ``out_dir/NAME/runs.sqlite`` (exported to ``runs.csv``, and ``runs.parquet``
        if pyarrow imports).
    progress : bool
        Show a progress bar over runs.
    retry_failed : bool
        Also run again the runs whose stored row says ``failed``.
    retries : int
        On a pool made here: how many more times a run whose worker died is tried (see
        :mod:`experiments.executors`); then it is a ``failed`` row ("worker lost"), or, if it
        has a result already (``force``), that result is kept and the run is listed in
        ``attrs["lost_runs"]`` of the frame returned.

    Returns
    -------
    DataFrame
        The experiment's rows, in the order of :meth:`ExperimentConfig.runs` and then phase,
        read back from the store (so fresh and resumed rows have the same types). Rows of
        other runs in the folder are kept but not returned; nor are incomplete runs'.

    Raises
    ------
    KeyError, ValueError
        See :meth:`ExperimentConfig.validate`; ValueError also when the results folder was
        written by an incompatible runner.
    Interrupted
        On a Ctrl-C (a KeyboardInterrupt): the pool is stopped at once, the finished runs'
        rows are saved first. A second Ctrl-C while that happens ends the process at once.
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
    stage_dir = folder / STAGE_DIR
    context = {
        "experiment": config.name,
        "git_revision": git_revision(),
        "stage_dir": str(stage_dir) if progress else None,
    }
    _warn_if_other_revision(existing, done & set(ids), context["git_revision"])

    saver = _Saver(folder)
    finished: set[str] = set()
    lost: list[str] = []
    interrupted = False
    bar = tqdm(
        total=len(specs),
        initial=len(specs) - len(todo),
        desc=config.name,
        unit="run",
        disable=not progress,
    )
    # a first Ctrl-C stops cleanly (the finished runs saved), a second one at once
    with interrupt_once_then_stop(), _stages_shown(bar, stage_dir if progress else None):
        try:
            if todo:
                with contextlib.closing(execute(executor, todo, context, retries)) as results:
                    for spec, result in results:
                        if isinstance(result, BaseException):
                            saver.lost.extend(lost_worker_rows(spec, result, context))
                            lost.append(spec.run_id)
                        else:
                            saver.rows.extend(result)
                        saver.flush()  # on disk before it is reported
                        finished.add(spec.run_id)
                        bar.update(1)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            bar.close()
            saver.flush()
            if finished:
                export_runs(folder)
    if interrupted:
        raise Interrupted(folder, len(finished), len(todo) - len(finished))
    frame = load_runs(folder, warn=False)
    if not len(frame):
        return frame
    frame = frame[frame["run_id"].isin(set(ids))]
    order = {run_id: k for k, run_id in enumerate(ids)}
    frame = frame.assign(_order=frame["run_id"].map(order), _row=np.arange(len(frame)))
    frame = (
        frame.sort_values(["_order", "_row"])
        .drop(columns=["_order", "_row"])
        .reset_index(drop=True)
    )
    kept = set(frame.loc[frame["status"] != "failed", "run_id"])
    frame.attrs["lost_runs"] = tuple(r for r in lost if r in kept)
    return frame


#: Beside ``runs.csv``: a file per running run naming its stage (:class:`experiments.worker.
#: _StageFile`), shown in the progress bar.
STAGE_DIR = ".stages"


@contextlib.contextmanager
def _stages_shown(bar, folder: Path | None, every_s: float = 1.0) -> Iterator[None]:
    """While the block runs, show in ``bar``'s postfix the stage of each running run (the
    files in ``folder``), refreshed every ``every_s``; the folder is emptied before and after."""
    if folder is None:
        yield
        return
    import shutil
    import threading

    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True, exist_ok=True)
    stop = threading.Event()

    def show() -> None:
        while not stop.wait(every_s):
            texts = []
            for path in sorted(folder.iterdir()):
                with contextlib.suppress(OSError):
                    texts.append(path.read_text())
            bar.set_postfix_str("; ".join(texts), refresh=True)

    thread = threading.Thread(target=show, name="stages", daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()
        shutil.rmtree(folder, ignore_errors=True)


def failed_runs(rows: pd.DataFrame) -> pd.DataFrame:
    """The ``failed`` rows of ``rows``, and the last row of each run in its ``lost_runs``
    (whose worker died this time; its older result kept), its error saying so."""
    if not len(rows) or "status" not in rows:
        return rows.iloc[:0]
    failed = rows[rows["status"] == "failed"]
    lost = rows.attrs.get("lost_runs", ())
    if lost:
        kept = rows[rows["run_id"].isin(set(lost))].groupby("run_id", sort=False).tail(1)
        kept = kept.assign(error="worker lost this time; its older result is kept")
        failed = pd.concat([failed, kept])
    return failed


# ----------------------------------------------------------------------------- command line


def add_profile_argument(parser: argparse.ArgumentParser, default: str = DEFAULT_PROFILE) -> None:
    """Add ``--profile``: the error profile the experiment's missions run in. Not given, it is
    None: :func:`experiments.cli_vehicle.resolve_profile` then takes the vehicle file's
    profile, else ``default``."""
    from replan.errors import PROFILES

    parser.add_argument(
        "--profile",
        choices=list(PROFILES),
        default=None,
        help=f"the world's errors (default: the vehicle file's [errors] profile, else {default})",
    )


def with_vehicle(config: ExperimentConfig, vehicle: Vehicle) -> ExperimentConfig:
    """``config`` flying ``vehicle``: unchanged for Tri-TON; for another vehicle, its runs
    fly it and go to a folder of their own, ``NAME-<vehicle>-<digest>``, so that the tables
    written beside ``runs.csv`` are never another vehicle's."""
    if vehicle == TRI_TON:
        return config
    if config.vehicle is not None and config.vehicle != vehicle:
        raise ValueError(
            f"experiment {config.name!r} flies vehicle {config.vehicle.name!r} already; "
            f"cannot fly {vehicle.name!r} instead"
        )
    slug = re.sub(r"[^a-z0-9]+", "_", vehicle.name.lower()).strip("_") or "vehicle"
    name = f"{config.name}-{slug}-{vehicle_digest(vehicle)[:8]}"
    return dataclasses.replace(config, name=name, vehicle=vehicle)


def with_terrains(config: ExperimentConfig, terrains: Sequence[str] | None) -> ExperimentConfig:
    """``config`` on ``terrains`` instead of its own (e.g. the field sites); unchanged for
    None or its own. Other terrains go to a folder of their own, ``NAME-<terrains>``, so that
    the committed tables beside ``runs.csv`` are never replaced by another set's."""
    if not terrains or tuple(terrains) == tuple(config.terrains):
        return config
    name = f"{config.name}-{'-'.join(terrains)}"
    return dataclasses.replace(config, name=name, terrains=tuple(terrains))


def with_survey_altitude(config: ExperimentConfig, altitude_m: float | None) -> ExperimentConfig:
    """``config`` with its survey flown at ``altitude_m`` (the field sites at sea need 3 m: a
    2 m survey's drift brings it into their rocks); unchanged for None or its own. Into a
    folder of its own, ``NAME-survey<altitude>m``."""
    if altitude_m is None or altitude_m == config.mission.survey_altitude_m:
        return config
    mission = config.mission.replace(survey_altitude_m=float(altitude_m))
    return dataclasses.replace(config, name=f"{config.name}-survey{altitude_m:g}m", mission=mission)


#: ``--workers`` and ``--dask-local``: at least one process, at most a large cluster's worth.
WORKERS = Integer(1, 4096)


def add_executor_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--force``, ``--retry-failed``, ``--prune``, ``--workers``, ``--serial``,
    ``--dask-local`` and ``--scheduler`` and ``--out`` to an experiment's parser."""
    parser.add_argument("--force", action="store_true", help="run again the runs done already")
    parser.add_argument("--retry-failed", action="store_true", help="run failed runs again")
    parser.add_argument(
        "--prune",
        action="store_true",
        help="afterwards, drop from runs.csv the runs of other configurations (not with --quick)",
    )
    parser.add_argument("--out", type=Path, default=Path("results"), help="results root")
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "--workers",
        type=arg_type(WORKERS, "workers"),
        metavar="N",
        help=f"process pool of N, {WORKERS.describe()} (all cores)",
    )
    group.add_argument("--serial", action="store_true", help="run in this process")
    group.add_argument(
        "--dask-local",
        type=arg_type(WORKERS, "dask_local"),
        metavar="N",
        help=f"a Dask LocalCluster of N single-thread workers, {WORKERS.describe()}",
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
            check_workers(args.dask_local, "--dask-local")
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
    if not args.force:
        stored = load_runs(Path(args.out) / config.name, warn=False)
        done = set(stored["run_id"]) if len(stored) else set()
        reused = len(done & {r.run_id for r in config.runs()})
        if reused:
            print(
                f"{reused} of {len(config.runs())} runs were done already in "
                f"{Path(args.out) / config.name} and are reused, not run again (--force runs "
                "them again)"
            )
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


#: Columns that list a failed run when an experiment names none.
FAILED_COLUMNS = ("terrain", "planner", "params", "mission_params", "seed", "error")


def report_failures(rows: pd.DataFrame, columns: Sequence[str] = ()) -> int:
    """Print the failed runs of ``rows`` (:func:`failed_runs`; their ``columns``, by default
    those of :data:`FAILED_COLUMNS` present); return how many there are."""
    failed = failed_runs(rows)
    if len(failed):
        if "error" in failed and "notes" in failed:  # a plan that failed says why in its notes
            error = failed["error"].fillna("").astype(str)
            failed = failed.assign(error=error.where(error != "", failed["notes"]))
        shown = [c for c in (columns or FAILED_COLUMNS) if c in failed.columns]
        print(f"\n{len(failed)} failed runs:\n{failed[shown].to_string(index=False)}")
    return len(failed)


def experiment_command(
    argv: Sequence[str] | None,
    *,
    name: str,
    description: str,
    quick_help: str,
    config: Callable[[argparse.Namespace], ExperimentConfig],
    report: Callable[[pd.DataFrame, Path, bool, float], Sequence[str]],
    seeds: Sequence[int] | None = None,
    profile: str = DEFAULT_PROFILE,
    failed_columns: Sequence[str] = (),
) -> int:
    """The ``main(argv)`` of an experiment on the runner: parse the options, run, report.

    The options are ``--quick``, ``--terrains`` (:func:`with_terrains`), ``--survey-altitude``
    (:func:`with_survey_altitude`), ``--seeds`` (when
    ``seeds``, the default ones, is given),
    ``--profile`` (an explicit one, else the vehicle file's, else ``profile``), ``--vehicle``
    (:func:`experiments.cli_vehicle.add_vehicle_option`; a vehicle other than Tri-TON runs
    into a folder of its own, :func:`with_vehicle`) and those of
    :func:`add_executor_arguments`. The experiment ``config(args)`` is run by
    :func:`run_from_args`, then ``report(rows, folder, quick, wall_s)`` writes its outputs into
    ``folder`` (``--out/NAME``, or :func:`with_vehicle`'s folder;
    with ``quick``, under names of their own: :func:`experiments.store.quick_name`), prints
    what it found and returns the names of the files it wrote. The failed runs are printed
    (their ``failed_columns``, or :data:`FAILED_COLUMNS`), and a last line says what was
    written.

    Returns
    -------
    int
        0; 1 if any run failed (they are listed); 130 when interrupted (Ctrl-C: the runs
        finished are saved, and nothing is reported).
    """
    parser = argparse.ArgumentParser(prog=f"replan experiment {name}", description=description)
    parser.add_argument("--quick", action="store_true", help=quick_help)
    parser.add_argument(
        "--terrains",
        nargs="+",
        metavar="TERRAIN",
        help="run on these terrains instead (e.g. field50 field100; `replan terrains`); the "
        "runs and tables go to NAME-TERRAINS/",
    )
    parser.add_argument(
        "--survey-altitude",
        type=float,
        metavar="M",
        help="fly the initial survey at this altitude (at sea the field sites need 3); the runs "
        "and tables go to NAME-surveyMm/",
    )
    if seeds is not None:
        parser.add_argument(
            "--seeds", type=seed_arg("seeds"), nargs="+", help=f"seeds (default {seeds})"
        )
    add_profile_argument(parser, profile)
    add_vehicle_option(parser)
    add_executor_arguments(parser)
    args = parser.parse_args(argv)
    if args.prune and args.quick:
        parser.error(
            "--prune keeps only this configuration's runs: with --quick it would drop the full runs"
        )
    vehicle = vehicle_from_args(args)
    args.profile = resolve_profile(args.profile, vehicle, profile)
    base = config(args)
    cfg = with_terrains(base, args.terrains)
    cfg = with_vehicle(with_survey_altitude(cfg, args.survey_altitude), vehicle.vehicle)
    try:
        rows, wall_s = run_from_args(cfg, args)
    except Interrupted as stop:
        print(f"\n{stop}", file=sys.stderr)
        return 130
    folder = args.out / (name if cfg is base else cfg.name)
    if args.prune:
        dropped = prune_runs(folder, {r.run_id for r in cfg.runs()})
        print(f"pruned {dropped} runs of other configurations from {folder}")
    if len(rows) and (rows["status"] == "failed").all():  # nothing to tabulate: say why
        report_failures(rows, failed_columns)
        print(
            f"\nevery one of the {len(cfg.runs())} runs failed; no table written", file=sys.stderr
        )
        return 1
    written = report(rows, folder, args.quick, wall_s)
    n_failed = report_failures(rows, failed_columns)
    print(
        f"\n{len(cfg.runs())} runs in {wall_s:.0f} s; wrote {folder}/runs.csv, {', '.join(written)}"
    )
    return 1 if n_failed else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit("experiments.runner is a library; run `replan experiment NAME`")
