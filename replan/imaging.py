"""Criterion [a] from physics: whether an image shows a face well enough, given the strobe's
light, the water's attenuation and the vehicle's motion during the exposure.

The paper's criterion [a] is "the image is shot in a normal way" (section III-B). Besides the
flat random failure of a whole image (``Image.ok``, drawn in the flight simulation), this module
says why one face in one image may fail: it is too dark or too blurred. The test is applied per
(image, face) pair by the coverage evaluator (:mod:`replan.coverage`) when
``Criteria.imaging`` is set.

The model
---------
With r the range from the camera to the face centre (m), theta the angle of incidence of the
strobe's light on the face (between the face normal and the eye vector; the strobe is taken at
the camera), (c_x, c_y, c_z) the face centre in the camera frame, v the vehicle's speed (m/s)
and omega its yaw rate (rad/s) while the image is exposed, a face passes [a] when all of

1. **exposure (guide-number law with attenuation)**::

       GN / N >= r * exp(c * r) / sqrt(cos theta)

   GN the strobe's guide number (m), N the lens f-number, c the water's beam attenuation
   coefficient (1/m). Derivation: a strobe of intensity I lights a Lambertian face at range r
   with irradiance I cos(theta) exp(-c r) / r^2; the face's radiance reaches the camera times
   exp(-c r) again (light goes camera -> face -> camera, 2 r in all), and the image irradiance
   of a resolved surface is otherwise independent of r and goes as 1 / N^2. The guide number is
   defined by correct exposure at r = GN / N in clear air at normal incidence (I ~ GN^2), so
   exposure is at least correct when GN^2 cos(theta) exp(-2 c r) / (N^2 r^2) >= 1, which is
   the inequality above. Nearer faces are brighter, as the paper observes (section VIII). A
   face over-exposed (r << GN / N) still passes: the camera's gain and the strobe's power
   setting are taken to absorb it (assumption). cos theta <= 0 (lit from behind) never passes.

2. **inside the strobe's beam**: |c_y / c_x| < tan(beam_h / 2) and |c_z / c_x| < tan(beam_v / 2),
   the beam uniform inside and dark outside (assumption), aimed along the optical axis.

3. **motion blur**::

       blur_px = exposure_s * (v / r + omega) / ifov <= blur_max_px,   ifov = fov_h / pixels_h

   v / r is the angular rate of the line of sight when the motion is across it and omega the
   rate at which a turn pans the view; both are worst cases (a turn of the downward camera
   rotates its image about the centre, which blurs less), so the blur is an upper bound.

Where the magnitudes come from
------------------------------
- ``guide_number_m = 12`` and the beam of 80 x 90 deg in water: Tri-TON's flash (paper,
  Table I / Fig. 5). Taken as the horizontal x vertical spread in the order the table gives
  the cameras' views (assumption), and as a guide number in metres at ISO 100 with no loss at
  the strobe's port (assumption). Each camera is taken to have its own strobe, aimed with it:
  one strobe aimed down could not light the forward camera's view, which the paper covers.
- ``f_number = 2.8``: **assumption**. The paper gives neither the Lumenera Lu165's lens nor its
  gain; f/2.8 is a common aperture of machine-vision lenses, and the result is sensitive to it
  (the lit range scales with GN / N).
- ``attenuation_per_m``: beam attenuation c = a + b at green wavelengths (the laser's 532 nm
  and the middle of a xenon strobe's useful spectrum under water; one wavelength stands for the
  whole spectrum, an assumption). Using the beam c for the light's whole path over-estimates the
  loss, since light scattered forward still lights the face: the model errs towards dark.

  * clear tank, 0.05 /m: pure water, a(530 nm) ~ 0.045 /m (Pope & Fry 1997, Appl. Opt. 36,
    8710) plus b ~ 0.002 /m (Morel 1974, as tabulated in Mobley 1994, *Light and Water*),
    rounded up. The IIS basin's own value is not published; pure water is the clearest it can
    be, so this preset is an optimistic bound (**assumption**).
  * deep sea, 0.151 /m: Petzold's (1972) "clear ocean" water (Tongue of the Ocean, Bahamas),
    a = 0.114, b = 0.037 /m at about 514 nm, as tabulated by Mobley (1994, Table 3.10) and in
    the Ocean Optics Web Book ("Petzold's measurements"). Near the sea floor resuspended
    sediment can make it several times larger.
  * coastal, 0.398 /m: Petzold's "coastal ocean" (San Pedro Channel), a = 0.179, b = 0.219 /m,
    same sources.
  * turbid harbour, 2.19 /m: Petzold's "turbid harbor" (San Diego Harbor), a = 0.366,
    b = 1.824 /m, same sources.
- ``exposure_s = 1/500 s``: the strobe's flash duration, which sets the exposure when the
  strobe is the only light (at depth; in a lit tank this is an **assumption**). Full-power
  flash durations of xenon flashes are typically 1/500 to 1/1000 s (e.g. photo-facts.com,
  "Duration (flash)"); the longer end is taken, which errs towards blur.
- ``blur_max_px = 1``: **assumption**, the usual rule that a blur under one pixel does not
  degrade an image at the sensor's resolution.

At Tri-TON's 0.1 m/s and 5 deg/s a 1/500 s flash blurs by about 0.34 px at 2 m (ifov = 64.4 deg
/ 1392 px = 0.81 mrad), so blur matters only for long exposures (no strobe) or fast vehicles.
A face square to the camera is lit out to 3.58 m in the clear-tank preset (inside the paper's
d_max of 4 m), 2.81 m in the deep sea, 1.96 m in coastal water and 0.78 m in a turbid harbour;
at 60 deg incidence (cos = 0.5), 2.65, 2.18, 1.60 and 0.68 m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import lambertw

__all__ = [
    "Imaging",
    "CLEAR_TANK",
    "DEEP_SEA",
    "COASTAL",
    "TURBID_HARBOUR",
    "IMAGING_PRESETS",
    "imaging_preset",
]


@dataclass(frozen=True)
class Imaging:
    """Parameters of criterion [a] from physics (strobe, water, motion); see the module docstring.

    Defaults are Tri-TON's strobe (paper, Table I) in clear tank water; the f-number, the
    exposure and the blur bound are assumptions.

    Parameters
    ----------
    guide_number_m : float
        The strobe's guide number GN, metres (at ISO 100), > 0.
    f_number : float
        The lens aperture N, > 0.
    attenuation_per_m : float
        The water's beam attenuation coefficient c, 1/m, >= 0 (0: no loss, as in air).
    exposure_s : float
        How long the image is exposed (the flash duration when the strobe is the only light),
        seconds, > 0.
    blur_max_px : float
        Largest motion blur, pixels, of a face that still counts as covered, > 0.
    beam_h_deg, beam_v_deg : float
        Full spread of the strobe's beam in water along the image horizontal and vertical,
        degrees, each in (0, 180).
    """

    guide_number_m: float = 12.0
    f_number: float = 2.8
    attenuation_per_m: float = 0.05
    exposure_s: float = 1.0 / 500.0
    blur_max_px: float = 1.0
    beam_h_deg: float = 80.0
    beam_v_deg: float = 90.0

    def __post_init__(self) -> None:
        for label in ("guide_number_m", "f_number", "exposure_s", "blur_max_px"):
            value = getattr(self, label)
            if not (_is_number(value) and np.isfinite(value) and value > 0):
                raise ValueError(f"imaging: {label}={value!r} must be a positive finite number")
        c = self.attenuation_per_m
        if not (_is_number(c) and np.isfinite(c) and c >= 0):
            raise ValueError(
                f"imaging: attenuation_per_m={c!r} must be a finite number >= 0 (per metre)"
            )
        for label in ("beam_h_deg", "beam_v_deg"):
            value = getattr(self, label)
            if not (_is_number(value) and np.isfinite(value) and 0.0 < value < 180.0):
                raise ValueError(f"imaging: {label}={value!r} must be in (0, 180) degrees")

    @property
    def lit_ratio_m(self) -> float:
        """GN / N, metres: the range of correct exposure at normal incidence in clear air."""
        return float(self.guide_number_m / self.f_number)

    def max_lit_range_m(self, cos_incidence: float = 1.0) -> float:
        """The range r solving r exp(c r) = (GN / N) sqrt(cos_incidence): the farthest a face
        at that incidence is lit. r = W(c G) / c with W Lambert's function, G = (GN / N)
        sqrt(cos_incidence); G itself when c = 0."""
        if not (np.isfinite(cos_incidence) and 0.0 < cos_incidence <= 1.0):
            raise ValueError(f"imaging: cos_incidence={cos_incidence!r} must be in (0, 1]")
        g = self.lit_ratio_m * np.sqrt(cos_incidence)
        c = self.attenuation_per_m
        if c == 0:
            return float(g)
        return float(lambertw(c * g).real / c)

    def lit(self, range_m: np.ndarray, cos_incidence: np.ndarray) -> np.ndarray:
        """(n,) bool: correctly exposed, GN / N >= r exp(c r) / sqrt(cos theta).

        Parameters
        ----------
        range_m : (n,) float64
            Camera-to-face range r, metres, > 0.
        cos_incidence : (n,) float64
            cos theta of the strobe's light on the face; <= 0 (or NaN) is never lit.
        """
        r = np.asarray(range_m, np.float64)
        cosine = np.asarray(cos_incidence, np.float64)
        with np.errstate(invalid="ignore"):
            need = r * np.exp(self.attenuation_per_m * r)
            return (cosine > 0) & (need <= self.lit_ratio_m * np.sqrt(np.maximum(cosine, 0.0)))

    def in_beam(self, offset_h: np.ndarray, offset_v: np.ndarray) -> np.ndarray:
        """(n,) bool: inside the strobe's beam; offsets are |c_y / c_x| and |c_z / c_x|."""
        h = np.tan(np.deg2rad(self.beam_h_deg) / 2.0)
        v = np.tan(np.deg2rad(self.beam_v_deg) / 2.0)
        return (np.asarray(offset_h) < h) & (np.asarray(offset_v) < v)

    def blur_px(
        self,
        range_m: np.ndarray,
        speed_mps: np.ndarray | float,
        yaw_rate_rps: np.ndarray | float,
        ifov_rad: float,
    ) -> np.ndarray:
        """(n,) float64 motion blur, pixels: exposure_s (v / r + omega) / ifov."""
        r = np.asarray(range_m, np.float64)
        return self.exposure_s * (np.asarray(speed_mps) / r + np.asarray(yaw_rate_rps)) / ifov_rad

    def shot_normally(
        self,
        range_m: np.ndarray,
        cos_incidence: np.ndarray,
        offset_h: np.ndarray,
        offset_v: np.ndarray,
        speed_mps: np.ndarray | float,
        yaw_rate_rps: np.ndarray | float,
        ifov_rad: float,
    ) -> np.ndarray:
        """(n,) bool: criterion [a] for each (image, face) pair: lit, in the beam, and sharp.

        Parameters
        ----------
        range_m, cos_incidence : (n,) float64
            As for :meth:`lit`.
        offset_h, offset_v : (n,) float64
            |c_y / c_x| and |c_z / c_x|, as for :meth:`in_beam`.
        speed_mps, yaw_rate_rps : float or (n,) float64
            The vehicle's motion during the exposure.
        ifov_rad : float
            The camera's angle per pixel, fov_h / pixels_h, radians.
        """
        ok = self.lit(range_m, cos_incidence) & self.in_beam(offset_h, offset_v)
        ok &= self.blur_px(range_m, speed_mps, yaw_rate_rps, ifov_rad) <= self.blur_max_px
        return ok


