"""Survey logs on disk: point clouds (PLY, LAS/LAZ, XYZ/CSV) and image poses (CSV), read with
every value checked and written so that reading them back gives the same arrays.

Frame. Points and poses are in one local metric frame, the toolkit's (``DESIGN.md``): metres,
z up, z = 0 at the water surface (z = -depth); x and y any horizontal right-handed pair (x
east and y north, ENU, is the usual choice; :mod:`replan.autopilot` takes the compass heading
of +x). A yaw is counter-clockwise from +x seen from above.

Point clouds (:func:`read_points`, :func:`write_points`):

- ``.ply``: the vertices of a PLY file, a point cloud or a mesh (read by trimesh; ``float``
  or ``double`` properties). Written as binary little-endian ``double`` x, y, z, lossless
  (trimesh's own exporter writes ``float``, which would move a point by up to 0.5 um at 10 m).
- ``.las`` / ``.laz``: x, y, z scaled by the header (read by laspy; LAZ through lazrs).
  Written with a scale of :data:`LAS_SCALE_M` (0.1 mm) on each axis: a point moves by at most
  half of it, so a LAS round trip is not lossless (use PLY for that).
- ``.xyz`` / ``.txt`` / ``.csv``: one point a line, x y z separated by whitespace or by commas
  (the first data line decides which), further columns ignored. An optional header line (a
  first line none of whose fields is a number) picks the columns if it names them (``x``,
  ``X``, ``x_m``, ``x (m)`` ...: one each, in any order, as in ``id,x,y,z``); a header naming
  none of them leaves x y z the first three columns. Blank lines and lines starting with ``#``
  or ``//`` are skipped; a UTF-8 byte-order mark is allowed. Written with a header ``x y z``
  (``x,y,z`` for ``.csv``), 17 significant digits, lossless.

A cloud is rejected, with the file and the line (text), vertex or point (binary) named, if a
coordinate is not a finite number, a line has fewer than three columns, a header names some
axes but not one column each, it holds no point or fewer than :data:`MIN_POINTS` distinct
ones, its points lie on one line in x-y (no 2.5-D mesh), or it is not plausibly in metres:
wider horizontally than :data:`MAX_SITE_EXTENT_M` (20 km, beyond any site an AUV images in
one dive) or reaching deeper or higher than :data:`MAX_ABS_Z_M` (11 km, the ocean's deepest
point). A tank 12 m long written in millimetres passes the second test (12 000 "m" wide,
5 000 "m" deep), which is why :func:`replan.onsite.plan_from_logs` also checks that the poses
lie within the cameras' reach of the cloud.

Poses (:func:`read_poses`, :func:`write_poses`): a CSV file (comma-separated, UTF-8 with or
without a byte-order mark, any line ending) with a header naming its columns, in lower case,
in any order:

===============  ========  =================================================================
column           required  meaning
===============  ========  =================================================================
``time_s``       yes       mission time of the image, seconds; non-decreasing down the file
                           (equal times are allowed: cameras fire together, and a way-point
                           shot may coincide with a periodic one)
``x_m``          yes       position of the vehicle's reference point, the cloud's frame
``y_m``          yes
``z_m``          yes       up; negative below the surface (a pose above it is an error)
``roll_deg``     yes       degrees; within ``level_tolerance_deg`` of level (see below)
``pitch_deg``    yes
``yaw_deg``      yes       degrees counter-clockwise from +x (not a compass heading)
``camera``       yes       the name of one of the vehicle's cameras
``ok``           no        1/0 (or true/false): the image was shot in a normal way
                           (criterion [a]); default 1
``speed_mps``    no        speed while it was exposed (motion blur), default 0
``yaw_rate_dps`` no        turning rate while it was exposed, deg/s, default 0
===============  ========  =================================================================

The evaluator models a level vehicle (an image's pose is x, y, z, yaw; :class:`replan.images.
Image`), as Tri-TON is stable in roll and pitch; poses within ``level_tolerance_deg``
(:data:`LEVEL_TOLERANCE_DEG`, 5 deg) of level are taken as level, and a pose beyond it is an
error naming its line. A column the table does not name is an error (a misspelt optional column
would otherwise be dropped without a word). Without ``speed_mps`` and ``yaw_rate_dps`` an image
is judged as taken hovering (no motion blur in criterion [a]'s physics). :func:`write_poses`
writes every column, numbers to 17 significant digits and angles in degrees that convert back
to the same radians exactly (the conversion is done in 40-digit decimals, :func:`_radians`), so
a simulated survey written and read back plans exactly what it plans in memory.
"""

