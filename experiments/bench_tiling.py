"""A site planned whole and in tiles, side by side: way points, path cost, predicted coverage,
calculation time.

One terrain is surveyed and reconstructed as a mission's calculation phase sees it (seed 0, in
the ``--profile`` error profile, Tri-TON with the terrain's limits and the profile's hull
clearance). The planner then plans it in this process, whole and in square tiles of
``--tile-m`` metres (:func:`planners.tiling.plan_tiles`) once for each ``--workers`` (tiles
planned at once on a spawned process pool; 1: in this process), each with the whole
``--time-limit-s`` budget. Printed per plan: status, tiles, way points, path cost
(:func:`replan.cost.plan_cost`, metres: length + W x turning), the predicted coverage of the
believed mesh (the survey's images and one image from each way point, evaluated with
:func:`replan.coverage.evaluate` as the mission evaluates what it flew), the wall-clock
calculation time, the hull's smallest clearance and the legs that come closer than the
clearance, and under each tiled plan its ratio to the whole plan in the first four figures.
Each plan gets a fresh copy of the problem (its mesh's caches cold, as a tile worker's are).
A whole plan that does not fit in memory is reported as failed and the tiled ones still run.

Run: ``replan bench tiling [--terrain T] [--tile-m M] [--workers N ...] [--planner P]
[--profile ideal|tank|sea] [--time-limit-s S] [--no-whole] [--dask-local N | --scheduler URL]``
(default: ``tank``, 4 m tiles, 1 worker, ``paper``, ``sea``, 50 s; the Dask options add one
tiled plan on that cluster).
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import time

import pandas as pd

import planners
from experiments.runner import executor_from_args
from planners.tiling import TILE_M, TILING_CONSTRAINTS, plan_tiles
from replan import terrain as terrains
from replan.cost import plan_cost
from replan.coverage import evaluate
from replan.errors import DEFAULT_PROFILE, PROFILES
from replan.images import Image
from replan.mesh import Mesh
from replan.mission import MissionConfig, observe_initial, planning_problem
from replan.planning import Plan, PlanningProblem
from replan.validation import Real, arg_type
from replan.vehicle import TRI_TON

#: The figures compared, in the order printed.
FIGURES = ("waypoints", "path_cost_m", "coverage", "calc_s")


def site_problem(terrain: str, profile: str, time_limit_s: float) -> PlanningProblem:
    """The calculation phase's problem on ``terrain`` after the survey (seed 0), as
    :func:`replan.mission.run_mission` builds it."""
    site = terrains.load(terrain, seed=0)
    config = MissionConfig.paper(profile=profile, planner_time_limit_s=time_limit_s)
    return planning_problem(site, TRI_TON, config, observe_initial(site, TRI_TON, config, seed=0))


def fresh_copy(problem: PlanningProblem) -> PlanningProblem:
    """The problem on a new mesh with the same vertices and faces: no plan finds the caches
    (ray-casting scene, clearance index, face grids) an earlier one built, as a tile's worker
    process does not."""
    mesh = Mesh(problem.mesh.vertices, problem.mesh.faces)
    report = dataclasses.replace(problem.report, mesh=mesh)
    return dataclasses.replace(problem, mesh=mesh, report=report)


def predicted_coverage(problem: PlanningProblem, plan: Plan) -> float:
    """Coverage of the believed mesh by the survey's images and one image from each of the
    plan's way points (the shared evaluator, reusing the survey's evaluation)."""
    report = problem.report
    t0 = max((im.time_s for im in report.images), default=0.0) + 1.0
    images = [Image(w.camera, w.pose, time_s=t0 + i) for i, w in enumerate(plan.waypoints)]
    after = evaluate(
        problem.mesh, [*report.images, *images], TRI_TON, report.criteria, previous=report
    )
    return float(after.ratio)


def _row(label: str, problem: PlanningProblem, plan: Plan, calc_s: float, tiles: int) -> dict:
    # the legs' count of a joined plan is its join's; an untiled plan's, its transit's
    legs = plan.stats.get("join" if "join" in plan.stats else "transit", {})
    return {
        "plan": label,
        "status": plan.status,
        "tiles": tiles,
        "waypoints": plan.n_waypoints,
        "path_cost_m": plan_cost(plan, problem.W, problem.vehicle).cost,
        "coverage": predicted_coverage(problem, plan),
        "calc_s": calc_s,
        "min_clearance_m": plan.min_clearance_m,
        "legs_too_close": int(legs.get("legs_too_close", 0)),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--terrain", default="tank", help="a terrain name (tank)")
    parser.add_argument(
        "--tile-m", type=arg_type(TILE_M, "tile_m"), default=4.0, help="tile side, m (4)"
    )
    parser.add_argument(
        "--workers",
        type=arg_type(TILING_CONSTRAINTS["tile_workers"], "workers"),
        nargs="+",
        default=[1],
        help="tiles planned at once; several values: one tiled plan each (1)",
    )
    parser.add_argument(
        "--no-whole", action="store_true", help="plan in tiles only (a site too big whole)"
    )
    dask = parser.add_mutually_exclusive_group()
    dask.add_argument(
        "--dask-local",
        type=arg_type(TILING_CONSTRAINTS["tile_workers"], "dask_local"),
        metavar="N",
        help="also plan the tiles on a Dask LocalCluster of N single-thread workers",
    )
    dask.add_argument("--scheduler", metavar="URL", help="also plan the tiles on this Dask cluster")
    parser.add_argument("--planner", default="paper", help="a registered planner (paper)")
    parser.add_argument(
        "--profile", default=DEFAULT_PROFILE, choices=sorted(PROFILES), help=f"({DEFAULT_PROFILE})"
    )
    parser.add_argument(
        "--time-limit-s",
        type=arg_type(Real(0.0, 86_400.0, closed="right"), "time_limit_s"),
        default=50.0,
        help="each plan's whole budget, s (50)",
    )
    args = parser.parse_args(argv)
    if args.terrain not in terrains.available():
        parser.error(f"unknown terrain {args.terrain!r}; known: {', '.join(terrains.available())}")
    if args.planner not in planners.available():
        parser.error(f"unknown planner {args.planner!r}; known: {', '.join(planners.available())}")
    print(f"host: {platform.node()} {platform.machine()}, python {platform.python_version()}")
    clock = time.perf_counter()
    problem = site_problem(args.terrain, args.profile, args.time_limit_s)
    print(
        f"{args.terrain} ({args.profile}): believed mesh {problem.mesh.n_faces} faces, "
        f"{problem.uncovered.size} uncovered after the survey (coverage "
        f"{problem.report.ratio:.3f}), in {time.perf_counter() - clock:.1f} s; planner "
        f"{args.planner}, budget {args.time_limit_s:g} s, tiles of {args.tile_m:g} m"
    )
    planner = planners.make(args.planner)
    rows = []
    clock = time.perf_counter()
    whole_row = None
    try:
        whole = None if args.no_whole else planner.plan(fresh_copy(problem), seed=0)
    except MemoryError as exc:
        print(f"whole: failed ({type(exc).__name__}: {exc}); the tiled plans still run")
        whole = None
    if whole is not None:
        whole_row = _row("whole", problem, whole, time.perf_counter() - clock, 1)
        rows.append(whole_row)
    runs = [(f"tiled, {workers} workers", workers) for workers in args.workers]
    if args.dask_local or args.scheduler:
        runs.append((f"tiled, Dask {args.scheduler or 'local'}", "dask"))
    for label, workers in runs:
        clock = time.perf_counter()
        if workers == "dask":
            with executor_from_args(args) as client:
                clock = time.perf_counter()  # the cluster's start is not the plan's
                tiled = plan_tiles(planner, fresh_copy(problem), 0, args.tile_m, executor=client)
        else:
            tiled = plan_tiles(planner, fresh_copy(problem), 0, args.tile_m, workers=workers)
        calc_s = time.perf_counter() - clock
        row = _row(label, problem, tiled.plan, calc_s, len(tiled.tiles))
        rows.append(row)
        if whole_row is not None:
            ratio = {k: row[k] / whole_row[k] if whole_row[k] else float("nan") for k in FIGURES}
            blank = {"status": "", "tiles": None, "min_clearance_m": None, "legs_too_close": None}
            rows.append({"plan": "  tiled / whole"} | blank | ratio)
    print(_table(rows).to_string(index=False))
    from experiments.worker import _peak_rss_gb

    print(
        f"peak memory of this process (survey, calculation phase, plans): {_peak_rss_gb():.2f} GB"
    )
    return 0


def _table(rows: list[dict]) -> pd.DataFrame:
    """The rows as text: counts whole, cost and time to 0.1, coverage and ratios to 0.001."""
    digits = {"path_cost_m": 1, "coverage": 3, "calc_s": 1, "min_clearance_m": 3}
    out = []
    for row in rows:
        ratio = row["plan"].strip().endswith("/ whole")
        text = {}
        for key, value in row.items():
            if value is None:
                text[key] = ""
            elif isinstance(value, str):
                text[key] = value
            elif ratio:
                text[key] = f"{value:.3f}"
            else:
                text[key] = f"{value:.{digits.get(key, 0)}f}"
        out.append(text)
    return pd.DataFrame(out)


if __name__ == "__main__":
    raise SystemExit(main())
