"""The free space of collision-free transit: where the vehicle's reference point may be, the
parameters of transit planning, and the strict re-validation of a path.

The free space is the vehicle's box of limits, with its altitude window, where the vehicle's
**hull** keeps a clearance from the believed mesh (see :class:`FreeSpace`). The legs that cross
it are planned with OMPL in :mod:`planners.ompl_transit`; all-pairs transit lengths over one
roadmap are in :mod:`planners.roadmap`. This module needs no ``ompl``.

The hull, not a yaw: a leg is flown holding the departing way point's yaw (:mod:`replan.motion`),
but the free space tests a yaw-independent body that holds the hull at every yaw -- the vertical
cylinder it sweeps in a pivot turn (radius ``hull.turn_radius_m``, from ``hull.below_m`` below
the reference point to the hull's top). Why:

* the all-pairs roadmap (:func:`planners.roadmap.transit_cost_matrix`) is built before the
  ordering, which is what gives a free-heading (downward) view its yaw and so each leg its
  departing yaw; a per-yaw free space would need one roadmap per heading the ordering may choose
  (K for the downward views, and one per forward view's own yaw);
* the pivot turns are free with no further check: each leg's ends are free states, so the hull
  may turn there to any yaw, the turn from the arriving to the departing heading included;
* the state space stays R^3 and the test is one look-up in a height grid per state, as cheap as
  the point's distance was, so OMPL's per-state calls and the vectorised batches stay fast.

The price is conservatism sideways: the cylinder is 2 x 0.76 m across where Tri-TON's hull is
0.6 m wide (1.4 m long), so the space between tall obstacles must be about 0.5 m wider than the
hull needs at its best heading. Vertically the cylinder is the hull's own extent.

The body test is not a point-to-mesh distance (that is :class:`replan.clearance.ClearanceField`):
it is a look-up in a raster of the mesh's heights, dilated by the turning radius. The hull test
is built once per space, in about a tenth of a second for the benchmark terrains; segments are
checked in vectorised batches.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np
from scipy.ndimage import maximum_filter1d

from planners.transit import RECORD_CAP_M
from replan.mesh import Mesh
from replan.planning import CLEARANCE_M
from replan.vehicle import TRI_TON_HULL, Hull, Limits

__all__ = [
    "ALTITUDE_MODES",
    "PLANNERS",
    "REPORT_CAP_M",
    "FreeSpace",
    "PathCheck",
    "TransitParams",
    "as_points",
    "check_space_params",
    "sample_polyline",
    "validate_path",
]

#: OMPL planners for a blocked leg. PRM* was dropped: its solution thread asks the termination
#: condition off the Python thread, so the work limit (a Python callable) would deadlock, and an
#: optimising planner's answer depends on when it is stopped.
PLANNERS = ("rrtconnect",)
ALTITUDE_MODES = ("window", "ceiling")

#: Clearances are reported up to this distance (as :func:`planners.transit.legs_clearance` does).
REPORT_CAP_M = RECORD_CAP_M
#: Points per batch of validity checks: bounds the memory of the sample arrays.
_BATCH_POINTS = 1 << 18
#: The first pass over a batch of segments samples this many times coarser than asked, so that
#: most blocked segments are rejected before they are sampled finely.
_COARSE_FACTOR = 8
#: Side of the cells of the height grid behind the hull test, metres.
_GRID_CELL_M = 0.05
#: Faces longer than this are subdivided before they are rasterised (the surface is unchanged):
#: a long sliver would otherwise raise the height of every cell of its bounding box.
_RASTER_MAX_EDGE_M = 0.25
#: (triangle, cell) pairs per rasterisation batch: bounds its memory.
_RASTER_BATCH = 1 << 21
#: The reported clearance is the largest of these levels that the body test proves (metres; the
#: clearance itself is added): 5 cm apart up to 0.5 m, 10 cm apart up to the cap.
_REPORT_LEVELS_M = tuple(
    float(v) for v in np.round(np.r_[np.arange(0.0, 0.501, 0.05), np.arange(0.6, 1.001, 0.1)], 2)
)


@dataclass(frozen=True)
class TransitParams:
    """Parameters of transit planning.

    Parameters
    ----------
    clearance_m : float
        Smallest distance of the hull (its turning cylinder, see :class:`FreeSpace`) to the
        believed mesh anywhere on a transit, metres, > 0.
    planner : {"rrtconnect"}
        OMPL planner for a leg whose straight segment is blocked.
    max_checks : int
        OMPL's work limit per attempt at a blocked leg: the motions it may check, >= 1. A count,
        not seconds, so that a leg is the same on any machine at any load (the plan's budget is
        the one clock). 1,500: about a second of RRT-Connect on these machines' cores.
    check_resolution_m : float
        Spacing of the state checks along a motion while planning, metres. Must be below
        ``2 * clearance_m`` so that no motion can cross the surface between two samples.
    strict_resolution_m : float
        Spacing of the strict re-validation of every returned path, metres,
        <= ``check_resolution_m``.
    simplify : bool
        Simplify planned paths (OMPL's ``PathSimplifier.simplifyMax``: shortcutting, vertex
        reduction, collapsing close vertices).
    altitude_mode : {"window", "ceiling"}
        ``"window"`` keeps the vehicle's altitude window on transit; ``"ceiling"`` keeps only its
        upper bound, letting the vehicle pass lower than ``altitude_min_m`` where the clearance
        allows (e.g. between tall obstacles).
    """

    clearance_m: float = CLEARANCE_M
    planner: str = "rrtconnect"
    max_checks: int = 1_500
    check_resolution_m: float = 0.05
    strict_resolution_m: float = 0.01
    simplify: bool = True
    altitude_mode: str = "window"

    def __post_init__(self) -> None:
        if self.planner not in PLANNERS:
            raise ValueError(f"planner={self.planner!r} is not one of {list(PLANNERS)}")
        if self.altitude_mode not in ALTITUDE_MODES:
            raise ValueError(
                f"altitude_mode={self.altitude_mode!r} is not one of {list(ALTITUDE_MODES)}"
            )
        if isinstance(self.max_checks, bool) or not (
            isinstance(self.max_checks, int | np.integer) and self.max_checks >= 1
        ):
            raise ValueError(f"max_checks={self.max_checks!r} must be an integer >= 1")
        for name in ("clearance_m", "check_resolution_m", "strict_resolution_m"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and np.isfinite(value) and value > 0):
                raise ValueError(f"{name}={value!r} must be a positive finite number")
        if self.strict_resolution_m > self.check_resolution_m:
            raise ValueError(
                f"strict_resolution_m={self.strict_resolution_m} must not exceed "
                f"check_resolution_m={self.check_resolution_m}: the strict check is the finer one"
            )
        if self.check_resolution_m >= 2 * self.clearance_m:
            raise ValueError(
                f"check_resolution_m={self.check_resolution_m} must be below 2 * clearance_m="
                f"{2 * self.clearance_m}: coarser sampling could step across the surface"
            )


class PathCheck(NamedTuple):
    """Outcome of :func:`validate_path`: whether every sample is free, and the smallest
    clearance of the transit body (:class:`FreeSpace`) to the believed mesh along the path
    (capped at :data:`REPORT_CAP_M`)."""

    ok: bool
    min_clearance_m: float


class FreeSpace:
    """Where the vehicle's reference point may be during transit.

    A point is free when

    * its x and y are inside ``limits``;
    * the first surface straight below it is at a distance (its altitude) inside
      ``[limits.altitude_min_m, limits.altitude_max_m]`` (``altitude_mode="window"``) or at most
      ``limits.altitude_max_m`` (``"ceiling"``); a point with no surface beneath is not free;
    * that surface is not the underside of a face (the point would be inside a closed object);
    * the **transit body** there is at least ``clearance_m`` from the mesh: the vertical
      cylinder the hull sweeps in a pivot turn on the spot, of radius ``hull.turn_radius_m``
      about the point, from ``hull.below_m`` below it to the hull's top. It holds the hull at
      every yaw, so a free leg is free whatever heading it is flown at, and the pivot turns at
      its ends are free too.

    The body test is one look-up per point in a height grid: each cell of side
    :data:`_GRID_CELL_M` holds an upper bound on the mesh's height over it, and a second grid the
    highest of those within ``turning radius + clearance`` of each cell. The body keeps the
    clearance where its bottom less the clearance is at or above that height: every mesh point
    horizontally within the clearance of the cylinder is then at least the clearance below it,
    and every other one is farther than the clearance sideways. The test is conservative, never
    the other way: a surface above the body within that radius (an overhang) blocks it too, and
    cells add up to two cell diagonals sideways and the slope across a cell upwards.

    Parameters
    ----------
    mesh : Mesh
        The believed mesh, normals pointing into the water.
    limits : Limits
    clearance_m : float
    altitude_mode : {"window", "ceiling"}
    hull : Hull
        The vehicle's hull (default Tri-TON's).

    Attributes
    ----------
    bounds : (2, 3) float64
        A box that contains every free point: x and y from the limits, z from the lowest point
        of the mesh plus the smallest allowed altitude (at least the hull's depth below the point
        plus the clearance) to its highest point plus ``altitude_max_m``. It is the OMPL state
        space's box.
    body_radius_m, body_below_m, body_above_m : float
        The transit body: radius, and how far it reaches below and above the point.
    """

    def __init__(
        self,
        mesh: Mesh,
        limits: Limits,
        clearance_m: float = CLEARANCE_M,
        altitude_mode: str = "window",
        hull: Hull = TRI_TON_HULL,
    ):
        if not isinstance(mesh, Mesh):
            raise TypeError(f"mesh must be a replan.mesh.Mesh; got {type(mesh).__name__}")
        if not isinstance(limits, Limits):
            raise TypeError(f"limits must be a replan.vehicle.Limits; got {type(limits).__name__}")
        if not isinstance(hull, Hull):
            raise TypeError(f"hull must be a replan.vehicle.Hull; got {type(hull).__name__}")
        if not (np.isfinite(clearance_m) and clearance_m > 0):
            raise ValueError(f"clearance_m={clearance_m} must be positive and finite")
        if altitude_mode not in ALTITUDE_MODES:
            raise ValueError(
                f"altitude_mode={altitude_mode!r} is not one of {list(ALTITUDE_MODES)}"
            )
        self.mesh = mesh
        self.limits = limits
        self.clearance_m = float(clearance_m)
        self.altitude_mode = altitude_mode
        self.hull = hull
        self.body_radius_m = hull.turn_radius_m
        self.body_below_m = hull.below_m
        self.body_above_m = float(hull.half_extents_m[2] + hull.centre_offset_m[2])
        self._reach_cache: dict[float, np.ndarray] = {}
        low_alt = limits.altitude_min_m if altitude_mode == "window" else 0.0
        low_alt = max(low_alt, self.body_below_m + self.clearance_m)
        self.bounds = np.array(
            [
                [limits.x_min_m, limits.y_min_m, mesh.bounds[0, 2] + low_alt],
                [limits.x_max_m, limits.y_max_m, mesh.bounds[1, 2] + limits.altitude_max_m],
            ]
        )
        self.bounds.setflags(write=False)

    @classmethod
    def for_params(
        cls, mesh: Mesh, limits: Limits, params: TransitParams, hull: Hull = TRI_TON_HULL
    ) -> FreeSpace:
        """The free space with the clearance and altitude mode of ``params``, for ``hull``."""
        return cls(mesh, limits, params.clearance_m, params.altitude_mode, hull)

    def __repr__(self) -> str:
        return (
            f"FreeSpace({self.mesh!r}, clearance {self.clearance_m} m, "
            f"altitude {self.altitude_mode}, body radius {self.body_radius_m:.3f} m from "
            f"{self.body_below_m:.3f} m below to {self.body_above_m:.3f} m above, "
            f"box {self.bounds.tolist()})"
        )

    # -- the height grid ------------------------------------------------------------------------
    @cached_property
    def _grid(self) -> tuple[np.ndarray, np.ndarray]:
        """(origin (2,), heights (nx, ny)): an upper bound on the mesh's height over each cell,
        -inf over none of it. The grid covers the limits and the mesh, grown by the widest
        footprint any query uses, so that a point outside it has no mesh within that footprint."""
        lim = self.limits
        pad = self.body_radius_m + max(REPORT_CAP_M, self.clearance_m) + 2 * _GRID_CELL_M
        lo = np.minimum([lim.x_min_m, lim.y_min_m], self.mesh.bounds[0, :2]) - pad
        hi = np.maximum([lim.x_max_m, lim.y_max_m], self.mesh.bounds[1, :2]) + pad
        shape = np.ceil((hi - lo) / _GRID_CELL_M).astype(np.int64) + 1
        return lo, _raster_heights(self._raster_mesh, lo, tuple(shape), _GRID_CELL_M)

    @cached_property
    def _raster_mesh(self) -> Mesh:
        if float(self.mesh.edge_lengths.max()) <= _RASTER_MAX_EDGE_M:
            return self.mesh
        return self.mesh.subdivided(_RASTER_MAX_EDGE_M)

    def _reach_heights(self, margin_m: float) -> np.ndarray:
        """(nx, ny): the highest cell height within ``body radius + margin_m`` of each cell."""
        if margin_m not in self._reach_cache:
            _, heights = self._grid
            radius_cells = (self.body_radius_m + margin_m) / _GRID_CELL_M
            self._reach_cache[margin_m] = _dilate(heights, radius_cells)
        return self._reach_cache[margin_m]

    def _cells(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Grid cell (i, j) of each point, and whether it lies inside the grid."""
        origin, heights = self._grid
        ij = np.floor((p[:, :2] - origin) / _GRID_CELL_M).astype(np.int64)
        inside = np.all((ij >= 0) & (ij < np.array(heights.shape)), axis=1)
        ij = np.clip(ij, 0, np.array(heights.shape) - 1)
        return ij[:, 0], ij[:, 1], inside

    def _body_gap(self, p: np.ndarray, margin_m: float) -> np.ndarray:
        """(n,): how far the body's bottom is above the highest mesh point horizontally within
        ``margin_m`` of the body (+inf where there is none)."""
        i, j, inside = self._cells(p)
        gap = p[:, 2] - self.body_below_m - self._reach_heights(float(margin_m))[i, j]
        # outside the grid there is no mesh within the widest footprint
        return np.where(inside, gap, np.inf)

    # -- point checks -------------------------------------------------------------------------
    def valid(self, points: np.ndarray) -> np.ndarray:
        """Whether each point is free.

        Parameters
        ----------
        points : (n, 3) float64

        Returns
        -------
        (n,) bool
        """
        p = as_points(points, "points")
        out = np.zeros(p.shape[0], bool)
        for lo in range(0, p.shape[0], _BATCH_POINTS):
            out[lo : lo + _BATCH_POINTS] = self._valid_batch(p[lo : lo + _BATCH_POINTS])
        return out

    def _valid_batch(self, p: np.ndarray) -> np.ndarray:
        ok = self._in_box(p)
        idx = np.flatnonzero(ok)
        if idx.size:
            ok[idx] = self._body_gap(p[idx], self.clearance_m) >= self.clearance_m
        idx = np.flatnonzero(ok)
        if idx.size:
            ok[idx] = self._altitude_ok(p[idx])
        return ok

    def _in_box(self, p: np.ndarray) -> np.ndarray:
        return np.all((p >= self.bounds[0]) & (p <= self.bounds[1]), axis=1)

    def _altitude_ok(self, p: np.ndarray) -> np.ndarray:
        face, alt = self.mesh.below(p)
        ok = face >= 0
        # The first surface below is the underside of a face: the point is inside an object.
        ok[ok] = self.mesh.normals[face[ok], 2] >= 0.0
        return ok & self.limits.admits(p, alt, floor=self.altitude_mode == "window")

    def explain(self, point: np.ndarray) -> str:
        """Why a point is not free, or ``""`` if it is.

        Parameters
        ----------
        point : (3,) float64
        """
        p = as_points(np.asarray(point, np.float64).reshape(1, -1), "point")
        x, y, z = (float(v) for v in p[0])
        lim = self.limits
        reasons = []
        if not lim.x_min_m <= x <= lim.x_max_m:
            reasons.append(f"x={x:.3f} m outside [{lim.x_min_m}, {lim.x_max_m}]")
        if not lim.y_min_m <= y <= lim.y_max_m:
            reasons.append(f"y={y:.3f} m outside [{lim.y_min_m}, {lim.y_max_m}]")
        face, alt = self.mesh.below(p)
        if face[0] < 0:
            reasons.append("no surface beneath it (outside the mesh, or below it)")
        elif self.mesh.normals[face[0], 2] < 0:
            reasons.append("inside the terrain (the surface below faces down)")
        else:
            a = float(alt[0])
            lo = lim.altitude_min_m if self.altitude_mode == "window" else -np.inf
            if not lo <= a <= lim.altitude_max_m:
                window = (
                    f"[{lim.altitude_min_m}, {lim.altitude_max_m}]"
                    if self.altitude_mode == "window"
                    else f"at most {lim.altitude_max_m}"
                )
                reasons.append(f"altitude {a:.3f} m not {window} m")
        if self._body_gap(p, self.clearance_m)[0] < self.clearance_m:
            d = float(self.clearance(p)[0])
            reasons.append(
                f"hull clearance {d:.3f} m < {self.clearance_m} m (turning circle of radius "
                f"{self.body_radius_m:.2f} m, {self.body_below_m:.3f} m below the point to "
                f"{self.body_above_m:.3f} m above)"
            )
        if not reasons and not bool(self.valid(p)[0]):
            # z outside the state box with every other test passing cannot happen; say so anyway
            reasons.append(f"z={z:.3f} m outside the box {self.bounds[:, 2].tolist()}")
        return "; ".join(reasons)

    def check_state(self, state) -> bool:
        """OMPL state validity callable: whether the 3-D state ``state[0:3]`` is free."""
        return bool(self._valid_batch(np.array([[state[0], state[1], state[2]]]))[0])

    def clearance(self, points: np.ndarray) -> np.ndarray:
        """(n,) float64: a lower bound on the transit body's distance to the mesh at each
        (n, 3) point, capped at :data:`REPORT_CAP_M`; <= 0 where it may touch.

        It is the largest level s (of :data:`_REPORT_LEVELS_M` and the clearance) such that
        every mesh point within s of the body sideways lies at least s below it, or, if none
        is, the (negative) height of the highest mesh point within the body's radius above its
        bottom. Never above the true distance; below it by at most the spacing of the levels
        and the grid's conservatism (see the class docstring).
        """
        p = as_points(points, "points")
        levels = sorted({*_REPORT_LEVELS_M, min(self.clearance_m, REPORT_CAP_M)})
        best = np.full(p.shape[0], -np.inf)
        for s in levels:
            best = np.maximum(best, np.minimum(s, self._body_gap(p, s)))
        return np.minimum(best, REPORT_CAP_M)

    def min_clearance(self, points: np.ndarray) -> float:
        """The smallest of :meth:`clearance` over (n, 3) points (inf for none)."""
        p = as_points(points, "points")
        if p.shape[0] == 0:
            return float("inf")
        return float(self.clearance(p).min())

    # -- segment checks -----------------------------------------------------------------------
    def segments_valid(self, a: np.ndarray, b: np.ndarray, resolution_m: float) -> np.ndarray:
        """Whether each straight segment a_i -> b_i is free at every sample.

        Samples include both ends and are at most ``resolution_m`` apart. A segment that meets
        the mesh (embree occlusion test) is not free, whatever the resolution.

        Parameters
        ----------
        a, b : (n, 3) float64
        resolution_m : float

        Returns
        -------
        (n,) bool
        """
        a = as_points(a, "a")
        b = as_points(b, "b")
        if a.shape != b.shape:
            raise ValueError(f"segment starts {a.shape} and ends {b.shape} differ in shape")
        if not (np.isfinite(resolution_m) and resolution_m > 0):
            raise ValueError(f"resolution_m={resolution_m} must be positive and finite")
        ok = self._in_box(a) & self._in_box(b)
        length = np.linalg.norm(b - a, axis=1)
        moving = np.flatnonzero(ok & (length > 0))
        if moving.size:
            ok[moving] = ~self.mesh.segments_blocked(a[moving], b[moving])
        for step in (_COARSE_FACTOR * resolution_m, resolution_m):
            idx = np.flatnonzero(ok)
            if idx.size == 0:
                break
            ok[idx] = self._sampled_valid(a[idx], b[idx], length[idx], step)
        return ok

    def _sampled_valid(
        self, a: np.ndarray, b: np.ndarray, length: np.ndarray, step_m: float
    ) -> np.ndarray:
        n_samples = np.ceil(length / step_m).astype(np.int64) + 1
        out = np.ones(a.shape[0], bool)
        # group segments so that each batch holds about _BATCH_POINTS samples
        ends = np.cumsum(n_samples)
        lo = 0
        while lo < a.shape[0]:
            base = ends[lo - 1] if lo else 0
            hi = max(lo + 1, int(np.searchsorted(ends, base + _BATCH_POINTS, side="right")))
            cnt = n_samples[lo:hi]
            owner = np.repeat(np.arange(hi - lo), cnt)
            first = np.concatenate([[0], np.cumsum(cnt)[:-1]])
            frac = (np.arange(owner.size) - first[owner]) / np.maximum(cnt[owner] - 1, 1)
            pts = a[lo:hi][owner] + (b[lo:hi] - a[lo:hi])[owner] * frac[:, None]
            bad = ~self._valid_batch(pts)
            out[lo:hi] = np.bincount(owner[bad], minlength=hi - lo) == 0
            lo = hi
        return out


