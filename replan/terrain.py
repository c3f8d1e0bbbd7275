"""Ground-truth terrains: the `Terrain` type, builders from files and heightmaps, and the registry
of named benchmark terrains (defined in :mod:`replan.benchmark_terrains`, which imports this
module; they are registered here by import path, so this module does not import that one)."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from replan.mesh import Mesh
from replan.validation import read_mesh_file
from replan.vehicle import Limits, Vehicle

__all__ = [
    "Terrain",
    "from_heightmap",
    "heightmap_mesh",
    "from_file",
    "register",
    "available",
    "load",
]


@dataclass(frozen=True, eq=False)
class Terrain:
    """A seafloor to be imaged: its true surface and where a survey of it may go.

    Parameters
    ----------
    name : str
    mesh : Mesh
        The ground-truth surface, normals pointing up/outward into the water.
    bounds_xy_m : (4,) float64
        x_min, x_max, y_min, y_max of the area to image, metres.
    description : str
    origin_m : (3,) float64
        Where the mesh's frame lies in the frame it came from (a file's, e.g. UTM): a position
        there is ``origin_m`` plus the position here. Zero unless :func:`from_file` re-centred
        the mesh.
    """

    name: str
    mesh: Mesh
    bounds_xy_m: tuple[float, float, float, float]
    description: str = ""
    origin_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        b = tuple(float(x) for x in self.bounds_xy_m)
        if len(b) != 4 or not np.isfinite(b).all() or not (b[0] < b[1] and b[2] < b[3]):
            raise ValueError(
                f"terrain {self.name!r}: bounds_xy_m must be (x_min, x_max, y_min, y_max) "
                f"with min < max; got {self.bounds_xy_m}"
            )
        object.__setattr__(self, "bounds_xy_m", b)
        o = tuple(float(x) for x in self.origin_m)
        if len(o) != 3 or not np.isfinite(o).all():
            raise ValueError(f"terrain {self.name!r}: origin_m must be 3 finite numbers; got {o}")
        object.__setattr__(self, "origin_m", o)

    def to_source_frame(self, positions: np.ndarray) -> np.ndarray:
        """(n, 3) positions (or (n, 4) poses, yaw kept) in the frame the terrain came from."""
        p = np.array(positions, np.float64)
        p[..., :3] += self.origin_m
        return p

    def limits(self, vehicle: Vehicle) -> Limits:
        """Where ``vehicle`` may go here: this terrain's area with the vehicle's altitude window
        (:meth:`replan.vehicle.Limits.of`)."""
        return Limits.of(self.bounds_xy_m, vehicle)

    @property
    def water_depth_m(self) -> float:
        """Depth of the deepest point of the terrain below the surface (z = 0), metres."""
        return float(-self.mesh.bounds[0, 2])

    @property
    def extent_m(self) -> np.ndarray:
        """(3,) float64: size of the mesh's bounding box along x, y, z."""
        return self.mesh.bounds[1] - self.mesh.bounds[0]

    def surface_z(self, xy: np.ndarray) -> np.ndarray:
        """Height of the topmost surface above each horizontal position.

        Parameters
        ----------
        xy : (n, 2) float64

        Returns
        -------
        (n,) float64, NaN where no surface lies beneath.
        """
        xy = np.asarray(xy, np.float64).reshape(-1, 2)
        top = self.mesh.bounds[1, 2] + 1.0
        origins = np.column_stack([xy, np.full(len(xy), top)])
        _, dist = self.mesh.below(origins)
        return np.where(np.isfinite(dist), top - dist, np.nan)

    def altitude(self, positions: np.ndarray) -> np.ndarray:
        """Distance straight down from each position to the first surface, as a DVL measures it.

        Parameters
        ----------
        positions : (n, 3) float64

        Returns
        -------
        (n,) float64, inf where nothing lies beneath.
        """
        return self.mesh.below(positions)[1]


