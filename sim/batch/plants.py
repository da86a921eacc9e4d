"""The lockstep plants of a batch: N MuJoCo cars in one loop, N linear cars in one product."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np

from models.conventions import N_COORDS, N_CORNERS, WHEEL_COORDS
from models.elements import linear_tyre_force
from models.errors import UserError
from models.params import VehicleParams
from sim.batch.stacked import _N_OBS, _OBS, _groups, _index
from sim.mujoco_engine import POS_VEL, UNSTABLE_WARNINGS, unstable_message, unstable_stats
from sim.scenario import ENGINES

# --------------------------------------------------------------------------- plants


def _kernels() -> Any:
    """:mod:`sim.batch.kernels` (numba: imported by the batch's hot path only)."""
    from sim.batch import kernels

    return kernels


def fused_pair(controller: Any, damper: Any) -> bool:
    """Whether a compiled window runs this stacked controller through this stacked
    damper: a law of ``sim.batch.kernels.LAWS`` (the fuzzy controller, passive,
    skyhook, groundhook, hybrid, ADD, SH-ADD) and a mode of ``DAMPERS`` (``mr``,
    ``ideal``, ``clipped``, parallel or ``replace``)."""
    return getattr(controller, "law", None) is not None and (
        getattr(damper, "fused_mode", None) is not None
    )


def _fused_args(controller: Any, damper: Any, dt: float, n: int) -> tuple[tuple, tuple, np.ndarray]:
    """A compiled window's ``law`` and ``damper`` arguments, and the coil currents it
    carries on (the MR damper's own array; a scratch of NaN for the other modes)."""
    from sim.batch.kernels import DAMPERS

    mode, adds, c_passive, params, current = damper.fused_damper(dt, n)
    return controller.fused_law, (DAMPERS[mode], adds, c_passive, params), current


class _MujocoBatch:
    """N MuJoCo cars: one ``MjModel`` per distinct vehicle, one ``MjData`` per car.

    Each car steps exactly as :class:`sim.mujoco_engine.MujocoCar` does (the
    same control and mocap values, ``mj_step``, the same observation product),
    so its record is the single run's. The step of all cars is one compiled
    call (:func:`sim.batch.kernels.mujoco_advance`: MuJoCo's ``mj_step`` and the
    BLAS ``dgemv`` numpy calls, through their C addresses); where those are not
    found, or that ``dgemv`` does not give numpy's bits, a Python loop over the
    cars (:meth:`_advance_python`), the same arithmetic.

    Args:
        plants: per car, its vehicle and whether the passive damper is kept.
        timestep: s.
        templates: ``MujocoCar`` per (vehicle, passive damping), shared between
            the blocks of one batch (building one compiles a model).
        pool: ``MjData`` per template, shared between blocks that run one after
            the other (each is reset to the design pose first; making one costs
            about 1.5 ms and 14 MB of address space), the template's own first.
    """

    def __init__(
        self,
        plants: Sequence[tuple[VehicleParams, bool]],
        timestep: float,
        templates: dict,
        pool: dict,
    ) -> None:
        from sim.mujoco_engine import MujocoCar

        for v, passive in plants:
            if (v, passive, timestep) not in templates:
                templates[v, passive, timestep] = MujocoCar(
                    v, timestep=timestep, passive_damping=passive
                )
        self.cars = [templates[v, passive, timestep] for v, passive in plants]
        self.n = len(plants)
        taken: dict[int, int] = {}
        self.datas = []
        for car in self.cars:
            # The template's own MjData first (the template never steps: one MjData
            # fewer to make, 1.5 ms, a third of a single compiled run's set-up).
            free = pool.setdefault(id(car), [car.data])
            k = taken[id(car)] = taken.get(id(car), -1) + 1
            if k == len(free):
                free.append(mujoco.MjData(car.model))
            self.datas.append(free[k])
        car = self.cars[0]
        self.row_slices, self.width = car.row_slices, car.row_width  # [qpos, qvel, qacc, 1]
        self.obs = np.zeros((self.n, _N_OBS))
        self._stats = [unstable_stats(d) for d in self.datas]
        self._kind_ids = np.array(UNSTABLE_WARNINGS, dtype=np.int64)  # the kernels' copy
        self.alive = np.ones(self.n, dtype=bool)
        self.quiet = False  # MuJoCo may warn: every car's counters are checked
        self.template_groups = _groups(self.cars, id)  # cars of one MujocoCar
        self._setup_native()

    def _setup_native(self) -> None:
        """The compiled step's per-car addresses and indices (``self.native`` False: none)."""
        kernels = _kernels()
        found = kernels.natives()
        uniq = [self.cars[idx[0]] for idx in self.template_groups]
        self.native = (
            found is not None
            and len({(c.model.nq, c.model.nv, c.model.nu, c.model.nmocap) for c in uniq}) == 1
            and all(kernels.gemv_matches_numpy(c._obs_map) for c in uniq)
        )
        if not self.native:
            return
        self._natives = found
        self._kernel = kernels.mujoco_advance
        self._window_kernel = kernels.mujoco_window
        template = np.empty(self.n, dtype=np.int64)
        for g, idx in enumerate(self.template_groups):
            template[idx] = g
        self._template = template
        self._obs_maps = np.stack([c._obs_map for c in uniq])
        self._addresses = np.array(
            [[c.model._address, d._address, d.ctrl.ctypes.data, d.mocap_pos.ctypes.data,
              d.qpos.ctypes.data, d.qvel.ctypes.data, d.qacc.ctypes.data]
             for c, d in zip(self.cars, self.datas, strict=True)], dtype=np.uint64,
        )  # fmt: skip
        m = self.cars[0].model
        self._sizes = np.array([m.nu, 3 * m.nmocap, m.nq, m.nv], dtype=np.int64)
        ctrl_index = np.arange(m.nu)
        self._tyre = [idx for idx in self.template_groups if self.cars[idx[0]]._c_tyre]
        cols = [ctrl_index[c._actuator_slice] for c in self.cars]
        if self._tyre:  # the tyre dampers' controls too (zero where c_tyre = 0, as reset)
            cols = [np.concatenate((a, ctrl_index[c._tyre_damper_slice]))
                    for a, c in zip(cols, self.cars, strict=True)]  # fmt: skip
        self._ctrl_at = np.array(cols, dtype=np.int64)
        self._ctrl = np.zeros(self._ctrl_at.shape)
        self._mocap_at = np.array(
            [c.road_mocap * 3 + 2 for c in self.cars], dtype=np.int64
        )  # z of each road pad in the flat (nmocap, 3) mocap_pos
        self._flat = np.array([c._flat_base for c in self.cars])
        self._base = np.array([c._road_base for c in self.cars])
        self._counters = np.array([d.warning.number.ctypes.data for d in self.datas], np.uint64)
        if self.datas[0].warning.number.strides != (8,):  # not (lastinfo, number) int pairs
            self.native = False

    def reset(self, steps: int) -> None:
        """The design pose at rest (as :meth:`MujocoCar.reset`) and a record of ``steps``."""
        pos, vel, acc = self.row_slices
        self.rows = np.empty((steps + 1, self.n, self.width))
        self.rows[:, :, -1] = 1.0
        self._hot = []
        for i, (car, d) in enumerate(zip(self.cars, self.datas, strict=True)):
            car.reset_data(d)
            row = self.rows[0, i]
            row[pos], row[vel], row[acc] = d.qpos, d.qvel, d.qacc
            car._obs_map.dot(row, out=self.obs[i])
            base = None if car._flat_base else car._road_base
            # The tyre damping (c_tyre > 0 only): MujocoCar.advance's control, per car.
            tyre = None
            if car._c_tyre:
                tyre = (car, d.ctrl[car._tyre_damper_slice], d.qpos[car._wheel_slice],
                        d.qvel[car._wheel_dof_slice])  # fmt: skip
            self._hot.append(
                (car.model, d, d.ctrl[car._actuator_slice], d.mocap_pos[:, 2], car._road_slice,
                 base, d.qacc, car._obs_map, self.obs[i], tyre)
            )  # fmt: skip

    def restart(self) -> None:
        """Start a new record window at the last row (metrics-only batches)."""
        self.rows[0] = self.rows[-1]

    def advance(self, j: int, force: np.ndarray, start: Any, mid: np.ndarray, end: Any) -> None:
        """Row ``j`` of the window: force and midpoint road held, one ``mj_step`` per car."""
        if not self.native:
            self._advance_python(j, force, start, mid, end)
            return
        ctrl = self._ctrl
        ctrl[:, :4] = force
        vel = self.row_slices[1]
        for idx in self._tyre:  # MujocoCar.advance's tyre damping, from the state before the step
            car, before = self.cars[idx[0]], self.rows[j, idx]
            ctrl[idx, 4:] = car.tyre_damping(
                before[:, car.wheel_qpos], before[:, vel.start + car.wheel_dof], start[idx],
                mid[idx], end[idx],
            )  # fmt: skip
        mocap = mid
        if not self._flat.all():  # heights + base, as MujocoCar's (mid itself where the base is 0)
            mocap = np.where(self._flat[:, None], mid, mid + self._base)
        gemv, ilp64, step = self._natives
        self._kernel(
            step, gemv, ilp64, self._addresses, self._sizes, self.alive, self._ctrl_at, ctrl,
            self._mocap_at, mocap, self._obs_maps, self._template, self.rows[j + 1], self.obs,
        )  # fmt: skip

    def fusable(self, controller: Any, damper: Any) -> bool:
        """Whether :meth:`run_window` can run these (one stacked controller and damper
        for all cars): a law and a damper mode of the compiled windows
        (:func:`fused_pair`), no tyre damping (``sim.scenario._has_compiled_loop``
        asks the same of one single run's fuzzy + MR before any plant is built)."""
        return self.native and not self._tyre and fused_pair(controller, damper)

    def run_window(
        self, controller: Any, damper: Any, *, first: int, every: int, check: int,
        limits: tuple[float, float], dt: float, q: np.ndarray, q_mid: np.ndarray,
        u_cmd: np.ndarray, logs: np.ndarray, rows: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        """A window of the lockstep loop, car after car, in one compiled call
        (:func:`sim.batch.kernels.mujoco_window`; :meth:`fusable` cases).

        Args:
            controller, damper: the stacked controller and damper mode of all cars.
            first: the window's first step.
            every, check: the control and runaway-test periods, steps.
            limits: the runaway limits of the extension (m) and the angles (rad).
            dt: the timestep, s.
            q: the road at the step ends, (m + 1, N, 4), m (the runaway test's
                reference; MuJoCo's road enters at each step's middle).
            q_mid: the road at each step's middle, (m, N, 4), m.
            u_cmd: the held commands, (N, 4), N (carried on).
            logs: command, force, current per step, (3, m, N, 4) (written).
            rows: the record's rows of the window, (m + 1, N, width): rows 1 .. m
                written (a view of the plant's record).

        Returns:
            Per car ``(step in the window, why)`` (why: 0 ran through, 1 not finite
            at a control step, 2 a runaway or a warning), (N, 2), and each car's
            observation before that step, (N, 34).
        """
        law, damper_args, current = _fused_args(controller, damper, dt, self.n)
        stopped = np.zeros((self.n, 2), dtype=np.int64)
        before = np.zeros_like(self.obs)
        self._window_kernel(
            self._natives, self._addresses, self._sizes, self._ctrl_at, self._mocap_at,
            self._flat, self._base, self._obs_maps, self._template, self._counters,
            self._kind_ids, law, damper_args, (first, every, check, *limits), q, q_mid,
            self.alive, u_cmd, current, rows, self.obs, logs, stopped, before,
        )  # fmt: skip
        return stopped, before

    def _advance_python(
        self, j: int, force: np.ndarray, start: Any, mid: np.ndarray, end: Any
    ) -> None:
        """:meth:`advance` car by car in Python (the reference the compiled step equals)."""
        _, vel, acc = self.row_slices
        alive = self.alive
        step, get_state, spec = mujoco.mj_step, mujoco.mj_getState, POS_VEL
        rows = self.rows[j + 1]
        for i, (m, d, ctrl, mz, road, base, qacc, omap, obs, tyre) in enumerate(self._hot):
            if not alive[i]:
                continue
            ctrl[:] = force[i]
            mz[road] = mid[i] if base is None else mid[i] + base
            if tyre is not None:
                car, tyre_ctrl, wheel, wheel_vel = tyre
                tyre_ctrl[:] = car.tyre_damping(wheel, wheel_vel, start[i], mid[i], end[i])
            step(m, d)
            row = rows[i]
            get_state(m, d, row[: vel.stop], spec)  # qpos then qvel, in one call
            row[acc] = qacc
            omap.dot(row, out=obs)

    def warnings(self, i: int) -> str:
        """Car ``i``'s :meth:`MujocoCar.diverged`."""
        return unstable_message(self._stats[i])

    def warned(self) -> np.ndarray:
        """Whether each car's MuJoCo has counted an "unstable" warning, (N,)."""
        if not self.native:
            return np.array([bool(self.warnings(i)) for i in range(self.n)])
        out = np.empty(self.n, dtype=bool)
        _kernels().mujoco_warned(self._counters, self._kind_ids, out)
        return out

    def signals(self, rows: int) -> dict[str, np.ndarray]:
        """Every car's first ``rows`` steps of :meth:`recorded`: (rows, N, ...) arrays."""
        r = self.rows[: rows + 1]
        out = {k: np.empty((rows, self.n, w)) for k, w in (("x", 7), ("xdot", 7),
               ("xddot", 7), ("ext", 4), ("ext_rate", 4))}  # fmt: skip
        for idx in self.template_groups:
            sel = _index(idx, self.n)
            for name, value in self.cars[idx[0]].record_of(r[:, sel]).items():
                out[name][:, sel] = value
        return out

    def recorded(self, i: int, rows: int) -> dict[str, np.ndarray]:
        """Car ``i``'s first ``rows`` steps, as :meth:`MujocoCar.recorded`."""
        return self.cars[i].record_of(self.rows[: rows + 1, i])


_ROW = 3 * N_COORDS
"""A linear record row ``[s, x'']`` (``sim.linear_engine.LinearCar.row_width``)."""
_STEP_IN = 2 * N_COORDS + 3 * N_CORNERS
"""The linear step's input ``[s, U, Q_k, Q_k+1]`` (``LinearCar._step_ext_map``'s columns)."""
_U, _Q_K, _Q_K1 = 2 * N_COORDS, 2 * N_COORDS + N_CORNERS, 2 * N_COORDS + 2 * N_CORNERS
"""Where ``U``, ``Q_k`` and ``Q_k+1`` start in the step's input."""


class _LinearBatch:
    """N linear cars stepped together: per step one record row ``[s, x'']`` a car,
    (steps + 1, N, 21), and the packed observations (N, 34).

    Each car steps and observes as :class:`sim.linear_engine.LinearCar` does,
    its matrix-vector products through the BLAS ``dgemv`` numpy calls
    (:func:`sim.batch.kernels.linear_advance`), so its record is the single
    run's bit for bit; where that ``dgemv`` is not found or does not give
    numpy's bits, one stacked product per distinct vehicle (:meth:`_advance_numpy`:
    equal to rounding: 2e-13 relative, the MR coil current 4e-11, in 2 s of
    ``tests/test_batch.py``'s mixed batch).
    """

    def __init__(self, plants: Sequence[tuple[VehicleParams, bool]], timestep: float) -> None:
        from sim.linear_engine import LinearCar

        self.n = len(plants)
        self.groups = []
        self.cars: list[Any] = [None] * self.n
        group = np.empty(self.n, dtype=np.int64)
        maps = []
        for g, idx in enumerate(_groups(plants, lambda key: key)):
            vehicle, passive = plants[idx[0]]
            car = LinearCar(vehicle, timestep=timestep, passive_damping=passive)
            for i in idx:
                self.cars[i] = car
            group[idx] = g
            maps.append((car._step_ext_map, car._tb))
            # From a record row [s, x'']; ext and ext_rate come from the step's own product.
            obs_map = np.zeros((_N_OBS, car.row_width))
            for name, (rows, part) in car.observed_fields().items():
                if name not in ("ext", "ext_rate"):
                    obs_map[_OBS[name], part] = rows
            # (cars, a car of them, its step and observation maps transposed)
            self.groups.append(
                (_index(idx, self.n), car, car._step_ext_map.T.copy(), obs_map.T.copy())
            )
        self.obs = np.zeros((self.n, _N_OBS))
        self.alive = np.ones(self.n, dtype=bool)
        self.quiet = True  # never warns: only cars past a runaway limit are diagnosed
        self.observe_body = True  # False: no controller reads body_vel, body_acc (not computed)
        kernels = _kernels()
        self._natives = kernels.natives()
        self.native = self._natives is not None and all(
            kernels.gemv_matches_numpy(a) for pair in maps for a in pair
        )
        if self.native:
            self._kernel = kernels.linear_advance
            self._window_kernel = kernels.linear_window
            self._group = group
            self._maps = [np.stack([pair[k] for pair in maps]) for k in range(2)]
            self._wheels = np.arange(N_COORDS, dtype=np.int64)[WHEEL_COORDS]
            rows_out, cols_in = self._maps[0].shape[1:]  # 29, 26
            self._z = np.empty(cols_in + rows_out)  # linear_advance's [z; y] scratch

    def reset(self, steps: int) -> None:
        self.rows = np.zeros((steps + 1, self.n, _ROW))  # [s_k, x''_(k-1)]
        self.z = np.zeros((self.n, _STEP_IN))  # [s, U, Q, Q+]
        self.obs[:] = 0.0

    def restart(self) -> None:
        self.rows[0] = self.rows[-1]

    def advance(
        self, j: int, force: np.ndarray, start: np.ndarray, mid: Any, end: np.ndarray
    ) -> None:
        if not self.native:
            self._advance_numpy(j, force, start, end)
            return
        self._kernel(
            self._natives[0], self._natives[1], self.rows[j], force, start, end, self._group,
            *self._maps, self._wheels, self.observe_body, self._z, self.rows[j + 1], self.obs,
        )  # fmt: skip

    def fusable(self, controller: Any, damper: Any) -> bool:
        """Whether :meth:`run_window` can run these (one stacked controller and damper
        for all cars): :func:`fused_pair`, on the native path."""
        return self.native and fused_pair(controller, damper)

    def run_window(
        self, controller: Any, damper: Any, *, first: int, every: int, check: int,
        limits: tuple[float, float], dt: float, q: np.ndarray, q_mid: np.ndarray,
        u_cmd: np.ndarray, logs: np.ndarray, rows: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        """:meth:`_MujocoBatch.run_window` on this plant
        (:func:`sim.batch.kernels.linear_window`): the road enters at the step ends
        ``q`` (``q_mid`` unused)."""
        law, damper_args, current = _fused_args(controller, damper, dt, self.n)
        stopped = np.zeros((self.n, 2), dtype=np.int64)
        before = np.zeros_like(self.obs)
        self._window_kernel(
            self._natives, self._group, *self._maps, self._wheels, self.observe_body, law,
            damper_args, (first, every, check, *limits), q, self.alive, u_cmd, current, rows,
            self.obs, logs, stopped, before,
        )  # fmt: skip
        return stopped, before

    def _advance_numpy(self, j: int, force: np.ndarray, start: np.ndarray, end: np.ndarray) -> None:
        """:meth:`advance` as one stacked product per vehicle (equal to rounding)."""
        z = self.z
        z[:, :_U] = self.rows[j, :, :_U]
        z[:, _U:_Q_K] = force
        z[:, _Q_K:_Q_K1] = start
        z[:, _Q_K1:] = end
        out, obs = self.rows[j + 1], self.obs
        for idx, _, step_t, obs_t in self.groups:
            y = z[idx] @ step_t  # [s', x'', T x', T xdot'], (n, 29)
            out[idx] = y[:, :_ROW]
            obs[idx] = y[:, :_ROW] @ obs_t
            obs[idx, _OBS["ext"]] = y[:, _ROW : _ROW + N_CORNERS]
            obs[idx, _OBS["ext_rate"]] = y[:, _ROW + N_CORNERS :]

    def warnings(self, i: int) -> str:
        return ""

    def warned(self) -> np.ndarray:
        """Never: (N,) False."""
        return np.zeros(self.n, dtype=bool)

    def tyre_forces(self, defl: np.ndarray) -> np.ndarray:
        """:meth:`LinearCar.element_forces`' tyre forces from the deflections ``q - x_wheel``
        the loop already holds, (m, N, 4), m -> N: the same arithmetic, without the
        generic path's copies of the window (5 % of a linear car-step at N = 1024)."""
        out = np.empty(defl.shape)
        for idx, car, _, _ in self.groups:
            out[:, idx] = linear_tyre_force(defl[:, idx], car._static_tyre, car.params)
        return out

    def signals(self, rows: int) -> dict[str, np.ndarray]:
        """Every car's first ``rows`` steps of :meth:`recorded`: (rows, N, ...) arrays."""
        r = self.rows[: rows + 1]  # (rows + 1, N, _ROW)
        if len(self.groups) == 1:  # one vehicle: x, xdot, xddot stay views of the record
            return self.groups[0][1].record_of(r)
        out = {k: np.empty((rows, self.n, w)) for k, w in (("x", 7), ("xdot", 7),
               ("xddot", 7), ("ext", 4), ("ext_rate", 4))}  # fmt: skip
        for idx, car, _, _ in self.groups:
            for name, value in car.record_of(r[:, idx]).items():
                out[name][:, idx] = value
        return out

    def recorded(self, i: int, rows: int) -> dict[str, np.ndarray]:
        """Car ``i``'s first ``rows`` steps, as :meth:`LinearCar.recorded`."""
        return self.cars[i].record_of(self.rows[: rows + 1, i])


def _make_plant(
    engine: str,
    plants: Sequence[tuple[VehicleParams, bool]],
    timestep: float,
    templates: dict,
    pool: dict,
) -> Any:
    """The batch plant of ``engine`` for (vehicle, passive damping kept) per car
    (``templates``, ``pool``: MuJoCo models and ``MjData`` shared between calls)."""
    if engine == "mujoco":
        return _MujocoBatch(plants, timestep, templates, pool)
    if engine == "linear":
        return _LinearBatch(plants, timestep)
    raise UserError(f"unknown engine {engine!r} for a batch (valid: {', '.join(ENGINES)})")
