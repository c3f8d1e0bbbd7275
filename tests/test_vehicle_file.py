"""Vehicles in TOML files: the shipped Tri-TON file equals ``TRI_TON``, every vehicle and profile
round-trips through :func:`dump_vehicle`, each kind of bad file is an error naming the file,
the table and the key, ``replan vehicle show`` and ``--vehicle``, and experiment runs that keep
their ids for Tri-TON."""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import re
import tomllib
from collections import OrderedDict
from pathlib import Path

import pandas as pd
import pytest

from experiments import cli_vehicle, runner, worker
from experiments.config import (
    ExperimentConfig,
    PlannerSpec,
    RunSpec,
    canonical_json,
    mission_identity,
)
from replan.errors import IDEAL, SEA, TANK
from replan.imaging import COASTAL
from replan.mission import MissionConfig
from replan.vehicle import TRI_TON, Camera, Hull, Vehicle
from replan.vehicle_file import (
    SHIPPED_VEHICLES,
    TRI_TON_FILE,
    VehicleFile,
    dump_vehicle,
    load_vehicle,
)

SHIPPED_TEXT = TRI_TON_FILE.read_text()

#: A vehicle unlike Tri-TON in every value, with one camera, no laser and an offset hull.
OTHER = Vehicle(
    name="Other",
    cameras=(Camera("down", 80.0, 60.0, -90.0, pixels_h=2048, pixels_v=1536),),
    lasers=(),
    speed_mps=0.5,
    yaw_rate_dps=12.0,
    terrain_sample_s=0.5,
    image_sample_s=2.0,
    altitude_min_m=0.5,
    altitude_max_m=8.0,
    hull=Hull(2.0, 1.0, 0.5, centre_offset_m=(-0.3, 0.0, 0.1)),
)


