"""The mission loop in every error profile (replan.mission): it runs, repeats for a seed, flies
for the duration its plan's cost reports, stops at a collision and judges the truth from the
true poses."""

from __future__ import annotations

from functools import cache

import numpy as np
import pandas as pd
import pytest

import planners
from replan.coverage import evaluate, ground_truth_coverage
from replan.errors import PROFILES
from replan.images import Image
from replan.mission import (
    WAYPOINT_HANDLING,
    MissionConfig,
    MissionResult,
    observe_initial,
    run_mission,
    survey_waypoints,
)
from replan.survey import fly_waypoints, leg_tracks
from replan.terrain import Terrain, from_heightmap, load
from replan.vehicle import TRI_TON

FLOOR_Z_M = -4.95
#: Wall-clock columns, the only ones that may differ between two runs of one seed.
CLOCK_COLUMNS = ["calc_time_s"]


@cache
def _tank() -> Terrain:
    return load("tank")


@cache
def _mission(profile: str, handling: str, seed: int = 0) -> MissionResult:
    config = MissionConfig.paper(
        profile=profile, waypoint_handling=handling, planner_time_limit_s=10.0
    )
    return run_mission(_tank(), planners.make("paper"), TRI_TON, config, seed=seed)


def _table(result: MissionResult) -> pd.DataFrame:
    return result.table().drop(columns=CLOCK_COLUMNS)


@pytest.mark.parametrize("handling", WAYPOINT_HANDLING)
@pytest.mark.parametrize("profile", sorted(PROFILES))
def test_every_profile_and_handling_runs(profile, handling):
    result = _mission(profile, handling)
    table = result.table()
    assert list(table["phase"]) == ["initial", "reobservation"]
    assert (table["profile"] == profile).all()
    for column in (
        "collided",
        "collides_on_belief",
        "believed_clearance_m",
        "duration_flown_s",
        "limit_violations",
    ):
        assert column in table.columns
    assert 0.0 < table["coverage_truth"].iloc[0] <= table["coverage_truth"].iloc[1] <= 1.0
    assert table["collided"].any() == result.collided
    assert (table["duration_flown_s"] > 0).all()


def test_same_seed_same_table():
    result = _mission("sea", "clip")
    config = MissionConfig.paper(profile="sea", waypoint_handling="clip", planner_time_limit_s=10.0)
    again = run_mission(_tank(), planners.make("paper"), TRI_TON, config, seed=0)
    pd.testing.assert_frame_equal(_table(again), _table(result))
    other = run_mission(_tank(), planners.make("paper"), TRI_TON, config, seed=1)
    assert not _table(other).equals(_table(result))


def test_ideal_flies_for_the_duration_its_cost_reports():
    result = _mission("ideal", "check")
    row = result.table().iloc[1]
    assert row["duration_s"] > 0
    assert row["duration_flown_s"] == pytest.approx(row["duration_s"], rel=0.01)
    survey = result.survey.flight
    assert result.table().iloc[0]["duration_flown_s"] == pytest.approx(survey.duration_s)


def test_truth_coverage_of_a_mission_uses_the_true_poses():
    result = _mission("sea", "check")
    judging = result.config.judging
    moved = [im for im in result.images if not np.array_equal(im.pose, im.true_pose)]
    assert len(moved) > len(result.images) // 2  # the sea's navigation drifts
    at_truth = [
        Image(im.camera, im.true_pose, im.time_s, im.ok, None, im.speed_mps, im.yaw_rate_rps)
        for im in result.images
    ]
    expected = evaluate(_tank().mesh, at_truth, TRI_TON, judging)
    assert result.rounds[-1].truth.ratio == pytest.approx(expected.ratio, abs=1e-12)


