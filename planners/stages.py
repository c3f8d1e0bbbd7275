"""The stages planners are composed of, one small frozen dataclass each (its fields are its
parameters); the protocols they implement are in :mod:`planners.pipeline`.

- candidates: :class:`PaperCandidates` (eq. 1-5, one per face), :class:`RichCandidates`
  (several distances and headings per seed face);
- selection: :class:`Screening` (Algorithm 1, per group), :class:`SetCover` (greedy or HiGHS;
  maximum coverage under a view budget);
- ordering: :class:`PaperOrder` (nearest neighbour per group, groups by start point, 3-opt),
  :class:`HeadingTour` (free headings as copies; OR-Tools or 3-opt), :class:`Resampling`
  (a heading tour alternated with view-point resampling);
- transit: :class:`StraightTransit` (straight legs, lifted where too close),
  :class:`OmplTransit` (collision-free legs in the free space);
- refinement: :class:`ConvexRefinement` (cvxpy).

Heavy solvers (OR-Tools, HiGHS, OMPL, cvxpy) are imported by the functions that call them, so a
planner that does not use one never imports it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import scipy.sparse as sp

from planners.costaware import insertion_greedy, path_cost, resample
from planners.ordering import (
    nearest_neighbour,
    order_views,
    order_views_with_headings,
)
from planners.pipeline import Budget, Legs, Recorder, Selection, Tour, search_budget
from planners.selection import max_coverage, screen_views, set_cover
from planners.transit import avoiding_legs, legs_clearance
from planners.viewpoints import ViewCandidates, paper_viewpoints, pooled, rich_viewpoints
from replan.cost import pairwise_cost
from replan.planning import Plan, PlanningProblem
from replan.validation import Boolean, Integer, Options, ParameterError, Real, RealTuple, validate

__all__ = [
    "PaperCandidates",
    "RichCandidates",
    "PooledCandidates",
    "Screening",
    "SetCover",
    "CostBenefit",
    "PaperOrder",
    "HeadingTour",
    "Resampling",
    "StraightTransit",
    "OmplTransit",
    "ConvexRefinement",
]


# -- the parameters' declarations (replan.validation), one per parameter -------------------------
#: A stage's own time limit: positive, at most a day (the planning budget caps it anyway).
TIME_LIMIT_S = Real(0.0, 86_400.0, closed="right")
OPTIONAL_TIME_LIMIT_S = Real(0.0, 86_400.0, closed="right", none=True)
#: A solver's solution count limit.
SOLUTION_LIMIT = Integer(1, 1_000_000, none=True)
#: How far from its face a view point may be, metres (and below the criteria's d_max_m, checked
#: when the problem is known: :func:`_within_reach`).
VIEW_DISTANCE_M = Real(0.0, 100.0, closed="neither")
#: The clearance check's first spacing: below 1 mm the hull's placements per leg (and memory)
#: grow without bound (1e-9 asked for 426 GiB).
LEG_CHECK_STEP_M = Real(1e-3, 10.0)


def _noted_if_stopped(cands: ViewCandidates, record: Recorder, what: str) -> ViewCandidates:
    """Note (and give the stage the status ``time_limit``) when the candidates stopped at the
    planning budget: their cost grows with the faces each view sees, so a fine mesh stops."""
    if cands.stopped:
        record.note(f"view points stopped at the planning budget: {what}")
        record.report(status="time_limit")
    return cands


def _within_reach(owner: object, name: str, distances, criteria) -> None:
    """View distances must be below the criteria's d_max_m: no face is covered from farther."""
    d_max = float(criteria.d_max_m)
    far = [float(d) for d in np.atleast_1d(distances) if d >= d_max]
    if far:
        raise ParameterError(
            name,
            getattr(owner, name),
            f"below the criteria's d_max_m={d_max:g} (no face is covered from farther)",
            type(owner).__name__,
        )


