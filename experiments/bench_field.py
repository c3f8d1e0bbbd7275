"""The calculation phase on a field-size site: where time and memory go.

A field site (``field20``, ``field50``, ``field100``, ``field200``: real GEBCO 2022 bathymetry with
rocks and chimneys, :func:`replan.benchmark_terrains.build_field`) is surveyed by Tri-TON (its
limits: the site's area with the vehicle's altitude window), by default in the `sea` profile at 2 m
with the comparison's survey. Printed: the survey casting its rays all at once against a few
samples at a time (time, peak memory, side by side), the reconstruction at the laser's grid
against the grid ``replan.reconstruct.MAX_CELLS`` allows (time, memory, faces, error), every
return logged and thinned on site against the returns thinned as they are logged, from the
full laser fan and from the fan cast as many times more sparsely (time, memory, faces,
error), the survey's hull checks by fcl alone against the height grid first (time, the same
log), the survey simulation, the reconstruction and evaluation (per step), the `paper` plan
(per stage), peak memory, the `paper` plan with the believed mesh's clearance index (fcl
hierarchy, centres' tree) and its face grids (for a subset of faces) built once per mesh and
subset (now) against once per clearance field and per visibility call (before), and
`cost-benefit`'s selection with its greedy as it was against as it is (the same plan), side
by side in this process.

Run: ``replan bench field [--terrain field50] [--repeats N] [--profile-out FILE]`` (the last
writes a cProfile of the survey and calculation phase, for ``python -m pstats``).
"""

from __future__ import annotations

import argparse
import cProfile
import dataclasses
import platform
import resource
import time
from pathlib import Path

import numpy as np

import planners
import planners.stages as stages
import replan.clearance as clearance
import replan.coverage as coverage
from experiments import compare
from experiments.bench_plans import digest
from planners.costaware import MIN_PRICE_M, Nodes, leg_costs, without_covered
from replan import terrain as terrains
from replan.cost import cross_cost
from replan.errors import DEFAULT_PROFILE
from replan.mission import (
    MissionConfig,
    field_survey,
    observe_initial,
    planning_problem,
    survey_waypoints,
)
from replan.survey import RangingParams, simulate_survey
from replan.vehicle import TRI_TON


def _peak_rss_gb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6  # kB on Linux


def _survey_memory(site, vehicle, config):
    """The survey simulation casting every ray at once (before) against a few samples at a
    time (now, :data:`replan.survey.SURVEY_RAY_CHUNK`), side by side: time, peak memory (the
    process's peak reset before each, Linux), and the check that the logs are equal."""
    import numpy as np

    import replan.mesh as mesh_module
    import replan.survey as survey_module
    from experiments.worker import _peak_rss_gb as peak
    from experiments.worker import _reset_peak_rss as reset

    wp = survey_waypoints(site, vehicle, config)
    chunks = (survey_module.SURVEY_RAY_CHUNK, mesh_module.RAY_CHUNK)
    logs = {}
    for label, (survey_chunk, ray_chunk) in {
        "every ray at once (before)": (1 << 40, 1 << 40),
        "chunked (now)": chunks,
    }.items():
        survey_module.SURVEY_RAY_CHUNK, mesh_module.RAY_CHUNK = survey_chunk, ray_chunk
        measured = reset()
        clock = time.perf_counter()
        logs[label] = simulate_survey(site, vehicle, wp, seed=0, profile=config.profile)
        elapsed = time.perf_counter() - clock
        scope = "" if measured else " (process peak: cannot reset it here)"
        print(
            f"  survey, {label}: {elapsed:.1f} s, {logs[label].n_rays / 1e6:.1f} M rays, "
            f"peak memory {peak():.2f} GB{scope}"
        )
    survey_module.SURVEY_RAY_CHUNK, mesh_module.RAY_CHUNK = chunks
    before, now = logs.values()
    same = np.array_equal(before.points, now.points) and np.array_equal(
        before.point_is_outlier, now.point_is_outlier
    )
    print(f"  the two logs are {'equal' if same else 'DIFFERENT'}")
    del logs, before
    return now


