"""Reproduce the paper's tank experiment (Tables III, IV and VI) with the `paper` planner on
`tank`, over several seeds.

Rows of Table VI: *original* (the experiment: denoising too tight, M = 15), *denoising*
(denoising that performs well, M = 15) and *screening* (the original denoising, M = 6); phases
*initial* (after the lawn-mower survey), *re-observation* (the computed way points clipped to
the tank's limits, as the paper's "actual" way points were) and *simulation* (the computed way
points flown as computed). The paper's planner did not keep its way points inside the limits;
``enforce_limits=False`` reproduces that. Tables III and IV are measured
(:func:`replan.reconstruct.tank_tables`) from the original variant's survey cloud, before and
after its denoising. Writes ``results/paper_tank/``: ``table.csv`` (Table VI, one row per seed),
``tank_tables.csv`` (Tables III/IV, one row per seed and parameter), ``table.md`` (both beside
the paper's, mean +- sd over the seeds, and each remaining difference with its cause in
numbers) and figures in the style of Figs. 19, 20 and 22 (the first seed).

The world is the ``tank`` error profile (:mod:`replan.errors`: dead-reckoning drift with a
registration error between the routes of Table III's order, way-point acceptance, clear-water
strobe physics for criterion [a]) and the paper's three survey routes. The mesh is built at the
paper's resolution (:data:`PAPER_MESH`), inferred from section III-A: edges are split only
where a face would not fit in one image ("small enough to be captured in an image"), and the
criterion-[c] footprint of the downward camera at 2 m is 1.5 m x 1.9 m, so faces up to about
1 m; QEM decimation to about 1.5 k faces gives about 0.05 m^2 a face on the tank's 82 m^2.
Finer meshes (0.3 m, ~8 k faces) make Algorithm 1's threshold M meaningless (hundreds of faces
per image) and fill the plan with floor strips.

Run: ``python -m experiments.paper_tank [--seeds S ...] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np
import pandas as pd

import planners
from replan import terrain as terrains
from replan.atomic import atomic_write, write_text
from replan.benchmark_terrains import TANK_SPEC
from replan.coverage import visibility
from replan.errors import profile as error_profile
from replan.mission import (
    MissionConfig,
    MissionResult,
    clip_waypoints,
    observe_initial,
    run_mission,
)
from replan.reconstruct import (
    DecimateParams,
    NoiseParams,
    ReconstructParams,
    remove_noise,
    tank_tables,
    voxel_thin,
)
from replan.validation import seed_arg
from replan.vehicle import TRI_TON

#: Table VI of the paper: (method, phase) -> (coverage, coverage of the forward camera).
PAPER_TABLE_VI = {
    ("original", "initial"): (0.73, 0.06),
    ("original", "re-observation"): (0.82, 0.16),
    ("original", "simulation"): (0.88, 0.20),
    ("denoising", "initial"): (0.70, 0.05),
    ("denoising", "re-observation"): (0.85, 0.20),
    ("screening", "re-observation"): (0.92, 0.24),
}

#: Tables III and IV of the paper: parameter -> (before denoising, after denoising); NaN is the
#: paper's "-". Parameters as :func:`replan.reconstruct.measure_tank` names them.
PAPER_TABLES_III_IV = {
    "length of the target (a)": (204.0, 204.0),
    "length of the target (b)": (99.0, 99.0),
    "length of the target (c)": (97.0, float("nan")),
    "theta": (62.0, float("nan")),
    "gap between target 1 and 2": (19.0, 31.0),
    "vertical distance from floor": (492.0, 492.0),
}

#: Table V of the paper, the calculated way points: x, y (m), depth (m), yaw (deg).
PAPER_TABLE_V = (
    (7.1, -2.9, 4.0, 123.9),
    (4.5, -3.4, 4.0, 80.8),
    (3.5, -3.4, 4.0, 90.0),
    (1.3, -2.8, 3.9, 57.1),
    (3.4, 3.4, 4.5, 268.7),
    (5.0, 3.5, 4.4, 272.4),
)

#: The experiment's denoising "was too tight" and "the surface of the wall disappeared partly"
#: (section VII): a density filter that asks for more close neighbours than the sparsely seen
#: walls have. After 2 cm voxel thinning, a surface seen at every voxel has about 12 others
#: within 4 cm; only the overlaps of two laser passes reach that, so asking for 12 removed 45 %
#: of the floor too (the mesh shrank from 89 to 43 m^2, full of holes: not what the paper
#: describes, its Table IV still measures the floor and the targets' length and height). 6 is
#: the most that keeps 95 % of the floor (96 % on the ideal survey, seed 0); it removes 18-45 %
#: of the walls (target 2's front 45 %, target 1's back 33 %, the side walls 29-36 %, the two
#: other end walls 18 %) and 10 % of the inclined face.
TIGHT_NOISE = NoiseParams(k_neighbours=16, std_ratio=0.5, radius_m=0.04, min_neighbours=6)

#: The paper's mesh resolution (see the module's docstring).
PAPER_MESH = {"decimate": DecimateParams(target_faces=1500), "max_edge_m": 1.0}

#: D, the paper's view distance (section IV-B), which the paper does not state. Table V's
#: calculated way points 2, 3, 5 and 6 look along +-y at the targets' side walls (|y| = 1.025 m
#: for a = 2.05 m centred on y = 0) from |y| = 3.4, 3.4, 3.4 and 3.5 m at yaws 80.8, 90, 268.7
#: and 272.4 deg: D' = 2.38-2.48 m back, so D = D' / cos(13.2 deg) = 2.44-2.54 m.
VIEW_DISTANCE_M = 2.5

#: How far below the horizontal the forward camera looks (Tri-TON's, Table II), radians.
FORWARD_DEPRESSION_RAD = -np.deg2rad(
    next(c for c in TRI_TON.cameras if c.name == "forward").depression_deg
)

#: The world of the experiment.
PROFILE = "tank"

#: The seeds a run averages over.
SEEDS = (0, 1, 2)

#: (method, min_cover M, noise parameters, [(phase, way point handling)])
VARIANTS = (
    ("original", 15, TIGHT_NOISE, [("re-observation", "clip"), ("simulation", "ignore_limits")]),
    ("denoising", 15, NoiseParams(), [("re-observation", "ignore_limits")]),
    ("screening", 6, TIGHT_NOISE, [("re-observation", "ignore_limits")]),
)

OUT = Path("results") / "paper_tank"


def run(seed: int = 0) -> tuple[pd.DataFrame, dict[str, MissionResult]]:
    """Run every variant for one seed; return the Table VI rows and the missions by
    ``method/phase``."""
    tank = terrains.load("tank", seed=seed)
    rows, missions, surveys = [], {}, {}
    for method, min_cover, noise, phases in VARIANTS:
        base = MissionConfig.paper(
            reconstruct=ReconstructParams(noise=noise, **PAPER_MESH),
            profile=PROFILE,
            survey_pattern="paper",
        )
        if noise not in surveys:  # the same survey and mesh serve variants that share them
            surveys[noise] = observe_initial(tank, TRI_TON, base, seed=seed)
            rows.append(
                _row(seed, method, "initial", surveys[noise].report, surveys[noise].truth, None)
            )
        onsite = surveys[noise]
        planner = planners.make(
            "paper", min_cover=min_cover, enforce_limits=False, view_distance_m=VIEW_DISTANCE_M
        )
        for phase, handling in phases:
            config = dataclasses.replace(base, waypoint_handling=handling)
            clock = time.perf_counter()
            mission = run_mission(tank, planner, TRI_TON, config, seed=seed, onsite=onsite)
            wall_s = time.perf_counter() - clock
            r = mission.rounds[0]
            rows.append(_row(seed, method, phase, r.report, r.truth, mission, wall_s))
            missions[f"{method}/{phase}"] = mission
    return pd.DataFrame(rows), missions


def _row(seed, method, phase, report, truth, mission: MissionResult | None, wall_s: float = 0.0):
    paper = PAPER_TABLE_VI.get((method, phase), (float("nan"), float("nan")))
    row = {
        "seed": int(seed),
        "method": method,
        "phase": phase,
        "paper_coverage": paper[0],
        "coverage": round(report.ratio, 3),
        "paper_coverage_forward": paper[1],
        "coverage_forward": round(report.ratio_by_camera["forward"], 3),
        "coverage_truth": round(truth.ratio, 3),
        "coverage_truth_forward": round(truth.ratio_by_camera["forward"], 3),
        "faces": report.n_faces,
        "profile": PROFILE,
    }
    if mission is not None:
        r = mission.rounds[0]
        row |= {
            "waypoints": r.plan.n_waypoints,
            "forward_waypoints": sum(w.camera == "forward" for w in r.plan.waypoints),
            "waypoints_adjusted": r.waypoints_adjusted,
            "length_m": round(r.cost.length_m, 2),
            "turn_deg": round(float(np.degrees(r.cost.turn_rad)), 1),
            "duration_s": round(r.cost.duration_s, 1),
            "duration_flown_s": round(r.duration_flown_s, 1),
            "collided": r.collided,
            "calc_time_s": round(r.calc_time_s, 2),
            "wall_s": round(wall_s, 2),
        }
    return row


def measure_tables(missions: dict[str, MissionResult], seed: int = 0) -> pd.DataFrame:
    """Tables III/IV measured from the original variant's survey cloud (before and after its
    denoising), with each route's registration error there: one row per parameter."""
    mission = missions["original/re-observation"]
    table = tank_tables(mission.survey.points, mission.config.reconstruct)
    table.insert(0, "seed", int(seed))
    table["paper_before"] = [PAPER_TABLES_III_IV[p][0] for p in table["parameter"]]
    table["paper_after"] = [PAPER_TABLES_III_IV[p][1] for p in table["parameter"]]
    reg = route_registration(mission)
    for k in ("dx_2_1", "dx_2_3", "dy_3_1"):
        table[f"{k}_cm"] = round(100 * reg[k], 1)
    thinned, _ = voxel_thin(mission.survey.points, mission.config.reconstruct.thin)
    kept = remove_noise(thinned, mission.config.reconstruct.noise)[1]
    table["denoising_kept"] = round(float(kept.mean()), 3)
    return table


