"""OMPL transit: straight legs when free, planned legs around obstacles, strict re-validation,
the all-pairs roadmap matrix, reproducibility and clear errors."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from planners.ompl_transit import (
    FreeSpace,
    TransitParams,
    plan_leg,
    plan_legs,
    transit_cost_matrix,
    validate_path,
)
from replan.clearance import ClearanceField
from replan.mesh import Mesh
from replan.terrain import heightmap_mesh
from replan.vehicle import Limits

SPACING_M = 0.1
LIMITS = Limits(0.0, 10.0, -3.0, 3.0, altitude_min_m=0.5, altitude_max_m=3.0)
PARAMS = TransitParams(time_limit_s=1.0)
A = np.array([2.0, -1.5, 1.0])
B = np.array([8.0, -1.5, 1.0])


def _wall_mesh(height_m: float, y_end_m: float) -> Mesh:
    """A flat floor at z = 0 with a 0.2 m thick wall across x = 5 from y = -3 to ``y_end_m``."""
    xs = np.arange(0.0, 10.0 + 1e-9, SPACING_M)
    ys = np.arange(-3.0, 3.0 + 1e-9, SPACING_M)
    gx, gy = np.meshgrid(xs, ys)
    z = np.where((np.abs(gx - 5.0) <= 0.1 + 1e-9) & (gy <= y_end_m + 1e-9), height_m, 0.0)
    return heightmap_mesh(z, SPACING_M, (0.0, -3.0))


@pytest.fixture(scope="module")
def wall() -> Mesh:
    """A 2 m wall with a gap beyond y = 1."""
    return _wall_mesh(2.0, 1.0)


@pytest.fixture(scope="module")
def space(wall: Mesh) -> FreeSpace:
    return FreeSpace.for_params(wall, LIMITS, PARAMS)


def _altitudes(mesh: Mesh, points: np.ndarray) -> np.ndarray:
    down = np.tile([0.0, 0.0, -1.0], (len(points), 1))
    return mesh.first_hit(points, down)[1]


def test_wall_blocks_the_straight_leg_and_the_planned_leg_clears_it(wall, space):
    assert not space.segments_valid(A[None], B[None], PARAMS.check_resolution_m)[0]
    leg = plan_leg(space, A, B, PARAMS, seed=1)
    assert leg.status == "planned", leg.note
    assert leg.ok
    np.testing.assert_array_equal(leg.path[0], A)
    np.testing.assert_array_equal(leg.path[-1], B)
    assert leg.length_m > np.linalg.norm(B - A) + 0.5
    # independent check with the shared clearance field at the strict resolution
    field = ClearanceField(wall, cap_m=2.0)
    clearance = field.segment_clearance(leg.path[:-1], leg.path[1:], PARAMS.strict_resolution_m)
    assert clearance.min() >= PARAMS.clearance_m - 1e-9
    assert abs(leg.min_clearance_m - clearance.min()) <= PARAMS.check_resolution_m / 2
    assert not wall.segments_blocked(leg.path[:-1], leg.path[1:]).any()
    alt = _altitudes(wall, leg.path)
    assert np.all((alt >= LIMITS.altitude_min_m) & (alt <= LIMITS.altitude_max_m))
    assert validate_path(space, leg.path, PARAMS.strict_resolution_m).ok


def test_free_pair_gives_a_straight_leg(space):
    b = np.array([4.0, 2.0, 1.5])
    leg = plan_leg(space, A, b, PARAMS)
    assert leg.status == "straight"
    assert leg.path.shape == (2, 3)
    assert leg.length_m == pytest.approx(np.linalg.norm(b - A))
    assert leg.min_clearance_m == pytest.approx(1.0, abs=0.03)  # height above the floor


def test_same_seed_gives_the_same_path_and_another_seed_may_not(space):
    first = plan_leg(space, A, B, PARAMS, seed=7)
    again = plan_leg(space, A, B, PARAMS, seed=7)
    assert first.status == again.status == "planned"
    np.testing.assert_array_equal(first.path, again.path)
    others = [plan_leg(space, A, B, PARAMS, seed=s).path for s in (8, 9)]
    assert any(p.shape != first.path.shape or not np.array_equal(p, first.path) for p in others)


def test_plan_legs_chains_the_legs_and_is_reproducible(space):
    positions = np.array([B, [8.0, 2.0, 1.2], [2.0, 2.0, 1.2]])
    legs = plan_legs(space, A, positions, PARAMS, seed=3)
    assert [leg.status for leg in legs] == ["planned", "straight", "straight"]
    for leg, start, end in zip(legs, np.vstack([A, positions[:-1]]), positions, strict=True):
        np.testing.assert_array_equal(leg.path[0], start)
        np.testing.assert_array_equal(leg.path[-1], end)
    again = plan_legs(space, A, positions, PARAMS, seed=3)
    np.testing.assert_array_equal(legs[0].path, again[0].path)


def test_prmstar_plans_a_valid_leg(space):
    params = TransitParams(planner="prmstar", time_limit_s=0.5)
    leg = plan_leg(space, A, B, params, seed=0)
    assert leg.status == "planned", leg.note
    assert validate_path(space, leg.path, params.strict_resolution_m).ok


def test_validate_path_rejects_a_path_through_the_wall(space):
    check = validate_path(space, np.stack([A, B]), PARAMS.strict_resolution_m)
    assert not check.ok
    assert check.min_clearance_m < PARAMS.clearance_m


def _sample_free(space: FreeSpace, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    pts = np.column_stack(
        [rng.uniform(0.5, 9.5, 4 * n), rng.uniform(-2.8, 2.8, 4 * n), rng.uniform(0.8, 2.2, 4 * n)]
    )
    return pts[space.valid(pts)][:n]


def test_cost_matrix_is_symmetric_and_bounded_by_the_straight_distance(space):
    pts = _sample_free(space, 30, seed=5)
    m = transit_cost_matrix(space, pts, PARAMS, seed=0, roadmap_samples=600)
    dist = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    assert m.valid_endpoints.all()
    assert np.all(np.isfinite(m.length))
    np.testing.assert_allclose(m.length, m.length.T, rtol=1e-9)
    assert np.all(m.length >= dist - 1e-9)
    np.testing.assert_array_equal(m.length[m.straight], dist[m.straight])
    np.testing.assert_array_equal(np.diag(m.length), 0.0)
    blocked = np.argwhere(~m.straight)
    assert 0 < len(blocked) and 0.0 < m.straight_share < 1.0
    for i, j in blocked[:: max(1, len(blocked) // 15)]:
        path = m.path(int(i), int(j))
        np.testing.assert_array_equal(path[0], pts[i])
        np.testing.assert_array_equal(path[-1], pts[j])
        assert np.linalg.norm(np.diff(path, axis=0), axis=1).sum() == pytest.approx(m.length[i, j])
        assert validate_path(space, path, PARAMS.check_resolution_m).ok
    # the straight flag agrees with the single-leg check
    i, j = blocked[0]
    assert plan_leg(space, pts[i], pts[j], PARAMS).status != "straight"


def test_invalid_endpoints_fail_clearly(space):
    inside_wall = np.array([5.0, -1.5, 1.0])
    leg = plan_leg(space, A, inside_wall, PARAMS)
    assert leg.status == "failed" and not leg.ok
    assert "not free" in leg.note and "end" in leg.note
    too_high = np.array([2.0, -1.5, 3.2])  # altitude 3.2 > 3.0
    assert "altitude" in plan_leg(space, too_high, A, PARAMS).note
    outside = np.array([11.0, 0.0, 1.0])
    assert "x=11.000" in plan_leg(space, A, outside, PARAMS).note
    pts = np.array([A, B, inside_wall])
    m = transit_cost_matrix(space, pts, PARAMS, roadmap_samples=300)
    assert m.valid_endpoints.tolist() == [True, True, False]
    assert np.isinf(m.length[2, :2]).all() and np.isinf(m.length[:2, 2]).all()
    assert np.isfinite(m.length[0, 1])
    assert any("view point 2" in note for note in m.notes)
    with pytest.raises(ValueError, match="no transit"):
        m.path(0, 2)


def test_unreachable_goal_is_time_limit_and_inf_in_the_matrix():
    # a wall across the whole tank, too tall to pass over inside the altitude window
    mesh = _wall_mesh(3.0, 3.0)
    params = TransitParams(time_limit_s=0.3)
    space = FreeSpace.for_params(mesh, LIMITS, params)
    leg = plan_leg(space, A, B, params)
    assert leg.status == "time_limit" and not leg.ok
    assert "OMPL rrtconnect" in leg.note
    m = transit_cost_matrix(space, np.array([A, B, [2.0, 1.0, 1.0]]), params, roadmap_samples=300)
    assert np.isinf(m.length[0, 1]) and np.isfinite(m.length[0, 2])
    assert m.n_unreachable == 2
    assert any("not connected" in note for note in m.notes)


def test_ceiling_mode_allows_flying_below_the_altitude_window(wall):
    low = np.array([[2.0, -1.5, 0.4]])  # altitude 0.4 < 0.5, clearance 0.4 >= 0.3
    window = FreeSpace(wall, LIMITS, 0.3, "window")
    ceiling = FreeSpace(wall, LIMITS, 0.3, "ceiling")
    assert not window.valid(low)[0]
    assert ceiling.valid(low)[0]


def test_a_point_inside_a_closed_object_is_not_free():
    floor = trimesh.creation.box(extents=(10.0, 6.0, 0.2))
    floor.apply_translation((5.0, 0.0, -0.1))
    block = trimesh.creation.box(extents=(1.6, 1.6, 1.6))
    block.apply_translation((5.0, 0.0, 1.0))
    mesh = Mesh.from_trimesh(trimesh.util.concatenate([floor, block]))
    space = FreeSpace(mesh, LIMITS, 0.3)
    centre = np.array([5.0, 0.0, 1.0])  # 0.8 m from every face of the block, altitude 0.8
    assert not space.valid(centre[None])[0]
    assert "inside" in space.explain(centre)
    assert space.valid(np.array([[2.0, 0.0, 1.0]]))[0]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"planner": "rrt"}, "planner='rrt' is not one of"),
        ({"altitude_mode": "free"}, "altitude_mode"),
        ({"clearance_m": 0.0}, "clearance_m"),
        ({"time_limit_s": float("nan")}, "time_limit_s"),
        ({"strict_resolution_m": 0.1}, "must not exceed check_resolution_m"),
        ({"check_resolution_m": 0.6, "strict_resolution_m": 0.01}, "below 2 \\* clearance_m"),
    ],
)
def test_bad_params_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TransitParams(**kwargs)


def test_bad_input_raises(space, wall):
    with pytest.raises(ValueError, match="does not match params"):
        plan_leg(space, A, B, TransitParams(clearance_m=0.4))
    with pytest.raises(ValueError, match="a must be"):
        plan_leg(space, A[:2], B, PARAMS)
    with pytest.raises(ValueError, match="finite"):
        plan_leg(space, A, np.array([np.nan, 0.0, 1.0]), PARAMS)
    with pytest.raises(ValueError, match="positions must be"):
        transit_cost_matrix(space, A, PARAMS)
    with pytest.raises(ValueError, match="roadmap_samples"):
        transit_cost_matrix(space, np.array([A, B]), PARAMS, roadmap_samples=0)
    with pytest.raises(ValueError, match="altitude_mode"):
        FreeSpace(wall, LIMITS, 0.3, "over")
