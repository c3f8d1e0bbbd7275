"""The hull's clearance to a mesh: against known geometry, against brute force over the box's
surface, through the hovering motion (sweeps and pivot turns), the commanded pose sequence of a
plan, clear errors; and the planners' hull checks built on them."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from planners.transit import legs_clearance
from planners.viewpoints import hull_keeps_clearance
from replan.clearance import ClearanceField, leg_sequence
from replan.mesh import Mesh
from replan.terrain import heightmap_mesh
from replan.vehicle import TRI_TON, TRI_TON_HULL, Hull

#: How far below the truth a hull answer may be (the documented default precision).
PRECISION_M = 0.02
HALF_HEIGHT_M = TRI_TON_HULL.height_m / 2  # 0.375: the box is centred on the reference point
#: Where the wall's face is in the wall scene, and the hull's largest horizontal half extent.
WALL_FACE_X_M = 4.9
CORNER_M = float(np.hypot(TRI_TON_HULL.length_m / 2, TRI_TON_HULL.width_m / 2))


@pytest.fixture(scope="module")
def flat() -> Mesh:
    """A flat floor at z = 0, 6 m x 6 m."""
    return heightmap_mesh(np.zeros((61, 61)), 0.1, (0.0, 0.0))


@pytest.fixture(scope="module")
def wall_scene() -> Mesh:
    """A floor with its top at z = 0 and a 2 m wall, 0.2 m thick, whose face is at x = 4.9."""
    floor = trimesh.creation.box(extents=(10.0, 6.0, 0.2))
    floor.apply_translation((5.0, 0.0, -0.1))
    wall = trimesh.creation.box(extents=(0.2, 6.0, 2.0))
    wall.apply_translation((5.0, 0.0, 1.0))
    return Mesh.from_trimesh(trimesh.util.concatenate([floor, wall]))


def _box_surface(hull: Hull, spacing_m: float) -> np.ndarray:
    """(m, 3) body-frame points covering the hull's surface on a grid at most ``spacing_m``
    apart, edges included."""
    half = hull.half_extents_m
    points = []
    for normal in range(3):
        u, v = [a for a in range(3) if a != normal]
        gu = np.linspace(-half[u], half[u], int(np.ceil(2 * half[u] / spacing_m)) + 1)
        gv = np.linspace(-half[v], half[v], int(np.ceil(2 * half[v] / spacing_m)) + 1)
        mu, mv = (g.ravel() for g in np.meshgrid(gu, gv, indexing="ij"))
        for side in (-1.0, 1.0):
            p = np.zeros((mu.size, 3))
            p[:, normal] = side * half[normal]
            p[:, u], p[:, v] = mu, mv
            points.append(p)
    return np.vstack(points) + np.asarray(hull.centre_offset_m)


def _brute_force(field: ClearanceField, hull: Hull, pose: np.ndarray, spacing_m: float) -> float:
    """The smallest point distance over the hull's surface sampled ``spacing_m`` apart at
    ``pose``. Fine samples are measured only where their nearest 5 cm sample could hold the
    minimum (a fine sample r from a coarse one is at least its distance less r)."""
    coarse, fine = _box_surface(hull, 0.05), _box_surface(hull, spacing_m)
    r, near = cKDTree(coarse).query(fine)
    d_coarse = field.distance(_placed(coarse, pose))
    best = d_coarse.min()
    keep = d_coarse[near] - r.max() <= best
    return float(min(best, field.distance(_placed(fine[keep], pose)).min()))


def _placed(body: np.ndarray, pose: np.ndarray) -> np.ndarray:
    c, s = np.cos(pose[3]), np.sin(pose[3])
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return body @ rot.T + pose[:3]


# -- hull_clearance --------------------------------------------------------------------------------
def test_hull_over_a_flat_floor_is_its_height_less_half_the_hull(flat):
    heights = np.array([0.4, 0.5, 0.775, 1.0, 1.2])
    poses = np.column_stack([np.full(5, 3.0), np.full(5, 3.0), heights, [0.0, 0.3, 1.2, -2.0, 3.0]])
    field = ClearanceField(flat, cap_m=2.0)
    got = field.hull_clearance(TRI_TON_HULL, poses, cap_m=1.0)
    truth = heights - HALF_HEIGHT_M
    assert np.all(got <= truth + 1e-9)
    assert np.all(got >= truth - PRECISION_M)
    # capped: 1.6 m up the hull is 1.225 m clear, reported as the cap
    high = field.hull_clearance(TRI_TON_HULL, np.array([[3.0, 3.0, 1.6, 0.0]]), cap_m=1.0)
    assert high[0] == pytest.approx(1.0)


def _poses_over(terrain, seed: int, n: int, heights_m: tuple[float, float]) -> np.ndarray:
    """(n, 4) random poses over the middle of the rough terrain, each at a random height of
    ``heights_m`` above its surface and a random yaw."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform([1.5, -2.0], [10.5, 2.0], (n, 2))
    z = terrain.surface_z(xy) + rng.uniform(*heights_m, n)
    return np.column_stack([xy, z, rng.uniform(-np.pi, np.pi, n)])


