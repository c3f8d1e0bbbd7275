"""The paper's tank experiment (experiments.paper_tank): its settings' sources, its registration
and report, its command line. Fast: no mission is flown."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from experiments import paper_tank
from replan.benchmark_terrains import TANK_SPEC, tank_target_footprints
from replan.reconstruct import (
    NoiseParams,
    ReconstructParams,
    reconstruct_mesh,
    remove_noise,
    voxel_thin,
)
from replan.survey import lawnmower, simulate_survey
from replan.terrain import load
from replan.vehicle import TRI_TON

#: The paper's Table V: way points 2, 3, 5 and 6, the forward views along +-y of the targets'
#: side walls.
TABLE_V_SIDE_VIEWS = paper_tank.PAPER_TABLE_V[1:3] + paper_tank.PAPER_TABLE_V[4:]


def test_view_distance_is_what_table_v_implies():
    half = TANK_SPEC.length_a_m / 2.0  # the side walls, targets centred on y = 0
    depression = np.deg2rad(13.2)
    implied = []
    for _, y, _, yaw_deg in TABLE_V_SIDE_VIEWS:
        across = abs(y) - half  # the view's horizontal distance across to the wall ...
        horizontal = across / abs(np.sin(np.deg2rad(yaw_deg)))  # ... along its heading: D'
        implied.append(horizontal / np.cos(depression))
    assert 2.4 < min(implied) and max(implied) < 2.6, implied
    assert min(implied) - 0.05 <= paper_tank.VIEW_DISTANCE_M <= max(implied) + 0.05


def test_table_v_depths_fit_a_shorter_view_distance_than_its_y():
    # eq. 3: a forward view stands D sin(13.2 deg) above its face; way point 5 (depth 4.5 m)
    # over the 4.95 m floor leaves room for D <= 0.45 / 0.2284 = 1.970 m, where its y says
    # 2.44-2.54 m; at D = 2.5 m its face would be 4.5 + 0.571 - 4.95 = 0.121 m under the floor
    assert paper_tank._table_v_max_view_distance_m() == pytest.approx(1.970, abs=1e-3)
    assert paper_tank._table_v_below_floor_m() == pytest.approx(0.121, abs=1e-3)
    assert paper_tank._table_v_max_view_distance_m() < paper_tank.VIEW_DISTANCE_M


@pytest.fixture(scope="module")
def ideal_cloud():
    tank = load("tank")
    log = simulate_survey(tank, TRI_TON, lawnmower(tank), seed=0)
    return voxel_thin(log.points)[0]


def _kept(cloud: np.ndarray, noise: NoiseParams) -> dict[str, float]:
    """Fraction kept of the floor (away from the targets) and of target 1's side walls."""
    _, keep = remove_noise(cloud, noise)
    x, y, z = cloud.T
    t1, t2 = tank_target_footprints()
    away = ~t1.contains(cloud[:, :2], 0.5) & ~t2.contains(cloud[:, :2], 0.5)
    floor = away & (np.abs(z - TANK_SPEC.floor_z_m) < 0.02)
    side = (
        (np.abs(np.abs(y) - t1.y_max_m) < 0.02)
        & (x > t1.x_min_m + 0.02)
        & (x < t1.x_min_m + 0.5)
        & (z > TANK_SPEC.floor_z_m + 0.05)
    )
    return {"floor": float(keep[floor].mean()), "side": float(keep[side].mean())}


def test_tight_denoising_removes_part_of_the_walls_and_keeps_the_floor(ideal_cloud):
    # section VII: "the surface of the wall disappeared partly"; Table IV still measures the floor
    tight = _kept(ideal_cloud, paper_tank.TIGHT_NOISE)
    assert tight["floor"] >= 0.95
    assert tight["side"] <= 0.85
    good = _kept(ideal_cloud, NoiseParams())
    assert good["floor"] >= 0.99 and good["side"] >= 0.99
    # asking for the neighbours of a surface seen at every voxel (12 within 4 cm) takes the
    # floor too: why TIGHT_NOISE does not
    twelve = _kept(
        ideal_cloud, NoiseParams(k_neighbours=16, std_ratio=0.5, radius_m=0.04, min_neighbours=12)
    )
    assert twelve["floor"] < 0.7


def _face_areas(cloud: np.ndarray, mesh_params: dict) -> tuple[float, float, int]:
    """Mean area of the flat and of the steep faces ([d]: more than 45 deg from level) of the
    mesh the tight denoising and ``mesh_params`` build of ``cloud``, and its faces."""
    params = ReconstructParams(noise=paper_tank.TIGHT_NOISE, **mesh_params)
    mesh = reconstruct_mesh(cloud, params)
    steep = mesh.normals[:, 2] < np.cos(np.deg2rad(45.0))
    return float(mesh.areas[~steep].mean()), float(mesh.areas[steep].mean()), mesh.n_faces


