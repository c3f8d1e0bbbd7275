"""Survey logs on disk and the calculation phase on them (:mod:`replan.logs`,
:mod:`replan.onsite`, :mod:`replan.autopilot`, ``replan plan``).

The simulator's survey of ``tank`` (profile ``ideal``, about 2 s) written to disk and read back
plans exactly the plan :func:`replan.mission.run_mission` plans in memory; a real seabed that no
one here wrote (``../shared/benchmarks/terrains/herkules_seabed.obj``, uuv_simulator's) is
planned on from its vertices; the mission file reads back to the same positions; and each kind
of bad input is an error that names its line or field.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import laspy
import numpy as np
import pytest
import trimesh

import planners
from experiments import cli_plan
from experiments.bench_plans import digest
from experiments.cli_plan import add_plan_command, parse_origin, reconstruct_params
from replan import autopilot, logs
from replan.autopilot import LocalFrame, nav_positions, read_qgc_wpl, write_qgc_wpl
from replan.clearance import leg_sequence
from replan.images import Image
from replan.mission import MissionConfig, observe_initial, run_mission
from replan.onsite import check_poses_near_cloud, plan_from_logs, write_outputs
from replan.planning import Plan, Waypoint
from replan.reconstruct import DecimateParams, NoiseParams, ReconstructParams, TriangulateParams
from replan.terrain import from_file
from replan.vehicle import TRI_TON, Limits

ROOT = Path(__file__).resolve().parents[1]
HERKULES = ROOT.parent / "shared" / "benchmarks" / "terrains" / "herkules_seabed.obj"
CONFIG = MissionConfig.paper()
#: For a cloud of a mesh's vertices, a few metres apart (the defaults are for a light-section
#: cloud a few mm apart): wide noise filters, long triangle edges, no decimation.
SPARSE = ReconstructParams(
    noise=NoiseParams(k_neighbours=4, std_ratio=3.0, radius_m=8.0, min_neighbours=2),
    triangulate=TriangulateParams(max_edge_m=12.0, min_angle_deg=1.0, max_spike_m=None),
    decimate=DecimateParams(target_reduction=0.0),
    max_edge_m=1.0,
    max_split_growth=None,
)
POSES_HEADER = "time_s,x_m,y_m,z_m,roll_deg,pitch_deg,yaw_deg,camera"


@pytest.fixture(scope="module")
def tank(load_terrain):
    """(terrain, what the survey left on site, the in-memory mission's plan), seed 0."""
    terrain = load_terrain("tank")
    onsite = observe_initial(terrain, TRI_TON, CONFIG, seed=0)
    mission = run_mission(terrain, planners.make("paper"), TRI_TON, CONFIG, seed=0, onsite=onsite)
    return terrain, onsite, mission.plan


# -- the round trip: simulator -> files -> plan --------------------------------------------------
def test_logs_round_trip_plans_the_in_memory_plan(tank, tmp_path):
    terrain, onsite, in_memory = tank
    files = logs.write_survey_log(tmp_path, onsite.survey)
    assert (files.points.name, files.poses.name) == ("points.ply", "poses.csv")
    points = logs.read_points(files.points)
    images = logs.read_poses(files.poses, TRI_TON)
    assert np.array_equal(points, onsite.survey.points)  # PLY of doubles: lossless
    assert len(images) == len(onsite.survey.images)
    for got, logged in zip(images, onsite.survey.images, strict=True):
        assert np.array_equal(got.pose, logged.pose)  # the estimate, as logged
        assert (got.camera, got.time_s, got.ok) == (logged.camera, logged.time_s, logged.ok)
        assert (got.speed_mps, got.yaw_rate_rps) == (logged.speed_mps, logged.yaw_rate_rps)
    assert not all(im.ok for im in images)  # the ideal profile's 2 % disturbed images survive

    result = plan_from_logs(
        points, images, TRI_TON, planners.make("paper"), CONFIG, limits=terrain.limits(TRI_TON)
    )
    assert np.array_equal(result.problem.start, onsite.start)  # the last logged pose
    assert result.mesh.n_faces == onsite.mesh.n_faces
    assert result.report.ratio == onsite.report.ratio
    assert in_memory.n_waypoints > 0
    assert digest(result.plan) == digest(in_memory)
    assert result.predicted.ratio > result.report.ratio
    # without limits: the cloud's horizontal extent with the vehicle's altitude window
    default = plan_from_logs(points, images, TRI_TON, planners.make("paper"), CONFIG)
    lo, hi = points[:, :2].min(axis=0), points[:, :2].max(axis=0)
    assert default.problem.limits == Limits.of((lo[0], hi[0], lo[1], hi[1]), TRI_TON)


def test_las_round_trip_moves_points_by_at_most_half_the_scale(tank, tmp_path):
    _, onsite, _ = tank
    files = logs.write_survey_log(tmp_path, onsite.survey, points_format="laz")
    assert files.points.suffix == ".laz"
    header = laspy.read(files.points).header
    assert np.array_equal(header.scales, np.full(3, logs.LAS_SCALE_M))
    back = logs.read_points(files.points)
    error = np.abs(back - onsite.survey.points).max()
    assert 0 < error <= logs.LAS_SCALE_M / 2 + 1e-12  # quantised, so not lossless


@pytest.mark.parametrize("suffix", [".xyz", ".txt", ".csv", ".ply", ".las"])
def test_written_clouds_read_back(tmp_path, suffix):
    rng = np.random.default_rng(3)
    p = np.column_stack(
        [rng.uniform(0, 12, 300), rng.uniform(-3, 3, 300), rng.normal(-5, 0.3, 300)]
    )
    back = logs.read_points(logs.write_points(tmp_path / f"cloud{suffix}", p))
    tol = logs.LAS_SCALE_M / 2 + 1e-12 if suffix == ".las" else 0.0
    assert np.abs(back - p).max() <= tol


def test_text_cloud_header_comments_commas_extra_columns_and_units(tmp_path):
    rows = [f"{x}, {y} ,{-5000 - x},  7, intensity" for x in range(10) for y in range(12)]
    text = "X,Y,Z,return,label\n# written by hand\n\n" + "\n".join(rows) + "\n// end\n"
    path = tmp_path / "cloud.csv"
    path.write_text(text)
    p = logs.read_points(path, units="mm")
    assert p.shape == (120, 3)
    assert np.allclose(p[13], [0.001, 0.001, -5.001])


def test_a_mesh_ply_gives_its_vertices(tmp_path):
    mesh = trimesh.creation.icosphere(subdivisions=2)  # 162 vertices
    path = tmp_path / "sphere.ply"
    mesh.export(path)
    p = logs.read_points(path)
    assert np.allclose(p, mesh.vertices, atol=1e-6)


# -- the mission file ----------------------------------------------------------------------------
def _plan_with_turns() -> Plan:
    """Three way points, headings changing, the second reached over a three-vertex leg."""
    start = np.array([2.0, -1.0, -3.0, 0.0])
    w = [
        Waypoint(4.0, -1.0, -3.2, np.pi / 2, "downward", np.array([1, 2])),
        Waypoint(6.0, 1.0, -3.1, np.pi / 2, "forward", np.array([3])),
        Waypoint(5.0, 2.0, -3.4, -np.pi / 4, "downward"),
    ]
    legs = (
        np.array([start[:3], w[0].position]),
        np.array([w[0].position, [5.0, 0.0, -2.5], [6.0, 1.0, -2.5], w[1].position]),
        np.array([w[1].position, w[2].position]),
    )
    return Plan("test", {}, start, tuple(w), legs)


def test_qgc_wpl_round_trip_positions_and_headings(tmp_path):
    plan = _plan_with_turns()
    frame = LocalFrame(43.2, 5.3, heading_of_x_deg=90.0)
    path = write_qgc_wpl(tmp_path / "m.waypoints", plan, (43.2, 5.3), yaw_rate_dps=5.0)
    lines = path.read_text().splitlines()
    assert lines[0] == "QGC WPL 110"
    assert all(len(line.split("\t")) == 12 for line in lines[1:])
    items = read_qgc_wpl(path)
    assert [it.seq for it in items] == list(range(len(items)))
    home = items[0]
    assert (home.current, home.frame, home.command, home.x, home.y, home.z) == (
        1, 0, 16, 43.2, 5.3, 0.0,
    )  # fmt: skip
    nav = [it for it in items[1:] if it.command == autopilot.MAV_CMD_NAV_WAYPOINT]
    assert all(it.frame == autopilot.MAV_FRAME_GLOBAL_RELATIVE_ALT for it in nav)
    assert all(it.z < 0 for it in nav)  # depth as negative altitude

    # every nav item is a commanded pose of the flight (a pivot's two items share one), in order
    seq, _ = leg_sequence(plan.start, plan.legs, plan.poses[:, 3])
    local = nav_positions(items, frame)
    index = np.linalg.norm(local[:, None, :3] - seq[None, :, :3], axis=2).argmin(axis=1)
    assert list(np.unique(index)) == list(range(len(seq))) and (np.diff(index) >= 0).all()
    assert np.abs(local[:, :3] - seq[index, :3]).max() < 1e-3
    expected_lat, expected_lon = frame.to_lat_lon(seq[index, 0], seq[index, 1])
    assert np.abs([it.x for it in nav] - expected_lat).max() < 1e-6
    assert np.abs([it.y for it in nav] - expected_lon).max() < 1e-6
    # the heading each nav item holds: the pose's, or (arriving at a pivot) the one before
    turns = [it for it in items if it.command == autopilot.MAV_CMD_CONDITION_YAW]
    assert [round(it.params[0], 6) for it in turns] == [90.0, 0.0, 135.0]  # start, wp 1, wp 3
    assert all(it.params[1] == 5.0 for it in turns)
    # holds: the start pivots half a turn; way point 1 pivots 90 deg at 5 deg/s, then 2 s
    holds = [it.params[0] for it in nav]
    assert holds[:2] == [0.0, 36.0]
    assert 18.0 + 2.0 in holds


def test_local_frame_matches_the_textbook_degree_lengths():
    """One degree of latitude and of longitude at 45 deg (the WGS-84 series of the
    meridian arc and the parallel), against the frame's radii."""
    frame = LocalFrame(45.0, 0.0)
    phi = np.deg2rad(45.0)
    lat_deg_m = 111132.92 - 559.82 * np.cos(2 * phi) + 1.175 * np.cos(4 * phi)
    lon_deg_m = 111412.84 * np.cos(phi) - 93.5 * np.cos(3 * phi) + 0.118 * np.cos(5 * phi)
    lat, lon = frame.to_lat_lon(np.array([0.0, 1000.0]), np.array([1000.0, 0.0]))
    assert lat[0] - 45.0 == pytest.approx(1000.0 / lat_deg_m, rel=1e-6)
    assert lon[1] == pytest.approx(1000.0 / lon_deg_m, rel=1e-6)
    assert lat[1] == 45.0 and lon[0] == 0.0  # x east, y north
    north_x = LocalFrame(45.0, 0.0, heading_of_x_deg=0.0)
    lat, lon = north_x.to_lat_lon(np.array([1000.0]), np.array([0.0]))
    assert lon[0] == pytest.approx(0.0, abs=1e-12) and lat[0] > 45.0
    assert north_x.heading_deg(0.0) == 0.0 and frame.heading_deg(np.pi / 2) == 0.0
    assert frame.heading_deg(0.0) == 90.0 and frame.heading_deg(-np.pi / 2) == 180.0
    x, y = frame.to_xy(*frame.to_lat_lon(np.array([123.4]), np.array([-56.7])))
    assert abs(x[0] - 123.4) < 1e-6 and abs(y[0] + 56.7) < 1e-6


# -- a real seabed no one here wrote -------------------------------------------------------------
def _lawnmower_images(terrain, depth_m: float) -> list[Image]:
    """Both cameras every metre along tracks 4 m apart at 2 m over the true seabed."""
    images, t = [], 0.0
    for k, y in enumerate(np.arange(-12.0, 12.1, 4.0)):
        xs = np.arange(-12.0, 12.1, 1.0)[:: -1 if k % 2 else 1]
        for x in xs:
            z = terrain.surface_z(np.array([[x, y]]))[0] - depth_m + 2.0
            for camera in TRI_TON.cameras:
                pose = np.array([x, y, z, np.pi if k % 2 else 0.0])
                images.append(Image(camera.name, pose, t, speed_mps=0.1))
            t += 10.0
    return images


@pytest.fixture(scope="module")
def herkules(tmp_path_factory):
    """The herkules seabed's vertices within 15 m of its centre, put at 30 m depth (its file
    has z from 0 up to 3.7 m), as an XYZ cloud, and a lawn-mower's poses over it."""
    if not HERKULES.is_file():
        pytest.skip(f"{HERKULES} is absent (the shared benchmark data)")
    folder = tmp_path_factory.mktemp("herkules")
    truth = from_file(HERKULES)
    v = truth.mesh.vertices
    near = (np.abs(v[:, 0]) <= 15.0) & (np.abs(v[:, 1]) <= 15.0)
    np.savetxt(folder / "seabed.xyz", v[near] - [0.0, 0.0, 30.0], fmt="%.6f")
    logs.write_poses(folder / "poses.csv", _lawnmower_images(truth, 30.0))
    return folder


def test_real_seabed_cloud_plans_and_writes_a_mission(herkules, tmp_path):
    points = logs.read_points(herkules / "seabed.xyz")
    images = logs.read_poses(herkules / "poses.csv", TRI_TON)
    assert len(points) == 171
    with pytest.raises(ValueError, match=r"median point spacing is 2\.\d+ m"):
        plan_from_logs(points, images, TRI_TON, planners.make("paper"), CONFIG)
    config = MissionConfig.paper(profile="sea", reconstruct=SPARSE, planner_time_limit_s=20.0)
    result = plan_from_logs(points, images, TRI_TON, planners.make("paper"), config)
    assert result.plan.status == "ok" and result.plan.n_waypoints > 10
    assert result.predicted.ratio > result.report.ratio + 0.2
    lim = result.problem.limits
    altitude = result.mesh.below(result.plan.poses[:, :3])[1]
    assert lim.violations(result.plan.poses, altitude) == []

    out = write_outputs(tmp_path, result, (63.4406, 10.4036))  # Trondheim fjord
    names = {"waypoints", "mission", "coverage", "coverage_before", "coverage_after", "plan"}
    assert names <= set(out) and all(p.is_file() for p in out.values())
    record = json.loads(out["coverage"].read_text())
    assert record["before"]["ratio"] == result.report.ratio
    assert record["predicted_after"]["ratio"] == result.predicted.ratio
    assert record["mesh"]["faces"] == result.mesh.n_faces
    by_camera = record["predicted_after"]["covered_area_by_camera_m2"]
    assert sum(by_camera.values()) == pytest.approx(record["predicted_after"]["covered_area_m2"])
    items = read_qgc_wpl(out["mission"])
    nav = nav_positions(items, LocalFrame(63.4406, 10.4036))
    waypoints = result.plan.poses[:, :3]
    nearest = np.abs(nav[:, None, :3] - waypoints[None]).max(axis=2).min(axis=0)
    assert nearest.max() < 1e-3  # every way point is in the mission, to the millimetre
    table = out["waypoints"].read_text().splitlines()
    assert table[0].startswith("kind,waypoint,x_m,y_m,z_m,yaw_deg,camera,faces,lat_deg")
    assert sum(row.startswith("waypoint,") for row in table) == result.plan.n_waypoints
    if "scene" in out:  # replan.view is there: `replan view DIR` loads what was written
        from replan.view import Scene

        scene = Scene.load(tmp_path)
        assert scene.waypoints.shape == (result.plan.n_waypoints, 4)
        assert np.array_equal(scene.coverage["before/any"], result.report.covered)


def test_plan_command_on_the_real_seabed(herkules, tmp_path, capsys):
    parser = argparse.ArgumentParser(prog="replan")
    add_plan_command(parser.add_subparsers(dest="command", required=True))
    sparse = [
        "noise.k_neighbours=4",
        "noise.std_ratio=3",
        "noise.radius_m=8",
        "noise.min_neighbours=2",
        "triangulate.max_edge_m=12",
        "triangulate.min_angle_deg=1",
        "triangulate.max_spike_m=none",
        "decimate.target_reduction=0",
        "max_edge_m=1",
        "max_split_growth=none",
    ]
    assert reconstruct_params(sparse) == SPARSE  # the library test's parameters
    argv = ["plan", "--points", str(herkules / "seabed.xyz"), "--images"]
    argv += [str(herkules / "poses.csv"), "--param", "min_cover=6", "--no-figures"]
    argv += ["--out", str(tmp_path), "--time-limit", "20"]
    for pair in sparse:
        argv += ["--reconstruct", pair]
    args = parser.parse_args(argv)
    assert args.func(args) == 0
    printed = capsys.readouterr().out
    assert "note: no --origin given" in printed
    assert "read 171 points" in printed and "profile sea" in printed
    items = read_qgc_wpl(tmp_path / "mission.waypoints")
    assert items[0].x == 0.0 and items[0].y == 0.0
    assert (tmp_path / "coverage.json").is_file() and not (tmp_path / "plan.png").exists()


def test_reconstruct_and_origin_options():
    params = reconstruct_params(["noise.radius_m=4", "triangulate.max_spike_m=none"])
    assert params.noise.radius_m == 4.0 and params.triangulate.max_spike_m is None
    assert params.decimate == ReconstructParams().decimate
    with pytest.raises(KeyError, match=r"NoiseParams has no field 'radius'; its fields: k_nei"):
        reconstruct_params(["noise.radius=4"])
    with pytest.raises(ValueError, match=r"noise.k_neighbours: 'many' is not a int"):
        reconstruct_params(["noise.k_neighbours=many"])
    with pytest.raises(KeyError, match=r"'noise' is a group; set one of noise.k_neighbours"):
        reconstruct_params(["noise=3"])
    assert parse_origin("43.5, -5.25") == (43.5, -5.25) and parse_origin(None) == (0.0, 0.0)
    with pytest.raises(ValueError, match=r"--origin must be LAT,LON .* got '43.5'"):
        parse_origin("43.5")


# -- bad input: each names where and what ----------------------------------------------------------
def _grid_rows(n: int = 12, z: float = -5.0) -> list[str]:
    return [f"{x} {y} {z}" for x in range(n) for y in range(n)]


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (
            "x y z\n" + "\n".join(_grid_rows()[:3] + ["4 nan 6"] + _grid_rows()[3:]),
            r"cloud\.xyz: line 5, field 2 \(y\): 'nan' is not a finite number",
        ),
        (
            "\n".join(_grid_rows()[:7] + ["1.0 2.0 deep"] + _grid_rows()[7:]),
            r"line 8, field 3 \(z\): 'deep' is not a number",
        ),
        ("\n".join(_grid_rows()[:2] + ["1.0 2.0"] + _grid_rows()[2:]), r"line 3 has 2 field"),
        ("1,2,3\n4;5;6\n", r"line 2 has 1 field\(s\) \('4;5;6'\); expected x y z \(comma-sep"),
        ("x y z\n# nothing measured\n", r"cloud\.xyz: holds no points"),
        ("x y z\n" + "\n".join(_grid_rows()[:5]), r"holds 5 points; at least 100 are needed"),
        (
            "\n".join(f"{x * 3000} {y * 3000} -30000" for x in range(11) for y in range(11)),
            r"spans 30000 m x 30000 m .* most likely in millimetres: pass units='mm'",
        ),
        ("\n".join(["1 2 -5"] * 200), r"holds 200 points but only 1 distinct ones; at least 100"),
        (
            "\n".join(f"{t} {2 * t} -5" for t in range(200)),
            r"cloud\.xyz: all 200 points lie on one line in x-y",
        ),
        (
            "x,y\n" + "\n".join(f"{x},{y}" for x in range(12) for y in range(12)),
            r"line 1 is a header naming the columns 'x', 'y', against 2 fields on the line after",
        ),
        (
            "\n".join(_grid_rows()[:4] + ["1_0 2 -5"] + _grid_rows()[4:]),
            r"line 5, field 1 \(x\): '1_0'",
        ),
    ],
    ids=[
        "nan",
        "not-a-number",
        "too-few-columns",
        "other-separator",
        "empty",
        "too-few",
        "mm",
        "duplicates",
        "collinear",
        "header-of-two-axes",
        "underscore",
    ],
)
def test_bad_clouds(tmp_path, text, match):
    path = tmp_path / "cloud.xyz"
    path.write_text(text)
    with pytest.raises(ValueError, match=match):
        logs.read_points(path)


