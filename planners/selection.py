"""Choosing which candidate view points to fly: the paper's screening (Algorithm 1), set cover
and maximum coverage (exact with HiGHS, or greedy).

This is the one module that wraps HiGHS (highspy).
"""

from __future__ import annotations

import ctypes
import heapq
import math
import os
import sys
from dataclasses import dataclass

import highspy
import numpy as np
import scipy.sparse as sp

__all__ = [
    "screen_views",
    "screen_views_literal",
    "as_coverage_matrix",
    "SelectionResult",
    "SELECTION_METHODS",
    "SELECTION_STATUSES",
    "set_cover",
    "max_coverage",
]

SELECTION_METHODS = ("ilp", "greedy")

#: ``optimal`` (proved by HiGHS within ``mip_rel_gap``), ``time_limit`` (HiGHS stopped at the
#: time limit: its best solution, with the dual bound and gap), ``infeasible`` (HiGHS proved no
#: solution exists), ``heuristic`` (greedy: no optimality claimed).
SELECTION_STATUSES = ("optimal", "time_limit", "infeasible", "heuristic")


def as_coverage_matrix(S, name: str = "S") -> sp.csr_matrix:
    """Validate a (n_sets, n_elements) coverage matrix and return it as a boolean CSR matrix.

    Raises
    ------
    ValueError
        If it is not 2-D or holds values other than 0 and 1 (or NaN).
    """
    m = sp.csr_matrix(S)
    if m.ndim != 2:
        raise ValueError(f"{name} must be 2-D (n_sets, n_elements); got {m.ndim}-D")
    data = m.data
    if data.size and not np.isin(data, (0, 1)).all():
        bad = data[~np.isin(data, (0, 1))][0]
        raise ValueError(f"{name} must hold only 0/1 (bool) entries; found {bad}")
    m = sp.csr_matrix(m, dtype=bool)
    m.eliminate_zeros()
    m.sort_indices()
    return m


def screen_views(S, min_cover: int) -> np.ndarray:
    """Algorithm 1 of the paper: greedily select view points while one covers more than M faces.

    Returns exactly what a literal transcription returns (:func:`screen_views_literal`): while
    max(t) > M, take k = argmax t (the lowest index on ties), select it, and remove the faces k
    covers from every candidate. The counts t are kept exact instead of recomputed: when k is
    selected, every candidate covering one of the faces k newly covers loses one per such
    face, found through the matrix's columns (CSC). That is O(nnz) in all plus one vectorised
    argmax per selection, against the transcription's O(N^2) per selection; it measured about
    9x faster than a lazy max-heap, whose stale pops run in Python.

    Parameters
    ----------
    S : (n_candidates, n_faces) sparse or dense bool
        s_ij = 1 if candidate i covers face j.
    min_cover : int
        The threshold M (>= 0): a candidate is selected only while it covers more than M faces.

    Returns
    -------
    (k,) int64: selected candidate indices in selection order.
    """
    if isinstance(min_cover, bool) or int(min_cover) != min_cover or min_cover < 0:
        raise ValueError(f"min_cover (M) must be a non-negative integer; got {min_cover!r}")
    m = as_coverage_matrix(S)
    by_face = m.tocsc()
    n = m.shape[0]
    counts = np.diff(m.indptr).astype(np.int64)
    uncovered = np.ones(m.shape[1], dtype=bool)
    selected: list[int] = []
    while n:
        k = int(np.argmax(counts))  # the lowest index among the largest, as Algorithm 1
        if counts[k] <= min_cover:
            break
        selected.append(k)
        cols = m.indices[m.indptr[k] : m.indptr[k + 1]]
        new = cols[uncovered[cols]]
        uncovered[new] = False
        lo, lengths = by_face.indptr[new], np.diff(by_face.indptr)[new]
        at = np.repeat(lo - np.cumsum(lengths) + lengths, lengths) + np.arange(lengths.sum())
        counts -= np.bincount(by_face.indices[at], minlength=n)
    return np.asarray(selected, dtype=np.int64)


def screen_views_literal(S, min_cover: int) -> np.ndarray:
    """Algorithm 1 transcribed literally on a dense matrix: the reference for :func:`screen_views`.

    O(n_candidates * n_faces) per selection; for tests and benchmarks only.
    """
    s = np.asarray(sp.csr_matrix(S, dtype=bool).toarray(), dtype=np.int64)
    t = s.sum(axis=1)
    selected = []
    while t.size and t.max() > min_cover:
        k = int(np.argmax(t))
        selected.append(k)
        s = (1 - s[k][None, :]) * s
        t = s.sum(axis=1)
    return np.asarray(selected, dtype=np.int64)


