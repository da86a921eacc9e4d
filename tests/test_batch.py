"""The batch engine against single runs: bit for bit on MuJoCo, and on the linear plant
where numpy's BLAS dgemv is found (else to rounding, 1e-12)."""

from __future__ import annotations

import itertools
import os
from pathlib import Path

import numpy as np
import pytest

from controllers.fuzzy import FuzzyController
from helpers import HILL, fresh_python
from models.damper import MRDamperMode
from models.mr_damper import MRDamper, MRDamperParams
from models.params import VehicleParams
from sim import runner
from sim.batch import (
    StackedMR,
    batch_metrics,
    kernels,
    lockstep_groups,
    loop,
    plants,
    simulate_batch,
)
from sim.batch.running import _RunningMetrics
from sim.batch.stacked import _StackedFuzzy
from sim.metrics import TrajectoryMetrics, trajectory_metrics
from sim.runner import SimulationDiverged
from sim.scenario import Scenario, simulate

FIELDS = ("t", "x", "xdot", "xddot", "ext", "ext_rate", "road", "force_cmd", "force", "current",
          "tyre_force", "stop_force")  # fmt: skip


def _mixed(engine: str, duration: float = 0.6) -> list[Scenario]:
    """Scenarios differing in road, vehicle, controller, options, damper mode and topology,
    with wheels lifting off and stops hit (a 10 cm pothole, ISO D at 30 m/s), and one
    car whose tyres are damped (``c_tyre``: the plants' tyre-damper controls)."""
    heavy = VehicleParams.paper().replace(m_body=1.3 * VehicleParams.paper().m_body)
    iso = {
        "type": "iso8608",
        "road_class": "C",
        "speed": 20.0,
        "seed": 3,
        "dx": 0.05,
        "correlation": 0.0,
    }
    bump = {"type": "bump", "height": 0.04, "length": 0.5, "speed": 10.0, "start": 0.1}
    pothole = {"type": "pothole", "depth": 0.10, "length": 0.5, "speed": 10.0, "start": 0.1}
    rough = iso | {"road_class": "D", "speed": 30.0}
    base = Scenario(engine=engine, duration=duration, settle=0.2)
    return [
        base.replace(name="fuzzy-mr", controller="fuzzy", damper="mr"),
        base.replace(name="fuzzy-ideal-iso", controller="fuzzy", road=iso),
        base.replace(name="sky-clip", controller="skyhook", damper="clipped", road=iso),
        base.replace(
            name="sky-gain-mr",
            controller="skyhook",
            damper="mr",
            controller_options={"c_sky": 1500.0},
            road=bump,
        ),
        base.replace(
            name="sky-onoff",
            controller="skyhook",
            damper="mr",
            controller_options={"variant": "on_off"},
            vehicle=heavy,
        ),
        base.replace(
            name="hybrid",
            controller="hybrid",
            damper="clipped",
            controller_options={"alpha": 0.3},
            road=bump,
        ),
        base.replace(name="add-heavy", controller="add", damper="mr", vehicle=heavy, road=iso),
        base.replace(name="shadd", controller="sh_add", damper="clipped"),
        base.replace(name="lqr", controller="lqr", damper="ideal", road=iso),
        base.replace(name="passive-heavy", controller="passive", vehicle=heavy, road=bump),
        base.replace(name="ground-mr", controller="groundhook", damper="mr"),
        base.replace(name="fuzzy-mr-replace", controller="fuzzy", damper="mr",
                     topology="replace", road=rough),
        base.replace(name="sky-clip-replace", controller="skyhook", damper="clipped",
                     topology="replace", road=pothole),
        base.replace(name="passive-replace-pothole", controller="passive", damper="mr",
                     topology="replace", road=pothole),
        base.replace(name="fuzzy-ideal-rough", controller="fuzzy", road=rough),
        base.replace(name="damped-tyre-pothole", controller="skyhook", damper="mr",
                     vehicle=VehicleParams.paper().replace(c_tyre=500.0), road=pothole),
    ]  # fmt: skip


def test_mujoco_batch_equals_single_runs_bit_for_bit():
    scenarios = _mixed("mujoco")
    batch = simulate_batch(scenarios)
    # The mixed batch does leave the linear model's validity: wheels in the air
    # (the pothole, ISO D at 30 m/s) and the travel stops hit (ISO D).
    assert any((traj.tyre_force == 0.0).any() for traj in batch)
    assert any((traj.stop_force != 0.0).any() for traj in batch)
    assert sum(s.topology == "replace" for s in scenarios) >= 3
    for s, traj in zip(scenarios, batch, strict=True):
        single = simulate(s, compiled=False)
        for name in FIELDS:
            np.testing.assert_array_equal(getattr(traj, name), getattr(single, name),
                                          err_msg=f"{s.name}: {name}")  # fmt: skip
        assert traj.meta == single.meta
        assert traj.road_speed == single.road_speed


