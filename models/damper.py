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

Topology (docs/paper.md, "Damper topology"):

* ``parallel`` (the paper's, the default): the passive spring and damper of
  the vehicle stay; the force returned here is only the controllable part,
  added to them.
* ``replace``: the plant has no passive damper ``c_s`` (only the spring); the
  damper here is the only one, so its minimum (zero for ``clipped``, the
  device's off-state for ``mr``) is the car's minimum damping. A controller
  whose output is a force *added to* the passive damper (the paper's fuzzy
  controller, ``passive`` itself, whose zero means "the passive damper
  alone", and LQR, designed on the model with ``c_s``) has the passive force
  it replaces, ``-c_s d'``, added to its demand (:class:`ReplacingDamper`);
  the other laws (skyhook, groundhook, hybrid, ADD, SH-ADD) already ask for a
  whole damper force and are realised as asked.
  Controllers say which they are with the attribute ``adds_to_passive``.

Signs: :mod:`models.conventions` (``u`` > 0 pushes the body up and the wheel
down; the damper delivers power ``u * d'`` to the car).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, ClassVar, Literal, Protocol, get_args, runtime_checkable

import numpy as np
import pydantic

from models.conventions import N_CORNERS
from models.errors import UserError
from models.mr_damper import MRDamper, MRDamperParams
from models.schema import Schema, nested_error

DamperModeName = Literal["ideal", "clipped", "mr"]
DAMPER_MODES: tuple[str, ...] = get_args(DamperModeName)
TopologyName = Literal["parallel", "replace"]
TOPOLOGIES: tuple[str, ...] = get_args(TopologyName)

REPLACE_DEVICE = MRDamperParams(c0_off=100.0, c0_per_amp=400.0, fy_off=10.0, fy_per_amp=490.0)
"""The MR device sized for topology ``replace`` (docs/paper.md, "Damper topology").

Off-state (0 A): ``100 v + 10 tanh(v / 0.02)`` N, an effective damping of
100-200 N s/m above 0.1 m/s: 30-55 % of the paper's front ``c_s`` (348 N s/m)
and 13-25 % of the rear (782 N s/m), the 25-50 % a production MR damper's
off-state gives against the passive damper it replaces. On-state
(2 A): ``900 v + 990 tanh(v / 0.02)`` N: its viscous part alone (900 N s/m)
is above the paper's ``c_s`` at every corner and speed, and the yield force
keeps the band wide at low speed (the default device's 1000 N at full current,
2.5x the largest fuzzy demand). Dynamic range (on/off force at 0.3 m/s):
about 30, within the 10-100 MR dampers show. The coil lag is the default 15 ms.
"""


class DamperSpec(Schema):
    """A scenario's damper: ``damper = "mr"``, or a table ``[damper]`` with ``mode``,
    ``topology`` and, in mode ``mr`` only, the device: an inline ``[damper.device]``
    table of :class:`MRDamperParams` or ``device = "DEVICE.toml"``, a device file
    (:mod:`models.device`, e.g. written by ``suspension fit-damper``).

    Attributes:
        mode: one of :data:`DAMPER_MODES`.
        topology: one of :data:`TOPOLOGIES` (``parallel``, the paper's, by default).
        device: the MR device's parameters, or the path of a device file (None:
            the defaults of the topology).
    """

    schema_name: ClassVar[str] = "damper"
    mode: DamperModeName = "ideal"
    topology: TopologyName = "parallel"
    device: MRDamperParams | str | None = None

    @pydantic.model_validator(mode="before")
    @classmethod
    def _from_name(cls, data: Any) -> Any:
        return {"mode": data} if isinstance(data, str) else data

    @pydantic.field_validator("device")
    @classmethod
    def _device_file_loads(cls, device: Any) -> Any:
        if isinstance(device, str):
            from models.device import load_device

            try:
                load_device(device)
            except UserError as exc:
                raise nested_error(exc) from None
        return device

    @pydantic.model_validator(mode="after")
    def _device_needs_mr(self) -> DamperSpec:
        if self.device is not None and self.mode != "mr":
            raise ValueError(f"a damper device needs mode 'mr', got mode {self.mode!r}")
        return self

    def build(
        self, *, c_passive: np.ndarray | None = None, adds_to_passive: bool = False
    ) -> Damper:
        """A fresh damper of this mode and topology (the arguments as :func:`make_damper`'s)."""
        if isinstance(self.device, str):
            from models.device import load_device

            inner = load_device(self.device).damper()
            if self.topology == "parallel":
                return inner
            return ReplacingDamper(
                inner, _need_c_passive(c_passive), adds_to_passive=adds_to_passive
            )
        return make_damper(
            self.mode,
            mr_params=self.device,
            topology=self.topology,
            c_passive=c_passive,
            adds_to_passive=adds_to_passive,
        )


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


class CornerDamper(Protocol):
    """A damper mode offered on plain floats as well (``ideal``, ``clipped``, ``mr``,
    and ``replace`` around one of them). Not runtime-checkable: ``replace`` offers
    it only where its inner mode does (``hasattr`` tells; ``isinstance`` on Python
    3.12+ would not).

    ``deliver_corners(u.tolist(), d.tolist(), dt)`` returns, as lists, what
    ``deliver(u, d, dt)`` returns, bit for bit, and moves the mode's state the
    same way (tested): the runner's float path (``sim.runner``) calls it with
    a :class:`controllers.base.CornerLaw`.
    """

    def deliver_corners(
        self, u_cmd: list[float], ext_rate: list[float], dt: float
    ) -> tuple[list[float], list[float] | None]:
        """:meth:`Damper.deliver` on 4-lists: ``(force, current or None)``."""


def delivered_power(force: np.ndarray, ext_rate: np.ndarray) -> np.ndarray:
    """Power the damper force delivers to the car, ``u * d'``, W (<= 0 when dissipating)."""
    return force * ext_rate


class IdealDamper:
    """The paper's idealisation: the desired force is applied exactly."""

    mode = "ideal"
    topology = "parallel"

    def reset(self) -> None:
        """No state."""

    def deliver(
        self, u_cmd: np.ndarray, ext_rate: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """``force = u_cmd`` (see :meth:`Damper.deliver`)."""
        return np.array(u_cmd, dtype=float), None

    def deliver_corners(
        self, u_cmd: list[float], ext_rate: list[float], dt: float
    ) -> tuple[list[float], None]:
        """:meth:`deliver` on floats (:class:`CornerDamper`); ``u_cmd`` itself, never modified."""
        return u_cmd, None


class ClippedDamper:
    """A perfect semi-active damper: any dissipative force, nothing else.

    Where ``u_cmd * d' > 0`` (the force would push energy in) the damper gives
    its minimum: zero controllable force, the passive damper remaining.
    """

    mode = "clipped"
    topology = "parallel"

    def reset(self) -> None:
        """No state."""

    def deliver(
        self, u_cmd: np.ndarray, ext_rate: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """``force = u_cmd`` where ``u_cmd * d' <= 0``, else 0 (see :meth:`Damper.deliver`)."""
        u_cmd = np.asarray(u_cmd, dtype=float)
        return u_cmd * (u_cmd * ext_rate <= 0.0), None

    def deliver_corners(
        self, u_cmd: list[float], ext_rate: list[float], dt: float
    ) -> tuple[list[float], None]:
        """:meth:`deliver` on floats (:class:`CornerDamper`): the same products
        (a bool times a float, as numpy's), so the same signed zeros."""
        return [u * (u * v <= 0.0) for u, v in zip(u_cmd, ext_rate, strict=True)], None


def coil_decay(dt: float, tau: float) -> float:
    """The MR coil's first-order lag over ``dt``: ``exp(-dt / tau)``, 0 with none (tau 0)."""
    return 0.0 if tau == 0.0 else math.exp(-dt / tau)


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
    topology = "parallel"

    def __init__(self, device: MRDamper | None = None) -> None:
        self.device = MRDamper() if device is None else device
        p = self.device.params
        self.corner_params = (p.c0_off, p.c0_per_amp, p.fy_off, p.fy_per_amp, 1.0 / p.v0, p.i_max)
        """What :meth:`deliver_corners` reads of the device, in this order (the batch's
        compiled kernel reads the same columns: ``sim.batch.stacked.StackedMR``)."""
        self._decay: tuple[float, float] = (-1.0, 1.0)  # (dt, coil_decay(dt, tau)) cache
        self.reset()

    def reset(self) -> None:
        """Zero coil current."""
        self._current_list = [0.0] * N_CORNERS

    @property
    def current(self) -> np.ndarray:
        """Coil current now, shape (4,), A (a copy)."""
        return np.array(self._current_list)

    @current.setter
    def current(self, value: np.ndarray) -> None:
        self._current_list = np.asarray(value, dtype=float).tolist()

    def deliver(
        self, u_cmd: np.ndarray, ext_rate: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Inverse model, current limits, coil lag, device force (see :meth:`Damper.deliver`).

        :meth:`deliver_corners` on arrays: the same arithmetic as
        :meth:`deliver_reference` on plain floats, corner by corner (numpy's
        per-call cost dominates on arrays of four); the two agree to rounding
        (tested). Both arrays are new each call, never written in place.
        """
        forces, currents = self.deliver_corners(u_cmd.tolist(), ext_rate.tolist(), dt)
        return np.array(forces), np.array(currents)

    def deliver_corners(
        self, u_cmd: list[float], ext_rate: list[float], dt: float
    ) -> tuple[list[float], list[float]]:
        """:meth:`deliver` on 4-lists of floats (:class:`CornerDamper`), the hot path."""
        c0_off, c0_amp, fy_off, fy_amp, inv_v0, i_max = self.corner_params
        if self._decay[0] != dt:
            self._decay = (dt, coil_decay(dt, self.device.params.tau))
        decay = self._decay[1]
        tanh = math.tanh
        forces, currents = [], []
        for u, v, i_now in zip(u_cmd, ext_rate, self._current_list, strict=True):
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
        return forces, currents

    def deliver_reference(
        self, u_cmd: np.ndarray, ext_rate: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """The obvious vectorised form of :meth:`deliver`, through :class:`MRDamper`."""
        command = self.device.current_for(np.asarray(u_cmd, dtype=float), ext_rate)
        current = self.device.lag(self.current, command, dt)  # a new array: kept as a list
        self.current = current
        return self.device.force(current, ext_rate), current


class ReplacingDamper:
    """Topology ``replace``: a damper mode that is the car's only damper.

    Args:
        inner: the damper mode that realises the demand.
        c_passive: the passive damping it replaces, shape (4,), N s/m.
        adds_to_passive: the controller's output is a force added to the
            passive damper (``fuzzy``, ``passive``): the demand becomes
            ``u - c_passive d'``; otherwise the output is the whole force.
    """

    topology = "replace"

    def __init__(self, inner: Damper, c_passive: np.ndarray, *, adds_to_passive: bool) -> None:
        self.inner = inner
        self.mode = inner.mode
        self.c_passive = np.asarray(c_passive, dtype=float)
        self.adds_to_passive = adds_to_passive

    def reset(self) -> None:
        """Reset the inner mode."""
        self.inner.reset()

    def deliver(
        self, u_cmd: np.ndarray, ext_rate: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """The inner mode's force for the whole-damper demand (see :meth:`Damper.deliver`)."""
        demand = u_cmd - self.c_passive * ext_rate if self.adds_to_passive else u_cmd
        return self.inner.deliver(demand, ext_rate, dt)

    @property
    def deliver_corners(
        self,
    ) -> Callable[[list[float], list[float], float], tuple[list[float], list[float] | None]]:
        """:meth:`deliver` on floats (:class:`CornerDamper`) where the inner mode has it
        (an ``AttributeError`` where it has not, so ``hasattr`` says so)."""
        inner = self.inner.deliver_corners
        if not self.adds_to_passive:
            return inner
        c_passive = self.c_passive.tolist()

        def deliver_corners(
            u_cmd: list[float], ext_rate: list[float], dt: float
        ) -> tuple[list[float], list[float] | None]:
            demand = [u - c * v for u, c, v in zip(u_cmd, c_passive, ext_rate, strict=True)]
            return inner(demand, ext_rate, dt)

        return deliver_corners


def make_damper(
    mode: str,
    *,
    mr_params: MRDamperParams | None = None,
    topology: str = "parallel",
    c_passive: np.ndarray | None = None,
    adds_to_passive: bool = False,
) -> Damper:
    """A fresh damper for ``mode`` in ``topology``.

    Args:
        mode: one of :data:`DAMPER_MODES`.
        mr_params: MR device parameters for ``mr`` (default :class:`MRDamperParams`
            in ``parallel``, :data:`REPLACE_DEVICE` in ``replace``).
        topology: one of :data:`TOPOLOGIES`.
        c_passive: the vehicle's passive damping per corner, (4,), N s/m
            (needed by ``replace``).
        adds_to_passive: the controller's output adds to the passive damper
            (see :class:`ReplacingDamper`).

    Raises:
        UserError: an unknown mode or topology (named, with the valid ones).
        ValueError: ``replace`` without ``c_passive`` (a bug, not an input).
    """
    if topology not in TOPOLOGIES:
        raise UserError(f"unknown damper topology {topology!r} (valid: {', '.join(TOPOLOGIES)})")
    if mode == "ideal":
        damper: Damper = IdealDamper()
    elif mode == "clipped":
        damper = ClippedDamper()
    elif mode == "mr":
        if mr_params is None and topology == "replace":
            mr_params = REPLACE_DEVICE
        damper = MRDamperMode(MRDamper(mr_params))
    else:
        raise UserError(f"unknown damper mode {mode!r} (valid: {', '.join(DAMPER_MODES)})")
    if topology == "parallel":
        return damper
    return ReplacingDamper(damper, _need_c_passive(c_passive), adds_to_passive=adds_to_passive)


def _need_c_passive(c_passive: np.ndarray | None) -> np.ndarray:
    if c_passive is None:
        raise ValueError("topology 'replace' needs the passive damping it replaces (c_passive)")
    return c_passive


__all__ = [
    "DAMPER_MODES",
    "REPLACE_DEVICE",
    "TOPOLOGIES",
    "ClippedDamper",
    "Damper",
    "DamperSpec",
    "IdealDamper",
    "MRDamperMode",
    "ReplacingDamper",
    "delivered_power",
    "make_damper",
]
