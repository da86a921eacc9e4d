"""Small helpers shared by the tests (importable as ``helpers``)."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from models.linear import FullCarLinear

ROOT = Path(__file__).resolve().parents[1]


def fresh_python(code: str, **env: str) -> str:
    """Run ``code`` in a fresh interpreter, the project on its path and ``env`` added to
    the environment (what only a new process shows: its imports, its global state);
    fails the test with the child's stderr where the code fails. Returns its stdout."""
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT), **env}, timeout=120,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    return result.stdout


def linear_reference(lin: FullCarLinear, road, times: np.ndarray, force=None) -> np.ndarray:
    """The linear model integrated by scipy (DOP853, rtol 1e-10): X at ``times``, (N, 7)."""
    a, bu, bq = lin.state_space
    u = np.zeros(4) if force is None else np.asarray(force, dtype=float)

    def rhs(t: float, s: np.ndarray) -> np.ndarray:
        return a @ s + bq @ road.heights(np.array([t]))[0] + bu @ u

    sol = solve_ivp(
        rhs,
        (times[0], times[-1]),
        np.zeros(14),
        t_eval=times,
        rtol=1e-10,
        atol=1e-13,
        method="DOP853",
    )
    assert sol.success
    return sol.y[:7].T


def mujoco_open_loop(car, road, duration: float, *, force=None) -> tuple[np.ndarray, np.ndarray]:
    """Step a :class:`sim.mujoco_engine.MujocoCar` from rest over ``road``.

    The road is held over each step at its midpoint value (the runner's rule).

    Returns:
        ``(t, X)``: times (N+1,) and coordinates (N+1, 7) at those times.
    """
    dt = car.timestep
    n = round(duration / dt)
    t = np.arange(n + 1) * dt
    q = road.heights(t[:-1] + dt / 2)
    x = np.empty((n + 1, 7))
    x[0] = car.coords()
    if force is not None:
        car.set_force(np.asarray(force, dtype=float))
    for k in range(n):
        car.set_road(q[k])
        car.step()
        x[k + 1] = car.coords()
    return t, x


@dataclasses.dataclass
class CliResult:
    """What the ``run_cli`` fixture (conftest) gives back: the exit status and stderr."""

    returncode: int
    stderr: str


def proc_stat(pid: int) -> list[str] | None:
    """The fields of ``/proc/<pid>/stat`` after the command name (the state first:
    ``"Z"`` a zombie; the process group third), or None for a process that is gone."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (FileNotFoundError, ProcessLookupError):
        return None


HILL = {"type": "bump", "height": 0.6, "length": 40.0, "speed": 20.0, "start": 0.1}
"""A 0.6 m hill over 2 s: the car follows it, its suspension travel stays under 10 cm
(MuJoCo), yet heave and wheels pass 0.5 m from their static heights."""
