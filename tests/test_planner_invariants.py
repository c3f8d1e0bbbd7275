"""Checks every registered planner must pass, in the style of scikit-learn's estimator checks.

Each check is one test function parametrised over (planner, scene); ``pytest -k check_name``
selects one check. Test-only settings live in the tables below, not in if-chains.
"""

from __future__ import annotations

import dataclasses
from functools import cache

import numpy as np
import pytest

import planners
from experiments import bench_plans
from planners.transit import RECORD_CAP_M
from replan.clearance import ClearanceField, leg_sequence
from replan.cost import leg_lengths, plan_cost, turn_angles
from replan.coverage import evaluate, visibility
from replan.mission import reobserve
from replan.planning import Plan
from replan.vehicle import TRI_TON

#: Cheap parameters per planner, so the suite stays fast (absent planners run on defaults);
#: shared with ``replan bench plans``, which records these plans' digests.
PLANNER_TEST_PARAMS: dict[str, dict] = bench_plans.PARAMS

#: Known failures: (planner, scene, check) -> the reason. Empty is the goal.
KNOWN_FAILURES: dict[tuple[str, str, str], str] = {}

#: Scenes: name -> (terrain, plan on the ground truth instead of the reconstruction).
SCENES: dict[str, tuple[str, bool]] = bench_plans.SCENES

#: The independent hull measurement: the shared field's sweep of the flown motion, its first
#: spacing and precision (an answer is at most the precision below the truth).
SWEEP_STEP_M = 0.05
SWEEP_PRECISION_M = 0.02

PLANNER_NAMES = planners.available()
CASES = [(p, s) for p in PLANNER_NAMES for s in SCENES]


_onsite = cache(bench_plans.onsite)
_problem = cache(bench_plans.problem)


@cache
def _plan(planner_name: str, scene: str, seed: int = 0) -> Plan:
    planner = planners.make(planner_name, **PLANNER_TEST_PARAMS.get(planner_name, {}))
    return planner.plan(_problem(scene), seed=seed)


@cache
def _hull_by_leg(planner_name: str, scene: str) -> np.ndarray:
    """(n,): the hull's swept clearance to the believed mesh on each leg of the plan, the turn
    at its end included, measured with the shared clearance field (capped as plans record)."""
    problem = _problem(scene)
    plan = _plan(planner_name, scene)
    if plan.is_empty:
        return np.zeros(0)
    poses, leg = leg_sequence(plan.start, plan.legs, plan.poses[:, 3])
    field = ClearanceField(problem.mesh)
    moves = field.sweep_clearance(
        TRI_TON.hull,
        poses,
        step_m=SWEEP_STEP_M,
        precision_m=SWEEP_PRECISION_M,
        cap_m=RECORD_CAP_M,
    )
    out = np.full(plan.n_waypoints, RECORD_CAP_M)
    np.minimum.at(out, leg, moves)
    return out


def _known_failure(planner_name: str, scene: str, check: str) -> None:
    reason = KNOWN_FAILURES.get((planner_name, scene, check))
    if reason:
        pytest.xfail(reason)


@pytest.mark.parametrize("planner_name, scene", CASES)
def test_check_plan_is_not_empty_and_has_a_valid_status(planner_name, scene):
    _known_failure(planner_name, scene, "plan_status")
    plan = _plan(planner_name, scene)
    assert plan.planner == planner_name
    assert plan.status in ("ok", "optimal", "time_limit")
    assert plan.n_waypoints > 0, plan.summary()


@pytest.mark.parametrize("planner_name, scene", CASES)
def test_check_coverage_after_reobservation_not_below_before(planner_name, scene):
    _known_failure(planner_name, scene, "coverage_not_below")
    terrain, config, onsite = _onsite(scene)
    plan = _plan(planner_name, scene)
    flown = reobserve(terrain, TRI_TON, plan, config, seed=1, t0_s=onsite.time_s + 1.0)
    images = list(onsite.survey.images) + flown.images
    after = evaluate(onsite.mesh, images, TRI_TON, config.criteria, previous=onsite.report)
    assert after.ratio > onsite.report.ratio
    assert np.all(after.covered[onsite.report.covered])


@pytest.mark.parametrize("planner_name, scene", CASES)
def test_check_intended_faces_are_covered_by_their_waypoint(planner_name, scene):
    _known_failure(planner_name, scene, "intended_faces")
    problem = _problem(scene)
    plan = _plan(planner_name, scene)
    for i, w in enumerate(plan.waypoints):
        assert w.faces.size > 0, f"way point {i} is meant to cover no face"
        vis = visibility(problem.mesh, w.pose[None], TRI_TON.camera(w.camera), problem.criteria)
        seen = np.asarray(vis[0, w.faces].todense()).ravel()
        assert seen.all(), f"way point {i} misses {int((~seen).sum())} of its {w.faces.size}"
        assert not problem.report.covered[w.faces].any(), f"way point {i} targets covered faces"


@pytest.mark.parametrize("planner_name, scene", CASES)
def test_check_waypoints_inside_vehicle_limits(planner_name, scene):
    _known_failure(planner_name, scene, "limits")
    problem = _problem(scene)
    plan = _plan(planner_name, scene)
    down = np.tile([0.0, 0.0, -1.0], (plan.n_waypoints, 1))
    altitude = problem.mesh.first_hit(plan.poses[:, :3], down)[1]
    assert problem.limits.violations(plan.poses, altitude) == []


