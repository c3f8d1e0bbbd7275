"""Ground-truth terrains: the `Terrain` type, builders from files and heightmaps, and the registry
of named benchmark terrains (defined in :mod:`replan.benchmark_terrains`, which imports this
module; they are registered here by import path, so this module does not import that one)."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from replan.mesh import Mesh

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
    """

    name: str
    mesh: Mesh
    bounds_xy_m: tuple[float, float, float, float]
    description: str = ""

    def __post_init__(self) -> None:
        b = tuple(float(x) for x in self.bounds_xy_m)
        if len(b) != 4 or not np.isfinite(b).all() or not (b[0] < b[1] and b[2] < b[3]):
            raise ValueError(
                f"terrain {self.name!r}: bounds_xy_m must be (x_min, x_max, y_min, y_max) "
                f"with min < max; got {self.bounds_xy_m}"
            )
        object.__setattr__(self, "bounds_xy_m", b)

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


def from_file(path: str | Path, name: str | None = None, description: str = "") -> Terrain:
    """A terrain from a mesh file that trimesh reads (STL, OBJ, PLY, ...).

    Degenerate faces are dropped; the imaging area is the mesh's horizontal bounding box.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no terrain file at {path}")
    tm = trimesh.load(path, force="mesh", process=False)
    if not isinstance(tm, trimesh.Trimesh) or len(tm.faces) == 0:
        raise ValueError(f"{path} holds no triangle mesh")
    mesh = Mesh.from_trimesh(tm)
    if mesh.degenerate.any():
        mesh = mesh.without_faces(mesh.degenerate)
    b = mesh.bounds
    return Terrain(name or path.stem, mesh, (b[0, 0], b[1, 0], b[0, 1], b[1, 1]), description)


#: name -> ``"module:function"`` of its builder ``builder(seed) -> Terrain`` (imported when the
#: terrain is first built), or the builder itself. By import path, so that this module does not
#: import :mod:`replan.benchmark_terrains` (which imports :class:`Terrain` from here).
_BUILDERS: dict[str, str | Callable[[int], Terrain]] = {
    "tank": "replan.benchmark_terrains:build_tank",
    "rough": "replan.benchmark_terrains:build_rough",
    "vents": "replan.benchmark_terrains:build_vents",
    "canyon": "replan.benchmark_terrains:build_canyon",
    "topobathy": "replan.benchmark_terrains:build_topobathy",
}


def register(name: str) -> Callable[[Callable[[int], Terrain]], Callable[[int], Terrain]]:
    """Decorator: register ``builder(seed) -> Terrain`` under ``name``."""

    def decorate(builder: Callable[[int], Terrain]) -> Callable[[int], Terrain]:
        if name in _BUILDERS:
            raise ValueError(f"a terrain called {name!r} is registered already")
        _BUILDERS[name] = builder
        return builder

    return decorate


def _builder(name: str) -> Callable[[int], Terrain]:
    target = _BUILDERS[name]
    if isinstance(target, str):
        module, function = target.split(":")
        target = getattr(importlib.import_module(module), function)
    return target


def available() -> list[str]:
    """Names of the registered benchmark terrains, in registration order."""
    return list(_BUILDERS)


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