def test_hull_clearance_is_a_tight_lower_bound_of_brute_force_on_rough_terrain(load_terrain):
    t = load_terrain("rough")
    n = 12
    poses = _poses_over(t, 11, n, (0.45, 1.0))
    cap = 1.0
    field = ClearanceField(t.mesh, cap_m=2.0)
    got = field.hull_clearance(TRI_TON_HULL, poses, cap_m=cap)
    # every sampled point is on the hull, so their nearest is no nearer than the hull; the
    # samples are 1 cm apart, so no point of the hull is more than 1 cm from one of them
    points = ClearanceField(t.mesh, cap_m=cap)  # exact point distances up to the cap
    brute = np.array([_brute_force(points, TRI_TON_HULL, pose, 0.01) for pose in poses])
    assert (brute < cap).sum() >= n // 2  # the comparison is not only of caps
    assert np.all(got <= brute + 1e-9)
    assert np.all(got >= brute - PRECISION_M - 0.01)


def test_a_hull_through_the_floor_is_a_contact(flat):
    poses = np.array([[3.0, 3.0, 0.0, 0.0], [3.0, 3.0, 0.3, 1.0], [3.0, 3.0, 0.37, -0.5]])
    got = ClearanceField(flat, cap_m=2.0).hull_clearance(TRI_TON_HULL, poses, cap_m=1.0)
    assert np.all(got <= 0.0)


def test_hull_clearance_turns_with_the_yaw(wall_scene):
    field = ClearanceField(wall_scene, cap_m=2.0)
    x = WALL_FACE_X_M - 1.0
    poses = np.array([[x, 0.0, 1.2, 0.0], [x, 0.0, 1.2, np.pi / 2]])  # 0.825 m above the floor
    got = field.hull_clearance(TRI_TON_HULL, poses, cap_m=1.0)
    # nose first: 1.0 - 0.7; side on: 1.0 - 0.3
    np.testing.assert_allclose(got, [0.3, 0.7], atol=PRECISION_M)
    assert np.all(got <= np.array([0.3, 0.7]) + 1e-9)


# -- sweep_clearance -------------------------------------------------------------------------------
def test_a_move_through_the_wall_is_a_contact_though_both_ends_are_clear(wall_scene):
    field = ClearanceField(wall_scene, cap_m=2.0)
    poses = np.array([[3.0, 0.0, 1.0, 0.0], [7.0, 0.0, 1.0, 0.0]])
    ends = field.hull_clearance(TRI_TON_HULL, poses, cap_m=1.0)
    assert np.all(ends >= 0.5)
    swept = field.sweep_clearance(TRI_TON_HULL, poses, step_m=0.05, precision_m=PRECISION_M)
    assert swept.shape == (1,)
    assert swept[0] <= 0.0


def test_a_pivot_turn_swings_the_hull_corner_closer_than_either_end(wall_scene):
    # nose to the wall at 1.03 m: 0.33 m clear at yaw 0 and 0.32 m at 0.78 rad; between, the
    # corner (0.762 m out) passes 1.03 - 0.762 = 0.268 m from the wall
    field = ClearanceField(wall_scene, cap_m=2.0)
    x = WALL_FACE_X_M - 1.03
    poses = np.array([[x, 0.0, 1.0, 0.0], [x, 0.0, 1.0, 0.78]])
    ends = field.hull_clearance(TRI_TON_HULL, poses, cap_m=1.0)
    assert np.all(ends > 0.32 - 1e-9)
    swept = field.sweep_clearance(TRI_TON_HULL, poses, step_m=0.05, precision_m=PRECISION_M)
    truth = 1.03 - CORNER_M
    assert truth - PRECISION_M <= swept[0] <= truth + 1e-9


