"""Error profiles, the navigation estimate's drift and the control error (replan.errors)."""

from __future__ import annotations

import numpy as np
import pytest

from replan.errors import IDEAL, PROFILES, ErrorProfile, NavState, control_error, profile


# -- profiles -------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(PROFILES))
def test_named_profiles_validate(name):
    prof = PROFILES[name]
    assert prof.name == name
    assert profile(name) is prof
    assert profile(prof) is prof
    again = ErrorProfile(**{f: getattr(prof, f) for f in prof.__dataclass_fields__})
    assert again == prof


def test_ideal_navigates_perfectly_and_the_others_do_not():
    assert PROFILES["ideal"].navigates_perfectly
    assert not PROFILES["tank"].navigates_perfectly
    assert not PROFILES["sea"].navigates_perfectly
    assert PROFILES["sea"].horizontal_control_sigma_m == pytest.approx(np.hypot(0.05, 0.2))


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"range_sigma_m": -0.1}, r"range_sigma_m=-0.1 must be finite and >= 0"),
        ({"reach_radius_m": -1.0}, r"reach_radius_m=-1.0 must be finite and >= 0"),
        ({"depth_sigma_m": float("nan")}, r"depth_sigma_m=nan must be finite and >= 0"),
        ({"tracking_sigma_m": True}, r"tracking_sigma_m=True must be a number"),
        ({"current_mps": "fast"}, r"current_mps='fast' must be a number"),
        ({"outlier_fraction": 1.0}, r"outlier_fraction=1.0 must be in \[0, 1\)"),
        ({"image_failure_prob": 1.5}, r"image_failure_prob=1.5 must be a probability in \[0, 1\]"),
        ({"control_time_constant_s": 0.0}, r"control_time_constant_s must be positive"),
        ({"imaging": "clear"}, r"imaging must be an Imaging or None; got 'clear'"),
        ({"name": ""}, r"needs a non-empty name; got ''"),
        (
            {"reach_radius_m": 1e6},
            r"reach_radius_m=1000000.0 is more than 10, beyond what a vehicle or site reaches",
        ),
        ({"current_mps": 7.0}, r"current_mps=7.0 is more than 5, beyond what"),
    ],
)
def test_bad_profile_values_are_named(changes, message):
    fields = {"name": "bad"} | changes
    with pytest.raises(ValueError, match=message):
        ErrorProfile(**fields)


def test_edges_of_the_ranges_are_accepted():
    ErrorProfile("edge", outlier_fraction=0.0, image_failure_prob=1.0, reach_radius_m=0)


def test_unknown_profile_name_lists_the_known_ones():
    with pytest.raises(KeyError, match=r"unknown error profile 'nope'; known: ideal, tank, sea"):
        profile("nope")


def test_replace_names_the_change_and_rejects_unknown_fields():
    changed = IDEAL.replace(reach_radius_m=0.2, current_mps=0.1)
    assert changed.name == "ideal+reach_radius_m=0.2+current_mps=0.1"
    assert changed.reach_radius_m == 0.2 and changed.current_mps == 0.1
    assert changed.range_sigma_m == IDEAL.range_sigma_m
    assert IDEAL.reach_radius_m == 0.0  # the original is untouched
    assert IDEAL.replace(name="mine", depth_sigma_m=0.1).name == "mine"
    with pytest.raises(KeyError, match=r"error profiles have no field 'reach_m'; known: name,"):
        IDEAL.replace(reach_m=0.1)
    with pytest.raises(ValueError, match=r"depth_sigma_m=-1 must be finite and >= 0"):
        IDEAL.replace(depth_sigma_m=-1)


# -- navigation -----------------------------------------------------------------------------------
def _straight_run(length_m: float = 10.0, n: int = 101) -> tuple[np.ndarray, np.ndarray]:
    """Times and true positions of a run along x at 0.1 m/s from the origin."""
    x = np.linspace(0.0, length_m, n)
    return x / 0.1, np.column_stack([x, np.zeros(n)])