def test_a_text_cloud_s_header_picks_its_columns(tmp_path):
    """Before, a header was skipped and x y z were the first three columns whatever it said:
    ``id,x,y,z`` read the ids as x (and the error advised millimetres)."""
    rng = np.random.default_rng(5)
    p = np.column_stack(
        [rng.uniform(0, 12, 150), rng.uniform(-3, 3, 150), rng.normal(-5, 0.3, 150)]
    )
    rows = [f"{k},{x!r},{y!r},{z!r}" for k, (x, y, z) in enumerate(p.tolist())]
    (tmp_path / "ids.csv").write_text("id,x,y,z\n" + "\n".join(rows) + "\n")
    assert np.array_equal(logs.read_points(tmp_path / "ids.csv"), p)
    rows = [f"{z!r} {x!r} {y!r}" for x, y, z in p.tolist()]
    (tmp_path / "zxy.xyz").write_text("Z_m X_m Y_m\n" + "\n".join(rows) + "\n")
    assert np.array_equal(logs.read_points(tmp_path / "zxy.xyz"), p)
    rows = [
        f"{x!r} {y!r} {z!r}" for x, y, z in p.tolist()
    ]  # a BOM, no header: the first row is a point
    (tmp_path / "bom.xyz").write_bytes("\ufeff".encode() + "\n".join(rows).encode())
    assert np.array_equal(logs.read_points(tmp_path / "bom.xyz"), p)


