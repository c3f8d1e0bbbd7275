"""The `ceiling` experiment: the coverable ceiling of each benchmark terrain and seed.

The ceiling is the truth coverage reached when the vehicle knows the ground truth and the world
makes no error. Each mission flies the benchmark comparison's survey
(:data:`experiments.compare.SURVEY`) in the ``ideal`` profile, then plans on the ground truth
itself (``plan_on_truth``: the believed mesh is the truth) with the exact set cover
(``ilp+ortools``), round after round (at most :data:`ROUNDS_MAX`) until a round gains under
:data:`MIN_ROUND_GAIN` or nothing is left to plan. It runs in several configurations
(:func:`ceiling_specs`): the rich and the pooled candidates (the paper's and the rich ones
together), each at the comparison's defaults and at :data:`DENSE` (every candidate knob at the
richest that still runs in about a minute). The ceiling of a (terrain, seed) is the **maximum**
truth coverage over every ceiling configuration's runs and rounds (:func:`ceilings`): richer
candidates or more rounds may raise it, nothing may lower it (a denser set may cost its transit
the budget and fly fewer way points, so it is one more configuration, never a replacement). It
is an upper reference, not a proved bound: a run elsewhere flies other images (errors, its own
survey) and may image a face no ceiling run did.

Writes ``results/ceiling/``: ``runs.csv`` (every run's rows, :mod:`experiments.runner`) and
``table.md`` (per terrain: the ceiling's mean ± sd over seeds, min, max, each seed's, the rounds
flown, which configuration reached it, and ``paper`` in the same world; then every
configuration's own coverage). ``--quick``: tank, seed 0, into the same ``runs.csv``
(``table_quick.md``). :func:`ceiling_by_terrain_seed` reads the committed ``runs.csv`` for other
experiments (``compare``'s share of the ceiling).

Run: ``replan experiment ceiling [--quick] [--seeds S ...] [--serial | --workers N] [--force]``.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from experiments import analysis, runner
from experiments.compare import SURVEY
from experiments.config import ExperimentConfig, PlannerSpec
from experiments.store import load_runs, quick_name, write_text

NAME = "ceiling"
SEEDS = (0, 1, 2, 3, 4)
QUICK_TERRAINS = ("tank",)
QUICK_SEEDS = (0,)
#: The world the ceiling is measured in: no error of navigation, control or ranging.
PROFILE = "ideal"
#: At most this many re-observation rounds (none was needed past the third on the benchmark
#: terrains); the mission stops after a round whose gain is below :data:`MIN_ROUND_GAIN`.
ROUNDS_MAX = 10
MIN_ROUND_GAIN = 0.001
#: The planner's budget per round: the ceiling is no on-site plan, and the dense candidates'
#: selection (HiGHS, at most its own 30 s) must leave the ordering and the transit enough of it
#: (at the on-site 50 s the transit ran out on vents and way points were dropped).
PLANNER_TIME_LIMIT_S = 120.0
#: The exact set cover, ordered by OR-Tools over the candidates' headings.
PLANNER = "ilp+ortools"
#: The candidate stages tried (:data:`planners.pipeline.CANDIDATE_STAGES`): ``pooled`` holds
#: ``rich``'s candidates and the paper's, yet its plan is not always the better one.
CANDIDATES = ("rich", "pooled")
#: The densest candidate parameters (the rich stage's, and the grouping's threshold): every
#: distance a forward or downward view may take below d_max (4 m) at 0.5 m steps, headings
#: turned up to 60 degrees (the canyon's walls are imaged only turned past 30, none more past
#: 60), seeds every 0.1 m (0.25 m by default), and no uncovered group too small to plan for.
#: A tank run takes about 15 s, the slowest (vents) about 90 s on one core.
DENSE = {
    "view_distances_m": (1.0, 1.5, 2.0, 2.5, 3.0, 3.5),
    "heading_offsets_deg": (-60.0, -45.0, -30.0, -15.0, 0.0, 15.0, 30.0, 45.0, 60.0),
    "seed_spacing_m": 0.1,
    "min_group_area_m2": 0.0,
}
#: The paper's planner in the same world: a reference the ceiling must reach, not one of its
#: configurations.
REFERENCE = PlannerSpec("paper", label="paper (same world)")


def ceiling_specs(dense: bool = True) -> tuple[PlannerSpec, ...]:
    """The ceiling's configurations: :data:`PLANNER` on each of :data:`CANDIDATES` at the
    comparison's defaults and, with ``dense``, at :data:`DENSE`."""
    specs = [
        PlannerSpec(PLANNER, {"candidates": (kind,)}, label=f"ceiling: {kind}")
        for kind in CANDIDATES
    ]
    if dense:
        grid = {name: (value,) for name, value in DENSE.items()}
        specs += [
            PlannerSpec(PLANNER, {"candidates": (kind,)} | grid, label=f"ceiling: {kind}, dense")
            for kind in CANDIDATES
        ]
    return tuple(specs)


