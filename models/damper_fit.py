"""Fitting a damper model to measured force data: the pure maths, no files.

A *record* is one constant-input test: a prescribed displacement history at
one coil current (or voltage) and the force measured through it. Both models
are fitted by :func:`scipy.optimize.least_squares` on the force residual
divided by the RMS measured force, with bounds that keep the model physical.

* ``algebraic`` (:class:`models.mr_damper.MRDamper`): the force is linear in
  ``(c0_off, c0_per_amp, fy_off, fy_per_amp)`` once ``v0`` is fixed, so the
  initial guess is exact variable projection: non-negative least squares
  (:func:`scipy.optimize.nnls`) on a log grid of ``v0``, the best one refined
  with all five parameters free.
* ``bouc-wen`` (:class:`models.mr_damper.SpencerBoucWen`): the hysteretic
  state ``(y, z)`` is simulated through every record from rest
  (``y = x(t0)``, ``z = 0``) by :func:`bouc_wen_forces`, a linearly implicit
  (Rosenbrock-Euler) fixed-step scheme vectorised over records *and*
  parameter sets, so one call gives the residual and its whole finite-
  difference Jacobian. ``A`` and ``n`` are held (``z`` can be rescaled by any
  factor with ``alpha``, ``A``, ``gamma``, ``beta`` compensating, so one of
  them must be fixed; ``n = 2`` is the common choice), and the voltage filter
  rate ``eta`` is a user-set parameter: like the algebraic model's coil lag
  ``tau``, it cannot be identified from constant-input records.

Signs are the project's (:mod:`models.conventions`): ``x`` is the extension,
``F`` pushes the ends apart when positive, so a dissipative force has
``F v < 0``. Spencer's force (positive resisting ``x'``) is ``-F``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy.optimize import least_squares, nnls
from scipy.signal import savgol_filter

from models.errors import UserError
from models.mr_damper import MAX_INPUT, MAX_VELOCITY, MRDamper, MRDamperParams, SpencerParams

MODELS: tuple[str, ...] = ("algebraic", "bouc-wen")

BOUC_WEN_FREE: tuple[str, ...] = (
    "c0a", "c0b", "k0", "c1a", "c1b", "k1", "x0", "alpha_a", "alpha_b", "gamma", "beta",
)  # fmt: skip
"""The Bouc-Wen parameters the fit moves (``A``, ``n``, ``eta`` are held)."""

ALGEBRAIC_FREE: tuple[str, ...] = ("c0_off", "c0_per_amp", "fy_off", "fy_per_amp", "v0")

BOUC_WEN_STEP = 2e-4
"""Default integration step of the fit, s. Against LSODA
(``SpencerBoucWen.simulate``) on the published device at 4 Hz, 15 mm, 2.25 V
(0.38 m/s) the force error is 3.4e-4 of the RMS force at 1e-4 s, 3.1e-3 at
2e-4 s and 4.7e-2 at 5e-4 s; over the default rig records, 2.1e-3 at 2e-4 s
and 6.4e-4 at 1e-4 s (tested in ``tests/test_damper_fit.py``). 2e-4 s halves
the fit time for an error ten times below a 2 % sensor noise."""

# What a damper test rig does, in SI units: data beyond these is a unit slip (mm for m,
# mA for A, kN for N), refused by the rig and by ``fit-damper`` with one line.
MAX_DISPLACEMENT = 0.5
"""Largest |displacement| (extension), m. A car damper's whole stroke is under about
0.3 m; 0.5 m is past any of them, and 10 mm written in mm is 10."""
MAX_LEVEL = MAX_INPUT
"""Largest coil current (A) or input voltage (V). MR damper coils take a few A at
12-24 V (Spencer et al.'s command, 0-2.25 V); 100 is the device file's bound on
``i_max`` and ``u_max`` (:data:`models.mr_damper.MAX_INPUT`). A current in mA or a
voltage in mV is 1000 times it."""
MAX_FORCE = 1e5
"""Largest |force|, N (100 kN, ten times the largest car damper's force): a force in
mN is above it."""
MIN_PEAK_FORCE = 10.0
"""Smallest largest-|force| of a fit's data, N. A fit needs two levels or more, and the
highest gives the largest force: car MR dampers give 1-5 kN at full current, and even
small laboratory ones about 100 N. A car damper's force written in kN peaks at 1-5."""


@dataclasses.dataclass(frozen=True)
class Record:
    """One constant-input test.

    Attributes:
        t: sample times, strictly increasing, shape (N,), s.
        x: extension (displacement), shape (N,), m.
        v: extension rate, shape (N,), m/s.
        force: measured force, shape (N,), N (positive pushes the ends apart).
        level: the coil current (A) or voltage (V) held during the test.
    """

    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    force: np.ndarray
    level: float


@dataclasses.dataclass(frozen=True)
class FitResult:
    """A fitted device.

    Attributes:
        model: ``"algebraic"`` or ``"bouc-wen"``.
        params: :class:`MRDamperParams` or :class:`SpencerParams`.
        rms_n: RMS force error on the fitting records, N.
        rms_rel: ``rms_n`` over the RMS measured force.
        seconds: wall time of the fit, s.
        cpu_seconds: processor time of the fit, s (the figure to quote on a
            loaded machine).
        nfev: residual evaluations of the final least-squares run.
        samples: samples fitted.
        records: records fitted.
        levels: the distinct input levels, sorted.
    """

    model: str
    params: MRDamperParams | SpencerParams
    rms_n: float
    rms_rel: float
    seconds: float
    cpu_seconds: float
    nfev: int
    samples: int
    records: int
    levels: tuple[float, ...]


# --- velocity -------------------------------------------------------------------------------


def differentiate(t: np.ndarray, x: np.ndarray, *, window_s: float = 0.01) -> np.ndarray:
    """Velocity from sampled displacement.

    Uniformly sampled data (steps equal to 1e-6 relative): a cubic
    Savitzky-Golay derivative over ``window_s`` (at least 5 samples), which
    smooths sensor noise; the error on a noise-free sinusoid of angular
    frequency ``w`` is of order ``(w window_s)^4 / 1000`` of its amplitude
    ``(w A)`` (tested). Otherwise: second-order central differences on the
    uneven grid (:func:`numpy.gradient`), which do not smooth.

    Args:
        t: times, strictly increasing, shape (N,), s; N >= 3.
        x: displacement, shape (N,), m.
        window_s: Savitzky-Golay window, s.

    Returns:
        Velocity, shape (N,), m/s.
    """
    dt = np.diff(t)
    step = float(np.mean(dt))
    if np.all(np.abs(dt - step) <= 1e-6 * step):
        window = max(5, 2 * round(0.5 * window_s / step) + 1)
        if window <= len(t):
            return savgol_filter(x, window, 3, deriv=1, delta=step, mode="interp")
    return np.gradient(x, t, edge_order=2)


# --- forward models -------------------------------------------------------------------------


def algebraic_forces(params: MRDamperParams, records: Sequence[Record]) -> list[np.ndarray]:
    """Forces of the algebraic model through each record (current held), N."""
    device = MRDamper(params)
    return [device.force(np.full_like(r.v, r.level), r.v) for r in records]


@dataclasses.dataclass(frozen=True)
class _Grid:
    """Records resampled on one common fixed-step grid from their starts.

    ``x``, ``v``: (K, R) inputs at the grid times (last values held after a record ends);
    ``u``: (R,) levels; ``index``, ``frac``, ``lane``: for every sample of every
    record in order, the grid interval, the fraction within it, the record.
    """

    h: float
    x: np.ndarray
    v: np.ndarray
    u: np.ndarray
    index: np.ndarray
    frac: np.ndarray
    lane: np.ndarray


def _grid(records: Sequence[Record], h: float) -> _Grid:
    steps = max(math.ceil((r.t[-1] - r.t[0]) / h) for r in records) + 1
    tg = np.arange(steps + 1) * h
    xs, vs, index, frac, lane = [], [], [], [], []
    for k, r in enumerate(records):
        rel = r.t - r.t[0]
        xs.append(np.interp(tg, rel, r.x))
        vs.append(np.interp(tg, rel, r.v))
        i = np.minimum((rel / h).astype(int), steps - 1)
        index.append(i)
        frac.append(rel / h - i)
        lane.append(np.full(len(rel), k))
    return _Grid(
        h=h,
        x=np.array(xs).T,
        v=np.array(vs).T,
        u=np.array([r.level for r in records]),
        index=np.concatenate(index),
        frac=np.concatenate(frac),
        lane=np.concatenate(lane),
    )


def _coefficients(theta: np.ndarray, u: np.ndarray) -> dict[str, np.ndarray]:
    """Per (set, record) coefficients, each shape (P, R)."""
    c0a, c0b, k0, c1a, c1b, k1, x0, al_a, al_b, gamma, beta = (theta[:, j, None] for j in range(11))
    c0 = c0a + c0b * u
    c1 = c1a + c1b * u
    inv_d = 1.0 / (c0 + c1)
    shape = c0.shape
    full = {"gamma": gamma, "beta": beta, "k1": k1, "x0": x0}
    return {
        "b": (al_a + al_b * u) * inv_d,  # d ydot / dz
        "cv": c0 * inv_d,  # d ydot / dv
        "kd": k0 * inv_d,  # -d ydot / dy
        "c1": c1,
        **{k: np.broadcast_to(v, shape) for k, v in full.items()},
    }


def _bouc_wen_states(
    coef: dict[str, np.ndarray], x: np.ndarray, v: np.ndarray, h: float, *, A: float, n: float
) -> tuple[np.ndarray, np.ndarray]:
    """``(y, z)`` at the grid times, each shape (K, P, R): see :func:`bouc_wen_forces`."""
    b, cv, kd, gamma, beta = (coef[k] for k in ("b", "cv", "kd", "gamma", "beta"))
    steps = x.shape[0]
    ys = np.empty((steps, *b.shape))
    zs = np.empty_like(ys)
    y = np.broadcast_to(x[0], b.shape).copy()
    z = np.zeros(b.shape)
    ys[0], zs[0] = y, z
    one_a = 1.0 + h * kd  # 1 - h d(ydot)/dy
    hb = h * b
    h2b = h * hb
    abs_, sign = np.abs, np.sign
    square = n == 2.0
    for k in range(1, steps):
        vk = v[k]
        ydot = b * z + cv * vk + kd * (x[k] - y)
        r = vk - ydot
        ar = abs_(r)
        az = abs_(z)
        azn1 = az if square else az ** (n - 1.0)
        g_ar = gamma * ar
        b_r = beta * r
        zdot = A * r - (g_ar * z + b_r * az) * azn1
        # d zdot / d r and d zdot / d z (z enters through r too)
        dgdr = A - (gamma * sign(r) * z + beta * az) * azn1
        dgdz = (-n * azn1) * (g_ar + b_r * sign(z))
        hc = (h * kd) * dgdr
        one_d = 1.0 - h * (dgdz - dgdr * b)
        scale = h / (one_a * one_d - h2b * (kd * dgdr))
        y = y + scale * (ydot * one_d + hb * zdot)
        z = z + scale * (zdot * one_a + hc * ydot)
        ys[k] = y
        zs[k] = z
    return ys, zs


def _force(coef, y, z, x, v) -> np.ndarray:
    """Project-sign force from states and motion (broadcasting), N."""
    ydot = coef["b"] * z + coef["cv"] * v + coef["kd"] * (x - y)
    return -(coef["c1"] * ydot + coef["k1"] * (x - coef["x0"]))


def bouc_wen_forces(
    theta: np.ndarray, x: np.ndarray, v: np.ndarray, u: np.ndarray, h: float, *, A: float, n: float
) -> np.ndarray:
    """Spencer's model through prescribed motions, many parameter sets at once.

    Each substep of ``h`` is one linearly implicit Euler (Rosenbrock-Euler)
    step of ``(y, z)`` with the 2x2 Jacobian solved in closed form and the
    motion taken at the step's end: L-stable, so the stiff ``z`` equation
    (rates ~1e4 1/s) does not limit ``h``; first-order accurate (see
    :data:`BOUC_WEN_STEP`). The filtered voltage is the level, settled.

    Args:
        theta: parameters in :data:`BOUC_WEN_FREE` order, shape (P, 11).
        x: extension at the grid times ``0, h, 2h, ...``, shape (K, R), m.
        v: extension rate there, shape (K, R), m/s.
        u: the level of each record, shape (R,), V (or A).
        h: step, s.
        A: Bouc-Wen ``A`` (held).
        n: Bouc-Wen exponent (held), >= 1.

    Returns:
        Force in the project's sign at the grid times, shape (K, P, R), N; the
        state starts from rest, ``y = x[0]``, ``z = 0``.
    """
    coef = _coefficients(theta, u)
    y, z = _bouc_wen_states(coef, x, v, h, A=A, n=n)
    return _force(coef, y, z, x[:, None, :], v[:, None, :])


def _bouc_wen_samples(theta: np.ndarray, grid: _Grid, *, A: float, n: float) -> np.ndarray:
    """Forces at every record sample, shape (S, P), interpolated linearly between grid times."""
    coef = _coefficients(theta, grid.u)
    y, z = _bouc_wen_states(coef, grid.x, grid.v, grid.h, A=A, n=n)
    lane = grid.lane
    at = {k: c[:, lane].T for k, c in coef.items()}  # (S, P)

    def force_at(i: np.ndarray) -> np.ndarray:
        xs, vs = grid.x[i, lane][:, None], grid.v[i, lane][:, None]
        return _force(at, y[i, :, lane], z[i, :, lane], xs, vs)

    lo = force_at(grid.index)
    hi = force_at(grid.index + 1)
    return lo + grid.frac[:, None] * (hi - lo)


def spencer_theta(params: SpencerParams) -> np.ndarray:
    """The free parameters of ``params`` in :data:`BOUC_WEN_FREE` order, shape (11,)."""
    return np.array([getattr(params, name) for name in BOUC_WEN_FREE])


def bouc_wen_record_forces(
    params: SpencerParams, records: Sequence[Record], *, h: float = BOUC_WEN_STEP
) -> list[np.ndarray]:
    """Forces of Spencer's model through each record (level held, from rest), N."""
    grid = _grid(records, h)
    f = _bouc_wen_samples(spencer_theta(params)[None], grid, A=params.A, n=params.n)[:, 0]
    return np.split(f, np.cumsum([len(r.t) for r in records])[:-1])


def predict(result_params: MRDamperParams | SpencerParams, records: Sequence[Record]):
    """Model forces through each record, list of (N_r,) arrays, N."""
    if isinstance(result_params, MRDamperParams):
        return algebraic_forces(result_params, records)
    return bouc_wen_record_forces(result_params, records)


def rms_error(predicted: Sequence[np.ndarray], records: Sequence[Record]) -> tuple[float, float]:
    """``(RMS force error N, that over the RMS measured force)``."""
    measured = np.concatenate([r.force for r in records])
    err = np.concatenate(predicted) - measured
    rms = float(np.sqrt(np.mean(err**2)))
    return rms, rms / float(np.sqrt(np.mean(measured**2)))


# --- checks ---------------------------------------------------------------------------------


def check_records(records: Sequence[Record], *, model: str, source: str) -> None:
    """Refuse data a fit cannot use, with one line naming the problem.

    Raises:
        UserError: unknown model, no records, fewer samples than parameters, a
            single input level, a force of the opposite sign convention.
    """
    if model not in MODELS:
        raise UserError(f"unknown damper model {model!r} (valid: {', '.join(MODELS)})")
    free = ALGEBRAIC_FREE if model == "algebraic" else BOUC_WEN_FREE
    samples = sum(len(r.t) for r in records)
    if samples < len(free):
        raise UserError(
            f"{source}: {samples} samples, fewer than the {len(free)} parameters of the "
            f"{model} model"
        )
    levels = sorted({r.level for r in records})
    # Levels within 5 % of the largest of one another are one level (a noisy
    # measured current): a fit across them would be ill-conditioned.
    if levels[-1] - levels[0] <= 0.05 * max(abs(levels[0]), abs(levels[-1])):
        raise UserError(
            f"{source}: a single input level ({levels[0]:g}"
            + (f" to {levels[-1]:g}" if levels[-1] != levels[0] else "")
            + f"); the {model} model's force grows with the input, so it needs records at "
            "two levels or more"
        )
    v = np.concatenate([r.v for r in records])
    f = np.concatenate([r.force for r in records])
    if not np.any(v != 0.0):
        raise UserError(f"{source}: the velocity is zero throughout: nothing to fit")
    if np.mean(f * v) > 0.0:
        raise UserError(
            f"{source}: the force feeds energy in on average (mean F v > 0): the force must be "
            "positive when it pushes the ends apart (negate the force column)"
        )


# --- fits -----------------------------------------------------------------------------------


def fit_algebraic(
    records: Sequence[Record],
    *,
    tau: float = MRDamperParams().tau,
    i_max: float | None = None,
    source: str = "data",
) -> FitResult:
    """Fit :class:`MRDamperParams` to constant-current records.

    Args:
        records: at least two current levels, currents in A.
        tau: coil lag to write, s (not identifiable from constant-current data).
        i_max: the device's current limit, A; default the largest level.
        source: the data's name for messages.

    Returns:
        The fit.

    Raises:
        UserError: data the fit cannot use (:func:`check_records`).
    """
    check_records(records, model="algebraic", source=source)
    start, cpu = time.perf_counter(), time.process_time()
    speed = np.abs(np.concatenate([r.v for r in records]))
    sign = np.sign(np.concatenate([r.v for r in records]))
    cur = np.concatenate([np.full(len(r.v), max(r.level, 0.0)) for r in records])
    mag = -sign * np.concatenate([r.force for r in records])  # force magnitude opposing v
    scale = float(np.sqrt(np.mean(mag**2)))

    def design(v0: float) -> np.ndarray:
        shape = np.tanh(speed / v0)
        return np.column_stack([speed, cur * speed, shape, cur * shape])

    # Variable projection: for fixed v0 the force is linear in the other four
    # (non-negative) parameters, so NNLS on a log grid of v0 is a global start.
    best = None
    for v0 in np.geomspace(1e-4, 1.0, 41):
        coef, res = nnls(design(v0), mag)
        if best is None or res < best[0]:
            best = (res, v0, coef)
    _, v0, coef = best
    x_start = np.array([coef[0], coef[1], coef[2], coef[3], v0])
    lower = np.array([0.0, 0.0, 0.0, 1e-9, 1e-6])
    x_start = np.maximum(x_start, lower + 1e-9)

    def residual(p: np.ndarray) -> np.ndarray:
        shape = np.tanh(speed / p[4])
        return (p[0] * speed + p[1] * cur * speed + (p[2] + p[3] * cur) * shape - mag) / scale

    sol = least_squares(residual, x_start, bounds=(lower, np.inf), x_scale="jac")
    c0_off, c0_amp, fy_off, fy_amp, v0 = (float(p) for p in sol.x)
    levels = tuple(sorted({r.level for r in records}))
    params = MRDamperParams(
        c0_off=c0_off,
        c0_per_amp=c0_amp,
        fy_off=fy_off,
        fy_per_amp=fy_amp,
        v0=v0,
        i_max=float(max(levels)) if i_max is None else i_max,
        tau=tau,
    )
    seconds, cpu = time.perf_counter() - start, time.process_time() - cpu
    rms_n, rms_rel = rms_error(algebraic_forces(params, records), records)
    return FitResult(
        model="algebraic", params=params, rms_n=rms_n, rms_rel=rms_rel, seconds=seconds,
        cpu_seconds=cpu,
        nfev=int(sol.nfev), samples=len(mag), records=len(records), levels=levels,
    )  # fmt: skip


def _bouc_wen_start(records: Sequence[Record], *, A: float) -> np.ndarray:
    """Initial Bouc-Wen guesses, shape (C, 11), from the algebraic fit.

    Post-yield, Spencer's force is about ``alpha z_max + c0 v`` with
    ``z_max = (A / (gamma + beta))^(1/2)`` (``n = 2``); pre-yield, about
    ``c1 v``. So from the algebraic fit: ``c0 <- c0(I)``,
    ``alpha z_max <- Fy(I)``, ``c1 <- Fy(I) / v0 + c0(I)`` (its slope at
    ``v = 0``), ``gamma = beta``; ``k1`` and ``x0`` from a line through the
    algebraic model's residual against ``x``. The candidates differ in
    ``z_max`` (the sharpness of the yield knee) and ``k0``.
    """
    alg = fit_algebraic(records).params
    x = np.concatenate([r.x for r in records])
    resid = np.concatenate(
        [f - r.force for f, r in zip(algebraic_forces(alg, records), records, strict=True)]
    )
    slope, offset = np.polyfit(x, -resid, 1) if np.ptp(x) > 0 else (0.0, 0.0)
    k1 = max(-slope, 1.0)  # F = -k1 (x - x0): a positive stiffness pushes back
    x0 = float(np.clip(offset / k1, -0.5, 0.5))
    c1a = alg.fy_off / alg.v0 + alg.c0_off + 1.0
    c1b = alg.fy_per_amp / alg.v0 + alg.c0_per_amp
    candidates = []
    for z_max in (2e-3, 6e-3, 2e-2):
        gamma = A / (2.0 * z_max**2)
        for k0 in (0.1 * c1a, 1.0 * c1a):
            candidates.append([
                alg.c0_off, alg.c0_per_amp, k0, c1a, c1b, k1, x0,
                alg.fy_off / z_max, alg.fy_per_amp / z_max, gamma, gamma,
            ])  # fmt: skip
    return np.array(candidates)


def fit_bouc_wen(
    records: Sequence[Record],
    *,
    eta: float = 190.0,
    A: float = 301.0,
    n: float = 2.0,
    h: float = BOUC_WEN_STEP,
    max_nfev: int = 60,
    source: str = "data",
) -> FitResult:
    """Fit Spencer's modified Bouc-Wen model to constant-voltage records.

    The free parameters (:data:`BOUC_WEN_FREE`) are scaled by their initial
    guesses (:func:`_bouc_wen_start`, the best of six by cost) so the
    optimiser sees numbers near 1; the bounds keep every damping, stiffness
    and ``alpha`` non-negative, ``c1a`` positive (the internal damper), and
    ``gamma, beta >= 0``. The Jacobian is forward differences, all 12
    parameter sets simulated in one vectorised call. It stops when a step
    lowers the cost by less than 1e-4 of itself (the RMS error then moves by
    less than 5e-5 of itself).

    Args:
        records: at least two levels; the level is the voltage, V (or the
            current, A: the coefficients are then per ampere).
        eta: voltage filter rate to write, 1/s (not identifiable from
            constant-voltage data; Spencer et al.'s 190 1/s by default).
        A: held Bouc-Wen ``A`` (the scale of ``z``; Spencer's 301).
        n: held exponent.
        h: integration step, s.
        max_nfev: most Jacobian evaluations.
        source: the data's name for messages.

    Returns:
        The fit.

    Raises:
        UserError: data the fit cannot use (:func:`check_records`).
    """
    check_records(records, model="bouc-wen", source=source)
    start, cpu = time.perf_counter(), time.process_time()
    grid = _grid(records, h)
    measured = np.concatenate([r.force for r in records])
    scale = float(np.sqrt(np.mean(measured**2)))
    candidates = _bouc_wen_start(records, A=A)
    costs = np.sum((_bouc_wen_samples(candidates, grid, A=A, n=n) - measured[:, None]) ** 2, axis=0)
    costs[~np.isfinite(costs)] = np.inf
    theta0 = candidates[int(np.argmin(costs))]
    unit = np.where(np.abs(theta0) > 0, np.abs(theta0), 1.0)
    unit[BOUC_WEN_FREE.index("x0")] = max(abs(theta0[6]), 0.01)
    lower = np.zeros(len(BOUC_WEN_FREE))
    upper = np.full(len(BOUC_WEN_FREE), np.inf)
    lower[BOUC_WEN_FREE.index("c1a")] = 1e-3 * unit[BOUC_WEN_FREE.index("c1a")]
    lower[BOUC_WEN_FREE.index("x0")], upper[BOUC_WEN_FREE.index("x0")] = -1.0, 1.0
    q_lower, q_upper = lower / unit, upper / unit
    q0 = np.clip(theta0 / unit, q_lower, q_upper)
    eps = 1e-6
    cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def both(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = q.tobytes()
        if key not in cache:
            # Forward steps away from the nearest bound, all 12 sets in one call.
            step = np.where(q + eps <= q_upper, eps, -eps)
            sets = np.vstack([q, q + np.diag(step)]) * unit
            f = _bouc_wen_samples(sets, grid, A=A, n=n)
            res = (f[:, 0] - measured) / scale
            jac = (f[:, 1:] - f[:, :1]) / (scale * step)
            cache.clear()
            cache[key] = (np.nan_to_num(res, nan=1e6, posinf=1e6, neginf=-1e6),
                          np.nan_to_num(jac))  # fmt: skip
        return cache[key]

    sol = least_squares(
        lambda q: both(q)[0], q0, jac=lambda q: both(q)[1], bounds=(q_lower, q_upper),
        max_nfev=max_nfev, x_scale="jac", ftol=1e-4,
    )  # fmt: skip
    theta = sol.x * unit
    params = SpencerParams(
        **{name: float(val) for name, val in zip(BOUC_WEN_FREE, theta, strict=True)},
        A=A,
        n=n,
        eta=eta,
    )
    seconds, cpu = time.perf_counter() - start, time.process_time() - cpu
    rms_n, rms_rel = rms_error(bouc_wen_record_forces(params, records, h=h), records)
    return FitResult(
        model="bouc-wen", params=params, rms_n=rms_n, rms_rel=rms_rel, seconds=seconds,
        cpu_seconds=cpu,
        nfev=int(sol.nfev), samples=len(measured), records=len(records),
        levels=tuple(sorted({r.level for r in records})),
    )  # fmt: skip


def fit(records: Sequence[Record], *, model: str, **options: Any) -> FitResult:
    """:func:`fit_algebraic` or :func:`fit_bouc_wen` by name, on one BLAS thread.

    The least-squares linear algebra is small (samples x 11); extra BLAS
    threads only spin against the vectorised simulation.
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        if model == "algebraic":
            return fit_algebraic(records, **options)
        if model == "bouc-wen":
            return fit_bouc_wen(records, **options)
    raise UserError(f"unknown damper model {model!r} (valid: {', '.join(MODELS)})")


__all__ = [
    "ALGEBRAIC_FREE",
    "BOUC_WEN_FREE",
    "BOUC_WEN_STEP",
    "MAX_DISPLACEMENT",
    "MAX_FORCE",
    "MAX_LEVEL",
    "MAX_VELOCITY",
    "MIN_PEAK_FORCE",
    "MODELS",
    "FitResult",
    "Record",
    "algebraic_forces",
    "bouc_wen_forces",
    "bouc_wen_record_forces",
    "check_records",
    "differentiate",
    "fit",
    "fit_algebraic",
    "fit_bouc_wen",
    "predict",
    "rms_error",
    "spencer_theta",
]