def test_bad_cloud_files_and_units(tmp_path):
    path = tmp_path / "cloud.xyz"
    path.write_text(
        "\n".join(f"{x * 3000} {y * 3000} -30000" for x in range(11) for y in range(11))
    )
    assert np.abs(logs.read_points(path, units="mm")).max() == 30.0  # as the error advised
    with pytest.raises(ValueError, match=r"units='km' is not a length unit here; use one of"):
        logs.read_points(path, units="km")
    (tmp_path / "cloud.e57").write_text("1 2 3\n")
    with pytest.raises(ValueError, match=r"unsupported point cloud file type '\.e57'; use one"):
        logs.read_points(tmp_path / "cloud.e57")
    with pytest.raises(FileNotFoundError, match="no point cloud file"):
        logs.read_points(tmp_path / "missing.ply")
    (tmp_path / "folder.ply").mkdir()
    with pytest.raises(FileNotFoundError, match=r"folder\.ply: it is a folder"):
        logs.read_points(tmp_path / "folder.ply")
    p = np.column_stack([np.arange(200.0), np.zeros(200), np.full(200, -5.0)])
    header = "ply\nformat binary_little_endian 1.0\nelement vertex 200\n"
    header += "property double x\nproperty double y\nproperty double z\nend_header\n"
    p[17, 2] = np.nan
    (tmp_path / "bad.ply").write_bytes(header.encode() + p.astype("<f8").tobytes())
    with pytest.raises(
        ValueError, match=r"bad\.ply: vertex 17 \(counting from 0\), coordinate z.*\(1 vertices are"
    ):
        logs.read_points(tmp_path / "bad.ply")
    (tmp_path / "bad.laz").write_bytes(b"not a laz file at all")
    with pytest.raises(ValueError, match=r"bad\.laz: not a readable LAZ file"):
        logs.read_points(tmp_path / "bad.laz")


