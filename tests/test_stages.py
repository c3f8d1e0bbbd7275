"""Each stage protocol's own checks (planners.pipeline), run on every stage in its list: a new
stage is checked by adding it to the list of its role.

- a selection covers what it claims: valid distinct rows; with claims, each claimed face is
  covered by its row; a set cover covers every face some candidate covers;
- an ordering returns the selected rows once each (or, for one that also selects, rows that
  still cover every face the selection covered), fixed headings kept and free ones from the
  candidates' heading set;
- a transit's legs join the start and the way points in order, and keep the hull at the
  clearance from the believed mesh wherever the transit says the leg is free.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

import planners
from experiments import bench_plans
from planners.ordering import TOUR_STATUSES
from planners.pipeline import Budget, Pipeline, Recorder, Selection
from planners.stages import (
    CostBenefit,
    HeadingTour,
    OmplTransit,
    PaperCandidates,
    PaperOrder,
    PooledCandidates,
    Resampling,
    RichCandidates,
    Screening,
    SetCover,
    StraightTransit,
)
from replan.planning import PlanningProblem

CANDIDATES = {"paper": PaperCandidates(), "rich": RichCandidates(), "pooled": PooledCandidates()}
SELECTORS = {
    "screening": Screening(min_cover=6),
    "greedy": SetCover("greedy"),
    "ilp": SetCover("ilp", selection_time_limit_s=5.0),
    "ilp-budget": SetCover("ilp", view_budget=5, selection_time_limit_s=5.0),
    "cost-benefit": CostBenefit(min_cover=6, match_screening=False),
    "cost-benefit-match": CostBenefit(min_cover=6),
}
#: Orderings and the candidates they take (a heading tour needs the rich ones' free headings).
ORDERINGS = {
    "paper": (PaperOrder(), "paper"),
    "heading-3opt": (HeadingTour("3opt"), "rich"),
    "heading-ortools": (HeadingTour("ortools", ordering_solution_limit=20), "rich"),
    "resampling": (Resampling(ordering_solution_limit=20, drop_below=6), "rich"),
}
#: Orderings that may change which views are flown (they select as well), and how many faces
#: each view they drop may lose (what it alone covered).
SELECTING_ORDERINGS = {"resampling": 6}
TRANSITS = {"straight": StraightTransit(), "ompl": OmplTransit()}


@cache
def _problem() -> PlanningProblem:
    return bench_plans.problem("tank", time_limit_s=60.0)


@cache
def _groups():
    return planners.planner_class("paper").grouping.groups(_problem())


def _staged(name: str, run):
    """``run(budget, record)`` as the skeleton runs a stage: timed under ``name`` with a fresh
    budget; returns its result and the statistics it reported."""
    record = Recorder()
    with record.stage(name):
        out = run(Budget(_problem().time_limit_s), record)
    return out, record.stats[name]


@cache
def _candidates(kind: str):
    faces = np.concatenate(_groups())
    return _staged("viewpoints", lambda b, r: CANDIDATES[kind].candidates(_problem(), faces, b, r))[
        0
    ]


@cache
def _selection(selector: str, kind: str) -> Selection:
    stage, cands = SELECTORS[selector], _candidates(kind)
    return _staged("select", lambda b, r: stage.select(_problem(), cands, _groups(), b, r))[0]


@pytest.mark.parametrize("selector", SELECTORS)
def test_selection_rows_are_distinct_candidates_and_claims_are_covered(selector):
    cands = _candidates("paper")
    selection = _selection(selector, "paper")
    rows = selection.rows
    assert rows.size > 0
    assert np.unique(rows).size == rows.size
    assert rows.min() >= 0 and rows.max() < cands.n
    if selection.claims is not None:
        for group, claims in zip(selection.groups, selection.claims, strict=True):
            for row, faces in zip(group, claims, strict=True):
                assert np.isin(faces, cands.visibility[row].indices).all()


def test_cost_benefit_buys_every_view_worth_m_faces_and_no_other():
    """With no rate asked, no candidate left adds more than M faces, and each view chosen
    covers more than M of the faces asked."""
    cands, stage = _candidates("rich"), SELECTORS["cost-benefit"]
    rows = _selection("cost-benefit", "rich").rows
    faces = np.concatenate(_groups())
    V = cands.visibility[:, faces]  # noqa: N806
    covered = np.zeros(faces.size, bool)
    covered[V[rows].indices] = True
    left = np.asarray(V[:, ~covered].sum(axis=1)).ravel()
    assert left.max() <= stage.min_cover
    assert np.asarray(V[rows].sum(axis=1)).ravel().min() > stage.min_cover


@pytest.mark.parametrize("kind", ["paper", "pooled"])
def test_cost_benefit_images_at_least_what_the_screening_images(kind):
    """Matching the screening, it covers at least the area Algorithm 1 (same M) covers from
    the paper's candidates."""
    cands, areas = _candidates(kind), _problem().mesh.areas
    paper = _candidates("paper")
    screened = _selection("screening", "paper").rows
    target = areas[np.unique(paper.visibility[screened].indices)].sum()
    rows = _selection("cost-benefit-match", kind).rows
    assert areas[np.unique(cands.visibility[rows].indices)].sum() >= target * (1 - 1e-12)


