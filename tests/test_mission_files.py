"""The mission files a plan is written as (replan.autopilot): QGroundControl's WPL 110 and Plan
file, and COLA2's mission XML. Each is read back, by a reader no one here wrote where there is
one (pymavlink's for WPL, a JSON schema of QGroundControl's documented plan format, the standard
library's XML parser for COLA2), and by this package's own readers, to the positions and
headings of the plan's flight."""

from __future__ import annotations

import argparse
import json
import xml.etree.ElementTree as ET
from types import SimpleNamespace

import jsonschema
import numpy as np
import pytest

from experiments import cli_plan
from replan import autopilot, onsite
from replan.autopilot import (
    COLA2_HEAVE_MODES,
    MAV_CMD_CONDITION_YAW,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    LocalFrame,
    cola2_positions,
    cola2_steps,
    mission_items,
    nav_positions,
    read_cola2_mission,
    read_qgc_plan,
    read_qgc_wpl,
    write_cola2_mission,
    write_qgc_plan,
    write_qgc_wpl,
)
from replan.clearance import leg_sequence
from replan.planning import Plan, Waypoint
from replan.vehicle import TRI_TON

ORIGIN = (43.2, 5.3)
FRAME = LocalFrame(*ORIGIN)
POSITION_TOL_M = 0.01
HEADING_TOL_DEG = 1e-6


def _plan(start_z: float = -3.0) -> Plan:
    """Three way points, headings changing, the second reached over a three-vertex leg (the
    plan of tests/test_logs.py's WPL round trip)."""
    start = np.array([2.0, -1.0, start_z, 0.0])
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


def _heading_error_deg(a_rad: np.ndarray, b_rad: np.ndarray) -> np.ndarray:
    return np.abs(np.rad2deg(np.angle(np.exp(1j * (np.asarray(a_rad) - np.asarray(b_rad))))))


def _assert_matches_flight(local: np.ndarray, plan: Plan) -> None:
    """Every nav item is a commanded pose of the flight in order (a pivot's items share one),
    each pose is there, to 1 cm, and each item's heading is its pose's or, arriving at a pivot,
    the pose's before it."""
    seq, _ = leg_sequence(plan.start, plan.legs, plan.poses[:, 3])
    index = np.linalg.norm(local[:, None, :3] - seq[None, :, :3], axis=2).argmin(axis=1)
    assert list(np.unique(index)) == list(range(len(seq))) and (np.diff(index) >= 0).all()
    assert np.abs(local[:, :3] - seq[index, :3]).max() < POSITION_TOL_M
    own = _heading_error_deg(local[:, 3], seq[index, 3])
    before = _heading_error_deg(local[:, 3], seq[np.maximum(index - 1, 0), 3])
    assert (np.minimum(own, before) < HEADING_TOL_DEG).all()
    last = np.r_[index[1:] != index[:-1], True]  # the item a pose's pivot ends with
    assert own[last].max() < HEADING_TOL_DEG


# -- WPL 110 -------------------------------------------------------------------------------------
def test_wpl_round_trips_positions_and_headings(tmp_path):
    plan = _plan()
    items = read_qgc_wpl(write_qgc_wpl(tmp_path / "m.waypoints", plan, ORIGIN))
    _assert_matches_flight(nav_positions(items, FRAME), plan)


def test_pymavlink_reads_the_wpl_file_item_for_item(tmp_path):
    from pymavlink import mavwp  # the test extra's: a missing install fails here, not skips

    plan = _plan()
    path = write_qgc_wpl(tmp_path / "m.waypoints", plan, ORIGIN)
    loader = mavwp.MAVWPLoader()
    ours = mission_items(plan, FRAME)
    assert loader.load(str(path)) == len(ours) == loader.count()
    for k, item in enumerate(ours):
        wp = loader.wp(k)
        assert (wp.seq, wp.current, wp.frame, wp.command, wp.autocontinue) == (
            item.seq, item.current, item.frame, item.command, item.autocontinue,
        )  # fmt: skip
        assert np.allclose([wp.param1, wp.param2, wp.param3, wp.param4], item.params, atol=1e-6)
        assert abs(wp.x - item.x) < 1e-9 and abs(wp.y - item.y) < 1e-9  # degrees
        assert abs(wp.z - item.z) < 1e-4
    nav = [loader.wp(k) for k in range(loader.count()) if loader.wp(k).command == 16]
    x, y = FRAME.to_xy(np.array([w.x for w in nav[1:]]), np.array([w.y for w in nav[1:]]))
    local = np.column_stack(
        [x, y, [w.z for w in nav[1:]], FRAME.yaw_rad([w.param4 for w in nav[1:]])]
    )
    _assert_matches_flight(local, plan)


