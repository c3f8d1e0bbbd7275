"""What a planner is given and what it returns: `PlanningProblem`, `Waypoint`, `Plan`, `Planner`."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from replan.geometry import wrap_angle
from replan.mesh import Mesh
from replan.validation import Indices, Instance, Pose, Real, Text, check, validate
from replan.vehicle import Limits, Vehicle

if TYPE_CHECKING:
    from replan.coverage import CoverageReport, Criteria

__all__ = ["PlanningProblem", "Waypoint", "Plan", "Planner", "PLAN_STATUSES"]

#: Every status a plan may carry. ``ok``: a plan from a heuristic or a solver that finished;
#: ``optimal``: every solver stage proved optimality; ``time_limit``: a stage stopped at its time
#: limit and the plan is its best solution; ``empty``: nothing to plan for; ``infeasible``: no
#: plan satisfies the constraints; ``failed``: the planner raised.
PLAN_STATUSES = ("ok", "optimal", "time_limit", "empty", "infeasible", "failed")


#: The hull's least clearance to the believed mesh, metres: the default of every plan and of
#: the transit, and the floor of a risk budget's clearance.
CLEARANCE_M = 0.3


@dataclass(frozen=True, eq=False)
class PlanningProblem:
    """Everything the calculation phase knows when it plans the re-observation.

    Parameters
    ----------
    mesh : Mesh
        The believed mesh, reconstructed on site.
    report : CoverageReport
        Coverage of ``mesh`` by the images taken so far; planners target ``report.uncovered``.
    vehicle : Vehicle
    start : (4,) float64
        Vehicle pose x, y, z, yaw when the calculation phase ends.
    criteria : Criteria
        The evaluator's criteria; a view point covers a face when they hold.
    turn_weight_m_per_rad : float or None
        W of the paper's cost a_ij + W b_ij. None: the vehicle's speed over its yaw rate, so that
        the cost is the duration in metres of surge.
    limits : Limits or None
        Where way points may be: the site's area with the vehicle's altitude window. None: the
        mesh's horizontal extent (the data's) with the vehicle's window
        (:meth:`replan.vehicle.Limits.of`); a mission passes its terrain's
        (:meth:`replan.terrain.Terrain.limits`).
    clearance_m : float
        Distance to keep between the vehicle's hull (``vehicle.hull``, the box at the pose's
        yaw, not the reference point) and the believed mesh, metres: at every view pose, along
        every leg and through every pivot turn, as the plan is flown by the motion model of
        :mod:`replan.motion`.
    time_limit_s : float
        The planner's whole budget, seconds (:class:`planners.pipeline.Budget`): every stage with
        a limit of its own runs for at most what is left of it. 50 s: what an AUV can wait on
        site (the paper's whole calculation phase took 50 s).
    """

    mesh: Mesh
    report: CoverageReport
    vehicle: Vehicle
    start: np.ndarray
    criteria: Criteria
    turn_weight_m_per_rad: float | None = None
    limits: Limits | None = None
    clearance_m: float = CLEARANCE_M
    time_limit_s: float = 50.0

    #: The declarations of the parameters (:mod:`replan.validation`).
    _constraints: ClassVar = {
        "mesh": Instance(Mesh),
        "report": Instance("replan.coverage:CoverageReport"),
        "vehicle": Instance(Vehicle),
        "start": Pose(),
        "criteria": Instance("replan.coverage:Criteria"),
        "turn_weight_m_per_rad": Real(0.0, 1e6, none=True),
        "limits": Instance(Limits, none=True),
        "clearance_m": Real(0.0, 10.0),
        # a day: the planners' stages each stop at what is left of it
        "time_limit_s": Real(0.0, 86_400.0, closed="right"),
    }

    def __post_init__(self) -> None:
        validate(self)
        if self.limits is None:
            b = self.mesh.bounds
            area = (b[0, 0], b[1, 0], b[0, 1], b[1, 1])
            object.__setattr__(self, "limits", Limits.of(area, self.vehicle))
        if self.turn_weight_m_per_rad is None:
            w = self.vehicle.speed_mps / self.vehicle.yaw_rate_rps
            object.__setattr__(self, "turn_weight_m_per_rad", float(w))
        if self.report.covered.shape[0] != self.mesh.n_faces:
            raise ValueError(
                f"the coverage report has {self.report.covered.shape[0]} faces but the mesh has "
                f"{self.mesh.n_faces}"
            )

    @property
    def W(self) -> float:  # noqa: N802 - the paper's name
        """The turning weight W, metres per radian."""
        return float(self.turn_weight_m_per_rad)

    @property
    def uncovered(self) -> np.ndarray:
        """(U,) int64: faces not yet covered."""
        return self.report.uncovered

    def check_plan(self, plan: Plan) -> None:
        """Check what only the problem can: each way point's camera is one of the vehicle's and
        its faces are faces of the mesh (a :class:`Waypoint` knows neither).

        Raises
        ------
        ValueError
            Naming the first way point that breaks either, and the planner.
        """
        known = self.vehicle.camera_names
        for i, w in enumerate(plan.waypoints):
            if w.camera not in known:
                raise ValueError(
                    f"plan of {plan.planner!r}: way point {i} is for camera {w.camera!r}, "
                    f"which vehicle {self.vehicle.name!r} does not have; its cameras: "
                    f"{', '.join(known)}"
                )
            if w.faces.size and w.faces.max() >= self.mesh.n_faces:
                raise ValueError(
                    f"plan of {plan.planner!r}: way point {i} is meant for face "
                    f"{int(w.faces.max())}, but the mesh has {self.mesh.n_faces} faces"
                )


@dataclass(frozen=True, eq=False)
class Waypoint:
    """A pose to fly to and image from.

    Parameters
    ----------
    x, y, z : float
        Position, metres (z up).
    yaw : float
        Heading, radians, wrapped to (-pi, pi].
    camera : str
        The camera this view point is for (a name; that the vehicle has it is checked where the
        vehicle is known, :meth:`PlanningProblem.check_plan`).
    faces : (k,) int64
        Faces of the believed mesh this way point is meant to cover (with ``camera``): whole
        non-negative numbers (1.7 is an error, not face 1; that they are below the mesh's face
        count is checked by :meth:`PlanningProblem.check_plan`).
    """

    x: float
    y: float
    z: float
    yaw: float
    camera: str
    faces: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    _constraints: ClassVar = {
        "x": Real(),
        "y": Real(),
        "z": Real(),
        "yaw": Real(),
        "camera": Text(),
        "faces": Indices(),
    }

    def __post_init__(self) -> None:
        validate(self)
        object.__setattr__(self, "yaw", float(wrap_angle(self.yaw)))

    @property
    def pose(self) -> np.ndarray:
        """(4,) float64: x, y, z, yaw."""
        return np.array([self.x, self.y, self.z, self.yaw])

    @property
    def position(self) -> np.ndarray:
        """(3,) float64."""
        return np.array([self.x, self.y, self.z])


@dataclass(frozen=True, eq=False)
class Plan:
    """A planner's answer: way points in flying order and the transit to each.

    Parameters
    ----------
    planner : str
        Registered name of the planner that made it.
    params : dict
        The planner's parameters, for the record.
    start : (4,) float64
        The pose the plan starts from.
    waypoints : tuple of Waypoint
        In flying order.
    legs : tuple of (k_i, 3) float64
        Leg i is the transit polyline from the previous way point (``start`` for i = 0) to way
        point i, both ends included.
    status : str
        One of :data:`PLAN_STATUSES`.
    stats : dict
        Per stage (``group``, ``viewpoints``, ``select``, ``order``, ``refine``, ``transit``, ...):
        a dict with its wall-clock ``time_s`` and what it reports (``status``, ``bound``,
        ``gap``, counts); see :class:`planners.pipeline.Recorder`.
    notes : tuple of str
        What the planner wants a reader to know (a fallback it took, a limit it hit).
    min_clearance_m : float
        Smallest distance from the hull to the believed mesh while the plan is flown (each leg
        at the heading held along it, then the pivot turn at its way point), a lower bound at
        most the measure's precision below the truth and capped (1 m for the registered
        planners); <= 0 is a contact; inf if unknown or no legs.
    """

    planner: str
    params: dict[str, Any]
    start: np.ndarray
    waypoints: tuple[Waypoint, ...] = ()
    legs: tuple[np.ndarray, ...] = ()
    status: str = "ok"
    stats: dict[str, dict[str, Any]] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    min_clearance_m: float = float("inf")

    def __post_init__(self) -> None:
        object.__setattr__(self, "waypoints", tuple(self.waypoints))
        object.__setattr__(self, "notes", tuple(self.notes))
        object.__setattr__(self, "start", check("start", self.start, Pose(), "Plan"))
        if self.status not in PLAN_STATUSES:
            raise ValueError(f"unknown plan status {self.status!r}; known: {PLAN_STATUSES}")
        legs = tuple(np.asarray(leg, np.float64).reshape(-1, 3) for leg in self.legs)
        if not legs and self.waypoints:
            pts = self._points()
            legs = tuple(np.stack([a, b]) for a, b in zip(pts[:-1], pts[1:], strict=True))
        if len(legs) != len(self.waypoints):
            raise ValueError(
                f"a plan needs one leg per way point; got {len(legs)} legs for "
                f"{len(self.waypoints)} way points"
            )
        points = self._points()
        for i, leg in enumerate(legs):
            if leg.shape[0] < 2:
                raise ValueError(f"leg {i} has {leg.shape[0]} points; a leg needs both ends")
            if not (
                np.allclose(leg[0], points[i], atol=1e-6)
                and np.allclose(leg[-1], points[i + 1], atol=1e-6)
            ):
                raise ValueError(f"leg {i} does not run from {points[i]} to {points[i + 1]}")
        object.__setattr__(self, "legs", legs)

    def _points(self) -> np.ndarray:
        return np.vstack([self.start[:3], *[w.position for w in self.waypoints]])

    @property
    def stage_times_s(self) -> dict[str, float]:
        """Wall-clock time of each stage, seconds (from :attr:`stats`)."""
        return {stage: float(entry.get("time_s", 0.0)) for stage, entry in self.stats.items()}

    @property
    def n_waypoints(self) -> int:
        return len(self.waypoints)

    @property
    def is_empty(self) -> bool:
        return not self.waypoints

    @property
    def poses(self) -> np.ndarray:
        """(n, 4) float64 poses of the way points in flying order."""
        if not self.waypoints:
            return np.zeros((0, 4))
        return np.stack([w.pose for w in self.waypoints])

    def summary(self) -> str:
        """One line for people: planner, status, way point count, notes."""
        notes = f"; {'; '.join(self.notes)}" if self.notes else ""
        return f"{self.planner}: {self.status}, {self.n_waypoints} way points{notes}"


@runtime_checkable
class Planner(Protocol):
    """A re-planning method. ``__init__`` only stores parameters; all work happens in ``plan``.

    A planner never scores itself: coverage comes from :mod:`replan.coverage` and cost from
    :func:`replan.cost.plan_cost`, the same for every planner.

    Attributes
    ----------
    name : str
        The name the planner is registered under.
    Params : type
        Its parameters' dataclass: ``Params(**values)`` validates them (the registry and the
        experiment runner check parameters with it before any run).
    params : Params
        This planner's parameters.
    """

    name: str
    Params: type
    params: Any

    def plan(self, problem: PlanningProblem, seed: int = 0) -> Plan:
        """Plan the re-observation; must not mutate ``problem``; same seed, same plan."""
        ...
