"""The shared plan cost and the planning data types."""

import numpy as np
import pytest

from replan.cost import cross_cost, pairwise_cost, plan_cost
from replan.geometry import wrap_angle
from replan.planning import Plan, Waypoint
from replan.vehicle import TRI_TON


def _plan(legs=()):
    wps = (
        Waypoint(3.0, 0.0, -3.0, np.pi / 2, camera="forward", faces=[1, 2]),
        Waypoint(3.0, 4.0, -3.0, -np.pi / 2, camera="downward"),
    )
    return Plan("test", {}, start=[0.0, 0.0, -3.0, 0.0], waypoints=wps, legs=legs)


def test_plan_cost_exact_values():
    c = plan_cost(_plan(), W=2.0, vehicle=TRI_TON)
    assert c.length_m == pytest.approx(7.0)
    assert c.turn_rad == pytest.approx(np.pi / 2 + np.pi)
    assert c.cost == pytest.approx(7.0 + 2.0 * 1.5 * np.pi)
    assert c.duration_s == pytest.approx(7.0 / 0.1 + 1.5 * np.pi / np.deg2rad(5.0))


def test_plan_cost_follows_polyline_legs():
    legs = (
        np.array([[0, 0, -3], [0, 0, -1], [3, 0, -1], [3, 0, -3]], float),
        np.array([[3, 0, -3], [3, 4, -3]], float),
    )
    assert plan_cost(_plan(legs), W=0.0).length_m == pytest.approx(7.0 + 4.0)


def test_turn_wraps_the_short_way():
    wps = (
        Waypoint(1, 0, 0, np.deg2rad(170), "forward"),
        Waypoint(2, 0, 0, np.deg2rad(-170), "forward"),
    )
    plan = Plan("t", {}, start=[0, 0, 0, np.deg2rad(170)], waypoints=wps)
    assert plan_cost(plan, 1.0).turn_rad == pytest.approx(np.deg2rad(20))


def test_pairwise_cost_matches_plan_cost_on_a_path():
    poses = np.array([[0, 0, 0, 0], [1, 2, 0, 1.0], [4, 2, 1, -2.0]])
    c = pairwise_cost(poses, W=0.7)
    wps = tuple(Waypoint(*p, camera="forward") for p in poses[1:])
    plan = Plan("t", {}, start=poses[0], waypoints=wps)
    assert c[0, 1] + c[1, 2] == pytest.approx(plan_cost(plan, 0.7).cost)
    assert np.all(np.diag(c) == 0)


def test_empty_plan_costs_nothing():
    c = plan_cost(Plan("t", {}, start=[0, 0, 0, 0], status="empty"), W=1.0, vehicle=TRI_TON)
    assert (c.length_m, c.turn_rad, c.cost, c.duration_s) == (0.0, 0.0, 0.0, 0.0)


def test_negative_w_unknown_status_and_leg_count_mismatch_raise():
    with pytest.raises(ValueError, match="W must be"):
        plan_cost(_plan(), W=-1.0)
    with pytest.raises(ValueError, match="unknown plan status 'great'"):
        Plan("t", {}, start=[0, 0, 0, 0], status="great")
    with pytest.raises(ValueError, match="one leg per way point"):
        Plan("t", {}, start=[0, 0, 0, 0], waypoints=_plan().waypoints, legs=(np.zeros((2, 3)),))
    with pytest.raises(ValueError, match="does not run from"):
        Plan("t", {}, start=[0, 0, 0, 0], waypoints=_plan().waypoints[:1], legs=(np.zeros((2, 3)),))
    with pytest.raises(ValueError, match="finite"):
        Waypoint(np.nan, 0, 0, 0, "forward")


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e4])
def test_cross_cost_is_the_norm_formula_bit_for_bit(scale):
    # the plans' digests rest on these exact numbers: the written-out norm must be numpy's
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(300, 4)) * scale, rng.normal(size=(40, 4)) * scale
    want = np.linalg.norm(a[:, None, :3] - b[None, :, :3], axis=2) + 0.7 * np.abs(
        wrap_angle(b[None, :, 3] - a[:, None, 3])
    )
    assert np.array_equal(cross_cost(a, b, 0.7), want)