@dataclass(frozen=True)
class SelectionResult:
    """The sets (candidate view points) a selection solver chose, with its claim about them.

    Attributes
    ----------
    selected : (k,) int64
        Chosen set indices, each once: in selection order for ``greedy``, ascending for ``ilp``.
    cost : float
        Total cost of the chosen sets.
    status : str
        One of :data:`SELECTION_STATUSES`.
    bound : float
        :func:`set_cover`: a lower bound on the optimal cost (HiGHS's dual bound; for greedy,
        ``cost / H(d)``). :func:`max_coverage`: an upper bound on the best coverable weight.
    gap : float
        Relative distance to the bound: ``(cost - bound) / cost`` for set cover (HiGHS's
        definition of ``mip_gap``), ``(bound - covered_weight) / covered_weight`` for maximum
        coverage; 0 when both numbers are 0.
    covered_weight : float
        Total weight of the elements the chosen sets cover (:func:`set_cover`: the number of
        demanded elements covered, each of weight 1).
    uncoverable : int
        Number of elements no set covers at all; they are ignored unless ``must_cover`` demands
        one, which is an error.
    """

    selected: np.ndarray
    cost: float
    status: str
    bound: float
    gap: float
    covered_weight: float = float("nan")
    uncoverable: int = 0

    def __post_init__(self) -> None:
        if self.status not in SELECTION_STATUSES:
            raise ValueError(
                f"unknown selection status {self.status!r}; known: {SELECTION_STATUSES}"
            )
        sel = np.asarray(self.selected, dtype=np.int64)
        if sel.ndim != 1:
            raise ValueError(f"selected must be 1-D; got shape {sel.shape}")
        if np.unique(sel).size != sel.size:
            raise ValueError(f"selected lists a set more than once: {sel.tolist()}")
        object.__setattr__(self, "selected", sel)

    def is_optimal(self) -> bool:
        """True if the solver proved the selection optimal (within its ``mip_rel_gap``)."""
        return self.status == "optimal"

    def summary(self) -> str:
        """One line for logs: status, size, cost, bound and gap."""
        return (
            f"{self.status}: {self.selected.size} sets, cost {self.cost:.6g}, "
            f"covered weight {self.covered_weight:.6g}, bound {self.bound:.6g}, "
            f"gap {self.gap:.3%}, {self.uncoverable} uncoverable elements"
        )


