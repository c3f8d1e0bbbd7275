"""The sweep and scaling experiments' pure parts: configs, parsing, summaries, the power-law fit."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from experiments import analysis, compare, scaling, sweep_threshold, sweep_turn_weight
from replan.vehicle import TRI_TON

# -- scaling ----------------------------------------------------------------------------------


@pytest.mark.parametrize("k, a", [(1.0, 1e-4), (1.37, 3e-6), (0.5, 2.0), (2.2, 1e-9)])
def test_power_fit_recovers_an_exact_power_law(k, a):
    faces = np.array([1e3, 2e3, 5e3, 1e4, 5e4, 2e5])
    fit = scaling.fit_power_law(faces, a * faces**k)
    assert fit.exponent == pytest.approx(k, abs=1e-10)
    assert fit.coefficient == pytest.approx(a, rel=1e-8)
    assert fit.n_points == faces.size
    np.testing.assert_allclose(fit.predict(faces), a * faces**k, rtol=1e-8)


def test_power_fit_leaves_out_times_under_the_floor_and_non_finite_ones():
    faces = np.array([1e3, 1e4, 1e5, 1e6, 1e7])
    times = 1e-6 * faces**1.5
    times[0] = 5e-4  # timer noise: would bend the line if it were fitted
    times[-1] = np.nan
    fit = scaling.fit_power_law(faces, times, min_time_s=1e-3)
    assert fit.exponent == pytest.approx(1.5, abs=1e-10)
    assert fit.n_points == 3


def test_field_series_are_fitted_against_the_true_faces_and_tabulated_per_site():
    rows = []
    for side, faces in ((20.0, 25_000), (50.0, 150_000), (100.0, 600_000)):
        base = {"side_m": side, "target_faces": int(side), "faces": faces, "status": "ok"}
        base |= {"mesh_faces": faces + 1, "uncovered": faces // 10, "note": ""}
        times = {("survey", "survey"): 1e-4 * faces, ("reconstruct", "reconstruct"): 3e-5 * faces}
        times[("evaluate", "evaluate")] = 1e-6 * faces**1.1
        for name in ("paper", scaling.FIELD_CONTENDER):
            for stage in ("viewpoints", "transit", "plan"):
                times[(name, stage)] = 2e-5 * faces**1.05
            times[(name, "calculation")] = 5e-5 * faces
        for (component, stage), t in times.items():
            extra = {"waypoints": 7, "peak_rss_gb": 1.5} if component in ("paper",) else {}
            if component == scaling.FIELD_CONTENDER:
                extra = {"waypoints": 9, "peak_rss_gb": 1.75}
            rows.append(base | {"component": component, "stage": stage, "time_s": t} | extra)
    table = pd.DataFrame(rows)
    fits = scaling.exponents(table, scaling.FIELD_SERIES).set_index(["component", "stage"])
    assert fits.loc[("evaluate", "evaluate"), "exponent"] == pytest.approx(1.1, abs=1e-9)
    assert fits.loc[("paper", "transit"), "exponent"] == pytest.approx(1.05, abs=1e-9)
    assert fits.loc[("survey", "survey"), "faces_max"] == 600_000
    text = scaling.field_markdown(table)
    line = next(x for x in text.splitlines() if x.startswith("| 100 |") and "| paper |" in x)
    assert "| 600000 | 600001 | 60000 | 60.0 | 18.0 |" in line and line.endswith("| 7 | 1.50 |")
    assert sum(x.startswith("| ") and x[2].isdigit() for x in text.splitlines()) == 6


def test_power_fit_needs_two_face_counts_and_positive_faces():
    assert np.isnan(scaling.fit_power_law([1e3, 1e3], [0.1, 0.2]).exponent)
    with pytest.raises(ValueError, match="positive"):
        scaling.fit_power_law([0.0, 10.0], [0.1, 0.2])
    with pytest.raises(ValueError, match="one length"):
        scaling.fit_power_law([1.0, 10.0], [0.1])


@pytest.mark.parametrize("n_faces", [1_000, 8_000])
def test_scaling_terrain_has_about_the_faces_asked_for(n_faces):
    t = scaling.scaling_terrain(n_faces)
    assert abs(t.mesh.n_faces - n_faces) / n_faces < 0.05
    assert t.bounds_xy_m == scaling.TANK_BOUNDS_XY_M


def test_scaling_terrain_is_one_surface_at_every_resolution():
    coarse, fine = scaling.scaling_terrain(2_000), scaling.scaling_terrain(30_000)
    xy = np.array([[3.1, -1.2], [6.0, 0.4], [9.3, 2.2]])
    # a coarse mesh's linear facets stand within a few cm of the smooth surface
    np.testing.assert_allclose(coarse.surface_z(xy), fine.surface_z(xy), atol=0.05)
    assert fine.mesh.vertices[:, 2].std() > 0.15  # rough, not flat
    with pytest.raises(ValueError, match="n_faces"):
        scaling.scaling_terrain(3)


def test_reconstruction_setup_builds_a_mesh_near_the_target_size():
    target = 4_000
    terrain = scaling.scaling_terrain(target)
    points, params = scaling.reconstruction_setup(terrain, target)
    rec = scaling.reconstruct_mesh_timed(points, params)
    assert 0.5 * target < rec.mesh.n_faces < 2 * target


def _synthetic_table(sizes, exponents_by_series):
    rows = []
    for f in sizes:
        for (component, stage), k in exponents_by_series.items():
            rows.append(
                {
                    "faces": f,
                    "mesh_faces": f,
                    "component": component,
                    "stage": stage,
                    "time_s": 1e-5 * f**k,
                    "status": "ok",
                }
            )
    return pd.DataFrame(rows)


def test_exponents_fit_each_series_and_ignore_skipped_rows():
    series = {
        ("evaluate", "evaluate"): 0.8,
        ("reconstruct", "reconstruct"): 1.1,
        ("paper", "viewpoints"): 1.6,
    }
    table = _synthetic_table([1e3, 1e4, 1e5], series)
    skipped = {"faces": 1e6, "component": "paper", "stage": "viewpoints", "time_s": 1e9}
    table = pd.concat([table, pd.DataFrame([skipped | {"status": "skipped"}])])
    fits = scaling.exponents(table).set_index(["component", "stage"])
    for key, k in series.items():
        assert fits.loc[key, "exponent"] == pytest.approx(k, abs=1e-9)
        assert fits.loc[key, "exponent_large"] == pytest.approx(k, abs=1e-9)
    assert (fits["faces_large_min"] == 10_000).all()  # the larger half of 3 sizes: 2 of them
    assert fits.loc[("paper", "viewpoints"), "faces_max"] == 100_000
    assert ("paper", "ordering") not in fits.index  # absent series are not invented


def test_a_planner_over_its_budget_is_skipped_at_larger_sizes(monkeypatch, capsys):
    def fake_time_size(n_faces, planner_names, seed, repeats, time_limit_s):
        rows = [{"faces": n_faces, "component": "evaluate", "stage": "evaluate", "time_s": 0.1}]
        for name in planner_names:
            # paper takes a second per thousand faces; ilp+ortools a tenth of that
            per_k = 1.0 if name == "paper" else 0.1
            rows.append(
                {
                    "faces": n_faces,
                    "component": name,
                    "stage": "plan",
                    "time_s": per_k * n_faces / 1e3,
                }
            )
        return [r | {"target_faces": n_faces, "seed": seed, "status": "ok"} for r in rows]

    monkeypatch.setattr(scaling, "time_size", fake_time_size)
    table = scaling.run([1_000, 3_000, 10_000], planner_budget_s=2.0, progress=False)
    plan = table[table["stage"] == "plan"].set_index(["component", "faces"])["status"]
    assert plan[("paper", 1_000)] == "ok" and plan[("paper", 3_000)] == "ok"
    assert plan[("paper", 10_000)] == "skipped"
    assert (plan.loc["ilp+ortools"] == "ok").all()
    assert "paper planned for 3 s" in capsys.readouterr().out


# -- sweep_threshold --------------------------------------------------------------------------


def test_sweep_threshold_config_lists_every_setting_on_every_terrain_and_seed():
    cfg = sweep_threshold.config()
    cfg.validate()
    runs = cfg.runs()
    n_settings = 2 * len(sweep_threshold.MIN_COVERS) + len(sweep_threshold.VIEW_BUDGETS)
    assert len(runs) == len(sweep_threshold.TERRAINS) * len(sweep_threshold.SEEDS) * n_settings
    paper = sorted(dict(r.params)["min_cover"] for r in runs if r.planner == "paper")
    assert sorted(set(paper)) == [2, 4, 6, 10, 15, 20, 30]
    budgets = {dict(r.params)["view_budget"] for r in runs if r.planner == "ilp+ortools"}
    assert None in budgets and 5 in budgets
    assert {r.mission.waypoint_handling for r in runs} == {"check"}  # as compare
    assert {r.terrain for r in runs} == {"tank", "vents", "canyon"}


def test_sweep_threshold_quick_is_a_subset_of_the_full_runs():
    quick = {r.run_id for r in sweep_threshold.config(quick=True).runs()}
    full = {r.run_id for r in sweep_threshold.config().runs()}
    assert len(quick) == 10  # 4 M for paper and cost-benefit, 2 budgets
    assert quick <= full  # so --quick results are reused by the full run


def _rows(records):
    """Runner-shaped rows: an initial and a re-observation phase per record."""
    rows = []
    for k, r in enumerate(records):
        base = {
            "run_id": f"r{k}",
            "terrain": r.get("terrain", "tank"),
            "planner": r["planner"],
            "planner_name": r["planner"],
            "params": json.dumps(r.get("params", {})),
            "mission_params": json.dumps(r.get("mission_params", {})),
            "seed": r.get("seed", 0),
            "status": "ok",
        }
        metrics = {m: r.get(m, 0.0) for m in ("coverage", "coverage_truth", "cost")}
        metrics |= {m: r.get(m, 0.0) for m in ("length_m", "turn_rad", "waypoints")}
        metrics |= {m: r.get(m, 0.0) for m in ("duration_s", "calc_time_s")}
        rows.append(base | {"phase": "initial", "coverage": 0.7, "coverage_truth": 0.6})
        rows.append(base | {"phase": "reobservation"} | metrics)
    return pd.DataFrame(rows)


def test_swept_value_names_each_setting():
    rows = _rows(
        [
            {"planner": "paper", "params": {"min_cover": 6}},
            {"planner": "ilp+ortools", "params": {"view_budget": 10}},
            {"planner": "ilp+ortools", "params": {"view_budget": None}},
        ]
    )
    assert list(sweep_threshold.swept_value(rows.iloc[::2])) == ["M=6", "B=10", "B=all"]


def test_curves_mark_the_pareto_front_and_findings_name_it():
    rows = _rows(
        [
            {"planner": "paper", "params": {"min_cover": 30}, "cost": 20, "coverage_truth": 0.80},
            {"planner": "paper", "params": {"min_cover": 2}, "cost": 60, "coverage_truth": 0.90},
            {
                "planner": "ilp+ortools",
                "params": {"view_budget": 5},
                "cost": 15,
                "coverage_truth": 0.85,
            },
            {
                "planner": "ilp+ortools",
                "params": {"view_budget": None},
                "cost": 70,
                "coverage_truth": 0.97,
            },
        ]
    )
    table = sweep_threshold.curves(rows).set_index("setting")
    assert table["pareto"].to_dict() == {"M=2": True, "M=30": False, "B=5": True, "B=all": True}
    assert table.loc["B=all", "value"] == np.inf
    assert table.loc["M=2", "survey_coverage_truth"] == pytest.approx(0.6)
    text = "\n".join(sweep_threshold.findings(sweep_threshold.curves(rows)))
    assert "tank: Pareto front (cost up, truth coverage up): ilp+ortools B=5, paper M=2, " in text


# -- sweep_turn_weight ------------------------------------------------------------------------


def test_sweep_turn_weight_config_crosses_planners_with_every_weight():
    cfg = sweep_turn_weight.config()
    cfg.validate()
    runs = cfg.runs()
    assert len(runs) == 3 * len(sweep_turn_weight.SEEDS) * 7 * 2
    assert len(sweep_turn_weight.config(seeds=[0, 1]).runs()) == 3 * 2 * 7 * 2
    weights = sorted({r.mission.turn_weight_m_per_rad for r in runs})
    assert weights == sorted(sweep_turn_weight.TURN_WEIGHTS)
    assert sweep_turn_weight.W_DEFAULT == pytest.approx(0.10 / np.deg2rad(5.0))
    assert sweep_turn_weight.W_DEFAULT == TRI_TON.speed_mps / TRI_TON.yaw_rate_rps
    assert len(sweep_turn_weight.config(quick=True).runs()) == 6


def test_tradeoff_reads_w_and_findings_find_the_least_duration():
    records = []
    for w, length, turn, duration in [
        (0.0, 40, 9.0, 700),
        (1.146, 44, 6.0, 640),
        (8.0, 60, 3.0, 720),
    ]:
        mission = {"turn_weight_m_per_rad": w}
        common = {"mission_params": mission, "length_m": length, "turn_rad": turn}
        records.append({"planner": "paper", "duration_s": duration, **common})
    records.append({"planner": "paper", "mission_params": {}, "duration_s": 650})  # None: default
    rows = _rows(records[:3])
    table = sweep_turn_weight.tradeoff(rows)
    assert list(table["W"]) == [0.0, 1.146, 8.0]
    assert table["turn_deg_mean"].iloc[0] == pytest.approx(np.rad2deg(9.0))
    (line,) = sweep_turn_weight.findings(table)
    assert "length 40.0 -> 60.0 m" in line
    assert "the shortest duration (640 s) is at W = 1.15" in line
    assert sweep_turn_weight.turn_weight(_rows(records[3:]))[0] == sweep_turn_weight.W_DEFAULT


@pytest.mark.parametrize(
    "name", ["compare", "sweep_threshold", "sweep_turn_weight", "error_sources", "ceiling"]
)
def test_the_committed_results_hold_every_run_of_their_experiment_as_the_code_names_it(name):
    """A change to what a run id hashes (a new field of MissionConfig, say) would leave the
    committed tables beside runs that the code no longer asks for: a rerun would redo them."""
    import importlib

    module = importlib.import_module(f"experiments.{name}")
    config = module.config(False)
    ids = {spec.run_id for spec in config.runs()}
    from experiments import store

    committed = Path(__file__).resolve().parents[1] / "results" / name
    have = set(store.load_runs(committed, warn=False)["run_id"])
    assert ids <= have, f"{len(ids - have)} of {len(ids)} runs of {name} are not in {committed}"


def test_bench_plans_names_the_cpu_digests_were_recorded_on_when_they_differ(
    monkeypatch, tmp_path, capsys
):
    from experiments import bench_plans

    recorded = tmp_path / "digests.json"
    recorded.write_text(json.dumps({"tank": {"paper": "aa"}, "cpu": "Other CPU (avx512f)"}))
    monkeypatch.setattr(bench_plans, "DIGESTS", recorded)
    monkeypatch.setattr(bench_plans, "digests", lambda names: {"tank": {"paper": "bb"}})
    assert bench_plans.main(["--planners", "paper"]) == 1
    out = capsys.readouterr().out
    assert "1 plans differ" in out and "tank/paper" in out
    assert "recorded on Other CPU (avx512f)" in out and "--against REV" in out
    monkeypatch.setattr(bench_plans, "digests", lambda names: {"tank": {"paper": "aa"}})
    assert bench_plans.main(["--planners", "paper"]) == 0
    assert "every plan equals" in capsys.readouterr().out


def test_bench_plans_against_a_revision_compares_with_its_plans_on_this_machine(
    monkeypatch, capsys
):
    from experiments import bench_plans

    asked = []
    monkeypatch.setattr(
        bench_plans,
        "digests_at",
        lambda rev, names: asked.append((rev, names)) or {"tank": {"paper": "aa"}},
    )
    monkeypatch.setattr(bench_plans, "digests", lambda names: {"tank": {"paper": "bb"}})
    assert bench_plans.main(["--against", "HEAD~1", "--planners", "paper"]) == 1
    out = capsys.readouterr().out
    assert asked == [("HEAD~1", ["paper"])]
    assert "differ from HEAD~1: tank/paper" in out and "recorded on" not in out


def test_bench_plans_against_a_revision_git_does_not_know_names_it():
    from experiments import bench_plans

    with pytest.raises(ValueError, match="--against 'no-such-revision-x1'"):
        bench_plans.digests_at("no-such-revision-x1", ["paper"])


def test_bench_plans_refuses_to_write_and_compare_at_once(capsys):
    from experiments import bench_plans

    with pytest.raises(SystemExit):
        bench_plans.main(["--write", "--against", "HEAD"])
    assert "give one" in capsys.readouterr().err


# -- a mission's result over its rounds, and claims with intervals ------------------------------


def test_a_missions_result_is_its_last_coverage_and_what_all_its_rounds_spent():
    rows = pd.DataFrame(
        [
            {"run_id": "a", "phase": "initial", "coverage": 0.5, "cost": 0.0, "status": "ok"},
            {
                "run_id": "a",
                "phase": "reobservation_1",
                "coverage": 0.8,
                "cost": 40.0,
                "predicted_risk": 0.01,
                "min_clearance_truth_m": 0.4,
                "status": "ok",
            },
            {
                "run_id": "a",
                "phase": "reobservation_2",
                "coverage": 0.85,
                "cost": 10.0,
                "predicted_risk": 0.02,
                "min_clearance_truth_m": 0.6,
                "status": "ok",
            },
            {
                "run_id": "b",
                "phase": "",
                "coverage": float("nan"),
                "cost": float("nan"),
                "status": "failed",
            },
        ]
    )
    last = analysis.final_phase(rows).set_index("run_id")
    assert last.loc["a", "coverage"] == 0.85 and last.loc["a", "cost"] == 50.0
    assert last.loc["a", "min_clearance_truth_m"] == 0.4
    assert last.loc["a", "predicted_risk"] == pytest.approx(1 - 0.99 * 0.98)
    assert np.isnan(last.loc["b", "cost"])  # a failed run spent nothing it could report


def test_a_paired_interval_needs_two_seeds_and_is_reproducible():
    with pytest.raises(ValueError, match="a paired interval needs at least 2 seeds; got 1"):
        analysis.paired_bootstrap([0.5])
    with pytest.raises(ValueError, match="paired values must be finite"):
        analysis.paired_bootstrap([0.5, float("nan")])
    assert analysis.paired_bootstrap([0.7, 0.7, 0.7]) == pytest.approx((0.7, 0.7, 0.7))
    mean, lo, hi = analysis.paired_bootstrap([0.1, 0.3, 0.2, 0.6, 0.4])
    assert lo < mean < hi and mean == pytest.approx(0.32)
    assert analysis.paired_bootstrap([0.1, 0.3, 0.2, 0.6, 0.4]) == (mean, lo, hi)


def test_dominance_is_claimed_only_when_both_paired_intervals_exclude_no_improvement():
    records = []
    for seed in range(5):
        records.append(
            {
                "planner": "paper",
                "seed": seed,
                "cost": 100.0 + seed,
                "coverage_truth": 0.80 + 0.01 * seed,
            }
        )
        records.append(
            {
                "planner": "cheap",
                "seed": seed,
                "cost": 0.5 * (100.0 + seed),
                "coverage_truth": 0.81 + 0.01 * seed,
            }
        )
        # cheaper too, but on one survey it images less: the gain's interval holds 0
        records.append(
            {
                "planner": "mixed",
                "seed": seed,
                "cost": 0.5 * (100.0 + seed),
                "coverage_truth": 0.80 + 0.01 * seed + (0.02 if seed else -0.08),
            }
        )
    against = compare.against_baseline(_rows(records)).set_index("planner")
    assert against.loc["cheap", "cost / paper"] == pytest.approx(0.5)
    assert against.loc["cheap", "truth coverage - paper lo"] == pytest.approx(0.01)
    assert bool(against.loc["cheap", "dominates"])
    assert (
        against.loc["mixed", "truth coverage - paper lo"]
        < 0
        < against.loc["mixed", "truth coverage - paper"]
    )
    assert not bool(against.loc["mixed", "dominates"])
    assert (against["seeds"] == 5).all()
