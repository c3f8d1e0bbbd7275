"""The speed-ups of the planners' stages at field scale (issue 12, part 2) answer exactly what
the code before them did: each new helper against the code it replaced (kept in
``experiments/bench_stages.py``), bit for bit, on the tank's believed mesh and on small scenes
built to hit their edge cases."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
import trimesh

import planners
import planners.grouping as grouping
from experiments import bench_plans, bench_stages
from planners.pipeline import Grouping
from planners.viewpoints import centred_view_poses
from replan import coverage
from replan.clearance import ClearanceField
from replan.geometry import camera_axes
from replan.imaging import DEEP_SEA
from replan.mesh import Mesh
from replan.vehicle import TRI_TON, TRI_TON_HULL


@cache
def _tank():
    """The invariant suite's tank problem (the reconstructed mesh)."""
    return bench_plans.problem("tank")


@cache
def _candidates(camera_name: str):
    """(problem, planned faces, the paper's view poses for them with that camera)."""
    problem = _tank()
    faces = np.concatenate(Grouping().groups(problem))
    camera = TRI_TON.camera(camera_name)
    mesh = problem.mesh
    poses = centred_view_poses(mesh.centres[faces], mesh.normals[faces], camera, 2.0, 0.3)
    return problem, faces, poses


def _same_csr(a, b) -> bool:
    return (
        a.shape == b.shape
        and np.array_equal(a.indptr, b.indptr)
        and np.array_equal(a.indices, b.indices)
    )


@pytest.mark.parametrize("camera_name", ["downward", "forward"])
def test_a_judge_and_its_own_face_test_equal_visibility_before(camera_name):
    problem, faces, poses = _candidates(camera_name)
    camera = TRI_TON.camera(camera_name)
    judge = coverage.VisibilityJudge.of(problem.mesh, camera, problem.criteria, faces)
    before = bench_stages._visibility_before(problem.mesh, poses, camera, problem.criteria, faces)
    now = judge(poses)
    assert _same_csr(now, before)
    assert _same_csr(coverage.visibility(problem.mesh, poses, camera, problem.criteria, faces), now)
    seen = judge.sees(poses, faces)
    np.testing.assert_array_equal(seen, np.asarray(before[np.arange(faces.size), faces]).ravel())
    assert 0 < seen.sum() < seen.size
    # a face outside the judge's subset is never seen; bad arguments are named
    outside = np.setdiff1d(np.arange(problem.mesh.n_faces), faces)[: poses.shape[0]]
    assert not judge.sees(poses[: outside.size], outside).any()
    with pytest.raises(ValueError, match="need as many faces"):
        judge.sees(poses, faces[:-1])
    with pytest.raises(ValueError, match="out of range"):
        judge.sees(poses[:1], [problem.mesh.n_faces])


def test_the_two_pass_exact_tests_equal_the_pose_by_pose_loop():
    problem, faces, poses = _candidates("forward")
    mesh, rng = problem.mesh, np.random.default_rng(0)
    # poses around the candidates, their yaws and heights jittered, with imaging on
    jitter = poses + rng.normal(0.0, [0.3, 0.3, 0.3, 0.5], poses.shape)
    criteria = coverage.Criteria(imaging=DEEP_SEA)
    motion = rng.uniform(0.0, [0.3, 0.1], (poses.shape[0], 2))
    for crit, mot in ((problem.criteria, None), (criteria, motion)):
        for camera in TRI_TON.cameras:
            axes = camera_axes(jitter[:, 3], camera.depression_deg)
            grid = coverage._face_grid(mesh, crit.d_max_m, None)
            pose, cell = coverage._candidate_cells(grid, jitter, axes, crit)
            rows, at = coverage._expand_cells_at(grid, pose, cell)
            f = grid.order[at]
            ifov = camera.ifov_rad
            before = bench_stages._exact_angles_before(mesh, jitter, axes, rows, f, crit, mot, ifov)
            now = coverage._exact_angles(mesh, jitter, axes, rows, f, crit, mot, ifov)
            np.testing.assert_array_equal(now, before)
            assert 0 < now.sum() < now.size


def test_a_rows_product_does_not_depend_on_the_other_rows_of_its_block():
    """What the exact pass relies on: BLAS rounds a row's product with a pose's axes the same
    whatever rows share the block, and a lone row (padded) as it would in a block."""
    rng = np.random.default_rng(1)
    for _ in range(50):
        k = int(rng.integers(2, 500))
        rel, normals = rng.normal(0.0, 2.0, (k, 3)), rng.normal(0.0, 1.0, (k, 3))
        axes = camera_axes(rng.uniform(-np.pi, np.pi, 1), float(rng.choice([-90.0, -13.2])))
        rows = np.zeros(k, np.int64)
        c, n_dot, norm = coverage._camera_frame(rows, rel, normals, axes)
        keep = np.sort(rng.choice(k, int(rng.integers(1, k)), replace=False))
        c_part, n_part, _ = coverage._camera_frame(rows[keep], rel[keep], normals[keep], axes)
        np.testing.assert_array_equal(c_part, c[keep])
        np.testing.assert_array_equal(n_part, n_dot[keep])
        np.testing.assert_array_equal(c, rel @ axes[0].T)
        np.testing.assert_array_equal(norm, np.linalg.norm(axes[0, 0]))
        one = int(keep[0])
        c_one, n_one, _ = coverage._camera_frame(rows[:1], rel[one : one + 1], normals[[one]], axes)
        np.testing.assert_array_equal(c_one[0], c[one])
        np.testing.assert_array_equal(n_one[0], n_dot[one])


