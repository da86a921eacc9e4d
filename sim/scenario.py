"""Scenarios: one TOML file says what to simulate; :func:`simulate` runs it.

A scenario names a vehicle (overrides of the paper's), a road, a controller,
a damper mode, an engine, the duration, timestep, control rate and the
settling time before metrics start. Every key is checked before anything
runs, through one pydantic schema (:class:`ScenarioFile`): an unknown key, a
wrong type or an out-of-range value is a one-line
:class:`~models.errors.UserError` naming the file and the key.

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

The damper may also be a table: its topology (``parallel``, the paper's: the
passive damper stays; ``replace``: the controlled damper is the only one) and,
in mode ``mr`` only, the MR device, inline or as a device file (relative to
the scenario file; ``suspension fit-damper`` writes one)::

    [damper]
    mode = "mr"
    topology = "replace"
    device = "my_damper.toml"  # or a [damper.device] table:
    # [damper.device]
    # tau = 0.0  # any field of models.mr_damper.MRDamperParams
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Literal

import pydantic

from controllers.base import adds_to_passive as controller_adds
from controllers.registry import CONTROLLER_NAMES, check_options, controller_class, make_controller
from models.damper import DamperSpec, MRDamperMode
from models.errors import UserError
from models.mr_damper import MRDamperParams
from models.params import VehicleParams
from models.schema import Schema, number, read_toml, validate
from sim.road import Road, RoadSpec, SineRoadSpec, road_spec

if TYPE_CHECKING:
    from sim.runner import Trajectory

ENGINES = ("mujoco", "linear", "lumped")
DEFAULT_CONTROLLER = "passive"
"""The controller of a scenario that names none (files and Python alike)."""


class ScenarioFile(Schema):
    """The schema of a scenario file (and of :class:`Scenario`'s fields): defaults live here.

    ``controller`` (a name, or a table with ``name`` and the controller's
    options) is read apart, because its options' schema depends on the name.
    """

    schema_name: ClassVar[str] = "scenario"
    name: str = pydantic.Field("scenario", strict=True)
    engine: Literal["mujoco", "linear", "lumped"] = "mujoco"
    duration: float = number(10.0, unit="s", gt=0.0)
    timestep: float = number(0.001, unit="s", gt=0.0)
    control_rate: float = number(1000.0, unit="Hz", gt=0.0)
    settle: float = number(2.0, unit="s", ge=0.0)
    damper: DamperSpec = DamperSpec()
    road: RoadSpec = SineRoadSpec()
    vehicle: VehicleParams = VehicleParams()


def _default(name: str) -> Any:
    return ScenarioFile.model_fields[name].default


def _controller(value: Any, *, source: str) -> tuple[str, dict[str, Any]]:
    """``controller = "name"`` or ``[controller] name = ...`` -> (name, options)."""
    options: dict[str, Any] = {}
    if isinstance(value, Mapping) and "file" in value:
        if set(value) != {"file"}:
            raise UserError(f"{source}: [controller] file: must be the table's only key")
        from sim.tune import load_tuned_controller  # sim.tune imports this module

        value = load_tuned_controller(value["file"])
    if isinstance(value, Mapping):
        options = dict(value)
        value = options.pop("name", None)
        if value is None:
            raise UserError(f"{source}: [controller] name: missing (required)")
    if not isinstance(value, str) or value not in CONTROLLER_NAMES:
        raise UserError(
            f"{source}: controller: must be one of {', '.join(CONTROLLER_NAMES)}, got {value!r}"
        )
    return value, options


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A validated scenario (see the module docstring for the file format).

    Constructed in Python or from a file, every field goes through
    :class:`ScenarioFile`, so a partial road gets its type's defaults
    (``Scenario(road={"type": "iso8608", "road_class": "C"})``).

    Attributes:
        name: label used in outputs.
        vehicle: the vehicle.
        road: road type and its parameters with every default filled in,
            e.g. ``{"type": "sine", "amplitude": 0.02, ...}`` (read-only use).
        controller: controller name.
        controller_options: keyword options of the controller (validated by
            its ``Options`` schema).
        damper: damper mode (``ideal``, ``clipped``, ``mr``).
        damper_device: the MR device in mode ``mr``: its parameters, or the
            path of a device file (:mod:`models.device`); None: the defaults.
        engine: ``mujoco``, ``linear`` or ``lumped``.
        duration: s.
        timestep: s.
        control_rate: controller calls per second, Hz.
        settle: metrics ignore ``t < settle``, s.
        topology: ``parallel`` (the passive damper stays, the paper's) or
            ``replace`` (the damper is the only one): :mod:`models.damper`; in a
            file, ``[damper] topology``.
    """

    name: str = _default("name")
    vehicle: VehicleParams = dataclasses.field(default_factory=VehicleParams.paper)
    road: Mapping[str, Any] = dataclasses.field(default_factory=lambda: {"type": "sine"})
    controller: str = DEFAULT_CONTROLLER
    controller_options: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    damper: str = _default("damper").mode
    damper_device: MRDamperParams | str | None = None
    engine: str = _default("engine")
    duration: float = _default("duration")
    timestep: float = _default("timestep")
    control_rate: float = _default("control_rate")
    settle: float = _default("settle")
    topology: str = _default("damper").topology

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], *, source: str = "scenario") -> Scenario:
        """Validate a parsed scenario.

        Args:
            data: the parsed file.
            source: how messages name it (``"scenario file 'x.toml'"``).

        Raises:
            UserError: one line naming the source, the key and the problem.
        """
        data = dict(data)
        controller, options = _controller(data.pop("controller", DEFAULT_CONTROLLER), source=source)
        if "road" in data:  # its own messages: "[road] key", not pydantic's "[road.sine] key"
            data["road"] = road_spec(data["road"], source=source)
        spec = validate(ScenarioFile, data, source=source)
        check_options(controller, options, source=source)
        try:
            return cls(
                name=spec.name,
                vehicle=spec.vehicle,
                road=spec.road.model_dump(),
                controller=controller,
                controller_options=options,
                damper=spec.damper.mode,
                damper_device=spec.damper.device,
                topology=spec.damper.topology,
                engine=spec.engine,
                duration=spec.duration,
                timestep=spec.timestep,
                control_rate=spec.control_rate,
                settle=spec.settle,
            )
        except UserError as exc:
            raise UserError(f"{source}: {exc}") from None

    @classmethod
    def from_toml(cls, path: str | Path) -> Scenario:
        """Read and validate a scenario file.

        Files it names (``[damper] device``, ``[controller] file``) are taken
        relative to the scenario file's folder.

        Raises:
            UserError: missing file, bad TOML, or a bad key (the file is named).
        """
        data = read_toml(path, kind="scenario")
        controller = data.get("controller")
        if isinstance(controller, dict) and isinstance(controller.get("file"), str):
            controller["file"] = str(_beside(path, controller["file"]))
        damper = data.get("damper")
        if isinstance(damper, dict) and isinstance(damper.get("device"), str) and damper["device"]:
            # A device file is named relative to the scenario file's folder.
            data["damper"] = damper | {"device": str(_beside(path, damper["device"]))}
        return cls.from_mapping(data, source=f"scenario file {str(path)!r}")

    def __post_init__(self) -> None:
        self.validate()

    def _fields(self) -> ScenarioFile:
        """This scenario's fields through the file schema (the road's defaults filled in)."""
        damper: dict[str, Any] = {"mode": self.damper, "topology": self.topology}
        if self.damper_device is not None:
            damper["device"] = self.damper_device
        values = {
            "name": self.name,
            "engine": self.engine,
            "duration": self.duration,
            "timestep": self.timestep,
            "control_rate": self.control_rate,
            "settle": self.settle,
            "damper": damper,
            "road": road_spec(self.road, source="scenario"),
            "vehicle": self.vehicle,
        }
        if not isinstance(self.vehicle, VehicleParams):
            raise UserError(f"scenario: vehicle must be a VehicleParams, got {self.vehicle!r}")
        return validate(ScenarioFile, values, source="scenario")

    def validate(self) -> None:
        """Every field, then the cross-field checks (timestep against the wheel hop,
        control rate, settle window); runs on construction and on :meth:`replace`.

        Raises:
            UserError: naming the key.
        """
        from sim.metrics import MIN_SAMPLE_RATE
        from sim.runner import check_timestep, control_steps, step_count

        spec = self._fields()
        for key in ("duration", "timestep", "control_rate", "settle"):
            object.__setattr__(self, key, getattr(spec, key))
        object.__setattr__(self, "road", spec.road.model_dump())
        controller, _ = _controller(self.controller, source="scenario")
        check_options(controller, self.controller_options, source="scenario")

        check_timestep(self.vehicle, self.timestep)
        step_count(self.duration, self.timestep)
        if self.timestep > 1.0 / MIN_SAMPLE_RATE:
            raise UserError(
                f"timestep {self.timestep:g} s is too coarse for the ISO 2631 comfort "
                f"weighting: use at most {1 / MIN_SAMPLE_RATE:g} s"
            )
        try:
            control_steps(self.timestep, 1.0 / self.control_rate)
        except ValueError:
            raise UserError(
                f"control_rate {self.control_rate:g} Hz must divide the physics rate "
                f"{1 / self.timestep:g} Hz"
            ) from None
        if self.control_rate * self.duration < 1.0:
            raise UserError(
                f"control_rate {self.control_rate:g} Hz calls the controller less than once "
                f"in {self.duration:g} s"
            )
        if self.settle >= self.duration:
            raise UserError(
                f"settle ({self.settle:g} s) must be shorter than duration ({self.duration:g} s)"
            )
        spec.road.check(self.vehicle, duration=self.duration, timestep=self.timestep)

    def make_road(self) -> Road:
        """The road object for this scenario."""
        return self.road_spec.build(self.vehicle, duration=self.duration)

    @property
    def road_spec(self) -> RoadSpec:
        """The road as its typed spec (``.speed``, ``.type``, ...)."""
        return road_spec(self.road, source="scenario")

    def make_damper(self, *, adds_to_passive: bool | None = None):
        """A fresh damper for this scenario's mode, topology and MR device.

        Args:
            adds_to_passive: whether the controller's output is a force added to
                the passive damper (``replace`` adds the passive force it
                removes); default: the scenario's controller class says.
        """
        if adds_to_passive is None:
            adds_to_passive = controller_adds(controller_class(self.controller))
        spec = DamperSpec(mode=self.damper, topology=self.topology, device=self.damper_device)
        return spec.build(c_passive=self.vehicle.c_susp, adds_to_passive=adds_to_passive)

    def make_controller(self):
        """A fresh controller for this scenario.

        Raises:
            UserError: an option the controller does not take.
        """
        return make_controller(self.controller, self.vehicle, **self.controller_options)

    def replace(self, **changes: Any) -> Scenario:
        """A copy with ``changes``, validated again (on construction)."""
        return dataclasses.replace(self, **changes)

    def _device_record(self) -> dict[str, Any]:
        """What a run records about its MR device: the parameters, or for a device
        file its path, SHA-256, model, parameters and fit error."""
        if isinstance(self.damper_device, str):
            from models.device import load_device

            return load_device(self.damper_device).describe()
        return self.damper_device.model_dump()

    def describe(self) -> dict[str, Any]:
        """JSON-ready summary (vehicle overrides only where they differ from the paper)."""
        paper = VehicleParams.paper().model_dump()
        mine = self.vehicle.model_dump()
        device = {} if self.damper_device is None else {"damper_device": self._device_record()}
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
        } | device


