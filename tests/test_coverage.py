"""Tests of the coverage evaluator: each criterion on scenes built to a known answer, equality
with the paper's brute-force test, report invariants, eq. (6), and bad input."""

from __future__ import annotations

import itertools
from dataclasses import replace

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
from replan.imaging import CLEAR_TANK, COASTAL, DEEP_SEA, TURBID_HARBOUR, Imaging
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
    from replan import mesh as mesh_module

    mesh, poses, criteria = random_scene(7)
    rng = np.random.default_rng(0)
    starts = np.repeat(poses[:, :3], 200, axis=0)
    ends = mesh.centres[rng.integers(0, mesh.n_faces, starts.shape[0])]
    directions = ends - starts
    one_call = mesh.segments_blocked(starts, ends, 1e-3)
    face, dist = mesh.first_hit(starts, directions, 5.0)
    assert one_call.any() and not one_call.all() and (face >= 0).any() and (face < 0).any()
    monkeypatch.setattr(mesh_module, "RAYS_PER_THREAD", 100)
    monkeypatch.setattr(mesh_module, "RAY_CHUNK", 150)
    monkeypatch.setattr(mesh_module, "RAY_THREADS", 4)
    assert np.array_equal(mesh.segments_blocked(starts, ends, 1e-3), one_call)
    split_face, split_dist = mesh.first_hit(starts, directions, 5.0)
    np.testing.assert_array_equal(split_face, face)
    np.testing.assert_array_equal(split_dist, dist)
    bad = directions.copy()
    bad[333] = 0.0
    with pytest.raises(ValueError, match="ray 333 has a zero direction"):
        mesh.first_hit(starts, bad)
    bad[333] = np.nan
    with pytest.raises(ValueError, match="ray 333 is not"):
        mesh.first_hit(starts, bad)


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


# -- criterion [a] from physics (replan.imaging) --------------------------------------------------


def random_imaging(seed: int) -> tuple[Imaging, np.ndarray]:
    """Strobe, water and exposure drawn so that each part of [a] decides some pairs of
    :func:`random_scene`, and (8, 2) speeds and yaw rates for its poses."""
    rng = np.random.default_rng(seed)
    imaging = Imaging(
        guide_number_m=float(rng.uniform(8.0, 24.0)),
        f_number=float(rng.uniform(1.4, 2.8)),
        attenuation_per_m=float(rng.uniform(0.0, 0.3)),
        exposure_s=float(10 ** rng.uniform(-3.0, -1.8)),
        blur_max_px=float(rng.uniform(0.5, 4.0)),
        beam_h_deg=float(rng.uniform(40.0, 120.0)),
        beam_v_deg=float(rng.uniform(40.0, 120.0)),
    )
    motion = np.column_stack([rng.uniform(0.0, 0.4, 8), rng.uniform(0.0, 0.3, 8)])
    return imaging, motion


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), camera=st.sampled_from(TRI_TON.cameras))
def test_visibility_with_imaging_equals_the_literal_reference(seed, camera):
    mesh, poses, criteria = random_scene(seed)
    imaging, motion = random_imaging(seed)
    criteria = replace(criteria, imaging=imaging)
    motion = motion[: poses.shape[0]]
    fast = visibility(mesh, poses, camera, criteria, motion=motion).toarray()
    ref = reference_visibility(mesh, poses, camera, criteria, motion=motion)
    decided = ~ref.ambiguous
    assert np.array_equal(fast[decided], ref.visible[decided])


def test_random_imaging_scenes_exercise_each_part_of_a():
    # the equality above means little unless darkness, the beam and blur each remove pairs
    # that [b]-[e] keep, and leave others
    removed = dict(dark=0, beam=0, blur=0)
    kept = 0
    for seed in range(12):
        mesh, poses, criteria = random_scene(seed)
        imaging, motion = random_imaging(seed)
        motion = motion[: poses.shape[0]]
        for camera in TRI_TON.cameras:
            base = visibility(mesh, poses, camera, criteria).toarray()
            phys = visibility(
                mesh, poses, camera, replace(criteria, imaging=imaging), motion=motion
            ).toarray()
            assert not (phys & ~base).any()
            kept += int(phys.sum())
            # each part alone, the others made harmless
            parts = dict(
                dark=replace(imaging, beam_h_deg=179.0, beam_v_deg=179.0, blur_max_px=1e9),
                beam=replace(imaging, guide_number_m=1e6, blur_max_px=1e9),
                blur=replace(imaging, guide_number_m=1e6, beam_h_deg=179.0, beam_v_deg=179.0),
            )
            for name, part in parts.items():
                alone = visibility(
                    mesh, poses, camera, replace(criteria, imaging=part), motion=motion
                ).toarray()
                removed[name] += int((base & ~alone).sum())
    assert kept >= 300
    assert min(removed.values()) >= 100, removed