def _reconstruct_grid(site, log) -> None:
    """The reconstruction of the survey's cloud at the laser's grid (no limit: before) and at
    the grid :data:`replan.reconstruct.MAX_CELLS` allows (now), side by side: time, peak
    memory, faces and the error against the truth."""
    from experiments.worker import _peak_rss_gb as peak
    from experiments.worker import _reset_peak_rss as reset
    from replan.reconstruct import MAX_CELLS, reconstruct_mesh_timed

    for label, cells in {"no limit (before)": 0, f"max_cells {MAX_CELLS} (now)": None}.items():
        reset()
        clock = time.perf_counter()
        rec = reconstruct_mesh_timed(log.points, max_cells=cells)
        elapsed = time.perf_counter() - clock
        print(
            f"  reconstruction, {label}: {elapsed:.1f} s, peak memory {peak():.2f} GB, "
            f"{_mesh_summary(rec.mesh, site)}"
        )


def _mesh_summary(mesh, site) -> str:
    """A reconstruction's faces and its error against the site's truth, as printed."""
    from replan.reconstruct import reconstruction_error

    err = reconstruction_error(mesh, site)
    return (
        f"{mesh.n_faces} faces, error mean {err.mean_m * 100:.1f} cm, p95 {err.p95_m * 100:.1f} cm"
    )


def _online_thinning(site, vehicle, config) -> None:
    """The survey logging every return and the reconstruction thinning them on site (before)
    against the survey thinning its returns as it logs them (now, :class:`replan.reconstruct.
    OnlineThin`, as :func:`replan.mission.observe_initial` does past ``MAX_CELLS``), side by
    side: survey and reconstruction time, peak memory of both, points, faces, error."""
    from experiments.worker import _peak_rss_gb as peak
    from experiments.worker import _reset_peak_rss as reset
    from replan.reconstruct import reconstruct_mesh_timed

    wp = survey_waypoints(site, vehicle, config)
    params, coarse, thin_m = field_survey(site, config)
    if thin_m is None:
        print(f"  {site.name} is within MAX_CELLS: its survey logs every return")
        return
    fine = RangingParams()
    for label, (voxel, fan) in {
        "every return logged, thinned on site (before)": (None, fine),
        f"thinned at {thin_m * 100:.1f} cm as logged, {fine.rays_per_laser} rays (before)": (
            thin_m,
            fine,
        ),
        f"... and {coarse.rays_per_laser} rays per laser (now)": (thin_m, coarse),
    }.items():
        reset()
        clock = time.perf_counter()
        log = simulate_survey(
            site, vehicle, wp, seed=0, profile=config.profile, ranging=fan, thin_voxel_m=voxel
        )
        survey_s = time.perf_counter() - clock
        clock = time.perf_counter()
        if voxel is None:
            rec = reconstruct_mesh_timed(log.points, config.reconstruct)
        else:
            rec = reconstruct_mesh_timed(log.points, params, thinned=True)
        rec_s = time.perf_counter() - clock
        print(
            f"  {label}: survey {survey_s:.1f} s ({log.n_points / 1e6:.2f} M points), "
            f"reconstruction {rec_s:.1f} s ({_mesh_summary(rec.mesh, site)}), peak memory "
            f"{peak():.2f} GB"
        )
        del log, rec


def _height_grid(site, vehicle, config, repeats: int) -> None:
    """The survey simulation checking every placement of the hull with fcl (before) against
    the height grid settling those clear of the seabed first (now,
    :class:`replan.clearance._HeightGrid`), side by side: time (best of ``repeats``, the
    clearance indexes built anew in each) and whether the logs are the same."""
    wp = survey_waypoints(site, vehicle, config)
    _, ranging, voxel = field_survey(site, config)
    proven = clearance.ClearanceField._clear_of

    def unproven(self, hull, centres, grown_m):
        return np.zeros(len(centres), bool)

    times: dict[str, list[float]] = {"fcl alone (before)": [], "height grid first (now)": []}
    logs = {}
    try:
        for _ in range(repeats):
            for label, clear_of in zip(times, (unproven, proven), strict=True):
                clearance.ClearanceField._clear_of = clear_of
                clearance._INDEXES.clear()
                clock = time.perf_counter()
                logs[label] = simulate_survey(
                    site,
                    vehicle,
                    wp,
                    seed=0,
                    profile=config.profile,
                    ranging=ranging,
                    thin_voxel_m=voxel,
                )
                times[label].append(time.perf_counter() - clock)
    finally:
        clearance.ClearanceField._clear_of = proven
    before, now = (logs[label] for label in times)
    same = np.array_equal(before.points, now.points) and np.array_equal(
        before.trajectory, now.trajectory
    )
    (b, n) = (min(t) for t in times.values())
    print(
        f"  survey simulation, hull clearance by fcl alone (before) {b:.1f} s -> height grid "
        f"first (now) {n:.1f} s, {b / n:.2f}x (best of {repeats}); the same log: {same}"
    )


