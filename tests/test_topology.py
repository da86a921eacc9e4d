"""Damper topology: ``parallel`` (the paper's) and ``replace`` (the damper is the only one)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from models.damper import REPLACE_DEVICE, ReplacingDamper, make_damper
from models.mjcf import NAMES, build_mjcf
from models.mr_damper import MRDamper
from models.params import VehicleParams
from sim.linear_engine import LinearCar
from sim.metrics import nrmse
from sim.scenario import Scenario, simulate


def test_replace_removes_the_passive_damper_from_every_engine(params: VehicleParams) -> None:
    model = mujoco.MjModel.from_xml_string(build_mjcf(params, passive_damping=False))
    for i in range(4):
        assert model.tendon_damping[model.tendon(NAMES.struts[i]).id] == 0.0
        assert model.tendon_stiffness[model.tendon(NAMES.struts[i]).id] == params.k_susp[i]
    assert not LinearCar(params, passive_damping=False).linear.C.any()
    np.testing.assert_array_equal(
        LinearCar(params, passive_damping=False).linear.K, LinearCar(params).linear.K
    )


def _replace_against_parallel(controller: str) -> tuple[list[float], list]:
    """``controller`` through an ideal damper in ``replace`` against ``parallel`` on ISO C,
    linear engine, at 1 ms and 0.1 ms: the worst NRMSE of each timestep over body
    acceleration, extensions and tyre forces, and the ``replace`` runs."""
    worst, runs = [], []
    for dt in (1e-3, 1e-4):
        base = {"road": {"type": "iso8608", "road_class": "C"}, "duration": 3.0, "settle": 1.0,
                "timestep": dt, "control_rate": 1.0 / dt, "controller": controller}  # fmt: skip
        parallel = simulate(Scenario.from_mapping(base), "linear")
        replace = simulate(
            Scenario.from_mapping(base | {"damper": {"topology": "replace"}}), "linear"
        )
        errors = [nrmse(replace.body_acc, parallel.body_acc)]
        for name in ("ext", "tyre_force"):
            errors += [nrmse(getattr(replace, name)[:, i], getattr(parallel, name)[:, i])
                       for i in range(4)]  # fmt: skip
        worst.append(max(errors))
        runs.append(replace)
    return worst, runs


def test_passive_in_replace_is_the_passive_car(params: VehicleParams) -> None:
    """``passive`` through an ideal damper in ``replace`` is the passive damper moved into
    the damper: the same car but for the force being held over each step (zero-order
    hold), an error of first order in the timestep. ISO C at 20 m/s, linear engine:
    worst NRMSE 1.6e-2 at 1 ms and 1.6e-3 at 0.1 ms (measured); the test asks for
    <= 2 % and <= 0.3 % and a ratio above 5 (first order: 10)."""
    worst, runs = _replace_against_parallel("passive")
    for replace in runs:
        np.testing.assert_allclose(replace.force, -params.c_susp * replace.ext_rate, atol=1e-9)
    assert worst[0] <= 2e-2 and worst[1] <= 3e-3
    assert worst[0] / worst[1] > 5.0


def test_lqr_in_replace_is_the_loop_it_was_designed_as(params: VehicleParams) -> None:
    """LQR's gains are designed on the model with ``c_s``: its force is the one on top of
    the passive damper, so ``replace`` adds the ``-c_s d'`` it removes. The designed
    closed loop on the plant without ``c_s`` (its own state-space matrices) is stable
    only so (largest real part of its poles -2.6 1/s; the force realised as asked:
    +2.0 1/s, a car that ran into its stops). Through an ideal damper the run is the
    parallel LQR car but for the hold of ``c_s d'`` over each step, first order in the
    timestep as for passive: ISO C, linear engine, worst NRMSE 4.0e-2 at 1 ms and
    4.0e-3 at 0.1 ms (measured); asked: <= 6 %, <= 0.6 %, a ratio above 5."""
    from controllers.lqr import LQRController

    lqr = LQRController(params)
    assert lqr.adds_to_passive
    plant = LinearCar(params, passive_damping=False).linear
    a, b, _ = plant.state_space
    k = np.hstack((lqr._kx, lqr._kv))  # u = -K [x; x'] (+ the road's feedforward)
    c_s = np.hstack((np.zeros((4, 7)), np.diag(params.c_susp) @ plant.T))  # c_s d' of the state
    as_designed = np.linalg.eigvals(a - b @ (k + c_s)).real.max()
    as_asked = np.linalg.eigvals(a - b @ k).real.max()
    assert as_designed < -1.0 and as_asked > 1.0, (as_designed, as_asked)
    worst, _ = _replace_against_parallel("lqr")
    assert worst[0] <= 6e-2 and worst[1] <= 6e-3
    assert worst[0] / worst[1] > 5.0


def test_added_demands_get_the_passive_force_whole_ones_do_not(params: VehicleParams) -> None:
    v = np.array([0.3, -0.2, 0.1, -0.4])
    u = np.array([100.0, 50.0, -30.0, 0.0])
    c = params.c_susp
    added = ReplacingDamper(make_damper("ideal"), c, adds_to_passive=True)
    whole = ReplacingDamper(make_damper("ideal"), c, adds_to_passive=False)
    np.testing.assert_array_equal(added.deliver(u, v, 1e-3)[0], u - c * v)
    np.testing.assert_array_equal(whole.deliver(u, v, 1e-3)[0], u)
    assert make_damper("mr", topology="replace", c_passive=c).inner.device.params == REPLACE_DEVICE


def test_replace_device_brackets_the_papers_damping(params: VehicleParams) -> None:
    """Off-state force below ``c_s |v|`` and full-current force above it at every corner,
    over 0.05-3 m/s (below 0.05 m/s the off-state's 10 N yield force is more than the
    paper's front damper gives: the device's friction)."""
    device = MRDamper(REPLACE_DEVICE)
    for v in np.linspace(0.05, 3.0, 60):
        off, on = device.force_band(np.full(4, v))
        assert (np.abs(off) < params.c_susp * v).all(), v
        assert (np.abs(on) > params.c_susp * v).all(), v


def test_bad_topology_names_the_key() -> None:
    with pytest.raises(ValueError, match="topology"):
        Scenario.from_mapping({"damper": {"topology": "series"}})
