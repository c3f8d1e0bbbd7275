"""The shared coverage evaluator: which faces each image covers (paper, section III-B), the
coverage report of a set of images, and the per-face best image of eq. (6) (section V).

Every planner is scored by this module. The fast path culls (pose, face) pairs with a grid of
face cells found by a KD-tree ([b] and [c] tested on each cell's bounding sphere, [d] on the cone
of its normals), applies [b]-[d] exactly to the faces of the surviving cells in float64, and casts
only the surviving segments for [e] in embree (split over the cores; embree releases the GIL).
Criterion [a] is the flat ``Image.ok`` of each image and, when ``Criteria.imaging`` is set, the
physical test of :mod:`replan.imaging` per (image, face) pair (strobe light through the water,
motion blur), applied in the same exact stage as [b]-[d].
``tests/reference_coverage.py`` holds the paper's literal O(N F^2) test, which this one equals.
"""

from __future__ import annotations

import hashlib
import threading
import weakref
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from replan.geometry import as_poses, camera_axes
from replan.images import Image, as_true_images, stack_poses
from replan.imaging import Imaging
from replan.mesh import Mesh
from replan.vehicle import Camera, Vehicle

if TYPE_CHECKING:
    from replan.terrain import Terrain

__all__ = [
    "Criteria",
    "CoverageReport",
    "BestImages",
    "visibility",
    "VisibilityJudge",
    "evaluate",
    "quality",
    "best_images",
    "ground_truth_coverage",
]

#: Candidate pairs examined at once by the exact tests; bounds the memory to a few hundred MB.
_PAIRS_PER_CHUNK = 2_000_000
#: Added to angles in the cone test of [d], far above arccos's rounding near 0 and pi.
_ANGLE_SLACK_RAD = 1e-6
#: Bound, in float32 ulps of the scene's size, on embree's error off a face's plane.
_FLOAT32_ERROR_ULPS = 16.0


@dataclass(frozen=True)
class Criteria:
    """Thresholds of the mesh evaluation (section III-B); defaults are the paper's.

    Parameters
    ----------
    d_max_m : float
        [b] a face is covered only if its centre is nearer than this to the camera, metres.
    h_max : float
        [c] bound on |c_z / c_x|, the tangent of the angle off the optical axis along the image
        vertical. 0.47 ~ tan(50.4 deg / 2), the forward camera's vertical half field of view.
    v_max : float
        [c] bound on |c_y / c_x|, along the image horizontal. The paper's names are kept even
        though h_max bounds the vertical coordinate; the cameras' own fields of view are not
        used by the criterion, only these two tangents.
    s_min : float
        [d] bound on |n . c| / (|n| |c|), the cosine between the face normal and the optical
        axis, in [0, 1]; 0.71 ~ cos 45 deg.
    front_facing_only : bool
        Also require n . (p - m) > 0, the face's front towards the camera. The paper's [d] takes
        an absolute value and so accepts a face seen from behind; this addition rejects it.
    occlusion_tolerance_m : float
        [e] a face hit less than this short of the target face's centre does not occlude it.
    imaging : Imaging, optional
        [a] per (image, face) pair from physics (:mod:`replan.imaging`): a face too dark in the
        strobe's light, outside its beam, or blurred by the vehicle's motion is not covered by
        that image. None (the default): no physics, only each image's flat ``ok``.
    """

    d_max_m: float = 4.0
    h_max: float = 0.47
    v_max: float = 0.38
    s_min: float = 0.71
    front_facing_only: bool = True
    occlusion_tolerance_m: float = 1e-3
    imaging: Imaging | None = None

    def __post_init__(self) -> None:
        number = int | float | np.integer | np.floating
        for label in ("d_max_m", "h_max", "v_max", "occlusion_tolerance_m"):
            value = getattr(self, label)
            if not (isinstance(value, number) and np.isfinite(value) and value > 0):
                raise ValueError(f"criteria: {label}={value!r} must be a positive finite number")
        if not (isinstance(self.s_min, number) and 0.0 <= self.s_min <= 1.0):
            raise ValueError(f"criteria: s_min={self.s_min!r} must be in [0, 1] (a cosine)")
        if self.occlusion_tolerance_m >= self.d_max_m:
            raise ValueError(
                f"criteria: occlusion_tolerance_m={self.occlusion_tolerance_m} must be below "
                f"d_max_m={self.d_max_m}"
            )
        if not isinstance(self.front_facing_only, bool | np.bool_):
            raise ValueError(
                f"criteria: front_facing_only={self.front_facing_only!r} must be a bool"
            )
        if self.imaging is not None and not isinstance(self.imaging, Imaging):
            raise ValueError(f"criteria: imaging={self.imaging!r} must be an Imaging or None")


@dataclass(frozen=True, eq=False)
class CoverageReport:
    """Which faces a set of images covers, and by which image first (on-site semantics).

    Parameters
    ----------
    covered : (F,) bool
        Faces covered by at least one ``ok`` image.
    first_image : (F,) int64
        Index into :attr:`images` of the first image, in time order (ties: list order), that
        covers each face; -1 where none does.
    camera : (F,) int64
        Index into :attr:`camera_names` of the camera of ``first_image``; -1 where none.
    camera_names : tuple of str
        The vehicle's cameras, in its order.
    ratio : float
        Covered area over total area (the paper's coverage ratio).
    ratio_by_camera : dict of str to float
        For each camera, the area covered first by it over total area; the values sum to
        ``ratio`` (to rounding). Every camera of the vehicle has an entry.
    uncovered : (U,) int64
        Indices of the faces not covered, ascending.
    visibility : (n_images, F) bool csr_matrix
        Row i: the faces image i covers (criteria [a]-[e]); empty rows for images not ``ok``.
    image_camera : (n_images,) int64
        Index into :attr:`camera_names` of each image's camera.
    n_images_used : int
        Number of ``ok`` images (criterion [a]).
    images : tuple of Image
        The images evaluated, in the order given.
    criteria : Criteria
    mesh : Mesh
        The mesh evaluated (kept so that :func:`evaluate` can extend this report).
    """

    covered: np.ndarray
    first_image: np.ndarray
    camera: np.ndarray
    camera_names: tuple[str, ...]
    ratio: float
    ratio_by_camera: dict[str, float]
    uncovered: np.ndarray
    visibility: sp.csr_matrix
    image_camera: np.ndarray
    n_images_used: int
    images: tuple[Image, ...]
    criteria: Criteria
    mesh: Mesh = field(repr=False)

    def __post_init__(self) -> None:
        n_faces = self.mesh.n_faces
        for label in ("covered", "first_image", "camera"):
            shape = getattr(self, label).shape
            if shape != (n_faces,):
                raise ValueError(f"coverage report: {label} has shape {shape}, not ({n_faces},)")
        if self.visibility.shape != (len(self.images), n_faces):
            raise ValueError(
                f"coverage report: visibility has shape {self.visibility.shape}, not "
                f"({len(self.images)}, {n_faces})"
            )
        if not np.array_equal(self.covered, self.first_image >= 0):
            raise ValueError("coverage report: covered disagrees with first_image")
        if not 0.0 <= self.ratio <= 1.0 + 1e-9:
            raise ValueError(f"coverage report: ratio={self.ratio} is outside [0, 1]")

    @property
    def n_faces(self) -> int:
        return int(self.covered.shape[0])

    @property
    def n_covered(self) -> int:
        return int(self.covered.sum())

    @property
    def camera_label(self) -> np.ndarray:
        """(F,) object array: the name of the camera that covered each face first, "" if none."""
        names = np.array([*self.camera_names, ""], dtype=object)
        return names[self.camera]

    def summary(self) -> str:
        """One line, e.g. ``coverage 0.731 (forward 0.060, downward 0.671) of 2000 faces ...``."""
        by_camera = ", ".join(f"{k} {v:.3f}" for k, v in self.ratio_by_camera.items())
        return (
            f"coverage {self.ratio:.3f} ({by_camera}) of {self.n_faces} faces, "
            f"{self.uncovered.shape[0]} uncovered, from {self.n_images_used} of "
            f"{len(self.images)} images"
        )


