"""Search spaces: which controller options a study tunes, over which ranges.

Each controller has a default space here (:data:`DEFAULT_SPACES`); a tune
file may narrow or widen any parameter's range under ``[space.<controller>]``
but cannot add a parameter the space does not know. A space turns one point
(``{parameter: value}``) into the controller's options exactly as a scenario
file's ``[controller]`` table writes them (:meth:`Space.options`), so a tuned
pick is a plain scenario controller.

Why these parameters (option names from :mod:`controllers`):

* ``fuzzy``: the scale factors of eq. (3), ``k_e`` (m), ``k_ec`` (m/s) and
  ``k_u`` (N), one per axle (the paper's domains differ front and rear).
* ``skyhook`` ``c_sky``, ``groundhook`` ``c_ground``, ``add`` ``c_on``
  (N s/m): one gain for all four corners (the defaults differ front/rear by
  the sprung-mass share; one scalar keeps the study small).
* ``hybrid``: ``alpha`` (the skyhook share, 0..1) and both gains.
* ``sh_add``: ``c_on`` and the crossover frequency ``alpha`` (rad/s).
* ``lqr``: the Bryson magnitudes of travel, tyre deflection and force, with
  the acceleration's fixed at 1 m/s^2: scaling every magnitude by one factor
  scales the cost and leaves the gain unchanged, so only the ratios matter.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from typing import Any

from models.conventions import IS_FRONT


@dataclasses.dataclass(frozen=True)
class Param:
    """One tuned number.

    Attributes:
        name: the parameter's name in the study and in ``[space.<controller>]``.
        low: lower bound (inclusive), in ``unit``.
        high: upper bound (inclusive), in ``unit``.
        log: sample on a log scale (``low`` must be positive).
        unit: SI unit, for tables.
    """

    name: str
    low: float
    high: float
    log: bool = True
    unit: str = ""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low < self.high):
            raise ValueError(f"{self.name}: needs finite low < high, got {self.low}, {self.high}")
        if self.log and self.low <= 0:
            raise ValueError(f"{self.name}: a log range needs low > 0, got {self.low}")


def _per_axle(front: float, rear: float) -> list[float]:
    """A per-corner list (corner order FL RL FR RR) from front and rear values."""
    return [float(front if is_front else rear) for is_front in IS_FRONT]


def _fuzzy(p: Mapping[str, float]) -> dict[str, Any]:
    return {key: _per_axle(p[f"{key}_front"], p[f"{key}_rear"]) for key in ("ke", "kec", "ku")}


def _lqr(p: Mapping[str, float]) -> dict[str, Any]:
    return {"weights": {"acc_ref": 1.0, **{k: float(p[k]) for k in sorted(p)}}}


def _same(p: Mapping[str, float]) -> dict[str, Any]:
    return {k: float(v) for k, v in p.items()}


@dataclasses.dataclass(frozen=True)
class Space:
    """The search space of one controller.

    Attributes:
        controller: the controller's registry name.
        params: the tuned numbers, in a fixed order.
        to_options: maps a point to the controller's keyword options.
    """

    controller: str
    params: tuple[Param, ...]
    to_options: Callable[[Mapping[str, float]], dict[str, Any]] = _same

    @property
    def names(self) -> tuple[str, ...]:
        """The parameter names, in order."""
        return tuple(p.name for p in self.params)

    def options(self, point: Mapping[str, float]) -> dict[str, Any]:
        """The controller options of a point (a scenario's ``[controller]`` keys, less ``name``)."""
        return self.to_options({name: float(point[name]) for name in self.names})

    def table(self, point: Mapping[str, float]) -> dict[str, Any]:
        """The scenario ``[controller]`` table of a point: ``{"name": ..., **options}``."""
        return {"name": self.controller, **self.options(point)}

    def contains(self, point: Mapping[str, float]) -> bool:
        """Every parameter of the space is in ``point`` and within its range."""
        return all(p.name in point and p.low <= point[p.name] <= p.high for p in self.params)

    def with_ranges(self, ranges: Mapping[str, Mapping[str, Any]]) -> Space:
        """A copy with some parameters' ranges replaced.

        Args:
            ranges: ``{name: {"low": ..., "high": ..., "log": ...}}``; a key left
                out keeps its default.

        Raises:
            ValueError: an unknown parameter name, or an invalid range.
        """
        unknown = set(ranges) - set(self.names)
        if unknown:
            raise ValueError(
                f"unknown parameter {sorted(unknown)[0]!r} of {self.controller} "
                f"(its parameters: {', '.join(self.names)})"
            )
        params = tuple(
            dataclasses.replace(
                p, **{k: v for k, v in ranges.get(p.name, {}).items() if v is not None}
            )
            for p in self.params
        )
        return dataclasses.replace(self, params=params)


_GAIN = (100.0, 20000.0)  # N s/m; the sized defaults are 2200-3700 (docs/controllers.md)

DEFAULT_SPACES: dict[str, Space] = {
    "fuzzy": Space(
        "fuzzy",
        (
            Param("ke_front", 0.005, 0.2, unit="m"),
            Param("ke_rear", 0.005, 0.2, unit="m"),
            Param("kec_front", 0.05, 5.0, unit="m/s"),
            Param("kec_rear", 0.05, 5.0, unit="m/s"),
            Param("ku_front", 30.0, 3000.0, unit="N"),
            Param("ku_rear", 30.0, 3000.0, unit="N"),
        ),
        _fuzzy,
    ),
    "skyhook": Space("skyhook", (Param("c_sky", *_GAIN, unit="N s/m"),)),
    "groundhook": Space("groundhook", (Param("c_ground", *_GAIN, unit="N s/m"),)),
    "hybrid": Space(
        "hybrid",
        (
            Param("alpha", 0.0, 1.0, log=False),
            Param("c_sky", *_GAIN, unit="N s/m"),
            Param("c_ground", *_GAIN, unit="N s/m"),
        ),
    ),
    "add": Space("add", (Param("c_on", 50.0, 10000.0, unit="N s/m"),)),
    "sh_add": Space(
        "sh_add",
        (Param("c_on", 50.0, 10000.0, unit="N s/m"), Param("alpha", 1.0, 60.0, unit="rad/s")),
    ),
    "lqr": Space(
        "lqr",
        (
            Param("travel_ref", 0.005, 0.5, unit="m"),
            Param("tyre_ref", 0.0005, 0.1, unit="m"),
            Param("force_ref", 100.0, 20000.0, unit="N"),
        ),
        _lqr,
    ),
}
"""The default search space of every tunable controller (every registry name but ``passive``)."""

TUNABLE: tuple[str, ...] = tuple(DEFAULT_SPACES)


def default_point(controller: str, params: Any = None) -> dict[str, float]:
    """The controller's default gains as a point of its default space.

    Exact for ``fuzzy`` (the paper's domains) and ``lqr`` (:class:`LQRWeights`);
    for the one-gain laws the mean of the four corners' sized defaults (front
    and rear differ by the sprung-mass share). Each study's first trial is
    this point, so a pick is never worse on the training roads than (nearly)
    the defaults it replaces.

    Args:
        controller: a tunable controller.
        params: the vehicle (default the paper's).
    """
    from controllers.add import crossover_frequency, on_state_gain
    from controllers.fuzzy import FRONT_DOMAIN, REAR_DOMAIN
    from controllers.lqr import LQRWeights
    from controllers.skyhook import ground_gain, sky_gain
    from models.params import VehicleParams

    p = VehicleParams.paper() if params is None else params
    mean = lambda a: float(sum(a) / len(a))  # noqa: E731
    points: dict[str, dict[str, float]] = {
        "fuzzy": {
            f"{key}_{axle}": float(domain[i])
            for i, key in enumerate(("ke", "kec", "ku"))
            for axle, domain in (("front", FRONT_DOMAIN), ("rear", REAR_DOMAIN))
        },
        "skyhook": {"c_sky": mean(sky_gain(p))},
        "groundhook": {"c_ground": mean(ground_gain(p))},
        "hybrid": {"alpha": 0.5, "c_sky": mean(sky_gain(p)), "c_ground": mean(ground_gain(p))},
        "add": {"c_on": mean(on_state_gain(p))},
        "sh_add": {"c_on": mean(on_state_gain(p)), "alpha": mean(crossover_frequency(p))},
        "lqr": {
            k: float(getattr(LQRWeights(), k)) for k in ("travel_ref", "tyre_ref", "force_ref")
        },
    }
    return points[controller]


def space_for(controller: str, ranges: Mapping[str, Mapping[str, Any]] | None = None) -> Space:
    """The default space of ``controller`` with the file's overrides applied.

    Raises:
        ValueError: not a tunable controller, or a bad override.
    """
    try:
        space = DEFAULT_SPACES[controller]
    except KeyError:
        raise ValueError(
            f"{controller!r} has no search space (tunable: {', '.join(TUNABLE)})"
        ) from None
    return space.with_ranges(ranges or {})


__all__ = ["DEFAULT_SPACES", "TUNABLE", "Param", "Space", "default_point", "space_for"]
