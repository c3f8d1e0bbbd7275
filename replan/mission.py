"""The mission loop of the paper (Fig. 1): survey, calculate on site, re-observe, post-process.

① an initial lawn-mower survey; ② the calculation phase, timed: reconstruct the mesh, evaluate
its coverage, plan; ③ fly the plan, imaging along the way and at every way point, and evaluate
again on the believed mesh and on the ground truth; ④ pick the best image per face (eq. 6).
②-③ may repeat for several rounds. The planner is any object with the `Planner` protocol.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from replan.clearance import ClearanceField
from replan.cost import PlanCost, plan_cost
from replan.coverage import (
    BestImages,
    CoverageReport,
    Criteria,
    best_images,
    evaluate,
    ground_truth_coverage,
)
from replan.images import Image
from replan.mesh import Mesh
from replan.planning import Plan, Planner, PlanningProblem
from replan.reconstruct import ReconstructParams, reconstruct_mesh
from replan.survey import SensorNoise, SurveyLog, fly_waypoints, lawnmower, simulate_survey
from replan.terrain import Terrain
from replan.vehicle import TRI_TON, Limits, Vehicle

__all__ = [
    "MissionConfig",
    "MissionResult",
    "OnSite",
    "Reobservation",
    "WAYPOINT_HANDLING",
    "clip_waypoints",
    "observe_initial",
    "reobserve",
    "run_mission",
]

#: How the re-observation treats the vehicle's limits (see :func:`reobserve`). ``check``: the
#: plan must keep them over the believed mesh, and the altitude control keeps them over the
#: truth; ``clip``: way points are moved inside first, as the paper's "actual" way points were;
#: ``ignore_limits``: flown as computed, as the paper's simulation did (a real vehicle would
#: not).
WAYPOINT_HANDLING = ("check", "clip", "ignore_limits")


@dataclass(frozen=True)
class MissionConfig:
    """Options of a mission.

    Attributes
    ----------
    survey_altitude_m : float
        Altitude of the initial lawn-mower survey (the paper's 2.0 m).
    survey_noise : SensorNoise
    reconstruct : ReconstructParams
    criteria : Criteria
    turn_weight_m_per_rad : float or None
        W; None: speed / yaw rate.
    clearance_m : float
    planner_time_limit_s : float
    rounds : int
        How many times ②-③ run.
    waypoint_handling : str
        One of :data:`WAYPOINT_HANDLING`.
    pose_noise_m, yaw_noise_deg : float
        Error with which the re-observation reaches its way points.
    plan_on_truth : bool
        Plan on the ground-truth mesh instead of the reconstruction (a diagnostic that isolates
        the planner from the reconstruction).
    """

    survey_altitude_m: float = 2.0
    survey_noise: SensorNoise = field(default_factory=SensorNoise)
    reconstruct: ReconstructParams = field(default_factory=ReconstructParams)
    criteria: Criteria = field(default_factory=Criteria)
    turn_weight_m_per_rad: float | None = None
    clearance_m: float = 0.3
    planner_time_limit_s: float = 30.0
    rounds: int = 1
    waypoint_handling: str = "check"
    pose_noise_m: float = 0.0
    yaw_noise_deg: float = 0.0
    plan_on_truth: bool = False

    def __post_init__(self) -> None:
        if isinstance(self.rounds, bool) or int(self.rounds) != self.rounds or self.rounds < 1:
            raise ValueError(f"rounds must be a positive integer; got {self.rounds!r}")
        if self.waypoint_handling not in WAYPOINT_HANDLING:
            raise ValueError(
                f"unknown waypoint_handling {self.waypoint_handling!r}; known: {WAYPOINT_HANDLING}"
            )
        for name in ("pose_noise_m", "yaw_noise_deg", "clearance_m"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0; got {value}")


@dataclass(frozen=True, eq=False)
class Round:
    """One calculation phase and the re-observation that followed it."""

    plan: Plan
    flown_poses: np.ndarray
    cost: PlanCost
    calc_time_s: float
    calc_stage_times_s: dict[str, float]
    report: CoverageReport
    truth: CoverageReport
    min_clearance_truth_m: float
    waypoints_adjusted: int = 0


@dataclass(frozen=True, eq=False)
class MissionResult:
    """Everything a mission produced.

    Attributes
    ----------
    terrain, planner, seed
        What was run.
    survey : SurveyLog
    mesh : Mesh
        The believed mesh (reconstructed from the survey; or the truth with ``plan_on_truth``).
    initial, initial_truth : CoverageReport
        Coverage after the survey, on the believed mesh and on the ground truth.
    rounds : tuple of Round
    best : BestImages
        The best image per face of the believed mesh over all images (eq. 6).
    images : tuple of Image
        Every image of the mission in time order.
    """

    terrain: str
    planner: str
    seed: int
    config: MissionConfig
    survey: SurveyLog
    mesh: Mesh
    initial: CoverageReport
    initial_truth: CoverageReport
    rounds: tuple[Round, ...]
    best: BestImages
    images: tuple[Image, ...]

    @property
    def plan(self) -> Plan:
        """The last round's plan."""
        return self.rounds[-1].plan

    @property
    def calc_time_s(self) -> float:
        """The calculation phase's wall-clock time, summed over rounds."""
        return float(sum(r.calc_time_s for r in self.rounds))

    @property
    def cost(self) -> PlanCost:
        """The cost of all rounds' plans (summed), from :func:`replan.cost.plan_cost`."""
        costs = [r.cost for r in self.rounds]
        return PlanCost(
            length_m=sum(c.length_m for c in costs),
            turn_rad=sum(c.turn_rad for c in costs),
            cost=sum(c.cost for c in costs),
            duration_s=sum(c.duration_s for c in costs),
        )

    def table(self) -> pd.DataFrame:
        """One row per phase (``initial``, ``reobservation`` or ``reobservation_k``), with
        ``coverage`` and ``coverage_<camera>`` on the believed mesh and ``coverage_truth`` and
        ``coverage_truth_<camera>`` on the ground truth, and the plan's figures."""
        rows = [self._row("initial", self.initial, self.initial_truth, None)]
        for k, r in enumerate(self.rounds, start=1):
            phase = "reobservation" if len(self.rounds) == 1 else f"reobservation_{k}"
            rows.append(self._row(phase, r.report, r.truth, r))
        return pd.DataFrame(rows)

    def _row(self, phase: str, report: CoverageReport, truth: CoverageReport, r: Round | None):
        row = {
            "terrain": self.terrain,
            "planner": self.planner,
            "seed": self.seed,
            "phase": phase,
            "coverage": report.ratio,
        }
        row |= {f"coverage_{k}": v for k, v in report.ratio_by_camera.items()}
        row["coverage_truth"] = truth.ratio
        row |= {f"coverage_truth_{k}": v for k, v in truth.ratio_by_camera.items()}
        row |= {
            "waypoints": r.plan.n_waypoints if r else 0,
            "length_m": r.cost.length_m if r else 0.0,
            "turn_rad": r.cost.turn_rad if r else 0.0,
            "cost": r.cost.cost if r else 0.0,
            "duration_s": r.cost.duration_s if r else 0.0,
            "calc_time_s": r.calc_time_s if r else 0.0,
            "status": r.plan.status if r else "ok",
            "min_clearance_m": r.plan.min_clearance_m if r else np.inf,
            "min_clearance_truth_m": r.min_clearance_truth_m if r else np.inf,
            "waypoints_adjusted": r.waypoints_adjusted if r else 0,
        }
        return row


def clip_waypoints(terrain: Terrain, limits: Limits, poses: np.ndarray) -> np.ndarray:
    """Move way points inside the limits: x and y into the box, then z into the altitude window
    over the true terrain beneath (as the paper's "actual" way points were).

    Parameters
    ----------
    poses : (n, 4) float64

    Returns
    -------
    (n, 4) float64
    """
    p = np.array(poses, np.float64).reshape(-1, 4)
    p[:, 0] = np.clip(p[:, 0], limits.x_min_m, limits.x_max_m)
    p[:, 1] = np.clip(p[:, 1], limits.y_min_m, limits.y_max_m)
    ground = terrain.surface_z(p[:, :2])
    has = np.isfinite(ground)
    p[has, 2] = np.clip(
        p[has, 2], ground[has] + limits.altitude_min_m, ground[has] + limits.altitude_max_m
    )
    return p


def _unbounded(vehicle: Vehicle) -> Vehicle:
    big = 1e6
    return dataclasses.replace(vehicle, limits=Limits(-big, big, -big, big, 0.0, big))


def _flight_sequence(plan: Plan) -> tuple[np.ndarray, np.ndarray]:
    """Commanded poses from the start through each leg's inner vertices to each way point, and
    the mask of those that are way points (where every camera takes an image). The heading is
    held along a leg and changed at its way point."""
    seq = [plan.start[None, :]]
    mask = [np.array([False])]
    yaw = plan.start[3]
    for leg, pose in zip(plan.legs, plan.poses, strict=True):
        inner = leg[1:-1]
        seq.append(np.column_stack([inner, np.full(len(inner), yaw)]))
        mask.append(np.zeros(len(inner), bool))
        seq.append(pose[None, :])
        mask.append(np.array([True]))
        yaw = pose[3]
    return np.vstack(seq), np.concatenate(mask)


@dataclass(frozen=True, eq=False)
class OnSite:
    """What the vehicle knows after the initial survey (phase ① and the first half of ②).

    Attributes
    ----------
    survey : SurveyLog
    mesh : Mesh
        The believed mesh.
    report, truth : CoverageReport
        Coverage of the survey's images on the believed mesh and on the ground truth.
    start : (4,) float64
        Where the vehicle is when it starts to plan.
    time_s : float
        Mission time then.
    stage_times_s : dict
        Wall-clock seconds of ``reconstruct`` and ``evaluate``.
    """

    survey: SurveyLog
    mesh: Mesh
    report: CoverageReport
    truth: CoverageReport
    start: np.ndarray
    time_s: float
    stage_times_s: dict[str, float]


@dataclass(frozen=True, eq=False)
class Reobservation:
    """A flown plan (phase ③)."""

    flown_plan: Plan
    images: list[Image]
    end_pose: np.ndarray
    end_time_s: float
    min_clearance_truth_m: float
    adjusted: int = 0


def observe_initial(
    terrain: Terrain, vehicle: Vehicle, config: MissionConfig, seed: int = 0
) -> OnSite:
    """Fly the lawn-mower survey, reconstruct the mesh and evaluate its coverage."""
    waypoints = lawnmower(terrain, vehicle, altitude_m=config.survey_altitude_m)
    survey = simulate_survey(
        terrain, vehicle, waypoints, seed=_seeds(seed, 1)[0], noise=config.survey_noise
    )
    clock = time.perf_counter()
    if config.plan_on_truth:
        mesh = terrain.mesh
    else:
        mesh = reconstruct_mesh(survey.points, config.reconstruct)
    reconstruct_s = time.perf_counter() - clock
    clock = time.perf_counter()
    report = evaluate(mesh, survey.images, vehicle, config.criteria)
    evaluate_s = time.perf_counter() - clock
    return OnSite(
        survey=survey,
        mesh=mesh,
        report=report,
        truth=ground_truth_coverage(terrain, survey.images, vehicle, config.criteria),
        start=np.asarray(survey.trajectory[-1, 1:5], np.float64),
        time_s=float(survey.trajectory[-1, 0]),
        stage_times_s={"reconstruct": reconstruct_s, "evaluate": evaluate_s},
    )


def reobserve(
    terrain: Terrain,
    vehicle: Vehicle,
    plan: Plan,
    config: MissionConfig,
    seed: int,
    t0_s: float,
    truth_field: ClearanceField | None = None,
    believed: Mesh | None = None,
) -> Reobservation:
    """Fly a plan on the true terrain, imaging at the image cycle and at every way point.

    ``check``: the plan must keep the limits over the ``believed`` mesh (the planner's
    contract; a ``ValueError`` names the way points that do not), and is flown with the
    altitude control keeping the window over the true terrain, which the believed mesh only
    approximates (the ``adjusted`` count says how many way points that moved). ``clip``: no
    check; x, y and the altitude are clipped into the limits, as the paper's actual way points
    were. ``ignore_limits``: flown as computed.
    """
    handling = config.waypoint_handling
    if plan.is_empty:
        return Reobservation(plan, [], plan.start, t0_s, float("inf"))
    if handling == "check" and believed is not None:
        down = np.tile([0.0, 0.0, -1.0], (plan.n_waypoints, 1))
        bad = vehicle.limits.violations(plan.poses, believed.first_hit(plan.poses[:, :3], down)[1])
        if bad:
            raise ValueError(
                f"plan of {plan.planner!r} breaks the limits over the believed mesh: "
                + "; ".join(bad[:5])
            )
    seq, mask = _flight_sequence(plan)
    flown_vehicle = _unbounded(vehicle) if handling == "ignore_limits" else vehicle
    if handling != "ignore_limits":
        seq[1:] = clip_waypoints(terrain, vehicle.limits, seq[1:])
    flown_plan = _plan_from_sequence(plan, seq, mask)
    moved = np.linalg.norm(flown_plan.poses[:, :3] - plan.poses[:, :3], axis=1) > 1e-9
    flight = fly_waypoints(
        terrain,
        flown_vehicle,
        seq,
        seed=seed,
        image_at_waypoints=mask,
        image_failure_prob=config.survey_noise.image_failure_prob,
        pose_noise_m=config.pose_noise_m,
        yaw_noise_deg=config.yaw_noise_deg,
        t0_s=t0_s,
    )
    field = truth_field or ClearanceField(terrain.mesh)
    return Reobservation(
        flown_plan=flown_plan,
        images=list(flight.images),
        end_pose=flight.flown_waypoints[-1],
        end_time_s=flight.end_time_s,
        min_clearance_truth_m=float(field.distance(flight.trajectory[:, 1:4]).min()),
        adjusted=int(moved.sum()),
    )


def _plan_from_sequence(plan: Plan, seq: np.ndarray, mask: np.ndarray) -> Plan:
    """The plan as flown: its way points and legs read back from the commanded sequence."""
    ends = np.flatnonzero(mask)
    starts = np.concatenate([[0], ends[:-1]])
    waypoints = tuple(
        dataclasses.replace(w, x=p[0], y=p[1], z=p[2])
        for p, w in zip(seq[ends], plan.waypoints, strict=True)
    )
    legs = tuple(seq[a : b + 1, :3] for a, b in zip(starts, ends, strict=True))
    return dataclasses.replace(plan, waypoints=waypoints, legs=legs)


def _seeds(seed: int, n: int) -> list[int]:
    """n independent seeds derived from one: [0] the survey, [1 + k] round k's flight."""
    return [int(s) for s in np.random.SeedSequence(seed).generate_state(n)]


def run_mission(
    terrain: Terrain,
    planner: Planner,
    vehicle: Vehicle = TRI_TON,
    config: MissionConfig | None = None,
    seed: int = 0,
    onsite: OnSite | None = None,
) -> MissionResult:
    """Run the paper's mission with ``planner`` on ``terrain``.

    Parameters
    ----------
    terrain : Terrain
        The ground truth.
    planner : Planner
    vehicle : Vehicle
    config : MissionConfig, optional
    seed : int
        Seeds the survey, the planner and the re-observation; the same seed, the same mission.
    onsite : OnSite, optional
        The result of :func:`observe_initial` for the same terrain, vehicle, config and seed, to
        compare planners without repeating the survey.
    """
    config = config or MissionConfig()
    onsite = onsite or observe_initial(terrain, vehicle, config, seed)
    flight_seeds = _seeds(seed, 1 + config.rounds)[1:]
    images = list(onsite.survey.images)
    report, start, t_now = onsite.report, onsite.start, onsite.time_s
    truth_field = ClearanceField(terrain.mesh)
    rounds = []
    for k in range(config.rounds):
        clock = time.perf_counter()
        problem = PlanningProblem(
            mesh=onsite.mesh,
            report=report,
            vehicle=vehicle,
            start=start,
            criteria=config.criteria,
            turn_weight_m_per_rad=config.turn_weight_m_per_rad,
            clearance_m=config.clearance_m,
            time_limit_s=config.planner_time_limit_s,
        )
        plan = planner.plan(problem, seed=seed + k)
        stage_times = {"plan": time.perf_counter() - clock}
        if k == 0:
            stage_times = onsite.stage_times_s | stage_times
        flown = reobserve(
            terrain, vehicle, plan, config, flight_seeds[k], t_now + 1.0, truth_field, onsite.mesh
        )
        images += flown.images
        start, t_now = flown.end_pose, flown.end_time_s
        report = evaluate(onsite.mesh, images, vehicle, config.criteria, previous=report)
        rounds.append(
            Round(
                plan=plan,
                flown_poses=flown.flown_plan.poses,
                cost=plan_cost(flown.flown_plan, problem.W, vehicle),
                calc_time_s=float(sum(stage_times.values())),
                calc_stage_times_s=stage_times,
                report=report,
                truth=ground_truth_coverage(terrain, images, vehicle, config.criteria),
                min_clearance_truth_m=flown.min_clearance_truth_m,
                waypoints_adjusted=flown.adjusted,
            )
        )
    best = best_images(onsite.mesh, images, vehicle, config.criteria, visibility=report.visibility)
    return MissionResult(
        terrain=terrain.name,
        planner=planner.name,
        seed=int(seed),
        config=config,
        survey=onsite.survey,
        mesh=onsite.mesh,
        initial=onsite.report,
        initial_truth=onsite.truth,
        rounds=tuple(rounds),
        best=best,
        images=tuple(images),
    )
