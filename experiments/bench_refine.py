"""Benchmark the convex view refinement on the `paper` planner's plans.

On ``tank`` (planned on the reconstruction) and ``vents`` (planned on the ground truth), the
``paper`` plan (M = 6) before and after :func:`planners.refine.refine_views`: path length, cost
(length + W turning), views moved and reverted, cvxpy's solve time and the refinement's wall time
(checks included), and a strict re-check that every way point still covers all its intended faces.
Default parameters and a longer run (10 iterations) are both shown; a failing run is a row with
its error.

    python -m experiments.bench_refine
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import time
from dataclasses import asdict

import numpy as np
import pandas as pd

import planners
from planners.refine import RefineParams, refine_views
from replan import terrain as terrains
from replan.cost import plan_cost
from replan.coverage import visibility
from replan.mission import MissionConfig, observe_initial
from replan.planning import Plan, PlanningProblem
from replan.validation import seed_arg
from replan.vehicle import TRI_TON

#: terrain -> plan on the ground truth (vents' reconstruction leaves too little to plan for).
SCENES = {"tank": False, "vents": True}
PARAMS = {"default": RefineParams(), "10 iterations": RefineParams(max_iterations=10)}


def _faces_kept(problem: PlanningProblem, plan: Plan) -> bool:
    """Whether every way point covers all its intended faces (shared evaluator)."""
    for w in plan.waypoints:
        camera = problem.vehicle.camera(w.camera)
        vis = visibility(problem.mesh, w.pose[None, :], camera, problem.criteria, faces=w.faces)
        if not np.isin(w.faces, vis.indices).all():
            return False
    return True


def bench(seed: int = 0) -> pd.DataFrame:
    rows = []
    for name, on_truth in SCENES.items():
        try:
            config = MissionConfig.paper(plan_on_truth=on_truth)
            terrain = terrains.load(name)
            onsite = observe_initial(terrain, TRI_TON, config, seed=seed)
            problem = PlanningProblem(
                onsite.mesh,
                onsite.report,
                TRI_TON,
                onsite.start,
                config.criteria,
                limits=terrain.limits(TRI_TON),
            )
            plan = planners.make("paper", min_cover=6).plan(problem, seed=seed)
            before = plan_cost(plan, problem.W)
        except Exception as exc:  # a failing scene is a row, the benchmark goes on
            rows.append({"terrain": name, "error": repr(exc)})
            continue
        for label, params in PARAMS.items():
            row = {"terrain": name, "params": label, "views": plan.n_waypoints}
            try:
                clock = time.perf_counter()
                result = refine_views(problem, plan.waypoints, params, start=plan.start)
                wall_s = time.perf_counter() - clock
                # the paper's legs are straight, so the refined plan's legs are straight too
                refined = dataclasses.replace(plan, waypoints=result.waypoints, legs=())
                after = plan_cost(refined, problem.W)
                row |= {
                    "status": result.status,
                    "length_before_m": before.length_m,
                    "length_after_m": after.length_m,
                    "saved_pct": 100 * (1 - after.length_m / before.length_m),
                    "cost_before_m": before.cost,
                    "cost_after_m": after.cost,
                    "moved": int(result.moved.sum()),
                    "reverted": int(result.reverted.sum()),
                    "solve_s": result.solve_time_s,
                    "refine_s": wall_s,
                    "faces_kept": _faces_kept(problem, refined),
                }
            except Exception as exc:
                row["error"] = repr(exc)
            rows.append(row)
    return pd.DataFrame(rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=seed_arg(), default=0)
    args = parser.parse_args(argv)
    print(
        f"host: {platform.node()} {platform.processor() or platform.machine()}, "
        f"python {platform.python_version()}, seed {args.seed}"
    )
    for label, params in PARAMS.items():
        print(f"params {label}: {asdict(params)}")
    table = bench(args.seed)
    print(table.round(3).to_string(index=False))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
