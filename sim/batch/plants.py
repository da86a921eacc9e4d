"""The lockstep plants of a batch: N MuJoCo cars in one loop, N linear cars in one product."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np

from models.conventions import WHEEL_COORDS
from models.errors import UserError
from models.linear import body_corner_matrix
from models.params import VehicleParams
from sim.batch.stacked import _N_OBS, _OBS, _groups, _index
from sim.scenario import ENGINES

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
