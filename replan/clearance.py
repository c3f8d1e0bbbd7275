"""Distance from points, segments and the vehicle's hull to a mesh, for collision checks and
clearance records.

A KD-tree over face centres finds the candidate faces; the point-triangle distance is then exact.
Distances are capped: every answer is min(true distance, ``cap_m``), exactly, which is all a
clearance check needs and keeps the candidate sets small far from the surface; an infinite cap
gives the exact distance (as the reconstruction's accuracy needs).

The hull's clearance (:meth:`ClearanceField.hull_clearance`) is the exact distance between
its box and the mesh, from the Flexible Collision Library (python-fcl: a bounding-volume
hierarchy over the triangles of each square of the mesh, :data:`FCL_BLOCK_M`, and GJK between
the box and each candidate), and the swept
hull's clearance along a path (:meth:`ClearanceField.sweep_clearance`) a branch and bound over
placements of that box. A placement whose box lies wholly above the highest vertex of the faces
within its reach (:class:`_HeightGrid`) is answered without fcl: on field100 that took the
survey simulation from 26.9 s to 21.6 s, the same log (``replan bench field --terrain field100
--parts heights --repeats 1``).
"""

from __future__ import annotations

import functools
import itertools
import threading
import weakref
from functools import cached_property

import fcl
import numpy as np
from scipy.ndimage import maximum_filter
from scipy.spatial import ConvexHull, HalfspaceIntersection, cKDTree

from replan.geometry import as_poses, yaw_rotation
from replan.mesh import Mesh
from replan.motion import hover_motion
from replan.vehicle import Hull

__all__ = ["ClearanceField", "point_triangle_distance", "leg_sequence"]

#: Points whose distances are computed together (their candidate faces' arrays stay small).
_POINTS_PER_CHUNK = 2048
#: Added to the distance a face must beat to be measured: far above the rounding of the lower
#: bound (:meth:`_MeshIndex.lower_bound_m`) and of the exact distance, so no candidate that
#: could hold the minimum is skipped.
_SLACK_M = 1e-7
#: :meth:`ClearanceField.hull_keeps` calls a pose too close unmeasured where the hull comes
#: this much nearer than the clearance (far above fcl's rounding).
_SURELY_NEARER_M = 1e-4
#: How far beyond the set within the cap of the hull :func:`_rounded_box`'s planes lie (far
#: above the rounding of fcl's overlap test).
_FAR_SLACK_M = 1e-6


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