needs_dgemv = pytest.mark.skipif(
    kernels.natives() is None,
    reason="numpy's BLAS dgemv not found: no compiled plant, no fused window",
)


def _assert_rounding(a: np.ndarray, b: np.ndarray, name: str, *, current: float) -> None:
    """``a`` equals ``b`` to rounding: the same NaNs (the coil current of a car without
    one), elsewhere within 1e-12 of ``b``'s largest magnitude, ``current`` for the MR
    current (its (demand - a0) / a1 with a1 ~ |d'| amplifies the rate's rounding near
    d' = 0, by how much depends on how near a run's rate comes: see the tests)."""
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b), err_msg=name)
    if np.isnan(b).all():
        return
    scale = np.nanmax(np.abs(b))
    diff = 0.0 if scale == 0 else float(np.nanmax(np.abs(a - b)) / scale)
    assert diff <= (current if name == "current" else 1e-12), (name, diff)


def _count_calls(monkeypatch: pytest.MonkeyPatch, cls: type, name: str, calls: list) -> None:
    """``cls.name`` appends ``name`` to ``calls`` at each call (a path did run)."""
    real = getattr(cls, name)

    def counted(self: object, *args: object, **kwargs: object) -> object:
        calls.append(name)
        return real(self, *args, **kwargs)

    monkeypatch.setattr(cls, name, counted)


@pytest.mark.parametrize("native", [True, False], ids=["dgemv", "no_dgemv"])
def test_linear_batch_equals_single_runs_bit_for_bit(native, monkeypatch):
    # Each car's matrix-vector products go through the BLAS dgemv numpy's own
    # dot calls (sim.batch.kernels), the controllers and dampers through the
    # scalar paths' arithmetic: bit for bit. Where that dgemv is not found (run
    # here too, natives() patched away) the batch takes stacked products:
    # rounding (measured 2.0e-13 of a field, 4.6e-11 of the MR current, whose
    # (demand - a0) / a1 with a1 ~ |d'| amplifies the rate's rounding near d' = 0),
    # held to 1e-12 and 1.2e-10 (2.6x: how near a run's rate comes to zero moves it).
    if native and kernels.natives() is None:
        pytest.skip("this machine's BLAS has no dgemv the kernels can call")
    if not native:
        monkeypatch.setattr(kernels, "natives", lambda: None)
    scenarios = _mixed("linear", duration=2.0)
    for s, traj in zip(scenarios, simulate_batch(scenarios), strict=True):
        single = simulate(s, compiled=False)
        for name in FIELDS:
            got, want = getattr(traj, name), getattr(single, name)
            if native:
                np.testing.assert_array_equal(got, want, err_msg=f"{s.name}: {name}")
            else:
                _assert_rounding(got, want, name, current=1.2e-10)


def test_plain_python_plants_equal_the_compiled_ones(monkeypatch):
    # Without the native calls (another BLAS): MuJoCo steps car by car in
    # Python (bit for bit still), the linear plant as one stacked product per
    # vehicle: rounding, 1e-12 of each field (measured 7.2e-14), 1.5e-12 of the MR
    # current (measured 4.9e-13 over these 1 s runs, 3x; 4.6e-11 over 2 s above,
    # whose rates come nearer zero).
    scenarios = _mixed("mujoco", duration=0.3)[:6]
    compiled = simulate_batch(scenarios)
    linear = _mixed("linear", duration=1.0)
    compiled_linear = simulate_batch(linear)
    monkeypatch.setattr(kernels, "natives", lambda: None)
    fallbacks: list[str] = []  # the fallback paths did run: counted
    _count_calls(monkeypatch, plants._MujocoBatch, "_advance_python", fallbacks)
    _count_calls(monkeypatch, plants._LinearBatch, "_advance_numpy", fallbacks)
    for a, b in zip(simulate_batch(scenarios), compiled, strict=True):
        for name in FIELDS:
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    for a, b in zip(simulate_batch(linear), compiled_linear, strict=True):
        for name in FIELDS:
            _assert_rounding(getattr(a, name), getattr(b, name), name, current=1.5e-12)
    assert {"_advance_python", "_advance_numpy"} <= set(fallbacks)