def heightmap_mesh(
    z: np.ndarray, spacing_m: float, origin: tuple[float, float] = (0.0, 0.0)
) -> Mesh:
    """Triangulate a regular grid of heights, two faces per cell, normals pointing up.

    Parameters
    ----------
    z : (ny, nx) float64
        Heights (z up): row j at y = y0 + j * spacing_m, column i at x = x0 + i * spacing_m.
    spacing_m : float
    origin : (x0, y0)

    Raises
    ------
    ValueError
        If z is not 2-D with at least 2 x 2 samples, holds NaN or inf, or the spacing is not
        positive.
    """
    z = np.asarray(z, np.float64)
    if z.ndim != 2 or min(z.shape) < 2:
        raise ValueError(f"a heightmap must be 2-D with at least 2 x 2 samples; got {z.shape}")
    bad = ~np.isfinite(z)
    if bad.any():
        j, i = np.argwhere(bad)[0]
        raise ValueError(
            f"heightmap has {int(bad.sum())} non-finite values (NaN or inf); "
            f"first at row {j}, column {i}"
        )
    if not (np.isfinite(spacing_m) and spacing_m > 0):
        raise ValueError(f"spacing_m must be positive; got {spacing_m}")
    ny, nx = z.shape
    xs = origin[0] + spacing_m * np.arange(nx)
    ys = origin[1] + spacing_m * np.arange(ny)
    gx, gy = np.meshgrid(xs, ys)
    vertices = np.column_stack([gx.ravel(), gy.ravel(), z.ravel()])
    idx = np.arange(ny * nx).reshape(ny, nx)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    faces = np.concatenate([np.column_stack([a, b, d]), np.column_stack([a, d, c])])
    return Mesh(vertices, faces)


def from_heightmap(
    z: np.ndarray,
    spacing_m: float,
    origin: tuple[float, float] = (0.0, 0.0),
    name: str = "heightmap",
    description: str = "",
) -> Terrain:
    """A terrain from a regular grid of heights (see :func:`heightmap_mesh`)."""
    mesh = heightmap_mesh(z, spacing_m, origin)
    b = mesh.bounds
    return Terrain(name, mesh, (b[0, 0], b[1, 0], b[0, 1], b[1, 1]), description)


#: :func:`from_file` re-centres a mesh with a coordinate farther than this from the origin.
RECENTRE_BEYOND_M = 10_000.0
#: :func:`from_file` rejects a file in which more than this fraction of the faces is degenerate.
MAX_DEGENERATE_FRACTION = 0.1


