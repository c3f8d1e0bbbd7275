"""The `replan` command: list and draw terrains, simulate a survey, run a mission, view it in
the browser, run an experiment or a benchmark, the demo."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import pandas as pd

from experiments.cli_plan import add_plan_command, given_options, risk_arg
from experiments.cli_vehicle import (
    add_vehicle_commands,
    add_vehicle_option,
    resolve_profile,
    vehicle_from_args,
)
from replan.validation import seed_arg

RESULTS = Path("results")
#: The demo's outputs: computed on this machine, outside the tracked tree (.gitignore).
DEMO_OUT = Path("demo")

#: ``replan experiment NAME``: name -> ``"module:function"``, imported only when run. Each
#: function takes the remaining command-line arguments (``main(argv) -> int``).
EXPERIMENTS: dict[str, str] = {
    "paper_tank": "experiments.paper_tank:main",
    "compare": "experiments.compare:main",
    "sweep_threshold": "experiments.sweep_threshold:main",
    "sweep_turn_weight": "experiments.sweep_turn_weight:main",
    "scaling": "experiments.scaling:main",
    "error_sources": "experiments.error_sources:main",
    "ablation": "experiments.ablation:main",
    "risk_check": "experiments.risk_check:main",
    "ceiling": "experiments.ceiling:main",
}

#: ``replan bench NAME``: name -> ``"module:function"`` of each ``experiments/bench_NAME.py``,
#: imported only when run; each takes the remaining arguments (``main(argv) -> int``).
BENCHES: dict[str, str] = {
    "budget": "experiments.bench_budget:main",
    "contenders": "experiments.bench_contenders:main",
    "coverage": "experiments.bench_coverage:main",
    "field": "experiments.bench_field:main",
    "planning": "experiments.bench_planning:main",
    "plans": "experiments.bench_plans:main",
    "refine": "experiments.bench_refine:main",
    "registration": "experiments.bench_registration:main",
    "solvers": "experiments.bench_solvers:main",
    "stages": "experiments.bench_stages:main",
    "survey": "experiments.bench_survey:main",
    "tiling": "experiments.bench_tiling:main",
    "tours": "experiments.bench_tours:main",
    "transit": "experiments.bench_transit:main",
    "world": "experiments.bench_world:main",
}


def _terrain_table(family: str | None = None) -> pd.DataFrame:
    from replan import terrain as terrains

    rows = []
    for name in terrains.available(family):
        clock = time.perf_counter()
        t = terrains.load(name)
        build_s = time.perf_counter() - clock
        ext = t.extent_m
        rows.append(
            {
                "terrain": name,
                "family": terrains.family_of(name),
                "faces": t.mesh.n_faces,
                "extent_x_m": round(float(ext[0]), 2),
                "extent_y_m": round(float(ext[1]), 2),
                "relief_m": round(float(ext[2]), 2),
                "area_m2": round(t.mesh.area, 1),
                "max_edge_m": round(float(t.mesh.edge_lengths.max()), 3),
                "build_s": round(build_s, 2),
                "description": t.description,
            }
        )
    return pd.DataFrame(rows)


def cmd_terrains(args: argparse.Namespace) -> int:
    from replan import terrain as terrains

    family = None if args.family == "all" else args.family
    table = _terrain_table(family)
    print(table.drop(columns="description").to_string(index=False))
    others = [f for f in ("tank", "field") if f != family and family is not None]
    for other in others:
        print(
            f"{other} family: {', '.join(terrains.available(other))} "
            f"(replan terrains --family {other})"
        )
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    from replan import terrain as terrains
    from replan.plot import save_terrain_figure

    t = terrains.load(args.terrain, seed=args.seed)
    default = RESULTS / "terrains" / f"{t.name}.png"
    out = _png_path(args.out, default.name) if args.out else default
    out.parent.mkdir(parents=True, exist_ok=True)
    save_terrain_figure(t, out)
    print(f"wrote {out}")
    return 0


def _png_path(given: str, name: str) -> Path:
    """``--out``: a folder (an existing one, or one written with a trailing slash) gets the
    file ``name`` inside it; anything else is the file's path."""
    import os

    out = Path(given)
    if given.endswith(("/", os.sep)) or out.is_dir():
        return out / name
    return out