def test_nearer_faces_are_lit_where_far_ones_are_not():
    # faces square to the eye vector: lit out to W(c GN / N) / c = 3.583 m in clear tank water
    reach_m = CLEAR_TANK.max_lit_range_m()
    assert reach_m == pytest.approx(3.583, abs=1e-3)
    directions = np.array([[0.0, 0.0, -1.0], [0.1, 0, -1], [-0.1, 0, -1], [0, 0.1, -1]])
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    ranges_m = [2.0, reach_m - 0.01, reach_m + 0.01, 3.9]
    mesh = mesh_of(*(triangle(r * u, -u) for r, u in zip(ranges_m, directions, strict=True)))
    assert seen(mesh)[0].tolist() == [True, True, True, True]
    lit = seen(mesh, criteria=Criteria(imaging=CLEAR_TANK))[0]
    assert lit.tolist() == [True, True, False, False]


def test_an_oblique_face_is_darker_than_a_square_one_at_the_same_range():
    # at 3.3 m in clear tank water, r exp(c r) = 3.893 against GN / N = 4.286: lit only where
    # sqrt(cos i) >= 0.9083, cos i >= 0.825; a 40 deg tilt (cos 0.766) passes [d] but is dark
    tilt = np.deg2rad(40.0)
    square_on = mesh_of(triangle([0, 0, -3.3], [0, 0, 1]))
    oblique = mesh_of(triangle([0, 0, -3.3], [np.sin(tilt), 0, np.cos(tilt)]))
    criteria = Criteria(imaging=CLEAR_TANK)
    assert seen(square_on, criteria=criteria)[0, 0]
    assert seen(oblique)[0, 0]
    assert not seen(oblique, criteria=criteria)[0, 0]


@pytest.mark.parametrize(("y_m", "expected"), [(1.6, True), (1.7, False)])
def test_a_face_outside_the_strobe_beam_is_dark(y_m, expected):
    # beam 80 deg across: |c_y / c_x| < tan 40 deg = 0.839, here y / 2; [c] widened to 1.2
    wide = Criteria(h_max=1.2, v_max=1.2, s_min=0.0)
    mesh = mesh_of(triangle([0, y_m, -2.0], [0, 0, 1]))
    bright = replace(CLEAR_TANK, guide_number_m=100.0)
    assert seen(mesh, criteria=wide)[0, 0]
    assert seen(mesh, criteria=replace(wide, imaging=bright))[0, 0] == expected


@pytest.mark.parametrize(("speed_mps", "expected"), [(0.145, True), (0.180, False)])
def test_motion_blur_beyond_blur_max_px_is_not_covered(speed_mps, expected):
    # at 2 m with 1/100 s: blur = 0.01 (v / 2) / (64.4 deg / 1392) = 0.90 px at 0.145 m/s and
    # 1.11 px at 0.180 m/s, against blur_max_px = 1
    imaging = replace(CLEAR_TANK, exposure_s=0.01)
    criteria = Criteria(imaging=imaging)
    mesh = mesh_of(triangle([0, 0, -2.0], [0, 0, 1]))
    motion = np.array([[speed_mps, 0.0]])
    fast = visibility(mesh, ORIGIN, FORWARD_AS_DOWN, criteria, motion=motion).toarray()
    ref = reference_visibility(mesh, ORIGIN, FORWARD_AS_DOWN, criteria, motion=motion)
    assert not ref.ambiguous.any()
    assert fast[0, 0] == ref.visible[0, 0] == expected
    # at rest the same image is sharp
    assert visibility(mesh, ORIGIN, FORWARD_AS_DOWN, criteria)[0, 0]


#: The forward camera's optics (64.4 deg over 1392 pixels) looking straight down.
FORWARD_AS_DOWN = Camera("forward-down", FORWARD.fov_h_deg, FORWARD.fov_v_deg, -90.0)


def test_turbid_water_covers_no_more_than_clear_water():
    mesh, images = survey_images(7, n=40)
    by_water = [Criteria()] + [
        Criteria(imaging=w) for w in (CLEAR_TANK, DEEP_SEA, COASTAL, TURBID_HARBOUR)
    ]
    reports = [evaluate(mesh, images, TRI_TON, c) for c in by_water]
    for clearer, murkier in itertools.pairwise(reports):
        assert (murkier.visibility > clearer.visibility).nnz == 0
        assert np.all(murkier.covered <= clearer.covered)
        assert murkier.ratio <= clearer.ratio
    ratios = [r.ratio for r in reports]
    assert ratios[0] > ratios[2] > ratios[3] > ratios[4]


def test_a_moving_image_covers_no_more_than_the_same_image_at_rest():
    mesh, images = survey_images(8, n=30)
    criteria = Criteria(imaging=replace(CLEAR_TANK, exposure_s=0.02))
    moving = [
        Image(im.camera, im.pose, im.time_s, im.ok, None, speed, yaw)
        for im, speed, yaw in zip(
            images,
            np.linspace(0.0, 0.3, len(images)),
            np.linspace(0.2, 0.0, len(images)),
            strict=True,
        )
    ]
    at_rest = evaluate(mesh, images, TRI_TON, criteria)
    blurred = evaluate(mesh, moving, TRI_TON, criteria)
    assert (blurred.visibility > at_rest.visibility).nnz == 0
    assert blurred.visibility.nnz < at_rest.visibility.nnz
    assert blurred.ratio < at_rest.ratio
    # evaluate takes each image's motion: its rows equal visibility() with that motion
    for i in (0, 10, 29):
        im = moving[i]
        row = visibility(
            mesh,
            im.pose,
            TRI_TON.camera(im.camera),
            criteria,
            motion=[[im.speed_mps, im.yaw_rate_rps]],
        )
        assert (blurred.visibility[i] != row).nnz == 0 or not im.ok


