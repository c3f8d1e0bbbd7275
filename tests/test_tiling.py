"""Planning in tiles (planners.tiling): the joined plan meets the invariants of an untiled plan,
covers what its tiles' plans cover, is deterministic for any number of workers, reports the
worst of its tiles' statuses, and a tile larger than the site changes nothing."""

from __future__ import annotations

import dataclasses
from functools import cache

import numpy as np
import pytest

import planners
from experiments import bench_plans, cli
from planners.tiling import (
    MIN_TILE_S,
    TiledPlan,
    make_tiles,
    plan_in_tiles,
    plan_tiles,
    restricted_report,
    spans_tiles,
    tile_shares,
    tile_time_limits,
    worst_status,
)
from planners.transit import RECORD_CAP_M
from replan.clearance import ClearanceField, leg_sequence
from replan.coverage import evaluate
from replan.images import Image
from replan.planning import Plan
from replan.validation import ParameterError
from replan.vehicle import TRI_TON

#: Tiles of 4 m cut the 12 m x 6.8 m tank into 3 x 2.
TILE_M = 4.0
#: The invariant suite's hull sweep: first spacing and precision.
SWEEP_STEP_M = 0.05
SWEEP_PRECISION_M = 0.02
PARAMS = bench_plans.PARAMS["paper"]


@cache
def _problem():
    return bench_plans.problem("tank")


def _paper(**params):
    return planners.make("paper", **PARAMS, **params)


@cache
def _tiled(workers: int = 1, seed: int = 0) -> TiledPlan:
    return plan_tiles(_paper(), _problem(), seed, TILE_M, workers=workers)


def _covered(plans: list[Plan]) -> np.ndarray:
    """(F,) bool: faces of the believed mesh the plans' views cover (one image per way point,
    the shared evaluator), the survey's images aside."""
    problem = _problem()
    images = [
        Image(w.camera, w.pose, time_s=float(i))
        for i, w in enumerate(w for p in plans for w in p.waypoints)
    ]
    return evaluate(problem.mesh, images, TRI_TON, problem.report.criteria).covered


def test_the_tank_is_cut_into_several_tiles_each_face_in_one():
    problem, tiled = _problem(), _tiled()
    assert spans_tiles(problem, TILE_M)
    assert len(tiled.tiles) == 6
    faces = np.concatenate([t.faces for t in tiled.tiles])
    assert faces.size == np.unique(faces).size
    assert set(faces) <= set(problem.uncovered)
    lim = problem.limits
    for tile in tiled.tiles:
        # in its square, or beyond the site's area at its edge
        x, y = problem.mesh.centres[tile.faces, :2].T
        x0, x1, y0, y1 = tile.bounds
        assert x1 - x0 == pytest.approx(TILE_M) and y1 - y0 == pytest.approx(TILE_M)
        assert (((x >= x0) | (x0 == lim.x_min_m)) & ((x < x1) | (x1 >= lim.x_max_m))).all()
        assert (((y >= y0) | (y0 == lim.y_min_m)) & ((y < y1) | (y1 >= lim.y_max_m))).all()
    assert {t.cell for t in tiled.tiles} == {(i, j) for i in range(3) for j in range(2)}
    assert np.array_equal(tiled.tiles[0].entry, problem.start)
    for tile in tiled.tiles[1:]:  # on the border of its square
        x0, x1, y0, y1 = tile.bounds
        x, y = tile.entry[:2]
        assert min(abs(x - x0), abs(x - x1), abs(y - y0), abs(y - y1)) < 1e-9
    nearest = np.argmin([np.linalg.norm(t.centre - problem.start[:2]) for t in tiled.tiles])
    assert nearest == 0


def test_tiled_plan_passes_the_problems_checks():
    problem, tiled = _problem(), _tiled()
    plan = tiled.plan
    problem.check_plan(plan)
    assert plan.status == "ok" and plan.planner == "paper"
    assert plan.n_waypoints == sum(p.n_waypoints for p in tiled.plans) > 0
    assert "planned in 6 tiles of 4 m" in plan.notes[0]
    faces = np.concatenate([w.faces for w in plan.waypoints])
    assert faces.size == np.unique(faces).size, "two way points claim the same face"
    assert not problem.report.covered[faces].any()
    down = np.tile([0.0, 0.0, -1.0], (plan.n_waypoints, 1))
    altitude = problem.mesh.first_hit(plan.poses[:, :3], down)[1]
    assert problem.limits.violations(plan.poses, altitude) == []
    for stage in ("viewpoints", "select", "order", "transit"):
        tiles_s = sum(p.stats[stage]["time_s"] for p in tiled.plans)
        assert plan.stage_times_s[stage] == pytest.approx(tiles_s)
    assert plan.stats["tile"]["tiles"] == 6


