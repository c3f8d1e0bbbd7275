"""On-site mesh generation from the survey's point cloud (the paper's Fig. 2), and its accuracy
against the ground truth.

The steps, each its own function with its parameters in a frozen dataclass:

0. :func:`voxel_thin` - one point (the centroid) per voxel of a few cm. Not in Fig. 2; it is
   here because the raw light-section cloud is dense (returns a few mm apart along each laser
   line, ~0.5 M points for the tank) and a k-nearest-neighbour query over all of it takes
   seconds on a 2-core machine, while the mesh needs only a point every few cm.
1. :func:`remove_noise` - statistical outlier removal plus a radius-density filter.
2. :func:`triangulate` - 2.5-D Delaunay triangulation on x-y, dropping slivers and gap bridges.
3. :func:`decimate` - quadric error metric decimation.
4. :func:`split_long_edges` - conforming edge bisection until every edge is short enough to
   be captured in one image.

:func:`reconstruct_mesh` chains them; :func:`reconstruct_mesh_timed` also reports each step's
time and point counts.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import Delaunay, QhullError, cKDTree

from replan.clearance import ClearanceField
from replan.mesh import Mesh

if TYPE_CHECKING:
    import pandas as pd

    from replan.terrain import Terrain

__all__ = [
    "ThinParams",
    "NoiseParams",
    "NOISE_METHODS",
    "TriangulateParams",
    "DecimateParams",
    "ReconstructParams",
    "Reconstruction",
    "ReconstructionError",
    "voxel_thin",
    "OnlineThin",
    "remove_noise",
    "grid_thin_xy",
    "top_layer",
    "triangulate",
    "decimate",
    "split_long_edges",
    "reconstruct_mesh",
    "reconstruct_mesh_timed",
    "reconstruction_error",
    "sample_surface",
    "distance_to_mesh",
    "measure_tank",
    "tank_tables",
]


# -- parameters -----------------------------------------------------------------------------------
def _positive(owner: str, label: str, value: float) -> None:
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{owner}: {label}={value} must be positive and finite")


def _count_at_least(owner: str, label: str, value: int, low: int) -> None:
    if int(value) != value or value < low:
        raise ValueError(f"{owner}: {label}={value} must be an integer >= {low}")


@dataclass(frozen=True)
class ThinParams:
    """Voxel-grid thinning: the centroid of the points in each cube of side ``voxel_m``."""

    voxel_m: float = 0.02

    def __post_init__(self) -> None:
        _positive("ThinParams", "voxel_m", self.voxel_m)


#: The outlier filters :func:`remove_noise` offers (``NoiseParams.method``).
NOISE_METHODS = ("pcl", "support")


@dataclass(frozen=True)
class NoiseParams:
    """Outlier removal (see :func:`remove_noise`).

    Parameters
    ----------
    k_neighbours : int
        Neighbours whose mean distance the statistical filter compares (>= 1; ``pcl`` only).
    std_ratio : float
        A point is an outlier if its mean neighbour distance exceeds the cloud's mean by more
        than this many standard deviations (> 0; ``pcl`` only).
    radius_m : float
        Radius of the density filter (> 0).
    min_neighbours : int
        Fewest other points within ``radius_m`` for a point to be kept (>= 1).
    method : str
        ``"pcl"`` (the default): the statistical and radius filters. ``"support"``: the radius
        filter and, instead of the statistical one (a threshold on the whole cloud's mean,
        which takes a wall seen sparsely beside a floor seen densely for noise), surface
        support: a laser line through the point (two others within ``line_radius_m``) or a
        plane of its ``plane_neighbours`` nearest that it lies on. One of
        :data:`NOISE_METHODS`.
    line_radius_m : float
        ``support``: a point whose second-nearest neighbour lies within this is on a laser line
        and kept (> 0). A light-section line samples a surface far more densely along it than
        the survey's sheets do across it (returns a voxel apart, sheets ~10 cm apart), so two
        neighbours a voxel or two away are what every line holds, on a sparse wall as on the
        floor, and what a floater a few cm off a surface lacks. A spacing:
        :meth:`ReconstructParams.for_cloud` scales it with the voxel.
    plane_neighbours : int
        ``support``: neighbours the plane of a point off any line is fitted to (>= 3).
    plane_tol_m : float
        ``support``: a point off any line is kept within this of its neighbours' plane (> 0):
        above the ranging noise of a voxel's centroid. A noise level, which
        :meth:`ReconstructParams.for_cloud` leaves as it is.
    plane_ratio : float
        ``support``: ... or within this many times the neighbours' RMS distance from their
        plane (> 0), which spares edges and corners, whose neighbours fit no plane well.
    """

    k_neighbours: int = 8
    std_ratio: float = 2.0
    radius_m: float = 0.08
    min_neighbours: int = 4
    method: str = "pcl"
    line_radius_m: float = 0.04
    plane_neighbours: int = 16
    plane_tol_m: float = 0.02
    plane_ratio: float = 3.0

    def __post_init__(self) -> None:
        _count_at_least("NoiseParams", "k_neighbours", self.k_neighbours, 1)
        _positive("NoiseParams", "std_ratio", self.std_ratio)
        _positive("NoiseParams", "radius_m", self.radius_m)
        _count_at_least("NoiseParams", "min_neighbours", self.min_neighbours, 1)
        if self.method not in NOISE_METHODS:
            raise ValueError(
                f"NoiseParams: method={self.method!r} is not one of "
                f"{', '.join(map(repr, NOISE_METHODS))}"
            )
        _positive("NoiseParams", "line_radius_m", self.line_radius_m)
        _count_at_least("NoiseParams", "plane_neighbours", self.plane_neighbours, 3)
        _positive("NoiseParams", "plane_tol_m", self.plane_tol_m)
        _positive("NoiseParams", "plane_ratio", self.plane_ratio)


@dataclass(frozen=True)
class TriangulateParams:
    """2.5-D Delaunay triangulation (see :func:`triangulate`).

    Parameters
    ----------
    cell_m : float
        Side of the x-y grid the cloud is thinned to first (> 0).
    max_edge_m : float
        Triangles with a horizontal edge longer than this bridge a gap in the data and are
        dropped (> cell_m).
    min_angle_deg : float
        Triangles whose smallest horizontal angle is under this are slivers and are dropped,
        in [0, 60).
    max_spike_m : float or None
        A thinned point farther than this from the least-squares plane of its ``spike_k``
        nearest neighbours, and farther than ``spike_ratio`` times their scatter about it, is a
        spike and is dropped (None: keep all). Backscatter a few cm off the surface passes the
        density filters of :func:`remove_noise`; alone in its cell it would become a spike.
    spike_k : int
        Neighbours of the spike test (>= 3).
    spike_ratio : float
        See ``max_spike_m`` (> 0); it spares points on edges and corners, whose neighbours fit
        no plane well.
    roof_cell_m : float or None
        Side of the x-y cells of the overhang test (:func:`top_layer`): in each, the points
        below a vertical gap of more than ``roof_gap_m`` with at least :data:`ROOF_MIN_POINTS`
        points (and :data:`ROOF_MIN_FRACTION` of the cell's) above it lie under a roof and are
        dropped before thinning (None, the default: keep all; 0.2 m suits Tri-TON's surveys).
        Off by default for now: on it changes the benchmark terrains' reconstructions (canyon's
        mean error 0.88 -> 0.97 cm in the ideal profile), and the committed results are from
        without it; ``max_split_growth`` rejects the worst overhangs either way. Without it the
        floor under a mushroom-shaped rock's cap and the cap mix into steep zig-zag faces,
        which splitting long edges multiplies (3-20x the true mesh's faces).
    roof_gap_m : float
        See ``roof_cell_m`` (> 0).
    """

    cell_m: float = 0.05
    max_edge_m: float = 0.3
    min_angle_deg: float = 3.0
    max_spike_m: float | None = 0.02
    spike_k: int = 8
    spike_ratio: float = 4.0
    roof_cell_m: float | None = None
    roof_gap_m: float = 0.3

    def __post_init__(self) -> None:
        _positive("TriangulateParams", "cell_m", self.cell_m)
        _positive("TriangulateParams", "max_edge_m", self.max_edge_m)
        if self.max_edge_m <= self.cell_m:
            raise ValueError(
                f"TriangulateParams: max_edge_m={self.max_edge_m} must exceed "
                f"cell_m={self.cell_m}, or every triangle would be dropped"
            )
        if not (np.isfinite(self.min_angle_deg) and 0.0 <= self.min_angle_deg < 60.0):
            raise ValueError(
                f"TriangulateParams: min_angle_deg={self.min_angle_deg} must be in [0, 60)"
            )
        if self.max_spike_m is not None:
            _positive("TriangulateParams", "max_spike_m", self.max_spike_m)
        _count_at_least("TriangulateParams", "spike_k", self.spike_k, 3)
        _positive("TriangulateParams", "spike_ratio", self.spike_ratio)
        if self.roof_cell_m is not None:
            _positive("TriangulateParams", "roof_cell_m", self.roof_cell_m)
        _positive("TriangulateParams", "roof_gap_m", self.roof_gap_m)


@dataclass(frozen=True)
class DecimateParams:
    """Quadric error metric decimation (see :func:`decimate`).

    Give ``target_faces`` or ``target_reduction`` (the fraction of faces to remove), not both;
    ``target_faces`` wins when both are set. ``aggressiveness`` is fast-simplification's
    ``agg`` (0 careful .. 10 fast). ``preserve_border`` keeps the vertices on the mesh's open
    rim (its outline and holes) in place, so they neither shrink nor cut corners.
    """

    target_reduction: float | None = 0.8
    target_faces: int | None = None
    aggressiveness: float = 7.0
    preserve_border: bool = True

    def __post_init__(self) -> None:
        if self.target_faces is None and self.target_reduction is None:
            raise ValueError("DecimateParams: give target_faces or target_reduction")
        if self.target_faces is not None:
            _count_at_least("DecimateParams", "target_faces", self.target_faces, 1)
        if self.target_reduction is not None and not (0.0 <= self.target_reduction < 1.0):
            raise ValueError(
                f"DecimateParams: target_reduction={self.target_reduction} must be in [0, 1)"
            )
        if not (np.isfinite(self.aggressiveness) and 0.0 <= self.aggressiveness <= 10.0):
            raise ValueError(
                f"DecimateParams: aggressiveness={self.aggressiveness} must be in [0, 10]"
            )


#: The most x-y cells of the triangulation's grid over a cloud's horizontal extent before it is
#: meshed at a coarser grid (:meth:`ReconstructParams.for_cloud`). A tank-size cloud (12 m x
#: 6.8 m: 33 k cells of 5 cm) and field20's (160 k) are below it and unchanged. On field50's
#: `sea` survey at 3 m (`replan bench field --terrain field50`, side by side: 1 M cells, a factor
#: of 2 in the lengths) the reconstruction took 97 s instead of 201 s, 247 k faces instead of
#: 464 k, mean error 17.4 cm instead of 16.9 (p95 64.5 and 64.7 cm). A module constant, not a
#: field of the parameters, so that the run ids of the committed experiments (which hash the
#: parameters) stay what they were.
MAX_CELLS = 250_000


@dataclass(frozen=True)
class ReconstructParams:
    """Parameters of every step of :func:`reconstruct_mesh`.

    ``max_edge_m`` is :func:`split_long_edges`' limit: 0.3 m keeps every face well inside one
    image (the downward camera sees 2.6 m x 1.9 m from 2 m).

    ``max_split_growth``: splitting long edges may multiply the decimated mesh's faces by at
    most this (None: no limit). The benchmark terrains grow 1.2-2x; a cloud with surfaces at
    several heights over the same x-y that the overhang test (``TriangulateParams.
    roof_cell_m``) missed makes steep zig-zag faces that grow 5-20x, and the reconstruction is
    rejected with that reason rather than handing the planners a mesh many times the true one's
    size (planning time grows with the faces).

    A cloud whose x-y extent holds more than :data:`MAX_CELLS` cells of the triangulation's
    grid is meshed at a coarser one (:meth:`for_cloud`).
    """

    thin: ThinParams = field(default_factory=ThinParams)
    noise: NoiseParams = field(default_factory=NoiseParams)
    triangulate: TriangulateParams = field(default_factory=TriangulateParams)
    decimate: DecimateParams = field(default_factory=DecimateParams)
    max_edge_m: float = 0.3
    max_split_growth: float | None = 5.0

    def for_cloud(self, points: np.ndarray, max_cells: int | None = None) -> ReconstructParams:
        """These parameters, or, where the cloud's x-y extent holds more than ``max_cells``
        (default :data:`MAX_CELLS`; 0: no limit) cells of ``triangulate.cell_m``, the point
        steps' lengths (``thin.voxel_m``, ``noise.radius_m``, ``noise.line_radius_m``,
        ``triangulate.cell_m``, ``triangulate.max_edge_m``) grown by the one factor that brings
        it to ``max_cells``.

        A field site's cloud is tens of millions of points: meshed this way, the mesh is
        coarser before its long edges are split (``max_edge_m`` stays), and the planners get
        a mesh whose size grows with the site, not with the laser's density. Its faces are
        k^2 larger before the split, which multiplies them by up to k^2 more: so does
        ``max_split_growth``.
        """
        if len(points) == 0:
            return self
        return self.for_span(np.ptp(np.asarray(points)[:, :2], axis=0), max_cells)

    def for_span(self, span_xy_m, max_cells: int | None = None) -> ReconstructParams:
        """:meth:`for_cloud` for a cloud spanning ``span_xy_m`` (x, y) metres: a site's area
        before its survey (the voxel size a survey thins at as it logs, :class:`OnlineThin`)."""
        limit = MAX_CELLS if max_cells is None else int(max_cells)
        if limit < 0:
            raise ValueError(f"max_cells={max_cells} must be >= 0 (0: no limit)")
        if limit == 0:
            return self
        cells = float(np.prod(np.asarray(span_xy_m, np.float64))) / self.triangulate.cell_m**2
        if cells <= limit:
            return self
        k = float(np.sqrt(cells / limit))
        tri = self.triangulate
        # faces k^2 larger before the split to max_edge_m: it multiplies them by up to k^2 more
        growth = None if self.max_split_growth is None else self.max_split_growth * k * k
        return dataclasses.replace(
            self,
            max_split_growth=growth,
            thin=dataclasses.replace(self.thin, voxel_m=self.thin.voxel_m * k),
            noise=dataclasses.replace(
                self.noise,
                radius_m=self.noise.radius_m * k,
                line_radius_m=self.noise.line_radius_m * k,
            ),
            triangulate=dataclasses.replace(
                tri, cell_m=tri.cell_m * k, max_edge_m=tri.max_edge_m * k
            ),
        )

    def __post_init__(self) -> None:
        for label, kind in (
            ("thin", ThinParams),
            ("noise", NoiseParams),
            ("triangulate", TriangulateParams),
            ("decimate", DecimateParams),
        ):
            if not isinstance(getattr(self, label), kind):
                raise ValueError(
                    f"ReconstructParams: {label} must be a {kind.__name__}; "
                    f"got {type(getattr(self, label)).__name__}"
                )
        _positive("ReconstructParams", "max_edge_m", self.max_edge_m)
        if self.max_split_growth is not None and not (
            np.isfinite(self.max_split_growth) and self.max_split_growth >= 1
        ):
            raise ValueError(
                f"ReconstructParams: max_split_growth={self.max_split_growth} must be None or >= 1"
            )


# -- input checks ---------------------------------------------------------------------------------
def _as_cloud(points: np.ndarray, name: str = "points") -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name} must have shape (P, 3); got {p.shape}")
    bad = ~np.isfinite(p).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"{name} holds {int(bad.sum())} non-finite points (NaN or inf); first is point {i}: "
            f"{p[i].tolist()}"
        )
    return p


def _check_spread_xy(p: np.ndarray, name: str = "points") -> None:
    if p.shape[0] < 3:
        raise ValueError(f"{name}: a mesh needs at least 3 points; got {p.shape[0]}")
    xy = p[:, :2] - p[:, :2].mean(axis=0)
    sv = np.linalg.svd(xy, compute_uv=False)
    if sv[0] == 0 or sv[-1] <= 1e-9 * sv[0]:
        raise ValueError(
            f"{name}: all {p.shape[0]} points are collinear in x-y (singular values "
            f"{sv[0]:.3g}, {sv[-1]:.3g}); a 2.5-D triangulation needs them spread in a plane"
        )


# -- step 0: thinning -----------------------------------------------------------------------------
def voxel_thin(
    points: np.ndarray, params: ThinParams | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Replace the points in each voxel by their centroid.

    Parameters
    ----------
    points : (P, 3) float64
    params : ThinParams, optional

    Returns
    -------
    thinned : (Q, 3) float64
        One centroid per occupied voxel, in order of the voxel's key.
    counts : (Q,) int64
        Points that fell in each voxel.
    """
    params = ThinParams() if params is None else params
    p = _as_cloud(points)
    if p.shape[0] == 0:
        return np.zeros((0, 3)), np.zeros(0, np.int64)
    group, _ = _grid_groups(p, params.voxel_m)
    counts = np.bincount(group)
    centroid = np.column_stack([np.bincount(group, weights=p[:, k]) / counts for k in range(3)])
    return centroid, counts.astype(np.int64)


class OnlineThin:
    """Voxel thinning of a cloud that arrives a piece at a time, as a vehicle thins its laser
    returns while it logs them: a field site's survey is tens of millions of returns (field100:
    81 M, 4 GB as :class:`~replan.survey.SurveyLog` holds them), its thinned cloud a few.

    The centroid of the returns in each cube of side ``voxel_m`` of a grid anchored at the
    world's origin (a grid fixed before the first return; :func:`voxel_thin` anchors its grid
    at the cloud's lowest corner, known only at the end), in order of the voxel's (i, j, k).
    Each piece is reduced to its voxels as it comes; voxels met by several pieces (a track's
    neighbour, a crossing) are merged at the end.

    Each voxel also keeps the index of its first return (lowest ``order`` given with it) and
    how many of its returns were flagged (:meth:`add`'s ``flags``).
    """

    #: Voxel indices per axis: +-2^20 (84 km at 8 cm), packed into one int64 key.
    _BITS = 21

    def __init__(self, voxel_m: float):
        _positive("OnlineThin", "voxel_m", voxel_m)
        self.voxel_m = float(voxel_m)
        self._parts: list[tuple[np.ndarray, ...]] = []

    def _keys(self, p: np.ndarray) -> np.ndarray:
        half = 1 << (self._BITS - 1)
        ijk = np.floor(p / self.voxel_m).astype(np.int64)
        if ijk.size and (np.abs(ijk).max() >= half):
            raise ValueError(
                f"OnlineThin: a point lies more than {half * self.voxel_m:.0f} m from the origin"
            )
        ijk += half
        return (ijk[:, 0] << (2 * self._BITS)) | (ijk[:, 1] << self._BITS) | ijk[:, 2]

    @staticmethod
    def _reduce(key, sums, count, flagged, first):
        """One row per distinct key (sorted): sums, counts and flags added, the first kept
        (sums in the rows' order within a key: the same input, the same sums)."""
        order = np.argsort(key)
        sorted_key = key[order]
        new = np.r_[True, sorted_key[1:] != sorted_key[:-1]]
        start = np.flatnonzero(new)
        group = np.empty(len(key), np.int64)
        group[order] = np.cumsum(new) - 1
        m = len(start)
        return (
            sorted_key[start],
            np.column_stack(
                [np.bincount(group, weights=sums[:, c], minlength=m) for c in range(3)]
            ),
            np.bincount(group, weights=count, minlength=m).astype(np.int64),
            np.bincount(group, weights=flagged, minlength=m).astype(np.int64),
            np.minimum.reduceat(first[order], start),
        )

    def add(self, points: np.ndarray, order: np.ndarray, flags: np.ndarray) -> None:
        """Thin one piece: points (n, 3), each return's place in the whole log (n,) int64
        (unique, e.g. the ray's index) and a flag per return (n,) bool."""
        p = _as_cloud(points)
        if p.shape[0] == 0:
            return
        n = p.shape[0]
        self._parts.append(
            self._reduce(
                self._keys(p),
                p,
                np.ones(n, np.int64),
                np.asarray(flags, bool).astype(np.int64),
                np.asarray(order, np.int64),
            )
        )

    def result(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """centroids (Q, 3) float64, counts (Q,) int64 (returns per voxel), flagged (Q,) int64
        (flagged returns per voxel), first (Q,) int64 (the ``order`` of its first return)."""
        if not self._parts:
            z = np.zeros(0, np.int64)
            return np.zeros((0, 3)), z, z.copy(), z.copy()
        merged = self._reduce(*(np.concatenate(c) for c in zip(*self._parts, strict=True)))
        self._parts = [merged]
        _, sums, count, flagged, first = merged
        return sums / count[:, None], count, flagged, first


def _grid_groups(p: np.ndarray, cell_m: float) -> tuple[np.ndarray, int]:
    """(P,) int64 group index per point for a grid of ``cell_m`` over p's columns."""
    ijk = np.floor((p - p.min(axis=0)) / cell_m).astype(np.int64)
    dims = ijk.max(axis=0) + 1
    if float(np.prod(dims.astype(np.float64))) < 2**62:
        key = np.ravel_multi_index(ijk.T, dims)
        uniq, group = np.unique(key, return_inverse=True)
    else:  # pragma: no cover - clouds kilometres wide at mm cells
        uniq, group = np.unique(ijk, axis=0, return_inverse=True)
    return group.ravel(), len(uniq)


# -- step 1: noise removal ------------------------------------------------------------------------
def remove_noise(
    points: np.ndarray, params: NoiseParams | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Remove outliers: statistical outlier removal and a radius-density filter
    (``params.method="pcl"``), or the radius filter and a test of each point's surface support
    (``"support"``).

    The paper cites "Sun's method" [4] plus "the spatial relations among the points"; we do not
    have that reference's text, so this implements the two standard filters of the Point Cloud
    Library instead, both of which remove what the light-section system's noise is - isolated
    returns from backscatter in the water column:

    * statistical outlier removal (Rusu et al., 2008, PCL ``StatisticalOutlierRemoval``): for
      each point, the mean distance to its ``k_neighbours`` nearest neighbours; points whose
      mean exceeds the cloud's mean by ``std_ratio`` standard deviations are outliers;
    * radius outlier removal (PCL ``RadiusOutlierRemoval``): points with fewer than
      ``min_neighbours`` others within ``radius_m`` are outliers (computed from the same
      nearest-neighbour query: the ``min_neighbours``-th neighbour must lie within the radius).

    A point is kept if it passes both (``method="pcl"``). Both thresholds are local-density
    tests, so on a cloud of very uneven density (thin it first, see :func:`voxel_thin`) sparse
    but real surfaces such as far walls can go too - as the paper saw ("the surface of the wall
    disappeared partly") - while backscatter a few cm short of a surface passes them: the
    surface itself gives it its neighbours.

    ``method="support"`` keeps the radius filter, drops the statistical one (its threshold is
    the whole cloud's, so a wall seen sparsely beside a floor seen densely falls out of it),
    and asks each point for surface support instead (:func:`_surface_support`): a laser line
    through it (its second-nearest neighbour within ``line_radius_m``: consecutive returns of
    one sheet lie a voxel apart, on a sparsely seen wall as on the floor), else a plane of its
    ``plane_neighbours`` nearest that it lies on (within ``plane_tol_m``, or ``plane_ratio``
    times their scatter about it, which spares edges and corners). A floater a few cm above
    the floor or in front of a wall has neither: its neighbours lie on the surface and it lies
    off their plane. The test uses no sensor pose: one along each return's ray (surface seen
    behind it by neighbouring rays) would need each voxel's laser origin, and at sea it takes
    the nearer of two misregistered sheets of one surface for floaters in front of the other.
    ``"pcl"`` stays the default: on the benchmark terrains' surveys ``"support"`` keeps a half
    to two thirds of the backscatter PCL keeps, but drops a few more of the sparsest wall
    returns, and neither changes the mesh's error or its coverage beyond a survey's noise.

    Parameters
    ----------
    points : (P, 3) float64
    params : NoiseParams, optional

    Returns
    -------
    kept_points : (K, 3) float64
    kept_mask : (P,) bool

    Raises
    ------
    ValueError
        On non-finite points, a wrong shape, or no more points than the neighbours asked for.
    """
    params = NoiseParams() if params is None else params
    p = _as_cloud(points)
    n = p.shape[0]
    if params.method == "support":
        k = max(params.min_neighbours, 2)
        asked = (
            f"min_neighbours={params.min_neighbours}, plane_neighbours={params.plane_neighbours}"
        )
        need = max(k, params.plane_neighbours)
    else:
        k = need = max(params.k_neighbours, params.min_neighbours)
        asked = f"k_neighbours={params.k_neighbours}, min_neighbours={params.min_neighbours}"
    if n <= need:
        raise ValueError(f"remove_noise needs more than {need} points ({asked}); got {n}")
    # an unbalanced, uncompacted tree builds and queries faster on survey clouds (measured 1.7x)
    tree = cKDTree(p, balanced_tree=False, compact_nodes=False)
    dist, _ = tree.query(p, k=k + 1, workers=-1)
    dist = dist[:, 1:]  # the first neighbour is the point itself
    keep = dist[:, params.min_neighbours - 1] <= params.radius_m
    if params.method == "support":
        off_line = np.flatnonzero(keep & (dist[:, 1] > params.line_radius_m))
        keep[off_line[~_surface_support(p, off_line, tree, params)]] = False
    else:
        mean_d = dist[:, : params.k_neighbours].mean(axis=1)
        keep &= mean_d <= mean_d.mean() + params.std_ratio * mean_d.std()
    return p[keep], keep


def _surface_support(
    p: np.ndarray, test: np.ndarray, tree: cKDTree, params: NoiseParams
) -> np.ndarray:
    """(T,) bool: whether each point ``p[test]`` lies on the plane of its
    ``params.plane_neighbours`` nearest others (not itself): within ``plane_tol_m`` of their
    least-squares plane, or within ``plane_ratio`` times their RMS distance from it."""
    if test.size == 0:
        return np.zeros(0, bool)
    k = params.plane_neighbours
    _, idx = tree.query(p[test], k=k + 1, workers=-1)
    nb = p[idx[:, 1:]]  # (T, k, 3), the point itself left out
    centre = nb.mean(axis=1)
    rel = nb - centre[:, None, :]
    eigval, eigvec = np.linalg.eigh(rel.transpose(0, 2, 1) @ rel / k)
    normal = eigvec[:, :, 0]  # eigenvalues ascend: the plane's normal comes first
    offset = np.abs(np.einsum("ni,ni->n", p[test] - centre, normal))
    scatter = np.sqrt(np.maximum(eigval[:, 0], 0.0))
    return (offset <= params.plane_tol_m) | (offset <= params.plane_ratio * scatter)


# -- step 2: triangulation ------------------------------------------------------------------------
#: :func:`top_layer`: a gap is a roof's underside only with at least this many points above it,
#: and this fraction of the cell's points: backscatter that survived the noise filters is a few
#: stray points above the surface, not a roof (without the fraction, the canyon's 'sea' survey
#: lost floor under such clusters: 139 cm worst error instead of 47).
ROOF_MIN_POINTS = 3
ROOF_MIN_FRACTION = 0.25


def top_layer(
    points: np.ndarray,
    cell_m: float,
    gap_m: float,
    min_points: int = ROOF_MIN_POINTS,
    min_fraction: float = ROOF_MIN_FRACTION,
) -> np.ndarray:
    """(P,) bool: the points of the top layer of each ``cell_m`` x-y cell, those above the
    highest vertical gap of more than ``gap_m`` among the cell's points that has at least
    ``min_points`` points, and ``min_fraction`` of the cell's, above it (all points of a cell
    without one).

    Under an overhang (a roof over a cave, the cap of a mushroom-shaped rock) a cell holds
    points on the roof and, seen obliquely under its rim, on the floor beneath, with nothing
    between; a 2.5-D surface holds one height per x-y, and the median of two layers is on
    neither (neighbouring cells then alternate between them: steep faces that splitting long
    edges multiplies). The roof is what the vehicle must keep clear of, so it is kept. A wall's
    points run all the way up it (no gap), so a wall is unchanged.
    """
    p = _as_cloud(points)
    _positive("top_layer", "cell_m", cell_m)
    _positive("top_layer", "gap_m", gap_m)
    if p.shape[0] == 0:
        return np.zeros(0, bool)
    group, n_groups = _grid_groups(p[:, :2], cell_m)
    order = np.lexsort((p[:, 2], group))
    g, z = group[order], p[order, 2]
    position = np.arange(order.size)
    size = np.bincount(g, minlength=n_groups)
    end = np.cumsum(size)  # one past each cell's last point
    # a gap above sorted point i of its cell: the next point is in the same cell, gap_m higher,
    # with min_points of the cell above it
    gap = np.r_[(g[1:] == g[:-1]) & (np.diff(z) > gap_m), False]
    gap &= end[g] - position - 1 >= np.maximum(min_points, min_fraction * size[g])
    last_gap = np.full(n_groups, -1, np.int64)
    np.maximum.at(last_gap, g[gap], position[gap])
    keep_sorted = position > last_gap[g]
    keep = np.empty(p.shape[0], bool)
    keep[order] = keep_sorted
    return keep


def grid_thin_xy(points: np.ndarray, cell_m: float) -> np.ndarray:
    """About one point per ``cell_m`` in x-y: the x-y centroid and the median z of a cell's points.

    Cells whose centroids lie within half a cell of each other (a laser line running along a
    cell boundary fills both cells' edges) are merged, so that no two output points are
    closer than that: two points a few mm apart in x-y with a few mm of noise in z would make
    steep faces on a flat floor. The median keeps a cell robust to what noise is left; at a
    vertical wall a cell holds points all up the wall and its median sits half way, so the wall
    becomes two steep faces a cell wide (a 2.5-D surface cannot hold a vertical face).

    Parameters
    ----------
    points : (P, 3) float64
    cell_m : float

    Returns
    -------
    (Q, 3) float64
    """
    p = _as_cloud(points)
    _positive("grid_thin_xy", "cell_m", cell_m)
    if p.shape[0] == 0:
        return np.zeros((0, 3))
    group, n_groups = _grid_groups(p[:, :2], cell_m)
    counts = np.bincount(group, minlength=n_groups)
    cx = np.bincount(group, weights=p[:, 0], minlength=n_groups) / counts
    cy = np.bincount(group, weights=p[:, 1], minlength=n_groups) / counts
    pairs = cKDTree(np.column_stack([cx, cy])).query_pairs(0.5 * cell_m, output_type="ndarray")
    if len(pairs):
        graph = coo_matrix(
            (np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n_groups, n_groups)
        )
        n_groups, merged = connected_components(graph, directed=False)
        group = merged[group]
        counts = np.bincount(group, minlength=n_groups)
        cx = np.bincount(group, weights=p[:, 0], minlength=n_groups) / counts
        cy = np.bincount(group, weights=p[:, 1], minlength=n_groups) / counts
    order = np.lexsort((p[:, 2], group))
    start = np.r_[0, np.cumsum(counts)[:-1]]
    z_sorted = p[order, 2]
    lo = z_sorted[start + (counts - 1) // 2]
    hi = z_sorted[start + counts // 2]
    return np.column_stack([cx, cy, 0.5 * (lo + hi)])


def triangulate(points: np.ndarray, params: TriangulateParams | None = None) -> Mesh:
    """A 2.5-D triangle mesh of a cloud: Delaunay triangulation of its x-y projection.

    The cloud is first thinned to one point per ``cell_m`` x-y cell (:func:`grid_thin_xy`) and
    spikes are dropped (see ``TriangulateParams.max_spike_m``). Triangles with a horizontal
    edge longer than ``max_edge_m`` (they bridge holes in the data, e.g. laser shadows behind a
    target, or the concave parts of the hull) and slivers (smallest horizontal angle under
    ``min_angle_deg``) are dropped, as are degenerate faces. Every face
    is wound so that its normal points up (n_z > 0).

    A 2.5-D mesh holds one height per x-y position: it cannot represent overhangs (under a
    roof only the roof is kept, see ``TriangulateParams.roof_cell_m``), and a vertical wall
    becomes a band of steep faces one cell wide.

    Parameters
    ----------
    points : (P, 3) float64
    params : TriangulateParams, optional

    Returns
    -------
    Mesh

    Raises
    ------
    ValueError
        On fewer than 3 points, points collinear in x-y, NaNs, or if no triangle survives.
    """
    params = TriangulateParams() if params is None else params
    p = _as_cloud(points)
    _check_spread_xy(p)
    if params.roof_cell_m is not None:
        p = p[top_layer(p, params.roof_cell_m, params.roof_gap_m)]
    q = grid_thin_xy(p, params.cell_m)
    if q.shape[0] < 3:
        raise ValueError(
            f"triangulate: the cloud thins to {q.shape[0]} point(s) on a {params.cell_m} m grid; "
            f"a mesh needs at least 3 (use a smaller cell_m)"
        )
    if params.max_spike_m is not None and q.shape[0] > params.spike_k:
        q = q[~_spikes(q, params)]
    _check_spread_xy(q, name="thinned points")
    try:
        tri = Delaunay(q[:, :2]).simplices.astype(np.int64)
    except QhullError as exc:  # pragma: no cover - caught by the collinearity check above
        raise ValueError(f"triangulate: Delaunay triangulation failed: {exc}") from exc
    xy = q[:, :2][tri]  # (F, 3, 2)
    e = xy[:, [1, 2, 0]] - xy  # edges a->b, b->c, c->a
    length = np.linalg.norm(e, axis=2)
    cross = e[:, 0, 0] * e[:, 2, 1] - e[:, 0, 1] * e[:, 2, 0]  # (b-a) x (c-a) * -1
    signed = -cross  # twice the signed x-y area
    area2 = np.abs(signed)
    # smallest angle: opposite the shortest edge; sin(angle) = 2A / (product of the other two)
    with np.errstate(divide="ignore", invalid="ignore"):
        longest_two = np.sort(length, axis=1)[:, 1:].prod(axis=1)
        sin_min = np.where(longest_two > 0, area2 / longest_two, 0.0)
    keep = (length.max(axis=1) <= params.max_edge_m) & (
        sin_min >= np.sin(np.deg2rad(params.min_angle_deg))
    )
    tri = tri[keep]
    flip = signed[keep] < 0
    tri[flip] = tri[flip][:, ::-1]
    if tri.shape[0] == 0:
        raise ValueError(
            f"triangulate: no triangle survives max_edge_m={params.max_edge_m} and "
            f"min_angle_deg={params.min_angle_deg} on {q.shape[0]} thinned points"
        )
    return _clean(Mesh(q, tri))


def _spikes(q: np.ndarray, params: TriangulateParams) -> np.ndarray:
    """(Q,) bool: points far from the plane fitted to their neighbours (not to themselves)."""
    _, idx = cKDTree(q, balanced_tree=False, compact_nodes=False).query(
        q, k=params.spike_k + 1, workers=-1
    )
    nb = q[idx[:, 1:]]  # (Q, k, 3), the point itself left out
    centre = nb.mean(axis=1)
    rel = nb - centre[:, None, :]
    eigval, eigvec = np.linalg.eigh(rel.transpose(0, 2, 1) @ rel / params.spike_k)
    normal = eigvec[:, :, 0]  # eigenvalues ascend: the plane's normal comes first
    offset = np.abs(np.einsum("ni,ni->n", q - centre, normal))
    scatter = np.sqrt(np.maximum(eigval[:, 0], 0.0))
    return (offset > params.max_spike_m) & (offset > params.spike_ratio * scatter)


def _clean(mesh: Mesh) -> Mesh:
    """Drop degenerate faces and unused vertices."""
    used = np.zeros(mesh.n_vertices, bool)
    used[mesh.faces.ravel()] = True
    if mesh.degenerate.any() or not used.all():
        return mesh.without_faces(mesh.degenerate)
    return mesh


# -- step 3: decimation ---------------------------------------------------------------------------
def decimate(mesh: Mesh, params: DecimateParams | None = None) -> Mesh:
    """Reduce the face count with quadric error metrics (Garland & Heckbert, 1997).

    Uses ``fast_simplification.simplify`` (Sven Forstmann's Fast-Quadric-Mesh-Simplification).
    Degenerate faces the collapses leave are dropped and, if every input face pointed up (a
    2.5-D mesh, as :func:`triangulate` makes), so are the few faces a collapse folds over
    (normal pointing down: a handful per 10 000 on the tank), so the result may hold slightly
    fewer faces than the target and a few pinholes.

    Parameters
    ----------
    mesh : Mesh
    params : DecimateParams, optional

    Returns
    -------
    Mesh
    """
    import fast_simplification

    params = DecimateParams() if params is None else params
    if params.target_faces is not None:
        if params.target_faces >= mesh.n_faces:
            return mesh
        kwargs = {"target_count": int(params.target_faces)}
    else:
        if params.target_reduction == 0.0:
            return mesh
        kwargs = {"target_reduction": float(params.target_reduction)}
    v, f = fast_simplification.simplify(
        np.array(mesh.vertices, dtype=np.float64, order="C"),  # a writable copy, as it needs
        np.array(mesh.faces, dtype=np.int32, order="C"),
        agg=float(params.aggressiveness),
        preserve_border=bool(params.preserve_border),
        **kwargs,
    )
    if len(f) == 0:
        raise ValueError(f"decimate: the target {kwargs} leaves no face of {mesh.n_faces}")
    out = Mesh(v, f)
    drop = out.degenerate
    if (mesh.normals[:, 2] > 0).all():
        drop = drop | (out.normals[:, 2] <= 0)  # folds: keep a 2.5-D mesh 2.5-D
    if drop.all():
        raise ValueError(f"decimate: the target {kwargs} leaves only degenerate or folded faces")
    return _clean(out.without_faces(drop)) if drop.any() else _clean(out)


# -- step 4: splitting long edges -----------------------------------------------------------------
def split_long_edges(mesh: Mesh, max_edge_m: float, max_rounds: int = 64) -> Mesh:
    """Bisect edges until none is longer than ``max_edge_m``; the surface is unchanged.

    Each round splits every edge longer than the limit at its midpoint, shared by both faces
    on it (so the mesh stays conforming: no T-junctions, unlike
    :meth:`Mesh.subdivided`), and re-triangulates each face by the number of its split edges
    (1 -> 2 faces, 2 -> 3, 3 -> 4, keeping the winding). New edges are never longer than the
    longest old edge of their face, so the rounds end.

    Parameters
    ----------
    mesh : Mesh
    max_edge_m : float
    max_rounds : int

    Returns
    -------
    Mesh
        Same area (to rounding), every edge <= ``max_edge_m``.
    """
    _positive("split_long_edges", "max_edge_m", max_edge_m)
    v = np.asarray(mesh.vertices, np.float64)
    f = np.asarray(mesh.faces, np.int64)
    for _ in range(max_rounds):
        fe = np.sort(f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        key, inverse = np.unique(fe[:, 0] * len(v) + fe[:, 1], return_inverse=True)
        edges = np.column_stack([key // len(v), key % len(v)])
        length = np.linalg.norm(v[edges[:, 0]] - v[edges[:, 1]], axis=1)
        long = length > max_edge_m
        if not long.any():
            return Mesh(v, f)
        mid_of_edge = np.full(len(edges), -1, np.int64)
        mid_of_edge[long] = len(v) + np.arange(int(long.sum()))
        v = np.concatenate([v, 0.5 * (v[edges[long, 0]] + v[edges[long, 1]])])
        face_mid = mid_of_edge[inverse.reshape(-1, 3)]  # (F, 3): midpoint of edge k, or -1
        n_split = (face_mid >= 0).sum(axis=1)
        out = [f[n_split == 0]]

        # rotate each face so that its split pattern starts at edge 0
        def rotated(
            sel: np.ndarray, r: np.ndarray, f: np.ndarray = f, face_mid: np.ndarray = face_mid
        ) -> tuple[np.ndarray, np.ndarray]:
            idx = (r[:, None] + np.arange(3)[None, :]) % 3
            rows = np.flatnonzero(sel)[:, None]
            return f[rows, idx], face_mid[rows, idx]

        one = n_split == 1
        if one.any():
            fv, fm = rotated(one, np.argmax(face_mid[one] >= 0, axis=1))
            a, b, c, m = fv[:, 0], fv[:, 1], fv[:, 2], fm[:, 0]
            out += [np.column_stack([a, m, c]), np.column_stack([m, b, c])]
        two = n_split == 2
        if two.any():
            unsplit = np.argmax(face_mid[two] < 0, axis=1)
            fv, fm = rotated(two, (unsplit + 1) % 3)  # edges 0 (a-b) and 1 (b-c) are split
            a, b, c, mab, mbc = fv[:, 0], fv[:, 1], fv[:, 2], fm[:, 0], fm[:, 1]
            out.append(np.column_stack([mab, b, mbc]))
            diag_a = np.linalg.norm(v[a] - v[mbc], axis=1) <= np.linalg.norm(v[mab] - v[c], axis=1)
            out.append(
                np.where(
                    diag_a[:, None], np.column_stack([a, mab, mbc]), np.column_stack([a, mab, c])
                )
            )
            out.append(
                np.where(
                    diag_a[:, None], np.column_stack([a, mbc, c]), np.column_stack([mab, mbc, c])
                )
            )
        three = n_split == 3
        if three.any():
            a, b, c = f[three, 0], f[three, 1], f[three, 2]
            mab, mbc, mca = face_mid[three, 0], face_mid[three, 1], face_mid[three, 2]
            out += [
                np.column_stack([a, mab, mca]),
                np.column_stack([mab, b, mbc]),
                np.column_stack([mca, mbc, c]),
                np.column_stack([mab, mbc, mca]),
            ]
        f = np.concatenate(out)
    raise ValueError(
        f"split_long_edges: edges still exceed max_edge_m={max_edge_m} after {max_rounds} rounds"
    )


# -- the chain ------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Reconstruction:
    """The result of :func:`reconstruct_mesh_timed`.

    Attributes
    ----------
    mesh : Mesh
    step_s : dict of str to float
        Wall-clock seconds of each step, in order: ``voxel_thin``, ``remove_noise``,
        ``triangulate``, ``decimate``, ``split_long_edges``.
    counts : dict of str to int
        ``points_in``, ``points_thinned``, ``points_denoised``, ``faces_triangulated``,
        ``faces_decimated``, ``faces``.
    denoised_points : (K, 3) float64
        The cloud the mesh was built from (after thinning and noise removal).
    """

    mesh: Mesh
    step_s: dict[str, float]
    counts: dict[str, int]
    denoised_points: np.ndarray

    @property
    def total_s(self) -> float:
        return float(sum(self.step_s.values()))


def reconstruct_mesh_timed(
    points: np.ndarray,
    params: ReconstructParams | None = None,
    max_cells: int | None = None,
    thinned: bool = False,
) -> Reconstruction:
    """:func:`reconstruct_mesh`, also returning each step's time and the counts between steps;
    ``max_cells`` as :meth:`ReconstructParams.for_cloud` takes it (default :data:`MAX_CELLS`).

    ``thinned``: the points are voxel centroids already, thinned at ``params.thin.voxel_m`` as
    they were logged (:class:`OnlineThin`, with the parameters the survey's area gave,
    :meth:`ReconstructParams.for_span`): ``params`` are taken as they are, the thinning step
    is skipped (0 s).

    Raises
    ------
    ValueError
        As the steps do: fewer than 3 points, collinear points, NaNs, bad parameters.
    """
    params = ReconstructParams() if params is None else params
    if not isinstance(params, ReconstructParams):
        raise ValueError(f"params must be a ReconstructParams; got {type(params).__name__}")
    p = _as_cloud(points)
    _check_spread_xy(p)
    params = params if thinned else params.for_cloud(p, max_cells)
    step_s: dict[str, float] = {}
    counts = {"points_in": int(p.shape[0])}

    t = time.perf_counter()
    sparse = p if thinned else voxel_thin(p, params.thin)[0]
    step_s["voxel_thin"] = time.perf_counter() - t
    counts["points_thinned"] = int(sparse.shape[0])

    t = time.perf_counter()
    denoised, _ = remove_noise(sparse, params.noise)
    step_s["remove_noise"] = time.perf_counter() - t
    counts["points_denoised"] = int(denoised.shape[0])

    t = time.perf_counter()
    mesh = triangulate(denoised, params.triangulate)
    step_s["triangulate"] = time.perf_counter() - t
    counts["faces_triangulated"] = mesh.n_faces

    t = time.perf_counter()
    mesh = decimate(mesh, params.decimate)
    step_s["decimate"] = time.perf_counter() - t
    counts["faces_decimated"] = mesh.n_faces

    t = time.perf_counter()
    mesh = _clean(split_long_edges(mesh, params.max_edge_m))
    step_s["split_long_edges"] = time.perf_counter() - t
    counts["faces"] = mesh.n_faces
    growth = mesh.n_faces / max(counts["faces_decimated"], 1)
    if params.max_split_growth is not None and growth > params.max_split_growth:
        raise ValueError(
            f"reconstruct: splitting edges longer than max_edge_m={params.max_edge_m} m made "
            f"{mesh.n_faces} faces of {counts['faces_decimated']} ({growth:.1f}x > "
            f"max_split_growth={params.max_split_growth:g}): the cloud holds surfaces at "
            "several heights over the same x-y (an overhang, a cave), which a 2.5-D mesh "
            "cannot represent; its steep zig-zag faces would give the planners a mesh many "
            "times the true one's size"
        )
    return Reconstruction(mesh, step_s, counts, denoised)


def reconstruct_mesh(
    points: np.ndarray, params: ReconstructParams | None = None, thinned: bool = False
) -> Mesh:
    """The mesh the vehicle builds on site from its point cloud (Fig. 2).

    Thin (voxel grid) -> remove noise -> 2.5-D Delaunay -> QEM decimation -> split long edges.
    The result has no degenerate face, every normal points up and no edge exceeds
    ``params.max_edge_m``.

    Parameters
    ----------
    points : (P, 3) float64
    params : ReconstructParams, optional
    thinned : bool
        The points were thinned as they were logged (:func:`reconstruct_mesh_timed`).

    Returns
    -------
    Mesh

    Raises
    ------
    ValueError
        On fewer than 3 points, points collinear in x-y, NaNs, or parameters out of range.
    """
    return reconstruct_mesh_timed(points, params, thinned=thinned).mesh


# -- accuracy -------------------------------------------------------------------------------------
def sample_surface(mesh: Mesh, n: int, seed: int | np.random.Generator = 0) -> np.ndarray:
    """(n, 3) float64 points uniformly distributed over the mesh's area (deterministic per seed)."""
    _count_at_least("sample_surface", "n", n, 1)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    cdf = np.cumsum(mesh.areas)
    face = np.minimum(np.searchsorted(cdf, rng.random(n) * cdf[-1], side="right"), mesh.n_faces - 1)
    u, w = rng.random(n), rng.random(n)
    flip = u + w > 1.0
    u, w = np.where(flip, 1.0 - u, u), np.where(flip, 1.0 - w, w)
    t = mesh.triangles[face]
    return t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + w[:, None] * (t[:, 2] - t[:, 0])


def distance_to_mesh(points: np.ndarray, mesh: Mesh, k: int = 16) -> np.ndarray:
    """Exact distance from each point to the nearest point of a mesh's surface: the uncapped
    :meth:`replan.clearance.ClearanceField.distance`.

    Parameters
    ----------
    points : (n, 3) float64
    mesh : Mesh
    k : int
        Candidate faces per point in the first pass (nearest centroids); points whose answer
        could lie on another face are settled exactly by a second pass, so ``k`` changes the
        speed, never the answer.

    Returns
    -------
    (n,) float64
    """
    return ClearanceField(mesh, cap_m=np.inf, nearest_faces=k).distance(_as_cloud(points))


@dataclass(frozen=True)
class ReconstructionError:
    """Distances between a reconstructed surface and the true one, metres.

    ``mean_m``, ``p95_m``, ``max_m`` pool both directions (symmetric). ``mesh_to_terrain_*``
    measure accuracy (how far what was built lies from the truth); ``terrain_to_mesh_*``
    completeness (how far the truth lies from what was built: large where nothing was seen).
    """

    mean_m: float
    p95_m: float
    max_m: float
    mesh_to_terrain_mean_m: float
    mesh_to_terrain_p95_m: float
    mesh_to_terrain_max_m: float
    terrain_to_mesh_mean_m: float
    terrain_to_mesh_p95_m: float
    terrain_to_mesh_max_m: float
    n_samples: int


def reconstruction_error(
    mesh: Mesh,
    terrain: Terrain | Mesh,
    n_samples: int = 20_000,
    seed: int = 0,
    within_xy_m: tuple[float, float, float, float] | None = None,
) -> ReconstructionError:
    """Distances between two surfaces, both directions, from area-weighted samples.

    ``n_samples`` points are drawn uniformly over each surface (fixed ``seed``); each is
    measured exactly to the other surface (:func:`distance_to_mesh`).

    Parameters
    ----------
    mesh : Mesh
        The reconstruction.
    terrain : Terrain or Mesh
        The ground truth.
    n_samples : int
        Samples per surface (before cropping).
    seed : int
    within_xy_m : (x_min, x_max, y_min, y_max), optional
        Keep only samples (on either surface) inside this horizontal box, e.g. the area the
        survey saw, or a patch of floor.

    Returns
    -------
    ReconstructionError

    Raises
    ------
    ValueError
        If no sample lies inside ``within_xy_m``.
    """
    truth = terrain if isinstance(terrain, Mesh) else terrain.mesh
    _count_at_least("reconstruction_error", "n_samples", n_samples, 1)
    rng_a, rng_b = np.random.default_rng(seed).spawn(2)
    a = sample_surface(mesh, n_samples, rng_a)
    b = sample_surface(truth, n_samples, rng_b)
    if within_xy_m is not None:
        x0, x1, y0, y1 = within_xy_m

        def inside(q: np.ndarray) -> np.ndarray:
            return (q[:, 0] >= x0) & (q[:, 0] <= x1) & (q[:, 1] >= y0) & (q[:, 1] <= y1)

        a, b = a[inside(a)], b[inside(b)]
        if len(a) == 0 or len(b) == 0:
            raise ValueError(
                f"reconstruction_error: no samples of the "
                f"{'reconstruction' if len(a) == 0 else 'ground truth'} lie within {within_xy_m}"
            )
    d_ab = distance_to_mesh(a, truth)
    d_ba = distance_to_mesh(b, mesh)
    both = np.concatenate([d_ab, d_ba])
    return ReconstructionError(
        mean_m=float(both.mean()),
        p95_m=float(np.percentile(both, 95)),
        max_m=float(both.max()),
        mesh_to_terrain_mean_m=float(d_ab.mean()),
        mesh_to_terrain_p95_m=float(np.percentile(d_ab, 95)),
        mesh_to_terrain_max_m=float(d_ab.max()),
        terrain_to_mesh_mean_m=float(d_ba.mean()),
        terrain_to_mesh_p95_m=float(np.percentile(d_ba, 95)),
        terrain_to_mesh_max_m=float(d_ba.max()),
        n_samples=int(len(both)),
    )


# -- the tank's dimensions (Tables III and IV) ----------------------------------------------------
_TANK_ROWS = (
    ("length of the target (a)", "cm"),
    ("length of the target (b)", "cm"),
    ("length of the target (c)", "cm"),
    ("theta", "deg"),
    ("gap between target 1 and 2", "cm"),
    ("vertical distance from floor", "cm"),
)

#: Cell of the 2-D profiles the features are fitted in, metres: a profile is thinned to one
#: point per cell first, so that a feature's inlier count measures how much of it was seen
#: (in 5 mm steps), not how often.
_PROFILE_CELL_M = 0.005
#: A fitted line's inliers lie within this of it, metres: above the ranging noise (5 mm) and
#: the depth noise (1 cm) of a laser sample, below the registration error between two routes
#: (several cm), so that a wall seen from two routes is two lines and the fit takes one.
_LINE_TOL_M = 0.02
#: Inliers of a line farther apart than this along it belong to separate features, metres.
_LINE_GAP_M = 0.15
#: The fewest profile points a feature's line must hold to be measured; with fewer, the
#: dimensions it gives are NaN (the paper's "-").
_MIN_FEATURE_POINTS = 20
#: Orientation classes of profile lines, degrees from the profile's first axis: "flat" below
#: the first, "steep" above the second, "inclined" between.
_FLAT_DEG, _STEEP_DEG = 15.0, 75.0


def _dense_level(values: np.ndarray, window_m: float = 0.02) -> float:
    """The densest level of 1-D values: the median of the ``window_m`` window that holds the
    most of them, refined as the median within half a window of it. A robust mode: outliers
    and a second, sparser sheet of the same surface (another route's) do not move it."""
    v = np.sort(np.asarray(values, np.float64))
    if v.size == 0:
        return float("nan")
    count = np.searchsorted(v, v + window_m, side="right") - np.arange(v.size)
    i = int(np.argmax(count))
    centre = float(np.median(v[i : i + count[i]]))
    near = v[np.abs(v - centre) <= window_m / 2.0]
    return float(np.median(near)) if near.size else centre


def _far_edge(values: np.ndarray, band_m: float = 0.02) -> float:
    """Where 1-D values end on their high side: the median of those within ``band_m`` of the
    99.8 % quantile (so that a few stray points do not move it)."""
    extreme = float(np.quantile(values, 0.998))
    return float(np.median(values[(values >= extreme - band_m) & (values <= extreme)]))


def _fit_floor(p: np.ndarray) -> tuple[np.ndarray, int]:
    """The floor as a plane z = c0 x + c1 y + c2, by iteratively trimmed least squares on the
    points about the cloud's densest height (the floor holds most of the returns); inliers lie
    within 3 robust standard deviations (at least 1 cm).

    Returns
    -------
    coefficients : (3,) float64
    n_inliers : int
    """
    z0 = _dense_level(p[:, 2])
    keep = np.abs(p[:, 2] - z0) <= 0.03
    coef = np.array([0.0, 0.0, z0])
    for _ in range(4):
        if keep.sum() < 3:
            break
        a = np.column_stack([p[keep, 0], p[keep, 1], np.ones(int(keep.sum()))])
        coef = np.linalg.lstsq(a, p[keep, 2], rcond=None)[0]
        r = p[:, 2] - (p[:, :2] @ coef[:2] + coef[2])
        mad = float(np.median(np.abs(r[keep])))
        keep = np.abs(r) <= max(0.01, 3.0 * 1.4826 * mad)
    return coef, int(keep.sum())


def _thin_2d(q: np.ndarray, cell_m: float) -> np.ndarray:
    """(m, 2) float64: the centroid of the points in each occupied ``cell_m`` cell of ``q``."""
    if q.shape[0] == 0:
        return np.zeros((0, 2))
    group, n_groups = _grid_groups(q, cell_m)
    counts = np.bincount(group, minlength=n_groups)
    return np.column_stack(
        [np.bincount(group, weights=q[:, k], minlength=n_groups) / counts for k in range(2)]
    )


@dataclass(frozen=True, eq=False)
class _Line:
    """A line fitted in a 2-D profile (u, v): its centre, unit direction (u >= 0), and the one
    contiguous run of inliers it was fitted to, (n, 2)."""

    centre: np.ndarray
    direction: np.ndarray
    inliers: np.ndarray

    @property
    def n(self) -> int:
        return int(self.inliers.shape[0])

    @property
    def angle_deg(self) -> float:
        """Angle to the profile's first axis, in [0, 90]."""
        return float(np.degrees(np.arctan2(abs(self.direction[1]), abs(self.direction[0]))))

    @property
    def kind(self) -> str:
        """``flat``, ``inclined`` or ``steep`` (see ``_FLAT_DEG``, ``_STEEP_DEG``)."""
        a = self.angle_deg
        return "flat" if a < _FLAT_DEG else "steep" if a > _STEEP_DEG else "inclined"

    @property
    def mean(self) -> np.ndarray:
        return self.inliers.mean(axis=0)

    def u_at(self, v: float) -> float:
        """First coordinate where the line crosses the second coordinate ``v``."""
        d = self.direction
        return float(self.centre[0] + (v - self.centre[1]) * d[0] / d[1])

    def v_at(self, u: float) -> float:
        """Second coordinate where the line crosses the first coordinate ``u``."""
        d = self.direction
        return float(self.centre[1] + (u - self.centre[0]) * d[1] / d[0])


def _tls(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Total-least-squares line through (m, 2) points: centre and unit direction (u >= 0)."""
    centre = q.mean(axis=0)
    _, _, vt = np.linalg.svd(q - centre, full_matrices=False)
    d = vt[0] if vt[0][0] >= 0 else -vt[0]
    return centre, d


def _longest_run(q: np.ndarray, centre: np.ndarray, d: np.ndarray) -> np.ndarray:
    """(m,) bool: the most populated run of points along direction ``d`` in which consecutive
    points are at most ``_LINE_GAP_M`` apart (one line's inliers may lie on two features)."""
    s = (q - centre) @ d
    order = np.argsort(s)
    run = np.r_[0, np.cumsum(np.diff(s[order]) > _LINE_GAP_M)]
    best = int(np.argmax(np.bincount(run)))
    out = np.zeros(q.shape[0], bool)
    out[order[run == best]] = True
    return out


def _ransac_line(
    q: np.ndarray, rng: np.random.Generator, n_hypotheses: int = 600, reach_m: float = 0.25
) -> tuple[_Line, np.ndarray] | None:
    """The line through the most points of a 2-D profile: RANSAC over pairs of points at most
    ``reach_m`` apart (so that a short feature among many points is still drawn), inliers within
    ``_LINE_TOL_M``, refitted by total least squares to the longest contiguous run of inliers
    (three rounds).

    Returns
    -------
    (line, run) or None
        ``run``: (m,) int64 indices into ``q`` of the line's inliers.
    """
    n = q.shape[0]
    if n < _MIN_FEATURE_POINTS:
        return None
    tree = cKDTree(q)
    first = rng.integers(0, n, n_hypotheses)
    near = tree.query_ball_point(q[first], reach_m)
    second = np.array([nb[rng.integers(len(nb))] for nb in near])
    d = q[second] - q[first]
    length = np.hypot(d[:, 0], d[:, 1])
    ok = length > 2.0 * _LINE_TOL_M
    if not ok.any():
        return None
    first, d = first[ok], d[ok] / length[ok, None]
    normal = np.column_stack([-d[:, 1], d[:, 0]])
    offset = np.einsum("hk,hk->h", q[first], normal)
    count = (np.abs(q @ normal.T - offset) <= _LINE_TOL_M).sum(axis=0)
    best = int(np.argmax(count))
    centre, direction = q[first[best]], d[best]
    run = np.zeros(0, np.int64)
    for _ in range(3):
        normal_b = np.array([-direction[1], direction[0]])
        inlier = np.flatnonzero(np.abs((q - centre) @ normal_b) <= _LINE_TOL_M)
        if inlier.size < 2:
            return None
        run = inlier[_longest_run(q[inlier], centre, direction)]
        if run.size < 2:
            return None
        centre, direction = _tls(q[run])
    return _Line(centre, direction, q[run]), run


def _profile_lines(q: np.ndarray, rng: np.random.Generator, max_lines: int = 12) -> list[_Line]:
    """Lines of a 2-D profile, strongest first: sequential RANSAC (:func:`_ransac_line`) on the
    profile thinned to ``_PROFILE_CELL_M``, each line's inliers removed before the next, until
    the strongest line left holds fewer than ``_MIN_FEATURE_POINTS``."""
    q = _thin_2d(q, _PROFILE_CELL_M)
    left = np.ones(q.shape[0], bool)
    lines: list[_Line] = []
    for _ in range(max_lines):
        idx = np.flatnonzero(left)
        found = _ransac_line(q[idx], rng)
        if found is None or found[0].n < _MIN_FEATURE_POINTS:
            break
        lines.append(found[0])
        left[idx[found[1]]] = False
    return lines


def _strongest(lines: list[_Line], kind: str, where=None) -> _Line | None:
    """The line of the given kind with the most inliers among those ``where(line)`` accepts."""
    fit = [ln for ln in lines if ln.kind == kind and (where is None or where(ln))]
    return max(fit, key=lambda ln: ln.n) if fit else None


def _tank_targets(p: np.ndarray, h: np.ndarray, cell_m: float = 0.05) -> list[np.ndarray]:
    """The two targets' points (those raised 5 cm - 2 m above the floor), ordered by x.

    A ``cell_m`` x-y grid: a cell is solid if at least 2 of its points, and a quarter of them,
    are raised (backscatter in the water column is too sparse to fill a cell); one-cell holes
    are closed (a thinned or denoised cloud leaves them) and groups of solid cells (8-connected)
    under 0.1 m^2 dropped. The targets stand side by side along x: the occupied x-span is split
    at its emptiest column within its middle 80 % of solid cells (where two routes' registration
    errors narrow the gap, a few stray cells may bridge it), unless even that column holds more
    than a third of the typical column's cells (one target only). Each target is grown by one
    cell, since a wall's cell holds floor returns too.
    """
    from scipy import ndimage

    raised = (h > 0.05) & (h < 2.0)
    lo = p[:, :2].min(axis=0)
    ij = np.floor((p[:, :2] - lo) / cell_m).astype(np.int64)
    shape = tuple(int(s) for s in ij.max(axis=0) + 1)
    flat = np.ravel_multi_index(ij.T, shape)
    n_all = np.bincount(flat, minlength=int(np.prod(shape))).reshape(shape)
    n_up = np.bincount(flat[raised], minlength=int(np.prod(shape))).reshape(shape)
    solid = (n_up >= 2) & (n_up >= 0.25 * n_all)
    labels, n_lab = ndimage.label(
        ndimage.binary_closing(solid, structure=np.ones((3, 3))), structure=np.ones((3, 3))
    )
    if n_lab == 0:
        return []
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    big = (sizes >= int(np.ceil(0.1 / cell_m**2)))[labels]
    solid &= big
    column = solid.sum(axis=1)  # the split is sought among the cells as seen, not as closed
    if not column.any():
        return []
    mass = np.cumsum(column) / column.sum()
    inner = np.flatnonzero((mass > 0.1) & (mass < 0.9))
    parts = [big]
    col = np.arange(shape[0])[:, None]
    cut = np.zeros(1, np.int64)
    if inner.size:
        least = column[inner].min()
        if least <= np.median(column[column > 0]) / 3.0:
            run = inner[column[inner] == least]
            # the middle of the longest run of emptiest columns
            breaks = np.flatnonzero(np.diff(run) > 1)
            pieces = np.split(run, breaks + 1)
            cut = pieces[int(np.argmax([len(r) for r in pieces]))]
            parts = [big & (col < cut[0]), big & (col > cut[-1])]
    targets = []
    for k, part in enumerate(parts):
        grown = ndimage.binary_dilation(part, structure=np.ones((3, 3)))
        if len(parts) == 2:  # not across the cut
            grown &= (col < cut[0]) if k == 0 else (col > cut[-1])
        member = raised & grown[ij[:, 0], ij[:, 1]]
        if member.sum() >= _MIN_FEATURE_POINTS:
            targets.append(p[member])
    return targets


@dataclass
class _TankFeatures:
    """The features of target 1 (and target 2's front wall) that Table III's rows come from,
    each a profile line or None, and how far along +x target 1's points reach below its top."""

    top: _Line | None = None
    front: _Line | None = None
    slope: _Line | None = None
    back: _Line | None = None
    side_lo: _Line | None = None
    side_hi: _Line | None = None
    front2: _Line | None = None
    x_far: float = float("nan")


def _target1_features(t1: np.ndarray, h1: np.ndarray, rng: np.random.Generator) -> _TankFeatures:
    """Fit target 1's features in two profiles of its points (``h1``: heights above the floor).

    The flat top is the densest height of the target's points (seen from every route); its
    extent sets the two profiles: x-h in the middle 60 % of the top's length along y (front
    wall, inclined face, back wall), y-h under the top, clear of the front wall and the slope
    (the top again, and the side walls).
    """
    f = _TankFeatures()
    level = _dense_level(h1)
    on_top = np.abs(h1 - level) <= _LINE_TOL_M
    if on_top.sum() < _MIN_FEATURE_POINTS:
        return f
    x_t0, x_t1 = np.quantile(t1[on_top, 0], [0.02, 0.98])
    y_t0, y_t1 = np.quantile(t1[on_top, 1], [0.02, 0.98])
    x_mid, y_mid = 0.5 * (x_t0 + x_t1), 0.5 * (y_t0 + y_t1)
    band = np.abs(t1[:, 1] - y_mid) < 0.3 * (y_t1 - y_t0)
    xz = _profile_lines(np.column_stack([t1[band, 0], h1[band]]), rng)
    f.front = _strongest(xz, "steep", lambda ln: ln.mean[0] < x_mid)

    # the inclined face: beyond the top's middle, below it, falling towards +x
    def on_face(ln: _Line) -> bool:
        return ln.mean[0] > x_mid and ln.direction[1] < 0 and ln.mean[1] < level

    f.slope = _strongest(xz, "inclined", on_face)
    if f.slope is not None:
        # route 2's two lasers see the face some 25 s apart: two sheets, each tilted by the
        # navigation's walk while it swept the face, each covering part of it. The face is
        # their union: the sheets within 12 deg and 12 cm of the strongest, refitted together
        normal = np.array([-f.slope.direction[1], f.slope.direction[0]])
        sheets = [
            ln.inliers
            for ln in xz
            if ln.kind == "inclined"
            and on_face(ln)
            and abs(ln.angle_deg - f.slope.angle_deg) < 12.0
            and abs((ln.mean - f.slope.centre) @ normal) < 0.12
        ]
        union = np.concatenate(sheets)
        f.slope = _Line(*_tls(union), union)
    # how far target 1 reaches along +x below its top: over the points of the inclined face
    # (within 10 cm of its line, taking in the sheets of it that the two lasers, seeing it
    # some 20 s apart, made; at most 15 cm - about one laser sample's step down the face -
    # below its lowest inlier, so that a wall of target 2 close behind does not count), else
    # over all
    near = band & (h1 < level - _LINE_TOL_M)
    if f.slope is not None:
        normal = np.array([-f.slope.direction[1], f.slope.direction[0]])
        off = (np.column_stack([t1[:, 0], h1]) - f.slope.centre) @ normal
        near &= (np.abs(off) < 0.10) & (h1 >= f.slope.inliers[:, 1].min() - 0.15)
    if near.sum() >= _MIN_FEATURE_POINTS:
        f.x_far = _far_edge(t1[near, 0])
    x_after = x_t1 if f.slope is None else float(f.slope.mean[0])
    f.back = _strongest(xz, "steep", lambda ln: ln.mean[0] > x_after and ln.mean[1] < level / 2)
    x_front = x_t0 if f.front is None else f.front.u_at(level / 2)
    under = (t1[:, 0] > x_front + 0.05) & (t1[:, 0] < x_t1 - 0.05)
    yz = _profile_lines(np.column_stack([t1[under, 1], h1[under]]), rng)
    f.top = _strongest(yz, "flat", lambda ln: abs(ln.mean[1] - level) <= 2 * _LINE_TOL_M)
    f.side_lo = _strongest(yz, "steep", lambda ln: ln.mean[0] < y_mid)
    f.side_hi = _strongest(yz, "steep", lambda ln: ln.mean[0] > y_mid)
    return f


def _front_wall(t2: np.ndarray, h2: np.ndarray, rng: np.random.Generator) -> _Line | None:
    """Target 2's front wall (facing -x): the strongest steep line before the middle of its top,
    in the x-h profile of its points clear of its side walls (the wall is seen mostly near its
    ends, past target 1's shadow)."""
    level = _dense_level(h2)
    on_top = np.abs(h2 - level) <= _LINE_TOL_M
    if on_top.sum() < _MIN_FEATURE_POINTS:
        return None
    x_mid = float(np.median(t2[on_top, 0]))
    y_t0, y_t1 = np.quantile(t2[on_top, 1], [0.02, 0.98])
    band = np.abs(t2[:, 1] - 0.5 * (y_t0 + y_t1)) < 0.5 * (y_t1 - y_t0) - 0.05
    xz = _profile_lines(np.column_stack([t2[band, 0], h2[band]]), rng)
    return _strongest(xz, "steep", lambda ln: ln.mean[0] < x_mid and ln.mean[1] < level)


def _support(*lines: _Line | None) -> int:
    return min((0 if ln is None else ln.n) for ln in lines)


def measure_tank(
    cloud: np.ndarray | Mesh,
    spec=None,
    n_mesh_samples: int = 400_000,
    seed: int = 0,
) -> pd.DataFrame:
    """Measure the tank's Table III dimensions from a point cloud or a mesh, robustly.

    The cloud may hold registration errors between the survey's routes (each route's points
    shifted by its own navigation error: a wall seen from two routes is two parallel sheets),
    outliers (backscatter) and noise. Every feature is a robust fit to the points near it, and
    uses no ground truth beyond the scene's layout (two targets on a flat floor, prisms along
    y, target 1 first along +x with its inclined face on its +x side):

    * floor: a plane, by trimmed least squares about the densest height; heights h are taken
      above it;
    * targets: a 5 cm x-y grid of cells mostly raised 5 cm - 2 m above the floor, the x-span
      split at its emptiest column (two routes' registration errors may all but close the
      gap); the part before it is target 1 (if only one part is found, it is taken as
      target 1);
    * lines by sequential RANSAC (inliers within 2 cm, the longest contiguous run, refitted by
      total least squares) in profiles of the targets' points, thinned to 5 mm: target 1's
      x-h profile over the middle 60 % of its top's length (front wall, inclined face, back
      wall), its y-h profile under its flat top (top, side walls), and target 2's x-h profile
      clear of its side walls (front wall). Each feature is the line of its orientation (flat,
      steep, inclined) and place with the most inliers: where two routes (or the two lasers of
      one route) disagree, the better-seen sheet;
    * a: between the two side walls, at their mean height; b: the top's height; theta: the
      inclined face's angle to the floor, over the sheets of it near the strongest (route 2's
      two lasers see it some 25 s apart, each sheet tilted by the navigation's walk while it
      swept the face), refitted together; c: its length from where it meets the top's height
      to where target 1 ends along +x - its back wall if seen (the back wall is low, faces
      away from routes 1 and 3 and lies in target 2's shadow from route 2, so it seldom is),
      else how far the inclined face's points reach; gap: from that end to target 2's front
      wall; vertical distance from floor: the floor plane's depth under target 1.

    A dimension whose features hold fewer than 20 profile points (a wall removed by over-tight
    denoising, say) is NaN, the paper's "-"; ``attrs["points"]`` gives each row's support (the
    fewest inliers among the lines it needs; for the floor, the plane's inliers), so a NaN
    says why.

    Parameters
    ----------
    cloud : (P, 3) float64 or Mesh
        A mesh is measured from ``n_mesh_samples`` area-weighted samples of its surface.
    spec : TankSpec, optional
        The ground truth to print beside the measurements (default ``TANK_SPEC``).
    n_mesh_samples, seed : int
        ``seed`` also seeds the RANSAC; the same seed gives the same table.

    Returns
    -------
    pandas.DataFrame
        Columns ``parameter``, ``unit``, ``ground_truth``, ``measured``, ``error`` (measured -
        ground truth), one row per Table III parameter, lengths in cm, angles in degrees;
        ``attrs["points"]``: tuple of 6 ints, the support of each row.
    """
    import pandas as pd

    from replan.benchmark_terrains import TANK_SPEC

    spec = TANK_SPEC if spec is None else spec
    p = sample_surface(cloud, n_mesh_samples, seed) if isinstance(cloud, Mesh) else _as_cloud(cloud)
    if p.shape[0] < 10:
        raise ValueError(f"measure_tank needs a cloud of at least 10 points; got {p.shape[0]}")
    rng = np.random.default_rng(seed)
    nan = float("nan")
    coef, n_floor = _fit_floor(p)
    h = p[:, 2] - (p[:, :2] @ coef[:2] + coef[2])
    targets = _tank_targets(p, h)
    f = _TankFeatures()
    centre_xy = np.median(p[:, :2], axis=0)
    if targets:
        t1 = targets[0]
        h1 = t1[:, 2] - (t1[:, :2] @ coef[:2] + coef[2])
        f = _target1_features(t1, h1, rng)
        centre_xy = np.median(t1[:, :2], axis=0)
        if len(targets) > 1:
            t2 = targets[1]
            f.front2 = _front_wall(t2, t2[:, 2] - (t2[:, :2] @ coef[:2] + coef[2]), rng)

    a = b = c = theta = gap = nan
    x_end = None  # where target 1 ends along +x: its back wall, else its inclined face's reach
    if f.side_lo is not None and f.side_hi is not None:
        level = 0.5 * (f.side_lo.mean[1] + f.side_hi.mean[1])
        a = f.side_hi.u_at(level) - f.side_lo.u_at(level)
    if f.top is not None:
        b = float(f.top.mean[1])
    if f.back is not None:
        x_end = f.back.u_at(float(np.median(f.back.inliers[:, 1])))
    if f.slope is not None:
        theta = f.slope.angle_deg
        if x_end is None and np.isfinite(f.x_far):
            x_end = f.x_far
        if f.top is not None and x_end is not None:
            top_edge = np.array([f.slope.u_at(b), b])
            foot = np.array([x_end, f.slope.v_at(x_end)])
            c = float(np.hypot(*(foot - top_edge)))
    if x_end is not None and f.front2 is not None:
        gap = f.front2.u_at(float(np.median(f.front2.inliers[:, 1]))) - x_end
    floor_z = float(centre_xy @ coef[:2] + coef[2])

    truth = (
        100 * spec.length_a_m,
        100 * spec.height_b_m,
        100 * spec.slope_c_m,
        spec.slope_theta_deg,
        100 * spec.gap_m,
        -100 * spec.floor_z_m,
    )
    measured = (100 * a, 100 * b, 100 * c, theta, 100 * gap, -100 * floor_z)
    table = pd.DataFrame(
        {
            "parameter": [r[0] for r in _TANK_ROWS],
            "unit": [r[1] for r in _TANK_ROWS],
            "ground_truth": truth,
            "measured": measured,
            "error": np.subtract(measured, truth),
        }
    )
    table.attrs["points"] = (
        _support(f.side_lo, f.side_hi),
        _support(f.top),
        _support(f.slope, f.top) if x_end is not None else 0,
        _support(f.slope),
        _support(f.front2) if x_end is not None else 0,
        n_floor,
    )
    return table


def tank_tables(points: np.ndarray, params: ReconstructParams | None = None) -> pd.DataFrame:
    """Tables III and IV side by side: the tank measured before and after denoising.

    "Before" is the raw cloud; "after" the cloud the mesh is built from (voxel-thinned, then
    :func:`remove_noise` with ``params.noise``).

    Returns
    -------
    pandas.DataFrame
        Columns ``parameter``, ``unit``, ``ground_truth``, ``before_denoising``,
        ``after_denoising``, and ``points_before``, ``points_after``: each row's support in
        :func:`measure_tank` (a NaN row's features held fewer than 20 profile points).
    """
    params = ReconstructParams() if params is None else params
    p = _as_cloud(points)
    before = measure_tank(p)
    thinned, _ = voxel_thin(p, params.thin)
    after = measure_tank(remove_noise(thinned, params.noise)[0])
    out = before[["parameter", "unit", "ground_truth"]].copy()
    out["before_denoising"] = before["measured"].to_numpy()
    out["after_denoising"] = after["measured"].to_numpy()
    out["points_before"] = before.attrs["points"]
    out["points_after"] = after.attrs["points"]
    out.attrs = {}  # the supports are columns here
    return out
