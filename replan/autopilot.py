"""A plan as a mission an autopilot reads: the QGroundControl WPL 110 waypoint file that
ArduPilot (ArduSub) and QGroundControl take, the same mission as QGroundControl's Plan file
(``.plan``, JSON: :func:`write_qgc_plan`), a COLA2 mission (the XML of IQUA Robotics' Girona 500
and Sparus II: :func:`write_cola2_mission`), and a plain CSV of the way points.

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

The Plan file carries these items unchanged (home as its ``plannedHomePosition``), so its frames,
altitudes and headings are the WPL file's. A COLA2 mission has no mission items: positions are
latitude and longitude in degrees and a depth in metres below the surface (positive down), each
commanded pose a ``goto`` (which faces its goal: it carries no heading) and each way point also
a ``park`` holding the way point's heading, in radians clockwise from north
(:func:`write_cola2_mission`).
"""

from __future__ import annotations

import csv
import io
import json
import xml.etree.ElementTree as ET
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
    "write_qgc_plan",
    "read_qgc_plan",
    "COLA2_HEAVE_MODES",
    "Cola2Step",
    "cola2_steps",
    "write_cola2_mission",
    "read_cola2_mission",
    "cola2_positions",
    "MISSION_FORMATS",
    "mission_formats",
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


#: The largest value of each mission option a vehicle can use: past it, a typo or a unit
#: error (``--hold 1e308`` was written into the mission file).
MISSION_LIMITS = {
    "hold_s": 3600.0,
    "yaw_rate_dps": 360.0,
    "acceptance_radius_m": 10.0,
    "speed_mps": 10.0,
}


def _check_positive(label: str, value: float, zero: bool = False) -> float:
    if not (np.isfinite(value) and (value >= 0 if zero else value > 0)):
        raise ValueError(f"{label}={value!r} must be finite and {'>= 0' if zero else '> 0'}")
    limit = MISSION_LIMITS[label]
    if value > limit:
        raise ValueError(f"{label}={value!r} is more than {limit:g}, more than a vehicle uses")
    return float(value)


def _commanded(plan: Plan, frame: LocalFrame) -> tuple[np.ndarray, ...]:
    """The commanded poses of a plan's flight and where they lie on the Earth.

    Returns
    -------
    poses : (m, 4) float64
        :func:`replan.clearance.leg_sequence`'s poses (the start alone for an empty plan).
    imaging : (m,) bool
        The pose is a way point (where the images are taken).
    altitude, lat, lon, heading : (m,) float64
        Altitude relative to the surface (m), latitude and longitude (deg), compass heading
        (deg clockwise from north).

    Raises
    ------
    ValueError
        If a pose lies above the surface or too far from the origin.
    """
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
    return poses, imaging, alt, lat, lon, heading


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
    poses, imaging, alt, lat, lon, heading = _commanded(plan, frame)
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


# -- QGroundControl's Plan file (JSON) -----------------------------------------------------------
#: QGroundControl's ``.plan``: the file's version and its mission object's.
QGC_PLAN_VERSION = 1
QGC_MISSION_VERSION = 2
#: The mission object's firmware (MAV_AUTOPILOT_ARDUPILOTMEGA) and vehicle (MAV_TYPE_SUBMARINE).
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_TYPE_SUBMARINE = 12
#: QGroundControl's ``AltitudeMode`` of an item in MAV_FRAME_GLOBAL_RELATIVE_ALT
#: (``QGroundControlQmlGlobal::AltitudeModeRelative``).
QGC_ALTITUDE_MODE_RELATIVE = 1


def _plan_item(item: MissionItem) -> dict:
    """One mission item as QGroundControl's ``MissionItem::save`` and ``SimpleMissionItem::save``
    write it (the altitude fields only for an item with a position)."""
    out = {
        "autoContinue": bool(item.autocontinue),
        "command": int(item.command),
        "doJumpId": int(item.seq),
        "frame": int(item.frame),
        "params": [float(p) for p in item.params] + [float(item.x), float(item.y), float(item.z)],
        "type": "SimpleItem",
    }
    if item.command == MAV_CMD_NAV_WAYPOINT:
        out |= {
            "AMSLAltAboveTerrain": None,  # QGroundControl's NaN: not computed from terrain
            "Altitude": float(item.z),
            "AltitudeMode": QGC_ALTITUDE_MODE_RELATIVE,
        }
    return out


