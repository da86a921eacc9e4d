"""Metrics against ISO 2631-1 and closed forms."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from sim.metrics import (
    NonFiniteMetric,
    comfort_band,
    improvement,
    iso2631_wk,
    nrmse,
    rms,
    sosfilt,
    vdv,
    wk_analog,
    wk_sos,
    wk_zpk,
)

# ISO 2631-1:1997 Table 3, weighting Wk (x 1000) at one-third-octave centres.
WK_TABLE = {
    0.5: 418, 0.63: 459, 0.8: 477, 1.0: 482, 1.25: 484, 1.6: 494, 2.0: 531, 2.5: 631,
    3.15: 804, 4.0: 967, 5.0: 1039, 6.3: 1054, 8.0: 1036, 10.0: 988, 12.5: 902,
    16.0: 768, 20.0: 636, 25.0: 513, 31.5: 405, 40.0: 314, 50.0: 246, 63.0: 186, 80.0: 132,
}  # fmt: skip


def test_analogue_wk_reproduces_table_3() -> None:
    """The standard tabulates to 3 significant figures: agreement within 0.5 %."""
    f = np.array(list(WK_TABLE))
    num, den = wk_analog()
    _, h = scipy.signal.freqs(num, den, worN=2 * np.pi * f)
    np.testing.assert_allclose(np.abs(h) * 1000, list(WK_TABLE.values()), rtol=5e-3)


def test_digital_wk_at_1khz_matches_the_standard() -> None:
    """Bilinear warping grows with f/fs: within 0.6 % to 40 Hz and 4 % to 80 Hz at 1 kHz.

    Measured: 0.44 % and 3.1 % (the table itself is rounded to 3 digits).
    """
    fs = 1000.0
    f = np.array(list(WK_TABLE))
    _, h = scipy.signal.sosfreqz(wk_sos(fs), worN=f, fs=fs)
    table = np.array(list(WK_TABLE.values())) / 1000
    low = f <= 40
    np.testing.assert_allclose(np.abs(h[low]), table[low], rtol=6e-3)
    np.testing.assert_allclose(np.abs(h), table, rtol=4e-2)


@pytest.mark.parametrize("freq", [1.0, 5.0, 12.5])
def test_weighted_rms_of_a_sine(freq: float) -> None:
    """A steady sine of amplitude A weighs A Wk(f) / sqrt 2 (after the filter settles).

    2e-3: the table's 3-digit rounding (<= 1e-3 at 1 Hz) plus the digital
    filter's warping at these frequencies (< 5e-4); measured <= 5.7e-4.
    """
    fs, amplitude = 1000.0, 2.0
    t = np.arange(0, 40.0, 1 / fs)
    weighted = iso2631_wk(amplitude * np.sin(2 * np.pi * freq * t), fs)
    expected = amplitude * WK_TABLE[freq] / 1000 / np.sqrt(2)
    assert rms(weighted[t > 20.0]) == pytest.approx(expected, rel=2e-3)


def test_rms_and_vdv_closed_forms() -> None:
    fs = 1000.0
    t = np.arange(0, 10.0, 1 / fs)
    a = 3.0 * np.sin(2 * np.pi * 2.0 * t)
    assert rms(a) == pytest.approx(3.0 / np.sqrt(2), rel=1e-6)
    # integral of sin^4 over whole periods is 3T/8.
    assert vdv(a, fs) == pytest.approx(3.0 * (3 * 10.0 / 8) ** 0.25, rel=1e-6)


def test_comfort_bands_of_annex_c() -> None:
    assert comfort_band(0.2) == "not uncomfortable"
    assert comfort_band(0.5) == "a little uncomfortable"
    assert comfort_band(0.8) == "fairly uncomfortable"
    assert comfort_band(1.2) == "uncomfortable"
    assert comfort_band(2.0) == "very uncomfortable"
    assert comfort_band(3.0) == "extremely uncomfortable"


def test_improvement_is_relative_to_the_baseline() -> None:
    base = {"body_acc_rms": 2.0, "susp_defl_rms": {"FL": 0.01}, "comfort": "x"}
    ours = {"body_acc_rms": 1.5, "susp_defl_rms": {"FL": 0.02}, "comfort": "y"}
    assert improvement(ours, base) == {"body_acc_rms": 25.0, "susp_defl_rms": {"FL": -100.0}}


def test_nrmse() -> None:
    ref = np.sin(np.linspace(0, 10, 1000))
    assert nrmse(ref, ref) == 0.0
    assert nrmse(1.01 * ref, ref) == pytest.approx(0.01)


def test_sample_rate_too_low_is_refused() -> None:
    with pytest.raises(ValueError, match="at least 400 Hz"):
        wk_sos(100.0)


def _synthetic(params) -> tuple:
    """A Trajectory of known sinusoids, with garbage before t = 2 s in the corner signals."""
    from sim.runner import Trajectory

    fs, f = 1000.0, 5.0
    t = np.arange(0.0, 12.0, 1 / fs)
    s, c = np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t)
    amp = np.array([0.01, 0.02, 0.03, 0.04])
    xddot = np.zeros((t.size, 7))
    xddot[:, 0], xddot[:, 1], xddot[:, 2] = 2.0 * s, 0.3 * c, 0.5 * s
    early = (t < 2.0)[:, None]
    ext = np.where(early, 100.0, amp * s[:, None])
    tyre = np.where(early, 100.0, 0.1 * amp * s[:, None])
    force = np.where(early, 1e6, 1000 * amp * c[:, None])
    ext_rate = np.where(early, 1e3, amp * c[:, None])
    zeros7 = np.zeros((t.size, 7))
    traj = Trajectory(
        t=t, x=zeros7, xdot=zeros7.copy(), xddot=xddot, ext=ext, ext_rate=ext_rate,
        road=tyre, force_cmd=force.copy(), force=force,  # wheels at 0: deflection = road
        current=np.full((t.size, 4), np.nan), params=params, meta={},
    )  # fmt: skip
    return traj, amp


def test_trajectory_metrics_in_closed_form(params) -> None:
    """Every metric of a synthetic run against its closed form, window t >= 2 s.

    Whole periods of 5 Hz in 10 s: the RMS of a sine is exactly A / sqrt 2, so
    the plain metrics must agree to 1e-9; the weighted ones within 1e-3 of
    Table 3's 1.039 at 5 Hz (its rounding; measured 1.4e-4).
    """
    from models.conventions import CORNERS
    from sim.metrics import trajectory_metrics

    traj, amp = _synthetic(params)
    m = trajectory_metrics(traj, settle=2.0)
    root2 = np.sqrt(2.0)
    assert m["body_acc_rms"] == pytest.approx(2.0 / root2, rel=1e-9)
    assert m["roll_acc_rms"] == pytest.approx(0.3 / root2, rel=1e-9)
    assert m["pitch_acc_rms"] == pytest.approx(0.5 / root2, rel=1e-9)
    assert m["body_acc_peak"] == pytest.approx(2.0, rel=1e-6)
    assert m["body_acc_wk_rms"] == pytest.approx(2.0 * 1.039 / root2, rel=1e-3)
    assert m["body_acc_vdv"] == pytest.approx(2.0 * 1.039 * (3 * 10.0 / 8) ** 0.25, rel=1e-3)
    # Static tyre load by hand: the wheel plus its share of the body (lever rule).
    g, share = params.gravity, params.m_body * params.gravity / params.wheelbase / 2
    static = [
        params.m_wheel_front * g + share * params.b,
        params.m_wheel_rear * g + share * params.a,
    ]
    for i, corner in enumerate(CORNERS):
        assert m["susp_defl_rms"][corner] == pytest.approx(amp[i] / root2, rel=1e-9)
        assert m["susp_travel_peak"][corner] == pytest.approx(amp[i], rel=1e-6)
        assert m["tyre_defl_rms"][corner] == pytest.approx(0.1 * amp[i] / root2, rel=1e-9)
        load = params.k_tyre * 0.1 * amp[i] / root2
        assert m["tyre_load_rms"][corner] == pytest.approx(load, rel=1e-9)
        assert m["tyre_load_rel_rms"][corner] == pytest.approx(load / static[i % 2], rel=1e-9)
        assert m["force_rms"][corner] == pytest.approx(1000 * amp[i] / root2, rel=1e-9)
        # u d' = 1000 a^2 cos^2: mean half of that, positive (this force feeds power in).
        assert m["damper_power_mean"][corner] == pytest.approx(500 * amp[i] ** 2, rel=1e-9)


# --------------------------------------------------------------------------- issue 9, item 1

FINE_RATES = np.geomspace(400.0, 1e5, 9)  # Hz: 400 Hz to 100 kHz (timesteps 2.5 ms to 10 us)


@pytest.mark.parametrize("fs", FINE_RATES)
def test_digital_wk_follows_the_analogue_filter_at_every_rate(fs: float) -> None:
    """Stable, and within the bilinear warping of the analogue Wk from 0.1 Hz to fs/40.

    The bilinear transform shifts a frequency by ~(pi f/fs)^2/3 and Wk's slope
    is at most ~4 in log-log below fs/40, so the response is within
    2 (pi f/fs)^2, plus 1e-5 for round-off of the sections.
    """
    sos = wk_sos(fs)
    poles = np.concatenate([np.roots(section[3:]) for section in sos])
    assert np.abs(poles).max() < 1.0
    f = np.geomspace(0.1, min(fs / 40, 80.0), 60)
    zeros, poles_a, gain = wk_zpk()
    num, den = scipy.signal.zpk2tf(zeros, poles_a, gain)
    _, analogue = scipy.signal.freqs(num, den, worN=2 * np.pi * f)
    _, digital = scipy.signal.sosfreqz(sos, worN=f, fs=fs)
    error = np.abs(np.abs(digital) / np.abs(analogue) - 1)
    assert (error < 2 * (np.pi * f / fs) ** 2 + 1e-5).all(), error.max()


def test_wk_analogue_forms_agree_and_the_digital_filter_holds_at_half_a_hertz() -> None:
    """The pole-zero form is wk_analog's polynomial exactly (to 1e-9 over 0.1-80 Hz),
    and at 0.5 Hz the 1 kHz digital filter is within 1e-5 of it (the polynomial
    bilinear form was 7e-4 off there, as Project Chrono's comparison found)."""
    f = np.geomspace(0.1, 80.0, 40)
    zeros, poles, gain = wk_zpk()
    _, from_zpk = scipy.signal.freqs_zpk(zeros, poles, gain, worN=2 * np.pi * f)
    _, from_tf = scipy.signal.freqs(*wk_analog(), worN=2 * np.pi * f)
    np.testing.assert_allclose(np.abs(from_zpk), np.abs(from_tf), rtol=1e-9)
    _, analogue = scipy.signal.freqs(*wk_analog(), worN=[2 * np.pi * 0.5])
    for fs in (1000.0, 4000.0, 1e5):
        _, digital = scipy.signal.sosfreqz(wk_sos(fs), worN=[0.5], fs=fs)
        assert abs(abs(digital[0]) / abs(analogue[0]) - 1) < 1e-5, fs


def test_weighted_rms_of_a_run_does_not_depend_on_the_timestep() -> None:
    """A 2 Hz sine sampled at 1 kHz and at 10 kHz weighs the same to 1e-4 (warping at
    2 Hz is < 1e-5; the rest is where the window's samples fall)."""
    amplitude, freq = 1.0, 2.0
    out = []
    for fs in (1000.0, 10000.0):
        t = np.arange(0, 12.0, 1 / fs)
        weighted = iso2631_wk(amplitude * np.sin(2 * np.pi * freq * t), fs)
        out.append(rms(weighted[t >= 6.0]))
    assert out[1] == pytest.approx(out[0], rel=1e-4)


def test_a_non_finite_weighted_signal_is_refused(monkeypatch) -> None:
    import sim.metrics as metrics

    unstable = np.array([[1.0, 0.0, 0.0, 1.0, -2.5, 1.0]])  # a pole at 2: grows without bound
    monkeypatch.setattr(metrics, "wk_sos", lambda fs: unstable)
    with pytest.raises(NonFiniteMetric, match="non-finite"):
        iso2631_wk(np.ones(20000), 1000.0)


# --------------------------------------------------------------------------- issue 12

# Both designs' outputs on white noise agree to their round-off, which grows as the
# 0.4 Hz poles near the unit circle (1 - |p| ~ 2.5e-3 at 1 kHz, 2.5e-5 at 100 kHz):
# measured 1.9e-13, 8.9e-13, 1.2e-11 and 7.1e-9 at these rates on the test's signal;
# about ten times that allowed.
DESIGN_RTOL = {400.0: 2e-12, 1000.0: 1e-11, 4000.0: 1e-10, 1e5: 7e-8}


@pytest.mark.parametrize("fs", list(DESIGN_RTOL))
def test_wk_sections_are_scipys_design_to_round_off(fs: float) -> None:
    """wk_sos writes out the bilinear transform in pole-zero form and pairs each of
    Wk's factors into one section; SciPy's ``bilinear_zpk`` and ``zpk2sos`` pair
    by distance instead. The same filter: the same output to round-off."""
    zeros, poles, gain = wk_zpk()
    reference = scipy.signal.zpk2sos(*scipy.signal.bilinear_zpk(zeros, poles, gain, fs))
    x = np.random.default_rng(3).normal(size=40000)
    a, b = scipy.signal.sosfilt(reference, x), scipy.signal.sosfilt(wk_sos(fs), x)
    assert np.abs(a - b).max() <= DESIGN_RTOL[fs] * np.abs(a).max()


def test_sosfilt_is_scipys_bit_for_bit() -> None:
    """The same transposed direct form II in the same order of operations: equal
    outputs, for Wk's sections and for arbitrary stable ones (random signs and
    scales), a step and NaN included."""
    rng = np.random.default_rng(5)
    poles = 0.95 * np.exp(1j * rng.uniform(0, np.pi, 3))
    arbitrary = np.array(
        [[*rng.normal(size=3), 1.0, -2 * p.real, abs(p) ** 2] for p in poles]
    )  # fmt: skip
    signals = [rng.normal(size=5000) * 10.0 ** rng.uniform(-3, 3, 5000), np.ones(3000)]
    for sos in (wk_sos(1000.0), wk_sos(1e5), arbitrary):
        for x in signals:
            np.testing.assert_array_equal(sosfilt(sos, x), scipy.signal.sosfilt(sos, x))
    with_nan = np.r_[np.ones(10), np.nan, np.ones(10)]
    np.testing.assert_array_equal(
        sosfilt(wk_sos(1000.0), with_nan), scipy.signal.sosfilt(wk_sos(1000.0), with_nan)
    )