ROW = "0.0,1.0,2.0,-3.0,0,0,90,downward"


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (
            f"{POSES_HEADER}\n{ROW}\n10.0,1,2,-3,0,0,0,forward\n5.0,1,2,-3,0,0,0,forward\n",
            r"poses\.csv: line 4, column time_s: 5\.0 is earlier than line 3's 10\.0",
        ),
        (
            f"{POSES_HEADER}\n{ROW}\n1.0,1,2,-3,0,0,0,side\n",
            r"line 3, column camera: 'side' is not a camera of vehicle 'Tri-TON'; its "
            r"cameras: forward, downward",
        ),
        (
            "time_s,x_m,y_m,z_m,roll_deg,pitch_deg,camera\n0,1,2,-3,0,0,downward\n",
            r"line 1 \(the header\) lacks the column\(s\) yaw_deg; expected time_s,x_m",
        ),
        (f"{POSES_HEADER}\n0.0,1.0,2.0,nan,0,0,90,downward\n", r"line 2, column z_m: 'nan' is"),
        (f"{POSES_HEADER}\n0.0,1.0,2.0,-3,12.0,0,90,downward\n", r"roll_deg: 12\.0 deg is beyond"),
        (f"{POSES_HEADER},yaw_rad\n{ROW},1.5\n", r"names unknown column\(s\) 'yaw_rad'"),
        (f"{POSES_HEADER}\n{ROW},1\n", r"line 2 has 9 fields; the header names 8"),
        (
            f"{POSES_HEADER},ok\n{ROW},maybe\n",
            r"line 2, column ok: 'maybe' is not one of true, yes, 1, on, false",
        ),
        (f"{POSES_HEADER}\n", r"holds no poses, only its header"),
        ("", r"the file is empty; expected the header line time_s,x_m"),
        (
            f"{POSES_HEADER.replace('time_s', 'Time_s')}\n{ROW}\n",
            r"lacks the column\(s\) time_s; .*; it names 'Time_s': the column names are lower case",
        ),
        (
            f"{POSES_HEADER.replace(',', ';')}\n{ROW.replace(',', ';')}\n",
            r"its one field 'time_s;x_m;.*' is split by semicolons: separate them by commas",
        ),
        (
            f"{POSES_HEADER}\n{ROW}\n1.0,1.0,2.0,3.0,0,0,90,downward\n",
            r"line 3, column z_m: 3\.0 is above the water surface \(z = 0\); z is up, negative",
        ),
        (f"{POSES_HEADER}\n0.0,1_0,2.0,-3.0,0,0,90,downward\n", r"column x_m: '1_0' is not a n"),
    ],
    ids=[
        "out-of-order",
        "unknown-camera",
        "missing-column",
        "nan",
        "rolled",
        "unknown-column",
        "field-count",
        "bad-ok",
        "no-poses",
        "empty",
        "header-case",
        "semicolons",
        "above-the-surface",
        "underscore",
    ],
)
def test_bad_poses(tmp_path, text, match):
    path = tmp_path / "poses.csv"
    path.write_text(text)
    with pytest.raises(ValueError, match=match):
        logs.read_poses(path, TRI_TON)


