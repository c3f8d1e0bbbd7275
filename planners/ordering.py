"""Ordering view points: nearest neighbour, 3-opt (whole, or with candidate lists), 2-opt/Or-opt
and OR-Tools routing on any square cost matrix, and tours with free-heading nodes (turning
cost with heading copies).

Open paths (the default: start at ``start``, end anywhere) are solved as closed tours with a
dummy node that every node reaches for free and that leads only to ``start``; costs may be
asymmetric, so a reversed segment is re-priced in its new direction. This is the one module
that wraps OR-Tools (imported inside :func:`_solve_routing`, the one function that calls it).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from planners.budget import Budget
from replan.geometry import free_headings, wrap_angle

__all__ = [
    "TourResult",
    "heading_copies",
    "HeadingTourResult",
    "order_views",
    "order_views_with_headings",
    "tour_cost",
    "as_cost_matrix",
    "nearest_neighbour",
    "TOUR_METHODS",
    "HEADING_METHODS",
    "TOUR_STATUSES",
    "ORTOOLS_COST_SCALE",
    "default_ortools_time_limit_s",
]

TOUR_METHODS = ("nn", "3opt", "near3opt", "2opt", "ortools", "pyvrp", "lkh")
HEADING_METHODS = ("ortools", "pyvrp", "3opt")

#: Tour statuses: ``heuristic`` (a construction, no local optimality claimed),
#: ``local_optimum`` (no improving move of the method's neighbourhood is left),
#: ``time_limit`` (stopped at the time limit with its best tour), ``optimal`` (proved).
TOUR_STATUSES = ("heuristic", "local_optimum", "time_limit", "optimal")

#: OR-Tools works on int64 arc costs: the largest cost is scaled to this, so each arc's
#: rounding error is at most 0.5 / ORTOOLS_COST_SCALE = 5e-10 of the largest cost, and a tour
#: of n arcs sums to at most n * 1e9, far from int64 overflow (9.2e18).
ORTOOLS_COST_SCALE = 1e9


@dataclass(frozen=True)
class TourResult:
    """An ordering of nodes.

    Attributes
    ----------
    order : (n,) int64
        Every node once, starting with ``start``.
    cost : float
        Sum of cost[order[k], order[k + 1]] (plus the return to start for a closed tour).
    status : str
        One of ``heuristic``, ``local_optimum``, ``time_limit``, ``optimal``.
    """

    order: np.ndarray
    cost: float
    status: str

    def __post_init__(self) -> None:
        if self.status not in TOUR_STATUSES:
            raise ValueError(f"unknown tour status {self.status!r}; known: {TOUR_STATUSES}")


def as_cost_matrix(cost) -> np.ndarray:
    """Validate a square, finite, non-negative cost matrix; return it as float64."""
    c = np.asarray(cost, dtype=np.float64)
    if c.ndim != 2 or c.shape[0] != c.shape[1]:
        raise ValueError(f"cost must be a square matrix; got shape {c.shape}")
    if c.shape[0] == 0:
        raise ValueError("cost must have at least one node")
    if not np.isfinite(c).all():
        i, j = np.argwhere(~np.isfinite(c))[0]
        raise ValueError(f"cost must be finite; cost[{i}, {j}] = {c[i, j]}")
    if (c < 0).any():
        i, j = np.argwhere(c < 0)[0]
        raise ValueError(f"cost must be non-negative; cost[{i}, {j}] = {c[i, j]}")
    return c


def tour_cost(cost: np.ndarray, order: np.ndarray, return_to_start: bool = False) -> float:
    """Cost of visiting ``order`` in sequence (and returning to its first node if asked)."""
    c = np.asarray(cost, np.float64)
    o = np.asarray(order, np.int64)
    total = float(c[o[:-1], o[1:]].sum())
    if return_to_start and o.size > 1:
        total += float(c[o[-1], o[0]])
    return total


def order_views(
    cost,
    start: int = 0,
    method: str = "pyvrp",
    return_to_start: bool = False,
    time_limit_s: float | None = None,
    initial: np.ndarray | None = None,
    solution_limit: int | None = None,
    seed: int = 0,
    budget: Budget | None = None,
) -> TourResult:
    """Order nodes to visit them all from ``start`` at low total cost.

    Parameters
    ----------
    cost : (n, n) array
        Any square matrix of non-negative finite costs (asymmetric allowed); the diagonal is
        ignored.
    start : int
        The first node.
    method : {"nn", "3opt", "near3opt", "2opt", "ortools", "pyvrp", "lkh"}
        ``nn``: nearest neighbour from ``start`` (lowest index on ties). ``3opt``: 3-opt local
        search (all seven reconnections of three removed edges) from ``initial`` or the nearest
        neighbour tour. ``near3opt``: for large instances, ``2opt`` and then 3-opt with
        candidate lists (a move gives the first removed edge's tail a successor among its
        :data:`NEAR_3OPT_NEIGHBOURS` cheapest). ``2opt``: 2-opt plus Or-opt (moving segments
        of up to three nodes). ``ortools``: OR-Tools routing with guided local search from
        ``initial`` or the nearest neighbour tour (so never worse than either), on costs
        scaled to int64 (the largest to :data:`ORTOOLS_COST_SCALE`; each arc's rounding error
        is below 1e-9 of the largest cost); the open path ends at a dummy node that every node
        reaches for free. ``pyvrp``: OR-Tools' local search to its optimum, then PyVRP's
        iterated local search for :func:`pyvrp_iterations` iterations (deterministic for
        ``seed``; the strongest here, ``replan bench solvers``). ``lkh``: LKH-3 through the
        optional ``elkai`` package (not a
        dependency: its licence is academic/non-commercial), same integer scaling.
    return_to_start : bool
        Closed tour if true; open path ending anywhere if false.
    time_limit_s : float, optional
        Stop the local search when it runs out; the status is then ``time_limit``. For
        ``ortools`` the default is ``min(30, 1 + n / 50)`` seconds; guided local search always
        runs to its limit, so its status is ``time_limit`` (never ``optimal``: nothing is
        proved), or ``local_optimum`` if it stopped early by itself.
    initial : (n,) int, optional
        Starting tour for the local search (must start with ``start``).
    solution_limit : int, optional
        ``ortools`` only: stop guided local search after this many solutions. Unlike a time
        limit this is deterministic (same input, same tour, on any machine); the time limit
        stays as a cap. Status ``heuristic`` when it stops there.
    seed : int
        ``pyvrp`` only: its search's seed.
    budget : Budget, optional
        The plan's budget (:mod:`planners.budget`): the search stops when it is spent, whatever
        ``time_limit_s`` says.

    Returns
    -------
    TourResult
        ``cost`` is recomputed in float64 from ``cost``, whatever the method.

    Raises
    ------
    ValueError
        On a non-square, empty, non-finite or negative cost matrix, a bad start, method, time
        limit or initial tour.
    ImportError
        For ``lkh`` when ``elkai`` is not installed.
    """
    c = as_cost_matrix(cost)
    n = c.shape[0]
    if isinstance(start, bool) or int(start) != start or not 0 <= start < n:
        raise ValueError(f"start must be a node index in [0, {n}); got {start!r}")
    start = int(start)
    if method not in TOUR_METHODS:
        raise ValueError(f"unknown ordering method {method!r}; known: {TOUR_METHODS}")
    if time_limit_s is not None and not (np.isfinite(time_limit_s) and time_limit_s > 0):
        raise ValueError(f"time_limit_s must be positive; got {time_limit_s}")
    if initial is not None:
        order = np.asarray(initial, np.int64)
        if sorted(order.tolist()) != list(range(n)) or order[0] != start:
            raise ValueError(f"initial must list every node of 0..{n - 1} once, from {start}")
    else:
        order = nearest_neighbour(c, start)
    if method == "lkh":
        _import_elkai()
    if method == "nn":
        return TourResult(order, tour_cost(c, order, return_to_start), "heuristic")
    if n <= 3:
        order = _brute_force(c, start, return_to_start)
        return TourResult(order, tour_cost(c, order, return_to_start), "optimal")
    clock = _within(time_limit_s, budget)
    seconds = None if clock is None else clock.remaining_s()
    if method == "ortools":
        return _order_ortools(c, start, return_to_start, seconds, order, solution_limit)
    if method == "lkh":
        return _order_lkh(c, start, return_to_start, order)
    if method == "pyvrp":
        return _order_pyvrp(c, start, return_to_start, clock, order, seed)

    stop = None if clock is None else clock.spent
    closed, tour = _as_closed(c, order, return_to_start)
    if method == "3opt":
        tour, finished = _three_opt(closed, tour, stop)
    else:
        tour, finished = _two_opt_or_opt(closed, tour, stop)
        if finished and method == "near3opt":
            tour, finished = _three_opt(closed, tour, stop, NEAR_3OPT_NEIGHBOURS)
    order = _from_closed(tour, start, n, return_to_start)
    status = "local_optimum" if finished else "time_limit"
    return TourResult(order, tour_cost(c, order, return_to_start), status)


def nearest_neighbour(cost: np.ndarray, start: int) -> np.ndarray:
    """(n,) int64: from ``start``, always to the cheapest unvisited node (lowest index on ties)."""
    n = cost.shape[0]
    visited = np.zeros(n, bool)
    order = [start]
    visited[start] = True
    for _ in range(n - 1):
        row = np.where(visited, np.inf, cost[order[-1]])
        nxt = int(np.argmin(row))
        order.append(nxt)
        visited[nxt] = True
    return np.asarray(order, np.int64)


def _brute_force(c: np.ndarray, start: int, return_to_start: bool) -> np.ndarray:
    from itertools import permutations

    others = [i for i in range(c.shape[0]) if i != start]
    best = min(
        (np.array([start, *p]) for p in permutations(others)),
        key=lambda o: tour_cost(c, o, return_to_start),
    )
    return best.astype(np.int64)


def _as_closed(c: np.ndarray, order: np.ndarray, return_to_start: bool):
    """A closed-tour matrix and tour; for an open path add the dummy node n (see module doc)."""
    if return_to_start:
        return c, order.copy()
    n = c.shape[0]
    big = c.sum() + 1.0
    closed = np.zeros((n + 1, n + 1))
    closed[:n, :n] = c
    closed[n, :] = big
    closed[n, order[0]] = 0.0
    closed[:, n] = 0.0
    return closed, np.append(order, n)


def _from_closed(tour: np.ndarray, start: int, n: int, return_to_start: bool) -> np.ndarray:
    k = int(np.flatnonzero(tour == start)[0])
    rotated = np.roll(tour, -k)
    return rotated if return_to_start else rotated[rotated != n]


def _prefix(c: np.ndarray, tour: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forward and reverse prefix costs: F[p] = sum_{l<p} c[t_l, t_l+1], R[p] likewise reversed."""
    fwd = np.concatenate([[0.0], np.cumsum(c[tour[:-1], tour[1:]])])
    rev = np.concatenate([[0.0], np.cumsum(c[tour[1:], tour[:-1]])])
    return fwd, rev


