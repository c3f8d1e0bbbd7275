"""The `sweep_turn_weight` experiment: how path length and turning trade off as the turning
weight W of the ordering cost a_ij + W b_ij varies.

W (``MissionConfig.turn_weight_m_per_rad``, metres per radian) is swept through the runner's
mission grid for ``paper`` (nearest neighbour + 3-opt on a + W b) and ``ilp+ortools``
(OR-Tools on a + W b, headings of free views chosen in the tour). W = 0 orders by distance
alone; a large W avoids turning at the price of length. W = speed / yaw rate (about 1.15 m/rad
for Tri-TON, the default) makes the cost the flying time in metres of surge, so the duration
should be least there; the selection of views does not depend on W, so coverage should not.

Writes ``results/sweep_turn_weight/``: ``runs.csv`` (see :mod:`experiments.runner`),
``tradeoff.png`` (length against turning per W; cost and duration against W) and ``table.md``;
``--quick`` writes ``tradeoff_quick.png`` and ``table_quick.md``.

Run: ``replan experiment sweep_turn_weight [--quick] [--force] [--dask-local N]``.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from experiments import analysis, runner
from experiments.config import ExperimentConfig, PlannerSpec
from experiments.store import quick_name, save_figure, write_text
from replan.errors import DEFAULT_PROFILE
from replan.mission import MissionConfig
from replan.vehicle import TRI_TON

NAME = "sweep_turn_weight"
TERRAINS = ("tank", "vents", "canyon")
#: One seed by default: the trade-off is systematic, and a second seed doubles a 10-minute run.
SEEDS = (0,)
PLANNERS = ("paper", "ilp+ortools")
#: W = speed / yaw rate: the cost is then the duration in metres of surge (what None gives).
W_DEFAULT = TRI_TON.speed_mps / TRI_TON.yaw_rate_rps
#: The weights swept, metres per radian.
TURN_WEIGHTS = (0.0, 0.25, 0.5, W_DEFAULT, 2.0, 4.0, 8.0)
QUICK_TERRAINS = ("tank",)
QUICK_SEEDS = (0,)
QUICK_TURN_WEIGHTS = (0.0, W_DEFAULT, 8.0)
#: The runner's default mission, as in ``compare``.
#: The missions' survey and world: as the comparison's (criterion [c]'s footprint, the sea).
SURVEY = {"survey_pattern": "credited", "survey_overlap": 0.2}
PROFILE = DEFAULT_PROFILE

#: Columns of the table, and the decimals each is shown with.
METRICS = {
    "coverage_truth": 3,
    "length_m": 1,
    "turn_rad": 1,
    "cost": 1,
    "duration_s": 0,
    "waypoints": 1,
}


def config(
    quick: bool = False, seeds: Sequence[int] | None = None, profile: str = PROFILE
) -> ExperimentConfig:
    """Each planner of :data:`PLANNERS` at each W of :data:`TURN_WEIGHTS`.

    Parameters
    ----------
    quick : bool
        Tank, one seed, :data:`QUICK_TURN_WEIGHTS`.
    seeds : sequence of int, optional
        Instead of :data:`SEEDS` (or the quick seed).
    """
    return ExperimentConfig(
        name=NAME,
        terrains=QUICK_TERRAINS if quick else TERRAINS,
        planners=tuple(PlannerSpec(p) for p in PLANNERS),
        seeds=tuple(seeds) if seeds else QUICK_SEEDS if quick else SEEDS,
        mission=MissionConfig(profile=profile, **SURVEY),
        mission_grid={
            "turn_weight_m_per_rad": QUICK_TURN_WEIGHTS if quick else TURN_WEIGHTS,
        },
    )


def turn_weight(rows: pd.DataFrame) -> pd.Series:
    """(n,) float64: each row's W, from its ``mission_params`` (None there: the default)."""
    values = []
    for text in rows["mission_params"]:
        w = json.loads(text).get("turn_weight_m_per_rad") if isinstance(text, str) else None
        values.append(W_DEFAULT if w is None else float(w))
    return pd.Series(values, index=rows.index, dtype=np.float64)


def tradeoff(rows: pd.DataFrame) -> pd.DataFrame:
    """Mean ± sd over seeds of the re-observation per (terrain, planner, W), sorted by W.

    Returns
    -------
    DataFrame
        :func:`experiments.analysis.experiment_table` columns for :data:`METRICS`, with ``W``
        and ``turn_deg_mean`` (the mean turning in degrees) added.
    """
    table = analysis.experiment_table(
        rows, metrics=list(METRICS), by=("terrain", "planner", "mission_params")
    )
    table.insert(2, "W", turn_weight(table))
    table["turn_deg_mean"] = np.rad2deg(table["turn_rad_mean"])
    order = {t: k for k, t in enumerate(dict.fromkeys(table["terrain"]))}
    return (
        table.assign(_t=table["terrain"].map(order))
        .sort_values(["_t", "planner", "W"])
        .drop(columns="_t")
        .reset_index(drop=True)
    )


def _w_label(w: float) -> str:
    return f"{w:.2f}".rstrip("0").rstrip(".")


