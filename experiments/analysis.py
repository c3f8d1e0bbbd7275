"""Analysis of an experiment's rows: the final phase, summaries over seeds, the Pareto front,
and tables as text or markdown."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

__all__ = [
    "DEFAULT_METRICS",
    "collided_runs",
    "experiment_table",
    "final_phase",
    "rounds_words",
    "paired_bootstrap",
    "format_table",
    "markdown",
    "pareto_front",
    "params_frame",
    "provenance",
    "results_page",
    "timing_columns",
]

#: Metrics that :func:`experiment_table` summarises unless told otherwise.
DEFAULT_METRICS = ("coverage", "coverage_truth", "cost", "duration_s", "calc_time_s")


#: A pass of the hull closer than this to the true seabed is a near miss (metres).
NEAR_PASS_M = 0.1


def timing_columns(columns: Sequence[str]) -> list[str]:
    """The wall-clock and memory columns among ``columns``: they differ between identical
    runs."""
    return [
        c
        for c in columns
        if (c.startswith("calc_") and c.endswith("_s"))
        or c in ("wall_s", "started_at", "peak_rss_gb", "peak_rss_of")
    ]


def params_frame(rows: pd.DataFrame, column: str = "params") -> pd.DataFrame:
    """The JSON column ``column`` (``params``, ``mission_params``, ``params_all``) as one
    column per parameter, aligned with ``rows``."""
    parsed = [json.loads(v) if isinstance(v, str) and v else {} for v in rows[column]]
    return pd.DataFrame(parsed, index=rows.index)


#: What a mission of several rounds spends in all: summed over its re-observation rows.
SUMMED = (
    "waypoints",
    "length_m",
    "turn_rad",
    "cost",
    "duration_s",
    "duration_flown_s",
    "calc_time_s",
    "limit_violations",
)
#: The closest a mission came, over its rounds: the least of its rows.
LEAST = ("min_clearance_m", "min_clearance_truth_m", "believed_clearance_m")


def final_phase(rows: pd.DataFrame) -> pd.DataFrame:
    """The result of each run: its last row (the coverage after its last round; a failed
    run's one row), with what its rounds spent in all (:data:`SUMMED`, over the rows after
    ``initial``), the closest it came (:data:`LEAST`, over all its rows) and its predicted
    collision probability over its rounds (1 - prod(1 - p)). For a run of one round these are
    that round's own figures."""
    last = rows.groupby("run_id", sort=False).tail(1).copy()
    if not len(rows) or "phase" not in rows:
        return last
    flown = rows[rows["phase"] != "initial"]
    summed = [c for c in SUMMED if c in rows]
    totals = flown[summed].apply(pd.to_numeric, errors="coerce").groupby(flown["run_id"])
    totals = totals.sum(min_count=1)
    was_flown = last["phase"] != "initial"
    for column in summed:
        last[column] = last["run_id"].map(totals[column]).where(was_flown, last[column])
    least = [c for c in LEAST if c in rows]
    closest = rows[least].apply(pd.to_numeric, errors="coerce").groupby(rows["run_id"]).min()
    for column in least:
        last[column] = last["run_id"].map(closest[column])
    if "predicted_risk" in rows:
        p = pd.to_numeric(flown["predicted_risk"], errors="coerce")
        safe = (1.0 - p).groupby(flown["run_id"]).prod(min_count=1)
        last["predicted_risk"] = 1.0 - last["run_id"].map(safe)
    return last


#: Resamples of a paired bootstrap, and its generator's seed (the intervals are reproducible).
BOOTSTRAP_RESAMPLES = 10_000
BOOTSTRAP_SEED = 0


def paired_bootstrap(
    values: np.ndarray, statistic=np.mean, level: float = 0.95
) -> tuple[float, float, float]:
    """The statistic of per-seed paired values (one per seed: a difference or a ratio of two
    planners on the same survey) and its percentile bootstrap interval over the seeds.

    Raises
    ------
    ValueError
        With fewer than 2 seeds (no interval), or a value that is not finite.
    """
    v = np.asarray(values, np.float64)
    if v.ndim != 1 or v.size < 2:
        raise ValueError(f"a paired interval needs at least 2 seeds; got {v.size}")
    if not np.isfinite(v).all():
        raise ValueError(f"paired values must be finite; got {v.tolist()}")
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    picks = rng.integers(0, v.size, size=(BOOTSTRAP_RESAMPLES, v.size))
    stats = statistic(v[picks], axis=1)
    tail = 100.0 * (1.0 - level) / 2.0
    lo, hi = np.percentile(stats, [tail, 100.0 - tail])
    return float(statistic(v)), float(lo), float(hi)


def rounds_words(rows: pd.DataFrame) -> str:
    """How many rounds the runs' missions flew, in words (for a table's text)."""
    rounds = rows[rows["phase"] != "initial"].groupby("run_id").size()
    most = int(rounds.max()) if len(rounds) else 0
    return f"up to {most} round{'s' * (most != 1)} flown"


def collided_runs(rows: pd.DataFrame) -> set[str]:
    """The run ids whose hull touched the true terrain in any phase."""
    if "collided" not in rows.columns:
        return set()
    flag = rows["collided"].astype(str).str.lower() == "true"
    return set(rows.loc[flag, "run_id"])


