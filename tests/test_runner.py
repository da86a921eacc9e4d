"""The runners: both plants agree, ZOH, reproducibility, divergence and bad input."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.base import Observation
from helpers import linear_reference
from models.conventions import Coord, Corner
from models.damper import make_damper
from models.linear import body_corner_matrix
from sim.linear_engine import LinearCar, discretise
from sim.metrics import crosscheck
from sim.mujoco_engine import MujocoCar
from sim.road import SineRoad
from sim.runner import SimulationDiverged, Trajectory, check_timestep, run
from sim.scenario import Scenario, simulate


class Constant:
    """A controller that asks for a fixed force (test double)."""

    name = "constant"

    def __init__(self, force) -> None:
        self.force = np.asarray(force, dtype=float)
        self.calls = 0

    def reset(self) -> None:
        self.calls = 0

    def command(self, obs: Observation) -> np.ndarray:
        self.calls += 1
        return self.force


class NegativeDamper:
    """u = +c d': feeds energy in; in ideal mode it must blow up (test double)."""

    name = "negative"

    def reset(self) -> None:
        pass

    def command(self, obs: Observation) -> np.ndarray:
        return 5000.0 * obs.ext_rate


def test_exact_discretisation_against_scipy(params, linear) -> None:
    """LinearCar over the paper's road against DOP853 at rtol 1e-10: 1e-4 of full scale.

    The plant is discretised exactly (see the scalar test below); what differs
    is the road: its first-order hold shrinks a sine by ``w^2 dt^2 / 12``
    (1.4e-5 at 13 rad/s and 1 ms), and the rear wheels' start at
    ``(a + b) / v`` falls inside a step. Measured: 3.9e-5.
    """
    road = SineRoad(params)
    traj = run(LinearCar(params), Constant([0, 0, 0, 0]), make_damper("ideal"), road, duration=3.0)
    ref = linear_reference(linear, road, traj.t)
    moving = [0, 2, 3, 4, 5, 6]  # roll stays at rounding level on this symmetric road
    scale = np.abs(ref[:, moving]).max(axis=0)
    assert (np.abs(traj.x[:, moving] - ref[:, moving]) / scale).max() < 1e-4


def test_discretise_recovers_a_scalar_system() -> None:
    """x' = -x + w, w = t: closed form x(dt) = dt - 1 + e^-dt from rest."""
    phi, g0, g1 = discretise(np.array([[-1.0]]), np.array([[1.0]]), 0.1)
    assert phi[0, 0] == pytest.approx(np.exp(-0.1))
    x1 = g0[0, 0] * 0.0 + g1[0, 0] * 0.1  # w goes from 0 to 0.1 over the step
    assert x1 == pytest.approx(0.1 - 1 + np.exp(-0.1), rel=1e-12)


@pytest.mark.parametrize(
    ("controller", "damper", "floor"),
    [
        ("passive", "ideal", 0.01),
        ("fuzzy", "ideal", 0.03),
        ("skyhook", "clipped", 0.03),
        ("add", "clipped", 0.03),  # reads body acceleration: the plants must agree on it
        ("sh_add", "mr", 0.03),
        ("lqr", "ideal", 0.03),
    ],
)
def test_engines_agree_in_closed_loop(controller: str, damper: str, floor: float) -> None:
    """The same controller object type on both plants: NRMSE within the issue's floors."""
    scenario = Scenario(controller=controller, damper=damper, duration=6.0, settle=1.0)
    errors = crosscheck(simulate(scenario), simulate(scenario, engine="linear"), settle=1.0)
    assert max(errors.values()) <= floor, errors


def test_zero_order_hold_at_the_control_rate(params) -> None:
    """At 100 Hz control and 1 ms steps the controller runs once per 10 steps."""
    ctl = Constant([10.0, 20.0, 30.0, 40.0])
    traj = run(MujocoCar(params), ctl, make_damper("ideal"), SineRoad(params),
               duration=0.5, control_period=0.01)  # fmt: skip
    assert ctl.calls == 50
    np.testing.assert_array_equal(traj.force, np.tile([10.0, 20.0, 30.0, 40.0], (500, 1)))
    scenario = Scenario(controller="skyhook", damper="ideal", duration=0.5, settle=0.1,
                        control_rate=100.0)  # fmt: skip
    cmd = simulate(scenario).force_cmd
    blocks = cmd.reshape(50, 10, 4)
    np.testing.assert_array_equal(blocks, np.repeat(blocks[:, :1], 10, axis=1))


