"""The experiment runner: a frozen config of terrains × planner grids × mission grids × seeds,
run on a process pool or a Dask cluster, into tidy rows in ``results/NAME/runs.csv``.

One run is one mission (:func:`replan.mission.run_mission`) of one planner with one parameter
combination on one terrain with one seed; it gives one row per phase. A run that fails gives one
row with ``status == "failed"`` and the error, never no row. Re-running an experiment skips the
runs whose ``run_id`` is in ``runs.csv`` already (resume), unless ``force``.

Process pools use the ``spawn`` start method: a script that calls :func:`run` must guard its
entry point with ``if __name__ == "__main__":``.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import hashlib
import importlib.metadata
import itertools
import json
import math
import multiprocessing
import os
import platform
import socket
import subprocess
import sys
import time
import warnings
from collections import OrderedDict
from collections.abc import Iterator, Mapping, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from replan.mission import MissionConfig

__all__ = [
    "DEFAULT_METRICS",
    "FORMAT_VERSION",
    "ExperimentConfig",
    "PlannerSpec",
    "RunSpec",
    "add_executor_arguments",
    "executor_from_args",
    "experiment_table",
    "final_phase",
    "format_table",
    "load_runs",
    "markdown",
    "pareto_front",
    "params_frame",
    "run",
    "timing_columns",
]

#: Version of the layout of ``runs.csv``; a folder written with another one is not appended to.
FORMAT_VERSION = 1

#: Metrics that :func:`experiment_table` summarises unless told otherwise.
DEFAULT_METRICS = ("coverage", "coverage_truth", "cost", "duration_s", "calc_time_s")

#: Packages whose versions every row records.
_VERSIONED = ("replan", "numpy", "scipy", "ortools", "highspy", "ompl", "cvxpy")

#: Columns read back from CSV as text (a hex run id can look like a number).
_TEXT_COLUMNS = (
    "run_id",
    "experiment",
    "terrain",
    "planner",
    "planner_name",
    "params",
    "params_all",
    "mission_params",
    "phase",
    "status",
    "error",
    "notes",
    "git_revision",
    "host",
    "python",
    "started_at",
) + tuple(f"version_{p}" for p in _VERSIONED)

#: MissionConfig fields that :func:`replan.mission.observe_initial` reads: runs that agree on
#: them (and on terrain and seed) share one survey and mesh.
_SURVEY_FIELDS = (
    "survey_altitude_m",
    "survey_pattern",
    "survey_overlap",
    "profile",
    "reconstruct",
    "criteria",
    "plan_on_truth",
)


# ----------------------------------------------------------------------------- configuration


def _freeze_grid(grid: Mapping[str, Sequence] | Sequence[tuple[str, Sequence]]) -> tuple:
    """A grid as a tuple of ``(name, tuple(values))``, in the given order."""
    items = grid.items() if isinstance(grid, Mapping) else grid
    frozen = []
    for name, values in items:
        if isinstance(values, str | bytes) or not isinstance(values, Sequence | range):
            raise ValueError(f"grid values of {name!r} must be a list of values; got {values!r}")
        frozen.append((str(name), tuple(values)))
    return tuple(frozen)


def _combinations(grid: tuple) -> list[tuple[tuple[str, Any], ...]]:
    """Every combination of a frozen grid, the last parameter varying fastest."""
    names = [name for name, _ in grid]
    return [
        tuple(zip(names, combo, strict=True)) for combo in itertools.product(*(v for _, v in grid))
    ]


@dataclass(frozen=True)
class PlannerSpec:
    """A registered planner and a grid over its parameters: every combination is one run.

    Attributes
    ----------
    name : str
        A name from :func:`planners.available`.
    grid : mapping of str to sequence
        Parameter name -> values to try; stored as a tuple of ``(name, tuple(values))``. The
        parameters not in it keep their defaults. Empty: one run with the defaults.
    label : str, optional
        How the planner appears in tables (default ``name``).
    """

    name: str
    grid: Mapping[str, Sequence] | tuple = field(default_factory=dict)
    label: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "grid", _freeze_grid(self.grid))
        if self.label is None:
            object.__setattr__(self, "label", self.name)

    def combinations(self) -> list[dict[str, Any]]:
        """The parameter combinations, in a deterministic order."""
        return [dict(c) for c in _combinations(self.grid)]


@dataclass(frozen=True)
class RunSpec:
    """One run: a planner with given parameters on a terrain with a seed.

    Attributes
    ----------
    terrain : str
    planner : str
        The registered name.
    label : str
        How the planner appears in tables.
    params : tuple of (str, value)
        The planner parameters set by the grid.
    mission_params : tuple of (str, value)
        The MissionConfig fields set by the mission grid.
    mission : MissionConfig
        The whole mission configuration (the experiment's, with ``mission_params`` applied).
    seed : int
    """

    terrain: str
    planner: str
    label: str
    params: tuple[tuple[str, Any], ...]
    mission_params: tuple[tuple[str, Any], ...]
    mission: MissionConfig
    seed: int

    @property
    def run_id(self) -> str:
        """A stable hash of everything that determines the run's result (and its label)."""
        spec = {
            "terrain": self.terrain,
            "planner": self.planner,
            "label": self.label,
            "params": dict(self.params),
            "mission": dataclasses.asdict(self.mission),
            "seed": self.seed,
        }
        return hashlib.sha256(_json(spec).encode()).hexdigest()[:16]

    @property
    def survey_key(self) -> str:
        """Runs with the same key share the same survey and mesh."""
        fields = {name: getattr(self.mission, name) for name in _SURVEY_FIELDS}
        return _json({"terrain": self.terrain, "seed": self.seed, "mission": fields})


@dataclass(frozen=True)
class ExperimentConfig:
    """An experiment: terrains × planners (with their grids) × mission grid × seeds.

    Attributes
    ----------
    name : str
        Results go to ``results/NAME/``.
    terrains : tuple of str
        Names from :func:`replan.terrain.available`.
    planners : tuple of PlannerSpec
    seeds : tuple of int
    mission : MissionConfig
        Mission options shared by every run.
    mission_grid : mapping of str to sequence
        Grid over MissionConfig fields (e.g. ``turn_weight_m_per_rad``); each combination is
        run with each planner combination. Stored as a tuple of ``(name, tuple(values))``.
    """

    name: str
    terrains: tuple[str, ...]
    planners: tuple[PlannerSpec, ...]
    seeds: tuple[int, ...] = (0,)
    mission: MissionConfig = field(default_factory=MissionConfig)
    mission_grid: Mapping[str, Sequence] | tuple = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.name or "/" in self.name or self.name.startswith("."):
            raise ValueError(f"an experiment name is a plain folder name; got {self.name!r}")
        terrains = (self.terrains,) if isinstance(self.terrains, str) else self.terrains
        object.__setattr__(self, "terrains", tuple(terrains))
        specs = (self.planners,) if isinstance(self.planners, PlannerSpec) else self.planners
        specs = tuple(PlannerSpec(s) if isinstance(s, str) else s for s in specs)
        object.__setattr__(self, "planners", specs)
        object.__setattr__(self, "seeds", tuple(int(s) for s in self.seeds))
        object.__setattr__(self, "mission_grid", _freeze_grid(self.mission_grid))

    def runs(self) -> list[RunSpec]:
        """Every run, ordered terrain, seed, mission combination, planner, planner combination
        (so that runs sharing a survey are neighbours)."""
        out = []
        for terrain, seed in itertools.product(self.terrains, self.seeds):
            for mission_params in _combinations(self.mission_grid):
                mission = dataclasses.replace(self.mission, **dict(mission_params))
                for spec in self.planners:
                    for params in _combinations(spec.grid):
                        out.append(
                            RunSpec(
                                terrain=terrain,
                                planner=spec.name,
                                label=spec.label,
                                params=params,
                                mission_params=mission_params,
                                mission=mission,
                                seed=seed,
                            )
                        )
        return out

    def validate(self) -> None:
        """Check names and grids before anything runs.

        Raises
        ------
        KeyError
            An unknown terrain, planner, planner parameter or MissionConfig field (the message
            lists the valid ones).
        ValueError
            An empty list of terrains, planners or seeds, an empty grid, or a parameter value
            its dataclass rejects.
        """
        import planners
        from replan import terrain as terrains

        for what, values in (("terrains", self.terrains), ("planners", self.planners)):
            if not values:
                raise ValueError(f"experiment {self.name!r} has no {what}")
        if not self.seeds:
            raise ValueError(f"experiment {self.name!r} has no seeds")
        known_terrains = terrains.available()
        for name in self.terrains:
            if name not in known_terrains:
                raise KeyError(
                    f"unknown terrain {name!r}; known terrains: {', '.join(known_terrains)}"
                )
        mission_fields = [f.name for f in dataclasses.fields(MissionConfig)]
        for name, values in self.mission_grid:
            if name not in mission_fields:
                raise KeyError(
                    f"MissionConfig has no field {name!r}; its fields: {', '.join(mission_fields)}"
                )
            if not values:
                raise ValueError(f"the mission grid of {name!r} is empty")
        for spec in self.planners:
            cls = planners.planner_class(spec.name)
            fields = [f.name for f in dataclasses.fields(cls.Params)]
            for name, values in spec.grid:
                if name not in fields:
                    raise KeyError(
                        f"planner {spec.name!r} has no parameter {name!r}; "
                        f"its parameters: {', '.join(fields)}"
                    )
                if not values:
                    raise ValueError(f"the grid of {spec.name!r} parameter {name!r} is empty")
            for params in spec.combinations():
                cls.Params(**params)  # a value the planner rejects fails here, not in a worker
        labels = {}
        for spec in self.planners:
            if labels.setdefault(spec.label, spec.name) != spec.name:
                raise ValueError(
                    f"label {spec.label!r} is used by planners {labels[spec.label]!r} and "
                    f"{spec.name!r}; give them distinct labels"
                )
        for mission_params in _combinations(self.mission_grid):
            dataclasses.replace(self.mission, **dict(mission_params))


# ----------------------------------------------------------------------------- the worker


def _json(value: Any) -> str:
    """Canonical JSON: sorted keys, numpy scalars as Python numbers, dataclasses as dicts."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), default=_json_default)


def _json_default(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return dataclasses.asdict(value)
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple | set | frozenset):
        return list(value)
    raise TypeError(f"cannot write {type(value).__name__} {value!r} as JSON")


#: Per-process caches of terrains and surveys, kept across runs and calls (a pool's or a Dask
#: worker's process lives across runs); small, since a survey holds a mesh and its images.
_TERRAINS: OrderedDict = OrderedDict()
_SURVEYS: OrderedDict = OrderedDict()
_CACHE_SIZE = 2


def _cached(cache: OrderedDict, key: Any, build) -> Any:
    if key in cache:
        cache.move_to_end(key)
        return cache[key]
    value = build()
    cache[key] = value
    while len(cache) > _CACHE_SIZE:
        cache.popitem(last=False)
    return value


def _versions() -> dict[str, str]:
    out = {}
    for package in _VERSIONED:
        try:
            out[f"version_{package}"] = importlib.metadata.version(package)
        except importlib.metadata.PackageNotFoundError:
            out[f"version_{package}"] = ""
    return out


def execute_run(spec: RunSpec, context: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Run one mission and return its rows (one per phase, or one ``failed`` row).

    Top-level so that process pools and Dask workers can pickle it. ``context`` holds the
    metadata fixed by the submitting process (experiment name, git revision).
    """
    import planners
    from replan import terrain as terrains
    from replan.mission import observe_initial, run_mission
    from replan.vehicle import TRI_TON

    base = _identity(spec, context)
    meta = {
        "format_version": FORMAT_VERSION,
        "git_revision": context.get("git_revision", ""),
        "host": socket.gethostname(),
        "python": platform.python_version(),
        "started_at": datetime.now(UTC).isoformat(timespec="seconds"),
    } | _versions()
    clock = time.perf_counter()
    try:
        terrain = _cached(
            _TERRAINS, (spec.terrain, spec.seed), lambda: terrains.load(spec.terrain, spec.seed)
        )
        onsite = _cached(
            _SURVEYS,
            spec.survey_key,
            lambda: observe_initial(terrain, TRI_TON, spec.mission, spec.seed),
        )
        planner = planners.make(spec.planner, **dict(spec.params))
        mission = run_mission(terrain, planner, TRI_TON, spec.mission, spec.seed, onsite=onsite)
        table = mission.table()
    except Exception as exc:  # a failing run is a row, and the experiment goes on
        row = base | {
            "phase": "",
            "status": "failed",
            "error": f"{type(exc).__name__}: {exc}",
            "notes": "",
            "params_all": "",
            "wall_s": time.perf_counter() - clock,
        }
        return [row | meta]
    wall_s = time.perf_counter() - clock
    rows = []
    for k, record in enumerate(table.to_dict("records")):
        record = {key: value for key, value in record.items() if key not in base}
        row = base | record
        if k == 0:
            notes, params_all = "", ""
        else:
            r = mission.rounds[k - 1]
            for stage, seconds in r.calc_stage_times_s.items():
                row[f"calc_{stage}_s"] = seconds
            for stage, seconds in r.plan.stage_times_s.items():
                name = f"calc_{stage}_s"
                row[name if name not in row else f"calc_plan_{stage}_s"] = seconds
            notes, params_all = "; ".join(r.plan.notes), _json(r.plan.params)
        rows.append(row | {"error": "", "notes": notes, "params_all": params_all})
    return [row | {"wall_s": wall_s} | meta for row in rows]


# ----------------------------------------------------------------------------- storage


def _git_revision() -> str:
    """HEAD of the repository holding this file, ``-dirty`` if tracked files changed."""
    here = Path(__file__).resolve().parent
    try:
        head = subprocess.run(
            ["git", "-C", str(here), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(here), "diff", "--quiet", "HEAD", "--"],
            capture_output=True,
            timeout=10,
        ).returncode
    except (OSError, subprocess.SubprocessError):
        return ""
    return head + ("-dirty" if dirty == 1 else "")


def load_runs(folder: Path) -> pd.DataFrame:
    """The rows in ``folder/runs.csv`` (an empty frame if there is none).

    Raises
    ------
    ValueError
        If the file was written with another :data:`FORMAT_VERSION`.
    """
    path = Path(folder) / "runs.csv"
    if not path.exists():
        return pd.DataFrame()
    try:
        header = pd.read_csv(path, nrows=0).columns
        frame = pd.read_csv(
            path,
            dtype={c: str for c in _TEXT_COLUMNS if c in header},
            keep_default_na=False,
            na_values={c: ["", "nan", "NaN"] for c in header if c not in _TEXT_COLUMNS},
        )
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path} is not a runs table of this runner: {exc}") from exc
    versions = set(frame["format_version"]) if "format_version" in frame else {"none"}
    if versions != {FORMAT_VERSION} and len(frame):
        raise ValueError(
            f"{path} was written by an incompatible runner (format version "
            f"{', '.join(map(str, sorted(versions, key=str)))}; this runner writes "
            f"{FORMAT_VERSION}); its rows are not mixed with new ones: move the folder away "
            f"or run with another experiment name"
        )
    return frame