def set_cover(
    S,  # noqa: N803
    costs=None,
    method: str = "ilp",
    time_limit_s: float = 10.0,
    must_cover=None,
    mip_rel_gap: float = 0.0,
) -> SelectionResult:
    """Choose sets of least total cost that together cover the demanded elements.

    Parameters
    ----------
    S : (n_sets, n_elements) sparse or dense bool
        s_ij = 1 if set (candidate view) i covers element (face) j: the visibility matrix's
        orientation.
    costs : (n_sets,) float, optional
        Non-negative finite cost per set; default 1 each (minimise the number of views).
    method : {"ilp", "greedy"}
        ``ilp``: the 0-1 program min c.x s.t. sum_{i covers j} x_i >= 1 for every demanded j,
        solved by HiGHS; the greedy solution is kept when HiGHS stops with a worse one, so it
        is never worse than greedy (not passed as a MIP start: see :func:`_solve_mip`).
        ``greedy``: Chvátal's cost-effectiveness greedy, repeatedly the set minimising
        cost / (demanded elements it newly covers), the lowest index on ties; its cost is at
        most H(d) = 1 + 1/2 + ... + 1/d times the optimum, d the largest number of demanded
        elements in one set, so ``bound = cost / H(d)`` is a valid lower bound.
    time_limit_s : float
        HiGHS's wall-clock limit (``ilp`` only). When it stops there the status is
        ``time_limit`` and ``bound``/``gap`` say how far from optimal the answer may be.
    must_cover : (n_elements,) bool or (m,) int, optional
        The elements to cover, as a mask or indices. Default: every element some set covers
        (the others are counted in ``uncoverable`` and ignored).
    mip_rel_gap : float
        HiGHS's relative gap at which it stops and reports ``optimal``; 0 (the default) means
        proved optimal up to HiGHS's absolute tolerance of 1e-6.

    Returns
    -------
    SelectionResult
        ``status`` is ``optimal`` or ``time_limit`` (``ilp``) or ``heuristic`` (``greedy``).

    Raises
    ------
    ValueError
        If ``must_cover`` demands an element no set covers (naming it), or on bad costs, method,
        time limit or gap.
    """
    m = as_coverage_matrix(S)
    n_sets, n_elements = m.shape
    _check_method(method)
    _check_positive("time_limit_s", time_limit_s)
    if not (np.isfinite(mip_rel_gap) and mip_rel_gap >= 0):
        raise ValueError(f"mip_rel_gap must be finite and >= 0; got {mip_rel_gap}")
    c = _as_costs(costs, n_sets)
    coverable = _coverable(m)
    if must_cover is None:
        demand = coverable
    else:
        demand = _element_mask(must_cover, n_elements)
        bad = np.flatnonzero(demand & ~coverable)
        if bad.size:
            raise ValueError(
                f"must_cover demands element {int(bad[0])}, which no set covers "
                f"({bad.size} such elements: {bad[:10].tolist()}{' ...' if bad.size > 10 else ''})"
            )
    uncoverable = int((~coverable).sum())
    sub = m[:, demand].tocsr()
    sub.sort_indices()
    n_demand = sub.shape[1]

    greedy = _greedy_set_cover(sub, c)
    greedy_cost = float(c[greedy].sum())
    if method == "greedy":
        d = int(np.diff(sub.indptr).max()) if n_sets else 0
        bound = greedy_cost / _harmonic(d) if d > 0 else 0.0
        return SelectionResult(
            greedy, greedy_cost, "heuristic", bound, _rel_gap(greedy_cost, bound),
            float(n_demand), uncoverable,
        )  # fmt: skip
    if n_demand == 0:
        return SelectionResult(np.empty(0, np.int64), 0.0, "optimal", 0.0, 0.0, 0.0, uncoverable)

    lp = highspy.HighsLp()
    lp.num_col_ = n_sets
    lp.num_row_ = n_demand
    lp.col_cost_ = c
    lp.col_lower_ = np.zeros(n_sets)
    # a set covering no demanded element can only add cost (or, at zero cost, noise)
    lp.col_upper_ = (np.diff(sub.indptr) > 0).astype(np.float64)
    lp.row_lower_ = np.ones(n_demand)
    lp.row_upper_ = np.full(n_demand, highspy.kHighsInf)
    # the CSR rows of S (one per set) are exactly the columns of the constraint matrix
    _set_colwise(lp, sub.indptr, sub.indices, np.ones(sub.nnz))
    lp.integrality_ = [highspy.HighsVarType.kInteger] * n_sets
    start = np.zeros(n_sets)
    start[greedy] = 1.0
    x, status, bound = _solve_mip(lp, start, time_limit_s, mip_rel_gap)

    selected = greedy
    if x is not None:
        chosen = np.flatnonzero(x[:n_sets] > 0.5)
        covered = np.zeros(n_demand, bool)
        covered[sub[chosen].indices] = True
        if covered.all() and c[chosen].sum() <= greedy_cost:
            selected = chosen
    cost = float(c[selected].sum())
    if status == "optimal" and not np.isfinite(bound):
        bound = cost
    # HiGHS may report a dual bound a tolerance above its incumbent; no valid bound exceeds it
    bound = min(bound, cost)
    return SelectionResult(
        selected, cost, status, bound, _rel_gap(cost, bound), float(n_demand), uncoverable
    )


