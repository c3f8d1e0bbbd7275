"""Vehicles described in TOML files: :func:`load_vehicle` reads one into a
:class:`~replan.vehicle.Vehicle` (and, if it names one, an error profile), :func:`dump_vehicle`
writes one; Tri-TON's ships as :data:`TRI_TON_FILE`.

The layout
----------
Every key of a vehicle is required (a vehicle file never borrows Tri-TON's values unseen),
except the hull's ``centre_offset_m`` (default ``[0, 0, 0]``: the hull centred on the reference
point, where the cameras and lasers are) and the ``[errors]`` table::

    name = "Tri-TON"
    speed_mps = 0.1              # surge speed, m/s
    yaw_rate_dps = 5.0           # pivot-turn rate, degrees per second
    terrain_sample_s = 1.0       # sampling cycle of the ranging system, s
    image_sample_s = 10.0        # sampling cycle of the cameras, s
    altitude_min_m = 1.0         # the altitude window kept above the terrain, m
    altitude_max_m = 3.5

    [hull]                       # a box turning with the vehicle's yaw
    length_m = 1.4               # along body x (forward)
    width_m = 0.6                # along body y (left)
    height_m = 0.75              # along z (up)
    centre_offset_m = [0.0, 0.0, 0.0]   # optional: the box's centre in the body frame

    [[cameras]]                  # one table per camera, distinct names
    name = "forward"
    fov_h_deg = 64.4             # full field of view in water, degrees
    fov_v_deg = 50.4
    depression_deg = -13.2       # mounting pitch, -90 looks straight down
    pixels_h = 1392
    pixels_v = 1040

    [[cameras]]
    name = "downward"
    fov_h_deg = 66.0
    fov_v_deg = 51.8
    depression_deg = -90.0
    pixels_h = 1392
    pixels_v = 1040

    [[lasers]]                   # one table per sheet laser (``lasers = []`` for none)
    name = "forward"
    depression_deg = -25.5
    fan_deg = 67.0

    [errors]                     # optional: the world this vehicle's missions run in
    profile = "sea"              # a named profile of replan.errors.PROFILES
    current_mps = 0.2            # optional overrides of any ErrorProfile field
    name = "sea, strong current" # optional; default "sea+current_mps=0.2"

    [errors.imaging]             # optional: criterion [a]'s physics (replan.imaging.Imaging)
    preset = "coastal"           # optional base: a preset of IMAGING_PRESETS (else the profile's)
    f_number = 4.0               # optional overrides of any Imaging field

Instead of the ``[errors.imaging]`` table, ``imaging = "coastal"`` (under ``[errors]``) takes a
preset as it is, and ``imaging = "none"`` switches the physics of criterion [a] off.

Numbers may be written as integers (``speed_mps = 1``); integers (``pixels_h``) may not be
written as floats, and booleans are never numbers. Speeds, the turning rate, the sampling
cycles and the hull's size must lie within bounds no vehicle falls outside (speed 0.01 to
10 m/s, turning rate 0.1 to 360 deg/s, cycles 0.01 to 3600 s, hull 0.01 to 100 m): a value
beyond them is a slip of units or a typo. Every problem is an error naming the file,
the table and the key: ``tri_ton.toml: [[cameras]] #2: unknown key 'fov_deg'; known: name,
fov_h_deg, ...`` (a ``KeyError`` for an unknown or missing key or name, a ``ValueError`` for
bad TOML, a wrong type or a value the dataclasses reject).
"""

from __future__ import annotations

import dataclasses
import errno
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from replan.errors import PROFILES, ErrorProfile
from replan.imaging import IMAGING_PRESETS, Imaging
from replan.vehicle import Camera, Hull, Laser, Vehicle

__all__ = [
    "VehicleFile",
    "load_vehicle",
    "dump_vehicle",
    "describe_vehicle",
    "vehicle_file_path",
    "TRI_TON_FILE",
    "SHIPPED_VEHICLES",
]

#: Tri-TON's vehicle file (package data): equal to :data:`replan.vehicle.TRI_TON`.
TRI_TON_FILE = Path(__file__).resolve().parent / "vehicles" / "tri_ton.toml"

#: The vehicle files that ship with the package, by the name the command line knows them by.
SHIPPED_VEHICLES: dict[str, Path] = {"tri-ton": TRI_TON_FILE}

#: Keys that may be left out, per table: they take their dataclass's default.
_OPTIONAL: dict[type, tuple[str, ...]] = {Hull: ("centre_offset_m",)}