def test_imaging_none_is_todays_behaviour():
    mesh, images = survey_images(9)
    assert Criteria(imaging=None) == Criteria()
    today = evaluate(mesh, images, TRI_TON)
    moving = [Image(im.camera, im.pose, im.time_s, im.ok, None, 0.5, 0.5) for im in images]
    for criteria in (Criteria(), Criteria(imaging=None)):
        report = evaluate(mesh, moving, TRI_TON, criteria)
        assert (report.visibility != today.visibility).nnz == 0
        assert report.ratio == today.ratio
        assert np.array_equal(report.first_image, today.first_image)
    # without imaging, motion is ignored by visibility as well
    pose = images[0].pose
    camera = TRI_TON.camera(images[0].camera)
    still = visibility(mesh, pose, camera)
    assert (visibility(mesh, pose, camera, motion=[[9.0, 9.0]]) != still).nnz == 0


def test_imaging_removes_pairs_but_never_adds_them_on_the_tank():
    from replan.terrain import load

    mesh = load("tank").mesh
    rng = np.random.default_rng(1)
    # 0.5-3.5 m above the floor (-4.95 to -3.95 m): near for both cameras, far for the strobe
    poses = np.column_stack(
        [
            rng.uniform(1, 11, 30),
            rng.uniform(-3, 3, 30),
            rng.uniform(-3.5, -1.5, 30),
            rng.uniform(-3, 3, 30),
        ]
    )
    for camera in TRI_TON.cameras:
        base = visibility(mesh, poses, camera)
        clear = visibility(mesh, poses, camera, Criteria(imaging=CLEAR_TANK))
        deep = visibility(mesh, poses, camera, Criteria(imaging=DEEP_SEA))
        assert (clear > base).nnz == 0 and (deep > clear).nnz == 0
        assert 0 < deep.nnz < clear.nnz < base.nnz


def test_quality_with_imaging_is_eq6_on_the_pairs_that_stay():
    # physics enters q only through kappa: the same q where the pair stays, none where not
    mesh, images = survey_images(10)
    criteria = Criteria(imaging=DEEP_SEA)
    q_today = quality(mesh, images, TRI_TON)
    q_phys = quality(mesh, images, TRI_TON, criteria)
    vis = evaluate(mesh, images, TRI_TON, criteria).visibility
    assert ((q_phys != 0) != vis).nnz == 0
    assert 0 < q_phys.nnz < q_today.nnz
    kept = q_phys.tocoo()
    # (to the last bits: the two paths vectorise the same products differently, and which
    # SIMD kernels numpy picks depends on the CPU)
    np.testing.assert_allclose(kept.data, np.asarray(q_today[kept.row, kept.col]).ravel(), 1e-12)


def test_best_image_skips_a_nearer_image_blurred_by_a_turn():
    # the near image (r = 1 m, higher q) is taken in a 0.5 rad/s turn: 1/500 s x 0.5 rad/s
    # / 0.81 mrad = 1.24 px > 1 px; the far one (r = 2 m) at rest is best
    mesh = mesh_of(triangle([0, 0, -2.0], [0, 0, 1]))
    near = Image("downward", np.array([0, 0, -1.0, 0]), time_s=10.0, yaw_rate_rps=0.5)
    far = Image("downward", np.array([0, 0, 0.0, 0]), time_s=20.0)
    assert best_images(mesh, [near, far], TRI_TON).image[0] == 0
    assert best_images(mesh, [near, far], TRI_TON, Criteria(imaging=CLEAR_TANK)).image[0] == 1


@pytest.mark.parametrize(
    ("motion", "message"),
    [
        (np.zeros((2, 2)), r"motion has shape \(2, 2\), not \(1, 2\)"),
        (np.zeros(2), r"motion has shape \(2,\), not \(1, 2\)"),
        ([[-0.1, 0.0]], "motion of pose 0: speed_mps=-0.1 must be finite and >= 0"),
        ([[0.1, np.nan]], "motion of pose 0: yaw_rate_rps=nan must be finite"),
    ],
)
def test_bad_motion_is_an_error(motion, message):
    mesh = mesh_of(triangle([0, 0, -2.0], [0, 0, 1]))
    with pytest.raises(ValueError, match=message):
        visibility(mesh, ORIGIN, DOWN, Criteria(imaging=CLEAR_TANK), motion=motion)


def test_criteria_imaging_must_be_an_imaging():
    with pytest.raises(ValueError, match="criteria: imaging='clear_tank' must be an Imaging"):
        Criteria(imaging="clear_tank")
