"""Grouping uncovered faces by position (section IV, step 1 of Fig. 4)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from replan.mesh import Mesh

__all__ = ["group_faces"]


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
    pairs = [local[adj[both]]]
    if link_distance_m > 0:
        near = cKDTree(mesh.centres[faces]).query_pairs(link_distance_m, output_type="ndarray")
        pairs.append(near.astype(np.int64))
    edges = np.concatenate(pairs) if pairs else np.zeros((0, 2), np.int64)
    graph = sp.coo_matrix(
        (np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(faces.size, faces.size)
    )
    _, labels = connected_components(graph, directed=False)
    groups = [faces[labels == g] for g in range(labels.max() + 1)]
    area = mesh.areas
    groups = [g for g in groups if area[g].sum() >= min_area_m2]
    groups.sort(key=lambda g: (-area[g].sum(), int(g[0])))
    return groups