@dataclass(frozen=True, eq=False)
class BestImages:
    """For each face, the image of highest quality q of eq. (6) (post-processing, section V).

    Parameters
    ----------
    image : (F,) int64
        Index into the images given of the best image; ties go to the earliest in time order
        (then list order); -1 where no image covers the face.
    q : (F,) float64
        Its quality; 0 where no image covers the face (kappa = 0).
    camera : (F,) int64
        Index into :attr:`camera_names` of the best image's camera; -1 where none.
    camera_names : tuple of str
    """

    image: np.ndarray
    q: np.ndarray
    camera: np.ndarray
    camera_names: tuple[str, ...]

    def __post_init__(self) -> None:
        n = self.image.shape
        if self.q.shape != n or self.camera.shape != n:
            raise ValueError(
                f"best images: image {n}, q {self.q.shape} and camera {self.camera.shape} differ"
            )


# -- visibility -----------------------------------------------------------------------------------


def visibility(
    mesh: Mesh,
    poses: np.ndarray,
    camera: Camera,
    criteria: Criteria = Criteria(),
    faces: np.ndarray | None = None,
    *,
    motion: np.ndarray | None = None,
) -> sp.csr_matrix:
    """Which faces an image from each pose would cover: criteria [b]-[e] of section III-B, and
    [a] per face when ``criteria.imaging`` is set.

    With m the face centre, n its normal, p the camera position, c the optical axis and
    (c_x, c_y, c_z) the face centre in the camera frame, face f is visible from pose i when

    - [b] |m - p| < d_max_m;
    - [c] c_x > 0, |c_z / c_x| < h_max and |c_y / c_x| < v_max (the camera's field of view is
      not used; h_max and v_max are the criterion);
    - [d] |n . c| / (|n| |c|) > s_min (degenerate faces, with no normal, are never visible);
    - if ``criteria.front_facing_only``, n . (p - m) > 0;
    - [e] the segment p -> m meets no face before ``occlusion_tolerance_m`` short of m.
      Where p -> m grazes the face itself (its sine to the face's plane under about 1e-2 for a
      10 m scene), float32 ray casting could hit the face before m, so the tolerance grows to
      that error bound: occluders that near m along so grazing a ray are not seen;
    - [a], if ``criteria.imaging`` is set: the face is lit by the strobe, inside its beam and
      not blurred (:meth:`replan.imaging.Imaging.shot_normally`, with r = |m - p|, the
      incidence cosine |n . (p - m)| / (|n| |p - m|), and each pose's ``motion``). The flat
      ``Image.ok`` of [a] is the caller's (:func:`evaluate` skips images not ``ok``).

    Parameters
    ----------
    mesh : Mesh
    poses : (n, 4) float64
        Vehicle poses x, y, z (up), yaw (rad); the camera sits at the vehicle's position.
    camera : Camera
        Only its depression is used; its fields of view must be in (0, 180) degrees.
    criteria : Criteria
    faces : (k,) int, optional
        Judge only these faces (the others' columns stay empty); every face still occludes.
        A planner asks this for the uncovered faces, which is far cheaper than all of them.
    motion : (n, 2) float64, optional
        Speed (m/s) and yaw rate (rad/s) of the vehicle during each pose's exposure, each
        finite and >= 0, for the blur of [a]; None: at rest. Unused without ``criteria.imaging``.

    Returns
    -------
    (n, F) bool csr_matrix with sorted indices.

    Raises
    ------
    ValueError
        If a pose is not finite (NaN or inf), the camera's field of view is not in (0, 180), a
        face index is out of range, or ``motion`` has the wrong shape or a bad value.
    """
    p = as_poses(poses)
    judge = VisibilityJudge.of(mesh, camera, criteria, faces)
    return judge(p, motion=motion)