def write(tmp_path: Path, text: str, name: str = "tri_ton.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def edited(old: str, new: str, count: int = 1) -> str:
    """The shipped file with ``old`` (found ``count`` times) replaced by ``new`` once."""
    assert SHIPPED_TEXT.count(old) == count, old
    return SHIPPED_TEXT.replace(old, new, 1)


# ----------------------------------------------------------------------------- the shipped file


def test_the_shipped_file_is_tri_ton_and_names_no_profile():
    loaded = load_vehicle(TRI_TON_FILE)
    assert loaded == VehicleFile(TRI_TON, None, TRI_TON_FILE)
    assert SHIPPED_VEHICLES["tri-ton"] == TRI_TON_FILE


def test_the_shipped_file_cites_the_paper_for_its_values():
    for source in ("Table I", "Table II", "Fig. 5", "section VI-B", "assumption"):
        assert source in SHIPPED_TEXT, source


# ----------------------------------------------------------------------------- round trip


@pytest.mark.parametrize("vehicle", [TRI_TON, OTHER], ids=["tri_ton", "other"])
@pytest.mark.parametrize(
    "profile",
    [
        None,
        SEA,
        TANK,
        IDEAL,
        SEA.replace(current_mps=0.2, heading_bias_deg=2.0),
        SEA.replace(name="sea, no strobe physics", imaging=None),
        SEA.replace(imaging=COASTAL),
        SEA.replace(imaging=dataclasses.replace(SEA.imaging, f_number=4.0), description="f/4"),
        IDEAL.replace(imaging=dataclasses.replace(COASTAL, exposure_s=0.01)),
        IDEAL.replace(current_mps=1),  # an int given in Python: the name keeps its "1"
        IDEAL.replace(name="a world of its own", range_sigma_m=0.02),
    ],
    ids=lambda p: "none" if p is None else p.name[:30],
)
def test_a_vehicle_and_its_profile_round_trip(tmp_path, vehicle, profile):
    path = write(tmp_path, dump_vehicle(vehicle, profile), "v.toml")
    loaded = load_vehicle(path)
    assert loaded.vehicle == vehicle
    assert loaded.profile == profile
    assert dump_vehicle(loaded.vehicle, loaded.profile) == dump_vehicle(vehicle, profile)


def test_a_dumped_profile_is_written_as_its_named_profile_and_the_changes():
    text = dump_vehicle(TRI_TON, SEA.replace(current_mps=0.2))
    assert tomllib.loads(text)["errors"] == {"profile": "sea", "current_mps": 0.2}
    text = dump_vehicle(TRI_TON, SEA.replace(name="dark", imaging=None))
    assert tomllib.loads(text)["errors"] == {"profile": "sea", "name": "dark", "imaging": "none"}


def test_a_file_profile_is_named_after_its_changes(tmp_path):
    text = SHIPPED_TEXT + (
        '\n[errors]\nprofile = "sea"\ncurrent_mps = 0.2\n\n[errors.imaging]\nf_number = 4\n'
    )
    profile = load_vehicle(write(tmp_path, text)).profile
    assert profile.name == "sea+current_mps=0.2+imaging.f_number=4.0"
    assert profile.current_mps == 0.2 and profile.imaging.f_number == 4.0
    assert profile.imaging.attenuation_per_m == SEA.imaging.attenuation_per_m
    assert profile.reach_radius_m == SEA.reach_radius_m  # the rest is the sea's
    text = SHIPPED_TEXT + '\n[errors]\nprofile = "ideal"\nimaging = "coastal"\n'
    profile = load_vehicle(write(tmp_path, text)).profile
    assert profile == IDEAL.replace(name="ideal+imaging=coastal", imaging=COASTAL)


def test_an_integer_speed_loads_as_a_float(tmp_path):
    vehicle = load_vehicle(write(tmp_path, edited("speed_mps = 0.1", "speed_mps = 1"))).vehicle
    assert vehicle.speed_mps == 1.0 and isinstance(vehicle.speed_mps, float)


def test_the_hull_offset_may_be_left_out(tmp_path):
    text = edited("centre_offset_m = [0.0, 0.0, 0.0]\n", "")
    assert load_vehicle(write(tmp_path, text)).vehicle == TRI_TON


# ----------------------------------------------------------------------------- bad files


def _raises(tmp_path, text: str, error: type, message: str):
    path = write(tmp_path, text)
    with pytest.raises(error, match=re.escape(f"{path}: {message}")):
        load_vehicle(path)


def test_a_toml_syntax_error_names_the_file_and_the_line_and_column(tmp_path):
    text = edited("speed_mps = 0.1", "speed_mps 0.1")
    _raises(tmp_path, text, ValueError, "not valid TOML: Expected '=' after a key")
    path = write(tmp_path, text)
    line = text.splitlines().index("speed_mps 0.1") + 1
    with pytest.raises(ValueError, match=rf"\(at line {line}, column 11\)"):
        load_vehicle(path)


def test_a_file_that_is_not_utf8_is_an_error_naming_it(tmp_path):
    path = tmp_path / "latin.toml"
    path.write_bytes('name = "Tri-TÖN"\n'.encode("latin-1"))
    with pytest.raises(ValueError, match=re.escape(f"{path}: not UTF-8 text")):
        load_vehicle(path)


def test_an_unknown_key_names_the_file_the_table_and_the_key_and_lists_the_known_ones(tmp_path):
    second = SHIPPED_TEXT.index('name = "downward"\nfov_h_deg')
    text = SHIPPED_TEXT[:second] + SHIPPED_TEXT[second:].replace("fov_h_deg", "fov_deg", 1)
    _raises(
        tmp_path,
        text,
        KeyError,
        "[[cameras]] #2: unknown key 'fov_deg'; known: name, fov_h_deg, fov_v_deg, "
        "depression_deg, pixels_h, pixels_v",
    )


@pytest.mark.parametrize(
    "old, new, message",
    [
        ("speed_mps = 0.1", "sped_mps = 0.1", "top level: unknown key 'sped_mps'; known: name, "),
        ("height_m = 0.75", "height_m = 0.75\nmass_kg = 229.4", "[hull]: unknown key 'mass_kg'"),
        ("fan_deg = 67.0\n\n#", "fan_deg = 67.0\nwavelength_nm = 532\n\n#", "[[lasers]] #1: "),
    ],
)
def test_an_unknown_key_anywhere_is_named(tmp_path, old, new, message):
    _raises(tmp_path, edited(old, new), KeyError, message)


@pytest.mark.parametrize(
    "old, message, count",
    [
        ("speed_mps = 0.1\n", "top level: missing key 'speed_mps' (required)", 1),
        ("altitude_max_m = 3.5\n", "top level: missing key 'altitude_max_m' (required)", 1),
        ("fov_v_deg = 50.4\n", "[[cameras]] #1: missing key 'fov_v_deg' (required)", 1),
        ("pixels_h = 1392\n", "[[cameras]] #1: missing key 'pixels_h' (required)", 2),
        ("width_m = 0.6\n", "[hull]: missing key 'width_m' (required)", 1),
        ("fan_deg = 67.0\n", "[[lasers]] #1: missing key 'fan_deg' (required)", 2),
    ],
)
def test_a_missing_required_key_is_named(tmp_path, old, message, count):
    _raises(tmp_path, edited(old, "", count), KeyError, message)


def test_a_missing_table_is_named(tmp_path):
    start, end = SHIPPED_TEXT.index("[hull]"), SHIPPED_TEXT.index("# Fig. 5: Lumenera")
    text = SHIPPED_TEXT[:start] + SHIPPED_TEXT[end:]
    _raises(tmp_path, text, KeyError, "top level: missing key 'hull' (required)")


@pytest.mark.parametrize(
    "old, new, message",
    [
        (
            "speed_mps = 0.1",
            'speed_mps = "0.1"',
            "top level: speed_mps must be a number; got a string '0.1'",
        ),
        (
            "fov_h_deg = 64.4",
            "fov_h_deg = true",
            "[[cameras]] #1: fov_h_deg must be a number; got a boolean true",
        ),
        (
            "pixels_h = 1392",
            "pixels_h = 1392.0",
            "[[cameras]] #1: pixels_h must be an integer; got a float 1392.0",
        ),
        ('name = "Tri-TON"', "name = 7", "top level: name must be a string; got an integer 7"),
        (
            "centre_offset_m = [0.0, 0.0, 0.0]",
            "centre_offset_m = [0.0, 0.0]",
            "[hull]: centre_offset_m must be an array of 3 numbers; got an array of 2",
        ),
        (
            "[hull]\nlength_m = 1.4\nwidth_m = 0.6\nheight_m = 0.75\n"
            "centre_offset_m = [0.0, 0.0, 0.0]\n",
            "hull = 3\n",
            "top level: hull must be a table [hull]; got an integer 3",
        ),
    ],
)
def test_a_value_of_the_wrong_type_names_the_key_and_the_type_expected(tmp_path, old, new, message):
    count = SHIPPED_TEXT.count(old)
    _raises(tmp_path, edited(old, new, count), ValueError, message)


def test_cameras_must_be_an_array_of_tables(tmp_path):
    text = 'cameras = "forward"\n' + SHIPPED_TEXT.split("[[cameras]]")[0]
    text += SHIPPED_TEXT[SHIPPED_TEXT.index("# Fig. 5: Greenlyte") :]
    _raises(
        tmp_path,
        text,
        ValueError,
        "top level: cameras must be an array of tables [[cameras]]; got a string 'forward'",
    )


@pytest.mark.parametrize(
    "old, new, message",
    [
        (
            "fov_h_deg = 64.4",
            "fov_h_deg = 190",
            "[[cameras]] #1: camera 'forward': fov_h_deg=190.0 must be in (0, 180) degrees",
        ),
        (
            "depression_deg = -63.7",
            "depression_deg = 10",
            "[[lasers]] #2: laser 'downward': depression_deg=10.0 must be in [-90, 0]",
        ),
        ("length_m = 1.4", "length_m = -1", "[hull]: hull: length_m=-1.0 must be positive"),
        (
            "altitude_min_m = 1.0",
            "altitude_min_m = 4.0",
            "top level: vehicle 'Tri-TON': altitude window altitude_min_m=4.0, altitude_max_m=3.5",
        ),
        (
            'name = "downward"\nfov_h_deg',
            'name = "forward"\nfov_h_deg',
            "top level: vehicle 'Tri-TON': camera names must be distinct",
        ),
        ("speed_mps = 0.1", "speed_mps = nan", "top level: vehicle 'Tri-TON': speed_mps=nan"),
    ],
)
def test_the_dataclasses_own_errors_are_prefixed_with_the_file_and_table(
    tmp_path, old, new, message
):
    _raises(tmp_path, edited(old, new), ValueError, message)


@pytest.mark.parametrize(
    "errors, error, message",
    [
        ('profile = "seaa"', KeyError, "[errors]: unknown error profile 'seaa'; known: ideal, "),
        ("current_mps = 0.1", KeyError, "[errors]: missing key 'profile' (required)"),
        ('profile = "sea"\ncurrent = 0.1', KeyError, "[errors]: unknown key 'current'; known: "),
        ("profile = 3", ValueError, "[errors]: profile must be a string; got an integer 3"),
        ('profile = "sea"\nname = ""', ValueError, "[errors]: name must be a non-empty string"),
        (
            'profile = "sea"\ncurrent_mps = "fast"',
            ValueError,
            "[errors]: current_mps must be a number; got a string 'fast'",
        ),
        (
            'profile = "sea"\noutlier_fraction = 1.5',
            ValueError,
            "[errors]: error profile 'sea+outlier_fraction=1.5': outlier_fraction=1.5 must be",
        ),
        (
            'profile = "sea"\nimaging = "murky"',
            KeyError,
            "[errors]: imaging: unknown preset 'murky'; known: clear_tank, deep_sea, coastal, "
            "turbid_harbour, none",
        ),
        (
            'profile = "ideal"\n[errors.imaging]\nf_number = 4.0',
            ValueError,
            "[errors.imaging]: profile 'ideal' has no imaging physics to change: name a preset",
        ),
        (
            'profile = "sea"\n[errors.imaging]\nfnumber = 4.0',
            KeyError,
            "[errors.imaging]: unknown key 'fnumber'; known: preset, guide_number_m, f_number",
        ),
        (
            'profile = "sea"\n[errors.imaging]\nf_number = -4.0',
            ValueError,
            "[errors.imaging]: imaging: f_number=-4.0 must be a positive finite number",
        ),
    ],
)
def test_a_bad_errors_table_is_named(tmp_path, errors, error, message):
    _raises(tmp_path, SHIPPED_TEXT + f"\n[errors]\n{errors}\n", error, message)


def test_a_missing_file_is_a_file_not_found_error_naming_the_path(tmp_path):
    path = tmp_path / "nowhere.toml"
    with pytest.raises(FileNotFoundError, match=re.escape(str(path))) as caught:
        load_vehicle(path)
    assert "no such vehicle file (shipped vehicles: tri-ton)" in str(caught.value)
    with pytest.raises(FileNotFoundError, match="is not a file"):
        load_vehicle(tmp_path)


# ----------------------------------------------------------------------------- command line


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="replan")
    cli_vehicle.add_vehicle_commands(parser.add_subparsers(dest="command", required=True))
    return parser


