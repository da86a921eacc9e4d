"""The MuJoCo plant: model set-up, named index arrays, state in paper coordinates.

This module is the only code that calls ``mj_step`` (:meth:`MujocoCar.advance`
for the runner, :meth:`MujocoCar.step` for tests and settling). State is read by name
once, at set-up, into index arrays; the hot loop uses those arrays.
"""

from __future__ import annotations

import mujoco
import numpy as np

from controllers.base import (
    FLOAT_FIELDS,
    OBSERVATION_LAYOUT,
    Observation,
    observation_from_packed,
)
from models.conventions import WHEEL_COORDS, Coord, FreeQpos
from models.elements import held_tyre_damping, recorded_element_forces
from models.linear import (
    FullCarLinear,
    Mode,
    body_corner_matrix,
    extension_matrix,
    modes_from_state_matrix,
)
from models.mjcf import NAMES, build_spec
from models.params import VehicleParams
from sim.road import RoadSamples

# Free-joint degrees of freedom in MuJoCo's tangent space: linear x y z, angular x y z.
_DOF_Z, _DOF_RX, _DOF_RY = 2, 3, 4
POS_VEL = int(mujoco.mjtState.mjSTATE_QPOS | mujoco.mjtState.mjSTATE_QVEL)
"""``mj_getState`` spec of a record row's first part: qpos then qvel."""
UNSTABLE_WARNINGS = tuple(
    int(kind)
    for kind in (
        mujoco.mjtWarning.mjWARN_BADQACC,
        mujoco.mjtWarning.mjWARN_BADQVEL,
        mujoco.mjtWarning.mjWARN_BADQPOS,
        mujoco.mjtWarning.mjWARN_BADCTRL,
    )
)
"""The MuJoCo warnings that mean the simulation went unstable (``MjData.warning`` slots)."""


def unstable_stats(data: mujoco.MjData) -> list:
    """Live views of ``data``'s counters of :data:`UNSTABLE_WARNINGS`."""
    return [data.warning[kind] for kind in UNSTABLE_WARNINGS]


def unstable_message(stats: list) -> str:
    """A description of the warnings counted in ``stats`` (:func:`unstable_stats`), or ``""``."""
    if any(stat.number for stat in stats):
        return "MuJoCo reported unstable accelerations"
    return ""


def _quiet_warning(message: str) -> None:
    """MuJoCo's warnings are counted in ``MjData.warning`` and reported by the runner
    as one line; the default handler would also print them to stderr."""


_WARNING_HOOK_SET = False


def quiet_mujoco_warnings() -> None:
    """Route MuJoCo's warnings to :func:`_quiet_warning` (process-wide; set once).

    Called when a plant is built, not on import: importing this module changes
    no global state.
    """
    global _WARNING_HOOK_SET
    if not _WARNING_HOOK_SET:
        mujoco.set_mju_user_warning(_quiet_warning)
        _WARNING_HOOK_SET = True


def _as_slice(indices: np.ndarray) -> slice:
    """The slice equal to a run of consecutive indices (raises if they are not)."""
    start = int(indices[0])
    if not np.array_equal(indices, np.arange(start, start + len(indices))):
        raise ValueError(f"indices {indices} are not consecutive")
    return slice(start, start + len(indices))