# -- QGroundControl's Plan file ------------------------------------------------------------------
#: QGroundControl's Plan file (docs.qgroundcontrol.com, Developer Guide, File Formats, Plan; the
#: keys MissionItem::save, SimpleMissionItem::save, MissionController::save and
#: PlanMasterController's loader write and require): a plan of SimpleItems only.
_NUMBER_OR_NULL = {"type": ["number", "null"]}
_ALTITUDE_KEYS = ["AltitudeMode", "Altitude", "AMSLAltAboveTerrain"]
QGC_PLAN_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "type": "object",
    "required": ["fileType", "version", "groundStation", "mission", "geoFence", "rallyPoints"],
    "additionalProperties": False,
    "properties": {
        "fileType": {"const": "Plan"},
        "version": {"const": 1},
        "groundStation": {"type": "string", "minLength": 1},
        "mission": {
            "type": "object",
            "required": ["version", "firmwareType", "items", "plannedHomePosition"],
            "additionalProperties": False,
            "properties": {
                "version": {"const": 2},
                "firmwareType": {"type": "integer"},
                "vehicleType": {"type": "integer"},
                "cruiseSpeed": {"type": "number", "exclusiveMinimum": 0},
                "hoverSpeed": {"type": "number", "exclusiveMinimum": 0},
                "globalPlanAltitudeMode": {"enum": [0, 1, 2, 3, 4, 5]},
                "plannedHomePosition": {
                    "type": "array",
                    "prefixItems": [
                        {"type": "number", "minimum": -90, "maximum": 90},
                        {"type": "number", "minimum": -180, "maximum": 180},
                        {"type": "number"},
                    ],
                    "minItems": 3,
                    "maxItems": 3,
                },
                "items": {
                    "type": "array",
                    "minItems": 1,
                    "items": {
                        "type": "object",
                        "required": ["type", "command", "frame", "params", "autoContinue"],
                        "additionalProperties": False,
                        "properties": {
                            "type": {"const": "SimpleItem"},
                            "command": {"type": "integer", "minimum": 0, "maximum": 65535},
                            "frame": {"type": "integer", "minimum": 0},
                            "autoContinue": {"type": "boolean"},
                            "doJumpId": {"type": "integer", "minimum": 1},
                            "params": {
                                "type": "array",
                                "items": _NUMBER_OR_NULL,
                                "minItems": 7,
                                "maxItems": 7,
                            },
                            "AltitudeMode": {"enum": [0, 1, 2, 3, 4, 5]},
                            "Altitude": _NUMBER_OR_NULL,
                            "AMSLAltAboveTerrain": _NUMBER_OR_NULL,
                        },
                        "dependentRequired": {key: _ALTITUDE_KEYS for key in _ALTITUDE_KEYS},
                    },
                },
            },
        },
        "geoFence": {
            "type": "object",
            "required": ["circles", "polygons", "version"],
            "properties": {
                "circles": {"type": "array"},
                "polygons": {"type": "array"},
                "version": {"const": 2},
            },
        },
        "rallyPoints": {
            "type": "object",
            "required": ["points", "version"],
            "properties": {"points": {"type": "array"}, "version": {"const": 2}},
        },
    },
}


