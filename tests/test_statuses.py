"""Honest plan statuses: a start inside the terrain, a leg through the believed mesh, faces left
that nothing can reach, and a solver stopped early are never reported as ``ok``; a way point
reached only closer than the clearance is dropped."""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import numpy as np
import pytest
from test_stages import _problem

import planners
from planners.pipeline import Legs, Pipeline
from planners.stages import StraightTransit
from planners.transit import HULL_PRECISION_M
from replan.validation import Real, RealTuple


def _inside_start():
    problem = _problem()
    x, y = problem.start[:2]
    surface = problem.mesh.below(np.array([[x, y, 100.0]]))[1][0]
    z = 100.0 - surface - 0.5  # half a metre beneath the believed surface
    return dataclasses.replace(problem, start=np.array([x, y, z, problem.start[3]]))


@pytest.mark.parametrize("name", planners.available())
def test_a_start_beneath_the_seabed_is_infeasible_for_every_planner(name):
    plan = planners.make(name).plan(_inside_start())
    assert plan.status == "infeasible"
    assert plan.is_empty
    assert any("beneath the believed mesh" in note for note in plan.notes)


@dataclasses.dataclass(frozen=True)
class _ThroughTheMesh(StraightTransit):
    """Straight transit that reports its first leg through the mesh (clearance -0.1 m)."""

    def legs(self, problem, poses, seed, budget, record, known=None, found=None):
        legs = super().legs(problem, poses, seed, budget, record, known, found)
        clearance = legs.clearance.copy()
        clearance[0] = -0.1
        return Legs(legs.legs, clearance)


def test_a_leg_through_the_believed_mesh_makes_the_plan_infeasible():
    paper = planners.planner_class("paper")
    bad = dataclasses.replace(paper, transit=_ThroughTheMesh()).with_params({"min_cover": 6})
    plan = bad.plan(_problem())
    assert isinstance(bad, Pipeline)
    assert plan.status == "infeasible" and not plan.is_empty
    assert any("legs [0] pass through the believed mesh" in note for note in plan.notes)


@dataclasses.dataclass(frozen=True)
class _CloseToOne(StraightTransit):
    """Straight transit that reaches the way point at ``bad`` only with the hull ``at_m`` from
    the mesh (negative: through it)."""

    bad: tuple = ()
    at_m: float = -0.1

    _constraints: ClassVar = StraightTransit._constraints | {
        "bad": RealTuple(Real(), 0, 3),
        "at_m": Real(),
    }

    def legs(self, problem, poses, seed, budget, record, known=None, found=None):
        legs = super().legs(problem, poses, seed, budget, record, known, found)
        hit = np.all(np.isclose(poses[:, :3], self.bad), axis=1)
        return Legs(legs.legs, np.where(hit, self.at_m, legs.clearance))


@pytest.mark.parametrize("fraction", [-0.1, 0.0, 0.5])
def test_a_way_point_reached_only_closer_than_the_clearance_is_dropped(fraction):
    """Through the mesh, touching it, or at half the clearance: the way point goes."""
    paper = planners.make("paper", min_cover=6)
    problem = _problem()
    good = paper.plan(problem)
    bad = tuple(good.poses[2, :3])
    transit = _CloseToOne(bad=bad, at_m=fraction * problem.clearance_m)
    plan = dataclasses.replace(paper, transit=transit).plan(problem)
    assert plan.status == "ok" and plan.n_waypoints == good.n_waypoints - 1
    assert not np.all(np.isclose(plan.poses[:, :3], bad), axis=1).any()
    assert plan.stats["transit"]["dropped"] == 1
    assert any("1 way points dropped" in note for note in plan.notes)
    assert plan.min_clearance_m >= problem.clearance_m - HULL_PRECISION_M


def test_a_leg_within_the_measurement_precision_of_the_clearance_is_kept():
    """A recorded clearance is at most HULL_PRECISION_M below the truth: a leg recorded less
    than that below the clearance may keep it, and is flown (and not called too close)."""
    paper = planners.make("paper", min_cover=6)
    problem = _problem()
    good = paper.plan(problem)
    bad = tuple(good.poses[2, :3])
    at_m = problem.clearance_m - 0.5 * HULL_PRECISION_M
    plan = dataclasses.replace(paper, transit=_CloseToOne(bad=bad, at_m=at_m)).plan(problem)
    assert plan.n_waypoints == good.n_waypoints
    assert plan.min_clearance_m == pytest.approx(min(at_m, good.min_clearance_m))
    assert "dropped" not in plan.stats["transit"]
    assert plan.stats["transit"]["legs_too_close"] == 0