class _MeshIndex:
    """What a clearance query needs of a mesh, built once per mesh (a mesh is immutable)
    however many fields are made over it: a plan asks for the hull's clearance at its
    candidates, legs and start, each through its own field, and building these is the costly
    part (at 137 k faces: the fcl hierarchy 0.47 s, the centres' tree 0.3 s)."""

    def __init__(self, mesh: Mesh):
        self.mesh = mesh

    @cached_property
    def query_mesh(self) -> Mesh:
        """The mesh with long edges split (see :attr:`ClearanceField.QUERY_MAX_EDGE_M`)."""
        limit = ClearanceField.QUERY_MAX_EDGE_M
        if self.mesh.max_edge_m > 2 * limit:
            return self.mesh.subdivided(limit)
        return self.mesh

    @cached_property
    def tree(self) -> cKDTree:
        # unbalanced, uncompacted trees answer bounded queries several times faster here
        return cKDTree(self.query_mesh.centres, balanced_tree=False, compact_nodes=False)

    @cached_property
    def face_radii_m(self) -> np.ndarray:
        """(F,) float64: each face's largest distance from its centre to one of its vertices."""
        m = self.query_mesh
        return np.linalg.norm(m.triangles - m.centres[:, None, :], axis=2).max(axis=1)

    @cached_property
    def radius_m(self) -> float:
        """Largest distance from a face centre to one of its vertices."""
        return float(self.face_radii_m.max())

    @cached_property
    def plane_offsets_m(self) -> np.ndarray:
        """(F,) float64: how far each face's vertices lie off the plane through its centre
        normal to its computed normal (rounding; more for a sliver, whose normal is poor)."""
        m = self.query_mesh
        off = np.einsum("fvk,fk->fv", m.triangles - m.centres[:, None, :], m.normals)
        return np.abs(off).max(axis=1)

    def lower_bound_m(self, points: np.ndarray, faces: np.ndarray) -> np.ndarray:
        """(n,) float64: a lower bound on the distance from each point to its face of the
        query mesh (up to rounding, far below :data:`_SLACK_M`).

        The face lies within its radius r of its centre c and within e of the plane through
        c normal to n (:attr:`plane_offsets_m`); with h = |n . (p - c)| and l the length of
        the rest of p - c, every point of it is at least sqrt(max(h - e, 0)^2 +
        max(l - r, 0)^2) from p. A degenerate face (n = 0) gets the centre's distance less r.
        """
        m = self.query_mesh
        rel = points - m.centres[faces]
        h = np.abs(np.einsum("ij,ij->i", rel, m.normals[faces]))
        squared = np.einsum("ij,ij->i", rel, rel)
        lateral = np.sqrt(np.maximum(squared - h * h, 0.0))
        across = np.maximum(h - self.plane_offsets_m[faces], 0.0)
        along = np.maximum(lateral - self.face_radii_m[faces], 0.0)
        return np.sqrt(across * across + along * along)

    @cached_property
    def blocks(self) -> _FclBlocks:
        return _FclBlocks(self.mesh)

    @cached_property
    def heights(self) -> _HeightGrid:
        return _HeightGrid(self.mesh)


def fcl_mesh(vertices: np.ndarray, faces: np.ndarray) -> fcl.CollisionObject:
    """An fcl collision object of the triangles ``faces`` (indices into ``vertices``)."""
    model = fcl.BVHModel()
    faces = np.asarray(faces, np.int32)
    model.beginModel(len(vertices), len(faces))
    model.addSubModel(np.asarray(vertices, np.float64), faces)
    model.endModel()
    return fcl.CollisionObject(model, fcl.Transform())


#: Side of the squares (in x and y) whose faces get an fcl hierarchy of their own, metres.
#: fcl's build grows faster than the faces (3.1 M faces of field200: 27 s for one hierarchy),
#: and a query near one place (the start, a tile's entry, a leg between tiles) then builds
#: only the squares it comes near.
FCL_BLOCK_M = 25.0


def _centre_cells(mesh: Mesh, side_m: float):
    """The x-y grid of squares of ``side_m`` over the faces' centres: its origin (2,), each
    face's square (F, 2) int64, the grid's shape (2,) and the faces' reach (how far, in x or
    y, a vertex lies from its face's centre)."""
    xy = mesh.centres[:, :2]
    origin = xy.min(axis=0) if len(xy) else np.zeros(2)
    cell = np.floor((xy - origin) / side_m).astype(np.int64)
    shape = cell.max(axis=0) + 1 if len(xy) else np.ones(2, np.int64)
    reach = np.abs(mesh.triangles[:, :, :2] - mesh.centres[:, None, :2]).max(initial=0.0)
    return origin, cell, shape, float(reach)


