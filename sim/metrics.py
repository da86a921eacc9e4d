"""Ride metrics: RMS and peaks over a settled window, ISO 2631-1 weighting, tyre loads.

All functions are pure: a trajectory (or arrays) in, numbers out.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator, Mapping
from dataclasses import field
from typing import Any

import numpy as np

from models.conventions import CORNERS, Coord
from models.damper import delivered_power
from models.errors import UserError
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


def _wk_factors() -> tuple[tuple[np.ndarray, np.ndarray, float], ...]:
    """The four factors of :func:`wk_analog`, ``Hh``, ``Hl``, ``Ht``, ``Hs``, each as its
    analogue zeros, poles (rad/s, complex) and gain, the roots of its own quadratics."""
    p = WK_PARAMETERS
    w1, w2, w3, w4, w5, w6 = (2 * np.pi * p[k] for k in ("f1", "f2", "f3", "f4", "f5", "f6"))
    sqrt2 = math.sqrt(2.0)

    def roots(*coefficients: float) -> np.ndarray:
        return np.roots(coefficients).astype(complex)

    return (
        (np.zeros(2, complex), roots(1.0, sqrt2 * w1, w1**2), 1.0),
        (np.zeros(0, complex), roots(1.0, sqrt2 * w2, w2**2), w2**2),
        (np.array([-w3], complex), roots(1.0, w4 / p["q4"], w4**2), w4**2 / w3),
        (roots(1.0, w5 / p["q5"], w5**2), roots(1.0, w6 / p["q6"], w6**2), 1.0),
    )


def wk_zpk() -> tuple[np.ndarray, np.ndarray, float]:
    """The Wk weighting of :func:`wk_analog` as analogue zeros, poles and gain (rad/s).

    Each factor's roots are taken from its own quadratic, never from the
    8th-order product, whose coefficients span ~20 orders of magnitude.

    Returns:
        ``(zeros, poles, gain)``: zeros shape (5,), poles shape (8,), complex.
    """
    factors = _wk_factors()
    zeros = np.concatenate([z for z, _, _ in factors])
    poles = np.concatenate([q for _, q, _ in factors])
    return zeros, poles, math.prod(k for _, _, k in factors)


def wk_sos(fs: float) -> np.ndarray:
    """The Wk weighting as a digital filter (second-order sections) at sample rate ``fs``.

    One section per factor of :func:`wk_analog` (the band limits, the
    transition, the step), each factor's zeros, poles and gain bilinear-
    transformed in pole-zero form (a zero at infinity goes to z = -1), so each
    section is its factor, gain included: stable at every rate (the largest
    pole is 0.99998 at 100 kHz). The polynomial form loses the 0.4 Hz poles to
    round-off, already at 1 kHz (0.07 % at 0.5 Hz) and beyond the unit circle
    from 4 kHz. It matches the analogue weighting within the bilinear warping,
    ~2 (pi f / fs)^2 (tested from 400 Hz to 100 kHz), and SciPy's ``zpk2sos``
    design to round-off (tested); written out here, it spares a run's metrics
    SciPy's signal package (0.6 s to import).

    Returns:
        Shape (4, 6): per section ``[b0, b1, b2, 1, a1, a2]``.

    Raises:
        ValueError: ``fs`` below 400 Hz (the f2 = 100 Hz band edge would fold).
    """
    if not (fs >= MIN_SAMPLE_RATE and math.isfinite(fs)):
        raise ValueError(
            f"ISO 2631 weighting needs a sample rate of at least {MIN_SAMPLE_RATE:g} Hz, got {fs}"
        )
    fs2 = 2.0 * fs
    sections = []
    for zeros, poles, gain in _wk_factors():
        z = np.concatenate([(fs2 + zeros) / (fs2 - zeros), -np.ones(len(poles) - len(zeros))])
        k = gain * (np.prod(fs2 - zeros) / np.prod(fs2 - poles)).real
        sections.append([*(k * np.poly(z).real), *np.poly((fs2 + poles) / (fs2 - poles)).real])
    return np.array(sections)


def sosfilt(sos: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``x`` through the second-order sections ``sos``, from rest: ``scipy.signal.sosfilt``
    (its transposed direct form II, in its order of operations: the same numbers
    bit for bit, tested) on Python floats, section after section.

    Args:
        sos: sections ``[b0, b1, b2, 1, a1, a2]``, shape (S, 6).
        x: samples, shape (N,).

    Returns:
        Shape (N,).
    """
    signal = np.asarray(x, dtype=float).tolist()
    for b0, b1, b2, _, a1, a2 in np.asarray(sos, dtype=float).tolist():
        z0 = z1 = 0.0
        out = []
        put = out.append
        for v in signal:
            y = b0 * v + z0
            z0 = b1 * v - a1 * y + z1
            z1 = b2 * v - a2 * y
            put(y)
        signal = out
    return np.array(signal)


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
    weighted = sosfilt(wk_sos(fs), acc)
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


def _about(label: str, unit: str, *, baseline: bool = True) -> dict[str, Any]:
    """A metric's description: its table label, SI unit, and whether passive is its baseline."""
    return {"label": label, "unit": unit, "baseline": baseline}


