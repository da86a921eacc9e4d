"""The MuJoCo plant: model set-up, named index arrays, state in paper coordinates.

This module and :mod:`sim.runner` are the only code that advances MuJoCo time
(:meth:`MujocoCar.step` is the one call of ``mj_step``). State is read by name
once, at set-up, into index arrays; the hot loop uses those arrays.
"""

from __future__ import annotations

import mujoco
import numpy as np
import scipy.linalg

from models.conventions import WHEEL_COORDS
from models.linear import Mode, extension_matrix, modes_from_state_matrix
from models.mjcf import NAMES, build_mjcf
from models.params import VehicleParams

# Free-joint degrees of freedom in MuJoCo's tangent space: linear x y z, angular x y z.
_DOF_Z, _DOF_RX, _DOF_RY = 2, 3, 4


class MujocoCar:
    """A compiled full car with accessors in the paper's coordinates.

    The wheel heights are joint coordinates and the suspension extensions
    use the exact corner geometry; the chassis angle rates are MuJoCo's
    body-frame angular velocity, equal to the roll and pitch rates to first
    order in the angles (the 7-DOF model is itself small-angle).

    Args:
        params: the vehicle.
        timestep: physics timestep, s.
        preload: see :func:`models.mjcf.build_mjcf`.
        integrator: MuJoCo integrator name.
    """

    def __init__(
        self,
        params: VehicleParams,
        *,
        timestep: float = 0.001,
        preload: bool = True,
        integrator: str = "RK4",
    ) -> None:
        self.params = params
        self.model = mujoco.MjModel.from_xml_string(
            build_mjcf(params, timestep=timestep, preload=preload, integrator=integrator)
        )
        self.data = mujoco.MjData(self.model)
        m = self.model
        joint_ids = [m.joint(name).id for name in NAMES.joints]
        free = m.joint(NAMES.free_joint)
        self._free_qpos = int(free.qposadr[0])
        self._free_dof = int(free.dofadr[0])
        self.wheel_qpos = np.array([m.jnt_qposadr[j] for j in joint_ids])
        self.wheel_dof = np.array([m.jnt_dofadr[j] for j in joint_ids])
        self.wheel_body = np.array([m.body(name).id for name in NAMES.wheels])
        self.chassis_body = m.body(NAMES.chassis).id
        self.road_mocap = np.array([m.body_mocapid[m.body(name).id] for name in NAMES.roads])
        self.actuator = np.array([m.actuator(name).id for name in NAMES.actuators])
        # The tangent-space DOFs that are the seven coordinates, in their order
        # (first order in the angles: MuJoCo's angular velocity is in the body frame).
        self.coord_dofs = np.concatenate(
            (self._free_dof + np.array([_DOF_Z, _DOF_RX, _DOF_RY]), self.wheel_dof)
        )
        self._ext = extension_matrix(params)
        self._road_base = self.data.mocap_pos[self.road_mocap, 2].copy()
        self._design_qpos = self.data.qpos.copy()
        self.reset()

    @property
    def timestep(self) -> float:
        """Physics timestep, s."""
        return float(self.model.opt.timestep)

    def reset(self) -> None:
        """Back to the design pose at rest, road flat, forces zero."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = self._design_qpos
        self.data.mocap_pos[self.road_mocap, 2] = self._road_base
        mujoco.mj_forward(self.model, self.data)

    def set_road(self, heights: np.ndarray) -> None:
        """Road heights under the wheels, shape (4,), m (corner order)."""
        self.data.mocap_pos[self.road_mocap, 2] = self._road_base + heights

    def set_force(self, force: np.ndarray) -> None:
        """Damper forces, shape (4,), N; positive pushes body up, wheel down."""
        self.data.ctrl[self.actuator] = force

    def step(self) -> None:
        """Advance one timestep (the only ``mj_step`` in the project)."""
        mujoco.mj_step(self.model, self.data)

    def _chassis_rotation_row(self) -> tuple[float, float, float]:
        """Third row of the chassis rotation matrix from ``qpos`` (world z of body axes)."""
        w, x, y, z = self.data.qpos[self._free_qpos + 3 : self._free_qpos + 7]
        return 2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)

    def coords(self) -> np.ndarray:
        """Generalised coordinates X (heave, roll, pitch, wheel heights), shape (7,).

        Computed from ``qpos`` (``xpos`` and ``xmat`` lag a step behind after
        ``mj_step``, which integrates after computing kinematics).
        """
        qpos = self.data.qpos
        r20, r21, r22 = self._chassis_rotation_row()
        z = qpos[self._free_qpos + 2]
        x = np.empty(7)
        x[0] = z - self.params.ride_height
        x[1] = np.arctan2(r21, r22)  # roll: left side up
        x[2] = -np.arcsin(r20)  # pitch: nose down
        x[WHEEL_COORDS] = qpos[self.wheel_qpos]
        return x

    def coord_rates(self) -> np.ndarray:
        """Rates of the coordinates X', shape (7,) (first order in the angles)."""
        return self.data.qvel[self.coord_dofs]

    def coord_accels(self) -> np.ndarray:
        """Accelerations X'' of the last step, shape (7,) (first order in the angles)."""
        return self.data.qacc[self.coord_dofs]

    def extension(self) -> np.ndarray:
        """Suspension extensions ``z_corner - x_wheel`` (exact geometry), shape (4,), m."""
        qpos = self.data.qpos
        r20, r21, _ = self._chassis_rotation_row()
        z_corner = (
            qpos[self._free_qpos + 2] + r20 * self.params.corner_x + r21 * self.params.corner_y
        )
        return z_corner - self.params.ride_height - qpos[self.wheel_qpos]

    def extension_rate(self) -> np.ndarray:
        """Suspension extension rates ``T X'``, shape (4,), m/s (first order in the angles)."""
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
    mass = np.concatenate(([params.m_body, params.i_roll, params.i_pitch], params.wheel_mass))
    return modes_from_state_matrix(a, mass)
