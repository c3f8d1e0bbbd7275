"""The one planner skeleton: a planner is a named composition of stages.

Every planner runs the same steps on a :class:`~replan.planning.PlanningProblem`::

    group the uncovered faces -> candidates -> selection -> ordering
        -> claim faces -> [refinement] -> transit -> Plan

Each step is a stage object with one protocol (below); a planner is a :class:`Pipeline` of
them, registered under a name (:mod:`planners.registry`), as scikit-learn's ``Pipeline`` chains
estimators and PyVRP plugs operators into its search. A stage is a frozen dataclass: its fields
are its parameters, so a pipeline's parameters are the union of its stages' (each name owned by
one stage) and ``planners.make(name, min_cover=6)`` routes a keyword to the stage that owns it.

Two things every stage shares:

- :class:`~planners.budget.Budget`: the problem's ``time_limit_s``, started when planning
  starts, the one clock of the plan: a solver gets ``budget.seconds(its own limit)``, a loop
  asks ``budget.spent()``, a sub-task gets ``budget.child(...)``.
- :class:`Recorder`: times each stage and keeps what it reports (status, bound, gap, counts) as
  structured statistics, ``Plan.stats[stage]``; ``Plan.stage_times_s`` is derived from them.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from planners.budget import Budget, chunks
from planners.giveup import STATS_PREFIX, Sampling, classify_unobservable
from planners.grouping import group_faces
from planners.transit import surely_too_close
from planners.viewpoints import ViewCandidates
from replan.clearance import ClearanceField
from replan.planning import Plan, PlanningProblem, Waypoint

__all__ = [
    "Budget",
    "Recorder",
    "Grouping",
    "Selection",
    "Tour",
    "Legs",
    "Candidates",
    "Selector",
    "Ordering",
    "Transit",
    "Refinement",
    "Pipeline",
    "ROLES",
]

#: The stage roles of a pipeline, in the order they run.
ROLES = ("grouping", "candidates", "selection", "ordering", "refinement", "transit")


#: The share of the planning budget an ordering's search leaves for the transit: the straight
#: transit of cost-benefit's 539 way points on field100 measured its legs and lifted those too
#: close in 6-14 s (of a 50 s budget), and stopped lifting, leaving legs too close, when the
#: search had taken all that was left.
TRANSIT_SHARE = 0.2


#: The share of the planning budget the candidates (and the classification of the faces they
#: leave without a view point) may take, the rest kept for the stages after them: at 1 s they
#: took all of it on `vents` and the transit then had nothing left to measure its legs with
#: (field100's candidates, the largest measured, take 14 s of 50 s).
CANDIDATES_SHARE = 0.5


def search_budget(budget: Budget) -> Budget:
    """An ordering search's budget: what is left less :data:`TRANSIT_SHARE` of the whole,
    kept for the transit after it."""
    return budget.child(reserve_s=TRANSIT_SHARE * budget.time_limit_s)


class Recorder:
    """Times each stage and keeps its statistics and notes for the plan."""

    def __init__(self) -> None:
        self.stats: dict[str, dict[str, Any]] = {}
        self.notes: list[str] = []
        self._current: dict[str, Any] | None = None

    @contextmanager
    def stage(self, name: str) -> Iterator[dict[str, Any]]:
        """Time the block as stage ``name``; the block (the skeleton with the dictionary it is
        given, a stage object with :meth:`report`) adds what the stage reports (status,
        counts). A stage recorded twice accumulates its time."""
        entry = self.stats.setdefault(name, {"time_s": 0.0})
        outer, self._current = self._current, entry
        clock = time.perf_counter()
        try:
            yield entry
        finally:
            entry["time_s"] += time.perf_counter() - clock
            self._current = outer

    def report(self, **fields: Any) -> None:
        """Add ``fields`` (``status``, a bound, counts) to the statistics of the stage being
        timed: a stage object reports without knowing the name the skeleton gives it.

        Raises
        ------
        RuntimeError
            Outside :meth:`stage`.
        """
        if self._current is None:
            raise RuntimeError("Recorder.report outside a stage: wrap the call in stage(name)")
        self._current.update(fields)

    def note(self, text: str) -> None:
        """Something a reader should know (a limit hit, views dropped)."""
        self.notes.append(text)

    def status(self) -> str:
        """The plan's status from its stages': ``failed`` if a stage failed (e.g. a transit leg
        with no free path), else ``infeasible`` if one found its constraints broken (a leg
        through the believed mesh), else ``time_limit`` if one stopped at its limit, else
        ``ok``."""
        statuses = {entry.get("status") for entry in self.stats.values()}
        for status in ("failed", "infeasible", "time_limit"):
            if status in statuses:
                return status
        return "ok"


#: The candidate stages a pipeline's ``candidates`` parameter names (filled by
#: :mod:`planners.catalog`): e.g. the paper's selection and ordering on the rich candidates, so
#: that a comparison separates what candidates buy from what selection and ordering buy.
CANDIDATE_STAGES: dict[str, Any] = {}

# -- what flows between stages ------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Selection:
    """The candidates a selection kept.

    Attributes
    ----------
    groups : list of (k_g,) int64
        Rows of the candidates chosen, one array per face group when the selection works per
        group (the paper's screening), else one array.
    claims : list of lists of (m,) int64, or None
        Per chosen row (same nesting as ``groups``), the faces it is meant for; None: each way
        point claims the faces it covers first along the flown order.
    face_groups : list of (k_g,) int64, or None
        The face group each entry of ``groups`` was chosen for (None: not per group).
    """

    groups: list[np.ndarray]
    claims: list[list[np.ndarray]] | None = None
    face_groups: list[np.ndarray] | None = None

    @property
    def rows(self) -> np.ndarray:
        """(k,) int64: every chosen row, group after group."""
        if not self.groups:
            return np.zeros(0, np.int64)
        return np.concatenate(self.groups).astype(np.int64)

    def only(self, keep: np.ndarray) -> Selection:
        """The selection restricted to the rows where ``keep`` (aligned with :attr:`rows`)."""
        keep = np.asarray(keep, bool)
        out, claims, at = [], [] if self.claims is not None else None, 0
        for i, g in enumerate(self.groups):
            k = keep[at : at + g.size]
            out.append(g[k])
            if claims is not None:
                claims.append([c for c, kept in zip(self.claims[i], k, strict=True) if kept])
            at += g.size
        return dataclasses.replace(self, groups=out, claims=claims)


@dataclass(frozen=True, eq=False)
class Tour:
    """An ordering's answer: candidate rows in flying order, the heading flown at each, and,
    when the ordering kept the selection's claims, the faces each is meant for."""

    rows: np.ndarray
    yaw: np.ndarray
    claims: list[np.ndarray] | None = None


@dataclass(frozen=True, eq=False)
class Legs:
    """A transit's answer: one polyline per way point and the hull's swept clearance on each."""

    legs: tuple[np.ndarray, ...]
    clearance: np.ndarray


# -- the stage protocols ------------------------------------------------------------------------


class Candidates(Protocol):
    """Candidate view points for the faces planned for."""

    def candidates(
        self, problem: PlanningProblem, faces: np.ndarray, budget: Budget, record: Recorder
    ) -> ViewCandidates: ...


class Selector(Protocol):
    """Which candidates to fly to (a set cover, Algorithm 1's screening, ...)."""

    def select(
        self,
        problem: PlanningProblem,
        cands: ViewCandidates,
        groups: list[np.ndarray],
        budget: Budget,
        record: Recorder,
    ) -> Selection: ...


class Ordering(Protocol):
    """In which order, and at which heading, to fly the selected candidates. ``distances`` is
    the transit's (k + 1, k + 1) length matrix over the start and ``selection.rows``, or None
    for straight lines."""

    def order(
        self,
        problem: PlanningProblem,
        cands: ViewCandidates,
        selection: Selection,
        distances: np.ndarray | None,
        budget: Budget,
        record: Recorder,
    ) -> Tour: ...


class Transit(Protocol):
    """How the vehicle gets from one way point to the next.

    ``prepare`` builds what the transit needs for a problem (its free space, say) and returns the
    transit bound to it; ``admissible`` says which poses it can reach at all (candidates
    elsewhere are left out before selection); ``routes_around`` says whether its legs may leave
    the straight line, and then ``distances`` gives the transit lengths the ordering prices
    (infinite: unreachable); ``legs`` plans the legs of the ordered way points.
    """

    routes_around: bool

    def prepare(self, problem: PlanningProblem) -> Transit: ...

    def admissible(self, poses: np.ndarray) -> np.ndarray: ...

    def distances(
        self,
        problem: PlanningProblem,
        positions: np.ndarray,
        seed: int,
        budget: Budget,
        record: Recorder,
    ) -> np.ndarray | None: ...

    def legs(
        self,
        problem: PlanningProblem,
        poses: np.ndarray,
        seed: int,
        budget: Budget,
        record: Recorder,
    ) -> Legs: ...


class Refinement(Protocol):
    """Moves the ordered way points to shorten the path (each keeps its faces)."""

    def refine(
        self,
        problem: PlanningProblem,
        plan: Plan,
        transit: Transit,
        budget: Budget,
        record: Recorder,
    ) -> Plan: ...


# -- the grouping stage (every pipeline's first) ---------------------------------------------------


@dataclass(frozen=True)
class Grouping:
    """The faces planned for: the uncovered ones, in groups of faces sharing an edge or closer
    than ``group_link_m`` (centre to centre); groups of less than ``min_group_area_m2`` are
    dropped (the paper's area threshold, Fig. 4 step 1). ``tile_m`` (None: the site whole)
    plans them in square tiles of that side, ``tile_workers`` at once
    (:func:`planners.tiling.plan_in_tiles`)."""

    group_link_m: float = 0.3
    min_group_area_m2: float = 0.02
    tile_m: float | None = None
    tile_workers: int = 1

    def __post_init__(self) -> None:
        # declared beside group_faces and plan_in_tiles
        from planners.grouping import GROUPING_CONSTRAINTS
        from planners.tiling import TILING_CONSTRAINTS
        from replan.validation import validate

        validate(self, GROUPING_CONSTRAINTS | TILING_CONSTRAINTS)

    def groups(self, problem: PlanningProblem) -> list[np.ndarray]:
        return group_faces(
            problem.mesh, problem.uncovered, self.group_link_m, self.min_group_area_m2
        )


# -- the skeleton -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Pipeline:
    """A planner: a name and its stages (see the module docstring).

    ``transit`` is given unprepared; :meth:`plan` prepares it for each problem. The stages'
    composition is checked when the pipeline is made: an ordering that tours on straight legs
    (``straight_only``) needs a transit that does not route around (``routes_around``).

    Raises
    ------
    ValueError
        For stages that do not compose, naming both.
    """

    name: str
    candidates: Any
    selection: Any
    ordering: Any
    transit: Any
    refinement: Any = None
    grouping: Grouping = field(default_factory=Grouping)

    def __post_init__(self) -> None:
        if getattr(self.ordering, "straight_only", False) and self.transit.routes_around:
            raise ValueError(
                f"pipeline {self.name!r}: {type(self.ordering).__name__} tours on straight legs, "
                f"but {type(self.transit).__name__} routes around obstacles; use StraightTransit"
            )

    def stages(self) -> dict[str, Any]:
        """The stages by role, in running order (None roles left out)."""
        out = {role: getattr(self, role) for role in ROLES}
        return {role: stage for role, stage in out.items() if stage is not None}

    def param_fields(self) -> dict[str, tuple[str, dataclasses.Field]]:
        """Tunable parameter name -> (the role of the stage that owns it, its field)."""
        owned: dict[str, tuple[str, dataclasses.Field]] = {}
        stages = self.stages()
        stages["grouping"] = stages.pop("grouping")  # listed last: rarely tuned
        for role, stage in stages.items():
            for f in dataclasses.fields(stage):
                if f.name in _fixed(stage):
                    continue
                if f.name in owned:
                    raise ValueError(
                        f"pipeline {self.name!r}: parameter {f.name!r} belongs to both the "
                        f"{owned[f.name][0]} and the {role} stage"
                    )
                owned[f.name] = (role, f)
        return owned

    @property
    def candidates_kind(self) -> str:
        """The name of the candidate stage (a key of :data:`CANDIDATE_STAGES`, or its class)."""
        for kind, stage in CANDIDATE_STAGES.items():
            if type(stage) is type(self.candidates):
                return kind
        return type(self.candidates).__name__

    def param_values(self) -> dict[str, Any]:
        """Every tunable parameter with its value: ``candidates`` (which candidate stage),
        then stage by stage."""
        return {"candidates": self.candidates_kind} | {
            name: getattr(getattr(self, role), name)
            for name, (role, _) in self.param_fields().items()
        }

    @property
    def Params(self) -> type:  # noqa: N802 - the Planner protocol's name
        """This planner's parameters as one dataclass whose defaults are its current values;
        ``Params(**values)`` validates them through the stages that own them."""
        values = self.param_values()
        fields = (("candidates", str, values.pop("candidates")),) + tuple(
            (name, f.type, value)
            for (name, (_, f)), value in zip(
                self.param_fields().items(), values.values(), strict=True
            )
        )
        return _params_class(self, fields)

    @property
    def params(self) -> Any:
        """This planner's parameters (a :attr:`Params`)."""
        return self.Params(**self.param_values())

    def with_params(self, params: Mapping[str, Any]) -> Pipeline:
        """The pipeline with some parameters changed (each stage re-validates its own).

        ``candidates`` (a key of :data:`CANDIDATE_STAGES`) replaces the candidate stage by that
        one at its defaults, before the other parameters are set (so they may be its own).

        Raises
        ------
        KeyError
            For a parameter no stage has, listing the valid ones.
        ValueError
            For candidates no stage is registered as.
        """
        params = dict(params)
        kind = params.pop("candidates", None)
        if kind is not None and kind != self.candidates_kind:
            if kind not in CANDIDATE_STAGES:
                raise ValueError(
                    f"unknown candidates {kind!r}; known: {', '.join(CANDIDATE_STAGES)}"
                )
            swapped = dataclasses.replace(self, candidates=CANDIDATE_STAGES[kind])
            # the old stage's parameters at their values (a whole Params passes them all) go
            # with it; one changed, or unknown to both, is still an error below
            old, new = vars(self.candidates), swapped.param_fields()
            params = {k: v for k, v in params.items() if k in new or k not in old or old[k] != v}
            return swapped.with_params(params)
        fields = self.param_fields()
        unknown = sorted(set(params) - set(fields))
        if unknown:
            raise KeyError(
                f"planner {self.name!r} has no parameter {', '.join(map(repr, unknown))}; "
                f"its parameters: {', '.join(fields)}"
            )
        changes: dict[str, dict[str, Any]] = {}
        for name, value in params.items():
            changes.setdefault(fields[name][0], {})[name] = value
        return dataclasses.replace(
            self,
            **{role: dataclasses.replace(getattr(self, role), **c) for role, c in changes.items()},
        )

    def record(self) -> dict[str, Any]:
        """What ``Plan.params`` records: each role's stage, then every parameter."""
        stages = {role: _describe(stage) for role, stage in self.stages().items()}
        return {"stages": stages} | self.param_values()

    def plan(self, problem: PlanningProblem, seed: int = 0, budget: Budget | None = None) -> Plan:
        """Run the stages on ``problem`` within ``budget`` (default: ``problem.time_limit_s``
        from now); same seed, same plan unless the budget stops a stage. With ``tile_m`` set
        and the uncovered faces in more than one tile, the site is planned in tiles
        (:func:`planners.tiling.plan_in_tiles`)."""
        tile_m = self.grouping.tile_m
        if tile_m is not None:
            from planners.tiling import plan_in_tiles, spans_tiles

            if spans_tiles(problem, tile_m):
                return plan_in_tiles(self, problem, seed, tile_m, self.grouping.tile_workers)
        budget = Budget(problem.time_limit_s) if budget is None else budget
        record = Recorder()
        with record.stage("start") as entry:
            trouble = _start_trouble(problem)
            if trouble:
                entry["status"] = "infeasible"
        if trouble:
            record.note(trouble)
            return self._empty(problem, record, "infeasible")

        with record.stage("group") as entry:
            groups = self.grouping.groups(problem)
            entry["groups"] = len(groups)
        faces = np.concatenate(groups) if groups else np.zeros(0, np.int64)
        if faces.size == 0:
            return self._empty(problem, record)
        transit = self.transit.prepare(problem)

        left_out = 0
        with record.stage("viewpoints") as entry:
            share = budget.child(CANDIDATES_SHARE)
            cands = self.candidates.candidates(problem, faces, share, record)
            if cands.n:
                free = transit.admissible(cands.poses)
                if not free.all():
                    record.note(
                        f"{int((~free).sum())} of {cands.n} candidates left out: the transit "
                        "cannot reach them (the hull's turning circle there is not free)"
                    )
                    cands = cands.subset(free, faces)
                    left_out = entry["left_out"] = int((~free).sum())
            entry["candidates"] = cands.n
            entry["unobservable_faces"] = int(cands.unobservable.size)
        if cands.unobservable.size:
            with record.stage("viewpoints") as entry:
                record.note(_give_up(problem, self.candidates, cands.unobservable, share, entry))
        if cands.n == 0:
            # candidates there were, but the transit reaches none: faces remain, no plan
            return self._empty(problem, record, "infeasible" if left_out else "empty")

        with record.stage("select") as entry:
            selection = self.selection.select(problem, cands, groups, budget, record)
            entry["selected"] = int(selection.rows.size)
        if selection.rows.size == 0:
            return self._empty(problem, record)

        distances = None
        if transit.routes_around:
            with record.stage("transit_matrix") as entry:
                nodes = np.vstack([problem.start[None, :3], cands.poses[selection.rows, :3]])
                distances = transit.distances(problem, nodes, seed, budget, record)
                reachable = np.isfinite(distances[0, 1:])
                entry["unreachable"] = int((~reachable).sum())
            if not reachable.all():
                record.note(
                    f"{int((~reachable).sum())} selected views are unreachable in the free "
                    "space and are dropped"
                )
                keep = np.concatenate([[True], reachable])
                selection, distances = selection.only(reachable), distances[np.ix_(keep, keep)]
            if selection.rows.size == 0:
                entry["status"] = "infeasible"
                return self._empty(problem, record, "infeasible")

        with record.stage("order") as entry:
            tour = self.ordering.order(problem, cands, selection, distances, budget, record)
            entry["waypoints"] = int(tour.rows.size)
        plan = Plan(
            self.name,
            self.record(),
            problem.start,
            _waypoints(problem, cands, tour),
            status=record.status(),
            stats=record.stats,
            notes=tuple(record.notes),
        )

        if self.refinement is not None:
            with record.stage("refine"):
                plan = self.refinement.refine(problem, plan, transit, budget, record)
        with record.stage("transit") as entry:
            plan, legs, unmeasured = _flown(
                plan, transit.legs(problem, plan.poses, seed, budget, record)
            )
            dropped = 0
            left_once: set[bytes] = set()
            while True:
                # a way point the transit reaches only closer than the clearance is dropped,
                # its faces with it, while others remain: a plan that keeps its clearance and
                # images less (each round drops at least one, and the legs to their
                # successors are new). Once the budget is spent there is no round more: the
                # plan ends before its first leg too close, which keeps the clearance at once
                short = surely_too_close(legs.clearance, problem.clearance_m)
                if short.any() and budget.spent():
                    first = int(np.flatnonzero(short)[0])
                    dropped += plan.n_waypoints - first
                    plan = dataclasses.replace(plan, waypoints=plan.waypoints[:first], legs=())
                    legs, short = Legs(legs.legs[:first], legs.clearance[:first]), short[:first]
                    entry["status"] = "time_limit"
                    record.note(
                        f"transit: the budget ran out; the plan ends before leg {first}, the "
                        "first too close"
                    )
                    break
                if not short.any() or short.all():
                    break
                drop = repair_drops(plan.waypoints, short, left_once)
                kept = tuple(w for w, d in zip(plan.waypoints, drop, strict=True) if not d)
                plan = dataclasses.replace(plan, waypoints=kept, legs=())
                dropped += int(drop.sum())
                plan, legs, cut = _flown(
                    plan, transit.legs(problem, plan.poses, seed, budget, record)
                )
                unmeasured += cut
            if unmeasured:
                entry["status"], entry["unmeasured"] = "time_limit", unmeasured
                record.note(
                    f"transit: the budget ran out measuring the legs; {unmeasured} way points "
                    "after the last leg measured are not flown"
                )
            if dropped:
                entry["dropped"] = dropped
                record.note(
                    f"{dropped} way points dropped: the transit reached them only closer than "
                    f"{problem.clearance_m} m to the believed mesh"
                )
            close = int(short.sum())  # the loop ends having judged the legs it leaves
            entry["legs_too_close"] = close
            through = np.flatnonzero(legs.clearance <= 0)
            if through.size:
                entry["status"] = "infeasible"
                record.note(f"legs {through.tolist()} pass through the believed mesh")
        if close:
            record.note(
                f"{close} legs bring the hull closer than {problem.clearance_m} m to the mesh"
            )
        return dataclasses.replace(
            plan,
            legs=legs.legs,
            status=record.status(),
            stats=record.stats,
            notes=tuple(record.notes),
            min_clearance_m=float(legs.clearance.min()) if legs.legs else np.inf,
        )

    def _empty(self, problem: PlanningProblem, record: Recorder, status: str = "empty") -> Plan:
        """Nothing to fly: the plan any stage ends with when its output is empty; ``empty``
        when there is nothing (worth, by the planner's rule) planning for, ``infeasible`` when
        faces remain that no admissible plan reaches; a stage's own status (``time_limit``:
        the budget ran out before anything was found) overrides ``empty``."""
        if status == "empty" and record.status() != "ok":
            status = record.status()
        return Plan(
            self.name,
            self.record(),
            problem.start,
            status=status,
            stats=record.stats,
            notes=tuple(record.notes),
        )


@functools.cache
def _params_class(pipeline: Pipeline, fields: tuple) -> type:
    """The dataclass of a pipeline's parameters (one class per pipeline and defaults)."""

    def validate(params) -> None:
        pipeline.with_params(dataclasses.asdict(params))

    return dataclasses.make_dataclass(
        f"{pipeline.name}Params",
        [(name, kind, field(default=value)) for name, kind, value in fields],
        namespace={"__post_init__": validate},
        frozen=True,
    )


def _flown(plan: Plan, legs: Legs) -> tuple[Plan, Legs, int]:
    """The plan as far as ``legs`` reach, and how many way points that leaves out: a transit
    stopped by the budget returns legs only as far as it measured them, and a way point with
    no leg to it is not flown."""
    n = len(legs.legs)
    cut = plan.n_waypoints - n
    if cut:
        plan = dataclasses.replace(plan, waypoints=plan.waypoints[:n], legs=())
    return plan, legs, cut


def repair_drops(waypoints: tuple, short: np.ndarray, left_once: set[bytes]) -> np.ndarray:
    """(n,) bool: the way points a repair round drops for its legs too close (``short``, leg i
    into way point i): each such leg's way point, unless a leg from the same way point before
    it was too close in an earlier round (``left_once``: the departures that cost their
    destination once, added to). A way point that two legs in turn cannot leave within the
    clearance is dropped itself, not each of its successors in turn: on `vents` (sea, seed 3)
    `cost-benefit` dropped the 18 way points after one, one repair round each. The start is
    never dropped."""
    drop = np.zeros(len(waypoints), bool)
    for i in np.flatnonzero(short):
        if i > 0:
            departure = waypoints[i - 1].pose.tobytes()
            if departure in left_once:
                drop[i - 1] = True
                continue
            left_once.add(departure)
        drop[i] = True
    return drop


def _give_up(
    problem: PlanningProblem,
    stage: Any,
    unobservable: np.ndarray,
    budget: Budget,
    entry: dict[str, Any],
) -> str:
    """Why the faces without a usable view point have none (:func:`planners.giveup.
    classify_unobservable`, over the poses the candidate ``stage`` tries), counted into the
    viewpoints stage's ``entry`` as ``giveup_<category>``; the note saying so. They are
    classified in chunks of :data:`GIVEUP_CHUNK` while the budget lasts (each face on its own,
    so the chunks change no answer); those left when it is spent count as ``giveup_skipped``."""
    n, done = int(unobservable.size), 0
    counts: dict[str, int] = {}
    if not budget.spent():  # the first chunk is taken whatever the budget: not here
        for part in chunks(n, GIVEUP_CHUNK, budget.spent):
            giveup = classify_unobservable(problem, unobservable[part], Sampling.of(stage))
            for category, count in giveup.counts.items():
                counts[category] = counts.get(category, 0) + count
            done = part.stop
    for category, count in counts.items():
        entry[f"{STATS_PREFIX}{category}"] = count
    if done < n:
        entry[f"{STATS_PREFIX}skipped"] = n - done
    if done == 0:
        return f"{n} faces have no usable view point (not classified: the budget is spent)"
    shown = ", ".join(f"{c} {k}" for k, c in counts.items() if c) or "none"
    skipped = f"; {n - done} not classified: the budget is spent" if done < n else ""
    return f"{n} faces have no usable view point: {shown}{skipped}"


#: Faces classified per call of the give-up classification (the budget is asked between calls).
GIVEUP_CHUNK = 256


def _start_trouble(problem: PlanningProblem) -> str:
    """Why the vehicle cannot start where the problem says it is, or ``""``: its reference point
    beneath the believed surface, or its hull touching it."""
    start = problem.start[None]
    if problem.mesh.beneath_surface(start[:, :3])[0]:
        return f"the start {np.round(problem.start, 3).tolist()} lies beneath the believed mesh"
    field = ClearanceField(problem.mesh, cap_m=0.05 + problem.vehicle.hull.reach_m)
    if field.hull_clearance(problem.vehicle.hull, start, cap_m=0.05)[0] <= 0:
        return f"the hull at the start {np.round(problem.start, 3).tolist()} touches the mesh"
    return ""


def _fixed(stage: Any) -> tuple[str, ...]:
    """A stage's fields that name what it is (its method, class attribute ``FIXED``), set by
    the pipeline's definition, not parameters a user tunes."""
    return getattr(type(stage), "FIXED", ())


def _describe(stage: Any) -> str:
    """A stage's class with its fixed fields: ``SetCover(method='ilp')``."""
    args = ", ".join(f"{name}={getattr(stage, name)!r}" for name in _fixed(stage))
    return f"{type(stage).__name__}({args})"


def _waypoints(problem: PlanningProblem, cands: ViewCandidates, tour: Tour) -> tuple:
    """Way points in flying order; each is meant for the faces the tour claims for it, or
    (without claims) the faces it covers first along the path."""
    claimed = np.zeros(problem.mesh.n_faces, bool)
    out = []
    for i, (row, yaw) in enumerate(zip(tour.rows, tour.yaw, strict=True)):
        if tour.claims is not None:
            mine = tour.claims[i]
        else:
            mine = cands.visibility[row].indices
            mine = mine[~claimed[mine]]
            claimed[mine] = True
        x, y, z = cands.poses[row, :3]
        out.append(Waypoint(x, y, z, yaw, camera=str(cands.cameras[row]), faces=np.sort(mine)))
    return tuple(out)
