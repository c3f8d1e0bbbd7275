"""The paper's own mesh evaluation (section III-B), literally: the reference the fast one equals.

Every (pose, face) pair is tested against [b]-[d] and front-facing, then, with
``criteria.imaging``, against [a] from physics written out pair by pair in scalar arithmetic
(:func:`shot_normally_literally`, independent of ``replan.imaging``'s vectorised methods), and
[e] is the point-in-triangle sign test against every other face, O(F) per pair (vectorised over
the faces only).
Alongside the verdict it reports which pairs lie within a small margin of a threshold or of a
grazing occlusion, where float32 ray casting and float64 arithmetic may honestly disagree.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from replan.coverage import Criteria
from replan.geometry import camera_axes
from replan.imaging import Imaging
from replan.mesh import Mesh
from replan.vehicle import Camera

#: Margins below which a pair is ambiguous: relative for thresholds, metres for occlusion
#: geometry (embree works in float32, about 1e-6 m over a 10 m scene).
THRESHOLD_EPS = 1e-9
GEOMETRY_EPS_M = 1e-5
#: Below this sine between the eye vector and its target's plane, the pair is ambiguous.
GRAZING_SINE = 0.05


@dataclass(frozen=True)
class ReferenceVisibility:
    """Per (pose, face) pair, each (n_poses, F) bool.

    visible: criteria [a]-[e] hold; occluded: [a]-[d] hold but [e] fails; ambiguous: some
    margin is within eps of its threshold, so float rounding may decide the verdict.
    """

    visible: np.ndarray
    occluded: np.ndarray
    ambiguous: np.ndarray


def reference_visibility(
    mesh: Mesh,
    poses: np.ndarray,
    camera: Camera,
    criteria: Criteria | None = None,
    margins: bool = True,
    motion: np.ndarray | None = None,
) -> ReferenceVisibility:
    """The paper's test for every (pose, face) pair; see the module docstring.

    ``margins=False`` skips the ambiguity margins (``ambiguous`` is then all false), to time
    the paper's test alone. ``motion`` (n, 2): speed (m/s) and yaw rate (rad/s) per pose for
    the blur of [a]; None: at rest.
    """
    criteria = Criteria() if criteria is None else criteria
    poses = np.asarray(poses, np.float64).reshape(-1, 4)
    motion = np.zeros((poses.shape[0], 2)) if motion is None else np.asarray(motion, float)
    tri = mesh.triangles
    centres = tri.mean(axis=1)
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n_faces = mesh.n_faces
    visible = np.zeros((poses.shape[0], n_faces), bool)
    ambiguous = np.zeros((poses.shape[0], n_faces), bool)
    occluded_pairs = np.zeros((poses.shape[0], n_faces), bool)
    for i, pose in enumerate(poses):
        p = pose[:3]
        axes = camera_axes(np.array([pose[3]]), camera.depression_deg)[0]
        optical = axes[0]
        rel = centres - p
        c = rel @ axes.T
        d = np.linalg.norm(rel, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio_z = np.abs(c[:, 2] / c[:, 0])
            ratio_y = np.abs(c[:, 1] / c[:, 0])
            cosine = np.abs(normals @ optical) / (
                np.linalg.norm(normals, axis=1) * np.linalg.norm(optical)
            )
        facing = np.einsum("ij,ij->i", normals, p - centres)
        ok = (d < criteria.d_max_m) & (c[:, 0] > 0)
        ok &= (ratio_z < criteria.h_max) & (ratio_y < criteria.v_max)
        ok &= cosine > criteria.s_min
        if criteria.front_facing_only:
            ok &= facing > 0
        near = _near(d, criteria.d_max_m) | _near(c[:, 0], 0.0, scale=d)
        near |= _near(ratio_z, criteria.h_max) | _near(ratio_y, criteria.v_max)
        near |= _near(cosine, criteria.s_min)
        if criteria.front_facing_only:
            near |= _near(facing, 0.0, scale=np.linalg.norm(normals, axis=1) * d)
        for f in np.flatnonzero(ok):
            if criteria.imaging is not None:
                shot, fragile = shot_normally_literally(
                    criteria.imaging, camera, p, centres[f], normals[f], c[f], *motion[i]
                )
                near[f] |= fragile
                if not shot:
                    ok[f] = False
                    continue
            occluded, grazing = occluded_by_any(tri, normals, p, centres[f], f, criteria, margins)
            ok[f] = not occluded
            occluded_pairs[i, f] = occluded
            near[f] |= grazing
        visible[i] = ok
        ambiguous[i] = near if margins else False
    return ReferenceVisibility(visible, occluded_pairs, ambiguous)


def shot_normally_literally(
    imaging: Imaging,
    camera: Camera,
    p: np.ndarray,
    m: np.ndarray,
    n: np.ndarray,
    c: np.ndarray,
    speed_mps: float,
    yaw_rate_rps: float,
) -> tuple[bool, bool]:
    """[a] from physics for one (pose, face) pair, one number at a time.

    With r = |m - p|, cos i = |n . (p - m)| / (|n| r) and (c_x, c_y, c_z) the face centre in the
    camera frame, the face is shot normally when

    - GN / N >= r exp(c r) / sqrt(cos i) (lit; never when cos i = 0),
    - |c_y / c_x| < tan(beam_h / 2) and |c_z / c_x| < tan(beam_v / 2) (in the strobe's beam),
    - exposure (v / r + omega) / (fov_h / pixels_h) <= blur_max_px (sharp).

    Returns
    -------
    shot : bool
    fragile : bool
        Some margin is within a relative THRESHOLD_EPS of its threshold.
    """
    r = math.sqrt(sum((float(a) - float(b)) ** 2 for a, b in zip(m, p, strict=True)))
    dot = sum(float(a) * (float(b) - float(e)) for a, b, e in zip(n, p, m, strict=True))
    cos_incidence = abs(dot) / (math.sqrt(sum(float(a) ** 2 for a in n)) * r)
    available = imaging.guide_number_m / imaging.f_number
    if cos_incidence > 0:
        needed = r * math.exp(imaging.attenuation_per_m * r) / math.sqrt(cos_incidence)
    else:
        needed = math.inf
    lit = available >= needed
    across, along = abs(float(c[1]) / float(c[0])), abs(float(c[2]) / float(c[0]))
    half_h = math.tan(math.radians(imaging.beam_h_deg) / 2)
    half_v = math.tan(math.radians(imaging.beam_v_deg) / 2)
    in_beam = across < half_h and along < half_v
    ifov = math.radians(camera.fov_h_deg) / camera.pixels_h
    blur = imaging.exposure_s * (speed_mps / r + yaw_rate_rps) / ifov
    sharp = blur <= imaging.blur_max_px

    def near(value: float, threshold: float) -> bool:
        return abs(value - threshold) <= THRESHOLD_EPS * (abs(value) + abs(threshold))

    fragile = (needed < math.inf and near(needed, available)) or near(across, half_h)
    fragile = fragile or near(along, half_v) or near(blur, imaging.blur_max_px)
    return lit and in_beam and sharp, fragile


def occluded_by_any(
    tri: np.ndarray,
    normals: np.ndarray,
    p: np.ndarray,
    m: np.ndarray,
    target: int,
    criteria: Criteria,
    margins: bool = True,
) -> tuple[bool, bool]:
    """[e]: is the eye vector p -> m blocked by a face other than ``target``?

    For each face k: 1) intersect the line p + t r with the plane of k; 2) the intersection i is
    inside k when the signs of n1 x n2, n2 x n3 and n3 x n1 (n_j = v_j - i) along k's normal are
    the same; k occludes when i lies between the camera and ``tolerance`` short of m.

    Returns
    -------
    occluded : bool
    grazing : bool
        Some face is within :data:`GEOMETRY_EPS_M` of changing the verdict.
    """
    r = m - p
    length = np.linalg.norm(r)
    v1, v2, v3 = tri[:, 0], tri[:, 1], tri[:, 2]
    den = normals @ r
    num = np.einsum("ij,ij->i", normals, v1 - p)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = num / den
    hit_point = p + t[:, None] * r
    n1, n2, n3 = v1 - hit_point, v2 - hit_point, v3 - hit_point
    s1 = np.einsum("ij,ij->i", np.cross(n1, n2), normals)
    s2 = np.einsum("ij,ij->i", np.cross(n2, n3), normals)
    s3 = np.einsum("ij,ij->i", np.cross(n3, n1), normals)
    inside = ((s1 > 0) & (s2 > 0) & (s3 > 0)) | ((s1 < 0) & (s2 < 0) & (s3 < 0))
    along_m = t * length
    between = (along_m > 0) & (along_m < length - criteria.occlusion_tolerance_m)
    candidate = np.isfinite(t) & (den != 0)
    candidate[target] = False
    occluded = bool(np.any(candidate & inside & between))
    if not margins:
        return occluded, False

    # The verdict is fragile where the trimmed segment passes within eps of an edge of another
    # face (a near hit or near miss), where a hit lies within eps of either end, and where the
    # segment grazes its own target (a float32 caster may then hit the target short of m).
    end = p + r * (1.0 - criteria.occlusion_tolerance_m / length)
    others = np.ones(tri.shape[0], bool)
    others[target] = False
    near_edge = np.zeros(tri.shape[0], bool)
    for a, b in ((v1, v2), (v2, v3), (v3, v1)):
        near_edge |= _segment_distances(p, end, a, b) < GEOMETRY_EPS_M
    near_ends = (np.abs(along_m) < GEOMETRY_EPS_M) | (
        np.abs(along_m - (length - criteria.occlusion_tolerance_m)) < GEOMETRY_EPS_M
    )
    with np.errstate(invalid="ignore", divide="ignore"):
        target_sine = abs(den[target]) / (np.linalg.norm(normals[target]) * length)
    grazing = bool(np.any(others & (near_edge | (near_ends & inside))))
    grazing |= bool(target_sine < GRAZING_SINE)
    return occluded, grazing


def _segment_distances(
    p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray
) -> np.ndarray:
    """(k,) distance between the segment p0-p1 (3,) and each segment q0-q1 (k, 3)."""
    u = p1 - p0
    v = q1 - q0
    w = p0 - q0
    a = u @ u
    b = v @ u
    c = np.einsum("ij,ij->i", v, v)
    d = w @ u
    e = np.einsum("ij,ij->i", v, w)
    denom = a * c - b * b
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(denom > 1e-12 * a * c, np.clip((b * e - c * d) / denom, 0.0, 1.0), 0.0)
        t = np.where(c > 0, (b * s + e) / c, 0.0)
        # clamp t, then recompute s for the clamped t
        t = np.clip(t, 0.0, 1.0)
        s = np.clip((b * t - d) / a, 0.0, 1.0)
    closest = p0 + s[:, None] * u - (q0 + t[:, None] * v)
    return np.linalg.norm(closest, axis=1)


def _near(value: np.ndarray, threshold: float, scale: np.ndarray | float = 1.0) -> np.ndarray:
    """Within a relative THRESHOLD_EPS of the threshold (NaN counts as not near)."""
    scale = np.maximum(np.abs(threshold) + np.abs(scale), 1e-300)
    with np.errstate(invalid="ignore"):
        return np.abs(value - threshold) <= THRESHOLD_EPS * scale
