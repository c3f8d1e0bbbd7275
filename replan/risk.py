"""A plan's risk as the vehicle can predict it: how far its hull may truly be from where the
map and its estimate put it, the clearance that keeps a mission's collision probability within
a budget, and the probability a plan's legs give.

The hull's position relative to the believed mesh errs by the navigation's error relative to
the map (:class:`replan.navigation.NavFilter`, grown along the plan from the profile's error
model and reset by each terrain fix), the control's (tracking and the current's share, a
Gauss-Markov process: :func:`replan.errors.control_error`), the way point's acceptance (uniform
in a disc of radius r: r / 2 per axis) and, vertically, the depth estimate (after the filter
of :func:`replan.navigation.filter_depth`) and the altitude keeping. Each is Gaussian and
independent; the normal to the surface is taken as the worse of the horizontal and the
vertical (a wall or a floor). A leg is one trial: it touches when the error normal to the
surface exceeds its clearance, Phi(-c / sigma); the legs of a plan are taken as independent,
which over-counts what correlated errors give (their errors are the same for neighbouring legs).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.stats import norm

from replan.errors import ErrorProfile
from replan.navigation import NavFilter, NavigationParams
from replan.planning import CLEARANCE_M

if TYPE_CHECKING:
    from replan.coverage import Criteria

__all__ = [
    "MIN_CLEARANCE_M",
    "NOMINAL_PLAN_M",
    "RISK_TRIALS",
    "PoseSigma",
    "collision_probability",
    "plan_sigma",
    "risk_clearance",
    "robust_criteria",
]

#: The least clearance kept whatever the model says: the believed mesh's own error between
#: its vertices and what the model leaves out (the ideal world keeps this, as it always has).
MIN_CLEARANCE_M = CLEARANCE_M
#: The legs a plan is taken to have when its clearance is chosen, before it exists: k is set
#: so that this many legs at the clearance together stay within the risk budget (the plans of
#: the benchmark comparison have 5-150 way points; the plan's own probability, over its own
#: legs, is computed after it is made and reported).
RISK_TRIALS = 50
#: Without terrain fixes, the navigation's error is predicted this far along a plan (metres):
#: the compare's plans are 15-170 m long.
NOMINAL_PLAN_M = 150.0
#: The rate at which the pressure sensor is read (Hz), for the depth filter's effect.
DEPTH_RATE_HZ = 2.0
#: The view distance robust criteria are tightened for (metres): the paper's D, the middle of
#: the rich candidates' 1.5-2.5 m. A face nearer moves more in the image for the same error.
ROBUST_VIEW_DISTANCE_M = 2.0


@dataclass(frozen=True)
class PoseSigma:
    """Standard deviations of the hull's true position relative to the map, metres."""

    horizontal_m: float
    vertical_m: float
    navigation_m: float

    @property
    def normal_m(self) -> float:
        """Normal to the surface: the worse of the two (a wall or a floor)."""
        return max(self.horizontal_m, self.vertical_m)


def _depth_sigma_m(prof: ErrorProfile, navigation: NavigationParams) -> float:
    """The depth estimate's white noise after the complementary filter (first order, time
    constant tau, sampled at :data:`DEPTH_RATE_HZ`: variance shrinks by dt / (2 tau))."""
    if navigation.depth_filter_s <= 0:
        return prof.depth_sigma_m
    dt = 1.0 / DEPTH_RATE_HZ
    a = np.exp(-dt / navigation.depth_filter_s)
    return float(prof.depth_sigma_m * np.sqrt((1 - a) / (1 + a)))


def pose_sigma(prof: ErrorProfile, navigation_m: float, navigation: NavigationParams) -> PoseSigma:
    """The hull's position error relative to the map, given the navigation's (per axis)."""
    horizontal = np.sqrt(
        navigation_m**2 + prof.horizontal_control_sigma_m**2 + (prof.reach_radius_m / 2.0) ** 2
    )
    vertical = np.hypot(_depth_sigma_m(prof, navigation), prof.altitude_keeping_sigma_m)
    return PoseSigma(float(horizontal), float(vertical), float(navigation_m))


def plan_sigma(
    prof: ErrorProfile,
    nav: NavFilter,
    navigation: NavigationParams,
    speed_mps: float,
) -> PoseSigma:
    """The error a plan flown from ``nav`` is predicted to reach at worst: with terrain fixes,
    what one window's travel adds to it (a fix each window); without, what
    :data:`NOMINAL_PLAN_M` of dead reckoning adds."""
    travel = speed_mps * navigation.window_s if navigation.terrain_fixes else NOMINAL_PLAN_M
    return pose_sigma(prof, nav.travelled(prof, travel).sigma_m, navigation)


def risk_clearance(risk: float, sigma_m: float, trials: int = RISK_TRIALS) -> float:
    """The clearance k sigma, k = Phi^-1(1 - risk / trials), at least :data:`MIN_CLEARANCE_M`.

    Raises
    ------
    ValueError
        A risk outside (0, 0.5).
    """
    if not (isinstance(risk, int | float) and 0.0 < risk < 0.5):
        raise ValueError(f"risk={risk!r} must be a probability in (0, 0.5)")
    k = float(norm.isf(risk / trials))
    return max(MIN_CLEARANCE_M, k * float(sigma_m))


def collision_probability(clearances_m: np.ndarray, sigma_m: float | np.ndarray) -> float:
    """1 - prod(1 - Phi(-c_i / sigma_i)): the probability that any of the legs touches, each
    leg's clearance against the error normal to the surface (0 for no legs; a leg at 0 or
    below: 1)."""
    c = np.asarray(clearances_m, np.float64)
    if c.size == 0:
        return 0.0
    s = np.broadcast_to(np.asarray(sigma_m, np.float64), c.shape)
    with np.errstate(divide="ignore"):
        p = np.where(s > 0, norm.sf(c / np.where(s > 0, s, 1.0)), (c <= 0).astype(float))
    return float(-np.expm1(np.sum(np.log1p(-np.minimum(p, 1.0 - 1e-16)))))


def robust_criteria(criteria: Criteria, sigma: PoseSigma, prof: ErrorProfile) -> Criteria:
    """The criteria a view is planned with so that a face it is meant for stays covered when
    the view is flown one standard deviation off: [b]'s reach shortened by sigma, [c]'s
    tangents narrowed by what sigma moves a face at :data:`ROBUST_VIEW_DISTANCE_M` in the image
    and, across it, by the way point's heading tolerance (uniform: its sd tol / sqrt 3); each
    tangent keeps at least half its width. Unchanged where nothing errs (the ideal world)."""
    shift = sigma.normal_m / ROBUST_VIEW_DISTANCE_M
    yaw = float(np.tan(np.deg2rad(prof.reach_yaw_deg) / np.sqrt(3.0)))
    if shift == 0 and yaw == 0:
        return criteria
    return dataclasses.replace(
        criteria,
        d_max_m=max(criteria.d_max_m - sigma.normal_m, criteria.d_max_m / 2),
        h_max=max(criteria.h_max - shift, criteria.h_max / 2),
        v_max=max(criteria.v_max - shift - yaw, criteria.v_max / 2),
    )
