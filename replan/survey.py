"""The initial observation phase: a lawn-mower survey path, and a simulation of flying it that
records the light-section laser point cloud, the camera images and the flown trajectory.

Flight model (used for the survey and, through :func:`fly_waypoints`, for re-planned paths):
the hovering motion of :mod:`replan.motion`, the same one :func:`replan.cost.plan_cost` scores:
the vehicle translates to each way point holding its heading and pivots there to the way
point's yaw. Images taken "at a way point" are taken once that turn is done. The world's errors
(:mod:`replan.errors`) move the true path off the commanded one and the logged poses off the
true ones; the hull is checked against the true terrain, and a contact ends the flight.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from scipy import ndimage

from replan.clearance import ClearanceField
from replan.errors import ErrorProfile, NavState, control_error
from replan.errors import profile as error_profile
from replan.geometry import as_poses, wrap_angle
from replan.images import Image
from replan.motion import Motion, hover_motion
from replan.navigation import (
    Fix,
    HeightMap,
    NavFilter,
    NavigationParams,
    SurveyRegistration,
    filter_depth,
    register_survey,
    terrain_fix,
)
from replan.reconstruct import OnlineThin
from replan.terrain import Terrain
from replan.vehicle import TRI_TON, Camera, Vehicle

if TYPE_CHECKING:
    from replan.coverage import Criteria

__all__ = [
    "SURVEY_PATTERNS",
    "RangingParams",
    "Flight",
    "SurveyLog",
    "lawnmower",
    "leg_tracks",
    "fly_waypoints",
    "simulate_survey",
    "check_waypoints",
    "laser_rays",
]

#: How a survey's tracks may be spaced: ``paper`` from the downward camera's field of view (the
#: tank's three routes), ``credited`` from the footprint criterion [c] credits.
SURVEY_PATTERNS = ("paper", "credited")

#: Legs whose horizontal headings differ by less than this are one straight run (radians).
_SAME_HEADING_RAD = 1e-3
#: Legs shorter than this horizontally are vertical: they keep the current heading (metres).
_VERTICAL_LEG_M = 1e-6


# -- parameters -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class RangingParams:
    """The light-section ranging simulation.

    Parameters
    ----------
    rays_per_laser : int
        Rays cast across each sheet laser's fan per terrain sample (>= 2). The default, 800,
        spaces the returns 3-7 mm apart across the centre of the fan and under 1 cm at its edges
        on a flat floor 2 m below (forward laser, the sparser one: 4.6 m range).
    max_range_m : float
        Returns farther than this are not seen (light is absorbed), metres.
    """

    rays_per_laser: int = 800
    max_range_m: float = 10.0

    def coarser(self, k: float) -> RangingParams:
        """The fan cast with k times fewer rays (at least 2): for a survey thinned k times
        coarser than the reconstruction's default (a field site's, :class:`~replan.
        reconstruct.OnlineThin`), whose voxels would otherwise each average k times more
        returns across the fan and cost k times the ray casting (field100, k = 4: 200 rays,
        returns about 1-4 cm apart across the fan, in voxels of 8 cm). Same ``max_range_m``."""
        if not (np.isfinite(k) and k >= 1):
            raise ValueError(f"RangingParams.coarser: k={k} must be >= 1")
        return dataclasses.replace(self, rays_per_laser=max(2, int(round(self.rays_per_laser / k))))

    def __post_init__(self) -> None:
        if int(self.rays_per_laser) != self.rays_per_laser or self.rays_per_laser < 2:
            raise ValueError(
                f"RangingParams: rays_per_laser={self.rays_per_laser} must be an integer >= 2"
            )
        if not (np.isfinite(self.max_range_m) and self.max_range_m > 0):
            raise ValueError(f"RangingParams: max_range_m={self.max_range_m} must be positive")


# -- results --------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Flight:
    """A flown path: the images it took and the vehicle's true and estimated poses over time.

    Attributes
    ----------
    waypoints : (n, 4) float64
        The commanded way points (x, y, z, yaw); the first is the start.
    reached : (n, 4) float64
        Where the vehicle's estimate arrived (the command within the acceptance radius).
    flown_waypoints : (n, 4) float64
        The true poses on arrival.
    waypoint_time_s : (n,) float64
        When each way point was reached and turned to its yaw.
    images : list of Image
        In time order; at equal times, in the vehicle's camera order. ``pose`` is the logged
        estimate, ``true_pose`` the truth.
    trajectory : (T, 5) float64
        t, x, y, z, yaw as truly flown, at the control rate, plus the last pose.
    estimate : (T, 5) float64
        The navigation estimate at the same times.
    motion : Motion
        The commanded motion the estimate follows (before the control error).
    nav_end : NavState
        The navigation error at the end, for the next phase to continue from.
    collision_time_s : float or None
        When the hull touched the true terrain; the flight stopped there.
    min_clearance_m : float
        Smallest hull clearance to the true terrain along the flight (capped; nan unchecked).
    nav_filter : NavFilter
        The vehicle's belief of its own horizontal error (relative to its map) at the end.
    fixes : tuple of Fix
        The terrain-relative fixes of the flight, in time order (none: dead reckoning).
    """

    waypoints: np.ndarray
    reached: np.ndarray
    flown_waypoints: np.ndarray
    waypoint_time_s: np.ndarray
    images: list[Image]
    trajectory: np.ndarray
    estimate: np.ndarray
    motion: Motion = field(repr=False)
    nav_end: NavState = field(repr=False)
    collision_time_s: float | None = None
    min_clearance_m: float = float("nan")
    nav_filter: NavFilter = field(default_factory=NavFilter.start, repr=False)
    fixes: tuple[Fix, ...] = field(default=(), repr=False)

    @property
    def collided(self) -> bool:
        return self.collision_time_s is not None

    @property
    def start_time_s(self) -> float:
        return float(self.trajectory[0, 0])

    @property
    def end_time_s(self) -> float:
        return float(self.trajectory[-1, 0])

    @property
    def duration_s(self) -> float:
        return self.end_time_s - self.start_time_s

    @property
    def end_pose(self) -> np.ndarray:
        """(4,) float64: the commanded-frame pose the vehicle believes it ended at."""
        return self.estimate[-1, 1:5].copy()

    def poses_at(self, time_s: np.ndarray) -> np.ndarray:
        """(m, 4) float64: the true poses at the given times (interpolated, clamped)."""
        return _interp_poses(self.trajectory, time_s)


@dataclass(frozen=True, eq=False)
class SurveyLog:
    """Everything the initial survey recorded.

    Attributes
    ----------
    points : (P, 3) float64
        Laser returns in the world frame, as the vehicle computes them from its navigation
        estimate (equal to the true pose when navigation is perfect).
        Thinned as logged (``thin_voxel_m`` > 0): one centroid per voxel
        (:class:`~replan.reconstruct.OnlineThin`), and the per-point fields below are those
        of the voxel's first return, the outlier flag its returns' majority.
    point_track : (P,) int64
        Survey track each point was measured on (see :func:`leg_tracks`), for colouring as the
        paper's Fig. 15 does.
    point_laser : (P,) int64
        Index into ``vehicle.lasers`` (``laser_names``) of the laser that measured each point.
    point_time_s : (P,) float64
        Terrain sample time of each point.
    point_is_outlier : (P,) bool
        Ground truth for tests: the point is a simulated backscatter return, not the surface.
    images : list of Image
        Every camera at every image sample and at the survey's turning way points, logged at
        the navigation estimate (``true_pose``: the truth).
    trajectory : (T, 5) float64
        t, x, y, z, yaw as truly flown, at the control rate.
    waypoints : (n, 4) float64
        The way points flown.
    laser_names : tuple of str
    n_rays : int
        Rays cast in total (hits and misses).
    flight : Flight
        The flight itself (estimate, navigation error at its end, collision).
    profile : str
        The error profile it was flown in.
    thin_voxel_m : float
        The voxel the returns were thinned at as they were logged; 0: every return kept.
    registration : SurveyRegistration or None
        The track-to-track registration applied to ``points``, the images' logged poses and
        the flight's estimate (None: not registered).
    """

    points: np.ndarray
    point_track: np.ndarray
    point_laser: np.ndarray
    point_time_s: np.ndarray
    point_is_outlier: np.ndarray
    images: list[Image]
    trajectory: np.ndarray
    waypoints: np.ndarray
    laser_names: tuple[str, ...]
    n_rays: int
    flight: Flight | None = field(default=None, repr=False)
    profile: str = "ideal"
    thin_voxel_m: float = 0.0
    registration: SurveyRegistration | None = field(default=None, repr=False)

    @property
    def collided(self) -> bool:
        """True if the hull touched the true terrain (the survey stopped there)."""
        return self.flight is not None and self.flight.collided

    @property
    def n_points(self) -> int:
        return int(self.points.shape[0])

    @property
    def n_tracks(self) -> int:
        return int(self.point_track.max()) + 1 if self.n_points else 0


# -- the lawn-mower path --------------------------------------------------------------------------
def lawnmower(
    terrain: Terrain,
    vehicle: Vehicle = TRI_TON,
    altitude_m: float = 2.0,
    track_spacing_m: float | None = None,
    overlap: float = 0.2,
    heading: str = "x",
    n_tracks: int | None = None,
    follow_radius_m: float = 1.0,
    waypoint_spacing_m: float = 0.25,
    credited_by: Criteria | None = None,
) -> np.ndarray:
    """Way points of a lawn-mower survey at constant altitude over the terrain.

    The area is the terrain's ``bounds_xy_m`` (:meth:`Terrain.limits`). Tracks run
    along ``heading``, alternately forwards and backwards, joined by transits at their ends.
    Each track is inset by half the downward camera's footprint so that the footprint's edge
    meets the area's edge (along and across the tracks). Across the tracks, the count is chosen
    from the footprint width ``w = 2 h tan(fov_h / 2)`` (the image horizontal lies across the
    track) and the overlap: the nearest whole number of tracks to what spacing ``w (1 -
    overlap)`` asks for, but never so few that neighbouring footprints leave a gap; the tracks
    are then spread evenly, so the realised overlap is near, not exactly, ``overlap``. For the
    ``tank`` (6.8 m wide, 2.6 m footprint at 2 m) that is the paper's three tracks, 2.10 m
    apart (realised overlap 0.19).

    Height follows the terrain as the paper's altitude control does, but safely: the terrain's
    highest point within ``follow_radius_m`` (horizontally) of the path is taken (a max filter
    over a 0.1 m grid of :meth:`Terrain.surface_z`), smoothed by a running mean over
    ``follow_radius_m`` of path length (which keeps it at or above the true terrain, since
    the mean's window is inside the max's), and ``altitude_m`` is added; the result is clipped
    into the vehicle's altitude window over the point straight below. Way points are placed
    every ``waypoint_spacing_m`` along the path and those that lie on a straight line with
    their neighbours are dropped, so a flat track has just its two ends.

    Parameters
    ----------
    terrain : Terrain
    vehicle : Vehicle
        Needs a downward-looking camera unless ``track_spacing_m`` is given.
    altitude_m : float
        Survey altitude, within the vehicle's altitude window.
    track_spacing_m : float, optional
        Fixed spacing between tracks; the count is then the fewest at no more than this spacing.
    overlap : float
        Nominal fraction in [0, 1) of the footprint shared by neighbouring tracks.
    heading : {"x", "y"}
        Direction of the tracks.
    n_tracks : int, optional
        Fixed number of tracks (overrides the spacing and overlap rules).
    follow_radius_m : float
        Horizontal radius of the terrain following's look-around, metres (> 0).
    waypoint_spacing_m : float
        Spacing of candidate way points along the path, metres (> 0).
    credited_by : Criteria, optional
        Size the footprint by what criterion [c] credits instead of the field of view: across
        the track ``2 h v_max`` (image horizontal), along it ``2 h h_max``. For Tri-TON at 2 m
        that is 1.52 m instead of the camera's 2.60 m, so that no strip between tracks is
        imaged but never credited.

    Returns
    -------
    (n, 4) float64: x, y, z, yaw, yaw along each track (0 or pi for "x", +-pi/2 for "y").

    Raises
    ------
    ValueError
        On a parameter out of range (named with its value) or an area outside the limits.
    """
    lo, hi = vehicle.altitude_min_m, vehicle.altitude_max_m
    if not (np.isfinite(altitude_m) and lo <= altitude_m <= hi):
        raise ValueError(
            f"altitude_m={altitude_m} must lie in the vehicle's altitude window [{lo}, {hi}]"
        )
    if not (np.isfinite(overlap) and 0.0 <= overlap < 1.0):
        raise ValueError(f"overlap={overlap} must be in [0, 1)")
    if heading not in ("x", "y"):
        raise ValueError(f"heading={heading!r} must be 'x' or 'y'")
    if track_spacing_m is not None and not (np.isfinite(track_spacing_m) and track_spacing_m > 0):
        raise ValueError(f"track_spacing_m={track_spacing_m} must be positive")
    if n_tracks is not None and (int(n_tracks) != n_tracks or n_tracks < 1):
        raise ValueError(f"n_tracks={n_tracks} must be a positive integer")
    for label, value in (
        ("follow_radius_m", follow_radius_m),
        ("waypoint_spacing_m", waypoint_spacing_m),
    ):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{label}={value} must be positive")

    camera = _downward_camera(vehicle)
    if camera is None and track_spacing_m is None and n_tracks is None:
        raise ValueError(
            f"vehicle {vehicle.name!r} has no downward camera (depression -90 deg) to size the "
            f"tracks from; give track_spacing_m or n_tracks"
        )
    fov_h, fov_v = (camera.fov_h_deg, camera.fov_v_deg) if camera else (0.0, 0.0)
    width_m = 2.0 * altitude_m * np.tan(np.deg2rad(fov_h) / 2.0)
    length_m = 2.0 * altitude_m * np.tan(np.deg2rad(fov_v) / 2.0)
    if credited_by is not None:
        width_m = min(width_m, 2.0 * altitude_m * credited_by.v_max) if camera else width_m
        length_m = min(length_m, 2.0 * altitude_m * credited_by.h_max) if camera else length_m

    lim = terrain.limits(vehicle)  # the area, and a hull that can turn in it
    bx, by = (lim.x_min_m, lim.x_max_m), (lim.y_min_m, lim.y_max_m)
    along, across = (bx, by) if heading == "x" else (by, bx)
    u0, u1 = _inset(along, length_m)
    v0, v1 = _inset(across, width_m)
    span = v1 - v0
    if n_tracks is not None:
        n = int(n_tracks)
    elif track_spacing_m is not None:
        n = int(np.ceil(span / track_spacing_m - 1e-9)) + 1
    else:
        nominal = width_m * (1.0 - overlap)
        n = int(np.round(span / nominal)) + 1
        while n > 1 and span / (n - 1) > width_m:
            n += 1
    n = max(n, 1)
    vs = np.linspace(v0, v1, n) if n > 1 else np.array([(v0 + v1) / 2.0])

    # corner points of the path in (u, v); odd tracks run backwards
    starts = np.where(np.arange(n) % 2 == 0, u0, u1)
    ends = np.where(np.arange(n) % 2 == 0, u1, u0)
    corners_uv = np.column_stack([np.column_stack([starts, ends]).ravel(), np.repeat(vs, 2)])
    forward_yaw = 0.0 if heading == "x" else np.pi / 2.0
    track_yaw = np.where(np.arange(n) % 2 == 0, forward_yaw, wrap_angle(forward_yaw + np.pi))
    corners_xy = corners_uv if heading == "x" else corners_uv[:, ::-1]
    corner_yaw = np.repeat(track_yaw, 2)

    xy, yaw, corner = _densify(corners_xy, corner_yaw, waypoint_spacing_m)
    z = _follow_terrain(terrain, xy, altitude_m, follow_radius_m, (bx, by))
    under = terrain.surface_z(xy)
    z = np.minimum(z, under + lim.altitude_max_m)
    z = np.maximum(z, under + lim.altitude_min_m)
    keep = corner | ~_collinear(np.column_stack([xy, z]))
    return np.column_stack([xy[keep], z[keep], yaw[keep]])


def _downward_camera(vehicle: Vehicle) -> Camera | None:
    for c in vehicle.cameras:
        if c.looks_down:
            return c
    return None


def _inset(interval: tuple[float, float], footprint_m: float) -> tuple[float, float]:
    lo, hi = interval[0] + footprint_m / 2.0, interval[1] - footprint_m / 2.0
    if lo > hi:
        mid = (interval[0] + interval[1]) / 2.0
        return mid, mid
    return lo, hi


def _densify(
    corners_xy: np.ndarray, corner_yaw: np.ndarray, spacing_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points every <= spacing_m along the polyline; interior points head along their segment."""
    xy, yaw, corner = [corners_xy[:1]], [corner_yaw[:1]], [np.array([True])]
    for a in range(len(corners_xy) - 1):
        p, q = corners_xy[a], corners_xy[a + 1]
        length = float(np.hypot(*(q - p)))
        k = max(int(np.ceil(length / spacing_m - 1e-9)), 1)
        s = np.arange(1, k + 1)[:, None] / k
        xy.append(p + s * (q - p))
        seg_yaw = np.arctan2(*(q - p)[::-1]) if length > 0 else corner_yaw[a + 1]
        y = np.full(k, seg_yaw)
        y[-1] = corner_yaw[a + 1]
        yaw.append(y)
        c = np.zeros(k, bool)
        c[-1] = True
        corner.append(c)
    xy_all = np.concatenate(xy)
    yaw_all = np.concatenate(yaw)
    corner_all = np.concatenate(corner)
    # drop repeated points (a zero-length segment) but keep the later one's yaw
    same = np.r_[np.all(np.isclose(xy_all[1:], xy_all[:-1], atol=1e-9), axis=1), False]
    return xy_all[~same], yaw_all[~same], corner_all[~same]


