"""What the vehicle does to know where it is: match its laser returns to what it mapped before,
correct its navigation estimate by those fixes, and carry the uncertainty that is left.

This is the belief side of navigation (the truth side, how the estimate drifts, is
:mod:`replan.errors`). Every correction here is computed from the vehicle's own data: the laser
returns as it logged them (at its estimated pose) and the map it built, never the ground truth.

- :func:`terrain_fix`: terrain-contour matching by a point-mass filter, the method of
  terrain-relative navigation at sea (MBARI's TRN, HUGIN's TAN): the returns' heights against
  the map's over a grid of horizontal offsets, times the prior. A height match is global over
  its search window (no local minima, as a point-to-plane ICP on a mostly flat floor has: tried
  first here, it slid along walls it saw only in part), and ambiguity (flat ground, a
  repeating pattern) shows as a posterior as wide as the prior, so a fix that cannot tell
  changes nothing. Horizontal only: the depth sensor is absolute, roll and pitch the
  inclinometers'.
- :class:`NavFilter`: the horizontal position's covariance as the profile's error model grows it
  with distance travelled; a fix replaces it by its posterior (a world that navigates perfectly
  has no prior to correct: nothing changes there).
- :func:`register_survey`: track-to-track registration of a survey before meshing: each window
  of returns matched against the heights the windows before it mapped, so drift leaves one
  surface, not two sheets.
- :func:`filter_depth`: the pressure sensor's white noise fused with the DVL's vertical
  velocity (a first-order complementary filter).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from scipy import ndimage

from replan.errors import ErrorProfile
from replan.validation import Boolean, Integer, Real, validate

__all__ = [
    "Fix",
    "HeightMap",
    "MapReference",
    "NavFilter",
    "NavigationParams",
    "SurveyRegistration",
    "filter_depth",
    "register_survey",
    "terrain_fix",
]


@dataclass(frozen=True)
class NavigationParams:
    """What the vehicle does with its own data to navigate. The defaults do nothing (dead
    reckoning on the raw sensors, as every committed result was made); :meth:`aided` is the
    depth filter and terrain-relative navigation.

    Parameters
    ----------
    register_survey : bool
        Register the survey's returns track to track before meshing (:func:`register_survey`).
    terrain_fixes : bool
        Terrain-relative navigation on every flight after the survey: each window of laser
        returns matched against the believed mesh corrects the estimate.
    depth_filter_s : float
        Time constant of the depth filter (:func:`filter_depth`); 0: the raw pressure depth.
    window_s : float
        A fix (survey registration or terrain-relative) uses the returns of this long a window.
    fix_rays_per_laser : int
        Rays across each laser's fan that a fix uses (the survey logs more; a fix needs few).
    cell_m : float
        The height map's cell, and the step of the offsets a fix tries.
    min_returns : int
        A fix needs at least this many returns over the map; fewer (nothing in range, the
        map's edge) and it fails.
    sample_returns : int
        A fix matches at most this many of its window's returns (a random sample).
    independent_returns : int
        The returns a fix's likelihood counts as independent at most: the map's own errors are
        correlated over decimetres, so thousands of returns do not make a fix millimetres good.
    max_search_m : float
        The farthest offset a fix tries (it tries four standard deviations of the prior).
    """

    register_survey: bool = False
    terrain_fixes: bool = False
    depth_filter_s: float = 0.0
    window_s: float = 20.0
    fix_rays_per_laser: int = 200
    cell_m: float = 0.05
    min_returns: int = 200
    sample_returns: int = 2000
    independent_returns: int = 100
    max_search_m: float = 1.5

    _constraints: ClassVar = {
        "register_survey": Boolean(),
        "terrain_fixes": Boolean(),
        "depth_filter_s": Real(0.0, 3600.0),
        "window_s": Real(0.5, 3600.0),
        "fix_rays_per_laser": Integer(2, 10_000),
        "cell_m": Real(0.005, 1.0),
        "min_returns": Integer(3, 10_000_000),
        "sample_returns": Integer(3, 10_000_000),
        "independent_returns": Integer(1, 10_000_000),
        "max_search_m": Real(0.0, 20.0),
    }

    def __post_init__(self) -> None:
        validate(self)

    @classmethod
    def aided(cls, register_survey: bool = False) -> NavigationParams:
        """The depth filter (10 s) and terrain fixes on every flight after the survey; the
        survey's track-to-track registration only if asked (measured: it does not yet place
        the tracks better than dead reckoning does, see the README)."""
        return cls(register_survey=register_survey, terrain_fixes=True, depth_filter_s=10.0)


@dataclass(frozen=True)
class Fix:
    """One terrain fix: the posterior of the horizontal error, from the prior and the match.

    Attributes
    ----------
    offset : (2,) float64
        What to add to the returns (and to the estimate) so that they lie on the map: the
        posterior mean (zero unless ``ok``).
    covariance : (2, 2) float64
        The estimate's error covariance after the fix (the prior unless ``ok``).
    returns : int
        Returns over the map.
    rms_m : float
        Robust root mean square height residual at the best offset.
    status : str
        ``ok`` (the match narrowed the prior to less than half its variance), ``unobservable``
        (it did not: flat ground, a repeating pattern), ``few returns`` (nothing in range,
        the map's edge) or ``no prior`` (the vehicle believes it knows where it is).
    """

    offset: np.ndarray
    covariance: np.ndarray
    returns: int
    rms_m: float
    status: str

    @property
    def ok(self) -> bool:
        return self.status == "ok"


class HeightMap:
    """A map's heights on a grid of ``cell_m`` cells from ``origin_xy``: ``z`` (nx, ny), NaN
    where the map has nothing."""

    def __init__(self, origin_xy: np.ndarray, cell_m: float, z: np.ndarray) -> None:
        self.origin = np.asarray(origin_xy, np.float64)
        self.cell_m = float(cell_m)
        self.z = z

    @classmethod
    def of_mesh(cls, mesh, cell_m: float) -> HeightMap:
        """The topmost surface of a mesh at each cell's centre (a DVL's view of it)."""
        b = mesh.bounds
        nx = int(np.ceil((b[1, 0] - b[0, 0]) / cell_m)) + 1
        ny = int(np.ceil((b[1, 1] - b[0, 1]) / cell_m)) + 1
        gx, gy = np.meshgrid(
            b[0, 0] + cell_m * (np.arange(nx) + 0.5),
            b[0, 1] + cell_m * (np.arange(ny) + 0.5),
            indexing="ij",
        )
        top = b[1, 2] + 1.0
        _, dist = mesh.below(np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, top)]))
        z = np.where(np.isfinite(dist), top - dist, np.nan).reshape(nx, ny)
        return cls(b[0, :2], cell_m, z)

    def at(self, xy: np.ndarray) -> np.ndarray:
        """(...) heights at horizontal positions (..., 2): the cell's; NaN off the map."""
        ij = np.floor((np.asarray(xy) - self.origin) / self.cell_m).astype(np.int64)
        nx, ny = self.z.shape
        inside = (ij[..., 0] >= 0) & (ij[..., 1] >= 0) & (ij[..., 0] < nx) & (ij[..., 1] < ny)
        out = np.full(ij.shape[:-1], np.nan)
        out[inside] = self.z[ij[inside][:, 0], ij[inside][:, 1]]
        return out


