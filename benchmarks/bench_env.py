"""Steps per second of ``MRSuspension-v0``: the single environment and the vector one.

Each environment runs the paper's road (0.02 m at 13 rad/s, 20 m/s) through
the MR damper with random actions, 1 ms timestep, 1 kHz control (one physics
step per environment step), for ``--steps`` environment steps after a warm-up;
the best of ``--repeats`` timings counts. Vector environments are made with
``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")`` at
N = 1 and N = 64; their figure is car-steps per second (N per ``step``).

Prints one JSON line: ``{engine}_single_steps_per_s``,
``{engine}_vec{N}_steps_per_s`` for ``engine`` in mujoco, linear.
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium
import numpy as np

import sim  # noqa: F401  (registers MRSuspension-v0)
from sim.resources import software_versions

SCENARIO = {"damper": "mr", "duration": 10.0, "settle": 1.0}


def _best_s(env: gymnasium.Env, actions: np.ndarray, repeats: int) -> float:
    """Seconds for ``env`` to step through ``actions`` after a reset (best of ``repeats``)."""
    best = float("inf")
    for _ in range(repeats):
        env.reset(seed=0)
        start = time.perf_counter()
        for a in actions:
            env.step(a)
        best = min(best, time.perf_counter() - start)
    return best


def single_rate(engine: str, steps: int, repeats: int) -> float:
    """Environment steps per second of one car."""
    env = gymnasium.make("MRSuspension-v0", engine=engine, **SCENARIO)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, 4))
    return steps / _best_s(env, actions, repeats)


def vector_rate(engine: str, n: int, steps: int, repeats: int) -> float:
    """Car-steps per second of ``n`` cars in one vector environment."""
    env = gymnasium.make_vec(
        "MRSuspension-v0",
        num_envs=n,
        vectorization_mode="vector_entry_point",
        engine=engine,
        **SCENARIO,
    )
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, n, 4))
    return n * steps / _best_s(env, actions, repeats)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="environment steps per timing")
    parser.add_argument("--repeats", type=int, default=3, help="timings; the best counts")
    args = parser.parse_args()
    out: dict[str, float] = {}
    for engine in ("mujoco", "linear"):
        out[f"{engine}_single_steps_per_s"] = round(single_rate(engine, args.steps, args.repeats))
        for n in (1, 64):
            # N = 64 MuJoCo cars: fewer steps, the same car-steps as the others' order.
            steps = args.steps if engine == "linear" or n == 1 else max(args.steps // 16, 50)
            rate = vector_rate(engine, n, steps, args.repeats)
            out[f"{engine}_vec{n}_steps_per_s"] = round(rate)
    print(json.dumps(out | {"software": software_versions()}))


if __name__ == "__main__":
    main()
