"""The `risk_check` experiment: do plans collide as often as they predict?

Many sea missions (`paper`, one round, the depth filter and terrain-relative fixes, the clearance
of a 1 % risk budget) on the benchmark terrains; each plan predicts its own collision
probability (:func:`replan.risk.collision_probability`). Writes ``results/risk_check/``:
``runs.csv`` and ``table.md``: per terrain and in all, the missions, the mean predicted
probability, the collisions observed with their 95 % (Clopper-Pearson) interval, and whether the
predicted count lies within the 95 % range of the observed (the predictions are each mission's
own, so the expected count is their sum, with the variance of a sum of Bernoulli trials).

Run: ``replan experiment risk_check [--seeds N] [--force] [--dask-local N]``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import numpy as np
import pandas as pd
from scipy.stats import binomtest

from experiments import analysis, runner
from experiments.config import ExperimentConfig, PlannerSpec
from experiments.store import write_text
from replan.mission import MissionConfig
from replan.navigation import NavigationParams

NAME = "risk_check"
PLANNER = "paper"
RISK = 0.01
MISSION = MissionConfig.paper(
    profile="sea",
    survey_pattern="credited",
    survey_overlap=0.2,
    navigation=NavigationParams.aided(),
    risk=RISK,
)


def config(seeds: int = 40, terrains: Sequence[str] | None = None) -> ExperimentConfig:
    from replan import terrain as terrain_registry

    return ExperimentConfig(
        name=NAME,
        terrains=tuple(terrains or terrain_registry.available("tank")),
        planners=(PlannerSpec(PLANNER),),
        seeds=tuple(range(seeds)),
        mission=MISSION,
    )


def consistency(predicted: np.ndarray, collided: np.ndarray) -> dict:
    """Observed collisions against the missions' own predictions: the rate with its 95 %
    Clopper-Pearson interval, the expected count sum(p) and its two-sided 95 % range
    (sum(p) +- 1.96 sqrt(sum p (1 - p))), and whether the observed count lies in it."""
    p = np.asarray(predicted, np.float64)
    k, n = int(np.sum(collided)), int(len(p))
    ci = binomtest(k, n).proportion_ci(0.95) if n else None
    expected = float(p.sum())
    spread = 1.96 * float(np.sqrt(np.sum(p * (1 - p))))
    low, high = expected - spread, expected + spread
    return {
        "missions": n,
        "predicted risk (mean)": float(p.mean()) if n else np.nan,
        "collisions": k,
        "rate": k / n if n else np.nan,
        "rate 95% low": ci.low if ci else np.nan,
        "rate 95% high": ci.high if ci else np.nan,
        "expected collisions": expected,
        "consistent": bool(n and (low <= k <= high or (k == 0 and expected < 3.0))),
    }


def table(rows: pd.DataFrame) -> pd.DataFrame:
    """Per terrain and in all: :func:`consistency`, the clearance the plans kept, the hull's
    closest true pass and the passes within :data:`experiments.analysis.NEAR_PASS_M`."""
    last = analysis.final_phase(rows)
    last = last[last["status"] != "failed"]
    hit = analysis.collided_runs(rows)
    last = last.assign(hit=last["run_id"].isin(hit))
    groups = [*last.groupby("terrain", sort=False), ("all", last)]
    return pd.DataFrame(
        [
            {"terrain": t}
            | consistency(g["predicted_risk"].to_numpy(), g["hit"].to_numpy())
            | {
                "clearance kept (m)": f"{g['clearance_m'].min():.2f}-{g['clearance_m'].max():.2f}",
                "closest true pass (m)": float(g["min_clearance_truth_m"].min()),
                f"passes < {analysis.NEAR_PASS_M} m": int(
                    (g["min_clearance_truth_m"] < analysis.NEAR_PASS_M).sum()
                ),
            }
            for t, g in groups
        ]
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="replan experiment risk_check", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--seeds", type=int, default=40, help="seeds per terrain (default 40)")
    runner.add_executor_arguments(parser)
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error(f"--seeds must be at least 1; got {args.seeds}")
    cfg = config(args.seeds)
    try:
        rows, wall_s = runner.run_from_args(cfg, args)
    except runner.Interrupted as stop:
        print(f"\n{stop}", file=sys.stderr)
        return 130
    rows = rows[rows["run_id"].isin({r.run_id for r in cfg.runs()})]
    result = table(rows)
    intro = (
        f"`{PLANNER}`, one round, `sea` profile, survey tracks spaced by criterion [c]; the "
        f"depth filter and terrain-relative fixes on; clearance from a {RISK:.0%} risk budget "
        "(`replan.risk`). Each plan's predicted collision probability against the collisions "
        "observed (the hull touching the true seabed), with a 95 % Clopper-Pearson interval; "
        "`consistent`: the observed count lies within the 95 % range of the count the "
        "predictions expect (or none was observed and fewer than 3 were expected)."
    )
    page = analysis.results_page(
        "risk_check: predicted against observed collisions", intro, rows, wall_s, result.round(4)
    )
    write_text(args.out / NAME / "table.md", page)
    with pd.option_context("display.width", 220, "display.max_columns", 20):
        print(result.round(4).to_string(index=False))
    n_failed = runner.report_failures(rows, ("terrain", "seed", "error"))
    return 1 if n_failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
