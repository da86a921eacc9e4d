"""Controllers and damper modes over (N, 4) arrays, called once a step for a whole batch."""

from __future__ import annotations

import copy
import functools
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from controllers.add import ADDController, SHADDController
from controllers.base import (
    OBSERVATION_LAYOUT,
    OBSERVATION_PACKED_SIZE,
    Observation,
    observation_from_packed,
)
from controllers.fuzzy import FuzzyController
from controllers.passive import PassiveController
from controllers.skyhook import GroundhookController, HybridController, SkyhookController
from models.damper import (
    ClippedDamper,
    IdealDamper,
    MRDamperMode,
    ReplacingDamper,
    coil_decay,
)

CHUNK_STEPS = 250
"""Most steps a metrics-only batch holds at a time (about 64 kB per car on MuJoCo)."""

CHUNK_CAR_STEPS = 8192
"""Most car-steps a metrics-only batch holds at a time: many cars hold fewer steps
(1024 cars, 8), so the record window (21 to 32 floats a car-step) stays in cache."""

STACKED_OPTIONS: dict[type, tuple[str, ...]] = {
    PassiveController: (),
    SkyhookController: ("c_sky",),
    GroundhookController: ("c_ground",),
    HybridController: ("alpha", "c_sky", "c_ground"),
    ADDController: ("c_on",),
    SHADDController: ("c_on", "alpha"),
    FuzzyController: ("_gx", "_gy", "_ku"),
}
"""Controllers whose ``command`` broadcasts over (N, 4), and the attributes a batch stacks."""

FusedLaw = tuple[int, np.ndarray, np.ndarray, np.ndarray, float, int]
"""A stacked controller's ``law`` for a compiled window: its number in
``sim.batch.kernels.LAWS``, gains (G, 4, 3), fuzzy table, its flags, ``s``, ``n``."""
FusedDamper = tuple[str, bool, np.ndarray, np.ndarray, np.ndarray]
"""A stacked damper's ``damper`` for a compiled window: its name in
``sim.batch.kernels.DAMPERS``, ``adds``, ``c_passive`` (G, 4), MR parameters (G, 7),
and the coil currents (G, 4) the window carries on."""

_OBS = OBSERVATION_LAYOUT  # one packed observation row per car: (N, 34)
_EXT, _EXT_RATE = _OBS["ext"], _OBS["ext_rate"]
_N_OBS = OBSERVATION_PACKED_SIZE


def _observation(t: float, obs: np.ndarray, road: np.ndarray) -> Observation:
    """An :class:`Observation` of the packed rows ``obs``, (G, 34): the stacked form of
    :func:`controllers.base.observation_from_packed`, which slices one row (indexing
    ``[..., sl]`` there would cost every single-run step about 0.2 us)."""
    return Observation(t=t, road=road, **{name: obs[..., sl] for name, sl in _OBS.items()})


# --------------------------------------------------------------------------- controllers


def _controller_key(controller: Any) -> tuple:
    """Controllers with equal keys share one stacked call."""
    cls = type(controller)
    if cls not in STACKED_OPTIONS:
        return ("per car",)
    stacked = STACKED_OPTIONS[cls]
    fixed = tuple(
        (k, v)
        for k, v in sorted(vars(controller).items())
        if k not in stacked and isinstance(v, (str, bool, int, float))
    )
    if cls is FuzzyController:  # the same compiled table
        fixed += (id(controller.surface.table),)
    return (cls, fixed)


_NO_TABLE, _NO_FLAGS = np.zeros(1), np.zeros(1, dtype=np.uint8)
_NO_TABLE.flags.writeable = _NO_FLAGS.flags.writeable = False


def _law_number(name: str) -> int:
    from sim.batch.kernels import LAWS  # numba: imported only where a window runs

    return LAWS[name]