def test_truth_coverage_of_an_image_is_that_of_its_true_pose():
    tank = _tank()
    true_pose = np.array([4.0, 0.0, FLOOR_Z_M + 2.0, 0.0])
    logged = true_pose + [1.5, 1.0, 0.0, 0.4]
    camera = "downward"
    image = Image(camera, logged, 0.0, True, true_pose)
    truth = ground_truth_coverage(tank, [image], TRI_TON)
    at_true = evaluate(tank.mesh, [Image(camera, true_pose)], TRI_TON)
    at_logged = evaluate(tank.mesh, [Image(camera, logged)], TRI_TON)
    assert truth.ratio > 0
    assert truth.ratio == at_true.ratio
    np.testing.assert_array_equal(truth.covered, at_true.covered)
    assert not np.array_equal(truth.covered, at_logged.covered)


# -- collisions -----------------------------------------------------------------------------------
def test_a_flight_into_the_floor_collides_and_records_nothing_after():
    flat = from_heightmap(np.full((35, 61), FLOOR_Z_M), 0.2, (0.0, -3.4), name="flat")
    z = FLOOR_Z_M + 2.0
    wp = np.array([[3.0, 0.0, z, 0.0], [3.0, 0.0, FLOOR_Z_M - 0.5, 0.0], [6.0, 0.0, z, 0.0]])
    flight = fly_waypoints(flat, TRI_TON, wp, seed=0, check_limits=False)
    assert flight.collided
    # the hull's bottom is 0.375 m below the reference point: contact after 1.625 m at 0.1 m/s,
    # reported at the start of the control step (0.5 s) the contact happens in
    contact_s = (2.0 - 0.375) / TRI_TON.speed_mps
    assert contact_s - 0.5 <= flight.collision_time_s <= contact_s
    assert flight.min_clearance_m == 0.0
    assert flight.images, "the start's images are taken before the contact"
    assert max(im.time_s for im in flight.images) <= flight.collision_time_s
    assert flight.trajectory[-1, 0] == pytest.approx(flight.collision_time_s)
    assert flight.end_time_s < flight.waypoint_time_s[-1]
    safe = fly_waypoints(flat, TRI_TON, wp[[0, 2]], seed=0)
    assert not safe.collided and safe.min_clearance_m > 0


# -- configuration --------------------------------------------------------------------------------
def test_unknown_profile_lists_the_known_ones():
    with pytest.raises(KeyError, match=r"unknown error profile 'nope'; known: ideal, tank, sea"):
        MissionConfig(profile="nope")
    assert MissionConfig(profile="tank").profile is PROFILES["tank"]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"survey_pattern": "x"}, r"survey_pattern='x' must be one of 'paper', 'credited'"),
        ({"survey_overlap": 1.0}, r"survey_overlap=1.0 must be a number in \[0, 1\)"),
        ({"survey_overlap": -0.1}, r"survey_overlap=-0.1 must be a number in \[0, 1\)"),
    ],
)
def test_bad_survey_options(kwargs, message):
    with pytest.raises(ValueError, match=message):
        MissionConfig(**kwargs)


def test_credited_survey_has_more_tracks_than_the_papers():
    tank = _tank()

    def tracks(pattern: str) -> int:
        wp = survey_waypoints(tank, TRI_TON, MissionConfig(survey_pattern=pattern))
        return int(leg_tracks(wp).max()) + 1

    assert tracks("paper") == 3
    assert tracks("credited") > tracks("paper")


def test_judging_adds_the_profiles_imaging_physics():
    assert MissionConfig(profile="ideal").judging.imaging is None
    assert MissionConfig(profile="tank").judging.imaging is PROFILES["tank"].imaging


