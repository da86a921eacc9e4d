"""Skyhook, groundhook and hybrid sky/groundhook: the classical semi-active laws.

Each law is written in the project's sign convention (:mod:`models.conventions`):
``u`` > 0 pushes the body up and the wheel down, ``d' = z' - x_wheel'`` is the
extension rate, and a force is dissipative when ``u d' <= 0``. Every law here
is *semi-active by construction*: it asks for a force only where that force
dissipates and asks for zero (the damper's minimum, the passive damper staying
in parallel) elsewhere, so the ``clipped`` damper mode leaves it unchanged.

Default gains are sized for the car from :class:`models.params.VehicleParams`
(see :func:`sky_gain` and :func:`ground_gain`) and documented in
``docs/controllers.md``.
"""

from __future__ import annotations

from typing import ClassVar, Literal

import numpy as np
import pydantic

from controllers.base import CornerOption, Observation
from models.conventions import IS_FRONT
from models.errors import UserError
from models.params import VehicleParams
from models.schema import Schema

VARIANTS = ("continuous", "on_off")


def corner_sprung_mass(params: VehicleParams) -> np.ndarray:
    """Static share of the body mass carried by each corner, shape (4,), kg.

    Front corners carry ``m b / (2 (a + b))``, rear corners ``m a / (2 (a + b))``.
    """
    front = params.m_body * params.b / (2.0 * params.wheelbase)
    rear = params.m_body * params.a / (2.0 * params.wheelbase)
    return np.where(IS_FRONT, front, rear)


def sky_gain(params: VehicleParams, *, zeta: float = 0.7) -> np.ndarray:
    """Skyhook damping ``2 zeta sqrt(k_s m_corner)`` per corner, shape (4,), N s/m.

    ``zeta`` is the damping ratio the skyhook damper alone would give the
    corner's body mode on its spring (0.7: the classic well-damped choice).
    For the paper's car: about 2630 N s/m front, 2190 N s/m rear.
    """
    return 2.0 * zeta * np.sqrt(params.k_susp * corner_sprung_mass(params))


def ground_gain(params: VehicleParams, *, zeta: float = 0.3) -> np.ndarray:
    """Groundhook damping ``2 zeta sqrt((k_s + k_t) m_wheel)`` per corner, shape (4,), N s/m.

    ``zeta`` is the damping ratio given to the wheel-hop mode (0.3); for the
    paper's car about 3730 N s/m front, 2800 N s/m rear.
    """
    return 2.0 * zeta * np.sqrt((params.k_susp + params.k_tyres) * params.wheel_mass)


def corner_gain(value: float | np.ndarray | None, default: np.ndarray, label: str) -> np.ndarray:
    """A per-corner gain, shape (4,): ``default`` when ``value`` is None, else ``value`` broadcast.

    Raises:
        UserError: a negative or non-finite value (named by ``label``).
    """
    if value is None:
        return default
    arr = np.broadcast_to(np.asarray(value, dtype=float), (4,)).copy()
    if not np.all(np.isfinite(arr)) or np.any(arr < 0.0):
        raise UserError(f"{label} must be finite and non-negative, got {arr}")
    return arr


def _variant(variant: str) -> str:
    if variant not in VARIANTS:
        raise UserError(f"unknown variant {variant!r} (valid: {', '.join(VARIANTS)})")
    return variant


def skyhook_force(
    body_vel: np.ndarray,
    ext_rate: np.ndarray,
    gain: np.ndarray,
    *,
    variant: str = "continuous",
) -> np.ndarray:
    """Semi-active skyhook demand (Karnopp, Crosby & Harwood 1974).

    The ideal skyhook force on the body is ``-c_sky z'``. It is dissipative
    exactly when ``z' d' > 0``; there the damper is asked for it
    (``continuous``, the "clipped" skyhook) or for the full on-state damping
    ``-c d'`` (``on_off``); elsewhere for zero.

    Args:
        body_vel: body-corner velocities ``z'``, shape (4,), m/s.
        ext_rate: extension rates ``d'``, shape (4,), m/s.
        gain: ``c_sky`` (continuous) or on-state damping (on_off), shape (4,), N s/m.
        variant: ``continuous`` or ``on_off``.

    Returns:
        Desired forces, shape (4,), N.
    """
    on = body_vel * ext_rate > 0.0
    active = -gain * (body_vel if variant == "continuous" else ext_rate)
    return np.where(on, active, 0.0)


def groundhook_force(
    wheel_vel: np.ndarray,
    ext_rate: np.ndarray,
    gain: np.ndarray,
    *,
    variant: str = "continuous",
) -> np.ndarray:
    """Semi-active groundhook demand (Valášek et al. 1997).

    The ideal groundhook force on the wheel is ``-c_gnd x_wheel'``; the wheel
    feels ``-u``, so ``u = c_gnd x_wheel'``, dissipative exactly when
    ``x_wheel' d' < 0``.

    Args:
        wheel_vel: wheel velocities, shape (4,), m/s.
        ext_rate: extension rates ``d'``, shape (4,), m/s.
        gain: ``c_gnd`` (continuous) or on-state damping (on_off), shape (4,), N s/m.
        variant: ``continuous`` or ``on_off``.

    Returns:
        Desired forces, shape (4,), N.
    """
    on = wheel_vel * ext_rate < 0.0
    active = gain * wheel_vel if variant == "continuous" else -gain * ext_rate
    return np.where(on, active, 0.0)