@pytest.mark.parametrize("selector", ["greedy", "ilp"])
def test_set_cover_covers_every_face_a_candidate_covers(selector):
    cands = _candidates("paper")
    rows = _selection(selector, "paper").rows
    coverable = np.unique(cands.visibility.indices)
    covered = np.unique(cands.visibility[rows].indices)
    assert np.array_equal(covered, coverable)


def test_a_view_budget_bounds_the_selection():
    assert _selection("ilp-budget", "paper").rows.size <= SELECTORS["ilp-budget"].view_budget


@pytest.mark.parametrize("ordering", ORDERINGS)
def test_ordering_flies_the_selection_with_valid_headings(ordering):
    stage, kind = ORDERINGS[ordering]
    cands = _candidates(kind)
    selection = _selection("ilp", kind)
    tour, stats = _staged(
        "order", lambda b, r: stage.order(_problem(), cands, selection, None, b, r)
    )
    assert stats.get("status") in TOUR_STATUSES  # every ordering says how it stopped
    assert tour.rows.shape == tour.yaw.shape
    if ordering in SELECTING_ORDERINGS:
        assert np.unique(tour.rows).size == tour.rows.size
        before = np.unique(cands.visibility[selection.rows].indices)
        after = np.unique(cands.visibility[tour.rows].indices)
        lost = np.setdiff1d(before, after).size
        assert lost <= SELECTING_ORDERINGS[ordering] * stats.get("dropped", 0)
    else:
        assert sorted(tour.rows.tolist()) == sorted(selection.rows.tolist())
    free = cands.free_heading[tour.rows] if cands.free_heading is not None else None
    fixed = ~free if free is not None else np.ones(tour.rows.size, bool)
    assert np.allclose(tour.yaw[fixed], cands.poses[tour.rows[fixed], 3])
    if free is not None and free.any():
        gap = np.abs(np.angle(np.exp(1j * (tour.yaw[free][:, None] - cands.headings[None]))))
        assert gap.min(axis=1).max() < 1e-9


@pytest.mark.parametrize("transit", TRANSITS)
def test_transit_legs_join_the_way_points_and_keep_the_clearance(transit):
    problem = _problem()
    cands = _candidates("rich")
    rows = _selection("ilp", "rich").rows[:6]
    poses = cands.poses[rows]
    prepared = TRANSITS[transit].prepare(problem)
    poses = poses[prepared.admissible(poses)]
    assert poses.shape[0] >= 3
    legs, stats = _staged("transit", lambda b, r: prepared.legs(problem, poses, 0, b, r))
    assert len(legs.legs) == poses.shape[0] == legs.clearance.shape[0]
    ends = np.vstack([problem.start[:3], poses[:, :3]])
    for i, leg in enumerate(legs.legs):
        assert np.allclose(leg[0], ends[i]) and np.allclose(leg[-1], ends[i + 1])
    if stats.get("status") != "failed":
        assert (legs.clearance >= problem.clearance_m - 1e-9).all()


def test_every_registered_pipeline_uses_only_listed_stages():
    """A stage added to a planner but to none of the lists above would go unchecked."""
    listed = {type(s) for s in [*CANDIDATES.values(), *SELECTORS.values(), *TRANSITS.values()]}
    listed |= {type(s) for s, _ in ORDERINGS.values()}
    for name in planners.available():
        planner = planners.planner_class(name)
        if isinstance(planner, Pipeline):
            for role, stage in planner.stages().items():
                if role not in ("grouping", "refinement"):
                    assert type(stage) in listed, f"{name}: {role} {type(stage).__name__}"


def test_make_routes_each_parameter_to_the_stage_that_owns_it():
    planner = planners.make("ilp+ortools", view_budget=7, ordering_solution_limit=3)
    assert planner.selection.view_budget == 7
    assert planner.ordering.ordering_solution_limit == 3
    assert planner.params.view_budget == 7
    with pytest.raises(KeyError, match="no parameter 'method'"):
        planners.make("ilp+ortools", method="greedy")
    with pytest.raises(ValueError, match=r"view_budget=0 must be None or an integer in \[1, "):
        planners.make("ilp+ortools", view_budget=0)


