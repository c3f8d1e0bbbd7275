"""Tests of the coverage evaluator: each criterion on scenes built to a known answer, equality
with the paper's brute-force test, report invariants, eq. (6), and bad input."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from reference_coverage import reference_visibility

from replan.coverage import (
    BestImages,
    CoverageReport,
    Criteria,
    best_images,
    evaluate,
    ground_truth_coverage,
    quality,
    visibility,
)
from replan.images import Image
from replan.mesh import Mesh
from replan.terrain import from_heightmap, heightmap_mesh
from replan.vehicle import TRI_TON, Camera

DOWN = TRI_TON.camera("downward")
FORWARD = TRI_TON.camera("forward")
ORIGIN = np.array([[0.0, 0.0, 0.0, 0.0]])


def triangle(centre, normal, size_m: float = 0.05) -> np.ndarray:
    """(3, 3) an equilateral triangle centred at ``centre``, counter-clockwise about ``normal``."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(n, helper)
    u /= np.linalg.norm(u)
    w = np.cross(n, u)
    angles = np.deg2rad([0.0, 120.0, 240.0])
    return np.asarray(centre, float) + size_m * (
        np.cos(angles)[:, None] * u + np.sin(angles)[:, None] * w
    )


def mesh_of(*triangles: np.ndarray) -> Mesh:
    v = np.concatenate(triangles)
    return Mesh(v, np.arange(v.shape[0]).reshape(-1, 3))


def square(centre, half_m: float, z_up: bool = True) -> list[np.ndarray]:
    """Two triangles of a horizontal square, normal up (or down)."""
    cx, cy, cz = centre
    a, b = np.array([cx - half_m, cy - half_m, cz]), np.array([cx + half_m, cy - half_m, cz])
    c, d = np.array([cx + half_m, cy + half_m, cz]), np.array([cx - half_m, cy + half_m, cz])
    tris = [np.stack([a, b, c]), np.stack([a, c, d])]
    return tris if z_up else [t[::-1] for t in tris]


def seen(mesh: Mesh, camera: Camera = DOWN, poses=ORIGIN, criteria=None) -> np.ndarray:
    """Dense visibility, checked against the reference on the way (scenes must be unambiguous)."""
    criteria = Criteria() if criteria is None else criteria
    fast = visibility(mesh, poses, camera, criteria).toarray()
    ref = reference_visibility(mesh, poses, camera, criteria)
    assert not ref.ambiguous.any()
    assert np.array_equal(fast, ref.visible)
    return fast


# -- one criterion at a time ----------------------------------------------------------------------
# The downward camera at the origin with yaw 0 has its optical axis along -z, the image
# horizontal (c_y) along world y and the image vertical (c_z) along world x.


@pytest.mark.parametrize(("depth_m", "expected"), [(3.999, True), (4.001, False)])
def test_b_distance_just_inside_and_outside_d_max(depth_m, expected):
    mesh = mesh_of(triangle([0, 0, -depth_m], [0, 0, 1]))
    assert seen(mesh)[0, 0] == expected


@pytest.mark.parametrize(("x_m", "expected"), [(0.939, True), (0.941, False), (-0.939, True)])
def test_c_h_max_bounds_the_image_vertical(x_m, expected):
    # c_z / c_x = x / 2 against h_max = 0.47
    mesh = mesh_of(triangle([x_m, 0, -2.0], [0, 0, 1]))
    assert seen(mesh)[0, 0] == expected


@pytest.mark.parametrize(("y_m", "expected"), [(0.759, True), (0.761, False), (-0.759, True)])
def test_c_v_max_bounds_the_image_horizontal(y_m, expected):
    # c_y / c_x = y / 2 against v_max = 0.38 (tighter than h_max: the axes are not swapped)
    mesh = mesh_of(triangle([0, y_m, -2.0], [0, 0, 1]))
    assert seen(mesh)[0, 0] == expected


@pytest.mark.parametrize(("tilt_deg", "expected"), [(44.0, True), (45.5, False)])
def test_d_angle_between_normal_and_optical_axis(tilt_deg, expected):
    # cos 44 = 0.719 > 0.71 > cos 45.5 = 0.701
    t = np.deg2rad(tilt_deg)
    mesh = mesh_of(triangle([0, 0, -2.0], [np.sin(t), 0, np.cos(t)]))
    assert seen(mesh)[0, 0] == expected


