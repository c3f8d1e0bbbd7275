"""The calculation phase on a real survey's logs: mesh from the point cloud, coverage of the
logged images, the re-observation plan, and the files an operator and an autopilot take.

:func:`plan_from_logs` does what :func:`replan.mission.run_mission` does after the survey
(phase ②): :func:`replan.reconstruct.reconstruct_mesh` with the config's parameters,
:func:`replan.coverage.evaluate` with its judging criteria, a
:class:`replan.planning.PlanningProblem` built the same way, and the planner. Given the same
points, images, start, limits and seed it plans exactly the same plan.
:func:`write_outputs` writes the plan (CSV and a QGroundControl WPL mission,
:mod:`replan.autopilot`), the coverage report (JSON) and figures.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from replan.atomic import write_text
from replan.autopilot import (
    LocalFrame,
    cola2_steps,
    mission_items,
    write_cola2_mission,
    write_qgc_plan,
    write_qgc_wpl,
    write_waypoints_csv,
)
from replan.autopilot import mission_formats as mission_formats_checked
from replan.cost import PlanCost, plan_cost
from replan.coverage import CoverageReport, evaluate
from replan.images import Image
from replan.mesh import Mesh
from replan.mission import MissionConfig, mission_clearance, predicted_sigma
from replan.navigation import NavFilter
from replan.planning import Plan, Planner, PlanningProblem
from replan.reconstruct import reconstruct_mesh
from replan.vehicle import Limits, Vehicle

__all__ = [
    "OnsiteResult",
    "plan_from_logs",
    "write_outputs",
    "check_poses_near_cloud",
    "scene_of",
]


@dataclass(frozen=True, eq=False)
class OnsiteResult:
    """What the calculation phase made of a survey's logs.

    Attributes
    ----------
    points : (P, 3) float64
        The point cloud, metres.
    mesh : Mesh
        The mesh reconstructed from it (what the vehicle believes).
    images : tuple of Image
        The logged images, in time order.
    report : CoverageReport
        Coverage of ``mesh`` by ``images``.
    problem : PlanningProblem
    plan : Plan
    predicted : CoverageReport
        Coverage predicted after the plan is flown: ``images`` and, at each way point, one
        image per camera of the vehicle from the planned pose, hovering. The images the flight
        also takes along its legs are not counted, and the flight's errors are not simulated:
        what flying the plan exactly over the believed mesh adds at its way points.
    cost : PlanCost
        :func:`replan.cost.plan_cost` of the plan.
    stage_times_s : dict of str to float
        Wall-clock seconds of ``reconstruct``, ``evaluate`` and ``plan``.
    config : MissionConfig
    """

    points: np.ndarray
    mesh: Mesh
    images: tuple[Image, ...]
    report: CoverageReport
    problem: PlanningProblem
    plan: Plan
    predicted: CoverageReport
    cost: PlanCost
    stage_times_s: dict[str, float] = field(default_factory=dict)
    config: MissionConfig = field(default_factory=MissionConfig)

    @property
    def calc_time_s(self) -> float:
        """The calculation phase's wall-clock time."""
        return float(sum(self.stage_times_s.values()))

    def summary(self) -> str:
        """Two lines for people: the coverage before and predicted after, and the plan."""
        return (
            f"logged: {self.report.summary()}\n"
            f"planned: {self.plan.summary()}; {self.cost.length_m:.1f} m, "
            f"{self.cost.duration_s:.0f} s; predicted coverage {self.predicted.ratio:.3f}"
        )

    def coverage_record(self) -> dict:
        """The coverage report as plain data (what ``coverage.json`` holds)."""
        areas = self.mesh.areas
        total = float(areas.sum())
        lim = self.problem.limits

        def phase(report: CoverageReport) -> dict:
            return {
                "ratio": float(report.ratio),
                "ratio_by_camera": {k: float(v) for k, v in report.ratio_by_camera.items()},
                "covered_faces": report.n_covered,
                "uncovered_faces": int(report.uncovered.shape[0]),
                "covered_area_m2": float(areas[report.covered].sum()),
                "covered_area_by_camera_m2": {
                    name: float(areas[report.camera == k].sum())
                    for k, name in enumerate(report.camera_names)
                },
                "images": len(report.images),
                "images_used": int(report.n_images_used),
            }

        return {
            "mesh": {"faces": self.mesh.n_faces, "area_m2": total, "points": len(self.points)},
            "before": phase(self.report),
            "predicted_after": phase(self.predicted)
            | {
                "assumes": "the logged images and, at each way point, one image per camera "
                "from the planned pose; images along the legs and the flight's errors are "
                "not counted"
            },
            "plan": {
                "planner": self.plan.planner,
                "status": self.plan.status,
                "waypoints": self.plan.n_waypoints,
                "length_m": self.cost.length_m,
                "turn_rad": self.cost.turn_rad,
                "cost_m": self.cost.cost,
                "duration_s": self.cost.duration_s,
                "min_clearance_m": _finite_or_none(self.plan.min_clearance_m),
                "notes": list(self.plan.notes),
                "start": [float(v) for v in self.plan.start],
            },
            "limits": {
                "x_m": [lim.x_min_m, lim.x_max_m],
                "y_m": [lim.y_min_m, lim.y_max_m],
                "altitude_m": [lim.altitude_min_m, lim.altitude_max_m],
            },
            "profile": self.config.profile.name,
            "clearance_m": self.problem.clearance_m,
            "stage_times_s": dict(self.stage_times_s),
        }


