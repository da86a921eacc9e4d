"""The lumped 7-DOF plant with the car's nonlinear elements, stepped like MuJoCo.

The same seven coordinates and matrices as the analytic model
(:class:`models.linear.FullCarLinear`), with the tyre stiffness replaced by
the lift-off law and the travel stops added (:mod:`models.elements`). It is
integrated the way the MuJoCo plant is: classical RK4 at the same timestep,
the damper force held over each step, the road held at the step's midpoint,
the tyre damping (if any) held over the step from the step's start. So the
two engines differ only in what MuJoCo does differently (exact 3-D chassis
geometry, the free body's rotation): the large-signal cross-validation
compares them (tests/test_physics_elements.py). The interface is
:class:`sim.linear_engine.LinearCar`'s.
"""

from __future__ import annotations

import numpy as np

from models.conventions import WHEEL_COORDS
from models.elements import held_tyre_damping, recorded_element_forces, stop_force
from models.params import VehicleParams
from sim.linear_engine import LinearCar
from sim.road import RoadSamples


class LumpedCar(LinearCar):
    """The nonlinear lumped full car.

    Args:
        params: the vehicle.
        timestep: s.
        passive_damping: keep the passive damper ``c_s`` (``parallel``) or not (``replace``).
    """

    def __init__(
        self, params: VehicleParams, *, timestep: float = 0.001, passive_damping: bool = True
    ) -> None:
        super().__init__(params, timestep=timestep, passive_damping=passive_damping)
        lin = self.linear
        m_inv = 1.0 / lin.mass_diag
        k_susp = lin.K.copy()
        k_susp[WHEEL_COORDS, WHEEL_COORDS] -= np.diag(params.k_tyres)  # the tyres are nonlinear
        self._acc_lin = -m_inv[:, None] * np.hstack((k_susp, lin.C))  # (7, 14)
        self._minv_b = m_inv[:, None] * lin.B  # (7, 4)
        self._minv_wheel = m_inv[WHEEL_COORDS]
        self._t = lin.T
        self._kt = params.k_tyre
        # Below these extensions' magnitudes no stop acts: skip the staged law.
        self._bump_at = -params.bump_travel if params.bump_stop_rate > 0 else -np.inf
        self._rebound_at = params.rebound_travel if params.rebound_stop_rate > 0 else np.inf
        self._mid = np.zeros(4)
        self._start = np.zeros(4)
        self._end = np.zeros(4)

    def _accel(self, s: np.ndarray, force: np.ndarray, wheel_force: np.ndarray) -> np.ndarray:
        """``X''`` at state ``s`` (14,), damper force (4,) and held tyre force terms (4,)."""
        acc = self._acc_lin.dot(s)
        d = self._t.dot(s[:7])
        if d.min() < self._bump_at or d.max() > self._rebound_at:
            force = force + stop_force(d, self.params)
        acc += self._minv_b.dot(force)
        spring = self._static_tyre + self._kt * (self._mid - s[WHEEL_COORDS])
        acc[WHEEL_COORDS] += self._minv_wheel * (np.maximum(spring, 0.0) + wheel_force)
        return acc

    def step(self) -> None:
        """One classical RK4 step; keeps the step-average acceleration (as MuJoCo's RK4)
        and the extensions and their rates after the step."""
        s, dt, u = self._s, self._dt, self._force
        # The static tyre load is balanced by gravity and the spring preload:
        # in deviation coordinates the tyre adds max(spring, 0) - F0.
        held = -self._static_tyre
        if self.params.c_tyre:
            held = held + held_tyre_damping(
                self.params.c_tyre, self._static_tyre, self._kt, s[WHEEL_COORDS],
                s[7:][WHEEL_COORDS], self._start, self._mid, self._end, dt,
            )  # fmt: skip
        v1 = s[7:]
        a1 = self._accel(s, u, held)
        s2 = s + 0.5 * dt * np.concatenate((v1, a1))
        v2 = s2[7:]
        a2 = self._accel(s2, u, held)
        s3 = s + 0.5 * dt * np.concatenate((v2, a2))
        v3 = s3[7:]
        a3 = self._accel(s3, u, held)
        s4 = s + dt * np.concatenate((v3, a3))
        v4 = s4[7:]
        a4 = self._accel(s4, u, held)
        new = s + dt / 6.0 * np.concatenate((v1 + 2 * v2 + 2 * v3 + v4, a1 + 2 * a2 + 2 * a3 + a4))
        self._acc = (new[7:] - s[7:]) / dt
        self._s = new
        # What the controller reads next (LinearCar's step keeps them from its product).
        self._ext = self._t.dot(new[:7])
        self._ext_rate = self._t.dot(new[7:])

    def begin_record(self, n: int, road: RoadSamples) -> None:
        """Allocate a record of ``n`` steps over ``road`` (this plant reads its step
        midpoints, and its ends for the tyre damping's road rate)."""
        super().begin_record(n, road)
        self._road_mid = road.mid

    def advance(self, k: int, force: np.ndarray) -> None:
        """Step ``k`` of a recorded run: force held, road held at its midpoint.

        Args:
            k: step index (``begin_record`` allocated room for it).
            force: damper forces, (4,), N.
        """
        self._force = force
        self._start, self._mid, self._end = (
            self._road_ends[k], self._road_mid[k], self._road_ends[k + 1]
        )  # fmt: skip
        self.step()
        self._rec_s[k + 1] = self._s
        self._rec_acc[k] = self._acc

    def element_forces(
        self, x: np.ndarray, xdot: np.ndarray, ext: np.ndarray, road: np.ndarray,
        road_rate: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        """Total tyre forces (lift-off) and stop forces of a record, each (N, 4), N."""
        return recorded_element_forces(
            x, xdot, ext, road, road_rate, self._static_tyre, self.params
        )

    def diverged(self) -> str:
        """``""`` unless the state is not finite (the runner checks runaways)."""
        return "" if np.isfinite(self._s).all() else "the lumped state became NaN"
