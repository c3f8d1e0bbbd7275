"""The experiment runner: rows per run and phase, resume, failure rows, bad configs, format
versions, serial == Dask, and the Pareto front and summary table."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from experiments import analysis, runner, store, worker
from experiments.config import ExperimentConfig, PlannerSpec
from planners import registry
from replan.mission import MissionConfig
from replan.planning import PlanningProblem

TINY = ExperimentConfig(
    name="tiny",
    terrains=("tank",),
    planners=(PlannerSpec("paper", grid={"min_cover": [6, 15]}),),
    seeds=(0,),
    mission=MissionConfig.paper(),
)


@pytest.fixture(scope="module")
def serial_rows(tmp_path_factory) -> tuple[pd.DataFrame, Path]:
    out = tmp_path_factory.mktemp("serial")
    return runner.run(TINY, executor="serial", out_dir=out, progress=False), out


def _count_runs(monkeypatch) -> list:
    """Replace the worker function by one that records each run it is given."""
    executed = []
    real = worker.execute_run

    def counting(spec, context):
        executed.append(spec)
        return real(spec, context)

    monkeypatch.setattr(worker, "execute_run", counting)
    return executed


# ----------------------------------------------------------------------------- configs


def test_runs_expand_every_combination_in_order():
    config = ExperimentConfig(
        name="grid",
        terrains=("tank", "vents"),
        planners=(
            PlannerSpec("paper", grid={"min_cover": [6, 15], "improve": ["3opt", "none"]}),
            PlannerSpec("ilp+3opt", label="ilp"),
        ),
        seeds=(0, 1),
        mission_grid={"turn_weight_m_per_rad": [0.5, 2.0]},
    )
    runs = config.runs()
    assert len(runs) == 2 * 2 * 2 * (4 + 1)
    assert [r.terrain for r in runs[:20]] == ["tank"] * 20
    first = runs[:5]
    assert [dict(r.params) for r in first[:4]] == [
        {"min_cover": 6, "improve": "3opt"},
        {"min_cover": 6, "improve": "none"},
        {"min_cover": 15, "improve": "3opt"},
        {"min_cover": 15, "improve": "none"},
    ]
    assert first[4].label == "ilp" and first[4].planner == "ilp+3opt"
    assert first[0].mission.turn_weight_m_per_rad == 0.5
    assert len({r.run_id for r in runs}) == len(runs)
    assert [r.run_id for r in runs] == [r.run_id for r in config.runs()]
    # frozen and hashable: a grid given as a dict is stored as tuples
    assert config.planners[0].grid == (("min_cover", (6, 15)), ("improve", ("3opt", "none")))
    assert hash(config.planners[0]) == hash(
        PlannerSpec("paper", grid=dict(config.planners[0].grid))
    )


def test_runs_share_a_survey_only_where_it_is_the_same():
    a, b = ExperimentConfig(
        "w", ("tank",), ("paper",), mission_grid={"turn_weight_m_per_rad": [1.0, 2.0]}
    ).runs()
    assert a.survey_key == b.survey_key and a.run_id != b.run_id
    c, d = ExperimentConfig(
        "alt", ("tank",), ("paper",), mission_grid={"survey_altitude_m": [1.5, 2.0]}
    ).runs()
    assert c.survey_key != d.survey_key


@pytest.mark.parametrize(
    ("config", "message"),
    [
        (ExperimentConfig("x", ("nowhere",), ("paper",)), "known terrains: tank, rough"),
        (
            ExperimentConfig("x", ("tank",), ("best",)),
            re.escape("known planners: paper, greedy+ortools"),
        ),
        (
            ExperimentConfig("x", ("tank",), (PlannerSpec("paper", grid={"mincover": [6]}),)),
            "its parameters: candidates, view_distance_m, enforce_limits, min_cover",
        ),
        (
            ExperimentConfig("x", ("tank",), ("paper",), mission_grid={"turn_weight": [1.0]}),
            "its fields: survey_altitude_m",
        ),
    ],
)
def test_unknown_names_raise_key_error_listing_the_valid_ones(config, message, tmp_path):
    with pytest.raises(KeyError, match=message):
        runner.run(config, executor="serial", out_dir=tmp_path, progress=False)
    assert not (tmp_path / "x").exists()


def test_empty_grid_raises_value_error_naming_the_parameter(tmp_path):
    config = ExperimentConfig("x", ("tank",), (PlannerSpec("paper", grid={"min_cover": []}),))
    with pytest.raises(ValueError, match="'paper' parameter 'min_cover' is empty"):
        runner.run(config, executor="serial", out_dir=tmp_path, progress=False)
    config = ExperimentConfig("x", ("tank",), ("paper",), mission_grid={"clearance_m": ()})
    with pytest.raises(ValueError, match="mission grid of 'clearance_m' is empty"):
        runner.run(config, executor="serial", out_dir=tmp_path, progress=False)
    with pytest.raises(ValueError, match="'min_cover' must be a list of values"):
        PlannerSpec("paper", grid={"min_cover": 6})


def test_a_value_the_planner_rejects_fails_before_anything_runs(tmp_path):
    config = ExperimentConfig("x", ("tank",), (PlannerSpec("paper", grid={"min_cover": [-1]}),))
    with pytest.raises(ValueError, match=r"min_cover=-1 must be an integer in \[0, 100000\]"):
        runner.run(config, executor="serial", out_dir=tmp_path, progress=False)


# ----------------------------------------------------------------------------- rows


def test_one_row_per_phase_and_run_with_metadata(serial_rows):
    rows, out = serial_rows
    assert len(rows) == 2 * 2
    assert list(rows["phase"]) == ["initial", "reobservation"] * 2
    assert list(rows["params"]) == ['{"min_cover":6}'] * 2 + ['{"min_cover":15}'] * 2
    assert rows["run_id"].nunique() == 2
    assert set(rows["status"]) <= {"ok", "optimal"} and set(rows["error"]) == {""}
    assert (rows["experiment"] == "tiny").all() and (rows["planner"] == "paper").all()
    assert (rows["format_version"] == store.FORMAT_VERSION).all()
    # each row says how many its run wrote: the reader can tell a complete run from a cut one
    assert (rows["run_rows"] == 2).all() and store.incomplete_runs(rows) == set()
    for column in ("version_numpy", "version_ortools", "host", "python", "git_revision"):
        assert column in rows
    assert (rows["version_numpy"] == np.__version__).all()
    again = rows[rows["phase"] == "reobservation"]
    assert (again["waypoints"] > 0).all() and (again["coverage_truth"] > 0.9).all()
    # every stage of the calculation and of the plan is timed, on the re-observation rows
    for stage in ("reconstruct", "evaluate", "plan", "viewpoints", "select", "order", "transit"):
        assert again[f"calc_{stage}_s"].gt(0).all()
        assert rows.loc[rows["phase"] == "initial", f"calc_{stage}_s"].isna().all()
    # both runs share one survey: the initial phase is identical
    first = rows[rows["phase"] == "initial"].drop(columns=analysis.timing_columns(rows.columns))
    assert first.drop(columns=["run_id", "params", "params_all"]).nunique().max() == 1
    on_disk = store.load_runs(out / "tiny")
    assert len(on_disk) == 4 and set(on_disk["run_id"]) == set(rows["run_id"])


def test_rerun_skips_done_runs_and_force_runs_them_again(serial_rows, tmp_path, monkeypatch):
    rows, out = serial_rows
    folder = tmp_path / "tiny"
    folder.mkdir()
    (folder / "runs.csv").write_text((out / "tiny" / "runs.csv").read_text())
    executed = _count_runs(monkeypatch)
    again = runner.run(TINY, executor="serial", out_dir=tmp_path, progress=False)
    assert executed == []
    pd.testing.assert_frame_equal(again, rows)
    # rows of older code are reused, but not silently
    store.load_runs(folder).assign(git_revision="0ld").to_csv(folder / "runs.csv", index=False)
    with pytest.warns(UserWarning, match=r"2 runs are reused .* another git revision \(0ld;"):
        runner.run(TINY, executor="serial", out_dir=tmp_path, progress=False)
    assert executed == []

    wider = dataclasses.replace(
        TINY, planners=(PlannerSpec("paper", grid={"min_cover": [6, 15, 30]}),)
    )
    grown = runner.run(wider, executor="serial", out_dir=tmp_path, progress=False)
    assert [dict(s.params) for s in executed] == [{"min_cover": 30}]
    assert len(grown) == 6 and grown["run_id"].nunique() == 3

    executed.clear()
    before = store.load_runs(folder).set_index(["run_id", "phase"])["started_at"]
    only = dataclasses.replace(TINY, planners=(PlannerSpec("paper", grid={"min_cover": [30]}),))
    runner.run(only, executor="serial", out_dir=tmp_path, force=True, progress=False)
    assert [dict(s.params) for s in executed] == [{"min_cover": 30}]
    # the forced run replaced its rows; the other runs' rows are kept as they were
    after = store.load_runs(folder).set_index(["run_id", "phase"])["started_at"]
    assert len(after) == 6 and after.index.is_unique
    assert after.drop(index=executed[0].run_id).equals(before.drop(index=executed[0].run_id))


@dataclasses.dataclass(frozen=True)
class _FailingParams:
    message: str = "no plan today"


class FailingPlanner:
    """A planner that raises when asked to plan."""

    name = "failing"
    Params = _FailingParams

    def __init__(self, params: _FailingParams | None = None):
        self.params = params or _FailingParams()

    def plan(self, problem: PlanningProblem, seed: int = 0):
        raise RuntimeError(self.params.message)


def test_a_failing_run_is_a_row_with_its_error(tmp_path, monkeypatch):
    monkeypatch.setitem(registry._PLANNERS, "failing", f"{__name__}:FailingPlanner")
    config = ExperimentConfig(
        "fails",
        terrains=("tank",),
        planners=(PlannerSpec("failing", grid={"message": ["boom"]}), PlannerSpec("paper")),
        mission=MissionConfig.paper(),
    )
    rows = runner.run(config, executor="serial", out_dir=tmp_path, progress=False)
    failed = rows[rows["status"] == "failed"]
    assert len(failed) == 1 and failed["planner"].item() == "failing"
    assert failed["error"].item() == "RuntimeError: boom"
    assert np.isnan(failed["coverage"].item())
    assert len(rows[rows["planner"] == "paper"]) == 2
    table = analysis.experiment_table(rows, metrics=["coverage"])
    assert table.set_index("planner").loc["failing", ["runs", "failed"]].tolist() == [1, 1]
    assert np.isnan(table.set_index("planner").loc["failing", "coverage_mean"])


def test_a_folder_of_another_format_version_is_refused(tmp_path):
    folder = tmp_path / "tiny"
    folder.mkdir()
    pd.DataFrame({"run_id": ["abc"], "format_version": [0], "coverage": [0.5]}).to_csv(
        folder / "runs.csv", index=False
    )
    with pytest.raises(ValueError, match="incompatible runner .*format version 0"):
        runner.run(TINY, executor="serial", out_dir=tmp_path, progress=False)
    pd.DataFrame({"terrain": ["tank"]}).to_csv(folder / "runs.csv", index=False)
    with pytest.raises(ValueError, match="incompatible runner"):
        runner.run(TINY, executor="serial", out_dir=tmp_path, progress=False)


def test_dask_local_cluster_gives_the_serial_rows(serial_rows, tmp_path):
    distributed = pytest.importorskip("distributed")
    rows, _ = serial_rows
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, dashboard_address=None, processes=True
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        dask_rows = runner.run(TINY, executor=client, out_dir=tmp_path, progress=False)
    timing = analysis.timing_columns(rows.columns)
    assert "calc_time_s" in timing and "calc_plan_s" in timing and "wall_s" in timing
    pd.testing.assert_frame_equal(dask_rows.drop(columns=timing), rows.drop(columns=timing))


# ----------------------------------------------------------------------------- analysis


def test_pareto_front_is_exact_on_a_hand_made_frame():
    df = pd.DataFrame(
        {
            "cost": [1.0, 2.0, 2.0, 3.0, 1.0, 4.0, np.nan, 0.5],
            "coverage_truth": [0.5, 0.9, 0.9, 0.9, 0.4, 1.0, 1.0, 0.1],
        }
    )
    mask = analysis.pareto_front(df)
    assert mask.tolist() == [True, True, True, False, False, True, False, True]
    assert analysis.pareto_front(df.iloc[:0]).tolist() == []


def test_pareto_front_agrees_with_brute_force():
    rng = np.random.default_rng(3)
    df = pd.DataFrame({"a": rng.integers(0, 8, 200), "b": rng.integers(0, 8, 200)})
    x, y = df["a"].to_numpy(), df["b"].to_numpy()
    dominated = [
        bool(np.any((x <= x[i]) & (y >= y[i]) & ((x < x[i]) | (y > y[i])))) for i in range(len(df))
    ]
    assert analysis.pareto_front(df, x="a", y="b").tolist() == [not d for d in dominated]


def test_experiment_table_means_and_sds_of_the_final_phase():
    rows = pd.DataFrame(
        {
            "run_id": ["a", "a", "b", "b", "c", "c"],
            "terrain": ["tank"] * 6,
            "planner": ["p", "p", "p", "p", "q", "q"],
            "params": ["{}"] * 6,
            "mission_params": ["{}"] * 6,
            "seed": [0, 0, 1, 1, 0, 0],
            "phase": ["initial", "reobservation"] * 3,
            "status": ["ok"] * 6,
            "cost": [0.0, 10.0, 0.0, 14.0, 0.0, 7.0],
        }
    )
    table = analysis.experiment_table(rows, metrics=["cost"])
    assert table["planner"].tolist() == ["p", "q"]
    assert table["cost_mean"].tolist() == [12.0, 7.0]
    assert table["cost_sd"].iloc[0] == pytest.approx(np.sqrt(8.0)) and np.isnan(table["cost_sd"][1])
    text = analysis.format_table(table, ["cost"], 1)
    assert text["cost"].tolist() == ["12.0 ± 2.8", "7.0"]
    rows.loc[rows["run_id"] == "b", "params"] = '{"m":1}'
    with pytest.raises(ValueError, match="mixes 2 values of 'params'"):
        analysis.experiment_table(rows, metrics=["cost"])
    assert len(analysis.experiment_table(rows, ["cost"], by=("terrain", "planner", "params"))) == 3


def test_experiment_registry_resolves_lazily_and_names_the_known_ones():
    from experiments import cli, compare

    assert cli.experiment_main("compare") is compare.main
    with pytest.raises(KeyError, match="known experiments: paper_tank, compare"):
        cli.experiment_main("nope")
    assert cli.main(["experiment", "nope"]) == 2


# ----------------------------------------------------------------------------- field scale


def test_each_run_records_its_own_peak_memory_and_the_stage_files_are_cleared(tmp_path):
    rows = runner.run(TINY, executor="serial", out_dir=tmp_path, progress=True)
    # on Linux the peak is reset before each run, so it is the run's own
    assert (rows["peak_rss_of"] == "run").all()
    assert rows["peak_rss_gb"].between(0.05, 24.0).all()
    assert not (tmp_path / "tiny" / runner.STAGE_DIR).exists()


def test_observe_and_mission_name_each_stage_as_it_starts(tank_mission_stages):
    # the second round plans nothing (Algorithm 1 finds no view covering more than M faces
    # left), so it is not flown: the mission stops there
    stages, stop_reason = tank_mission_stages
    assert stages == [
        "survey",
        "reconstruct",
        "evaluate",
        "plan 1",
        "re-observe 1",
        "plan 2",
        "best images",
    ]
    assert stop_reason == "nothing left to plan"


@pytest.fixture(scope="module")
def tank_mission_stages() -> tuple[list[str], str]:
    import planners
    from replan import terrain
    from replan.mission import run_mission

    seen: list[str] = []
    config = MissionConfig.paper(rounds=2, planner_time_limit_s=5.0)
    done = run_mission(
        terrain.load("tank"), planners.make("paper"), config=config, on_stage=seen.append
    )
    return seen, done.stop_reason


def test_other_terrains_run_into_a_folder_of_their_own():
    field = runner.with_terrains(TINY, ["field20"])
    assert field.name == "tiny-field20" and field.terrains == ("field20",)
    assert runner.with_terrains(TINY, None) is TINY
    assert runner.with_terrains(TINY, ["tank"]) is TINY


def test_a_survey_at_another_altitude_runs_into_a_folder_of_its_own():
    high = runner.with_survey_altitude(TINY, 3.0)
    assert high.name == "tiny-survey3m" and high.mission.survey_altitude_m == 3.0
    assert runner.with_survey_altitude(TINY, None) is TINY
    assert runner.with_survey_altitude(TINY, 2.0) is TINY


def test_more_local_workers_than_the_cores_carry_are_refused_before_any_starts(tmp_path):
    from experiments.executors import WORKERS_PER_CORE, cores

    limit = WORKERS_PER_CORE * cores()
    with pytest.raises(
        ValueError,
        match=rf"workers=4096: this machine has {cores()} cores; ask "
        rf"for at most {limit} local workers",
    ):
        runner.run(TINY, executor=4096, out_dir=tmp_path, progress=False)
    assert not (tmp_path / "tiny" / "runs.csv").exists()  # nothing ran


def test_an_experiment_whose_every_run_failed_says_why_instead_of_crashing(
    tmp_path, monkeypatch, capsys
):
    """Before, the report crashed on a missing column and hid the stored reasons."""
    from experiments import compare

    monkeypatch.setitem(registry._PLANNERS, "failing", f"{__name__}:FailingPlanner")
    only_failing = ExperimentConfig(
        "compare", ("tank",), (PlannerSpec("failing"),), mission=MissionConfig.paper()
    )
    monkeypatch.setattr(compare, "config", lambda quick, profile: only_failing)
    assert compare.main(["--serial", "--no-progress", "--out", str(tmp_path)]) == 1
    captured = capsys.readouterr()
    assert "RuntimeError: no plan today" in captured.out
    assert "every one of the 1 runs failed; no table written" in captured.err
    assert not (tmp_path / "compare" / "table.md").exists()
    # run again: what is reused is said on the terminal, not only in a Python warning
    assert compare.main(["--serial", "--no-progress", "--out", str(tmp_path)]) == 1
    assert "1 of 1 runs were done already in" in capsys.readouterr().out