def max_coverage(
    S,  # noqa: N803
    weights,
    budget: float,
    costs=None,
    method: str = "ilp",
    time_limit_s: float = 10.0,
    mip_rel_gap: float = 0.0,
) -> SelectionResult:
    """Choose sets of total cost at most ``budget`` that cover the most element weight.

    With the default unit costs, ``budget`` is the number of sets allowed (its floor).

    Parameters
    ----------
    S : (n_sets, n_elements) sparse or dense bool
        s_ij = 1 if set i covers element j.
    weights : (n_elements,) float
        Non-negative finite weight per element (e.g. face area, m^2).
    budget : float
        Non-negative total cost allowed.
    costs : (n_sets,) float, optional
        Non-negative finite cost per set; default 1 each.
    method : {"ilp", "greedy"}
        ``ilp``: max w.y s.t. y_j <= sum_{i covers j} x_i, c.x <= budget, x binary,
        0 <= y <= 1, solved by HiGHS, greedy kept if better (never worse than greedy).
        ``greedy``: repeatedly the affordable set of the largest new weight per cost (the lowest
        index on ties; zero-cost sets first), skipping sets that no longer fit; with unequal
        costs the best single affordable set is returned instead when it covers more (Khuller,
        Moss and Naor's modification). With equal costs (k = budget // cost sets allowed)
        greedy covers at least 1 - (1 - 1/k)^k >= 1 - 1/e of the optimum, which gives
        ``bound``; with unequal costs ``bound`` is the total coverable weight.
    time_limit_s : float
        HiGHS's wall-clock limit (``ilp`` only); the status is then ``time_limit``.
    mip_rel_gap : float
        HiGHS's relative gap at which it stops and reports ``optimal``.

    Returns
    -------
    SelectionResult
        ``cost`` is the chosen sets' total cost, ``covered_weight`` their covered weight,
        ``bound`` an upper bound on the best covered weight.

    Raises
    ------
    ValueError
        On weights or costs of the wrong length, negative or NaN; a negative or NaN budget.
    """
    m = as_coverage_matrix(S)
    n_sets, n_elements = m.shape
    _check_method(method)
    _check_positive("time_limit_s", time_limit_s)
    if not (np.isfinite(mip_rel_gap) and mip_rel_gap >= 0):
        raise ValueError(f"mip_rel_gap must be finite and >= 0; got {mip_rel_gap}")
    w = _as_nonnegative_vector("weights", weights, n_elements, "n_elements")
    c = _as_costs(costs, n_sets)
    if isinstance(budget, bool) or not (np.isfinite(budget) and budget >= 0):
        raise ValueError(f"budget must be finite and >= 0; got {budget!r}")
    budget = float(budget)
    coverable = _coverable(m)
    uncoverable = int((~coverable).sum())
    useful = coverable & (w > 0)
    sub = m[:, useful].tocsr()
    sub.sort_indices()
    wu = w[useful]
    n_useful = sub.shape[1]
    slack = 1e-9 * max(1.0, budget)
    affordable = c <= budget + slack

    greedy = _greedy_max_coverage(sub, wu, c, budget + slack)
    greedy_weight = _covered_weight(sub, wu, greedy)
    total = float(wu.sum())
    if method == "greedy":
        bound = total
        uniform = n_sets > 0 and np.all(c == c[0])
        if uniform and greedy_weight < total:
            k = math.inf if c[0] == 0 else math.floor((budget + slack) / c[0])
            if k >= 1:
                ratio = 1.0 - (1.0 - 1.0 / k) ** k if math.isfinite(k) else 1.0 - 1.0 / math.e
                bound = min(total, greedy_weight / ratio)
        return SelectionResult(
            greedy, float(c[greedy].sum()), "heuristic", bound,
            _rel_gap_max(greedy_weight, bound), greedy_weight, uncoverable,
        )  # fmt: skip
    if n_useful == 0 or not affordable.any():
        return SelectionResult(np.empty(0, np.int64), 0.0, "optimal", 0.0, 0.0, 0.0, uncoverable)

    # columns 0..n_sets-1 are x (sets), then y (useful elements); rows: one per useful element
    # (y_j - sum x_i <= 0), then the budget row
    a_x = sp.vstack([-sub.T.astype(np.float64), sp.csr_matrix(c[None, :])])
    a_y = sp.vstack([sp.identity(n_useful, format="csr"), sp.csr_matrix((1, n_useful))])
    a = sp.hstack([a_x, a_y]).tocsc()
    a.eliminate_zeros()
    a.sort_indices()
    lp = highspy.HighsLp()
    lp.num_col_ = n_sets + n_useful
    lp.num_row_ = n_useful + 1
    lp.sense_ = highspy.ObjSense.kMaximize
    lp.col_cost_ = np.concatenate([np.zeros(n_sets), wu])
    lp.col_lower_ = np.zeros(n_sets + n_useful)
    lp.col_upper_ = np.concatenate([affordable.astype(np.float64), np.ones(n_useful)])
    lp.row_lower_ = np.full(n_useful + 1, -highspy.kHighsInf)
    lp.row_upper_ = np.concatenate([np.zeros(n_useful), [budget]])
    _set_colwise(lp, a.indptr, a.indices, a.data)
    lp.integrality_ = [highspy.HighsVarType.kInteger] * n_sets + [
        highspy.HighsVarType.kContinuous
    ] * n_useful
    start = np.zeros(n_sets + n_useful)
    start[greedy] = 1.0
    covered = np.zeros(n_useful)
    covered[sub[greedy].indices] = 1.0
    start[n_sets:] = covered
    x, status, bound = _solve_mip(lp, start, time_limit_s, mip_rel_gap)

    selected = np.sort(greedy)
    if x is not None:
        chosen = np.flatnonzero(x[:n_sets] > 0.5)
        if (
            c[chosen].sum() <= budget + 1e-6 * max(1.0, budget)
            and _covered_weight(sub, wu, chosen) >= greedy_weight
        ):
            selected = chosen
    weight = _covered_weight(sub, wu, selected)
    if status == "optimal" and not np.isfinite(bound):
        bound = weight
    bound = max(bound, weight)
    return SelectionResult(
        selected, float(c[selected].sum()), status, bound, _rel_gap_max(weight, bound), weight,
        uncoverable,
    )  # fmt: skip


