"""Every kind of bad input gives a clear error: its type, and a message naming the parameter,
the value or the file (:mod:`replan.validation`). Command-line inputs go through
``experiments.cli.main``; library inputs are given directly. No mission is run: meshes are built
small, the overhang is a small terrain surveyed once."""

from __future__ import annotations

import dataclasses
import errno
import struct
import time

import numpy as np
import pytest
import trimesh

import planners
from experiments import cli, scaling
from planners.pipeline import Budget, Grouping, Pipeline, Recorder
from planners.stages import (
    CostBenefit,
    HeadingTour,
    PaperCandidates,
    RichCandidates,
    Screening,
    SetCover,
    StraightTransit,
)
from replan import validation as v
from replan.coverage import Criteria, evaluate
from replan.mesh import Mesh
from replan.mission import MissionConfig
from replan.planning import Plan, PlanningProblem, Waypoint
from replan.reconstruct import ReconstructParams, TriangulateParams, reconstruct_mesh_timed
from replan.survey import lawnmower, simulate_survey
from replan.terrain import Terrain, from_file, heightmap_mesh
from replan.validation import ParameterError
from replan.vehicle import TRI_TON

START = np.array([4.0, 0.0, -3.5, 0.0])


def _floor(n: int = 21, spacing_m: float = 0.25, z_m: float = -5.5) -> Mesh:
    return heightmap_mesh(np.full((n, n), z_m), spacing_m, origin=(2.0, -2.5))


def _problem(mesh: Mesh | None = None, **kwargs) -> PlanningProblem:
    mesh = mesh or _floor()
    return PlanningProblem(mesh, evaluate(mesh, [], TRI_TON), TRI_TON, START, Criteria(), **kwargs)


def _error(capsys, argv: list[str]) -> tuple[int, str]:
    """Run the command line; its exit code and its one-line error."""
    code = cli.main(argv)
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    return code, err


# -- the command line: --param values parsed by their declared type --------------------------------


@pytest.mark.parametrize(
    ("text", "value"),
    [("false", False), ("no", False), ("0", False), ("OFF", False), ("true", True), ("yes", True)],
)
def test_cli_booleans_parse_strictly(text, value):
    assert cli._params([f"enforce_limits={text}"], "paper") == {"enforce_limits": value}


def test_cli_values_take_their_parameters_types():
    params = cli._params(
        ["min_cover=6", "view_distance_m=1.5", "improve=none", "leg_check_step_m=0.1"], "paper"
    )
    assert params == {
        "min_cover": 6,
        "view_distance_m": 1.5,
        "improve": "none",
        "leg_check_step_m": 0.1,
    }
    assert type(params["min_cover"]) is int
    rich = cli._params(["view_distances_m=1.5,2", "view_budget=none"], "ilp+ortools")
    assert rich == {"view_distances_m": (1.5, 2.0), "view_budget": None}
    planners.make("ilp+ortools", **rich)


@pytest.mark.parametrize(
    ("planner", "pair", "message"),
    [
        ("paper", "enforce_limits=maybe", r"enforce_limits='maybe' must be a bool"),
        ("paper", "view_distance_m=nan", r"view_distance_m='nan' must be a number in \(0, 100\)"),
        ("paper", "view_distance_m=two", r"view_distance_m='two' must be a number"),
        ("paper", "min_cover=6.5", r"min_cover='6.5' must be an integer in \[0, 100000\]"),
        ("paper", "leg_check_step_m=1e-9", r"leg_check_step_m='1e-9' must be a number in \[0.001"),
        ("paper", "improve=2opt", r"improve='2opt' must be one of '3opt', 'none'"),
        ("paper", "group_link_m=50", r"group_link_m='50' must be a number in \[0, 2\]"),
        ("cost-benefit", "min_rate_m2_per_m=-1", r"min_rate_m2_per_m='-1' must be a number in"),
        ("cost-benefit", "match_screening=2", r"match_screening='2' must be a bool"),
        ("cost-benefit+resample", "drop_below=-3", r"drop_below='-3' must be an integer in"),
        ("ilp+ortools", "view_budget=0", r"view_budget='0' must be None or an integer in \[1,"),
        ("ilp+ortools", "n_free_headings=1000", r"n_free_headings='1000' must be an integer"),
        ("ilp+ortools", "view_distances_m=", r"view_distances_m='' must be 1 to 16 numbers"),
        ("paper", "min_cover", r"planner parameters are name=value; got 'min_cover'"),
        ("paper", "nope=1", r"planner 'paper' has no parameter 'nope'; its parameters:"),
    ],
)
def test_cli_bad_param_is_a_one_line_error_naming_it(capsys, planner, pair, message):
    code, err = _error(capsys, ["mission", "--planner", planner, "--param", pair])
    assert code == 2
    assert re_search(message, err)
    if "=" in pair and "nope" not in pair:
        assert f"planner {planner!r}" in err


