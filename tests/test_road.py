"""Roads: the paper's sinusoid and its delay, bumps, and ISO 8608 spectra."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from sim.road import (
    ISO8608_BAND,
    ISO8608_CLASSES,
    ISO8608_LENGTH,
    BumpRoad,
    SineRoad,
    iso8608_profile,
    iso8608_psd,
    iso8608_road,
)


def test_paper_sine_and_rear_delay(params) -> None:
    road = SineRoad(params)
    tau = params.wheelbase / 20.0
    t = np.array([0.0, 0.05, tau, tau + 0.05, 1.0])
    h = road.heights(t)
    np.testing.assert_allclose(h[:, 0], 0.02 * np.sin(13 * t))
    np.testing.assert_allclose(h[:, 1], np.where(t >= tau, 0.02 * np.sin(13 * (t - tau)), 0))
    np.testing.assert_array_equal(h[:, 0], h[:, 2])  # left = right
    np.testing.assert_array_equal(h[:, 1], h[:, 3])
    # Erratum 6: the printed 1.73 is the phase of the rear delay.
    assert 13.0 * tau == pytest.approx(1.73, abs=5e-3)


def test_antisymmetric_sine_flips_the_right_track(params) -> None:
    h = SineRoad(params, antisymmetric=True).heights(np.linspace(0, 1, 11))
    np.testing.assert_array_equal(h[:, 2], -h[:, 0])


def test_bump_and_pothole(params) -> None:
    bump = BumpRoad(params, height=0.05, length=0.5, speed=10.0, start=0.5)
    t = np.array([0.49, 0.5 + 0.025, 0.56, 0.5 + params.wheelbase / 10 + 0.025])
    h = bump.heights(t)
    assert h[0, 0] == 0.0 and h[2, 0] == 0.0  # before and after
    assert h[1, 0] == pytest.approx(0.05)  # crest at half length
    assert h[1, 1] == 0.0 and h[3, 1] == pytest.approx(0.05)  # the rear meets it later
    hole = BumpRoad(params, height=-0.03, length=0.5, speed=10.0, start=0.5)
    assert hole.heights(np.array([0.525]))[0, 0] == pytest.approx(-0.03)


def test_class_levels_are_the_geometric_means() -> None:
    """Each class is 4x (6 dB per class in displacement PSD) the one before; A is 16e-6."""
    levels = list(ISO8608_CLASSES.values())
    assert levels[0] == 16e-6
    np.testing.assert_allclose(np.array(levels[1:]) / np.array(levels[:-1]), 4.0)
    assert iso8608_psd(np.array([0.1]), "C")[0] == 256e-6
    assert iso8608_psd(np.array([0.2]), "C")[0] == pytest.approx(64e-6)  # waviness 2


@pytest.mark.parametrize("road_class", ["A", "C", "E"])
def test_generated_psd_matches_the_class(road_class: str) -> None:
    """Welch's estimate of a 4 km profile against Gd(n) over the band.

    Welch with 64 segments has ~13 % standard error per bin; averaging the
    ratio over ~400 bins in log space brings that to <1 %. Measured 0.991 (the
    Hann window's leakage on the n^-2 slope and the log-average bias), so a
    2 % band catches a wrong amplitude (a factor of sqrt 2 in height is 100 %).
    """
    dx = 0.05
    profile = iso8608_profile(road_class, 4000.0, dx, seed=7)
    n, psd = scipy.signal.welch(profile, fs=1 / dx, nperseg=4096)
    band = (n > 0.05) & (n < 2.0)
    ratio = psd[band] / iso8608_psd(n[band], road_class)
    assert np.exp(np.mean(np.log(ratio))) == pytest.approx(1.0, rel=0.02)
    # Far outside the band the profile has no content.
    above = n > 1.2 * ISO8608_BAND[1]
    assert psd[above].max() < 1e-3 * iso8608_psd(np.array([ISO8608_BAND[1]]), road_class)[0]


def test_profile_is_seeded_and_reproducible() -> None:
    a = iso8608_profile("C", 500.0, 0.05, seed=3)
    b = iso8608_profile("C", 500.0, 0.05, seed=3)
    c = iso8608_profile("C", 500.0, 0.05, seed=4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_a_seed_is_one_road_at_any_speed_and_duration(params) -> None:
    """The same seed drives the same road, bit for bit, at 10 m/s for 10 s and at 20 m/s
    for 20 s (both fit in ISO8608_LENGTH); once drawn at each run's own length, their
    first 200 m correlated at -0.17."""
    short = iso8608_road(params, "C", speed=10.0, duration=10.0, seed=0)
    long = iso8608_road(params, "C", speed=20.0, duration=20.0, seed=0)
    n = short.left.size
    assert n * short.dx >= 100.0 + params.wheelbase
    np.testing.assert_array_equal(short.left, long.left[:n])
    np.testing.assert_array_equal(short.right, long.right[:n])
    beyond = iso8608_road(params, "C", speed=20.0, duration=ISO8608_LENGTH / 20.0, seed=0)
    assert not np.array_equal(beyond.left[:n], short.left)  # longer: a road of its own


def test_a_short_run_keeps_the_class_rms(params) -> None:
    """2 s at 10 m/s (27 m after the 5 m fade-in) over 200 seeds, both tracks: the mean
    square is the band's integral of Gd, RMS ratio 1.011 measured (1.018 on seeds
    200-399; the standard error of the RMS ratio over 400 short windows is 1.7 %, so
    5 % is 3 of them). Drawn at the run's own 33 m, the band's longest waves were
    missing: 0.77."""
    from scipy.integrate import quad

    variance = quad(lambda n: float(iso8608_psd(np.array(n), "C")), *ISO8608_BAND, limit=200)[0]
    squares = []
    for seed in range(200):
        road = iso8608_road(params, "C", speed=10.0, duration=2.0, seed=seed)
        start = round(5.0 / road.dx)
        squares += [np.mean(road.left[start:] ** 2), np.mean(road.right[start:] ** 2)]
    assert np.sqrt(np.mean(squares) / variance) == pytest.approx(1.0, abs=0.05)


def test_track_correlation(params) -> None:
    same = iso8608_road(params, "C", speed=20.0, duration=60.0, seed=1, correlation=1.0)
    np.testing.assert_array_equal(same.left, same.right)
    indep = iso8608_road(params, "C", speed=20.0, duration=60.0, seed=1, correlation=0.0)
    assert abs(np.corrcoef(indep.left, indep.right)[0, 1]) < 0.1
    half = iso8608_road(params, "C", speed=20.0, duration=200.0, seed=1, correlation=0.5)
    assert np.corrcoef(half.left, half.right)[0, 1] == pytest.approx(0.5, abs=0.1)
    with pytest.raises(ValueError, match="correlation"):
        iso8608_road(params, "C", speed=20.0, duration=1.0, seed=1, correlation=1.5)


def test_profile_road_delays_the_rear(params) -> None:
    road = iso8608_road(params, "D", speed=10.0, duration=5.0, seed=2)
    t = np.linspace(1.0, 3.0, 50)
    h = road.heights(t)
    rear = road.heights(t + params.wheelbase / 10.0)
    np.testing.assert_allclose(rear[:, 1], h[:, 0], atol=1e-12)


def test_unknown_class() -> None:
    with pytest.raises(ValueError, match="unknown ISO 8608 road class 'Z'"):
        iso8608_profile("Z", 10.0, 0.1, seed=0)
