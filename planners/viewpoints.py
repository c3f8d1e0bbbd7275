"""Candidate view points for uncovered faces, and the checks that a pose may be flown to.

The paper's rule (section IV-B, eq. 1-5): one view point per face at distance D with the face
at the image centre; the downward camera first (its heading is free), the forward camera if
the downward one does not see the face, else the face cannot be observed. Whether a view point
"sees" its face is decided by the shared evaluator, so the rule and the scoring never disagree.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from planners.budget import chunks
from replan.clearance import ClearanceField
from replan.coverage import VisibilityJudge
from replan.geometry import free_headings
from replan.planning import PlanningProblem
from replan.vehicle import Camera

__all__ = [
    "ViewCandidates",
    "centred_view_poses",
    "feasible_poses",
    "hull_keeps_clearance",
    "paper_viewpoints",
    "rich_viewpoints",
    "seed_faces",
]


@dataclass(frozen=True, eq=False)
class ViewCandidates:
    """Candidate view points and what each covers.

    Attributes
    ----------
    poses : (n, 4) float64
    cameras : (n,) str
        Camera of each candidate.
    target_face : (n,) int64
        The face each candidate was computed for.
    visibility : (n, F) csr bool
        Which of the faces asked for each candidate covers (shared evaluator); the columns of
        other faces are empty.
    unobservable : (u,) int64
        Faces for which no camera gave a usable view point.
    free_heading : (n,) bool or None
        Candidates whose covered faces hold at every heading of ``headings`` (their yaw may be
        chosen by the ordering); None: every heading is fixed.
    headings : (K,) float64 or None
        The headings a free candidate was judged at (:func:`replan.geometry.free_headings`),
        the set an ordering chooses from; None if no heading is free.
    stopped : bool
        The planning budget was spent before every face was examined: the faces left are among
        ``unobservable`` without having been tried.
    paper : (n,) bool or None
        Of pooled candidates (:func:`pooled`), those that are the paper's (eq. 1-5); None: not
        pooled.
    """

    poses: np.ndarray
    cameras: np.ndarray
    target_face: np.ndarray
    visibility: sp.csr_matrix
    unobservable: np.ndarray
    free_heading: np.ndarray | None = None
    headings: np.ndarray | None = None
    stopped: bool = False
    paper: np.ndarray | None = None

    @property
    def n(self) -> int:
        return int(self.poses.shape[0])

    @property
    def n_headings(self) -> int:
        """K, the number of headings a free candidate may take (1 if none is free)."""
        return 1 if self.headings is None else int(self.headings.size)

    def fixed_yaw(self, rows: np.ndarray) -> np.ndarray:
        """(k,) float64: the yaw of each of ``rows``, NaN where the heading is free."""
        yaw = self.poses[rows, 3]
        if self.free_heading is None:
            return yaw
        return np.where(self.free_heading[rows], np.nan, yaw)

    def subset(self, keep: np.ndarray, faces: np.ndarray) -> ViewCandidates:
        """The candidates where ``keep``; ``unobservable`` becomes the ``faces`` none of them
        covers."""
        rows = np.flatnonzero(keep)
        visibility = self.visibility[rows]
        covered = np.zeros(self.visibility.shape[1], bool)
        covered[visibility.indices] = True
        return dataclasses.replace(
            self,
            poses=self.poses[rows],
            cameras=self.cameras[rows],
            target_face=self.target_face[rows],
            visibility=visibility,
            unobservable=np.setdiff1d(faces, np.flatnonzero(covered)),
            free_heading=None if self.free_heading is None else self.free_heading[rows],
            paper=None if self.paper is None else self.paper[rows],
        )


def pooled(paper: ViewCandidates, b: ViewCandidates) -> ViewCandidates:
    """The paper's candidates and others as one, the paper's rows first and marked
    (``paper``); a face is unobservable if neither covers it; free headings must agree where
    both have any."""
    a = paper
    if (
        a.headings is not None
        and b.headings is not None
        and not np.array_equal(a.headings, b.headings)
    ):
        raise ValueError("pooled candidates must share their free headings")
    free = [np.zeros(c.n, bool) if c.free_heading is None else c.free_heading for c in (a, b)]
    return ViewCandidates(
        poses=np.vstack([a.poses, b.poses]),
        cameras=np.concatenate([a.cameras, b.cameras]),
        target_face=np.concatenate([a.target_face, b.target_face]),
        visibility=sp.vstack([a.visibility, b.visibility], format="csr"),
        unobservable=np.intersect1d(a.unobservable, b.unobservable),
        free_heading=np.concatenate(free),
        headings=a.headings if a.headings is not None else b.headings,
        stopped=a.stopped or b.stopped,
        paper=np.arange(a.n + b.n) < a.n,
    )


def centred_view_poses(
    centres: np.ndarray, normals: np.ndarray, camera: Camera, distance_m: float, yaw_free: float
) -> np.ndarray:
    """Poses that put each face centre on the camera's optical axis at ``distance_m`` (eq. 1-5).

    A downward camera is placed straight above the face with heading ``yaw_free``; another camera
    faces against the horizontal part of the face normal, ψ = atan2(-n_y, -n_x), and stands back
    D' = D cos(c_a) horizontally and D sin(-c_a) above, with c_a the camera's depression.

    Parameters
    ----------
    centres, normals : (k, 3) float64
    camera : Camera
    distance_m : float
    yaw_free : float
        Heading for a downward camera, radians.

    Returns
    -------
    (k, 4) float64
    """
    k = centres.shape[0]
    if camera.looks_down:
        yaw = np.full(k, float(yaw_free))
        pos = centres + np.array([0.0, 0.0, distance_m])
    else:
        yaw = np.arctan2(-normals[:, 1], -normals[:, 0])
        ca = np.deg2rad(camera.depression_deg)
        horizontal = distance_m * np.cos(ca)
        pos = centres - horizontal * np.column_stack([np.cos(yaw), np.sin(yaw), np.zeros(k)])
        pos[:, 2] = centres[:, 2] - distance_m * np.sin(ca)
    return np.column_stack([pos, yaw])


def feasible_poses(problem: PlanningProblem, poses: np.ndarray) -> np.ndarray:
    """(n,) bool: where the limits admit the pose over the believed mesh
    (:meth:`replan.vehicle.Limits.admits`, the one rule), with the vehicle's hull at the pose (at
    its yaw) at least the clearance away from the mesh.

    The hull is checked at the pose's own heading only: the turn into it, from whatever heading
    the vehicle arrives with, belongs to the leg that ends there (:func:`planners.transit.
    legs_clearance`, or the turning circle that :mod:`planners.ompl_transit` keeps free). A view
    whose heading an ordering may choose is checked at each heading it may get
    (:func:`rich_viewpoints`).
    """
    p = np.asarray(poses, np.float64).reshape(-1, 4)
    ok = problem.limits.admits(p, problem.mesh.below(p[:, :3])[1])
    if ok.any():
        ok[ok] = hull_keeps_clearance(problem, p[ok])
    return ok


def hull_keeps_clearance(problem: PlanningProblem, poses: np.ndarray) -> np.ndarray:
    """(n,) bool: the vehicle's hull at each pose is at least ``problem.clearance_m`` from the
    believed mesh and does not touch it (with a zero clearance, it still may not touch):
    :meth:`replan.clearance.ClearanceField.hull_keeps`, which measures the hull only where
    two overlap tests leave it open."""
    p = np.asarray(poses, np.float64).reshape(-1, 4)
    return ClearanceField(problem.mesh).hull_keeps(problem.vehicle.hull, p, problem.clearance_m)


#: Candidates judged per visibility call when there is a ``stop`` (asked between calls).
STOP_CHUNK = 256


def _feasible_until(
    problem: PlanningProblem,
    poses: np.ndarray,
    stop: Callable[[], bool] | None,
    test: Callable[[PlanningProblem, np.ndarray], np.ndarray] = feasible_poses,
) -> tuple[np.ndarray, int]:
    """``test`` (:func:`feasible_poses`) on ``poses`` in chunks of :data:`STOP_CHUNK` until
    ``stop()`` says the budget is spent (the first chunk always): (n,) bool, False past the
    poses judged, and how many were judged."""
    ok, done = np.zeros(poses.shape[0], bool), 0
    for part in chunks(poses.shape[0], STOP_CHUNK, stop):
        ok[part], done = test(problem, poses[part]), part.stop
    return ok, done


def _visibility_until(
    mesh, cand, camera, criteria, faces, stop: Callable[[], bool] | None, headings=None
) -> tuple[sp.csr_matrix, int]:
    """``visibility`` of the candidates (with ``headings``: the faces covered at every one of
    them), in chunks of :data:`STOP_CHUNK` until ``stop()`` says the budget is spent (the first
    chunk always): (csr rows of the first ``n`` candidates, n)."""
    # the faces' sorted set and culling grid once for every chunk and heading
    of_faces = VisibilityJudge.of(mesh, camera, criteria, faces)

    def judge(poses: np.ndarray) -> sp.csr_matrix:
        if headings is None:
            return of_faces(poses)
        vis = None
        for heading in headings:
            turned = poses.copy()
            turned[:, 3] = heading
            v = of_faces(turned)
            vis = v if vis is None else vis.multiply(v)
        return sp.csr_matrix(vis, dtype=bool)

    parts, done = [], 0
    for part in chunks(cand.shape[0], STOP_CHUNK, stop):
        parts.append(judge(cand[part]))
        done = part.stop
    if not parts:
        return sp.csr_matrix((0, mesh.n_faces), dtype=bool), 0
    return sp.csr_matrix(sp.vstack(parts, format="csr"), dtype=bool), done


def _own_face_seen_until(
    judge: VisibilityJudge, cand: np.ndarray, targets: np.ndarray, stop: Callable[[], bool] | None
) -> tuple[np.ndarray, int]:
    """Whether each candidate sees its target face (:meth:`replan.coverage.VisibilityJudge.
    sees`), in chunks of :data:`STOP_CHUNK` until ``stop()`` says the budget is spent (the
    first chunk always): ((n,) bool, False for the candidates not judged; the number judged)."""
    seen, done = np.zeros(cand.shape[0], bool), 0
    for part in chunks(cand.shape[0], STOP_CHUNK, stop):
        seen[part], done = judge.sees(cand[part], targets[part]), part.stop
    return seen, done


def _row_parts(
    judge: VisibilityJudge, poses: np.ndarray, stop: Callable[[], bool] | None = None
) -> tuple[list[sp.csr_matrix], int]:
    """The judge's visibility of the poses, (k, F) bool each, :data:`STOP_CHUNK` poses at a
    time (the working memory stays that of a chunk; the caller stacks them once), until
    ``stop()`` says the budget is spent (the first chunk always): (the parts, how many poses
    they hold)."""
    parts: list[sp.csr_matrix] = []
    done = 0
    for part in chunks(poses.shape[0], STOP_CHUNK, stop):
        parts.append(judge(poses[part]))
        done = part.stop
    return parts, done


def paper_viewpoints(
    problem: PlanningProblem,
    faces: np.ndarray,
    distance_m: float,
    enforce_limits: bool = True,
    stop: Callable[[], bool] | None = None,
) -> ViewCandidates:
    """The paper's candidates: one per face, downward camera first, then the others in order.

    Parameters
    ----------
    problem : PlanningProblem
    faces : (k,) int
        Faces to compute view points for.
    distance_m : float
        D, the view distance (must be below the criteria's d_max).
    enforce_limits : bool
        Drop view points outside the limits or whose hull (at the view's heading) comes too
        close to the mesh (the paper did not, and had to clip its way points when flying them).
    stop : callable, optional
        Asked between batches of view points, while each is asked whether it sees its face
        and while the kept views' rows are computed (the planning budget's ``spent``): once
        True, the faces not examined, and those whose view's row is not known, get no view
        point (``stopped`` says so). One view point per face makes this stage's time grow with the
        face count times the faces each kept view sees; the planning budget bounds it.
    """
    if not (np.isfinite(distance_m) and 0 < distance_m < problem.criteria.d_max_m):
        raise ValueError(
            f"distance_m={distance_m} must be in (0, d_max_m={problem.criteria.d_max_m})"
        )
    faces = np.asarray(faces, np.int64)
    mesh = problem.mesh
    cameras = sorted(problem.vehicle.cameras, key=lambda c: not c.looks_down)
    todo = faces.copy()
    poses, names, targets, rows = [], [], [], []
    stopped = False
    for camera in cameras:
        if todo.size == 0 or stopped:
            break
        cand = centred_view_poses(
            mesh.centres[todo], mesh.normals[todo], camera, distance_m, problem.start[3]
        )
        judge = VisibilityJudge.of(mesh, camera, problem.criteria, faces)
        # whether each view sees its own face first (one pair a view), then the whole rows of
        # the views kept only: most are dropped, and their rows were most of this stage's time
        found, done = _own_face_seen_until(judge, cand, todo, stop)
        stopped = done < todo.size
        if enforce_limits and found.any():
            judged = cand[found]
            found[found], done = _feasible_until(problem, judged, stop)
            stopped |= done < judged.shape[0]
        kept = np.flatnonzero(found)
        parts, done = _row_parts(judge, cand[kept], stop)
        if done < kept.size:  # the budget ran out: views whose rows are not known are dropped
            found[kept[done:]] = False
            stopped = True
        poses.append(cand[found])
        names += [camera.name] * int(found.sum())
        targets.append(todo[found])
        rows += parts
        todo = todo[~found]
    if poses:
        all_poses = np.vstack(poses)
        all_vis = sp.vstack(rows, format="csr") if rows else sp.csr_matrix((0, mesh.n_faces))
        all_targets = np.concatenate(targets)
    else:
        all_poses = np.zeros((0, 4))
        all_vis = sp.csr_matrix((0, mesh.n_faces), dtype=bool)
        all_targets = np.zeros(0, np.int64)
    return ViewCandidates(
        poses=all_poses,
        cameras=np.asarray(names, dtype=object),
        target_face=all_targets.astype(np.int64),
        visibility=sp.csr_matrix(all_vis, dtype=bool),
        unobservable=np.sort(todo),
        stopped=stopped,
    )


def seed_faces(mesh, faces: np.ndarray, spacing_m: float) -> np.ndarray:
    """A spatially even subset of ``faces``: the face nearest the centre of each occupied cube
    of side ``spacing_m`` (lowest index on ties), so candidate counts follow area, not face
    count."""
    faces = np.asarray(faces, np.int64)
    if faces.size == 0:
        return faces
    c = mesh.centres[faces]
    key = np.floor(c / spacing_m).astype(np.int64)
    _, cell = np.unique(key, axis=0, return_inverse=True)
    cell = cell.ravel()
    off = np.linalg.norm(c - (key + 0.5) * spacing_m, axis=1)
    order = np.lexsort((faces, off, cell))
    first = order[np.r_[True, cell[order][1:] != cell[order][:-1]]]
    return np.sort(faces[first])


def seed_faces_at_most(
    mesh, faces: np.ndarray, spacing_m: float, max_seeds: int | None
) -> tuple[np.ndarray, float]:
    """:func:`seed_faces` at ``spacing_m``, or at the least spacing found growing it (by the
    square root of the count's excess, a seed's share of area) that gives at most ``max_seeds``
    seeds; and that spacing."""
    seeds = seed_faces(mesh, faces, spacing_m)
    while max_seeds is not None and seeds.size > max_seeds:
        spacing_m *= max(np.sqrt(seeds.size / max_seeds), 1.01)
        seeds = seed_faces(mesh, faces, spacing_m)
    return seeds, spacing_m


def rich_viewpoints(
    problem: PlanningProblem,
    faces: np.ndarray,
    distances_m: tuple[float, ...] = (1.5, 2.0, 2.5),
    heading_offsets_deg: tuple[float, ...] = (-30.0, 0.0, 30.0),
    seed_spacing_m: float = 0.25,
    n_free_headings: int = 4,
    stop: Callable[[], bool] | None = None,
    max_seeds: int | None = None,
) -> ViewCandidates:
    """Several view points per seed face, every one flyable, so a selection has real choices.

    For each seed face (see :func:`seed_faces`) and each distance D: a downward view straight
    above it, and forward views facing against its horizontal normal turned by each heading
    offset, the face at the image centre (eq. 1-5 generalised). Candidates outside the limits, or
    whose hull comes closer than the clearance to the mesh (a downward one at any of the K
    headings below), are dropped, and so are those that cover none of ``faces``.

    A downward camera's heading is free: its candidates are judged at the ``n_free_headings``
    headings of :func:`replan.geometry.free_headings` and keep only the faces covered at every
    one of them, so an ordering may
    give each the heading that suits the path (``cameras`` marks them; their pose's yaw is
    heading 0) and the faces still hold.

    ``stop``: as for :func:`paper_viewpoints`; the candidates not judged when it says so are
    dropped (``stopped`` says so). ``max_seeds``: the seed spacing grows until there are at
    most this many seeds (:func:`seed_faces_at_most`), so the stage's cost follows a bound,
    not the uncovered area (None: ``seed_spacing_m`` whatever the count).

    Returns
    -------
    ViewCandidates
        ``target_face`` is the seed face; ``free_heading`` (n,) bool marks downward candidates.
    """
    for d in distances_m:
        if not (np.isfinite(d) and 0 < d < problem.criteria.d_max_m):
            raise ValueError(f"distance {d} must be in (0, d_max_m={problem.criteria.d_max_m})")
    headings = free_headings(n_free_headings)
    if not (np.isfinite(seed_spacing_m) and seed_spacing_m > 0):
        raise ValueError(f"seed_spacing_m must be positive; got {seed_spacing_m}")
    mesh = problem.mesh
    faces = np.asarray(faces, np.int64)
    seeds, _ = seed_faces_at_most(mesh, faces, seed_spacing_m, max_seeds)
    m, n = mesh.centres[seeds], mesh.normals[seeds]
    poses, names, targets, rows, free = [], [], [], [], []
    stopped = False
    for camera in problem.vehicle.cameras:
        if stopped:
            break
        cand, tgt = [], []
        for d in distances_m:
            if camera.looks_down:
                cand.append(centred_view_poses(m, n, camera, d, 0.0))
                tgt.append(seeds)
                continue
            base = centred_view_poses(m, n, camera, d, 0.0)
            for off in np.deg2rad(heading_offsets_deg):
                yaw = base[:, 3] + off
                ca = np.deg2rad(camera.depression_deg)
                back = d * np.cos(ca) * np.column_stack([np.cos(yaw), np.sin(yaw)])
                cand.append(np.column_stack([m[:, :2] - back, base[:, 2], yaw]))
                tgt.append(seeds)
        cand, tgt = np.vstack(cand), np.concatenate(tgt)
        ok, done = _feasible_until(problem, cand, stop)
        stopped |= done < cand.shape[0]
        if camera.looks_down:
            # the ordering may give the view any of the K headings: the hull must keep the
            # clearance at each
            for heading in headings[1:]:
                turned = cand[ok].copy()
                turned[:, 3] = heading
                ok[ok], done = _feasible_until(problem, turned, stop, hull_keeps_clearance)
                stopped |= done < turned.shape[0]
        cand, tgt = cand[ok], tgt[ok]
        vis, done = _visibility_until(
            mesh,
            cand,
            camera,
            problem.criteria,
            faces,
            stop,
            headings if camera.looks_down else None,
        )
        if done < cand.shape[0]:
            stopped = True
            cand, tgt = cand[:done], tgt[:done]
        useful = np.diff(vis.indptr) > 0
        poses.append(cand[useful])
        names += [camera.name] * int(useful.sum())
        targets.append(tgt[useful])
        rows.append(vis[np.flatnonzero(useful)])
        free.append(np.full(int(useful.sum()), camera.looks_down))
    covered = np.zeros(mesh.n_faces, bool)
    for r in rows:
        covered[r.indices] = True
    return ViewCandidates(
        poses=np.vstack(poses),
        cameras=np.asarray(names, dtype=object),
        target_face=np.concatenate(targets).astype(np.int64),
        visibility=sp.vstack(rows, format="csr").astype(bool),
        unobservable=np.setdiff1d(faces, np.flatnonzero(covered)),
        free_heading=np.concatenate(free),
        headings=headings,
        stopped=stopped,
    )
