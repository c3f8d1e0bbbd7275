"""The survey's track-to-track registration (:func:`replan.navigation.register_survey`): two
overlapping lawn-mower tracks of returns, the second logged with a known navigation offset."""

from __future__ import annotations

import numpy as np
import pytest

from replan.errors import IDEAL, SEA
from replan.navigation import HeightMap, NavigationParams, register_survey

SPEED_MPS = 0.1


def _bumpy(cell_m: float = 0.05) -> HeightMap:
    """A 12 x 6 m seabed with rounded rocks of 0.2-0.5 m scattered over it."""
    rng = np.random.default_rng(7)
    gx, gy = np.meshgrid(
        np.arange(0.0, 12.0, cell_m) + cell_m / 2,
        np.arange(0.0, 6.0, cell_m) + cell_m / 2,
        indexing="ij",
    )
    z = np.full(gx.shape, -5.0)
    for cx, cy, h in zip(
        rng.uniform(0, 12, 40), rng.uniform(0, 6, 40), rng.uniform(0.2, 0.5, 40), strict=True
    ):
        z += h * np.exp(-((gx - cx) ** 2 + (gy - cy) ** 2) / 0.15)
    return HeightMap(np.zeros(2), cell_m, z)


def _flat() -> HeightMap:
    return HeightMap(np.zeros(2), 0.05, np.full((240, 120), -5.0))


def _survey(ground: HeightMap, shift: tuple[float, float], n: int = 20000):
    """Two tracks along x, 1.3 m apart, flown in opposite directions at 0.1 m/s, returns
    across a 3 m swath; the second track's returns logged ``shift`` off (its navigation
    drifted). Returns points, times, distances travelled and the track of each return."""
    rng = np.random.default_rng(3)
    parts = []
    for k, (y0, t0) in enumerate(((2.0, 0.0), (3.3, 100.0))):
        x = rng.uniform(1.0, 11.0, n)
        y = y0 + rng.uniform(-1.5, 1.5, n)
        t = t0 + (x - 1.0) / SPEED_MPS if k == 0 else t0 + (11.0 - x) / SPEED_MPS
        z = ground.at(np.column_stack([x, y])) + rng.normal(0.0, 0.01, n)
        logged = np.column_stack([x, y, z]) + ([0.0, 0.0, 0.0] if k == 0 else [*shift, 0.0])
        parts.append((logged, t, np.full(n, k)))
    p, t, track = (np.concatenate([part[i] for part in parts]) for i in range(3))
    return p, t, t * SPEED_MPS, track


@pytest.mark.parametrize("shift", [(0.15, -0.1), (-0.1, 0.2), (0.0, 0.12)])
def test_a_track_logged_off_by_a_known_offset_is_moved_back(shift):
    p, t, d, track = _survey(_bumpy(), shift)
    reg = register_survey(p, t, d, SEA, NavigationParams(register_survey=True), track=track)
    # the windows inside each track (at the turn the walk shares the jump out between the two
    # tracks' windows; at the far end the map's edge leaves a window little to match)
    first = reg.window_time_s < 65.0
    second = (reg.window_time_s > 125.0) & (reg.window_time_s < 185.0)
    assert first.sum() >= 3 and second.sum() >= 3
    assert np.allclose(reg.offsets[first, :2], 0.0, atol=0.03)
    assert np.allclose(reg.offsets[second, :2], -np.asarray(shift), atol=0.03)
    assert np.array_equal(reg.offsets[:, 2], np.zeros(len(reg.offsets)))
    assert reg.n_ok >= second.sum()
    # applied as survey.simulate_survey applies it, the two tracks lie on each other
    moved = p + reg.offset_at(t)
    late = (t > 125.0) & (t < 165.0)
    assert np.allclose(moved[late, :2] - p[late, :2], -np.asarray(shift), atol=0.03)


def test_flat_ground_registers_nothing():
    p, t, d, track = _survey(_flat(), (0.15, -0.1))
    reg = register_survey(p, t, d, SEA, NavigationParams(register_survey=True), track=track)
    assert reg.n_ok == 0
    assert {f.status for f in reg.fixes} <= {"unobservable", "few returns"}
    assert np.allclose(reg.offsets, 0.0, atol=1e-12)


def test_a_world_that_navigates_perfectly_registers_nothing_exactly():
    p, t, d, track = _survey(_bumpy(), (0.15, -0.1))
    reg = register_survey(p, t, d, IDEAL, NavigationParams(register_survey=True), track=track)
    assert np.array_equal(reg.offsets, np.zeros_like(reg.offsets))
    assert all(f.status == "no prior" for f in reg.fixes)
    assert np.array_equal(reg.sigma_m, np.zeros(len(reg.fixes)))


def test_without_tracks_windows_far_apart_in_time_still_register():
    p, t, d, _ = _survey(_bumpy(), (0.15, -0.1))
    reg = register_survey(p, t, d, SEA, NavigationParams(register_survey=True))
    second = (reg.window_time_s > 125.0) & (reg.window_time_s < 185.0)
    assert np.allclose(reg.offsets[second, :2], [-0.15, 0.1], atol=0.05)


def test_no_returns_no_windows():
    reg = register_survey(
        np.zeros((0, 3)), np.zeros(0), np.zeros(0), SEA, NavigationParams(register_survey=True)
    )
    assert reg.offsets.shape == (0, 3) and reg.n_ok == 0
