"""What a camera records: an image is a pose, a time and whether it was shot in a normal way.

Images carry no pixels: coverage is judged from poses, as the paper's evaluation is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from replan.geometry import as_poses

__all__ = ["Image", "stack_poses"]


@dataclass(frozen=True, eq=False)
class Image:
    """One image.

    Parameters
    ----------
    camera : str
        Name of the vehicle's camera that took it.
    pose : (4,) float64
        Vehicle pose x, y, z, yaw when it was taken (as flown, not as commanded).
    time_s : float
        Mission time, seconds.
    ok : bool
        False if the image was disturbed (criterion [a]: "the image is shot in a normal way").
    """

    camera: str
    pose: np.ndarray
    time_s: float = 0.0
    ok: bool = True

    def __post_init__(self) -> None:
        pose = as_poses(self.pose, name=f"pose of image from camera {self.camera!r}")[0]
        pose.setflags(write=False)
        object.__setattr__(self, "pose", pose)
        if not np.isfinite(self.time_s):
            raise ValueError(f"image time_s must be finite; got {self.time_s}")


def stack_poses(images: list[Image]) -> np.ndarray:
    """(n, 4) float64 poses of the images, in the order given."""
    if not images:
        return np.zeros((0, 4))
    return np.stack([im.pose for im in images])