def test_zero_magnitudes_give_zero_error():
    prof = ErrorProfile("zero")
    rng = np.random.default_rng(0)
    nav = NavState.start(prof, rng, 0.0, np.zeros(4))
    t, xy = _straight_run()
    error, end = nav.advance(prof, rng, t, xy)
    assert error.shape == (len(t), 4)
    np.testing.assert_array_equal(error, 0.0)
    assert end.time_s == t[-1] and end.position_xy == (10.0, 0.0)
    assert end.error == (0.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("scale", [0.002, -0.01])
def test_scale_error_gives_along_track_error_of_distance_times_scale(scale):
    prof = ErrorProfile("scale", nav_scale_error=0.01)
    nav = NavState(0.0, (0.0, 0.0), (0.0, 0.0, 0.0, 0.0), scale=scale, heading_bias_rad=0.0)
    t, xy = _straight_run()
    error, end = nav.advance(prof, np.random.default_rng(0), t, xy)
    np.testing.assert_allclose(error[:, 0], xy[:, 0] * scale, rtol=0, atol=1e-15)
    assert error[-1, 0] == pytest.approx(10.0 * scale, rel=1e-12)
    np.testing.assert_array_equal(error[:, 1:], 0.0)
    # continuing from the end state adds to what has built up
    t2, xy2 = t[-1] + t[1:], xy[1:] + [10.0, 0.0]
    more, _ = end.advance(prof, np.random.default_rng(0), t2, xy2)
    assert more[-1, 0] == pytest.approx(20.0 * scale, rel=1e-12)


def test_navigation_is_deterministic_for_a_seed():
    prof = PROFILES["sea"]
    t, xy = _straight_run()

    def run(seed: int) -> np.ndarray:
        rng = np.random.default_rng(seed)
        nav = NavState.start(prof, rng, 0.0, np.zeros(4))
        return nav.advance(prof, rng, t, xy)[0]

    np.testing.assert_array_equal(run(5), run(5))
    assert not np.array_equal(run(5), run(6))


def test_navigation_times_must_not_go_back():
    nav = NavState(5.0, (0.0, 0.0), (0.0, 0.0, 0.0, 0.0), 0.0, 0.0)
    with pytest.raises(ValueError, match=r"navigation times must increase from the state's time"):
        nav.advance(IDEAL, np.random.default_rng(0), np.array([1.0]), np.zeros((1, 2)))


# -- control --------------------------------------------------------------------------------------
def test_control_error_has_the_requested_standard_deviation():
    prof = ErrorProfile(
        "control",
        tracking_sigma_m=0.05,
        altitude_keeping_sigma_m=0.15,
        control_time_constant_s=5.0,
    )
    t = np.arange(0.0, 40_000.0, 0.5)  # 8000 correlation times
    error = control_error(prof, np.random.default_rng(1), t)
    assert error.shape == (len(t), 3)
    np.testing.assert_allclose(error.std(axis=0), [0.05, 0.05, 0.15], rtol=0.1)
    assert (np.abs(error.mean(axis=0)) < 0.1 * np.array([0.05, 0.05, 0.15])).all()
    # correlated over the time constant: lag-one (0.5 s) correlation exp(-0.1)
    lag = np.corrcoef(error[:-1, 2], error[1:, 2])[0, 1]
    assert lag == pytest.approx(np.exp(-0.5 / 5.0), abs=0.02)


def test_control_error_is_zero_without_magnitudes():
    error = control_error(IDEAL, np.random.default_rng(0), np.arange(10.0))
    np.testing.assert_array_equal(error, np.zeros((10, 3)))


def test_a_mission_keeps_its_profiles_clearance_unless_it_names_one():
    from replan.mission import MissionConfig

    assert MissionConfig.paper(profile="sea").clearance_m == PROFILES["sea"].clearance_m == 0.9
    assert MissionConfig.paper().clearance_m == 0.3
    assert MissionConfig(clearance_m=0.5).clearance_m == 0.5
    # a new profile brings its clearance, unless one was set
    assert MissionConfig.paper().replace(profile="sea").clearance_m == 0.9
    assert MissionConfig.paper(clearance_m=0.5).replace(profile="sea").clearance_m == 0.5
    assert MissionConfig.paper(profile="sea").replace(profile="ideal").clearance_m == 0.3
    with pytest.raises(ValueError, match="clearance_m=-0.1 must be finite and >= 0"):
        PROFILES["sea"].replace(clearance_m=-0.1)