def _terrain_top(
    terrain: Terrain, lo: np.ndarray, hi: np.ndarray, radius_m: float, cell_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x, y and the highest terrain within ``radius_m`` (a max filter, -inf where there is no
    surface) on a grid of ``cell_m`` over the box ``lo``..``hi``."""
    gx = np.arange(lo[0], hi[0] + cell_m, cell_m)
    gy = np.arange(lo[1], hi[1] + cell_m, cell_m)
    mx, my = np.meshgrid(gx, gy)
    dem = terrain.surface_z(np.column_stack([mx.ravel(), my.ravel()])).reshape(mx.shape)
    if np.isnan(dem).all():
        raise ValueError(f"terrain {terrain.name!r} has no surface beneath the survey path")
    dem = np.where(np.isnan(dem), -np.inf, dem)
    # disc of radius_m plus one cell, so nearest-cell look-ups stay conservative
    r = int(np.ceil(radius_m / cell_m)) + 1
    oy, ox = np.mgrid[-r : r + 1, -r : r + 1]
    disc = (ox**2 + oy**2) * cell_m**2 <= (radius_m + cell_m) ** 2
    return gx, gy, ndimage.maximum_filter(dem, footprint=disc, mode="nearest")


@dataclass(frozen=True, eq=False)
class AltitudeHold:
    """A survey's altitude control as a vehicle flies it: the plan's depth at each point of a
    track is a height over the seabed there (:func:`lawnmower`: over the highest terrain within
    ``follow_radius_m``), the echo sounder (the DVL's beams) measures the height over the
    seabed the vehicle is truly over, and the controller holds the planned height: the depth
    moves by top(true x-y) - top(commanded x-y), ``top`` the highest terrain within the
    terrain-following radius, interpolated on a grid of a few cm. Where navigation has
    drifted, the vehicle is over other ground than the plan's, and its depth follows that
    ground. (Holding the planned depth instead, a 2 m survey of field50 at sea met a rock
    after 13,195 s, 2.9 m of drift.)

    Attributes
    ----------
    gx, gy : (nx,), (ny,) float64
        The grid's x and y.
    top : (ny, nx) float64
        The highest terrain within the radius of each node; NaN where there is no surface
        (no echo: the depth is held there).
    """

    gx: np.ndarray
    gy: np.ndarray
    top: np.ndarray

    @classmethod
    def over(cls, terrain: Terrain, waypoints: np.ndarray, radius_m: float = 1.0) -> AltitudeHold:
        """The hold over the survey's way points' area, with room for navigation drift."""
        cell_m = min(0.1, radius_m / 2.0)
        margin = radius_m + cell_m + HOLD_MARGIN_M
        xy = np.asarray(waypoints, np.float64)[:, :2]
        gx, gy, top = _terrain_top(
            terrain, xy.min(axis=0) - margin, xy.max(axis=0) + margin, radius_m, cell_m
        )
        return cls(gx, gy, np.where(np.isfinite(top), top, np.nan))

    def _at(self, xy: np.ndarray) -> np.ndarray:
        fx = np.clip((xy[:, 0] - self.gx[0]) / (self.gx[1] - self.gx[0]), 0, len(self.gx) - 1)
        fy = np.clip((xy[:, 1] - self.gy[0]) / (self.gy[1] - self.gy[0]), 0, len(self.gy) - 1)
        return ndimage.map_coordinates(self.top, [fy, fx], order=1, mode="nearest")

    def depth_change(self, true_xy: np.ndarray, commanded_xy: np.ndarray) -> np.ndarray:
        """(n,) metres the depth moves to keep the planned height over the true seabed."""
        dz = self._at(true_xy) - self._at(commanded_xy)
        return np.where(np.isfinite(dz), dz, 0.0)


#: How far beyond the survey's way points the altitude hold's grid reaches (navigation drift).
HOLD_MARGIN_M = 10.0


def _follow_terrain(
    terrain: Terrain,
    xy: np.ndarray,
    altitude_m: float,
    radius_m: float,
    area: tuple[tuple[float, float], tuple[float, float]],
) -> np.ndarray:
    """Height of a terrain-following path: smoothed local maximum of the terrain + altitude."""
    cell_m = min(0.1, radius_m / 2.0)
    lo = np.minimum(xy.min(axis=0), [area[0][0], area[1][0]]) - radius_m - cell_m
    hi = np.maximum(xy.max(axis=0), [area[0][1], area[1][1]]) + radius_m + cell_m
    gx, gy, top = _terrain_top(terrain, lo, hi, radius_m, cell_m)

    # the path's arc length, finely resampled for the running mean
    seg = np.hypot(*np.diff(xy, axis=0).T)
    s = np.r_[0.0, np.cumsum(seg)]
    fine_s = np.arange(0.0, s[-1] + cell_m, cell_m / 2.0)
    fine_xy = np.column_stack([np.interp(fine_s, s, xy[:, 0]), np.interp(fine_s, s, xy[:, 1])])
    ix = np.clip(np.rint((fine_xy[:, 0] - gx[0]) / cell_m).astype(int), 0, len(gx) - 1)
    iy = np.clip(np.rint((fine_xy[:, 1] - gy[0]) / cell_m).astype(int), 0, len(gy) - 1)
    profile = top[iy, ix]
    if not np.isfinite(profile).any():
        raise ValueError(f"terrain {terrain.name!r} has no surface beneath the survey path")
    profile = np.where(np.isfinite(profile), profile, np.nanmax(profile[np.isfinite(profile)]))
    half = max(int(round(radius_m / 2.0 / (cell_m / 2.0))), 0)
    smooth = ndimage.uniform_filter1d(profile, size=2 * half + 1, mode="nearest")
    # the running mean may not drop below the raw maximum (it never should; guard rounding)
    smooth = np.maximum(smooth, ndimage.minimum_filter1d(profile, size=2 * half + 1))
    return np.interp(s, fine_s, smooth) + altitude_m


def _collinear(p: np.ndarray, tol_m: float = 1e-4) -> np.ndarray:
    """(n,) bool: interior points lying on the segment between their neighbours."""
    out = np.zeros(len(p), bool)
    if len(p) < 3:
        return out
    a, b, c = p[:-2], p[1:-1], p[2:]
    ac = c - a
    length = np.linalg.norm(ac, axis=1)
    t = np.einsum("ij,ij->i", b - a, ac) / np.where(length > 0, length**2, 1.0)
    off = np.linalg.norm(a + t[:, None] * ac - b, axis=1)
    out[1:-1] = (off < tol_m) & (t > 0) & (t < 1)
    return out


# -- flying way points ----------------------------------------------------------------------------
def check_waypoints(terrain: Terrain, vehicle: Vehicle, waypoints: np.ndarray) -> np.ndarray:
    """Validate way points against the vehicle's limits.

    Returns
    -------
    (n, 4) float64 way points.

    Raises
    ------
    ValueError
        Naming each way point outside the limits and the limit it breaks (altitude measured
        straight down to the terrain; nothing beneath counts as too high).
    """
    wp = as_poses(waypoints, name="waypoints")
    if wp.shape[0] == 0:
        raise ValueError("waypoints is empty; give at least one way point")
    bad = terrain.limits(vehicle).violations(wp, terrain.altitude(wp[:, :3]))
    if bad:
        more = f" (and {len(bad) - 10} more)" if len(bad) > 10 else ""
        raise ValueError(
            f"{len(bad)} limit violation(s) of vehicle {vehicle.name!r}: "
            + "; ".join(bad[:10])
            + more
        )
    return wp


def leg_tracks(waypoints: np.ndarray) -> np.ndarray:
    """Which survey track each leg belongs to.

    Legs are grouped into straight runs (consecutive legs of one horizontal heading; vertical
    legs join the run they are in). Runs at least half as long as the longest are tracks,
    numbered 0, 1, ... in flying order; the others (transits between tracks) take the number of
    the track before them (of the first track, before it).

    Parameters
    ----------
    waypoints : (n, 4) float64

    Returns
    -------
    (max(n - 1, 1),) int64
    """
    wp = as_poses(waypoints, name="waypoints")
    if len(wp) < 2:
        return np.zeros(1, np.int64)
    d = np.diff(wp[:, :2], axis=0)
    length = np.hypot(d[:, 0], d[:, 1])
    head = np.arctan2(d[:, 1], d[:, 0])
    run = np.zeros(len(d), np.int64)
    current, last_head = 0, None
    for i in range(len(d)):
        if length[i] > _VERTICAL_LEG_M:
            if last_head is not None and abs(wrap_angle(head[i] - last_head)) > _SAME_HEADING_RAD:
                current += 1
            last_head = head[i]
        run[i] = current
    run_length = np.bincount(run, weights=length)
    is_track = run_length >= 0.5 * run_length.max()
    track_of_run = np.cumsum(is_track) - 1
    track_of_run = np.maximum(track_of_run, 0)
    return track_of_run[run].astype(np.int64)


def fly_waypoints(
    terrain: Terrain,
    vehicle: Vehicle,
    waypoints: np.ndarray,
    seed: int | np.random.Generator = 0,
    *,
    image_at_waypoints: bool | np.ndarray = True,
    periodic_images: bool = True,
    profile: str | ErrorProfile = "ideal",
    nav: NavState | None = None,
    t0_s: float = 0.0,
    control_rate_hz: float = 2.0,
    collisions: bool = True,
    check_limits: bool = True,
    truth_field: ClearanceField | None = None,
    navigation: NavigationParams | None = None,
    reference: HeightMap | None = None,
    nav_filter: NavFilter | None = None,
    ranging: RangingParams | None = None,
) -> Flight:
    """Fly way points (the hovering motion of :mod:`replan.motion`) in an error profile, and
    record the images and the true and estimated trajectories.

    The vehicle's estimate follows the commanded path through each way point where it images
    (reached within the profile's acceptance radius), wandering by the control error; the true
    pose is the estimate less the navigation error (:mod:`replan.errors`). Images are logged at
    the estimate and carry the true pose. If ``collisions``, the hull is checked against the
    true terrain along the true path; at the first contact the flight stops, and nothing
    after it is recorded.

    Parameters
    ----------
    terrain : Terrain
    vehicle : Vehicle
    waypoints : (n, 4) float64
        x, y, z, yaw; the vehicle starts at the first.
    seed : int or numpy.random.Generator
    image_at_waypoints : bool or (n,) bool
        Every camera takes an image at every way point (True), at none (False), or at those
        where the mask is true; those are the stops where the acceptance radius applies.
    periodic_images : bool
        Every camera also takes an image every ``vehicle.image_sample_s`` from ``t0_s``.
    profile : str or ErrorProfile
        The world's errors; ``"ideal"`` flies exactly as commanded.
    nav : NavState, optional
        The navigation error to continue from (default: a new mission's, starting right).
    t0_s : float
        Mission time at the first way point.
    control_rate_hz : float
        Rate of the recorded trajectory (and of the collision check's placements).
    collisions : bool
        Check the hull against the true terrain.
    check_limits : bool
        Reject commanded way points outside the vehicle's limits (``ValueError``).
    truth_field : ClearanceField, optional
        The true terrain's field, to reuse between flights.
    navigation : NavigationParams, optional
        What the vehicle does to navigate (its depth filter; with ``reference`` and
        ``navigation.terrain_fixes``, terrain-relative fixes: :func:`terrain_fixes`); None:
        dead reckoning on the raw sensors.
    reference : HeightMap, optional
        The believed mesh's heights the fixes match against (:meth:`~replan.navigation.
        HeightMap.of_mesh`).
    nav_filter : NavFilter, optional
        The vehicle's belief of its own error at the start (default: none).
    ranging : RangingParams, optional
        The lasers' range (``max_range_m``) for the fixes.

    Returns
    -------
    Flight
    """
    prof = error_profile(profile)
    if check_limits:
        wp = check_waypoints(terrain, vehicle, waypoints)
    else:
        wp = as_poses(waypoints, name="waypoints")
        if wp.shape[0] == 0:
            raise ValueError("waypoints is empty; give at least one way point")
    if not (np.isfinite(control_rate_hz) and control_rate_hz > 0):
        raise ValueError(f"control_rate_hz={control_rate_hz} must be positive")
    if not np.isfinite(t0_s):
        raise ValueError(f"t0_s={t0_s} must be finite")
    mask = _waypoint_mask(image_at_waypoints, len(wp))
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    rng_reach, rng_control, rng_nav, rng_image = rng.spawn(4)
    nav = nav or NavState.start(prof, rng_nav, t0_s, wp[0])
    field_ = (truth_field or ClearanceField(terrain.mesh)) if collisions else None
    fixing = None
    if navigation is not None and navigation.terrain_fixes and reference is not None:
        # the fixes' own stream, so that a flight without them draws what it always drew
        fixing = _Fixing(
            terrain, reference, navigation, ranging or RangingParams(), rng.spawn(1)[0]
        )
    return _fly(
        vehicle,
        wp,
        mask,
        periodic_images,
        prof,
        nav,
        (rng_reach, rng_control, rng_nav, rng_image),
        t0_s,
        control_rate_hz,
        field_,
        navigation=navigation,
        fixing=fixing,
        nav_filter=nav_filter,
    ).flight


def _waypoint_mask(image_at_waypoints: bool | np.ndarray, n: int) -> np.ndarray:
    if isinstance(image_at_waypoints, bool | np.bool_):
        return np.full(n, bool(image_at_waypoints))
    mask = np.asarray(image_at_waypoints)
    if mask.shape != (n,) or mask.dtype != bool:
        raise ValueError(
            f"image_at_waypoints must be a bool or an ({n},) bool mask; got {mask.dtype} "
            f"array of shape {mask.shape}"
        )
    return mask


def _reach(prof: ErrorProfile, rng: np.random.Generator, wp: np.ndarray, stops: np.ndarray):
    """The poses the estimate arrives at: each stop anywhere within the acceptance radius."""
    reached = wp.copy()
    idx = np.flatnonzero(stops)
    idx = idx[idx > 0]
    if prof.reach_radius_m > 0 and idx.size:
        r = prof.reach_radius_m * np.sqrt(rng.random(idx.size))
        a = rng.uniform(-np.pi, np.pi, idx.size)
        reached[idx, 0] += r * np.cos(a)
        reached[idx, 1] += r * np.sin(a)
    if prof.reach_yaw_deg > 0 and idx.size:
        tol = np.deg2rad(prof.reach_yaw_deg)
        reached[idx, 3] = wrap_angle(reached[idx, 3] + rng.uniform(-tol, tol, idx.size))
    return reached


def _fly(
    vehicle: Vehicle,
    wp: np.ndarray,
    mask: np.ndarray,
    periodic_images: bool,
    prof: ErrorProfile,
    nav: NavState,
    rngs: tuple[np.random.Generator, ...],
    t0_s: float,
    control_rate_hz: float,
    truth_field: ClearanceField | None,
    sample_every_s: float | None = None,
    hold: AltitudeHold | None = None,
    *,
    navigation: NavigationParams | None = None,
    fixing: _Fixing | None = None,
    nav_filter: NavFilter | None = None,
) -> _Flown:
    """The flight, and its poses on the fine time grid (which holds the trajectory's times,
    the images' and, every ``sample_every_s``, the terrain samples'); with ``hold``, the depth
    follows the seabed truly beneath (a survey); with ``navigation``, the depth estimate is
    filtered, and with ``fixing`` terrain fixes correct the estimate along the way."""
    rng_reach, rng_control, rng_nav, rng_image = rngs
    reached = _reach(prof, rng_reach, wp, mask)
    motion = hover_motion(reached, vehicle.speed_mps, vehicle.yaw_rate_rps, t0_s)
    end = motion.end_s
    traj_t = np.arange(t0_s, end, 1.0 / control_rate_hz)
    traj_t = np.r_[traj_t, end] if (len(traj_t) == 0 or traj_t[-1] < end) else traj_t
    image_t = motion.arrive_s[mask]
    if periodic_images:
        image_t = np.r_[image_t, np.arange(t0_s, end + 1e-9, vehicle.image_sample_s)]
    image_t = np.sort(image_t, kind="stable")
    sample_t = np.zeros(0)
    if sample_every_s is not None:
        sample_t = np.arange(t0_s, end + 1e-9, sample_every_s)
    grid = np.unique(np.concatenate([traj_t, image_t, sample_t]))
    est = motion.poses_at(grid)
    commanded_xy = est[:, :2].copy()
    est[:, :3] += control_error(prof, rng_control, grid)
    # the error is driven by the true displacement, which the estimate's equals to first order
    error, nav_end = nav.advance(prof, rng_nav, grid, est[:, :2] - np.asarray(nav.error[:2]))
    if navigation is not None and navigation.depth_filter_s > 0:
        error[:, 2] = filter_depth(grid, error[:, 2], navigation.depth_filter_s)
    belief = nav_filter or NavFilter.start()
    fixes: tuple[Fix, ...] = ()
    if fixing is not None:
        error, belief, fixes = terrain_fixes(fixing, vehicle, prof, grid, est, error, belief)
        nav_end = dataclasses.replace(
            nav_end, error=(float(error[-1, 0]), float(error[-1, 1]), *nav_end.error[2:])
        )
    else:
        belief = belief.travelled(prof, _travelled_m(est)[-1])
    true = est - error
    if hold is not None:
        dz = hold.depth_change(true[:, :2], commanded_xy)
        est[:, 2] += dz
        true[:, 2] += dz
    true[:, 3] = wrap_angle(true[:, 3])

    collision_t, min_clear = None, float("nan")
    if truth_field is not None:
        # the record: the exact clearance at every placement of the fine time grid
        min_clear = float(truth_field.hull_clearance(vehicle.hull, true).min())
        # contact: the hull swept between consecutive placements, resolved to 1 cm near 0
        moves = truth_field.sweep_clearance(vehicle.hull, true, precision_m=0.01, cap_m=0.05)
        hit = np.flatnonzero(moves <= 0.0)
        if hit.size:
            collision_t, min_clear = float(grid[hit[0]]), 0.0
            # the flight ends there: so does the navigation's state
            nav_end = dataclasses.replace(
                nav_end,
                time_s=collision_t,
                position_xy=(float(true[hit[0], 0]), float(true[hit[0], 1])),
                error=tuple(float(v) for v in error[hit[0]]),
            )
    stop = np.inf if collision_t is None else collision_t
    rows = ((grid <= stop) & np.isin(grid, traj_t)) | (grid == min(stop, end))
    trajectory = np.column_stack([grid, true])[rows]
    estimate = np.column_stack([grid, est])[rows]

    idx = np.searchsorted(grid, image_t)
    taken = image_t <= stop
    idx, image_t = idx[taken], image_t[taken]
    rates = motion.rates_at(image_t)
    n_cam = len(vehicle.cameras)
    ok = rng_image.random((len(image_t), n_cam)) >= prof.image_failure_prob
    images = [
        Image(
            cam.name,
            est[i],
            float(t),
            bool(ok[k, c]),
            true[i],
            float(rates[k, 0]),
            float(rates[k, 1]),
        )
        for k, (i, t) in enumerate(zip(idx, image_t, strict=True))
        for c, cam in enumerate(vehicle.cameras)
    ]
    arrive = motion.arrive_s
    at = np.searchsorted(grid, np.minimum(arrive, grid[-1]))
    flight = Flight(
        waypoints=wp,
        reached=reached,
        flown_waypoints=true[at],
        waypoint_time_s=arrive,
        images=images,
        trajectory=trajectory,
        estimate=estimate,
        motion=motion,
        nav_end=nav_end,
        collision_time_s=collision_t,
        min_clearance_m=min_clear,
        nav_filter=belief,
        fixes=fixes,
    )
    sample_t = sample_t[sample_t <= stop]
    return _Flown(flight, grid, true, est, sample_t)


def _travelled_m(est: np.ndarray) -> np.ndarray:
    """(T,) the horizontal distance the estimate has travelled at each pose of a track."""
    step = np.hypot(*np.diff(est[:, :2], axis=0).T) if len(est) > 1 else np.zeros(0)
    return np.r_[0.0, np.cumsum(step)]


@dataclass(frozen=True, eq=False)
class _Fixing:
    """What terrain fixes on a flight need: the true terrain (for the simulated returns), the
    believed mesh they register against, the vehicle's parameters and a random stream."""

    terrain: Terrain
    reference: HeightMap
    params: NavigationParams
    ranging: RangingParams
    rng: np.random.Generator


def _measured_ranges(
    dist: np.ndarray, noise: np.ndarray, outlier: np.ndarray, short: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The ranges the light-section system reports for rays whose true hits are ``dist``
    (inf: nothing hit): the hit plus ``noise``, or, where ``outlier``, backscatter at ``short``
    (sqrt of a uniform: spread over the lit sheet's area) of it; and which give a return."""
    with np.errstate(invalid="ignore"):  # inf * 0 where a ray hit nothing
        r = np.where(outlier, short * dist, dist + noise)
    return r, np.isfinite(dist) & (r > 0)


def _returns(
    vehicle: Vehicle,
    prof: ErrorProfile,
    mesh,
    true: np.ndarray,
    rays_per_laser: int,
    max_range_m: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """The laser returns from true poses (S, 4): range noise, and backscatter short of the hit
    (as :func:`simulate_survey` draws them); (points (P, 3), index of each one's pose)."""
    origins, dirs = laser_rays(vehicle, true, rays_per_laser)
    _, dist = mesh.first_hit(origins, dirs, max_range_m)
    k = len(dist)
    noise = rng.normal(0.0, prof.range_sigma_m, k)
    outlier = rng.random(k) < prof.outlier_fraction
    r, hit = _measured_ranges(dist, noise, outlier, np.sqrt(rng.random(k)))
    per_pose = len(vehicle.lasers) * int(rays_per_laser)
    return origins[hit] + r[hit, None] * dirs[hit], np.flatnonzero(hit) // per_pose


def terrain_fixes(
    fixing: _Fixing,
    vehicle: Vehicle,
    prof: ErrorProfile,
    grid: np.ndarray,
    est: np.ndarray,
    error: np.ndarray,
    belief: NavFilter,
) -> tuple[np.ndarray, NavFilter, tuple[Fix, ...]]:
    """Terrain-relative navigation along a flight: every ``window_s`` the returns of the
    window's terrain samples (cast from the true poses, logged at the estimate) are matched
    against the believed mesh's heights (:func:`~replan.navigation.terrain_fix`), and the fix
    corrects the estimate from then on (the vehicle, flying its estimate along the command,
    moves by the correction).

    Parameters
    ----------
    grid : (T,) float64
        The flight's time grid.
    est : (T, 4) float64
        The estimate along it.
    error : (T, 4) float64
        The navigation's error (estimate minus truth) without fixes.
    belief : NavFilter
        The vehicle's belief of its error at the start.

    Returns
    -------
    error : (T, 4) float64
        With the fixes.
    belief : NavFilter
        At the end.
    fixes : tuple of Fix
    """
    params = fixing.params
    error = error.copy()
    travelled = _travelled_m(est)
    samples = np.arange(grid[0], grid[-1] + 1e-9, vehicle.terrain_sample_s)
    at = np.unique(np.minimum(np.searchsorted(grid, samples), len(grid) - 1))
    fixes = []
    done_m = 0.0
    for end in np.arange(grid[0] + params.window_s, grid[-1] + 1e-9, params.window_s):
        idx = at[(grid[at] > end - params.window_s) & (grid[at] <= end)]
        if idx.size == 0:
            continue
        belief = belief.travelled(prof, travelled[idx[-1]] - done_m)
        done_m = travelled[idx[-1]]
        true = est[idx] - error[idx]
        points, pose = _returns(
            vehicle,
            prof,
            fixing.terrain.mesh,
            true,
            params.fix_rays_per_laser,
            fixing.ranging.max_range_m,
            fixing.rng,
        )
        logged = _log_points(points, pose, true, est[idx])
        fix = terrain_fix(logged, fixing.reference, belief.covariance, params, fixing.rng)
        step, belief = belief.update(fix)
        error[grid > end, :2] += step
        fixes.append(fix)
    belief = belief.travelled(prof, travelled[-1] - done_m)
    return error, belief, tuple(fixes)


@dataclass(frozen=True, eq=False)
class _Flown:
    flight: Flight
    grid_s: np.ndarray
    true: np.ndarray
    estimate: np.ndarray
    sample_s: np.ndarray


def _interp_poses(track: np.ndarray, time_s: np.ndarray) -> np.ndarray:
    """(m, 4) poses interpolated in a (T, 5) t, x, y, z, yaw track (yaw along the short way)."""
    t = np.clip(np.atleast_1d(np.asarray(time_s, np.float64)), track[0, 0], track[-1, 0])
    yaw = np.unwrap(track[:, 4])
    out = [np.interp(t, track[:, 0], track[:, k]) for k in (1, 2, 3)]
    return np.column_stack([*out, wrap_angle(np.interp(t, track[:, 0], yaw))])


# -- the survey -----------------------------------------------------------------------------------
def simulate_survey(
    terrain: Terrain,
    vehicle: Vehicle,
    waypoints: np.ndarray,
    seed: int = 0,
    profile: str | ErrorProfile = "ideal",
    ranging: RangingParams | None = None,
    control_rate_hz: float = 2.0,
    collisions: bool = True,
    truth_field: ClearanceField | None = None,
    thin_voxel_m: float | None = None,
    navigation: NavigationParams | None = None,
) -> SurveyLog:
    """Fly a survey and simulate what the light-section ranging system and the cameras record.

    At every terrain sample (every ``vehicle.terrain_sample_s`` from the start) each sheet laser
    is cast against the true terrain from the vehicle's *true* pose as a fan of
    ``ranging.rays_per_laser`` rays in the sheet's plane (the central ray at the laser's
    depression in the body's x-z plane, spreading ``fan_deg`` across the vehicle); all rays of
    all samples go to the ray caster in one call. A ray that hits nothing within
    ``max_range_m`` gives no point. Returns get Gaussian range noise; a fraction of them are
    replaced by backscatter at a random range short of the hit, uniformly spread over the lit
    sheet's area (the false range r has density proportional to r on [0, hit range]). Points
    and image poses are logged with the navigation *estimate*, as the vehicle logs them; the
    profile (:mod:`replan.errors`) says how wrong it is.

    Images are taken by every camera every ``vehicle.image_sample_s`` and at every way point
    where the vehicle turns (the ends of the tracks and transits; way points that only follow
    the terrain along a track take none), each disturbed at the profile's flat rate.

    Parameters
    ----------
    terrain : Terrain
    vehicle : Vehicle
    waypoints : (n, 4) float64
        E.g. from :func:`lawnmower`.
    seed : int
        The same seed gives the same log.
    profile : str or ErrorProfile
        The world's errors (``ideal``, ``tank``, ``sea`` or a profile).
    ranging : RangingParams, optional
        Defaults to ``RangingParams()``.
    control_rate_hz : float
        Rate of the recorded trajectory.
    collisions : bool
        Check the hull against the true terrain (a contact ends the survey there).
    truth_field : ClearanceField, optional
        The true terrain's field, to reuse.
    thin_voxel_m : float, optional
        Thin the returns as they are logged, one centroid per voxel of this side
        (:class:`~replan.reconstruct.OnlineThin`; a field site's survey, whose every return
        would not fit in memory); None: log every return.
    navigation : NavigationParams, optional
        What the vehicle does with its data: its depth filter along the survey and, with
        ``register_survey``, the track-to-track registration of the returns before they are
        meshed (:func:`~replan.navigation.register_survey`), which moves the points, the
        images' logged poses and the estimate by the same correction. None: neither.

    Returns
    -------
    SurveyLog

    Raises
    ------
    ValueError
        On a way point outside the vehicle's limits (which one and which limit) or a parameter
        out of range.
    """
    prof = error_profile(profile)
    ranging = RangingParams() if ranging is None else ranging
    if not isinstance(ranging, RangingParams):
        raise ValueError(f"ranging must be a RangingParams; got {type(ranging).__name__}")
    if not vehicle.lasers:
        raise ValueError(f"vehicle {vehicle.name!r} has no lasers to survey with")
    wp = check_waypoints(terrain, vehicle, waypoints)
    if not (np.isfinite(control_rate_hz) and control_rate_hz > 0):
        raise ValueError(f"control_rate_hz={control_rate_hz} must be positive")
    rng_fly, rng_range, rng_outlier = np.random.default_rng(seed).spawn(3)

    # a way point is an imaging stop where the vehicle turns: path ends and changes of direction
    stop = np.ones(len(wp), bool)
    if len(wp) > 2:
        d = np.diff(wp[:, :2], axis=0)
        head = np.arctan2(d[:, 1], d[:, 0])
        straight = np.abs(wrap_angle(head[1:] - head[:-1])) < _SAME_HEADING_RAD
        same_yaw = np.abs(wrap_angle(wp[1:-1, 3] - head[:-1])) < _SAME_HEADING_RAD
        stop[1:-1] = ~(straight & same_yaw)

    rngs = tuple(rng_fly.spawn(4))
    nav = NavState.start(prof, rngs[2], 0.0, wp[0])
    field_ = (truth_field or ClearanceField(terrain.mesh)) if collisions else None
    flown = _fly(
        vehicle,
        wp,
        stop,
        True,
        prof,
        nav,
        rngs,
        0.0,
        control_rate_hz,
        field_,
        vehicle.terrain_sample_s,
        None if prof.navigates_perfectly else AltitudeHold.over(terrain, wp),
        navigation=navigation,
    )
    flight, sample_t = flown.flight, flown.sample_s
    at = np.searchsorted(flown.grid_s, sample_t)
    poses, logged = flown.true[at], flown.estimate[at]
    tracks_of_leg = leg_tracks(wp)
    leg = flight.motion.steps_at(sample_t) - 1
    sample_track = tracks_of_leg[np.minimum(leg, len(tracks_of_leg) - 1)]

    n_s, n_l, n_r = len(sample_t), len(vehicle.lasers), int(ranging.rays_per_laser)
    per_sample = n_l * n_r
    n_rays = n_s * per_sample
    # the rays are cast a few samples at a time, so that a field site's tens of millions of
    # rays never sit in memory at once; each draw comes from the same place in its stream as
    # if all were drawn at once (the outlier ranges follow the outlier flags in one stream)
    rng_flags = rng_outlier
    rng_spread = np.random.Generator(copy.deepcopy(rng_outlier.bit_generator))
    rng_spread.bit_generator.advance(n_rays)
    parts: list[tuple[np.ndarray, ...]] = []
    thinner = None if thin_voxel_m is None else OnlineThin(thin_voxel_m)
    step = max(1, SURVEY_RAY_CHUNK // per_sample)
    for lo in range(0, n_s, step):
        samples = np.arange(lo, min(lo + step, n_s))
        origins, dirs = laser_rays(vehicle, poses[samples], n_r)
        _, dist = terrain.mesh.first_hit(origins, dirs, ranging.max_range_m)
        k = len(dist)
        rng_noise = rng_range.normal(0.0, prof.range_sigma_m, k)
        is_outlier = rng_flags.random(k) < prof.outlier_fraction
        outlier_range = np.sqrt(rng_spread.random(k))
        rng_m, hit = _measured_ranges(dist, rng_noise, is_outlier, outlier_range)
        points = origins[hit] + rng_m[hit, None] * dirs[hit]
        ray = lo * per_sample + np.flatnonzero(hit)  # each return's ray, in the whole survey
        ray_sample = ray // per_sample
        points = _log_points(points, ray_sample, poses, logged)
        if thinner is not None:
            thinner.add(points, ray, is_outlier[hit])
        else:
            parts.append((points, ray, is_outlier[hit]))
    if thinner is not None:
        points, count, flagged, ray = thinner.result()
        outlier = 2 * flagged > count
    else:
        points, ray, outlier = (
            np.concatenate([p[i] for p in parts]) if parts else empty
            for i, empty in enumerate((np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(0, bool)))
        )
    ray_sample, ray_laser = ray // per_sample, (ray % per_sample) // n_r
    rng_outlier.bit_generator.state = rng_spread.bit_generator.state
    del parts, thinner

    registration = None
    if navigation is not None and navigation.register_survey and len(points):
        travelled = _travelled_m(flown.estimate[:, :2])
        at_point = np.interp(sample_t[ray_sample], flown.grid_s, travelled)
        registration = register_survey(
            points,
            sample_t[ray_sample],
            at_point,
            prof,
            navigation,
            seed=seed,
            track=sample_track[ray_sample],
        )
        points = points + registration.offset_at(sample_t[ray_sample])
        flight = _registered(flight, registration)
    # relative to its own map the vehicle errs by what it drifted since it mapped the ground
    # beside it: about a track ago (the lawn-mower's neighbouring track). The registration's
    # own covariance is of the map's frame (the survey's start), not of the map near it
    track_m = float(np.max(np.hypot(*np.diff(wp[:, :2], axis=0).T), initial=0.0))
    flight = dataclasses.replace(flight, nav_filter=NavFilter.start().travelled(prof, track_m))
    return SurveyLog(
        points=points,
        point_track=sample_track[ray_sample].astype(np.int64),
        point_laser=ray_laser,
        point_time_s=sample_t[ray_sample],
        point_is_outlier=outlier,
        images=flight.images,
        trajectory=flight.trajectory,
        waypoints=wp,
        laser_names=tuple(las.name for las in vehicle.lasers),
        n_rays=int(n_rays),
        flight=flight,
        profile=prof.name,
        thin_voxel_m=0.0 if thin_voxel_m is None else float(thin_voxel_m),
        registration=registration,
    )


def _registered(flight: Flight, registration: SurveyRegistration) -> Flight:
    """The survey's flight as the registration corrects it: the images' logged poses, the
    estimate and the navigation's error at the end moved by the correction at their times."""
    shift = registration.offset_at(flight.estimate[:, 0])
    estimate = flight.estimate.copy()
    estimate[:, 1:4] += shift
    moved = registration.offset_at(np.array([image.time_s for image in flight.images]))
    images = [
        dataclasses.replace(image, pose=image.pose + np.r_[offset, 0.0])
        for image, offset in zip(flight.images, moved, strict=True)
    ]
    end = shift[-1]
    nav = flight.nav_end
    nav = dataclasses.replace(
        nav, error=(nav.error[0] + end[0], nav.error[1] + end[1], *nav.error[2:])
    )
    return dataclasses.replace(flight, estimate=estimate, images=images, nav_end=nav)


def _log_points(
    points: np.ndarray, sample: np.ndarray, true: np.ndarray, logged: np.ndarray
) -> np.ndarray:
    """Re-express points measured from the true poses ``true[sample]`` in the frame of the
    logged estimate ``logged[sample]`` (a rotation about z by the heading error, written out:
    no (n, 3, 3) matrices, its cosine and sine once per pose, not per point; the same numbers
    as :func:`~replan.geometry.yaw_rotation`'s, bit for bit)."""
    turn = logged[:, 3] - true[:, 3]
    c, s = np.cos(turn)[sample], np.sin(turn)[sample]
    rel = points - true[sample, :3]
    at = logged[sample]
    out = np.empty_like(rel)
    out[:, 0] = at[:, 0] + (c * rel[:, 0] - s * rel[:, 1])
    out[:, 1] = at[:, 1] + (s * rel[:, 0] + c * rel[:, 1])
    out[:, 2] = at[:, 2] + rel[:, 2]
    return out


#: Rays :func:`simulate_survey` casts at a time (whole terrain samples; about 200 MB of rays).
SURVEY_RAY_CHUNK = 1 << 22


def laser_rays(
    vehicle: Vehicle, poses: np.ndarray, rays_per_laser: int
) -> tuple[np.ndarray, np.ndarray]:
    """The rays of every sheet laser at every pose.

    Parameters
    ----------
    vehicle : Vehicle
    poses : (S, 4) float64
    rays_per_laser : int

    Returns
    -------
    origins, directions : (S * L * R, 3) float64
        Pose-major, then laser (``vehicle.lasers`` order), then ray across the fan; directions
        are unit.
    """
    p = as_poses(poses)
    n_s, n_lr = len(p), len(vehicle.lasers) * int(rays_per_laser)
    body = np.concatenate(
        [_fan_directions(las.depression_deg, las.fan_deg, rays_per_laser) for las in vehicle.lasers]
    )  # (L*R, 3)
    c, s = np.cos(p[:, 3])[:, None], np.sin(p[:, 3])[:, None]
    dirs = np.stack(
        [
            c * body[None, :, 0] - s * body[None, :, 1],
            s * body[None, :, 0] + c * body[None, :, 1],
            np.broadcast_to(body[None, :, 2], (n_s, n_lr)),
        ],
        axis=-1,
    ).reshape(-1, 3)
    return np.repeat(p[:, :3], n_lr, axis=0), dirs


def _fan_directions(depression_deg: float, fan_deg: float, n: int) -> np.ndarray:
    """(n, 3) unit body-frame directions across a sheet laser's fan."""
    d = np.deg2rad(depression_deg)
    phi = np.deg2rad(np.linspace(-fan_deg / 2.0, fan_deg / 2.0, n))
    central = np.array([np.cos(d), 0.0, np.sin(d)])
    across = np.array([0.0, 1.0, 0.0])
    return np.cos(phi)[:, None] * central + np.sin(phi)[:, None] * across
