"""Scenarios: one TOML file says what to simulate; :func:`simulate` runs it.

A scenario names a vehicle (overrides of the paper's), a road, a controller,
a damper mode, an engine, the duration, timestep, control rate and the
settling time before metrics start. Every key is checked before anything
runs: an unknown key, a wrong type or an out-of-range value is a
``ValueError`` naming the key.

Example (``scenarios/paper.toml``)::

    name = "paper"
    engine = "mujoco"
    duration = 10.0
    timestep = 0.001
    control_rate = 1000.0
    settle = 2.0
    damper = "ideal"
    controller = "fuzzy"  # or a table: [controller] name = "skyhook", c_sky = 2500.0

    [road]
    type = "sine"  # sine | bump | pothole | iso8608
    amplitude = 0.02
    omega = 13.0
    speed = 20.0
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from controllers.registry import CONTROLLER_NAMES, make_controller
from models.damper import DAMPER_MODES, TOPOLOGIES, make_damper
from models.params import VehicleParams
from models.schema import read_toml
from sim.road import ISO8608_BAND, ISO8608_CLASSES, BumpRoad, Road, SineRoad, iso8608_road

ENGINES = ("mujoco", "linear", "lumped")

# Road parameters per type: name -> (default, check) where check(value) says what is wrong.
_NUMBER = (int, float)


def _positive(v: float) -> str:
    return "" if v > 0 else "must be positive"


def _non_negative(v: float) -> str:
    return "" if v >= 0 else "must not be negative"


def _unit_interval(v: float) -> str:
    return "" if 0 <= v <= 1 else "must be between 0 and 1"


def _any(_: object) -> str:
    return ""


def _road_spacing(v: float) -> str:
    top = ISO8608_BAND[1]
    if 0 < v < 0.5 / top:
        return ""
    return f"must be below {0.5 / top:.3f} m (the ISO 8608 band reaches {top} cycles/m)"


def _road_class(v: str) -> str:
    return "" if v in ISO8608_CLASSES else f"must be one of {', '.join(ISO8608_CLASSES)}"


_ROAD_SCHEMA: dict[str, dict[str, tuple[Any, type | tuple[type, ...], Any]]] = {
    "sine": {
        "amplitude": (0.02, _NUMBER, _non_negative),
        "omega": (13.0, _NUMBER, _positive),
        "speed": (20.0, _NUMBER, _positive),
        "antisymmetric": (False, bool, _any),
    },
    "bump": {
        "height": (0.05, _NUMBER, _positive),
        "length": (0.5, _NUMBER, _positive),
        "speed": (10.0, _NUMBER, _positive),
        "start": (0.5, _NUMBER, _non_negative),
    },
    "pothole": {
        "depth": (0.05, _NUMBER, _positive),
        "length": (0.5, _NUMBER, _positive),
        "speed": (10.0, _NUMBER, _positive),
        "start": (0.5, _NUMBER, _non_negative),
    },
    "iso8608": {
        "road_class": ("C", str, _road_class),
        "speed": (20.0, _NUMBER, _positive),
        "seed": (0, int, _non_negative),
        "correlation": (0.0, _NUMBER, _unit_interval),
        "dx": (0.05, _NUMBER, _road_spacing),
    },
}

_TOP_SCHEMA: dict[str, tuple[Any, type | tuple[type, ...], Any]] = {
    "name": ("scenario", str, _any),
    "engine": ("mujoco", str, lambda v: "" if v in ENGINES else f"must be one of {ENGINES}"),
    "duration": (10.0, _NUMBER, _positive),
    "timestep": (0.001, _NUMBER, _positive),
    "control_rate": (1000.0, _NUMBER, _positive),
    "settle": (2.0, _NUMBER, _non_negative),
    "damper": (
        "ideal",
        str,
        lambda v: "" if v in DAMPER_MODES else f"must be one of {', '.join(DAMPER_MODES)}",
    ),
    "topology": (
        "parallel",
        str,
        lambda v: "" if v in TOPOLOGIES else f"must be one of {', '.join(TOPOLOGIES)}",
    ),
}


def _check(section: str, key: str, value: Any, kind: Any, check: Any) -> Any:
    where = f"{section}{key}" if not section else f"[{section}] {key}"
    if kind is bool:
        ok = isinstance(value, bool)
    elif kind is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif kind == _NUMBER:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        if ok and not math.isfinite(value):
            raise ValueError(f"{where} must be finite, got {value}")
    else:
        ok = isinstance(value, kind)
    if not ok:
        expected = {bool: "true or false", int: "an integer", str: "a string"}.get(kind, "a number")
        raise ValueError(f"{where} must be {expected}, got {value!r}")
    problem = check(value)
    if problem:
        raise ValueError(f"{where} {problem}, got {value!r}")
    return float(value) if kind == _NUMBER else value


def _unknown(section: str, keys: Any, known: Any) -> None:
    for key in keys:
        if key not in known:
            where = "scenario" if not section else f"[{section}]"
            raise ValueError(f"unknown key {key!r} in {where} (known: {', '.join(sorted(known))})")


def _road_schema(road: Mapping[str, Any]) -> dict[str, Any]:
    """The parameter schema of a road table's type; refuses a bad type or an unknown key."""
    road_type = road.get("type")
    if not isinstance(road_type, str) or road_type not in _ROAD_SCHEMA:
        raise ValueError(f"[road] type must be one of {', '.join(_ROAD_SCHEMA)}, got {road_type!r}")
    _unknown("road", road, {"type", *_ROAD_SCHEMA[road_type]})
    return _ROAD_SCHEMA[road_type]


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A validated scenario (see the module docstring for the file format).

    Attributes:
        name: label used in outputs.
        vehicle: the vehicle.
        road: road type and its parameters, e.g. ``{"type": "sine", "amplitude": 0.02, ...}``.
        controller: controller name.
        controller_options: keyword options of the controller.
        damper: damper mode (``ideal``, ``clipped``, ``mr``).
        engine: ``mujoco``, ``linear`` or ``lumped``.
        duration: s.
        timestep: s.
        control_rate: controller calls per second, Hz.
        settle: metrics ignore ``t < settle``, s.
        topology: ``parallel`` (the passive damper stays, the paper's) or
            ``replace`` (the damper is the only one): :mod:`models.damper`.
    """

    name: str = "scenario"
    vehicle: VehicleParams = dataclasses.field(default_factory=VehicleParams.paper)
    road: Mapping[str, Any] = dataclasses.field(default_factory=lambda: {"type": "sine"})
    controller: str = "passive"
    controller_options: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    damper: str = "ideal"
    engine: str = "mujoco"
    duration: float = 10.0
    timestep: float = 0.001
    control_rate: float = 1000.0
    settle: float = 2.0
    topology: str = "parallel"

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> Scenario:
        """Validate a parsed scenario.

        Raises:
            ValueError: naming the offending key.
        """
        known = {*_TOP_SCHEMA, "controller", "road", "vehicle"}
        _unknown("", data, known)
        values: dict[str, Any] = {}
        for key, (default, kind, check) in _TOP_SCHEMA.items():
            values[key] = _check("", key, data[key], kind, check) if key in data else default

        controller = data.get("controller", "passive")
        options: dict[str, Any] = {}
        if isinstance(controller, Mapping):
            options = dict(controller)
            controller = options.pop("name", None)
            if controller is None:
                raise ValueError("[controller] needs a 'name'")
        if not isinstance(controller, str) or controller not in CONTROLLER_NAMES:
            raise ValueError(
                f"controller must be one of {', '.join(CONTROLLER_NAMES)}, got {controller!r}"
            )

        road = data.get("road", {"type": "sine"})
        if not isinstance(road, Mapping):
            raise ValueError(f"[road] must be a table, got {road!r}")
        road_type = road.get("type", "sine")
        schema = _road_schema({**road, "type": road_type})
        road_values: dict[str, Any] = {"type": road_type}
        for key, (default, kind, check) in schema.items():
            road_values[key] = (
                _check("road", key, road[key], kind, check) if key in road else default
            )

        vehicle = data.get("vehicle", {})
        if not isinstance(vehicle, Mapping):
            raise ValueError(f"[vehicle] must be a table, got {vehicle!r}")
        try:
            params = VehicleParams.from_mapping(vehicle)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"[vehicle] {exc}") from None

        scenario = cls(
            vehicle=params,
            road=road_values,
            controller=controller,
            controller_options=options,
            **values,
        )
        return scenario

    @classmethod
    def from_toml(cls, path: str | Path) -> Scenario:
        """Read and validate a scenario file.

        Raises:
            ValueError: missing file, bad TOML, or a bad key (the file is named).
        """
        data = read_toml(path, kind="scenario")
        try:
            return cls.from_mapping(data)
        except ValueError as exc:
            raise ValueError(f"scenario file {str(path)!r}: {exc}") from None

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Every field, then the cross-field checks (timestep against the wheel hop,
        control rate, settle window); runs on construction and on :meth:`replace`.

        Raises:
            ValueError: naming the key.
        """
        from sim.metrics import MIN_SAMPLE_RATE
        from sim.runner import check_timestep, control_steps, step_count

        for key, (_, kind, check) in _TOP_SCHEMA.items():
            _check("", key, getattr(self, key), kind, check)
        if self.controller not in CONTROLLER_NAMES:
            raise ValueError(
                f"controller must be one of {', '.join(CONTROLLER_NAMES)}, got {self.controller!r}"
            )
        for key, (_, kind, check) in _road_schema(self.road).items():
            if key in self.road:
                _check("road", key, self.road[key], kind, check)

        check_timestep(self.vehicle, self.timestep)
        step_count(self.duration, self.timestep)
        if self.timestep > 1.0 / MIN_SAMPLE_RATE:
            raise ValueError(
                f"timestep {self.timestep:g} s is too coarse for the ISO 2631 comfort "
                f"weighting: use at most {1 / MIN_SAMPLE_RATE:g} s"
            )
        try:
            control_steps(self.timestep, 1.0 / self.control_rate)
        except ValueError:
            raise ValueError(
                f"control_rate {self.control_rate:g} Hz must divide the physics rate "
                f"{1 / self.timestep:g} Hz"
            ) from None
        if self.control_rate * self.duration < 1.0:
            raise ValueError(
                f"control_rate {self.control_rate:g} Hz calls the controller less than once "
                f"in {self.duration:g} s"
            )
        if self.settle >= self.duration:
            raise ValueError(
                f"settle ({self.settle:g} s) must be shorter than duration ({self.duration:g} s)"
            )
        self.make_controller()  # unknown controller options fail here, before any run

    def make_road(self) -> Road:
        """The road object for this scenario."""
        r = dict(self.road)
        kind = r.pop("type")
        p = self.vehicle
        if kind == "sine":
            return SineRoad(p, **r)
        if kind == "bump":
            return BumpRoad(p, **r)
        if kind == "pothole":
            return BumpRoad(p, height=-r.pop("depth"), **r)
        return iso8608_road(
            p,
            r["road_class"],
            speed=r["speed"],
            duration=self.duration,
            seed=r["seed"],
            dx=r["dx"],
            correlation=r["correlation"],
        )

    def make_controller(self):
        """A fresh controller for this scenario.

        Raises:
            ValueError: an option the controller does not take.
        """
        try:
            return make_controller(self.controller, self.vehicle, **self.controller_options)
        except (TypeError, AttributeError) as exc:  # an option of the wrong kind
            raise ValueError(f"[controller] {self.controller}: bad options: {exc}") from None

    def replace(self, **changes: Any) -> Scenario:
        """A copy with ``changes``, validated again (on construction)."""
        return dataclasses.replace(self, **changes)

    def describe(self) -> dict[str, Any]:
        """JSON-ready summary (vehicle overrides only where they differ from the paper)."""
        paper = dataclasses.asdict(VehicleParams.paper())
        mine = dataclasses.asdict(self.vehicle)
        return {
            "name": self.name,
            "engine": self.engine,
            "controller": self.controller,
            "controller_options": dict(self.controller_options),
            "damper": self.damper,
            "topology": self.topology,
            "road": dict(self.road),
            "duration": self.duration,
            "timestep": self.timestep,
            "control_rate": self.control_rate,
            "settle": self.settle,
            "vehicle_overrides": {k: v for k, v in mine.items() if paper[k] != v},
        }


def make_plant(scenario: Scenario, engine: str | None = None):
    """The plant for ``engine`` (default the scenario's)."""
    engine = scenario.engine if engine is None else engine
    passive = scenario.topology == "parallel"
    if engine == "mujoco":
        from sim.mujoco_engine import MujocoCar

        return MujocoCar(scenario.vehicle, timestep=scenario.timestep, passive_damping=passive)
    if engine == "linear":
        from sim.linear_engine import LinearCar

        return LinearCar(scenario.vehicle, timestep=scenario.timestep, passive_damping=passive)
    if engine == "lumped":
        from sim.lumped_engine import LumpedCar

        return LumpedCar(scenario.vehicle, timestep=scenario.timestep, passive_damping=passive)
    raise ValueError(f"unknown engine {engine!r} (valid: {', '.join(ENGINES)})")


def simulate(scenario: Scenario, engine: str | None = None, *, controller=None, damper=None):
    """Run a scenario.

    Args:
        scenario: what to run.
        engine: ``"mujoco"`` or ``"linear"``; default the scenario's.
        controller: a controller object to use instead of the scenario's
            (for studies of controller variants that have no name).
        damper: a damper-mode object to use instead of the scenario's (for
            example an MR damper with other device parameters).

    Returns:
        A :class:`sim.runner.Trajectory`.

    Raises:
        ValueError: a bad engine name.
        SimulationDiverged: the run blew up.
    """
    from sim.runner import run

    engine = scenario.engine if engine is None else engine
    plant = make_plant(scenario, engine)
    meta = scenario.describe() | {"engine": engine}
    if controller is None:
        controller = scenario.make_controller()
    else:
        meta["controller"] = getattr(controller, "name", type(controller).__name__)
        meta["controller_options"] = {}
    if damper is not None:
        meta["damper"] = getattr(damper, "mode", type(damper).__name__)
    if damper is None:
        damper = make_damper(
            scenario.damper,
            topology=scenario.topology,
            c_passive=scenario.vehicle.c_susp,
            adds_to_passive=getattr(controller, "adds_to_passive", False),
        )
    return run(
        plant,
        controller,
        damper,
        scenario.make_road(),
        duration=scenario.duration,
        control_period=1.0 / scenario.control_rate,
        meta=meta,
    )
