"""Damper modes: how a controller's desired force becomes the force the car feels.

Every controller outputs *desired* corner forces (:mod:`controllers.base`).
A damper mode realises them, once per control step:

* ``ideal`` -- applied as computed: a force source, the paper's idealisation
  (a Simulink model with a force input). It may deliver power to the car.
* ``clipped`` -- applied only where it dissipates (``u * d' <= 0``); elsewhere
  the damper's minimum, zero controllable force.
* ``mr`` -- through the MR damper: inverse model -> coil current clipped to
  ``[0, I_max]`` -> first-order coil lag -> device force
  (:class:`models.mr_damper.MRDamper`). The device has a small off-state force
  even at zero current.

In every mode the passive spring and damper of the vehicle stay in parallel
(``docs/paper.md``, "The passive suspension"); the force returned here is only the
controllable part. Signs: :mod:`models.conventions` (``u`` > 0 pushes the
body up and the wheel down; the damper delivers power ``u * d'`` to the car).
"""

from __future__ import annotations

import math
from typing import Any, ClassVar, Literal, Protocol, get_args, runtime_checkable

import numpy as np
import pydantic

from models.conventions import N_CORNERS
from models.errors import UserError
from models.mr_damper import MRDamper, MRDamperParams
from models.schema import Schema

DamperModeName = Literal["ideal", "clipped", "mr"]
DAMPER_MODES: tuple[str, ...] = get_args(DamperModeName)


class DamperSpec(Schema):
    """A scenario's damper: ``damper = "mr"``, or a table ``[damper] mode = "mr"``
    with an optional ``[damper.device]`` table of :class:`MRDamperParams` (mode ``mr`` only).

    Attributes:
        mode: one of :data:`DAMPER_MODES`.
        device: the MR device's parameters (None: the defaults).
    """

    schema_name: ClassVar[str] = "damper"
    mode: DamperModeName = "ideal"
    device: MRDamperParams | None = None

    @pydantic.model_validator(mode="before")
    @classmethod
    def _from_name(cls, data: Any) -> Any:
        return {"mode": data} if isinstance(data, str) else data

    @pydantic.model_validator(mode="after")
    def _device_needs_mr(self) -> DamperSpec:
        if self.device is not None and self.mode != "mr":
            raise ValueError(f"a [damper.device] table needs mode 'mr', got mode {self.mode!r}")
        return self

    def build(self) -> Damper:
        """A fresh damper of this mode."""
        return make_damper(self.mode, mr_params=self.device)


