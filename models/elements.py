"""The nonlinear elements of the car as force laws: tyre lift-off and travel stops.

One definition of each law, in the project's signs (:mod:`models.conventions`),
used by the lumped engine (:mod:`sim.lumped_engine`), by the trajectory's
recorded forces and by the validity flags of the linear engine. The MuJoCo
model (:mod:`models.mjcf`) builds the same laws from dead-band tendon springs
and is checked against these functions in the tests; see docs/paper.md,
"Tyre lift-off and travel stops".

* Tyre: the total vertical force ``F0 + k_t delta + c_tyre delta'`` (``F0`` the
  static load, ``delta`` the dynamic compression) while it is positive, else
  zero: a tyre pushes and never pulls; the damping part never makes it pull.
* Stops: :data:`STOP_STAGES` linear stages ``stop_stage`` apart, from the free
  travel on; stage j adds ``rate`` once the penetration passes ``j stop_stage``,
  so the rate steps 1, 2, 3, 4 times ``rate`` (a piecewise-linear quadratic).
"""

from __future__ import annotations

import numpy as np

from models.conventions import WHEEL_COORDS
from models.params import VehicleParams

STOP_STAGES = 4
"""Linear stages of each travel stop."""


def stop_stage_offsets(params: VehicleParams) -> np.ndarray:
    """Penetration at which each stage engages, shape (STOP_STAGES,), m."""
    return np.arange(STOP_STAGES) * params.stop_stage


def _staged(penetration: np.ndarray, rate: float, offsets: np.ndarray) -> np.ndarray:
    if (penetration <= 0.0).all():  # no stop touched (the usual record): zero, without
        return np.zeros_like(penetration)  # the (..., 4, STOP_STAGES) temporaries; NaN goes on
    return rate * np.maximum(penetration[..., None] - offsets, 0.0).sum(axis=-1)


def stop_force(ext: np.ndarray, params: VehicleParams) -> np.ndarray:
    """Force of the bump and rebound stops, pushing the body up and the wheel down when > 0.

    Args:
        ext: suspension extensions from the static position, shape (..., 4), m.
        params: the vehicle.

    Returns:
        Shape (..., 4), N: positive in compression beyond ``bump_travel``,
        negative in extension beyond ``rebound_travel``, zero between.
    """
    ext = np.asarray(ext, dtype=float)
    offsets = stop_stage_offsets(params)
    bump = _staged(-ext - params.bump_travel, params.bump_stop_rate, offsets)
    rebound = _staged(ext - params.rebound_travel, params.rebound_stop_rate, offsets)
    return bump - rebound


def stop_energy(ext: np.ndarray, params: VehicleParams) -> np.ndarray:
    """Elastic energy stored in the stops, shape (..., 4), J."""
    ext = np.asarray(ext, dtype=float)
    offsets = stop_stage_offsets(params)

    def energy(pen: np.ndarray, rate: float) -> np.ndarray:
        return 0.5 * rate * (np.maximum(pen[..., None] - offsets, 0.0) ** 2).sum(axis=-1)

    return energy(-ext - params.bump_travel, params.bump_stop_rate) + energy(
        ext - params.rebound_travel, params.rebound_stop_rate
    )


def tyre_force(
    defl: np.ndarray,
    defl_rate: np.ndarray,
    static_load: np.ndarray,
    params: VehicleParams,
) -> np.ndarray:
    """Total vertical tyre force with lift-off, never negative.

    Args:
        defl: dynamic tyre compression ``q - x_wheel``, shape (..., 4), m.
        defl_rate: its rate, shape (..., 4), m/s.
        static_load: static tyre loads, shape (4,), N.
        params: the vehicle (``k_tyre``, ``c_tyre``).

    Returns:
        Shape (..., 4), N: ``max(0, F0 + k_t delta + c_tyre delta')`` where the
        spring is compressed (``F0 + k_t delta > 0``), else 0.
    """
    spring = static_load + params.k_tyre * np.asarray(defl, dtype=float)
    total = spring + params.c_tyre * np.asarray(defl_rate, dtype=float)
    return np.where(spring > 0.0, np.maximum(total, 0.0), 0.0)


def recorded_element_forces(
    x: np.ndarray,
    xdot: np.ndarray,
    ext: np.ndarray,
    road: np.ndarray,
    road_rate: np.ndarray,
    static_load: np.ndarray,
    params: VehicleParams,
) -> tuple[np.ndarray, np.ndarray]:
    """Total tyre forces (lift-off) and stop forces of a nonlinear plant's record.

    Args:
        x, xdot: coordinates and rates, shape (N, 7).
        ext: suspension extensions, shape (N, 4), m.
        road, road_rate: road heights and rates under the wheels, shape (N, 4).
        static_load: static tyre loads, shape (4,), N.
        params: the vehicle.

    Returns:
        ``(tyre_force, stop_force)``, each shape (N, 4), N.
    """
    defl = road - x[:, WHEEL_COORDS]
    rate = road_rate - xdot[:, WHEEL_COORDS]
    return tyre_force(defl, rate, static_load, params), stop_force(ext, params)


def linear_tyre_force(
    defl: np.ndarray, static_load: np.ndarray, params: VehicleParams
) -> np.ndarray:
    """The analytic model's tyre force ``F0 + k_t delta`` (may be negative: a tyre pulling), N."""
    return static_load + params.k_tyre * np.asarray(defl, dtype=float)


def held_tyre_damping(
    c_tyre: float,
    static_load: np.ndarray,
    k_tyre: float,
    wheel: np.ndarray,
    wheel_vel: np.ndarray,
    start: np.ndarray,
    mid: np.ndarray,
    end: np.ndarray,
    dt: float,
) -> np.ndarray:
    """The tyre damping force both nonlinear plants hold over a step, (4,), N.

    Args:
        c_tyre: tyre damping, N s/m.
        static_load: static tyre loads, (4,), N.
        k_tyre: tyre stiffness, N/m.
        wheel, wheel_vel: wheel heights (m) and velocities (m/s) at the step's start, (4,).
        start, mid, end: road heights at the step's start, middle and end, (4,), m.
        dt: the step, s.

    Returns:
        ``c_tyre (q' - x_wheel')`` clipped to ``>= -spring`` where the spring
        ``F0 + k_t (mid - x_wheel)`` is compressed, else 0.
    """
    spring = static_load + k_tyre * (mid - wheel)
    damping = c_tyre * ((end - start) / dt - wheel_vel)
    return np.where(spring > 0.0, np.maximum(damping, -spring), 0.0)


__all__ = [
    "STOP_STAGES",
    "held_tyre_damping",
    "linear_tyre_force",
    "stop_energy",
    "stop_force",
    "stop_stage_offsets",
    "tyre_force",
]