# -- candidates -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class PaperCandidates:
    """The paper's view points (section IV-B): one per face at distance D with the face at the
    image centre, downward camera first (:func:`planners.viewpoints.paper_viewpoints`).

    Attributes
    ----------
    view_distance_m : float
        D.
    enforce_limits : bool
        Drop view points outside the vehicle's limits or whose hull comes closer than the
        clearance to the mesh. The paper did not; its way points were clipped when flown.
    """

    view_distance_m: float = 2.0
    enforce_limits: bool = True

    _constraints: ClassVar = {"view_distance_m": VIEW_DISTANCE_M, "enforce_limits": Boolean()}

    def __post_init__(self) -> None:
        validate(self)

    def check_reach(self, criteria) -> None:
        """``ParameterError`` unless D is below the criteria's d_max_m (a mission asks before
        its survey)."""
        _within_reach(self, "view_distance_m", self.view_distance_m, criteria)

    def candidates(self, problem, faces, budget: Budget, record: Recorder) -> ViewCandidates:
        self.check_reach(problem.criteria)
        cands = paper_viewpoints(
            problem, faces, self.view_distance_m, self.enforce_limits, stop=budget.spent
        )
        return _noted_if_stopped(cands, record, "the faces not yet examined got none")


@dataclass(frozen=True)
class RichCandidates:
    """Several flyable view points per seed face (:func:`planners.viewpoints.rich_viewpoints`).

    Attributes
    ----------
    view_distances_m : tuple of float
        Distances D of the candidates from their seed face.
    heading_offsets_deg : tuple of float
        Forward-camera candidates face against the face normal turned by each offset.
    seed_spacing_m : float
        One seed face per cube of this side among the uncovered faces.
    n_free_headings : int
        K: a downward view's heading is one of :func:`replan.geometry.free_headings` (K); its
        faces hold at all K, and the ordering chooses among the same K.
    max_seeds : int
        At most this many seed faces: on a site whose uncovered area would give more at
        ``seed_spacing_m`` the spacing grows (:func:`planners.viewpoints.seed_faces_at_most`;
        each seed's candidates cost hull and visibility checks). The default binds on field100
        (94 k seeds at 0.25 m, 11.9 k at 0.94 m), not on field50 (8.3 k), never on the
        tank-size terrains (their whole 82 m2 holds about 1.3 k squares of 0.25 m).
    """

    view_distances_m: tuple[float, ...] = (1.5, 2.0, 2.5)
    heading_offsets_deg: tuple[float, ...] = (-30.0, 0.0, 30.0)
    seed_spacing_m: float = 0.25
    n_free_headings: int = 4
    max_seeds: int = 12_000

    _constraints: ClassVar = {
        # each distance gives a candidate per seed face and offset: a few, not hundreds
        "view_distances_m": RealTuple(VIEW_DISTANCE_M, 1, 16),
        "heading_offsets_deg": RealTuple(Real(-180.0, 180.0), 1, 36),
        # one seed per cube of this side: below 1 cm every face is a seed anyway
        "seed_spacing_m": Real(0.01, 100.0),
        # the orderings hold K copies of each free view
        "n_free_headings": Integer(1, 16),
        "max_seeds": Integer(1, 10_000_000),
    }

    def __post_init__(self) -> None:
        validate(self)

    def check_reach(self, criteria) -> None:
        """``ParameterError`` unless every distance is below the criteria's d_max_m."""
        _within_reach(self, "view_distances_m", self.view_distances_m, criteria)

    def candidates(self, problem, faces, budget: Budget, record: Recorder) -> ViewCandidates:
        self.check_reach(problem.criteria)
        cands = rich_viewpoints(
            problem,
            faces,
            self.view_distances_m,
            self.heading_offsets_deg,
            self.seed_spacing_m,
            int(self.n_free_headings),
            stop=budget.spent,
            max_seeds=int(self.max_seeds),
        )
        return _noted_if_stopped(cands, record, "the candidates not yet judged were dropped")


@dataclass(frozen=True)
class PooledCandidates(RichCandidates, PaperCandidates):
    """The paper's candidates and the rich ones together (its fields are both stages'): the
    paper's one view per face straight along its normal, and the rich views at several
    distances and headings, for a selection that prices each by its place in the tour."""

    _constraints: ClassVar = PaperCandidates._constraints | RichCandidates._constraints

    def check_reach(self, criteria) -> None:
        PaperCandidates.check_reach(self, criteria)
        RichCandidates.check_reach(self, criteria)

    def candidates(self, problem, faces, budget: Budget, record: Recorder) -> ViewCandidates:
        paper = PaperCandidates.candidates(self, problem, faces, budget, record)
        rich = RichCandidates.candidates(self, problem, faces, budget, record)
        return pooled(paper, rich)