def cmd_survey(args: argparse.Namespace) -> int:
    from replan import terrain as terrains
    from replan.logs import write_survey_log
    from replan.plot import save_point_cloud_figure, save_terrain_figure
    from replan.reconstruct import reconstruct_mesh_timed, reconstruction_error, tank_tables
    from replan.survey import lawnmower, simulate_survey
    from replan.terrain import Terrain

    vehicle = vehicle_from_args(args).vehicle
    t = terrains.load(args.terrain, seed=args.seed)
    clock = time.perf_counter()
    log = simulate_survey(t, vehicle, lawnmower(t, vehicle), seed=args.seed)
    survey_s = time.perf_counter() - clock
    rec = reconstruct_mesh_timed(log.points)
    out = Path(args.out) if args.out else RESULTS / "survey" / t.name
    out.mkdir(parents=True, exist_ok=True)
    save_point_cloud_figure(
        log.points,
        log.point_track,
        out / "point_cloud.png",
        title=f"{t.name}: {log.n_points} laser points by track (Fig. 15)",
    )
    believed = Terrain(f"{t.name} (reconstructed)", rec.mesh, t.bounds_xy_m)
    save_terrain_figure(believed, out / "mesh.png")
    err = reconstruction_error(rec.mesh, t)
    print(f"survey: {log.n_points} points, {len(log.images)} images in {survey_s:.2f} s")
    steps = ", ".join(f"{k} {v:.2f} s" for k, v in rec.step_s.items())
    print(f"mesh: {rec.mesh.n_faces} faces ({steps})")
    print(
        f"reconstruction error: mean {err.mean_m * 100:.2f} cm, p95 {err.p95_m * 100:.2f} cm, "
        f"max {err.max_m * 100:.2f} cm"
    )
    if t.name == "tank":
        print("\nTables III and IV (measured from the cloud before and after denoising):")
        print(tank_tables(log.points).to_string(index=False))
    files = write_survey_log(out, log, points_format=args.log_format)
    print(f"\nwrote {out}/point_cloud.png and {out}/mesh.png")
    print(
        f"wrote the survey's log as a vehicle logs it (at its estimated poses): {files.points}, "
        f"{files.poses}; `replan plan --points {files.points} --images {files.poses} --out DIR` "
        "plans the re-observation from them"
    )
    return 0


#: ``replan mission --navigation``: what the vehicle navigates by, as the options of
#: ``NavigationParams.aided`` (None: ``NavigationParams()``, dead reckoning).
NAVIGATION = {
    "registered": {"register_survey": True},
    "aided": {"register_survey": False},
    "dead-reckoning": None,
}


def cmd_mission(args: argparse.Namespace) -> int:
    import planners
    from replan import terrain as terrains
    from replan.errors import DEFAULT_PROFILE
    from replan.mission import MissionConfig, run_mission
    from replan.navigation import NavigationParams

    planner = planners.make(args.planner, **_params(args.param, args.planner))
    vf = vehicle_from_args(args)
    given = {
        "rounds": args.rounds,
        "survey_pattern": args.survey,
        "risk": args.risk,
        "robust_views": args.robust_views,
        "min_round_gain": args.min_round_gain,
    }
    if args.navigation is not None:
        options = NAVIGATION[args.navigation]
        given["navigation"] = (
            NavigationParams() if options is None else NavigationParams.aided(**options)
        )
    # options not given keep MissionConfig's defaults: the mission flown at sea
    config = MissionConfig(
        **given_options(given),
        waypoint_handling=args.waypoints,
        profile=resolve_profile(args.profile, vf, DEFAULT_PROFILE),
        survey_altitude_m=args.survey_altitude,
        dive_budget_s=args.dive_budget,
    )
    t = terrains.load(args.terrain, seed=args.seed)
    result = run_mission(t, planner, vf.vehicle, config=config, seed=args.seed)
    print(f"profile {config.profile.name}: {config.profile.description}")
    print(result.plan.summary())
    with pd.option_context("display.width", 200, "display.max_columns", 40):
        print(result.table().round(3).to_string(index=False))
    if args.out:
        _write_mission(result, t, Path(args.out), vf.vehicle)
    return 0


def _write_mission(result, terrain, out: Path, vehicle) -> None:
    """``mission --out``: ``table.csv`` (one row per phase), ``waypoints.csv`` (the last
    round's plan) and ``scene.npz`` (for ``replan view``) in ``out``."""
    import math

    from replan.atomic import atomic_write
    from replan.view import scene_from_mission

    scene = scene_from_mission(result, terrain, vehicle)  # before writing: fails whole
    with atomic_write(out / "table.csv") as tmp:
        result.table().to_csv(tmp, index=False)
    plan = result.plan
    waypoints = pd.DataFrame(
        {
            "x_m": [w.x for w in plan.waypoints],
            "y_m": [w.y for w in plan.waypoints],
            "z_m": [w.z for w in plan.waypoints],
            "yaw_deg": [math.degrees(w.yaw) for w in plan.waypoints],
            "camera": [w.camera for w in plan.waypoints],
        }
    )
    with atomic_write(out / "waypoints.csv") as tmp:
        waypoints.to_csv(tmp, index=False)
    scene.save(out)
    print(f"wrote {out}/ (table.csv, waypoints.csv, scene.npz; `replan view {out}` draws it)")