def _show(argv: list[str], capsys) -> str:
    args = _parser().parse_args(["vehicle", "show", *argv])
    assert args.func(args) == 0
    return capsys.readouterr().out


@pytest.mark.parametrize("argv", [[], ["tri-ton"], [str(TRI_TON_FILE)]])
def test_vehicle_show_prints_tri_ton_as_a_vehicle_file_with_derived_figures(tmp_path, capsys, argv):
    out = _show(argv, capsys)
    assert out.startswith(f"# Tri-TON, read from {TRI_TON_FILE}\n")
    # what it prints is a vehicle file (the figures are comments): it reads back to Tri-TON
    assert load_vehicle(write(tmp_path, out, "shown.toml")).vehicle == TRI_TON
    assert "# hull reach 0.849 m, pivot-turn radius 0.762 m" in out  # |(0.7, 0.3, 0.375)|, ...
    assert "W = speed / yaw rate = 1.146 m/rad" in out  # 0.1 / (5 pi / 180)
    # the downward camera sees 2 h tan(33 deg) across; the forward one's bottom row (elevation
    # -13.2 - 25.2 deg) meets the floor h / tan(38.4 deg) ahead, its top row looks up
    assert "#   at 1 m: bottom row -0.49 m ahead, 1.30 m wide; top row +0.49 m ahead" in out
    assert "#   at 3.5 m: bottom row -1.70 m ahead, 4.55 m wide" in out
    assert "#   at 1 m: bottom row +1.26 m ahead, 1.83 m wide; top row beyond the horizon" in out


