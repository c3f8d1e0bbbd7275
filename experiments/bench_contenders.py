"""Benchmark of every registered planner on `tank` and `vents`: time of each stage, the
selection solver's status, the share of straight transit legs, and what the plan achieves.

All planners of a terrain share one survey and mesh (the same seed), so the differences are
the planners'. Run: ``python -m experiments.bench_contenders [--terrains tank vents]
[--planners ...] [--seed S]``.
"""

from __future__ import annotations

import argparse
import platform
import time

import pandas as pd

import planners
from replan import terrain as terrains
from replan.mission import MissionConfig, observe_initial, run_mission
from replan.validation import seed_arg
from replan.vehicle import TRI_TON


def bench(terrain_names: list[str], planner_names: list[str], seed: int = 0) -> pd.DataFrame:
    rows = []
    config = MissionConfig.paper()
    for terrain_name in terrain_names:
        terrain = terrains.load(terrain_name, seed=seed)
        clock = time.perf_counter()
        onsite = observe_initial(terrain, TRI_TON, config, seed=seed)
        survey_s = time.perf_counter() - clock
        for name in planner_names:
            clock = time.perf_counter()
            mission = run_mission(
                terrain, planners.make(name), TRI_TON, config, seed=seed, onsite=onsite
            )
            wall_s = time.perf_counter() - clock
            plan, final = mission.plan, mission.table().iloc[-1]
            select, transit = plan.stats.get("select", {}), plan.stats.get("transit", {})
            row = {
                "terrain": terrain_name,
                "planner": name,
                "faces": onsite.mesh.n_faces,
                "uncovered": int(onsite.report.uncovered.size),
                "status": plan.status,
                "selection": select.get("status", ""),
                "views": plan.n_waypoints,
                "straight_legs": f"{transit.get('straight', plan.n_waypoints)}/{plan.n_waypoints}",
                "coverage": round(final.coverage, 3),
                "coverage_truth": round(final.coverage_truth, 3),
                "cost_m": round(final.cost, 1),
                "min_clearance_m": round(final.min_clearance_m, 2),
                "plan_s": round(sum(plan.stage_times_s.values()), 2),
                "mission_s": round(wall_s, 1),
                "survey_mesh_s": round(survey_s, 1),
            }
            row |= {f"{k}_s": round(v, 2) for k, v in plan.stage_times_s.items()}
            rows.append(row)
    return pd.DataFrame(rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--terrains", nargs="+", default=["tank", "vents"])
    parser.add_argument("--planners", nargs="+", default=planners.available())
    parser.add_argument("--seed", type=seed_arg(), default=0)
    args = parser.parse_args(argv)
    print(f"host: {platform.node()} {platform.machine()}, python {platform.python_version()}")
    table = bench(args.terrains, args.planners, args.seed)
    with pd.option_context("display.width", 250, "display.max_columns", 40):
        print(table.to_string(index=False, na_rep=""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
