"""The lawn-mower path, the flight model and the simulated survey (replan.survey)."""

from __future__ import annotations

import numpy as np
import pytest

from replan.errors import IDEAL, ErrorProfile
from replan.survey import (
    RangingParams,
    fly_waypoints,
    lawnmower,
    leg_tracks,
    simulate_survey,
)
from replan.terrain import from_heightmap, load
from replan.vehicle import TRI_TON

FLOOR_Z_M = -4.95


def flat_terrain(x_m: float = 12.0, y_m: float = 6.8, spacing_m: float = 0.2):
    nx, ny = int(round(x_m / spacing_m)) + 1, int(round(y_m / spacing_m)) + 1
    return from_heightmap(np.full((ny, nx), FLOOR_Z_M), spacing_m, (0.0, -y_m / 2.0), name="flat")


@pytest.fixture(scope="module")
def tank():
    return load("tank")


@pytest.fixture(scope="module")
def tank_log(tank):
    return simulate_survey(tank, TRI_TON, lawnmower(tank), seed=0)


@pytest.fixture(scope="module")
def flat():
    return flat_terrain()


# -- lawnmower ------------------------------------------------------------------------------------
def test_tank_lawnmower_has_three_tracks_along_x_within_limits(tank):
    wp = lawnmower(tank)
    assert tank.limits(TRI_TON).violations(wp, tank.altitude(wp[:, :3])) == []
    track_y = np.unique(np.round(wp[:, 1], 6))
    assert len(track_y) == 3
    np.testing.assert_allclose(np.diff(track_y), 2.1013, atol=1e-3)  # 6.8 m less a 2.6 m footprint
    assert set(np.round(np.abs(wp[:, 3]), 6)) <= {0.0, round(np.pi, 6)}
    # altitude control: never below the survey altitude, never above the limit
    alt = tank.altitude(wp[:, :3])
    assert alt.min() >= 2.0 - 1e-6
    assert alt.max() <= TRI_TON.altitude_max_m
    assert leg_tracks(wp).max() == 2


def test_lawnmower_rises_over_the_targets_on_the_middle_track(tank):
    wp = lawnmower(tank)
    middle = wp[np.abs(wp[:, 1]) < 1e-6]
    # target 1's top is 1.00 m above the floor: 2 m above it is z = -1.95
    assert middle[:, 2].max() == pytest.approx(FLOOR_Z_M + 1.0 + 2.0, abs=1e-6)
    assert middle[:, 2].min() == pytest.approx(FLOOR_Z_M + 2.0, abs=1e-6)


def test_flat_tracks_keep_only_their_ends(flat):
    wp = lawnmower(flat)
    assert len(wp) == 2 * 3
    np.testing.assert_allclose(wp[:, 2], FLOOR_Z_M + 2.0)


def test_heading_y_and_fixed_counts(flat):
    wp = lawnmower(flat, heading="y")
    assert set(np.round(wp[:, 3], 6)) == {round(np.pi / 2, 6), round(-np.pi / 2, 6)}
    assert len(np.unique(np.round(wp[:, 0], 6))) >= 5  # 12 m across at ~2.1 m spacing
    wp5 = lawnmower(flat, n_tracks=5)
    assert len(np.unique(np.round(wp5[:, 1], 6))) == 5
    wp_s = lawnmower(flat, track_spacing_m=1.0)
    ys = np.unique(np.round(wp_s[:, 1], 6))
    assert np.diff(ys).max() <= 1.0 + 1e-9
    assert len(ys) == 6  # 4.2 m between the outer tracks at <= 1 m


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"altitude_m": 5.0}, r"altitude_m=5.0 must lie in the vehicle's altitude window"),
        ({"overlap": 1.0}, r"overlap=1.0 must be in \[0, 1\)"),
        ({"heading": "z"}, r"heading='z' must be 'x' or 'y'"),
        ({"n_tracks": 0}, r"n_tracks=0 must be a positive integer"),
        ({"track_spacing_m": -1.0}, r"track_spacing_m=-1.0 must be positive"),
    ],
)
def test_lawnmower_bad_parameters(flat, kwargs, message):
    with pytest.raises(ValueError, match=message):
        lawnmower(flat, **kwargs)