def test_vehicle_show_prints_the_profile_of_a_file(tmp_path, capsys):
    path = write(tmp_path, dump_vehicle(OTHER, SEA.replace(current_mps=0.2)), "other.toml")
    out = _show([str(path)], capsys)
    assert out.startswith(f"# Other, read from {path}\n")
    assert '[errors]\nprofile = "sea"\ncurrent_mps = 0.2\n' in out
    assert "# error profile 'sea+current_mps=0.2': deep-sea site" in out
    shown = load_vehicle(write(tmp_path, out, "shown.toml"))
    assert (shown.vehicle, shown.profile) == (OTHER, SEA.replace(current_mps=0.2))


def test_vehicle_show_of_a_missing_file_names_it(tmp_path):
    args = _parser().parse_args(["vehicle", "show", str(tmp_path / "nope.toml")])
    with pytest.raises(FileNotFoundError, match="nope.toml"):
        args.func(args)


def test_vehicle_needs_a_subcommand(capsys):
    with pytest.raises(SystemExit):
        _parser().parse_args(["vehicle"])
    assert "show" in capsys.readouterr().err


def test_the_vehicle_option_defaults_to_the_shipped_tri_ton(tmp_path):
    parser = argparse.ArgumentParser()
    cli_vehicle.add_vehicle_option(parser)
    assert cli_vehicle.vehicle_from_args(parser.parse_args([])) == load_vehicle(TRI_TON_FILE)
    assert cli_vehicle.vehicle_from_args(parser.parse_args(["--vehicle", "tri-ton"])).vehicle == (
        TRI_TON
    )
    path = write(tmp_path, dump_vehicle(OTHER, TANK), "other.toml")
    loaded = cli_vehicle.vehicle_from_args(parser.parse_args(["--vehicle", str(path)]))
    assert loaded == VehicleFile(OTHER, TANK, path)