def test_blocks_and_short_windows_change_nothing(monkeypatch):
    # MuJoCo cars run in blocks, metrics-only batches in windows of fewer
    # steps for many cars: blocks of 3 cars and windows of 50 car-steps (16
    # steps, the settle inside one) give the same metrics as one block and long
    # windows, to the summation order of the windows (measured: 1 ulp, 1.2e-16;
    # 1e-14 leaves room), and the same trajectories bit for bit.
    scenarios = _mixed("mujoco", duration=0.3)[:7]
    whole = batch_metrics(scenarios, settle=0.1)
    trajectories = simulate_batch(scenarios)
    monkeypatch.setattr(loop, "MUJOCO_BLOCK", 3)
    monkeypatch.setattr(loop, "CHUNK_CAR_STEPS", 50)
    for a, b in zip(batch_metrics(scenarios, settle=0.1), whole, strict=True):
        for key, value in b.flat().items():
            if isinstance(value, float):
                assert a.flat()[key] == pytest.approx(value, rel=1e-14, abs=1e-300), key
            else:
                assert a.flat()[key] == value, key
    for a, b in zip(simulate_batch(scenarios), trajectories, strict=True):
        for name in FIELDS:
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def _fuzzy_mr(duration: float, engine: str = "mujoco") -> list[Scenario]:
    """The paper's loop (fuzzy controller, MR damper) on several roads, vehicles, gains,
    and at a control rate of 250 Hz (the command held over four steps)."""
    mixed = _mixed(engine, duration=duration)
    base = mixed[0]
    paper = FuzzyController.paper()
    return [
        base,
        base.replace(name="iso", road=mixed[1].road),
        base.replace(name="heavy", vehicle=mixed[4].vehicle, road=mixed[3].road),
        base.replace(name="gains", controller_options={"ke": list(paper.ke * 1.5),
                     "kec": list(paper.kec * 0.7), "ku": list(paper.ku * 2.0)}),
        base.replace(name="rough", road=mixed[-1].road),
        base.replace(name="slow", road=mixed[1].road, control_rate=250.0),  # its own group
    ]  # fmt: skip


@pytest.mark.parametrize("engine", ["linear", "mujoco"])
def test_one_scenario_many_times_equals_its_single_run(engine):
    # The same scenario object N times (one controller object shared where the
    # batch only reads its options): every car is the single run.
    fuzzy, lqr = _mixed(engine, duration=0.3)[0], _mixed(engine, duration=0.3)[8]
    single = {s.name: simulate(s, compiled=False) for s in (fuzzy, lqr)}
    for s, traj in zip([fuzzy, lqr] * 3, simulate_batch([fuzzy, lqr] * 3), strict=True):
        for name in FIELDS:
            np.testing.assert_array_equal(getattr(traj, name), getattr(single[s.name], name))


_PLANTS = {"mujoco": plants._MujocoBatch, "linear": plants._LinearBatch}


@needs_dgemv
@pytest.mark.parametrize("engine", ["linear", "mujoco"])
def test_fused_window_equals_single_runs(monkeypatch, engine):
    # A batch of only fuzzy + MR cars runs each window in compiled calls (MuJoCo
    # car after car, linear step after step): still each car's single run, bit for
    # bit, and its metrics in short windows those of the lockstep loop, bit for bit.
    calls: list[str] = []
    plant = _PLANTS[engine]
    _count_calls(monkeypatch, plant, "run_window", calls)
    scenarios = _fuzzy_mr(0.4, engine)
    for s, traj in zip(scenarios, simulate_batch(scenarios), strict=True):
        single = simulate(s, compiled=False)
        for name in FIELDS:
            np.testing.assert_array_equal(getattr(traj, name), getattr(single, name),
                                          err_msg=f"{s.name}: {name}")  # fmt: skip
    assert calls
    monkeypatch.setattr(loop, "CHUNK_CAR_STEPS", 50)  # windows of 10 steps or more
    before = len(calls)
    fused = batch_metrics(scenarios, settle=0.1)
    assert len(calls) > before  # the metrics too ran in the fused window
    monkeypatch.setattr(plant, "fusable", lambda self, c, d: False)
    for a, b in zip(fused, batch_metrics(scenarios, settle=0.1), strict=True):
        assert a.flat() == b.flat()


LAWS = [  # every law of the compiled windows, with the options that pick a variant
    ("fuzzy", {}), ("passive", {}), ("skyhook", {}), ("skyhook", {"variant": "on_off"}),
    ("groundhook", {}), ("groundhook", {"variant": "on_off"}), ("hybrid", {"alpha": 0.3}),
    ("add", {}), ("sh_add", {}),
]  # fmt: skip