def re_search(pattern: str, text: str) -> bool:
    import re

    return re.search(pattern, text) is not None


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--sizes", "100000000"], r"sizes='100000000' must be an integer in \[100, 500000\]"),
        (["--sizes", "1e3"], r"sizes='1e3' must be an integer"),
        (["--planner-budget-s", "-1"], r"planner_budget_s='-1' must be a number in \(0, 86400\]"),
        (["--planner-budget-s", "inf"], r"planner_budget_s='inf' must be a number"),
        (["--field", "--sizes", "1000"], r"--sizes are face counts of the fBm series"),
    ],
)
def test_scaling_options_have_bounds(capsys, argv, message):
    with pytest.raises(SystemExit) as stop:
        scaling.main(argv)
    assert stop.value.code == 2
    assert re_search(message, capsys.readouterr().err)


@pytest.mark.parametrize(
    "argv",
    [
        ["mission", "--seed", "-1"],
        ["survey", "tank", "--seed", "-1"],
        ["experiment", "paper_tank", "--seeds", "0", "-1"],
        ["mission", "--seed", "1.5"],
    ],
)
def test_a_seed_out_of_range_is_named_at_once(capsys, argv):
    """Before, a negative seed ran until numpy said 'expected non-negative integer'."""
    with pytest.raises(SystemExit) as stop:
        cli.main(argv)
    assert stop.value.code == 2
    assert re_search(
        r"seeds?='[^']*' must be an integer in \[0, 4294967295\]", capsys.readouterr().err
    )


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--workers", "0"], r"workers='0' must be an integer in \[1, 4096\]"),
        (["--workers", "-3"], r"workers='-3' must be an integer in \[1, 4096\]"),
        (["--dask-local", "0"], r"dask_local='0' must be an integer in \[1, 4096\]"),
        (["--workers", "two"], r"workers='two' must be an integer"),
    ],
)
def test_executor_options_have_bounds(capsys, argv, message):
    with pytest.raises(SystemExit) as stop:
        cli.main(["experiment", "compare", "--quick", *argv])
    assert stop.value.code == 2
    assert re_search(message, capsys.readouterr().err)


# -- the command line: output paths --------------------------------------------------------------


@pytest.fixture
def quick_show(monkeypatch):
    """``replan show`` on a small terrain, the figure a stub that writes a few bytes."""
    import replan.plot
    from replan import terrain as terrains

    small = Terrain("small", _floor(), (2.0, 7.0, -2.5, 2.5))
    monkeypatch.setattr(terrains, "load", lambda name, seed=0: small)
    monkeypatch.setattr(replan.plot, "save_terrain_figure", lambda t, out: out.write_bytes(b"x"))


def test_show_out_folder_with_a_slash_writes_inside_it(quick_show, tmp_path, capsys):
    folder = tmp_path / "figures"
    assert cli.main(["show", "tank", "--out", f"{folder}/"]) == 0
    assert (folder / "small.png").is_file()
    existing = tmp_path / "there"
    existing.mkdir()
    assert cli.main(["show", "tank", "--out", str(existing)]) == 0
    assert (existing / "small.png").is_file()
    assert cli.main(["show", "tank", "--out", str(tmp_path / "a.png")]) == 0
    assert (tmp_path / "a.png").is_file()


