"""Ordering view points: nearest neighbour, 3-opt and 2-opt/Or-opt on any square cost matrix.

Open paths (the default: start at ``start``, end anywhere) are solved as closed tours with a
dummy node that every node reaches for free and that leads only to ``start``; costs may be
asymmetric, so a reversed segment is re-priced in its new direction.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

__all__ = ["TourResult", "order_views", "tour_cost", "as_cost_matrix", "TOUR_METHODS"]

TOUR_METHODS = ("nn", "3opt", "2opt")

#: Tour statuses: ``heuristic`` (a construction, no local optimality claimed),
#: ``local_optimum`` (no improving move of the method's neighbourhood is left),
#: ``time_limit`` (stopped at the time limit with its best tour), ``optimal`` (proved).
TOUR_STATUSES = ("heuristic", "local_optimum", "time_limit", "optimal")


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
    method: str = "3opt",
    return_to_start: bool = False,
    time_limit_s: float | None = None,
    initial: np.ndarray | None = None,
) -> TourResult:
    """Order nodes to visit them all from ``start`` at low total cost.

    Parameters
    ----------
    cost : (n, n) array
        Any square matrix of non-negative finite costs (asymmetric allowed); the diagonal is
        ignored.
    start : int
        The first node.
    method : {"nn", "3opt", "2opt"}
        ``nn``: nearest neighbour from ``start`` (lowest index on ties). ``3opt``: 3-opt local
        search (all seven reconnections of three removed edges) from ``initial`` or the nearest
        neighbour tour. ``2opt``: the cheaper 2-opt plus Or-opt (moving segments of up to three
        nodes) for large instances.
    return_to_start : bool
        Closed tour if true; open path ending anywhere if false.
    time_limit_s : float, optional
        Stop the local search when it runs out; the status is then ``time_limit``.
    initial : (n,) int, optional
        Starting tour for the local search (must start with ``start``).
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
    if method == "nn":
        return TourResult(order, tour_cost(c, order, return_to_start), "heuristic")
    if n <= 3:
        order = _brute_force(c, start, return_to_start)
        return TourResult(order, tour_cost(c, order, return_to_start), "optimal")

    deadline = None if time_limit_s is None else time.perf_counter() + time_limit_s
    closed, tour = _as_closed(c, order, return_to_start)
    search = _three_opt if method == "3opt" else _two_opt_or_opt
    tour, finished = search(closed, tour, deadline)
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


def _three_opt(c: np.ndarray, tour: np.ndarray, deadline: float | None):
    """3-opt over all (j, k) for each i, vectorised; first improving i, best (j, k, case)."""
    n = tour.size
    eps = _tolerance(c)
    all_j, all_k = np.triu_indices(n, k=1)
    improved = True
    while improved:
        improved = False
        for i in range(n - 2):
            if deadline is not None and time.perf_counter() > deadline:
                return tour, False
            keep = (all_j > i) & (all_j < n - 1)
            j, k = all_j[keep], all_k[keep]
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


def _two_opt_or_opt(c: np.ndarray, tour: np.ndarray, deadline: float | None):
    """2-opt (reverse a segment) and Or-opt (move 1-3 consecutive nodes, either direction)."""
    n = tour.size
    eps = _tolerance(c)
    improved = True
    while improved:
        improved = False
        for i in range(n - 1):
            if deadline is not None and time.perf_counter() > deadline:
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