def test_budget_caps_every_stage_limit_and_a_child_never_outlives_its_parent():
    budget = Budget(0.5)
    assert budget.seconds(10.0) <= 0.5
    assert budget.seconds(0.1) == pytest.approx(0.1)
    assert 0 < budget.seconds(None) <= 0.5
    half = budget.child(0.5)
    assert half.deadline <= budget.deadline and half.time_limit_s <= 0.25
    assert budget.child(limit_s=0.1).time_limit_s == pytest.approx(0.1)
    kept = budget.child(reserve_s=0.2)
    assert kept.deadline <= budget.deadline - 0.2 + 1e-9
    # a child of a spent budget still gives a library its first answer, and is spent at once
    spent = Budget(1e-9)
    assert spent.child().time_limit_s == pytest.approx(1e-3) and spent.seconds() == 1e-3
    with pytest.raises(ValueError, match="time_limit_s must be positive"):
        Budget(0.0)
    with pytest.raises(ValueError, match=r"share must be in \(0, 1\]; got 1.5"):
        budget.child(1.5)


def test_a_seed_budget_widens_the_spacing_until_it_holds():
    from planners.viewpoints import seed_faces, seed_faces_at_most

    mesh, faces = _problem().mesh, np.concatenate(_groups())
    free, spacing = seed_faces_at_most(mesh, faces, 0.1, None)
    assert spacing == 0.1 and np.array_equal(free, seed_faces(mesh, faces, 0.1))
    cap = free.size // 5
    seeds, spacing = seed_faces_at_most(mesh, faces, 0.1, cap)
    assert 0 < seeds.size <= cap and spacing > 0.1
    assert np.array_equal(seeds, seed_faces(mesh, faces, spacing))
    # a budget that holds already changes nothing
    assert seed_faces_at_most(mesh, faces, 0.1, free.size)[1] == 0.1


def test_screening_s_groups_equal_selecting_each_group_s_rows_and_columns():
    from types import SimpleNamespace

    import scipy.sparse as sp

    from planners.stages import _per_group

    rng = np.random.default_rng(2)
    n_faces, n_cands = 600, 400
    faces = rng.permutation(n_faces)[:500]  # 100 faces in no group
    groups = [np.sort(g) if i % 2 else g for i, g in enumerate(np.array_split(faces, 30))]
    vis = sp.random(n_cands, n_faces, density=0.03, random_state=3, format="csr").astype(bool)
    cands = SimpleNamespace(target_face=rng.integers(0, n_faces, n_cands), visibility=vis)
    got = list(_per_group(cands, groups, n_faces))
    want = []
    for g in groups:
        rows = np.flatnonzero(np.isin(cands.target_face, g))
        if rows.size:
            want.append((g, rows, vis[rows][:, g]))
    assert len(got) == len(want) > 20
    for (g0, r0, s0), (g1, r1, s1) in zip(want, got, strict=True):
        assert g0 is g1 and np.array_equal(r0, r1)
        assert s0.shape == s1.shape and (s0 != s1).nnz == 0
    with pytest.raises(ValueError, match="must not share faces"):
        list(_per_group(cands, [groups[0], groups[0][:3]], n_faces))


def test_a_way_point_two_legs_in_turn_cannot_leave_is_dropped_itself():
    from types import SimpleNamespace

    from planners.pipeline import repair_drops

    points = [SimpleNamespace(pose=np.array([float(i), 0.0, 0.0, 0.0])) for i in range(5)]
    left_once: set[bytes] = set()
    # round 1: the legs into way points 0 (from the start) and 2 are too close: they go
    short = np.array([True, False, True, False, False])
    np.testing.assert_array_equal(repair_drops(points, short, left_once), short)
    assert left_once == {points[1].pose.tobytes()}  # the start is never a departure dropped
    # round 2 (way points 1, 3, 4 left): the leg from 1 to 3 is too close again: 1 goes
    kept = [points[1], points[3], points[4]]
    drop = repair_drops(kept, np.array([False, True, False]), left_once)
    np.testing.assert_array_equal(drop, [True, False, False])
    # the leg from the start is too close in every round: its way point goes, never the start
    np.testing.assert_array_equal(
        repair_drops(kept[1:], np.array([True, False]), left_once), [True, False]
    )


def test_a_pipeline_whose_stages_do_not_compose_is_refused_when_it_is_made():
    from planners.stages import CostBenefit, OmplTransit, PooledCandidates, Resampling

    with pytest.raises(
        ValueError,
        match=r"pipeline 'bad': Resampling tours on straight legs, but OmplTransit routes around",
    ):
        Pipeline("bad", PooledCandidates(), CostBenefit(), Resampling(), OmplTransit())
    good = planners.make("cost-benefit+resample")
    assert good.transit.routes_around is False  # the registered one composes


def test_chunks_take_the_first_slice_always_and_the_next_while_the_budget_lasts():
    from planners.budget import chunks

    assert list(chunks(10, 4)) == [slice(0, 4), slice(4, 8), slice(8, 10)]
    asked = []
    assert list(chunks(10, 4, lambda: asked.append(1) or len(asked) > 1)) == [
        slice(0, 4),
        slice(4, 8),
    ]
    assert list(chunks(10, 4, lambda: True)) == [slice(0, 4)]
    assert list(chunks(0, 4, lambda: True)) == []
