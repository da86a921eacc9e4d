"""Many cars at once: N scenarios advanced in lockstep, on the MuJoCo or the linear plant.

:func:`simulate_batch` returns one :class:`sim.runner.Trajectory` per scenario,
equal to :func:`sim.scenario.simulate` of that scenario alone: bit for bit on
MuJoCo, to rounding (<= 1e-12 relative) on the linear plant (tested), the
tyre and stop forces included (each plant's ``element_forces``, as the runner
records them). The ``lumped`` engine runs car by car inside the batch, through
its own single plant: equal by construction, not faster.
:func:`batch_metrics` runs the same loop but keeps only a short window of
steps at a time and reduces it into running sums: about 0.2 MB a car whatever
the duration (plus about 0.5 MB for each MuJoCo ``MjData``), against 5 MB a car
for 10 s of full trajectories (``benchmarks/bench_batch.py``); it returns what
:func:`sim.metrics.trajectory_metrics` would, the same typed
:class:`sim.metrics.TrajectoryMetrics` (to 1e-12, tested; the validity shares
``tyre_off_road`` and ``stop_contact`` are counts of the same samples: equal).

How a batch is grouped:

* **Lockstep**: cars advance together when they share the timestep, the
  step count and the control period; a call with several of these runs
  one lockstep loop per group (:func:`lockstep_groups`).
* **Plant**: per car on MuJoCo (one ``MjModel`` per distinct vehicle and
  topology, one ``MjData`` per car); stacked on the linear plant (one (21, 26)
  step matrix per distinct vehicle and topology, all its cars in one product).
* **Controller**: by class and the options that select code (e.g. the
  skyhook ``variant``); the numeric options (gains, scale factors) are
  stacked to (G, 4) or (G, 1) and the controller's own ``command`` runs on
  the stacked observation (numpy broadcasting: :data:`STACKED_OPTIONS`). A
  controller without a stacked form (``lqr``, or any other object) runs car
  by car, which is exact for every controller.
* **Damper**: by mode and topology; ``ideal`` and ``clipped`` are
  elementwise, ``mr`` has a stacked form here (:class:`StackedMR`) with the
  scalar path's arithmetic; topology ``replace``
  (:class:`models.damper.ReplacingDamper`) stacks its demand ``u - c_s d'``
  in front of the stacked inner mode, grouped also by ``adds_to_passive``;
  any other damper object (a Bouc-Wen device file) runs car by car.

Why MuJoCo steps in a Python loop over ``MjData`` rather than through
``mujoco.rollout``: rollout's state is ``mjSTATE_FULLPHYSICS``, which leaves
out ``qacc``; the trajectory's accelerations (and the ADD controllers'
input) are MuJoCo's RK4 step-average ``qacc``, which ``(v1 - v0) / dt`` equals
only to rounding, so a rollout batch cannot equal the single run bit for bit.
The loop costs ``benchmarks/bench_batch.py``'s ``mujoco_batch_ratio`` over a
bare ``mj_step`` loop; rollout's figures are in that benchmark too.

The lumped engine (``sim/lumped_engine.py``) could join stacked by a plant
class with the methods of :class:`_LinearBatch` (``reset``, ``advance``,
``warnings``, ``signals``, ``recorded``, ``cars``) and a line in
:func:`_make_plant`: its nonlinear elements are elementwise on (N, 4) arrays;
its RK4 stages would then be (N, 14) products, equal to the single run's only
to rounding. Until then it runs car by car (:data:`BATCH_ENGINES`).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Sequence
from typing import Any

import mujoco
import numpy as np
import scipy.signal
from threadpoolctl import threadpool_limits

from controllers.add import ADDController, SHADDController
from controllers.base import Observation
from controllers.fuzzy import FuzzyController
from controllers.passive import PassiveController
from controllers.skyhook import GroundhookController, HybridController, SkyhookController
from models.conventions import WHEEL_COORDS, Coord
from models.damper import ClippedDamper, IdealDamper, MRDamperMode, ReplacingDamper
from models.errors import UserError
from models.linear import FullCarLinear, body_corner_matrix
from models.params import VehicleParams
from sim.metrics import TrajectoryMetrics, comfort_band, wk_sos
from sim.runner import (
    CHECK_EVERY,
    RUNAWAY_ANGLE,
    RUNAWAY_EXTENSION,
    SimulationDiverged,
    Trajectory,
    _divergence,
    check_timestep,
    control_steps,
    step_count,
)
from sim.scenario import ENGINES, Scenario

CHUNK_STEPS = 250
"""Steps a metrics-only batch holds at a time (about 64 kB per car on MuJoCo)."""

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

# Observation layout of one row (N, 34): the order of MujocoCar's observe map.
_OBS = {
    "ext": slice(0, 4),
    "ext_rate": slice(4, 8),
    "body_vel": slice(8, 12),
    "wheel_vel": slice(12, 16),
    "body_acc": slice(16, 20),
    "x": slice(20, 27),
    "xdot": slice(27, 34),
}
_N_OBS = 34


def _observation(t: float, obs: np.ndarray, road: np.ndarray) -> Observation:
    """An :class:`Observation` of the rows of ``obs`` ((G, 34) or (34,))."""
    return Observation(t, *(obs[..., sl] for sl in _OBS.values()), road)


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


class _StackedController:
    """One controller object standing for G cars: its numeric options stacked."""

    def __init__(self, controllers: Sequence[Any]) -> None:
        first = controllers[0]
        self.obj = copy.copy(first)
        for name in STACKED_OPTIONS[type(first)]:
            values = np.stack([np.asarray(getattr(c, name), dtype=float) for c in controllers])
            setattr(self.obj, name, values[:, None] if values.ndim == 1 else values)
        self.n = len(controllers)

    def reset(self) -> None:
        self.obj.reset()

    def command(self, t: float, obs: np.ndarray, road: np.ndarray) -> np.ndarray:
        u = self.obj.command(_observation(t, obs, road))
        return np.broadcast_to(u, (self.n, 4))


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
                c.command(_observation(t, o, r))
                for c, o, r in zip(self.controllers, obs, road, strict=True)
            ]
        )


# --------------------------------------------------------------------------- dampers


class StackedMR:
    """:class:`models.damper.MRDamperMode` for G cars, its arithmetic on (G, 4) arrays.

    Each operation is the scalar path's with ``|v|`` for the branch sign (the
    negation is exact) and ``math.tanh`` (``numpy.tanh`` differs from it in the
    last bit), so every car equals its own :class:`MRDamperMode` bit for bit.

    Args:
        dampers: one :class:`MRDamperMode` per car (their device parameters may differ).
        exact: ``math.tanh`` element by element (bit for bit, about 0.7 us per
            corner); otherwise ``numpy.tanh`` (last-bit differences; for the
            linear plant, which is compared to 1e-12 anyway).
    """

    mode = "mr"

    def __init__(self, dampers: Sequence[MRDamperMode], *, exact: bool = True) -> None:
        params = [d.device.params for d in dampers]
        self.exact = exact

        def col(name: str) -> np.ndarray:
            return np.array([getattr(p, name) for p in params], dtype=float)[:, None]

        self.c0_off, self.c0_amp = col("c0_off"), col("c0_per_amp")
        self.fy_off, self.fy_amp = col("fy_off"), col("fy_per_amp")
        self.inv_v0 = 1.0 / col("v0")
        self.i_max = col("i_max")
        self.tau = [p.tau for p in params]
        self._dt = -1.0
        self.reset()

    def reset(self) -> None:
        self.current = np.zeros((len(self.tau), 4))

    def deliver(self, u: np.ndarray, v: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        if dt != self._dt:
            self._dt = dt
            self.decay = np.array([0.0 if t == 0.0 else math.exp(-dt / t) for t in self.tau])[
                :, None
            ]
        w = np.abs(v)
        arg = w * self.inv_v0
        if self.exact:
            shape = np.array([math.tanh(a) for a in arg.ravel().tolist()]).reshape(arg.shape)
        else:
            shape = np.tanh(arg)
        a0 = self.c0_off * w + self.fy_off * shape
        a1 = self.c0_amp * w + self.fy_amp * shape
        positive = v > 0.0
        demand = np.where(positive, -u, u)
        ok = (demand > a0) & (a1 > 1e-9) & (v != 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            command = np.where(ok, (demand - a0) / a1, 0.0)
        command = np.where(command > self.i_max, self.i_max, command)
        self.current = command + (self.current - command) * self.decay
        force = a0 + self.current * a1
        return np.where(positive, -force, force), self.current


class _StackedElementwise:
    """``ideal`` or ``clipped`` for G cars: the single damper's ``deliver`` broadcasts."""

    def __init__(self, damper: Any) -> None:
        self.damper = damper
        self.mode = damper.mode

    def reset(self) -> None:
        self.damper.reset()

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

    def reset(self) -> None:
        self.inner.reset()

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


