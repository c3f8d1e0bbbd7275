"""Collision-free transit between view points: the free space, single legs planned with OMPL
(RRT-Connect or PRM*), strict re-validation, and all-pairs transit costs over one roadmap.

This is the one module of the project that imports ``ompl`` (the 2.x nanobind bindings).

The free space is the vehicle's box of limits minus a clearance around the believed mesh, with
the vehicle's altitude window (see :class:`FreeSpace`). A leg is straight when the straight
segment is free; otherwise OMPL plans it, the path is simplified, and the result is accepted only
if it passes a strict re-validation at a finer resolution than the planner used.

Reproducibility: OMPL draws every random number from generators seeded by one process-wide seed
generator, ``ompl::RNG::setSeed``. The 2.0.1 bindings do not expose that static function, so it
is called through ``ctypes`` on the ``libompl.so`` the bindings load (bindings that expose
``RNG.setSeed`` are used directly). Seeding before each plan and building every OMPL object after
it makes RRT-Connect with path simplification give the same path for the same seed whenever it
solves within its time limit. PRM* is an optimising planner that always uses its whole time
limit, so what it returns depends on the machine's speed: it is not reproducible.

Speed: OMPL's default motion validator calls the Python state checker once per state; here a
motion is checked in one vectorised call (:class:`_SegmentMotionValidator`), and the all-pairs
matrix checks all its straight segments and roadmap edges in vectorised batches.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

from replan.clearance import ClearanceField
from replan.mesh import Mesh
from replan.vehicle import Limits

__all__ = [
    "ALTITUDE_MODES",
    "LEG_STATUSES",
    "PLANNERS",
    "FreeSpace",
    "LegResult",
    "PathCheck",
    "TransitMatrix",
    "TransitParams",
    "plan_leg",
    "plan_legs",
    "transit_cost_matrix",
    "validate_path",
]

PLANNERS = ("rrtconnect", "prmstar")
ALTITUDE_MODES = ("window", "ceiling")
LEG_STATUSES = ("straight", "planned", "failed", "time_limit")

#: Clearances are reported up to this distance (as :func:`planners.transit.legs_clearance` does).
REPORT_CAP_M = 2.0
#: Points per batch of validity checks: bounds the memory of the sample arrays.
_BATCH_POINTS = 1 << 18
#: The first pass over a batch of segments samples this many times coarser than asked, so that
#: most blocked segments are rejected before they are sampled finely.
_COARSE_FACTOR = 8
#: Faces longer than this are subdivided for the distance queries (the surface is unchanged).
_DISTANCE_MAX_EDGE_M = 0.25
#: Batches at least this large use both cores for the KD-tree queries.
_PARALLEL_POINTS = 20_000


@dataclass(frozen=True)
class TransitParams:
    """Parameters of transit planning.

    Parameters
    ----------
    clearance_m : float
        Smallest distance to the believed mesh anywhere on a transit, metres, > 0.
    planner : {"rrtconnect", "prmstar"}
        OMPL planner for a leg whose straight segment is blocked.
    time_limit_s : float
        Planning time per blocked leg, seconds.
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

    clearance_m: float = 0.3
    planner: str = "rrtconnect"
    time_limit_s: float = 1.0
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
        for name in ("clearance_m", "time_limit_s", "check_resolution_m", "strict_resolution_m"):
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
    clearance to the believed mesh along the path (capped at :data:`REPORT_CAP_M`)."""

    ok: bool
    min_clearance_m: float


class FreeSpace:
    """Where the vehicle may be during transit.

    A point is free when

    * its x and y are inside ``limits``;
    * the first surface straight below it is at a distance (its altitude) inside
      ``[limits.altitude_min_m, limits.altitude_max_m]`` (``altitude_mode="window"``) or at most
      ``limits.altitude_max_m`` (``"ceiling"``); a point with no surface beneath is not free;
    * that surface is not the underside of a face (the point would be inside a closed object);
    * its distance to the mesh is at least ``clearance_m``.

    Parameters
    ----------
    mesh : Mesh
        The believed mesh, normals pointing into the water.
    limits : Limits
    clearance_m : float
    altitude_mode : {"window", "ceiling"}

    Attributes
    ----------
    bounds : (2, 3) float64
        A box that contains every free point: x and y from the limits, z from the lowest point
        of the mesh plus the smallest allowed altitude to its highest point plus
        ``altitude_max_m``. It is the OMPL state space's box.
    """

    def __init__(
        self,
        mesh: Mesh,
        limits: Limits,
        clearance_m: float = 0.3,
        altitude_mode: str = "window",
    ):
        if not isinstance(mesh, Mesh):
            raise TypeError(f"mesh must be a replan.mesh.Mesh; got {type(mesh).__name__}")
        if not isinstance(limits, Limits):
            raise TypeError(f"limits must be a replan.vehicle.Limits; got {type(limits).__name__}")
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
        low_alt = limits.altitude_min_m if altitude_mode == "window" else 0.0
        low_alt = max(low_alt, self.clearance_m)
        self.bounds = np.array(
            [
                [limits.x_min_m, limits.y_min_m, mesh.bounds[0, 2] + low_alt],
                [limits.x_max_m, limits.y_max_m, mesh.bounds[1, 2] + limits.altitude_max_m],
            ]
        )
        self.bounds.setflags(write=False)

    @classmethod
    def for_params(cls, mesh: Mesh, limits: Limits, params: TransitParams) -> FreeSpace:
        """The free space with the clearance and altitude mode of ``params``."""
        return cls(mesh, limits, params.clearance_m, params.altitude_mode)

    def __repr__(self) -> str:
        return (
            f"FreeSpace({self.mesh!r}, clearance {self.clearance_m} m, "
            f"altitude {self.altitude_mode}, box {self.bounds.tolist()})"
        )

    # -- geometry caches ----------------------------------------------------------------------
    @cached_property
    def _distance_mesh(self) -> Mesh:
        """The same surface with short edges: the distance bounds below lean on a small
        centre-to-vertex radius, which long slivers (a heightmap's walls) would make large."""
        if float(self.mesh.edge_lengths.max()) <= _DISTANCE_MAX_EDGE_M:
            return self.mesh
        return self.mesh.subdivided(_DISTANCE_MAX_EDGE_M)

    @cached_property
    def _tree(self) -> cKDTree:
        # Unbalanced, non-compact nodes answer the bounded queries below about 4x faster on the
        # benchmark terrains than scipy's defaults.
        return cKDTree(self._distance_mesh.centres, balanced_tree=False, compact_nodes=False)

    @cached_property
    def _radius_m(self) -> float:
        """Largest distance from a face centre to one of its vertices."""
        m = self._distance_mesh
        return float(np.linalg.norm(m.triangles - m.centres[:, None, :], axis=2).max())

    @cached_property
    def _exact(self) -> ClearanceField:
        # capped at the clearance itself: the check only asks "at least clearance_m?"
        return ClearanceField(self._distance_mesh, cap_m=self.clearance_m)

    @cached_property
    def _report(self) -> ClearanceField:
        return ClearanceField(self._distance_mesh, cap_m=REPORT_CAP_M)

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
        p = _as_points(points, "points")
        out = np.zeros(p.shape[0], bool)
        for lo in range(0, p.shape[0], _BATCH_POINTS):
            out[lo : lo + _BATCH_POINTS] = self._valid_batch(p[lo : lo + _BATCH_POINTS])
        return out

    def _valid_batch(self, p: np.ndarray) -> np.ndarray:
        ok = self._in_box(p)
        idx = np.flatnonzero(ok)
        if idx.size:
            ok[idx] = self._clear(p[idx])
        idx = np.flatnonzero(ok)
        if idx.size:
            ok[idx] = self._altitude_ok(p[idx])
        return ok

    def _in_box(self, p: np.ndarray) -> np.ndarray:
        return np.all((p >= self.bounds[0]) & (p <= self.bounds[1]), axis=1)

    def _clear(self, p: np.ndarray) -> np.ndarray:
        c, r = self.clearance_m, self._radius_m
        workers = -1 if p.shape[0] >= _PARALLEL_POINTS else 1
        # Bounded query: unbounded nearest-neighbour search far from a flat mesh is ~20x slower.
        d_centre, _ = self._tree.query(p, k=1, distance_upper_bound=c + r, workers=workers)
        # A face centre lies on its face, so a centre nearer than c proves a face nearer than c;
        # no centre within c + r proves every face is at least c away.
        ok = d_centre >= c + r
        unsure = np.flatnonzero((d_centre >= c) & ~ok)
        if unsure.size:
            ok[unsure] = self._exact.distance(p[unsure]) >= c
        return ok

    def _altitude_ok(self, p: np.ndarray) -> np.ndarray:
        face, alt = self._altitude(p)
        ok = face >= 0
        # The first surface below is the underside of a face: the point is inside an object.
        ok[ok] = self.mesh.normals[face[ok], 2] >= 0.0
        ok &= alt <= self.limits.altitude_max_m
        if self.altitude_mode == "window":
            ok &= alt >= self.limits.altitude_min_m
        return ok

    def _altitude(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        down = np.broadcast_to(np.array([0.0, 0.0, -1.0]), p.shape)
        return self.mesh.first_hit(p, down)

    def explain(self, point: np.ndarray) -> str:
        """Why a point is not free, or ``""`` if it is.

        Parameters
        ----------
        point : (3,) float64
        """
        p = _as_points(np.asarray(point, np.float64).reshape(1, -1), "point")
        x, y, z = (float(v) for v in p[0])
        lim = self.limits
        reasons = []
        if not lim.x_min_m <= x <= lim.x_max_m:
            reasons.append(f"x={x:.3f} m outside [{lim.x_min_m}, {lim.x_max_m}]")
        if not lim.y_min_m <= y <= lim.y_max_m:
            reasons.append(f"y={y:.3f} m outside [{lim.y_min_m}, {lim.y_max_m}]")
        face, alt = self._altitude(p)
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
        d = float(self._report.distance(p)[0])
        if d < self.clearance_m:
            reasons.append(f"clearance {d:.3f} m < {self.clearance_m} m")
        if not reasons and not bool(self.valid(p)[0]):
            # z outside the state box with every other test passing cannot happen; say so anyway
            reasons.append(f"z={z:.3f} m outside the box {self.bounds[:, 2].tolist()}")
        return "; ".join(reasons)

    def check_state(self, state) -> bool:
        """OMPL state validity callable: whether the 3-D state ``state[0:3]`` is free."""
        return bool(self._valid_batch(np.array([[state[0], state[1], state[2]]]))[0])

    def clearance(self, points: np.ndarray) -> np.ndarray:
        """(n,) float64: distance of each (n, 3) point to the mesh, capped at
        :data:`REPORT_CAP_M`."""
        return self._report.distance(_as_points(points, "points"))

    def min_clearance(self, points: np.ndarray) -> float:
        """The smallest of :meth:`clearance` over (n, 3) points (inf for none), computed exactly
        but only for the points that can hold the minimum."""
        p = _as_points(points, "points")
        if p.shape[0] == 0:
            return float("inf")
        r = self._radius_m
        workers = -1 if p.shape[0] >= _PARALLEL_POINTS else 1
        d_centre, _ = self._tree.query(
            p, k=1, distance_upper_bound=REPORT_CAP_M + r, workers=workers
        )
        # The distance to a face is at most that to its centre and at least that minus r, so
        # only points whose lower bound is below the best exact value so far can hold the
        # minimum; visiting them nearest first shrinks that bound quickly.
        lower = d_centre - r
        order = np.argsort(d_centre, kind="stable")
        best = min(float(d_centre[order[0]]), REPORT_CAP_M)
        chunk = 64
        for lo in range(0, order.size, chunk):
            idx = order[lo : lo + chunk]
            idx = idx[lower[idx] < best]
            if idx.size == 0:
                break
            best = min(best, float(self._report.distance(p[idx]).min()))
            chunk *= 2
        return best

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
        a = _as_points(a, "a")
        b = _as_points(b, "b")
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


def _as_points(points: np.ndarray, name: str) -> np.ndarray:
    p = np.asarray(points, np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name} must be an (n, 3) array; got shape {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError(f"{name} must be finite")
    return p


def _as_point(point: np.ndarray, name: str) -> np.ndarray:
    p = np.asarray(point, np.float64)
    if p.shape not in ((3,), (4,)):
        raise ValueError(f"{name} must be a (3,) position or (4,) pose; got shape {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError(f"{name} must be finite; got {p.tolist()}")
    return p[:3].copy()


def _path_length(path: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


def validate_path(
    space: FreeSpace,
    path: np.ndarray,
    resolution_m: float,
    clearance_step_m: float | None = None,
) -> PathCheck:
    """Strict re-validation of a polyline: every sample along every segment must be free.

    Parameters
    ----------
    space : FreeSpace
    path : (k, 3) float64
        k >= 1; a single point is checked as a point.
    resolution_m : float
        Largest spacing of the validity samples along each segment.
    clearance_step_m : float, optional
        Largest spacing of the samples for the reported clearance (default ``resolution_m``);
        the true minimum is at most half of it below the reported one. Exact distances far from
        the mesh are costly, so a coarser step than the validity check's saves time.

    Returns
    -------
    PathCheck
        ``ok`` and the smallest clearance to the mesh over the clearance samples (capped at
        :data:`REPORT_CAP_M`).
    """
    pl = _as_points(path, "path")
    if pl.shape[0] == 0:
        raise ValueError("path must hold at least one point")
    step = resolution_m if clearance_step_m is None else clearance_step_m
    for name, value in (("resolution_m", resolution_m), ("clearance_step_m", step)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name}={value} must be positive and finite")
    if pl.shape[0] == 1:
        return PathCheck(bool(space.valid(pl)[0]), space.min_clearance(pl))
    ok = bool(space.segments_valid(pl[:-1], pl[1:], resolution_m).all())
    return PathCheck(ok, space.min_clearance(_sample_polyline(pl, step)))


def _sample_polyline(pl: np.ndarray, step_m: float) -> np.ndarray:
    a, b = pl[:-1], pl[1:]
    cnt = np.ceil(np.linalg.norm(b - a, axis=1) / step_m).astype(np.int64) + 1
    owner = np.repeat(np.arange(a.shape[0]), cnt)
    first = np.concatenate([[0], np.cumsum(cnt)[:-1]])
    frac = (np.arange(owner.size) - first[owner]) / np.maximum(cnt[owner] - 1, 1)
    return a[owner] + (b - a)[owner] * frac[:, None]


# -- OMPL ---------------------------------------------------------------------------------------
@contextlib.contextmanager
def _quiet_ompl() -> Iterator[None]:
    """OMPL logs every plan at INFO level; keep warnings and errors only, then restore."""
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_WARN)
    try:
        yield
    finally:
        ou.setLogLevel(level)


@functools.cache
def _seed_setter() -> Callable[[int], None]:
    """``ompl::RNG::setSeed``: from the bindings if they have it, else from ``libompl.so``."""
    if hasattr(ou.RNG, "setSeed"):
        return ou.RNG.setSeed
    import ompl

    path = Path(ompl.__file__).parent / "libompl.so"
    try:
        fn = ctypes.CDLL(str(path))["_ZN4ompl3RNG7setSeedEm"]  # setSeed(std::uint_fast32_t)
    except (OSError, AttributeError) as exc:
        raise RuntimeError(
            f"cannot seed OMPL: its bindings lack RNG.setSeed and {path} does not export "
            "ompl::RNG::setSeed; without it planned legs are not reproducible"
        ) from exc
    fn.argtypes = [ctypes.c_ulong]
    fn.restype = None
    return fn


def _set_ompl_seed(seed: int) -> None:
    """Reseed OMPL's process-wide seed generator (every RNG created afterwards follows it)."""
    setter = _seed_setter()
    level = ou.getLogLevel()
    # OMPL logs an error when reseeding after the first RNG was made, yet reseeds all the same.
    ou.setLogLevel(ou.LOG_NONE)
    try:
        setter(int(seed))
    finally:
        ou.setLogLevel(level)


def _ompl_seed(seed: int, *keys: int) -> int:
    """A seed in [1, 2**31 - 1] for OMPL (0 is not allowed) derived from ``seed`` and ``keys``."""
    state = np.random.SeedSequence([int(seed) & 0xFFFFFFFF, *keys]).generate_state(1)[0]
    return int(state % (2**31 - 1)) + 1


class _SegmentMotionValidator(ob.MotionValidator):
    """Checks a whole motion in one vectorised call instead of one Python call per state."""

    def __init__(self, si: ob.SpaceInformation, space: FreeSpace, resolution_m: float):
        super().__init__(si)
        self._space = space
        self._resolution_m = resolution_m

    def checkMotion(self, s1, s2) -> bool:  # noqa: N802 - OMPL's name
        a = np.array([[s1[0], s1[1], s1[2]]])
        b = np.array([[s2[0], s2[1], s2[2]]])
        return bool(self._space.segments_valid(a, b, self._resolution_m)[0])


def _ompl_plan(
    space: FreeSpace,
    a: np.ndarray,
    b: np.ndarray,
    params: TransitParams,
    seed: int,
    resolution_m: float,
) -> tuple[np.ndarray | None, str]:
    """Plan a -> b with OMPL, checking motions every ``resolution_m``; the path (k, 3) or None,
    and a note."""
    with _quiet_ompl():
        _set_ompl_seed(seed)
        state_space = ob.RealVectorStateSpace(3)
        box = ob.RealVectorBounds(3)
        for i in range(3):
            box.setLow(i, float(space.bounds[0, i]))
            box.setHigh(i, float(space.bounds[1, i]))
        state_space.setBounds(box)
        setup = og.SimpleSetup(state_space)
        setup.setStateValidityChecker(space.check_state)
        si = setup.getSpaceInformation()
        # OMPL's resolution is a fraction of the space's extent, not a length
        si.setStateValidityCheckingResolution(resolution_m / state_space.getMaximumExtent())
        validator = _SegmentMotionValidator(si, space, resolution_m)
        si.setMotionValidator(validator)
        start, goal = state_space.allocState(), state_space.allocState()
        for i in range(3):
            start[i] = float(a[i])
            goal[i] = float(b[i])
        setup.setStartAndGoalStates(start, goal)
        planner = og.RRTConnect(si) if params.planner == "rrtconnect" else og.PRMstar(si)
        setup.setPlanner(planner)
        status = setup.solve(params.time_limit_s)
        if not setup.haveExactSolutionPath():
            return None, f"OMPL {params.planner}: {status.asString()} in {params.time_limit_s} s"
        if params.simplify:
            # simplifyMax has no time limit, so its result depends only on the seed
            setup.simplifySolution()
        states = setup.getSolutionPath().getStates()
        path = np.array([[s[0], s[1], s[2]] for s in states], np.float64)
        del validator, setup
    return path, ""


# -- legs ---------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class LegResult:
    """One transit leg.

    Attributes
    ----------
    path : (k, 3) float64
        k >= 2, from the leg's start to its end. For ``failed`` and ``time_limit`` legs it is the
        straight segment, which is **not** free: check :attr:`ok` before flying it.
    status : {"straight", "planned", "failed", "time_limit"}
        ``straight``: the straight segment passed the strict check. ``planned``: OMPL's path
        passed it. ``failed``: an end is not free, or the planned path failed the strict check.
        ``time_limit``: OMPL found no exact solution in its time limit.
    length_m : float
        Length of ``path``.
    min_clearance_m : float
        Smallest clearance to the believed mesh at samples along ``path`` spaced at most
        ``check_resolution_m`` (the true minimum is at most half of that lower), capped at
        :data:`REPORT_CAP_M`. Validity itself is checked at ``strict_resolution_m``.
    time_s : float
        Wall time spent on the leg.
    note : str
        Why a leg failed; for a planned leg, whether it needed a second plan with motions checked
        at the strict resolution; empty otherwise.
    """

    path: np.ndarray
    status: str
    length_m: float
    min_clearance_m: float
    time_s: float = 0.0
    note: str = ""

    def __post_init__(self) -> None:
        p = np.asarray(self.path, np.float64)
        if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 2:
            raise ValueError(f"a leg's path must be (k >= 2, 3); got shape {p.shape}")
        if self.status not in LEG_STATUSES:
            raise ValueError(f"status={self.status!r} is not one of {list(LEG_STATUSES)}")
        p.setflags(write=False)
        object.__setattr__(self, "path", p)

    @property
    def ok(self) -> bool:
        """Whether the path may be flown (``straight`` or ``planned``)."""
        return self.status in ("straight", "planned")


def _check_space_params(space: FreeSpace, params: TransitParams) -> None:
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


def plan_leg(
    space: FreeSpace, a: np.ndarray, b: np.ndarray, params: TransitParams, seed: int = 0
) -> LegResult:
    """A collision-free transit from ``a`` to ``b``.

    The straight segment is used when it is free at ``params.strict_resolution_m``; otherwise
    OMPL plans (``params.planner``, ``params.time_limit_s``), the path is simplified, and it is
    re-validated at ``params.strict_resolution_m``. A path that fails that check is never
    returned as usable: the leg is ``failed``.

    Parameters
    ----------
    space : FreeSpace
        Built with ``params``' clearance and altitude mode (:meth:`FreeSpace.for_params`).
    a, b : (3,) or (4,) float64
        Start and end positions (a pose's yaw is ignored).
    params : TransitParams
    seed : int
        Seeds OMPL: the same seed gives the same path (RRT-Connect, solved within the limit).

    Returns
    -------
    LegResult
        An end that is not free gives a ``failed`` leg whose note says why; it is not an error,
        so that one bad way point does not stop a plan's other legs.

    Raises
    ------
    ValueError
        On malformed input: shapes, non-finite values, ``space`` and ``params`` that disagree.
    """
    _check_space_params(space, params)
    a = _as_point(a, "a")
    b = _as_point(b, "b")
    clock = time.perf_counter()
    straight = np.stack([a, b])

    def failed(status: str, note: str) -> LegResult:
        return LegResult(
            straight,
            status,
            _path_length(straight),
            space.min_clearance(_sample_polyline(straight, params.check_resolution_m)),
            time.perf_counter() - clock,
            note,
        )

    bad_ends = [
        f"{name} {p.round(3).tolist()}: {why}"
        for name, p in (("start", a), ("end", b))
        if (why := space.explain(p))
    ]
    if bad_ends:
        return failed("failed", "not free: " + " | ".join(bad_ends))
    check = validate_path(space, straight, params.strict_resolution_m, params.check_resolution_m)
    if check.ok:
        return LegResult(
            straight,
            "straight",
            _path_length(straight),
            check.min_clearance_m,
            time.perf_counter() - clock,
        )
    # The altitude window is not continuous (it jumps at the edge of an obstacle), so a path
    # free at the planner's resolution can still fail the strict check; then plan once more
    # with motions checked at the strict resolution, which costs about 5x per motion.
    failures: list[str] = []
    for resolution_m in dict.fromkeys((params.check_resolution_m, params.strict_resolution_m)):
        path, note = _ompl_plan(space, a, b, params, _ompl_seed(seed), resolution_m)
        if path is None:
            return failed("time_limit", "; ".join([*failures, note]))
        check = validate_path(space, path, params.strict_resolution_m, params.check_resolution_m)
        if check.ok:
            return LegResult(
                path,
                "planned",
                _path_length(path),
                check.min_clearance_m,
                time.perf_counter() - clock,
                "; ".join(
                    f"{f}; planned again at {params.strict_resolution_m} m" for f in failures
                ),
            )
        failures.append(
            f"OMPL {params.planner} path checked every {resolution_m} m failed the strict check "
            f"at {params.strict_resolution_m} m (min clearance {check.min_clearance_m:.3f} m)"
        )
    return failed("failed", "; ".join(failures))


def plan_legs(
    space: FreeSpace,
    start: np.ndarray,
    positions: np.ndarray,
    params: TransitParams,
    seed: int = 0,
) -> list[LegResult]:
    """:func:`plan_leg` for start -> positions[0] -> positions[1] -> ...

    Parameters
    ----------
    space : FreeSpace
    start : (3,) or (4,) float64
    positions : (n, 3) or (n, 4) float64
    params : TransitParams
    seed : int
        Leg i is seeded from (seed, i).

    Returns
    -------
    n LegResult, one per leg, failures included.
    """
    pts = np.asarray(positions, np.float64)
    if pts.ndim != 2 or pts.shape[1] not in (3, 4):
        raise ValueError(f"positions must be (n, 3) or (n, 4); got shape {pts.shape}")
    chain = np.vstack([_as_point(start, "start"), pts[:, :3]])
    return [
        plan_leg(space, chain[i], chain[i + 1], params, seed=_ompl_seed(seed, i))
        for i in range(pts.shape[0])
    ]


# -- all pairs ----------------------------------------------------------------------------------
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
    """

    positions: np.ndarray
    length: np.ndarray
    straight: np.ndarray
    valid_endpoints: np.ndarray
    roadmap_nodes: np.ndarray
    notes: tuple[str, ...]
    time_s: float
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

    Returns
    -------
    TransitMatrix
        Pairs the roadmap does not connect get ``inf`` length and a note; so do pairs with an
        end that is not free.
    """
    _check_space_params(space, params)
    pts = np.asarray(positions, np.float64)
    if pts.ndim != 2 or pts.shape[1] not in (3, 4):
        raise ValueError(f"positions must be (n, 3) or (n, 4); got shape {pts.shape}")
    pts = _as_points(pts[:, :3], "positions")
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
    if blocked_i.size:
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
        _predecessors=predecessors,
    )
