"""A plan as a mission an autopilot reads: the QGroundControl WPL 110 waypoint file that
ArduPilot (ArduSub) and QGroundControl take, and a plain CSV of the way points.

Frames. The toolkit's frame is local and metric (``DESIGN.md``): x, y horizontal, z up with
z = 0 at the water surface, a yaw counter-clockwise from +x. :class:`LocalFrame` ties it to
the Earth: ``origin_lat_deg``, ``origin_lon_deg`` is where x = y = 0 lies, and
``heading_of_x_deg`` is the compass bearing (clockwise from true north) of +x; y is +x turned
90 deg counter-clockwise, so the default 90 (x east) makes y north (ENU). Latitude and
longitude come from a flat-earth (local tangent plane) conversion around the origin with the
WGS-84 radii of curvature there: north / M and east / (N cos lat0). It is exact at the origin;
the error grows as about d^2 tan(lat0) / R, 0.16 m for a site 1 km across at 45 deg, so
positions farther than :data:`MAX_FLAT_EARTH_M` from the origin are refused (move the origin
to the site). ArduPilot converts the lat/lon back to its local north-east frame with the same
kind of approximation, and a MAVLink ``MISSION_ITEM_INT`` carries them in 1e-7 deg (about
1 cm). Headings: compass = heading_of_x_deg - yaw (degrees), wrapped to [0, 360).

Depth. Altitudes are in MAV_FRAME_GLOBAL_RELATIVE_ALT (frame 3), relative to home, which
ArduSub sets where it is armed: at the surface. A way point's altitude is therefore
``z - surface_z_m`` (``surface_z_m`` = 0 in the toolkit's frame), negative below the surface:
ArduSub takes depth as negative altitude. A way point above the surface is an error.

The items (WPL 110: a ``QGC WPL 110`` line, then one tab-separated line per item: seq,
current, frame, command, param1..param4, x = latitude, y = longitude, z = altitude,
autocontinue):

0. home: MAV_CMD_NAV_WAYPOINT (16) at the origin, frame 0 (MAV_FRAME_GLOBAL), altitude 0,
   current = 1 (ArduPilot replaces item 0 with its own home on upload).
1. the plan's start, then every commanded pose of the flight in order
   (:func:`replan.clearance.leg_sequence`: each leg's inner vertices, then its way point):
   MAV_CMD_NAV_WAYPOINT with param1 = hold time (s), param2 = acceptance radius (m), param3
   = 0 (pass through), param4 = the heading (deg clockwise from north) held on arrival.
   Where the heading changes at a pose (the motion model of :mod:`replan.motion` translates
   holding its heading and pivots on the spot), with ``yaw_commands`` the pose is written as
   three items: the arrival (hold 0, param4 the heading flown in on), MAV_CMD_CONDITION_YAW
   (115: param1 the new heading, param2 the vehicle's turning rate in deg/s, param3 0 the
   shorter way, param4 0 absolute), and the same position again whose hold covers the pivot
   (|turn| / rate) and, at a way point, ``hold_s`` more for the images. ArduPilot runs a
   condition command once the navigation command before it completes, alongside the next
   one, so the vehicle pivots while it holds at the second item. Set ArduSub's
   ``WP_YAW_BEHAVIOR`` to 0 (never change yaw) so that only these commands turn it: versions
   differ in whether they honour NAV_WAYPOINT's param4, and a vehicle that faces its next way
   point sweeps its hull where the plan did not check the clearance. At the start the heading
   the vehicle arrives with is unknown, so its pivot is held for a half turn.

Cameras are not triggered by the file (Tri-TON's cameras shoot on their own cycle); a
vehicle that needs it can add its camera commands after each way point's hold.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from replan.atomic import write_text
from replan.clearance import leg_sequence
from replan.geometry import wrap_angle
from replan.planning import Plan

__all__ = [
    "MAV_FRAME_GLOBAL",
    "MAV_FRAME_MISSION",
    "MAV_FRAME_GLOBAL_RELATIVE_ALT",
    "MAV_CMD_NAV_WAYPOINT",
    "MAV_CMD_CONDITION_YAW",
    "MAX_FLAT_EARTH_M",
    "LocalFrame",
    "MissionItem",
    "mission_items",
    "write_qgc_wpl",
    "read_qgc_wpl",
    "nav_positions",
    "write_waypoints_csv",
]

MAV_FRAME_GLOBAL = 0
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_CONDITION_YAW = 115
#: Farthest a position may be from the origin for the flat-earth conversion, metres.
MAX_FLAT_EARTH_M = 10_000.0
#: The flat-earth conversion's latitude limit, degrees (the longitude scale vanishes at a pole).
MAX_LATITUDE_DEG = 85.0
_WGS84_A_M = 6_378_137.0
_WGS84_E2 = (1 / 298.257223563) * (2 - 1 / 298.257223563)
_HEADER = "QGC WPL 110"


@dataclass(frozen=True)
class LocalFrame:
    """Where the toolkit's local frame lies on the Earth (see the module's docstring).

    Parameters
    ----------
    origin_lat_deg, origin_lon_deg : float
        Latitude in [-90, 90] (at most :data:`MAX_LATITUDE_DEG` from the equator: the flat
        earth breaks down at the poles) and longitude in [-180, 180] of x = y = 0.
    heading_of_x_deg : float
        Compass bearing of +x, degrees clockwise from true north (90: x east, y north).
    surface_z_m : float
        z of the water surface (0 in the toolkit's frame).
    """

    origin_lat_deg: float
    origin_lon_deg: float
    heading_of_x_deg: float = 90.0
    surface_z_m: float = 0.0

    def __post_init__(self) -> None:
        for label in ("origin_lat_deg", "origin_lon_deg", "heading_of_x_deg", "surface_z_m"):
            value = getattr(self, label)
            if isinstance(value, bool) or not isinstance(value, int | float | np.number):
                raise ValueError(f"local frame: {label}={value!r} must be a number")
            if not np.isfinite(value):
                raise ValueError(f"local frame: {label}={value!r} must be finite")
            object.__setattr__(self, label, float(value))
        if not -90.0 <= self.origin_lat_deg <= 90.0:
            raise ValueError(
                f"local frame: origin latitude {self.origin_lat_deg} is outside [-90, 90] deg"
            )
        if not -180.0 <= self.origin_lon_deg <= 180.0:
            raise ValueError(
                f"local frame: origin longitude {self.origin_lon_deg} is outside [-180, 180] deg"
            )
        if abs(self.origin_lat_deg) > MAX_LATITUDE_DEG:
            raise ValueError(
                f"local frame: origin latitude {self.origin_lat_deg} is within "
                f"{90 - MAX_LATITUDE_DEG:g} deg of a pole, where the flat-earth conversion used "
                "here does not hold"
            )

    def _radii_m(self) -> tuple[float, float]:
        """(meridional M, prime-vertical N) radii of curvature at the origin, metres."""
        s2 = np.sin(np.deg2rad(self.origin_lat_deg)) ** 2
        w = 1.0 - _WGS84_E2 * s2
        return _WGS84_A_M * (1.0 - _WGS84_E2) / w**1.5, _WGS84_A_M / np.sqrt(w)

    def _axes(self) -> tuple[np.ndarray, np.ndarray]:
        """(east, north) components of the unit +x and +y."""
        b = np.deg2rad(self.heading_of_x_deg)
        return np.array([np.sin(b), np.cos(b)]), np.array([-np.cos(b), np.sin(b)])

    def to_lat_lon(self, x_m: np.ndarray, y_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Latitude and longitude, degrees, of local positions (arrays of one shape).

        Raises
        ------
        ValueError
            If a position is not finite or farther than :data:`MAX_FLAT_EARTH_M` from the
            origin.
        """
        x, y = np.asarray(x_m, np.float64), np.asarray(y_m, np.float64)
        if not (np.isfinite(x).all() and np.isfinite(y).all()):
            raise ValueError("local frame: positions must be finite")
        far = np.hypot(x, y) > MAX_FLAT_EARTH_M
        if far.any():
            i = int(np.flatnonzero(far.ravel())[0])
            raise ValueError(
                f"local frame: position {i} ({x.ravel()[i]:.1f}, {y.ravel()[i]:.1f}) m is more "
                f"than {MAX_FLAT_EARTH_M:g} m from the origin, beyond where the flat-earth "
                "conversion holds; put the origin at the site"
            )
        ex, ey = self._axes()
        east, north = x * ex[0] + y * ey[0], x * ex[1] + y * ey[1]
        m, n = self._radii_m()
        lat = self.origin_lat_deg + np.rad2deg(north / m)
        lon = self.origin_lon_deg + np.rad2deg(east / (n * np.cos(np.deg2rad(self.origin_lat_deg))))
        lon = (lon + 180.0) % 360.0 - 180.0
        return lat, lon

    def to_xy(self, lat_deg: np.ndarray, lon_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Local x, y, metres, of latitudes and longitudes (the inverse of :meth:`to_lat_lon`)."""
        lat, lon = np.asarray(lat_deg, np.float64), np.asarray(lon_deg, np.float64)
        m, n = self._radii_m()
        dlon = (lon - self.origin_lon_deg + 180.0) % 360.0 - 180.0
        north = np.deg2rad(lat - self.origin_lat_deg) * m
        east = np.deg2rad(dlon) * n * np.cos(np.deg2rad(self.origin_lat_deg))
        ex, ey = self._axes()  # orthonormal: project back onto them
        return east * ex[0] + north * ex[1], east * ey[0] + north * ey[1]

    def heading_deg(self, yaw_rad: np.ndarray | float) -> np.ndarray:
        """Compass heading, degrees clockwise from north in [0, 360), of toolkit yaws."""
        return np.mod(self.heading_of_x_deg - np.rad2deg(np.asarray(yaw_rad, np.float64)), 360.0)

    def yaw_rad(self, heading_deg: np.ndarray | float) -> np.ndarray:
        """Toolkit yaw, radians in (-pi, pi], of compass headings (the inverse)."""
        return wrap_angle(np.deg2rad(self.heading_of_x_deg - np.asarray(heading_deg, np.float64)))

    def altitude_m(self, z_m: np.ndarray) -> np.ndarray:
        """Altitude relative to the surface (negative depth) of local z."""
        return np.asarray(z_m, np.float64) - self.surface_z_m


@dataclass(frozen=True)
class MissionItem:
    """One line of a WPL file (a MAVLink ``MISSION_ITEM``)."""

    seq: int
    current: int
    frame: int
    command: int
    params: tuple[float, float, float, float]
    x: float
    y: float
    z: float
    autocontinue: int = 1

    def line(self) -> str:
        """The item as a WPL line (tab separated; positions to 1e-10 deg, ~0.01 mm)."""
        fields = [str(self.seq), str(self.current), str(self.frame), str(self.command)]
        fields += [f"{p:.6f}" for p in self.params]
        fields += [f"{self.x:.10f}", f"{self.y:.10f}", f"{self.z:.4f}", str(self.autocontinue)]
        return "\t".join(fields)


def _check_positive(label: str, value: float, zero: bool = False) -> float:
    if not (np.isfinite(value) and (value >= 0 if zero else value > 0)):
        raise ValueError(f"{label}={value!r} must be finite and {'>= 0' if zero else '> 0'}")
    return float(value)


def mission_items(
    plan: Plan,
    frame: LocalFrame,
    *,
    hold_s: float = 2.0,
    yaw_rate_dps: float = 5.0,
    acceptance_radius_m: float = 0.1,
    yaw_commands: bool = True,
) -> list[MissionItem]:
    """The mission items of a plan (see the module's docstring for what each is).

    Parameters
    ----------
    plan : Plan
    frame : LocalFrame
    hold_s : float
        Seconds to hold at each way point after its pivot, for the images (>= 0).
    yaw_rate_dps : float
        The vehicle's turning rate (``Vehicle.yaw_rate_dps``): CONDITION_YAW's rate and the
        pivot's hold time.
    acceptance_radius_m : float
        NAV_WAYPOINT's param2 (ArduPilot uses its ``WPNAV_RADIUS`` instead).
    yaw_commands : bool
        Write a CONDITION_YAW and a second hold at each pose where the heading changes;
        otherwise one item per pose whose param4 carries the heading and whose hold covers the
        pivot.

    Raises
    ------
    ValueError
        If a pose lies above the surface, too far from the origin, or a parameter is out of
        range.
    """
    hold = _check_positive("hold_s", hold_s, zero=True)
    rate = _check_positive("yaw_rate_dps", yaw_rate_dps)
    radius = _check_positive("acceptance_radius_m", acceptance_radius_m, zero=True)
    if plan.is_empty:
        poses, imaging = plan.start[None, :].copy(), np.zeros(1, bool)
    else:
        poses, leg_of_move = leg_sequence(plan.start, plan.legs, plan.poses[:, 3])
        # a move ends at a way point where the next move belongs to the next leg (or at the end)
        imaging = np.r_[False, np.r_[leg_of_move[1:] != leg_of_move[:-1], True]]
    alt = frame.altitude_m(poses[:, 2])
    above = alt > 0
    if above.any():
        i = int(np.flatnonzero(above)[0])
        raise ValueError(
            f"plan of {plan.planner!r}: commanded pose {i} (z = {poses[i, 2]:.3f} m) lies "
            f"{alt[i]:.3f} m above the water surface (surface_z_m = {frame.surface_z_m}); a "
            "mission's altitudes are negative depths"
        )
    lat, lon = frame.to_lat_lon(poses[:, 0], poses[:, 1])
    heading = frame.heading_deg(poses[:, 3])
    home = MissionItem(
        seq=0,
        current=1,
        frame=MAV_FRAME_GLOBAL,
        command=MAV_CMD_NAV_WAYPOINT,
        params=(0.0, 0.0, 0.0, 0.0),
        x=frame.origin_lat_deg,
        y=frame.origin_lon_deg,
        z=0.0,
    )
    items = [home]

    def nav(i: int, hold_here: float, heading_here: float) -> None:
        item = MissionItem(
            seq=len(items),
            current=0,
            frame=MAV_FRAME_GLOBAL_RELATIVE_ALT,
            command=MAV_CMD_NAV_WAYPOINT,
            params=(hold_here, radius, 0.0, float(heading_here)),
            x=float(lat[i]),
            y=float(lon[i]),
            z=float(alt[i]),
        )
        items.append(item)

    for i in range(poses.shape[0]):
        turn_deg = 180.0 if i == 0 else abs(np.rad2deg(wrap_angle(poses[i, 3] - poses[i - 1, 3])))
        pivot_s = turn_deg / rate
        hold_here = hold if imaging[i] else 0.0
        arriving = heading[i] if i == 0 else heading[i - 1]
        if yaw_commands and turn_deg > 1e-9:
            nav(i, 0.0, arriving)
            turn = MissionItem(
                seq=len(items),
                current=0,
                frame=MAV_FRAME_MISSION,
                command=MAV_CMD_CONDITION_YAW,
                params=(float(heading[i]), rate, 0.0, 0.0),
                x=0.0,
                y=0.0,
                z=0.0,
            )
            items.append(turn)
            nav(i, pivot_s + hold_here, heading[i])
        else:
            nav(i, (pivot_s if turn_deg > 1e-9 else 0.0) + hold_here, heading[i])
    return items


def write_qgc_wpl(
    path: str | Path,
    plan: Plan,
    origin_lat_lon: tuple[float, float],
    *,
    heading_of_x_deg: float = 90.0,
    surface_z_m: float = 0.0,
    hold_s: float = 2.0,
    yaw_rate_dps: float = 5.0,
    acceptance_radius_m: float = 0.1,
    yaw_commands: bool = True,
) -> Path:
    """Write a plan as a QGroundControl WPL 110 mission file (see the module's docstring).

    Parameters
    ----------
    path : str or Path
        Conventionally ``*.waypoints``.
    plan : Plan
    origin_lat_lon : (float, float)
        Latitude and longitude, degrees, of the local frame's origin.
    heading_of_x_deg, surface_z_m
        See :class:`LocalFrame`.
    hold_s, yaw_rate_dps, acceptance_radius_m, yaw_commands
        See :func:`mission_items`.

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        For an origin outside [-90, 90] x [-180, 180] deg (or too near a pole), a pose above
        the surface or too far from the origin, or a parameter out of range.
    """
    frame = _frame(origin_lat_lon, heading_of_x_deg, surface_z_m)
    items = mission_items(
        plan,
        frame,
        hold_s=hold_s,
        yaw_rate_dps=yaw_rate_dps,
        acceptance_radius_m=acceptance_radius_m,
        yaw_commands=yaw_commands,
    )
    return write_text(path, "\n".join([_HEADER, *(item.line() for item in items)]) + "\n")


def _frame(origin_lat_lon, heading_of_x_deg: float, surface_z_m: float) -> LocalFrame:
    origin = tuple(origin_lat_lon)
    if len(origin) != 2:
        raise ValueError(f"origin_lat_lon must be (latitude, longitude); got {origin_lat_lon!r}")
    return LocalFrame(origin[0], origin[1], heading_of_x_deg, surface_z_m)


def read_qgc_wpl(path: str | Path) -> list[MissionItem]:
    """The items of a WPL 110 file.

    Raises
    ------
    FileNotFoundError
        If there is no file at ``path``.
    ValueError
        Naming the line: a first line other than ``QGC WPL 110``, a line without 12
        tab-separated fields, a field that is not a (finite) number, or items out of sequence.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no mission file at {path}")
    lines = path.read_text(encoding="utf-8").splitlines()
    if not lines or lines[0].strip() != _HEADER:
        first = lines[0].strip() if lines else ""
        raise ValueError(f"{path}: line 1 is {first!r}; a WPL file starts with {_HEADER!r}")
    items = []
    for number, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        fields = line.strip().split("\t")
        if len(fields) != 12:
            raise ValueError(
                f"{path}: line {number} has {len(fields)} tab-separated fields; expected 12 "
                "(seq, current, frame, command, param1-4, x, y, z, autocontinue)"
            )
        try:
            ints = [int(fields[k]) for k in (0, 1, 2, 3, 11)]
            floats = [float(f) for f in fields[4:11]]
        except ValueError as exc:
            raise ValueError(f"{path}: line {number}: {exc}") from None
        if not np.isfinite(floats).all():
            raise ValueError(f"{path}: line {number}: a parameter or position is not finite")
        if ints[0] != len(items):
            raise ValueError(f"{path}: line {number} has seq {ints[0]}; expected {len(items)}")
        items.append(
            MissionItem(ints[0], ints[1], ints[2], ints[3], tuple(floats[:4]), *floats[4:], ints[4])
        )
    return items


def nav_positions(items: list[MissionItem], frame: LocalFrame) -> np.ndarray:
    """(n, 4) float64 local x, y, z, yaw of the NAV_WAYPOINT items in frame 3 (home left out),
    in order: the inverse of :func:`mission_items`' conversion (yaw from param4)."""
    nav = [
        it
        for it in items
        if it.command == MAV_CMD_NAV_WAYPOINT and it.frame == MAV_FRAME_GLOBAL_RELATIVE_ALT
    ]
    if not nav:
        return np.zeros((0, 4))
    lat = np.array([it.x for it in nav])
    lon = np.array([it.y for it in nav])
    x, y = frame.to_xy(lat, lon)
    z = np.array([it.z for it in nav]) + frame.surface_z_m
    yaw = frame.yaw_rad(np.array([it.params[3] for it in nav]))
    return np.column_stack([x, y, z, yaw])


def write_waypoints_csv(path: str | Path, plan: Plan, frame: LocalFrame | None = None) -> Path:
    """Write a plan's flight as a CSV, one row per commanded pose in flying order.

    Columns: ``kind`` (``start``, ``transit`` for a leg's inner vertex, ``waypoint``),
    ``waypoint`` (the way point's number from 1, or the one a transit vertex leads to; 0 for
    the start), ``x_m``, ``y_m``, ``z_m``, ``yaw_deg`` (toolkit frame: counter-clockwise from
    +x), ``camera`` and ``faces`` (the way point's camera and how many faces it is meant to
    cover; empty and 0 otherwise), and with a ``frame`` also ``lat_deg``, ``lon_deg``,
    ``depth_m`` (below the surface) and ``heading_deg`` (clockwise from north).
    """
    if plan.is_empty:
        poses, owner = plan.start[None, :].copy(), np.zeros(0, np.int64)
    else:
        poses, owner = leg_sequence(plan.start, plan.legs, plan.poses[:, 3])
    ends = np.r_[owner[1:] != owner[:-1], True] if owner.size else np.zeros(0, bool)
    columns = ["kind", "waypoint", "x_m", "y_m", "z_m", "yaw_deg", "camera", "faces"]
    if frame is not None:
        columns += ["lat_deg", "lon_deg", "depth_m", "heading_deg"]
        lat, lon = frame.to_lat_lon(poses[:, 0], poses[:, 1])
        depth = -frame.altitude_m(poses[:, 2])
        heading = frame.heading_deg(poses[:, 3])
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(columns)
    for i, pose in enumerate(poses):
        if i == 0:
            kind, number, camera, faces = "start", 0, "", 0
        else:
            leg = int(owner[i - 1])
            w = plan.waypoints[leg]
            at_waypoint = bool(ends[i - 1])
            kind = "waypoint" if at_waypoint else "transit"
            number = leg + 1
            camera, faces = (w.camera, int(w.faces.size)) if at_waypoint else ("", 0)
        row = [kind, str(number), *(repr(float(v)) for v in pose[:3])]
        row += [repr(float(np.rad2deg(pose[3]))), camera, str(faces)]
        if frame is not None:
            row += [f"{lat[i]:.10f}", f"{lon[i]:.10f}", f"{depth[i]:.4f}", f"{heading[i]:.4f}"]
        writer.writerow(row)
    return write_text(path, out.getvalue())
