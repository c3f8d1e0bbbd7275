"""Single transit legs planned with OMPL's RRT-Connect through the free space of
:mod:`planners.free_space`, and their strict re-validation.

This is the one module of the project that imports ``ompl`` (the 2.x nanobind bindings).

A leg is straight when the straight segment is free; otherwise OMPL plans it, the path is
simplified, and the result is accepted only if it passes a strict re-validation
(:func:`planners.free_space.validate_path`) at a finer resolution than the planner used.

Reproducibility: OMPL draws every random number from generators seeded by one process-wide seed
generator, ``ompl::RNG::setSeed``. The 2.0.1 bindings do not expose that static function, so it
is called through ``ctypes`` on the ``libompl.so`` the bindings load (bindings that expose
``RNG.setSeed`` are used directly). Seeding before each plan and building every OMPL object after
it makes RRT-Connect with path simplification give the same path for the same seed whenever it
solves within its work limit (``TransitParams.max_checks`` motion checks: a count, not seconds,
so the same seed gives the same leg on any machine at any load). Only the plan's budget
(:mod:`planners.budget`) stops a search by the clock, and a leg it stops says so
(``time_limit``).

Speed: OMPL's default motion validator calls the Python state checker once per state; here a
motion is checked in one vectorised call (:class:`_SegmentMotionValidator`).
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from planners.budget import Budget
from planners.free_space import (
    FreeSpace,
    TransitParams,
    check_space_params,
    sample_polyline,
    validate_path,
)

__all__ = [
    "LEG_STATUSES",
    "LegResult",
    "plan_leg",
    "plan_legs",
]

LEG_STATUSES = ("straight", "planned", "failed", "time_limit")


def _as_point(point: np.ndarray, name: str) -> np.ndarray:
    p = np.asarray(point, np.float64)
    if p.shape not in ((3,), (4,)):
        raise ValueError(f"{name} must be a (3,) position or (4,) pose; got shape {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError(f"{name} must be finite; got {p.tolist()}")
    return p[:3].copy()


def _path_length(path: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


# -- OMPL ---------------------------------------------------------------------------------------
@contextlib.contextmanager
def _quiet_ompl() -> Iterator[None]:
    """OMPL logs every plan at INFO level; keep warnings and errors only, then restore."""
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_WARN)
    try:
        yield
    finally:
        ou.setLogLevel(level)


@functools.cache
def _seed_setter() -> Callable[[int], None]:
    """``ompl::RNG::setSeed``: from the bindings if they have it, else from ``libompl.so``."""
    if hasattr(ou.RNG, "setSeed"):
        return ou.RNG.setSeed
    import ompl

    path = Path(ompl.__file__).parent / "libompl.so"
    try:
        fn = ctypes.CDLL(str(path))["_ZN4ompl3RNG7setSeedEm"]  # setSeed(std::uint_fast32_t)
    except (OSError, AttributeError) as exc:
        raise RuntimeError(
            f"cannot seed OMPL: its bindings lack RNG.setSeed and {path} does not export "
            "ompl::RNG::setSeed; without it planned legs are not reproducible"
        ) from exc
    fn.argtypes = [ctypes.c_ulong]
    fn.restype = None
    return fn


def _set_ompl_seed(seed: int) -> None:
    """Reseed OMPL's process-wide seed generator (every RNG created afterwards follows it)."""
    setter = _seed_setter()
    level = ou.getLogLevel()
    # OMPL logs an error when reseeding after the first RNG was made, yet reseeds all the same.
    ou.setLogLevel(ou.LOG_NONE)
    try:
        setter(int(seed))
    finally:
        ou.setLogLevel(level)


def _ompl_seed(seed: int, *keys: int) -> int:
    """A seed in [1, 2**31 - 1] for OMPL (0 is not allowed) derived from ``seed`` and ``keys``."""
    state = np.random.SeedSequence([int(seed) & 0xFFFFFFFF, *keys]).generate_state(1)[0]
    return int(state % (2**31 - 1)) + 1


class _SegmentMotionValidator(ob.MotionValidator):
    """Checks a whole motion in one vectorised call instead of one Python call per state."""

    def __init__(self, si: ob.SpaceInformation, space: FreeSpace, resolution_m: float):
        super().__init__(si)
        self._space = space
        self._resolution_m = resolution_m
        self.checks = 0  # motions checked: the planner's work

    def checkMotion(self, s1, s2) -> bool:  # noqa: N802 - OMPL's name
        self.checks += 1
        a = np.array([[s1[0], s1[1], s1[2]]])
        b = np.array([[s2[0], s2[1], s2[2]]])
        return bool(self._space.segments_valid(a, b, self._resolution_m)[0])


