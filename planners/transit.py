"""Transit between way points: straight legs and their clearance to the believed mesh.

The collision-free planner with OMPL lives in :mod:`planners.ompl_transit`; this module needs
no motion-planning library.
"""

from __future__ import annotations

import numpy as np

from replan.clearance import ClearanceField
from replan.mesh import Mesh

__all__ = ["straight_legs", "legs_clearance"]


def straight_legs(start: np.ndarray, positions: np.ndarray) -> tuple[np.ndarray, ...]:
    """One two-point leg from each position to the next, the first from ``start``.

    Parameters
    ----------
    start : (3,) or (4,) float64
    positions : (n, 3) float64

    Returns
    -------
    n arrays of shape (2, 3).
    """
    pts = np.vstack([np.asarray(start, np.float64)[:3], np.asarray(positions, np.float64)[:, :3]])
    return tuple(np.stack([a, b]) for a, b in zip(pts[:-1], pts[1:], strict=True))


def legs_clearance(mesh: Mesh, legs: tuple[np.ndarray, ...], step_m: float) -> np.ndarray:
    """(n,) float64: the smallest clearance to ``mesh`` along each leg, sampled every ``step_m``
    (capped at 1 m: a leg that never comes within 1 m reports 1)."""
    if not legs:
        return np.zeros(0)
    field = ClearanceField(mesh, cap_m=1.0)
    a = np.vstack([leg[:-1] for leg in legs])
    b = np.vstack([leg[1:] for leg in legs])
    owner = np.repeat(np.arange(len(legs)), [len(leg) - 1 for leg in legs])
    seg = field.segment_clearance(a, b, step_m)
    out = np.full(len(legs), np.inf)
    np.minimum.at(out, owner, seg)
    return out
