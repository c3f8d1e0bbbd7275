"""The `sweep_threshold` experiment: how much coverage each unit of path buys, as the paper's
screening threshold M (for ``paper`` and for the cost-aware ``cost-benefit``, which images what
the screening with that M images, at least path) and the ILP planner's view budget vary.

``paper`` keeps a view point only while it covers more than M faces (Algorithm 1): a larger M
means fewer way points, a shorter path and less coverage. ``ilp+ortools`` with ``view_budget``
B flies at most B views chosen to cover the most area (maximum coverage), and with ``None``
the fewest views that cover everything coverable (set cover). Each setting is one point of a
coverage-against-path-cost curve, one panel per terrain.

Missions are the runner's defaults, as in ``compare`` (way points checked against the limits
over the believed mesh, the altitude control keeping them over the truth), so the default
settings (M = 15, B = all) are the same missions as ``compare``'s runs of these planners.

Writes ``results/sweep_threshold/``: ``runs.csv`` (see :mod:`experiments.runner`),
``curves.png`` and ``table.md``; ``--quick`` (tank, one seed, fewer values) writes
``curves_quick.png`` and ``table_quick.md`` beside them.

Run: ``replan experiment sweep_threshold [--quick] [--force] [--dask-local N]``.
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

NAME = "sweep_threshold"
TERRAINS = ("tank", "vents", "canyon")
SEEDS = (0, 1)
#: M of Algorithm 1 (15: the paper's tank experiment; 6: its simulation).
MIN_COVERS = (2, 4, 6, 10, 15, 20, 30)
#: B, the most views ``ilp+ortools`` may fly; None: set cover (all coverable faces).
VIEW_BUDGETS = (5, 10, 20, 40, None)
QUICK_TERRAINS = ("tank",)
QUICK_SEEDS = (0,)
QUICK_MIN_COVERS = (2, 6, 15, 30)
QUICK_VIEW_BUDGETS = (10, None)
#: The planner parameter each planner sweeps, and the letter it is shown with.
SWEPT = {
    "paper": ("min_cover", "M"),
    "cost-benefit": ("min_cover", "M"),
    "ilp+ortools": ("view_budget", "B"),
}
#: The missions' survey and world: as the comparison's (criterion [c]'s footprint, the sea).
SURVEY = {"survey_pattern": "credited", "survey_overlap": 0.2}
PROFILE = DEFAULT_PROFILE

#: Columns of the table, and the decimals each is shown with.
METRICS = {
    "coverage": 3,
    "coverage_truth": 3,
    "cost": 1,
    "length_m": 1,
    "waypoints": 1,
    "duration_s": 0,
    "calc_time_s": 1,
}


def config(
    quick: bool = False, seeds: Sequence[int] | None = None, profile: str = PROFILE
) -> ExperimentConfig:
    """``paper`` and ``cost-benefit`` over M, ``ilp+ortools`` over the view budget, on every
    terrain and seed.

    Parameters
    ----------
    quick : bool
        Tank, one seed, :data:`QUICK_MIN_COVERS` and :data:`QUICK_VIEW_BUDGETS`.
    seeds : sequence of int, optional
        Instead of :data:`SEEDS` (or the quick seed).
    """
    return ExperimentConfig(
        name=NAME,
        terrains=QUICK_TERRAINS if quick else TERRAINS,
        planners=(
            PlannerSpec("paper", {"min_cover": QUICK_MIN_COVERS if quick else MIN_COVERS}),
            PlannerSpec("cost-benefit", {"min_cover": QUICK_MIN_COVERS if quick else MIN_COVERS}),
            PlannerSpec(
                "ilp+ortools", {"view_budget": QUICK_VIEW_BUDGETS if quick else VIEW_BUDGETS}
            ),
        ),
        seeds=tuple(seeds) if seeds else QUICK_SEEDS if quick else SEEDS,
        mission=MissionConfig(profile=profile, **SURVEY),
    )


def swept_value(rows: pd.DataFrame) -> pd.Series:
    """The value of each row's swept parameter (:data:`SWEPT`), as text: ``"M=6"``, ``"B=10"``,
    ``"B=all"`` (set cover); aligned with ``rows``."""
    out = []
    for planner, params in zip(rows["planner_name"], rows["params"], strict=True):
        name, letter = SWEPT.get(planner, (None, "?"))
        value = json.loads(params).get(name) if isinstance(params, str) and params else None
        out.append(f"{letter}={'all' if value is None else value}")
    return pd.Series(out, index=rows.index, dtype=object)


def curves(rows: pd.DataFrame) -> pd.DataFrame:
    """Mean ± sd over seeds of the re-observation per (terrain, planner, swept value).

    Returns
    -------
    DataFrame
        :func:`experiments.analysis.experiment_table` columns for :data:`METRICS`, plus
        ``setting`` (see :func:`swept_value`), ``value`` (the number; inf for set cover, so
        sorting by it puts set cover last), ``survey_coverage_truth`` (the coverage after
        the survey, on the truth) and ``pareto`` (the setting's mean (cost, truth coverage)
        is undominated among all settings of all planners on that terrain).
    """
    table = analysis.experiment_table(
        rows, metrics=list(METRICS), by=("terrain", "planner", "planner_name", "params")
    )
    table.insert(2, "setting", swept_value(table))
    table.insert(3, "value", [float(s.split("=")[1].replace("all", "inf")) for s in table.setting])
    initial = rows[rows["phase"] == "initial"].groupby("terrain")["coverage_truth"].mean()
    table["survey_coverage_truth"] = table["terrain"].map(initial)
    table["pareto"] = False
    for _, group in table.groupby("terrain", sort=False):
        on = analysis.pareto_front(group, x="cost_mean", y="coverage_truth_mean")
        table.loc[group.index[on], "pareto"] = True
    order = {t: k for k, t in enumerate(dict.fromkeys(table["terrain"]))}
    return (
        table.assign(_t=table["terrain"].map(order))
        .sort_values(["_t", "planner", "value"])
        .drop(columns="_t")
        .reset_index(drop=True)
    )


def save_curves_figure(table: pd.DataFrame, path: Path, title: str = "") -> Path:
    """Coverage against path cost, one panel per terrain: each planner's settings joined in
    order of the swept value, truth solid with ± sd bars, believed dashed, survey dotted."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    terrains = list(dict.fromkeys(table["terrain"]))
    planners = list(dict.fromkeys(table["planner"]))
    fig = Figure(figsize=(max(7.5, 5.0 * len(terrains)), 4.8), layout="constrained")
    FigureCanvasAgg(fig)
    axes = np.atleast_1d(fig.subplots(1, len(terrains), squeeze=False).ravel())
    for ax, terrain in zip(axes, terrains, strict=True):
        for k, planner in enumerate(planners):
            mine = table[(table["terrain"] == terrain) & (table["planner"] == planner)]
            mine = mine.sort_values("value")
            if mine.empty:
                continue
            colour = f"C{k}"
            ax.errorbar(
                mine["cost_mean"],
                mine["coverage_truth_mean"],
                xerr=mine["cost_sd"].fillna(0),
                yerr=mine["coverage_truth_sd"].fillna(0),
                color=colour,
                marker="o",
                ms=4,
                capsize=2,
                lw=1.3,
                label=f"{planner} (truth)",
            )
            ax.plot(
                mine["cost_mean"],
                mine["coverage_mean"],
                color=colour,
                marker="x",
                ms=4,
                lw=0.9,
                ls="--",
                alpha=0.7,
                label=f"{planner} (believed)",
            )
            for i, (_, r) in enumerate(mine.iterrows()):
                # alternate above and below: neighbouring settings often sit close together
                ax.annotate(
                    r["setting"],
                    (r["cost_mean"], r["coverage_truth_mean"]),
                    xytext=(4, 5 if (i + k) % 2 else -11),
                    textcoords="offset points",
                    fontsize=7,
                    color=colour,
                )
            front = mine[mine["pareto"]]
            ax.scatter(
                front["cost_mean"],
                front["coverage_truth_mean"],
                s=60,
                facecolors="none",
                edgecolors="black",
                linewidths=0.9,
                zorder=3,
            )
        survey = table.loc[table["terrain"] == terrain, "survey_coverage_truth"]
        if survey.notna().any():
            ax.axhline(float(survey.iloc[0]), color="grey", lw=0.8, ls=":")
            ax.annotate(
                "after survey (truth)",
                (0.98, float(survey.iloc[0])),
                xycoords=("axes fraction", "data"),
                ha="right",
                va="bottom",
                fontsize=7,
                color="grey",
            )
        ax.set_title(terrain)
        ax.set_xlabel("path cost, length + W·turn (m)")
        ax.set_ylabel("coverage")
        ax.grid(alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=4, fontsize=8, frameon=False)
    fig.suptitle(
        title
        or "coverage against path cost as M (paper, cost-benefit) and the view budget B (ILP) "
        "vary\n"
        "circled: on the terrain's Pareto front (truth coverage)",
        fontsize=10,
    )
    save_figure(fig, path, dpi=120)
    return path