def _beside(path: str | Path, name: str) -> Path:
    """A file a scenario names (a device, a tuned controller): relative to its folder."""
    named = Path(name).expanduser()
    return named if named.is_absolute() else Path(path).parent / named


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
    raise UserError(f"unknown engine {engine!r} (valid: {', '.join(ENGINES)})")


COMPILE_AFTER_STEPS = 40_000
"""Steps a process runs in the interpreted loop, of runs the compiled loop could take,
before :func:`simulate` loads the compiled one (numba and its cached kernels:
0.5-0.8 s, once a process). The compiled loop saves about 16 us a step on
MuJoCo and 24 us on the linear model (``benchmarks/bench_closed_loop.py``), so
40,000 steps (40 s of simulated time at 1 kHz) cost about that load."""

_interpreted_steps = 0
"""Steps of such runs this process has run interpreted so far (:func:`_compiled_pays`)."""

_NO_COMPILED_LOOP: set[str] = set()
"""Engines whose compiled window this process found it cannot run (no BLAS ``dgemv``
that gives numpy's bits): their runs go straight to the interpreted loop instead of
building the batch's plant first (a linear one costs 0.15 s) every time."""


def _compiled_pays(steps: int, engine: str) -> bool:
    """Whether a run of ``steps`` steps that the compiled loop could run should take it.

    Yes where the engine's window is cached as machine code
    (:func:`sim.batch.loop.compiled_loop_cached`: where it is not, its first call
    compiles it, 2-7 s, once a machine) and either the kernels are imported
    already (a batch, or an earlier run, imported them) or the interpreted steps
    of this process, this run's included, would reach :data:`COMPILE_AFTER_STEPS`:
    the ski-rental rule, which never costs more than the load over the better
    choice made in hindsight. Otherwise the run is interpreted, and counted.
    """
    global _interpreted_steps
    if "sim.batch.kernels" in sys.modules or _interpreted_steps + steps >= COMPILE_AFTER_STEPS:
        from sim.batch.loop import compiled_loop_cached

        if compiled_loop_cached(engine):
            return True
    _interpreted_steps += steps
    return False


