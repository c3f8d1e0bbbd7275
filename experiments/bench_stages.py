"""The planners' stages on a field site, before and after the speed-ups of issue 12 (part 2).

A field site (``field20``, ``field50``, ``field100``) is surveyed by Tri-TON in the ``sea``
profile (tracks spaced for criterion [c], 20 % overlap) and its believed mesh built once; then
a planner (``paper`` by default) plans its re-observation with the code as it was before the
speed-ups and as it is now, side by side in this process, alternating, ``--repeats`` times
each. The "before" code paths are kept here (:data:`BEFORE`) and swapped in for their runs:

- the paper's view points: the whole visibility row of every candidate judged, then whether
  it sees its own face (now that first, one pair per candidate, and the rows of the views
  kept only: :meth:`replan.coverage.VisibilityJudge.sees`);
- visibility of a planner's candidates: every batch of poses sorted the faces asked for and
  hashed them to find their culling grid (now once per camera, :class:`replan.coverage.
  VisibilityJudge`);
- the exact tests of [b]-[d] pose by pose in Python (now a cheap elementwise pass first, and
  only the pairs it keeps tested exactly);
- point-to-mesh distances for every point at once, every face near a point measured (now in
  chunks, and only the faces whose lower bound can beat the best found);
- the hull of every candidate in the clearance band measured (now by overlap tests where they
  settle it, :meth:`replan.clearance.ClearanceField.hull_keeps`);
- the transit's hull placements measured by fcl wherever the box grown by the cap meets the
  mesh, each as often as met (now once per plan: ``known``, and only where the tighter
  polytope around what lies within the cap of the hull meets it too);
- the grouping's links between cubes of faces tested pair by pair in Python (now all pairs of
  small cubes at once).

Printed: the host, the site's true and believed face counts, the uncovered and planned faces
and the candidates, the time of each stage (best of the repeats) before and now with the
speed-up, the calculation phase (reconstruction, evaluation, plan) and whether the two plans'
digests (:func:`experiments.bench_plans.digest`) are equal. ``--only now`` plans with the
current code alone: its stage times and face counts, to compare two commits.

Run: ``replan bench stages [--terrain field20] [--planner paper] [--repeats N]
[--only both|now]``.
"""

from __future__ import annotations

import argparse
import functools
import itertools
import platform
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

import planners
import planners.grouping as grouping
import planners.stages as stages
import planners.viewpoints as viewpoints
import replan.clearance as clearance
import replan.coverage as coverage
from experiments.bench_plans import digest
from planners.transit import HULL_PRECISION_M
from replan import terrain as terrains
from replan.geometry import as_poses
from replan.mission import MissionConfig, observe_initial, planning_problem
from replan.planning import Plan, PlanningProblem
from replan.vehicle import TRI_TON

# -- the code paths as they were before ------------------------------------------------------------


def _visibility_before(mesh, poses, camera, criteria, faces=None, *, motion=None):
    """``replan.coverage.visibility`` before: the faces sorted, and their grid found by hashing
    them, at every call."""
    p = as_poses(poses)
    coverage._check_camera(camera)
    motion = coverage._check_motion(motion, p.shape[0])
    if faces is not None:
        faces = np.unique(np.asarray(faces, np.int64))
    ifov_rad = camera.ifov_rad if criteria.imaging is not None else None
    rows, cols = coverage._visible_pairs(
        mesh, p, camera.depression_deg, criteria, faces, motion=motion, ifov_rad=ifov_rad
    )
    return coverage._csr_from_pairs(rows, cols, (p.shape[0], mesh.n_faces))


@dataclass(frozen=True, eq=False)
class _JudgeBefore:
    """In place of :class:`replan.coverage.VisibilityJudge`: each batch asks
    :func:`_visibility_before`, as :func:`planners.viewpoints._visibility_until` did."""

    mesh: Any
    camera: Any
    criteria: Any
    faces: Any

    @classmethod
    def of(cls, mesh, camera, criteria=None, faces=None) -> _JudgeBefore:
        return cls(mesh, camera, coverage.Criteria() if criteria is None else criteria, faces)

    def __call__(self, poses, *, motion=None):
        return _visibility_before(
            self.mesh, poses, self.camera, self.criteria, self.faces, motion=motion
        )