def literal_insertion_greedy(
    cands,
    faces,
    areas,
    start,
    W,
    min_cover,
    min_rate_m2_per_m=0.0,
    target_m2=np.inf,  # noqa: N803
    beyond_target=False,
    stop=None,
):
    """:func:`planners.costaware.insertion_greedy` as it was (before): every insertion prices
    every live node into every leg of the path again, O(nodes x path) each time."""
    nodes = Nodes.of(cands)
    V = cands.visibility[:, faces].astype(np.int32).tocsr()  # noqa: N806
    Vc = V.tocsc()  # noqa: N806
    gain, gain_m2 = np.asarray(V.sum(axis=1)).ravel(), V @ areas
    covered = np.zeros(faces.size, bool)
    path = [np.asarray(start, np.float64)[:4]]
    to_path, legs = cross_cost(nodes.pose, path[0], W), np.zeros(0)
    chosen, picked, stopped = [], [], False
    while True:
        reached = areas[covered].sum() >= target_m2 * (1 - 1e-12)
        if reached and not beyond_target:
            break
        live = np.flatnonzero(gain[nodes.row] > min_cover)
        if live.size == 0:
            break
        if stop is not None and stop():
            stopped = True
            break
        d = to_path[live]
        price = np.hstack([d[:, :-1] + d[:, 1:] - legs[None, :], d[:, -1:]])
        where = np.argmin(price, axis=1)
        best = price[np.arange(live.size), where]
        rate = gain_m2[nodes.row[live]] / np.maximum(best, MIN_PRICE_M)
        k = int(np.argmax(rate))
        if rate[k] < min_rate_m2_per_m or (
            reached and rate[k] < areas[covered].sum() / max(legs.sum(), MIN_PRICE_M)
        ):
            break
        node, slot = int(live[k]), int(where[k]) + 1
        chosen.insert(slot - 1, node)
        picked.append(node)
        path.insert(slot, nodes.pose[node])
        column = cross_cost(nodes.pose, nodes.pose[node], W)
        to_path = np.hstack([to_path[:, :slot], column, to_path[:, slot:]])
        legs = leg_costs(np.asarray(path), W)
        cols = V.indices[V.indptr[nodes.row[node]] : V.indptr[nodes.row[node] + 1]]
        new = cols[~covered[cols]]
        covered[new] = True
        gain -= np.asarray(Vc[:, new].sum(axis=1)).ravel().astype(gain.dtype)
        gain_m2 -= Vc[:, new] @ areas[new]
    rows, yaw = without_covered(nodes, V, chosen, picked)
    return rows, yaw, stopped


def _cost_benefit_selection(problem) -> None:
    """cost-benefit's plan with its greedy as it was (before, :func:`literal_insertion_greedy`)
    and as it is (now), side by side, with no budget to stop either: selection time and the
    check that the plans are equal."""
    problem = dataclasses.replace(problem, time_limit_s=3600.0)
    out = {}
    for label, greedy in {
        "literal (before)": literal_insertion_greedy,
        "now": stages.insertion_greedy,
    }.items():
        original, stages.insertion_greedy = stages.insertion_greedy, greedy
        try:
            plan = planners.make("cost-benefit").plan(problem)
        finally:
            stages.insertion_greedy = original
        out[label] = plan
        print(
            f"  cost-benefit, greedy {label}: selection {plan.stage_times_s['select']:.2f} s, "
            f"{plan.n_waypoints} way points, {plan.status}"
        )
    before, now = out.values()
    print(
        f"cost-benefit selection: {before.stage_times_s['select']:.2f} s -> "
        f"{now.stage_times_s['select']:.2f} s, "
        f"{before.stage_times_s['select'] / now.stage_times_s['select']:.1f}x; the same plan: "
        f"{digest(before) == digest(now)}"
    )


