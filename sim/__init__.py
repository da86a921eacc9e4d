"""Time, and everything that reads it: roads, plants, runners, metrics, plots, the CLI."""

from sim.runner import SimulationDiverged, Trajectory
from sim.scenario import Scenario, simulate

__all__ = ["Scenario", "SimulationDiverged", "Trajectory", "simulate"]


def _register_gymnasium_envs() -> None:
    """``gymnasium.make("MRSuspension-v0")`` after ``import sim`` (:mod:`sim.gym_env`)."""
    from sim.gym_env import register_envs

    register_envs()


_register_gymnasium_envs()
