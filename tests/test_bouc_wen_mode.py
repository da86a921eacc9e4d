"""The Bouc-Wen ``mr`` damper mode: fast path against its reference, the inverse, the
state against LSODA, and a closed-loop run with a device file."""

from __future__ import annotations

import math

import numpy as np
import pytest

from models.bouc_wen_mode import BoucWenDamperMode
from models.device import load_device
from models.mr_damper import SpencerBoucWen, SpencerParams

PARAMS = SpencerParams.published()
U_MAX = 2.25  # Spencer et al.'s largest test voltage


def test_fast_path_matches_the_numpy_reference() -> None:
    # Random demands and rates (harsher than any road): the plain-float path
    # and the numpy/Brent reference agree to rounding (measured 1e-12 N).
    rng = np.random.default_rng(0)
    fast, slow = BoucWenDamperMode(PARAMS, u_max=U_MAX), BoucWenDamperMode(PARAMS, u_max=U_MAX)
    for _ in range(300):
        u_cmd, rate = rng.normal(0.0, 800.0, 4), rng.normal(0.0, 0.2, 4)
        f1, i1 = fast.deliver(u_cmd, rate, 1e-3)
        f2, i2 = slow.deliver_reference(u_cmd, rate, 1e-3)
        np.testing.assert_allclose(f1, f2, rtol=1e-9, atol=1e-7)
        np.testing.assert_allclose(i1, i2, rtol=1e-9, atol=1e-12)


def test_inverse_realises_any_force_in_the_band_and_saturates_outside() -> None:
    rng = np.random.default_rng(1)
    mode = BoucWenDamperMode(PARAMS, u_max=U_MAX)
    checked = 0
    for _ in range(200):
        mode.deliver(rng.normal(0.0, 800.0, 4), rng.normal(0.0, 0.2, 4), 1e-3)
        for x, y, z, _u in mode._state:
            v = rng.normal(0.0, 0.2)
            lo, hi = mode._force_at(0.0, x, y, z, v), mode._force_at(U_MAX, x, y, z, v)
            desired = lo + rng.uniform() * (hi - lo)
            u = mode._command(desired, x, y, z, v)
            # the quadratic's root: exact to rounding of forces ~1 kN
            assert mode._force_at(u, x, y, z, v) == pytest.approx(desired, abs=1e-6)
            beyond = hi + 10.0 * (hi - lo)
            assert mode._command(beyond, x, y, z, v) == U_MAX
            assert mode._command(lo - 10.0 * (hi - lo), x, y, z, v) == 0.0
            checked += 1
    assert checked == 800


@pytest.mark.parametrize(("dt", "bar"), [(2e-4, 3e-3), (1e-3, 1e-2)])
def test_state_against_lsoda_at_full_voltage(dt: float, bar: float) -> None:
    # The command held at u_max from rest (filter from 0 V), 2.5 Hz 15 mm
    # (Spencer et al.'s test); the runner holds the rate over each step, so
    # the mode sees it at the step's middle. Reference: SpencerBoucWen.simulate
    # (LSODA), minus the preload k1 x0 the mode leaves out. Measured 1.5e-3
    # (dt 0.2 ms) and 5.1e-3 (dt 1 ms, the loop's rate: the held rate) of the
    # RMS force; bars about twice those.
    mode = BoucWenDamperMode(PARAMS, u_max=U_MAX)
    mode._command = lambda *_: U_MAX
    w, amp = 2 * math.pi * 2.5, 0.015
    steps = round(0.8 / dt)
    t_end = (np.arange(steps) + 1) * dt
    rate = amp * w * np.cos(w * (t_end - dt / 2))
    forces = np.array([mode.deliver(np.zeros(4), np.full(4, r), dt)[0][0] for r in rate])
    ref = SpencerBoucWen(PARAMS).simulate(
        np.concatenate([[0.0], t_end]), lambda s: amp * math.sin(w * s),
        lambda s: amp * w * math.cos(w * s), U_MAX, u0=0.0,
    )  # fmt: skip
    expected = -(ref.force[1:] + PARAMS.k1 * PARAMS.x0)
    err = np.sqrt(np.mean((forces - expected) ** 2)) / np.sqrt(np.mean(expected**2))
    assert err < bar
    assert mode.current[0] == pytest.approx(U_MAX * (1 - math.exp(-PARAMS.eta * 0.8)), rel=1e-9)


def _device_file(tmp_path) -> str:
    lines = ['model = "bouc-wen"', 'input = "voltage"', "[params]"]
    lines += [f"{k} = {float(v)!r}" for k, v in vars(PARAMS).items()] + [f"u_max = {U_MAX}"]
    path = tmp_path / "spencer.toml"
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def test_closed_loop_with_a_bouc_wen_device_file(tmp_path) -> None:
    from sim.scenario import Scenario, simulate

    device = load_device(_device_file(tmp_path))
    assert device.params == PARAMS and len(device.sha256) == 64
    scenario = Scenario(
        controller="skyhook", damper="mr", engine="linear", duration=2.0, settle=0.5
    )
    traj = simulate(scenario, damper=device.damper())
    assert traj.meta["damper"] == "mr"
    assert np.all((traj.current >= 0.0) & (traj.current <= U_MAX))
    # The hysteretic device stores a little energy (k0, k1) but dissipates on
    # average: mean power u d' clearly negative at every corner.
    power = np.mean(traj.force * traj.ext_rate, axis=0)
    assert np.all(power < -1.0), power

    # The same closed loop with the reference path: the same trajectory to
    # rounding amplified by 3000 steps of feedback (bar 1e-6 of the force RMS).
    class Reference(BoucWenDamperMode):
        deliver = BoucWenDamperMode.deliver_reference

    ref = simulate(scenario, damper=Reference(device.params, u_max=device.u_max))
    scale = np.sqrt(np.mean(traj.force**2))
    np.testing.assert_allclose(traj.force, ref.force, rtol=0, atol=1e-6 * scale)