def test_poses_allow_equal_times_and_wrap_compass_style_yaws(tmp_path):
    path = tmp_path / "poses.csv"
    path.write_text(f"{POSES_HEADER}\n{ROW}\n0.0,1.0,2.0,-3.0,0.5,-0.5,270,forward\n")
    images = logs.read_poses(path, TRI_TON)
    assert [im.camera for im in images] == ["downward", "forward"]
    assert images[1].pose[3] == pytest.approx(-np.pi / 2)  # 270 deg is -90 deg


def test_poses_with_a_byte_order_mark_and_windows_line_ends(tmp_path):
    """Before, a BOM (Excel's "CSV UTF-8") was 'the header lacks the column(s) time_s'."""
    path = tmp_path / "poses.csv"
    path.write_bytes(f"\ufeff{POSES_HEADER}\r\n{ROW}\r\n".encode())
    (image,) = logs.read_poses(path, TRI_TON)
    assert image.camera == "downward" and np.array_equal(image.pose[:3], [1.0, 2.0, -3.0])
    with pytest.raises(FileNotFoundError, match=r"no poses file at .*: it is a folder"):
        logs.read_poses(tmp_path, TRI_TON)
    path.write_text(f"{POSES_HEADER}\n0.0,1.0,2.0,-0.5,0,0,90,downward\n")
    with pytest.raises(ValueError, match=r"-0\.5 is above the water surface \(z = -1\)"):
        logs.read_poses(path, TRI_TON, surface_z_m=-1.0)


