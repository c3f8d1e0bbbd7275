"""Convex refinement of view points: move them to shorten the path while they keep their faces.

With the flying order fixed and each view's yaw and camera fixed, the camera axes are constant,
so criteria [b], [c] and front-facing of section III-B are convex in the position p (a second-order
cone and linear inequalities) and [d] does not depend on p. One second-order cone program (SOCP)
per tour moves every view at once; occlusion [e], clearance and the altitude window over a
non-planar mesh are not convex, so every move is re-checked with the shared evaluator and
:func:`planners.viewpoints.feasible_poses`, and a move that fails is reverted and the program
solved again without it. This is the only module of ``planners`` that imports cvxpy.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import cvxpy as cp
import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from planners.transit import legs_clearance, straight_legs
from planners.viewpoints import feasible_poses
from replan.coverage import visibility
from replan.geometry import camera_axes
from replan.planning import Plan, PlanningProblem, Waypoint

__all__ = ["RefineParams", "RefineResult", "refine_views", "refine_plan", "REFINE_STATUSES"]

#: ``optimal``: every program was solved to optimality (the result is then the last program's
#: optimum less the reverted moves); ``ok``: a solve was inaccurate or failed after an earlier one
#: succeeded (notes say which), or there was nothing to refine; ``infeasible`` / ``failed``: the
#: first solve was reported infeasible / raised or stopped, and the way points are returned as
#: given.
REFINE_STATUSES = ("optimal", "ok", "infeasible", "failed", "time_limit")

#: Kept margin on c_x > 0 and n . (p - m) > 0, metres; strict inequalities made closed.
_EPSILON_M = 1e-3
#: A view that the solution moves less than this is treated as unmoved.
_MOVE_TOL_M = 1e-6
#: Shorter by less than this is no improvement (solver round-off).
_LENGTH_TOL_M = 1e-9


@dataclass(frozen=True)
class RefineParams:
    """Parameters of the convex view refinement.

    Attributes
    ----------
    margin : float
        Fraction of each criterion's bound kept as slack, in [0, 1): [b] uses (1 - margin) d_max,
        [c] (1 - margin) h_max and (1 - margin) v_max. A view already inside that margin for a
        face keeps at least its own slack instead (so the given position is always feasible).
    trust_region_m : float
        Largest move of a view point per iteration, metres; also the radius of the disc over
        which the altitude window is made linear.
    max_iterations : int
        Solves at most; each re-solves with the reverted views fixed, or from the accepted
        positions with a new trust region.
    solver : str or None
        A cvxpy solver name; None lets cvxpy choose (Clarabel for this SOCP in cvxpy 1.9).
    leg_check_step_m : float
        Sampling step of the clearance check of the rebuilt straight legs.
    """

    margin: float = 0.05
    trust_region_m: float = 0.5
    max_iterations: int = 3
    solver: str | None = None
    leg_check_step_m: float = 0.05

    def __post_init__(self) -> None:
        if not (isinstance(self.margin, int | float) and 0.0 <= self.margin < 1.0):
            raise ValueError(f"refine: margin={self.margin!r} must be in [0, 1)")
        for name in ("trust_region_m", "leg_check_step_m"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and np.isfinite(value) and value > 0):
                raise ValueError(f"refine: {name}={value!r} must be a positive finite number")
        m = self.max_iterations
        if isinstance(m, bool) or not isinstance(m, int | np.integer) or m < 1:
            raise ValueError(f"refine: max_iterations={m!r} must be a positive integer")
        if self.solver is not None and self.solver not in cp.installed_solvers():
            raise ValueError(
                f"refine: solver={self.solver!r} is not an installed cvxpy solver; installed: "
                f"{', '.join(cp.installed_solvers())}"
            )


@dataclass(frozen=True, eq=False)
class RefineResult:
    """What :func:`refine_views` did.

    Attributes
    ----------
    waypoints : tuple of Waypoint
        In the given order, with the given yaw, camera and faces; only x, y, z may differ.
    moved : (n,) bool
        Way points whose position changed.
    reverted : (n,) bool
        Way points left where given because the move a program proposed failed the checks
        (coverage of their faces, limits, leg clearance).
    length_before_m, length_after_m : float
        Straight-line length start -> p_1 -> ... -> p_n before and after.
    status : str
        One of :data:`REFINE_STATUSES`.
    solve_time_s : float
        Wall-clock time of cvxpy's ``solve`` calls (compilation included), summed.
    notes : tuple of str
    """

    waypoints: tuple[Waypoint, ...]
    moved: np.ndarray
    reverted: np.ndarray
    length_before_m: float
    length_after_m: float
    status: str
    solve_time_s: float
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        n = len(self.waypoints)
        for name in ("moved", "reverted"):
            if getattr(self, name).shape != (n,):
                raise ValueError(f"refine result: {name} must have shape ({n},)")
        if self.status not in REFINE_STATUSES:
            raise ValueError(f"unknown refine status {self.status!r}; known: {REFINE_STATUSES}")
        if self.length_after_m > self.length_before_m + _LENGTH_TOL_M:
            raise ValueError(
                f"refinement lengthened the path: {self.length_before_m} -> {self.length_after_m}"
            )


def refine_views(
    problem: PlanningProblem,
    waypoints: Sequence[Waypoint],
    params: RefineParams | None = None,
    start: np.ndarray | None = None,
    fixed: np.ndarray | None = None,
    stop: Callable[[], bool] | None = None,
) -> RefineResult:
    """Move view points (order, yaw and camera fixed) to shorten the path start -> p_1 .. p_n.

    Each iteration solves, over the free positions p_i (3 each),

        minimise    sum_i ||p_i - p_{i-1}||                              (p_0 = start)
        subject to, for each free view i and each face f it is meant to cover and covers as
        given, with (c_x, c_y, c_z) = A_i (m_f - p_i), A_i = camera_axes(yaw_i, camera_i)
        and ^0 meaning the value at q_i:
          [b]       ||m_f - p_i|| <= max((1 - margin) d_max, ||m_f - q_i||)
          [c]       c_x >= min(eps, c_x^0),
                    |c_z| <= max((1 - margin) h_max, |c_z^0 / c_x^0|) c_x,
                    |c_y| <= max((1 - margin) v_max, |c_y^0 / c_x^0|) c_x
          front     n_f . (p_i - m_f) >= min(eps, n_f . (q_i - m_f))   (if the criteria ask)
        and for each free view
          trust     ||p_i - q_i|| <= trust_region_m
          x, y      within the limits (widened to q_i if it is outside)
          altitude  z_hi + altitude_min + clearance <= z_i <= z_lo + altitude_max (each widened
                    to z_i^0), with z_hi / z_lo the highest / lowest mesh vertex less than
                    trust_region_m + L from q_i horizontally, L the mesh's longest edge seen
                    from above: every face over the trust disc has all its vertices there, so
                    over a height map the altitude window holds wherever p_i lands.

    where q_i are the positions at the start of the iteration and eps = 1e-3 m. Every bound is
    widened to contain q, so q is feasible and the optimum is never longer. [d] is fixed by
    the yaw. The moves are then re-checked: the shared evaluator must still find every face the
    view covered as given (occlusion [e] included), :func:`feasible_poses` must hold if it held
    for the given position, and each rebuilt straight leg must keep min(clearance, its old
    clearance) to the believed mesh. A view failing a check is put back and fixed, and the
    program is solved again; a view passing them all becomes the centre of its next trust
    region.

    Parameters
    ----------
    problem : PlanningProblem
    waypoints : sequence of Waypoint
        In flying order. Views with no intended face that they cover are not moved.
    params : RefineParams, optional
    start : (3,) or (4,) float64, optional
        Where the path starts; ``problem.start`` by default.
    fixed : (n,) bool, optional
        Views not to move (e.g. next to a planned, non-straight transit leg).
    stop : callable, optional
        Asked before each solve (the plan's ``budget.spent``); once it says so, refinement keeps
        what it has, with status ``time_limit``.

    Returns
    -------
    RefineResult
    """
    params = params or RefineParams()
    wps = tuple(waypoints)
    n = len(wps)
    start3 = np.asarray(problem.start if start is None else start, np.float64).reshape(-1)[:3]
    if start3.shape != (3,) or not np.isfinite(start3).all():
        raise ValueError(f"start must be a finite (3,) or (4,) position; got {start}")
    fixed = np.zeros(n, bool) if fixed is None else np.asarray(fixed, bool).reshape(-1)
    if fixed.shape != (n,):
        raise ValueError(f"fixed must have shape ({n},); got {fixed.shape}")
    if n == 0:
        return RefineResult((), fixed, fixed.copy(), 0.0, 0.0, "ok", 0.0, ("no way points",))

    p0 = np.stack([w.position for w in wps])
    yaws = np.array([w.yaw for w in wps])
    length_before = _path_length(start3, p0)
    covered = _covered_faces(problem, wps, p0)
    notes: list[str] = []
    lacking = sum(w.faces.size - c.size for w, c in zip(wps, covered, strict=True))
    if lacking:
        notes.append(f"{lacking} intended faces are not covered by their view as given")
    free = ~fixed & np.array([c.size > 0 for c in covered])
    given_feasible = feasible_poses(problem, np.column_stack([p0, yaws]))
    given_clearance = legs_clearance(
        problem.mesh, straight_legs(start3, p0), params.leg_check_step_m
    )
    leg_floor = np.minimum(problem.clearance_m, given_clearance)

    current = p0.copy()
    reverted = np.zeros(n, bool)
    failed: dict[str, int] = {}
    statuses: list[str] = []
    solve_time = 0.0
    solver_name = ""
    for _ in range(params.max_iterations):
        if not free.any():
            break
        if stop is not None and stop():
            statuses.append("time_limit")
            notes.append(f"stopped before solve {len(statuses)}: the planning budget ran out")
            break
        solution, status, seconds, solver_name = _solve(
            problem, wps, covered, current, free, start3, params
        )
        solve_time += seconds
        statuses.append(status)
        if solution is None:
            notes.append(f"solve {len(statuses)}: cvxpy status {status}")
            break
        if status != "optimal":
            notes.append(f"solve {len(statuses)}: cvxpy status {status}; moves re-checked")
        moved = free & (np.linalg.norm(solution - current, axis=1) > _MOVE_TOL_M)
        if not moved.any():
            break
        ok, why = _check_moves(
            problem,
            wps,
            covered,
            solution,
            current,
            moved,
            start3,
            given_feasible,
            leg_floor,
            params.leg_check_step_m,
        )
        bad = moved & ~ok
        candidate = np.where(ok[:, None], solution, current)
        step_m = np.linalg.norm(candidate - current, axis=1).max()
        if _path_length(start3, candidate) < _path_length(start3, current) - _LENGTH_TOL_M:
            current = candidate
        reverted |= bad
        for reason, count in why.items():
            failed[reason] = failed.get(reason, 0) + count
        free &= ~bad
        # every move kept and none at the trust region: a new solve from here would repeat it
        if not bad.any() and step_m < params.trust_region_m * (1.0 - 1e-3):
            break

    length_after = _path_length(start3, current)
    if length_after > length_before:
        notes.append(f"refined path {length_after:.6f} m > given {length_before:.6f} m; reverted")
        current, length_after = p0, length_before
    status = _overall_status(statuses)
    if failed:
        counts = ", ".join(f"{reason} {count}" for reason, count in failed.items())
        notes.append(f"proposed moves put back after failing a check: {counts}")
    if solver_name:
        notes.append(f"solver {solver_name}, {len(statuses)} solves")
    moved_final = np.linalg.norm(current - p0, axis=1) > _MOVE_TOL_M
    refined = tuple(
        dataclasses.replace(w, x=p[0], y=p[1], z=p[2]) if m else w
        for w, p, m in zip(wps, current, moved_final, strict=True)
    )
    return RefineResult(
        waypoints=refined,
        moved=moved_final,
        reverted=reverted & ~moved_final,
        length_before_m=length_before,
        length_after_m=length_after,
        status=status,
        solve_time_s=solve_time,
        notes=tuple(notes),
    )


def refine_plan(
    problem: PlanningProblem,
    plan: Plan,
    params: RefineParams | None = None,
    stop: Callable[[], bool] | None = None,
) -> Plan:
    """A new plan with the way points moved by :func:`refine_views`.

    Legs between two unmoved way points are kept as they are; the others become straight legs.
    Views next to a leg that is not straight (a planned transit) are not moved, so refinement
    never replaces a planned detour by a straight line; run collision-free transit after
    refinement to refine those too. The plan's status is kept, except that ``optimal`` becomes
    ``ok`` unless refinement was ``optimal`` too; a failed refinement leaves the plan as given
    and says so in its notes.

    Parameters
    ----------
    problem : PlanningProblem
    plan : Plan
    params : RefineParams, optional

    Returns
    -------
    Plan
        ``params["refine"]`` records the refinement's parameters and ``stats["refine"]`` its
        wall-clock time, ``solver_status`` and how many views it moved.
    """
    params = params or RefineParams()
    clock = time.perf_counter()
    record = dict(plan.params) | {"refine": asdict(params)}
    if plan.is_empty:
        return dataclasses.replace(
            plan,
            params=record,
            stats=plan.stats | {"refine": {"time_s": time.perf_counter() - clock, "moved": 0}},
            notes=(*plan.notes, "refine: no way points"),
        )
    planned = np.array([leg.shape[0] > 2 for leg in plan.legs])
    fixed = planned | np.r_[planned[1:], False]
    result = refine_views(problem, plan.waypoints, params, plan.start, fixed, stop)
    unmoved = ~np.r_[False, result.moved]
    new_legs = straight_legs(plan.start, np.stack([w.position for w in result.waypoints]))
    legs = tuple(
        old if unmoved[i] and unmoved[i + 1] else new
        for i, (old, new) in enumerate(zip(plan.legs, new_legs, strict=True))
    )
    clearance = legs_clearance(problem.mesh, legs, params.leg_check_step_m)
    status = plan.status
    if status == "optimal" and result.status != "optimal":
        status = "ok"
    summary = (
        f"refine ({result.status}): moved {int(result.moved.sum())} of {len(legs)} views, "
        f"straight length {result.length_before_m:.2f} -> {result.length_after_m:.2f} m in "
        f"{result.solve_time_s:.2f} s"
    )
    if fixed.any():
        summary += f"; {int(fixed.sum())} views next to planned legs kept"
    return dataclasses.replace(
        plan,
        params=record,
        waypoints=result.waypoints,
        legs=legs,
        status=status,
        stats=plan.stats
        | {
            "refine": {
                "time_s": time.perf_counter() - clock,
                "solver_status": result.status,
                "moved": int(result.moved.sum()),
                "length_before_m": float(result.length_before_m),
                "length_after_m": float(result.length_after_m),
            }
        },
        notes=(*plan.notes, summary, *(f"refine: {note}" for note in result.notes)),
        min_clearance_m=float(clearance.min()),
    )


# -- the convex program ---------------------------------------------------------------------------


def _solve(
    problem: PlanningProblem,
    wps: tuple[Waypoint, ...],
    covered: list[np.ndarray],
    current: np.ndarray,
    free: np.ndarray,
    start: np.ndarray,
    params: RefineParams,
) -> tuple[np.ndarray | None, str, float, str]:
    """Solve the SOCP of :func:`refine_views` once; (positions or None, cvxpy status, s, solver)."""
    mesh, crit, lim = problem.mesh, problem.criteria, problem.limits
    n = current.shape[0]
    idx = np.flatnonzero(free)
    k = idx.size
    keep = 1.0 - params.margin
    p_var = cp.Variable((k, 3))
    # every position, start first, as a constant plus a selection of the free ones
    select = sp.csr_matrix((np.ones(k), (idx + 1, np.arange(k))), shape=(n + 1, k))
    base = np.vstack([start, np.where(free[:, None], 0.0, current)])
    diff = sp.diags([-np.ones(n), np.ones(n)], [0, 1], shape=(n, n + 1), format="csr")
    path = (diff @ select) @ p_var + diff @ base
    objective = cp.Minimize(cp.sum(cp.norm(path, 2, axis=1)))

    # one row per (free view, covered face) pair
    local = np.repeat(np.arange(k), [covered[i].size for i in idx])
    faces = np.concatenate([covered[i] for i in idx])
    view = idx[local]
    axes = np.empty((k, 3, 3))
    for a, i in enumerate(idx):
        axes[a] = camera_axes(wps[i].yaw, problem.vehicle.camera(wps[i].camera).depression_deg)[0]
    ax, ay, az = axes[local, 0], axes[local, 1], axes[local, 2]
    m = mesh.centres[faces]
    pick = sp.csr_matrix(
        (np.ones(local.size), (np.arange(local.size), local)), shape=(local.size, k)
    )
    rel = m - pick @ p_var  # m_f - p_i, (K, 3)
    rel0 = m - current[view]
    cx, cy, cz = (cp.sum(cp.multiply(a, rel), axis=1) for a in (ax, ay, az))
    cx0, cy0, cz0 = (np.einsum("ij,ij->i", a, rel0) for a in (ax, ay, az))
    t_h = np.maximum(keep * crit.h_max, np.abs(cz0) / cx0)
    t_v = np.maximum(keep * crit.v_max, np.abs(cy0) / cx0)
    d_b = np.maximum(keep * crit.d_max_m, np.linalg.norm(rel0, axis=1))
    cons = [
        cp.norm(rel, 2, axis=1) <= d_b,
        cx >= np.minimum(_EPSILON_M, cx0),
        cz <= cp.multiply(t_h, cx),
        -cz <= cp.multiply(t_h, cx),
        cy <= cp.multiply(t_v, cx),
        -cy <= cp.multiply(t_v, cx),
    ]
    if crit.front_facing_only:
        normals = mesh.normals[faces]
        front0 = -np.einsum("ij,ij->i", normals, rel0)
        cons.append(-cp.sum(cp.multiply(normals, rel), axis=1) >= np.minimum(_EPSILON_M, front0))

    here = current[idx]
    cons.append(cp.norm(p_var - here, 2, axis=1) <= params.trust_region_m)
    cons += [
        p_var[:, 0] >= np.minimum(lim.x_min_m, here[:, 0]),
        p_var[:, 0] <= np.maximum(lim.x_max_m, here[:, 0]),
        p_var[:, 1] >= np.minimum(lim.y_min_m, here[:, 1]),
        p_var[:, 1] <= np.maximum(lim.y_max_m, here[:, 1]),
    ]
    z_lo, z_hi = _altitude_bounds(problem, here, params.trust_region_m)
    cons += [p_var[:, 2] >= z_lo, p_var[:, 2] <= z_hi]

    program = cp.Problem(objective, cons)
    clock = time.perf_counter()
    try:
        program.solve(solver=params.solver)
    except cp.error.SolverError as exc:
        return None, f"solver_error ({exc})", time.perf_counter() - clock, ""
    seconds = time.perf_counter() - clock
    solver = program.solver_stats.solver_name if program.solver_stats else ""
    if program.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or p_var.value is None:
        return None, str(program.status), seconds, solver
    out = current.copy()
    out[idx] = p_var.value
    return out, str(program.status), seconds, solver


def _altitude_bounds(
    problem: PlanningProblem, centres: np.ndarray, radius_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """(k,), (k,): linear z bounds keeping the altitude window over the trust disc of each centre,
    widened to contain the centre's own z (z fixed where no vertex lies near)."""
    mesh, lim = problem.mesh, problem.limits
    edges = mesh.vertices[mesh.edges]
    longest_xy = float(np.linalg.norm(edges[:, 0, :2] - edges[:, 1, :2], axis=1).max())
    tree = cKDTree(mesh.vertices[:, :2])
    near = tree.query_ball_point(centres[:, :2], radius_m + longest_xy)
    z = centres[:, 2]
    lo, hi = z.copy(), z.copy()
    for a, verts in enumerate(near):
        if not verts:
            continue
        heights = mesh.vertices[verts, 2]
        lo[a] = min(heights.max() + lim.altitude_min_m + problem.clearance_m, z[a])
        hi[a] = max(heights.min() + lim.altitude_max_m, z[a])
    return lo, hi


# -- the non-convex checks ------------------------------------------------------------------------


def _covered_faces(
    problem: PlanningProblem, wps: tuple[Waypoint, ...], positions: np.ndarray
) -> list[np.ndarray]:
    """For each way point at ``positions``, the sorted faces of ``w.faces`` it covers."""
    out: list[np.ndarray] = [np.zeros(0, np.int64)] * len(wps)
    cameras = np.array([w.camera for w in wps], dtype=object)
    for name in dict.fromkeys(cameras):
        rows = np.flatnonzero(cameras == name)
        faces = np.concatenate([wps[i].faces for i in rows])
        if faces.size == 0:
            continue
        poses = np.column_stack([positions[rows], [wps[i].yaw for i in rows]])
        vis = visibility(
            problem.mesh, poses, problem.vehicle.camera(name), problem.criteria, faces=faces
        )
        for r, i in enumerate(rows):
            seen = vis.indices[vis.indptr[r] : vis.indptr[r + 1]]
            out[i] = np.intersect1d(wps[i].faces, seen).astype(np.int64)
    return out


def _check_moves(
    problem: PlanningProblem,
    wps: tuple[Waypoint, ...],
    covered: list[np.ndarray],
    solution: np.ndarray,
    current: np.ndarray,
    moved: np.ndarray,
    start: np.ndarray,
    given_feasible: np.ndarray,
    leg_floor: np.ndarray,
    step_m: float,
) -> tuple[np.ndarray, dict[str, int]]:
    """(n,) bool: the moved views whose new position passes every check; and how many moved
    views failed each check first (``coverage``, ``limits``, ``legs``)."""
    ok = moved.copy()
    idx = np.flatnonzero(moved)
    still = _covered_faces(problem, tuple(wps[i] for i in idx), solution[idx])
    for i, faces in zip(idx, still, strict=True):
        ok[i] = np.array_equal(faces, covered[i])
    why = {"coverage": int((moved & ~ok).sum())}
    poses = np.column_stack([solution[idx], [wps[i].yaw for i in idx]])
    before = int(ok.sum())
    ok[idx] &= feasible_poses(problem, poses) | ~given_feasible[idx]
    why["limits"] = before - int(ok.sum())
    before = int(ok.sum())
    # a leg changes when either end moves; blame both ends of a leg that comes too close, until
    # the kept moves leave every changed leg clear
    while ok.any():
        mixed = np.where(ok[:, None], solution, current)
        changed = np.flatnonzero(ok | np.r_[False, ok[:-1]])
        legs = straight_legs(start, mixed)
        clearance = legs_clearance(problem.mesh, tuple(legs[j] for j in changed), step_m)
        close = changed[clearance < leg_floor[changed] - _LENGTH_TOL_M]
        if close.size == 0:
            break
        ok[close] = False
        ok[close[close > 0] - 1] = False
    why["legs"] = before - int(ok.sum())
    return ok, {reason: count for reason, count in why.items() if count}


def _path_length(start: np.ndarray, positions: np.ndarray) -> float:
    pts = np.vstack([start, positions])
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())


def _overall_status(statuses: list[str]) -> str:
    if not statuses:
        return "ok"
    if statuses[-1] == "time_limit":
        return "time_limit"
    first = statuses[0]
    if first.startswith("infeasible"):
        return "infeasible"
    if first not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        return "failed"
    return "optimal" if all(s == cp.OPTIMAL for s in statuses) else "ok"
