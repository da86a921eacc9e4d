"""Throughput of the batch engine against single runs and a bare ``mj_step`` loop, one run.

Times are CPU seconds of this process (``time.process_time``), not wall
time: on a machine shared with other jobs a process's wall time mostly
measures the others. Every batch is the paper's closed loop (sine road, the four fuzzy controllers
through the MR damper, 1 kHz), metrics only (:func:`sim.batch.batch_metrics`,
what sweeps use), one thread (BLAS limited to one; MuJoCo stepped in this
thread), so car-steps per second are per core.

Figures (one JSON line):

* ``car_steps_per_s_per_core``: per engine, for N = 1, 64, 1024 (``lumped``
  runs car by car inside the batch: its rate does not grow with N);
* ``kernel_load_s``: the batch's first calls in the process (numba's import
  and the load of its cached kernels, once a process), made before any timing
  and so out of every rate, like the set-up;
* ``linear_us_per_car_step``: at N = 1024 (floor 0.5);
* ``mujoco_batch_ratio``: MuJoCo batch time per car-step at N = 1024 (the set-up
  of its ``MjData`` taken out) over a bare loop of ``mj_step`` with only the
  road driven, same model, timed in turns with it: three turns of a bare loop,
  a batch of 10 steps and one of 100, each turn's ratio with the shortest
  set-up of the three taken out, the median turn counting (floor 1.2; every
  turn's in ``mujoco_batch_ratio_turns``, its two timings in ``mujoco_turns_us``:
  a batch takes 3-4 s, long enough for the shared machine's load to change
  between it and a bare loop timed apart, and the best turn would count a bare
  loop the host slowed: 0.67 once); ``mujoco_us_per_car_step`` is the median
  turn's batch;
* ``single_ratio``: one closed-loop run of 2 s (:func:`sim.scenario.simulate`,
  its set-up included) in the compiled loop, which a process runs once the
  kernels are loaded (this one has: the batch loaded them), over the bare loop
  timed just before it, in seven turns, the median turn counting (floor 1.5;
  every turn's ratio in ``single_ratio_turns``, its timings in
  ``single_turns_us``, the best run in ``single_us_per_step``), as the MuJoCo
  batch's ratio; ``single_interpreted_ratio`` the same run in the interpreted
  loop (``compiled=False``: a process's runs before it loads the kernels,
  :data:`sim.scenario.COMPILE_AFTER_STEPS`), timed in the same turns. The host moves between
  fast and slow spells (a bare loop of 26 us, then 45-64 us for a while): a
  ratio of timings taken apart compares two spells. Over the best bare loop
  of the whole run it read 1.70 once where ``bench_closed_loop.py`` read 1.28
  and 1.38 the minute after; over the best bare loop of the turns, 1.57 where
  the turns' own ratios were 0.85-1.68, median 1.45. ``bare_mj_step_us`` is
  the best of all the bare loops (the turns', three among the batches, three
  after);
* ``rollout_us_per_car_step``: the alternative considered for the MuJoCo
  batch, ``mujoco.rollout`` one step per call for N = 256 cars (open loop:
  no controller at all), 1 and 2 threads, beside the bare loop's figure;
* ``max_rel_diff_batch_vs_single``: over a mixed batch (every controller,
  every damper mode, three roads, two vehicles), the largest difference of
  any trajectory field from the single run (interpreted) over that field's largest
  magnitude; per engine, and on ``linear`` without the MR coil current
  (0.0 everywhere where the batch's kernels call numpy's own BLAS ``dgemv``,
  ``sim.batch.kernels``; floors: 0.0 on MuJoCo, 1e-12 on linear);
* ``peak_mib``: the Python heap's peak (``tracemalloc``) for 64 linear cars
  of 10 s, full trajectories and metrics only, and what that makes per car.

Run: ``python benchmarks/bench_batch.py`` (about 40 s on 2 cores; 50 s when the
kernels' cache is cold and numba compiles them first).
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import time
import tracemalloc
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from mujoco import rollout

from models.params import VehicleParams
from sim.batch import batch_metrics, simulate_batch
from sim.mujoco_engine import MujocoCar
from sim.resources import software_versions
from sim.road import SineRoad
from sim.scenario import Scenario, simulate

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_batch import FIELDS, _mixed  # the tests' mixed batch

_clock = time.process_time
"""Every timing is CPU seconds of this process (all its threads): per core, and blind
to the time the other processes of a shared machine hold a core, which wall time is
not; not to what they take while both run (a VM's vCPUs sharing a core, the caches,
the memory bus), hence the bests and the turns below."""

# Simulated seconds per batch size: a second or two of CPU time at most each (the
# linear ones a fraction of a second, so three times each: _throughput).
DURATIONS = {
    "linear": {1: 20.0, 64: 2.0, 1024: 1.0},
    "mujoco": {1: 0.5, 64: 0.3, 1024: 0.1},
    "lumped": {1: 0.3, 64: 0.05, 1024: 0.02},  # car by car inside the batch (sim.batch)
}


def _paper(engine: str, duration: float) -> Scenario:
    return Scenario(engine=engine, controller="fuzzy", damper="mr", duration=duration, settle=0.0)


def _bare_us(car: MujocoCar, steps: int, *, repeats: int = 3) -> float:
    """Microseconds per bare ``mj_step`` with only the road pads driven (best of ``repeats``)."""
    model, data = car.model, car.data
    heights = SineRoad(car.params).heights(np.arange(steps) * car.timestep)
    mocap_z = data.mocap_pos[:, 2]
    best = np.inf
    for _ in range(repeats):
        car.reset()
        t0 = _clock()
        for h in heights:
            mocap_z[:] = h
            mujoco.mj_step(model, data)
        best = min(best, _clock() - t0)
    return 1e6 * best / steps


def _single_us(car: MujocoCar, steps: int, turns: int = 7) -> dict[str, list[float]]:
    """Microseconds per step of one closed-loop run in each of its loops (compiled and
    interpreted, :func:`sim.scenario.simulate`) and of the bare loop, timed in
    ``turns`` turns (a disturbance of the shared machine hits all three alike), and
    each turn's ratios, as :func:`_mujoco_turns`."""
    scenario = _paper("mujoco", steps * car.timestep)
    bare, single, interpreted = [], [], []
    # An untimed turn first: the first bare loop of the process ran 20-30 % slow
    # (a first turn's ratio read 0.72-0.82 where the others read 1.3-1.5).
    _bare_us(car, steps, repeats=1)
    simulate(scenario, compiled=True)
    simulate(scenario, compiled=False)
    for _ in range(turns):
        bare.append(_bare_us(car, steps, repeats=1))
        for out, compiled in ((single, True), (interpreted, False)):
            t0 = _clock()
            simulate(scenario, compiled=compiled)
            out.append(1e6 * (_clock() - t0) / steps)
    return {
        "bare_us": bare,
        "single_us": single,
        "interpreted_us": interpreted,
        "ratio": [u / b for u, b in zip(single, bare, strict=True)],
        "interpreted_ratio": [u / b for u, b in zip(interpreted, bare, strict=True)],
    }


