"""The one interface every controller implements.

Controllers are pure objects: an :class:`Observation` in, desired corner
forces out. They never touch ``MjData``, so the same object drives the MuJoCo
engine and the linear model. Corner order and signs: :mod:`models.conventions`.
"""

from __future__ import annotations

from typing import Annotated, Any, ClassVar, NamedTuple, Protocol, runtime_checkable

import numpy as np
import pydantic

from models.conventions import N_COORDS, N_CORNERS
from models.schema import Schema


def _corner_values(value: Any) -> tuple[float, ...] | None:
    """A scalar or (4,) option as a 4-tuple of finite non-negative floats (None stays None)."""
    if value is None:
        return None
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (bool, str)):
        raise ValueError("must be a number or a list of 4 numbers")
    items = list(value) if isinstance(value, (list, tuple)) else [value] * N_CORNERS
    if len(items) != N_CORNERS or not all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in items
    ):
        raise ValueError("must be a number or a list of 4 numbers (FL, RL, FR, RR)")
    if not all(np.isfinite(v) and v >= 0.0 for v in items):
        raise ValueError("must be finite and non-negative")
    return tuple(float(v) for v in items)


CornerOption = Annotated[Any, pydantic.PlainValidator(_corner_values)]
"""A per-corner controller option in a schema: a number, 4 numbers (corner order) or None."""


class NoOptions(Schema):
    """A controller that takes no options."""

    schema_name: ClassVar[str] = "controller options"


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


OBSERVATION_SIZES: dict[str, int] = {
    "ext": N_CORNERS,
    "ext_rate": N_CORNERS,
    "body_vel": N_CORNERS,
    "wheel_vel": N_CORNERS,
    "body_acc": N_CORNERS,
    "x": N_COORDS,
    "xdot": N_COORDS,
}
"""Length of each array field of :class:`Observation`, in packing order."""


def _layout(sizes: dict[str, int]) -> dict[str, slice]:
    out, start = {}, 0
    for name, size in sizes.items():
        out[name] = slice(start, start + size)
        start += size
    return out


OBSERVATION_LAYOUT: dict[str, slice] = _layout(OBSERVATION_SIZES)
"""Where each array field of :class:`Observation` lies in a packed vector (34 values):
a plant that computes all of them in one product slices them out by name."""
OBSERVATION_PACKED_SIZE = sum(OBSERVATION_SIZES.values())

FLOAT_FIELDS = ("ext", "ext_rate", "x")
"""The fields a plant's ``observe_floats`` gives, in this order, as one list of 15
floats: what a :class:`CornerLaw` reads, and the coordinates the runaway check reads."""
FLOAT_LAYOUT: dict[str, slice] = _layout({name: OBSERVATION_SIZES[name] for name in FLOAT_FIELDS})
"""Where each of :data:`FLOAT_FIELDS` lies in that list."""


_PACKED_SLICES = tuple(OBSERVATION_LAYOUT.values())  # in Observation's field order
_new_tuple = tuple.__new__


def observation_from_packed(t: float, packed: np.ndarray, road: np.ndarray) -> Observation:
    """An :class:`Observation` from a packed vector laid out as :data:`OBSERVATION_LAYOUT`.

    The tuple built directly in field order (the layout's order is the named
    tuple's, tested): this runs every control step, and the named tuple's own
    ``__new__`` is one more Python call, keywords half as much again.

    Args:
        t: time, s.
        packed: shape (34,), the fields in :data:`OBSERVATION_SIZES` order.
        road: road heights under the wheels, shape (4,), m.
    """
    ext, ext_rate, body_vel, wheel_vel, body_acc, x, xdot = _PACKED_SLICES
    return _new_tuple(Observation, (
        t, packed[ext], packed[ext_rate], packed[body_vel], packed[wheel_vel], packed[body_acc],
        packed[x], packed[xdot], road,
    ))  # fmt: skip


@runtime_checkable
class Controller(Protocol):
    """A corner-force controller, called once per control step by the runners."""

    name: str
    ignores_damper: ClassVar[bool]
    """True for a controller that is an ideal actuator by design (passive,
    LQR): studies and sweeps run it once, in ``ideal`` mode, not per damper mode."""
    Options: ClassVar[type[Schema]]
    """The schema of its keyword options (what a scenario's ``[controller]`` table may set)."""
    # Optional ``adds_to_passive: ClassVar[bool]`` (default False, read through
    # adds_to_passive()): its output is a force added to the passive damper (the
    # paper's fuzzy law, passive itself, LQR), so topology ``replace`` adds the
    # passive force it removes (models.damper).

    def reset(self) -> None:
        """Forget any internal state (filters, last commands)."""

    def command(self, obs: Observation) -> np.ndarray:
        """Desired damper forces, shape (4,), N; positive pushes body up, wheel down."""


def adds_to_passive(controller: Any) -> bool:
    """Whether a controller (an instance or its class) asks for a force on top of the
    passive damper (its ``adds_to_passive``), not a whole damper force (the default)."""
    return bool(getattr(controller, "adds_to_passive", False))


@runtime_checkable
class CornerLaw(Protocol):
    """A controller whose command reads nothing but the extensions and their rates
    (the fuzzy law, passive), offered on plain floats as well.

    ``command_corners(obs.ext.tolist(), obs.ext_rate.tolist())`` equals
    ``command(obs).tolist()`` bit for bit (tested). The runner then skips the
    :class:`Observation` and numpy's per-call cost on arrays of four
    (``sim.runner._corner_loop``; the figure: ``docs/controllers.md``).
    """

    def command_corners(self, ext: list[float], ext_rate: list[float]) -> list[float]:
        """Desired damper forces, 4 floats, N, from the extensions (m) and rates (m/s)."""
