"""What a camera records: an image is a pose, a time and whether it was shot in a normal way.

Images carry no pixels: coverage is judged from poses, as the paper's evaluation is. An image
knows two poses: the one the vehicle logged (its navigation estimate, which the on-site
evaluation uses) and the one it was truly taken from (which the ground-truth evaluation uses).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from replan.geometry import as_poses

__all__ = ["Image", "stack_poses", "as_true_images"]


@dataclass(frozen=True, eq=False)
class Image:
    """One image.

    Parameters
    ----------
    camera : str
        Name of the vehicle's camera that took it.
    pose : (4,) float64
        Vehicle pose x, y, z, yaw when it was taken, as the vehicle logged it (its navigation
        estimate of the flown pose, not the commanded one).
    time_s : float
        Mission time, seconds.
    ok : bool
        False if the image was disturbed (criterion [a]: "the image is shot in a normal way").
    true_pose : (4,) float64, optional
        The pose it was truly taken from; None: the logged pose (no navigation error).
    speed_mps, yaw_rate_rps : float
        The vehicle's speed and turning rate while the image was exposed (motion blur).
    """

    camera: str
    pose: np.ndarray
    time_s: float = 0.0
    ok: bool = True
    true_pose: np.ndarray | None = None
    speed_mps: float = 0.0
    yaw_rate_rps: float = 0.0

    def __post_init__(self) -> None:
        pose = as_poses(self.pose, name=f"pose of image from camera {self.camera!r}")[0]
        pose.setflags(write=False)
        object.__setattr__(self, "pose", pose)
        if self.true_pose is None:
            object.__setattr__(self, "true_pose", pose)
        else:
            true = as_poses(self.true_pose, name=f"true pose of image from {self.camera!r}")[0]
            true.setflags(write=False)
            object.__setattr__(self, "true_pose", true)
        if not np.isfinite(self.time_s):
            raise ValueError(f"image time_s must be finite; got {self.time_s}")
        for label in ("speed_mps", "yaw_rate_rps"):
            value = getattr(self, label)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"image {label}={value} must be finite and >= 0")


def stack_poses(images: list[Image]) -> np.ndarray:
    """(n, 4) float64 poses of the images, in the order given."""
    if not images:
        return np.zeros((0, 4))
    return np.stack([im.pose for im in images])


def as_true_images(images: list[Image]) -> list[Image]:
    """The same images with their logged pose replaced by the true one (for ground truth)."""
    return [
        im
        if im.true_pose is im.pose
        else Image(im.camera, im.true_pose, im.time_s, im.ok, None, im.speed_mps, im.yaw_rate_rps)
        for im in images
    ]