def _stacked_damper(dampers: Sequence[Any], *, exact: bool) -> Any:
    kind = type(dampers[0])
    if len({type(d) for d in dampers}) > 1:
        return _PerCarDamper(dampers)
    if kind is ReplacingDamper:
        inner = _stacked_damper([d.inner for d in dampers], exact=exact)
        return _StackedReplacing(dampers, inner)
    if kind in (IdealDamper, ClippedDamper):
        return _StackedElementwise(dampers[0])
    if kind is MRDamperMode:
        return StackedMR(dampers, exact=exact)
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


# --------------------------------------------------------------------------- plants


class _MujocoBatch:
    """N MuJoCo cars: one ``MjModel`` per distinct vehicle, one ``MjData`` per car.

    Each car steps exactly as :class:`sim.mujoco_engine.MujocoCar` does (the
    same control and mocap writes, ``mj_step``, the same observation product),
    so its record is the single run's.
    """

    def __init__(self, plants: Sequence[tuple[VehicleParams, bool]], timestep: float) -> None:
        from sim.mujoco_engine import MujocoCar

        templates: dict[tuple[VehicleParams, bool], MujocoCar] = {}
        for v, passive in plants:
            if (v, passive) not in templates:
                templates[v, passive] = MujocoCar(v, timestep=timestep, passive_damping=passive)
        self.cars = [templates[key] for key in plants]
        self.n = len(plants)
        self.datas = [mujoco.MjData(car.model) for car in self.cars]
        car = self.cars[0]
        self.nq, self.nv = car.model.nq, car.model.nv
        self.width = self.nq + 2 * self.nv + 1  # a record row: [qpos, qvel, qacc, 1]
        self.obs = np.zeros((self.n, _N_OBS))
        self._kinds = [
            int(k)
            for k in (
                mujoco.mjtWarning.mjWARN_BADQACC,
                mujoco.mjtWarning.mjWARN_BADQVEL,
                mujoco.mjtWarning.mjWARN_BADQPOS,
                mujoco.mjtWarning.mjWARN_BADCTRL,
            )
        ]
        self._pos_vel = int(mujoco.mjtState.mjSTATE_QPOS | mujoco.mjtState.mjSTATE_QVEL)
        # Live views of each car's counters of the warnings that mean "unstable".
        self._stats = [[d.warning[k] for k in self._kinds] for d in self.datas]
        self.alive = np.ones(self.n, dtype=bool)
        self.quiet = False  # MuJoCo may warn: every car's counters are checked
        self.exact = True  # bit for bit with the single run

    def reset(self, steps: int) -> None:
        """The design pose at rest (as :meth:`MujocoCar.reset`) and a record of ``steps``."""
        nq, nv = self.nq, self.nv
        self.rows = []
        self._hot = []
        for i, (car, d) in enumerate(zip(self.cars, self.datas, strict=True)):
            mujoco.mj_resetData(car.model, d)
            d.qpos[:] = car._design_qpos
            d.mocap_pos[car.road_mocap, 2] = car._road_base
            mujoco.mj_forward(car.model, d)
            rows = np.empty((steps + 1, self.width))
            rows[:, -1] = 1.0
            rows[0, :nq], rows[0, nq : nq + nv], rows[0, nq + nv : -1] = d.qpos, d.qvel, d.qacc
            self.rows.append(rows)
            car._obs_map.dot(rows[0], out=self.obs[i])
            base = None if car._flat_base else car._road_base
            # The tyre damping (c_tyre > 0 only): MujocoCar.advance's control, per car.
            tyre = None
            if car._c_tyre:
                tyre = (car, d.ctrl[car._tyre_damper_slice], d.qpos[car._wheel_slice],
                        d.qvel[car._wheel_dof_slice])  # fmt: skip
            self._hot.append(
                (car.model, d, d.ctrl[car._actuator_slice], d.mocap_pos[:, 2], car._road_slice,
                 base, d.qacc, car._obs_map, rows, self.obs[i], tyre)
            )  # fmt: skip

    def restart(self) -> None:
        """Start a new record window at the last row (metrics-only batches)."""
        for rows in self.rows:
            rows[0] = rows[-1]

    def advance(self, j: int, force: np.ndarray, start: Any, mid: np.ndarray, end: Any) -> None:
        """Row ``j`` of the window: force and midpoint road held, one ``mj_step`` per car."""
        nqv = self.nq + self.nv
        alive = self.alive
        step, get_state, spec = mujoco.mj_step, mujoco.mj_getState, self._pos_vel
        for i, (m, d, ctrl, mz, road, base, qacc, omap, rows, obs, tyre) in enumerate(self._hot):
            if not alive[i]:
                continue
            ctrl[:] = force[i]
            mz[road] = mid[i] if base is None else mid[i] + base
            if tyre is not None:
                car, tyre_ctrl, wheel, wheel_vel = tyre
                tyre_ctrl[:] = car.tyre_damping(wheel, wheel_vel, start[i], mid[i], end[i])
            step(m, d)
            row = rows[j + 1]
            get_state(m, d, row[:nqv], spec)  # qpos, qvel: one call instead of two copies
            row[nqv:-1] = qacc
            omap.dot(row, out=obs)

    def warnings(self, i: int) -> str:
        if any(stat.number for stat in self._stats[i]):
            return "MuJoCo reported unstable accelerations"
        return ""

    def signals(self, rows: int) -> dict[str, np.ndarray]:
        """Every car's first ``rows`` steps of :meth:`recorded`, stacked: (N, rows, ...)."""
        recs = [self.recorded(i, rows) for i in range(self.n)]
        return {k: np.stack([r[k] for r in recs]) for k in recs[0]}

    def recorded(self, i: int, rows: int) -> dict[str, np.ndarray]:
        """Car ``i``'s first ``rows`` steps, as :meth:`MujocoCar.recorded`."""
        car, r = self.cars[i], self.rows[i][: rows + 1]
        nq, nv = self.nq, self.nv
        qpos = r[:-1, :nq]
        xdot = r[:-1, nq : nq + nv][:, car.coord_dofs]
        return {
            "x": car.coords_from_qpos(qpos),
            "xdot": xdot,
            "xddot": r[1:, nq + nv : nq + 2 * nv][:, car.coord_dofs],
            "ext": car.extension_from_qpos(qpos),
            "ext_rate": xdot @ car._ext.T,
        }


