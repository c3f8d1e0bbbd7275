"""Selection and tour improvement that pay for coverage in path: views are judged by what they
add per metre of tour, not by how many there are.

- :func:`insertion_greedy`: a cost-benefit greedy (budgeted maximum coverage with the cheapest
  insertion as each view's price): repeatedly insert, where it costs least, the view whose new
  area per metre of insertion is most, until a target area is imaged (e.g. what Algorithm 1
  would image), or while a view adds more than M faces (the paper's rule of what is worth a
  detour) and buys at least a set area per metre;
- :func:`resample`: iterative view-point resampling (Bircher et al., "Structural inspection
  path planning via iterative viewpoint resampling", ICRA 2015): each view of a tour is
  replaced by the candidate that still covers every face only it covers and is cheapest
  between its tour neighbours, or dropped when it alone covers no more than M faces.

Both work on *nodes*: a candidate with a fixed heading is one node, a free-heading candidate
one node per heading of :attr:`~planners.viewpoints.ViewCandidates.headings`, so the choice
of heading is part of the price. Costs are the paper's c_ij (straight distance + W * turn,
:func:`replan.cost.cross_cost`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from planners.ordering import heading_copies
from planners.viewpoints import ViewCandidates
from replan.cost import cross_cost
from replan.geometry import wrap_angle

__all__ = ["Nodes", "insertion_greedy", "resample", "path_cost"]

#: Insertion costs below this (metres) count as this: a view on the path is not free of
#: judgement, and the ratio stays finite.
MIN_PRICE_M = 1e-3


@dataclass(frozen=True)
class Nodes:
    """The candidates as tour nodes: ``row[k]`` flown at ``pose[k]`` (its own yaw, or one of
    the K free headings)."""

    row: np.ndarray
    pose: np.ndarray

    @classmethod
    def of(cls, cands: ViewCandidates) -> Nodes:
        row, yaw = heading_copies(cands.fixed_yaw(np.arange(cands.n)), cands.headings)
        pose = cands.poses[row].copy()
        pose[:, 3] = yaw
        return cls(row, pose)


def leg_costs(poses: np.ndarray, W: float) -> np.ndarray:  # noqa: N803
    """(m - 1,) float64: c_ij of each leg along the poses (m, 4), as :func:`cross_cost`."""
    poses = np.asarray(poses, np.float64).reshape(-1, 4)
    step = np.diff(poses, axis=0)
    return np.linalg.norm(step[:, :3], axis=1) + W * np.abs(wrap_angle(step[:, 3]))


def path_cost(start: np.ndarray, poses: np.ndarray, W: float) -> float:  # noqa: N803
    """Cost of the open path from ``start`` through ``poses`` (k, 4)."""
    seq = np.vstack([np.asarray(start, np.float64)[None, :4], poses])
    return float(leg_costs(seq, W).sum())


def insertion_greedy(
    cands: ViewCandidates,
    faces: np.ndarray,
    areas: np.ndarray,
    start: np.ndarray,
    W: float,  # noqa: N803
    min_cover: int,
    min_rate_m2_per_m: float = 0.0,
    target_m2: float = np.inf,
    beyond_target: bool = False,
    stop: Callable[[], bool] | None = None,
) -> tuple[np.ndarray, np.ndarray, bool]:
    """Build a path view by view, each time inserting the view with the most new area per
    metre of cheapest insertion, among views adding more than ``min_cover`` faces and at least
    ``min_rate_m2_per_m`` square metres per metre.

    Parameters
    ----------
    cands : ViewCandidates
    faces : (f,) int64
        The faces to cover.
    areas : (f,) float64
        Their areas.
    start : (4,) float64
    W : float
    min_cover : int
        M: a view is inserted only while it adds more than this many faces.
    min_rate_m2_per_m : float
        A view is inserted only while its new area per metre of insertion is at least this:
        the price of path in imagery (0: every view worth M faces is bought).
    target_m2 : float
        Stop once the views bought cover this much area...
    beyond_target : bool
        ...unless the next view buys at least the average area per metre of the path so far
        (a view as good a deal as those bought is still bought).
    stop : callable, optional
        Asked before each insertion; True ends the path there.

    Returns
    -------
    rows, yaw : (k,) int64, (k,) float64
        The path's candidates in order, each with its heading; a view that the views bought
        after it cover whole is left out.
    stopped : bool
        ``stop`` ended it.
    """
    nodes = Nodes.of(cands)
    V = cands.visibility[:, faces].astype(np.int32).tocsr()  # noqa: N806
    Vc = V.tocsc()  # noqa: N806
    areas = np.asarray(areas, np.float64)
    gain = np.asarray(V.sum(axis=1)).ravel()
    gain_m2 = V @ areas
    covered = np.zeros(faces.size, bool)
    path = [np.asarray(start, np.float64)[:4]]
    ids = [-1]  # the path's poses: the start, then the nodes in path order
    legs = np.zeros(0)  # cost of each leg of the path
    # each node's cheapest insertion: its price and the path pose it goes after (the first such
    # pose along the path on a tie; after the last: appended), kept up to date insertion by
    # insertion instead of over every node and leg each time
    to_path = _ToPath(nodes.pose, path[0], W)
    best_price = to_path.of(np.arange(nodes.row.size), [-1])[:, 0].copy()
    best_after = np.full(nodes.row.size, -1, np.int64)
    # a node whose best leg was split is priced lazily: its old price is a lower bound (every
    # other leg prices at least as much) until it could be the best buy (see _reprice)
    exact = np.ones(nodes.row.size, bool)
    picked: list[int] = []  # in the order bought
    stopped = False
    while True:
        reached = areas[covered].sum() >= target_m2 * (1 - 1e-12)
        if reached and not beyond_target:
            break
        live = np.flatnonzero(gain[nodes.row] > min_cover)
        if live.size == 0:
            break
        if stop is not None and stop():
            stopped = True
            break
        to_path.hold_only(live)
        rate = gain_m2[nodes.row[live]] / np.maximum(best_price[live], MIN_PRICE_M)
        while True:
            # an upper bound where the price is a lower bound: the first best with its exact
            # price is the first best of the exact rates (an inexact node first in the order
            # with the same bound would have been found first, and is priced)
            k = int(np.argmax(rate))
            if exact[live[k]]:
                break
            _price_along(to_path, live[k : k + 1], best_price, best_after, ids, legs)
            exact[live[k]] = True
            rate[k] = gain_m2[nodes.row[live[k]]] / max(best_price[live[k]], MIN_PRICE_M)
        if rate[k] < min_rate_m2_per_m:
            break
        if reached and rate[k] < areas[covered].sum() / max(legs.sum(), MIN_PRICE_M):
            break
        node = int(live[k])
        after = int(best_after[node])
        slot = ids.index(after) + 1  # the new pose becomes path[slot]
        ids.insert(slot, node)
        picked.append(node)
        path.insert(slot, nodes.pose[node])
        legs = leg_costs(np.asarray(path), W)
        to_path.add(node, nodes.pose[node])
        _reprice(to_path, live, best_price, best_after, exact, ids, legs, slot)
        row = int(nodes.row[node])
        cols = V.indices[V.indptr[row] : V.indptr[row + 1]]
        new = cols[~covered[cols]]
        covered[new] = True
        gain -= np.asarray(Vc[:, new].sum(axis=1)).ravel().astype(gain.dtype)
        gain_m2 -= Vc[:, new] @ areas[new]
    rows, yaw = without_covered(nodes, V, ids[1:], picked)
    return rows, yaw, stopped


def without_covered(
    nodes: Nodes,
    V: sp.csr_matrix,  # noqa: N803
    chosen: list[int],
    picked: list[int],
) -> tuple[np.ndarray, np.ndarray]:
    """The path's nodes ``chosen`` (in path order; ``picked``: the same, in the order bought)
    as rows and headings, less each view that the views kept cover whole, judged in the order
    bought: a view bought early may be covered by those bought after it."""
    chosen_arr = np.asarray(chosen, np.int64)
    rows = nodes.row[chosen_arr]
    count = np.asarray(V[rows].sum(axis=0)).ravel()
    keep = np.ones(rows.size, bool)
    for i in np.argsort([picked.index(node) for node in chosen]):  # in the order bought
        cols = V.indices[V.indptr[rows[i]] : V.indptr[rows[i] + 1]]
        if (count[cols] > 1).all():
            keep[i] = False
            count[cols] -= 1
    return rows[keep], nodes.pose[chosen_arr[keep], 3]


class _ToPath:
    """c(node, pose) of the nodes still live and every pose the path has had, a column per
    pose in the order inserted (column 0: the start): each new pose costs one column, and a
    node's price along the whole path is read, not computed again. Rows of nodes that died
    are dropped once they are half the rows held (memory follows the live nodes)."""

    def __init__(self, pose: np.ndarray, start: np.ndarray, W: float):  # noqa: N803
        self.pose, self.W = pose, W
        self.nodes = np.arange(pose.shape[0])  # the node of each row
        self.row = np.arange(pose.shape[0])  # the row of each node held
        self.cost = np.empty((64, pose.shape[0]))  # transposed: a pose's column is contiguous
        self.column = np.empty(pose.shape[0] + 1, np.int64)  # of each pose, by id + 1
        self.n = 0
        self.add(-1, start)

    def add(self, pose_id: int, pose: np.ndarray) -> None:
        if self.n == self.cost.shape[0]:
            grown = np.empty((2 * self.n, self.cost.shape[1]))
            grown[: self.n] = self.cost[: self.n]
            self.cost = grown
        self.cost[self.n] = cross_cost(self.pose[self.nodes], pose, self.W)[:, 0]
        self.column[pose_id + 1] = self.n
        self.n += 1

    def hold_only(self, live: np.ndarray) -> None:
        if 2 * live.size > self.nodes.size:
            return
        self.cost = self.cost[: max(2 * self.n, 64)][:, self.row[live]]
        self.nodes = live.copy()
        self.row[live] = np.arange(live.size)

    def of(self, nodes: np.ndarray, pose_ids) -> np.ndarray:
        """(len(nodes), len(pose_ids)): c(node, pose)."""
        cols = self.column[np.asarray(pose_ids, np.int64) + 1]
        return self.cost[np.ix_(cols, self.row[nodes])].T


def _reprice(
    to_path: _ToPath,
    live: np.ndarray,
    best_price: np.ndarray,
    best_after: np.ndarray,
    exact: np.ndarray,
    ids: list[int],
    legs: np.ndarray,
    slot: int,
) -> None:
    """Update the live nodes' cheapest insertions in place once pose ``ids[slot]`` is in.

    A price is what it is over the whole path (into leg i: c(node, path[i]) + c(node,
    path[i + 1]) - leg i; after the last pose: c(node, last)), and a tie goes to the slot
    first along the path, as an argmin over all would. The two new legs are priced against
    each node's best. A node whose best was the leg now split keeps its old price as a lower
    bound (``exact`` False: every other leg prices at least as much) unless a new leg is
    strictly cheaper, which is then its exact best. A node already inexact is updated the
    same way: its bound is at most every leg's price (the legs it was priced against, and each
    new leg since, none of them cheaper), so a new leg strictly cheaper is its exact best and
    otherwise the bound stands."""
    order = np.asarray(ids)
    position = np.empty(to_path.column.size, np.int64)  # of each path pose, by id + 1
    position[order + 1] = np.arange(order.size)
    d = to_path.of(live, ids[slot - 1 : slot + 2])  # prev, new, next
    into = d[:, 0] + d[:, 1] - legs[slot - 1]
    out = d[:, 1] + d[:, 2] - legs[slot] if slot + 1 < len(ids) else d[:, 1]
    old, after = best_price[live], best_after[live]
    split = (after == ids[slot - 1]) | ~exact[live]  # its best leg is gone, or not known
    price, at = np.where(split, np.inf, old), position[after + 1]
    for cand, cand_at in ((into, slot - 1), (out, slot)):
        win = (cand < price) | ((cand == price) & (cand_at < at))
        price, at = np.where(win, cand, price), np.where(win, cand_at, at)
    bound = split & ~(price < old)
    best_price[live] = np.where(bound, old, price)
    best_after[live] = np.where(bound, -1, order[at])
    exact[live] = ~bound


def _price_along(
    to_path: _ToPath,
    nodes: np.ndarray,
    best_price: np.ndarray,
    best_after: np.ndarray,
    ids: list[int],
    legs: np.ndarray,
) -> None:
    """Price ``nodes`` into every slot of the path (the first cheapest on a tie)."""
    order = np.asarray(ids)
    d = to_path.of(nodes, order)
    full = np.hstack([d[:, :-1] + d[:, 1:] - legs[None, :], d[:, -1:]])
    where = np.argmin(full, axis=1)
    best_price[nodes], best_after[nodes] = full[np.arange(nodes.size), where], order[where]


def resample(
    cands: ViewCandidates,
    faces: np.ndarray,
    start: np.ndarray,
    rows: np.ndarray,
    yaw: np.ndarray,
    W: float,  # noqa: N803
    min_cover: int,
    stop: Callable[[], bool] | None = None,
) -> tuple[np.ndarray, np.ndarray, int, int]:
    """One sweep of view-point resampling along a path, first view to last.

    At each view: the faces only it covers (among the path's views) are its own. It is
    dropped if it owns no more than ``min_cover`` faces and dropping shortens the path;
    otherwise it is replaced by the node, among those covering all it owns, cheapest between
    its neighbours on the path, if cheaper than itself.

    Returns
    -------
    rows, yaw : the new path
    replaced, dropped : int
    """
    nodes = Nodes.of(cands)
    V = cands.visibility[:, faces].astype(bool).tocsr()  # noqa: N806
    Vc = V.tocsc()  # noqa: N806
    rows, yaw = list(map(int, rows)), list(map(float, yaw))
    count = np.asarray(V[rows].sum(axis=0)).ravel()
    replaced = dropped = 0
    start = np.asarray(start, np.float64)[:4]
    i = 0
    while i < len(rows):
        if stop is not None and stop():
            break
        row = rows[i]
        pose = np.r_[cands.poses[row, :3], yaw[i]]
        prev = start if i == 0 else np.r_[cands.poses[rows[i - 1], :3], yaw[i - 1]]
        nxt = None if i + 1 == len(rows) else np.r_[cands.poses[rows[i + 1], :3], yaw[i + 1]]
        cols = V.indices[V.indptr[row] : V.indptr[row + 1]]
        own = cols[count[cols] == 1]

        def through(p: np.ndarray, prev=prev, nxt=nxt) -> np.ndarray:
            """Cost from the previous view to each pose of ``p`` and on to the next."""
            c = cross_cost(prev, p, W)[0]
            return c if nxt is None else c + cross_cost(p, nxt, W)[:, 0]

        now = float(through(pose[None])[0])
        if own.size <= min_cover:
            skip = 0.0 if nxt is None else float(cross_cost(prev, nxt, W)[0, 0])
            if skip < now - 1e-9:
                count[cols] -= 1
                del rows[i], yaw[i]
                dropped += 1
                continue
        holds = np.asarray(Vc[:, own].sum(axis=1)).ravel() == own.size
        alt = np.flatnonzero(holds[nodes.row])
        if alt.size:
            price = through(nodes.pose[alt])
            k = int(np.argmin(price))
            new_row = int(nodes.row[alt[k]])
            if price[k] < now - 1e-9 and (new_row == row or new_row not in rows):
                count[cols] -= 1
                new_cols = V.indices[V.indptr[new_row] : V.indptr[new_row + 1]]
                count[new_cols] += 1
                rows[i], yaw[i] = new_row, float(nodes.pose[alt[k], 3])
                replaced += 1
        i += 1
    return np.asarray(rows, np.int64), np.asarray(yaw, np.float64), replaced, dropped
