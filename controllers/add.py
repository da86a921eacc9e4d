"""Acceleration-driven damper (ADD) and mixed skyhook-ADD: comfort-oriented on-off laws.

Sign convention as in :mod:`controllers.skyhook`: ``u`` > 0 pushes the body up
and the wheel down, ``d'`` is the extension rate, and the on-state demand
``u = -c d'`` is always dissipative. Both laws switch between that on-state
and zero (the damper's minimum; the passive damper stays in parallel).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from controllers.base import CornerOption, Observation
from controllers.skyhook import corner_gain, corner_sprung_mass, sky_gain
from models.params import VehicleParams
from models.schema import Schema


def add_force(body_acc: np.ndarray, ext_rate: np.ndarray, gain: np.ndarray) -> np.ndarray:
    """ADD demand (Savaresi, Silani & Bittanti 2005).

    The damper's force on the body, ``-c d'``, should oppose the body's
    acceleration: the damper is switched on where ``z'' d' > 0``.

    Args:
        body_acc: body-corner accelerations ``z''``, shape (4,), m/s^2.
        ext_rate: extension rates ``d'``, shape (4,), m/s.
        gain: on-state damping, shape (4,), N s/m.

    Returns:
        Desired forces, shape (4,), N.
    """
    return np.where(body_acc * ext_rate > 0.0, -gain * ext_rate, 0.0)


def sh_add_force(
    body_vel: np.ndarray,
    body_acc: np.ndarray,
    ext_rate: np.ndarray,
    gain: np.ndarray,
    alpha: np.ndarray,
) -> np.ndarray:
    """Mixed SH-ADD demand (Savaresi & Spelta 2007).

    Where ``z''^2 <= alpha^2 z'^2`` (motion dominated by low frequencies) the
    skyhook switching rule ``z' d' > 0`` applies; elsewhere the ADD rule
    ``z'' d' > 0``. For a sinusoid of frequency ``w`` the test reads
    ``w <= alpha``, so ``alpha`` is the crossover frequency between the two.

    Args:
        body_vel: body-corner velocities ``z'``, shape (4,), m/s.
        body_acc: body-corner accelerations ``z''``, shape (4,), m/s^2.
        ext_rate: extension rates ``d'``, shape (4,), m/s.
        gain: on-state damping, shape (4,), N s/m.
        alpha: crossover frequency, shape (4,), rad/s.

    Returns:
        Desired forces, shape (4,), N.
    """
    low = body_acc * body_acc <= alpha * alpha * body_vel * body_vel
    on = np.where(low, body_vel * ext_rate > 0.0, body_acc * ext_rate > 0.0)
    return np.where(on, -gain * ext_rate, 0.0)


ON_STATE_ZETA = 0.3
"""Default on-state damping ratio of the ADD and SH-ADD laws (see :func:`on_state_gain`)."""


def on_state_gain(params: VehicleParams, *, zeta: float = ON_STATE_ZETA) -> np.ndarray:
    """Default on-state damping ``2 zeta sqrt(k_s m_corner)``, shape (4,), N s/m.

    The body acceleration responds instantly to the damper force, so an on-off
    law driven by it switches at the control rate when the on-state damping
    is large; ``zeta = 0.3`` (about 1130 N s/m front, 940 N s/m rear for the
    paper's car) was the best compromise of 0.1-0.7 on a random road on the
    linear model, in both ``clipped`` and ``mr`` modes (``docs/controllers.md``).
    """
    return sky_gain(params, zeta=zeta)


def crossover_frequency(params: VehicleParams) -> np.ndarray:
    """Default SH-ADD crossover ``sqrt(2 k_s / m_corner)`` per corner, shape (4,), rad/s.

    This is the invariant frequency of a body on its spring (all damping
    values give the same transmissibility there): skyhook wins below it,
    ADD above. For the paper's car about 9.4 rad/s front, 14.2 rad/s rear.
    """
    return np.sqrt(2.0 * params.k_susp / corner_sprung_mass(params))


class ADDOptions(Schema):
    """``[controller] name = "add"`` options (see :class:`ADDController`)."""

    schema_name: ClassVar[str] = "add options"
    c_on: CornerOption = None


class SHADDOptions(Schema):
    """``[controller] name = "sh_add"`` options (see :class:`SHADDController`)."""

    schema_name: ClassVar[str] = "sh_add options"
    c_on: CornerOption = None
    alpha: CornerOption = None


class ADDController:
    """Acceleration-driven damper (Savaresi, Silani & Bittanti,
    "Acceleration-Driven-Damper (ADD): an optimal control algorithm for
    comfort-oriented semiactive suspensions", J. Dyn. Syst. Meas. Control
    127(2):218-229, 2005).

    Uses ``obs.body_acc`` (body-corner accelerations from the last step).

    Args:
        params: the vehicle.
        c_on: on-state damping per corner, scalar or (4,), N s/m; default
            :func:`on_state_gain`.
    """

    name = "add"
    ignores_damper: ClassVar[bool] = False
    Options: ClassVar[type[Schema]] = ADDOptions

    def __init__(self, params: VehicleParams, *, c_on: float | np.ndarray | None = None) -> None:
        self.c_on = corner_gain(c_on, on_state_gain(params), "c_on")

    def reset(self) -> None:
        """No internal state."""

    def command(self, obs: Observation) -> np.ndarray:
        """Desired forces, shape (4,), N."""
        return add_force(obs.body_acc, obs.ext_rate, self.c_on)


class SHADDController:
    """Mixed skyhook-ADD (Savaresi & Spelta, "Mixed sky-hook and ADD:
    approaching the filtering limits of a semi-active suspension", J. Dyn.
    Syst. Meas. Control 129(4):382-392, 2007).

    Args:
        params: the vehicle.
        c_on: on-state damping, scalar or (4,), N s/m; default :func:`on_state_gain`.
        alpha: crossover frequency per corner, scalar or (4,), rad/s; default
            :func:`crossover_frequency`.
    """

    name = "sh_add"
    ignores_damper: ClassVar[bool] = False
    Options: ClassVar[type[Schema]] = SHADDOptions

    def __init__(
        self,
        params: VehicleParams,
        *,
        c_on: float | np.ndarray | None = None,
        alpha: float | np.ndarray | None = None,
    ) -> None:
        self.c_on = corner_gain(c_on, on_state_gain(params), "c_on")
        self.alpha = corner_gain(alpha, crossover_frequency(params), "alpha")

    def reset(self) -> None:
        """No internal state."""

    def command(self, obs: Observation) -> np.ndarray:
        """Desired forces, shape (4,), N."""
        return sh_add_force(obs.body_vel, obs.body_acc, obs.ext_rate, self.c_on, self.alpha)


__all__ = [
    "ON_STATE_ZETA",
    "ADDController",
    "SHADDController",
    "add_force",
    "crossover_frequency",
    "on_state_gain",
    "sh_add_force",
]
