"""All-pairs transit lengths between view points over one multi-query roadmap, solved with
scipy (graph shortest paths), in the free space of :mod:`planners.free_space`.

Every pair's straight segment and every roadmap edge is checked in vectorised batches; the
roadmap is built here rather than by OMPL's PRM*, whose growth for a time budget is not
reproducible and whose edge checks would call Python once per state. A single leg is planned
with OMPL in :mod:`planners.ompl_transit`; this module needs no ``ompl``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

from planners.free_space import FreeSpace, TransitParams, as_points, check_space_params

__all__ = ["TransitMatrix", "transit_cost_matrix"]


@dataclass(frozen=True, eq=False)
class TransitMatrix:
    """All-pairs transit lengths between view points.

    Attributes
    ----------
    positions : (n, 3) float64
    length : (n, n) float64
        Transit length from i to j, metres: the straight distance where ``straight[i, j]``, the
        shortest roadmap path otherwise (an upper bound on the shortest free path, symmetric),
        ``inf`` where no path was found or an end is not free. Diagonal 0.
    straight : (n, n) bool
        The straight segment is free at the check resolution. Diagonal True.
    valid_endpoints : (n,) bool
        Which positions are free.
    roadmap_nodes : (m, 3) float64
        Free samples of the roadmap.
    notes : tuple of str
        Invalid positions with the reason, unreachable pairs, a roadmap short of samples.
    time_s : float
    stopped : bool
        Whether the budget stopped it before the roadmap (the blocked pairs then have their
        straight length).
    """

    positions: np.ndarray
    length: np.ndarray
    straight: np.ndarray
    valid_endpoints: np.ndarray
    roadmap_nodes: np.ndarray
    notes: tuple[str, ...]
    time_s: float
    stopped: bool = False
    _predecessors: dict[int, np.ndarray] = field(repr=False, default_factory=dict)

    def __post_init__(self) -> None:
        n = self.positions.shape[0]
        for name in ("length", "straight"):
            if getattr(self, name).shape != (n, n):
                raise ValueError(f"{name} must be ({n}, {n}); got {getattr(self, name).shape}")

    @property
    def n(self) -> int:
        return int(self.positions.shape[0])

    @property
    def straight_share(self) -> float:
        """Share of the off-diagonal pairs whose straight segment is free."""
        n = self.n
        if n < 2:
            return 1.0
        return float((self.straight.sum() - n) / (n * (n - 1)))

    @property
    def n_unreachable(self) -> int:
        """Unordered pairs i < j with infinite length."""
        return int(np.isinf(np.triu(self.length, 1)).sum())

    def path(self, i: int, j: int) -> np.ndarray:
        """(k, 3) float64: the polyline whose length is ``length[i, j]``.

        Raises
        ------
        IndexError
            If i or j is not in [0, n).
        ValueError
            If j is unreachable from i.
        """
        n = self.n
        for v in (i, j):
            if not 0 <= v < n:
                raise IndexError(f"view point index {v} is not in [0, {n})")
        if self.straight[i, j]:
            return np.stack([self.positions[i], self.positions[j]])
        if not np.isfinite(self.length[i, j]):
            raise ValueError(f"no transit found from view point {i} to {j} (length is inf)")
        if i in self._predecessors:
            return self._walk(i, j)
        return self._walk(j, i)[::-1].copy()

    def _walk(self, source: int, target: int) -> np.ndarray:
        pred = self._predecessors[source]
        nodes = np.vstack([self.positions, self.roadmap_nodes])
        chain = [target]
        while chain[-1] != source:
            chain.append(int(pred[chain[-1]]))
        return nodes[chain[::-1]]


def _roadmap_samples(space: FreeSpace, m: int, rng: np.random.Generator) -> np.ndarray:
    """Up to m free points drawn uniformly from the space's box (rejection sampling)."""
    found: list[np.ndarray] = []
    n_found, draws = 0, 0
    lo, hi = space.bounds
    while n_found < m and draws < 100 * m:
        batch = max(1024, 2 * (m - n_found))
        pts = rng.uniform(lo, hi, size=(batch, 3))
        draws += batch
        keep = pts[space.valid(pts)]
        found.append(keep)
        n_found += keep.shape[0]
    out = np.vstack(found) if found else np.zeros((0, 3))
    return out[:m]