# -- selection ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Screening:
    """Algorithm 1 per face group: keep the view covering the most faces while it covers more
    than M (:func:`planners.selection.screen_views`); each kept view claims the faces it newly
    covers, in the order kept.

    Attributes
    ----------
    min_cover : int
        M (15 in the paper's tank experiment, 6 in its simulation).
    """

    min_cover: int = 15

    _constraints: ClassVar = {"min_cover": Integer(0, 100_000)}

    def __post_init__(self) -> None:
        validate(self)

    def select(
        self,
        problem: PlanningProblem,
        cands: ViewCandidates,
        groups: list[np.ndarray],
        budget: Budget,
        record: Recorder,
    ) -> Selection:
        chosen, claims, face_groups = [], [], []
        for g, rows, S in _per_group(cands, groups, problem.mesh.n_faces):
            picked = screen_views(S, self.min_cover)
            if picked.size == 0:
                continue
            left = np.ones(g.size, bool)
            covered = []
            for k in picked:
                cols = S[k].indices
                covered.append(g[cols[left[cols]]])
                left[cols] = False
            chosen.append(rows[picked])
            claims.append(covered)
            face_groups.append(g)
        if not chosen:
            record.note("no view point covers more than M faces")
        record.report(**{"status": "heuristic", "groups": len(chosen)})
        return Selection(chosen, claims, face_groups)


def _per_group(cands: ViewCandidates, groups: list[np.ndarray], n_faces: int):
    """For each face group with candidates: (its faces, the candidates whose target face is in
    it, ascending, their visibility of its faces in its order as CSR). One pass over the
    candidates' rows for all groups (a scan of every candidate, and a column selection over
    every face, per group grew as the square of the site: 0.7 s of field100's screening)."""
    group = np.full(n_faces, -1, np.int64)
    place = np.zeros(n_faces, np.int64)
    for k, g in enumerate(groups):
        group[g], place[g] = k, np.arange(g.size)
    if int((group >= 0).sum()) != sum(g.size for g in groups):
        raise ValueError("face groups must not share faces")
    of_row = group[cands.target_face]
    order = np.argsort(of_row, kind="stable")
    bounds = np.searchsorted(of_row[order], np.arange(len(groups) + 1))
    for k, g in enumerate(groups):
        rows = order[bounds[k] : bounds[k + 1]]
        if rows.size == 0:
            continue
        sub = cands.visibility[rows].tocsr()
        keep = group[sub.indices] == k
        owner = np.repeat(np.arange(rows.size), np.diff(sub.indptr))[keep]
        indptr = np.concatenate([[0], np.cumsum(np.bincount(owner, minlength=rows.size))])
        S = sp.csr_matrix(
            (sub.data[keep], place[sub.indices[keep]], indptr), shape=(rows.size, g.size)
        )
        S.sort_indices()
        yield g, rows, S


@dataclass(frozen=True)
class SetCover:
    """Cover every coverable face with the fewest views (greedy or HiGHS 0-1 set cover,
    :func:`planners.selection.set_cover`), or, under a view budget, the most area with at most
    that many views (:func:`planners.selection.max_coverage`).

    Attributes
    ----------
    method : {"ilp", "greedy"}
        Fixed by the planner's definition.
    view_budget : int or None
        None: set cover. An int: maximum coverage with at most this many views.
    selection_time_limit_s : float
        The solver's limit (capped by the planning budget).
    """

    method: str = "ilp"
    view_budget: int | None = None
    selection_time_limit_s: float = 30.0

    FIXED: ClassVar[tuple[str, ...]] = ("method",)
    _constraints: ClassVar = {
        "method": Options("ilp", "greedy"),
        "view_budget": Integer(1, 1_000_000, none=True),
        "selection_time_limit_s": TIME_LIMIT_S,
    }

    def __post_init__(self) -> None:
        validate(self)

    def select(
        self,
        problem: PlanningProblem,
        cands: ViewCandidates,
        groups: list[np.ndarray],
        budget: Budget,
        record: Recorder,
    ) -> Selection:
        faces = np.concatenate(groups)
        S = cands.visibility[:, faces]
        limit = budget.seconds(self.selection_time_limit_s)
        if self.view_budget is None:
            chosen = set_cover(S, method=self.method, time_limit_s=limit)
        else:
            chosen = max_coverage(
                S,
                problem.mesh.areas[faces],
                self.view_budget,
                method=self.method,
                time_limit_s=limit,
            )
        record.report(
            **{
                "status": chosen.status,
                "cost": float(chosen.cost),
                "bound": float(chosen.bound),
                "gap": float(chosen.gap),
                "covered_weight": float(chosen.covered_weight),
                "uncoverable": int(chosen.uncoverable),
            }
        )
        return Selection([chosen.selected])


