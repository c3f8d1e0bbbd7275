"""The cost-aware selection and resampling (planners.costaware) on small hand-made candidates,
whose answers are known."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.sparse as sp

import planners
from planners.costaware import Nodes, insertion_greedy, path_cost, resample
from planners.pipeline import CANDIDATE_STAGES
from planners.stages import PooledCandidates, RichCandidates
from planners.viewpoints import ViewCandidates, pooled
from replan.cost import cross_cost, pairwise_cost
from replan.geometry import free_headings

START = np.array([0.0, 0.0, 2.0, 0.0])


def _cands(xs, faces_of, n_faces, free=None, headings=None) -> ViewCandidates:
    """Views on the x axis at 2 m, yaw 0, view i covering ``faces_of[i]``."""
    n = len(xs)
    poses = np.column_stack([xs, np.zeros(n), np.full(n, 2.0), np.zeros(n)])
    rows = np.concatenate([np.full(len(f), i) for i, f in enumerate(faces_of)])
    cols = np.concatenate([np.asarray(f, np.int64) for f in faces_of])
    vis = sp.csr_matrix((np.ones(rows.size, bool), (rows, cols)), shape=(n, n_faces))
    return ViewCandidates(
        poses=poses.astype(np.float64),
        cameras=np.array(["down"] * n),
        target_face=np.zeros(n, np.int64),
        visibility=vis,
        unobservable=np.zeros(0, np.int64),
        free_heading=free,
        headings=headings,
    )


def test_cross_cost_is_the_pairwise_cost():
    rng = np.random.default_rng(0)
    poses = np.column_stack([rng.uniform(-3, 3, (6, 3)), rng.uniform(-np.pi, np.pi, 6)])
    c = cross_cost(poses, poses, 0.7)
    np.fill_diagonal(c, 0.0)
    assert np.allclose(c, pairwise_cost(poses, 0.7))


def test_greedy_prefers_the_near_view_of_equal_gain_and_stops_at_m():
    # views 0 (x=1) and 1 (x=9) add 20 faces each, view 2 (x=2) adds 5: with M = 10, 0 then 1
    cands = _cands([1.0, 9.0, 2.0], [range(0, 20), range(20, 40), range(40, 45)], 45)
    rows, yaw, stopped = insertion_greedy(cands, np.arange(45), np.ones(45), START, 0.5, 10)
    assert rows.tolist() == [0, 1] and not stopped
    assert np.allclose(yaw, 0.0)


def test_greedy_inserts_where_the_path_is_cheapest():
    # a view half-way along the path goes between its neighbours, not at the end
    cands = _cands([1.0, 9.0, 5.0], [range(0, 30), range(30, 60), range(60, 75)], 75)
    rows, _, _ = insertion_greedy(cands, np.arange(75), np.ones(75), START, 0.5, 10)
    assert rows.tolist() == [0, 2, 1]


def test_greedy_buys_area_per_metre_at_the_rate_asked():
    # view 0 (3.6 m off, 3.2 m of detour past view 1) buys 12 m2: under 4 per metre; view 1
    # 36 m2 for 4 m, 9 per metre
    cands = _cands([2.0, 4.0], [range(0, 12), range(12, 48)], 48)
    cands.poses[0, 1] = 3.0
    faces, areas = np.arange(48), np.ones(48)
    assert insertion_greedy(cands, faces, areas, START, 0.0, 10, 7.0)[0].tolist() == [1]
    assert insertion_greedy(cands, faces, areas, START, 0.0, 10, 9.5)[0].tolist() == []
    # at no rate both, view 0 inserted where it costs least: before view 1
    assert insertion_greedy(cands, faces, areas, START, 0.0, 10)[0].tolist() == [0, 1]
    # areas, not face counts: view 0's faces made large, it goes alone at the same rate
    big = np.r_[np.full(12, 10.0), np.ones(36)]
    assert insertion_greedy(cands, faces, big, START, 0.0, 10, 30.0)[0].tolist() == [0]


def test_greedy_stops_when_asked():
    cands = _cands([1.0, 9.0], [range(0, 20), range(20, 40)], 40)
    rows, _, stopped = insertion_greedy(
        cands, np.arange(40), np.ones(40), START, 0.5, 10, stop=lambda: True
    )
    assert rows.size == 0 and stopped


def test_free_headings_are_nodes_priced_with_their_turn():
    headings = free_headings(4)
    cands = _cands([1.0], [range(0, 20)], 20, free=np.array([True]), headings=headings)
    nodes = Nodes.of(cands)
    assert nodes.row.tolist() == [0, 0, 0, 0]
    assert np.allclose(np.sort(nodes.pose[:, 3]), np.sort(headings))
    _, yaw, _ = insertion_greedy(cands, np.arange(20), np.ones(20), START, 5.0, 10)
    assert yaw[0] == pytest.approx(headings[np.argmin(np.abs(headings))])  # the least turn


def test_resampling_moves_a_view_to_a_cheaper_one_that_covers_what_it_owns():
    # the path 0 -> 1 -> 2; view 3 (on the line) covers all view 1 owns: it replaces 1
    faces = [range(0, 20), range(20, 40), range(40, 60), range(20, 45)]
    cands = _cands([2.0, 5.0, 4.0, 3.0], faces, 60)
    cands.poses[1, 1] = 3.0  # view 1 stands off the line
    rows, _, moved, dropped = resample(
        cands, np.arange(60), START, np.array([0, 1, 2]), np.zeros(3), 0.5, min_cover=10
    )
    assert rows.tolist() == [0, 3, 2] and (moved, dropped) == (1, 0)
    covered = np.unique(cands.visibility[rows].indices)
    assert np.isin(np.arange(60), covered).all()  # nothing lost by moving


def test_resampling_drops_a_view_that_owns_at_most_m_faces():
    # view 0 owns 0..17 (18 faces), view 1 owns 20..34 (15), view 2 owns 40..59
    faces = [range(0, 20), range(18, 40), range(35, 60)]
    cands = _cands([1.0, 5.0, 3.0], faces, 60)
    cands.poses[1, 1] = 4.0
    rows, _, moved, dropped = resample(
        cands, np.arange(60), START, np.array([0, 1, 2]), np.zeros(3), 0.5, min_cover=15
    )
    assert rows.tolist() == [0, 2] and dropped == 1
    kept, _, _, dropped = resample(
        cands, np.arange(60), START, np.array([0, 1, 2]), np.zeros(3), 0.5, min_cover=14
    )
    assert kept.tolist() == [0, 1, 2] and dropped == 0
    poses = np.column_stack([cands.poses[:, :3], np.zeros(3)])
    assert path_cost(START, poses[rows], 0.5) < path_cost(START, poses, 0.5)


def test_pooled_candidates_keep_both_and_their_headings():
    h = free_headings(4)
    a = _cands([1.0], [range(0, 3)], 6)
    b = _cands([2.0, 3.0], [range(2, 5), range(5, 6)], 6, free=np.array([True, False]), headings=h)
    both = pooled(a, b)
    assert both.n == 3 and both.free_heading.tolist() == [False, True, False]
    assert np.array_equal(both.headings, h)
    assert both.visibility[1].indices.tolist() == [2, 3, 4]
    with pytest.raises(ValueError, match="share their free headings"):
        pooled(b, _cands([1.0], [[0]], 6, free=np.array([True]), headings=free_headings(2)))


def test_a_planner_takes_other_candidates_by_name():
    assert isinstance(planners.make("paper", candidates="rich").candidates, RichCandidates)
    pooled_planner = planners.make("cost-benefit", candidates="pooled", min_cover=20)
    assert isinstance(pooled_planner.candidates, PooledCandidates)
    assert pooled_planner.selection.min_cover == 20
    assert set(CANDIDATE_STAGES) == {"paper", "rich", "pooled"}
    assert planners.make("paper", candidates="rich").params.candidates == "rich"
    assert planners.planner_class("cost-benefit").params.candidates == "pooled"
    with pytest.raises(ValueError, match="unknown candidates 'every'; known: paper, rich"):
        planners.make("paper", candidates="every")
    # a whole Params passes the old stage's parameters along: unchanged, they go with it
    params = dataclasses.asdict(planners.planner_class("paper").params) | {"candidates": "rich"}
    assert planners.make("paper", **params).candidates == RichCandidates()
    with pytest.raises(KeyError, match="no parameter 'view_distance_m'"):
        planners.make("paper", candidates="rich", view_distance_m=1.0)
    # the new stage's own parameters apply after the swap
    assert planners.make("paper", candidates="rich", seed_spacing_m=0.5).candidates == (
        RichCandidates(seed_spacing_m=0.5)
    )


def test_greedy_leaves_out_a_view_that_later_views_cover_whole():
    # view 0 (near, cheap) covers 0..19; views 1 and 2 (far, large) cover 0..39 and 40..79 and
    # come after it: view 0 is redundant at the end
    cands = _cands([1.0, 6.0, 7.0], [range(0, 20), range(0, 40), range(40, 80)], 80)
    rows, _, _ = insertion_greedy(cands, np.arange(80), np.ones(80), START, 0.5, 10)
    covered = np.unique(cands.visibility[rows].indices)
    assert covered.size == 80 and 0 not in rows.tolist()


def test_heading_copies_list_each_free_node_once_per_heading():
    from planners.ordering import heading_copies

    owner, yaw = heading_copies(np.array([0.5, np.nan, -1.0]), np.array([0.0, np.pi]))
    assert owner.tolist() == [0, 1, 1, 2] and yaw.tolist() == [0.5, 0.0, np.pi, -1.0]
    with pytest.raises(ValueError, match="free headings need a heading set"):
        heading_copies(np.array([np.nan]), None)


def _reference_insertion_greedy(cands, faces, areas, start, W, min_cover, target, beyond):  # noqa: N803
    """The greedy written literally: each insertion prices every live node into every slot
    (the first cheapest slot along the path on a tie), then the views covered whole by the
    others kept are dropped, in the order bought."""
    nodes = Nodes.of(cands)
    V = cands.visibility[:, faces].toarray().astype(bool)  # noqa: N806
    covered = np.zeros(faces.size, bool)
    path, chosen, bought = [np.asarray(start, np.float64)], [], []
    while True:
        reached = areas[covered].sum() >= target * (1 - 1e-12)
        if reached and not beyond:
            break
        new_faces = V[nodes.row] & ~covered
        live = np.flatnonzero(new_faces.sum(axis=1) > min_cover)
        if live.size == 0:
            break
        d = cross_cost(nodes.pose[live], np.asarray(path), W)
        legs = np.array([cross_cost(path[i], path[i + 1], W)[0, 0] for i in range(len(path) - 1)])
        price = np.hstack([d[:, :-1] + d[:, 1:] - legs[None, :], d[:, -1:]])
        where = np.argmin(price, axis=1)
        r = (new_faces[live] @ areas) / np.maximum(price[np.arange(live.size), where], 1e-3)
        k = int(np.argmax(r))
        if reached and r[k] < areas[covered].sum() / max(legs.sum(), 1e-3):
            break
        path.insert(int(where[k]) + 1, nodes.pose[live[k]])
        chosen.insert(int(where[k]), int(live[k]))
        bought.append(int(live[k]))
        covered |= V[nodes.row[live[k]]]
    kept = list(chosen)
    for node in bought:
        others = [o for o in kept if o != node]
        if others and (V[nodes.row[others]].sum(axis=0)[V[nodes.row[node]]] >= 1).all():
            kept.remove(node)
    return nodes.row[kept], nodes.pose[kept, 3] if kept else np.zeros(0)


@pytest.mark.parametrize("seed", range(8))
def test_greedy_equals_the_literal_greedy(seed):
    # 60 views on a 3 x 3 grid 2 m apart (many at one place: equal prices, so the tie rule
    # decides), some with free headings
    rng = np.random.default_rng(seed)
    n, n_faces = 60, 120
    cands = _cands(
        2.0 * rng.integers(0, 3, n),
        [rng.choice(n_faces, rng.integers(1, 25), replace=False) for _ in range(n)],
        n_faces,
        free=rng.random(n) < 0.3,
        headings=free_headings(4),
    )
    cands.poses[:, 1] = 2.0 * rng.integers(0, 3, n)
    cands.poses[:, 3] = rng.choice([0.0, np.pi / 2, np.pi], n)
    faces, areas = np.arange(n_faces), rng.choice([0.5, 1.0], n_faces)
    for W, m, target, beyond in (  # noqa: N806
        (0.0, 0, np.inf, False),
        (1.0, 0, np.inf, False),
        (0.5, 3, 20.0, True),
        (1.0, 1, 30.0, False),
    ):
        want_rows, want_yaw = _reference_insertion_greedy(
            cands, faces, areas, START, W, m, target, beyond
        )
        rows, yaw, _ = insertion_greedy(cands, faces, areas, START, W, m, 0.0, target, beyond)
        assert rows.tolist() == want_rows.tolist()
        assert np.array_equal(yaw, want_yaw)
