"""The vehicle: cameras, sheet lasers, speeds and the limits it must keep; Tri-TON's values."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from replan.geometry import as_poses

__all__ = ["Camera", "Laser", "Limits", "Vehicle", "TRI_TON", "TANK_LIMITS"]


@dataclass(frozen=True)
class Camera:
    """A camera rigidly mounted on the vehicle at its reference point.

    Parameters
    ----------
    name : str
    fov_h_deg, fov_v_deg : float
        Full horizontal and vertical field of view in water, degrees, each in (0, 180).
    depression_deg : float
        Mounting pitch, degrees in [-90, 90]; negative looks down (-90 straight down).
    """

    name: str
    fov_h_deg: float
    fov_v_deg: float
    depression_deg: float

    def __post_init__(self) -> None:
        if not self.name:
            raise ValueError("a camera needs a non-empty name")
        for label, fov in (("fov_h_deg", self.fov_h_deg), ("fov_v_deg", self.fov_v_deg)):
            if not (np.isfinite(fov) and 0.0 < fov < 180.0):
                raise ValueError(f"camera {self.name!r}: {label}={fov} must be in (0, 180) degrees")
        if not (np.isfinite(self.depression_deg) and -90.0 <= self.depression_deg <= 90.0):
            raise ValueError(
                f"camera {self.name!r}: depression_deg={self.depression_deg} must be in [-90, 90]"
            )

    @property
    def looks_down(self) -> bool:
        """True for a downward camera, whose view of a face does not depend on heading."""
        return self.depression_deg <= -89.999


@dataclass(frozen=True)
class Laser:
    """A sheet laser of the light-section ranging system.

    The sheet contains the laser's central ray (at ``depression_deg`` in the body's x-z plane)
    and spreads ``fan_deg`` across the vehicle (towards body y).
    """

    name: str
    depression_deg: float
    fan_deg: float

    def __post_init__(self) -> None:
        if not self.name:
            raise ValueError("a laser needs a non-empty name")
        if not (np.isfinite(self.depression_deg) and -90.0 <= self.depression_deg <= 0.0):
            raise ValueError(
                f"laser {self.name!r}: depression_deg={self.depression_deg} must be in [-90, 0]"
            )
        if not (np.isfinite(self.fan_deg) and 0.0 < self.fan_deg < 180.0):
            raise ValueError(f"laser {self.name!r}: fan_deg={self.fan_deg} must be in (0, 180)")


@dataclass(frozen=True)
class Limits:
    """Where the vehicle may be: a horizontal box and an altitude window above the terrain.

    Defaults are the tank experiment's (section VI-B): x 0-12 m, y -3.4-3.4 m, altitude 1.0-3.5 m.
    """

    x_min_m: float = 0.0
    x_max_m: float = 12.0
    y_min_m: float = -3.4
    y_max_m: float = 3.4
    altitude_min_m: float = 1.0
    altitude_max_m: float = 3.5

    def __post_init__(self) -> None:
        values = [self.x_min_m, self.x_max_m, self.y_min_m, self.y_max_m]
        values += [self.altitude_min_m, self.altitude_max_m]
        if not np.isfinite(values).all():
            raise ValueError(f"limits must be finite; got {self}")
        for lo, hi, what in (
            (self.x_min_m, self.x_max_m, "x"),
            (self.y_min_m, self.y_max_m, "y"),
            (self.altitude_min_m, self.altitude_max_m, "altitude"),
        ):
            if not lo < hi:
                raise ValueError(f"limits: {what} minimum {lo} must be below its maximum {hi}")
        if self.altitude_min_m < 0:
            raise ValueError(f"limits: altitude_min_m={self.altitude_min_m} must be >= 0")

    def violations(self, poses: np.ndarray, altitude_m: np.ndarray) -> list[str]:
        """Describe each pose that breaks a limit, e.g. ``"way point 3: x=12.4 > x_max_m=12"``.

        Parameters
        ----------
        poses : (n, 4) float64
        altitude_m : (n,) float64
            Height of each pose above the terrain beneath it.
        """
        p = as_poses(poses)
        alt = np.asarray(altitude_m, np.float64)
        out: list[str] = []
        tol = 1e-9
        for i in range(p.shape[0]):
            checks = (
                (p[i, 0] < self.x_min_m - tol, f"x={p[i, 0]:.3f} < x_min_m={self.x_min_m}"),
                (p[i, 0] > self.x_max_m + tol, f"x={p[i, 0]:.3f} > x_max_m={self.x_max_m}"),
                (p[i, 1] < self.y_min_m - tol, f"y={p[i, 1]:.3f} < y_min_m={self.y_min_m}"),
                (p[i, 1] > self.y_max_m + tol, f"y={p[i, 1]:.3f} > y_max_m={self.y_max_m}"),
                (
                    alt[i] < self.altitude_min_m - tol,
                    f"altitude={alt[i]:.3f} < altitude_min_m={self.altitude_min_m}",
                ),
                (
                    alt[i] > self.altitude_max_m + tol,
                    f"altitude={alt[i]:.3f} > altitude_max_m={self.altitude_max_m}",
                ),
            )
            out += [f"way point {i}: {msg}" for bad, msg in checks if bad]
        return out


TANK_LIMITS = Limits()


@dataclass(frozen=True)
class Vehicle:
    """A hovering AUV: moves in surge, sway and heave and turns on the spot (section II).

    Parameters
    ----------
    name : str
    cameras : tuple of Camera
        Distinct names. The paper's view-point search prefers a downward camera.
    lasers : tuple of Laser
    speed_mps : float
        Surge speed, m/s.
    yaw_rate_dps : float
        Turning rate of a pivot turn, degrees per second.
    terrain_sample_s, image_sample_s : float
        Sampling cycles of the ranging system and of the cameras, seconds.
    limits : Limits
    """

    name: str
    cameras: tuple[Camera, ...]
    lasers: tuple[Laser, ...]
    speed_mps: float = 0.10
    yaw_rate_dps: float = 5.0
    terrain_sample_s: float = 1.0
    image_sample_s: float = 10.0
    limits: Limits = Limits()

    def __post_init__(self) -> None:
        object.__setattr__(self, "cameras", tuple(self.cameras))
        object.__setattr__(self, "lasers", tuple(self.lasers))
        if not self.cameras:
            raise ValueError(f"vehicle {self.name!r} needs at least one camera")
        names = [c.name for c in self.cameras]
        if len(set(names)) != len(names):
            raise ValueError(f"vehicle {self.name!r}: camera names must be distinct; got {names}")
        for label in ("speed_mps", "yaw_rate_dps", "terrain_sample_s", "image_sample_s"):
            value = getattr(self, label)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"vehicle {self.name!r}: {label}={value} must be positive")

    def camera(self, name: str) -> Camera:
        """The camera called ``name``; ``KeyError`` listing the known ones otherwise."""
        for c in self.cameras:
            if c.name == name:
                return c
        raise KeyError(f"vehicle {self.name!r} has no camera {name!r}; it has {self.camera_names}")

    @property
    def camera_names(self) -> list[str]:
        return [c.name for c in self.cameras]

    @property
    def yaw_rate_rps(self) -> float:
        return float(np.deg2rad(self.yaw_rate_dps))


#: AUV Tri-TON as in the tank experiment (Tables I and II, Fig. 5). The yaw rate is not in the
#: paper; 5 deg/s is an assumption typical of a hovering AUV of its size.
TRI_TON = Vehicle(
    name="Tri-TON",
    cameras=(
        Camera("forward", fov_h_deg=64.4, fov_v_deg=50.4, depression_deg=-13.2),
        Camera("downward", fov_h_deg=66.0, fov_v_deg=51.8, depression_deg=-90.0),
    ),
    lasers=(
        Laser("forward", depression_deg=-25.5, fan_deg=67.0),
        Laser("downward", depression_deg=-63.7, fan_deg=67.0),
    ),
    speed_mps=0.10,
    yaw_rate_dps=5.0,
    terrain_sample_s=1.0,
    image_sample_s=10.0,
    limits=TANK_LIMITS,
)