def _images(yaws_deg, z: float = -3.0) -> list[Image]:
    return [
        Image("downward", np.array([x, y, z, np.deg2rad(yaw)]), 10.0 * k)
        for k, (x, y, yaw) in enumerate(yaws_deg)
    ]


def test_yaws_that_look_like_radians():
    lawnmower = [(x, 0.0, 0.0) for x in range(5)] + [(x, 2.0, 180.0) for x in range(5)]
    assert not logs.yaws_look_like_radians(_images(lawnmower))
    in_radians = [(x, y, np.deg2rad(yaw)) for x, y, yaw in lawnmower]  # yaw_deg 0 and pi
    assert logs.yaws_look_like_radians(_images(in_radians))
    assert not logs.yaws_look_like_radians(_images([(0.0, 0.0, 0.0), (1.0, 0.0, 0.0)]))


def _tank_cloud() -> np.ndarray:
    """A 12 m x 6 m floor at 5 m depth, metres."""
    x, y = np.meshgrid(np.linspace(0, 12, 40), np.linspace(-3, 3, 20))
    return np.column_stack([x.ravel(), y.ravel(), np.full(x.size, -5.0)])


def test_a_cloud_in_centimetres_is_named_as_such():
    """Before, the hint tried mm first and a cloud in cm was 'looks like it is in mm' (a cloud
    1000 times smaller still lay within reach of a pose); and a cloud 10 times too small (cm
    read with --units mm) passed, as one pose lay within reach of it."""
    images = _images([(x, y, 0.0) for x in range(0, 12, 2) for y in (-2.0, 0.0, 2.0)])
    with pytest.raises(ValueError, match=r"none of the 18 .*looks like it is in cm: read in cm"):
        check_poses_near_cloud(_tank_cloud() * 100, images, 4.0)
    with pytest.raises(
        ValueError, match=r"only 7 of the 18 .* read in 'mm'.*in cm: read in cm, 18"
    ):
        check_poses_near_cloud(_tank_cloud() * 100 * 1e-3, images, 4.0, units="mm")
    distance = check_poses_near_cloud(_tank_cloud(), images, 4.0)
    assert distance.shape == (18,) and np.allclose(distance, 2.0, atol=0.02)