from __future__ import annotations

import csv
import decimal
import io
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from replan.atomic import atomic_write, write_text
from replan.geometry import wrap_angle
from replan.images import Image
from replan.validation import FALSE_WORDS, TRUE_WORDS, bool_word, check_ply_counts
from replan.vehicle import Vehicle

__all__ = [
    "POINT_SUFFIXES",
    "UNITS",
    "MIN_POINTS",
    "MAX_SITE_EXTENT_M",
    "MAX_ABS_Z_M",
    "LAS_SCALE_M",
    "LEVEL_TOLERANCE_DEG",
    "POSE_COLUMNS",
    "OPTIONAL_POSE_COLUMNS",
    "SurveyFiles",
    "read_points",
    "write_points",
    "read_poses",
    "write_poses",
    "write_survey_log",
    "yaws_look_like_radians",
]

#: The point-cloud file types :func:`read_points` and :func:`write_points` know.
POINT_SUFFIXES = (".ply", ".las", ".laz", ".xyz", ".txt", ".csv")
#: Length units a cloud may be given in, and their size in metres.
UNITS: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001}
#: Fewest points a cloud may hold: the reconstruction's noise filter compares each point with
#: its 8 nearest neighbours, and a site's mesh from fewer than this is no mesh to plan on.
MIN_POINTS = 100
#: No AUV site is wider than this, metres (a cloud that is, read in metres, is in other units).
MAX_SITE_EXTENT_M = 20_000.0
#: No seafloor lies deeper than this below the surface, metres (Challenger Deep is ~10.9 km).
MAX_ABS_Z_M = 11_000.0
#: The scale :func:`write_points` gives LAS/LAZ coordinates, metres (0.1 mm).
LAS_SCALE_M = 1e-4
#: Roll and pitch up to this, degrees, are taken as level (the evaluator's vehicle is level).
LEVEL_TOLERANCE_DEG = 5.0
#: The columns a poses file must have.
POSE_COLUMNS = ("time_s", "x_m", "y_m", "z_m", "roll_deg", "pitch_deg", "yaw_deg", "camera")
#: The columns it may have, and their defaults.
OPTIONAL_POSE_COLUMNS: dict[str, str] = {"ok": "1", "speed_mps": "0", "yaw_rate_dps": "0"}

_AXES = ("x", "y", "z")
_PLURAL = {"vertex": "vertices", "point": "points"}
#: A header's name of an axis column: ``x``, ``X``, ``x_m``, ``x (m)``, ``//X`` ...
_AXIS_NAME = re.compile(r"^(?:/+|#)?\s*([xyz])(?:$|[\s_(\[])", re.IGNORECASE)


