"""Time, and everything that reads it: roads, plants, runners, metrics, plots, the CLI."""

from sim.runner import SimulationDiverged, Trajectory
from sim.scenario import Scenario, simulate

__all__ = ["Scenario", "SimulationDiverged", "Trajectory", "simulate"]