# -- flight ---------------------------------------------------------------------------------------
def test_flight_times_follow_speed_and_yaw_rate(flat):
    z = FLOOR_Z_M + 2.0
    wp = np.array([[1.0, 0.0, z, 0.0], [2.0, 0.0, z, 0.0], [2.0, 1.0, z, np.pi]])
    flight = fly_waypoints(flat, TRI_TON, wp, seed=0, periodic_images=False)
    # hovering: 1 m at 0.1 m/s holding yaw 0; 1 m sideways (no turn to face the leg), then the
    # pivot of 180 deg at 5 deg/s at the last way point
    np.testing.assert_allclose(flight.waypoint_time_s, [0.0, 10.0, 10.0 + 10 + 36])
    assert len(flight.images) == 3 * len(TRI_TON.cameras)
    np.testing.assert_allclose(flight.images[-1].pose, wp[-1])
    np.testing.assert_allclose(flight.images[-1].true_pose, wp[-1])
    t = flight.trajectory[:, 0]
    assert t[-1] == pytest.approx(flight.end_time_s)
    assert np.diff(t).max() <= 0.5 + 1e-9  # the default control rate, 2 Hz
    np.testing.assert_allclose(flight.poses_at(np.array([5.0]))[0], [1.5, 0.0, z, 0.0])
    # sway along the second leg at the first heading, then half the pivot after 18 s
    np.testing.assert_allclose(flight.poses_at(np.array([15.0]))[0], [2.0, 0.5, z, 0.0])
    np.testing.assert_allclose(flight.poses_at(np.array([38.0]))[0], [2.0, 1.0, z, np.pi / 2])
    assert flight.collision_time_s is None and flight.min_clearance_m > 0
    np.testing.assert_allclose(flight.end_pose, wp[-1])


def test_fly_waypoints_reach_error_and_mask(flat):
    z = FLOOR_Z_M + 2.0
    wp = np.array([[1.0, 0.0, z, 0.0], [3.0, 0.0, z, 0.0], [3.0, 1.0, z, 1.0]])
    reach = IDEAL.replace(reach_radius_m=0.1, reach_yaw_deg=2.0)
    mask = np.array([0, 0, 1], bool)
    for seed in range(3):
        flight = fly_waypoints(flat, TRI_TON, wp, seed=seed, profile=reach, image_at_waypoints=mask)
        # the acceptance radius applies at imaging stops only
        np.testing.assert_array_equal(flight.reached[:2], wp[:2])
        off = flight.reached[2] - wp[2]
        assert 0 < np.hypot(off[0], off[1]) <= 0.1
        assert 0 < abs(off[3]) <= np.deg2rad(2.0)
        assert off[2] == 0.0
        # navigation and control are perfect: the truth is the estimate
        np.testing.assert_allclose(flight.flown_waypoints, flight.reached, atol=1e-12)
        assert not np.allclose(flight.flown_waypoints, wp)
        stop_images = [im for im in flight.images if im.time_s == flight.waypoint_time_s[-1]]
        assert len(stop_images) == len(TRI_TON.cameras)
        np.testing.assert_allclose(stop_images[0].pose, flight.flown_waypoints[-1])
    same = fly_waypoints(flat, TRI_TON, wp, seed=2, profile=reach, image_at_waypoints=mask)
    np.testing.assert_array_equal(same.reached, flight.reached)
    with pytest.raises(ValueError, match=r"image_at_waypoints must be a bool or an \(3,\) bool"):
        fly_waypoints(flat, TRI_TON, wp, image_at_waypoints=np.ones(2, bool))


def test_waypoint_outside_limits_names_it(flat):
    z = FLOOR_Z_M + 2.0
    wp = np.array([[1.0, 0.0, z, 0.0], [13.0, 0.0, z, 0.0], [2.0, 0.0, FLOOR_Z_M + 0.5, 0.0]])
    with pytest.raises(ValueError, match=r"way point 1: x=13.000 > x_max_m=12.0") as info:
        simulate_survey(flat, TRI_TON, wp)
    assert "way point 2: altitude=0.500 < altitude_min_m=1.0" in str(info.value)
    with pytest.raises(ValueError, match=r"way point 1: x=13.000 > x_max_m=12.0"):
        fly_waypoints(flat, TRI_TON, wp)