def _write(frame: pd.DataFrame, folder: Path) -> None:
    """Write ``runs.csv`` (and ``runs.parquet`` when pyarrow imports), each atomically."""
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / "runs.csv.tmp"
    frame.to_csv(tmp, index=False)
    os.replace(tmp, folder / "runs.csv")
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return
    tmp = folder / "runs.parquet.tmp"
    frame.to_parquet(tmp, index=False)
    os.replace(tmp, folder / "runs.parquet")


def _ordered_columns(frame: pd.DataFrame) -> pd.DataFrame:
    """Identity first, then the mission's figures, stage times, status, metadata."""
    head = [
        "run_id",
        "experiment",
        "terrain",
        "planner",
        "planner_name",
        "params",
        "mission_params",
        "seed",
        "phase",
    ]
    tail = [
        "status",
        "error",
        "notes",
        "params_all",
        "wall_s",
        "format_version",
        "git_revision",
        "host",
        "python",
        "started_at",
    ] + [f"version_{p}" for p in _VERSIONED]
    cols = list(frame.columns)
    stages = [c for c in cols if c.startswith("calc_") and c != "calc_time_s"]
    middle = [c for c in cols if c not in head and c not in tail and c not in stages]
    return frame[[c for c in head if c in cols] + middle + stages + [c for c in tail if c in cols]]


