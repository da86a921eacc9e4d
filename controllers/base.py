"""The one interface every controller implements.

Controllers are pure objects: an :class:`Observation` in, desired corner
forces out. They never touch ``MjData``, so the same object drives the MuJoCo
engine and the linear model. Corner order and signs: :mod:`models.conventions`.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np


class Observation(NamedTuple):
    """What a controller sees at one control step (SI units, corner order FL RL FR RR).

    Immutable; a named tuple rather than a frozen dataclass because the
    runner builds one per control step and a tuple is several times cheaper
    to create.

    Attributes:
        t: time, s.
        ext: suspension extensions ``d = z_body - x_wheel``, shape (4,), m.
        ext_rate: their rates ``d'``, shape (4,), m/s.
        body_vel: body-corner vertical velocities, shape (4,), m/s.
        wheel_vel: wheel vertical velocities, shape (4,), m/s.
        body_acc: body-corner vertical accelerations (from the last step), shape (4,), m/s^2.
        x: generalised coordinates (heave, roll, pitch, wheels), shape (7,).
        xdot: their rates, shape (7,).
        road: road heights under the wheels, shape (4,), m.
    """

    t: float
    ext: np.ndarray
    ext_rate: np.ndarray
    body_vel: np.ndarray
    wheel_vel: np.ndarray
    body_acc: np.ndarray
    x: np.ndarray
    xdot: np.ndarray
    road: np.ndarray


@runtime_checkable
class Controller(Protocol):
    """A corner-force controller, called once per control step by the runners."""

    name: str

    def reset(self) -> None:
        """Forget any internal state (filters, last commands)."""

    def command(self, obs: Observation) -> np.ndarray:
        """Desired damper forces, shape (4,), N; positive pushes body up, wheel down."""