class _LinearBatch:
    """N linear cars in one state array (N, 14): one matrix product per distinct vehicle."""

    def __init__(self, plants: Sequence[tuple[VehicleParams, bool]], timestep: float) -> None:
        from sim.linear_engine import LinearCar

        self.n = len(plants)
        self.groups = []
        self.cars: list[Any] = [None] * self.n
        for idx in _groups(plants, lambda key: key):
            vehicle, passive = plants[idx[0]]
            car = LinearCar(vehicle, timestep=timestep, passive_damping=passive)
            for i in idx:
                self.cars[i] = car
            t, tb = car.linear.T, body_corner_matrix(car.params)
            obs_map = np.zeros((_N_OBS, 21))  # from [s (14), x'' (7)]
            obs_map[_OBS["ext"], :7] = t
            obs_map[_OBS["ext_rate"], 7:14] = t
            obs_map[_OBS["body_vel"], 7:14] = tb
            obs_map[_OBS["wheel_vel"], 7:14] = np.eye(7)[WHEEL_COORDS]
            obs_map[_OBS["body_acc"], 14:] = tb
            obs_map[_OBS["x"], :7] = np.eye(7)
            obs_map[_OBS["xdot"], 7:14] = np.eye(7)
            self.groups.append((_index(idx, self.n), car._step_map.T.copy(), obs_map.T.copy()))
        self.t_of = [car.linear.T for car in self.cars]
        self.obs = np.zeros((self.n, _N_OBS))
        self.alive = np.ones(self.n, dtype=bool)
        self.quiet = True  # never warns: only cars past a runaway limit are diagnosed
        self.exact = False  # compared to 1e-12: numpy's own tanh

    def reset(self, steps: int) -> None:
        self.rows = np.zeros((steps + 1, self.n, 21))  # [s_k, x''_(k-1)]
        self.z = np.zeros((self.n, 26))  # [s, U, Q, Q+]
        self.obs[:] = 0.0

    def restart(self) -> None:
        self.rows[0] = self.rows[-1]

    def advance(
        self, j: int, force: np.ndarray, start: np.ndarray, mid: Any, end: np.ndarray
    ) -> None:
        z = self.z
        z[:, :14] = self.rows[j, :, :14]
        z[:, 14:18] = force
        z[:, 18:22] = start
        z[:, 22:] = end
        out = self.rows[j + 1]
        for idx, step_t, obs_t in self.groups:
            if isinstance(idx, slice):
                np.dot(z, step_t, out=out)
                np.dot(out, obs_t, out=self.obs)
            else:
                out[idx] = z[idx] @ step_t
                self.obs[idx] = out[idx] @ obs_t

    def warnings(self, i: int) -> str:
        return ""

    def signals(self, rows: int) -> dict[str, np.ndarray]:
        """Every car's first ``rows`` steps of :meth:`recorded`, stacked: (N, rows, ...)."""
        r = self.rows[: rows + 1].transpose(1, 0, 2)  # (N, rows + 1, 21)
        x, xdot = r[:, :-1, :7], r[:, :-1, 7:14]
        ext = np.empty((self.n, rows, 4))
        ext_rate = np.empty((self.n, rows, 4))
        for idx, _, _ in self.groups:
            t = self.t_of[np.arange(self.n)[idx][0]]
            ext[idx] = x[idx] @ t.T
            ext_rate[idx] = xdot[idx] @ t.T
        return {"x": x, "xdot": xdot, "xddot": r[:, 1:, 14:], "ext": ext, "ext_rate": ext_rate}

    def recorded(self, i: int, rows: int) -> dict[str, np.ndarray]:
        r = self.rows[: rows + 1, i]
        x, xdot, t = r[:-1, :7], r[:-1, 7:14], self.t_of[i]
        return {"x": x, "xdot": xdot, "xddot": r[1:, 14:], "ext": x @ t.T, "ext_rate": xdot @ t.T}