def write_qgc_plan(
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
    speed_mps: float = 0.10,
) -> Path:
    """Write a plan as a QGroundControl Plan file (``.plan``, JSON) for ArduSub.

    The mission is :func:`mission_items`' (the WPL file's, item for item): home, item 0 of the
    WPL file, is the mission's ``plannedHomePosition`` ``[lat, lon, 0]`` instead of an item, and
    items 1.. are ``SimpleItem`` objects in the same order, ``doJumpId`` their sequence number,
    ``params`` the seven values param1-4, latitude, longitude, altitude; a NAV_WAYPOINT also
    carries ``AltitudeMode`` 1 (relative to home), ``Altitude`` (= param 7, negative below the
    surface) and ``AMSLAltAboveTerrain`` null, as QGroundControl writes them. The mission object
    has ``version`` 2, ``firmwareType`` 3 (ArduPilot), ``vehicleType`` 12 (submarine),
    ``cruiseSpeed`` and ``hoverSpeed`` (``speed_mps``, used by QGroundControl for its time
    estimates only) and ``globalPlanAltitudeMode`` 1; ``geoFence`` and ``rallyPoints`` are empty
    (version 2), as QGroundControl saves a plan without them. Keys are sorted, as Qt's JSON
    writer does.

    Sources: QGroundControl's Plan file format
    (https://docs.qgroundcontrol.com/v4.4.3/en/qgc-dev-guide/file_formats/plan.html) and its
    source, mavlink/qgroundcontrol ``src/MissionManager/MissionItem.cc`` (``MissionItem::save``:
    type, frame, command, autoContinue, doJumpId, the 7 params),
    ``src/MissionManager/SimpleMissionItem.cc`` (``save``: AltitudeMode, Altitude,
    AMSLAltAboveTerrain for an item that specifies an altitude),
    ``src/MissionManager/MissionController.cc`` (``save``: version 2, plannedHomePosition,
    firmwareType, vehicleType, cruiseSpeed, hoverSpeed, globalPlanAltitudeMode) and
    ``src/MissionManager/PlanMasterController.cc`` (the loader requires the mission, geoFence
    and rallyPoints objects).

    Parameters
    ----------
    path : str or Path
        Conventionally ``*.plan``.
    plan : Plan
    origin_lat_lon : (float, float)
        Latitude and longitude, degrees, of the local frame's origin.
    heading_of_x_deg, surface_z_m
        See :class:`LocalFrame`.
    hold_s, yaw_rate_dps, acceptance_radius_m, yaw_commands
        See :func:`mission_items`.
    speed_mps : float
        The vehicle's speed (``Vehicle.speed_mps``; default Tri-TON's 0.1 m/s).

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        As :func:`write_qgc_wpl`, or for a speed that is not finite and > 0.
    """
    speed = _check_positive("speed_mps", speed_mps)
    frame = _frame(origin_lat_lon, heading_of_x_deg, surface_z_m)
    items = mission_items(
        plan,
        frame,
        hold_s=hold_s,
        yaw_rate_dps=yaw_rate_dps,
        acceptance_radius_m=acceptance_radius_m,
        yaw_commands=yaw_commands,
    )
    home = items[0]
    document = {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": speed,
            "firmwareType": MAV_AUTOPILOT_ARDUPILOTMEGA,
            "globalPlanAltitudeMode": QGC_ALTITUDE_MODE_RELATIVE,
            "hoverSpeed": speed,
            "items": [_plan_item(item) for item in items[1:]],
            "plannedHomePosition": [home.x, home.y, home.z],
            "vehicleType": MAV_TYPE_SUBMARINE,
            "version": QGC_MISSION_VERSION,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": QGC_PLAN_VERSION,
    }
    text = json.dumps(document, indent=4, sort_keys=True, allow_nan=False)
    return write_text(path, text + "\n")


