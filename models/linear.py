"""The analytic 7-DOF linear model ``M X'' + C X' + K X = B U + Kt Q``.

See ``docs/paper.md`` (the errata). The matrices follow it: with ``T`` the
4x7 map from coordinates to suspension extensions (row i ``[1, y_i, p_i, -e_i]``),
``K = T' diag(k_s) T + diag(0, 0, 0, k_t I4)``, ``C = T' diag(c_s) T``,
``B = T'`` and ``Kt = [0; k_t I4]``. Coordinates are deviations from static
equilibrium, so gravity appears only in :meth:`FullCarLinear.static_deflection`.
"""

from __future__ import annotations

import dataclasses
from functools import cached_property

import numpy as np

from models.conventions import (
    BODY_COORDS,
    CORNERS,
    IS_FRONT,
    IS_LEFT,
    N_COORDS,
    WHEEL_COORDS,
    Coord,
)
from models.params import VehicleParams


def extension_matrix(params: VehicleParams) -> np.ndarray:
    """The map ``T`` from coordinates to suspension extensions, ``d = T X``.

    Returns:
        Array of shape (4, 7); row i is ``[1, y_i, p_i, -e_i]``.
    """
    t = np.zeros((4, N_COORDS))
    t[:, Coord.HEAVE] = 1.0
    t[:, Coord.ROLL] = params.corner_y
    t[:, Coord.PITCH] = params.corner_p
    t[:, WHEEL_COORDS] = -np.eye(4)
    return t


def body_corner_matrix(params: VehicleParams) -> np.ndarray:
    """The map from coordinates to body-corner heights ``z = Tb X``, shape (4, 7)."""
    tb = extension_matrix(params)
    tb[:, WHEEL_COORDS] = 0.0
    return tb


def _congruence(t: np.ndarray, diagonal: np.ndarray) -> np.ndarray:
    """``T' diag(d) T``, symmetrised so that it is symmetric to the last bit."""
    product = t.T @ (diagonal[:, None] * t)
    return 0.5 * (product + product.T)


def state_matrix(m: np.ndarray, c: np.ndarray, k: np.ndarray) -> np.ndarray:
    """``A`` of ``s' = A s`` for ``M X'' + C X' + K X = 0``, ``s = [X; X']``.

    Args:
        m, c, k: mass, damping and stiffness matrices, each (n, n).

    Returns:
        Shape (2n, 2n).
    """
    n = m.shape[0]
    m_inv = np.linalg.inv(m)
    return np.block([[np.zeros((n, n)), np.eye(n)], [-m_inv @ k, -m_inv @ c]])


@dataclasses.dataclass(frozen=True)
class Mode:
    """One vibration mode of the full car.

    Attributes:
        label: what moves: heave, pitch, roll, front/rear wheel hop (in phase)
            or tramp (anti-phase).
        eigenvalue: continuous-time eigenvalue ``lambda``, rad/s (complex).
        freq_hz: ``|lambda| / 2 pi``, Hz (the undamped natural frequency).
        damping_ratio: ``-Re(lambda) / |lambda|``.
        shape: position part of the eigenvector in coordinate order, shape (7,),
            normalised to unit largest magnitude.
    """

    label: str
    eigenvalue: complex
    freq_hz: float
    damping_ratio: float
    shape: np.ndarray

    def as_dict(self) -> dict[str, float | str]:
        """JSON-ready summary (label, frequency, damping ratio, eigenvalue parts)."""
        return {
            "label": self.label,
            "freq_hz": float(self.freq_hz),
            "damping_ratio": float(self.damping_ratio),
            "eigenvalue_re": float(self.eigenvalue.real),
            "eigenvalue_im": float(self.eigenvalue.imag),
        }