CornerValues = Mapping[str, float]
"""A per-corner metric: corner name (FL RL FR RR) -> value."""


@dataclasses.dataclass(frozen=True)
class TrajectoryMetrics(Mapping[str, Any]):
    """Every metric of one run: the names are the field names, defined here once.

    A read-only mapping too (``m["body_acc_rms"]``, ``m["susp_defl_rms"]["FL"]``),
    so JSON documents and tables read it like the dictionary it replaces.
    Adding a metric is a field here (with its label and unit) and its value in
    :func:`trajectory_metrics`; a scalar field is one column, a per-corner
    one (:data:`CornerValues`) four.

    Attributes:
        body_acc_rms: body (CG) vertical acceleration RMS, m/s^2.
        body_acc_wk_rms: its ISO 2631-1 Wk-weighted RMS, m/s^2.
        body_acc_vdv: Wk-weighted vibration dose value, m/s^1.75.
        comfort: ISO 2631-1 Annex C reaction to ``body_acc_wk_rms``.
        body_acc_peak: largest absolute body acceleration, m/s^2.
        pitch_acc_rms: pitch acceleration RMS, rad/s^2.
        roll_acc_rms: roll acceleration RMS, rad/s^2.
        susp_defl_rms: suspension extension RMS per corner, m.
        susp_travel_peak: largest absolute extension per corner, m.
        tyre_defl_rms: tyre deflection RMS per corner, m.
        tyre_load_rms: dynamic tyre load RMS per corner, N: the recorded total
            tyre force less the static load (a wheel in the air carries
            ``-static``, not ``k_t`` times its gap to the road).
        tyre_load_rel_rms: dynamic over static tyre load, RMS per corner, -.
        force_rms: controllable force RMS per corner, N.
        damper_power_mean: mean power the damper delivers per corner, W
            (negative = dissipated).
        tyre_off_road: share of the window with the total tyre force <= 0, per
            corner (:func:`validity_metrics`).
        stop_contact: share of the window beyond a stop's free travel, per corner.
        outside_linear_validity: either share is non-zero somewhere.
    """

    body_acc_rms: float = field(metadata=_about("body acc. RMS", "m/s²"))
    body_acc_wk_rms: float = field(metadata=_about("body acc. Wk RMS", "m/s²"))
    body_acc_vdv: float = field(metadata=_about("VDV", "m/s^1.75"))
    comfort: str = field(metadata=_about("ISO 2631 comfort", ""))
    body_acc_peak: float = field(metadata=_about("body acc. peak", "m/s²"))
    pitch_acc_rms: float = field(metadata=_about("pitch acc. RMS", "rad/s²"))
    roll_acc_rms: float = field(metadata=_about("roll acc. RMS", "rad/s²"))
    susp_defl_rms: CornerValues = field(metadata=_about("suspension deflection RMS", "m"))
    susp_travel_peak: CornerValues = field(metadata=_about("suspension travel peak", "m"))
    tyre_defl_rms: CornerValues = field(metadata=_about("tyre deflection RMS", "m"))
    tyre_load_rms: CornerValues = field(metadata=_about("dynamic tyre load RMS", "N"))
    tyre_load_rel_rms: CornerValues = field(metadata=_about("relative dynamic tyre load RMS", "-"))
    force_rms: CornerValues = field(metadata=_about("controllable force RMS", "N", baseline=False))
    damper_power_mean: CornerValues = field(
        metadata=_about("mean damper power", "W", baseline=False)
    )
    tyre_off_road: CornerValues = field(
        metadata=_about("share of time a tyre is off the road", "-", baseline=False)
    )
    stop_contact: CornerValues = field(
        metadata=_about("share of time beyond a stop's free travel", "-", baseline=False)
    )
    outside_linear_validity: bool = field(
        metadata=_about("outside the linear model's validity", "", baseline=False)
    )

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """Every metric name, in table order."""
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def info(cls, name: str) -> Mapping[str, Any]:
        """``{"label", "unit", "baseline"}`` of one metric.

        Raises:
            KeyError: an unknown metric name.
        """
        return cls.__dataclass_fields__[name].metadata

    def __getitem__(self, key: str) -> Any:
        if key not in self.__dataclass_fields__:
            raise KeyError(key)
        return getattr(self, key)

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __len__(self) -> int:
        return len(self.__dataclass_fields__)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready nested form (per-corner metrics as ``{corner: value}``)."""
        return {k: dict(v) if isinstance(v, Mapping) else v for k, v in self.items()}

    def flat(self) -> dict[str, Any]:
        """One table row: a per-corner metric becomes ``<name>_<corner>`` columns, corner order."""
        return flat_row(self)


def flat_row(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """Metrics as one flat row: ``{"susp_defl_rms": {"FL": x, ...}}`` gives the
    ``susp_defl_rms_FL`` column = x, corners in :data:`models.conventions.CORNERS` order."""
    row: dict[str, Any] = {}
    for key, value in metrics.items():
        if isinstance(value, Mapping):
            row.update({f"{key}_{corner}": value[corner] for corner in CORNERS})
        else:
            row[key] = value
    return row


def trajectory_metrics(traj: Any, *, settle: float = 0.0) -> TrajectoryMetrics:
    """Every metric of one run, over ``t >= settle``.

    Args:
        traj: a :class:`sim.runner.Trajectory`.
        settle: start of the metric window, s. The Wk filter runs over the
            whole record so that its own transient is gone by then.

    Returns:
        The :class:`TrajectoryMetrics` (names, units and meanings there).

    Raises:
        UserError: the window is empty.
    """
    t = traj.t
    window = t >= settle - 1e-12
    if window.sum() < 2:
        raise UserError(f"metric window t >= {settle} s holds no samples (run ends at {t[-1]})")
    fs = traj.sample_rate
    heave_acc = traj.body_acc
    weighted = iso2631_wk(heave_acc, fs)[window]
    static_tyre = FullCarLinear(traj.params).static_loads()[1]
    dyn_load = _total_tyre_force(traj)[window] - static_tyre
    wk_rms = float(rms(weighted))
    return TrajectoryMetrics(
        body_acc_rms=float(rms(heave_acc[window])),
        body_acc_wk_rms=wk_rms,
        body_acc_vdv=vdv(weighted, fs),
        comfort=comfort_band(wk_rms),
        body_acc_peak=float(np.abs(heave_acc[window]).max()),
        pitch_acc_rms=float(rms(traj.xddot[window, Coord.PITCH])),
        roll_acc_rms=float(rms(traj.xddot[window, Coord.ROLL])),
        susp_defl_rms=_per_corner(rms(traj.ext[window])),
        susp_travel_peak=_per_corner(np.abs(traj.ext[window]).max(axis=0)),
        tyre_defl_rms=_per_corner(rms(traj.tyre_defl[window])),
        tyre_load_rms=_per_corner(rms(dyn_load)),
        tyre_load_rel_rms=_per_corner(rms(dyn_load) / static_tyre),
        force_rms=_per_corner(rms(traj.force[window])),
        damper_power_mean=_per_corner(
            np.mean(delivered_power(traj.force[window], traj.ext_rate[window]), axis=0)
        ),
        **validity_metrics(traj, window),
    )


def _total_tyre_force(traj: Any) -> np.ndarray:
    """The total vertical tyre force, (N, 4), N: as recorded (zero off the road), or
    ``static + k_t * tyre_defl`` for a trajectory saved before it was recorded."""
    force = traj.tyre_force
    if np.isnan(force).any():
        static = FullCarLinear(traj.params).static_loads()[1]
        force = static + traj.params.k_tyre * traj.tyre_defl
    return force


def validity_metrics(traj: Any, window: np.ndarray) -> dict[str, Any]:
    """How often the run left the linear model's validity, per corner, over ``window``.

    The same definitions on every engine (docs/paper.md, "Validity"):

    * ``tyre_off_road``: share of the window with the total tyre force ``<= 0``
      (a wheel in the air on ``mujoco``/``lumped``; on ``linear`` a tyre that
      would pull the wheel down, which no tyre can);
    * ``stop_contact``: share with the suspension beyond a stop's free travel
      (on ``linear`` the stop is not modelled: the travel it would exceed);
    * ``outside_linear_validity``: either happened anywhere (for a ``linear``
      run: its numbers describe no real car there).

    Args:
        traj: a :class:`sim.runner.Trajectory`.
        window: boolean mask of the metric window, shape (N,).

    Returns:
        ``{"tyre_off_road": {corner: share}, "stop_contact": {...},
        "outside_linear_validity": bool}``.
    """
    p = traj.params
    force = _total_tyre_force(traj)[window]
    ext = traj.ext[window]
    off = (force <= 0.0).mean(axis=0)
    stop = ((ext < -p.bump_travel) | (ext > p.rebound_travel)).mean(axis=0)
    return {
        "tyre_off_road": _per_corner(off),
        "stop_contact": _per_corner(stop),
        "outside_linear_validity": bool(off.any() or stop.any()),
    }


def validity_warning(traj: Any, metrics: Mapping[str, Any]) -> str:
    """One line for the command line when a ``linear`` run left its validity, else ``""``."""
    if traj.meta.get("engine") != "linear" or not metrics.get("outside_linear_validity"):
        return ""
    off = max(metrics["tyre_off_road"].values())
    stop = max(metrics["stop_contact"].values())
    return (
        f"warning: outside the linear model's validity: {validity_shares(off, stop)} (worst "
        "corners); run engine 'mujoco' or 'lumped' for a car that lifts off and hits its stops"
    )


def validity_shares(off: float, stop: float, *, up_to: bool = False) -> str:
    """How far a ``linear`` run left its validity, in words: the shares of the window
    (0-1) with a tyre pulling its wheel down and with the suspension beyond a stop."""
    most = "up to " if up_to else ""
    return (
        f"a tyre pulls the wheel down {most}{100 * off:.1f} % of the time and the "
        f"suspension is beyond a stop's free travel {most}{100 * stop:.1f} %"
    )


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
        if key in TrajectoryMetrics.__dataclass_fields__ and not TrajectoryMetrics.info(key).get(
            "baseline", True
        ):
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
