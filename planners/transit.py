"""Transit between way points: straight legs, and the hull's clearance to the believed mesh as
it flies them.

A plan is flown by the one motion model of :mod:`replan.motion`: each leg is translated holding
the previous way point's heading (the start's for the first leg), and the vehicle pivots to the
way point's yaw at the leg's last vertex before it (:func:`replan.clearance.leg_sequence`).
:func:`legs_clearance` measures the vehicle's hull through exactly that motion
(:meth:`replan.clearance.ClearanceField.sweep_clearance`), the turns included;
:func:`avoiding_legs` lifts the straight legs that would bring it too close.

The collision-free planner lives in :mod:`planners.free_space` (the free space),
:mod:`planners.ompl_transit` (legs planned with OMPL) and :mod:`planners.roadmap` (all-pairs
lengths); this module needs no motion-planning library.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from planners.budget import chunks
from replan.clearance import ClearanceField, leg_sequence
from replan.mesh import Mesh
from replan.planning import PlanningProblem
from replan.vehicle import Hull

__all__ = [
    "HULL_PRECISION_M",
    "RECORD_CAP_M",
    "LIFTS_M",
    "FOLLOW_STEP_M",
    "following_leg",
    "straight_legs",
    "legs_clearance",
    "avoiding_legs",
    "surely_too_close",
]

#: How far below the truth a recorded hull clearance may be (the sweep's precision), metres.
HULL_PRECISION_M = 0.02
#: How far above the higher end a leg that would come too close is lifted, tried in order.
LIFTS_M = (0.5, 1.0, 1.5, 2.0, 3.0)
#: Clearances are recorded up to this distance: a leg whose swept hull never comes within it
#: reports it.
RECORD_CAP_M = 1.0
#: A leg over the believed surface (:func:`following_leg`) has a vertex this often along it,
#: metres.
FOLLOW_STEP_M = 1.0
#: How much higher than the clearance a following leg's vertices keep the hull's underside
#: over the highest surface sampled near them (the samples miss what lies between them).
FOLLOW_MARGIN_M = 0.25


def following_leg(problem: PlanningProblem, a: np.ndarray, b: np.ndarray) -> np.ndarray | None:
    """The leg a -> b over the believed surface: a vertex every :data:`FOLLOW_STEP_M` along it
    in x and y, at the straight leg's height there, lowered to the altitude window's ceiling
    over the surface beneath it where it is above that, and raised where the hull's underside
    would keep less than the clearance plus :data:`FOLLOW_MARGIN_M` over the highest surface
    within the hull's horizontal reach plus the clearance (sampled at the vertex and 8 points
    around it; the clearance wins over the ceiling), reached straight above (or below) a and
    left straight above b, as a lift is. Vertices on the line between their neighbours are
    dropped. What a leg between two way points at very different depths over a
    ridge needs, where a lift (held level above the higher end) runs out of the window over
    the lower end. None for a leg too short to hold a vertex.

    :func:`avoiding_legs` takes it for a leg no lift clears, where it keeps the clearance; the
    join of a tiled plan for a leg between tiles that would otherwise come closer
    (:func:`planners.tiling._connection`). (Taken wherever it kept more clearance than the
    straight leg, even too little, it made four plans on `vents` seed 3 collide with the true
    seabed: the vertices' samples of the surface miss a chimney between them. Kept only where
    its swept hull keeps the clearance, the compare collides in the same 12 runs of 225 as
    without it, all from plans keeping at least 0.895 m.)

    Parameters
    ----------
    problem : PlanningProblem
    a, b : (3,) float64

    Returns
    -------
    (k, 3) float64 from a to b, or None.
    """
    hull, c = problem.vehicle.hull, float(problem.clearance_m)
    a, b = np.asarray(a, np.float64)[:3], np.asarray(b, np.float64)[:3]
    n = max(2, int(np.ceil(np.linalg.norm(b[:2] - a[:2]) / FOLLOW_STEP_M)) + 1)
    t = np.linspace(0.0, 1.0, n)[1:-1]
    if t.size == 0:
        return None
    line = a + (b - a) * t[:, None]
    half = np.asarray(hull.half_extents_m, np.float64)
    offset = np.asarray(hull.centre_offset_m, np.float64)
    radius = float(np.hypot(*(half[:2] + np.abs(offset[:2])))) + c
    angle = np.arange(8) * np.pi / 4
    ring = np.r_[[[0.0, 0.0]], radius * np.c_[np.cos(angle), np.sin(angle)]]
    xy = (line[:, None, :2] + ring[None]).reshape(-1, 2)
    top = float(problem.mesh.bounds[1, 2]) + 1.0
    _, depth = problem.mesh.below(np.column_stack([xy, np.full(len(xy), top)]))
    surface = (top - depth).reshape(len(t), len(ring))  # -inf where nothing lies beneath
    below_m = half[2] - offset[2]  # the reference point's height over the hull's underside
    need = np.max(surface, axis=1) + below_m + c + FOLLOW_MARGIN_M
    under = surface[:, 0]
    ceiling = np.where(np.isfinite(under), under + problem.limits.altitude_max_m, np.inf)
    z = np.maximum(np.minimum(line[:, 2], ceiling), need)
    # straight up (or down) over each end first, as a lift does: the hull rises over the way
    # point it keeps the clearance at, not diagonally past what lies beside it
    pts = np.vstack(
        [a, [a[0], a[1], z[0]], np.column_stack([line[:, :2], z]), [b[0], b[1], z[-1]], b]
    )
    # drop the vertices on the line between their neighbours (the straight stretches)
    keep = np.ones(len(pts), bool)
    keep[2:-2] = np.abs(pts[2:-2, 2] - 0.5 * (pts[1:-3, 2] + pts[3:-1, 2])) > 1e-6
    keep[[1, -2]] = np.abs(pts[[1, -2], 2] - pts[[0, -1], 2]) > 1e-9  # no climb at an end
    return pts[keep]


def surely_too_close(clearance: np.ndarray, clearance_m: float) -> np.ndarray:
    """(n,) bool: the legs whose recorded hull clearance (:func:`legs_clearance`, at most
    :data:`HULL_PRECISION_M` below the truth) is below ``clearance_m`` by more than that
    precision: the hull flying them surely comes closer than ``clearance_m`` to the mesh."""
    return np.asarray(clearance, np.float64) < float(clearance_m) - HULL_PRECISION_M


def straight_legs(start: np.ndarray, positions: np.ndarray) -> tuple[np.ndarray, ...]:
    """One two-point leg from each position to the next, the first from ``start``.

    Parameters
    ----------
    start : (3,) or (4,) float64
    positions : (n, 3) float64

    Returns
    -------
    n arrays of shape (2, 3).
    """
    pts = np.vstack([np.asarray(start, np.float64)[:3], np.asarray(positions, np.float64)[:, :3]])
    return tuple(np.stack([a, b]) for a, b in zip(pts[:-1], pts[1:], strict=True))


def legs_clearance(
    mesh: Mesh,
    legs: tuple[np.ndarray, ...],
    step_m: float,
    *,
    start: np.ndarray | None = None,
    yaws: np.ndarray | None = None,
    hull: Hull | None = None,
    precision_m: float = HULL_PRECISION_M,
    cap_m: float = RECORD_CAP_M,
    resolve_m: float | None = None,
    known: dict | None = None,
) -> np.ndarray:
    """(n,) float64: the smallest clearance to ``mesh`` along each leg, capped at ``cap_m``.

    With ``start``, ``yaws`` and ``hull`` (how every plan is recorded): the hull's swept
    clearance while the plan is flown, leg i being the translation to way point i at the
    heading held along it and the pivot turn to ``yaws[i]`` (at its last vertex before the way
    point, see :func:`replan.clearance.leg_sequence`); a lower bound on the
    true distance, at most ``precision_m`` below min(truth, ``cap_m``); <= 0 is a contact.

    Without them: the reference point's clearance, sampled every ``step_m`` (the true minimum
    is at most ``step_m / 2`` lower) -- the measure of the point vehicle, kept only for
    :mod:`planners.refine`'s internal leg checks until it passes the hull.

    Parameters
    ----------
    mesh : Mesh
    legs : n arrays (k_i, 3)
        Leg i runs from the previous way point (``start`` for i = 0) to way point i.
    step_m : float
        Hull: the first spacing of its placements along the motion (``sweep_clearance``'s
        ``step_m``). Point: the sampling step.
    start : (4,) float64, optional
        The pose the plan starts from (its yaw is the heading held on the first leg).
    yaws : (n,) float64, optional
        The way points' yaws.
    hull : Hull, optional
    precision_m, cap_m : float
        The hull sweep's precision and the cap of every answer, metres (> 0).
    resolve_m : float, optional
        A threshold the caller counts legs against (the problem's clearance): legs measured
        within ``precision_m`` below it are measured again at a tenth of the precision, so that
        a leg whose hull in truth keeps the threshold is not counted for the slack of the
        measure.
    known : dict, optional
        The hull's clearances at placements measured before, shared with other calls
        (:meth:`replan.clearance.ClearanceField.hull_clearance`): the answer is the same, the
        placements met again are not measured again.

    Returns
    -------
    (n,) float64

    Raises
    ------
    ValueError
        If only some of ``start``, ``yaws`` and ``hull`` are given, or ``yaws`` does not have
        one yaw per leg.
    """
    given = {"start": start is not None, "yaws": yaws is not None, "hull": hull is not None}
    if any(given.values()) and not all(given.values()):
        missing = [name for name, ok in given.items() if not ok]
        raise ValueError(
            f"legs_clearance: the hull's clearance needs start, yaws and hull; missing {missing}"
        )
    if not (np.isfinite(cap_m) and cap_m > 0):
        raise ValueError(f"legs_clearance: cap_m={cap_m} must be positive and finite")
    if not legs:
        return np.zeros(0)
    if hull is None:
        field = ClearanceField(mesh, cap_m=cap_m)
        a = np.vstack([leg[:-1] for leg in legs])
        b = np.vstack([leg[1:] for leg in legs])
        owner = np.repeat(np.arange(len(legs)), [len(leg) - 1 for leg in legs])
        seg = field.segment_clearance(a, b, step_m)
        out = np.full(len(legs), np.inf)
        np.minimum.at(out, owner, seg)
        return out
    yaws = np.asarray(yaws, np.float64).reshape(-1)
    if yaws.shape != (len(legs),):
        raise ValueError(f"legs_clearance: {len(legs)} legs need as many yaws; got {yaws.shape}")
    poses, leg_of_move = leg_sequence(start, legs, yaws)
    field = ClearanceField(mesh)
    moves = field.sweep_clearance(
        hull, poses, step_m=step_m, precision_m=precision_m, cap_m=cap_m, known=known
    )
    out = np.full(len(legs), cap_m)
    np.minimum.at(out, leg_of_move, moves)
    if resolve_m is not None:
        for i in np.flatnonzero((out < resolve_m) & (out >= resolve_m - precision_m)):
            own = np.flatnonzero(leg_of_move == i)
            finer = field.sweep_clearance(
                hull,
                poses[own[0] : own[-1] + 2],
                step_m=step_m,
                precision_m=precision_m / 10.0,
                cap_m=cap_m,
                known=known,
            )
            out[i] = max(out[i], float(finer.min()))
    return out


#: Legs measured per call (``stop`` is asked between calls): a leg's hull sweep takes 40-80 ms
#: on `vents`, and the first call runs whatever the budget, so a spent budget costs two legs.
LEG_CHUNK = 2


def _clearance_until(
    problem: PlanningProblem,
    legs: list[np.ndarray],
    step_m: float,
    poses: np.ndarray,
    measure: dict,
    stop: Callable[[], bool] | None,
) -> tuple[np.ndarray, int]:
    """:func:`legs_clearance` of a plan's legs (way points ``poses``), in chunks of
    :data:`LEG_CHUNK` until ``stop()`` (the first chunk always): the clearances measured, and
    how many legs they are."""
    starts = np.vstack([problem.start[None], poses[:-1]])
    parts, done = [], 0
    for part in chunks(len(legs), LEG_CHUNK, stop):
        parts.append(
            legs_clearance(
                problem.mesh,
                tuple(legs[part]),
                step_m,
                start=starts[part.start],
                yaws=poses[part, 3],
                **measure,
            )
        )
        done = part.stop
    return (np.concatenate(parts) if parts else np.zeros(0)), done


def avoiding_legs(
    problem: PlanningProblem,
    poses: np.ndarray,
    step_m: float,
    stop: Callable[[], bool] | None = None,
    known: dict | None = None,
    found: dict | None = None,
) -> tuple[tuple[np.ndarray, ...], np.ndarray, bool]:
    """Straight legs, each lifted over the believed mesh where the hull flying it straight
    would come closer than ``problem.clearance_m``: the vehicle's own obstacle avoidance, which
    the paper takes for granted (section II, its third prerequisite).

    A leg a -> b that is too close becomes a -> a' -> b' -> b, with a' and b' straight above a
    and b at max(z_a, z_b) + lift for the first lift of :data:`LIFTS_M` whose swept hull keeps
    the clearance and whose top stays within the altitude window's ceiling over the believed
    mesh. A leg no lift clears follows the surface (:func:`following_leg`) if that keeps the
    clearance (within :data:`HULL_PRECISION_M`); otherwise it stays straight, and the caller
    drops its way point (:func:`surely_too_close`).

    Parameters
    ----------
    problem : PlanningProblem
    poses : (n, 4) float64
        The way points in flying order.
    step_m : float
        First spacing of the hull's placements (:func:`legs_clearance`).
    stop : callable, optional
        Asked between chunks of :data:`LEG_CHUNK` legs measured (the first always) and before
        each leg that would need lifting: True (the planning budget is spent) ends the legs at
        the last chunk measured, and leaves the legs that need lifting straight, their
        clearance as measured (but for the legs in ``found``).
    known : dict, optional
        The hull's placements measured before on ``problem.mesh``, and where this call adds
        its own (:func:`legs_clearance`): the same answer, fewer measurements.
    found : dict, optional
        The legs this plan's calls searched before, by their ends and headings, and where
        this call adds its own: taken again without a search, also once ``stop`` says the
        budget is spent (a repair round re-runs the legs less a few way points: the legs it
        lifted before stay lifted, only the new ones wait for the budget).

    Returns
    -------
    legs : m <= n arrays (k_i, 3)
        Fewer than the way points (m < n) when ``stop`` said so before every leg was
        measured: the plan can be flown only as far as its legs are known.
    clearance : (m,) float64
        Each leg's swept hull clearance (:func:`legs_clearance`).
    stopped : bool
        Whether ``stop`` ended the legs early or left legs that needed lifting straight.
    """
    p = np.asarray(poses, np.float64).reshape(-1, 4)
    hull, c = problem.vehicle.hull, problem.clearance_m
    legs = list(straight_legs(problem.start, p[:, :3]))
    # one plan's legs share their measured placements: a re-measured leg, a lift's ends
    measure = {
        "hull": hull,
        "precision_m": HULL_PRECISION_M,
        "cap_m": RECORD_CAP_M,
        "resolve_m": c,
        "known": {} if known is None else known,
    }
    clearance, measured = _clearance_until(problem, legs, step_m, p, measure, stop)
    stopped = measured < len(legs)
    legs, p = legs[:measured], p[:measured]
    yaws_before = np.r_[problem.start[3], p[:-1, 3]]
    ceiling = problem.limits.altitude_max_m
    found = {} if found is None else found
    for i in np.flatnonzero(clearance < c):
        a, b = legs[i][0], legs[i][-1]
        key = (a.tobytes(), b.tobytes(), float(yaws_before[i]), float(p[i, 3]))
        if key in found:
            legs[i], clearance[i] = found[key]
            continue
        if stopped or (stop is not None and stop()):
            stopped = True
            continue
        start = np.r_[a, yaws_before[i]]
        for lift in LIFTS_M:
            z = max(a[2], b[2]) + lift
            top = np.array([[a[0], a[1], z], [b[0], b[1], z]])
            _, altitude = problem.mesh.below(top)
            # nothing beneath (past the believed mesh's edge, as at a survey's last corner):
            # no ceiling is known there, as for following_leg
            if not np.all(np.isinf(altitude) | (altitude <= ceiling)):
                break
            leg = np.vstack([a, top, b])
            d = legs_clearance(
                problem.mesh, (leg,), step_m, start=start, yaws=p[i : i + 1, 3], **measure
            )[0]
            if d >= c:
                legs[i], clearance[i] = leg, d
                break
        if surely_too_close(clearance[i], c) and (over := following_leg(problem, a, b)) is not None:
            d = legs_clearance(
                problem.mesh, (over,), step_m, start=start, yaws=p[i : i + 1, 3], **measure
            )[0]
            if not surely_too_close(d, c):
                legs[i], clearance[i] = over, d
        found[key] = (legs[i], float(clearance[i]))
    return tuple(legs), clearance, stopped