def _ompl_plan(
    space: FreeSpace,
    a: np.ndarray,
    b: np.ndarray,
    params: TransitParams,
    seed: int,
    resolution_m: float,
    budget: Budget | None,
) -> tuple[np.ndarray | None, str, bool]:
    """Plan a -> b with OMPL, checking motions every ``resolution_m``, until it has checked
    ``params.max_checks`` motions or ``budget`` is spent; the path (k, 3) or None, a note, and
    whether the budget stopped it."""
    with _quiet_ompl():
        _set_ompl_seed(seed)
        state_space = ob.RealVectorStateSpace(3)
        box = ob.RealVectorBounds(3)
        for i in range(3):
            box.setLow(i, float(space.bounds[0, i]))
            box.setHigh(i, float(space.bounds[1, i]))
        state_space.setBounds(box)
        setup = og.SimpleSetup(state_space)
        setup.setStateValidityChecker(space.check_state)
        si = setup.getSpaceInformation()
        # OMPL's resolution is a fraction of the space's extent, not a length
        si.setStateValidityCheckingResolution(resolution_m / state_space.getMaximumExtent())
        validator = _SegmentMotionValidator(si, space, resolution_m)
        si.setMotionValidator(validator)
        start, goal = state_space.allocState(), state_space.allocState()
        for i in range(3):
            start[i] = float(a[i])
            goal[i] = float(b[i])
        setup.setStartAndGoalStates(start, goal)
        setup.setPlanner(og.RRTConnect(si))

        def stop(motions: _SegmentMotionValidator = validator) -> bool:
            return motions.checks >= params.max_checks or (budget is not None and budget.spent())

        status = setup.solve(ob.PlannerTerminationCondition(stop))
        if not setup.haveExactSolutionPath():
            stopped = budget is not None and budget.spent()
            why = "the planning budget ran out" if stopped else f"{params.max_checks} motion checks"
            return None, f"OMPL {params.planner}: {status.asString()} ({why})", stopped
        if params.simplify:
            # simplifyMax has no time limit, so its result depends only on the seed
            setup.simplifySolution()
        states = setup.getSolutionPath().getStates()
        path = np.array([[s[0], s[1], s[2]] for s in states], np.float64)
        del validator, setup
    return path, "", False


# -- legs ---------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class LegResult:
    """One transit leg.

    Attributes
    ----------
    path : (k, 3) float64
        k >= 2, from the leg's start to its end. For ``failed`` and ``time_limit`` legs it is the
        straight segment, which is **not** free: check :attr:`ok` before flying it.
    status : {"straight", "planned", "failed", "time_limit"}
        ``straight``: the straight segment passed the strict check. ``planned``: OMPL's path
        passed it. ``failed``: an end is not free, or the planned path failed the strict check.
        ``time_limit``: OMPL found no exact solution in its time limit.
    length_m : float
        Length of ``path``.
    min_clearance_m : float
        Smallest clearance of the transit body (:meth:`FreeSpace.clearance`) to the believed
        mesh at samples along ``path`` spaced at most ``check_resolution_m`` (the true minimum
        is at most half of that lower), capped at :data:`planners.free_space.REPORT_CAP_M`.
        Validity itself is checked at ``strict_resolution_m``.
    time_s : float
        Wall time spent on the leg.
    note : str
        Why a leg failed; for a planned leg, whether it needed a second plan with motions checked
        at the strict resolution; empty otherwise.
    """

    path: np.ndarray
    status: str
    length_m: float
    min_clearance_m: float
    time_s: float = 0.0
    note: str = ""

    def __post_init__(self) -> None:
        p = np.asarray(self.path, np.float64)
        if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 2:
            raise ValueError(f"a leg's path must be (k >= 2, 3); got shape {p.shape}")
        if self.status not in LEG_STATUSES:
            raise ValueError(f"status={self.status!r} is not one of {list(LEG_STATUSES)}")
        p.setflags(write=False)
        object.__setattr__(self, "path", p)

    @property
    def ok(self) -> bool:
        """Whether the path may be flown (``straight`` or ``planned``)."""
        return self.status in ("straight", "planned")


