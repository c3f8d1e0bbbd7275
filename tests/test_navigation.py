"""The vehicle's navigation aids and its risk model: terrain fixes, the error it believes, the
depth filter, the risk budget's clearance, a plan's collision probability, robust criteria, and
the mission's stopping rules."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import norm

from replan.coverage import Criteria
from replan.errors import IDEAL, SEA
from replan.mesh import Mesh
from replan.navigation import (
    HeightMap,
    NavFilter,
    NavigationParams,
    filter_depth,
    register_survey,
    terrain_fix,
)
from replan.risk import (
    MIN_CLEARANCE_M,
    RISK_TRIALS,
    PoseSigma,
    collision_probability,
    pose_sigma,
    risk_clearance,
    robust_criteria,
)


def _bumpy_map(cell_m: float = 0.05) -> HeightMap:
    """A 6 m square of seabed with a few rounded rocks: structure in both directions."""
    x = np.arange(0.0, 6.0, cell_m) + cell_m / 2
    gx, gy = np.meshgrid(x, x, indexing="ij")
    z = -5.0 + 0.0 * gx
    for cx, cy, h in ((2.0, 2.5, 0.6), (4.0, 3.5, 0.4), (3.0, 4.5, 0.5), (4.5, 1.5, 0.3)):
        z += h * np.exp(-((gx - cx) ** 2 + (gy - cy) ** 2) / 0.25)
    return HeightMap(np.zeros(2), cell_m, z)


def _returns_on(height_map: HeightMap, n: int, rng: np.random.Generator) -> np.ndarray:
    xy = rng.uniform(1.5, 4.5, (n, 2))
    return np.column_stack([xy, height_map.at(xy) + rng.normal(0.0, 0.01, n)])


@pytest.mark.parametrize("shift", [(0.3, 0.0), (0.0, -0.2), (0.15, 0.2)])
def test_a_fix_recovers_the_offset_the_returns_were_logged_with(shift):
    rng = np.random.default_rng(0)
    hm = _bumpy_map()
    logged = _returns_on(hm, 3000, rng) + [*shift, 0.0]
    fix = terrain_fix(logged, hm, np.eye(2) * 0.2**2, NavigationParams(), rng)
    assert fix.status == "ok"
    assert np.allclose(fix.offset, -np.asarray(shift), atol=0.03)
    assert np.trace(fix.covariance) < 0.5 * 2 * 0.2**2


def test_flat_ground_gives_no_horizontal_fix_and_leaves_the_prior():
    rng = np.random.default_rng(1)
    flat = HeightMap(np.zeros(2), 0.05, np.full((120, 120), -5.0))
    logged = _returns_on(flat, 2000, rng) + [0.25, 0.0, 0.0]
    prior = np.eye(2) * 0.2**2
    fix = terrain_fix(logged, flat, prior, NavigationParams(), rng)
    assert fix.status == "unobservable"
    assert np.array_equal(fix.offset, np.zeros(2))
    step, after = NavFilter(prior, 12.0).update(fix)
    assert np.array_equal(step, np.zeros(2)) and np.array_equal(after.covariance, prior)


def test_a_vehicle_that_believes_it_knows_where_it_is_corrects_nothing():
    rng = np.random.default_rng(2)
    hm = _bumpy_map()
    fix = terrain_fix(
        _returns_on(hm, 2000, rng) + [0.3, 0, 0], hm, np.zeros((2, 2)), NavigationParams(), rng
    )
    assert fix.status == "no prior" and np.array_equal(fix.offset, np.zeros(2))


def test_returns_off_the_map_are_few_returns():
    rng = np.random.default_rng(3)
    hm = _bumpy_map()
    far = _returns_on(hm, 500, rng) + [50.0, 0.0, 0.0]
    fix = terrain_fix(far, hm, np.eye(2) * 0.04, NavigationParams(), rng)
    assert fix.status == "few returns" and fix.returns == 0


def test_the_believed_error_grows_with_the_profile_and_not_in_the_ideal_world():
    f = NavFilter.start().travelled(SEA, 100.0)
    # the DVL's walk (0.03 m/sqrt(m)) and the gyro's (0.067 deg/sqrt(h) over the same 100 m)
    walk_h = np.deg2rad(SEA.heading_walk_deg_per_sqrt_h)
    assert f.sigma_m == pytest.approx(np.sqrt(0.03**2 * 100 + walk_h**2 * 100**2), rel=1e-12)
    # the heading's bias and the DVL's scale factor are common to map and flight: not counted
    assert NavFilter.growth_m2(SEA.replace(heading_bias_deg=5.0), 100.0) == pytest.approx(
        NavFilter.growth_m2(SEA, 100.0)
    )
    assert NavFilter.start().travelled(IDEAL, 1000.0).sigma_m == 0.0


def test_the_depth_filter_shrinks_white_noise_as_a_first_order_filter_does():
    rng = np.random.default_rng(4)
    t = np.arange(0.0, 4000.0, 0.5)
    e = rng.normal(0.0, 0.02, t.size)
    out = filter_depth(t, e, 10.0)
    a = np.exp(-0.5 / 10.0)
    expected_sd = 0.02 * np.sqrt((1 - a) / (1 + a))
    assert out[200:].std() == pytest.approx(expected_sd, rel=0.1)
    assert np.array_equal(filter_depth(t, e, 0.0), e)


def test_the_survey_registration_changes_nothing_in_a_world_that_navigates_perfectly():
    rng = np.random.default_rng(5)
    hm = _bumpy_map()
    pts = _returns_on(hm, 20000, rng)
    t = np.sort(rng.uniform(0, 200, pts.shape[0]))
    reg = register_survey(pts, t, t * 0.1, IDEAL, NavigationParams(register_survey=True))
    assert np.array_equal(reg.offsets, np.zeros_like(reg.offsets))


def test_risk_clearance_is_k_sigma_for_the_trials_and_at_least_the_minimum():
    assert risk_clearance(0.01, 0.3) == pytest.approx(norm.isf(0.01 / RISK_TRIALS) * 0.3)
    assert risk_clearance(0.01, 0.0) == MIN_CLEARANCE_M
    assert risk_clearance(0.001, 0.3) > risk_clearance(0.01, 0.3)


@pytest.mark.parametrize("risk", [0.0, 0.5, -0.1, 1.0, float("nan")])
def test_a_risk_outside_the_open_interval_is_refused(risk):
    with pytest.raises(ValueError, match=r"risk=.* must be a probability in \(0, 0.5\)"):
        risk_clearance(risk, 0.3)


def test_collision_probability_of_independent_legs():
    c = np.array([0.6, 0.9, 2.0])
    expected = 1 - np.prod(1 - norm.sf(c / 0.3))
    assert collision_probability(c, 0.3) == pytest.approx(expected, rel=1e-12)
    assert collision_probability(np.zeros(0), 0.3) == 0.0
    assert collision_probability(np.array([0.0, 1.0]), 0.0) == pytest.approx(1.0)
    assert collision_probability(np.array([0.5, 1.0]), 0.0) == 0.0


def test_the_sea_errs_more_than_the_tank_and_the_ideal_world_not_at_all():
    nav = NavigationParams.aided()
    sea = pose_sigma(SEA, 0.1, nav)
    assert sea.horizontal_m == pytest.approx(
        np.sqrt(0.1**2 + SEA.horizontal_control_sigma_m**2 + (SEA.reach_radius_m / 2) ** 2)
    )
    assert pose_sigma(IDEAL, 0.0, nav).normal_m == 0.0


def test_robust_criteria_narrow_the_footprint_and_leave_the_ideal_world_alone():
    c = Criteria()
    assert robust_criteria(c, PoseSigma(0.0, 0.0, 0.0), IDEAL) is c
    r = robust_criteria(c, PoseSigma(0.2, 0.1, 0.05), SEA)
    assert r.d_max_m == pytest.approx(c.d_max_m - 0.2)
    assert r.h_max == pytest.approx(c.h_max - 0.1)
    assert r.v_max < c.v_max - 0.1
    wild = robust_criteria(c, PoseSigma(5.0, 5.0, 5.0), SEA)
    assert wild.h_max == c.h_max / 2 and wild.v_max == c.v_max / 2


def test_terrain_fixes_on_a_flight_keep_its_error_smaller(rough_terrain):
    """Flown in the sea's errors over rough ground, with fixes against the true mesh itself as
    the map: the error at the end is smaller than dead reckoning's."""
    from replan.survey import fly_waypoints
    from replan.vehicle import TRI_TON

    terrain = rough_terrain
    wp = np.array(
        [
            [3.0, -2.0, -3.0, 0.0],
            [9.0, -2.0, -3.0, 0.0],
            [9.0, 2.0, -3.0, np.pi / 2],
            [3.0, 2.0, -3.0, np.pi],
            [3.0, -2.0, -3.0, -np.pi / 2],
        ]
        * 2
    )
    # the map is the truth here: no heading bias or scale error for map and flight to share
    prof = SEA.replace(
        nav_walk_m_per_sqrt_m=0.1, current_mps=0.0, heading_bias_deg=0.0, nav_scale_error=0.0
    )
    errs = {}
    for fixes in (False, True):
        nav = NavigationParams.aided() if fixes else NavigationParams()
        flight = fly_waypoints(
            terrain,
            TRI_TON,
            wp,
            seed=7,
            profile=prof,
            check_limits=False,
            collisions=False,
            navigation=nav,
            reference=HeightMap.of_mesh(terrain.mesh, 0.05),
            nav_filter=NavFilter(np.eye(2) * 0.05**2),
        )
        errs[fixes] = float(np.hypot(*flight.nav_end.error[:2]))
        if fixes:
            assert sum(f.ok for f in flight.fixes) >= 5
    assert errs[True] < errs[False]


