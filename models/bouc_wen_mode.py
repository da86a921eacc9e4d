"""An ``mr`` damper mode whose device is Spencer's Bouc-Wen model, for the closed loop.

Per control step (``deliver``), corner by corner:

1. *Inverse at the present state.* With the hysteretic state ``(y, z)`` and
   the extension ``x`` held, the force at filtered input ``u`` is
   ``F(u) = -(c1(u) (alpha(u) z + c0(u) v + k0 (x - y)) / (c0(u) + c1(u)) + k1 x)``,
   so ``F(u) = desired`` is a quadratic in ``u``; the command is its root in
   ``[0, u_max]``, or the end of that range whose force is nearest the
   desired one (the damper's minimum or maximum).
2. *Filter.* Spencer's first-order input filter ``u' = -eta (u - u_cmd)``,
   integrated exactly per substep (the counterpart of the algebraic model's
   coil lag: with ``eta`` large it reduces to the static inverse).
3. *State.* ``(y, z)`` integrated over the step with substeps of at most
   :data:`MAX_SUBSTEP` (linearly implicit Euler, as the fit's
   :func:`models.damper_fit.bouc_wen_forces`), ``v`` held, ``x`` moving with it.
4. *Force* at the step's end.

The extension ``x`` is integrated from the rates the runner gives (it starts
at 0, the static position); the gas-spring preload ``k1 x0`` is left out: it
is a constant force that the static equilibrium carries (the car's springs
are taken as trimmed for it), so at rest the mode's force is zero. The
Bouc-Wen force is not strictly dissipative (``k1`` and ``k0`` store energy).

:meth:`BoucWenDamperMode.deliver` runs on plain floats (numpy's per-call cost
dominates on four corners); :meth:`BoucWenDamperMode.deliver_reference` is
the obvious numpy form with a bracketing root finder for the inverse; the
two agree to rounding (tested).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

from models.conventions import N_CORNERS
from models.mr_damper import SpencerParams

MAX_SUBSTEP = 1e-4
"""s: the step of the fit's integrator whose force error is 3e-4 of the RMS force."""