@dataclass(frozen=True, eq=False)
class VisibilityJudge:
    """:func:`visibility` for one mesh, camera, criteria and set of faces, judging batch after
    batch of poses: what depends only on the faces (their sorted set, the culling grid of the
    subset) is done once, not once per batch. A planner judging one view point per face asks
    in hundreds of batches; per batch, that work grew with the face count (at 460 k faces,
    sorting the subset and hashing it for the grid's cache took 60 s of a 160 s stage).

    Make one with :meth:`of`; ``judge(poses, motion=None)`` equals
    ``visibility(mesh, poses, camera, criteria, faces, motion=motion)``.

    Attributes
    ----------
    mesh : Mesh
    camera : Camera
    criteria : Criteria
    faces : (k,) int64 or None
        The faces judged, sorted and unique; None: every face.
    """

    mesh: Mesh
    camera: Camera
    criteria: Criteria
    faces: np.ndarray | None

    @classmethod
    def of(
        cls,
        mesh: Mesh,
        camera: Camera,
        criteria: Criteria = Criteria(),
        faces: np.ndarray | None = None,
    ) -> VisibilityJudge:
        """The judge of ``faces`` (None: all) seen by ``camera``; ``ValueError`` for a camera
        whose field of view is not in (0, 180) or a face index out of range."""
        _check_camera(camera)
        if faces is not None:
            faces = np.unique(np.asarray(faces, np.int64))
            if faces.size and (faces[0] < 0 or faces[-1] >= mesh.n_faces):
                bad = faces[0] if faces[0] < 0 else faces[-1]
                raise ValueError(f"face index {bad} is out of range for {mesh.n_faces} faces")
            faces.setflags(write=False)
        return cls(mesh, camera, criteria, faces)

    @cached_property
    def _grid(self) -> _FaceGrid:
        return _face_grid(self.mesh, self.criteria.d_max_m, self.faces)

    def __call__(self, poses: np.ndarray, *, motion: np.ndarray | None = None) -> sp.csr_matrix:
        """(n, F) bool csr_matrix with sorted indices: as :func:`visibility`."""
        p = as_poses(poses)
        motion = _check_motion(motion, p.shape[0])
        criteria = self.criteria
        ifov_rad = self.camera.ifov_rad if criteria.imaging is not None else None
        rows, cols = (np.zeros(0, np.int64),) * 2
        if p.shape[0] and (self.faces is None or self.faces.size):
            rows, cols = _visible_pairs(
                self.mesh,
                p,
                self.camera.depression_deg,
                criteria,
                self.faces,
                motion=motion,
                ifov_rad=ifov_rad,
                grid=self._grid,
            )
        return _csr_from_pairs(rows, cols, (p.shape[0], self.mesh.n_faces))

    def sees(
        self, poses: np.ndarray, faces: np.ndarray, *, motion: np.ndarray | None = None
    ) -> np.ndarray:
        """(n,) bool: whether the image from pose i covers face ``faces[i]``, i.e.
        ``self(poses, motion=motion)[i, faces[i]]`` (False for a face not judged), at the cost
        of one pair per pose instead of a whole row: the rule that keeps a view point only if
        it sees its own face asks this of every candidate before any row is needed.

        The same tests decide each pair as in a row; only the culling is skipped, which never
        drops a pair the tests keep.

        Raises
        ------
        ValueError
            If ``faces`` is not one index per pose, or an index is out of range.
        """
        p = as_poses(poses)
        motion = _check_motion(motion, p.shape[0])
        f = np.asarray(faces, np.int64).reshape(-1)
        if f.shape != (p.shape[0],):
            raise ValueError(f"sees: {p.shape[0]} poses need as many faces; got {f.shape}")
        if f.size and (f.min() < 0 or f.max() >= self.mesh.n_faces):
            bad = f.min() if f.min() < 0 else f.max()
            raise ValueError(f"face index {bad} is out of range for {self.mesh.n_faces} faces")
        out = np.zeros(p.shape[0], bool)
        rows = np.arange(p.shape[0])
        if self.faces is not None:
            if self.faces.size == 0:
                return out
            at = np.minimum(np.searchsorted(self.faces, f), self.faces.size - 1)
            rows = rows[self.faces[at] == f]
        if rows.size == 0:
            return out
        criteria = self.criteria
        ifov_rad = None
        if criteria.imaging is not None:
            ifov_rad = self.camera.ifov_rad
            if motion is None:
                motion = np.zeros((p.shape[0], 2))
        axes = camera_axes(p[:, 3], self.camera.depression_deg)
        keep = _exact_angles(self.mesh, p, axes, rows, f[rows], criteria, motion, ifov_rad)
        rows = rows[keep]
        starts = p[rows, :3]
        tolerance_m = criteria.occlusion_tolerance_m
        ends = _pull_in_grazing_ends(self.mesh, starts, f[rows], tolerance_m)
        out[rows[~self.mesh.segments_blocked(starts, ends, tolerance_m)]] = True
        return out


def _check_motion(motion: np.ndarray | None, n_poses: int) -> np.ndarray | None:
    """(n, 2) float64 speed and yaw rate per pose, checked; None stays None (at rest)."""
    if motion is None:
        return None
    m = np.asarray(motion, np.float64)
    if m.shape != (n_poses, 2):
        raise ValueError(
            f"motion has shape {m.shape}, not ({n_poses}, 2): speed_mps, yaw_rate_rps per pose"
        )
    bad = ~(np.isfinite(m) & (m >= 0))
    if bad.any():
        i, k = np.argwhere(bad)[0]
        label = ("speed_mps", "yaw_rate_rps")[k]
        raise ValueError(f"motion of pose {i}: {label}={m[i, k]} must be finite and >= 0")
    return m