def test_unwritable_output_is_a_one_line_error_naming_the_path(
    quick_show, tmp_path, capsys, monkeypatch
):
    blocker = tmp_path / "file"
    blocker.write_text("")
    code, err = _error(capsys, ["show", "tank", "--out", str(blocker / "sub" / "x.png")])
    assert code == 1 and str(blocker) in err and err.startswith("replan: error: cannot use")

    # a read-only folder (tests may run as root, who may write anywhere: the refusal is faked)
    import replan.plot

    def refuse(t, out):
        raise PermissionError(errno.EACCES, "Permission denied", str(out))

    monkeypatch.setattr(replan.plot, "save_terrain_figure", refuse)
    code, err = _error(capsys, ["show", "tank", "--out", str(tmp_path / "ro" / "x.png")])
    assert code == 1
    assert err == f"replan: error: cannot use {tmp_path / 'ro' / 'x.png'}: Permission denied"


# -- the planners' stages ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: PaperCandidates(enforce_limits="false"), r"PaperCandidates: enforce_limits="),
        (lambda: PaperCandidates(view_distance_m=float("nan")), r"view_distance_m=nan must be"),
        (lambda: RichCandidates(view_distances_m=()), r"view_distances_m=\(\) must be 1 to 16"),
        (lambda: RichCandidates(n_free_headings=True), r"n_free_headings=True must be"),
        (lambda: Screening(min_cover=2.5), r"Screening: min_cover=2.5 must be an integer"),
        (lambda: SetCover("lp"), r"SetCover: method='lp' must be one of 'ilp', 'greedy'"),
        (lambda: HeadingTour(ordering_solution_limit=0), r"ordering_solution_limit=0 must be"),
        (lambda: CostBenefit(min_cover=-1), r"CostBenefit: min_cover=-1 must be an integer"),
        (lambda: StraightTransit(leg_check_step_m=1e-9), r"leg_check_step_m=1e-09 must be"),
        (lambda: Grouping(group_link_m=-1), r"Grouping: group_link_m=-1 must be"),
    ],
)
def test_stage_parameters_are_checked_by_their_declarations(make, message):
    with pytest.raises(ParameterError, match=message):
        make()


def test_every_planner_parameter_is_declared():
    for name in planners.available():
        target = planners.planner_class(name)
        assert isinstance(target, Pipeline)
        known = cli._param_constraints(target)
        assert set(known) == {"candidates", *target.param_fields()}, name
        for param, value in target.param_values().items():
            assert known[param].check(value) == value, (name, param)


def test_view_distance_beyond_the_criteria_reach_names_it():
    problem = _problem()
    faces = np.arange(problem.mesh.n_faces)
    stage = PaperCandidates(view_distance_m=5.0)  # d_max_m is 4
    with pytest.raises(ParameterError, match=r"view_distance_m=5.0 must be below .*d_max_m=4"):
        stage.candidates(problem, faces, Budget(60.0), Recorder())
    rich = RichCandidates(view_distances_m=(2.0, 4.0))
    with pytest.raises(ParameterError, match=r"view_distances_m=\(2.0, 4.0\) must be below"):
        rich.candidates(problem, faces, Budget(60.0), Recorder())


def test_mission_rejects_a_view_distance_beyond_reach_before_its_survey(capsys, monkeypatch):
    import replan.mission

    def no_survey(*args, **kwargs):
        raise AssertionError("the survey ran")

    monkeypatch.setattr(replan.mission, "observe_initial", no_survey)
    code, err = _error(capsys, ["mission", "--param", "view_distance_m=5"])
    assert code == 2
    assert "view_distance_m=5.0 must be below the criteria's d_max_m=4" in err


# -- way points, problems and plans ------------------------------------------------------------


@pytest.mark.parametrize("faces", [[1.7, 2.2], [-5, 1], [[1, 2], [3, 4]], ["a"], [True]])
def test_waypoint_faces_are_whole_non_negative_indices(faces):
    with pytest.raises(ParameterError, match=r"Waypoint: faces=.* must be a 1-D array of whole"):
        Waypoint(4.0, 0.0, -3.5, 0.0, "down", faces=faces)
    assert Waypoint(4, 0, -3.5, 0, "down", faces=[3.0, 1]).faces.tolist() == [3, 1]


