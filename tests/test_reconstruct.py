"""Mesh generation from a point cloud and its accuracy (replan.reconstruct)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from replan.mesh import Mesh
from replan.reconstruct import (
    MAX_CELLS,
    DecimateParams,
    NoiseParams,
    OnlineThin,
    ReconstructParams,
    ThinParams,
    TriangulateParams,
    decimate,
    distance_to_mesh,
    measure_tank,
    reconstruct_mesh,
    reconstruct_mesh_timed,
    reconstruction_error,
    remove_noise,
    sample_surface,
    split_long_edges,
    tank_tables,
    triangulate,
    voxel_thin,
)
from replan.survey import lawnmower, simulate_survey
from replan.terrain import heightmap_mesh, load
from replan.vehicle import TRI_TON

SIGMA_M = 0.005


def noisy_plane(n: int = 40_000, z_m: float = -5.0, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0.0, 4.0, (n, 2))
    return np.column_stack([xy, z_m + rng.normal(0.0, SIGMA_M, n)])


def bumpy_mesh(n: int = 61, spacing_m: float = 0.05) -> Mesh:
    x = np.arange(n) * spacing_m
    gx, gy = np.meshgrid(x, x)
    z = -5.0 + 0.2 * np.sin(2.0 * gx) * np.cos(1.5 * gy)
    return heightmap_mesh(z, spacing_m)


@pytest.fixture(scope="module")
def tank():
    return load("tank")


@pytest.fixture(scope="module")
def tank_log(tank):
    return simulate_survey(tank, TRI_TON, lawnmower(tank), seed=0)


@pytest.fixture(scope="module")
def tank_reconstruction(tank_log):
    return reconstruct_mesh_timed(tank_log.points)


# -- the chain on simple clouds -------------------------------------------------------------------
def test_flat_floor_reconstructs_to_a_plane_within_the_noise():
    mesh = reconstruct_mesh(noisy_plane())
    z = mesh.vertices[:, 2] + 5.0
    assert abs(z.mean()) < 0.001
    assert z.std() < SIGMA_M  # medians of a few points per cell: below the raw noise
    assert np.abs(z).max() < 4 * SIGMA_M
    assert (mesh.normals[:, 2] > 0).all()
    # mm of noise over faces of a few cm tilt them a few degrees
    assert np.average(mesh.normals[:, 2], weights=mesh.areas) > 0.995
    # a few slivers on the rim tilt past the paper's s_min (45 deg): a negligible area
    assert mesh.areas[mesh.normals[:, 2] < 0.71].sum() < 1e-3 * mesh.area
    assert not mesh.degenerate.any()
    assert mesh.edge_lengths.max() <= ReconstructParams().max_edge_m + 1e-12
    assert mesh.area == pytest.approx(16.0, rel=0.03)  # the hull's rim loses a little


def test_outliers_far_from_the_surface_are_removed_and_the_surface_kept():
    # a 4 m x 4 m floor sampled every ~2 cm and 1 % of false returns 0.1-2 m above it: isolated
    # points whose nearest neighbours are tens of cm away, against ~2 cm on the surface
    surface = noisy_plane(n=40_000)
    rng = np.random.default_rng(1)
    n_out = 400
    outliers = np.column_stack([rng.uniform(0, 4, (n_out, 2)), -5.0 + rng.uniform(0.1, 2.0, n_out)])
    cloud = np.concatenate([surface, outliers])
    _, keep = remove_noise(cloud)
    removed_outliers = (~keep[len(surface) :]).sum()
    kept_surface = keep[: len(surface)].sum()
    assert removed_outliers >= 0.99 * n_out
    assert kept_surface >= 0.95 * len(surface)


def test_survey_outliers_are_removed(tank, tank_log):
    thinned, _ = voxel_thin(tank_log.points)
    _, keep = remove_noise(thinned)
    every = slice(None, None, 4)  # a quarter of the points is plenty to count, and 4x faster
    thinned, keep = thinned[every], keep[every]
    distance = distance_to_mesh(thinned, tank.mesh)
    far = distance > 0.10
    near = distance < 0.02
    assert far.sum() > 500
    assert (~keep[far]).mean() >= 0.99
    assert keep[near].mean() >= 0.99


def test_survey_backscatter_a_few_cm_off_the_surface_goes_with_the_support_test(tank, tank_log):
    # the returns PCL's density filters keep more than 5 cm off the true surface are backscatter
    # whose neighbours the surface gives; the support test drops nearly all and keeps the surface
    thinned, _ = voxel_thin(tank_log.points)
    every = slice(None, None, 4)
    distance = distance_to_mesh(thinned[every], tank.mesh)
    pcl = remove_noise(thinned)[1][every]
    support = remove_noise(thinned, NoiseParams(method="support"))[1][every]
    off = distance > 0.05
    assert pcl[off].sum() >= 10
    assert support[off].sum() <= pcl[off].sum() / 4
    near = distance < 0.02
    assert support[near].mean() >= 0.999


# -- each step ------------------------------------------------------------------------------------
def test_triangulate_normals_up_and_no_bridges():
    rng = np.random.default_rng(2)
    left = np.column_stack([rng.uniform(0, 1, (5000, 2)), np.zeros(5000)])
    right = left + [2.0, 0.0, 0.0]  # a 1 m gap along x
    mesh = triangulate(np.concatenate([left, right]), TriangulateParams(max_edge_m=0.3))
    assert (mesh.normals[:, 2] > 0).all()
    assert not mesh.degenerate.any()
    assert not ((mesh.centres[:, 0] > 1.05) & (mesh.centres[:, 0] < 1.95)).any()


def test_decimation_reaches_its_target_within_its_error_bound():
    mesh = bumpy_mesh()
    target = 1000
    out = decimate(mesh, DecimateParams(target_faces=target))
    assert 0.95 * target <= out.n_faces <= target
    error = reconstruction_error(out, mesh, n_samples=5000)
    # a 0.2 m-high bump field, 7200 -> 1000 faces: sub-mm on average, under 1 cm anywhere
    assert error.mean_m < 0.002
    assert error.max_m < 0.01
    reduced = decimate(mesh, DecimateParams(target_reduction=0.5))
    assert reduced.n_faces <= 0.5 * mesh.n_faces + 1


@settings(max_examples=10, deadline=None)
@given(
    st.floats(min_value=0.02, max_value=0.5),
    st.integers(min_value=0, max_value=10_000),
)
def test_split_long_edges_bounds_edges_and_keeps_area(max_edge_m, seed):
    rng = np.random.default_rng(seed)
    z = -5.0 + rng.normal(0.0, 0.3, (6, 7))
    mesh = heightmap_mesh(z, 0.4)
    out = split_long_edges(mesh, max_edge_m)
    assert out.edge_lengths.max() <= max_edge_m
    assert out.area == pytest.approx(mesh.area, rel=1e-9)
    # conforming: every interior edge is shared by exactly two faces, the rim's length is kept
    e = np.sort(out.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, uses = np.unique(e, axis=0, return_counts=True)
    assert uses.max() == 2

    def rim_length(m: Mesh) -> float:
        e = np.sort(m.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        u, c = np.unique(e, axis=0, return_counts=True)
        rim = u[c == 1]
        return float(np.linalg.norm(m.vertices[rim[:, 0]] - m.vertices[rim[:, 1]], axis=1).sum())

    assert rim_length(out) == pytest.approx(rim_length(mesh), rel=1e-9)


def test_distance_to_mesh_is_exact():
    mesh = bumpy_mesh(n=11, spacing_m=0.2)
    rng = np.random.default_rng(4)
    q = np.column_stack([rng.uniform(-0.5, 2.5, (200, 2)), rng.uniform(-6.0, -4.0, 200)])
    import trimesh

    closest = np.stack(
        [
            trimesh.triangles.closest_point(mesh.triangles, np.repeat(p[None], mesh.n_faces, 0))
            for p in q
        ]
    )
    brute = np.linalg.norm(closest - q[:, None, :], axis=2).min(axis=1)
    np.testing.assert_allclose(distance_to_mesh(q, mesh, k=4), brute, atol=1e-12)


def test_reconstruction_error_of_a_shifted_plane():
    plane = heightmap_mesh(np.zeros((5, 5)), 1.0)
    lifted = Mesh(plane.vertices + [0.0, 0.0, 0.01], plane.faces)
    error = reconstruction_error(lifted, plane, n_samples=2000)
    assert error.mean_m == pytest.approx(0.01, abs=1e-9)
    assert error.max_m == pytest.approx(0.01, abs=1e-9)
    assert reconstruction_error(plane, plane, n_samples=500).max_m == pytest.approx(0, abs=1e-12)


# -- the tank -------------------------------------------------------------------------------------
def test_tank_mesh_is_clean(tank_reconstruction):
    mesh = tank_reconstruction.mesh
    assert not mesh.degenerate.any()
    assert (mesh.normals[:, 2] > 0).all()
    assert mesh.edge_lengths.max() <= ReconstructParams().max_edge_m
    assert set(tank_reconstruction.step_s) == {
        "voxel_thin",
        "remove_noise",
        "triangulate",
        "decimate",
        "split_long_edges",
    }


def test_tank_reconstruction_error(tank, tank_reconstruction):
    floor_box = (1.5, 4.5, -3.0, 3.0)
    floor = reconstruction_error(tank_reconstruction.mesh, tank, within_xy_m=floor_box)
    assert floor.mean_m < 0.02
    assert floor.mean_m < 0.003  # what it is: ~1 mm
    assert floor.max_m < 0.05
    mesh = tank_reconstruction.mesh
    on_floor = (mesh.centres[:, 0] > 1.5) & (mesh.centres[:, 0] < 4.5)
    # no spikes: steep slivers on the flat floor hold under 0.01 m^2 of its 18 m^2
    assert mesh.areas[on_floor & (mesh.normals[:, 2] < 0.71)].sum() < 0.01
    whole = reconstruction_error(tank_reconstruction.mesh, tank, n_samples=10_000)
    assert whole.mesh_to_terrain_mean_m < 0.01


def test_tank_dimensions_from_the_cloud(tank_log):
    table = tank_tables(tank_log.points)
    for column in ("before_denoising", "after_denoising"):
        error = (table[column] - table["ground_truth"]).abs().to_numpy()
        assert (error[table["unit"] == "cm"] < 1.0).all(), table
        assert (error[table["unit"] == "deg"] < 1.0).all(), table
    one = measure_tank(tank_log.points)
    assert list(one.columns) == ["parameter", "unit", "ground_truth", "measured", "error"]
    assert len(one) == 6


@pytest.fixture(scope="module")
def tank_surface(tank):
    """The true tank sampled like a dense, all-seeing survey: 300 k points, 3 mm of noise."""
    rng = np.random.default_rng(5)
    p = sample_surface(tank.mesh, 300_000, rng)
    return p + rng.normal(0.0, 0.003, p.shape)


def _error(table, parameter: str) -> float:
    return float(table.set_index("parameter").loc[parameter, "error"])


def test_measure_tank_recovers_the_gap_error_of_a_registration_offset(tank_surface):
    # route 2 saw target 1 (and the floor before the gap) 6 cm further along +x than routes 1
    # and 3 saw target 2; route 3 saw target 2's front wall too, 10 cm further on, and less
    # (a third of the points): the gap is measured 6 cm short, between the better-seen sheets
    p = tank_surface.copy()
    p[p[:, 0] < 6.11, 0] += 0.06
    wall = (np.abs(p[:, 0] - 6.265) < 0.004) & (p[:, 2] > -4.94) & (np.abs(p[:, 1]) < 1.0)
    second = p[np.flatnonzero(wall)[::3]] + [0.10, 0.0, 0.0]
    table = measure_tank(np.concatenate([p, second]))
    assert _error(table, "gap between target 1 and 2") == pytest.approx(-6.0, abs=1.0)
    for parameter in ("length of the target (a)", "length of the target (b)"):
        assert abs(_error(table, parameter)) < 1.0, table
    assert abs(_error(table, "length of the target (c)")) < 1.0, table
    assert abs(_error(table, "theta")) < 1.0, table
    # a registration offset across the routes (y) shows in a, and only there
    p = tank_surface.copy()
    p[p[:, 1] < 0.0, 1] -= 0.05
    table = measure_tank(p)
    assert _error(table, "length of the target (a)") == pytest.approx(5.0, abs=1.0)
    assert abs(_error(table, "gap between target 1 and 2")) < 1.0, table


def test_measure_tank_is_robust_to_five_percent_outliers(tank_surface):
    rng = np.random.default_rng(6)
    n = len(tank_surface) // 19  # 5 % of the cloud: backscatter anywhere in the water column
    outliers = np.column_stack(
        [rng.uniform(0.0, 12.0, n), rng.uniform(-3.4, 3.4, n), rng.uniform(-4.95, -2.95, n)]
    )
    table = measure_tank(np.concatenate([tank_surface, outliers]))
    error = table["error"].abs().to_numpy()
    assert (error[table["unit"] == "cm"] < 1.0).all(), table
    assert (error[table["unit"] == "deg"] < 0.5).all(), table


def test_measure_tank_reports_a_missing_feature_as_nan_with_its_support(tank_surface):
    p = tank_surface
    side = (p[:, 1] > 1.0) & (p[:, 2] > -4.93) & (p[:, 0] > 4.99) & (p[:, 0] < 5.96)
    table = measure_tank(p[~side])  # target 1's +y side wall removed
    rows = table.set_index("parameter")
    assert np.isnan(rows.loc["length of the target (a)", "measured"])
    support = np.asarray(table.attrs["points"])
    assert support[0] == 0
    assert (support[1:] >= 20).all()
    assert np.isfinite(table["measured"].to_numpy()[1:]).all(), table


def test_measure_tank_same_seed_same_table(tank_surface):
    a, b = measure_tank(tank_surface, seed=3), measure_tank(tank_surface, seed=3)
    np.testing.assert_array_equal(a["measured"].to_numpy(), b["measured"].to_numpy())


def test_same_seed_same_mesh(tank_log):
    points = tank_log.points[::7]
    a, b = reconstruct_mesh(points), reconstruct_mesh(points)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.faces, b.faces)


# -- bad input ------------------------------------------------------------------------------------
def test_too_few_collinear_nan_or_flat_clouds_raise():
    with pytest.raises(ValueError, match=r"at least 3 points; got 2"):
        reconstruct_mesh(np.zeros((2, 3)))
    line = np.column_stack([np.linspace(0, 1, 50), np.linspace(0, 2, 50), np.zeros(50)])
    with pytest.raises(ValueError, match=r"collinear in x-y"):
        reconstruct_mesh(line)
    with pytest.raises(ValueError, match=r"collinear in x-y"):
        triangulate(line)
    cloud = noisy_plane(n=100)
    cloud[17, 1] = np.nan
    with pytest.raises(ValueError, match=r"non-finite points .*first is point 17"):
        reconstruct_mesh(cloud)
    with pytest.raises(ValueError, match=r"shape \(P, 3\)"):
        remove_noise(np.zeros((10, 2)))


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: NoiseParams(k_neighbours=0), r"k_neighbours=0 must be an integer >= 1"),
        (lambda: NoiseParams(std_ratio=-1.0), r"std_ratio=-1.0 must be positive"),
        (lambda: ThinParams(voxel_m=0.0), r"voxel_m=0.0 must be positive"),
        (lambda: TriangulateParams(max_edge_m=0.01), r"max_edge_m=0.01 must exceed cell_m=0.05"),
        (lambda: TriangulateParams(min_angle_deg=60.0), r"min_angle_deg=60.0 must be in \[0, 60\)"),
        (lambda: TriangulateParams(spike_k=2), r"spike_k=2 must be an integer >= 3"),
        (lambda: DecimateParams(target_reduction=1.0), r"target_reduction=1.0 must be in \[0, 1\)"),
        (lambda: DecimateParams(target_faces=0), r"target_faces=0 must be an integer >= 1"),
        (lambda: ReconstructParams(max_edge_m=float("nan")), r"max_edge_m=nan must be positive"),
        (lambda: split_long_edges(bumpy_mesh(n=3), -1.0), r"max_edge_m=-1.0 must be positive"),
    ],
)
def test_reconstruction_params_out_of_range_raise(build, message):
    with pytest.raises(ValueError, match=message):
        build()


def test_a_cloud_over_more_cells_than_max_cells_is_meshed_at_a_coarser_grid():
    params = ReconstructParams()
    small = np.random.default_rng(0).uniform([0, 0, -5], [4, 2.5, -5], (100, 3))  # 4,000 cells
    assert params.for_cloud(small, 10_000) is params
    big = small * [10, 10, 1]  # 40 m x 25 m: 400,000 cells of 5 cm, 40x the limit
    scaled = params.for_cloud(big, 10_000)
    k = np.sqrt(np.prod(np.ptp(big[:, :2], axis=0)) / 0.05**2 / 10_000)
    assert scaled.triangulate.cell_m == pytest.approx(0.05 * k)
    assert scaled.triangulate.max_edge_m == pytest.approx(0.3 * k)
    assert scaled.thin.voxel_m == pytest.approx(0.02 * k)
    assert scaled.noise.radius_m == pytest.approx(0.08 * k)
    assert scaled.noise.line_radius_m == pytest.approx(0.04 * k)
    assert scaled.noise.plane_tol_m == params.noise.plane_tol_m  # a noise level, not a spacing
    # what is not a point step's length stays: the edge split and the decimation
    assert scaled.max_edge_m == 0.3 and scaled.decimate == params.decimate
    # larger faces before the split: the split may multiply them k^2 more
    assert scaled.max_split_growth == pytest.approx(5.0 * k * k)
    assert params.for_cloud(big, 0) is params  # no limit
    by_default = np.sqrt(np.prod(np.ptp(big[:, :2], axis=0)) / 0.05**2 / MAX_CELLS)
    assert params.for_cloud(big).triangulate.cell_m == pytest.approx(0.05 * by_default)
    with pytest.raises(ValueError, match=r"max_cells=-1 must be >= 0 \(0: no limit\)"):
        params.for_cloud(big, -1)
    # a site's area gives the parameters its cloud will
    assert params.for_span(np.ptp(big[:, :2], axis=0), 10_000) == scaled


def test_thinning_a_cloud_as_it_comes_equals_thinning_it_whole():
    rng = np.random.default_rng(4)
    p = rng.uniform([0, 0, -1], [1, 0.5, -0.8], (5_000, 3))
    p = np.vstack([[0.0, 0.0, -1.0], p])  # the lowest corner on the origin's grid...
    whole, counts = voxel_thin(p, ThinParams(0.05))  # ...so the two grids are one
    flags = rng.random(len(p)) < 0.3
    order = rng.permutation(len(p))  # each point's place in the log
    one = OnlineThin(0.05)
    one.add(p, order, flags)
    pieces = OnlineThin(0.05)
    for part in np.array_split(np.arange(len(p)), 7):
        pieces.add(p[part], order[part], flags[part])
    centroid, n, flagged, first = one.result()
    np.testing.assert_array_equal(centroid, whole)  # one piece: the very same sums
    np.testing.assert_array_equal(n, counts)
    for got, want in zip(pieces.result(), (centroid, n, flagged, first), strict=True):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    # the first return and the flags of one voxel, counted by hand
    _, voxel = np.unique(np.floor(p / 0.05).astype(int), axis=0, return_inverse=True)
    assert first[0] == order[voxel.ravel() == 0].min()
    assert flagged[0] == flags[voxel.ravel() == 0].sum()


def test_online_thinning_bad_input_raises():
    with pytest.raises(ValueError, match=r"OnlineThin: voxel_m=0.0 must be positive"):
        OnlineThin(0.0)
    with pytest.raises(ValueError, match=r"more than 83886 m from the origin"):
        OnlineThin(0.08).add(np.array([[9e4, 0.0, 0.0]]), np.zeros(1, int), np.zeros(1, bool))