def test_c_face_behind_the_camera_is_never_visible():
    # everything but the sign of c_x passes: on the axis, facing the camera, within d_max
    mesh = mesh_of(triangle([0, 0, 2.0], [0, 0, -1]))
    assert not seen(mesh)[0, 0]
    assert not seen(mesh, criteria=Criteria(front_facing_only=False))[0, 0]


def test_face_seen_from_its_back_needs_front_facing_off():
    mesh = mesh_of(triangle([0, 0, -2.0], [0, 0, -1]))
    assert not seen(mesh)[0, 0]
    assert seen(mesh, criteria=Criteria(front_facing_only=False))[0, 0]


@pytest.mark.parametrize("wall_faces_up", [True, False])
def test_e_face_hidden_behind_a_wall_and_seen_without_it(wall_faces_up):
    target = triangle([0, 0, -2.0], [0, 0, 1])
    # off-centre: the sign test misses a ray through the shared diagonal of the two triangles
    wall = square([0.05, 0.02, -1.0], 0.3, z_up=wall_faces_up)
    assert not seen(mesh_of(target, *wall))[0, 0]
    assert seen(mesh_of(target))[0, 0]


@pytest.mark.parametrize(("gap_m", "expected"), [(0.0005, True), (0.005, False)])
def test_e_occluders_within_the_tolerance_do_not_count(gap_m, expected):
    target = triangle([0, 0, -2.0], [0, 0, 1])
    lid = square([0.05, 0.02, -2.0 + gap_m], 0.2)
    assert seen(mesh_of(target, *lid))[0, 0] == expected


def test_e_a_face_seen_edge_on_does_not_occlude_itself():
    # eye vectors within 1e-6..1e-3 rad of the target's plane: float32 ray casting alone often
    # hits the target itself more than 1 mm before its centre; [e] counts only other faces
    criteria = Criteria(s_min=0.0, front_facing_only=False, h_max=1.0, v_max=1.0)
    self_hits = 0
    for seed in range(40):
        rng = np.random.default_rng(seed)
        centre = np.array([*rng.uniform(-0.5, 0.5, 2), -3.0])
        eye = centre / np.linalg.norm(centre)
        azimuth = rng.uniform(0, 2 * np.pi)
        normal = np.array([np.cos(azimuth), np.sin(azimuth), 0.0])
        normal -= (normal @ eye) * eye
        normal = normal / np.linalg.norm(normal) + 10 ** rng.uniform(-6, -3) * eye
        far_away = triangle([8, 8, -6], [0, 0, 1], 0.5)  # moves embree's float32 origin
        mesh = mesh_of(triangle(centre, normal, 0.8), far_away)
        assert visibility(mesh, ORIGIN, DOWN, criteria)[0, 0]
        self_hits += int(mesh.segments_blocked(ORIGIN[:, :3], mesh.centres[:1])[0])
    assert self_hits > 0


def test_forward_camera_follows_the_heading():
    # a wall 2 m along +y facing -y, at the forward camera's depression below the horizon
    depression = np.deg2rad(FORWARD.depression_deg)
    centre = [0.0, 2.0 * np.cos(depression), 2.0 * np.sin(depression)]
    mesh = mesh_of(triangle(centre, [0, -1, 0]))
    poses = np.array([[0, 0, 0, 0.0], [0, 0, 0, np.pi / 2], [0, 0, 0, -np.pi / 2]])
    assert seen(mesh, FORWARD, poses)[:, 0].tolist() == [False, True, False]


# -- equality with the paper's brute-force test ----------------------------------------------------