def _make_plant(engine: str, plants: Sequence[tuple[VehicleParams, bool]], timestep: float) -> Any:
    """The batch plant of ``engine`` for (vehicle, passive damping kept) per car."""
    if engine == "mujoco":
        return _MujocoBatch(plants, timestep)
    if engine == "linear":
        return _LinearBatch(plants, timestep)
    raise UserError(f"unknown engine {engine!r} for a batch (valid: {', '.join(ENGINES)})")


# --------------------------------------------------------------------------- metrics


class _RunningMetrics:
    """:func:`sim.metrics.trajectory_metrics` of N cars from windows of their record.

    Sums of squares, fourth powers, maxima and sums per car, and the ISO 2631
    Wk filter carried across windows by its state: the same quantities as the
    whole-record functions, summed in another order (1e-15 relative).
    """

    def __init__(self, vehicles: Sequence[VehicleParams], fs: float, settle: np.ndarray) -> None:
        n = len(vehicles)
        self.fs, self.settle = fs, settle
        self.sos = wk_sos(fs)
        self.zi = np.zeros((self.sos.shape[0], n, 2))
        self.static = np.array([FullCarLinear(v).static_loads()[1] for v in vehicles])
        self.bump = np.array([v.bump_travel for v in vehicles])[:, None, None]
        self.rebound = np.array([v.rebound_travel for v in vehicles])[:, None, None]
        self.count = np.zeros(n)
        self.sums = {
            k: np.zeros((n, 4) if k.endswith("_4") else n)
            for k in ("acc2", "wk2", "wk4", "pitch2", "roll2", "ext2_4", "tyre2_4", "load2_4",
                      "force2_4", "power_4", "off_4", "stop_4")
        }  # fmt: skip
        self.peaks = {"acc": np.zeros(n), "ext_4": np.zeros((n, 4))}

    def add(self, t: np.ndarray, sig: dict[str, np.ndarray]) -> None:
        """One window: ``t`` (m,), signals (N, m) or (N, m, 4)."""
        wk, self.zi = scipy.signal.sosfilt(self.sos, sig["acc"], axis=1, zi=self.zi)
        w = (t[None, :] >= self.settle[:, None] - 1e-12).astype(float)  # (N, m)
        if not w.any():
            return
        s = self.sums
        if w.all():  # the whole window counts for every car (the common case): no weights
            self.count += w.shape[1]

            def total(x: np.ndarray) -> np.ndarray:
                return x.sum(axis=1)

            def peak(x: np.ndarray) -> np.ndarray:
                return x.max(axis=1)
        else:  # 1.0 * x is x: the weighted sums equal the unweighted ones where w is 1
            self.count += w.sum(axis=1)

            def total(x: np.ndarray) -> np.ndarray:
                return ((w if x.ndim == 2 else w[:, :, None]) * x).sum(axis=1)

            def peak(x: np.ndarray) -> np.ndarray:
                return ((w if x.ndim == 2 else w[:, :, None]) * x).max(axis=1)

        s["acc2"] += total(sig["acc"] ** 2)
        s["wk2"] += total(wk**2)
        s["wk4"] += total(wk**4)
        s["pitch2"] += total(sig["pitch"] ** 2)
        s["roll2"] += total(sig["roll"] ** 2)
        # The dynamic tyre load is the recorded total tyre force less the static
        # load (sim.metrics.trajectory_metrics), and the validity shares count it.
        load = sig["tyre_force"] - self.static[:, None, :]
        s["off_4"] += total((sig["tyre_force"] <= 0.0).astype(float))
        s["stop_4"] += total(
            ((sig["ext"] < -self.bump) | (sig["ext"] > self.rebound)).astype(float)
        )
        s["ext2_4"] += total(sig["ext"] ** 2)
        s["tyre2_4"] += total(sig["tyre"] ** 2)
        s["load2_4"] += total(load**2)
        s["force2_4"] += total(sig["force"] ** 2)
        s["power_4"] += total(sig["force"] * sig["ext_rate"])
        self.peaks["acc"] = np.maximum(self.peaks["acc"], peak(np.abs(sig["acc"])))
        self.peaks["ext_4"] = np.maximum(self.peaks["ext_4"], peak(np.abs(sig["ext"])))

    def result(self, i: int, t_end: float) -> TrajectoryMetrics:
        from models.conventions import CORNERS

        c, s = self.count[i], self.sums
        if c < 2:
            raise UserError(
                f"metric window t >= {self.settle[i]} s holds no samples (run ends at {t_end})"
            )

        def corners(values: np.ndarray) -> dict[str, float]:
            return {k: float(v) for k, v in zip(CORNERS, values, strict=True)}

        wk_rms = math.sqrt(s["wk2"][i] / c)
        load_rms = np.sqrt(s["load2_4"][i] / c)
        off, stop = s["off_4"][i] / c, s["stop_4"][i] / c
        return TrajectoryMetrics(
            body_acc_rms=math.sqrt(s["acc2"][i] / c),
            body_acc_wk_rms=wk_rms,
            body_acc_vdv=float((s["wk4"][i] / self.fs) ** 0.25),
            comfort=comfort_band(wk_rms),
            body_acc_peak=float(self.peaks["acc"][i]),
            pitch_acc_rms=math.sqrt(s["pitch2"][i] / c),
            roll_acc_rms=math.sqrt(s["roll2"][i] / c),
            susp_defl_rms=corners(np.sqrt(s["ext2_4"][i] / c)),
            susp_travel_peak=corners(self.peaks["ext_4"][i]),
            tyre_defl_rms=corners(np.sqrt(s["tyre2_4"][i] / c)),
            tyre_load_rms=corners(load_rms),
            tyre_load_rel_rms=corners(load_rms / self.static[i]),
            force_rms=corners(np.sqrt(s["force2_4"][i] / c)),
            damper_power_mean=corners(s["power_4"][i] / c),
            tyre_off_road=corners(off),
            stop_contact=corners(stop),
            outside_linear_validity=bool(off.any() or stop.any()),
        )