def test_a_site_past_max_cells_is_thinned_as_its_survey_logs(monkeypatch):
    import replan.reconstruct as reconstruct

    site, config = _tank(), MissionConfig.paper(profile="tank")
    whole = observe_initial(site, TRI_TON, config, seed=2)
    assert whole.survey.thin_voxel_m == 0.0  # the tank: 33 k cells, every return logged
    monkeypatch.setattr(reconstruct, "MAX_CELLS", 10_000)
    online = observe_initial(site, TRI_TON, config, seed=2)
    k = np.sqrt(12.0 * 6.8 / 0.05**2 / 10_000)
    assert online.survey.thin_voxel_m == pytest.approx(0.02 * k)
    assert online.survey.n_points < whole.survey.n_points / 5
    # as good a mesh as thinning the whole log on site gives (the grids' anchors differ: the
    # mean error moves 2.1-3.1 cm with the anchor alone, the 95th percentiles a few mm), from
    # a fan cast k times more sparsely (fewer noisy returns: 9.1 k faces instead of 10.6 k)
    assert online.survey.n_rays < whole.survey.n_rays / 1.5
    batch = reconstruct.reconstruct_mesh(whole.survey.points)
    err_online = reconstruct.reconstruction_error(online.mesh, site)
    err_batch = reconstruct.reconstruction_error(batch, site)
    assert online.mesh.n_faces == pytest.approx(batch.n_faces, rel=0.2)
    assert err_online.terrain_to_mesh_p95_m < 1.15 * err_batch.terrain_to_mesh_p95_m
    assert err_online.p95_m < 1.25 * err_batch.p95_m


# -- the defaults: the mission flown at sea, and the paper's ------------------------------------


def test_the_default_mission_is_the_one_flown_at_sea_and_paper_is_the_papers():
    from replan.navigation import NavigationParams

    sea = MissionConfig()
    assert (sea.profile.name, sea.survey_pattern, sea.risk, sea.rounds) == (
        "sea",
        "credited",
        0.01,
        2,
    )
    assert sea.navigation == NavigationParams.aided(register_survey=True)
    assert sea.robust_views and sea.min_round_gain == 0.002
    assert sea.clearance_m is None  # set each round from the risk budget
    paper = MissionConfig.paper()
    assert paper == MissionConfig(
        profile="ideal",
        survey_pattern="paper",
        risk=None,
        navigation=NavigationParams(),
        robust_views=False,
        rounds=1,
        min_round_gain=0.0,
    )
    assert paper.clearance_m == PROFILES["ideal"].clearance_m
    assert MissionConfig.paper(profile="sea").clearance_m == PROFILES["sea"].clearance_m
    assert MissionConfig.paper(rounds=3).rounds == 3  # changes win over the paper's


@pytest.mark.parametrize(
    "argv, expected",
    [
        ([], {}),
        (["--risk", "none"], {"risk": None}),
        (["--risk", "0.05", "--rounds", "3"], {"risk": 0.05, "rounds": 3}),
        (["--navigation", "dead-reckoning", "--no-robust-views"], {"robust_views": False}),
        (["--navigation", "aided", "--survey", "paper"], {"survey_pattern": "paper"}),
    ],
)
def test_replan_mission_flies_the_default_mission_but_for_the_options_given(
    argv, expected, monkeypatch
):
    import replan.mission as mission
    from experiments import cli
    from replan.navigation import NavigationParams

    flown = {}

    def fake_run_mission(terrain, planner, vehicle, config, seed):
        flown["config"] = config
        raise SystemExit(0)

    monkeypatch.setattr(mission, "run_mission", fake_run_mission)
    with pytest.raises(SystemExit):
        cli.main(["mission", "--terrain", "tank", *argv])
    navigation = {
        "dead-reckoning": NavigationParams(),
        "aided": NavigationParams.aided(),
    }.get(argv[argv.index("--navigation") + 1] if "--navigation" in argv else None)
    want = MissionConfig(**expected, **({} if navigation is None else {"navigation": navigation}))
    assert flown["config"] == want
    if "risk" in expected and expected["risk"] is None:
        assert flown["config"].clearance_m == PROFILES["sea"].clearance_m


def test_replan_mission_help_states_the_default_missions_values(capsys):
    from experiments import cli

    with pytest.raises(SystemExit):
        cli.main(["mission", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    sea = MissionConfig()
    assert f"(default {sea.rounds}, MissionConfig's)" in text
    assert f"(default {sea.risk})" in text
    assert f"(default {sea.min_round_gain})" in text
    assert f"(default {sea.survey_pattern})" in text