def cmd_view(args: argparse.Namespace) -> int:
    from replan.view import Scene, write_html

    scene = Scene.load(args.result)
    out = Path(args.html) if args.html else Path(args.result) / "view.html"
    write_html(scene, out)
    print(f"wrote {out}")
    return 0


def _params(pairs: list[str], planner: str) -> dict:
    """Parse ``name=value`` parameters of ``planner``, each value by its parameter's declared
    constraint (:mod:`replan.validation`: ``false``/``no``/``0``/``off`` are False, a number
    that does not parse is an error naming the parameter).

    Raises
    ------
    KeyError
        For a parameter the planner does not have (lists its parameters).
    ValueError
        For a pair without ``=`` or a value its parameter's declaration rejects.
    """
    import planners
    from replan.validation import parse

    target = planners.planner_class(planner)
    owner = f"planner {planner!r}"
    known = _param_constraints(target)
    out = {}
    for pair in pairs or []:
        if "=" not in pair:
            raise ValueError(f"planner parameters are name=value; got {pair!r}")
        name, value = (part.strip() for part in pair.split("=", 1))
        if name not in known:
            raise KeyError(
                f"planner {planner!r} has no parameter {name!r}; its parameters: {', '.join(known)}"
            )
        out[name] = parse(name, value, known[name], owner)
    return out


def _param_constraints(target) -> dict:
    """Parameter name -> its declared constraint, for a registered planner: a pipeline's from
    the stage that owns it, a planner class's from its ``Params`` (declared, or else from the
    type of the field's default: bool, int, float or str)."""
    import dataclasses

    from replan import validation as v

    if hasattr(target, "param_fields"):  # a Pipeline: which candidates, then its stages'
        from planners.pipeline import CANDIDATE_STAGES

        stages = target.stages()
        return {"candidates": v.Options(*CANDIDATE_STAGES)} | {
            name: v.declared(stages[role])[name]
            for name, (role, _) in target.param_fields().items()
        }
    declared = v.declared(target.Params)
    by_type = {bool: v.Boolean(), int: v.Integer(), float: v.Real(), str: v.Text()}
    out = {}
    for f in dataclasses.fields(target.Params):
        default = None if f.default is dataclasses.MISSING else f.default
        out[f.name] = declared.get(f.name) or by_type.get(type(default), v.Text(none=True))
    return out


def cmd_demo(args: argparse.Namespace) -> int:
    import planners
    from experiments import analysis, compare, paper_tank, runner
    from experiments.config import ExperimentConfig, PlannerSpec
    from replan.errors import DEFAULT_PROFILE
    from replan.mission import MissionConfig

    vf = vehicle_from_args(args)  # a bad file is said now, not after the paper's part
    profile = resolve_profile(args.profile, vf, DEFAULT_PROFILE)
    root = Path(args.out)
    print(f"Reproducing the paper's tank experiment (Table VI), computed now into {root}/ ...")
    table, missions = paper_tank.run(seed=args.seed)
    # one seed: beside, not over, the experiment's committed three-seed results
    out = root / "demo_paper_tank"
    paper_tank.write(table, missions, out)
    with pd.option_context("display.width", 200, "display.max_columns", 40):
        print(table.to_string(index=False))
    print(f"\nwrote {out}/ (table.csv, table.md, figures)")

    config = runner.with_vehicle(
        ExperimentConfig(
            name="demo_compare",
            terrains=("tank",),
            planners=tuple(PlannerSpec(name) for name in planners.available()),
            seeds=(args.seed,),
            mission=MissionConfig(profile=profile, **compare.SURVEY),
        ),
        vf.vehicle,
    )
    print(
        f"\nEvery planner on tank, one seed, profile {config.mission.profile.name}, vehicle "
        f"{vf.vehicle.name} (the full comparison: replan experiment compare) ..."
    )
    rows = runner.run(config, out_dir=root, progress=True)
    metrics = list(compare.METRICS)
    short = analysis.format_table(
        analysis.experiment_table(rows, metrics), metrics, compare.METRICS
    )
    with pd.option_context("display.width", 200, "display.max_columns", 40):
        print(short.rename(columns=compare.HEADERS).to_string(index=False))
    print(
        f"\nwrote {root}/{config.name}/runs.csv (a later demo reuses these runs; delete {root}/ "
        "to compute them again)"
    )
    return 0


