"""A small closed loop on the linear full car, local to the controller tests.

Exact zero-order-hold discretisation of ``s' = A s + Bu u + Bq q``
(:class:`models.linear.FullCarLinear`), one controller call and one damper
call per step. Deliberately independent of ``sim/`` so the controller and
damper tests check against the analytic model alone.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.linalg

from controllers.base import Controller, Observation
from models.damper import Damper, IdealDamper
from models.linear import FullCarLinear, body_corner_matrix
from models.params import VehicleParams


def discretise(model: FullCarLinear, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ZOH discretisation ``s+ = Ad s + Bud u + Bqd q`` of the model, step ``dt`` (s)."""
    a, bu, bq = model.state_space
    n, m = a.shape[0], bu.shape[1] + bq.shape[1]
    big = np.zeros((n + m, n + m))
    big[:n, :n] = a
    big[:n, n:] = np.hstack((bu, bq))
    phi = scipy.linalg.expm(big * dt)
    return phi[:n, :n], phi[:n, n : n + 4], phi[:n, n + 4 :]


def random_road(n: int, dt: float, *, seed: int, rms: float = 0.01, corner_hz: float = 0.5):
    """Seeded road heights under the four wheels, shape (n, 4), m.

    Independent first-order-filtered white noise per wheel (spectrum flat
    below ``corner_hz``, falling as 1/f^2 above, like a measured road), scaled
    to ``rms``.
    """
    rng = np.random.default_rng(seed)
    a = np.exp(-2 * np.pi * corner_hz * dt)
    w = rng.standard_normal((n, 4)) * np.sqrt(1 - a * a)
    q = np.empty((n, 4))
    state = np.zeros(4)
    for k in range(n):
        state = a * state + w[k]
        q[k] = state
    return rms * q


@dataclasses.dataclass(frozen=True)
class LoopResult:
    """Per-step logs (N steps): states before the step, commands, forces, accelerations."""

    x: np.ndarray
    xdot: np.ndarray
    ext_rate: np.ndarray
    u_cmd: np.ndarray
    force: np.ndarray
    body_acc: np.ndarray  # heave acceleration at the CG during the step, (N,)


def run_loop(
    params: VehicleParams,
    controller: Controller,
    road: np.ndarray,
    dt: float,
    *,
    damper: Damper | None = None,
) -> LoopResult:
    """Drive the linear car over ``road`` (shape (N, 4), m) at step ``dt`` (s)."""
    model = FullCarLinear(params)
    ad, bud, bqd = discretise(model, dt)
    tb = body_corner_matrix(params)
    damper = IdealDamper() if damper is None else damper
    controller.reset()
    damper.reset()
    n = len(road)
    s = np.zeros(14)
    acc_corner = np.zeros(4)
    logs = {k: np.empty((n, 4)) for k in ("ext_rate", "u_cmd", "force")}
    xs, xds, acc_log = np.empty((n, 7)), np.empty((n, 7)), np.empty(n)
    for k in range(n):
        x, xdot = s[:7], s[7:]
        ext_rate = model.T @ xdot
        obs = Observation(
            t=k * dt,
            ext=model.T @ x,
            ext_rate=ext_rate,
            body_vel=tb @ xdot,
            wheel_vel=xdot[3:],
            body_acc=acc_corner,
            x=x,
            xdot=xdot,
            road=road[k],
        )
        u_cmd = controller.command(obs)
        force, _ = damper.deliver(u_cmd, ext_rate, dt)
        xddot = model.acceleration(x, xdot, force, road[k])
        acc_corner = tb @ xddot
        xs[k], xds[k], acc_log[k] = x, xdot, xddot[0]
        logs["ext_rate"][k], logs["u_cmd"][k], logs["force"][k] = ext_rate, u_cmd, force
        s = ad @ s + bud @ force + bqd @ road[k]
    return LoopResult(x=xs, xdot=xds, body_acc=acc_log, **logs)