def label_mode(shape: np.ndarray, mass_diag: np.ndarray) -> str:
    """Name a mode from its position shape by where its kinetic energy sits.

    Args:
        shape: complex mode shape in coordinate order, shape (7,).
        mass_diag: diagonal of ``M``, shape (7,).

    Returns:
        ``heave``, ``roll``, ``pitch``, or ``front|rear wheel hop|tramp``.
    """
    energy = mass_diag * np.abs(shape) ** 2
    body = energy[BODY_COORDS]
    wheels = energy[WHEEL_COORDS]
    if body.sum() >= wheels.sum():
        return ("heave", "roll", "pitch")[int(np.argmax(body))]
    front = np.asarray(IS_FRONT)
    axle = "front" if wheels[front].sum() >= wheels[~front].sum() else "rear"
    on_axle = front if axle == "front" else ~front
    left = shape[WHEEL_COORDS][on_axle & np.asarray(IS_LEFT)][0]
    right = shape[WHEEL_COORDS][on_axle & ~np.asarray(IS_LEFT)][0]
    in_phase = (left * np.conj(right)).real >= 0.0
    return f"{axle} wheel {'hop' if in_phase else 'tramp'}"


def modes_from_state_matrix(a_matrix: np.ndarray, mass_diag: np.ndarray) -> list[Mode]:
    """Oscillatory modes of a first-order system ``s' = A s``, ``s = [X; X']``.

    Args:
        a_matrix: continuous-time state matrix, shape (14, 14).
        mass_diag: diagonal of ``M`` for labelling, shape (7,).

    Returns:
        Seven modes, one per conjugate pair (the one with positive imaginary
        part; for an overdamped pair, the slower real root), sorted by frequency.
    """
    eigvals, eigvecs = np.linalg.eig(a_matrix)
    n = a_matrix.shape[0] // 2
    order = np.argsort(-eigvals.imag)  # positive imaginary parts first
    picked = [i for i in order if eigvals[i].imag > 1e-9][:n]
    if len(picked) < n:  # overdamped pairs: take the slowest real roots left over
        real = [i for i in np.argsort(np.abs(eigvals)) if abs(eigvals[i].imag) <= 1e-9]
        picked += real[: n - len(picked)]
    result = []
    for i in picked:
        lam = complex(eigvals[i])
        shape = eigvecs[:n, i]
        shape = shape / shape[np.argmax(np.abs(shape))]
        result.append(
            Mode(
                label=label_mode(shape, mass_diag),
                eigenvalue=lam,
                freq_hz=abs(lam) / (2 * np.pi),
                damping_ratio=-lam.real / abs(lam),
                shape=shape,
            )
        )
    return sorted(result, key=lambda m: m.freq_hz)


