"""Planning a site in square tiles, each a planning problem of its own, joined into one plan.

A site too large for one planning problem (the candidates, the set cover and the tour grow with
its uncovered faces) is split: the faces the grouping stage keeps are cut by their centres into
a square grid over the site's area (the problem's limits), each non-empty tile is planned by
the same pipeline (in this process, on a ``spawn`` process pool, or on a Dask cluster), and the
tiles' tours are joined in the order of a short tour over the tiles by the pipeline's own
transit, so every leg keeps the hull's clearance as an untiled plan's does.
:meth:`planners.pipeline.Pipeline.plan` hands over here when its ``tile_m`` is set and the
uncovered faces span more than one tile.
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing
import signal
import time
from collections import Counter
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

from planners.ordering import order_views
from planners.pipeline import Budget, Pipeline, Recorder, _start_trouble
from planners.transit import (
    HULL_PRECISION_M,
    RECORD_CAP_M,
    following_leg,
    legs_clearance,
    surely_too_close,
)
from replan.clearance import ClearanceField
from replan.coverage import CoverageReport
from replan.planning import Plan, PlanningProblem
from replan.validation import Integer, Real, check

__all__ = [
    "TILING_CONSTRAINTS",
    "TILE_M",
    "JOIN_SHARE",
    "Tile",
    "TileOutcome",
    "TiledPlan",
    "restricted_report",
    "tile_cells",
    "spans_tiles",
    "make_tiles",
    "tile_margin_m",
    "tile_problem",
    "worst_status",
    "tile_time_limits",
    "tile_shares",
    "plan_tiles",
    "plan_in_tiles",
]

#: The declarations of the tiling parameters every pipeline has (on its grouping stage,
#: :class:`planners.pipeline.Grouping`): ``tile_m`` None plans the site whole; a tile is at least
#: 5 m across (little more than a view's reach, d_max 4 m: a smaller tile is mostly border).
TILING_CONSTRAINTS = {
    "tile_m": Real(5.0, 10_000.0, none=True),
    "tile_workers": Integer(1, 64),
}

#: What :func:`plan_tiles` takes as ``tile_m``: any positive length (a tile smaller than the
#: pipeline parameter's 5 m splits the tank into tiles for the tests).
TILE_M = Real(0.0, 10_000.0, closed="right")

#: The share of the budget left after splitting that is kept for joining the tiles.
JOIN_SHARE = 0.1
#: How far an entry point is raised at a time when the hull there would come too close.
ENTRY_LIFT_STEP_M = 0.25
#: The first spacing of the hull's placements when the tiles' legs are measured (the
#: transits' default ``leg_check_step_m``).
CLEARANCE_STEP_M = 0.05
#: Added to a tile's margin (:func:`tile_margin_m`): more than a face's radius on any mesh
#: here (edges are split to at most 1 m).
CROP_SLACK_M = 1.0
#: The least time a tile is given, even when it starts after the deadline (it then returns its
#: first answer and says it stopped at the time limit).
MIN_TILE_S = 1e-3

#: The plan statuses that make a joined plan's, worst first.
_SEVERE = ("failed", "infeasible", "time_limit")


# -- the tiles ---------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Tile:
    """One square of the grid, the faces in it and where its plan starts.

    Attributes
    ----------
    index : int
        Its place in the flying order (0 first).
    cell : tuple of int
        Its (column, row) in the grid from the lower x-y corner of the site's area.
    faces : (k,) int64
        The faces planned for in it, ascending: those whose centres lie in its square, and at
        the area's edge those beyond it (:func:`tile_cells`).
    bounds : (4,) float64
        Its square: x_min, x_max, y_min, y_max, metres (the last column and row may reach
        beyond the area).
    centre : (2,) float64
        The mean x, y of its faces' centres (the node of the tour over the tiles).
    entry : (4,) float64
        The pose its plan starts from: the problem's start for the first tile, else the point of
        its square nearest the previous tile's centre, at the start's altitude over the mesh
        (raised where the hull there would come closer than the clearance), heading from the
        previous tile's centre to this one's.
    seed : int
        Its plan's seed, derived from the plan's seed and ``index``.
    """

    index: int
    cell: tuple[int, int]
    faces: np.ndarray
    bounds: np.ndarray
    centre: np.ndarray
    entry: np.ndarray
    seed: int


@dataclass(frozen=True, eq=False)
class TileOutcome:
    """A tile's plan and the hull's swept clearance on each of its legs (as flown from its entry,
    :func:`planners.transit.legs_clearance`), so the joined plan knows the clearance of every leg
    it keeps without measuring them again."""

    plan: Plan
    leg_clearance: np.ndarray


@dataclass(frozen=True, eq=False)
class TiledPlan:
    """What :func:`plan_tiles` did: the tiles in flying order, each one's plan, the joined plan.

    Attributes
    ----------
    tiles : tuple of Tile
    plans : tuple of Plan
        ``plans[k]`` is the plan of ``tiles[k]`` from its entry (its first leg is replaced by the
        connecting leg in :attr:`plan`), with the stage ``tile_legs``: the time taken to
        measure its legs for the join.
    plan : Plan
        The joined plan.
    tile_time_limits_s : (n_tiles,) float64
        The budget each tile was given (before the deadline's cap, :func:`tile_time_limits`).
    workers : int
        How many tiles ran at once.
    """

    tiles: tuple[Tile, ...]
    plans: tuple[Plan, ...]
    plan: Plan
    tile_time_limits_s: np.ndarray
    workers: int


def restricted_report(report: CoverageReport, faces: np.ndarray) -> CoverageReport:
    """The coverage report a tile's planner is given: ``report`` with ``uncovered`` set to
    ``faces`` (the tile's), everything else shared, not copied (the mesh, the images, their
    visibility).

    ``covered`` and ``uncovered`` then no longer complement each other: ``covered`` still says
    what the images covered, and the faces uncovered elsewhere are simply not this tile's to plan
    for. Planners read only ``uncovered`` (through :attr:`PlanningProblem.uncovered`), which is
    why a tile needs no other change; a face of ``faces`` that the images covered is an error.

    Raises
    ------
    ValueError
        If a face of ``faces`` is covered already or is not a face of the mesh.
    """
    faces = np.unique(np.asarray(faces, np.int64))
    if faces.size and (faces[0] < 0 or faces[-1] >= report.n_faces):
        raise ValueError(
            f"restricted_report: faces must be in [0, {report.n_faces}); got {faces[[0, -1]]}"
        )
    if report.covered[faces].any():
        bad = faces[report.covered[faces]]
        raise ValueError(
            f"restricted_report: {bad.size} faces are covered already (first {int(bad[0])}); a "
            "tile plans only for uncovered faces"
        )
    faces.setflags(write=False)
    return dataclasses.replace(report, uncovered=faces)


def _grid(problem: PlanningProblem, tile_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The grid's lower-left corner (2,) and its columns and rows (2,) int64: squares of side
    ``tile_m`` from the lowest x and y of the site's area (``problem.limits``: the terrain's,
    or the mesh's extent), enough of them to cover it."""
    lim = problem.limits
    origin = np.array([lim.x_min_m, lim.y_min_m], np.float64)
    extent = np.array([lim.x_max_m - lim.x_min_m, lim.y_max_m - lim.y_min_m])
    count = np.maximum(np.ceil(extent / float(tile_m) - 1e-9), 1).astype(np.int64)
    return origin, count


def tile_cells(problem: PlanningProblem, faces: np.ndarray, tile_m: float) -> np.ndarray:
    """(k, 2) int64: the grid cell (column, row) of each face's centre, in squares of side
    ``tile_m`` over the site's area (:attr:`PlanningProblem.limits`, from its lowest x and y);
    a face whose centre lies outside the area (the believed mesh reaches beyond it, as far as
    the lasers did) belongs to the nearest cell at its edge.

    Raises
    ------
    ValueError
        If ``tile_m`` is not positive and finite.
    """
    if not (np.isfinite(tile_m) and tile_m > 0):
        raise ValueError(f"tile_m must be positive and finite; got {tile_m}")
    origin, count = _grid(problem, tile_m)
    xy = problem.mesh.centres[np.asarray(faces, np.int64), :2].reshape(-1, 2)
    cells = np.floor((xy - origin) / float(tile_m)).astype(np.int64)
    return np.clip(cells, 0, count - 1)


def spans_tiles(problem: PlanningProblem, tile_m: float) -> bool:
    """Whether the problem's uncovered faces fall in more than one tile of side ``tile_m`` (the
    pipeline plans the site whole otherwise)."""
    cells = tile_cells(problem, problem.uncovered, tile_m)
    return cells.shape[0] > 0 and np.unique(cells, axis=0).shape[0] > 1


def _tile_seed(seed: int, index: int) -> int:
    """A tile's seed: one draw of numpy's SeedSequence of (seed, index), the same in any
    process."""
    return int(np.random.SeedSequence([int(seed) % 2**63, int(index)]).generate_state(1)[0])


def make_tiles(
    problem: PlanningProblem, faces: np.ndarray, tile_m: float, seed: int
) -> tuple[Tile, ...]:
    """The non-empty tiles of ``faces`` in flying order, each with its entry pose.

    The order is a short open tour over the tiles' centres (nearest neighbour, then 2-opt and
    Or-opt: :func:`planners.ordering.order_views`) from the tile nearest the problem's start.
    Only the first tile starts from the start; the others from the point of their square
    nearest the previous tile's centre (see :class:`Tile`), so that every tile can be planned
    without waiting for the one before it.

    Parameters
    ----------
    problem : PlanningProblem
    faces : (k,) int64
        The faces to plan for (uncovered ones).
    tile_m : float
        The side of the squares, metres.
    seed : int
        The plan's seed.

    Returns
    -------
    tuple of Tile
    """
    faces = np.unique(np.asarray(faces, np.int64))
    if faces.size == 0:
        return ()
    cells = tile_cells(problem, faces, tile_m)
    keys, which = np.unique(cells, axis=0, return_inverse=True)
    which = which.ravel()
    members = [faces[which == k] for k in range(keys.shape[0])]
    centres = np.array([problem.mesh.centres[m, :2].mean(axis=0) for m in members])
    start_xy = problem.start[:2]
    first = int(np.argmin(np.linalg.norm(centres - start_xy, axis=1)))
    cost = np.linalg.norm(centres[:, None] - centres[None], axis=2)
    order = order_views(cost, start=first, method="2opt").order
    origin, _ = _grid(problem, tile_m)
    lim = problem.limits
    squares = []
    for k in order:
        lo = origin + keys[k] * float(tile_m)
        squares.append(np.array([lo[0], lo[0] + tile_m, lo[1], lo[1] + tile_m], np.float64))
    entries = [np.asarray(problem.start, np.float64)]
    for a, b in zip(order[:-1], order[1:], strict=True):
        sq = squares[len(entries)]
        x = np.clip(centres[a, 0], max(sq[0], lim.x_min_m), min(sq[1], lim.x_max_m))
        y = np.clip(centres[a, 1], max(sq[2], lim.y_min_m), min(sq[3], lim.y_max_m))
        d = centres[b] - centres[a]
        entries.append(np.array([x, y, np.nan, math.atan2(d[1], d[0])]))
    entries = _entry_heights(problem, entries)
    out = []
    centres.setflags(write=False)
    for index, (k, sq, entry) in enumerate(zip(order, squares, entries, strict=True)):
        mine = members[k]
        for array in (mine, sq, entry):
            array.setflags(write=False)
        out.append(
            Tile(
                index=index,
                cell=(int(keys[k, 0]), int(keys[k, 1])),
                faces=mine,
                bounds=sq,
                centre=centres[k],
                entry=entry,
                seed=_tile_seed(seed, index),
            )
        )
    return tuple(out)


def _entry_heights(problem: PlanningProblem, entries: list[np.ndarray]) -> list[np.ndarray]:
    """The entries (the first, the start, as it is) with their z: the start's altitude over the
    believed mesh (clipped into the altitude window; its floor where nothing lies beneath the
    start) above the surface there, raised by :data:`ENTRY_LIFT_STEP_M` while the hull there
    would come closer than the clearance (or lie beneath the surface) and the window's ceiling
    allows; where nothing lies beneath an entry, the start's z. An entry no lift clears stays
    at the highest tried: its tile's plan says what that costs (its start check)."""
    if len(entries) == 1:
        return entries
    mesh, lim, hull = problem.mesh, problem.limits, problem.vehicle.hull
    start = np.asarray(problem.start, np.float64)
    altitude = float(mesh.below(start[None, :3])[1][0])
    if not np.isfinite(altitude):
        altitude = lim.altitude_min_m
    altitude = float(np.clip(altitude, lim.altitude_min_m, lim.altitude_max_m))
    rest = np.array(entries[1:])
    top = float(mesh.bounds[1, 2]) + 1.0
    _, depth = mesh.below(np.column_stack([rest[:, :2], np.full(len(rest), top)]))
    surface = top - depth
    rest[:, 2] = np.where(np.isfinite(surface), surface + altitude, start[2])
    # no higher than the window's ceiling over the surface (over the first height tried where
    # nothing lies beneath)
    ceiling = np.where(np.isfinite(surface), surface, rest[:, 2] - altitude) + lim.altitude_max_m
    field = ClearanceField(mesh, cap_m=problem.clearance_m + 0.05 + hull.reach_m)
    need = problem.clearance_m
    pending = np.ones(len(rest), bool)
    while pending.any():
        idx = np.flatnonzero(pending)
        clear = field.hull_clearance(hull, rest[idx], cap_m=need + 0.05)
        bad = (clear < need) | mesh.beneath_surface(rest[idx, :3])
        raised = rest[idx, 2] + ENTRY_LIFT_STEP_M
        lift = bad & (raised <= ceiling[idx] + 1e-9)
        rest[idx[lift], 2] = raised[lift]
        pending[idx[~lift]] = False
    return [entries[0], *rest]


def tile_margin_m(problem: PlanningProblem) -> float:
    """How far beyond its square a tile's plan can meet the mesh, metres: its views lie within
    the criteria's ``d_max_m`` of its faces (so do the rays to them, their occluders, and the
    legs between them), the hull reaches ``reach_m`` beyond its reference point and its
    clearance is measured up to :data:`RECORD_CAP_M` (or the problem's clearance) beyond that;
    :data:`CROP_SLACK_M` more for a face whose centre lies outside while a part lies within."""
    cap = max(RECORD_CAP_M, float(problem.clearance_m))
    return float(problem.criteria.d_max_m) + problem.vehicle.hull.reach_m + cap + CROP_SLACK_M


def tile_problem(
    problem: PlanningProblem, tile: Tile, time_limit_s: float
) -> tuple[PlanningProblem, np.ndarray]:
    """The tile's planning problem and, for each face of its mesh, the site's index of it.

    Its mesh is the part of ``problem.mesh`` the tile's plan can meet: the faces whose centres
    lie within :func:`tile_margin_m` of its square (grown to hold its own faces, which at the
    area's edge may lie beyond it); its report is the site's on
    those faces with the tile's as the uncovered ones (:func:`restricted_report`); its start is
    the tile's entry and its time limit its own. The vehicle, limits, criteria and clearance
    are the site's. On the part, a tile builds its ray-casting scene and clearance indexes in
    a fraction of the time the site's take (on field100, 8 s in each worker's first tile).
    """
    centres = problem.mesh.centres
    own = centres[tile.faces, :2]
    x0, x1, y0, y1 = tile.bounds
    if own.size:  # at the area's edge a tile's faces may lie beyond its square
        (x0, y0), (x1, y1) = (
            np.minimum([x0, y0], own.min(axis=0)),
            np.maximum([x1, y1], own.max(axis=0)),
        )
    margin = tile_margin_m(problem)
    near = (
        (centres[:, 0] >= x0 - margin)
        & (centres[:, 0] <= x1 + margin)
        & (centres[:, 1] >= y0 - margin)
        & (centres[:, 1] <= y1 + margin)
    )
    keep = np.flatnonzero(near)
    part = problem.mesh.without_faces(~near)  # the faces kept, in order
    site = problem.report
    report = dataclasses.replace(
        site,
        mesh=part,
        covered=site.covered[keep],
        first_image=site.first_image[keep],
        camera=site.camera[keep],
        uncovered=np.flatnonzero(~site.covered[keep]),
        visibility=site.visibility[:, keep].tocsr(),
    )
    sub = dataclasses.replace(
        problem,
        mesh=part,
        report=restricted_report(report, np.searchsorted(keep, tile.faces)),
        start=tile.entry,
        time_limit_s=float(time_limit_s),
    )
    return sub, keep


def tile_time_limits(tiles: Sequence[Tile], phase_s: float, at_once: int) -> np.ndarray:
    """(n_tiles,) float64: each tile's budget out of the tiles' phase of ``phase_s`` seconds,
    ``at_once`` tiles running at a time.

    The w = min(``at_once``, n_tiles) processes have w phases of time between them; the tiles
    share it in proportion to their faces, none getting more than the phase (what a capped
    tile leaves goes to the others in the same proportion) nor less than :data:`MIN_TILE_S`.
    One at a time the budgets sum to the phase; as many at once as there are tiles, each gets
    the whole phase. In proportion to the faces because a tile's planning grows with them
    (faster than linearly: the candidates' cost grows with the faces each view sees), so an
    equal share starves a dense tile while a sparse one finishes early. The phase's wall-clock
    end caps a tile that starts late, and a tile that starts when the tiles before it left
    time unused gets its share of what is left if that is more (:func:`tile_shares`,
    :meth:`_TileTask.limit_s`).
    """
    if not tiles:
        return np.zeros(0)
    faces = np.array([t.faces.size for t in tiles], np.float64)
    w = min(int(at_once), len(tiles))
    out = np.full(len(tiles), float(phase_s))
    largest_first = np.argsort(-faces, kind="stable")
    for capped in range(w):  # the `capped` largest get the phase, the others share the rest
        rest = largest_first[capped:]
        scale = (w - capped) * phase_s / faces[rest].sum()
        if scale * faces[rest[0]] <= phase_s:
            out[rest] = scale * faces[rest]
            break
    return np.maximum(out, MIN_TILE_S)


# -- one tile's plan (in this process or a worker) ---------------------------------------------


@dataclass(frozen=True, eq=False)
class _TileTask:
    """What a worker needs besides the problem: the tile, its budget, the end of the tiles'
    phase (its :class:`~planners.budget.Budget`'s deadline, a :func:`time.monotonic` instant,
    one clock for every process of the machine), and its share of the time left when it
    starts."""

    tile: Tile
    time_limit_s: float
    phase_end_s: float
    share: float = 0.0

    def limit_s(self, now_s: float) -> float:
        """The tile's budget if it starts at ``now_s`` (:func:`time.monotonic`): its own
        (:func:`tile_time_limits`) or, if more, its share of the time left (what the tiles
        before it did not use), never past the phase's end (:data:`MIN_TILE_S` at least)."""
        left = self.phase_end_s - now_s
        return min(max(self.time_limit_s, self.share * left), max(left, MIN_TILE_S))


def tile_shares(tiles: Sequence[Tile], at_once: int) -> np.ndarray:
    """(n_tiles,) float64: each tile's share of the phase's time left when it starts, tiles
    starting in order: ``at_once`` processes' worth of it, in proportion to its faces among
    those of the tiles not yet started (itself included), at most all of it. The last tile
    gets all that is left: on field200 in 16 tiles and a 120 s budget, the tiles before it
    left 30 s unused while it stopped at its own 10.9 s with legs left unlifted."""
    faces = np.array([t.faces.size for t in tiles], np.float64)
    from_here = np.cumsum(faces[::-1])[::-1]
    with np.errstate(invalid="ignore", divide="ignore"):
        share = np.where(from_here > 0, int(at_once) * faces / from_here, 1.0)
    return np.minimum(share, 1.0)


def _plan_tile(pipeline: Pipeline, problem: PlanningProblem, task: _TileTask) -> TileOutcome:
    """Plan one tile with ``pipeline`` (whose ``tile_m`` is None) and measure its legs (the
    measure's time is the plan's stage ``tile_legs``)."""
    budget = Budget(task.limit_s(time.monotonic()))
    sub, keep = tile_problem(problem, task.tile, budget.time_limit_s)
    plan = pipeline.plan(sub, seed=task.tile.seed, budget=budget)
    clock = time.perf_counter()
    clearance = np.zeros(0)
    if plan.legs:
        clearance = _recorded_clearance(sub, plan.legs, plan.start, plan.poses[:, 3])
    measured = {"tile_legs": {"time_s": time.perf_counter() - clock, "legs": len(plan.legs)}}
    # the way points' faces, as the site numbers them
    site_faces = tuple(dataclasses.replace(w, faces=keep[w.faces]) for w in plan.waypoints)
    plan = dataclasses.replace(plan, waypoints=site_faces, stats=plan.stats | measured)
    return TileOutcome(plan, clearance)


#: The problem of this worker process (set once by :func:`_init_tile_worker`).
_WORKER_PROBLEM: PlanningProblem | None = None


def _init_tile_worker(problem: PlanningProblem) -> None:
    """A pool worker's start: Ctrl-C is the main process's business; keep the problem."""
    global _WORKER_PROBLEM
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _WORKER_PROBLEM = problem


def _plan_tile_in_worker(pipeline: Pipeline, task: _TileTask) -> TileOutcome:
    if _WORKER_PROBLEM is None:
        raise RuntimeError("a tile worker was started without its problem (_init_tile_worker)")
    return _plan_tile(pipeline, _WORKER_PROBLEM, task)


def _is_dask(executor: Any) -> bool:
    return type(executor).__module__.split(".")[0] == "distributed"


def _concurrency(workers: int, executor: Any) -> int:
    """How many tiles run at once: ``workers``, or a Dask cluster's threads."""
    if executor is None:
        return workers
    if not _is_dask(executor):
        raise TypeError(
            f"executor must be None or a distributed Client; got {type(executor).__name__}"
        )
    return max(1, int(sum(executor.nthreads().values())))


def _run_tiles(
    pipeline: Pipeline,
    problem: PlanningProblem,
    tasks: list[_TileTask],
    workers: int,
    executor: Any,
) -> list[TileOutcome]:
    """Every task's outcome, in the tasks' order, wherever they run."""
    if executor is not None:
        shared = executor.scatter(problem, broadcast=True)
        futures = [executor.submit(_plan_tile, pipeline, shared, t, pure=False) for t in tasks]
        try:
            return list(executor.gather(futures))
        finally:
            for future in futures:
                future.cancel()
    if workers == 1 or len(tasks) == 1:
        return [_plan_tile(pipeline, problem, t) for t in tasks]
    # spawn, as experiments.executors: forking a process whose threads (embree's, OR-Tools',
    # the evaluator's pool) hold locks can leave the child deadlocked
    pool = ProcessPoolExecutor(
        min(workers, len(tasks)),
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_init_tile_worker,
        initargs=(problem,),  # a mesh pickles without its caches
    )
    futures = [pool.submit(_plan_tile_in_worker, pipeline, t) for t in tasks]
    try:
        out = [f.result() for f in futures]
    except BaseException:
        processes = list((pool._processes or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            process.terminate()
        raise
    pool.shutdown(wait=True)
    return out


# -- joining -------------------------------------------------------------------------------------


def worst_status(statuses: Sequence[str]) -> str:
    """The status of a plan joined from plans with ``statuses``: the first of ``failed``,
    ``infeasible``, ``time_limit`` that one has; else ``ok`` if one is ``ok``, ``optimal`` if
    the others are ``optimal``; ``empty`` if every one is ``empty`` (or there is none)."""
    for status in _SEVERE:
        if status in statuses:
            return status
    planned = [s for s in statuses if s != "empty"]
    if not planned:
        return "empty"
    return "optimal" if all(s == "optimal" for s in planned) else "ok"


def _merged_stats(
    own: dict[str, dict[str, Any]], tiles: Sequence[dict[str, dict[str, Any]]]
) -> dict[str, dict[str, Any]]:
    """The joined plan's statistics: its own stages (``start``, ``group``, ``tile``, ``join``)
    with the tiles' times added (their counts are the site's), and each other stage with the
    tiles' times and integer counts summed; a stage's ``status`` is
    the worst the tiles report (:func:`worst_status`'s order), or theirs when they agree, and
    ``statuses`` counts them when they do not."""
    out: dict[str, dict[str, Any]] = {
        name: dict(entry) for name, entry in own.items() if name != "join"
    }
    owned = set(out)
    for stats in tiles:
        for name, entry in stats.items():
            merged = out.setdefault(name, {"time_s": 0.0})
            merged["time_s"] = merged.get("time_s", 0.0) + float(entry.get("time_s", 0.0))
            if name in owned:  # the site's own counts (its groups, not the tiles' pieces)
                continue
            for key, value in entry.items():
                if isinstance(value, int | np.integer) and not isinstance(value, bool):
                    merged[key] = merged.get(key, 0) + int(value)
    for name in out:
        found = [s[name]["status"] for s in tiles if "status" in s.get(name, {})]
        if not found:
            continue
        counts = Counter(found)
        severe = [s for s in _SEVERE if s in counts]
        out[name]["status"] = severe[0] if severe else found[0]
        if len(counts) > 1:
            out[name]["statuses"] = dict(sorted(counts.items()))
    if "join" in own:
        out["join"] = dict(own["join"])
    return out


def _recorded_clearance(
    problem: PlanningProblem, legs: tuple, start: np.ndarray, yaws: np.ndarray
) -> np.ndarray:
    """Each leg's hull clearance to ``problem.mesh`` as the plans record it (flown from
    ``start``, turning to ``yaws``; :func:`planners.transit.legs_clearance`)."""
    return legs_clearance(
        problem.mesh,
        legs,
        CLEARANCE_STEP_M,
        start=start,
        yaws=yaws,
        hull=problem.vehicle.hull,
        precision_m=HULL_PRECISION_M,
        cap_m=RECORD_CAP_M,
        resolve_m=problem.clearance_m,
    )


def _connection(
    transit: Any,
    problem: PlanningProblem,
    end: np.ndarray,
    tile: Tile,
    plan: Plan,
    first: int,
    budget: Budget,
    record: Recorder,
) -> tuple[np.ndarray, float, bool]:
    """The leg from the pose ``end`` to way point ``first`` of the tile's ``plan``, its hull
    clearance, and whether it runs through the tile's entry.

    The transit's leg straight to the way point, unless it comes closer than the clearance and
    the way point is the tile's first: then also the transit's leg to the tile's entry (holding
    the heading of ``end``) followed by the tile's own first leg (the one its transit made from
    the entry), measured as flown; the one that keeps more clearance. If that one still comes
    closer than the clearance (:func:`planners.transit.surely_too_close`), the leg over the
    surface (:func:`planners.transit.following_leg`) where it keeps more: on field200 in 50 m
    tiles the legs between tiles at very different depths otherwise passed through ridges that
    no lift within the altitude window clears, and the join dropped 148 way points looking for
    one that did not.
    """
    connect = dataclasses.replace(problem, start=end)
    target = plan.waypoints[first]

    def measured(leg: np.ndarray) -> float:
        return float(_recorded_clearance(problem, (leg,), end, np.array([target.yaw]))[0])

    direct = transit.legs(connect, target.pose[None], tile.seed, budget, record)
    leg, clearance, via = direct.legs[0], float(direct.clearance[0]), False
    if clearance < problem.clearance_m and first == 0:
        entry = np.r_[tile.entry[:3], end[3]]
        to_entry = transit.legs(connect, entry[None], tile.seed, budget, record)
        entering = np.vstack([to_entry.legs[0], plan.legs[0][1:]])
        entering_clearance = measured(entering)
        if entering_clearance > clearance:
            leg, clearance, via = entering, entering_clearance, True
    if surely_too_close(clearance, problem.clearance_m):  # over the surface, if that keeps more
        over = following_leg(problem, end[:3], target.position)
        if over is not None and (over_clearance := measured(over)) > clearance:
            leg, clearance, via = over, over_clearance, False
    return leg, clearance, via


def _join(
    pipeline: Pipeline,
    problem: PlanningProblem,
    tiles: tuple[Tile, ...],
    outcomes: list[TileOutcome],
    budget: Budget,
    record: Recorder,
) -> tuple[tuple, tuple, np.ndarray]:
    """Way points, legs and each leg's clearance of the joined plan: the tiles' in order, the
    first leg of each tile (from its entry) replaced by a leg of the pipeline's transit from the
    last way point before it (the start for the first; :func:`_connection`), its first way
    points dropped while that leg reaches them only closer than the clearance (as the pipeline
    repairs its own legs; one leg per try, so a spent budget makes each try quick)."""
    transit = pipeline.transit.prepare(problem)
    waypoints: list = []
    legs: list[np.ndarray] = []
    clearance: list[float] = []
    end = np.asarray(problem.start, np.float64)
    dropped = via_entry = 0
    with record.stage("join") as stats:
        for tile, outcome in zip(tiles, outcomes, strict=True):
            plan = outcome.plan
            if plan.is_empty:
                continue
            if np.array_equal(plan.start, end):  # planned from where the joined plan is
                waypoints += plan.waypoints
                legs += plan.legs
                clearance += outcome.leg_clearance.tolist()
            else:
                first = 0
                while True:
                    leg, leg_clearance, via = _connection(
                        transit, problem, end, tile, plan, first, budget, record
                    )
                    last = first + 1 >= plan.n_waypoints
                    if not surely_too_close(leg_clearance, problem.clearance_m) or last:
                        break
                    first += 1
                dropped += first
                via_entry += via
                waypoints += plan.waypoints[first:]
                legs += [leg, *plan.legs[first + 1 :]]
                clearance += [leg_clearance, *outcome.leg_clearance[first + 1 :]]
            end = waypoints[-1].pose
        clearance_m = np.asarray(clearance, np.float64)
        too_close = int(surely_too_close(clearance_m, problem.clearance_m).sum())
        through = np.flatnonzero(clearance_m <= 0)
        stats |= {"legs": len(legs), "via_entry": via_entry, "dropped": dropped}
        stats["legs_too_close"] = too_close
        if through.size:
            stats["status"] = "infeasible"
    if dropped:
        record.note(
            f"join: {dropped} way points dropped: the leg from the tile before reached them only "
            f"closer than {problem.clearance_m} m to the believed mesh"
        )
    if through.size:
        record.note(f"legs {through.tolist()} pass through the believed mesh")
    if too_close:
        record.note(
            f"{too_close} legs bring the hull closer than {problem.clearance_m} m to the mesh"
        )
    return tuple(waypoints), tuple(legs), clearance_m


def plan_tiles(
    pipeline: Pipeline,
    problem: PlanningProblem,
    seed: int,
    tile_m: float,
    workers: int = 1,
    executor: Any = None,
) -> TiledPlan:
    """Plan ``problem`` in square tiles of side ``tile_m`` and join the tiles' plans.

    1. The start is checked (as the pipeline does) and the pipeline's grouping stage groups the
       uncovered faces of the whole site, dropping the small groups, so a tiled plan plans for
       the faces an untiled one would; the tiles are then planned with ``min_group_area_m2``
       0 (a group cut by a tile's border is not dropped for being cut).
    2. The kept faces are split by their centres into squares of side ``tile_m`` over the
       site's area, ``problem.limits`` (non-empty ones only; :func:`tile_cells`), ordered by
       a short tour over their centres from the tile nearest the start (:func:`make_tiles`).
    3. Each tile is planned by ``pipeline`` (``tile_m`` None) from its entry with the seed of
       (``seed``, its index): in this process (``workers`` 1), on a ``spawn`` process pool of
       ``workers`` processes, or on the Dask ``executor``. No tile depends on another's plan, so
       the tiles are the same however many run at once.
    4. The plans are joined in order (:func:`_join`): each tile's first leg is replaced by the
       pipeline's transit from the previous tile's last way point (through the tile's entry
       when that keeps more clearance, :func:`_connection`), so every leg is the transit's and
       its hull clearance is measured.

    The budget: the whole call honours ``problem.time_limit_s``. What is left after the first
    two steps, less :data:`JOIN_SHARE` of it kept for the join (and a pool's start), is the
    tiles' phase, shared by them in proportion to their faces (:func:`tile_time_limits`): with
    w tiles at once (``workers``, or the Dask cluster's threads) a tile gets w times its share
    of the phase, at most the whole phase -- on average ``time_limit_s * w / n_tiles`` less the
    join's share; a tile that starts late (queued behind others) is capped by the wall-clock
    end of the phase. A tile that stops at its limit makes the joined plan's status
    ``time_limit`` (:func:`worst_status`). With w set differently a tile gets another budget,
    so plans are the same for any ``workers`` as long as no tile hits its limit.

    Parameters
    ----------
    pipeline : Pipeline
        The planner; its own ``tile_m`` and ``tile_workers`` are not used.
    problem : PlanningProblem
    seed : int
    tile_m : float
        The side of the tiles, metres: any positive length up to 10 km (:data:`TILE_M`; the
        pipeline's ``tile_m`` parameter is declared from 5 m, :data:`TILING_CONSTRAINTS`).
    workers : int
        Processes to plan tiles in at once (1: in this process), 1 to 64. A script that plans
        with more than one must guard its entry point with ``if __name__ == "__main__":``
        (the pool's processes are spawned: each imports the script's main module).
    executor : distributed.Client, optional
        Plan the tiles on this Dask cluster instead (``workers`` is then not used).

    Returns
    -------
    TiledPlan

    Raises
    ------
    ParameterError
        For a ``tile_m`` out of :data:`TILE_M` or ``workers`` out of
        ``TILING_CONSTRAINTS["tile_workers"]``.
    TypeError
        For an ``executor`` that is not a Dask Client.
    """
    tile_m = check("tile_m", tile_m, TILE_M, "plan_in_tiles")
    workers = check("workers", workers, TILING_CONSTRAINTS["tile_workers"], "plan_in_tiles")
    concurrency = _concurrency(workers, executor)
    budget = Budget(problem.time_limit_s)
    record = Recorder()
    with record.stage("start") as entry:
        trouble = _start_trouble(problem)
        if trouble:
            entry["status"] = "infeasible"
    if trouble:
        record.note(trouble)
        empty = pipeline._empty(problem, record, "infeasible")
        return TiledPlan((), (), empty, np.zeros(0), concurrency)
    with record.stage("group") as entry:
        groups = pipeline.grouping.groups(problem)
        entry["groups"] = len(groups)
    faces = np.concatenate(groups) if groups else np.zeros(0, np.int64)
    with record.stage("tile") as entry:
        tiles = make_tiles(problem, faces, tile_m, seed)
        phase = budget.child(share=1.0 - JOIN_SHARE)
        limits_s = tile_time_limits(tiles, phase.time_limit_s, concurrency)
        entry |= {"tiles": len(tiles), "workers": min(concurrency, max(len(tiles), 1))}
    if not tiles:
        return TiledPlan((), (), pipeline._empty(problem, record), limits_s, concurrency)
    record.stats["tile"] |= {
        "tile_time_limit_min_s": limits_s.min(),
        "tile_time_limit_max_s": limits_s.max(),
    }
    record.note(
        f"planned in {len(tiles)} tiles of {tile_m:g} m, {min(concurrency, len(tiles))} at "
        f"once, {limits_s.min():.2f}-{limits_s.max():.2f} s each (by their faces)"
    )
    tile_pipeline = pipeline.with_params({"tile_m": None, "min_group_area_m2": 0.0})
    tasks = [
        _TileTask(t, float(s), phase.deadline, float(f))
        for t, s, f in zip(tiles, limits_s, tile_shares(tiles, concurrency), strict=True)
    ]
    clock = time.perf_counter()
    outcomes = _run_tiles(tile_pipeline, problem, tasks, workers, executor)
    record.stats["tile"]["wall_s"] = time.perf_counter() - clock
    for tile, outcome in zip(tiles, outcomes, strict=True):
        for note in outcome.plan.notes:
            record.note(f"tile {tile.index}: {note}")
    waypoints, legs, clearance = _join(pipeline, problem, tiles, outcomes, budget, record)
    plans = tuple(o.plan for o in outcomes)
    status = worst_status([p.status for p in plans] + [record.status()])
    if not waypoints and status in ("ok", "optimal"):
        status = "empty"
    plan = Plan(
        pipeline.name,
        pipeline.record(),
        problem.start,
        waypoints,
        legs,
        status=status,
        stats=_merged_stats(record.stats, [p.stats for p in plans]),
        notes=tuple(record.notes),
        min_clearance_m=float(clearance.min()) if clearance.size else float("inf"),
    )
    return TiledPlan(tiles, plans, plan, limits_s, concurrency)


def plan_in_tiles(
    pipeline: Pipeline,
    problem: PlanningProblem,
    seed: int,
    tile_m: float,
    workers: int = 1,
    executor: Any = None,
) -> Plan:
    """The joined plan of :func:`plan_tiles` (same parameters): the site planned in square
    tiles of side ``tile_m``, ``workers`` at once (or on the Dask ``executor``), within
    ``problem.time_limit_s`` as a whole."""
    return plan_tiles(pipeline, problem, seed, tile_m, workers, executor).plan