def test_an_explicit_profile_wins_then_the_vehicle_files_then_the_default():
    with_profile = VehicleFile(OTHER, TANK, Path("other.toml"))
    without = VehicleFile(OTHER, None, Path("other.toml"))
    assert cli_vehicle.resolve_profile("ideal", with_profile, "sea") == "ideal"
    assert cli_vehicle.resolve_profile(None, with_profile, "sea") == TANK
    assert cli_vehicle.resolve_profile(None, without, "sea") == "sea"


# ----------------------------------------------------------------------------- experiments


def _old_run_id(spec: RunSpec) -> str:
    """The run id as it was computed before runs named a vehicle (the committed results')."""
    old = {
        "terrain": spec.terrain,
        "planner": spec.planner,
        "label": spec.label,
        "params": dict(spec.params),
        "mission": mission_identity(spec.mission),
        "seed": spec.seed,
    }
    return hashlib.sha256(canonical_json(old).encode()).hexdigest()[:16]


def _config(vehicle: Vehicle | None = None) -> ExperimentConfig:
    return ExperimentConfig(
        name="tiny",
        terrains=("tank", "rough"),
        planners=(PlannerSpec("paper", grid={"min_cover": [6, 15]}),),
        seeds=(0, 1),
        mission=MissionConfig.paper(profile="sea", survey_pattern="credited"),
        vehicle=vehicle,
    )