@pytest.mark.parametrize("planner_name, scene", CASES)
def test_check_hull_keeps_the_clearance_on_every_leg_and_turn(planner_name, scene):
    _known_failure(planner_name, scene, "hull_clearance")
    problem = _problem(scene)
    clearance = _hull_by_leg(planner_name, scene)
    assert clearance.size == _plan(planner_name, scene).n_waypoints > 0
    # the measurement may be a precision below the truth, never above it
    close = np.flatnonzero(clearance < problem.clearance_m - SWEEP_PRECISION_M)
    assert close.size == 0, (
        f"{close.size} legs bring the hull closer than {problem.clearance_m} m to the believed "
        f"mesh (legs {close[:10].tolist()}, closest {clearance.min():.3f} m)"
    )


@pytest.mark.parametrize("planner_name, scene", CASES)
def test_check_hull_keeps_the_clearance_at_every_waypoint(planner_name, scene):
    _known_failure(planner_name, scene, "waypoint_hull")
    problem = _problem(scene)
    plan = _plan(planner_name, scene)
    field = ClearanceField(problem.mesh)
    clearance = field.hull_clearance(TRI_TON.hull, plan.poses, cap_m=RECORD_CAP_M)
    close = np.flatnonzero(clearance < problem.clearance_m)
    assert close.size == 0, (
        f"the hull at way points {close[:10].tolist()} (at their yaws) is closer than "
        f"{problem.clearance_m} m to the believed mesh (closest {clearance.min():.3f} m)"
    )


@pytest.mark.parametrize("planner_name, scene", CASES)
def test_check_min_clearance_is_the_hull_sweep(planner_name, scene):
    _known_failure(planner_name, scene, "min_clearance")
    plan = _plan(planner_name, scene)
    measured = float(_hull_by_leg(planner_name, scene).min())
    # two lower bounds, each at most the precision below min(truth, cap)
    assert abs(plan.min_clearance_m - measured) <= SWEEP_PRECISION_M + 1e-9, (
        f"plan records {plan.min_clearance_m:.4f} m, the hull's sweep measures {measured:.4f} m"
    )


@pytest.mark.parametrize("planner_name, scene", CASES)
def test_check_each_view_visited_once(planner_name, scene):
    _known_failure(planner_name, scene, "visited_once")
    plan = _plan(planner_name, scene)
    poses = np.round(plan.poses, 9)
    assert len({tuple(p) for p in poses}) == plan.n_waypoints
    faces = np.concatenate([w.faces for w in plan.waypoints])
    assert faces.size == np.unique(faces).size, "two way points claim the same face"


@pytest.mark.parametrize("planner_name, scene", CASES)
def test_check_plan_cost_is_the_sum_over_legs(planner_name, scene):
    _known_failure(planner_name, scene, "cost_sum")
    problem = _problem(scene)
    plan = _plan(planner_name, scene)
    cost = plan_cost(plan, problem.W, TRI_TON)
    by_leg = sum(float(np.linalg.norm(np.diff(leg, axis=0), axis=1).sum()) for leg in plan.legs)
    assert cost.length_m == pytest.approx(by_leg)
    assert cost.length_m == pytest.approx(leg_lengths(plan).sum())
    assert cost.cost == pytest.approx(by_leg + problem.W * turn_angles(plan).sum())
    for i, leg in enumerate(plan.legs):
        end = plan.waypoints[i].position
        assert np.allclose(leg[-1], end), f"leg {i} does not end at way point {i}"


@pytest.mark.parametrize("planner_name, scene", CASES)
def test_check_same_seed_same_plan(planner_name, scene):
    _known_failure(planner_name, scene, "determinism")
    planner = planners.make(planner_name, **PLANNER_TEST_PARAMS.get(planner_name, {}))
    a = _plan(planner_name, scene)
    b = planner.plan(_problem(scene), seed=0)
    assert np.array_equal(a.poses, b.poses)
    assert [w.camera for w in a.waypoints] == [w.camera for w in b.waypoints]
    assert all(np.array_equal(x, y) for x, y in zip(a.legs, b.legs, strict=True))


@pytest.mark.parametrize("planner_name, scene", CASES)
def test_check_problem_is_not_mutated(planner_name, scene):
    _known_failure(planner_name, scene, "not_mutated")
    problem = _problem(scene)
    before = {
        "covered": problem.report.covered.copy(),
        "uncovered": problem.report.uncovered.copy(),
        "vertices": problem.mesh.vertices.copy(),
        "start": problem.start.copy(),
        "visibility": problem.report.visibility.copy(),
    }
    planner = planners.make(planner_name, **PLANNER_TEST_PARAMS.get(planner_name, {}))
    planner.plan(problem, seed=3)
    assert np.array_equal(before["covered"], problem.report.covered)
    assert np.array_equal(before["uncovered"], problem.report.uncovered)
    assert np.array_equal(before["vertices"], problem.mesh.vertices)
    assert np.array_equal(before["start"], problem.start)
    assert (before["visibility"] != problem.report.visibility).nnz == 0


@pytest.mark.parametrize("planner_name", PLANNER_NAMES)
def test_check_nothing_uncovered_gives_an_empty_plan(planner_name):
    _known_failure(planner_name, "tank", "empty")
    problem = _problem("tank")
    report = problem.report
    full = dataclasses.replace(
        report,
        covered=np.ones_like(report.covered),
        first_image=np.zeros_like(report.first_image),
        camera=np.zeros_like(report.camera),
        uncovered=np.zeros(0, np.int64),
        ratio=1.0,
    )
    empty_problem = dataclasses.replace(problem, report=full)
    planner = planners.make(planner_name, **PLANNER_TEST_PARAMS.get(planner_name, {}))
    plan = planner.plan(empty_problem, seed=0)
    assert plan.is_empty and plan.status == "empty"
    assert plan_cost(plan, problem.W).cost == 0.0
