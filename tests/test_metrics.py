"""Metrics against ISO 2631-1 and closed forms."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from sim.metrics import (
    comfort_band,
    improvement,
    iso2631_wk,
    nrmse,
    rms,
    vdv,
    wk_analog,
    wk_sos,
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
    """Bilinear warping grows with f/fs: within 1 % to 40 Hz and 5 % to 80 Hz at 1 kHz."""
    fs = 1000.0
    f = np.array(list(WK_TABLE))
    _, h = scipy.signal.sosfreqz(wk_sos(fs), worN=f, fs=fs)
    table = np.array(list(WK_TABLE.values())) / 1000
    low = f <= 40
    np.testing.assert_allclose(np.abs(h[low]), table[low], rtol=1e-2)
    np.testing.assert_allclose(np.abs(h), table, rtol=5e-2)


@pytest.mark.parametrize("freq", [1.0, 5.0, 12.5])
def test_weighted_rms_of_a_sine(freq: float) -> None:
    """A steady sine of amplitude A weighs A Wk(f) / sqrt 2 (after the filter settles)."""
    fs, amplitude = 1000.0, 2.0
    t = np.arange(0, 40.0, 1 / fs)
    weighted = iso2631_wk(amplitude * np.sin(2 * np.pi * freq * t), fs)
    expected = amplitude * WK_TABLE[freq] / 1000 / np.sqrt(2)
    assert rms(weighted[t > 20.0]) == pytest.approx(expected, rel=1e-2)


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