def _has_compiled_loop(scenario: Scenario, engine: str, controller: Any, damper: Any) -> bool:
    """Whether the batch's compiled window may run this (it checks the rest itself:
    :func:`sim.batch.loop.simulate_compiled`): the fuzzy controller through the MR
    damper parallel to the passive one (``replace`` wraps the mode in another
    type), on MuJoCo without tyre damping or on the linear model."""
    from controllers.fuzzy import FuzzyController  # made already: no import cost

    return (
        type(controller) is FuzzyController and type(damper) is MRDamperMode
        and (engine == "linear" or (engine == "mujoco" and scenario.vehicle.c_tyre == 0.0))
    )  # fmt: skip


def simulate(
    scenario: Scenario,
    engine: str | None = None,
    *,
    controller: Any = None,
    damper: Any = None,
    compiled: bool | None = None,
) -> Trajectory:
    """Run a scenario.

    The fuzzy controller through the MR damper (the paper's loop, as a scenario
    makes them) runs interpreted (:func:`sim.runner.run`) or in the batch's
    compiled window (:func:`sim.batch.loop.simulate_compiled`, 1.0-1.1 of a bare
    ``mj_step`` loop, where the interpreted loop is 1.7-1.8): the same trajectory
    bit for bit either way (tested). By default a process takes the compiled one
    once it pays for its load (:data:`COMPILE_AFTER_STEPS`); every other run is
    interpreted.

    Args:
        scenario: what to run.
        engine: ``"mujoco"``, ``"linear"`` or ``"lumped"``; default the scenario's.
        controller: a controller object to use instead of the scenario's
            (for studies of controller variants that have no name; interpreted).
        damper: a damper-mode object to use instead of the scenario's (for
            example an MR damper with other device parameters; interpreted).
        compiled: ``True``: the compiled loop, where the run has one (the kernels
            then loaded, the process's later such runs take it too); ``False``:
            the interpreted loop; ``None``: as above.

    Returns:
        A :class:`sim.runner.Trajectory`.

    Raises:
        UserError: a bad engine name.
        SimulationDiverged: the run blew up.
    """
    from sim.runner import progress_reporter, run, step_count

    engine = scenario.engine if engine is None else engine
    own = controller is None and damper is None
    given_controller, given_damper = controller, damper
    if controller is None:
        controller = scenario.make_controller()
    if damper is None:
        damper = scenario.make_damper(adds_to_passive=controller_adds(controller))
    if (
        own and compiled is not False and engine not in _NO_COMPILED_LOOP
        and _has_compiled_loop(scenario, engine, controller, damper)
        and (compiled or _compiled_pays(step_count(scenario.duration, scenario.timestep), engine))
    ):  # fmt: skip
        from sim.batch.loop import simulate_compiled

        traj = simulate_compiled(scenario, engine, report=progress_reporter())
        if traj is not None:
            return traj
        _NO_COMPILED_LOOP.add(engine)  # the plant found no native step: not again
    meta = scenario.describe() | {"engine": engine}
    if given_controller is not None:
        meta["controller"] = getattr(controller, "name", type(controller).__name__)
        meta["controller_options"] = {}
    if given_damper is not None:
        meta["damper"] = getattr(damper, "mode", type(damper).__name__)
    return run(
        make_plant(scenario, engine),
        controller,
        damper,
        scenario.make_road(),
        duration=scenario.duration,
        control_period=1.0 / scenario.control_rate,
        meta=meta,
    )
