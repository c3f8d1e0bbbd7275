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
  of returns matched against the heights the neighbouring tracks mapped, and all windows'
  corrections solved at once (a pose graph), so drift leaves one surface, not two sheets.
- :func:`filter_depth`: the pressure sensor's white noise fused with the DVL's vertical
  velocity (a first-order complementary filter).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from scipy import ndimage, sparse
from scipy.sparse.linalg import splu

from replan.errors import ErrorProfile
from replan.validation import Boolean, Integer, Real, validate

__all__ = [
    "Fix",
    "HeightMap",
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
        survey's track-to-track registration if asked (``replan bench registration``
        measures it)."""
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
    match = _match(p, height_map, reach, params, rng)
    if isinstance(match, int):
        return Fix(np.zeros(2), prior, match, float("nan"), "few returns")
    offsets, log_lik, seen_best, var = match
    inv_prior = np.linalg.inv(prior + np.eye(2) * 1e-12)
    log_post = log_lik - 0.5 * np.einsum("ki,ij,kj->k", offsets, inv_prior, offsets)
    mean, cov = _moments(offsets, log_post, params.cell_m)
    if np.trace(cov) >= 0.5 * np.trace(prior):
        return Fix(np.zeros(2), prior, seen_best, float(np.sqrt(var)), "unobservable")
    return Fix(mean, cov, seen_best, float(np.sqrt(var)), "ok")


def _match(
    p: np.ndarray,
    height_map: HeightMap,
    reach: float,
    params: NavigationParams,
    rng: np.random.Generator,
    step_m: float | None = None,
    independent: int | None = None,
) -> tuple[np.ndarray, np.ndarray, int, float] | int:
    """The height match's log likelihood over the grid of offsets (``step_m`` steps, by default
    ``params.cell_m``) within ``reach``: the offsets (K, 2), their log likelihoods (K,) (0 at
    the best), the returns matched and the best offset's mean squared residual; or, too few
    returns over the map, their number. The likelihood counts at most ``independent`` returns
    (by default ``params.independent_returns``) as independent."""
    step_m = params.cell_m if step_m is None else step_m
    independent = params.independent_returns if independent is None else independent
    p = p[np.isfinite(height_map.at(p[:, :2]))]
    if p.shape[0] < params.min_returns:
        return int(p.shape[0])
    if p.shape[0] > params.sample_returns:
        p = p[rng.choice(p.shape[0], params.sample_returns, replace=False)]
    steps = np.arange(-np.floor(reach / step_m), np.floor(reach / step_m) + 1)
    dx, dy = np.meshgrid(steps * step_m, steps * step_m, indexing="ij")
    offsets = np.column_stack([dx.ravel(), dy.ravel()])  # (K, 2)
    # the same returns for every offset: those over the map wherever the search puts them (a
    # return that falls off the map at some offsets would favour them over the others)
    on_map = np.ones(p.shape[0], bool)
    for lo in range(0, len(offsets), 256):
        part = offsets[lo : lo + 256]
        on_map &= np.isfinite(height_map.at(p[None, :, :2] + part[:, None, :])).all(axis=0)
    p = p[on_map]
    if p.shape[0] < params.min_returns:
        return int(p.shape[0])
    score = np.empty(len(offsets))
    for lo in range(0, len(offsets), 256):  # (256, P) residuals at a time
        part = offsets[lo : lo + 256]
        r = p[None, :, 2] - height_map.at(p[None, :, :2] + part[:, None, :])
        dev = np.minimum(np.abs(r - np.median(r, axis=1, keepdims=True)), RESIDUAL_CAP_M)
        score[lo : lo + 256] = np.mean(dev**2, axis=1)
    best = int(np.argmin(score))
    var = max(float(score[best]), 1e-6)
    n = min(int(p.shape[0]), independent)
    return offsets, -0.5 * n * (score - score[best]) / var, int(p.shape[0]), var


def _moments(
    offsets: np.ndarray, log_w: np.ndarray, cell_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Mean (2,) and covariance (2, 2) of a distribution on the grid of offsets, given its
    log weights (the grid's quantisation added to the covariance)."""
    w = np.exp(log_w - log_w.max())
    w /= w.sum()
    mean = w @ offsets
    centred = offsets - mean
    return mean, (w[:, None] * centred).T @ centred + np.eye(2) * cell_m**2 / 12.0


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
        Per window: its correction and that correction's covariance.
    """

    window_time_s: np.ndarray
    offsets: np.ndarray
    fixes: tuple[Fix, ...]

    @property
    def sigma_m(self) -> np.ndarray:
        """(W,) each window's correction's standard deviation (its larger axis)."""
        cov = np.array([f.covariance for f in self.fixes]).reshape(-1, 2, 2)
        return (
            np.sqrt(np.maximum(np.linalg.eigvalsh(cov)[:, -1], 0.0)) if len(cov) else cov[:, 0, 0]
        )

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
    track: np.ndarray | None = None,
) -> SurveyRegistration:
    """Track-to-track registration, all windows at once: the survey's returns cut into windows
    of ``params.window_s``; each window's returns are height-matched against the heights of
    each of the :data:`MAX_TRACK_GAP` tracks before its own that saw the same ground
    (:func:`terrain_fix`'s likelihood without its prior), which measures the difference of the
    window's correction and the mean of those of the track's windows under it, along the
    directions the ground shows it; and the corrections of
    all windows are the least-squares solution of those measurements and of the vehicle's
    error model between consecutive windows (:meth:`NavFilter.growth_m2`: a random walk from
    zero at the survey's start, which is the map's frame), a pose graph. A measurement the
    solution disagrees with is down-weighted and the graph solved again (a wrong match on a
    repeating pattern or a wall seen in part). Windows of the same track never measure each
    other: what one track's windows see of each other's ground (the forward laser's view
    then the downward one's) tells nothing of the drift across the track that the
    neighbouring tracks tell. A window on flat ground measures nothing and follows the walk
    between the windows that do.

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
        Which returns a match samples.
    track : (P,) int64, optional
        The survey track of each return (:attr:`~replan.survey.SurveyLog.point_track`); None:
        windows that follow each other directly never measure each other, all others may.

    Returns
    -------
    SurveyRegistration
        A window's fix is its correction's solution and marginal covariance, ``ok`` if one of
        the matches it took part in constrained it.
    """
    p = np.asarray(points, np.float64).reshape(-1, 3)
    t = np.asarray(time_s, np.float64)
    dist = np.asarray(distance_m, np.float64)
    if p.shape[0] == 0:
        return SurveyRegistration(np.zeros(0), np.zeros((0, 3)), ())
    edges = np.arange(t.min(), t.max() + params.window_s, params.window_s)
    window = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, len(edges) - 1)
    _, window = np.unique(window, return_inverse=True)  # the windows with returns, in order
    n_w = int(window.max()) + 1
    order = np.argsort(window, kind="stable")
    starts = np.searchsorted(window[order], np.arange(n_w + 1))
    members = [order[starts[w] : starts[w + 1]] for w in range(n_w)]
    end_t = np.array([t[m].max() for m in members])
    end_d = np.array([dist[m].max() for m in members])
    step_var = np.array(
        [NavFilter.growth_m2(prof, end_d[0] - dist.min())]
        + [NavFilter.growth_m2(prof, d, 0.0) for d in np.diff(end_d)]
    )
    if 4.0 * np.sqrt(step_var.sum()) < params.cell_m:  # the vehicle knows where it is
        fixes = tuple(
            Fix(np.zeros(2), np.zeros((2, 2)), int(m.size), float("nan"), "no prior")
            for m in members
        )
        return SurveyRegistration(end_t, np.zeros((n_w, 3)), fixes)
    rng = np.random.default_rng(seed)
    tracks = window if track is None else np.asarray(track)
    measured = _pair_measurements(
        p, t, dist, tracks, members, end_t, prof, params, rng, by_track=track is not None
    )
    x, cov = _solve_graph(n_w, step_var, measured)
    ok = np.zeros(n_w, bool)
    returns = np.zeros(n_w, np.int64)
    rms: list[list[float]] = [[] for _ in range(n_w)]
    tried = np.zeros(n_w, bool)
    for m in measured:
        for w in np.flatnonzero(np.abs(m.row) > 0.1):
            tried[w] = True
            rms[w].append(m.rms_m)
            if m.information.any():
                ok[w] = True
                returns[w] += m.returns
    fixes = tuple(
        Fix(
            x[w],
            cov[w],
            int(returns[w]),
            float(np.median(rms[w])) if rms[w] else float("nan"),
            "ok" if ok[w] else "unobservable" if tried[w] else "few returns",
        )
        for w in range(n_w)
    )
    return SurveyRegistration(end_t, np.column_stack([x, np.zeros(n_w)]), fixes)


@dataclass(frozen=True)
class _Measured:
    """One window's height match against another track's map: ``offset`` (2,) measures
    ``row`` (W,) times the windows' corrections (the window's mean correction minus the mean
    of the map's under it), with ``information`` (2, 2) (zero along a direction the ground
    does not show)."""

    window: int
    other: int
    row: np.ndarray
    offset: np.ndarray
    information: np.ndarray
    returns: int
    rms_m: float


#: The relative error of two tracks' returns beyond the drift between them (standard
#: deviation, metres): each window's own drift over its length, the heading misalignment's
#: lever on a forward laser's returns (7 cm sideways 4 m ahead at 1 deg, the other way on the
#: next track).
PAIR_FLOOR_M = 0.08

#: A registration's match counts this many returns as independent (fewer than a fix on a
#: flight does: over a search as wide as the drift between tracks, the score's noise on flat
#: ground made false peaks with 100).
PAIR_INDEPENDENT = 20

#: A registration's match samples at most this many of the window's returns.
PAIR_SAMPLE = 800

#: A window is matched against the tracks at most this many before its own (measured on the
#: tank, rough and vents: 1 loses the vents' information, more than 2 adds false matches on
#: the tank's flat floor, which the farther tracks see only at the fans' grazing edges).
MAX_TRACK_GAP = 2

#: A match's offset farther than this many standard deviations out in its prior is dropped.
PAIR_GATE = 3.0

#: Measurements whose whitened residual exceeds this many standard deviations are down-weighted
#: (Cauchy) when the graph is solved again.
ROBUST_K = 3.0


def _track_maps(
    p: np.ndarray, t: np.ndarray, tracks: np.ndarray, cell_m: float
) -> dict[int, tuple[HeightMap, HeightMap]]:
    """Per track, the heights of its returns and the mean time of the returns in each cell."""
    out = {}
    for k in np.unique(tracks):
        q, tk = p[tracks == k], t[tracks == k]
        lo, hi = q[:, :2].min(axis=0) - cell_m, q[:, :2].max(axis=0) + cell_m
        z, when = _HeightSums(lo, hi, cell_m), _HeightSums(lo, hi, cell_m)
        z.add(q)
        when.add(np.column_stack([q[:, :2], tk]))
        out[int(k)] = (z.heights(), when.heights())
    return out


def _pair_measurements(
    p: np.ndarray,
    t: np.ndarray,
    dist: np.ndarray,
    tracks: np.ndarray,
    members: list[np.ndarray],
    end_t: np.ndarray,
    prof: ErrorProfile,
    params: NavigationParams,
    rng: np.random.Generator,
    by_track: bool,
) -> list[_Measured]:
    """Height-match every window against the maps of the earlier tracks (up to
    :data:`MAX_TRACK_GAP` before) its returns overlap, over the drift's four standard
    deviations on a grid of two cells. ``by_track`` False: ``tracks`` are the windows
    themselves, and a window is matched against every window but the one before it."""
    maps = _track_maps(p, t, tracks, params.cell_m)
    by_time = np.argsort(t)
    step = 2 * params.cell_m
    out = []
    for v, mine in enumerate(members):
        first = int(tracks[mine].min())
        for k, (heights, when) in maps.items():
            gap = first - k
            if gap < 1 or (by_track and gap > MAX_TRACK_GAP) or (not by_track and gap < 2):
                continue
            q, qt = p[mine], t[mine]
            on = np.isfinite(heights.at(q[:, :2]))
            if on.sum() < params.min_returns:
                continue
            q, qt = q[on], qt[on]
            if q.shape[0] > PAIR_SAMPLE:
                pick = rng.choice(q.shape[0], PAIR_SAMPLE, replace=False)
                q, qt = q[pick], qt[pick]
            ref_t = when.at(q[:, :2])  # when the map's returns under these were logged
            ref_d = np.interp(ref_t, t[by_time], dist[by_time])
            my_d = np.interp(qt, t[by_time], dist[by_time])
            var = NavFilter.growth_m2(prof, float(np.mean(np.abs(my_d - ref_d))))
            var += PAIR_FLOOR_M**2
            reach = min(4.0 * np.sqrt(var), params.max_search_m)
            match = _match(q, heights, reach, params, rng, step, PAIR_INDEPENDENT)
            if isinstance(match, int):
                continue
            offsets, log_lik, n, score = match
            mean, cov = _moments(offsets, log_lik, step)
            val, vec = np.linalg.eigh(cov)
            along = vec.T @ mean
            # a direction counts where the match narrowed it to under half the prior's
            # variance, its best offset is not at the search's edge, and not far out in the
            # prior (a match far out is more often a false peak than a true drift)
            keep = (val < 0.5 * var) & (np.abs(along) < reach - 2 * step)
            keep &= along**2 < PAIR_GATE**2 * (var + val)
            if np.abs(offsets[np.argmax(log_lik)]).max() > reach - 1.5 * step:
                keep[:] = False  # the likelihood rises to the search's edge: a trend, no peak
            info = (vec[:, keep] / val[keep]) @ vec[:, keep].T
            row = _mean_weights(qt, end_t) - _mean_weights(ref_t, end_t)
            out.append(_Measured(v, k, row, mean, info, n, float(np.sqrt(score))))
    return out


def _mean_weights(times: np.ndarray, end_t: np.ndarray) -> np.ndarray:
    """(W,): the mean over ``times`` of the weights :meth:`SurveyRegistration.offset_at`
    gives each window's correction (linear between the windows' ends)."""
    n_w = len(end_t)
    j = np.clip(np.searchsorted(end_t, times), 0, n_w - 1)  # the first end at or after
    prev = np.maximum(j - 1, 0)
    span = end_t[j] - end_t[prev]
    with np.errstate(invalid="ignore", divide="ignore"):
        a = np.clip(np.where(span > 0, (times - end_t[prev]) / span, 1.0), 0.0, 1.0)
    out = np.bincount(j, a, minlength=n_w) + np.bincount(prev, 1.0 - a, minlength=n_w)
    return out / max(len(times), 1)


def _solve_graph(
    n_w: int, step_var: np.ndarray, measured: list[_Measured]
) -> tuple[np.ndarray, np.ndarray]:
    """The windows' corrections (W, 2) and their marginal covariances (W, 2, 2): weighted
    least squares over the random walk (step variances ``step_var``, from zero before the
    first window) and the pair measurements, solved by its normal equations (sparse LU), and
    solved again a few times with the measurements re-weighted (Cauchy, :data:`ROBUST_K`)."""
    walk = sparse.diags([np.ones(n_w), -np.ones(n_w - 1)], [0, -1], format="csr")
    walk = sparse.diags(1.0 / np.sqrt(np.maximum(step_var, 1e-12))) @ walk
    walk = sparse.kron(walk, sparse.eye(2), format="csr")
    used = [m for m in measured if m.information.any()]
    roots = []
    for m in used:
        val, vec = np.linalg.eigh(m.information)
        roots.append((vec * np.sqrt(np.maximum(val, 0.0))).T)  # L with L^T L = information
    robust = np.ones(len(used))
    for _ in range(6):
        blocks, rhs = [walk], [np.zeros(2 * n_w)]
        for m, root, r in zip(used, roots, robust, strict=True):
            blocks.append(sparse.csr_matrix(np.sqrt(r) * np.kron(m.row[None, :], root)))
            rhs.append(np.sqrt(r) * root @ m.offset)
        a = sparse.vstack(blocks, format="csc")
        lu = splu((a.T @ a).tocsc())
        x = lu.solve(a.T @ np.concatenate(rhs)).reshape(n_w, 2)
        if not used:
            break
        resid = np.array(
            [
                np.linalg.norm(root @ (m.offset - m.row @ x))
                for m, root in zip(used, roots, strict=True)
            ]
        )
        new = 1.0 / (1.0 + (resid / ROBUST_K) ** 2)
        if np.allclose(new, robust, atol=1e-3):
            break
        robust = new
    cov = np.empty((n_w, 2, 2))
    for lo in range(0, 2 * n_w, 256):  # the inverse's diagonal blocks, 256 columns at a time
        cols = np.arange(lo, min(lo + 256, 2 * n_w))
        unit = np.zeros((2 * n_w, cols.size))
        unit[cols, np.arange(cols.size)] = 1.0
        z = lu.solve(unit)
        for i, c in enumerate(cols):
            w, k = divmod(int(c), 2)
            cov[w, :, k] = z[2 * w : 2 * w + 2, i]
    return x, cov