def _tolerance(c: np.ndarray) -> float:
    return 1e-10 * max(1.0, float(np.abs(c).max()))


#: ``near3opt``'s candidate list: a move must give the first removed edge's tail a new
#: successor among its this many cheapest. With 16, on cost-benefit's heading tours of field100
#: (539 views, and random subsets of 200 to 400), 2-opt/Or-opt then this came from 0.3 % above
#: full 3-opt (200 views) to 2.1 % below it (539), in 11-40 % of its time (26 s at 539 views);
#: ``replan bench solvers`` prints it on TSPLIB.
NEAR_3OPT_NEIGHBOURS = 16


def _near_pairs(where: np.ndarray, nearest: np.ndarray, i: int, n: int):
    """The (j, k) of 3-opt moves at ``i`` that join t[i] to one of ``nearest`` (positions of its
    candidates, ``where`` the tour position of each node): t[j] or t[j+1] with any k > j, or
    t[k] with any i < j < k."""
    p = where[nearest]
    js = np.unique(np.concatenate([p, p - 1]))
    js = js[(js > i) & (js < n - 1)]
    count = n - 1 - js
    j1 = np.repeat(js, count)
    k1 = j1 + 1 + np.arange(j1.size) - np.repeat(np.cumsum(count) - count, count)
    ks = p[(p > i + 1) & (p <= n - 1)]
    count = ks - i - 1
    k2 = np.repeat(ks, count)
    j2 = i + 1 + np.arange(k2.size) - np.repeat(np.cumsum(count) - count, count)
    return np.concatenate([j1, j2]), np.concatenate([k1, k2])