def as_points(points: np.ndarray, name: str) -> np.ndarray:
    p = np.asarray(points, np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name} must be an (n, 3) array; got shape {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError(f"{name} must be finite")
    return p


def _raster_heights(
    mesh: Mesh, origin: np.ndarray, shape: tuple[int, int], cell_m: float
) -> np.ndarray:
    """(nx, ny) float64: an upper bound on the height of ``mesh`` over each grid cell (cell
    (i, j) spans origin + cell_m * [i, i + 1) x [j, j + 1)); -inf where no face reaches.

    Each face raises every cell of its bounding box to the lower of its highest vertex and the
    highest corner of the cell on the face's plane (on the face the height is that plane's,
    linear, so no higher over the cell); a vertical face raises them to its highest vertex.
    """
    nx, ny = shape
    heights = np.full(nx * ny, -np.inf)
    tri = mesh.triangles
    lo_ij = np.floor((tri[:, :, :2].min(axis=1) - origin) / cell_m).astype(np.int64)
    hi_ij = np.floor((tri[:, :, :2].max(axis=1) - origin) / cell_m).astype(np.int64)
    lo_ij = np.maximum(lo_ij, 0)
    hi_ij = np.minimum(hi_ij, np.array([nx - 1, ny - 1]))
    keep = np.all(hi_ij >= lo_ij, axis=1)
    tri, lo_ij, hi_ij = tri[keep], lo_ij[keep], hi_ij[keep]
    top = tri[:, :, 2].max(axis=1)
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    level = np.abs(normal[:, 2]) > 1e-9 * np.linalg.norm(normal, axis=1)
    nz = np.where(level, normal[:, 2], 1.0)
    # the face's plane z = z0 + gx (x - x0) + gy (y - y0)
    gx, gy = -normal[:, 0] / nz, -normal[:, 1] / nz
    size = hi_ij - lo_ij + 1
    count = size[:, 0] * size[:, 1]
    ends = np.cumsum(count)
    first = 0
    while first < tri.shape[0]:
        base = ends[first - 1] if first else 0
        last = max(first + 1, int(np.searchsorted(ends, base + _RASTER_BATCH, side="right")))
        sl = slice(first, last)
        owner = np.repeat(np.arange(first, last), count[sl])
        k = np.arange(owner.size) - np.repeat(ends[sl] - count[sl] - base, count[sl])
        i = lo_ij[owner, 0] + k // size[owner, 1]
        j = lo_ij[owner, 1] + k % size[owner, 1]
        x = origin[0] + cell_m * (i + (gx[owner] > 0))
        y = origin[1] + cell_m * (j + (gy[owner] > 0))
        a = tri[owner, 0]
        plane = a[:, 2] + gx[owner] * (x - a[:, 0]) + gy[owner] * (y - a[:, 1])
        value = np.where(level[owner], np.minimum(top[owner], plane), top[owner])
        np.maximum.at(heights, i * ny + j, value)
        first = last
    return heights.reshape(nx, ny)


def _dilate(heights: np.ndarray, radius_cells: float) -> np.ndarray:
    """(nx, ny): the largest of ``heights`` over the cells any point of which lies within
    ``radius_cells`` cells of some point of each cell (a disc grown by a cell each way), as a
    running maximum along x per row offset."""
    nx, ny = heights.shape
    out = np.full_like(heights, -np.inf)
    along_x: dict[int, np.ndarray] = {}
    reach = int(np.floor(radius_cells)) + 1
    for dj in range(-reach, reach + 1):
        gap = max(abs(dj) - 1, 0)
        if gap > radius_cells:
            continue
        w = int(np.floor(np.sqrt(radius_cells**2 - gap**2) + 1e-9)) + 1
        if w not in along_x:
            along_x[w] = maximum_filter1d(
                heights, size=2 * w + 1, axis=0, mode="constant", cval=-np.inf
            )
        row = along_x[w]
        if dj >= 0:
            np.maximum(out[:, : ny - dj], row[:, dj:], out=out[:, : ny - dj])
        else:
            np.maximum(out[:, -dj:], row[:, : ny + dj], out=out[:, -dj:])
    return out


def validate_path(
    space: FreeSpace,
    path: np.ndarray,
    resolution_m: float,
    clearance_step_m: float | None = None,
) -> PathCheck:
    """Strict re-validation of a polyline: every sample along every segment must be free, the
    hull's turning cylinder clear of the mesh there (:class:`FreeSpace`).

    Parameters
    ----------
    space : FreeSpace
    path : (k, 3) float64
        k >= 1; a single point is checked as a point.
    resolution_m : float
        Largest spacing of the validity samples along each segment.
    clearance_step_m : float, optional
        Largest spacing of the samples for the reported clearance (default ``resolution_m``);
        the true minimum is at most half of it below the reported one.

    Returns
    -------
    PathCheck
        ``ok`` and the transit body's smallest clearance to the mesh over the clearance samples
        (:meth:`FreeSpace.clearance`, capped at :data:`REPORT_CAP_M`).
    """
    pl = as_points(path, "path")
    if pl.shape[0] == 0:
        raise ValueError("path must hold at least one point")
    step = resolution_m if clearance_step_m is None else clearance_step_m
    for name, value in (("resolution_m", resolution_m), ("clearance_step_m", step)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name}={value} must be positive and finite")
    if pl.shape[0] == 1:
        return PathCheck(bool(space.valid(pl)[0]), space.min_clearance(pl))
    ok = bool(space.segments_valid(pl[:-1], pl[1:], resolution_m).all())
    return PathCheck(ok, space.min_clearance(sample_polyline(pl, step)))


def sample_polyline(pl: np.ndarray, step_m: float) -> np.ndarray:
    a, b = pl[:-1], pl[1:]
    cnt = np.ceil(np.linalg.norm(b - a, axis=1) / step_m).astype(np.int64) + 1
    owner = np.repeat(np.arange(a.shape[0]), cnt)
    first = np.concatenate([[0], np.cumsum(cnt)[:-1]])
    frac = (np.arange(owner.size) - first[owner]) / np.maximum(cnt[owner] - 1, 1)
    return a[owner] + (b - a)[owner] * frac[:, None]


def check_space_params(space: FreeSpace, params: TransitParams) -> None:
    if not isinstance(space, FreeSpace):
        raise TypeError(f"space must be a FreeSpace; got {type(space).__name__}")
    if not isinstance(params, TransitParams):
        raise TypeError(f"params must be TransitParams; got {type(params).__name__}")
    if space.clearance_m != params.clearance_m or space.altitude_mode != params.altitude_mode:
        raise ValueError(
            f"space (clearance {space.clearance_m} m, altitude {space.altitude_mode!r}) does not "
            f"match params (clearance {params.clearance_m} m, altitude {params.altitude_mode!r}); "
            "build it with FreeSpace.for_params(mesh, limits, params)"
        )