def save_tradeoff_figure(table: pd.DataFrame, path: Path) -> Path:
    """Top row: length against turning per terrain, each planner's W values joined in order.
    Bottom row: duration (solid) and cost (dashed) against W, the default W marked."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    terrains = list(dict.fromkeys(table["terrain"]))
    planners = list(dict.fromkeys(table["planner"]))
    fig = Figure(figsize=(max(6.5, 4.8 * len(terrains)), 8.2), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, len(terrains), squeeze=False)
    for j, terrain in enumerate(terrains):
        top, bottom = axes[0, j], axes[1, j]
        twin = bottom.twinx()
        for k, planner in enumerate(planners):
            mine = table[(table["terrain"] == terrain) & (table["planner"] == planner)]
            mine = mine.sort_values("W")
            if mine.empty:
                continue
            colour = f"C{k}"
            top.errorbar(
                mine["turn_deg_mean"],
                mine["length_m_mean"],
                xerr=np.rad2deg(mine["turn_rad_sd"].fillna(0)),
                yerr=mine["length_m_sd"].fillna(0),
                color=colour,
                marker="o",
                ms=4,
                capsize=2,
                lw=1.2,
                label=planner,
            )
            for _, r in mine.iterrows():
                top.annotate(
                    f"W={_w_label(r['W'])}",
                    (r["turn_deg_mean"], r["length_m_mean"]),
                    xytext=(4, 4 if k else -10),
                    textcoords="offset points",
                    fontsize=7,
                    color=colour,
                )
            bottom.plot(mine["W"], mine["duration_s_mean"], "o-", color=colour, ms=4, label=planner)
            twin.plot(mine["W"], mine["cost_mean"], "x--", color=colour, ms=4, alpha=0.6)
        top.set_title(terrain)
        top.set_xlabel("total turning (deg)")
        top.set_ylabel("path length (m)")
        top.grid(alpha=0.3)
        bottom.axvline(W_DEFAULT, color="grey", lw=0.8, ls=":")
        bottom.annotate(
            "speed / yaw rate",
            (W_DEFAULT, 1.0),
            xycoords=("data", "axes fraction"),
            xytext=(3, -12),
            textcoords="offset points",
            fontsize=7,
            color="grey",
        )
        bottom.set_xscale("symlog", linthresh=0.25)
        bottom.set_xlim(0.0, 1.15 * float(table["W"].max()))
        bottom.set_xlabel("W (m/rad), symlog")
        bottom.set_ylabel("duration (s), solid")
        twin.set_ylabel("cost = length + W·turn (m), dashed")
        bottom.grid(alpha=0.3)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=len(labels), frameon=False)
    fig.suptitle(
        "turning weight W: path length against turning (top);\n"
        "duration and cost against W (bottom)",
        fontsize=10,
    )
    save_figure(fig, path, dpi=115)
    return path


def findings(table: pd.DataFrame) -> list[str]:
    """Sentences computed from :func:`tradeoff`: per terrain and planner, length and turning
    at the smallest and largest W, the W of the least duration and the spread of coverage."""
    lines = []
    for (terrain, planner), mine in table.groupby(["terrain", "planner"], sort=False):
        mine = mine.sort_values("W")
        lo, hi = mine.iloc[0], mine.iloc[-1]
        best = mine.loc[mine["duration_s_mean"].idxmin()]
        spread = mine["coverage_truth_mean"].max() - mine["coverage_truth_mean"].min()
        lines.append(
            f"{terrain}, {planner}: W {_w_label(lo.W)} -> {_w_label(hi.W)} changes length "
            f"{lo.length_m_mean:.1f} -> {hi.length_m_mean:.1f} m and turning "
            f"{lo.turn_deg_mean:.0f} -> {hi.turn_deg_mean:.0f} deg; the shortest duration "
            f"({best.duration_s_mean:.0f} s) is at W = {_w_label(best.W)}; truth coverage "
            f"varies by {spread:.3f}."
        )
    return lines


def table_markdown(rows: pd.DataFrame, table: pd.DataFrame, wall_s: float | None) -> str:
    """``table.md``: how it was run, the findings, one row per (terrain, planner, W)."""
    text = analysis.format_table(table, list(METRICS), METRICS)
    text = text.drop(columns=["mission_params"])
    text["W"] = [_w_label(w) for w in table["W"]]
    seeds = sorted(rows["seed"].unique())
    intro = (
        f"Mean ± sd over seeds {', '.join(map(str, seeds))} of each mission "
        f"({analysis.rounds_words(rows)}: coverage after the last, path cost summed over them; "
        "way points checked against the limits, as in `compare`). W is the ordering's weight on "
        f"turning, metres per radian; W = {W_DEFAULT:.3f} (speed / yaw rate) is the default, at "
        "which the cost is the duration in metres of surge. Turning in radians."
    )
    title = "sweep_turn_weight: path length against turning as W varies"
    return analysis.results_page(title, intro, rows, wall_s, text, findings(table))


def report(rows: pd.DataFrame, folder: Path, quick: bool, wall_s: float) -> list[str]:
    """Write the table and the figure, print the findings; return the names of the files."""
    table = tradeoff(rows)
    names = [quick_name("table.md", quick), quick_name("tradeoff.png", quick)]
    write_text(folder / names[0], table_markdown(rows, table, wall_s))
    save_tradeoff_figure(table, folder / names[1])
    print("\n".join(findings(table)))
    return names


def main(argv: Sequence[str] | None = None) -> int:
    return runner.experiment_command(
        argv,
        name=NAME,
        description=__doc__.splitlines()[0],
        quick_help="tank, one seed, three weights",
        config=lambda args: config(args.quick, args.seeds, args.profile),
        report=report,
        seeds=SEEDS,
        profile=PROFILE,
        failed_columns=("terrain", "planner", "mission_params", "error"),
    )


if __name__ == "__main__":
    raise SystemExit(main())