@pytest.fixture(scope="module")
def rough_terrain():
    from replan import terrain

    return terrain.load("rough", 0)


def test_flat_meshes_give_a_height_map_of_their_height():
    mesh = Mesh(
        np.array([[0, 0, -3.0], [4, 0, -3.0], [0, 4, -3.0], [4, 4, -3.0]]),
        np.array([[0, 1, 2], [1, 3, 2]]),
    )
    hm = HeightMap.of_mesh(mesh, 0.1)
    assert np.allclose(hm.at(np.array([[1.0, 1.0], [3.5, 2.0]])), -3.0)
    assert np.isnan(hm.at(np.array([[10.0, 10.0]])))[0]


# -- the mission: stopping rules, the dive budget, bad input, the ideal world unchanged ---------
@pytest.fixture(scope="module")
def tank_onsite_ideal():
    from replan import terrain
    from replan.mission import MissionConfig, observe_initial
    from replan.vehicle import TRI_TON

    t = terrain.load("tank", 0)
    config = MissionConfig.paper(survey_pattern="credited")
    return t, config, observe_initial(t, TRI_TON, config, 0)


def test_the_ideal_world_is_unchanged_by_every_aid(tank_onsite_ideal):
    """Nothing errs there, so the aids have nothing to correct: the same mission exactly."""
    import planners
    from replan.mission import run_mission

    t, config, _ = tank_onsite_ideal
    aided = config.replace(
        navigation=NavigationParams.aided(register_survey=True), risk=0.01, robust_views=True
    )
    a = run_mission(t, planners.make("paper"), config=config, seed=0)
    b = run_mission(t, planners.make("paper"), config=aided, seed=0)
    assert np.array_equal(a.mesh.vertices, b.mesh.vertices)
    assert np.array_equal(a.plan.poses, b.plan.poses)
    cols = ["coverage", "coverage_truth", "cost", "waypoints"]
    assert a.table()[cols].equals(b.table()[cols])
    assert b.rounds[0].clearance_m == MIN_CLEARANCE_M == a.rounds[0].clearance_m


