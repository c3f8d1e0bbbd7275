"""``replan plan``: the calculation phase on a real survey's logs (a point cloud and the image
poses), written as way points, a QGroundControl mission, a coverage report and figures.

Registered by :func:`add_plan_command` in :func:`experiments.cli.build_parser`; this module
imports nothing heavy until the command runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import errno
import os
import sys
from pathlib import Path

from replan.validation import bool_word, seed_arg

__all__ = ["add_plan_command", "cmd_plan", "reconstruct_params", "parse_origin", "MISSION_FORMATS"]

#: ``--mission-format``'s choices: :data:`replan.autopilot.MISSION_FORMATS`, spelled out here so
#: that building the parser imports nothing heavy (a test checks that they agree).
MISSION_FORMATS = ("wpl", "plan", "cola2")
_MISSION_FILES = {"wpl": "mission.waypoints", "plan": "mission.plan", "cola2": "mission_cola2.xml"}


#: Plan statuses that write no mission: nothing safe to fly came out
#: (:data:`replan.planning.PLAN_STATUSES`).
NO_MISSION_STATUSES = ("failed", "infeasible")
#: Every file ``replan plan`` writes into ``--out``: those a plan did not write this time
#: (an earlier plan's) are removed, so that a folder never mixes two plans' outputs.
OUTPUT_NAMES = (
    "waypoints.csv",
    "mission.waypoints",
    "mission.plan",
    "mission_cola2.xml",
    "coverage.json",
    "coverage_before.png",
    "coverage_after.png",
    "plan.png",
    "scene.npz",
)


def risk_arg(text: str) -> float | str:
    """``--risk``: a probability (checked by MissionConfig), or ``none``: the profile's fixed
    clearance."""
    return "none" if text.strip().lower() == "none" else float(text)


def given_options(given: dict) -> dict:
    """The mission options a command line gave (None: not given, MissionConfig's default
    holds; ``risk`` ``none``: no risk budget, the profile's fixed clearance)."""
    out = {k: v for k, v in given.items() if v is not None}
    if out.get("risk") == "none":
        out["risk"] = None
    return out


def add_plan_command(sub) -> argparse.ArgumentParser:
    """Add the ``plan`` subcommand to ``sub`` (the parser's ``add_subparsers()``)."""
    p = sub.add_parser(
        "plan",
        help="plan the re-observation from a survey's logs (point cloud + image poses)",
        description=(
            "Build the mesh from a point cloud (PLY, LAS/LAZ, XYZ/CSV), evaluate which faces "
            "the logged images cover, plan the re-observation and write waypoints.csv, the "
            "mission (--mission-format: mission.waypoints, QGroundControl WPL 110 for ArduSub; "
            "mission.plan, QGroundControl's Plan file; mission_cola2.xml, a COLA2 mission), "
            "coverage.json, figures and scene.npz (for `replan view DIR`). Frames: replan.logs "
            "and replan.autopilot."
        ),
    )
    p.add_argument("--points", required=True, metavar="CLOUD", help="the laser point cloud")
    p.add_argument(
        "--images",
        required=True,
        metavar="POSES",
        help="CSV of image poses: time_s,x_m,y_m,z_m,roll_deg,pitch_deg,yaw_deg,camera "
        "[,ok,speed_mps,yaw_rate_dps]",
    )
    p.add_argument(
        "--vehicle",
        metavar="FILE",
        help="a vehicle TOML file or a shipped vehicle's name (default Tri-TON)",
    )
    p.add_argument("--planner", default="paper")
    p.add_argument("--param", action="append", metavar="NAME=VALUE", help="planner parameter")
    p.add_argument(
        "--reconstruct",
        action="append",
        metavar="NAME=VALUE",
        help="mesh reconstruction parameter, dotted (noise.radius_m=4, "
        "triangulate.max_edge_m=10, triangulate.max_spike_m=none, max_edge_m=1): the defaults "
        "suit a dense light-section cloud",
    )
    p.add_argument(
        "--profile",
        help="error profile for criterion [a]'s imaging physics and the hull clearance: "
        "ideal | tank | sea (default: the vehicle file's, else sea)",
    )
    p.add_argument("--units", default="m", help="the cloud's length unit: m | cm | mm")
    p.add_argument(
        "--origin",
        metavar="LAT,LON",
        help="latitude,longitude in degrees of the local frame's origin (default 0,0)",
    )
    p.add_argument(
        "--heading-of-x",
        type=float,
        default=90.0,
        metavar="DEG",
        help="compass bearing of the local +x axis, degrees clockwise from north (default 90: "
        "x east, y north)",
    )
    p.add_argument(
        "--surface-z",
        type=float,
        default=0.0,
        metavar="M",
        help="z of the water surface in the cloud's frame (default 0)",
    )
    p.add_argument("--hold", type=float, default=2.0, metavar="S", help="hold at a way point")
    p.add_argument(
        "--mission-format",
        nargs="+",
        action="extend",
        choices=MISSION_FORMATS,
        metavar="FORMAT",
        help="mission file(s) to write, one or more, repeatable: "
        + ", ".join(f"{name} ({_MISSION_FILES[name]})" for name in MISSION_FORMATS)
        + " (default wpl)",
    )
    p.add_argument(
        "--level-tolerance",
        type=float,
        default=None,
        metavar="DEG",
        help="roll and pitch taken as level up to this (default: replan.logs.LEVEL_TOLERANCE_DEG)",
    )
    p.add_argument("--time-limit", type=float, metavar="S", help="planner budget, s (default 50)")
    p.add_argument(
        "--risk",
        type=risk_arg,
        metavar="P",
        help="collision risk budget in (0, 0.5): the clearance is k sigma of the hull's "
        "predicted error (default 0.01); 'none': the profile's fixed clearance",
    )
    p.add_argument("--seed", type=seed_arg(), default=0)
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--out", required=True, metavar="DIR", help="folder to write into")
    p.set_defaults(func=cmd_plan)
    return p


def parse_origin(text: str | None) -> tuple[float, float]:
    """``LAT,LON`` in degrees; None gives (0, 0).

    Raises
    ------
    ValueError
        If it is not two comma-separated numbers (the range is checked by
        :class:`replan.autopilot.LocalFrame`).
    """
    if text is None:
        return 0.0, 0.0
    parts = [s.strip() for s in text.split(",")]
    try:
        if len(parts) != 2:
            raise ValueError
        return float(parts[0]), float(parts[1])
    except ValueError:
        raise ValueError(
            f"--origin must be LAT,LON in degrees (e.g. 43.1,5.9); got {text!r}"
        ) from None


def reconstruct_params(pairs: list[str] | None, base=None):
    """:class:`replan.reconstruct.ReconstructParams` with dotted ``NAME=VALUE`` changes
    (``noise.radius_m=4``); ``none`` sets an optional field to None; each value is parsed by
    the type of the field's default (bool, int, float) and validated by the dataclasses.

    Raises
    ------
    KeyError
        For a name that is not a field (lists the fields there).
    ValueError
        For a pair without ``=``, a value that does not parse, or one the dataclass rejects.
    """
    from replan.reconstruct import ReconstructParams

    params = base or ReconstructParams()
    for pair in pairs or []:
        if "=" not in pair:
            raise ValueError(f"reconstruction parameters are NAME=VALUE; got {pair!r}")
        name, value = (part.strip() for part in pair.split("=", 1))
        params = _replace_dotted(params, name.split("."), value, name)
    return params


def _replace_dotted(obj, path: list[str], value: str, full: str):
    names = [f.name for f in dataclasses.fields(obj)]
    if path[0] not in names:
        where = type(obj).__name__
        raise KeyError(
            f"--reconstruct {full}: {where} has no field {path[0]!r}; its fields: "
            f"{', '.join(names)}"
        )
    current = getattr(obj, path[0])
    if len(path) > 1:
        if not dataclasses.is_dataclass(current):
            raise KeyError(f"--reconstruct {full}: {path[0]!r} is a value, not a group of them")
        return dataclasses.replace(
            obj, **{path[0]: _replace_dotted(current, path[1:], value, full)}
        )
    if dataclasses.is_dataclass(current):
        fields = ", ".join(f"{path[0]}.{f.name}" for f in dataclasses.fields(current))
        raise KeyError(f"--reconstruct {full}: {path[0]!r} is a group; set one of {fields}")
    return dataclasses.replace(obj, **{path[0]: _parse_like(current, value, full)})


def _parse_like(default, text: str, full: str):
    if text.lower() == "none":
        return None
    try:
        if isinstance(default, bool):
            value = bool_word(text)
            if value is None:
                raise ValueError
            return value
        if isinstance(default, str):
            return text
        if isinstance(default, int):
            return int(text)
        return float(text)
    except ValueError:
        kind = type(default).__name__ if default is not None else "float"
        raise ValueError(f"--reconstruct {full}: {text!r} is not a {kind}") from None


def _check_out_folder(out: Path) -> None:
    """Fail now, not after planning, if ``--out`` (or a folder above it) is a file."""
    for folder in (out, *out.parents):
        if folder.exists():
            if not folder.is_dir():
                raise FileExistsError(errno.EEXIST, os.strerror(errno.EEXIST), str(folder))
            return


def _notes(args: argparse.Namespace, points, images, reach_m: float) -> list[str]:
    """What is odd in the logs but not wrong: images beyond the cameras' reach of the cloud
    (they cover nothing), yaws that look like radians."""
    from replan.logs import yaws_look_like_radians
    from replan.onsite import check_poses_near_cloud

    notes = []
    try:
        distance = check_poses_near_cloud(points, images, reach_m, units=args.units)
    except ValueError as exc:
        raise ValueError(f"{args.points} and {args.images}: {exc}") from exc
    far = [k for k, d in enumerate(distance) if d > reach_m]
    if far:
        im = images[far[0]]
        at = ", ".join(f"{v:.4g}" for v in im.pose[:3])
        notes.append(
            f"note: {len(far)} of the {len(images)} images in {args.images} lie farther than "
            f"{reach_m:g} m (the criteria's d_max_m) from the cloud: they cover nothing (the "
            f"first at time {im.time_s:g} s, ({at}) m)"
        )
    if yaws_look_like_radians(images):
        notes.append(
            f"note: every yaw_deg in {args.images} is within +-2 pi; the column is degrees "
            "counter-clockwise from +x: if the file holds radians, convert them"
        )
    return notes


def _vehicle(name_or_path: str | None):
    """(vehicle, its file's profile or None) for ``--vehicle``."""
    from replan.vehicle import TRI_TON

    if name_or_path is None:
        return TRI_TON, None
    try:
        from replan.vehicle_file import load_vehicle, vehicle_file_path
    except ModuleNotFoundError as exc:
        if exc.name != "replan.vehicle_file":
            raise
        raise ValueError(
            f"--vehicle {name_or_path}: vehicle files need replan.vehicle_file, which is not "
            "installed here; only the shipped Tri-TON is available (omit --vehicle)"
        ) from None
    loaded = load_vehicle(vehicle_file_path(name_or_path))
    return loaded.vehicle, loaded.profile


def cmd_plan(args: argparse.Namespace) -> int:
    """Run ``replan plan`` (see :func:`add_plan_command`)."""
    import planners
    from experiments.cli import _params
    from replan.autopilot import LocalFrame
    from replan.errors import DEFAULT_PROFILE
    from replan.logs import read_points, read_poses
    from replan.mission import MissionConfig
    from replan.onsite import plan_from_logs, write_outputs

    origin = parse_origin(args.origin)
    LocalFrame(*origin, args.heading_of_x, args.surface_z)  # fails now, not after planning
    _check_out_folder(Path(args.out))
    if args.origin is None:
        print(
            "note: no --origin given; the mission file's latitudes and longitudes are relative "
            "to 0,0 (pass --origin LAT,LON of the local frame's origin before flying it)"
        )
    vehicle, vehicle_profile = _vehicle(args.vehicle)
    planner = planners.make(args.planner, **_params(args.param, args.planner))
    profile = args.profile or vehicle_profile or DEFAULT_PROFILE
    given = {"planner_time_limit_s": args.time_limit, "risk": args.risk}
    config = MissionConfig(  # what is not given keeps MissionConfig's default
        profile=profile,
        reconstruct=reconstruct_params(args.reconstruct),
        **given_options(given),
    )
    points = read_points(args.points, units=args.units)
    level = {} if args.level_tolerance is None else {"level_tolerance_deg": args.level_tolerance}
    images = read_poses(args.images, vehicle, surface_z_m=args.surface_z, **level)
    notes = _notes(args, points, images, config.judging.d_max_m)
    print(
        f"read {len(points)} points from {args.points} and {len(images)} images from "
        f"{args.images}; vehicle {vehicle.name}, profile {config.profile.name}"
    )
    for note in notes:
        print(note)
    result = plan_from_logs(points, images, vehicle, planner, config, seed=args.seed)
    print(result.summary())
    times = ", ".join(f"{k} {v:.2f} s" for k, v in result.stage_times_s.items())
    print(f"calculation phase {result.calc_time_s:.1f} s ({times})")
    out = Path(args.out)
    if result.plan.status in NO_MISSION_STATUSES:
        print(
            f"no mission written: the plan is {result.plan.status} "
            f"({'; '.join(result.plan.notes) or 'no notes'}); {out}/ is left as it was",
            file=sys.stderr,
        )
        return 1
    written = write_outputs(
        out,
        result,
        origin,
        heading_of_x_deg=args.heading_of_x,
        surface_z_m=args.surface_z,
        hold_s=args.hold,
        figures=not args.no_figures,
        mission_formats=tuple(args.mission_format or ["wpl"]),
    )
    names = ", ".join(path.name for path in written.values())
    view = " (`replan view {out}` draws scene.npz)" if "scene" in written else ""
    print(f"wrote {out}/: {names}{view.format(out=out)}")
    stale = [
        out / name
        for name in OUTPUT_NAMES
        if (out / name).is_file() and out / name not in set(written.values())
    ]
    for path in stale:  # an earlier plan's, which this one's files would be read beside
        path.unlink()
    if stale:
        print(f"removed an earlier plan's {', '.join(p.name for p in stale)} from {out}/")
    return 0
