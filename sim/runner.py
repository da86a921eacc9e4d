"""The closed loop: one runner for both plants, a frozen trajectory out.

The loop holds the controller's command for a control period (zero-order
hold at the control rate), passes it through the damper model every physics
step, and advances the plant. It records; it does not print, plot or render.
The road is sampled once (:class:`sim.road.RoadSamples`: the step ends and
midpoints) and handed to the plant before the loop: the MuJoCo plant holds
the road over a step, so it reads the midpoint (second order); the linear
plant integrates a road linear over the step exactly from the ends. Each step
the plant gets only the step index and the force.

Two loops move time, with the same steps and the same arithmetic: the
reference on arrays and an :class:`Observation` (:func:`_step_loop`), and its
float path (:func:`_corner_loop`) for a controller that reads only the
extensions and their rates through a damper mode that offers floats
(``docs/controllers.md``); a test holds them equal bit for bit.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import functools
import gc
import itertools
import json
import math
import zipfile
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from controllers.base import FLOAT_LAYOUT, Controller, CornerLaw, Observation
from models.conventions import N_COORDS, N_CORNERS, WHEEL_COORDS, Coord
from models.damper import CornerDamper, Damper
from models.elements import STOP_STAGES
from models.errors import UserError
from models.linear import FullCarLinear
from models.params import VehicleParams
from sim.outputs import write_atomic
from sim.resources import one_blas_thread
from sim.road import RoadSamples

MAX_STEPS = 10_000_000
"""Most steps one run may take (the record holds ~600 bytes a step: 6 GB)."""

STEPS_PER_PERIOD = 20
"""Fewest timesteps per period of the fastest (wheel-hop) mode a run accepts."""

RUNAWAY_EXTENSION = 0.5
"""Suspension extension or tyre deflection beyond which a run is diverging, m."""
RUNAWAY_ANGLE = 0.5
"""Roll or pitch beyond which a run is diverging, rad (also heave or a wheel, m, from
its static height over the road: :func:`road_relative`)."""
ANGLES = slice(Coord.ROLL, Coord.PITCH + 1)
FOLLOWS_ROAD = (Coord.HEAVE, *range(WHEEL_COORDS.start, WHEEL_COORDS.stop))
"""The coordinates the runaway check measures from the road, not from the static
position: the heave and the four wheels (a car on a hill is where the hill puts it)."""
CHECK_EVERY = 10  # steps between divergence checks: cheap, and within 10 ms of onset


class SimulationDiverged(RuntimeError):
    """A run blew up; the message names the time and a likely cause."""


class Plant(Protocol):
    """What the runner needs of a plant (:class:`MujocoCar` or :class:`LinearCar`)."""

    params: VehicleParams

    @property
    def timestep(self) -> float: ...

    def reset(self) -> None: ...

    def advance(self, k: int, force: np.ndarray) -> None:
        """Step ``k``: ``force`` (4,), N held over the step; the road from ``begin_record``."""

    def observe(self, t: float, road: np.ndarray) -> Observation: ...

    def begin_record(self, n: int, road: RoadSamples) -> None:
        """Allocate a record of ``n`` steps over the sampled road (each plant reads its part)."""

    def recorded(self) -> dict[str, np.ndarray]: ...

    def diverged(self) -> str: ...

    def element_forces(
        self, x: np.ndarray, xdot: np.ndarray, ext: np.ndarray, road: np.ndarray,
        road_rate: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]: ...  # fmt: skip


_COLUMNS = dict.fromkeys(("x", "xdot", "xddot"), N_COORDS) | dict.fromkeys(
    ("ext", "ext_rate", "road", "force_cmd", "force", "current", "tyre_force", "stop_force"),
    N_CORNERS,
)
"""Columns of each recorded array of a :class:`Trajectory` but ``t`` (1-D)."""
_ARRAYS = ("t", *_COLUMNS)


@dataclasses.dataclass(frozen=True, eq=False)
class Trajectory:
    """One run, sampled at every physics step (N samples, corner order FL RL FR RR).

    Attributes:
        t: times, shape (N,), s.
        x: coordinates (heave, roll, pitch, wheels), shape (N, 7).
        xdot: their rates, shape (N, 7).
        xddot: their accelerations averaged over each step (centred at
            ``t + dt / 2``; both plants), shape (N, 7); ``xddot[:, 0]`` is the
            body (CG) vertical acceleration, m/s^2.
        ext: suspension extensions, shape (N, 4), m.
        ext_rate: their rates, shape (N, 4), m/s.
        road: road heights under the wheels, shape (N, 4), m.
        force_cmd: controller's desired damper forces, shape (N, 4), N.
        force: forces the damper delivered, shape (N, 4), N.
        current: MR coil currents, shape (N, 4), A (NaN outside ``mr`` mode).
        params: the vehicle.
        meta: engine, controller, damper mode, timestep, control period, road.
        road_speed: the forward speed over the road, m/s (None for a road
            that has none); the renderer reads it, never ``meta``.
        tyre_force: total vertical tyre force, static load included, shape
            (N, 4), N: never negative on the ``mujoco`` and ``lumped`` engines
            (lift-off); on ``linear`` it is ``F0 + k_t delta`` and may be
            negative (a tyre pulling: outside the model's validity). NaN when
            loaded from a file written before it was recorded.
        stop_force: force of the bump and rebound stops, shape (N, 4), N
            (positive pushes the body up; zero on ``linear``).
    """

    t: np.ndarray
    x: np.ndarray
    xdot: np.ndarray
    xddot: np.ndarray
    ext: np.ndarray
    ext_rate: np.ndarray
    road: np.ndarray
    force_cmd: np.ndarray
    force: np.ndarray
    current: np.ndarray
    params: VehicleParams
    meta: dict[str, Any]
    road_speed: float | None = None
    tyre_force: np.ndarray | None = None
    stop_force: np.ndarray | None = None

    def __post_init__(self) -> None:
        for name in ("tyre_force", "stop_force"):
            if getattr(self, name) is None:  # an older file, or a hand-made trajectory
                object.__setattr__(self, name, np.full(self.ext.shape, np.nan))
        for name in _ARRAYS:
            getattr(self, name).setflags(write=False)  # frozen all the way down

    @property
    def tyre_defl(self) -> np.ndarray:
        """Tyre deflections ``q - x_wheel`` (compression +), shape (N, 4), m."""
        return self.road - self.x[:, WHEEL_COORDS]

    @property
    def body_acc(self) -> np.ndarray:
        """Body vertical acceleration at the CG, shape (N,), m/s^2."""
        return self.xddot[:, Coord.HEAVE]

    @property
    def sample_rate(self) -> float:
        """Samples per second, Hz."""
        return 1.0 / float(self.t[1] - self.t[0])

    def save(self, path: str | Path) -> Path:
        """Write to ``path`` (``.npz``) atomically: a temporary file, then a rename."""
        arrays = {name: getattr(self, name) for name in _ARRAYS}
        arrays["params_json"] = np.array(json.dumps(self.params.model_dump()))
        arrays["meta_json"] = np.array(json.dumps(self.meta))
        arrays["road_speed"] = np.array(np.nan if self.road_speed is None else self.road_speed)
        return write_atomic(path, lambda f: np.savez_compressed(f, **arrays), binary=True)

    @classmethod
    def load(cls, path: str | Path) -> Trajectory:
        """Read a trajectory written by :meth:`save`.

        Raises:
            UserError: the file is missing or is not a saved trajectory.
        """
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {name: data[name] for name in _ARRAYS if name in data}
                params = VehicleParams(**json.loads(str(data["params_json"])))
                meta = json.loads(str(data["meta_json"]))
                speed = float(data["road_speed"]) if "road_speed" in data else _meta_speed(meta)
        except FileNotFoundError:
            raise UserError(f"trajectory file {str(path)!r} not found") from None
        except (KeyError, OSError, EOFError, ValueError, TypeError, zipfile.BadZipFile) as exc:
            raise UserError(f"{str(path)!r} is not a saved trajectory ({exc})") from None
        missing = [name for name in _REQUIRED_ARRAYS if name not in arrays]
        if missing:
            raise UserError(
                f"{str(path)!r} is not a saved trajectory (no array {', '.join(missing)})"
            )
        _check_arrays(repr(str(path)), arrays)
        if not isinstance(meta, dict):
            raise UserError(
                f"{str(path)!r}: meta_json must be a JSON object, got a {type(meta).__name__}"
            )
        return cls(
            **arrays, params=params, meta=meta, road_speed=None if math.isnan(speed) else speed
        )


def _check_arrays(name: str, arrays: Mapping[str, np.ndarray]) -> None:
    """Refuse recorded arrays no run writes: not real numbers, ``t`` not a strictly
    increasing series of two times or more, another array not (len(t), its columns).

    Raises:
        UserError: naming the file (``name``) and the array.
    """
    for field, array in arrays.items():
        if array.dtype.kind not in "iuf":  # bool, complex, text, bytes: no coordinates
            raise UserError(
                f"{name}: array {field!r} must hold real numbers, got dtype {array.dtype}"
            )
    t = arrays["t"]
    if t.ndim != 1 or len(t) < 2:
        got = f"shape {t.shape}" if t.ndim != 1 else f"{len(t)} sample(s)"
        raise UserError(f"{name}: array 't' must be a 1-D series of at least 2 times, got {got}")
    n = len(t)
    for field, array in arrays.items():
        if field == "t":
            continue
        if array.ndim == 0 or array.shape[0] != n:
            got = "a scalar" if array.ndim == 0 else f"{array.shape[0]} samples"
            raise UserError(f"{name}: array {field!r} has {got}, but t has {n}")
        if array.shape != (n, _COLUMNS[field]):
            raise UserError(
                f"{name}: array {field!r} must have shape ({n}, {_COLUMNS[field]}), "
                f"got {array.shape}"
            )
    steps = np.diff(t)
    if not (steps > 0).all():  # NaN fails it too
        k = int(np.argmax(~(steps > 0)))
        raise UserError(
            f"{name}: array 't' must increase strictly, but t[{k + 1}] = {t[k + 1]:g} s "
            f"follows t[{k}] = {t[k]:g} s"
        )


_REQUIRED_ARRAYS = tuple(
    f.name
    for f in dataclasses.fields(Trajectory)
    if f.name in _ARRAYS and f.default is dataclasses.MISSING
)
"""The arrays every saved trajectory holds (files written before ``tyre_force`` and
``stop_force`` were recorded lack those two)."""


def _meta_speed(meta: Any) -> float:
    """The road speed of a file written before ``road_speed`` was stored (NaN if none)."""
    road = meta.get("road") if isinstance(meta, dict) else None
    speed = road.get("speed") if isinstance(road, dict) else None
    ok = isinstance(speed, (int, float)) and not isinstance(speed, bool) and speed > 0
    return float(speed) if ok else math.nan


MAX_DECAY_STEP = 2.0
"""The largest ``|lambda| dt`` a run accepts for a real (overdamped) root. RK4 is
stable to 2.8 on the negative real axis, and at 2 such a root still decays by a third
each step; a bump ride at ``|lambda| dt`` = 1.7 (the paper's car with c_s = 1e5 N s/m
at 1 ms) matched one at a tenth of the step to 3.5e-5 m of 0.05 m, and c_s = 1e6
(``|lambda| dt`` = 17) diverges."""


MAX_STOP_STEP = 1.0
"""The largest ``omega dt`` a run accepts for a wheel on a travel stop at its stiffest
(all :data:`models.elements.STOP_STAGES` stages engaged, with the suspension spring and
the tyre, on the wheel's mass). At ``omega dt`` = 1 RK4 keeps 99.4 % of an
oscillation's amplitude a step and its phase to 0.6 %; it is stable to 2.83. Measured
on a 12 cm bump at 10 m/s, 1 ms against 0.25 ms: stops of 1e7 N/m a stage
(``omega dt`` = 0.69) gave the peak stop force to 0.3 %, 3e7 (1.19) to 0.5 %, 1e8
(2.17) 13 % low. The paper's car (1e5 N/m) has 0.09 at 1 ms: the wheel-hop mode's
bound is always the tighter one with stops of its order."""


@functools.lru_cache(maxsize=64)
def _on_stop(params: VehicleParams) -> tuple[float, float]:
    """The angular frequency of the stiffest corner's wheel on a travel stop at its
    stiffest, rad/s (0: no stop has a rate): ``sqrt((k_t + k_s + STOP_STAGES rate) /
    m_wheel)``, with the stiffer of the bump and rebound stops (a wheel on its
    rebound stop may have left the road: the tyre counted all the same, the safe
    side); and that rate, N/m a stage."""
    rate = max(params.bump_stop_rate, params.rebound_stop_rate)
    if rate == 0.0:
        return 0.0, rate
    stiffness = params.k_tyres + params.k_susp + STOP_STAGES * rate
    return float(np.sqrt(stiffness / params.wheel_mass).max()), rate


_EXACT_DIVISORS = sorted(2**a * 5**b for a in range(20) for b in range(9))
"""``n`` for which 1 ms / n is a short decimal (2, 4, 5, 8, 10, ...)."""


def _down(value: float) -> str:
    """An advised upper limit of a timestep: ``value`` to 4 significant digits, rounded
    down so that it holds, in s; below 1 ms also the largest 1 ms / n under it that a
    1 kHz control rate divides and a file can write exactly (n = 2, 4, 5, 8, 10, ...)."""
    digits = 3 - math.floor(math.log10(value))
    text = f"{math.floor(value * 10**digits) / 10**digits:.4g} s"
    if value < 1e-3:
        n = next(n for n in _EXACT_DIVISORS if 1e-3 / n <= value)
        text += f" (e.g. {1e-3 / n:g} s: 1 ms / {n}, which a 1 kHz control rate divides)"
    return text


@functools.lru_cache(maxsize=64)
def _fastest(params: VehicleParams) -> tuple[Any, float, str]:
    """What sets the coarsest timestep a vehicle takes (once per vehicle): the linear
    model's fastest mode; the fastest real decay rate, 1/s, and what damping sets it.

    The decay rate is the largest real eigenvalue magnitude of the linear model's
    state matrix (the suspension dampers: modes() keeps only an overdamped pair's
    slow root), or ``(c_s + c_tyre) / m_wheel`` of a corner where the tyre is
    damped (which the linear model leaves out), whichever is faster.
    """
    linear = FullCarLinear(params)
    mode = max(linear.modes(), key=lambda m: m.freq_hz)
    eig = np.linalg.eigvals(linear.state_space[0])
    real = eig[np.abs(eig.imag) <= 1e-9 * np.abs(eig)]
    rate, source = float(np.abs(real).max(initial=0.0)), "the suspension (c_front, c_rear)"
    wheel = float(((params.c_susp + params.c_tyre) / params.wheel_mass).max())
    if params.c_tyre > 0 and wheel > rate:
        rate, source = wheel, "the wheels (c_tyre with c_front, c_rear, on m_wheel)"
    return mode, rate, source


def check_timestep(params: VehicleParams, timestep: float) -> None:
    """Refuse a timestep too coarse for the fastest mode (the wheel hop), for the
    fast root of an overdamped pair (heavy damping on a light wheel), or for a wheel
    on a stiff travel stop.

    Raises:
        UserError: fewer than :data:`STEPS_PER_PERIOD` steps per period of
            the fastest mode, ``|lambda| dt`` above :data:`MAX_DECAY_STEP` for the
            fastest real root, ``omega dt`` above :data:`MAX_STOP_STEP` for a wheel
            on a stop (:func:`_on_stop`), or a non-positive timestep.
    """
    if not (math.isfinite(timestep) and timestep > 0.0):
        raise UserError(f"timestep must be a positive number of seconds, got {timestep}")
    fastest, rate, source = _fastest(params)
    limit = 1.0 / (STEPS_PER_PERIOD * fastest.freq_hz)
    if timestep > limit * (1 + 1e-9):
        raise UserError(
            f"timestep {timestep:g} s is too coarse for the {fastest.label} mode at "
            f"{fastest.freq_hz:.2f} Hz: use at most {_down(limit)} "
            f"({STEPS_PER_PERIOD} steps per period)"
        )
    # A heavily damped wheel decays with a fast real root that no mode shows
    # (modes() keeps an overdamped pair's slow root), and the tyre's damping is
    # not in the linear model at all: an explicit RK4 step diverges past
    # |lambda| dt = 2.8, and the bound is MAX_DECAY_STEP = 2.
    if rate * timestep > MAX_DECAY_STEP * (1 + 1e-9):  # rate 0: no real root
        limit = MAX_DECAY_STEP / rate
        raise UserError(
            f"timestep {timestep:g} s is too coarse for the damping of {source} "
            f"(a decay rate of {rate:.4g} 1/s, time constant {1 / rate:.3g} s): use at most "
            f"{_down(limit)}, or less damping"
        )
    # A stiff travel stop makes a wheel on it ring faster than any mode of the
    # linear model (which has no stops): RK4's error grows past omega dt = 1.
    # The check is of the vehicle, so a linear-engine run (no stops) is held to it too.
    omega, rate = _on_stop(params)
    if omega * timestep > MAX_STOP_STEP * (1 + 1e-9):
        raise UserError(
            f"timestep {timestep:g} s is too coarse for a wheel on its travel stop "
            f"({STOP_STAGES} stages of {rate:g} N/m with the spring and the tyre: "
            f"{omega:.4g} rad/s): use at most "
            f"{_down(MAX_STOP_STEP / omega)}, or softer stops (bump_stop_rate, rebound_stop_rate)"
        )


def step_count(duration: float, timestep: float) -> int:
    """Physics steps in ``duration``.

    Raises:
        UserError: fewer than two steps, or more than :data:`MAX_STEPS`.
    """
    steps = duration / timestep  # a float first: 1e308 s, or a 5e-324 s step, is inf steps
    if steps > MAX_STEPS:
        raise UserError(
            f"duration {duration:g} s would take {steps:,.0f} steps of {timestep:g} s; the limit "
            f"is {MAX_STEPS:,} (split the run, or use a coarser timestep)"
        )
    n = round(steps)
    if n < 2:
        raise UserError(f"duration {duration:g} s is shorter than two timesteps of {timestep:g} s")
    return n


def control_steps(timestep: float, control_period: float) -> int:
    """Physics steps per control period.

    Raises:
        UserError: the period is not a whole multiple of the timestep (to 1e-9).
    """
    every = round(control_period / timestep)
    if every < 1 or abs(every * timestep - control_period) > 1e-9 * control_period:
        raise UserError(
            f"control period {control_period:g} s must be a multiple of the timestep {timestep:g} s"
        )
    return every


def road_level(road: Any) -> Any:
    """The road's mean height under the four wheels, m: ``road`` (..., 4) to (...).

    Summed in corner order, one term after the other, as every loop's runaway
    test sums it (the kernels' and :func:`within_limits`'), so that all of them
    draw the line at the same state.
    """
    return (road[..., 0] + road[..., 1] + road[..., 2] + road[..., 3]) * 0.25


def road_relative(x: np.ndarray, road: np.ndarray) -> np.ndarray:
    """The coordinates ``x`` (..., 7) with the heave and the wheels
    (:data:`FOLLOWS_ROAD`) measured from :func:`road_level` of ``road`` (..., 4), m;
    roll and pitch as they are. A new array: what the runaway limits bound."""
    rel = np.array(x, dtype=float)
    rel[..., FOLLOWS_ROAD] -= road_level(np.asarray(road, dtype=float))[..., None]
    return rel


def _divergence(
    t: float, x: np.ndarray, ext: np.ndarray, road: np.ndarray, force: Any, damper: str
) -> str:
    """Why a state is a runaway, or ``""``, with a likely cause that fits the run.

    ``x`` (7,), ``ext`` (4,), m, the road under the wheels (4,), m, and the
    damper forces (4 values), N, at time ``t``. ``damper`` is the damper mode,
    or ``"passive"`` for a passive run (no controller: nothing can feed energy
    in, so neither a force source nor gains can be to blame).
    """
    tyre = road - x[WHEEL_COORDS]
    force = np.asarray(force)
    rel = road_relative(x, road)
    if not (np.isfinite(x).all() and np.isfinite(ext).all()):
        what = "the state became NaN or infinite"
    elif not np.isfinite(force).all():
        what = "the damper force became NaN or infinite"
    elif np.abs(ext).max() >= RUNAWAY_EXTENSION:  # as within_limits: the limit is out
        what = f"a suspension extension reached {np.abs(ext).max():.3g} m"
    elif np.abs(tyre).max() >= RUNAWAY_EXTENSION:
        what = f"a tyre deflection reached {np.abs(tyre).max():.3g} m"
    elif np.abs(x[ANGLES]).max() >= RUNAWAY_ANGLE:
        what = f"roll or pitch reached {np.abs(x[ANGLES]).max():.3g} rad"
    elif np.abs(rel).max() >= RUNAWAY_ANGLE:
        what = (
            f"the body or a wheel moved {np.abs(rel).max():.3g} m from its static height "
            "over the road"
        )
    else:
        return ""
    if damper == "passive":  # nothing feeds energy in: the input or the integration
        cause = (
            "the road input is too large for the model (bump height, road class or speed: "
            "wheels and body move more than it can represent)"
            if np.isfinite(x).all() and np.isfinite(ext).all()
            else "the road input is too large for the model, or the timestep too coarse"
        )
    elif damper == "ideal":
        cause = (
            "an ideal force source can feed energy in and self-excite (try damper 'clipped' "
            "or 'mr'), the controller gains are too high for the control rate, or the road "
            "input is too large for the model"
        )
    else:
        cause = (
            "the controller gains are too high for the control rate, or the road is far "
            "outside what the car can take"
        )
    return f"simulation diverged at t = {t:.3f} s: {what}; likely cause: {cause}"


RECORD_BYTES_PER_STEP = 8 * (1 + 3 * 7 + 8 * 4 + 2 * 4) + 3 * 120
"""Memory a run holds per physics step while it runs, bytes: the trajectory's
float64 arrays (t; x, xdot, xddot of 7 coordinates; eight corner arrays), the
two road tables, and the three per-step logs (an ndarray object each, ~120 B)."""

_PROGRESS: contextvars.ContextVar[Callable[[int, int], None] | None] = contextvars.ContextVar(
    "run_progress", default=None
)


@contextlib.contextmanager
def reporting_progress(callback: Callable[[int, int], None]) -> Iterator[None]:
    """Within the block, a run calls ``callback(step, steps)`` ~200 times (:func:`run`,
    and the compiled loop of :func:`sim.scenario.simulate`).

    The callback (a terminal progress bar) is the caller's; the loop only counts.
    """
    token = _PROGRESS.set(callback)
    try:
        yield
    finally:
        _PROGRESS.reset(token)


def progress_reporter() -> Callable[[int, int], None] | None:
    """The callback :func:`reporting_progress` set around this call, or ``None``."""
    return _PROGRESS.get()


def check_record_memory(n: int, *, available: int | None = None) -> None:
    """Refuse a run whose record would not fit in the memory available now.

    Args:
        n: physics steps.
        available: bytes (default :func:`sim.resources.available_memory`).

    Raises:
        UserError: naming the steps, the memory needed and the memory available.
    """
    from sim.resources import available_memory, gib

    available = available_memory() if available is None else available
    need = n * RECORD_BYTES_PER_STEP
    if available is not None and need > available:
        raise UserError(
            f"the run's record of {n:,} steps needs ~{gib(need)} but {gib(available)} of "
            "memory is available: shorten the duration or use a coarser timestep"
        )


def within_limits(ext: list[float], x: list[float], force: list[float], road: list[float]) -> bool:
    """Whether extensions, coordinates and forces are all inside the runaway limits
    (:data:`RUNAWAY_EXTENSION`, :data:`RUNAWAY_ANGLE`, finite); NaN is not. The
    heave and the wheels are measured from the road under the wheels (``road``, 4
    floats, m: :func:`road_relative`), roll and pitch as they are.

    Chained comparisons on plain floats: a third of the cost of numpy's abs-max
    on arrays this small, and NaN fails them just as it fails those.
    """
    e, a, inf = RUNAWAY_EXTENSION, RUNAWAY_ANGLE, math.inf
    level = (road[0] + road[1] + road[2] + road[3]) * 0.25  # road_level's sum, on floats
    heave, roll, pitch, *wheels = x  # Coord's order
    return (
        all(-e < v < e for v in ext)
        and -a < heave - level < a
        and -a < roll < a
        and -a < pitch < a
        and all(-a < v - level < a for v in wheels)
        and all(-inf < v < inf for v in force)
    )


def runaway(
    plant: Plant, obs: Observation, force: np.ndarray, road: np.ndarray, t: float, damper_mode: str
) -> str:
    """Whether the state before a step is a runaway, and why (``""`` when it is not).

    The cheap test first (:func:`within_limits`); the full diagnosis
    (:func:`runaway_problem`) only when it trips. The runner calls it every
    :data:`CHECK_EVERY` steps; the environments at the same cadence.
    """
    ext, x = obs.ext.tolist(), obs.x.tolist()
    return runaway_floats(plant, ext, x, np.asarray(force).tolist(), road, t, damper_mode)


def runaway_floats(
    plant: Plant, ext: list[float], x: list[float], force: list[float], road: np.ndarray,
    t: float, damper_mode: str,
) -> str:  # fmt: skip
    """:func:`runaway` on the float path's lists: the one test and message of both loops.

    Args:
        plant: the running plant (its own check, ``diverged``).
        ext: the suspension extensions, 4 floats, m.
        x: the coordinates, 7 floats (m, rad).
        force: the damper forces, 4 floats, N.
        road: the road under the wheels, (4,), m.
        t: s.
        damper_mode: for the message (:func:`_divergence`).

    Returns:
        The message, or ``""`` inside every limit.
    """
    warned = plant.diverged()
    if not warned and within_limits(ext, x, force, road.tolist()):
        return ""
    return runaway_problem(t, np.array(x), np.array(ext), road, force, damper_mode, warned)


def runaway_problem(
    t: float, x: np.ndarray, ext: np.ndarray, road: np.ndarray, force: Any, damper_mode: str,
    warned: str,
) -> str:  # fmt: skip
    """The message :class:`SimulationDiverged` carries for a state that failed
    :func:`within_limits` or the plant's own check: :func:`_divergence`'s, or the
    plant's where the state is inside every limit.

    Args:
        t: s.
        x: the coordinates, (7,) (m, rad).
        ext: the suspension extensions, (4,), m.
        road: the road under the wheels, (4,), m.
        force: the damper forces, 4 values, N.
        damper_mode: the damper mode, or ``"passive"`` (:func:`_divergence`).
        warned: the plant's own words (a MuJoCo warning), or ``""``.
    """
    return _divergence(t, x, ext, road, force, damper_mode) or (
        f"simulation diverged at t = {t:.3f} s: {warned}; "
        "likely cause: timestep too coarse or forces too large"
    )


@contextlib.contextmanager
def gc_paused() -> Iterator[None]:
    """The cyclic garbage collector off for the block (and back on after, if it was on).

    A step allocates a few small containers (the observation, the commands)
    that never form cycles; the collector's passes over them cost about 1 us
    a step, 3 % of the closed loop. Reference counting still frees them.
    """
    was_on = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_on:
            gc.enable()


def _step_loop(
    plant: Plant,
    controller: Controller,
    damper: Damper,
    q: np.ndarray,
    times: np.ndarray,
    *,
    every: int,
    damper_mode: str,
    report: Callable[[int, int], None] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The closed loop over ``n = len(times) - 1`` steps: the reference loop (the
    float path, :func:`_corner_loop`, is the other loop that moves time).

    Args:
        plant: reset, with its record begun.
        controller: reset.
        damper: reset.
        q: road heights at the step boundaries, shape (n + 1, 4), m.
        times: step boundaries, shape (n + 1,), s.
        every: physics steps per control period.
        damper_mode: for the divergence message.
        report: called as ``report(step, steps)`` about 200 times (progress).

    Returns:
        The logs: commanded force, delivered force (N) and coil current (A; NaN
        for a damper without a coil), each (n, 4).

    Raises:
        SimulationDiverged: NaN, a MuJoCo warning or a runaway state.
    """
    n = len(times) - 1
    dt = plant.timestep
    report_every = max(n // 200, 1)
    # Python lists of per-step arrays: appending is cheaper than a row copy.
    cmd_log: list[np.ndarray] = []
    force_log: list[np.ndarray] = []
    current_log: list[np.ndarray | None] = []

    # Bound methods: this loop runs a thousand times a simulated second.
    observe, command, deliver, advance = (
        plant.observe, controller.command, damper.deliver, plant.advance,
    )  # fmt: skip
    log_cmd, log_force, log_current = cmd_log.append, force_log.append, current_log.append
    with one_blas_thread(), gc_paused():
        u_cmd = np.zeros(4)
        t_list = times.tolist()
        for k in range(n):
            obs = observe(t_list[k], q[k])
            if k % every == 0:
                try:
                    u_cmd = command(obs)
                except ValueError:  # a controller refusing NaN input: the run diverged
                    _refused(obs, q[k], u_cmd, damper_mode)
                    raise
            force, current = deliver(u_cmd, obs.ext_rate, dt)
            advance(k, force)
            if report is not None and k % report_every == 0:
                report(k, n)
            log_cmd(u_cmd)
            log_force(force)
            log_current(current)
            if k % CHECK_EVERY == 0:
                problem = runaway(plant, obs, force, q[k], t_list[k], damper_mode)
                if problem:
                    raise SimulationDiverged(problem)

    return log_arrays(cmd_log, force_log, current_log)


def log_arrays(
    cmd: list[Any], force: list[Any], current: list[Any], *, stack: Callable = np.array
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A run's logs (a row of 4 values a step) as (n, 4) arrays, ``stack``-ed: the
    commanded and delivered forces, N, and the coil current, A, NaN throughout for
    a damper without a coil (its log holds ``None``)."""
    no_coil = not current or current[0] is None
    currents = np.full((len(cmd), 4), np.nan) if no_coil else stack(current)
    return stack(cmd), stack(force), currents


def _corner_loop(
    plant: Plant,
    controller: CornerLaw,
    damper: CornerDamper,
    q: np.ndarray,
    times: np.ndarray,
    *,
    every: int,
    damper_mode: str,
    report: Callable[[int, int], None] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_step_loop` on plain floats, for a :class:`controllers.base.CornerLaw`
    through a :class:`models.damper.CornerDamper` on a plant with ``observe_floats``.

    The same steps in the same order with the same arithmetic, so the same
    trajectory bit for bit, divergences and their messages included (tested
    against :func:`_step_loop`, the reference). What it leaves out is the
    :class:`Observation` and numpy's per-call cost on arrays of four (what that
    saves: ``docs/controllers.md``, ``benchmarks/bench_closed_loop.py``).
    Arguments and returns as :func:`_step_loop`'s.
    """
    n = len(times) - 1
    dt = plant.timestep
    report_every = max(n // 200, 1)
    cmd_log: list[list[float]] = []
    force_log: list[list[float]] = []
    current_log: list[list[float] | None] = []
    observe, advance = plant.observe_floats, plant.advance
    command, deliver = controller.command_corners, damper.deliver_corners
    log_cmd, log_force, log_current = cmd_log.append, force_log.append, current_log.append
    ext_at, rate_at, x_at = FLOAT_LAYOUT["ext"], FLOAT_LAYOUT["ext_rate"], FLOAT_LAYOUT["x"]
    with one_blas_thread(), gc_paused():
        u_cmd = [0.0] * 4
        t_list = times.tolist()
        for k in range(n):
            now = observe()
            ext_rate = now[rate_at]
            if k % every == 0:
                try:
                    u_cmd = command(now[ext_at], ext_rate)
                except ValueError:  # as in _step_loop
                    _refused(plant.observe(t_list[k], q[k]), q[k], u_cmd, damper_mode)
                    raise
            force, current = deliver(u_cmd, ext_rate, dt)
            advance(k, force)
            if report is not None and k % report_every == 0:
                report(k, n)
            log_cmd(u_cmd)
            log_force(force)
            log_current(current)
            if k % CHECK_EVERY == 0:
                problem = runaway_floats(plant, now[ext_at], now[x_at], force, q[k], t_list[k],
                                         damper_mode)  # fmt: skip
                if problem:
                    raise SimulationDiverged(problem)

    return log_arrays(cmd_log, force_log, current_log, stack=_stacked)


def _stacked(log: list[list[float]]) -> np.ndarray:
    """A log of 4-lists of floats as an (n, 4) array: ``np.array(log)``, in half the time
    (one pass over the floats, no shape discovery: 0.3 us a step of a 2 s run)."""
    return np.fromiter(itertools.chain.from_iterable(log), float, 4 * len(log)).reshape(-1, 4)


def _refused(obs: Observation, road: np.ndarray, u_cmd: Any, damper_mode: str) -> None:
    """A controller refused its input (``ValueError``, NaN): raise the divergence it
    means, if the state is a runaway; return (the caller re-raises) if it is not.

    Raises:
        SimulationDiverged: the state is a runaway.
    """
    problem = _divergence(obs.t, obs.x, obs.ext, road, u_cmd, damper_mode)
    if problem:
        raise SimulationDiverged(problem) from None


def _has_corner_path(plant: Plant, controller: Controller, damper: Damper) -> bool:
    """Whether the run can take :func:`_corner_loop`: all three offer floats
    (:class:`controllers.base.CornerLaw`, :class:`models.damper.CornerDamper`).

    ``hasattr``, not ``isinstance`` of the protocols: a ``replace`` damper offers
    floats only where its inner mode does, through a property that raises
    ``AttributeError``, and from Python 3.12 a protocol check no longer calls it.
    """
    return (
        hasattr(controller, "command_corners")
        and hasattr(damper, "deliver_corners")
        and hasattr(plant, "observe_floats")
    )


def run(
    plant: Plant,
    controller: Controller,
    damper: Damper,
    road: Any,
    *,
    duration: float,
    control_period: float | None = None,
    meta: dict[str, Any] | None = None,
) -> Trajectory:
    """Drive ``plant`` over ``road`` under ``controller`` for ``duration`` seconds.

    Args:
        plant: a :class:`sim.mujoco_engine.MujocoCar` or :class:`sim.linear_engine.LinearCar`.
        controller: any :class:`controllers.base.Controller`.
        damper: a damper mode from :mod:`models.damper` (realises the command).
        road: anything with ``heights(t) -> (N, 4)``.
        duration: s.
        control_period: seconds between controller calls (a multiple of the
            timestep); default every step.
        meta: recorded in the trajectory.

    Returns:
        The :class:`Trajectory`, ``round(duration / timestep)`` samples.

    Raises:
        UserError: a bad duration, timestep or control period.
        SimulationDiverged: NaN, a MuJoCo warning or a runaway state.
    """
    params = plant.params
    dt = plant.timestep
    check_timestep(params, dt)
    if not (math.isfinite(duration) and duration > 0):
        raise UserError(f"duration must be a positive number of seconds, got {duration}")
    n = step_count(duration, dt)
    every = control_steps(dt, dt if control_period is None else control_period)
    meta = dict(meta or {})
    damper_mode = (
        "passive" if meta.get("controller") == "passive" else str(getattr(damper, "mode", ""))
    )
    check_record_memory(n)

    times = np.arange(n + 1) * dt
    samples = RoadSamples.of(road, times)
    q = samples.ends

    plant.reset()
    controller.reset()
    damper.reset()
    plant.begin_record(n, samples)
    loop = _corner_loop if _has_corner_path(plant, controller, damper) else _step_loop
    # A state that overflows is what the runaway checks catch and name; numpy's own
    # overflow and invalid-value warnings would print before that one line (as the
    # batch loop, sim.batch.loop, has them off too).
    with np.errstate(over="ignore", invalid="ignore"):
        force_cmd, force, currents = loop(
            plant, controller, damper, q, times, every=every, damper_mode=damper_mode,
            report=progress_reporter(),
        )  # fmt: skip
    meta.update(timestep=dt, control_period=every * dt, duration=n * dt)
    return finished_trajectory(
        plant, plant.recorded(), q, force_cmd, force, currents,
        times=times, params=params, meta=meta, road_speed=getattr(road, "speed", None),
        damper_mode=damper_mode,
    )  # fmt: skip


def finished_trajectory(
    plant: Any,
    rec: dict[str, np.ndarray],
    q: np.ndarray,
    force_cmd: np.ndarray,
    force: np.ndarray,
    current: np.ndarray,
    *,
    times: np.ndarray,
    params: VehicleParams,
    meta: dict[str, Any],
    road_speed: float | None,
    damper_mode: str,
) -> Trajectory:
    """The :class:`Trajectory` of a finished record (a single run's, or one car's of a batch).

    Args:
        plant: what computes the record's tyre and stop forces (``element_forces``).
        rec: the plant's record (``x``, ``xdot``, ``xddot``, ``ext``, ``ext_rate``), n rows.
        q: road heights at the step boundaries, (n + 1, 4), m.
        force_cmd, force, current: the per-step logs, (n, 4).
        times: step boundaries, (n + 1,), s.
        params, meta, road_speed: recorded as they are.
        damper_mode: for the divergence message.

    Raises:
        SimulationDiverged: the last recorded state is a runaway.
    """
    n = len(times) - 1
    final = _divergence(times[n - 1], rec["x"][-1], rec["ext"][-1], q[n - 1], force[-1],
                        damper_mode)  # fmt: skip
    if final:
        raise SimulationDiverged(final)
    dt = times[1] - times[0]
    tyre_forces, stop_forces = plant.element_forces(
        rec["x"], rec["xdot"], rec["ext"], q[:-1], np.diff(q, axis=0) / dt
    )
    return Trajectory(
        t=times[:-1],
        x=rec["x"],
        xdot=rec["xdot"],
        xddot=rec["xddot"],
        ext=rec["ext"],
        ext_rate=rec["ext_rate"],
        road=q[:-1],
        force_cmd=force_cmd,
        force=force,
        current=current,
        params=params,
        meta=meta,
        road_speed=road_speed,
        tyre_force=tyre_forces,
        stop_force=stop_forces,
    )