@dataclass(frozen=True)
class CostBenefit:
    """Views chosen by what they add per metre of path: the cost-benefit greedy of
    :func:`planners.costaware.insertion_greedy` (the most new area per unit of cheapest
    insertion cost into the path built so far).

    What to image is the paper's rule, how to image it is priced: with ``match_screening``
    the greedy buys views (any view adding a face) until it has imaged the area Algorithm 1
    with the same M images from the paper's candidates (among pooled candidates, the paper's
    rows; else all), so it images at least the area of the believed mesh the paper's planner
    would and only the path differs; without it, it buys while a view adds more than M faces
    and at least ``min_rate_m2_per_m``.

    Attributes
    ----------
    min_cover : int
        M, as in Algorithm 1.
    match_screening : bool
        Image what the screening (Algorithm 1, M) would, at least cost.
    beyond_screening : bool
        Having imaged the screening's area, go on buying views while each buys at least the
        average area per metre of the path so far.
    min_rate_m2_per_m : float
        A view must add at least this much new area per metre of path it adds (0: no price).
    """

    min_cover: int = 15
    match_screening: bool = True
    beyond_screening: bool = True
    min_rate_m2_per_m: float = 0.0

    _constraints: ClassVar = {
        "min_cover": Integer(0, 100_000),
        "match_screening": Boolean(),
        "beyond_screening": Boolean(),
        "min_rate_m2_per_m": Real(0.0, 1e6),
    }

    def __post_init__(self) -> None:
        validate(self)

    def select(
        self,
        problem: PlanningProblem,
        cands: ViewCandidates,
        groups: list[np.ndarray],
        budget: Budget,
        record: Recorder,
    ) -> Selection:
        faces = np.concatenate(groups)
        areas = problem.mesh.areas
        target, min_cover = np.inf, self.min_cover
        if self.match_screening:
            own = cands if cands.paper is None else cands.subset(cands.paper, faces)
            aside = Recorder()  # the screening is a yardstick here, not this stage's result
            with aside.stage("select"):
                screened = Screening(self.min_cover).select(problem, own, groups, budget, aside)
            target = float(areas[np.unique(own.visibility[screened.rows].indices)].sum())
            min_cover = 0
            record.report(target_m2=target)
        rows, yaw, stopped = insertion_greedy(
            cands,
            faces,
            areas[faces],
            problem.start,
            problem.W,
            min_cover,
            self.min_rate_m2_per_m,
            target,
            self.beyond_screening,
            stop=budget.spent,
        )
        if stopped:
            record.note("cost-benefit selection stopped at the planning budget")
        cost = path_cost(problem.start, np.column_stack([cands.poses[rows, :3], yaw]), problem.W)
        record.report(
            **{"status": "time_limit" if stopped else "heuristic", "insertion_cost": cost}
        )
        return Selection([rows])


