"""Magnetorheological (MR) damper device models.

Two models, both in the project's sign convention (:mod:`models.conventions`):
the force ``F`` pushes the damper's ends apart when positive (body up, wheel
down), ``v`` is the extension rate, and the device only dissipates
(``F v <= 0``).

* :class:`MRDamper` -- a smooth algebraic model sized for this car, used in
  the closed loop::

      F(I, v) = -(c0(I) v + Fy(I) tanh(v / v0)),
      c0(I) = c0_off + c0_per_amp I,   Fy(I) = fy_off + fy_per_amp I,

  with its exact inverse (desired force -> coil current, saturated to
  ``[0, I_max]``) and a first-order coil lag.
* :class:`SpencerBoucWen` -- Spencer, Dyke, Sain & Carlson's modified Bouc-Wen
  model ("Phenomenological model for magnetorheological dampers", J. Eng.
  Mech. 123(3):230-238, 1997) with the published parameters, for the
  hysteresis it shows (a device-level reference; too stiff for the 1 kHz loop).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import ClassVar

import numpy as np

from models.errors import UserError
from models.schema import Schema, number

MAX_INPUT = 100.0
"""The largest input limit a device may have, A or V: the algebraic model's ``i_max``,
a device file's ``u_max`` (:mod:`models.device`) and what ``fit-damper`` accepts in its
data (:data:`models.damper_fit.MAX_LEVEL`), so that a rig of any valid device writes
data a fit reads."""

MAX_VELOCITY = 10.0
"""Largest damper velocity, m/s: the algebraic model's ``v0``, and what a rig drives and
``fit-damper`` reads (:mod:`models.damper_fit`). Damper rigs test to about 1.5 m/s
(race dampers to about 5 m/s); a velocity in mm/s, or differentiated from a
displacement in mm, is 1000 times the m/s."""


class MRDamperParams(Schema):
    """Algebraic MR damper, SI units. Defaults: sized for the paper's car.

    Settable from a scenario's ``[damper.device]`` table (``[damper] mode = "mr"``).

    Sizing (``docs/controllers.md``): the largest controller demand is the rear
    fuzzy scale ``k_u = 400 N``; the yield force at full current,
    ``fy_off + fy_per_amp * i_max = 1000 N``, is 2.5 times that (at least 1.5
    is wanted), so demands stay inside the achievable band at any
    extension rate above about 0.02 m/s. The off-state (zero current) force is
    small but not zero: ``c0_off v + fy_off tanh(v / v0)`` (about 50 N at
    0.3 m/s), acting in parallel with the passive damper.

    Attributes (accepted range in brackets):
        c0_off: viscous coefficient at zero current, N s/m [0, 1e6].
        c0_per_amp: its growth with current, N s/m per A [0, 1e6].
        fy_off: yield (friction-like) force at zero current, N [0, 1e6].
        fy_per_amp: its growth with current, N per A (0, 1e6].
        v0: velocity scale of the tanh yield transition, m/s (0, 10].
        i_max: maximum coil current, A (0, 100].
        tau: coil/field time constant of the first-order lag, s [0, 1]. MR dampers'
            measured response times are of order 10-25 ms (Koo, Goncalves &
            Ahmadian, "A comprehensive analysis of the response time of MR
            dampers", Smart Mater. Struct. 15:351-358, 2006); 15 ms is taken.
    """

    schema_name: ClassVar[str] = "MR damper"

    c0_off: float = number(100.0, unit="N s/m", ge=0.0, le=1e6)
    c0_per_amp: float = number(250.0, unit="N s/(m A)", ge=0.0, le=1e6)
    fy_off: float = number(20.0, unit="N", ge=0.0, le=1e6)
    fy_per_amp: float = number(490.0, unit="N/A", gt=0.0, le=1e6)
    v0: float = number(0.02, unit="m/s", gt=0.0, le=MAX_VELOCITY)
    i_max: float = number(2.0, unit="A", gt=0.0, le=MAX_INPUT)
    tau: float = number(0.015, unit="s", ge=0.0, le=1.0)

    @property
    def max_yield_force(self) -> float:
        """``Fy(I_max)``, N."""
        return self.fy_off + self.fy_per_amp * self.i_max

    @classmethod
    def sized_for(
        cls, max_demand: float, *, margin: float = 2.5, **overrides: float
    ) -> MRDamperParams:
        """Parameters whose full-current yield force is ``margin * max_demand``.

        Args:
            max_demand: the largest force a controller will ask for, N.
            margin: ratio of full-current yield force to ``max_demand`` (>= 1.5).
            overrides: other fields.

        Raises:
            ValueError: ``margin`` below 1.5, or a non-positive demand.
        """
        if not max_demand > 0.0:
            raise UserError(f"max_demand must be positive, got {max_demand}")
        if margin < 1.5:
            raise UserError(f"margin must be at least 1.5, got {margin}")
        base = cls(**overrides)
        fy_per_amp = (margin * max_demand - base.fy_off) / base.i_max
        return cls(**{**base.model_dump(), "fy_per_amp": fy_per_amp})


class MRDamper:
    """The algebraic MR damper: force, inverse and coil lag, vectorised over corners.

    Args:
        params: device parameters (default :class:`MRDamperParams`).
    """

    def __init__(self, params: MRDamperParams | None = None) -> None:
        self.params = MRDamperParams() if params is None else params

    def _parts(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Force magnitude ``A0 + I A1`` at speed ``|v|``: returns ``(A0, A1)``."""
        p = self.params
        speed = np.abs(v)
        shape = np.tanh(speed / p.v0)
        return p.c0_off * speed + p.fy_off * shape, p.c0_per_amp * speed + p.fy_per_amp * shape

    def force(self, current: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Device force ``F(I, v)``; always ``F v <= 0``.

        Args:
            current: coil current, A, shape (4,) or broadcastable; not clipped here.
            v: extension rate, m/s, same shape.

        Returns:
            Force, N (positive pushes the ends apart).
        """
        a0, a1 = self._parts(v)
        return -np.sign(v) * (a0 + np.maximum(current, 0.0) * a1)

    def force_band(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Forces at zero and at full current, ``(F(0, v), F(I_max, v))``, N."""
        return self.force(np.zeros_like(v), v), self.force(np.full_like(v, self.params.i_max), v)

    def current_for(self, desired: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Inverse model: the current that best realises ``desired`` at rate ``v``.

        Where the desired force is dissipative (``desired * v < 0``) the
        current solves ``F(I, v) = desired`` exactly, then saturates to
        ``[0, I_max]``; elsewhere (and at ``v = 0``, where no current changes
        the force) it is 0, the damper's minimum.

        Args:
            desired: desired force, N, shape (4,).
            v: extension rate, m/s, shape (4,).

        Returns:
            Coil current, A, shape (4,), in ``[0, I_max]``.
        """
        a0, a1 = self._parts(v)
        need = -desired * np.sign(v)  # magnitude asked for, > 0 when dissipative
        # a1 below 1e-9 N/A: |v| so small that no current changes the force by a nN
        current = np.divide(need - a0, a1, out=np.zeros_like(a1), where=a1 > 1e-9)
        current = np.where(need > 0.0, current, 0.0)
        return np.clip(current, 0.0, self.params.i_max)

    def lag(self, current: np.ndarray, command: np.ndarray, dt: float) -> np.ndarray:
        """First-order coil lag over ``dt`` with the command held (exact discretisation).

        ``I(t + dt) = command + (I(t) - command) exp(-dt / tau)``; ``tau = 0``
        means no lag.

        Args:
            current: present current, A, shape (4,).
            command: commanded current, A, shape (4,).
            dt: step, s (> 0).

        Returns:
            Current after ``dt``, A, shape (4,).
        """
        tau = self.params.tau
        decay = 0.0 if tau == 0.0 else math.exp(-dt / tau)
        return command + (current - command) * decay


_PER_CM = 100.0  # N/cm -> N/m, N s/cm -> N s/m


class SpencerParams(Schema):
    """Spencer et al. (1997) modified Bouc-Wen parameters, SI units.

    The defaults are the published ones (:meth:`published`). Attributes
    (``u`` the filtered voltage, V): ``c0 = c0a + c0b u`` (N s/m),
    ``k0`` (N/m), ``c1 = c1a + c1b u`` (N s/m), ``k1`` (N/m), ``x0`` (m),
    ``alpha = alpha_a + alpha_b u`` (N/m), ``gamma``, ``beta`` (m^-2),
    ``A`` (-), ``n`` (-), ``eta`` (1/s); every one non-negative and below
    1e9 (``n`` in [1, 10]).
    """

    schema_name: ClassVar[str] = "Spencer damper"

    c0a: float = number(21.0 * _PER_CM, unit="N s/m", gt=0.0, le=1e9)
    c0b: float = number(3.50 * _PER_CM, unit="N s/(m V)", ge=0.0, le=1e9)
    k0: float = number(46.9 * _PER_CM, unit="N/m", ge=0.0, le=1e9)
    c1a: float = number(283.0 * _PER_CM, unit="N s/m", gt=0.0, le=1e9)
    c1b: float = number(2.95 * _PER_CM, unit="N s/(m V)", ge=0.0, le=1e9)
    k1: float = number(5.00 * _PER_CM, unit="N/m", ge=0.0, le=1e9)
    x0: float = number(14.3e-2, unit="m", ge=-10.0, le=10.0)
    alpha_a: float = number(140.0 * _PER_CM, unit="N/m", ge=0.0, le=1e9)
    alpha_b: float = number(695.0 * _PER_CM, unit="N/(m V)", ge=0.0, le=1e9)
    gamma: float = number(363.0e4, unit="m^-2", ge=0.0, le=1e12)  # cm^-2 -> m^-2
    beta: float = number(363.0e4, unit="m^-2", ge=0.0, le=1e12)
    A: float = number(301.0, unit="-", ge=0.0, le=1e9)
    n: float = number(2.0, unit="-", ge=1.0, le=10.0)
    eta: float = number(190.0, unit="1/s", gt=0.0, le=1e9)

    @classmethod
    def published(cls) -> SpencerParams:
        """The parameters of Spencer et al. (1997), Table 1, converted to SI.

        As published (cm-based units): c0a = 21.0 N s/cm, c0b = 3.50 N s/(cm V),
        k0 = 46.9 N/cm, c1a = 283 N s/cm, c1b = 2.95 N s/(cm V), k1 = 5.00 N/cm,
        x0 = 14.3 cm, alpha_a = 140 N/cm, alpha_b = 695 N/(cm V),
        gamma = beta = 363 cm^-2, A = 301, n = 2, eta = 190 s^-1. These are the
        values the paper's Table 1 gives and the MR-damper literature quotes;
        they were transcribed from that literature, not re-identified here.
        """
        return cls()


@dataclasses.dataclass(frozen=True)
class SpencerResponse:
    """A simulated Spencer damper response.

    Attributes:
        t: times, shape (N,), s.
        x: displacement, shape (N,), m.
        xdot: velocity, shape (N,), m/s.
        force: damper force, shape (N,), N (Spencer's sign: resisting ``xdot``).
        y: internal displacement, shape (N,), m.
        z: evolutionary (hysteretic) variable, shape (N,), m.
        u: filtered voltage, shape (N,), V.
    """

    t: np.ndarray
    x: np.ndarray
    xdot: np.ndarray
    force: np.ndarray
    y: np.ndarray
    z: np.ndarray
    u: np.ndarray


class SpencerBoucWen:
    """Spencer et al.'s (1997) modified Bouc-Wen MR damper model.

    State ``(y, z, u)``::

        y' = (alpha z + c0 x' + k0 (x - y)) / (c0 + c1)
        z' = -gamma |x' - y'| z |z|^(n-1) - beta (x' - y') |z|^n + A (x' - y')
        u' = -eta (u - v)
        F  = c1 y' + k1 (x - x0)

    Here ``F`` is Spencer's damper force, positive when it resists a positive
    ``x'`` (so ``-F`` is the force in the project's convention when ``x`` is
    the extension). The ``z`` equation is stiff (rates of order 1e4 1/s at
    0.2 m/s), hence a stiff-capable integrator in :meth:`simulate`; the explicit
    fixed-step :meth:`simulate_fixed_step` is the slow, obvious reference.

    Args:
        params: model parameters (default :meth:`SpencerParams.published`).
    """

    def __init__(self, params: SpencerParams | None = None) -> None:
        self.params = SpencerParams.published() if params is None else params

    def _ydot(self, y: float, z: float, u: float, x: float, xdot: float) -> float:
        p = self.params
        c0 = p.c0a + p.c0b * u
        c1 = p.c1a + p.c1b * u
        alpha = p.alpha_a + p.alpha_b * u
        return (alpha * z + c0 * xdot + p.k0 * (x - y)) / (c0 + c1)

    def derivatives(self, state: np.ndarray, x: float, xdot: float, voltage: float) -> np.ndarray:
        """Time derivative of ``(y, z, u)``.

        Args:
            state: ``(y m, z m, u V)``, shape (3,).
            x: piston displacement, m.
            xdot: piston velocity, m/s.
            voltage: commanded voltage, V.

        Returns:
            Shape (3,).
        """
        p = self.params
        y, z, u = state
        ydot = self._ydot(y, z, u, x, xdot)
        rel = xdot - ydot
        az = abs(z)
        zdot = -p.gamma * abs(rel) * z * az ** (p.n - 1.0) - p.beta * rel * az**p.n + p.A * rel
        return np.array([ydot, zdot, -p.eta * (u - voltage)])

    def force(self, state: np.ndarray, x: float, xdot: float) -> float:
        """Damper force ``c1 y' + k1 (x - x0)``, N, Spencer's sign."""
        p = self.params
        y, z, u = state
        return (p.c1a + p.c1b * u) * self._ydot(y, z, u, x, xdot) + p.k1 * (x - p.x0)

    def _response(self, t, states, x_fn, xdot_fn) -> SpencerResponse:
        x = np.array([x_fn(ti) for ti in t])
        xdot = np.array([xdot_fn(ti) for ti in t])
        force = np.array([self.force(s, xi, vi) for s, xi, vi in zip(states, x, xdot, strict=True)])
        return SpencerResponse(
            t=t, x=x, xdot=xdot, force=force, y=states[:, 0], z=states[:, 1], u=states[:, 2]
        )

    def simulate(
        self,
        t: np.ndarray,
        x_fn: Callable[[float], float],
        xdot_fn: Callable[[float], float],
        voltage: float,
        *,
        u0: float | None = None,
        rtol: float = 1e-7,
        atol: float = 1e-10,
        max_step: float = 1e-3,
        method: str = "LSODA",
    ) -> SpencerResponse:
        """Response to a prescribed motion and a constant voltage (stiff-switching LSODA).

        Args:
            t: output times, increasing, shape (N,), s; integration starts at ``t[0]``
                from ``y = x(t0)``, ``z = 0``.
            x_fn: displacement ``x(t)``, m.
            xdot_fn: its derivative, m/s.
            voltage: commanded voltage, V.
            u0: initial filtered voltage, V; default ``voltage`` (settled).
            rtol: relative tolerance.
            atol: absolute tolerance.
            max_step: largest step, s.
            method: :func:`scipy.integrate.solve_ivp` method (LSODA switches to a
                stiff method when the ``z`` equation demands it).

        Returns:
            The response at ``t``.

        Raises:
            RuntimeError: the integrator failed.
        """
        t = np.asarray(t, dtype=float)
        s0 = np.array([x_fn(t[0]), 0.0, voltage if u0 is None else u0])

        def rhs(ti: float, s: np.ndarray) -> np.ndarray:
            return self.derivatives(s, x_fn(ti), xdot_fn(ti), voltage)

        from scipy.integrate import solve_ivp  # here: 0.25 s of import no run needs

        sol = solve_ivp(
            rhs, (t[0], t[-1]), s0, method=method, t_eval=t, rtol=rtol, atol=atol,
            max_step=max_step,
        )  # fmt: skip
        if not sol.success:
            raise RuntimeError(f"Spencer model integration failed: {sol.message}")
        return self._response(t, sol.y.T, x_fn, xdot_fn)

    def simulate_fixed_step(
        self,
        t_end: float,
        dt: float,
        x_fn: Callable[[float], float],
        xdot_fn: Callable[[float], float],
        voltage: float,
        *,
        u0: float | None = None,
    ) -> SpencerResponse:
        """Reference: classical RK4 with a fixed small step from ``t = 0``.

        Args:
            t_end: final time, s.
            dt: step, s (stable below about 1e-4 s for the published parameters).
            x_fn: displacement ``x(t)``, m.
            xdot_fn: velocity, m/s.
            voltage: commanded voltage, V.
            u0: initial filtered voltage, V; default ``voltage``.

        Returns:
            The response at ``0, dt, 2 dt, ...``.
        """
        steps = round(t_end / dt)
        t = np.arange(steps + 1) * dt
        states = np.empty((steps + 1, 3))
        s = np.array([x_fn(0.0), 0.0, voltage if u0 is None else u0])
        states[0] = s
        f = self.derivatives
        for k in range(steps):
            tk = t[k]
            th = tk + 0.5 * dt
            t1 = tk + dt
            k1 = f(s, x_fn(tk), xdot_fn(tk), voltage)
            k2 = f(s + 0.5 * dt * k1, x_fn(th), xdot_fn(th), voltage)
            k3 = f(s + 0.5 * dt * k2, x_fn(th), xdot_fn(th), voltage)
            k4 = f(s + dt * k3, x_fn(t1), xdot_fn(t1), voltage)
            s = s + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            states[k + 1] = s
        return self._response(t, states, x_fn, xdot_fn)

    def sinusoid_loop(
        self,
        voltage: float,
        *,
        freq_hz: float = 2.5,
        amplitude: float = 0.015,
        cycles: int = 3,
        samples_per_cycle: int = 400,
    ) -> SpencerResponse:
        """Steady force loop under ``x = amplitude sin(2 pi f t)`` (Spencer's test: 2.5 Hz, 1.5 cm).

        Args:
            voltage: constant voltage, V.
            freq_hz: frequency, Hz.
            amplitude: displacement amplitude, m.
            cycles: cycles simulated; only the last one is returned.
            samples_per_cycle: output samples per cycle.

        Returns:
            The last cycle of the response.
        """
        w = 2.0 * math.pi * freq_hz
        period = 1.0 / freq_hz
        t = np.linspace(0.0, cycles * period, cycles * samples_per_cycle + 1)
        resp = self.simulate(
            t, lambda ti: amplitude * math.sin(w * ti), lambda ti: amplitude * w * math.cos(w * ti),
            voltage,
        )  # fmt: skip
        last = t >= (cycles - 1) * period - 1e-12
        return SpencerResponse(
            **{f.name: getattr(resp, f.name)[last] for f in dataclasses.fields(resp)}
        )


__all__ = [
    "MRDamper",
    "MRDamperParams",
    "SpencerBoucWen",
    "SpencerParams",
    "SpencerResponse",
]
