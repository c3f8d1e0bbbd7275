"""Outlier removal that keeps walls (replan.reconstruct.remove_noise, NoiseParams.method)."""

from __future__ import annotations

import numpy as np
import pytest

from replan.reconstruct import NOISE_METHODS, NoiseParams, remove_noise

FLOOR, WALL_LINES, WALL_GRID, NEAR, FAR = range(5)


def _grid(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    u, v = np.meshgrid(a, b, indexing="ij")
    return u.ravel(), v.ravel()


def floor_wall_floaters(
    seed: int = 0, n_near: int = 40, n_far: int = 150
) -> tuple[np.ndarray, np.ndarray]:
    """A survey-like cloud, as a voxel-thinned light-section cloud looks, and each point's part.

    A 2 m x 2 m floor (z = 0) seen densely: laser sheets 5 cm apart, a return every 2 cm along
    each. A 1 m wall (x = 2 m) seen sparsely, in two halves: ``WALL_LINES`` (y < 1 m) by sheets
    15 cm apart with a return every 2.5 cm up each; ``WALL_GRID`` (y > 1 m) at grazing
    incidence, a return every 5 cm both ways (no two within 4 cm). Backscatter: ``NEAR``, 5-10 cm
    short of a surface (above the floor, in front of the wall), and ``FAR``, spread through the
    water column. 3 mm of noise on every point.

    Returns
    -------
    points : (P, 3) float64
    part : (P,) int64
        FLOOR, WALL_LINES, WALL_GRID, NEAR or FAR.
    """
    rng = np.random.default_rng(seed)
    fx, fy = _grid(np.arange(0.0, 2.0, 0.05), np.arange(0.0, 2.0, 0.02))
    ay, az = _grid(np.arange(0.05, 1.0, 0.15), np.arange(0.0, 1.0, 0.025))
    by, bz = _grid(np.arange(1.0, 2.0, 0.05), np.arange(0.0, 1.0, 0.05))
    short_m = rng.uniform(0.05, 0.10, n_near)
    half = n_near // 2
    parts = [
        np.column_stack([fx, fy, np.zeros(fx.size)]),
        np.column_stack([np.full(ay.size, 2.0), ay, az]),
        np.column_stack([np.full(by.size, 2.0), by, bz]),
        np.concatenate(
            [
                np.column_stack(
                    [rng.uniform(0.2, 1.7, half), rng.uniform(0.2, 1.8, half), short_m[:half]]
                ),
                np.column_stack(
                    [
                        2.0 - short_m[half:],
                        rng.uniform(0.2, 1.8, n_near - half),
                        rng.uniform(0.1, 0.9, n_near - half),
                    ]
                ),
            ]
        ),
        rng.uniform([0.0, 0.0, 0.15], [1.85, 2.0, 1.5], (n_far, 3)),
    ]
    part = np.concatenate([np.full(len(q), k) for k, q in enumerate(parts)])
    points = np.concatenate(parts)
    return points + rng.normal(0.0, 0.003, points.shape), part


def kept_by_part(points: np.ndarray, part: np.ndarray, params: NoiseParams) -> np.ndarray:
    """(5,) float64: the fraction of each part that :func:`remove_noise` keeps (NaN: none)."""
    _, keep = remove_noise(points, params)
    return np.array([keep[part == k].mean() if (part == k).any() else np.nan for k in range(5)])


SUPPORT = NoiseParams(method="support")


@pytest.fixture(scope="module")
def kept():
    """Fractions kept per part, the mean over three clouds, by filter."""
    filters = {
        "pcl": NoiseParams(),
        # PCL's radius filter tightened until it drops the floaters near the surfaces as well
        "pcl_tight": NoiseParams(radius_m=0.04, min_neighbours=2),
        "support": SUPPORT,
    }
    clouds = [floor_wall_floaters(seed) for seed in range(3)]
    return {
        name: np.mean([kept_by_part(p, part, params) for p, part in clouds], axis=0)
        for name, params in filters.items()
    }


def test_support_drops_the_backscatter_near_surfaces_that_pcl_keeps(kept):
    # the surface within 8 cm gives a floater 5-10 cm short of it its neighbours: PCL keeps a
    # quarter of them at its defaults; the support test drops nine in ten
    assert kept["pcl"][NEAR] >= 0.2
    assert kept["support"][NEAR] <= 0.1
    assert kept["support"][NEAR] <= kept["pcl"][NEAR] / 3
    assert kept["support"][FAR] == 0.0 and kept["pcl"][FAR] == 0.0


def test_support_keeps_the_sparse_wall_that_a_tighter_pcl_loses(kept):
    # PCL drops the near floaters only once its radius is below the grazing wall's spacing,
    # and the wall goes with them; the support test keeps it, and the floor
    assert kept["pcl_tight"][NEAR] <= 0.02
    assert kept["pcl_tight"][WALL_GRID] < 0.05
    assert kept["support"][WALL_GRID] >= 0.99
    assert kept["support"][WALL_LINES] >= 0.95
    assert kept["support"][FLOOR] >= 0.99
    # and as much of both walls as PCL at its defaults
    for wall in (WALL_LINES, WALL_GRID):
        assert kept["support"][wall] >= kept["pcl"][wall] - 0.01


def test_support_keeps_a_sparse_wall_beside_a_dense_floor_that_pcl_statistics_drop():
    # no backscatter far out to widen the cloud's spread of neighbour distances: PCL's
    # statistical test (a threshold on the whole cloud's mean) takes the wall seen 15 cm
    # between sheets for noise beside the floor seen 5 cm between them
    points, part = floor_wall_floaters(0, n_near=0, n_far=0)
    pcl = kept_by_part(points, part, NoiseParams())
    support = kept_by_part(points, part, SUPPORT)
    assert pcl[WALL_LINES] <= 0.6
    assert support[WALL_LINES] >= 0.95
    assert support[WALL_GRID] >= 0.99 and support[FLOOR] >= 0.99


# -- equality with literal references -------------------------------------------------------------
def _sorted_neighbours(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every point's others by distance, brute force: (P, P-1) distances and indices."""
    d = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=2)
    np.fill_diagonal(d, np.inf)
    order = np.argsort(d, axis=1)[:, :-1]
    return np.take_along_axis(d, order, axis=1), order


def reference_pcl(points: np.ndarray, params: NoiseParams) -> np.ndarray:
    """PCL's StatisticalOutlierRemoval and RadiusOutlierRemoval, written out."""
    d, _ = _sorted_neighbours(points)
    mean_d = d[:, : params.k_neighbours].mean(axis=1)
    statistical = mean_d <= mean_d.mean() + params.std_ratio * mean_d.std()
    within = (d <= params.radius_m).sum(axis=1)
    return statistical & (within >= params.min_neighbours)


def reference_support(points: np.ndarray, params: NoiseParams) -> np.ndarray:
    """The radius filter and the support test, point by point, the plane by SVD."""
    d, order = _sorted_neighbours(points)
    keep = np.zeros(len(points), bool)
    for i, p in enumerate(points):
        if (d[i] <= params.radius_m).sum() < params.min_neighbours:
            continue
        if d[i, 1] <= params.line_radius_m:  # two others close by: a laser line
            keep[i] = True
            continue
        nb = points[order[i, : params.plane_neighbours]]
        centre = nb.mean(axis=0)
        _, s, vt = np.linalg.svd(nb - centre)
        offset = abs((p - centre) @ vt[-1])
        rms = s[-1] / np.sqrt(params.plane_neighbours)
        keep[i] = offset <= params.plane_tol_m or offset <= params.plane_ratio * rms
    return keep


@pytest.mark.parametrize(
    "params",
    [
        NoiseParams(),
        NoiseParams(k_neighbours=4, std_ratio=1.0, radius_m=0.04, min_neighbours=2),
        NoiseParams(method="support"),
        NoiseParams(method="support", min_neighbours=2, line_radius_m=0.03, plane_neighbours=8),
        NoiseParams(method="support", plane_tol_m=0.01, plane_ratio=1.5),
    ],
    ids=["pcl", "pcl-tight", "support", "support-small", "support-strict"],
)
def test_remove_noise_equals_its_literal_reference(params):
    points, _ = floor_wall_floaters(1)
    # a corner of the cloud: floor, both kinds of wall and floaters of both kinds
    points = points[(points[:, 1] > 0.7) & (points[:, 1] < 1.4) & (points[:, 0] > 1.4)]
    assert 500 < len(points) < 1500
    reference = reference_pcl if params.method == "pcl" else reference_support
    want = reference(points, params)
    kept, keep = remove_noise(points, params)
    np.testing.assert_array_equal(keep, want)
    np.testing.assert_array_equal(kept, points[want])
    assert 0 < (~keep).sum() < len(points)  # the test removes something, and keeps most


# -- parameters -----------------------------------------------------------------------------------
def test_noise_methods_and_defaults():
    assert NOISE_METHODS == ("pcl", "support")
    assert NoiseParams().method == "pcl"  # the default is unchanged (see remove_noise)


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (
            lambda: NoiseParams(method="ransac"),
            r"method='ransac' is not one of 'pcl', 'support'",
        ),
        (lambda: NoiseParams(line_radius_m=0.0), r"line_radius_m=0.0 must be positive"),
        (lambda: NoiseParams(line_radius_m=float("inf")), r"line_radius_m=inf must be positive"),
        (lambda: NoiseParams(plane_neighbours=2), r"plane_neighbours=2 must be an integer >= 3"),
        (lambda: NoiseParams(plane_neighbours=4.5), r"plane_neighbours=4.5 must be an integer"),
        (lambda: NoiseParams(plane_tol_m=-0.01), r"plane_tol_m=-0.01 must be positive"),
        (lambda: NoiseParams(plane_ratio=float("nan")), r"plane_ratio=nan must be positive"),
    ],
)
def test_bad_noise_params_raise_naming_the_value(build, message):
    with pytest.raises(ValueError, match=message):
        build()


def test_support_needs_more_points_than_its_plane_neighbours():
    points, _ = floor_wall_floaters(0)
    with pytest.raises(
        ValueError,
        match=r"needs more than 16 points \(min_neighbours=4, plane_neighbours=16\); got 12",
    ):
        remove_noise(points[:12], SUPPORT)
    remove_noise(points[:12], NoiseParams())  # PCL's filters ask for 8
