"""Why faces have no usable view point (planners.giveup): each category on a small scene made
for it, the counts summing to the unobservable faces, and the pipeline's statistics."""

from __future__ import annotations

import dataclasses
from functools import cache

import numpy as np
import pytest

import planners
from planners.giveup import (
    CATEGORIES,
    GiveUp,
    Sampling,
    _meets_b_to_d,
    _sampled_poses,
    artefact_faces,
    classify_unobservable,
    giveup_counts,
)
from replan.coverage import Criteria, VisibilityJudge, evaluate
from replan.imaging import TURBID_HARBOUR
from replan.mesh import Mesh
from replan.planning import PlanningProblem
from replan.terrain import heightmap_mesh
from replan.vehicle import TRI_TON

START = np.array([1.0, 0.0, 2.0, 0.0])


def _plate(corners, facing) -> tuple[np.ndarray, np.ndarray]:
    """A flat quadrilateral (4, 3) as two faces whose normals point along ``facing``."""
    v = np.asarray(corners, np.float64)
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    if np.cross(v[1] - v[0], v[2] - v[0]) @ np.asarray(facing, np.float64) < 0:
        faces = faces[:, ::-1]
    return v, faces


def _scene(*plates, floor_x_m: float = 12.0, cell_m: float = 0.25) -> Mesh:
    """A flat floor z = 0 over x 0-``floor_x_m``, y -3-3, with ``plates`` added (each
    :func:`_plate`); the plates' faces come last, in order."""
    nx = round(floor_x_m / cell_m) + 1
    floor = heightmap_mesh(np.zeros((round(6.0 / cell_m) + 1, nx)), cell_m, origin=(0.0, -3.0))
    vertices, faces = [floor.vertices], [floor.faces]
    n = floor.n_vertices
    for v, f in plates:
        vertices.append(v)
        faces.append(f + n)
        n += v.shape[0]
    return Mesh(np.vstack(vertices), np.vstack(faces))


def _problem(mesh: Mesh, criteria: Criteria | None = None) -> PlanningProblem:
    report = evaluate(mesh, [], TRI_TON)
    return PlanningProblem(mesh, report, TRI_TON, START, criteria or Criteria())


def _last(mesh: Mesh, k: int = 2) -> np.ndarray:
    """The last ``k`` faces (the last plate's)."""
    return np.arange(mesh.n_faces - k, mesh.n_faces)


def _floor_face(mesh: Mesh, x: float, y: float) -> int:
    c = mesh.centres
    on_floor = np.abs(c[:, 2]) < 1e-12
    return int(np.flatnonzero(on_floor)[np.argmin(np.hypot(*(c[on_floor, :2] - [x, y]).T))])


#: A plate under the floor, facing down (the lower sheet of a double sheet).
UNDER = _plate([[5, 0, -0.1], [5.25, 0, -0.1], [5.25, 0.25, -0.1], [5, 0.25, -0.1]], [0, 0, -1])
#: A step's riser facing -x, 0.2 m high: its forward views are 0.5-0.7 m above the floor.
RISER = _plate([[6, -0.5, 0], [6, 0.5, 0], [6, 0.5, 0.2], [6, -0.5, 0.2]], [-1, 0, 0])
#: A plate facing -x, 1-2 m up (a cliff's face), in the altitude window's reach.
CLIFF = _plate([[8, -0.5, 1], [8, 0.5, 1], [8, 0.5, 2], [8, -0.5, 2]], [-1, 0, 0])
#: A wall 0.7 m in front of CLIFF, far enough for the hull, between it and its views.
WALL = _plate([[7.3, -1, 0], [7.3, 1, 0], [7.3, 1, 3], [7.3, -1, 3]], [-1, 0, 0])


def test_a_face_under_the_floor_facing_down_is_an_artefact():
    mesh = _scene(UNDER)
    under = _last(mesh)
    assert (mesh.normals[under, 2] < 0).all()
    floor = _floor_face(mesh, 2.0, 1.0)
    assert artefact_faces(mesh, np.r_[under, floor]).tolist() == [True, True, False]
    giveup = classify_unobservable(_problem(mesh), under)
    assert giveup.category.tolist() == ["artefact", "artefact"]
    # the floor face right above the plate is not an artefact: nothing is above it
    above = _floor_face(mesh, 5.1, 0.1)
    assert not artefact_faces(mesh, [above])[0]