def _sliver_scene() -> Mesh:
    """A rough floor with a few slivers (long thin faces, poor normals) and a block on it."""
    floor = trimesh.creation.box(extents=(6.0, 6.0, 0.2))
    floor.apply_translation((0.0, 0.0, -0.1))
    block = trimesh.creation.box(extents=(0.5, 2.0, 1.0))
    block.apply_translation((1.0, 0.0, 0.5))
    sliver = trimesh.Trimesh(
        [[-2.0, -2.0, 0.3], [2.0, -2.0, 0.3000001], [2.0, -1.999999, 0.3]], [[0, 1, 2]]
    )
    return Mesh.from_trimesh(trimesh.util.concatenate([floor, block, sliver]))


@pytest.mark.parametrize("cap_m", [0.3, 1.0, 2.5, np.inf])
@pytest.mark.parametrize("scene", ["tank", "slivers"])
def test_point_distances_equal_the_distances_before(scene, cap_m):
    mesh = _tank().mesh if scene == "tank" else _sliver_scene()
    rng = np.random.default_rng(2)
    lo, hi = mesh.bounds
    points = rng.uniform(lo - 0.5, hi + np.array([0.5, 0.5, 3.0]), (3000, 3))
    points[:500] = mesh.centres[rng.integers(0, mesh.n_faces, 500)]  # on the surface
    field = ClearanceField(mesh, cap_m=cap_m)
    before = bench_stages._distance_before(field, points)
    np.testing.assert_array_equal(field.distance(points), before)
    assert (before < min(cap_m, 1e9)).any() and (before[:500] < 1e-9).all()


def test_hull_clearances_remembered_are_the_ones_measured():
    mesh = _tank().mesh
    rng = np.random.default_rng(5)
    poses = np.column_stack(
        [rng.uniform(2.0, 10.0, 40), rng.uniform(-3.0, 3.0, 40), rng.uniform(-4.4, -3.0, 40)]
    )
    poses = np.column_stack([poses, rng.uniform(-np.pi, np.pi, 40)])
    field, known = ClearanceField(mesh), {}
    first = field.hull_clearance(TRI_TON_HULL, poses, cap_m=1.0, known=known)
    assert len(known) == 40
    np.testing.assert_array_equal(first, field.hull_clearance(TRI_TON_HULL, poses, cap_m=1.0))
    again = field.hull_clearance(TRI_TON_HULL, poses[::-1], cap_m=1.0, known=known)
    np.testing.assert_array_equal(again, first[::-1])
    assert len(known) == 40
    other_cap = field.hull_clearance(TRI_TON_HULL, poses, cap_m=0.5, known=known)
    np.testing.assert_array_equal(other_cap, np.minimum(first, 0.5))
    assert len(known) == 80


def _lattice(spacing_m: float) -> np.ndarray:
    """Points on a regular lattice: many pairs exactly (to rounding) at the link distance."""
    g = np.arange(0.0, 3.0, spacing_m)
    x, y = np.meshgrid(g, g, indexing="ij")
    keep = np.random.default_rng(6).random(x.size) < 0.35
    return np.column_stack([x.ravel(), y.ravel(), 0.01 * np.sin(3 * x.ravel())])[keep]


def _components(points: np.ndarray, r: float, linked) -> np.ndarray:
    cell, links = linked(points, r)
    n = int(cell.max()) + 1
    labels = grouping._components(n, np.vstack([links, np.zeros((0, 2), np.int64)]))
    return np.unique(labels[cell], return_inverse=True)[1].ravel()


@pytest.mark.parametrize("r", [0.05, 0.1, 0.3, 1.0])
def test_linked_cubes_give_the_components_before(r):
    rng = np.random.default_rng(7)
    clouds = [_tank().mesh.centres[_tank().uncovered], _lattice(0.1), rng.uniform(0, 2, (800, 3))]
    for points in clouds:
        before = _components(points, r, bench_stages._linked_cells_before)
        now = _components(points, r, grouping._linked_cells)
        # the same partition (labels may be numbered otherwise)
        pairs = np.unique(np.column_stack([before, now]), axis=0)
        assert pairs.shape[0] == before.max() + 1 == now.max() + 1


def test_the_paper_plan_equals_the_plan_before():
    problem = _tank()
    now = bench_stages._run_with(False, planners.make("paper", min_cover=6), problem)
    before = bench_stages._run_with(True, planners.make("paper", min_cover=6), problem)
    assert bench_plans.digest(now) == bench_plans.digest(before)
    assert now.n_waypoints > 10
