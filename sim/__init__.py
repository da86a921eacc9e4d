"""Time, and everything that reads it: roads, plants, runners, metrics, plots, the CLI."""

from typing import Any

from sim.runner import SimulationDiverged, Trajectory
from sim.scenario import Scenario, simulate

__all__ = ["Scenario", "SimulationDiverged", "Trajectory", "batch_metrics", "simulate",
           "simulate_batch"]  # fmt: skip


def __getattr__(name: str) -> Any:
    # The batch engine imports MuJoCo and SciPy's filters: only when asked for.
    if name in ("simulate_batch", "batch_metrics"):
        from sim import batch

        return getattr(batch, name)
    raise AttributeError(f"module 'sim' has no attribute {name!r}")


def _register_gymnasium_envs() -> None:
    """``gymnasium.make("MRSuspension-v0")`` after ``import sim`` (:mod:`sim.gym_env`)."""
    from sim.gym_env import register_envs

    register_envs()


_register_gymnasium_envs()