def _is_number(value: object) -> bool:
    return isinstance(value, int | float | np.integer | np.floating) and not isinstance(
        value, bool | np.bool_
    )


#: Clear tank water (the paper's experiment); the defaults.
CLEAR_TANK = Imaging()
#: Clear deep-ocean water (Petzold's "clear ocean", c = 0.151 /m).
DEEP_SEA = Imaging(attenuation_per_m=0.151)
#: Coastal water (Petzold's "coastal ocean", c = 0.398 /m).
COASTAL = Imaging(attenuation_per_m=0.398)
#: Turbid harbour water (Petzold's "turbid harbor", c = 2.19 /m).
TURBID_HARBOUR = Imaging(attenuation_per_m=2.19)

IMAGING_PRESETS: dict[str, Imaging] = {
    "clear_tank": CLEAR_TANK,
    "deep_sea": DEEP_SEA,
    "coastal": COASTAL,
    "turbid_harbour": TURBID_HARBOUR,
}


def imaging_preset(name: str) -> Imaging:
    """The preset called ``name``; ``KeyError`` listing the known ones otherwise."""
    if name not in IMAGING_PRESETS:
        raise KeyError(f"no imaging preset {name!r}; known presets: {', '.join(IMAGING_PRESETS)}")
    return IMAGING_PRESETS[name]