Variant = Literal["continuous", "on_off"]


class SkyhookOptions(Schema):
    """``[controller] name = "skyhook"`` options (see :class:`SkyhookController`)."""

    schema_name: ClassVar[str] = "skyhook options"
    c_sky: CornerOption = None
    variant: Variant = "continuous"


class GroundhookOptions(Schema):
    """``[controller] name = "groundhook"`` options (see :class:`GroundhookController`)."""

    schema_name: ClassVar[str] = "groundhook options"
    c_ground: CornerOption = None
    variant: Variant = "continuous"


class HybridOptions(Schema):
    """``[controller] name = "hybrid"`` options (see :class:`HybridController`)."""

    schema_name: ClassVar[str] = "hybrid options"
    alpha: float = pydantic.Field(0.5, strict=True, ge=0.0, le=1.0)
    c_sky: CornerOption = None
    c_ground: CornerOption = None


class SkyhookController:
    """Semi-active skyhook (Karnopp, Crosby & Harwood, "Vibration control using
    semi-active force generators", J. Eng. Ind. 96(2):619-626, 1974).

    Args:
        params: the vehicle (sets the default gain).
        c_sky: gain per corner, scalar or (4,), N s/m; default :func:`sky_gain`
            (``zeta = 0.7``).
        variant: ``continuous`` (clipped skyhook, ``u = -c_sky z'`` where it
            dissipates) or ``on_off`` (``u = -c_sky d'`` where ``z' d' > 0``).
    """

    name = "skyhook"
    ignores_damper: ClassVar[bool] = False
    Options: ClassVar[type[Schema]] = SkyhookOptions

    def __init__(
        self,
        params: VehicleParams,
        *,
        c_sky: float | np.ndarray | None = None,
        variant: str = "continuous",
    ) -> None:
        self.c_sky = corner_gain(c_sky, sky_gain(params), "c_sky")
        self.variant = _variant(variant)

    def reset(self) -> None:
        """No internal state."""

    def command(self, obs: Observation) -> np.ndarray:
        """Desired forces, shape (4,), N."""
        return skyhook_force(obs.body_vel, obs.ext_rate, self.c_sky, variant=self.variant)


class GroundhookController:
    """Semi-active groundhook (Valášek, Novák, Šika & Vaculín, "Extended
    ground-hook -- new concept of semi-active control of truck's suspension",
    Vehicle System Dynamics 27(S1):289-303, 1997).

    Args:
        params: the vehicle (sets the default gain).
        c_ground: gain per corner, scalar or (4,), N s/m; default
            :func:`ground_gain` (``zeta = 0.3`` of the wheel-hop mode).
        variant: ``continuous`` or ``on_off``.
    """

    name = "groundhook"
    ignores_damper: ClassVar[bool] = False
    Options: ClassVar[type[Schema]] = GroundhookOptions

    def __init__(
        self,
        params: VehicleParams,
        *,
        c_ground: float | np.ndarray | None = None,
        variant: str = "continuous",
    ) -> None:
        self.c_ground = corner_gain(c_ground, ground_gain(params), "c_ground")
        self.variant = _variant(variant)

    def reset(self) -> None:
        """No internal state."""

    def command(self, obs: Observation) -> np.ndarray:
        """Desired forces, shape (4,), N."""
        return groundhook_force(obs.wheel_vel, obs.ext_rate, self.c_ground, variant=self.variant)


class HybridController:
    """Hybrid sky/groundhook (Ahmadian & Pare, "A quarter-car experimental
    analysis of alternative semiactive control methods", J. Intell. Mater.
    Syst. Struct. 11(8):604-612, 2000).

    ``u = alpha u_sky + (1 - alpha) u_ground`` with both parts the continuous
    semi-active laws; each part is dissipative, so the blend is too.

    Args:
        params: the vehicle.
        alpha: weight of the skyhook part, in [0, 1] (default 0.5).
        c_sky: skyhook gain, default :func:`sky_gain`.
        c_ground: groundhook gain, default :func:`ground_gain`.

    Raises:
        UserError: ``alpha`` outside [0, 1].
    """

    name = "hybrid"
    ignores_damper: ClassVar[bool] = False
    Options: ClassVar[type[Schema]] = HybridOptions

    def __init__(
        self,
        params: VehicleParams,
        *,
        alpha: float = 0.5,
        c_sky: float | np.ndarray | None = None,
        c_ground: float | np.ndarray | None = None,
    ) -> None:
        if not 0.0 <= alpha <= 1.0:
            raise UserError(f"alpha must be in [0, 1], got {alpha}")
        self.alpha = float(alpha)
        self.c_sky = corner_gain(c_sky, sky_gain(params), "c_sky")
        self.c_ground = corner_gain(c_ground, ground_gain(params), "c_ground")

    def reset(self) -> None:
        """No internal state."""

    def command(self, obs: Observation) -> np.ndarray:
        """Desired forces, shape (4,), N."""
        sky = skyhook_force(obs.body_vel, obs.ext_rate, self.c_sky)
        ground = groundhook_force(obs.wheel_vel, obs.ext_rate, self.c_ground)
        return self.alpha * sky + (1.0 - self.alpha) * ground


__all__ = [
    "VARIANTS",
    "GroundhookController",
    "HybridController",
    "SkyhookController",
    "corner_gain",
    "corner_sprung_mass",
    "ground_gain",
    "groundhook_force",
    "sky_gain",
    "skyhook_force",
]
