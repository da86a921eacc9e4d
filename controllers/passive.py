"""The passive baseline: no controllable force.

The passive spring and damper of :class:`models.params.VehicleParams` stay in
every configuration (``docs/paper.md``, "The passive suspension"); this controller
adds nothing to them. It is curve 1 of the paper's Figures 6-8.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from controllers.base import NoOptions, Observation
from models.conventions import N_CORNERS


class PassiveController:
    """Zero desired force at every corner (the paper's passive suspension)."""

    name = "passive"
    ignores_damper: ClassVar[bool] = True
    Options: ClassVar[type[NoOptions]] = NoOptions
    adds_to_passive: ClassVar[bool] = True  # its force adds to the passive damper (models.damper)

    def reset(self) -> None:
        """No internal state."""

    def command(self, obs: Observation) -> np.ndarray:
        """Zero forces, shape (4,), N."""
        return np.zeros(N_CORNERS)

    def command_corners(self, ext: list[float], ext_rate: list[float]) -> list[float]:
        """Zero forces, 4 floats, N (:class:`controllers.base.CornerLaw`)."""
        return [0.0] * N_CORNERS


__all__ = ["PassiveController"]