def _rollout_us(car: MujocoCar, n: int, steps: int, threads: int) -> float:
    """Microseconds per car-step of ``mujoco.rollout`` stepping n cars one step per call."""
    m = car.model
    car.reset()
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.zeros((n, mujoco.mj_stateSize(m, spec)))
    mujoco.mj_getState(m, car.data, state[0], spec)
    state[:] = state[0]
    cspec = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_MOCAP_POS
    control = np.zeros((n, 1, mujoco.mj_stateSize(m, cspec)))
    datas = [mujoco.MjData(m) for _ in range(threads)]
    best = np.inf
    with rollout.Rollout(nthread=threads) as r:
        for _ in range(2):
            t0 = _clock()
            for _ in range(steps):
                out, _ = r.rollout(m, datas, state, control, control_spec=cspec, nstep=1)
                state = out[:, 0]
            best = min(best, _clock() - t0)
    return 1e6 * best / (steps * n)


def _wall(engine: str, n: int, duration: float) -> float:
    scenarios = [_paper(engine, duration)] * n
    t0 = _clock()
    rows = batch_metrics(scenarios)
    wall = _clock() - t0
    assert not any(isinstance(r, Exception) for r in rows)
    return wall


def _load_kernels() -> float:
    """CPU seconds of the batch's first calls in this process: numba's import and its
    cached kernels' load (``sim.batch.kernels``; a compile where the cache is cold), out
    of every rate as the set-up is. One and two cars: both array layouts the kernels see."""
    t0 = _clock()
    for engine in ("linear", "mujoco"):
        for n in (1, 2):
            batch_metrics([_paper(engine, 0.01)] * n)
    return _clock() - t0


