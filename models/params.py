"""Vehicle parameters: the single source of truth for every model.

The linear model (:mod:`models.linear`) and the MJCF model (:mod:`models.mjcf`)
are both derived from :class:`VehicleParams`; nothing else holds a vehicle
number. Table 2 of the paper gives the defaults (``docs/paper.md``, the errata).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pydantic

from models.conventions import IS_FRONT, IS_LEFT
from models.errors import UserError
from models.schema import Schema, field_ranges, number, read_toml, validate

MAX_STATIC_SPRING_DEFLECTION = 1.0
"""The most a suspension spring may be compressed by the body at rest, m.

The paper's car compresses its front springs 0.22 m and its rear 0.10 m; no
road vehicle's spring carries a metre of static deflection, so more is a slip
(``m_body = 8760`` for 876 kg gives 2.2 m, a body sitting 1.9 m lower than
unloaded) that would otherwise run as a very soft, very heavy car."""


class VehicleParams(Schema):
    """Full-car parameters, SI units, each inside a documented physical range.

    Table 2 of the paper supplies the dynamics; the fields marked
    *assumption* are what a free 3-D body and a picture need beyond the paper.
    Every field has a range (in brackets below, and in its ``number(...)``
    declaration, which is what validation reads) wide enough for any road
    vehicle from a small car to a loaded heavy truck; a value outside it is
    refused in one line naming the key. Adding a parameter is one line:
    ``name: float = number(default, unit=..., ge=..., le=...)``.

    Attributes:
        m_body: sprung (chassis) mass m1, kg [10, 1e5].
        i_roll: chassis roll inertia m2 about the forward axis through the CG,
            kg m^2 [1, 1e6].
        i_pitch: chassis pitch inertia m3 about the lateral axis through the CG,
            kg m^2 [1, 1e7].
        i_yaw: chassis yaw inertia, kg m^2 [1, 1e7]. *Assumption*: the paper
            gives none; yaw is never excited (``docs/paper.md``, erratum 5).
        m_wheel_front: unsprung mass of each front wheel (m4, m6), kg [1, 5000].
        m_wheel_rear: unsprung mass of each rear wheel (m5, m7), kg [1, 5000].
        a: CG to front axle, m [0.05, 20].
        b: CG to rear axle, m [0.05, 20].
        track_front: front track width (the paper's l_f), m [0.3, 4]; the roll
            lever arm is half of it (``docs/paper.md``, erratum 4).
        track_rear: rear track width (the paper's l_r), m [0.3, 4].
        k_front: front suspension spring stiffness (k4, k6), N/m [100, 1e7].
        k_rear: rear suspension spring stiffness (k5, k7), N/m [100, 1e7].
        k_tyre: tyre vertical stiffness, all four wheels, N/m [1e3, 1e8].
        c_front: front passive damping (c4, c6), N s/m [0, 1e6].
        c_rear: rear passive damping (c5, c7), N s/m [0, 1e6].
        wheel_radius: *assumption*, visual only, m [0.05, 2].
        wheel_width: *assumption*, visual only, m [0.02, 2].
        ride_height: *assumption*: CG height above the road at static
            equilibrium, m [0.05, 5]. Geometry only; the dynamics do not depend on it.
        body_length: *assumption*, visual only, m [0.5, 40].
        body_width: *assumption*, visual only, m [0.3, 5].
        body_height: *assumption*, visual only, m [0.1, 6].
        gravity: gravitational acceleration, m/s^2 [1, 30].
        c_tyre: tyre vertical damping, N s/m [0, 1e5]. The paper's tyres are undamped (0,
            the default); a damped tyre still never pulls (docs/paper.md, "Tyre").
        bump_travel: *assumption*: free compression travel from the static
            position to the bump stop, m (0, 1] (70 mm: a compact car's jounce
            travel; a stop at or inside the static position is refused).
        rebound_travel: *assumption*: free extension travel from the static
            position to the rebound stop, m (0, 1] (80 mm).
        bump_stop_rate: *assumption*: stiffness each stage of the bump stop
            adds, N/m [0, 1e8]; with :data:`models.elements.STOP_STAGES` stages
            ``stop_stage`` apart the rate grows from 1x to 4x this (a
            progressive, piecewise-linear law close to a quadratic); 0 removes
            the stop.
        rebound_stop_rate: the same for the rebound stop, N/m [0, 1e8].
        stop_stage: *assumption*: travel into a stop between its stages, m (0, 0.5].
    """

    schema_name: ClassVar[str] = "vehicle"

    m_body: float = number(876.0, unit="kg", ge=10.0, le=1e5)
    i_roll: float = number(438.0, unit="kg m^2", ge=1.0, le=1e6)
    i_pitch: float = number(2337.0, unit="kg m^2", ge=1.0, le=1e7)
    i_yaw: float = number(2500.0, unit="kg m^2", ge=1.0, le=1e7)
    m_wheel_front: float = number(153.0, unit="kg", ge=1.0, le=5000.0)
    m_wheel_rear: float = number(85.0, unit="kg", ge=1.0, le=5000.0)
    a: float = number(0.945, unit="m", ge=0.05, le=20.0)
    b: float = number(1.718, unit="m", ge=0.05, le=20.0)
    track_front: float = number(1.512, unit="m", ge=0.3, le=4.0)
    track_rear: float = number(1.47, unit="m", ge=0.3, le=4.0)
    k_front: float = number(12480.0, unit="N/m", ge=100.0, le=1e7)
    k_rear: float = number(15730.0, unit="N/m", ge=100.0, le=1e7)
    k_tyre: float = number(240_000.0, unit="N/m", ge=1e3, le=1e8)
    c_front: float = number(348.0, unit="N s/m", ge=0.0, le=1e6)
    c_rear: float = number(782.0, unit="N s/m", ge=0.0, le=1e6)
    wheel_radius: float = number(0.30, unit="m", ge=0.05, le=2.0)
    wheel_width: float = number(0.20, unit="m", ge=0.02, le=2.0)
    ride_height: float = number(0.55, unit="m", ge=0.05, le=5.0)
    body_length: float = number(4.2, unit="m", ge=0.5, le=40.0)
    body_width: float = number(1.70, unit="m", ge=0.3, le=5.0)
    body_height: float = number(0.55, unit="m", ge=0.1, le=6.0)
    gravity: float = number(9.81, unit="m/s^2", ge=1.0, le=30.0)
    # Nonlinear elements (docs/paper.md, "Tyre lift-off" and "Travel stops").
    c_tyre: float = number(0.0, unit="N s/m", ge=0.0, le=1e5)
    bump_travel: float = number(0.070, unit="m", gt=0.0, le=1.0)
    rebound_travel: float = number(0.080, unit="m", gt=0.0, le=1.0)
    bump_stop_rate: float = number(1.0e5, unit="N/m", ge=0.0, le=1e8)
    rebound_stop_rate: float = number(1.0e5, unit="N/m", ge=0.0, le=1e8)
    stop_stage: float = number(0.010, unit="m", gt=0.0, le=0.5)

    @pydantic.model_validator(mode="after")
    def _a_rigid_body_the_springs_hold(self) -> VehicleParams:
        roll, pitch, yaw = self.i_roll, self.i_pitch, self.i_yaw
        if roll + pitch < yaw or roll + yaw < pitch or pitch + yaw < roll:
            # What any rigid body's principal inertias satisfy (MuJoCo refuses the
            # model otherwise: "inertia must satisfy A + B >= C").
            raise ValueError(
                f"i_roll {roll:g}, i_pitch {pitch:g} and i_yaw {yaw:g} kg m^2 are no rigid "
                "body's: each must be at most the sum of the other two (a light car's "
                "roll and pitch need a yaw inertia to match: set i_yaw)"
            )
        # The body's weight on each spring at rest, front and rear (the CG on the
        # centreline: the static loads are statically determinate).
        front = self.m_body * self.gravity * self.b / (2 * (self.a + self.b)) / self.k_front
        rear = self.m_body * self.gravity * self.a / (2 * (self.a + self.b)) / self.k_rear
        if max(front, rear) > MAX_STATIC_SPRING_DEFLECTION:
            raise ValueError(
                f"the springs would be compressed {front:.3g} m (front) and {rear:.3g} m "
                f"(rear) at rest, more than {MAX_STATIC_SPRING_DEFLECTION:g} m: check m_body "
                "against k_front and k_rear (mass in kg, stiffness in N/m)"
            )
        return self

    @classmethod
    def paper(cls) -> VehicleParams:
        """Table 2 of the paper (plus the stated assumptions)."""
        return cls()

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """Names of every parameter, in declaration order."""
        return tuple(cls.model_fields)

    @classmethod
    def ranges(cls) -> dict[str, str]:
        """Each parameter's accepted range with its unit, e.g. ``"[10, 1e+05] kg"``."""
        return field_ranges(cls)

    def replace(self, **overrides: float) -> VehicleParams:
        """Return a copy with ``overrides`` applied (validated like a fresh one).

        Raises:
            UserError: an unknown parameter name, or an invalid value.
        """
        return self.from_mapping(overrides, base=self)

    @classmethod
    def from_mapping(
        cls,
        overrides: Mapping[str, Any],
        *,
        base: VehicleParams | None = None,
        source: str = "vehicle",
    ) -> VehicleParams:
        """Parameters from ``base`` (default: the paper's) with ``overrides``.

        Args:
            overrides: parameter name -> value.
            base: the parameters overridden (default the paper's).
            source: how a message names the input (``"vehicle file 'car.toml'"``).

        Raises:
            UserError: an unknown key or an invalid value, one line naming it.
        """
        values = {} if base is None else base.model_dump()
        return validate(cls, {**values, **overrides}, source=source)

    @classmethod
    def from_toml(cls, path: str | Path) -> VehicleParams:
        """Load a vehicle from a TOML file of parameter overrides.

        The file holds any subset of the fields, at top level or under one
        ``[vehicle]`` table; missing fields keep the paper's values.

        Raises:
            UserError: missing or unreadable file, invalid TOML, an unknown
                key or table, or an invalid value; the message names the file.
        """
        source = f"vehicle file {str(path)!r}"
        data = read_toml(path, kind="vehicle")
        if isinstance(data.get("vehicle"), dict):
            for key, value in data.items():
                if key != "vehicle":
                    what = (
                        f"[{key}]: unknown table"
                        if isinstance(value, dict)
                        else (f"{key}: unknown key")
                    )
                    raise UserError(
                        f"{source}: {what} (a vehicle file holds parameters at top level "
                        "or under one [vehicle] table)"
                    )
            data = data["vehicle"]
        return cls.from_mapping(data, source=source)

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
            raise UserError(f"speed must be positive, got {speed}")
        return self.wheelbase / speed