def test_a_face_under_another_surface_close_above_is_an_artefact():
    # a face facing up 0.2 m under the floor: the lower sheet of the same seabed meshed twice
    lower = _plate([[5, 0, -0.2], [5.25, 0, -0.2], [5.25, 0.25, -0.2], [5, 0.25, -0.2]], [0, 0, 1])
    deep = _plate([[3, 0, -1.0], [3.25, 0, -1.0], [3.25, 0.25, -1.0], [3, 0.25, -1.0]], [0, 0, 1])
    mesh = _scene(lower, deep)
    faces = np.arange(mesh.n_faces - 4, mesh.n_faces)
    assert (mesh.normals[faces, 2] > 0).all()
    # the one 1 m under the floor is farther below it than a misregistration makes
    assert artefact_faces(mesh, faces).tolist() == [True, True, False, False]


def test_a_sharp_zig_zag_is_an_artefact_and_a_step_is_not():
    # two steep faces facing up, folded onto each other over a ridge 0.3 m high and 0.1 m wide
    # (their normals 161 degrees apart), beside a step's riser (90 degrees from the floor)
    v = np.array([[4, 0.5, 0], [4.1, 0.5, 0], [4.05, 0, 0.3], [4.05, 1, 0.3]], np.float64)
    ridge = (v, np.array([[0, 2, 3], [1, 3, 2]]))
    mesh = _scene(ridge, RISER)
    faces = np.arange(mesh.n_faces - 4, mesh.n_faces)
    a, b = mesh.normals[faces[:2]]
    assert a[2] > 0 and b[2] > 0 and np.degrees(np.arccos(a @ b)) > 160.0
    assert artefact_faces(mesh, faces).tolist() == [True, True, False, False]


def test_a_face_seen_only_from_below_the_altitude_window_is_outside_it():
    mesh = _scene(RISER)
    riser = _last(mesh)
    problem = _problem(mesh)
    for sampling in (Sampling(), Sampling((1.5, 2.0, 2.5), (-30.0, 0.0, 30.0), (0.0, np.pi))):
        poses, owner, camera = _sampled_poses(problem, riser, sampling)
        seen = _meets_b_to_d(mesh, problem.criteria, TRI_TON.cameras, poses, camera, riser[owner])
        altitude_m = mesh.below(poses[seen, :3])[1]
        assert seen.any() and altitude_m.max() < TRI_TON.altitude_min_m
        giveup = classify_unobservable(problem, riser, sampling)
        assert giveup.category.tolist() == ["outside_altitude_window"] * 2


def test_a_face_behind_a_wall_is_occluded_and_in_the_open_is_not():
    open_site, walled = _scene(CLIFF), _scene(WALL, CLIFF)
    behind = classify_unobservable(_problem(walled), _last(walled))
    assert behind.category.tolist() == ["occluded"] * 2
    # in the open every test passes at its forward view: the stage's own rules left it out
    in_the_open = classify_unobservable(_problem(open_site), _last(open_site))
    assert in_the_open.category.tolist() == ["other"] * 2


def test_a_face_too_close_for_the_hull_is_occluded():
    # a clearance the hull cannot keep 1.6 m above the floor at its forward views
    mesh = _scene(CLIFF)
    problem = dataclasses.replace(_problem(mesh), clearance_m=1.7)
    assert classify_unobservable(problem, _last(mesh)).category.tolist() == ["occluded"] * 2


def test_a_face_in_turbid_water_is_unlit():
    mesh = _scene()
    face = [_floor_face(mesh, 3.0, 1.0)]
    dark = Criteria(imaging=TURBID_HARBOUR)  # lit out to 0.78 m; the views are 2 m away
    assert classify_unobservable(_problem(mesh, dark), face).category.tolist() == ["unlit"]
    assert classify_unobservable(_problem(mesh), face).category.tolist() == ["other"]


@cache
def _mixed() -> tuple[PlanningProblem, np.ndarray]:
    """A coarse floor with every kind of plate: the problem, and the plates' faces."""
    mesh = _scene(UNDER, RISER, WALL, CLIFF, cell_m=1.0)
    return _problem(mesh), np.arange(mesh.n_faces - 8, mesh.n_faces)


def test_counts_and_areas_add_up():
    problem, plates = _mixed()
    faces = np.r_[plates, 3, 0]  # unsorted, and two floor faces
    giveup = classify_unobservable(problem, faces)
    assert giveup.faces.tolist() == sorted(faces.tolist())
    assert sum(giveup.counts.values()) == giveup.n == faces.size
    assert list(giveup.counts) == list(CATEGORIES)
    assert giveup.counts == {
        "artefact": 2,
        "outside_altitude_window": 2,
        "occluded": 2,
        "unlit": 0,
        "other": 4,  # the wall's front and the floor, seen from the open floor
    }
    assert sum(giveup.areas_m2.values()) == pytest.approx(problem.mesh.areas[faces].sum())
    assert sum(giveup.area_shares.values()) == pytest.approx(1.0)
    assert giveup.of("artefact").tolist() == plates[:2].tolist()
    assert giveup.of("occluded").tolist() == plates[6:].tolist()
    with pytest.raises(KeyError, match="no give-up category 'dark'"):
        giveup.of("dark")