def test_tri_ton_runs_keep_the_ids_they_had_before_runs_named_a_vehicle():
    shipped = load_vehicle(TRI_TON_FILE).vehicle
    for vehicle in (None, TRI_TON, shipped):
        runs = _config(vehicle).runs()
        assert [s.run_id for s in runs] == [_old_run_id(s) for s in runs]
        assert [s.survey_key for s in runs] == [s.survey_key for s in _config().runs()]


def test_another_vehicle_changes_every_run_id_and_survey_key():
    tri_ton, other = _config().runs(), _config(OTHER).runs()
    assert all(s.vehicle == OTHER and s.flown_vehicle == OTHER for s in other)
    assert not {s.run_id for s in tri_ton} & {s.run_id for s in other}
    assert not {s.survey_key for s in tri_ton} & {s.survey_key for s in other}
    slower = _config(dataclasses.replace(OTHER, speed_mps=0.4)).runs()
    assert not {s.run_id for s in slower} & {s.run_id for s in other}


def test_a_run_needs_a_vehicle_or_none():
    with pytest.raises(ValueError, match="experiment 'tiny': vehicle must be a Vehicle or None"):
        _config("tri-ton")  # type: ignore[arg-type]


def test_with_vehicle_keeps_tri_ton_experiments_and_gives_others_a_folder_of_their_own():
    base = _config()
    assert runner.with_vehicle(base, TRI_TON) is base
    assert runner.with_vehicle(base, load_vehicle(TRI_TON_FILE).vehicle) is base
    other = runner.with_vehicle(base, OTHER)
    assert other.vehicle == OTHER
    assert re.fullmatch(r"tiny-other-[0-9a-f]{8}", other.name)
    assert [s.run_id for s in other.runs()] == [s.run_id for s in _config(OTHER).runs()]


def test_the_worker_flies_the_runs_vehicle(monkeypatch):
    import replan.mission
    import replan.terrain

    flown = []

    def observe(terrain, vehicle, config, seed, on_stage=None):
        flown.append(vehicle)
        raise RuntimeError("stop here")

    monkeypatch.setattr(replan.terrain, "load", lambda name, seed: object())
    monkeypatch.setattr(replan.mission, "observe_initial", observe)
    # the worker's caches, emptied here and put back afterwards (they keep the fake terrain)
    monkeypatch.setattr(worker, "_TERRAINS", OrderedDict())
    monkeypatch.setattr(worker, "_SURVEYS", OrderedDict())
    context = {"experiment": "tiny", "git_revision": ""}
    for vehicle in (None, OTHER):
        spec = _config(vehicle).runs()[0]
        (row,) = worker.execute_run(spec, context)
        assert row["status"] == "failed" and row["error"] == "RuntimeError: stop here"
    assert flown == [TRI_TON, OTHER]


def _experiment(monkeypatch, tmp_path, argv):
    calls = {}

    def fake_run_from_args(cfg, args):
        calls["run"] = (cfg, args.profile)
        return pd.DataFrame({"status": ["ok"], "error": [""]}), 1.0

    def report(rows, folder, quick, wall_s):
        calls["folder"] = folder
        return []

    def config(args):
        return ExperimentConfig(
            name="tiny",
            terrains=("tank",),
            planners=("paper",),
            mission=MissionConfig(profile=args.profile),
        )

    monkeypatch.setattr(runner, "run_from_args", fake_run_from_args)
    code = runner.experiment_command(
        [*argv, "--serial", "--out", str(tmp_path)],
        name="tiny",
        description="",
        quick_help="",
        config=config,
        report=report,
        profile="sea",
    )
    assert code == 0
    return calls