@needs_dgemv
@pytest.mark.parametrize("engine", ["linear", "mujoco"])
def test_every_law_and_damper_mode_runs_fused_as_its_single_runs(monkeypatch, engine):
    # Each law through each mode and topology, two cars a batch (two roads, two
    # vehicles: the laws' default gains, sized from the vehicle, differ per car): the
    # windows' own arithmetic for each law (kernels._command_one) and mode
    # (_damper_one) against the single runs', bit for bit; and the window did run
    # every one of them.
    assert [name for name, _ in LAWS] == [k.split()[0] for k in kernels.LAWS]
    calls: list[str] = []
    _count_calls(monkeypatch, _PLANTS[engine], "run_window", calls)
    mixed = _mixed(engine, duration=0.3)
    iso, bump, heavy = mixed[1].road, mixed[3].road, mixed[4].vehicle
    for (law, options), damper, topology in itertools.product(
        LAWS, kernels.DAMPERS, ("parallel", "replace")
    ):
        a = mixed[0].replace(name="a", controller=law, damper=damper, topology=topology,
                             controller_options=options, road=iso)  # fmt: skip
        b = a.replace(name="b", vehicle=heavy, road=bump)
        what, before = f"{law} {options} {damper} {topology}", len(calls)
        for s, traj in zip((a, b), simulate_batch([a, b]), strict=True):
            single = simulate(s, compiled=False)
            for name in FIELDS:
                np.testing.assert_array_equal(getattr(traj, name), getattr(single, name),
                                              err_msg=f"{what}: {name}")  # fmt: skip
        assert len(calls) > before, f"{what}: not fused"
    # A law the windows do not run (LQR), or two damper modes in one batch: interpreted.
    before = len(calls)
    simulate_batch([mixed[0].replace(controller="lqr", damper="ideal")])
    simulate_batch([mixed[0].replace(damper="ideal"), mixed[0].replace(damper="mr")])
    assert len(calls) == before


@needs_dgemv
@pytest.mark.parametrize("engine", ["linear", "mujoco"])
def test_fused_window_fails_a_car_as_the_lockstep_loop(monkeypatch, engine):
    # A runaway limit tight enough to stop some cars: the compiled window stops
    # them where the lockstep loop does, with its message; the others run on.
    scenarios = _fuzzy_mr(0.3, engine)
    monkeypatch.setattr(loop, "RUNAWAY_EXTENSION", 0.03)
    monkeypatch.setattr(runner, "RUNAWAY_EXTENSION", 0.03)  # the message names the value
    fused = simulate_batch(scenarios, errors="return")
    monkeypatch.setattr(_PLANTS[engine], "fusable", lambda self, c, d: False)
    plain = simulate_batch(scenarios, errors="return")
    assert any(isinstance(r, SimulationDiverged) for r in plain)
    assert not all(isinstance(r, SimulationDiverged) for r in plain)
    assert any("a suspension extension reached" in str(r) for r in plain)
    for a, b in zip(fused, plain, strict=True):
        assert type(a) is type(b)
        if isinstance(b, Exception):
            assert str(a) == str(b)
        else:
            np.testing.assert_array_equal(a.x, b.x)


@needs_dgemv
@pytest.mark.parametrize("engine", ["linear", "mujoco"])
def test_the_runaway_test_measures_heave_and_wheels_from_the_road(monkeypatch, engine):
    # Over the hill every car runs through, in every loop (the single runner, the
    # lockstep loop and the compiled window): the check bounded these coordinates from
    # the static position and stopped every run on the hill's flank. With the limit
    # tightened to 3 cm a car lagging or leading the hill by more stops, in every
    # loop at the same step with the same words: the three loops draw the same line.
    hill = [s.replace(road=HILL, duration=1.2) for s in _fuzzy_mr(1.2, engine)[:4]]
    single = [simulate(s, compiled=False) for s in hill]
    assert all(float(t.x[:, 0].max()) > 0.5 for t in single)  # past the old bound
    for a, b in zip(simulate_batch(hill), single, strict=True):
        np.testing.assert_array_equal(a.x, b.x)
    monkeypatch.setattr(loop, "RUNAWAY_ANGLE", 0.03)
    monkeypatch.setattr(runner, "RUNAWAY_ANGLE", 0.03)
    fused = simulate_batch(hill, errors="return")
    alone = []
    for s in hill:
        try:
            alone.append(simulate(s, compiled=False))
        except SimulationDiverged as exc:
            alone.append(exc)
    monkeypatch.setattr(_PLANTS[engine], "fusable", lambda self, c, d: False)
    plain = simulate_batch(hill, errors="return")
    assert any(isinstance(r, SimulationDiverged) for r in plain)
    assert all("from its static height over the road" in str(r) for r in plain
               if isinstance(r, SimulationDiverged))  # fmt: skip
    for a, b, c in zip(fused, plain, alone, strict=True):
        assert type(a) is type(b) is type(c)
        if isinstance(b, Exception):
            assert str(a) == str(b) == str(c)
        else:
            np.testing.assert_array_equal(a.x, b.x)
            np.testing.assert_array_equal(c.x, b.x)