#: The labels of every ceiling configuration: their runs, and only theirs, make the ceiling.
CEILING_LABELS = frozenset(spec.label for spec in ceiling_specs())


def mission_config():
    """The ceiling's mission: the comparison's survey in the ideal world, planned on the truth,
    rounds until one gains under :data:`MIN_ROUND_GAIN`."""
    from replan.mission import MissionConfig

    return MissionConfig.paper(
        profile=PROFILE,
        plan_on_truth=True,
        rounds=ROUNDS_MAX,
        min_round_gain=MIN_ROUND_GAIN,
        planner_time_limit_s=PLANNER_TIME_LIMIT_S,
        **SURVEY,
    )


def config(
    terrains: Sequence[str] | None = None,
    seeds: Sequence[int] = SEEDS,
    planners: Sequence[PlannerSpec] | None = None,
) -> ExperimentConfig:
    """The ceiling's configurations and :data:`REFERENCE` (or ``planners``) on ``terrains``
    (default: the tank family, the comparison's) × ``seeds``, in :func:`mission_config`."""
    from replan import terrain as terrains_module

    return ExperimentConfig(
        name=NAME,
        terrains=tuple(terrains) if terrains else tuple(terrains_module.available("tank")),
        planners=tuple(planners) if planners is not None else (*ceiling_specs(), REFERENCE),
        seeds=tuple(seeds),
        mission=mission_config(),
    )


# ----------------------------------------------------------------------------- the ceiling


def _rounds(rows: pd.DataFrame) -> pd.Series:
    """Re-observation rounds flown per run id."""
    flown = rows["phase"].astype(str).str.startswith("reobservation")
    return flown.groupby(rows["run_id"], sort=False).sum().astype(int)


def ceiling_table(rows: pd.DataFrame) -> pd.DataFrame:
    """Per (terrain, seed): the ceiling, the configuration whose run reached it (the first in
    :func:`ceiling_specs`' order on a tie) and the rounds that run flew.

    Parameters
    ----------
    rows : DataFrame
        Rows of the runner (``runs.csv``); only the runs labelled as a ceiling configuration
        (:data:`CEILING_LABELS`) and not failed count, every phase of them.

    Returns
    -------
    DataFrame
        Columns ``terrain``, ``seed``, ``ceiling`` (the maximum ``coverage_truth``),
        ``reached_by`` (a label), ``rounds`` (int); sorted by terrain and seed. Empty (with
        those columns) when no ceiling run is in ``rows``.
    """
    columns = ["terrain", "seed", "ceiling", "reached_by", "rounds"]
    if not len(rows) or "planner" not in rows:
        return pd.DataFrame(columns=columns)
    ok = rows[rows["planner"].isin(CEILING_LABELS) & (rows["status"] != "failed")].copy()
    ok["coverage_truth"] = pd.to_numeric(ok["coverage_truth"], errors="coerce")
    ok = ok[ok["coverage_truth"].notna()]
    if not len(ok):
        return pd.DataFrame(columns=columns)
    rank = {spec.label: k for k, spec in enumerate(ceiling_specs())}
    rounds = _rounds(ok)
    ok = ok.assign(_rank=ok["planner"].map(rank), seed=ok["seed"].astype(int))
    best = (
        ok.sort_values(["coverage_truth", "_rank"], ascending=[False, True], kind="stable")
        .groupby(["terrain", "seed"], sort=True)
        .head(1)
        .sort_values(["terrain", "seed"])
    )
    return pd.DataFrame(
        {
            "terrain": best["terrain"].to_numpy(),
            "seed": best["seed"].to_numpy(),
            "ceiling": best["coverage_truth"].to_numpy(),
            "reached_by": best["planner"].to_numpy(),
            "rounds": best["run_id"].map(rounds).to_numpy(),
        }
    )