def _within(time_limit_s: float | None, budget: Budget | None) -> Budget | None:
    """The budget of one search: ``time_limit_s`` within ``budget`` (None: no limit)."""
    if budget is None:
        return None if time_limit_s is None else Budget(time_limit_s)
    return budget.child(limit_s=time_limit_s)


def _three_opt(
    c: np.ndarray, tour: np.ndarray, stop: Callable[[], bool] | None, near: int | None = None
):
    """3-opt, vectorised over (j, k) for each i; first improving i, best (j, k, case). Over all
    (j, k), or (``near``) over the moves that give t[i] a new successor among its ``near``
    cheapest (candidate lists: the cubic neighbourhood becomes about 3 near n per i)."""
    n = tour.size
    eps = _tolerance(c)
    if near is None:
        all_j, all_k = np.triu_indices(n, k=1)
    else:
        off = c + np.diag(np.full(n, np.inf))
        nearest = np.argsort(off, axis=1, kind="stable")[:, : min(near, n - 1)]
    improved = True
    while improved:
        improved = False
        for i in range(n - 2):
            if stop is not None and stop():
                return tour, False
            if near is None:
                keep = (all_j > i) & (all_j < n - 1)
                j, k = all_j[keep], all_k[keep]
            else:
                where = np.empty(n, np.int64)
                where[tour] = np.arange(n)
                j, k = _near_pairs(where, nearest[tour[i]], i, n)
            if j.size == 0:
                continue
            fw, rv = _prefix(c, tour)
            t = tour
            a, b = t[i], t[i + 1]
            cc, d, e, f = t[j], t[j + 1], t[k], t[(k + 1) % n]
            f_s1, r_s1 = fw[j] - fw[i + 1], rv[j] - rv[i + 1]
            f_s2, r_s2 = fw[k] - fw[j + 1], rv[k] - rv[j + 1]
            old = c[a, b] + f_s1 + c[cc, d] + f_s2 + c[e, f]
            options = np.stack(
                [
                    c[a, cc] + r_s1 + c[b, d] + f_s2 + c[e, f],  # S1' S2
                    c[a, b] + f_s1 + c[cc, e] + r_s2 + c[d, f],  # S1 S2'
                    c[a, cc] + r_s1 + c[b, e] + r_s2 + c[d, f],  # S1' S2'
                    c[a, d] + f_s2 + c[e, b] + f_s1 + c[cc, f],  # S2 S1
                    c[a, d] + f_s2 + c[e, cc] + r_s1 + c[b, f],  # S2 S1'
                    c[a, e] + r_s2 + c[d, b] + f_s1 + c[cc, f],  # S2' S1
                    c[a, e] + r_s2 + c[d, cc] + r_s1 + c[b, f],  # S2' S1'
                ]
            )
            gain = old[None, :] - options
            case, m = np.unravel_index(int(np.argmax(gain)), gain.shape)
            if gain[case, m] <= eps:
                continue
            jj, kk = int(j[m]), int(k[m])
            s1, s2 = tour[i + 1 : jj + 1], tour[jj + 1 : kk + 1]
            middle = {
                0: (s1[::-1], s2),
                1: (s1, s2[::-1]),
                2: (s1[::-1], s2[::-1]),
                3: (s2, s1),
                4: (s2, s1[::-1]),
                5: (s2[::-1], s1),
                6: (s2[::-1], s1[::-1]),
            }[int(case)]
            tour = np.concatenate([tour[: i + 1], *middle, tour[kk + 1 :]])
            improved = True
    return tour, True


def _two_opt_or_opt(c: np.ndarray, tour: np.ndarray, stop: Callable[[], bool] | None):
    """2-opt (reverse a segment) and Or-opt (move 1-3 consecutive nodes, either direction)."""
    n = tour.size
    eps = _tolerance(c)
    improved = True
    while improved:
        improved = False
        for i in range(n - 1):
            if stop is not None and stop():
                return tour, False
            fw, rv = _prefix(c, tour)
            t = tour
            # 2-opt: reverse t[i+1..j]
            j = np.arange(i + 2, n)
            a, b, cc, d = t[i], t[i + 1], t[j], t[(j + 1) % n]
            if j.size:
                seg_f, seg_r = fw[j] - fw[i + 1], rv[j] - rv[i + 1]
                gain = (c[a, b] + seg_f + c[cc, d]) - (c[a, cc] + seg_r + c[b, d])
                m = int(np.argmax(gain))
                if gain[m] > eps:
                    jj = int(j[m])
                    tour = np.concatenate([t[: i + 1], t[i + 1 : jj + 1][::-1], t[jj + 1 :]])
                    improved = True
                    continue
            # Or-opt: move the segment t[i+1..i+L] to between t[p] and t[p+1] for p after it
            for seg_len in (1, 2, 3):
                if i + seg_len + 2 >= n:
                    break
                s0, s1 = t[i + 1], t[i + seg_len]
                after = t[i + seg_len + 1]
                removed = c[t[i], s0] + c[s1, after] - c[t[i], after]
                p = np.arange(i + seg_len + 1, n)
                u, v = t[p], t[(p + 1) % n]
                seg_f = fw[i + seg_len] - fw[i + 1]
                seg_r = rv[i + seg_len] - rv[i + 1]
                ins_f = c[u, s0] + seg_f + c[s1, v] - c[u, v]
                ins_r = c[u, s1] + seg_r + c[s0, v] - c[u, v]
                gain_f, gain_r = removed + seg_f - ins_f, removed + seg_f - ins_r
                best = np.maximum(gain_f, gain_r)
                m = int(np.argmax(best))
                if best[m] > eps:
                    pp = int(p[m])
                    seg = t[i + 1 : i + seg_len + 1]
                    seg = seg if gain_f[m] >= gain_r[m] else seg[::-1]
                    rest = np.concatenate([t[: i + 1], t[i + seg_len + 1 : pp + 1]])
                    tour = np.concatenate([rest, seg, t[pp + 1 :]])
                    improved = True
                    break
    return tour, True


