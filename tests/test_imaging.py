"""Tests of criterion [a] from physics (replan.imaging) and of the cameras' pixel counts:
hand-computed values, thresholds just inside and outside, presets, and bad parameters."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from replan.coverage import Criteria
from replan.imaging import (
    CLEAR_TANK,
    COASTAL,
    DEEP_SEA,
    IMAGING_PRESETS,
    TURBID_HARBOUR,
    Imaging,
    imaging_preset,
)
from replan.vehicle import TRI_TON, Camera


def test_defaults_are_tri_tons_strobe_in_clear_tank_water():
    im = Imaging()
    assert im == CLEAR_TANK
    assert (im.guide_number_m, im.beam_h_deg, im.beam_v_deg) == (12.0, 80.0, 90.0)
    assert (im.f_number, im.attenuation_per_m, im.exposure_s, im.blur_max_px) == (
        2.8,
        0.05,
        0.002,
        1.0,
    )
    assert im.lit_ratio_m == pytest.approx(12.0 / 2.8)


def test_presets_differ_only_in_attenuation_and_are_ordered_by_it():
    waters = [CLEAR_TANK, DEEP_SEA, COASTAL, TURBID_HARBOUR]
    assert [w.attenuation_per_m for w in waters] == [0.05, 0.151, 0.398, 2.19]
    assert list(IMAGING_PRESETS.values()) == waters
    for w in waters:
        assert dataclasses.replace(w, attenuation_per_m=0.05) == CLEAR_TANK
    reach = [w.max_lit_range_m() for w in waters]
    assert reach == sorted(reach, reverse=True)
    assert imaging_preset("coastal") is COASTAL


def test_unknown_preset_is_a_key_error_listing_the_known_ones():
    with pytest.raises(KeyError, match="'murky'.*clear_tank, deep_sea, coastal, turbid_harbour"):
        imaging_preset("murky")


@pytest.mark.parametrize(
    ("attenuation_per_m", "cos_incidence"), [(0.05, 1.0), (0.398, 0.5), (2.19, 0.1), (0.0, 0.7)]
)
def test_max_lit_range_solves_the_exposure_law_at_equality(attenuation_per_m, cos_incidence):
    im = Imaging(attenuation_per_m=attenuation_per_m)
    r = im.max_lit_range_m(cos_incidence)
    assert r * math.exp(attenuation_per_m * r) == pytest.approx(
        12.0 / 2.8 * math.sqrt(cos_incidence), rel=1e-12
    )
    # and lit() agrees on either side of it
    assert im.lit(
        np.array([r * (1 - 1e-6), r * (1 + 1e-6)]), np.full(2, cos_incidence)
    ).tolist() == [
        True,
        False,
    ]


def test_without_attenuation_the_guide_number_law_is_the_one_in_air():
    # GN = distance x f-number: at f/4 a GN 12 strobe exposes correctly at 3 m
    im = Imaging(f_number=4.0, attenuation_per_m=0.0)
    assert im.max_lit_range_m() == 3.0
    assert im.lit(np.array([2.999, 3.0, 3.001]), np.ones(3)).tolist() == [True, True, False]


def test_a_face_lit_edge_on_or_from_behind_is_dark():
    im = Imaging(guide_number_m=1e6)
    cosine = np.array([1.0, 1e-6, 0.0, -0.5, np.nan])
    assert im.lit(np.full(5, 1.0), cosine).tolist() == [True, True, False, False, False]


def test_strobe_beam_edges():
    # 80 x 90 deg: tan 40 deg = 0.8391 across, tan 45 deg = 1 along the image vertical
    im = Imaging()
    h = np.array([0.8390, 0.8392, 0.0, 0.0])
    v = np.array([0.0, 0.0, 0.9999, 1.0001])
    assert im.in_beam(h, v).tolist() == [True, False, True, False]


def test_blur_on_a_hand_computed_case():
    # 1/100 s, 0.2 m/s at 2 m and 0.05 rad/s, 1 mrad per pixel: 0.01 (0.1 + 0.05) / 1e-3 = 1.5
    im = Imaging(exposure_s=0.01)
    assert im.blur_px(np.array([2.0]), 0.2, 0.05, 1e-3)[0] == pytest.approx(1.5, rel=1e-12)
    # Tri-TON at 0.1 m/s and 5 deg/s with the default 1/500 s flash, at 2 m: about 1/3 pixel
    blur = CLEAR_TANK.blur_px(np.array([2.0]), 0.1, np.deg2rad(5.0), TRI_TON.cameras[0].ifov_rad)
    assert blur[0] == pytest.approx(0.340, abs=1e-3)


def test_shot_normally_needs_light_beam_and_sharpness_together():
    im = Imaging(exposure_s=0.01)
    r, cosine = np.full(4, 2.0), np.array([1.0, 1.0, 1.0, 0.05])
    h, v = np.array([0.1, 0.9, 0.1, 0.1]), np.zeros(4)
    speed = np.array([0.0, 0.0, 0.5, 0.0])
    assert im.shot_normally(r, cosine, h, v, speed, 0.0, 1e-3).tolist() == [
        True,
        False,  # outside the beam
        False,  # blurred: 0.01 x 0.25 / 1e-3 = 2.5 px
        False,  # dark: 2 exp(0.1) / sqrt(0.05) = 9.9 m > 4.29 m
    ]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"guide_number_m": 0.0}, "guide_number_m=0.0 must be a positive finite number"),
        ({"guide_number_m": "12"}, "guide_number_m='12' must be a positive"),
        ({"f_number": -2.8}, "f_number=-2.8 must be a positive"),
        ({"f_number": True}, "f_number=True must be a positive"),
        ({"attenuation_per_m": -0.1}, r"attenuation_per_m=-0.1 must be a finite number >= 0"),
        ({"attenuation_per_m": float("nan")}, "attenuation_per_m=nan must be"),
        ({"exposure_s": 0.0}, "exposure_s=0.0 must be a positive"),
        ({"blur_max_px": float("inf")}, "blur_max_px=inf must be a positive finite"),
        ({"beam_h_deg": 180.0}, r"beam_h_deg=180.0 must be in \(0, 180\) degrees"),
        ({"beam_v_deg": 0.0}, r"beam_v_deg=0.0 must be in \(0, 180\)"),
    ],
)
def test_imaging_out_of_range_is_an_error_naming_the_value(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Imaging(**kwargs)


def test_bad_incidence_for_the_lit_range_is_an_error():
    with pytest.raises(ValueError, match=r"cos_incidence=0.0 must be in \(0, 1\]"):
        CLEAR_TANK.max_lit_range_m(0.0)


def test_imaging_is_frozen_and_criteria_compare_by_it():
    with pytest.raises(dataclasses.FrozenInstanceError):
        CLEAR_TANK.f_number = 4.0  # type: ignore[misc]
    assert Criteria(imaging=Imaging()) == Criteria(imaging=CLEAR_TANK)
    assert Criteria(imaging=DEEP_SEA) != Criteria(imaging=CLEAR_TANK)
    assert hash(Criteria(imaging=DEEP_SEA)) == hash(
        Criteria(imaging=Imaging(attenuation_per_m=0.151))
    )


# -- the cameras' pixels --------------------------------------------------------------------------


def test_cameras_record_1392_by_1040_pixels_by_default():
    for camera in TRI_TON.cameras:
        assert (camera.pixels_h, camera.pixels_v) == (1392, 1040)
    forward = TRI_TON.camera("forward")
    assert forward.ifov_rad == pytest.approx(math.radians(64.4) / 1392, rel=1e-15)
    assert forward.ifov_rad == pytest.approx(8.0747e-4, rel=1e-4)
    assert Camera("small", 60.0, 45.0, -90.0, pixels_h=np.int64(640), pixels_v=480).ifov_rad == (
        pytest.approx(math.radians(60.0) / 640)
    )


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"pixels_h": 0}, "pixels_h=0 must be a positive integer"),
        ({"pixels_h": -1392}, "pixels_h=-1392 must be a positive integer"),
        ({"pixels_h": 1392.0}, "pixels_h=1392.0 must be a positive integer"),
        ({"pixels_v": True}, "pixels_v=True must be a positive integer"),
        ({"pixels_v": "1040"}, "pixels_v='1040' must be a positive integer"),
    ],
)
def test_camera_pixels_must_be_positive_integers(kwargs, message):
    with pytest.raises(ValueError, match=f"camera 'cam': {message}"):
        Camera("cam", 64.4, 50.4, -13.2, **kwargs)
