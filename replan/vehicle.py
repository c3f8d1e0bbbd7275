"""The vehicle: cameras, sheet lasers, speeds, hull and altitude window; Tri-TON's values.

What is the vehicle's stays here; where it may go at a site (:class:`Limits`) joins the site's
area (a terrain's ``bounds_xy_m``, or the extent of a survey's data) to the vehicle's altitude
window, with :meth:`Limits.of`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Camera", "Laser", "Hull", "Limits", "Vehicle", "TRI_TON", "TRI_TON_HULL", "TANK_LIMITS"]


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
    pixels_h, pixels_v : int
        Image width and height, pixels, positive integers; Tri-TON's Lumenera Lu165 records
        1392 x 1040 (paper, Fig. 5). Used by the motion-blur test of :mod:`replan.imaging`.
    """

    name: str
    fov_h_deg: float
    fov_v_deg: float
    depression_deg: float
    pixels_h: int = 1392
    pixels_v: int = 1040

    def __post_init__(self) -> None:
        if not self.name:
            raise ValueError("a camera needs a non-empty name")
        for label in ("pixels_h", "pixels_v"):
            value = getattr(self, label)
            integer = isinstance(value, int | np.integer) and not isinstance(value, bool)
            if not (integer and value > 0):
                raise ValueError(
                    f"camera {self.name!r}: {label}={value!r} must be a positive integer"
                )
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

    @property
    def ifov_rad(self) -> float:
        """Angle seen by one pixel along the image horizontal, fov_h / pixels_h, radians."""
        return float(np.deg2rad(self.fov_h_deg) / self.pixels_h)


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
class Hull:
    """The vehicle's body as a box, turning with its yaw (roll and pitch are held level).

    Every clearance in the toolkit is the distance from this box, not from the reference point
    (where the cameras and lasers are); a flight whose box touches the true terrain collides.

    Parameters
    ----------
    length_m, width_m, height_m : float
        Extent along body x (forward), body y (left) and z (up), metres, each > 0.
    centre_offset_m : (3,) float
        Where the box's centre lies relative to the reference point, in the body frame.
    """

    length_m: float = 1.4
    width_m: float = 0.6
    height_m: float = 0.75
    centre_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for label in ("length_m", "width_m", "height_m"):
            value = getattr(self, label)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"hull: {label}={value} must be positive and finite")
        offset = tuple(float(v) for v in self.centre_offset_m)
        if len(offset) != 3 or not np.isfinite(offset).all():
            raise ValueError(
                f"hull: centre_offset_m={self.centre_offset_m} must be 3 finite numbers"
            )
        object.__setattr__(self, "centre_offset_m", offset)

    @property
    def half_extents_m(self) -> np.ndarray:
        """(3,) float64: half length, half width, half height."""
        return 0.5 * np.array([self.length_m, self.width_m, self.height_m])

    @property
    def reach_m(self) -> float:
        """Largest distance from the reference point to a point of the hull."""
        corners = np.abs(self.centre_offset_m) + self.half_extents_m
        return float(np.linalg.norm(corners))

    @property
    def turn_radius_m(self) -> float:
        """Largest horizontal distance from the reference point to the hull: the radius of the
        cylinder the hull sweeps in a pivot turn."""
        corners = np.abs(self.centre_offset_m[:2]) + self.half_extents_m[:2]
        return float(np.hypot(*corners))

    @property
    def below_m(self) -> float:
        """How far the hull reaches below the reference point."""
        return float(self.half_extents_m[2] - self.centre_offset_m[2])


#: Tri-TON's body (Table I): 1.4 m long, 0.75 m high, 0.6 m wide, centred on its reference point
#: (the paper gives no sensor positions; cameras and lasers are taken at the hull's centre).
TRI_TON_HULL = Hull(length_m=1.4, width_m=0.6, height_m=0.75)