# ----------------------------------------------------------------------------- executors


def _is_dask(executor: Any) -> bool:
    return type(executor).__module__.split(".")[0] == "distributed"


def _submit_all(executor: Any, specs: list[RunSpec], context: dict) -> Iterator[tuple[list, Any]]:
    """Yield ``(specs of a finished task, its rows or the exception)`` as tasks finish."""
    if executor == "serial":
        for spec in specs:
            yield [spec], execute_run(spec, context)
        return
    if _is_dask(executor):
        from distributed import as_completed as dask_completed

        futures = {executor.submit(execute_run, spec, context, pure=False): spec for spec in specs}
        waiting = dask_completed(futures)
    elif isinstance(executor, Executor):
        from concurrent.futures import as_completed

        futures = {executor.submit(execute_run, spec, context): spec for spec in specs}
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


def _identity(spec: RunSpec, context: Mapping[str, Any]) -> dict[str, Any]:
    """The columns that say which run a row belongs to."""
    return {
        "run_id": spec.run_id,
        "experiment": context["experiment"],
        "terrain": spec.terrain,
        "planner": spec.label,
        "planner_name": spec.planner,
        "params": _json(dict(spec.params)),
        "mission_params": _json(dict(spec.mission_params)),
        "seed": spec.seed,
    }