class _FclBlocks:
    """The mesh's faces in squares of :data:`FCL_BLOCK_M` by their centres, each square's
    fcl hierarchy built when a query first comes near it. A face lies within ``reach_m`` (x
    and y) of its centre, so a square's faces lie within its side grown by ``reach_m``."""

    def __init__(self, mesh: Mesh):
        self.mesh = mesh
        self.side_m = float(FCL_BLOCK_M)
        self.origin, cell, self.shape, self.reach_m = _centre_cells(mesh, self.side_m)
        key = cell[:, 0] * self.shape[1] + cell[:, 1]
        self.order = np.argsort(key, kind="stable")
        self.bounds = np.searchsorted(key[self.order], np.arange(int(self.shape.prod()) + 1))
        self._objects: dict[int, fcl.CollisionObject] = {}
        self._near: dict[tuple[int, int, int, int], list[fcl.CollisionObject]] = {}

    def ranges(self, xy: np.ndarray, radius_m: float) -> np.ndarray:
        """(n, 4) int64: for each point the squares (i0, i1, j0, j1, inclusive) whose faces
        may come within ``radius_m`` of it in x and y."""
        r = float(radius_m) + self.reach_m
        lo = np.floor((xy - r - self.origin) / self.side_m).astype(np.int64)
        hi = np.floor((xy + r - self.origin) / self.side_m).astype(np.int64)
        beside = (hi < 0) | (lo > self.shape - 1)  # per axis: wholly beside the mesh
        lo = np.clip(lo, 0, self.shape - 1)
        hi = np.where(beside, lo - 1, np.clip(hi, 0, self.shape - 1))
        return np.column_stack([lo[:, 0], hi[:, 0], lo[:, 1], hi[:, 1]])

    def near(self, i0: int, i1: int, j0: int, j1: int) -> list[fcl.CollisionObject]:
        """The hierarchies of the non-empty squares i0..i1 x j0..j1."""
        span = (i0, i1, j0, j1)
        found = self._near.get(span)
        if found is None:
            found = []
            for i in range(i0, i1 + 1):
                for j in range(j0, j1 + 1):
                    k = i * int(self.shape[1]) + j
                    if self.bounds[k + 1] > self.bounds[k]:
                        found.append(self._object(k))
            self._near[span] = found
        return found

    def _object(self, k: int) -> fcl.CollisionObject:
        obj = self._objects.get(k)
        if obj is None:
            faces = self.mesh.faces[self.order[self.bounds[k] : self.bounds[k + 1]]]
            used, local = np.unique(faces, return_inverse=True)
            obj = self._objects[k] = fcl_mesh(self.mesh.vertices[used], local.reshape(-1, 3))
        return obj


#: Side of the cells of :class:`_HeightGrid`, metres.
HEIGHT_CELL_M = 0.25


class _HeightGrid:
    """The highest vertex of the mesh's faces in each x-y cell of :data:`HEIGHT_CELL_M`, by
    the faces' centres: a box held level whose underside lies above the highest vertex of every
    face within its horizontal reach meets nothing, which settles most of a flight's placements
    (the hull well above a gentle seabed) without an fcl query. A proof only: where it does not
    hold, fcl decides, so every answer is the same.

    A face lies within ``reach_m`` (x and y) of its centre; a query point's cell range grown by
    ``radius_m`` and ``reach_m`` is within a window of ``ceil((radius_m + reach_m) / cell)``
    cells of its own cell, and the window's maximum is one maximum filter of the grid per
    radius (cells outside the grid hold no face: the edge cells stand for them, higher or as
    high)."""

    def __init__(self, mesh: Mesh):
        self.side_m = float(HEIGHT_CELL_M)
        self.origin, cell, shape, self.reach_m = _centre_cells(mesh, self.side_m)
        self.top = np.full(tuple(shape), -np.inf)
        np.maximum.at(self.top, (cell[:, 0], cell[:, 1]), mesh.triangles[:, :, 2].max(axis=1))
        self._filtered: dict[int, np.ndarray] = {}

    def clear_below(self, xy: np.ndarray, bottom_z: np.ndarray, radius_m: float) -> np.ndarray:
        """(n,) bool: no face within ``radius_m`` (x and y) of each point reaches up to its
        ``bottom_z`` (less :data:`_FAR_SLACK_M`, far above fcl's rounding)."""
        k = int(np.ceil((float(radius_m) + self.reach_m) / self.side_m))
        top = self._filtered.get(k)
        if top is None:
            top = self._filtered[k] = maximum_filter(
                self.top, size=2 * k + 1, mode="constant", cval=-np.inf
            )
        cell = np.floor((np.asarray(xy, np.float64) - self.origin) / self.side_m).astype(np.int64)
        i = np.clip(cell[:, 0], 0, top.shape[0] - 1)
        j = np.clip(cell[:, 1], 0, top.shape[1] - 1)
        return top[i, j] < np.asarray(bottom_z, np.float64) - _FAR_SLACK_M


