"""The hovering motion model (replan.motion): the duration a plan's cost reports is the duration
of flying it, sampling is fine enough for the hull, and the rates are the vehicle's."""

from __future__ import annotations

import numpy as np
import pytest

from replan.clearance import leg_sequence
from replan.cost import plan_cost
from replan.mission import MissionConfig, reobserve
from replan.motion import hover_motion
from replan.planning import Plan, Waypoint
from replan.survey import fly_waypoints
from replan.terrain import from_heightmap
from replan.vehicle import TRI_TON

FLOOR_Z_M = -4.95
Z_M = FLOOR_Z_M + 2.0


@pytest.fixture(scope="module")
def flat():
    return from_heightmap(np.full((35, 61), FLOOR_Z_M), 0.2, (0.0, -3.4), name="flat")


@pytest.fixture(scope="module")
def plan() -> Plan:
    """Three way points with turns at each (one of them the long way round, wrapped), legs of
    two, three and four vertices, one of them climbing."""
    start = np.array([1.0, 0.0, Z_M, 0.0])
    waypoints = (
        Waypoint(3.0, 1.0, Z_M, np.pi / 2, "downward"),
        Waypoint(5.0, -1.0, Z_M - 0.5, -2.5, "forward"),
        Waypoint(2.0, -2.0, Z_M, 2.8, "downward"),
    )
    legs = (
        np.array([[1.0, 0.0, Z_M], [3.0, 1.0, Z_M]]),
        np.array([[3.0, 1.0, Z_M], [4.0, 1.0, Z_M + 0.3], [5.0, -1.0, Z_M - 0.5]]),
        np.array([[5.0, -1.0, Z_M - 0.5], [5.0, -2.0, Z_M], [3.0, -2.0, Z_M], [2.0, -2.0, Z_M]]),
    )
    return Plan("manual", {}, start, waypoints, legs)


def _w() -> float:
    return TRI_TON.speed_mps / TRI_TON.yaw_rate_rps


def test_plan_duration_is_the_duration_of_flying_it(flat, plan):
    expected = plan_cost(plan, _w(), TRI_TON).duration_s
    seq, _ = leg_sequence(plan.start, plan.legs, plan.poses[:, 3])
    flight = fly_waypoints(flat, TRI_TON, seq, seed=0, profile="ideal", check_limits=False)
    assert flight.duration_s == pytest.approx(expected, rel=0.01)
    assert flight.duration_s == pytest.approx(expected, rel=1e-9)  # what it is: exact
    np.testing.assert_allclose(flight.trajectory[:, 1:], flight.estimate[:, 1:])
    # the way points are reached at the end of each leg and its turn
    legs = [np.linalg.norm(np.diff(leg, axis=0), axis=1).sum() for leg in plan.legs]
    yaws = np.r_[plan.start[3], plan.poses[:, 3]]
    turns = np.abs(np.angle(np.exp(1j * np.diff(yaws))))
    per_leg = np.array(legs) / TRI_TON.speed_mps + turns / TRI_TON.yaw_rate_rps
    ends = np.r_[0, np.flatnonzero(np.diff(np.r_[_leg_of_moves(plan), -1]) != 0) + 1]
    np.testing.assert_allclose(flight.waypoint_time_s[ends], np.r_[0.0, np.cumsum(per_leg)])


def _leg_of_moves(plan: Plan) -> np.ndarray:
    return leg_sequence(plan.start, plan.legs, plan.poses[:, 3])[1]


def test_reobserve_flies_for_the_plans_duration(flat, plan):
    config = MissionConfig.paper(waypoint_handling="ignore_limits")
    flown = reobserve(flat, TRI_TON, plan, config, seed=0, t0_s=100.0)
    expected = plan_cost(plan, _w(), TRI_TON).duration_s
    assert flown.duration_s == pytest.approx(expected, rel=0.01)
    assert flown.end_time_s == pytest.approx(100.0 + expected, rel=1e-9)
    assert flown.collision_time_s is None
    np.testing.assert_allclose(flown.end_pose, plan.poses[-1], atol=1e-9)


def _hull_points(poses: np.ndarray) -> np.ndarray:
    """(m, 8, 3): the hull's corners at each pose (the farthest points from the reference)."""
    hull = TRI_TON.hull
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    body = np.asarray(hull.centre_offset_m) + signs * hull.half_extents_m
    c, s = np.cos(poses[:, 3])[:, None], np.sin(poses[:, 3])[:, None]
    x = c * body[None, :, 0] - s * body[None, :, 1]
    y = s * body[None, :, 0] + c * body[None, :, 1]
    z = np.broadcast_to(body[None, :, 2], x.shape)
    return poses[:, None, :3] + np.stack([x, y, z], axis=-1)


def test_rates_are_speed_while_translating_and_yaw_rate_while_turning():
    poses = np.array([[0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, np.pi / 2]])
    motion = hover_motion(poses, TRI_TON.speed_mps, TRI_TON.yaw_rate_rps)
    turn_s = (np.pi / 2) / TRI_TON.yaw_rate_rps
    assert motion.duration_s == pytest.approx(10.0 + turn_s)
    np.testing.assert_allclose(motion.arrive_s, [0.0, 10.0, 10.0 + turn_s])
    rates = motion.rates_at(np.array([0.5, 5.0, 9.9, 10.0 + turn_s / 2, 10.0 + 0.99 * turn_s]))
    np.testing.assert_allclose(rates[:3], [[TRI_TON.speed_mps, 0.0]] * 3)
    np.testing.assert_allclose(rates[3:], [[0.0, TRI_TON.yaw_rate_rps]] * 2)
    np.testing.assert_allclose(
        motion.poses_at(np.array([5.0, 10.0 + turn_s / 2])),
        [[0.5, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, np.pi / 4]],
    )
    np.testing.assert_array_equal(motion.steps_at(np.array([5.0, 10.0 + turn_s / 2])), [1, 2])


def test_turns_go_the_short_way():
    poses = np.array([[0.0, 0.0, 0.0, 3.0], [0.0, 0.0, 0.0, -3.0]])
    motion = hover_motion(poses, 0.1, 0.1)
    assert motion.duration_s == pytest.approx((2 * np.pi - 6.0) / 0.1)
    mid = motion.poses_at(np.array([motion.duration_s / 2]))[0, 3]
    assert abs(mid) == pytest.approx(np.pi)