def test_sweep_clearance_gives_one_answer_per_move(wall_scene):
    field = ClearanceField(wall_scene, cap_m=2.0)
    poses = np.array(
        [[1.0, 0.0, 1.0, 0.0], [2.0, 0.0, 1.0, 0.0], [2.0, 0.0, 1.0, 1.0], [6.0, 0.0, 1.0, 1.0]]
    )
    swept = field.sweep_clearance(TRI_TON_HULL, poses, step_m=0.05, precision_m=PRECISION_M)
    assert swept.shape == (3,)
    assert np.all(swept[:2] >= 0.5)  # far from the wall, over the floor
    assert swept[2] <= 0.0  # through the wall
    assert field.sweep_clearance(TRI_TON_HULL, poses[:1]).shape == (0,)


# -- leg_sequence ----------------------------------------------------------------------------------
def test_leg_sequence_holds_the_previous_heading_then_turns_before_the_way_point():
    start = np.array([0.0, 0.0, 1.0, 0.5])
    legs = (
        np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0]]),
        # climb, cross, descend onto way point 1
        np.array([[1.0, 0.0, 1.0], [1.0, 0.0, 2.0], [2.0, 1.0, 2.0], [2.0, 1.0, 1.2]]),
    )
    poses, leg = leg_sequence(start, legs, np.array([1.0, -2.0]))
    np.testing.assert_array_equal(
        poses,
        [
            [0.0, 0.0, 1.0, 0.5],  # the start
            [1.0, 0.0, 1.0, 1.0],  # way point 0 at its yaw: a straight leg turns at its end
            [1.0, 0.0, 2.0, 1.0],  # leg 1's climb at the heading held along it
            [2.0, 1.0, 2.0, -2.0],  # its last vertex before the way point: the turn, up here
            [2.0, 1.0, 1.2, -2.0],  # way point 1 at its yaw, reached at it
        ],
    )
    np.testing.assert_array_equal(leg, [0, 1, 1, 1])
    empty_poses, empty_leg = leg_sequence(start, (), np.zeros(0))
    np.testing.assert_array_equal(empty_poses, start[None])
    assert empty_leg.shape == (0,)


# -- errors ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("cap", [0.0, -0.5, float("nan")])
def test_hull_clearance_rejects_a_bad_cap(flat, cap):
    pose = np.array([[3.0, 3.0, 1.0, 0.0]])
    with pytest.raises(ValueError, match="cap_m"):
        ClearanceField(flat).hull_clearance(TRI_TON_HULL, pose, cap_m=cap)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"precision_m": 0.0}, "precision_m"),
        ({"precision_m": float("nan")}, "precision_m"),
        ({"step_m": -0.1}, "step_m"),
        ({"cap_m": 0.0}, "cap_m"),
    ],
)
def test_sweep_clearance_rejects_bad_settings(flat, kwargs, match):
    poses = np.array([[1.0, 1.0, 1.0, 0.0], [2.0, 1.0, 1.0, 0.0]])
    with pytest.raises(ValueError, match=match):
        ClearanceField(flat).sweep_clearance(TRI_TON_HULL, poses, **kwargs)


def test_hull_poses_must_be_n_by_4(flat):
    with pytest.raises(ValueError, match=r"\(n, 4\)"):
        ClearanceField(flat).hull_clearance(TRI_TON_HULL, np.zeros((2, 3)))


# -- the planners' hull checks ---------------------------------------------------------------------
def test_legs_clearance_charges_the_turn_to_the_leg_that_ends_with_it(wall_scene):
    wp0 = np.array([WALL_FACE_X_M - 1.03, 0.0, 1.0])
    wp1 = np.array([2.0, 2.0, 1.0])
    start = np.array([2.0, 0.0, 1.0, 0.0])
    legs = (np.stack([start[:3], wp0]), np.stack([wp0, wp1]))
    yaws = np.array([0.78, 0.78])
    got = legs_clearance(wall_scene, legs, 0.05, start=start, yaws=yaws, hull=TRI_TON_HULL)
    # leg 0: flown nose first to 0.33 m from the wall, then the pivot to 0.78 rad swings the
    # corner to 0.268 m; leg 1 flies away from the wall at 0.78 rad and does not turn
    assert 1.03 - CORNER_M - PRECISION_M <= got[0] <= 1.03 - CORNER_M + 1e-9
    assert got[1] >= 0.32 - PRECISION_M
    # the reference point alone never comes within 1 m of anything
    point = legs_clearance(wall_scene, legs, 0.05)
    np.testing.assert_allclose(point, [1.0, 1.0])