def route_registration(mission: MissionResult) -> dict[str, float]:
    """How far each survey route's points on the targets are shifted by its navigation error
    (estimate minus truth at the times they were measured), and the differences between the
    routes (the paper's routes 1, 2, 3 are tracks 0, 1, 2), metres.

    ``dx_2_1`` and ``dx_2_3``: route 2 (which alone sees target 1's inclined face) against
    routes 1 and 3 (which see target 2's front wall) along x: the gap is measured short by
    about that; ``dy_3_1``: route 3 (target 1's +y side wall) against route 1 (its -y side
    wall) across the tank: ``a`` is measured long by about that.
    """
    log = mission.survey
    flight = log.flight
    t = flight.trajectory[:, 0]
    err = flight.estimate[:, 1:3] - flight.trajectory[:, 1:3]
    p = log.points
    near = (
        (p[:, 0] > 4.5)
        & (p[:, 0] < 7.5)
        & (np.abs(p[:, 1]) < 1.5)
        & (p[:, 2] > -4.9)
        & ~log.point_is_outlier
    )
    shift = []
    for k in range(3):
        when = log.point_time_s[near & (log.point_track == k)]
        if when.size == 0:
            shift.append(np.full(2, np.nan))
            continue
        shift.append(
            np.array([np.interp(when, t, err[:, 0]).mean(), np.interp(when, t, err[:, 1]).mean()])
        )
    return {
        "dx_2_1": float(shift[1][0] - shift[0][0]),
        "dx_2_3": float(shift[1][0] - shift[2][0]),
        "dy_3_1": float(shift[2][1] - shift[0][1]),
    }