def test_qgc_plan_carries_the_wpl_mission_and_round_trips(tmp_path):
    plan = _plan()
    path = write_qgc_plan(tmp_path / "m.plan", plan, ORIGIN, speed_mps=0.25)
    items = read_qgc_plan(path)
    assert items == mission_items(plan, FRAME)  # item for item, home as item 0
    _assert_matches_flight(nav_positions(items, FRAME), plan)


def test_qgc_plan_validates_against_the_schema_and_has_what_qgc_needs(tmp_path):
    jsonschema.Draft202012Validator.check_schema(QGC_PLAN_SCHEMA)
    path = write_qgc_plan(tmp_path / "m.plan", _plan(), ORIGIN, speed_mps=0.25)
    document = json.loads(path.read_text())
    jsonschema.validate(document, QGC_PLAN_SCHEMA, cls=jsonschema.Draft202012Validator)
    mission = document["mission"]
    assert (mission["firmwareType"], mission["vehicleType"]) == (3, 12)  # ArduPilot, submarine
    assert mission["plannedHomePosition"] == [*ORIGIN, 0.0]
    assert mission["cruiseSpeed"] == mission["hoverSpeed"] == 0.25
    assert mission["globalPlanAltitudeMode"] == 1
    items = mission["items"]
    assert [it["doJumpId"] for it in items] == list(range(1, len(items) + 1))
    for it in items:
        if it["command"] == MAV_CMD_NAV_WAYPOINT:
            assert it["frame"] == MAV_FRAME_GLOBAL_RELATIVE_ALT and it["AltitudeMode"] == 1
            assert it["Altitude"] == it["params"][6] < 0  # depth as negative altitude
            assert it["AMSLAltAboveTerrain"] is None
        else:
            assert it["command"] == MAV_CMD_CONDITION_YAW and not set(_ALTITUDE_KEYS) & set(it)
    # the schema is not vacuous: a QGroundControl loader's refusals are its refusals
    bad = json.loads(path.read_text())
    bad["mission"]["items"][0]["params"] = bad["mission"]["items"][0]["params"][:6]
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, QGC_PLAN_SCHEMA, cls=jsonschema.Draft202012Validator)


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (lambda d: d.update(fileType="Mission"), r"fileType is 'Mission'; expected 'Plan'"),
        (lambda d: d["mission"].update(version=1), r"mission: version is 1; expected 2"),
        (lambda d: d.pop("rallyPoints"), r"no 'rallyPoints' field"),
        (
            lambda d: d["mission"].update(plannedHomePosition=[43.2, 5.3]),
            r"plannedHomePosition has 2 values; expected \[lat, lon, alt\]",
        ),
        (
            lambda d: d["mission"]["items"][1].update(type="ComplexItem"),
            r"items\[1\]: type is 'ComplexItem'; only 'SimpleItem' is read",
        ),
        (
            lambda d: d["mission"]["items"][0]["params"].pop(),
            r"items\[0\]: params has 6 values; expected 7",
        ),
        (
            lambda d: d["mission"]["items"][0].update(Altitude=-5.0),
            r"items\[0\]: Altitude -5.0 differs from params\[6\] -3.0",
        ),
        (
            lambda d: d["mission"]["items"][0]["params"].__setitem__(4, None),
            r"items\[0\]: a way point's latitude, longitude and altitude must be set",
        ),
        (
            lambda d: d["mission"]["items"][0].update(autoContinue=1),
            r"items\[0\]: 'autoContinue' is 1; expected a bool",
        ),
    ],
)
def test_qgc_plan_reader_names_the_bad_field(tmp_path, change, match):
    path = write_qgc_plan(tmp_path / "m.plan", _plan(), ORIGIN)
    document = json.loads(path.read_text())
    change(document)
    path.write_text(json.dumps(document))
    with pytest.raises(ValueError, match=match):
        read_qgc_plan(path)