def test_waypoint_camera_and_coordinates():
    with pytest.raises(ParameterError, match=r"camera='' must be a non-empty string"):
        Waypoint(4.0, 0.0, -3.5, 0.0, "")
    with pytest.raises(ParameterError, match=r"Waypoint: z=inf must be a finite number"):
        Waypoint(4.0, 0.0, np.inf, 0.0, "down")


def test_plan_is_checked_against_the_vehicle_and_mesh():
    problem = _problem()
    down = TRI_TON.cameras[0].name

    def plan(camera: str, faces) -> Plan:
        return Plan("p", {}, START, (Waypoint(4.5, 0.0, -3.5, 0.0, camera, faces=faces),))

    problem.check_plan(plan(down, [0, 1]))
    with pytest.raises(ValueError, match=r"way point 0 is for camera 'nope', which vehicle"):
        problem.check_plan(plan("nope", [0]))
    big = 10**12
    with pytest.raises(ValueError, match=rf"meant for face {big}, but the mesh has 800 faces"):
        problem.check_plan(plan(down, [0, big]))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"start": np.zeros((2, 4))}, r"PlanningProblem: start=array of shape \(2, 4\)"),
        ({"start": [1.0, 2.0, 3.0]}, r"start=\[1.0, 2.0, 3.0\] must be one pose"),
        ({"time_limit_s": 0}, r"time_limit_s=0 must be a number in \(0, 86400\]"),
        ({"clearance_m": -1}, r"clearance_m=-1 must be a number in \[0, 10\]"),
        ({"turn_weight_m_per_rad": np.nan}, r"turn_weight_m_per_rad=nan must be None or"),
        ({"criteria": "default"}, r"criteria='default' must be a Criteria"),
    ],
)
def test_planning_problem_inputs(kwargs, message):
    mesh = _floor()
    args = {
        "mesh": mesh,
        "report": evaluate(mesh, [], TRI_TON),
        "vehicle": TRI_TON,
        "start": START,
        "criteria": Criteria(),
    } | kwargs
    with pytest.raises(ParameterError, match=message):
        PlanningProblem(**args)


# -- the mission's options ---------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"rounds": 2.5}, r"MissionConfig: rounds=2.5 must be an integer in \[1, 100\]"),
        ({"rounds": 0}, r"rounds=0 must be an integer in \[1, 100\]"),
        ({"rounds": True}, r"rounds=True must be an integer"),
        ({"plan_on_truth": "no"}, r"plan_on_truth='no' must be a bool"),
        ({"waypoint_handling": "skip"}, r"waypoint_handling='skip' must be one of 'check'"),
        ({"planner_time_limit_s": -1.0}, r"planner_time_limit_s=-1.0 must be a number"),
        ({"clearance_m": float("inf")}, r"clearance_m=inf must be None or a number in \[0, 10\]"),
    ],
)
def test_mission_options(kwargs, message):
    with pytest.raises(ParameterError, match=message):
        MissionConfig(**kwargs)


def test_whole_float_rounds_become_an_int():
    assert type(MissionConfig(rounds=2.0).rounds) is int  # np.random.SeedSequence needs one


# -- mesh files --------------------------------------------------------------------------------


def _tank_like(offset_m: float = 0.0) -> trimesh.Trimesh:
    rng = np.random.default_rng(0)
    z = -5.5 + 0.05 * rng.standard_normal((41, 61))
    mesh = heightmap_mesh(z, 0.05, origin=(offset_m + 1.0, offset_m - 1.0))
    return mesh.to_trimesh()


def test_utm_sized_binary_stl_is_rejected_naming_the_precision(tmp_path):
    path = tmp_path / "utm.stl"
    _tank_like(1e7).export(path)  # binary STL: float32 coordinates
    with pytest.raises(ValueError, match=r"utm.stl: coordinates reach 1e\+07 m but are stored in "):
        from_file(path)
    with pytest.raises(ValueError, match=r"single precision \(float32\), which resolves only 1 m"):
        from_file(path)


