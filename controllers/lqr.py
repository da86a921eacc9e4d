"""Ideal active LQR on the linear full car: the upper bound for any damper.

Designed on :class:`models.linear.FullCarLinear` (see ``docs/paper.md`` for
its matrices). The road heights under the four wheels are appended to the
state as a slow first-order process ``Q' = -eps Q + w`` (``w`` white noise):
``eps > 0`` keeps the augmented pair stabilisable (the road is uncontrollable
but stable) and puts the tyre deflections ``Q - x_wheel`` into the cost.

Cost (Bryson's rule, each signal divided by an acceptable magnitude)::

    J = integral of  sum_i (z_i''/a_ref)^2 + (d_i/d_ref)^2 + (delta_i/t_ref)^2 + (u_i/u_ref)^2

with ``z''`` the body-corner accelerations (heave, roll and pitch together),
``d`` the suspension extensions, ``delta`` the tyre deflections and ``u`` the
actuator forces. The accelerations depend on ``u`` directly, so the cost has a
cross term ``2 s' N u``; :func:`scipy.linalg.solve_continuous_are` takes it as
``s=N`` and the gain is ``K = R^-1 (B' P + N')``.

The controller is *active*: it asks for power freely. Through the ``clipped``
or ``mr`` damper modes it becomes a clipped-optimal semi-active law.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import numpy as np

from controllers.base import Observation
from models.conventions import N_COORDS, N_CORNERS, WHEEL_COORDS
from models.linear import FullCarLinear, body_corner_matrix
from models.params import VehicleParams
from models.schema import Schema, number


class LQRWeights(Schema):
    """Acceptable magnitudes of each cost signal (Bryson's rule); each positive.

    Attributes:
        acc_ref: body-corner acceleration, m/s^2.
        travel_ref: suspension extension, m.
        tyre_ref: tyre deflection, m.
        force_ref: actuator force, N.
        road_pole: ``eps`` of the road model ``Q' = -eps Q + w``, rad/s
            (1 rad/s: a road whose spectrum flattens below about 0.16 Hz).
    """

    schema_name: ClassVar[str] = "LQR weights"
    acc_ref: float = number(1.0, unit="m/s^2", gt=0.0)
    travel_ref: float = number(0.05, unit="m", gt=0.0)
    tyre_ref: float = number(0.01, unit="m", gt=0.0)
    force_ref: float = number(2000.0, unit="N", gt=0.0)
    road_pole: float = number(1.0, unit="rad/s", gt=0.0)


class LQROptions(Schema):
    """``[controller] name = "lqr"`` options: a ``[controller.weights]`` table."""

    schema_name: ClassVar[str] = "lqr options"
    weights: LQRWeights | None = None


@dataclasses.dataclass(frozen=True)
class LQRDesign:
    """Everything the design computed (augmented state ``s = [X; X'; Q]``, shape (18,)).

    Attributes:
        gain: state feedback ``u = -K s``, shape (4, 18).
        riccati: stabilising CARE solution ``P``, shape (18, 18).
        a: augmented state matrix, shape (18, 18).
        b: input matrix, shape (18, 4).
        g: road-noise input matrix (``w`` enters ``Q'``), shape (18, 4).
        q: state weight ``Cz' W Cz``, shape (18, 18).
        r: input weight ``R_u + Dz' W Dz``, shape (4, 4).
        n: cross weight ``Cz' W Dz``, shape (18, 4).
        cz: cost outputs (accelerations, extensions, tyre deflections) from the
            state, shape (12, 18).
        dz: cost outputs from the input, shape (12, 4).
        w: output weights, shape (12,).
    """

    gain: np.ndarray
    riccati: np.ndarray
    a: np.ndarray
    b: np.ndarray
    g: np.ndarray
    q: np.ndarray
    r: np.ndarray
    n: np.ndarray
    cz: np.ndarray
    dz: np.ndarray
    w: np.ndarray

    @property
    def closed_loop(self) -> np.ndarray:
        """``A - B K``, shape (18, 18)."""
        return self.a - self.b @ self.gain


def augmented_model(
    model: FullCarLinear, *, road_pole: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """State space of the car with the road heights as states.

    Args:
        model: the linear car.
        road_pole: ``eps`` in ``Q' = -eps Q + w``, rad/s.

    Returns:
        ``(A, B, G)`` of shapes (18, 18), (18, 4), (18, 4).
    """
    a, bu, bq = model.state_space
    n = a.shape[0]
    a_aug = np.zeros((n + N_CORNERS, n + N_CORNERS))
    a_aug[:n, :n] = a
    a_aug[:n, n:] = bq
    a_aug[n:, n:] = -road_pole * np.eye(N_CORNERS)
    b_aug = np.vstack((bu, np.zeros((N_CORNERS, N_CORNERS))))
    g_aug = np.vstack((np.zeros((n, N_CORNERS)), np.eye(N_CORNERS)))
    return a_aug, b_aug, g_aug


COST_ROWS: dict[str, slice] = {
    "acc": slice(0, N_CORNERS),
    "travel": slice(N_CORNERS, 2 * N_CORNERS),
    "tyre": slice(2 * N_CORNERS, 3 * N_CORNERS),
}
"""Rows of the cost signals ``z``: body-corner accelerations, extensions, tyre deflections."""
AUG_STATE: dict[str, slice] = {
    "x": slice(0, N_COORDS),
    "xdot": slice(N_COORDS, 2 * N_COORDS),
    "road": slice(2 * N_COORDS, 2 * N_COORDS + N_CORNERS),
}
"""Blocks of the augmented state ``s = [X; X'; Q]`` (shape (18,))."""


def cost_outputs(model: FullCarLinear) -> tuple[np.ndarray, np.ndarray]:
    """Cost signals ``z = Cz s + Dz u``: body-corner accelerations, extensions, tyre deflections.

    Returns:
        ``(Cz, Dz)`` of shapes (12, 18) and (12, 4).
    """
    a, bu, bq = model.state_space
    n = N_COORDS
    tb = body_corner_matrix(model.params)
    acc_rows = np.hstack((a[n:, :], bq[n:, :]))  # X'' from [X; X'; Q]
    acc, travel, tyre = (COST_ROWS[k] for k in ("acc", "travel", "tyre"))
    positions, road = AUG_STATE["x"], AUG_STATE["road"]
    cz = np.zeros((3 * N_CORNERS, 2 * n + N_CORNERS))
    cz[acc] = tb @ acc_rows
    cz[travel, positions] = model.T
    wheel_cols = np.arange(n)[WHEEL_COORDS]
    cz[tyre, wheel_cols] = -np.eye(N_CORNERS)
    cz[tyre, road] = np.eye(N_CORNERS)
    dz = np.zeros((3 * N_CORNERS, N_CORNERS))
    dz[acc] = tb @ bu[n:, :]
    return cz, dz


def design_lqr(model: FullCarLinear, weights: LQRWeights | None = None) -> LQRDesign:
    """Solve the LQR problem with cross terms on the augmented model.

    Args:
        model: the linear car.
        weights: Bryson magnitudes; default :class:`LQRWeights`.

    Returns:
        The design; ``A - B K`` is Hurwitz.

    Raises:
        np.linalg.LinAlgError: the Riccati equation has no stabilising solution.
    """
    weights = LQRWeights() if weights is None else weights
    a, b, g = augmented_model(model, road_pole=weights.road_pole)
    cz, dz = cost_outputs(model)
    w = np.concatenate(
        (
            np.full(N_CORNERS, weights.acc_ref**-2),
            np.full(N_CORNERS, weights.travel_ref**-2),
            np.full(N_CORNERS, weights.tyre_ref**-2),
        )
    )
    q = cz.T @ (w[:, None] * cz)
    r = dz.T @ (w[:, None] * dz) + weights.force_ref**-2 * np.eye(N_CORNERS)
    n = cz.T @ (w[:, None] * dz)
    import scipy.linalg  # here, not at import: most commands never design an LQR

    p = scipy.linalg.solve_continuous_are(a, b, q, r, s=n)
    k = np.linalg.solve(r, b.T @ p + n.T)
    return LQRDesign(gain=k, riccati=p, a=a, b=b, g=g, q=q, r=r, n=n, cz=cz, dz=dz, w=w)


class LQRController:
    """Ideal active full-state LQR (upper bound; Hrovat, "Survey of advanced
    suspension developments and related optimal control applications",
    Automatica 33(10):1781-1817, 1997, for the formulation).

    Uses ``obs.x``, ``obs.xdot`` and ``obs.road`` (full state and measured road).

    Args:
        params: the vehicle.
        weights: Bryson magnitudes (:class:`LQRWeights`).
    """

    name = "lqr"
    ignores_damper: ClassVar[bool] = True
    # Its gains are designed on the model with the passive damper c_s, so its force
    # is the force B U on top of it: in topology replace the damper adds the c_s d'
    # it removes (without it the designed loop has a pole at +2.0 1/s).
    adds_to_passive: ClassVar[bool] = True
    Options: ClassVar[type[Schema]] = LQROptions

    def __init__(self, params: VehicleParams, *, weights: LQRWeights | None = None) -> None:
        self.design = design_lqr(FullCarLinear(params), weights)
        k = self.design.gain
        self._kx = k[:, AUG_STATE["x"]].copy()
        self._kv = k[:, AUG_STATE["xdot"]].copy()
        self._kq = k[:, AUG_STATE["road"]].copy()

    def reset(self) -> None:
        """No internal state."""

    def command(self, obs: Observation) -> np.ndarray:
        """``u = -K [x; xdot; road]``, shape (4,), N."""
        return -(self._kx @ obs.x + self._kv @ obs.xdot + self._kq @ obs.road)


__all__ = [
    "LQRController",
    "LQRDesign",
    "LQRWeights",
    "augmented_model",
    "cost_outputs",
    "design_lqr",
]
