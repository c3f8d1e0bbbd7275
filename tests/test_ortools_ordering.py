"""OR-Tools ordering: brute force on tiny instances, never worse than nearest neighbour, heading
copies, honest statuses, bad input."""

import importlib.util
import itertools
from pathlib import Path

import numpy as np
import pytest

from planners.ordering import (
    HeadingTourResult,
    order_views,
    order_views_with_headings,
    tour_cost,
)
from replan.geometry import wrap_angle

TSPLIB = Path(__file__).resolve().parents[2] / "shared" / "benchmarks" / "tsplib"
HAS_ELKAI = importlib.util.find_spec("elkai") is not None


def brute_force(cost, start, closed):
    """Least cost over all orders, vectorised over the permutations."""
    n = len(cost)
    others = [i for i in range(n) if i != start]
    perms = np.array(list(itertools.permutations(others)), np.int64).reshape(-1, n - 1)
    orders = np.hstack([np.full((perms.shape[0], 1), start), perms])
    costs = cost[orders[:, :-1], orders[:, 1:]].sum(axis=1)
    if closed:
        costs = costs + cost[orders[:, -1], start]
    return float(costs.min())


@pytest.mark.parametrize("closed", [False, True])
def test_ortools_equals_brute_force_on_small_asymmetric_instances(closed):
    rng = np.random.default_rng(5 if closed else 6)
    for n in (4, 6, 8, 9):
        c = rng.random((n, n)) * 10
        start = int(rng.integers(n))
        r = order_views(c, start, "ortools", closed, time_limit_s=0.3)
        assert r.order[0] == start and sorted(r.order.tolist()) == list(range(n))
        assert r.cost == pytest.approx(tour_cost(c, r.order, closed))
        assert r.cost == pytest.approx(brute_force(c, start, closed), rel=1e-9)
        assert r.status == "time_limit"


@pytest.mark.parametrize("closed", [False, True])
def test_ortools_never_worse_than_nearest_neighbour(closed):
    rng = np.random.default_rng(9)
    for _ in range(4):
        n = int(rng.integers(10, 40))
        c = rng.random((n, n)) * rng.uniform(1e-3, 1e3)
        nn = order_views(c, 0, "nn", closed)
        r = order_views(c, 0, "ortools", closed, time_limit_s=0.3)
        assert sorted(r.order.tolist()) == list(range(n))
        assert r.cost <= nn.cost
        # from a given initial tour too
        three = order_views(c, 0, "3opt", closed)
        warm = order_views(c, 0, "ortools", closed, time_limit_s=0.3, initial=three.order)
        assert warm.cost <= three.cost


def test_ortools_tiny_instances_are_solved_exactly():
    assert order_views([[0.0]], 0, "ortools").order.tolist() == [0]
    r = order_views([[0, 1, 5], [5, 0, 1], [1, 5, 0]], 0, "ortools", return_to_start=True)
    assert r.status == "optimal" and r.cost == 3


@pytest.mark.skipif(not (TSPLIB / "eil51.tsp").is_file(), reason="shared benchmarks absent")
def test_ortools_is_close_to_optimal_on_eil51():
    from experiments.bench_solvers import read_tsplib, tsplib_distances

    c = tsplib_distances(read_tsplib(TSPLIB / "eil51.tsp"))
    r = order_views(c, 0, "ortools", return_to_start=True, time_limit_s=2.0)
    assert 426 <= r.cost <= 426 * 1.02


@pytest.mark.parametrize("bad, match", [
    (np.ones((2, 3)), r"square matrix; got shape \(2, 3\)"),
    ([[0.0, -1.0], [1.0, 0.0]], r"non-negative; cost\[0, 1\] = -1.0"),
    ([[0.0, np.nan], [1.0, 0.0]], r"finite; cost\[0, 1\] = nan"),
])  # fmt: skip
def test_bad_cost_matrix_is_named(bad, match):
    with pytest.raises(ValueError, match=match):
        order_views(bad, 0, "ortools")