def test_rounds_stop_when_a_round_gains_too_little(tank_onsite_ideal):
    import planners
    from replan.mission import run_mission

    t, config, onsite = tank_onsite_ideal
    done = run_mission(
        t,
        planners.make("paper", min_cover=1),
        config=config.replace(rounds=6, min_round_gain=0.5),
        seed=0,
        onsite=onsite,
    )
    assert len(done.rounds) == 1 and done.stop_reason == "round gain below min_round_gain"
    assert done.table()["stop_reason"].iloc[-1] == done.stop_reason


def test_a_dive_budget_cuts_the_plan_to_what_fits(tank_onsite_ideal):
    import planners
    from replan.mission import run_mission

    t, config, onsite = tank_onsite_ideal
    free = run_mission(t, planners.make("paper"), config=config, seed=0, onsite=onsite)
    full_s = free.rounds[0].cost.duration_s
    budget = config.planner_time_limit_s + 0.5 * full_s
    cut = run_mission(
        t,
        planners.make("paper"),
        config=config.replace(dive_budget_s=budget),
        seed=0,
        onsite=onsite,
    )
    assert cut.stop_reason == "dive budget spent"
    assert 0 < cut.rounds[0].plan.n_waypoints < free.rounds[0].plan.n_waypoints
    assert cut.rounds[0].cost.duration_s <= 0.5 * full_s
    with pytest.raises(ValueError, match=r"dive_budget_s=51.0 is shorter than the first leg"):
        run_mission(
            t,
            planners.make("paper"),
            config=config.replace(dive_budget_s=51.0),
            seed=0,
            onsite=onsite,
        )


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"risk": 0.5}, r"MissionConfig: risk=0.5 must be"),
        ({"risk": 0.0}, r"MissionConfig: risk=0.0 must be"),
        ({"dive_budget_s": -10.0}, r"MissionConfig: dive_budget_s=-10.0 must be"),
        ({"min_round_gain": 2.0}, r"MissionConfig: min_round_gain=2.0 must be"),
    ],
)
def test_bad_mission_options_name_themselves(changes, message):
    from replan.mission import MissionConfig

    with pytest.raises(ValueError, match=message):
        MissionConfig(**changes)


def test_navigation_on_laser_returns_needs_a_laser():
    import dataclasses

    from replan import terrain
    from replan.mission import MissionConfig, observe_initial
    from replan.vehicle import TRI_TON

    blind = dataclasses.replace(TRI_TON, name="Blind", lasers=())
    config = MissionConfig.paper(navigation=NavigationParams.aided())
    with pytest.raises(ValueError, match=r"terrain_fixes need laser returns.*'Blind' has no"):
        observe_initial(terrain.load("tank", 0), blind, config, 0)


def test_options_added_later_enter_a_run_id_only_when_they_leave_their_old_value():
    from experiments.config import ExperimentConfig, PlannerSpec
    from replan.mission import MissionConfig

    def ids(mission):
        cfg = ExperimentConfig("t", ("tank",), (PlannerSpec("paper"),), (0,), mission)
        return cfg.runs()[0].run_id

    base = MissionConfig.paper(profile="sea")
    assert ids(base) == ids(base.replace(navigation=NavigationParams(), risk=None))
    assert ids(base) != ids(base.replace(navigation=NavigationParams.aided()))
    assert ids(base) != ids(base.replace(risk=0.01))
    assert ids(base) != ids(base.replace(dive_budget_s=3600.0))