def test_compiled_fold_equals_numpy_reference():
    # The compiled fold against the plain numpy/scipy one, window by window,
    # with the metric window starting inside the second one: the same terms
    # summed in the same order but for numpy's pairwise sums (measured: 4.8e-16
    # relative on the sums, the filter state exact); 1e-14 leaves room for a
    # build whose scipy fuses multiply-adds in the filter.
    rng = np.random.default_rng(5)
    vehicles = [VehicleParams.paper()] * 3
    settle = np.array([0.0, 0.012, 0.03])
    fast, ref = (_RunningMetrics(vehicles, 1000.0, settle) for _ in range(2))
    for w in range(4):
        t = (np.arange(10) + 10 * w) * 0.001
        sig = {k: rng.normal(size=(10, 3)) for k in ("acc", "pitch", "roll")}
        sig |= {k: rng.normal(scale=0.05, size=(10, 3, 4))
                for k in ("ext", "ext_rate", "tyre", "force", "tyre_force")}  # fmt: skip
        sig["tyre_force"] = 3000.0 + 5000.0 * sig["tyre_force"] * 10  # some at or below 0
        sig["ext"][2, 1, 0] = 0.5  # a stop hit
        fast.add(t, sig)
        ref.add_reference(t, sig)
    np.testing.assert_array_equal(fast.count, ref.count)
    for key in ref.sums:
        np.testing.assert_allclose(fast.sums[key], ref.sums[key], rtol=1e-14, atol=0, err_msg=key)
    for key in ref.peaks:
        np.testing.assert_array_equal(fast.peaks[key], ref.peaks[key])
    np.testing.assert_allclose(fast.zi, ref.zi, rtol=1e-14, atol=1e-300)


def test_numba_is_imported_by_the_batch_only():
    # numba's import and its kernels' load cost 0.5-0.8 s a process: the command
    # line and short single runs never pay it.
    code = (
        "import sys, sim, sim.cli, controllers.fuzzy, models.damper, sim.batch\n"
        "from sim.scenario import Scenario, simulate\n"
        "simulate(Scenario(duration=0.05, settle=0.0))\n"
        "simulate(Scenario(duration=0.05, settle=0.0, controller='fuzzy', damper='mr'))\n"
        "assert 'numba' not in sys.modules\n"
    )
    fresh_python(code)


def test_reproduce_never_imports_numba(tmp_path):
    # Its fuzzy + MR runs (10 s on MuJoCo and on the linear model: 20,000 steps) stay
    # under COMPILE_AFTER_STEPS: the command runs interpreted, as fast as it did.
    # (Counted, not only seen: with the window's machine code not cached numba would
    # stay out whatever the count.)
    code = (
        "import sys\n"
        "import sim.scenario as sc\n"
        "from sim.reproduce import reproduce\n"
        f"reproduce({str(tmp_path)!r}, show_progress=False, jobs=1)\n"
        "assert 'numba' not in sys.modules\n"
        "assert sc._interpreted_steps == 20_000 < sc.COMPILE_AFTER_STEPS, sc._interpreted_steps\n"
    )
    fresh_python(code, MUJOCO_GL="egl")


def _same_trajectory(a, b) -> None:
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.meta == b.meta
    assert a.road_speed == b.road_speed
    assert a.params == b.params


@needs_dgemv
@pytest.mark.parametrize("engine", ["linear", "mujoco"])
def test_a_single_run_in_the_compiled_loop_is_the_interpreted_run(engine):
    # The paper's loop on four roads and vehicles, at 1 kHz and at 250 Hz control:
    # simulate's compiled loop (a batch of one) against its interpreted loop, every
    # field bit for bit; and with progress reported (the window run in parts, about
    # 200 of them, the last at the end of the run), still bit for bit.
    for s in _fuzzy_mr(0.4, engine)[:3] + _fuzzy_mr(0.4, engine)[-1:]:
        interpreted = simulate(s, compiled=False)
        _same_trajectory(simulate(s, compiled=True), interpreted)
        calls: list[tuple[int, int]] = []
        with runner.reporting_progress(lambda k, n, calls=calls: calls.append((k, n))):
            _same_trajectory(simulate(s, compiled=True), interpreted)
        steps = len(interpreted.t)
        assert len(calls) == 200  # 400 steps in parts of 2 (n // 200)
        assert calls[-1] == (steps, steps)
        assert [k for k, _ in calls] == sorted({k for k, _ in calls})  # forwards only