def _pairs_passing_angles_before(
    mesh, poses, axes, criteria, subset=None, *, motion=None, ifov_rad=None, grid=None
):
    """``replan.coverage._pairs_passing_angles`` before: every candidate pair through the exact
    tests pose by pose (:func:`_exact_angles_before`)."""
    grid = coverage._face_grid(mesh, criteria.d_max_m, subset) if grid is None else grid
    reach_m = None
    if criteria.imaging is not None:
        if motion is None:
            motion = np.zeros((poses.shape[0], 2))
        reach_m = criteria.imaging.max_lit_range_m() * (1.0 + 1e-9) + 1e-9
    pose_of_cell, cell = coverage._candidate_cells(grid, poses, axes, criteria, reach_m)
    bounds = np.cumsum(grid.counts[cell])
    out_rows, out_faces = [], []
    start = 0
    while start < cell.shape[0]:
        done = bounds[start - 1] if start else 0
        stop = int(np.searchsorted(bounds, done + coverage._PAIRS_PER_CHUNK, side="right"))
        stop = max(stop, start + 1)
        rows, at = coverage._expand_cells_at(grid, pose_of_cell[start:stop], cell[start:stop])
        faces = grid.order[at]
        keep = _exact_angles_before(mesh, poses, axes, rows, faces, criteria, motion, ifov_rad)
        out_rows.append(rows[keep])
        out_faces.append(faces[keep])
        start = stop
    if not out_rows:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(out_rows), np.concatenate(out_faces)


def _exact_angles_before(mesh, poses, axes, rows, faces, criteria, motion=None, ifov_rad=None):
    """``replan.coverage._exact_angles`` before: [b]-[d], front-facing and [a], pose by pose."""
    keep = np.zeros(rows.shape[0], bool)
    if rows.shape[0] == 0:
        return keep
    cut = np.flatnonzero(np.diff(rows)) + 1
    centres, normals = mesh.centres, mesh.normals
    normal_norms = coverage._normal_norms(mesh)
    imaging = criteria.imaging
    for lo, hi in zip(np.r_[0, cut], np.r_[cut, rows.shape[0]], strict=True):
        i, f = rows[lo], faces[lo:hi]
        rel = centres[f] - poses[i, :3]
        c = rel @ axes[i].T
        n = normals[f]
        with np.errstate(invalid="ignore", divide="ignore"):
            distance_m = np.sqrt(np.einsum("ij,ij->i", rel, rel))
            offset_v = np.abs(c[:, 2] / c[:, 0])
            offset_h = np.abs(c[:, 1] / c[:, 0])
            ok = (c[:, 0] > 0) & (distance_m < criteria.d_max_m)
            ok &= offset_v < criteria.h_max
            ok &= offset_h < criteria.v_max
            cosine = np.abs(n @ axes[i, 0]) / (normal_norms[f] * np.linalg.norm(axes[i, 0]))
        ok &= cosine > criteria.s_min
        facing = np.einsum("ij,ij->i", n, rel)
        if criteria.front_facing_only:
            ok &= facing < 0
        if imaging is not None:
            k = np.flatnonzero(ok)
            incidence = np.abs(facing[k]) / (normal_norms[f[k]] * distance_m[k])
            ok[k] = imaging.shot_normally(
                distance_m[k],
                incidence,
                offset_h[k],
                offset_v[k],
                motion[i, 0],
                motion[i, 1],
                ifov_rad,
            )
        keep[lo:hi] = ok
    return keep


def _distance_before(self, points):
    """``ClearanceField.distance`` before: all points at once, every face in each point's
    search ball measured."""
    p = np.asarray(points, np.float64).reshape(-1, 3)
    if not np.isfinite(p).all():
        raise ValueError("clearance query points must be finite")
    out = np.full(p.shape[0], self.cap_m)
    if p.shape[0] == 0:
        return out
    tris = self._query_mesh.triangles
    n_faces, radius = tris.shape[0], self._radius_m
    k = min(self.nearest_faces, n_faces)
    dk, ik = self._tree.query(p, k=k, distance_upper_bound=self.cap_m + radius)
    dk, ik = dk.reshape(len(p), k), ik.reshape(len(p), k)
    found = ik < n_faces
    rows, cols = np.nonzero(found)
    best = np.full(p.shape[0], np.inf)
    np.minimum.at(best, rows, clearance.point_triangle_distance(p[rows], tris[ik[rows, cols]]))
    out = np.minimum(best, self.cap_m)
    settled = ~found[:, -1] | (best <= dk[:, -1] - radius) | (dk[:, -1] - radius >= self.cap_m)
    idx = np.flatnonzero(~settled)
    if idx.size == 0:
        return out
    lists = self._tree.query_ball_point(p[idx], np.minimum(best[idx], self.cap_m) + radius)
    counts = np.fromiter((len(x) for x in lists), np.int64, idx.size)
    faces = np.fromiter((f for x in lists for f in x), np.int64, int(counts.sum()))
    owner = np.repeat(np.arange(idx.size), counts)
    d = clearance.point_triangle_distance(p[idx][owner], tris[faces])
    rest = np.full(idx.size, np.inf)
    np.minimum.at(rest, owner, d)
    out[idx] = np.minimum(rest, self.cap_m)
    return out