# --------------------------------------------------------------------------- the loop


def lockstep_groups(scenarios: Sequence[Scenario], engine: str | None = None) -> list[list[int]]:
    """Indices of the scenarios that can advance together (same engine, timestep,
    step count and control period), in first-seen order."""
    out: dict[tuple, list[int]] = {}
    for i, s in enumerate(scenarios):
        eng = s.engine if engine is None else engine
        n = step_count(s.duration, s.timestep)
        every = control_steps(s.timestep, 1.0 / s.control_rate)
        out.setdefault((eng, s.timestep, n, every), []).append(i)
    return list(out.values())


def _heights(roads: Sequence[Any], t: np.ndarray) -> np.ndarray:
    """Road heights of every car at times ``t``: shape (len(t), N, 4)."""
    out = np.empty((len(t), len(roads), 4))
    first: dict[int, int] = {}
    for i, road in enumerate(roads):
        j = first.setdefault(id(road), i)
        out[:, i] = road.heights(t) if j == i else out[:, j]
    return out


def _run(
    scenarios: Sequence[Scenario],
    engine: str,
    *,
    metrics: bool,
    settle: Sequence[float] | None,
    controllers: Sequence[Any] | None = None,
    dampers: Sequence[Any] | None = None,
) -> list[Any]:
    """One lockstep group; a list of Trajectory (or metrics dict) or an exception per car."""
    first = scenarios[0]
    dt = first.timestep
    n = step_count(first.duration, dt)
    every = control_steps(dt, 1.0 / first.control_rate)
    vehicles = [s.vehicle for s in scenarios]
    for v in set(vehicles):
        check_timestep(v, dt)
    count = len(scenarios)
    plant = _make_plant(engine, [(s.vehicle, s.topology == "parallel") for s in scenarios], dt)
    controllers = [s.make_controller() for s in scenarios] if controllers is None else controllers
    if dampers is None:  # as sim.scenario.simulate makes them (topology, device, demand)
        dampers = [
            s.make_damper(adds_to_passive=getattr(c, "adds_to_passive", False))
            for s, c in zip(scenarios, controllers, strict=True)
        ]
    ctl_groups = []
    for idx in _groups(controllers, _controller_key):
        group = [controllers[i] for i in idx]
        stacked = type(group[0]) in STACKED_OPTIONS
        ctl_groups.append(
            (_index(idx, count), (_StackedController if stacked else _PerCarController)(group))
        )
    dmp_groups = [
        (_index(idx, count), _stacked_damper([dampers[i] for i in idx], exact=plant.exact))
        for idx in _groups(dampers, _damper_key)
    ]
    modes = [  # the divergence message's cause, as the single runner words it
        "passive" if s.controller == "passive" else str(getattr(d, "mode", ""))
        for s, d in zip(scenarios, dampers, strict=True)
    ]
    made: dict[tuple, Any] = {}  # cars on the same road share one road object
    roads = []
    for s in scenarios:
        key = (repr(sorted(s.road.items())), s.vehicle, s.duration)
        if key not in made:
            made[key] = s.make_road()
        roads.append(made[key])
    times = np.arange(n + 1) * dt
    t_list = times.tolist()
    window = CHUNK_STEPS if metrics else n
    errors: list[Exception | None] = [None] * count
    alive = plant.alive

    def kill(i: int, error: Exception) -> None:
        errors[i] = error
        alive[i] = False

    plant.reset(window)
    for _, c in ctl_groups:
        c.reset()
    for _, d in dmp_groups:
        d.reset()
    u_cmd = np.zeros((count, 4))
    force = np.zeros((count, 4))
    current = np.full((count, 4), np.nan)
    logs = np.empty((3, window, count, 4))  # force_cmd, force, current
    roads_full = None
    acc = None
    if metrics:
        fs = 1.0 / float(times[1] - times[0])
        settles = np.array([s.settle for s in scenarios] if settle is None else settle, float)
        acc = _RunningMetrics(vehicles, fs, settles)
        last: dict[str, np.ndarray] = {}

    with threadpool_limits(limits=1, user_api="blas"), np.errstate(all="ignore"):
        for lo in range(0, n, window):
            hi = min(n, lo + window)
            if lo:
                plant.restart()
            q = _heights(roads, times[lo : hi + 1])
            q_mid = _heights(roads, times[lo:hi] + dt / 2)
            if roads_full is None and not metrics:
                roads_full = q
            suspect = ~np.isfinite(q).all(axis=(0, 2)) | ~np.isfinite(q_mid).all(axis=(0, 2))
            for i in np.flatnonzero(alive & suspect):
                bad = ~(np.isfinite(q[:, i]).all(axis=1))
                bad_mid = ~(np.isfinite(q_mid[:, i]).all(axis=1))
                if bad.any() or bad_mid.any():
                    at = np.argmax(bad) if bad.any() else np.argmax(bad_mid)
                    kill(i, UserError(f"road height is not finite (NaN or infinite) at "
                                      f"t = {times[lo + at]:.3f} s"))  # fmt: skip
            obs = plant.obs
            for k in range(lo, hi):
                j = k - lo
                if k % every == 0:
                    if not alive.all():
                        obs[~alive] = 0.0  # a failed car's row never reaches a controller
                    if not math.isfinite(obs.sum()):  # one sum: the common case is cheap
                        for i in np.flatnonzero(~np.isfinite(obs).all(axis=1)):
                            o = obs[i]
                            problem = _divergence(
                                t_list[k], o[_OBS["x"]], o[_OBS["ext"]],
                                q[j, i] - o[_OBS["x"]][WHEEL_COORDS], u_cmd[i], modes[i],
                            )  # fmt: skip
                            kill(i, SimulationDiverged(problem or "the state became NaN"))
                        obs[~alive] = 0.0
                    for idx, c in ctl_groups:
                        u_cmd[idx] = c.command(t_list[k], obs[idx], q[j][idx])
                for idx, d in dmp_groups:
                    f, cur = d.deliver(u_cmd[idx], obs[idx, 4:8], dt)
                    force[idx] = f
                    if cur is not None:
                        current[idx] = cur
                logs[0, j], logs[1, j], logs[2, j] = u_cmd, force, current
                check = k % CHECK_EVERY == 0
                if check:  # as the single runner: the state before the step, warnings after
                    before = obs.copy()
                    ext, x = before[:, _OBS["ext"]], before[:, _OBS["x"]]
                    ok = (
                        (np.abs(ext).max(axis=1) < RUNAWAY_EXTENSION)
                        & (np.abs(x).max(axis=1) < RUNAWAY_ANGLE)
                        & (np.abs(force).max(axis=1) < math.inf)
                    )
                plant.advance(j, force, q[j], q_mid[j], q[j + 1])
                if check:
                    for i in np.flatnonzero(alive & ~ok if plant.quiet else alive):
                        warned = plant.warnings(i)
                        if ok[i] and not warned:
                            continue
                        problem = _divergence(
                            times[k], x[i], ext[i], q[j, i] - x[i][WHEEL_COORDS], force[i],
                            modes[i],
                        ) or (
                            f"simulation diverged at t = {times[k]:.3f} s: {warned}; "
                            "likely cause: timestep too coarse or forces too large"
                        )  # fmt: skip
                        kill(i, SimulationDiverged(problem))
            if metrics:
                m = hi - lo
                r = plant.signals(m)  # (N, m, ...) arrays
                xddot = r["xddot"]
                sig = {
                    "acc": xddot[:, :, Coord.HEAVE],
                    "pitch": xddot[:, :, Coord.PITCH],
                    "roll": xddot[:, :, Coord.ROLL],
                    "ext": r["ext"],
                    "ext_rate": r["ext_rate"],
                    "tyre": q[:m].transpose(1, 0, 2) - r["x"][:, :, WHEEL_COORDS],
                    "force": logs[1, :m].transpose(1, 0, 2),
                    "tyre_force": np.stack([
                        plant.cars[i].element_forces(
                            r["x"][i], r["xdot"][i], r["ext"][i], q[:m, i],
                            (q[1 : m + 1, i] - q[:m, i]) / dt,
                        )[0]
                        for i in range(count)
                    ]),
                }  # fmt: skip
                if not alive.all():  # a failed car's numbers are not summed into anything
                    for value in sig.values():
                        value[~alive] = 0.0
                acc.add(times[lo:hi], sig)
                last = {i: (r["x"][i, -1], r["ext"][i, -1], q[m - 1, i]) for i in range(count)}
                last_force = logs[1, m - 1].copy()

    results: list[Any] = []
    for i, s in enumerate(scenarios):
        if errors[i] is not None:
            results.append(errors[i])
            continue
        if metrics:
            x_end, ext_end, q_end = last[i]
            final = _divergence(times[n - 1], x_end, ext_end, q_end - x_end[WHEEL_COORDS],
                                last_force[i], modes[i])  # fmt: skip
            if final:
                results.append(SimulationDiverged(final))
                continue
            try:
                results.append(acc.result(i, float(times[n - 1])))
            except ValueError as exc:
                results.append(exc)
            continue
        rec = plant.recorded(i, n)
        forces = np.ascontiguousarray(logs[1, :, i])
        final = _divergence(times[n - 1], rec["x"][-1], rec["ext"][-1],
                            roads_full[n - 1, i] - rec["x"][-1, WHEEL_COORDS], forces[-1],
                            modes[i])  # fmt: skip
        if final:
            results.append(SimulationDiverged(final))
            continue
        meta = s.describe() | {"engine": engine}
        meta.update(timestep=dt, control_period=every * dt, duration=n * dt)
        q_i = roads_full[:, i]
        tyre_forces, stop_forces = plant.cars[i].element_forces(
            rec["x"], rec["xdot"], rec["ext"], q_i[:-1], np.diff(q_i, axis=0) / dt
        )
        results.append(
            Trajectory(
                t=times[:-1],
                x=rec["x"],
                xdot=rec["xdot"],
                xddot=rec["xddot"],
                ext=rec["ext"],
                ext_rate=rec["ext_rate"],
                road=np.ascontiguousarray(roads_full[:-1, i]),
                force_cmd=np.ascontiguousarray(logs[0, :, i]),
                force=forces,
                current=np.ascontiguousarray(logs[2, :, i]),
                params=s.vehicle,
                meta=meta,
                road_speed=getattr(roads[i], "speed", None),
                tyre_force=tyre_forces,
                stop_force=stop_forces,
            )
        )
    return results