def provenance(rows: pd.DataFrame, wall_s: float | None) -> str:
    """One line for a results table: host, Python, git revision, runs, run time, wall clock."""
    first = rows.iloc[0]
    run_s = rows.groupby("run_id")["wall_s"].first().sum()
    wall = f", {wall_s:.0f} s wall clock for this invocation." if wall_s is not None else "."
    return (
        f"Host `{first['host']}`, Python {first['python']}, git `{first['git_revision']}`, "
        f"{rows['run_id'].nunique()} runs, {run_s:.0f} s of run time{wall}"
    )


def _failed_rows(spec: RunSpec, exc: BaseException, context: dict) -> list[dict]:
    return [
        _identity(spec, context)
        | {
            "phase": "",
            "status": "failed",
            "error": f"worker lost: {type(exc).__name__}: {exc}",
            "notes": "",
            "params_all": "",
            "format_version": FORMAT_VERSION,
            "git_revision": context.get("git_revision", ""),
        }
    ]


@contextlib.contextmanager
def _owned_executor(executor: Any, n_runs: int) -> Iterator[Any]:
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
    context = {"experiment": config.name, "git_revision": _git_revision()}
    _warn_if_other_revision(existing, done & set(ids), context["git_revision"])
    redo = {s.run_id for s in todo}
    kept = existing[~existing["run_id"].isin(redo)] if len(existing) else existing

    new_rows: list[dict] = []
    last_write = time.monotonic()

    def flush() -> None:
        parts = [f for f in (kept, pd.DataFrame(new_rows)) if len(f)]
        frame = pd.concat(parts, ignore_index=True)
        _write(_ordered_columns(frame), folder)

    bar = tqdm(
        total=len(specs),
        initial=len(specs) - len(todo),
        desc=config.name,
        unit="run",
        disable=not progress,
    )
    try:
        if todo:
            with _owned_executor(executor, len(todo)) as ex:
                for done_specs, result in _submit_all(ex, todo, context):
                    if isinstance(result, BaseException):
                        result = [r for s in done_specs for r in _failed_rows(s, result, context)]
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


