"""Benchmark of the calculation phase and of Algorithm 1.

1. The calculation phase on `tank` (reconstruct, evaluate, plan with `paper`), per stage; the
   paper's took 50 s on a 1.6 GHz Intel Atom.
2. `screen_views` (exact counts over a sparse matrix) against the literal transcription of
   Algorithm 1, side by side on sizes the literal one can finish (identical selections
   asserted), then alone on 20,000 candidates x 20,000 faces.

Run: ``python -m experiments.bench_planning [--quick]``.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np
import pandas as pd
import scipy.sparse as sp

import planners
from planners.selection import screen_views, screen_views_literal
from replan import terrain as terrains
from replan.mission import MissionConfig, observe_initial
from replan.planning import PlanningProblem
from replan.vehicle import TRI_TON


def calculation_phase(seed: int = 0, repeats: int = 3) -> pd.DataFrame:
    """Stage times of the calculation phase on tank (best of ``repeats``)."""
    tank = terrains.load("tank")
    config = MissionConfig.paper()
    rows = []
    for _ in range(repeats):
        onsite = observe_initial(tank, TRI_TON, config, seed=seed)
        problem = PlanningProblem(
            onsite.mesh,
            onsite.report,
            TRI_TON,
            onsite.start,
            config.criteria,
            limits=tank.limits(TRI_TON),
        )
        clock = time.perf_counter()
        plan = planners.make("paper").plan(problem, seed=seed)
        plan_s = time.perf_counter() - clock
        row = dict(onsite.stage_times_s)
        row |= {f"plan.{k}": v for k, v in plan.stage_times_s.items()}
        row["plan"] = plan_s
        row["total"] = row["reconstruct"] + row["evaluate"] + plan_s
        row["faces"] = onsite.mesh.n_faces
        row["uncovered"] = int(onsite.report.uncovered.size)
        row["waypoints"] = plan.n_waypoints
        rows.append(row)
    table = pd.DataFrame(rows)
    return table.loc[[int(table["total"].idxmin())]]


def random_visibility(n: int, per_row: int, seed: int) -> sp.csr_matrix:
    """(n, n) bool: each candidate covers ``per_row`` faces near its own (as view points do)."""
    rng = np.random.default_rng(seed)
    rows = np.repeat(np.arange(n), per_row)
    cols = (rows + rng.integers(-5 * per_row, 5 * per_row, rows.size)) % n
    return sp.csr_matrix((np.ones(rows.size, bool), (rows, cols)), shape=(n, n))


def screening(sizes: list[int], big: int, per_row: int = 40, min_cover: int = 6) -> pd.DataFrame:
    rows = []
    for n in sizes + [big]:
        S = random_visibility(n, per_row, seed=n)
        clock = time.perf_counter()
        fast = screen_views(S, min_cover)
        fast_s = time.perf_counter() - clock
        row = {
            "candidates x faces": f"{n} x {n}",
            "nnz": S.nnz,
            "selected": fast.size,
            "screen_views_s": round(fast_s, 4),
        }
        if n != big:
            clock = time.perf_counter()
            literal = screen_views_literal(S, min_cover)
            literal_s = time.perf_counter() - clock
            assert np.array_equal(fast, literal), "screen_views differs from Algorithm 1"
            row |= {"literal_s": round(literal_s, 3), "speed_up": round(literal_s / fast_s, 1)}
        rows.append(row)
    return pd.DataFrame(rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args(argv)
    print(
        f"host: {platform.node()} {platform.processor() or platform.machine()}, "
        f"python {platform.python_version()}"
    )
    calc = calculation_phase(repeats=1 if args.quick else 3)
    print("\nCalculation phase on tank, seconds (best run):")
    print(calc.round(3).to_string(index=False))
    sizes = [500, 1000] if args.quick else [500, 1000, 2000, 4000]
    print("\nAlgorithm 1: screen_views vs literal transcription (identical selections):")
    print(screening(sizes, big=5000 if args.quick else 20000).to_string(index=False))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
