"""Angle wrapping, camera frames and world <-> camera transforms."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from replan.geometry import (
    as_poses,
    camera_axes,
    camera_to_world,
    optical_axis,
    world_to_camera,
    wrap_angle,
)
from replan.vehicle import TRI_TON

FORWARD = TRI_TON.camera("forward")
DOWNWARD = TRI_TON.camera("downward")


@pytest.mark.parametrize(
    ("angle", "expected"),
    [
        (0.0, 0.0),
        (np.pi, np.pi),
        (-np.pi, np.pi),
        (3 * np.pi, np.pi),
        (-np.pi / 2, -np.pi / 2),
        (2 * np.pi, 0.0),
        (7 * np.pi / 2, -np.pi / 2),
        (-5 * np.pi / 4, 3 * np.pi / 4),
    ],
)
def test_wrap_angle_exact_values(angle: float, expected: float) -> None:
    assert wrap_angle(angle) == pytest.approx(expected, abs=1e-12)


def test_wrap_angle_scalar_in_scalar_out_and_array_shape_kept() -> None:
    assert isinstance(wrap_angle(1.0), float)
    out = wrap_angle(np.zeros((2, 3)))
    assert isinstance(out, np.ndarray) and out.shape == (2, 3)


@given(st.floats(-1e4, 1e4, allow_nan=False))
def test_wrap_angle_range_and_same_direction(angle: float) -> None:
    w = wrap_angle(angle)
    assert -np.pi < w <= np.pi
    assert np.cos(w) == pytest.approx(np.cos(angle), abs=1e-9)
    assert np.sin(w) == pytest.approx(np.sin(angle), abs=1e-9)


@pytest.mark.parametrize("depression_deg", [-90.0, -63.7, -13.2, 0.0, 25.0, 90.0])
def test_camera_axes_orthonormal_and_right_handed(depression_deg: float) -> None:
    yaws = np.linspace(-np.pi, np.pi, 13)
    axes = camera_axes(yaws, depression_deg)
    assert axes.shape == (13, 3, 3)
    np.testing.assert_allclose(
        axes @ axes.transpose(0, 2, 1), np.tile(np.eye(3), (13, 1, 1)), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(axes), 1.0, atol=1e-12)
    # z (image vertical) is x (optical axis) cross y (image horizontal)
    np.testing.assert_allclose(np.cross(axes[:, 0], axes[:, 1]), axes[:, 2], atol=1e-12)


def test_downward_camera_looks_straight_down_for_every_yaw() -> None:
    yaws = np.linspace(-np.pi, np.pi, 37)
    np.testing.assert_allclose(
        optical_axis(yaws, DOWNWARD.depression_deg), np.tile([0.0, 0.0, -1.0], (37, 1)), atol=1e-12
    )


def test_forward_camera_axis_at_yaw_zero() -> None:
    d = np.deg2rad(-13.2)
    axis = optical_axis(np.array([0.0]), FORWARD.depression_deg)[0]
    np.testing.assert_allclose(axis, [np.cos(d), 0.0, np.sin(d)], atol=1e-12)
    assert axis[2] == pytest.approx(-0.228351, abs=1e-6)


def test_forward_camera_axis_turns_with_yaw() -> None:
    d = np.deg2rad(FORWARD.depression_deg)
    axis = optical_axis(np.array([np.pi / 2]), FORWARD.depression_deg)[0]
    np.testing.assert_allclose(axis, [0.0, np.cos(d), np.sin(d)], atol=1e-12)


def test_world_to_camera_known_points() -> None:
    pose = np.array([[1.0, 2.0, -3.0, np.pi / 2]])
    # the downward camera sees the point 2 m straight below on its optical axis
    np.testing.assert_allclose(
        world_to_camera([1.0, 2.0, -5.0], pose, -90.0), [[2.0, 0.0, 0.0]], atol=1e-12
    )
    # a level camera heading +y: ahead is +c_x, the vehicle's left (-x) is +c_y, up is +c_z
    np.testing.assert_allclose(
        world_to_camera([1.0, 5.0, -3.0], pose, 0.0), [[3.0, 0.0, 0.0]], atol=1e-12
    )
    np.testing.assert_allclose(
        world_to_camera([0.0, 2.0, -3.0], pose, 0.0), [[0.0, 1.0, 0.0]], atol=1e-12
    )
    np.testing.assert_allclose(
        world_to_camera([1.0, 2.0, -2.0], pose, 0.0), [[0.0, 0.0, 1.0]], atol=1e-12
    )


def test_world_camera_round_trip() -> None:
    rng = np.random.default_rng(3)
    poses = np.column_stack([rng.uniform(-5, 5, (50, 3)), rng.uniform(-np.pi, np.pi, 50)])
    points = rng.uniform(-10, 10, (50, 3))
    for depression in (-90.0, -13.2, 10.0):
        cam = world_to_camera(points, poses, depression)
        np.testing.assert_allclose(camera_to_world(cam, poses, depression), points, atol=1e-10)
        # a rigid transform keeps distances from the camera
        np.testing.assert_allclose(
            np.linalg.norm(cam, axis=1), np.linalg.norm(points - poses[:, :3], axis=1), atol=1e-10
        )


def test_as_poses_rejects_bad_shape_and_non_finite() -> None:
    with pytest.raises(ValueError, match=r"shape \(n, 4\)"):
        as_poses(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="row 1 is not finite"):
        as_poses([[0, 0, 0, 0], [0, np.nan, 0, 0]])