# -- points ---------------------------------------------------------------------------------------
def read_points(path: str | Path, units: str = "m", min_points: int = MIN_POINTS) -> np.ndarray:
    """The point cloud in a file, in metres.

    Parameters
    ----------
    path : str or Path
        A ``.ply``, ``.las``, ``.laz``, ``.xyz``, ``.txt`` or ``.csv`` file (see the module's
        docstring for each format).
    units : str
        The file's length unit, one of :data:`UNITS` (``m``, ``cm``, ``mm``); the points are
        returned in metres.
    min_points : int
        Fewest points accepted (:data:`MIN_POINTS`).

    Returns
    -------
    (P, 3) float64

    Raises
    ------
    FileNotFoundError
        If there is no file at ``path`` (or a folder).
    ValueError
        Naming the file and where in it: an unknown file type or unit, a value that is not a
        finite number (its line, or its vertex or point), a line with fewer than 3 columns, a
        header naming some axes but not one column each, no points, fewer than
        ``min_points`` (distinct ones), points on one line in x-y, or an extent no site in
        ``units`` has (with a hint of the unit it looks like).
    """
    path = Path(path)
    if units not in UNITS:
        raise ValueError(f"units={units!r} is not a length unit here; use one of {list(UNITS)}")
    if not path.is_file():
        folder = ": it is a folder" if path.is_dir() else ""
        raise FileNotFoundError(f"no point cloud file at {path}{folder}")
    suffix = path.suffix.lower()
    if suffix not in POINT_SUFFIXES:
        raise ValueError(
            f"{path}: unsupported point cloud file type {suffix!r}; use one of "
            f"{', '.join(POINT_SUFFIXES)}"
        )
    if path.stat().st_size == 0:
        raise ValueError(f"{path}: the file is empty; expected a point cloud")
    if suffix == ".ply":
        points = _read_ply(path)
    elif suffix in (".las", ".laz"):
        points = _read_las(path)
    else:
        points = _read_text_points(path)
    if points.shape[0] == 0:
        raise ValueError(f"{path}: holds no points; a point cloud of the seafloor was expected")
    if points.shape[0] < min_points:
        raise ValueError(
            f"{path}: holds {points.shape[0]} points; at least {min_points} are needed to build "
            "a mesh of the site"
        )
    _check_spread(path, points, min_points)
    points = points * UNITS[units] if units != "m" else points
    _check_metric(path, points, units)
    return points


def _check_spread(path: Path, p: np.ndarray, min_points: int) -> None:
    """Reject a cloud of repeated points or of points on one line in x-y: no mesh of a site."""
    distinct = np.unique(p, axis=0).shape[0]
    if distinct < min_points:
        raise ValueError(
            f"{path}: holds {p.shape[0]} points but only {distinct} distinct ones; at least "
            f"{min_points} distinct points are needed to build a mesh of the site"
        )
    xy = p[:, :2] - p[:, :2].mean(axis=0)
    sv = np.linalg.svd(xy, compute_uv=False)
    if sv[-1] <= 1e-9 * sv[0]:
        raise ValueError(
            f"{path}: all {p.shape[0]} points lie on one line in x-y (a single laser line, or a "
            "vertical wall); the mesh is a 2.5-D surface z(x, y) and needs points spread over "
            "an area of the seafloor"
        )


def _read_ply(path: Path) -> np.ndarray:
    import trimesh

    try:
        loaded = trimesh.load(path, file_type="ply", process=False)
    except (MemoryError, KeyboardInterrupt):
        raise
    except Exception as exc:  # noqa: BLE001 - any parser failure is a malformed file
        raise ValueError(f"{path}: not a readable PLY file ({type(exc).__name__}: {exc})") from exc
    if isinstance(loaded, trimesh.Scene):
        if loaded.geometry:
            raise ValueError(f"{path}: holds {len(loaded.geometry)} geometries; expected one cloud")
        return np.zeros((0, 3))
    vertices = getattr(loaded, "vertices", None)
    if vertices is None:
        raise ValueError(f"{path}: holds a {type(loaded).__name__}, not points or a mesh")
    p = np.array(vertices, np.float64).reshape(-1, 3)
    check_ply_counts(path, {"vertex": len(p)})
    _check_finite(path, p, "vertex")
    return p


def _read_las(path: Path) -> np.ndarray:
    import laspy

    try:
        las = laspy.read(path)
    except (MemoryError, KeyboardInterrupt):
        raise
    except Exception as exc:  # noqa: BLE001 - any parser failure is a malformed file
        kind = path.suffix[1:].upper()
        why = f"{type(exc).__name__}: {exc}"
        raise ValueError(f"{path}: not a readable {kind} file ({why})") from exc
    p = np.column_stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)])
    p = p.astype(np.float64).reshape(-1, 3)
    _check_finite(path, p, "point")
    return p


def _check_finite(path: Path, p: np.ndarray, what: str) -> None:
    bad = ~np.isfinite(p)
    if bad.any():
        i, k = (int(v) for v in np.argwhere(bad)[0])
        raise ValueError(
            f"{path}: {what} {i} (counting from 0), coordinate {_AXES[k]}: {p[i, k]} is not a "
            f"finite number ({int(bad.any(axis=1).sum())} {_PLURAL[what]} are not finite)"
        )