def from_file(path: str | Path, name: str | None = None, description: str = "") -> Terrain:
    """A terrain from a mesh file (STL, OBJ, PLY, ...; read by
    :func:`replan.validation.read_mesh_file`, which names the file and the problem if it is
    malformed).

    Degenerate faces are dropped (more than :data:`MAX_DEGENERATE_FRACTION` of them is an
    error); the imaging area is the mesh's horizontal bounding box. A mesh with coordinates
    beyond :data:`RECENTRE_BEYOND_M` (UTM, say) is re-centred: its bounding box's centre,
    rounded to the metre, becomes the origin; the terrain's ``origin_m`` keeps the offset
    (:meth:`Terrain.to_source_frame` maps results back) and its description says so.

    Raises
    ------
    FileNotFoundError
        If there is no file at ``path``.
    ValueError
        If the file is malformed (see :func:`replan.validation.read_mesh_file`) or mostly
        degenerate faces.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no terrain file at {path}")
    v, f = read_mesh_file(path)
    origin = np.zeros(3)
    far = np.abs(v).max(axis=0) > RECENTRE_BEYOND_M
    if far.any():
        origin = np.where(far, np.round(0.5 * (v.min(axis=0) + v.max(axis=0))), 0.0)
        v = v - origin
        note = (
            f"re-centred: the file's coordinates are these plus origin_m = "
            f"({origin[0]:.0f}, {origin[1]:.0f}, {origin[2]:.0f}) m"
        )
        description = f"{description}; {note}" if description else note
    mesh = Mesh(v, f)
    bad = mesh.degenerate
    if bad.mean() > MAX_DEGENERATE_FRACTION:
        raise ValueError(
            f"{path}: {int(bad.sum())} of {mesh.n_faces} faces are degenerate (area under "
            f"1e-9 m^2); more than {MAX_DEGENERATE_FRACTION:.0%} is not a usable surface"
        )
    if bad.any():
        mesh = mesh.without_faces(bad)
    b = mesh.bounds
    return Terrain(
        name or path.stem,
        mesh,
        (b[0, 0], b[1, 0], b[0, 1], b[1, 1]),
        description,
        tuple(origin),
    )


#: name -> ``"module:function"`` of its builder ``builder(seed) -> Terrain`` (imported when the
#: terrain is first built), or the builder itself. By import path, so that this module does not
#: import :mod:`replan.benchmark_terrains` (which imports :class:`Terrain` from here).
_BUILDERS: dict[str, str | Callable[[int], Terrain]] = {
    "tank": "replan.benchmark_terrains:build_tank",
    "rough": "replan.benchmark_terrains:build_rough",
    "vents": "replan.benchmark_terrains:build_vents",
    "canyon": "replan.benchmark_terrains:build_canyon",
    "topobathy": "replan.benchmark_terrains:build_topobathy",
    "field20": "replan.benchmark_terrains:build_field20",
    "field50": "replan.benchmark_terrains:build_field50",
    "field100": "replan.benchmark_terrains:build_field100",
    "field200": "replan.benchmark_terrains:build_field200",
}
#: The family of each registered benchmark terrain: ``tank`` (the tank's area, the default
#: set of the comparisons) or ``field`` (field sites of 20-200 m).
_FAMILIES: dict[str, str] = {
    **dict.fromkeys(("tank", "rough", "vents", "canyon", "topobathy"), "tank"),
    **dict.fromkeys(("field20", "field50", "field100", "field200"), "field"),
}


def register(
    name: str, family: str = "tank"
) -> Callable[[Callable[[int], Terrain]], Callable[[int], Terrain]]:
    """Decorator: register ``builder(seed) -> Terrain`` under ``name`` in ``family``."""

    def decorate(builder: Callable[[int], Terrain]) -> Callable[[int], Terrain]:
        if name in _BUILDERS:
            raise ValueError(f"a terrain called {name!r} is registered already")
        _BUILDERS[name] = builder
        _FAMILIES[name] = family
        return builder

    return decorate


def _builder(name: str) -> Callable[[int], Terrain]:
    target = _BUILDERS[name]
    if isinstance(target, str):
        module, function = target.split(":")
        target = getattr(importlib.import_module(module), function)
    return target


def available(family: str | None = None) -> list[str]:
    """Names of the registered benchmark terrains, in registration order; with ``family``
    (``tank`` or ``field``) only those of it (a terrain registered with :func:`register` is of
    the ``tank`` family unless it says otherwise).

    Raises
    ------
    KeyError
        For an unknown family.
    """
    if family is None:
        return list(_BUILDERS)
    known = sorted(set(_FAMILIES.values()))
    if family not in known:
        raise KeyError(f"unknown terrain family {family!r}; known: {', '.join(known)}")
    return [name for name in _BUILDERS if family_of(name) == family]


def family_of(name: str) -> str:
    """The family of a registered terrain (``tank`` or ``field``)."""
    if name not in _BUILDERS:
        raise KeyError(f"unknown terrain {name!r}; known terrains: {', '.join(_BUILDERS)}")
    return _FAMILIES.get(name, "tank")


def load(name: str, seed: int = 0) -> Terrain:
    """Build the named benchmark terrain; the same seed gives the same terrain.

    Raises
    ------
    KeyError
        If ``name`` is not registered (the message lists the known names).
    """
    if name not in _BUILDERS:
        raise KeyError(f"unknown terrain {name!r}; known terrains: {', '.join(_BUILDERS)}")
    return _builder(name)(int(seed))