def _linked_cells_before(points: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
    """``planners.grouping._linked_cells`` before: each pair of neighbouring cubes in Python,
    with a union-find."""
    side = r / np.sqrt(3.0) * (1.0 - 1e-9)
    key = np.floor(points / side).astype(np.int64)
    key -= key.min(axis=0)
    dims = key.max(axis=0) + 3
    code = np.ravel_multi_index(key.T, dims)
    cells, cell = np.unique(code, return_inverse=True)
    cell = cell.ravel()
    order = np.argsort(cell, kind="stable")
    start = np.searchsorted(cell[order], np.arange(cells.size + 1))
    members = [order[start[c] : start[c + 1]] for c in range(cells.size)]
    trees: dict[int, cKDTree] = {}
    parent = np.arange(cells.size)

    def find(c: int) -> int:
        while parent[c] != c:
            parent[c] = parent[parent[c]]
            c = parent[c]
        return c

    cell_key = np.column_stack(np.unravel_index(cells, dims))
    offsets = [
        d
        for d in np.array(np.meshgrid(*[np.arange(-2, 3)] * 3, indexing="ij")).reshape(3, -1).T
        if tuple(d) > (0, 0, 0)
    ]
    offsets.sort(key=lambda d: float(np.sum(np.maximum(np.abs(d) - 1, 0) ** 2)))
    links = []
    for d in offsets:
        other = cell_key + d
        inside = ((other >= 0) & (other < dims)).all(axis=1)
        codes = np.ravel_multi_index(other[inside].T, dims)
        at = np.searchsorted(cells, codes)
        hit = (at < cells.size) & (cells[np.minimum(at, cells.size - 1)] == codes)
        for a, b in zip(np.flatnonzero(inside)[hit], at[hit], strict=True):
            ra, rb = find(int(a)), find(int(b))
            if ra == rb:
                continue
            for c in (a, b):
                if c not in trees:
                    trees[c] = cKDTree(points[members[c]])
            if trees[a].count_neighbors(trees[b], r) > 0:
                parent[ra] = rb
                links.append((int(a), int(b)))
    return cell, np.array(links, np.int64).reshape(-1, 2)


def _paper_viewpoints_before(problem, faces, distance_m, enforce_limits=True, stop=None):
    """``planners.viewpoints.paper_viewpoints`` before: every candidate's whole row judged
    (:func:`planners.viewpoints._visibility_until`), then whether it sees its own face."""
    faces = np.asarray(faces, np.int64)
    mesh = problem.mesh
    cameras = sorted(problem.vehicle.cameras, key=lambda c: not c.looks_down)
    todo = faces.copy()
    poses, names, targets, rows = [], [], [], []
    stopped = False
    for camera in cameras:
        if todo.size == 0 or stopped:
            break
        cand = viewpoints.centred_view_poses(
            mesh.centres[todo], mesh.normals[todo], camera, distance_m, problem.start[3]
        )
        vis, done = viewpoints._visibility_until(mesh, cand, camera, problem.criteria, faces, stop)
        if done < todo.size:
            stopped = True
            vis = sp.vstack([vis, sp.csr_matrix((todo.size - done, mesh.n_faces), dtype=bool)])
            vis = vis.tocsr()
        found = np.asarray(vis[np.arange(todo.size), todo]).ravel().astype(bool)
        if enforce_limits and found.any():
            found[found] = viewpoints.feasible_poses(problem, cand[found])
        poses.append(cand[found])
        names += [camera.name] * int(found.sum())
        targets.append(todo[found])
        rows.append(vis[np.flatnonzero(found)])
        todo = todo[~found]
    return viewpoints.ViewCandidates(
        poses=np.vstack(poses) if poses else np.zeros((0, 4)),
        cameras=np.asarray(names, dtype=object),
        target_face=(np.concatenate(targets) if targets else np.zeros(0)).astype(np.int64),
        visibility=sp.csr_matrix(sp.vstack(rows, format="csr"), dtype=bool)
        if rows
        else sp.csr_matrix((0, mesh.n_faces), dtype=bool),
        unobservable=np.sort(todo),
        stopped=stopped,
    )


def _hull_keeps_clearance_before(problem, poses):
    """``planners.viewpoints.hull_keeps_clearance`` before: poses settled by the reference
    point's distance, every pose of the band between measured."""
    p = np.asarray(poses, np.float64).reshape(-1, 4)
    hull = problem.vehicle.hull
    c = float(problem.clearance_m)
    ok = np.zeros(p.shape[0], bool)
    if p.shape[0] == 0:
        return ok
    cap = c + HULL_PRECISION_M
    field = clearance.ClearanceField(problem.mesh, cap_m=cap + hull.reach_m)
    d = field.distance(p[:, :3])
    ok[d >= c + hull.reach_m] = True
    margin = hull.half_extents_m - np.abs(np.asarray(hull.centre_offset_m))
    inner = float(max(margin.min(), 0.0))  # the largest ball about the point inside the hull
    band = np.flatnonzero((d < c + hull.reach_m) & (d >= c + inner))
    if band.size:
        measured = field.hull_clearance(hull, p[band], cap_m=cap)
        ok[band] = (measured >= c) & (measured > 0)
    return ok


@functools.lru_cache(maxsize=2)
def _whole_fcl_mesh(mesh):
    """One fcl hierarchy over the whole mesh, as before its squares had one each."""
    return clearance.fcl_mesh(mesh.vertices, mesh.faces)


def _hull_clearance_before(self, hull, poses, cap_m=None, *, known=None):
    """``ClearanceField.hull_clearance`` before: every placement measured by fcl (none settled
    by the reference point's distance), none remembered."""
    import fcl

    from replan.geometry import yaw_rotation

    p = as_poses(poses, name="hull poses")
    cap = self.cap_m if cap_m is None else float(cap_m)
    out = np.full(p.shape[0], cap)
    mesh = _whole_fcl_mesh(self.mesh)
    size = np.array([hull.length_m, hull.width_m, hull.height_m])
    body = fcl.CollisionObject(fcl.Box(*size))
    grown = fcl.CollisionObject(fcl.Box(*(size + 2.0 * cap)))
    request, overlap = fcl.DistanceRequest(), fcl.CollisionRequest()
    rots = yaw_rotation(p[:, 3])
    centres = p[:, :3] + rots @ np.asarray(hull.centre_offset_m)
    for i in range(p.shape[0]):
        where = fcl.Transform(rots[i], centres[i])
        grown.setTransform(where)
        if fcl.collide(grown, mesh, overlap, fcl.CollisionResult()):
            body.setTransform(where)
            d = fcl.distance(body, mesh, request, fcl.DistanceResult())
            out[i] = min(max(d, 0.0), cap)
    return out


#: (owner, attribute, the value before): what a "before" run swaps in.
BEFORE: tuple[tuple[Any, str, Any], ...] = (
    (stages, "paper_viewpoints", _paper_viewpoints_before),
    (viewpoints, "VisibilityJudge", _JudgeBefore),
    (viewpoints, "hull_keeps_clearance", _hull_keeps_clearance_before),
    (coverage, "_pairs_passing_angles", _pairs_passing_angles_before),
    (clearance.ClearanceField, "distance", _distance_before),
    (clearance.ClearanceField, "hull_clearance", _hull_clearance_before),
    (grouping, "_linked_cells", _linked_cells_before),
)


def _run_with(before: bool, planner: Any, problem: PlanningProblem) -> Plan:
    """The planner's plan (seed 0) with the code before (swapped in, then restored) or now,
    the caches that outlive a plan (grids, clearance indexes) emptied first, so each plan
    builds its own."""
    saved = [(owner, name, getattr(owner, name)) for owner, name, _ in BEFORE]
    if before:
        for owner, name, value in BEFORE:
            setattr(owner, name, value)
    coverage._GRIDS.clear()
    coverage._FACE_COLUMNS.clear()
    clearance._INDEXES.clear()
    try:
        return planner.plan(problem, seed=0)
    finally:
        for owner, name, value in saved:
            setattr(owner, name, value)


# -- the bench ------------------------------------------------------------------------------------


def _problem(site_name: str, time_limit_s: float) -> tuple[Any, Any, PlanningProblem, float]:
    """(site, onsite, problem, survey + calculation seconds) of the site, seed 0."""
    site = terrains.load(site_name)
    config = MissionConfig.paper(
        profile="sea",
        survey_pattern="credited",
        survey_overlap=0.2,
        planner_time_limit_s=time_limit_s,
    )
    clock = time.perf_counter()
    onsite = observe_initial(site, TRI_TON, config, seed=0)
    observe_s = time.perf_counter() - clock
    problem = planning_problem(site, TRI_TON, config, onsite)
    return site, onsite, problem, observe_s


def _warm(mesh) -> None:
    """Build what a mesh caches for good (shared by both variants) before any timed plan."""
    _ = mesh.centres, mesh.normals, mesh.areas, mesh.face_adjacency, mesh.bounds
    mesh.segments_blocked(mesh.centres[:1] + 1.0, mesh.centres[:1], 1e-3)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--terrain", default="field20", help="a field site (field20)")
    parser.add_argument("--planner", default="paper", help="a registered planner (paper)")
    parser.add_argument("--repeats", type=int, default=2, help="plans per variant (2)")
    parser.add_argument("--only", choices=("both", "now"), default="both")
    parser.add_argument(
        "--time-limit-s", type=float, default=600.0, help="the planning budget (600 s)"
    )
    args = parser.parse_args(argv)
    if args.terrain not in terrains.available("field") or args.repeats < 1:
        parser.error(
            f"--terrain {args.terrain} must be one of {terrains.available('field')} and "
            f"--repeats at least 1"
        )
    if args.planner not in planners.available():
        parser.error(f"unknown planner {args.planner}; known: {', '.join(planners.available())}")
    print(f"host: {platform.node()} {platform.machine()}, python {platform.python_version()}")
    site, onsite, problem, observe_s = _problem(args.terrain, args.time_limit_s)
    _warm(problem.mesh)
    print(
        f"site {site.name}: truth {site.mesh.n_faces} faces, believed {problem.mesh.n_faces}, "
        f"{problem.uncovered.size} uncovered; survey + mesh + evaluation {observe_s:.1f} s ("
        + ", ".join(f"{k} {v:.1f} s" for k, v in onsite.stage_times_s.items())
        + ")"
    )
    variants = ["before", "now"] if args.only == "both" else ["now"]
    times: dict[str, dict[str, list[float]]] = {v: {} for v in variants}
    plans: dict[str, Plan] = {}
    for _, variant in itertools.product(range(args.repeats), variants):
        planner = planners.make(args.planner)
        clock = time.perf_counter()
        plan = _run_with(variant == "before", planner, problem)
        total_s = time.perf_counter() - clock
        plans[variant] = plan
        for stage, seconds in [*plan.stage_times_s.items(), ("plan", total_s)]:
            times[variant].setdefault(stage, []).append(seconds)
        print(f"  {variant:6s}: plan {total_s:6.1f} s, {plan.summary()}")
    stats = plans["now"].stats
    print(
        f"planned: {stats.get('group', {}).get('groups', '?')} groups, "
        f"{stats.get('viewpoints', {}).get('candidates', '?')} candidates, "
        f"{stats.get('select', {}).get('selected', '?')} selected, "
        f"{plans['now'].n_waypoints} way points"
    )
    calculation = sum(onsite.stage_times_s.values())
    header = f"{'stage':12s}" + "".join(f"{v + ' (s)':>12s}" for v in variants)
    print(header + ("   speed-up" if len(variants) == 2 else ""))
    for stage in times["now"]:
        best = [min(times[v].get(stage, [np.nan])) for v in variants]
        line = f"{stage:12s}" + "".join(f"{b:12.2f}" for b in best)
        if len(variants) == 2 and best[1] > 0:
            line += f"   {best[0] / best[1]:7.2f}x"
        print(line)
    for v in variants:
        phase = calculation + min(times[v]["plan"])
        print(f"calculation phase ({v}): reconstruction + evaluation + plan = {phase:.1f} s")
    digests = {v: digest(p) for v, p in plans.items()}
    for v, d in digests.items():
        print(f"digest ({v}): {d}")
    if len(digests) == 2:
        same = digests["before"] == digests["now"]
        print(f"the two plans are {'equal' if same else 'DIFFERENT'}")
        return 0 if same else 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