def _is_comment(line: str) -> bool:
    s = line.strip()
    return not s or s.startswith(("#", "//"))


def _split(line: str, comma: bool) -> list[str]:
    return [f.strip() for f in line.split(",")] if comma else line.split()


def _float(text: str) -> float:
    """``float(text)``, but not Python's literals that are no file's number (``1_000``)."""
    if "_" in text:
        raise ValueError(f"could not convert string to float: {text!r}")
    return float(text)


def _is_number(text: str) -> bool:
    try:
        _float(text)
    except ValueError:
        return False
    return True


def _header_columns(path: Path, number: int, names: list[str], width: int) -> tuple[int, ...]:
    """The x, y, z columns a header line names (any order), or the first three if it names
    none of them; ``width`` is the first data line's number of fields."""
    found: dict[str, list[int]] = {}
    for k, name in enumerate(names):
        match = _AXIS_NAME.match(name.strip())
        if match:
            found.setdefault(match.group(1).lower(), []).append(k)
    if not found:
        return (0, 1, 2)
    columns = tuple(found.get(a, [-1])[0] for a in _AXES)
    if any(len(found.get(a, [])) != 1 for a in _AXES) or len(names) != width:
        shown = ", ".join(map(repr, names))
        raise ValueError(
            f"{path}: line {number} is a header naming the columns {shown}, against "
            f"{width} fields on the line after it; expected it to name one column each x, y "
            "and z (any order, further columns ignored), one name per field, or no header "
            "(x y z are then the first three columns)"
        )
    return columns


def _read_text_points(path: Path) -> np.ndarray:
    """x y z per line; a fast read, and on any doubt a line-by-line one that names the line."""
    try:
        lines = path.read_text(encoding="utf-8-sig").splitlines()
    except UnicodeDecodeError as exc:
        raise ValueError(
            f"{path}: not a text file (byte {exc.start} is not UTF-8); expected x y z per line"
        ) from exc
    first = next((i for i, line in enumerate(lines) if not _is_comment(line)), None)
    if first is None:
        return np.zeros((0, 3))
    comma = "," in lines[first]
    header = not any(_is_number(f) for f in _split(lines[first], comma))
    start = first + 1 if header else first
    data = next((i for i in range(start, len(lines)) if not _is_comment(lines[i])), None)
    if data is None:
        return np.zeros((0, 3))
    columns = (0, 1, 2)
    if header:
        width = len(_split(lines[data], comma))
        columns = _header_columns(path, first + 1, _split(lines[first], comma), width)
    try:
        p = np.loadtxt(
            io.StringIO("\n".join(lines[start:])),
            delimiter="," if comma else None,
            comments=("#", "//"),
            usecols=columns,
            ndmin=2,
            dtype=np.float64,
        )
    except ValueError:
        p = None
    if p is not None and np.isfinite(p).all():
        return p.reshape(-1, 3)
    return _scan_text_points(path, lines, start, comma, columns)


def _scan_text_points(
    path: Path, lines: list[str], start: int, comma: bool, columns: tuple[int, ...]
) -> np.ndarray:
    """The slow read: the first bad line raises, naming its number (1-based) and field."""
    separated = "comma" if comma else "whitespace"
    where = "" if columns == (0, 1, 2) else f" in fields {', '.join(str(k + 1) for k in columns)}"
    out = []
    for number, line in enumerate(lines[start:], start=start + 1):
        if _is_comment(line):
            continue
        fields = _split(line, comma)
        if len(fields) <= max(columns):
            raise ValueError(
                f"{path}: line {number} has {len(fields)} field(s) ({line.strip()!r}); expected "
                f"x y z{where} ({separated}-separated numbers, further columns ignored)"
            )
        row = []
        for axis, k in zip(_AXES, columns, strict=True):
            try:
                value = _float(fields[k])
            except ValueError:
                raise ValueError(
                    f"{path}: line {number}, field {k + 1} ({axis}): {fields[k]!r} is not a "
                    "number; expected x y z in metres (or the units given)"
                ) from None
            if not np.isfinite(value):
                raise ValueError(
                    f"{path}: line {number}, field {k + 1} ({axis}): {fields[k]!r} is not a "
                    "finite number; a point cloud must hold no NaN or inf"
                )
            row.append(value)
        out.append(row)
    return np.array(out, np.float64).reshape(-1, 3)


