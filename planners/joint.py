"""`joint`: selection and ordering in one OR-Tools routing model.

The published planners, the paper's included, first choose view points and then order them,
so a view that is cheap to cover but far off the path is never traded for two that lie on it.
Here every candidate of a pool is an optional node (a free-heading downward view is K heading
copies, at most one visited), every face must be covered by some visited node (a hard side
constraint on the nodes' active variables), and guided local search minimises the path cost
length + W * turning directly, dropping, adding and swapping views as it goes. It starts from
the `ilp+ortools` solution (HiGHS set cover, ordered with heading copies), so it is never worse
than that start in cost, and covers the same faces.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np

from planners.composed import ComposedParams, _check_optional_count
from planners.grouping import group_faces
from planners.ordering import ORTOOLS_COST_SCALE, order_views_with_headings
from planners.selection import set_cover
from planners.transit import avoiding_legs
from planners.viewpoints import rich_viewpoints
from replan.geometry import wrap_angle
from replan.planning import Plan, PlanningProblem, Waypoint

__all__ = ["JointParams", "JointPlanner"]


@dataclass(frozen=True)
class JointParams:
    """Parameters of the joint planner.

    Attributes
    ----------
    pool_size : int
        Candidates in the model besides those of the starting solution: the ones covering
        the most faces.
    time_limit_s : float
        Guided local search's limit on the joint model (a cap when ``solution_limit`` is set).
    solution_limit : int or None
        Stop after this many solutions: deterministic, unlike the time limit; None: search
        until the time limit.
    candidates : ComposedParams
        How candidates are generated and the starting solution found (as ``ilp+ortools``).
    """

    pool_size: int = 150
    time_limit_s: float = 300.0
    solution_limit: int | None = 30
    candidates: ComposedParams = field(default_factory=ComposedParams)

    def __post_init__(self) -> None:
        if (
            isinstance(self.pool_size, bool)
            or int(self.pool_size) != self.pool_size
            or (self.pool_size < 0)
        ):
            raise ValueError(f"pool_size must be a non-negative integer; got {self.pool_size!r}")
        _check_optional_count("solution_limit", self.solution_limit)
        if not (np.isfinite(self.time_limit_s) and self.time_limit_s > 0):
            raise ValueError(f"time_limit_s must be positive; got {self.time_limit_s}")
        if isinstance(self.candidates, dict):
            object.__setattr__(self, "candidates", ComposedParams(**self.candidates))


class JointPlanner:
    """Selection and ordering in one OR-Tools model; see the module docstring."""

    name = "joint"
    Params = JointParams

    def __init__(self, params: JointParams | None = None):
        self.params = params if params is not None else JointParams()

    def plan(self, problem: PlanningProblem, seed: int = 0) -> Plan:
        p, c = self.params, self.params.candidates
        times: dict[str, float] = {}
        notes: list[str] = []
        record = asdict(p)

        clock = time.perf_counter()
        groups = group_faces(problem.mesh, problem.uncovered, c.group_link_m, c.min_group_area_m2)
        faces = np.concatenate(groups) if groups else np.zeros(0, np.int64)
        times["group"] = time.perf_counter() - clock
        if faces.size == 0:
            return Plan(self.name, record, problem.start, status="empty", stage_times_s=times)
        clock = time.perf_counter()
        cands = rich_viewpoints(
            problem,
            faces,
            c.view_distances_m,
            c.heading_offsets_deg,
            c.seed_spacing_m,
            c.n_free_headings,
        )
        times["viewpoints"] = time.perf_counter() - clock
        if cands.n == 0:
            return Plan(self.name, record, problem.start, status="empty", stage_times_s=times)

        clock = time.perf_counter()
        S = cands.visibility[:, faces].tocsr()
        cover = set_cover(
            S, method="ilp", time_limit_s=c.selection_time_limit_s or problem.time_limit_s
        )
        start_tour = order_views_with_headings(
            cands.poses[cover.selected, :3],
            np.where(cands.free_heading[cover.selected], np.nan, cands.poses[cover.selected, 3]),
            problem.W,
            problem.start,
            K=c.n_free_headings,
            method="ortools",
            time_limit_s=c.ordering_time_limit_s,
            solution_limit=c.ordering_solution_limit,
        )
        times["initial"] = time.perf_counter() - clock
        if cover.selected.size == 0:
            return Plan(self.name, record, problem.start, status="empty", stage_times_s=times)

        clock = time.perf_counter()
        by_cover = np.argsort(-np.diff(S.indptr), kind="stable")
        pool = np.unique(np.concatenate([cover.selected, by_cover[: p.pool_size]]))
        model = _JointModel(problem, cands, pool, S, c.n_free_headings)
        initial = [
            model.node_of(int(v), float(y))
            for v, y in zip(
                cover.selected[start_tour.order], start_tour.yaw[start_tour.order], strict=True
            )
        ]
        visits, status = model.solve(initial, p.time_limit_s, p.solution_limit)
        times["joint"] = time.perf_counter() - clock
        notes.append(
            f"joint model: {pool.size} candidates, {model.n_constraints} coverage "
            f"constraints; started from {cover.selected.size} views, kept "
            f"{len(visits)}"
        )

        claimed = np.zeros(problem.mesh.n_faces, bool)
        waypoints = []
        for view, yaw in visits:
            mine = cands.visibility[view].indices
            mine = mine[~claimed[mine]]
            claimed[mine] = True
            pose = cands.poses[view]
            waypoints.append(
                Waypoint(
                    pose[0],
                    pose[1],
                    pose[2],
                    yaw,
                    camera=str(cands.cameras[view]),
                    faces=np.sort(mine),
                )
            )
        legs, clearance = avoiding_legs(
            problem, np.array([w.pose for w in waypoints]).reshape(-1, 4), c.leg_check_step_m
        )
        close = int((clearance < problem.clearance_m - 1e-9).sum())
        if close:
            notes.append(
                f"{close} legs bring the hull closer than {problem.clearance_m} m to the mesh"
            )
        return Plan(
            self.name,
            record,
            problem.start,
            tuple(waypoints),
            legs,
            status,
            times,
            tuple(notes),
            float(clearance.min()),
        )


class _JointModel:
    """Routing nodes: 0 the start, 1 the free end, then one node per (candidate, heading)."""

    def __init__(self, problem: PlanningProblem, cands, pool: np.ndarray, S, k_headings: int):
        self.problem = problem
        headings = wrap_angle(2 * np.pi * np.arange(k_headings) / k_headings)
        view, yaw = [], []
        for v in pool:
            hs = headings if cands.free_heading[v] else [cands.poses[v, 3]]
            view += [int(v)] * len(hs)
            yaw += list(hs)
        self.view = np.asarray(view, np.int64)
        self.yaw = np.asarray(yaw, np.float64)
        pos = np.vstack(
            [problem.start[None, :3], problem.start[None, :3], cands.poses[self.view, :3]]
        )
        yaws = np.concatenate([[problem.start[3]], [problem.start[3]], self.yaw])
        dist = np.linalg.norm(pos[:, None] - pos[None], axis=2)
        turn = np.abs(wrap_angle(yaws[None, :] - yaws[:, None]))
        cost = dist + problem.W * turn
        cost[:, 1] = 0.0  # the open path ends anywhere
        self.cost = cost
        # faces covered by the pool, as constraints over the pool's candidates; faces with the
        # same covering set give the same constraint
        sub = S[pool].tocsc()
        sets = {tuple(sub.indices[sub.indptr[j] : sub.indptr[j + 1]]) for j in range(sub.shape[1])}
        self.constraints = [list(s) for s in sets if s]
        self.pool = pool

    @property
    def n_constraints(self) -> int:
        return len(self.constraints)

    def node_of(self, view: int, yaw: float) -> int:
        match = np.flatnonzero((self.view == view) & (np.abs(wrap_angle(self.yaw - yaw)) < 1e-9))
        return int(match[0]) + 2

    def solve(
        self, initial: list[int], time_limit_s: float, solution_limit: int | None
    ) -> tuple[list[tuple[int, float]], str]:
        from ortools.constraint_solver import pywrapcp, routing_enums_pb2

        n = self.cost.shape[0]
        manager = pywrapcp.RoutingIndexManager(n, 1, [0], [1])
        routing = pywrapcp.RoutingModel(manager)
        scale = ORTOOLS_COST_SCALE / max(float(self.cost.max()), 1e-12)
        arcs = np.rint(self.cost * scale).astype(np.int64)
        routing.SetArcCostEvaluatorOfAllVehicles(routing.RegisterTransitMatrix(arcs.tolist()))
        nodes_of_candidate: dict[int, list[int]] = {}
        for node, v in enumerate(self.view, start=2):
            nodes_of_candidate.setdefault(int(v), []).append(node)
        for nodes in nodes_of_candidate.values():
            # optional (penalty 0), at most one heading copy
            routing.AddDisjunction([manager.NodeToIndex(i) for i in nodes], 0, 1)
        solver = routing.solver()
        for members in self.constraints:
            active = [
                routing.ActiveVar(manager.NodeToIndex(node))
                for j in members
                for node in nodes_of_candidate[int(self.pool[j])]
            ]
            solver.Add(solver.Sum(active) >= 1)
        params = pywrapcp.DefaultRoutingSearchParameters()
        params.local_search_metaheuristic = (
            routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
        )
        params.time_limit.FromMilliseconds(max(1, int(round(time_limit_s * 1000))))
        if solution_limit is not None:
            params.solution_limit = int(solution_limit)
        routing.CloseModelWithParameters(params)
        warm = routing.ReadAssignmentFromRoutes([[manager.NodeToIndex(i) for i in initial]], True)
        if warm is None:
            raise RuntimeError("the starting solution does not satisfy the joint model")
        began = time.perf_counter()
        solution = routing.SolveFromAssignmentWithParameters(warm, params) or warm
        stopped_by_time = time.perf_counter() - began >= 0.9 * time_limit_s
        index = solution.Value(routing.NextVar(routing.Start(0)))
        route = []
        while not routing.IsEnd(index):
            route.append(manager.IndexToNode(index))
            index = solution.Value(routing.NextVar(index))
        start_cost = _route_cost(self.cost, initial)
        if _route_cost(self.cost, route) > start_cost:
            route = initial  # integer rounding must not make the float cost worse
        # guided local search proves nothing: "ok" when its budget ran out, else "time_limit"
        status = "time_limit" if stopped_by_time or solution_limit is None else "ok"
        return [(int(self.view[i - 2]), float(self.yaw[i - 2])) for i in route], status


def _route_cost(cost: np.ndarray, route: list[int]) -> float:
    stops = [0, *route]
    return float(sum(cost[a, b] for a, b in zip(stops[:-1], stops[1:], strict=True)))
