"""MR damper device models: the algebraic model, its inverse and lag; Spencer's Bouc-Wen.

Independent checks: the inverse against the forward model, the lag against
its closed-form step response and its semigroup property, the Spencer model
integrated two ways, and the character of Spencer et al.'s published loops.
"""

from __future__ import annotations

import functools
import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from controllers.fuzzy import FuzzyController
from models.mr_damper import MRDamper, MRDamperParams, SpencerBoucWen, SpencerParams

DEVICE = MRDamper()
I_MAX = DEVICE.params.i_max
VOLTAGES = (0.0, 0.75, 1.5, 2.25)  # Spencer et al.'s test voltages
rates = arrays(np.float64, 4, elements=st.floats(-2.0, 2.0, allow_nan=False))


@functools.cache
def loops() -> dict[float, object]:
    model = SpencerBoucWen()
    return {v: model.sinusoid_loop(v) for v in VOLTAGES}


# --- algebraic model -----------------------------------------------------------------------


@settings(max_examples=80, deadline=None)
@given(v=rates, current=arrays(np.float64, 4, elements=st.floats(0.0, 2.0)))
def test_force_always_opposes_velocity(v: np.ndarray, current: np.ndarray) -> None:
    # F = -sign(v) * (non-negative): the product is <= 0 exactly, even in floats.
    assert np.all(DEVICE.force(current, v) * v <= 0.0)


def test_force_grows_with_current() -> None:
    v = np.array([-0.5, -0.05, 0.05, 0.5])
    forces = np.array([np.abs(DEVICE.force(np.full(4, i), v)) for i in np.linspace(0, I_MAX, 9)])
    assert np.all(np.diff(forces, axis=0) > 0.0)


@settings(max_examples=80, deadline=None)
@given(v=rates, frac=arrays(np.float64, 4, elements=st.floats(0.0, 1.0)))
def test_inverse_realises_any_force_in_the_band(v: np.ndarray, frac: np.ndarray) -> None:
    v = np.where(np.abs(v) < 1e-3, 1e-3, v)  # at v = 0 the band is a single point
    low, high = DEVICE.force_band(v)
    desired = low + frac * (high - low)
    current = DEVICE.current_for(desired, v)
    np.testing.assert_allclose(DEVICE.force(current, v), desired, rtol=1e-9, atol=1e-9)


def test_inverse_saturates_and_refuses_power() -> None:
    v = np.array([0.3, -0.3, 0.3, 0.0])
    desired = np.array([-1e5, 1e5, 200.0, 100.0])  # too big, too big, wrong sign, v = 0
    current = DEVICE.current_for(desired, v)
    np.testing.assert_array_equal(current, [I_MAX, I_MAX, 0.0, 0.0])
    # too small for the off-state force: zero current, the damper's minimum
    assert DEVICE.current_for(np.array([-1.0]), np.array([0.3]))[0] == 0.0


def test_sized_for_this_car() -> None:
    # The issue: yield force at full current >= 1.5 x the largest demand.
    largest = float(FuzzyController.paper().ku.max())  # 400 N, rear k_u
    assert largest == 400.0
    assert DEVICE.params.max_yield_force >= 1.5 * largest
    # and the device can deliver 1.5 x that demand once the piston moves at 2 cm/s
    v = np.linspace(0.02, 1.5, 50)
    assert np.all(np.abs(DEVICE.force(np.full_like(v, I_MAX), v)) >= 1.5 * largest)
    # the off-state force stays small next to the passive damper (348 N s/m front)
    assert abs(DEVICE.force(np.zeros(1), np.array([0.3]))[0]) < 60.0


def test_sized_for_scales_the_yield_force() -> None:
    params = MRDamperParams.sized_for(1000.0, margin=2.0)
    assert params.max_yield_force == pytest.approx(2000.0)
    with pytest.raises(ValueError, match=r"at least 1\.5"):
        MRDamperParams.sized_for(1000.0, margin=1.2)
    with pytest.raises(ValueError, match="tau"):
        MRDamperParams(tau=-1.0)


def test_coil_lag_is_exact_first_order() -> None:
    tau = DEVICE.params.tau
    zero, target = np.zeros(4), np.full(4, 2.0)
    np.testing.assert_allclose(DEVICE.lag(zero, target, tau), 2.0 * (1 - math.exp(-1)))
    # exact discretisation: two steps of dt are one step of 2 dt
    dt = 1e-3
    two = DEVICE.lag(DEVICE.lag(zero, target, dt), target, dt)
    np.testing.assert_allclose(two, DEVICE.lag(zero, target, 2 * dt), rtol=1e-12)
    # no lag at tau = 0
    instant = MRDamper(MRDamperParams(tau=0.0))
    np.testing.assert_array_equal(instant.lag(zero, target, dt), target)


# --- Spencer et al. 1997 -------------------------------------------------------------------


def test_published_parameters_in_si() -> None:
    p = SpencerParams.published()
    assert p.c0a == pytest.approx(2100.0)  # 21.0 N s/cm
    assert p.alpha_b == pytest.approx(69500.0)  # 695 N/(cm V)
    assert p.gamma == pytest.approx(3.63e6)  # 363 cm^-2
    assert p.x0 == pytest.approx(0.143)
    assert (p.A, p.n, p.eta) == (301.0, 2.0, 190.0)


def test_spencer_integrators_agree() -> None:
    # The stiff-capable LSODA against plain RK4 at 20 us (well inside RK4's
    # stability limit of ~1e-4 s here) over one 2.5 Hz half cycle. Measured
    # difference 2e-4 N at forces ~1 kN; 0.05 N is still 5e-5 of the force.
    model = SpencerBoucWen()
    w = 2 * math.pi * 2.5

    def x(t):
        return 0.015 * math.sin(w * t)

    def xdot(t):
        return 0.015 * w * math.cos(w * t)

    reference = model.simulate_fixed_step(0.2, 2e-5, x, xdot, 1.5)
    every = 100
    fast = model.simulate(reference.t[::every], x, xdot, 1.5)
    np.testing.assert_allclose(fast.force, reference.force[::every], atol=0.05)


def test_spencer_loops_are_hysteretic() -> None:
    for voltage, loop in loops().items():
        # energy dissipated per cycle, the loop area in the force-displacement plane
        assert np.trapezoid(loop.force, loop.x) > 10.0, voltage
        # two forces at the same velocity: the accelerating and decelerating
        # strokes through v = +0.1 m/s differ (the published loops' hysteresis)
        v, f = loop.xdot, loop.force
        crossings = np.nonzero(np.diff(np.sign(v - 0.1)))[0]
        assert len(crossings) == 2
        at = [f[k] + (0.1 - v[k]) * (f[k + 1] - f[k]) / (v[k + 1] - v[k]) for k in crossings]
        assert abs(at[0] - at[1]) > 50.0, voltage


def test_spencer_peak_force_grows_with_voltage() -> None:
    # Spencer et al.'s Fig. (2.5 Hz, 1.5 cm) shows peaks rising with voltage to
    # about 1.5 kN at 2.25 V. We get 1.55/1.69 kN (+/-); accept 1.0-2.2 kN, the
    # spread of reading a published figure and the model's k1 x0 force offset.
    peaks = [float(np.max(np.abs(loops()[v].force))) for v in VOLTAGES]
    assert all(b > a for a, b in itertools.pairwise(peaks))
    assert 1000.0 <= peaks[-1] <= 2200.0
    assert peaks[0] < 0.5 * peaks[-1]  # the field multiplies the force several times
