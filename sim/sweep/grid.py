"""The sweep file: its schema, the grid and its cases.

The file is validated by pydantic (:mod:`models.schema`): an unknown key, a
wrong type (``speed = ["fast"]``), an empty list or an unknown name is one
:class:`~models.errors.UserError` line naming the key; then every case is
validated as a :class:`~sim.scenario.Scenario`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any

import pydantic

from controllers.registry import CONTROLLER_NAMES, ignores_damper
from models.damper import DAMPER_MODES, TOPOLOGIES
from models.errors import UserError
from models.params import VehicleParams
from models.schema import Schema, StrictSchema, read_toml, validate
from sim.resources import one_blas_thread
from sim.road import ISO8608_CLASSES
from sim.scenario import Scenario

SWEEP_KEYS: tuple[str, ...] = (
    "duration",
    "engine",
    "timestep",
    "control_rate",
    "settle",
    "correlation",
    "device",
)
"""Keys of ``[sweep]``: the settings every case shares (``correlation`` goes to the road,
``device``, an MR device file, to every ``mr`` case's damper)."""

GRID_KEYS: tuple[str, ...] = ("controller", "damper", "topology", "road_class", "speed", "seed")
"""Keys of ``[grid]``; ``controller`` and ``road_class`` are required."""

GRID_DEFAULTS: dict[str, list[Any]] = {
    "damper": ["ideal"],
    "topology": ["parallel"],
    "speed": [20.0],
    "seed": [0],
}


def actuators(controller: str, dampers: Sequence[str], topologies: Sequence[str]):
    """The (damper recorded, damper mode run, topology) of each case of ``controller``.

    A controller that ignores the damper axis (its class's ``ignores_damper``:
    passive, LQR) runs once, as an ideal force on the paper's ``parallel`` car;
    passive records its damper as ``none`` (it has no controllable force). The
    others run every damper mode in every topology.
    """
    if ignores_damper(controller):
        return [("none" if controller == "passive" else "ideal", "ideal", "parallel")]
    return [(d, d, t) for t in topologies for d in dampers]


ROAD_DX = 0.05  # m, ISO 8608 profile spacing

ROAD_COLUMNS: tuple[str, ...] = ("road_class", "speed", "seed")
INPUT_COLUMNS: tuple[str, ...] = ("controller", "damper", "topology", *ROAD_COLUMNS)


# --------------------------------------------------------------------------- the schema


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _is_str(v: Any) -> bool:
    return isinstance(v, str)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _axis(what: str, ok: Callable[[Any], bool], valid: Sequence[str] = ()) -> Any:
    """A grid axis: a non-empty list of ``what`` (one of ``valid`` when given)."""

    def check(values: Any) -> list[Any]:
        if not isinstance(values, list) or not values or not all(ok(v) for v in values):
            raise ValueError(f"must be a non-empty list of {what}")
        for v in values:
            if valid and v not in valid:
                raise ValueError(f"unknown {v!r} (valid: {', '.join(valid)})")
        return values

    return Annotated[Any, pydantic.AfterValidator(check)]


def _number_or_axis(value: Any) -> Any:
    if _is_number(value):
        return float(value)
    if isinstance(value, list) and value and all(_is_number(v) for v in value):
        return [float(v) for v in value]
    raise ValueError("must be a number or a non-empty list of numbers")


class SweepSettings(StrictSchema):
    """``[sweep]``: what every case shares (defaults: those of :class:`Scenario`)."""

    duration: float | None = None
    engine: str | None = None
    timestep: float | None = None
    control_rate: float | None = None
    settle: float | None = None
    correlation: float | None = None
    device: str | None = None


class GridTable(StrictSchema):
    """``[grid]``: lists, every combination is one case."""

    controller: _axis("controller names", _is_str, CONTROLLER_NAMES)
    road_class: _axis("ISO 8608 classes", _is_str, tuple(ISO8608_CLASSES))
    damper: _axis("damper modes", _is_str, DAMPER_MODES) = GRID_DEFAULTS["damper"]
    topology: _axis("damper topologies", _is_str, TOPOLOGIES) = GRID_DEFAULTS["topology"]
    speed: _axis("numbers (m/s)", _is_number) = GRID_DEFAULTS["speed"]
    seed: _axis("integers", _is_int) = GRID_DEFAULTS["seed"]


class _Overrides(Schema):
    model_config = pydantic.ConfigDict(validate_default=False)  # absent: no override


VehicleTable = pydantic.create_model(
    "VehicleTable",
    __base__=_Overrides,
    **{
        name: (Annotated[Any, pydantic.AfterValidator(_number_or_axis)], None)
        for name in VehicleParams.field_names()
    },
)
"""``[vehicle]``: VehicleParams overrides, a number or a list (which joins the grid)."""


class SweepFile(StrictSchema):
    """A sweep file: ``[sweep]``, ``[grid]``, optional ``[vehicle]``."""

    sweep: SweepSettings = SweepSettings()
    grid: GridTable
    vehicle: VehicleTable = VehicleTable()  # type: ignore[valid-type]


# --------------------------------------------------------------------------- the cases


@dataclasses.dataclass(frozen=True)
class Case:
    """One point of the grid.

    Attributes:
        case_id: 16 hex digits, a hash of the canonical scenario (stable across runs).
        index: position in grid order.
        inputs: the grid point: ``controller``, ``damper`` (as recorded),
            ``road_class``, ``speed`` (m/s), ``seed`` and every ``[vehicle]`` key.
        scenario: the validated scenario the case runs.
    """

    case_id: str
    index: int
    inputs: Mapping[str, Any]
    scenario: Scenario

    @property
    def label(self) -> str:
        """Short human-readable name (:func:`case_label`)."""
        return case_label(self.inputs)


@dataclasses.dataclass(frozen=True)
class Sweep:
    """A validated sweep.

    Attributes:
        source: where it came from (a file name or ``"<mapping>"``), for titles.
        settings: the ``[sweep]`` table with defaults filled in.
        vehicle_keys: the ``[vehicle]`` keys (input columns of every row).
        cases: every case, in grid order (road case major).
    """

    source: str
    settings: Mapping[str, Any]
    vehicle_keys: tuple[str, ...]
    cases: tuple[Case, ...]


def case_id(scenario: Scenario) -> str:
    """Stable id of a scenario: 16 hex digits of the SHA-256 of its canonical JSON.

    The label (``name``) is left out; vehicle parameters enter only where they
    differ from the paper's, so an override equal to the default changes nothing.
    """
    canonical = scenario.describe()
    canonical.pop("name")
    text = json.dumps(canonical, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def _settings(table: SweepSettings) -> dict[str, Any]:
    """The ``[sweep]`` table, checked by a probe scenario, with defaults filled in."""
    given = table.model_dump(exclude_none=True)
    top = {k: v for k, v in given.items() if k not in ("correlation", "device")}
    road: dict[str, Any] = {"type": "iso8608"}
    if "correlation" in given:
        road["correlation"] = given["correlation"]
    try:
        probe = Scenario.from_mapping({**top, "road": road})
    except ValueError as exc:
        text = str(exc).removeprefix("scenario: ").removeprefix("[road] ")
        raise UserError(f"[sweep] {text}") from None
    return {
        "engine": probe.engine,
        "duration": probe.duration,
        "timestep": probe.timestep,
        "control_rate": probe.control_rate,
        "settle": probe.settle,
        "correlation": probe.road["correlation"],
        "device": _device(given.get("device")),
    }


def _device(path: str | None) -> str | None:
    """The ``[sweep] device`` file, loaded once to refuse a bad one before any case."""
    if path is None:
        return None
    from models.device import load_device

    try:
        load_device(path)
    except UserError as exc:
        raise UserError(f"[sweep] device: {exc}") from None
    return path


def _parse(data: Mapping[str, Any], source: str) -> SweepFile:
    try:
        return validate(SweepFile, data, source=source)
    except UserError as exc:
        text = str(exc)
        if not data.get("grid") and (f"{source}: grid:" in text or "[grid]" in text):
            raise UserError(
                f"{source}: the [grid] is empty: it needs at least controller and road_class lists"
            ) from None
        raise


def sweep_from_mapping(data: Mapping[str, Any], *, source: str = "<mapping>") -> Sweep:
    """Validate a parsed sweep file and expand its grid.

    Args:
        data: the parsed TOML (tables ``sweep``, ``grid``, ``vehicle``).
        source: a name for titles and messages.

    Returns:
        The sweep with every case validated.

    Raises:
        UserError: one line naming the problem (unknown key, wrong type, empty
            grid or list, unknown name, a repeated case, an invalid case).
    """
    parsed = _parse(data, source)
    settings = _settings(parsed.sweep)
    axes = parsed.grid.model_dump()
    vehicle = parsed.vehicle.model_dump(exclude_unset=True)
    vehicle_fixed = {k: v for k, v in vehicle.items() if not isinstance(v, list)}
    vehicle_axes = {k: v for k, v in vehicle.items() if isinstance(v, list)}

    road_axes = {k: axes[k] for k in ROAD_COLUMNS} | vehicle_axes
    cases: list[Case] = []
    seen: set[str] = set()
    with one_blas_thread():  # validating builds controllers, some cached per process
        for point in itertools.product(*road_axes.values()):
            road_point = dict(zip(road_axes, point, strict=True))
            overrides = vehicle_fixed | {k: road_point.pop(k) for k in vehicle_axes}
            for controller in axes["controller"]:
                for recorded, mode, topology in actuators(
                    controller, axes["damper"], axes["topology"]
                ):
                    case = _make_case(
                        settings, controller, (recorded, mode, topology), road_point, overrides
                    )
                    if case.case_id in seen:
                        raise UserError(f"the grid repeats case {case.label}")
                    seen.add(case.case_id)
                    cases.append(dataclasses.replace(case, index=len(cases)))
    return Sweep(source=source, settings=settings, vehicle_keys=tuple(vehicle), cases=tuple(cases))


def case_label(inputs: Mapping[str, Any]) -> str:
    """Short human-readable name of a grid point, e.g. ``fuzzy/mr C 20m/s s0 m_body=900``."""
    extra = "".join(f" {k}={inputs[k]}" for k in inputs if k not in INPUT_COLUMNS)
    replace = "+replace" if inputs.get("topology", "parallel") == "replace" else ""
    return (
        f"{inputs['controller']}/{inputs['damper']}{replace} {inputs['road_class']} "
        f"{inputs['speed']:g}m/s s{inputs['seed']}{extra}"
    )


def _make_case(
    settings: Mapping[str, Any],
    controller: str,
    actuator: tuple[str, str, str],
    road_point: Mapping[str, Any],
    overrides: Mapping[str, Any],
) -> Case:
    """One validated case (``index`` 0; the caller numbers it); ``actuator`` is one
    of :func:`actuators`."""
    recorded, mode, topology = actuator
    raw = {
        "controller": controller, "damper": recorded, "topology": topology, **road_point,
        **overrides,
    }  # fmt: skip
    top = {k: v for k, v in settings.items() if k not in ("correlation", "device")}
    road = {"type": "iso8608", **road_point, "correlation": settings["correlation"], "dx": ROAD_DX}
    damper = {"mode": mode, "topology": topology}
    if mode == "mr" and settings["device"] is not None:
        damper["device"] = settings["device"]
    mapping = {**top, "name": "", "controller": controller, "damper": damper, "road": road}
    try:
        scenario = Scenario.from_mapping({**mapping, "vehicle": dict(overrides)})
    except ValueError as exc:
        raise UserError(f"case {case_label(raw)}: {exc}") from None
    inputs = {
        "controller": controller,
        "damper": recorded,
        "topology": topology,
        **{k: scenario.road[k] for k in ROAD_COLUMNS},
        **{k: getattr(scenario.vehicle, k) for k in overrides},
    }
    label = case_label(inputs)
    return Case(case_id(scenario), 0, inputs, dataclasses.replace(scenario, name=label))


def load_sweep(path: str | Path) -> Sweep:
    """Read, validate and expand a sweep file.

    Raises:
        UserError: missing file, bad TOML or a bad sweep (the file is named).
    """
    data = read_toml(path, kind="sweep")
    source = f"sweep file {str(path)!r}"
    settings = data.get("sweep")
    if isinstance(settings, dict) and isinstance(settings.get("device"), str):
        device = Path(settings["device"]).expanduser()  # relative to the sweep file
        data["sweep"] = settings | {
            "device": str(device if device.is_absolute() else Path(path).parent / device)
        }
    try:
        sweep = sweep_from_mapping(data, source=source)
    except UserError as exc:
        text = str(exc)
        raise UserError(text if text.startswith(source) else f"{source}: {text}") from None
    return dataclasses.replace(sweep, source=str(path))