def test_an_experiment_runs_with_a_vehicle_file_and_its_profile(monkeypatch, tmp_path):
    calls = _experiment(monkeypatch, tmp_path, [])
    cfg, profile = calls["run"]
    assert (cfg.name, cfg.vehicle, profile, calls["folder"]) == (
        "tiny",
        None,
        "sea",
        tmp_path / "tiny",
    )

    path = write(tmp_path, dump_vehicle(OTHER, TANK.replace(current_mps=0.05)), "other.toml")
    calls = _experiment(monkeypatch, tmp_path, ["--vehicle", str(path)])
    cfg, profile = calls["run"]
    assert cfg.vehicle == OTHER and profile == TANK.replace(current_mps=0.05)
    assert cfg.mission.profile == profile
    assert calls["folder"] == tmp_path / cfg.name and cfg.name.startswith("tiny-other-")

    calls = _experiment(monkeypatch, tmp_path, ["--vehicle", str(path), "--profile", "ideal"])
    assert calls["run"][1] == "ideal" and calls["run"][0].mission.profile == IDEAL


def test_an_errors_key_that_is_not_a_table_is_named(tmp_path):
    text = 'errors = "sea"\n' + SHIPPED_TEXT
    _raises(tmp_path, text, ValueError, "top level: errors must be a table [errors]; got a string")


def test_the_help_texts_name_every_shipped_vehicle():
    assert cli_vehicle.SHIPPED_NAMES == tuple(SHIPPED_VEHICLES)


def test_a_byte_order_mark_is_allowed(tmp_path):
    """Windows Notepad starts a UTF-8 file with one; tomllib alone calls it invalid TOML."""
    path = tmp_path / "bom.toml"
    path.write_bytes("\ufeff".encode() + SHIPPED_TEXT.encode())
    assert load_vehicle(path).vehicle == TRI_TON


@pytest.mark.parametrize(
    "old, new, message",
    [
        (
            "speed_mps = 0.1",
            "speed_mps = 1e-9",
            "top level: speed_mps = 1e-09 m/s is beyond any vehicle's: expected 0.01 to 10 m/s",
        ),
        (
            "yaw_rate_dps = 5.0",
            "yaw_rate_dps = 1e-300",
            "top level: yaw_rate_dps = 1e-300 deg/s is beyond any vehicle's: expected 0.1 to 360",
        ),
        (
            "image_sample_s = 10.0",
            "image_sample_s = 10000",
            "top level: image_sample_s = 10000 s is beyond any vehicle's: expected 0.01 to 3600 s",
        ),
        (
            "terrain_sample_s = 1.0",
            "terrain_sample_s = 1e-6",
            "top level: terrain_sample_s = 1e-06 s is beyond any vehicle's",
        ),
        ("length_m = 1.4", "length_m = 1e300", "[hull]: length_m = 1e+300 m is beyond any"),
    ],
)
def test_a_value_beyond_any_vehicle_s_is_named(tmp_path, old, new, message):
    """Before, these loaded: a mission then ran out of memory (1e-6 s cycles), raised numpy's
    'Maximum allowed size exceeded' (1e-300 deg/s) or printed an overflow warning (1e300 m)."""
    _raises(tmp_path, edited(old, new), ValueError, message)


def test_mission_with_a_vehicle_beyond_any_s_is_one_error_line(tmp_path, capsys):
    from experiments import cli

    path = write(tmp_path, edited("yaw_rate_dps = 5.0", "yaw_rate_dps = 1e-300"))
    assert cli.main(["mission", "--vehicle", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        f"replan: error: {path}: top level: yaw_rate_dps = 1e-300 deg/s is beyond "
        "any vehicle's: expected 0.1 to 360 deg/s (a value in other units?)"
    ]