def _throughput() -> tuple[dict[str, dict[int, float]], dict[str, dict[int, float]]]:
    """Car-steps per second in the steady state, and the set-up time of each batch, s.

    The set-up (one ``MjData`` per car, about 1.5 ms each here; controllers,
    roads) is timed by a batch of 10 steps and taken out of the rate. At N = 1024
    (the floors' figures) and on the linear engine each of the two batches is the
    best of three; MuJoCo at N = 1024 is :func:`_mujoco_turns`'.
    """
    rate: dict[str, dict[int, float]] = {}
    setup: dict[str, dict[int, float]] = {}
    for engine, sizes in DURATIONS.items():
        rate[engine], setup[engine] = {}, {}
        for n, duration in sizes.items():
            if (engine, n) == ("mujoco", 1024):
                continue  # timed in turns with the bare loop (_mujoco_turns)
            # The figures the floors use, and the linear engine's (a fraction of a second
            # each): best of three.
            repeats = 3 if n == 1024 or engine == "linear" else 1
            # Each of the two runs' least disturbed time: the shortest set-up taken from
            # the shortest run (a set-up slowed by the host only lowers the rate).
            short = min(_wall(engine, n, 0.01) for _ in range(repeats))
            wall = min(_wall(engine, n, duration) for _ in range(repeats))
            steps = round(duration / 0.001) - 10
            rate[engine][n] = n * steps / (wall - short)
            setup[engine][n] = short
    return rate, setup


def _mujoco_turns(car: MujocoCar, n: int = 1024, turns: int = 3) -> dict[str, Any]:
    """The MuJoCo batch of ``n`` cars in turns with the bare loop: per turn the bare
    loop's and the batch's microseconds per car-step (the shortest set-up of the
    turns taken out of each) and their ratio, and the shortest set-up, s."""
    duration = DURATIONS["mujoco"][n]
    bares, shorts, walls = [], [], []
    for _ in range(turns):
        bares.append(_bare_us(car, 2000, repeats=1))
        shorts.append(_wall("mujoco", n, 0.01))
        walls.append(_wall("mujoco", n, duration))
    steps = round(duration / 0.001) - 10
    batch = [1e6 * (wall - min(shorts)) / (n * steps) for wall in walls]
    ratio = [u / b for u, b in zip(batch, bares, strict=True)]
    return {"bare_us": bares, "batch_us": batch, "ratio": ratio, "setup_s": min(shorts)}


def _max_rel_diff() -> dict[str, float]:
    out = {}
    for engine, duration in (("mujoco", 0.6), ("linear", 2.0)):
        scenarios = _mixed(engine, duration=duration)
        worst: dict[str, float] = {}
        for s, traj in zip(scenarios, simulate_batch(scenarios), strict=True):
            single = simulate(s, compiled=False)  # the reference: the interpreted loop
            for name in FIELDS:
                a, b = getattr(traj, name), getattr(single, name)
                if np.isnan(b).all():
                    continue
                scale = np.nanmax(np.abs(b))
                diff = float(np.nanmax(np.abs(a - b)) / scale) if scale else 0.0
                worst[name] = max(worst.get(name, 0.0), diff)
        out[engine] = max(worst.values())
        if engine == "linear":
            out["linear_without_current"] = max(v for k, v in worst.items() if k != "current")
    return out


