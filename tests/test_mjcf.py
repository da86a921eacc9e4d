"""The MJCF model against VehicleParams and against the analytic linear model."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from helpers import linear_reference, mujoco_open_loop
from models.conventions import CORNERS
from models.linear import FullCarLinear
from models.mjcf import NAMES, build_mjcf
from models.params import VehicleParams
from sim.metrics import nrmse
from sim.mujoco_engine import MujocoCar, mujoco_modes
from sim.road import SineRoad


@pytest.fixture(scope="module")
def model(params: VehicleParams) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(build_mjcf(params))


def test_compiled_model_matches_the_parameters(model, params: VehicleParams) -> None:
    chassis = model.body(NAMES.chassis)
    assert chassis.mass[0] == params.m_body
    np.testing.assert_array_equal(chassis.inertia, [params.i_roll, params.i_pitch, params.i_yaw])
    np.testing.assert_array_equal(chassis.ipos, 0.0)  # inertia about the CG
    for i, corner in enumerate(CORNERS):
        assert model.body(NAMES.wheels[i]).mass[0] == params.wheel_mass[i]
        joint = model.joint(NAMES.joints[i])
        assert joint.type[0] == mujoco.mjtJoint.mjJNT_SLIDE
        np.testing.assert_array_equal(joint.axis, [0, 0, 1])
        strut = model.tendon(NAMES.struts[i]).id
        assert model.tendon_stiffness[strut] == params.k_susp[i]
        assert model.tendon_damping[strut] == params.c_susp[i]
        tyre = model.tendon(NAMES.tyres[i]).id
        assert model.tendon_stiffness[tyre] == params.k_tyre
        assert model.tendon_damping[tyre] == 0.0  # the paper's tyres are undamped
        actuator = model.actuator(NAMES.actuators[i])
        assert actuator.trntype[0] == mujoco.mjtTrn.mjTRN_TENDON
        assert actuator.trnid[0] == strut
        assert actuator.gear[0] == -1.0
        assert model.body(NAMES.roads[i]).mocapid[0] == i
        assert corner in NAMES.roads[i]
    assert model.body_mass.sum() == pytest.approx(params.m_body + params.wheel_mass.sum())
    np.testing.assert_array_equal(model.opt.gravity, [0, 0, -params.gravity])
    # Visual geoms carry no mass and collide with nothing.
    assert not model.geom_contype.any() and not model.geom_conaffinity.any()


def test_every_element_is_named(model) -> None:
    for kind, count in [
        (mujoco.mjtObj.mjOBJ_BODY, model.nbody),
        (mujoco.mjtObj.mjOBJ_JOINT, model.njnt),
        (mujoco.mjtObj.mjOBJ_SITE, model.nsite),
        (mujoco.mjtObj.mjOBJ_TENDON, model.ntendon),
        (mujoco.mjtObj.mjOBJ_ACTUATOR, model.nu),
        (mujoco.mjtObj.mjOBJ_SENSOR, model.nsensor),
        (mujoco.mjtObj.mjOBJ_GEOM, model.ngeom),
    ]:
        names = [mujoco.mj_id2name(model, kind, i) for i in range(count)]
        assert all(names[1 if kind == mujoco.mjtObj.mjOBJ_BODY else 0 :]), kind


def test_design_pose_is_the_static_equilibrium(params: VehicleParams) -> None:
    """With the preload, gravity is balanced at the design ride height: qacc ~ 0.

    1e-9 m/s^2 is rounding on forces of ~4 kN over ~100 kg.
    """
    car = MujocoCar(params)
    np.testing.assert_allclose(car.data.qacc, 0.0, atol=1e-9)
    np.testing.assert_allclose(car.coords(), 0.0, atol=1e-15)


def _settle(car: MujocoCar, seconds: float = 12.0) -> None:
    """Add damping to every DOF (an equilibrium does not depend on damping) and settle.

    5 kN s/m (kN m s/rad) puts every mode between 0.3 and 1 of critical damping.
    """
    car.model.dof_damping[:] += 5e3
    for _ in range(round(seconds / car.timestep)):
        car.step()
    assert np.abs(car.data.qvel).max() < 1e-8


def test_static_sag_matches_the_analytic_deflection(params: VehicleParams, linear) -> None:
    """Unloaded springs at design height: the car sinks by K^-1 F_g within 0.1 %.

    The only modelling difference is geometric: MuJoCo lowers a corner by
    a sin(pitch) where the linear model has a * pitch; at the paper's 0.05 rad
    static pitch that is 4e-4 of the pitch sag.
    """
    car = MujocoCar(params, preload=False)
    _settle(car)
    xs = linear.static_deflection()
    measured = car.coords()
    for i in (0, 2, 3, 4, 5, 6):
        assert measured[i] == pytest.approx(xs[i], rel=1e-3), i
    assert abs(measured[1]) < 1e-12
    np.testing.assert_allclose(car.extension(), linear.T @ xs, rtol=1e-3)


def test_constant_damper_force_gives_k_inverse_b_u(params: VehicleParams, linear) -> None:
    """A constant actuator force moves the equilibrium by K^-1 B u (1e-4 of the largest).

    The forces are chosen unequal so that heave, roll, pitch and every wheel move.
    The displacements are ~2 cm and ~1e-2 rad, where MuJoCo's exact geometry
    differs from the linear model's by ~1e-6 relative (measured 5e-6).
    """
    u = np.array([300.0, -150.0, 100.0, 250.0])
    car = MujocoCar(params)
    car.set_force(u)
    _settle(car)
    expected = linear.deflection_under_force(u)
    np.testing.assert_allclose(car.coords(), expected, rtol=0, atol=1e-4 * np.abs(expected).max())


def test_linearised_modes_match_the_linear_model(params: VehicleParams, linear) -> None:
    """mjd_transitionFD about equilibrium: frequencies and damping ratios within 0.2 %.

    The issue's floor is 0.5 %. What differs is the Euler transition at the
    1e-4 s linearisation step, O(omega dt) on the damping of the 8.7 Hz rear
    wheel modes: measured 2.4e-4 on frequency, 5.8e-4 on damping ratio.
    """
    for ours, theirs in zip(linear.modes(), mujoco_modes(params), strict=True):
        assert ours.label == theirs.label
        assert theirs.freq_hz == pytest.approx(ours.freq_hz, rel=2e-3)
        assert theirs.damping_ratio == pytest.approx(ours.damping_ratio, rel=2e-3)


def test_vertical_dofs_decouple_from_horizontal_ones(params: VehicleParams) -> None:
    """At equilibrium x, y and yaw do not enter the seven vertical DOFs (first order)."""
    car = MujocoCar(params, timestep=1e-3, integrator="Euler")
    assert car.coupling_to_horizontal() < 1e-8


@settings(max_examples=8, deadline=None)
@given(
    m_body=st.floats(500.0, 2000.0),
    k_front=st.floats(8e3, 4e4),
    c_rear=st.floats(200.0, 3000.0),
    a=st.floats(0.8, 1.6),
    track_rear=st.floats(1.3, 1.7),
)
def test_modes_agree_for_other_vehicles(
    m_body: float, k_front: float, c_rear: float, a: float, track_rear: float
) -> None:
    """The agreement is structural, not tuned to Table 2."""
    p = VehicleParams.paper().replace(
        m_body=m_body, k_front=k_front, c_rear=c_rear, a=a, track_rear=track_rear
    )
    for ours, theirs in zip(FullCarLinear(p).modes(), mujoco_modes(p), strict=True):
        assert theirs.freq_hz == pytest.approx(ours.freq_hz, rel=5e-3)
        assert theirs.damping_ratio == pytest.approx(ours.damping_ratio, rel=5e-3)


@pytest.mark.parametrize("antisymmetric", [False, True], ids=["paper_road", "antisymmetric"])
def test_time_domain_matches_the_linear_model(params, linear, antisymmetric: bool) -> None:
    """10 s of the paper's road, passive: NRMSE <= 0.2 % on every signal (floor: 1 %).

    RK4 with the road held at each step's midpoint is second order in the
    road input; at 1 ms the worst measured error is 1.4e-4 (paper road) and
    3.9e-4 (antisymmetric). 0.2 % leaves 5x for rounding and platform
    differences while still catching a first-order road timing (8 %).
    """
    road = SineRoad(params, antisymmetric=antisymmetric)
    t, x = mujoco_open_loop(MujocoCar(params), road, 10.0)
    ref = linear_reference(linear, road, t)
    q = road.heights(t)
    # An antisymmetric road moves only roll and the wheels; heave and pitch stay ~0.
    signals = {"roll": 1} if antisymmetric else {"heave": 0, "pitch": 2}
    for name, i in signals.items():
        assert nrmse(x[:, i], ref[:, i]) <= 2e-3, name
    ext, ext_ref = x @ linear.T.T, ref @ linear.T.T
    for i, corner in enumerate(CORNERS):
        assert nrmse(ext[:, i], ext_ref[:, i]) <= 2e-3, f"extension {corner}"
        assert nrmse(q[:, i] - x[:, 3 + i], q[:, i] - ref[:, 3 + i]) <= 2e-3, f"tyre {corner}"
    if not antisymmetric:
        assert np.abs(x[:, 1]).max() < 1e-12  # a symmetric road excites no roll


def test_a_hill_the_car_follows_matches_the_linear_model() -> None:
    """The 2 m hill of ``scenarios/hill_fuzzy_mr.toml`` (100 times the paper road's
    amplitude): MuJoCo's car, lifted 2 m, against the linear model, which is the same
    at any height. Passive, NRMSE <= 0.25 % on every signal (measured 0.131 %, the
    extensions: the travel stays within 4.6 cm and the tyres on the road, so only
    MuJoCo's corner geometry differs from the linear model's; twice that leaves room
    for another platform's rounding); fuzzy through the MR damper <= 2 % (measured
    1.50 %: the switching command turns the same geometry into a larger difference;
    reproduce's floor for a controlled run is 3 %)."""
    from pathlib import Path

    from sim.metrics import crosscheck
    from sim.scenario import Scenario, simulate

    hill = Scenario.from_toml(
        Path(__file__).resolve().parent.parent / "scenarios/hill_fuzzy_mr.toml"
    )
    for scenario, floor in ((hill.replace(controller="passive", damper="ideal"), 2.5e-3),
                            (hill, 2e-2)):  # fmt: skip
        mujoco_run, linear_run = simulate(scenario, "mujoco"), simulate(scenario, "linear")
        assert mujoco_run.x[:, 0].max() > 2.0  # the body over the top of the hill
        errors = crosscheck(mujoco_run, linear_run, settle=0.0)
        assert max(errors.values()) <= floor, errors


def test_free_chassis_does_not_wander(params: VehicleParams) -> None:
    """10 s of the paper's road and an antisymmetric one: drift <= 0.1 mm, yaw <= 1e-6 rad.

    The issue's floors are 1 mm and 1e-4 rad; the tendons hang the chassis
    like a pendulum, so only second-order effects push it sideways (measured:
    5e-6 m and 5e-8 rad on the antisymmetric road).
    """
    for antisymmetric in (False, True):
        car = MujocoCar(params)
        mujoco_open_loop(car, SineRoad(params, antisymmetric=antisymmetric), 10.0)
        drift, yaw = car.horizontal_drift()
        assert np.hypot(*drift) <= 1e-4
        assert abs(yaw) <= 1e-6


def test_physics_model_holds_physics_only(model) -> None:
    """No geoms, materials, textures, meshes, lights or cameras, MuJoCo's default
    offscreen buffer (640x480); the renderer adds the look to its own spec."""
    assert model.ngeom == model.nmat == model.ntex == model.nmesh == 0
    assert model.nlight == model.ncam == 0
    assert (model.vis.global_.offwidth, model.vis.global_.offheight) == (640, 480)


def test_every_named_element_is_accessible(model, params: VehicleParams) -> None:
    """Each name of NAMES resolves, and the stop stages are tendons on the strut's sites."""
    for i in range(len(CORNERS)):
        for name in (NAMES.wheels[i], NAMES.roads[i]):
            model.body(name)
        model.joint(NAMES.joints[i])
        for name in (NAMES.tyres[i], NAMES.struts[i], *NAMES.bump_stops(i),
                     *NAMES.rebound_stops(i)):  # fmt: skip
            model.tendon(name)
        for name in (NAMES.actuators[i], NAMES.tyre_dampers[i]):
            model.actuator(name)
        for name in (NAMES.corner_sites[i], NAMES.hub_sites[i], NAMES.strut_anchor_sites[i],
                     NAMES.contact_sites[i]):  # fmt: skip
            model.site(name)
        tyre = model.tendon(NAMES.tyres[i]).id
        assert model.tendon_lengthspring[tyre, 1] >= 10.0  # the dead band: no force when lifted
    model.body(NAMES.chassis)
    model.joint(NAMES.free_joint)
    model.site(NAMES.imu)


def test_build_mjcf_text_compiles_to_the_spec_model(params: VehicleParams) -> None:
    """The text is the spec's ``to_xml``, which writes 6 significant digits (MuJoCo's XML
    writer): the text model matches the spec model to 5e-6 relative (the plants compile
    the spec itself, at full precision)."""
    from models.mjcf import build_spec

    from_text = mujoco.MjModel.from_xml_string(build_mjcf(params))
    from_spec = build_spec(params).compile()
    for field in ("body_mass", "body_inertia", "tendon_stiffness", "tendon_damping",
                  "tendon_lengthspring", "actuator_gear", "qpos0"):  # fmt: skip
        np.testing.assert_allclose(getattr(from_text, field), getattr(from_spec, field),
                                   rtol=5e-6, atol=1e-15)  # fmt: skip
