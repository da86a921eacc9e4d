"""Controllers by name, for configuration files and the command line."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from controllers.add import ADDController, SHADDController
from controllers.base import Controller
from controllers.fuzzy import FuzzyController
from controllers.lqr import LQRController, LQRWeights
from controllers.passive import PassiveController
from controllers.skyhook import GroundhookController, HybridController, SkyhookController
from models.errors import UserError
from models.params import VehicleParams
from models.schema import validate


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

_CLASSES: dict[str, type] = {
    "passive": PassiveController,
    "fuzzy": FuzzyController,
    "skyhook": SkyhookController,
    "groundhook": GroundhookController,
    "hybrid": HybridController,
    "add": ADDController,
    "sh_add": SHADDController,
    "lqr": LQRController,
}

CONTROLLER_NAMES: tuple[str, ...] = tuple(_FACTORIES)
"""The names configuration files use, in the order they are usually compared."""


def controller_class(name: str) -> type:
    """The class behind a controller name (for its ``Options`` and ``ignores_damper``).

    Raises:
        UserError: an unknown name (the message lists the valid ones).
    """
    try:
        return _CLASSES[name]
    except KeyError:
        raise UserError(
            f"unknown controller {name!r} (valid: {', '.join(CONTROLLER_NAMES)})"
        ) from None


def ignores_damper(name: str) -> bool:
    """Whether the named controller is an ideal actuator by design (no damper axis)."""
    return bool(controller_class(name).ignores_damper)


def check_options(name: str, options: Mapping[str, Any], *, source: str = "controller") -> Any:
    """Validate ``options`` against the named controller's ``Options`` schema.

    Args:
        name: a controller name.
        options: its keyword options.
        source: how the message names the input (``"scenario file 'x.toml'"``).

    Returns:
        The validated options (a schema instance).

    Raises:
        UserError: ``"{source}: [controller] key: problem, got value"``.
    """
    return validate(controller_class(name).Options, options, source=source, prefix=("controller",))


def make_controller(name: str, params: VehicleParams, **options: Any) -> Controller:
    """A new controller by name.

    Args:
        name: one of :data:`CONTROLLER_NAMES`.
        params: the vehicle (sets default gains; the fuzzy controller uses the
            paper's fixed domains unless ``ke``, ``kec``, ``ku`` are given).
        options: keyword options of the controller's constructor
            (e.g. ``c_sky=2000.0, variant="on_off"`` for ``skyhook``).

    Raises:
        UserError: an unknown name (the message lists the valid ones), or an
            option the controller does not take or a bad value (named).
    """
    checked = check_options(name, options, source=f"controller {name!r}")
    given = {key: getattr(checked, key) for key in options}
    return _FACTORIES[name](params, **given)


__all__ = [
    "CONTROLLER_NAMES",
    "check_options",
    "controller_class",
    "ignores_damper",
    "make_controller",
]