def diagnostics(missions: dict[str, MissionResult]) -> dict[str, float]:
    """The numbers behind the remaining differences, from one seed's missions: the believed
    mesh (how much of it the downward camera cannot cover, face sizes), what the survey left
    uncovered, what the plans hold, and what clipping to the limits moves and loses."""
    m = missions["original/re-observation"]
    mesh, criteria = m.mesh, m.config.judging
    area = mesh.areas
    steep = mesh.normals[:, 2] < criteria.s_min  # [d]: no downward view covers these
    uncovered = ~m.initial.covered
    out = {
        "mesh_area_m2": float(mesh.area),
        "steep_share": float(area[steep].sum() / mesh.area),
        "face_flat_m2": float(area[~steep].mean()),
        "face_steep_m2": float(area[steep].mean()) if steep.any() else float("nan"),
        "uncovered_flat": float(area[uncovered & ~steep].sum() / mesh.area),
        "uncovered_steep": float(area[uncovered & steep].sum() / mesh.area),
    }
    tank = terrains.load("tank", seed=m.seed)
    cameras = {c.name: c for c in TRI_TON.cameras}
    for key, label in (("original/re-observation", "m15"), ("screening/re-observation", "m6")):
        plan = missions[key].plan
        by_camera = {"forward": [], "downward": []}
        for w in plan.waypoints:
            by_camera[w.camera].append(len(w.faces))
        out[f"{label}_waypoints"] = plan.n_waypoints
        out[f"{label}_forward"] = len(by_camera["forward"])
        for cam, counts in by_camera.items():
            out[f"{label}_faces_per_{cam}"] = float(np.mean(counts)) if counts else float("nan")
        if plan.is_empty:
            continue
        poses = plan.poses
        clipped = clip_waypoints(tank, tank.limits(TRI_TON), poses)
        moved = np.linalg.norm(clipped[:, :3] - poses[:, :3], axis=1)
        out[f"{label}_moved"] = int((moved > 0.01).sum())
        out[f"{label}_moved_max_m"] = float(moved.max())
        # what the way points' own images cover of the uncovered area, at the computed and at
        # the clipped poses (exact poses: the clipping alone)
        for name, ps in (("computed", poses), ("clipped", clipped)):
            seen = np.zeros(mesh.n_faces, bool)
            for w, pose in zip(plan.waypoints, ps, strict=True):
                seen[visibility(mesh, pose[None], cameras[w.camera], criteria).indices] = True
            out[f"{label}_new_{name}"] = float(area[seen & uncovered].sum() / mesh.area)
        fwd = np.array([w.camera == "forward" for w in plan.waypoints])
        if fwd.any():
            altitude = tank.altitude(poses[fwd, :3])
            out[f"{label}_forward_altitude_min_m"] = float(np.nanmin(altitude))
            out[f"{label}_forward_below_1m"] = int((altitude < 1.0).sum())
            out[f"{label}_forward_abs_y_max_m"] = float(np.abs(poses[fwd, 1]).max())
    return out


