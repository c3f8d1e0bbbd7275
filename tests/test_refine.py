"""Convex view refinement: a known optimum, coverage never lowered, occlusion reverts, bad input."""

from __future__ import annotations

import dataclasses
from functools import cache

import numpy as np
import pytest

import planners
from planners.refine import RefineParams, refine_plan, refine_views
from planners.viewpoints import feasible_poses
from replan.cost import plan_cost
from replan.coverage import Criteria, evaluate, visibility
from replan.mesh import Mesh
from replan.mission import MissionConfig, observe_initial
from replan.planning import PlanningProblem, Waypoint
from replan.terrain import heightmap_mesh, load
from replan.vehicle import TRI_TON

DOWNWARD = TRI_TON.camera("downward")
START = np.array([0.0, 0.0, 2.0, 0.0])


def _floor(wall_height_m: float | None = None) -> Mesh:
    """A flat floor z = 0 over x 0-10, y -3-3 (0.25 m cells); optionally a vertical plate at
    x = 2.7, y -1-1, from the floor up to ``wall_height_m``."""
    floor = heightmap_mesh(np.zeros((25, 41)), 0.25, origin=(0.0, -3.0))
    if wall_height_m is None:
        return floor
    h = wall_height_m
    wall = np.array([[2.7, -1.0, 0.0], [2.7, 1.0, 0.0], [2.7, 1.0, h], [2.7, -1.0, h]])
    n = floor.n_vertices
    faces = np.array([[n, n + 1, n + 2], [n, n + 2, n + 3]])
    return Mesh(np.vstack([floor.vertices, wall]), np.vstack([floor.faces, faces]))


def _problem(mesh: Mesh) -> PlanningProblem:
    report = evaluate(mesh, [], TRI_TON)
    return PlanningProblem(mesh, report, TRI_TON, START, Criteria())


def _patch(mesh: Mesh, x: float, y: float, half_m: float = 0.1) -> np.ndarray:
    """Floor faces whose centre lies within ``half_m`` of (x, y) in x and y."""
    c = mesh.centres
    near = (np.abs(c[:, 0] - x) <= half_m) & (np.abs(c[:, 1] - y) <= half_m) & (c[:, 2] < 1e-9)
    return np.flatnonzero(near)


def _covers_all(problem: PlanningProblem, w: Waypoint) -> bool:
    camera = problem.vehicle.camera(w.camera)
    vis = visibility(problem.mesh, w.pose[None, :], camera, problem.criteria, faces=w.faces)
    return bool(np.isin(w.faces, vis.indices).all())


def test_single_view_reaches_the_known_optimum_on_a_flat_floor():
    # a downward view at yaw 0 sees face m when |x_m - x_p| <= t (z_p - z_m), t = 0.95 h_max: the
    # nearest such p to the start (0, 2) in the x-z plane is the distance to the half-plane
    # x + t z >= a, with a the patch's largest x: (a - 2t) / sqrt(1 + t^2)
    problem = _problem(_floor())
    faces = _patch(problem.mesh, 3.0, 0.0)
    view = Waypoint(3.0, 0.0, 2.0, 0.0, "downward", faces)
    params = RefineParams(margin=0.05, trust_region_m=1.5, max_iterations=3)
    result = refine_views(problem, [view], params)
    t = 0.95 * problem.criteria.h_max
    a = problem.mesh.centres[faces, 0].max()
    assert result.status == "optimal"
    assert result.length_before_m == pytest.approx(3.0)
    assert result.length_after_m == pytest.approx((a - 2 * t) / np.sqrt(1 + t**2), abs=1e-4)
    assert result.moved.tolist() == [True]
    assert _covers_all(problem, result.waypoints[0])


def test_two_views_are_pulled_towards_each_other_and_the_start():
    problem = _problem(_floor())
    views = [
        Waypoint(3.0, 1.5, 2.0, 0.0, "downward", _patch(problem.mesh, 3.0, 1.5)),
        Waypoint(6.0, -1.5, 2.0, 0.0, "downward", _patch(problem.mesh, 6.0, -1.5)),
    ]
    result = refine_views(problem, views, RefineParams())
    a, b = result.waypoints
    assert result.status == "optimal"
    assert result.moved.tolist() == [True, True]
    assert result.length_after_m < result.length_before_m - 0.5
    assert a.y < 1.5 and b.x < 6.0 and b.y > -1.5
    assert all(_covers_all(problem, w) for w in result.waypoints)
    assert feasible_poses(problem, np.stack([w.pose for w in result.waypoints])).all()
    assert [(w.yaw, w.camera) for w in result.waypoints] == [(0.0, "downward")] * 2


def test_a_move_that_a_wall_would_occlude_is_reverted():
    # the convex program does not see the plate at x = 2.7; its optimum (about x 2.2, z 2.8, as in
    # the flat-floor test) looks at the patch through it, so the shared evaluator rejects it
    params = RefineParams(trust_region_m=1.5)
    open_floor, walled = _problem(_floor()), _problem(_floor(wall_height_m=1.2))
    faces = _patch(walled.mesh, 3.0, 0.0)
    view = Waypoint(3.0, 0.0, 2.0, 0.0, "downward", faces)
    assert _covers_all(walled, view)
    free = refine_views(open_floor, [view], params)
    moved_view = free.waypoints[0]
    assert free.moved.tolist() == [True]
    assert not _covers_all(walled, moved_view)  # the unchecked optimum is occluded
    result = refine_views(walled, [view], params)
    assert result.moved.tolist() == [False]
    assert result.reverted.tolist() == [True]
    assert result.waypoints[0] is view
    assert result.length_after_m == result.length_before_m
    assert any("failing a check: coverage 1" in note for note in result.notes)


