"""Named benchmark terrains, each deterministic for a seed (see :func:`replan.terrain.load`).

Two families. The ``tank`` family images the tank's area (x 0-12 m, y -3.4-3.4 m) about 5 m deep,
with faces no more than 0.2 m along any edge: ``tank``, ``rough``, ``vents``, ``canyon``,
``topobathy`` (registered in that order, by import path, in :mod:`replan.terrain`). The
``field`` family (``field20``, ``field50``, ``field100``, ``field200``: squares of that side,
metres) is real GEBCO bathymetry with rocks and chimneys on it, faces no more than 0.4 m along
an edge (:func:`build_field`). Every terrain has no degenerate face, normals pointing into the
water, and parts a downward camera cannot see (vertical walls, steep flanks, overhangs).

Each is one surface, open only at the rim of the imaging area. Objects standing on a heightmap
floor (rocks, chimneys) are not left intersecting it: the floor gets a hole under each one and
the hole's rim is triangulated to the object's foot, which lies on the floor. So no face hides
inside another part (it would never be seen and would only dilute a coverage ratio), and a ray
leaving any face along its normal first meets the surface, if at all, from the water side.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from scipy.interpolate import RectBivariateSpline, RegularGridInterpolator

from replan.mesh import Mesh
from replan.terrain import Terrain
from replan.validation import read_mesh_file

__all__ = [
    "TankSpec",
    "TANK_SPEC",
    "Footprint",
    "MAX_EDGE_M",
    "GRID_SPACING_M",
    "TANK_BOUNDS_XY_M",
    "tank_target_footprints",
    "tank_target1_profile_xz",
    "load_shared_terrain",
]


@dataclass(frozen=True)
class TankSpec:
    """The tank experiment's scene (section VI, Table III), reconstructed from the paper's text.

    Assumptions (the paper's Figs. 8 and 9, which show the targets, are not available as text):
    the floor is flat at 4.95 m depth ("vertical distance from floor 495 cm"); both targets
    are prisms whose long axis runs along y, centred on y = 0. Target 1's cross-section in the
    x-z plane is: a vertical front wall of height b = 1.00 m (facing -x), a flat top
    ``target1_top_m`` deep, a face inclined at theta = 60 deg to the floor whose slant length is
    c = 0.91 m, and a vertical back wall from the slope's foot down to the floor. Its length
    along y is a = 2.05 m. Target 2 is a box of the same length beside target 1, across a
    0.31 m gap along x.
    """

    floor_z_m: float = -4.95
    length_a_m: float = 2.05
    height_b_m: float = 1.00
    slope_c_m: float = 0.91
    slope_theta_deg: float = 60.0
    gap_m: float = 0.31
    target1_x0_m: float = 5.0
    target1_top_m: float = 0.50
    target2_depth_m: float = 0.60
    target2_height_m: float = 0.60
    tank_x_m: tuple[float, float] = (0.0, 12.0)
    tank_y_m: tuple[float, float] = (-3.4, 3.4)


TANK_SPEC = TankSpec()

#: The longest edge any benchmark terrain may have, metres.
MAX_EDGE_M = 0.2
#: Sample spacing of the heightmap floors and structured patches, metres; a cell's diagonal
#: (0.14 m) leaves room for some slope before an edge exceeds :data:`MAX_EDGE_M`.
GRID_SPACING_M = 0.1
#: The imaging area of every benchmark terrain: x_min, x_max, y_min, y_max (the tank's limits).
TANK_BOUNDS_XY_M = (0.0, 12.0, -3.4, 3.4)


@dataclass(frozen=True)
class Footprint:
    """A horizontal axis-aligned rectangle, metres."""

    x_min_m: float
    x_max_m: float
    y_min_m: float
    y_max_m: float

    def contains(self, xy: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
        """(n,) bool: whether each of the (n, 2) points lies within the rectangle grown by
        ``margin_m``."""
        p = np.asarray(xy, np.float64).reshape(-1, 2)
        return (
            (p[:, 0] >= self.x_min_m - margin_m)
            & (p[:, 0] <= self.x_max_m + margin_m)
            & (p[:, 1] >= self.y_min_m - margin_m)
            & (p[:, 1] <= self.y_max_m + margin_m)
        )


# -- the tank ---------------------------------------------------------------------------------


def tank_target1_profile_xz(spec: TankSpec = TANK_SPEC) -> np.ndarray:
    """Target 1's cross-section in the x-z plane, from the front wall's foot round to the back
    wall's foot.

    Returns
    -------
    (6, 2) float64: (x, z) of the front foot, front top, far end of the flat top, foot of the
    inclined face, and the back wall's foot, then the front foot again (a closed polygon).
    """
    theta = np.deg2rad(spec.slope_theta_deg)
    x0, z0 = spec.target1_x0_m, spec.floor_z_m
    z_top = z0 + spec.height_b_m
    x_top_end = x0 + spec.target1_top_m
    x_slope_foot = x_top_end + spec.slope_c_m * np.cos(theta)
    z_slope_foot = z_top - spec.slope_c_m * np.sin(theta)
    if z_slope_foot <= z0:
        raise ValueError(
            f"tank spec: the inclined face (c={spec.slope_c_m} m at {spec.slope_theta_deg} deg) "
            f"drops below the floor from height b={spec.height_b_m} m"
        )
    return np.array(
        [
            [x0, z0],
            [x0, z_top],
            [x_top_end, z_top],
            [x_slope_foot, z_slope_foot],
            [x_slope_foot, z0],
            [x0, z0],
        ]
    )


def tank_target_footprints(spec: TankSpec = TANK_SPEC) -> tuple[Footprint, Footprint]:
    """The horizontal footprints of target 1 and target 2 (both centred on y = 0).

    With the default :data:`TANK_SPEC`: target 1 spans x 5.000-5.955 m, target 2 x 6.265-6.865 m,
    both y -1.025-1.025 m.
    """
    profile = tank_target1_profile_xz(spec)
    half = 0.5 * spec.length_a_m
    x1_end = float(profile[3, 0])
    x2_start = x1_end + spec.gap_m
    return (
        Footprint(spec.target1_x0_m, x1_end, -half, half),
        Footprint(x2_start, x2_start + spec.target2_depth_m, -half, half),
    )


def _count(length_m: float, spacing_m: float = GRID_SPACING_M) -> int:
    return max(1, int(np.ceil(length_m / spacing_m - 1e-9)))


def _grid_faces(shape: tuple[int, int]) -> np.ndarray:
    """Two triangles per cell of an (nu, nv) vertex grid numbered row-major."""
    nu, nv = shape
    idx = np.arange(nu * nv).reshape(nu, nv)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    return np.concatenate([np.column_stack([a, b, d]), np.column_stack([a, d, c])])


def _orient(vertices: np.ndarray, faces: np.ndarray, outward: np.ndarray) -> np.ndarray:
    """Reverse the faces whose normal points against ``outward`` ((3,) or (F, 3))."""
    t = vertices[faces]
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    flip = np.einsum("ij,ij->i", n, np.broadcast_to(outward, n.shape)) < 0
    faces = faces.copy()
    faces[flip] = faces[flip][:, ::-1]
    return faces


class _PatchSet:
    """Grid patches whose shared borders are sampled identically, welded into one mesh."""

    def __init__(self) -> None:
        self._vertices: list[np.ndarray] = []
        self._faces: list[np.ndarray] = []
        self._n = 0

    def add(self, grid: np.ndarray, outward: np.ndarray) -> None:
        """Add a (nu, nv, 3) grid of vertices; ``outward`` (3,) says which side is water."""
        nu, nv, _ = grid.shape
        v = grid.reshape(-1, 3)
        f = _orient(v, _grid_faces((nu, nv)), np.asarray(outward, np.float64))
        self._vertices.append(v)
        self._faces.append(f + self._n)
        self._n += len(v)

    def mesh(self, decimals: int = 7) -> Mesh:
        """The welded mesh: vertices equal to ``decimals`` places become one."""
        v = np.concatenate(self._vertices)
        f = np.concatenate(self._faces)
        _, first, inverse = np.unique(
            np.round(v, decimals), axis=0, return_index=True, return_inverse=True
        )
        return Mesh(v[first], inverse.ravel()[f])


def _tank_mesh(spec: TankSpec, spacing_m: float = GRID_SPACING_M) -> Mesh:
    profile = tank_target1_profile_xz(spec)
    fp1, fp2 = tank_target_footprints(spec)
    z0 = spec.floor_z_m
    z1 = float(profile[1, 1])
    z_slope_foot = float(profile[3, 1])
    z2 = z0 + spec.target2_height_m
    xs = [spec.tank_x_m[0], fp1.x_min_m, float(profile[2, 0]), fp1.x_max_m]
    xs += [fp2.x_min_m, fp2.x_max_m, spec.tank_x_m[1]]
    ys = [spec.tank_y_m[0], fp1.y_min_m, fp1.y_max_m, spec.tank_y_m[1]]
    # top height at the left and right end of each x interval of the middle (target) band
    tops = [(z0, z0), (z1, z1), (z1, z_slope_foot), (z0, z0), (z2, z2), (z0, z0)]
    slant = [np.hypot(xs[i + 1] - xs[i], tops[i][1] - tops[i][0]) for i in range(6)]
    nx = [_count(s, spacing_m) for s in slant]
    ny = [_count(ys[j + 1] - ys[j], spacing_m) for j in range(3)]
    # one vertical count per target, so the side walls meet the end walls vertex for vertex
    nz = {1: _count(spec.height_b_m, spacing_m), 2: _count(spec.target2_height_m, spacing_m)}
    target_of = {1: 1, 2: 1, 4: 2}
    up = np.array([0.0, 0.0, 1.0])
    patches = _PatchSet()
    for i in range(6):
        gx = np.linspace(xs[i], xs[i + 1], nx[i] + 1)
        for j in range(3):
            gy = np.linspace(ys[j], ys[j + 1], ny[j] + 1)
            zl, zr = tops[i] if j == 1 else (z0, z0)
            gz = np.interp(gx, [xs[i], xs[i + 1]], [zl, zr])
            x2, y2 = np.meshgrid(gx, gy, indexing="ij")
            patches.add(np.stack([x2, y2, np.broadcast_to(gz[:, None], x2.shape)], -1), up)
        if i in target_of:
            n_up = nz[target_of[i]]
            t = np.linspace(0.0, 1.0, n_up + 1)
            gz = np.interp(gx, [xs[i], xs[i + 1]], list(tops[i]))
            for y, sign in ((ys[1], -1.0), (ys[2], 1.0)):
                x2 = np.broadcast_to(gx[:, None], (len(gx), len(t)))
                z2d = z0 + (gz[:, None] - z0) * t[None, :]
                side = np.stack([x2, np.full(x2.shape, y), z2d], -1)
                patches.add(side, np.array([0.0, sign, 0.0]))
    gy = np.linspace(ys[1], ys[2], ny[1] + 1)
    # the end walls: where the middle band's height jumps between neighbouring x intervals
    for k in range(1, 6):
        z_left, z_right = tops[k - 1][1], tops[k][0]
        if np.isclose(z_left, z_right):
            continue
        target = target_of.get(k, target_of.get(k - 1))
        t = np.linspace(0.0, 1.0, nz[target] + 1)
        lo, hi = min(z_left, z_right), max(z_left, z_right)
        y2 = np.broadcast_to(gy[:, None], (len(gy), len(t)))
        z2d = np.broadcast_to(lo + (hi - lo) * t[None, :], y2.shape)
        wall = np.stack([np.full(y2.shape, xs[k]), y2, z2d], -1)
        patches.add(wall, np.array([-1.0 if z_right > z_left else 1.0, 0.0, 0.0]))
    return patches.mesh()


def build_tank(seed: int = 0) -> Terrain:
    """The paper's tank experiment (section VI, Table III), as :class:`TankSpec` describes it.

    One connected surface: the flat floor at 4.95 m depth with the targets' footprints cut out,
    the targets' walls welded to it vertex for vertex (open only at the floor's rim). The seed
    is ignored: the tank is the same for every seed.
    """
    del seed  # the tank is fixed; the argument is kept for the registry's signature
    spec = TANK_SPEC
    fp1, fp2 = tank_target_footprints(spec)
    description = (
        "Tank experiment (section VI): flat floor at 4.95 m depth, target 1 (2.05 m long, "
        "1.00 m vertical front wall, 60 deg face of 0.91 m) and target 2 (a box) across a "
        f"0.31 m gap; targets at x {fp1.x_min_m:.3f}-{fp1.x_max_m:.3f} and "
        f"{fp2.x_min_m:.3f}-{fp2.x_max_m:.3f} m. Same for every seed."
    )
    return Terrain("tank", _tank_mesh(spec), TANK_BOUNDS_XY_M, description)


# -- shared pieces for the random terrains ------------------------------------------------------


def _tank_grid(spacing_m: float = GRID_SPACING_M) -> tuple[np.ndarray, np.ndarray]:
    x0, x1, y0, y1 = TANK_BOUNDS_XY_M
    return (
        np.linspace(x0, x1, _count(x1 - x0, spacing_m) + 1),
        np.linspace(y0, y1, _count(y1 - y0, spacing_m) + 1),
    )


def _fbm(
    shape: tuple[int, int],
    spacing_m: float,
    rng: np.random.Generator,
    rms_m: float,
    hurst: float = 0.75,
    min_wavelength_m: float = 0.6,
) -> np.ndarray:
    """Fractional Brownian surface by spectral synthesis, (ny, nx) with the given rms height.

    The grid is padded to twice its size before the inverse FFT so opposite edges do not match;
    wavelengths shorter than ``min_wavelength_m`` are cut so slopes stay finite at the grid scale.
    """
    ny, nx = shape
    py, px = 2 * ny, 2 * nx
    ky = np.fft.fftfreq(py, d=spacing_m)
    kx = np.fft.rfftfreq(px, d=spacing_m)
    k = np.hypot(ky[:, None], kx[None, :])
    with np.errstate(divide="ignore"):
        amplitude = np.where(k > 0, k ** -(hurst + 1.0), 0.0)
    amplitude *= np.exp(-((k * min_wavelength_m) ** 4))
    spectrum = amplitude * (rng.normal(size=k.shape) + 1j * rng.normal(size=k.shape))
    z = np.fft.irfft2(spectrum, s=(py, px))[:ny, :nx]
    z -= z.mean()
    return z * (rms_m / z.std())


def _heightmap(xs: np.ndarray, ys: np.ndarray, z: np.ndarray) -> Mesh:
    """A floor over the grid (z is (ny, nx)), normals up, refined where slopes lengthen edges."""
    x2, y2 = np.meshgrid(xs, ys)
    v = np.column_stack([x2.ravel(), y2.ravel(), z.ravel()])
    f = _orient(v, _grid_faces(z.shape), np.array([0.0, 0.0, 1.0]))
    return Mesh(v, f).subdivided(MAX_EDGE_M)


@dataclass(frozen=True)
class _Floor:
    """A regular heightmap (z is (ny, nx) over xs, ys) triangulated as :func:`_grid_faces` does."""

    xs: np.ndarray
    ys: np.ndarray
    z: np.ndarray

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Height of the triangulated floor at each point (exact on its faces)."""
        h = self.xs[1] - self.xs[0]
        x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
        i = np.clip(np.floor((x - self.xs[0]) / h).astype(int), 0, len(self.xs) - 2)
        j = np.clip(np.floor((y - self.ys[0]) / h).astype(int), 0, len(self.ys) - 2)
        u, v = (x - self.xs[i]) / h, (y - self.ys[j]) / h
        za, zb = self.z[j, i], self.z[j, i + 1]
        zc, zd = self.z[j + 1, i], self.z[j + 1, i + 1]
        # cell (a, b, d) below its diagonal a-d, (a, d, c) above it
        return np.where(
            u >= v, za + u * (zb - za) + v * (zd - zb), za + v * (zc - za) + u * (zd - zc)
        )


