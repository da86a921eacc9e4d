"""Vehicle parameters: the single source of truth for every model.

The linear model (:mod:`models.linear`) and the MJCF model (:mod:`models.mjcf`)
are both derived from :class:`VehicleParams`; nothing else holds a vehicle
number. Table 2 of the paper gives the defaults (see docs: paper errata).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from models.conventions import IS_FRONT, IS_LEFT
from models.schema import read_toml

# Fields that must be strictly positive (masses, inertias, stiffnesses, lengths).
_POSITIVE = (
    "m_body",
    "i_roll",
    "i_pitch",
    "i_yaw",
    "m_wheel_front",
    "m_wheel_rear",
    "a",
    "b",
    "track_front",
    "track_rear",
    "k_front",
    "k_rear",
    "k_tyre",
    "wheel_radius",
    "wheel_width",
    "ride_height",
    "body_length",
    "body_width",
    "body_height",
    "gravity",
)
# Fields that may be zero but not negative.
_NON_NEGATIVE = ("c_front", "c_rear")
# Nonlinear elements (issue 11): fields checked by :func:`check_elements`.
_ELEMENT_POSITIVE = ("bump_travel", "rebound_travel", "stop_stage")
_ELEMENT_NON_NEGATIVE = ("c_tyre", "bump_stop_rate", "rebound_stop_rate")


def check_numbers(
    obj: Any,
    *,
    what: str,
    positive: Iterable[str] = (),
    non_negative: Iterable[str] = (),
) -> None:
    """Refuse a dataclass whose fields are not finite numbers in range, naming the field.

    Args:
        obj: a dataclass instance whose fields are all numbers.
        what: how the message names a field (``"vehicle parameter"``, ...).
        positive: fields that must be > 0.
        non_negative: fields that must be >= 0.

    Raises:
        ValueError: ``"{what} 'name' must be ..., got value"``.
    """
    for field in dataclasses.fields(obj):
        value = getattr(obj, field.name)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{what} {field.name!r} must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ValueError(f"{what} {field.name!r} must be finite, got {value}")
    for name in positive:
        if getattr(obj, name) <= 0.0:
            raise ValueError(f"{what} {name!r} must be positive, got {getattr(obj, name)}")
    for name in non_negative:
        if getattr(obj, name) < 0.0:
            raise ValueError(f"{what} {name!r} must not be negative, got {getattr(obj, name)}")


def check_elements(params: Any) -> None:
    """Cross-field checks of the nonlinear elements (tyre damping, travel stops).

    A stop must sit outside the static position (free travel > 0: a stop
    touched at rest would carry static load, so the design pose would not be
    the equilibrium); stiffnesses and the tyre damping must not be negative.

    Raises:
        ValueError: one line naming the key.
    """
    for name in _ELEMENT_POSITIVE:
        value = getattr(params, name)
        if not value > 0.0:
            raise ValueError(
                f"vehicle parameter {name!r} must be positive (a stop at or inside the static "
                f"position), got {value}"
            )
    for name in _ELEMENT_NON_NEGATIVE:
        if getattr(params, name) < 0.0:
            raise ValueError(
                f"vehicle parameter {name!r} must not be negative, got {getattr(params, name)}"
            )


@dataclasses.dataclass(frozen=True)
class VehicleParams:
    """Full-car parameters, SI units.

    Table 2 of the paper supplies the dynamics; the fields marked
    *assumption* are what a free 3-D body and a picture need beyond the paper.

    Attributes:
        m_body: sprung (chassis) mass m1, kg.
        i_roll: chassis roll inertia m2 about the forward axis through the CG, kg m^2.
        i_pitch: chassis pitch inertia m3 about the lateral axis through the CG, kg m^2.
        i_yaw: chassis yaw inertia, kg m^2. *Assumption*: the paper gives none;
            yaw is never excited (PAPER_NOTES erratum 5).
        m_wheel_front: unsprung mass of each front wheel (m4, m6), kg.
        m_wheel_rear: unsprung mass of each rear wheel (m5, m7), kg.
        a: CG to front axle, m.
        b: CG to rear axle, m.
        track_front: front track width (the paper's l_f), m; the roll lever arm
            is half of it (PAPER_NOTES erratum 4).
        track_rear: rear track width (the paper's l_r), m.
        k_front: front suspension spring stiffness (k4, k6), N/m.
        k_rear: rear suspension spring stiffness (k5, k7), N/m.
        k_tyre: tyre vertical stiffness, all four wheels, N/m.
        c_front: front passive damping (c4, c6), N s/m.
        c_rear: rear passive damping (c5, c7), N s/m.
        wheel_radius: *assumption*, visual only, m.
        wheel_width: *assumption*, visual only, m.
        ride_height: *assumption*: CG height above the road at static
            equilibrium, m. Geometry only; the dynamics do not depend on it.
        body_length: *assumption*, visual only, m.
        body_width: *assumption*, visual only, m.
        body_height: *assumption*, visual only, m.
        gravity: gravitational acceleration, m/s^2.
        c_tyre: tyre vertical damping, N s/m. The paper's tyres are undamped (0,
            the default); a damped tyre still never pulls (docs/paper.md, "Tyre").
        bump_travel: *assumption*: free compression travel from the static
            position to the bump stop, m (70 mm: a compact car's jounce travel).
        rebound_travel: *assumption*: free extension travel from the static
            position to the rebound stop, m (80 mm).
        bump_stop_rate: *assumption*: stiffness each stage of the bump stop
            adds, N/m; with :data:`models.elements.STOP_STAGES` stages
            ``stop_stage`` apart the rate grows from 1x to 4x this (a
            progressive, piecewise-linear law close to a quadratic); 0 removes
            the stop.
        rebound_stop_rate: the same for the rebound stop, N/m.
        stop_stage: *assumption*: travel into a stop between its stages, m.
    """

    m_body: float = 876.0
    i_roll: float = 438.0
    i_pitch: float = 2337.0
    i_yaw: float = 2500.0
    m_wheel_front: float = 153.0
    m_wheel_rear: float = 85.0
    a: float = 0.945
    b: float = 1.718
    track_front: float = 1.512
    track_rear: float = 1.47
    k_front: float = 12480.0
    k_rear: float = 15730.0
    k_tyre: float = 240_000.0
    c_front: float = 348.0
    c_rear: float = 782.0
    wheel_radius: float = 0.30
    wheel_width: float = 0.20
    ride_height: float = 0.55
    body_length: float = 4.2
    body_width: float = 1.70
    body_height: float = 0.55
    gravity: float = 9.81
    # Nonlinear elements (issue 11); validated in check_elements.
    c_tyre: float = 0.0
    bump_travel: float = 0.070
    rebound_travel: float = 0.080
    bump_stop_rate: float = 1.0e5
    rebound_stop_rate: float = 1.0e5
    stop_stage: float = 0.010

    def __post_init__(self) -> None:
        check_numbers(
            self, what="vehicle parameter", positive=_POSITIVE, non_negative=_NON_NEGATIVE
        )
        check_elements(self)

    @classmethod
    def paper(cls) -> VehicleParams:
        """Table 2 of the paper (plus the stated assumptions)."""
        return cls()

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """Names of every parameter, in declaration order."""
        return tuple(f.name for f in dataclasses.fields(cls))

    def replace(self, **overrides: float) -> VehicleParams:
        """Return a copy with ``overrides`` applied (validated like a fresh one).

        Raises:
            ValueError: an unknown parameter name, or an invalid value.
        """
        return self.from_mapping(overrides, base=self)

    @classmethod
    def from_mapping(
        cls, overrides: Mapping[str, Any], *, base: VehicleParams | None = None
    ) -> VehicleParams:
        """Parameters from ``base`` (default: the paper's) with ``overrides``.

        Raises:
            ValueError: an unknown key (named in the message), or an invalid value.
        """
        known = set(cls.field_names())
        for key in overrides:
            if key not in known:
                raise ValueError(
                    f"unknown vehicle parameter {key!r} (known: {', '.join(sorted(known))})"
                )
        values = {} if base is None else dataclasses.asdict(base)
        values.update(overrides)
        for key, value in overrides.items():
            if isinstance(value, int) and not isinstance(value, bool):
                values[key] = float(value)
        return cls(**values)

    @classmethod
    def from_toml(cls, path: str | Path) -> VehicleParams:
        """Load a vehicle from a TOML file of parameter overrides.

        The file holds any subset of the fields, at top level or under a
        ``[vehicle]`` table; missing fields keep the paper's values.

        Raises:
            ValueError: missing or unreadable file, invalid TOML, an unknown
                key, or an invalid value; the message names the file.
        """
        data = read_toml(path, kind="vehicle")
        if set(data) == {"vehicle"} and isinstance(data["vehicle"], dict):
            data = data["vehicle"]
        try:
            return cls.from_mapping(data)
        except ValueError as exc:
            raise ValueError(f"vehicle file {str(path)!r}: {exc}") from None

    # Per-corner views, corner order FL, RL, FR, RR (models.conventions).

    @property
    def wheel_mass(self) -> np.ndarray:
        """Unsprung masses, shape (4,), kg."""
        return np.where(IS_FRONT, self.m_wheel_front, self.m_wheel_rear)

    @property
    def k_susp(self) -> np.ndarray:
        """Suspension spring stiffnesses, shape (4,), N/m."""
        return np.where(IS_FRONT, self.k_front, self.k_rear)

    @property
    def c_susp(self) -> np.ndarray:
        """Passive suspension damping, shape (4,), N s/m."""
        return np.where(IS_FRONT, self.c_front, self.c_rear)

    @property
    def k_tyres(self) -> np.ndarray:
        """Tyre stiffnesses, shape (4,), N/m."""
        return np.full(4, self.k_tyre)

    @property
    def corner_x(self) -> np.ndarray:
        """Longitudinal position of each corner from the CG, forward positive, shape (4,), m."""
        return np.where(IS_FRONT, self.a, -self.b)

    @property
    def corner_y(self) -> np.ndarray:
        """Lateral roll lever arm of each corner, left positive (half track), shape (4,), m."""
        half_track = np.where(IS_FRONT, self.track_front, self.track_rear) / 2.0
        return np.where(IS_LEFT, half_track, -half_track)

    @property
    def corner_p(self) -> np.ndarray:
        """Pitch lever arm ``p_i`` of each corner (front ``-a``, rear ``+b``), shape (4,), m.

        A positive pitch (nose down) lowers the front: ``z_i = heave + y_i roll + p_i pitch``.
        """
        return -self.corner_x

    @property
    def wheelbase(self) -> float:
        """``a + b``, m."""
        return self.a + self.b

    def rear_delay(self, speed: float) -> float:
        """Time for the rear wheels to reach a point the front wheels crossed, s.

        Args:
            speed: forward speed, m/s (> 0).
        """
        if not speed > 0.0:
            raise ValueError(f"speed must be positive, got {speed}")
        return self.wheelbase / speed