def _resolve(registry: dict[str, str], kind: str, name: str):
    """The function registered as ``name`` in ``registry`` (of ``kind``s), imported now.

    Raises
    ------
    KeyError
        If ``name`` is not registered (lists the registered ones), or its module is missing.
    """
    import importlib

    if name not in registry:
        raise KeyError(f"unknown {kind} {name!r}; known {kind}s: {', '.join(registry)}")
    module, function = registry[name].split(":")
    try:
        return getattr(importlib.import_module(module), function)
    except ModuleNotFoundError as exc:
        if exc.name != module:  # a missing dependency of the module, not the module itself
            raise
        raise KeyError(f"{kind} {name!r} is registered but {module} does not exist") from exc


def experiment_main(name: str):
    """The ``main(argv)`` of the experiment registered as ``name``.

    Raises
    ------
    KeyError
        If ``name`` is not registered (lists the registered ones).
    """
    return _resolve(EXPERIMENTS, "experiment", name)


def bench_main(name: str):
    """The ``main(argv)`` of the benchmark registered as ``name`` (see :data:`BENCHES`).

    Raises
    ------
    KeyError
        If ``name`` is not registered (lists the registered ones).
    """
    return _resolve(BENCHES, "benchmark", name)


def cmd_experiment(args: argparse.Namespace) -> int:
    return int(experiment_main(args.name)(args.args) or 0)


def bench_list() -> str:
    """One line per registered benchmark: its name and the start of its module's docstring
    (read from the source, without importing the module)."""
    import ast
    import importlib.util
    import textwrap

    width = max(map(len, BENCHES))
    lines = []
    for name, target in BENCHES.items():
        spec = importlib.util.find_spec(target.split(":")[0])
        source = Path(spec.origin).read_text() if spec and spec.origin else ""
        doc = (ast.get_docstring(ast.parse(source)) or "") if source else ""
        summary = textwrap.shorten(doc.split("\n\n")[0], width=96 - width, placeholder=" ...")
        lines.append(f"  {name:<{width}}  {summary}".rstrip())
    return "\n".join(lines)


