"""The coverable ceiling (:mod:`experiments.ceiling`) and ``compare``'s share of it."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd
import pytest

from experiments import ceiling, cli, compare, runner
from replan import terrain

# ----------------------------------------------------------------------------- the configuration


def test_the_ceiling_is_planned_on_the_truth_in_the_ideal_world_with_the_exact_set_cover():
    cfg = ceiling.config()
    mission = cfg.mission
    assert mission.profile.name == "ideal"
    assert mission.plan_on_truth
    assert mission.rounds == ceiling.ROUNDS_MAX > 1
    assert mission.min_round_gain == 0.001
    # the comparison's survey: the ceiling of the same survey compare's planners start from
    assert (mission.survey_pattern, mission.survey_overlap) == ("credited", 0.2)
    assert cfg.terrains == tuple(terrain.available("tank"))
    assert cfg.seeds == (0, 1, 2, 3, 4)
    specs = [s for s in cfg.planners if s.label in ceiling.CEILING_LABELS]
    assert len(specs) == 4 and {s.name for s in specs} == {"ilp+ortools"}
    kinds = sorted(dict(s.grid)["candidates"][0] for s in specs)
    assert kinds == ["pooled", "pooled", "rich", "rich"]
    assert ceiling.REFERENCE.label in {s.label for s in cfg.planners}
    assert ceiling.REFERENCE.label not in ceiling.CEILING_LABELS
    cfg.validate()  # the dense parameters are the stages' own, and in their ranges


def test_the_ceiling_refuses_another_world(capsys):
    assert cli.main(["experiment", "ceiling", "--profile", "sea", "--no-progress"]) == 2
    assert "measured in the 'ideal' world" in capsys.readouterr().err


# ----------------------------------------------------------------------------- the maximum


def _rows(records: list[tuple]) -> pd.DataFrame:
    """Runner-like rows from (run_id, terrain, planner label, seed, phase, coverage_truth,
    status)."""
    columns = ["run_id", "terrain", "planner", "seed", "phase", "coverage_truth", "status"]
    return pd.DataFrame(records, columns=columns)


RICH, POOLED, POOLED_DENSE = "ceiling: rich", "ceiling: pooled", "ceiling: pooled, dense"


def test_the_ceiling_is_the_maximum_over_configurations_and_rounds():
    rows = _rows(
        [
            ("a", "tank", RICH, 0, "initial", 0.90, "ok"),
            ("a", "tank", RICH, 0, "reobservation_1", 0.95, "ok"),
            ("a", "tank", RICH, 0, "reobservation_2", 0.96, "ok"),
            ("b", "tank", POOLED_DENSE, 0, "initial", 0.90, "ok"),
            ("b", "tank", POOLED_DENSE, 0, "reobservation", 0.97, "ok"),
            # the reference is no ceiling configuration, nor is a failed run
            ("c", "tank", ceiling.REFERENCE.label, 0, "reobservation", 0.99, "ok"),
            ("d", "tank", POOLED, 1, "", 0.99, "failed"),
            ("e", "tank", RICH, 1, "initial", 0.80, "ok"),
            ("e", "tank", RICH, 1, "reobservation_1", 0.85, "ok"),
            ("e", "tank", RICH, 1, "reobservation_2", 0.86, "ok"),
            # a tie goes to the first configuration of ceiling_specs()
            ("f", "vents", POOLED, 0, "initial", 0.70, "ok"),
            ("f", "vents", POOLED, 0, "reobservation", 0.75, "ok"),
            ("g", "vents", RICH, 0, "initial", 0.70, "ok"),
            ("g", "vents", RICH, 0, "reobservation", 0.75, "ok"),
        ]
    )
    table = ceiling.ceiling_table(rows)
    assert table.to_dict("list") == {
        "terrain": ["tank", "tank", "vents"],
        "seed": [0, 1, 0],
        "ceiling": [0.97, 0.86, 0.75],
        "reached_by": [POOLED_DENSE, RICH, RICH],
        "rounds": [1, 2, 1],
    }
    assert list(ceiling.ceilings(rows).columns) == ["terrain", "seed", "ceiling"]


def test_no_ceiling_runs_give_an_empty_frame(tmp_path):
    empty = ceiling.ceiling_by_terrain_seed(tmp_path / "nothing")
    assert list(empty.columns) == ["terrain", "seed", "ceiling"] and not len(empty)
    only_paper = _rows([("c", "tank", "paper", 0, "reobservation", 0.9, "ok")])
    assert not len(ceiling.ceilings(only_paper))


@pytest.fixture(scope="module")
def tank_ceiling(tmp_path_factory) -> tuple[pd.DataFrame, Path]:
    """The ceiling of the tank, seed 0, at the cheap configurations (the rich and the pooled
    candidates at the comparison's defaults), and paper in the same world."""
    out = tmp_path_factory.mktemp("ceiling")
    cfg = ceiling.config(
        ("tank",), (0,), planners=(*ceiling.ceiling_specs(dense=False), ceiling.REFERENCE)
    )
    rows = runner.run(cfg, executor="serial", out_dir=out, progress=False)
    return rows, out / ceiling.NAME


def test_the_ceiling_is_at_least_what_paper_reaches_in_the_same_world(tank_ceiling):
    rows, folder = tank_ceiling
    assert (rows["status"] != "failed").all()
    assert set(rows["profile"]) == {"ideal"}
    found = ceiling.ceiling_by_terrain_seed(folder)  # read back from runs.csv
    assert found[["terrain", "seed"]].to_dict("list") == {"terrain": ["tank"], "seed": [0]}
    top = float(found["ceiling"].iloc[0])
    last = rows.groupby("run_id", sort=False).tail(1).set_index("planner")["coverage_truth"]
    survey = rows.loc[rows["phase"] == "initial", "coverage_truth"]
    paper = float(last[ceiling.REFERENCE.label])
    assert top >= paper > survey.max()
    assert top == max(last[label] for label in ceiling.CEILING_LABELS if label in last.index)
    page = ceiling.table_markdown(rows, wall_s=1.0)
    assert "| tank | 1 |" in page and "| 1/1 |" in page


# ----------------------------------------------------------------------------- compare's share


def _compare_rows() -> pd.DataFrame:
    """Two phases per run: paper on tank seeds 0-2 and vents seed 0, cost-benefit on tank seeds
    0-1 (seed 1 failed)."""
    finals = [
        ("p0", "tank", "paper", 0, 0.72),
        ("p1", "tank", "paper", 1, 0.72),
        ("p2", "tank", "paper", 2, 0.665),
        ("p3", "vents", "paper", 0, 0.70),
        ("c0", "tank", "cost-benefit", 0, 0.60),
    ]
    records = []
    for run_id, terrain_name, planner, seed, truth in finals:
        base = {"run_id": run_id, "terrain": terrain_name, "planner": planner, "seed": seed}
        records.append(base | {"phase": "initial", "coverage_truth": 0.5, "status": "ok"})
        records.append(base | {"phase": "reobservation", "coverage_truth": truth, "status": "ok"})
    records.append(
        {"run_id": "c1", "terrain": "tank", "planner": "cost-benefit", "seed": 1}
        | {"phase": "", "coverage_truth": math.nan, "status": "failed"}
    )
    rows = pd.DataFrame(records)
    for metric in compare.METRICS:
        if metric not in rows:
            rows[metric] = 1.0
    # what the tables' text reads: the world and where the rows were made
    return rows.assign(
        collided=False, profile="sea", host="test", python="3", git_revision="x", wall_s=1.0
    )


CEILINGS = pd.DataFrame(
    {"terrain": ["tank", "tank", "tank"], "seed": [0, 1, 2], "ceiling": [0.8, 0.9, 0.95]}
)


def test_the_share_of_the_ceiling_is_the_mean_over_seeds_of_coverage_over_ceiling():
    shares = compare.share_of_ceiling(_compare_rows(), CEILINGS).set_index("planner")
    # paper: 0.72/0.8, 0.72/0.9, 0.665/0.95 = 0.9, 0.8, 0.7; vents has no ceiling: no row
    assert list(shares.index) == ["paper", "cost-benefit"]
    assert shares.loc["paper", "share_of_ceiling_mean"] == pytest.approx(0.8)
    assert shares.loc["paper", "share_of_ceiling_sd"] == pytest.approx(0.1)
    assert shares.loc["paper", "share_of_ceiling_seeds"] == 3
    # cost-benefit: its failed seed 1 is left out, 0.60/0.8
    assert shares.loc["cost-benefit", "share_of_ceiling_mean"] == pytest.approx(0.75)
    assert math.isnan(shares.loc["cost-benefit", "share_of_ceiling_sd"])
    assert shares.loc["cost-benefit", "share_of_ceiling_seeds"] == 1


def test_compare_shows_the_share_only_where_a_ceiling_is_known():
    rows = _compare_rows()
    table = compare.summary(rows, CEILINGS)
    text = compare.table_markdown(rows, table, None, Path("results/ceiling"))
    assert "| share of ceiling |" in text and "`results/ceiling/runs.csv`" in text
    vents = table[table["terrain"] == "vents"].iloc[0]
    assert math.isnan(vents["share_of_ceiling_mean"])
    shown = compare.analysis.format_table(table, ["share_of_ceiling"], 3)
    assert shown["share_of_ceiling"].tolist() == ["0.800 ± 0.100", "0.750", "—"]
    for no_ceiling in (None, ceiling.ceilings(pd.DataFrame())):
        plain = compare.summary(rows, no_ceiling)
        assert "share_of_ceiling_mean" not in plain
        assert "share of ceiling" not in compare.table_markdown(rows, plain, None)


def test_compare_reads_the_ceiling_beside_its_folder(tmp_path, monkeypatch):
    assert compare.ceiling_folder(Path("results/compare")) == Path("results/ceiling")
    assert compare.ceiling_folder(Path("r/compare-field20")) == Path("r/ceiling-field20")
    asked = []

    def known(folder):
        asked.append(folder)
        return CEILINGS

    monkeypatch.setattr(ceiling, "ceiling_by_terrain_seed", known)
    table = compare.write(_compare_rows(), tmp_path / "compare", quick=True)
    assert asked == [tmp_path / "ceiling"]
    assert "share_of_ceiling_mean" in table
    assert "share of ceiling" in (tmp_path / "compare" / "table_quick.md").read_text()
    monkeypatch.undo()
    # no ceiling runs there: no column, no crash
    table = compare.write(_compare_rows(), tmp_path / "compare", quick=True)
    assert "share_of_ceiling_mean" not in table