def transit_cost_matrix(
    space: FreeSpace,
    positions: np.ndarray,
    params: TransitParams,
    seed: int = 0,
    roadmap_samples: int = 1500,
    roadmap_neighbours: int | None = None,
    stop: Callable[[], bool] | None = None,
) -> TransitMatrix:
    """All-pairs transit lengths, with one multi-query roadmap for the blocked pairs.

    1. Every pair's straight segment is checked in one vectorised batch.
    2. If any pair of free positions is blocked, a PRM* roadmap is built: ``roadmap_samples``
       free points drawn uniformly with a generator seeded by ``seed``, joined to their
       ``roadmap_neighbours`` nearest neighbours (default: PRM*'s k = e (1 + 1/3) ln N for N
       nodes) by segments checked in one vectorised batch. The view points are nodes of that
       graph, and so are the free straight segments between them.
    3. Graph shortest paths (``scipy.sparse.csgraph.dijkstra``) from each view point with a
       blocked pair give the remaining lengths.

    The roadmap is built here rather than by OMPL's PRM*, whose growth for a time budget is not
    reproducible and whose edge checks would call Python once per state.

    Parameters
    ----------
    space : FreeSpace
    positions : (n, 3) or (n, 4) float64
    params : TransitParams
        ``clearance_m``, ``altitude_mode`` (through ``space``) and ``check_resolution_m``.
    seed : int
    roadmap_samples : int
        Free samples in the roadmap, >= 1.
    roadmap_neighbours : int, optional
        Neighbours each node is joined to.
    stop : callable, optional
        Asked before the roadmap is built (the plan's ``budget.spent``): once it says so, no
        roadmap is built and the blocked pairs are priced at their straight length, a lower
        bound, with a note (the legs themselves are planned later, within what is left).

    Returns
    -------
    TransitMatrix
        Pairs the roadmap does not connect get ``inf`` length and a note; so do pairs with an
        end that is not free.
    """
    check_space_params(space, params)
    pts = np.asarray(positions, np.float64)
    if pts.ndim != 2 or pts.shape[1] not in (3, 4):
        raise ValueError(f"positions must be (n, 3) or (n, 4); got shape {pts.shape}")
    pts = as_points(pts[:, :3], "positions")
    if not (isinstance(roadmap_samples, int | np.integer) and roadmap_samples >= 1):
        raise ValueError(f"roadmap_samples={roadmap_samples!r} must be an integer >= 1")
    if roadmap_neighbours is not None and not (
        isinstance(roadmap_neighbours, int | np.integer) and roadmap_neighbours >= 1
    ):
        raise ValueError(f"roadmap_neighbours={roadmap_neighbours!r} must be an integer >= 1")
    clock = time.perf_counter()
    n = pts.shape[0]
    notes: list[str] = []
    valid = space.valid(pts)
    for i in np.flatnonzero(~valid):
        notes.append(
            f"view point {i} {pts[i].round(3).tolist()} is not free: {space.explain(pts[i])}"
        )

    length = np.full((n, n), np.inf)
    np.fill_diagonal(length, 0.0)
    straight = np.eye(n, dtype=bool)
    iu, ju = np.triu_indices(n, 1)
    both = valid[iu] & valid[ju]
    iu, ju = iu[both], ju[both]
    free = space.segments_valid(pts[iu], pts[ju], params.check_resolution_m)
    dist = np.linalg.norm(pts[ju] - pts[iu], axis=1)
    straight[iu[free], ju[free]] = straight[ju[free], iu[free]] = True
    length[iu[free], ju[free]] = length[ju[free], iu[free]] = dist[free]

    blocked_i, blocked_j = iu[~free], ju[~free]
    roadmap = np.zeros((0, 3))
    predecessors: dict[int, np.ndarray] = {}
    stopped = bool(blocked_i.size) and stop is not None and stop()
    if stopped:
        notes.append(
            f"no roadmap: the planning budget ran out; {blocked_i.size} blocked pairs priced at "
            "their straight length (a lower bound)"
        )
        length[blocked_i, blocked_j] = length[blocked_j, blocked_i] = dist[~free]
    elif blocked_i.size:
        rng = np.random.default_rng(seed)
        roadmap = _roadmap_samples(space, int(roadmap_samples), rng)
        if roadmap.shape[0] < roadmap_samples:
            notes.append(
                f"roadmap holds {roadmap.shape[0]} of {roadmap_samples} samples: the free space "
                "is a small share of its box"
            )
        nodes = np.vstack([pts, roadmap])
        n_nodes = nodes.shape[0]
        k = roadmap_neighbours or int(np.ceil(np.e * (1 + 1 / 3) * np.log(max(n_nodes, 2))))
        k = min(k, n_nodes - 1)
        tree = cKDTree(nodes)
        _, nbr = tree.query(nodes, k=k + 1, workers=-1)
        u = np.repeat(np.arange(n_nodes), k)
        v = nbr[:, 1:].ravel()
        lo, hi = np.minimum(u, v), np.maximum(u, v)
        # view point pairs are already known; invalid view points join nothing
        keep = (v < n_nodes) & (hi >= n) & np.concatenate([valid, np.ones(len(roadmap), bool)])[lo]
        pairs = np.unique(np.column_stack([lo[keep], hi[keep]]), axis=0)
        ok = space.segments_valid(nodes[pairs[:, 0]], nodes[pairs[:, 1]], params.check_resolution_m)
        pairs = pairs[ok]
        pairs = np.vstack([pairs, np.column_stack([iu[free], ju[free]])])
        weights = np.linalg.norm(nodes[pairs[:, 1]] - nodes[pairs[:, 0]], axis=1)
        # csgraph drops zero weights: coincident nodes still need an edge
        weights = np.maximum(weights, 1e-12)
        graph = sp.coo_matrix((weights, (pairs[:, 0], pairs[:, 1])), shape=(n_nodes, n_nodes))
        sources = np.unique(blocked_i)
        d, pred = csgraph.dijkstra(
            graph.tocsr(), directed=False, indices=sources, return_predecessors=True
        )
        row = {int(s): r for r, s in enumerate(sources)}
        for r, s in enumerate(sources):
            predecessors[int(s)] = pred[r, :n_nodes].astype(np.int64)
        vals = np.array([d[row[int(i)], j] for i, j in zip(blocked_i, blocked_j, strict=True)])
        length[blocked_i, blocked_j] = length[blocked_j, blocked_i] = vals
        unreachable = np.isinf(vals)
        if unreachable.any():
            shown = ", ".join(
                f"({i}, {j})"
                for i, j in zip(
                    blocked_i[unreachable][:10], blocked_j[unreachable][:10], strict=True
                )
            )
            more = " ..." if unreachable.sum() > 10 else ""
            notes.append(
                f"{int(unreachable.sum())} pairs not connected by the roadmap of "
                f"{roadmap.shape[0]} samples: {shown}{more}"
            )
    return TransitMatrix(
        positions=pts,
        length=length,
        straight=straight,
        valid_endpoints=valid,
        roadmap_nodes=roadmap,
        notes=tuple(notes),
        time_s=time.perf_counter() - clock,
        stopped=stopped,
        _predecessors=predecessors,
    )