def test_the_plan_command_notes_far_images_and_radians(tmp_path):
    args = argparse.Namespace(points="cloud.xyz", images="poses.csv", units="m")
    far = _images([(x, 0.0, 0.0) for x in range(10)] + [(500.0, 0.0, 0.0)])
    (note,) = cli_plan._notes(args, _tank_cloud(), far, 4.0)
    assert note.startswith("note: 1 of the 11 images in poses.csv lie farther than 4 m (the")
    assert "the first at time 100 s, (500, 0, -3) m" in note
    radians = _images([(x, 0.0, 0.0) for x in range(5)] + [(x, 2.0, np.pi) for x in range(5)])
    (note,) = cli_plan._notes(args, _tank_cloud(), radians, 4.0)
    assert note.startswith("note: every yaw_deg in poses.csv is within +-2 pi; the column is")
    with pytest.raises(ValueError, match=r"^cloud\.xyz and poses\.csv: none of the 11 logged"):
        cli_plan._notes(args, _tank_cloud() * 1000, far, 4.0)


def test_plan_out_that_is_a_file_fails_before_reading_anything(tmp_path, capsys):
    """Before, it was found after the whole calculation phase, when the outputs were written."""
    from experiments import cli

    (tmp_path / "out").write_text("a file")
    argv = ["plan", "--points", str(tmp_path / "nowhere.ply"), "--images", "nowhere.csv"]
    for out in (tmp_path / "out", tmp_path / "out" / "sub"):
        assert cli.main([*argv, "--out", str(out)]) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert err == [f"replan: error: cannot use {tmp_path / 'out'} as a folder: it is a file"]


def test_a_cloud_in_millimetres_is_caught_against_the_poses():
    """A tank 12 m x 6 m at 5 m depth written in mm passes the cloud's own test (12 km wide,
    5 km deep); the poses, in metres, are then thousands of 'm' from it."""
    x, y = np.meshgrid(np.linspace(0, 12, 40), np.linspace(-3, 3, 20))
    cloud_mm = np.column_stack([x.ravel(), y.ravel(), np.full(x.size, -5.0)]) * 1000.0
    images = [Image("downward", np.array([6.0, 0.0, -3.0, 0.0]), 0.0)]
    with pytest.raises(ValueError, match=r"nearest is 4999 m away.*looks like it is in mm"):
        plan_from_logs(cloud_mm, images, TRI_TON, planners.make("paper"), CONFIG)
    with pytest.raises(ValueError, match=r"image 0 is from camera 'side', which vehicle"):
        side = [Image("side", np.array([6.0, 0.0, -3.0, 0.0]), 0.0)]
        plan_from_logs(cloud_mm / 1000, side, TRI_TON, planners.make("paper"), CONFIG)