@functools.lru_cache(maxsize=32)
def _rounded_box(
    half_extents_m: tuple[float, float, float], cap_m: float, inner: bool = False
) -> fcl.Convex:
    """:func:`rounded_box_polytope` as an fcl shape."""
    vertices, triangles = rounded_box_polytope(half_extents_m, cap_m, inner)
    faces = np.column_stack([np.full(len(triangles), 3), triangles]).ravel()
    return fcl.Convex(vertices, len(triangles), faces)


#: The 26 unit directions of a cube's faces, edges and corners.
_DIRECTIONS = np.array([d for d in itertools.product((-1, 0, 1), repeat=3) if any(d)], float)
_DIRECTIONS /= np.linalg.norm(_DIRECTIONS, axis=1, keepdims=True)


def rounded_box_polytope(
    half_extents_m: tuple[float, float, float], cap_m: float, inner: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (v, 3), triangles (t, 3)) of a convex polytope around the set of points
    within ``cap_m`` of the box of these half extents (centred at the origin), along the 26
    directions of the cube's faces, edges and corners.

    Outer (``inner`` False): the box grown by the cap with its edges and corners cut by the
    planes tangent to the set along those directions; it holds the set, and its vertices lie
    at most 13 % of the cap beyond it (0.13 m for Tri-TON's hull and a 1 m cap, against
    0.73 m at a grown box's corners). Each plane lies :data:`_FAR_SLACK_M` farther out, so
    that no point of the set is left outside by rounding.

    Inner: the hull of each corner moved by the cap along the directions pointing away from
    the box there, every one a point of the set; the set is convex, so it holds the polytope.
    """
    e = np.asarray(half_extents_m, np.float64)
    if inner:
        corners = np.array(list(itertools.product((-1.0, 1.0), repeat=3)))
        away = (_DIRECTIONS[None, :, :] * corners[:, None, :] >= 0).all(axis=2)
        c, n = np.nonzero(away)
        vertices = corners[c] * e + cap_m * _DIRECTIONS[n]
    else:
        offset = np.abs(_DIRECTIONS) @ e + cap_m + _FAR_SLACK_M  # the set's support
        halfspaces = np.column_stack([_DIRECTIONS, -offset])
        vertices = HalfspaceIntersection(halfspaces, np.zeros(3)).intersections
    return vertices, ConvexHull(vertices).simplices


_INDEXES: weakref.WeakKeyDictionary[Mesh, _MeshIndex] = weakref.WeakKeyDictionary()
_INDEXES_LOCK = threading.Lock()


def _index(mesh: Mesh) -> _MeshIndex:
    with _INDEXES_LOCK:
        index = _INDEXES.get(mesh)
        if index is None:
            index = _INDEXES[mesh] = _MeshIndex(mesh)
        return index


class ClearanceField:
    """Distance queries against one mesh.

    This is the project's one point-to-mesh distance: collision checks and clearance records
    use it capped, the reconstruction's accuracy (:func:`replan.reconstruct.distance_to_mesh`)
    uncapped.

    Parameters
    ----------
    mesh : Mesh
    cap_m : float
        Distances above this are reported as ``cap_m``; ``inf`` for exact, uncapped point
        distances (the hull's clearances then need a finite ``cap_m`` of their own).
    nearest_faces : int, optional
        Candidate faces per point in the first, k-nearest pass (default
        :attr:`NEAREST_FACES`); it changes the speed, never the answer.
    """

    #: Faces with longer edges are split for the queries only (the surface is the same): one
    #: long thin face would otherwise widen every candidate search to its size.
    QUERY_MAX_EDGE_M = 0.25
    #: Candidate faces per point in the first, k-nearest pass.
    NEAREST_FACES = 16

    def __init__(self, mesh: Mesh, cap_m: float = 1.0, nearest_faces: int | None = None):
        if not (cap_m > 0 and not np.isnan(cap_m)):
            raise ValueError(f"cap_m must be positive (inf for no cap); got {cap_m}")
        if nearest_faces is not None and not (
            isinstance(nearest_faces, int | np.integer) and nearest_faces >= 1
        ):
            raise ValueError(f"nearest_faces={nearest_faces!r} must be an integer >= 1")
        self.mesh = mesh
        self.cap_m = float(cap_m)
        self.nearest_faces = self.NEAREST_FACES if nearest_faces is None else int(nearest_faces)

    @cached_property
    def _mesh_index(self) -> _MeshIndex:
        return _index(self.mesh)

    @property
    def _query_mesh(self) -> Mesh:
        return self._mesh_index.query_mesh

    @property
    def _tree(self) -> cKDTree:
        return self._mesh_index.tree

    @property
    def _radius_m(self) -> float:
        return self._mesh_index.radius_m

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
        # a few thousand points at a time: their candidate faces' arrays stay in the caches
        # (all at once, 27 k points a few metres off a 460 k-face mesh took 15 s, not 1 s)
        for lo in range(0, p.shape[0], _POINTS_PER_CHUNK):
            out[lo : lo + _POINTS_PER_CHUNK] = self._distance(p[lo : lo + _POINTS_PER_CHUNK])
        return out

    def _distance(self, p: np.ndarray) -> np.ndarray:
        """:meth:`distance` of (n, 3) finite points, n > 0."""
        tris = self._query_mesh.triangles
        n_faces, radius = tris.shape[0], self._radius_m
        # the k nearest centres first: exact when the best face found is no farther than the
        # k-th centre less the radius (no face left out can be nearer), or than the cap
        k = min(self.nearest_faces, n_faces)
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
        bound = np.minimum(best[idx], self.cap_m)
        lists = self._tree.query_ball_point(p[idx], bound + radius, return_sorted=False)
        counts = np.fromiter(map(len, lists), np.int64, idx.size)
        faces = np.fromiter(itertools.chain.from_iterable(lists), np.int64, int(counts.sum()))
        owner = np.repeat(np.arange(idx.size), counts)
        # of those, only the faces whose lower bound is within it can be nearer (or hold the
        # minimum): the same minimum, from a fraction of the exact distances
        near = self._mesh_index.lower_bound_m(p[idx][owner], faces) <= bound[owner] + _SLACK_M
        owner, faces = owner[near], faces[near]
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

    def _near_blocks(self, hull: Hull, centres: np.ndarray, grown_m: float):
        """For each hull centre, the fcl hierarchies of the squares of the mesh that the hull's
        box grown by ``grown_m`` may meet (a function of the pose's index)."""
        blocks = self._mesh_index.blocks
        half = np.asarray(hull.half_extents_m, np.float64)
        spans = blocks.ranges(centres[:, :2], float(np.hypot(*(half[:2] + grown_m))))
        return lambda i: blocks.near(*spans[i])

    def _clear_of(self, hull: Hull, centres: np.ndarray, grown_m: float) -> np.ndarray:
        """(n,) bool: the hull's box at each centre, grown by ``grown_m``, surely meets
        nothing: its underside is above every face within its reach (:class:`_HeightGrid`)."""
        half = np.asarray(hull.half_extents_m, np.float64)
        return self._mesh_index.heights.clear_below(
            centres[:, :2],
            centres[:, 2] - half[2] - grown_m,
            float(np.hypot(*(half[:2] + grown_m))),
        )

    def hull_clearance(
        self,
        hull: Hull,
        poses: np.ndarray,
        cap_m: float | None = None,
        *,
        known: dict | None = None,
    ) -> np.ndarray:
        """Exact distance from the hull at each pose to the mesh, capped; <= 0 where the hull
        touches or enters the surface (a contact).

        Parameters
        ----------
        hull : Hull
        poses : (n, 4) float64
            Reference point x, y, z and yaw; the hull is level.
        cap_m : float, optional
            Answers above this are reported as ``cap_m`` (default: the field's cap).
        known : dict, optional
            Answers measured before on this mesh, by (hull, cap, pose's bytes), and where this
            call adds its own: a pose met again (a leg measured again, a lift sharing its
            ends) is not measured again. The answer is the same either way.

        Returns
        -------
        (n,) float64
        """
        p = as_poses(poses, name="hull poses")
        cap = self.cap_m if cap_m is None else float(cap_m)
        if not (np.isfinite(cap) and cap > 0):
            raise ValueError(
                f"cap_m={cap} must be positive and finite (without one, the field's cap is used)"
            )
        out = np.full(p.shape[0], cap)
        if p.shape[0] == 0:
            return out
        size = np.array([hull.length_m, hull.width_m, hull.height_m])
        body = fcl.CollisionObject(fcl.Box(*size))
        # the box grown by the cap holds every point within the cap of the hull: if it meets
        # nothing (a cheap overlap test in the hierarchy), the answer is the cap; so it is if
        # the polytope holding those points more tightly (corners cut) meets nothing
        grown = fcl.CollisionObject(fcl.Box(*(size + 2.0 * cap)))
        near = fcl.CollisionObject(_rounded_box(tuple(hull.half_extents_m), cap))
        request = fcl.DistanceRequest()
        rots = yaw_rotation(p[:, 3])
        centres = p[:, :3] + rots @ np.asarray(hull.centre_offset_m)
        meshes = self._near_blocks(hull, centres, cap)
        clear = self._clear_of(hull, centres, cap)  # the answer is the cap, no query needed
        if known is not None:
            known.update(((hull, cap, p[i].tobytes()), cap) for i in np.flatnonzero(clear))
        for i in np.flatnonzero(~clear):
            if known is not None:
                key = (hull, cap, p[i].tobytes())
                if key in known:
                    out[i] = known[key]
                    continue
            where = fcl.Transform(rots[i], centres[i])
            around = meshes(i)
            met = _meeting(near, where, around) if _meets(grown, where, around) else []
            if met:
                body.setTransform(where)
                # fcl reports -1 for intersecting bodies; the squares the polytope does not
                # meet lie farther than the cap
                d = min(fcl.distance(body, m, request, fcl.DistanceResult()) for m in met)
                out[i] = min(max(d, 0.0), cap)
            if known is not None:
                known[key] = out[i]
        return out

    def hull_keeps(self, hull: Hull, poses: np.ndarray, clearance_m: float) -> np.ndarray:
        """(n,) bool: the hull at each pose is at least ``clearance_m`` from the mesh and does
        not touch it: :meth:`hull_clearance` >= ``clearance_m`` and > 0, the same answer, from
        overlap tests where they settle it. If the box grown by the clearance, or the polytope
        holding what lies within it of the hull, meets nothing, the pose is clear; if the
        polytope that set holds (:func:`rounded_box_polytope`, ``inner``) meets the mesh, it is
        too close; the hull's distance is measured only between the two (a thin shell)."""
        p = as_poses(poses, name="hull poses")
        c = float(clearance_m)
        if not (np.isfinite(c) and c >= 0):
            raise ValueError(f"clearance_m={clearance_m} must be finite and >= 0")
        ok = np.zeros(p.shape[0], bool)
        size = np.array([hull.length_m, hull.width_m, hull.height_m])
        half = tuple(hull.half_extents_m)
        body = fcl.CollisionObject(fcl.Box(*size))
        grown = fcl.CollisionObject(fcl.Box(*(size + 2.0 * c)))
        outer = fcl.CollisionObject(_rounded_box(half, c))
        # within the clearance by far more than fcl's rounding (none for a zero clearance):
        # the box grown along one axis (cheap boxes: below, ahead, aside), then the polytope
        inner_m = c - _SURELY_NEARER_M
        nearer = []
        if inner_m > 0:
            nearer = [
                fcl.CollisionObject(fcl.Box(*(size + 2.0 * inner_m * np.eye(3)[a])))
                for a in (2, 0, 1)
            ]
            nearer.append(fcl.CollisionObject(_rounded_box(half, inner_m, True)))
        request = fcl.DistanceRequest()
        rots = yaw_rotation(p[:, 3])
        centres = p[:, :3] + rots @ np.asarray(hull.centre_offset_m)
        meshes = self._near_blocks(hull, centres, c)
        ok[:] = self._clear_of(hull, centres, c)
        for i in np.flatnonzero(~ok):
            where = fcl.Transform(rots[i], centres[i])
            around = meshes(i)
            if not _meets(grown, where, around):
                ok[i] = True
            elif any(_meets(shape, where, around) for shape in nearer[:3]):
                continue
            elif not (met := _meeting(outer, where, around)):
                ok[i] = True
            elif not nearer or not _meets(nearer[3], where, met):
                body.setTransform(where)
                d = min(fcl.distance(body, m, request, fcl.DistanceResult()) for m in met)
                ok[i] = d >= c and d > 0
        return ok

    def sweep_clearance(
        self,
        hull: Hull,
        poses: np.ndarray,
        step_m: float = 0.4,
        precision_m: float = 0.02,
        cap_m: float | None = None,
        *,
        known: dict | None = None,
    ) -> np.ndarray:
        """The hull's clearance while it flies through ``poses`` by the hovering motion of
        :mod:`replan.motion` (translate holding the heading, then pivot): a lower bound on
        the distance of the swept hull, per move, at most ``precision_m`` below it.

        A branch and bound along the path: the hull is placed every ``step_m`` of motion of
        its farthest point; between two placements no point of it moves more than their
        spacing s, so the swept body is within s / 2 of one of them. Intervals whose bound
        could be below the move's best by more than the precision are halved.

        Parameters
        ----------
        hull : Hull
        poses : (n, 4) float64
            The first is the start.
        step_m : float
            First spacing of the placements.
        precision_m : float
            How far below the truth the answer may be (> 0).
        cap_m : float, optional
            Answers above this are reported as ``cap_m`` (default: the field's cap).
        known : dict, optional
            The placements' clearances measured before (:meth:`hull_clearance`), shared by
            the sweeps of one plan's legs.

        Returns
        -------
        (n - 1,) float64: move i (to pose i + 1, then the turn at it), capped at ``cap_m``.
        """
        p = as_poses(poses, name="swept poses")
        cap = self.cap_m if cap_m is None else float(cap_m)
        for label, value in (("step_m", step_m), ("precision_m", precision_m), ("cap_m", cap)):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{label}={value} must be positive")
        if p.shape[0] < 2:
            return np.zeros(0)
        # unit speed, and a turn rate at which the hull's farthest point moves at unit speed:
        # time along this motion bounds the distance any point of the hull travels
        motion = hover_motion(p, 1.0, 1.0 / max(hull.reach_m, 1e-9))
        n = np.maximum(np.ceil((motion.t1_s - motion.t0_s) / step_m).astype(np.int64), 1)
        seg = np.repeat(np.arange(n.size), n)
        k = np.arange(seg.size) - np.repeat(np.cumsum(n) - n, n)
        span = (motion.t1_s - motion.t0_s)[seg] / n[seg]
        t0 = motion.t0_s[seg] + k * span
        t1 = t0 + span
        move = motion.step[seg] - 1
        # placements are measured a little above the cap, so that an interval between two far
        # placements is settled at the cap, not half its length below it
        measure_cap = cap + step_m / 2.0
        ends = np.unique(np.r_[t0, t1])
        placed = self.hull_clearance(hull, motion.poses_at(ends), measure_cap, known=known)
        value = dict(zip(ends, placed, strict=True))
        # a move that neither translates nor turns has no interval: its pose stands for it
        out = np.minimum(self.hull_clearance(hull, p[1:], measure_cap, known=known), cap)
        upper = np.full(p.shape[0] - 1, np.inf)
        while t0.size:
            c0 = np.array([value[t] for t in t0])
            c1 = np.array([value[t] for t in t1])
            np.minimum.at(upper, move, np.minimum(c0, c1))
            lower = np.minimum(c0, c1) - (t1 - t0) / 2.0
            split = (lower < np.minimum(upper[move], cap) - precision_m) & (t1 - t0 > precision_m)
            done = ~split
            np.minimum.at(out, move[done], np.minimum(lower[done], cap))
            t0, t1, move = t0[split], t1[split], move[split]
            mid = (t0 + t1) / 2.0
            fresh = np.unique(mid)
            value |= dict(
                zip(
                    fresh,
                    self.hull_clearance(hull, motion.poses_at(fresh), measure_cap, known=known),
                    strict=True,
                )
            )
            t0, t1, move = np.r_[t0, mid], np.r_[mid, t1], np.r_[move, move]
        return np.minimum(out, cap)


_OVERLAP = fcl.CollisionRequest()


def _meets(shape: fcl.CollisionObject, where: fcl.Transform, meshes: list) -> bool:
    """Whether ``shape`` placed at ``where`` overlaps one of ``meshes``."""
    shape.setTransform(where)
    return any(fcl.collide(shape, m, _OVERLAP, fcl.CollisionResult()) > 0 for m in meshes)


def _meeting(shape: fcl.CollisionObject, where: fcl.Transform, meshes: list) -> list:
    """The ``meshes`` that ``shape`` placed at ``where`` overlaps."""
    shape.setTransform(where)
    return [m for m in meshes if fcl.collide(shape, m, _OVERLAP, fcl.CollisionResult()) > 0]


def leg_sequence(
    start: np.ndarray, legs: tuple[np.ndarray, ...], yaws: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The commanded poses of a plan's flight: the start, each leg's inner vertices, and each
    way point at its yaw.

    A leg's heading is the previous way point's (the start's for the first leg), held to the
    leg's last vertex before its way point, where the vehicle pivots to the way point's yaw
    and flies the last segment at it: a straight leg turns at its way point, and a leg that
    climbs over an obstacle and descends onto its way point turns at the top, clear of what it
    climbed over.

    Parameters
    ----------
    start : (4,) float64
    legs : n arrays (k_i, 3)
        Leg i ends at way point i.
    yaws : (n,) float64
        The way points' yaws.

    Returns
    -------
    poses : (m, 4) float64
    leg : (m - 1,) int64
        The leg each move between consecutive poses belongs to.
    """
    start = as_poses(start, name="start pose")[0]
    seq, owner = [start[None, :]], []
    yaw = start[3]
    for i, (leg, target) in enumerate(zip(legs, np.asarray(yaws, np.float64), strict=True)):
        inner = np.asarray(leg, np.float64)[1:]
        block = np.column_stack([inner, np.full(len(inner), yaw)])
        block[-2:, 3] = target
        seq.append(block)
        owner.append(np.full(len(inner), i))
        yaw = target
    leg_of_move = np.concatenate(owner).astype(np.int64) if owner else np.zeros(0, np.int64)
    return np.vstack(seq), leg_of_move