def cmd_bench(args: argparse.Namespace) -> int:
    if args.name is None:
        print("benchmarks (replan bench NAME [--help | ARGS...]):")
        print(bench_list())
        return 0
    bench = bench_main(args.name)
    # the scripts' parsers take their prog from argv[0]: show them as run, not as `replan`
    argv0, sys.argv[0] = sys.argv[0], f"replan bench {args.name}"
    try:
        return int(bench(args.args) or 0)
    finally:
        sys.argv[0] = argv0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="replan", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("terrains", help="list the benchmark terrains")
    p.add_argument(
        "--family",
        default="tank",
        help="tank (the default) | field (the field sites need the shared GEBCO grid and take "
        "up to a minute each to build) | all",
    )
    p.set_defaults(func=cmd_terrains)

    p = sub.add_parser("show", help="write a PNG of a terrain")
    p.add_argument("terrain")
    p.add_argument("--seed", type=seed_arg(), default=0)
    p.add_argument("--out", help="PNG path (default results/terrains/TERRAIN.png)")
    p.set_defaults(func=cmd_show)

    p = sub.add_parser("survey", help="simulate the initial survey and reconstruct the mesh")
    p.add_argument("terrain")
    p.add_argument(
        "--log-format",
        default="ply",
        help="format of the written laser points: ply (lossless) | laz | las | xyz | csv",
    )
    add_vehicle_option(p)
    p.add_argument("--seed", type=seed_arg(), default=0)
    p.add_argument("--out", help="folder (default results/survey/TERRAIN)")
    p.set_defaults(func=cmd_survey)

    p = sub.add_parser("mission", help="run a whole mission with one planner")
    p.add_argument("--terrain", default="tank")
    p.add_argument("--planner", default="paper")
    p.add_argument("--seed", type=seed_arg(), default=0)
    # the mission's options default to None: MissionConfig's defaults (the mission flown at
    # sea) hold for what is not given
    p.add_argument(
        "--rounds", type=int, help="at most this many rounds (default 2, MissionConfig's)"
    )
    p.add_argument(
        "--risk",
        type=risk_arg,
        metavar="P",
        help="per-mission collision risk budget in (0, 0.5): the clearance is k sigma of the "
        "hull's predicted error (default 0.01); 'none': the profile's fixed clearance",
    )
    p.add_argument(
        "--navigation",
        choices=list(NAVIGATION),
        help="registered (default): the survey's tracks registered to each other before "
        "meshing, and aided; aided: the depth filter and terrain-relative fixes on every flight "
        "after the survey; dead-reckoning: the raw sensors",
    )
    p.add_argument(
        "--robust-views",
        action=argparse.BooleanOptionalAction,
        help="plan views robust to the predicted pose error (default on)",
    )
    p.add_argument(
        "--min-round-gain",
        type=float,
        metavar="G",
        help="no round after one whose believed coverage gain was below G (default 0.002)",
    )
    p.add_argument(
        "--dive-budget",
        type=float,
        metavar="S",
        help="time on site after the survey, s (calculation at its budget, flights)",
    )
    p.add_argument("--waypoints", default="check", help="check | clip | ignore_limits")
    p.add_argument("--param", action="append", metavar="NAME=VALUE", help="planner parameter")
    p.add_argument(
        "--profile",
        help="error profile: ideal | tank | sea (default: the vehicle file's, else sea)",
    )
    add_vehicle_option(p)
    p.add_argument("--survey", help="survey pattern: paper | credited (default credited)")
    p.add_argument(
        "--survey-altitude",
        type=float,
        default=2.0,
        metavar="M",
        help="altitude of the initial survey, m (2, the paper's; at sea the field sites need 3: "
        "with metres of drift a 2 m survey hits their rocks)",
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        help="also write DIR/table.csv, DIR/waypoints.csv and DIR/scene.npz (for replan view)",
    )
    p.set_defaults(func=cmd_mission)

    p = sub.add_parser(
        "view",
        help="write a 3-D HTML view of a mission",
        description="Write one self-contained HTML page (turnable, zoomable) of the mission "
        "that `replan mission --out RESULT` wrote.",
    )
    p.add_argument("result", metavar="RESULT", help="a folder holding scene.npz")
    p.add_argument("--html", metavar="OUT", help="the page (default RESULT/view.html)")
    p.set_defaults(func=cmd_view)

    p = sub.add_parser(
        "experiment",
        help="run a registered experiment",
        description="Run a registered experiment; arguments after NAME go to it "
        "(`replan experiment NAME --help`).",
    )
    p.add_argument("name", metavar="NAME", help=", ".join(EXPERIMENTS))
    p.add_argument("args", nargs=argparse.REMAINDER, help="the experiment's own arguments")
    p.set_defaults(func=cmd_experiment)

    p = sub.add_parser(
        "bench",
        help="run a benchmark script (experiments/bench_*.py)",
        description="Run a benchmark; arguments after NAME go to it "
        "(`replan bench NAME --help`). Without NAME: list the benchmarks.",
    )
    p.add_argument("name", metavar="NAME", nargs="?", help=", ".join(BENCHES))
    p.add_argument("args", nargs=argparse.REMAINDER, help="the benchmark's own arguments")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("demo", help="the main job: reproduce the paper's tank experiment")
    p.add_argument("--seed", type=seed_arg(), default=0)
    p.add_argument(
        "--profile",
        help="error profile of the short comparison (default: the vehicle file's, else sea)",
    )
    add_vehicle_option(p)
    p.add_argument(
        "--out",
        default=str(DEMO_OUT),
        help=f"where the demo writes (default {DEMO_OUT}/, untracked; --out results to write "
        "beside the committed results)",
    )
    p.set_defaults(func=cmd_demo)
    add_plan_command(sub)
    add_vehicle_commands(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (KeyError, ValueError) as exc:
        message = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"replan: error: {message}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `replan ... | head`: the reader has gone, say nothing
        sys.stderr.close()
        return 0
    except OSError as exc:  # a folder that cannot be written, a file that cannot be read
        print(f"replan: error: {_os_message(exc)}", file=sys.stderr)
        return 1


def _os_message(exc: OSError) -> str:
    """One line naming the path and the reason: ``cannot write results/x.png: Permission
    denied``."""
    if exc.filename is None:
        return str(exc)
    if isinstance(exc, FileExistsError) and Path(exc.filename).is_file():
        return f"cannot use {exc.filename} as a folder: it is a file"
    path = exc.filename if exc.filename2 is None else f"{exc.filename} -> {exc.filename2}"
    return f"cannot use {path}: {exc.strerror or exc}"


if __name__ == "__main__":
    sys.exit(main())
