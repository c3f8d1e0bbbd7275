"""Tour ordering: validity, never worse than nearest neighbour, brute force on tiny instances."""

import itertools
from pathlib import Path

import numpy as np
import pytest

from planners.budget import Budget
from planners.ordering import order_views, tour_cost

TSPLIB = Path(__file__).resolve().parents[2] / "shared" / "benchmarks" / "tsplib"


def brute_force(cost, start, closed):
    n = len(cost)
    others = [i for i in range(n) if i != start]
    return min(tour_cost(cost, [start, *p], closed) for p in itertools.permutations(others))


@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize("method", ["3opt", "near3opt", "2opt"])
def test_local_search_never_worse_than_nearest_neighbour(method, closed):
    rng = np.random.default_rng(0)
    for _ in range(20):
        n = int(rng.integers(4, 30))
        c = rng.random((n, n)) * 10  # asymmetric
        start = int(rng.integers(n))
        nn = order_views(c, start, "nn", closed)
        r = order_views(c, start, method, closed)
        assert r.order[0] == start and sorted(r.order.tolist()) == list(range(n))
        assert r.cost <= nn.cost + 1e-9
        assert r.cost == pytest.approx(tour_cost(c, r.order, closed))
        assert r.status == "local_optimum"


@pytest.mark.parametrize("closed", [False, True])
def test_near3opt_improves_on_the_2opt_tour_it_starts_from(closed):
    rng = np.random.default_rng(5)
    better = 0
    for _ in range(10):
        c = _euclidean(rng, 60)
        two = order_views(c, 0, "2opt", closed)
        near = order_views(c, 0, "near3opt", closed)
        assert near.cost <= two.cost + 1e-9
        assert near.status == "local_optimum"
        better += near.cost < two.cost - 1e-9
    assert better >= 5  # its 3-opt pass finds moves 2-opt and Or-opt miss


def _euclidean(rng: np.random.Generator, n: int) -> np.ndarray:
    xy = rng.random((n, 2)) * 10
    return np.linalg.norm(xy[:, None] - xy[None], axis=2)


def test_three_opt_with_every_node_a_candidate_is_full_three_opt():
    """Candidate lists as long as the tour leave 3-opt's neighbourhood whole: the same moves
    (distinct random costs, so no ties), the same local optimum."""
    from planners.ordering import _three_opt

    rng = np.random.default_rng(3)
    for n in (5, 12, 40):
        c = rng.random((n, n)) * 10
        tour = rng.permutation(n)
        full, _ = _three_opt(c, tour, None)
        listed, _ = _three_opt(c, tour, None, near=n - 1)
        np.testing.assert_array_equal(listed, full)
        assert not np.array_equal(full, tour)  # the search moved


@pytest.mark.parametrize("closed", [False, True])
def test_three_opt_is_optimal_on_small_euclidean_instances(closed):
    rng = np.random.default_rng(1)
    for _ in range(10):
        c = _euclidean(rng, 7)
        r = order_views(c, 0, "3opt", closed)
        assert r.cost <= brute_force(c, 0, closed) * 1.05 + 1e-9


def test_nearest_neighbour_exact_order():
    xy = np.array([[0, 0], [3, 0], [1, 0], [2, 0]], float)
    c = np.linalg.norm(xy[:, None] - xy[None], axis=2)
    r = order_views(c, 0, "nn")
    assert r.order.tolist() == [0, 2, 3, 1] and r.cost == pytest.approx(3.0)


def test_tiny_instances_are_solved_exactly():
    c = np.array([[0, 5, 1], [1, 0, 9], [9, 1, 0]], float)
    r = order_views(c, 0, "3opt")
    assert r.status == "optimal" and r.order.tolist() == [0, 2, 1] and r.cost == 2.0


def test_a_single_node_tour_is_itself_at_zero_cost():
    r = order_views(np.zeros((1, 1)), 0, "3opt")
    assert r.order.tolist() == [0] and r.cost == 0.0