#: A mesh five times coarser than :data:`PAPER_MESH` before its long edges are split (300
#: faces, the rim free to move): the decimation the paper's splitting step suggests, if its
#: faces came out too large for one image.
COARSE_MESH = {
    "decimate": DecimateParams(target_faces=300, preserve_border=False),
    "max_edge_m": PAPER_MESH["max_edge_m"],
}

#: The counterfactual worlds of :func:`counterfactuals`: (label, survey pattern, profile
#: changes, mesh). ``strips``: the survey spaced by what criterion [c] credits, so no floor
#: strip is left between the routes; ``smooth``: the laser ranges and depths without noise (a
#: perfectly smooth floor, as a smoothing denoiser would leave it); ``coarse``: the mesh
#: decimated to :data:`COARSE_MESH`.
COUNTERFACTUALS = (
    ("strips", "credited", {}, PAPER_MESH),
    ("smooth", "paper", {"range_sigma_m": 0.0, "depth_sigma_m": 0.0}, PAPER_MESH),
    ("coarse", "paper", {}, COARSE_MESH),
)


def counterfactuals(seed: int) -> dict[str, float]:
    """The original variant (M = 15, tight denoising) in worlds other than the paper's, to
    measure what the floor strips, the floor's roughness and the mesh's resolution do to the
    plan: per world, the plan's way points and forward ones, the uncovered floor after the
    survey, the faces and the mean flat and steep face areas, and the re-observation's
    coverage."""
    tank = terrains.load("tank", seed=seed)
    out: dict[str, float] = {}
    for label, pattern, changes, mesh_params in COUNTERFACTUALS:
        config = MissionConfig.paper(
            reconstruct=ReconstructParams(noise=TIGHT_NOISE, **mesh_params),
            profile=error_profile(PROFILE).replace(**changes),
            survey_pattern=pattern,
            waypoint_handling="ignore_limits",
        )
        planner = planners.make(
            "paper", min_cover=15, enforce_limits=False, view_distance_m=VIEW_DISTANCE_M
        )
        mission = run_mission(tank, planner, TRI_TON, config, seed=seed)
        mesh, plan = mission.mesh, mission.plan
        steep = mesh.normals[:, 2] < config.judging.s_min
        uncovered = ~mission.initial.covered
        out |= {
            f"{label}_waypoints": plan.n_waypoints,
            f"{label}_forward": sum(w.camera == "forward" for w in plan.waypoints),
            f"{label}_uncovered_flat": float(mesh.areas[uncovered & ~steep].sum() / mesh.area),
            f"{label}_faces": mesh.n_faces,
            f"{label}_face_flat_m2": float(mesh.areas[~steep].mean()),
            f"{label}_face_steep_m2": float(mesh.areas[steep].mean()),
            f"{label}_coverage": float(mission.rounds[0].report.ratio),
        }
    return out


def run_seeds(
    seeds: tuple[int, ...] = SEEDS,
) -> tuple[pd.DataFrame, dict[str, MissionResult], pd.DataFrame, pd.DataFrame]:
    """Every variant for every seed. Returns the Table VI rows (all seeds), the first seed's
    missions (for the figures), the Tables III/IV rows (all seeds) and the diagnostics (one
    row per seed)."""
    tables, tanks, diags, first = [], [], [], None
    for seed in seeds:
        table, missions = run(seed)
        tables.append(table)
        tanks.append(measure_tables(missions, seed))
        diags.append({"seed": seed} | diagnostics(missions) | counterfactuals(seed))
        first = missions if first is None else first
    return (
        pd.concat(tables, ignore_index=True),
        first,
        pd.concat(tanks, ignore_index=True),
        (pd.DataFrame(diags)),
    )


def write(
    table: pd.DataFrame,
    missions: dict[str, MissionResult],
    out: Path = OUT,
    tanks: pd.DataFrame | None = None,
    diags: pd.DataFrame | None = None,
) -> None:
    """Write ``table.csv``, ``tank_tables.csv``, ``diagnostics.csv``, ``table.md`` and the
    figures. Without ``tanks`` and ``diags`` (e.g. the demo's one seed), they are computed from
    ``missions``."""
    from replan.plot import save_coverage_figure, save_plan_figure

    seed = int(table["seed"].iloc[0]) if "seed" in table else 0
    if tanks is None:
        tanks = measure_tables(missions, seed)
    if diags is None:
        diags = pd.DataFrame([{"seed": seed} | diagnostics(missions)])
    for name, frame in (("table", table), ("tank_tables", tanks), ("diagnostics", diags)):
        with atomic_write(out / f"{name}.csv") as tmp:
            frame.to_csv(tmp, index=False)
    write_text(out / "table.md", report(table, tanks, diags))
    first = missions["original/re-observation"]
    save_coverage_figure(
        first.mesh,
        first.initial,
        out / "fig19_initial_coverage.png",
        title="after the initial survey (Fig. 19)",
    )
    save_coverage_figure(
        first.mesh,
        first.rounds[0].report,
        out / "fig22_reobservation.png",
        title="after re-observation, clipped way points (Fig. 22)",
    )
    save_plan_figure(
        first.mesh,
        first.plan,
        first.rounds[0].flown_poses,
        out / "fig20_waypoints.png",
        title="computed (blue) and clipped (red) way points (Fig. 20)",
    )