def experiment_table(
    rows: pd.DataFrame,
    metrics: Sequence[str] = DEFAULT_METRICS,
    by: Sequence[str] = ("terrain", "planner"),
) -> pd.DataFrame:
    """Mean and standard deviation over seeds of the final phase, per (terrain, planner).

    Parameters
    ----------
    rows : DataFrame
        Rows of :func:`experiments.runner.run`.
    metrics : sequence of str
        Columns to summarise.
    by : sequence of str
        Grouping columns. A group may not mix parameter combinations: add ``"params"`` or
        ``"mission_params"`` to ``by`` for a grid.

    Returns
    -------
    DataFrame
        One row per group, in the order of first appearance: the ``by`` columns, ``runs``,
        ``failed`` (failed runs, left out of the statistics), ``collisions`` (runs whose hull
        touched the true terrain in any phase; they stay in the statistics, with what they
        imaged before stopping), and ``<metric>_mean``, ``<metric>_sd`` (sample sd, NaN for
        one run).
    """
    missing = [m for m in (*metrics, *by) if m not in rows.columns]
    if missing:
        raise KeyError(
            f"no column {', '.join(map(repr, missing))}; columns: {', '.join(rows.columns)}"
        )
    last = final_phase(rows)
    hit = collided_runs(rows)
    out = []
    for key, group in last.groupby(list(by), sort=False):
        for column in ("params", "mission_params"):
            if column not in by and column in group and group[column].nunique() > 1:
                raise ValueError(
                    f"group {key} mixes {group[column].nunique()} values of {column!r}; "
                    f"add {column!r} to `by`"
                )
        ok = group[group["status"] != "failed"]
        record = dict(zip(by, key if isinstance(key, tuple) else (key,), strict=True))
        record |= {
            "runs": len(group),
            "failed": len(group) - len(ok),
            "collisions": int(group["run_id"].isin(hit).sum()),
        }
        for m in metrics:
            values = pd.to_numeric(ok[m], errors="coerce")
            record[f"{m}_mean"] = float(values.mean()) if len(values) else math.nan
            record[f"{m}_sd"] = float(values.std(ddof=1)) if len(values) > 1 else math.nan
        out.append(record)
    return pd.DataFrame(out)


def format_table(
    table: pd.DataFrame, metrics: Sequence[str] = DEFAULT_METRICS, digits: int | Mapping = 3
) -> pd.DataFrame:
    """An :func:`experiment_table` with each metric as the text ``mean ± sd``.

    ``digits`` is one number of decimals or a mapping metric -> decimals (default 3).
    """
    keep = [c for c in table.columns if not c.endswith(("_mean", "_sd"))]
    out = table[keep].copy()
    for m in metrics:
        d = digits.get(m, 3) if isinstance(digits, Mapping) else digits
        mean, sd = table[f"{m}_mean"], table[f"{m}_sd"]
        out[m] = [
            "—" if pd.isna(a) else (f"{a:.{d}f}" if pd.isna(b) else f"{a:.{d}f} ± {b:.{d}f}")
            for a, b in zip(mean, sd, strict=True)
        ]
    return out


def markdown(frame: pd.DataFrame) -> str:
    """A frame as a GitHub markdown table (no dependency on ``tabulate``)."""
    cols = [str(c) for c in frame.columns]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in frame.itertuples(index=False):
        cells = ["" if (isinstance(v, float) and math.isnan(v)) else str(v) for v in row]
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return "\n".join(lines) + "\n"


def pareto_front(df: pd.DataFrame, x: str = "cost", y: str = "coverage_truth") -> np.ndarray:
    """The points no other point dominates, minimising ``x`` and maximising ``y``.

    A point is dominated by another with ``x`` no larger and ``y`` no smaller, one of them
    strictly. Identical points do not dominate each other; rows with NaN are never on it.

    Returns
    -------
    (len(df),) bool
        Positional mask (use ``df[mask]``).
    """
    xs = pd.to_numeric(df[x], errors="coerce").to_numpy(np.float64)
    ys = pd.to_numeric(df[y], errors="coerce").to_numpy(np.float64)
    mask = np.zeros(len(df), bool)
    valid = np.flatnonzero(np.isfinite(xs) & np.isfinite(ys))
    order = valid[np.lexsort((-ys[valid], xs[valid]))]  # x ascending, then y descending
    best_y = -np.inf
    k = 0
    while k < len(order):
        same_x = [order[k]]
        while k + len(same_x) < len(order) and xs[order[k + len(same_x)]] == xs[order[k]]:
            same_x.append(order[k + len(same_x)])
        top = ys[same_x[0]]
        if top > best_y:
            for i in same_x:
                mask[i] = ys[i] == top
            best_y = top
        k += len(same_x)
    return mask


def provenance(rows: pd.DataFrame, wall_s: float | None) -> str:
    """One line for a results table: host, Python, git revision, runs, run time, wall clock."""
    first = rows.iloc[0]
    run_s = rows.groupby("run_id")["wall_s"].first().sum()
    wall = f", {wall_s:.0f} s wall clock for this invocation." if wall_s is not None else "."
    return (
        f"Host `{first['host']}`, Python {first['python']}, git `{first['git_revision']}`, "
        f"{rows['run_id'].nunique()} runs, {run_s:.0f} s of run time{wall}"
    )


def results_page(
    title: str,
    intro: str,
    rows: pd.DataFrame,
    wall_s: float | None,
    table: pd.DataFrame,
    findings: Sequence[str] | None = None,
) -> str:
    """An experiment's ``table.md``: ``# title``, how it was run (``intro``), the
    :func:`provenance` of ``rows``, the ``findings`` (one line each) if given, then ``table``
    as markdown."""
    lines = [f"# {title}", "", intro, "", provenance(rows, wall_s), ""]
    if findings is not None:
        lines += [*findings, ""]
    lines.append(markdown(table))
    return "\n".join(lines)