# -- ordering -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PaperOrder:
    """The paper's ordering (section IV-D to F): in each group, nearest neighbour on a_ij +
    W b_ij from the view farthest from the group's centre; groups by nearest neighbour on their
    start points from the vehicle's position; then the whole path by 3-opt (with candidate lists
    above ``max_3opt_waypoints``, :func:`planners.ordering.order_views`' ``near3opt``).
    Headings are the candidates' own.

    Attributes
    ----------
    improve : {"3opt", "none"}
    max_3opt_waypoints : int
    """

    improve: str = "3opt"
    max_3opt_waypoints: int = 150

    _constraints: ClassVar = {
        "improve": Options("3opt", "none"),
        # 3-opt's neighbourhood is cubic in the way points (the budget stops it in any case)
        "max_3opt_waypoints": Integer(1, 5_000),
    }

    def __post_init__(self) -> None:
        validate(self)

    def order(
        self,
        problem: PlanningProblem,
        cands: ViewCandidates,
        selection: Selection,
        distances: np.ndarray | None,
        budget: Budget,
        record: Recorder,
    ) -> Tour:
        W = problem.W  # noqa: N806 - the paper's name
        face_groups = selection.face_groups or [np.concatenate(selection.groups)]
        claims = selection.claims or [[None] * g.size for g in selection.groups]
        sequences = []
        for rows, covered, g in zip(selection.groups, claims, face_groups, strict=True):
            poses = cands.poses[rows]
            centre = np.average(problem.mesh.centres[g], axis=0, weights=problem.mesh.areas[g])
            first = int(np.argmax(np.linalg.norm(poses[:, :3] - centre, axis=1)))
            local = nearest_neighbour(pairwise_cost(poses, W), first)
            sequences.append([(int(rows[i]), covered[i]) for i in local])
        ordered = []
        here = problem.start[:3]
        remaining = list(range(len(sequences)))
        while remaining:
            starts = np.array([cands.poses[sequences[s][0][0], :3] for s in remaining])
            nxt = remaining.pop(int(np.argmin(np.linalg.norm(starts - here, axis=1))))
            ordered += sequences[nxt]
            here = cands.poses[ordered[-1][0], :3]
        status = "heuristic"
        if self.improve == "3opt" and len(ordered) > 1:
            nodes = np.vstack([problem.start, cands.poses[[r for r, _ in ordered]]])
            method = "3opt" if len(ordered) <= self.max_3opt_waypoints else "near3opt"
            if method == "near3opt":
                record.note(
                    f"{len(ordered)} way points > {self.max_3opt_waypoints}: 3-opt with "
                    "candidate lists"
                )
            tour = order_views(
                pairwise_cost(nodes, W),
                start=0,
                method=method,
                initial=np.arange(len(nodes)),
                budget=search_budget(budget),
            )
            status = tour.status
            if status == "time_limit":
                record.note(f"{method} stopped at the time limit")
            ordered = [ordered[i - 1] for i in tour.order[1:]]
        record.report(**{"status": status})
        rows = np.array([r for r, _ in ordered], np.int64)
        claimed = [c for _, c in ordered] if selection.claims is not None else None
        return Tour(rows, cands.poses[rows, 3], claimed)