def _law(controller: Any) -> tuple[str, tuple[str, ...]] | None:
    """The compiled windows' name of ``controller``'s law (``sim.batch.kernels.LAWS``)
    and the attributes that are its gains, in the order the window reads them; None
    for a controller no window runs (LQR, one with state, any other class)."""
    kind = type(controller)
    on_off = " on_off" if getattr(controller, "variant", "continuous") == "on_off" else ""
    return {
        PassiveController: ("passive", ()),
        SkyhookController: ("skyhook" + on_off, ("c_sky",)),
        GroundhookController: ("groundhook" + on_off, ("c_ground",)),
        HybridController: ("hybrid", ("c_sky", "c_ground", "alpha")),
        ADDController: ("add", ("c_on",)),
        SHADDController: ("sh_add", ("c_on", "alpha")),
        FuzzyController: ("fuzzy", ("_gx", "_gy", "_ku")),  # fuzzy_force's gx, gy, ku
    }.get(kind)


class _StackedController:
    """One controller object standing for G cars: its numeric options stacked."""

    def __init__(self, controllers: Sequence[Any]) -> None:
        first = controllers[0]
        self.obj = copy.copy(first)
        for name in STACKED_OPTIONS[type(first)]:
            values = np.stack([np.asarray(getattr(c, name), dtype=float) for c in controllers])
            setattr(self.obj, name, values[:, None] if values.ndim == 1 else values)
        self.n = len(controllers)
        law = _law(first)
        self.law: str | None = law[0] if law else None
        """The compiled windows' name of the law (``sim.batch.kernels.LAWS``), or None."""
        self._gains = law[1] if law else ()

    def reset(self) -> None:
        self.obj.reset()

    @functools.cached_property
    def fused_law(self) -> FusedLaw:
        """A compiled window's ``law`` argument (made once: every call of the batch's
        window takes it): the law's number, its gains per car and corner (G, 4, 3),
        and a fuzzy surface (an empty one here: only the fuzzy law reads it;
        read-only, as the fuzzy table is, so that every law calls the one compiled
        signature)."""
        gains = np.zeros((self.n, 4, 3))
        for k, name in enumerate(self._gains):
            gains[:, :, k] = np.broadcast_to(getattr(self.obj, name), (self.n, 4))
        return _law_number(self.law), gains, *self._surface()

    def _surface(self) -> tuple[np.ndarray, np.ndarray, float, int]:
        return _NO_TABLE, _NO_FLAGS, 0.0, 2

    def command(self, t: float, obs: np.ndarray, road: np.ndarray) -> np.ndarray:
        u = self.obj.command(_observation(t, obs, road))
        return np.broadcast_to(u, (self.n, 4))


class _StackedFuzzy(_StackedController):
    """:class:`FuzzyController` for G cars: the scalar path compiled
    (:func:`sim.batch.kernels.fuzzy_force`), equal to each car's own bit for bit."""

    def __init__(self, controllers: Sequence[FuzzyController]) -> None:
        super().__init__(controllers)
        obj = self.obj
        shape = (self.n, 4)
        gains = [np.ascontiguousarray(np.broadcast_to(getattr(obj, k), shape))
                 for k in ("_gx", "_gy", "_ku")]  # fmt: skip
        surface = obj.surface
        # fuzzy_force's arguments after e, ec (the fused window's too)
        self._args = (*gains, np.ascontiguousarray(surface.table).ravel(),
                      np.ascontiguousarray(surface.anti).ravel().view(np.uint8),
                      float(surface.scale), int(surface.n))  # fmt: skip
        from sim.batch.kernels import fuzzy_force  # numba: only here, not on import

        self._kernel = fuzzy_force

    def _surface(self) -> tuple[np.ndarray, np.ndarray, float, int]:
        return self._args[3:]  # gx, gy, ku are the gains (_StackedController.fused_law)

    def command(self, t: float, obs: np.ndarray, road: np.ndarray) -> np.ndarray:
        e, ec = obs[:, _EXT], obs[:, _EXT_RATE]
        out = np.empty((self.n, 4))
        if not self._kernel(e, ec, *self._args, out):
            raise ValueError(f"fuzzy controller input is not a number: e = {e}, ec = {ec}")
        return out


def _stacked_controller(controllers: Sequence[Any]) -> Any:
    """The stacked form of G controllers with equal :func:`_controller_key`, or car by car."""
    kind = type(controllers[0])
    if kind is FuzzyController:
        return _StackedFuzzy(controllers)
    if kind in STACKED_OPTIONS:
        return _StackedController(controllers)
    return _PerCarController(controllers)


