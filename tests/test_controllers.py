"""The peers of the fuzzy controller: registry, semi-active laws, the ideal LQR.

Independent checks: hand-computed gains from Table 2's numbers, dissipativity
of every semi-active law, the LQR's Riccati cost against a Lyapunov
(covariance) computation, and closed-loop runs on the analytic linear model.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from linear_loop import random_road, run_loop

from controllers import CONTROLLER_NAMES, make_controller
from controllers.add import SHADDController, add_force, sh_add_force
from controllers.base import Controller, Observation
from controllers.lqr import LQRController, LQRWeights, design_lqr
from controllers.registry import ignores_damper
from controllers.skyhook import (
    GroundhookController,
    SkyhookController,
    corner_sprung_mass,
    ground_gain,
    groundhook_force,
    sky_gain,
    skyhook_force,
)
from models.linear import FullCarLinear
from models.params import VehicleParams

PARAMS = VehicleParams.paper()
corner = arrays(np.float64, 4, elements=st.floats(-2.0, 2.0, allow_nan=False))


def observation(
    *, ext_rate, body_vel, wheel_vel, body_acc, x=None, xdot=None, road=None
) -> Observation:
    return Observation(
        t=0.0,
        ext=np.zeros(4),
        ext_rate=np.asarray(ext_rate, dtype=float),
        body_vel=np.asarray(body_vel, dtype=float),
        wheel_vel=np.asarray(wheel_vel, dtype=float),
        body_acc=np.asarray(body_acc, dtype=float),
        x=np.zeros(7) if x is None else x,
        xdot=np.zeros(7) if xdot is None else xdot,
        road=np.zeros(4) if road is None else road,
    )


@functools.cache
def lqr() -> LQRController:
    return LQRController(PARAMS)


# --- registry ------------------------------------------------------------------------------


def test_registry_names() -> None:
    assert CONTROLLER_NAMES == (
        "passive", "fuzzy", "skyhook", "groundhook", "hybrid", "add", "sh_add", "lqr",
    )  # fmt: skip


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_every_controller_implements_the_protocol(name: str) -> None:
    ctl = make_controller(name, PARAMS)
    assert isinstance(ctl, Controller)
    assert ctl.name == name
    rng = np.random.default_rng(0)
    obs = observation(
        ext_rate=rng.normal(0, 0.2, 4),
        body_vel=rng.normal(0, 0.2, 4),
        wheel_vel=rng.normal(0, 0.3, 4),
        body_acc=rng.normal(0, 2.0, 4),
        x=rng.normal(0, 0.01, 7),
        xdot=rng.normal(0, 0.1, 7),
        road=rng.normal(0, 0.01, 4),
    )
    ctl.reset()
    u = ctl.command(obs)
    assert u.shape == (4,)
    assert np.all(np.isfinite(u))
    ctl.reset()
    np.testing.assert_array_equal(ctl.command(obs), u)  # pure: same observation, same force


def test_ignores_damper_is_a_class_attribute() -> None:
    """Issue 10: "ignores the damper axis" is defined once, on the controller class."""
    assert [n for n in CONTROLLER_NAMES if ignores_damper(n)] == ["passive", "lqr"]


def test_registry_errors_name_the_problem() -> None:
    with pytest.raises(ValueError, match=r"unknown controller 'sky'.*passive, fuzzy"):
        make_controller("sky", PARAMS)
    with pytest.raises(ValueError, match=r"controller 'skyhook': \[controller\] c_skyy: unknown"):
        make_controller("skyhook", PARAMS, c_skyy=1.0)
    with pytest.raises(ValueError, match=r"\[controller\] variant: input should be 'continuous'"):
        make_controller("skyhook", PARAMS, variant="fast")


def test_registry_passes_options() -> None:
    ctl = make_controller("skyhook", PARAMS, c_sky=1234.0, variant="on_off")
    np.testing.assert_array_equal(ctl.c_sky, 1234.0)
    assert ctl.variant == "on_off"


# --- gains ---------------------------------------------------------------------------------


def test_default_gains_by_hand() -> None:
    # Table 2: m1 = 876 kg, a = 0.945 m, b = 1.718 m, k_front = 12480 N/m,
    # k_rear = 15730 N/m, kt = 240000 N/m, m_wheel 153 / 85 kg.
    m_front = 876 * 1.718 / (2 * 2.663)
    m_rear = 876 * 0.945 / (2 * 2.663)
    np.testing.assert_allclose(corner_sprung_mass(PARAMS), [m_front, m_rear] * 2)
    sky = 2 * 0.7 * np.sqrt(np.array([12480 * m_front, 15730 * m_rear]))
    np.testing.assert_allclose(sky_gain(PARAMS), np.tile(sky, 2))
    ground = 2 * 0.3 * np.sqrt(np.array([(12480 + 240000) * 153, (15730 + 240000) * 85]))
    np.testing.assert_allclose(ground_gain(PARAMS), np.tile(ground, 2))


def test_passive_is_zero() -> None:
    obs = observation(ext_rate=np.ones(4), body_vel=np.ones(4), wheel_vel=-np.ones(4),
                      body_acc=np.ones(4))  # fmt: skip
    np.testing.assert_array_equal(make_controller("passive", PARAMS).command(obs), np.zeros(4))


# --- semi-active laws ----------------------------------------------------------------------

SEMI_ACTIVE = [
    ("skyhook", {}),
    ("skyhook", {"variant": "on_off"}),
    ("groundhook", {}),
    ("groundhook", {"variant": "on_off"}),
    ("hybrid", {}),
    ("hybrid", {"alpha": 0.2}),
    ("add", {}),
    ("sh_add", {}),
]


@pytest.mark.parametrize(("name", "options"), SEMI_ACTIVE)
@settings(max_examples=40, deadline=None)
@given(rate=corner, zv=corner, wv=corner, acc=corner)
def test_semi_active_laws_only_dissipate(name, options, rate, zv, wv, acc) -> None:
    ctl = make_controller(name, PARAMS, **options)
    u = ctl.command(observation(ext_rate=rate, body_vel=zv, wheel_vel=wv, body_acc=acc))
    assert np.all(u * rate <= 0.0)


def test_skyhook_formulas() -> None:
    c = np.array([1000.0, 2000.0, 3000.0, 4000.0])
    zv = np.array([0.3, 0.3, -0.2, 0.1])
    rate = np.array([0.1, -0.1, -0.5, 0.0])
    # on where z' d' > 0: corners 0 and 2
    np.testing.assert_allclose(skyhook_force(zv, rate, c), [-300.0, 0.0, 600.0, 0.0])
    np.testing.assert_allclose(skyhook_force(zv, rate, c, variant="on_off"), [-100, 0, 1500, 0])
    ctl = SkyhookController(PARAMS, c_sky=c)
    obs = observation(ext_rate=rate, body_vel=zv, wheel_vel=np.zeros(4), body_acc=np.zeros(4))
    np.testing.assert_allclose(ctl.command(obs), [-300.0, 0.0, 600.0, 0.0])


def test_groundhook_formulas() -> None:
    c = np.full(4, 1000.0)
    wv = np.array([0.3, 0.3, -0.2, 0.0])
    rate = np.array([-0.1, 0.1, 0.5, 0.2])
    # on where x_wheel' d' < 0: corners 0 and 2; u = c x_wheel' pushes the wheel down when it rises
    np.testing.assert_allclose(groundhook_force(wv, rate, c), [300.0, 0.0, -200.0, 0.0])
    np.testing.assert_allclose(groundhook_force(wv, rate, c, variant="on_off"), [100, 0, -500, 0])
    ctl = GroundhookController(PARAMS, c_ground=c)
    obs = observation(ext_rate=rate, body_vel=np.zeros(4), wheel_vel=wv, body_acc=np.zeros(4))
    np.testing.assert_allclose(ctl.command(obs), [300.0, 0.0, -200.0, 0.0])


def test_hybrid_blends_sky_and_ground() -> None:
    rng = np.random.default_rng(4)
    rate, zv, wv = rng.normal(size=(3, 4))
    obs = observation(ext_rate=rate, body_vel=zv, wheel_vel=wv, body_acc=np.zeros(4))
    sky = make_controller("skyhook", PARAMS).command(obs)
    ground = make_controller("groundhook", PARAMS).command(obs)
    np.testing.assert_allclose(make_controller("hybrid", PARAMS, alpha=1.0).command(obs), sky)
    np.testing.assert_allclose(make_controller("hybrid", PARAMS, alpha=0.0).command(obs), ground)
    np.testing.assert_allclose(
        make_controller("hybrid", PARAMS, alpha=0.25).command(obs), 0.25 * sky + 0.75 * ground
    )
    with pytest.raises(ValueError, match="alpha"):
        make_controller("hybrid", PARAMS, alpha=1.5)


def test_add_and_sh_add_switching() -> None:
    c = np.full(4, 1000.0)
    rate = np.array([0.1, 0.1, -0.1, -0.1])
    acc = np.array([2.0, -2.0, -2.0, 2.0])
    np.testing.assert_allclose(add_force(acc, rate, c), [-100.0, 0.0, 100.0, 0.0])
    alpha = np.full(4, 10.0)
    # |z''| < alpha |z'|: the skyhook rule decides (z' d' > 0 on corners 0 and 3)
    zv = np.array([1.0, -1.0, 1.0, -1.0])
    np.testing.assert_allclose(sh_add_force(zv, acc, rate, c, alpha), [-100.0, 0.0, 0.0, 100.0])
    # |z''| > alpha |z'|: the ADD rule decides
    high = sh_add_force(zv * 0.01, acc, rate, c, alpha)
    np.testing.assert_allclose(high, add_force(acc, rate, c))
    ctl = SHADDController(PARAMS, c_on=c, alpha=alpha)
    obs = observation(ext_rate=rate, body_vel=zv, wheel_vel=np.zeros(4), body_acc=acc)
    np.testing.assert_allclose(ctl.command(obs), [-100.0, 0.0, 0.0, 100.0])


# --- LQR -----------------------------------------------------------------------------------


def lyapunov_cost(design, k: np.ndarray, force_ref: float) -> float:
    """Stationary cost rate under unit-intensity road noise, for the feedback ``u = -K s``."""
    acl = design.a - design.b @ k
    assert np.max(np.linalg.eigvals(acl).real) < 0.0
    cov = scipy.linalg.solve_continuous_lyapunov(acl, -design.g @ design.g.T)
    out = design.cz - design.dz @ k
    weight = out.T @ (design.w[:, None] * out) + force_ref**-2 * k.T @ k
    return float(np.trace(weight @ cov))


def test_lqr_closed_loop_is_stable() -> None:
    design = lqr().design
    assert design.gain.shape == (4, 18)
    assert np.max(np.linalg.eigvals(design.closed_loop).real) < 0.0


def test_lqr_riccati_cost_equals_lyapunov_cost_and_is_minimal() -> None:
    # For u = -K s with road noise w of unit intensity, the cost rate is
    # trace(G' P G) at the optimum; computed independently from the closed-loop
    # covariance it must agree (rtol 1e-6: two well-conditioned linear solves),
    # and no other gain (passive K = 0, random perturbations) may do better.
    design = lqr().design
    force_ref = LQRWeights().force_ref
    optimum = float(np.trace(design.g.T @ design.riccati @ design.g))
    j_lqr = lyapunov_cost(design, design.gain, force_ref)
    assert j_lqr == pytest.approx(optimum, rel=1e-6)
    assert lyapunov_cost(design, np.zeros_like(design.gain), force_ref) > j_lqr
    rng = np.random.default_rng(9)
    for _ in range(5):
        k = design.gain * (1.0 + 0.05 * rng.standard_normal(design.gain.shape))
        assert lyapunov_cost(design, k, force_ref) > j_lqr


def test_lqr_command_is_full_state_feedback() -> None:
    rng = np.random.default_rng(1)
    x, xdot, road = rng.normal(size=7), rng.normal(size=7), rng.normal(size=4)
    obs = observation(ext_rate=np.zeros(4), body_vel=np.zeros(4), wheel_vel=np.zeros(4),
                      body_acc=np.zeros(4), x=x, xdot=xdot, road=road)  # fmt: skip
    expected = -lqr().design.gain @ np.concatenate((x, xdot, road))
    np.testing.assert_allclose(lqr().command(obs), expected, rtol=1e-12, atol=1e-9)


def test_lqr_rejects_bad_weights() -> None:
    with pytest.raises(ValueError, match="acc_ref"):
        LQRWeights(acc_ref=0.0)


def test_lqr_and_fuzzy_lower_body_acceleration_on_the_linear_model() -> None:
    # 10 s at 1 kHz on the analytic model (ZOH-exact), ideal force source.
    # Measured heave-acceleration RMS ratios to passive: LQR 0.48 on a random
    # road; the fuzzy controller 0.27 on the paper's 13 rad/s sine (the
    # paper's claim, under docs/paper.md's sign convention). Asserted at 0.6 and
    # 0.4: deterministic runs, margin for platform rounding, while a weaker
    # design or a wrong sign fails.
    dt, n = 1e-3, 10_000
    skip = 2_000  # transient
    random = random_road(n, dt, seed=21)
    t = np.arange(n) * dt
    delay = np.where([True, False, True, False], 0.0, PARAMS.rear_delay(20.0))
    sine = 0.02 * np.sin(13.0 * (t[:, None] - delay)) * (t[:, None] >= delay)

    def acc_rms(name: str, road: np.ndarray) -> float:
        result = run_loop(PARAMS, make_controller(name, PARAMS), road, dt)
        return float(np.sqrt(np.mean(result.body_acc[skip:] ** 2)))

    assert acc_rms("lqr", random) < 0.6 * acc_rms("passive", random)
    assert acc_rms("fuzzy", sine) < 0.4 * acc_rms("passive", sine)


def test_design_on_another_car_is_stable() -> None:
    params = PARAMS.replace(m_body=1200.0, k_front=20000.0, c_rear=1500.0)
    design = design_lqr(FullCarLinear(params), LQRWeights(acc_ref=0.5, force_ref=1000.0))
    assert np.max(np.linalg.eigvals(design.closed_loop).real) < 0.0