@dataclass(frozen=True)
class HeadingTour:
    """Order the selected views with exact turning cost, a free-heading view taking one of the
    candidates' K headings (:func:`planners.ordering.order_views_with_headings`).

    Attributes
    ----------
    method : {"ortools", "pyvrp", "3opt"}
        Fixed by the planner's definition.
    ordering_time_limit_s : float or None
        The search's limit; None: OR-Tools' default for the instance (capped by the budget
        less the transit's share, :func:`planners.pipeline.search_budget`).
    ordering_solution_limit : int or None
        OR-Tools' guided local search stops after this many solutions: a deterministic budget
        (same seed, same plan on any machine) unless the time limit, a cap, comes first.
        None: search until the time limit (not reproducible).
    max_3opt_waypoints : int
        Above this many views the tour is 3-opt with candidate lists and no search follows
        (``max_3opt_nodes`` of :func:`planners.ordering.order_views_with_headings`, which gives
        the measurements). 300: above every committed comparison's tours (at most 210 views);
        below field70's and field100's (369 and 539 views), where full 3-opt took 38 s and more
        of the 50 s budget and the search after it saved less path than it cost in waiting.
    """

    method: str = "ortools"
    ordering_time_limit_s: float | None = None
    ordering_solution_limit: int | None = 50
    max_3opt_waypoints: int = 300

    FIXED: ClassVar[tuple[str, ...]] = ("method",)
    _constraints: ClassVar = {
        "method": Options("ortools", "pyvrp", "3opt"),
        "ordering_time_limit_s": OPTIONAL_TIME_LIMIT_S,
        "ordering_solution_limit": SOLUTION_LIMIT,
        "max_3opt_waypoints": Integer(1, 5_000),
    }

    def __post_init__(self) -> None:
        validate(self)

    def tour(self, problem, cands, rows, distances, search: Budget):
        """The heading tour over ``rows`` (a :class:`~planners.ordering.HeadingTourResult`)
        within the ``search`` budget (:func:`planners.pipeline.search_budget`)."""
        return order_views_with_headings(
            cands.poses[rows, :3],
            cands.fixed_yaw(rows),
            problem.W,
            problem.start,
            K=cands.n_headings,
            method=self.method,
            time_limit_s=self.ordering_time_limit_s,
            distances_m=distances,
            solution_limit=self.ordering_solution_limit,
            budget=search,
            max_3opt_nodes=int(self.max_3opt_waypoints),
        )

    def order(
        self,
        problem: PlanningProblem,
        cands: ViewCandidates,
        selection: Selection,
        distances: np.ndarray | None,
        budget: Budget,
        record: Recorder,
    ) -> Tour:
        rows = selection.rows
        if rows.size > self.max_3opt_waypoints:
            record.note(
                f"{rows.size} way points > {self.max_3opt_waypoints}: 3-opt with candidate "
                "lists, no search after it"
            )
        tour = self.tour(problem, cands, rows, distances, search_budget(budget))
        record.report(**{"status": tour.status, "cost": float(tour.cost)})
        if tour.status == "time_limit":
            record.note("ordering stopped at its time limit (guided local search runs to it)")
        return Tour(rows[tour.order], tour.yaw[tour.order])


@dataclass(frozen=True)
class Resampling(HeadingTour):
    """A heading tour alternated with iterative view-point resampling
    (:func:`planners.costaware.resample`, after Bircher et al. 2015) until the tour's cost
    stops falling: each view is moved to the candidate, among those still covering every face
    only it covers, cheapest between its tour neighbours, or dropped when it alone covers no
    more than ``drop_below`` faces; then the views are toured again.

    Attributes
    ----------
    drop_below : int
        A view owning no more faces than this is dropped where that shortens the tour (the
        selection's M keeps the same meaning).
    resample_rounds : int
        At most this many resample-and-tour rounds.
    """

    drop_below: int = 15
    resample_rounds: int = 8

    #: It prices the tour on straight legs (the pipeline checks its transit: no detours).
    straight_only: ClassVar[bool] = True

    _constraints: ClassVar = HeadingTour._constraints | {
        "drop_below": Integer(0, 100_000),
        "resample_rounds": Integer(0, 1_000),
    }

    def order(
        self,
        problem: PlanningProblem,
        cands: ViewCandidates,
        selection: Selection,
        distances: np.ndarray | None,
        budget: Budget,
        record: Recorder,
    ) -> Tour:
        faces = np.flatnonzero(np.diff(cands.visibility.tocsc().indptr))
        rows = selection.rows
        search = search_budget(budget)
        tour = self.tour(problem, cands, rows, None, search)
        rows, yaw, cost = rows[tour.order], tour.yaw[tour.order], float(tour.cost)
        first, moved, dropped, rounds = cost, 0, 0, 0
        while rounds < self.resample_rounds and not search.spent():
            new_rows, _, n_moved, n_dropped = resample(
                cands, faces, problem.start, rows, yaw, problem.W, self.drop_below, search.spent
            )
            if n_moved + n_dropped == 0:
                break
            again = self.tour(problem, cands, new_rows, None, search)
            if again.cost >= cost - 1e-9:
                break
            rows, yaw, cost = new_rows[again.order], again.yaw[again.order], float(again.cost)
            moved, dropped, rounds = moved + n_moved, dropped + n_dropped, rounds + 1
        record.report(
            **{
                "status": "time_limit" if search.spent() else tour.status,
                "cost": cost,
                "tour_cost_before": first,
                "moved": moved,
                "dropped": dropped,
                "rounds": rounds,
            }
        )
        if moved or dropped:
            record.note(
                f"resampling: {rounds} rounds moved {moved} and dropped {dropped} views, tour "
                f"cost {first:.2f} -> {cost:.2f}"
            )
        return Tour(rows, yaw)