# -- COLA2 ---------------------------------------------------------------------------------------
#: The tags COLA2's reader (cola2_lib mission.cpp) requires of each maneuver.
COLA2_REQUIRED = {
    "goto": {
        "final_latitude", "final_longitude", "final_depth", "final_altitude", "heave_mode",
        "surge_velocity", "tolerance_xy", "no_altitude_goes_up",
    },
    "park": {
        "final_latitude", "final_longitude", "final_depth", "final_altitude", "final_yaw",
        "use_yaw", "heave_mode", "surge_velocity", "time", "no_altitude_goes_up",
    },
}  # fmt: skip


def test_cola2_mission_round_trips_positions_and_headings(tmp_path):
    plan = _plan()
    path = write_cola2_mission(tmp_path / "m.xml", plan, ORIGIN, yaw_rate_dps=5.0, hold_s=2.0)
    steps = read_cola2_mission(path)
    assert steps == cola2_steps(plan, FRAME)
    local = cola2_positions(steps, FRAME)
    seq, _ = leg_sequence(plan.start, plan.legs, plan.poses[:, 3])
    goto = np.array([s.maneuver == "goto" for s in steps])
    assert goto.sum() == len(seq)  # every commanded pose, in flying order
    assert np.abs(local[goto, :3] - seq[:, :3]).max() < POSITION_TOL_M
    assert np.isnan(local[goto, 3]).all()  # a goto heads for its goal
    park = ~goto  # one after each way point's goto, at its position and heading
    assert park.sum() == plan.n_waypoints and not park[0]
    assert goto[np.flatnonzero(park) - 1].all()  # each right after its way point's goto
    assert np.abs(local[park, :3] - plan.poses[:, :3]).max() < POSITION_TOL_M
    assert _heading_error_deg(local[park, 3], plan.poses[:, 3]).max() < HEADING_TOL_DEG
    # the pivot from the bearing it arrives on at 5 deg/s, then 2 s: way point 1 arrives
    # heading east (90) and faces north (0), way point 2 arrives north-east (45), faces north
    times = [s.time_s for s in steps if s.maneuver == "park"]
    assert times[:2] == pytest.approx([90 / 5 + 2, 45 / 5 + 2])


def test_cola2_xml_is_depth_mode_with_tolerance_and_speed(tmp_path):
    plan = _plan()
    path = write_cola2_mission(
        tmp_path / "m.xml", plan, ORIGIN, acceptance_radius_m=0.25, speed_mps=0.3
    )
    root = ET.parse(path).getroot()  # the standard library's parser
    assert root.tag == "mission" and root.find("version").text == "2.0"
    steps = root.findall("mission_step")
    assert len(steps) == len(list(root)) - 1  # nothing else beside the version
    seq, _ = leg_sequence(plan.start, plan.legs, plan.poses[:, 3])
    depths = []
    for step in steps:
        maneuver = step.find("maneuver")
        kind = maneuver.get("type")
        tags = {child.tag: child.text for child in maneuver}
        assert set(tags) == COLA2_REQUIRED[kind]
        assert tags["heave_mode"] == "0" and float(tags["surge_velocity"]) == 0.3
        assert tags["no_altitude_goes_up"] in ("true", "false")
        if kind == "goto":
            assert float(tags["tolerance_xy"]) == 0.25
            depths.append(float(tags["final_depth"]))
        else:
            assert tags["use_yaw"] == "true" and -np.pi <= float(tags["final_yaw"]) < np.pi
    assert np.allclose(depths, -seq[:, 2])  # positive down, below the surface