def test_seeded_random_road_is_bit_identical() -> None:
    scenario = Scenario(
        controller="fuzzy", damper="mr", duration=2.0, settle=0.5,
        road={"type": "iso8608", "road_class": "C", "speed": 20.0, "seed": 5,
              "correlation": 0.0, "dx": 0.05},
    )  # fmt: skip
    a, b = simulate(scenario), simulate(scenario)
    for name in ("x", "xdot", "xddot", "force", "current"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    other = simulate(scenario.replace(road=dict(scenario.road, seed=6)))
    assert not np.array_equal(a.x, other.x)


def test_ideal_negative_damping_diverges_with_a_clear_message(params) -> None:
    with pytest.raises(SimulationDiverged, match=r"diverged at t = \d+\.\d+ s.*ideal force source"):
        run(MujocoCar(params), NegativeDamper(), make_damper("ideal"), SineRoad(params),
            duration=10.0, meta={"damper": "ideal"})  # fmt: skip


def test_nan_road_is_caught(params) -> None:
    class NanRoad:
        def heights(self, t):
            h = SineRoad(params).heights(t)
            h[np.asarray(t) > 0.2] = np.nan
            return h

    for plant in (MujocoCar(params), LinearCar(params)):
        with pytest.raises(ValueError, match=r"road height is not finite .* at t = 0\.20"):
            run(plant, Constant([0, 0, 0, 0]), make_damper("ideal"), NanRoad(), duration=1.0)


def test_nan_force_is_caught(params) -> None:
    for plant in (MujocoCar(params), LinearCar(params)):
        with pytest.raises(SimulationDiverged, match="force became NaN"):
            run(plant, Constant([0, np.nan, 0, 0]), make_damper("ideal"), SineRoad(params),
                duration=1.0)  # fmt: skip


def test_coarse_timestep_is_refused(params) -> None:
    with pytest.raises(ValueError, match=r"too coarse for the rear wheel tramp mode at 8\.71 Hz"):
        check_timestep(params, 0.01)
    check_timestep(params, 0.005)  # 23 steps per period: accepted
    with pytest.raises(ValueError, match="too coarse"):
        run(LinearCar(params, timestep=0.01), Constant([0] * 4), make_damper("ideal"),
            SineRoad(params), duration=1.0)  # fmt: skip


def test_bad_control_period_is_refused(params) -> None:
    with pytest.raises(ValueError, match="multiple of the timestep"):
        run(LinearCar(params), Constant([0] * 4), make_damper("ideal"), SineRoad(params),
            duration=1.0, control_period=0.0015)  # fmt: skip


def test_observation_fast_path_equals_the_accessors(params) -> None:
    """MujocoCar.observe (one matrix product, first order in the angles) against the
    exact accessors, mid-run with roll excited.

    The map is exact to first order; what is left is third order in the angles
    (``2 sin(theta/2) = theta - theta^3/24`` and the roll-pitch cross terms):
    bounded here by ``theta^3 / 4`` rad and, on arms under 2 m, ``theta^3 / 2`` m
    (measured: 5e-9 rad and 1.9e-8 m at 5e-3 rad). Rates share MuJoCo's
    body-frame angular velocity, so they agree to rounding.
    """
    car = MujocoCar(params)
    run(car, NegativeDamper(), make_damper("clipped"), SineRoad(params, antisymmetric=True),
        duration=1.0)  # fmt: skip
    obs = car.observe(1.0, np.zeros(4))
    angles = np.abs(car.coords()[1:3]).max()
    assert angles > 1e-3  # the state really is off-design (roll excited)
    np.testing.assert_allclose(obs.x, car.coords(), rtol=0, atol=angles**3 / 4)
    np.testing.assert_allclose(obs.ext, car.extension(), rtol=0, atol=angles**3 / 2)
    np.testing.assert_allclose(obs.xdot, car.coord_rates(), rtol=0, atol=1e-14)
    np.testing.assert_allclose(obs.ext_rate, car.extension_rate(), rtol=0, atol=1e-14)
    np.testing.assert_allclose(obs.body_acc, body_corner_matrix(params) @ car.coord_accels(),
                               rtol=0, atol=1e-12)  # fmt: skip


def test_dissipative_modes_never_deliver_power() -> None:
    """Clipped and MR dampers on a random road under the fuzzy controller: u d' <= 0 always.

    The fuzzy rule table asks for active power much of the time (docs/paper.md),
    so this is a real test of the damper modes inside the runner.
    """
    for damper in ("clipped", "mr"):
        scenario = Scenario(
            controller="fuzzy", damper=damper, duration=5.0, settle=0.5,
            road={"type": "iso8608", "road_class": "D", "speed": 20.0, "seed": 11,
                  "correlation": 0.0, "dx": 0.05},
        )  # fmt: skip
        traj = simulate(scenario)
        power = traj.force * traj.ext_rate
        assert power.max() <= 0.0, damper
        demanded = traj.force_cmd * traj.ext_rate
        assert (demanded > 0).mean() > 0.1  # the controller did ask for power


def test_trajectory_round_trip(tmp_path, params) -> None:
    traj = simulate(Scenario(controller="fuzzy", damper="mr", duration=0.5, settle=0.1))
    path = traj.save(tmp_path / "run.npz")
    back = Trajectory.load(path)
    np.testing.assert_array_equal(back.x, traj.x)
    np.testing.assert_array_equal(back.current, traj.current)
    assert back.params == traj.params and back.meta == traj.meta
    assert list(tmp_path.iterdir()) == [path]  # no temporary left behind
    (tmp_path / "junk.npz").write_text("not a trajectory")
    with pytest.raises(ValueError, match="not a saved trajectory"):
        Trajectory.load(tmp_path / "junk.npz")
    (tmp_path / "cut.npz").write_bytes(path.read_bytes()[:2000])  # a truncated file
    with pytest.raises(ValueError, match="not a saved trajectory"):
        Trajectory.load(tmp_path / "cut.npz")
    with pytest.raises(ValueError, match="read-only"):
        traj.x[0, 0] = 1.0  # frozen all the way down


def test_both_plants_record_the_step_average_acceleration(params) -> None:
    """``xddot[k] = (xdot[k+1] - xdot[k]) / dt`` on both plants (RK4's qacc is that average)."""
    for plant in (MujocoCar(params), LinearCar(params)):
        traj = run(plant, Constant([50.0, -20.0, 0.0, 10.0]), make_damper("ideal"),
                   SineRoad(params), duration=1.0)  # fmt: skip
        average = np.diff(traj.xdot, axis=0) / plant.timestep
        scale = np.abs(average).max()
        np.testing.assert_allclose(traj.xddot[:-1], average, rtol=0, atol=1e-9 * scale)


_LIMIT = 0.5  # RUNAWAY_EXTENSION and RUNAWAY_ANGLE (asserted below)


@pytest.mark.parametrize(
    ("field", "index", "value", "cause"),
    [("ext", Corner.FR, np.nan, "the state became NaN or infinite"),
     ("ext", Corner.FL, -0.6, "a suspension extension reached 0.6 m"),
     ("ext", Corner.FL, _LIMIT, "a suspension extension reached 0.5 m"),  # the limit itself is out
     ("ext", Corner.FL, np.nextafter(_LIMIT, 0.0), None),  # just inside: no runaway
     ("x", Coord.ROLL, 0.7, "roll or pitch reached 0.7 rad"),
     ("x", Coord.PITCH, -_LIMIT, "roll or pitch reached 0.5 rad"),
     ("x", Coord.HEAVE, np.nextafter(-_LIMIT, 0.0), None),
     ("x", Coord.WHEEL_RR, np.nan, "the state became NaN or infinite"),
     ("force", Corner.RR, np.inf, "the damper force became NaN or infinite"),
     ("force", Corner.FL, np.nan, "the damper force became NaN or infinite")],
)  # fmt: skip
def test_runaway_trips_on_a_limit_nan_or_infinity_and_names_the_cause(field, index, value, cause):
    """The cheap test of :func:`sim.runner.runaway` (chained comparisons on floats) trips
    where numpy's ``abs(...).max() < limit`` fails, at the limit, NaN and infinity
    included, and the message then names that cause (never the plant's empty words)."""
    from sim.runner import RUNAWAY_ANGLE, RUNAWAY_EXTENSION, runaway

    assert RUNAWAY_EXTENSION == RUNAWAY_ANGLE == _LIMIT
    car = LinearCar(Scenario().vehicle)
    obs = car.observe(0.0, np.zeros(4))
    force = np.zeros(4)
    assert runaway(car, obs, force, np.zeros(4), 0.0, "ideal") == ""
    arrays = {"ext": obs.ext.copy(), "x": obs.x.copy(), "force": force}
    arrays[field][index] = value
    within = (
        np.abs(arrays["ext"]).max() < RUNAWAY_EXTENSION
        and np.abs(arrays["x"]).max() < RUNAWAY_ANGLE
        and np.abs(arrays["force"]).max() < np.inf
    )
    assert within == (cause is None)  # the numpy form agrees
    tripped = obs._replace(ext=arrays["ext"], x=arrays["x"])
    problem = runaway(car, tripped, arrays["force"], np.zeros(4), 0.25, "ideal")
    if cause is None:
        assert problem == ""
    else:
        assert problem.startswith(f"simulation diverged at t = 0.250 s: {cause}"), problem


@pytest.mark.parametrize(
    ("coord", "value", "road", "tripped"),
    [(Coord.HEAVE, 0.6, [0.6] * 4, False),  # on a 0.6 m hill: where the hill puts it
     (Coord.HEAVE, 0.6, [0.0] * 4, True),  # 0.6 m above a flat road
     (Coord.HEAVE, 0.6, [0.2, 0.2, 0.0, 0.0], True),  # 0.5 above the mean: the limit is out
     (Coord.WHEEL_FL, 0.45, [0.0, -0.2, -0.2, -0.2], True),  # 0.6 m above the mean
     (Coord.WHEEL_RR, -0.3, [-0.7] * 4, False),  # in a 0.7 m dip, 0.4 m above its floor
     (Coord.PITCH, 0.45, [3.0] * 4, False),  # angles are not measured from the road
     (Coord.ROLL, 0.55, [0.55] * 4, True)],
)  # fmt: skip
def test_runaway_measures_heave_and_wheels_from_the_road(coord, value, road, tripped):
    """Heave and wheels are bounded from their static heights over the road (the mean
    under the four wheels), roll and pitch as they are; the float test and the
    diagnosis agree, and the message says where the coordinate was measured from."""
    from sim.runner import road_relative, runaway

    car = LinearCar(Scenario().vehicle)
    obs = car.observe(0.0, np.zeros(4))
    road = np.array(road)
    x = np.zeros(7)
    x[Coord.HEAVE], x[3:] = road.mean(), road  # the body and each wheel on the road
    x[coord] = value
    ext = np.zeros(4)  # the tyres' deflections stay under 0.5 m in every case
    problem = runaway(car, obs._replace(x=x, ext=ext), np.zeros(4), road, 0.5, "ideal")
    assert bool(problem) == tripped == bool(np.abs(road_relative(x, road)).max() >= _LIMIT)
    if tripped and coord not in (Coord.ROLL, Coord.PITCH):
        assert "from its static height over the road" in problem, problem


class ArraysOnly:
    """A controller seen through ``command`` alone: the runner takes its reference loop."""

    def __init__(self, inner) -> None:
        self.inner, self.name = inner, inner.name

    def reset(self) -> None:
        self.inner.reset()

    def command(self, obs: Observation) -> np.ndarray:
        return self.inner.command(obs)


class NegativeCorners(NegativeDamper):
    """:class:`NegativeDamper` on floats as well (a CornerLaw that self-excites)."""

    def command_corners(self, ext, ext_rate):
        return [5000.0 * v for v in ext_rate]


TRAJECTORY_FIELDS = ("x", "xdot", "xddot", "ext", "ext_rate", "force_cmd", "force", "current",
                     "tyre_force", "stop_force")  # fmt: skip


@pytest.mark.parametrize("plant", [MujocoCar, LinearCar])
@pytest.mark.parametrize(
    ("controller", "damper", "topology", "control_period"),
    [("fuzzy", "mr", "parallel", 0.001), ("fuzzy", "mr", "parallel", 0.003),
     ("fuzzy", "ideal", "parallel", 0.001), ("fuzzy", "clipped", "parallel", 0.002),
     ("fuzzy", "mr", "replace", 0.001), ("passive", "ideal", "parallel", 0.001),
     ("passive", "mr", "replace", 0.001)],
)  # fmt: skip
def test_the_float_path_equals_the_reference_loop(
    plant, controller, damper, topology, control_period
):
    """The float loop (a CornerLaw through a CornerDamper) against the array loop on
    the same car, road and controller: the same trajectory bit for bit, over a
    random road that reaches the stops and lifts the wheels (on MuJoCo)."""
    from sim.runner import _has_corner_path

    scenario = Scenario(
        controller=controller, damper=damper, topology=topology, duration=2.0, settle=0.5,
        road={"type": "iso8608", "road_class": "D", "speed": 20.0, "seed": 3},
    )  # fmt: skip
    road = scenario.make_road()
    runs = {}
    for path in ("floats", "arrays"):
        ctrl = scenario.make_controller()
        ctrl = ctrl if path == "floats" else ArraysOnly(ctrl)
        passive = topology == "parallel"
        car, dmp = plant(scenario.vehicle, passive_damping=passive), scenario.make_damper()
        assert _has_corner_path(car, ctrl, dmp) == (path == "floats")
        runs[path] = run(car, ctrl, dmp, road, duration=2.0, control_period=control_period)
    for name in TRAJECTORY_FIELDS:
        np.testing.assert_array_equal(getattr(runs["floats"], name), getattr(runs["arrays"], name),
                                      err_msg=name)  # fmt: skip
    if plant is MujocoCar:
        assert (runs["floats"].stop_force != 0.0).any() or (runs["floats"].tyre_force == 0.0).any()


def test_the_float_path_diverges_where_the_reference_loop_does(params) -> None:
    """A self-exciting CornerLaw in ideal mode: both loops stop at the same check with
    the same message."""
    messages = []
    for ctrl in (NegativeCorners(), ArraysOnly(NegativeCorners())):
        with pytest.raises(SimulationDiverged) as caught:
            run(MujocoCar(params), ctrl, make_damper("ideal"), SineRoad(params), duration=10.0,
                meta={"damper": "ideal"})  # fmt: skip
        messages.append(str(caught.value))
    assert messages[0] == messages[1]
    assert "ideal force source" in messages[0]


class RefusingCorners(NegativeCorners):
    """A self-exciting CornerLaw that refuses (``ValueError``, as the fuzzy controller
    refuses NaN) an extension of ``at`` m or more."""

    def __init__(self, at: float) -> None:
        super().__init__()
        self.at = at

    def _refuse(self, ext) -> None:
        if max(abs(v) for v in ext) >= self.at:
            raise ValueError(f"refused: extension {max(abs(v) for v in ext):.6f} m")

    def command(self, obs: Observation) -> np.ndarray:
        self._refuse(obs.ext)
        return super().command(obs)

    def command_corners(self, ext, ext_rate):
        self._refuse(ext)
        return super().command_corners(ext, ext_rate)


@pytest.mark.parametrize("plant", [MujocoCar, LinearCar])
@pytest.mark.parametrize(("at", "raised"), [(0.05, ValueError), (0.5, SimulationDiverged)])
def test_a_refusing_controller_stops_both_loops_alike(params, plant, at, raised) -> None:
    """A controller that refuses its input (the float loop then builds an Observation
    for the diagnosis): inside the limits its ``ValueError`` goes on; at a runaway it
    becomes the divergence. Both loops raise the same, at the same step."""
    from sim.runner import _has_corner_path

    messages = []
    for i, ctrl in enumerate((RefusingCorners(at), ArraysOnly(RefusingCorners(at)))):
        assert _has_corner_path(plant(params), ctrl, make_damper("ideal")) == (i == 0)
        with pytest.raises(raised) as caught:
            run(plant(params), ctrl, make_damper("ideal"), SineRoad(params), duration=10.0,
                meta={"damper": "ideal"})  # fmt: skip
        messages.append(str(caught.value))
    assert messages[0] == messages[1]
    assert ("refused" in messages[0]) == (raised is ValueError)


def test_a_replace_damper_offers_floats_only_where_its_inner_mode_does(params) -> None:
    """``replace`` around the Bouc-Wen mode (arrays only): no float path, and the run
    takes the reference loop."""
    from models.bouc_wen_mode import BoucWenDamperMode
    from models.damper import ReplacingDamper
    from models.mr_damper import SpencerParams
    from sim.runner import _has_corner_path

    inner = BoucWenDamperMode(SpencerParams(), u_max=2.25)
    dmp = ReplacingDamper(inner, params.c_susp, adds_to_passive=True)
    assert not hasattr(dmp, "deliver_corners")
    assert hasattr(ReplacingDamper(make_damper("mr"), params.c_susp, adds_to_passive=True),
                   "deliver_corners")  # fmt: skip
    ctrl = Scenario(controller="fuzzy").make_controller()
    assert not _has_corner_path(MujocoCar(params), ctrl, dmp)


@pytest.mark.parametrize("plant", [MujocoCar, LinearCar])
def test_observe_floats_are_the_observation_fields(params, plant) -> None:
    """observe_floats against observe after some steps (outside a record): the same
    values bit for bit, laid out as FLOAT_LAYOUT."""
    from controllers.base import FLOAT_FIELDS, FLOAT_LAYOUT

    car = plant(params)
    car.reset()
    car.set_force(np.array([300.0, -200.0, 100.0, 0.0]))
    for _ in range(60):
        car.step()
    obs, floats = car.observe(0.0, np.zeros(4)), car.observe_floats()
    assert len(floats) == sum(getattr(obs, f).size for f in FLOAT_FIELDS)
    for name in FLOAT_FIELDS:
        np.testing.assert_array_equal(np.array(floats[FLOAT_LAYOUT[name]]), getattr(obs, name))
        assert np.abs(getattr(obs, name)).max() > 0.0, name  # a state that tells them apart


def test_heavy_damping_needs_a_step_for_its_fast_root(params, monkeypatch) -> None:
    """c = 1e6 N s/m makes an overdamped pair whose fast root (|lambda| = 1.7e4 1/s) no
    mode shows: at the 1 ms the mode check accepts, MuJoCo's RK4 diverges (|lambda| dt =
    17, past RK4's 2.8); at the step the message advises it runs and agrees with the
    linear engine's exact discretisation on a 2 mm sine (the paper's 2 cm lifts the
    locked car's front tyres): NRMSE <= 2e-5 on every signal, measured 6.2e-6 (body
    acceleration; 3x, the RK4 step's own error at |lambda| dt = 1.7). A damped
    tyre on a light wheel (not in the linear model) is caught the same way; heavy but
    usual damping (2e4 N s/m, |lambda| dt = 0.33) still runs at 1 ms."""
    import re

    from sim.runner import MAX_DECAY_STEP, _fastest

    check_timestep(params.replace(c_front=2e4, c_rear=2e4), 0.001)
    assert _fastest(params)[1] * 0.001 < 0.1  # the paper's car: nothing near
    stiff = params.replace(c_front=1e6, c_rear=1e6)
    assert _fastest(stiff)[1] * 0.001 > 8 * MAX_DECAY_STEP  # 16.7 > 16
    with pytest.raises(ValueError, match=r"too coarse for the damping of the suspension") as e:
        check_timestep(stiff, 0.001)
    advised = float(re.search(r"\(e\.g\. ([0-9.e-]+) s", str(e.value)).group(1))
    bumpy = params.replace(m_wheel_front=20.0, m_wheel_rear=20.0, c_tyre=1e5)
    with pytest.raises(ValueError, match=r"damping of the wheels \(c_tyre"):
        check_timestep(bumpy, 0.001)
    for car in (MujocoCar(stiff, timestep=0.001), MujocoCar(bumpy, timestep=0.001)):
        with monkeypatch.context() as m, pytest.raises(SimulationDiverged):
            m.setattr("sim.runner.check_timestep", lambda *_: None)  # as the checks were
            run(car, Constant([0] * 4), make_damper("ideal"), SineRoad(car.params),
                duration=1.0)  # fmt: skip
    check_timestep(stiff, advised)
    road = SineRoad(stiff, 0.002)
    cars = (MujocoCar(stiff, timestep=advised), LinearCar(stiff, timestep=advised))
    a, b = (run(car, Constant([0] * 4), make_damper("ideal"), road, duration=0.3,
                control_period=advised) for car in cars)  # fmt: skip
    assert (a.tyre_force > 0).all()
    assert max(crosscheck(a, b, settle=0.0).values()) < 2e-5


def test_a_stiff_travel_stop_needs_a_step_for_the_wheel_on_it(params, monkeypatch) -> None:
    """A wheel on a travel stop rings at sqrt((k_t + k_s + 4 rate) / m_wheel), faster
    than any mode of the linear model (which has no stops): 88 rad/s on the paper's
    car, far inside the wheel-hop bound, and 2170 rad/s with stops of 1e8 N/m a stage,
    which 1 ms cannot follow. A 12 cm bump at 10 m/s against the same run at 0.125 ms:
    at the refused 1 ms the peak stop force is 13 % low (bound: more than 10 %), at the
    step the message advises it is within 0.05 % (measured 0.014 %: the bound leaves
    3.5x for another platform's rounding at the stop's contact instants)."""
    import re

    from sim.runner import _on_stop

    # The paper's rear corner is the stiffest: (240 + 15.73 + 4 x 100) kN/m on 85 kg is
    # 87.83 rad/s by hand; the stiffer stop sets it, whichever of the two it is (the
    # rebound's at 400 kN/m a stage: sqrt(1855.7 / 655.7) = 1.68 times that).
    assert _on_stop(params) == (pytest.approx(87.83, abs=0.005), params.bump_stop_rate)
    stiffer_rebound = params.replace(rebound_stop_rate=4 * params.bump_stop_rate)
    assert _on_stop(stiffer_rebound)[0] == pytest.approx(1.6823 * 87.832, rel=1e-4)
    assert _on_stop(params.replace(bump_stop_rate=0.0, rebound_stop_rate=0.0)) == (0.0, 0.0)
    check_timestep(params, 0.005)  # the wheel-hop bound's side of 5.74 ms: stops no bar
    stiff = params.replace(bump_stop_rate=1e8, rebound_stop_rate=1e8)
    with pytest.raises(ValueError, match=r"too coarse for a wheel on its travel stop") as e:
        check_timestep(stiff, 0.001)
    with pytest.raises(ValueError, match=r"travel stop \(4 stages of 1e\+08 N/m"):
        check_timestep(params.replace(rebound_stop_rate=1e8), 0.001)  # either stop
    advised = float(re.search(r"\(e\.g\. ([0-9.e-]+) s", str(e.value)).group(1))
    check_timestep(stiff, advised)
    bump = {"type": "bump", "height": 0.12, "length": 0.5, "speed": 10.0, "start": 0.2}

    def peak_stop_force(dt: float) -> float:
        s = Scenario(vehicle=stiff, road=bump, duration=0.8, settle=0.0, timestep=dt,
                     control_rate=min(1000.0, 1.0 / dt))  # fmt: skip
        return float(np.abs(simulate(s).stop_force).max())

    fine = peak_stop_force(0.000125)
    assert abs(peak_stop_force(advised) - fine) < 5e-4 * fine
    with monkeypatch.context() as m:
        m.setattr("sim.runner.check_timestep", lambda *_: None)  # as the check was
        assert abs(peak_stop_force(0.001) - fine) > 0.1 * fine


def test_trajectory_load_refuses_arrays_no_run_writes(params, tmp_path) -> None:
    """Every reader of a saved run (simulate's metrics, render, view) gets the shapes a
    run writes: an x cut to 3 columns, text, or a time that runs back is one line."""
    from models.errors import UserError

    traj = simulate(Scenario(engine="linear", duration=0.5, settle=0.1))
    path = traj.save(tmp_path / "run.npz")
    with np.load(path) as data:
        good = dict(data)
    bad = (
        ({"x": good["x"][:, :3]}, "array 'x' must have shape"),
        ({"ext": good["ext"].astype(str)}, "must hold real numbers"),
        ({"t": good["t"][::-1].copy()}, "must increase strictly"),
    )
    for change, fragment in bad:
        np.savez(tmp_path / "bad.npz", **(good | change))
        with pytest.raises(UserError, match=fragment):
            Trajectory.load(tmp_path / "bad.npz")
    assert Trajectory.load(path).x.shape == traj.x.shape
