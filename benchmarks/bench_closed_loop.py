"""Cost of the MuJoCo closed loop against a bare ``mj_step`` loop, in the same run.

Closed loop: the paper's road, the four fuzzy controllers through the MR
damper model, 1 kHz control, 1 ms timestep (``sim.runner.run``, recording
included). Baseline: the same compiled model stepped in a plain loop with
only the road pads driven. The two are timed in turns, ``--repeats`` times
each, in CPU seconds of this process (``time.process_time``: blind to the
other processes of a shared machine, which wall time is not); the best run
of each counts (the least disturbed by the rest of the machine).

Prints one JSON line: ``us_per_step``, ``bare_us_per_step``, ``ratio``
(closed / bare), ``realtime_factor`` (simulated seconds per CPU second)
and, unless ``--skip-reproduce``: ``reproduce_no_video_s``, the wall time
of the command line ``python -m sim reproduce --no-video --quiet`` (a fresh
interpreter: start-up, imports, the runs, the files and exit; wall time,
best of 3, every value in ``reproduce_no_video_all_s``), in turns with the
same command with ``--jobs 1`` (``reproduce_one_job_s``, best of 3: the
baseline of the default ``--jobs``; ``reproduce_jobs_speedup`` the ratio), and
``reproduce_in_process_s``, the same work as one :func:`sim.reproduce.reproduce`
call in this already-importing process (imports of the plotting libraries
included the first time only).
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

from models.damper import make_damper
from models.params import VehicleParams
from sim.mujoco_engine import MujocoCar
from sim.resources import software_versions
from sim.road import SineRoad
from sim.runner import run
from sim.scenario import Scenario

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


def closed_loop(car: MujocoCar, road: SineRoad, duration: float) -> float:
    """CPU seconds for the fuzzy/MR closed loop over ``duration`` seconds."""
    controller = Scenario(controller="fuzzy").make_controller()
    damper = make_damper("mr")
    start = time.process_time()
    run(car, controller, damper, road, duration=duration, control_period=0.001)
    return time.process_time() - start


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

    params = VehicleParams.paper()
    road = SineRoad(params)
    car = MujocoCar(params, timestep=0.001)
    steps = round(args.duration / car.timestep)
    heights = road.heights(np.arange(steps) * car.timestep + car.timestep / 2)
    bare, closed = np.inf, np.inf
    for _ in range(args.repeats):  # in turns: a disturbance hits both alike
        bare = min(bare, bare_loop(car, heights))
        closed = min(closed, closed_loop(car, road, args.duration))
    result = {
        "steps": steps,
        "us_per_step": round(1e6 * closed / steps, 2),
        "bare_us_per_step": round(1e6 * bare / steps, 2),
        "ratio": round(closed / bare, 3),
        "realtime_factor": round(args.duration / closed, 2),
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
