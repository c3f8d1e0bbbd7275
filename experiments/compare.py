"""The `compare` experiment: every registered planner on every terrain, several seeds; coverage
against path cost, with the Pareto front per terrain.

Writes ``results/compare/``: ``runs.csv`` (every run's rows, see :mod:`experiments.runner`),
``table.md`` (mean ± sd over seeds of the re-observation: coverage on the believed mesh and on
the ground truth, the truth coverage's share of the coverable ceiling where ``results/ceiling/``
holds it (:mod:`experiments.ceiling`), path cost, duration, calculation time) and
``pareto.png`` (truth coverage against path cost, one panel per terrain, the front of the
planners' means drawn). ``--quick``
runs 2 terrains × 2 seeds into the same ``runs.csv`` (its runs are a subset of the full ones)
and writes ``table_quick.md`` and ``pareto_quick.png``.

Run: ``replan experiment compare [--quick] [--force] [--dask-local N | --scheduler URL]``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from experiments import analysis, runner
from experiments.config import ExperimentConfig, PlannerSpec
from experiments.store import quick_name, save_figure, write_text
from replan.errors import DEFAULT_PROFILE

NAME = "compare"
SEEDS = (0, 1, 2, 3, 4)
QUICK_TERRAINS = ("tank", "vents")
QUICK_SEEDS = (0, 1)

#: Columns of the table, and the decimals each is shown with.
METRICS = {
    "coverage": 3,
    "coverage_truth": 3,
    "cost": 1,
    "length_m": 1,
    "duration_s": 0,
    "duration_flown_s": 0,
    "calc_time_s": 1,
}
HEADERS = {
    "coverage": "coverage (believed)",
    "coverage_truth": "coverage (truth)",
    "share_of_ceiling": "share of ceiling",
    "cost": "path cost (m)",
    "length_m": "length (m)",
    "duration_s": "duration (s)",
    "duration_flown_s": "flown (s)",
    "calc_time_s": "calc time (s)",
    "peak_rss_gb": "peak memory (GB)",
}


def metrics_of(rows: pd.DataFrame) -> dict[str, int]:
    """:data:`METRICS`, and each run's peak memory where every run recorded it (runs from
    before the runner measured it have no ``peak_rss_gb``)."""
    has_memory = "peak_rss_gb" in rows and rows["peak_rss_gb"].notna().all()
    return METRICS | ({"peak_rss_gb": 2} if has_memory else {})


#: The survey of the benchmark comparison: tracks spaced by the footprint criterion [c]
#: credits, 20 % overlap, so that the re-observation targets what the terrain hid rather than
#: strips the survey skipped.
SURVEY = {"survey_pattern": "credited", "survey_overlap": 0.2}


#: The baseline every contender is measured against, the share of its path cost a contender
#: may spend at most to dominate it (issue 11's target), and the baseline on the contenders'
#: rich candidates (what candidates buy, apart from what selection and ordering buy).
BASELINE = "paper"
DOMINATES_AT_COST = 0.85
BASELINE_RICH = PlannerSpec("paper", {"candidates": ("rich",)}, label="paper+rich")


def planner_specs() -> tuple[PlannerSpec, ...]:
    """Every registered planner at its defaults, with :data:`BASELINE_RICH` after the
    baseline."""
    import planners

    specs = [PlannerSpec(name) for name in planners.available()]
    at = [s.name for s in specs].index(BASELINE) + 1
    return tuple(specs[:at] + [BASELINE_RICH] + specs[at:])


def config(quick: bool = False, profile: str = DEFAULT_PROFILE) -> ExperimentConfig:
    """Every planner × every terrain × :data:`SEEDS` (quick: 2 terrains × 2 seeds), in the
    error profile ``profile`` with the survey :data:`SURVEY`."""
    from replan import terrain as terrains
    from replan.mission import MissionConfig

    return ExperimentConfig(
        name=NAME,
        terrains=QUICK_TERRAINS if quick else tuple(terrains.available("tank")),
        planners=planner_specs(),
        seeds=QUICK_SEEDS if quick else SEEDS,
        mission=MissionConfig(profile=profile, **SURVEY),
    )


def ceiling_folder(folder: Path) -> Path:
    """Where the ceiling of this comparison's runs is: ``ceiling`` beside ``folder``, with the
    suffix of ``folder``'s name (``compare-field20`` -> ``ceiling-field20``: the same terrains,
    vehicle or survey, as :mod:`experiments.runner` names the folders)."""
    from experiments import ceiling

    folder = Path(folder)
    suffix = folder.name[len(NAME) :] if folder.name.startswith(NAME) else ""
    return folder.parent / f"{ceiling.NAME}{suffix}"


def share_of_ceiling(rows: pd.DataFrame, ceilings: pd.DataFrame) -> pd.DataFrame:
    """Per (terrain, planner): each run's final truth coverage over the ceiling of its terrain
    and seed (:func:`experiments.ceiling.ceilings`), its mean and sd over the seeds whose
    ceiling is known (failed runs left out, as in :func:`summary`).

    Returns
    -------
    DataFrame
        Columns ``terrain``, ``planner``, ``share_of_ceiling_mean``, ``share_of_ceiling_sd``
        (NaN for one seed) and ``share_of_ceiling_seeds``; no row for a (terrain, planner) with
        no known ceiling.
    """
    columns = ["terrain", "planner", "share_of_ceiling_mean", "share_of_ceiling_sd"]
    columns.append("share_of_ceiling_seeds")
    if not len(rows) or ceilings is None or not len(ceilings):
        return pd.DataFrame(columns=columns)
    last = analysis.final_phase(rows)
    last = last[last["status"] != "failed"]
    known = ceilings.assign(seed=ceilings["seed"].astype(int))[["terrain", "seed", "ceiling"]]
    paired = last.assign(seed=last["seed"].astype(int)).merge(known, on=["terrain", "seed"])
    paired = paired.assign(
        share=pd.to_numeric(paired["coverage_truth"], errors="coerce") / paired["ceiling"]
    )
    paired = paired[paired["share"].notna()]
    if not len(paired):
        return pd.DataFrame(columns=columns)
    out = paired.groupby(["terrain", "planner"], sort=False)["share"].agg(
        share_of_ceiling_mean="mean",
        share_of_ceiling_sd=lambda v: v.std(ddof=1),
        share_of_ceiling_seeds="count",
    )
    return out.reset_index()[columns]


def summary(rows: pd.DataFrame, ceilings: pd.DataFrame | None = None) -> pd.DataFrame:
    """Mean and sd per (terrain, planner) of the final phase, with ``pareto``: whether the
    planner's mean (path cost, truth coverage) is on its terrain's front; and, where
    ``ceilings`` (:func:`experiments.ceiling.ceilings`) know a ceiling of the runs' terrain and
    seed, the share of it (:func:`share_of_ceiling`; the columns are absent where none is)."""
    table = analysis.experiment_table(rows, metrics=list(metrics_of(rows)))
    # terrains and planners in registry order, whatever order the runs finished in
    from replan import terrain as terrains

    rank_t = {name: k for k, name in enumerate(terrains.available())}
    rank_p = {spec.label: k for k, spec in enumerate(planner_specs())}
    table = table.sort_values(
        ["terrain", "planner"],
        key=lambda c: c.map(rank_t if c.name == "terrain" else rank_p),
        kind="stable",
    ).reset_index(drop=True)
    table["pareto"] = False
    # a planner whose hull hit the seabed in any run is not a candidate for the front
    safe = table[table["collisions"] == 0]
    for _, group in safe.groupby("terrain", sort=False):
        on = analysis.pareto_front(group, x="cost_mean", y="coverage_truth_mean")
        table.loc[group.index[on], "pareto"] = True
    shares = share_of_ceiling(rows, ceilings)
    if len(shares):
        table = table.merge(shares, on=["terrain", "planner"], how="left")
    return table


def table_metrics(rows: pd.DataFrame, table: pd.DataFrame) -> dict[str, int]:
    """The metrics a :func:`summary` table shows, and their decimals: :func:`metrics_of`, with
    ``share_of_ceiling`` after the truth coverage when the table has it."""
    out = {}
    for metric, digits in metrics_of(rows).items():
        out[metric] = digits
        if metric == "coverage_truth" and "share_of_ceiling_mean" in table:
            out["share_of_ceiling"] = 3
    return out


def against_baseline(rows: pd.DataFrame) -> pd.DataFrame:
    """Per terrain and contender, paired over the seeds both ran (the same survey each): the
    mean of its path cost over the baseline's and of its truth coverage less the baseline's,
    each with a 95 % paired bootstrap interval (:func:`experiments.analysis.paired_bootstrap`;
    NaN with fewer than 2 seeds), its collisions, and whether it dominates the baseline: only
    when both intervals exclude no improvement (the coverage gain's low end at least 0, the
    cost ratio's high end at most :data:`DOMINATES_AT_COST`) and none of its runs collided."""
    last = analysis.final_phase(rows)
    hit = analysis.collided_runs(rows)
    ok = last[last["status"] != "failed"].assign(seed=lambda f: f["seed"].astype(int))
    out = []
    for terrain, group in ok.groupby("terrain", sort=False):
        base = group[group["planner"] == BASELINE].set_index("seed")
        if base.empty:
            continue
        for planner, runs in group[group["planner"] != BASELINE].groupby("planner", sort=False):
            runs = runs.set_index("seed")
            seeds = sorted(set(runs.index) & set(base.index))
            cost = pd.to_numeric(runs.loc[seeds, "cost"]).to_numpy()
            base_cost = pd.to_numeric(base.loc[seeds, "cost"]).to_numpy()
            gain = (
                pd.to_numeric(runs.loc[seeds, "coverage_truth"]).to_numpy()
                - pd.to_numeric(base.loc[seeds, "coverage_truth"]).to_numpy()
            )
            usable = base_cost > 0
            ratio, gains = cost[usable] / base_cost[usable], gain
            record = {"terrain": terrain, "planner": planner, "seeds": len(seeds)}
            for name, values in (("cost / paper", ratio), ("truth coverage - paper", gains)):
                if values.size >= 2:
                    mean, lo, hi = analysis.paired_bootstrap(values)
                else:
                    mean, lo, hi = (
                        (float(np.mean(values)) if values.size else np.nan),
                        np.nan,
                        np.nan,
                    )
                record |= {name: mean, f"{name} lo": lo, f"{name} hi": hi}
            collisions = int(group.loc[group["planner"] == planner, "run_id"].isin(hit).sum())
            record["collisions"] = collisions
            record["dominates"] = bool(
                record["truth coverage - paper lo"] >= 0
                and record["cost / paper hi"] <= DOMINATES_AT_COST
                and collisions == 0
            )
            out.append(record)
    return pd.DataFrame(out)


def against_markdown(against: pd.DataFrame) -> str:
    """The paired comparison with the baseline as markdown."""
    if against.empty:
        return ""

    def interval(name: str, fmt: str) -> pd.Series:
        return against.apply(
            lambda r: f"{r[name]:{fmt}} [{r[f'{name} lo']:{fmt}}, {r[f'{name} hi']:{fmt}}]",
            axis=1,
        )

    text = against[["terrain", "planner", "seeds"]].copy()
    text["cost / paper [95 %]"] = interval("cost / paper", ".2f")
    text["truth coverage - paper [95 %]"] = interval("truth coverage - paper", "+.3f")
    text["collisions"] = against["collisions"]
    text["dominates"] = np.where(against["dominates"], "yes", "")
    return (
        f"\n\n## Against `{BASELINE}`\n\nPaired over the seeds both ran (the same survey): "
        f"means of the per-seed path cost over `{BASELINE}`'s and of the truth coverage less "
        f"`{BASELINE}`'s (path cost summed over the rounds, coverage after the last), each with "
        "its 95 % paired bootstrap interval over the seeds. A contender dominates "
        f"`{BASELINE}` on a terrain only when both intervals exclude no improvement: the "
        f"coverage gain's low end at least 0 and the cost ratio's high end at most "
        f"{DOMINATES_AT_COST:.2f}, with no run collided"
        + (
            f". With {int(against['seeds'].max())} seeds the intervals are wide"
            if against["seeds"].max() < 10
            else ""
        )
        + ".\n\n"
        + analysis.markdown(text)
        + "\n"
    )


def table_markdown(
    rows: pd.DataFrame,
    table: pd.DataFrame,
    wall_s: float | None,
    ceiling_source: Path | None = None,
) -> str:
    """``table.md``: how it was run, then one row per terrain and planner. ``ceiling_source``:
    the folder the share of the ceiling comes from, named in the text when the table has it."""
    metrics = table_metrics(rows, table)
    text = analysis.format_table(table, list(metrics), metrics)
    text["pareto"] = np.where(table["pareto"], "●", "")
    text = text.drop(columns=["share_of_ceiling_seeds"], errors="ignore").rename(columns=HEADERS)
    seeds = sorted(rows["seed"].unique())
    profiles = ", ".join(sorted(rows["profile"].dropna().astype(str).unique()))
    intro = (
        f"Error profile **{profiles}** (`replan.errors`); survey tracks spaced by the footprint "
        f"criterion [c] credits, {SURVEY['survey_overlap']:.0%} overlap. "
        f"Mean ± sd over seeds {', '.join(map(str, seeds))} of each mission's result "
        f"({analysis.rounds_words(rows)}; way points checked against the limits): coverage "
        "after its last round, the rest summed over its rounds. Coverage is the share of faces "
        "imaged, on the believed (reconstructed) mesh and on the ground truth; path cost is "
        "length + "
        "W·turn (`replan.cost.plan_cost`); duration is the plans' duration by the motion model, "
        "flown the re-observations' flying time in the simulation (shorter after a collision); "
        "calc time is the on-site calculation (reconstruction, evaluation, planning). `collisions` "
        "counts runs whose hull touched the true seabed (the flight stopped there). ● marks the "
        "planners without a collision whose mean (path cost, truth coverage) no other such "
        "planner's mean dominates on that terrain. `failed` counts runs that raised (left out "
        "of the means)."
    )
    if "share_of_ceiling" in metrics:
        from experiments import ceiling

        source = f"`{ceiling_source}/runs.csv`, " if ceiling_source is not None else ""
        intro += (
            " `share of ceiling` is the mean ± sd over seeds of each run's truth coverage over "
            "the coverable ceiling of its terrain and seed, over the seeds whose ceiling is known "
            f"({source}`replan experiment {ceiling.NAME}`: the {ceiling.PROFILE} world and the "
            f"same survey, planned on the ground truth by `{ceiling.PLANNER}` on the rich and "
            "pooled candidates, dense and not, rounds until one gains under "
            f"{ceiling.MIN_ROUND_GAIN}; the maximum over those runs)."
        )
    title = "compare: every planner on every terrain"
    page = analysis.results_page(title, intro, rows, wall_s, text)
    return page.rstrip("\n") + "\n" + against_markdown(against_baseline(rows))


def save_pareto_figure(rows: pd.DataFrame, table: pd.DataFrame, path: Path) -> None:
    """Truth coverage against path cost, one panel per terrain: each run (small), each
    planner's mean ± sd (large), the front of the means (dashed) and the survey's coverage."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    last = analysis.final_phase(rows)
    last = last[last["status"] != "failed"]
    initial = rows[rows["phase"] == "initial"]
    terrains = list(dict.fromkeys(table["terrain"]))
    planner_names = list(dict.fromkeys(table["planner"]))
    colours = {p: f"C{k % 10}" for k, p in enumerate(planner_names)}
    markers = dict(zip(planner_names, "osD^vP*Xh<>", strict=False))
    n = len(terrains)
    cols = min(n, 3)
    nrows = int(np.ceil(n / cols))
    fig = Figure(figsize=(4.6 * cols, 3.9 * nrows + 0.8), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, cols, squeeze=False).ravel()
    for ax, terrain in zip(axes, terrains, strict=False):
        runs = last[last["terrain"] == terrain]
        means = table[table["terrain"] == terrain]
        for planner in planner_names:
            mine = runs[runs["planner"] == planner]
            ax.scatter(
                mine["cost"],
                mine["coverage_truth"],
                s=10,
                alpha=0.35,
                color=colours[planner],
                marker=markers[planner],
                linewidths=0,
            )
            m = means[means["planner"] == planner]
            if len(m):
                ax.errorbar(
                    m["cost_mean"],
                    m["coverage_truth_mean"],
                    xerr=m["cost_sd"].fillna(0),
                    yerr=m["coverage_truth_sd"].fillna(0),
                    color=colours[planner],
                    marker=markers[planner],
                    markersize=7,
                    markeredgecolor="black" if bool(m["pareto"].iloc[0]) else "none",
                    linestyle="none",
                    capsize=2,
                    label=planner,
                )
        front = means[means["pareto"]].sort_values("cost_mean")
        if len(front):
            # the staircase of what is attainable: no cost lower at that coverage
            xs = np.repeat(front["cost_mean"].to_numpy(), 2)[1:]
            ys = np.repeat(front["coverage_truth_mean"].to_numpy(), 2)[:-1]
            ax.plot(xs, ys, color="black", linestyle="--", linewidth=1, zorder=0)
        survey = initial.loc[initial["terrain"] == terrain, "coverage_truth"]
        # the survey's coverage goes in the title: as a line it would squash the planners
        ax.set_title(
            f"{terrain} (after the survey: {survey.mean():.3f})" if len(survey) else terrain
        )
        ax.set_xlabel("path cost (m)")
        ax.set_ylabel("coverage (ground truth)")
        ax.grid(alpha=0.3)
    for ax in axes[n:]:
        ax.set_visible(False)
    # plain markers: the axes' handles carry error bars and the front's edge of one terrain
    handles = [
        Line2D([], [], color=colours[p], marker=markers[p], linestyle="none", markersize=7)
        for p in planner_names
    ]
    labels = planner_names
    fig.legend(
        handles,
        labels,
        loc="outside lower center",
        ncols=min(len(labels), 7),
        fontsize=8,
        frameon=False,
    )
    fig.suptitle("coverage against path cost; black-edged: on the Pareto front of the means")
    save_figure(fig, path, dpi=120)


def write(
    rows: pd.DataFrame, folder: Path, quick: bool, wall_s: float | None = None
) -> pd.DataFrame:
    """Write the table and the figure; return the summary table (with the share of the ceiling
    where :func:`ceiling_folder` holds ceiling runs of its terrains and seeds)."""
    from experiments.ceiling import ceiling_by_terrain_seed

    source = ceiling_folder(folder)
    table = summary(rows, ceiling_by_terrain_seed(source))
    text = table_markdown(rows, table, wall_s, source)
    write_text(folder / quick_name("table.md", quick), text)
    save_pareto_figure(rows, table, folder / quick_name("pareto.png", quick))
    return table


def report(rows: pd.DataFrame, folder: Path, quick: bool, wall_s: float) -> list[str]:
    """Write the table and the figure, print the table; return the names of the files."""
    table = write(rows, folder, quick, wall_s)
    metrics = table_metrics(rows, table)
    text = analysis.format_table(table, list(metrics), metrics).rename(columns=HEADERS)
    with pd.option_context("display.width", 220, "display.max_columns", 20):
        print(text.to_string(index=False))
    return [quick_name("table.md", quick), quick_name("pareto.png", quick)]


def main(argv: Sequence[str] | None = None) -> int:
    return runner.experiment_command(
        argv,
        name=NAME,
        description=__doc__.splitlines()[0],
        quick_help="2 terrains × 2 seeds",
        config=lambda args: config(args.quick, args.profile),
        report=report,
    )


if __name__ == "__main__":
    raise SystemExit(main())
