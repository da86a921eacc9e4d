"""Cost of the MuJoCo closed loop against a bare ``mj_step`` loop, in the same run.

Closed loop: the paper's road, the four fuzzy controllers through the MR
damper model, 1 kHz control, 1 ms timestep, as :func:`sim.scenario.simulate`
runs it (set-up and recording included), in each of its two loops: the
compiled one (``compiled=True``: what a process runs once it has loaded the
kernels, :data:`sim.scenario.COMPILE_AFTER_STEPS`) and the interpreted one
(``compiled=False``: what a process runs before that). Baseline: the same
compiled model stepped in a plain loop with only the road pads driven. The
three are timed in turns, ``--repeats`` times each, in CPU seconds of this
process (``time.process_time``: blind to the other processes of a shared
machine, which wall time is not); the best run of each counts (the least
disturbed by the rest of the machine).

Prints one JSON line: ``us_per_step``, ``bare_us_per_step``, ``ratio``
(compiled closed loop / bare; floor 1.5), ``interpreted_us_per_step`` and
``interpreted_ratio`` (the interpreted loop / bare), ``realtime_factor``
(simulated seconds per CPU second, compiled), ``compiled_load_s`` (what the
first compiled run of a fresh interpreter costs more than the second: numba's
import and the kernels' load, wall time, best of 3) and
``break_even_steps`` (that load over the per-step saving: the steps after which
the compiled loop has paid for itself) and, unless ``--skip-reproduce``:
``reproduce_no_video_s``, the wall time
of the command line ``python -m sim reproduce --no-video --quiet`` (a fresh
interpreter: start-up, imports, the runs, the files and exit; wall time,
best of 3, every value in ``reproduce_no_video_all_s``), in turns with the
same command with ``--jobs 1`` (``reproduce_one_job_s``, best of 3: the
baseline of the default ``--jobs``; ``reproduce_jobs_speedup`` the ratio), and
``reproduce_in_process_s``, the same work as one :func:`sim.reproduce.reproduce`
call in this already-importing process (imports of the plotting libraries
included the first time only; its fuzzy + MR runs compiled, as this process has
the kernels loaded, where the command line's stay interpreted).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from sim.mujoco_engine import MujocoCar
from sim.reproduce import paper_scenario
from sim.resources import software_versions
from sim.road import SineRoad
from sim.scenario import Scenario, make_plant, simulate

ROOT = Path(__file__).resolve().parents[1]
REPRODUCE_RUNS = 3  # each a few seconds: fewer than --repeats of the loops


def bare_loop(car: MujocoCar, heights: np.ndarray) -> float:
    """CPU seconds for ``len(heights)`` steps with only the road driven."""
    model, data = car.model, car.data
    mocap_z = data.mocap_pos[:, 2]
    car.reset()
    start = time.process_time()
    for h in heights:
        mocap_z[:] = h
        mujoco.mj_step(model, data)
    return time.process_time() - start


def closed_loop(scenario: Scenario, *, compiled: bool) -> float:
    """CPU seconds of ``simulate(scenario, compiled=compiled)``."""
    start = time.process_time()
    simulate(scenario, compiled=compiled)
    return time.process_time() - start


LOAD_CODE = """
import time
from sim.reproduce import paper_scenario
from sim.scenario import simulate
s = paper_scenario(duration=0.2, settle=0.1).replace(controller="fuzzy", damper="mr")
simulate(s, compiled=False)  # the fuzzy table, MuJoCo's model: what both loops load
times = []
for _ in range(2):
    start = time.perf_counter()
    simulate(s, compiled=True)
    times.append(time.perf_counter() - start)
print(times[0] - times[1])
"""
"""Prints what the first compiled run of a fresh interpreter costs more than the second."""


def compiled_load() -> float:
    """Wall seconds of :data:`LOAD_CODE`'s difference, best of 3 fresh interpreters."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    runs = [
        float(subprocess.run([sys.executable, "-c", LOAD_CODE], cwd=ROOT, env=env, check=True,
                             capture_output=True, text=True).stdout)
        for _ in range(3)
    ]  # fmt: skip
    return min(runs)


def reproduce_command_line(out: str, *options: str) -> float:
    """Wall seconds of ``python -m sim reproduce --no-video --quiet --out OUT [options]``,
    exit included."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    command = [sys.executable, "-m", "sim", "reproduce", "--no-video", "--quiet", "--out", out,
               *options]  # fmt: skip
    start = time.perf_counter()
    subprocess.run(command, cwd=ROOT, env=env, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=5.0, help="simulated seconds per run")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--skip-reproduce", action="store_true")
    args = parser.parse_args()

    scenario = paper_scenario(duration=args.duration).replace(controller="fuzzy", damper="mr")
    car = make_plant(scenario, "mujoco")
    steps = round(args.duration / car.timestep)
    heights = SineRoad(car.params).heights(np.arange(steps) * car.timestep + car.timestep / 2)
    closed_loop(scenario, compiled=True)  # the kernels' load: out of the timings
    bare = compiled = interpreted = np.inf
    for _ in range(args.repeats):  # in turns: a disturbance hits all three alike
        bare = min(bare, bare_loop(car, heights))
        compiled = min(compiled, closed_loop(scenario, compiled=True))
        interpreted = min(interpreted, closed_loop(scenario, compiled=False))
    load = compiled_load()
    result = {
        "steps": steps,
        "us_per_step": round(1e6 * compiled / steps, 2),
        "bare_us_per_step": round(1e6 * bare / steps, 2),
        "ratio": round(compiled / bare, 3),
        "interpreted_us_per_step": round(1e6 * interpreted / steps, 2),
        "interpreted_ratio": round(interpreted / bare, 3),
        "realtime_factor": round(args.duration / compiled, 2),
        "compiled_load_s": round(load, 3),
        "break_even_steps": round(load / ((interpreted - compiled) / steps)),
    }
    if not args.skip_reproduce:
        from sim.reproduce import reproduce

        with tempfile.TemporaryDirectory() as out:
            times, one_job = [], []
            for _ in range(REPRODUCE_RUNS):  # in turns: a disturbance hits both alike
                times.append(reproduce_command_line(out))
                one_job.append(reproduce_command_line(out, "--jobs", "1"))
            result["reproduce_no_video_s"] = round(min(times), 2)
            result["reproduce_no_video_all_s"] = [round(t, 2) for t in times]
            result["reproduce_one_job_s"] = round(min(one_job), 2)
            result["reproduce_jobs_speedup"] = round(min(one_job) / min(times), 3)
            start = time.perf_counter()
            reproduce(out, show_progress=False)
            result["reproduce_in_process_s"] = round(time.perf_counter() - start, 2)
    print(json.dumps(result | {"software": software_versions()}))


if __name__ == "__main__":
    main()