def plan_leg(
    space: FreeSpace,
    a: np.ndarray,
    b: np.ndarray,
    params: TransitParams,
    seed: int = 0,
    budget: Budget | None = None,
) -> LegResult:
    """A collision-free transit from ``a`` to ``b``.

    The straight segment is used when it is free at ``params.strict_resolution_m``; otherwise
    OMPL plans (``params.planner``, at most ``params.max_checks`` motion checks, within
    ``budget``), the path is simplified, and it is
    re-validated at ``params.strict_resolution_m``. A path that fails that check is never
    returned as usable: the leg is ``failed``.

    Parameters
    ----------
    space : FreeSpace
        Built with ``params``' clearance and altitude mode (:meth:`FreeSpace.for_params`).
    a, b : (3,) or (4,) float64
        Start and end positions (a pose's yaw is ignored).
    params : TransitParams
    seed : int
        Seeds OMPL: the same seed gives the same path, on any machine, unless ``budget`` stops
        the search.
    budget : Budget, optional
        The plan's budget (:mod:`planners.budget`); None: only the work limit.

    Returns
    -------
    LegResult
        An end that is not free gives a ``failed`` leg whose note says why; it is not an error,
        so that one bad way point does not stop a plan's other legs.

    Raises
    ------
    ValueError
        On malformed input: shapes, non-finite values, ``space`` and ``params`` that disagree.
    """
    check_space_params(space, params)
    a = _as_point(a, "a")
    b = _as_point(b, "b")
    clock = time.perf_counter()
    straight = np.stack([a, b])

    def failed(status: str, note: str) -> LegResult:
        return LegResult(
            straight,
            status,
            _path_length(straight),
            space.min_clearance(sample_polyline(straight, params.check_resolution_m)),
            time.perf_counter() - clock,
            note,
        )

    bad_ends = [
        f"{name} {p.round(3).tolist()}: {why}"
        for name, p in (("start", a), ("end", b))
        if (why := space.explain(p))
    ]
    if bad_ends:
        return failed("failed", "not free: " + " | ".join(bad_ends))
    check = validate_path(space, straight, params.strict_resolution_m, params.check_resolution_m)
    if check.ok:
        return LegResult(
            straight,
            "straight",
            _path_length(straight),
            check.min_clearance_m,
            time.perf_counter() - clock,
        )
    # The altitude window is not continuous (it jumps at the edge of an obstacle), so a path
    # free at the planner's resolution can still fail the strict check; then plan once more
    # with motions checked at the strict resolution, which costs about 5x per motion.
    failures: list[str] = []
    for resolution_m in dict.fromkeys((params.check_resolution_m, params.strict_resolution_m)):
        path, note, stopped = _ompl_plan(
            space, a, b, params, _ompl_seed(seed), resolution_m, budget
        )
        if path is None:
            return failed("time_limit" if stopped else "failed", "; ".join([*failures, note]))
        check = validate_path(space, path, params.strict_resolution_m, params.check_resolution_m)
        if check.ok:
            return LegResult(
                path,
                "planned",
                _path_length(path),
                check.min_clearance_m,
                time.perf_counter() - clock,
                "; ".join(
                    f"{f}; planned again at {params.strict_resolution_m} m" for f in failures
                ),
            )
        failures.append(
            f"OMPL {params.planner} path checked every {resolution_m} m failed the strict check "
            f"at {params.strict_resolution_m} m (min clearance {check.min_clearance_m:.3f} m)"
        )
    return failed("failed", "; ".join(failures))


def plan_legs(
    space: FreeSpace,
    start: np.ndarray,
    positions: np.ndarray,
    params: TransitParams,
    seed: int = 0,
    budget: Budget | None = None,
) -> list[LegResult]:
    """:func:`plan_leg` for start -> positions[0] -> positions[1] -> ..., all within
    ``budget``.

    Parameters
    ----------
    space : FreeSpace
    start : (3,) or (4,) float64
    positions : (n, 3) or (n, 4) float64
    params : TransitParams
    seed : int
        Leg i is seeded from (seed, i).
    budget : Budget, optional

    Returns
    -------
    list of LegResult
        One per leg, failures included; fewer (at least one) once ``budget`` is spent: the
        plan can be flown only as far as its legs are planned.
    """
    pts = np.asarray(positions, np.float64)
    if pts.ndim != 2 or pts.shape[1] not in (3, 4):
        raise ValueError(f"positions must be (n, 3) or (n, 4); got shape {pts.shape}")
    chain = np.vstack([_as_point(start, "start"), pts[:, :3]])
    legs: list[LegResult] = []
    for i in range(pts.shape[0]):
        if legs and budget is not None and budget.spent():
            break
        legs.append(plan_leg(space, chain[i], chain[i + 1], params, _ompl_seed(seed, i), budget))
    return legs
