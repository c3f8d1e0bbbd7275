"""Set cover and maximum coverage: ILP vs greedy vs brute force, honest statuses, bad input."""

import itertools
import time
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from planners.selection import SelectionResult, max_coverage, set_cover

SETCOVER = Path(__file__).resolve().parents[2] / "shared" / "benchmarks" / "setcover"


def brute_force_cover(S, costs):
    """Least cost of a subset of rows covering every column some row covers."""
    S = np.asarray(S, bool)
    need = S.any(axis=0)
    best = np.inf
    for k in range(S.shape[0] + 1):
        for subset in itertools.combinations(range(S.shape[0]), k):
            if S[list(subset)].any(axis=0)[need].all() if subset else not need.any():
                best = min(best, costs[list(subset)].sum())
    return best


def brute_force_max_coverage(S, w, costs, budget):
    S = np.asarray(S, bool)
    best = 0.0
    for k in range(S.shape[0] + 1):
        for subset in itertools.combinations(range(S.shape[0]), k):
            if costs[list(subset)].sum() <= budget + 1e-9:
                best = max(best, w[S[list(subset)].any(axis=0)].sum() if subset else 0.0)
    return best


def covers(S, selected, demand):
    return np.asarray(S, bool)[selected].any(axis=0)[demand].all()


def hand_made():
    # greedy takes row 0 (four new), then rows 1 and 2 (one new each; row 1 wins the tie);
    # rows 1 and 2 alone cover everything
    return np.array(
        [
            [1, 1, 1, 1, 0, 0],
            [1, 1, 0, 0, 1, 0],
            [0, 0, 1, 1, 0, 1],
        ],
        bool,
    )


def test_greedy_exact_selection_and_ilp_beats_it_on_the_hand_made_instance():
    S = sp.csr_matrix(hand_made())
    g = set_cover(S, method="greedy")
    assert g.selected.tolist() == [0, 1, 2] and g.cost == 3.0 and g.status == "heuristic"
    # H(4) = 25/12: the greedy bound is 3 / H(4)
    assert g.bound == pytest.approx(3 * 12 / 25)
    r = set_cover(S)
    assert r.selected.tolist() == [1, 2] and r.cost == 2.0 and r.status == "optimal"
    assert r.bound == pytest.approx(2.0) and r.gap == pytest.approx(0.0, abs=1e-9)
    assert r.covered_weight == 6 and r.uncoverable == 0


def test_greedy_breaks_cost_effectiveness_ties_by_lowest_index_and_uses_costs():
    S = np.array([[1, 1, 0, 0], [0, 0, 1, 1], [1, 1, 1, 1]], bool)
    # row 2 costs 3 for 4 elements (0.75 each); rows 0 and 1 cost 1 for 2 (0.5 each)
    g = set_cover(S, costs=[1.0, 1.0, 3.0], method="greedy")
    assert g.selected.tolist() == [0, 1] and g.cost == 2.0
    g = set_cover(S, costs=[2.0, 2.0, 3.0], method="greedy")
    assert g.selected.tolist() == [2] and g.cost == 3.0


@pytest.mark.parametrize("unit", [True, False])
def test_ilp_equals_brute_force_and_never_uses_more_sets_than_greedy(unit):
    rng = np.random.default_rng(7 if unit else 8)
    for _ in range(25):
        n_sets, n_el = int(rng.integers(1, 13)), int(rng.integers(1, 16))
        S = rng.random((n_sets, n_el)) < rng.uniform(0.1, 0.5)
        costs = np.ones(n_sets) if unit else np.round(rng.uniform(0.5, 5.0, n_sets), 2)
        r = set_cover(sp.csr_matrix(S), None if unit else costs, time_limit_s=5.0)
        g = set_cover(S, None if unit else costs, method="greedy")
        best = brute_force_cover(S, costs)
        need = S.any(axis=0)
        assert r.status == "optimal"
        assert covers(S, r.selected, need) and covers(S, g.selected, need)
        assert r.cost == pytest.approx(best)
        assert r.cost == pytest.approx(costs[r.selected].sum())
        assert r.bound <= r.cost + 1e-9
        assert g.bound <= best + 1e-9  # greedy's H(d) bound is a valid lower bound
        assert r.cost <= g.cost + 1e-9
        if unit:
            assert r.selected.size <= g.selected.size
        assert r.uncoverable == int((~need).sum())