def _check_metric(path: Path, p: np.ndarray, units: str) -> None:
    """Reject a cloud no AUV site could be in ``units`` (see :data:`MAX_SITE_EXTENT_M`)."""
    extent = np.ptp(p[:, :2], axis=0)
    reach = float(np.abs(p[:, 2]).max())
    wide, deep = float(extent.max()) > MAX_SITE_EXTENT_M, reach > MAX_ABS_Z_M
    if not (wide or deep):
        return
    smaller = [u for u, size in UNITS.items() if size < UNITS[units]]
    fits = [
        u
        for u in smaller
        if extent.max() * UNITS[u] / UNITS[units] <= MAX_SITE_EXTENT_M
        and reach * UNITS[u] / UNITS[units] <= MAX_ABS_Z_M
    ]
    hint = (
        f"the file is most likely in {'millimetres' if fits[-1] == 'mm' else 'centimetres'}: "
        f"pass units={fits[-1]!r} (replan plan --units {fits[-1]})"
        if fits
        else "it is not in a local metric frame (z up, metres) in any unit known here"
    )
    raise ValueError(
        f"{path}: read in {units!r}, the cloud spans {extent[0]:.6g} m x {extent[1]:.6g} m "
        f"horizontally and reaches |z| = {reach:.6g} m; no AUV site is wider than "
        f"{MAX_SITE_EXTENT_M / 1000:g} km or deeper than {MAX_ABS_Z_M / 1000:g} km (the "
        f"deepest ocean): {hint}"
    )


def write_points(path: str | Path, points: np.ndarray) -> Path:
    """Write a point cloud, the format from the suffix (see the module's docstring).

    Parameters
    ----------
    path : str or Path
        ``.ply`` (binary ``double``, lossless), ``.las`` / ``.laz`` (scale
        :data:`LAS_SCALE_M`), or ``.xyz`` / ``.txt`` / ``.csv`` (text, lossless).
    points : (P, 3) float64
        Finite, metres.

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        For another suffix, points not of shape (P, 3) or not finite, or a cloud too wide for
        LAS's 32-bit integers at its scale.
    """
    path = Path(path)
    p = np.asarray(points, np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must have shape (P, 3); got {p.shape}")
    bad = ~np.isfinite(p).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"points: point {i} is not finite: {p[i].tolist()}")
    suffix = path.suffix.lower()
    if suffix == ".ply":
        header = (
            "ply\nformat binary_little_endian 1.0\n"
            "comment replan.logs: local metric frame, metres, z up\n"
            f"element vertex {p.shape[0]}\n"
            "property double x\nproperty double y\nproperty double z\nend_header\n"
        )
        with atomic_write(path) as tmp:
            tmp.write_bytes(header.encode("ascii") + p.astype("<f8").tobytes())
    elif suffix in (".las", ".laz"):
        _write_las(path, p)
    elif suffix in (".xyz", ".txt", ".csv"):
        sep = "," if suffix == ".csv" else " "
        with atomic_write(path) as tmp:
            np.savetxt(tmp, p, fmt="%.17g", delimiter=sep, header=sep.join(_AXES), comments="")
    else:
        raise ValueError(
            f"{path}: unsupported point cloud file type {suffix!r}; use one of "
            f"{', '.join(POINT_SUFFIXES)}"
        )
    return path


def _write_las(path: Path, p: np.ndarray) -> None:
    import laspy

    offsets = np.floor(p.min(axis=0)) if p.shape[0] else np.zeros(3)
    if p.shape[0] and float(((p - offsets) / LAS_SCALE_M).max()) >= 2**31 - 1:
        raise ValueError(
            f"{path}: the cloud spans {np.ptp(p, axis=0).max():.6g} m, more than LAS's 32-bit "
            f"coordinates hold at a scale of {LAS_SCALE_M} m; write it as PLY"
        )
    header = laspy.LasHeader(point_format=6, version="1.4")
    header.offsets = offsets
    header.scales = np.full(3, LAS_SCALE_M)
    las = laspy.LasData(header)
    las.x, las.y, las.z = p[:, 0], p[:, 1], p[:, 2]
    with atomic_write(path) as tmp:
        las.write(str(tmp), do_compress=path.suffix.lower() == ".laz")