def _peak_mib(n: int = 64, duration: float = 10.0) -> dict[str, float]:
    scenarios = [_paper("linear", duration)] * n
    out = {}
    for mode, fn in (("full", simulate_batch), ("metrics", batch_metrics)):
        tracemalloc.start()
        result = fn(scenarios)
        out[f"{mode}_n{n}_10s"] = tracemalloc.get_traced_memory()[1] / 2**20
        tracemalloc.stop()
        del result
    out["full_per_car_10s"] = out[f"full_n{n}_10s"] / n
    out["metrics_per_car_10s"] = out[f"metrics_n{n}_10s"] / n
    return {k: round(v, 2) for k, v in out.items()}


def main() -> dict:
    """Run the benchmark; return (and print) the result."""
    start = time.perf_counter()
    kernel_load = _load_kernels()
    car = MujocoCar(VehicleParams.paper(), timestep=0.001)
    # The host moves between spells: each ratio is the median of turns timed with a
    # bare loop; the bare loops' best (before, among and after the batches) is only
    # reported.
    singles = _single_us(car, 2000)
    throughput, setup = _throughput()
    turns = _mujoco_turns(car)
    median_turn = turns["ratio"].index(statistics.median_low(turns["ratio"]))
    mujoco_us = turns["batch_us"][median_turn]
    throughput["mujoco"][1024], setup["mujoco"][1024] = 1e6 / mujoco_us, turns["setup_s"]
    bare = min(*singles["bare_us"], *turns["bare_us"], _bare_us(car, 2000))
    linear_us = 1e6 / throughput["linear"][1024]
    rollout_us = {f"{t}_threads": round(_rollout_us(car, 256, 100, t), 2) for t in (1, 2)}
    result = {
        "benchmark": "batch",
        "cpus": os.cpu_count(),
        "load_avg_1min": round(os.getloadavg()[0], 2),
        "car_steps_per_s_per_core": {
            e: {str(n): round(v) for n, v in d.items()} for e, d in throughput.items()
        },
        "batch_setup_s": {e: {str(n): round(v, 3) for n, v in d.items()} for e, d in setup.items()},
        "kernel_load_s": round(kernel_load, 3),
        "linear_us_per_car_step": round(linear_us, 3),
        "mujoco_us_per_car_step": round(mujoco_us, 2),
        "bare_mj_step_us": round(bare, 2),
        "mujoco_batch_ratio": round(statistics.median(turns["ratio"]), 3),
        "mujoco_batch_ratio_turns": [round(r, 3) for r in turns["ratio"]],
        "mujoco_turns_us": {k: [round(v, 2) for v in turns[k]] for k in ("bare_us", "batch_us")},
        "single_us_per_step": round(min(singles["single_us"]), 2),
        "single_ratio": round(statistics.median(singles["ratio"]), 3),
        "single_ratio_turns": [round(r, 3) for r in singles["ratio"]],
        "single_interpreted_ratio": round(statistics.median(singles["interpreted_ratio"]), 3),
        "single_turns_us": {
            k: [round(v, 2) for v in singles[k]] for k in ("bare_us", "single_us", "interpreted_us")
        },
        "rollout_us_per_car_step": rollout_us,
        "max_rel_diff_batch_vs_single": _max_rel_diff(),
        "peak_mib": _peak_mib(),
    }
    result["wall_s"] = round(time.perf_counter() - start, 1)
    print(json.dumps(result | {"software": software_versions()}))
    return result


if __name__ == "__main__":
    main()