def _reads_body(controllers: Sequence[Any]) -> bool:
    """Whether a controller may read the body-corner velocities or accelerations: all
    but :class:`FuzzyController`, whose ``command`` reads ``ext`` and ``ext_rate`` only."""
    return any(type(c) is not FuzzyController for c in controllers)


class _PerCarController:
    """Any controller, called car by car on its own row (exact for every controller)."""

    def __init__(self, controllers: Sequence[Any]) -> None:
        self.controllers = list(controllers)

    def reset(self) -> None:
        for c in self.controllers:
            c.reset()

    def command(self, t: float, obs: np.ndarray, road: np.ndarray) -> np.ndarray:
        return np.array(
            [
                c.command(observation_from_packed(t, o, r))
                for c, o, r in zip(self.controllers, obs, road, strict=True)
            ]
        )


# --------------------------------------------------------------------------- dampers


class StackedMR:
    """:class:`models.damper.MRDamperMode` for G cars, one compiled call a step.

    :func:`sim.batch.kernels.mr_deliver` is the scalar path's arithmetic,
    corner by corner, with the C library's ``tanh`` (CPython's ``math.tanh``;
    ``numpy.tanh`` differs from it in the last bit), so every car equals its own
    :class:`MRDamperMode` bit for bit (tested). :meth:`deliver_reference` is
    the same on numpy arrays, ``numpy.tanh`` aside (the plain form, for tests).

    Args:
        dampers: one :class:`MRDamperMode` per car (their device parameters may differ).
    """

    mode = "mr"
    fused_mode = "mr"
    """The compiled windows' name of this mode (``sim.batch.kernels.DAMPERS``)."""

    def __init__(self, dampers: Sequence[MRDamperMode]) -> None:
        # Per car: the scalar path's corner_params, then coil_decay(dt, tau) (set by _decay).
        self.params = np.array([(*d.corner_params, 1.0) for d in dampers], dtype=float)
        self.tau = [d.device.params.tau for d in dampers]
        self._dt = -1.0
        from sim.batch.kernels import mr_deliver  # numba: only here, not on import

        self._kernel = mr_deliver
        self.reset()

    def reset(self) -> None:
        self.current = np.zeros((len(self.tau), 4))

    def _decay(self, dt: float) -> np.ndarray:
        """The coil's lag factor per car, ``exp(-dt / tau)`` as the scalar path's, (G,)."""
        if dt != self._dt:
            self._dt = dt
            self.params[:, 6] = [coil_decay(dt, tau) for tau in self.tau]
        return self.params[:, 6]

    def fused_damper(self, dt: float, n: int) -> FusedDamper:
        """A compiled window's ``damper`` argument, its number aside, and the coil
        currents it carries on: ``mode, adds, c_passive, params, current``."""
        self._decay(dt)
        return "mr", False, np.zeros((n, 4)), self.params, self.current

    def deliver(self, u: np.ndarray, v: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Forces and the new coil currents, each (G, 4), for demands ``u`` (N) at rates ``v``
        (m/s), (G, 4); ``current`` is a new array each call (it is logged)."""
        self._decay(dt)
        force = np.empty(u.shape)
        self.current = self.current.copy()
        self._kernel(u, v, self.current, self.params, force)
        return force, self.current

    def deliver_reference(
        self, u: np.ndarray, v: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`deliver` on numpy arrays (``numpy.tanh``: equal to rounding)."""
        decay = self._decay(dt)[:, None]
        c0_off, c0_amp, fy_off, fy_amp, inv_v0, i_max = (self.params[:, k, None] for k in range(6))
        w = np.abs(v)
        shape = np.tanh(w * inv_v0)
        a0 = c0_off * w + fy_off * shape
        a1 = c0_amp * w + fy_amp * shape
        positive = v > 0.0
        demand = np.where(positive, -u, u)
        ok = (demand > a0) & (a1 > 1e-9) & (v != 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            command = np.where(ok, (demand - a0) / a1, 0.0)
        command = np.where(command > i_max, i_max, command)
        self.current = command + (self.current - command) * decay
        force = a0 + self.current * a1
        return np.where(positive, -force, force), self.current


class _StackedElementwise:
    """``ideal`` or ``clipped`` for G cars: the single damper's ``deliver`` broadcasts."""

    def __init__(self, damper: Any) -> None:
        self.damper = damper
        self.mode = damper.mode
        self.fused_mode = damper.mode

    def reset(self) -> None:
        self.damper.reset()

    def fused_damper(self, dt: float, n: int) -> FusedDamper:
        """:meth:`StackedMR.fused_damper` of this mode (no coil: its current is NaN)."""
        return self.mode, False, np.zeros((n, 4)), np.zeros((n, 7)), np.full((n, 4), np.nan)

    def deliver(self, u: np.ndarray, v: np.ndarray, dt: float) -> tuple[np.ndarray, None]:
        return self.damper.deliver(u, v, dt)[0], None


class _PerCarDamper:
    """Any damper object, car by car."""

    def __init__(self, dampers: Sequence[Any]) -> None:
        self.dampers = list(dampers)

    def reset(self) -> None:
        for d in self.dampers:
            d.reset()

    def deliver(self, u: np.ndarray, v: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        out = [d.deliver(ui, vi, dt) for d, ui, vi in zip(self.dampers, u, v, strict=True)]
        force = np.array([f for f, _ in out])
        current = np.array([np.full(4, np.nan) if c is None else c for _, c in out])
        return force, current


class _StackedReplacing:
    """Topology ``replace`` for G cars: :class:`ReplacingDamper`'s demand on (G, 4), then
    the stacked inner mode (the same elementwise arithmetic as each car's own)."""

    def __init__(self, dampers: Sequence[ReplacingDamper], inner: Any) -> None:
        self.inner = inner
        self.c_passive = np.stack([d.c_passive for d in dampers])
        self.adds_to_passive = dampers[0].adds_to_passive
        self.fused_mode = getattr(inner, "fused_mode", None)

    def reset(self) -> None:
        self.inner.reset()

    def fused_damper(self, dt: float, n: int) -> FusedDamper:
        """The inner mode's :meth:`StackedMR.fused_damper`, on this topology's demand."""
        mode, _, _, params, current = self.inner.fused_damper(dt, n)
        # a writable copy: the windows are compiled for the parallel case's writable zeros
        c_passive = np.array(np.broadcast_to(self.c_passive, (n, 4)), dtype=float)
        return mode, self.adds_to_passive, c_passive, params, current

    def deliver(self, u: np.ndarray, v: np.ndarray, dt: float) -> tuple[np.ndarray, Any]:
        demand = u - self.c_passive * v if self.adds_to_passive else u
        return self.inner.deliver(demand, v, dt)


def _damper_key(damper: Any) -> tuple:
    if type(damper) is ReplacingDamper:
        return ("replace", damper.adds_to_passive, *_damper_key(damper.inner))
    if type(damper) in (IdealDamper, ClippedDamper):
        return (type(damper),)
    if type(damper) is MRDamperMode:
        return (MRDamperMode,)
    return ("per car",)


def _stacked_damper(dampers: Sequence[Any]) -> Any:
    kind = type(dampers[0])
    if len({type(d) for d in dampers}) > 1:
        return _PerCarDamper(dampers)
    if kind is ReplacingDamper:
        inner = _stacked_damper([d.inner for d in dampers])
        return _StackedReplacing(dampers, inner)
    if kind in (IdealDamper, ClippedDamper):
        return _StackedElementwise(dampers[0])
    if kind is MRDamperMode:
        return StackedMR(dampers)
    return _PerCarDamper(dampers)


def _groups(items: Sequence[Any], key: Callable[[Any], tuple]) -> list[np.ndarray]:
    """Indices of ``items`` with equal keys, in first-seen order."""
    out: dict[tuple, list[int]] = {}
    for i, item in enumerate(items):
        out.setdefault(key(item), []).append(i)
    return [np.array(v) for v in out.values()]


def _index(idx: np.ndarray, n: int) -> np.ndarray | slice:
    """A slice where the indices are all cars in order (a view, no copy)."""
    return slice(None) if len(idx) == n and np.array_equal(idx, np.arange(n)) else idx