def test_legs_clearance_needs_all_of_start_yaws_and_hull(wall_scene):
    legs = (np.array([[1.0, 0.0, 1.0], [2.0, 0.0, 1.0]]),)
    start = np.array([1.0, 0.0, 1.0, 0.0])
    with pytest.raises(ValueError, match=r"needs start, yaws and hull; missing \['hull'\]"):
        legs_clearance(wall_scene, legs, 0.05, start=start, yaws=np.zeros(1))
    with pytest.raises(ValueError, match="1 legs need as many yaws"):
        legs_clearance(wall_scene, legs, 0.05, start=start, yaws=np.zeros(2), hull=TRI_TON_HULL)
    assert legs_clearance(wall_scene, (), 0.05).shape == (0,)


def test_hull_keeps_clearance_agrees_with_the_exact_hull(wall_scene):
    problem = SimpleNamespace(mesh=wall_scene, vehicle=TRI_TON, clearance_m=0.3)
    rng = np.random.default_rng(3)
    n = 400
    poses = np.column_stack(
        [
            rng.uniform(2.5, 6.5, n),
            rng.uniform(-2.0, 2.0, n),
            rng.uniform(0.2, 2.8, n),
            rng.uniform(-np.pi, np.pi, n),
        ]
    )
    ok = hull_keeps_clearance(problem, poses)
    exact = ClearanceField(wall_scene, cap_m=2.0).hull_clearance(TRI_TON_HULL, poses, cap_m=1.0)
    decided = np.abs(exact - 0.3) > PRECISION_M  # away from the threshold both must agree
    assert 50 < ok.sum() < n - 50
    np.testing.assert_array_equal(ok[decided], exact[decided] >= 0.3)
    assert not ok[exact < 0.3].any()  # never accepts a pose that is too close
    # the two poses of the turn test: clear at yaw 0, too close at the corner's yaw
    x = WALL_FACE_X_M - 1.03
    turn = np.array([[x, 0.0, 1.0, 0.0], [x, 0.0, 1.0, 0.405]])
    assert hull_keeps_clearance(problem, turn).tolist() == [True, False]


@pytest.mark.parametrize("c", [0.0, 0.3, 0.9])
def test_hull_keeps_gives_the_measured_hull_s_answer_on_rough_terrain(load_terrain, c):
    t = load_terrain("rough")
    n = 300
    poses = _poses_over(t, 5, n, (0.2, 2.2))
    field = ClearanceField(t.mesh, cap_m=2.0)
    measured = field.hull_clearance(TRI_TON_HULL, poses, cap_m=c + 0.02)
    want = (measured >= c) & (measured > 0)
    assert 30 < want.sum() < n - 30  # both answers are common
    np.testing.assert_array_equal(field.hull_keeps(TRI_TON_HULL, poses, c), want)


def test_the_hull_s_answers_are_the_same_with_the_mesh_in_small_squares(load_terrain, monkeypatch):
    """Each square of the mesh has its own fcl hierarchy; with squares of 0.7 m most poses
    meet several (and some lie beside the mesh): the same clearances and the same answers of
    hull_keeps as with one hierarchy (the rough terrain is smaller than a default square)."""
    from replan import clearance

    t = load_terrain("rough")
    poses = _poses_over(t, 9, 200, (0.2, 2.2))
    poses[:10, 0] = np.linspace(-6.0, 18.0, 10)  # beside the mesh and across its edges
    whole = ClearanceField(t.mesh, cap_m=2.0)
    assert whole._mesh_index.blocks.shape.tolist() == [1, 1]
    monkeypatch.setattr(clearance, "FCL_BLOCK_M", 0.7)
    split = ClearanceField(Mesh(t.mesh.vertices, t.mesh.faces), cap_m=2.0)
    assert split._mesh_index.blocks.shape.prod() > 100
    for cap in (0.3, 1.0):
        want = whole.hull_clearance(TRI_TON_HULL, poses, cap_m=cap)
        assert (want < cap).sum() > 50 and (want == cap).sum() > 20
        np.testing.assert_array_equal(split.hull_clearance(TRI_TON_HULL, poses, cap_m=cap), want)
    for c in (0.0, 0.5):
        np.testing.assert_array_equal(
            split.hull_keeps(TRI_TON_HULL, poses, c), whole.hull_keeps(TRI_TON_HULL, poses, c)
        )


