"""The cost of a plan, the same for every planner: length + W * turning, and its duration.

The vehicle hovers (section II): it translates in surge, sway and heave without facing its
direction of travel, and turns on the spot. Moving from way point i to j costs the length of
the transit polyline (a_ij) plus W times the heading change at j, |wrap(yaw_j - yaw_i)| (b_ij,
"the angle the AUV turns at w_j"); the first leg turns from the start pose's yaw.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from replan.geometry import wrap_angle
from replan.planning import Plan
from replan.vehicle import Vehicle

__all__ = ["PlanCost", "plan_cost", "leg_lengths", "turn_angles", "pairwise_cost", "cross_cost"]


@dataclass(frozen=True)
class PlanCost:
    """Cost of a plan.

    Attributes
    ----------
    length_m : float
        Translation along the transit polylines.
    turn_rad : float
        Total heading change.
    cost : float
        length_m + W * turn_rad, metres.
    duration_s : float
        length / speed + turning / yaw rate (nan if no vehicle was given).
    """

    length_m: float
    turn_rad: float
    cost: float
    duration_s: float


def leg_lengths(plan: Plan) -> np.ndarray:
    """(n,) float64: length of each transit leg along its polyline, metres."""
    return np.array([np.linalg.norm(np.diff(leg, axis=0), axis=1).sum() for leg in plan.legs])


def turn_angles(plan: Plan) -> np.ndarray:
    """(n,) float64: the heading change at each way point, radians in [0, pi]."""
    yaws = np.concatenate([[plan.start[3]], plan.poses[:, 3]])
    return np.abs(wrap_angle(np.diff(yaws)))


def plan_cost(plan: Plan, W: float, vehicle: Vehicle | None = None) -> PlanCost:  # noqa: N803
    """Length, turning, cost = length + W * turning, and duration of a plan.

    Parameters
    ----------
    plan : Plan
    W : float
        Turning weight, metres per radian (>= 0).
    vehicle : Vehicle, optional
        Gives the duration from its speed and yaw rate.
    """
    if not (np.isfinite(W) and W >= 0):
        raise ValueError(f"W must be finite and >= 0; got {W}")
    length = float(leg_lengths(plan).sum())
    turn = float(turn_angles(plan).sum())
    duration = float("nan")
    if vehicle is not None:
        duration = length / vehicle.speed_mps + turn / vehicle.yaw_rate_rps
    return PlanCost(length_m=length, turn_rad=turn, cost=length + W * turn, duration_s=duration)


def pairwise_cost(
    poses: np.ndarray,
    W: float,
    distances_m: np.ndarray | None = None,  # noqa: N803
) -> np.ndarray:
    """The paper's c_ij = a_ij + W b_ij between poses, for ordering.

    Parameters
    ----------
    poses : (n, 4) float64
    W : float
    distances_m : (n, n) float64, optional
        Transit lengths a_ij if not straight lines (e.g. collision-free paths).

    Returns
    -------
    (n, n) float64 with a zero diagonal.
    """
    poses = np.asarray(poses, np.float64)
    if distances_m is None:
        c = cross_cost(poses, poses, W)
    else:
        c = distances_m + W * np.abs(wrap_angle(poses[None, :, 3] - poses[:, None, 3]))
    np.fill_diagonal(c, 0.0)
    return c


def cross_cost(a: np.ndarray, b: np.ndarray, W: float) -> np.ndarray:  # noqa: N803
    """(n, m) float64: c_ij = straight distance + W |wrap(yaw_j - yaw_i)| from each pose of
    ``a`` (n, 4) to each of ``b`` (m, 4); symmetric in the hovering model."""
    a, b = np.asarray(a, np.float64).reshape(-1, 4), np.asarray(b, np.float64).reshape(-1, 4)
    # the norm written out, coordinate by coordinate: np.linalg.norm's sum in its order (the
    # same numbers, bit for bit) without its (n, m, 3) temporaries, 2-3x faster
    distance = np.zeros((a.shape[0], b.shape[0]))
    for k in range(3):
        step = a[:, k, None] - b[None, :, k]
        distance += step * step
    np.sqrt(distance, out=distance)
    return distance + W * np.abs(wrap_angle(b[None, :, 3] - a[:, None, 3]))