# -- poses ----------------------------------------------------------------------------------------
#: pi to 50 digits, for the poses file's degree conversions (:func:`_radians`).
_PI = decimal.Decimal("3.1415926535897932384626433832795028841971693993751")
_DECIMALS = decimal.Context(prec=40)


def _radians(degrees: str | float) -> float:
    """Degrees (as written) to radians, computed in 40-digit decimals and rounded once: the
    one conversion of the poses file, so that :func:`_degrees_text` round-trips exactly."""
    d = decimal.Decimal(degrees.strip() if isinstance(degrees, str) else degrees)
    return float(_DECIMALS.divide(_DECIMALS.multiply(d, _PI), 180))


def _degrees_text(radians: float) -> str:
    """Radians as degrees that :func:`_radians` turns back into ``radians`` exactly: the
    shortest double's text where that does (``180.0`` for pi), else 21 significant digits,
    within 1e-21 (relative) of the exact value and so far inside half a double's ulp."""
    d = _DECIMALS.divide(_DECIMALS.multiply(decimal.Decimal(float(radians)), 180), _PI)
    short = repr(float(d))
    return short if _radians(short) == float(radians) else f"{d:.21g}"


def read_poses(
    path: str | Path,
    vehicle: Vehicle,
    level_tolerance_deg: float = LEVEL_TOLERANCE_DEG,
    surface_z_m: float = 0.0,
) -> list[Image]:
    """The images of a poses file (the columns are in the module's docstring).

    Parameters
    ----------
    path : str or Path
        A CSV file with a header line.
    vehicle : Vehicle
        Its cameras are the names the ``camera`` column may hold.
    level_tolerance_deg : float
        Largest |roll| and |pitch| taken as level, degrees.
    surface_z_m : float
        z of the water surface in the file's frame (0 in the toolkit's); no image lies above.

    Returns
    -------
    list of Image
        In the file's order (time order), each logged at its pose (no separate true pose).

    Raises
    ------
    FileNotFoundError
        If there is no file at ``path``.
    ValueError
        Naming the file, the line (1-based, the header is line 1) and the column: a missing,
        repeated or unknown column, a line with another number of fields than the header, a
        value that is not a finite number, a time earlier than the line before, a camera the
        vehicle lacks (listing its cameras), roll or pitch beyond ``level_tolerance_deg``, a
        z above ``surface_z_m``, an ``ok`` that is not 1/0/true/false, a negative speed or
        turning rate, no poses.
    """
    path = Path(path)
    if not path.is_file():
        folder = ": it is a folder" if path.is_dir() else ""
        raise FileNotFoundError(f"no poses file at {path}{folder}")
    if not (np.isfinite(level_tolerance_deg) and 0 <= level_tolerance_deg < 90):
        raise ValueError(f"level_tolerance_deg={level_tolerance_deg} must be in [0, 90)")
    expected = ",".join(POSE_COLUMNS)
    try:
        text = path.read_text(encoding="utf-8-sig")  # a spreadsheet's byte-order mark
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not a text file (byte {exc.start} is not UTF-8)") from exc
    reader = csv.reader(io.StringIO(text))
    header = next(reader, None)
    if not header or not any(h.strip() for h in header):
        raise ValueError(f"{path}: the file is empty; expected the header line {expected}")
    names = [h.strip() for h in header]
    column = _pose_columns(path, names, expected)
    known = vehicle.camera_names
    images: list[Image] = []
    previous: tuple[int, float] | None = None
    for row in reader:
        line = reader.line_num
        if not row or not any(f.strip() for f in row):
            continue
        if len(row) != len(names):
            raise ValueError(
                f"{path}: line {line} has {len(row)} fields; the header names {len(names)} "
                f"({','.join(names)})"
            )

        fields = _PoseLine(path, line, row, column)
        t = fields.number("time_s")
        if previous is not None and t < previous[1]:
            raise ValueError(
                f"{path}: line {line}, column time_s: {t!r} is earlier than line "
                f"{previous[0]}'s {previous[1]!r}; poses must be in time order (equal times "
                "are allowed)"
            )
        previous = (line, t)
        x, y, z = fields.number("x_m"), fields.number("y_m"), fields.number("z_m")
        if z > surface_z_m:
            raise ValueError(
                f"{path}: line {line}, column z_m: {z!r} is above the water surface (z = "
                f"{surface_z_m:g}); z is up, negative below the surface (a depth is -z)"
            )
        for name in ("roll_deg", "pitch_deg"):
            angle = fields.number(name)
            if abs(angle) > level_tolerance_deg:
                raise ValueError(
                    f"{path}: line {line}, column {name}: {angle!r} deg is beyond the "
                    f"+-{level_tolerance_deg:g} deg taken as level; the evaluator models a "
                    "level vehicle (pose x, y, z, yaw), and an image this tilted would be "
                    "judged from the wrong view (drop it, or raise level_tolerance_deg: "
                    "replan plan --level-tolerance)"
                )
        fields.number("yaw_deg")  # checks it
        yaw = _radians(fields.text("yaw_deg"))
        if not -np.pi < yaw <= np.pi:
            yaw = float(wrap_angle(yaw))
        camera = fields.text("camera")
        if camera not in known:
            raise ValueError(
                f"{path}: line {line}, column camera: {camera!r} is not a camera of vehicle "
                f"{vehicle.name!r}; its cameras: {', '.join(known)}"
            )
        ok = bool_word(fields.text("ok"))
        if ok is None:
            raise ValueError(
                f"{path}: line {line}, column ok: {fields.text('ok')!r} is not one of "
                f"{', '.join(TRUE_WORDS + FALSE_WORDS)}"
            )
        speed, yaw_rate = fields.number("speed_mps"), fields.number("yaw_rate_dps")
        yaw_rate_rps = _radians(fields.text("yaw_rate_dps"))
        for name, value in (("speed_mps", speed), ("yaw_rate_dps", yaw_rate)):
            if value < 0:
                raise ValueError(
                    f"{path}: line {line}, column {name}: {value!r} must be >= 0 (a magnitude)"
                )
        images.append(
            Image(
                camera=camera,
                pose=np.array([x, y, z, yaw]),
                time_s=t,
                ok=ok,
                speed_mps=speed,
                yaw_rate_rps=yaw_rate_rps,
            )
        )
    if not images:
        raise ValueError(f"{path}: holds no poses, only its header; expected one line per image")
    return images