def test_bad_method_and_time_limit():
    c = np.ones((5, 5))
    with pytest.raises(ValueError, match="unknown ordering method 'or-tools'; known:"):
        order_views(c, 0, "or-tools")
    with pytest.raises(ValueError, match="time_limit_s must be positive; got -1"):
        order_views(c, 0, "ortools", time_limit_s=-1)


@pytest.mark.skipif(HAS_ELKAI, reason="elkai is installed")
def test_lkh_without_elkai_says_how_to_install_it():
    with pytest.raises(ImportError, match="pip install elkai"):
        order_views(np.ones((5, 5)), 0, "lkh")


@pytest.mark.skipif(not HAS_ELKAI, reason="elkai (optional) is not installed")
@pytest.mark.parametrize("closed", [False, True])
def test_lkh_equals_brute_force(closed):
    rng = np.random.default_rng(2)
    c = rng.random((8, 8)) * 10
    r = order_views(c, 0, "lkh", closed)
    assert r.cost == pytest.approx(brute_force(c, 0, closed))


# --- free headings -----------------------------------------------------------------------


def heading_cost(pos, yaw, order, start, W, closed):
    p = np.vstack([start[None, :3], pos[order]])
    y = np.concatenate([[start[3]], yaw[order]])
    if closed:
        p, y = np.vstack([p, start[None, :3]]), np.append(y, start[3])
    return (
        np.linalg.norm(np.diff(p, axis=0), axis=1).sum() + W * np.abs(wrap_angle(np.diff(y))).sum()
    )


def brute_force_headings(pos, fixed, W, start, K, closed):
    free = np.flatnonzero(np.isnan(fixed))
    headings = wrap_angle(2 * np.pi * np.arange(K) / K)
    best = np.inf
    for choice in itertools.product(headings, repeat=free.size):
        yaw = fixed.copy()
        yaw[free] = choice
        for order in itertools.permutations(range(len(pos))):
            best = min(best, heading_cost(pos, yaw, list(order), start, W, closed))
    return best


