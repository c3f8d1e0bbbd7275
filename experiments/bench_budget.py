"""Whether every planner keeps its planning budget: each registered planner on `vents` and
`field20` (sea survey, seed 0) at budgets of 1, 5 and 20 s, the wall clock of ``plan`` against
the budget's allowance (the budget + 10 % + 0.5 s) and the status the plan reports.

A plan that overruns is a defect of the budget (:mod:`planners.budget`); a plan stopped by it
must say ``time_limit`` (or the status of a real failure), never ``ok``. Usage::

    replan bench budget                      # the whole grid (about 15 min on 2 cores)
    replan bench budget --terrains vents --budgets 1
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import pandas as pd
from tqdm import tqdm

import planners
from experiments.compare import SURVEY
from replan.mission import MissionConfig, observe_initial, planning_problem
from replan.planning import PlanningProblem
from replan.terrain import load
from replan.vehicle import TRI_TON

TERRAINS = ("vents", "field20")
BUDGETS_S = (1.0, 5.0, 20.0)


def allowance_s(budget_s: float) -> float:
    """How long a plan under ``budget_s`` may take: the budget + 10 % + 0.5 s."""
    return 1.1 * budget_s + 0.5


def problem(terrain_name: str, seed: int = 0) -> PlanningProblem:
    """The first calculation phase's problem on ``terrain_name`` after the sea survey."""
    terrain = load(terrain_name, seed=seed)
    # the problems its README figures were measured on: the sea survey, the fixed clearance
    config = MissionConfig.paper(profile="sea", **SURVEY)
    return planning_problem(
        terrain, TRI_TON, config, observe_initial(terrain, TRI_TON, config, seed=seed)
    )


def measure(problem: PlanningProblem, name: str, budget_s: float, seed: int = 0) -> dict:
    """One plan of planner ``name`` within ``budget_s``: its wall clock and status."""
    planner = planners.make(name)
    clock = time.perf_counter()
    plan = planner.plan(dataclasses.replace(problem, time_limit_s=budget_s), seed=seed)
    wall = time.perf_counter() - clock
    return {
        "planner": name,
        "budget_s": budget_s,
        "wall_s": round(wall, 2),
        "allowance_s": allowance_s(budget_s),
        "kept": wall <= allowance_s(budget_s),
        "status": plan.status,
        "waypoints": plan.n_waypoints,
    }


def run(terrains=TERRAINS, budgets=BUDGETS_S, names=None, progress: bool = True) -> pd.DataFrame:
    names = list(names or planners.available())
    rows = []
    bar = tqdm(total=len(terrains) * len(budgets) * len(names), disable=not progress)
    for terrain_name in terrains:
        p = problem(terrain_name)
        for budget_s in budgets:
            for name in names:
                bar.set_description(f"{terrain_name} {name} {budget_s:g} s")
                rows.append({"terrain": terrain_name} | measure(p, name, budget_s))
                bar.update()
    bar.close()
    return pd.DataFrame(rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--terrains", nargs="+", default=list(TERRAINS))
    parser.add_argument("--budgets", nargs="+", type=float, default=list(BUDGETS_S))
    parser.add_argument("--planners", nargs="+", default=planners.available())
    args = parser.parse_args(argv)
    unknown = sorted(set(args.planners) - set(planners.available()))
    if unknown:
        parser.error(f"unknown planners {unknown}; known: {', '.join(planners.available())}")
    if any(not (0 < b <= 3_600) for b in args.budgets):
        parser.error(f"--budgets must be in (0, 3600] s; got {args.budgets}")
    table = run(args.terrains, args.budgets, args.planners)
    print(table.to_string(index=False))
    over = table[~table["kept"]]
    print(f"\n{len(table) - len(over)} of {len(table)} plans kept their budget")
    return 1 if len(over) else 0


if __name__ == "__main__":
    raise SystemExit(main())