# -- transit ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class StraightTransit:
    """Straight legs, each lifted over the believed mesh where the hull would come closer than
    the clearance (:func:`planners.transit.avoiding_legs`).

    Attributes
    ----------
    leg_check_step_m : float
        First spacing of the hull's placements in the legs' clearance check.
    """

    leg_check_step_m: float = 0.05

    routes_around: ClassVar[bool] = False
    _constraints: ClassVar = {"leg_check_step_m": LEG_CHECK_STEP_M}

    def __post_init__(self) -> None:
        validate(self)

    def prepare(self, problem: PlanningProblem) -> _PreparedStraight:
        return _PreparedStraight(self, {}, {})

    def admissible(self, poses: np.ndarray) -> np.ndarray:
        return np.ones(np.asarray(poses).shape[0], bool)

    def distances(self, problem, positions, seed, budget, record) -> None:
        return None

    def legs(
        self,
        problem,
        poses,
        seed,
        budget,
        record,
        known: dict | None = None,
        found: dict | None = None,
    ) -> Legs:
        """The legs; ``known``: placements measured before on ``problem.mesh``, ``found``: legs
        searched before (both kept by the prepared transit), added to."""
        legs, clearance, stopped = avoiding_legs(
            problem, poses, self.leg_check_step_m, stop=budget.spent, known=known, found=found
        )
        if stopped:
            record.report(status="time_limit")
            record.note("transit: the budget ran out; the legs left to lift stay straight")
        return Legs(legs, clearance)


@dataclass(frozen=True, eq=False)
class _PreparedStraight:
    """:class:`StraightTransit` bound to one problem: the hull's placements measured on its
    mesh (:meth:`replan.clearance.ClearanceField.hull_clearance`'s ``known``) and the legs
    lifted (:func:`planners.transit.avoiding_legs`' ``found``) are kept, so a repair round,
    which re-runs the legs less a few way points, measures and lifts only its new legs."""

    stage: StraightTransit
    known: dict
    found: dict

    routes_around: ClassVar[bool] = False

    def admissible(self, poses: np.ndarray) -> np.ndarray:
        return self.stage.admissible(poses)

    def distances(self, problem, positions, seed, budget, record) -> None:
        return self.stage.distances(problem, positions, seed, budget, record)

    def legs(self, problem, poses, seed, budget, record) -> Legs:
        return self.stage.legs(
            problem, poses, seed, budget, record, known=self.known, found=self.found
        )


@dataclass(frozen=True)
class OmplTransit:
    """Collision-free legs planned with OMPL in the free space of the hull's turning cylinder
    (:mod:`planners.ompl_transit`); orderings use the transit lengths (:func:`planners.roadmap.
    transit_cost_matrix`), and candidates where the cylinder is not free are left out.

    Attributes
    ----------
    leg_check_step_m : float
        First spacing of the hull's placements in the legs' clearance record.
    transit_max_checks : int
        OMPL's work limit per attempt at a leg that must be re-planned: the motions it may
        check (:class:`planners.free_space.TransitParams`' ``max_checks``); the budget stops
        it sooner when it runs out.
    """

    leg_check_step_m: float = 0.05
    transit_max_checks: int = 1_500

    routes_around: ClassVar[bool] = True
    _constraints: ClassVar = {
        "leg_check_step_m": LEG_CHECK_STEP_M,
        "transit_max_checks": Integer(1, 10_000_000),
    }

    def __post_init__(self) -> None:
        validate(self)

    def prepare(self, problem: PlanningProblem) -> _PreparedOmpl:
        from planners.free_space import FreeSpace

        params = self._params(problem)
        space = FreeSpace.for_params(problem.mesh, problem.limits, params, problem.vehicle.hull)
        return _PreparedOmpl(self, space)

    def _params(self, problem: PlanningProblem):
        from planners.free_space import TransitParams

        return TransitParams(clearance_m=problem.clearance_m, max_checks=self.transit_max_checks)