BATCH_ENGINES = ("mujoco", "linear")
"""Engines with a lockstep batch plant; any other (``lumped``) runs car by car."""


def _single(
    scenario: Scenario, engine: str, *, metrics: bool, settle: float | None, plants: dict
) -> Any:
    """One car as :func:`sim.scenario.simulate` runs it (and its metrics), or its exception.

    The plant is shared by the cars of one vehicle, topology and timestep
    (``plants``, a cache): :func:`sim.runner.run` resets it and begins a new
    record, so each run is the single run's; building a plant (a matrix
    exponential) costs more than a short run.
    """
    from sim.metrics import trajectory_metrics
    from sim.runner import run
    from sim.scenario import make_plant

    try:
        key = (engine, scenario.vehicle, scenario.topology, scenario.timestep)
        if key not in plants:
            plants[key] = make_plant(scenario, engine)
        controller = scenario.make_controller()
        damper = scenario.make_damper(adds_to_passive=getattr(controller, "adds_to_passive", False))
        traj = run(
            plants[key],
            controller,
            damper,
            scenario.make_road(),
            duration=scenario.duration,
            control_period=1.0 / scenario.control_rate,
            meta=scenario.describe() | {"engine": engine},
        )
        if not metrics:
            return traj
        return trajectory_metrics(traj, settle=scenario.settle if settle is None else settle)
    except Exception as exc:  # a failed car is a result, the others run on
        return exc