#: The side-by-sides: survey memory and the reconstruction's grid, online thinning and the
#: fan, the plans (the per-mesh caches and cost-benefit's greedy).
PARTS = ("survey", "thinning", "heights", "plans")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--terrain", default="field50", help="a field site (field50)")
    parser.add_argument(
        "--profile", default=DEFAULT_PROFILE, help=f"error profile ({DEFAULT_PROFILE})"
    )
    parser.add_argument("--survey-altitude", type=float, default=2.0, help="m (2)")
    parser.add_argument("--profile-out", type=Path, help="write a cProfile of the survey here")
    parser.add_argument("--repeats", type=int, default=2, help="plans per variant (2)")
    parser.add_argument(
        "--parts",
        nargs="+",
        choices=PARTS,
        default=list(PARTS),
        help="which side-by-sides to run (all; `plans` alone on field100: the survey at once "
        "would not fit in memory)",
    )
    args = parser.parse_args(argv)
    if args.terrain not in terrains.available("field") or args.repeats < 1:
        parser.error(
            f"--terrain {args.terrain} must be one of {terrains.available('field')} and "
            f"--repeats at least 1"
        )
    print(f"host: {platform.node()} {platform.machine()}, python {platform.python_version()}")
    site = terrains.load(args.terrain)
    vehicle = TRI_TON
    # the survey its README figures were measured on (no registration, the fixed clearance)
    config = MissionConfig.paper(
        profile=args.profile, survey_altitude_m=args.survey_altitude, **compare.SURVEY
    )
    if "survey" in args.parts:
        _reconstruct_grid(site, _survey_memory(site, vehicle, config))
    if "thinning" in args.parts:
        _online_thinning(site, vehicle, config)
    if "heights" in args.parts:
        _height_grid(site, vehicle, config, args.repeats)
    if "plans" not in args.parts:
        return 0
    profiler = cProfile.Profile() if args.profile_out else None
    clock = time.perf_counter()
    if profiler:
        profiler.enable()
    onsite = observe_initial(site, vehicle, config, seed=0)
    if profiler:
        profiler.disable()
        profiler.dump_stats(args.profile_out)
    total_s = time.perf_counter() - clock
    steps = onsite.stage_times_s
    print(
        f"site {site.name}: truth {site.mesh.n_faces} faces, believed {onsite.mesh.n_faces}"
        f"; survey + calculation {total_s:.1f} s (survey simulation "
        f"{total_s - sum(steps.values()):.1f} s, "
        + ", ".join(f"{k} {v:.1f} s" for k, v in steps.items())
        + f"); peak memory {_peak_rss_gb():.2f} GB"
    )
    problem = planning_problem(site, vehicle, config, onsite)
    shared_index, shared_grid = clearance._index, coverage._face_grid

    def index_per_field(mesh):
        return clearance._MeshIndex(mesh)

    def grid_per_call(mesh, d_max_m, subset=None):
        if subset is None:
            return shared_grid(mesh, d_max_m)
        return coverage._build_face_grid(mesh, d_max_m, subset)

    variants = {
        "per call (before)": (index_per_field, grid_per_call),
        "per mesh (now)": (shared_index, shared_grid),
    }
    times: dict[str, list[float]] = {label: [] for label in variants}
    for _ in range(args.repeats):
        for label, (index, grid) in variants.items():
            clearance._index, coverage._face_grid = index, grid
            clearance._INDEXES.clear()
            coverage._GRIDS.clear()
            clock = time.perf_counter()
            plan = planners.make("paper").plan(problem)
            times[label].append(time.perf_counter() - clock)
            stages = ", ".join(f"{k} {v:.2f}" for k, v in plan.stage_times_s.items())
            print(f"  paper, caches {label}: {times[label][-1]:.2f} s ({stages})")
    clearance._index, coverage._face_grid = shared_index, shared_grid
    _cost_benefit_selection(problem)
    before, now = min(times["per call (before)"]), min(times["per mesh (now)"])
    print(
        f"paper plan ({plan.n_waypoints} way points): {before:.2f} s -> {now:.2f} s, "
        f"{before / now:.2f}x (best of {args.repeats}); peak memory {_peak_rss_gb():.2f} GB"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
