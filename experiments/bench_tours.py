"""Benchmark of the heading tours: OR-Tools' guided local search (the planners' default, a
solution budget of 50) against PyVRP (a free view's heading copies one client group), on the
selections the planners make on the invariant suite's scenes, side by side.

Prints per scene and planner: the views toured, each method's tour cost (length + W·turn) and
the ordering stage's time, and PyVRP's cost change.

Run: ``python -m experiments.bench_tours`` (or ``replan bench tours``).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

import pandas as pd

#: The planners whose selections are toured (a set cover, the cost-aware one).
PLANNERS = ("ilp+ortools", "cost-benefit")
METHODS = ("ortools", "pyvrp")


def main(argv: list[str] | None = None) -> int:
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args(argv)
    import planners
    from experiments import bench_plans
    from planners.stages import HeadingTour

    rows = []
    for scene in bench_plans.SCENES:
        problem = bench_plans.problem(scene, time_limit_s=50.0)
        for name in PLANNERS:
            base = planners.planner_class(name)
            row = {"scene": scene, "planner": name}
            for method in METHODS:
                plan = dataclasses.replace(base, ordering=HeadingTour(method)).plan(problem)
                order = plan.stats["order"]
                row["views"] = order["waypoints"]
                row[f"{method}_cost"] = round(order["cost"], 2)
                row[f"{method}_s"] = round(order["time_s"], 2)
            row["pyvrp_change_%"] = round(100 * (row["pyvrp_cost"] / row["ortools_cost"] - 1), 1)
            rows.append(row)
    print(pd.DataFrame(rows).to_string(index=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