class _HeightSums:
    """A height map being built from points: their heights summed per cell."""

    def __init__(self, lo_xy: np.ndarray, hi_xy: np.ndarray, cell_m: float) -> None:
        self.lo, self.cell_m = np.asarray(lo_xy, np.float64), float(cell_m)
        shape = np.floor((np.asarray(hi_xy) - self.lo) / cell_m).astype(np.int64) + 1
        self.total = np.zeros(tuple(shape))
        self.count = np.zeros(tuple(shape))

    def add(self, p: np.ndarray) -> None:
        ij = np.floor((p[:, :2] - self.lo) / self.cell_m).astype(np.int64)
        ok = (ij >= 0).all(axis=1) & (ij < self.total.shape).all(axis=1)
        np.add.at(self.total, (ij[ok, 0], ij[ok, 1]), p[ok, 2])
        np.add.at(self.count, (ij[ok, 0], ij[ok, 1]), 1.0)

    def heights(self) -> HeightMap:
        """The mean height per cell, over the cells within :data:`FILL_CELLS` of each (the
        laser's profiles lie a decimetre apart along the track, farther than a cell)."""
        size = 2 * FILL_CELLS + 1
        total = ndimage.uniform_filter(self.total, size, mode="constant")
        count = ndimage.uniform_filter(self.count, size, mode="constant")
        with np.errstate(invalid="ignore", divide="ignore"):
            z = np.where(count > 1e-9, total / count, np.nan)
        return HeightMap(self.lo, self.cell_m, z)


