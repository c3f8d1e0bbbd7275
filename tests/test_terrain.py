"""Benchmark terrains: mesh invariants, determinism, the tank against Table III, files."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from replan import benchmark_terrains, terrain
from replan.benchmark_terrains import (
    BENCHMARKS_DIR,
    FIELD_GEBCO,
    FIELD_MAX_EDGE_M,
    MAX_EDGE_M,
    TANK_BOUNDS_XY_M,
    TANK_SPEC,
    load_shared_terrain,
    tank_target_footprints,
)
from replan.survey import lawnmower
from replan.terrain import Terrain, from_file, from_heightmap, heightmap_mesh
from replan.vehicle import TANK_LIMITS, TRI_TON, Limits

NAMES = terrain.available("tank")
#: Terrains that ignore their seed.
SEEDLESS = {"tank"}
Loader = Callable[[str, int], Terrain]


def test_registered_in_documented_order() -> None:
    assert NAMES[:5] == ["tank", "rough", "vents", "canyon", "topobathy"]
    assert terrain.available("field") == ["field20", "field50", "field100", "field200"]
    assert terrain.available() == NAMES + terrain.available("field")
    assert terrain.family_of("vents") == "tank" and terrain.family_of("field100") == "field"
    with pytest.raises(KeyError, match="unknown terrain family 'reef'; known: field, tank"):
        terrain.available("reef")


def test_the_registry_does_not_import_the_benchmark_terrains() -> None:
    code = (
        "import sys; from replan import terrain; terrain.available(); "
        "assert 'replan.benchmark_terrains' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("name", NAMES)
def test_terrain_mesh_is_clean_with_unit_normals(load_terrain: Loader, name: str) -> None:
    t = load_terrain(name, 0)
    m = t.mesh
    assert t.name == name and t.description
    assert not m.degenerate.any()
    assert m.areas.min() > 1e-6
    np.testing.assert_allclose(np.linalg.norm(m.normals, axis=1), 1.0, atol=1e-9)
    assert m.edge_lengths.max() <= MAX_EDGE_M + 1e-9
    assert 5_000 <= m.n_faces <= 60_000
    # the surface covers the imaging area and at least its area
    assert m.area >= 12.0 * 6.8 - 1e-6


@pytest.mark.parametrize("name", NAMES)
def test_bounds_are_the_tank_area_and_depths_tank_like(load_terrain: Loader, name: str) -> None:
    t = load_terrain(name, 0)
    assert t.bounds_xy_m == pytest.approx(TANK_BOUNDS_XY_M)
    lim = TANK_LIMITS
    assert t.bounds_xy_m == pytest.approx((lim.x_min_m, lim.x_max_m, lim.y_min_m, lim.y_max_m))
    np.testing.assert_allclose(t.mesh.bounds[:, :2], [[0.0, -3.4], [12.0, 3.4]], atol=1e-9)
    lo, hi = t.mesh.bounds[:, 2]
    assert -6.5 < lo < -4.5 and -5.0 < hi < -2.5
    # a 2 m-altitude survey stays below the surface everywhere
    assert hi + 2.0 < -0.5


@pytest.mark.parametrize("name", NAMES)
def test_normals_point_into_the_water(load_terrain: Loader, name: str) -> None:
    m = load_terrain(name, 0).mesh
    # mostly upward, area-weighted
    assert float(m.normals[:, 2] @ m.areas) / m.area > 0.6
    # a ray leaving any face along its normal travels through water, so whatever it meets first
    # it meets from the front; a face wound the wrong way, or one buried inside another part,
    # would send its ray through solid and hit a back face
    face, _ = m.first_hit(m.centres + 1e-4 * m.normals, m.normals, max_dist_m=2.0)
    hit = face >= 0
    from_behind = np.einsum("ij,ij->i", m.normals[face[hit]], m.normals[hit]) > 0
    assert hit.sum() > 100
    assert not from_behind.any(), f"{from_behind.sum()} faces see a back face along their normal"


@pytest.mark.parametrize("name", NAMES)
def test_surface_is_closed_except_at_the_rim(load_terrain: Loader, name: str) -> None:
    m = load_terrain(name, 0).mesh
    edges = np.sort(m.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    unique, counts = np.unique(edges, axis=0, return_counts=True)
    assert counts.max() == 2
    rim = m.vertices[unique[counts == 1]]
    x, y = rim[..., 0], rim[..., 1]
    on_rim = np.isclose(x, 0) | np.isclose(x, 12) | np.isclose(y, -3.4) | np.isclose(y, 3.4)
    assert on_rim.all(), "an open edge lies inside the imaging area"


@pytest.mark.parametrize("name", NAMES)
def test_has_faces_a_downward_camera_cannot_see(load_terrain: Loader, name: str) -> None:
    m = load_terrain(name, 0).mesh
    steep = m.normals[:, 2] < np.cos(np.deg2rad(45))
    assert m.areas[steep].sum() / m.area > 0.02


@pytest.mark.parametrize("name", ["rough", "vents"])
def test_overhanging_terrains_have_downward_faces(load_terrain: Loader, name: str) -> None:
    m = load_terrain(name, 0).mesh
    assert m.areas[m.normals[:, 2] < -0.3].sum() > 0.5


@pytest.mark.parametrize("name", NAMES)
def test_same_seed_same_terrain_other_seed_other_terrain(load_terrain: Loader, name: str) -> None:
    a = load_terrain(name, 0).mesh
    again = terrain.load(name, 0).mesh
    np.testing.assert_array_equal(a.vertices, again.vertices)
    np.testing.assert_array_equal(a.faces, again.faces)
    b = load_terrain(name, 1).mesh
    same = a.vertices.shape == b.vertices.shape and np.array_equal(a.vertices, b.vertices)
    assert same == (name in SEEDLESS)


def test_load_unknown_name_lists_known_ones() -> None:
    with pytest.raises(KeyError, match="unknown terrain 'nope'") as info:
        terrain.load("nope")
    for name in NAMES:
        assert name in str(info.value)


def test_heightmap_with_nan_is_rejected_by_name() -> None:
    z = np.zeros((4, 5))
    z[2, 3] = np.nan
    with pytest.raises(
        ValueError, match=r"1 non-finite values \(NaN or inf\); first at row 2, column 3"
    ):
        from_heightmap(z, 0.1)


def test_heightmap_normals_up_and_bounds() -> None:
    t = from_heightmap(np.arange(12.0).reshape(3, 4) * 0.01, 0.5, origin=(1.0, -1.0))
    assert t.bounds_xy_m == pytest.approx((1.0, 2.5, -1.0, 0.0))
    assert (t.mesh.normals[:, 2] > 0.99).all()
    assert heightmap_mesh(np.zeros((3, 4)), 0.5).n_faces == 12


@pytest.mark.parametrize("suffix", ["stl", "ply"])
def test_from_file_round_trip(load_terrain: Loader, tmp_path, suffix: str) -> None:
    original = load_terrain("tank", 0).mesh
    path = tmp_path / f"tank.{suffix}"
    original.to_trimesh().export(path)
    back = from_file(path)
    assert back.name == "tank"
    assert back.mesh.n_faces == original.n_faces
    # STL and PLY store float32 coordinates
    np.testing.assert_allclose(back.mesh.triangles, original.triangles, atol=1e-5)
    np.testing.assert_allclose(back.mesh.normals, original.normals, atol=1e-4)
    assert back.bounds_xy_m == pytest.approx(TANK_BOUNDS_XY_M, abs=1e-5)


def test_from_file_missing(tmp_path) -> None:
    with pytest.raises(FileNotFoundError, match="no terrain file"):
        from_file(tmp_path / "absent.stl")


# -- the tank against the paper's Table III, measured on the mesh itself -------------------------


def _faces_facing(m, direction, tol: float = 1e-6) -> np.ndarray:
    return np.abs(m.normals - np.asarray(direction, float)).max(axis=1) < tol


def test_tank_matches_table_iii(load_terrain: Loader) -> None:
    m = load_terrain("tank", 0).mesh
    cm = 0.01
    floor_z = np.median(m.vertices[:, 2])
    assert -floor_z == pytest.approx(4.95, abs=cm)  # vertical distance from floor, 495 cm

    up = _faces_facing(m, [0, 0, 1])
    top_z = m.bounds[1, 2]
    top = up & np.isclose(m.centres[:, 2], top_z)
    top_v = m.vertices[np.unique(m.faces[top])]
    assert np.ptp(top_v[:, 1]) == pytest.approx(2.05, abs=cm)  # a, along y
    assert top_z - floor_z == pytest.approx(1.00, abs=cm)  # b

    front = _faces_facing(m, [-1, 0, 0])
    front_x = np.unique(np.round(m.centres[front, 0], 6))
    wall1 = front & np.isclose(m.centres[:, 0], front_x[0])
    wall1_v = m.vertices[np.unique(m.faces[wall1])]
    assert np.ptp(wall1_v[:, 2]) == pytest.approx(1.00, abs=cm)  # b, the front wall
    assert np.ptp(wall1_v[:, 1]) == pytest.approx(2.05, abs=cm)

    tilt = np.degrees(np.arccos(np.clip(m.normals[:, 2], -1, 1)))
    slope = (tilt > 1) & (tilt < 89)
    assert np.allclose(tilt[slope], 60.0, atol=0.5)  # theta
    slope_v = m.vertices[np.unique(m.faces[slope])]
    dx, dz = np.ptp(slope_v[:, 0]), np.ptp(slope_v[:, 2])
    assert np.hypot(dx, dz) == pytest.approx(0.91, abs=cm)  # c
    assert np.degrees(np.arctan2(dz, dx)) == pytest.approx(60.0, abs=0.5)

    back = _faces_facing(m, [1, 0, 0])
    back_x = np.unique(np.round(m.centres[back, 0], 6))
    assert len(front_x) == 2 and len(back_x) == 2
    gap = front_x[1] - back_x[0]
    assert gap == pytest.approx(0.31, abs=cm)  # gap between target 1 and 2


def test_tank_footprints_helper_matches_mesh(load_terrain: Loader) -> None:
    m = load_terrain("tank", 0).mesh
    fp1, fp2 = tank_target_footprints()
    raised = m.centres[:, 2] > TANK_SPEC.floor_z_m + 1e-6
    xy = m.centres[raised, :2]
    inside = fp1.contains(xy, 1e-9) | fp2.contains(xy, 1e-9)
    assert inside.all()
    assert fp2.x_min_m - fp1.x_max_m == pytest.approx(TANK_SPEC.gap_m)
    assert fp1.y_max_m - fp1.y_min_m == pytest.approx(TANK_SPEC.length_a_m)


def test_tank_altitude_over_target(load_terrain: Loader) -> None:
    t = load_terrain("tank", 0)
    alt = t.altitude(np.array([[5.2, 0.0, -1.95], [2.0, 0.0, -1.95]]))
    np.testing.assert_allclose(alt, [2.0, 3.0], atol=1e-6)


def test_load_shared_terrain_rescales(tmp_path) -> None:
    path = tmp_path / "grid.asc"
    header = "ncols 4\nnrows 3\nxllcorner 0\nyllcorner 0\ncellsize 1\nNODATA_value -9999\n"
    path.write_text(header + "0 1 2 3\n1 2 3 4\n2 3 4 9\n")
    t = load_shared_terrain(path, relief_m=2.0, deepest_z_m=-5.5)
    np.testing.assert_allclose(t.mesh.bounds, [[0, -3.4, -5.5], [12, 3.4, -3.5]], atol=1e-9)
    assert t.mesh.edge_lengths.max() <= MAX_EDGE_M + 1e-9
    assert (t.mesh.normals[:, 2] > 0).all()
    # the first row of an ESRI grid is its north (+y) edge: 3 at the north-east corner, 9 at
    # the south-east one, on a relief of 2 m over heights 0-9
    corners = t.surface_z(np.array([[12.0 - 1e-6, 3.4 - 1e-6], [12.0 - 1e-6, -3.4 + 1e-6]]))
    np.testing.assert_allclose(corners, [-5.5 + 2.0 * 3 / 9, -3.5], atol=1e-3)
    path.write_text(header + "0 1 2 3\n1 -9999 3 4\n2 3 4 9\n")
    with pytest.raises(ValueError, match="1 NODATA cells"):
        load_shared_terrain(path)


def test_terrain_figure_is_written(load_terrain: Loader, tmp_path) -> None:
    from replan.plot import COVERAGE_COLORS, plot_terrain_3d, plot_terrain_top, save_terrain_figure

    t = load_terrain("tank", 0)
    path = save_terrain_figure(t, tmp_path / "figs" / "tank.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    colors = np.tile(COVERAGE_COLORS["uncovered"], (t.mesh.n_faces, 1))
    plot_terrain_top(t, face_colors=colors)
    with pytest.raises(ValueError, match=rf"face_colors must have shape \({t.mesh.n_faces}, 3\)"):
        plot_terrain_3d(t, face_colors=colors[:10])


# -- field sites ----------------------------------------------------------------------------------
needs_gebco = pytest.mark.skipif(
    not (BENCHMARKS_DIR / FIELD_GEBCO).is_file(), reason="shared GEBCO grid absent"
)


@needs_gebco
def test_field20_is_a_clean_20_m_site_open_only_at_its_rim(load_terrain: Loader) -> None:
    t = load_terrain("field20", 0)
    m = t.mesh
    assert t.name == "field20" and "GEBCO 2022" in t.description
    assert t.bounds_xy_m == (0.0, 20.0, -10.0, 10.0)
    np.testing.assert_allclose(m.bounds[:, :2], [[0.0, -10.0], [20.0, 10.0]], atol=1e-9)
    assert not m.degenerate.any()
    assert m.edge_lengths.max() <= FIELD_MAX_EDGE_M + 1e-9
    assert 15_000 <= m.n_faces <= 40_000
    edges = np.sort(m.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    unique, counts = np.unique(edges, axis=0, return_counts=True)
    assert counts.max() == 2
    rim = m.vertices[unique[counts == 1]]
    x, y = rim[..., 0], rim[..., 1]
    assert (np.isclose(x, 0) | np.isclose(x, 20) | np.isclose(y, -10) | np.isclose(y, 10)).all()
    # rocks and chimneys: faces a downward camera cannot see, some facing down
    assert m.areas[m.normals[:, 2] < np.cos(np.deg2rad(45))].sum() / m.area > 0.02
    assert m.areas[m.normals[:, 2] < -0.3].sum() > 0.2
    face, _ = m.first_hit(m.centres + 1e-4 * m.normals, m.normals, max_dist_m=2.0)
    hit = face >= 0
    assert not (np.einsum("ij,ij->i", m.normals[face[hit]], m.normals[hit]) > 0).any()


@needs_gebco
def test_field_sites_are_deterministic_and_the_seed_picks_another_patch(
    load_terrain: Loader,
) -> None:
    a, again, b = load_terrain("field20", 0), terrain.load("field20", 0), load_terrain("field20", 1)
    np.testing.assert_array_equal(a.mesh.vertices, again.mesh.vertices)
    assert a.mesh.vertices.shape != b.mesh.vertices.shape or not np.array_equal(
        a.mesh.vertices, b.mesh.vertices
    )


@needs_gebco
def test_field_limits_are_the_site_with_the_vehicles_altitude_window(load_terrain: Loader) -> None:
    t = load_terrain("field20", 0)
    lim = t.limits(TRI_TON)
    assert (lim.x_min_m, lim.x_max_m, lim.y_min_m, lim.y_max_m) == t.bounds_xy_m
    assert (lim.altitude_min_m, lim.altitude_max_m) == (1.0, 3.5)
    wp = lawnmower(t)
    assert lim.violations(wp, t.altitude(wp[:, :3])) == []
    assert wp[:, 0].max() - wp[:, 0].min() > 15.0  # the survey spans the site, not the tank


def test_field_sites_without_the_shared_grid_say_where_it_was_looked_for(monkeypatch) -> None:
    monkeypatch.setattr(benchmark_terrains, "BENCHMARKS_DIR", Path("/nonexistent"))
    with pytest.raises(FileNotFoundError, match="/nonexistent/terrains/gebco_100_100_6361.asc"):
        terrain.load("field20")
    with pytest.raises(ValueError, match="size_m=5.0 must be in"):
        benchmark_terrains.build_field(5.0)


def test_a_site_narrower_than_the_hulls_turning_circle_is_refused() -> None:
    with pytest.raises(ValueError, match=r"turns in a circle 1.52 m across, wider than the site"):
        Limits.of((0.0, 1.5, 0.0, 10.0), TRI_TON)
    with pytest.raises(ValueError, match=r"x_min, x_max, y_min, y_max\) with min < max; got"):
        Limits.of((0.0, -1.0, 0.0, 10.0), TRI_TON)
