"""Ride metrics: RMS and peaks over a settled window, ISO 2631-1 weighting, tyre loads.

All functions are pure: a trajectory (or arrays) in, numbers out.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import scipy.signal

from models.conventions import CORNERS, Coord
from models.damper import delivered_power
from models.linear import FullCarLinear

# ISO 2631-1:1997, Table 3: frequency weighting Wk (vertical, seated), the
# band-limiting, acceleration-velocity transition and upward-step parameters.
WK_PARAMETERS: dict[str, float] = {
    "f1": 0.4,
    "f2": 100.0,
    "f3": 12.5,
    "f4": 12.5,
    "q4": 0.63,
    "f5": 2.37,
    "q5": 0.91,
    "f6": 3.35,
    "q6": 0.91,
}

# ISO 2631-1:1997 Annex C: likely reactions to weighted RMS acceleration (m/s^2).
# The standard's bands overlap; each label here holds up to its band's top.
COMFORT_BANDS: tuple[tuple[float, str], ...] = (
    (0.315, "not uncomfortable"),
    (0.63, "a little uncomfortable"),
    (1.0, "fairly uncomfortable"),
    (1.6, "uncomfortable"),
    (2.5, "very uncomfortable"),
    (math.inf, "extremely uncomfortable"),
)


def wk_analog() -> tuple[np.ndarray, np.ndarray]:
    """The Wk weighting as an analogue transfer function (numerator, denominator in s).

    ``H = Hh Hl Ht Hs``: second-order Butterworth high pass at f1 and low pass
    at f2, the acceleration-velocity transition ``(1 + s/w3) / (1 + s/(Q4 w4) + s^2/w4^2)``
    and the upward step ``(s^2 + s w5/Q5 + w5^2) / (s^2 + s w6/Q6 + w6^2)``.
    """
    p = WK_PARAMETERS
    w1, w2, w3, w4, w5, w6 = (2 * np.pi * p[k] for k in ("f1", "f2", "f3", "f4", "f5", "f6"))
    sqrt2 = math.sqrt(2.0)
    num = np.polymul([1.0, 0.0, 0.0], [w2**2])
    den = np.polymul([1.0, sqrt2 * w1, w1**2], [1.0, sqrt2 * w2, w2**2])
    num = np.polymul(num, [1.0 / w3, 1.0])
    den = np.polymul(den, [1.0 / w4**2, 1.0 / (p["q4"] * w4), 1.0])
    num = np.polymul(num, [1.0, w5 / p["q5"], w5**2])
    den = np.polymul(den, [1.0, w6 / p["q6"], w6**2])
    return num, den


MIN_SAMPLE_RATE = 400.0
"""Lowest sample rate the Wk filter accepts, Hz (its f2 = 100 Hz edge must not fold)."""


def wk_zpk() -> tuple[np.ndarray, np.ndarray, float]:
    """The Wk weighting of :func:`wk_analog` as analogue zeros, poles and gain (rad/s).

    Each factor's roots are taken from its own quadratic, never from the
    8th-order product, whose coefficients span ~20 orders of magnitude.

    Returns:
        ``(zeros, poles, gain)``: zeros shape (5,), poles shape (8,), complex.
    """
    p = WK_PARAMETERS
    w1, w2, w3, w4, w5, w6 = (2 * np.pi * p[k] for k in ("f1", "f2", "f3", "f4", "f5", "f6"))
    sqrt2 = math.sqrt(2.0)
    zeros = np.array([0.0, 0.0, -w3, *np.roots([1.0, w5 / p["q5"], w5**2])], dtype=complex)
    poles = np.array(
        [
            *np.roots([1.0, sqrt2 * w1, w1**2]),
            *np.roots([1.0, sqrt2 * w2, w2**2]),
            *np.roots([1.0, w4 / p["q4"], w4**2]),
            *np.roots([1.0, w6 / p["q6"], w6**2]),
        ],
        dtype=complex,
    )
    return zeros, poles, w2**2 * w4**2 / w3


def wk_sos(fs: float) -> np.ndarray:
    """The Wk weighting as a digital filter (second-order sections) at sample rate ``fs``.

    Bilinear transform of :func:`wk_zpk` in pole-zero form, then paired into
    sections: stable at every rate (the largest pole is 0.99998 at 100 kHz).
    The polynomial form loses the 0.4 Hz poles to round-off, already at
    1 kHz (0.07 % at 0.5 Hz) and beyond the unit circle from 4 kHz. It
    matches the analogue weighting within the bilinear warping, ~2 (pi f /
    fs)^2 (tested from 400 Hz to 100 kHz).

    Raises:
        ValueError: ``fs`` below 400 Hz (the f2 = 100 Hz band edge would fold).
    """
    if not (fs >= MIN_SAMPLE_RATE and math.isfinite(fs)):
        raise ValueError(
            f"ISO 2631 weighting needs a sample rate of at least {MIN_SAMPLE_RATE:g} Hz, got {fs}"
        )
    zeros, poles, gain = wk_zpk()
    zd, pd, kd = scipy.signal.bilinear_zpk(zeros, poles, gain, fs)
    return scipy.signal.zpk2sos(zd, pd, kd)


class NonFiniteMetric(ArithmeticError):
    """A metric came out NaN or infinite from a finite record: a bug, never a result."""


def iso2631_wk(acc: np.ndarray, fs: float) -> np.ndarray:
    """Weighted acceleration: ``acc`` filtered by ISO 2631-1 Wk.

    Args:
        acc: vertical acceleration, shape (N,), m/s^2, uniformly sampled.
        fs: sample rate, Hz.

    Returns:
        Weighted acceleration, shape (N,), m/s^2 (causal filter, from rest).

    Raises:
        NonFiniteMetric: a finite ``acc`` gave a non-finite output (never
            reported as a number).
    """
    acc = np.asarray(acc, dtype=float)
    weighted = scipy.signal.sosfilt(wk_sos(fs), acc)
    if np.isfinite(acc).all() and not np.isfinite(weighted).all():
        raise NonFiniteMetric(
            f"the ISO 2631 Wk filter at {fs:g} Hz gave a non-finite output from a finite input"
        )
    return weighted


def rms(x: np.ndarray, axis: int = 0) -> np.ndarray:
    """Root mean square along ``axis`` (same unit as ``x``).

    Args:
        x: samples, any shape.
        axis: the axis to reduce (default the first: time).
    """
    x = np.asarray(x, dtype=float)
    return np.sqrt(np.mean(x * x, axis=axis))


def vdv(acc_weighted: np.ndarray, fs: float) -> float:
    """Vibration dose value ``(integral a_w^4 dt)^(1/4)``, m/s^1.75.

    Args:
        acc_weighted: weighted acceleration, shape (N,), m/s^2.
        fs: sample rate, Hz.
    """
    a = np.asarray(acc_weighted, dtype=float)
    return float((np.sum(a**4) / fs) ** 0.25)


def comfort_band(weighted_rms: float) -> str:
    """ISO 2631-1 Annex C reaction for a weighted RMS acceleration (m/s^2)."""
    for upper, label in COMFORT_BANDS:
        if weighted_rms < upper:
            return label
    return COMFORT_BANDS[-1][1]


def _per_corner(values: np.ndarray) -> dict[str, float]:
    return {c: float(v) for c, v in zip(CORNERS, values, strict=True)}


def trajectory_metrics(traj: Any, *, settle: float = 0.0) -> dict[str, Any]:
    """Every metric of one run, over ``t >= settle``.

    Args:
        traj: a :class:`sim.runner.Trajectory`.
        settle: start of the metric window, s. The Wk filter runs over the
            whole record so that its own transient is gone by then.

    Returns:
        A JSON-ready mapping: ``body_acc_rms``, ``body_acc_wk_rms``,
        ``body_acc_vdv``, ``comfort``, ``body_acc_peak``, ``pitch_acc_rms``,
        ``roll_acc_rms``, and per corner ``susp_defl_rms``, ``susp_travel_peak``,
        ``tyre_defl_rms``, ``tyre_load_rms`` (dynamic, N), ``tyre_load_rel_rms``
        (dynamic over static), ``force_rms``, ``damper_power_mean`` (W,
        negative = dissipated).

    Raises:
        ValueError: the window is empty.
    """
    t = traj.t
    window = t >= settle - 1e-12
    if window.sum() < 2:
        raise ValueError(f"metric window t >= {settle} s holds no samples (run ends at {t[-1]})")
    fs = traj.sample_rate
    heave_acc = traj.body_acc
    weighted = iso2631_wk(heave_acc, fs)[window]
    static_tyre = FullCarLinear(traj.params).static_loads()[1]
    dyn_load = traj.params.k_tyre * traj.tyre_defl[window]
    wk_rms = float(rms(weighted))
    return {
        "body_acc_rms": float(rms(heave_acc[window])),
        "body_acc_wk_rms": wk_rms,
        "body_acc_vdv": vdv(weighted, fs),
        "comfort": comfort_band(wk_rms),
        "body_acc_peak": float(np.abs(heave_acc[window]).max()),
        "pitch_acc_rms": float(rms(traj.xddot[window, Coord.PITCH])),
        "roll_acc_rms": float(rms(traj.xddot[window, Coord.ROLL])),
        "susp_defl_rms": _per_corner(rms(traj.ext[window])),
        "susp_travel_peak": _per_corner(np.abs(traj.ext[window]).max(axis=0)),
        "tyre_defl_rms": _per_corner(rms(traj.tyre_defl[window])),
        "tyre_load_rms": _per_corner(rms(dyn_load)),
        "tyre_load_rel_rms": _per_corner(rms(dyn_load) / static_tyre),
        "force_rms": _per_corner(rms(traj.force[window])),
        "damper_power_mean": _per_corner(
            np.mean(delivered_power(traj.force[window], traj.ext_rate[window]), axis=0)
        ),
    }


def improvement(metrics: Mapping[str, Any], baseline: Mapping[str, Any]) -> dict[str, Any]:
    """Percentage improvement of each numeric metric over a baseline (positive = smaller).

    Args:
        metrics: one variant's :func:`trajectory_metrics`.
        baseline: the passive car's.

    Returns:
        Same keys (numeric ones only, per corner where they are per corner):
        ``100 (baseline - value) / baseline``; ``None`` where the baseline is 0.
    """
    out: dict[str, Any] = {}
    for key, value in metrics.items():
        base = baseline.get(key)
        if key in ("damper_power_mean", "force_rms"):
            continue  # the passive car has no controllable force: no baseline
        if isinstance(value, Mapping):
            out[key] = improvement(value, base)
        elif isinstance(value, float) and isinstance(base, float):
            out[key] = None if base == 0.0 else 100.0 * (base - value) / base
    return out


def nrmse(actual: np.ndarray, reference: np.ndarray) -> float:
    """RMS difference normalised by the reference's RMS (both shape (N,))."""
    ref_rms = float(rms(reference))
    if ref_rms == 0.0:
        return 0.0 if float(rms(actual)) == 0.0 else math.inf
    return float(rms(np.asarray(actual) - np.asarray(reference))) / ref_rms