#: A cell of a map built from returns takes the heights within this many cells of it.
FILL_CELLS = 2


#: A height residual beyond this (metres) counts no more than this: a return off the map's
#: surface (backscatter, a wall's edge, what the map has not seen) is an outlier.
RESIDUAL_CAP_M = 0.25


def terrain_fix(
    points: np.ndarray,
    height_map: HeightMap,
    prior: np.ndarray,
    params: NavigationParams,
    rng: np.random.Generator,
) -> Fix:
    """Terrain-contour matching by a point-mass filter: for every horizontal offset on a grid
    four prior standard deviations wide, the robust spread of the returns' heights against the
    map's (their median taken out: the map's depth may differ from the sensor's by a bias) is a
    likelihood; times the Gaussian prior it is the posterior, whose mean and covariance are the
    fix.

    Parameters
    ----------
    points : (P, 3) float64
        Returns as logged.
    height_map : HeightMap
    prior : (2, 2) float64
        The estimate's horizontal error covariance before the fix.
    params : NavigationParams
    rng : numpy.random.Generator
        Which returns are sampled.

    Returns
    -------
    Fix
    """
    p = np.asarray(points, np.float64).reshape(-1, 3)
    sigma = float(np.sqrt(max(np.linalg.eigvalsh(prior).max(), 0.0)))
    reach = min(4.0 * sigma, params.max_search_m)
    if reach < params.cell_m:
        return Fix(np.zeros(2), prior, int(p.shape[0]), float("nan"), "no prior")
    p = p[np.isfinite(height_map.at(p[:, :2]))]
    if p.shape[0] < params.min_returns:
        return Fix(np.zeros(2), prior, int(p.shape[0]), float("nan"), "few returns")
    if p.shape[0] > params.sample_returns:
        p = p[rng.choice(p.shape[0], params.sample_returns, replace=False)]
    steps = np.arange(-np.floor(reach / params.cell_m), np.floor(reach / params.cell_m) + 1)
    dx, dy = np.meshgrid(steps * params.cell_m, steps * params.cell_m, indexing="ij")
    offsets = np.column_stack([dx.ravel(), dy.ravel()])  # (K, 2)
    # the same returns for every offset: those over the map wherever the search puts them (a
    # return that falls off the map at some offsets would favour them over the others)
    on_map = np.ones(p.shape[0], bool)
    for lo in range(0, len(offsets), 256):
        part = offsets[lo : lo + 256]
        on_map &= np.isfinite(height_map.at(p[None, :, :2] + part[:, None, :])).all(axis=0)
    p = p[on_map]
    if p.shape[0] < params.min_returns:
        return Fix(np.zeros(2), prior, int(p.shape[0]), float("nan"), "few returns")
    score = np.empty(len(offsets))
    for lo in range(0, len(offsets), 256):  # (256, P) residuals at a time
        part = offsets[lo : lo + 256]
        r = p[None, :, 2] - height_map.at(p[None, :, :2] + part[:, None, :])
        dev = np.minimum(np.abs(r - np.median(r, axis=1, keepdims=True)), RESIDUAL_CAP_M)
        score[lo : lo + 256] = np.mean(dev**2, axis=1)
    best = int(np.argmin(score))
    seen_best = int(p.shape[0])
    var = max(float(score[best]), 1e-6)
    n = min(seen_best, params.independent_returns)
    log_post = -0.5 * n * (score - score[best]) / var
    inv_prior = np.linalg.inv(prior + np.eye(2) * 1e-12)
    log_post = log_post - 0.5 * np.einsum("ki,ij,kj->k", offsets, inv_prior, offsets)
    w = np.exp(log_post - log_post.max())
    w /= w.sum()
    mean = w @ offsets
    centred = offsets - mean
    cov = (w[:, None] * centred).T @ centred + np.eye(2) * params.cell_m**2 / 12.0
    if np.trace(cov) >= 0.5 * np.trace(prior):
        return Fix(np.zeros(2), prior, seen_best, float(np.sqrt(var)), "unobservable")
    return Fix(mean, cov, seen_best, float(np.sqrt(var)), "ok")


