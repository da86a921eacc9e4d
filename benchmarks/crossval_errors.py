"""The measured errors of the MuJoCo model against the analytic linear model.

The tests assert these (``tests/test_mjcf.py``) with margins; this prints the
figures themselves, one JSON line, in about 15 s:

* ``static_sag_rel``: worst relative error of the unloaded car's sag under
  gravity against ``K^-1 F_g`` (heave, pitch, wheels);
* ``constant_force_rel``: the equilibrium shift under constant damper
  forces against ``K^-1 B u``, relative to its largest component;
* ``modes_freq_rel`` / ``modes_zeta_rel``: ``mjd_transitionFD`` modes against
  ``FullCarLinear.modes()``;
* ``nrmse_paper_road`` / ``nrmse_antisymmetric``: 10 s passive, worst NRMSE
  over heave and pitch (roll on the antisymmetric road), every suspension
  extension and tyre deflection, against scipy's DOP853 at rtol 1e-10;
* ``drift_m`` / ``yaw_rad``: the free chassis' horizontal drift and yaw after
  10 s of the antisymmetric road.
"""

from __future__ import annotations

import json

import numpy as np
from scipy.integrate import solve_ivp

from models.linear import FullCarLinear
from models.params import VehicleParams
from sim.metrics import nrmse
from sim.mujoco_engine import MujocoCar, mujoco_modes
from sim.resources import software_versions
from sim.road import SineRoad


def settled(car: MujocoCar, force: np.ndarray | None = None) -> np.ndarray:
    """Coordinates after 12 s with extra damping on every DOF (equilibria ignore damping)."""
    if force is not None:
        car.set_force(force)
    car.model.dof_damping[:] += 5e3
    for _ in range(12_000):
        car.step()
    return car.coords()


def open_loop(params: VehicleParams, road: SineRoad) -> tuple[float, MujocoCar]:
    """Worst NRMSE of 10 s of MuJoCo against scipy, and the car at the end."""
    lin = FullCarLinear(params)
    car = MujocoCar(params)
    dt, n = car.timestep, 10_000
    t = np.arange(n + 1) * dt
    q_mid = road.heights(t[:-1] + dt / 2)
    x = np.empty((n + 1, 7))
    x[0] = car.coords()
    for k in range(n):
        car.set_road(q_mid[k])
        car.step()
        x[k + 1] = car.coords()
    a, _, bq = lin.state_space
    ref = solve_ivp(
        lambda ti, s: a @ s + bq @ road.heights(np.array([ti]))[0],
        (0.0, t[-1]), np.zeros(14), t_eval=t, rtol=1e-10, atol=1e-13, method="DOP853",
    ).y[:7].T  # fmt: skip
    q = road.heights(t)
    signals = [1] if road.antisymmetric else [0, 2]
    errors = [nrmse(x[:, i], ref[:, i]) for i in signals]
    errors += [nrmse(x @ lin.T[i], ref @ lin.T[i]) for i in range(4)]
    errors += [nrmse(q[:, i] - x[:, 3 + i], q[:, i] - ref[:, 3 + i]) for i in range(4)]
    return max(errors), car


def main() -> None:
    params = VehicleParams.paper()
    lin = FullCarLinear(params)
    sag = settled(MujocoCar(params, preload=False))
    xs = lin.static_deflection()
    u = np.array([300.0, -150.0, 100.0, 250.0])
    shift = settled(MujocoCar(params), u)
    expected = lin.deflection_under_force(u)
    pairs = list(zip(lin.modes(), mujoco_modes(params), strict=True))
    paper, _ = open_loop(params, SineRoad(params))
    anti, car = open_loop(params, SineRoad(params, antisymmetric=True))
    drift, yaw = car.horizontal_drift()
    print(
        json.dumps(
            {
                "software": software_versions(),
                "static_sag_rel": max(abs(sag[i] / xs[i] - 1) for i in (0, 2, 3, 4, 5, 6)),
                "constant_force_rel": float(
                    np.abs(shift - expected).max() / np.abs(expected).max()
                ),
                "modes_freq_rel": max(abs(m.freq_hz / r.freq_hz - 1) for r, m in pairs),
                "modes_zeta_rel": max(abs(m.damping_ratio / r.damping_ratio - 1) for r, m in pairs),
                "nrmse_paper_road": paper,
                "nrmse_antisymmetric": anti,
                "drift_m": float(np.hypot(*drift)),
                "yaw_rad": abs(yaw),
            }
        )
    )


if __name__ == "__main__":
    main()