@dataclass(frozen=True)
class Limits:
    """Where the vehicle may be at one site: a horizontal box (the site's area) and an altitude
    window above the terrain (the vehicle's). :meth:`of` builds them from a site and a vehicle.
    """

    x_min_m: float
    x_max_m: float
    y_min_m: float
    y_max_m: float
    altitude_min_m: float
    altitude_max_m: float

    @classmethod
    def of(cls, bounds_xy_m, vehicle: Vehicle) -> Limits:
        """The site's area ``bounds_xy_m`` (x_min, x_max, y_min, y_max) with ``vehicle``'s
        altitude window.

        Raises
        ------
        ValueError
            If the area is not four finite numbers with min < max, or is narrower than the
            circle the vehicle's hull sweeps in a pivot turn.
        """
        b = np.asarray(bounds_xy_m, np.float64).reshape(-1)
        if b.shape != (4,) or not np.isfinite(b).all() or not (b[0] < b[1] and b[2] < b[3]):
            raise ValueError(
                f"a site's area must be (x_min, x_max, y_min, y_max) with min < max; "
                f"got {bounds_xy_m}"
            )
        span = float(min(b[1] - b[0], b[3] - b[2]))
        if 2 * vehicle.hull.turn_radius_m > span:
            raise ValueError(
                f"vehicle {vehicle.name!r}: its hull turns in a circle "
                f"{2 * vehicle.hull.turn_radius_m:.2f} m across, wider than the site's area "
                f"({span:.2f} m across)"
            )
        return cls(*(float(v) for v in b), vehicle.altitude_min_m, vehicle.altitude_max_m)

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

    def _checks(self, poses: np.ndarray, altitude_m: np.ndarray, floor: bool = True):
        """(name, (n,) bool broken, value per pose, bound) for each limit; the one rule for
        where a pose may be (within 1e-9 m). ``poses`` (n, 4) or positions (n, 3)."""
        p = np.asarray(poses, np.float64)
        if p.ndim != 2 or p.shape[1] not in (3, 4) or not np.isfinite(p).all():
            raise ValueError(f"poses must be finite, of shape (n, 3) or (n, 4); got {p.shape}")
        alt = np.asarray(altitude_m, np.float64).reshape(-1)
        if alt.shape != (p.shape[0],):
            raise ValueError(f"altitude_m must have one value per pose; got shape {alt.shape}")
        tol = 1e-9
        with np.errstate(invalid="ignore"):
            checks = [
                ("x", "<", p[:, 0] < self.x_min_m - tol, p[:, 0], "x_min_m", self.x_min_m),
                ("x", ">", p[:, 0] > self.x_max_m + tol, p[:, 0], "x_max_m", self.x_max_m),
                ("y", "<", p[:, 1] < self.y_min_m - tol, p[:, 1], "y_min_m", self.y_min_m),
                ("y", ">", p[:, 1] > self.y_max_m + tol, p[:, 1], "y_max_m", self.y_max_m),
                (
                    "altitude",
                    ">",
                    ~(alt <= self.altitude_max_m + tol),
                    alt,
                    "altitude_max_m",
                    self.altitude_max_m,
                ),
            ]
            if floor:
                low = alt < self.altitude_min_m - tol
                checks.append(("altitude", "<", low, alt, "altitude_min_m", self.altitude_min_m))
        return checks

    def admits(self, poses: np.ndarray, altitude_m: np.ndarray, floor: bool = True) -> np.ndarray:
        """(n,) bool: each pose inside the horizontal box with its altitude (straight down to the
        surface beneath, :meth:`replan.mesh.Mesh.below`; inf or NaN where there is none) inside
        the window; ``floor=False`` keeps only the window's ceiling. The one rule for where the
        vehicle may be; :meth:`violations` describes the poses it rejects."""
        checks = self._checks(poses, altitude_m, floor)
        broken = np.zeros(np.shape(poses)[0], bool)
        for check in checks:
            broken |= check[2]
        return ~broken

    def violations(self, poses: np.ndarray, altitude_m: np.ndarray) -> list[str]:
        """Describe each pose that breaks a limit, e.g. ``"way point 3: x=12.4 > x_max_m=12"``.

        Parameters
        ----------
        poses : (n, 4) float64
        altitude_m : (n,) float64
            Height of each pose above the terrain beneath it; inf where nothing lies beneath
            (too high).
        """
        checks = self._checks(poses, altitude_m)
        out: list[str] = []
        for i in range(np.shape(poses)[0]):
            for what, sign, broken, value, bound_name, bound in checks:
                if broken[i]:
                    out.append(f"way point {i}: {what}={value[i]:.3f} {sign} {bound_name}={bound}")
        return out


#: The tank experiment's limits (section VI-B): x 0-12 m, y -3.4-3.4 m, altitude 1.0-3.5 m.
TANK_LIMITS = Limits(0.0, 12.0, -3.4, 3.4, 1.0, 3.5)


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
    altitude_min_m, altitude_max_m : float
        The altitude window the vehicle keeps above the terrain, metres (0 <= min < max).
    hull : Hull
        The body whose distance to the terrain every clearance measures.
    """

    name: str
    cameras: tuple[Camera, ...]
    lasers: tuple[Laser, ...]
    speed_mps: float = 0.10
    yaw_rate_dps: float = 5.0
    terrain_sample_s: float = 1.0
    image_sample_s: float = 10.0
    altitude_min_m: float = 1.0
    altitude_max_m: float = 3.5
    hull: Hull = TRI_TON_HULL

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
        if not isinstance(self.hull, Hull):
            raise ValueError(f"vehicle {self.name!r}: hull must be a Hull; got {self.hull!r}")
        lo, hi = self.altitude_min_m, self.altitude_max_m
        if not (np.isfinite([lo, hi]).all() and 0.0 <= lo < hi):
            raise ValueError(
                f"vehicle {self.name!r}: altitude window altitude_min_m={lo}, "
                f"altitude_max_m={hi} must be finite with 0 <= min < max"
            )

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
    altitude_min_m=1.0,
    altitude_max_m=3.5,
    hull=TRI_TON_HULL,
)
