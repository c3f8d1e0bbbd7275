"""The one motion model of a hovering vehicle (section II), shared by the flight simulation and
the cost of a plan.

From each commanded pose the vehicle translates in a straight line to the next at
``vehicle.speed_mps`` holding its heading (surge, sway and heave combined: a hovering AUV does
not face its direction of travel), then pivots on the spot to the next pose's yaw at
``vehicle.yaw_rate_dps`` by the shorter way. A leg of length a followed by a turn b takes
a / speed + b / yaw rate: exactly the duration :func:`replan.cost.plan_cost` reports, and the
paper's cost a + W b with W = speed / yaw rate is that duration in metres of surge.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from replan.geometry import as_poses, wrap_angle

__all__ = ["Motion", "hover_motion"]


@dataclass(frozen=True, eq=False)
class Motion:
    """A piecewise-linear pose timeline: segments that either translate or turn.

    Attributes
    ----------
    t0_s, t1_s : (k,) float64
        Start and end time of each segment.
    p0, p1 : (k, 3) float64
        Position at its start and end (equal for a turn).
    yaw0, dyaw : (k,) float64
        Heading at its start and the signed turn during it (0 for a translation).
    step : (k,) int64
        Index of the commanded pose the segment moves towards (1 for the first pose's leg).
    arrive_s : (n,) float64
        When each commanded pose was reached and turned to (``arrive_s[0]`` is the start).
    """

    t0_s: np.ndarray
    t1_s: np.ndarray
    p0: np.ndarray
    p1: np.ndarray
    yaw0: np.ndarray
    dyaw: np.ndarray
    step: np.ndarray
    arrive_s: np.ndarray

    @property
    def start_s(self) -> float:
        return float(self.arrive_s[0])

    @property
    def end_s(self) -> float:
        return float(self.arrive_s[-1])

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s

    def poses_at(self, time_s: np.ndarray) -> np.ndarray:
        """(m, 4) float64: x, y, z, yaw at the given times (clamped to the timeline)."""
        i, frac = self._locate(time_s)
        pos = self.p0[i] + frac[:, None] * (self.p1[i] - self.p0[i])
        yaw = wrap_angle(self.yaw0[i] + frac * self.dyaw[i])
        return np.column_stack([pos, yaw])

    def rates_at(self, time_s: np.ndarray) -> np.ndarray:
        """(m, 2) float64: speed (m/s) and turning rate (rad/s) at the given times."""
        i, _ = self._locate(time_s)
        span = np.maximum(self.t1_s[i] - self.t0_s[i], 1e-12)
        moving = (self.t1_s[i] > self.t0_s[i]).astype(np.float64)
        speed = np.linalg.norm(self.p1[i] - self.p0[i], axis=1) / span * moving
        return np.column_stack([speed, np.abs(self.dyaw[i]) / span * moving])

    def steps_at(self, time_s: np.ndarray) -> np.ndarray:
        """(m,) int64: the commanded pose the vehicle is heading for at each time."""
        return self.step[self._locate(time_s)[0]]

    def _locate(self, time_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.clip(np.atleast_1d(np.asarray(time_s, np.float64)), self.t0_s[0], self.t1_s[-1])
        i = np.clip(np.searchsorted(self.t0_s, t, side="right") - 1, 0, len(self.t0_s) - 1)
        span = self.t1_s[i] - self.t0_s[i]
        with np.errstate(invalid="ignore", divide="ignore"):
            frac = np.where(span > 0, (t - self.t0_s[i]) / np.where(span > 0, span, 1.0), 1.0)
        return i, np.clip(frac, 0.0, 1.0)


def hover_motion(
    poses: np.ndarray, speed_mps: float, yaw_rate_rps: float, t0_s: float = 0.0
) -> Motion:
    """The timeline of flying through ``poses`` (the first is the start) as the module says.

    Parameters
    ----------
    poses : (n, 4) float64
        x, y, z, yaw; n >= 1.
    speed_mps, yaw_rate_rps : float
        Translation speed and pivot-turn rate (> 0).
    t0_s : float
        Time at the first pose.

    Returns
    -------
    Motion
    """
    p = as_poses(poses, name="commanded poses")
    if p.shape[0] == 0:
        raise ValueError("commanded poses is empty; give at least the start pose")
    for label, value in (("speed_mps", speed_mps), ("yaw_rate_rps", yaw_rate_rps)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{label}={value} must be positive")
    if not np.isfinite(t0_s):
        raise ValueError(f"t0_s={t0_s} must be finite")
    n = p.shape[0]
    dist = np.linalg.norm(np.diff(p[:, :3], axis=0), axis=1)
    turn = wrap_angle(np.diff(p[:, 3]))
    # segments interleaved: translate to pose i, then turn at it (either may have zero length)
    dur = np.column_stack([dist / speed_mps, np.abs(turn) / yaw_rate_rps]).ravel()
    ends = t0_s + np.cumsum(dur)
    starts = np.r_[t0_s, ends[:-1]]
    src, dst = p[:-1, :3], p[1:, :3]
    p0 = np.stack([src, dst], axis=1).reshape(-1, 3)
    p1 = np.stack([dst, dst], axis=1).reshape(-1, 3)
    yaw0 = np.repeat(p[:-1, 3], 2)
    dyaw = np.column_stack([np.zeros(n - 1), turn]).ravel()
    step = np.repeat(np.arange(1, n), 2)
    keep = dur > 0
    if n == 1 or not keep.any():  # nothing to do: one zero-length segment at the start
        z = np.zeros(1)
        return Motion(
            np.array([t0_s]),
            np.array([t0_s]),
            p[:1, :3],
            p[:1, :3],
            p[:1, 3],
            z,
            np.ones(1, np.int64),
            np.full(n, float(t0_s)),
        )
    arrive = np.r_[t0_s, ends[1::2]]
    return Motion(
        starts[keep],
        ends[keep],
        p0[keep],
        p1[keep],
        yaw0[keep],
        dyaw[keep],
        step[keep].astype(np.int64),
        arrive,
    )
