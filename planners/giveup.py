"""Why faces got no usable view point: each unobservable face put in the first category of
:data:`CATEGORIES` that explains it, judged from what the vehicle has (the believed mesh).

The categories, in their order of precedence:

- ``artefact``: the face looks like a flaw of the believed mesh (:func:`artefact_faces`): no
  normal, a normal pointing down, another surface of the mesh close above it (a double
  sheet), or a sharp fold with a neighbour (a zig-zag). The 2.5-D triangulation of the laser
  points (:func:`replan.reconstruct.triangulate`) makes a single sheet facing up; decimation
  can flip a face, and noise or misregistered tracks fold neighbours onto each other. On a
  mesh that is 3-D (a terrain's ground truth, planned on as a benchmark) real overhangs are
  called artefacts too: the rule is for the believed mesh;
- ``outside_altitude_window``: every sampled view pose that meets [b]-[d] for the face lies
  outside ``problem.limits`` (the vehicle's altitude window, the site's area);
- ``occluded``: some such pose is inside the limits, but at each the face is occluded ([e])
  or the hull would come closer than ``problem.clearance_m`` to the mesh;
- ``unlit``: some pose passes all of that, but [a]'s imaging physics (``criteria.imaging``:
  too dark, outside the strobe's beam) fails at each;
- ``other``: the rest: no sampled pose meets [b]-[d], or one passes every test and the
  candidate stage's own rules left it out (its sampling of view points, a free heading that
  must hold at every heading, the transit's reach, the planning budget).

The sampled poses are those the candidate stages compute (:mod:`planners.viewpoints`): for
each camera and view distance, the pose with the face at the image centre (eq. 1-5); the
downward camera's at each of the stage's headings, the others' turned by each heading offset.
The tests are the stages' own: the limits' one rule (:meth:`replan.vehicle.Limits.admits`),
the ray cast of [e] (:meth:`replan.mesh.Mesh.segments_blocked`), the hull's clearance
(:func:`planners.viewpoints.hull_keeps_clearance`) and [a] by the evaluator
(:meth:`replan.coverage.VisibilityJudge.sees`); only [b]-[d] are computed here, elementwise
(:func:`_meets_b_to_d`, checked against the evaluator by ``tests/test_giveup.py``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from planners.viewpoints import centred_view_poses, hull_keeps_clearance
from replan.coverage import Criteria, VisibilityJudge
from replan.geometry import free_headings, optical_axis, world_to_camera
from replan.mesh import Mesh
from replan.planning import PlanningProblem
from replan.vehicle import Camera

__all__ = [
    "CATEGORIES",
    "GiveUp",
    "Sampling",
    "artefact_faces",
    "classify_unobservable",
    "giveup_counts",
    "STATS_PREFIX",
]

#: Why a face has no usable view point, in order of precedence.
CATEGORIES = ("artefact", "outside_altitude_window", "occluded", "unlit", "other")
#: The key prefix of the counts in a plan's statistics (``stats["viewpoints"]``):
#: ``giveup_<category>``, and ``giveup_skipped`` for faces left unclassified.
STATS_PREFIX = "giveup_"
#: Another surface of the believed mesh less than this straight above a face makes it an
#: artefact (a double sheet): three times the drift between tracks 12 m apart along the
#: survey at the profiles' position random walk (0.03 m/sqrt(m): 0.1 m).
DOUBLE_SHEET_GAP_M = 0.3
#: A face folded onto an edge neighbour, their normals more than this apart (an inside angle
#: under 60 degrees: a knife edge a few centimetres wide), is an artefact (a zig-zag).
FOLD_DEG = 120.0
#: How much nearer than the clearance the mesh below a pose must be for the hull to be called
#: too close there unmeasured (far above fcl's rounding).
_SURE_MARGIN_M = 1e-4
#: How far off the face, along its normal and up, the double-sheet ray starts (clear of the
#: face itself in float32 ray casting).
_RAY_OFFSET_M = 1e-3


@dataclass(frozen=True)
class Sampling:
    """The view poses sampled per face: as a candidate stage computes them.

    Attributes
    ----------
    distances_m : tuple of float
        View distances D (each below the criteria's d_max_m).
    heading_offsets_deg : tuple of float
        Turns of a forward camera's heading from facing against the face normal.
    downward_headings : tuple of float or None
        Headings of the downward camera's poses, radians, besides the problem's start heading
        (the paper's rule; None: that one only).
    """

    distances_m: tuple[float, ...] = (2.0,)
    heading_offsets_deg: tuple[float, ...] = (0.0,)
    downward_headings: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        for label in ("distances_m", "heading_offsets_deg"):
            values = tuple(float(v) for v in getattr(self, label))
            if not values or not np.isfinite(values).all():
                raise ValueError(f"sampling: {label}={values} must be finite, at least one")
            object.__setattr__(self, label, values)
        if min(self.distances_m) <= 0:
            raise ValueError(f"sampling: distances_m={self.distances_m} must be positive")
        if self.downward_headings is not None:
            headings = tuple(float(v) for v in self.downward_headings)
            if not headings or not np.isfinite(headings).all():
                raise ValueError(f"sampling: downward_headings={headings} must be finite")
            object.__setattr__(self, "downward_headings", headings)

    @classmethod
    def of(cls, stage: Any) -> Sampling:
        """The poses a candidate stage tries: its ``view_distance_m`` (the paper's) and
        ``view_distances_m`` (the rich ones'), its ``heading_offsets_deg`` and, with
        ``n_free_headings``, the free headings (:func:`replan.geometry.free_headings`) as well
        as the start heading; the defaults for what it does not have."""
        distances: list[float] = []
        if hasattr(stage, "view_distance_m"):
            distances.append(float(stage.view_distance_m))
        distances += [float(d) for d in getattr(stage, "view_distances_m", ())]
        offsets = {0.0} | {float(o) for o in getattr(stage, "heading_offsets_deg", ())}
        headings = None
        if hasattr(stage, "n_free_headings"):
            headings = tuple(free_headings(int(stage.n_free_headings)).tolist())
        return cls(
            tuple(sorted(set(distances))) or cls.distances_m,
            tuple(sorted(offsets)),
            headings,
        )


@dataclass(frozen=True, eq=False)
class GiveUp:
    """Why each unobservable face got no usable view point.

    Attributes
    ----------
    faces : (u,) int64
        The faces classified, sorted and unique.
    category : (u,) str
        Each face's category, one of :data:`CATEGORIES`.
    area_m2 : (u,) float64
        Each face's area.
    """

    faces: np.ndarray
    category: np.ndarray
    area_m2: np.ndarray

    def __post_init__(self) -> None:
        faces = np.asarray(self.faces, np.int64).reshape(-1)
        category = np.asarray(self.category).astype(str).reshape(-1)
        area = np.asarray(self.area_m2, np.float64).reshape(-1)
        if not (faces.shape == category.shape == area.shape):
            raise ValueError(
                f"give-up: faces {faces.shape}, category {category.shape} and area_m2 "
                f"{area.shape} must have one entry per face"
            )
        if faces.size and (np.any(np.diff(faces) <= 0) or faces[0] < 0):
            raise ValueError("give-up: faces must be sorted, unique and non-negative")
        unknown = sorted(set(category.tolist()) - set(CATEGORIES))
        if unknown:
            raise ValueError(
                f"give-up: unknown categories {unknown}; known: {', '.join(CATEGORIES)}"
            )
        if not (np.isfinite(area).all() and (area >= 0).all()):
            raise ValueError("give-up: area_m2 must be finite and >= 0")
        category = category.astype(f"<U{max(map(len, CATEGORIES))}")
        for name, value in (("faces", faces), ("category", category), ("area_m2", area)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    @property
    def n(self) -> int:
        """The number of faces classified."""
        return int(self.faces.size)

    @property
    def counts(self) -> dict[str, int]:
        """Category -> number of faces, every category (they sum to :attr:`n`)."""
        return {c: int((self.category == c).sum()) for c in CATEGORIES}

    @property
    def areas_m2(self) -> dict[str, float]:
        """Category -> area of its faces, m^2."""
        return {c: float(self.area_m2[self.category == c].sum()) for c in CATEGORIES}

    @property
    def area_shares(self) -> dict[str, float]:
        """Category -> its share of the faces' area (0 each when there is no area)."""
        total = float(self.area_m2.sum())
        return {c: a / total if total > 0 else 0.0 for c, a in self.areas_m2.items()}

    def of(self, category: str) -> np.ndarray:
        """(k,) int64: the faces in ``category``; ``KeyError`` for an unknown one."""
        if category not in CATEGORIES:
            raise KeyError(f"no give-up category {category!r}; known: {', '.join(CATEGORIES)}")
        return self.faces[self.category == category]

    def summary(self) -> str:
        """The non-zero counts, e.g. ``12 artefact, 340 outside_altitude_window``."""
        parts = [f"{k} {c}" for c, k in self.counts.items() if k]
        return ", ".join(parts) if parts else "none"


def giveup_counts(stats: Mapping[str, Mapping[str, Any]]) -> dict[str, int]:
    """The give-up counts of a plan's statistics (``Plan.stats``; a tiled plan's are the
    tiles' sums): category -> faces, every one of :data:`CATEGORIES`, then ``skipped``, the
    unobservable faces left unclassified because the planning budget was spent; all zero for
    a plan without a ``viewpoints`` stage. They sum to ``unobservable_faces``."""
    entry = stats.get("viewpoints", {})
    names = (*CATEGORIES, "skipped")
    return {name: int(entry.get(f"{STATS_PREFIX}{name}", 0)) for name in names}


def artefact_faces(mesh: Mesh, faces: np.ndarray) -> np.ndarray:
    """(k,) bool: which of ``faces`` look like artefacts of the believed mesh, judged from the
    mesh alone. A face is one when any of

    - it is degenerate (no normal; :attr:`replan.mesh.Mesh.degenerate`);
    - its normal points down (n_z < 0): the underside of a fold or a double sheet, which a
      2.5-D triangulation of the seabed never makes;
    - another face lies less than :data:`DOUBLE_SHEET_GAP_M` straight above it (a double
      sheet: the same seabed meshed twice from misregistered tracks);
    - an edge neighbour's normal is more than :data:`FOLD_DEG` from its own (a zig-zag: steep
      faces folded onto each other).
    """
    faces = np.asarray(faces, np.int64).reshape(-1)
    if faces.size == 0:
        return np.zeros(0, bool)
    normals = mesh.normals[faces]
    out = mesh.degenerate[faces] | (normals[:, 2] < 0)
    # the ray up starts off the face's front and above it, so it never meets the face itself
    up = np.flatnonzero(~out)
    if up.size:
        origins = mesh.centres[faces[up]] + _RAY_OFFSET_M * (normals[up] + [0.0, 0.0, 1.0])
        directions = np.broadcast_to(np.array([0.0, 0.0, 1.0]), origins.shape)
        hit, _ = mesh.first_hit(origins, directions, DOUBLE_SHEET_GAP_M)
        out[up] = hit >= 0
    pairs = mesh.face_adjacency
    if pairs.size:
        cosine = np.einsum("ij,ij->i", mesh.normals[pairs[:, 0]], mesh.normals[pairs[:, 1]])
        folded = pairs[cosine < np.cos(np.deg2rad(FOLD_DEG))].ravel()
        out |= np.isin(faces, folded)
    return out


def classify_unobservable(
    problem: PlanningProblem, faces: np.ndarray, sampling: Sampling | None = None
) -> GiveUp:
    """Why each of ``faces`` (the unobservable ones, ``ViewCandidates.unobservable``) has no
    usable view point: the first category of :data:`CATEGORIES` that holds (see the module
    docstring), over the view poses of ``sampling`` (None: the paper's, D = 2 m).

    Parameters
    ----------
    problem : PlanningProblem
    faces : (u,) int
        Faces of ``problem.mesh``.
    sampling : Sampling, optional
        The poses tried per face (:meth:`Sampling.of` a candidate stage gives its own).

    Returns
    -------
    GiveUp

    Raises
    ------
    ValueError
        If a face index is out of range, or a distance is not below the criteria's d_max_m.
    """
    sampling = Sampling() if sampling is None else sampling
    mesh, criteria = problem.mesh, problem.criteria
    faces = np.unique(np.asarray(faces, np.int64).reshape(-1))
    if faces.size and (faces[0] < 0 or faces[-1] >= mesh.n_faces):
        bad = faces[0] if faces[0] < 0 else faces[-1]
        raise ValueError(f"face index {bad} is out of range for {mesh.n_faces} faces")
    far = [d for d in sampling.distances_m if d >= criteria.d_max_m]
    if far:
        raise ValueError(f"view distances {far} must be below d_max_m={criteria.d_max_m}")
    code = np.full(faces.size, CATEGORIES.index("other"), np.int8)
    artefact = artefact_faces(mesh, faces)
    code[artefact] = CATEGORIES.index("artefact")
    rest = np.flatnonzero(~artefact)
    if rest.size:
        reached = _furthest_test_passed(problem, faces[rest], sampling)
        # reached: 0 no pose meets [b]-[d]; 1 none inside the limits; 2 none unoccluded with
        # the hull clear; 3 none lit; 4 one passes everything
        verdict = np.array(["other", "outside_altitude_window", "occluded", "unlit", "other"])
        code[rest] = [CATEGORIES.index(v) for v in verdict[reached]]
    return GiveUp(faces, np.asarray(CATEGORIES)[code], mesh.areas[faces])


def _furthest_test_passed(
    problem: PlanningProblem, faces: np.ndarray, sampling: Sampling
) -> np.ndarray:
    """(u,) int64 per face: how many of the tests, in order, some sampled pose passes: [b]-[d];
    the limits; [e] and the hull's clearance; [a]."""
    mesh, criteria = problem.mesh, problem.criteria
    poses, owner, camera_of = _sampled_poses(problem, faces, sampling)
    cameras = problem.vehicle.cameras
    targets = faces[owner]
    reached = np.zeros(faces.size, np.int64)

    def mark(passed: np.ndarray) -> np.ndarray:
        reached[np.unique(owner[passed])] += 1
        return passed

    rows = mark(np.flatnonzero(_meets_b_to_d(mesh, criteria, cameras, poses, camera_of, targets)))
    altitude_m = np.full(poses.shape[0], np.inf)
    altitude_m[rows] = mesh.below(poses[rows, :3])[1]
    rows = mark(rows[problem.limits.admits(poses[rows], altitude_m[rows])])
    # [e] as the evaluator casts it (its pull-in of grazing rays' ends never applies here:
    # the faces are at the image centre and [d] keeps the ray s_min off the face's plane)
    tolerance_m = criteria.occlusion_tolerance_m
    blocked = mesh.segments_blocked(poses[rows, :3], mesh.centres[targets[rows]], tolerance_m)
    rows = rows[~blocked & ~_surely_too_close(problem, altitude_m[rows])]
    # the hull's clearance is what costs (python-fcl, ~0.3 ms a pose near the mesh): a face's
    # poses are measured until one keeps it, and [a] (the evaluator's test) likewise
    rows = mark(_until_one_passes(rows, owner, lambda at: hull_keeps_clearance(problem, poses[at])))
    if criteria.imaging is not None:  # else [a] holds wherever [b]-[e] do

        def lit(at: np.ndarray) -> np.ndarray:
            ok = np.zeros(at.size, bool)
            for k, camera in enumerate(cameras):
                mine = np.flatnonzero(camera_of[at] == k)
                judge = VisibilityJudge.of(mesh, camera, criteria, faces)
                ok[mine] = judge.sees(poses[at[mine]], targets[at[mine]])
            return ok

        rows = _until_one_passes(rows, owner, lit)
    mark(rows)
    return reached


def _surely_too_close(problem: PlanningProblem, altitude_m: np.ndarray) -> np.ndarray:
    """(n,) bool: poses whose hull surely comes closer than the clearance to the mesh, without
    measuring it: the mesh straight below the reference point (``altitude_m`` below it) is
    nearer than the clearance to the hull's bottom, which that vertical passes through (its
    box's distance is then at most that; fcl's rounding is far below the margin). All False
    for a hull whose bottom that vertical misses."""
    hull = problem.vehicle.hull
    offset = np.abs(np.asarray(hull.centre_offset_m[:2]))
    if hull.below_m < 0 or np.any(offset > hull.half_extents_m[:2]):
        return np.zeros(np.shape(altitude_m), bool)
    return np.asarray(altitude_m) - hull.below_m < problem.clearance_m - _SURE_MARGIN_M


def _until_one_passes(rows: np.ndarray, owner: np.ndarray, test) -> np.ndarray:
    """The rows that ``test`` (rows -> (k,) bool) passes, testing each owner's rows in turn
    (its first row, then its second, ...) only until one of them passes: every owner with a
    passing row has one among those returned, no owner without one has any."""
    if rows.size == 0:
        return rows
    rows = rows[np.argsort(owner[rows], kind="stable")]
    first = np.r_[0, np.flatnonzero(np.diff(owner[rows])) + 1]
    rank = np.arange(rows.size) - np.repeat(first, np.diff(np.r_[first, rows.size]))
    done = np.zeros(int(owner.max()) + 1, bool)
    passed = []
    for r in range(int(rank.max()) + 1):
        at = rows[rank == r]
        at = at[~done[owner[at]]]
        if at.size == 0:
            break  # every owner with this many rows has passed
        ok = at[test(at)]
        done[owner[ok]] = True
        passed.append(ok)
    return np.sort(np.concatenate(passed))


def _meets_b_to_d(
    mesh: Mesh,
    criteria: Criteria,
    cameras: Sequence[Camera],
    poses: np.ndarray,
    camera_of: np.ndarray,
    targets: np.ndarray,
) -> np.ndarray:
    """(n,) bool: the image from each pose (by camera ``cameras[camera_of[i]]``) meets [b],
    [c], [d] (and front-facing) for its target face: the tests of
    :func:`replan.coverage.visibility`, elementwise over the pairs
    (the evaluator's one pair a pose, :meth:`~replan.coverage.VisibilityJudge.sees`, spends
    ~20 us a pose on its per-pose matrix products; ``tests/test_giveup.py`` checks the two
    agree)."""
    ok = np.zeros(poses.shape[0], bool)
    for k, camera in enumerate(cameras):
        at = np.flatnonzero(camera_of == k)
        depression = float(camera.depression_deg)
        m, n = mesh.centres[targets[at]], mesh.normals[targets[at]]
        c = world_to_camera(m, poses[at], depression)
        rel = m - poses[at, :3]
        axis = optical_axis(poses[at, 3], depression)
        distance_m = np.linalg.norm(rel, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            good = (c[:, 0] > 0) & (distance_m < criteria.d_max_m)
            good &= np.abs(c[:, 2] / c[:, 0]) < criteria.h_max
            good &= np.abs(c[:, 1] / c[:, 0]) < criteria.v_max
            cosine = np.abs(np.einsum("ij,ij->i", n, axis)) / (
                np.linalg.norm(n, axis=1) * np.linalg.norm(axis, axis=1)
            )
            good &= cosine > criteria.s_min
        if criteria.front_facing_only:
            good &= np.einsum("ij,ij->i", n, rel) < 0
        ok[at] = good
    return ok


def _sampled_poses(
    problem: PlanningProblem, faces: np.ndarray, sampling: Sampling
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The view poses tried for ``faces``: ((n, 4) poses, (n,) int64 the index into ``faces``
    of each pose's face, (n,) int64 the index of its camera among the vehicle's), as
    :func:`planners.viewpoints.paper_viewpoints` and :func:`~planners.viewpoints.
    rich_viewpoints` compute them."""
    mesh = problem.mesh
    centres, normals = mesh.centres[faces], mesh.normals[faces]
    index = np.arange(faces.size)
    poses, owner, cameras = [], [], []
    # the paper's downward view takes the start heading; a stage's free headings join it
    down = tuple(dict.fromkeys((float(problem.start[3]), *(sampling.downward_headings or ()))))
    for k, camera in enumerate(problem.vehicle.cameras):
        for d in sampling.distances_m:
            if camera.looks_down:
                block = [centred_view_poses(centres, normals, camera, d, yaw) for yaw in down]
            else:
                base = centred_view_poses(centres, normals, camera, d, 0.0)
                back_m = d * np.cos(np.deg2rad(camera.depression_deg))
                block = []
                for offset in np.deg2rad(sampling.heading_offsets_deg):
                    if offset == 0:
                        block.append(base)
                        continue
                    yaw = base[:, 3] + offset
                    xy = centres[:, :2] - back_m * np.column_stack([np.cos(yaw), np.sin(yaw)])
                    block.append(np.column_stack([xy, base[:, 2], yaw]))
            poses += block
            owner += [index] * len(block)
            cameras += [np.full(faces.size, k)] * len(block)
    if not poses:
        return np.zeros((0, 4)), np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.vstack(poses), np.concatenate(owner), np.concatenate(cameras)