def test_bad_profile_and_ranging_parameters():
    with pytest.raises(ValueError, match=r"outlier_fraction=1.5 must be in \[0, 1\)"):
        ErrorProfile("t", outlier_fraction=1.5)
    with pytest.raises(ValueError, match=r"range_sigma_m=-0.1 must be finite and >= 0"):
        ErrorProfile("t", range_sigma_m=-0.1)
    with pytest.raises(ValueError, match=r"image_failure_prob=2 must be a probability"):
        ErrorProfile("t", image_failure_prob=2)
    with pytest.raises(ValueError, match=r"rays_per_laser=1 must be an integer >= 2"):
        RangingParams(rays_per_laser=1)
    with pytest.raises(KeyError, match=r"unknown error profile 'nope'; known: ideal, tank, sea"):
        simulate_survey(flat_terrain(), TRI_TON, lawnmower(flat_terrain()), profile="nope")


# -- survey ---------------------------------------------------------------------------------------
def test_flat_survey_noise_statistics(flat):
    wp = lawnmower(flat)
    log = simulate_survey(flat, TRI_TON, wp, seed=1, ranging=RangingParams(rays_per_laser=200))
    assert np.isfinite(log.points).all()
    surface = ~log.point_is_outlier
    residual = log.points[surface, 2] - FLOOR_Z_M
    # range noise 5 mm along rays 25-90 deg below horizontal: 2-5 mm in z
    assert 0.002 < residual.std() < 0.005
    assert abs(residual.mean()) < 2e-4
    # 1 % outliers: binomial bounds at many sigma
    n = log.n_points
    assert abs(log.point_is_outlier.sum() - 0.01 * n) < 6 * np.sqrt(0.01 * n)
    assert (log.points[log.point_is_outlier, 2] > FLOOR_Z_M + 0.02).mean() > 0.9
    # images every 10 s plus the six stops, each by both cameras
    n_times = int(log.trajectory[-1, 0] // 10.0) + 1 + len(wp)
    assert len(log.images) == n_times * len(TRI_TON.cameras)


def test_rays_that_miss_give_no_point():
    small = from_heightmap(np.full((11, 11), FLOOR_Z_M), 0.2, (5.0, -1.0))  # 2 m x 2 m patch
    z = FLOOR_Z_M + 2.0
    wp = np.array([[5.5, 0.0, z, 0.0], [6.5, 0.0, z, 0.0]])
    log = simulate_survey(small, TRI_TON, wp, ranging=RangingParams(rays_per_laser=100))
    assert 0 < log.n_points < log.n_rays
    assert np.isfinite(log.points).all()
    inside = ~log.point_is_outlier
    assert (log.points[inside, 0] >= 5.0 - 1e-6).all() and (log.points[inside, 0] <= 7.0).all()


def test_same_seed_same_log(flat):
    wp = lawnmower(flat)
    ranging = RangingParams(rays_per_laser=100)
    a = simulate_survey(flat, TRI_TON, wp, seed=7, ranging=ranging)
    b = simulate_survey(flat, TRI_TON, wp, seed=7, ranging=ranging)
    c = simulate_survey(flat, TRI_TON, wp, seed=8, ranging=ranging)
    np.testing.assert_array_equal(a.points, b.points)
    assert [im.ok for im in a.images] == [im.ok for im in b.images]
    np.testing.assert_array_equal(a.trajectory, b.trajectory)
    assert a.points.shape != c.points.shape or not np.array_equal(a.points, c.points)


def test_image_failure_probability(flat):
    wp = lawnmower(flat)
    ranging = RangingParams(rays_per_laser=10)
    never = simulate_survey(
        flat, TRI_TON, wp, profile=IDEAL.replace(image_failure_prob=0.0), ranging=ranging
    )
    always = simulate_survey(
        flat, TRI_TON, wp, profile=IDEAL.replace(image_failure_prob=1.0), ranging=ranging
    )
    assert all(im.ok for im in never.images)
    assert not any(im.ok for im in always.images)


def test_drift_moves_the_true_path_more_as_time_goes_on(flat):
    wp = lawnmower(flat)
    ranging = RangingParams(rays_per_laser=50)
    exact = IDEAL.replace(outlier_fraction=0.0, range_sigma_m=0.0)
    drifted = simulate_survey(
        flat,
        TRI_TON,
        wp,
        seed=2,
        profile=exact.replace(nav_walk_m_per_sqrt_m=0.01),
        ranging=ranging,
    )
    assert drifted.profile.endswith("+nav_walk_m_per_sqrt_m=0.01")
    flight = drifted.flight
    t = flight.trajectory[:, 0]
    np.testing.assert_array_equal(t, flight.estimate[:, 0])
    error = np.linalg.norm(flight.trajectory[:, 1:3] - flight.estimate[:, 1:3], axis=1)
    assert error[t < 20].mean() < error[t > 300].mean()
    # the estimate follows the command; only x-y drifts, so the floor stays where it is
    np.testing.assert_allclose(flight.trajectory[:, 3], flight.estimate[:, 3])  # z
    np.testing.assert_allclose(flight.trajectory[:, 4], flight.estimate[:, 4])  # yaw
    np.testing.assert_allclose(drifted.points[:, 2], FLOOR_Z_M, atol=1e-9)
    shift = [np.linalg.norm(im.pose[:2] - im.true_pose[:2]) for im in drifted.images]
    assert max(shift) > 0
    np.testing.assert_allclose(
        [im.pose[2] - im.true_pose[2] for im in drifted.images], 0.0, atol=1e-12
    )


def test_tank_survey_logs_three_tracks_two_lasers_and_dense_points(tank_log):
    assert tank_log.n_tracks == 3
    assert set(np.unique(tank_log.point_track)) == {0, 1, 2}
    assert set(np.unique(tank_log.point_laser)) == {0, 1}
    assert tank_log.points.dtype == np.float64 and tank_log.points.shape[1] == 3
    assert tank_log.n_points > 300_000
    assert tank_log.trajectory.shape[1] == 5
    assert {im.camera for im in tank_log.images} == {"forward", "downward"}


def test_casting_the_survey_in_chunks_changes_nothing(flat, monkeypatch):
    """Field sites cast their rays a few samples at a time; every point, track, laser, time and
    outlier flag is the one a single cast gives, in the `sea` profile (noise and outliers)."""
    import replan.mesh as mesh_module
    import replan.survey as survey_module

    wp = lawnmower(flat)
    whole = simulate_survey(flat, TRI_TON, wp, seed=3, profile="sea")
    monkeypatch.setattr(survey_module, "SURVEY_RAY_CHUNK", 2 * 800 * 7 + 5)  # 7 samples
    monkeypatch.setattr(mesh_module, "RAY_CHUNK", 1000)
    chunked = simulate_survey(flat, TRI_TON, wp, seed=3, profile="sea")
    assert whole.n_rays == chunked.n_rays and whole.point_is_outlier.any()
    for name in ("points", "point_track", "point_laser", "point_time_s", "point_is_outlier"):
        np.testing.assert_array_equal(getattr(whole, name), getattr(chunked, name), err_msg=name)


def test_a_survey_thinned_as_it_logs_holds_the_thinned_returns(flat, monkeypatch):
    import replan.survey as survey_module
    from replan.reconstruct import OnlineThin

    wp = lawnmower(flat)
    raw = simulate_survey(flat, TRI_TON, wp, seed=3, profile="sea")
    monkeypatch.setattr(survey_module, "SURVEY_RAY_CHUNK", 2 * 800 * 7 + 5)  # 7 samples a piece
    thin = simulate_survey(flat, TRI_TON, wp, seed=3, profile="sea", thin_voxel_m=0.1)
    whole = OnlineThin(0.1)
    whole.add(raw.points, np.arange(raw.n_points), raw.point_is_outlier)
    centroid, count, flagged, first = whole.result()
    assert thin.thin_voxel_m == 0.1 and raw.thin_voxel_m == 0.0
    assert thin.n_rays == raw.n_rays and raw.n_points > 5 * thin.n_points
    np.testing.assert_allclose(thin.points, centroid, rtol=0, atol=1e-9)
    # each voxel's fields are its first return's, its outlier flag the majority's
    np.testing.assert_array_equal(thin.point_track, raw.point_track[first])
    np.testing.assert_array_equal(thin.point_laser, raw.point_laser[first])
    np.testing.assert_array_equal(thin.point_time_s, raw.point_time_s[first])
    np.testing.assert_array_equal(thin.point_is_outlier, 2 * flagged > count)
    assert thin.point_is_outlier.any()


def test_a_drifted_survey_holds_its_height_over_the_seabed_it_is_truly_over(monkeypatch):
    import replan.survey as survey_module

    # a 30 % slope across the tracks, and a navigation walk of metres: the vehicle truly
    # drifts across the slope as it flies, over ground up to some 0.7 m higher or lower
    x, y = np.meshgrid(np.arange(0, 24.01, 0.2), np.arange(-4, 4.01, 0.2))
    slope = from_heightmap(-12.0 + 0.3 * y, 0.2, (0.0, -4.0), name="slope")
    wp = lawnmower(slope, heading="x")
    profile = IDEAL.replace(nav_walk_m_per_sqrt_m=0.2, outlier_fraction=0.0, range_sigma_m=0.0)
    ranging = RangingParams(rays_per_laser=20)

    held = simulate_survey(slope, TRI_TON, wp, seed=1, profile=profile, ranging=ranging)
    monkeypatch.setattr(survey_module.AltitudeHold, "over", classmethod(lambda *a, **k: None))
    open_loop = simulate_survey(slope, TRI_TON, wp, seed=1, profile=profile, ranging=ranging)
    # the height the plan asks for, over the ground beneath the belief (the depth held: the
    # open loop's estimate is the command)...
    command = open_loop.flight.estimate[:, 1:4]
    planned = command[:, 2] - slope.surface_z(command[:, :2])

    def height_error(log):  # ...and the true height's error
        true = log.flight.trajectory[:, 1:4]
        return true[:, 2] - slope.surface_z(true[:, :2]) - planned

    np.testing.assert_allclose(held.flight.estimate[:, 1:3], command[:, :2])  # the same x-y
    drift = np.linalg.norm(held.flight.trajectory[:, 1:3] - command[:, :2], axis=1)
    assert drift.max() > 2.0
    # (off the terrain's edge there is no ground, and nothing to hold: NaN)
    assert np.nanmax(np.abs(height_error(open_loop))) > 0.5  # depth held: height drifts with it
    # height held: exactly over the slope, to a few cm where the seabed ends within the
    # terrain-following radius
    held_error = np.abs(height_error(held))
    assert np.nanpercentile(held_error, 90) < 1e-9 and np.nanmax(held_error) < 0.05
    # the depth sensor sees the depth the controller moved to: estimate and truth agree in z
    np.testing.assert_allclose(held.flight.trajectory[:, 3], held.flight.estimate[:, 3])


def test_logged_points_are_the_rotation_by_the_heading_error_bit_for_bit():
    from replan.geometry import yaw_rotation
    from replan.survey import _log_points

    rng = np.random.default_rng(8)
    points = rng.normal(size=(5_000, 3)) * 5
    true = np.column_stack([rng.normal(size=(500, 3)), rng.uniform(-3, 3, 500)])
    logged = true + np.column_stack([rng.normal(size=(500, 3)) * 0.1, rng.normal(size=500)])
    sample = rng.integers(0, 500, 5_000)  # the pose each point was measured from
    rot = yaw_rotation(logged[sample, 3] - true[sample, 3])
    by_matrices = logged[sample, :3] + np.einsum("nij,nj->ni", rot, points - true[sample, :3])
    np.testing.assert_array_equal(_log_points(points, sample, true, logged), by_matrices)


def test_a_coarser_fan_casts_k_times_fewer_rays():
    assert RangingParams().coarser(4).rays_per_laser == 200
    assert RangingParams(rays_per_laser=3).coarser(10).rays_per_laser == 2
    assert RangingParams().coarser(1) == RangingParams()
    with pytest.raises(ValueError, match="k=0.5 must be >= 1"):
        RangingParams().coarser(0.5)