class MujocoCar:
    """A compiled full car with accessors in the paper's coordinates.

    The wheel heights are joint coordinates and the suspension extensions
    use the exact corner geometry; the chassis angle rates are MuJoCo's
    body-frame angular velocity, equal to the roll and pitch rates to first
    order in the angles (the 7-DOF model is itself small-angle).

    Args:
        params: the vehicle.
        timestep: physics timestep, s.
        preload: see :func:`models.mjcf.build_spec`.
        integrator: MuJoCo integrator name.
        passive_damping: keep the passive damper ``c_s`` (topology
            ``parallel``); ``False`` removes it (``replace``).
    """

    def __init__(
        self,
        params: VehicleParams,
        *,
        timestep: float = 0.001,
        preload: bool = True,
        integrator: str = "RK4",
        passive_damping: bool = True,
    ) -> None:
        quiet_mujoco_warnings()
        self.params = params
        self.passive_damping = passive_damping
        self.model = build_spec(
            params,
            timestep=timestep,
            preload=preload,
            integrator=integrator,
            passive_damping=passive_damping,
        ).compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        joint_ids = [m.joint(name).id for name in NAMES.joints]
        free = m.joint(NAMES.free_joint)
        self._free_qpos = int(free.qposadr[0])
        self._free_dof = int(free.dofadr[0])
        self.wheel_qpos = np.array([m.jnt_qposadr[j] for j in joint_ids])
        self.wheel_dof = np.array([m.jnt_dofadr[j] for j in joint_ids])
        self.road_mocap = np.array([m.body_mocapid[m.body(name).id] for name in NAMES.roads])
        self.actuator = np.array([m.actuator(name).id for name in NAMES.actuators])
        # The tangent-space DOFs that are the seven coordinates, in their order
        # (first order in the angles: MuJoCo's angular velocity is in the body frame).
        self.coord_dofs = np.concatenate(
            (self._free_dof + np.array([_DOF_Z, _DOF_RX, _DOF_RY]), self.wheel_dof)
        )
        self._ext = extension_matrix(params)
        # Hot-path views: the wheel joints are consecutive in qpos and qvel.
        self._wheel_slice = _as_slice(self.wheel_qpos)
        self._wheel_dof_slice = _as_slice(self.wheel_dof)
        self._qpos, self._qvel = self.data.qpos, self.data.qvel
        self._qacc = self.data.qacc
        self._warning_stats = unstable_stats(self.data)
        self._road_slice = _as_slice(self.road_mocap)
        self._mocap_z = self.data.mocap_pos[:, 2]
        self._ctrl = self.data.ctrl
        self._build_observe_map()
        self._actuator_slice = _as_slice(self.actuator)
        self._tyre_damper_slice = _as_slice(
            np.array([m.actuator(name).id for name in NAMES.tyre_dampers])
        )
        self._static_tyre = FullCarLinear(params).static_loads()[1]
        self._c_tyre = params.c_tyre
        self._road_base = self.data.mocap_pos[self.road_mocap, 2].copy()
        self._flat_base = not self._road_base.any()  # pads at z = 0: heights are mocap z
        self._design_qpos = self.data.qpos.copy()
        self.reset()

    @property
    def timestep(self) -> float:
        """Physics timestep, s."""
        return float(self.model.opt.timestep)

    def reset(self) -> None:
        """Back to the design pose at rest, road flat, forces zero."""
        self.reset_data(self.data)
        self._row = None

    def reset_data(self, data: mujoco.MjData) -> None:
        """:meth:`reset` on ``data``, any ``MjData`` of this model (a batch keeps one a car)."""
        mujoco.mj_resetData(self.model, data)
        data.qpos[:] = self._design_qpos
        data.mocap_pos[self.road_mocap, 2] = self._road_base
        mujoco.mj_forward(self.model, data)

    def set_road(self, heights: np.ndarray) -> None:
        """Road heights under the wheels, shape (4,), m (corner order)."""
        self._mocap_z[self._road_slice] = heights if self._flat_base else heights + self._road_base

    def set_force(self, force: np.ndarray) -> None:
        """Damper forces, shape (4,), N; positive pushes body up, wheel down."""
        self._ctrl[self._actuator_slice] = force

    def step(self) -> None:
        """Advance one timestep, unrecorded (the runner uses :meth:`advance`)."""
        mujoco.mj_step(self.model, self.data)
        self._row = None  # observe the state itself, not a record row

    def begin_record(self, n: int, road: RoadSamples) -> None:
        """Allocate a record of ``n`` steps, starting from the state now, over ``road``
        (this plant reads its midpoints, and its ends for the tyre damping's road rate).

        Row ``k`` of the record is ``[qpos_k, qvel_k, qacc_(k-1), 1]``: the
        vector :meth:`observe` multiplies, so a recorded run observes its last
        row without copying the state again.
        """
        self._road_mid, self._road_ends = road.mid, road.ends
        rows = np.empty((n + 1, self.row_width))
        rows[:, -1] = 1.0
        # Column blocks of the record, each filled by one row assignment a step.
        self._rec_blocks = tuple(rows[:, part] for part in self.row_slices)
        rec_qpos, rec_qvel, rec_qacc = self._rec_blocks
        rec_qpos[0], rec_qvel[0], rec_qacc[0] = self._qpos, self._qvel, self._qacc
        self._rows = rows
        self._row = rows[0]

    def advance(self, k: int, force: np.ndarray) -> None:
        """Step ``k`` of a recorded run: apply ``force``, drive the road, step, record.

        A mocap road is constant over a step, so it is held at its midpoint
        value (``begin_record``'s ``road.mid[k]``: the midpoint rule, second
        order in the timestep; the start value would lag half a step: 8 % NRMSE
        on tyre deflection at 1 ms instead of 1e-4).

        Args:
            k: step index (``begin_record`` allocated room for it).
            force: damper forces held over the step, (4,), N.
        """
        mid = self._road_mid[k]
        self._ctrl[self._actuator_slice] = force
        self._mocap_z[self._road_slice] = mid if self._flat_base else mid + self._road_base
        if self._c_tyre:
            self._ctrl[self._tyre_damper_slice] = self.tyre_damping(
                self._qpos[self._wheel_slice],
                self._qvel[self._wheel_dof_slice],
                self._road_ends[k],
                mid,
                self._road_ends[k + 1],
            )
        mujoco.mj_step(self.model, self.data)
        # Three row assignments: 0.2 us less than mj_getState into a sliced row.
        rec_qpos, rec_qvel, rec_qacc = self._rec_blocks
        rec_qpos[k + 1] = self._qpos
        rec_qvel[k + 1] = self._qvel
        rec_qacc[k + 1] = self._qacc
        self._row = self._rows[k + 1]

    def tyre_damping(
        self,
        wheel: np.ndarray,
        wheel_vel: np.ndarray,
        start: np.ndarray,
        mid: np.ndarray,
        end: np.ndarray,
    ) -> np.ndarray:
        """Tyre damping force held over a step, (4,), N (up on the wheel).

        ``c_tyre`` times the compression rate (road rate over the step minus the
        wheel velocity), clipped so that the total tyre force, spring at the
        step's road ``mid`` plus damping, is never negative, and zero while the
        wheel is off the road (docs/paper.md, "Tyre lift-off"). A mocap road
        has no velocity in MuJoCo, hence the rate from the step's road values.
        """
        return held_tyre_damping(
            self._c_tyre, self._static_tyre, self.params.k_tyre, wheel, wheel_vel, start, mid, end,
            self.timestep,
        )  # fmt: skip

    def element_forces(
        self, x: np.ndarray, xdot: np.ndarray, ext: np.ndarray, road: np.ndarray,
        road_rate: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        """Total tyre forces (lift-off) and stop forces of a record, each (N, 4), N."""
        return recorded_element_forces(
            x, xdot, ext, road, road_rate, self._static_tyre, self.params
        )

    def recorded(self) -> dict[str, np.ndarray]:
        """The record in the paper's coordinates, one row per step start.

        Returns:
            ``x``, ``xdot``, ``xddot`` (n, 7) and ``ext``, ``ext_rate`` (n, 4).
        """
        return self.record_of(self._rows)

    def record_of(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        """A record in the paper's coordinates from rows ``[qpos, qvel, qacc, 1]``
        (:meth:`begin_record`'s layout; a batch keeps one such row per car and step).

        Args:
            rows: (n + 1, ..., width): row ``k`` holds the state at step ``k`` and
                the acceleration of step ``k - 1``.

        Returns:
            ``x``, ``xdot``, ``xddot`` (n, ..., 7) and ``ext``, ``ext_rate`` (n, ..., 4).
        """
        pos, vel, acc = self.row_slices
        qpos = rows[:-1, ..., pos]
        xdot = rows[:-1, ..., vel][..., self.coord_dofs]
        return {
            "x": self.coords_from_qpos(qpos),
            "xdot": xdot,
            "xddot": rows[1:, ..., acc][..., self.coord_dofs],
            "ext": self.extension_from_qpos(qpos),
            "ext_rate": xdot @ self._ext.T,
        }

    def diverged(self) -> str:
        """A description of MuJoCo's instability warnings so far, or ``""``."""
        return unstable_message(self._warning_stats)

    def coords_from_qpos(self, qpos: np.ndarray) -> np.ndarray:
        """Generalised coordinates from MuJoCo positions.

        Args:
            qpos: shape (nq,) or (N, nq).

        Returns:
            X, shape (7,) or (N, 7): heave, roll and pitch exactly from the
            chassis pose (roll about the body's forward axis, pitch nose down),
            wheel heights from their joints.
        """
        q = np.asarray(qpos)
        f = self._free_qpos
        w, x, y, z = (q[..., f + i] for i in (FreeQpos.QW, FreeQpos.QX, FreeQpos.QY, FreeQpos.QZ))
        r20 = 2.0 * (x * z - w * y)
        r21 = 2.0 * (y * z + w * x)
        r22 = 1.0 - 2.0 * (x * x + y * y)
        out = np.empty((*q.shape[:-1], 7))
        out[..., Coord.HEAVE] = q[..., f + FreeQpos.Z] - self.params.ride_height
        out[..., Coord.ROLL] = np.arctan2(r21, r22)
        out[..., Coord.PITCH] = -np.arcsin(np.clip(r20, -1.0, 1.0))
        out[..., WHEEL_COORDS] = q[..., self.wheel_qpos]
        return out

    def extension_from_qpos(self, qpos: np.ndarray) -> np.ndarray:
        """Suspension extensions ``z_corner - x_wheel`` with the exact corner geometry.

        Args:
            qpos: shape (nq,) or (N, nq).

        Returns:
            Shape (4,) or (N, 4), m.
        """
        q = np.asarray(qpos)
        f = self._free_qpos
        w, x, y, z = (
            q[..., f + i, None] for i in (FreeQpos.QW, FreeQpos.QX, FreeQpos.QY, FreeQpos.QZ)
        )
        r20 = 2.0 * (x * z - w * y)
        r21 = 2.0 * (y * z + w * x)
        z_corner = (
            q[..., f + FreeQpos.Z, None] + r20 * self.params.corner_x + r21 * self.params.corner_y
        )
        return z_corner - self.params.ride_height - q[..., self.wheel_qpos]

    def coords(self) -> np.ndarray:
        """Generalised coordinates X now, shape (7,)."""
        return self.coords_from_qpos(self.data.qpos)

    def observe(self, t: float, road: np.ndarray) -> Observation:
        """What a controller sees now: one matrix product over ``[qpos, qvel, qacc, 1]``.

        Every field is linear in MuJoCo's state to first order in the chassis
        angles (roll and pitch are twice the quaternion's x and y parts), like
        the 7-DOF model itself; against the exact accessors (:meth:`coords`,
        :meth:`extension`, ...) the difference is third order, 1e-9 m at
        1e-3 rad (tested). One product instead of a few dozen small numpy
        calls: this runs every control step.

        Args:
            t: time, s.
            road: road heights under the wheels, (4,), m.

        Returns:
            The :class:`controllers.base.Observation`; ``body_acc`` is from
            the acceleration of the last step.
        """
        buf = self._row  # the record's last row, or the state copied now
        if buf is None:
            buf = self._state_now()
        a = self._obs_map.dot(buf)  # .dot: half the call overhead of @ on this size
        return observation_from_packed(t, a, road)

    def observe_floats(self) -> list[float]:
        """:meth:`observe`'s fields :data:`controllers.base.FLOAT_FIELDS` now, as one list
        of floats laid out as :data:`controllers.base.FLOAT_LAYOUT`: the same
        products (its map's rows), so the same values bit for bit (tested). The
        runner's float path reads them (``sim.runner``)."""
        buf = self._row
        if buf is None:
            buf = self._state_now()
        return self._float_map.dot(buf).tolist()

    def _state_now(self) -> np.ndarray:
        """``[qpos, qvel, qacc, 1]`` copied from the state now (outside a recorded run)."""
        buf, (pos, vel, acc) = self._obs_state, self.row_slices
        buf[pos], buf[vel], buf[acc] = self._qpos, self._qvel, self._qacc
        return buf

    def _build_observe_map(self) -> None:
        """The matrix behind :meth:`observe`: rows ext, ext rate, body-corner velocity,
        wheel velocity, body-corner acceleration (4 each), X, X' (7 each)."""
        m, p = self.model, self.params
        nq, nv = m.nq, m.nv
        f = self._free_qpos
        one = nq + 2 * nv  # the constant-1 column
        x_map = np.zeros((7, nq + 2 * nv + 1))
        x_map[Coord.HEAVE, f + FreeQpos.Z], x_map[Coord.HEAVE, one] = 1.0, -p.ride_height
        x_map[Coord.ROLL, f + FreeQpos.QX] = 2.0  # roll ~ 2 q_x
        x_map[Coord.PITCH, f + FreeQpos.QY] = 2.0  # pitch ~ 2 q_y
        x_map[3:, self.wheel_qpos] = np.eye(4)
        rate_map = np.zeros_like(x_map)  # X' from qvel
        rate_map[:, nq + self.coord_dofs] = np.eye(7)
        acc_map = np.zeros_like(x_map)  # X'' from qacc
        acc_map[:, nq + nv + self.coord_dofs] = np.eye(7)
        tb = body_corner_matrix(p)
        g = np.vstack(
            (
                self._ext @ x_map,
                self._ext @ rate_map,
                tb @ rate_map,
                rate_map[WHEEL_COORDS],
                tb @ acc_map,
                x_map,
                rate_map,
            )
        )
        self._obs_map = g
        self._float_map = np.vstack([g[OBSERVATION_LAYOUT[name]] for name in FLOAT_FIELDS])
        # Where qpos, qvel and qacc lie in a record row [qpos, qvel, qacc, 1] (the
        # vector the map multiplies), and its width; the batch keeps such rows too.
        self.row_slices = (slice(0, nq), slice(nq, nq + nv), slice(nq + nv, one))
        self.row_width = one + 1
        self._obs_state = np.zeros(self.row_width)
        self._obs_state[-1] = 1.0
        self._row: np.ndarray | None = None

    def coord_rates(self) -> np.ndarray:
        """Rates X' now, shape (7,) (angle rates first order in the angles)."""
        return self.data.qvel[self.coord_dofs]

    def coord_accels(self) -> np.ndarray:
        """Accelerations X'' of the last step, shape (7,).

        With RK4, ``qacc`` after ``mj_step`` is the step average
        ``(v_k+1 - v_k) / dt`` (centred at ``t_k + dt / 2``), not the value at
        the step's start.
        """
        return self.data.qacc[self.coord_dofs]

    def extension(self) -> np.ndarray:
        """Suspension extensions now (exact geometry), shape (4,), m."""
        return self.extension_from_qpos(self.data.qpos)

    def extension_rate(self) -> np.ndarray:
        """Suspension extension rates ``T X'``, shape (4,), m/s."""
        return self._ext @ self.data.qvel[self.coord_dofs]

    def horizontal_drift(self) -> tuple[np.ndarray, float]:
        """Chassis horizontal displacement (x, y) from design, m, and yaw, rad."""
        qpos = self.data.qpos
        w, x, y, z = qpos[self._free_qpos + 3 : self._free_qpos + 7]
        yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        return qpos[self._free_qpos : self._free_qpos + 2].copy(), float(yaw)

    def _transition(self, eps: float) -> tuple[np.ndarray, np.ndarray]:
        """Finite-differenced transition matrix and the indices of the vertical DOFs."""
        m, d = self.model, self.data
        if m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4:
            raise ValueError("linearisation needs the Euler or implicit integrator, not RK4")
        nv = m.nv
        a_full = np.zeros((2 * nv, 2 * nv))
        mujoco.mjd_transitionFD(m, d, eps, True, a_full, None, None, None)
        keep = np.concatenate((self.coord_dofs, nv + self.coord_dofs))
        return a_full, keep

    def linearize(self, *, eps: float = 1e-6) -> np.ndarray:
        """Continuous-time state matrix about the current state, paper coordinates.

        Uses ``mjd_transitionFD`` on the full tangent space, keeps the seven
        vertical coordinates (heave, roll, pitch, wheel hops), converts the
        discrete transition to continuous time with a matrix logarithm.

        Args:
            eps: finite-difference step.

        Returns:
            ``A`` of shape (14, 14) for the state ``[X; X']``.

        Raises:
            ValueError: the model uses the RK4 integrator.
        """
        a_full, keep = self._transition(eps)
        a_discrete = a_full[np.ix_(keep, keep)]
        import scipy.linalg  # here, not at import: only this check needs it

        return np.real(scipy.linalg.logm(a_discrete)) / self.model.opt.timestep

    def coupling_to_horizontal(self, *, eps: float = 1e-6) -> float:
        """Largest transition-matrix entry between the 7 vertical DOFs and x, y, yaw."""
        a_full, keep = self._transition(eps)
        other = np.setdiff1d(np.arange(a_full.shape[0]), keep)
        return float(
            max(
                np.abs(a_full[np.ix_(keep, other)]).max(), np.abs(a_full[np.ix_(other, keep)]).max()
            )
        )


def mujoco_modes(params: VehicleParams, *, timestep: float = 1e-4) -> list[Mode]:
    """The seven vertical modes of the MuJoCo model, linearised at equilibrium.

    Args:
        params: the vehicle.
        timestep: timestep of the linearisation, s. The discrete-to-continuous
            map is exact, but the Euler transition itself differs from the
            continuous flow by O(timestep); at 1e-4 s the frequencies and
            damping ratios of the paper's car move by under 6e-4 (relative).

    Returns:
        Seven modes sorted by frequency (see :class:`models.linear.Mode`).
    """
    # mjd_transitionFD does not differentiate RK4; the Euler transition at a
    # small timestep is as close to the continuous flow as the docstring says.
    car = MujocoCar(params, timestep=timestep, integrator="Euler")
    a = car.linearize()
    return modes_from_state_matrix(a, FullCarLinear(params).mass_diag)