# ----------------------------------------------------------------------------- analysis


def timing_columns(columns: Sequence[str]) -> list[str]:
    """The wall-clock columns among ``columns``: they differ between identical runs."""
    return [
        c
        for c in columns
        if (c.startswith("calc_") and c.endswith("_s")) or c in ("wall_s", "started_at")
    ]


def params_frame(rows: pd.DataFrame, column: str = "params") -> pd.DataFrame:
    """The JSON column ``column`` (``params``, ``mission_params``, ``params_all``) as one
    column per parameter, aligned with ``rows``."""
    parsed = [json.loads(v) if isinstance(v, str) and v else {} for v in rows[column]]
    return pd.DataFrame(parsed, index=rows.index)


def final_phase(rows: pd.DataFrame) -> pd.DataFrame:
    """The last phase of each run (its last row), and the failed runs' rows."""
    return rows.groupby("run_id", sort=False).tail(1)


def collided_runs(rows: pd.DataFrame) -> set[str]:
    """The run ids whose hull touched the true terrain in any phase."""
    if "collided" not in rows.columns:
        return set()
    flag = rows["collided"].astype(str).str.lower() == "true"
    return set(rows.loc[flag, "run_id"])


def experiment_table(
    rows: pd.DataFrame,
    metrics: Sequence[str] = DEFAULT_METRICS,
    by: Sequence[str] = ("terrain", "planner"),
) -> pd.DataFrame:
    """Mean and standard deviation over seeds of the final phase, per (terrain, planner).

    Parameters
    ----------
    rows : DataFrame
        Rows of :func:`run`.
    metrics : sequence of str
        Columns to summarise.
    by : sequence of str
        Grouping columns. A group may not mix parameter combinations: add ``"params"`` or
        ``"mission_params"`` to ``by`` for a grid.

    Returns
    -------
    DataFrame
        One row per group, in the order of first appearance: the ``by`` columns, ``runs``,
        ``failed`` (failed runs, left out of the statistics), ``collisions`` (runs whose hull
        touched the true terrain in any phase; they stay in the statistics, with what they
        imaged before stopping), and ``<metric>_mean``, ``<metric>_sd`` (sample sd, NaN for
        one run).
    """
    missing = [m for m in (*metrics, *by) if m not in rows.columns]
    if missing:
        raise KeyError(
            f"no column {', '.join(map(repr, missing))}; columns: {', '.join(rows.columns)}"
        )
    last = final_phase(rows)
    hit = collided_runs(rows)
    out = []
    for key, group in last.groupby(list(by), sort=False):
        for column in ("params", "mission_params"):
            if column not in by and column in group and group[column].nunique() > 1:
                raise ValueError(
                    f"group {key} mixes {group[column].nunique()} values of {column!r}; "
                    f"add {column!r} to `by`"
                )
        ok = group[group["status"] != "failed"]
        record = dict(zip(by, key if isinstance(key, tuple) else (key,), strict=True))
        record |= {
            "runs": len(group),
            "failed": len(group) - len(ok),
            "collisions": int(group["run_id"].isin(hit).sum()),
        }
        for m in metrics:
            values = pd.to_numeric(ok[m], errors="coerce")
            record[f"{m}_mean"] = float(values.mean()) if len(values) else math.nan
            record[f"{m}_sd"] = float(values.std(ddof=1)) if len(values) > 1 else math.nan
        out.append(record)
    return pd.DataFrame(out)