def test_time_limit_is_reported():
    rng = np.random.default_rng(2)
    xy = rng.random((400, 2))
    c = np.linalg.norm(xy[:, None] - xy[None], axis=2)
    r = order_views(c, 0, "3opt", time_limit_s=1e-3)
    assert r.status == "time_limit"
    assert sorted(r.order.tolist()) == list(range(400))


@pytest.mark.skipif(not TSPLIB.is_dir(), reason="shared TSPLIB benchmarks not present")
def test_three_opt_within_five_percent_on_tsplib_eil51():
    lines = (TSPLIB / "eil51.tsp").read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if "NODE_COORD_SECTION" in line) + 1
    xy = np.array([[float(v) for v in line.split()[1:3]] for line in lines[start : start + 51]])
    d = np.floor(np.linalg.norm(xy[:, None] - xy[None], axis=2) + 0.5)
    r = order_views(d, 0, "3opt", return_to_start=True)
    assert r.cost <= 426 * 1.05


@pytest.mark.parametrize(
    "cost, match",
    [
        (np.zeros((2, 3)), "square"),
        (np.array([[0, -1], [1, 0]], float), "non-negative"),
        (np.array([[0, np.nan], [1, 0]]), "finite"),
        (np.zeros((0, 0)), "at least one node"),
    ],
)
def test_bad_cost_matrices(cost, match):
    with pytest.raises(ValueError, match=match):
        order_views(cost, 0)


def test_bad_start_and_method():
    with pytest.raises(ValueError, match="start"):
        order_views(np.zeros((3, 3)), 5)
    with pytest.raises(ValueError, match="unknown ordering method 'lk'"):
        order_views(np.zeros((3, 3)), 0, method="lk")


def test_three_opt_rounds_stop_once_the_budget_is_spent():
    # the heading tour's rounds share one budget: none starts after it is spent (each used to
    # get the whole budget again)
    from planners.ordering import _HeadingProblem

    rng = np.random.default_rng(4)
    pos = rng.uniform(0, 20, (41, 3))
    dist = np.linalg.norm(pos[:, None] - pos[None], axis=2)
    problem = _HeadingProblem(dist, np.full(40, np.nan), 1.0, 0.0, 4)
    order, yaw = problem.nearest_neighbour()
    spent = Budget(1e-9)
    _, _, status = problem.improve_by_three_opt(order, yaw, False, None, spent)
    # the first round runs (a spent budget still gives it its first answer), none after it
    assert status == "time_limit"
    rounds = []
    real = problem.pairwise
    problem.pairwise = lambda yaw: rounds.append(1) or real(yaw)
    problem.improve_by_three_opt(order, yaw, False, None, spent)
    assert len(rounds) == 1
    problem.pairwise = real
    _, _, free = problem.improve_by_three_opt(order, yaw, False, None)
    assert free == "heuristic"


def test_the_default_tour_is_the_same_beside_a_cpu_hog():
    """PyVRP stops on its iteration budget, not the clock: two processes keeping both cores
    busy slow it but change neither its tour nor its status (the clock is only a safety net
    that would say ``time_limit``)."""
    import subprocess
    import sys

    c = _euclidean(np.random.default_rng(11), 120)
    quiet = order_views(c, 0, "pyvrp", return_to_start=True, seed=3)
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        loaded = order_views(c, 0, "pyvrp", return_to_start=True, seed=3)
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()
    assert quiet.status == loaded.status == "heuristic"  # its iteration budget stopped it
    np.testing.assert_array_equal(quiet.order, loaded.order)
    assert quiet.cost == loaded.cost


def test_the_default_tours_safety_net_says_time_limit():
    c = _euclidean(np.random.default_rng(12), 300)
    stopped = order_views(c, 0, "pyvrp", return_to_start=True, budget=Budget(0.05))
    assert stopped.status == "time_limit"
    assert sorted(stopped.order.tolist()) == list(range(300))
