"""One validation layer for every parameter that enters from outside.

Modelled on scikit-learn's ``_param_validation`` (``Interval``, ``StrOptions``) and
``check_scalar``: each parameter is declared once, as a :class:`Constraint`, and one shared call
checks (and converts) them all::

    @dataclass(frozen=True)
    class Screening:
        min_cover: int = 15

        _constraints: ClassVar = {"min_cover": Integer(0, 100_000)}

        def __post_init__(self) -> None:
            validate(self)

A constraint both *checks* a Python value (:meth:`Constraint.check`: wrong type, out of range,
not finite) and *parses* text (:meth:`Constraint.parse`, for the command line's ``--param
name=value``: ``false``/``no``/``0``/``off`` are False, a number that does not parse names the
parameter), so a value given as text and one given in Python meet the same rule. Every failure
is a :class:`ParameterError` (a ``ValueError``) whose message names the owner, the parameter
and the value, and says what is allowed. Ranges have upper bounds where a larger value would
blow up memory or time.

Mesh files are read by :func:`read_mesh_file`: a malformed file (a truncated binary STL, a face
that refers to a vertex that does not exist, coordinates too large for the single precision a
binary STL or PLY stores) is a ``ValueError`` naming the file and the problem.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import numbers
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "ParameterError",
    "Constraint",
    "Real",
    "Integer",
    "Boolean",
    "Options",
    "Text",
    "RealTuple",
    "Instance",
    "Pose",
    "Indices",
    "validate",
    "check",
    "parse",
    "declared",
    "arg_type",
    "bool_word",
    "seed_arg",
    "SEED",
    "read_mesh_file",
    "check_ply_counts",
    "FLOAT32_RESOLUTION_FRACTION",
]

TRUE_WORDS = ("true", "yes", "1", "on")
FALSE_WORDS = ("false", "no", "0", "off")
NONE_WORDS = ("none", "null")


class ParameterError(ValueError):
    """A parameter of the wrong type or out of its declared range.

    Attributes
    ----------
    name : str
        The parameter.
    value : object
        What was given (the text, when parsing).
    expected : str
        What the parameter must be (``"a number in (0, 50]"``).
    owner : str or None
        Whose parameter it is (a class, a planner, a command-line option).
    """

    def __init__(self, name: str, value: Any, expected: str, owner: str | None = None):
        self.name, self.value, self.expected, self.owner = name, value, expected, owner
        prefix = f"{owner}: " if owner else ""
        super().__init__(f"{prefix}{name}={_show(value)} must be {expected}")

    def __reduce__(self):  # picklable (a worker process raises it to the parent)
        return type(self), (self.name, self.value, self.expected, self.owner)


class _Invalid(Exception):
    """Raised by a constraint's own checks; :func:`check` turns it into a ParameterError."""


