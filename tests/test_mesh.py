"""The Mesh type: validation, cached geometry, subdivision, ray casting, trimesh round trip."""

from __future__ import annotations

import numpy as np
import pytest

from replan.mesh import Mesh

# a unit square at z = 0 (two faces, normals up) and a right triangle standing at x = 2
SQUARE_V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
SQUARE_F = np.array([[0, 1, 2], [0, 2, 3]])


@pytest.fixture
def square() -> Mesh:
    return Mesh(SQUARE_V, SQUARE_F)


def test_rejects_non_finite_vertices() -> None:
    v = SQUARE_V.copy()
    v[2, 1] = np.nan
    with pytest.raises(ValueError, match=r"1 vertices are not finite; first is vertex 2"):
        Mesh(v, SQUARE_F)


def test_rejects_face_index_out_of_range() -> None:
    with pytest.raises(ValueError, match=r"face index 4 is out of range for 4 vertices"):
        Mesh(SQUARE_V, [[0, 1, 4]])
    with pytest.raises(ValueError, match=r"face index -1 is out of range"):
        Mesh(SQUARE_V, [[0, 1, -1]])


def test_rejects_empty_mesh() -> None:
    with pytest.raises(ValueError, match="vertices must be a non-empty"):
        Mesh(np.zeros((0, 3)), SQUARE_F)
    with pytest.raises(ValueError, match="faces must be a non-empty"):
        Mesh(SQUARE_V, np.zeros((0, 3), int))


def test_is_read_only(square: Mesh) -> None:
    with pytest.raises(ValueError):
        square.vertices[0, 0] = 5.0
    with pytest.raises(ValueError):
        square.normals[0, 0] = 5.0


def test_geometry_of_hand_made_mesh() -> None:
    # a 3-4-5 right triangle in the x-z plane, wound so its normal is +y
    m = Mesh([[0, 0, 0], [0, 0, 4], [3, 0, 0]], [[0, 1, 2]])
    np.testing.assert_allclose(m.areas, [6.0])
    np.testing.assert_allclose(m.normals, [[0.0, 1.0, 0.0]])
    np.testing.assert_allclose(m.centres, [[1.0, 0.0, 4 / 3]])
    np.testing.assert_allclose(np.sort(m.edge_lengths), [3.0, 4.0, 5.0])
    np.testing.assert_allclose(m.bounds, [[0, 0, 0], [3, 0, 4]])
    assert not m.degenerate.any()


def test_square_geometry_and_adjacency(square: Mesh) -> None:
    assert square.area == pytest.approx(1.0)
    np.testing.assert_allclose(square.normals, [[0, 0, 1], [0, 0, 1]])
    assert square.edges.shape == (5, 2)
    np.testing.assert_array_equal(np.sort(square.face_adjacency, axis=1), [[0, 1]])


def test_degenerate_face_flagged() -> None:
    m = Mesh([[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0]], [[0, 1, 2], [0, 1, 3]])
    np.testing.assert_array_equal(m.degenerate, [True, False])
    np.testing.assert_allclose(m.normals[0], 0.0)