def test_bad_mission_frames(tmp_path):
    plan = _plan_with_turns()
    with pytest.raises(ValueError, match=r"origin latitude 95\.0 is outside \[-90, 90\] deg"):
        write_qgc_wpl(tmp_path / "m.waypoints", plan, (95.0, 0.0))
    with pytest.raises(ValueError, match=r"origin longitude 200\.0 is outside \[-180, 180\] deg"):
        write_qgc_wpl(tmp_path / "m.waypoints", plan, (0.0, 200.0))
    with pytest.raises(ValueError, match=r"lies 0\.500 m above the water surface"):
        write_qgc_wpl(tmp_path / "m.waypoints", plan, (0.0, 0.0), surface_z_m=-3.5)
    far = LocalFrame(0.0, 0.0)
    with pytest.raises(ValueError, match=r"more than 10000 m from the origin"):
        far.to_lat_lon(np.array([20_000.0]), np.array([0.0]))
    assert not (tmp_path / "m.waypoints").exists()
    (tmp_path / "x.waypoints").write_text("QGC WPL 120\n")
    with pytest.raises(ValueError, match=r"line 1 is 'QGC WPL 120'; a WPL file starts with"):
        read_qgc_wpl(tmp_path / "x.waypoints")


def test_plan_command_writes_no_mission_for_a_failed_plan_and_no_stale_files(
    herkules, tmp_path, capsys, monkeypatch
):
    import dataclasses

    import replan.onsite as onsite

    parser = argparse.ArgumentParser(prog="replan")
    add_plan_command(parser.add_subparsers(dest="command", required=True))
    argv = ["plan", "--points", str(herkules / "seabed.xyz"), "--images"]
    argv += [str(herkules / "poses.csv"), "--param", "min_cover=6", "--no-figures"]
    argv += ["--out", str(tmp_path), "--time-limit", "20", "--origin", "63.44,10.40"]
    sparse = ["noise.k_neighbours=4", "noise.std_ratio=3", "noise.radius_m=8"]
    sparse += ["noise.min_neighbours=2", "triangulate.max_edge_m=12"]
    sparse += ["triangulate.min_angle_deg=1", "triangulate.max_spike_m=none"]
    sparse += ["decimate.target_reduction=0", "max_edge_m=1", "max_split_growth=none"]
    for pair in sparse:
        argv += ["--reconstruct", pair]
    args = parser.parse_args([*argv, "--mission-format", "wpl", "plan"])
    assert args.func(args) == 0
    assert (tmp_path / "mission.plan").is_file()
    args = parser.parse_args(argv)  # the WPL file only: the earlier plan's .plan goes
    assert args.func(args) == 0
    assert not (tmp_path / "mission.plan").exists()
    assert "removed an earlier plan's mission.plan" in capsys.readouterr().out
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}

    real = onsite.plan_from_logs

    def failing(*a, **k):
        result = real(*a, **k)
        return dataclasses.replace(result, plan=dataclasses.replace(result.plan, status="failed"))

    monkeypatch.setattr(onsite, "plan_from_logs", failing)
    args = parser.parse_args(argv)
    assert args.func(args) == 1
    assert "no mission written: the plan is failed" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before  # left as it was


def test_an_ascii_ply_cut_off_halfway_is_refused_not_half_read(tmp_path):
    """Its header still announces every vertex; read as it was, half the site was planned."""
    from replan.validation import read_mesh_file

    pts = np.random.default_rng(0).random((50, 3))
    head = ["ply", "format ascii 1.0", "element vertex 50"]
    head += ["property float x", "property float y", "property float z"]
    body = [" ".join(f"{v:.4f}" for v in p) for p in pts]
    (tmp_path / "whole.ply").write_text("\n".join([*head, "end_header", *body]) + "\n")
    assert logs.read_points(tmp_path / "whole.ply", min_points=10).shape == (50, 3)
    (tmp_path / "cut.ply").write_text("\n".join([*head, "end_header", *body[:25]]) + "\n")
    with pytest.raises(ValueError, match="announces 50 vertex elements but the file holds 25"):
        logs.read_points(tmp_path / "cut.ply", min_points=10)
    faces = ["element face 2", "property list uchar int vertex_indices", "end_header"]
    mesh = [*head[:2], "element vertex 4", *head[3:], *faces]
    mesh += ["0 0 0", "1 0 0", "0 1 0", "1 1 0", "3 0 1 2"]  # the second face cut off
    (tmp_path / "cut_mesh.ply").write_text("\n".join(mesh) + "\n")
    with pytest.raises(ValueError, match="announces 2 face elements but the file holds 1"):
        read_mesh_file(tmp_path / "cut_mesh.ply")