def _show(value: Any) -> str:
    """A short repr: numpy scalars as Python ones, arrays by shape and their first values."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, np.ndarray):
        head = np.array2string(value.ravel()[:6], separator=", ", threshold=6)
        return f"array of shape {value.shape} {head}{' ...' if value.size > 6 else ''}"
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _number(x: float) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


# -- constraints ----------------------------------------------------------------------------------


class Constraint:
    """What one parameter may be. Subclasses define ``_check`` (a value, converted, or
    ``_Invalid``), ``_parse`` (text to a value, or ``_Invalid``) and ``describe``."""

    none: bool = False

    def check(self, value: Any) -> Any:
        """``value`` converted (a tuple for a list, an int for 2.0); ``_Invalid`` if bad."""
        if value is None:
            if self.none:
                return None
            raise _Invalid
        return self._check(value)

    def parse(self, text: str) -> Any:
        """The value ``text`` stands for (then checked); ``_Invalid`` if it stands for none."""
        text = text.strip()
        if self.none and text.lower() in NONE_WORDS:
            return None
        return self.check(self._parse(text))

    def describe(self) -> str:
        text = self._describe()
        return f"None or {text}" if self.none else text

    def _check(self, value: Any) -> Any:  # pragma: no cover - abstract
        raise NotImplementedError

    def _parse(self, text: str) -> Any:
        return text

    def _describe(self) -> str:  # pragma: no cover - abstract
        raise NotImplementedError


class Real(Constraint):
    """A finite real number in an interval (``closed``: which ends belong to it: ``"both"``,
    ``"left"``, ``"right"`` or ``"neither"``). Booleans and strings are not numbers."""

    def __init__(
        self,
        low: float = -math.inf,
        high: float = math.inf,
        closed: str = "both",
        none: bool = False,
    ):
        if closed not in ("both", "left", "right", "neither"):
            raise ValueError(f"closed must be both, left, right or neither; got {closed!r}")
        self.low, self.high, self.closed, self.none = low, high, closed, none

    def _check(self, value: Any) -> float:
        if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
            raise _Invalid
        x = float(value)
        if not math.isfinite(x):
            raise _Invalid
        left = self.closed in ("both", "left")
        right = self.closed in ("both", "right")
        if (x < self.low or (x == self.low and not left)) or (
            x > self.high or (x == self.high and not right)
        ):
            raise _Invalid
        return x

    def _parse(self, text: str) -> float:
        try:
            return float(text)
        except ValueError:
            raise _Invalid from None

    def _describe(self) -> str:
        lo, hi = self.low, self.high
        if math.isinf(lo) and math.isinf(hi):
            return "a finite number"
        if math.isinf(hi):
            op = ">=" if self.closed in ("both", "left") else ">"
            return f"a finite number {op} {_number(lo)}"
        if math.isinf(lo):
            op = "<=" if self.closed in ("both", "right") else "<"
            return f"a finite number {op} {_number(hi)}"
        a = "[" if self.closed in ("both", "left") else "("
        b = "]" if self.closed in ("both", "right") else ")"
        return f"a number in {a}{_number(lo)}, {_number(hi)}{b}"


class Integer(Constraint):
    """An integer in ``[low, high]`` (either end may be None: unbounded). A float is accepted
    only if it is whole (2.0 becomes 2); booleans are not integers."""

    def __init__(self, low: int | None = None, high: int | None = None, none: bool = False):
        self.low, self.high, self.none = low, high, none

    def _check(self, value: Any) -> int:
        if isinstance(value, bool | np.bool_):
            raise _Invalid
        if isinstance(value, numbers.Integral):
            n = int(value)
        elif isinstance(value, numbers.Real) and math.isfinite(value) and float(value).is_integer():
            n = int(value)
        else:
            raise _Invalid
        if (self.low is not None and n < self.low) or (self.high is not None and n > self.high):
            raise _Invalid
        return n

    def _parse(self, text: str) -> int:
        try:
            return int(text)
        except ValueError:
            raise _Invalid from None

    def _describe(self) -> str:
        if self.low is None and self.high is None:
            return "an integer"
        if self.high is None:
            return f"an integer >= {self.low}"
        if self.low is None:
            return f"an integer <= {self.high}"
        return f"an integer in [{self.low}, {self.high}]"


def bool_word(text: str) -> bool | None:
    """The bool a word means (true/yes/1/on, false/no/0/off, any case, spaces around it
    ignored), or None if it means neither: the one reader of words as bools."""
    word = text.strip().lower()
    if word in TRUE_WORDS:
        return True
    if word in FALSE_WORDS:
        return False
    return None


class Boolean(Constraint):
    """True or False (numpy's too). As text: true/yes/1/on or false/no/0/off, any case; a
    string given in Python (``'no'``) is not a bool."""

    def _check(self, value: Any) -> bool:
        if isinstance(value, bool | np.bool_):
            return bool(value)
        raise _Invalid

    def _parse(self, text: str) -> bool:
        value = bool_word(text)
        if value is None:
            raise _Invalid
        return value

    def _describe(self) -> str:
        return "a bool (true/yes/1/on or false/no/0/off)"


class Options(Constraint):
    """One of a few strings (scikit-learn's ``StrOptions``)."""

    def __init__(self, *values: str, none: bool = False):
        self.values, self.none = tuple(values), none

    def _check(self, value: Any) -> str:
        if isinstance(value, str) and value in self.values:
            return value
        raise _Invalid

    def _describe(self) -> str:
        return "one of " + ", ".join(map(repr, self.values))


class Text(Constraint):
    """A non-empty string (a name)."""

    def __init__(self, none: bool = False):
        self.none = none

    def _check(self, value: Any) -> str:
        if isinstance(value, str | np.str_) and str(value).strip():
            return str(value)
        raise _Invalid

    def _describe(self) -> str:
        return "a non-empty string"


class RealTuple(Constraint):
    """A tuple of ``min_len``..``max_len`` numbers, each meeting ``item`` (a list becomes a
    tuple). As text: comma-separated, brackets optional (``1.5,2`` or ``(1.5, 2)``)."""

    def __init__(self, item: Real, min_len: int = 1, max_len: int = 64, none: bool = False):
        self.item, self.min_len, self.max_len, self.none = item, min_len, max_len, none

    def _check(self, value: Any) -> tuple[float, ...]:
        if isinstance(value, str | bytes) or np.ndim(value) != 1:
            raise _Invalid
        out = tuple(self.item.check(v) for v in value)
        if not self.min_len <= len(out) <= self.max_len:
            raise _Invalid
        return out

    def _parse(self, text: str) -> tuple[float, ...]:
        inner = text.strip().strip("()[]").strip()
        if not inner:
            return ()
        return tuple(self.item._parse(part.strip()) for part in inner.split(",") if part.strip())

    def _describe(self) -> str:
        return f"{self.min_len} to {self.max_len} numbers, each {self.item.describe()}"


class Instance(Constraint):
    """An instance of a type; a type may be named ``"module:Class"`` (imported when checked,
    for types whose module would be a circular or costly import)."""

    def __init__(self, *types: type | str, none: bool = False):
        self.types, self.none = types, none

    def _resolved(self) -> tuple[type, ...]:
        out = []
        for t in self.types:
            if isinstance(t, str):
                module, name = t.split(":")
                t = getattr(importlib.import_module(module), name)
            out.append(t)
        return tuple(out)

    def _check(self, value: Any) -> Any:
        if isinstance(value, self._resolved()):
            return value
        raise _Invalid

    def _describe(self) -> str:
        names = [t.split(":")[1] if isinstance(t, str) else t.__name__ for t in self.types]
        return "a " + " or a ".join(names)

    def parse(self, text: str) -> Any:
        raise _Invalid  # not settable from text


class Pose(Constraint):
    """One pose x, y, z, yaw: four finite numbers, shape (4,) or (1, 4); a read-only (4,)
    float64 array. More poses than one are an error, not the first of them."""

    def _check(self, value: Any) -> np.ndarray:
        try:
            p = np.array(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise _Invalid from None
        if p.shape not in ((4,), (1, 4)) or not np.isfinite(p).all():
            raise _Invalid
        p = p.reshape(4)
        p.setflags(write=False)
        return p

    def _describe(self) -> str:
        return "one pose (x, y, z, yaw): 4 finite numbers, shape (4,)"


class Indices(Constraint):
    """A 1-D array of whole non-negative numbers below ``high`` (None: no upper bound known);
    a read-only int64 array. 1.7 is not an index (it is not rounded)."""

    def __init__(self, high: int | None = None, none: bool = False):
        self.high, self.none = high, none

    def _check(self, value: Any) -> np.ndarray:
        try:
            a = np.asarray(value)
        except (TypeError, ValueError):
            raise _Invalid from None
        if a.dtype == bool or a.ndim > 1:
            raise _Invalid
        a = a.reshape(-1)
        if a.size == 0:
            out = np.zeros(0, np.int64)
        elif np.issubdtype(a.dtype, np.integer):
            out = a.astype(np.int64)
        elif np.issubdtype(a.dtype, np.floating):
            if not (np.isfinite(a).all() and (a == np.round(a)).all()) or np.abs(a).max() >= 2**62:
                raise _Invalid
            out = a.astype(np.int64)
        else:
            raise _Invalid
        if out.size and (out.min() < 0 or (self.high is not None and out.max() >= self.high)):
            raise _Invalid
        out.setflags(write=False)
        return out

    def _describe(self) -> str:
        top = f" below {self.high}" if self.high is not None else ""
        return f"a 1-D array of whole non-negative indices{top}"


# -- checking ------------------------------------------------------------------------------------

#: Declarations given to :func:`validate` explicitly, by class (see :func:`declared`).
_DECLARED: dict[type, Mapping[str, Constraint]] = {}


def check(name: str, value: Any, constraint: Constraint, owner: str | None = None) -> Any:
    """``value`` checked against ``constraint`` and converted (scikit-learn's
    ``check_scalar``). Raises :class:`ParameterError` naming ``owner``, ``name`` and ``value``."""
    try:
        return constraint.check(value)
    except _Invalid:
        raise ParameterError(name, value, constraint.describe(), owner) from None


def parse(name: str, text: str, constraint: Constraint, owner: str | None = None) -> Any:
    """The value ``text`` stands for under ``constraint`` (the command line's parser).
    Raises :class:`ParameterError` naming ``owner``, ``name`` and the text."""
    try:
        return constraint.parse(text)
    except _Invalid:
        raise ParameterError(name, text, constraint.describe(), owner) from None


def validate(obj: Any, constraints: Mapping[str, Constraint] | None = None) -> None:
    """Check every field of the dataclass ``obj`` against its declaration and store the
    converted values (``object.__setattr__``: works on frozen dataclasses).

    ``constraints`` defaults to the class's ``_constraints``; given explicitly, it is also
    recorded as the class's declaration (for :func:`declared`). Every init field must be
    declared: an undeclared one is a ``TypeError`` (a programming error, not a user's).

    Raises
    ------
    ParameterError
        For the first field whose value its constraint rejects.
    """
    cls = type(obj)
    if constraints is None:
        constraints = getattr(cls, "_constraints", None)
        if constraints is None:
            raise TypeError(f"{cls.__name__} declares no _constraints")
    else:
        _DECLARED[cls] = constraints
    fields = [f.name for f in dataclasses.fields(obj) if f.init]
    missing = [name for name in fields if name not in constraints]
    if missing:
        raise TypeError(f"{cls.__name__}: no constraint declared for {', '.join(missing)}")
    for name in fields:
        value = getattr(obj, name)
        converted = check(name, value, constraints[name], cls.__name__)
        if converted is not value:
            object.__setattr__(obj, name, converted)


def declared(cls: type | Any) -> Mapping[str, Constraint]:
    """The declared constraints of a class (or an instance's class): its ``_constraints``, or
    those its instances were validated with; empty if none."""
    if not isinstance(cls, type):
        cls = type(cls)
    found = getattr(cls, "_constraints", None)
    if isinstance(found, Mapping):
        return found
    return _DECLARED.get(cls, {})


def arg_type(constraint: Constraint, name: str) -> Callable[[str], Any]:
    """An argparse ``type=`` that parses with ``constraint``: a bad value is argparse's usage
    error (exit 2) with the constraint's message."""
    import argparse

    def convert(text: str) -> Any:
        try:
            return parse(name, text, constraint)
        except ParameterError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    convert.__name__ = name  # argparse names the type in its message
    return convert


#: A random seed: what numpy's generators take.
SEED = Integer(0, 2**32 - 1)


def seed_arg(name: str = "seed") -> Callable[[str], Any]:
    """An argparse ``type=`` for a seed option called ``name`` (:data:`SEED`)."""
    return arg_type(SEED, name)


# -- mesh files ----------------------------------------------------------------------------------

#: A file's coordinates stored in single precision must resolve at least this fraction of its
#: median edge length, or the file is rejected (the precision was lost before it was read).
FLOAT32_RESOLUTION_FRACTION = 0.01

_MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off", ".glb", ".gltf")


def ply_announced(path: Path) -> dict[str, int]:
    """The element counts a PLY file's header announces (``{"vertex": n, "face": m}``); empty
    if it has no PLY header."""
    counts: dict[str, int] = {}
    with open(path, "rb") as handle:
        if handle.readline().strip() != b"ply":
            return counts
        for _ in range(10_000):  # a header is a few dozen lines
            line = handle.readline()
            if not line or line.strip() == b"end_header":
                break
            words = line.split()
            if len(words) == 3 and words[0] == b"element" and words[2].isdigit():
                counts[words[1].decode("ascii", "replace")] = int(words[2])
    return counts


def check_ply_counts(path: Path, found: Mapping[str, int]) -> None:
    """``ValueError`` if a PLY file holds fewer elements than its header announces (a file
    cut off while being written or copied: read as it is, part of the site is missing)."""
    announced = ply_announced(path)
    for element, n in found.items():
        if element in announced and n < announced[element]:
            raise ValueError(
                f"{path}: its header announces {announced[element]} {element} elements but the "
                f"file holds {n} (cut off while being written or copied?)"
            )


def read_mesh_file(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) float64 and faces (F, 3) int64 of a triangle mesh file (trimesh reads
    it, unprocessed).

    Raises
    ------
    FileNotFoundError
        If there is no file at ``path``.
    ValueError
        Naming the file and the problem: an unknown type, a truncated or malformed file, no
        triangles, a face index out of range, non-finite vertices, or coordinates so far from
        the origin that the single precision (float32) the file stores (binary STL, PLY
        ``float``) cannot resolve its edges (re-centre the mesh before exporting it).
    """
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no mesh file at {path}")
    suffix = path.suffix.lower()
    if suffix not in _MESH_SUFFIXES:
        raise ValueError(
            f"{path}: unsupported mesh file type {suffix!r}; use {', '.join(_MESH_SUFFIXES)}"
        )
    if path.stat().st_size == 0:
        raise ValueError(f"{path}: the file is empty")
    if suffix == ".stl":
        _check_stl_size(path)
    try:
        tm = trimesh.load(path, force="mesh", process=False)
    except (MemoryError, KeyboardInterrupt):
        raise
    except Exception as exc:  # noqa: BLE001 - any parser failure is a malformed file
        raise ValueError(f"{path}: not a readable {suffix[1:].upper()} mesh ({_why(exc)})") from exc
    if not isinstance(tm, trimesh.Trimesh) or len(tm.faces) == 0:
        raise ValueError(f"{path}: holds no triangle mesh")
    v = np.asarray(tm.vertices, np.float64)
    f = np.asarray(tm.faces)
    if suffix == ".ply":
        check_ply_counts(path, {"vertex": len(v), "face": len(f)})
    if f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"{path}: faces must be triangles; got shape {f.shape}")
    if f.min() < 0 or f.max() >= len(v):
        bad = int(f.min()) if f.min() < 0 else int(f.max())
        raise ValueError(
            f"{path}: a face refers to vertex {bad}, but the file has {len(v)} vertices"
        )
    bad_v = ~np.isfinite(v).all(axis=1)
    if bad_v.any():
        raise ValueError(
            f"{path}: {int(bad_v.sum())} vertices are not finite; first is vertex "
            f"{int(np.flatnonzero(bad_v)[0])}"
        )
    _check_precision(path, v, f.astype(np.int64))
    return v, f.astype(np.int64)


def _why(exc: BaseException) -> str:
    if isinstance(exc, IndexError):
        return f"a face refers to a vertex that does not exist: {exc}"
    if isinstance(exc, ImportError):
        return f"its text could not be decoded, it may be truncated or binary: {exc}"
    return f"{type(exc).__name__}: {exc}"


def _check_stl_size(path: Path) -> None:
    """A binary STL is 84 bytes plus 50 per triangle (the count is in the header); a file that
    is neither that nor ASCII (``solid`` ... ``facet``) is truncated or not an STL."""
    size = path.stat().st_size
    with path.open("rb") as fh:
        head = fh.read(1024)
    if size >= 84:
        n = int(np.frombuffer(head[80:84], "<u4")[0])
        if size == 84 + 50 * n:
            return
    text = head.lstrip().lower()
    if text.startswith(b"solid") and (b"facet" in text or size < 1024):
        return  # ASCII (trimesh reads it; a broken one fails there)
    if size >= 84:
        raise ValueError(
            f"{path}: truncated or malformed binary STL: its header says {n} triangles "
            f"({84 + 50 * n} bytes) but the file has {size} bytes"
        )
    raise ValueError(f"{path}: not an STL file ({size} bytes, no 'solid' header)")


def _check_precision(path: Path, v: np.ndarray, f: np.ndarray) -> None:
    """Reject a mesh whose coordinates are single precision and too large to resolve it."""
    as32 = v.astype(np.float32)
    if not np.array_equal(as32.astype(np.float64), v):
        return  # double precision data: re-centred where it is used (see Terrain)
    reach = float(np.abs(v).max())
    quantum = float(np.spacing(np.float32(reach)))
    e = np.linalg.norm(v[f[:, [1, 2, 0]]] - v[f], axis=2).ravel()
    e = e[e > 0]
    median = float(np.median(e)) if e.size else 0.0
    if median == 0.0 or quantum > FLOAT32_RESOLUTION_FRACTION * median:
        t = v[f]
        area = 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)
        collapsed = int((area < 1e-9).sum())
        raise ValueError(
            f"{path}: coordinates reach {reach:.4g} m but are stored in single precision "
            f"(float32), which resolves only {quantum:.3g} m there, coarser than "
            f"{FLOAT32_RESOLUTION_FRACTION:.0%} of the median edge ({median:.3g} m); "
            f"{collapsed} of {len(f)} faces have collapsed. Re-centre the mesh near the origin "
            "before exporting it, or export double precision (OBJ, ASCII STL)"
        )