def _visible_pairs(
    mesh: Mesh,
    poses: np.ndarray,
    depression_deg: float,
    criteria: Criteria,
    subset: np.ndarray | None = None,
    *,
    motion: np.ndarray | None = None,
    ifov_rad: float | None = None,
    grid: _FaceGrid | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(pose, face) index pairs meeting [b]-[e] (and [a] with ``criteria.imaging``; then
    ``ifov_rad`` is the camera's, and ``motion`` (n, 2) or None at rest), grouped by pose
    (only ``subset``'s faces; ``grid``: its culling grid, if the caller has it)."""
    if poses.shape[0] == 0 or (subset is not None and subset.size == 0):
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    axes = camera_axes(poses[:, 3], depression_deg)
    rows, faces = _pairs_passing_angles(
        mesh, poses, axes, criteria, subset, motion=motion, ifov_rad=ifov_rad, grid=grid
    )
    starts = poses[rows, :3]
    ends = _pull_in_grazing_ends(mesh, starts, faces, criteria.occlusion_tolerance_m)
    blocked = mesh.segments_blocked(starts, ends, criteria.occlusion_tolerance_m)
    return rows[~blocked], faces[~blocked]


def _pull_in_grazing_ends(
    mesh: Mesh, starts: np.ndarray, faces: np.ndarray, tolerance_m: float
) -> np.ndarray:
    """(n, 3) segment ends: the face centres, pulled towards the camera where the eye vector
    grazes its target so far that float32 ray casting could hit the target itself before the
    tolerance (the target is not an "other" face of [e])."""
    ends = mesh.centres[faces]
    if faces.shape[0] == 0:
        return ends
    eye = ends - starts
    length_m = np.sqrt(np.einsum("ij,ij->i", eye, eye))
    sine = np.abs(np.einsum("ij,ij->i", mesh.normals[faces], eye)) / length_m
    # embree's hit distance is good to a few float32 ulps of the coordinates (shifted to the
    # mesh centre); off the plane by err, a hit moves by err / sine along a grazing ray
    half_diagonal_m = 0.5 * float(np.linalg.norm(mesh.bounds[1] - mesh.bounds[0]))
    err_m = _FLOAT32_ERROR_ULPS * np.finfo(np.float32).eps * (half_diagonal_m + length_m)
    with np.errstate(divide="ignore"):
        needed_m = np.minimum(err_m / sine, length_m)
    pull = np.flatnonzero(needed_m > tolerance_m)
    if pull.shape[0]:
        ends = ends.copy()
        scale = 1.0 - (needed_m[pull] - tolerance_m) / length_m[pull]
        ends[pull] = starts[pull] + scale[:, None] * eye[pull]
    return ends


def _pairs_passing_angles(
    mesh: Mesh,
    poses: np.ndarray,
    axes: np.ndarray,
    criteria: Criteria,
    subset: np.ndarray | None = None,
    *,
    motion: np.ndarray | None = None,
    ifov_rad: float | None = None,
    grid: _FaceGrid | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(pose, face) pairs meeting [b], [c], [d] and front-facing, exactly, in float64; and [a]
    from physics when ``criteria.imaging`` is set. ``grid``: the culling grid of ``subset``
    (:func:`_face_grid`), if the caller has it."""
    if grid is None:
        grid = _face_grid(mesh, criteria.d_max_m, subset)
    reach_m = None
    if criteria.imaging is not None:
        if ifov_rad is None:
            raise ValueError("criteria.imaging needs the camera's ifov_rad")
        if motion is None:
            motion = np.zeros((poses.shape[0], 2))
        # no face beyond the range lit at normal incidence can be lit (cos <= 1), so the cull
        # may stop there; the margin covers rounding of the incidence cosine above 1
        reach_m = criteria.imaging.max_lit_range_m() * (1.0 + 1e-9) + 1e-9
    pose_of_cell, cell = _candidate_cells(grid, poses, axes, criteria, reach_m)
    counts = grid.counts[cell]
    out_rows, out_faces = [], []
    bounds = np.cumsum(counts)
    start = 0
    while start < cell.shape[0]:
        # chunk the (pose, cell) pairs so that each chunk expands to about _PAIRS_PER_CHUNK faces
        done = bounds[start - 1] if start else 0
        stop = int(np.searchsorted(bounds, done + _PAIRS_PER_CHUNK, side="right"))
        stop = max(stop, start + 1)
        rows, at = _expand_cells_at(grid, pose_of_cell[start:stop], cell[start:stop])
        faces = grid.order[at]
        may = _may_pass(grid.columns, at, poses, axes, rows, criteria, reach_m)
        keep = _exact_angles(
            mesh, poses, axes, rows, faces, criteria, motion, ifov_rad, may_pass=may
        )
        out_rows.append(rows[keep])
        out_faces.append(faces[keep])
        start = stop
    if not out_rows:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(out_rows), np.concatenate(out_faces)


def _exact_angles(
    mesh: Mesh,
    poses: np.ndarray,
    axes: np.ndarray,
    rows: np.ndarray,
    faces: np.ndarray,
    criteria: Criteria,
    motion: np.ndarray | None = None,
    ifov_rad: float | None = None,
    *,
    may_pass: np.ndarray | None = None,
) -> np.ndarray:
    """(n,) bool: criteria [b], [c], [d] and front-facing for (pose, face) pairs grouped by pose,
    and [a] from physics with ``criteria.imaging`` (``motion`` (n_poses, 2), ``ifov_rad``).

    Two passes. The first (:func:`_may_pass`; ``may_pass``: its answer, if the caller has it)
    drops, elementwise and cheaply, the pairs that surely fail [b], [d] or front-facing (most
    of them: the cells' culling is coarse); the second (:func:`_exact_angles_of`) decides the
    pairs left exactly as the evaluator always has, to the bit.
    """
    keep = np.zeros(rows.shape[0], bool)
    if rows.shape[0] == 0:
        return keep
    if may_pass is None:
        may_pass = _may_pass(_face_columns(mesh), faces, poses, axes, rows, criteria)
    left = np.flatnonzero(may_pass)
    rows, faces = rows[left], faces[left]
    keep[left] = _exact_angles_of(
        mesh, poses, axes, rows, faces, criteria, motion=motion, ifov_rad=ifov_rad
    )
    return keep


#: Pairs the first pass of :func:`_exact_angles` takes at once (its arrays stay in cache).
_ROUGH_BLOCK = 1 << 16
#: The first pass's margin, relative (to d_max for distances and facing, to 1 for cosines):
#: its sums of products may round differently from the exact pass's (by a few 1e-16 of the
#: same scale), so it drops a pair only when the pair fails by far more than that.
_ROUGH_MARGIN = 1e-9

_FACE_COLUMNS: weakref.WeakKeyDictionary[Mesh, tuple[np.ndarray, ...]] = weakref.WeakKeyDictionary()


def _face_columns(mesh: Mesh, faces: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """(k,) float64 each: the face centres' x, y, z, the normals' x, y, z and the normals'
    norms of ``faces`` (None: every face, cached), as contiguous columns: gathering a column
    is several times faster than gathering rows."""
    if faces is not None:
        centres, normals = mesh.centres[faces], mesh.normals[faces]
        columns = [np.ascontiguousarray(a[:, k]) for a in (centres, normals) for k in range(3)]
        return (*columns, _normal_norms(mesh)[faces])
    if mesh not in _FACE_COLUMNS:
        _FACE_COLUMNS[mesh] = _face_columns(mesh, np.arange(mesh.n_faces))
    return _FACE_COLUMNS[mesh]


def _may_pass(
    columns: tuple[np.ndarray, ...],
    at: np.ndarray,
    poses: np.ndarray,
    axes: np.ndarray,
    rows: np.ndarray,
    criteria: Criteria,
    reach_m: float | None = None,
) -> np.ndarray:
    """(n,) bool, False only for pairs that fail [b] (or lie beyond ``reach_m``, which the
    caller guarantees no covered face does), [d] or front-facing by more than
    :data:`_ROUGH_MARGIN`: the first pass of :func:`_exact_angles`. ``columns``: the faces'
    centre x, y, z, normal x, y, z and normal norm, (k,) each (:func:`_face_columns`, or a
    grid's in its order), and ``at`` the pairs' rows in them."""
    cx, cy, cz, nx, ny, nz, norms = columns
    d_max = float(criteria.d_max_m if reach_m is None else min(criteria.d_max_m, reach_m))
    far_m2 = d_max * d_max * (1.0 + _ROUGH_MARGIN)
    behind_m = _ROUGH_MARGIN * d_max
    cosine_floor = float(criteria.s_min)
    px, py, pz = (np.ascontiguousarray(poses[:, k]) for k in range(3))
    ax, ay, az = (np.ascontiguousarray(axes[:, 0, k]) for k in range(3))
    out = np.empty(rows.shape[0], bool)
    for lo in range(0, rows.shape[0], _ROUGH_BLOCK):
        r, f = rows[lo : lo + _ROUGH_BLOCK], at[lo : lo + _ROUGH_BLOCK]
        ex, ey, ez = cx.take(f), cy.take(f), cz.take(f)
        ex -= px.take(r)
        ey -= py.take(r)
        ez -= pz.take(r)
        mx, my, mz = nx.take(f), ny.take(f), nz.take(f)
        ok = (ex * ex + ey * ey + ez * ez) < far_m2
        if criteria.front_facing_only:
            ok &= (mx * ex + my * ey + mz * ez) < behind_m
        along = np.abs(mx * ax.take(r) + my * ay.take(r) + mz * az.take(r))
        ok &= along > cosine_floor * norms.take(f) - _ROUGH_MARGIN
        out[lo : lo + _ROUGH_BLOCK] = ok
    return out


def _exact_angles_of(
    mesh: Mesh,
    poses: np.ndarray,
    axes: np.ndarray,
    rows: np.ndarray,
    faces: np.ndarray,
    criteria: Criteria,
    motion: np.ndarray | None = None,
    ifov_rad: float | None = None,
) -> np.ndarray:
    """The exact pass of :func:`_exact_angles`, its arguments and answer the same: elementwise
    over the pairs, but for the two products with a pose's axes, one matrix product per pose
    (:func:`_camera_frame`) as BLAS has always rounded them."""
    if rows.shape[0] == 0:
        return np.zeros(0, bool)
    normal_norms = _normal_norms(mesh)
    rel = mesh.centres[faces] - poses[rows, :3]
    n = mesh.normals[faces]
    c, n_dot_axis, axis_norm = _camera_frame(rows, rel, n, axes)
    with np.errstate(invalid="ignore", divide="ignore"):
        distance_m = np.sqrt(np.einsum("ij,ij->i", rel, rel))
        offset_v = np.abs(c[:, 2] / c[:, 0])
        offset_h = np.abs(c[:, 1] / c[:, 0])
        ok = (c[:, 0] > 0) & (distance_m < criteria.d_max_m)
        ok &= offset_v < criteria.h_max
        ok &= offset_h < criteria.v_max
        cosine = np.abs(n_dot_axis) / (normal_norms[faces] * axis_norm)
    ok &= cosine > criteria.s_min
    facing = np.einsum("ij,ij->i", n, rel)
    if criteria.front_facing_only:
        ok &= facing < 0
    imaging = criteria.imaging
    if imaging is not None:
        # [a] only where [b]-[d] hold: there d > 0 and c_x > 0, and |n| > 0
        k = np.flatnonzero(ok)
        incidence = np.abs(facing[k]) / (normal_norms[faces[k]] * distance_m[k])
        ok[k] = imaging.shot_normally(
            distance_m[k],
            incidence,
            offset_h[k],
            offset_v[k],
            motion[rows[k], 0],
            motion[rows[k], 1],
            ifov_rad,
        )
    return ok


def _camera_frame(
    rows: np.ndarray, rel: np.ndarray, normals: np.ndarray, axes: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For pairs grouped by pose: each face centre in its pose's camera frame, (n, 3); the
    face normal dotted with the optical axis, (n,); and the optical axis's norm, (n,).

    One matrix product per pose (``rel @ axes.T``, ``normals @ axis``), as the evaluator has
    always computed them pose by pose: a product over all pairs at once (einsum) rounds
    differently (BLAS fuses multiply-adds), and one flipped comparison would change a plan.
    A row's product does not depend on the other rows of its block (``tests/
    test_field_speed.py`` checks it), so any of a pose's pairs may be left out.
    The norms are ``np.linalg.norm``'s, ``sqrt(axis . axis)`` through the same dot product,
    stacked."""
    lo = np.flatnonzero(np.r_[True, rows[1:] != rows[:-1]])
    hi = np.r_[lo[1:], rows.shape[0]]
    pose = rows[lo]
    c = np.empty_like(rel)
    n_dot_axis = np.empty(rows.shape[0])
    for a, b, i in zip(lo.tolist(), hi.tolist(), pose.tolist(), strict=True):
        frame = axes[i]
        if b - a == 1:
            # numpy hands a single row to another BLAS routine (gemv, dot), which rounds
            # otherwise; two copies of it go through gemm as a pose's many pairs always did
            c[a] = (rel[[a, a]] @ frame.T)[0]
            n_dot_axis[a] = (normals[[a, a]] @ frame[0])[0]
            continue
        c[a:b] = rel[a:b] @ frame.T
        n_dot_axis[a:b] = normals[a:b] @ frame[0]
    optical = np.ascontiguousarray(axes[pose, 0])
    norm = np.sqrt(np.matmul(optical[:, None, :], optical[:, :, None])[:, 0, 0])
    return c, n_dot_axis, np.repeat(norm, hi - lo)


_NORMAL_NORMS: weakref.WeakKeyDictionary[Mesh, np.ndarray] = weakref.WeakKeyDictionary()


def _normal_norms(mesh: Mesh) -> np.ndarray:
    """(F,) |n| of the unit normals: 1, or 0 for a degenerate face (whose cosine is then NaN)."""
    if mesh not in _NORMAL_NORMS:
        _NORMAL_NORMS[mesh] = np.linalg.norm(mesh.normals, axis=1)
    return _NORMAL_NORMS[mesh]


# -- culling: a grid of face cells, each with a bounding sphere of its face centres --------------


@dataclass(frozen=True, eq=False)
class _FaceGrid:
    order: np.ndarray  # (F,) faces sorted by cell
    starts: np.ndarray  # (C,) first position in `order` of each cell
    counts: np.ndarray  # (C,) faces per cell
    centres: np.ndarray  # (C, 3) bounding-sphere centres
    radii: np.ndarray  # (C,) bounding-sphere radii, slightly inflated
    cone_axes: np.ndarray  # (C, 3) unit mean normal of the cell's faces (zero if none)
    cone_half_angles_rad: np.ndarray  # (C,) largest angle of a face normal from the cone axis
    tree: cKDTree
    # (F,) each, in `order`: the faces' centre x, y, z, normal x, y, z, normal norm
    columns: tuple[np.ndarray, ...]


_GRIDS: weakref.WeakKeyDictionary[Mesh, dict[tuple, _FaceGrid]] = weakref.WeakKeyDictionary()
#: Grids kept per mesh: the whole mesh's, and the last few subsets' (a planner asks for the same
#: uncovered faces once per camera, heading and group pass).
_GRIDS_PER_MESH = 8
_GRIDS_LOCK = threading.Lock()


def _face_grid(mesh: Mesh, d_max_m: float, subset: np.ndarray | None = None) -> _FaceGrid:
    """A grid of face cells sized to the face density, cached per mesh, d_max and subset (by
    its contents: the same faces give the same grid)."""
    if subset is None:
        key = (d_max_m, None)
    else:
        faces = np.ascontiguousarray(subset, np.int64)
        key = (d_max_m, faces.size, hashlib.blake2b(faces.tobytes(), digest_size=16).digest())
    with _GRIDS_LOCK:  # evaluation runs in threads
        per_mesh = _GRIDS.setdefault(mesh, {})
        grid = per_mesh.get(key)
    if grid is None:
        grid = _build_face_grid(mesh, d_max_m, subset)
        with _GRIDS_LOCK:
            if len(per_mesh) >= _GRIDS_PER_MESH:
                per_mesh.pop(next(k for k in per_mesh if k[1] is not None))  # the oldest subset's
            per_mesh[key] = grid
    return grid


def _build_face_grid(mesh: Mesh, d_max_m: float, subset: np.ndarray | None = None) -> _FaceGrid:
    faces = np.arange(mesh.n_faces) if subset is None else subset
    m = mesh.centres[faces]
    # about 32 faces per cell on a surface: fewer cells cost less to test, smaller ones cull
    # tighter; bounded so that a cell stays small against a camera footprint
    density_per_m2 = mesh.n_faces / max(mesh.area, 1e-12)
    cell_m = float(np.clip(np.sqrt(32.0 / density_per_m2), d_max_m / 64.0, d_max_m / 8.0))
    key = np.floor((m - m.min(axis=0)) / cell_m).astype(np.int64)
    _, cell_of_face = np.unique(key, axis=0, return_inverse=True)
    cell_of_face = cell_of_face.ravel()
    local = np.argsort(cell_of_face, kind="stable")
    order = faces[local]
    counts = np.bincount(cell_of_face)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    sorted_m = m[local]
    lo = np.minimum.reduceat(sorted_m, starts, axis=0)
    hi = np.maximum.reduceat(sorted_m, starts, axis=0)
    centres = 0.5 * (lo + hi)
    dist = np.linalg.norm(sorted_m - np.repeat(centres, counts, axis=0), axis=1)
    # inflated so that rounding in the sphere tests can never drop a face the exact test keeps
    radii = np.maximum.reduceat(dist, starts) * (1 + 1e-9) + 1e-9
    # a cone holding every face normal of the cell, so that [d] can reject whole cells;
    # degenerate faces (zero normal) are never visible and do not widen it
    normals = mesh.normals[order]
    mean = np.add.reduceat(normals, starts, axis=0)
    norm = np.linalg.norm(mean, axis=1, keepdims=True)
    cone_axes = np.where(norm > 1e-12, mean / np.where(norm > 1e-12, norm, 1.0), 0.0)
    cosine = np.einsum("ij,ij->i", normals, np.repeat(cone_axes, counts, axis=0))
    no_normal = ~np.any(normals != 0, axis=1)
    angle = np.where(no_normal, 0.0, np.arccos(np.clip(cosine, -1.0, 1.0)))
    # arccos near 0 and pi is good to ~1e-8 rad only; the slack keeps the cull conservative
    half_angle = np.maximum.reduceat(angle, starts) + _ANGLE_SLACK_RAD
    half_angle[norm[:, 0] <= 1e-12] = np.pi
    tree = cKDTree(centres)
    columns = _face_columns(mesh, order)
    return _FaceGrid(order, starts, counts, centres, radii, cone_axes, half_angle, tree, columns)


def _candidate_cells(
    grid: _FaceGrid,
    poses: np.ndarray,
    axes: np.ndarray,
    criteria: Criteria,
    reach_m: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(pose, cell) pairs whose cell may hold a face meeting [b], [c] and [d] (and nearer than
    ``reach_m``, a bound the caller guarantees no farther face can meet)."""
    d, h, v = criteria.d_max_m, criteria.h_max, criteria.v_max
    if reach_m is not None:
        d = min(d, reach_m)
    # the region meeting [b] and [c] (a pyramid cut by the ball |c| < d) lies in the sphere of
    # centre p + a c and radius a, a = d sqrt(1 + h^2 + v^2) / 2, when a < d: its apex and the
    # corners where its edges leave the ball are all at distance a from that centre
    a = 0.5 * d * np.sqrt(1.0 + h * h + v * v)
    if a < d:
        centres, radius = poses[:, :3] + a * axes[:, 0], a
    else:
        centres, radius = poses[:, :3], d
    found = grid.tree.query_ball_point(
        centres, radius + float(grid.radii.max()), return_sorted=False
    )
    lengths = np.fromiter((len(x) for x in found), np.int64, count=len(found))
    if lengths.sum() == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    pose = np.repeat(np.arange(poses.shape[0]), lengths)
    cell = np.concatenate([np.asarray(x, np.int64) for x in found])
    rho = grid.radii[cell]
    c = np.einsum("nij,nj->ni", axes[pose], grid.centres[cell] - poses[pose, :3])
    # a sphere can hold a point of the pyramid only if it is not wholly outside a face plane
    keep = np.linalg.norm(c, axis=1) - rho < d
    keep &= c[:, 0] + rho > 0
    keep &= (h * c[:, 0] - np.abs(c[:, 2])) / np.sqrt(1 + h * h) + rho > 0
    keep &= (v * c[:, 0] - np.abs(c[:, 1])) / np.sqrt(1 + v * v) + rho > 0
    # [d] needs some normal within arccos(s_min) of the optical axis or of its opposite: the
    # cell's normals are all more than (angle to the cone axis - half-angle) away from it
    pose, cell = pose[keep], cell[keep]
    cosine = np.einsum("ij,ij->i", axes[pose, 0], grid.cone_axes[cell])
    angle = np.arccos(np.clip(cosine, -1.0, 1.0))
    reach = grid.cone_half_angles_rad[cell] + np.arccos(criteria.s_min) + _ANGLE_SLACK_RAD
    keep = (angle <= reach) | (angle >= np.pi - reach)
    return pose[keep], cell[keep]


def _expand_cells_at(
    grid: _FaceGrid, pose: np.ndarray, cell: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(pose, position in ``grid.order``) pairs for every face of each (pose, cell) pair."""
    counts = grid.counts[cell]
    total = int(counts.sum())
    first = np.cumsum(counts) - counts
    offset = np.arange(total) - np.repeat(first - grid.starts[cell], counts)
    return np.repeat(pose, counts), offset


def _csr_from_pairs(rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int]) -> sp.csr_matrix:
    """A bool csr_matrix with sorted indices from (row, col) pairs that are grouped by row."""
    indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=shape[0]))])
    if rows.shape[0] and np.any(np.diff(rows) < 0):
        order = np.argsort(rows, kind="stable")
        rows, cols = rows[order], cols[order]
    m = sp.csr_matrix((np.ones(cols.shape[0], bool), cols.astype(np.int64), indptr), shape=shape)
    m.sort_indices()
    return m


def _check_camera(camera: Camera) -> None:
    for label in ("fov_h_deg", "fov_v_deg"):
        fov = getattr(camera, label)
        if not (np.isfinite(fov) and 0.0 < fov < 180.0):
            raise ValueError(
                f"camera {camera.name!r}: {label}={fov} must be in (0, 180) degrees; a pinhole "
                f"camera cannot see 180 degrees or more"
            )
    if not (np.isfinite(camera.depression_deg) and -90.0 <= camera.depression_deg <= 90.0):
        raise ValueError(
            f"camera {camera.name!r}: depression_deg={camera.depression_deg} must be in [-90, 90]"
        )


# -- coverage of a set of images ------------------------------------------------------------------


def evaluate(
    mesh: Mesh,
    images: Sequence[Image],
    vehicle: Vehicle | Sequence[Camera],
    criteria: Criteria = Criteria(),
    *,
    previous: CoverageReport | None = None,
) -> CoverageReport:
    """Coverage of ``mesh`` by ``images``, as judged on site (section III-B).

    Images that are not ``ok`` are skipped (criterion [a]). The others are taken in time order
    (ties in list order); each face is credited to the first image that covers it. With
    ``criteria.imaging`` set, [a] is also judged per face from physics, each image's
    ``speed_mps`` and ``yaw_rate_rps`` giving its motion blur (see :func:`visibility`).

    Parameters
    ----------
    mesh : Mesh
    images : sequence of Image
        May be empty: then nothing is covered and the ratio is 0.
    vehicle : Vehicle or sequence of Camera
        Cameras are looked up by each image's ``camera`` name.
    criteria : Criteria
    previous : CoverageReport, optional
        A report on the same mesh with the same criteria whose images are the first images
        of ``images`` (the same objects). Their visibility is reused and only the new images
        are evaluated, which is how a mission adds its re-observation to its initial survey.

    Returns
    -------
    CoverageReport

    Raises
    ------
    KeyError
        If an image's camera is not one of the vehicle's (the message lists those).
    ValueError
        If ``previous`` does not fit (another mesh, other criteria, other first images).
    """
    images = tuple(images)
    cameras = _cameras_of(vehicle)
    names = tuple(c.name for c in cameras)
    image_camera = _image_camera_indices(images, names, vehicle)
    reused = 0
    if previous is not None:
        reused = _check_previous(previous, mesh, images, criteria, names)
    new = _visibility_of_images(mesh, images[reused:], image_camera[reused:], cameras, criteria)
    vis = new if previous is None else sp.vstack([previous.visibility, new], format="csr")
    return _report(mesh, images, image_camera, names, vis, criteria)


def _report(
    mesh: Mesh,
    images: tuple[Image, ...],
    image_camera: np.ndarray,
    names: tuple[str, ...],
    vis: sp.csr_matrix,
    criteria: Criteria,
) -> CoverageReport:
    n_faces = mesh.n_faces
    order = _time_order(images)
    # rows in time order; the first stored row of each column is then the first image
    by_time = vis[order].tocsc()
    by_time.sort_indices()
    covered = np.diff(by_time.indptr) > 0
    first_image = np.full(n_faces, -1, np.int64)
    first_image[covered] = order[by_time.indices[by_time.indptr[:-1][covered]]]
    camera = np.full(n_faces, -1, np.int64)
    camera[covered] = image_camera[first_image[covered]]
    areas = mesh.areas
    total = mesh.area
    ratio_by_camera = {
        name: float(areas[camera == k].sum() / total) for k, name in enumerate(names)
    }
    return CoverageReport(
        covered=covered,
        first_image=first_image,
        camera=camera,
        camera_names=names,
        ratio=float(areas[covered].sum() / total),
        ratio_by_camera=ratio_by_camera,
        uncovered=np.flatnonzero(~covered).astype(np.int64),
        visibility=vis,
        image_camera=image_camera,
        n_images_used=int(sum(im.ok for im in images)),
        images=images,
        criteria=criteria,
        mesh=mesh,
    )


def _visibility_of_images(
    mesh: Mesh,
    images: tuple[Image, ...],
    image_camera: np.ndarray,
    cameras: tuple[Camera, ...],
    criteria: Criteria,
) -> sp.csr_matrix:
    """(n_images, F) bool: criteria [a]-[e] per image; one visibility call per camera."""
    shape = (len(images), mesh.n_faces)
    if not images:
        return sp.csr_matrix(shape, dtype=bool)
    poses = stack_poses(list(images))
    ok = np.array([im.ok for im in images], bool)
    motion = np.array([[im.speed_mps, im.yaw_rate_rps] for im in images], np.float64)
    rows, cols = [], []
    for k, cam in enumerate(cameras):
        which = np.flatnonzero(ok & (image_camera == k))
        if which.shape[0] == 0:
            continue
        _check_camera(cam)
        ifov_rad = cam.ifov_rad if criteria.imaging is not None else None
        r, f = _visible_pairs(
            mesh,
            poses[which],
            cam.depression_deg,
            criteria,
            motion=motion[which],
            ifov_rad=ifov_rad,
        )
        rows.append(which[r])
        cols.append(f)
    if not rows:
        return sp.csr_matrix(shape, dtype=bool)
    return _csr_from_pairs(np.concatenate(rows), np.concatenate(cols), shape)


def _cameras_of(vehicle: Vehicle | Sequence[Camera]) -> tuple[Camera, ...]:
    cameras = tuple(vehicle.cameras if isinstance(vehicle, Vehicle) else vehicle)
    if not cameras or not all(isinstance(c, Camera) for c in cameras):
        raise TypeError(f"expected a Vehicle or a sequence of Camera; got {vehicle!r}")
    return cameras


def _image_camera_indices(
    images: tuple[Image, ...], names: tuple[str, ...], vehicle: Vehicle | Sequence[Camera]
) -> np.ndarray:
    index = {name: k for k, name in enumerate(names)}
    out = np.empty(len(images), np.int64)
    for i, im in enumerate(images):
        if im.camera not in index:
            owner = f"vehicle {vehicle.name!r}" if isinstance(vehicle, Vehicle) else "the cameras"
            raise KeyError(
                f"image {i} was taken by camera {im.camera!r}, unknown to {owner}; "
                f"known cameras: {', '.join(names)}"
            )
        out[i] = index[im.camera]
    return out


def _time_order(images: tuple[Image, ...]) -> np.ndarray:
    times = np.array([im.time_s for im in images], np.float64)
    return np.argsort(times, kind="stable").astype(np.int64)


def _check_previous(
    previous: CoverageReport,
    mesh: Mesh,
    images: tuple[Image, ...],
    criteria: Criteria,
    names: tuple[str, ...],
) -> int:
    k = len(previous.images)
    if previous.mesh is not mesh:
        raise ValueError("previous report was computed on another mesh")
    if previous.criteria != criteria:
        raise ValueError(f"previous report used {previous.criteria}, not {criteria}")
    if previous.camera_names != names:
        raise ValueError(f"previous report used cameras {previous.camera_names}, not {names}")
    same = len(images) >= k and all(
        a is b for a, b in zip(previous.images, images[:k], strict=True)
    )
    if not same:
        raise ValueError(
            f"previous report's {k} images must be the first {k} images given (same objects)"
        )
    return k


# -- quality of eq. (6) and the best image per face -----------------------------------------------


def quality(
    mesh: Mesh,
    images: Sequence[Image],
    vehicle: Vehicle | Sequence[Camera],
    criteria: Criteria = Criteria(),
    *,
    visibility: sp.csr_matrix | None = None,
) -> sp.csr_matrix:
    """Quality q of eq. (6) of every covering (image, face) pair.

    q = kappa (3 - d / d_max - |c_z| / |c_x| - |c_y| / |c_x| + |n . c| / (|n| |c|)), with the
    notation of :func:`visibility`. The paper prints "n x c" in the last term; we read it as the
    cosine of criterion [d] (a cross product would give a vector, and eq. (6) says q is "evaluated
    by the same way as section III-B"), with its absolute value as in [d]. kappa = 1 for every
    pair that meets [a]-[e] and 0 otherwise; pairs with kappa = 0 are not stored. Stored values
    are always positive: each term is bounded by the criteria (q > 3 - 1 - h_max - v_max + s_min).

    The physics of ``criteria.imaging`` enters q only through kappa: a pair too dark, outside
    the strobe's beam or blurred fails [a], so kappa = 0 and it is not stored. The formula
    itself is the paper's and does not weigh brightness or blur (a nearer face already scores
    higher through d / d_max, as the paper's brighter near images in section VIII suggest).

    Parameters
    ----------
    mesh : Mesh
    images : sequence of Image
    vehicle : Vehicle or sequence of Camera
    criteria : Criteria
    visibility : (n_images, F) bool csr_matrix, optional
        ``evaluate(...).visibility`` for the same images, to skip recomputing it.

    Returns
    -------
    (n_images, F) float64 csr_matrix with sorted indices; rows of images not ``ok`` are empty.
    """
    images = tuple(images)
    cameras = _cameras_of(vehicle)
    names = tuple(c.name for c in cameras)
    image_camera = _image_camera_indices(images, names, vehicle)
    if visibility is None:
        visibility = _visibility_of_images(mesh, images, image_camera, cameras, criteria)
    elif visibility.shape != (len(images), mesh.n_faces):
        raise ValueError(
            f"visibility has shape {visibility.shape}, not ({len(images)}, {mesh.n_faces})"
        )
    vis = sp.csr_matrix(visibility, dtype=bool)
    vis.sort_indices()
    faces = vis.indices.astype(np.int64)
    q = np.zeros(faces.shape[0])
    poses = stack_poses(list(images))
    depression = np.array([c.depression_deg for c in cameras])[image_camera]
    normal_norms = _normal_norms(mesh)
    for i in np.flatnonzero(np.diff(vis.indptr)):
        lo, hi = vis.indptr[i], vis.indptr[i + 1]
        f = faces[lo:hi]
        axes = camera_axes(poses[i : i + 1, 3], depression[i])[0]
        rel = mesh.centres[f] - poses[i, :3]
        c = rel @ axes.T
        cosine = np.abs(mesh.normals[f] @ axes[0]) / (normal_norms[f] * np.linalg.norm(axes[0]))
        q[lo:hi] = (
            3.0
            - np.sqrt(np.einsum("ij,ij->i", rel, rel)) / criteria.d_max_m
            - np.abs(c[:, 2]) / np.abs(c[:, 0])
            - np.abs(c[:, 1]) / np.abs(c[:, 0])
            + cosine
        )
    return sp.csr_matrix((q, faces, vis.indptr.copy()), shape=vis.shape)


def best_images(
    mesh: Mesh,
    images: Sequence[Image],
    vehicle: Vehicle | Sequence[Camera],
    criteria: Criteria = Criteria(),
    *,
    visibility: sp.csr_matrix | None = None,
) -> BestImages:
    """For each face the image of highest q (eq. 6): the post-processing of section V.

    Unlike :func:`evaluate`, which credits a face to the first image that covers it, this looks
    at every covering image. Ties go to the earliest image in time order (then list order).

    Parameters
    ----------
    mesh, images, vehicle, criteria, visibility
        As for :func:`quality`.

    Returns
    -------
    BestImages
    """
    images = tuple(images)
    cameras = _cameras_of(vehicle)
    names = tuple(c.name for c in cameras)
    q = quality(mesh, images, cameras, criteria, visibility=visibility).tocoo()
    n_faces = mesh.n_faces
    image = np.full(n_faces, -1, np.int64)
    best_q = np.zeros(n_faces)
    camera = np.full(n_faces, -1, np.int64)
    if q.nnz:
        rank = np.empty(len(images), np.int64)
        rank[_time_order(images)] = np.arange(len(images))
        row, col = q.row.astype(np.int64), q.col.astype(np.int64)
        # per face: highest q first, then earliest in time
        order = np.lexsort((rank[row], -q.data, col))
        col_sorted = col[order]
        first = order[np.flatnonzero(np.r_[True, col_sorted[1:] != col_sorted[:-1]])]
        image[col[first]] = row[first]
        best_q[col[first]] = q.data[first]
        camera[col[first]] = _image_camera_indices(images, names, cameras)[row[first]]
    return BestImages(image=image, q=best_q, camera=camera, camera_names=names)


def ground_truth_coverage(
    terrain: Terrain,
    images: Sequence[Image],
    vehicle: Vehicle | Sequence[Camera],
    criteria: Criteria = Criteria(),
) -> CoverageReport:
    """Coverage of the terrain's true mesh by the same images: what was really imaged.

    :func:`evaluate` on ``terrain.mesh`` with each image at its *true* pose (the logged pose is
    the navigation estimate, which the on-site evaluation uses); the result is not comparable
    face by face with a report on the reconstructed mesh, only by its ratios.
    """
    return evaluate(terrain.mesh, as_true_images(list(images)), vehicle, criteria)