@dataclass(frozen=True, eq=False)
class _PreparedOmpl:
    """:class:`OmplTransit` bound to one problem's free space."""

    stage: OmplTransit
    space: object

    routes_around: ClassVar[bool] = True

    def admissible(self, poses: np.ndarray) -> np.ndarray:
        return self.space.valid(np.asarray(poses)[:, :3])

    def distances(self, problem, positions, seed, budget, record) -> np.ndarray:
        from planners.roadmap import transit_cost_matrix

        params = self.stage._params(problem)
        matrix = transit_cost_matrix(self.space, positions, params, seed=seed, stop=budget.spent)
        if matrix.stopped:
            record.note(f"transit matrix: {matrix.notes[-1]}")
            record.report(status="time_limit")
        return matrix.length

    def legs(self, problem, poses, seed, budget, record) -> Legs:
        from planners.ompl_transit import plan_legs

        if poses.shape[0] == 0:
            return Legs((), np.zeros(0))
        params = self.stage._params(problem)
        results = plan_legs(self.space, problem.start[:3], poses[:, :3], params, seed, budget)
        legs = tuple(r.path for r in results)
        bad = [i for i, r in enumerate(results) if not r.ok]
        late = [i for i in bad if results[i].status == "time_limit"]
        straight = sum(r.status == "straight" for r in results)
        record.report(
            straight=straight, planned=len(results) - straight - len(bad), failed=len(bad)
        )
        if late:
            record.note(f"transit: the budget ran out on legs {late}: flown straight")
            record.report(status="time_limit")
        if len(late) < len(bad):
            failed = [i for i in bad if i not in late]
            record.note(f"transit failed on legs {failed}: flown straight, not collision-free")
            record.report(status="failed")
        clearance = legs_clearance(
            problem.mesh,
            legs,
            self.stage.leg_check_step_m,
            start=problem.start,
            yaws=poses[: len(legs), 3],
            hull=problem.vehicle.hull,
            resolve_m=problem.clearance_m,
        )
        return Legs(legs, clearance)


# -- refinement ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class ConvexRefinement:
    """Move each view point, within a trust region and keeping its faces, to shorten the path
    (:func:`planners.refine.refine_plan`, cvxpy); a view moved to where the transit cannot reach
    is put back.

    Attributes
    ----------
    refine_trust_region_m : float
        How far refinement may move a view point.
    """

    refine_trust_region_m: float = 0.5

    _constraints: ClassVar = {"refine_trust_region_m": Real(0.0, 10.0, closed="right")}

    def __post_init__(self) -> None:
        validate(self)

    def refine(
        self, problem: PlanningProblem, plan: Plan, transit, budget: Budget, record: Recorder
    ) -> Plan:
        from planners.refine import RefineParams, refine_plan

        params = RefineParams(trust_region_m=self.refine_trust_region_m)
        refined = refine_plan(problem, plan, params, stop=budget.spent)
        stats = refined.stats.get("refine", {})
        record.report(**{k: v for k, v in stats.items() if k != "time_s"})
        if stats.get("solver_status") == "time_limit":
            record.report(status="time_limit")
        for note in refined.notes[len(plan.notes) :]:
            record.note(note)
        return _put_back_unreachable(refined, plan, transit, record)


def _put_back_unreachable(refined: Plan, given: Plan, transit, record: Recorder) -> Plan:
    """``refined`` with every way point that refinement moved to where ``transit`` cannot reach
    (refinement checks the hull at the view's heading only; OMPL transit needs the whole
    turning circle free) put back where ``given`` had it."""
    moved = np.array(
        [
            not np.array_equal(a.position, b.position)
            for a, b in zip(refined.waypoints, given.waypoints, strict=True)
        ],
        bool,
    )
    if not moved.any():
        return refined
    bad = np.zeros(moved.size, bool)
    bad[moved] = ~transit.admissible(refined.poses[moved])
    if not bad.any():
        return refined
    record.note(
        f"refine: {int(bad.sum())} moved views put back: the hull's turning circle is not "
        "free where they were moved"
    )
    waypoints = tuple(
        g if b else r for r, g, b in zip(refined.waypoints, given.waypoints, bad, strict=True)
    )
    return dataclasses.replace(refined, waypoints=waypoints, legs=())
