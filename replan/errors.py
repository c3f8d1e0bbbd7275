"""Named worlds: what the ranging, the cameras, the navigation and the control get wrong, and by
how much (`ErrorProfile`, :data:`PROFILES`), and the navigation estimate that drifts from the
truth over a whole mission (`NavState`).

A mission runs in one profile. The vehicle logs its laser points and images at its *estimated*
pose; it flies so that its estimate follows the commanded path, so the true path is the
estimate less the navigation error; the control adds its own error between the command and the
estimate. Coverage of the believed mesh is judged from the logged poses, ground-truth coverage
from the true ones.

Navigation error (estimate minus truth), advanced along the true motion:

- a DVL scale-factor error s and a heading error dpsi (a fixed misalignment plus the gyro's
  angle random walk) turn each true horizontal displacement dp into an estimated one
  (1 + s) R(dpsi) dp: dead reckoning whose error grows with distance travelled;
- a horizontal random walk of standard deviation ``nav_walk_m_per_sqrt_m`` times the square
  root of the distance travelled (the DVL's velocity noise integrated);
- white depth noise (a pressure sensor does not drift).

Control error (estimate minus command): each way point is reached anywhere within the
acceptance radius ``reach_radius_m`` (uniform in the disc) and within ``reach_yaw_deg`` of its
heading; along the way the estimate wanders from the command as a first-order Gauss-Markov
process, horizontally with ``tracking_sigma_m`` plus what a current of ``current_mps`` adds
(the current times the controller's response time), vertically with
``altitude_keeping_sigma_m``, both with correlation time ``control_time_constant_s``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from replan.geometry import wrap_angle, yaw_rotation
from replan.imaging import CLEAR_TANK, DEEP_SEA, Imaging

__all__ = [
    "DEFAULT_PROFILE",
    "PHYSICAL_LIMITS",
    "ErrorProfile",
    "PROFILES",
    "profile",
    "NavState",
    "control_error",
]


#: The largest value of each magnitude a vehicle or site can reach: a value past it is a typo
#: or a unit error (issue 30: ``reach_radius_m = 1e6`` took 13 GB before it was refused). Bounds
#: only: no profile's magnitudes change.
PHYSICAL_LIMITS = {
    "range_sigma_m": 1.0,
    "nav_scale_error": 0.1,
    "heading_bias_deg": 30.0,
    "heading_walk_deg_per_sqrt_h": 60.0,
    "nav_walk_m_per_sqrt_m": 1.0,
    "depth_sigma_m": 5.0,
    "reach_radius_m": 10.0,
    "reach_yaw_deg": 180.0,
    "tracking_sigma_m": 10.0,
    "altitude_keeping_sigma_m": 5.0,
    "current_mps": 5.0,
    "current_response_s": 600.0,
    "control_time_constant_s": 3600.0,
    "clearance_m": 10.0,
}


@dataclass(frozen=True)
class ErrorProfile:
    """What one world gets wrong. All magnitudes are standard deviations unless named otherwise.

    Parameters
    ----------
    name, description : str
    range_sigma_m : float
        Gaussian error along each laser ray.
    outlier_fraction : float
        Fraction in [0, 1) of laser returns replaced by backscatter short of the true hit.
    image_failure_prob : float
        The flat rate at which a whole image is disturbed (criterion [a] as a switch).
    imaging : Imaging or None
        Criterion [a] from physics (strobe, water, motion blur); None: off.
    nav_scale_error : float
        Standard deviation of the DVL's scale-factor error, drawn once per mission (fraction).
    heading_bias_deg : float
        Standard deviation of the heading estimate's fixed error, drawn once per mission.
    heading_walk_deg_per_sqrt_h : float
        Angle random walk of the heading estimate (the gyro's).
    nav_walk_m_per_sqrt_m : float
        Horizontal position random walk per square root of metres travelled.
    depth_sigma_m : float
        White noise of the depth estimate.
    reach_radius_m, reach_yaw_deg : float
        Acceptance radius and heading tolerance of a way point (uniform within them).
    tracking_sigma_m, altitude_keeping_sigma_m : float
        Horizontal and vertical control error along the way.
    current_mps : float
        Speed of a current; adds ``current_mps * current_response_s`` to the horizontal
        control error.
    current_response_s, control_time_constant_s : float
        The controller's response time to a disturbance and the correlation time of the
        control error (> 0).
    clearance_m : float
        The clearance a planner keeps between the hull and the believed mesh in this world
        (a mission's default, ``MissionConfig.clearance_m``): a margin for how far the hull
        may truly be from where the map and the estimate put it.
    """

    name: str
    description: str = ""
    range_sigma_m: float = 0.005
    outlier_fraction: float = 0.01
    image_failure_prob: float = 0.02
    imaging: Imaging | None = None
    nav_scale_error: float = 0.0
    heading_bias_deg: float = 0.0
    heading_walk_deg_per_sqrt_h: float = 0.0
    nav_walk_m_per_sqrt_m: float = 0.0
    depth_sigma_m: float = 0.0
    reach_radius_m: float = 0.0
    reach_yaw_deg: float = 0.0
    tracking_sigma_m: float = 0.0
    altitude_keeping_sigma_m: float = 0.0
    current_mps: float = 0.0
    current_response_s: float = 2.0
    control_time_constant_s: float = 20.0
    clearance_m: float = 0.3

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"an error profile needs a non-empty name; got {self.name!r}")
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name in ("name", "description", "imaging"):
                continue
            if isinstance(value, bool) or not isinstance(value, int | float | np.number):
                raise ValueError(
                    f"error profile {self.name!r}: {f.name}={value!r} must be a number"
                )
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(
                    f"error profile {self.name!r}: {f.name}={value} must be finite and >= 0"
                )
            limit = PHYSICAL_LIMITS.get(f.name)
            if limit is not None and value > limit:
                raise ValueError(
                    f"error profile {self.name!r}: {f.name}={value} is more than {limit:g}, "
                    "beyond what a vehicle or site reaches (a unit error?)"
                )
        if self.outlier_fraction >= 1:
            raise ValueError(
                f"error profile {self.name!r}: outlier_fraction={self.outlier_fraction} must be "
                f"in [0, 1)"
            )
        if self.image_failure_prob > 1:
            raise ValueError(
                f"error profile {self.name!r}: image_failure_prob={self.image_failure_prob} must "
                f"be a probability in [0, 1]"
            )
        for label in ("current_response_s", "control_time_constant_s"):
            if getattr(self, label) <= 0:
                raise ValueError(f"error profile {self.name!r}: {label} must be positive")
        if self.imaging is not None and not isinstance(self.imaging, Imaging):
            raise ValueError(
                f"error profile {self.name!r}: imaging must be an Imaging or None; "
                f"got {self.imaging!r}"
            )

    @property
    def navigates_perfectly(self) -> bool:
        """True if the estimate always equals the truth."""
        return not any(
            (
                self.nav_scale_error,
                self.heading_bias_deg,
                self.heading_walk_deg_per_sqrt_h,
                self.nav_walk_m_per_sqrt_m,
                self.depth_sigma_m,
            )
        )

    @property
    def horizontal_control_sigma_m(self) -> float:
        """Horizontal control error: tracking and the current's share, added in quadrature."""
        return float(np.hypot(self.tracking_sigma_m, self.current_mps * self.current_response_s))

    def replace(self, **changes) -> ErrorProfile:
        """A copy with some magnitudes changed, named ``<name>+<field>=<value>...`` unless a
        ``name`` is given; ``KeyError`` for a field that does not exist."""
        for key in changes:
            if key not in {f.name for f in dataclasses.fields(self)}:
                known = ", ".join(f.name for f in dataclasses.fields(self))
                raise KeyError(f"error profiles have no field {key!r}; known: {known}")
        name = changes.pop("name", None) or self.name + "".join(
            f"+{k}={v}" for k, v in changes.items()
        )
        return dataclasses.replace(self, name=name, **changes)


#: ``ideal``: the world before error profiles existed, for unit tests and for isolating planner
#: effects: perfect navigation and control, laser noise of the paper's sub-centimetre ranging
#: (section VI-A) with 1 % backscatter, and a flat 2 % of disturbed images.
IDEAL = ErrorProfile(
    name="ideal",
    description="perfect navigation and control; sub-cm ranging; flat 2 % image failures",
)

#: ``tank``: the paper's experiment in the IIS basin (section VI).
TANK = ErrorProfile(
    name="tank",
    description=(
        "the paper's tank: DVL/FOG dead reckoning over ~40 m, registration error between "
        "tracks of Table III's order, 0.1 m way-point acceptance, clear water strobe physics"
    ),
    # sub-centimetre light-section ranging (section VI-A); 1 % backscatter in clear water
    range_sigma_m=0.005,
    outlier_fraction=0.01,
    # flash misfires and transfer drops: the paper's Fig. 17-18 show no failed images; 1 %
    # (assumption) beside the physics of [a]
    image_failure_prob=0.01,
    imaging=CLEAR_TANK,
    # DVL scale factor: Teledyne RDI Workhorse Navigator datasheet, long-term accuracy
    # +-0.2 % (one sigma taken as 0.2 %)
    nav_scale_error=0.002,
    # FOG: heading misalignment after the tank's alignment, 0.5 deg (assumption); angle random
    # walk 0.0667 deg/sqrt(h) (KVH DSP-3000 datasheet, the class of FOG Tri-TON carries)
    heading_bias_deg=0.5,
    heading_walk_deg_per_sqrt_h=0.0667,
    # Table III: the gap between the targets measured 19 cm for 31 cm and slope c 97 for 91 cm:
    # the tracks disagree by ~0.1 m after ~12 m each; 0.03 m/sqrt(m) gives sigma 0.1 m at 12 m.
    # Table III's a (204 for 205 cm: routes 1 and 3, ~25 m of path apart, agree across the
    # track to ~1 cm) argues for less across the track; an isotropic walk cannot give both
    # (see results/paper_tank/table.md), so the gap's value is kept
    nav_walk_m_per_sqrt_m=0.03,
    # white depth noise of 1 cm a sample (assumption: the resolution of a pressure sensor rated
    # for Tri-TON's 800 m). It averages out over the floor's returns: Table III's floor, 492
    # for 495 cm, is an offset, which a white noise does not give
    depth_sigma_m=0.01,
    # hovering way-point acceptance in a tank (assumption; Figs. 11-13's speed and yaw
    # tracking are not readable in the text): 0.1 m and 2 deg
    reach_radius_m=0.10,
    reach_yaw_deg=2.0,
    # PID speed and altitude control in still water: a few cm (assumption, Fig. 10)
    tracking_sigma_m=0.05,
    altitude_keeping_sigma_m=0.05,
)

#: ``sea``: a hovering AUV of Tri-TON's class at a deep-sea site (vents, rough seafloor).
SEA = ErrorProfile(
    name="sea",
    description=(
        "deep-sea site: DVL/FOG drift growing with distance, 0.1 m/s current, 0.15 m "
        "altitude keeping, 0.25 m way-point acceptance, deep-sea water strobe physics"
    ),
    # light-section ranging at 2-5 m in particle-laden water: 1 cm, 3 % backscatter
    # (assumption; backscatter grows with turbidity)
    range_sigma_m=0.01,
    outlier_fraction=0.03,
    image_failure_prob=0.02,
    imaging=DEEP_SEA,
    nav_scale_error=0.002,
    # heading misalignment at sea 1 deg (assumption: no tank alignment), FOG ARW as above
    heading_bias_deg=1.0,
    heading_walk_deg_per_sqrt_h=0.0667,
    # dead-reckoning drift of DVL-aided navigation, ~0.3 % of distance travelled over ~100 m
    # (survey practice for DVL/FOG; e.g. Kinsey, Eustice & Whitcomb 2006, "A survey of
    # underwater vehicle navigation"): sigma 0.3 m at 100 m -> 0.03 m/sqrt(m)
    nav_walk_m_per_sqrt_m=0.03,
    depth_sigma_m=0.02,
    # way-point acceptance 0.25 m and 5 deg (assumption, typical of hovering AUVs in current)
    reach_radius_m=0.25,
    reach_yaw_deg=5.0,
    tracking_sigma_m=0.05,
    # terrain following over rough seafloor: 0.15 m (assumption)
    altitude_keeping_sigma_m=0.15,
    # near-bottom currents at vent sites 0.05-0.2 m/s (assumption: 0.1 m/s); the controller
    # takes ~2 s to reject it
    current_mps=0.10,
    current_response_s=2.0,
    # the hull's true position relative to the map it plans on: the walk above over the
    # 50-100 m between mapping a place and coming back to it (sigma 0.2-0.3 m; the heading and
    # scale errors are common to map and flight and largely cancel), the control error
    # (tracking and current, 0.21 m) and the acceptance radius (0.25 m): about 0.35-0.4 m
    # together, and 0.9 m is about 2.5 sigma. At 0.3 m the compare (commit b6495d4's
    # results/compare) collided in 3-5 of 5 runs for 33 of its 35 planner-terrain pairs; at 0.9 m
    # (results/compare, results/error_sources) in 0-1 of 5 on four terrains, 0-4 on vents
    clearance_m=0.9,
)

#: The named profiles.
PROFILES: dict[str, ErrorProfile] = {p.name: p for p in (IDEAL, TANK, SEA)}
#: The world a mission runs in unless it names one: what :class:`replan.mission.MissionConfig`,
#: the command line and the experiments default to.
DEFAULT_PROFILE = SEA.name


def profile(name: str | ErrorProfile) -> ErrorProfile:
    """The profile called ``name`` (or ``name`` itself if it is one); ``KeyError`` listing the
    known names otherwise."""
    if isinstance(name, ErrorProfile):
        return name
    if name not in PROFILES:
        raise KeyError(f"unknown error profile {name!r}; known: {', '.join(PROFILES)}")
    return PROFILES[name]


@dataclass(frozen=True)
class NavState:
    """The navigation estimate's error at one moment, and the mission's fixed error draws.

    Attributes
    ----------
    time_s : float
    position_xy : (2,) true horizontal position then (where the next displacement starts)
    error : (4,) estimate minus truth: x, y, z, yaw
    scale, heading_bias_rad : float
        This mission's DVL scale-factor error and heading misalignment.
    heading_walk_rad : float
        The heading random walk's value then.
    """

    time_s: float
    position_xy: tuple[float, float]
    error: tuple[float, float, float, float]
    scale: float
    heading_bias_rad: float
    heading_walk_rad: float = 0.0

    @classmethod
    def start(
        cls, prof: ErrorProfile, rng: np.random.Generator, time_s: float, pose: np.ndarray
    ) -> NavState:
        """The estimate at the start of a mission: right, with this mission's fixed errors."""
        scale = float(rng.normal(0.0, prof.nav_scale_error)) if prof.nav_scale_error else 0.0
        bias = np.deg2rad(prof.heading_bias_deg)
        bias = float(rng.normal(0.0, bias)) if bias else 0.0
        return cls(float(time_s), (float(pose[0]), float(pose[1])), (0, 0, 0, bias), scale, bias)

    def advance(
        self, prof: ErrorProfile, rng: np.random.Generator, time_s: np.ndarray, xy: np.ndarray
    ) -> tuple[np.ndarray, NavState]:
        """The error at each of the given times, for a vehicle truly at ``xy`` then.

        Parameters
        ----------
        time_s : (m,) float64, increasing, none before this state's time
        xy : (m, 2) float64

        Returns
        -------
        error : (m, 4) float64
            Estimate minus truth.
        state : NavState
            The state at the last time (to continue from in the next phase).
        """
        t = np.asarray(time_s, np.float64)
        p = np.asarray(xy, np.float64).reshape(-1, 2)
        m = t.shape[0]
        if m == 0:
            return np.zeros((0, 4)), self
        if np.any(np.diff(t) < 0) or t[0] < self.time_s - 1e-9:
            raise ValueError("navigation times must increase from the state's time")
        dt = np.diff(np.r_[self.time_s, t])
        disp = np.diff(np.vstack([self.position_xy, p]), axis=0)
        dist = np.hypot(disp[:, 0], disp[:, 1])
        walk_sd = np.deg2rad(prof.heading_walk_deg_per_sqrt_h) * np.sqrt(dt / 3600.0)
        heading_walk = self.heading_walk_rad + np.cumsum(rng.normal(0.0, 1.0, m) * walk_sd)
        dpsi = self.heading_bias_rad + heading_walk
        est_disp = (1.0 + self.scale) * np.einsum("nij,nj->ni", yaw_rotation(dpsi)[:, :2, :2], disp)
        noise = rng.normal(0.0, 1.0, (m, 2)) * (prof.nav_walk_m_per_sqrt_m * np.sqrt(dist))[:, None]
        err_xy = np.asarray(self.error[:2]) + np.cumsum(est_disp - disp + noise, axis=0)
        err_z = rng.normal(0.0, prof.depth_sigma_m, m) if prof.depth_sigma_m else np.zeros(m)
        error = np.column_stack([err_xy, err_z, wrap_angle(dpsi)])
        state = dataclasses.replace(
            self,
            time_s=float(t[-1]),
            position_xy=(float(p[-1, 0]), float(p[-1, 1])),
            error=tuple(float(v) for v in error[-1]),
            heading_walk_rad=float(heading_walk[-1]),
        )
        return error, state


def control_error(prof: ErrorProfile, rng: np.random.Generator, time_s: np.ndarray) -> np.ndarray:
    """(m, 3) float64: the control's error (estimate minus command) along the way, x, y, z: a
    first-order Gauss-Markov process, stationary from the first time, at the given times."""
    t = np.asarray(time_s, np.float64)
    out = np.zeros((t.shape[0], 3))
    sd = np.array([prof.horizontal_control_sigma_m] * 2 + [prof.altitude_keeping_sigma_m])
    if t.shape[0] == 0 or not sd.any():
        return out
    tau = prof.control_time_constant_s
    rho = np.exp(-np.diff(t) / tau)
    shocks = rng.normal(0.0, 1.0, (t.shape[0], 3)) * sd
    out[0] = shocks[0]
    for i in range(1, t.shape[0]):
        out[i] = rho[i - 1] * out[i - 1] + np.sqrt(1.0 - rho[i - 1] ** 2) * shocks[i]
    return out