def test_the_fast_geometry_equals_the_evaluator():
    # [b]-[d] elementwise, against the evaluator's own test with no occluder counting (an
    # occlusion tolerance as long as any view): on the sampled views and on views moved off them
    problem, plates = _mixed()
    faces = np.r_[plates, np.arange(0, problem.mesh.n_faces - 8, 7)]
    sampling = Sampling((1.5, 2.0, 2.5), (-30.0, 0.0, 30.0), (0.0, 1.0))
    poses, owner, camera = _sampled_poses(problem, faces, sampling)
    moved = poses + np.random.default_rng(0).normal(0.0, [0.6, 0.6, 0.6, 0.4], poses.shape)
    free = Criteria(occlusion_tolerance_m=float(np.nextafter(4.0, 0.0)))
    for p in (poses, moved):
        fast = _meets_b_to_d(problem.mesh, free, TRI_TON.cameras, p, camera, faces[owner])
        slow = np.zeros_like(fast)
        for k, cam in enumerate(TRI_TON.cameras):
            at = np.flatnonzero(camera == k)
            judge = VisibilityJudge.of(problem.mesh, cam, free, faces)
            slow[at] = judge.sees(p[at], faces[owner[at]])
        assert 0 < fast.sum() < fast.size
        assert np.array_equal(fast, slow)


def test_the_pipeline_records_the_counts_and_the_note_lists_them():
    problem, _ = _mixed()
    plan = planners.make("paper").plan(problem)
    entry = plan.stats["viewpoints"]
    counts = giveup_counts(plan.stats)
    assert entry["unobservable_faces"] > 0
    assert sum(counts.values()) == entry["unobservable_faces"]
    assert counts["skipped"] == 0
    assert all(entry[f"giveup_{c}"] == counts[c] for c in CATEGORIES)
    note = next(n for n in plan.notes if "no usable view point" in n)
    listed = ", ".join(f"{counts[c]} {c}" for c in CATEGORIES if counts[c])
    assert note == f"{entry['unobservable_faces']} faces have no usable view point: {listed}"


def test_once_the_budget_is_spent_the_faces_are_counted_unclassified():
    problem, _ = _mixed()
    plan = planners.make("paper").plan(dataclasses.replace(problem, time_limit_s=1e-3))
    n = plan.stats["viewpoints"]["unobservable_faces"]
    assert n > 0
    assert giveup_counts(plan.stats) == dict.fromkeys(CATEGORIES, 0) | {"skipped": n}
    assert f"{n} faces have no usable view point (not classified: the budget is spent)" in (
        plan.notes
    )


def test_giveup_counts_of_stats_without_a_classification_are_zero():
    assert giveup_counts({}) == dict.fromkeys((*CATEGORIES, "skipped"), 0)
    tiles = {"viewpoints": {"giveup_occluded": 7, "giveup_skipped": 3, "time_s": 1.0}}
    assert giveup_counts(tiles) == dict.fromkeys(CATEGORIES, 0) | {"occluded": 7, "skipped": 3}


def test_sampling_follows_the_candidate_stage():
    assert Sampling.of(planners.make("paper").candidates) == Sampling((2.0,), (0.0,), None)
    pooled = Sampling.of(planners.make("cost-benefit").candidates)
    assert pooled.distances_m == (1.5, 2.0, 2.5)
    assert pooled.heading_offsets_deg == (-30.0, 0.0, 30.0)
    assert len(pooled.downward_headings) == 4
    with pytest.raises(ValueError, match="distances_m"):
        Sampling(distances_m=(0.0,))


def test_bad_faces_and_categories_are_refused():
    problem, _ = _mixed()
    with pytest.raises(ValueError, match="face index 9999 is out of range"):
        classify_unobservable(problem, [9999])
    with pytest.raises(ValueError, match="below d_max_m=4.0"):
        classify_unobservable(problem, [0], Sampling((4.0,)))
    with pytest.raises(ValueError, match="unknown categories"):
        GiveUp(np.array([1]), np.array(["dark"]), np.array([0.1]))
    assert classify_unobservable(problem, []).counts == dict.fromkeys(CATEGORIES, 0)