def test_turning_dominates_and_forces_the_heading_of_a_free_node():
    # start facing 0.2 rad; F (free) then C (fixed at 1.4 rad). Turning 1.2 rad in all is only
    # possible with F at pi/4, the one copy of K = 8 between 0.2 and 1.4; with W = 100 this
    # beats every other heading and order.
    start = np.array([0.0, 0.0, 0.0, 0.2])
    pos = np.array([[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    fixed = np.array([np.nan, 1.4])
    r = order_views_with_headings(pos, fixed, 100.0, start, K=8, time_limit_s=0.5)
    assert r.order.tolist() == [0, 1]
    assert r.yaw[0] == pytest.approx(np.pi / 4) and r.yaw[1] == 1.4
    assert r.cost == pytest.approx(2.0 + 100.0 * 1.2)
    h = order_views_with_headings(pos, fixed, 100.0, start, K=8, method="3opt")
    assert h.status == "heuristic" and h.cost >= r.cost


def test_turning_reorders_the_visits():
    # A is nearer but faces backwards (pi), B farther faces forwards (0): with W = 10 visiting B
    # first turns once (pi) instead of twice
    start = np.array([0.0, 0.0, 0.0, 0.0])
    pos = np.array([[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    for method in ("ortools", "pyvrp", "3opt"):
        r = order_views_with_headings(
            pos, np.array([np.pi, 0.0]), 10.0, start, method=method, time_limit_s=0.3
        )
        assert r.order.tolist() == [1, 0]
        assert r.cost == pytest.approx(3.0 + 10.0 * np.pi)


@pytest.mark.parametrize("method", ["ortools", "pyvrp"])
@pytest.mark.parametrize("closed", [False, True])
def test_heading_copies_equal_brute_force(closed, method):
    rng = np.random.default_rng(21 if closed else 22)
    for _ in range(3):
        pos = rng.random((5, 3)) * 4
        fixed = rng.uniform(-np.pi, np.pi, 5)
        fixed[rng.choice(5, 2, replace=False)] = np.nan
        start = np.append(rng.random(3), rng.uniform(-np.pi, np.pi))
        W = float(rng.uniform(0.5, 3.0))
        r = order_views_with_headings(pos, fixed, W, start, K=4, method=method,
                                      return_to_start=closed, time_limit_s=0.3)  # fmt: skip
        assert sorted(r.order.tolist()) == list(range(5))
        fixed_nodes = ~np.isnan(fixed)
        assert np.array_equal(r.yaw[fixed_nodes], wrap_angle(fixed[fixed_nodes]))
        assert r.cost == pytest.approx(heading_cost(pos, r.yaw, r.order, start, W, closed))
        assert r.cost == pytest.approx(brute_force_headings(pos, fixed, W, start, 4, closed))
        h = order_views_with_headings(pos, fixed, W, start, K=4, method="3opt",
                                      return_to_start=closed)  # fmt: skip
        assert h.cost >= r.cost - 1e-9
        assert h.cost == pytest.approx(heading_cost(pos, h.yaw, h.order, start, W, closed))


@pytest.mark.parametrize("method", ["ortools", "pyvrp"])
def test_large_heading_tour_is_candidate_list_three_opt_with_no_search(method):
    """Above max_3opt_nodes every method gives the 3-opt rounds' tour (candidate lists), as
    a heuristic; below it the search follows and is never worse."""
    rng = np.random.default_rng(8)
    pos = rng.random((40, 3)) * 20
    fixed = rng.uniform(-np.pi, np.pi, 40)
    fixed[rng.choice(40, 15, replace=False)] = np.nan
    start = np.array([0.0, 0.0, 0.0, 0.3])
    kw = dict(K=4, solution_limit=5, max_3opt_nodes=39)
    large = order_views_with_headings(pos, fixed, 1.1, start, method=method, **kw)
    plain = order_views_with_headings(pos, fixed, 1.1, start, method="3opt", **kw)
    assert large.status == plain.status == "heuristic"
    np.testing.assert_array_equal(large.order, plain.order)
    assert large.cost == pytest.approx(heading_cost(pos, large.yaw, large.order, start, 1.1, False))
    kw["max_3opt_nodes"] = 40
    searched = order_views_with_headings(pos, fixed, 1.1, start, method=method, **kw)
    full = order_views_with_headings(pos, fixed, 1.1, start, method="3opt", **kw)
    assert searched.cost <= full.cost + 1e-9


def test_heading_tour_uses_given_distances():
    # straight lines say 0 -> 1 -> 2, the given transit lengths make 0 -> 2 -> 1 cheaper
    pos = np.array([[1.0, 0, 0], [2.0, 0, 0]])
    d = np.array([[0, 1, 5], [1, 0, 5], [1, 5, 0]], float)
    d[0, 2], d[2, 1] = 1.0, 1.0
    r = order_views_with_headings(pos, np.array([0.0, 0.0]), 1.0, np.zeros(4), distances_m=d,
                                  time_limit_s=0.3)  # fmt: skip
    assert r.order.tolist() == [1, 0] and r.cost == pytest.approx(2.0)


def test_heading_tour_bad_input():
    pos, fixed, start = np.zeros((3, 3)), np.full(3, np.nan), np.zeros(4)
    with pytest.raises(ValueError, match=r"positions must have shape \(n, 3\)"):
        order_views_with_headings(np.zeros((3, 2)), fixed, 1.0, start)
    with pytest.raises(ValueError, match=r"fixed_yaw must have shape \(n,\) = \(3,\)"):
        order_views_with_headings(pos, np.zeros(2), 1.0, start)
    with pytest.raises(ValueError, match=r"fixed_yaw\[1\] = inf"):
        order_views_with_headings(pos, np.array([0, np.inf, 0]), 1.0, start)
    with pytest.raises(ValueError, match="W must be finite and >= 0; got -1"):
        order_views_with_headings(pos, fixed, -1.0, start)
    with pytest.raises(ValueError, match="K .* must be an integer >= 1; got 0"):
        order_views_with_headings(pos, fixed, 1.0, start, K=0)
    with pytest.raises(ValueError, match="unknown heading ordering method 'nn'"):
        order_views_with_headings(pos, fixed, 1.0, start, method="nn")
    with pytest.raises(ValueError, match=r"distances_m must have shape \(n \+ 1, n \+ 1\)"):
        order_views_with_headings(pos, fixed, 1.0, start, distances_m=np.ones((3, 3)))
    with pytest.raises(ValueError, match=r"cost must be non-negative"):
        order_views_with_headings(pos, fixed, 1.0, start, distances_m=-np.ones((4, 4)))
    with pytest.raises(ValueError, match="unknown tour status"):
        HeadingTourResult(np.array([0]), np.array([0.0]), 0.0, "done")


def test_heading_tour_with_no_nodes():
    r = order_views_with_headings(np.zeros((0, 3)), np.zeros(0), 1.0, np.zeros(4))
    assert r.order.size == 0 and r.cost == 0.0


# --- PyVRP ---------------------------------------------------------------------------------


@pytest.mark.parametrize("closed", [False, True])
def test_pyvrp_equals_brute_force_on_small_asymmetric_instances(closed):
    rng = np.random.default_rng(3)
    for _ in range(4):
        n = int(rng.integers(5, 9))
        c = rng.random((n, n)) * 10
        start = int(rng.integers(n))
        r = order_views(c, start, "pyvrp", closed)
        assert r.order[0] == start and sorted(r.order.tolist()) == list(range(n))
        assert r.cost == pytest.approx(tour_cost(c, r.order, closed))
        assert r.cost == pytest.approx(brute_force(c, start, closed))
        assert r.status == "heuristic"


def test_pyvrp_is_deterministic_for_a_seed_and_never_worse_than_its_start():
    rng = np.random.default_rng(4)
    xy = rng.random((60, 2)) * 100
    c = np.linalg.norm(xy[:, None] - xy[None], axis=2)
    a, b = (order_views(c, 0, "pyvrp", seed=7) for _ in range(2))
    assert a.order.tolist() == b.order.tolist()
    three = order_views(c, 0, "3opt")
    assert order_views(c, 0, "pyvrp", initial=three.order).cost <= three.cost + 1e-9


def test_pyvrp_stopped_by_its_time_limit_says_so():
    rng = np.random.default_rng(5)
    xy = rng.random((150, 2)) * 100
    c = np.linalg.norm(xy[:, None] - xy[None], axis=2)
    r = order_views(c, 0, "pyvrp", time_limit_s=0.05)
    assert r.status == "time_limit" and sorted(r.order.tolist()) == list(range(150))


def test_pyvrp_heading_tour_is_deterministic_and_never_worse_than_three_opt():
    rng = np.random.default_rng(23)
    pos = rng.random((40, 3)) * 10
    fixed = rng.uniform(-np.pi, np.pi, 40)
    fixed[rng.choice(40, 20, replace=False)] = np.nan
    start = np.array([0.0, 0.0, 0.0, 0.0])
    a, b = (order_views_with_headings(pos, fixed, 1.1, start, K=4, method="pyvrp", seed=3)
            for _ in range(2))  # fmt: skip
    assert a.order.tolist() == b.order.tolist() and np.array_equal(a.yaw, b.yaw)
    assert a.status == "heuristic"
    three = order_views_with_headings(pos, fixed, 1.1, start, K=4, method="3opt")
    assert a.cost <= three.cost + 1e-9
    assert a.cost == pytest.approx(heading_cost(pos, a.yaw, a.order, start, 1.1, False))
