"""The tune file: what to tune, on which roads, checked before anything runs.

Example (``tunes/league.toml``)::

    [tune]
    controllers = ["fuzzy", "skyhook", "groundhook", "hybrid", "add", "sh_add", "lqr"]
    damper = "mr"               # ideal | clipped | mr (lqr is always an ideal actuator)
    engine = "linear"           # or mujoco
    trials = 60                 # per controller
    duration = 10.0             # s
    objectives = ["comfort", "road_holding"]
    max_travel = 0.08           # m, constraint on the peak suspension travel

    [train]                     # the roads the optimiser sees (a sweep-style grid)
    road_class = ["B", "C"]
    speed = [20.0]
    seed = [0, 1]

    [holdout]                   # roads it never sees
    road_class = ["B", "C", "D"]
    speed = [15.0, 25.0]
    seed = [100, 101]

    [space.skyhook]             # optional: a controller's ranges (sim.tune.spaces)
    c_sky = { low = 500.0, high = 8000.0 }

Every key goes through :class:`TuneFile` (:mod:`models.schema`): an unknown
key, a wrong type, an empty list, an unknown controller, damper, engine or
road class, an unknown space parameter or a bad range is one
:class:`~models.errors.UserError` line naming the key.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, Literal

import pydantic

from models.damper import DAMPER_MODES, TOPOLOGIES
from models.errors import UserError
from models.schema import StrictSchema, read_toml, validate
from sim.road import ISO8608_CLASSES, MAX_SPEED
from sim.tune.spaces import TUNABLE, Space, space_for

OBJECTIVES: tuple[str, ...] = ("comfort", "road_holding")
"""The two objectives, in the order the study minimises them (see :mod:`sim.tune.objective`)."""

MAX_TRIALS = 100_000
"""The most trials per controller a tune file or ``--trials`` asks for."""

Positive = Annotated[float, pydantic.Field(gt=0)]
Speed = Annotated[float, pydantic.Field(gt=0, le=MAX_SPEED)]
NonEmpty = pydantic.Field(min_length=1)


def _unique(values: list[Any]) -> list[Any]:
    if len(set(values)) != len(values):
        raise ValueError("lists a value twice")  # the message appends the list
    return values


class TuneSettings(StrictSchema):
    """``[tune]``: the settings of the study.

    Attributes:
        controllers: controllers to tune, one study each (any but ``passive``).
        damper: damper mode every tuned controller drives (``lqr``: always ideal).
        topology: ``parallel`` (the paper's: the passive damper stays) or
            ``replace`` (the controlled damper is the only one); ``lqr`` and
            the passive baseline always run ``parallel``.
        device: an MR device file for mode ``mr`` (relative to the tune file;
            default: the built-in device of the topology).
        engine: ``linear``, ``lumped`` or ``mujoco``.
        trials: trials per controller (``--trials`` overrides).
        duration: each road's run, s.
        settle: metrics ignore ``t < settle``, s.
        timestep: physics step, s.
        control_rate: controller calls per second, Hz.
        objectives: both of :data:`OBJECTIVES` (their order is fixed).
        max_travel: constraint: the peak suspension travel over every corner
            and training road must not exceed it, m (at most 1 m, the longest
            free travel a stop allows: 80 meant as mm is refused).
        seed: the samplers' seed.
        batch: trials asked of each controller's sampler at a time; the study
            is reproducible for any worker count because every trial of a
            batch is told before the next batch is asked.
    """

    controllers: Annotated[list[Literal[TUNABLE]], NonEmpty]  # type: ignore[valid-type]
    damper: Literal[DAMPER_MODES] = "mr"  # type: ignore[valid-type]
    topology: Literal[TOPOLOGIES] = "parallel"  # type: ignore[valid-type]
    device: str | None = None
    engine: Literal["linear", "lumped", "mujoco"] = "linear"
    trials: Annotated[int, pydantic.Field(ge=1, le=MAX_TRIALS)] = 60
    duration: Positive = 10.0
    settle: Annotated[float, pydantic.Field(ge=0)] = 2.0
    timestep: Positive = 0.001
    control_rate: Positive = 1000.0
    objectives: list[Literal[OBJECTIVES]] = pydantic.Field(  # type: ignore[valid-type]
        default_factory=lambda: list(OBJECTIVES)
    )
    max_travel: Annotated[float, pydantic.Field(gt=0, le=1.0)] = 0.08
    seed: Annotated[int, pydantic.Field(ge=0)] = 0
    batch: Annotated[int, pydantic.Field(ge=1, le=1000)] = 8

    @pydantic.field_validator("controllers")
    @classmethod
    def _controllers_unique(cls, v: list[str]) -> list[str]:
        return _unique(v)

    @pydantic.field_validator("objectives")
    @classmethod
    def _both_objectives(cls, v: list[str]) -> list[str]:
        if sorted(v) != sorted(OBJECTIVES):
            raise ValueError(
                f"must be both of {list(OBJECTIVES)} (a one-objective study is not supported)"
            )
        return list(OBJECTIVES)


class RoadGrid(StrictSchema):
    """``[train]`` or ``[holdout]``: ISO 8608 roads, the cartesian product of the lists.

    Attributes:
        road_class: ISO 8608 classes.
        speed: m/s.
        seed: road seeds.
        correlation: left/right track coherence, 0..1.
    """

    road_class: Annotated[list[Literal[tuple(ISO8608_CLASSES)]], NonEmpty]  # type: ignore[valid-type]
    speed: Annotated[list[Speed], NonEmpty] = pydantic.Field(default_factory=lambda: [20.0])
    seed: Annotated[list[Annotated[int, pydantic.Field(ge=0)]], NonEmpty] = pydantic.Field(
        default_factory=lambda: [0]
    )
    correlation: Annotated[float, pydantic.Field(ge=0, le=1)] = 0.0

    @pydantic.field_validator("road_class", "speed", "seed")
    @classmethod
    def _no_repeats(cls, v: list[Any]) -> list[Any]:
        return _unique(v)

    def roads(self) -> tuple[Road, ...]:
        """Every road of the grid, class-major (class, speed, seed)."""
        return tuple(
            Road(c, float(v), int(s), float(self.correlation))
            for c, v, s in itertools.product(self.road_class, self.speed, self.seed)
        )


class Range(StrictSchema):
    """One parameter's range under ``[space.<controller>]`` (a key left out keeps the default)."""

    low: float | None = None
    high: float | None = None
    log: bool | None = None


class TuneFile(StrictSchema):
    """The whole file: ``[tune]``, ``[train]``, ``[holdout]`` and optional ``[space.*]``."""

    tune: TuneSettings
    train: RoadGrid
    holdout: RoadGrid
    space: dict[Literal[TUNABLE], dict[str, Range]] = pydantic.Field(  # type: ignore[valid-type]
        default_factory=dict
    )


@dataclasses.dataclass(frozen=True)
class Road:
    """One ISO 8608 road of a grid.

    Attributes:
        road_class: ISO 8608 class.
        speed: m/s.
        seed: the profile's seed.
        correlation: left/right coherence, 0..1.
    """

    road_class: str
    speed: float
    seed: int
    correlation: float = 0.0

    @property
    def label(self) -> str:
        """e.g. ``C 20m/s s0``."""
        return f"{self.road_class} {self.speed:g}m/s s{self.seed}"


@dataclasses.dataclass(frozen=True)
class Tune:
    """A validated tune file.

    Attributes:
        source: the file (or ``"<mapping>"``), for titles.
        settings: ``[tune]``.
        train: the training roads.
        holdout: the holdout roads.
        spaces: each tuned controller's search space, in ``settings.controllers`` order.
    """

    source: str
    settings: TuneSettings
    train: tuple[Road, ...]
    holdout: tuple[Road, ...]
    spaces: Mapping[str, Space]

    def fingerprint(self) -> str:
        """16 hex digits naming everything a trial's result depends on (not ``trials``).

        A study folder records it; resuming with a file that differs refuses.
        """
        s = self.settings.model_dump()
        s.pop("trials")
        s.pop("controllers")
        data = {
            "settings": s,
            "train": [dataclasses.asdict(r) for r in self.train],
            "spaces": {
                c: [dataclasses.asdict(p) for p in sp.params] for c, sp in self.spaces.items()
            },
        }
        text = json.dumps(data, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def tune_from_mapping(
    data: Mapping[str, Any], *, source: str = "tune", title: str | None = None
) -> Tune:
    """Validate a parsed tune file and build its roads and spaces.

    Every road scenario is built once here (with the passive controller), so
    a value a scenario would refuse (``settle >= duration``, a timestep too
    coarse) is refused before anything runs.

    Args:
        data: the parsed TOML.
        source: what it is, for messages (``"tune file 'x.toml'"``).
        title: its name in titles (default ``source``).

    Raises:
        UserError: one line naming the key.
    """
    from sim.tune.objective import road_scenario

    model = validate(TuneFile, data, source=source)
    controllers = model.tune.controllers
    spaces: dict[str, Space] = {}
    for name in model.space:
        if name not in controllers:
            raise UserError(f"{source}: [space.{name}]: {name} is not in [tune] controllers")
    for name in controllers:
        ranges = {k: r.model_dump() for k, r in model.space.get(name, {}).items()}
        try:
            spaces[name] = space_for(name, ranges)
        except ValueError as exc:
            raise UserError(f"{source}: [space.{name}]: {exc}") from None
    tune = Tune(
        source if title is None else title,
        model.tune,
        model.train.roads(),
        model.holdout.roads(),
        spaces,
    )
    try:  # the settings every run shares, and each controller's damper, as a scenario checks them
        for name in ("passive", *controllers):
            road_scenario(tune.settings, {"name": name}, tune.train[0])
    except ValueError as exc:
        text = " ".join(str(exc).split()).removeprefix("scenario: ")
        # The scenario's [damper] device is this file's [tune] device.
        text = text.removeprefix("[damper] ")
        raise UserError(f"{source}: [tune] {text}") from None
    return tune


def load_tune(path: str | Path) -> Tune:
    """Read and validate a tune file.

    Raises:
        UserError: missing file, bad TOML or a bad key (the file is named).
    """
    data = read_toml(path, kind="tune")
    settings = data.get("tune")
    if isinstance(settings, dict) and isinstance(settings.get("device"), str):
        device = Path(settings["device"]).expanduser()  # relative to the tune file
        if not device.is_absolute():
            data["tune"] = settings | {"device": str(Path(path).parent / device)}
    return tune_from_mapping(data, source=f"tune file {str(path)!r}", title=str(path))


__all__ = [
    "OBJECTIVES",
    "Road",
    "RoadGrid",
    "Tune",
    "TuneFile",
    "TuneSettings",
    "load_tune",
    "tune_from_mapping",
]