def _finite_or_none(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None


def check_poses_near_cloud(
    points: np.ndarray, images: list[Image], reach_m: float, units: str = "m"
) -> np.ndarray:
    """Check that the poses and the cloud are in one frame and one unit: some image must lie
    within ``reach_m`` (the criteria's ``d_max_m``: farther, an image covers nothing) of a
    point of the cloud; and if fewer than half do, reading the cloud in another length unit
    must not bring half of them, and twice as many, within reach.

    Parameters
    ----------
    points : (P, 3) float64
        The cloud, metres, as read in ``units`` (:data:`replan.logs.UNITS`).
    images : list of Image
    reach_m : float
    units : str
        The unit the cloud was read in: the hint names the unit the file looks like it is in.

    Returns
    -------
    (len(images),) float64
        Each image's distance from the nearest point of the cloud, metres.

    Raises
    ------
    ValueError
        Naming the nearest distance, both extents and, where reading the cloud in another
        unit of :data:`replan.logs.UNITS` would bring more poses within reach (the most), that
        unit.
    """
    from replan.logs import UNITS

    p = np.asarray(points, np.float64)
    at = np.stack([im.pose[:3] for im in images])
    distance = cKDTree(p).query(at)[0]
    positions, first = np.unique(at, axis=0, return_index=True)
    near = int((distance[first] <= reach_m).sum())
    if 2 * near >= len(positions):
        return distance
    best, best_near = None, near
    for unit in UNITS:
        if unit != units:
            scaled = p * (UNITS[unit] / UNITS[units])
            n = int((cKDTree(scaled).query(positions)[0] <= reach_m).sum())
            best, best_near = (unit, n) if n > best_near else (best, best_near)
    if near and (best is None or 2 * best_near < len(positions) or best_near < 2 * near):
        return distance
    hint = ""
    if best is not None:
        hint = (
            f"; the cloud looks like it is in {best}: read in {best}, {best_near} of them are "
            f"within reach (units={best!r}; replan plan --units {best})"
        )

    def box(q: np.ndarray) -> str:
        lo, hi = q.min(axis=0), q.max(axis=0)
        return ", ".join(f"{a} [{lo[k]:.4g}, {hi[k]:.4g}]" for k, a in enumerate("xyz"))

    which = f"only {near} of the {len(positions)} logged positions are" if near else None
    which = which or f"none of the {len(positions)} logged positions is"
    raise ValueError(
        f"{which} within {reach_m:g} m (the criteria's d_max_m) of the point cloud read in "
        f"{units!r}; the nearest is {float(distance.min()):.4g} m away. The cloud spans "
        f"{box(p)} m and the poses {box(positions)} m: they must be in the same local metric "
        f"frame (metres, z up){hint}"
    )


def plan_from_logs(
    points: np.ndarray,
    images: list[Image],
    vehicle: Vehicle,
    planner: Planner,
    config: MissionConfig | None = None,
    start: np.ndarray | None = None,
    limits: Limits | None = None,
    seed: int = 0,
) -> OnsiteResult:
    """The calculation phase on a survey's logs (see the module's docstring).

    Parameters
    ----------
    points : (P, 3) float64
        The laser point cloud (:func:`replan.logs.read_points`), metres, the poses' frame.
    images : list of Image
        The logged images in time order (:func:`replan.logs.read_poses`).
    vehicle : Vehicle
    planner : Planner
    config : MissionConfig, optional
        Its ``reconstruct``, judging criteria (``criteria`` with the profile's imaging
        physics), ``turn_weight_m_per_rad``, ``clearance_m`` and ``planner_time_limit_s`` are
        used; ``plan_on_truth`` must be False (logs have no ground truth).
    start : (4,) float64, optional
        Where the vehicle is when it plans; default the last logged image's pose.
    limits : Limits, optional
        Where way points may be; default the cloud's horizontal extent with the vehicle's
        altitude window (:meth:`replan.vehicle.Limits.of`).
    seed : int
        The planner's seed (a mission's first round plans with its own seed).

    Returns
    -------
    OnsiteResult

    Raises
    ------
    ValueError
        If there are no images, an image's camera is not the vehicle's, the images are not in
        time order, no image is within reach of the cloud (:func:`check_poses_near_cloud`),
        the reconstruction fails (with the cloud's point spacing, for tuning its parameters),
        or the planner's plan names a camera or a face that does not exist.
    """
    config = config or MissionConfig()
    if config.plan_on_truth:
        raise ValueError("plan_on_truth=True needs a ground truth, which a survey's logs lack")
    images = tuple(images)
    if not images:
        raise ValueError("plan_from_logs: no images; the coverage is judged from the logged ones")
    known = vehicle.camera_names
    for i, im in enumerate(images):
        if not isinstance(im, Image):
            raise ValueError(f"image {i} is a {type(im).__name__}, not an Image")
        if im.camera not in known:
            raise ValueError(
                f"image {i} is from camera {im.camera!r}, which vehicle {vehicle.name!r} does "
                f"not have; its cameras: {', '.join(known)}"
            )
        if i and im.time_s < images[i - 1].time_s:
            raise ValueError(
                f"image {i} (time {im.time_s!r} s) is earlier than image {i - 1} "
                f"({images[i - 1].time_s!r} s); images must be in time order"
            )
    p = np.asarray(points, np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] == 0:
        raise ValueError(f"points must be a non-empty (P, 3) array; got shape {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError("points hold NaN or inf (read them with replan.logs.read_points)")
    judging = config.judging
    check_poses_near_cloud(p, list(images), judging.d_max_m)

    clock = time.perf_counter()
    mesh = _reconstruct(p, config)
    stage_times = {"reconstruct": time.perf_counter() - clock}
    clock = time.perf_counter()
    report = evaluate(mesh, images, vehicle, judging)
    stage_times["evaluate"] = time.perf_counter() - clock

    if limits is None:
        lo, hi = p[:, :2].min(axis=0), p[:, :2].max(axis=0)
        limits = Limits.of((lo[0], hi[0], lo[1], hi[1]), vehicle)
    start = images[-1].pose.copy() if start is None else np.asarray(start, np.float64)
    clock = time.perf_counter()
    problem = PlanningProblem(
        mesh=mesh,
        report=report,
        vehicle=vehicle,
        start=start,
        criteria=judging,
        turn_weight_m_per_rad=config.turn_weight_m_per_rad,
        limits=limits,
        # a risk budget's clearance: the vehicle is where its log ends, on the map it just made
        clearance_m=mission_clearance(config, predicted_sigma(vehicle, config, NavFilter.start())),
        time_limit_s=config.planner_time_limit_s,
    )
    plan = planner.plan(problem, seed=seed)
    problem.check_plan(plan)
    stage_times["plan"] = time.perf_counter() - clock

    t_end = images[-1].time_s
    planned = [
        Image(camera.name, w.pose, t_end + 1.0 + k)
        for k, w in enumerate(plan.waypoints)
        for camera in vehicle.cameras
    ]
    predicted = evaluate(mesh, images + tuple(planned), vehicle, judging, previous=report)
    return OnsiteResult(
        points=p,
        mesh=mesh,
        images=images,
        report=report,
        problem=problem,
        plan=plan,
        predicted=predicted,
        cost=plan_cost(plan, problem.W, vehicle),
        stage_times_s=stage_times,
        config=config,
    )


def _reconstruct(points: np.ndarray, config: MissionConfig) -> Mesh:
    """:func:`reconstruct_mesh`; a failure says how sparse the cloud is against the params."""
    try:
        return reconstruct_mesh(points, config.reconstruct)
    except ValueError as exc:
        sample = points[:: max(1, len(points) // 20_000)]
        spacing = float(np.median(cKDTree(sample).query(sample, k=2)[0][:, 1]))
        params = config.reconstruct
        raise ValueError(
            f"the mesh could not be built from the {len(points)} points: {exc}. The cloud's "
            f"median point spacing is {spacing:.3g} m; the reconstruction's parameters are "
            f"for a dense light-section cloud (noise.radius_m={params.noise.radius_m}, "
            f"triangulate.max_edge_m={params.triangulate.max_edge_m}, "
            f"max_edge_m={params.max_edge_m}): for a sparser cloud raise them "
            "(MissionConfig.reconstruct; replan plan --reconstruct NAME=VALUE)"
        ) from exc


def write_outputs(
    folder: str | Path,
    result: OnsiteResult,
    origin_lat_lon: tuple[float, float],
    *,
    heading_of_x_deg: float = 90.0,
    surface_z_m: float = 0.0,
    hold_s: float = 2.0,
    figures: bool = True,
    mission_formats: tuple[str, ...] = ("wpl",),
) -> dict[str, Path]:
    """Write what the calculation phase made: ``waypoints.csv``
    (:func:`replan.autopilot.write_waypoints_csv`), the mission in each of ``mission_formats``
    (``wpl``: ``mission.waypoints``, QGroundControl WPL 110, :func:`replan.autopilot.write_qgc_wpl`;
    ``plan``: ``mission.plan``, QGroundControl's Plan file, :func:`replan.autopilot.write_qgc_plan`;
    ``cola2``: ``mission_cola2.xml``, COLA2's mission in depth mode,
    :func:`replan.autopilot.write_cola2_mission`), ``coverage.json``
    (:meth:`OnsiteResult.coverage_record`) and, with ``figures``, ``coverage_before.png``,
    ``coverage_after.png`` (predicted) and ``plan.png``; and, if :mod:`replan.view` provides a
    ``Scene``, ``scene.npz`` (:func:`scene_of`), which ``replan view FOLDER`` draws.

    Parameters
    ----------
    folder : str or Path
        Created if missing.
    result : OnsiteResult
    origin_lat_lon, heading_of_x_deg, surface_z_m
        Where the local frame lies (:class:`replan.autopilot.LocalFrame`).
    hold_s : float
        Seconds held at each way point for the images.
    figures : bool
    mission_formats : sequence of str
        Of :data:`replan.autopilot.MISSION_FORMATS`; written under the names ``mission``,
        ``mission_plan`` and ``mission_cola2``.

    Returns
    -------
    dict of str to Path
        What was written, by name.

    Raises
    ------
    ValueError
        For an origin out of range, a way point above the surface or a mission format that is
        not one of :data:`replan.autopilot.MISSION_FORMATS` (nothing is written then).
    """
    folder = Path(folder)
    lat_lon = tuple(origin_lat_lon)
    if len(lat_lon) != 2:
        raise ValueError(f"origin_lat_lon must be (latitude, longitude); got {origin_lat_lon!r}")
    frame = LocalFrame(lat_lon[0], lat_lon[1], heading_of_x_deg, surface_z_m)
    plan, vehicle = result.plan, result.problem.vehicle
    formats = mission_formats_checked(mission_formats)
    # the mission first: a plan it cannot express stops everything before any file is written
    mission_items(plan, frame, hold_s=hold_s, yaw_rate_dps=vehicle.yaw_rate_dps)
    motion = {"hold_s": hold_s, "yaw_rate_dps": vehicle.yaw_rate_dps}
    if "cola2" in formats:
        cola2_steps(plan, frame, speed_mps=vehicle.speed_mps, **motion)
    folder.mkdir(parents=True, exist_ok=True)
    out = {"waypoints": write_waypoints_csv(folder / "waypoints.csv", plan, frame)}
    where = {"heading_of_x_deg": heading_of_x_deg, "surface_z_m": surface_z_m, **motion}
    for name in formats:
        if name == "wpl":
            out["mission"] = write_qgc_wpl(folder / "mission.waypoints", plan, lat_lon, **where)
        elif name == "plan":
            out["mission_plan"] = write_qgc_plan(
                folder / "mission.plan", plan, lat_lon, speed_mps=vehicle.speed_mps, **where
            )
        else:
            out["mission_cola2"] = write_cola2_mission(
                folder / "mission_cola2.xml", plan, lat_lon, speed_mps=vehicle.speed_mps, **where
            )
    record = result.coverage_record() | {
        "frame": {
            "origin_lat_deg": frame.origin_lat_deg,
            "origin_lon_deg": frame.origin_lon_deg,
            "heading_of_x_deg": frame.heading_of_x_deg,
            "surface_z_m": frame.surface_z_m,
            "convention": "local x, y horizontal, z up (z = surface_z_m at the surface); yaw "
            "counter-clockwise from +x; lat/lon by a flat-earth conversion around the origin",
        }
    }
    out["coverage"] = write_text(folder / "coverage.json", json.dumps(record, indent=1) + "\n")
    if figures:
        from replan.plot import save_coverage_figure, save_plan_figure

        n = len(result.images)
        out["coverage_before"] = save_coverage_figure(
            result.mesh, result.report, folder / "coverage_before.png", f"logged ({n} images)"
        )
        out["coverage_after"] = save_coverage_figure(
            result.mesh,
            result.predicted,
            folder / "coverage_after.png",
            f"predicted after {plan.planner}'s {plan.n_waypoints} way points",
        )
        out["plan"] = save_plan_figure(result.mesh, plan, None, folder / "plan.png")
    out["scene"] = scene_of(result).save(folder)
    return out


def scene_of(result: OnsiteResult):
    """The :class:`replan.view.Scene` of a calculation phase: the believed mesh coloured by
    the logged coverage (``before``) and the predicted one (``after``), per camera; the way
    points; the logged poses as the survey's path (the estimate: logs hold no truth) and the
    planned path (start and legs, not a flown one). No ground truth."""
    from replan.view import Scene, camera_layers

    plan, vehicle = result.plan, result.problem.vehicle
    times = np.array([im.time_s for im in result.images])
    _, first = np.unique(times, return_index=True)  # one pose per instant, not per camera
    survey = np.stack([result.images[i].pose[:3] for i in np.sort(first)])
    path = np.vstack([plan.start[None, :3], *(leg[1:] for leg in plan.legs)])
    return Scene(
        vertices=result.mesh.vertices,
        faces=result.mesh.faces,
        coverage=camera_layers(result.report, "before") | camera_layers(result.predicted, "after"),
        waypoints=plan.poses,
        waypoint_cameras=np.array([w.camera for w in plan.waypoints], dtype=str),
        cameras={c.name: (c.fov_h_deg, c.fov_v_deg, c.depression_deg) for c in vehicle.cameras},
        survey_path=survey,
        path=path,
        title=(
            f"on-site plan from logs: planner {plan.planner}, {plan.n_waypoints} way points "
            f"(after: predicted at the way points, not flown)"
        ),
    )