#: The time cap of a search bounded by its solution budget: generous, so that the budget, which
#: is deterministic, is what stops it on any machine of reasonable speed.
SOLUTION_BUDGET_TIME_CAP_S = 300.0


def default_ortools_time_limit_s(n_nodes: int, solution_limit: int | None = None) -> float:
    """Guided local search's default time limit: 1 s plus 1 s per 50 nodes, at most 30 s; with
    a solution budget, :data:`SOLUTION_BUDGET_TIME_CAP_S`."""
    if solution_limit is not None:
        return SOLUTION_BUDGET_TIME_CAP_S
    return min(30.0, 1.0 + n_nodes / 50.0)


def _scaled_int_costs(c: np.ndarray) -> np.ndarray:
    """(N, N) int64: ``c`` scaled so that its largest entry is ORTOOLS_COST_SCALE."""
    top = float(c.max()) if c.size else 0.0
    scale = ORTOOLS_COST_SCALE / top if top > 0 else 1.0
    return np.rint(c * scale).astype(np.int64)


def _solve_routing(
    arc_cost: np.ndarray,
    start: int,
    end: int,
    groups: list[list[int]],
    initial: list[int],
    time_limit_s: float,
    solution_limit: int | None = None,
    descent: bool = False,
) -> tuple[list[int], str]:
    """One-vehicle OR-Tools routing with guided local search (or, with ``descent``, its local
    search alone, to its local optimum: deterministic): the one place OR-Tools is called.

    Parameters
    ----------
    arc_cost : (N, N) int64
        Arc costs between routing nodes.
    start, end : int
        The vehicle's first and last node (equal for a closed tour).
    groups : list of lists of int
        Mandatory disjunctions: exactly one node of each group is visited; nodes in no group
        (other than start and end) are visited.
    initial : list of int
        A feasible route (nodes between start and end) to start the search from.
    time_limit_s : float
    solution_limit : int, optional
        Stop after this many solutions (deterministic); the time limit stays as a cap.

    Returns
    -------
    (nodes visited between start and end in order, status)
        Status, one of :data:`TOUR_STATUSES`: ``optimal`` if OR-Tools proved it, ``time_limit``
        if the search ran to its limit, ``heuristic`` if the solution budget stopped it,
        ``local_optimum`` if it stopped by itself. If the search returns nothing from a
        feasible start, the start is returned with ``time_limit``.
    """
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    n_nodes = arc_cost.shape[0]
    if start == end:
        manager = pywrapcp.RoutingIndexManager(n_nodes, 1, start)
    else:
        manager = pywrapcp.RoutingIndexManager(n_nodes, 1, [start], [end])
    routing = pywrapcp.RoutingModel(manager)
    # a matrix stays in C++; a Python callback would be called for every arc evaluation
    transit = routing.RegisterTransitMatrix(arc_cost.tolist())
    routing.SetArcCostEvaluatorOfAllVehicles(transit)
    for group in groups:
        # no penalty: exactly one (max_cardinality 1) of the group's nodes must be visited
        routing.AddDisjunction([manager.NodeToIndex(i) for i in group])
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    metaheuristic = routing_enums_pb2.LocalSearchMetaheuristic
    params.local_search_metaheuristic = (
        metaheuristic.GREEDY_DESCENT if descent else metaheuristic.GUIDED_LOCAL_SEARCH
    )
    params.time_limit.FromMilliseconds(max(1, int(round(time_limit_s * 1000))))
    if solution_limit is not None:
        if (
            isinstance(solution_limit, bool)
            or int(solution_limit) != solution_limit
            or (solution_limit < 1)
        ):
            raise ValueError(f"solution_limit must be a positive integer; got {solution_limit!r}")
        params.solution_limit = int(solution_limit)
    # reading the starting route checks it against the model within the close's time limit:
    # give that check time of its own, so a tiny search limit still starts from the route
    closing = pywrapcp.DefaultRoutingSearchParameters()
    closing.CopyFrom(params)
    closing.time_limit.FromMilliseconds(max(10_000, int(round(time_limit_s * 1000))))
    routing.CloseModelWithParameters(closing)
    assignment = routing.ReadAssignmentFromRoutes([[manager.NodeToIndex(i) for i in initial]], True)
    began = time.perf_counter()
    if assignment is not None:
        solution = routing.SolveFromAssignmentWithParameters(assignment, params)
    else:
        solution = routing.SolveWithParameters(params)
    elapsed = time.perf_counter() - began
    status_codes = routing_enums_pb2.RoutingSearchStatus
    code = routing.status()
    if solution is None and assignment is None:
        raise RuntimeError(f"OR-Tools found no route (status {status_codes.Value.Name(code)})")
    if solution is None:
        return [int(i) for i in initial], "time_limit"
    if code == status_codes.ROUTING_OPTIMAL:
        status = "optimal"
    elif elapsed >= 0.9 * time_limit_s:
        status = "time_limit"
    elif solution_limit is not None:
        status = "heuristic"  # stopped by its solution budget
    elif code != status_codes.ROUTING_SUCCESS:
        status = "time_limit"
    else:
        status = "local_optimum"
    route = []
    index = solution.Value(routing.NextVar(routing.Start(0)))
    while not routing.IsEnd(index):
        route.append(manager.IndexToNode(index))
        index = solution.Value(routing.NextVar(index))
    return route, status


def _order_ortools(
    c: np.ndarray,
    start: int,
    return_to_start: bool,
    time_limit_s: float | None,
    initial: np.ndarray,
    solution_limit: int | None = None,
    descent: bool = False,
) -> TourResult:
    n = c.shape[0]
    if time_limit_s is None:
        time_limit_s = default_ortools_time_limit_s(n, solution_limit)
    if return_to_start:
        arc = _scaled_int_costs(c)
        end = start
    else:
        arc = np.zeros((n + 1, n + 1), np.int64)
        arc[:n, :n] = _scaled_int_costs(c)
        end = n
    warm = [int(i) for i in initial[1:]]
    route, status = _solve_routing(
        arc, start, end, [], warm, time_limit_s, solution_limit, descent=descent
    )
    order = np.asarray([start, *route], np.int64)
    cost = tour_cost(c, order, return_to_start)
    initial_cost = tour_cost(c, initial, return_to_start)
    # integer rounding can hide a float-worse tour among int-equal ones: never return worse
    if cost > initial_cost:
        order, cost = np.asarray(initial, np.int64), initial_cost
    return TourResult(order, cost, status)