@needs_dgemv
@pytest.mark.parametrize("engine", ["linear", "mujoco"])
def test_a_long_compiled_run_is_cut_into_calls_a_ctrl_c_can_fall_between(monkeypatch, engine):
    # The kernels hold the GIL: a signal waits for the call to return. 2.5 s at 1 kHz
    # is three calls of at most FUSED_PART_STEPS (1000) steps; a batch of two cars
    # the same three; each still the interpreted run, bit for bit.
    calls: list[str] = []
    _count_calls(monkeypatch, _PLANTS[engine], "run_window", calls)
    s = _fuzzy_mr(2.5, engine)[1]
    _same_trajectory(simulate(s, compiled=True), simulate(s, compiled=False))
    assert len(calls) == 3 == -(-2500 // loop.FUSED_PART_STEPS)
    pair = [s, s.replace(name="heavy", vehicle=_mixed(engine)[4].vehicle)]
    for traj, one in zip(simulate_batch(pair), pair, strict=True):
        _same_trajectory(traj, simulate(one, compiled=False))
    assert len(calls) == 6


@needs_dgemv
@pytest.mark.parametrize("engine", ["linear", "mujoco"])
def test_a_compiled_single_run_fails_as_the_interpreted_one(monkeypatch, engine):
    # A runaway limit that stops the car on the hill's flank: the same error with
    # the same words (time, coordinate, value) from both loops.
    hill = _fuzzy_mr(1.2, engine)[0].replace(road=HILL, duration=1.2)
    monkeypatch.setattr(loop, "RUNAWAY_ANGLE", 0.03)
    monkeypatch.setattr(runner, "RUNAWAY_ANGLE", 0.03)
    errors = []
    for compiled in (True, False):
        with pytest.raises(SimulationDiverged) as error:
            simulate(hill, compiled=compiled)
        errors.append(str(error.value))
    assert errors[0] == errors[1]
    assert "from its static height over the road" in errors[0]


@needs_dgemv
def test_simulate_takes_the_compiled_loop_where_it_has_one(monkeypatch):
    # Once the kernels are loaded (here by importing them) every fuzzy + MR run of
    # the scenario's own making takes the compiled loop; other controllers or
    # dampers, objects passed in, compiled=False and a damped tyre on MuJoCo do not.
    import sim.scenario as sc

    base = Scenario(controller="fuzzy", damper="mr", duration=0.1, settle=0.0)
    for engine in ("mujoco", "linear"):  # the kernels loaded, each window's code cached
        simulate(base, engine, compiled=True)  # (what a batch or an earlier run did)
    monkeypatch.setattr(sc, "_NO_COMPILED_LOOP", set())
    taken = []
    real = loop.simulate_compiled

    def spy(scenario, engine, **kw):
        out = real(scenario, engine, **kw)
        taken.append((scenario.name, engine, out is not None))
        return out

    monkeypatch.setattr(loop, "simulate_compiled", spy)
    simulate(base.replace(name="mujoco"))
    simulate(base.replace(name="linear"), "linear")
    simulate(base.replace(name="lumped"), "lumped")
    simulate(base.replace(name="ideal", damper="ideal"))
    simulate(base.replace(name="sky", controller="skyhook"))
    simulate(base.replace(name="replace", topology="replace"))
    simulate(base.replace(name="off"), compiled=False)
    simulate(base.replace(name="object"), damper=MRDamperMode())
    damped = base.vehicle.replace(c_tyre=500.0)
    simulate(base.replace(name="tyre", vehicle=damped))
    simulate(base.replace(name="tyre-linear", vehicle=damped), "linear")
    assert taken == [("mujoco", "mujoco", True), ("linear", "linear", True),
                     ("tyre-linear", "linear", True)]  # fmt: skip
    # Where the batch finds its window is not the compiled one (no dgemv of numpy's
    # to call, say), nothing runs there: the interpreted loop runs the car instead.
    monkeypatch.setattr(plants._MujocoBatch, "fusable", lambda self, c, d: False)
    unfused = base.replace(name="unfused")
    _same_trajectory(simulate(unfused), simulate(unfused, compiled=False))
    assert taken[-1] == ("unfused", "mujoco", False)
    # ... and the process remembers: the next run builds no batch plant to learn it again.
    simulate(unfused)
    assert taken[-1] == ("unfused", "mujoco", False) and len(taken) == 4
    assert {"mujoco"} == sc._NO_COMPILED_LOOP
    # A window whose index is older than kernels.py is of an earlier source, which
    # numba discards: not cached (its first call would compile it, 2-7 s).
    source = Path(loop.__file__).with_name("kernels.py")
    indexes = list(source.with_name("__pycache__").glob("kernels.linear_window-*.nbi"))
    times = [(i, i.stat().st_atime, i.stat().st_mtime) for i in indexes]
    assert loop.compiled_loop_cached("linear")
    try:
        for index, _, _ in times:
            os.utime(index, (source.stat().st_mtime - 10,) * 2)
        assert not loop.compiled_loop_cached("linear")
    finally:
        for index, atime, mtime in times:
            os.utime(index, (atime, mtime))
    assert loop.compiled_loop_cached("linear")


@needs_dgemv
def test_a_process_loads_the_compiled_loop_once_it_pays():
    # The ski-rental rule in a fresh process, its threshold lowered to 2,500 steps:
    # runs of 1,000 steps stay interpreted (numba not imported) until the third,
    # which would bring the interpreted steps to 3,000; passive runs never count; a
    # run as long as the threshold takes the compiled loop at once; where the
    # kernels' machine code is not cached (its first load would compile it) none does.
    base = Scenario(controller="fuzzy", damper="mr", duration=0.1, settle=0.0)
    for engine in ("linear", "mujoco"):  # each window's machine code cached, as on any
        simulate(base, engine, compiled=True)  # machine after its first compiled run
        assert loop.compiled_loop_cached(engine)
    code = (
        "import sys\n"
        "import sim.scenario as sc\n"
        "sc.COMPILE_AFTER_STEPS = 2500\n"
        "paper = sc.Scenario(controller='fuzzy', damper='mr', duration=1.0, settle=0.0)\n"
        "for _ in range(4):\n"
        "    sc.simulate(paper.replace(controller='passive'), 'linear')\n"
        "seen = []\n"
        "for _ in range(3):\n"
        "    sc.simulate(paper, 'linear')\n"
        "    seen.append('numba' in sys.modules)\n"
        "print(seen, sc._interpreted_steps)\n"
    )
    assert fresh_python(code).split() == ["[False,", "False,", "True]", "2000"]
    code = (
        "import sys\n"
        "import sim.scenario as sc\n"
        "sc.COMPILE_AFTER_STEPS = 2500\n"
        "sc.simulate(sc.Scenario(controller='fuzzy', damper='mr', duration=2.5, settle=0.0))\n"
        "print('numba' in sys.modules)\n"
    )
    assert fresh_python(code).strip() == "True"
    code = (
        "import sys\n"
        "import sim.batch.loop, sim.scenario as sc\n"
        "sim.batch.loop.compiled_loop_cached = lambda engine: False\n"
        "sc.COMPILE_AFTER_STEPS = 2500\n"
        "sc.simulate(sc.Scenario(controller='fuzzy', damper='mr', duration=2.5, settle=0.0))\n"
        "print('numba' in sys.modules, sc._interpreted_steps)\n"
    )
    assert fresh_python(code).split() == ["False", "2500"]


@pytest.mark.parametrize("engine", ["linear", "mujoco", "lumped"])
def test_metrics_only_equals_trajectory_metrics(engine):
    # Running sums in windows against whole-record numpy reductions: the same
    # numbers summed in another order, 1e-15 relative; 1e-12 leaves room. The
    # validity shares are counts over the same samples: equal exactly. The
    # last four cases leave the linear model's validity (lift-off, stops).
    mixed = _mixed(engine, duration=1.3)
    scenarios = mixed[:4] + mixed[-4:]
    rows = batch_metrics(scenarios)
    for s, row in zip(scenarios, rows, strict=True):
        ref = trajectory_metrics(simulate(s, compiled=False), settle=s.settle)
        assert isinstance(row, TrajectoryMetrics)
        assert list(row.keys()) == list(ref.keys())
        for key, value in ref.items():
            if isinstance(value, dict):
                for corner, v in value.items():
                    assert row[key][corner] == pytest.approx(v, rel=1e-12, abs=1e-300), key
            elif isinstance(value, float):
                assert row[key] == pytest.approx(value, rel=1e-12), key
            else:
                assert row[key] == value
        assert row.tyre_off_road == ref.tyre_off_road
        assert row.stop_contact == ref.stop_contact
    assert any(row.outside_linear_validity for row in rows[-4:])


def test_lumped_batch_equals_single_runs():
    # The lumped engine runs car by car through its own plant inside the batch:
    # the same code as the single run, so equal bit for bit.
    scenarios = _mixed("lumped", duration=0.5)[-4:]
    for s, traj in zip(scenarios, simulate_batch(scenarios), strict=True):
        single = simulate(s, compiled=False)
        for name in FIELDS:
            np.testing.assert_array_equal(getattr(traj, name), getattr(single, name))
        assert traj.meta == single.meta


def test_stacked_fuzzy_equals_scalar_path():
    ctl = FuzzyController.paper()
    rng = np.random.default_rng(7)
    e = rng.uniform(-1.3, 1.3, (4000, 4)) * ctl.ke  # some beyond the domain: saturation
    ec = rng.uniform(-1.3, 1.3, (4000, 4)) * ctl.kec
    scalar = np.array([ctl.force(a, b) for a, b in zip(e, ec, strict=True)])
    np.testing.assert_array_equal(ctl.force(e, ec), scalar)
    with pytest.raises(ValueError, match="not a number"):
        ctl.force(np.full((2, 4), np.nan), ec[:2])


def test_compiled_fuzzy_equals_scalar_path():
    # The batch's compiled surface lookup (sim.batch.kernels.fuzzy_force), with
    # each car's own scale factors, against every car's scalar path: bit for bit.
    rng = np.random.default_rng(8)
    paper = FuzzyController.paper()
    ctls = [FuzzyController(paper.ke * f, paper.kec / f, paper.ku * f) for f in (0.5, 1.0, 2.0)]
    stacked = _StackedFuzzy(ctls)
    for _ in range(300):
        obs = np.zeros((3, 34))
        obs[:, 0:4] = rng.uniform(-1.3, 1.3, (3, 4)) * 0.08  # ext, some saturated
        obs[:, 4:8] = rng.uniform(-1.3, 1.3, (3, 4)) * 1.5  # ext_rate
        u = stacked.command(0.0, obs, np.zeros((3, 4)))
        for i, c in enumerate(ctls):
            np.testing.assert_array_equal(u[i], c.force(obs[i, 0:4], obs[i, 4:8]))
    obs[1, 2] = np.nan
    with pytest.raises(ValueError, match="not a number"):
        stacked.command(0.0, obs, np.zeros((3, 4)))


def test_stacked_mr_equals_scalar_damper_over_a_sequence():
    # The compiled damper is the scalar path's arithmetic with the C library's
    # tanh (math.tanh): bit for bit; its numpy form (numpy.tanh) to rounding.
    rng = np.random.default_rng(11)
    params = [MRDamperParams(), MRDamperParams(tau=0.0), MRDamperParams(c0_off=50.0, v0=0.05)]
    singles = [MRDamperMode(MRDamper(p)) for p in params]
    stacked = StackedMR([MRDamperMode(MRDamper(p)) for p in params])
    reference = StackedMR([MRDamperMode(MRDamper(p)) for p in params])
    for _ in range(200):
        u = rng.normal(0.0, 600.0, (3, 4))
        v = rng.normal(0.0, 0.3, (3, 4))
        v[0, 0] = 0.0  # at rest: the damper's minimum
        force, current = stacked.deliver(u, v, 0.001)
        for i, d in enumerate(singles):
            f, c = d.deliver(u[i], v[i], 0.001)
            np.testing.assert_array_equal(force[i], f)
            np.testing.assert_array_equal(current[i], c)
        ref_force, ref_current = reference.deliver_reference(u, v, 0.001)
        # numpy's tanh is within an ulp or two of libm's, and the inverse model
        # carries it through (measured: 6.6e-16 and 2.3e-13 N on the force, 6.2e-16
        # and 4.4e-16 A on the current): 100 times that, for other builds' tanh.
        np.testing.assert_allclose(ref_force, force, rtol=1e-13, atol=1e-11)
        np.testing.assert_allclose(ref_current, current, rtol=1e-13, atol=1e-14)


def test_a_diverging_car_fails_alone():
    # An ideal on-off damper of 1e6 N s/m at 1 kHz: diverges at t = 0.02 s.
    ok, other = _mixed("mujoco", duration=0.5)[:2]
    wild = other.replace(name="wild", controller="add", damper="ideal",
                         controller_options={"c_on": 1e6})  # fmt: skip
    with pytest.raises(SimulationDiverged) as single_error:
        simulate(wild)
    out = simulate_batch([wild, ok], errors="return")
    assert isinstance(out[0], SimulationDiverged)
    assert str(out[0]) == str(single_error.value)
    np.testing.assert_array_equal(out[1].x, simulate(ok, compiled=False).x)
    with pytest.raises(SimulationDiverged, match="scenario 'wild'"):
        simulate_batch([wild, ok])


def test_lockstep_groups_split_by_timestep_and_duration():
    base = Scenario(duration=0.5, settle=0.1)
    scenarios = [base, base.replace(duration=0.4), base, base.replace(timestep=0.0005)]
    assert lockstep_groups(scenarios) == [[0, 2], [1], [3]]