@pytest.mark.parametrize("name", planners.available())
def test_a_planner_stopped_by_a_tiny_budget_reports_time_limit_and_keeps_the_clearance(name):
    """Every stage of every planner obeys the one budget: spent at once, each returns what it
    has (the plan may be empty), says time_limit, and leaves no leg too close."""
    problem = dataclasses.replace(_problem(), time_limit_s=0.001)
    plan = planners.make(name).plan(problem)
    assert plan.status == "time_limit", plan.summary()
    assert plan.stats.get("transit", {}).get("legs_too_close", 0) == 0
    assert plan.is_empty or plan.min_clearance_m >= problem.clearance_m - HULL_PRECISION_M


def test_straight_transit_stops_lifting_when_the_budget_is_spent():
    from experiments import bench_plans
    from planners.pipeline import Budget, Recorder
    from planners.transit import avoiding_legs

    problem = bench_plans.problem("vents-truth")
    poses = planners.make("paper", min_cover=6).plan(problem).poses
    lifted, _, stopped = avoiding_legs(problem, poses, 0.05)
    assert not stopped
    assert sum(leg.shape[0] > 2 for leg in lifted) > 0  # the chimneys need lifts
    straight, clearance, stopped = avoiding_legs(problem, poses, 0.05, stop=lambda: True)
    assert stopped
    assert all(leg.shape[0] == 2 for leg in straight)
    # through the stage: a spent budget is reported as such, not as a plan that kept going
    record = Recorder()
    with record.stage("transit"):
        legs = StraightTransit().legs(problem, poses, 0, Budget(1e-6), record)
    assert record.stats["transit"]["status"] == "time_limit"
    assert all(leg.shape[0] == 2 for leg in legs.legs)
    assert (legs.clearance < problem.clearance_m).sum() == (clearance < problem.clearance_m).sum()


#: The way points :class:`_OneAtATime` reaches too close (the tour's first six, set by its
#: first call), and whether its transit has run (the budget is spent from then on).
_CHAIN: list = []


@dataclasses.dataclass(frozen=True)
class _OneAtATime(StraightTransit):
    """Straight transit that reaches the first of the chain's way points still in the plan
    through the mesh: one is dropped per repair round, more rounds than MAX_REPAIRS."""

    def legs(self, problem, poses, seed, budget, record, known=None, found=None):
        legs = super().legs(problem, poses, seed, budget, record, known, found)
        if not _CHAIN:
            _CHAIN.extend(tuple(p) for p in poses[:6, :3])
        hit = np.array([tuple(p) in _CHAIN for p in poses[:, :3]])
        first = np.zeros(len(poses), bool)
        first[np.flatnonzero(hit)[:1]] = True
        return Legs(legs.legs, np.where(first, -0.1, legs.clearance))


@pytest.mark.parametrize("spent", [False, True])
def test_repairs_go_on_while_the_budget_lasts_and_then_the_plan_ends_before_a_leg_too_close(
    spent, monkeypatch
):
    """While the budget lasts, repair rounds drop the way points reached too close, one round
    each here, until every leg keeps the clearance; once it is spent, the plan ends before its
    first leg too close, at once: no leg too close is ever left, and the status says why."""
    from planners import pipeline

    _CHAIN.clear()
    if spent:  # from the transit's first call on
        monkeypatch.setattr(pipeline.Budget, "spent", lambda self: bool(_CHAIN))
    paper = planners.make("paper", min_cover=6)
    given = paper.plan(_problem())
    _CHAIN.clear()
    plan = dataclasses.replace(paper, transit=_OneAtATime()).plan(_problem())
    assert plan.stats["transit"]["legs_too_close"] == 0
    if spent:  # the chain starts at the first way point: nothing is left to fly
        assert plan.is_empty and plan.status == "time_limit"
        assert plan.stats["transit"]["dropped"] == given.n_waypoints
    else:
        assert plan.stats["transit"]["dropped"] == len(_CHAIN) == 6
        assert plan.n_waypoints == given.n_waypoints - 6 and plan.status == given.status
        assert plan.min_clearance_m >= _problem().clearance_m - HULL_PRECISION_M