def test_utm_sized_double_precision_mesh_is_recentred_keeping_the_offset(tmp_path):
    tm = _tank_like(1e7)
    path = tmp_path / "utm.obj"
    tm.export(path)  # OBJ: text, double precision
    t = from_file(path)
    assert t.mesh.n_faces == len(tm.faces)  # nothing lost
    assert np.abs(t.mesh.vertices[:, :2]).max() < 10
    assert t.origin_m[0] == pytest.approx(1e7 + 2.5) and t.origin_m[2] == 0.0
    assert "re-centred" in t.description and "origin_m" in t.description
    np.testing.assert_allclose(t.to_source_frame(t.mesh.vertices), tm.vertices, atol=1e-6)


def test_obj_face_index_out_of_range_names_the_file(tmp_path):
    path = tmp_path / "bad.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 9\n")
    with pytest.raises(ValueError, match=r"bad.obj: .*a face refers to a vertex that does not"):
        from_file(path)


def test_cut_off_binary_stl_names_the_file_and_sizes(tmp_path):
    whole = tmp_path / "whole.stl"
    _tank_like().export(whole)
    data = whole.read_bytes()
    n = struct.unpack("<I", data[80:84])[0]
    cut = tmp_path / "cut.stl"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(
        ValueError, match=rf"cut.stl: truncated or malformed binary STL: .*says {n}"
    ):
        from_file(cut)


@pytest.mark.parametrize(
    ("name", "content", "message"),
    [
        ("empty.stl", b"", r"empty.stl: the file is empty"),
        ("short.stl", b"abc", r"short.stl: not an STL file"),
        ("junk.ply", b"hello world", r"junk.ply: not a readable PLY mesh"),
        ("mesh.xyz", b"1 2 3", r"mesh.xyz: unsupported mesh file type '.xyz'"),
        ("points.obj", b"v 0 0 0\nv 1 0 0\n", r"points.obj: holds no triangle mesh"),
    ],
)
def test_malformed_mesh_files_name_the_file(tmp_path, name, content, message):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(ValueError, match=message):
        from_file(path)


def test_missing_mesh_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="no terrain file"):
        from_file(tmp_path / "absent.obj")
    with pytest.raises(FileNotFoundError, match="no mesh file"):
        v.read_mesh_file(tmp_path / "absent.obj")


# -- an overhang: the reconstruction stays the true mesh's size ---------------------------------


def _mushroom() -> Terrain:
    """A flat floor 8 m x 5 m with a mushroom-shaped rock: a stem 1 m tall under a cap 2 m in
    radius (a roof over a ring-shaped cave)."""
    floor = heightmap_mesh(np.full((51, 81), -5.5), 0.1, origin=(2.0, -2.5))
    stem = trimesh.creation.cylinder(radius=0.3, height=1.0, sections=24)
    stem.apply_translation([6.0, 0.0, -5.0])
    cap = trimesh.creation.cylinder(radius=2.0, height=0.15, sections=64)
    cap.apply_translation([6.0, 0.0, -4.425])
    tm = trimesh.util.concatenate([floor.to_trimesh(), stem, cap])
    return Terrain("mushroom", Mesh(tm.vertices, tm.faces), (2.0, 10.0, -2.5, 2.5))


@pytest.fixture(scope="module")
def mushroom_cloud():
    t = _mushroom()
    log = simulate_survey(t, TRI_TON, lawnmower(t, TRI_TON), seed=0)
    assert not log.collided
    return t, log.points


def test_top_layer_keeps_a_roof_a_wall_and_noise():
    from replan.reconstruct import top_layer

    rng = np.random.default_rng(0)
    xy = rng.uniform(0.0, 0.2, (60, 2))
    floor = np.column_stack([xy[:30], np.full(30, -5.5)])
    roof = np.column_stack([xy[30:], np.full(30, -4.5)])
    keep = top_layer(np.vstack([floor, roof]), 0.2, 0.3)
    assert not keep[:30].any() and keep[30:].all()  # under the roof: dropped
    wall = np.column_stack([xy[:30], np.linspace(-5.5, -4.5, 30)])
    assert top_layer(wall, 0.2, 0.3).all()  # no gap up a wall
    stray = np.vstack([floor, roof[:2]])  # two points above the floor: noise, not a roof
    assert top_layer(stray, 0.2, 0.3).all()


