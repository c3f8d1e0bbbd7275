"""Benchmark: the initial survey simulation and the on-site mesh generation of a terrain.

Run ``python -m experiments.bench_survey [--terrain tank] [--seed 0] [--repeat 3]``. Prints the
point and face counts, each step's time (median over the repeats), the total against the 3 s
target, the ray-casting ratio of one embree call for all samples against one call per terrain
sample, the reconstruction error and, for ``tank``, Tables III/IV.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import numpy as np

from replan.reconstruct import (
    ReconstructParams,
    decimate,
    reconstruction_error,
    remove_noise,
    split_long_edges,
    tank_tables,
    triangulate,
    voxel_thin,
)
from replan.survey import RangingParams, fly_waypoints, laser_rays, lawnmower, simulate_survey
from replan.terrain import load
from replan.validation import seed_arg
from replan.vehicle import TRI_TON

TARGET_S = 3.0


def _timed(fn, *args, **kwargs):
    t = time.perf_counter()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - t


def run_once(terrain, seed: int, params: ReconstructParams) -> tuple[dict[str, float], dict]:
    """One survey and reconstruction; returns the seconds per step and the counts."""
    step: dict[str, float] = {}
    wp, step["lawnmower"] = _timed(lawnmower, terrain)
    log, step["simulate_survey"] = _timed(simulate_survey, terrain, TRI_TON, wp, seed=seed)
    thinned, step["voxel_thin"] = _timed(voxel_thin, log.points, params.thin)
    (denoised, _), step["remove_noise"] = _timed(remove_noise, thinned[0], params.noise)
    mesh, step["triangulate"] = _timed(triangulate, denoised, params.triangulate)
    decimated, step["decimate"] = _timed(decimate, mesh, params.decimate)
    final, step["split_long_edges"] = _timed(split_long_edges, decimated, params.max_edge_m)
    counts = {
        "waypoints": len(wp),
        "rays": log.n_rays,
        "points": log.n_points,
        "points_thinned": len(thinned[0]),
        "points_denoised": len(denoised),
        "faces_triangulated": mesh.n_faces,
        "faces_decimated": decimated.n_faces,
        "faces": final.n_faces,
        "log": log,
        "mesh": final,
    }
    return step, counts


def ray_casting_ratio(terrain, repeat: int) -> tuple[float, float, int]:
    """Seconds to cast the survey's laser rays in one call, and in one call per terrain sample."""
    flight = fly_waypoints(terrain, TRI_TON, lawnmower(terrain), periodic_images=False)
    t = np.arange(0.0, flight.end_time_s + 1e-9, TRI_TON.terrain_sample_s)
    n_per = len(TRI_TON.lasers) * RangingParams().rays_per_laser
    origins, dirs = laser_rays(TRI_TON, flight.poses_at(t), RangingParams().rays_per_laser)
    max_m = RangingParams().max_range_m
    terrain.mesh.first_hit(origins[:10], dirs[:10])  # build the scene outside the timing
    one, per = [], []
    for _ in range(repeat):
        one.append(_timed(terrain.mesh.first_hit, origins, dirs, max_m)[1])
        start = time.perf_counter()
        for k in range(len(t)):
            sl = slice(k * n_per, (k + 1) * n_per)
            terrain.mesh.first_hit(origins[sl], dirs[sl], max_m)
        per.append(time.perf_counter() - start)
    return statistics.median(one), statistics.median(per), len(origins)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--terrain", default="tank")
    parser.add_argument("--seed", type=seed_arg(), default=0)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)

    terrain, load_s = _timed(load, args.terrain, args.seed)
    terrain.mesh.first_hit(np.zeros((1, 3)), np.array([[0.0, 0.0, -1.0]]))  # embree scene
    params = ReconstructParams()
    runs = [run_once(terrain, args.seed, params) for _ in range(max(args.repeat, 1))]
    steps = {k: statistics.median(r[0][k] for r in runs) for k in runs[0][0]}
    counts = runs[-1][1]
    total = sum(steps.values())

    print(f"# survey + mesh generation: {args.terrain}, seed {args.seed}")
    print(
        f"host: {platform.node()} ({platform.processor() or platform.machine()}), "
        f"python {platform.python_version()}; median of {len(runs)} run(s); "
        f"terrain load {load_s:.2f} s (not counted)"
    )
    print()
    print(f"{'step':<20}{'seconds':>10}{'share':>8}   out")
    out = {
        "lawnmower": f"{counts['waypoints']} way points",
        "simulate_survey": f"{counts['rays']} rays -> {counts['points']} points",
        "voxel_thin": f"{counts['points_thinned']} points",
        "remove_noise": f"{counts['points_denoised']} points",
        "triangulate": f"{counts['faces_triangulated']} faces",
        "decimate": f"{counts['faces_decimated']} faces",
        "split_long_edges": f"{counts['faces']} faces",
    }
    for k, v in steps.items():
        print(f"{k:<20}{v:>10.3f}{v / total:>8.0%}   {out[k]}")
    verdict = "under" if total < TARGET_S else "OVER"
    print(f"{'total':<20}{total:>10.3f}{'':>8}   {verdict} the {TARGET_S:.0f} s target")

    one, per, n_rays = ray_casting_ratio(terrain, max(args.repeat, 1))
    print()
    print(
        f"ray casting of the survey's {n_rays} laser rays: one embree call {one:.3f} s, "
        f"one call per terrain sample {per:.3f} s (x{per / one:.2f})"
    )

    error = reconstruction_error(counts["mesh"], terrain)
    print()
    print(
        f"reconstruction error (both directions): mean {1000 * error.mean_m:.1f} mm, "
        f"p95 {1000 * error.p95_m:.1f} mm, max {1000 * error.max_m:.0f} mm; "
        f"mesh->truth mean {1000 * error.mesh_to_terrain_mean_m:.1f} mm, "
        f"truth->mesh mean {1000 * error.terrain_to_mesh_mean_m:.1f} mm"
    )
    if args.terrain == "tank":
        floor = reconstruction_error(counts["mesh"], terrain, within_xy_m=(1.5, 4.5, -3.0, 3.0))
        print(
            f"on the floor (x 1.5-4.5 m): mean {1000 * floor.mean_m:.1f} mm, "
            f"p95 {1000 * floor.p95_m:.1f} mm, max {1000 * floor.max_m:.0f} mm"
        )
        print()
        print("Tables III/IV: the tank measured from the cloud")
        print(tank_tables(counts["log"].points, params).round(1).to_string(index=False))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