def test_uncoverable_elements_are_ignored_and_counted():
    S = np.array([[1, 0, 0, 1], [0, 0, 0, 1]], bool)
    r = set_cover(S)
    assert r.selected.tolist() == [0] and r.uncoverable == 2 and r.covered_weight == 2


def test_must_cover_restricts_the_demand():
    S = hand_made()
    r = set_cover(S, must_cover=[4, 5])
    assert r.selected.tolist() == [1, 2]
    r = set_cover(S, must_cover=np.array([1, 1, 0, 0, 0, 0], bool))
    assert r.cost == 1.0 and r.covered_weight == 2
    r = set_cover(S, must_cover=np.array([], np.int64))
    assert r.selected.size == 0 and r.cost == 0 and r.status == "optimal"


@pytest.mark.parametrize("method", ["ilp", "greedy"])
def test_must_cover_an_uncoverable_element_names_it(method):
    S = np.array([[1, 0, 0], [1, 0, 1]], bool)
    with pytest.raises(ValueError, match=r"must_cover demands element 1, which no set covers"):
        set_cover(S, method=method, must_cover=[0, 1, 2])
    with pytest.raises(ValueError, match="element 1"):
        set_cover(S, method=method, must_cover=np.array([True, True, False]))
    with pytest.raises(ValueError, match=r"element 5, outside \[0, 3\)"):
        set_cover(S, method=method, must_cover=[5])


def test_time_limit_status_is_honest_on_a_hard_random_instance():
    # unit costs, 1,000 sets of about 4 of 200 elements: like OR-Library scp4x, not provable
    # in 0.5 s (HiGHS stays near a bound of 32 against 38 for minutes)
    rng = np.random.default_rng(0)
    S = sp.random(1000, 200, density=0.02, random_state=rng, format="csr") > 0
    began = time.perf_counter()
    r = set_cover(S, time_limit_s=0.5)
    elapsed = time.perf_counter() - began
    assert r.status == "time_limit"
    # before the root LP finishes the bound is still 0 and the gap 100 %
    assert 0 <= r.bound < r.cost and r.gap == pytest.approx((r.cost - r.bound) / r.cost)
    assert 0 < r.gap <= 1
    assert covers(S.toarray(), r.selected, S.toarray().any(axis=0))
    assert r.cost <= set_cover(S, method="greedy").cost
    assert elapsed < 5.0


@pytest.mark.skipif(not (SETCOVER / "scp41.txt").is_file(), reason="shared benchmarks absent")
def test_time_limit_status_is_honest_on_scp41():
    from experiments.bench_solvers import read_orlib_setcover

    S, costs = read_orlib_setcover(SETCOVER / "scp41.txt")
    r = set_cover(S, time_limit_s=0.2)  # unit costs: best known 38, not provable in 0.2 s
    assert r.status == "time_limit" and r.bound <= 38 <= r.cost and r.gap > 0
    r = set_cover(S, costs, time_limit_s=10.0)  # real costs: optimum 429, easy for HiGHS
    assert r.status == "optimal" and r.cost == 429 and r.bound == pytest.approx(429)


@pytest.mark.parametrize("bad, match", [
    ([1.0, -1.0, 1.0], r"costs\[1\] = -1.0"),
    ([1.0, np.nan, 1.0], r"costs\[1\] = nan"),
    ([1.0, 1.0], r"costs must have shape \(n_sets,\) = \(3,\)"),
])  # fmt: skip
def test_bad_costs_are_named(bad, match):
    with pytest.raises(ValueError, match=match):
        set_cover(hand_made(), costs=bad)
    with pytest.raises(ValueError, match=match):
        max_coverage(hand_made(), np.ones(6), 2, costs=bad)


def test_bad_method_time_limit_and_matrix():
    with pytest.raises(
        ValueError, match=r"unknown selection method 'lp'; known: \('ilp', 'greedy'\)"
    ):
        set_cover(hand_made(), method="lp")
    with pytest.raises(ValueError, match="time_limit_s must be finite and > 0; got 0"):
        set_cover(hand_made(), time_limit_s=0)
    with pytest.raises(ValueError, match="only 0/1"):
        set_cover(np.array([[0.0, 2.0]]))
    with pytest.raises(ValueError, match="unknown selection status"):
        SelectionResult(np.array([0]), 1.0, "done", 1.0, 0.0)


