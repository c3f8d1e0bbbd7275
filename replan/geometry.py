"""Frames and rotations: angle wrapping, vehicle and camera axes, world <-> camera transforms.

World frame: metres, x along the tank, y to the left, z up. A pose is (x, y, z, yaw) with yaw
counter-clockwise from +x. The vehicle body frame is x forward, y left, z up (the vehicle is
stable in roll and pitch, as Tri-TON is). A camera is mounted with a depression angle
(negative looks down). The camera frame is the paper's (section III-B): x the optical axis,
y the image horizontal (the body's left), z the image vertical, so that (x, y, z) is
right-handed. Every function is vectorised over many poses.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "wrap_angle",
    "free_headings",
    "yaw_rotation",
    "camera_axes",
    "world_to_camera",
    "camera_to_world",
    "optical_axis",
    "as_poses",
]


def wrap_angle(angle_rad: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles to (-pi, pi].

    Parameters
    ----------
    angle_rad : float or array
        Angles in radians.

    Returns
    -------
    float or array of the same shape, each in (-pi, pi].
    """
    a = np.asarray(angle_rad, dtype=np.float64)
    wrapped = np.pi - np.mod(np.pi - a, 2.0 * np.pi)
    return float(wrapped) if np.ndim(angle_rad) == 0 else wrapped


def free_headings(k: int) -> np.ndarray:
    """The K headings 2 pi k / K (k = 0..K-1), wrapped to (-pi, pi], that a view whose heading is
    free (a downward camera's) may be given: the one set that candidates are judged at and that
    orderings choose from.

    Raises
    ------
    ValueError
        If ``k`` is not an integer >= 1.
    """
    if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 1:
        raise ValueError(f"the number of free headings must be an integer >= 1; got {k!r}")
    return wrap_angle(2.0 * np.pi * np.arange(int(k)) / int(k))


def as_poses(poses: np.ndarray, name: str = "poses") -> np.ndarray:
    """Validate and return poses as an (n, 4) float64 array of x, y, z, yaw.

    Raises
    ------
    ValueError
        If the shape is not (n, 4) or a value is not finite (names the first bad row).
    """
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim == 1 and p.shape[0] == 4:
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] != 4:
        raise ValueError(f"{name} must have shape (n, 4) (x, y, z, yaw); got {p.shape}")
    bad = ~np.isfinite(p).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{name} row {i} is not finite: {p[i].tolist()}")
    return p


def yaw_rotation(yaw_rad: np.ndarray) -> np.ndarray:
    """Rotation matrices body -> world for yaw angles.

    Parameters
    ----------
    yaw_rad : (n,) float64

    Returns
    -------
    (n, 3, 3) float64; R @ v_body = v_world.
    """
    yaw = np.atleast_1d(np.asarray(yaw_rad, dtype=np.float64))
    c, s = np.cos(yaw), np.sin(yaw)
    r = np.zeros((yaw.shape[0], 3, 3))
    r[:, 0, 0], r[:, 0, 1] = c, -s
    r[:, 1, 0], r[:, 1, 1] = s, c
    r[:, 2, 2] = 1.0
    return r


def camera_axes(yaw_rad: np.ndarray, depression_deg: float) -> np.ndarray:
    """Camera axes in the world frame for a camera of the given depression on vehicles of given yaw.

    Parameters
    ----------
    yaw_rad : (n,) float64
        Vehicle headings.
    depression_deg : float
        Camera depression; 0 looks ahead, -90 looks straight down.

    Returns
    -------
    (n, 3, 3) float64 whose rows are the camera's x (optical axis), y (image horizontal) and
    z (image vertical) axes in world coordinates, so ``axes @ (m - p)`` is m in the camera frame.
    """
    d = np.deg2rad(depression_deg)
    body = np.array(
        [
            [np.cos(d), 0.0, np.sin(d)],  # optical axis
            [0.0, 1.0, 0.0],  # image horizontal: body left
            [-np.sin(d), 0.0, np.cos(d)],  # image vertical: x cross y
        ]
    )
    # rows are axes; world axis = R_yaw @ body axis, i.e. rows: body @ R_yaw^T
    return np.einsum("ij,nkj->nik", body, yaw_rotation(yaw_rad))


def optical_axis(yaw_rad: np.ndarray, depression_deg: float) -> np.ndarray:
    """Unit optical axes (n, 3) in the world frame."""
    return camera_axes(yaw_rad, depression_deg)[:, 0, :]


def world_to_camera(points: np.ndarray, poses: np.ndarray, depression_deg: float) -> np.ndarray:
    """Express world points in the camera frame of each pose.

    Parameters
    ----------
    points : (n, 3) float64
        One point per pose (broadcast a single (3,) point to all poses).
    poses : (n, 4) float64
        x, y, z, yaw of the vehicle; the camera sits at the vehicle's position.
    depression_deg : float

    Returns
    -------
    (n, 3) float64: (c_x, c_y, c_z) per pose.
    """
    p = as_poses(poses)
    axes = camera_axes(p[:, 3], depression_deg)
    rel = np.broadcast_to(np.asarray(points, dtype=np.float64), (p.shape[0], 3)) - p[:, :3]
    return np.einsum("nij,nj->ni", axes, rel)


def camera_to_world(points_cam: np.ndarray, poses: np.ndarray, depression_deg: float) -> np.ndarray:
    """Inverse of :func:`world_to_camera`: (n, 3) camera-frame points to the world frame."""
    p = as_poses(poses)
    axes = camera_axes(p[:, 3], depression_deg)
    c = np.broadcast_to(np.asarray(points_cam, dtype=np.float64), (p.shape[0], 3))
    return np.einsum("nji,nj->ni", axes, c) + p[:, :3]