def test_the_height_grid_proves_poses_clear_and_changes_no_answer(load_terrain, monkeypatch):
    """The highest vertex per cell settles the poses well above the seabed without fcl: the
    same clearances and answers of hull_keeps as fcl alone gives, on poses from touching the
    rough terrain to 3.5 m over it, and beside and across the mesh's edges."""
    t = load_terrain("rough")
    poses = _poses_over(t, 11, 400, (0.2, 3.5))
    poses[:10, 0] = np.linspace(-6.0, 18.0, 10)
    field = ClearanceField(t.mesh, cap_m=2.0)
    proven = field._clear_of(TRI_TON_HULL, poses[:, :3], 0.3)  # centre offset 0 for Tri-TON
    assert 0.2 * len(poses) < proven.sum() < 0.9 * len(poses)
    got = {cap: field.hull_clearance(TRI_TON_HULL, poses, cap_m=cap) for cap in (0.3, 1.0)}
    kept = {c: field.hull_keeps(TRI_TON_HULL, poses, c) for c in (0.0, 0.5, 0.9)}
    monkeypatch.setattr(
        ClearanceField, "_clear_of", lambda self, hull, centres, grown: np.zeros(len(centres), bool)
    )
    for cap, want in got.items():
        assert (want == cap).sum() > 50 and (want < cap).sum() > 50
        np.testing.assert_array_equal(field.hull_clearance(TRI_TON_HULL, poses, cap_m=cap), want)
    for c, want in kept.items():
        np.testing.assert_array_equal(field.hull_keeps(TRI_TON_HULL, poses, c), want)


@pytest.mark.parametrize("cap", [0.05, 0.9, 1.025])
def test_the_inner_rounded_box_lies_within_the_cap_of_the_hull(cap):
    from replan.clearance import rounded_box_polytope

    e = TRI_TON_HULL.half_extents_m
    vertices, _ = rounded_box_polytope(tuple(e), cap, inner=True)
    # its vertices (so, the set being convex, all of it) within the cap of the box, and
    # reaching it: the farthest of them at the cap
    beyond = np.linalg.norm(np.maximum(np.abs(vertices) - e, 0.0), axis=1)
    assert beyond.max() <= cap + 1e-12
    assert beyond.max() >= cap - 1e-12


@pytest.mark.parametrize("cap", [0.05, 0.9, 1.025])
def test_the_rounded_box_holds_every_point_within_the_cap_of_the_hull_and_little_more(cap):
    from scipy.spatial import ConvexHull

    from replan.clearance import rounded_box_polytope

    e = TRI_TON_HULL.half_extents_m
    vertices, _ = rounded_box_polytope(tuple(e), cap)
    planes = ConvexHull(vertices).equations  # n . x + b <= 0 inside
    rng = np.random.default_rng(3)
    on_box = rng.uniform(-e, e, (4000, 3))
    axis = rng.integers(0, 3, 4000)
    on_box[np.arange(4000), axis] = e[axis] * rng.choice([-1.0, 1.0], 4000)
    direction = rng.normal(size=(4000, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    # points of the box's faces and corners moved by the cap (each within the cap of the box;
    # from the corners outwards, the set's farthest points)
    points = np.vstack([on_box + cap * direction, np.sign(direction) * e + cap * direction])
    assert (points @ planes[:, :3].T + planes[:, 3] <= 1e-9).all()
    # and no vertex is far beyond the set: distance to the box at most cap + 14 % of it
    beyond = np.linalg.norm(np.maximum(np.abs(vertices) - e, 0.0), axis=1)
    assert beyond.max() <= 1.14 * cap + 1e-6
