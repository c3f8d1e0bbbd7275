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
    members = [order[start[c] : start[c + 1]] for c in range(cells.size)]
    trees: dict[int, cKDTree] = {}
    parent = np.arange(cells.size)

    def find(c: int) -> int:
        while parent[c] != c:
            parent[c] = parent[parent[c]]
            c = parent[c]
        return c

    cell_key = np.column_stack(np.unravel_index(cells, dims))
    offsets = [
        d
        for d in np.array(np.meshgrid(*[np.arange(-2, 3)] * 3, indexing="ij")).reshape(3, -1).T
        if tuple(d) > (0, 0, 0)  # each unordered pair of cubes once
    ]
    offsets.sort(key=lambda d: float(np.sum(np.maximum(np.abs(d) - 1, 0) ** 2)))  # nearest first
    links = []
    for d in offsets:
        other = cell_key + d
        inside = ((other >= 0) & (other < dims)).all(axis=1)
        codes = np.ravel_multi_index(other[inside].T, dims)
        at = np.searchsorted(cells, codes)
        hit = (at < cells.size) & (cells[np.minimum(at, cells.size - 1)] == codes)
        for a, b in zip(np.flatnonzero(inside)[hit], at[hit], strict=True):
            ra, rb = find(int(a)), find(int(b))
            if ra == rb:
                continue
            for c in (a, b):
                if c not in trees:
                    trees[c] = cKDTree(points[members[c]])
            # count_neighbors judges "within r" as query_pairs does (ties at exactly r too)
            if trees[a].count_neighbors(trees[b], r) > 0:
                parent[ra] = rb
                links.append((int(a), int(b)))
    return cell, np.array(links, np.int64).reshape(-1, 2)