@runtime_checkable
class Damper(Protocol):
    """A damper mode, called once per control step by the runners."""

    mode: str

    def reset(self) -> None:
        """Return to the initial state (zero coil current)."""

    def deliver(
        self, u_cmd: np.ndarray, ext_rate: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Realise desired forces over one step.

        Args:
            u_cmd: desired forces, shape (4,), N.
            ext_rate: extension rates ``d'`` at this step, shape (4,), m/s.
            dt: control step, s.

        Returns:
            ``(force, current)``: the force the car feels during the step,
            shape (4,), N, and the coil current, shape (4,), A (``None`` when
            the mode has no coil).
        """


def delivered_power(force: np.ndarray, ext_rate: np.ndarray) -> np.ndarray:
    """Power the damper force delivers to the car, ``u * d'``, W (<= 0 when dissipating)."""
    return force * ext_rate


class IdealDamper:
    """The paper's idealisation: the desired force is applied exactly."""

    mode = "ideal"

    def reset(self) -> None:
        """No state."""

    def deliver(
        self, u_cmd: np.ndarray, ext_rate: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """``force = u_cmd`` (see :meth:`Damper.deliver`)."""
        return np.array(u_cmd, dtype=float), None


class ClippedDamper:
    """A perfect semi-active damper: any dissipative force, nothing else.

    Where ``u_cmd * d' > 0`` (the force would push energy in) the damper gives
    its minimum: zero controllable force, the passive damper remaining.
    """

    mode = "clipped"

    def reset(self) -> None:
        """No state."""

    def deliver(
        self, u_cmd: np.ndarray, ext_rate: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """``force = u_cmd`` where ``u_cmd * d' <= 0``, else 0 (see :meth:`Damper.deliver`)."""
        u_cmd = np.asarray(u_cmd, dtype=float)
        return u_cmd * (u_cmd * ext_rate <= 0.0), None


class MRDamperMode:
    """The desired force realised by an MR damper with current limits and coil lag.

    Per step: ``I_cmd = inverse(u_cmd, d')`` (clipped to ``[0, I_max]``), the
    coil current relaxes towards it over ``dt`` (exact first-order lag), and
    the force is the device's at the *new* current and this step's ``d'``. With
    ``tau = 0`` this reduces to the static inverse: the desired force is met
    wherever it lies in the achievable band.

    Args:
        device: the MR damper (default :class:`MRDamper` with its default, car-sized params).
    """

    mode = "mr"

    def __init__(self, device: MRDamper | None = None) -> None:
        self.device = MRDamper() if device is None else device
        p = self.device.params
        self._p = (p.c0_off, p.c0_per_amp, p.fy_off, p.fy_per_amp, 1.0 / p.v0, p.i_max)
        self._decay: tuple[float, float] = (-1.0, 1.0)  # (dt, exp(-dt / tau)) cache
        self.reset()

    def reset(self) -> None:
        """Zero coil current."""
        self.current = np.zeros(N_CORNERS)
        self._current_list = [0.0] * N_CORNERS

    def deliver(
        self, u_cmd: np.ndarray, ext_rate: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Inverse model, current limits, coil lag, device force (see :meth:`Damper.deliver`).

        The hot path: the same arithmetic as :meth:`deliver_reference` on plain
        floats, corner by corner (numpy's per-call cost dominates on arrays of
        four); the two agree to rounding (tested).
        """
        c0_off, c0_amp, fy_off, fy_amp, inv_v0, i_max = self._p
        if self._decay[0] != dt:
            tau = self.device.params.tau
            self._decay = (dt, 0.0 if tau == 0.0 else math.exp(-dt / tau))
        decay = self._decay[1]
        tanh = math.tanh
        forces, currents = [], []
        for u, v, i_now in zip(u_cmd.tolist(), ext_rate.tolist(), self._current_list, strict=True):
            # The force opposes v, so with s = sign(v) the demand it can meet is
            # -s u, and F = -s (a0 + I a1); the branches spell out s = +1, -1, 0.
            if v > 0.0:
                shape = tanh(v * inv_v0)
                a0 = c0_off * v + fy_off * shape
                a1 = c0_amp * v + fy_amp * shape
                command = (-u - a0) / a1 if -u > a0 and a1 > 1e-9 else 0.0
            elif v < 0.0:
                shape = tanh(-v * inv_v0)
                a0 = -c0_off * v + fy_off * shape
                a1 = -c0_amp * v + fy_amp * shape
                command = (u - a0) / a1 if u > a0 and a1 > 1e-9 else 0.0
            else:  # no current changes the force at rest: the damper's minimum
                a0 = a1 = command = 0.0
            if command > i_max:
                command = i_max
            # A convex combination of non-negative currents: never negative.
            i_new = command + (i_now - command) * decay
            currents.append(i_new)
            force = a0 + i_new * a1
            forces.append(-force if v > 0.0 else force)
        self._current_list = currents
        # A new array each call, never written in place: safe to hand out.
        self.current = np.array(currents)
        return np.array(forces), self.current

    def deliver_reference(
        self, u_cmd: np.ndarray, ext_rate: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """The obvious vectorised form of :meth:`deliver`, through :class:`MRDamper`."""
        command = self.device.current_for(np.asarray(u_cmd, dtype=float), ext_rate)
        self.current = self.device.lag(self.current, command, dt)
        self._current_list = self.current.tolist()
        return self.device.force(self.current, ext_rate), self.current.copy()


def make_damper(mode: str, *, mr_params: MRDamperParams | None = None) -> Damper:
    """A fresh damper for ``mode``.

    Args:
        mode: one of :data:`DAMPER_MODES`.
        mr_params: MR device parameters for ``mr`` (default :class:`MRDamperParams`).

    Raises:
        UserError: an unknown mode (named, with the valid ones).
    """
    if mode == "ideal":
        return IdealDamper()
    if mode == "clipped":
        return ClippedDamper()
    if mode == "mr":
        return MRDamperMode(MRDamper(mr_params))
    raise UserError(f"unknown damper mode {mode!r} (valid: {', '.join(DAMPER_MODES)})")


__all__ = [
    "DAMPER_MODES",
    "ClippedDamper",
    "Damper",
    "DamperSpec",
    "IdealDamper",
    "MRDamperMode",
    "delivered_power",
    "make_damper",
]