def test_tiled_plan_covers_every_face_its_tiles_cover():
    tiled = _tiled()
    union = _covered(list(tiled.plans))
    joined = _covered([tiled.plan])
    assert union.sum() > 0
    assert np.all(joined[union]), f"{int((union & ~joined).sum())} faces lost in the join"


def test_tiled_legs_keep_the_hull_clearance_as_untiled_plans_do():
    problem, plan = _problem(), _tiled().plan
    poses, leg = leg_sequence(plan.start, plan.legs, plan.poses[:, 3])
    moves = ClearanceField(problem.mesh).sweep_clearance(
        TRI_TON.hull, poses, step_m=SWEEP_STEP_M, precision_m=SWEEP_PRECISION_M, cap_m=RECORD_CAP_M
    )
    by_leg = np.full(plan.n_waypoints, RECORD_CAP_M)
    np.minimum.at(by_leg, leg, moves)
    close = np.flatnonzero(by_leg < problem.clearance_m - SWEEP_PRECISION_M)
    assert close.size == 0, f"legs {close.tolist()} bring the hull too close"
    assert abs(plan.min_clearance_m - by_leg.min()) <= SWEEP_PRECISION_M + 1e-9
    assert plan.stats["join"]["legs"] == plan.n_waypoints


def test_tiled_plan_is_deterministic_and_the_same_on_two_workers():
    one = _tiled()
    again = plan_tiles(_paper(), _problem(), 0, TILE_M, workers=1)
    two = _tiled(workers=2)
    assert bench_plans.digest(again.plan) == bench_plans.digest(one.plan)
    assert bench_plans.digest(two.plan) == bench_plans.digest(one.plan)
    assert [t.seed for t in two.tiles] == [t.seed for t in one.tiles]
    assert two.tile_time_limits_s == pytest.approx(2 * one.tile_time_limits_s, rel=0.2)


def test_tiles_share_the_budget_by_their_faces():
    tiles = _tiled().tiles
    faces = np.array([t.faces.size for t in tiles])
    one = tile_time_limits(tiles, 9.0, 1)
    assert one.sum() == pytest.approx(9.0)
    assert one == pytest.approx(9.0 * faces / faces.sum())
    assert tile_time_limits(tiles, 9.0, 2) == pytest.approx(2 * one)
    assert np.all(tile_time_limits(tiles, 9.0, 64) == 9.0)  # never more than the phase
    assert tile_time_limits((), 9.0, 1).shape == (0,)


def test_a_tile_gets_what_the_tiles_before_it_left_unused():
    from planners.tiling import _TileTask

    tiles = _tiled().tiles
    assert len(tiles) >= 3
    faces = np.array([t.faces.size for t in tiles], np.float64)
    limits, shares = tile_time_limits(tiles, 9.0, 1), tile_shares(tiles, 1)
    assert shares[0] == pytest.approx(faces[0] / faces.sum()) and shares[-1] == 1.0
    assert tile_shares(tiles, 2)[-2:].tolist() == [1.0, 1.0]
    tasks = [
        _TileTask(t, float(s), 100.0 + 9.0, float(f))
        for t, s, f in zip(tiles, limits, shares, strict=True)
    ]
    assert tasks[0].limit_s(100.0) == pytest.approx(limits[0])  # on time: its own budget
    # the tiles before the last left 5 s: it gets them all, never past the deadline
    assert tasks[-1].limit_s(104.0) == pytest.approx(5.0) and limits[-1] < 5.0
    assert tasks[1].limit_s(100.0 + limits[0] - 2.0) == pytest.approx(
        max(limits[1], shares[1] * (9.0 - limits[0] + 2.0))
    )
    assert tasks[1].limit_s(100.0 + 8.9) == pytest.approx(0.1)  # 0.1 s left: no more
    assert tasks[1].limit_s(200.0) == MIN_TILE_S  # past the deadline: the floor


def test_status_is_time_limit_when_a_tile_stops_at_its_limit():
    problem = dataclasses.replace(_problem(), time_limit_s=0.05)
    tiled = plan_tiles(_paper(), problem, 0, TILE_M)
    assert "time_limit" in {p.status for p in tiled.plans}
    assert tiled.plan.status == "time_limit"


@pytest.mark.parametrize(
    ("statuses", "worst"),
    [
        (("ok", "time_limit", "empty"), "time_limit"),
        (("time_limit", "infeasible", "ok"), "infeasible"),
        (("infeasible", "failed"), "failed"),
        (("optimal", "empty", "optimal"), "optimal"),
        (("optimal", "ok"), "ok"),
        (("empty", "empty"), "empty"),
    ],
)
def test_worst_status_of_the_tiles(statuses, worst):
    assert worst_status(statuses) == worst


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"tile_m": 4.0}, r"Grouping: tile_m=4.0 must be None or a number in \[5, 10000\]"),
        ({"tile_m": float("nan")}, r"Grouping: tile_m=nan must be None or a number"),
        ({"tile_m": "25"}, r"Grouping: tile_m='25' must be None or a number"),
        ({"tile_workers": 0}, r"Grouping: tile_workers=0 must be an integer in \[1, 64\]"),
        ({"tile_workers": 2.5}, r"Grouping: tile_workers=2.5 must be an integer"),
    ],
)
def test_bad_tiling_parameters_give_the_validation_error(params, message):
    with pytest.raises(ParameterError, match=message):
        planners.make("paper", **params)