def pyvrp_iterations(n_nodes: int) -> int:
    """PyVRP's iteration budget for ``n_nodes``: 4 per node, at least 1,000. With
    :data:`PYVRP_HISTORY` on TSPLIB's kroA100, ch150 and a280 (seeds 0-4), 12.5 per node and at
    least 2,000 gave a mean gap of 0.18 % and a worst of 0.54 % in up to 10.2 s, 8 per node the
    same in up to 6.9 s, 6 per node 0.20 % and 0.54 % in up to 5.4 s, these 0.21 % and 0.54 %
    in up to 4.3 s (``replan bench solvers``; a280's time varies by a fifth from run to run
    here)."""
    return max(1_000, 4 * n_nodes)


#: PyVRP's late-acceptance history: a candidate is accepted if it beats the solution of this
#: many iterations before. PyVRP's default, 300, suits its default run of 150,000 iterations;
#: ours are about 40 times fewer. On kroA100, ch150 and a280 (seeds 0-4, 12.5 iterations per
#: node) 300 left a280 2.17 % above the optimum at worst (mean 0.51 %), 30 0.54 % (0.24 %), 10
#: 0.54 % (0.18 %).
PYVRP_HISTORY = 10


def _pyvrp_params(n_nodes: int):
    """PyVRP's search for tours (``replan bench solvers``): a short late-acceptance history
    (:data:`PYVRP_HISTORY`), large perturbations, restarts after 2,000 iterations without
    improvement, the relocate and swap operators."""
    import pyvrp
    import pyvrp.search as ls

    return pyvrp.SolveParams(
        ils=pyvrp.IteratedLocalSearchParams(
            num_iters_no_improvement=2_000, history_length=PYVRP_HISTORY
        ),
        neighbourhood=ls.NeighbourhoodParams(num_neighbours=max(1, min(50, n_nodes - 2))),
        operators=[
            ls.Relocate1,
            ls.Relocate2,
            ls.Relocate3,
            ls.Swap11,
            ls.Swap21,
            ls.Swap22,
            ls.Swap31,
            ls.Swap32,
            ls.Swap33,
        ],
        perturbation=ls.PerturbationParams(min_perturbations=1, max_perturbations=50),
    )


def _order_pyvrp(
    c: np.ndarray,
    start: int,
    return_to_start: bool,
    budget: Budget | None,
    initial: np.ndarray,
    seed: int,
) -> TourResult:
    """OR-Tools' local search to its optimum from ``initial``, then PyVRP's iterated local
    search (large perturbations, restarts after 2,000 iterations without improvement) for
    :func:`pyvrp_iterations` iterations: deterministic for a seed; ``budget`` (None:
    :data:`SOLUTION_BUDGET_TIME_CAP_S`) is a cap."""
    import pyvrp
    from pyvrp.stop import MaxIterations, MaxRuntime, MultipleCriteria

    n = c.shape[0]
    clock = Budget(SOLUTION_BUDGET_TIME_CAP_S) if budget is None else budget
    descent = _order_ortools(c, start, return_to_start, clock.remaining_s(), initial, descent=True)
    # location 0 is the depot, the start; an open path returns to it for free
    node = np.array([start, *(i for i in range(n) if i != start)], np.int64)
    location = np.empty(n, np.int64)
    location[node] = np.arange(n)
    arc = _scaled_int_costs(c)[np.ix_(node, node)]
    np.fill_diagonal(arc, 0)
    if not return_to_start:
        arc[:, 0] = 0
    model = pyvrp.Model()
    places = [model.add_location(0, 0) for _ in range(n)]
    model.add_depot(places[0])
    for place in places[1:]:
        model.add_client(place)
    model.add_vehicle_type(1)
    data = model.data().replace(distance_matrices=[arc], duration_matrices=[np.zeros_like(arc)])
    # a route lists client indices, location - 1
    warm = pyvrp.Solution(data, [[int(location[i]) - 1 for i in descent.order[1:]]])
    stop = MultipleCriteria([MaxIterations(pyvrp_iterations(n)), MaxRuntime(clock.remaining_s())])
    result = pyvrp.solve(
        data,
        stop=stop,
        seed=int(seed),
        params=_pyvrp_params(n),
        collect_stats=False,
        initial_solution=warm,
    )
    visits = [a.idx + 1 for a in result.best.routes()[0] if a.is_client()]
    order = node[np.asarray([0, *visits], np.int64)]
    cost = tour_cost(c, order, return_to_start)
    status = "time_limit" if result.num_iterations < pyvrp_iterations(n) else "heuristic"
    if cost > descent.cost:  # integer rounding must not make the float cost worse
        order, cost = descent.order, descent.cost
    return TourResult(order, cost, status)


def _import_elkai():
    try:
        import elkai
    except ImportError as err:
        raise ImportError(
            "method='lkh' needs the optional package elkai (LKH-3; academic/non-commercial "
            "licence, not a dependency of replan): pip install elkai"
        ) from err
    return elkai


def _order_lkh(c: np.ndarray, start: int, return_to_start: bool, initial: np.ndarray) -> TourResult:
    elkai = _import_elkai()
    closed, _ = _as_closed(c, initial, return_to_start)
    tour = elkai.DistanceMatrix(_scaled_int_costs(closed).tolist()).solve_tsp()
    tour = np.asarray(tour[:-1] if len(tour) > 1 and tour[0] == tour[-1] else tour, np.int64)
    order = _from_closed(tour, start, c.shape[0], return_to_start)
    cost = tour_cost(c, order, return_to_start)
    initial_cost = tour_cost(c, initial, return_to_start)
    if cost > initial_cost:
        order, cost = np.asarray(initial, np.int64), initial_cost
    return TourResult(order, cost, "heuristic")