@dataclass(frozen=True)
class _PoseLine:
    """One line of a poses file, its values read by column name (defaults for optional ones)."""

    path: Path
    line: int
    row: list[str]
    column: dict[str, int]

    def text(self, name: str) -> str:
        k = self.column.get(name)
        return OPTIONAL_POSE_COLUMNS[name] if k is None else self.row[k].strip()

    def number(self, name: str) -> float:
        text = self.text(name)
        try:
            value = _float(text)
        except ValueError:
            raise ValueError(
                f"{self.path}: line {self.line}, column {name}: {text!r} is not a number"
            ) from None
        if not np.isfinite(value):
            raise ValueError(
                f"{self.path}: line {self.line}, column {name}: {text!r} is not a finite number"
            )
        return value


def _pose_columns(path: Path, names: list[str], expected: str) -> dict[str, int]:
    """Column name -> index, checking that the required are there and nothing unknown is."""
    seen: dict[str, int] = {}
    for k, name in enumerate(names):
        if name in seen:
            raise ValueError(f"{path}: line 1 names column {name!r} twice")
        seen[name] = k
    missing = [c for c in POSE_COLUMNS if c not in seen]
    if missing:
        raise ValueError(
            f"{path}: line 1 (the header) lacks the column(s) {', '.join(missing)}; expected "
            f"{expected} (optional: {', '.join(OPTIONAL_POSE_COLUMNS)}){_header_hint(names)}"
        )
    unknown = [c for c in names if c not in POSE_COLUMNS and c not in OPTIONAL_POSE_COLUMNS]
    if unknown:
        raise ValueError(
            f"{path}: line 1 (the header) names unknown column(s) {', '.join(map(repr, unknown))}; "
            f"the columns are {expected} and optionally {', '.join(OPTIONAL_POSE_COLUMNS)}"
        )
    return seen