def _dispatch(
    scenarios: Sequence[Scenario], engine: str | None, *, metrics: bool, settle: Any
) -> list[Any]:
    scenarios = list(scenarios)
    results: list[Any] = [None] * len(scenarios)
    plants: dict[tuple, Any] = {}  # the single plants of the car-by-car engines
    for idx in lockstep_groups(scenarios, engine):
        group = [scenarios[i] for i in idx]
        eng = group[0].engine if engine is None else engine
        group_settle = None if settle is None else [settle[i] for i in idx]
        if eng not in BATCH_ENGINES:  # lumped: car by car through its own plant
            out = [
                _single(s, eng, metrics=metrics, plants=plants,
                        settle=None if group_settle is None else group_settle[k])
                for k, s in enumerate(group)
            ]  # fmt: skip
            for i, r in zip(idx, out, strict=True):
                results[i] = r
            continue
        try:
            out = _run(group, eng, metrics=metrics, settle=group_settle)
        except Exception as exc:  # a group-wide failure (e.g. a bad timestep): each its own
            if not metrics or len(group) == 1:
                out = [exc] * len(group)
            else:
                out = [_dispatch([s], engine, metrics=True,
                                 settle=None if group_settle is None else [group_settle[k]])[0]
                       for k, s in enumerate(group)]  # fmt: skip
        for i, r in zip(idx, out, strict=True):
            results[i] = r
    return results


