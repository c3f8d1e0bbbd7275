"""Planners composed from the reusable stages: rich candidates, a selection solver, an ordering
with exact turning cost, a transit planner and, optionally, convex refinement.

Every composed planner works on the same uncovered faces as the paper's (grouped, small groups
dropped) and differs only in its stages, so the comparison measures the stages:

| planner | selection | ordering | transit | refinement |
|---|---|---|---|---|
| ``greedy+ortools`` | Chvátal greedy set cover | OR-Tools, K heading copies | straight | no |
| ``ilp+3opt`` | HiGHS 0-1 set cover | NN + 3-opt, headings by least turn | straight | no |
| ``ilp+ortools`` | HiGHS 0-1 set cover | OR-Tools, K heading copies | straight | no |
| ``ilp+ortools+ompl`` | HiGHS 0-1 set cover | OR-Tools on transit lengths | OMPL | no |
| ``ilp+ortools+ompl+refine`` | as above | as above | OMPL | cvxpy |
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import asdict, dataclass

import numpy as np

from planners.grouping import group_faces
from planners.ordering import order_views_with_headings
from planners.selection import max_coverage, set_cover
from planners.transit import avoiding_legs, legs_clearance, straight_legs
from planners.viewpoints import ViewCandidates, rich_viewpoints
from replan.planning import Plan, PlanningProblem, Waypoint

__all__ = [
    "ComposedParams",
    "ComposedPlanner",
    "GreedyOrtools",
    "IlpThreeOpt",
    "IlpOrtools",
    "IlpOrtoolsOmpl",
    "IlpOrtoolsOmplRefine",
]


@dataclass(frozen=True)
class ComposedParams:
    """Parameters shared by the composed planners.

    Attributes
    ----------
    view_distances_m : tuple of float
        Distances D of the candidate view points from their seed face.
    heading_offsets_deg : tuple of float
        Forward-camera candidates face against the face normal turned by each offset.
    seed_spacing_m : float
        One seed face per cube of this side among the uncovered faces.
    n_free_headings : int
        K: a downward view's heading is one of 2 pi k / K; its faces hold at all K.
    view_budget : int or None
        None: cover every coverable uncovered face with the fewest views (set cover). An int:
        at most this many views, covering the most area (maximum coverage).
    selection_time_limit_s, ordering_time_limit_s : float or None
        Solver limits; None: the problem's ``time_limit_s`` (selection) and OR-Tools' default.
    ordering_solution_limit : int or None
        OR-Tools' guided local search stops after this many solutions: a deterministic budget
        (same seed, same plan on any machine) unless the time limit, a cap, comes first.
        None: search until the time limit (not reproducible).
    group_link_m, min_group_area_m2 : float
        As the paper's planner: which uncovered faces are planned for.
    leg_check_step_m : float
        First spacing of the hull's placements in the legs' clearance record
        (:func:`planners.transit.legs_clearance`).
    transit_time_limit_s : float
        OMPL's limit per leg that must be re-planned.
    refine_trust_region_m : float
        How far refinement may move a view point.
    """

    view_distances_m: tuple[float, ...] = (1.5, 2.0, 2.5)
    heading_offsets_deg: tuple[float, ...] = (-30.0, 0.0, 30.0)
    seed_spacing_m: float = 0.25
    n_free_headings: int = 4
    view_budget: int | None = None
    selection_time_limit_s: float | None = None
    ordering_time_limit_s: float | None = None
    ordering_solution_limit: int | None = 50
    group_link_m: float = 0.3
    min_group_area_m2: float = 0.02
    leg_check_step_m: float = 0.05
    transit_time_limit_s: float = 1.0
    refine_trust_region_m: float = 0.5

    def __post_init__(self) -> None:
        object.__setattr__(self, "view_distances_m", tuple(self.view_distances_m))
        object.__setattr__(self, "heading_offsets_deg", tuple(self.heading_offsets_deg))
        if not self.view_distances_m:
            raise ValueError("view_distances_m must list at least one distance")
        _check_optional_count("view_budget", self.view_budget)
        _check_optional_count("ordering_solution_limit", self.ordering_solution_limit)
        for name in ("selection_time_limit_s", "ordering_time_limit_s"):
            value = getattr(self, name)
            if value is not None and not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be None or positive; got {value}")
        for name in (
            "seed_spacing_m",
            "leg_check_step_m",
            "transit_time_limit_s",
            "refine_trust_region_m",
        ):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive; got {value}")


def _check_optional_count(name: str, value) -> None:
    if value is not None and (isinstance(value, bool) or int(value) != value or value < 1):
        raise ValueError(f"{name} must be None or a positive integer; got {value!r}")


class ComposedPlanner:
    """A planner built from stages; subclasses name the stages (see the module docstring)."""

    name = "composed"
    Params = ComposedParams
    selection = "ilp"
    ordering = "ortools"
    transit = "straight"
    refine = False

    def __init__(self, params: ComposedParams | None = None):
        self.params = params if params is not None else ComposedParams()

    def _record(self) -> dict:
        stages = {
            "selection": self.selection,
            "ordering": self.ordering,
            "transit": self.transit,
            "refine": self.refine,
        }
        return stages | asdict(self.params)

    def plan(self, problem: PlanningProblem, seed: int = 0) -> Plan:
        p = self.params
        times: dict[str, float] = {}
        notes: list[str] = []
        status = "ok"

        clock = time.perf_counter()
        groups = group_faces(problem.mesh, problem.uncovered, p.group_link_m, p.min_group_area_m2)
        faces = np.concatenate(groups) if groups else np.zeros(0, np.int64)
        times["group"] = time.perf_counter() - clock
        if faces.size == 0:
            return self._empty(problem, times, notes)

        clock = time.perf_counter()
        cands = rich_viewpoints(
            problem,
            faces,
            p.view_distances_m,
            p.heading_offsets_deg,
            p.seed_spacing_m,
            p.n_free_headings,
        )
        space = self._free_space(problem) if self.transit == "ompl" else None
        if space is not None and cands.n:
            # transit keeps the hull's turning circle free, so a view whose circle is not free
            # could never be reached: leave it out of the selection rather than drop it after
            free = space.valid(cands.poses[:, :3])
            if not free.all():
                notes.append(
                    f"{int((~free).sum())} of {cands.n} candidates left out: the hull's "
                    "turning circle there is not free"
                )
                cands = _subset(cands, free, faces)
        times["viewpoints"] = time.perf_counter() - clock
        if cands.unobservable.size:
            notes.append(f"{cands.unobservable.size} faces have no usable view point")
        if cands.n == 0:
            return self._empty(problem, times, notes)

        clock = time.perf_counter()
        S = cands.visibility[:, faces]
        limit = p.selection_time_limit_s or problem.time_limit_s
        if p.view_budget is None:
            chosen = set_cover(S, method=self.selection, time_limit_s=limit)
        else:
            chosen = max_coverage(
                S,
                problem.mesh.areas[faces],
                p.view_budget,
                method=self.selection,
                time_limit_s=limit,
            )
        times["select"] = time.perf_counter() - clock
        notes.append(f"selection {chosen.summary()}")
        if chosen.status == "time_limit":
            status = "time_limit"
        selected = chosen.selected
        if selected.size == 0:
            return self._empty(problem, times, notes)

        clock = time.perf_counter()
        distances = None
        if space is not None:
            from planners.ompl_transit import transit_cost_matrix

            nodes = np.vstack([problem.start[None, :3], cands.poses[selected, :3]])
            distances = transit_cost_matrix(
                space, nodes, self._transit_params(problem), seed=seed
            ).length
            reachable = np.isfinite(distances[0, 1:])
            if not reachable.all():
                notes.append(
                    f"{int((~reachable).sum())} selected views are unreachable in the "
                    "free space and are dropped"
                )
                keep = np.concatenate([[True], reachable])
                selected, distances = selected[reachable], distances[np.ix_(keep, keep)]
            times["transit_matrix"] = time.perf_counter() - clock
            clock = time.perf_counter()
        poses = cands.poses[selected]
        fixed_yaw = np.where(cands.free_heading[selected], np.nan, poses[:, 3])
        tour = order_views_with_headings(
            poses[:, :3],
            fixed_yaw,
            problem.W,
            problem.start,
            K=p.n_free_headings,
            method="ortools" if self.ordering == "ortools" else "3opt",
            time_limit_s=p.ordering_time_limit_s,
            distances_m=distances,
            solution_limit=p.ordering_solution_limit,
        )
        times["order"] = time.perf_counter() - clock
        if tour.status == "time_limit":
            status = "time_limit"
            notes.append("ordering stopped at its time limit (guided local search runs to it)")
        order = tour.order
        rows = selected[order]
        final = np.column_stack([poses[order, :3], tour.yaw[order]])

        # each way point is meant for the faces it covers first along the path
        claimed = np.zeros(problem.mesh.n_faces, bool)
        waypoints = []
        for r, pose in zip(rows, final, strict=True):
            mine = cands.visibility[r].indices
            mine = mine[~claimed[mine]]
            claimed[mine] = True
            waypoints.append(Waypoint(*pose, camera=str(cands.cameras[r]), faces=np.sort(mine)))
        plan = Plan(
            self.name,
            self._record(),
            problem.start,
            tuple(waypoints),
            straight_legs(problem.start, final[:, :3]),
            status,
            times,
            tuple(notes),
        )

        if self.refine:
            from planners.refine import RefineParams, refine_plan

            clock = time.perf_counter()
            given = plan
            plan = refine_plan(problem, plan, RefineParams(trust_region_m=p.refine_trust_region_m))
            if space is not None:
                plan = _put_back_unfree(plan, given, space)
            times = dict(plan.stage_times_s)
            times.setdefault("refine", time.perf_counter() - clock)
        return self._with_transit(problem, plan, seed, times, space)

    def _empty(self, problem: PlanningProblem, times: dict, notes: list[str]) -> Plan:
        """Nothing to fly: the plan every stage returns when its input is empty."""
        return Plan(
            self.name,
            self._record(),
            problem.start,
            status="empty",
            stage_times_s=times,
            notes=tuple(notes),
        )

    def _transit_params(self, problem: PlanningProblem):
        from planners.ompl_transit import TransitParams

        return TransitParams(
            clearance_m=problem.clearance_m, time_limit_s=self.params.transit_time_limit_s
        )

    def _free_space(self, problem: PlanningProblem):
        from planners.ompl_transit import FreeSpace

        return FreeSpace.for_params(
            problem.mesh, problem.limits, self._transit_params(problem), problem.vehicle.hull
        )

    def _with_transit(self, problem, plan: Plan, seed: int, times: dict, space) -> Plan:
        """The plan with its legs: straight, or collision-free from OMPL, each re-validated."""
        notes = list(plan.notes)
        status = plan.status
        legs = plan.legs
        if space is not None and not plan.is_empty:
            from planners.ompl_transit import plan_legs

            clock = time.perf_counter()
            params = self._transit_params(problem)
            results = plan_legs(space, problem.start[:3], plan.poses[:, :3], params, seed)
            legs = tuple(r.path for r in results)
            bad = [i for i, r in enumerate(results) if not r.ok]
            straight = sum(r.status == "straight" for r in results)
            notes.append(
                f"transit: {straight} of {len(results)} legs straight, "
                f"{len(results) - straight - len(bad)} planned by OMPL"
            )
            if bad:
                notes.append(f"transit failed on legs {bad}: flown straight, not collision-free")
                status = "failed" if status == "ok" else status
            times["transit"] = time.perf_counter() - clock
            clearance = legs_clearance(
                problem.mesh,
                legs,
                self.params.leg_check_step_m,
                start=problem.start,
                yaws=plan.poses[:, 3],
                hull=problem.vehicle.hull,
                resolve_m=problem.clearance_m,
            )
        else:
            legs, clearance = avoiding_legs(problem, plan.poses, self.params.leg_check_step_m)
        close = int((clearance < problem.clearance_m - 1e-9).sum())
        if close:
            notes.append(
                f"{close} legs bring the hull closer than {problem.clearance_m} m to the mesh"
            )
        return dataclasses.replace(
            plan,
            legs=legs,
            status=status,
            stage_times_s=times,
            notes=tuple(notes),
            min_clearance_m=float(clearance.min()) if legs else np.inf,
        )


def _subset(cands: ViewCandidates, keep: np.ndarray, faces: np.ndarray) -> ViewCandidates:
    """The candidates where ``keep``; ``unobservable`` becomes the ``faces`` none of them covers."""
    rows = np.flatnonzero(keep)
    visibility = cands.visibility[rows]
    covered = np.zeros(cands.visibility.shape[1], bool)
    covered[visibility.indices] = True
    return dataclasses.replace(
        cands,
        poses=cands.poses[rows],
        cameras=cands.cameras[rows],
        target_face=cands.target_face[rows],
        visibility=visibility,
        unobservable=np.setdiff1d(faces, np.flatnonzero(covered)),
        free_heading=None if cands.free_heading is None else cands.free_heading[rows],
    )


def _put_back_unfree(refined: Plan, given: Plan, space) -> Plan:
    """``refined`` with every way point that refinement moved to where the hull's turning
    circle is not free put back where ``given`` had it (refinement checks the hull at the
    view's heading only; transit needs the whole circle free). Legs become straight; transit
    is planned afterwards."""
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
    bad[moved] = ~space.valid(refined.poses[moved, :3])
    if not bad.any():
        return refined
    waypoints = tuple(
        g if b else r for r, g, b in zip(refined.waypoints, given.waypoints, bad, strict=True)
    )
    return dataclasses.replace(
        refined,
        waypoints=waypoints,
        legs=straight_legs(refined.start, np.stack([w.position for w in waypoints])),
        notes=(
            *refined.notes,
            f"refine: {int(bad.sum())} moved views put back: the hull's turning circle is not "
            "free where they were moved",
        ),
    )


class GreedyOrtools(ComposedPlanner):
    name = "greedy+ortools"
    selection, ordering = "greedy", "ortools"


class IlpThreeOpt(ComposedPlanner):
    name = "ilp+3opt"
    selection, ordering = "ilp", "3opt"


class IlpOrtools(ComposedPlanner):
    name = "ilp+ortools"
    selection, ordering = "ilp", "ortools"


class IlpOrtoolsOmpl(ComposedPlanner):
    name = "ilp+ortools+ompl"
    selection, ordering, transit = "ilp", "ortools", "ompl"


class IlpOrtoolsOmplRefine(ComposedPlanner):
    name = "ilp+ortools+ompl+refine"
    selection, ordering, transit, refine = "ilp", "ortools", "ompl", True
