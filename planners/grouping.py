"""Grouping uncovered faces by position (section IV, step 1 of Fig. 4)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from replan.mesh import Mesh
from replan.validation import Real

__all__ = ["group_faces", "GROUPING_CONSTRAINTS"]

#: The declarations of :class:`planners.pipeline.Grouping`'s parameters. ``group_link_m`` is at
#: most 2 m (the paper's is 0.3 m): faces that far apart are not one patch to image, and the
#: pairs of points the linking test compares grow with its cube.
GROUPING_CONSTRAINTS = {
    "group_link_m": Real(0.0, 2.0),
    "min_group_area_m2": Real(0.0, 1e6),
}


def group_faces(
    mesh: Mesh, faces: np.ndarray, link_distance_m: float, min_area_m2: float = 0.0
) -> list[np.ndarray]:
    """Split faces into groups: connected over shared edges or centres closer than a distance.

    Parameters
    ----------
    mesh : Mesh
    faces : (k,) int
        The faces to group (the uncovered ones).
    link_distance_m : float
        Faces whose centres are closer than this join the same group even without a shared edge.
    min_area_m2 : float
        Groups with less total area are dropped (the paper's area threshold).

    Returns
    -------
    list of (k_g,) int64 arrays of face indices, largest area first (ties: lowest face first).
    """
    faces = np.unique(np.asarray(faces, np.int64))
    if not (np.isfinite(link_distance_m) and link_distance_m >= 0):
        raise ValueError(f"link_distance_m must be finite and >= 0; got {link_distance_m}")
    if not (np.isfinite(min_area_m2) and min_area_m2 >= 0):
        raise ValueError(f"min_area_m2 must be finite and >= 0; got {min_area_m2}")
    if faces.size == 0:
        return []
    if faces[0] < 0 or faces[-1] >= mesh.n_faces:
        raise ValueError(f"face indices must be in [0, {mesh.n_faces}); got {faces[[0, -1]]}")
    local = np.full(mesh.n_faces, -1, np.int64)
    local[faces] = np.arange(faces.size)
    adj = mesh.face_adjacency
    both = (local[adj[:, 0]] >= 0) & (local[adj[:, 1]] >= 0)
    edges = [local[adj[both]]]
    n_nodes = faces.size
    if link_distance_m > 0:
        cell, links = _linked_cells(mesh.centres[faces], link_distance_m)
        # each face joins its cell's node; linked cells join each other
        edges += [np.column_stack([np.arange(faces.size), faces.size + cell])]
        edges += [faces.size + links]
        n_nodes += int(cell.max()) + 1
    edges = np.concatenate(edges)
    graph = sp.coo_matrix(
        (np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n_nodes, n_nodes)
    )
    _, labels = connected_components(graph, directed=False)
    labels = np.unique(labels[: faces.size], return_inverse=True)[1].ravel()
    order = np.argsort(labels, kind="stable")  # each group's faces stay in increasing order
    groups = np.split(faces[order], np.flatnonzero(np.diff(labels[order])) + 1)
    area = mesh.areas
    groups = [g for g in groups if area[g].sum() >= min_area_m2]
    groups.sort(key=lambda g: (-area[g].sum(), int(g[0])))
    return groups


def _linked_cells(points: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
    """The components of "closer than ``r``" (single linkage) without listing every close pair.

    Points are binned in cubes of side just under r / sqrt(3), so any two in one cube are closer
    than r; two cubes (at most two apart along each axis) are linked when some pair of their
    points is within r. Same components as ``cKDTree.query_pairs(r)``, whose pairs grow with the
    square of the point density (93 M pairs, 15 s and 1.5 GB for 140 k faces 2 cm apart at
    r = 0.3 m).

    The cubes are linked offset by offset, nearest first; at each offset, the pairs of cubes
    not yet in one component are judged together with numpy (:func:`_cubes_linked`), those of
    large cubes one at a time (:func:`_large_cubes_linked`). A loop over every pair of cubes
    in Python took 4.4 s of the 6 s grouping at 460 k faces.

    Returns
    -------
    cell : (n,) int64
        Each point's cube.
    links : (m, 2) int64
        Pairs of linked cubes (enough of them to connect what is connected).
    """
    side = r / np.sqrt(3.0) * (1.0 - 1e-9)
    key = np.floor(points / side).astype(np.int64)
    key -= key.min(axis=0)
    dims = key.max(axis=0) + 3  # room for the offsets below
    code = np.ravel_multi_index(key.T, dims)
    cells, cell = np.unique(code, return_inverse=True)
    cell = cell.ravel()
    order = np.argsort(cell, kind="stable")
    start = np.searchsorted(cell[order], np.arange(cells.size + 1))
    cell_key = np.column_stack(np.unravel_index(cells, dims))
    offsets = np.array(np.meshgrid(*[np.arange(-2, 3)] * 3, indexing="ij")).reshape(3, -1).T
    offsets = offsets[[tuple(d) > (0, 0, 0) for d in offsets]]  # each unordered pair once
    gap = np.sum(np.maximum(np.abs(offsets) - 1, 0) ** 2, axis=1)
    offsets = offsets[np.argsort(gap, kind="stable")]
    size = np.diff(start)
    links: list[np.ndarray] = []
    trees: dict[int, cKDTree] = {}
    label = np.arange(cells.size)
    for d in offsets:
        other = cell_key + d
        inside = ((other >= 0) & (other < dims)).all(axis=1)
        codes = np.ravel_multi_index(other[inside].T, dims)
        at = np.searchsorted(cells, codes)
        hit = (at < cells.size) & (cells[np.minimum(at, cells.size - 1)] == codes)
        a, b = np.flatnonzero(inside)[hit], at[hit]
        apart = label[a] != label[b]
        a, b = a[apart], b[apart]
        # pairs of small cubes judged all at once; of large ones (few, and costly to compare
        # point by point) one at a time, skipping those joined meanwhile
        small = size[a] * size[b] <= _PAIRS_JUDGED_AT_ONCE
        pairs = np.column_stack([a[small], b[small]])
        linked = _cubes_linked(points, order, start, pairs, r)
        if linked.any():
            links.append(pairs[linked])
            label = _components(cells.size, np.concatenate(links))
        large = np.column_stack([a[~small], b[~small]])
        if large.size:
            links.append(_large_cubes_linked(points, order, start, large, r, label, trees))
            label = _components(cells.size, np.concatenate(links))
    joined = np.concatenate(links) if links else np.zeros((0, 2), np.int64)
    return cell, joined.astype(np.int64).reshape(-1, 2)


def _large_cubes_linked(
    points: np.ndarray,
    order: np.ndarray,
    start: np.ndarray,
    pairs: np.ndarray,
    r: float,
    label: np.ndarray,
    trees: dict[int, cKDTree],
) -> np.ndarray:
    """(m', 2): the pairs of cubes found linked, judged one at a time in order by
    ``count_neighbors``, skipping a pair once earlier links joined its cubes (``label``: the
    components so far; ``trees``: each cube's points' tree, filled as needed)."""
    parent = np.arange(int(label.max()) + 1)

    def find(c: int) -> int:
        while parent[c] != c:
            parent[c] = parent[parent[c]]
            c = parent[c]
        return c

    def tree(c: int) -> cKDTree:
        if c not in trees:
            trees[c] = cKDTree(points[order[start[c] : start[c + 1]]])
        return trees[c]

    found = []
    for a, b in pairs.tolist():
        ra, rb = find(int(label[a])), find(int(label[b]))
        if ra == rb:
            continue
        # count_neighbors judges "within r" as query_pairs does (ties at exactly r too)
        if tree(a).count_neighbors(tree(b), r) > 0:
            parent[ra] = rb
            found.append((a, b))
    return np.array(found, np.int64).reshape(-1, 2)


def _components(n: int, links: np.ndarray) -> np.ndarray:
    """(n,) int64: a label per node, equal for nodes that ``links`` (m, 2) connect."""
    graph = sp.coo_matrix((np.ones(len(links)), (links[:, 0], links[:, 1])), shape=(n, n))
    return connected_components(graph, directed=False)[1]


#: Point pairs compared at once by :func:`_cubes_linked` (bounds its memory).
_POINT_PAIRS_PER_CHUNK = 1 << 22
#: Two cubes with at most this many pairs of points are compared with numpy, with the other
#: such pairs; larger ones one at a time by ``cKDTree.count_neighbors``.
_PAIRS_JUDGED_AT_ONCE = 1024
#: Relative band about r^2 within which :func:`_cubes_linked` leaves the verdict to
#: ``cKDTree.count_neighbors`` (whose own sum of squares may round differently).
_LINK_BAND = 1e-9


def _cubes_linked(
    points: np.ndarray, order: np.ndarray, start: np.ndarray, pairs: np.ndarray, r: float
) -> np.ndarray:
    """(m,) bool: whether some point of cube a and some point of cube b, for each pair (a, b),
    are within ``r`` -- as ``cKDTree.count_neighbors(r) > 0`` judges it (ties at r count).

    The nearest pair of each pair of cubes is found with numpy; a pair whose squared distance
    is within :data:`_LINK_BAND` of r^2 (where rounding could decide) is judged by
    ``count_neighbors`` itself, so the verdict is count_neighbors' everywhere.
    """
    out = np.zeros(pairs.shape[0], bool)
    if pairs.shape[0] == 0:
        return out
    size = np.diff(start)
    work = size[pairs[:, 0]] * size[pairs[:, 1]]
    ends = np.cumsum(work)
    r2 = r * r
    lo = 0
    while lo < pairs.shape[0]:
        done = ends[lo - 1] if lo else 0
        hi = int(np.searchsorted(ends, done + _POINT_PAIRS_PER_CHUNK, side="right"))
        hi = max(hi, lo + 1)
        a, b = pairs[lo:hi, 0], pairs[lo:hi, 1]
        nb, w = size[b], work[lo:hi]
        owner = np.repeat(np.arange(hi - lo), w)
        k = np.arange(owner.size) - np.repeat(np.cumsum(w) - w, w)
        pa = order[start[a][owner] + k // nb[owner]]
        pb = order[start[b][owner] + k % nb[owner]]
        diff = points[pa] - points[pb]
        d2 = np.einsum("ij,ij->i", diff, diff)
        nearest = np.full(hi - lo, np.inf)
        np.minimum.at(nearest, owner, d2)
        verdict = nearest < r2 * (1.0 - _LINK_BAND)
        unsure = np.flatnonzero(~verdict & (nearest <= r2 * (1.0 + _LINK_BAND)))
        for j in unsure:
            ta = cKDTree(points[order[start[a[j]] : start[a[j] + 1]]])
            tb = cKDTree(points[order[start[b[j]] : start[b[j] + 1]]])
            verdict[j] = ta.count_neighbors(tb, r) > 0
        out[lo:hi] = verdict
        lo = hi
    return out
