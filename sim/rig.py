"""A synthetic damper test rig: sinusoidal tests of any of the project's device models.

Each record starts at rest at ``x = 0`` and follows
``x = amplitude sin(2 pi f t)`` for ``cycles`` cycles at one constant level
(coil current for the algebraic :class:`~models.mr_damper.MRDamper`, voltage
for Spencer's :class:`~models.mr_damper.SpencerBoucWen`, simulated with its
stiff LSODA integrator, settled filter). Records follow one another on one
time axis. Sensor noise: Gaussian, on the force with standard deviation
``noise`` times the record's RMS force, and optionally on the displacement
(m); one :class:`numpy.random.Generator` from ``seed``, so a seed gives
bit-identical data.

Columns written (:func:`write_csv`): ``record, time, displacement, velocity,
force`` and ``current`` or ``voltage``; the project's signs (``force`` > 0
pushes the ends apart; ``displacement`` is the extension).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from models.damper_fit import MAX_DISPLACEMENT, MAX_VELOCITY, Record
from models.errors import UserError
from models.mr_damper import MRDamper, MRDamperParams, SpencerBoucWen, SpencerParams

DEFAULT_LEVELS = {"algebraic": (0.0, 0.5, 1.0, 1.5, 2.0), "bouc-wen": (0.0, 0.75, 1.5, 2.25)}
"""Currents (A) of ``MRDamperParams()`` and Spencer et al.'s voltages (V): as many levels
evenly from 0 to the device's input limit (:func:`default_levels`)."""
DEFAULT_FREQUENCIES = (2.0, 3.5, 5.0)
"""Hz; with two cycles the longest record is 1 s (the Bouc-Wen fit's cost grows with it)."""
DEFAULT_AMPLITUDES = (0.005, 0.01)
"""m; peak rates 0.06-0.31 m/s."""


MAX_FREQUENCY = 100.0
"""Highest test frequency, Hz: damper rigs test to a few tens of Hz (a car's wheel hop
is at 10-15 Hz); above 100 Hz the number is more likely a slip (an angular frequency,
rad/s, of a fast test is still below it)."""

MAX_SAMPLES = 20_000_000
"""Most samples one ``rig`` call makes (about 1.5 GB of CSV, several GB while made)."""


def input_limit(params: MRDamperParams | SpencerParams) -> float:
    """The device's input limit when no device file gives one: ``i_max`` (A) of the
    algebraic model, the device file's default ``u_max`` (Spencer et al.'s 2.25 V)
    for Bouc-Wen."""
    from models.device import BoucWenParamsSchema

    if isinstance(params, SpencerParams):
        return float(BoucWenParamsSchema.model_fields["u_max"].default)
    return params.i_max


def default_levels(model: str, level_max: float) -> tuple[float, ...]:
    """As many levels as :data:`DEFAULT_LEVELS` gives ``model``, evenly from 0 to
    ``level_max`` (A or V): :data:`DEFAULT_LEVELS` itself for the project's devices."""
    n = len(DEFAULT_LEVELS[model])
    return tuple(k * level_max / (n - 1) for k in range(n))