def _check_method(method: str) -> None:
    if method not in SELECTION_METHODS:
        raise ValueError(f"unknown selection method {method!r}; known: {SELECTION_METHODS}")


def _check_positive(name: str, value) -> None:
    if isinstance(value, bool) or not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be finite and > 0; got {value!r}")


def _as_nonnegative_vector(name: str, values, n: int, n_name: str) -> np.ndarray:
    v = np.asarray(values, dtype=np.float64)
    if v.shape != (n,):
        raise ValueError(f"{name} must have shape ({n_name},) = ({n},); got {v.shape}")
    bad = np.flatnonzero(~np.isfinite(v) | (v < 0))
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"{name} must be finite and >= 0; {name}[{i}] = {v[i]}")
    return v


def _as_costs(costs, n_sets: int) -> np.ndarray:
    if costs is None:
        return np.ones(n_sets)
    return _as_nonnegative_vector("costs", costs, n_sets, "n_sets")


def _element_mask(must_cover, n_elements: int) -> np.ndarray:
    a = np.asarray(must_cover)
    if a.dtype == bool:
        if a.shape != (n_elements,):
            raise ValueError(
                f"must_cover as a mask must have shape (n_elements,) = ({n_elements},); "
                f"got {a.shape}"
            )
        return a.copy()
    if a.ndim != 1 or (a.size and not np.issubdtype(a.dtype, np.integer)):
        raise ValueError(
            f"must_cover must be a bool mask or a 1-D array of element indices; got {a!r}"
        )
    out_of_range = a[(a < 0) | (a >= n_elements)]
    if out_of_range.size:
        raise ValueError(
            f"must_cover holds element {int(out_of_range[0])}, outside [0, {n_elements})"
        )
    mask = np.zeros(n_elements, bool)
    mask[a.astype(np.int64)] = True
    return mask


def _coverable(m: sp.csr_matrix) -> np.ndarray:
    """(n_elements,) bool: covered by at least one set."""
    covered = np.zeros(m.shape[1], bool)
    covered[m.indices] = True
    return covered


def _harmonic(d: int) -> float:
    return float(np.sum(1.0 / np.arange(1, d + 1)))


def _rel_gap(cost: float, bound: float) -> float:
    if not np.isfinite(bound):
        return float("inf")
    if cost == bound:
        return 0.0
    return (cost - bound) / abs(cost) if cost != 0 else float("inf")


def _rel_gap_max(weight: float, bound: float) -> float:
    if not np.isfinite(bound):
        return float("inf")
    if weight == bound:
        return 0.0
    return (bound - weight) / weight if weight > 0 else float("inf")


def _covered_weight(sub: sp.csr_matrix, w: np.ndarray, chosen: np.ndarray) -> float:
    covered = np.zeros(sub.shape[1], bool)
    covered[sub[np.asarray(chosen, np.int64)].indices] = True
    return float(w[covered].sum())


def _greedy_set_cover(sub: sp.csr_matrix, c: np.ndarray) -> np.ndarray:
    """Chvátal's greedy with a lazy min-heap of cost / new elements.

    A set's ratio only rises as elements get covered, so a popped ratio that is still current
    is the minimum; (ratio, index) keys give the lowest index on ties.
    """
    indptr, indices = sub.indptr, sub.indices
    uncovered = np.ones(sub.shape[1], bool)
    remaining = sub.shape[1]
    counts = np.diff(indptr)
    heap = [(c[i] / counts[i], i) for i in np.flatnonzero(counts).tolist()]
    heapq.heapify(heap)
    selected: list[int] = []
    while remaining and heap:
        ratio, i = heapq.heappop(heap)
        cols = indices[indptr[i] : indptr[i + 1]]
        new = int(uncovered[cols].sum())
        if new == 0:
            continue
        current = c[i] / new
        if current != ratio:
            heapq.heappush(heap, (current, i))
            continue
        selected.append(i)
        uncovered[cols] = False
        remaining -= new
    return np.asarray(selected, dtype=np.int64)