def test_cola2_altitude_mode_needs_and_writes_altitudes(tmp_path):
    plan = _plan()
    with pytest.raises(
        ValueError, match=r"heave_mode='altitude' follows the altitude .* altitudes_m"
    ):
        write_cola2_mission(tmp_path / "m.xml", plan, ORIGIN, heave_mode="altitude")
    n = len(leg_sequence(plan.start, plan.legs, plan.poses[:, 3])[0])
    with pytest.raises(
        ValueError, match=rf"altitudes_m has shape \(2,\); expected one value or {n}"
    ):
        write_cola2_mission(
            tmp_path / "m.xml", plan, ORIGIN, heave_mode="altitude", altitudes_m=[2.0, 2.0]
        )
    with pytest.raises(ValueError, match=r"altitudes_m\[0\] = 0.0 must be finite and > 0"):
        write_cola2_mission(tmp_path / "m.xml", plan, ORIGIN, heave_mode="both", altitudes_m=0.0)
    with pytest.raises(ValueError, match=r"heave_mode='pressure'; expected one of depth, altitude"):
        write_cola2_mission(tmp_path / "m.xml", plan, ORIGIN, heave_mode="pressure")
    over = np.linspace(1.5, 2.5, n)
    path = write_cola2_mission(
        tmp_path / "m.xml", plan, ORIGIN, heave_mode="altitude", altitudes_m=over
    )
    steps = read_cola2_mission(path)
    assert {s.heave_mode for s in steps} == {COLA2_HEAVE_MODES["altitude"]}
    assert [s.altitude_m for s in steps if s.maneuver == "goto"] == over.tolist()


def test_cola2_refuses_a_zero_tolerance(tmp_path):
    """COLA2 never ends a goto whose tolerance is 0 (its captain's changelog)."""
    with pytest.raises(ValueError, match=r"acceptance_radius_m=0.0 must be finite and > 0"):
        write_cola2_mission(tmp_path / "m.xml", _plan(), ORIGIN, acceptance_radius_m=0.0)
    assert not (tmp_path / "m.xml").exists()


@pytest.mark.parametrize(
    ("old", "new", "match"),
    [
        ("<version>2.0</version>", "<version>1.0</version>", r"mission version is '1.0'"),
        ("<mission>", "<plan>", r"m\.xml: not XML \(mismatched tag"),
        ("mission>", "plan>", r"the root element is <plan>; expected <mission>"),
        ('type="goto"', 'type="waypoint"', r"mission_step 0: maneuver type 'waypoint'"),
        ("<final_depth>3.0</final_depth>", "<final_depth>deep</final_depth>",
         r"mission_step 0 \(goto\): <final_depth> 'deep' is not a number"),
        ("<final_depth>3.0</final_depth>", "", r"mission_step 0 \(goto\): no <final_depth>"),
        ("<heave_mode>0</heave_mode>", "<heave_mode>3</heave_mode>",
         r"<heave_mode> '3' is not 0, 1, 2"),
        ("<use_yaw>true</use_yaw>", "<use_yaw>yes</use_yaw>",
         r"\(park\): <use_yaw> 'yes' is not true"),
    ],
)  # fmt: skip
def test_cola2_reader_names_the_bad_step_and_tag(tmp_path, old, new, match):
    path = write_cola2_mission(tmp_path / "m.xml", _plan(), ORIGIN)
    text = path.read_text()
    assert old in text
    count = -1 if old == "mission>" else 1  # the root: both its tags
    path.write_text(text.replace(old, new, count))
    with pytest.raises(ValueError, match=match):
        read_cola2_mission(path)


# -- bad input, every format ---------------------------------------------------------------------
WRITERS = {"wpl": write_qgc_wpl, "plan": write_qgc_plan, "cola2": write_cola2_mission}


@pytest.mark.parametrize("name", list(WRITERS))
def test_a_pose_above_the_surface_is_refused_naming_it(tmp_path, name):
    with pytest.raises(
        ValueError, match=r"commanded pose 0 \(z = 0.500 m\) lies 0.500 m above the water surface"
    ):
        WRITERS[name](tmp_path / "m", _plan(start_z=0.5), ORIGIN)
    assert not (tmp_path / "m").exists()


@pytest.mark.parametrize("name", list(WRITERS))
@pytest.mark.parametrize(
    ("origin", "match"),
    [
        ((95.0, 5.3), r"origin latitude 95.0 is outside \[-90, 90\] deg"),
        ((43.2, 200.0), r"origin longitude 200.0 is outside \[-180, 180\] deg"),
        ((89.0, 5.3), r"origin latitude 89.0 is within 5 deg of a pole"),
        ((43.2,), r"origin_lat_lon must be \(latitude, longitude\); got \(43.2,\)"),
        ((float("nan"), 5.3), r"origin_lat_deg=nan must be finite"),
    ],
)
def test_a_bad_origin_is_refused_naming_it(tmp_path, name, origin, match):
    with pytest.raises(ValueError, match=match):
        WRITERS[name](tmp_path / "m", _plan(), origin)


