"""Controllers by name, for configuration files and the command line."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from controllers.add import ADDController, SHADDController
from controllers.base import Controller
from controllers.fuzzy import FuzzyController
from controllers.lqr import LQRController, LQRWeights
from controllers.passive import PassiveController
from controllers.skyhook import GroundhookController, HybridController, SkyhookController
from models.params import VehicleParams


def _fuzzy(params: VehicleParams, **options: Any) -> FuzzyController:
    # The paper's scale factors are fixed by the paper, not derived from the car.
    if {"ke", "kec", "ku"} & set(options):
        return FuzzyController(**options)
    return FuzzyController.paper(**options)


def _lqr(params: VehicleParams, *, weights: Any = None) -> LQRController:
    # A scenario or tuned file writes the weights as a table: {travel_ref = 0.05, ...}.
    if isinstance(weights, dict):
        weights = LQRWeights(**weights)
    return LQRController(params, weights=weights)


_FACTORIES: dict[str, Callable[..., Controller]] = {
    "passive": lambda params, **options: PassiveController(**options),
    "fuzzy": _fuzzy,
    "skyhook": SkyhookController,
    "groundhook": GroundhookController,
    "hybrid": HybridController,
    "add": ADDController,
    "sh_add": SHADDController,
    "lqr": _lqr,
}

CONTROLLER_NAMES: tuple[str, ...] = tuple(_FACTORIES)
"""The names configuration files use, in the order they are usually compared."""


def make_controller(name: str, params: VehicleParams, **options: Any) -> Controller:
    """A new controller by name.

    Args:
        name: one of :data:`CONTROLLER_NAMES`.
        params: the vehicle (sets default gains; the fuzzy controller uses the
            paper's fixed domains unless ``ke``, ``kec``, ``ku`` are given).
        options: keyword options of the controller's constructor
            (e.g. ``c_sky=2000.0, variant="on_off"`` for ``skyhook``).

    Raises:
        ValueError: an unknown name (the message lists the valid ones), or an
            option the controller does not take.
    """
    try:
        factory = _FACTORIES[name]
    except KeyError:
        raise ValueError(
            f"unknown controller {name!r} (valid: {', '.join(CONTROLLER_NAMES)})"
        ) from None
    try:
        return factory(params, **options)
    except TypeError as exc:
        raise ValueError(f"controller {name!r}: bad options {sorted(options)}: {exc}") from None


__all__ = ["CONTROLLER_NAMES", "make_controller"]