@dataclass(frozen=True)
class NavFilter:
    """The horizontal position error's covariance as the vehicle believes it.

    Relative to the vehicle's own map, per axis over a distance d travelled: ``walk^2 d`` (the
    DVL's velocity noise, :attr:`~replan.errors.ErrorProfile.nav_walk_m_per_sqrt_m`) and, D
    metres after the last fix, ``walk_h^2 ((D + d)^2 - D^2)`` for the gyro's angle random walk
    over an hour turning each metre travelled. The heading's fixed misalignment and the DVL's
    scale factor are left out: the map was made with the same ones, so they move map and
    vehicle alike (the :data:`replan.errors.SEA` profile's note on its clearance). A fix
    replaces the covariance by its posterior (:func:`terrain_fix`).

    Attributes
    ----------
    covariance : (2, 2) float64
    since_fix_m : float
        Distance travelled since the last fix (or the start).
    """

    covariance: np.ndarray
    since_fix_m: float = 0.0

    @classmethod
    def start(cls) -> NavFilter:
        return cls(np.zeros((2, 2)))

    @staticmethod
    def growth_m2(prof: ErrorProfile, distance_m: float, since_fix_m: float = 0.0) -> float:
        """The variance one axis gains over ``distance_m`` of travel, ``since_fix_m`` after
        the last fix."""
        walk_h = np.deg2rad(prof.heading_walk_deg_per_sqrt_h)
        d, big_d = max(float(distance_m), 0.0), max(float(since_fix_m), 0.0)
        return prof.nav_walk_m_per_sqrt_m**2 * d + walk_h**2 * ((big_d + d) ** 2 - big_d**2)

    def travelled(self, prof: ErrorProfile, distance_m: float) -> NavFilter:
        grown = self.growth_m2(prof, distance_m, self.since_fix_m)
        return NavFilter(self.covariance + np.eye(2) * grown, self.since_fix_m + distance_m)

    def update(self, fix: Fix) -> tuple[np.ndarray, NavFilter]:
        """The horizontal correction (2,) a fix gives, and the filter after it."""
        if not fix.ok:
            return np.zeros(2), self
        return fix.offset, NavFilter(fix.covariance, 0.0)

    @property
    def sigma_m(self) -> float:
        """The larger axis's standard deviation."""
        return float(np.sqrt(max(np.linalg.eigvalsh(self.covariance).max(), 0.0)))


def filter_depth(time_s: np.ndarray, depth_error_m: np.ndarray, tau_s: float) -> np.ndarray:
    """The depth estimate's error after the navigation's complementary filter: the pressure
    sensor's reading low-passed with time constant ``tau_s`` while the DVL's vertical velocity
    carries the motion (its error over a few seconds, millimetres, is neglected). A causal
    first-order filter on an irregular time grid; ``tau_s`` = 0 returns the error unchanged."""
    e = np.asarray(depth_error_m, np.float64)
    if tau_s <= 0 or e.size == 0:
        return e
    a = np.exp(-np.diff(np.asarray(time_s, np.float64), prepend=time_s[0]) / tau_s)
    out = np.empty_like(e)
    acc = e[0]
    for i in range(e.size):  # a recurrence: each value depends on the one before
        acc = a[i] * acc + (1.0 - a[i]) * e[i]
        out[i] = acc
    return out