@dataclass(frozen=True)
class HeadingTourResult:
    """A tour over nodes some of whose headings were free, with the headings chosen.

    Attributes
    ----------
    order : (n,) int64
        Every node once, in visiting order after the start pose (which is not a node).
    yaw : (n,) float64
        The heading flown at each node (indexed by node, not by visit), radians in (-pi, pi];
        fixed headings are returned unchanged.
    cost : float
        Sum over legs of distance + W * |wrap(yaw_to - yaw_from)|, from the start pose (and
        back to it for a closed tour).
    status : str
        One of :data:`TOUR_STATUSES`.
    """

    order: np.ndarray
    yaw: np.ndarray
    cost: float
    status: str

    def __post_init__(self) -> None:
        if self.status not in TOUR_STATUSES:
            raise ValueError(f"unknown tour status {self.status!r}; known: {TOUR_STATUSES}")
        order = np.asarray(self.order, np.int64)
        yaw = np.asarray(self.yaw, np.float64)
        if order.ndim != 1 or yaw.shape != order.shape:
            raise ValueError(f"order and yaw must be (n,); got {order.shape} and {yaw.shape}")
        if sorted(order.tolist()) != list(range(order.size)):
            raise ValueError(f"order must list every node 0..{order.size - 1} once")
        object.__setattr__(self, "order", order)
        object.__setattr__(self, "yaw", yaw)


def order_views_with_headings(
    positions: np.ndarray,
    fixed_yaw: np.ndarray,
    W: float,  # noqa: N803
    start_pose: np.ndarray,
    K: int = 8,  # noqa: N803
    method: str = "ortools",
    return_to_start: bool = False,
    time_limit_s: float | None = None,
    distances_m: np.ndarray | None = None,
    solution_limit: int | None = None,
    budget: Budget | None = None,
    seed: int = 0,
    max_3opt_nodes: int | None = None,
) -> HeadingTourResult:
    """Order view points whose heading is fixed (forward camera) or free (downward camera).

    The leg i -> j costs a_ij + W * |wrap(yaw_j - yaw_i)|, as in :func:`replan.cost.pairwise_cost`:
    length plus W times the turn made at j; the first leg turns from the start yaw, and a
    closed tour's last leg turns back to it. A free-heading node may take one of the K
    headings 2 pi k / K, k = 0..K-1 (K = 8 by default: every 45 degrees), so the turning cost
    is exact per pair of headings.

    Parameters
    ----------
    positions : (n, 3) float64
        View point positions, metres.
    fixed_yaw : (n,) float64
        Heading of each node, radians; NaN where the heading is free.
    W : float
        Turning weight, metres per radian (>= 0).
    start_pose : (4,) float64
        x, y, z, yaw of the vehicle where the tour starts.
    K : int
        Number of discrete headings for a free node (>= 1).
    method : {"ortools", "pyvrp", "3opt"}
        ``pyvrp``: the same copies, each free node's a required PyVRP client group, PyVRP's
        iterated local search from the ``3opt`` tour (as :func:`order_views`' ``pyvrp``;
        deterministic for ``seed``; on the invariant suite's scenes its tours were 7 % shorter
        to 3 % longer than ``ortools``'s, ``replan bench tours``, so no planner uses it by
        default). ``ortools``: every
        free node becomes K heading copies in a mandatory OR-Tools disjunction (exactly one
        copy visited), fixed nodes single nodes, the start a node
        with the start yaw, and the open path ends at a dummy node reached for free; guided
        local search from the ``3opt`` method's tour, so never worse than it; integer scaling
        as in :func:`order_views`. ``3opt`` (a heuristic): nearest neighbour, then
        alternately 3-opt on the costs with the current headings and
        re-choosing each free node's heading as the copy nearest its predecessor's heading
        (the least turn given the predecessor), while the true cost falls.
    return_to_start : bool
        Closed tour back to the start pose if true; open path ending anywhere if false.
    time_limit_s : float, optional
        ``ortools``: guided local search's limit (default ``min(30, 1 + N / 50)`` s for N
        routing nodes; status ``time_limit``). ``3opt``: a limit per 3-opt run.
    distances_m : (n + 1, n + 1) float64, optional
        Transit lengths a_ij, row and column 0 being the start pose and 1..n the nodes;
        default straight lines.
    solution_limit : int, optional
        ``ortools``: as for :func:`order_views` (deterministic search budget).
    budget : Budget, optional
        At most this long, whatever ``time_limit_s`` or its default say (the plan's budget,
        :mod:`planners.budget`).
    seed : int
        ``pyvrp``: its search's seed.
    max_3opt_nodes : int, optional
        Above this many nodes the rounds of 3-opt use candidate lists (``near3opt`` of
        :func:`order_views`) and no search follows them; status ``heuristic``. 3-opt's
        neighbourhood is cubic in the nodes: on cost-benefit's 539 views of field100 full
        3-opt took 26 s to reach 1016.9, candidate lists 2.8 s to reach 995.6; 2-opt/Or-opt
        and then OR-Tools' search to the budget (16 s) reached 1010.9. None: always 3-opt,
        then the search.

    Returns
    -------
    HeadingTourResult
        ``status``: ``time_limit``/``local_optimum`` (ortools), ``heuristic`` (3opt).

    Raises
    ------
    ValueError
        On shapes that disagree, non-finite positions, an infinite yaw, W < 0, K < 1, an
        unknown method, or a bad distance matrix (non-square, negative, NaN).
    """
    pos = np.asarray(positions, np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"positions must have shape (n, 3); got {pos.shape}")
    n = pos.shape[0]
    if not np.isfinite(pos).all():
        raise ValueError("positions must be finite")
    yaw_in = np.asarray(fixed_yaw, np.float64)
    if yaw_in.shape != (n,):
        raise ValueError(f"fixed_yaw must have shape (n,) = ({n},); got {yaw_in.shape}")
    if np.isinf(yaw_in).any():
        i = int(np.flatnonzero(np.isinf(yaw_in))[0])
        raise ValueError(f"fixed_yaw must be finite or NaN (free); fixed_yaw[{i}] = {yaw_in[i]}")
    if not (np.isfinite(W) and W >= 0):
        raise ValueError(f"W must be finite and >= 0; got {W}")
    pose0 = np.asarray(start_pose, np.float64)
    if pose0.shape != (4,) or not np.isfinite(pose0).all():
        raise ValueError(f"start_pose must be 4 finite numbers (x, y, z, yaw); got {pose0}")
    if isinstance(K, bool) or int(K) != K or K < 1:
        raise ValueError(f"K (headings per free node) must be an integer >= 1; got {K!r}")
    K = int(K)  # noqa: N806
    if method not in HEADING_METHODS:
        raise ValueError(f"unknown heading ordering method {method!r}; known: {HEADING_METHODS}")
    if time_limit_s is not None and not (np.isfinite(time_limit_s) and time_limit_s > 0):
        raise ValueError(f"time_limit_s must be positive; got {time_limit_s}")
    all_pos = np.vstack([pose0[None, :3], pos])
    if distances_m is None:
        dist = np.linalg.norm(all_pos[:, None] - all_pos[None], axis=2)
    else:
        dist = as_cost_matrix(distances_m)
        if dist.shape != (n + 1, n + 1):
            raise ValueError(
                f"distances_m must have shape (n + 1, n + 1) = ({n + 1}, {n + 1}), the start "
                f"first; got {dist.shape}"
            )
    if n == 0:
        return HeadingTourResult(np.empty(0, np.int64), np.empty(0), 0.0, "optimal")
    problem = _HeadingProblem(dist, wrap_angle(yaw_in), float(W), float(wrap_angle(pose0[3])), K)
    if max_3opt_nodes is not None and not (int(max_3opt_nodes) == max_3opt_nodes >= 1):
        raise ValueError(f"max_3opt_nodes must be an integer >= 1; got {max_3opt_nodes!r}")
    large = max_3opt_nodes is not None and n > max_3opt_nodes
    order, yaw = problem.nearest_neighbour()
    order, yaw, status = problem.improve_by_three_opt(
        order, yaw, return_to_start, time_limit_s, budget, "near3opt" if large else "3opt"
    )
    search = None if large else method
    if search == "ortools":
        # from the 3-opt tour, so never worse than it, whatever budget the search gets
        order, yaw, status = problem.solve_ortools(
            order, yaw, return_to_start, time_limit_s, solution_limit, budget
        )
    elif search == "pyvrp" and n > 1:
        order, yaw, status = problem.solve_pyvrp(
            order, yaw, return_to_start, _within(time_limit_s, budget), seed
        )
    return HeadingTourResult(order, yaw, problem.cost(order, yaw, return_to_start), status)


