"""OMPL transit: straight legs when free, planned legs around obstacles, strict re-validation,
the all-pairs roadmap matrix, reproducibility and clear errors; the free space keeps the hull
(its turning cylinder) clear at every yaw."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import trimesh

from planners.budget import Budget
from planners.free_space import FreeSpace, TransitParams, validate_path
from planners.ompl_transit import plan_leg, plan_legs
from planners.roadmap import transit_cost_matrix
from replan import terrain
from replan.clearance import ClearanceField
from replan.mesh import Mesh
from replan.terrain import heightmap_mesh
from replan.vehicle import TRI_TON, TRI_TON_HULL, Hull, Limits

SPACING_M = 0.1
LIMITS = Limits(0.0, 10.0, -3.0, 3.0, altitude_min_m=0.5, altitude_max_m=3.0)
PARAMS = TransitParams()
A = np.array([2.0, -1.5, 1.0])
B = np.array([8.0, -1.5, 1.0])
#: How far below the truth the shared clearance field's hull sweep may answer.
PRECISION_M = 0.02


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


def test_free_space_and_roadmap_need_no_ompl():
    code = (
        "import sys; import planners.free_space, planners.roadmap; "
        "assert not [m for m in sys.modules if m.split('.')[0] == 'ompl'], 'ompl imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_wall_blocks_the_straight_leg_and_the_planned_leg_clears_it(wall, space):
    assert not space.segments_valid(A[None], B[None], PARAMS.check_resolution_m)[0]
    leg = plan_leg(space, A, B, PARAMS, seed=1)
    assert leg.status == "planned", leg.note
    assert leg.ok
    np.testing.assert_array_equal(leg.path[0], A)
    np.testing.assert_array_equal(leg.path[-1], B)
    assert leg.length_m > np.linalg.norm(B - A) + 0.5
    # independent check with the shared clearance field: the hull flown along the path at any
    # heading, and pivoting at every vertex, keeps the clearance
    field = ClearanceField(wall, cap_m=1.0)
    swept = _hull_sweeps(field, leg.path)
    assert swept.min() >= PARAMS.clearance_m - PRECISION_M
    # the reported clearance is the turning cylinder's: at least the clearance, and never
    # above the hull's own at any yaw
    exact = _hull_at_yaws(field, _dense(leg.path, PARAMS.check_resolution_m))
    assert PARAMS.clearance_m - 1e-9 <= leg.min_clearance_m <= exact.min() + 1e-9
    assert not wall.segments_blocked(leg.path[:-1], leg.path[1:]).any()
    alt = _altitudes(wall, leg.path)
    assert np.all((alt >= LIMITS.altitude_min_m) & (alt <= LIMITS.altitude_max_m))
    assert validate_path(space, leg.path, PARAMS.strict_resolution_m).ok


def test_free_pair_gives_a_straight_leg(space):
    # far enough from the wall that the lowest point (A, 1 m up) decides the clearance
    b = np.array([3.0, 2.0, 1.5])
    leg = plan_leg(space, A, b, PARAMS)
    assert leg.status == "straight"
    assert leg.path.shape == (2, 3)
    assert leg.length_m == pytest.approx(np.linalg.norm(b - A))
    # the hull's bottom above the floor at A
    assert leg.min_clearance_m == pytest.approx(1.0 - TRI_TON_HULL.below_m, abs=1e-9)


def test_same_seed_gives_the_same_path_and_another_seed_may_not(space):
    first = plan_leg(space, A, B, PARAMS, seed=7)
    again = plan_leg(space, A, B, PARAMS, seed=7)
    assert first.status == again.status == "planned"
    np.testing.assert_array_equal(first.path, again.path)
    others = [plan_leg(space, A, B, PARAMS, seed=s).path for s in (8, 9)]
    assert any(p.shape != first.path.shape or not np.array_equal(p, first.path) for p in others)


def test_plan_legs_chains_the_legs_and_is_reproducible(space):
    # y = 2.5: the hull's turning circle (radius 0.76 m) passes the wall's end with room to spare
    positions = np.array([B, [8.0, 2.5, 1.2], [2.0, 2.5, 1.2]])
    legs = plan_legs(space, A, positions, PARAMS, seed=3)
    assert [leg.status for leg in legs] == ["planned", "straight", "straight"]
    for leg, start, end in zip(legs, np.vstack([A, positions[:-1]]), positions, strict=True):
        np.testing.assert_array_equal(leg.path[0], start)
        np.testing.assert_array_equal(leg.path[-1], end)
    again = plan_legs(space, A, positions, PARAMS, seed=3)
    np.testing.assert_array_equal(legs[0].path, again[0].path)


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


def test_unreachable_goal_fails_at_the_work_limit_stops_at_the_budget_and_is_inf():
    # a wall across the whole tank, too tall to pass over inside the altitude window
    mesh = _wall_mesh(3.0, 3.0)
    params = TransitParams(max_checks=300)
    space = FreeSpace.for_params(mesh, LIMITS, params)
    leg = plan_leg(space, A, B, params)
    assert leg.status == "failed" and not leg.ok
    assert "OMPL rrtconnect" in leg.note and "300 motion checks" in leg.note
    # the plan's budget, spent, stops the search at once: the leg says the clock stopped it
    late = plan_leg(space, A, B, params, budget=Budget(1e-9))
    assert late.status == "time_limit" and "budget ran out" in late.note
    m = transit_cost_matrix(space, np.array([A, B, [2.0, 1.0, 1.0]]), params, roadmap_samples=300)
    assert np.isinf(m.length[0, 1]) and np.isfinite(m.length[0, 2])
    assert m.n_unreachable == 2
    assert any("not connected" in note for note in m.notes)
    stopped = transit_cost_matrix(space, np.array([A, B]), params, stop=lambda: True)
    assert stopped.stopped and "budget" in stopped.notes[-1]
    assert stopped.length[0, 1] == pytest.approx(np.linalg.norm(B - A))  # a lower bound


def test_ceiling_mode_allows_flying_below_the_altitude_window(wall):
    # a window above the hull's own reach (0.375 m below the point + 0.3 m clearance)
    limits = Limits(0.0, 10.0, -3.0, 3.0, altitude_min_m=1.0, altitude_max_m=3.0)
    low = np.array([[2.0, -1.5, 0.8]])  # altitude 0.8 < 1.0, hull 0.425 m above the floor
    window = FreeSpace(wall, limits, 0.3, "window")
    ceiling = FreeSpace(wall, limits, 0.3, "ceiling")
    assert not window.valid(low)[0]
    assert ceiling.valid(low)[0]
    too_low = np.array([[2.0, -1.5, 0.6]])  # hull 0.225 m above the floor
    assert not ceiling.valid(too_low)[0]
    assert "hull clearance 0.225 m < 0.3 m" in ceiling.explain(too_low[0])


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
        ({"planner": "prmstar"}, r"planner='prmstar' is not one of \['rrtconnect'\]"),
        ({"altitude_mode": "free"}, "altitude_mode"),
        ({"clearance_m": 0.0}, "clearance_m"),
        ({"max_checks": 0}, "max_checks=0 must be an integer >= 1"),
        ({"max_checks": 1.5}, "max_checks=1.5 must be an integer >= 1"),
        ({"strict_resolution_m": 0.1}, "must not exceed check_resolution_m"),
        ({"check_resolution_m": 0.6, "strict_resolution_m": 0.01}, "below 2 \\* clearance_m"),
    ],
)
def test_transit_params_out_of_range_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TransitParams(**kwargs)


def test_plan_leg_rejects_mismatched_params_short_and_nan_points(space, wall):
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
    with pytest.raises(TypeError, match="hull must be a replan.vehicle.Hull"):
        FreeSpace(wall, LIMITS, 0.3, "window", hull=(1.4, 0.6, 0.75))


# -- the hull ------------------------------------------------------------------------------------
def _dense(path: np.ndarray, step_m: float) -> np.ndarray:
    """Points along a polyline at most ``step_m`` apart, vertices included."""
    out = [path[:1]]
    for a, b in zip(path[:-1], path[1:], strict=True):
        n = max(int(np.ceil(np.linalg.norm(b - a) / step_m)), 1)
        out.append(a + (b - a) * (np.arange(1, n + 1) / n)[:, None])
    return np.vstack(out)


def _hull_at_yaws(field: ClearanceField, points: np.ndarray, k: int = 8) -> np.ndarray:
    """(n,): the exact hull clearance at each point, the smallest over k headings."""
    out = np.full(points.shape[0], np.inf)
    for yaw in np.linspace(0.0, np.pi, k, endpoint=False):
        poses = np.column_stack([points, np.full(points.shape[0], yaw)])
        out = np.minimum(out, field.hull_clearance(TRI_TON_HULL, poses, cap_m=1.0))
    return out


def _hull_sweeps(field: ClearanceField, path: np.ndarray) -> np.ndarray:
    """Swept-hull clearances of the path flown at four headings, and of a half turn (all a
    centred box needs) on the spot at each vertex."""
    out = []
    for yaw in np.linspace(0.0, np.pi, 4, endpoint=False):
        poses = np.column_stack([path, np.full(path.shape[0], yaw)])
        out.append(field.sweep_clearance(TRI_TON_HULL, poses, step_m=0.05, precision_m=PRECISION_M))
    for vertex in path:
        turn = np.column_stack([np.tile(vertex, (3, 1)), [0.0, np.pi / 2, np.pi]])
        out.append(field.sweep_clearance(TRI_TON_HULL, turn, step_m=0.05, precision_m=PRECISION_M))
    return np.concatenate(out)


def test_free_states_keep_the_hull_clear_at_every_yaw_and_the_report_is_a_lower_bound():
    t = terrain.load("vents", seed=0)
    limits = t.limits(TRI_TON)
    space = FreeSpace(t.mesh, limits, 0.3)
    rng = np.random.default_rng(4)
    n = 4000
    pts = np.column_stack(
        [
            rng.uniform(limits.x_min_m, limits.x_max_m, n),
            rng.uniform(limits.y_min_m, limits.y_max_m, n),
            rng.uniform(t.mesh.bounds[0, 2], t.mesh.bounds[1, 2] + 1.5, n),
        ]
    )
    ok = space.valid(pts)
    assert 100 < ok.sum() < n  # some free, some not
    field = ClearanceField(t.mesh, cap_m=1.0)
    free = pts[ok][:300]
    exact = _hull_at_yaws(field, free)
    assert exact.min() >= 0.3 - 1e-9
    assert np.all(space.clearance(free) <= exact + 1e-9)
    assert np.all(space.clearance(free) >= 0.3 - 1e-9)
    # every point where the hull itself touches the mesh is rejected
    touching = pts[:600][_hull_at_yaws(field, pts[:600], k=4) <= 0.0]
    assert touching.size and not space.valid(touching).any()


def test_flat_floor_the_hull_needs_its_depth_plus_the_clearance(wall):
    space = FreeSpace(wall, LIMITS, 0.3)
    below = TRI_TON_HULL.below_m
    points = np.array([[2.0, -1.5, below + 0.3], [2.0, -1.5, below + 0.3 - 0.005]])
    assert space.valid(points).tolist() == [True, False]
    np.testing.assert_allclose(space.clearance(points), [0.3, 0.295], atol=1e-9)
    # a smaller hull reaches less far below
    small = FreeSpace(wall, LIMITS, 0.3, hull=Hull(0.4, 0.4, 0.2))
    assert small.valid(np.array([[2.0, -1.5, 0.55]]))[0]
    assert small.bounds[0, 2] == pytest.approx(0.5)  # the altitude window, above 0.1 + 0.3


def test_a_gap_the_hull_fits_only_at_one_heading_is_not_free():
    # two walls 1.4 m apart: Tri-TON's hull (0.6 m wide) flown along the gap keeps 0.4 m to each
    # side, but its turning circle (0.76 m radius) does not fit: transit keeps every yaw free
    xs = np.arange(0.0, 10.0 + 1e-9, SPACING_M)
    ys = np.arange(-3.0, 3.0 + 1e-9, SPACING_M)
    gx, gy = np.meshgrid(xs, ys)
    z = np.where((np.abs(gy) >= 0.7 - 1e-9) & (np.abs(gy) <= 1.2 + 1e-9), 2.5, 0.0)
    mesh = heightmap_mesh(z, SPACING_M, (0.0, -3.0))
    field = ClearanceField(mesh, cap_m=1.0)
    along = np.array([[5.0, 0.0, 1.2, 0.0]])
    assert field.hull_clearance(TRI_TON_HULL, along, cap_m=1.0)[0] >= 0.3
    space = FreeSpace(mesh, LIMITS, 0.3)
    assert not space.valid(along[:, :3])[0]
    assert "hull clearance" in space.explain(along[0, :3])