def _header_hint(names: list[str]) -> str:
    """Why a header may lack the columns: another separator, or names in another case."""
    for sep, said in ((";", "semicolons"), ("\t", "tabs"), ("|", "bars")):
        if len(names) == 1 and sep in names[0]:
            return f"; its one field {names[0]!r} is split by {said}: separate them by commas"
    by_case = {name.lower(): name for name in names}
    cased = [by_case[c] for c in POSE_COLUMNS if c not in names and c in by_case]
    if cased:
        return f"; it names {', '.join(map(repr, cased))}: the column names are lower case"
    return ""


def yaws_look_like_radians(images: list[Image]) -> bool:
    """Whether the poses' ``yaw_deg`` look like radians: more than one heading, and every one
    within +-2 pi (a survey's turns take degrees far beyond that)."""
    yaw = np.rad2deg(np.array([im.pose[3] for im in images], np.float64))
    largest = float(np.abs(yaw).max()) if yaw.size else 0.0
    return np.unique(yaw).size > 1 and 1.0 < largest <= 2 * np.pi + 1e-6


def write_poses(path: str | Path, images: list[Image]) -> Path:
    """Write images' logged poses as a poses file with every column (roll and pitch 0: the
    vehicle is level), so that :func:`read_poses` gives the same images back: the same floats
    (17 significant digits; angles in degrees to 21, which convert back exactly), cameras,
    ``ok``, speeds and turning rates. The true poses are not written (a vehicle does not know
    them).

    Raises
    ------
    ValueError
        If there are no images or they are not in time order.
    """
    images = list(images)
    if not images:
        raise ValueError("write_poses: no images to write")
    times = np.array([im.time_s for im in images])
    if (np.diff(times) < 0).any():
        i = int(np.flatnonzero(np.diff(times) < 0)[0])
        raise ValueError(
            f"write_poses: image {i + 1} (time {times[i + 1]!r} s) is earlier than image {i} "
            f"({times[i]!r} s); a poses file is in time order"
        )
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow([*POSE_COLUMNS, *OPTIONAL_POSE_COLUMNS])
    for im in images:
        x, y, z, yaw = (float(v) for v in im.pose)
        writer.writerow(
            [
                repr(float(im.time_s)),
                repr(x),
                repr(y),
                repr(z),
                "0",
                "0",
                _degrees_text(yaw),
                im.camera,
                "1" if im.ok else "0",
                repr(float(im.speed_mps)),
                _degrees_text(float(im.yaw_rate_rps)),
            ]
        )
    return write_text(path, out.getvalue())


# -- a whole survey -------------------------------------------------------------------------------
@dataclass(frozen=True)
class SurveyFiles:
    """Where :func:`write_survey_log` wrote a survey: the point cloud and the poses file."""

    points: Path
    poses: Path


def write_survey_log(folder: str | Path, survey_log, points_format: str = "ply") -> SurveyFiles:
    """Write what a vehicle logged in a survey (:class:`replan.survey.SurveyLog`): its laser
    points as ``points.<points_format>`` and its images' poses as ``poses.csv``, both at the
    vehicle's estimate, as it logged them (the simulator's ground truth is not written).

    Parameters
    ----------
    folder : str or Path
        Created if missing.
    survey_log : SurveyLog
    points_format : str
        ``ply`` (lossless, the default), ``laz``, ``las`` (scale :data:`LAS_SCALE_M`),
        ``xyz`` or ``csv``.
    """
    fmt = points_format.lower().lstrip(".")
    if f".{fmt}" not in POINT_SUFFIXES:
        raise ValueError(
            f"points_format={points_format!r} is not a point cloud format here; use one of "
            f"{', '.join(s[1:] for s in POINT_SUFFIXES)}"
        )
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    points = write_points(folder / f"points.{fmt}", survey_log.points)
    poses = write_poses(folder / "poses.csv", list(survey_log.images))
    return SurveyFiles(points, poses)