def test_max_coverage_hand_made():
    S = hand_made()
    w = np.array([1, 1, 1, 1, 1, 1], float)
    g = max_coverage(S, w, 2, method="greedy")
    assert g.selected.tolist() == [0, 1] and g.covered_weight == 5 and g.status == "heuristic"
    r = max_coverage(S, w, 2)
    assert r.selected.tolist() == [1, 2] and r.covered_weight == 6 and r.status == "optimal"
    assert r.cost == 2 and r.bound == pytest.approx(6)
    r = max_coverage(S, w, 1)
    assert r.selected.tolist() == [0] and r.covered_weight == 4
    assert max_coverage(S, w, 0).selected.size == 0


@pytest.mark.parametrize("unit", [True, False])
def test_max_coverage_ilp_equals_brute_force_and_beats_greedy(unit):
    rng = np.random.default_rng(11 if unit else 12)
    for _ in range(20):
        n_sets, n_el = int(rng.integers(1, 11)), int(rng.integers(1, 15))
        S = rng.random((n_sets, n_el)) < rng.uniform(0.1, 0.5)
        w = np.round(rng.uniform(0, 3, n_el), 2)
        costs = np.ones(n_sets) if unit else np.round(rng.uniform(0.5, 3.0, n_sets), 1)
        budget = float(rng.integers(1, 4)) if unit else float(np.round(rng.uniform(0.5, 6), 1))
        c = None if unit else costs
        r = max_coverage(sp.csr_matrix(S), w, budget, costs=c, time_limit_s=5.0)
        g = max_coverage(S, w, budget, costs=c, method="greedy")
        best = brute_force_max_coverage(S, w, costs, budget)
        assert r.status == "optimal"
        assert r.covered_weight == pytest.approx(best)
        assert r.covered_weight >= g.covered_weight - 1e-9
        assert r.bound >= r.covered_weight - 1e-9
        assert g.bound >= best - 1e-9  # greedy's bound is a valid upper bound
        for res in (r, g):
            assert res.cost == pytest.approx(costs[res.selected].sum())
            assert res.cost <= budget + 1e-9
            assert res.covered_weight == pytest.approx(w[S[res.selected].any(axis=0)].sum())


def test_max_coverage_bad_input_is_named():
    S = hand_made()
    with pytest.raises(ValueError, match=r"weights must have shape \(n_elements,\) = \(6,\)"):
        max_coverage(S, np.ones(5), 2)
    with pytest.raises(ValueError, match=r"weights\[2\] = -1.0"):
        max_coverage(S, [1, 1, -1, 1, 1, 1], 2)
    with pytest.raises(ValueError, match="budget must be finite and >= 0; got -1"):
        max_coverage(S, np.ones(6), -1)
    with pytest.raises(ValueError, match="budget must be finite and >= 0; got nan"):
        max_coverage(S, np.ones(6), float("nan"))


def test_ilp_equals_scipy_milp_on_view_like_instances():
    # regression: a HiGHS MIP start once made it claim "optimal" below the true optimum
    from scipy.optimize import Bounds, LinearConstraint, milp

    rng = np.random.default_rng(7)
    for _ in range(3):
        n_sets, n_el = 80, 150
        rows = np.repeat(np.arange(n_sets), 12)
        cols = (rows * 15 // 8 + rng.integers(-12, 12, rows.size)) % n_el
        S = sp.csr_matrix((np.ones(rows.size, bool), (rows, cols)), shape=(n_sets, n_el))
        result = set_cover(S, method="ilp", time_limit_s=20.0)
        covered = np.flatnonzero(np.asarray(S.sum(axis=0)).ravel() > 0)
        A = S[:, covered].T.astype(float)
        ref = milp(
            np.ones(n_sets),
            constraints=LinearConstraint(A, lb=1, ub=np.inf),
            integrality=np.ones(n_sets),
            bounds=Bounds(0, 1),
            options={"time_limit": 20.0},
        )
        assert ref.status == 0, ref.message
        assert result.status == "optimal"
        assert result.cost == pytest.approx(ref.fun)
        assert result.bound == pytest.approx(result.cost)
