"""The baseline: the paper's planner (section IV), each stage its own function.

1. group the uncovered faces by position and drop small groups;
2. one view point per face at distance D (eq. 1-5), downward camera first;
3. screen the view points with Algorithm 1 (threshold M), per group;
4. order each group's view points by nearest neighbour from the one farthest from its centre,
   with cost a_ij + W b_ij;
5. order the groups by nearest neighbour on their start points, from the vehicle's position;
6. improve the whole path by 3-opt (2-opt/Or-opt above a way point count threshold).
Transit is straight lines; the plan notes any leg (with the turn at its end) on which the hull
comes closer to the believed mesh than the clearance.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np

from planners.grouping import group_faces
from planners.ordering import nearest_neighbour, order_views
from planners.selection import screen_views
from planners.transit import avoiding_legs
from planners.viewpoints import paper_viewpoints
from replan.cost import pairwise_cost
from replan.planning import Plan, PlanningProblem, Waypoint

__all__ = ["PaperPlanner", "PaperParams"]


@dataclass(frozen=True)
class PaperParams:
    """Parameters of the paper's planner.

    Attributes
    ----------
    min_cover : int
        M of Algorithm 1: a view point is kept only while it covers more than M faces
        (15 in the tank experiment, 6 in its simulation).
    view_distance_m : float
        D, the distance from a face to its view point.
    group_link_m : float
        Uncovered faces closer than this (centre to centre) share a group.
    min_group_area_m2 : float
        Groups with less area are not planned for.
    improve : str
        "3opt" (the paper) or "none".
    max_3opt_waypoints : int
        Above this many way points, 2-opt/Or-opt replaces 3-opt (the plan says so).
    enforce_limits : bool
        Drop view points outside the vehicle's limits or whose hull comes closer than the
        clearance to the mesh. The paper did not; its way points were clipped when flown.
    leg_check_step_m : float
        First spacing of the hull's placements in the legs' clearance check
        (:func:`planners.transit.legs_clearance`).
    """

    min_cover: int = 15
    view_distance_m: float = 2.0
    group_link_m: float = 0.3
    min_group_area_m2: float = 0.02
    improve: str = "3opt"
    max_3opt_waypoints: int = 150
    enforce_limits: bool = True
    leg_check_step_m: float = 0.05

    def __post_init__(self) -> None:
        m = self.min_cover
        if isinstance(m, bool) or int(m) != m or m < 0:
            raise ValueError(f"min_cover must be a non-negative integer; got {self.min_cover!r}")
        if not (np.isfinite(self.view_distance_m) and self.view_distance_m > 0):
            raise ValueError(f"view_distance_m must be positive; got {self.view_distance_m}")
        if self.improve not in ("3opt", "none"):
            raise ValueError(f"improve must be '3opt' or 'none'; got {self.improve!r}")
        if self.max_3opt_waypoints < 1:
            raise ValueError(f"max_3opt_waypoints must be >= 1; got {self.max_3opt_waypoints}")
        for name in ("group_link_m", "min_group_area_m2", "leg_check_step_m"):
            value = getattr(self, name)
            zero_bad = name == "leg_check_step_m" and value == 0
            if not (np.isfinite(value) and value >= 0) or zero_bad:
                raise ValueError(f"{name} must be a finite non-negative number; got {value}")


class PaperPlanner:
    """The paper's planner; see the module docstring."""

    name = "paper"
    Params = PaperParams

    def __init__(self, params: PaperParams | None = None):
        self.params = params if params is not None else PaperParams()

    def plan(self, problem: PlanningProblem, seed: int = 0) -> Plan:
        p = self.params
        times: dict[str, float] = {}
        notes: list[str] = []
        clock = time.perf_counter()

        groups = group_faces(problem.mesh, problem.uncovered, p.group_link_m, p.min_group_area_m2)
        times["group"] = time.perf_counter() - clock
        if not groups:
            return Plan(self.name, asdict(p), problem.start, status="empty", stage_times_s=times)

        clock = time.perf_counter()
        cands = paper_viewpoints(
            problem, np.concatenate(groups), p.view_distance_m, p.enforce_limits
        )
        times["viewpoints"] = time.perf_counter() - clock
        if cands.unobservable.size:
            notes.append(f"{cands.unobservable.size} faces have no usable view point")

        clock = time.perf_counter()
        chosen = []  # per group: (candidate indices, faces newly covered by each)
        for g in groups:
            rows = np.flatnonzero(np.isin(cands.target_face, g))
            if rows.size == 0:
                continue
            S = cands.visibility[rows][:, g]
            picked = screen_views(S, p.min_cover)
            left = np.ones(g.size, bool)
            covered = []
            for k in picked:
                cols = S[k].indices
                covered.append(g[cols[left[cols]]])
                left[cols] = False
            if picked.size:
                chosen.append((rows[picked], covered, g))
        times["screen"] = time.perf_counter() - clock
        if not chosen:
            notes.append("no view point covers more than M faces")
            return Plan(
                self.name,
                asdict(p),
                problem.start,
                status="empty",
                stage_times_s=times,
                notes=tuple(notes),
            )

        clock = time.perf_counter()
        W = problem.W  # noqa: N806 - the paper's name
        sequences = []
        for rows, covered, g in chosen:
            poses = cands.poses[rows]
            centre = np.average(problem.mesh.centres[g], axis=0, weights=problem.mesh.areas[g])
            first = int(np.argmax(np.linalg.norm(poses[:, :3] - centre, axis=1)))
            local = nearest_neighbour(pairwise_cost(poses, W), first)
            sequences.append([(int(rows[i]), covered[i]) for i in local])
        # groups by nearest neighbour on start points, from the vehicle's position
        ordered = []
        here = problem.start[:3]
        remaining = list(range(len(sequences)))
        while remaining:
            starts = np.array([cands.poses[sequences[s][0][0], :3] for s in remaining])
            nxt = remaining.pop(int(np.argmin(np.linalg.norm(starts - here, axis=1))))
            ordered += sequences[nxt]
            here = cands.poses[ordered[-1][0], :3]
        times["order"] = time.perf_counter() - clock

        clock = time.perf_counter()
        status = "ok"
        if p.improve == "3opt" and len(ordered) > 1:
            nodes = np.vstack([problem.start, cands.poses[[r for r, _ in ordered]]])
            method = "3opt" if len(ordered) <= p.max_3opt_waypoints else "2opt"
            if method == "2opt":
                notes.append(
                    f"{len(ordered)} way points > {p.max_3opt_waypoints}: 2-opt/Or-opt "
                    "instead of 3-opt"
                )
            tour = order_views(
                pairwise_cost(nodes, W),
                start=0,
                method=method,
                initial=np.arange(len(nodes)),
                time_limit_s=problem.time_limit_s,
            )
            if tour.status == "time_limit":
                status = "time_limit"
                notes.append(f"{method} stopped at the time limit")
            ordered = [ordered[i - 1] for i in tour.order[1:]]
        times["improve"] = time.perf_counter() - clock

        waypoints = tuple(
            Waypoint(*cands.poses[r], camera=str(cands.cameras[r]), faces=np.sort(f))
            for r, f in ordered
        )
        legs, clearance = avoiding_legs(
            problem, np.array([w.pose for w in waypoints]).reshape(-1, 4), p.leg_check_step_m
        )
        close = int((clearance < problem.clearance_m).sum())
        if close:
            notes.append(
                f"{close} straight legs bring the hull closer than {problem.clearance_m} m "
                "to the believed mesh"
            )
        return Plan(
            planner=self.name,
            params=asdict(p),
            start=problem.start,
            waypoints=waypoints,
            legs=legs,
            status=status,
            stage_times_s=times,
            notes=tuple(notes),
            min_clearance_m=float(clearance.min()),
        )
