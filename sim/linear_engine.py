"""The linear plant ``M X'' + C X' + K X = B U + Kt Q``, discretised exactly.

Over each timestep the damper force is held (zero-order hold, as MuJoCo holds
``ctrl`` over a step) and the road is linear between its values at the step's
ends (first-order hold), so a piecewise-linear road is integrated without
error. The interface matches :class:`sim.mujoco_engine.MujocoCar`.
"""

from __future__ import annotations

import numpy as np

from controllers.base import Observation
from models.conventions import N_COORDS, STATE_POSITIONS, STATE_RATES, WHEEL_COORDS
from models.elements import linear_tyre_force
from models.linear import FullCarLinear, body_corner_matrix
from models.params import VehicleParams
from sim.road import RoadSamples


def discretise(
    a: np.ndarray, b: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact discretisation of ``s' = A s + B w`` with ``w`` linear over the step.

    ``s_{k+1} = Phi s_k + G0 w_k + G1 (w_{k+1} - w_k)``, from one matrix
    exponential of the block matrix ``[[A, B, 0], [0, 0, I/dt], [0, 0, 0]] dt``.

    Args:
        a: state matrix, shape (n, n).
        b: input matrix, shape (n, m).
        dt: timestep, s.

    Returns:
        ``(Phi, G0, G1)`` of shapes (n, n), (n, m), (n, m).
    """
    n, m = b.shape
    block = np.zeros((n + 2 * m, n + 2 * m))
    block[:n, :n] = a * dt
    block[:n, n : n + m] = b * dt
    block[n : n + m, n + m :] = np.eye(m)
    import scipy.linalg  # here, not at import: a command that needs no linear car never pays it

    e = scipy.linalg.expm(block)
    return e[:n, :n], e[:n, n : n + m], e[:n, n + m :]


class LinearCar:
    """The analytic model stepped exactly, with :class:`MujocoCar`'s accessors.

    Every nonlinear element of the vehicle (tyre lift-off, travel stops, tyre
    damping) is ignored: this is exactly the paper's model.

    Args:
        params: the vehicle.
        timestep: s.
        passive_damping: keep the passive damper ``c_s`` (topology
            ``parallel``); ``False`` removes it (``replace``).
    """

    row_slices = (STATE_POSITIONS, STATE_RATES, slice(2 * N_COORDS, 3 * N_COORDS))
    """Where X, X' and X'' lie in a record row ``[s_k, x''_(k-1)]``; a batch keeps such rows."""
    row_width = 3 * N_COORDS

    def __init__(
        self, params: VehicleParams, *, timestep: float = 0.001, passive_damping: bool = True
    ) -> None:
        self.params = params
        self.passive_damping = passive_damping
        self.linear = FullCarLinear(
            params if passive_damping else params.replace(c_front=0.0, c_rear=0.0)
        )
        self._static_tyre = self.linear.static_loads()[1]
        self._dt = float(timestep)
        a, bu, bq = self.linear.state_space
        phi, g0, g1 = discretise(a, np.hstack((bu, bq)), self._dt)
        gu = g0[:, :4]  # the force is held: only G0 applies to it
        gq0, gq1 = g0[:, 4:], g1[:, 4:]
        advance = np.hstack((phi, gu, gq0 - gq1, gq1))  # (14, 26): s_k+1 from [s; U; Q; Q+]
        rates_now = np.zeros((N_COORDS, advance.shape[1]))
        rates_now[:, STATE_RATES] = np.eye(N_COORDS)
        # The step-average acceleration (X'_k+1 - X'_k) / dt: what MuJoCo's RK4
        # leaves in qacc, so both plants record the same quantity (centred at
        # t_k + dt / 2), exact for this discretisation.
        accel = (advance[STATE_RATES] - rates_now) / self._dt
        t = self.linear.T
        # The step's product also gives what the controller reads, T X and T X' after
        # the step, (29, 26): one product a step instead of three (W's rows of the new
        # X and X' times T). Its first rows, [s'; X''], are a record row.
        self._step_ext_map = np.vstack(
            (advance, accel, t @ advance[STATE_POSITIONS], t @ advance[STATE_RATES])
        )
        self._tb = body_corner_matrix(params)
        self.reset()

    @property
    def timestep(self) -> float:
        """Timestep, s."""
        return self._dt

    def reset(self) -> None:
        """At rest in static equilibrium, road flat, forces zero."""
        self._s = np.zeros(14)
        self._force = np.zeros(4)
        self._road = np.zeros(4)
        self._road_next = np.zeros(4)
        self._acc = np.zeros(7)
        self._ext = np.zeros(4)
        self._ext_rate = np.zeros(4)

    def set_force(self, force: np.ndarray) -> None:
        """Damper forces held over the next step, shape (4,), N."""
        self._force = np.asarray(force, dtype=float)

    def step(self) -> None:
        """Advance one timestep exactly; keeps the step's average acceleration and the
        extensions and their rates after the step.

        One product: ``[s_k+1; X''; T X_k+1; T X'_k+1] = W [s_k; U; Q_k; Q_k+1]`` with
        ``s_k+1 = Phi s_k + G0 U + (G0 - G1) Q_k + G1 Q_k+1`` and
        ``X'' = (X'_k+1 - X'_k) / dt`` (the last two parts ``T`` times the first's
        rows, folded into ``W``: equal to ``T X`` to rounding).
        """
        out = self._step_ext_map.dot(
            np.concatenate((self._s, self._force, self._road, self._road_next))
        )
        self._s = out[:14]
        self._acc = out[14:21]
        self._ext = out[21:25]
        self._ext_rate = out[25:]

    def begin_record(self, n: int, road: RoadSamples) -> None:
        """Allocate a record of ``n`` steps, starting from the state now, over ``road``
        (this plant reads its step ends)."""
        self._road_ends = road.ends
        rows = np.empty((n + 1, self.row_width))  # row k: [s_k, x''_(k-1)]
        rows[0, self.row_slices[2]] = 0.0
        self._rows = rows
        self._rec_s, self._rec_acc = rows[:, : 2 * N_COORDS], rows[1:, self.row_slices[2]]
        self._rec_s[0] = self._s

    def advance(self, k: int, force: np.ndarray) -> None:
        """Step ``k`` of a recorded run: force held, road linear between the step's ends.

        Args:
            k: step index (``begin_record`` allocated room for it).
            force: damper forces, 4 values (an array, or the float path's list), N.
        """
        self._force = force
        self._road, self._road_next = self._road_ends[k], self._road_ends[k + 1]
        self.step()
        self._rec_s[k + 1] = self._s
        self._rec_acc[k] = self._acc

    def recorded(self) -> dict[str, np.ndarray]:
        """The record: ``x``, ``xdot``, ``xddot`` (n, 7), ``ext``, ``ext_rate`` (n, 4)."""
        return self.record_of(self._rows)

    def record_of(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        """A record from rows ``[s_k, x''_(k-1)]`` (:meth:`begin_record`'s layout, as
        :meth:`MujocoCar.record_of`; a batch keeps one such row per car and step).

        Args:
            rows: (n + 1, ..., 21): row ``k`` holds the state at step ``k`` and the
                acceleration of step ``k - 1``.

        Returns:
            ``x``, ``xdot``, ``xddot`` (n, ..., 7) and ``ext``, ``ext_rate`` (n, ..., 4)
            (the first three views of ``rows``).
        """
        pos, vel, acc = self.row_slices
        x, xdot, t = rows[:-1, ..., pos], rows[:-1, ..., vel], self.linear.T
        return {"x": x, "xdot": xdot, "xddot": rows[1:, ..., acc], "ext": x @ t.T,
                "ext_rate": xdot @ t.T}  # fmt: skip

    def observed_fields(self) -> dict[str, tuple[np.ndarray, slice]]:
        """Each observed field (:class:`Observation`'s arrays) as the matrix that gives it
        from a record row ``[X, X', X'']`` and the part of the row it multiplies: the
        maps of :meth:`observe` (``ext`` and ``ext_rate`` come out of the step's own
        product there, equal to these to rounding) for a batch to stack."""
        pos, vel, acc = self.row_slices
        eye, t = np.eye(N_COORDS), self.linear.T
        return {
            "ext": (t, pos),
            "ext_rate": (t, vel),
            "body_vel": (self._tb, vel),
            "wheel_vel": (eye[WHEEL_COORDS], vel),
            "body_acc": (self._tb, acc),
            "x": (eye, pos),
            "xdot": (eye, vel),
        }

    def element_forces(
        self, x: np.ndarray, xdot: np.ndarray, ext: np.ndarray, road: np.ndarray,
        road_rate: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        """The linear model's tyre forces ``F0 + k_t delta`` (may be negative) and no stops.

        Args:
            x, xdot: coordinates and rates, (N, 7).
            ext: suspension extensions, (N, 4), m.
            road: road heights, (N, 4), m.
            road_rate: their rates, (N, 4), m/s (unused: the linear tyre is undamped).

        Returns:
            ``(tyre_force, stop_force)``, each (N, 4), N; the stop force is zero.
        """
        defl = road - x[:, WHEEL_COORDS]
        return linear_tyre_force(defl, self._static_tyre, self.params), np.zeros_like(ext)

    def diverged(self) -> str:
        """Always ``""``: the exact discretisation has no instability of its own."""
        return ""

    def coords(self) -> np.ndarray:
        """X now, shape (7,)."""
        return self._s[STATE_POSITIONS].copy()

    def coord_rates(self) -> np.ndarray:
        """X' now, shape (7,)."""
        return self._s[STATE_RATES].copy()

    def coord_accels(self) -> np.ndarray:
        """X'' averaged over the last step, shape (7,)."""
        return self._acc.copy()

    def extension(self) -> np.ndarray:
        """``T X`` (from the last step's product, :meth:`step`), shape (4,), m."""
        return self._ext.copy()

    def extension_rate(self) -> np.ndarray:
        """``T X'`` (from the last step's product), shape (4,), m/s."""
        return self._ext_rate.copy()

    def observe_floats(self) -> list[float]:
        """:meth:`observe`'s fields :data:`controllers.base.FLOAT_FIELDS` now, one list of
        floats laid out as :data:`controllers.base.FLOAT_LAYOUT` (the same values bit
        for bit, tested): the runner's float path."""
        return self._ext.tolist() + self._ext_rate.tolist() + self._s[STATE_POSITIONS].tolist()

    def observe(self, t: float, road: np.ndarray) -> Observation:
        """What a controller sees now, as :meth:`MujocoCar.observe`.

        Args:
            t: time, s.
            road: road heights under the wheels, (4,), m.
        """
        x, xdot = self._s[STATE_POSITIONS].copy(), self._s[STATE_RATES].copy()
        tb = self._tb
        return Observation(
            t=t,
            ext=self._ext.copy(),
            ext_rate=self._ext_rate.copy(),
            body_vel=tb @ xdot,
            wheel_vel=xdot[WHEEL_COORDS].copy(),
            body_acc=tb @ self._acc,
            x=x,
            xdot=xdot,
            road=road,
        )