def _pm(values: pd.Series, digits: int) -> str:
    v = values.dropna().to_numpy(dtype=float)
    if v.size == 0:
        return "-"
    if v.size == 1:
        return f"{v[0]:.{digits}f}"
    return f"{v.mean():.{digits}f} ± {v.std(ddof=1):.{digits}f}"


def _paper(value: float, digits: int) -> str:
    return "-" if np.isnan(value) else f"{value:.{digits}f}"


def _md_table(header: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return lines + ["| " + " | ".join(r) + " |" for r in rows]


def report(table: pd.DataFrame, tanks: pd.DataFrame, diags: pd.DataFrame) -> str:
    """``table.md``: Tables VI and III/IV beside the paper's (mean ± sd over the seeds), the
    diagnostics, and each remaining difference with its cause in numbers."""
    seeds = sorted(table["seed"].unique()) if "seed" in table else [0]
    n = len(seeds)
    lines = [
        "# The paper's tank experiment (Tables III, IV, VI)",
        "",
        f"`python -m experiments.paper_tank --seeds {' '.join(map(str, seeds))}`: profile "
        f"`{PROFILE}`, planner `paper` (enforce_limits=False, D = {VIEW_DISTANCE_M} m), mesh "
        f"{PAPER_MESH['decimate'].target_faces} faces / edges <= {PAPER_MESH['max_edge_m']} m, "
        f"tight denoising {TIGHT_NOISE}. Mean ± sd over {n} seed(s); one row per seed in "
        "`table.csv`, `tank_tables.csv`, `diagnostics.csv`.",
        "",
        "## Table VI: coverage ratio",
        "",
    ]
    rows = []
    for (method, phase), g in table.groupby(["method", "phase"], sort=False):
        paper = PAPER_TABLE_VI[(method, phase)]
        rows.append(
            [
                method,
                phase,
                _paper(paper[0], 2),
                _pm(g["coverage"], 3),
                _paper(paper[1], 2),
                _pm(g["coverage_forward"], 3),
                _pm(g["coverage_truth"], 3),
                _pm(g["waypoints"], 1) if "waypoints" in g else "",
                _pm(g["forward_waypoints"], 1) if "forward_waypoints" in g else "",
                _pm(g["waypoints_adjusted"], 1) if "waypoints_adjusted" in g else "",
            ]
        )
    lines += _md_table(
        [
            "method",
            "phase",
            "paper",
            "ours",
            "paper forward",
            "ours forward",
            "ours on the truth",
            "way points",
            "forward way points",
            "moved by clipping",
        ],
        rows,
    )
    lines += ["", "## Tables III and IV: the tank measured from the survey cloud", ""]
    rows = []
    for parameter, g in tanks.groupby("parameter", sort=False):
        first = g.iloc[0]
        digits = 1
        nan_after = int(g["after_denoising"].isna().sum())
        rows.append(
            [
                f"{parameter} [{first['unit']}]",
                f"{first['ground_truth']:.0f}",
                _paper(first["paper_before"], 0),
                _pm(g["before_denoising"], digits),
                _paper(first["paper_after"], 0),
                _pm(g["after_denoising"], digits) + (f" ({nan_after} NaN)" if nan_after else ""),
                f"{int(g['points_after'].min())}",
            ]
        )
    lines += _md_table(
        [
            "parameter",
            "ground truth",
            "paper III (before)",
            "ours before denoising",
            "paper IV (after)",
            "ours after denoising",
            "fewest points after",
        ],
        rows,
    )
    per_seed = tanks.pivot(index="seed", columns="parameter", values="before_denoising")
    reg = tanks.groupby("seed")[["dx_2_1_cm", "dx_2_3_cm", "dy_3_1_cm", "denoising_kept"]].first()
    lines += [
        "",
        "Per seed, before denoising (cm, deg), and the routes' registration on the targets (cm; "
        "routes 1, 2, 3 in flying order, Fig. 15's pink, blue, yellow):",
        "",
    ]
    short = {
        "length of the target (a)": "a",
        "length of the target (b)": "b",
        "length of the target (c)": "c",
        "theta": "theta",
        "gap between target 1 and 2": "gap",
        "vertical distance from floor": "floor",
    }
    rows = []
    for s in per_seed.index:
        rows.append(
            [str(s)]
            + [f"{per_seed.loc[s, p]:.1f}" for p in short]
            + [f"{reg.loc[s, k]:+.1f}" for k in ("dx_2_1_cm", "dx_2_3_cm", "dy_3_1_cm")]
            + [f"{reg.loc[s, 'denoising_kept']:.2f}"]
        )
    lines += _md_table(
        ["seed"]
        + list(short.values())
        + ["dx route 2 - 1", "dx route 2 - 3", "dy route 3 - 1", "kept by the denoising"],
        rows,
    )
    lines += ["", "## Remaining differences and their causes", ""]
    lines += _differences(table, tanks, diags)
    return "\n".join(lines) + "\n"


def _rise_m(view_distance_m: float) -> float:
    """Eq. 3: how far a forward view stands above its face, D sin(13.2 deg), metres."""
    return float(view_distance_m * np.sin(FORWARD_DEPRESSION_RAD))


def _raised_tilt_deg() -> float:
    """How far off the image centre a forward view of a face at the floor's foot moves when
    clipping raises it from D sin(13.2 deg) to the 1 m altitude limit, degrees."""
    up = max(TRI_TON.altitude_min_m, _rise_m(VIEW_DISTANCE_M))
    across = VIEW_DISTANCE_M * np.cos(FORWARD_DEPRESSION_RAD)
    return float(np.degrees(np.arctan2(up, across) - FORWARD_DEPRESSION_RAD))


#: The depth of Table V's deepest way point (way point 5), metres.
_TABLE_V_DEEPEST_M = max(depth for _, _, depth, _ in PAPER_TABLE_V)


def _table_v_below_floor_m() -> float:
    """How far under the floor eq. 3 puts the face of Table V's deepest way point at
    :data:`VIEW_DISTANCE_M`, metres."""
    return _TABLE_V_DEEPEST_M + _rise_m(VIEW_DISTANCE_M) + TANK_SPEC.floor_z_m


def _table_v_max_view_distance_m() -> float:
    """The largest D at which eq. 3 keeps the faces of every Table V way point at or above the
    floor, metres."""
    return (-TANK_SPEC.floor_z_m - _TABLE_V_DEEPEST_M) / _rise_m(1.0)


def _mean(frame: pd.DataFrame, column: str) -> float:
    return float(frame[column].mean()) if column in frame else float("nan")


def _differences(table: pd.DataFrame, tanks: pd.DataFrame, diags: pd.DataFrame) -> list[str]:
    """Each remaining difference from the paper, with its cause in this run's numbers."""

    def cov(method: str, phase: str, column: str = "coverage") -> float:
        g = table[(table["method"] == method) & (table["phase"] == phase)]
        return float(g[column].mean())

    def tank(parameter: str, column: str) -> pd.Series:
        return tanks.loc[tanks["parameter"] == parameter, column]

    d = diags
    err = {p: tank(p, "before_denoising") - tank(p, "ground_truth") for p in PAPER_TABLES_III_IV}
    gap_err, a_err = err["gap between target 1 and 2"], err["length of the target (a)"]
    out = [
        "**Table VI, initial coverage and its forward share.** Ours "
        f"{cov('original', 'initial'):.3f} (paper 0.73), forward "
        f"{cov('original', 'initial', 'coverage_forward'):.3f} (0.06). Faces the downward camera "
        f"cannot cover ([d]: normal more than 45 deg from vertical) are "
        f"{_mean(d, 'steep_share'):.1%} of our believed mesh "
        f"({_mean(d, 'mesh_area_m2'):.0f} m^2): the walls of the two targets as TankSpec "
        "reconstructs them (Figs. 8-9 are not in the text) on the whole 12 m x 6.8 m tank. The "
        "paper's forward camera alone covered 0.24 of its mesh (screening row), so at least "
        "24 % of the paper's mesh was wall: a smaller meshed area around the targets, or larger "
        "targets, than ours. Cause outside this experiment: the terrain (TankSpec, "
        "replan/benchmark_terrains.py) and the survey's extent (replan/survey.py `lawnmower` "
        "covers the terrain's whole bounds).",
        "",
        "**Few forward way points.** With M = 15 our plans hold "
        f"{_mean(d, 'm15_waypoints'):.1f} way points of which {_mean(d, 'm15_forward'):.1f} "
        "forward (the paper's 6 were all forward views of the target walls). After the survey "
        f"{_mean(d, 'uncovered_flat'):.3f} of the mesh is uncovered floor (the strips between and "
        "outside the routes that criterion [c] does not credit: 1.52 m of the camera's 2.6 m "
        "across the track) and "
        f"{_mean(d, 'uncovered_steep'):.3f} uncovered wall. The paper's rule takes the downward "
        "camera first, and Algorithm 1 keeps a view while it covers more than M faces: a "
        "downward view of those floor strips covers "
        f"{_mean(d, 'm15_faces_per_downward'):.0f} new faces on average, a forward view of a wall "
        f"{_mean(d, 'm15_faces_per_forward'):.0f}, both above M = 15, since our floor faces are "
        f"no larger than our wall faces ({_mean(d, 'face_flat_m2'):.3f} against "
        f"{_mean(d, 'face_steep_m2'):.3f} m^2 on average: QEM's 1500 faces spread about evenly "
        "over the 82 m^2). The paper's plan, all forward views, and its downward coverage "
        "staying at 0.67-0.66 from survey to re-observation, say that its floor views fell "
        "under M = 15 while its wall views did not: its floor faces were several times larger "
        "than its wall faces, or its uncovered floor was elsewhere (e.g. outside the mesh). "
        "Neither is in the text. Three other worlds measure both (`counterfactuals`, same "
        "seeds, M = 15): with the routes spaced by what [c] credits (5 tracks, no floor "
        "strips) the uncovered floor falls to "
        f"{_mean(d, 'strips_uncovered_flat'):.3f} and the plan to "
        f"{_mean(d, 'strips_waypoints'):.1f} way points, {_mean(d, 'strips_forward'):.1f} "
        f"forward (coverage {_mean(d, 'strips_coverage'):.3f}): the strips are where our "
        "downward way points come from, but forward views stay as few as with the strips. "
        "With the floor perfectly smooth (no range or depth "
        "noise, as a smoothing denoiser such as Sun et al.'s would leave it) QEM still does not "
        f"collapse the floor: flat faces {_mean(d, 'smooth_face_flat_m2'):.3f} against steep "
        f"{_mean(d, 'smooth_face_steep_m2'):.3f} m^2 (the 2.5-D Delaunay mesh keeps its "
        "borders and holes finely divided), "
        f"{_mean(d, 'smooth_waypoints'):.1f} way points, {_mean(d, 'smooth_forward'):.1f} "
        "forward. Decimated five times harder (`COARSE_MESH`: 300 faces with the rim free, "
        "then split at 1 m, as the paper's splitting step suggests if its faces came out larger "
        f"than an image: {_mean(d, 'coarse_faces'):.0f} faces), the walls coarsen with the "
        f"floor (flat {_mean(d, 'coarse_face_flat_m2'):.3f} against steep "
        f"{_mean(d, 'coarse_face_steep_m2'):.3f} m^2) and M = 15 turns away the wall views with "
        f"the floor ones: {_mean(d, 'coarse_waypoints'):.1f} way points, "
        f"{_mean(d, 'coarse_forward'):.1f} forward (coverage {_mean(d, 'coarse_coverage'):.3f}). "
        "So neither the survey's strips, the floor's roughness nor the mesh's resolution gives "
        "the paper's all-forward plan; the scene (target sizes and the meshed area, Figs. "
        "7-9) is the part of the paper this reproduction cannot recover from the text.",
        "",
        "**Re-observation (clipped) equals simulation.** Ours "
        f"{cov('original', 're-observation'):.3f} and {cov('original', 'simulation'):.3f} "
        "(paper 0.82 and 0.88). `enforce_limits=False` does let way points out, but not far: "
        f"clipping moves {_mean(d, 'm15_moved'):.1f} of them, by at most "
        f"{_mean(d, 'm15_moved_max_m'):.2f} m, and the way points' own images at exact poses "
        f"cover {_mean(d, 'm15_new_computed'):.3f} of the mesh newly when computed and "
        f"{_mean(d, 'm15_new_clipped'):.3f} when clipped. The paper's way points were all "
        "forward views at 0.45-0.95 m altitude (Table V: depth 4.0-4.5 m over a 4.95 m floor), "
        "all six below the 1.0 m limit, four on the y limit. Their depths and D do not agree: "
        f"by eq. 3 a forward view stands D sin(13.2 deg) above its face, so at D = "
        f"{VIEW_DISTANCE_M} m (what Table V's y column implies) way point 5's face would lie "
        f"{_table_v_below_floor_m():.2f} m under the floor; the depth column holds for D <= "
        f"{_table_v_max_view_distance_m():.2f} m. Ours are mostly downward views at "
        f"D = {VIEW_DISTANCE_M} m altitude, inside the limits, and our forward views stand "
        f"D sin(13.2 deg) = {_rise_m(VIEW_DISTANCE_M):.2f} m above their "
        "face, so only those of faces lower than "
        f"{TRI_TON.altitude_min_m - _rise_m(VIEW_DISTANCE_M):.2f} m fall under the 1 m limit "
        f"({_mean(d, 'm15_forward_below_1m'):.1f} a plan; lowest forward way point "
        f"{_mean(d, 'm15_forward_altitude_min_m'):.2f} m up). Raised to 1 m, such a view tilts "
        f"its face at most {_raised_tilt_deg():.0f} deg off the image centre, inside [c]'s "
        "+-25 deg (h_max = 0.47): the face stays covered. So the paper's loss ('cannot cover the "
        "lower part of the targets') is not reproduced; its mechanism (a view cut lower than "
        "[c] allows, or the real vehicle's pitch) is not in the text, and the computed D and "
        "the survey's uncovered set, not the clipping, decide our plans. The hull plays no part "
        "at the view points (it is checked only on the legs; D' = 2.4 m leaves 1.7 m between "
        "the nose and the wall).",
        "",
        "**Screening: M = 6 against M = 15.** Ours "
        f"{cov('screening', 're-observation'):.3f} against "
        f"{cov('original', 're-observation'):.3f} (paper 0.92 against 0.82): M = 6 adds "
        f"{_mean(d, 'm6_waypoints') - _mean(d, 'm15_waypoints'):.1f} way points "
        f"({_mean(d, 'm6_forward'):.1f} forward), mostly more floor views, for the reason above.",
        "",
        "**Denoising rows.** Good denoising: initial "
        f"{cov('denoising', 'initial'):.3f} against {cov('original', 'initial'):.3f} for the "
        f"tight one, re-observation {cov('denoising', 're-observation'):.3f} against "
        f"{cov('original', 're-observation'):.3f} (paper 0.70 < 0.73 and 0.85 > 0.82): the "
        "paper's direction. The tight denoising keeps "
        f"{tanks['denoising_kept'].mean():.0%} of the thinned cloud (walls partly removed), "
        "so fewer uncovered wall faces remain to lower the initial ratio; the margins are "
        "smaller than the paper's because walls are a smaller share of our mesh (above).",
        "",
        "**Table III (before denoising).** Gap: "
        f"{_pm(tank('gap between target 1 and 2', 'before_denoising'), 1)} cm (paper 19 for "
        "31). Target 1's end is seen only from route 2 and target 2's front wall only from "
        "routes 1 and 3, so measured gap = true gap - dx(route 2 - route k), k the route whose "
        "sheet of that wall the fit took (the better-seen): dx(route 2 - 1) "
        f"{_pm(tanks.groupby('seed')['dx_2_1_cm'].first(), 1)} cm, dx(route 2 - 3) "
        f"{_pm(tanks.groupby('seed')['dx_2_3_cm'].first(), 1)} cm. a: "
        f"{_pm(tank('length of the target (a)', 'before_denoising'), 1)} cm (paper 204): its "
        "two side walls are seen from routes 1 and 3 only, so measured a = true a + dy(route "
        f"3 - 1), {_pm(tanks.groupby('seed')['dy_3_1_cm'].first(), 1)} cm. The tank profile's "
        "random walk "
        "(0.03 m/sqrt(m), set from Table III's gap) gives these two offsets similar spreads "
        "(about 0.11 m for dx at ~12 m of path apart, 0.15 m for dy at ~25 m), while the paper "
        "saw -12 cm on the gap and -1 cm on a: an error along the direction of travel, which "
        "reverses between route 2 and routes 1, 3, fits both, e.g. each profile logged with the "
        "pose 0.6 s old (2 x 0.1 m/s x 0.6 s = 12 cm, a unchanged; Table II's terrain cycle is "
        "1 s). ErrorProfile has no such timing term (replan/errors.py): outside this "
        "experiment. c and theta: "
        f"{_pm(tank('length of the target (c)', 'before_denoising'), 1)} cm and "
        f"{_pm(tank('theta', 'before_denoising'), 1)} deg (paper 97 and 62): the inclined face "
        "is seen only from route 2, by its two lasers some 25 s apart; the walk between those "
        "times (0.03 m/sqrt(m) over ~2.5 m: ~5 cm) makes two sheets and tilts each, and the foot "
        "is where the face's points end (the low back wall is in target 2's shadow). b: "
        f"{_pm(tank('length of the target (b)', 'before_denoising'), 1)} cm (99). Floor: "
        f"{_pm(tank('vertical distance from floor', 'before_denoising'), 1)} cm (492): the "
        "profile's depth noise is white (1 cm a sample) and averages out over the floor's "
        "returns; the paper's 3 cm is an offset (a pressure-sensor or water-density error), "
        "which ErrorProfile cannot express (outside this experiment).",
        "",
        "**Table IV (after the tight denoising).** The paper lost the inclined face (c, theta "
        "'-') and kept the gap (31). Ours: c "
        f"{_pm(tank('length of the target (c)', 'after_denoising'), 1)} cm, theta "
        f"{_pm(tank('theta', 'after_denoising'), 1)} deg, gap "
        f"{_pm(tank('gap between target 1 and 2', 'after_denoising'), 1)} cm, a "
        f"{_pm(tank('length of the target (a)', 'after_denoising'), 1)} cm; a row is NaN only "
        "when its features kept fewer than 20 profile points (the 'fewest points after' "
        "column). In our simulation the inclined face faces route 2's lasers and is sampled "
        "as densely as the front wall, so a density filter removes the side walls and the "
        "walls by the gap before it; the denoising that removed the paper's inclined face "
        "(probably weak, oblique returns) is not modelled.",
        "",
        "Per seed, the errors of Table III's registration-bound rows: "
        + ", ".join(
            f"seed {s}: gap {g:+.1f} cm, a {e:+.1f} cm"
            for s, g, e in zip(tanks["seed"].unique(), gap_err, a_err, strict=True)
        )
        + ".",
    ]
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=seed_arg("seeds"), nargs="+", default=list(SEEDS))
    parser.add_argument(
        "--seed", type=seed_arg(), default=None, help="one seed (overrides --seeds)"
    )
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    seeds = (args.seed,) if args.seed is not None else tuple(args.seeds)
    table, missions, tanks, diags = run_seeds(seeds)
    write(table, missions, args.out, tanks, diags)
    with pd.option_context("display.width", 200, "display.max_columns", 30):
        print(table.to_string(index=False))
    print(f"\nwrote {args.out}/table.md, table.csv, tank_tables.csv, diagnostics.csv and figures")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