def test_overhang_reconstructs_to_the_true_meshs_size(mushroom_cloud):
    truth, points = mushroom_cloud
    on = ReconstructParams(triangulate=TriangulateParams(roof_cell_m=0.2))
    rec = reconstruct_mesh_timed(points, on)
    assert rec.mesh.n_faces < truth.mesh.n_faces  # 6.3 k of 8.4 k
    assert rec.counts["faces"] < 2.5 * rec.counts["faces_decimated"]
    # without the overhang test the roof and the floor beneath it mix into zig-zag faces
    off = ReconstructParams(triangulate=TriangulateParams(roof_cell_m=None), max_split_growth=None)
    mixed = reconstruct_mesh_timed(points, off)
    assert mixed.mesh.n_faces > 2 * rec.mesh.n_faces


def test_overhang_the_test_misses_is_rejected_with_the_reason(mushroom_cloud):
    _, points = mushroom_cloud
    off = ReconstructParams(triangulate=TriangulateParams(roof_cell_m=None), max_split_growth=3)
    with pytest.raises(ValueError, match=r"max_split_growth=3\): the cloud holds surfaces at"):
        reconstruct_mesh_timed(points, off)


def test_paper_view_points_stop_at_the_planning_budget():
    # a fine mesh, all uncovered: one view point per face would take minutes
    mesh = heightmap_mesh(np.full((101, 161), -5.5), 0.05, origin=(2.0, -2.5))
    problem = _problem(mesh, time_limit_s=1.0)
    clock = time.perf_counter()
    plan = planners.make("paper").plan(problem)
    assert time.perf_counter() - clock < 30
    assert plan.status in ("time_limit", "empty")
    assert any("stopped at the planning budget" in note for note in plan.notes)
    assert plan.stats["viewpoints"]["status"] == "time_limit"


# -- the layer itself --------------------------------------------------------------------------


def test_validation_parses_and_checks_one_way():
    assert v.parse("x", " Off ", v.Boolean()) is False
    assert v.parse("x", "none", v.Integer(1, none=True)) is None
    assert v.parse("x", "(1, 2.5)", v.RealTuple(v.Real(0, 3))) == (1.0, 2.5)
    assert v.check("x", np.int64(3), v.Integer(0, 5)) == 3
    with pytest.raises(ParameterError, match=r"^owner: x='yes please' must be a bool"):
        v.parse("x", "yes please", v.Boolean(), "owner")
    with pytest.raises(ParameterError, match=r"x=1 must be a bool"):
        v.check("x", 1, v.Boolean())
    with pytest.raises(ParameterError, match=r"x=True must be a finite number"):
        v.check("x", True, v.Real())

    @dataclasses.dataclass(frozen=True)
    class Undeclared:
        a: int = 1

        def __post_init__(self):
            v.validate(self, {})

    with pytest.raises(TypeError, match="no constraint declared for a"):
        Undeclared()


def test_parameter_errors_survive_a_worker_process():
    import pickle

    with pytest.raises(ParameterError) as info:
        Screening(min_cover=-1)
    back = pickle.loads(pickle.dumps(info.value))
    assert str(back) == str(info.value) and back.name == "min_cover"


def test_one_reader_of_words_as_bools():
    """The parameter parser, the pose log's ok column and --reconstruct read words alike."""
    from experiments.cli_plan import reconstruct_params
    from replan.validation import Boolean, bool_word, parse

    for word, value in [("Yes", True), (" on ", True), ("0", False), ("OFF", False)]:
        assert bool_word(word) is value
        assert parse("flag", word, Boolean()) is value
    assert bool_word("maybe") is None
    assert reconstruct_params(["decimate.preserve_border=off"]).decimate.preserve_border is False
    assert reconstruct_params(["noise.method=support"]).noise.method == "support"
