"""FullCarLinear against the paper's printed matrices and independent solutions."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from helpers import linear_reference
from models.linear import FullCarLinear
from models.params import VehicleParams
from sim.road import SineRoad


def test_stiffness_entries_match_the_paper_table(params: VehicleParams, linear) -> None:
    """The K table of section 2, with errata 2 and 4 (see docs/paper.md)."""
    k4, k5, k6, k7 = params.k_susp
    a, b = params.a, params.b
    lf, lr = params.track_front / 2, params.track_rear / 2  # erratum 4: lever arm = half track
    K = linear.K
    assert K[0, 0] == pytest.approx(k4 + k5 + k6 + k7)
    assert K[0, 1] == pytest.approx(lf * (k4 - k6) + lr * (k5 - k7), abs=1e-9)
    assert K[0, 2] == pytest.approx(-a * (k4 + k6) + b * (k5 + k7))
    np.testing.assert_allclose(K[0, 3:], [-k4, -k5, -k6, -k7])
    assert K[1, 1] == pytest.approx(lf**2 * (k4 + k6) + lr**2 * (k5 + k7))
    assert K[1, 2] == pytest.approx(-a * lf * (k4 - k6) + b * lr * (k5 - k7), abs=1e-9)
    np.testing.assert_allclose(K[1, 3:], [-lf * k4, -lr * k5, lf * k6, lr * k7])  # erratum 2
    assert K[2, 2] == pytest.approx(a**2 * (k4 + k6) + b**2 * (k5 + k7))
    np.testing.assert_allclose(K[2, 3:], [a * k4, -b * k5, a * k6, -b * k7])
    np.testing.assert_allclose(np.diag(K)[3:], params.k_susp + params.k_tyre)
    off_diagonal_wheels = K[3:, 3:] - np.diag(np.diag(K)[3:])
    assert np.all(off_diagonal_wheels == 0.0)
    np.testing.assert_allclose(K, K.T)


def test_damping_has_the_stiffness_structure(params: VehicleParams, linear) -> None:
    """C is K with k -> c and no tyre term (section 2: 'the same form as K')."""
    # An algebraic stand-in, no car (springs of 1e3 N/m could not hold the body), so
    # copied without validation; k_tyre = 0 removes the tyre term.
    stand_in = {"k_front": params.c_front, "k_rear": params.c_rear, "k_tyre": 0.0}
    swapped = FullCarLinear(params.model_copy(update=stand_in)).K
    np.testing.assert_allclose(linear.C, swapped, atol=1e-9)


def test_input_matrices(params: VehicleParams, linear) -> None:
    """Erratum 3: B's columns are [1, y_i, p_i, -e_i]; Kt = [0; kt I]."""
    expected_b = np.zeros((7, 4))
    expected_b[0] = 1.0
    expected_b[1] = params.corner_y
    expected_b[2] = params.corner_p
    expected_b[3:] = -np.eye(4)
    np.testing.assert_array_equal(linear.B, expected_b)
    np.testing.assert_array_equal(linear.Kt[3:], params.k_tyre * np.eye(4))
    assert not linear.Kt[:3].any()


def test_static_deflection_by_hand(params: VehicleParams, linear) -> None:
    """Tyre loads carry the whole weight, split by the lever rule; wheels sink by load / kt."""
    g = params.gravity
    xs = linear.static_deflection()
    susp, tyre = linear.static_loads()
    front_axle = params.m_body * g * params.b / params.wheelbase
    np.testing.assert_allclose(susp[[0, 2]], front_axle / 2, rtol=1e-12)
    np.testing.assert_allclose(susp[[1, 3]], (params.m_body * g - front_axle) / 2, rtol=1e-12)
    np.testing.assert_allclose(tyre, susp + params.wheel_mass * g, rtol=1e-12)
    np.testing.assert_allclose(xs[3:], -tyre / params.k_tyre, rtol=1e-12)
    assert xs[1] == pytest.approx(0.0, abs=1e-15)  # symmetric car: no static roll


def test_undamped_modes_match_generalised_eigenproblem(params: VehicleParams) -> None:
    """With C = 0 the frequencies are those of eigh(K, M), solved independently."""
    undamped = FullCarLinear(params.replace(c_front=0.0, c_rear=0.0))
    reference = np.sqrt(scipy.linalg.eigh(undamped.K, undamped.M, eigvals_only=True)) / (2 * np.pi)
    ours = [m.freq_hz for m in undamped.modes()]
    np.testing.assert_allclose(ours, reference, rtol=1e-10)
    assert all(abs(m.damping_ratio) < 1e-10 for m in undamped.modes())


def test_damped_modes_solve_the_quadratic_eigenproblem(linear) -> None:
    """Each eigenvalue makes lambda^2 M + lambda C + K singular (relative residual < 1e-10)."""
    for mode in linear.modes():
        lam = mode.eigenvalue
        dyn = lam**2 * linear.M + lam * linear.C + linear.K
        sv = np.linalg.svd(dyn, compute_uv=False)
        assert sv[-1] / sv[0] < 1e-10
    labels = sorted(m.label for m in linear.modes())
    assert labels == sorted(
        [
            "heave",
            "pitch",
            "roll",
            "front wheel hop",
            "front wheel tramp",
            "rear wheel hop",
            "rear wheel tramp",
        ]
    )


def test_road_response_at_zero_frequency_is_rigid(linear) -> None:
    """A slowly rising road lifts the whole car: no extension, no tyre deflection."""
    r = linear.road_response(np.array([1e-6]), speed=20.0)
    np.testing.assert_allclose(r["susp_ext"], 0.0, atol=1e-9)
    np.testing.assert_allclose(r["tyre_defl"], 0.0, atol=1e-9)
    assert abs(r["body_acc"][0]) < 1e-9


def test_road_response_predicts_the_steady_state(params: VehicleParams, linear) -> None:
    """The frequency response at 13 rad/s against the time-domain steady state (scipy).

    After 25 s the slowest transient (pitch, 0.46 1/s) has decayed by e^-11; what
    is left is the forced response, whose amplitude must match within 0.1 %.
    """
    road = SineRoad(params)
    t = np.arange(0.0, 30.0, 1e-3)
    x = linear_reference(linear, road, t)
    late = t >= 25.0
    resp = linear.road_response(np.array([13.0 / (2 * np.pi)]), speed=road.speed)
    ext = x @ linear.T.T
    for i in range(4):
        amplitude = 0.5 * np.ptp(ext[late, i])
        assert amplitude == pytest.approx(0.02 * abs(resp["susp_ext"][0, i]), rel=1e-3)
    heave_acc_amp = 0.02 * abs(resp["body_acc"][0])
    assert 0.5 * np.ptp(x[late, 0]) * 13.0**2 == pytest.approx(heave_acc_amp, rel=1e-3)


def test_constant_force_deflection_solves_the_statics(linear) -> None:
    u = np.array([100.0, -50.0, 200.0, 30.0])
    x = linear.deflection_under_force(u)
    np.testing.assert_allclose(linear.K @ x, linear.B @ u, atol=1e-9)
    # Equal and opposite: the net vertical force on the whole car is zero, so
    # the tyres carry no extra load.
    np.testing.assert_allclose(x[3:].sum() * linear.params.k_tyre, 0.0, atol=1e-9)