def ceilings(rows: pd.DataFrame) -> pd.DataFrame:
    """Per (terrain, seed) the ceiling: the maximum truth coverage over every ceiling
    configuration's runs and rounds in ``rows`` (columns ``terrain``, ``seed``, ``ceiling``)."""
    return ceiling_table(rows)[["terrain", "seed", "ceiling"]].reset_index(drop=True)


def ceiling_by_terrain_seed(folder: Path = Path("results/ceiling")) -> pd.DataFrame:
    """The ceilings of the runs stored in ``folder/runs.csv`` (:func:`ceilings`): columns
    ``terrain``, ``seed``, ``ceiling``; empty when the folder holds no ceiling run. Every
    ceiling run in the file counts, so a richer configuration run there later only raises it."""
    return ceilings(load_runs(Path(folder), warn=False))


# ----------------------------------------------------------------------------- tables


def _mean_sd(values: pd.Series, digits: int = 3) -> str:
    values = pd.to_numeric(values, errors="coerce").dropna()
    if not len(values):
        return "—"
    if len(values) == 1:
        return f"{values.iloc[0]:.{digits}f}"
    return f"{values.mean():.{digits}f} ± {values.std(ddof=1):.{digits}f}"


def _span(values: pd.Series) -> str:
    lo, hi = int(values.min()), int(values.max())
    return str(lo) if lo == hi else f"{lo}–{hi}"


def terrain_table(rows: pd.DataFrame) -> pd.DataFrame:
    """``table.md``'s first table: one row per terrain (text cells), in registry order."""
    from replan import terrain as terrains_module

    rank = {name: k for k, name in enumerate(terrains_module.available())}
    per_seed = ceiling_table(rows)
    per_seed = per_seed.sort_values("terrain", key=lambda c: c.map(rank), kind="stable")
    last = analysis.final_phase(rows[rows["status"] != "failed"])
    # every run of a (terrain, seed) flies the same survey: one value per seed
    initial = rows[rows["phase"] == "initial"].groupby(["terrain", "seed"])["coverage_truth"]
    survey = initial.first().reset_index()
    reference = last[last["planner"] == REFERENCE.label].assign(
        seed=lambda f: f["seed"].astype(int)
    )
    out = []
    for terrain, group in per_seed.groupby("terrain", sort=False):
        ref = reference[reference["terrain"] == terrain].set_index("seed")["coverage_truth"]
        ref = pd.to_numeric(ref, errors="coerce")
        paired = group.set_index("seed")["ceiling"].align(ref, join="inner")
        reached = group["reached_by"].str.removeprefix("ceiling: ").value_counts()
        out.append(
            {
                "terrain": terrain,
                "seeds": len(group),
                "after the survey": _mean_sd(
                    survey.loc[survey["terrain"] == terrain, "coverage_truth"]
                ),
                "ceiling": _mean_sd(group["ceiling"]),
                "min": f"{group['ceiling'].min():.3f}",
                "max": f"{group['ceiling'].max():.3f}",
                "per seed": ", ".join(
                    f"{s}: {c:.3f}" for s, c in zip(group["seed"], group["ceiling"], strict=True)
                ),
                "rounds flown": _span(group["rounds"]),
                "reached by": ", ".join(f"{k} ×{n}" for k, n in reached.items()),
                REFERENCE.label: _mean_sd(ref),
                "ceiling ≥ paper": (
                    f"{int((paired[0] >= paired[1]).sum())}/{len(paired[0])}" if len(ref) else "—"
                ),
            }
        )
    return pd.DataFrame(out)


