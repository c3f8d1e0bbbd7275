"""The mission loop of the paper (Fig. 1): survey, calculate on site, re-observe, post-process.

① an initial lawn-mower survey; ② the calculation phase, timed: reconstruct the mesh, evaluate
its coverage, plan; ③ fly the plan, imaging along the way and at every way point, and evaluate
again on the believed mesh and on the ground truth; ④ pick the best image per face (eq. 6).
②-③ may repeat for several rounds. The planner is any object with the `Planner` protocol.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
import pandas as pd

from replan.clearance import ClearanceField, leg_sequence
from replan.cost import PlanCost, plan_cost
from replan.coverage import (
    BestImages,
    CoverageReport,
    Criteria,
    best_images,
    evaluate,
    ground_truth_coverage,
)
from replan.errors import DEFAULT_PROFILE, ErrorProfile, NavState
from replan.errors import profile as error_profile
from replan.images import Image
from replan.mesh import Mesh
from replan.navigation import HeightMap, NavFilter, NavigationParams
from replan.planning import Plan, Planner, PlanningProblem
from replan.reconstruct import ReconstructParams, reconstruct_mesh
from replan.risk import (
    PoseSigma,
    collision_probability,
    plan_sigma,
    risk_clearance,
    robust_criteria,
)
from replan.survey import (
    SURVEY_PATTERNS,
    RangingParams,
    SurveyLog,
    fly_waypoints,
    lawnmower,
    simulate_survey,
)
from replan.terrain import Terrain
from replan.validation import Boolean, Instance, Integer, Options, Real, validate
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
    """Options of a mission. The defaults are the mission an AUV team would fly at sea, and
    what the command line flies: the ``sea`` world, survey tracks spaced by criterion [c]'s
    footprint, the survey's tracks registered to each other, the depth filter and terrain
    fixes on every flight after it, a 1 % collision risk budget per round, robust views and
    up to two rounds (``experiments/ablation.py`` measures each part). :meth:`paper` is the mission
    as the paper flew it (the ideal world, its three tracks, dead reckoning, a fixed
    clearance, one round), which the laboratory checks use.

    Attributes
    ----------
    survey_altitude_m : float
        Altitude of the initial lawn-mower survey (the paper's 2.0 m).
    survey_pattern : str
        How the lawn-mower's tracks are spaced (:data:`replan.survey.SURVEY_PATTERNS`):
        ``paper`` from the downward camera's field of view (the tank's three routes),
        ``credited`` from the footprint criterion [c] credits, with ``survey_overlap``.
    survey_overlap : float
        Nominal overlap of neighbouring tracks' footprints, in [0, 1).
    profile : str or ErrorProfile
        The world's errors (:data:`replan.errors.PROFILES`: ``ideal``, ``tank``, ``sea``);
        stored resolved. Its imaging physics, if any, joins the criteria (see
        :attr:`judging`).
    reconstruct : ReconstructParams
    criteria : Criteria
    turn_weight_m_per_rad : float or None
        W; None: speed / yaw rate.
    clearance_m : float or None
        The clearance planners keep between the hull and the believed mesh, fixed; None: set
        each round from ``risk`` (:func:`replan.risk.risk_clearance`: k sigma of the hull's
        predicted error relative to the map), or the profile's
        (:attr:`replan.errors.ErrorProfile.clearance_m`) if ``risk`` is None, stored resolved.
    risk : float or None
        The collision risk budget, a probability in (0, 0.5) (``--risk``; default 0.01),
        applied to each round's plan (a mission of two rounds spends up to about twice it):
        unless ``clearance_m`` is given, the clearance is set so that
        :data:`replan.risk.RISK_TRIALS` legs at it stay within it. None: the profile's fixed
        clearance. Every plan records its own predicted collision probability
        (``Round.predicted_risk``) either way.
    navigation : NavigationParams
        What the vehicle does to navigate: track-to-track registration of the survey,
        terrain-relative fixes on every flight after it, the depth filter
        (:mod:`replan.navigation`); the default is all three
        (``NavigationParams.aided(register_survey=True)``), ``NavigationParams()`` dead
        reckoning on the raw sensors.
    robust_views : bool
        Plan with criteria tightened by the predicted pose error at a view
        (:func:`replan.risk.robust_criteria`), so that a face a view is meant for stays covered
        when the view is flown as the vehicle will fly it; images are judged by the criteria
        themselves.
    planner_time_limit_s : float
        The planner's budget (``PlanningProblem.time_limit_s``): what an AUV waits on site
        (the paper's whole calculation phase took 50 s).
    rounds : int
        At most how many times ②-③ run (at most 100); fewer when a rule below stops the
        mission first. The first round is always flown. Default 2 (the ablation's ``one
        round`` variant measures what the second adds).
    min_round_gain : float
        No round follows one whose believed coverage gain (share of the believed mesh's area)
        was below this: the vehicle judges a round by its own evaluation, never by the truth.
        Default 0.002 of the believed mesh.
    min_gain_per_m : float
        A round after the first is flown only if its plan's predicted gain (the area of the
        faces its way points are meant for, as a share of the believed mesh's) per metre of
        path cost is at least this.
    dive_budget_s : float or None
        Time on site after the survey, seconds: every round's calculation and flight share it.
        A round's plan is flown only as far as what is left of it allows (way points past it
        are cut off, whole); None: no limit but ``rounds``.
    waypoint_handling : str
        One of :data:`WAYPOINT_HANDLING`.
    plan_on_truth : bool
        Plan on the ground-truth mesh instead of the reconstruction (a diagnostic that isolates
        the planner from the reconstruction).
    """

    survey_altitude_m: float = 2.0
    survey_pattern: str = "credited"
    survey_overlap: float = 0.2
    profile: str | ErrorProfile = DEFAULT_PROFILE
    reconstruct: ReconstructParams = field(default_factory=ReconstructParams)
    criteria: Criteria = field(default_factory=Criteria)
    turn_weight_m_per_rad: float | None = None
    clearance_m: float | None = None
    risk: float | None = 0.01
    navigation: NavigationParams = field(
        default_factory=lambda: NavigationParams.aided(register_survey=True)
    )
    robust_views: bool = True
    planner_time_limit_s: float = 50.0
    rounds: int = 2
    min_round_gain: float = 0.002
    min_gain_per_m: float = 0.0
    dive_budget_s: float | None = None
    waypoint_handling: str = "check"
    plan_on_truth: bool = False

    #: The declarations of the options (:mod:`replan.validation`).
    _constraints: ClassVar = {
        "survey_altitude_m": Real(0.0, 1_000.0, closed="right"),
        "survey_pattern": Options(*SURVEY_PATTERNS),
        "survey_overlap": Real(0.0, 1.0, closed="left"),
        "profile": Instance(str, ErrorProfile),
        "reconstruct": Instance(ReconstructParams),
        "criteria": Instance(Criteria),
        "turn_weight_m_per_rad": Real(0.0, 1e6, none=True),
        "clearance_m": Real(0.0, 10.0, none=True),
        "risk": Real(0.0, 0.5, closed="neither", none=True),
        "navigation": Instance(NavigationParams),
        "robust_views": Boolean(),
        "planner_time_limit_s": Real(0.0, 86_400.0, closed="right"),
        "rounds": Integer(1, 100),
        "min_round_gain": Real(0.0, 1.0),
        "min_gain_per_m": Real(0.0, 1.0),
        "dive_budget_s": Real(0.0, 1e6, closed="right", none=True),
        "waypoint_handling": Options(*WAYPOINT_HANDLING),
        "plan_on_truth": Boolean(),
    }

    def __post_init__(self) -> None:
        validate(self)
        object.__setattr__(self, "profile", error_profile(self.profile))
        if self.clearance_m is None and self.risk is None:
            object.__setattr__(self, "clearance_m", self.profile.clearance_m)

    @classmethod
    def paper(cls, **changes) -> MissionConfig:
        """The mission as the paper flew it, with ``changes``: the ideal world, the paper's
        three survey tracks, dead reckoning on the raw sensors, the profile's fixed clearance,
        views judged by the criteria alone, one round (what every check of the ideal world
        and the paper's reproduction fly)."""
        paper = {
            "profile": "ideal",
            "survey_pattern": "paper",
            "risk": None,
            "navigation": NavigationParams(),
            "robust_views": False,
            "rounds": 1,
            "min_round_gain": 0.0,
        }
        return cls(**{**paper, **changes})

    def replace(self, **changes) -> MissionConfig:
        """A copy with some options changed. A new ``profile`` brings its clearance unless
        ``clearance_m`` is given or this config's was not its profile's (``dataclasses.replace``
        would keep the old profile's)."""
        if (
            "profile" in changes
            and "clearance_m" not in changes
            and self.clearance_m == self.profile.clearance_m
        ):
            changes["clearance_m"] = None
        if changes.get("risk", self.risk) is not None and "clearance_m" not in changes:
            if self.risk is None and self.clearance_m == self.profile.clearance_m:
                changes["clearance_m"] = None
        return dataclasses.replace(self, **changes)

    @property
    def judging(self) -> Criteria:
        """The criteria images are judged by: ``criteria`` with the profile's imaging physics
        (criterion [a]) unless the criteria name their own."""
        if self.criteria.imaging is None and self.profile.imaging is not None:
            return dataclasses.replace(self.criteria, imaging=self.profile.imaging)
        return self.criteria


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
    collision_time_s: float | None = None
    believed_clearance_m: float = float("inf")
    duration_flown_s: float = 0.0
    limit_violations: int = 0  # true trajectory samples (at the control rate) outside limits
    clearance_m: float = float("nan")  # the clearance the plan was made to keep
    sigma: PoseSigma | None = None  # the hull's predicted error relative to the map
    predicted_risk: float = float("nan")  # the plan's predicted collision probability
    fixes: int = 0  # terrain fixes tried on the flight
    fixes_ok: int = 0
    nav_sigma_end_m: float = float("nan")  # the vehicle's belief of its error at the end
    nav_error_end_m: float = float("nan")  # its true navigation error then (a diagnostic)

    @property
    def collided(self) -> bool:
        """The hull touched the true terrain during the re-observation (which stopped there)."""
        return self.collision_time_s is not None

    @property
    def collides_on_belief(self) -> bool:
        """The plan's own hull sweep touches the believed mesh (the mission's check)."""
        return self.believed_clearance_m <= 0.0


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
    stop_reason : str
        Why no further round was flown: ``rounds`` (all of them were), ``collision``, ``dive
        budget spent``, ``nothing left to plan``, ``round gain below min_round_gain``, ``gain
        per metre below min_gain_per_m`` or ``plan touches the believed mesh`` (the round flew
        its way points up to the leg that would: a vehicle does not fly into what it believes
        is the seabed).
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
    stop_reason: str = "rounds"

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

    @property
    def collided(self) -> bool:
        """The hull touched the true terrain in the survey or any re-observation."""
        return self.survey.collided or any(r.collided for r in self.rounds)

    def _row(self, phase: str, report: CoverageReport, truth: CoverageReport, r: Round | None):
        survey_flight = self.survey.flight
        if survey_flight is None:
            raise ValueError("the mission's survey log has no flight (simulate_survey writes one)")
        row = {
            "terrain": self.terrain,
            "planner": self.planner,
            "seed": self.seed,
            "phase": phase,
            "profile": self.config.profile.name,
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
            "min_clearance_truth_m": (
                r.min_clearance_truth_m if r else survey_flight.min_clearance_m
            ),
            "waypoints_adjusted": r.waypoints_adjusted if r else 0,
            "collided": r.collided if r else self.survey.collided,
            "collides_on_belief": r.collides_on_belief if r else False,
            "believed_clearance_m": r.believed_clearance_m if r else np.inf,
            "duration_flown_s": r.duration_flown_s if r else survey_flight.duration_s,
            "limit_violations": r.limit_violations if r else 0,
            "clearance_m": r.clearance_m if r else np.nan,
            "sigma_normal_m": r.sigma.normal_m if r and r.sigma else np.nan,
            "predicted_risk": r.predicted_risk if r else 0.0,
            "fixes": r.fixes if r else 0,
            "fixes_ok": r.fixes_ok if r else 0,
            "nav_sigma_m": r.nav_sigma_end_m if r else survey_flight.nav_filter.sigma_m,
            "nav_error_m": (
                r.nav_error_end_m if r else float(np.hypot(*survey_flight.nav_end.error[:2]))
            ),
            "stop_reason": self.stop_reason if r is self.rounds[-1] else "",
        }
        return row


def _no_stage(name: str) -> None:
    """The default ``on_stage``: nobody is told."""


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

    @property
    def nav(self) -> NavState:
        """The navigation error when the calculation phase starts."""
        return self.survey.flight.nav_end

    @property
    def nav_filter(self) -> NavFilter:
        """The vehicle's belief of its own error (relative to its map) then."""
        return self.survey.flight.nav_filter


@dataclass(frozen=True, eq=False)
class Reobservation:
    """A flown plan (phase ③).

    ``end_pose`` is where the vehicle believes it ended (its estimate), ``nav`` the navigation
    error then, ``nav_filter`` the vehicle's belief of it; ``collision_time_s`` is set if the
    hull touched the true terrain (the flight stopped there); ``limit_violations`` counts true
    poses outside the limits; ``fixes`` and ``fixes_ok`` count the flight's terrain fixes."""

    flown_plan: Plan
    images: list[Image]
    end_pose: np.ndarray
    end_time_s: float
    min_clearance_truth_m: float
    adjusted: int = 0
    nav: NavState | None = None
    collision_time_s: float | None = None
    duration_s: float = 0.0
    limit_violations: int = 0
    nav_filter: NavFilter | None = None
    fixes: int = 0
    fixes_ok: int = 0


def planning_problem(
    terrain: Terrain,
    vehicle: Vehicle,
    config: MissionConfig,
    onsite: OnSite,
    report: CoverageReport | None = None,
    start: np.ndarray | None = None,
    nav_filter: NavFilter | None = None,
) -> PlanningProblem:
    """The calculation phase's problem after ``onsite`` (a later round: its ``report``,
    ``start`` and the vehicle's belief of its error, ``nav_filter``), as :func:`run_mission`
    plans it: the believed mesh, the judging criteria (tightened for robust views), the site's
    limits, the clearance (fixed, or from the risk budget), turning weight and planning
    budget."""
    sigma = predicted_sigma(
        vehicle, config, onsite.nav_filter if nav_filter is None else nav_filter
    )
    return PlanningProblem(
        mesh=onsite.mesh,
        report=onsite.report if report is None else report,
        vehicle=vehicle,
        start=onsite.start if start is None else start,
        criteria=robust_criteria(config.judging, sigma, config.profile)
        if config.robust_views
        else config.judging,
        turn_weight_m_per_rad=config.turn_weight_m_per_rad,
        limits=terrain.limits(vehicle),
        clearance_m=mission_clearance(config, sigma),
        time_limit_s=config.planner_time_limit_s,
    )


def predicted_sigma(vehicle: Vehicle, config: MissionConfig, nav_filter: NavFilter) -> PoseSigma:
    """The hull's error relative to the map that a plan flown from ``nav_filter`` is predicted
    to reach (:func:`replan.risk.plan_sigma`)."""
    return plan_sigma(config.profile, nav_filter, config.navigation, vehicle.speed_mps)


def mission_clearance(config: MissionConfig, sigma: PoseSigma) -> float:
    """The configured clearance, or the risk budget's for ``sigma``."""
    if config.clearance_m is not None:
        return float(config.clearance_m)
    return risk_clearance(config.risk, sigma.normal_m)


def field_survey(terrain: Terrain, config: MissionConfig):
    """How a site's survey is logged and meshed: (reconstruction parameters, laser ranging,
    voxel the returns are thinned at as they are logged). Past
    :data:`replan.reconstruct.MAX_CELLS` cells (a field site) the grid is k times coarser
    (:meth:`~replan.reconstruct.ReconstructParams.for_span`), the returns are thinned online
    at its voxel and the fan is cast k times more sparsely
    (:meth:`~replan.survey.RangingParams.coarser`); else (config's parameters, None, None)."""
    x0, x1, y0, y1 = terrain.bounds_xy_m
    params = config.reconstruct.for_span((x1 - x0, y1 - y0))
    if params is config.reconstruct or config.plan_on_truth:
        return config.reconstruct, None, None
    k = params.thin.voxel_m / config.reconstruct.thin.voxel_m
    return params, RangingParams().coarser(k), params.thin.voxel_m


def survey_waypoints(terrain: Terrain, vehicle: Vehicle, config: MissionConfig) -> np.ndarray:
    """The lawn-mower of the initial survey, spaced as ``config.survey_pattern`` says."""
    criteria = config.judging if config.survey_pattern == "credited" else None
    return lawnmower(
        terrain,
        vehicle,
        altitude_m=config.survey_altitude_m,
        overlap=config.survey_overlap,
        credited_by=criteria,
    )


def observe_initial(
    terrain: Terrain,
    vehicle: Vehicle,
    config: MissionConfig,
    seed: int = 0,
    on_stage: Callable[[str], None] | None = None,
) -> OnSite:
    """Fly the lawn-mower survey, reconstruct the mesh and evaluate its coverage;
    ``on_stage(name)`` is told as each stage starts (``survey``, ``reconstruct``,
    ``evaluate``), for progress displays.

    A site whose area holds more than :data:`replan.reconstruct.MAX_CELLS` cells of the
    triangulation's grid (a field site) is meshed at the coarser grid
    :meth:`~replan.reconstruct.ReconstructParams.for_span` gives for it, and its returns are
    thinned at that grid's voxel as they are logged (:class:`~replan.reconstruct.OnlineThin`),
    from a laser fan cast as many times more sparsely (:meth:`~replan.survey.RangingParams.
    coarser`)."""
    _check_navigation(vehicle, config)
    stage = on_stage or _no_stage
    stage("survey")
    waypoints = survey_waypoints(terrain, vehicle, config)
    params, ranging, voxel = field_survey(terrain, config)
    survey = simulate_survey(
        terrain,
        vehicle,
        waypoints,
        seed=_seeds(seed, 1)[0],
        profile=config.profile,
        ranging=ranging,
        thin_voxel_m=voxel,
        navigation=config.navigation,
    )
    stage("reconstruct")
    clock = time.perf_counter()
    if config.plan_on_truth:
        mesh = terrain.mesh
    else:
        mesh = reconstruct_mesh(survey.points, params, thinned=voxel is not None)
    reconstruct_s = time.perf_counter() - clock
    stage("evaluate")
    clock = time.perf_counter()
    report = evaluate(mesh, survey.images, vehicle, config.judging)
    evaluate_s = time.perf_counter() - clock
    return OnSite(
        survey=survey,
        mesh=mesh,
        report=report,
        truth=ground_truth_coverage(terrain, survey.images, vehicle, config.judging),
        start=survey.flight.end_pose,
        time_s=survey.flight.end_time_s,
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
    nav: NavState | None = None,
    reference: HeightMap | None = None,
    nav_filter: NavFilter | None = None,
) -> Reobservation:
    """Fly a plan on the true terrain in the config's error profile, imaging at the image cycle
    and at every way point; a contact of the hull with the true terrain ends the flight.

    ``check``: the plan must keep the limits over the ``believed`` mesh (the planner's
    contract; a ``ValueError`` names the way points that do not), and is flown with the
    altitude control keeping the window over the true terrain, which the believed mesh only
    approximates (the ``adjusted`` count says how many way points that moved). ``clip``: no
    check; x, y and the altitude are clipped into the limits, as the paper's actual way points
    were. ``ignore_limits``: flown as computed. Where no surface lies beneath a way point
    (beyond the terrain's rim) its altitude is left as commanded. ``nav`` is the navigation
    error to continue from (the survey's at its end); ``reference`` the believed mesh that
    terrain fixes register against (with ``config.navigation.terrain_fixes``) and
    ``nav_filter`` the vehicle's belief of its error at the start.
    """
    handling = config.waypoint_handling
    if plan.is_empty:
        return Reobservation(
            plan, [], plan.start, t0_s, float("inf"), nav=nav, nav_filter=nav_filter
        )
    limits = terrain.limits(vehicle)
    if handling == "check" and believed is not None:
        bad = limits.violations(plan.poses, believed.below(plan.poses[:, :3])[1])
        if bad:
            raise ValueError(
                f"plan of {plan.planner!r} breaks the limits over the believed mesh: "
                + "; ".join(bad[:5])
            )
    seq, leg_of_move = leg_sequence(plan.start, plan.legs, plan.poses[:, 3])
    mask = np.r_[False, np.r_[leg_of_move[1:] != leg_of_move[:-1], True]]
    if handling != "ignore_limits":
        seq[1:] = clip_waypoints(terrain, limits, seq[1:])
    flown_plan = _plan_from_sequence(plan, seq, mask)
    moved = np.linalg.norm(flown_plan.poses[:, :3] - plan.poses[:, :3], axis=1) > 1e-9
    field_ = truth_field or ClearanceField(terrain.mesh)
    flight = fly_waypoints(
        terrain,
        vehicle,
        seq,
        seed=seed,
        image_at_waypoints=mask,
        profile=config.profile,
        nav=nav,
        t0_s=t0_s,
        check_limits=False,
        truth_field=field_,
        navigation=config.navigation,
        reference=reference,
        nav_filter=nav_filter,
    )
    true = flight.trajectory
    altitude = terrain.altitude(true[:, 1:4])
    outside = limits.violations(true[:, 1:5], np.where(np.isfinite(altitude), altitude, 0))
    return Reobservation(
        flown_plan=flown_plan,
        images=list(flight.images),
        end_pose=flight.end_pose,
        end_time_s=flight.end_time_s,
        min_clearance_truth_m=flight.min_clearance_m,
        adjusted=int(moved.sum()),
        nav=flight.nav_end,
        collision_time_s=flight.collision_time_s,
        duration_s=flight.duration_s,
        limit_violations=len({msg.split(":")[0] for msg in outside}),
        nav_filter=flight.nav_filter,
        fixes=len(flight.fixes),
        fixes_ok=sum(f.ok for f in flight.fixes),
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


def _before_contact(
    plan: Plan, field_: ClearanceField, vehicle: Vehicle
) -> tuple[Plan, bool, np.ndarray]:
    """The plan up to its first leg whose hull sweep touches the believed mesh (a vehicle does
    not fly into what it believes is the seabed), whether one did, and the hull's clearance on
    the believed mesh over each move of the plan returned (capped at the field's cap)."""
    if plan.is_empty:
        return plan, False, np.zeros(0)
    seq, leg_of_move = leg_sequence(plan.start, plan.legs, plan.poses[:, 3])
    clearances = field_.sweep_clearance(vehicle.hull, seq)
    touching = np.flatnonzero(clearances <= 0.0)
    if touching.size == 0:
        return plan, False, clearances
    keep = int(leg_of_move[touching[0]])  # the way points before the touching leg
    return _prefix(plan, keep), True, clearances[leg_of_move < keep]


#: The believed mesh's clearance field measures up to this (metres): a move farther from the
#: mesh adds nothing to a plan's predicted risk worth counting (Phi(-2 / 0.3) ~ 1e-11).
RISK_CAP_M = 2.0


def _check_navigation(vehicle: Vehicle, config: MissionConfig) -> None:
    """``ValueError`` if the navigation asks for laser data the vehicle cannot give."""
    nav = config.navigation
    if (nav.register_survey or nav.terrain_fixes) and not vehicle.lasers:
        asked = [n for n in ("register_survey", "terrain_fixes") if getattr(nav, n)]
        raise ValueError(
            f"navigation {' and '.join(asked)} need laser returns, and vehicle "
            f"{vehicle.name!r} has no lasers (navigation=NavigationParams(), replan mission "
            "--navigation dead-reckoning, flies on the raw sensors)"
        )


def planned_gain(mesh: Mesh, report: CoverageReport, plan: Plan) -> float:
    """The coverage a plan is meant to add: the area of the uncovered faces its way points are
    meant for, over the mesh's area (what the vehicle predicts before flying it)."""
    if plan.is_empty:
        return 0.0
    faces = np.unique(np.concatenate([w.faces for w in plan.waypoints]))
    faces = faces[~report.covered[faces]]
    areas = mesh.areas
    return float(areas[faces].sum() / areas.sum())


def fit_to_budget(plan: Plan, W: float, vehicle: Vehicle, left_s: float) -> tuple[Plan, bool]:  # noqa: N803
    """The longest prefix of ``plan`` (whole way points, their legs with them) whose duration
    by the motion model fits in ``left_s`` seconds, and whether anything was cut off."""
    if plan.is_empty or plan_cost(plan, W, vehicle).duration_s <= left_s:
        return plan, False
    lo, hi = 0, plan.n_waypoints  # the prefix of lo way points fits, of hi does not
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if plan_cost(_prefix(plan, mid), W, vehicle).duration_s <= left_s:
            lo = mid
        else:
            hi = mid
    return _prefix(plan, lo), True


def _prefix(plan: Plan, n: int) -> Plan:
    """The plan's first n way points and the legs to them."""
    return dataclasses.replace(plan, waypoints=plan.waypoints[:n], legs=plan.legs[:n])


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
    on_stage: Callable[[str], None] | None = None,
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
    on_stage : callable, optional
        Told each stage's name as it starts (those of :func:`observe_initial`, then ``plan``
        and ``re-observe``, with the round after them when there are several, and ``best
        images``), for progress displays.
    """
    config = config or MissionConfig()
    _check_navigation(vehicle, config)
    stage = on_stage or _no_stage
    # a planner's view distance beyond the criteria's reach fails now, not after the survey
    check_reach = getattr(getattr(planner, "candidates", None), "check_reach", None)
    if callable(check_reach):
        check_reach(config.judging)
    onsite = onsite or observe_initial(terrain, vehicle, config, seed, on_stage)
    flight_seeds = _seeds(seed, 1 + config.rounds)[1:]
    images = list(onsite.survey.images)
    report, start, t_now, nav = onsite.report, onsite.start, onsite.time_s, onsite.nav
    truth_field = ClearanceField(terrain.mesh)
    believed_field = ClearanceField(onsite.mesh, cap_m=RISK_CAP_M)
    reference = None
    if config.navigation.terrain_fixes:
        reference = HeightMap.of_mesh(onsite.mesh, config.navigation.cell_m)
    nav_filter = onsite.nav_filter
    judging = config.judging
    rounds = []
    stop_reason = "rounds"
    budget_left_s = np.inf if config.dive_budget_s is None else float(config.dive_budget_s)
    for k in range(config.rounds):
        suffix = f" {k + 1}" if config.rounds > 1 else ""
        stage(f"plan{suffix}")
        clock = time.perf_counter()
        problem = planning_problem(terrain, vehicle, config, onsite, report, start, nav_filter)
        sigma = predicted_sigma(vehicle, config, nav_filter)
        plan = planner.plan(problem, seed=seed + k)
        problem.check_plan(plan)
        stage_times = {"plan": time.perf_counter() - clock}
        if k == 0:
            stage_times = onsite.stage_times_s | stage_times
        # the calculation is charged at its budget, not its wall clock: the same seed, the
        # same mission on any machine
        budget_left_s -= config.planner_time_limit_s
        if k > 0 and plan.is_empty:
            stop_reason = "nothing left to plan"
            break
        if k > 0 and planned_gain(onsite.mesh, report, plan) < config.min_gain_per_m * max(
            plan_cost(plan, problem.W, vehicle).cost, 1e-9
        ):
            stop_reason = "gain per metre below min_gain_per_m"
            break
        plan, cut = fit_to_budget(plan, problem.W, vehicle, budget_left_s)
        plan, touches, clearances = _before_contact(plan, believed_field, vehicle)
        if cut and plan.is_empty and k == 0:
            raise ValueError(
                f"dive_budget_s={config.dive_budget_s} is shorter than the first leg of the "
                f"first round's plan (with its {config.planner_time_limit_s:g} s calculation)"
            )
        if plan.is_empty and k > 0:
            stop_reason = "dive budget spent"
            break
        stage(f"re-observe{suffix}")
        flown = reobserve(
            terrain,
            vehicle,
            plan,
            config,
            flight_seeds[k],
            t_now + 1.0,
            truth_field,
            onsite.mesh,
            nav,
            reference,
            nav_filter,
        )
        images += flown.images
        start, t_now, nav = flown.end_pose, flown.end_time_s, flown.nav
        nav_filter = flown.nav_filter
        report = evaluate(onsite.mesh, images, vehicle, judging, previous=report)
        rounds.append(
            Round(
                plan=plan,
                flown_poses=flown.flown_plan.poses,
                cost=plan_cost(flown.flown_plan, problem.W, vehicle),
                calc_time_s=float(sum(stage_times.values())),
                calc_stage_times_s=stage_times,
                report=report,
                truth=ground_truth_coverage(terrain, images, vehicle, judging),
                min_clearance_truth_m=flown.min_clearance_truth_m,
                waypoints_adjusted=flown.adjusted,
                collision_time_s=flown.collision_time_s,
                believed_clearance_m=float(clearances.min()) if clearances.size else np.inf,
                duration_flown_s=flown.duration_s,
                limit_violations=flown.limit_violations,
                clearance_m=problem.clearance_m,
                sigma=sigma,
                predicted_risk=collision_probability(clearances, sigma.normal_m),
                fixes=flown.fixes,
                fixes_ok=flown.fixes_ok,
                nav_sigma_end_m=nav_filter.sigma_m,
                nav_error_end_m=float(np.hypot(*nav.error[:2])) if nav else np.nan,
            )
        )
        budget_left_s -= flown.duration_s
        if flown.collision_time_s is not None:
            stop_reason = "collision"
            break  # the vehicle hit the seabed: the mission ends there
        if touches:
            stop_reason = "plan touches the believed mesh"
            break
        if cut:
            stop_reason = "dive budget spent"
            break
        gained = rounds[-1].report.ratio - (rounds[-2].report.ratio if k else onsite.report.ratio)
        if gained < config.min_round_gain and k + 1 < config.rounds:
            stop_reason = "round gain below min_round_gain"
            break
    stage("best images")
    best = best_images(onsite.mesh, images, vehicle, judging, visibility=report.visibility)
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
        stop_reason=stop_reason,
    )