def random_scene(seed: int) -> tuple[Mesh, np.ndarray, Criteria]:
    """A rough heightmap with floating plates above it, poses above both, random criteria."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(5, 9))
    z = -5.0 + rng.uniform(0.0, 1.2) * rng.standard_normal((n, n))
    ground = heightmap_mesh(z, 0.6, (-0.3 * n, -0.3 * n)).triangles
    plates = [
        triangle(
            [*rng.uniform(-1.5, 1.5, 2), rng.uniform(-4.5, -3.0)],
            rng.normal(size=3),
            rng.uniform(0.2, 0.8),
        )
        for _ in range(int(rng.integers(0, 6)))
    ]
    mesh = mesh_of(*ground, *plates)
    k = int(rng.integers(3, 9))
    poses = np.column_stack(
        [rng.uniform(-2, 2, (k, 2)), rng.uniform(-3.0, -1.5, k), rng.uniform(-np.pi, np.pi, k)]
    )
    criteria = Criteria(
        d_max_m=float(rng.uniform(2.0, 6.0)),
        h_max=float(rng.uniform(0.2, 1.2)),
        v_max=float(rng.uniform(0.2, 1.2)),
        s_min=float(rng.uniform(0.0, 0.9)),
        front_facing_only=bool(rng.integers(0, 2)),
    )
    return mesh, poses, criteria


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), camera=st.sampled_from(TRI_TON.cameras))
def test_visibility_equals_the_paper_brute_force_test(seed, camera):
    mesh, poses, criteria = random_scene(seed)
    fast = visibility(mesh, poses, camera, criteria).toarray()
    ref = reference_visibility(mesh, poses, camera, criteria)
    decided = ~ref.ambiguous
    assert np.array_equal(fast[decided], ref.visible[decided])


def test_ray_casting_split_over_threads_equals_one_call(monkeypatch):
    from replan import coverage

    mesh, poses, criteria = random_scene(7)
    rng = np.random.default_rng(0)
    starts = np.repeat(poses[:, :3], 200, axis=0)
    ends = mesh.centres[rng.integers(0, mesh.n_faces, starts.shape[0])]
    one_call = mesh.segments_blocked(starts, ends, 1e-3)
    monkeypatch.setattr(coverage, "_SEGMENTS_PER_THREAD", 100)
    monkeypatch.setattr(coverage.os, "cpu_count", lambda: 4)
    assert np.array_equal(coverage._segments_blocked(mesh, starts, ends, 1e-3), one_call)
    assert one_call.any() and not one_call.all()


def test_random_scenes_exercise_occlusion():
    # the equality above means little unless the scenes hide faces behind others
    occluded = visible = 0
    for seed in range(8):
        mesh, poses, criteria = random_scene(seed)
        ref = reference_visibility(mesh, poses, DOWN, criteria)
        occluded += int(ref.occluded.sum())
        visible += int(ref.visible.sum())
    assert occluded >= 20
    assert visible >= 100


# -- the coverage report --------------------------------------------------------------------------


def survey_images(seed: int, n: int = 24) -> tuple[Mesh, list[Image]]:
    rng = np.random.default_rng(seed)
    z = -5.0 + 0.6 * rng.standard_normal((12, 12))
    mesh = heightmap_mesh(z, 0.4, (-2.2, -2.2))
    images = [
        Image(
            camera=str(rng.choice(["forward", "downward"])),
            pose=np.array([*rng.uniform(-2, 2, 2), rng.uniform(-3.5, -2.5), rng.uniform(-3, 3)]),
            time_s=float(rng.uniform(0, 100)),
            ok=bool(rng.random() > 0.15),
        )
        for _ in range(n)
    ]
    return mesh, images


def test_ratio_is_covered_area_over_total_area():
    mesh, images = survey_images(1)
    report = evaluate(mesh, images, TRI_TON)
    assert 0 < report.ratio < 1
    assert report.ratio == pytest.approx(mesh.areas[report.covered].sum() / mesh.areas.sum())
    assert sum(report.ratio_by_camera.values()) == pytest.approx(report.ratio)
    assert set(report.ratio_by_camera) == {"forward", "downward"}
    assert np.array_equal(report.uncovered, np.flatnonzero(~report.covered))
    assert report.n_images_used == sum(im.ok for im in images)


def test_report_rows_are_the_visibility_of_each_ok_image():
    mesh, images = survey_images(2)
    report = evaluate(mesh, images, TRI_TON)
    for i, im in enumerate(images):
        row = report.visibility[i].toarray()[0]
        if im.ok:
            expected = visibility(mesh, im.pose, TRI_TON.camera(im.camera)).toarray()[0]
            assert np.array_equal(row, expected)
        else:
            assert not row.any()
    # first_image is the earliest ok image (by time) whose row covers the face
    times = np.array([im.time_s for im in images])
    dense = report.visibility.toarray()
    for f in np.flatnonzero(report.covered)[:50]:
        covering = np.flatnonzero(dense[:, f])
        assert report.first_image[f] == covering[np.argmin(times[covering])]
        assert report.camera_label[f] == images[report.first_image[f]].camera


def test_coverage_never_decreases_when_images_are_added():
    mesh, images = survey_images(3, n=30)
    images = sorted(images, key=lambda im: im.time_s)
    previous = evaluate(mesh, [], TRI_TON)
    for k in range(1, len(images) + 1, 3):
        report = evaluate(mesh, images[:k], TRI_TON)
        assert report.ratio >= previous.ratio
        assert np.all(report.covered >= previous.covered)
        # images come in time order, so faces keep the image that first covered them
        kept = previous.covered
        assert np.array_equal(report.first_image[kept], previous.first_image[kept])
        previous = report


def test_extending_a_report_equals_evaluating_from_scratch():
    mesh, images = survey_images(4, n=30)
    initial = evaluate(mesh, images[:18], TRI_TON)
    extended = evaluate(mesh, images, TRI_TON, previous=initial)
    scratch = evaluate(mesh, images, TRI_TON)
    assert extended.ratio == scratch.ratio
    assert np.array_equal(extended.first_image, scratch.first_image)
    assert np.array_equal(extended.camera, scratch.camera)
    assert (extended.visibility != scratch.visibility).nnz == 0
    with pytest.raises(ValueError, match="first 18 images"):
        evaluate(mesh, images[1:], TRI_TON, previous=initial)
    with pytest.raises(ValueError, match="another mesh"):
        evaluate(heightmap_mesh(np.zeros((3, 3)), 1.0), images, TRI_TON, previous=initial)


def test_no_images_means_no_coverage():
    mesh, _ = survey_images(5)
    report = evaluate(mesh, [], TRI_TON)
    assert report.ratio == 0.0
    assert report.ratio_by_camera == {"forward": 0.0, "downward": 0.0}
    assert report.uncovered.shape == (mesh.n_faces,)
    assert np.all(report.first_image == -1) and np.all(report.camera == -1)
    assert report.visibility.shape == (0, mesh.n_faces)


def test_images_not_shot_normally_cover_nothing():
    mesh = mesh_of(triangle([0, 0, -2.0], [0, 0, 1]))
    bad = Image("downward", ORIGIN[0], time_s=0.0, ok=False)
    assert evaluate(mesh, [bad], TRI_TON).ratio == 0.0
    assert evaluate(mesh, [bad, Image("downward", ORIGIN[0], 1.0)], TRI_TON).ratio == 1.0


def test_ground_truth_coverage_scores_the_terrain_mesh():
    terrain = from_heightmap(np.full((4, 4), -5.0), 0.5, (-0.75, -0.75))
    images = [Image("downward", np.array([0.0, 0.0, -3.0, 0.0]))]
    report = ground_truth_coverage(terrain, images, TRI_TON)
    assert isinstance(report, CoverageReport)
    assert report.mesh is terrain.mesh
    # the 1.5 m square seen from 2 m: |x| < 0.94, |y| < 0.76 holds for every centre
    assert report.ratio == 1.0


# -- quality (eq. 6) and the best image --------------------------------------------------------


def test_quality_equals_eq6_on_a_hand_computed_case():
    # centre (0.4, 0.3, -1.2) below the downward camera: d = 1.3, c_x = 1.2, c_z = 0.4 (world x),
    # c_y = 0.3; normal (0.6, 0, 0.8) so |n . c| = 0.8.
    # q = 3 - 1.3 / 4 - 0.4 / 1.2 - 0.3 / 1.2 + 0.8 = 3.225 - 1/3
    mesh = mesh_of(triangle([0.4, 0.3, -1.2], [0.6, 0.0, 0.8]))
    q = quality(mesh, [Image("downward", ORIGIN[0])], TRI_TON)
    assert q.shape == (1, 1) and q.nnz == 1
    assert q[0, 0] == pytest.approx(3.225 - 1.0 / 3.0, abs=1e-12)


def test_quality_is_stored_only_for_covering_pairs_and_is_positive():
    mesh, images = survey_images(6)
    report = evaluate(mesh, images, TRI_TON)
    q = quality(mesh, images, TRI_TON, visibility=report.visibility)
    assert ((q != 0) != report.visibility).nnz == 0
    assert q.data.min() > 3 - 1 - 0.47 - 0.38 + 0.71
    assert (q != quality(mesh, images, TRI_TON)).nnz == 0


def test_first_image_is_on_site_best_image_is_post_processing():
    # one face seen first from 3.5 m, later from 1 m: the paper's on-site evaluation keeps the
    # first (far) image, post-processing picks the near one of higher q. The list is not in
    # time order, to check that time, not position, decides "first".
    mesh = mesh_of(triangle([0, 0, -2.0], [0, 0, 1]))
    near = Image("downward", np.array([0, 0, -1.0, 0]), time_s=20.0)
    far = Image("downward", np.array([0, 0, 1.5, 0]), time_s=10.0)
    images = [near, far]
    report = evaluate(mesh, images, TRI_TON)
    best = best_images(mesh, images, TRI_TON)
    assert isinstance(best, BestImages)
    assert report.first_image[0] == 1
    assert best.image[0] == 0
    assert best.q[0] == pytest.approx(3 - 1.0 / 4 + 1)
    assert best.camera_names[best.camera[0]] == "downward"


def test_best_image_ties_go_to_the_earliest_image():
    mesh = mesh_of(triangle([0, 0, -2.0], [0, 0, 1]), triangle([5, 5, 5], [0, 0, 1]))
    same = [Image("downward", ORIGIN[0], time_s=t) for t in (30.0, 10.0, 20.0)]
    best = best_images(mesh, same, TRI_TON)
    assert best.image.tolist() == [1, -1]
    assert best.q[1] == 0.0 and best.camera[1] == -1


# -- bad input ------------------------------------------------------------------------------------


def test_nan_pose_is_an_error():
    mesh = mesh_of(triangle([0, 0, -2.0], [0, 0, 1]))
    with pytest.raises(ValueError, match="not finite"):
        visibility(mesh, np.array([[0.0, np.nan, 0.0, 0.0]]), DOWN)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"s_min": 1.5}, "s_min=1.5 must be in"),
        ({"s_min": -0.1}, "s_min=-0.1 must be in"),
        ({"d_max_m": -4.0}, "d_max_m=-4.0 must be a positive"),
        ({"d_max_m": float("inf")}, "d_max_m=inf must be a positive finite"),
        ({"h_max": 0.0}, "h_max=0.0 must be a positive"),
        ({"v_max": float("nan")}, "v_max=nan must be"),
        ({"occlusion_tolerance_m": -1e-3}, "occlusion_tolerance_m=-0.001"),
        ({"occlusion_tolerance_m": 5.0}, "must be below d_max_m"),
    ],
)
def test_criteria_out_of_range_are_errors(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Criteria(**kwargs)


def test_unknown_camera_is_a_key_error_naming_it():
    mesh = mesh_of(triangle([0, 0, -2.0], [0, 0, 1]))
    images = [Image("downward", ORIGIN[0]), Image("sideways", ORIGIN[0])]
    with pytest.raises(KeyError, match="image 1 .* 'sideways'.*known cameras: forward, downward"):
        evaluate(mesh, images, TRI_TON)


def test_camera_of_180_degrees_or_more_is_an_error():
    with pytest.raises(ValueError, match="fov_h_deg=180"):
        Camera("fisheye", 180.0, 50.0, -90.0)

    class DuckCamera:  # bypasses Camera's own validation
        name, fov_h_deg, fov_v_deg, depression_deg = "fisheye", 190.0, 50.0, -90.0

    mesh = mesh_of(triangle([0, 0, -2.0], [0, 0, 1]))
    with pytest.raises(ValueError, match="fov_h_deg=190.0 must be in"):
        visibility(mesh, ORIGIN, DuckCamera())


def test_visibility_of_a_face_subset_is_the_full_matrix_restricted_to_it():
    from replan.terrain import load
    from replan.vehicle import TRI_TON

    mesh = load("tank").mesh
    rng = np.random.default_rng(0)
    poses = np.column_stack(
        [rng.uniform(1, 11, 40), rng.uniform(-3, 3, 40), np.full(40, -3.0), rng.uniform(-3, 3, 40)]
    )
    subset = rng.choice(mesh.n_faces, 3000, replace=False)
    for camera in TRI_TON.cameras:
        full = visibility(mesh, poses, camera)
        part = visibility(mesh, poses, camera, faces=subset)
        mask = np.zeros(mesh.n_faces, bool)
        mask[subset] = True
        expected = full.multiply(sp.csr_matrix(mask[None, :])).astype(bool)
        assert (part != expected).nnz == 0
        assert part.nnz > 0
    with pytest.raises(ValueError, match="face index 99999999 is out of range"):
        visibility(mesh, poses, TRI_TON.cameras[0], faces=[99999999])