def _greedy_max_coverage(
    sub: sp.csr_matrix, w: np.ndarray, c: np.ndarray, budget: float
) -> np.ndarray:
    """Weight gain per cost greedy (lazy max-heap: gains only fall), plus the best single set."""
    indptr, indices = sub.indptr, sub.indices
    uncovered = np.ones(sub.shape[1], bool)

    def key(i: int, gain: float) -> float:
        return -math.inf if c[i] == 0 else -gain / c[i]

    gains = sub.astype(np.float64) @ w
    heap = [(key(i, gains[i]), i) for i in range(sub.shape[0]) if gains[i] > 0 and c[i] <= budget]
    heapq.heapify(heap)
    selected: list[int] = []
    spent = 0.0
    while heap:
        k, i = heapq.heappop(heap)
        if spent + c[i] > budget:
            continue
        cols = indices[indptr[i] : indptr[i + 1]]
        gain = float(w[cols[uncovered[cols]]].sum())
        if gain <= 0:
            continue
        current = key(i, gain)
        if current != k:
            heapq.heappush(heap, (current, i))
            continue
        selected.append(i)
        spent += c[i]
        uncovered[cols] = False
    greedy = np.asarray(selected, dtype=np.int64)
    if c.size and not np.all(c == c[0]):
        fits = np.flatnonzero((c <= budget) & (gains > 0))
        if fits.size:
            best = int(fits[np.argmax(gains[fits])])
            if gains[best] > _covered_weight(sub, w, greedy):
                return np.asarray([best], dtype=np.int64)
    return greedy


def _set_colwise(lp, start: np.ndarray, index: np.ndarray, value: np.ndarray) -> None:
    lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
    lp.a_matrix_.num_col_ = lp.num_col_
    lp.a_matrix_.num_row_ = lp.num_row_
    lp.a_matrix_.start_ = np.asarray(start, np.int32)
    lp.a_matrix_.index_ = np.asarray(index, np.int32)
    lp.a_matrix_.value_ = np.asarray(value, np.float64)


_BANNER_SILENCED = False


def _new_highs() -> highspy.Highs:
    """A Highs instance; the first one prints a banner to fd 1 before any option can stop it."""
    global _BANNER_SILENCED
    if _BANNER_SILENCED:
        return highspy.Highs()
    _BANNER_SILENCED = True
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError):
        return highspy.Highs()
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        h = highspy.Highs()
        try:
            ctypes.CDLL(None).fflush(None)
        except (OSError, AttributeError):
            pass
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)
    return h


def _solve_mip(
    lp, start: np.ndarray, time_limit_s: float, mip_rel_gap: float
) -> tuple[np.ndarray | None, str, float]:
    """Solve with HiGHS; (column values or None, status, dual bound).

    ``start`` (a feasible solution) is not passed to HiGHS: highspy 1.16's ``setSolution``
    made it report "optimal" with an objective below the true optimum while returning the
    start itself (reproduced on tank's view candidates: 35 claimed, start 52, optimum 43 by
    scipy's milp). The caller keeps the start as its fallback instead.
    """
    del start
    h = _new_highs()
    h.setOptionValue("output_flag", False)
    h.setOptionValue("time_limit", float(time_limit_s))
    h.setOptionValue("mip_rel_gap", float(mip_rel_gap))
    h.passModel(lp)
    h.run()
    model_status = h.getModelStatus()
    statuses = {
        highspy.HighsModelStatus.kOptimal: "optimal",
        highspy.HighsModelStatus.kTimeLimit: "time_limit",
        highspy.HighsModelStatus.kInfeasible: "infeasible",
    }
    if model_status not in statuses:
        raise RuntimeError(f"HiGHS stopped with model status {h.modelStatusToString(model_status)}")
    info = h.getInfo()
    x = None
    # primal_solution_status 2 is kSolutionStatusFeasible
    if info.primal_solution_status == 2:
        x = np.asarray(h.getSolution().col_value, dtype=np.float64)
        objective = float(np.dot(lp.col_cost_, x))
        if not np.isclose(objective, info.objective_function_value, rtol=1e-6, atol=1e-6):
            raise RuntimeError(
                f"HiGHS's solution costs {objective} but it reports objective "
                f"{info.objective_function_value}: refusing an inconsistent answer"
            )
    return x, statuses[model_status], float(info.mip_dual_bound)
