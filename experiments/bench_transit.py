"""Benchmark OMPL transit: the all-pairs transit matrix for 200 view points and planned legs.

Per terrain (``tank``, ``vents``; a terrain that fails to load is a row with its error):
200 view points drawn uniformly 1-2.5 m above the terrain and kept if free; the time of the
all-pairs matrix, the share of straight pairs, unreachable pairs; then single legs planned with
RRT-Connect for a sample of the blocked pairs: time per leg, status, strict re-validation, and the
roadmap's stretch (matrix length / planned length).

    python -m experiments.bench_transit [--quick] [--out DIR]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pandas as pd

from planners.free_space import FreeSpace, TransitParams, validate_path
from planners.ompl_transit import plan_leg
from planners.roadmap import transit_cost_matrix
from replan import terrain as terrains
from replan.validation import seed_arg
from replan.vehicle import TANK_LIMITS

TERRAINS = ("tank", "vents")
N_VIEWS = 200
ALTITUDE_RANGE_M = (1.0, 2.5)


def sample_view_points(t: terrains.Terrain, space: FreeSpace, n: int, seed: int) -> np.ndarray:
    """(<= n, 3) float64: free points drawn uniformly above the terrain at 1-2.5 m altitude."""
    rng = np.random.default_rng(seed)
    lim = space.limits
    out: list[np.ndarray] = []
    found = 0
    for _ in range(20):
        m = 4 * n
        xy = np.column_stack(
            [rng.uniform(lim.x_min_m, lim.x_max_m, m), rng.uniform(lim.y_min_m, lim.y_max_m, m)]
        )
        z = t.surface_z(xy) + rng.uniform(*ALTITUDE_RANGE_M, m)
        pts = np.column_stack([xy, z])
        pts = pts[np.isfinite(z)]
        pts = pts[space.valid(pts)]
        out.append(pts)
        found += len(pts)
        if found >= n:
            break
    return np.vstack(out)[:n]


def bench_terrain(name: str, n_views: int, n_legs: int, params: TransitParams, seed: int) -> dict:
    row: dict = {"terrain": name, "views": n_views, "seed": seed}
    try:
        t = terrains.load(name)
    except Exception as exc:  # noqa: BLE001 - a terrain that fails is a row, not a crash
        row["status"] = f"load failed: {type(exc).__name__}: {exc}"
        return row
    clock = time.perf_counter()
    space = FreeSpace.for_params(t.mesh, TANK_LIMITS, params)
    views = sample_view_points(t, space, n_views, seed)
    space.valid(views[:1])  # builds the KD-tree and embree scene outside the timing
    row["setup_s"] = round(time.perf_counter() - clock, 2)
    row["views"] = len(views)
    matrix = transit_cost_matrix(space, views, params, seed=seed)
    n = matrix.n
    pairs = n * (n - 1) // 2
    row.update(
        status="ok",
        matrix_s=round(matrix.time_s, 2),
        pairs=pairs,
        straight_share=round(matrix.straight_share, 3),
        blocked_pairs=int(np.triu(~matrix.straight, 1).sum()),
        unreachable_pairs=matrix.n_unreachable,
        invalid_views=int((~matrix.valid_endpoints).sum()),
        roadmap_nodes=len(matrix.roadmap_nodes),
    )
    blocked = np.argwhere(np.triu(~matrix.straight & np.isfinite(matrix.length), 1))
    rng = np.random.default_rng(seed)
    pick = blocked[rng.permutation(len(blocked))[:n_legs]]
    times, statuses, stretch, strict_ok, replanned = [], [], [], [], 0
    for k, (i, j) in enumerate(pick):
        leg = plan_leg(space, views[i], views[j], params, seed=seed + k)
        times.append(leg.time_s)
        statuses.append(leg.status)
        replanned += "planned again" in leg.note
        if leg.ok:
            strict_ok.append(validate_path(space, leg.path, params.strict_resolution_m).ok)
            stretch.append(matrix.length[i, j] / leg.length_m)
    row.update(
        legs=len(pick),
        legs_planned=statuses.count("planned"),
        legs_straight=statuses.count("straight"),
        legs_failed=statuses.count("failed"),
        legs_time_limit=statuses.count("time_limit"),
        leg_s_mean=round(float(np.mean(times)), 3) if times else np.nan,
        leg_s_max=round(float(np.max(times)), 3) if times else np.nan,
        legs_strict_ok=int(np.sum(strict_ok)),
        legs_replanned_strict=replanned,
        roadmap_stretch_median=round(float(np.median(stretch)), 3) if stretch else np.nan,
        notes=" | ".join(matrix.notes)[:200],
    )
    return row


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer planned legs")
    parser.add_argument("--seed", type=seed_arg(), default=0)
    parser.add_argument("--out", type=Path, default=None, help="write transit.csv here")
    args = parser.parse_args(argv)
    params = TransitParams()
    n_legs = 5 if args.quick else 30
    print(
        f"host {platform.node()} ({platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores), python {platform.python_version()}, seed {args.seed}"
    )
    print(f"params {asdict(params)}, limits {TANK_LIMITS}")
    rows = [bench_terrain(name, N_VIEWS, n_legs, params, args.seed) for name in TERRAINS]
    table = pd.DataFrame(rows)
    with pd.option_context("display.width", 200, "display.max_columns", None):
        print(table.drop(columns=["notes"], errors="ignore").T.to_string(header=False))
    for row in rows:
        if row.get("notes"):
            print(f"{row['terrain']}: {row['notes']}")
    if args.out is not None:
        from replan.atomic import atomic_write

        with atomic_write(args.out / "transit.csv") as tmp:
            table.to_csv(tmp, index=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