def heading_copies(
    fixed_yaw: np.ndarray, headings: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray]:
    """Each node once per heading it may take, in node order: a fixed node once at its yaw, a
    free one (NaN) once per heading of ``headings``, in their order.

    Returns
    -------
    owner, yaw : (m,) int64, (m,) float64
    """
    fixed = np.asarray(fixed_yaw, np.float64)
    free = np.isnan(fixed)
    k_free = 0 if headings is None else len(headings)
    if free.any() and not k_free:
        raise ValueError("free headings need a heading set")
    counts = np.where(free, k_free, 1)
    owner = np.repeat(np.arange(fixed.size), counts)
    k = np.arange(owner.size) - np.repeat(np.cumsum(counts) - counts, counts)
    yaw = fixed[owner]
    if k_free:
        yaw = np.where(free[owner], np.asarray(headings, np.float64)[k % k_free], yaw)
    return owner.astype(np.int64), yaw


class _HeadingProblem:
    """The nodes, their heading choices and the exact leg cost of a tour with free headings."""

    def __init__(self, dist: np.ndarray, yaw: np.ndarray, W: float, start_yaw: float, K: int):  # noqa: N803
        self.dist, self.fixed, self.W, self.start_yaw, self.K = dist, yaw, W, start_yaw, K
        self.free = np.isnan(yaw)
        self.headings = free_headings(K)
        self.n = yaw.size

    def cost(self, order: np.ndarray, yaw: np.ndarray, closed: bool) -> float:
        stops = np.concatenate([[0], order + 1])
        yaws = np.concatenate([[self.start_yaw], yaw[order]])
        if closed:
            stops, yaws = np.append(stops, 0), np.append(yaws, self.start_yaw)
        length = self.dist[stops[:-1], stops[1:]].sum()
        turn = np.abs(wrap_angle(np.diff(yaws))).sum()
        return float(length + self.W * turn)

    def nearest_heading(self, after_yaw: float) -> float:
        """The copy turning least from ``after_yaw`` (lowest k on ties)."""
        return float(self.headings[np.argmin(np.abs(wrap_angle(self.headings - after_yaw)))])

    def headings_along(self, order: np.ndarray) -> np.ndarray:
        """(n,) yaw: fixed ones kept, each free one the copy nearest its predecessor's yaw."""
        yaw = self.fixed.copy()
        previous = self.start_yaw
        for i in order:
            if self.free[i]:
                yaw[i] = self.nearest_heading(previous)
            previous = yaw[i]
        return yaw

    def nearest_neighbour(self) -> tuple[np.ndarray, np.ndarray]:
        """From the start, the cheapest next node with its least-turn heading (lowest index on
        ties)."""
        visited = np.zeros(self.n, bool)
        yaw = self.fixed.copy()
        order = []
        here, here_yaw = 0, self.start_yaw
        for _ in range(self.n):
            to_free = np.abs(wrap_angle(self.headings[None, :] - here_yaw)).min()
            turn = np.where(self.free, to_free, np.abs(wrap_angle(self.fixed - here_yaw)))
            leg = np.where(visited, np.inf, self.dist[here, 1:] + self.W * turn)
            j = int(np.argmin(leg))
            if self.free[j]:
                yaw[j] = self.nearest_heading(here_yaw)
            order.append(j)
            visited[j] = True
            here, here_yaw = j + 1, yaw[j]
        return np.asarray(order, np.int64), yaw

    def pairwise(self, yaw: np.ndarray) -> np.ndarray:
        """(n + 1, n + 1) leg costs with the headings fixed to ``yaw`` (node 0: the start)."""
        yaws = np.concatenate([[self.start_yaw], yaw])
        return self.dist + self.W * np.abs(wrap_angle(yaws[None, :] - yaws[:, None]))

    def improve_by_three_opt(
        self,
        order: np.ndarray,
        yaw: np.ndarray,
        closed: bool,
        time_limit_s: float | None,
        budget: Budget | None = None,
        method: str = "3opt",
    ) -> tuple[np.ndarray, np.ndarray, str]:
        """Up to 20 rounds, each 3-opt run (``method`` "near3opt": with candidate lists) limited to
        ``time_limit_s`` within ``budget`` (None: no budget); no round starts once the budget is
        spent."""
        best = self.cost(order, yaw, closed)
        status = "heuristic"
        # each round: the best order for the current headings, then the headings for it
        for i in range(20):
            if i and budget is not None and budget.spent():
                return order, yaw, "time_limit"
            c = self.pairwise(yaw)
            np.fill_diagonal(c, 0.0)
            initial = np.concatenate([[0], order + 1])
            tour = order_views(c, 0, method, closed, time_limit_s, initial, budget=budget)
            new_order = tour.order[1:] - 1
            new_yaw = self.headings_along(new_order)
            new_cost = self.cost(new_order, new_yaw, closed)
            if tour.status == "time_limit":
                status = "time_limit"
            if new_cost >= best - 1e-12 * max(1.0, best):
                break
            order, yaw, best = new_order, new_yaw, new_cost
        return order, yaw, status

    def solve_ortools(
        self,
        order: np.ndarray,
        yaw: np.ndarray,
        closed: bool,
        time_limit_s: float | None,
        solution_limit: int | None = None,
        budget: Budget | None = None,
    ) -> tuple[np.ndarray, np.ndarray, str]:
        owner_a, yaw_a, groups, arc = self.copies()
        n_nodes = owner_a.size
        if closed:
            end = 0
            int_arc = _scaled_int_costs(arc)
        else:
            end = n_nodes
            int_arc = np.zeros((n_nodes + 1, n_nodes + 1), np.int64)
            int_arc[:n_nodes, :n_nodes] = _scaled_int_costs(arc)
        if time_limit_s is None:
            time_limit_s = default_ortools_time_limit_s(n_nodes, solution_limit)
        if budget is not None:
            time_limit_s = budget.seconds(time_limit_s)
        warm = self.copies_of(order, yaw, owner_a, yaw_a)
        route, status = _solve_routing(int_arc, 0, end, groups, warm, time_limit_s, solution_limit)
        return self.better(route, owner_a, yaw_a, order, yaw, closed, status)

    def copies(self) -> tuple[np.ndarray, np.ndarray, list[list[int]], np.ndarray]:
        """Routing nodes: 0 the start, then each node's heading copies (one for a fixed
        heading). Returns each copy's owner (-1 for the start) and yaw, the groups of copies of
        each free node, and the arc costs between copies."""
        owner, yaw = heading_copies(self.fixed, self.headings)
        owner_a, yaw_a = np.r_[-1, owner], np.r_[self.start_yaw, yaw]
        bounds = np.searchsorted(owner, np.arange(self.n + 1)) + 1  # node i: [b_i, b_i+1)
        groups = [list(range(bounds[i], bounds[i + 1])) for i in np.flatnonzero(self.free)]
        stop = owner_a + 1  # row of self.dist: 0 for the start
        arc = self.dist[stop[:, None], stop[None, :]] + self.W * np.abs(
            wrap_angle(yaw_a[None, :] - yaw_a[:, None])
        )
        return owner_a, yaw_a, groups, arc

    def copies_of(self, order, yaw, owner_a, yaw_a) -> list[int]:
        """The copy of each node of a tour (its owner at its yaw)."""
        out = []
        for i in order:
            candidates = np.flatnonzero(owner_a == i)
            if self.free[i]:
                candidates = candidates[np.isclose(yaw_a[candidates], yaw[i], atol=1e-12)]
            out.append(int(candidates[0]))
        return out

    def better(self, route, owner_a, yaw_a, order, yaw, closed, status):
        """The tour of copies ``route`` as (order, yaw, status), or the given tour if that is
        cheaper (integer rounding must not make the float cost worse)."""
        new_order = owner_a[route].astype(np.int64)
        new_yaw = self.fixed.copy()
        new_yaw[new_order] = yaw_a[route]
        if self.cost(new_order, new_yaw, closed) > self.cost(order, yaw, closed):
            return order, yaw, status
        return new_order, new_yaw, status

    def solve_pyvrp(
        self, order: np.ndarray, yaw: np.ndarray, closed: bool, budget: Budget | None, seed: int
    ) -> tuple[np.ndarray, np.ndarray, str]:
        """PyVRP's iterated local search on the copies, a free node's copies one required
        client group (exactly one visited), from the given tour, for
        :func:`pyvrp_iterations` of the copies; deterministic for ``seed``, ``budget`` a
        cap."""
        import pyvrp
        from pyvrp.stop import MaxIterations, MaxRuntime, MultipleCriteria

        owner_a, yaw_a, groups, arc = self.copies()
        n_nodes = owner_a.size
        int_arc = _scaled_int_costs(arc)
        np.fill_diagonal(int_arc, 0)
        if not closed:
            int_arc[:, 0] = 0  # the open path returns to the start for free
        model = pyvrp.Model()
        places = [model.add_location(0, 0) for _ in range(n_nodes)]
        model.add_depot(places[0])
        group_of = {}
        for members in groups:
            group = model.add_client_group(required=True)
            group_of.update(dict.fromkeys(members, group))
        for k in range(1, n_nodes):
            if k in group_of:
                model.add_client(places[k], required=False, group=group_of[k])
            else:
                model.add_client(places[k])
        model.add_vehicle_type(1)
        data = model.data().replace(
            distance_matrices=[int_arc], duration_matrices=[np.zeros_like(int_arc)]
        )
        warm = [k - 1 for k in self.copies_of(order, yaw, owner_a, yaw_a)]  # client indices
        iterations = pyvrp_iterations(n_nodes)
        cap = SOLUTION_BUDGET_TIME_CAP_S if budget is None else budget.remaining_s()
        result = pyvrp.solve(
            data,
            stop=MultipleCriteria([MaxIterations(iterations), MaxRuntime(cap)]),
            seed=int(seed),
            params=_pyvrp_params(n_nodes),
            collect_stats=False,
            initial_solution=pyvrp.Solution(data, [warm]),
        )
        route = [a.idx + 1 for a in result.best.routes()[0] if a.is_client()]
        status = "time_limit" if result.num_iterations < iterations else "heuristic"
        return self.better(route, owner_a, yaw_a, order, yaw, closed, status)