@dataclass(frozen=True, eq=False)
class SurveyRegistration:
    """What :func:`register_survey` did.

    Attributes
    ----------
    window_time_s : (W,) float64
        End time of each window.
    offsets : (W, 3) float64
        The correction applied to each window's returns (horizontal; the depth is the
        pressure sensor's, absolute).
    fixes : tuple of Fix
    sigma_m : (W,) float64
        The believed horizontal error's standard deviation after each window.
    nav : NavFilter
        The filter after the last window (where the vehicle is when the survey ends).
    """

    window_time_s: np.ndarray
    offsets: np.ndarray
    fixes: tuple[Fix, ...]
    sigma_m: np.ndarray
    nav: NavFilter

    def offset_at(self, time_s: np.ndarray) -> np.ndarray:
        """(m, 3) the correction at the given times: the windows' offsets, linear between
        their ends (a window's returns move together; between windows the drift is smooth)."""
        t = np.atleast_1d(np.asarray(time_s, np.float64))
        if self.window_time_s.size == 0:
            return np.zeros((t.size, 3))
        return np.column_stack(
            [np.interp(t, self.window_time_s, self.offsets[:, k]) for k in range(3)]
        )

    @property
    def n_ok(self) -> int:
        return sum(f.ok for f in self.fixes)


def register_survey(
    points: np.ndarray,
    time_s: np.ndarray,
    distance_m: np.ndarray,
    prof: ErrorProfile,
    params: NavigationParams,
    seed: int = 0,
) -> SurveyRegistration:
    """Track-to-track registration: the survey's returns cut into windows of
    ``params.window_s``, each matched (:func:`terrain_fix`) against the heights of the
    corrected returns of the windows before it, with the prior the vehicle's error model grows
    over the distance travelled since (:class:`NavFilter`). The first window is the map's
    frame.

    Parameters
    ----------
    points : (P, 3) float64
        The returns as logged.
    time_s : (P,) float64
        Each return's sample time.
    distance_m : (P,) float64
        The distance the vehicle had travelled (by its own estimate) at each return's time.
    prof : ErrorProfile
        The error model the vehicle was built with (its sensors' specifications).
    params : NavigationParams
    seed : int
        Which returns a fix samples.

    Returns
    -------
    SurveyRegistration
    """
    p = np.asarray(points, np.float64)
    t = np.asarray(time_s, np.float64)
    if p.shape[0] == 0:
        return SurveyRegistration(np.zeros(0), np.zeros((0, 3)), (), np.zeros(0), NavFilter.start())
    rng = np.random.default_rng(seed)
    margin = params.max_search_m + 1.0
    sums = _HeightSums(p[:, :2].min(axis=0) - margin, p[:, :2].max(axis=0) + margin, params.cell_m)
    edges = np.arange(t.min(), t.max() + params.window_s, params.window_s)
    window = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, len(edges) - 1)
    order = np.argsort(window, kind="stable")
    starts = np.searchsorted(window[order], np.arange(len(edges) + 1))
    nav = NavFilter.start()
    offset = np.zeros(2)
    ends, offsets, fixes, sigmas = [], [], [], []
    last_distance = float(distance_m[order[0]])
    for w in range(len(edges)):
        mine = order[starts[w] : starts[w + 1]]
        if mine.size == 0:
            continue
        nav = nav.travelled(prof, float(distance_m[mine].max()) - last_distance)
        last_distance = float(distance_m[mine].max())
        moved = p[mine] + np.r_[offset, 0.0]
        fix = terrain_fix(moved, sums.heights(), nav.covariance, params, rng)
        step, nav = nav.update(fix)
        offset = offset + step
        sums.add(p[mine] + np.r_[offset, 0.0])
        ends.append(float(t[mine].max()))
        offsets.append(np.r_[offset, 0.0])
        fixes.append(fix)
        sigmas.append(nav.sigma_m)
    return SurveyRegistration(
        np.asarray(ends), np.asarray(offsets), tuple(fixes), np.asarray(sigmas), nav
    )


class MapReference:
    """The believed mesh as terrain-relative navigation's map: its heights on a grid, built
    once per mission."""

    def __init__(self, mesh, cell_m: float = NavigationParams.cell_m) -> None:
        self.heights = HeightMap.of_mesh(mesh, cell_m)

    def fix(
        self,
        returns: np.ndarray,
        prior: np.ndarray,
        params: NavigationParams,
        rng: np.random.Generator,
    ) -> Fix:
        """Match logged returns (P, 3) against the map (:func:`terrain_fix`)."""
        return terrain_fix(returns, self.heights, prior, params, rng)
