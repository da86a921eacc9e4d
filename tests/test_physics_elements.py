"""Tyre lift-off, travel stops and the lumped engine: each against something independent.

The laws are written again here, from docs/paper.md, rather than imported
from :mod:`models.elements`, so a slip in either copy fails a test.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import scipy.linalg
from scipy.optimize import brentq

from models.conventions import WHEEL_COORDS, Corner
from models.elements import STOP_STAGES, stop_force
from models.linear import FullCarLinear
from models.mjcf import TYRE_ANCHOR_DEPTH
from models.params import VehicleParams
from sim.linear_engine import LinearCar
from sim.lumped_engine import LumpedCar
from sim.metrics import nrmse
from sim.mujoco_engine import MujocoCar
from sim.road import RoadSamples
from sim.runner import SimulationDiverged
from sim.scenario import Scenario, simulate

SIGNALS = ("x", "xdot", "xddot", "ext", "ext_rate", "tyre_force", "stop_force")


def _bump_law(penetration: np.ndarray, p: VehicleParams, rate: float) -> np.ndarray:
    """The staged stop law of docs/paper.md: stage j adds ``rate`` past ``j * stop_stage``."""
    return sum(
        rate * np.clip(penetration - j * p.stop_stage, 0.0, None) for j in range(STOP_STAGES)
    )


def _wheel_passive(car: MujocoCar, corner: int, wheel: float, road: float) -> float:
    """MuJoCo's passive (spring) generalised force on one wheel's joint at rest, N."""
    d = car.data
    car.reset()
    d.qpos[car.wheel_qpos[corner]] = wheel
    d.mocap_pos[car.road_mocap[corner], 2] = road
    mujoco.mj_forward(car.model, d)
    return float(d.qfrc_passive[car.wheel_dof[corner]])


def test_tyre_pushes_with_exactly_k_t_and_never_pulls(params: VehicleParams) -> None:
    """Moving the road under a wheel changes MuJoCo's force on it by exactly k_t per metre
    while the tyre is compressed (rel. 1e-9: rounding of ~4 kN), and to zero
    total force once the road is more than the static deflection below."""
    car = MujocoCar(params)
    f0 = FullCarLinear(params).static_loads()[1]
    for corner in Corner:
        base = _wheel_passive(car, corner, 0.0, 0.0)
        for lift in (-1e-3, 1e-3, 5e-3, -0.5 * f0[corner] / params.k_tyre):
            change = _wheel_passive(car, corner, 0.0, lift) - base
            assert change == pytest.approx(params.k_tyre * lift, rel=1e-9)
        lifted = _wheel_passive(car, corner, 0.0, -2.0 * f0[corner] / params.k_tyre) - base
        assert lifted == pytest.approx(-f0[corner], rel=1e-9)  # tyre force F0 + change = 0
        assert _wheel_passive(car, corner, 0.0, -0.3) == pytest.approx(base - f0[corner])


@pytest.mark.parametrize("radius", [0.30, 0.05])
def test_tyre_stays_linear_past_the_wheel_radius(params: VehicleParams, radius: float) -> None:
    """Compressed by more than the (visual) wheel radius, the tyre still pushes the wheel
    up by exactly k_t per metre (rel. 1e-12: measured 1.4e-14, the round-off of a
    10 m tendon's length; the old tendon was off by 6-81 %): the tendon ends
    TYRE_ANCHOR_DEPTH under the road, not at its surface, where its length would
    pass through zero at the wheel centre and the spring then pull the wheel into
    the road."""
    car = MujocoCar(params.replace(wheel_radius=radius))
    for corner in Corner:
        base = _wheel_passive(car, corner, 0.0, 0.0)
        for rise in (radius, 1.5 * radius, 3.0 * radius, 0.5 * TYRE_ANCHOR_DEPTH):
            change = _wheel_passive(car, corner, 0.0, rise) - base
            assert change == pytest.approx(params.k_tyre * rise, rel=1e-12), (corner, rise)


@pytest.mark.parametrize("side", ["bump", "rebound"])
def test_stop_force_follows_its_law(params: VehicleParams, side: str) -> None:
    """Force against travel into each stop, measured on MuJoCo's wheel joint, within 0.5 %.

    The wheel moves against the fixed chassis with the road following it (the
    tyre force stays constant); the suspension spring is subtracted as
    ``k_s`` times the travel. Measured agreement is 1e-9 (rounding): the
    tendons are vertical at the design pose.
    """
    car = MujocoCar(params)
    corner = Corner.RL
    k_s = params.k_susp[corner]
    travel = params.bump_travel if side == "bump" else params.rebound_travel
    rate = params.bump_stop_rate if side == "bump" else params.rebound_stop_rate
    sign = 1.0 if side == "bump" else -1.0  # wheel up = compression
    base = _wheel_passive(car, corner, 0.0, 0.0)
    for pen in np.linspace(0.0, STOP_STAGES * params.stop_stage + 0.01, 12):
        s = sign * (travel + pen)
        measured = -(_wheel_passive(car, corner, s, s) - base) - k_s * s  # stop force on the strut
        expected = sign * _bump_law(np.array(pen), params, rate)
        assert measured == pytest.approx(expected, rel=5e-3, abs=1e-6), pen
        ext = np.zeros(4)
        ext[corner] = -s
        assert stop_force(ext, params)[corner] == pytest.approx(expected, rel=1e-12, abs=1e-9)


class _StepRoad:
    """A flat road, ``drop`` metres below the static position under the given corners."""

    def __init__(self, drop: np.ndarray) -> None:
        self.drop = np.asarray(drop, dtype=float)

    def heights(self, t: np.ndarray) -> np.ndarray:
        return np.broadcast_to(-self.drop, (len(np.atleast_1d(t)), 4)).copy()


def _run_open(engine: str, road, duration: float, params: VehicleParams, *, dt: float = 1e-3):
    from controllers.passive import PassiveController
    from models.damper import make_damper
    from sim.runner import run

    plant = MujocoCar(params, timestep=dt) if engine == "mujoco" else LumpedCar(params, timestep=dt)
    return run(plant, PassiveController(), make_damper("ideal"), road, duration=duration)


def test_dropped_wheel_follows_the_free_response_until_it_lands(params: VehicleParams) -> None:
    """A road 6 cm below one rear wheel: the wheel falls with the tyre force zero and lands
    (before its extension reaches the rebound stop, which the test checks).

    Independent reference: the linear car without that tyre's spring and with
    its static load removed (a constant force -F0 on the wheel), solved in
    closed form by the matrix exponential; landing is where its ``F0 + k_t
    delta`` crosses zero (root-found). Landing time within 1 % (the issue's
    floor; measured 8.6e-6 on both engines: the crossing is interpolated
    linearly between 1 ms samples); the fall itself within 1e-6 NRMSE of the
    wheel height before landing (measured 2e-9 MuJoCo, 7e-10 lumped: RK4 on a
    smooth free flight).
    """
    corner, drop = Corner.RL, 0.06
    lin = FullCarLinear(params)
    f0 = lin.static_loads()[1]
    k = lin.K.copy()
    w = WHEEL_COORDS.start + corner
    k[w, w] -= params.k_tyre
    force = np.zeros(7)
    force[w] = -f0[corner]
    n = 7
    # s' = A s + b, s(0) = 0: augmented with the constant 1 for expm.
    a = np.zeros((2 * n + 1, 2 * n + 1))
    a[:n, n : 2 * n] = np.eye(n)
    a[n : 2 * n, :n] = -np.linalg.solve(lin.M, k)
    a[n : 2 * n, n : 2 * n] = -np.linalg.solve(lin.M, lin.C)
    a[n : 2 * n, -1] = np.linalg.solve(lin.M, force)
    s0 = np.zeros(2 * n + 1)
    s0[-1] = 1.0

    def wheel(t: float) -> float:
        return float((scipy.linalg.expm(a * t) @ s0)[w])

    def tyre(t: float) -> float:  # F0 + k_t (q - x_wheel)
        return f0[corner] + params.k_tyre * (-drop - wheel(t))

    grid = np.linspace(1e-3, 0.5, 500)
    first = next(t for t in grid if tyre(t) > 0.0)
    t_land = brentq(tyre, first - 1e-3, first)

    drops = np.zeros(4)
    drops[corner] = drop
    for engine in ("mujoco", "lumped"):
        traj = _run_open(engine, _StepRoad(drops), 0.4, params)
        f = traj.tyre_force[:, corner]
        k_land = int(np.argmax(f > 0.0))
        assert k_land > 0 and (traj.tyre_force[:k_land, corner] == 0.0).all()
        # Linear interpolation of the spring force (not clipped) between samples.
        spring = f0[corner] + params.k_tyre * (traj.road[:, corner] - traj.x[:, w])
        t0, t1 = traj.t[k_land - 1], traj.t[k_land]
        t_cross = t0 + (t1 - t0) * (-spring[k_land - 1]) / (spring[k_land] - spring[k_land - 1])
        assert t_cross == pytest.approx(t_land, rel=1e-2), engine
        # The other tyres stayed on the road: the reference's assumption holds.
        others = [c for c in Corner if c != corner]
        assert (traj.tyre_force[: k_land + 1, others] > 0.0).all()
        assert (traj.stop_force[: k_land + 1] == 0.0).all()
        ref = np.array([wheel(t) for t in traj.t[1:k_land]])
        assert nrmse(traj.x[1:k_land, w], ref) < 1e-6, engine


def _energy(traj, params: VehicleParams) -> np.ndarray:
    """Kinetic plus elastic energy of the deviation system, J, (N,) (docs/paper.md, "Energy").

    ``V = sum 0.5 k_s d^2 + G(delta) + stops``, with ``G(delta) = 0.5 k_t delta^2``
    while ``F0 + k_t delta >= 0`` and ``-F0 delta - F0^2 / (2 k_t)`` beyond
    (gravity and preload included: they are the ``-F0`` of a lifted wheel).
    """
    lin = FullCarLinear(params)
    f0 = lin.static_loads()[1]
    kin = 0.5 * (traj.xdot**2 * lin.mass_diag).sum(axis=1)
    d = traj.ext
    delta = traj.road - traj.x[:, WHEEL_COORDS]
    contact = f0 + params.k_tyre * delta >= 0.0
    g = np.where(contact, 0.5 * params.k_tyre * delta**2, -f0 * delta - f0**2 / (2 * params.k_tyre))
    stops = 0.0
    for j in range(STOP_STAGES):
        for pen, rate in ((-d - params.bump_travel, params.bump_stop_rate),
                          (d - params.rebound_travel, params.rebound_stop_rate)):  # fmt: skip
            stops = stops + 0.5 * rate * np.clip(pen - j * params.stop_stage, 0.0, None) ** 2
    return kin + (0.5 * params.k_susp * d**2 + g + stops).sum(axis=1)


def test_energy_never_increases_after_a_drop(params: VehicleParams) -> None:
    """The passive car dropped 8 cm onto a flat road (every tyre lifts, lands, bounces,
    the bump stops are reached): its energy, computed here from the state,
    never rises above an earlier value by more than 1e-6 of the drop's energy
    (measured: 0 on both engines: it falls monotonically; the bound leaves room
    for rounding and for MuJoCo's exact geometry against this small-angle
    energy), and over 99 % of it is dissipated in 3 s (measured 99.7 %)."""
    road = _StepRoad(np.full(4, 0.08))
    for engine, tol in (("lumped", 1e-6), ("mujoco", 1e-6)):
        traj = _run_open(engine, road, 3.0, params)
        e = _energy(traj, params)
        rise = (e - np.minimum.accumulate(e)).max()
        assert rise <= tol * e[0], (engine, rise / e[0])
        assert e[-1] < 0.01 * e[0]
        assert (traj.tyre_force[0] == 0.0).all() and (traj.stop_force != 0.0).any()


CASES = {
    "pothole_lifts_a_wheel": {"type": "pothole", "depth": 0.10, "length": 0.5, "speed": 10.0},
    "bump_reaches_the_stop": {"type": "bump", "height": 0.10, "length": 0.5, "speed": 10.0},
    "iso_d_30": {"type": "iso8608", "road_class": "D", "speed": 30.0},
}


@pytest.mark.parametrize("case", list(CASES))
def test_mujoco_agrees_with_the_lumped_engine_in_large_signal(case: str) -> None:
    """MuJoCo against the lumped engine, NRMSE <= 1 % on every recorded signal (1e-5
    on the pothole).

    The two share the elements' laws, the integrator, timestep and road
    sampling; what differs is MuJoCo's exact 3-D geometry (sin against the
    angle, the free body's rotation). Measured worst over 2 s: pothole 3.8e-6
    (pitch), bump 2.9e-3 (RR extension), ISO D at 30 m/s 7.7e-3 (roll
    acceleration; the body rolls +-5 deg there, where sin differs from the
    angle by 0.4 %), and its sparse stop force 9.1e-3 (see below). Signals
    that are zero or rounding noise in both (roll on a left-right symmetric
    road, an untouched stop) are skipped. Over 10 s of ISO D the two drift
    apart (worst 14 %): a wheel bouncing on a rough road is the
    bouncing-ball system, whose trajectories diverge from any difference;
    their statistics agree (tested in test_iso_d_statistics_agree_over_ten_seconds).
    """
    duration = 2.0
    sc = Scenario.from_mapping(
        {"road": CASES[case], "duration": duration, "settle": 0.2, "controller": "passive"}
    )
    a, b = simulate(sc, "mujoco"), simulate(sc, "lumped")
    if case.startswith("pothole"):
        assert (a.tyre_force == 0.0).any()
    else:
        assert (a.stop_force != 0.0).any()
    worst = _nrmse_by_signal(a, b, SIGNALS)
    sparse = {k: v for k, v in worst.items() if k.startswith("stop_force")}
    dense = {k: v for k, v in worst.items() if k not in sparse}
    # The pothole barely turns the body, so the geometry's difference is tiny there
    # (measured 3.8e-6: the bound is 2.6x; a deterministic difference, not noise).
    bound = 1e-5 if case.startswith("pothole") else 1e-2
    assert max(dense.values()) <= bound, max(dense.items(), key=lambda kv: kv[1])
    # A stop touched for a few ms: its RMS is tiny, so its NRMSE measures when
    # contact starts to the sample: 2 % on ISO D (measured 9.1e-3), 0.5 % on the bump
    # (2.3e-3), about 2x: a sample's shift of the contact moves it that much.
    assert max(sparse.values(), default=0.0) <= (2e-2 if case == "iso_d_30" else 5e-3), sparse


def _nrmse_by_signal(a, b, names) -> dict[str, float]:
    """NRMSE of run ``a`` against ``b`` per column of each signal in ``names``,
    ``"name[i]"``: those zero or rounding noise in ``b`` (roll on a left-right
    symmetric road, an untouched stop) left out."""
    out = {}
    for name in names:
        ours, ref = getattr(a, name), getattr(b, name)
        for i in range(ours.shape[1]):
            if np.ptp(ref[:, i]) >= 1e-9 * max(1.0, np.abs(ref).max()):
                out[f"{name}[{i}]"] = nrmse(ours[:, i], ref[:, i])
    return out


# case -> (controller, damper) -> the worst NRMSE allowed on the states and tyre
# forces, and on the damper force, against the worst measured (states / force): the
# pothole barely turns the body (skyhook 5.0e-6 / 1.1e-6, fuzzy-MR 1.2e-5 / 2.6e-5)
# and the bump little (7.7e-4 / 1.9e-3, 3.3e-3 / 1.35e-2): about 3x (3-3.5x where
# the measured value is a few 1e-6: a sample's timing moves it that much). ISO D at 30 m/s
# rolls the body +-5 deg, where MuJoCo's exact geometry (sin against the angle)
# differs from the lumped car's by 0.4 % (skyhook 1.3e-3 / 2.0e-2: its force feeds
# back the body's corner velocities, which carry that difference most; fuzzy-MR
# 1.2e-2 / 5.5e-2: its rule table amplifies it in its command): about 2x, the
# trajectories there being the bouncing ball's. A plant that showed its controller
# a stale or zero state is off by ~0.9.
CONTROLLED = {
    "pothole_lifts_a_wheel": {
        ("skyhook", "ideal"): (1.5e-5, 3.5e-6),
        ("fuzzy", "mr"): (4e-5, 8e-5),
    },
    "bump_reaches_the_stop": {("skyhook", "ideal"): (2.5e-3, 6e-3), ("fuzzy", "mr"): (1e-2, 4e-2)},
    "iso_d_30": {("skyhook", "ideal"): (4e-3, 4e-2), ("fuzzy", "mr"): (2e-2, 1e-1)},
}


@pytest.mark.parametrize("law", [("skyhook", "ideal"), ("fuzzy", "mr")], ids="-".join)
@pytest.mark.parametrize("case", list(CASES))
def test_mujoco_agrees_with_the_lumped_engine_under_control(case: str, law) -> None:
    """The large-signal cases under a controller: the two engines' controllers see
    their own plant's state, so a plant that showed its controller a stale or zero
    state (the lumped car once kept the extensions of its reset) is off by the
    whole control force (a 0.93 NRMSE on the bump's extensions)."""
    controller, damper = law
    states_tol, force_tol = CONTROLLED[case][law]
    sc = Scenario.from_mapping({"road": CASES[case], "duration": 2.0, "settle": 0.2,
                                "controller": controller, "damper": damper})  # fmt: skip
    a, b = simulate(sc, "mujoco"), simulate(sc, "lumped")
    assert np.sqrt(np.mean(b.force**2)) > 10.0  # the controller acts on the lumped car
    worst = _nrmse_by_signal(a, b, ("x", "xdot", "ext", "ext_rate", "tyre_force", "force"))
    for key, value in worst.items():
        assert value <= (force_tol if key.startswith("force") else states_tol), (key, value)


@pytest.mark.parametrize("plant", [LinearCar, LumpedCar])
def test_a_controller_sees_the_extensions_of_the_state_stepped_to(params, plant) -> None:
    """After each step ``observe`` and ``observe_floats`` give ``T X`` and ``T X'`` of the
    plant's own new state (docs/paper.md's extension matrix, applied here to the
    coordinates), to 1e-12 of the largest (the linear car takes them from its step
    product, ``T`` folded into the step matrix)."""
    car = plant(params)
    n = 200
    times = np.arange(n + 1) * car.timestep
    road = Scenario.from_mapping({"road": CASES["bump_reaches_the_stop"]}).make_road()
    samples = RoadSamples.of(road, times + 0.35)  # over the bump
    t = FullCarLinear(params).T
    car.reset()
    car.begin_record(n, samples)
    force = np.array([400.0, -300.0, 200.0, -100.0])
    for k in range(n):
        car.advance(k, force)
        obs = car.observe(times[k + 1], samples.ends[k + 1])
        floats = car.observe_floats()
        x, xdot = car.coords(), car.coord_rates()
        for got, want in ((obs.ext, t @ x), (obs.ext_rate, t @ xdot),
                          (floats[:4], t @ x), (floats[4:8], t @ xdot)):  # fmt: skip
            # measured 1.1e-15 (linear: the step product's sum order) and 0 (lumped)
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-14 * np.abs(want).max())
    assert np.abs(t @ car.coords()).max() > 1e-3  # the bump moved the car


def test_a_bump_beyond_the_model_stops_both_engines_alike() -> None:
    """A 0.4 m bump at 10 m/s drives a tyre past 0.5 m of deflection: both engines stop
    at the same check (t = 0.670 s) with a tyre-deflection runaway. MuJoCo once ran to
    the end there, its tyre tendon through zero length and pulling the wheel down."""
    bump = {"type": "bump", "height": 0.4, "length": 0.5, "speed": 10.0}
    sc = Scenario.from_mapping({"road": bump, "duration": 2.0, "settle": 0.2})
    said = []
    for engine in ("mujoco", "lumped"):
        with pytest.raises(SimulationDiverged, match="a tyre deflection reached") as info:
            simulate(sc, engine)
        said.append(str(info.value).split(":")[0])
    assert said[0] == said[1] == "simulation diverged at t = 0.670 s", said


def test_iso_d_statistics_agree_over_ten_seconds() -> None:
    """ISO D at 30 m/s, 8 s after a 2 s settle on each of four seeds, pooled: the wheels
    are off the road 36-40 % of the time and the stops touched 4-21 %. The share of
    time each tyre is off the road and each stop is touched agree within 0.03
    (absolute; measured 0.020 and 0.018), the standard deviation of every tyre force
    and extension within 5 % (measured 3.3 %). The trajectories themselves part (the
    bouncing ball); one seed's statistics scatter more (0.010-0.057 and 6-10 % on
    seeds 0-3, seed 3 the worst: the 1 % this test once asked held on one seed)."""
    pooled: dict[str, list[list[np.ndarray]]] = {"tyre_force": [[], []], "ext": [[], []],
                                                 "stop_force": [[], []]}  # fmt: skip
    for seed in range(4):
        sc = Scenario.from_mapping({"road": CASES["iso_d_30"] | {"seed": seed}, "duration": 10.0,
                                    "settle": 2.0, "controller": "passive"})  # fmt: skip
        for k, traj in enumerate((simulate(sc, "mujoco"), simulate(sc, "lumped"))):
            late = traj.t >= sc.settle
            for name, runs in pooled.items():
                runs[k].append(getattr(traj, name)[late])
    (a_tyre, b_tyre), (a_ext, b_ext), (a_stop, b_stop) = (
        [np.concatenate(r) for r in runs] for runs in pooled.values()
    )
    np.testing.assert_allclose((a_tyre == 0).mean(0), (b_tyre == 0).mean(0), atol=3e-2)
    np.testing.assert_allclose((a_stop != 0).mean(0), (b_stop != 0).mean(0), atol=3e-2)
    np.testing.assert_allclose(a_tyre.std(0), b_tyre.std(0), rtol=5e-2)
    np.testing.assert_allclose(a_ext.std(0), b_ext.std(0), rtol=5e-2)


def test_lumped_engine_is_the_linear_model_in_small_signal(params, linear) -> None:
    """On the paper's road nothing nonlinear is reached: lumped vs linear NRMSE <= 0.2 %
    (the bound of the MuJoCo-vs-linear test; measured 1.4e-4, the road held at
    the midpoint against the exact first-order hold)."""
    sc = Scenario.from_mapping({"road": {"type": "sine"}, "duration": 5.0, "settle": 1.0})
    a, b = simulate(sc, "lumped"), simulate(sc, "linear")
    for name in ("ext", "tyre_force"):
        for i in range(4):
            assert nrmse(getattr(a, name)[:, i], getattr(b, name)[:, i]) <= 2e-3
    assert (a.stop_force == 0.0).all() and (a.tyre_force > 0.0).all()
    assert (b.stop_force == 0.0).all()


def test_linear_engine_lets_the_tyre_pull(params) -> None:
    """The analytic model ignores lift-off: its tyre force goes negative where MuJoCo's is 0."""
    sc = Scenario.from_mapping({"road": CASES["pothole_lifts_a_wheel"], "duration": 2.0,
                                "settle": 0.2})  # fmt: skip
    lin, mj = simulate(sc, "linear"), simulate(sc, "mujoco")
    assert lin.tyre_force.min() < 0.0 and mj.tyre_force.min() == 0.0


@pytest.mark.parametrize(
    ("key", "value"),
    [("bump_travel", 0.0), ("rebound_travel", -0.01), ("bump_stop_rate", -1.0),
     ("c_tyre", -5.0), ("stop_stage", 0.0)],
)  # fmt: skip
def test_bad_element_parameters_are_one_line_naming_the_key(key: str, value: float) -> None:
    with pytest.raises(ValueError, match=key) as info:
        VehicleParams(**{key: value})
    assert "\n" not in str(info.value)


def test_damped_tyre_never_pulls_and_both_engines_agree() -> None:
    """``c_tyre`` = 1500 N s/m on a pothole that lifts wheels: the tyre force is never
    negative, the damping changes the run (against ``c_tyre`` = 0), and MuJoCo (the
    damping a held motor force) and the lumped engine agree within 1 % NRMSE on the
    extensions and tyre forces (measured 1.3e-6: the same held force in both; the
    damping changes the FL tyre force by 43 % NRMSE and the time off the road from
    6.7 % to 2.3 %)."""
    road = {"type": "pothole", "depth": 0.10, "length": 0.5, "speed": 10.0}
    base = {"road": road, "duration": 2.0, "settle": 0.2}
    damped = Scenario.from_mapping(base | {"vehicle": {"c_tyre": 1500.0}})
    a, b = simulate(damped, "mujoco"), simulate(damped, "lumped")
    undamped = simulate(Scenario.from_mapping(base), "mujoco")
    assert a.tyre_force.min() == 0.0 and (a.tyre_force >= 0.0).all()
    assert nrmse(a.tyre_force[:, 0], undamped.tyre_force[:, 0]) > 1e-2
    for name in ("ext", "tyre_force"):
        for i in range(4):
            assert nrmse(getattr(a, name)[:, i], getattr(b, name)[:, i]) <= 1e-2, (name, i)