@dataclass(frozen=True)
class _Standing:
    """An object standing on the floor: a surface open at its foot, normals outward.

    ``base`` (n,) indexes the vertices of the foot's rim, which lie on the floor, in
    counter-clockwise order seen from above.
    """

    vertices: np.ndarray
    faces: np.ndarray
    base: np.ndarray


def _outward(vertices: np.ndarray, faces: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """``faces``, all reversed if on the whole they face towards ``centre`` (3,)."""
    t = vertices[faces]
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    return faces if np.einsum("ij,ij->", n, t.mean(axis=1) - centre) > 0 else faces[:, ::-1]


def _ring_faces(rows: np.ndarray) -> np.ndarray:
    """Faces joining consecutive closed rings of vertex indices, rows (n_rings, n_theta)."""
    a, b = rows[:-1], np.roll(rows[:-1], -1, axis=1)
    c, d = rows[1:], np.roll(rows[1:], -1, axis=1)
    return np.concatenate(
        [np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)]
    )


def _fan(ring: np.ndarray, apex: int) -> np.ndarray:
    return np.column_stack([ring, np.roll(ring, -1), np.full(len(ring), apex)])


def _hole_boundary(hole: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Vertex indices round the border of a set of grid cells, counter-clockwise from above."""
    j, i = np.nonzero(hole)
    a, b, c, d = idx[j, i], idx[j, i + 1], idx[j + 1, i], idx[j + 1, i + 1]
    directed = np.concatenate(
        [np.column_stack(e) for e in ((a, b), (b, d), (d, c), (c, a))]
    ).tolist()
    edges = set(map(tuple, directed))
    border = [e for e in edges if (e[1], e[0]) not in edges]
    following = dict(border)
    if len(following) != len(border):
        raise ValueError("an object's floor hole touches itself at a corner")
    loop = [border[0][0]]
    while len(loop) <= len(border):
        nxt = following[loop[-1]]
        if nxt == loop[0]:
            break
        loop.append(nxt)
    if len(loop) != len(border):
        raise ValueError("an object's floor hole is not one simple region")
    return np.array(loop)


def _cross2(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _ear_clip(xy: np.ndarray) -> np.ndarray:
    """Triangulate a simple counter-clockwise polygon (n, 2) by clipping ears.

    Each step clips the ear with the shortest new diagonal among those with no polygon vertex
    inside or on them, so the faces neither fold nor leave a vertex on another face's edge.

    Returns
    -------
    (n - 2, 3) int64 indices into ``xy``, counter-clockwise.
    """
    left = list(range(len(xy)))
    faces = []
    while len(left) > 3:
        k = np.array(left)
        p = xy[k]
        prev, nxt = np.roll(p, 1, axis=0), np.roll(p, -1, axis=0)
        # twice the ear's area, and at least a square millimetre so no face is degenerate
        cand = np.flatnonzero(_cross2(p - prev, nxt - p) > 2e-6)
        a, b, c = prev[cand, None], p[cand, None], nxt[cand, None]
        q = p[None, :, :]
        on_or_in = (
            (_cross2(b - a, q - a) >= -1e-12)
            & (_cross2(c - b, q - b) >= -1e-12)
            & (_cross2(a - c, q - c) >= -1e-12)
        )
        corner = np.minimum(
            np.minimum(np.abs(q - a).sum(-1), np.abs(q - b).sum(-1)), np.abs(q - c).sum(-1)
        )
        blocked = (on_or_in & (corner > 1e-9)).any(axis=1)
        ears = cand[~blocked]
        if len(ears) == 0:
            raise ValueError("cannot triangulate the band round an object's foot")
        diagonal = np.linalg.norm(nxt[ears] - prev[ears], axis=1)
        e = int(ears[np.argmin(diagonal)])
        n = len(left)
        faces.append((left[e - 1], left[e], left[(e + 1) % n]))
        del left[e]
    faces.append(tuple(left))
    return np.array(faces, dtype=np.int64)


def _join_loops(vertices: np.ndarray, outer: np.ndarray, inner: np.ndarray) -> np.ndarray:
    """Faces filling the band between an outer and an inner counter-clockwise loop (seen from
    above), by cutting the band open along the shortest outer-to-inner segment and clipping ears."""
    po, pi = vertices[outer, :2], vertices[inner, :2]
    dist = np.linalg.norm(po[:, None, :] - pi[None, :, :], axis=2)
    for flat in np.argsort(dist, axis=None):
        m, k = np.unravel_index(flat, dist.shape)
        if not _crosses_loops(po[m], pi[k], [po, pi]):
            break
    else:
        raise ValueError("no straight cut joins an object's foot to its floor hole")
    outer = np.roll(outer, -m)
    inner_cw = np.roll(inner, -k)[np.r_[0, len(inner) - 1 : 0 : -1]]
    ring = np.concatenate([outer, outer[:1], inner_cw, inner_cw[:1]])
    return ring[_ear_clip(vertices[ring, :2])]


def _crosses_loops(p: np.ndarray, q: np.ndarray, loops: list[np.ndarray]) -> bool:
    """Whether segment p-q properly crosses an edge of the closed polylines (n, 2)."""
    for loop in loops:
        a, b = loop, np.roll(loop, -1, axis=0)
        d1 = _cross2(q - p, a - p)
        d2 = _cross2(q - p, b - p)
        d3 = _cross2(b - a, p - a)
        d4 = _cross2(b - a, q - a)
        if ((d1 * d2 < -1e-18) & (d3 * d4 < -1e-18)).any():
            return True
    return False


def _floor_with_objects(
    floor: _Floor, objects: list[_Standing], margin_m: float = 0.09, max_edge_m: float = MAX_EDGE_M
) -> Mesh:
    """The floor with a hole under each object, the hole's rim joined to the object's foot.

    The result is one surface, closed except at the floor's outer rim: nothing of the floor is
    left inside an object and nothing of an object below the floor. The band between the
    hole's staircase rim and the foot is triangulated afresh (it follows the floor closely).
    Each hole is found in a window of cells round its object's foot, so the cost grows with
    the floor plus the objects, not with their product (field sites carry hundreds); edges
    are then split to at most ``max_edge_m``.
    """
    ny, nx = floor.z.shape
    idx = np.arange(ny * nx).reshape(ny, nx)
    x2, y2 = np.meshgrid(floor.xs, floor.ys)
    floor_v = np.column_stack([x2.ravel(), y2.ravel(), floor.z.ravel()])
    parts_v = [floor_v]
    parts_f = []
    n = ny * nx
    keep = np.ones((ny - 1, nx - 1), bool)
    h = floor.xs[1] - floor.xs[0]
    cell_x, cell_y = floor.xs[:-1] + h / 2, floor.ys[:-1] + h / 2
    up = np.array([0.0, 0.0, 1.0])
    for obj in objects:
        parts_v.append(obj.vertices)
        parts_f.append(obj.faces + n)
        foot = obj.vertices[obj.base, :2]
        centre = foot.mean(axis=0)
        angle = np.arctan2(foot[:, 1] - centre[1], foot[:, 0] - centre[0])
        radius = np.linalg.norm(foot - centre, axis=1)
        order = np.argsort(angle)
        # the window: every cell the hole can reach (within the foot's largest radius), and one
        # more on each side so that filling rows and columns sees the same ends
        r = radius.max() + margin_m + 2 * h
        i0, i1 = np.searchsorted(cell_x, [centre[0] - r, centre[0] + r])
        j0, j1 = np.searchsorted(cell_y, [centre[1] - r, centre[1] + r])
        i0, j0, i1, j1 = max(i0 - 1, 0), max(j0 - 1, 0), min(i1 + 1, nx - 1), min(j1 + 1, ny - 1)
        cx, cy = np.meshgrid(cell_x[i0:i1], cell_y[j0:j1])
        reach = np.interp(
            np.arctan2(cy - centre[1], cx - centre[0]),
            angle[order],
            radius[order],
            period=2 * np.pi,
        )
        hole = np.hypot(cx - centre[0], cy - centre[1]) < reach + margin_m
        # fill each row and column between its ends, so the rim is one staircase
        for _ in range(2):
            for axis in (0, 1):
                run = np.cumsum(hole, axis=axis)
                hole |= (run > 0) & (run < run.max(axis=axis, keepdims=True))
        on_rim = (
            (j0 == 0 and hole[0].any())
            or (j1 == ny - 1 and hole[-1].any())
            or (i0 == 0 and hole[:, 0].any())
            or (i1 == nx - 1 and hole[:, -1].any())
        )
        if (hole & ~keep[j0:j1, i0:i1]).any() or on_rim:
            raise ValueError("objects too close to each other or to the rim of the floor")
        keep[j0:j1, i0:i1] &= ~hole
        outer = _hole_boundary(hole, idx[j0 : j1 + 1, i0 : i1 + 1])
        # the band between the hole's rim and the foot, in local indices: rim, then foot
        local = np.vstack([floor_v[outer], obj.vertices[obj.base]])
        inner = np.arange(len(outer), len(local))
        collar = _orient(local, _join_loops(local, np.arange(len(outer)), inner), up)
        to_global = np.concatenate([outer, obj.base + n])
        parts_f.append(to_global[collar])
        n += len(obj.vertices)
    j, i = np.nonzero(keep)
    a, b, c, d = idx[j, i], idx[j, i + 1], idx[j + 1, i], idx[j + 1, i + 1]
    floor_faces = np.concatenate([np.column_stack([a, b, d]), np.column_stack([a, d, c])])
    vertices = np.concatenate(parts_v)
    faces = np.concatenate([floor_faces, *parts_f])
    used, inverse = np.unique(faces, return_inverse=True)
    return Mesh(vertices[used], inverse.reshape(-1, 3)).subdivided(max_edge_m)


def _place(
    rng: np.random.Generator,
    radii_m: np.ndarray,
    margin_m: float,
    spacing_m: float,
    avoid: list[tuple[float, float, float]] | None = None,
    bounds_xy_m: tuple[float, float, float, float] = TANK_BOUNDS_XY_M,
    allowed: Callable[[np.ndarray], bool] | None = None,
) -> np.ndarray:
    """Centres (n, 2) inside ``bounds_xy_m`` for discs of the given radii that do not overlap
    (each other or the ``avoid`` discs (x, y, r)), keep ``margin_m`` from the rim and, if given,
    satisfy ``allowed(centre)``."""
    x0, x1, y0, y1 = bounds_xy_m
    placed: list[tuple[float, float, float]] = list(avoid or [])
    out = []
    for r in radii_m:
        for _ in range(2000):
            c = rng.uniform(
                [x0 + margin_m + r, y0 + margin_m + r], [x1 - margin_m - r, y1 - margin_m - r]
            )
            clear = all(
                np.hypot(c[0] - px, c[1] - py) > r + pr + spacing_m for px, py, pr in placed
            )
            if clear and (allowed is None or allowed(c)):
                break
        else:
            raise RuntimeError(f"could not place {len(radii_m)} objects without overlap")
        placed.append((float(c[0]), float(c[1]), float(r)))
        out.append(c)
    return np.array(out)


def _rotation(yaw_rad: float, tilt_rad: float, tilt_dir_rad: float) -> np.ndarray:
    cy, sy = np.cos(yaw_rad), np.sin(yaw_rad)
    yaw = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    axis = np.array([np.cos(tilt_dir_rad), np.sin(tilt_dir_rad), 0.0])
    tilt = trimesh.transformations.rotation_matrix(tilt_rad, axis)[:3, :3]
    return tilt @ yaw


def _rock(
    rng: np.random.Generator,
    floor: _Floor,
    centre_xy: np.ndarray,
    radius_m: float,
    squash: float,
    taper: float,
    sink: float,
) -> _Standing:
    """A lumpy rock standing on the floor, wider at the top when ``taper`` > 0.

    The rock is a deformed sphere: half-height ``squash * radius_m``, a horizontal section at
    relative height t in [-1, 1] scaled by (1 + taper * t) so the flanks lean out over the foot,
    a fraction ``sink`` of its height below the floor. It is meshed on a grid of azimuth and
    polar angle from the top down to where each meridian first meets the floor.
    """
    stretch = rng.uniform(1.0, 1.3)
    lump_dir = rng.normal(size=(5, 3))
    lump_dir /= np.linalg.norm(lump_dir, axis=1, keepdims=True)
    lump_freq = rng.uniform(1.5, 3.5, 5)
    lump_phase = rng.uniform(0, 2 * np.pi, 5)
    lump_amp = rng.uniform(0.02, 0.06, 5)
    rot = _rotation(
        rng.uniform(0, 2 * np.pi), rng.uniform(0, np.deg2rad(12)), rng.uniform(0, 2 * np.pi)
    )
    half = squash * radius_m
    z_c = float(floor.height(centre_xy[0], centre_xy[1])) + half - 2 * half * sink
    centre = np.array([centre_xy[0], centre_xy[1], z_c])

    def surface(theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
        theta, phi = np.broadcast_arrays(theta, phi)
        u = np.stack([np.sin(phi) * np.cos(theta), np.sin(phi) * np.sin(theta), np.cos(phi)], -1)
        k = 1.0 + np.cos(u @ lump_dir.T * lump_freq + lump_phase) @ lump_amp
        # lumps and taper act across each meridian only, so height falls strictly along it
        # and the surface cannot fold over itself
        p = u * radius_m
        p[..., :2] *= (k * (1.0 + taper * u[..., 2]))[..., None]
        p[..., 0] *= stretch
        p[..., 2] *= squash
        return p @ rot.T + centre

    widest = radius_m * (1 + taper) * stretch * 1.15
    n_theta = max(16, _count(2 * np.pi * widest, 0.12))
    theta = np.linspace(0.0, 2 * np.pi, n_theta, endpoint=False)
    phis = np.linspace(0.0, np.pi, 241)
    pts = surface(theta[:, None], phis[None, :])
    above = pts[..., 2] - floor.height(pts[..., 0], pts[..., 1])
    below = above < 0
    if not below.any(axis=1).all() or below[:, 0].any():
        raise ValueError("a rock does not meet the floor on every meridian")
    first = np.argmax(below, axis=1)
    lo, hi = phis[first - 1], phis[first]
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        p = surface(theta, mid)
        under = p[:, 2] < floor.height(p[:, 0], p[:, 1])
        hi, lo = np.where(under, mid, hi), np.where(under, lo, mid)
    phi_foot = 0.5 * (lo + hi)
    arc = np.linalg.norm(np.diff(pts, axis=1), axis=2)
    arc_to_foot = np.array([arc[k, : first[k]].sum() for k in range(n_theta)])
    n_phi = max(4, _count(float(arc_to_foot.max()), 0.1))
    frac = np.arange(1, n_phi + 1) / n_phi
    rows = surface(theta[None, :], phi_foot[None, :] * frac[:, None])
    foot = rows[-1]
    rows[-1, :, 2] = floor.height(foot[:, 0], foot[:, 1])
    vertices = np.vstack([surface(np.zeros(1), np.zeros(1)), rows.reshape(-1, 3)])
    ring_idx = 1 + np.arange(n_phi * n_theta).reshape(n_phi, n_theta)
    faces = np.concatenate([_fan(ring_idx[0], 0)[:, ::-1], _ring_faces(ring_idx)])
    faces = _outward(vertices, faces, centre)
    return _Standing(vertices, faces, ring_idx[-1])


def _resample_polyline(points: np.ndarray, max_step_m: float) -> np.ndarray:
    """The polyline with each segment split into equal pieces no longer than ``max_step_m``."""
    out = [points[:1]]
    for p, q in zip(points[:-1], points[1:], strict=True):
        n = _count(float(np.linalg.norm(q - p)), max_step_m)
        out.append(p + (q - p) * (np.arange(1, n + 1) / n)[:, None])
    return np.concatenate(out)


def _seat(
    x2: np.ndarray, y2: np.ndarray, z: np.ndarray, centre_xy: np.ndarray, radius_m: float
) -> np.ndarray:
    """The heightmap with a planar seat of ``radius_m`` round ``centre_xy``, blended over 0.4 m.

    Where an object meets the floor at a shallow angle, the straight faces joining its foot to
    the floor could poke through it if the floor curved under them; on a plane they cannot.
    ``x2``, ``y2`` are a regular grid (``np.meshgrid``); only the window the blend reaches is
    computed (beyond it the floor is unchanged), so a field site's hundreds of seats cost what
    their windows do.
    """
    reach = radius_m + 0.4
    cols = np.flatnonzero(np.abs(x2[0] - centre_xy[0]) <= reach)
    rows = np.flatnonzero(np.abs(y2[:, 0] - centre_xy[1]) <= reach)
    out = np.array(z, np.float64)
    if cols.size == 0 or rows.size == 0:
        return out
    win = np.s_[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1]
    x, y, zw = x2[win], y2[win], out[win]
    d = np.hypot(x - centre_xy[0], y - centre_xy[1])
    inside = d < radius_m
    a = np.column_stack([x[inside], y[inside], np.ones(inside.sum())])
    coef = np.linalg.lstsq(a, zw[inside], rcond=None)[0]
    plane = coef[0] * x + coef[1] * y + coef[2]
    t = np.clip((d - radius_m) / 0.4, 0.0, 1.0)
    w = 1.0 - t * t * (3.0 - 2.0 * t)
    out[win] = w * plane + (1.0 - w) * zw
    return out


def _random_rock(rng: np.random.Generator, floor: _Floor, centre_xy, radius_m: float) -> _Standing:
    """A :func:`_rock` of random squash, taper and sink, as ``rough`` and the field sites have."""
    return _rock(
        rng,
        floor,
        centre_xy,
        radius_m,
        squash=rng.uniform(0.55, 0.85),
        taper=rng.uniform(0.25, 0.45),
        sink=rng.uniform(0.1, 0.25),
    )


# -- rough ----------------------------------------------------------------------------------


def build_rough(seed: int = 0) -> Terrain:
    """Fractal seafloor with a steep escarpment, boulders and overhanging rocks.

    The floor is fBm (rms 0.2 m) around 5 m depth with a 0.7-1.0 m escarpment of about 60-70 deg
    crossing the area and super-Gaussian boulders with steep flanks (all a heightmap). On it
    stand 4-6 rocks wider at the top than at the foot (overhangs), partly sunk into the floor
    and welded to it (see :func:`_floor_with_objects`).
    """
    rng = np.random.default_rng(seed)
    xs, ys = _tank_grid()
    x2, y2 = np.meshgrid(xs, ys)
    z = -5.0 + _fbm(x2.shape, GRID_SPACING_M, rng, rms_m=0.2)
    # the escarpment: a tanh step across a random line through the middle third
    angle = rng.uniform(0, np.pi)
    centre = rng.uniform([4.0, -1.0], [8.0, 1.0])
    across = (x2 - centre[0]) * np.cos(angle) + (y2 - centre[1]) * np.sin(angle)
    step = rng.uniform(0.7, 1.0)
    width = rng.uniform(0.2, 0.28)
    z += 0.5 * step * np.tanh(across / width)
    n_boulders = int(rng.integers(5, 9))
    b_radius = rng.uniform(0.35, 0.8, n_boulders)
    b_centres = _place(rng, b_radius, 0.2, 0.0)
    for (cx, cy), r in zip(b_centres, b_radius, strict=True):
        rho = np.hypot(x2 - cx, y2 - cy) / r
        z += rng.uniform(0.3, 0.6) * np.exp(-(rho**4))
    n_rocks = int(rng.integers(4, 7))
    r_radius = rng.uniform(0.3, 0.55, n_rocks)
    # rocks keep clear of the boulders and of the escarpment's steep face
    avoid = [(float(c[0]), float(c[1]), float(r)) for c, r in zip(b_centres, b_radius, strict=True)]
    along = np.array([-np.sin(angle), np.cos(angle)])
    avoid += [(*(centre + s * along), 3 * width) for s in np.arange(-14.0, 14.0, 0.5)]
    r_centres = _place(rng, r_radius * 1.6, 0.4, 0.25, avoid=avoid)
    for c, r in zip(r_centres, r_radius, strict=True):
        z = _seat(x2, y2, z, c, 1.6 * r + 0.1)
    floor = _Floor(xs, ys, z)
    rocks = [_random_rock(rng, floor, c, r) for c, r in zip(r_centres, r_radius, strict=True)]
    mesh = _floor_with_objects(floor, rocks)
    description = (
        f"Rough seafloor (seed {seed}): fBm floor about 5 m deep, a {step:.2f} m escarpment, "
        f"{n_boulders} steep boulders and {n_rocks} overhanging rocks (wider at the top)."
    )
    return Terrain("rough", mesh, TANK_BOUNDS_XY_M, description)


# -- vents ----------------------------------------------------------------------------------


def _chimney(
    rng: np.random.Generator, floor: _Floor, centre_xy: np.ndarray, height_m: float, flanges: int
) -> _Standing:
    """A slightly lumpy hydrothermal chimney standing on the floor at ``centre_xy``.

    A tapering column ``height_m`` tall with ``flanges`` discs part way up whose flat
    undersides overhang the column; its foot follows the floor.
    """
    r_base = rng.uniform(0.22, 0.4)
    r_top = rng.uniform(0.08, 0.16)
    theta_probe = np.linspace(0, 2 * np.pi, 32, endpoint=False)
    probe = centre_xy + 1.15 * r_base * np.column_stack([np.cos(theta_probe), np.sin(theta_probe)])
    z_ground = float(floor.height(centre_xy[0], centre_xy[1]))
    z_start = float(floor.height(probe[:, 0], probe[:, 1]).max()) + 0.05
    z_top = z_ground + height_m

    def column_r(z: float) -> float:
        return float(np.interp(z, [z_ground, z_top], [r_base, r_top]))

    points = [[column_r(z_start), z_start]]
    levels = np.sort(rng.uniform(0.35, 0.8, flanges)) * height_m + z_ground
    if len(levels) > 1:
        levels = levels[np.concatenate([[True], np.diff(levels) > 0.3])]
    r_max = r_base
    for zf in levels:
        reach = column_r(zf) + rng.uniform(0.2, 0.35)
        thick = rng.uniform(0.06, 0.1)
        points += [[column_r(zf), zf], [reach, zf], [reach, zf + thick]]
        points += [[column_r(zf + thick + 0.08), zf + thick + 0.08]]
        r_max = max(r_max, reach)
    points += [[r_top, z_top], [0.0, z_top]]
    profile = _resample_polyline(np.array(points), 0.1)[:-1]
    n_theta = max(12, _count(2 * np.pi * r_max * 1.1, 0.13))
    theta = np.linspace(0.0, 2 * np.pi, n_theta, endpoint=False)
    lump_phase = rng.uniform(0, 2 * np.pi, 2)
    lump_freq = rng.uniform(3, 6)

    def ring(r: float, z: float) -> np.ndarray:
        lump = 0.05 * np.sin(3 * theta + lump_phase[0]) * np.cos(z * lump_freq + lump_phase[1])
        rr = r * (1.0 + lump)
        return np.column_stack([rr * np.cos(theta), rr * np.sin(theta), np.full(n_theta, z)])

    rings = np.stack([ring(r_base, z_start)] + [ring(r, z) for r, z in profile])
    pole = np.array([[0.0, 0.0, z_top]])
    rot = _rotation(0.0, rng.uniform(0, np.deg2rad(6)), rng.uniform(0, 2 * np.pi))
    pivot = np.array([0.0, 0.0, z_ground])
    shift = np.array([centre_xy[0], centre_xy[1], 0.0])
    vertices = (np.vstack([rings.reshape(-1, 3), pole]) - pivot) @ rot.T + pivot + shift
    n_rings = len(rings)
    foot = np.arange(n_theta)
    vertices[foot, 2] = floor.height(vertices[foot, 0], vertices[foot, 1])
    ring_idx = np.arange(n_rings * n_theta).reshape(n_rings, n_theta)
    faces = np.concatenate([_ring_faces(ring_idx), _fan(ring_idx[-1], n_rings * n_theta)])
    faces = _outward(vertices, faces, np.array([*centre_xy, z_ground + 0.5 * height_m]))
    return _Standing(vertices, faces, foot)


def build_vents(seed: int = 0) -> Terrain:
    """A hydrothermal-vent field: chimneys 0.9-2 m tall, some with overhanging flanges.

    The floor is fBm (rms 0.15 m) around 5 m depth with a low mound; 6-8 near-vertical tapering
    chimneys stand on it, welded to it, at least three of them with one or two flanges (discs
    whose flat undersides no downward camera sees).
    """
    rng = np.random.default_rng(seed)
    xs, ys = _tank_grid()
    x2, y2 = np.meshgrid(xs, ys)
    z = -5.0 + _fbm(x2.shape, GRID_SPACING_M, rng, rms_m=0.15)
    mound = rng.uniform([3.0, -1.5], [9.0, 1.5])
    z += 0.4 * np.exp(-(((x2 - mound[0]) / 2.5) ** 2 + ((y2 - mound[1]) / 1.8) ** 2))
    floor = _Floor(xs, ys, z)
    n = int(rng.integers(6, 9))
    flanges = np.zeros(n, int)
    flanges[: max(3, n // 2)] = rng.integers(1, 3, max(3, n // 2))
    rng.shuffle(flanges)
    reach = np.where(flanges > 0, 0.8, 0.45)
    centres = _place(rng, reach, 0.3, 0.2)
    chimneys = [
        _chimney(rng, floor, c, rng.uniform(0.9, 2.0), int(k))
        for c, k in zip(centres, flanges, strict=True)
    ]
    mesh = _floor_with_objects(floor, chimneys)
    description = (
        f"Hydrothermal-vent field (seed {seed}): {n} chimneys, {int((flanges > 0).sum())} "
        "with overhanging flanges, on an fBm floor about 5 m deep."
    )
    return Terrain("vents", mesh, TANK_BOUNDS_XY_M, description)


# -- canyon ---------------------------------------------------------------------------------


def build_canyon(seed: int = 0) -> Terrain:
    """A plateau about 4.4 m deep cut by a meandering trench with vertical walls and a ledge.

    The trench (1.0-1.4 m wide, floor about 5.7 m deep) runs along x; along one wall a ledge
    0.35-0.5 m wide lies about 5.0 m deep, so that wall steps down twice. Walls are exactly
    vertical and welded to the plateau, ledge and trench floor vertex for vertex.
    """
    rng = np.random.default_rng(seed)
    xs, ys = _tank_grid()
    h = GRID_SPACING_M
    fine_x = np.arange(xs[0] - 0.5, xs[-1] + 0.5 + h / 2, h)
    fine_y = np.arange(ys[0] - 0.5, ys[-1] + 0.5 + h / 2, h)
    shape = (len(fine_y), len(fine_x))

    def surface(z0: float, rms: float) -> RegularGridInterpolator:
        z = z0 + _fbm(shape, h, rng, rms_m=rms)
        return RegularGridInterpolator((fine_y, fine_x), z)

    plateau, ledge_z, bottom = surface(-4.4, 0.12), surface(-5.0, 0.04), surface(-5.7, 0.08)
    amplitude = rng.uniform(0.4, 0.8)
    wavelength = rng.uniform(8.0, 14.0)
    phase = rng.uniform(0, 2 * np.pi)
    y_mid = rng.uniform(-0.5, 0.5)
    width = rng.uniform(1.0, 1.4)
    ledge_w = rng.uniform(0.35, 0.5)
    ledge_side = 1.0 if rng.random() < 0.5 else -1.0
    yc = y_mid + amplitude * np.sin(2 * np.pi * xs / wavelength + phase)
    # y lines of the three walls, from the side without the ledge to the side with it
    y_edges = [yc - width / 2, yc + width / 2, yc + width / 2 + ledge_w]
    # built with the ledge on +y; mirrored afterwards when the seed puts it on -y
    lines = [np.full_like(xs, ys[0]), *y_edges, np.full_like(xs, ys[-1])]
    bands = [plateau, bottom, ledge_z, plateau]
    patches = _PatchSet()
    band_rows = []
    for k, surf in enumerate(bands):
        lo, hi = lines[k], lines[k + 1]
        n = _count(float((hi - lo).max()), h)
        s = np.linspace(0.0, 1.0, n + 1)
        gy = lo[:, None] + (hi - lo)[:, None] * s[None, :]
        gx = np.broadcast_to(xs[:, None], gy.shape)
        gz = surf(np.column_stack([gy.ravel(), gx.ravel()])).reshape(gy.shape)
        patches.add(np.stack([gx, gy, gz], -1), np.array([0.0, 0.0, 1.0]))
        band_rows.append((gz[:, 0], gz[:, -1]))
    # wall k separates band k (y below) from band k + 1 (y above); water is on the lower side
    for k in range(3):
        z_below, z_above = band_rows[k][1], band_rows[k + 1][0]
        lo, hi = np.minimum(z_below, z_above), np.maximum(z_below, z_above)
        t = np.linspace(0.0, 1.0, _count(float((hi - lo).max()), h) + 1)
        gz = lo[:, None] + (hi - lo)[:, None] * t[None, :]
        gy = np.broadcast_to(lines[k + 1][:, None], gz.shape)
        gx = np.broadcast_to(xs[:, None], gz.shape)
        facing = 1.0 if np.median(z_below - z_above) > 0 else -1.0
        patches.add(np.stack([gx, gy, gz], -1), np.array([0.0, facing, 0.0]))
    mesh = patches.mesh()
    if ledge_side < 0:
        v = mesh.vertices * [1.0, -1.0, 1.0]
        mesh = Mesh(v, mesh.faces[:, ::-1])
    mesh = mesh.subdivided(MAX_EDGE_M)
    description = (
        f"Canyon (seed {seed}): plateau about 4.4 m deep cut by a {width:.2f} m wide meandering "
        f"trench about 5.7 m deep with vertical walls and a {ledge_w:.2f} m ledge about 5.0 m "
        f"deep along its {'+y' if ledge_side > 0 else '-y'} wall."
    )
    return Terrain("canyon", mesh, TANK_BOUNDS_XY_M, description)


# -- topobathy ------------------------------------------------------------------------------

#: Rows x columns of the topobathy samples taken for one terrain (the tank's aspect ratio).
_TOPOBATHY_PATCH = (24, 42)
#: Share of the topobathy floor left steeper than 45 deg by the choice of its relief.
_TOPOBATHY_STEEP_SHARE = 0.2
#: Least share of a topobathy patch's samples below sea level.
_TOPOBATHY_WET_SHARE = 0.6


def _topobathy_data() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    from matplotlib import cbook

    with np.load(cbook.get_sample_data("topobathy.npz", asfileobj=False)) as data:
        return (
            np.asarray(data["topo"], np.float64),
            np.asarray(data["longitude"], np.float64),
            np.asarray(data["latitude"], np.float64),
        )


def _stretched(patch: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """A grid of heights stretched over ``xs`` x ``ys`` by a bicubic spline, scaled to [0, 1]."""
    rows, cols = patch.shape
    spline = RectBivariateSpline(
        np.linspace(ys[0], ys[-1], rows),
        np.linspace(xs[0], xs[-1], cols),
        (patch - patch.min()) / (patch.max() - patch.min()),
        kx=3,
        ky=3,
    )
    return spline(ys, xs)


def build_topobathy(seed: int = 0) -> Terrain:
    """Real topography and bathymetry shipped with matplotlib, a patch scaled to the tank.

    ``matplotlib.cbook.get_sample_data('topobathy.npz')`` holds heights (m) on a 91 x 120
    latitude-longitude grid, 48.0-50.0 N and 126.0-122.0 W (Vancouver Island, the Strait of
    Georgia and the coast around them). The seed picks a 24 x 42-sample patch among those with
    at least 60 % of their samples below sea level, from the more rugged half of them; it is
    stretched to 12 m x 6.8 m and resampled with a bicubic spline at 0.1 m, the lowest point
    about 5.75 m deep. Stretching a patch some 100 km across to 12 m exaggerates its slopes, so
    the relief is chosen to leave a fifth of the floor steeper than 45 deg, within 1.2-2.5 m (so
    the top stays at least 3.25 m deep).
    """
    rng = np.random.default_rng(seed)
    topo, lon, lat = _topobathy_data()
    rows, cols = _TOPOBATHY_PATCH
    # candidates: mostly below sea level (seafloor, not mountains), and the more rugged half of
    # those by mean absolute difference between neighbouring samples
    starts = [(j, i) for j in range(topo.shape[0] - rows) for i in range(topo.shape[1] - cols)]
    wet = np.empty(len(starts))
    rugged = np.empty(len(starts))
    for k, (j, i) in enumerate(starts):
        p = topo[j : j + rows, i : i + cols]
        wet[k] = (p < 0).mean()
        rugged[k] = np.abs(np.diff(p, axis=1)).mean() + np.abs(np.diff(p, axis=0)).mean()
    seafloor = wet >= _TOPOBATHY_WET_SHARE
    candidates = np.flatnonzero(seafloor & (rugged >= np.median(rugged[seafloor])))
    j0, i0 = starts[int(rng.choice(candidates))]
    patch = topo[j0 : j0 + rows, i0 : i0 + cols]
    xs, ys = _tank_grid()
    unit = _stretched(patch, xs, ys)
    # the stretch exaggerates the real slopes many times over: pick the relief that leaves a
    # chosen share of the floor steeper than 45 deg, which a downward camera sees poorly
    gy, gx = np.gradient(unit, GRID_SPACING_M)
    grade = np.quantile(np.hypot(gx, gy), 1.0 - _TOPOBATHY_STEEP_SHARE)
    relief_m = float(np.clip(1.0 / grade, 1.2, 2.5))
    deepest_m = -5.75
    mesh = _heightmap(xs, ys, deepest_m + relief_m * unit)
    description = (
        "Real data: topography/bathymetry from matplotlib's sample file topobathy.npz, patch "
        f"lat {lat[j0]:.2f}-{lat[j0 + rows - 1]:.2f} N, lon {360 - lon[i0]:.2f}-"
        f"{360 - lon[i0 + cols - 1]:.2f} W (seed {seed}), stretched to 12 m x 6.8 m with "
        f"{relief_m:.2f} m of relief, the lowest point about 5.75 m deep."
    )
    return Terrain("topobathy", mesh, TANK_BOUNDS_XY_M, description)


# -- shared files -----------------------------------------------------------------------------


def _read_esri_ascii(path: Path) -> np.ndarray:
    """Heights (nrows, ncols) of an ESRI ASCII grid, first row northmost; NODATA raises."""
    header: dict[str, float] = {}
    with path.open() as fh:
        for _ in range(6):
            key, value = fh.readline().split()
            header[key.lower()] = float(value)
        z = np.loadtxt(fh, dtype=np.float64)
    nodata = header.get("nodata_value")
    if nodata is not None and (z == nodata).any():
        raise ValueError(f"{path} has {int((z == nodata).sum())} NODATA cells; fill them first")
    return z


def load_shared_terrain(
    path: str | Path,
    size_xy_m: tuple[float, float] = (12.0, 6.8),
    relief_m: float = 2.0,
    deepest_z_m: float = -5.5,
) -> Terrain:
    """Rescale a shared benchmark surface (ESRI ``.asc`` grid or ``.obj`` mesh) to the tank area.

    The surface's horizontal extent is stretched to ``size_xy_m`` starting at (0, -3.4), its
    heights to ``relief_m`` with the lowest point at ``deepest_z_m``; edges are then split to at
    most :data:`MAX_EDGE_M`. Used for files such as ``/work/shared/benchmarks/terrains/*``;
    nothing is registered from them.

    Parameters
    ----------
    path : str or Path
    size_xy_m : (2,) float
    relief_m, deepest_z_m : float

    Raises
    ------
    FileNotFoundError, ValueError
        If the file is missing, of another type, flat, or has NODATA cells.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no terrain file at {path}")
    if not (np.isfinite(relief_m) and relief_m > 0):
        raise ValueError(f"relief_m must be positive; got {relief_m}")
    suffix = path.suffix.lower()
    if suffix == ".asc":
        z = _read_esri_ascii(path)[::-1]  # first row is north: flip so rows run along +y
        ny, nx = z.shape
        x2, y2 = np.meshgrid(np.arange(nx, dtype=float), np.arange(ny, dtype=float))
        v = np.column_stack([x2.ravel(), y2.ravel(), z.ravel()])
        f = _orient(v, _grid_faces(z.shape), np.array([0.0, 0.0, 1.0]))
    elif suffix in (".obj", ".stl", ".ply"):
        v, f = read_mesh_file(path)  # a malformed file: a ValueError naming it and the problem
    else:
        raise ValueError(
            f"{path}: unsupported terrain file type {suffix!r}; use .asc, .obj, .stl, .ply"
        )
    lo, hi = v.min(axis=0), v.max(axis=0)
    span = hi - lo
    if (span <= 0).any():
        raise ValueError(f"{path} is flat along an axis (extent {span.tolist()})")
    x0, y0 = TANK_BOUNDS_XY_M[0], TANK_BOUNDS_XY_M[2]
    scaled = (v - lo) / span * [size_xy_m[0], size_xy_m[1], relief_m] + [x0, y0, deepest_z_m]
    mesh = Mesh(scaled, f)
    if mesh.degenerate.any():
        mesh = mesh.without_faces(mesh.degenerate)
    up = np.einsum("ij,j->i", mesh.normals, [0.0, 0.0, 1.0]) @ mesh.areas
    if up < 0:
        mesh = Mesh(mesh.vertices, mesh.faces[:, ::-1])
    mesh = mesh.subdivided(MAX_EDGE_M)
    bounds = (x0, x0 + size_xy_m[0], y0, y0 + size_xy_m[1])
    description = (
        f"{path.name} rescaled to {size_xy_m[0]} m x {size_xy_m[1]} m, {relief_m} m relief"
    )
    return Terrain(path.stem, mesh, bounds, description)


# -- field ----------------------------------------------------------------------------------

#: Where the shared benchmark data lie: ``$REPLAN_BENCHMARKS``, else ``../shared/benchmarks``
#: from the project's root.
BENCHMARKS_DIR = Path(
    os.environ.get(
        "REPLAN_BENCHMARKS", Path(__file__).resolve().parents[2] / "shared" / "benchmarks"
    )
)
#: The GEBCO 2022 grid the field sites are cut from: 100 x 100 cells of 15 arc-seconds off
#: south-western Crete (35.37-35.78 N, 23.46-23.88 E), 2,393 m deep at most (a continental slope).
FIELD_GEBCO = "terrains/gebco_100_100_6361.asc"
#: Sides of the registered field sites, metres.
FIELD_SIZES_M = (20, 50, 100, 200)
#: Sample spacing of the field floors, metres: a 100 m site has about 500 k faces.
FIELD_GRID_M = 0.2
#: The longest edge a field terrain may have, metres (a cell's diagonal is 0.28 m).
FIELD_MAX_EDGE_M = 0.4
#: Cells of the GEBCO grid in a field patch (about 15 km of seafloor, stretched to the site).
_FIELD_PATCH_CELLS = 32
#: Least share of a field patch's cells below sea level.
_FIELD_WET_SHARE = 0.9
#: Share of the field floor left steeper than :data:`_FIELD_STEEP_DEG` by the choice of its
#: relief, which is kept within 2-6 % of the side: steep flanks, but a floor that a survey can
#: follow with a navigation drifting metres over a kilometre (measured while building them: at
#: 12 % of the side, the `sea`
#: survey of field50 at 2 m altitude hit the seabed after 4,539 s of its 22,400).
_FIELD_STEEP_SHARE = 0.02
_FIELD_STEEP_DEG = 30.0
#: Objects per square metre: rocks and vent chimneys.
_FIELD_ROCKS_PER_M2 = 0.004
_FIELD_CHIMNEYS_PER_M2 = 0.0015
#: Objects stand only where the floor is less steep than this, degrees.
_FIELD_OBJECT_MAX_SLOPE_DEG = 20.0


def _field_patch(seed: int) -> tuple[np.ndarray, tuple[int, int]]:
    """A seeded patch of :data:`FIELD_GEBCO`: mostly seafloor, from the more rugged half."""
    path = BENCHMARKS_DIR / FIELD_GEBCO
    if not path.is_file():
        raise FileNotFoundError(
            f"the field terrains need the shared GEBCO grid at {path} (set REPLAN_BENCHMARKS "
            "to the folder that holds terrains/)"
        )
    grid = _read_esri_ascii(path)[::-1]  # rows along +y
    n = _FIELD_PATCH_CELLS
    starts = [(j, i) for j in range(grid.shape[0] - n) for i in range(grid.shape[1] - n)]
    patches = [grid[j : j + n, i : i + n] for j, i in starts]
    wet = np.array([(p < 0).mean() for p in patches])
    rugged = np.array(
        [np.abs(np.diff(p, axis=1)).mean() + np.abs(np.diff(p, axis=0)).mean() for p in patches]
    )
    seafloor = wet >= _FIELD_WET_SHARE
    candidates = np.flatnonzero(seafloor & (rugged >= np.median(rugged[seafloor])))
    k = int(np.random.default_rng(seed).choice(candidates))
    return patches[k], starts[k]


def build_field(size_m: float, seed: int = 0) -> Terrain:
    """A field site: a square of side ``size_m`` of real bathymetry with rocks and chimneys.

    A 32 x 32-cell patch of the GEBCO 2022 grid :data:`FIELD_GEBCO` (about 15 km of seafloor,
    at least 90 % of it below sea level, from the more rugged half of such patches; the seed
    picks it) is stretched to the site and resampled with a bicubic spline every
    :data:`FIELD_GRID_M`; its relief is chosen to leave 2 % of the floor steeper than 30 deg,
    within 0.02-0.06 of the side, and an fBm texture of 0.05 m rms is added. On
    the gentler floor (under 20 deg) stand rocks wider at the top than at the foot (radii
    0.3-0.9 m, 4 per 1,000 m^2) and hydrothermal chimneys 0.9-2 m tall,
    half of them with overhanging flanges (1.5 per 1,000 m^2), welded to the floor as on
    ``rough`` and ``vents``. The site lies at x in [0, L], y in [-L/2, L/2], its lowest point
    ``relief + 4`` m deep.

    Raises
    ------
    FileNotFoundError
        If the shared GEBCO grid is absent (it lives outside the project).
    ValueError
        If ``size_m`` is not in [10, 1000] m.
    """
    if not (np.isfinite(size_m) and 10.0 <= size_m <= 1000.0):
        raise ValueError(f"size_m={size_m} must be in [10, 1000] m")
    rng = np.random.default_rng(seed)
    patch, (j0, i0) = _field_patch(seed)
    h = FIELD_GRID_M
    count = _count(size_m, h)
    xs = np.linspace(0.0, size_m, count + 1)
    ys = np.linspace(-size_m / 2, size_m / 2, count + 1)
    n = patch.shape[0]
    unit = _stretched(patch, xs, ys)
    gy, gx = np.gradient(unit, h)
    grade = np.quantile(np.hypot(gx, gy), 1.0 - _FIELD_STEEP_SHARE)
    relief_m = float(np.clip(np.tan(np.deg2rad(_FIELD_STEEP_DEG)) / grade, 0.02, 0.06) * size_m)
    z = -(relief_m + 4.0) + relief_m * unit + _fbm(unit.shape, h, rng, 0.05, min_wavelength_m=1.5)
    x2, y2 = np.meshgrid(xs, ys)
    slope_deg = np.degrees(np.arctan(np.hypot(*np.gradient(z, h))))
    bounds = (0.0, float(size_m), -size_m / 2, size_m / 2)

    def gentle(c: np.ndarray, r: float = 1.0) -> bool:
        near = (np.abs(x2 - c[0]) <= r) & (np.abs(y2 - c[1]) <= r)
        return bool(slope_deg[near].max() < _FIELD_OBJECT_MAX_SLOPE_DEG)

    area = size_m**2
    n_rocks = max(1, int(round(_FIELD_ROCKS_PER_M2 * area)))
    n_chimneys = max(1, int(round(_FIELD_CHIMNEYS_PER_M2 * area)))
    r_rock = rng.uniform(0.3, 0.9, n_rocks)
    flanges = (rng.random(n_chimneys) < 0.5) * rng.integers(1, 3, n_chimneys)
    reach = np.concatenate([1.6 * r_rock, np.where(flanges > 0, 0.8, 0.45)])
    centres = _place(rng, reach, 1.0, 0.3, bounds_xy_m=bounds, allowed=gentle)
    for c, r in zip(centres, reach, strict=True):
        z = _seat(x2, y2, z, c, r + 0.1)
    floor = _Floor(xs, ys, z)
    objects = [
        _random_rock(rng, floor, c, r) for c, r in zip(centres[:n_rocks], r_rock, strict=True)
    ]
    objects += [
        _chimney(rng, floor, c, rng.uniform(0.9, 2.0), int(k))
        for c, k in zip(centres[n_rocks:], flanges, strict=True)
    ]
    # the hole's margin must exceed a cell's half-diagonal (0.14 m), or a foot pokes out of it
    mesh = _floor_with_objects(floor, objects, margin_m=0.2, max_edge_m=FIELD_MAX_EDGE_M)
    lat0, lon0 = 35.366666666667 + j0 / 240, 23.4625 + i0 / 240
    description = (
        f"Field site {size_m:g} m x {size_m:g} m (seed {seed}): GEBCO 2022 bathymetry, patch "
        f"{lat0:.3f}-{lat0 + n / 240:.3f} N, {lon0:.3f}-{lon0 + n / 240:.3f} E, stretched to the "
        f"site with {relief_m:.1f} m of relief; {n_rocks} overhanging rocks and {n_chimneys} "
        f"chimneys ({int((flanges > 0).sum())} with flanges)."
    )
    return Terrain(f"field{size_m:g}", mesh, bounds, description)


def build_field20(seed: int = 0) -> Terrain:
    """:func:`build_field` at 20 m (about 20 k faces; for tests)."""
    return build_field(20.0, seed)


def build_field50(seed: int = 0) -> Terrain:
    """:func:`build_field` at 50 m (about 125 k faces)."""
    return build_field(50.0, seed)


def build_field100(seed: int = 0) -> Terrain:
    """:func:`build_field` at 100 m (about 500 k faces)."""
    return build_field(100.0, seed)


def build_field200(seed: int = 0) -> Terrain:
    """:func:`build_field` at 200 m (about 2 M faces; plans in tiles)."""
    return build_field(200.0, seed)