def format_table(
    table: pd.DataFrame, metrics: Sequence[str] = DEFAULT_METRICS, digits: int | Mapping = 3
) -> pd.DataFrame:
    """An :func:`experiment_table` with each metric as the text ``mean ± sd``.

    ``digits`` is one number of decimals or a mapping metric -> decimals (default 3).
    """
    keep = [c for c in table.columns if not c.endswith(("_mean", "_sd"))]
    out = table[keep].copy()
    for m in metrics:
        d = digits.get(m, 3) if isinstance(digits, Mapping) else digits
        mean, sd = table[f"{m}_mean"], table[f"{m}_sd"]
        out[m] = [
            "—" if pd.isna(a) else (f"{a:.{d}f}" if pd.isna(b) else f"{a:.{d}f} ± {b:.{d}f}")
            for a, b in zip(mean, sd, strict=True)
        ]
    return out


def markdown(frame: pd.DataFrame) -> str:
    """A frame as a GitHub markdown table (no dependency on ``tabulate``)."""
    cols = [str(c) for c in frame.columns]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in frame.itertuples(index=False):
        cells = ["" if (isinstance(v, float) and math.isnan(v)) else str(v) for v in row]
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return "\n".join(lines) + "\n"


def pareto_front(df: pd.DataFrame, x: str = "cost", y: str = "coverage_truth") -> np.ndarray:
    """The points no other point dominates, minimising ``x`` and maximising ``y``.

    A point is dominated by another with ``x`` no larger and ``y`` no smaller, one of them
    strictly. Identical points do not dominate each other; rows with NaN are never on it.

    Returns
    -------
    (len(df),) bool
        Positional mask (use ``df[mask]``).
    """
    xs = pd.to_numeric(df[x], errors="coerce").to_numpy(np.float64)
    ys = pd.to_numeric(df[y], errors="coerce").to_numpy(np.float64)
    mask = np.zeros(len(df), bool)
    valid = np.flatnonzero(np.isfinite(xs) & np.isfinite(ys))
    order = valid[np.lexsort((-ys[valid], xs[valid]))]  # x ascending, then y descending
    best_y = -np.inf
    k = 0
    while k < len(order):
        same_x = [order[k]]
        while k + len(same_x) < len(order) and xs[order[k + len(same_x)]] == xs[order[k]]:
            same_x.append(order[k + len(same_x)])
        top = ys[same_x[0]]
        if top > best_y:
            for i in same_x:
                mask[i] = ys[i] == top
            best_y = top
        k += len(same_x)
    return mask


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


if __name__ == "__main__":  # pragma: no cover
    sys.exit("experiments.runner is a library; run `replan experiment NAME`")