def findings(table: pd.DataFrame) -> list[str]:
    """Sentences computed from :func:`curves`: per terrain, the settings on the Pareto front,
    and the truth coverage and cost at each end of each planner's curve."""
    lines = []
    for terrain, group in table.groupby("terrain", sort=False):
        front = group[group["pareto"]].sort_values("cost_mean")
        on = ", ".join(f"{r.planner} {r.setting}" for r in front.itertuples())
        lines.append(f"{terrain}: Pareto front (cost up, truth coverage up): {on}.")
        for planner, mine in group.groupby("planner", sort=False):
            mine = mine.sort_values("value")
            lo, hi = mine.iloc[0], mine.iloc[-1]
            lines.append(
                f"  {planner}: {lo.setting} gives {lo.coverage_truth_mean:.3f} truth coverage "
                f"for {lo.cost_mean:.0f} m of cost; {hi.setting} gives "
                f"{hi.coverage_truth_mean:.3f} for {hi.cost_mean:.0f} m."
            )
    return lines


def table_markdown(rows: pd.DataFrame, table: pd.DataFrame, wall_s: float | None) -> str:
    """``table.md``: how it was run, the findings, one row per (terrain, planner, setting)."""
    text = analysis.format_table(table, list(METRICS), METRICS)
    text = text.drop(columns=["planner_name", "params", "value", "survey_coverage_truth"])
    text["pareto"] = np.where(table["pareto"], "●", "")
    seeds = sorted(rows["seed"].unique())
    intro = (
        f"Mean ± sd over seeds {', '.join(map(str, seeds))} of each mission "
        f"({analysis.rounds_words(rows)}: coverage after the last, path cost summed over them; "
        "way points checked against the limits, as in `compare`). `paper` M=m: Algorithm 1 "
        "keeps a view point only while it covers more than m faces; `cost-benefit` M=m images "
        "at least what that screening images from the paper's view points, buying views by new "
        "area per metre of path. `ilp+ortools` B=b: at most "
        "b views, the most area (maximum coverage); B=all: set cover. ● marks the settings no "
        "other setting on that terrain dominates in (path cost, truth coverage)."
    )
    title = "sweep_threshold: coverage against path cost as M and the view budget vary"
    return analysis.results_page(title, intro, rows, wall_s, text, findings(table))


def report(rows: pd.DataFrame, folder: Path, quick: bool, wall_s: float) -> list[str]:
    """Write the table and the figure, print the findings; return the names of the files."""
    table = curves(rows)
    names = [quick_name("table.md", quick), quick_name("curves.png", quick)]
    write_text(folder / names[0], table_markdown(rows, table, wall_s))
    save_curves_figure(table, folder / names[1])
    print("\n".join(findings(table)))
    return names


def main(argv: Sequence[str] | None = None) -> int:
    return runner.experiment_command(
        argv,
        name=NAME,
        description=__doc__.splitlines()[0],
        quick_help="tank, one seed, fewer values",
        config=lambda args: config(args.quick, args.seeds, args.profile),
        report=report,
        seeds=SEEDS,
        profile=PROFILE,
        failed_columns=("terrain", "planner", "params", "error"),
    )


if __name__ == "__main__":
    raise SystemExit(main())