@pytest.mark.parametrize("max_edge_m", [0.5, 0.2, 0.07])
def test_subdivided_keeps_area_and_respects_max_edge(square: Mesh, max_edge_m: float) -> None:
    fine = square.subdivided(max_edge_m)
    assert fine.edge_lengths.max() <= max_edge_m + 1e-12
    assert fine.area == pytest.approx(square.area, rel=1e-12)
    assert fine.n_faces > square.n_faces
    np.testing.assert_allclose(fine.normals, np.tile([0.0, 0.0, 1.0], (fine.n_faces, 1)))
    # no crack: the edges used by one face only are the square's rim, 4 m long in all
    edges = np.sort(fine.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    unique, counts = np.unique(edges, axis=0, return_counts=True)
    assert counts.max() == 2
    rim = unique[counts == 1]
    rim_length = np.linalg.norm(fine.vertices[rim[:, 0]] - fine.vertices[rim[:, 1]], axis=1)
    assert rim_length.sum() == pytest.approx(4.0)


def test_subdivided_rejects_bad_length(square: Mesh) -> None:
    with pytest.raises(ValueError, match="max_edge_m must be a positive"):
        square.subdivided(0.0)


def test_without_faces(square: Mesh) -> None:
    one = square.without_faces(np.array([True, False]))
    assert one.n_faces == 1 and one.n_vertices == 3
    assert one.area == pytest.approx(0.5)
    with pytest.raises(ValueError, match="empty mesh"):
        square.without_faces(np.array([True, True]))


def test_first_hit_on_hand_made_scene() -> None:
    # a floor square at z = 0 and a wall square at x = 0.5 facing -x, 1 m tall
    wall_v = [[0.5, 0, 0], [0.5, 1, 0], [0.5, 1, 1], [0.5, 0, 1]]
    m = Mesh(np.vstack([SQUARE_V, wall_v]), np.vstack([SQUARE_F, [[4, 6, 5], [4, 7, 6]]]))
    assert m.normals[2] == pytest.approx([-1.0, 0.0, 0.0])
    origins = np.array([[0.25, 0.5, 2.0], [0.25, 0.5, 2.0], [0.0, 0.5, 0.5], [0.25, 0.5, 0.5]])
    directions = np.array([[0, 0, -2.0], [0, 0, 1.0], [1.0, 0, 0], [3.0, 0, -4.0]])
    face, dist = m.first_hit(origins, directions)
    assert face[0] in (0, 1) and dist[0] == pytest.approx(2.0, abs=1e-9)
    assert face[1] == -1 and dist[1] == np.inf
    assert face[2] in (2, 3) and dist[2] == pytest.approx(0.5, abs=1e-9)
    # direction (0.6, 0, -0.8) from x = 0.25 meets the wall at x = 0.5 after 0.25 / 0.6 m
    assert face[3] in (2, 3) and dist[3] == pytest.approx(0.25 / 0.6, abs=1e-7)
    face, dist = m.first_hit(origins[:1], directions[:1], max_dist_m=1.5)
    assert face[0] == -1 and dist[0] == np.inf


def test_segments_blocked_on_hand_made_scene(square: Mesh) -> None:
    starts = np.array([[0.5, 0.5, 1.0], [0.5, 0.5, 1.0], [0.5, 0.5, 1.0], [2.0, 2.0, 1.0]])
    ends = np.array([[0.5, 0.5, -1.0], [0.5, 0.5, 0.2], [0.5, 0.5, 0.0], [2.0, 2.0, -1.0]])
    # through the square; short of it; ending on it (a camera seeing a face is not blocked
    # by that face); beside it
    np.testing.assert_array_equal(
        square.segments_blocked(starts, ends), [True, False, False, False]
    )


def test_rays_validate_input(square: Mesh) -> None:
    with pytest.raises(ValueError, match="zero direction"):
        square.first_hit([[0, 0, 1]], [[0, 0, 0]])
    with pytest.raises(ValueError, match="differ in shape"):
        square.first_hit([[0, 0, 1], [0, 0, 1]], [[0, 0, -1]])


def test_trimesh_round_trip(square: Mesh) -> None:
    back = Mesh.from_trimesh(square.to_trimesh())
    np.testing.assert_array_equal(back.vertices, square.vertices)
    np.testing.assert_array_equal(back.faces, square.faces)


def test_max_edge_is_the_longest_unique_edge():
    rng = np.random.default_rng(0)
    v = rng.uniform(0, 3, (40, 3))
    f = np.array([rng.choice(40, 3, replace=False) for _ in range(60)])
    mesh = Mesh(v, f)
    assert mesh.max_edge_m == mesh.edge_lengths.max()


def test_a_mesh_that_cast_rays_pickles_and_casts_the_same_after(square: Mesh) -> None:
    import pickle

    origins = np.array([[0.25, 0.25, 1.0], [0.75, 0.5, 2.0], [5.0, 5.0, 1.0]])
    down = np.tile([0.0, 0.0, -1.0], (3, 1))
    before = square.first_hit(origins, down)  # builds the embree scene, which cannot pickle
    again = pickle.loads(pickle.dumps(square))
    assert np.array_equal(again.vertices, square.vertices)
    assert np.array_equal(again.faces, square.faces)
    after = again.first_hit(origins, down)
    for a, b in zip(before, after, strict=True):
        assert np.array_equal(a, b)