def simulate_batch(
    scenarios: Sequence[Scenario], *, engine: str | None = None, errors: str = "raise"
) -> list[Trajectory | Exception]:
    """Run N scenarios in lockstep; each result equals :func:`sim.scenario.simulate` of it alone.

    Holds every car's full record (about 4 kB per car-step with the logs);
    for many cars use :func:`batch_metrics`.

    Args:
        scenarios: what to run; they may differ in road, vehicle, controller,
            options and damper mode (see the module docstring for the grouping).
        engine: ``"mujoco"``, ``"linear"`` or ``"lumped"`` (car by car) for all;
            default each scenario's.
        errors: ``"raise"`` (the first failed car's error, its scenario named)
            or ``"return"`` (the exception object in that car's place).

    Returns:
        One :class:`sim.runner.Trajectory` (or exception) per scenario, in order.

    Raises:
        SimulationDiverged or ValueError: a car failed and ``errors="raise"``.
    """
    if errors not in ("raise", "return"):
        raise ValueError(f"errors must be 'raise' or 'return', got {errors!r}")
    results = _dispatch(scenarios, engine, metrics=False, settle=None)
    return _raise_first(scenarios, results) if errors == "raise" else results


def batch_metrics(
    scenarios: Sequence[Scenario],
    *,
    engine: str | None = None,
    settle: Sequence[float] | float | None = None,
) -> list[TrajectoryMetrics | Exception]:
    """Metrics only of N scenarios in lockstep, without holding their trajectories.

    Keeps :data:`CHUNK_STEPS` steps of each car at a time and reduces them
    into running sums: what a sweep or a tuning study needs. Each car's
    :class:`~sim.metrics.TrajectoryMetrics` (the same type, names and order)
    equals :func:`sim.metrics.trajectory_metrics` of its single run to about
    1e-15 relative (summation order; tested at 1e-12), its validity shares
    exactly.

    Args:
        scenarios: what to run.
        engine: ``"mujoco"``, ``"linear"`` or ``"lumped"`` (car by car) for all;
            default each scenario's.
        settle: start of each metric window, s (one number for all, or one
            per scenario); default each scenario's ``settle``.

    Returns:
        Per scenario, in order, its :class:`~sim.metrics.TrajectoryMetrics`
        (``.as_dict()`` for JSON, ``.flat()`` for a table row), or the exception
        its car ended with (:class:`sim.runner.SimulationDiverged`,
        :class:`models.errors.UserError`): a failed car is a result, the others
        run on.
    """
    if settle is not None and np.ndim(settle) == 0:
        settle = [float(settle)] * len(scenarios)
    return _dispatch(scenarios, engine, metrics=True, settle=settle)


def _raise_first(scenarios: Sequence[Scenario], results: list[Any]) -> list[Any]:
    for s, r in zip(scenarios, results, strict=True):
        if isinstance(r, Exception):
            raise type(r)(f"scenario {s.name!r}: {r}") from r
    return results


__all__ = ["BATCH_ENGINES", "CHUNK_STEPS", "STACKED_OPTIONS", "StackedMR", "batch_metrics",
           "lockstep_groups", "simulate_batch"]  # fmt: skip