CROSSCHECK_SIGNALS: tuple[str, ...] = (
    "heave",
    "pitch",
    "body_acc",
    *(f"susp_ext_{c}" for c in CORNERS),
    *(f"tyre_defl_{c}" for c in CORNERS),
)


def crosscheck(traj_a: Any, traj_b: Any, *, settle: float = 0.0) -> dict[str, float]:
    """NRMSE of ``traj_a`` against ``traj_b`` (the reference) per signal over ``t >= settle``.

    Signals: heave, pitch, body (CG) acceleration, each suspension extension and
    each tyre deflection.

    Returns:
        ``{signal: NRMSE}`` (dimensionless).
    """
    window = traj_b.t >= settle - 1e-12
    out = {
        "heave": nrmse(traj_a.x[window, Coord.HEAVE], traj_b.x[window, Coord.HEAVE]),
        "pitch": nrmse(traj_a.x[window, Coord.PITCH], traj_b.x[window, Coord.PITCH]),
        "body_acc": nrmse(traj_a.body_acc[window], traj_b.body_acc[window]),
    }
    for i, corner in enumerate(CORNERS):
        out[f"susp_ext_{corner}"] = nrmse(traj_a.ext[window, i], traj_b.ext[window, i])
        out[f"tyre_defl_{corner}"] = nrmse(traj_a.tyre_defl[window, i], traj_b.tyre_defl[window, i])
    return out
