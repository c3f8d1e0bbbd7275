"""Named benchmark terrains, each deterministic for a seed (see :func:`replan.terrain.load`)."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["TankSpec", "TANK_SPEC"]


@dataclass(frozen=True)
class TankSpec:
    """The tank experiment's scene (section VI, Table III), reconstructed from the paper's text.

    Assumptions (the paper's Figs. 8 and 9, which show the targets, are not available as text):
    the floor is flat at 4.95 m depth ("vertical distance from floor 495 cm"); both targets
    are prisms whose long axis runs along y, centred on y = 0. Target 1's cross-section in the
    x-z plane is: a vertical front wall of height b = 1.00 m (facing -x), a flat top
    ``target1_top_m`` deep, a face inclined at theta = 60 deg to the floor whose slant length is
    c = 0.91 m, and a vertical back wall from the slope's foot down to the floor. Its length
    along y is a = 2.05 m. Target 2 is a box of the same length beside target 1, across a
    0.31 m gap along x.
    """

    floor_z_m: float = -4.95
    length_a_m: float = 2.05
    height_b_m: float = 1.00
    slope_c_m: float = 0.91
    slope_theta_deg: float = 60.0
    gap_m: float = 0.31
    target1_x0_m: float = 5.0
    target1_top_m: float = 0.50
    target2_depth_m: float = 0.60
    target2_height_m: float = 0.60
    tank_x_m: tuple[float, float] = (0.0, 12.0)
    tank_y_m: tuple[float, float] = (-3.4, 3.4)


TANK_SPEC = TankSpec()