def test_tiling_parameters_parse_from_the_command_line():
    assert cli._params(["tile_m=25", "tile_workers=2"], "paper") == {
        "tile_m": 25.0,
        "tile_workers": 2,
    }
    assert cli._params(["tile_m=none"], "ilp+ortools") == {"tile_m": None}
    with pytest.raises(ParameterError, match=r"planner 'paper': tile_m='3' must be None or a"):
        cli._params(["tile_m=3"], "paper")
    with pytest.raises(ParameterError, match=r"plan_in_tiles: tile_m=0 must be a number in"):
        plan_in_tiles(_paper(), _problem(), 0, 0)
    with pytest.raises(ParameterError, match=r"plan_in_tiles: workers=0 must be an integer"):
        plan_in_tiles(_paper(), _problem(), 0, TILE_M, workers=0)
    with pytest.raises(TypeError, match="executor must be None or a distributed Client"):
        plan_in_tiles(_paper(), _problem(), 0, TILE_M, executor="serial")


def test_a_tile_larger_than_the_site_gives_exactly_the_untiled_plan():
    problem = _problem()
    assert not spans_tiles(problem, 1000.0)
    whole = _paper().plan(problem, seed=0)
    big = _paper(tile_m=1000.0).plan(problem, seed=0)
    assert bench_plans.digest(big) == bench_plans.digest(whole)
    assert big.status == whole.status and big.params["tile_m"] == 1000.0


def test_the_pipeline_option_plans_in_tiles():
    problem = _problem()
    option = _paper(tile_m=5.0).plan(problem, seed=0)
    direct = plan_in_tiles(_paper(), problem, 0, 5.0)
    assert bench_plans.digest(option) == bench_plans.digest(direct)
    assert option.notes[0].startswith("planned in 6 tiles of 5 m")


def test_a_restricted_report_shares_the_evaluation_and_plans_only_its_faces():
    report = _problem().report
    faces = report.uncovered[::7]
    tile = restricted_report(report, faces)
    assert np.array_equal(tile.uncovered, faces)
    assert tile.visibility is report.visibility and tile.covered is report.covered
    covered = np.flatnonzero(report.covered)[:3]
    with pytest.raises(ValueError, match=r"3 faces are covered already"):
        restricted_report(report, covered)


def test_no_faces_no_tiles():
    assert make_tiles(_problem(), np.zeros(0, np.int64), TILE_M, 0) == ()


def test_tiles_on_a_dask_cluster_plan_as_in_this_process():
    distributed = pytest.importorskip("distributed")
    with distributed.Client(
        processes=False, n_workers=1, threads_per_worker=1, dashboard_address=None
    ) as client:
        on_dask = plan_tiles(_paper(), _problem(), 0, TILE_M, executor=client)
    assert bench_plans.digest(on_dask.plan) == bench_plans.digest(_tiled().plan)


def test_a_tile_plans_on_the_part_of_the_mesh_within_its_margin_numbered_as_the_site():
    from planners.tiling import tile_margin_m, tile_problem

    problem = _problem()
    tiles = make_tiles(problem, problem.uncovered, TILE_M, 0)
    tile = tiles[0]
    sub, keep = tile_problem(problem, tile, 5.0)
    site = problem.mesh
    np.testing.assert_array_equal(sub.mesh.triangles, site.triangles[keep])
    margin = tile_margin_m(problem)
    c = site.centres
    own = c[tile.faces]
    x0, x1 = min(tile.bounds[0], own[:, 0].min()), max(tile.bounds[1], own[:, 0].max())
    y0, y1 = min(tile.bounds[2], own[:, 1].min()), max(tile.bounds[3], own[:, 1].max())
    inside = (c[:, 0] >= x0 - margin) & (c[:, 0] <= x1 + margin)
    inside &= (c[:, 1] >= y0 - margin) & (c[:, 1] <= y1 + margin)
    assert np.array_equal(np.flatnonzero(inside), keep) and keep.size < site.n_faces
    assert np.array_equal(keep[sub.report.uncovered], tile.faces)
    assert np.array_equal(sub.report.covered, problem.report.covered[keep])
    assert (sub.report.visibility != problem.report.visibility[:, keep]).nnz == 0
    assert sub.time_limit_s == 5.0 and np.array_equal(sub.start, tile.entry)
    # the tiles' way points name the site's faces, each tile's own (paper claims its groups')
    tiled = _tiled()
    for t, plan in zip(tiled.tiles, tiled.plans, strict=True):
        for w in plan.waypoints:
            assert np.isin(w.faces, t.faces).all()