#: Bounds that no vehicle's value lies outside, per table: (low, high, unit). The dataclasses
#: accept any positive value; a slip of units (milliseconds for seconds) or a typo (``1e-6``)
#: beyond these would have the simulator step a flight lasting days and run out of memory.
_PLAUSIBLE: dict[type, dict[str, tuple[float, float, str]]] = {
    Vehicle: {
        "speed_mps": (0.01, 10.0, "m/s"),
        "yaw_rate_dps": (0.1, 360.0, "deg/s"),
        "terrain_sample_s": (0.01, 3600.0, "s"),
        "image_sample_s": (0.01, 3600.0, "s"),
    },
    Hull: {key: (0.01, 100.0, "m") for key in ("length_m", "width_m", "height_m")},
}

#: ``imaging = "none"`` under ``[errors]``: no physics for criterion [a].
_NO_IMAGING = "none"


@dataclass(frozen=True)
class VehicleFile:
    """A vehicle read from a file.

    Attributes
    ----------
    vehicle : Vehicle
    profile : ErrorProfile or None
        The file's ``[errors]`` profile; None when the file has no ``[errors]`` table.
    path : Path
        The file it was read from.
    """

    vehicle: Vehicle
    profile: ErrorProfile | None
    path: Path


def vehicle_file_path(name_or_path: str | Path | None) -> Path:
    """The file of a shipped vehicle (:data:`SHIPPED_VEHICLES`: ``tri-ton``), or the path given.

    Parameters
    ----------
    name_or_path : str, Path or None
        None: Tri-TON's. A shipped name wins over a file of that name in the working
        directory (write ``./tri-ton`` for the file).
    """
    if name_or_path is None:
        return TRI_TON_FILE
    if isinstance(name_or_path, str) and name_or_path in SHIPPED_VEHICLES:
        return SHIPPED_VEHICLES[name_or_path]
    return Path(name_or_path)


# ----------------------------------------------------------------------------- reading


class _Where:
    """Where in a file a table is, for messages: ``v.toml: [[cameras]] #2: ...``."""

    def __init__(self, path: Path | str, table: str):
        self.path, self.table = path, table

    def __call__(self, message: str) -> str:
        return f"{self.path}: {self.table}: {message}"

    def inner(self, table: str) -> _Where:
        return _Where(self.path, table)


def _shown(value: Any) -> str:
    """A TOML value as the message shows what was found: ``a string '0.1'``."""
    if isinstance(value, bool):
        return f"a boolean {str(value).lower()}"
    if isinstance(value, str):
        return f"a string {value!r}"
    if isinstance(value, int):
        return f"an integer {value}"
    if isinstance(value, float):
        return f"a float {value!r}"
    if isinstance(value, list):
        return f"an array of {len(value)}"
    if isinstance(value, dict):
        return "a table"
    return f"a {type(value).__name__} {value!r}"  # dates and times


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _convert(value: Any, annotation: str, key: str, where: _Where) -> Any:
    """``value`` of a field annotated ``annotation`` (a dataclass field's type, as text)."""
    if annotation == "str":
        ok, expected = isinstance(value, str), "a string"
    elif annotation == "float":
        ok, expected = _is_number(value), "a number"
        value = float(value) if ok else value
    elif annotation == "int":
        ok, expected = isinstance(value, int) and not isinstance(value, bool), "an integer"
    elif annotation == "tuple[float, float, float]":
        ok = isinstance(value, list) and len(value) == 3 and all(map(_is_number, value))
        expected = "an array of 3 numbers"
        value = tuple(float(v) for v in value) if ok else value
    else:  # a field type this reader does not know: a new field needs a rule here
        raise TypeError(f"vehicle files cannot read {key!r} of type {annotation!r}")
    if not ok:
        raise ValueError(where(f"{key} must be {expected}; got {_shown(value)}"))
    return value


def _check_keys(
    table: Mapping[str, Any], known: Sequence[str], required: Sequence[str], where: _Where
) -> None:
    for key in table:
        if key not in known:
            raise KeyError(where(f"unknown key {key!r}; known: {', '.join(known)}"))
    missing = [key for key in required if key not in table]
    if missing:
        keys = "keys" if len(missing) > 1 else "key"
        raise KeyError(where(f"missing {keys} {', '.join(map(repr, missing))} (required)"))


def _table(value: Any, key: str, where: _Where) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ValueError(where(f"{key} must be a table [{key}]; got {_shown(value)}"))
    return value