def test_fixed_views_and_views_without_faces_stay():
    problem = _problem(_floor())
    views = [
        Waypoint(3.0, 1.5, 2.0, 0.0, "downward", _patch(problem.mesh, 3.0, 1.5)),
        Waypoint(6.0, -1.5, 2.0, 0.0, "downward"),
    ]
    result = refine_views(problem, views, fixed=np.array([True, False]))
    assert result.moved.tolist() == [False, False]
    assert result.status == "ok"
    assert result.length_after_m == result.length_before_m


@cache
def _tank():
    terrain = load("tank", seed=0)
    config = MissionConfig.paper()
    onsite = observe_initial(terrain, TRI_TON, config, seed=0)
    problem = PlanningProblem(
        onsite.mesh,
        onsite.report,
        TRI_TON,
        onsite.start,
        config.criteria,
        limits=terrain.limits(TRI_TON),
    )
    return problem, planners.make("paper", min_cover=6).plan(problem)


def test_refinement_never_lowers_coverage_on_tank():
    problem, plan = _tank()
    result = refine_views(problem, plan.waypoints)
    assert result.status in ("optimal", "ok")
    assert result.moved.sum() > plan.n_waypoints // 2
    assert result.length_after_m <= result.length_before_m
    assert result.length_after_m < 0.9 * result.length_before_m
    for before, after in zip(plan.waypoints, result.waypoints, strict=True):
        assert _covers_all(problem, before)
        assert _covers_all(problem, after), f"way point {after} lost a face"
        assert (after.yaw, after.camera) == (before.yaw, before.camera)
        assert np.array_equal(after.faces, before.faces)
    assert feasible_poses(problem, np.stack([w.pose for w in result.waypoints])).all()


def test_refine_plan_rebuilds_legs_and_records_itself():
    problem, plan = _tank()
    params = RefineParams(max_iterations=2)
    refined = refine_plan(problem, plan, params)
    assert refined.n_waypoints == plan.n_waypoints
    assert plan_cost(refined, problem.W).length_m < plan_cost(plan, problem.W).length_m
    assert plan_cost(refined, problem.W).turn_rad == pytest.approx(
        plan_cost(plan, problem.W).turn_rad
    )
    assert refined.params["refine"]["max_iterations"] == 2
    assert refined.params["min_cover"] == 6
    assert "refine" in refined.stage_times_s
    assert refined.notes[: len(plan.notes)] == plan.notes
    assert any(note.startswith("refine (") for note in refined.notes)
    assert refined.min_clearance_m >= min(problem.clearance_m, plan.min_clearance_m) - 1e-9


@pytest.mark.parametrize(
    "field, value",
    [
        ("margin", 1.0),
        ("margin", -0.1),
        ("trust_region_m", 0.0),
        ("trust_region_m", float("nan")),
        ("max_iterations", 0),
        ("max_iterations", 2.5),
        ("solver", "NO_SUCH_SOLVER"),
        ("leg_check_step_m", -1.0),
    ],
)
def test_bad_params_name_the_value(field, value):
    with pytest.raises(ValueError, match=f"{field}={value!r}".replace("(", r"\(")):
        RefineParams(**{field: value})


def test_bad_fixed_mask_is_rejected():
    problem = _problem(_floor())
    view = Waypoint(3.0, 0.0, 2.0, 0.0, "downward", _patch(problem.mesh, 3.0, 0.0))
    with pytest.raises(ValueError, match=r"fixed must have shape \(1,\)"):
        refine_views(problem, [view], fixed=np.array([True, False]))


def test_a_solver_without_cones_fails_honestly_and_changes_nothing():
    problem = _problem(_floor())
    view = Waypoint(3.0, 0.0, 2.0, 0.0, "downward", _patch(problem.mesh, 3.0, 0.0))
    result = refine_views(problem, [view], RefineParams(solver="OSQP"))
    assert result.status == "failed"
    assert result.waypoints[0] is view
    assert result.length_after_m == result.length_before_m == pytest.approx(3.0)
    assert any("solver_error" in note for note in result.notes)


def test_views_next_to_a_planned_leg_stay_and_the_leg_is_kept():
    problem, plan = _tank()
    legs = list(plan.legs)
    a, b = legs[3]
    legs[3] = np.stack([a, (a + b) / 2 + [0.0, 0.0, 0.5], b])
    detoured = dataclasses.replace(plan, legs=tuple(legs))
    refined = refine_plan(problem, detoured, RefineParams(max_iterations=1))
    assert refined.waypoints[2] is plan.waypoints[2]
    assert refined.waypoints[3] is plan.waypoints[3]
    assert np.array_equal(refined.legs[3], detoured.legs[3])
    assert sum(a is not b for a, b in zip(plan.waypoints, refined.waypoints, strict=True)) > 10