class FullCarLinear:
    """The paper's linear full-car model, built from :class:`VehicleParams`.

    Attributes:
        params: the vehicle.
        M: mass matrix, shape (7, 7), kg and kg m^2.
        C: passive damping matrix, shape (7, 7).
        K: stiffness matrix (suspension and tyres), shape (7, 7).
        B: damper-force input matrix ``T'``, shape (7, 4).
        Kt: road input matrix, shape (7, 4), N/m.
        T: suspension-extension map, shape (4, 7).
    """

    def __init__(self, params: VehicleParams) -> None:
        self.params = params
        self.T = extension_matrix(params)
        self.M = np.diag(
            np.concatenate(([params.m_body, params.i_roll, params.i_pitch], params.wheel_mass))
        )
        self.K = _congruence(self.T, params.k_susp)
        self.K[WHEEL_COORDS, WHEEL_COORDS] += np.diag(params.k_tyres)
        self.C = _congruence(self.T, params.c_susp)
        self.B = self.T.T.copy()
        self.Kt = np.zeros((N_COORDS, 4))
        self.Kt[WHEEL_COORDS, :] = np.diag(params.k_tyres)

    @property
    def mass_diag(self) -> np.ndarray:
        """Diagonal of ``M``, shape (7,), kg and kg m^2."""
        return np.diag(self.M).copy()

    @cached_property
    def state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """First-order form ``s' = A s + Bu U + Bq Q`` with ``s = [X; X']``.

        Returns:
            ``(A, Bu, Bq)`` of shapes (14, 14), (14, 4), (14, 4).
        """
        n = N_COORDS
        m_inv = np.linalg.inv(self.M)
        bu = np.vstack((np.zeros((n, 4)), m_inv @ self.B))
        bq = np.vstack((np.zeros((n, 4)), m_inv @ self.Kt))
        return state_matrix(self.M, self.C, self.K), bu, bq

    def modes(self) -> list[Mode]:
        """The seven damped modes, sorted by natural frequency."""
        return modes_from_state_matrix(self.state_space[0], self.mass_diag)

    def acceleration(
        self, x: np.ndarray, xdot: np.ndarray, u: np.ndarray, q: np.ndarray
    ) -> np.ndarray:
        """``X'' = M^-1 (B U + Kt Q - C X' - K X)``.

        Args:
            x: coordinates, shape (7,) or (N, 7).
            xdot: coordinate rates, same shape.
            u: damper forces, shape (4,) or (N, 4), N.
            q: road heights under the wheels, shape (4,) or (N, 4), m.

        Returns:
            Accelerations, same shape as ``x``.
        """
        rhs = u @ self.B.T + q @ self.Kt.T - xdot @ self.C.T - x @ self.K.T
        return rhs / np.diag(self.M)

    def static_deflection(self, gravity: float | None = None) -> np.ndarray:
        """Displacement under gravity from the unloaded springs, shape (7,), m and rad.

        Solves ``K X = F_g`` with the weights acting at the CG and the wheel
        centres (so no moment about the CG).

        Args:
            gravity: m/s^2; default the vehicle's.
        """
        g = self.params.gravity if gravity is None else gravity
        weights = -g * np.diag(self.M).copy()
        weights[Coord.ROLL] = weights[Coord.PITCH] = 0.0  # rotations carry no weight
        return np.linalg.solve(self.K, weights)

    def static_loads(self) -> tuple[np.ndarray, np.ndarray]:
        """Static spring and tyre loads at equilibrium, corner order.

        Returns:
            ``(suspension, tyre)`` compressive forces, each shape (4,), N.
        """
        xs = self.static_deflection()
        suspension = -self.params.k_susp * (self.T @ xs)
        tyre = -self.params.k_tyres * xs[WHEEL_COORDS]
        return suspension, tyre

    def deflection_under_force(self, u: np.ndarray) -> np.ndarray:
        """Static displacement ``K^-1 B u`` for constant damper forces ``u`` (4,), N."""
        return np.linalg.solve(self.K, self.B @ np.asarray(u, dtype=float))

    def receptance(self, freqs_hz: np.ndarray) -> np.ndarray:
        """Complex response of ``X`` to unit road heights, ``(K - w^2 M + j w C)^-1 Kt``.

        Args:
            freqs_hz: frequencies, shape (F,), Hz.

        Returns:
            Array of shape (F, 7, 4): column j is the response to road input j.
        """
        w = 2 * np.pi * np.atleast_1d(np.asarray(freqs_hz, dtype=float))
        dyn = self.K[None] - (w**2)[:, None, None] * self.M[None] + 1j * w[:, None, None] * self.C
        return np.linalg.solve(dyn, np.broadcast_to(self.Kt, dyn.shape[:1] + self.Kt.shape))

    def road_response(self, freqs_hz: np.ndarray, *, speed: float) -> dict[str, np.ndarray]:
        """Transmissibility from one road profile (both tracks alike) driven at ``speed``.

        The rear wheels see the profile ``(a + b) / speed`` later.

        Args:
            freqs_hz: frequencies, shape (F,), Hz.
            speed: forward speed, m/s.

        Returns:
            Complex gains per metre of road height: ``body_acc`` (F,) in
            m/s^2 per m at the CG; ``susp_ext`` (F, 4) and ``tyre_defl`` (F, 4),
            m per m, corner order.
        """
        freqs = np.atleast_1d(np.asarray(freqs_hz, dtype=float))
        w = 2 * np.pi * freqs
        delay = np.where(IS_FRONT, 0.0, self.params.rear_delay(speed))
        road = np.exp(-1j * w[:, None] * delay[None, :])  # (F, 4)
        x = np.einsum("fij,fj->fi", self.receptance(freqs), road)
        return {
            "body_acc": -(w**2) * x[:, Coord.HEAVE],
            "susp_ext": x @ self.T.T,
            "tyre_defl": road - x[:, WHEEL_COORDS],
        }


__all__ = [
    "CORNERS",
    "FullCarLinear",
    "Mode",
    "body_corner_matrix",
    "extension_matrix",
    "label_mode",
    "modes_from_state_matrix",
    "state_matrix",
]
