"""The `error_sources` experiment: what each error of the world does to coverage.

Each source of the ``sea`` profile (:mod:`replan.errors`) is switched on alone over the
``ideal`` world at 0, its ``sea`` magnitude and twice that, and the mission
(:class:`replan.mission.MissionConfig`'s default: what the vehicle does to correct them, the
survey's registration, terrain fixes, the risk budget, two rounds, included) is run with
``paper`` and ``cost-benefit`` on ``tank`` and ``vents``. Writes ``results/error_sources/``:
``runs.csv`` and ``table.md`` (source × magnitude → believed and truth coverage, collisions,
per planner, mean over seeds).

Run: ``replan experiment error_sources [--quick] [--force] [--dask-local N]``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from experiments import analysis, runner
from experiments.cli_vehicle import add_vehicle_option, vehicle_from_args
from experiments.config import ExperimentConfig, PlannerSpec
from experiments.store import quick_name, write_text
from replan.errors import IDEAL, SEA, ErrorProfile
from replan.mission import MissionConfig

NAME = "error_sources"
TERRAINS = ("tank", "vents")
SEEDS = (0, 1)
PLANNERS = ("paper", "cost-benefit")
#: source -> the profile fields it sets (to the sea profile's values, times the magnitude)
SOURCES = {
    "navigation drift": ("nav_scale_error", "heading_bias_deg", "nav_walk_m_per_sqrt_m"),
    "depth noise": ("depth_sigma_m",),
    "way-point reach": ("reach_radius_m", "reach_yaw_deg"),
    "altitude keeping": ("altitude_keeping_sigma_m",),
    "current": ("current_mps",),
    "ranging noise": ("range_sigma_m", "outlier_fraction"),
    "flat image failures": ("image_failure_prob",),
}
MAGNITUDES = (1.0, 2.0)


def source_profiles() -> list[ErrorProfile]:
    """``ideal``, each source at each magnitude alone, the strobe physics alone, and ``sea``."""
    out = [IDEAL]
    for source, fields in SOURCES.items():
        for k in MAGNITUDES:
            changes = {f: getattr(SEA, f) * k for f in fields}
            out.append(IDEAL.replace(name=f"{source} x{k:g}", **changes))
    out.append(IDEAL.replace(name="strobe physics (deep sea water)", imaging=SEA.imaging))
    out.append(SEA)
    return out


def config(quick: bool = False) -> ExperimentConfig:
    """The grid: terrains × seeds × profiles × planners (quick: tank, one seed)."""
    return ExperimentConfig(
        name=NAME,
        terrains=("tank",) if quick else TERRAINS,
        planners=tuple(PlannerSpec(p) for p in PLANNERS),
        seeds=(0,) if quick else SEEDS,
        mission=MissionConfig(),
        mission_grid={"profile": source_profiles()},
    )


def table(rows: pd.DataFrame) -> pd.DataFrame:
    """One row per (terrain, profile, planner): coverage believed and truth, collisions."""
    summary = analysis.experiment_table(
        rows, ["coverage", "coverage_truth", "cost"], by=("terrain", "profile", "planner")
    )
    wide = summary.pivot_table(
        index=["terrain", "profile"],
        columns="planner",
        values=["coverage_mean", "coverage_truth_mean", "collisions"],
        sort=False,
    )
    wide.columns = [f"{p}: {metric.removesuffix('_mean')}" for metric, p in wide.columns]
    return wide.reset_index()


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="replan experiment error_sources", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--quick", action="store_true", help="tank, one seed")
    add_vehicle_option(parser)
    runner.add_executor_arguments(parser)
    args = parser.parse_args(argv)
    # the profiles are this experiment's own (each source alone); the vehicle is the file's
    cfg = runner.with_vehicle(config(args.quick), vehicle_from_args(args).vehicle)
    try:
        rows, wall_s = runner.run_from_args(cfg, args)
    except runner.Interrupted as stop:
        print(f"\n{stop}", file=sys.stderr)
        return 130
    report(rows, args.out / cfg.name, args.quick, wall_s)
    n_failed = runner.report_failures(rows, ("terrain", "profile", "planner", "seed", "error"))
    return 1 if n_failed else 0


def report(rows: pd.DataFrame, folder: Path, quick: bool, wall_s: float | None) -> Path:
    """Write ``folder/table.md`` (quick: ``table_quick.md``) and print the table; return the
    file written."""
    result = table(rows)
    intro = (
        "Each source of the `sea` profile alone over the `ideal` world (x1: the sea's "
        "magnitude, x2: twice it), flown as `MissionConfig()`'s mission (the vehicle's own "
        "corrections on: the survey's registration, terrain fixes, the risk budget, up to two "
        "rounds); survey tracks spaced by criterion [c]'s footprint; mean over seeds of each "
        "mission's coverage of the believed mesh and of the truth after its last round, and "
        "the runs whose hull touched the seabed."
    )
    title = "error_sources: what each error of the world does to coverage"
    page = analysis.results_page(title, intro, rows, wall_s, result.round(3))
    path = Path(folder) / quick_name("table.md", quick)
    write_text(path, page)
    with pd.option_context("display.width", 220, "display.max_columns", 20):
        print(result.round(3).to_string(index=False))
    print(f"\nwrote {path}")
    return path


if __name__ == "__main__":
    raise SystemExit(main())