class BoucWenDamperMode:
    """The desired force realised by a Bouc-Wen MR damper with an input limit and filter.

    Args:
        params: the device (:class:`SpencerParams`, e.g. from a device file).
        u_max: the input's limit (V, or A for a current-driven fit), > 0.
    """

    mode = "mr"
    model = "bouc-wen"

    def __init__(self, params: SpencerParams, *, u_max: float) -> None:
        if not (math.isfinite(u_max) and u_max > 0):
            raise ValueError(f"u_max must be a positive number, got {u_max}")
        self.params = params
        self.u_max = float(u_max)
        self._cache: tuple[float, int, float, float] = (-1.0, 1, 0.0, 1.0)
        self.reset()

    def reset(self) -> None:
        """Rest: ``x = y = z = 0`` and zero input."""
        self._state = [[0.0, 0.0, 0.0, 0.0] for _ in range(N_CORNERS)]  # x, y, z, u
        self.current = np.zeros(N_CORNERS)

    def _substeps(self, dt: float) -> tuple[int, float, float]:
        if self._cache[0] != dt:
            m = max(1, math.ceil(dt / MAX_SUBSTEP - 1e-9))
            h = dt / m
            self._cache = (dt, m, h, math.exp(-self.params.eta * h))
        return self._cache[1], self._cache[2], self._cache[3]

    # --- the plain-float hot path ----------------------------------------------------------

    def _force_at(self, u: float, x: float, y: float, z: float, v: float) -> float:
        p = self.params
        c0 = p.c0a + p.c0b * u
        c1 = p.c1a + p.c1b * u
        return -(c1 * ((p.alpha_a + p.alpha_b * u) * z + c0 * v + p.k0 * (x - y)) / (c0 + c1)
                 + p.k1 * x)  # fmt: skip

    def _command(self, desired: float, x: float, y: float, z: float, v: float) -> float:
        """The input in ``[0, u_max]`` whose force at this state is nearest ``desired``."""
        p = self.params
        u_max = self.u_max
        # c1(u) N(u) = G D(u) with N = n0 + n1 u, D = d0 + d1 u, G = -desired - k1 x
        n0 = p.alpha_a * z + p.c0a * v + p.k0 * (x - y)
        n1 = p.alpha_b * z + p.c0b * v
        g = -desired - p.k1 * x
        qa = p.c1b * n1
        qb = p.c1a * n1 + p.c1b * n0 - g * (p.c0b + p.c1b)
        qc = p.c1a * n0 - g * (p.c0a + p.c1a)
        best, best_err = 0.0, abs(self._force_at(0.0, x, y, z, v) - desired)
        err = abs(self._force_at(u_max, x, y, z, v) - desired)
        if err < best_err:
            best, best_err = u_max, err
        roots: tuple[float, ...] = ()
        if qa != 0.0:
            disc = qb * qb - 4.0 * qa * qc
            if disc >= 0.0:
                # the numerically stable pair of roots
                s = -0.5 * (qb + math.copysign(math.sqrt(disc), qb))
                roots = (s / qa, qc / s) if s != 0.0 else (0.0,)
        elif qb != 0.0:
            roots = (-qc / qb,)
        for root in roots:
            if 0.0 < root < u_max:
                err = abs(self._force_at(root, x, y, z, v) - desired)
                if err < best_err:
                    best, best_err = root, err
        return best

    def deliver(
        self, u_cmd: np.ndarray, ext_rate: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Inverse, filter, state over the step, force (:meth:`models.damper.Damper.deliver`).

        Returns:
            ``(force N, filtered input u)``, shape (4,) each; ``u`` is in the
            device's input unit (V, or A).
        """
        p = self.params
        m, h, decay = self._substeps(dt)
        c0a, c0b, c1a, c1b, k0, _k1 = p.c0a, p.c0b, p.c1a, p.c1b, p.k0, p.k1
        al_a, al_b, gamma, beta, A, n = p.alpha_a, p.alpha_b, p.gamma, p.beta, p.A, p.n
        square = n == 2.0
        forces, inputs = [], []
        for desired, v, state in zip(u_cmd.tolist(), ext_rate.tolist(), self._state, strict=True):
            x, y, z, u = state
            command = self._command(desired, x, y, z, v)
            for _ in range(m):
                u = command + (u - command) * decay
                x += v * h
                c0 = c0a + c0b * u
                c1 = c1a + c1b * u
                inv_d = 1.0 / (c0 + c1)
                b = (al_a + al_b * u) * inv_d
                kd = k0 * inv_d
                ydot = b * z + c0 * inv_d * v + kd * (x - y)
                r = v - ydot
                az = abs(z)
                azn1 = az if square else az ** (n - 1.0)
                sr = 1.0 if r > 0.0 else (-1.0 if r < 0.0 else 0.0)
                sz = 1.0 if z > 0.0 else (-1.0 if z < 0.0 else 0.0)
                zdot = A * r - (gamma * abs(r) * z + beta * r * az) * azn1
                dgdr = A - (gamma * sr * z + beta * az) * azn1
                dgdz = -n * azn1 * (gamma * abs(r) + beta * r * sz)
                one_a = 1.0 + h * kd
                one_d = 1.0 - h * (dgdz - dgdr * b)
                scale = h / (one_a * one_d - h * h * b * kd * dgdr)
                y, z = (
                    y + scale * (ydot * one_d + h * b * zdot),
                    z + scale * (zdot * one_a + h * kd * dgdr * ydot),
                )
            state[0], state[1], state[2], state[3] = x, y, z, u
            forces.append(self._force_at(u, x, y, z, v))
            inputs.append(u)
        self.current = np.array(inputs)
        return np.array(forces), self.current

    # --- the obvious reference ---------------------------------------------------------------

    def _forces_np(self, u, x, y, z, v) -> np.ndarray:
        p = self.params
        c0 = p.c0a + p.c0b * u
        c1 = p.c1a + p.c1b * u
        ydot = ((p.alpha_a + p.alpha_b * u) * z + c0 * v + p.k0 * (x - y)) / (c0 + c1)
        return -(c1 * ydot + p.k1 * x)

    def deliver_reference(
        self, u_cmd: np.ndarray, ext_rate: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """:meth:`deliver` in numpy, the inverse by Brent's method on ``F(u) - desired``."""
        p = self.params
        m, h, decay = self._substeps(dt)
        st = np.array(self._state)
        x, y, z, u = st.T
        v = np.asarray(ext_rate, dtype=float)
        desired = np.asarray(u_cmd, dtype=float)
        command = np.empty(N_CORNERS)
        for i in range(N_CORNERS):

            def miss(ui: float, i: int = i) -> float:
                return float(self._forces_np(ui, x[i], y[i], z[i], v[i]) - desired[i])

            lo, hi = miss(0.0), miss(self.u_max)
            if lo * hi < 0.0:
                command[i] = brentq(miss, 0.0, self.u_max, xtol=1e-14, rtol=1e-15)
            else:
                command[i] = 0.0 if abs(lo) <= abs(hi) else self.u_max
        for _ in range(m):
            u = command + (u - command) * decay
            x = x + v * h
            c0 = p.c0a + p.c0b * u
            c1 = p.c1a + p.c1b * u
            alpha = p.alpha_a + p.alpha_b * u
            ydot = (alpha * z + c0 * v + p.k0 * (x - y)) / (c0 + c1)
            r = v - ydot
            az = np.abs(z)
            zdot = -p.gamma * np.abs(r) * z * az ** (p.n - 1) - p.beta * r * az**p.n + p.A * r
            # Jacobian of (ydot, zdot) in (y, z); zdot depends on z also through r
            jyy = -p.k0 / (c0 + c1)
            jyz = alpha / (c0 + c1)
            dzdr = p.A - p.gamma * np.sign(r) * z * az ** (p.n - 1) - p.beta * az**p.n
            dzdz = -p.n * az ** (p.n - 1) * (p.gamma * np.abs(r) + p.beta * r * np.sign(z))
            jac = np.array([[jyy, jyz], [-dzdr * jyy, dzdz - dzdr * jyz]])  # (2, 2, 4)
            rhs = h * np.array([ydot, zdot])
            step = np.linalg.solve(np.eye(2)[None] - h * jac.transpose(2, 0, 1), rhs.T[..., None])[
                ..., 0
            ]
            y, z = y + step[:, 0], z + step[:, 1]
        self._state = np.column_stack([x, y, z, u]).tolist()
        self.current = u.copy()
        return self._forces_np(u, x, y, z, v), self.current


__all__ = ["MAX_SUBSTEP", "BoucWenDamperMode"]
