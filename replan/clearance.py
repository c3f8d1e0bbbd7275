"""Exact distance from points and segments to a mesh, for collision checks and clearance records.

A KD-tree over face centres finds the candidate faces; the point-triangle distance is then exact.
Distances are capped: every answer is min(true distance, ``cap_m``), exactly, which is all a
clearance check needs and keeps the candidate sets small far from the surface.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree

from replan.mesh import Mesh

__all__ = ["ClearanceField", "point_triangle_distance"]


def point_triangle_distance(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Exact Euclidean distance from each point to its triangle (Ericson, Real-Time Collision
    Detection, 5.1.5: the closest point by Voronoi region of the triangle).

    Parameters
    ----------
    points : (n, 3) float64
    triangles : (n, 3, 3) float64

    Returns
    -------
    (n,) float64
    """
    p = np.asarray(points, np.float64)
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = _dot(ab, ap), _dot(ac, ap)
    bp = p - b
    d3, d4 = _dot(ab, bp), _dot(ac, bp)
    cp = p - c
    d5, d6 = _dot(ab, cp), _dot(ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v_in = vb / denom
        w_in = vc / denom
        closest = a + ab * v_in[:, None] + ac * w_in[:, None]  # inside the face
        # edges
        v_ab = d1 / (d1 - d3)
        on_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        w_ac = d2 / (d2 - d6)
        on_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        w_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        on_bc = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
    closest = np.where(on_bc[:, None], b + (c - b) * w_bc[:, None], closest)
    closest = np.where(on_ac[:, None], a + ac * w_ac[:, None], closest)
    closest = np.where(on_ab[:, None], a + ab * v_ab[:, None], closest)
    # vertices last, as they take precedence
    closest = np.where(((d6 >= 0) & (d5 <= d6))[:, None], c, closest)
    closest = np.where(((d3 >= 0) & (d4 <= d3))[:, None], b, closest)
    closest = np.where(((d1 <= 0) & (d2 <= 0))[:, None], a, closest)
    return np.linalg.norm(p - closest, axis=1)


def _dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", u, v)


class ClearanceField:
    """Distance queries against one mesh.

    Parameters
    ----------
    mesh : Mesh
    cap_m : float
        Distances above this are reported as ``cap_m``.
    """

    #: Faces with longer edges are split for the queries only (the surface is the same): one
    #: long thin face would otherwise widen every candidate search to its size.
    QUERY_MAX_EDGE_M = 0.25
    #: Candidate faces per point in the first, k-nearest pass.
    NEAREST_FACES = 16

    def __init__(self, mesh: Mesh, cap_m: float = 1.0):
        if not (np.isfinite(cap_m) and cap_m > 0):
            raise ValueError(f"cap_m must be positive and finite; got {cap_m}")
        self.mesh = mesh
        self.cap_m = float(cap_m)

    @cached_property
    def _query_mesh(self) -> Mesh:
        if self.mesh.edge_lengths.max() > 2 * self.QUERY_MAX_EDGE_M:
            return self.mesh.subdivided(self.QUERY_MAX_EDGE_M)
        return self.mesh

    @cached_property
    def _tree(self) -> cKDTree:
        # unbalanced, uncompacted trees answer bounded queries several times faster here
        return cKDTree(self._query_mesh.centres, balanced_tree=False, compact_nodes=False)

    @cached_property
    def _radius_m(self) -> float:
        """Largest distance from a face centre to one of its vertices."""
        m = self._query_mesh
        return float(np.linalg.norm(m.triangles - m.centres[:, None, :], axis=2).max())

    def distance(self, points: np.ndarray) -> np.ndarray:
        """min(distance to the mesh, cap_m) for each point.

        Parameters
        ----------
        points : (n, 3) float64

        Returns
        -------
        (n,) float64
        """
        p = np.asarray(points, np.float64).reshape(-1, 3)
        if not np.isfinite(p).all():
            raise ValueError("clearance query points must be finite")
        out = np.full(p.shape[0], self.cap_m)
        if p.shape[0] == 0:
            return out
        tris = self._query_mesh.triangles
        n_faces, radius = tris.shape[0], self._radius_m
        # the k nearest centres first: exact when the best face found is no farther than the
        # k-th centre less the radius (no face left out can be nearer), or than the cap
        k = min(self.NEAREST_FACES, n_faces)
        dk, ik = self._tree.query(p, k=k, distance_upper_bound=self.cap_m + radius)
        dk, ik = dk.reshape(len(p), k), ik.reshape(len(p), k)
        found = ik < n_faces
        rows, cols = np.nonzero(found)
        best = np.full(p.shape[0], np.inf)
        np.minimum.at(best, rows, point_triangle_distance(p[rows], tris[ik[rows, cols]]))
        out = np.minimum(best, self.cap_m)
        # a missing k-th neighbour means every centre within cap + radius was listed
        settled = ~found[:, -1] | (best <= dk[:, -1] - radius) | (dk[:, -1] - radius >= self.cap_m)
        idx = np.flatnonzero(~settled)
        if idx.size == 0:
            return out
        # a face nearer than the best one found has its centre within that distance + radius
        lists = self._tree.query_ball_point(p[idx], np.minimum(best[idx], self.cap_m) + radius)
        counts = np.fromiter((len(x) for x in lists), np.int64, idx.size)
        faces = np.fromiter((f for x in lists for f in x), np.int64, int(counts.sum()))
        owner = np.repeat(np.arange(idx.size), counts)
        d = point_triangle_distance(p[idx][owner], tris[faces])
        rest = np.full(idx.size, np.inf)
        np.minimum.at(rest, owner, d)
        out[idx] = np.minimum(rest, self.cap_m)
        return out

    def segment_clearance(self, a: np.ndarray, b: np.ndarray, step_m: float) -> np.ndarray:
        """Smallest clearance along each segment a_i -> b_i, sampled every ``step_m``.

        The true minimum is at most ``step_m / 2`` below the sampled one.

        Parameters
        ----------
        a, b : (n, 3) float64
        step_m : float

        Returns
        -------
        (n,) float64
        """
        a = np.asarray(a, np.float64).reshape(-1, 3)
        b = np.asarray(b, np.float64).reshape(-1, 3)
        if not (np.isfinite(step_m) and step_m > 0):
            raise ValueError(f"step_m must be positive; got {step_m}")
        length = np.linalg.norm(b - a, axis=1)
        n_samples = np.maximum(2, np.ceil(length / step_m).astype(np.int64) + 1)
        owner = np.repeat(np.arange(a.shape[0]), n_samples)
        starts = np.concatenate([[0], np.cumsum(n_samples)[:-1]])
        frac = (np.arange(owner.size) - starts[owner]) / (n_samples[owner] - 1)
        pts = a[owner] + (b - a)[owner] * frac[:, None]
        d = self.distance(pts)
        out = np.full(a.shape[0], np.inf)
        np.minimum.at(out, owner, d)
        return out

    def polyline_clearance(self, polyline: np.ndarray, step_m: float) -> float:
        """Smallest sampled clearance along a (k, 3) polyline."""
        pl = np.asarray(polyline, np.float64).reshape(-1, 3)
        if pl.shape[0] < 2:
            return float(self.distance(pl).min()) if pl.shape[0] else float("inf")
        return float(self.segment_clearance(pl[:-1], pl[1:], step_m).min())
