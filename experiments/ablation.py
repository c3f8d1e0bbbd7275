"""The `ablation` experiment: what each part of closing the loop at sea buys.

Every part on (`all`: :class:`replan.mission.MissionConfig`'s defaults, the mission flown at
sea: the survey's track-to-track registration, the depth filter, terrain-relative fixes on
every flight, the risk-bounded clearance at a 1 % budget, robust views, up to two rounds while
a round gains at least 0.002 of the believed mesh), then each switched off in turn, and nothing
(`none`: dead reckoning on the raw sensors, the profile's fixed clearance, one round, as the
comparisons before these parts were made), on the benchmark terrains in the `sea` profile with
`ilp+ortools`. Writes ``results/ablation/``: ``runs.csv`` and ``table.md`` (per terrain
and variant: truth coverage and its share of the coverable ceiling where
``results/ceiling`` has it, believed − truth, collisions, passes within 0.1 m of the true
seabed, the predicted collision probability, path cost, duration, calculation time).

Run: ``replan experiment ablation [--quick] [--seeds N] [--force] [--dask-local N]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from experiments import analysis, ceiling, compare, runner
from experiments.config import ExperimentConfig, PlannerSpec
from experiments.store import quick_name, write_text
from replan.mission import MissionConfig
from replan.navigation import NavigationParams

NAME = "ablation"
PLANNER = "ilp+ortools"
QUICK_TERRAINS = ("tank", "vents")
#: Everything on: the mission's defaults.
ALL = MissionConfig()
#: variant -> the changes to :data:`ALL` that switch one part off.
VARIANTS: dict[str, dict] = {
    "all": {},
    "no registration": {"navigation": dataclasses.replace(ALL.navigation, register_survey=False)},
    "no terrain fixes": {"navigation": dataclasses.replace(ALL.navigation, terrain_fixes=False)},
    "no depth filter": {"navigation": dataclasses.replace(ALL.navigation, depth_filter_s=0.0)},
    "fixed clearance": {"risk": None, "clearance_m": ALL.profile.clearance_m},
    "no robust views": {"robust_views": False},
    "one round": {"rounds": 1},
    "none": {
        "navigation": NavigationParams(),
        "risk": None,
        "clearance_m": ALL.profile.clearance_m,
        "robust_views": False,
        "rounds": 1,
    },
}


def configs(terrains: Sequence[str], seeds: Sequence[int]) -> list[ExperimentConfig]:
    """One experiment per variant, all into ``results/ablation/`` (the variant is the
    planner's label)."""
    return [
        ExperimentConfig(
            name=NAME,
            terrains=tuple(terrains),
            planners=(PlannerSpec(PLANNER, label=variant),),
            seeds=tuple(seeds),
            mission=ALL.replace(**changes),
        )
        for variant, changes in VARIANTS.items()
    ]


def table(rows: pd.DataFrame, ceiling: pd.DataFrame | None = None) -> pd.DataFrame:
    """Per terrain and variant: means over seeds of the last round, collisions and near
    passes counted; ``share of ceiling`` where ``ceiling`` (terrain, seed, ceiling) has the
    run's terrain and seed."""
    last = analysis.final_phase(rows)  # path cost, duration and calc time over the rounds
    last = last[last["status"] != "failed"].copy()
    last["believed - truth"] = last["coverage"] - last["coverage_truth"]
    last["rounds_flown"] = last["run_id"].map(
        rows[rows["phase"] != "initial"].groupby("run_id").size()
    )
    last["near"] = last["min_clearance_truth_m"] < analysis.NEAR_PASS_M
    hit = analysis.collided_runs(rows)
    last["collided_any"] = last["run_id"].isin(hit)
    order = {v: k for k, v in enumerate(VARIANTS)}
    out = (
        last.groupby(["terrain", "planner"], sort=False)
        .agg(
            runs=("run_id", "size"),
            truth=("coverage_truth", "mean"),
            believed_minus_truth=("believed - truth", "mean"),
            collisions=("collided_any", "sum"),
            near_passes=("near", "sum"),
            predicted_risk=("predicted_risk", "mean"),
            clearance_m=("clearance_m", "mean"),
            rounds=("rounds_flown", "mean"),
            path_cost_m=("cost", "mean"),
            duration_s=("duration_s", "mean"),
            calc_time_s=("calc_time_s", "mean"),
        )
        .reset_index()
    )
    share = compare.share_of_ceiling(rows, ceiling)
    if len(share):
        out = out.merge(share[["terrain", "planner", "share_of_ceiling_mean"]], how="left")
        out.insert(4, "share of ceiling", out.pop("share_of_ceiling_mean"))
    out = out.rename(columns={"planner": "variant", "believed_minus_truth": "believed - truth"})
    out["_o"] = out["variant"].map(order)
    return out.sort_values(["terrain", "_o"], kind="stable").drop(columns="_o")


def _ceiling(results: Path) -> pd.DataFrame:
    """The coverable ceilings committed beside the ablation (empty if none)."""
    return ceiling.ceiling_by_terrain_seed(results / ceiling.NAME)


def main(argv: Sequence[str] | None = None) -> int:
    from replan import terrain as terrains

    parser = argparse.ArgumentParser(
        prog="replan experiment ablation", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--quick", action="store_true", help="tank and vents, one seed")
    parser.add_argument("--seeds", type=int, default=5, help="seeds 0..N-1 (default 5)")
    parser.add_argument("--terrains", nargs="+", help="terrains (default: the tank family)")
    runner.add_executor_arguments(parser)
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error(f"--seeds must be at least 1; got {args.seeds}")
    names = QUICK_TERRAINS if args.quick else tuple(args.terrains or terrains.available("tank"))
    seeds = (0,) if args.quick else tuple(range(args.seeds))
    parts, wall_s = [], 0.0
    try:
        for cfg in configs(names, seeds):
            rows, seconds = runner.run_from_args(cfg, args)
            parts.append(rows[rows["run_id"].isin({r.run_id for r in cfg.runs()})])
            wall_s += seconds
    except runner.Interrupted as stop:
        print(f"\n{stop}", file=sys.stderr)
        return 130
    rows = pd.concat(parts, ignore_index=True)
    report(rows, args.out, args.quick, wall_s)
    n_failed = runner.report_failures(rows, ("terrain", "planner", "seed", "error"))
    return 1 if n_failed else 0


def report(rows: pd.DataFrame, out: Path, quick: bool, wall_s: float | None) -> Path:
    """Write ``out/ablation/table.md`` (quick: ``table_quick.md``) from the rows and print the
    table; return the file written."""
    result = table(rows, _ceiling(out))
    intro = (
        f"`{PLANNER}` in the `sea` profile, survey tracks spaced by criterion [c]'s footprint; "
        "`all`: `MissionConfig()`'s defaults (the survey's track-to-track registration, the "
        "depth filter, terrain fixes, the risk-bounded clearance at 1 %, robust views, up to 2 "
        "rounds while a round gains >= 0.002); each row after it switches one part off; `none` "
        "is dead reckoning, the fixed clearance and one round, as the comparisons before these "
        "parts were made. Means over seeds of each mission: coverage after its last round; "
        "path cost, duration and calculation time summed over its rounds; near passes: runs "
        f"whose hull came within {analysis.NEAR_PASS_M} m of the true seabed; predicted risk: "
        "the mission's own collision probability over its rounds (`replan.risk`)."
    )
    path = out / NAME / quick_name("table.md", quick)
    page = analysis.results_page(
        "ablation: what each part of closing the loop buys", intro, rows, wall_s, result.round(3)
    )
    write_text(path, page)
    with pd.option_context("display.width", 240, "display.max_columns", 20):
        print(result.round(3).to_string(index=False))
    print(f"\nwrote {path}")
    return path


if __name__ == "__main__":
    raise SystemExit(main())