def configuration_table(rows: pd.DataFrame) -> pd.DataFrame:
    """``table.md``'s second table: per terrain and planner label, its final truth coverage,
    rounds flown, rounds planned at a time limit, and calculation time over all its rounds."""
    rounds = _rounds(rows)
    phases = rows[rows["phase"].astype(str).str.startswith("reobservation")]
    limited = (phases["status"] == "time_limit").groupby(phases["run_id"]).sum()
    calc = pd.to_numeric(phases["calc_time_s"], errors="coerce").groupby(phases["run_id"]).sum()
    hit = analysis.collided_runs(rows)
    last = analysis.final_phase(rows)
    out = []
    for (terrain, label), group in last.groupby(["terrain", "planner"], sort=False):
        ok = group[group["status"] != "failed"]
        ids = ok["run_id"]
        out.append(
            {
                "terrain": terrain,
                "configuration": label,
                "runs": len(group),
                "failed": len(group) - len(ok),
                "collisions": int(group["run_id"].isin(hit).sum()),
                "coverage (truth)": _mean_sd(ok["coverage_truth"]),
                "rounds flown": _span(ids.map(rounds)) if len(ids) else "—",
                "rounds at a time limit": int(ids.map(limited).fillna(0).sum()),
                "calc time, all rounds (s)": _mean_sd(ids.map(calc), 1),
            }
        )
    return pd.DataFrame(out)


def table_markdown(rows: pd.DataFrame, wall_s: float | None) -> str:
    """``table.md``: how the ceiling was made, the per-terrain table, the configurations'."""
    seeds = ", ".join(map(str, sorted(rows["seed"].astype(int).unique())))
    dense = ", ".join(f"`{k}={v}`" for k, v in DENSE.items())
    intro = (
        f"The coverable ceiling: the truth coverage reached in the **{PROFILE}** world "
        "(`replan.errors`) when the vehicle plans on the ground truth itself (`plan_on_truth`), "
        f"after the comparison's survey (tracks spaced by criterion [c]'s footprint, "
        f"{SURVEY['survey_overlap']:.0%} overlap), with the exact set cover `{PLANNER}`, rounds "
        f"repeated (at most {ROUNDS_MAX}) until one gains under {MIN_ROUND_GAIN} or nothing is "
        f"left to plan; {PLANNER_TIME_LIMIT_S:g} s planning budget per round. Configurations: "
        f"the `rich` and the `pooled` candidates (`pooled`: the paper's and the rich ones), each "
        f"at the comparison's defaults and *dense* ({dense}). The ceiling of a terrain and seed "
        "is the maximum truth coverage over every configuration's runs and rounds (the last "
        "round's is a run's highest: coverage only grows), so richer candidates or more rounds "
        "may raise it and nothing lowers it; mean ± sd over seeds "
        f"{seeds}. `rounds flown` and `reached by` are those of the run that reached it. "
        f"`{REFERENCE.label}` is the paper's planner in the same world and mission, a reference, "
        "not a configuration. The ceiling is an upper reference, not a proved bound: a run in "
        "another world flies other images and may image a face no ceiling run did. "
        "`experiments.ceiling.ceiling_by_terrain_seed()` reads these runs for other experiments."
    )
    page = analysis.results_page(
        f"{NAME}: the coverable ceiling per terrain", intro, rows, wall_s, terrain_table(rows)
    )
    return (
        page.rstrip("\n")
        + "\n\n## Each configuration\n\nMean ± sd over seeds of the last round's truth "
        "coverage; rounds planned at a time limit (the selection's or the budget's); calculation "
        "time summed over a run's rounds.\n\n" + analysis.markdown(configuration_table(rows))
    )


def report(rows: pd.DataFrame, folder: Path, quick: bool, wall_s: float) -> list[str]:
    """Write ``table.md`` (or ``table_quick.md``), print the per-terrain table; return the
    names of the files written."""
    name = quick_name("table.md", quick)
    write_text(folder / name, table_markdown(rows, wall_s))
    with pd.option_context("display.width", 220, "display.max_columns", 20):
        print(terrain_table(rows).drop(columns="per seed").to_string(index=False))
    return [name]


def _config_from_args(args: argparse.Namespace) -> ExperimentConfig:
    if args.profile != PROFILE:
        raise ValueError(
            f"the ceiling is measured in the {PROFILE!r} world; got profile {args.profile!r} "
            f"(from --profile or the vehicle file: pass --profile {PROFILE})"
        )
    if args.quick:
        return config(QUICK_TERRAINS, QUICK_SEEDS)
    return config(seeds=args.seeds or SEEDS)


def main(argv: Sequence[str] | None = None) -> int:
    return runner.experiment_command(
        argv,
        name=NAME,
        description=__doc__.splitlines()[0],
        quick_help="tank, seed 0",
        config=_config_from_args,
        report=report,
        seeds=SEEDS,
        profile=PROFILE,
    )


if __name__ == "__main__":
    raise SystemExit(main())