def _finite_number(where: str, label: str, value, *, null: bool = False) -> float:
    """A JSON number (not a bool), or None (NaN) where ``null`` allows it."""
    if value is None and null:
        return float("nan")
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{where}: {label} is {value!r}; expected a number")
    if not np.isfinite(value):
        raise ValueError(f"{where}: {label} is {value!r}; expected a finite number")
    return float(value)


def _field(where: str, obj: dict, key: str, kind: type | tuple[type, ...]):
    if key not in obj:
        raise ValueError(f"{where}: no {key!r} field")
    value = obj[key]
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        names = kind.__name__ if isinstance(kind, type) else " or ".join(k.__name__ for k in kind)
        raise ValueError(f"{where}: {key!r} is {value!r}; expected a {names}")
    return value


def read_qgc_plan(path: str | Path) -> list[MissionItem]:
    """The mission of a QGroundControl Plan file, as the items of a WPL file: item 0 is home
    (at ``plannedHomePosition``, frame 0, current), then the mission's items in order, numbered
    from 1, so that :func:`nav_positions` reads it as it reads :func:`read_qgc_wpl`'s.

    An item's altitude is its ``Altitude`` where it has one (what QGroundControl uploads), which
    must agree with its param 7; null params 1-4 are NaN (QGroundControl's "unchanged").

    Raises
    ------
    FileNotFoundError
        If there is no file at ``path``.
    ValueError
        Naming the field: not JSON, a ``fileType`` other than ``Plan``, a ``version`` other than
        1 (mission: 2), no ``mission``, ``geoFence`` or ``rallyPoints`` object, a
        ``plannedHomePosition`` that is not [lat, lon, alt], or an item that is not a
        ``SimpleItem`` with an integer ``command`` and ``frame``, a boolean ``autoContinue`` and
        7 ``params`` (a position that is not finite), or whose ``Altitude`` disagrees with its
        param 7 or whose ``AltitudeMode`` is not its frame's.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no plan file at {path}")
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not JSON ({exc})") from None
    if not isinstance(document, dict):
        raise ValueError(f"{path}: the file holds a {type(document).__name__}, not a JSON object")
    where = str(path)
    if document.get("fileType") != "Plan":
        raise ValueError(f"{where}: fileType is {document.get('fileType')!r}; expected 'Plan'")
    version = _field(where, document, "version", int)
    if version != QGC_PLAN_VERSION:
        raise ValueError(f"{where}: version is {version}; expected {QGC_PLAN_VERSION}")
    for key in ("geoFence", "rallyPoints"):
        _field(where, document, key, dict)
    mission = _field(where, document, "mission", dict)
    where = f"{path}: mission"
    version = _field(where, mission, "version", int)
    if version != QGC_MISSION_VERSION:
        raise ValueError(f"{where}: version is {version}; expected {QGC_MISSION_VERSION}")
    _field(where, mission, "firmwareType", int)
    home = _field(where, mission, "plannedHomePosition", list)
    if len(home) != 3:
        raise ValueError(
            f"{where}: plannedHomePosition has {len(home)} values; expected [lat, lon, alt]"
        )
    lat0, lon0, alt0 = (
        _finite_number(where, f"plannedHomePosition[{k}]", v) for k, v in enumerate(home)
    )
    items = [
        MissionItem(0, 1, MAV_FRAME_GLOBAL, MAV_CMD_NAV_WAYPOINT, (0.0,) * 4, lat0, lon0, alt0)
    ]
    raw = _field(where, mission, "items", list)
    for k, entry in enumerate(raw):
        at = f"{where}: items[{k}]"
        if not isinstance(entry, dict):
            raise ValueError(f"{at} is {entry!r}; expected an object")
        kind = entry.get("type")
        if kind != "SimpleItem":
            raise ValueError(f"{at}: type is {kind!r}; only 'SimpleItem' is read")
        command = _field(at, entry, "command", int)
        frame = _field(at, entry, "frame", int)
        auto = _field(at, entry, "autoContinue", bool)
        params = _field(at, entry, "params", list)
        if len(params) != 7:
            raise ValueError(f"{at}: params has {len(params)} values; expected 7")
        values = [_finite_number(at, f"params[{j}]", v, null=True) for j, v in enumerate(params)]
        if command == MAV_CMD_NAV_WAYPOINT and not np.isfinite(values[4:]).all():
            raise ValueError(f"{at}: a way point's latitude, longitude and altitude must be set")
        if "Altitude" in entry or "AltitudeMode" in entry:
            mode = _field(at, entry, "AltitudeMode", int)
            altitude = _finite_number(at, "Altitude", entry.get("Altitude"))
            if mode == QGC_ALTITUDE_MODE_RELATIVE and frame != MAV_FRAME_GLOBAL_RELATIVE_ALT:
                raise ValueError(
                    f"{at}: AltitudeMode 1 (relative) with frame {frame}; expected frame "
                    f"{MAV_FRAME_GLOBAL_RELATIVE_ALT}"
                )
            if altitude != values[6]:
                raise ValueError(
                    f"{at}: Altitude {altitude!r} differs from params[6] {values[6]!r} "
                    "(QGroundControl uploads Altitude)"
                )
        item = MissionItem(len(items), 0, frame, command, tuple(values[:4]), *values[4:], int(auto))
        items.append(item)
    return items


# -- COLA2 (IQUA Robotics: Girona 500, Sparus II) --------------------------------------------------
#: The mission file version COLA2's reader accepts (``<version>2.0</version>``).
COLA2_MISSION_VERSION = "2.0"
#: COLA2's heave modes (``heave_mode``): depth, altitude over the seabed, altitude if measured.
COLA2_HEAVE_MODES = {"depth": 0, "altitude": 1, "both": 2}
_COLA2_TAGS = {
    "goto": (
        "final_latitude final_longitude final_depth final_altitude heave_mode surge_velocity "
        "tolerance_xy no_altitude_goes_up"
    ).split(),
    "section": (
        "initial_latitude initial_longitude initial_depth final_latitude final_longitude "
        "final_depth final_altitude heave_mode surge_velocity tolerance_xy no_altitude_goes_up"
    ).split(),
    "park": (
        "final_latitude final_longitude final_depth final_altitude final_yaw use_yaw heave_mode "
        "surge_velocity time no_altitude_goes_up"
    ).split(),
}


def _number_text(value: float) -> str:
    """A float as the shortest text that reads back to it exactly."""
    return repr(float(value))


@dataclass(frozen=True)
class Cola2Step:
    """One ``mission_step`` of a COLA2 mission: its maneuver (see :func:`write_cola2_mission`).

    Attributes
    ----------
    maneuver : str
        ``goto``, ``park`` or ``section``.
    latitude_deg, longitude_deg : float
        The maneuver's final position, decimal degrees (WGS-84).
    depth_m : float
        ``final_depth``: metres below the surface, positive down.
    altitude_m : float
        ``final_altitude``: metres above the seabed (followed in altitude mode).
    heave_mode : int
        0 depth, 1 altitude, 2 altitude where measured, else depth (:data:`COLA2_HEAVE_MODES`).
    surge_velocity_mps : float
        Forward speed, m/s.
    no_altitude_goes_up : bool
        Whether the vehicle rises when it loses the altitude.
    tolerance_xy_m : float or None
        Acceptance radius of a goto or section (None for a park).
    yaw_rad : float or None
        A park's ``final_yaw``: radians clockwise from north (None for a goto or section).
    use_yaw : bool
        Whether a park holds ``yaw_rad``.
    time_s : float or None
        A park's duration, seconds.
    initial : (float, float, float) or None
        A section's initial latitude, longitude, depth.
    """

    maneuver: str
    latitude_deg: float
    longitude_deg: float
    depth_m: float
    altitude_m: float
    heave_mode: int
    surge_velocity_mps: float
    no_altitude_goes_up: bool = True
    tolerance_xy_m: float | None = None
    yaw_rad: float | None = None
    use_yaw: bool = False
    time_s: float | None = None
    initial: tuple[float, float, float] | None = None

    def fields(self) -> dict[str, str]:
        """The maneuver's tags and their text, in the order COLA2's writer gives them."""
        text = {
            "final_latitude": _number_text(self.latitude_deg),
            "final_longitude": _number_text(self.longitude_deg),
            "final_depth": _number_text(self.depth_m),
            "final_altitude": _number_text(self.altitude_m),
            "heave_mode": str(self.heave_mode),
            "surge_velocity": _number_text(self.surge_velocity_mps),
            "no_altitude_goes_up": "true" if self.no_altitude_goes_up else "false",
        }
        if self.tolerance_xy_m is not None:
            text["tolerance_xy"] = _number_text(self.tolerance_xy_m)
        if self.yaw_rad is not None:
            text["final_yaw"] = _number_text(self.yaw_rad)
            text["use_yaw"] = "true" if self.use_yaw else "false"
        if self.time_s is not None:
            text["time"] = _number_text(self.time_s)
        if self.initial is not None:
            for name, value in zip(("latitude", "longitude", "depth"), self.initial, strict=True):
                text[f"initial_{name}"] = _number_text(value)
        return {tag: text[tag] for tag in _COLA2_TAGS[self.maneuver]}


def cola2_steps(
    plan: Plan,
    frame: LocalFrame,
    *,
    hold_s: float = 2.0,
    yaw_rate_dps: float = 5.0,
    acceptance_radius_m: float = 0.1,
    speed_mps: float = 0.10,
    heave_mode: str = "depth",
    altitudes_m: np.ndarray | float | None = None,
    no_altitude_goes_up: bool = True,
) -> list[Cola2Step]:
    """The COLA2 mission steps of a plan (see :func:`write_cola2_mission` for what each is).

    Parameters
    ----------
    plan : Plan
    frame : LocalFrame
    hold_s : float
        Seconds to hold at each way point after its pivot, for the images (>= 0).
    yaw_rate_dps : float
        The vehicle's turning rate: a park's time covers its pivot at this rate.
    acceptance_radius_m : float
        A goto's ``tolerance_xy`` (> 0: COLA2 never ends a goto whose tolerance is 0).
    speed_mps : float
        ``surge_velocity`` (``Vehicle.speed_mps``; default Tri-TON's 0.1 m/s).
    heave_mode : str
        ``depth`` (the default: ``final_depth`` is followed), ``altitude`` or ``both``
        (:data:`COLA2_HEAVE_MODES`).
    altitudes_m : float or (m,) array, optional
        ``final_altitude`` of each commanded pose (:func:`replan.clearance.leg_sequence`'s
        order), metres over the seabed; required in altitude modes, 0 if not given in depth mode
        (where COLA2 does not follow it).
    no_altitude_goes_up : bool

    Raises
    ------
    ValueError
        If a pose lies above the surface or too far from the origin, the heave mode is unknown,
        altitudes are missing, of the wrong length or not finite (> 0 in altitude modes), or a
        parameter is out of range.
    """
    hold = _check_positive("hold_s", hold_s, zero=True)
    rate = _check_positive("yaw_rate_dps", yaw_rate_dps)
    radius = _check_positive("acceptance_radius_m", acceptance_radius_m)
    speed = _check_positive("speed_mps", speed_mps)
    if heave_mode not in COLA2_HEAVE_MODES:
        raise ValueError(
            f"heave_mode={heave_mode!r}; expected one of {', '.join(COLA2_HEAVE_MODES)}"
        )
    mode = COLA2_HEAVE_MODES[heave_mode]
    poses, imaging, alt, lat, lon, heading = _commanded(plan, frame)
    n = poses.shape[0]
    if altitudes_m is None:
        if heave_mode != "depth":
            raise ValueError(
                f"heave_mode={heave_mode!r} follows the altitude over the seabed: give "
                "altitudes_m, one per commanded pose"
            )
        over = np.zeros(n)
    else:
        given = np.asarray(altitudes_m, np.float64)
        if given.shape not in ((), (n,)):
            raise ValueError(
                f"altitudes_m has shape {given.shape}; expected one value or {n}, one per "
                "commanded pose"
            )
        over = np.broadcast_to(given, (n,)).copy()
        bad = ~np.isfinite(over) | (over <= 0 if heave_mode != "depth" else over < 0)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f"altitudes_m[{i}] = {float(over[i])!r} must be finite and "
                f"{'> 0' if heave_mode != 'depth' else '>= 0'}"
            )
    ex, ey = frame._axes()
    steps = []
    facing = None  # compass heading on arrival (deg); unknown at the start
    for i in range(n):
        common = {
            "latitude_deg": float(lat[i]),
            "longitude_deg": float(lon[i]),
            "depth_m": float(-alt[i]) + 0.0,  # + 0.0: no -0.0 at the surface
            "altitude_m": float(over[i]),
            "heave_mode": mode,
            "surge_velocity_mps": speed,
            "no_altitude_goes_up": bool(no_altitude_goes_up),
        }
        steps.append(Cola2Step("goto", tolerance_xy_m=radius, **common))
        if i > 0:
            dx, dy = poses[i, :2] - poses[i - 1, :2]
            east, north = dx * ex[0] + dy * ey[0], dx * ex[1] + dy * ey[1]
            if np.hypot(east, north) > 1e-3:  # COLA2's goto faces where it goes
                facing = float(np.rad2deg(np.arctan2(east, north)))
        if imaging[i]:
            turn = 180.0 if facing is None else abs((heading[i] - facing + 180.0) % 360.0 - 180.0)
            yaw = float(np.deg2rad((heading[i] + 180.0) % 360.0 - 180.0))
            park = Cola2Step(
                "park", yaw_rad=yaw, use_yaw=True, time_s=float(turn / rate + hold), **common
            )
            steps.append(park)
            facing = float(heading[i])
    return steps


def write_cola2_mission(
    path: str | Path,
    plan: Plan,
    origin_lat_lon: tuple[float, float],
    *,
    heading_of_x_deg: float = 90.0,
    surface_z_m: float = 0.0,
    hold_s: float = 2.0,
    yaw_rate_dps: float = 5.0,
    acceptance_radius_m: float = 0.1,
    speed_mps: float = 0.10,
    heave_mode: str = "depth",
    altitudes_m: np.ndarray | float | None = None,
    no_altitude_goes_up: bool = True,
) -> Path:
    """Write a plan as a COLA2 mission (IQUA Robotics' architecture of Girona 500 and Sparus II).

    The file is the XML COLA2's mission reader takes (version 2.0): a ``<mission>`` root, its
    ``<version>2.0</version>``, then one ``<mission_step>`` per maneuver, each holding a
    ``<maneuver type="goto|park">`` whose tags are those COLA2 requires of it:

    - every commanded pose in flying order (the start, each leg's inner vertices, each way
      point: :func:`replan.clearance.leg_sequence`) is a ``goto``: ``final_latitude``,
      ``final_longitude`` (decimal degrees), ``final_depth`` (metres below the surface,
      positive down: ``surface_z_m - z``), ``final_altitude`` (over the seabed, followed in
      altitude mode), ``heave_mode`` (0 depth, the default; 1 altitude; 2 altitude where
      measured), ``surge_velocity`` (m/s), ``tolerance_xy`` (the acceptance radius, m) and
      ``no_altitude_goes_up``;
    - after each way point's goto, a ``park`` at the same position: ``final_yaw`` the way
      point's heading (radians clockwise from north, in [-pi, pi)), ``use_yaw`` true, and
      ``time`` the pivot from the heading it arrives with (the bearing of its last leg, or a
      half turn where that is unknown) at ``yaw_rate_dps`` plus ``hold_s`` for the images.

    A goto carries no heading: COLA2's goto controller turns the vehicle to face its goal and
    surges when it faces it, so the hull flies each leg facing along it, not at the heading
    :mod:`replan.motion` holds along it, which is what the plan's clearance was checked for
    (a box hull turned along a leg reaches differently: check the clearance before flying).
    Only the parks hold the plan's headings, where the images are taken. Positions are exact
    (``repr`` of the float); actions (``actions_list``) are not written: cameras shoot on their
    own cycle.

    Sources: COLA2's mission reader and writer, ``cola2_lib`` ``mission.cpp``
    (``Mission::loadMission``: root ``mission``, version ``2.0``; ``loadManeuverGoto`` and
    ``loadManeuverPark``: the required tags, heave_mode 0/1/2, booleans ``true``/``false``) and
    its Python counterpart ``cola2_lib`` ``mission.py`` (IQUA Robotics, 2020: ``final_yaw``
    "orientation w.r.t. north in radians"); the goto's heading from srv/cola2_core
    ``cola2_control/src/cola2_control/controllers/goto.cpp`` (desired yaw = atan2(east, north)
    to the goal). The earlier COLA2 format (2018, srv/cola2_core ``mission_utils/mission.cpp``:
    ``maneuver type="waypoint"`` with ``position`` and ``altitude_mode``, ``tolerance`` x, y, z,
    ``speed``, no heading) is not written: COLA2 2.0's reader refuses it.

    Parameters
    ----------
    path : str or Path
        Conventionally ``*.xml``.
    plan : Plan
    origin_lat_lon : (float, float)
        Latitude and longitude, degrees, of the local frame's origin.
    heading_of_x_deg, surface_z_m
        See :class:`LocalFrame`.
    hold_s, yaw_rate_dps, acceptance_radius_m, speed_mps, heave_mode, altitudes_m,
    no_altitude_goes_up
        See :func:`cola2_steps`.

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
    steps = cola2_steps(
        plan,
        frame,
        hold_s=hold_s,
        yaw_rate_dps=yaw_rate_dps,
        acceptance_radius_m=acceptance_radius_m,
        speed_mps=speed_mps,
        heave_mode=heave_mode,
        altitudes_m=altitudes_m,
        no_altitude_goes_up=no_altitude_goes_up,
    )
    root = ET.Element("mission")
    ET.SubElement(root, "version").text = COLA2_MISSION_VERSION
    for step in steps:
        element = ET.SubElement(ET.SubElement(root, "mission_step"), "maneuver")
        element.set("type", step.maneuver)
        for tag, text in step.fields().items():
            ET.SubElement(element, tag).text = text
    ET.indent(root)
    text = '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(root, encoding="unicode")
    return write_text(path, text + "\n")


def read_cola2_mission(path: str | Path) -> list[Cola2Step]:
    """The steps of a COLA2 mission file (version 2.0), read as COLA2's reader reads them.

    Raises
    ------
    FileNotFoundError
        If there is no file at ``path``.
    ValueError
        Naming the step and the tag: not XML, a root other than ``mission``, a version other
        than 2.0, a step without a ``maneuver`` or of another type than goto, park or section,
        a tag missing or not a (finite) number, a heave mode other than 0, 1, 2, or a boolean
        other than true/false.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no mission file at {path}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ValueError(f"{path}: not XML ({exc})") from None
    if root.tag != "mission":
        raise ValueError(f"{path}: the root element is <{root.tag}>; expected <mission>")
    version = root.find("version")
    found = None if version is None else (version.text or "").strip()
    if found != COLA2_MISSION_VERSION:
        raise ValueError(
            f"{path}: mission version is {found!r}; COLA2 reads version {COLA2_MISSION_VERSION}"
        )
    steps = []
    for k, element in enumerate(root.findall("mission_step")):
        at = f"{path}: mission_step {k}"
        maneuver = element.find("maneuver")
        if maneuver is None:
            raise ValueError(f"{at} has no <maneuver>")
        kind = maneuver.get("type")
        if kind not in _COLA2_TAGS:
            raise ValueError(f"{at}: maneuver type {kind!r}; expected goto, park or section")
        text = {}
        for tag in _COLA2_TAGS[kind]:
            child = maneuver.find(tag)
            if child is None or child.text is None or not child.text.strip():
                raise ValueError(f"{at} ({kind}): no <{tag}>")
            text[tag] = child.text.strip()

        def number(tag: str, *, at=at, kind=kind, text=text) -> float:
            try:
                value = float(text[tag])
            except ValueError:
                raise ValueError(f"{at} ({kind}): <{tag}> {text[tag]!r} is not a number") from None
            if not np.isfinite(value):
                raise ValueError(f"{at} ({kind}): <{tag}> {text[tag]!r} is not finite")
            return value

        def flag(tag: str, *, at=at, kind=kind, text=text) -> bool:
            if text[tag].lower() not in ("true", "false"):
                raise ValueError(f"{at} ({kind}): <{tag}> {text[tag]!r} is not true or false")
            return text[tag].lower() == "true"

        if text["heave_mode"] not in ("0", "1", "2"):
            raise ValueError(f"{at} ({kind}): <heave_mode> {text['heave_mode']!r} is not 0, 1, 2")
        extra = {}
        if kind in ("goto", "section"):
            extra["tolerance_xy_m"] = number("tolerance_xy")
        if kind == "park":
            extra |= {"yaw_rad": number("final_yaw"), "use_yaw": flag("use_yaw")}
            extra["time_s"] = number("time")
        if kind == "section":
            extra["initial"] = tuple(
                number(f"initial_{name}") for name in ("latitude", "longitude", "depth")
            )
        step = Cola2Step(
            kind,
            latitude_deg=number("final_latitude"),
            longitude_deg=number("final_longitude"),
            depth_m=number("final_depth"),
            altitude_m=number("final_altitude"),
            heave_mode=int(text["heave_mode"]),
            surge_velocity_mps=number("surge_velocity"),
            no_altitude_goes_up=flag("no_altitude_goes_up"),
            **extra,
        )
        steps.append(step)
    return steps


def cola2_positions(steps: list[Cola2Step], frame: LocalFrame) -> np.ndarray:
    """(n, 4) float64 local x, y, z, yaw of COLA2 steps' final positions, in order: z =
    ``surface_z_m - depth``; yaw from a park's ``final_yaw`` where it holds one (``use_yaw``),
    NaN for a goto or section (COLA2 heads for the goal)."""
    if not steps:
        return np.zeros((0, 4))
    lat = np.array([s.latitude_deg for s in steps])
    lon = np.array([s.longitude_deg for s in steps])
    x, y = frame.to_xy(lat, lon)
    z = frame.surface_z_m - np.array([s.depth_m for s in steps])
    heading = [np.rad2deg(s.yaw_rad) if s.use_yaw else np.nan for s in steps]
    return np.column_stack([x, y, z, frame.yaw_rad(np.array(heading))])


#: The mission files ``replan plan --mission-format`` writes, by name.
MISSION_FORMATS = ("wpl", "plan", "cola2")


def mission_formats(names) -> tuple[str, ...]:
    """``names`` checked against :data:`MISSION_FORMATS`, each once, in the order given.

    Raises
    ------
    ValueError
        Naming a format that is not one of them, and the choices.
    """
    names = [names] if isinstance(names, str) else list(names)
    for name in names:
        if name not in MISSION_FORMATS:
            raise ValueError(f"mission format {name!r} is not one of {', '.join(MISSION_FORMATS)}")
    if not names:
        raise ValueError(f"no mission format given; choose from {', '.join(MISSION_FORMATS)}")
    return tuple(dict.fromkeys(names))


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
