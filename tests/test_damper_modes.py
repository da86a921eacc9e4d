"""Damper modes: ideal force source, clipped semi-active, MR device.

The key property: in ``clipped`` and ``mr`` the damper never delivers power
to the car, checked at every step of a long closed-loop run on the analytic
linear model under the fuzzy controller (which asks for power often).
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from linear_loop import LoopResult, random_road, run_loop

from controllers.fuzzy import FuzzyController
from models.damper import (
    DAMPER_MODES,
    ClippedDamper,
    Damper,
    IdealDamper,
    MRDamperMode,
    delivered_power,
    make_damper,
)
from models.mr_damper import MRDamper, MRDamperParams
from models.params import VehicleParams

forces = arrays(np.float64, 4, elements=st.floats(-3000.0, 3000.0, allow_nan=False))
rates = arrays(np.float64, 4, elements=st.floats(-2.0, 2.0, allow_nan=False))


@functools.cache
def long_run(mode: str) -> LoopResult:
    """20 s of a seeded random road at 1 kHz, fuzzy controller, the given damper mode."""
    params = VehicleParams.paper()
    dt, n = 1e-3, 20_000
    road = random_road(n, dt, seed=42, rms=0.015)
    return run_loop(params, FuzzyController.paper(), road, dt, damper=make_damper(mode))


def test_make_damper() -> None:
    assert DAMPER_MODES == ("ideal", "clipped", "mr")
    for mode in DAMPER_MODES:
        damper = make_damper(mode)
        assert isinstance(damper, Damper)
        assert damper.mode == mode
    with pytest.raises(ValueError, match=r"unknown damper mode 'MR'.*ideal, clipped, mr"):
        make_damper("MR")
    custom = make_damper("mr", mr_params=MRDamperParams(i_max=1.0))
    assert custom.device.params.i_max == 1.0


@settings(max_examples=60, deadline=None)
@given(u=forces, v=rates)
def test_ideal_applies_the_command(u: np.ndarray, v: np.ndarray) -> None:
    force, current = IdealDamper().deliver(u, v, 1e-3)
    np.testing.assert_array_equal(force, u)
    assert current is None


@settings(max_examples=60, deadline=None)
@given(u=forces, v=rates)
def test_clipped_keeps_only_dissipative_commands(u: np.ndarray, v: np.ndarray) -> None:
    force, current = ClippedDamper().deliver(u, v, 1e-3)
    np.testing.assert_array_equal(force, np.where(u * v <= 0.0, u, 0.0))
    assert np.all(delivered_power(force, v) <= 0.0)
    assert current is None


@settings(max_examples=60, deadline=None)
@given(u=forces, v=rates, dt=st.floats(1e-4, 0.1))
def test_mr_never_delivers_power_and_keeps_current_in_range(u, v, dt) -> None:
    damper = MRDamperMode()
    for _ in range(3):  # a few steps so the lagged current is not just zero
        force, current = damper.deliver(u, v, dt)
        assert np.all(force * v <= 0.0)
        assert np.all((current >= 0.0) & (current <= damper.device.params.i_max))


def test_mr_without_lag_meets_demands_inside_the_band() -> None:
    damper = MRDamperMode(MRDamper(MRDamperParams(tau=0.0)))
    v = np.array([0.2, -0.2, 0.5, -0.05])
    u = np.array([-300.0, 250.0, -400.0, 150.0])  # dissipative, inside the band
    force, _ = damper.deliver(u, v, 1e-3)
    np.testing.assert_allclose(force, u, rtol=1e-9)


def test_mr_coil_lag_and_reset() -> None:
    damper = MRDamperMode()
    device = damper.device
    v = np.full(4, 0.3)
    u = np.full(4, -400.0)
    target = device.current_for(u, v)
    dt = 1e-3
    _, current = damper.deliver(u, v, dt)
    np.testing.assert_allclose(current, target * (1 - np.exp(-dt / device.params.tau)))
    for _ in range(200):  # 200 ms = 13 time constants
        force, current = damper.deliver(u, v, dt)
    np.testing.assert_allclose(force, u, rtol=1e-5)
    damper.reset()
    np.testing.assert_array_equal(damper.current, 0.0)


@pytest.mark.parametrize("mode", ["clipped", "mr"])
def test_semi_active_modes_never_deliver_power_in_a_long_run(mode: str) -> None:
    # Tolerance 0: the clipped force is either a command with u v <= 0 or 0;
    # the MR force is -sign(v) times a non-negative number. Rounding cannot
    # change the sign of a product, so u v <= 0 holds exactly in floats.
    result = long_run(mode)
    assert np.all(result.force * result.ext_rate <= 0.0)
    # not vacuous: the controller asked for power at many of these steps ...
    assert np.mean(result.u_cmd * result.ext_rate > 0.0) > 0.3
    # ... and the damper did work: it dissipated at many others
    assert np.mean(result.force * result.ext_rate < 0.0) > 0.3


def test_ideal_mode_does_deliver_power_under_the_fuzzy_controller() -> None:
    # The counterpart: as a force source the same controller feeds energy in
    # (docs/paper.md: the table acts like negative damping near the origin).
    result = long_run("ideal")
    assert np.mean(result.force * result.ext_rate > 0.0) > 0.3


def test_mr_fast_path_equals_the_vectorised_reference() -> None:
    """``MRDamperMode.deliver`` (plain floats) against ``deliver_reference`` (numpy).

    Random demands and rates, exact zeros among the rates, two timesteps, with
    the coil state carried along: the same arithmetic in a different order, so
    agreement to 1e-9 N and 1e-12 A (rounding on ~1 kN forces).
    """
    fast, slow = make_damper("mr"), make_damper("mr")
    rng = np.random.default_rng(0)
    for k in range(3000):
        u = rng.normal(0.0, 300.0, 4)
        v = rng.normal(0.0, 0.2, 4)
        v[rng.random(4) < 0.05] = 0.0
        dt = 0.002 if k % 7 == 0 else 0.001
        f_fast, i_fast = fast.deliver(u, v, dt)
        f_slow, i_slow = slow.deliver_reference(u, v, dt)
        np.testing.assert_allclose(f_fast, f_slow, rtol=0, atol=1e-9)
        np.testing.assert_allclose(i_fast, i_slow, rtol=0, atol=1e-12)