def test_a_harder_decimation_coarsens_the_walls_with_the_floor(ideal_cloud):
    # table.md: the paper's all-forward plan would need floor faces several times larger than
    # wall faces; decimating harder (the paper's splitting step suggests faces larger than an
    # image) does not give that: QEM coarsens the targets' walls as much as the floor
    flat, steep, faces = _face_areas(ideal_cloud, paper_tank.PAPER_MESH)
    coarse_flat, coarse_steep, coarse_faces = _face_areas(ideal_cloud, paper_tank.COARSE_MESH)
    assert coarse_faces < 0.6 * faces
    assert coarse_steep > 1.5 * steep
    assert coarse_flat < 1.5 * coarse_steep and flat < 1.5 * steep


def test_route_registration_differences():
    # three routes, each with its own constant navigation error (estimate minus truth)
    t = np.arange(0.0, 300.0, 0.5)
    truth = np.column_stack([t, np.full(t.size, 5.5), np.zeros(t.size), np.full((t.size, 2), -3)])
    shift = np.array([[0.01, -0.02], [0.15, 0.03], [0.05, 0.10]])
    route = np.minimum(t // 100, 2).astype(int)
    estimate = truth.copy()
    estimate[:, 1:3] += shift[route]
    when = np.arange(0.25, 300.0, 1.0)
    point_route = np.minimum(when // 100, 2).astype(int)
    points = np.column_stack(
        [np.full(when.size, 5.5), np.zeros(when.size), np.full(when.size, -4.5)]
    )
    log = SimpleNamespace(
        flight=SimpleNamespace(trajectory=truth, estimate=estimate),
        points=points,
        point_time_s=when,
        point_track=point_route,
        point_is_outlier=np.zeros(when.size, bool),
    )
    reg = paper_tank.route_registration(SimpleNamespace(survey=log))
    assert reg["dx_2_1"] == pytest.approx(0.14)
    assert reg["dx_2_3"] == pytest.approx(0.10)
    assert reg["dy_3_1"] == pytest.approx(0.12)


def _fake_results(seeds=(0, 1)):
    rows = []
    for s in seeds:
        for method, phase in paper_tank.PAPER_TABLE_VI:
            paper = paper_tank.PAPER_TABLE_VI[(method, phase)]
            rows.append(
                {
                    "seed": s,
                    "method": method,
                    "phase": phase,
                    "paper_coverage": paper[0],
                    "coverage": 0.7 + 0.01 * s,
                    "paper_coverage_forward": paper[1],
                    "coverage_forward": 0.03,
                    "coverage_truth": 0.71,
                    "waypoints": np.nan if phase == "initial" else 12 + s,
                    "forward_waypoints": np.nan if phase == "initial" else 1,
                    "waypoints_adjusted": np.nan if phase == "initial" else 2,
                }
            )
    tanks = []
    for s in seeds:
        for parameter, (before, after) in paper_tank.PAPER_TABLES_III_IV.items():
            tanks.append(
                {
                    "seed": s,
                    "parameter": parameter,
                    "unit": "deg" if parameter == "theta" else "cm",
                    "ground_truth": 31.0 if parameter.startswith("gap") else 100.0,
                    "before_denoising": 20.0 + s if parameter.startswith("gap") else 100.0,
                    "after_denoising": np.nan if (parameter == "theta" and s == 1) else 90.0,
                    "points_before": 100,
                    "points_after": 0 if (parameter == "theta" and s == 1) else 50,
                    "paper_before": before,
                    "paper_after": after,
                    "dx_2_1_cm": 11.0 + s,
                    "dx_2_3_cm": 5.0,
                    "dy_3_1_cm": -2.0,
                    "denoising_kept": 0.85,
                }
            )
    diags = pd.DataFrame([{"seed": s, "steep_share": 0.11, "m15_waypoints": 12} for s in seeds])
    return pd.DataFrame(rows), pd.DataFrame(tanks), diags


def test_report_puts_each_table_beside_the_paper():
    table, tanks, diags = _fake_results()
    text = paper_tank.report(table, tanks, diags)
    assert "--seeds 0 1" in text
    assert "| original | re-observation | 0.82 | 0.705 ± 0.007 | 0.16 | 0.030 ± 0.000 |" in text
    assert "| gap between target 1 and 2 [cm] | 31 | 19 | 20.5 ± 0.7 | 31 |" in text
    assert "| theta [deg] | 100 | 62 | 100.0 ± 0.0 | - | 90.0 (1 NaN) | 0 |" in text
    assert (
        "| 1 | 100.0 | 100.0 | 100.0 | 100.0 | 21.0 | 100.0 | +12.0 | +5.0 | -2.0 | 0.85 |" in text
    )
    assert "## Remaining differences and their causes" in text
    assert "11.0%" in text  # the steep share of the mesh, from the diagnostics


def test_main_takes_seeds(monkeypatch, tmp_path):
    calls = []

    def fake_run_seeds(seeds):
        calls.append(tuple(seeds))
        table, tanks, diags = _fake_results(seeds)
        return table, {}, tanks, diags

    monkeypatch.setattr(paper_tank, "run_seeds", fake_run_seeds)
    monkeypatch.setattr(paper_tank, "write", lambda *args, **kwargs: None)
    assert paper_tank.main(["--seeds", "3", "4", "--out", str(tmp_path)]) == 0
    assert paper_tank.main(["--seed", "7", "--out", str(tmp_path)]) == 0
    assert paper_tank.main(["--out", str(tmp_path)]) == 0
    assert calls == [(3, 4), (7,), paper_tank.SEEDS]