def rig_records(
    params: MRDamperParams | SpencerParams,
    *,
    frequencies: Sequence[float] = DEFAULT_FREQUENCIES,
    amplitudes: Sequence[float] = DEFAULT_AMPLITUDES,
    levels: Sequence[float] | None = None,
    level_max: float | None = None,
    cycles: float = 2.0,
    sample_rate: float = 2000.0,
    noise: float = 0.0,
    displacement_noise: float = 0.0,
    seed: int = 0,
) -> tuple[list[Record], list[np.ndarray]]:
    """Simulated tests, every level x frequency x amplitude.

    Args:
        params: the device (:class:`MRDamperParams` or :class:`SpencerParams`).
        frequencies: Hz, at most :data:`MAX_FREQUENCY`.
        amplitudes: displacement amplitudes, m, at most
            :data:`~models.damper_fit.MAX_DISPLACEMENT`.
        levels: currents (A) or voltages (V), each from 0 to ``level_max``;
            default :func:`default_levels`.
        level_max: the device's input limit, A or V (a device file's
            ``u_max``); default :func:`input_limit`.
        cycles: cycles per record.
        sample_rate: samples per second, Hz.
        noise: force noise, as a fraction of each record's RMS force.
        displacement_noise: displacement noise standard deviation, m.
        seed: the noise seed.

    Returns:
        ``(records, clean)``: the measured records (noisy force and
        displacement, exact velocity) and the noise-free forces, N, per record.

    Raises:
        UserError: a non-positive frequency, amplitude, rate or cycle count; a
            frequency above :data:`MAX_FREQUENCY`, an amplitude above
            :data:`~models.damper_fit.MAX_DISPLACEMENT` or a peak rate above
            :data:`~models.damper_fit.MAX_VELOCITY`; noise that is negative or
            not finite; a negative or non-integer seed; no levels, or one outside
            0 to ``level_max``; a rate not
            above twice the highest frequency; more than :data:`MAX_SAMPLES`
            samples; a force or displacement made that is not finite.
    """
    bouc_wen = isinstance(params, SpencerParams)
    model = "bouc-wen" if bouc_wen else "algebraic"
    if level_max is None:
        level_max = input_limit(params)
    if not (math.isfinite(level_max) and level_max > 0):
        raise UserError(f"rig: the input limit must be a positive number, got {level_max}")
    levels = default_levels(model, level_max) if levels is None else tuple(levels)
    for flag, values, unit in (
        ("--frequencies", frequencies, "Hz"),
        ("--amplitudes", amplitudes, "m"),
        ("--rate", [sample_rate], "samples/s"),
        ("--cycles", [cycles], "per record"),
    ):
        if not values or not all(math.isfinite(v) and v > 0 for v in values):
            raise UserError(
                f"rig: {flag} must be positive finite numbers ({unit}), got {list(values)}"
            )
    for flag, values in (
        ("--frequencies", frequencies),
        ("--amplitudes", amplitudes),
        ("--levels", levels),
    ):
        twice = [v for k, v in enumerate(values) if v in values[:k]]
        if twice:
            raise UserError(
                f"rig: {flag} gives {twice[0]:g} twice (each test would be made "
                "twice): give each value once"
            )
    if max(frequencies) > MAX_FREQUENCY:
        raise UserError(
            f"rig: --frequencies {max(frequencies):g} Hz is above {MAX_FREQUENCY:g} Hz: damper "
            "rigs test to a few tens of Hz (frequencies are in Hz, not rad/s)"
        )
    if max(amplitudes) > MAX_DISPLACEMENT:
        raise UserError(
            f"rig: --amplitudes {max(amplitudes):g} m is above {MAX_DISPLACEMENT:g} m, longer "
            "than a car damper's whole stroke (amplitudes are in m: 10 mm is 0.01)"
        )
    peak = 2.0 * math.pi * max(frequencies) * max(amplitudes)
    if peak > MAX_VELOCITY:
        raise UserError(
            f"rig: --amplitudes {max(amplitudes):g} m at --frequencies {max(frequencies):g} Hz is "
            f"a peak rate of {peak:.3g} m/s, above the {MAX_VELOCITY:g} m/s of any damper rig "
            "(lower the amplitude or the frequency)"
        )
    for flag, value, unit in (
        ("--noise", noise, "a fraction of each record's RMS force"),
        ("--displacement-noise", displacement_noise, "m"),
    ):
        if not (math.isfinite(value) and value >= 0):
            raise UserError(f"rig: {flag} must be a finite number >= 0 ({unit}), got {value}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise UserError(f"rig: --seed must be a whole number >= 0, got {seed!r}")
    if not levels:
        raise UserError("rig: no levels given (--levels)")
    for level in levels:
        if not 0.0 <= level <= level_max:  # NaN too
            what = "currents in A, not mA" if not bouc_wen else "in the device's unit, V or A"
            raise UserError(
                f"rig: --levels {level:g} is outside 0 to {level_max:g}, the device's input range "
                f"({'i_max' if not bouc_wen else 'u_max'}; levels are {what})"
            )
    if sample_rate <= 2.0 * max(frequencies):
        raise UserError(
            f"rig: a sample rate of {sample_rate:g}/s cannot record a {max(frequencies):g} Hz "
            "test (it must be more than twice the highest frequency)"
        )
    # Counted in floats first: --cycles or --rate near the float limit make the count
    # infinite (round() of it would overflow); the cap refuses them before any work.
    samples = len(levels) * len(amplitudes) * sum(cycles * sample_rate / f + 1 for f in frequencies)
    if samples < 1e18:
        samples = (
            len(levels)
            * len(amplitudes)
            * sum(round(cycles * sample_rate / f) + 1 for f in frequencies)
        )
    if not samples <= MAX_SAMPLES:
        shown = f"{samples:,.0f}" if samples < 1e15 else f"{samples:.3g}"
        raise UserError(
            f"rig: the tests would take {shown} samples, more than {MAX_SAMPLES:,}: "
            "lower the sample rate, the cycles or the number of tests"
        )
    rng = np.random.default_rng(seed)
    records, clean = [], []
    t_start = 0.0
    for level in levels:
        for freq in frequencies:
            for amp in amplitudes:
                w = 2.0 * math.pi * freq
                n = round(cycles * sample_rate / freq) + 1
                t = np.arange(n) / sample_rate
                x, v = amp * np.sin(w * t), amp * w * np.cos(w * t)
                if bouc_wen:
                    resp = SpencerBoucWen(params).simulate(
                        t, lambda s, a=amp, w=w: a * math.sin(w * s),
                        lambda s, a=amp, w=w: a * w * math.cos(w * s), level,
                    )  # fmt: skip
                    force = -resp.force  # Spencer's force resists x'; ours pushes apart
                else:
                    force = MRDamper(params).force(np.full(n, level), v)
                rms = float(np.sqrt(np.mean(force**2)))
                with np.errstate(over="ignore", invalid="ignore"):  # refused just below
                    noisy = force + noise * rms * rng.standard_normal(n)
                    x_meas = x + displacement_noise * rng.standard_normal(n)
                if not (np.all(np.isfinite(noisy)) and np.all(np.isfinite(x_meas))):
                    # a device file or a noise level the float range cannot hold
                    raise UserError(
                        f"rig: the test at level {level:g}, {freq:g} Hz, {amp:g} m gives a "
                        "force or displacement that is not a finite number (check the device "
                        "and the noise)"
                    )
                records.append(Record(t=t + t_start, x=x_meas, v=v, force=noisy, level=level))
                clean.append(force)
                t_start += t[-1] + 1.0 / sample_rate
    return records, clean


def write_csv(
    path: str | Path, records: Sequence[Record], *, level_name: str, velocity: bool = True
) -> Path:
    """Write records as the CSV ``suspension fit-damper`` reads.

    Args:
        path: the file.
        records: the records.
        level_name: ``"current"`` or ``"voltage"``.
        velocity: include the ``velocity`` column.

    Returns:
        The path.
    """
    from sim.outputs import write_text

    names = ["record", "time", "displacement"] + (["velocity"] if velocity else [])
    names += ["force", level_name]
    rows = [",".join(names)]
    for k, r in enumerate(records):
        cols = [r.t, r.x] + ([r.v] if velocity else []) + [r.force]
        for vals in zip(*cols, strict=True):
            rows.append(f"{k}," + ",".join(f"{val:.9g}" for val in vals) + f",{r.level:.9g}")
    return write_text(path, "\n".join(rows) + "\n")


__all__ = [
    "DEFAULT_AMPLITUDES",
    "DEFAULT_FREQUENCIES",
    "DEFAULT_LEVELS",
    "MAX_FREQUENCY",
    "default_levels",
    "input_limit",
    "rig_records",
    "write_csv",
]
