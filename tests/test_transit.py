"""Straight transit over a ridge between way points at different depths: no lift stays within
the altitude window over the deeper end, the leg that follows the surface does (the planners'
transit takes it for a leg no lift clears, the join of a tiled plan for a leg between tiles)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from planners.transit import (
    HULL_PRECISION_M,
    LIFTS_M,
    RECORD_CAP_M,
    avoiding_legs,
    following_leg,
    legs_clearance,
)
from replan.terrain import from_heightmap
from replan.vehicle import TRI_TON, Limits

#: The floor at -2 m, a ridge at x 12-14 m up to -1.2 m, its flank down to -6 m at x 18.8 m
#: (steep, though not so steep that no hull pose within the window clears it), then the floor.
_SPACING_M = 0.25


def _ridge():
    x = np.arange(0.0, 30.0 + 1e-9, _SPACING_M)
    y = np.arange(0.0, 8.0 + 1e-9, _SPACING_M)
    z = np.where(x < 12.0, -2.0, np.clip(-1.2 - (x - 14.0), -6.0, -1.2))
    return from_heightmap(np.tile(z[None, :], (y.size, 1)), _SPACING_M)


@pytest.fixture(scope="module")
def ridge_problem():
    terrain = _ridge()
    limits = Limits.of(terrain.bounds_xy_m, TRI_TON)
    start = np.array([2.0, 4.0, 0.0, 0.0])  # 2 m over the near floor
    problem = SimpleNamespace(
        mesh=terrain.mesh, vehicle=TRI_TON, clearance_m=0.9, start=start, limits=limits
    )
    return problem, np.array([[28.0, 4.0, -4.0, 0.0]])  # 2 m over the far floor


def _clearance(problem, leg, target):
    return legs_clearance(
        problem.mesh,
        (leg,),
        0.05,
        start=problem.start,
        yaws=target[:, 3],
        hull=TRI_TON.hull,
        precision_m=HULL_PRECISION_M,
        cap_m=RECORD_CAP_M,
    )[0]


def test_a_leg_no_lift_clears_follows_the_surface_within_the_window(ridge_problem):
    problem, target = ridge_problem
    a, b = problem.start[:3], target[0, :3]
    assert problem.limits.altitude_max_m < -2.0 + max(LIFTS_M) + 2.0 + 2.0  # lifts run out
    straight = _clearance(problem, np.stack([a, b]), target)
    assert straight <= 0.0  # through the ridge
    leg = following_leg(problem, a, b)
    assert leg.shape[0] > 4 and np.array_equal(leg[0], a) and np.array_equal(leg[-1], b)
    _, altitude = problem.mesh.below(leg)
    assert np.all(altitude <= problem.limits.altitude_max_m + 1e-9)
    assert _clearance(problem, leg, target) >= problem.clearance_m
    np.testing.assert_array_equal(leg[1, :2], a[:2])  # climbs straight over a first
    np.testing.assert_array_equal(leg[-2, :2], b[:2])
    legs, clearance, stopped = avoiding_legs(problem, target, 0.05)
    assert not stopped  # no lift clears it: the planners' transit follows the surface too
    np.testing.assert_array_equal(legs[0], leg)
    assert clearance[0] >= problem.clearance_m - HULL_PRECISION_M


def test_a_leg_too_short_for_a_vertex_has_no_following_leg(ridge_problem):
    problem, _ = ridge_problem
    a = problem.start[:3]
    assert following_leg(problem, a, a + [0.5, 0.0, -0.2]) is None


def test_a_leg_searched_before_is_taken_again_once_the_budget_is_spent(ridge_problem):
    problem, target = ridge_problem
    found: dict = {}
    first, clearance, _ = avoiding_legs(problem, target, 0.05, found=found)
    assert first[0].shape[0] > 2 and len(found) == 1
    spent = lambda: True  # noqa: E731
    again, again_clearance, stopped = avoiding_legs(problem, target, 0.05, stop=spent, found=found)
    assert not stopped  # a repair round keeps what the search found
    np.testing.assert_array_equal(again[0], first[0])
    assert again_clearance[0] == clearance[0]
    fresh, _, stopped = avoiding_legs(problem, target, 0.05, stop=spent)
    assert stopped and fresh[0].shape == (2, 3)  # nothing found before: left straight


def test_a_lift_from_a_start_past_the_mesh_edge_is_taken():
    # a survey ends at its last corner, where the believed mesh may not reach beneath the
    # vehicle: nothing beneath the lift's first vertex is no ceiling broken (as for
    # following_leg); before, every lift of the first leg was refused there, and on field50
    # cost-benefit dropped 73 way points one repair round at a time
    x = np.arange(0.0, 30.0 + 1e-9, _SPACING_M)
    y = np.arange(0.0, 8.0 + 1e-9, _SPACING_M)
    z = np.where((x >= 8.0) & (x <= 10.0), -0.8, -2.0)  # a bump 1.2 m high on the floor
    terrain = from_heightmap(np.tile(z[None, :], (y.size, 1)), _SPACING_M)
    start = np.array([-0.5, 4.0, -0.5, 0.0])  # 0.5 m past the mesh's edge
    problem = SimpleNamespace(
        mesh=terrain.mesh,
        vehicle=TRI_TON,
        clearance_m=0.9,
        start=start,
        limits=Limits.of(terrain.bounds_xy_m, TRI_TON),
    )
    assert np.isinf(problem.mesh.below(start[None, :3])[1][0])
    target = np.array([[20.0, 4.0, -0.5, 0.0]])
    assert _clearance(problem, np.stack([start[:3], target[0, :3]]), target) <= 0.0
    legs, clearance, _ = avoiding_legs(problem, target, 0.05)
    lift = next(m for m in LIFTS_M if -0.5 + m - TRI_TON.hull.height_m / 2 >= -0.8 + 0.9)
    np.testing.assert_allclose(legs[0][1:3, 2], -0.5 + lift)  # a, a', b', b
    assert legs[0].shape == (4, 3) and clearance[0] >= problem.clearance_m