# -- replan plan --mission-format ----------------------------------------------------------------
def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="replan")
    cli_plan.add_plan_command(parser.add_subparsers(dest="command", required=True))
    return parser


ARGV = ["plan", "--points", "c.ply", "--images", "p.csv", "--out", "o"]


def test_mission_format_option_takes_several_and_names_a_bad_one(capsys):
    assert cli_plan.MISSION_FORMATS == autopilot.MISSION_FORMATS
    parser = _parser()
    assert parser.parse_args(ARGV).mission_format is None  # cmd_plan writes wpl
    args = parser.parse_args(
        [*ARGV, "--mission-format", "plan", "cola2", "--mission-format", "wpl"]
    )
    assert args.mission_format == ["plan", "cola2", "wpl"]
    with pytest.raises(SystemExit):
        parser.parse_args([*ARGV, "--mission-format", "kml"])
    err = capsys.readouterr().err
    assert "invalid choice: 'kml' (choose from 'wpl', 'plan', 'cola2')" in err
    with pytest.raises(ValueError, match=r"mission format 'kml' is not one of wpl, plan, cola2"):
        autopilot.mission_formats(["wpl", "kml"])
    assert autopilot.mission_formats(["plan", "wpl", "plan"]) == ("plan", "wpl")


def _stub_result(plan: Plan) -> SimpleNamespace:
    return SimpleNamespace(
        plan=plan, problem=SimpleNamespace(vehicle=TRI_TON), coverage_record=lambda: {}
    )


def test_write_outputs_writes_each_mission_format_asked_for(tmp_path, monkeypatch):
    monkeypatch.setattr(onsite, "scene_of", lambda result: SimpleNamespace(save=lambda f: f))
    plan = _plan()
    out = onsite.write_outputs(
        tmp_path, _stub_result(plan), ORIGIN, figures=False, mission_formats=("plan", "cola2")
    )
    assert out["mission_plan"] == tmp_path / "mission.plan"
    assert out["mission_cola2"] == tmp_path / "mission_cola2.xml"
    assert "mission" not in out and not (tmp_path / "mission.waypoints").exists()
    _assert_matches_flight(nav_positions(read_qgc_plan(out["mission_plan"]), FRAME), plan)
    steps = read_cola2_mission(out["mission_cola2"])
    assert {s.surge_velocity_mps for s in steps} == {TRI_TON.speed_mps}
    out = onsite.write_outputs(tmp_path / "default", _stub_result(plan), ORIGIN, figures=False)
    assert out["mission"] == tmp_path / "default" / "mission.waypoints"
    _assert_matches_flight(nav_positions(read_qgc_wpl(out["mission"]), FRAME), plan)
    with pytest.raises(ValueError, match=r"mission format 'kml' is not one of wpl, plan, cola2"):
        onsite.write_outputs(
            tmp_path / "bad", _stub_result(plan), ORIGIN, figures=False, mission_formats=["kml"]
        )
    assert not (tmp_path / "bad").exists()  # nothing written


@pytest.mark.parametrize(
    ("option", "value", "message"),
    [
        ("hold_s", 1e308, r"hold_s=1e\+308 is more than 3600, more than a vehicle uses"),
        ("yaw_rate_dps", 1000.0, r"yaw_rate_dps=1000.0 is more than 360"),
        ("acceptance_radius_m", 50.0, r"acceptance_radius_m=50.0 is more than 10"),
    ],
)
def test_mission_options_past_what_a_vehicle_uses_are_refused(option, value, message, tmp_path):
    from replan.autopilot import write_qgc_wpl

    with pytest.raises(ValueError, match=message):
        write_qgc_wpl(tmp_path / "m.waypoints", _plan(), (43.2, 5.3), **{option: value})
    assert not (tmp_path / "m.waypoints").exists()
