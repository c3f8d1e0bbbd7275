"""The worker: one run of an experiment (:func:`execute_run`) into its rows, with the per-process
caches of terrains and surveys that runs on one worker share."""

from __future__ import annotations

import importlib.metadata
import platform
import resource
import socket
import time
from collections import OrderedDict
from collections.abc import Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from experiments.config import RunSpec, canonical_json
from experiments.store import FORMAT_VERSION, VERSIONED

__all__ = ["execute_run", "lost_worker_rows"]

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
    for package in VERSIONED:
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
    from planners.giveup import giveup_counts
    from replan import terrain as terrains
    from replan.mission import observe_initial, run_mission

    vehicle = spec.flown_vehicle
    base = _identity(spec, context)
    meta = {
        "format_version": FORMAT_VERSION,
        "git_revision": context.get("git_revision", ""),
        "host": socket.gethostname(),
        "python": platform.python_version(),
        "started_at": datetime.now(UTC).isoformat(timespec="seconds"),
    } | _versions()
    stage = _StageFile(context.get("stage_dir"), spec)
    measured = _reset_peak_rss()
    clock = time.perf_counter()
    try:
        stage("terrain")
        terrain = _cached(
            _TERRAINS, (spec.terrain, spec.seed), lambda: terrains.load(spec.terrain, spec.seed)
        )
        onsite = _cached(
            _SURVEYS,
            spec.survey_key,
            lambda: observe_initial(terrain, vehicle, spec.mission, spec.seed, stage),
        )
        planner = planners.make(spec.planner, **dict(spec.params))
        mission = run_mission(
            terrain, planner, vehicle, spec.mission, spec.seed, onsite=onsite, on_stage=stage
        )
        table = mission.table()
    except Exception as exc:  # a failing run is a row, and the experiment goes on
        stage.done()
        row = base | {
            "phase": "",
            "status": "failed",
            "error": f"{type(exc).__name__}: {exc}",
            "notes": "",
            "params_all": "",
            "wall_s": time.perf_counter() - clock,
            "run_rows": 1,
        }
        return [row | meta]
    wall_s = time.perf_counter() - clock
    stage.done()
    memory = {"peak_rss_gb": _peak_rss_gb(), "peak_rss_of": "run" if measured else "process"}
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
            notes, params_all = "; ".join(r.plan.notes), canonical_json(r.plan.params)
            row |= {f"giveup_{k}": v for k, v in giveup_counts(r.plan.stats).items()}
        rows.append(row | {"error": "", "notes": notes, "params_all": params_all})
    # how many rows the run wrote: a file holding fewer of them holds an incomplete run
    return [row | {"wall_s": wall_s, "run_rows": len(rows)} | memory | meta for row in rows]


def _reset_peak_rss() -> bool:
    """Reset this process's peak resident memory (Linux: ``5`` into ``/proc/self/clear_refs``)
    so that :func:`_peak_rss_gb` measures one run in a worker that ran others before; False
    where that is not possible (the peak is then the process's so far, and the rows say so)."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        return False
    return True


def _peak_rss_gb() -> float:
    """Peak resident memory, GB: ``VmHWM`` of ``/proc/self/status`` (since
    :func:`_reset_peak_rss`), else the process's ``ru_maxrss``."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1e6  # kB
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6  # kB on Linux


class _StageFile:
    """What a run is doing now, for the runner's progress bar: the stage's name in
    ``<stage_dir>/<run_id>`` (``context["stage_dir"]``), removed when the run ends. Without a
    stage folder, or one this worker cannot write (a Dask worker on another machine), nothing
    is written: the stages are a display, the run does not depend on them."""

    def __init__(self, folder: str | None, spec: RunSpec) -> None:
        self.path = Path(folder) / spec.run_id if folder else None
        self.label = f"{spec.terrain}/{spec.label}/s{spec.seed}"

    def __call__(self, name: str) -> None:
        if self.path is None:
            return
        try:
            self.path.write_text(f"{self.label}: {name}")
        except OSError:
            self.path = None

    def done(self) -> None:
        if self.path is not None:
            self.path.unlink(missing_ok=True)


def _identity(spec: RunSpec, context: Mapping[str, Any]) -> dict[str, Any]:
    """The columns that say which run a row belongs to."""
    return {
        "run_id": spec.run_id,
        "experiment": context["experiment"],
        "terrain": spec.terrain,
        "planner": spec.label,
        "planner_name": spec.planner,
        "params": canonical_json(dict(spec.params)),
        "mission_params": canonical_json(dict(spec.mission_params)),
        "seed": spec.seed,
    }


def lost_worker_rows(spec: RunSpec, exc: BaseException, context: Mapping[str, Any]) -> list[dict]:
    """The ``failed`` row of a run whose worker raised or was lost before returning rows."""
    return [
        _identity(spec, context)
        | {
            "phase": "",
            "status": "failed",
            "error": f"worker lost: {type(exc).__name__}: {exc}",
            "notes": "",
            "params_all": "",
            "run_rows": 1,
            "format_version": FORMAT_VERSION,
            "git_revision": context.get("git_revision", ""),
        }
    ]