def _tables(value: Any, key: str, where: _Where) -> list[dict[str, Any]]:
    if not (isinstance(value, list) and all(isinstance(v, dict) for v in value)):
        raise ValueError(where(f"{key} must be an array of tables [[{key}]]; got {_shown(value)}"))
    return value


def _build(cls: type, table: Mapping[str, Any], where: _Where, **given: Any) -> Any:
    """``cls`` from ``table``'s keys (its scalar fields) and ``given`` (the others, read
    already); the dataclass's own validation error prefixed with where it is."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    optional = _OPTIONAL.get(cls, ())
    known = [name for name in fields if name not in given]
    _check_keys(table, known, [name for name in known if name not in optional], where)
    values = {key: _convert(table[key], fields[key].type, key, where) for key in table}
    try:
        built = cls(**(values | given))
    except ValueError as exc:
        raise ValueError(where(str(exc))) from exc
    for key, (low, high, unit) in _PLAUSIBLE.get(cls, {}).items():
        if key in values and not low <= values[key] <= high:
            raise ValueError(
                where(
                    f"{key} = {values[key]:g} {unit} is beyond any vehicle's: expected "
                    f"{low:g} to {high:g} {unit} (a value in other units?)"
                )
            )
    return built


def _read_vehicle(data: Mapping[str, Any], where: _Where) -> Vehicle:
    tables = ("hull", "cameras", "lasers")
    fields = [f.name for f in dataclasses.fields(Vehicle)]
    _check_keys(data, [*fields, "errors"], fields, where)
    hull = _build(Hull, _table(data["hull"], "hull", where), where.inner("[hull]"))
    cameras = tuple(
        _build(Camera, table, where.inner(f"[[cameras]] #{k}"))
        for k, table in enumerate(_tables(data["cameras"], "cameras", where), start=1)
    )
    lasers = tuple(
        _build(Laser, table, where.inner(f"[[lasers]] #{k}"))
        for k, table in enumerate(_tables(data["lasers"], "lasers", where), start=1)
    )
    scalars = {k: v for k, v in data.items() if k not in (*tables, "errors")}
    return _build(Vehicle, scalars, where, cameras=cameras, lasers=lasers, hull=hull)


def _read_imaging(value: Any, base: ErrorProfile, where: _Where) -> tuple[Imaging | None, str]:
    """The ``imaging`` of ``[errors]`` (a preset's name, ``"none"``, or a table) and how the
    profile's name says it changed."""
    if isinstance(value, str):
        if value == _NO_IMAGING:
            return None, f"+imaging={_NO_IMAGING}"
        if value not in IMAGING_PRESETS:
            known = ", ".join([*IMAGING_PRESETS, _NO_IMAGING])
            raise KeyError(where(f"imaging: unknown preset {value!r}; known: {known}"))
        return IMAGING_PRESETS[value], f"+imaging={value}"
    inner = where.inner("[errors.imaging]")
    if not isinstance(value, dict):
        raise ValueError(
            where(
                f"imaging must be a preset's name or a table [errors.imaging]; got {_shown(value)}"
            )
        )
    table = dict(value)
    name = ""
    start = base.imaging
    if "preset" in table:
        preset = table.pop("preset")
        if not isinstance(preset, str):
            raise ValueError(inner(f"preset must be a string; got {_shown(preset)}"))
        if preset not in IMAGING_PRESETS:
            known = ", ".join(IMAGING_PRESETS)
            raise KeyError(inner(f"unknown preset {preset!r}; known: {known}"))
        start, name = IMAGING_PRESETS[preset], f"+imaging={preset}"
    elif start is None:
        raise ValueError(
            inner(
                f"profile {base.name!r} has no imaging physics to change: name a preset "
                f"(preset = one of {', '.join(IMAGING_PRESETS)})"
            )
        )
    fields = {f.name: f for f in dataclasses.fields(Imaging)}
    _check_keys(table, ["preset", *fields], [], inner)
    changes = {key: _convert(table[key], fields[key].type, key, inner) for key in table}
    name += "".join(f"+imaging.{key}={v}" for key, v in changes.items())
    try:
        return dataclasses.replace(start, **changes), name
    except ValueError as exc:
        raise ValueError(inner(str(exc))) from exc


def _read_profile(value: Any, where: _Where) -> ErrorProfile:
    where = where.inner("[errors]")
    table = dict(_table(value, "errors", where.inner("top level")))
    fields = {f.name: f for f in dataclasses.fields(ErrorProfile)}
    _check_keys(table, ["profile", *fields], ["profile"], where)
    named = table.pop("profile")
    if not isinstance(named, str):
        raise ValueError(where(f"profile must be a string; got {_shown(named)}"))
    if named not in PROFILES:
        raise KeyError(where(f"unknown error profile {named!r}; known: {', '.join(PROFILES)}"))
    base = PROFILES[named]
    changes: dict[str, Any] = {}
    name = base.name
    for key, v in table.items():
        if key == "imaging":
            changes[key], said = _read_imaging(v, base, where)
            name += said
        else:
            changes[key] = _convert(v, fields[key].type, key, where)
            if key == "name" and not changes[key]:
                raise ValueError(where("name must be a non-empty string; got ''"))
            if key not in ("name", "description"):
                name += f"+{key}={changes[key]}"
    changes.setdefault("name", name)
    try:
        return base.replace(**changes)
    except ValueError as exc:
        raise ValueError(where(str(exc))) from exc


def load_vehicle(path: str | Path) -> VehicleFile:
    """Read a vehicle file (the layout: this module's docstring).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    VehicleFile

    Raises
    ------
    FileNotFoundError
        If there is no file at ``path``.
    KeyError
        An unknown key (the known ones listed), a missing required key, an unknown error
        profile or imaging preset; the message names the file and the table.
    ValueError
        A file that is not UTF-8 TOML (tomllib's line and column), a value of the wrong type
        (the key and the type expected), a value the vehicle's dataclasses reject (their
        message, prefixed with the file and the table) or one beyond any vehicle's (the
        bounds: this module's docstring).
    """
    path = Path(path)
    if not path.is_file():
        what = "is not a file" if path.exists() else "no such vehicle file"
        shipped = ", ".join(SHIPPED_VEHICLES)
        raise FileNotFoundError(errno.ENOENT, f"{what} (shipped vehicles: {shipped})", str(path))
    try:
        data = tomllib.loads(path.read_bytes().decode("utf-8-sig"))  # a BOM, from Notepad
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not UTF-8 text ({exc})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML: {exc}") from exc
    where = _Where(path, "top level")
    vehicle = _read_vehicle(data, where)
    profile = _read_profile(data["errors"], where) if "errors" in data else None
    return VehicleFile(vehicle=vehicle, profile=profile, path=path)


# ----------------------------------------------------------------------------- writing


def _scalars(obj: Any, skip: Sequence[str] = ()) -> dict[str, Any]:
    """A dataclass's fields as TOML values, numbers of the type each field is annotated with."""
    out = {}
    for f in dataclasses.fields(obj):
        if f.name in skip:
            continue
        value = getattr(obj, f.name)
        if f.type == "float":
            value = float(value)
        elif f.type == "int":
            value = int(value)
        elif f.type == "tuple[float, float, float]":
            value = [float(v) for v in value]
        out[f.name] = value
    return out


def _differences(obj: Any, base: Any, skip: Sequence[str] = ()) -> dict[str, Any]:
    """The fields of ``obj`` whose values differ from ``base``'s, as TOML values."""
    ours, theirs = _scalars(obj, skip), _scalars(base, skip)
    return {key: value for key, value in ours.items() if value != theirs[key]}


def _base_profile(profile: ErrorProfile) -> ErrorProfile:
    """The named profile ``profile`` is a variant of: the one its name starts with, else the
    one it differs from in the fewest fields."""
    head = profile.name.split("+", 1)[0]
    if head in PROFILES:
        return PROFILES[head]
    return min(PROFILES.values(), key=lambda p: len(_differences(profile, p, ("imaging",))))


def _imaging_entry(imaging: Imaging | None, base: Imaging | None) -> tuple[Any, str]:
    """``imaging`` under ``[errors]`` for a profile whose base profile's is ``base``: a
    preset's name, ``"none"`` or a table of changes, and how the profile's name says it."""
    if imaging is None:
        return _NO_IMAGING, f"+imaging={_NO_IMAGING}"
    for preset, value in IMAGING_PRESETS.items():
        if imaging == value:
            return preset, f"+imaging={preset}"
    entry: dict[str, Any] = {}
    said = ""
    if base is None:  # a table changes a preset: the closest
        preset = min(IMAGING_PRESETS, key=lambda p: len(_differences(imaging, IMAGING_PRESETS[p])))
        base, entry, said = IMAGING_PRESETS[preset], {"preset": preset}, f"+imaging={preset}"
    changes = _differences(imaging, base)
    said += "".join(f"+imaging.{key}={value}" for key, value in changes.items())
    return entry | changes, said


def _errors_table(profile: ErrorProfile) -> dict[str, Any]:
    """The ``[errors]`` table :func:`_read_profile` reads back to ``profile``."""
    base = _base_profile(profile)
    table: dict[str, Any] = {"profile": base.name}
    if profile.description != base.description:
        table["description"] = profile.description
    changes = _differences(profile, base, ("name", "description", "imaging"))
    table |= changes
    name = base.name + "".join(f"+{key}={value}" for key, value in changes.items())
    imaging = None
    if profile.imaging != base.imaging:
        imaging, said = _imaging_entry(profile.imaging, base.imaging)
        name += said
    if profile.name != name:
        table["name"] = profile.name
    if imaging is not None:  # last, as the name's parts are in the order of the keys
        table["imaging"] = imaging
    return table


def dump_vehicle(vehicle: Vehicle, profile: ErrorProfile | None = None) -> str:
    """A vehicle (and optionally the profile of its ``[errors]`` table) as the TOML text of a
    vehicle file, which :func:`load_vehicle` reads back equal.

    Parameters
    ----------
    vehicle : Vehicle
    profile : ErrorProfile, optional
        Written as the named profile it is a variant of (by its name, else the closest) and
        the fields in which it differs.
    """
    data = _scalars(vehicle, ("cameras", "lasers", "hull"))
    data["hull"] = _scalars(vehicle.hull)
    data["cameras"] = [_scalars(c) for c in vehicle.cameras]
    data["lasers"] = [_scalars(laser) for laser in vehicle.lasers]
    if profile is not None:
        data["errors"] = _errors_table(profile)
    return tomli_w.dumps(data)


# ----------------------------------------------------------------------------- describing


def _footprint(camera: Camera, altitude_m: float) -> str:
    """Where ``camera`` sees a flat floor ``altitude_m`` below, level: the image's bottom and
    top rows' distances ahead and their widths across."""
    depression = np.deg2rad(camera.depression_deg)
    half_h = np.tan(np.deg2rad(camera.fov_h_deg) / 2.0)
    half_v = np.tan(np.deg2rad(camera.fov_v_deg) / 2.0)
    edges = []
    for b in (-half_v, half_v):  # the bottom and the top row of the image
        down = -(np.sin(depression) + b * np.cos(depression))
        if down <= 1e-12:
            edges.append("beyond the horizon")
            continue
        t = altitude_m / down
        ahead = t * (np.cos(depression) - b * np.sin(depression))
        edges.append(f"{ahead:+.2f} m ahead, {2 * t * half_h:.2f} m wide")
    return f"bottom row {edges[0]}; top row {edges[1]}"


def describe_vehicle(loaded: VehicleFile) -> str:
    """A vehicle file as :func:`dump_vehicle` writes it (normalised), headed by where it came
    from and followed by derived figures as TOML comments (so that the text is still a vehicle
    file): the hull's reach and pivot-turn radius, the turn weight speed / yaw rate, and each
    camera's footprint on a flat floor at the altitude window's bounds."""
    v = loaded.vehicle
    lines = [f"# {v.name}, read from {loaded.path}", ""]
    lines.append(dump_vehicle(v, loaded.profile).rstrip())
    lines += [
        "",
        "# derived",
        f"# hull reach {v.hull.reach_m:.3f} m, pivot-turn radius {v.hull.turn_radius_m:.3f} m, "
        f"{v.hull.below_m:.3f} m below the reference point",
        f"# turn weight W = speed / yaw rate = {v.speed_mps / v.yaw_rate_rps:.3f} m/rad; "
        f"at {v.speed_mps} m/s the terrain is sampled every {v.speed_mps * v.terrain_sample_s:.2f}"
        f" m, images every {v.speed_mps * v.image_sample_s:.2f} m",
    ]
    for c in v.cameras:
        lines.append(f"# camera {c.name!r} on a flat floor, level:")
        for altitude in (v.altitude_min_m, v.altitude_max_m):
            lines.append(f"#   at {altitude:g} m: {_footprint(c, altitude)}")
    if loaded.profile is not None:
        lines.append(f"# error profile {loaded.profile.name!r}: {loaded.profile.description}")
    return "\n".join(lines) + "\n"
